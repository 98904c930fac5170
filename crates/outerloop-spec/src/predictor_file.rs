//! The eq. 19 coefficients on disk (`outerloop fit-predictor --out predictor.toml`, a law's
//! `predictor_file`): written with their provenance, read back validated.

use outerloop::predict::Extrapolate;
use serde::{Deserialize, Serialize};

/// Largest grid latency an eq. 19 file may declare, cycles (10 s at 1 ms).
pub const MAX_LATENCY_CYCLES: usize = 10_000;

/// Most horizons an eq. 19 file may hold (`n_d + 1`).
pub const MAX_HORIZONS: usize = 1_000;

/// Eq. 19 coefficients on disk (`outerloop fit-predictor --out predictor.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtrapolationFile {
    /// Control cycle of the grid, ms.
    pub cycle_ms: f64,
    /// Grid latency, cycles.
    pub latency_cycles: usize,
    /// Past values used.
    pub n_p: usize,
    /// `k[i][j] = [x, y, z]`: coefficient of `x_o(k) − x_o(k−j−1)` for horizon `i = 0..=n_d`.
    #[serde(deserialize_with = "crate::exact::tables")]
    pub k: Vec<Vec<[f64; 3]>>,
    /// Observations the fit used.
    pub observations: usize,
    /// Where the coefficients came from (absent in files of older versions).
    #[serde(default)]
    pub provenance: Option<crate::artifact::Provenance>,
}

impl ExtrapolationFile {
    /// From a fitted extrapolator.
    pub fn from_fit(e: &Extrapolate, cycle_ns: i64, observations: usize) -> Self {
        ExtrapolationFile {
            cycle_ms: cycle_ns as f64 * 1e-6,
            latency_cycles: e.latency_cycles(),
            n_p: e.n_p(),
            k: e.coefficients()
                .iter()
                .map(|row| row[..e.n_p()].to_vec())
                .collect(),
            observations,
            provenance: None,
        }
    }

    /// Reads a file; errors name the file.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        crate::artifact::load(path, Self::validate)
    }

    /// Every field within its range (a tampered file is refused by name: a NaN cycle passed
    /// the cycle comparison, a latency of 2^62 cycles wrapped inside the certificate).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.cycle_ms.is_finite() && self.cycle_ms > 0.0 && self.cycle_ms <= 1000.0) {
            return Err(format!(
                "cycle_ms = {}: must be in (0, 1000]",
                self.cycle_ms
            ));
        }
        if self.latency_cycles > MAX_LATENCY_CYCLES {
            return Err(format!(
                "latency_cycles = {}: must be at most {MAX_LATENCY_CYCLES}",
                self.latency_cycles
            ));
        }
        if self.n_p == 0 || self.n_p > outerloop::predict::MAX_NP {
            return Err(format!("n_p = {}: must be in 1..=16", self.n_p));
        }
        if self.k.is_empty() || self.k.len() > MAX_HORIZONS {
            return Err(format!(
                "k has {} horizons: must be 1..={MAX_HORIZONS}",
                self.k.len()
            ));
        }
        for (i, row) in self.k.iter().enumerate() {
            if row.len() != self.n_p {
                return Err(format!(
                    "k[{i}] has {} entries, n_p = {}",
                    row.len(),
                    self.n_p
                ));
            }
            if let Some(v) = row.iter().flatten().find(|v| !v.is_finite()) {
                return Err(format!("k[{i}] holds {v}: coefficients must be finite"));
            }
        }
        Ok(())
    }

    /// The file's text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("coefficients serialise");
        format!(
            "# outerloop eq. 19 extrapolation coefficients, fitted by `outerloop fit-predictor`.\n{body}"
        )
    }

    /// The predictor for a law at `cycle_ns` needing horizons `0..=n_d`.
    pub fn extrapolate(&self, cycle_ns: i64, n_d: usize) -> Result<Extrapolate, String> {
        let cycle_ms = cycle_ns as f64 * 1e-6;
        if crate::exact::nan_or_above((self.cycle_ms - cycle_ms).abs(), 1e-9) {
            return Err(format!(
                "fitted for a {} ms cycle, the scenario runs at {cycle_ms} ms",
                self.cycle_ms
            ));
        }
        if self.k.len() < n_d + 1 {
            return Err(format!(
                "has {} horizons, the law needs n_d + 1 = {}",
                self.k.len(),
                n_d + 1
            ));
        }
        self.validate()?;
        let mut k = Vec::with_capacity(self.k.len());
        for row in &self.k {
            let mut r = [[0.0; 3]; outerloop::predict::MAX_NP];
            r[..self.n_p].copy_from_slice(row);
            k.push(r);
        }
        Extrapolate::new(self.latency_cycles, cycle_ns, self.n_p, k).map_err(|e| e.to_string())
    }
}
