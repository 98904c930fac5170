//! The dead-time + first-order-lag model of the position loop (the observer's, the following
//! monitor's and the instruments' of the identification), its state and its fit to a log.

use super::LoopLog;
use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints};

/// A dead-time + first-order-lag model of the position loop, as the Sect. III-B observer runs
/// it: `q̂(k+1) = q̂(k) + α·(q_c(k − d) − q̂(k))`, `α = 1 − e^(−T/τ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LagModel {
    /// Dead time `d`, cycles.
    pub dead_time_cycles: usize,
    /// Lag τ, s.
    pub time_constant_s: f64,
    /// RMS simulation error of the model on the log, rad.
    pub rms_error_rad: f64,
}

/// Most dead-time cycles a [`LagState`] holds.
pub const MAX_LAG_DEAD_TIME: usize = 32;

impl LagModel {
    /// The lag's step per cycle of `cycle_s`, `α = 1 − e^(−T/τ)` (1 without a lag).
    pub fn alpha(&self, cycle_s: f64) -> f64 {
        lag_alpha(self.time_constant_s, cycle_s)
    }
}

/// The step `α = 1 − e^(−h/τ)` of a first-order lag `τ` over a step `h` (1 without a lag):
/// `x ← x + α·(u − x)`.
pub fn lag_alpha(tau_s: f64, step_s: f64) -> f64 {
    if tau_s > 0.0 {
        1.0 - (-step_s / tau_s).exp()
    } else {
        1.0
    }
}

/// The state of a [`LagModel`] driven by commands — the one recursion behind the observer of
/// Sect. III-B, the following monitor and the model's fit: after `advance(q_c(k))`,
/// `position()` is `q̂(k+1) = q̂(k) + α·(q_c(k − d) − q̂(k))`. Allocation-free; `d` up to
/// [`MAX_LAG_DEAD_TIME`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagState {
    q: Joints,
    queue: [Joints; MAX_LAG_DEAD_TIME + 1],
    head: usize,
}

impl LagState {
    /// At rest at `q`, with every queued command `q`.
    pub fn at(q: &Joints) -> Self {
        LagState {
            q: *q,
            queue: [*q; MAX_LAG_DEAD_TIME + 1],
            head: 0,
        }
    }

    /// At `position`, with every queued command `command` (a robot at `position` that was last
    /// commanded `command`).
    pub fn starting(command: &Joints, position: &Joints) -> Self {
        LagState {
            q: *position,
            ..Self::at(command)
        }
    }

    /// The modelled position now.
    pub fn position(&self) -> &Joints {
        &self.q
    }

    /// Takes the command of this cycle and steps the model by one cycle: the command `d`
    /// cycles old drives the lag with step `alpha` ([`LagModel::alpha`]). `d` is capped at
    /// [`MAX_LAG_DEAD_TIME`].
    pub fn advance(&mut self, u: &Joints, d: usize, alpha: f64) {
        let d = d.min(MAX_LAG_DEAD_TIME);
        self.head = (self.head + 1) % (MAX_LAG_DEAD_TIME + 1);
        self.queue[self.head] = *u;
        let delayed = self.queue[(self.head + MAX_LAG_DEAD_TIME + 1 - d) % (MAX_LAG_DEAD_TIME + 1)];
        for j in 0..DOF {
            self.q[j] += alpha * (delayed[j] - self.q[j]);
        }
    }
}

/// The loop models that fit a log nearly as well as the best: every dead time whose best lag
/// leaves a simulation error within [`LAG_SPREAD_TOLERANCE`] of the best one's, and the range
/// of those lags — how well the log pins the loop down (a smooth log trades dead time for lag).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagSpread {
    /// Fewest and most dead-time cycles.
    pub dead_time_cycles: (usize, usize),
    /// Shortest and longest lag, s.
    pub time_constant_s: (f64, f64),
}

/// Relative excess of the simulation error within which a loop model counts as fitting
/// ([`LagSpread`]): 10 %.
pub const LAG_SPREAD_TOLERANCE: f64 = 0.1;

/// Fits a [`LagModel`] to `log` (cycle `cycle_s`) by minimising the simulation error over dead
/// times `0..=max_dead_cycles` and lags up to 2 s.
pub fn fit_lag_model(log: &LoopLog<'_>, cycle_s: f64, max_dead_cycles: usize) -> Result<LagModel> {
    fit_lag_model_with_spread(log, cycle_s, max_dead_cycles).map(|(m, _)| m)
}

/// [`fit_lag_model`] and the spread of the models that fit nearly as well.
pub fn fit_lag_model_with_spread(
    log: &LoopLog<'_>,
    cycle_s: f64,
    max_dead_cycles: usize,
) -> Result<(LagModel, LagSpread)> {
    let n = log.q_command.len();
    if log.q_actual.len() != n || n < 10 {
        return Err(Error::InvalidValue {
            field: "log",
            value: n as f64,
            reason: "need ≥ 10 cycles with commanded and actual joints",
        });
    }
    if cycle_s.is_nan() || cycle_s <= 0.0 {
        return Err(Error::InvalidValue {
            field: "cycle_s",
            value: cycle_s,
            reason: "must be positive",
        });
    }
    let sim_error = |d: usize, tau: f64| -> f64 {
        let alpha = lag_alpha(tau, cycle_s);
        // Before the log, the robot rested at its first command.
        let mut m = LagState::starting(&log.q_command[0], &log.q_actual[0]);
        let mut e = 0.0;
        for k in 0..n - 1 {
            m.advance(&log.q_command[k], d, alpha);
            for j in 0..DOF {
                e += (m.q[j] - log.q_actual[k + 1][j]).powi(2);
            }
        }
        (e / ((n - 1) * DOF) as f64).sqrt()
    };
    let mut best = LagModel {
        dead_time_cycles: 0,
        time_constant_s: 0.0,
        rms_error_rad: f64::INFINITY,
    };
    let mut fits = [(0.0, f64::INFINITY); MAX_LAG_DEAD_TIME + 1];
    let top = max_dead_cycles.min(n / 2).min(MAX_LAG_DEAD_TIME);
    for d in 0..=top {
        let tau = crate::numeric::golden_min(|tau| sim_error(d, tau), 0.0, 2.0, 1e-5);
        let e = sim_error(d, tau);
        fits[d] = (tau, e);
        if e < best.rms_error_rad {
            best = LagModel {
                dead_time_cycles: d,
                time_constant_s: tau,
                rms_error_rad: e,
            };
        }
    }
    let bound = best.rms_error_rad * (1.0 + LAG_SPREAD_TOLERANCE);
    let mut spread = LagSpread {
        dead_time_cycles: (best.dead_time_cycles, best.dead_time_cycles),
        time_constant_s: (best.time_constant_s, best.time_constant_s),
    };
    for (d, &(tau, e)) in fits[..=top].iter().enumerate() {
        if e <= bound {
            let s = &mut spread;
            s.dead_time_cycles = (s.dead_time_cycles.0.min(d), s.dead_time_cycles.1.max(d));
            s.time_constant_s = (s.time_constant_s.0.min(tau), s.time_constant_s.1.max(tau));
        }
    }
    Ok((best, spread))
}
