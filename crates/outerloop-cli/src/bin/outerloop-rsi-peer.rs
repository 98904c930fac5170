//! `outerloop-rsi-peer`: a loopback robot that plays a KUKA controller with RSI for testing the
//! driver. It runs a scenario's simulated cell (position loop, camera or force sensor,
//! environment). Every cycle it sends `<Rob>` (AIPos, ASPos, IPOC, Delay) to the driver, waits
//! for `<Sen>` until the next cycle is due (judged by the kernel's receive stamp, so that its own
//! scheduling delays do not count against the driver), and applies `AK` to its session's start
//! pose. The sensor samples that arrive in the cycle go as `OLS1` messages to the driver's sensor
//! port. A late or missing answer keeps the previous correction and is counted; after
//! `--timeout` late answers in a row the peer stops, like RSI.
//!
//! Fault switches play what a real controller and its operator do: an RSI restart after the
//! robot was moved (`--restart-at`), `#RELATIVE` corrections (`--relative`), a spoofed frame
//! (`--spoof-at`), frames from another port (`--foreign-at`), an IPOC that counts frames
//! (`--ipoc-unit cycle`), a silent spell in the same session (`--stall-at`). With
//! `--stop-element` an answer carrying that element set ends the run as RSI_MOVECORR would.
//! The summary line reports, per run, the largest per-cycle change of the robot's command and
//! the largest excursion from the first start pose (degrees).

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use outerloop::control::SensorSample;
use outerloop::kinematics::Joints;
use outerloop_driver::RobotFrame;
use outerloop_driver::robots::kuka_rsi::MAX_DATAGRAM;
use outerloop_driver::sensors::ols1::{SensorMessage, Stamp};
use outerloop_driver::udp::{
    await_answer_frame, await_answer_with, enable_receive_stamps, wait_until,
};
use outerloop_sim::prelude::*;
use outerloop_sim::scenario::{PAPER_CABLE, Scenario};

#[derive(Parser)]
#[command(
    name = "outerloop-rsi-peer",
    version,
    about = "A simulated KUKA robot speaking RSI, for testing `outerloop drive`"
)]
struct Args {
    /// Scenario file (TOML); without it the built-in fig5_cable.toml. Its plant and sensors are
    /// simulated; its laws are not used.
    scenario: Option<PathBuf>,
    /// The driver's robot port.
    #[arg(long, default_value = "127.0.0.1:49152")]
    driver: SocketAddr,
    /// The driver's sensor port (`none`: send no sensor messages).
    #[arg(long, default_value = "127.0.0.1:49153")]
    sensor: String,
    /// Cycles to run (default: the scenario's duration).
    #[arg(allow_hyphen_values = true, long)]
    cycles: Option<u64>,
    /// Late answers in a row after which the peer stops (RSI's Timeout).
    #[arg(allow_hyphen_values = true, long, default_value_t = 100)]
    timeout: u32,
    /// Write the trajectory (k, t_s, q_actual, q_command, late, error_m: the task's
    /// ground-truth error) as CSV here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// What one IPOC tick is: `ms` (a KRC) or `cycle` (kuka_experimental's simulator).
    #[arg(long, default_value = "ms")]
    ipoc_unit: String,
    /// Apply AK as increments to the last command (RSI_ON #RELATIVE) instead of absolute.
    #[arg(long)]
    relative: bool,
    /// Do not send ASPos.
    #[arg(long)]
    no_aspos: bool,
    /// Switch RSI off at this cycle for `--restart-gap-ms`, with the robot moved by
    /// `--restart-move-deg` on A1 meanwhile, then on again (new session: new start pose, Delay 0).
    #[arg(allow_hyphen_values = true, long)]
    restart_at: Option<u64>,
    /// The silent time of the restart, ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 500)]
    restart_gap_ms: u64,
    /// How far the operator moves A1 while RSI is off, deg.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
    restart_move_deg: f64,
    /// At this cycle send one extra frame, IPOC + 100 cycles and all joints + 5°.
    #[arg(allow_hyphen_values = true, long)]
    spoof_at: Option<u64>,
    /// From this cycle on, for 20 cycles, send an extra frame from another port (IPOC + 50
    /// cycles); answers to it are counted.
    #[arg(allow_hyphen_values = true, long)]
    foreign_at: Option<u64>,
    /// Fall silent at this cycle for `--stall-ms` without leaving the session (the robot holds
    /// the last correction; Delay counts the missing answers).
    #[arg(allow_hyphen_values = true, long)]
    stall_at: Option<u64>,
    /// The silent time, ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 200)]
    stall_ms: u64,
    /// At this cycle send a malformed robot message instead of the frame (RSI: cut XML, EGM:
    /// bytes that are no protobuf, UR: a data package of another recipe); the driver must not
    /// answer it and go on with the next.
    #[arg(allow_hyphen_values = true, long)]
    malformed_at: Option<u64>,
    /// With `--protocol ur`: the URScript program ends at this cycle (its reverse connection
    /// closes; RTDE streams on until the end).
    #[arg(allow_hyphen_values = true, long)]
    script_ends_at: Option<u64>,
    /// With `--protocol ur`: the program stops at this cycle while its script stays connected
    /// and RTDE streams on (`runtime_state` STOPPED from then on).
    #[arg(allow_hyphen_values = true, long)]
    program_stops_at: Option<u64>,
    /// An answer with this element set to 1 ends the run (RSI_MOVECORR returns).
    #[arg(long)]
    stop_element: Option<String>,
    /// The protocol: `rsi` (KUKA) or `egm` (ABB EGM joint mode: `EgmRobot` with the measured
    /// and planned joints, EGM running, `tm` the IPOC in ms; the answers' absolute set-points
    /// applied).
    #[arg(long, default_value = "rsi")]
    protocol: String,
    /// With `--protocol ur`: where this peer's RTDE server listens (the driver connects to
    /// it); `--driver` is then the driver's reverse port, which the peer's "URScript" connects
    /// to once the RTDE stream has started.
    #[arg(long, default_value = "127.0.0.1:30004")]
    rtde_listen: SocketAddr,
    /// Also publish every sensor sample on this ROS 2 topic (DDS on loopback, domain 0) at
    /// its arrival instant, as a detector or F/T node would: `geometry_msgs/msg/PointStamped`
    /// with the object in the sensor frame (the negative of the reading) for a camera,
    /// `WrenchStamped` for a force sensor, stamped with the capture instant on the sensor
    /// clock below. Lost detections are not published. Not with `--restart-at`/`--stall-at`.
    #[arg(long)]
    ros2_topic: Option<String>,
    /// The sensor clock's offset from this PC's real-time clock, ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
    ros2_clock_offset_ms: f64,
    /// The sensor clock's drift against this PC's, ppm (positive: it runs fast).
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
    ros2_clock_drift_ppm: f64,
    /// The messages' `header.frame_id`.
    #[arg(long, default_value = "sensor")]
    ros2_frame: String,
    /// Stop publishing from this cycle on (the topic falls silent; the robot runs on).
    #[arg(allow_hyphen_values = true, long)]
    ros2_silent_at: Option<u64>,
}

/// The peer's sensor node: publishes samples at their arrival instants from its own thread.
#[cfg(feature = "ros2")]
mod ros2_node {
    use std::sync::mpsc::{Sender, channel};
    use std::time::Instant;

    use anyhow::Result;
    use outerloop::control::Reading;
    use outerloop_ros2::Bridge;
    use outerloop_ros2::msg::{self, MsgType};

    /// Sends `(due, stamp_ns, reading)` to the publishing thread.
    pub fn start(topic: &str, frame: &str, force: bool) -> Result<Sender<(Instant, i64, Reading)>> {
        let mut b = Bridge::new(0, std::net::IpAddr::from([127, 0, 0, 1]), "peer_sensor")
            .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
        let (tx, rx) = channel::<(Instant, i64, Reading)>();
        let frame = frame.to_owned();
        let header = move |ns: i64| msg::Header {
            stamp: msg::Time::from_ns(ns),
            frame_id: frame.clone(),
        };
        let v = |x: f64, y: f64, z: f64| msg::Vector3 { x, y, z };
        if force {
            let p = b
                .advertise::<msg::WrenchStamped>(topic, MsgType::WrenchStamped)
                .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
            std::thread::spawn(move || {
                let _keep = b;
                for (due, stamp, r) in rx {
                    outerloop_driver::udp::wait_until(due);
                    if let Reading::Wrench(w) = r {
                        let _ = p.publish(msg::WrenchStamped {
                            header: header(stamp),
                            wrench: msg::Wrench {
                                force: v(w[0], w[1], w[2]),
                                torque: v(w[3], w[4], w[5]),
                            },
                        });
                    }
                }
            });
        } else {
            let p = b
                .advertise::<msg::PointStamped>(topic, MsgType::PointStamped)
                .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
            std::thread::spawn(move || {
                let _keep = b;
                for (due, stamp, r) in rx {
                    outerloop_driver::udp::wait_until(due);
                    if let Reading::Position { s, .. } = r {
                        let _ = p.publish(msg::PointStamped {
                            header: header(stamp),
                            point: v(-s.x, -s.y, -s.z),
                        });
                    }
                }
            });
        }
        Ok(tx)
    }
}

/// The controller side of UR's RTDE and reverse interface.
mod ur_peer {
    use std::io::{Read, Write};
    use std::net::{SocketAddr, TcpListener, TcpStream};
    use std::time::{Duration, Instant};

    use anyhow::{Context, Result};
    use outerloop::kinematics::Joints;
    use outerloop_driver::robots::ur;

    /// The two connections.
    pub struct Link {
        rtde: TcpStream,
        reverse: TcpStream,
        recipe: u8,
        buf: [u8; 256],
        /// The driver closed RTDE (it ended).
        pub driver_gone: bool,
        /// The program stopped (`runtime_state` STOPPED is streamed from now on).
        pub stopped: bool,
    }

    impl Link {
        /// Serves RTDE's handshake on `listen`, then connects to the driver's reverse port.
        pub fn open(listen: SocketAddr, reverse: SocketAddr, cycle_ms: u64) -> Result<Self> {
            let l = TcpListener::bind(listen).with_context(|| format!("--rtde-listen {listen}"))?;
            let (mut rtde, _) = l.accept().context("RTDE accept")?;
            rtde.set_nodelay(true)?;
            let recipe = ur::serve_handshake(&mut rtde, 1000.0 / cycle_ms as f64)
                .context("RTDE handshake")?;
            // The program starts: the script connects back.
            let deadline = Instant::now() + Duration::from_secs(30);
            let reverse = loop {
                match TcpStream::connect(reverse) {
                    Ok(s) => break s,
                    Err(_) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(20))
                    }
                    Err(e) => return Err(e).context(format!("reverse port {reverse}")),
                }
            };
            reverse.set_nodelay(true)?;
            // The program's own start-up before its first servoj (the driver meanwhile reads
            // and drops the RTDE stream while it waits for this connection).
            std::thread::sleep(Duration::from_millis(100));
            Ok(Link {
                rtde,
                reverse,
                recipe,
                buf: [0; 256],
                driver_gone: false,
                stopped: false,
            })
        }

        /// Sends the cycle's state (RTDE timestamp = `ipoc` ms).
        pub fn send_state(&mut self, ipoc: u64, q: &Joints, target: &Joints) -> Result<()> {
            let n = ur::encode_state(
                &ur::State {
                    recipe: self.recipe,
                    timestamp: ipoc as f64 * 1e-3,
                    actual_q: *q,
                    target_q: *target,
                    robot_mode: ur::ROBOT_MODE_RUNNING,
                    safety_mode: 1,
                    runtime_state: if self.stopped {
                        ur::RUNTIME_STOPPED
                    } else {
                        ur::RUNTIME_PLAYING
                    },
                },
                &mut self.buf,
            )?;
            match self.rtde.write_all(&self.buf[..n]) {
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::BrokenPipe
                            | std::io::ErrorKind::ConnectionReset
                            | std::io::ErrorKind::ConnectionAborted
                    ) =>
                {
                    self.driver_gone = true;
                    Ok(())
                }
                r => Ok(r?),
            }
        }

        /// The program stops: the script's connection closes.
        pub fn end_script(&mut self) {
            let _ = self.reverse.shutdown(std::net::Shutdown::Both);
        }

        /// A data package of a recipe the driver did not set up.
        pub fn send_foreign_recipe(&mut self, ipoc: u64) -> Result<()> {
            let recipe = self.recipe;
            self.recipe = recipe.wrapping_add(1);
            let r = self.send_state(ipoc, &[0.0; 6], &[0.0; 6]);
            self.recipe = recipe;
            r
        }

        /// The newest set-point that came by `deadline` (and whether its mode is IDLE).
        pub fn await_command(&mut self, deadline: Instant) -> Result<Option<(Joints, bool)>> {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.reverse.set_read_timeout(Some(left))?;
            let mut m = [0u8; ur::REVERSE_LEN];
            match self.reverse.read_exact(&mut m) {
                // One set-point per state sent: the answer of this cycle is in.
                Ok(()) => {
                    let c = ur::decode_command(&m)?;
                    Ok(Some((c.q, c.mode == ur::MODE_IDLE)))
                }
                // Late, or the script's connection gone (ended by --script-ends-at).
                Err(e)
                    if outerloop_driver::udp::is_timeout(&e)
                        || matches!(
                            e.kind(),
                            std::io::ErrorKind::UnexpectedEof
                                | std::io::ErrorKind::ConnectionReset
                                | std::io::ErrorKind::NotConnected
                        ) =>
                {
                    Ok(None)
                }
                Err(e) => Err(e.into()),
            }
        }
    }
}

/// Encodes `f` as the protocol's robot message.
fn encode_robot(egm: bool, f: &RobotFrame, ticks: u64, buf: &mut [u8]) -> Result<usize> {
    if !egm {
        return Ok(f.encode(buf)?);
    }
    use outerloop_driver::robots::abb_egm as egm;
    Ok(egm::encode_robot(
        &egm::RobotMessage {
            seqno: Some((f.ipoc / ticks.max(1)) as u32),
            tm_ms: Some(f.ipoc as u32),
            mtype: egm::MessageType::Data,
            feedback: f.actual_joints,
            planned: f.setpoint_joints,
            motor_state: egm::MOTORS_ON,
            mci_state: egm::MCI_RUNNING,
            ..egm::RobotMessage::default()
        },
        buf,
    )?)
}

/// IPOC of the first frame.
const IPOC0: u64 = 1_000_000;

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn deg(v: f64) -> f64 {
    v.to_degrees()
}

fn run(a: Args) -> Result<()> {
    let (scenario, file) = match &a.scenario {
        Some(p) => (Scenario::load(p)?, p.display().to_string()),
        None => (
            Scenario::parse(PAPER_CABLE, "<built-in fig5_cable.toml>")?,
            "<built-in fig5_cable.toml>".to_owned(),
        ),
    };
    let ipoc_per_cycle_ms = match a.ipoc_unit.as_str() {
        "ms" => true,
        "cycle" => false,
        other => anyhow::bail!("--ipoc-unit {other}: must be ms or cycle"),
    };
    let (egm, ur) = match a.protocol.as_str() {
        "rsi" => (false, false),
        "egm" => (true, false),
        "ur" => (false, true),
        other => anyhow::bail!("--protocol {other}: must be rsi, egm or ur"),
    };
    if egm || ur {
        // RSI's own switches mean nothing to EGM and UR.
        for (set, flag) in [
            (a.relative, "--relative"),
            (a.no_aspos, "--no-aspos"),
            (a.stop_element.is_some(), "--stop-element"),
            (!ipoc_per_cycle_ms, "--ipoc-unit cycle"),
            (ur && a.spoof_at.is_some(), "--spoof-at"),
            (ur && a.foreign_at.is_some(), "--foreign-at"),
        ] {
            if set {
                anyhow::bail!("{flag} is RSI's: not with --protocol {}", a.protocol);
            }
        }
    }
    let built = scenario.build(&file)?;
    let sim = built.sim;
    let cycle_ms = (sim.plant.cycle_ns / 1_000_000) as u64;
    let ticks = if ipoc_per_cycle_ms { cycle_ms } else { 1 };
    let cycles = a.cycles.unwrap_or(sim.cycles());
    let sensor: Option<SocketAddr> = match a.sensor.as_str() {
        "none" => None,
        s => Some(s.parse().with_context(|| format!("--sensor {s}"))?),
    };
    let sock = UdpSocket::bind("127.0.0.1:0").context("robot socket")?;
    enable_receive_stamps(&sock).context("robot socket: kernel receive stamps")?;
    let other = UdpSocket::bind("127.0.0.1:0").context("second robot socket")?;
    other.set_nonblocking(true)?;
    let cam = UdpSocket::bind("127.0.0.1:0").context("sensor socket")?;
    // UR: the controller's RTDE server, then the URScript program's reverse connection.
    let mut ur_link = if ur {
        Some(ur_peer::Link::open(a.rtde_listen, a.driver, cycle_ms)?)
    } else {
        None
    };
    let mut out = match &a.out {
        Some(p) => Some(csv::Writer::from_path(p).with_context(|| p.display().to_string())?),
        None => None,
    };
    if let Some(w) = out.as_mut() {
        let mut h = vec!["k".to_owned(), "t_s".to_owned()];
        for p in ["q_actual", "q_command"] {
            h.extend((1..=6).map(|j| format!("{p}_a{j}_rad")));
        }
        h.push("late".to_owned());
        h.push("error_m".to_owned());
        w.write_record(&h)?;
    }
    let mut stepper = sim.stepper();
    #[cfg(feature = "ros2")]
    let ros2 = match &a.ros2_topic {
        Some(t) => {
            if a.restart_at.is_some() || a.stall_at.is_some() {
                anyhow::bail!("--ros2-topic: not with --restart-at or --stall-at");
            }
            let force = matches!(
                sim.sensors.get(sim.task.sensor),
                Some(outerloop_sim::sensor::SensorConfig::Force(_))
            );
            Some(ros2_node::start(t, &a.ros2_frame, force)?)
        }
        None => None,
    };
    #[cfg(not(feature = "ros2"))]
    if a.ros2_topic.is_some() {
        anyhow::bail!("--ros2-topic: this peer was built without the ros2 feature");
    }
    #[cfg(feature = "ros2")]
    let mut published: std::collections::HashSet<(usize, i64)> = Default::default();
    let (mut rob, mut sen, mut msg) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM], [0u8; 256]);
    let first_start: Joints = stepper.actual();
    let mut start = first_start;
    let mut command = start;
    let (mut late_total, mut late_run, mut late_sends, mut delay) = (0u32, 0u32, 0u32, 0u32);
    let (mut max_step, mut max_excursion) = ([0.0f64; 6], 0.0f64);
    let (mut foreign_answers, mut sessions, mut stopped_by_element) = (0u32, 1u32, false);
    let mut session_first = true;
    let period = Duration::from_millis(cycle_ms);
    let t0 = Instant::now();
    // The real-time clock at t0 (the sensor clock's reference).
    #[cfg(feature = "ros2")]
    let wall0 = std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64);
    let mut samples: Vec<SensorSample> = Vec::with_capacity(64);
    // Time shift of the wall clock after silent spells, cycles.
    let mut silent_cycles = 0u64;
    let mut k_sent = 0u64;
    for k in 0..cycles {
        // RSI off, operator moves the robot, RSI on: a new session.
        if a.restart_at == Some(k) || a.stall_at == Some(k) {
            let restart = a.restart_at == Some(k);
            let gap_ms = if restart {
                a.restart_gap_ms
            } else {
                a.stall_ms
            };
            let n = (gap_ms / cycle_ms).max(1);
            let from = command;
            let mut to = from;
            if restart {
                to[0] += a.restart_move_deg.to_radians();
            }
            for _ in 0..n {
                let _ = stepper.input();
                stepper.advance(&from);
            }
            if restart {
                // The operator moved the robot; it stands at rest there when RSI comes on.
                stepper.rest_at(&to);
                start = to;
                command = to;
                delay = 0;
                sessions += 1;
                session_first = true;
            } else {
                delay += n as u32;
            }
            silent_cycles += n;
            wait_until(t0 + period * (k + silent_cycles) as u32);
        }
        let due = t0 + period * (k + silent_cycles) as u32;
        wait_until(due);
        let input = stepper.input();
        let t_k = input.t_ns;
        let measured = input.q_actual;
        samples.clear();
        samples.extend_from_slice(input.samples);
        let q = measured.unwrap_or_else(|| stepper.actual());
        let ipoc = IPOC0 + (k + silent_cycles) * ticks;
        #[cfg(feature = "ros2")]
        if let Some(tx) = &ros2
            && a.ros2_silent_at.is_none_or(|s| k < s)
        {
            // Each sample once, at its arrival instant (the ones arriving before the next cycle
            // are known now), stamped on the sensor clock.
            let next = t_k + sim.plant.cycle_ns;
            let due: Vec<SensorSample> = samples
                .iter()
                .chain(stepper.in_flight().filter(|s| s.arrival_ns <= next))
                .copied()
                .collect();
            for s in due {
                if matches!(s.reading, outerloop::control::Reading::Lost)
                    || !published.insert((s.sensor, s.capture_ns))
                {
                    continue;
                }
                let stamp = wall0
                    + (a.ros2_clock_offset_ms * 1e6) as i64
                    + (s.capture_ns as f64 * (1.0 + a.ros2_clock_drift_ppm * 1e-6)) as i64;
                let at = t0 + Duration::from_nanos(s.arrival_ns.max(0) as u64);
                let _ = tx.send((at, stamp, s.reading));
            }
        }
        if let Some(addr) = sensor {
            for s in &samples {
                // Stamped on the robot's clock, as a camera triggered by the controller would be.
                let m = SensorMessage {
                    sensor: s.sensor,
                    stamp: Stamp::Ipoc(
                        IPOC0 as f64
                            + s.capture_ns as f64 / sim.plant.cycle_ns as f64 * ticks as f64,
                    ),
                    reading: s.reading,
                };
                // Lost detections are sent too: the driver counts them.
                let n = m.encode(&mut msg)?;
                cam.send_to(&msg[..n], addr)?;
            }
        }
        if a.spoof_at == Some(k) {
            let n = encode_robot(
                egm,
                &RobotFrame {
                    ipoc: ipoc + 100 * ticks,
                    actual_joints: Some(q.map(|v| v + 5f64.to_radians())),
                    delay: Some(delay),
                    ..RobotFrame::default()
                },
                ticks,
                &mut rob,
            )?;
            sock.send_to(&rob[..n], a.driver)?;
        }
        if a.foreign_at.is_some_and(|f| (f..f + 20).contains(&k)) {
            let n = encode_robot(
                egm,
                &RobotFrame {
                    ipoc: ipoc + 50 * ticks,
                    actual_joints: Some(q),
                    delay: Some(delay),
                    ..RobotFrame::default()
                },
                ticks,
                &mut rob,
            )?;
            other.send_to(&rob[..n], a.driver)?;
        }
        while let Ok((_, _)) = other.recv_from(&mut sen) {
            foreign_answers += 1;
        }
        let n = encode_robot(
            egm,
            &RobotFrame {
                ipoc,
                actual_joints: Some(q),
                setpoint_joints: (!a.no_aspos).then_some(command),
                delay: Some(delay),
                ..RobotFrame::default()
            },
            ticks,
            &mut rob,
        )?;
        // The driver has one period from when the frame left (the instant is taken just before
        // sending, so that a stall of this process after the send counts against the driver);
        // a frame this peer sent late (its own scheduling) is counted apart.
        let sent = Instant::now();
        let malformed = a.malformed_at == Some(k);
        match ur_link.as_mut() {
            Some(l) if malformed => l.send_foreign_recipe(ipoc)?,
            Some(l) => l.send_state(ipoc, &q, &command)?,
            None if malformed => {
                let cut: &[u8] = if egm { &[0xff; 16] } else { b"<Rob><IPOC>12" };
                sock.send_to(cut, a.driver)?;
            }
            None => {
                sock.send_to(&rob[..n], a.driver)?;
            }
        }
        if ur_link.as_ref().is_some_and(|l| l.driver_gone) {
            eprintln!("the driver closed RTDE at cycle {k}");
            break;
        }
        k_sent += 1;
        if sent > due + period / 4 {
            late_sends += 1;
        }
        if let Some(l) = ur_link.as_mut()
            && a.script_ends_at == Some(k)
        {
            l.end_script();
        }
        if let Some(l) = ur_link.as_mut()
            && a.program_stops_at == Some(k)
        {
            l.stopped = true;
        }
        let answer = if let Some(l) = ur_link.as_mut() {
            // The script applies the newest set-point of the cycle; IDLE ends the program.
            l.await_command(sent + period)?.map(|(q, idle)| {
                if idle {
                    stopped_by_element = true;
                }
                (std::array::from_fn(|j| q[j] - start[j]), false)
            })
        } else if egm {
            await_answer_with(&sock, sent + period, &mut sen, |b| {
                match outerloop_driver::robots::abb_egm::decode_sensor(b) {
                    // An absolute set-point: as AK relative to the session's start.
                    Ok(m) if u64::from(m.tm_ms) == ipoc => m
                        .joints
                        .map(|q| (std::array::from_fn(|j| q[j] - start[j]), false)),
                    _ => None,
                }
            })?
        } else {
            await_answer_frame(&sock, ipoc, sent + period, &mut sen)?
        };
        let got = answer.is_some();
        if let Some((ak, stop)) = answer {
            let before = command;
            command = if a.relative {
                std::array::from_fn(|j| command[j] + ak[j])
            } else {
                std::array::from_fn(|j| start[j] + ak[j])
            };
            if !session_first {
                for j in 0..6 {
                    max_step[j] = max_step[j].max(deg((command[j] - before[j]).abs()));
                }
            }
            session_first = false;
            if stop && a.stop_element.is_some() {
                stopped_by_element = true;
            }
        }
        for j in 0..6 {
            max_excursion = max_excursion.max(deg((q[j] - first_start[j]).abs()));
        }
        if got {
            late_run = 0;
        } else {
            late_total += 1;
            late_run += 1;
            delay += 1;
        }
        if let Some(w) = out.as_mut() {
            let mut r = vec![k.to_string(), format!("{:.6}", t_k as f64 * 1e-9)];
            r.extend(q.iter().chain(&command).map(|v| format!("{v:.12}")));
            r.push(u8::from(!got).to_string());
            // The ground truth at the true pose of this cycle (the robot's report may be noisy).
            let x = sim.robot.forward(&stepper.actual());
            r.push(format!("{:.9}", sim.error_at(t_k, &x)));
            w.write_record(&r)?;
        }
        if stopped_by_element {
            if ur {
                eprintln!("the script ended on the driver's IDLE at cycle {k}");
            } else {
                eprintln!("RSI_MOVECORR ended by the stop element at cycle {k}");
            }
            break;
        }
        if late_run >= a.timeout {
            eprintln!(
                "stopping after {} late answers in a row (cycle {k})",
                late_run
            );
            break;
        }
        stepper.advance(&command);
    }
    if let Some(w) = out.as_mut() {
        w.flush()?;
    }
    println!(
        "{k_sent} cycles of {cycle_ms} ms, {late_total} late or missing answers; \
         {late_sends} frames sent more than a quarter cycle late by this peer; \
         sessions {sessions}; max command step {} deg; max excursion {max_excursion:.3} deg; \
         foreign answers {foreign_answers}; stopped by element {stopped_by_element}",
        max_step.map(|v| format!("{v:.4}")).join(" ")
    );
    Ok(())
}
