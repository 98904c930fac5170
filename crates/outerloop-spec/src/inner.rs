//! The inner loop's parameter file (`outerloop identify` writes it, laws load it): the
//! feedforward gains of eq. (15) and the observer's loop model, fitted from a log.

use std::path::Path;
use std::sync::atomic::AtomicU64;

use outerloop::feedforward::{
    FeedforwardGains, Identification, JointFeedforward, LagModel, LoopLog,
    fit_lag_model_with_spread, identify_best,
};
use outerloop::kinematics::Joints;
use serde::{Deserialize, Serialize};

/// The parameter file of the inner loop (`outerloop identify --out params.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InnerLoopParams {
    /// Interface cycle the parameters belong to, ms.
    pub cycle_ms: f64,
    /// Recommended horizon `n_d` (length of `k_q`).
    pub n_d: usize,
    /// `K_qi`, i = 1..=n_d, one row of six joints each.
    #[serde(deserialize_with = "crate::exact::rows")]
    pub k_q: Vec<Joints>,
    /// `K_τi`, i = 0..=n_d, rad/(N·m); empty without a force term.
    #[serde(default, deserialize_with = "crate::exact::rows")]
    pub k_tau: Vec<Joints>,
    /// Observer model of the same loop (Sect. III-B).
    pub observer: ObserverParams,
    /// Fit statistics.
    pub fit: FitStats,
    /// Where the parameters came from (absent in files of older versions).
    #[serde(default)]
    pub provenance: Option<crate::artifact::Provenance>,
}

impl ObserverParams {
    /// The loop model (in SI units).
    pub fn model(&self) -> LagModel {
        LagModel {
            dead_time_cycles: self.dead_time_cycles,
            time_constant_s: self.time_constant_ms * 1e-3,
            rms_error_rad: self.rms_error_rad,
        }
    }
}

/// Observer model in the parameter file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverParams {
    /// Dead time, cycles.
    pub dead_time_cycles: usize,
    /// Lag, ms.
    pub time_constant_ms: f64,
    /// RMS simulation error on the log, rad.
    pub rms_error_rad: f64,
    /// The loop models that fit the log nearly as well (within 10 % of the error): how well
    /// the log pins the loop down (absent in files of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spread: Option<ObserverSpread>,
}

/// The spread of the observer model in the parameter file (see
/// `outerloop::feedforward::LagSpread`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverSpread {
    /// Fewest and most dead-time cycles.
    pub dead_time_cycles: [usize; 2],
    /// Shortest and longest lag, ms.
    #[serde(deserialize_with = "crate::exact::array")]
    pub time_constant_ms: [f64; 2],
}

/// Fit statistics in the parameter file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitStats {
    /// Regression rows.
    pub samples: usize,
    /// RMS residual per joint, rad.
    #[serde(deserialize_with = "crate::exact::array")]
    pub residual_rad: Joints,
    /// RMS of `q_c − q_a` per joint, rad (what the feedforward supplies).
    #[serde(deserialize_with = "crate::exact::array")]
    pub target_rms_rad: Joints,
    /// `(n_d, total RMS residual rad)` for every horizon scanned.
    pub scan: Vec<(usize, f64)>,
}

impl InnerLoopParams {
    /// Each joint's gains `K_q1, K_q2, …` (one column of `k_q` per joint).
    pub fn joint_k_q(&self) -> Vec<Vec<f64>> {
        (0..outerloop::kinematics::DOF)
            .map(|j| self.k_q.iter().map(|row| row[j]).collect())
            .collect()
    }

    /// Fits everything from a log at cycle `cycle_s`.
    pub fn fit(
        log: &LoopLog<'_>,
        cycle_s: f64,
        max_n_d: usize,
        ridge: f64,
        progress: Option<&AtomicU64>,
    ) -> outerloop::Result<Self> {
        let (lag, spread): (LagModel, _) = fit_lag_model_with_spread(log, cycle_s, 10)?;
        let (id, scan): (Identification, _) =
            identify_best(log, &lag, cycle_s, max_n_d, ridge, progress)?;
        Ok(InnerLoopParams {
            cycle_ms: cycle_s * 1e3,
            n_d: id.gains.n_d(),
            k_q: id.gains.k_q.clone(),
            k_tau: id.gains.k_tau.clone(),
            observer: ObserverParams {
                dead_time_cycles: lag.dead_time_cycles,
                time_constant_ms: lag.time_constant_s * 1e3,
                rms_error_rad: lag.rms_error_rad,
                spread: Some(ObserverSpread {
                    dead_time_cycles: [spread.dead_time_cycles.0, spread.dead_time_cycles.1],
                    time_constant_ms: [
                        spread.time_constant_s.0 * 1e3,
                        spread.time_constant_s.1 * 1e3,
                    ],
                }),
            },
            fit: FitStats {
                samples: id.samples,
                residual_rad: id.residual_rad,
                target_rms_rad: id.target_rms_rad,
                scan,
            },
            provenance: None,
        })
    }

    /// The same parameters with their provenance: fitted on `source` (of `source_kind`, see
    /// [`crate::artifact::Provenance`]) by `tool`.
    pub fn with_provenance(
        mut self,
        tool: &str,
        source: &str,
        source_kind: &str,
        robot: Option<&str>,
    ) -> Self {
        let residual = (self.fit.residual_rad.iter().map(|r| r * r).sum::<f64>() / 6.0).sqrt();
        self.provenance = Some(crate::artifact::Provenance {
            tool: format!("{tool} {}", env!("CARGO_PKG_VERSION")),
            source: source.to_owned(),
            source_kind: source_kind.to_owned(),
            robot: robot.map(str::to_owned),
            cycle_ms: self.cycle_ms,
            rows: self.fit.samples,
            residual: Some(residual),
            created_utc: crate::artifact::utc_now(),
        });
        self
    }

    /// The controller.
    pub fn feedforward(&self) -> outerloop::Result<JointFeedforward> {
        JointFeedforward::new(FeedforwardGains {
            k_q: self.k_q.clone(),
            k_tau: self.k_tau.clone(),
        })
    }

    /// Reads a parameter file; errors name the file and the problem.
    pub fn load(path: &Path) -> Result<Self, String> {
        crate::artifact::load(path, |p: &InnerLoopParams| {
            p.validate()?;
            p.feedforward().map(|_| ()).map_err(|e| e.to_string())
        })
    }

    /// Every field within its range, named when not (a tampered file is refused: a NaN cycle
    /// passed the cycle comparison; the observer model was never checked, a NaN lag was
    /// reported as 0).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.cycle_ms.is_finite() && self.cycle_ms > 0.0 && self.cycle_ms <= 1000.0) {
            return Err(format!(
                "cycle_ms = {}: must be in (0, 1000]",
                self.cycle_ms
            ));
        }
        if self.k_q.len() != self.n_d {
            return Err(format!(
                "n_d = {}: k_q has {} rows",
                self.n_d,
                self.k_q.len()
            ));
        }
        if !self.k_tau.is_empty() && self.k_tau.len() != self.n_d + 1 {
            return Err(format!(
                "k_tau has {} rows: must be empty or n_d + 1 = {}",
                self.k_tau.len(),
                self.n_d + 1
            ));
        }
        for (name, rows) in [("k_q", &self.k_q), ("k_tau", &self.k_tau)] {
            if let Some((i, _)) = rows
                .iter()
                .enumerate()
                .find(|(_, r)| r.iter().any(|v| !v.is_finite()))
            {
                return Err(format!("{name}[{i}] holds a value that is not finite"));
            }
        }
        let o = &self.observer;
        if o.dead_time_cycles > outerloop::safety::MAX_FOLLOWING_DEAD_TIME {
            return Err(format!(
                "observer.dead_time_cycles = {}: must be at most {}",
                o.dead_time_cycles,
                outerloop::safety::MAX_FOLLOWING_DEAD_TIME
            ));
        }
        if !(o.time_constant_ms.is_finite() && (0.0..=10_000.0).contains(&o.time_constant_ms)) {
            return Err(format!(
                "observer.time_constant_ms = {}: must be in [0, 10000]",
                o.time_constant_ms
            ));
        }
        if let Some(s) = &o.spread {
            let [d_lo, d_hi] = s.dead_time_cycles;
            let [t_lo, t_hi] = s.time_constant_ms;
            if !(d_lo <= o.dead_time_cycles && o.dead_time_cycles <= d_hi && d_hi <= 1000) {
                return Err(format!(
                    "observer.spread.dead_time_cycles = [{d_lo}, {d_hi}]: must hold dead_time_cycles = {} (and at most 1000)",
                    o.dead_time_cycles
                ));
            }
            if !(t_lo.is_finite()
                && t_hi.is_finite()
                && 0.0 <= t_lo
                && t_lo <= t_hi
                && t_hi <= 10_000.0)
            {
                return Err(format!(
                    "observer.spread.time_constant_ms = [{t_lo}, {t_hi}]: must be 0 ≤ low ≤ high ≤ 10000"
                ));
            }
        }
        if !(o.rms_error_rad.is_finite() && o.rms_error_rad >= 0.0) {
            return Err(format!(
                "observer.rms_error_rad = {}: must be finite and ≥ 0",
                o.rms_error_rad
            ));
        }
        Ok(())
    }

    /// The file's text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("parameters serialise");
        format!(
            "# outerloop inner-loop parameters: feedforward gains of eq. (15) and observer model,\n\
             # fitted by `outerloop identify` (regression of q_c - q_a on q_a(k+i) - q_a(k)).\n{body}"
        )
    }
}
