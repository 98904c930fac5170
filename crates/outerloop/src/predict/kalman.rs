//! Kalman predictors of polynomials driven by white noise.

use super::{Coords, Predictor};
use crate::error::{Error, Result};
use crate::sensing::Observation;

/// A Kalman predictor of each measured component as a polynomial driven by white noise:
/// order 0 a random walk (`q` in m²/s), order 1 white acceleration (m²/s³), order 2 white jerk
/// (m²/s⁵); the measurement variance `r` per component is the sensor's declared noise, m².
/// Observations update at their own sensing instants (asynchronous, jittered, with gaps), so
/// the prediction of any instant runs from the newest sensing instant to it: the horizon is the
/// measured capture-to-use delay plus the instant's distance, with no latency to set. An
/// observation older than the newest is dropped. Allocation-free.
#[derive(Debug, Clone)]
pub struct Kalman {
    order: usize,
    q: f64,
    r: Coords,
    measured: [bool; 3],
    t: Option<i64>,
    x: [Coords; 3],
    p: [[[f64; 3]; 3]; 3],
}

impl Kalman {
    /// Initial standard deviation of the speed, m/s, and of the acceleration, m/s².
    const PRIOR_SD: [f64; 2] = [1.0, 10.0];

    /// A predictor of `order` (0..=2) with noise density `q` and measurement variance `r` of the
    /// `measured` components (the others are held).
    pub fn new(order: usize, q: f64, r: Coords, measured: [bool; 3]) -> Result<Self> {
        if order > 2 {
            return Err(Error::InvalidValue {
                field: "order",
                value: order as f64,
                reason: "must be 0, 1 or 2",
            });
        }
        if !(q.is_finite() && q > 0.0) {
            return Err(Error::InvalidValue {
                field: "q",
                value: q,
                reason: "must be positive",
            });
        }
        if let Some(&v) = r.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(Error::InvalidValue {
                field: "noise variance",
                value: v,
                reason: "must be positive",
            });
        }
        Ok(Kalman {
            order,
            q,
            r,
            measured,
            t: None,
            x: [[0.0; 3]; 3],
            p: [[[0.0; 3]; 3]; 3],
        })
    }

    /// Propagates component `c` by `dt` seconds; `pw[e]` = `dt^e`.
    fn propagate<const N: usize>(&mut self, c: usize, dt: f64, pw: &[f64; 6]) {
        let f = [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
        let x = self.x[c];
        for r in 0..N {
            let mut v = 0.0;
            for s in r..N {
                v += f[r][s] * x[s];
            }
            self.x[c][r] = v;
        }
        let p = self.p[c];
        let mut fp = [[0.0; 3]; 3];
        for r in 0..N {
            for s in 0..N {
                let mut v = 0.0;
                for m in r..N {
                    v += f[r][m] * p[m][s];
                }
                fp[r][s] = v;
            }
        }
        // Discrete noise of white noise on the highest derivative: q·∫ g(τ) g(τ)ᵀ dτ with
        // g = (τ^m/m!) for m = order..0.
        let order = N - 1;
        for r in 0..N {
            for s in 0..N {
                let (ea, eb) = (order - r, order - s);
                let e = ea + eb + 1;
                let qd = self.q * pw[e] / (e as f64 * FACTORIAL[ea] * FACTORIAL[eb]);
                let mut v = 0.0;
                for m in s..N {
                    v += fp[r][m] * f[s][m];
                }
                self.p[c][r][s] = v + qd;
            }
        }
    }

    /// [`Predictor::observe`] for `N` = order + 1 states per component.
    fn observe_n<const N: usize>(&mut self, obs: &Observation) {
        let Some(t) = self.t else {
            self.t = Some(obs.t_ns);
            for c in 0..3 {
                self.x[c] = [obs.o[c], 0.0, 0.0];
                self.p[c] = [[0.0; 3]; 3];
                self.p[c][0][0] = self.r[c];
                for m in 1..N {
                    self.p[c][m][m] = Self::PRIOR_SD[m - 1].powi(2);
                }
            }
            return;
        };
        if obs.t_ns < t {
            return;
        }
        let dt = (obs.t_ns - t) as f64 * 1e-9;
        self.t = Some(obs.t_ns);
        let pw: [f64; 6] = std::array::from_fn(|e| dt.powi(e as i32));
        for c in 0..3 {
            if !self.measured[c] {
                self.x[c] = [obs.o[c], 0.0, 0.0];
                continue;
            }
            if dt > 0.0 {
                self.propagate::<N>(c, dt, &pw);
            }
            let p = self.p[c];
            let s = p[0][0] + self.r[c];
            let innovation = obs.o[c] - self.x[c][0];
            let gain: [f64; 3] = std::array::from_fn(|m| if m < N { p[m][0] / s } else { 0.0 });
            for m in 0..N {
                self.x[c][m] += gain[m] * innovation;
                for l in 0..N {
                    self.p[c][m][l] = p[m][l] - gain[m] * p[0][l];
                }
            }
            // Keep P symmetric against rounding.
            for m in 0..N {
                for l in 0..m {
                    let v = 0.5 * (self.p[c][m][l] + self.p[c][l][m]);
                    self.p[c][m][l] = v;
                    self.p[c][l][m] = v;
                }
            }
        }
    }
}

/// `m!` for the discrete process noise of [`Kalman`].
const FACTORIAL: [f64; 3] = [1.0, 1.0, 2.0];

impl Predictor for Kalman {
    fn try_clone(&self) -> Option<Box<dyn Predictor>> {
        Some(Box::new(self.clone()))
    }
    fn name(&self) -> &str {
        ["kalman-0", "kalman-1", "kalman-2"][self.order]
    }
    fn reset(&mut self) {
        self.t = None;
    }
    fn observe(&mut self, obs: &Observation) {
        match self.order {
            0 => self.observe_n::<1>(obs),
            1 => self.observe_n::<2>(obs),
            _ => self.observe_n::<3>(obs),
        }
    }
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let Some(t) = self.t else { return false };
        for (i, o) in out.iter_mut().enumerate() {
            let tau = (t0_ns + i as i64 * dt_ns - t) as f64 * 1e-9;
            for c in 0..3 {
                let x = &self.x[c];
                o[c] = x[0] + x[1] * tau + 0.5 * x[2] * tau * tau;
            }
        }
        true
    }
    fn predict_at(
        &mut self,
        t0_ns: i64,
        dt_ns: i64,
        i: usize,
        scratch: &mut [Coords],
    ) -> Option<Coords> {
        let s = &mut scratch[..1];
        self.predict(t0_ns + i as i64 * dt_ns, dt_ns, s)
            .then(|| s[0])
    }
}
