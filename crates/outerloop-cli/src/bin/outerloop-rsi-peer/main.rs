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

#[cfg(feature = "ros2")]
mod ros2_node;

mod ur_peer;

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

/// The protocol switches of `a`: (IPOC counts milliseconds, EGM, UR), refusing RSI's own
/// switches with another protocol.
fn protocol_modes(a: &Args) -> Result<(bool, bool, bool)> {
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
    Ok((ipoc_per_cycle_ms, egm, ur))
}

/// The `--out` log with its header, if asked for.
fn log_writer(a: &Args) -> Result<Option<csv::Writer<std::fs::File>>> {
    let Some(p) = &a.out else {
        return Ok(None);
    };
    let mut w = csv::Writer::from_path(p).with_context(|| p.display().to_string())?;
    let mut h = vec!["k".to_owned(), "t_s".to_owned()];
    for p in ["q_actual", "q_command"] {
        h.extend((1..=6).map(|j| format!("{p}_a{j}_rad")));
    }
    h.push("late".to_owned());
    h.push("error_m".to_owned());
    w.write_record(&h)?;
    Ok(Some(w))
}

/// What the robot's session holds between cycles.
struct Session {
    /// Joints at the session's start (AK is relative to them).
    start: Joints,
    /// The command the robot follows.
    command: Joints,
    /// Late or missing answers counted in the frame's Delay.
    delay: u32,
    /// Sessions so far.
    sessions: u32,
    /// No answer taken in this session yet.
    first: bool,
}

impl Session {
    /// Takes the answer `ak` (AK relative to the session's start, or to the last command with
    /// `relative`, as a controller in #RELATIVE adds it up) and notes the step in `max_step`
    /// (deg; the first answer of a session is not a step).
    fn take(&mut self, ak: &Joints, relative: bool, max_step: &mut [f64; 6]) {
        let before = self.command;
        self.command = if relative {
            std::array::from_fn(|j| self.command[j] + ak[j])
        } else {
            std::array::from_fn(|j| self.start[j] + ak[j])
        };
        if !self.first {
            for j in 0..6 {
                max_step[j] = max_step[j].max(deg((self.command[j] - before[j]).abs()));
            }
        }
        self.first = false;
    }
}

/// Sends the cycle's frame to the driver: UR's RTDE state (`q`, the command) or the encoded
/// RSI/EGM `frame`; without one (`--malformed-at`) a frame the driver cannot read.
fn send_frame(
    ur_link: Option<&mut ur_peer::Link>,
    egm: bool,
    sock: &UdpSocket,
    driver: SocketAddr,
    ipoc: u64,
    (q, command): (&Joints, &Joints),
    frame: Option<&[u8]>,
) -> Result<()> {
    match (ur_link, frame) {
        (Some(l), None) => l.send_foreign_recipe(ipoc)?,
        (Some(l), Some(_)) => l.send_state(ipoc, q, command)?,
        (None, None) => {
            let cut: &[u8] = if egm { &[0xff; 16] } else { b"<Rob><IPOC>12" };
            sock.send_to(cut, driver)?;
        }
        (None, Some(f)) => {
            sock.send_to(f, driver)?;
        }
    }
    Ok(())
}

/// RSI off for `--restart-at` (the operator moves A1 by `--restart-move-deg`, a new session
/// starts at rest there) or the controller silent for `--stall-at`: the plant runs on the last
/// command for the gap. Returns the gap in cycles.
fn gap(
    a: &Args,
    k: u64,
    cycle_ms: u64,
    stepper: &mut outerloop_sim::runner::Stepper<'_>,
    s: &mut Session,
) -> u64 {
    let restart = a.restart_at == Some(k);
    let gap_ms = if restart {
        a.restart_gap_ms
    } else {
        a.stall_ms
    };
    let n = (gap_ms / cycle_ms).max(1);
    let from = s.command;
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
        s.start = to;
        s.command = to;
        s.delay = 0;
        s.sessions += 1;
        s.first = true;
    } else {
        s.delay += n as u32;
    }
    n
}

/// The cycle's sensor samples as OLS1 datagrams to `addr`, stamped on the robot's clock (as a
/// camera triggered by the controller would be); lost detections too (the driver counts them).
fn send_samples(
    cam: &UdpSocket,
    addr: SocketAddr,
    samples: &[SensorSample],
    cycle_ns: i64,
    ticks: u64,
    msg: &mut [u8],
) -> Result<()> {
    for s in samples {
        let m = SensorMessage {
            sensor: s.sensor,
            stamp: Stamp::Ipoc(IPOC0 as f64 + s.capture_ns as f64 / cycle_ns as f64 * ticks as f64),
            reading: s.reading,
        };
        let n = m.encode(msg)?;
        cam.send_to(&msg[..n], addr)?;
    }
    Ok(())
}

/// The test's stray frames of cycle `k`: a spoofed frame (`--spoof-at`: 5° off, a far IPOC) on
/// the robot's socket and 20 frames from a foreign port (`--foreign-at`).
#[allow(clippy::too_many_arguments)]
fn send_strays(
    a: &Args,
    k: u64,
    egm: bool,
    (ipoc, ticks): (u64, u64),
    q: &Joints,
    delay: u32,
    (sock, other): (&UdpSocket, &UdpSocket),
    rob: &mut [u8],
) -> Result<()> {
    let frame = |ipoc, q| RobotFrame {
        ipoc,
        actual_joints: Some(q),
        delay: Some(delay),
        ..RobotFrame::default()
    };
    if a.spoof_at == Some(k) {
        let f = frame(ipoc + 100 * ticks, q.map(|v| v + 5f64.to_radians()));
        let n = encode_robot(egm, &f, ticks, rob)?;
        sock.send_to(&rob[..n], a.driver)?;
    }
    if a.foreign_at.is_some_and(|f| (f..f + 20).contains(&k)) {
        let n = encode_robot(egm, &frame(ipoc + 50 * ticks, *q), ticks, rob)?;
        other.send_to(&rob[..n], a.driver)?;
    }
    Ok(())
}

/// The driver's answer to the frame `ipoc` by `deadline`, as (AK relative to the session's
/// start, stop element): UR's newest set-point of the cycle (IDLE ends the program, noted in
/// `idle`), EGM's absolute set-point, or RSI's AK.
#[allow(clippy::too_many_arguments)]
fn answer(
    ur_link: Option<&mut ur_peer::Link>,
    egm: bool,
    sock: &UdpSocket,
    ipoc: u64,
    deadline: Instant,
    sen: &mut [u8],
    start: &Joints,
    idle: &mut bool,
) -> Result<Option<(Joints, bool)>> {
    let relative = |q: Joints| -> Joints { std::array::from_fn(|j| q[j] - start[j]) };
    Ok(if let Some(l) = ur_link {
        l.await_command(deadline)?.map(|(q, stop)| {
            if stop {
                *idle = true;
            }
            (relative(q), false)
        })
    } else if egm {
        await_answer_with(sock, deadline, sen, |b| {
            match outerloop_driver::robots::abb_egm::decode_sensor(b) {
                Ok(m) if u64::from(m.tm_ms) == ipoc => m.joints.map(|q| (relative(q), false)),
                _ => None,
            }
        })?
    } else {
        await_answer_frame(sock, ipoc, deadline, sen)?
    })
}

/// The peer's robot: the simulated cell, its sockets, the session and what the run counts.
struct Peer<'s> {
    a: &'s Args,
    sim: &'s outerloop_sim::runner::Simulation,
    egm: bool,
    ur: bool,
    /// IPOC ticks per cycle.
    ticks: u64,
    cycle_ms: u64,
    /// Where the sensor's OLS1 datagrams go.
    sensor: Option<SocketAddr>,
    sock: UdpSocket,
    /// A second robot socket (a foreign port).
    other: UdpSocket,
    cam: UdpSocket,
    ur_link: Option<ur_peer::Link>,
    out: Option<csv::Writer<std::fs::File>>,
    stepper: outerloop_sim::runner::Stepper<'s>,
    #[cfg(feature = "ros2")]
    ros2: Option<ros2_node::Feed>,
    rob: [u8; MAX_DATAGRAM],
    sen: [u8; MAX_DATAGRAM],
    msg: [u8; 256],
    first_start: Joints,
    s: Session,
    late_total: u32,
    late_run: u32,
    late_sends: u32,
    max_step: [f64; 6],
    max_excursion: f64,
    foreign_answers: u32,
    stopped_by_element: bool,
    period: Duration,
    t0: Instant,
    samples: Vec<SensorSample>,
    /// Time shift of the wall clock after silent spells, cycles.
    silent_cycles: u64,
    k_sent: u64,
}

fn run(a: Args) -> Result<()> {
    let (scenario, file) = match &a.scenario {
        Some(p) => (Scenario::load(p)?, p.display().to_string()),
        None => (
            Scenario::parse(PAPER_CABLE, "<built-in fig5_cable.toml>")?,
            "<built-in fig5_cable.toml>".to_owned(),
        ),
    };
    let (ipoc_per_cycle_ms, egm, ur) = protocol_modes(&a)?;
    let built = scenario.build(&file)?;
    let sim = built.sim;
    let cycle_ms = (sim.plant.cycle_ns / 1_000_000) as u64;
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
    let ur_link = if ur {
        Some(ur_peer::Link::open(a.rtde_listen, a.driver, cycle_ms)?)
    } else {
        None
    };
    let out = log_writer(&a)?;
    let stepper = sim.stepper();
    #[cfg(feature = "ros2")]
    let ros2 = ros2_node::Feed::start(&a, &sim)?;
    #[cfg(not(feature = "ros2"))]
    if a.ros2_topic.is_some() {
        anyhow::bail!(
            "--ros2-topic: this peer was built without ROS 2 (`--features ros2`, docs/ros2.md)"
        );
    }
    let first_start: Joints = stepper.actual();
    let mut p = Peer {
        a: &a,
        sim: &sim,
        egm,
        ur,
        ticks: if ipoc_per_cycle_ms { cycle_ms } else { 1 },
        cycle_ms,
        sensor,
        sock,
        other,
        cam,
        ur_link,
        out,
        stepper,
        #[cfg(feature = "ros2")]
        ros2,
        rob: [0u8; MAX_DATAGRAM],
        sen: [0u8; MAX_DATAGRAM],
        msg: [0u8; 256],
        first_start,
        s: Session {
            start: first_start,
            command: first_start,
            delay: 0,
            sessions: 1,
            first: true,
        },
        late_total: 0,
        late_run: 0,
        late_sends: 0,
        max_step: [0.0; 6],
        max_excursion: 0.0,
        foreign_answers: 0,
        stopped_by_element: false,
        period: Duration::from_millis(cycle_ms),
        t0: Instant::now(),
        samples: Vec::with_capacity(64),
        silent_cycles: 0,
        k_sent: 0,
    };
    #[cfg(feature = "ros2")]
    if let Some(f) = p.ros2.as_mut() {
        f.begin();
    }
    for k in 0..cycles {
        if !p.cycle(k)? {
            break;
        }
    }
    p.finish()
}

impl Peer<'_> {
    /// Cycle `k`: the robot's frame out, the driver's answer in, the plant on; `false` when
    /// the run ends (stop element, IDLE, too many late answers, the driver gone).
    fn cycle(&mut self, k: u64) -> Result<bool> {
        // RSI off, operator moves the robot, RSI on: a new session.
        if self.a.restart_at == Some(k) || self.a.stall_at == Some(k) {
            self.silent_cycles += gap(self.a, k, self.cycle_ms, &mut self.stepper, &mut self.s);
            wait_until(self.t0 + self.period * (k + self.silent_cycles) as u32);
        }
        let due = self.t0 + self.period * (k + self.silent_cycles) as u32;
        wait_until(due);
        let input = self.stepper.input();
        let t_k = input.t_ns;
        let measured = input.q_actual;
        self.samples.clear();
        self.samples.extend_from_slice(input.samples);
        let q = measured.unwrap_or_else(|| self.stepper.actual());
        let ipoc = IPOC0 + (k + self.silent_cycles) * self.ticks;
        #[cfg(feature = "ros2")]
        if let Some(f) = self.ros2.as_mut() {
            f.publish(
                self.a,
                (k, t_k, self.sim.plant.cycle_ns),
                self.t0,
                &self.samples,
                &self.stepper,
            );
        }
        if let Some(addr) = self.sensor {
            send_samples(
                &self.cam,
                addr,
                &self.samples,
                self.sim.plant.cycle_ns,
                self.ticks,
                &mut self.msg,
            )?;
        }
        send_strays(
            self.a,
            k,
            self.egm,
            (ipoc, self.ticks),
            &q,
            self.s.delay,
            (&self.sock, &self.other),
            &mut self.rob,
        )?;
        while let Ok((_, _)) = self.other.recv_from(&mut self.sen) {
            self.foreign_answers += 1;
        }
        let n = encode_robot(
            self.egm,
            &RobotFrame {
                ipoc,
                actual_joints: Some(q),
                setpoint_joints: (!self.a.no_aspos).then_some(self.s.command),
                delay: Some(self.s.delay),
                ..RobotFrame::default()
            },
            self.ticks,
            &mut self.rob,
        )?;
        // The driver has one period from when the frame left (the instant is taken just before
        // sending, so that a stall of this process after the send counts against the driver);
        // a frame this peer sent late (its own scheduling) is counted apart.
        let sent = Instant::now();
        let frame = if self.a.malformed_at == Some(k) {
            None
        } else {
            Some(&self.rob[..n])
        };
        send_frame(
            self.ur_link.as_mut(),
            self.egm,
            &self.sock,
            self.a.driver,
            ipoc,
            (&q, &self.s.command),
            frame,
        )?;
        if self.ur_link.as_ref().is_some_and(|l| l.driver_gone) {
            eprintln!("the driver closed RTDE at cycle {k}");
            return Ok(false);
        }
        self.k_sent += 1;
        if sent > due + self.period / 4 {
            self.late_sends += 1;
        }
        if let Some(l) = self.ur_link.as_mut() {
            if self.a.script_ends_at == Some(k) {
                l.end_script();
            }
            if self.a.program_stops_at == Some(k) {
                l.stopped = true;
            }
        }
        self.take_answer(k, t_k, &q, ipoc, sent)
    }

    /// The driver's answer to cycle `k`'s frame (sent at `sent`, for `ipoc`, the robot at
    /// `q`): the command taken, lateness counted, the cycle logged, the plant advanced;
    /// `false` when the run ends.
    fn take_answer(
        &mut self,
        k: u64,
        t_k: i64,
        q: &Joints,
        ipoc: u64,
        sent: Instant,
    ) -> Result<bool> {
        let answer = answer(
            self.ur_link.as_mut(),
            self.egm,
            &self.sock,
            ipoc,
            sent + self.period,
            &mut self.sen,
            &self.s.start,
            &mut self.stopped_by_element,
        )?;
        let got = answer.is_some();
        if let Some((ak, stop)) = answer {
            self.s.take(&ak, self.a.relative, &mut self.max_step);
            if stop && self.a.stop_element.is_some() {
                self.stopped_by_element = true;
            }
        }
        for j in 0..6 {
            self.max_excursion = self
                .max_excursion
                .max(deg((q[j] - self.first_start[j]).abs()));
        }
        if got {
            self.late_run = 0;
        } else {
            self.late_total += 1;
            self.late_run += 1;
            self.s.delay += 1;
        }
        if let Some(w) = self.out.as_mut() {
            // The ground truth at the true pose of this cycle (the robot's report may be noisy).
            let error = self
                .sim
                .error_at(t_k, &self.sim.robot.forward(&self.stepper.actual()));
            let mut r = vec![k.to_string(), format!("{:.6}", t_k as f64 * 1e-9)];
            r.extend(q.iter().chain(&self.s.command).map(|v| format!("{v:.12}")));
            r.push(u8::from(!got).to_string());
            r.push(format!("{error:.9}"));
            w.write_record(&r)?;
        }
        if self.stopped_by_element {
            if self.ur {
                eprintln!("the script ended on the driver's IDLE at cycle {k}");
            } else {
                eprintln!("RSI_MOVECORR ended by the stop element at cycle {k}");
            }
            return Ok(false);
        }
        if self.late_run >= self.a.timeout {
            eprintln!(
                "stopping after {} late answers in a row (cycle {k})",
                self.late_run
            );
            return Ok(false);
        }
        self.stepper.advance(&self.s.command);
        Ok(true)
    }

    /// Flushes the log and prints the run's counts.
    fn finish(mut self) -> Result<()> {
        if let Some(w) = self.out.as_mut() {
            w.flush()?;
        }
        println!(
            "{} cycles of {} ms, {} late or missing answers; \
             {} frames sent more than a quarter cycle late by this peer; \
             sessions {}; max command step {} deg; max excursion {:.3} deg; \
             foreign answers {}; stopped by element {}",
            self.k_sent,
            self.cycle_ms,
            self.late_total,
            self.late_sends,
            self.s.sessions,
            self.max_step.map(|v| format!("{v:.4}")).join(" "),
            self.max_excursion,
            self.foreign_answers,
            self.stopped_by_element
        );
        Ok(())
    }
}
