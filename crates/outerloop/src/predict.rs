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

/// A time-ordered ring of observations (fixed capacity), with linear interpolation.
#[derive(Debug, Clone)]
pub struct Track {
    t: Vec<i64>,
    o: Vec<Coords>,
    len: usize,
}

impl Track {
    /// A track of at most `capacity` observations.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Track {
            t: vec![0; capacity],
            o: vec![[0.0; 3]; capacity],
            len: 0,
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Number of stored observations.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Inserts in time order; the oldest is dropped when full; an equal stamp replaces.
    pub fn insert(&mut self, t: i64, o: Coords) {
        let pos = self.t[..self.len].partition_point(|&x| x < t);
        if pos < self.len && self.t[pos] == t {
            self.o[pos] = o;
            return;
        }
        if self.len == self.t.len() {
            if pos == 0 {
                return; // older than everything kept
            }
            // Drop the oldest: shift left up to the insertion point.
            self.t.copy_within(1..pos, 0);
            self.o.copy_within(1..pos, 0);
            self.t[pos - 1] = t;
            self.o[pos - 1] = o;
            return;
        }
        self.t.copy_within(pos..self.len, pos + 1);
        self.o.copy_within(pos..self.len, pos + 1);
        self.t[pos] = t;
        self.o[pos] = o;
        self.len += 1;
    }

    /// Newest observation.
    pub fn newest(&self) -> Option<(i64, Coords)> {
        (self.len > 0).then(|| (self.t[self.len - 1], self.o[self.len - 1]))
    }

    /// Coordinates at `t`: linear between observations, linear extrapolation from the last two
    /// after the newest, the oldest value before the oldest. `None` when empty.
    pub fn at(&self, t: i64) -> Option<Coords> {
        let n = self.len;
        if n == 0 {
            return None;
        }
        if n == 1 || t <= self.t[0] {
            return Some(self.o[0]).map(|o| if n == 1 { self.o[0] } else { o });
        }
        let i = self.t[..n].partition_point(|&x| x <= t);
        let (a, b) = if i >= n { (n - 2, n - 1) } else { (i - 1, i) };
        let s = (t - self.t[a]) as f64 / (self.t[b] - self.t[a]) as f64;
        Some(std::array::from_fn(|c| {
            self.o[a][c] + s * (self.o[b][c] - self.o[a][c])
        }))
    }
}

/// Most past values `n_p` of [`Extrapolate`].
pub const MAX_NP: usize = 16;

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
        if n_p == 0 || n_p > MAX_NP {
            return Err(Error::InvalidValue {
                field: "n_p",
                value: n_p as f64,
                reason: "must be in 1..=16",
            });
        }
        if cycle_ns <= 0 {
            return Err(Error::InvalidValue {
                field: "cycle_ns",
                value: cycle_ns as f64,
                reason: "must be positive",
            });
        }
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
        let (Some((t_end, _)), Some(t_start)) =
            (track.newest(), (!track.is_empty()).then(|| track.t[0]))
        else {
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
        for j in 0..=self.n_p {
            self.grid[j] = self
                .track
                .at(base - j as i64 * self.cycle_ns)
                .unwrap_or([0.0; 3]);
        }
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
#[derive(Debug, Clone)]
pub struct MotionModel {
    kind: MotionKind,
    forgetting: f64,
    t0: Option<i64>,
    theta: [[f64; 3]; 3],
    p: [[[f64; 3]; 3]; 3],
    count: usize,
}

impl MotionModel {
    /// A model with forgetting factor `λ ∈ (0, 1]` per observation (1: no forgetting).
    pub fn new(kind: MotionKind, forgetting: f64) -> Result<Self> {
        if !(forgetting > 0.0 && forgetting <= 1.0) {
            return Err(Error::InvalidValue {
                field: "forgetting",
                value: forgetting,
                reason: "must be in (0, 1]",
            });
        }
        if let MotionKind::Oscillation { period_s } = kind
            && !(period_s.is_finite() && period_s > 0.0)
        {
            return Err(Error::InvalidValue {
                field: "period_s",
                value: period_s,
                reason: "must be positive",
            });
        }
        let mut m = MotionModel {
            kind,
            forgetting,
            t0: None,
            theta: [[0.0; 3]; 3],
            p: [[[0.0; 3]; 3]; 3],
            count: 0,
        };
        m.reset();
        Ok(m)
    }

    fn dim(&self) -> usize {
        match self.kind {
            MotionKind::Oscillation { .. } => 3,
            _ => 2,
        }
    }

    /// Regressors and the known part of the model at time `t` (s since `t0`), component `c`.
    fn basis(&self, t: f64, c: usize) -> ([f64; 3], f64) {
        match self.kind {
            MotionKind::Conveyor => ([1.0, t, 0.0], 0.0),
            MotionKind::Parabola { gravity } => ([1.0, t, 0.0], 0.5 * gravity[c] * t * t),
            MotionKind::Oscillation { period_s } => {
                let w = std::f64::consts::TAU / period_s;
                ([1.0, (w * t).sin(), (w * t).cos()], 0.0)
            }
        }
    }

    /// Current parameter estimates per component (`[a, b, c]`).
    pub fn parameters(&self) -> [[f64; 3]; 3] {
        self.theta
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
        self.t0 = None;
        self.count = 0;
        self.theta = [[0.0; 3]; 3];
        for c in 0..3 {
            self.p[c] = [[0.0; 3]; 3];
            for d in 0..3 {
                self.p[c][d][d] = 1e6;
            }
        }
    }
    fn observe(&mut self, obs: &Observation) {
        let t0 = *self.t0.get_or_insert(obs.t_ns);
        let t = (obs.t_ns - t0) as f64 * 1e-9;
        let n = self.dim();
        for c in 0..3 {
            let (phi, known) = self.basis(t, c);
            let y = obs.o[c] - known;
            let p = &mut self.p[c];
            // RLS: g = P φ / (λ + φᵀ P φ); θ += g (y − φᵀ θ); P = (P − g φᵀ P) / λ.
            let mut pphi = [0.0; 3];
            for r in 0..n {
                pphi[r] = (0..n).map(|s| p[r][s] * phi[s]).sum();
            }
            let denom = self.forgetting + (0..n).map(|r| phi[r] * pphi[r]).sum::<f64>();
            let err = y - (0..n).map(|r| phi[r] * self.theta[c][r]).sum::<f64>();
            for r in 0..n {
                let g = pphi[r] / denom;
                self.theta[c][r] += g * err;
            }
            let mut next = [[0.0; 3]; 3];
            for r in 0..n {
                for s in 0..n {
                    next[r][s] = (p[r][s] - pphi[r] * pphi[s] / denom) / self.forgetting;
                }
            }
            *p = next;
        }
        self.count += 1;
    }
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let Some(origin) = self.t0 else { return false };
        let n = self.dim();
        for (i, o) in out.iter_mut().enumerate() {
            let t = (t0_ns + i as i64 * dt_ns - origin) as f64 * 1e-9;
            for c in 0..3 {
                let (phi, known) = self.basis(t, c);
                o[c] = known + (0..n).map(|r| phi[r] * self.theta[c][r]).sum::<f64>();
            }
        }
        true
    }
}

/// Predictions of the current instant a [`Supervised`] predictor remembers, cycles.
const SUPERVISED_RING: usize = 64;

/// A model that notices when it is wrong: an a-priori [`MotionModel`] beside a fallback
/// (linear extrapolation, [`Extrapolate`]), each judged by how well it predicted the instants
/// the sensor later saw. Every cycle both predict; their predictions of the current instant
/// `t_k` are remembered, and when an observation of an instant arrives each one's error there
/// enters an exponentially weighted mean square (weight [`Supervised::WEIGHT`] per observation).
/// The model is used while its mean square is at most the fallback's; it hands over when it
/// exceeds [`Supervised::HAND_OVER`] times the fallback's and comes back when it is below it
/// again. It starts on the fallback. The horizon judged is the one the law needs most: from
/// the newest observation to the current instant, the sensing delay. Allocation-free after
/// construction.
pub struct Supervised {
    model: MotionModel,
    fallback: Extrapolate,
    ring_t: [i64; SUPERVISED_RING],
    ring_m: [Coords; SUPERVISED_RING],
    ring_f: [Coords; SUPERVISED_RING],
    head: usize,
    len: usize,
    ms_model: f64,
    ms_fallback: f64,
    judged: usize,
    use_model: bool,
    scratch: Vec<Coords>,
}

impl Supervised {
    /// Weight of each new error in the mean squares.
    pub const WEIGHT: f64 = 0.1;
    /// Ratio of mean squares at which the model hands over to the fallback.
    pub const HAND_OVER: f64 = 1.5;
    /// Errors judged before the model may be used.
    pub const WARM_UP: usize = 10;

    /// `model` supervised against `fallback`, for up to `max_horizon + 1` horizons.
    pub fn new(model: MotionModel, fallback: Extrapolate, max_horizon: usize) -> Self {
        Supervised {
            model,
            fallback,
            ring_t: [0; SUPERVISED_RING],
            ring_m: [[0.0; 3]; SUPERVISED_RING],
            ring_f: [[0.0; 3]; SUPERVISED_RING],
            head: 0,
            len: 0,
            ms_model: 0.0,
            ms_fallback: 0.0,
            judged: 0,
            use_model: false,
            scratch: vec![[0.0; 3]; max_horizon + 1],
        }
    }

    /// Whether the model (not the fallback) predicts now.
    pub fn using_model(&self) -> bool {
        self.use_model
    }

    /// The remembered predictions of instant `t` (linear between cycles), if `t` is covered.
    fn remembered(&self, t: i64) -> Option<(Coords, Coords)> {
        let idx = |back: usize| (self.head + SUPERVISED_RING - 1 - back) % SUPERVISED_RING;
        for back in 0..self.len.saturating_sub(1) {
            let (b, a) = (idx(back), idx(back + 1));
            let (tb, ta) = (self.ring_t[b], self.ring_t[a]);
            if ta <= t && t <= tb && tb > ta {
                let w = (t - ta) as f64 / (tb - ta) as f64;
                let lerp = |x: &Coords, y: &Coords| -> Coords {
                    std::array::from_fn(|c| x[c] + w * (y[c] - x[c]))
                };
                return Some((
                    lerp(&self.ring_m[a], &self.ring_m[b]),
                    lerp(&self.ring_f[a], &self.ring_f[b]),
                ));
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
        self.model.reset();
        self.fallback.reset();
        self.len = 0;
        self.head = 0;
        self.ms_model = 0.0;
        self.ms_fallback = 0.0;
        self.judged = 0;
        self.use_model = false;
    }
    fn observe(&mut self, obs: &Observation) {
        if let Some((m, f)) = self.remembered(obs.t_ns) {
            let sq = |p: &Coords| (0..3).map(|c| (obs.o[c] - p[c]).powi(2)).sum::<f64>();
            let w = if self.judged == 0 { 1.0 } else { Self::WEIGHT };
            self.ms_model += w * (sq(&m) - self.ms_model);
            self.ms_fallback += w * (sq(&f) - self.ms_fallback);
            self.judged += 1;
            if self.judged >= Self::WARM_UP {
                if self.use_model && self.ms_model > Self::HAND_OVER * self.ms_fallback {
                    self.use_model = false;
                } else if !self.use_model && self.ms_model <= self.ms_fallback {
                    self.use_model = true;
                }
            }
        }
        self.model.observe(obs);
        self.fallback.observe(obs);
    }
    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let n = out.len().min(self.scratch.len());
        let have_m = self.model.predict(t0_ns, dt_ns, &mut self.scratch[..n]);
        let have_f = self.fallback.predict(t0_ns, dt_ns, &mut out[..n]);
        if have_m && have_f {
            self.ring_t[self.head] = t0_ns;
            self.ring_m[self.head] = self.scratch[0];
            self.ring_f[self.head] = out[0];
            self.head = (self.head + 1) % SUPERVISED_RING;
            self.len = (self.len + 1).min(SUPERVISED_RING);
        }
        if self.use_model && have_m {
            out[..n].copy_from_slice(&self.scratch[..n]);
        }
        have_f || have_m
    }
}

/// Sect. IV-C: interpolation between the coordinates the sensor saw ahead of the tool (first
/// measured component; the others are held).
#[derive(Debug, Clone, Default)]
pub struct LookAheadPredictor {
    last: Option<Observation>,
    t: [i64; MAX_LOOKAHEAD + 1],
    v: [f64; MAX_LOOKAHEAD + 1],
    n: usize,
}

impl LookAheadPredictor {
    /// Index of the component the look-ahead rows refer to.
    const COMPONENT: usize = 0;
}

impl Predictor for LookAheadPredictor {
    fn name(&self) -> &str {
        "look-ahead"
    }
    fn reset(&mut self) {
        self.last = None;
        self.n = 0;
    }
    fn observe(&mut self, obs: &Observation) {
        self.last = Some(*obs);
        // Centre point plus rows, sorted by time.
        self.n = 0;
        self.t[0] = obs.t_ns;
        self.v[0] = obs.o[Self::COMPONENT];
        self.n = 1;
        for r in 0..obs.ahead_len.min(MAX_LOOKAHEAD) {
            let (t, v) = (obs.ahead_t_ns[r], obs.ahead_o[r]);
            let pos = self.t[..self.n].partition_point(|&x| x < t);
            self.t.copy_within(pos..self.n, pos + 1);
            self.v.copy_within(pos..self.n, pos + 1);
            self.t[pos] = t;
            self.v[pos] = v;
            self.n += 1;
        }
    }
    fn predict(&mut self, t0: i64, dt: i64, out: &mut [Coords]) -> bool {
        let Some(obs) = self.last else { return false };
        let n = self.n;
        for (i, o) in out.iter_mut().enumerate() {
            let t = t0 + i as i64 * dt;
            *o = obs.o;
            o[Self::COMPONENT] = if n == 1 || t <= self.t[0] {
                self.v[0]
            } else if t >= self.t[n - 1] {
                self.v[n - 1]
            } else {
                let j = self.t[..n].partition_point(|&x| x <= t);
                let s = (t - self.t[j - 1]) as f64 / (self.t[j] - self.t[j - 1]) as f64;
                self.v[j - 1] + s * (self.v[j] - self.v[j - 1])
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
        let mut out = [[0.0; 3]; 3];
        let (field, delay) = (20_000_000i64, 30_000_000i64);
        let mut next = 0i64;
        for k in 0..cycles {
            let t = k * T;
            while next + delay <= t {
                p.observe(&Observation::at(next, [f(next as f64 * 1e-9), 0.0, 0.0]));
                next += field;
            }
            p.predict(t, T, &mut out);
        }
        p.using_model()
    }

    #[test]
    fn supervised_model_is_used_only_while_it_predicts_better() {
        let sine = |t: f64| 0.03 * (std::f64::consts::TAU * t / 2.0).sin();
        let model =
            |period_s| MotionModel::new(MotionKind::Oscillation { period_s }, 0.99).unwrap();
        let linear = || Extrapolate::linear(3, T, 2).unwrap();
        // The right period: the model predicts better and takes over.
        let mut p = Supervised::new(model(2.0), linear(), 2);
        assert!(run_supervised(&mut p, sine, 800));
        // A period 30 % off: linear extrapolation stays.
        let mut p = Supervised::new(model(2.6), linear(), 2);
        assert!(!run_supervised(&mut p, sine, 800));
        // A constant speed the oscillation model cannot follow: linear stays.
        let mut p = Supervised::new(model(2.0), linear(), 2);
        assert!(!run_supervised(&mut p, |t| 0.05 * t, 800));
        // After a reset it starts on the fallback again.
        let mut p = Supervised::new(model(2.0), linear(), 2);
        assert!(run_supervised(&mut p, sine, 800));
        p.reset();
        assert!(!p.using_model());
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
}
