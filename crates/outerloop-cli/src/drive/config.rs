//! The drive config file: its sections, their defaults and checks, the real-time settings.

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use anyhow::Result;
use outerloop::kinematics::DOF;
use outerloop_driver::robots::kuka_rsi::{self};
use serde::Deserialize;

/// The drive configuration file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// The scenario describing the cell (relative to this file); its `[[law]]` named `law` runs.
    pub scenario: PathBuf,
    /// Name of the law in the scenario.
    pub law: String,
    /// The robot's protocol: `rsi` (KUKA RSI, the default) or `egm` (ABB EGM joint mode; the
    /// `[rsi]` section then gives its sockets and session settings, `sen_type` is not used and
    /// `stop_element` refused).
    #[serde(default)]
    pub protocol: ProtocolName,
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
    /// Following monitor (on by default with a generic loop model).
    #[serde(default)]
    pub following: FollowingSection,
    /// Let the law learn its parts on the *simulated* cell (`feedforward = "identify"`, the
    /// built-in eq. 19 fit, an observer from the scenario's plant). Right only against
    /// `outerloop-rsi-peer`, which simulates the same cell; on a robot, identify and fit on
    /// the robot's own logs and give the files.
    #[serde(default)]
    pub simulated_artifacts: bool,
    /// ROS 2 sensor topics and state publishing (see docs/ros2.md).
    #[cfg(feature = "ros2")]
    pub ros2: Option<outerloop_ros2::Ros2Config>,
    /// ROS 2 (refused: built without the `ros2` feature).
    #[cfg(not(feature = "ros2"))]
    pub ros2: Option<toml::Value>,
}

/// `[following]`: the robot must be where the commands should have brought it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowingSection {
    /// Whether the monitor runs.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Dead time of the robot's loop, cycles (declared: the band's slow end; default for the
    /// certificate 2).
    pub dead_time_cycles: Option<usize>,
    /// Lag of the robot's loop, ms (declared: the band's slow end; default for the
    /// certificate 60).
    pub time_constant_ms: Option<f64>,
    /// Judge with the commissioning band even when a loop model is known.
    #[serde(default)]
    pub commissioning: bool,
    /// Inner-loop parameter file (`outerloop identify`) whose observer model to use instead.
    pub params: Option<PathBuf>,
    /// Largest |actual − expected| per joint, deg.
    #[serde(default = "default_following_tolerance")]
    #[serde(deserialize_with = "outerloop_spec::exact::array")]
    pub tolerance_deg: [f64; DOF],
}

pub(crate) fn yes() -> bool {
    true
}

/// The loop model the certificate assumes when none is declared or identified.
pub(crate) const DEFAULT_DEAD_TIME: usize = 2;

pub(crate) const DEFAULT_LAG_MS: f64 = 60.0;

pub(crate) fn default_following_tolerance() -> [f64; DOF] {
    [0.5; DOF]
}

impl Default for FollowingSection {
    fn default() -> Self {
        FollowingSection {
            enabled: true,
            dead_time_cycles: None,
            time_constant_ms: None,
            commissioning: false,
            params: None,
            tolerance_deg: default_following_tolerance(),
        }
    }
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
pub(crate) fn busy_poll_refusal(
    rt: &RealtimeSection,
    rt_runtime_us: Option<i64>,
) -> Option<String> {
    if !rt.busy_poll || rt.fifo_priority.is_none() || rt_runtime_us == Some(-1) {
        return None;
    }
    Some(format!(
        "busy_poll with fifo_priority: the kernel throttles real-time threads (sched_rt_runtime_us = {}), which would stop the spinning driver for tens of ms every second; set /proc/sys/kernel/sched_rt_runtime_us to -1 on a machine with an isolated core for the driver, or drop one of the two. Continuing without busy_poll",
        rt_runtime_us.map_or("unknown".to_owned(), |v| v.to_string())
    ))
}

/// The kernel's real-time throttling budget, µs per period (`-1`: off), if readable.
pub(crate) fn rt_runtime_us() -> Option<i64> {
    std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Refuses `[realtime]` values no kernel accepts, by name, before anything runs: a SCHED_FIFO
/// priority outside 1..=99, a CPU this machine does not have (`cpu = 4096` overran the CPU
/// set).
pub(crate) fn check_realtime(config: &Path, rt: &RealtimeSection) -> Result<()> {
    if let Some(p) = rt.fifo_priority
        && !(1..=99).contains(&p)
    {
        return Err(field_err(
            config,
            "realtime.fifo_priority",
            p,
            "must be 1..=99 (SCHED_FIFO priorities)",
        ));
    }
    if let Some(cpu) = rt.cpu {
        let cpus = std::thread::available_parallelism()
            .map_or(1, usize::from)
            .max(cpus_configured().unwrap_or(0));
        if cpu >= cpus {
            return Err(field_err(
                config,
                "realtime.cpu",
                cpu,
                &format!("this machine has CPUs 0..={} (count from 0)", cpus - 1),
            ));
        }
    }
    Ok(())
}

/// CPUs the kernel knows of (online or not), bounded by the CPU set's size.
#[allow(unsafe_code)]
pub(crate) fn cpus_configured() -> Option<usize> {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n)
        .ok()
        .map(|n| n.min(libc::CPU_SETSIZE as usize))
}

/// Applies the real-time options to the calling thread; each refusal is reported with what to
/// do about it, and the run continues without it.
#[allow(unsafe_code)]
pub(crate) fn apply_realtime(rt: &RealtimeSection) {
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
    /// The interface cycle, ms (4 or 12; omit: the scenario's cycle, with a note).
    pub cycle_ms: Option<u64>,
    /// The robot's source port (omit: learned from its first frame).
    pub robot_port: Option<u16>,
    /// IPOC unit: `auto` (detected at the handshake), `ms` (KRC) or `cycle`.
    #[serde(default)]
    pub ipoc_unit: IpocUnitName,
    /// What AK is relative to: `auto` (ASPos if sent, else AIPos), `ASPos` or `AIPos`.
    #[serde(default)]
    pub ak_reference: AkReferenceName,
    /// IPOC gap that starts a new session unless the robot's Delay counted it, ms.
    #[serde(default = "default_session_gap_ms")]
    pub session_gap_ms: f64,
    /// Frames in a row a new IPOC sequence needs before it is adopted.
    #[serde(default = "default_confirm")]
    pub confirm_frames: u32,
    /// BOOL receive element that ends RSI_MOVECORR, sent as 1 once a stop came to rest.
    pub stop_element: Option<String>,
    /// Answers carrying the stop element before the driver gives up waiting for silence.
    #[serde(default = "default_stop_frames")]
    pub stop_frames: u32,
    /// Late frames in a row (driver stalled) before it brakes.
    #[serde(default = "default_max_late")]
    pub max_late_cycles: u64,
    /// Adopt a new source port of `robot_ip` once the learned one has been silent for
    /// `session_gap_ms` (a restarted interface); never with `robot_port` set.
    #[serde(default = "yes")]
    pub adopt_new_port: bool,
    /// With `protocol = "ur"` only: the controller's RTDE port (`listen` is then the reverse
    /// port the URScript program connects to; default 30004).
    pub rtde_port: Option<u16>,
}

/// UR's RTDE port unless configured.
pub(crate) const DEFAULT_RTDE_PORT: u16 = 30004;

/// The read timeout the UR script uses between set-points: five cycles, at least 20 ms (it
/// stops the arm when no set-point came within it).
pub(crate) fn ur_read_timeout_ms(cycle_ns: i64) -> i32 {
    ((5 * cycle_ns / 1_000_000) as i32).max(20)
}

/// `protocol`: the robot's interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProtocolName {
    /// KUKA RSI.
    #[default]
    Rsi,
    /// ABB EGM, joint mode.
    Egm,
    /// Universal Robots: RTDE and the reverse interface.
    Ur,
}

/// `rsi.ipoc_unit`: what the robot's IPOC counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IpocUnitName {
    /// Detected at the handshake.
    #[default]
    Auto,
    /// Milliseconds (a KRC).
    Ms,
    /// Interface cycles.
    Cycle,
}

/// `rsi.ak_reference`: what RSI's AK correction is relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum AkReferenceName {
    /// ASPos if the robot sends it, else AIPos.
    #[default]
    #[serde(rename = "auto")]
    Auto,
    /// The set-point.
    #[serde(rename = "ASPos")]
    AsPos,
    /// The actual pose.
    #[serde(rename = "AIPos")]
    AiPos,
}

/// The names as written in drive configs.
macro_rules! names {
    ($t:ty { $($v:ident => $n:literal),* $(,)? }) => {
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self { $(<$t>::$v => $n),* })
            }
        }
    };
}
names!(ProtocolName { Rsi => "rsi", Egm => "egm", Ur => "ur" });
names!(IpocUnitName { Auto => "auto", Ms => "ms", Cycle => "cycle" });
names!(AkReferenceName { Auto => "auto", AsPos => "ASPos", AiPos => "AIPos" });

pub(crate) fn default_session_gap_ms() -> f64 {
    100.0
}

pub(crate) fn default_confirm() -> u32 {
    3
}

pub(crate) fn default_stop_frames() -> u32 {
    50
}

pub(crate) fn default_max_late() -> u64 {
    25
}

/// `[limits]` (see [`outerloop_spec::safety_limits::LimitsSpec`]).
pub type LimitsSection = outerloop_spec::safety_limits::LimitsSpec;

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

pub(crate) fn field_err(
    file: &Path,
    field: &str,
    value: impl std::fmt::Display,
    reason: &str,
) -> anyhow::Error {
    anyhow::anyhow!("{}: {field} = {value}: {reason}", file.display())
}

/// `value` quoted for a message: whole up to 40 characters, else its start and its length.
pub(crate) fn quoted_cut(value: &str) -> String {
    match value.char_indices().nth(40) {
        None => format!("\"{value}\""),
        Some((cut, _)) => format!("\"{}…\" ({} bytes)", &value[..cut], value.len()),
    }
}

/// Refuses a configured string that the RSI answer would carry (`Type`, the stop element)
/// unless it is a plain name ([`kuka_rsi::is_wire_name`]): a quote or bracket in it would
/// forge the answer's structure, a long one would not fit the datagram.
pub(crate) fn check_wire_name(file: &Path, field: &str, name: &str) -> Result<()> {
    if kuka_rsi::is_wire_name(name) {
        return Ok(());
    }
    Err(field_err(
        file,
        field,
        quoted_cut(name),
        &format!(
            "must be a name of 1 to {} ASCII letters, digits and _, starting with a letter or _ (it is written into every answer to the robot)",
            kuka_rsi::MAX_NAME
        ),
    ))
}

/// Most events the log channel holds (it is allocated whole before the run).
pub const MAX_LOG_CAPACITY: usize = 1 << 20;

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
