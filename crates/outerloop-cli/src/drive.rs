//! `outerloop drive CONFIG.toml`: the full stack against a robot speaking KUKA RSI (a real one or
//! `outerloop-rsi-peer`). The law comes from a scenario's `[[law]]` (robot, reference and
//! sensor model as the scenario describes the cell); the limits, the watchdog and the sockets
//! come from the config. The cycle log is written by a separate thread from a bounded channel;
//! the real-time loop never blocks on it, and overflow is counted and reported.

use std::io::Write;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{TrySendError, sync_channel};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use outerloop::kinematics::DOF;
use outerloop::safety::{SafetyLimits, SafetyMonitor, SensorWatchdog};
use outerloop_rsi::driver::DriverCore;
use outerloop_rsi::udp::{Event, RunEnd, UdpConfig, run};
use serde::Deserialize;

use crate::sim::load;

/// The drive configuration file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// The scenario describing the cell (relative to this file); its `[[law]]` named `law` runs.
    pub scenario: PathBuf,
    /// Name of the law in the scenario.
    pub law: String,
    /// Sockets.
    pub rsi: RsiSection,
    /// Safety limits.
    pub limits: LimitsSection,
    /// Sensor watchdog.
    pub watchdog: WatchdogSection,
    /// Cycle log.
    pub log: LogSection,
    /// Real-time options of the driver thread (all off by default).
    #[serde(default)]
    pub realtime: RealtimeSection,
}

/// `[realtime]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSection {
    /// SCHED_FIFO priority 1..=99 for the driver thread.
    pub fifo_priority: Option<i32>,
    /// Lock all memory (mlockall) so that no page fault stalls a cycle.
    #[serde(default)]
    pub lock_memory: bool,
    /// Pin the driver thread to this CPU.
    pub cpu: Option<usize>,
    /// Busy-poll the robot socket instead of sleeping in `recv` (a whole core; pair it with
    /// `cpu` on an isolated core).
    #[serde(default)]
    pub busy_poll: bool,
}

/// Why `busy_poll` must not run as configured, if it must not: a busy-polling SCHED_FIFO thread
/// never sleeps, so the kernel's real-time throttling (`sched_rt_runtime_us` of every
/// `sched_rt_period_us`, by default 950 ms of 1 s) stops it for the rest of every period, tens of
/// ms in which no cycle is answered. `rt_runtime_us` is that setting (`-1`: throttling off).
fn busy_poll_refusal(rt: &RealtimeSection, rt_runtime_us: Option<i64>) -> Option<String> {
    if !rt.busy_poll || rt.fifo_priority.is_none() || rt_runtime_us == Some(-1) {
        return None;
    }
    Some(format!(
        "busy_poll with fifo_priority: the kernel throttles real-time threads (sched_rt_runtime_us = {}), which would stop the spinning driver for tens of ms every second; set /proc/sys/kernel/sched_rt_runtime_us to -1 on a machine with an isolated core for the driver, or drop one of the two. Continuing without busy_poll",
        rt_runtime_us.map_or("unknown".to_owned(), |v| v.to_string())
    ))
}

/// The kernel's real-time throttling budget, µs per period (`-1`: off), if readable.
fn rt_runtime_us() -> Option<i64> {
    std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Applies the real-time options to the calling thread; each refusal is reported with what to
/// do about it, and the run continues without it.
#[allow(unsafe_code)]
fn apply_realtime(rt: &RealtimeSection) {
    if rt.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions; it only changes paging.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r != 0 {
            eprintln!(
                "warning: mlockall refused ({}): raise the memlock limit (ulimit -l, limits.conf) or run with CAP_IPC_LOCK; continuing without",
                std::io::Error::last_os_error()
            );
        }
    }
    if let Some(p) = rt.fifo_priority {
        let param = libc::sched_param { sched_priority: p };
        // SAFETY: `param` is a valid sched_param for the duration of the call; pid 0 = this thread.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if r != 0 {
            eprintln!(
                "warning: SCHED_FIFO priority {p} refused ({}): run as root, grant CAP_SYS_NICE, or set an rtprio limit in /etc/security/limits.conf; continuing with normal scheduling",
                std::io::Error::last_os_error()
            );
        }
    }
    if let Some(cpu) = rt.cpu {
        // SAFETY: the cpu_set_t is zero-initialised and filled with the libc macros' equivalents
        // before the call; its size is passed.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            eprintln!(
                "warning: pinning to CPU {cpu} refused ({}); continuing unpinned",
                std::io::Error::last_os_error()
            );
        }
    }
}

/// `[rsi]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RsiSection {
    /// Address the robot sends to, e.g. `0.0.0.0:49152`.
    pub listen: SocketAddr,
    /// The robot controller's address; datagrams from elsewhere are dropped.
    pub robot_ip: IpAddr,
    /// Address for `OLS1` sensor messages (omit: none).
    pub sensor_listen: Option<SocketAddr>,
    /// The configured SENTYPE.
    pub sen_type: String,
    /// Robot silence that ends the run, ms (counted from the first robot frame).
    pub silence_ms: u64,
    /// How long to wait for the robot's first frame, ms (omit: until it comes).
    pub connect_timeout_ms: Option<u64>,
}

/// `[limits]`: degrees and millimetres, as on the pendant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSection {
    /// Largest command step per cycle, deg, per joint.
    pub max_step_deg: [f64; DOF],
    /// Largest correction from the start pose, deg, per joint.
    pub max_total_deg: [f64; DOF],
    /// Fraction of the robot model's joint speeds allowed.
    pub speed_fraction: f64,
    /// Time to reach the allowed speed at the acceleration limit, s.
    pub accel_time_s: f64,
    /// Workspace box of the flange, lower corner, mm.
    pub workspace_min_mm: [f64; 3],
    /// Upper corner, mm.
    pub workspace_max_mm: [f64; 3],
}

/// `[watchdog]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogSection {
    /// Longest normal gap between samples of the law's sensor, ms.
    pub expected_ms: f64,
    /// How long prediction may bridge a dropout before the correction is brought to hold, ms.
    pub predict_ms: f64,
}

/// `[log]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSection {
    /// CSV file (relative to this file).
    pub file: PathBuf,
    /// Events the channel holds before overflow is counted.
    pub capacity: usize,
}

fn field_err(
    file: &Path,
    field: &str,
    value: impl std::fmt::Display,
    reason: &str,
) -> anyhow::Error {
    anyhow::anyhow!("{}: {field} = {value}: {reason}", file.display())
}

/// `outerloop drive`.
pub fn drive(config: &Path) -> Result<()> {
    let text = std::fs::read_to_string(config).with_context(|| config.display().to_string())?;
    let cfg: DriveConfig = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: {}", config.display(), e.message()))?;
    let base = config.parent().unwrap_or(Path::new("."));
    let l = load(Some(&base.join(&cfg.scenario)))?;
    let built = l.scenario.build(&l.file)?;
    let (i, spec) = l
        .scenario
        .law
        .iter()
        .enumerate()
        .find(|(_, s)| s.display_name() == cfg.law)
        .ok_or_else(|| {
            field_err(
                config,
                "law",
                format!("\"{}\"", cfg.law),
                "no [[law]] of that name in the scenario",
            )
        })?;
    let law = spec.build(
        &l.scenario,
        &built.sim,
        built.reference,
        &l.file,
        &format!("law[{i}]"),
    )?;
    let lim = &cfg.limits;
    if !(lim.speed_fraction > 0.0 && lim.speed_fraction <= 1.0) {
        return Err(field_err(
            config,
            "limits.speed_fraction",
            lim.speed_fraction,
            "must be in (0, 1]",
        ));
    }
    if lim.accel_time_s.is_nan() || lim.accel_time_s <= 0.0 {
        return Err(field_err(
            config,
            "limits.accel_time_s",
            lim.accel_time_s,
            "must be positive",
        ));
    }
    let robot = built.sim.robot.clone();
    let max_speed = robot.max_speed.map(|v| v * lim.speed_fraction);
    let limits = SafetyLimits {
        max_step: lim.max_step_deg.map(f64::to_radians),
        max_total: lim.max_total_deg.map(f64::to_radians),
        max_speed,
        max_accel: max_speed.map(|v| v / lim.accel_time_s),
        workspace_min: lim.workspace_min_mm.map(|v| v * 1e-3),
        workspace_max: lim.workspace_max_mm.map(|v| v * 1e-3),
    };
    limits
        .validate()
        .map_err(|e| field_err(config, "limits", "…", &e.to_string()))?;
    let ms = |v: f64| (v * 1e6).round() as i64;
    let watchdog =
        SensorWatchdog::new(ms(cfg.watchdog.expected_ms), ms(cfg.watchdog.predict_ms))
            .map_err(|e| field_err(config, "watchdog", cfg.watchdog.expected_ms, &e.to_string()))?;
    if cfg.log.capacity == 0 {
        bail!("{}: log.capacity = 0: must be positive", config.display());
    }
    let mut core = DriverCore::new(
        law,
        Box::new(move |q| SafetyMonitor::new(robot.clone(), limits, q)),
        watchdog,
        built.sim.task.sensor,
        &cfg.rsi.sen_type,
        built.sim.plant.cycle_ns,
    );
    let udp = UdpConfig {
        listen: cfg.rsi.listen,
        robot_ip: cfg.rsi.robot_ip,
        sensor_listen: cfg.rsi.sensor_listen,
        silence: Duration::from_millis(cfg.rsi.silence_ms.max(1)),
        connect_timeout: cfg
            .rsi
            .connect_timeout_ms
            .map(|m| Duration::from_millis(m.max(1))),
        busy_poll: match busy_poll_refusal(&cfg.realtime, rt_runtime_us()) {
            Some(why) => {
                eprintln!("warning: {why}");
                false
            }
            None => cfg.realtime.busy_poll,
        },
    };
    // The log writer.
    let log_path = base.join(&cfg.log.file);
    let (tx, rx) = sync_channel::<Event>(cfg.log.capacity);
    let path = log_path.clone();
    let writer = std::thread::spawn(move || -> Result<(u64, u64)> {
        let f = std::fs::File::create(&path).with_context(|| path.display().to_string())?;
        let mut w = std::io::BufWriter::new(f);
        let mut head = "k,ipoc,t_s,compute_us".to_owned();
        for p in ["q_actual", "q_request", "q_command"] {
            for j in 1..=DOF {
                head.push_str(&format!(",{p}_a{j}_rad"));
            }
        }
        head.push_str(",verdict,sensor,law_failed");
        writeln!(w, "{head}")?;
        let (mut cycles, mut other) = (0u64, 0u64);
        for e in rx {
            match e {
                Event::Cycle(r, ns) => {
                    cycles += 1;
                    write!(
                        w,
                        "{},{},{:.6},{:.1}",
                        r.k,
                        r.ipoc,
                        r.t_ns as f64 * 1e-9,
                        ns as f64 * 1e-3
                    )?;
                    for v in r.q_actual.iter().chain(&r.q_request).chain(&r.q_command) {
                        write!(w, ",{v:.9}")?;
                    }
                    writeln!(
                        w,
                        ",\"{:?}\",\"{:?}\",{}",
                        r.verdict,
                        r.sensor,
                        u8::from(r.law_failed)
                    )?;
                }
                other_event => {
                    other += 1;
                    writeln!(w, "# {other_event:?}")?;
                }
            }
        }
        w.flush()?;
        Ok((cycles, other))
    });
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) =
            ctrlc::set_handler(move || stop.store(true, std::sync::atomic::Ordering::Relaxed))
        {
            eprintln!(
                "warning: Ctrl-C handler not installed ({e}); end the run by stopping the robot"
            );
        }
    }
    apply_realtime(&cfg.realtime);
    let mut overflow = 0u64;
    eprintln!(
        "outerloop drive: law {} on {} ({} ms cycle); waiting for the robot on {}",
        cfg.law,
        l.file,
        built.sim.plant.cycle_ns / 1_000_000,
        cfg.rsi.listen
    );
    let end = run(&udp, &mut core, &stop, &mut |e| {
        if let Err(TrySendError::Full(_)) = tx.try_send(e) {
            overflow += 1;
        }
    });
    drop(tx);
    let logged = writer
        .join()
        .map_err(|_| anyhow::anyhow!("log writer panicked"))??;
    let st = core.stats();
    let why = match &end {
        Ok(RunEnd::RobotSilent) => "robot silent".to_owned(),
        Ok(RunEnd::Stopped) => "stopped by Ctrl-C, robot braked to rest".to_owned(),
        Err(e) => format!("socket error: {e}"),
    };
    println!(
        "ended ({why}): {} cycles answered, {} lost, {} duplicated, {} reordered, {} malformed; robot-reported late count {}; log {} cycles + {} events in {}, {} dropped (channel full)",
        st.cycles,
        st.lost,
        st.duplicates,
        st.reordered,
        st.malformed,
        st.robot_delay,
        logged.0,
        logged.1,
        log_path.display(),
        overflow
    );
    end.map(|_| ()).context("RSI loop")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn busy_poll_under_fifo_is_refused_while_the_kernel_throttles() {
        let rt = |busy_poll, fifo_priority| RealtimeSection {
            busy_poll,
            fifo_priority,
            ..RealtimeSection::default()
        };
        let why = busy_poll_refusal(&rt(true, Some(50)), Some(950_000)).unwrap();
        assert!(why.contains("sched_rt_runtime_us = 950000"), "{why}");
        assert!(busy_poll_refusal(&rt(true, Some(50)), None).is_some());
        assert_eq!(busy_poll_refusal(&rt(true, Some(50)), Some(-1)), None);
        assert_eq!(busy_poll_refusal(&rt(true, None), Some(950_000)), None);
        assert_eq!(busy_poll_refusal(&rt(false, Some(50)), Some(950_000)), None);
    }
}
