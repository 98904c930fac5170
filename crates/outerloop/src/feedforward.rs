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

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints};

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

/// A logged run for identification: per cycle, commanded and actual joints and optionally the
/// contact torque (all equally long, consecutive cycles).
#[derive(Debug, Clone, Copy)]
pub struct LoopLog<'a> {
    /// Commanded joints `q_c(k)`, rad.
    pub q_command: &'a [Joints],
    /// Actual joints `q_a(k)`, rad.
    pub q_actual: &'a [Joints],
    /// Contact torque `τ(k)`, N·m (`None`: no force term is fitted).
    pub tau: Option<&'a [Joints]>,
}

/// Result of [`identify`].
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// Fitted gains.
    pub gains: FeedforwardGains,
    /// RMS residual per joint, rad.
    pub residual_rad: Joints,
    /// RMS of the regressand `q_c − q_a` per joint, rad (the error feedforward has to supply).
    pub target_rms_rad: Joints,
    /// Rows used.
    pub samples: usize,
}

impl Identification {
    /// RMS residual over all joints, rad.
    pub fn residual_total_rad(&self) -> f64 {
        (self.residual_rad.iter().map(|r| r * r).sum::<f64>() / DOF as f64).sqrt()
    }
}

/// Error fields naming a joint of the log.
const LOG_JOINT: [&str; DOF] = [
    "log, joint A1",
    "log, joint A2",
    "log, joint A3",
    "log, joint A4",
    "log, joint A5",
    "log, joint A6",
];

/// Fits the gains of eq. (15) with horizon `n_d` and ridge `ridge` (relative to the regressor
/// scale) from `log` by least squares (see the module docs).
pub fn identify(log: &LoopLog<'_>, n_d: usize, ridge: f64) -> Result<Identification> {
    fit_gains(log, n_d, ridge, None)
}

/// Fits the gains of eq. (15) with horizon `n_d` from `log` with instrumental variables: the
/// regressors `q_a(k+i) − q_a(k)` are instrumented by the same differences of the loop
/// `model` driven by the log's commands (cycle `cycle_s`), which carry no measurement noise,
/// so noise on `q_a` no longer biases the gains (see the module docs).
pub fn identify_instrumented(
    log: &LoopLog<'_>,
    n_d: usize,
    model: &LagModel,
    cycle_s: f64,
) -> Result<Identification> {
    let modelled = model_response(log, model, cycle_s)?;
    fit_gains(log, n_d, INSTRUMENTED_RIDGE, Some(&modelled))
}

/// Ridge of the instrumented fit's two stages (relative, as in [`identify`]): only what keeps
/// the nearly collinear differences of a smooth log solvable.
const INSTRUMENTED_RIDGE: f64 = 1e-12;

/// The positions `model` predicts for the log's commands, from the log's first actual
/// position (the noise-free instruments of [`identify_instrumented`]).
fn model_response(log: &LoopLog<'_>, model: &LagModel, cycle_s: f64) -> Result<Vec<Joints>> {
    if !(cycle_s > 0.0 && cycle_s.is_finite()) {
        return Err(Error::InvalidValue {
            field: "cycle_s",
            value: cycle_s,
            reason: "must be positive",
        });
    }
    let (Some(q0), Some(a0)) = (log.q_command.first(), log.q_actual.first()) else {
        return Err(Error::InvalidValue {
            field: "log",
            value: 0.0,
            reason: "q_command, q_actual and tau must have one row per cycle each",
        });
    };
    let alpha = model.alpha(cycle_s);
    let mut m = LagState::at(q0);
    m.q = *a0;
    let mut out = Vec::with_capacity(log.q_command.len());
    out.push(m.q);
    for qc in &log.q_command[..log.q_command.len() - 1] {
        m.advance(qc, model.dead_time_cycles, alpha);
        out.push(m.q);
    }
    Ok(out)
}

/// The regression of eq. (15) per joint: least squares, or with `instruments` (the modelled
/// positions, one row per cycle) two-stage least squares.
fn fit_gains(
    log: &LoopLog<'_>,
    n_d: usize,
    ridge: f64,
    instruments: Option<&[Joints]>,
) -> Result<Identification> {
    let n = log.q_command.len();
    if log.q_actual.len() != n
        || log.tau.is_some_and(|t| t.len() != n)
        || instruments.is_some_and(|z| z.len() != n)
    {
        return Err(Error::InvalidValue {
            field: "log",
            value: log.q_actual.len() as f64,
            reason: "q_command, q_actual and tau must have one row per cycle each",
        });
    }
    if n_d == 0 || n_d > MAX_HORIZON {
        return Err(Error::InvalidValue {
            field: "n_d",
            value: n_d as f64,
            reason: "horizon must be 1..=64",
        });
    }
    if !(ridge >= 0.0 && ridge.is_finite()) {
        return Err(Error::InvalidValue {
            field: "ridge",
            value: ridge,
            reason: "must be finite and ≥ 0",
        });
    }
    let with_tau = log.tau.is_some();
    let p = n_d + if with_tau { n_d + 1 } else { 0 };
    let rows = n.saturating_sub(n_d);
    if rows < 4 * p + 10 {
        return Err(Error::InvalidValue {
            field: "log",
            value: n as f64,
            reason: "too few cycles for this horizon (need ≥ 4 per parameter)",
        });
    }
    let mut gains = FeedforwardGains {
        k_q: vec![[0.0; DOF]; n_d],
        k_tau: if with_tau {
            vec![[0.0; DOF]; n_d + 1]
        } else {
            Vec::new()
        },
    };
    let (mut residual_rad, mut target_rms_rad) = ([0.0; DOF], [0.0; DOF]);
    let mut x = DMatrix::<f64>::zeros(rows, p);
    let mut z = instruments.map(|_| DMatrix::<f64>::zeros(rows, p));
    let mut y = DMatrix::<f64>::zeros(rows, 1);
    for j in 0..DOF {
        for k in 0..rows {
            let qa = log.q_actual[k][j];
            y[k] = log.q_command[k][j] - qa;
            for i in 1..=n_d {
                x[(k, i - 1)] = log.q_actual[k + i][j] - qa;
            }
            if let Some(tau) = log.tau {
                for i in 0..=n_d {
                    x[(k, n_d + i)] = tau[k + i][j];
                }
            }
        }
        // A regressor without excitation would be fitted to whatever the ridge leaves.
        if let Some(c) = (0..p).find(|&c| x.column(c).norm_squared() == 0.0) {
            return Err(Error::InvalidValue {
                field: LOG_JOINT[j],
                value: c as f64,
                reason: "the regressor of this index is identically zero: the joint (or its torque) was not excited",
            });
        }
        let singular = Error::InvalidValue {
            field: LOG_JOINT[j],
            value: f64::NAN,
            reason: "the regression for this joint is singular: the joint (or its torque) was not excited",
        };
        let theta = match (&mut z, instruments) {
            (Some(z), Some(m)) => {
                // Two stages: the regressors' part explained by the instruments, then the
                // regression on that part.
                z.copy_from(&x);
                for k in 0..rows {
                    for i in 1..=n_d {
                        z[(k, i - 1)] = m[k + i][j] - m[k][j];
                    }
                }
                let explained = &*z * ridge_solve(z, &x, ridge).ok_or(singular.clone())?;
                ridge_solve(&explained, &y, ridge).ok_or(singular)?
            }
            _ => ridge_solve(&x, &y, ridge).ok_or(singular)?,
        };
        for i in 0..n_d {
            gains.k_q[i][j] = theta[i];
        }
        if with_tau {
            for i in 0..=n_d {
                gains.k_tau[i][j] = theta[n_d + i];
            }
        }
        let r = &y - &x * &theta;
        residual_rad[j] = (r.norm_squared() / rows as f64).sqrt();
        target_rms_rad[j] = (y.norm_squared() / rows as f64).sqrt();
    }
    gains.validate()?;
    Ok(Identification {
        gains,
        residual_rad,
        target_rms_rad,
        samples: rows,
    })
}

/// How far above the scan's best residual a horizon's may lie to be recommended
/// ([`identify_best`]): 2 ×.
pub const HORIZON_TOLERANCE: f64 = 2.0;

impl FeedforwardGains {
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
}

/// Scans every horizon `1..=max_n_d` by least squares ([`identify`]) and recommends, among
/// those whose total residual is within [`HORIZON_TOLERANCE`] × the best, the one whose gains
/// amplify noise on the desired values least ([`FeedforwardGains::noise_gain`], worst joint;
/// the predicted desired values the controller is fed are never smooth), and fits its gains
/// with instrumental variables from the loop `model` ([`identify_instrumented`], cycle
/// `cycle_s`). Returns that fit and the least-squares residual per horizon; `progress` counts
/// the horizons scanned.
pub fn identify_best(
    log: &LoopLog<'_>,
    model: &LagModel,
    cycle_s: f64,
    max_n_d: usize,
    ridge: f64,
    progress: Option<&std::sync::atomic::AtomicU64>,
) -> Result<(Identification, Vec<(usize, f64)>)> {
    let mut scan = Vec::with_capacity(max_n_d);
    let mut noise = Vec::with_capacity(max_n_d);
    for n_d in 1..=max_n_d {
        let fit = identify(log, n_d, ridge)?;
        scan.push((n_d, fit.residual_total_rad()));
        noise.push(fit.gains.noise_gain().into_iter().fold(0.0, f64::max));
        if let Some(p) = progress {
            p.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }
    let best = scan.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
    let pick = (0..max_n_d)
        .filter(|&i| scan[i].1 <= HORIZON_TOLERANCE * best)
        .min_by(|&a, &b| noise[a].total_cmp(&noise[b]))
        .map_or(max_n_d, |i| i + 1);
    Ok((identify_instrumented(log, pick, model, cycle_s)?, scan))
}

/// Ridge least squares `min |X·θ − y|² + λ·s·|θ|²` (`s` the mean squared column norm of
/// `X`) for every column of `y`, solved by SVD of the augmented system for accuracy on the
/// nearly collinear regressors that smooth trajectories give.
fn ridge_solve(x: &DMatrix<f64>, y: &DMatrix<f64>, ridge: f64) -> Option<DMatrix<f64>> {
    let (rows, p) = x.shape();
    let scale = x.norm_squared() / p as f64;
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(rows + p, p);
    a.rows_mut(0, rows).copy_from(x);
    let mut b = DMatrix::<f64>::zeros(rows + p, y.ncols());
    b.rows_mut(0, rows).copy_from(y);
    let l = (ridge * scale).sqrt();
    for i in 0..p {
        a[(rows + i, i)] = l;
    }
    let svd = a.svd(true, true);
    // A column without excitation: singular value negligible against the largest.
    let (smax, smin) = svd
        .singular_values
        .iter()
        .fold((0.0f64, f64::INFINITY), |(hi, lo), &v| {
            (hi.max(v), lo.min(v))
        });
    if smin <= 1e-12 * smax {
        return None;
    }
    svd.solve(&b, 0.0).ok()
}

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
        let mut m = LagState::at(&log.q_command[0]);
        m.q = log.q_actual[0];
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

/// Limits the excitation must respect, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationLimits {
    /// Lower joint limits, rad.
    pub min: Joints,
    /// Upper joint limits, rad.
    pub max: Joints,
    /// Speed limits, rad/s.
    pub max_speed: Joints,
    /// Acceleration limits, rad/s².
    pub max_accel: Joints,
}

/// A persistently exciting joint trajectory for identification: per joint a multisine of
/// `harmonics` frequencies (Schroeder phases for a low crest factor; interleaved so that no two
/// joints share a frequency), over a fundamental period `duration − 2·ramp`, faded in and out
/// with raised-cosine ramps so that it starts and ends at rest at `q0`. Amplitudes are scaled so
/// that position, speed and acceleration stay within `fraction` of the limits (checked on a
/// fine grid).
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    q0: Joints,
    /// Per joint: (amplitude rad, angular frequency rad/s, phase rad).
    terms: Vec<[(f64, f64, f64); DOF]>,
    duration_s: f64,
    ramp_s: f64,
}

/// The excitation planned ahead of its start pose ([`Excitation::plan`]).
#[derive(Debug, Clone)]
pub struct ExcitationPlan {
    shape: Excitation,
    peaks: (Joints, Joints, Joints),
}

impl ExcitationPlan {
    /// The excitation around `q0` within `limits`, using `fraction` of the tightest room,
    /// speed and acceleration per joint. Cheap (no grid). The same motion as
    /// [`Excitation::new`] up to rounding (its peaks are taken around 0, not `q0`).
    pub fn around(
        &self,
        q0: &Joints,
        limits: &ExcitationLimits,
        fraction: f64,
    ) -> Result<Excitation> {
        check_fraction(fraction)?;
        check_inside(q0, limits)?;
        let mut ex = self.shape.clone();
        ex.q0 = *q0;
        ex.scale(limits, self.peaks, fraction);
        Ok(ex)
    }
}

fn check_fraction(fraction: f64) -> Result<()> {
    if fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(Error::InvalidValue {
            field: "excitation",
            value: fraction,
            reason: "fraction in (0, 1], at least one harmonic, positive f_max",
        })
    }
}

fn check_inside(q0: &Joints, limits: &ExcitationLimits) -> Result<()> {
    for j in 0..DOF {
        if !(limits.min[j] < q0[j] && q0[j] < limits.max[j]) {
            return Err(Error::JointLimit {
                joint: j + 1,
                value: q0[j],
                limit: if q0[j] <= limits.min[j] {
                    limits.min[j]
                } else {
                    limits.max[j]
                },
            });
        }
    }
    Ok(())
}

impl Excitation {
    /// Builds an excitation around `q0` (see the type docs); `f_max_hz` is the highest frequency.
    pub fn new(
        q0: &Joints,
        limits: &ExcitationLimits,
        duration_s: f64,
        harmonics: usize,
        f_max_hz: f64,
        fraction: f64,
    ) -> Result<Self> {
        check_fraction(fraction)?;
        let mut ex = Self::unscaled(q0, duration_s, harmonics, f_max_hz)?;
        check_inside(q0, limits)?;
        let peaks = ex.peaks();
        ex.scale(limits, peaks, fraction);
        Ok(ex)
    }

    /// The excitation's shape planned ahead of its start pose (the multisine and its peaks,
    /// the slow part: a 1 ms grid over the whole motion), to be placed around the start pose
    /// by [`ExcitationPlan::around`] within a cycle.
    pub fn plan(duration_s: f64, harmonics: usize, f_max_hz: f64) -> Result<ExcitationPlan> {
        let shape = Self::unscaled(&[0.0; DOF], duration_s, harmonics, f_max_hz)?;
        let peaks = shape.peaks();
        Ok(ExcitationPlan { shape, peaks })
    }

    /// The multisine of unit amplitudes around `q0`.
    fn unscaled(q0: &Joints, duration_s: f64, harmonics: usize, f_max_hz: f64) -> Result<Self> {
        let ramp_s = (0.1 * duration_s).min(2.0);
        if !(duration_s.is_finite() && duration_s > 1.0) {
            return Err(Error::InvalidValue {
                field: "duration_s",
                value: duration_s,
                reason: "excitation needs more than 1 s",
            });
        }
        if harmonics == 0 || f_max_hz.is_nan() || f_max_hz <= 0.0 {
            return Err(Error::InvalidValue {
                field: "excitation",
                value: f_max_hz,
                reason: "fraction in (0, 1], at least one harmonic, positive f_max",
            });
        }
        let period = duration_s - 2.0 * ramp_s;
        let w0 = 2.0 * std::f64::consts::PI / period;
        // Harmonic numbers: joint j gets j+1, j+1+6, ... capped so the highest is f_max.
        let top = ((f_max_hz * 2.0 * std::f64::consts::PI / w0).floor() as usize).max(DOF);
        let m = harmonics.min(top / DOF).max(1);
        let mut terms = vec![[(0.0, 0.0, 0.0); DOF]; m];
        for (i, t) in terms.iter_mut().enumerate() {
            for j in 0..DOF {
                let h = (1 + j + i * DOF) as f64;
                let phase = -std::f64::consts::PI * (i * (i + 1)) as f64 / m as f64;
                t[j] = (1.0, h * w0, phase);
            }
        }
        Ok(Excitation {
            q0: *q0,
            terms,
            duration_s,
            ramp_s,
        })
    }

    /// Scales each joint to the tightest of its limits (`peaks`: [`Excitation::peaks`] of the
    /// unscaled motion), times `fraction`.
    fn scale(&mut self, limits: &ExcitationLimits, peaks: (Joints, Joints, Joints), fraction: f64) {
        let (peak_q, peak_v, peak_a) = peaks;
        let q0 = self.q0;
        for j in 0..DOF {
            let room = (limits.max[j] - q0[j]).min(q0[j] - limits.min[j]);
            let s = [
                room / peak_q[j],
                limits.max_speed[j] / peak_v[j],
                limits.max_accel[j] / peak_a[j],
            ]
            .into_iter()
            .fold(f64::INFINITY, f64::min)
                * fraction;
            for t in self.terms.iter_mut() {
                t[j].0 *= s;
            }
        }
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Joint positions at `t_s` (q0 outside `[0, duration]`).
    pub fn at(&self, t_s: f64) -> Joints {
        self.eval(t_s).0
    }

    /// Largest |q − q0|, |q̇| and |q̈| per joint over a 1 ms grid.
    pub fn peaks(&self) -> (Joints, Joints, Joints) {
        let (mut pq, mut pv, mut pa) = ([0.0f64; DOF], [0.0f64; DOF], [0.0f64; DOF]);
        let steps = (self.duration_s * 1000.0).ceil() as usize;
        for s in 0..=steps {
            let (q, v, a) = self.eval(s as f64 * 1e-3);
            for j in 0..DOF {
                pq[j] = pq[j].max((q[j] - self.q0[j]).abs());
                pv[j] = pv[j].max(v[j].abs());
                pa[j] = pa[j].max(a[j].abs());
            }
        }
        (pq, pv, pa)
    }

    /// Position, velocity and acceleration at `t_s`.
    fn eval(&self, t_s: f64) -> (Joints, Joints, Joints) {
        let (mut q, mut v, mut a) = (self.q0, [0.0; DOF], [0.0; DOF]);
        if !(t_s > 0.0 && t_s < self.duration_s) {
            return (q, v, a);
        }
        // Window w(t): raised cosine up over the first ramp, down over the last.
        let r = self.ramp_s;
        let pi = std::f64::consts::PI;
        let (w, dw, ddw) = if t_s < r {
            let x = pi * t_s / r;
            (
                0.5 - 0.5 * x.cos(),
                0.5 * pi / r * x.sin(),
                0.5 * (pi / r).powi(2) * x.cos(),
            )
        } else if t_s > self.duration_s - r {
            let x = pi * (self.duration_s - t_s) / r;
            (
                0.5 - 0.5 * x.cos(),
                -0.5 * pi / r * x.sin(),
                0.5 * (pi / r).powi(2) * x.cos(),
            )
        } else {
            (1.0, 0.0, 0.0)
        };
        let t = t_s - r;
        for term in &self.terms {
            for j in 0..DOF {
                let (amp, om, ph) = term[j];
                let (s, c) = (om * t + ph).sin_cos();
                let (f, df, ddf) = (amp * s, amp * om * c, -amp * om * om * s);
                q[j] += w * f;
                v[j] += dw * f + w * df;
                a[j] += ddw * f + 2.0 * dw * df + w * ddf;
            }
        }
        (q, v, a)
    }
}

#[cfg(test)]
mod tests;
