//! Eq. (19) with fitted coefficients on a regular grid at a fixed latency.

use super::{Coords, MAX_NP, Predictor, Track, check_cycle, check_n_p};
use crate::error::{Error, Result};
use crate::sensing::Observation;

/// Eq. (19) on a regular grid at a fixed latency (see the module docs).
#[derive(Debug, Clone)]
pub struct Extrapolate {
    latency_cycles: usize,
    cycle_ns: i64,
    n_p: usize,
    /// `k[i][j][c]`: coefficient of `x_o(k) − x_o(k−j−1)` for horizon index `i`, component `c`.
    k: Vec<[[f64; 3]; MAX_NP]>,
    track: Track,
    grid: [Coords; MAX_NP + 1],
}

impl Extrapolate {
    /// An extrapolator with given coefficients `k[i][j][c]` for `i = 0..k.len()` (so at most
    /// `n_d = k.len() − 1`). Errors name invalid settings.
    pub fn new(
        latency_cycles: usize,
        cycle_ns: i64,
        n_p: usize,
        k: Vec<[[f64; 3]; MAX_NP]>,
    ) -> Result<Self> {
        check_n_p(n_p)?;
        check_cycle(cycle_ns)?;
        if k.is_empty() {
            return Err(Error::InvalidValue {
                field: "K_e",
                value: 0.0,
                reason: "needs coefficients for at least one horizon",
            });
        }
        Ok(Extrapolate {
            latency_cycles,
            cycle_ns,
            n_p,
            k,
            track: Track::new(256),
            grid: [[0.0; 3]; MAX_NP + 1],
        })
    }

    /// Linear extrapolation (`n_p = 1`, `K_ei1 = horizon`), for `n_d + 1` horizons.
    pub fn linear(latency_cycles: usize, cycle_ns: i64, n_d: usize) -> Result<Self> {
        let k = (0..=n_d)
            .map(|i| {
                let mut row = [[0.0; 3]; MAX_NP];
                row[0] = [(latency_cycles + i) as f64; 3];
                row
            })
            .collect();
        Self::new(latency_cycles, cycle_ns, 1, k)
    }

    /// Least-squares fit of `K_e` on recorded observations (a test path): for every horizon
    /// `h = latency + i` and component, minimise `Σ_k (x(k+h) − x(k) − Σ_j K_hj (x(k) − x(k−j)))²`
    /// over the grid resampled from `obs`. `ridge` (≥ 0) regularises the normal equations
    /// relative to their trace.
    pub fn fit(
        obs: &[(i64, Coords)],
        latency_cycles: usize,
        cycle_ns: i64,
        n_p: usize,
        n_d: usize,
        ridge: f64,
    ) -> Result<Self> {
        let mut track = Track::new(obs.len().max(2));
        for &(t, o) in obs {
            track.insert(t, o);
        }
        let (Some((t_end, _)), Some(t_start)) = (track.newest(), track.oldest_ns()) else {
            return Err(Error::InvalidValue {
                field: "observations",
                value: 0.0,
                reason: "no observations to fit on",
            });
        };
        let n_grid = ((t_end - t_start) / cycle_ns) as usize + 1;
        let h_max = latency_cycles + n_d;
        if n_grid < n_p + h_max + 10 * n_p.max(1) {
            return Err(Error::InvalidValue {
                field: "observations",
                value: n_grid as f64,
                reason: "too short a record for n_p and the horizon",
            });
        }
        let g: Vec<Coords> = (0..n_grid)
            .map(|j| track.at(t_start + j as i64 * cycle_ns).unwrap_or([0.0; 3]))
            .collect();
        let mut k = vec![[[0.0; 3]; MAX_NP]; n_d + 1];
        for (i, row) in k.iter_mut().enumerate() {
            let h = latency_cycles + i;
            for c in 0..3 {
                let mut a = nalgebra::DMatrix::<f64>::zeros(n_p, n_p);
                let mut b = nalgebra::DVector::<f64>::zeros(n_p);
                for j in n_p..(n_grid - h) {
                    let x = nalgebra::DVector::from_fn(n_p, |m, _| g[j][c] - g[j - m - 1][c]);
                    let y = g[j + h][c] - g[j][c];
                    a += &x * x.transpose();
                    b += &x * y;
                }
                let tr = a.trace();
                if tr <= 0.0 {
                    continue; // a component that never moves: keep zeros (hold)
                }
                for m in 0..n_p {
                    a[(m, m)] += ridge * tr / n_p as f64 + 1e-15 * tr;
                }
                let sol = a
                    .cholesky()
                    .map(|ch| ch.solve(&b))
                    .ok_or(Error::InvalidValue {
                        field: "observations",
                        value: tr,
                        reason: "normal equations not positive definite",
                    })?;
                for m in 0..n_p {
                    row[m][c] = sol[m];
                }
            }
        }
        Self::new(latency_cycles, cycle_ns, n_p, k)
    }

    /// The coefficients `k[i][j][c]`.
    pub fn coefficients(&self) -> &[[[f64; 3]; MAX_NP]] {
        &self.k
    }

    /// Number of past values used.
    pub fn n_p(&self) -> usize {
        self.n_p
    }

    /// Grid latency in cycles.
    pub fn latency_cycles(&self) -> usize {
        self.latency_cycles
    }
}

impl Predictor for Extrapolate {
    fn try_clone(&self) -> Option<Box<dyn Predictor>> {
        Some(Box::new(self.clone()))
    }
    fn linear_model(&self, c: usize) -> Option<crate::certify::PredictorModel> {
        Some(crate::certify::PredictorModel::Extrapolate {
            latency_cycles: self.latency_cycles,
            k: self
                .k
                .iter()
                .map(|row| row[..self.n_p].iter().map(|k| k[c]).collect())
                .collect(),
        })
    }
    fn name(&self) -> &str {
        "extrapolate"
    }
    fn reset(&mut self) {
        self.track.clear();
    }
    fn observe(&mut self, obs: &Observation) {
        self.track.insert(obs.t_ns, obs.o);
    }
    fn predict(&mut self, t0: i64, _dt: i64, out: &mut [Coords]) -> bool {
        if self.track.is_empty() {
            return false;
        }
        let base = t0 - self.latency_cycles as i64 * self.cycle_ns;
        self.track
            .grid(base, self.cycle_ns, &mut self.grid[..=self.n_p]);
        let g0 = self.grid[0];
        let last = self.k.len() - 1;
        for (i, o) in out.iter_mut().enumerate() {
            let k = &self.k[i.min(last)];
            for c in 0..3 {
                let mut v = g0[c];
                for j in 0..self.n_p {
                    v += k[j][c] * (g0[c] - self.grid[j + 1][c]);
                }
                o[c] = v;
            }
        }
        true
    }
}
