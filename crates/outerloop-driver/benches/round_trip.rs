//! `rsi_round_trip`: one `<Rob>` → `<Sen>` exchange over loopback UDP with the driver
//! (`udp::run` + `DriverCore` with the eq. 6 law) in another thread, as the robot sees it.
//! Criterion reports the typical time; afterwards 20,000 timed round trips give p50, p99 and
//! p99.9 (printed), since the tail matters for a cycle deadline. Three times: RSI with the driver
//! sleeping in `recv`, RSI busy-polling its socket, and ABB EGM (`EgmRobot` → `EgmSensor`,
//! sleeping in `recv`) on the same driver core. `ur_round_trip`: a UR RTDE data package →
//! reverse-interface set-point, over loopback TCP (`ur::run`), the bench playing the
//! controller and its URScript program.

use std::net::UdpSocket;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};

use outerloop::safety::SensorWatchdog;
use outerloop_driver::RobotFrame;
use outerloop_driver::robots::abb_egm as egm;
use outerloop_driver::robots::kuka_rsi::MAX_DATAGRAM;
use outerloop_driver::udp::{UdpConfig, await_answer, await_answer_with, run};

#[path = "../tests/common/mod.rs"]
mod common;

use common::Q0;

fn start_driver(busy_poll: bool, egm: bool) -> std::net::SocketAddr {
    let listen = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    std::thread::spawn(move || {
        // A sensorless bench: a long prediction window keeps the law running.
        let protocol: Option<Box<dyn outerloop_driver::robots::Protocol>> =
            egm.then(|| Box::new(outerloop_driver::robots::abb_egm::Egm::new(4)) as _);
        let mut core = common::eq6_driver_over(
            protocol,
            4,
            SensorWatchdog::new(1_000_000_000, 1_000_000_000_000).unwrap(),
        );
        let cfg = UdpConfig {
            new_port_after: None,
            robot_port: None,
            stop_frames: 0,
            listen,
            robot_ip: "127.0.0.1".parse().unwrap(),
            sensor_listen: None,
            silence: Duration::from_secs(2),
            connect_timeout: Some(Duration::from_secs(30)),
            busy_poll,
        };
        let stop = AtomicBool::new(false);
        let _ = run(&cfg, &mut core, &stop, &mut |_| {});
    });
    std::thread::sleep(Duration::from_millis(100));
    listen
}

/// Criterion's typical time of `exchange` (which must succeed), then p50, p99, p99.9 and the
/// largest of 20,000 timed exchanges, printed.
fn measure(c: &mut Criterion, name: &str, exchange: &mut dyn FnMut() -> bool) {
    c.bench_function(name, |b| b.iter(|| assert!(exchange())));
    let mut t: Vec<f64> = (0..20_000)
        .map(|_| {
            let s = Instant::now();
            assert!(exchange());
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    let q = |f: f64| t[((t.len() - 1) as f64 * f) as usize];
    println!(
        "{name} over 20,000 exchanges: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    );
}

/// Criterion's typical time, then the tail over 20,000 exchanges, with the driver sleeping in
/// `recv` or busy-polling.
fn round_trip(c: &mut Criterion) {
    for (name, busy_poll, egm) in [
        ("rsi_round_trip", false, false),
        ("rsi_round_trip_busy_poll", true, false),
        ("egm_round_trip", false, true),
    ] {
        let driver = start_driver(busy_poll, egm);
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut rob, mut sen) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
        let mut ipoc = 1000u64;
        let mut exchange = |ipoc: u64| {
            let deadline = Instant::now() + Duration::from_millis(100);
            if egm {
                let n = egm::encode_robot(
                    &egm::RobotMessage {
                        seqno: Some(ipoc as u32),
                        tm_ms: Some(ipoc as u32),
                        mtype: egm::MessageType::Data,
                        feedback: Some(Q0),
                        motor_state: egm::MOTORS_ON,
                        mci_state: egm::MCI_RUNNING,
                        ..egm::RobotMessage::default()
                    },
                    &mut rob,
                )
                .unwrap();
                sock.send_to(&rob[..n], driver).unwrap();
                return await_answer_with(&sock, deadline, &mut sen, |b| {
                    egm::decode_sensor(b)
                        .ok()
                        .filter(|m| u64::from(m.tm_ms) == ipoc)
                })
                .unwrap()
                .is_some();
            }
            let n = RobotFrame {
                ipoc,
                actual_joints: Some(Q0),
                ..RobotFrame::default()
            }
            .encode(&mut rob)
            .unwrap();
            sock.send_to(&rob[..n], driver).unwrap();
            await_answer(&sock, ipoc, deadline, &mut sen)
                .unwrap()
                .is_some()
        };
        measure(c, name, &mut || {
            ipoc += 4;
            exchange(ipoc)
        });
        // The busy-polling driver thread ends with the robot's silence (2 s).
        std::thread::sleep(Duration::from_millis(2100));
    }
}

/// The UR exchange: the bench serves RTDE (and connects as the script); the driver thread
/// connects, negotiates, and answers each data package on the reverse connection.
fn ur_round_trip(c: &mut Criterion) {
    use outerloop_driver::robots::ur;
    use std::io::{Read, Write};
    let rtde = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let rtde_addr = rtde.local_addr().unwrap();
    let reverse = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    std::thread::spawn(move || {
        let (stream, recipe) = ur::connect_rtde(rtde_addr, 500.0, Duration::from_secs(10)).unwrap();
        let mut core = common::eq6_driver_over(
            Some(Box::new(ur::Ur {
                recipe,
                read_timeout_ms: 20,
            })),
            2,
            SensorWatchdog::new(1_000_000_000, 1_000_000_000_000).unwrap(),
        );
        let cfg = ur::UrConfig {
            rtde: rtde_addr,
            reverse_listen: reverse,
            sensor_listen: None,
            frequency_hz: 500.0,
            silence: Duration::from_secs(2),
            connect_timeout: Duration::from_secs(30),
            stop_frames: 0,
        };
        let stop = AtomicBool::new(false);
        let _ = ur::run(&cfg, stream, &mut core, &stop, None, &mut |_| {});
    });
    let (mut state, _) = rtde.accept().unwrap();
    state.set_nodelay(true).unwrap();
    let recipe = ur::serve_handshake(&mut state, 500.0).unwrap();
    let mut script = loop {
        match std::net::TcpStream::connect(reverse) {
            Ok(s) => break s,
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    };
    script.set_nodelay(true).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let (mut pkg, mut answer) = ([0u8; 256], [0u8; ur::REVERSE_LEN]);
    let mut t_ms = 1000u64;
    let mut exchange = |t_ms: u64| {
        let n = ur::encode_state(
            &ur::State {
                recipe,
                timestamp: t_ms as f64 * 1e-3,
                actual_q: Q0,
                target_q: Q0,
                robot_mode: ur::ROBOT_MODE_RUNNING,
                safety_mode: 1,
                runtime_state: ur::RUNTIME_PLAYING,
            },
            &mut pkg,
        )
        .unwrap();
        state.write_all(&pkg[..n]).unwrap();
        script.read_exact(&mut answer).unwrap();
        ur::decode_command(&answer).unwrap().mode == ur::MODE_SERVOJ
    };
    measure(c, "ur_round_trip", &mut || {
        t_ms += 2;
        exchange(t_ms)
    });
}

criterion_group!(benches, round_trip, ur_round_trip);
criterion_main!(benches);
