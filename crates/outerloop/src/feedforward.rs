//! The inner loop's adaptive feedforward controller (eq. 15) and its identification from a
//! logged run.
//!
//! # Controller
//!
//! Per joint (diagonal gains), from the desired joints of the current and next `n_d` cycles and
//! the contact-torque part of the desired joint torque:
//!
//! ```text
//! q_c(k) = q_d(k) + Σ_{i=1..n_d} K_qi·(q_d(k+i) − q_d(k)) + Σ_{i=0..n_d} K_τi·τ_d(k+i)
//! ```
//!
//! The position part is eq. (15) as printed (its `i = 0` term is zero). The torque part differs:
//! the paper writes it as differences `τ_d(k+i) − τ_d(k)` like the position part, which leaves
//! a *constant* contact torque without effect, yet the static deflection `q_a − q_loop = C·τ`
//! under a steady contact force is exactly what it must compensate. We therefore use the
//! torques themselves; the `i = 0` gain plays the role of the (negative) joint compliance.
//!
//! # Identification
//!
//! The controller must invert the robot's closed position loop: if the commands `q_c` of a
//! logged run had been computed from the *actual* trajectory `q_a` as desired values, the robot
//! would have executed them exactly. So for every joint the gains solve the linear regression
//!
//! ```text
//! q_c(k) − q_a(k) = Σ_{i=1..n_d} K_qi·(q_a(k+i) − q_a(k)) + Σ_{i=0..n_d} K_τi·τ(k+i) + r(k)
//! ```
//!
//! over every `k` with `k + n_d` inside the log, `τ` being the measured (or simulated) contact
//! torque. [`identify`] solves it by (ridge-regularised) least squares. That is biased as soon
//! as `q_a` carries measurement noise (errors in variables: the noise of `q_a(k)` sits on both
//! sides, and the regression learns to undo it rather than the loop), and the bias grows with
//! the horizon: with encoder-level noise of 1e-6 rad the least-squares gains track an unseen
//! path 5–50 × worse than noise-free ones, and the residual keeps falling with every added
//! horizon (a rule "smallest within 5 % of the best" then lands anywhere on a flat tail: the
//! 2, 8, 10 and 12 of four identical physics-engine runs of issue 27). [`identify_instrumented`] therefore solves it by two-stage least squares
//! with instruments that carry no noise: the same differences of the identified dead-time +
//! lag model driven by the log's *commands* (which are known exactly). The instruments need
//! not be the true loop, only correlated with it and not with the noise, so the estimate is
//! consistent for the true loop.
//!
//! [`identify_best`] scans `n_d` by least squares (cheap and smooth in `n_d`); among the
//! horizons whose residual is within [`HORIZON_TOLERANCE`] (2 ×) of the best it recommends the
//! one whose gains amplify noise on the desired values least (the controller is fed
//! *predicted* desired values, never smooth: on the Fig. 5 cell the smallest such horizon, 4,
//! made the adaptive law 40 % worse than the 8 this picks), so on a flat tail the choice
//! follows neither the noise nor the last digits; then it fits that horizon instrumented. The
//! residual `r` reported is the instrumented gains' on the log itself, so with noisy logs it
//! contains the noise as the gains amplify it; the controller acts on desired values, which
//! have none. Measured on independent plants (two lags, second-order servos; 2, 4, 12 ms;
//! noise 1e-6…1e-4 rad; four seeds each; `tests::identification_*`): the recommended `n_d`
//! within one across seeds and the feedforward's tracking of an unseen path below half the
//! noise level, 4–200 × better than least-squares gains of the same horizon at 1e-5 rad.
//!
//! The observer of Sect. III-B uses a dead-time + first-order-lag model of the same loop,
//! fitted to the same log by [`fit_lag_model`] (simulation-error minimisation).

use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints};

mod excitation;
mod identify;
mod lag;

pub use excitation::{Excitation, ExcitationLimits, ExcitationPlan};
pub use identify::{
    HORIZON_TOLERANCE, Identification, LoopLog, identify, identify_best, identify_instrumented,
};
pub use lag::{
    LAG_SPREAD_TOLERANCE, LagModel, LagSpread, LagState, MAX_LAG_DEAD_TIME, fit_lag_model,
    fit_lag_model_with_spread, lag_alpha,
};

/// Longest horizon `n_d` supported.
pub const MAX_HORIZON: usize = 64;

/// Computes the commanded joints from future desired joints (the inner loop's feedforward).
pub trait Feedforward: Send {
    /// Resets to rest at `q0`.
    fn reset(&mut self, q0: &Joints);
    /// Horizon `n_d`: the controller reads `q_d(k..=k+n_d)`.
    fn horizon(&self) -> usize;
    /// `q_c(k)` from `q_desired = q_d(k..=k+n_d)` and `tau_desired = τ_d(k..=k+n_d)` (empty:
    /// no contact torque).
    fn command(&mut self, q_desired: &[Joints], tau_desired: &[Joints], out: &mut Joints);
}

/// Gains of eq. (15), diagonal per joint.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FeedforwardGains {
    /// `K_qi` for `i = 1..=n_d` (`k_q[i − 1]`), per joint.
    pub k_q: Vec<Joints>,
    /// `K_τi` for `i = 0..=n_d` (`k_tau[i]`), per joint, rad/(N·m); empty: no force term.
    pub k_tau: Vec<Joints>,
}

impl FeedforwardGains {
    /// Horizon `n_d`.
    pub fn n_d(&self) -> usize {
        self.k_q.len()
    }

    /// How much eq. (15) amplifies white noise on the desired joints, per joint (the RMS gain
    /// `√((1 − ΣK_qi)² + ΣK_qi²)`): a short horizon inverts the loop with large alternating
    /// gains, a longer one spreads them.
    pub fn noise_gain(&self) -> Joints {
        std::array::from_fn(|j| {
            let sum: f64 = self.k_q.iter().map(|k| k[j]).sum();
            let squares: f64 = self.k_q.iter().map(|k| k[j] * k[j]).sum();
            ((1.0 - sum).powi(2) + squares).sqrt()
        })
    }

    /// Checks lengths and finiteness.
    pub fn validate(&self) -> Result<()> {
        let n = self.n_d();
        if n > MAX_HORIZON {
            return Err(Error::InvalidValue {
                field: "k_q",
                value: n as f64,
                reason: "horizon n_d exceeds 64",
            });
        }
        if !(self.k_tau.is_empty() || self.k_tau.len() == n + 1) {
            return Err(Error::InvalidValue {
                field: "k_tau",
                value: self.k_tau.len() as f64,
                reason: "needs n_d + 1 rows (one per i = 0..=n_d) or none",
            });
        }
        for (field, rows) in [("k_q", &self.k_q), ("k_tau", &self.k_tau)] {
            if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
                return Err(Error::InvalidValue {
                    field,
                    value: *v,
                    reason: "gains must be finite",
                });
            }
        }
        Ok(())
    }
}

/// The controller of eq. (15) with fixed (identified) gains.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFeedforward {
    gains: FeedforwardGains,
}

impl JointFeedforward {
    /// A controller with `gains` (validated).
    pub fn new(gains: FeedforwardGains) -> Result<Self> {
        gains.validate()?;
        Ok(JointFeedforward { gains })
    }

    /// The gains.
    pub fn gains(&self) -> &FeedforwardGains {
        &self.gains
    }
}

impl Feedforward for JointFeedforward {
    fn reset(&mut self, _q0: &Joints) {}

    fn horizon(&self) -> usize {
        self.gains.n_d()
    }

    fn command(&mut self, q_desired: &[Joints], tau_desired: &[Joints], out: &mut Joints) {
        let q0 = q_desired[0];
        *out = q0;
        // Shorter inputs than the horizon hold the last desired value.
        let last = q_desired.len() - 1;
        for (i, k) in self.gains.k_q.iter().enumerate() {
            let q = &q_desired[(i + 1).min(last)];
            for j in 0..DOF {
                out[j] += k[j] * (q[j] - q0[j]);
            }
        }
        if !tau_desired.is_empty() {
            let last = tau_desired.len() - 1;
            for (i, k) in self.gains.k_tau.iter().enumerate() {
                let t = &tau_desired[i.min(last)];
                for j in 0..DOF {
                    out[j] += k[j] * t[j];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
