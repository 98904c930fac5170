//! One drive run: the robot protocol, the sockets and the loop, the log writer, the words a
//! run ends with.

use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{TrySendError, sync_channel};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use outerloop::kinematics::{DOF, Robot};
use outerloop::safety::{SafetyLimits, SafetyMonitor, SensorWatchdog};
use outerloop_driver::pipeline::{DriverCore, DriverSettings};
use outerloop_driver::robots::Protocol;
use outerloop_driver::robots::abb_egm::Egm;
use outerloop_driver::robots::kuka_rsi::Rsi;
use outerloop_driver::robots::ur::Ur;
use outerloop_driver::udp::{Event, RunEnd, UdpConfig, run_with_feed};

use outerloop_spec::laws::LawSpec;

use crate::cell::Loaded;

use super::*;

/// Creates the drive log and its samples file, refusing by name (`log.file`) a path that is an
/// input of the run (the config, the cell), a directory, or in a folder that does not exist,
/// before anything waits for a robot.
/// The input of the run that `path` names, if it names one.
fn input_at<'a>(path: &Path, inputs: &[&'a Path]) -> Option<&'a Path> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    inputs.iter().copied().find(|i| same(path, i))
}

pub(crate) fn open_logs(
    config: &Path,
    log: &Path,
    samples: &Path,
    inputs: &[&Path],
) -> Result<(std::fs::File, std::fs::File)> {
    let create = |path: &Path| -> Result<std::fs::File> {
        let shown = path.display();
        if let Some(input) = input_at(path, inputs) {
            return Err(field_err(
                config,
                "log.file",
                shown,
                &format!(
                    "is an input of this run ({}); it would be overwritten",
                    input.display()
                ),
            ));
        }
        if path.is_dir() {
            return Err(field_err(config, "log.file", shown, "is a directory"));
        }
        // A device or FIFO would swallow the log (or block): a run keeps every cycle.
        if path.exists() && !path.metadata().is_ok_and(|m| m.is_file()) {
            return Err(field_err(
                config,
                "log.file",
                shown,
                "exists and is not a regular file (a device or FIFO would not keep the log)",
            ));
        }
        std::fs::File::create(path).map_err(|e| {
            field_err(
                config,
                "log.file",
                shown,
                &format!("cannot be created: {e}"),
            )
        })
    };
    Ok((create(log)?, create(samples)?))
}

/// The files a run reads besides its config and cell: the law's feedforward and predictor
/// files, the cell's URDF and contour CSV (beside the cell), the following monitor's params
/// (beside the config).
pub(crate) fn run_inputs(
    l: &Loaded,
    spec: Option<&LawSpec>,
    cfg: &DriveConfig,
    base: &Path,
) -> Vec<PathBuf> {
    let cell_dir = Path::new(&l.file).parent().unwrap_or(Path::new("."));
    let mut out: Vec<PathBuf> = Vec::new();
    if let Some(s) = spec {
        out.extend(s.files().iter().map(|f| cell_dir.join(f)));
    }
    out.extend(l.scenario.robot_urdf.iter().map(|u| cell_dir.join(&u.file)));
    out.extend(l.scenario.environment.csv.iter().map(|f| cell_dir.join(f)));
    out.extend(cfg.following.params.iter().map(|p| base.join(p)));
    out
}

/// What [`run_law`] drives.
pub(crate) struct RunSpec<'a> {
    pub(crate) config: &'a Path,
    pub(crate) cfg: &'a DriveConfig,
    pub(crate) base: &'a Path,
    pub(crate) law: Box<dyn outerloop::control::ControlLaw + Send>,
    pub(crate) law_name: &'a str,
    pub(crate) robot: outerloop::kinematics::Robot,
    pub(crate) scenario_cycle_ns: i64,
    pub(crate) sensor: usize,
    /// Whether each of the scenario's sensors measures force (else position).
    pub(crate) force_sensors: Vec<bool>,
    /// Replaces the config's watchdog (a run without a sensor).
    pub(crate) watchdog: Option<SensorWatchdog>,
    pub(crate) log_path: PathBuf,
    pub(crate) cell: &'a str,
    /// Every file the run reads besides the config and the cell (the log must not be one).
    pub(crate) inputs: Vec<PathBuf>,
    /// What the following band knows beyond the config.
    pub(crate) band: BandInputs,
}

/// Runs `law` over RSI with the config's limits, watchdog, following monitor and sockets;
/// writes the cycle log (and the sensor samples beside it, `<log stem>.samples.csv`).
pub(crate) fn run_law(r: RunSpec<'_>) -> Result<Outcome> {
    let RunSpec {
        config,
        cfg,
        base,
        law,
        law_name,
        robot,
        scenario_cycle_ns,
        sensor,
        force_sensors,
        watchdog: watchdog_override,
        log_path,
        cell,
        inputs,
        band,
    } = r;
    let robot_name = robot.name.clone();
    let limits = safety_limits(config, cfg, &robot)?;
    // Checked even when a run replaces it (a bad value is a bad config either way).
    let configured = watchdog_of(config, cfg)?;
    let watchdog = watchdog_override.unwrap_or(configured);
    check_run_fields(config, cfg)?;
    // The log is opened before any socket: a robot is never driven without its log, and the
    // log never overwrites an input of the run.
    let mut all: Vec<&Path> = vec![config, Path::new(cell)];
    all.extend(inputs.iter().map(PathBuf::as_path));
    let samples_path = log_path.with_extension("samples.csv");
    let (log_file, samples_file) = open_logs(config, &log_path, &samples_path, &all)?;
    // A path map is saved beside the log after the run; never over an input (a law's
    // map_file of the last run).
    let map_path = log_path.with_extension("map.toml");
    if let Some(input) = input_at(&map_path, &all) {
        return Err(field_err(
            config,
            "log.file",
            log_path.display(),
            &format!(
                "the path map saved beside it, {}, is an input of this run ({}); it would be overwritten: name the log otherwise",
                map_path.display(),
                input.display()
            ),
        ));
    }
    let (settings, band_text) = driver_settings(config, base, cfg, scenario_cycle_ns, band)?;
    if let Some(b) = band_text {
        eprintln!("outerloop drive: following band {b}");
    }
    let cycle_ns = same_cycle(config, settings.cycle_ns, scenario_cycle_ns)?;
    let (protocol, ur_rtde) = robot_protocol(config, cfg, &settings, cycle_ns)?;
    let fk_robot = robot.clone();
    let mut core = DriverCore::with_protocol(
        protocol,
        law,
        Box::new(move |q| SafetyMonitor::new(robot.clone(), limits, q)),
        watchdog,
        sensor,
        settings,
    )
    .map_err(|e| field_err(config, "rsi/following", "…", &e.to_string()))?;
    #[cfg(feature = "ros2")]
    let mut ros2 = ros2::start(config, cfg, &force_sensors, cycle_ns, fk_robot)?;
    #[cfg(not(feature = "ros2"))]
    no_ros2(config, cfg, (fk_robot, &force_sensors))?;
    let udp = udp_config(cfg);
    // The log writer: every cycle as a CSV row, every event as a `#` line with its IPOC, and
    // the stop causes also on the console.
    let (tx, rx) = sync_channel::<Event>(cfg.log.capacity);
    let header = format!(
        "# outerloop drive: robot {robot_name}, cell {cell}, law {law_name}, cycle {} ms",
        cycle_ns as f64 * 1e-6
    );
    let rsi = cfg.protocol == ProtocolName::Rsi;
    let writer = spawn_log_writer(
        (log_file, samples_file),
        rx,
        header,
        law_name.to_owned(),
        rsi,
    );
    let stop = operator_stop();
    apply_realtime(&cfg.realtime);
    let mut overflow = 0u64;
    eprintln!(
        "outerloop drive: law {law_name} on {cell} ({} ms cycle, {}); waiting for the robot on {}",
        cycle_ns / 1_000_000,
        conventions(cfg),
        cfg.rsi.listen
    );
    #[cfg(feature = "ros2")]
    let feed = ros2.feed.take();
    #[cfg(not(feature = "ros2"))]
    let feed = None;
    let mut on_event = |e: Event| {
        #[cfg(feature = "ros2")]
        ros2.offer(&e);
        if let Err(TrySendError::Full(_)) = tx.try_send(e) {
            overflow += 1;
        }
    };
    let end = match ur_rtde {
        Some(rtde) => outerloop_driver::robots::ur::run(
            &ur_config(cfg, &udp, cycle_ns),
            rtde,
            &mut core,
            &stop,
            feed.as_ref(),
            &mut on_event,
        ),
        None => run_with_feed(&udp, &mut core, &stop, feed.as_ref(), &mut on_event),
    };
    drop(tx);
    #[cfg(feature = "ros2")]
    let ros2_lines = ros2.finish();
    #[cfg(not(feature = "ros2"))]
    let ros2_lines: Vec<String> = Vec::new();
    let (mut w, cycles, events) = writer
        .join()
        .map_err(|_| anyhow::anyhow!("log writer panicked"))??;
    let why = end_in_words(&end, cfg);
    let totals = end_report(&mut w, &core, &why, (cycles, events, overflow), &ros2_lines)?;
    w.flush()?;
    println!("{totals}; log {}", log_path.display());
    if let Some(m) = core.law().map_state() {
        let provenance = outerloop_spec::artifact::Provenance {
            tool: format!("outerloop drive {}", env!("CARGO_PKG_VERSION")),
            source: log_path.display().to_string(),
            source_kind: "robot".into(),
            robot: Some(robot_name.clone()),
            cycle_ms: cycle_ns as f64 * 1e-6,
            rows: cycles as usize,
            residual: None,
            created_utc: outerloop_spec::artifact::utc_now(),
        };
        let f = outerloop_spec::map_file::MapFile::from_state(&m, provenance);
        std::fs::write(&map_path, f.to_toml()).with_context(|| map_path.display().to_string())?;
        println!(
            "outerloop drive: the path map ({} bins) saved to {} (a law's map_file for the next run on the same part)",
            m.bins.len(),
            map_path.display()
        );
    }
    outcome(end, &why, &core)
}

/// The run's outcome from how its loop ended (a robot that never came, or a loop error, fail
/// the run), said on the console with its exit status.
fn outcome(end: std::io::Result<RunEnd>, why: &str, core: &DriverCore) -> Result<Outcome> {
    let outcome = match end {
        Ok(RunEnd::NoRobot(_)) => bail!("{why}"),
        Err(e) => return Err(e).context("robot loop"),
        Ok(end) => Outcome::of(end, core.stop_cause()),
    };
    eprintln!(
        "outerloop drive: exit status {} ({})",
        outcome.exit_code(),
        outcome.describe()
    );
    Ok(outcome)
}

/// Without the ros2 feature a `[ros2]` section is refused (its inputs unused).
#[cfg(not(feature = "ros2"))]
fn no_ros2<T>(config: &Path, cfg: &DriveConfig, _unused: T) -> Result<()> {
    if cfg.ros2.is_some() {
        bail!(
            "{}: [ros2]: this outerloop was built without ROS 2; build it with `cargo build --release -p outerloop-cli --features ros2` (docs/ros2.md)",
            config.display()
        );
    }
    Ok(())
}

/// The interface's cycle, which must be the one the law was built for (the scenario's).
fn same_cycle(config: &Path, cycle_ns: i64, scenario_cycle_ns: i64) -> Result<i64> {
    if cycle_ns != scenario_cycle_ns {
        return Err(field_err(
            config,
            "rsi.cycle_ms",
            cycle_ns / 1_000_000,
            &format!(
                "the law is built for the scenario's {} ms cycle: set the scenario's [plant] cycle_ms to the interface's",
                scenario_cycle_ns as f64 * 1e-6
            ),
        ));
    }
    Ok(cycle_ns)
}

/// The fields of the config the run checks besides limits and watchdog: times, the real-time
/// settings, the log's capacity.
fn check_run_fields(config: &Path, cfg: &DriveConfig) -> Result<()> {
    check_times(config, cfg)?;
    check_realtime(config, &cfg.realtime)?;
    if !(1..=MAX_LOG_CAPACITY).contains(&cfg.log.capacity) {
        return Err(field_err(
            config,
            "log.capacity",
            cfg.log.capacity,
            &format!("must be 1..={MAX_LOG_CAPACITY} events"),
        ));
    }
    Ok(())
}

/// The operator's stop flag, set by Ctrl-C (or SIGTERM).
fn operator_stop() -> std::sync::Arc<AtomicBool> {
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    if let Err(e) =
        ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed))
    {
        eprintln!("warning: Ctrl-C handler not installed ({e}); end the run by stopping the robot");
    }
    stop
}

/// The UR loop's settings from the config.
fn ur_config(
    cfg: &DriveConfig,
    udp: &UdpConfig,
    cycle_ns: i64,
) -> outerloop_driver::robots::ur::UrConfig {
    outerloop_driver::robots::ur::UrConfig {
        rtde: SocketAddr::new(
            cfg.rsi.robot_ip,
            cfg.rsi.rtde_port.unwrap_or(DEFAULT_RTDE_PORT),
        ),
        reverse_listen: cfg.rsi.listen,
        sensor_listen: cfg.rsi.sensor_listen,
        frequency_hz: 1e9 / cycle_ns as f64,
        silence: udp.silence,
        connect_timeout: udp.connect_timeout.unwrap_or(Duration::from_secs(3600)),
        stop_frames: cfg.rsi.stop_frames,
    }
}

/// The run's end in the log and on the console: the ROS 2 bridge's lines, the totals (returned
/// for the last line), and a warning when the limits acted in normal operation.
fn end_report(
    w: &mut impl Write,
    core: &DriverCore,
    why: &str,
    (cycles, events, overflow): (u64, u64, u64),
    ros2_lines: &[String],
) -> Result<String> {
    let st = core.stats();
    let stop_cause = core.stop_cause().map(|c| c.to_string());
    let totals = format!(
        "ended ({why}): {} cycles answered in {} session(s), {} limited, {} lost, {} late, {} duplicated, {} reordered, {} malformed, {} rejected, {} foreign; robot-reported Delay {}; stop cause: {}; log {} cycles + {} events, {} dropped (channel full)",
        st.cycles,
        st.sessions,
        st.limited,
        st.lost,
        st.late,
        st.duplicates,
        st.reordered,
        st.malformed,
        st.rejected,
        st.foreign,
        st.robot_delay,
        stop_cause.as_deref().unwrap_or("none"),
        cycles,
        events,
        overflow
    );
    for line in ros2_lines {
        eprintln!("outerloop drive: ros2 {line}");
        writeln!(w, "# ros2 {line}")?;
    }
    writeln!(w, "# end: {totals}")?;
    // Limits that shape most cycles are a filter in the loop, not a guard: say so.
    if st.cycles >= 100 && st.limited * 10 > st.cycles {
        let line = format!(
            "the [limits] changed {:.0} % of the commands: they act in normal operation and add lag to the loop (the certificate does not model them); at short cycles allow more acceleration (a smaller accel_time_s) and a larger max_step_deg, and check the law with the same [limits] in its scenario (`outerloop run`)",
            100.0 * st.limited as f64 / st.cycles as f64
        );
        eprintln!("warning: {line}");
        writeln!(w, "# warning: {line}")?;
    }
    Ok(totals)
}

/// The safety limits of `[limits]` for `robot`, checked.
pub(crate) fn safety_limits(
    config: &Path,
    cfg: &DriveConfig,
    robot: &Robot,
) -> Result<SafetyLimits> {
    Ok(cfg
        .limits
        .to_limits(robot, &config.display().to_string(), "limits")?)
}

/// The sensor watchdog of `[watchdog]`: each field finite and within its range, named when
/// not (an infinite gap turned the watchdog off, NaN became 0).
pub(crate) fn watchdog_of(config: &Path, cfg: &DriveConfig) -> Result<SensorWatchdog> {
    let w = &cfg.watchdog;
    // (field, value, whether 0 is allowed): a gap must be positive, a prediction may be 0.
    // A gap of at least 1 ms (a sensor is not faster than that), a prediction of 0 or more.
    for (field, v, lo, hi) in [
        ("watchdog.expected_ms", w.expected_ms, 1.0, 10_000.0),
        ("watchdog.predict_ms", w.predict_ms, 0.0, 60_000.0),
    ] {
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(field_err(
                config,
                field,
                v,
                &format!("must be a finite number of ms in [{lo}, {hi}]"),
            ));
        }
    }
    let ns = |v: f64| (v * 1e6).round() as i64;
    SensorWatchdog::new(ns(w.expected_ms), ns(w.predict_ms))
        .map_err(|e| field_err(config, "watchdog", w.expected_ms, &e.to_string()))
}

/// `[rsi]` times that a loop would otherwise round up: zero is refused, not made 1 ms.
pub(crate) fn check_times(config: &Path, cfg: &DriveConfig) -> Result<()> {
    // Silence ends a run: up to a minute. Waiting for the first frame: up to a day.
    for (field, v, hi) in [
        ("rsi.silence_ms", Some(cfg.rsi.silence_ms), 60_000),
        (
            "rsi.connect_timeout_ms",
            cfg.rsi.connect_timeout_ms,
            86_400_000,
        ),
    ] {
        if let Some(v) = v
            && !(1..=hi).contains(&v)
        {
            return Err(field_err(config, field, v, &format!("must be 1..={hi} ms")));
        }
    }
    if !(1..=10_000).contains(&cfg.rsi.stop_frames) {
        return Err(field_err(
            config,
            "rsi.stop_frames",
            cfg.rsi.stop_frames,
            "must be 1..=10000",
        ));
    }
    Ok(())
}

/// The adapter of `cfg.protocol` (UR: with the RTDE connection made), refusing a field of
/// another protocol by name.
pub(crate) fn robot_protocol(
    config: &Path,
    cfg: &DriveConfig,
    settings: &DriverSettings,
    cycle_ns: i64,
) -> Result<(Box<dyn Protocol>, Option<std::net::TcpStream>)> {
    let mut ur_rtde: Option<std::net::TcpStream> = None;
    let protocol: Box<dyn Protocol> = match cfg.protocol {
        ProtocolName::Rsi => Box::new(Rsi {
            sen_type: settings.sen_type.clone(),
            stop_element: settings.stop_element.clone(),
        }),
        ProtocolName::Egm => {
            if cfg.rsi.stop_element.is_some() {
                return Err(field_err(
                    config,
                    "rsi.stop_element",
                    "…",
                    "EGM has no stop request in its messages (the RAPID program's EGMRunJoint ends on its own conditions): remove it",
                ));
            }
            Box::new(Egm::new((cycle_ns / 1_000_000) as u64))
        }
        ProtocolName::Ur => {
            if cfg.rsi.stop_element.is_some() {
                return Err(field_err(
                    config,
                    "rsi.stop_element",
                    "…",
                    "UR's script ends on the reverse interface's IDLE mode, sent once a stop has braked to rest: remove it",
                ));
            }
            let rtde = SocketAddr::new(
                cfg.rsi.robot_ip,
                cfg.rsi.rtde_port.unwrap_or(DEFAULT_RTDE_PORT),
            );
            let timeout =
                Duration::from_millis(cfg.rsi.connect_timeout_ms.unwrap_or(60_000).max(1));
            eprintln!("outerloop drive: connecting to RTDE at {rtde}");
            let (stream, recipe) =
                outerloop_driver::robots::ur::connect_rtde(rtde, 1e9 / cycle_ns as f64, timeout)
                    .with_context(|| {
                        format!(
                            "{}: RTDE at {rtde} (rsi.robot_ip, rsi.rtde_port)",
                            config.display()
                        )
                    })?;
            ur_rtde = Some(stream);
            Box::new(Ur {
                recipe,
                read_timeout_ms: ur_read_timeout_ms(cycle_ns),
            })
        }
    };
    Ok((protocol, ur_rtde))
}

/// The UDP loop's settings from `[rsi]` and `[realtime]`.
pub(crate) fn udp_config(cfg: &DriveConfig) -> UdpConfig {
    UdpConfig {
        listen: cfg.rsi.listen,
        robot_ip: cfg.rsi.robot_ip,
        robot_port: cfg.rsi.robot_port,
        new_port_after: cfg
            .rsi
            .adopt_new_port
            .then(|| Duration::from_secs_f64(cfg.rsi.session_gap_ms * 1e-3)),
        sensor_listen: cfg.rsi.sensor_listen,
        silence: Duration::from_millis(cfg.rsi.silence_ms.max(1)),
        connect_timeout: cfg
            .rsi
            .connect_timeout_ms
            .map(|m| Duration::from_millis(m.max(1))),
        stop_frames: cfg.rsi.stop_frames,
        busy_poll: match busy_poll_refusal(&cfg.realtime, rt_runtime_us()) {
            Some(why) => {
                eprintln!("warning: {why}");
                false
            }
            None => cfg.realtime.busy_poll,
        },
    }
}

/// What the log writer returns: the log (to append the end), cycles and other events written.
pub(crate) type LogWritten = Result<(std::io::BufWriter<std::fs::File>, u64, u64)>;

/// The log writer thread: every cycle of `rx` as a CSV row of `log`, every sample as a row of
/// `samples`, every other event as a `#` line with its IPOC (sessions, the IPOC unit and stops
/// also on the console); `header` is the first line.
pub(crate) fn spawn_log_writer(
    (log, samples): (std::fs::File, std::fs::File),
    rx: std::sync::mpsc::Receiver<Event>,
    header: String,
    sample_law: String,
    rsi: bool,
) -> std::thread::JoinHandle<LogWritten> {
    std::thread::spawn(move || -> LogWritten {
        let mut w = std::io::BufWriter::new(log);
        let mut samples = csv::Writer::from_writer(samples);
        samples.write_record(outerloop_spec::samples::SAMPLE_HEADER)?;
        writeln!(w, "{header}")?;
        let mut head = "k,ipoc,t_s,compute_us,robot_delay".to_owned();
        for p in ["q_actual", "q_request", "q_command", "ak"] {
            for j in 1..=DOF {
                head.push_str(&format!(",{p}_a{j}_rad"));
            }
        }
        head.push_str(",following_error_rad,verdict,sensor,law_failed");
        writeln!(w, "{head}")?;
        let (mut cycles, mut other) = (0u64, 0u64);
        let mut t_s = 0.0;
        for e in rx {
            match e {
                Event::Cycle(r, ns) => {
                    cycles += 1;
                    t_s = r.t_ns as f64 * 1e-9;
                    write!(
                        w,
                        "{},{},{:.6},{:.1},{}",
                        r.k,
                        r.ipoc,
                        t_s,
                        ns as f64 * 1e-3,
                        r.robot_delay.map_or(String::new(), |d| d.to_string())
                    )?;
                    for v in r
                        .q_actual
                        .iter()
                        .chain(&r.q_request)
                        .chain(&r.q_command)
                        .chain(&r.ak)
                    {
                        write!(w, ",{v:.9}")?;
                    }
                    writeln!(
                        w,
                        ",{:.6},\"{:?}\",\"{:?}\",{}",
                        r.following_error,
                        r.verdict,
                        r.sensor,
                        u8::from(r.law_failed)
                    )?;
                }
                Event::Sample(s) => {
                    samples
                        .write_record(outerloop_spec::samples::sample_record(&sample_law, &s))?;
                }
                other_event => {
                    other += 1;
                    let line = describe(&other_event, rsi);
                    if let Event::Stop { .. } | Event::Session(_) | Event::IpocUnit(_) = other_event
                    {
                        eprintln!("outerloop drive: t = {t_s:.3} s: {line}");
                    }
                    writeln!(w, "# {line}")?;
                }
            }
        }
        samples.flush()?;
        Ok((w, cycles, other))
    })
}

/// The protocol's conventions in words, for the console.
pub(crate) fn conventions(cfg: &DriveConfig) -> String {
    match cfg.protocol {
        ProtocolName::Egm => "ABB EGM, joint mode, absolute set-points".to_owned(),
        ProtocolName::Ur => {
            "Universal Robots, RTDE state, reverse-interface servoj set-points".to_owned()
        }
        ProtocolName::Rsi => format!(
            "KUKA RSI, IPOC unit {}, AK reference {}",
            cfg.rsi.ipoc_unit, cfg.rsi.ak_reference
        ),
    }
}

/// How the loop ended, in words.
pub(crate) fn end_in_words(end: &std::io::Result<RunEnd>, cfg: &DriveConfig) -> String {
    match end {
        Ok(RunEnd::RobotSilent) => "robot silent".to_owned(),
        Ok(RunEnd::Stopped) => "stopped by the operator, robot braked to rest".to_owned(),
        Ok(RunEnd::StoppedUnanswered) => {
            "stopped by the operator while no robot frame was being answered (before the first frame, or frames rejected): nothing was driven after the stop".to_owned()
        }
        Ok(RunEnd::Finished) => "the motion is complete, robot at rest".to_owned(),
        Ok(RunEnd::Halted) => {
            if cfg.rsi.stop_element.is_some() {
                "stopped by the monitor, robot braked to rest, stop element sent".to_owned()
            } else {
                "stopped by the monitor, robot braked to rest".to_owned()
            }
        }
        Ok(RunEnd::NoRobot(None)) => "no frame from the robot within connect_timeout_ms".to_owned(),
        Ok(RunEnd::NoRobot(Some(a))) => format!(
            "no frame from the robot ({}) within connect_timeout_ms; datagrams came from {a} instead: check robot_ip / robot_port",
            cfg.rsi.robot_ip
        ),
        Err(e) => format!("socket error: {e}"),
    }
}

/// One log event as a line (the robot's clock first, as `ipoc=`, where the event has one;
/// angles in degrees). `rsi`: in KUKA RSI's words (AK, AIPos/ASPos, IPOC); otherwise in the
/// protocol-neutral ones (EGM and UR send absolute set-points).
pub(crate) fn describe(e: &Event, rsi: bool) -> String {
    match e {
        Event::Cycle(r, _) => format!("ipoc={} cycle {}", r.ipoc, r.k),
        Event::Session(s) => format!(
            "ipoc={} session start ({:?}): {} = [{}] deg",
            s.ipoc,
            s.cause,
            match (rsi, s.setpoint) {
                (true, true) => "AK relative to ASPos",
                (true, false) => "AK relative to AIPos",
                (false, true) => "reference joints (the robot's set-point)",
                (false, false) => "reference joints (measured)",
            },
            s.reference
                .iter()
                .map(|v| format!("{:.4}", v.to_degrees()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Event::IpocUnit(u) if rsi => format!("IPOC unit {u:?} (from the handshake)"),
        Event::IpocUnit(u) => format!("robot clock unit {u:?} (from the handshake)"),
        Event::Lost { ipoc, frames } => format!("ipoc={ipoc} lost {frames} frame(s) before it"),
        Event::Repeated { ipoc } => format!("ipoc={ipoc} repeated, answered again"),
        Event::Held { ipoc } => {
            format!(
                "ipoc={ipoc} held: a frame of a new session not yet confirmed, answered with zero correction"
            )
        }
        Event::Late { ipoc } => format!("ipoc={} late: skipped for a newer frame", opt(ipoc)),
        Event::Ignored { ipoc, why } => format!("ipoc={} ignored: {why:?}", opt(ipoc)),
        Event::Foreign(a) => format!("ipoc= foreign datagram from {a}, rejected"),
        Event::NewPort { old, new } => format!(
            "ipoc= the robot's port {} fell silent and its IP now sends from {new}: adopted (its frames start a session as a restart does)",
            old.port()
        ),
        Event::BadSensorMessage(e) => format!("ipoc= bad sensor message: {e}"),
        Event::Sample(s) => format!(
            "sample of sensor {} captured at {} ns",
            s.sensor, s.capture_ns
        ),
        Event::Stop { ipoc, cause } => format!("ipoc={ipoc} stop: {cause}"),
    }
}

pub(crate) fn opt(v: &Option<u64>) -> String {
    v.map_or("?".to_owned(), |v| v.to_string())
}
