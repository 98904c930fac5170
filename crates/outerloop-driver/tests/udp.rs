//! The driver over real UDP sockets on the loopback interface against an in-test robot peer
//! (the simulator's KR 6 position loop sending `<Rob>` each cycle and applying `AK`) and an
//! in-test camera sending `OLS1` messages of a static target.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use outerloop::control::{LookAhead, Reading};
use outerloop::kinematics::{Joints, models::kr6_2};
use outerloop::safety::SensorWatchdog;
use outerloop_driver::RobotFrame;
use outerloop_driver::robots::kuka_rsi::MAX_DATAGRAM;
use outerloop_driver::sensors::ols1::{SensorMessage, Stamp};
use outerloop_driver::udp::{
    Event, RunEnd, UdpConfig, await_answer, enable_receive_stamps, run, wait_until,
};
use outerloop_sim::plant::{PlantConfig, RobotPlant};
use outerloop_sim::rng::SimRng;

mod common;

use common::Q0;

struct PeerResult {
    cycles: u64,
    late: u64,
    final_error_m: f64,
}

fn free_addr() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// The robot and the camera: every cycle send `<Rob>`, wait for the answer until the next
/// cycle is due, apply it; the camera captures every 20 ms and sends 24 ms later.
fn peer(driver: SocketAddr, sensor: SocketAddr, cycle_ms: u64, cycles: u64) -> PeerResult {
    let robot = kr6_2();
    let mut cfg = PlantConfig::krc1(&robot);
    cfg.cycle_ns = cycle_ms as i64 * 1_000_000;
    let mut plant = RobotPlant::new(cfg, &Q0, SimRng::new(1, 1));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    enable_receive_stamps(&sock).unwrap();
    let cam = UdpSocket::bind("127.0.0.1:0").unwrap();
    let x0 = robot.forward(&Q0);
    let u = x0.rotation * Vector3::x();
    // The target: 5 mm along the sensed axis from the start.
    let target = u.dot(&x0.translation.vector) + 0.005;
    let (mut rob, mut sen) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
    let mut pending: Vec<(Instant, f64)> = Vec::new();
    let mut command = Q0;
    let mut start: Option<Joints> = None;
    let (mut late, mut answered) = (0u64, 0u64);
    let t0 = Instant::now();
    let period = Duration::from_millis(cycle_ms);
    for k in 0..cycles {
        let due = t0 + period * k as u32;
        wait_until(due);
        let q = plant.actual();
        let start = *start.get_or_insert(q);
        // Camera: capture every 20 ms, send 24 ms after the capture.
        if (k * cycle_ms) % 20 < cycle_ms {
            let x = robot.forward(&q);
            pending.push((
                Instant::now(),
                x.rotation
                    .transform_vector(&Vector3::x())
                    .dot(&x.translation.vector)
                    - target,
            ));
        }
        pending.retain(|(at, s)| {
            if at.elapsed() >= Duration::from_millis(24) {
                let m = SensorMessage {
                    sensor: 0,
                    stamp: Stamp::Age(at.elapsed().as_nanos() as i64),
                    reading: Reading::Position {
                        s: Vector3::new(*s, 0.0, 0.0),
                        lookahead: LookAhead::NONE,
                    },
                };
                let mut b = [0u8; 256];
                let n = m.encode(&mut b).unwrap();
                cam.send_to(&b[..n], sensor).unwrap();
                false
            } else {
                true
            }
        });
        let ipoc = 1000 + k * cycle_ms;
        let n = RobotFrame {
            ipoc,
            actual_joints: Some(q),
            ..RobotFrame::default()
        }
        .encode(&mut rob)
        .unwrap();
        // The driver has one period from when the frame left.
        let sent = Instant::now();
        sock.send_to(&rob[..n], driver).unwrap();
        match await_answer(&sock, ipoc, sent + period, &mut sen).unwrap() {
            Some(ak) => {
                command = std::array::from_fn(|j| start[j] + ak[j]);
                answered += 1;
            }
            None => late += 1,
        }
        plant.advance(&command);
    }
    let x = robot.forward(&plant.actual());
    PeerResult {
        cycles: answered,
        late,
        final_error_m: (x
            .rotation
            .transform_vector(&Vector3::x())
            .dot(&x.translation.vector)
            - target)
            .abs(),
    }
}

fn loopback(cycle_ms: u64, cycles: u64, busy_poll: bool) -> (PeerResult, Vec<u64>, u64, RunEnd) {
    let (listen, sensor) = (free_addr(), free_addr());
    let cfg = UdpConfig {
        robot_port: None,
        new_port_after: None,
        stop_frames: 0,
        listen,
        robot_ip: "127.0.0.1".parse().unwrap(),
        sensor_listen: Some(sensor),
        silence: Duration::from_millis(300),
        connect_timeout: Some(Duration::from_secs(10)),
        busy_poll,
    };
    let drv = std::thread::spawn(move || {
        let mut core = common::eq6_driver(
            cycle_ms,
            SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        );
        let stop = AtomicBool::new(false);
        let mut took = Vec::with_capacity(cycles as usize + 16);
        let mut records = 0u64;
        let end = run(&cfg, &mut core, &stop, &mut |e| {
            if let Event::Cycle(_, ns) = e {
                took.push(ns);
                records += 1;
            }
        })
        .unwrap();
        (took, records, end)
    });
    std::thread::sleep(Duration::from_millis(50));
    let p = peer(listen, sensor, cycle_ms, cycles);
    let (took, records, end) = drv.join().unwrap();
    (p, took, records, end)
}

#[test]
fn udp_loopback_settles_on_a_static_target_and_logs_every_cycle() {
    // Sleeping in recv and busy-polling: the same loop, ending on the robot's silence.
    for busy_poll in [false, true] {
        let (p, took, records, end) = loopback(12, 400, busy_poll);
        assert_eq!(end, RunEnd::RobotSilent, "busy_poll {busy_poll}");
        assert_eq!(records, 400, "every robot frame answered and logged");
        // A loaded CI machine may miss the odd deadline; the loop must still converge.
        assert!(p.late <= 8, "{} late of 400", p.late);
        assert!(p.final_error_m < 1e-4, "final error {} m", p.final_error_m);
        assert_eq!(took.len(), 400);
    }
}

/// The criterion, for an idle machine:
/// `cargo test --release -p outerloop-driver --test udp -- --ignored --nocapture`.
#[test]
#[ignore]
fn udp_loopback_10000_cycles_at_4_ms_without_late_replies() {
    let (p, mut took, records, _) = loopback(4, 10_000, false);
    took.sort_unstable();
    let q = |f: f64| took[((took.len() as f64 - 1.0) * f) as usize] as f64 * 1e-3;
    eprintln!(
        "{} cycles, {} late; driver compute µs p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}; final error {:.2e} m",
        records,
        p.late,
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0),
        p.final_error_m
    );
    assert_eq!(p.late, 0);
    assert_eq!(p.cycles, 10_000);
}

/// A robot at rest at Q0 sending `cycles` RSI frames from `sock` (IPOCs from `ipoc0`, 12 ms
/// apart, in lock-step: each waits for its answer); the frames answered.
fn frames_from(sock: &UdpSocket, driver: SocketAddr, ipoc0: u64, cycles: u64) -> u64 {
    let (mut rob, mut ans) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
    let mut answered = 0;
    for k in 0..cycles {
        let ipoc = ipoc0 + 12 * k;
        let n = RobotFrame {
            ipoc,
            actual_joints: Some(Q0),
            ..RobotFrame::default()
        }
        .encode(&mut rob)
        .unwrap();
        let sent = Instant::now();
        sock.send_to(&rob[..n], driver).unwrap();
        if await_answer(sock, ipoc, sent + Duration::from_millis(12), &mut ans)
            .unwrap()
            .is_some()
        {
            answered += 1;
        }
        wait_until(sent + Duration::from_millis(12));
    }
    answered
}

/// Issue 27, item 5: a restarted interface that sends from a new source port (abb_libegm
/// answers each datagram's source; a KRC is reported to take a new port per RSI session) is
/// adopted once the old port has fallen silent, and its frames start a new session; with
/// adoption off, or while the old port still sends, the new port stays foreign.
#[test]
fn a_new_source_port_is_adopted_after_the_old_one_falls_silent() {
    for (adopt, old_keeps_sending) in [(true, false), (false, false), (true, true)] {
        let listen = free_addr();
        let cfg = UdpConfig {
            robot_port: None,
            // With the old port still sending, a longer quiet time: a loaded test machine may
            // delay the old port's sender by a 100 ms, which is then a real silence.
            new_port_after: adopt.then_some(Duration::from_millis(if old_keeps_sending {
                500
            } else {
                100
            })),
            stop_frames: 0,
            listen,
            robot_ip: "127.0.0.1".parse().unwrap(),
            sensor_listen: None,
            silence: Duration::from_millis(400),
            connect_timeout: Some(Duration::from_secs(10)),
            busy_poll: false,
        };
        let drv = std::thread::spawn(move || {
            let mut core = common::eq6_driver(12, SensorWatchdog::off());
            let stop = AtomicBool::new(false);
            let mut adopted = 0;
            let end = run(&cfg, &mut core, &stop, &mut |e| {
                if let Event::NewPort { .. } = e {
                    adopted += 1;
                }
            })
            .unwrap();
            (end, adopted, core.stats().sessions)
        });
        std::thread::sleep(Duration::from_millis(50));
        let (a, b) = (
            UdpSocket::bind("127.0.0.1:0").unwrap(),
            UdpSocket::bind("127.0.0.1:0").unwrap(),
        );
        assert_eq!(frames_from(&a, listen, 1000, 50), 50);
        let from_b = if old_keeps_sending {
            // The old port goes on while the new one sends: interleaved, never adopted.
            let sender = std::thread::spawn(move || frames_from(&a, listen, 1000 + 600, 60));
            let n = frames_from(&b, listen, 900_000, 50);
            sender.join().unwrap();
            n
        } else {
            std::thread::sleep(Duration::from_millis(200));
            frames_from(&b, listen, 900_000, 60)
        };
        let (end, adopted, sessions) = drv.join().unwrap();
        let what = format!("adopt {adopt}, old keeps sending {old_keeps_sending}");
        assert_eq!(end, RunEnd::RobotSilent, "{what}");
        if adopt && !old_keeps_sending {
            assert_eq!(adopted, 1, "{what}");
            assert_eq!(sessions, 2, "{what}");
            // All but the few held while the new session is confirmed.
            assert!(from_b >= 50, "{what}: {from_b} of 60 answered");
        } else {
            assert_eq!(adopted, 0, "{what}");
            assert_eq!(from_b, 0, "{what}");
        }
    }
}
