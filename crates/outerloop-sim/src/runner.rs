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

mod stepper;
mod verdict;

pub use stepper::Stepper;
use verdict::PeakAccel;
pub use verdict::{LIMIT_CYCLE_SATURATION, Summary, TARGET_LOST_EXCESS, TARGET_LOST_TAIL, Verdict};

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
        self.run_keeping_map(law, sink).0
    }

    /// [`Simulation::run_into`], and what the law's path map held at the end of the nominal
    /// run (before the probe run), to save for the next run on the same part.
    pub fn run_keeping_map(
        &self,
        law: &mut dyn ControlLaw,
        sink: &mut dyn RunSink,
    ) -> (Summary, Option<outerloop::predict::MapState>) {
        let nominal = self.run_once(law, None, Some(sink));
        let map = law.map_state();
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
        (summary, map)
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
    /// What ends a run at cycle `k` (at `t_k`): the law's error, a non-finite command, or a
    /// ground-truth error beyond the divergence limit.
    fn fault(
        &self,
        k: u64,
        t_k: i64,
        stepped: outerloop::Result<()>,
        q_command: &Joints,
        error_m: f64,
    ) -> Option<String> {
        if let Err(e) = stepped {
            return Some(format!("cycle {k}: {e}"));
        }
        if let Some(bad) = q_command.iter().find(|v| !v.is_finite()) {
            return Some(format!("cycle {k}: commanded joint is {bad}"));
        }
        if !error_m.is_finite() || error_m > self.metrics.divergence_m {
            return Some(format!(
                "diverged at t = {:.3} s (cycle {k}): error {error_m:.4} m beyond divergence limit {} m",
                seconds(t_k),
                self.metrics.divergence_m
            ));
        }
        None
    }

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
                limit(g, law, &mut out, &mut t, (k, input.t_ns, dt));
            }
            let t_k = input.t_ns;
            let phase = self.task.at(t_k);
            let (error_m, error_task, true_value, desired_value) =
                self.truth(phase, t_k, &x_actual);
            let mut sensor_value = f64::NAN;
            if let Some(sink) = sink.as_deref_mut() {
                sensor_value = task_reading(input.samples, phase.0, phase.1);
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
            t.fault = self.fault(k, t_k, stepped, &out.q_command, error_m);
            if t.fault.is_some() {
                break;
            }
            if k == n {
                break;
            }
            stepper.advance(&out.q_command);
        }
        t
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

/// The drive's limiter on cycle `k`'s command (at `t_ns`, step `dt`): shaped or capped in
/// place, counted, a stop noted, and the law told what was sent when it was changed.
fn limit(
    g: &mut SafetyMonitor,
    law: &mut dyn ControlLaw,
    out: &mut CycleOutput,
    t: &mut Trace,
    (k, t_ns, dt): (u64, i64, f64),
) {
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
        law.sent(&q, t_ns);
    }
}

/// The newest reading of `sensor` among `samples` in the first of its `components` (NaN for
/// none or a lost one): the log's `sensor_value`.
fn task_reading(samples: &[SensorSample], sensor: usize, components: [bool; 6]) -> f64 {
    let first = components.iter().position(|&c| c).unwrap_or(0);
    samples
        .iter()
        .rev()
        .find(|s| s.sensor == sensor)
        .map_or(f64::NAN, |s| match &s.reading {
            Reading::Position { s, .. } => s[first % 3],
            Reading::Wrench(w) => w[first],
            Reading::Lost => f64::NAN,
        })
}
