//! The driver's cycle logic, without sockets: one robot datagram in, one answer out.
//!
//! ```text
//! <Rob> datagram ──decode──► session & IPOC checks ──► IPOC, AIPos ──► law.step (sensor samples)
//!        ──► safety monitor (limits, shaping, watchdog stop) ──► following monitor
//!        ──► AK = q_c − q_ref ──► <Sen>
//! ```
//!
//! **Time.** RSI's IPOC is the robot's clock. It is taken to count milliseconds on a KRC4/KRC5
//! (`IpocUnit::Ms`); a KRC2 with RSI 2.x is reported to count frames (`IpocUnit::Cycle`), as
//! some simulators do (docs/kuka-rsi.md lists the sources). The unit is configured or detected from the
//! first two frames ([`IpocSetting::Auto`]), and the first step must equal one configured cycle,
//! otherwise the robot is held ([`Cause::Handshake`]). Driver time is
//! `t = t_base + (IPOC − IPOC_base)·tick`, so lost robot frames do not shift time. Sensor samples
//! carry capture and arrival stamps on that clock.
//!
//! **Sessions.** Each `RSI_ON` starts a session; AK is the correction relative to the pose at
//! its start (RSI_ON #ABSOLUTE with axis corrections): the first frame's `ASPos` (the setpoint
//! the controller adds AK to) when the robot sends it, else its `AIPos` ([`AkReference`]). A
//! new session is recognised by the robot's clock and pose, never adopted from one frame:
//!
//! - the IPOC goes back by more than [`REORDER_WINDOW`] cycles, or
//! - it jumps ahead by two cycles or more and either the `Delay` count went down (RSI resets it
//!   at RSI_ON), or the gap is longer than `session_gap_cycles` while `Delay` (if sent) did not
//!   count the missing answers, or the robot now stands farther from where the commands should
//!   have brought it than the following tolerance;
//!
//! and then `confirm_frames` frames in a row continue the new sequence. Frames of an unconfirmed
//! sequence are answered with a hold (zero correction, the frame's own joints as the absolute
//! set-point: [`Handled::Held`]) where the protocol allows it
//! ([`Protocol::holds_unconfirmed`]), so that a controller that waits for an answer before its
//! next frame confirms, and are counted as rejected (one spoofed frame with a far IPOC is
//! never adopted; the genuine sequence goes on being answered). A confirmed session re-anchors:
//! new reference pose, zero correction, the law restarted at the new pose, the monitor at rest
//! there, so the command ramps in within the limits.
//!
//! **Bad or odd robot datagrams** are counted and never reach the law: a malformed one gets no
//! answer (it has no IPOC to echo); a repeated IPOC gets the previous answer again; an older one
//! is ignored. Everything runs without allocation after construction.

use std::ops::ControlFlow::{Break, Continue};

use outerloop::Pose;
use outerloop::control::{ControlLaw, CycleOutput, SensorSample};
use outerloop::kinematics::{DOF, Joints};
use outerloop::safety::{
    Cause, FollowingMonitor, SafetyMonitor, SensorState, SensorWatchdog, Verdict,
};

use crate::robots::{Protocol, WireError};

mod cycle;

/// One robot → controller datagram, in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotFrame {
    /// Interpolation cycle counter, echoed in the answer.
    pub ipoc: u64,
    /// Actual Cartesian pose `RIst` (flange/TCP in the base, m and rad).
    pub actual_pose: Option<Pose>,
    /// Setpoint Cartesian pose `RSol`.
    pub setpoint_pose: Option<Pose>,
    /// Actual joints `AIPos`, rad.
    pub actual_joints: Option<Joints>,
    /// Setpoint joints `ASPos`, rad.
    pub setpoint_joints: Option<Joints>,
    /// Late packets counted by the robot (`Delay D`).
    pub delay: Option<u32>,
    /// The protocol says this frame begins a session (EGM: sequence number 0), whatever its
    /// clock says; confirmed like any other new session.
    pub session_start: bool,
}

/// Most sensor samples queued between two robot cycles.
pub const MAX_PENDING: usize = 32;

/// Frames an IPOC may lag the newest one and still count as reordered (not a new session).
pub const REORDER_WINDOW: u64 = 16;

/// What one IPOC tick is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IpocUnit {
    /// Milliseconds (KRC2, KRC4, KRC5).
    Ms,
    /// One interface cycle per tick (some simulators).
    Cycle,
}

/// The IPOC unit to assume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IpocSetting {
    /// Detected from the first step: one cycle in ms → `Ms`, 1 → `Cycle`.
    #[default]
    Auto,
    /// Fixed.
    Fixed(IpocUnit),
}

impl IpocSetting {
    /// The unit, if fixed.
    fn fixed(self) -> Option<IpocUnit> {
        match self {
            IpocSetting::Auto => None,
            IpocSetting::Fixed(u) => Some(u),
        }
    }
}

/// Which joints of a session's first frame AK is relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AkReference {
    /// `ASPos` if the robot sends it, else `AIPos`.
    #[default]
    Auto,
    /// `ASPos`, the setpoint RSI adds AK to (as the ROS-Industrial hardware interface does).
    Setpoint,
    /// `AIPos`, the measured joints.
    Actual,
}

/// The following monitor's settings (see [`FollowingMonitor`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowingSettings {
    /// The band of responses that count as following.
    pub band: FollowingBand,
    /// Largest distance outside the band per joint, rad.
    pub tolerance: Joints,
}

/// The slow end of a following band (its fast end is always the ideal response).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowingBand {
    /// Up to this loop model (declared, or identified and widened by its uncertainty).
    UpTo(outerloop::feedforward::LagModel),
    /// The commissioning band ([`FollowingMonitor::commissioning`]): for a robot whose loop
    /// is not known yet.
    Commissioning,
}

/// How the driver talks RSI (all but `sen_type` and `cycle_ns` have documented defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct DriverSettings {
    /// The configured SENTYPE.
    pub sen_type: String,
    /// The interface cycle, ns (4 ms or 12 ms).
    pub cycle_ns: i64,
    /// IPOC unit.
    pub ipoc: IpocSetting,
    /// AK reference.
    pub ak_reference: AkReference,
    /// An IPOC gap longer than this (cycles) starts a new session unless `Delay` shows the
    /// controller counted the missing answers (default: 100 ms worth).
    pub session_gap_cycles: u64,
    /// Frames in a row a new IPOC sequence needs before it is adopted (default 3).
    pub confirm_frames: u32,
    /// Following monitor (`None`: off).
    pub following: Option<FollowingSettings>,
    /// Name of the receive element that ends `RSI_MOVECORR` (e.g. `Stop`), sent as `1` in the
    /// answers after a stop has braked to rest (`None`: not sent).
    pub stop_element: Option<String>,
    /// Frames in a row answered late before the driver brakes ([`Cause::Late`], default 25).
    pub max_late_cycles: u64,
}

impl DriverSettings {
    /// Defaults for `sen_type` at `cycle_ns`.
    pub fn new(sen_type: &str, cycle_ns: i64) -> Self {
        DriverSettings {
            sen_type: sen_type.to_owned(),
            cycle_ns,
            ipoc: IpocSetting::Auto,
            ak_reference: AkReference::Auto,
            session_gap_cycles: (100_000_000 / cycle_ns.max(1)).max(2) as u64,
            confirm_frames: 3,
            following: None,
            stop_element: None,
            max_late_cycles: 25,
        }
    }
}

/// Counters of a driver run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverStats {
    /// Robot frames answered with a new command.
    pub cycles: u64,
    /// Malformed robot datagrams (not answered).
    pub malformed: u64,
    /// Repeated IPOCs (answered with the previous answer).
    pub duplicates: u64,
    /// IPOCs older than the newest seen (ignored).
    pub reordered: u64,
    /// Robot frames never received (gaps in the IPOC sequence within a session).
    pub lost: u64,
    /// Frames of an IPOC sequence not (yet) adopted: jumps, spoofs, an unconfirmed new session.
    pub rejected: u64,
    /// Frames that arrived while the driver was behind and were skipped for a newer one.
    pub late: u64,
    /// Datagrams from an address other than the robot's (counted by the socket loop).
    pub foreign: u64,
    /// Sensor samples dropped because the queue was full.
    pub sensor_overflow: u64,
    /// Robot frames without actual joints (the law then cannot run).
    pub missing_joints: u64,
    /// The `Delay` count the robot last reported (its late-answer counter).
    pub robot_delay: u32,
    /// Sessions started (1 for a run without RSI restarts).
    pub sessions: u32,
    /// Answered cycles whose command the safety limits changed (step capped or shaped).
    pub limited: u64,
}

/// One answered cycle, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRecord {
    /// Cycle index (frames answered so far).
    pub k: u64,
    /// The robot's IPOC.
    pub ipoc: u64,
    /// Driver time, ns.
    pub t_ns: i64,
    /// The robot's `Delay` count in this frame, if sent.
    pub robot_delay: Option<u32>,
    /// Actual joints reported, rad.
    pub q_actual: Joints,
    /// What the law asked for, rad.
    pub q_request: Joints,
    /// What was sent (after the safety monitor), rad.
    pub q_command: Joints,
    /// The correction sent, rad (`q_command − reference`, or zero increments).
    pub ak: Joints,
    /// Largest `|q_actual − expected|` of the following monitor, rad (NaN when it is off).
    pub following_error: f64,
    /// The monitor's decision.
    pub verdict: Verdict,
    /// The sensor watchdog's view.
    pub sensor: SensorState,
    /// Whether the law failed this cycle (the monitor then stops).
    pub law_failed: bool,
}

/// Why a new session began.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionCause {
    /// The first frame of the run.
    First,
    /// The IPOC went back.
    IpocBack,
    /// The IPOC jumped ahead by this many cycles.
    IpocGap(u64),
    /// The robot's `Delay` count was reset.
    DelayReset,
    /// The robot stands elsewhere than the commands should have brought it.
    Moved,
    /// The protocol declared it (EGM: a message with sequence number 0).
    Declared,
}

/// A session's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionStart {
    /// Its first adopted IPOC.
    pub ipoc: u64,
    /// Why.
    pub cause: SessionCause,
    /// The AK reference joints, rad.
    pub reference: Joints,
    /// Whether the reference is `ASPos` (else `AIPos`).
    pub setpoint: bool,
}

/// Why a robot datagram got no new command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ignore {
    /// Not a valid `<Rob>` datagram.
    Malformed(WireError),
    /// No `AIPos`.
    MissingJoints,
    /// Older than the newest IPOC seen.
    Reordered,
    /// Part of an IPOC sequence not adopted (yet).
    Rejected,
}

/// What [`DriverCore::on_robot`] did with a datagram. (The record is kept inline: boxing it
/// would allocate in the cycle.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Handled {
    /// Answered a new cycle: `len` bytes of answer in the buffer.
    Answered {
        /// Answer length.
        len: usize,
        /// The cycle's record.
        record: CycleRecord,
        /// Set when this frame began a session.
        session: Option<SessionStart>,
        /// Frames lost before this one.
        lost: u64,
    },
    /// Answered a repeated IPOC with the previous command.
    Repeated {
        /// Answer length.
        len: usize,
        /// The IPOC.
        ipoc: u64,
    },
    /// A frame of a new session not yet confirmed, answered with a hold (zero correction,
    /// the frame's own joints as the absolute set-point): a controller that waits for an
    /// answer before it sends the next frame confirms the session; nothing moves.
    Held {
        /// Answer length.
        len: usize,
        /// The IPOC.
        ipoc: u64,
    },
    /// Not answered.
    Ignored {
        /// The IPOC, if the datagram had one.
        ipoc: Option<u64>,
        /// Why.
        why: Ignore,
    },
}

/// Builds the safety monitor at the reference joints of a session.
pub type MonitorFactory = Box<dyn Fn(&Joints) -> outerloop::Result<SafetyMonitor> + Send>;

/// A new IPOC sequence waiting for confirmation.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    last_ipoc: u64,
    frames: u32,
    cause: SessionCause,
}

/// The driver's per-cycle logic (see the module docs).
pub struct DriverCore {
    protocol: Box<dyn Protocol>,
    law: Box<dyn ControlLaw + Send>,
    monitor: Option<SafetyMonitor>,
    make_monitor: MonitorFactory,
    following: Option<FollowingMonitor>,
    watchdog: SensorWatchdog,
    watchdog0: SensorWatchdog,
    sensor: usize,
    cfg: DriverSettings,
    unit: Option<IpocUnit>,
    /// (IPOC, driver time ns) the clock is counted from.
    base: Option<(u64, i64)>,
    last_ipoc: u64,
    last_delay: Option<u32>,
    handshake_done: bool,
    candidate: Option<Candidate>,
    reference: Joints,
    last_command: Joints,
    last_ak: Joints,
    /// The command of the last answer the robot took (what it holds after counting one late).
    taken: Joints,
    stop_reported: bool,
    /// A stop of this run: every later session starts stopped (held at its pose) until the
    /// caller restarts the run.
    latched: Option<Cause>,
    /// The robot was seen adding the braking commands up (#RELATIVE) while stopping: every
    /// later answer carries zero increments; the cause, and whether it was reported.
    relative_hold: Option<(Cause, bool)>,
    pending: [Option<SensorSample>; MAX_PENDING],
    n_pending: usize,
    batch: [SensorSample; MAX_PENDING],
    out: CycleOutput,
    stats: DriverStats,
    late_run: u64,
}

impl DriverCore {
    /// A driver for a robot speaking `protocol` running `law` with `cfg`, watching sensor
    /// `sensor` with `watchdog`; the safety monitor is built by `make_monitor` at each
    /// session's reference joints (`cfg.sen_type` and `cfg.stop_element` are RSI's and unused
    /// by others; [`DriverCore::new`] builds the RSI adapter from them).
    pub fn with_protocol(
        protocol: Box<dyn Protocol>,
        law: Box<dyn ControlLaw + Send>,
        make_monitor: MonitorFactory,
        watchdog: SensorWatchdog,
        sensor: usize,
        cfg: DriverSettings,
    ) -> outerloop::Result<Self> {
        let following = match &cfg.following {
            Some(f) => Some(match &f.band {
                FollowingBand::UpTo(m) => {
                    FollowingMonitor::new(m, cfg.cycle_ns as f64 * 1e-9, f.tolerance)?
                }
                FollowingBand::Commissioning => {
                    FollowingMonitor::commissioning(cfg.cycle_ns as f64 * 1e-9, f.tolerance)?
                }
            }),
            None => None,
        };
        if cfg.cycle_ns < 1_000_000 || cfg.cycle_ns % 1_000_000 != 0 {
            return Err(outerloop::Error::InvalidValue {
                field: "cycle",
                value: cfg.cycle_ns as f64 * 1e-6,
                reason: "RSI cycles are whole milliseconds (4 or 12)",
            });
        }
        let unit = cfg.ipoc.fixed();
        Ok(DriverCore {
            protocol,
            law,
            monitor: None,
            make_monitor,
            following,
            watchdog,
            watchdog0: watchdog,
            sensor,
            unit,
            cfg,
            base: None,
            last_ipoc: 0,
            last_delay: None,
            handshake_done: false,
            candidate: None,
            reference: [0.0; DOF],
            last_command: [0.0; DOF],
            last_ak: [0.0; DOF],
            taken: [0.0; DOF],
            stop_reported: false,
            latched: None,
            relative_hold: None,
            pending: [None; MAX_PENDING],
            n_pending: 0,
            batch: [SensorSample {
                sensor: 0,
                capture_ns: 0,
                arrival_ns: 0,
                reading: outerloop::control::Reading::Lost,
            }; MAX_PENDING],
            out: CycleOutput::default(),
            stats: DriverStats::default(),
            late_run: 0,
        })
    }

    /// The robot's clock in a datagram, if it decodes (for logs).
    pub fn clock_of(&mut self, datagram: &[u8]) -> Option<u64> {
        self.protocol.decode(datagram).ok().map(|f| f.ipoc)
    }

    /// Counters so far.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// Counts datagrams from a foreign address (the socket loop sees them, the core does not).
    pub fn count_foreign(&mut self) {
        self.stats.foreign += 1;
    }

    /// The IPOC unit in use (`None` until detected).
    pub fn ipoc_unit(&self) -> Option<IpocUnit> {
        self.unit
    }

    /// The settings.
    pub fn settings(&self) -> &DriverSettings {
        &self.cfg
    }

    /// Forgets the run: the next robot frame starts a new one.
    pub fn restart(&mut self) {
        self.monitor = None;
        self.watchdog = self.watchdog0;
        self.base = None;
        self.last_ipoc = 0;
        self.last_delay = None;
        self.handshake_done = false;
        self.candidate = None;
        self.n_pending = 0;
        self.pending = [None; MAX_PENDING];
        self.stats = DriverStats::default();
        self.stop_reported = false;
        self.latched = None;
        self.relative_hold = None;
        self.late_run = 0;
        self.unit = self.cfg.ipoc.fixed();
    }

    /// The law's last output (desired pose for logs).
    pub fn law_output(&self) -> &CycleOutput {
        &self.out
    }

    /// The law (what it holds after the run: its path map, [`ControlLaw::map_state`]).
    pub fn law(&self) -> &(dyn ControlLaw + Send) {
        self.law.as_ref()
    }

    /// The stop cause, the first time it is asked after the monitor stopped (for the console).
    /// After it, once: the #RELATIVE hold that braking revealed ([`DriverCore::holds_increments`]).
    pub fn take_stop_cause(&mut self) -> Option<Cause> {
        if !self.stop_reported {
            let c = self.stop_cause()?;
            self.stop_reported = true;
            return Some(c);
        }
        match self.relative_hold.as_mut() {
            Some((c, reported @ false)) => {
                *reported = true;
                Some(*c)
            }
            _ => None,
        }
    }

    /// Whether every answer now carries zero increments: the robot was stopped, and while it
    /// was braked its motion was explained by the corrections added up (RSI #RELATIVE), not by
    /// the braking commands, so an absolute braking command would only drive it further.
    pub fn holds_increments(&self) -> bool {
        self.relative_hold.is_some()
    }

    /// The monitor's stop cause, if stopping.
    pub fn stop_cause(&self) -> Option<Cause> {
        match &self.monitor {
            Some(m) => m.stopped(),
            None => self.base.map(|_| Cause::StartPose),
        }
    }

    /// Whether the robot has been braked to rest after a stop (the last command repeated).
    pub fn at_rest(&self) -> bool {
        self.stop_cause().is_some() && self.monitor.as_ref().is_none_or(SafetyMonitor::at_rest)
    }

    fn tick_ns(&self) -> i64 {
        match self.unit.unwrap_or(IpocUnit::Ms) {
            IpocUnit::Ms => 1_000_000,
            IpocUnit::Cycle => self.cfg.cycle_ns,
        }
    }

    fn ticks_per_cycle(&self) -> u64 {
        match self.unit.unwrap_or(IpocUnit::Ms) {
            IpocUnit::Ms => (self.cfg.cycle_ns / 1_000_000) as u64,
            IpocUnit::Cycle => 1,
        }
    }

    /// Driver time of an IPOC (ns), once started.
    pub fn time_of(&self, ipoc: u64) -> Option<i64> {
        let (i0, t0) = self.base?;
        Some(t0.saturating_add((ipoc.wrapping_sub(i0) as i64).saturating_mul(self.tick_ns())))
    }

    /// Driver time of a fractional IPOC (a sensor stamped on the robot's clock, in its unit).
    pub fn time_of_ipoc(&self, ipoc: f64) -> Option<i64> {
        let (i0, t0) = self.base?;
        Some(t0 + ((ipoc - i0 as f64) * self.tick_ns() as f64).round() as i64)
    }

    /// Queues a sensor sample for the next cycle (dropped and counted if the queue is full).
    pub fn on_sensor(&mut self, sample: SensorSample) {
        if self.n_pending == MAX_PENDING {
            self.stats.sensor_overflow += 1;
            return;
        }
        self.pending[self.n_pending] = Some(sample);
        self.n_pending += 1;
    }

    /// Stops the robot smoothly from outside (robot silence, operator).
    pub fn stop(&mut self, cause: Cause) {
        if let Some(m) = self.monitor.as_mut() {
            m.stop(cause);
        }
    }

    /// A frame that arrived while the driver was behind (a newer one is queued): no answer.
    /// If it continues the session's IPOC sequence it is taken into it (so it is not counted as
    /// lost) and counted as late; otherwise (a jump, a spoof) it is counted as rejected.
    pub fn skip_late(&mut self, datagram: &[u8]) {
        let Ok(frame) = self.protocol.decode(datagram) else {
            self.stats.malformed += 1;
            return;
        };
        let tpc = self.ticks_per_cycle().max(1);
        let continues = self.base.is_some()
            && self.candidate.is_none()
            && frame.ipoc > self.last_ipoc
            && (frame.ipoc - self.last_ipoc).div_ceil(tpc) <= self.cfg.session_gap_cycles;
        if !continues {
            self.stats.rejected += 1;
            return;
        }
        let gap = (frame.ipoc - self.last_ipoc).div_ceil(tpc);
        self.stats.lost += gap - 1;
        if let Some(f) = self.following.as_mut() {
            f.advance(&self.last_command, gap);
        }
        self.last_ipoc = frame.ipoc;
        if frame.delay.is_some() {
            self.last_delay = frame.delay;
        }
        self.stats.late += 1;
        self.late_run += 1;
    }

    /// Handles one robot datagram; writes the answer into `answer`.
    ///
    /// The cycle: `decode_frame`, `sequence` (sessions and the IPOC sequence),
    /// `note_taken` (what the robot took of the last answer), `step_law`
    /// (samples delivered, eq. 6 … 15), `judge` (following, lateness, watchdog, safety
    /// monitor), then the answer (zero increments for a #RELATIVE robot after a stop).
    pub fn on_robot(&mut self, datagram: &[u8], answer: &mut [u8]) -> Handled {
        let (frame, q_actual) = match self.decode_frame(datagram) {
            Continue(f) => f,
            Break(h) => return h,
        };
        let (session, lost) = match self.sequence(&frame, &q_actual, answer) {
            Continue(s) => s,
            Break(h) => return h,
        };
        self.note_taken(&frame, session.is_some(), lost);
        let t_ns = self.time_of(frame.ipoc).unwrap_or(0);
        let law_failed = self.step_law(t_ns, &q_actual);
        let q_request = if law_failed {
            self.last_command
        } else {
            self.out.q_command
        };
        let (q_command, verdict, sensor, following_error, following) =
            self.judge(&q_actual, &q_request, t_ns, law_failed);
        // A shaped or capped command is what the robot gets: the law hears of it (an
        // accumulating law takes it as its state instead of winding up against the limiter).
        if matches!(verdict, Verdict::Limited(_)) {
            self.stats.limited += 1;
            if !law_failed {
                self.law.sent(&q_command, t_ns);
            }
        }
        // A robot that adds corrections up (RSI #RELATIVE) is held with zero increments: seen
        // at the stop, or afterwards while braking (the following monitor keeps judging, so a
        // stop for another cause cannot brake a #RELATIVE robot away).
        if let Verdict::Stopping(c) = verdict {
            self.latched.get_or_insert(c);
            let seen = match (c, following) {
                (Cause::Following { relative: true, .. }, _) => Some(c),
                (_, Some(f @ Cause::Following { relative: true, .. })) => Some(f),
                _ => None,
            };
            if let (None, Some(f)) = (self.relative_hold, seen) {
                // Reported after the stop itself when it is not the stop's own cause.
                self.relative_hold = Some((f, f == c));
            }
        }
        let relative = self.relative_hold.is_some();
        let ak: Joints = if relative {
            [0.0; DOF]
        } else {
            std::array::from_fn(|j| q_command[j] - self.reference[j])
        };
        if let Some(f) = self.following.as_mut() {
            f.advance(&q_command, 1);
        }
        self.last_command = q_command;
        self.last_ak = ak;
        let record = CycleRecord {
            k: self.stats.cycles,
            ipoc: frame.ipoc,
            t_ns,
            robot_delay: frame.delay,
            q_actual,
            q_request,
            q_command,
            ak,
            following_error,
            verdict,
            sensor,
            law_failed,
        };
        self.stats.cycles += 1;
        let stop = matches!(verdict, Verdict::Stopping(_)) && self.at_rest();
        match self
            .protocol
            .encode(frame.ipoc, &q_command, &ak, stop, answer)
        {
            Ok(len) => Handled::Answered {
                len,
                record,
                session,
                lost,
            },
            Err(e) => Handled::Ignored {
                ipoc: Some(frame.ipoc),
                why: Ignore::Malformed(e),
            },
        }
    }
}
