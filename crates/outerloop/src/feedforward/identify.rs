//! Identification of eq. (15)'s gains from a logged run: the regression, its instrumented
//! form and the choice of the horizon (see the parent module's docs).

use nalgebra::DMatrix;

use super::{FeedforwardGains, LagModel, LagState, MAX_HORIZON};
use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints};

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
    let mut m = LagState::starting(q0, a0);
    let mut out = Vec::with_capacity(log.q_command.len());
    out.push(*m.position());
    for qc in &log.q_command[..log.q_command.len() - 1] {
        m.advance(qc, model.dead_time_cycles, alpha);
        out.push(*m.position());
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
/// ([`identify_best`]): 2 ×. Chosen among 1.2, 1.5 and 2 on the Fig. 5 and look-ahead cells
/// (look-ahead law 0.131 / 0.078 / 0.069 mm, adaptive + ff 0.302 / 0.306 / 0.305 mm, an unseen
/// sensorless fast path 1.7e-5 / 6.9e-5 / 6.7e-5 rad) and checked on look-ahead instances not
/// used for the choice (seed 7: 0.164 / 0.099 / 0.085 mm).
pub const HORIZON_TOLERANCE: f64 = 2.0;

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
