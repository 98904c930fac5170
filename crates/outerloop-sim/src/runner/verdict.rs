//! The run's summary and its verdict (stable, limit-cycle, target-lost, unstable): metrics
//! against the ground truth, losses, the peak accelerations.

use super::*;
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
pub(super) struct PeakAccel {
    /// The two cycles before: time, desired, true position.
    prev: [(i64, Vector3<f64>, Vector3<f64>); 2],
    seen: usize,
    desired: f64,
    actual: f64,
}

impl PeakAccel {
    pub(super) fn new() -> Self {
        PeakAccel {
            prev: [(0, Vector3::zeros(), Vector3::zeros()); 2],
            seen: 0,
            desired: 0.0,
            actual: 0.0,
        }
    }
    pub(super) fn push(&mut self, t_ns: i64, desired: Vector3<f64>, actual: Vector3<f64>) {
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
    pub(super) fn peaks(&self) -> (f64, f64) {
        if self.seen < 3 {
            (f64::NAN, f64::NAN)
        } else {
            (self.desired, self.actual)
        }
    }
}

impl Simulation {
    pub(super) fn summarize(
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
    pub(super) fn task_unit(&self) -> String {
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
    pub(super) fn truth(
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
    pub(super) fn target_losses(l: &Losses) -> (f64, bool) {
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
    pub(super) fn count_losses(&self, samples: &[SensorSample], l: &mut Losses) {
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
}
