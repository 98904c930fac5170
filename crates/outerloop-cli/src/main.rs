//! The `outerloop` command.
//!
//! Units at this edge follow the KUKA pendant (mm and degrees, `A B C` as Z-Y'-X'' Euler
//! angles); `--json` prints SI units (m, rad) for machines. Inside, everything is SI.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use outerloop::kinematics::Robot;
use outerloop_cli::kinematics::{fk, ik, six};

/// `name` in the folder of `file`.
fn beside(file: &Path, name: &str) -> PathBuf {
    file.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from(name), |p| p.join(name))
}

/// `name` in a run folder, or beside a drive log.
fn in_run(dir: &Path, name: &str) -> PathBuf {
    if dir.is_dir() {
        dir.join(name)
    } else {
        beside(dir, name)
    }
}

use outerloop_cli::{drive, sim, suite};

#[derive(Parser)]
#[command(
    name = "outerloop",
    version,
    about = "Sensor-based control of position-controlled industrial robots (Lange & Hirzinger)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Which arm: a built-in or shipped model, or a URDF file's chain.
#[derive(clap::Args)]
struct RobotArgs {
    /// Robot model: kr6-2 (the default), kr6-r900-sixx, irb120, ur5e, irb2400, m10ia, ur10e.
    #[arg(long)]
    robot: Option<String>,
    /// A URDF file instead of a model (six revolute joints from --base to --tip).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// With --urdf: the base link.
    #[arg(long)]
    base: Option<String>,
    /// With --urdf: the tip (flange) link.
    #[arg(long)]
    tip: Option<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Forward kinematics: flange pose for joint values A1..A6 (degrees).
    Fk {
        #[command(flatten)]
        robot: RobotArgs,
        /// Print SI units (m, rad) as JSON.
        #[arg(long)]
        json: bool,
        /// Joint values A1 A2 A3 A4 A5 A6 in degrees (controller convention).
        #[arg(allow_hyphen_values = true, num_args = 6, value_names = ["A1", "A2", "A3", "A4", "A5", "A6"], required = true)]
        joints_deg: Vec<f64>,
    },
    /// Inverse kinematics: every joint solution for a flange pose X Y Z (mm) A B C (degrees).
    Ik {
        #[command(flatten)]
        robot: RobotArgs,
        /// Print SI units (m, rad) as JSON.
        #[arg(long)]
        json: bool,
        /// Also report the solution within limits nearest these joints (six values, degrees,
        /// comma-separated), e.g. `--near 0,-90,90,0,0,0`.
        #[arg(allow_hyphen_values = true, long, value_delimiter = ',')]
        near: Option<Vec<f64>>,
        /// Flange pose X Y Z (mm) A B C (degrees) in the robot base frame.
        #[arg(allow_hyphen_values = true, num_args = 6, value_names = ["X", "Y", "Z", "A", "B", "C"], required = true)]
        pose: Vec<f64>,
    },
    /// Runs every law of a scenario (default: the paper's Fig. 5 cable experiment, built in)
    /// and writes log.csv, summary.json and plots (errors.png, errors.svg).
    Run {
        /// Scenario file (TOML); without it the built-in fig5_cable.toml.
        scenario: Option<PathBuf>,
        /// Output folder (default: `out/<scenario name>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Skip the plots.
        #[arg(long)]
        no_plot: bool,
    },
    /// Runs chosen laws of a scenario side by side.
    Compare {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Law names (the scenario's `name` fields), comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        laws: Vec<String>,
        /// Output folder (default: `out/<scenario name>-compare`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Runs a parameter grid in parallel: one summary row per point and law (sweep.csv,
    /// sweep.json).
    Sweep {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// PATH=v1,v2,... with PATH a dotted path into the scenario, array entries by index:
        /// `sensor.0.delay_ms=0,30,60`, `law.0.kp=[0.1,0.1,0.1],[0.3,0.3,0.3]`. Repeat for a grid.
        #[arg(long = "param", required = true)]
        params: Vec<String>,
        /// Output folder (default: `out/<scenario name>-sweep`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The accuracy suite: scenario families (shape, speed, delay, noise, loss and jitter,
    /// cycle), each law on an instance nothing was fitted or tuned on; writes suite.md,
    /// suite.csv, suite.json and suite.png/svg (R1 = recommended law / PD tuned on the
    /// evaluated instance, R2 = recommended / oracle) and checks the goals.
    Suite {
        /// Output folder.
        #[arg(long, default_value = "out/suite")]
        out: PathBuf,
        /// Only these families (comma-separated names; default: all).
        #[arg(long, value_delimiter = ',')]
        families: Option<Vec<String>>,
    },
    /// Closed-loop poles (eq. 14) of a textbook loop (one sample per cycle, hold, no feedforward)
    /// on a position-loop model, per sensing delay. For a law as built — its sensor period,
    /// predictor, feedforward, pose source — use `certify`.
    Stability(sim::StabilityArgs),
    /// Writes an identification run (excitation trajectory) as log.csv for `identify`: of a
    /// scenario's simulated robot, or with `--drive CONFIG` of the robot over RSI, within the
    /// config's safety limits.
    Excite {
        /// Scenario file (TOML); without it the built-in fig5_cable.toml.
        scenario: Option<PathBuf>,
        /// Excite the robot of this drive configuration over RSI instead (its `[limits]` bound
        /// the motion: `--fraction` of max_total_deg, of the allowed speed and acceleration,
        /// and of max_step_deg per cycle).
        #[arg(long, conflicts_with = "scenario")]
        drive: Option<PathBuf>,
        /// Fraction of the allowed room, speed and acceleration the motion uses (`--drive`).
        #[arg(allow_hyphen_values = true, long, default_value_t = 0.5)]
        fraction: f64,
        /// Output folder.
        #[arg(long, default_value = "out/excitation")]
        out: PathBuf,
        /// Length, s.
        #[arg(allow_hyphen_values = true, long, default_value_t = 60.0)]
        duration_s: f64,
        /// Peak external joint torque to excite the force term, N·m (0: none).
        #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
        torque_nm: f64,
    },
    /// Fits the feedforward of eq. 15 and the observer model from a joint log (columns
    /// t_s, q_command_a1_rad..a6, q_actual_a1_rad..a6, optional tau_a1_nm..a6 and law).
    Identify {
        /// The log (CSV), e.g. from `outerloop excite` or a real robot.
        log: PathBuf,
        /// Parameter file to write (TOML; scenarios load it with `feedforward = "FILE"`;
        /// default: params.toml beside the log).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Use the rows of this law only (default: the first law in the file).
        #[arg(long)]
        law: Option<String>,
        /// Largest horizon n_d scanned.
        #[arg(allow_hyphen_values = true, long, default_value_t = 20)]
        max_n_d: usize,
        /// Ridge regularisation.
        #[arg(allow_hyphen_values = true, long, default_value_t = 1e-9)]
        ridge: f64,
    },
    /// Fits eq. 19's extrapolation coefficients from a run's log.csv and samples.csv (e.g. the
    /// basic eq. 6 law on a test path) and writes them for `predictor_file`.
    FitPredictor {
        /// Folder with log.csv and samples.csv (an `outerloop run` output), or a drive log
        /// (`outerloop drive`: X.csv with X.samples.csv beside it).
        dir: PathBuf,
        /// The scenario of that run (robot and sensor); default the built-in fig5_cable.toml.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Use the rows of this law (default: the scenario's first eq. 6 + hold law in the log,
        /// else the first in the files).
        #[arg(long)]
        law: Option<String>,
        /// Past values n_p.
        #[arg(allow_hyphen_values = true, long, default_value_t = 10)]
        n_p: usize,
        /// Horizon n_d.
        #[arg(allow_hyphen_values = true, long, default_value_t = 20)]
        n_d: usize,
        /// Grid latency, cycles (default: the oldest the scenario's sensor's newest sample can
        /// be when a cycle uses it, ⌈(delay + jitter + period)/T⌉).
        #[arg(allow_hyphen_values = true, long)]
        latency_cycles: Option<usize>,
        /// Ridge regularisation.
        #[arg(allow_hyphen_values = true, long, default_value_t = 1e-6)]
        ridge: f64,
        /// Output file (default: predictor.toml in the run folder, or beside the drive log).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Calibrates the sensor gain κ̂ and time offset Δt̂ (eq. 13) from a run over a static
    /// object moved along the measured direction (a run folder or a drive log with its
    /// samples); writes them as the law fields kappa and time_offset_ms.
    Calibrate {
        /// Folder with log.csv and samples.csv, or a drive log (X.csv with X.samples.csv).
        dir: PathBuf,
        /// The scenario of that run (default: the run's scenario.toml, else the built-in).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Use the rows of this law (default: the scenario's first eq. 6 + hold law in the log).
        #[arg(long)]
        law: Option<String>,
        /// Largest time offset searched, ms (0..=10000).
        #[arg(allow_hyphen_values = true, long, default_value_t = 100.0)]
        max_offset_ms: f64,
        /// Output file (default: calibration.toml in the run folder, or beside the drive log).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Drives a robot over KUKA RSI (or `outerloop-rsi-peer`) with a scenario's law, safety
    /// limits and a sensor watchdog (see docs/kuka-rsi.md; example: experiments/drive_peer.toml).
    Drive {
        /// The drive configuration (TOML).
        config: PathBuf,
        /// Drive even if the law is not certified stable (the margins are printed either way).
        #[arg(long)]
        allow_uncertified: bool,
    },
    /// Certifies each law as built (a scenario's laws on its simulated plant, or a drive
    /// config's law on the robot's identified or declared loop): spectral radius of the linear
    /// loop, stable or not, the κ̂ range that stays stable and the unknown extra sensing delay
    /// that does; for a scenario also the part of that κ̂ range that stays stable when the
    /// cell is simulated from its start (the certificate itself is small-signal).
    Certify {
        /// A scenario or a drive configuration (TOML).
        file: PathBuf,
        /// Print a JSON list with law, spectral_radius, stable, kappa_min, kappa_max,
        /// delay_margin_ms (and note).
        #[arg(long)]
        json: bool,
        /// Under a law whose predictor switches (adaptive, supervised), certify each candidate
        /// alone: which ones stand between the law and its certificate (scenarios only).
        #[arg(long)]
        candidates: bool,
    },
    /// Streams an ATI Net F/T sensor (RDT over UDP) to the driver's sensor port as OLS1
    /// messages, until the sensor falls silent or Ctrl-C.
    NetftBridge {
        /// The Net F/T's address (its RDT port is 49152).
        #[arg(long)]
        netft: std::net::SocketAddr,
        /// The driver's sensor port.
        #[arg(long, default_value = "127.0.0.1:49153")]
        driver: std::net::SocketAddr,
        /// Sensor index in the scenario.
        #[arg(allow_hyphen_values = true, long, default_value_t = 0)]
        index: usize,
        /// Counts per N (from the sensor's calibration).
        #[arg(allow_hyphen_values = true, long)]
        counts_per_force: f64,
        /// Counts per N·m.
        #[arg(allow_hyphen_values = true, long)]
        counts_per_torque: f64,
        /// The sensor's own latency from measurement to packet, µs.
        #[arg(allow_hyphen_values = true, long, default_value_t = 300)]
        latency_us: i64,
    },
    /// Prints messages of a ROS 2 topic as JSON lines (topic, type, received_ns, stamp_ns,
    /// frame_id, message), over DDS on one interface (the check that a sensor node reaches
    /// `drive`; see docs/ros2.md).
    #[command(name = "ros2-echo")]
    Ros2Echo {
        /// Absolute topic name, e.g. /ft_sensor/wrench.
        #[arg(long)]
        topic: String,
        /// Message type: geometry_msgs/msg/WrenchStamped, PointStamped, PoseStamped,
        /// sensor_msgs/msg/JointState or diagnostic_msgs/msg/DiagnosticArray.
        #[arg(long = "type")]
        msg_type: String,
        /// Messages to print (1..=1000000).
        #[arg(allow_hyphen_values = true, long, default_value_t = 10)]
        count: u64,
        /// Give up after this long, s (0.1..=86400).
        #[arg(allow_hyphen_values = true, long, default_value_t = 10.0)]
        timeout_s: f64,
        /// DDS domain (ROS_DOMAIN_ID), 0..=232.
        #[arg(allow_hyphen_values = true, long, default_value_t = 0)]
        domain_id: u16,
        /// The one interface DDS uses, by address (default loopback: nothing leaves the
        /// machine).
        #[arg(long, default_value = "127.0.0.1")]
        interface: std::net::IpAddr,
    },
    /// Plots a log.csv written by `run`.
    Plot {
        /// The log.
        log: PathBuf,
        /// Output folder (default: the log's folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The Fig. 5 layout: radial position of cable and tool (a camera on a contour).
        /// Without it: the task sensor's true and desired value.
        #[arg(long)]
        radial: bool,
    },
}

#[cfg(feature = "ros2")]
fn ros2_echo(
    topic: &str,
    msg_type: &str,
    count: u64,
    timeout_s: f64,
    domain_id: u16,
    interface: std::net::IpAddr,
) -> Result<()> {
    use outerloop_ros2::msg::MsgType;
    let t = MsgType::parse(msg_type).ok_or_else(|| {
        let known: Vec<String> = MsgType::ALL.iter().map(|t| t.name()).collect();
        anyhow::anyhow!("--type {msg_type}: must be one of {}", known.join(", "))
    })?;
    if !(1..=1_000_000).contains(&count) {
        bail!("--count {count}: must be in 1..=1000000");
    }
    if !(timeout_s.is_finite() && (0.1..=86_400.0).contains(&timeout_s)) {
        bail!("--timeout-s {timeout_s}: must be in 0.1..=86400 s");
    }
    if domain_id > 232 {
        bail!("--domain-id {domain_id}: must be in 0..=232");
    }
    if !topic.starts_with('/') {
        bail!("--topic {topic}: must be an absolute topic name (starting with /)");
    }
    let mut bridge = outerloop_ros2::Bridge::new(domain_id, interface, "echo")
        .with_context(|| format!("DDS on {interface}"))?;
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    let n = outerloop_ros2::echo(
        &mut bridge,
        topic,
        t,
        count as usize,
        std::time::Duration::from_secs_f64(timeout_s),
        &mut |line| {
            let _ = writeln!(stdout, "{line}");
            let _ = stdout.flush();
        },
    )
    .with_context(|| format!("--topic {topic}"))?;
    if (n as u64) < count {
        bail!(
            "--topic {topic}: {n} of {count} messages of {} within {timeout_s} s (is the publisher on domain {domain_id} and interface {interface}?)",
            t.name()
        );
    }
    Ok(())
}

#[cfg(not(feature = "ros2"))]
fn ros2_echo(_: &str, _: &str, _: u64, _: f64, _: u16, _: std::net::IpAddr) -> Result<()> {
    bail!(
        "ros2-echo: this outerloop was built without ROS 2; build it with `cargo build --release -p outerloop-cli --features ros2` (docs/ros2.md)"
    )
}

/// `fk` and `ik` take six numbers that may be negative in exponent form (`-5e-17`), so their
/// positional values accept anything starting with `-`, and a flag written after them would
/// be swallowed as a value. This moves every `--flag` (with its value, if it takes one) of those
/// subcommands in front of the numbers, so `ik X Y Z A B C --near …` works like
/// `ik --near … X Y Z A B C`.
fn flags_first(args: Vec<std::ffi::OsString>) -> Result<Vec<std::ffi::OsString>, String> {
    use clap::CommandFactory;
    let Some(pos) = args
        .iter()
        .position(|a| a == "fk" || a == "ik")
        .filter(|&p| p == 1)
    else {
        return Ok(args);
    };
    let cmd = Cli::command();
    let Some(sub) = cmd.find_subcommand(args[pos].to_str().unwrap_or("")) else {
        return Ok(args);
    };
    let takes_value = |name: &str| {
        if name == "help" {
            return Some(false);
        }
        sub.get_arguments()
            .find(|a| a.get_long() == Some(name))
            .map(|a| a.get_action().takes_values())
    };
    let (mut flags, mut rest) = (Vec::new(), Vec::new());
    let mut it = args[pos + 1..].iter();
    while let Some(a) = it.next() {
        let text = a.to_str().unwrap_or("");
        if text == "--" {
            rest.push(a.clone());
            rest.extend(it.cloned());
            break;
        }
        let long = text
            .strip_prefix("--")
            .filter(|n| n.starts_with(|c: char| c.is_ascii_alphabetic()));
        match long.map(|n| (n.split('=').next().unwrap_or(n), n.contains('='))) {
            Some((name, inline)) => {
                let Some(value) = takes_value(name) else {
                    // The numbers would swallow it: name it here.
                    let known: Vec<String> = sub
                        .get_arguments()
                        .filter_map(|a| a.get_long().map(|l| format!("--{l}")))
                        .collect();
                    return Err(format!(
                        "unexpected argument '--{name}' for `outerloop {}` (its flags: {}, --help)",
                        sub.get_name(),
                        known.join(", ")
                    ));
                };
                flags.push(a.clone());
                if value && !inline {
                    flags.extend(it.next().cloned());
                }
            }
            _ => rest.push(a.clone()),
        }
    }
    let mut out = args[..=pos].to_vec();
    out.extend(flags);
    out.extend(rest);
    Ok(out)
}

fn main() -> ExitCode {
    // A closed pipe (`outerloop run | head`) ends the program quietly, as for other Unix tools,
    // instead of a panic in `println!`.
    #[cfg(unix)]
    #[allow(unsafe_code)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = match flags_first(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    match run(Cli::parse_from(args)) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Runs a command; its exit status (0, or a drive run's [`drive::Outcome`]). Over 120 lines on
/// purpose: one arm per command, each only unpacking its flags and calling the library, so
/// the table of commands reads whole.
fn run(cli: Cli) -> Result<ExitCode> {
    let done: Result<()> = match cli.command {
        Command::Fk {
            robot,
            json,
            joints_deg,
        } => fk(&load_robot(&robot)?, &six("joints", &joints_deg)?, json),
        Command::Ik {
            robot,
            json,
            near,
            pose,
        } => {
            let near = near.map(|n| six("--near", &n)).transpose()?;
            ik(&load_robot(&robot)?, &six("pose", &pose)?, near, json)
        }
        Command::Run {
            scenario,
            out,
            no_plot,
        } => {
            let out = out.unwrap_or_else(|| sim::default_out(scenario.as_deref()));
            sim::run(scenario.as_deref(), &out, None, !no_plot)
        }
        Command::Compare {
            scenario,
            laws,
            out,
        } => {
            // Its own folder: a compare never replaces the scenario's `run` outputs.
            let out = out.unwrap_or_else(|| {
                let mut o = sim::default_out(Some(&scenario)).into_os_string();
                o.push("-compare");
                o.into()
            });
            sim::run(Some(&scenario), &out, Some(&laws), true)
        }
        Command::Sweep {
            scenario,
            params,
            out,
        } => {
            let out = out.unwrap_or_else(|| {
                let mut o = sim::default_out(Some(&scenario)).into_os_string();
                o.push("-sweep");
                o.into()
            });
            sim::sweep(&scenario, &params, &out)
        }
        Command::Suite { out, families } => suite::run(&out, families.as_deref()),
        Command::Stability(a) => sim::stability(&a),
        Command::Excite {
            drive: Some(config),
            out,
            duration_s,
            fraction,
            ..
        } => {
            return drive::excite(&config, &out, duration_s, fraction)
                .map(|o| o.exit_code().into());
        }
        Command::Excite {
            scenario,
            out,
            duration_s,
            torque_nm,
            ..
        } => sim::excite(scenario.as_deref(), &out, duration_s, torque_nm),
        Command::Identify {
            log,
            out,
            law,
            max_n_d,
            ridge,
        } => {
            let out = out.unwrap_or_else(|| beside(&log, "params.toml"));
            sim::identify(&log, &out, law.as_deref(), max_n_d, ridge)
        }
        Command::FitPredictor {
            dir,
            scenario,
            law,
            n_p,
            n_d,
            latency_cycles,
            ridge,
            out,
        } => {
            let out = out.unwrap_or_else(|| in_run(&dir, "predictor.toml"));
            sim::fit_predictor(
                &dir,
                scenario.as_deref(),
                law.as_deref(),
                n_p,
                n_d,
                latency_cycles,
                ridge,
                &out,
            )
        }
        Command::Calibrate {
            dir,
            scenario,
            law,
            max_offset_ms,
            out,
        } => {
            let out = out.unwrap_or_else(|| in_run(&dir, "calibration.toml"));
            sim::calibrate(
                &dir,
                scenario.as_deref(),
                law.as_deref(),
                max_offset_ms,
                &out,
            )
        }
        Command::Drive {
            config,
            allow_uncertified,
        } => {
            return drive::drive(&config, allow_uncertified, sim::simulated_world)
                .map(|o| o.exit_code().into());
        }
        Command::Certify {
            file,
            json,
            candidates,
        } => sim::certify(&file, json, candidates),
        Command::Ros2Echo {
            topic,
            msg_type,
            count,
            timeout_s,
            domain_id,
            interface,
        } => ros2_echo(&topic, &msg_type, count, timeout_s, domain_id, interface),
        Command::NetftBridge {
            netft,
            driver,
            index,
            counts_per_force,
            counts_per_torque,
            latency_us,
        } => {
            for (name, v) in [
                ("--counts-per-force", counts_per_force),
                ("--counts-per-torque", counts_per_torque),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    bail!("{name} {v}: must be a positive number (see the sensor's calibration)");
                }
            }
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let s2 = stop.clone();
            let _ =
                ctrlc::set_handler(move || s2.store(true, std::sync::atomic::Ordering::Relaxed));
            let st = outerloop_driver::sensors::netft::bridge(
                netft,
                driver,
                index,
                counts_per_force,
                counts_per_torque,
                latency_us * 1000,
                std::time::Duration::from_millis(500),
                &stop,
            )
            .with_context(|| format!("Net F/T at {netft}"))?;
            println!(
                "forwarded {} records; {} lost, {} with a fault status, {} malformed",
                st.forwarded, st.lost, st.faulty, st.malformed
            );
            Ok(())
        }
        Command::Plot { log, out, radial } => {
            let out = out.unwrap_or_else(|| {
                log.parent()
                    .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
            });
            sim::plot_log(&log, &out, radial)
        }
    };
    done.map(|()| ExitCode::SUCCESS)
}

fn load_robot(a: &RobotArgs) -> Result<Robot> {
    match (&a.robot, &a.urdf, &a.base, &a.tip) {
        (Some(_), Some(_), _, _) => bail!("--robot and --urdf: give one of them"),
        (_, Some(file), Some(base), Some(tip)) => {
            let text = outerloop_sim::input::read_text(file, outerloop_sim::input::Kind::Urdf)
                .map_err(anyhow::Error::msg)?;
            outerloop_sim::robots::from_urdf(&text, &file.display().to_string(), base, tip)
                .map_err(anyhow::Error::msg)
        }
        (_, Some(file), _, _) => bail!(
            "--urdf {}: needs --base LINK and --tip LINK (the chain's base and flange links)",
            file.display()
        ),
        (_, None, Some(_), _) | (_, None, _, Some(_)) => {
            bail!("--base and --tip name links of a URDF file: give --urdf FILE")
        }
        (name, None, None, None) => {
            let name = name.as_deref().unwrap_or("kr6-2");
            outerloop_sim::robots::by_name(name).map_err(|e| anyhow::anyhow!("--robot {name}: {e}"))
        }
    }
}
