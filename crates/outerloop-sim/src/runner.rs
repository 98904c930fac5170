//! The closed-loop runner: drives any [`ControlLaw`] against the plant, the sensors and the
//! environment, logs every cycle, and computes metrics and a stability verdict.
//!
//! One cycle `k` at `t_k = k·T`:
//! 1. samples that arrived by `t_k` are handed to the law in arrival order;
//! 2. the interface reports `q_a(k)` (or nothing);
//! 3. the law writes `q_c(k)`;
//! 4. the row of cycle `k` is logged (true actual pose, error against ground truth);
//! 5. the plant runs through `(t_k, t_{k+1}]` holding `q_c(k)`; every sensor capture that falls
//!    into that interval is taken on the sub-step trajectory.
//!
//! **Stability verdict.** A run is *unstable* if it diverges (a law error, a non-finite value, or
//! a ground-truth error beyond `divergence_m`) or if the loop does not forget a disturbance:
//! the scenario is run a second time with the same seed and a small displacement of the robot
//! (`probe_m` along the primary sensor's measured direction, at the end of the start-up), and
//! the difference between the two runs' tool positions must decay. This tests the loop itself
//! (incremental stability, the property eq. 14 is about) independently of how hard the tracking
//! task is: a bounded tracking error on a rough contour does not fool it.
//!
//! The probe alone cannot see two failures, which the verdict names separately:
//! - **limit-cycle**: an unstable loop whose growth the plant's velocity and acceleration
//!   limits bound. Both runs settle on the same oscillation, so the probe's effect may decay.
//!   When the plant saturates in more than [`LIMIT_CYCLE_SATURATION`] of the cycles of the
//!   last quarter, the run is repeated with the limits lifted: if it then diverges or does not
//!   forget the probe, the limits were what bounded it. (Saturation from noise amplified by a
//!   prediction, on a loop that is stable without limits, is not a limit cycle.)
//! - **target-lost**: the task sensor's samples after the start-up carry no detection more
//!   often than its declared loss probability plus [`TARGET_LOST_EXCESS`], or every sample of
//!   the last [`TARGET_LOST_TAIL`] of the run is lost (the object out of the field of view):
//!   the loop is open, and whatever the error it is not tracking.
//!
//! The verdict is `unstable` (diverged, or not forgetting without saturation), `limit-cycle`,
//! `target-lost` or `stable`; `stable` is true only for the last.

use nalgebra::Vector3;
use outerloop::control::{ControlLaw, CycleInput, CycleOutput, Reading, SensorSample, Status};
use outerloop::kinematics::{Joints, Robot};
use outerloop::{Pose, Vec6};
use serde::Serialize;

use crate::env::Environment;
use crate::plant::{PlantConfig, RobotPlant};
use crate::rng::{SimRng, stream};
use crate::sensor::{SensorConfig, SensorSim, contact_force, true_reading};
use crate::time::{Periodic, seconds};

use outerloop::safety::{SafetyLimits, SafetyMonitor, Verdict as Limited};
use outerloop_spec::cell::Cell;
pub use outerloop_spec::task::{MetricsConfig, Task, TaskSwitch};

/// Everything a run needs.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Robot model (kinematics, limits).
    pub robot: Robot,
    /// Position-loop plant.
    pub plant: PlantConfig,
    /// The world.
    pub env: Environment,
    /// Sensors, indexed as in [`SensorSample::sensor`].
    pub sensors: Vec<SensorConfig>,
    /// Start joints.
    pub q0: Joints,
    /// Run length, ns.
    pub duration_ns: i64,
    /// Seed of every random stream.
    pub seed: u64,
    /// Error definition.
    pub task: Task,
    /// Metrics.
    pub metrics: MetricsConfig,
    /// The drive's safety limiter between the law and the plant (`[limits]`), if any.
    pub limits: Option<SafetyLimits>,
    /// Counts every simulated control cycle (of every run of this simulation and its clones),
    /// for a progress display; `None`: not counted.
    pub progress: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
}

/// One logged control cycle (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Cycle index.
    pub k: u64,
    /// Time, ns.
    pub t_ns: i64,
    /// Commanded joints, rad.
    pub q_command: Joints,
    /// True actual joints, rad.
    pub q_actual: Joints,
    /// Desired flange position, m.
    pub x_desired: Vector3<f64>,
    /// True flange position, m.
    pub x_actual: Vector3<f64>,
    /// First counted component of the newest sample delivered this cycle (NaN if none).
    pub sensor_value: f64,
    /// First counted component of the true reading now.
    pub true_value: f64,
    /// First counted component of the desired value now.
    pub desired_value: f64,
    /// Ground-truth error (norm over the counted components), m.
    pub error_m: f64,
    /// The same error in the task sensor's own units (m, or N and N·m for force sensors).
    pub error_task: f64,
    /// Law status.
    pub holding: bool,
    /// Whether the plant saturated during this cycle.
    pub saturated: bool,
}

/// Fraction of saturated cycles in the last quarter beyond which a bounded run is a limit cycle.
pub const LIMIT_CYCLE_SATURATION: f64 = 0.02;
/// Lost detections beyond the declared loss probability by this fraction: the target is lost.
pub const TARGET_LOST_EXCESS: f64 = 0.25;
/// The fraction of the run at its end in which every lost sample means the target is gone.
pub const TARGET_LOST_TAIL: f64 = 0.1;

/// What a run's loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Bounded, forgets disturbances, tracks its target.
    Stable,
    /// Diverged, or does not forget a disturbance.
    Unstable,
    /// Bounded only by the plant's limits.
    LimitCycle,
    /// The sensor lost the target.
    TargetLost,
    /// The safety limits (`[limits]`) stopped the robot.
    Stopped,
}

impl Verdict {
    /// The name in summaries.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Stable => "stable",
            Verdict::Unstable => "unstable",
            Verdict::LimitCycle => "limit-cycle",
            Verdict::TargetLost => "target-lost",
            Verdict::Stopped => "stopped",
        }
    }
}

/// Per-law results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Law name.
    pub law: String,
    /// RMS ground-truth error after the start-up, m.
    pub rms_error_m: f64,
    /// Largest ground-truth error after the start-up, m.
    pub max_error_m: f64,
    /// RMS error over the last quarter of the run, m.
    pub final_rms_error_m: f64,
    /// The task sensor's unit: `m` (cameras), `N` (force sensors), or `m|N` for a task that
    /// switches between kinds.
    pub task_unit: String,
    /// RMS error after the start-up in the task unit.
    pub rms_error_task: f64,
    /// Largest error after the start-up in the task unit.
    pub max_error_task: f64,
    /// RMS error over the last quarter in the task unit.
    pub final_rms_error_task: f64,
    /// `verdict == stable`.
    pub stable: bool,
    /// The verdict (see the module docs).
    pub verdict: Verdict,
    /// Fraction of the task sensor's samples after the start-up without a detection.
    pub lost_fraction: f64,
    /// Fraction of the last quarter's cycles in which the plant saturated.
    pub final_saturated_fraction: f64,
    /// Cycles run (up to a fault).
    pub cycles: u64,
    /// Cycles in which the plant saturated.
    pub saturated_cycles: u64,
    /// Cycles in which the law reported holding.
    pub holding_cycles: u64,
    /// Start-up excluded from the error metrics, s.
    pub startup_s: f64,
    /// Probe effect at the end relative to its peak (`null` without a probe).
    pub probe_ratio: Option<f64>,
    /// What ended the run early, if anything.
    pub fault: Option<String>,
    /// Largest acceleration of the desired flange position after the start-up (second
    /// difference over cycles), m/s².
    pub peak_accel_desired_m_s2: f64,
    /// Largest acceleration of the true flange position after the start-up, m/s².
    pub peak_accel_actual_m_s2: f64,
    /// With `[limits]`: the cycles whose command the limiter changed (step capped or shaped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limited_cycles: Option<u64>,
    /// With `[limits]`: why and when the limits stopped the robot, if they did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit_stop: Option<String>,
}

/// Largest second differences of the desired and the true flange position over consecutive
/// cycles after the start-up, divided by the period², m/s² (NaN for fewer than three cycles),
/// accumulated while the run goes.
#[derive(Debug, Clone, Copy)]
struct PeakAccel {
    /// The two cycles before: time, desired, true position.
    prev: [(i64, Vector3<f64>, Vector3<f64>); 2],
    seen: usize,
    desired: f64,
    actual: f64,
}

impl PeakAccel {
    fn new() -> Self {
        PeakAccel {
            prev: [(0, Vector3::zeros(), Vector3::zeros()); 2],
            seen: 0,
            desired: 0.0,
            actual: 0.0,
        }
    }
    fn push(&mut self, t_ns: i64, desired: Vector3<f64>, actual: Vector3<f64>) {
        if self.seen >= 2 {
            let [(t0, d0, a0), (_, d1, a1)] = self.prev;
            let dt = (t_ns - t0) as f64 * 0.5e-9;
            let dt2 = dt * dt;
            self.desired = self.desired.max((desired - 2.0 * d1 + d0).norm() / dt2);
            self.actual = self.actual.max((actual - 2.0 * a1 + a0).norm() / dt2);
        }
        self.prev = [self.prev[1], (t_ns, desired, actual)];
        self.seen += 1;
    }
    fn peaks(&self) -> (f64, f64) {
        if self.seen < 3 {
            (f64::NAN, f64::NAN)
        } else {
            (self.desired, self.actual)
        }
    }
}

/// Where a run's log goes while the run goes ([`Simulation::run_into`]): every cycle's row and
/// the sensor samples delivered in it, in order, up to the end or the fault.
pub trait RunSink {
    /// One control cycle.
    fn row(&mut self, row: &LogRow);
    /// The sensor samples delivered to the law in the cycle whose row follows.
    fn samples(&mut self, samples: &[SensorSample]);
}

/// A [`RunSink`] that keeps everything in memory.
#[derive(Debug, Clone, Default)]
pub struct Collect {
    /// Every cycle.
    pub rows: Vec<LogRow>,
    /// Every delivered sample.
    pub samples: Vec<SensorSample>,
}

impl RunSink for Collect {
    fn row(&mut self, row: &LogRow) {
        self.rows.push(*row);
    }
    fn samples(&mut self, samples: &[SensorSample]) {
        self.samples.extend_from_slice(samples);
    }
}

/// A [`RunSink`] that keeps nothing (the summary alone).
#[derive(Debug, Clone, Copy, Default)]
pub struct Discard;

impl RunSink for Discard {
    fn row(&mut self, _: &LogRow) {}
    fn samples(&mut self, _: &[SensorSample]) {}
}

/// A run's log and summary.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Every cycle up to the end or the fault.
    pub rows: Vec<LogRow>,
    /// Every sensor sample delivered to the law, in delivery order.
    pub samples: Vec<SensorSample>,
    /// Metrics.
    pub summary: Summary,
}

/// What the summary needs of each cycle (56 bytes, against a [`LogRow`]'s 250).
#[derive(Debug, Clone, Copy)]
struct Cycle {
    t_ns: i64,
    x_actual: Vector3<f64>,
    error_m: f64,
    error_task: f64,
    saturated: bool,
    holding: bool,
}

/// Counts of the task sensor's samples captured after the start-up (see
/// [`Simulation::target_losses`]).
#[derive(Debug, Clone, Copy, Default)]
struct Losses {
    n: u64,
    lost: u64,
    tail_n: u64,
    tail_lost: u64,
}

struct Trace {
    cycles: Vec<Cycle>,
    losses: Losses,
    accel: PeakAccel,
    fault: Option<String>,
    /// Cycles the limiter changed.
    limited: u64,
    /// The limiter's stop.
    limit_stop: Option<String>,
}

impl Trace {
    fn len(&self) -> usize {
        self.cycles.len()
    }
    fn position(&self, k: usize) -> Vector3<f64> {
        self.cycles[k].x_actual
    }
    fn diverged(&self, limit: f64) -> bool {
        let bad = |e: f64| !e.is_finite() || e > limit;
        self.fault.is_some() || self.cycles.iter().any(|c| bad(c.error_m))
    }
}

impl Simulation {
    /// The simulation of `cell` in `env` for `duration_ns`, judged with `metrics`.
    pub fn from_cell(
        cell: Cell,
        env: Environment,
        duration_ns: i64,
        metrics: MetricsConfig,
    ) -> Self {
        Simulation {
            robot: cell.robot,
            plant: cell.plant,
            env,
            sensors: cell.sensors,
            q0: cell.q0,
            duration_ns,
            seed: cell.seed,
            task: cell.task,
            metrics,
            limits: None,
            progress: None,
        }
    }

    /// The cell this simulation runs (what a law and its certificate know of it).
    pub fn cell(&self) -> Cell {
        Cell {
            robot: self.robot.clone(),
            plant: self.plant,
            sensors: self.sensors.clone(),
            task: self.task,
            q0: self.q0,
            seed: self.seed,
            contact_stiffness_n_m: self.env.contact_stiffness(),
        }
    }

    /// Number of control cycles in the run.
    pub fn cycles(&self) -> u64 {
        (self.duration_ns / self.plant.cycle_ns).max(0) as u64
    }

    /// Runs `law` (and the probe run, if configured) and returns log and summary.
    pub fn run(&self, law: &mut dyn ControlLaw) -> RunResult {
        let mut log = Collect::default();
        let summary = self.run_into(law, &mut log);
        RunResult {
            rows: log.rows,
            samples: log.samples,
            summary,
        }
    }

    /// Runs `law` (and the probe run, if configured), handing each cycle's row and samples to
    /// `sink` as the run goes, and returns the summary. Besides the sink it keeps 56 bytes per
    /// cycle (what the summary needs).
    pub fn run_into(&self, law: &mut dyn ControlLaw, sink: &mut dyn RunSink) -> Summary {
        let nominal = self.run_once(law, None, Some(sink));
        let mut probe_ratio = None;
        if self.metrics.probe && nominal.fault.is_none() {
            let k_probe = (self.metrics.startup_ns / self.plant.cycle_ns).max(1) as u64;
            if k_probe + 10 < nominal.len() as u64 {
                let perturbed = self.run_once(law, Some(k_probe), None);
                probe_ratio = Some(match &perturbed.fault {
                    Some(_) => f64::INFINITY,
                    None => probe_effect(&nominal, &perturbed, k_probe as usize),
                });
            }
        }
        let mut summary = self.summarize(law.name(), &nominal, probe_ratio, false);
        if summary.final_saturated_fraction > LIMIT_CYCLE_SATURATION
            && matches!(summary.verdict, Verdict::Stable | Verdict::Unstable)
            && self.unstable_without_limits(law)
        {
            summary = self.summarize(law.name(), &nominal, probe_ratio, true);
        }
        summary
    }

    /// Whether `law` diverges or keeps a disturbance once the plant's speed and acceleration
    /// limits are lifted.
    fn unstable_without_limits(&self, law: &mut dyn ControlLaw) -> bool {
        let mut free = self.clone();
        free.plant.max_speed = [f64::INFINITY; 6];
        free.plant.max_accel = [f64::INFINITY; 6];
        let nominal = free.run_once(law, None, None);
        if nominal.diverged(self.metrics.divergence_m) {
            return true;
        }
        let k_probe = (self.metrics.startup_ns / self.plant.cycle_ns).max(1) as u64;
        if k_probe + 10 >= nominal.len() as u64 {
            return false;
        }
        let perturbed = free.run_once(law, Some(k_probe), None);
        perturbed.fault.is_some()
            || probe_effect(&nominal, &perturbed, k_probe as usize) > self.metrics.probe_decay
    }

    fn summarize(
        &self,
        law: &str,
        t: &Trace,
        probe_ratio: Option<f64>,
        limits_bound_it: bool,
    ) -> Summary {
        let rows = &t.cycles;
        let start = rows
            .iter()
            .position(|r| r.t_ns >= self.metrics.startup_ns)
            .unwrap_or(rows.len());
        let after = &rows[start..];
        let rms_of = |rs: &[Cycle], e: fn(&Cycle) -> f64| {
            if rs.is_empty() {
                f64::NAN
            } else {
                (rs.iter().map(|r| e(r) * e(r)).sum::<f64>() / rs.len() as f64).sqrt()
            }
        };
        let rms = |rs: &[Cycle]| rms_of(rs, |r| r.error_m);
        let max_error = after.iter().map(|r| r.error_m).fold(0.0, f64::max);
        let diverged = t.diverged(self.metrics.divergence_m);
        let forgets = probe_ratio.is_none_or(|p| p <= self.metrics.probe_decay);
        let last_quarter = &after[after.len() * 3 / 4..];
        let final_saturated_fraction = if last_quarter.is_empty() {
            0.0
        } else {
            last_quarter.iter().filter(|r| r.saturated).count() as f64 / last_quarter.len() as f64
        };
        let (lost_fraction, tail_lost) = Self::target_losses(&t.losses);
        let loss_declared = self.sensors[self.task.sensor].timing().loss_probability;
        let verdict = if t.limit_stop.is_some() {
            Verdict::Stopped
        } else if diverged {
            Verdict::Unstable
        } else if tail_lost || lost_fraction > loss_declared + TARGET_LOST_EXCESS {
            Verdict::TargetLost
        } else if limits_bound_it {
            Verdict::LimitCycle
        } else if !forgets {
            Verdict::Unstable
        } else {
            Verdict::Stable
        };
        let (peak_desired, peak_actual) = t.accel.peaks();
        Summary {
            law: law.to_owned(),
            rms_error_m: rms(after),
            max_error_m: max_error,
            final_rms_error_m: rms(last_quarter),
            task_unit: self.task_unit(),
            rms_error_task: rms_of(after, |r| r.error_task),
            max_error_task: after.iter().map(|r| r.error_task).fold(0.0, f64::max),
            final_rms_error_task: rms_of(last_quarter, |r| r.error_task),
            stable: verdict == Verdict::Stable,
            verdict,
            lost_fraction,
            final_saturated_fraction,
            cycles: rows.len() as u64,
            saturated_cycles: rows.iter().filter(|r| r.saturated).count() as u64,
            holding_cycles: rows.iter().filter(|r| r.holding).count() as u64,
            startup_s: seconds(self.metrics.startup_ns),
            probe_ratio,
            fault: t.fault.clone(),
            peak_accel_desired_m_s2: peak_desired,
            peak_accel_actual_m_s2: peak_actual,
            limited_cycles: self.limits.map(|_| t.limited),
            limit_stop: t.limit_stop.clone(),
        }
    }

    /// The unit of the task sensor's errors (see [`Summary::task_unit`]).
    fn task_unit(&self) -> String {
        let unit = |i: usize| match self.sensors.get(i) {
            Some(SensorConfig::Force(_)) => "N",
            _ => "m",
        };
        let first = unit(self.task.sensor);
        match self.task.switch.map(|w| unit(w.sensor)) {
            Some(then) if then != first => "m|N".to_owned(),
            _ => first.to_owned(),
        }
    }

    /// The ground-truth error for the flange at `flange` at `t_ns` under the task `phase`
    /// ([`Task::at`]), m, and the first counted component of the true reading and of the
    /// desired value (sensor units).
    fn truth(
        &self,
        phase: (usize, [bool; 6], Vec6),
        t_ns: i64,
        flange: &Pose,
    ) -> (f64, f64, f64, f64) {
        let (sensor, components, desired) = phase;
        let cfg = &self.sensors[sensor];
        let nan = (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
        let Some(reading) = true_reading(cfg, &self.env, seconds(t_ns), flange) else {
            return nan;
        };
        let (value, scale) = match (reading, cfg) {
            (Reading::Position { s, .. }, _) => {
                (Vec6::new(s.x, s.y, s.z, 0.0, 0.0, 0.0), Vec6::repeat(1.0))
            }
            (Reading::Wrench(w), SensorConfig::Force(f)) => (w, f.compliance.diagonal()),
            _ => return nan,
        };
        let (mut e2, mut u2) = (0.0, 0.0);
        let mut first = None;
        for i in (0..6).filter(|&i| components[i]) {
            let d = scale[i] * (value[i] - desired[i]);
            e2 += d * d;
            u2 += (value[i] - desired[i]).powi(2);
            first.get_or_insert((value[i], desired[i]));
        }
        let (v, d) = first.unwrap_or((f64::NAN, f64::NAN));
        (e2.sqrt(), u2.sqrt(), v, d)
    }

    /// Of the task sensor's samples captured after the start-up: the fraction without a
    /// detection, and whether every one captured in the last [`TARGET_LOST_TAIL`] of the run
    /// was lost (false when there are none).
    fn target_losses(l: &Losses) -> (f64, bool) {
        // No sample at all after the start-up (a delay longer than the run): nothing was tracked.
        if l.n == 0 {
            return (1.0, true);
        }
        (
            l.lost as f64 / l.n as f64,
            l.tail_n > 0 && l.tail_lost == l.tail_n,
        )
    }

    /// Counts the task sensor's samples among `samples` into `l`.
    fn count_losses(&self, samples: &[SensorSample], l: &mut Losses) {
        let tail_from = self.duration_ns - (self.duration_ns as f64 * TARGET_LOST_TAIL) as i64;
        for s in samples
            .iter()
            .filter(|s| s.sensor == self.task.sensor && s.capture_ns >= self.metrics.startup_ns)
        {
            let lost = matches!(s.reading, Reading::Lost);
            l.n += 1;
            l.lost += u64::from(lost);
            if s.capture_ns >= tail_from {
                l.tail_n += 1;
                l.tail_lost += u64::from(lost);
            }
        }
    }

    /// The task's ground-truth error for the flange at `flange` at `t_ns`, m (NaN where the
    /// sensor has no reading): what the run's `error_m` holds, for drivers outside the runner.
    pub fn error_at(&self, t_ns: i64, flange: &Pose) -> f64 {
        self.truth(self.task.at(t_ns), t_ns, flange).0
    }

    /// Unit direction (base frame) of the primary sensor's first counted position component.
    fn probe_direction(&self, flange: &Pose) -> Vector3<f64> {
        let i = self.task.components.iter().position(|&c| c).unwrap_or(0) % 3;
        let mount = self.sensors[self.task.sensor].mount();
        (flange * mount).rotation * Vector3::ith(i, 1.0)
    }

    /// One run; with a `sink`, every row and sample goes to it as well.
    fn run_once(
        &self,
        law: &mut dyn ControlLaw,
        probe_at: Option<u64>,
        mut sink: Option<&mut dyn RunSink>,
    ) -> Trace {
        let n = self.cycles();
        let mut t = Trace {
            cycles: Vec::with_capacity(n as usize + 1),
            losses: Losses::default(),
            accel: PeakAccel::new(),
            fault: None,
            limited: 0,
            limit_stop: None,
        };
        if let Err(e) = law.reset(&self.q0, 0) {
            t.fault = Some(format!("reset: {e}"));
            return t;
        }
        // The drive's limiter, as `drive` puts it between the law and the robot.
        let mut guard = match self.limits {
            Some(l) => match SafetyMonitor::new(self.robot.clone(), l, &self.q0) {
                Ok(m) => Some(m),
                Err(e) => {
                    t.fault = Some(format!("limits: {e}"));
                    return t;
                }
            },
            None => None,
        };
        let dt = seconds(self.plant.cycle_ns);
        let mut stepper = self.stepper();
        let mut out = CycleOutput::default();
        loop {
            let k = stepper.k();
            if let Some(p) = &self.progress {
                p.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            let q_actual = stepper.actual();
            let x_actual = self.robot.forward(&q_actual);
            if probe_at == Some(k) {
                let d = self.probe_direction(&x_actual) * self.metrics.probe_m;
                stepper.push(&d);
            }
            let input = stepper.input();
            self.count_losses(input.samples, &mut t.losses);
            let stepped = law.step(&input, &mut out);
            if let Some(g) = guard.as_mut() {
                let (q, verdict) = g.step(&out.q_command, dt);
                out.q_command = q;
                match verdict {
                    Limited::Passed => {}
                    Limited::Limited(_) => t.limited += 1,
                    Limited::Stopping(c) => {
                        t.limit_stop
                            .get_or_insert_with(|| format!("cycle {k}: {c}"));
                    }
                }
                if matches!(verdict, Limited::Limited(_)) {
                    law.sent(&q, input.t_ns);
                }
            }
            let t_k = input.t_ns;
            let phase = self.task.at(t_k);
            let (error_m, error_task, true_value, desired_value) =
                self.truth(phase, t_k, &x_actual);
            let mut sensor_value = f64::NAN;
            if let Some(sink) = sink.as_deref_mut() {
                let (task_sensor, components, _) = phase;
                let first = components.iter().position(|&c| c).unwrap_or(0);
                sensor_value = input
                    .samples
                    .iter()
                    .rev()
                    .find(|s| s.sensor == task_sensor)
                    .map_or(f64::NAN, |s| match &s.reading {
                        Reading::Position { s, .. } => s[first % 3],
                        Reading::Wrench(w) => w[first],
                        Reading::Lost => f64::NAN,
                    });
                sink.samples(input.samples);
            }
            let saturated = stepper.saturated();
            let holding = out.status == Status::Holding;
            if t_k >= self.metrics.startup_ns {
                t.accel.push(
                    t_k,
                    out.x_desired.translation.vector,
                    x_actual.translation.vector,
                );
            }
            t.cycles.push(Cycle {
                t_ns: t_k,
                x_actual: x_actual.translation.vector,
                error_m,
                error_task,
                saturated,
                holding,
            });
            if let Some(sink) = sink.as_deref_mut() {
                sink.row(&LogRow {
                    k,
                    t_ns: t_k,
                    q_command: out.q_command,
                    q_actual,
                    x_desired: out.x_desired.translation.vector,
                    x_actual: x_actual.translation.vector,
                    sensor_value,
                    true_value,
                    desired_value,
                    error_m,
                    error_task,
                    holding,
                    saturated,
                });
            }
            if let Err(e) = stepped {
                t.fault = Some(format!("cycle {k}: {e}"));
                break;
            }
            if let Some(bad) = out.q_command.iter().find(|v| !v.is_finite()) {
                t.fault = Some(format!("cycle {k}: commanded joint is {bad}"));
                break;
            }
            if !error_m.is_finite() || error_m > self.metrics.divergence_m {
                t.fault = Some(format!(
                    "diverged at t = {:.3} s (cycle {k}): error {error_m:.4} m beyond divergence limit {} m",
                    seconds(t_k),
                    self.metrics.divergence_m
                ));
                break;
            }
            if k == n {
                break;
            }
            stepper.advance(&out.q_command);
        }
        t
    }

    /// The simulated cell cycle by cycle, for drivers outside the runner (e.g. a robot peer
    /// speaking a real protocol). The runner itself uses it, so both see the same cell.
    pub fn stepper(&self) -> Stepper<'_> {
        let plant = RobotPlant::new(self.plant, &self.q0, SimRng::new(self.seed, stream::PLANT));
        let mut sensors: Vec<SensorSim> = self
            .sensors
            .iter()
            .enumerate()
            .map(|(i, c)| {
                SensorSim::new(
                    i,
                    c.clone(),
                    SimRng::new(self.seed, stream::SENSOR_BASE + i as u64),
                )
            })
            .collect();
        // Captures at or before t = 0 see the start pose.
        let x0 = self.robot.forward(&self.q0);
        for s in &mut sensors {
            while s.next_capture_ns() <= 0 {
                s.capture(s.next_capture_ns(), &self.env, &x0);
            }
        }
        Stepper {
            sim: self,
            plant,
            sensors,
            cycle: Periodic {
                period_ns: self.plant.cycle_ns,
                phase_ns: 0,
            },
            k: 0,
            delivered: Vec::with_capacity(64),
            force_on_plant: self.plant.joint_compliance.iter().any(|&c| c != 0.0),
        }
    }
    fn apply_contact_torque(&self, plant: &mut RobotPlant, t: f64, q: &Joints, x: &Pose) {
        let mut tau = [0.0; 6];
        for cfg in &self.sensors {
            if let SensorConfig::Force(f) = cfg {
                let (force, tip) = contact_force(f, &self.env, t, x);
                let arm = tip - x.translation.vector;
                let m = arm.cross(&force);
                let w = Vec6::new(force.x, force.y, force.z, m.x, m.y, m.z);
                let (_, jac) = self.robot.jacobian(q);
                let t_ext = jac.transpose() * w;
                for j in 0..6 {
                    tau[j] += t_ext[j];
                }
            }
        }
        plant.set_external_torque(&tau);
    }
}

/// One simulated cell advanced cycle by cycle: [`Stepper::input`] gives what the controller
/// sees at cycle `k` (measured joints, the sensor samples that arrived), [`Stepper::advance`]
/// applies the command for the cycle and runs plant and sensors to the next one.
pub struct Stepper<'s> {
    sim: &'s Simulation,
    plant: RobotPlant,
    sensors: Vec<SensorSim>,
    cycle: Periodic,
    k: u64,
    delivered: Vec<SensorSample>,
    force_on_plant: bool,
}

impl Stepper<'_> {
    /// The current cycle index.
    pub fn k(&self) -> u64 {
        self.k
    }

    /// The true actual joints now.
    pub fn actual(&self) -> Joints {
        self.plant.actual()
    }

    /// Whether the plant saturated in the last cycle.
    pub fn saturated(&self) -> bool {
        self.plant.saturated()
    }

    /// Pushes the flange by `d` (m, base frame), as the runner's stability probe does.
    pub fn push(&mut self, d: &nalgebra::Vector3<f64>) {
        let (_, jac) = self.sim.robot.jacobian(&self.plant.actual());
        let twist = Vec6::new(d.x, d.y, d.z, 0.0, 0.0, 0.0);
        if let Some(dq) = jac.lu().solve(&twist) {
            self.plant.displace(&std::array::from_fn(|j| dq[j]));
        }
    }

    /// Puts the robot at rest at `q` (an operator moved it while the interface was off).
    pub fn rest_at(&mut self, q: &Joints) {
        self.plant.rest_at(q);
    }

    /// The samples captured but not yet arrived (each sensor's in arrival order): what a
    /// peer publishes at their arrival instants.
    pub fn in_flight(&self) -> impl Iterator<Item = &SensorSample> {
        self.sensors.iter().flat_map(|s| s.in_flight())
    }

    /// The controller's input at the current cycle (samples in arrival order).
    pub fn input(&mut self) -> CycleInput<'_> {
        let t_k = self.cycle.at(self.k);
        self.delivered.clear();
        for s in &mut self.sensors {
            s.deliver(t_k, &mut self.delivered);
        }
        self.delivered
            .sort_unstable_by_key(|s| (s.arrival_ns, s.sensor, s.capture_ns));
        CycleInput {
            k: self.k,
            t_ns: t_k,
            q_actual: self.plant.measured(),
            samples: &self.delivered,
        }
    }

    /// Applies `q_command` for the current cycle and advances to the next.
    pub fn advance(&mut self, q_command: &Joints) {
        let t_k = self.cycle.at(self.k);
        if self.force_on_plant {
            let q = self.plant.actual();
            let x = self.sim.robot.forward(&q);
            self.sim
                .apply_contact_torque(&mut self.plant, seconds(t_k), &q, &x);
        }
        self.plant.advance(q_command);
        self.k += 1;
        let t_next = self.cycle.at(self.k);
        for s in &mut self.sensors {
            while s.next_capture_ns() <= t_next {
                let tc = s.next_capture_ns();
                let frac = (tc - t_k) as f64 / (t_next - t_k) as f64;
                let x = self
                    .sim
                    .robot
                    .forward(&self.plant.actual_within_last_cycle(frac));
                s.capture(tc, &self.sim.env, &x);
            }
        }
    }
}

impl RunResult {
    /// `(t, q_actual)` of every logged cycle, for offline fitting.
    pub fn actual_joints(&self) -> Vec<(i64, Joints)> {
        self.rows.iter().map(|r| (r.t_ns, r.q_actual)).collect()
    }
}

/// Peak and final size of the difference between nominal and probed tool positions after the
/// probe: returns `final / peak` where final is the largest difference over the last quarter.
fn probe_effect(nominal: &Trace, probed: &Trace, k_probe: usize) -> f64 {
    let n = nominal.len().min(probed.len());
    if n <= k_probe + 4 {
        return f64::INFINITY;
    }
    let diff: Vec<f64> = (k_probe..n)
        .map(|k| (nominal.position(k) - probed.position(k)).norm())
        .collect();
    let peak = diff.iter().copied().fold(0.0, f64::max);
    let tail = &diff[diff.len() * 3 / 4..];
    let last = tail.iter().copied().fold(0.0, f64::max);
    if peak > 0.0 { last / peak } else { 0.0 }
}
