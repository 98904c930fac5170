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
use outerloop::kinematics::{DOF, Joints, Robot};
use outerloop::safety::{Cause, SafetyLimits, SafetyMonitor, SensorWatchdog};
use outerloop_driver::pipeline::{
    AkReference, DriverCore, DriverSettings, FollowingBand, FollowingSettings, IpocSetting,
    IpocUnit,
};
use outerloop_driver::robots::Protocol;
use outerloop_driver::robots::abb_egm::Egm;
use outerloop_driver::robots::kuka_rsi::{self, Rsi};
use outerloop_driver::robots::ur::Ur;
use outerloop_driver::udp::{Event, RunEnd, UdpConfig, run_with_feed};
use serde::Deserialize;

use outerloop_spec::cell::Cell;
use outerloop_spec::laws::{LawKind, LawSpec, PredictorKind, Prepared};
use outerloop_spec::learn::{RobotWorld, World};
use outerloop_spec::scenario::{Resolved, Scenario, ScenarioError};
use outerloop_spec::sensor::SensorConfig;

use crate::cell::{Loaded, load};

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
    #[serde(default = "default_protocol")]
    pub protocol: String,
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

fn yes() -> bool {
    true
}
/// The loop model the certificate assumes when none is declared or identified.
const DEFAULT_DEAD_TIME: usize = 2;
const DEFAULT_LAG_MS: f64 = 60.0;
fn default_following_tolerance() -> [f64; DOF] {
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

/// Refuses `[realtime]` values no kernel accepts, by name, before anything runs: a SCHED_FIFO
/// priority outside 1..=99, a CPU this machine does not have (`cpu = 4096` overran the CPU
/// set).
fn check_realtime(config: &Path, rt: &RealtimeSection) -> Result<()> {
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
fn cpus_configured() -> Option<usize> {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n)
        .ok()
        .map(|n| n.min(libc::CPU_SETSIZE as usize))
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
    /// The interface cycle, ms (4 or 12; omit: the scenario's cycle, with a note).
    pub cycle_ms: Option<u64>,
    /// The robot's source port (omit: learned from its first frame).
    pub robot_port: Option<u16>,
    /// IPOC unit: `auto` (detected at the handshake), `ms` (KRC) or `cycle`.
    #[serde(default = "default_auto")]
    pub ipoc_unit: String,
    /// What AK is relative to: `auto` (ASPos if sent, else AIPos), `ASPos` or `AIPos`.
    #[serde(default = "default_auto")]
    pub ak_reference: String,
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
const DEFAULT_RTDE_PORT: u16 = 30004;

/// The read timeout the UR script uses between set-points: five cycles, at least 20 ms (it
/// stops the arm when no set-point came within it).
fn ur_read_timeout_ms(cycle_ns: i64) -> i32 {
    ((5 * cycle_ns / 1_000_000) as i32).max(20)
}

fn default_protocol() -> String {
    "rsi".to_owned()
}

fn default_auto() -> String {
    "auto".to_owned()
}
fn default_session_gap_ms() -> f64 {
    100.0
}
fn default_confirm() -> u32 {
    3
}
fn default_stop_frames() -> u32 {
    50
}
fn default_max_late() -> u64 {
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

fn field_err(
    file: &Path,
    field: &str,
    value: impl std::fmt::Display,
    reason: &str,
) -> anyhow::Error {
    anyhow::anyhow!("{}: {field} = {value}: {reason}", file.display())
}

/// `value` quoted for a message: whole up to 40 characters, else its start and its length.
fn quoted_cut(value: &str) -> String {
    match value.char_indices().nth(40) {
        None => format!("\"{value}\""),
        Some((cut, _)) => format!("\"{}…\" ({} bytes)", &value[..cut], value.len()),
    }
}

/// Refuses a configured string that the RSI answer would carry (`Type`, the stop element)
/// unless it is a plain name ([`kuka_rsi::is_wire_name`]): a quote or bracket in it would
/// forge the answer's structure, a long one would not fit the datagram.
fn check_wire_name(file: &Path, field: &str, name: &str) -> Result<()> {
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

/// Creates the drive log and its samples file, refusing by name (`log.file`) a path that is an
/// input of the run (the config, the cell), a directory, or in a folder that does not exist,
/// before anything waits for a robot.
fn open_logs(
    config: &Path,
    log: &Path,
    samples: &Path,
    inputs: &[&Path],
) -> Result<(std::fs::File, std::fs::File)> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    let create = |path: &Path| -> Result<std::fs::File> {
        let shown = path.display();
        if let Some(input) = inputs.iter().find(|i| same(path, i)) {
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

/// How a drive gets the simulated cell of its scenario as a law's world (with
/// `simulated_artifacts`, to drive `outerloop-rsi-peer`, which simulates that cell): the
/// command line passes the simulator's; `drive` itself knows no simulator.
pub type SimulatedWorld = fn(&Scenario, &str) -> Result<Box<dyn World>, ScenarioError>;

/// A drive configuration with its cell and its law, prepared (not yet built).
pub struct DriveSetup {
    /// The configuration.
    pub cfg: DriveConfig,
    /// Its folder.
    pub base: PathBuf,
    /// The cell's scenario.
    pub loaded: Loaded,
    /// The scenario resolved: the cell (no world is built).
    pub resolved: Resolved,
    /// Index of the law in the scenario.
    pub index: usize,
    /// What the law learned.
    pub prepared: Prepared,
}

impl DriveSetup {
    /// Reads `config`, checks that its law may drive a robot and prepares it: from its files,
    /// or with `simulated_artifacts` also on the world `simulated` makes of the scenario.
    pub fn load(config: &Path, simulated: SimulatedWorld) -> Result<Self> {
        let text =
            outerloop_spec::input::read_text(config, outerloop_spec::input::Kind::DriveConfig)
                .map_err(anyhow::Error::msg)?;
        let cfg: DriveConfig = toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!(outerloop_spec::scenario::toml_error(
                &text,
                &config.display().to_string(),
                &e
            ))
        })?;
        let base = config.parent().unwrap_or(Path::new(".")).to_path_buf();
        let loaded = load(Some(&base.join(&cfg.scenario))).with_context(|| {
            format!(
                "{}: scenario = \"{}\"",
                config.display(),
                cfg.scenario.display()
            )
        })?;
        let (resolved, ()) = loaded.scenario.resolve(&loaded.file, |_| Ok(()))?;
        let (index, spec) = loaded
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
        // The oracle never drives, not even the peer: it reads the simulated world's truth.
        if spec.predictor == PredictorKind::ReferencePath {
            bail!(
                "{}: law \"{}\": predictor = \"reference-path\" {}",
                config.display(),
                cfg.law,
                RobotWorld::ORACLE
            );
        }
        let world: Box<dyn World> = if cfg.simulated_artifacts {
            simulated(&loaded.scenario, &loaded.file)?
        } else {
            Box::new(RobotWorld)
        };
        let prepared = spec.prepare(
            &resolved.cell,
            world.as_ref(),
            &loaded.file,
            &format!("law[{index}]"),
        )?;
        if !cfg.simulated_artifacts && !prepared.simulated_files.is_empty() {
            bail!(
                "{}: law \"{}\": {} fitted on a simulation (its provenance says so), not on the robot being driven: identify the robot and fit on its logs, or set simulated_artifacts = true in the drive config to drive outerloop-rsi-peer",
                config.display(),
                cfg.law,
                prepared.simulated_files.join(" and ")
            );
        }
        Ok(DriveSetup {
            cfg,
            base,
            loaded,
            resolved,
            index,
            prepared,
        })
    }

    /// The law's spec.
    pub fn spec(&self) -> &LawSpec {
        &self.loaded.scenario.law[self.index]
    }

    /// The robot's position loop the certificate assumes: with `simulated_artifacts` the
    /// scenario's simulated plant (the peer runs it); else the loop model identified on the
    /// robot (the law's feedforward file, else `[following] params`), else the declared
    /// `[following]` model.
    pub fn plant(&self, config: &Path) -> Result<(outerloop::stability::PlantModel, String)> {
        let cycle_s = self.resolved.cell.plant.cycle_ns as f64 * 1e-9;
        if self.cfg.simulated_artifacts {
            return Ok((
                outerloop_spec::certify::plant_model(&self.resolved.cell.plant),
                "the scenario's simulated plant (simulated_artifacts)".into(),
            ));
        }
        let f = &self.cfg.following;
        let (lag, what) = match (&self.prepared.inner, &f.params) {
            (Some(p), _) => (
                p.observer.model(),
                "the loop model of the law's feedforward file".to_owned(),
            ),
            (None, params) => (
                loop_model(config, &self.base, f, self.resolved.cell.plant.cycle_ns)?.0,
                params.as_ref().map_or(
                    "the declared [following] model (identify the robot for a better one)".into(),
                    |p| format!("the loop model of {}", p.display()),
                ),
            ),
        };
        Ok((
            outerloop::stability::PlantModel {
                cycle_s,
                dead_time_cycles: lag.dead_time_cycles,
                filter_time_constant_s: 0.0,
                loop_time_constant_s: lag.time_constant_s,
                substeps: 1,
            },
            what,
        ))
    }

    /// The law's plant margins around [`DriveSetup::plant`] (`None`: not certified there).
    pub fn margins(&self, config: &Path) -> Result<Option<outerloop_spec::certify::PlantMargins>> {
        let (plant, _) = self.plant(config)?;
        Ok(outerloop_spec::certify::plant_margins(
            self.spec(),
            &self.prepared,
            &self.resolved.cell,
            plant,
        ))
    }

    /// Why the identified loop is less certain than the law's plant `margins` allow, if it is:
    /// the spread of the loop models that fit the identification log nearly as well (the law's
    /// feedforward file) reaching beyond the dead time or lag the law stays stable with.
    pub fn beyond_margins(
        &self,
        margins: Option<&outerloop_spec::certify::PlantMargins>,
    ) -> Option<String> {
        let p = self
            .prepared
            .inner
            .as_ref()
            .filter(|_| !self.cfg.simulated_artifacts)?;
        let (s, m) = (p.observer.spread?, margins?);
        let (d_lo, d_hi) = m.dead_time_cycles;
        let top = m.nominal_dead_time + outerloop_spec::certify::MAX_EXTRA_DEAD_TIME;
        let (f_lo, f_hi) = m.lag_factor;
        let tau = p.observer.time_constant_ms;
        let dead_ok =
            s.dead_time_cycles[0] >= d_lo && (s.dead_time_cycles[1] <= d_hi || d_hi >= top);
        let lag_ok = s.time_constant_ms[0] >= f_lo * tau - 1e-9
            && (s.time_constant_ms[1] <= f_hi * tau + 1e-9 || f_hi >= 5.0);
        (!(dead_ok && lag_ok)).then(|| {
            format!(
                "the identified loop is not pinned down within the law's plant margins: loop models of {}…{} cycles and {:.1}…{:.1} ms fit the identification log nearly as well, the law is stable for {}",
                s.dead_time_cycles[0],
                s.dead_time_cycles[1],
                s.time_constant_ms[0],
                s.time_constant_ms[1],
                m.describe()
            )
        })
    }

    /// The law's certificate on [`DriveSetup::plant`].
    pub fn certificate(
        &self,
        config: &Path,
    ) -> Result<(outerloop_spec::certify::LawCertificate, String)> {
        let (plant, what) = self.plant(config)?;
        Ok((
            outerloop_spec::certify::certify_law(
                self.spec(),
                &self.prepared,
                &self.resolved.cell,
                plant,
            ),
            what,
        ))
    }
}

/// `outerloop drive`: certifies the law (refusing an uncertified one unless
/// `allow_uncertified`), then drives.
pub fn drive(config: &Path, allow_uncertified: bool, simulated: SimulatedWorld) -> Result<Outcome> {
    let setup = DriveSetup::load(config, simulated)?;
    for o in &setup.prepared.origins {
        eprintln!("outerloop drive: {o}");
    }
    let (cert, plant) = setup.certificate(config)?;
    eprintln!(
        "outerloop drive: certificate on {plant}: {}",
        cert.describe()
    );
    let margins = setup.margins(config)?;
    if let Some(m) = &margins {
        eprintln!(
            "outerloop drive: plant margins: {} (the robot's true loop must lie within them)",
            m.describe()
        );
    }
    if let Some(why) = setup.beyond_margins(margins.as_ref()) {
        if allow_uncertified {
            eprintln!("warning: {why} (--allow-uncertified)");
        } else {
            bail!(
                "{}: law \"{}\": {why}; identify on a richer excitation, choose a law with wider margins, or pass --allow-uncertified",
                config.display(),
                setup.cfg.law
            );
        }
    }
    if !cert.certified() {
        if allow_uncertified {
            eprintln!("warning: driving an uncertified law (--allow-uncertified)");
        } else {
            bail!(
                "{}: law \"{}\" is not certified ({}); fix the law or the artifacts, or pass --allow-uncertified to drive it anyway",
                config.display(),
                setup.cfg.law,
                cert.describe()
            );
        }
    }
    let DriveSetup {
        cfg,
        base,
        loaded: l,
        resolved: Resolved {
            cell, reference, ..
        },
        index: i,
        prepared,
    } = setup;
    let base = base.as_path();
    let spec = &l.scenario.law[i];
    let law = spec.build_prepared(
        &prepared,
        &cell,
        reference,
        &RobotWorld,
        &l.file,
        &format!("law[{i}]"),
    )?;
    let robot = cell.robot.clone();
    run_law(RunSpec {
        config,
        cfg: &cfg,
        base,
        law,
        law_name: &cfg.law,
        robot,
        scenario_cycle_ns: cell.plant.cycle_ns,
        sensor: cell.task.sensor,
        force_sensors: force_sensors(&cell),
        // A law that reads no sensor is never held for want of samples (issue 27).
        watchdog: (spec.kind == LawKind::Reference).then(SensorWatchdog::off),
        log_path: base.join(&cfg.log.file),
        cell: &l.file,
        inputs: run_inputs(&l, Some(spec), &cfg, base),
        band: BandInputs {
            identified: prepared.inner.as_ref().map(|p| p.observer.model()),
            commissioning: false,
        },
    })
}

/// `outerloop excite --drive CONFIG`: the identification motion on the robot over RSI, around
/// the pose it stands at when RSI starts, within the config's limits; the cycle log is written
/// to `out/log.csv` (the format `identify` reads).
pub fn excite(config: &Path, out: &Path, duration_s: f64, fraction: f64) -> Result<Outcome> {
    let text = outerloop_spec::input::read_text(config, outerloop_spec::input::Kind::DriveConfig)
        .map_err(anyhow::Error::msg)?;
    let cfg: DriveConfig = toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(outerloop_spec::scenario::toml_error(
            &text,
            &config.display().to_string(),
            &e
        ))
    })?;
    let base = config.parent().unwrap_or(Path::new("."));
    if !(fraction > 0.0 && fraction <= 1.0) {
        bail!("--fraction {fraction}: must be in (0, 1]");
    }
    if !(duration_s.is_finite() && (2.0..=3600.0).contains(&duration_s)) {
        bail!("--duration-s {duration_s}: must be 2..=3600 s");
    }
    let l = load(Some(&base.join(&cfg.scenario)))?;
    let (Resolved { cell, .. }, ()) = l.scenario.resolve(&l.file, |_| Ok(()))?;
    let robot = cell.robot.clone();
    let lim = &cfg.limits;
    let dt = cell.plant.cycle_ns as f64 * 1e-9;
    // The allowed speed: the monitor's (a fraction of the model's) and one max step per cycle.
    let speed: Joints = std::array::from_fn(|j| {
        (robot.max_speed[j] * lim.speed_fraction).min(lim.max_step_deg[j].to_radians() / dt)
    });
    let law = outerloop::laws::ExcitationLaw::new(
        lim.max_total_deg.map(f64::to_radians),
        outerloop::feedforward::ExcitationLimits {
            min: robot.limits.map(|l| l.min),
            max: robot.limits.map(|l| l.max),
            max_speed: speed,
            max_accel: speed.map(|v| v / lim.accel_time_s.max(1e-6)),
        },
        duration_s,
        2.0,
        fraction,
    );
    crate::out_dir(out)?;
    // No sensor: no watchdog.
    let watchdog = SensorWatchdog::off();
    eprintln!(
        "outerloop excite: {duration_s} s of excitation at {fraction} of the [limits] of {}",
        config.display()
    );
    run_law(RunSpec {
        config,
        cfg: &cfg,
        base,
        law: Box::new(law),
        law_name: "excitation",
        robot,
        scenario_cycle_ns: cell.plant.cycle_ns,
        sensor: usize::MAX,
        force_sensors: Vec::new(),
        watchdog: Some(watchdog),
        log_path: out.join("log.csv"),
        cell: &l.file,
        inputs: run_inputs(&l, None, &cfg, base),
        // The loop is not identified yet: the commissioning band.
        band: BandInputs {
            identified: None,
            commissioning: true,
        },
    })
}

/// The files a run reads besides its config and cell: the law's feedforward and predictor
/// files, the cell's URDF and contour CSV (beside the cell), the following monitor's params
/// (beside the config).
fn run_inputs(l: &Loaded, spec: Option<&LawSpec>, cfg: &DriveConfig, base: &Path) -> Vec<PathBuf> {
    let cell_dir = Path::new(&l.file).parent().unwrap_or(Path::new("."));
    let mut out: Vec<PathBuf> = Vec::new();
    if let Some(s) = spec {
        if let outerloop_spec::laws::FeedforwardSpec::File(f) = &s.feedforward {
            out.push(cell_dir.join(f));
        }
        out.extend(s.predictor_file.iter().map(|f| cell_dir.join(f)));
    }
    out.extend(l.scenario.robot_urdf.iter().map(|u| cell_dir.join(&u.file)));
    out.extend(l.scenario.environment.csv.iter().map(|f| cell_dir.join(f)));
    out.extend(cfg.following.params.iter().map(|p| base.join(p)));
    out
}

/// What [`run_law`] drives.
struct RunSpec<'a> {
    config: &'a Path,
    cfg: &'a DriveConfig,
    base: &'a Path,
    law: Box<dyn outerloop::control::ControlLaw + Send>,
    law_name: &'a str,
    robot: outerloop::kinematics::Robot,
    scenario_cycle_ns: i64,
    sensor: usize,
    /// Whether each of the scenario's sensors measures force (else position).
    force_sensors: Vec<bool>,
    /// Replaces the config's watchdog (a run without a sensor).
    watchdog: Option<SensorWatchdog>,
    log_path: PathBuf,
    cell: &'a str,
    /// Every file the run reads besides the config and the cell (the log must not be one).
    inputs: Vec<PathBuf>,
    /// What the following band knows beyond the config.
    band: BandInputs,
}

/// Runs `law` over RSI with the config's limits, watchdog, following monitor and sockets;
/// writes the cycle log (and the sensor samples beside it, `<log stem>.samples.csv`).
fn run_law(r: RunSpec<'_>) -> Result<Outcome> {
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
    // The log is opened before any socket: a robot is never driven without its log, and the
    // log never overwrites an input of the run.
    let samples_path = log_path.with_extension("samples.csv");
    let (log_file, samples_file) = open_logs(config, &log_path, &samples_path, &{
        let mut all: Vec<&Path> = vec![config, Path::new(cell)];
        all.extend(inputs.iter().map(PathBuf::as_path));
        all
    })?;
    let (settings, band_text) = driver_settings(config, base, cfg, scenario_cycle_ns, band)?;
    if let Some(b) = band_text {
        eprintln!("outerloop drive: following band {b}");
    }
    let cycle_ns = settings.cycle_ns;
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
    {
        let _ = (fk_robot, &force_sensors);
        if cfg.ros2.is_some() {
            bail!(
                "{}: [ros2]: this outerloop was built without the ros2 feature",
                config.display()
            );
        }
    }
    let udp = udp_config(cfg);
    // The log writer: every cycle as a CSV row, every event as a `#` line with its IPOC, and
    // the stop causes also on the console.
    let (tx, rx) = sync_channel::<Event>(cfg.log.capacity);
    let header = format!(
        "# outerloop drive: robot {robot_name}, cell {cell}, law {law_name}, cycle {} ms",
        cycle_ns as f64 * 1e-6
    );
    let writer = spawn_log_writer(
        log_file,
        samples_file,
        rx,
        header,
        law_name.to_owned(),
        cfg.protocol == "rsi",
    );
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
    let conventions = conventions(cfg);
    eprintln!(
        "outerloop drive: law {} on {} ({} ms cycle, {conventions}); waiting for the robot on {}",
        law_name,
        cell,
        cycle_ns / 1_000_000,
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
            &outerloop_driver::robots::ur::UrConfig {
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
            },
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
    let st = core.stats();
    let why = end_in_words(&end, cfg);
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
    for line in &ros2_lines {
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
    w.flush()?;
    println!("{totals}; log {}", log_path.display());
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

/// The safety limits of `[limits]` for `robot`, checked.
fn safety_limits(config: &Path, cfg: &DriveConfig, robot: &Robot) -> Result<SafetyLimits> {
    Ok(cfg
        .limits
        .to_limits(robot, &config.display().to_string(), "limits")?)
}

/// The sensor watchdog of `[watchdog]`: each field finite and within its range, named when
/// not (an infinite gap turned the watchdog off, NaN became 0).
fn watchdog_of(config: &Path, cfg: &DriveConfig) -> Result<SensorWatchdog> {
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
fn check_times(config: &Path, cfg: &DriveConfig) -> Result<()> {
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
fn robot_protocol(
    config: &Path,
    cfg: &DriveConfig,
    settings: &DriverSettings,
    cycle_ns: i64,
) -> Result<(Box<dyn Protocol>, Option<std::net::TcpStream>)> {
    let mut ur_rtde: Option<std::net::TcpStream> = None;
    let protocol: Box<dyn Protocol> = match cfg.protocol.as_str() {
        "rsi" => Box::new(Rsi {
            sen_type: settings.sen_type.clone(),
            stop_element: settings.stop_element.clone(),
        }),
        "egm" => {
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
        "ur" => {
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
        other => {
            return Err(field_err(
                config,
                "protocol",
                format!("\"{other}\""),
                "must be \"rsi\" (KUKA), \"egm\" (ABB EGM joint mode) or \"ur\" (Universal Robots: RTDE + reverse interface)",
            ));
        }
    };
    Ok((protocol, ur_rtde))
}

/// The UDP loop's settings from `[rsi]` and `[realtime]`.
fn udp_config(cfg: &DriveConfig) -> UdpConfig {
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
type LogWritten = Result<(std::io::BufWriter<std::fs::File>, u64, u64)>;

/// The log writer thread: every cycle of `rx` as a CSV row of `log`, every sample as a row of
/// `samples`, every other event as a `#` line with its IPOC (sessions, the IPOC unit and stops
/// also on the console); `header` is the first line.
fn spawn_log_writer(
    log: std::fs::File,
    samples: std::fs::File,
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
fn conventions(cfg: &DriveConfig) -> String {
    if cfg.protocol == "egm" {
        "ABB EGM, joint mode, absolute set-points".to_owned()
    } else if cfg.protocol == "ur" {
        "Universal Robots, RTDE state, reverse-interface servoj set-points".to_owned()
    } else {
        format!(
            "KUKA RSI, IPOC unit {}, AK reference {}",
            cfg.rsi.ipoc_unit, cfg.rsi.ak_reference
        )
    }
}

/// How the loop ended, in words.
fn end_in_words(end: &std::io::Result<RunEnd>, cfg: &DriveConfig) -> String {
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

/// How a drive run ended, for the exit status a script reads.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The law's motion completed, or the robot ended the session with nothing stopped: 0.
    Finished,
    /// A monitor, a limit or the watchdog stopped the run and the robot was braked: 3.
    Stopped(String),
    /// The operator stopped the run (Ctrl-C, SIGTERM) and the robot was braked: 4.
    Operator,
}

impl Outcome {
    /// Exit status of a run that a monitor, limit or watchdog stopped.
    pub const EXIT_STOPPED: u8 = 3;
    /// Exit status of a run the operator stopped.
    pub const EXIT_OPERATOR: u8 = 4;

    /// The outcome of a loop that ended as `end` with the core's stop cause `cause`.
    fn of(end: RunEnd, cause: Option<Cause>) -> Self {
        match (end, cause) {
            (RunEnd::Stopped | RunEnd::StoppedUnanswered, _) | (_, Some(Cause::Operator)) => {
                Outcome::Operator
            }
            (RunEnd::Finished, _) => Outcome::Finished,
            (_, None | Some(Cause::RobotSilent | Cause::Finished)) => Outcome::Finished,
            (_, Some(c)) => Outcome::Stopped(c.to_string()),
        }
    }

    /// The process exit status (2, failure, is every error's).
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Finished => 0,
            Outcome::Stopped(_) => Self::EXIT_STOPPED,
            Outcome::Operator => Self::EXIT_OPERATOR,
        }
    }

    /// In words.
    pub fn describe(&self) -> String {
        match self {
            Outcome::Finished => "finished".to_owned(),
            Outcome::Stopped(c) => format!("stopped: {c}"),
            Outcome::Operator => "stopped by the operator".to_owned(),
        }
    }
}

/// One log event as a line (the robot's clock first, as `ipoc=`, where the event has one;
/// angles in degrees). `rsi`: in KUKA RSI's words (AK, AIPos/ASPos, IPOC); otherwise in the
/// protocol-neutral ones (EGM and UR send absolute set-points).
fn describe(e: &Event, rsi: bool) -> String {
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

fn opt(v: &Option<u64>) -> String {
    v.map_or("?".to_owned(), |v| v.to_string())
}

/// The driver settings of `cfg` (`scenario_cycle_ns` stands in for a missing `cycle_ms`).
fn driver_settings(
    file: &Path,
    base: &Path,
    cfg: &DriveConfig,
    scenario_cycle_ns: i64,
    band: BandInputs,
) -> Result<(DriverSettings, Option<String>)> {
    let r = &cfg.rsi;
    let cycle_ns = match r.cycle_ms {
        Some(ms) if ms == 4 || ms == 12 || (1..=100).contains(&ms) => ms as i64 * 1_000_000,
        Some(ms) => {
            return Err(field_err(
                file,
                "rsi.cycle_ms",
                ms,
                "must be 1..=100 (RSI: 4 or 12)",
            ));
        }
        None => {
            eprintln!(
                "note: {}: rsi.cycle_ms not set; using the scenario's {} ms (write cycle_ms = {} to make it explicit)",
                file.display(),
                scenario_cycle_ns / 1_000_000,
                scenario_cycle_ns / 1_000_000
            );
            scenario_cycle_ns
        }
    };
    check_wire_name(file, "rsi.sen_type", &r.sen_type)?;
    if let Some(sensor) = r.sensor_listen
        && sensor.port() != 0
        && sensor.port() == r.listen.port()
        && (sensor.ip() == r.listen.ip()
            || sensor.ip().is_unspecified()
            || r.listen.ip().is_unspecified())
    {
        return Err(field_err(
            file,
            "rsi.sensor_listen",
            sensor,
            &format!(
                "is the robot's socket too (rsi.listen = {}): give the sensors a port of their own",
                r.listen
            ),
        ));
    }
    let mut s = DriverSettings::new(&r.sen_type, cycle_ns);
    s.ipoc = match r.ipoc_unit.as_str() {
        "auto" => IpocSetting::Auto,
        "ms" => IpocSetting::Fixed(IpocUnit::Ms),
        "cycle" => IpocSetting::Fixed(IpocUnit::Cycle),
        other => {
            return Err(field_err(
                file,
                "rsi.ipoc_unit",
                format!("\"{other}\""),
                "must be \"auto\", \"ms\" or \"cycle\"",
            ));
        }
    };
    if cfg.protocol == "egm" || cfg.protocol == "ur" {
        // EGM's clock is the header's `tm`, UR's the RTDE timestamp: milliseconds.
        if s.ipoc == IpocSetting::Fixed(IpocUnit::Cycle) {
            return Err(field_err(
                file,
                "rsi.ipoc_unit",
                "\"cycle\"",
                "EGM's and UR's clocks (EGM's tm, RTDE's timestamp) count milliseconds: use \"auto\" or \"ms\"",
            ));
        }
        s.ipoc = IpocSetting::Fixed(IpocUnit::Ms);
    }
    // A field of another protocol is refused, not ignored.
    if let (Some(p), false) = (r.rtde_port, cfg.protocol == "ur") {
        return Err(field_err(
            file,
            "rsi.rtde_port",
            p,
            &format!(
                "is UR's RTDE port: protocol \"{}\" has none, remove it",
                cfg.protocol
            ),
        ));
    }
    if cfg.protocol != "rsi" && r.ak_reference != "auto" {
        return Err(field_err(
            file,
            "rsi.ak_reference",
            format!("\"{}\"", r.ak_reference),
            &format!(
                "is RSI's: protocol \"{}\" sends absolute set-points, remove it",
                cfg.protocol
            ),
        ));
    }
    s.ak_reference = match r.ak_reference.as_str() {
        "auto" => AkReference::Auto,
        "ASPos" => AkReference::Setpoint,
        "AIPos" => AkReference::Actual,
        other => {
            return Err(field_err(
                file,
                "rsi.ak_reference",
                format!("\"{other}\""),
                "must be \"auto\", \"ASPos\" or \"AIPos\"",
            ));
        }
    };
    if !(r.session_gap_ms.is_finite()
        && r.session_gap_ms >= 2.0 * cycle_ns as f64 * 1e-6
        && r.session_gap_ms <= 60_000.0)
    {
        return Err(field_err(
            file,
            "rsi.session_gap_ms",
            r.session_gap_ms,
            "must be between two cycles and 60000 ms",
        ));
    }
    s.session_gap_cycles = (r.session_gap_ms * 1e6 / cycle_ns as f64).floor() as u64;
    if !(1..=100).contains(&r.confirm_frames) {
        return Err(field_err(
            file,
            "rsi.confirm_frames",
            r.confirm_frames,
            "must be 1..=100",
        ));
    }
    s.confirm_frames = r.confirm_frames;
    if let Some(name) = &r.stop_element {
        check_wire_name(file, "rsi.stop_element", name)?;
    }
    s.stop_element = r.stop_element.clone();
    if !(1..=10_000).contains(&r.max_late_cycles) {
        return Err(field_err(
            file,
            "rsi.max_late_cycles",
            r.max_late_cycles,
            "must be 1..=10000",
        ));
    }
    s.max_late_cycles = r.max_late_cycles;
    let f = &cfg.following;
    if f.enabled {
        let (model, origin) = loop_model(file, base, f, cycle_ns)?;
        if let Some(t) = f
            .tolerance_deg
            .iter()
            .find(|t| !(t.is_finite() && **t > 0.0 && **t <= 90.0))
        {
            return Err(field_err(
                file,
                "following.tolerance_deg",
                t,
                "every joint's tolerance must be in (0, 90]",
            ));
        }
        if model.dead_time_cycles > outerloop::safety::MAX_FOLLOWING_DEAD_TIME {
            return Err(field_err(
                file,
                "following.dead_time_cycles",
                model.dead_time_cycles,
                "must be ≤ 32",
            ));
        }
        let tolerance = f.tolerance_deg.map(f64::to_radians);
        let cycle_s = cycle_ns as f64 * 1e-9;
        // An identified loop (the law's feedforward file, else `params`) is widened by its
        // uncertainty; a declared one is the slow end as written; with neither, or for a
        // commissioning run, the commissioning band.
        let identified = band
            .identified
            .map(|m| (m, "the law's feedforward file".to_owned()));
        let identified = identified.or(match &origin {
            LoopOrigin::Params(p) => Some((model, p.display().to_string())),
            _ => None,
        });
        let (band, tolerance, what) = match (
            band.commissioning || f.commissioning,
            identified,
            origin,
        ) {
            (false, Some((m, from)), _) => {
                let slow = widened(&m, cycle_ns);
                let extra = 3.0 * m.rms_error_rad;
                (
                    FollowingBand::UpTo(slow),
                    tolerance.map(|t| t + extra),
                    format!(
                        "from the ideal response to {} cycles + {:.0} ms (the loop identified in {from}, {} cycles + {:.0} ms, widened by 1 cycle and 50 % of its lag + 1 cycle; tolerance + {:.3}° for its fit error)",
                        slow.dead_time_cycles,
                        slow.time_constant_s * 1e3,
                        m.dead_time_cycles,
                        m.time_constant_s * 1e3,
                        extra.to_degrees()
                    ),
                )
            }
            (false, None, LoopOrigin::Declared) => (
                FollowingBand::UpTo(model),
                tolerance,
                format!(
                    "from the ideal response to the declared {} cycles + {:.0} ms",
                    model.dead_time_cycles,
                    model.time_constant_s * 1e3
                ),
            ),
            (forced, _, _) => (
                FollowingBand::Commissioning,
                tolerance,
                format!(
                    "commissioning ({}): from the ideal response to {} cycles + {:.0} ms, slower than any position loop we know; a blocked axis, a robot that does not move and #RELATIVE still stop it",
                    if forced {
                        "a commissioning run"
                    } else {
                        "no loop model identified or declared"
                    },
                    ((outerloop::safety::COMMISSIONING_DEAD_TIME_S / cycle_s).ceil() as usize)
                        .min(outerloop::safety::MAX_FOLLOWING_DEAD_TIME),
                    outerloop::safety::COMMISSIONING_LAG_S * 1e3
                ),
            ),
        };
        s.following = Some(FollowingSettings { band, tolerance });
        return Ok((s, Some(what)));
    }
    Ok((s, None))
}

/// What the following band of a run knows beyond its config.
#[derive(Debug, Clone, Copy, Default)]
struct BandInputs {
    /// The loop identified with the law's feedforward file.
    identified: Option<outerloop::feedforward::LagModel>,
    /// A commissioning run (the excitation).
    commissioning: bool,
}

/// An identified loop widened by its uncertainty: one more dead cycle (capped at 32) and
/// 50 % more lag plus one cycle.
fn widened(
    m: &outerloop::feedforward::LagModel,
    cycle_ns: i64,
) -> outerloop::feedforward::LagModel {
    outerloop::feedforward::LagModel {
        dead_time_cycles: (m.dead_time_cycles + 1).min(outerloop::safety::MAX_FOLLOWING_DEAD_TIME),
        time_constant_s: 1.5 * m.time_constant_s + cycle_ns as f64 * 1e-9,
        rms_error_rad: m.rms_error_rad,
    }
}

/// Where a `[following]` section's loop model comes from.
#[derive(Debug, Clone, PartialEq)]
enum LoopOrigin {
    /// An `outerloop identify` file.
    Params(PathBuf),
    /// Declared dead time or lag.
    Declared,
    /// Neither: the certificate's default.
    Default,
}

/// The robot's loop model a `[following]` section gives: the observer model of its `params`
/// file (identified at `cycle_ns`), or the declared dead time and lag (each defaulting to
/// 2 cycles, 60 ms), and where it came from.
fn loop_model(
    file: &Path,
    base: &Path,
    f: &FollowingSection,
    cycle_ns: i64,
) -> Result<(outerloop::feedforward::LagModel, LoopOrigin)> {
    if let Some(p) = &f.params {
        let p = base.join(p);
        let params = outerloop_spec::inner::InnerLoopParams::load(&p)
            .map_err(|e| anyhow::anyhow!("{}: following.params: {e}", file.display()))?;
        if outerloop_spec::exact::nan_or_above(
            (params.cycle_ms - cycle_ns as f64 * 1e-6).abs(),
            1e-6,
        ) {
            return Err(field_err(
                file,
                "following.params",
                p.display(),
                &format!(
                    "identified at {} ms, the drive runs at {} ms",
                    params.cycle_ms,
                    cycle_ns / 1_000_000
                ),
            ));
        }
        return Ok((params.observer.model(), LoopOrigin::Params(p)));
    }
    let lag_ms = f.time_constant_ms.unwrap_or(DEFAULT_LAG_MS);
    if !(lag_ms.is_finite() && (0.0..=2000.0).contains(&lag_ms)) {
        return Err(field_err(
            file,
            "following.time_constant_ms",
            lag_ms,
            "must be 0..=2000",
        ));
    }
    let origin = if f.dead_time_cycles.is_some() || f.time_constant_ms.is_some() {
        LoopOrigin::Declared
    } else {
        LoopOrigin::Default
    };
    Ok((
        outerloop::feedforward::LagModel {
            dead_time_cycles: f.dead_time_cycles.unwrap_or(DEFAULT_DEAD_TIME),
            time_constant_s: lag_ms * 1e-3,
            rms_error_rad: 0.0,
        },
        origin,
    ))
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

/// Whether each of the cell's sensors measures force (else position).
fn force_sensors(cell: &Cell) -> Vec<bool> {
    cell.sensors
        .iter()
        .map(|s| matches!(s, SensorConfig::Force(_)))
        .collect()
}

/// The `[ros2]` section at run time: the sensor thread feeding the cycle, the publisher fed by it.
#[cfg(feature = "ros2")]
mod ros2 {
    use std::path::Path;
    use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
    use std::thread::JoinHandle;
    use std::time::SystemTime;

    use anyhow::Result;
    use outerloop::safety::Cause;
    use outerloop_driver::udp::{Event, FeedSample};
    use outerloop_ros2::msg::MsgType;
    use outerloop_ros2::{Bridge, SensorThread, Snapshot};

    use super::{DriveConfig, field_err};

    /// Samples the sensor thread may queue for the cycle (a few cycles' worth).
    const FEED_CAPACITY: usize = 64;

    /// The running bridge (inactive without `[ros2]`).
    #[derive(Default)]
    pub struct Run {
        /// The cycle's end of the sensor channel (taken by the loop).
        pub feed: Option<Receiver<FeedSample>>,
        sensors: Option<SensorThread>,
        publish: Option<SyncSender<Snapshot>>,
        publisher: Option<JoinHandle<u64>>,
        every: u64,
        stop: Option<Cause>,
        offered: u64,
        lost: u64,
        _bridge: Option<Bridge>,
    }

    /// Validates `[ros2]` against the scenario's sensors and starts its threads.
    pub fn start(
        config: &Path,
        cfg: &DriveConfig,
        force_sensors: &[bool],
        cycle_ns: i64,
        robot: outerloop::kinematics::Robot,
    ) -> Result<Run> {
        let Some(r) = &cfg.ros2 else {
            return Ok(Run::default());
        };
        let cycle_hz = 1e9 / cycle_ns as f64;
        r.validate(cycle_hz)
            .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
        // An excitation run has no sensors: its topics are not subscribed.
        let sensors: Vec<_> = if force_sensors.is_empty() {
            Vec::new()
        } else {
            r.sensor.clone()
        };
        for (i, s) in sensors.iter().enumerate() {
            let Some(&force) = force_sensors.get(s.sensor) else {
                return Err(field_err(
                    config,
                    &format!("ros2.sensor.{i}.sensor"),
                    s.sensor,
                    &format!("the scenario has {} sensor(s)", force_sensors.len()),
                ));
            };
            let wrench = MsgType::parse(&s.msg_type) == Some(MsgType::WrenchStamped);
            if wrench != force {
                return Err(field_err(
                    config,
                    &format!("ros2.sensor.{i}.type"),
                    format!("\"{}\"", s.msg_type),
                    &format!(
                        "the scenario's sensor {} is a {}: it needs {}",
                        s.sensor,
                        if force { "force sensor" } else { "camera" },
                        if force {
                            "geometry_msgs/msg/WrenchStamped"
                        } else {
                            "geometry_msgs/msg/PointStamped or PoseStamped"
                        }
                    ),
                ));
            }
        }
        let mut bridge = Bridge::new(r.domain_id, r.interface, "drive")
            .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?;
        let mut run = Run::default();
        if !sensors.is_empty() {
            let (tx, rx) = sync_channel(FEED_CAPACITY);
            let only = outerloop_ros2::Ros2Config {
                sensor: sensors,
                ..r.clone()
            };
            run.sensors = Some(
                bridge
                    .sensors(&only, tx)
                    .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?,
            );
            run.feed = Some(rx);
        }
        if let Some(p) = &r.publish {
            let (tx, rx) = sync_channel(4);
            run.publisher = Some(
                bridge
                    .publisher(p, Box::new(move |q| robot.forward(q)), rx)
                    .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?,
            );
            run.publish = Some(tx);
            run.every = ((cycle_hz / p.rate_hz).round() as u64).max(1);
        }
        run._bridge = Some(bridge);
        Ok(run)
    }

    impl Run {
        /// Offers one event of the cycle to the publisher (never blocks, never allocates).
        pub fn offer(&mut self, e: &Event) {
            let Some(tx) = &self.publish else { return };
            match e {
                Event::Stop { cause, .. } => self.stop = Some(*cause),
                Event::Cycle(r, _) if r.k % self.every == 0 || self.stop.is_some() => {
                    self.offered += 1;
                    let s = Snapshot {
                        wall: SystemTime::now(),
                        record: *r,
                        stop: self.stop,
                    };
                    if tx.try_send(s).is_err() {
                        self.lost += 1;
                    }
                }
                _ => {}
            }
        }

        /// Stops the threads; one line per topic and one for the publisher.
        pub fn finish(&mut self) -> Vec<String> {
            let mut lines: Vec<String> = self
                .sensors
                .take()
                .map(|t| t.finish().iter().map(|s| format!("sensor {s}")).collect())
                .unwrap_or_default();
            self.publish = None;
            if let Some(p) = self.publisher.take() {
                let n = p.join().unwrap_or(0);
                lines.push(format!(
                    "published {n} snapshots of {} offered ({} lost: the publisher was busy)",
                    self.offered, self.lost
                ));
            }
            lines
        }
    }
}
