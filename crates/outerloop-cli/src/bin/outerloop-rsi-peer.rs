//! `outerloop-rsi-peer`: a loopback robot that plays a KUKA controller with RSI for testing the
//! driver. It runs a scenario's simulated cell (position loop, camera or force sensor,
//! environment). Every cycle it sends `<Rob>` (AIPos, IPOC, Delay) to the driver, waits for
//! `<Sen>` until the next cycle is due (judged by the kernel's receive stamp, so that its own
//! scheduling delays do not count against the driver), and applies `AK` to its start pose. The sensor samples
//! that arrive in the cycle go as `OLS1` messages to the driver's sensor port. A late or missing
//! answer keeps the previous correction and is counted; after `--timeout` late answers in a row
//! the peer stops, like RSI.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use outerloop::control::SensorSample;
use outerloop::kinematics::Joints;
use outerloop_rsi::sensor_msg::{SensorMessage, Stamp};
use outerloop_rsi::udp::{await_answer, enable_receive_stamps, wait_until};
use outerloop_rsi::{MAX_DATAGRAM, RobotFrame};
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
    #[arg(long)]
    cycles: Option<u64>,
    /// Late answers in a row after which the peer stops (RSI's Timeout).
    #[arg(long, default_value_t = 100)]
    timeout: u32,
    /// Write the trajectory (k, t_s, q_actual, q_command, late) as CSV here.
    #[arg(long)]
    out: Option<PathBuf>,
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

fn run(a: Args) -> Result<()> {
    let (scenario, file) = match &a.scenario {
        Some(p) => (Scenario::load(p)?, p.display().to_string()),
        None => (
            Scenario::parse(PAPER_CABLE, "<built-in fig5_cable.toml>")?,
            "<built-in fig5_cable.toml>".to_owned(),
        ),
    };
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
    let cam = UdpSocket::bind("127.0.0.1:0").context("sensor socket")?;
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
        w.write_record(&h)?;
    }
    let mut stepper = sim.stepper();
    let (mut rob, mut sen, mut msg) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM], [0u8; 256]);
    let start: Joints = stepper.actual();
    let mut command = start;
    let (mut late_total, mut late_run, mut late_sends) = (0u32, 0u32, 0u32);
    let period = Duration::from_millis(cycle_ms);
    let t0 = Instant::now();
    let mut samples: Vec<SensorSample> = Vec::with_capacity(64);
    for k in 0..cycles {
        let due = t0 + period * k as u32;
        wait_until(due);
        let input = stepper.input();
        let t_k = input.t_ns;
        let measured = input.q_actual;
        samples.clear();
        samples.extend_from_slice(input.samples);
        let q = measured.unwrap_or_else(|| stepper.actual());
        if let Some(addr) = sensor {
            for s in &samples {
                // Stamped on the robot's clock, as a camera triggered by the controller would be.
                let m = SensorMessage {
                    sensor: s.sensor,
                    stamp: Stamp::Ipoc(IPOC0 as f64 + s.capture_ns as f64 * 1e-6),
                    reading: s.reading,
                };
                // Lost detections are sent too: the driver counts them.
                let n = m.encode(&mut msg)?;
                cam.send_to(&msg[..n], addr)?;
            }
        }
        let ipoc = IPOC0 + k * cycle_ms;
        let n = RobotFrame {
            ipoc,
            actual_joints: Some(q),
            delay: Some(late_total),
            ..RobotFrame::default()
        }
        .encode(&mut rob)?;
        // The driver has one period from when the frame left (the instant is taken just before
        // sending, so that a stall of this process after the send counts against the driver);
        // a frame this peer sent late (its own scheduling) is counted apart.
        let sent = Instant::now();
        sock.send_to(&rob[..n], a.driver)?;
        if sent > due + period / 4 {
            late_sends += 1;
        }
        let answer = await_answer(&sock, ipoc, sent + period, &mut sen)?;
        let got = answer.is_some();
        if let Some(ak) = answer {
            command = std::array::from_fn(|j| start[j] + ak[j]);
        }
        if got {
            late_run = 0;
        } else {
            late_total += 1;
            late_run += 1;
        }
        if let Some(w) = out.as_mut() {
            let mut r = vec![k.to_string(), format!("{:.6}", t_k as f64 * 1e-9)];
            r.extend(q.iter().chain(&command).map(|v| format!("{v:.12}")));
            r.push(u8::from(!got).to_string());
            w.write_record(&r)?;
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
        "{cycles} cycles of {cycle_ms} ms, {late_total} late or missing answers; \
         {late_sends} frames sent more than a quarter cycle late by this peer"
    );
    Ok(())
}
