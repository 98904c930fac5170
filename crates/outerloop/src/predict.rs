//! Predictors of the sensed object, `x̂_o(k+i)` for `i = 0..n_d` (Sect. IV of the paper).
//!
//! Each predictor sees the stream of [`Observation`]s (object coordinates along the measured
//! directions at their sensing instants, eq. 18) and answers, every cycle, the coordinates at the
//! instants `t_k + i·T`:
//!
//! - [`Hold`]: order zero, the newest observation for every future instant (the paper's basic
//!   configuration, eq. 5).
//! - [`Extrapolate`]: eq. (19), `x̂_o(k+i) = x_o(k) + Σ_j K_eij·(x_o(k) − x_o(k−j))`, on a regular
//!   grid of the control period resampled from the (asynchronous, delayed) observations at a fixed
//!   latency `L`: `x_o(k) := o(t_k − L)`, so the horizon of `x̂_o(k+i)` is `L/T + i` cycles.
//!   `K_eij` is diagonal (one coefficient per component), fitted by least squares on a test run
//!   ([`Extrapolate::fit`]); `n_p = 1` with `K = horizon` is linear extrapolation.
//! - [`ReferencePath`]: eq. (20), a known path shape shifted onto the newest observation.
//! - [`MotionModel`]: a-priori models (conveyor, parabola under gravity, oscillation of known
//!   period) whose offset, speed and phase are adapted online by recursive least squares.
//! - [`LookAheadPredictor`]: Sect. IV-C, sensors that see ahead; interpolates between the
//!   coordinates seen at the instants the tool will be there.
//!
//! After construction no predictor allocates.

use crate::control::MAX_LOOKAHEAD;
use crate::error::{Error, Result};
use crate::sensing::Observation;

/// Object coordinates along up to three measured directions, m.
pub type Coords = [f64; 3];

/// The interface of every predictor.
pub trait Predictor: Send {
    /// Short name for logs.
    fn name(&self) -> &str;
    /// Forgets all observations (start of a run).
    fn reset(&mut self);
    /// Takes a new observation.
    fn observe(&mut self, obs: &Observation);
    /// Writes the predicted coordinates at `t0_ns + i·dt_ns` into `out[i]`. Returns false while
    /// there is nothing to predict from.
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool;
    /// What [`Predictor::predict`] writes into `out[i]`, alone (`None` where it returns
    /// false); `scratch` holds at least `i + 1` entries. The default predicts the horizon up to
    /// `i` into `scratch`; a predictor whose prediction of an instant does not depend on the
    /// horizon's start predicts only that instant.
    fn predict_at(
        &mut self,
        t0_ns: i64,
        dt_ns: i64,
        i: usize,
        scratch: &mut [Coords],
    ) -> Option<Coords> {
        let s = &mut scratch[..=i];
        self.predict(t0_ns, dt_ns, s).then(|| s[i])
    }
}

/// Order-zero hold.
#[derive(Debug, Clone, Default)]
pub struct Hold {
    last: Option<Coords>,
}

impl Predictor for Hold {
    fn name(&self) -> &str {
        "hold"
    }
    fn reset(&mut self) {
        self.last = None;
    }
    fn observe(&mut self, obs: &Observation) {
        self.last = Some(obs.o);
    }
    fn predict(&mut self, _t0: i64, _dt: i64, out: &mut [Coords]) -> bool {
        let Some(o) = self.last else { return false };
        out.fill(o);
        true
    }
}

/// A time-ordered window of observations (fixed capacity), with linear interpolation.
///
/// The window slides through storage of twice the capacity and is moved back to its start
/// when it reaches the end, so that appending the newest observation (the common case) costs
/// O(1) amortised while the observations stay one contiguous, sorted slice.
#[derive(Debug, Clone)]
pub struct Track {
    t: Vec<i64>,
    o: Vec<Coords>,
    start: usize,
    len: usize,
    capacity: usize,
    /// Since the last [`Track::regrid`], the values ([`Track::at`]) of instants at or after
    /// `.0` and at or before `.1` may have changed; no others.
    changed: (i64, i64),
}

impl Track {
    /// A track of at most `capacity` observations.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Track {
            t: vec![0; 2 * capacity],
            o: vec![[0.0; 3]; 2 * capacity],
            start: 0,
            len: 0,
            capacity,
            changed: (i64::MIN, i64::MAX),
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.start = 0;
        self.len = 0;
        self.changed = (i64::MIN, i64::MAX);
    }

    /// Number of stored observations.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The stamps, oldest first.
    fn times(&self) -> &[i64] {
        &self.t[self.start..self.start + self.len]
    }

    /// The coordinates, oldest first.
    fn coords(&self) -> &[Coords] {
        &self.o[self.start..self.start + self.len]
    }

    /// Inserts in time order; the oldest is dropped when full; an equal stamp replaces.
    pub fn insert(&mut self, t: i64, o: Coords) {
        let mut pos = self.times().partition_point(|&x| x < t);
        // The segments next to the point change, and the extrapolation beyond the newest
        // when the point is among the last two: every instant from its left neighbour on.
        let left = |tr: &Track, pos: usize| {
            if pos == 0 {
                i64::MIN
            } else {
                tr.t[tr.start + pos - 1]
            }
        };
        if pos < self.len && self.t[self.start + pos] == t {
            self.o[self.start + pos] = o;
            self.changed.0 = self.changed.0.min(left(self, pos));
            return;
        }
        if self.len == self.capacity {
            if pos == 0 {
                return; // older than everything kept
            }
            self.start += 1;
            self.len -= 1;
            pos -= 1;
            // Instants before the new oldest are now held at it.
            self.changed.1 = self.changed.1.max(self.t[self.start]);
        }
        self.changed.0 = self.changed.0.min(left(self, pos));
        if self.start + self.len == self.t.len() {
            let (a, n) = (self.start, self.len);
            self.t.copy_within(a..a + n, 0);
            self.o.copy_within(a..a + n, 0);
            self.start = 0;
        }
        let (a, n) = (self.start, self.len);
        self.t.copy_within(a + pos..a + n, a + pos + 1);
        self.o.copy_within(a + pos..a + n, a + pos + 1);
        self.t[a + pos] = t;
        self.o[a + pos] = o;
        self.len += 1;
    }

    /// The regular grid back from `base`: `out[j]` = the coordinates at `base − j·step`, as
    /// [`Track::at`] gives them (zeros when empty), in one sweep down the track (`step` > 0).
    pub fn grid(&self, base: i64, step: i64, out: &mut [Coords]) {
        let n = self.len;
        if n < 2 || step <= 0 {
            for (j, g) in out.iter_mut().enumerate() {
                *g = self.at(base - j as i64 * step).unwrap_or([0.0; 3]);
            }
            return;
        }
        let (ts, os) = (self.times(), self.coords());
        // `i`: the first observation later than the instant (as `at`'s partition point).
        let mut i = ts.partition_point(|&x| x <= base);
        for (j, g) in out.iter_mut().enumerate() {
            let t = base - j as i64 * step;
            while i > 0 && ts[i - 1] > t {
                i -= 1;
            }
            *g = if t <= ts[0] {
                os[0]
            } else {
                let (a, b) = if i >= n { (n - 2, n - 1) } else { (i - 1, i) };
                let s = (t - ts[a]) as f64 / (ts[b] - ts[a]) as f64;
                std::array::from_fn(|c| os[a][c] + s * (os[b][c] - os[a][c]))
            };
        }
    }

    /// [`Track::grid`] into `out`, which holds the grid from `last` (its base then, `None`:
    /// nothing): the values of instants that no insertion or drop since the last call can have
    /// changed are moved, only the new and the changed instants are computed. The same values
    /// to the bit, for the few newest instants' cost.
    pub fn regrid(&mut self, last: Option<i64>, base: i64, step: i64, out: &mut [Coords]) {
        let (from, below) = std::mem::replace(&mut self.changed, (i64::MAX, i64::MIN));
        let len = out.len();
        let shift = match last {
            Some(b0) if step > 0 && base >= b0 && (base - b0) % step == 0 => {
                usize::try_from((base - b0) / step).unwrap_or(len).min(len)
            }
            _ => len,
        };
        if shift == len || step <= 0 {
            self.grid(base, step, out);
            return;
        }
        out.copy_within(0..len - shift, shift);
        // `out[j]` is the instant `base − j·step`: the changed ones from `from` on are a
        // prefix, those up to `below` a suffix.
        let count = |d: Option<i64>| d.and_then(|d| usize::try_from(d).ok()).unwrap_or(len);
        let prefix = if base < from {
            0
        } else {
            count(base.checked_sub(from).map(|d| d / step + 1)).min(len)
        };
        let head = shift.max(prefix);
        self.grid(base, step, &mut out[..head]);
        if below != i64::MIN {
            let tail = if base <= below {
                0
            } else {
                count(base.checked_sub(below).map(|d| (d - 1) / step + 1))
            };
            if tail < len {
                let j = tail.max(head);
                self.grid(base - j as i64 * step, step, &mut out[j..]);
            }
        }
    }

    /// Newest observation.
    pub fn newest(&self) -> Option<(i64, Coords)> {
        (self.len > 0).then(|| (self.times()[self.len - 1], self.coords()[self.len - 1]))
    }

    /// Oldest observation's stamp.
    pub fn oldest_ns(&self) -> Option<i64> {
        self.times().first().copied()
    }

    /// Coordinates at `t`: linear between observations, linear extrapolation from the last two
    /// after the newest, the oldest value before the oldest. `None` when empty.
    pub fn at(&self, t: i64) -> Option<Coords> {
        let n = self.len;
        let (ts, os) = (self.times(), self.coords());
        if n == 0 {
            return None;
        }
        if n == 1 || t <= ts[0] {
            return Some(os[0]);
        }
        let i = ts.partition_point(|&x| x <= t);
        let (a, b) = if i >= n { (n - 2, n - 1) } else { (i - 1, i) };
        let s = (t - ts[a]) as f64 / (ts[b] - ts[a]) as f64;
        Some(std::array::from_fn(|c| {
            os[a][c] + s * (os[b][c] - os[a][c])
        }))
    }
}

/// Most past values `n_p` of [`Extrapolate`].
pub const MAX_NP: usize = 16;

fn check_n_p(n_p: usize) -> Result<()> {
    if n_p == 0 || n_p > MAX_NP {
        return Err(Error::InvalidValue {
            field: "n_p",
            value: n_p as f64,
            reason: "must be in 1..=16",
        });
    }
    Ok(())
}

fn check_cycle(cycle_ns: i64) -> Result<()> {
    if cycle_ns <= 0 {
        return Err(Error::InvalidValue {
            field: "cycle_ns",
            value: cycle_ns as f64,
            reason: "must be positive",
        });
    }
    Ok(())
}

fn check_noise_variance(r: f64) -> Result<()> {
    if !(r.is_finite() && r > 0.0) {
        return Err(Error::InvalidValue {
            field: "noise variance",
            value: r,
            reason: "must be positive",
        });
    }
    Ok(())
}

fn check_forgetting(forgetting: f64) -> Result<()> {
    if !(forgetting > 0.0 && forgetting <= 1.0) {
        return Err(Error::InvalidValue {
            field: "forgetting",
            value: forgetting,
            reason: "must be in (0, 1]",
        });
    }
    Ok(())
}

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

/// Eq. (19) with its coefficients adapted online: recursive least squares with exponential
/// forgetting, started from linear extrapolation as the prior, on the same grid as
/// [`Extrapolate`] (latency `L`, `n_p` past values). Every cycle, the newest grid value is the
/// target of the regressions of `h = L`, `L + n_d/2` and `L + n_d` cycles ago (the horizons of
/// `x̂_o(k)`, `x̂_o(k + n_d/2)` and `x̂_o(k + n_d)`); the predictions of the horizons between are
/// interpolated quadratically (the coefficients themselves are not smooth in the horizon: the
/// regressors of a smooth motion are nearly collinear).
/// A component whose regressors stay zero (not measured) keeps its prior. Allocation-free
/// after construction.
#[derive(Debug, Clone)]
pub struct OnlineExtrapolate {
    measured: [bool; 3],
    latency_cycles: usize,
    cycle_ns: i64,
    n_p: usize,
    n_d: usize,
    forgetting: f64,
    track: Track,
    /// [`Self::horizon`] of each node, cycles.
    horizons: [usize; NODES],
    /// `theta[node][c][m]`: coefficients for the horizon `L + i_node` (see [`Self::node`]).
    theta: [[[f64; MAX_NP]; 3]; NODES],
    p: Box<[[[[f64; MAX_NP]; MAX_NP]; 3]; NODES]>,
    /// The grid back from the current grid instant over the longest horizon and `n_p` more.
    grid: Vec<Coords>,
    /// The grid's base instant, once it holds one.
    grid_base: Option<i64>,
    last_t: Option<i64>,
}

impl OnlineExtrapolate {
    /// Prior variance of each coefficient: nearly uninformative. The regressors of a smooth
    /// motion are nearly collinear, and the long horizons need large coefficients along those
    /// directions; a tighter prior (1e4) shrank them and left 0.41 mm where the batch fit gets
    /// 0.07 mm (test `online_eq19_learns_what_a_fit_on_the_same_motion_finds`).
    const PRIOR: f64 = 1e10;

    /// An adaptive eq. 19 of the `measured` components (the others are held) at grid latency
    /// `latency_cycles`, with `n_p` past values, horizons up to `n_d`, forgetting factor
    /// `forgetting` per cycle.
    pub fn new(
        measured: [bool; 3],
        latency_cycles: usize,
        cycle_ns: i64,
        n_p: usize,
        n_d: usize,
        forgetting: f64,
    ) -> Result<Self> {
        check_cycle(cycle_ns)?;
        check_n_p(n_p)?;
        check_forgetting(forgetting)?;
        let mut e = OnlineExtrapolate {
            measured,
            latency_cycles,
            cycle_ns,
            n_p,
            n_d,
            forgetting,
            track: Track::new(256),
            horizons: [0; NODES],
            theta: [[[0.0; MAX_NP]; 3]; NODES],
            p: Box::new([[[[0.0; MAX_NP]; MAX_NP]; 3]; NODES]),
            grid: Vec::new(),
            grid_base: None,
            last_t: None,
        };
        e.horizons = std::array::from_fn(|node| e.horizon(node) as usize);
        e.grid = vec![[0.0; 3]; e.horizons[NODES - 1] + n_p + 1];
        e.reset();
        Ok(e)
    }

    /// Horizon index `i` of node `node`: 0, `n_d/2`, `n_d`.
    fn node(&self, node: usize) -> f64 {
        node as f64 * self.n_d as f64 / (NODES - 1) as f64
    }

    fn horizon(&self, node: usize) -> i64 {
        self.latency_cycles as i64 + self.node(node).round() as i64
    }

    /// The current coefficients `[node][component][past value]` of the horizons `L`,
    /// `L + n_d/2` and `L + n_d`.
    pub fn coefficients(&self) -> &[[[f64; MAX_NP]; 3]; NODES] {
        &self.theta
    }

    /// One RLS step of horizon node `end` on the grid (the current grid instant at `grid[0]`).
    fn learn(&mut self, end: usize) {
        // `n_p = 10` (what `adaptive` uses) gets loops of fixed length.
        if self.n_p == 10 {
            self.learn_within::<10>(end);
        } else {
            self.learn_within::<MAX_NP>(end);
        }
    }

    /// [`Self::learn`] with `n_p ≤ W`: the loops along rows run over `W` columns (entries past
    /// `n_p` are zeros and stay zeros), so that the compiler unrolls and vectorises them. Each
    /// element is computed in the textbook order (`(P·x)_r = Σ_s P_rs·x_s` with `s` rising,
    /// the lower triangle of `P − g·(P·x)ᵀ`, mirrored), so the result does not depend on `W`.
    fn learn_within<const W: usize>(&mut self, end: usize) {
        let h = self.horizons[end];
        let n = self.n_p.min(W);
        let y_now = self.grid[0];
        let g0 = self.grid[h];
        let past = &self.grid[h + 1..h + 1 + n];
        for c in 0..3 {
            if !self.measured[c] {
                continue;
            }
            let mut x = [0.0; W];
            for (xm, pm) in x.iter_mut().zip(past) {
                *xm = g0[c] - pm[c];
            }
            if x.iter().all(|v| *v == 0.0) {
                continue;
            }
            let y = y_now[c] - g0[c];
            let p = &mut self.p[end][c];
            let theta = &mut self.theta[end][c];
            // P·x as a sum of P's rows (P is exactly symmetric).
            let mut px = [0.0; W];
            for s in 0..n {
                let (row, xs) = (&p[s], x[s]);
                for r in 0..W {
                    px[r] += row[r] * xs;
                }
            }
            let mut x_px = 0.0;
            let mut x_theta = 0.0;
            for r in 0..W {
                x_px += x[r] * px[r];
                x_theta += x[r] * theta[r];
            }
            let denom = self.forgetting + x_px;
            let err = y - x_theta;
            let inv_denom = 1.0 / denom;
            for r in 0..W {
                theta[r] += px[r] * inv_denom * err;
            }
            // Forget only while the covariance stays within the prior (no wind-up when the
            // regressors carry no information).
            let mut trace = 0.0;
            for r in 0..W {
                trace += p[r][r];
            }
            let lambda = if trace < n as f64 * Self::PRIOR {
                self.forgetting
            } else {
                1.0
            };
            // P stays exactly symmetric: the lower triangle is updated, then mirrored.
            let inv_lambda = 1.0 / lambda;
            for r in 0..n {
                let g = px[r] * inv_denom;
                for (v, &ps) in p[r][..=r].iter_mut().zip(&px[..=r]) {
                    *v = (*v - g * ps) * inv_lambda;
                }
            }
            for r in 1..n {
                for s in 0..r {
                    p[s][r] = p[r][s];
                }
            }
        }
    }
}

impl Predictor for OnlineExtrapolate {
    fn name(&self) -> &str {
        "online-eq19"
    }
    fn reset(&mut self) {
        self.track.clear();
        self.grid_base = None;
        self.last_t = None;
        for end in 0..NODES {
            let h = self.horizon(end) as f64;
            for c in 0..3 {
                self.theta[end][c] = [0.0; MAX_NP];
                self.theta[end][c][0] = h;
                self.p[end][c] = [[0.0; MAX_NP]; MAX_NP];
                for m in 0..self.n_p {
                    self.p[end][c][m][m] = Self::PRIOR;
                }
            }
        }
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
            .regrid(self.grid_base, base, self.cycle_ns, &mut self.grid);
        self.grid_base = Some(base);
        // Learn once per new grid instant.
        if self.last_t.is_none_or(|t| base > t) {
            self.last_t = Some(base);
            for node in 0..NODES {
                self.learn(node);
            }
        }
        let g0 = self.grid[0];
        // Each node's prediction, then quadratic (Lagrange) interpolation over the horizon;
        // the components not measured are held.
        let mut at = [g0; NODES];
        for (node, a) in at.iter_mut().enumerate() {
            for c in (0..3).filter(|&c| self.measured[c]) {
                a[c] = g0[c]
                    + (0..self.n_p)
                        .map(|j| self.theta[node][c][j] * (g0[c] - self.grid[j + 1][c]))
                        .sum::<f64>();
            }
        }
        let x: [f64; NODES] = std::array::from_fn(|n| self.node(n));
        for (i, o) in out.iter_mut().enumerate() {
            if self.n_d == 0 {
                *o = at[0];
                continue;
            }
            let xi = i as f64;
            let l: [f64; NODES] = std::array::from_fn(|a| {
                (0..NODES)
                    .filter(|&b| b != a)
                    .map(|b| (xi - x[b]) / (x[a] - x[b]))
                    .product()
            });
            for c in 0..3 {
                o[c] = (0..NODES).map(|n| l[n] * at[n][c]).sum();
            }
        }
        true
    }
}

/// Horizons [`OnlineExtrapolate`] learns (`L`, `L + n_d/2`, `L + n_d`).
const NODES: usize = 3;

/// A known path shape: the expected object coordinates at any instant (eq. 20's `x_r^m`).
pub trait KnownPath: Send {
    /// Expected coordinates at `t_ns`.
    fn coordinates(&self, t_ns: i64) -> Coords;
}

/// Eq. (20): `x̂_o(t) = x_o(t_s) + x_r^m(t) − x_r^m(t_s)`.
pub struct ReferencePath<P> {
    path: P,
    last: Option<(i64, Coords)>,
}

impl<P: KnownPath> ReferencePath<P> {
    /// A predictor shifting `path` onto the newest observation.
    pub fn new(path: P) -> Self {
        ReferencePath { path, last: None }
    }
}

impl<P: KnownPath> Predictor for ReferencePath<P> {
    fn name(&self) -> &str {
        "reference-path"
    }
    fn reset(&mut self) {
        self.last = None;
    }
    fn observe(&mut self, obs: &Observation) {
        if self.last.is_none_or(|(t, _)| obs.t_ns >= t) {
            self.last = Some((obs.t_ns, obs.o));
        }
    }
    fn predict(&mut self, t0: i64, dt: i64, out: &mut [Coords]) -> bool {
        let Some((ts, o)) = self.last else {
            return false;
        };
        let at_s = self.path.coordinates(ts);
        for (i, p) in out.iter_mut().enumerate() {
            let r = self.path.coordinates(t0 + i as i64 * dt);
            *p = std::array::from_fn(|c| o[c] + r[c] - at_s[c]);
        }
        true
    }
}

/// The a-priori motion model of [`MotionModel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionKind {
    /// Constant velocity (conveyor): `o = a + b·t`.
    Conveyor,
    /// Free flight with known acceleration per component (m/s²): `o = a + b·t + ½·g·t²`.
    Parabola {
        /// Known acceleration per component, m/s².
        gravity: Coords,
    },
    /// Oscillation of known period: `o = a + b·sin(ωt) + c·cos(ωt)`.
    Oscillation {
        /// Period, s.
        period_s: f64,
    },
}

/// An a-priori model whose parameters (offset, speed, phase) are adapted online by recursive
/// least squares with exponential forgetting, independently per component.
///
/// The parameters are kept at the instant of the newest observation (a re-centred time base:
/// each observation first carries them forward to its instant, then corrects them), so their
/// covariance stays well conditioned however long the run. With
/// [`MotionModel::estimating_period`] an oscillation's angular frequency is a fourth
/// parameter, estimated with the others (an extended RLS: the phase advance `ω·Δt` is
/// linearised around the current estimate), starting from the declared period.
#[derive(Debug, Clone)]
pub struct MotionModel {
    kind: MotionKind,
    forgetting: f64,
    /// Omega's prior variance in the filter's units (measurement variance 1); 0: ω fixed.
    omega_prior: f64,
    omega0: f64,
    /// Variable forgetting: the sensor's noise variance, m² (0: the fixed factor).
    noise_r: f64,
    origin: Option<i64>,
    theta: [[f64; 4]; 3],
    p: [[[f64; 4]; 4]; 3],
}

impl MotionModel {
    /// Prior standard deviation of an estimated angular frequency, relative to the declared
    /// one.
    pub const PERIOD_PRIOR: f64 = 0.2;
    /// An estimated period stays within this factor of the declared one (2.5 prior standard
    /// deviations). A wider range (4 before) let the estimate drift to a slow sine that mimics
    /// a conveyor's ramp: on speed steps the supervised model was then 2.2× worse than linear
    /// extrapolation (test `supervised_motion_models_hold_on_families_of_changing_motion`).
    pub const PERIOD_RANGE: f64 = 1.5;
    /// Drift of an estimated angular frequency, relative to the declared one, per √s (a random
    /// walk).
    pub const PERIOD_DRIFT: f64 = 0.05;

    /// A model with forgetting factor `λ ∈ (0, 1]` per observation (1: no forgetting).
    pub fn new(kind: MotionKind, forgetting: f64) -> Result<Self> {
        check_forgetting(forgetting)?;
        let mut omega0 = 0.0;
        if let MotionKind::Oscillation { period_s } = kind {
            if !(period_s.is_finite() && period_s > 0.0) {
                return Err(Error::InvalidValue {
                    field: "period_s",
                    value: period_s,
                    reason: "must be positive",
                });
            }
            omega0 = std::f64::consts::TAU / period_s;
        }
        let mut m = MotionModel {
            kind,
            forgetting,
            omega_prior: 0.0,
            omega0,
            noise_r: 0.0,
            origin: None,
            theta: [[0.0; 4]; 3],
            p: [[[0.0; 4]; 4]; 3],
        };
        m.reset();
        Ok(m)
    }

    /// Estimates an oscillation's period online, starting from the declared one with a prior
    /// standard deviation of [`MotionModel::PERIOD_PRIOR`] of it; `r` is the sensor's noise
    /// variance, m² (it scales the prior against the data).
    pub fn estimating_period(mut self, r: f64) -> Result<Self> {
        if !matches!(self.kind, MotionKind::Oscillation { .. }) {
            return Err(Error::InvalidValue {
                field: "estimate_period",
                value: 1.0,
                reason: "only an oscillation has a period",
            });
        }
        check_noise_variance(r)?;
        self.omega_prior = (Self::PERIOD_PRIOR * self.omega0).powi(2) / r;
        self.reset();
        Ok(self)
    }

    /// Chooses the forgetting from the data (after Fortescue, Kershenbaum and Ydstie 1981):
    /// each observation's factor is `1 − z/N` with `z` its squared prediction error relative to
    /// what noise of variance `r` (m²) explains and `N` [`MotionModel::MEMORY`] observations, so
    /// a model that fits forgets slowly and one that stops fitting forgets faster;
    /// the factor stays within `[MotionModel::MIN_FORGETTING, 1 − 1/(10·N)]`.
    pub fn forgetting_from_data(mut self, r: f64) -> Result<Self> {
        check_noise_variance(r)?;
        self.noise_r = r;
        Ok(self)
    }

    /// Memory of [`MotionModel::forgetting_from_data`] while the model fits, observations.
    pub const MEMORY: f64 = 200.0;
    /// Smallest forgetting factor of [`MotionModel::forgetting_from_data`].
    pub const MIN_FORGETTING: f64 = 0.7;

    fn dim(&self) -> usize {
        match self.kind {
            MotionKind::Oscillation { .. } if self.omega_prior > 0.0 => 4,
            MotionKind::Oscillation { .. } => 3,
            _ => 2,
        }
    }

    /// The current period estimate of an oscillation (the declared one unless estimated), s.
    pub fn period_s(&self) -> Option<f64> {
        match self.kind {
            MotionKind::Oscillation { .. } => Some(std::f64::consts::TAU / self.omega(0)),
            _ => None,
        }
    }

    fn omega(&self, c: usize) -> f64 {
        if self.omega_prior > 0.0 {
            self.theta[c][3]
        } else {
            self.omega0
        }
    }

    /// Value of component `c` at `dt` s after the newest observation.
    fn value(&self, c: usize, dt: f64) -> f64 {
        let th = &self.theta[c];
        match self.kind {
            MotionKind::Conveyor => th[0] + th[1] * dt,
            MotionKind::Parabola { gravity } => th[0] + th[1] * dt + 0.5 * gravity[c] * dt * dt,
            MotionKind::Oscillation { .. } => {
                let (s, co) = (self.omega(c) * dt).sin_cos();
                th[0] + th[1] * s + th[2] * co
            }
        }
    }

    /// Carries component `c`'s parameters and covariance `dt` s forward.
    fn shift(&mut self, c: usize, dt: f64) {
        let n = self.dim();
        // The Jacobian F of the new parameters with respect to the old.
        let mut f = [[0.0; 4]; 4];
        for (i, row) in f.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let th = &mut self.theta[c];
        match self.kind {
            MotionKind::Conveyor | MotionKind::Parabola { .. } => {
                let g = match self.kind {
                    MotionKind::Parabola { gravity } => gravity[c],
                    _ => 0.0,
                };
                th[0] += th[1] * dt + 0.5 * g * dt * dt;
                th[1] += g * dt;
                f[0][1] = dt;
            }
            MotionKind::Oscillation { .. } => {
                let w = if n == 4 { th[3] } else { self.omega0 };
                let (s, co) = (w * dt).sin_cos();
                let (b, cc) = (th[1] * co - th[2] * s, th[1] * s + th[2] * co);
                th[1] = b;
                th[2] = cc;
                f[1][1] = co;
                f[1][2] = -s;
                f[2][1] = s;
                f[2][2] = co;
                if n == 4 {
                    f[1][3] = -dt * cc;
                    f[2][3] = dt * b;
                }
            }
        }
        let p = &self.p[c];
        let mut fp = [[0.0; 4]; 4];
        for i in 0..n {
            for j in 0..n {
                fp[i][j] = (0..n).map(|k| f[i][k] * p[k][j]).sum();
            }
        }
        let mut next = [[0.0; 4]; 4];
        for i in 0..n {
            for j in 0..n {
                next[i][j] = (0..n).map(|k| fp[i][k] * f[j][k]).sum();
            }
        }
        if n == 4 {
            // The frequency drifts as a random walk.
            // In the filter's units: the prior's variance stands for (PERIOD_PRIOR·ω₀)².
            let q = (Self::PERIOD_DRIFT / Self::PERIOD_PRIOR).powi(2);
            next[3][3] += q * dt * self.omega_prior;
        }
        self.p[c] = next;
    }
}

impl Predictor for MotionModel {
    fn name(&self) -> &str {
        match self.kind {
            MotionKind::Conveyor => "conveyor",
            MotionKind::Parabola { .. } => "parabola",
            MotionKind::Oscillation { .. } => "oscillation",
        }
    }
    fn reset(&mut self) {
        self.origin = None;
        for c in 0..3 {
            self.theta[c] = [0.0, 0.0, 0.0, self.omega0];
            self.p[c] = [[0.0; 4]; 4];
            for d in 0..3 {
                self.p[c][d][d] = 1e6;
            }
            self.p[c][3][3] = self.omega_prior;
        }
    }
    fn observe(&mut self, obs: &Observation) {
        let origin = *self.origin.get_or_insert(obs.t_ns);
        if obs.t_ns < origin {
            return;
        }
        let dt = (obs.t_ns - origin) as f64 * 1e-9;
        self.origin = Some(obs.t_ns);
        let n = self.dim();
        // The value at the newest observation: a (+ c for an oscillation).
        let h = match self.kind {
            MotionKind::Oscillation { .. } => [1.0, 0.0, 1.0, 0.0],
            _ => [1.0, 0.0, 0.0, 0.0],
        };
        for c in 0..3 {
            if dt > 0.0 {
                self.shift(c, dt);
            }
            let p = self.p[c];
            // RLS: g = P h / (λ + hᵀ P h); θ += g (y − hᵀ θ); P = (P − g hᵀ P) / λ.
            let ph: [f64; 4] = std::array::from_fn(|r| (0..n).map(|s| p[r][s] * h[s]).sum());
            let hph = (0..n).map(|r| h[r] * ph[r]).sum::<f64>();
            let err = obs.o[c] - self.value(c, 0.0);
            let lambda = if self.noise_r > 0.0 {
                let z = err * err / (self.noise_r * (1.0 + hph));
                (1.0 - z / Self::MEMORY).clamp(Self::MIN_FORGETTING, 1.0 - 0.1 / Self::MEMORY)
            } else {
                self.forgetting
            };
            let denom = lambda + hph;
            for r in 0..n {
                self.theta[c][r] += ph[r] / denom * err;
            }
            let mut next = [[0.0; 4]; 4];
            for r in 0..n {
                for s in 0..=r {
                    let v = (p[r][s] - ph[r] * ph[s] / denom) / lambda;
                    next[r][s] = v;
                    next[s][r] = v;
                }
            }
            if n == 4 {
                // An unexcited frequency (no oscillation on this component) must not wind up
                // its variance: it stays within the prior, the row and column scaled together.
                if next[3][3] > self.omega_prior {
                    let k = (self.omega_prior / next[3][3]).sqrt();
                    for i in 0..4 {
                        next[3][i] *= k;
                        next[i][3] *= k;
                    }
                }
                let w = &mut self.theta[c][3];
                *w = w.clamp(
                    self.omega0 / Self::PERIOD_RANGE,
                    self.omega0 * Self::PERIOD_RANGE,
                );
            }
            self.p[c] = next;
        }
    }
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let Some(origin) = self.origin else {
            return false;
        };
        for (i, o) in out.iter_mut().enumerate() {
            let dt = (t0_ns + i as i64 * dt_ns - origin) as f64 * 1e-9;
            for (c, v) in o.iter_mut().enumerate() {
                *v = self.value(c, dt);
            }
        }
        true
    }
}

/// Predictions of the current instant a [`Supervised`] predictor remembers, cycles.
const SUPERVISED_RING: usize = 64;

/// Predictors that notice when they are wrong: candidates judged by how well each predicted the
/// instants the sensor later saw. Every cycle every candidate predicts the current instant
/// `t_k`; these predictions are remembered, and when an observation of an instant arrives each
/// candidate's error there enters an exponentially weighted mean square (weight
/// [`Supervised::WEIGHT`] per observation, or as set by [`Supervised::weighted`]). The candidate in use hands over to the best one
/// when its mean square exceeds [`Supervised::HAND_OVER`] times the best's. It starts on the
/// first candidate. The horizon judged is the one the law needs most: from the newest
/// observation to the current instant, the sensing delay as it is (with its jitter and losses).
/// Only the candidate in use predicts the whole horizon. Allocation-free after construction.
///
/// Two uses: an a-priori [`MotionModel`] supervised by linear extrapolation (it hands over when
/// the motion is not what the model assumes), and `predictor = "adaptive"`, a bank of
/// [`Kalman`] predictors and online eq. 19 ([`adaptive`]) from which the data choose.
pub struct Supervised {
    candidates: Vec<Box<dyn Predictor>>,
    ring_t: [i64; SUPERVISED_RING],
    ring: Box<[[Coords; MAX_CANDIDATES]; SUPERVISED_RING]>,
    head: usize,
    len: usize,
    ms: [f64; MAX_CANDIDATES],
    judged: usize,
    current: usize,
    judged_index: usize,
    weight: f64,
    monitored: bool,
    cusum: [[f64; 2]; 3],
    scratch: Vec<Coords>,
}

impl Supervised {
    /// Default weight of each new error in the mean squares.
    pub const WEIGHT: f64 = 0.1;
    /// Ratio of mean squares at which the candidate in use hands over to the best.
    pub const HAND_OVER: f64 = 1.5;
    /// Errors judged before another candidate may take over.
    pub const WARM_UP: usize = 10;

    /// Judges `candidates` (1 to [`MAX_CANDIDATES`], the first starts).
    pub fn new(candidates: Vec<Box<dyn Predictor>>) -> Result<Self> {
        if candidates.is_empty() || candidates.len() > MAX_CANDIDATES {
            return Err(Error::InvalidValue {
                field: "candidates",
                value: candidates.len() as f64,
                reason: "must be 1..=16",
            });
        }
        Ok(Supervised {
            candidates,
            ring_t: [0; SUPERVISED_RING],
            ring: Box::new([[[f64::NAN; 3]; MAX_CANDIDATES]; SUPERVISED_RING]),
            head: 0,
            len: 0,
            ms: [0.0; MAX_CANDIDATES],
            judged: 0,
            current: 0,
            judged_index: 0,
            weight: Self::WEIGHT,
            monitored: false,
            cusum: [[0.0; 2]; 3],
            scratch: vec![[0.0; 3]],
        })
    }

    /// Judges the predictions of `t_k + i·T` made at cycle `k` instead of those of `t_k`
    /// (`i = 0`): the horizon over which the commands act.
    pub fn judged_at(mut self, i: usize) -> Self {
        self.judged_index = i;
        self.scratch = vec![[0.0; 3]; i + 1];
        self
    }

    /// Weights each new error by `w` in (0, 1] instead of [`Supervised::WEIGHT`].
    pub fn weighted(mut self, w: f64) -> Self {
        self.weight = w.clamp(f64::EPSILON, 1.0);
        self
    }

    /// Adds a residual monitor: a two-sided CUSUM test per component of the judged errors of
    /// the candidate in use, each relative to its own root mean square (what its past accuracy
    /// explains), with allowance [`Supervised::CUSUM_K`] and threshold
    /// [`Supervised::CUSUM_H`]. When errors of one sign pile up beyond it, the candidate hands
    /// over to the first one (the fallback) at once, without waiting for its mean square to
    /// grow, and its mean square restarts from the error that gave it away. For a model
    /// supervised by a model-free fallback. On white Gaussian errors the test fires about once
    /// in 27,000 observations (9 minutes of 50 Hz fields, simulated); an error growing by
    /// 1.3 σ per observation (a speed step of 18 mm/s seen every 20 ms with 0.28 mm of noise)
    /// fires at the third.
    pub fn monitored(mut self) -> Self {
        self.monitored = true;
        self
    }

    /// The residual monitor's allowance per observation, in root mean squares.
    pub const CUSUM_K: f64 = 1.5;
    /// The residual monitor's threshold, in root mean squares.
    pub const CUSUM_H: f64 = 3.0;

    /// The candidate in use (index into the candidates given).
    pub fn current(&self) -> usize {
        self.current
    }

    /// The name of the candidate in use.
    pub fn current_name(&self) -> &str {
        self.candidates[self.current].name()
    }

    /// Each candidate's mean square error of the current instant, m².
    pub fn mean_squares(&self) -> &[f64] {
        &self.ms[..self.candidates.len()]
    }

    /// The remembered entries around instant `t` and the weight of the newer, if covered.
    fn remembered(&self, t: i64) -> Option<(usize, usize, f64)> {
        let idx = |back: usize| (self.head + SUPERVISED_RING - 1 - back) % SUPERVISED_RING;
        for back in 0..self.len.saturating_sub(1) {
            let (b, a) = (idx(back), idx(back + 1));
            let (tb, ta) = (self.ring_t[b], self.ring_t[a]);
            if ta <= t && t <= tb && tb > ta {
                return Some((a, b, (t - ta) as f64 / (tb - ta) as f64));
            }
        }
        None
    }
}

impl Predictor for Supervised {
    fn name(&self) -> &str {
        "supervised"
    }
    fn reset(&mut self) {
        for c in &mut self.candidates {
            c.reset();
        }
        self.len = 0;
        self.head = 0;
        self.ms = [0.0; MAX_CANDIDATES];
        self.judged = 0;
        self.current = 0;
        self.cusum = [[0.0; 2]; 3];
    }
    fn observe(&mut self, obs: &Observation) {
        if let Some((a, b, w)) = self.remembered(obs.t_ns) {
            let first = self.judged == 0;
            // Candidate i's error at the observed instant (its predictions interpolated).
            let ring = &self.ring;
            let error = |i: usize| -> Coords {
                let (pa, pb) = (ring[a][i], ring[b][i]);
                std::array::from_fn(|c| obs.o[c] - (pa[c] + w * (pb[c] - pa[c])))
            };
            let square = |e: Coords| e.iter().map(|v| v * v).sum::<f64>();
            let cur = self.current;
            let e_cur = error(cur);
            let sq_cur = square(e_cur);
            let mut fired = false;
            if self.monitored && self.ms[cur] > 0.0 && sq_cur.is_finite() {
                let sd = self.ms[cur].sqrt();
                for c in 0..3 {
                    let z = e_cur[c] / sd;
                    let s = &mut self.cusum[c];
                    s[0] = (s[0] + z - Self::CUSUM_K).max(0.0);
                    s[1] = (s[1] - z - Self::CUSUM_K).max(0.0);
                    fired |= s[0] > Self::CUSUM_H || s[1] > Self::CUSUM_H;
                }
            }
            for i in 0..self.candidates.len() {
                let sq = square(error(i));
                if sq.is_finite() {
                    let weight = if first { 1.0 } else { self.weight };
                    self.ms[i] += weight * (sq - self.ms[i]);
                }
            }
            self.judged += 1;
            if self.judged >= Self::WARM_UP {
                let n = self.candidates.len();
                let best = (0..n).fold(
                    self.current,
                    |b, i| {
                        if self.ms[i] < self.ms[b] { i } else { b }
                    },
                );
                if fired && self.current != 0 {
                    // Its mean square restarts from the error that gave it away.
                    self.ms[cur] = self.ms[cur].max(sq_cur);
                    self.current = 0;
                    self.cusum = [[0.0; 2]; 3];
                } else if self.ms[self.current] > Self::HAND_OVER * self.ms[best] {
                    self.current = best;
                    self.cusum = [[0.0; 2]; 3];
                }
            }
        }
        for c in &mut self.candidates {
            c.observe(obs);
        }
    }
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let head = self.head;
        let mut any = false;
        let j = self.judged_index;
        for i in 0..self.candidates.len() {
            let judged = if i != self.current {
                self.candidates[i].predict_at(t0_ns, dt_ns, j, &mut self.scratch)
            } else if out.len() > j {
                self.candidates[i]
                    .predict(t0_ns, dt_ns, out)
                    .then(|| out[j])
            } else {
                let ok = self.candidates[i].predict(t0_ns, dt_ns, &mut self.scratch);
                let n = out.len();
                out.copy_from_slice(&self.scratch[..n]);
                ok.then(|| self.scratch[j])
            };
            self.ring[head][i] = judged.unwrap_or([f64::NAN; 3]);
            any |= judged.is_some();
        }
        self.ring_t[head] = t0_ns + j as i64 * dt_ns;
        self.head = (head + 1) % SUPERVISED_RING;
        self.len = (self.len + 1).min(SUPERVISED_RING);
        if self.ring[head][self.current][0].is_nan() && any {
            // The candidate in use has nothing yet: the first that has predicts.
            for i in 0..self.candidates.len() {
                if i != self.current && self.candidates[i].predict(t0_ns, dt_ns, out) {
                    break;
                }
            }
        }
        any
    }
}

/// The recommended causal predictor (`predictor = "adaptive"`): a [`Supervised`] bank of
/// random walks, white-acceleration and white-jerk [`Kalman`] models over decades of noise
/// density (so hold, smoothing, and first- and second-order extrapolation are all candidates)
/// and eq. 19 adapted online ([`OnlineExtrapolate`], at grid latency `latency_cycles`, `n_p =
/// 10`), judged by their errors [`ADAPTIVE_JUDGED`] cycles ahead. `r` is the sensor's declared
/// noise variance per component, m²; components not `measured` are held.
pub fn adaptive(
    r: Coords,
    measured: [bool; 3],
    latency_cycles: usize,
    cycle_ns: i64,
    n_d: usize,
) -> Result<Supervised> {
    let mut bank: Vec<Box<dyn Predictor>> = Vec::with_capacity(MAX_CANDIDATES);
    for (order, exps) in [
        (0, &[-6, -4, -2, 0][..]),
        (1, &[-3, -1, 1, 3]),
        (2, &[-1, 0, 1, 2, 3, 4]),
    ] {
        for &e in exps {
            bank.push(Box::new(Kalman::new(order, 10f64.powi(e), r, measured)?));
        }
    }
    for f in ADAPTIVE_FORGETTING {
        bank.push(Box::new(OnlineExtrapolate::new(
            measured,
            latency_cycles,
            cycle_ns,
            10,
            n_d,
            f,
        )?));
    }
    Ok(Supervised::new(bank)?
        .judged_at(ADAPTIVE_JUDGED)
        .weighted(ADAPTIVE_WEIGHT))
}

/// Cycles ahead of the current instant at which [`adaptive`] judges its candidates (not 0, so
/// that a sensor without delay is judged too).
pub const ADAPTIVE_JUDGED: usize = 2;

/// Weight of each new error in [`adaptive`]'s mean squares: a memory of about 30 observations,
/// longer than a motion model's supervision ([`Supervised::WEIGHT`]) because neighbouring
/// candidates of the bank differ little and would otherwise take turns.
pub const ADAPTIVE_WEIGHT: f64 = 0.03;

/// Forgetting factors per cycle of [`adaptive`]'s online eq. 19 candidates.
const ADAPTIVE_FORGETTING: [f64; 2] = [0.998, 0.9998];

/// Largest number of candidates a [`Supervised`] predictor judges.
pub const MAX_CANDIDATES: usize = 16;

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

/// Points a [`LookAheadPredictor`] keeps (centres and rows of the recent observations).
const LOOK_AHEAD_RING: usize = 128;

/// Sect. IV-C: the coordinates the sensor saw ahead of the tool (first measured component),
/// mapped to the instants the tool will be there. A camera that moves sees each point of the
/// path in several fields, through several rows (at 0.2 m/s, 20 ms fields and rows 10 mm apart,
/// a point 40 mm ahead is seen about ten times before the tool is there), so the points of the
/// recent observations are pooled and the coordinate at an instant is their local linear
/// regression (weights `(1 − (d/h)²)²` within `h` = four field intervals, measured) rather than
/// an interpolation between the noisy rows of the newest field alone: the feedforward, which
/// acts on the shape of the future desired path, would amplify the rows' noise. Beyond the
/// furthest point seen, or when no row lies ahead (a camera that looks one way, after a
/// reversal), the `fallback` predicts, shifted to meet the pooled estimate there; without a
/// fallback that estimate is held. The other components are the fallback's, or held.
/// Allocation-free.
pub struct LookAheadPredictor {
    fallback: Option<Box<dyn Predictor>>,
    last: Option<Observation>,
    pt: [i64; LOOK_AHEAD_RING],
    pv: [f64; LOOK_AHEAD_RING],
    head: usize,
    len: usize,
    far_ns: i64,
    interval_ns: f64,
}

impl Default for LookAheadPredictor {
    fn default() -> Self {
        Self::new(None)
    }
}

impl LookAheadPredictor {
    /// Index of the component the look-ahead rows refer to.
    const COMPONENT: usize = 0;
    /// Half width of the pooling window, in field intervals.
    const BANDWIDTH: f64 = 4.0;

    /// Look-ahead with `fallback` beyond the points seen.
    pub fn new(fallback: Option<Box<dyn Predictor>>) -> Self {
        LookAheadPredictor {
            fallback,
            last: None,
            pt: [0; LOOK_AHEAD_RING],
            pv: [0.0; LOOK_AHEAD_RING],
            head: 0,
            len: 0,
            far_ns: 0,
            interval_ns: 0.0,
        }
    }

    fn push(&mut self, t: i64, v: f64) {
        self.pt[self.head] = t;
        self.pv[self.head] = v;
        self.head = (self.head + 1) % LOOK_AHEAD_RING;
        self.len = (self.len + 1).min(LOOK_AHEAD_RING);
    }

    /// The pooled estimate at `t`: weighted local linear regression of the points within the
    /// bandwidth where at least three lie there, on both sides of `t`; else linear
    /// interpolation between the nearest points before and after `t` (or the nearest one).
    fn pooled(&self, t: i64) -> f64 {
        let h = (Self::BANDWIDTH * self.interval_ns).max(1.0);
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut count = 0;
        // Nearest before (d ≤ 0) and after (d ≥ 0): (|d|, d, value).
        let mut before = (f64::INFINITY, 0.0, 0.0);
        let mut after = (f64::INFINITY, 0.0, 0.0);
        for i in 0..self.len {
            let d = (self.pt[i] - t) as f64;
            let v = self.pv[i];
            if d <= 0.0 && -d < before.0 {
                before = (-d, d, v);
            }
            if d >= 0.0 && d < after.0 {
                after = (d, d, v);
            }
            let r = d / h;
            if r.abs() >= 1.0 {
                continue;
            }
            let w = (1.0 - r * r).powi(2);
            count += 1;
            sw += w;
            sx += w * r;
            sy += w * v;
            sxx += w * r * r;
            sxy += w * r * v;
        }
        let both_sides = before.0 < h && after.0 < h;
        let det = sw * sxx - sx * sx;
        if count >= 3 && both_sides && det > 1e-9 * sw * sw {
            // Intercept of y = a + b·r at r = 0.
            return (sy * sxx - sx * sxy) / det;
        }
        match (before.0.is_finite(), after.0.is_finite()) {
            (true, true) if after.1 > before.1 => {
                before.2 + (after.2 - before.2) * (-before.1) / (after.1 - before.1)
            }
            (true, _) => before.2,
            (false, true) => after.2,
            (false, false) => self.last.map_or(0.0, |o| o.o[Self::COMPONENT]),
        }
    }
}

impl Predictor for LookAheadPredictor {
    fn name(&self) -> &str {
        "look-ahead"
    }
    fn reset(&mut self) {
        self.last = None;
        self.len = 0;
        self.head = 0;
        self.interval_ns = 0.0;
        if let Some(f) = self.fallback.as_mut() {
            f.reset();
        }
    }
    fn observe(&mut self, obs: &Observation) {
        if let Some(f) = self.fallback.as_mut() {
            f.observe(obs);
        }
        if let Some(prev) = self.last {
            let gap = (obs.t_ns - prev.t_ns) as f64;
            if gap > 0.0 {
                self.interval_ns = if self.interval_ns == 0.0 {
                    gap
                } else {
                    self.interval_ns + 0.1 * (gap - self.interval_ns)
                };
            }
        }
        self.last = Some(*obs);
        self.push(obs.t_ns, obs.o[Self::COMPONENT]);
        self.far_ns = obs.t_ns;
        for r in 0..obs.ahead_len.min(MAX_LOOKAHEAD) {
            self.push(obs.ahead_t_ns[r], obs.ahead_o[r]);
            self.far_ns = self.far_ns.max(obs.ahead_t_ns[r]);
        }
    }
    fn predict(&mut self, t0: i64, dt: i64, out: &mut [Coords]) -> bool {
        let Some(obs) = self.last else { return false };
        const C: usize = LookAheadPredictor::COMPONENT;
        let far = self.far_ns;
        let fallback = match self.fallback.as_mut() {
            Some(f) => f.predict(t0, dt, out),
            None => false,
        };
        let at_far = self.pooled(far);
        // Where the fallback meets the furthest point seen (within the horizon): its offset.
        let mut offset = 0.0;
        if fallback && dt > 0 && far >= t0 {
            let s = (far - t0) as f64 / dt as f64;
            let i = (s.floor() as usize).min(out.len() - 1);
            let j = (i + 1).min(out.len() - 1);
            let w = (s - i as f64).min(1.0);
            offset = at_far - (out[i][C] + w * (out[j][C] - out[i][C]));
        }
        for (i, o) in out.iter_mut().enumerate() {
            let t = t0 + i as i64 * dt;
            if !fallback {
                *o = obs.o;
            }
            o[C] = if t <= far {
                self.pooled(t)
            } else if fallback {
                if far >= t0 { o[C] + offset } else { o[C] }
            } else {
                at_far
            };
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const T: i64 = 12_000_000;

    fn feed(p: &mut dyn Predictor, f: impl Fn(f64) -> f64, period_ns: i64, until_ns: i64) {
        let mut t = 0;
        while t <= until_ns {
            p.observe(&Observation::at(t, [f(t as f64 * 1e-9), 0.0, 0.0]));
            t += period_ns;
        }
    }

    /// Runs `p` as a law would: a prediction every cycle, samples of `f` every 20 ms arriving
    /// 30 ms late; returns whether the supervised model was in use at the end.
    fn run_supervised(p: &mut Supervised, f: impl Fn(f64) -> f64, cycles: i64) -> bool {
        run_supervised_more(p, f, 0, cycles)
    }

    /// [`run_supervised`] from cycle `from` on (the observations before it already seen).
    fn run_supervised_more(
        p: &mut Supervised,
        f: impl Fn(f64) -> f64,
        from: i64,
        cycles: i64,
    ) -> bool {
        let mut out = [[0.0; 3]; 3];
        let (field, delay) = (20_000_000i64, 30_000_000i64);
        let mut next = if from == 0 {
            0
        } else {
            // The first field not yet delivered at cycle `from`.
            ((from - 1) * T - delay) / field * field + field
        };
        for k in from..cycles {
            let t = k * T;
            while next + delay <= t {
                p.observe(&Observation::at(next, [f(next as f64 * 1e-9), 0.0, 0.0]));
                next += field;
            }
            p.predict(t, T, &mut out);
        }
        p.current() == 1
    }

    #[test]
    fn supervised_model_is_used_only_while_it_predicts_better() {
        let sine = |t: f64| 0.03 * (std::f64::consts::TAU * t / 2.0).sin();
        let model =
            |period_s| MotionModel::new(MotionKind::Oscillation { period_s }, 0.99).unwrap();
        let pair = |period_s| -> Supervised {
            let linear = Extrapolate::linear(3, T, 2).unwrap();
            Supervised::new(vec![Box::new(linear), Box::new(model(period_s))]).unwrap()
        };
        // The right period: the model predicts better and takes over.
        let mut p = pair(2.0);
        assert!(run_supervised(&mut p, sine, 800));
        // A period 30 % off: linear extrapolation stays.
        let mut p = pair(2.6);
        assert!(!run_supervised(&mut p, sine, 800));
        // A constant speed the oscillation model cannot follow: linear stays.
        let mut p = pair(2.0);
        assert!(!run_supervised(&mut p, |t| 0.05 * t, 800));
        // After a reset it starts on the fallback again.
        let mut p = pair(2.0);
        assert!(run_supervised(&mut p, sine, 800));
        p.reset();
        assert_eq!(p.current(), 0);
    }

    /// Samples of `f` at jittered instants (every 20 ± 6 ms), a few lost.
    fn jittered(f: impl Fn(f64) -> f64, until_ns: i64) -> Vec<Observation> {
        let mut v = Vec::new();
        let mut k = 0i64;
        while k * 20_000_000 <= until_ns {
            let t = k * 20_000_000 + ((k * 7919) % 13 - 6) * 1_000_000;
            if k % 11 != 5 {
                v.push(Observation::at(t, [f(t as f64 * 1e-9), 0.0, 0.0]));
            }
            k += 1;
        }
        v
    }

    #[test]
    fn kalman_predicts_its_polynomial_from_asynchronous_samples() {
        let x = [true, false, false];
        let line = |t: f64| 0.9 + 0.05 * t;
        let parabola = |t: f64| 0.9 + 0.05 * t - 0.4 * t * t;
        for (order, f) in [(1, &line as &dyn Fn(f64) -> f64), (2, &parabola)] {
            let mut k = Kalman::new(order, 1e-6, [1e-12; 3], x).unwrap();
            for o in jittered(f, 2_000_000_000) {
                k.observe(&o);
            }
            let mut out = [[0.0; 3]; 3];
            assert!(k.predict(2_100_000_000, 50_000_000, &mut out));
            for (i, o) in out.iter().enumerate() {
                let t = 2.1 + 0.05 * i as f64;
                assert_relative_eq!(o[0], f(t), epsilon = 1e-5);
            }
        }
        // Order 1 cannot follow the parabola: it lags.
        let mut k = Kalman::new(1, 1e-6, [1e-12; 3], x).unwrap();
        for o in jittered(parabola, 2_000_000_000) {
            k.observe(&o);
        }
        let mut out = [[0.0; 3]];
        k.predict(2_100_000_000, 0, &mut out);
        assert!((out[0][0] - parabola(2.1)).abs() > 1e-3);
        // An observation older than the newest is dropped; an unmeasured component is held.
        let before = out;
        k.observe(&Observation::at(1_000_000_000, [5.0, 3.0, 0.0]));
        k.predict(2_100_000_000, 0, &mut out);
        assert_eq!(before, out);
        assert!(Kalman::new(3, 1.0, [1.0; 3], x).is_err());
        assert!(Kalman::new(1, 0.0, [1.0; 3], x).is_err());
        assert!(Kalman::new(1, 1.0, [0.0; 3], x).is_err());
    }

    /// Runs `p` as a law would on `f` (samples every 20 ms arriving 30 ms late, a prediction
    /// each 12 ms cycle) and returns the RMS error of its predictions of `t_k + i·T`, i = 0..=n,
    /// after `from_s`.
    fn closed_rms(p: &mut dyn Predictor, f: &dyn Fn(f64) -> f64, n: usize, until_s: f64) -> f64 {
        let mut out = vec![[0.0; 3]; n + 1];
        let (mut next, mut sum, mut count) = (0i64, 0.0, 0usize);
        let mut k = 0i64;
        while (k * T) as f64 * 1e-9 < until_s {
            let t = k * T;
            while next + 30_000_000 <= t {
                p.observe(&Observation::at(next, [f(next as f64 * 1e-9), 0.0, 0.0]));
                next += 20_000_000;
            }
            if p.predict(t, T, &mut out) && t as f64 * 1e-9 > 0.5 * until_s {
                for (i, o) in out.iter().enumerate() {
                    sum += (o[0] - f((t + i as i64 * T) as f64 * 1e-9)).powi(2);
                    count += 1;
                }
            }
            k += 1;
        }
        (sum / count as f64).sqrt()
    }

    #[test]
    fn online_eq19_learns_what_a_fit_on_the_same_motion_finds() {
        let curve = |t: f64| {
            0.02 * (1.3 * t + 0.4).sin() + 0.01 * (3.1 * t).sin() + 0.004 * (7.0 * t).sin()
        };
        let x = [true, false, false];
        let mut online = OnlineExtrapolate::new(x, 4, T, 10, 8, 0.998).unwrap();
        let online_rms = closed_rms(&mut online, &curve, 8, 60.0);
        let mut linear = Extrapolate::linear(4, T, 8).unwrap();
        let linear_rms = closed_rms(&mut linear, &curve, 8, 60.0);
        // The batch fit on this very motion: the best eq. 19 can do.
        let obs: Vec<(i64, Coords)> = (0..3000)
            .map(|i| {
                let t = i as i64 * 20_000_000;
                (t, [curve(t as f64 * 1e-9), 0.0, 0.0])
            })
            .collect();
        let mut fit = Extrapolate::fit(&obs, 4, T, 10, 8, 1e-9).unwrap();
        let fit_rms = closed_rms(&mut fit, &curve, 8, 60.0);
        assert!(
            online_rms < 0.5 * linear_rms && online_rms < 1.5 * fit_rms,
            "online {online_rms:e}, linear {linear_rms:e}, batch fit {fit_rms:e}"
        );
        assert!(OnlineExtrapolate::new(x, 4, T, 0, 8, 0.99).is_err());
        assert!(OnlineExtrapolate::new(x, 4, T, 10, 8, 0.0).is_err());
    }

    #[test]
    fn the_adaptive_bank_chooses_by_the_data() {
        let x = [true, false, false];
        let bank = || adaptive([4e-6; 3], x, 5, T, 8).unwrap();
        // A still object seen through 2 mm of noise: a smoothing random walk, not an
        // extrapolator (which would amplify the noise).
        let mut rng = 12345u64;
        let mut noise = move || {
            // A small LCG: uniform in ±√3·2 mm (standard deviation 2 mm).
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * 0.002
        };
        let mut p = bank();
        let mut out = [[0.0; 3]; 9];
        for k in 0..2000i64 {
            let t = k * T;
            if k % 2 == 0 && k >= 3 {
                p.observe(&Observation::at(t - 3 * T, [1.0 + noise(), 0.0, 0.0]));
            }
            p.predict(t, T, &mut out);
        }
        assert_eq!(p.current_name(), "kalman-0", "{:?}", p.mean_squares());
        // A fast smooth motion without noise: an extrapolator, not hold.
        let mut p = bank();
        let sine = |t: f64| 0.03 * (6.0 * t).sin();
        let rms = closed_rms(&mut p, &sine, 8, 20.0);
        assert_ne!(p.current_name(), "kalman-0");
        let mut hold = Hold::default();
        assert!(rms < 0.2 * closed_rms(&mut hold, &sine, 8, 20.0));
    }

    #[test]
    fn track_interpolates_and_keeps_time_order() {
        let mut tr = Track::new(3);
        tr.insert(20, [2.0; 3]);
        tr.insert(0, [0.0; 3]);
        tr.insert(10, [1.0; 3]);
        assert_relative_eq!(tr.at(15).unwrap()[0], 1.5);
        assert_relative_eq!(tr.at(30).unwrap()[0], 3.0); // extrapolated
        assert_relative_eq!(tr.at(-5).unwrap()[0], 0.0); // held
        tr.insert(30, [3.0; 3]); // drops t = 0
        assert_eq!(tr.len(), 3);
        assert_relative_eq!(tr.at(5).unwrap()[0], 1.0);
        tr.insert(5, [9.0; 3]); // older than everything kept: ignored
        assert_relative_eq!(tr.at(10).unwrap()[0], 1.0);
    }

    #[test]
    fn linear_extrapolation_predicts_a_straight_contour_exactly() {
        // A straight contour followed at constant speed: the object coordinate is linear in
        // time, observed every 20 ms with a 30 ms latency grid.
        let line = |t: f64| 0.95 + 0.013 * t;
        let mut p = Extrapolate::linear(4, T, 20).unwrap();
        feed(&mut p, line, 20_000_000, 2_000_000_000);
        let t0 = 2_040_000_000;
        let mut out = [[0.0; 3]; 21];
        assert!(p.predict(t0, T, &mut out));
        for (i, o) in out.iter().enumerate() {
            let t = (t0 + i as i64 * T) as f64 * 1e-9;
            assert_relative_eq!(o[0], line(t), epsilon = 1e-12);
        }
    }

    #[test]
    fn fitted_coefficients_reproduce_linear_extrapolation_on_a_line() {
        let obs: Vec<(i64, Coords)> = (0..500)
            .map(|i| {
                let t = i as i64 * 20_000_000;
                (t, [0.5 + 0.02 * t as f64 * 1e-9, 0.0, 0.0])
            })
            .collect();
        let p = Extrapolate::fit(&obs, 3, T, 1, 5, 0.0).unwrap();
        for (i, k) in p.coefficients().iter().enumerate() {
            assert_relative_eq!(k[0][0], (3 + i) as f64, epsilon = 1e-6);
        }
    }

    #[test]
    fn fitted_extrapolation_beats_hold_on_a_held_out_curve() {
        let curve =
            |t: f64, ph: f64| 0.02 * (1.3 * t + ph).sin() + 0.01 * (3.1 * t + 2.0 * ph).sin();
        let obs: Vec<(i64, Coords)> = (0..3000)
            .map(|i| {
                let t = i as i64 * 20_000_000;
                (t, [curve(t as f64 * 1e-9, 0.0), 0.0, 0.0])
            })
            .collect();
        let mut ex = Extrapolate::fit(&obs, 4, T, 10, 10, 1e-9).unwrap();
        let mut hold = Hold::default();
        let (mut e_ex, mut e_hold, mut n) = (0.0, 0.0, 0);
        let held_out = |t: f64| curve(t, 1.7);
        let mut t = 0;
        let mut next_obs = 0;
        while t < 40_000_000_000i64 {
            // Observations arrive 30 ms after capture.
            while next_obs * 20_000_000 + 30_000_000 <= t {
                let tc = next_obs * 20_000_000;
                let o = Observation::at(tc, [held_out(tc as f64 * 1e-9), 0.0, 0.0]);
                ex.observe(&o);
                hold.observe(&o);
                next_obs += 1;
            }
            let mut a = [[0.0; 3]; 11];
            let mut b = [[0.0; 3]; 11];
            if ex.predict(t, T, &mut a) && hold.predict(t, T, &mut b) && t > 1_000_000_000 {
                for i in 0..11 {
                    let truth = held_out((t + i as i64 * T) as f64 * 1e-9);
                    e_ex += (a[i][0] - truth).powi(2);
                    e_hold += (b[i][0] - truth).powi(2);
                    n += 1;
                }
            }
            t += T;
        }
        let (r_ex, r_hold) = ((e_ex / n as f64).sqrt(), (e_hold / n as f64).sqrt());
        assert!(
            r_ex < 0.1 * r_hold,
            "extrapolation {r_ex:e} vs hold {r_hold:e}"
        );
    }

    #[test]
    fn motion_models_adapt_their_parameters() {
        let mut conv = MotionModel::new(MotionKind::Conveyor, 1.0).unwrap();
        feed(&mut conv, |t| 0.3 + 0.1 * t, 20_000_000, 1_000_000_000);
        let mut out = [[0.0; 3]; 3];
        assert!(conv.predict(1_500_000_000, 500_000_000, &mut out));
        assert_relative_eq!(out[2][0], 0.3 + 0.1 * 2.5, epsilon = 1e-6);

        let g = -9.81;
        let mut par = MotionModel::new(
            MotionKind::Parabola {
                gravity: [g, 0.0, 0.0],
            },
            1.0,
        )
        .unwrap();
        feed(
            &mut par,
            |t| 1.0 + 3.0 * t + 0.5 * g * t * t,
            10_000_000,
            300_000_000,
        );
        par.predict(500_000_000, 0, &mut out[..1]);
        assert_relative_eq!(out[0][0], 1.0 + 1.5 + 0.5 * g * 0.25, epsilon = 1e-4);

        let mut osc = MotionModel::new(MotionKind::Oscillation { period_s: 0.8 }, 0.99).unwrap();
        let f = |t: f64| 0.2 + 0.01 * (std::f64::consts::TAU * t / 0.8 + 0.7).sin();
        feed(&mut osc, f, 20_000_000, 4_000_000_000);
        osc.predict(4_100_000_000, 0, &mut out[..1]);
        assert_relative_eq!(out[0][0], f(4.1), epsilon = 1e-6);
        assert!(MotionModel::new(MotionKind::Conveyor, 0.0).is_err());
    }

    #[test]
    fn an_oscillation_model_estimates_its_period() {
        // Declared 2.0 s, true 2.2 s, 0.2 mm of noise (deterministic pseudo-noise).
        let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
        let f = |t: f64| 0.1 + 0.03 * (std::f64::consts::TAU * t / 2.2 + 0.3).sin() + noise(t);
        let model = |estimate: bool| {
            let m = MotionModel::new(MotionKind::Oscillation { period_s: 2.0 }, 0.99).unwrap();
            if estimate {
                m.estimating_period(4e-8).unwrap()
            } else {
                m
            }
        };
        let (mut fixed, mut est) = (model(false), model(true));
        feed(&mut fixed, f, 20_000_000, 10_000_000_000);
        feed(&mut est, f, 20_000_000, 10_000_000_000);
        assert_relative_eq!(est.period_s().unwrap(), 2.2, max_relative = 0.01);
        assert_eq!(fixed.period_s(), Some(2.0));
        // 100 ms ahead: the estimated period predicts, the declared one does not.
        let mut out = [[0.0; 3]];
        est.predict(10_100_000_000, 0, &mut out);
        let e_est = (out[0][0] - f(10.1)).abs();
        fixed.predict(10_100_000_000, 0, &mut out);
        let e_fixed = (out[0][0] - f(10.1)).abs();
        assert!(
            e_est < 1e-3 && e_est < 0.2 * e_fixed,
            "{e_est} vs {e_fixed}"
        );
        // A component that does not oscillate stays still, whatever its period.
        let mut flat = model(true);
        feed(&mut flat, |_| 0.5, 20_000_000, 10_000_000_000);
        flat.predict(10_100_000_000, 0, &mut out);
        assert_relative_eq!(out[0][0], 0.5, epsilon = 1e-8);
        assert!(
            MotionModel::new(MotionKind::Conveyor, 0.9)
                .unwrap()
                .estimating_period(1e-8)
                .is_err()
        );
    }

    #[test]
    fn forgetting_from_the_data_is_slow_while_the_model_fits_and_fast_when_it_does_not() {
        // A conveyor at 12 mm/s that steps to 30 mm/s at 4 s, 0.2 mm of noise.
        let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
        let f = |t: f64| {
            let x = if t < 4.0 {
                0.012 * t
            } else {
                0.048 + 0.03 * (t - 4.0)
            };
            x + noise(t)
        };
        let truth = |t: f64| {
            if t < 4.0 {
                0.012 * t
            } else {
                0.048 + 0.03 * (t - 4.0)
            }
        };
        let error_at = |m: &mut MotionModel, until_s: f64| {
            m.reset();
            feed(m, f, 20_000_000, (until_s * 1e9) as i64);
            let mut out = [[0.0; 3]];
            m.predict((until_s * 1e9) as i64 + 50_000_000, 0, &mut out);
            (out[0][0] - truth(until_s + 0.05)).abs()
        };
        let conveyor = |l| MotionModel::new(MotionKind::Conveyor, l).unwrap();
        let mut slow = conveyor(0.998);
        let mut fast = conveyor(0.9);
        let mut data = conveyor(0.99).forgetting_from_data(4e-8).unwrap();
        // Steady: as accurate as the slow factor, better than the fast one.
        let (s, f9, d) = (
            error_at(&mut slow, 3.9),
            error_at(&mut fast, 3.9),
            error_at(&mut data, 3.9),
        );
        assert!(
            d < 2.0 * s.max(2e-5) && d < f9,
            "steady: data {d:e}, slow {s:e}, fast {f9:e}"
        );
        // 0.3 s after the step: recovered like the fast factor, unlike the slow one.
        let (s, f9, d) = (
            error_at(&mut slow, 4.3),
            error_at(&mut fast, 4.3),
            error_at(&mut data, 4.3),
        );
        assert!(
            d < 0.5 * s && d < 2.0 * f9,
            "after: data {d:e}, slow {s:e}, fast {f9:e}"
        );
    }

    #[test]
    fn the_residual_monitor_hands_over_at_a_change_and_not_on_noise() {
        let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
        let pair = || {
            let linear = Extrapolate::linear(3, T, 2).unwrap();
            let model = MotionModel::new(MotionKind::Conveyor, 0.998).unwrap();
            Supervised::new(vec![Box::new(linear), Box::new(model)])
                .unwrap()
                .monitored()
        };
        // Steady for 60 s: the model takes over and keeps the task.
        let steady = |t: f64| 0.012 * t + noise(t);
        let mut p = pair();
        assert!(run_supervised(&mut p, steady, 5000));
        // A speed step at 4 s (cycle 333): the monitor hands over within 0.1 s, before the
        // mean squares would.
        let step = |t: f64| if t < 4.0 { 0.012 * t } else { 0.048 + 0.03 * (t - 4.0) } + noise(t);
        let hand_over = |monitored: bool| {
            let mut p = pair();
            p.monitored = monitored;
            assert!(run_supervised(&mut p, step, 333));
            (334..500)
                .find(|&k| !run_supervised_more(&mut p, step, k - 1, k))
                .unwrap()
        };
        let (with, without) = (hand_over(true), hand_over(false));
        assert!(with <= 333 + 8 && with < without, "{with} vs {without}");
    }

    #[test]
    fn look_ahead_interpolates_between_rows() {
        let mut p = LookAheadPredictor::default();
        let mut obs = Observation::at(1_000, [0.5, 0.0, 0.0]);
        obs.ahead_len = 2;
        obs.ahead_t_ns[0] = 3_000;
        obs.ahead_o[0] = 0.7;
        obs.ahead_t_ns[1] = 2_000;
        obs.ahead_o[1] = 0.6;
        p.observe(&obs);
        let mut out = [[0.0; 3]; 4];
        assert!(p.predict(1_000, 700, &mut out));
        assert_relative_eq!(out[0][0], 0.5);
        assert_relative_eq!(out[1][0], 0.57, epsilon = 1e-12);
        assert_relative_eq!(out[2][0], 0.64, epsilon = 1e-12);
        assert_relative_eq!(out[3][0], 0.7); // beyond the last row: held
    }

    #[test]
    fn look_ahead_pools_noisy_rows_and_falls_back_behind_the_tool() {
        // A camera moving along a line: o(t) = 0.5 + 0.02·t; each field (every 20 ms) sees the
        // centre and rows 50, 100, 150, 200 ms ahead, each with ±0.2 mm of noise.
        let line = |t: i64| 0.5 + 0.02 * t as f64 * 1e-9;
        let mut rng = 99u64;
        let mut noise = move || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * 2e-4
        };
        let x = [true, false, false];
        let fallback = Kalman::new(1, 1e-6, [4e-8; 3], x).unwrap();
        let mut p = LookAheadPredictor::new(Some(Box::new(fallback)));
        let (mut sum, mut n) = (0.0, 0);
        for f in 0..100i64 {
            let t = f * 20_000_000;
            let mut obs = Observation::at(t, [line(t) + noise(), 0.0, 0.0]);
            for r in 0..4 {
                let tr = t + (r + 1) * 50_000_000;
                obs.ahead_t_ns[r as usize] = tr;
                obs.ahead_o[r as usize] = line(tr) + noise();
            }
            obs.ahead_len = 4;
            p.observe(&obs);
            let mut out = [[0.0; 3]; 5];
            let t0 = t + 30_000_000;
            assert!(p.predict(t0, T, &mut out));
            if f > 20 {
                for (i, o) in out.iter().enumerate() {
                    sum += (o[0] - line(t0 + i as i64 * T)).powi(2);
                    n += 1;
                }
            }
        }
        let rms = (sum / n as f64).sqrt();
        assert!(rms < 0.6 * 2e-4, "pooled {rms:e} vs row noise 2e-4");
        // After a reversal every row lies behind: no row ahead, the fallback predicts (here the
        // line continued), not the last row held.
        let t = 100 * 20_000_000;
        let mut obs = Observation::at(t, [line(t), 0.0, 0.0]);
        obs.ahead_len = 0;
        p.observe(&obs);
        let mut out = [[0.0; 3]; 2];
        p.predict(t + 200_000_000, T, &mut out);
        assert!((out[0][0] - line(t + 200_000_000)).abs() < 1e-4, "{out:?}");
        // Without a fallback the furthest estimate is held.
        let mut held = LookAheadPredictor::default();
        held.observe(&obs);
        held.predict(t + 200_000_000, T, &mut out);
        assert_relative_eq!(out[0][0], line(t), epsilon = 1e-12);
    }

    #[test]
    fn reference_path_shifts_the_known_shape() {
        struct Ramp;
        impl KnownPath for Ramp {
            fn coordinates(&self, t: i64) -> Coords {
                [t as f64 * 1e-9, 0.0, 0.0]
            }
        }
        let mut p = ReferencePath::new(Ramp);
        p.observe(&Observation::at(1_000_000_000, [5.0, 0.0, 0.0]));
        let mut out = [[0.0; 3]; 2];
        assert!(p.predict(2_000_000_000, 1_000_000_000, &mut out));
        assert_relative_eq!(out[0][0], 6.0);
        assert_relative_eq!(out[1][0], 7.0);
    }

    /// A small LCG: uniform in [0, 1).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn regrid_gives_the_full_grid_to_the_bit() {
        // Observations every ~20 ms with jitter, some late (out of order), some repeated
        // (replacing), some older than everything kept; a small capacity so that drops happen;
        // the base advancing by one cycle mostly, sometimes by several, sometimes backwards or
        // off the cycle grid. After every step the moved grid equals a full one.
        for seed in 1..=20u64 {
            let mut rng = seed;
            let cap = 4 + (seed as usize % 5);
            let mut tr = Track::new(cap);
            let mut grid = vec![[0.0; 3]; 1 + seed as usize % 23];
            let mut full = grid.clone();
            let mut last = None;
            let (mut t_obs, mut base) = (0i64, -50 * T);
            let mut stamps = Vec::new();
            for _ in 0..600 {
                let u = lcg(&mut rng);
                if u < 0.55 {
                    t_obs += 20_000_000 + ((lcg(&mut rng) - 0.5) * 4e6) as i64;
                    tr.insert(t_obs, [lcg(&mut rng), lcg(&mut rng), -lcg(&mut rng)]);
                    stamps.push(t_obs);
                } else if u < 0.65 && !stamps.is_empty() {
                    // A late one between earlier stamps, or an earlier stamp again.
                    let k = (lcg(&mut rng) * stamps.len() as f64) as usize;
                    let t = stamps[k] - if lcg(&mut rng) < 0.5 { 0 } else { 7_000_000 };
                    tr.insert(t, [lcg(&mut rng); 3]);
                } else if u < 0.7 {
                    tr.insert(t_obs - 10_000_000_000, [5.0; 3]);
                }
                let v = lcg(&mut rng);
                base += if v < 0.8 {
                    T
                } else if v < 0.9 {
                    T * (1 + (lcg(&mut rng) * 30.0) as i64)
                } else if v < 0.95 {
                    -3 * T
                } else {
                    T / 3
                };
                tr.regrid(last, base, T, &mut grid);
                last = Some(base);
                tr.grid(base, T, &mut full);
                for (j, (a, b)) in grid.iter().zip(&full).enumerate() {
                    for c in 0..3 {
                        assert_eq!(a[c].to_bits(), b[c].to_bits(), "seed {seed} j {j}");
                    }
                }
            }
        }
    }

    #[test]
    fn kalman_predicts_one_instant_as_its_horizon_holds_it() {
        for order in 0..=2 {
            let mut k = Kalman::new(order, 1e-2, [1e-6; 3], [true, true, false]).unwrap();
            let mut rng = 7u64;
            let mut t = 0;
            for _ in 0..50 {
                t += 20_000_000 + (lcg(&mut rng) * 3e6) as i64;
                k.observe(&Observation::at(t, [lcg(&mut rng), lcg(&mut rng), 0.3]));
            }
            let mut out = [[0.0; 3]; 6];
            let mut scratch = [[0.0; 3]; 6];
            assert!(k.predict(t + 5_000_000, T, &mut out));
            for (i, o) in out.iter().enumerate() {
                let one = k.predict_at(t + 5_000_000, T, i, &mut scratch).unwrap();
                assert_eq!(
                    one.map(f64::to_bits),
                    o.map(f64::to_bits),
                    "order {order} i {i}"
                );
            }
        }
    }
}
