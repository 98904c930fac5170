//! The driver's cycle logic, without sockets: one robot datagram in, one answer out.
//!
//! ```text
//! <Rob> datagram ──decode──► IPOC, AIPos ──► law.step (pending sensor samples)
//!        ──► safety monitor (limits, shaping, watchdog stop) ──► AK = q_c − q_start ──► <Sen>
//! ```
//!
//! Time: RSI's IPOC counts milliseconds on the robot; the driver's clock is
//! `t = (IPOC − IPOC₀)·1 ms` in ns, so lost robot packets do not shift time. Sensor samples must
//! carry capture and arrival stamps on that clock. AK is sent as the correction relative to the
//! joints of the first frame (RSI_ON #ABSOLUTE with axis corrections, as the ROS drivers use it).
//!
//! Bad or odd robot datagrams are counted and never reach the law: a malformed one gets no
//! answer (it has no IPOC to echo); a repeated IPOC gets the previous answer again; an older one
//! is ignored. Everything runs without allocation after construction.

use outerloop::control::{ControlLaw, CycleInput, CycleOutput, SensorSample};
use outerloop::kinematics::{DOF, Joints};
use outerloop::safety::{Cause, SafetyMonitor, SensorState, SensorWatchdog, Verdict};

use crate::{Correction, RobotFrame, RsiError, SensorFrame};

/// Most sensor samples queued between two robot cycles.
pub const MAX_PENDING: usize = 32;

/// Counters of a driver run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverStats {
    /// Robot frames answered.
    pub cycles: u64,
    /// Malformed robot datagrams (not answered).
    pub malformed: u64,
    /// Repeated IPOCs (answered with the previous answer).
    pub duplicates: u64,
    /// IPOCs older than the newest seen (ignored).
    pub reordered: u64,
    /// Robot frames lost (gaps in the IPOC sequence).
    pub lost: u64,
    /// Sensor samples dropped because the queue was full.
    pub sensor_overflow: u64,
    /// Robot frames without actual joints (the law then cannot run).
    pub missing_joints: u64,
    /// The `Delay` count the robot last reported (its late-answer counter).
    pub robot_delay: u32,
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
    /// Actual joints reported, rad.
    pub q_actual: Joints,
    /// What the law asked for, rad.
    pub q_request: Joints,
    /// What was sent (after the safety monitor), rad.
    pub q_command: Joints,
    /// The monitor's decision.
    pub verdict: Verdict,
    /// The sensor watchdog's view.
    pub sensor: SensorState,
    /// Whether the law failed this cycle (the monitor then stops).
    pub law_failed: bool,
}

/// What [`DriverCore::on_robot`] did with a datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Handled {
    /// Answered a new cycle: `len` bytes of answer in the buffer.
    Answered {
        /// Answer length.
        len: usize,
        /// The cycle's record.
        record: CycleRecord,
    },
    /// Answered a repeated IPOC with the previous command.
    Repeated {
        /// Answer length.
        len: usize,
    },
    /// Ignored (older IPOC, or malformed: see the error).
    Ignored(Option<RsiError>),
}

/// Builds the safety monitor at the joints of the first robot frame.
pub type MonitorFactory = Box<dyn Fn(&Joints) -> outerloop::Result<SafetyMonitor> + Send>;

/// The driver's per-cycle logic (see the module docs).
pub struct DriverCore {
    law: Box<dyn ControlLaw + Send>,
    monitor: Option<SafetyMonitor>,
    make_monitor: MonitorFactory,
    watchdog: SensorWatchdog,
    watchdog0: SensorWatchdog,
    sensor: usize,
    sen_type: String,
    cycle_ns: i64,
    ipoc0: Option<u64>,
    last_ipoc: u64,
    start: Joints,
    last_command: Joints,
    pending: [Option<SensorSample>; MAX_PENDING],
    n_pending: usize,
    batch: [SensorSample; MAX_PENDING],
    out: CycleOutput,
    stats: DriverStats,
}

impl DriverCore {
    /// A driver running `law`, answering with `<Sen Type="sen_type">`, watching sensor
    /// `sensor` with `watchdog`; the safety monitor is built by `make_monitor` at the joints of
    /// the first robot frame.
    pub fn new(
        law: Box<dyn ControlLaw + Send>,
        make_monitor: MonitorFactory,
        watchdog: SensorWatchdog,
        sensor: usize,
        sen_type: &str,
        cycle_ns: i64,
    ) -> Self {
        DriverCore {
            law,
            monitor: None,
            make_monitor,
            watchdog,
            watchdog0: watchdog,
            sensor,
            sen_type: sen_type.to_owned(),
            cycle_ns,
            ipoc0: None,
            last_ipoc: 0,
            start: [0.0; DOF],
            last_command: [0.0; DOF],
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
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// Forgets the run: the next robot frame starts a new one (new start pose, new IPOC₀).
    pub fn restart(&mut self) {
        self.monitor = None;
        self.watchdog = self.watchdog0;
        self.ipoc0 = None;
        self.last_ipoc = 0;
        self.n_pending = 0;
        self.pending = [None; MAX_PENDING];
        self.stats = DriverStats::default();
    }

    /// The law's last output (desired pose for logs).
    pub fn law_output(&self) -> &CycleOutput {
        &self.out
    }

    /// Driver time of an IPOC (ns since the first frame), if started.
    pub fn time_of(&self, ipoc: u64) -> Option<i64> {
        self.ipoc0
            .map(|i0| (ipoc.wrapping_sub(i0) as i64).saturating_mul(1_000_000))
    }

    /// Driver time of a fractional IPOC in ms (a sensor stamped on the robot's clock).
    pub fn time_of_ipoc_ms(&self, ipoc_ms: f64) -> Option<i64> {
        self.ipoc0
            .map(|i0| ((ipoc_ms - i0 as f64) * 1e6).round() as i64)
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

    /// Stops the robot smoothly from outside (robot silence is handled by the caller's socket
    /// timeout; operator stop).
    pub fn stop(&mut self, cause: Cause) {
        if let Some(m) = self.monitor.as_mut() {
            m.stop(cause);
        }
    }

    /// Handles one robot datagram; writes the answer into `answer`.
    pub fn on_robot(&mut self, datagram: &[u8], answer: &mut [u8]) -> Handled {
        let frame = match RobotFrame::decode(datagram) {
            Ok(f) => f,
            Err(e) => {
                self.stats.malformed += 1;
                return Handled::Ignored(Some(e));
            }
        };
        if let Some(d) = frame.delay {
            self.stats.robot_delay = d;
        }
        let Some(q_actual) = frame.actual_joints else {
            self.stats.missing_joints += 1;
            return Handled::Ignored(Some(RsiError::Missing { element: "AIPos" }));
        };
        let first = self.ipoc0.is_none();
        if !first {
            if frame.ipoc == self.last_ipoc {
                self.stats.duplicates += 1;
                return match self.answer(self.last_command, frame.ipoc, answer) {
                    Ok(len) => Handled::Repeated { len },
                    Err(e) => Handled::Ignored(Some(e)),
                };
            }
            if frame.ipoc < self.last_ipoc {
                self.stats.reordered += 1;
                return Handled::Ignored(None);
            }
        }
        let ms_per_cycle = (self.cycle_ns / 1_000_000).max(1) as u64;
        if first {
            self.ipoc0 = Some(frame.ipoc);
            self.start = q_actual;
            self.last_command = q_actual;
            match (self.make_monitor)(&q_actual) {
                Ok(m) => self.monitor = Some(m),
                Err(_) => {
                    // Without a monitor nothing may move: hold the start pose.
                    self.monitor = None;
                }
            }
            if self.law.reset(&q_actual, 0).is_err() {
                self.monitor = None;
            }
            // The prediction window also covers the wait for the first sample.
            self.watchdog.sample(0);
        } else {
            let gap = (frame.ipoc - self.last_ipoc) / ms_per_cycle;
            self.stats.lost += gap.saturating_sub(1);
        }
        self.last_ipoc = frame.ipoc;
        let t_ns = self.time_of(frame.ipoc).unwrap_or(0);
        // Deliver the samples that have arrived by now, in arrival order.
        let mut n = 0;
        for i in 0..self.n_pending {
            if let Some(s) = self.pending[i].take() {
                if s.sensor == self.sensor {
                    self.watchdog.sample(s.arrival_ns);
                }
                self.batch[n] = s;
                n += 1;
            }
        }
        self.n_pending = 0;
        let samples = &mut self.batch[..n];
        samples.sort_unstable_by_key(|s| (s.arrival_ns, s.sensor, s.capture_ns));
        let input = CycleInput {
            k: self.stats.cycles,
            t_ns,
            q_actual: Some(q_actual),
            samples,
        };
        let law_failed = self.law.step(&input, &mut self.out).is_err()
            || self.out.q_command.iter().any(|v| !v.is_finite());
        let q_request = if law_failed {
            self.last_command
        } else {
            self.out.q_command
        };
        let sensor = self.watchdog.state(t_ns);
        let (q_command, verdict) = match self.monitor.as_mut() {
            Some(m) => {
                if law_failed || sensor == SensorState::Hold {
                    m.stop(Cause::External);
                }
                m.step(&q_request, self.cycle_ns as f64 * 1e-9)
            }
            None => (self.start, Verdict::Stopping(Cause::External)),
        };
        self.last_command = q_command;
        let record = CycleRecord {
            k: self.stats.cycles,
            ipoc: frame.ipoc,
            t_ns,
            q_actual,
            q_request,
            q_command,
            verdict,
            sensor,
            law_failed,
        };
        self.stats.cycles += 1;
        match self.answer(q_command, frame.ipoc, answer) {
            Ok(len) => Handled::Answered { len, record },
            Err(e) => Handled::Ignored(Some(e)),
        }
    }

    fn answer(&self, q: Joints, ipoc: u64, buf: &mut [u8]) -> Result<usize, RsiError> {
        let ak: Joints = std::array::from_fn(|j| q[j] - self.start[j]);
        SensorFrame {
            sen_type: &self.sen_type,
            correction: Correction::Axis(ak),
            digital_out: None,
            ipoc,
        }
        .encode(buf)
    }
}
