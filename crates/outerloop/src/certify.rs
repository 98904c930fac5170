//! Certification of a sensed loop *as built*: the linear, periodically time-varying model of one
//! sensed component with everything the law does to it, and its spectral radius.
//!
//! [`crate::stability`] analyses a textbook loop (one sample per cycle, hold, no feedforward) by
//! its characteristic polynomial. A law as it runs differs in every block, and each block moves
//! the stability limit: the sensor samples on its own period with its own delay, the predictor
//! (hold or the fitted coefficients of eq. 19, on a grid resampled from the observations) feeds
//! the horizon, the feedforward of eq. 15 advances the command, and the pose source may be the
//! measured pose, a command or desired value `k_Δ` cycles back (eq. 16) or an observer. This
//! module models each of them exactly as the law and the simulator compute them, for the
//! unsaturated, small-signal loop (the object at rest, the reference at rest; both enter the
//! loop only as inputs and do not change its stability):
//!
//! ```text
//! plant       per sub-step h = T/S:  f ← f + α_f·(u − f),  q ← q + α_p·(f − q),  u = x_c(k − d)
//! sensor      capture n at t_n = φ + n·P: y_n = q(t_n) (linear between sub-steps),
//!             delivered at the first cycle with t_k ≥ t_n + D, stamped t_n + e
//! eq. 13/18   o_n = X(t_n + e + Δt̂) − κ̂·g·y_n          g: the sensor's true gain
//! pose source X: x_a(t_k) measured | x_a(t_k) of the newest cycle (stamp ignored) |
//!             x_c(k − k_Δ) (eq. 16) | x_d(k − k_Δ) | observer x̂(k+1) = x̂ + α_o·(x_c(k − d_o) − x̂)
//! predictor   hold: x̂_o(k+i) = o_newest;  eq. 19: grid g_j = o(t_k − (L + j)·T) from the
//!             observations (linear between them, extrapolated past the newest),
//!             x̂_o(k+i) = g_0 + Σ_j K_ij·(g_0 − g_j+1)
//! eq. 21      x_d(k+i) = (1 − w)·x̂_o(k+i)              w = E_d / (E_d + 1/C), 0 without impedance
//! eq. 15      x_c(k) = x_d(k) + Σ_i K_qi·(x_d(k+i) − x_d(k))
//! eq. 1       per delivered sample: c ← c − κ̂·g·[K_p·y_n + K_d·(y_n − y_n−1)],  x_c = c
//! ```
//!
//! The cycle `T` and the sensor period `P` repeat together every `N = lcm(T, P)/T` cycles; the
//! state (plant, command and pose histories, pending captures, observations) after `N` cycles is
//! a linear map `M` of the state before. The loop is stable iff every eigenvalue of `M` lies
//! inside the unit circle; the per-cycle spectral radius is `ρ(M)^(1/N)` and is comparable with
//! the growth per cycle of a disturbance in a simulation. [`certify`] also finds the range of
//! the gain estimate κ̂ that stays stable and the extra, *unknown* sensing delay (the true capture
//! earlier than its stamp says) the loop tolerates.
//!
//! Not modelled (reported by callers as not certifiable): jitter and lost samples (the nominal
//! timing is analysed), saturation, the motion models and look-ahead (nonlinear or
//! data-dependent), fusion and switching. A predictor that switches among linear candidates is
//! certified by [`certify_switched`] (small gain under arbitrary switching, module `switched`).

mod engine;
mod switched;
use engine::{Engine, matrix_radius};
pub use switched::{SwitchedCertificate, certify_switched, command_gain};

use crate::error::{Error, Result};
use crate::feedforward::lag_alpha as alpha;
use crate::laws::PoseSource;
use crate::stability::PlantModel;

/// Longest common period of cycle and sensor analysed, cycles.
pub const MAX_PERIOD_CYCLES: usize = 2_000;
/// Largest state analysed (pose and observation histories included).
pub const MAX_STATE: usize = 600;
/// The unknown extra delay searched up to, ms.
pub const DELAY_SEARCH_MS: f64 = 500.0;

/// When the sensor samples and how its data reach the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorTiming {
    /// Sampling period `P`, ns.
    pub period_ns: i64,
    /// First capture `φ`, ns.
    pub phase_ns: i64,
    /// Delay from capture to arrival `D`, ns.
    pub delay_ns: i64,
    /// Error of the capture stamp (stamped − true), ns.
    pub stamp_error_ns: i64,
    /// True gain `g` of the measurement (1: calibrated).
    pub gain: f64,
}

/// The predictor of the desired-pose law, as a linear map of the observations.
#[derive(Debug, Clone, PartialEq)]
pub enum PredictorModel {
    /// Order zero: the newest observation.
    Hold,
    /// Eq. 19 on the grid at latency `L`: `k[i][j]`, horizon `i = 0..`, past value `j = 0..n_p`
    /// (linear extrapolation is `n_p = 1`, `k[i][0] = L + i`).
    Extrapolate {
        /// Grid latency `L`, cycles.
        latency_cycles: usize,
        /// Coefficients per horizon.
        k: Vec<Vec<f64>>,
    },
}

/// The law in the loop, for one sensed component.
#[derive(Debug, Clone, PartialEq)]
pub enum LawModel {
    /// Eq. 1, applied once per delivered sample (or, `per_cycle`, every cycle with the newest
    /// sample).
    Pd {
        /// Estimated gain κ̂.
        kappa: f64,
        /// Proportional gain.
        kp: f64,
        /// Derivative gain.
        kd: f64,
        /// The update every cycle instead of once per sample.
        per_cycle: bool,
    },
    /// Eqs. 6, 13, 15–19, 21.
    Desired(DesiredModel),
}

/// The desired-pose law's blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct DesiredModel {
    /// Estimated gain κ̂.
    pub kappa: f64,
    /// Assumed sensing instant relative to the stamp `Δt̂`, ns.
    pub time_offset_ns: i64,
    /// Pose source.
    pub source: PoseSource,
    /// Predictor.
    pub predictor: PredictorModel,
    /// Horizons computed each cycle, `n_d`.
    pub n_d: usize,
    /// Feedforward `K_qi`, `i = 1..` (empty: none, `x_c = x_d(k)`).
    pub k_q: Vec<f64>,
    /// Eq. 21 weight of the reference `w` (0: none).
    pub impedance_weight: f64,
}

impl DesiredModel {
    /// The command of one cycle from the predicted object over the horizon,
    /// `predicted[0..=n_d]` (scaled in place by eq. 21's `1 − w`): `(x_c, x_d(k))` of eq. 15.
    pub fn command(&self, predicted: &mut [f64]) -> (f64, f64) {
        for v in predicted.iter_mut() {
            *v *= 1.0 - self.impedance_weight;
        }
        let x0 = predicted[0];
        let last = predicted.len() - 1;
        let mut xc = x0;
        for (i, kq) in self.k_q.iter().enumerate() {
            xc += kq * (predicted[(i + 1).min(last)] - x0);
        }
        (xc, x0)
    }

    /// How much one command weighs the predicted values of the horizon, summed over them:
    /// `(1 − w)·Σ_i |c_i|` with eq. 15's `x_c = Σ_i c_i·x̂_o(k+i)` (`c_0 = 1 − Σ K_qi`,
    /// [`DesiredModel::command`]'s arithmetic). A predictor that weighs the observations by at
    /// most `b` per predicted value gives commands that weigh them by at most `b` times this.
    pub fn horizon_weight(&self) -> f64 {
        (1.0 - self.impedance_weight).abs()
            * horizon_coefficients(&self.k_q, self.n_d)
                .iter()
                .map(|v| v.abs())
                .sum::<f64>()
    }
}

/// Eq. 15 as weights of the horizon: `x_c = Σ_i c_i·x_d(k+i)` for `i = 0..=n_d` with
/// `c_0 = 1 − Σ K_qi` and `c_i = K_qi` (gains past the horizon on its last instant, as
/// [`DesiredModel::command`] and [`crate::feedforward::JointFeedforward`] read them); the
/// weights sum to 1. `k_q` one joint's gains `K_q1, K_q2, …` (empty: `c = (1, 0, …)`).
pub fn horizon_coefficients(k_q: &[f64], n_d: usize) -> Vec<f64> {
    let mut c = vec![0.0; n_d + 1];
    c[0] = 1.0;
    for (i, kq) in k_q.iter().enumerate() {
        c[0] -= kq;
        c[(i + 1).min(n_d)] += kq;
    }
    c
}

/// The loop cut at the command (see [`switched`]): the command of the cycle, and the
/// observations formed, `(capture number, value)`.
struct Open {
    command: f64,
    observations: Vec<(i64, f64)>,
}

impl LawModel {
    /// The estimated gain κ̂.
    pub fn kappa(&self) -> f64 {
        match self {
            LawModel::Pd { kappa, .. } => *kappa,
            LawModel::Desired(d) => d.kappa,
        }
    }

    fn with_kappa(&self, kappa: f64) -> LawModel {
        let mut l = self.clone();
        match &mut l {
            LawModel::Pd { kappa: k, .. } => *k = kappa,
            LawModel::Desired(d) => d.kappa = kappa,
        }
        l
    }
}

/// A loop to analyse.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopModel {
    /// The robot's position loop (its `substeps` are the sub-steps of the lag recursion).
    pub plant: PlantModel,
    /// The sensor.
    pub sensor: SensorTiming,
    /// The law.
    pub law: LawModel,
}

/// Result of [`certify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Certificate {
    /// Per-cycle spectral radius of the loop as configured.
    pub spectral_radius: f64,
    /// `spectral_radius < 1`.
    pub stable: bool,
    /// Smallest κ̂ of the stable range around the configured one (`None`: κ̂ itself unstable).
    pub kappa_min: Option<f64>,
    /// Largest κ̂ of that range.
    pub kappa_max: Option<f64>,
    /// Largest extra unknown sensing delay that stays stable, ms (capped at
    /// [`DELAY_SEARCH_MS`]; `None`: unstable without one).
    pub delay_margin_ms: Option<f64>,
}

fn invalid(field: &'static str, value: f64, reason: &'static str) -> Error {
    Error::InvalidValue {
        field,
        value,
        reason,
    }
}

/// Per-cycle spectral radius of the loop.
pub fn spectral_radius(model: &LoopModel) -> Result<f64> {
    let e = Engine::new(model)?;
    let rho = matrix_radius(e.monodromy());
    Ok(rho.powf(1.0 / e.n_cycles as f64))
}

fn stable_at(model: &LoopModel, kappa: f64) -> Result<bool> {
    let m = LoopModel {
        law: model.law.with_kappa(kappa),
        ..model.clone()
    };
    Ok(spectral_radius(&m)? < 1.0)
}

/// Bisects the boundary between `good` (stable) and `bad` (unstable) to 0.1 % relative; the
/// stable end is returned (one boundary between them assumed).
pub fn bisect<E>(
    mut good: f64,
    mut bad: f64,
    mut stable: impl FnMut(f64) -> std::result::Result<bool, E>,
) -> std::result::Result<f64, E> {
    while (bad - good).abs() > 1e-3 * good.abs().max(bad.abs()).max(1e-9) {
        let mid = 0.5 * (good + bad);
        if stable(mid)? {
            good = mid;
        } else {
            bad = mid;
        }
    }
    Ok(good)
}

/// The model with an extra unknown sensing delay: the true capture `extra_ns` earlier than the
/// stamp says, arrival unchanged.
pub fn with_unknown_delay(model: &LoopModel, extra_ns: i64) -> LoopModel {
    let mut m = model.clone();
    m.sensor.phase_ns -= extra_ns;
    m.sensor.delay_ns += extra_ns;
    m.sensor.stamp_error_ns += extra_ns;
    m
}

/// Spectral radius, stability, the stable κ̂ range around the configured κ̂ and the delay margin.
pub fn certify(model: &LoopModel) -> Result<Certificate> {
    let rho = spectral_radius(model)?;
    let stable = rho < 1.0;
    if !stable {
        return Ok(Certificate {
            spectral_radius: rho,
            stable,
            kappa_min: None,
            kappa_max: None,
            delay_margin_ms: None,
        });
    }
    let kappa = model.law.kappa();
    // κ̂ range: step geometrically out from κ̂, then bisect the first change.
    let mut lo = kappa;
    let kappa_min = loop {
        let next = lo / 1.25;
        if next < 1e-3 * kappa {
            break 0.0;
        }
        if !stable_at(model, next)? {
            break bisect(lo, next, |k| stable_at(model, k))?;
        }
        lo = next;
    };
    let mut hi = kappa;
    let kappa_max = loop {
        let next = hi * 1.25;
        if next > 1e3 * kappa {
            break f64::INFINITY;
        }
        if !stable_at(model, next)? {
            break bisect(hi, next, |k| stable_at(model, k))?;
        }
        hi = next;
    };
    // Unknown delay: 0.5 ms, growing by half, up to the search limit.
    let stable_with = |ms: f64| -> Result<bool> {
        Ok(spectral_radius(&with_unknown_delay(model, (ms * 1e6).round() as i64))? < 1.0)
    };
    let (mut good, mut step) = (0.0f64, 0.5f64);
    let margin = loop {
        let next = (good + step).min(DELAY_SEARCH_MS);
        if !stable_with(next)? {
            break bisect(good, next, stable_with)?;
        }
        if next >= DELAY_SEARCH_MS {
            break DELAY_SEARCH_MS;
        }
        good = next;
        step *= 1.5;
    };
    Ok(Certificate {
        spectral_radius: rho,
        stable,
        kappa_min: Some(kappa_min),
        kappa_max: Some(kappa_max),
        delay_margin_ms: Some(margin),
    })
}

#[cfg(test)]
mod tests;
