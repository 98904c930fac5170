//! A static contour as a map over the path (issue 31): each observation placed at the
//! reference's position along its path at the observation's instant, averaged per bin, and
//! read back at the positions the reference will have over the horizon.
//!
//! What a sensor reports of a contour that does not move is a function of *where* along the
//! path the tool is, not of time: the Fig. 5 arc passes over the same cable again and again,
//! and every sample taken at the same place averages the noise. The map is a row of bins of
//! width `h` along the path coordinate `s` (the reference's own, [`crate::reference::Reference::path_position`]),
//! each holding the weighted mean of the coordinates observed around it (an observation at
//! `s` is split between the two bins around it, weights `1 − f` and `f`). The prediction at a
//! horizon instant is a local linear fit of the bins around the reference's `s` there (one to
//! [`PathMap::MAX_HALF_WIDTH`] bins each side, only between data on both sides: wider where
//! the map is thin, and as wide as the sensor's declared noise allows where it is full — the
//! intersection of confidence intervals, [`PathMap::ICI_GAMMA`]), blended with the temporal
//! `fallback`'s by the observation weight the fit rests on (the map alone from
//! [`PathMap::FULL_WEIGHT`] on: the desired values do not jump where the map begins);
//! elsewhere (the first pass, a reference without a path coordinate, a position outside the
//! map) the fallback predicts — except up to [`PathMap::MAX_BEYOND`] past the edge of what has
//! been seen where the same horizon comes back into the map (a reversal at the path's end),
//! which reads the edge's fit continued. O(1) per observation and per horizon
//! instant, nothing allocated after construction.
//!
//! A camera's look-ahead rows (Sect. IV-C) go into the same map, each where it lies on the
//! path (the reference's path coordinate at the row's instant,
//! [`Observation::ahead_path_m`]): on the first pass the map is read ahead of the tool
//! between the rows, and after a reversal it still holds what the rows saw on the way out.
//!
//! For a contour that moves from pass to pass the map is wrong: it is a predictor for users
//! who know their contour is static (the coordinates are the law's, relative to the reference:
//! `laws/desired/frame.rs`).

use super::{Coords, Predictor};
use crate::error::{Error, Result};
use crate::sensing::Observation;

/// What a [`PathMap`] has seen, to keep after a run and start the next run on the same part
/// from ([`PathMap::state`], [`PathMap::start_from`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MapState {
    /// Width of a bin, m.
    pub bin_m: f64,
    /// Path coordinate of bin 0, m.
    pub origin_m: f64,
    /// The lowest and highest path coordinate observed, m.
    pub seen_m: (f64, f64),
    /// The bins holding anything: `(index, observation weight, weighted mean)` per component.
    pub bins: Vec<(usize, Coords, Coords)>,
}

impl MapState {
    /// Whether it can be the contents of a map of `bins` bins: the origin and the observed
    /// range finite (the lowest first), the bins in rising index order within the map (none
    /// twice), their weights finite and not negative, their means finite within 10 m.
    pub fn check(&self, bins: usize) -> Result<()> {
        let bad = |field: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidValue {
                field,
                value,
                reason,
            })
        };
        if !self.origin_m.is_finite() {
            return bad("map origin_m", self.origin_m, "must be finite");
        }
        let (lo, hi) = self.seen_m;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return bad("map seen_m", lo, "must be finite, lowest first");
        }
        let mut last = None;
        for (b, w, m) in &self.bins {
            if *b >= bins {
                return bad("map bin index", *b as f64, "beyond the map's bins");
            }
            if last.is_some_and(|l| *b <= l) {
                return bad(
                    "map bin index",
                    *b as f64,
                    "the bins must come in rising index order, none given twice",
                );
            }
            last = Some(*b);
            if let Some(v) = w.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return bad("map weight", *v, "must be finite and not negative");
            }
            if let Some(v) = m.iter().find(|v| !(v.is_finite() && v.abs() <= 10.0)) {
                return bad(
                    "map mean",
                    *v,
                    "object coordinates must be finite, within 10 m",
                );
            }
        }
        Ok(())
    }
}

/// The bins the widest reading reaches ([`PathMap::MAX_HALF_WIDTH`] on each side of its
/// position).
const SPAN: usize = 2 * PathMap::MAX_HALF_WIDTH;

/// How one reading of a component weighs the bins' means: bin `first + n` by `w[n]`.
#[derive(Debug, Clone, Copy, Default)]
struct Kernel {
    first: i64,
    w: [f64; SPAN],
}

/// Eq. 15's weights of the horizon whose command weight a map limits
/// ([`Predictor::limit_command_gain`]), with what it needs to do so without allocating.
struct CommandLimit {
    /// One row per joint (distinct rows only), each `horizon` long.
    rows: Vec<Vec<f64>>,
    /// The limit, at least the map's [`Predictor::observation_gain`] (checked).
    limit: f64,
    /// Per horizon instant and component: the kernel of the last reading.
    kernels: Vec<[Kernel; 3]>,
    /// Per horizon instant: the map's share of the prediction (0 where the fallback's).
    blend: Vec<f64>,
    /// A row's weights of the fallback's predictions, `c_i·(1 − blend_i)`.
    fallback_row: Vec<f64>,
    /// A row's weights of the horizon instants at the level tried, and the fit's coefficients
    /// on the basis.
    level: Vec<f64>,
    values: Vec<f64>,
    /// Per row: the weight at the finer level and at the coarser level tried.
    finer: Vec<f64>,
    coarse: Vec<f64>,
    /// The degrees of the coarser levels ([`DEGREES`] below the horizon's length).
    degrees: Vec<usize>,
    /// An orthonormal basis of the polynomials `t, t², …` over the instants `1..n`
    /// (`t = i/(n − 1)`), one column after the other.
    basis: Vec<f64>,
    /// Per row and level, the row's weights of the coarsened horizon's instants.
    coefficients: Vec<f64>,
    /// A row's combined weight of each bin's mean (zero between uses), and the bins touched.
    acc: Vec<f64>,
    touched: Vec<usize>,
    /// Cycles whose horizon was smoothed, the cycles limited, and the largest weight of a
    /// command before the limit ([`PathMap::limit_report`]).
    smoothed: u64,
    cycles: u64,
    peak: f64,
}

/// A static contour mapped over the path coordinate, with a temporal fallback.
pub struct PathMap {
    bin_m: f64,
    /// Path coordinate of bin 0 (set by the first observation: the map is centred on it).
    origin: Option<f64>,
    weight: Vec<Coords>,
    sum: Vec<Coords>,
    /// Each bin's sum of squared observation weights (a bin mean's variance is the noise
    /// variance times this over the weight squared).
    square: Vec<Coords>,
    /// The observations' noise variance per component, m² (the sensor's declared noise).
    noise_var: Coords,
    measured: [bool; 3],
    /// The reference's path coordinate at the horizon's instants (NaN: none).
    path: Vec<f64>,
    /// Whether the last prediction of each horizon instant read the map.
    mapped: Vec<bool>,
    /// The lowest and highest path coordinate observed: the map is read only between them
    /// (a bin holds what was seen up to a bin away, which is not yet seen there).
    seen: Option<(f64, f64)>,
    fallback: Box<dyn Predictor>,
    /// What a run starts from (a map saved by an earlier run on the same part).
    prior: Option<MapState>,
    /// The limit on the command's weight of the observations, if one was set.
    command_limit: Option<CommandLimit>,
}

impl PathMap {
    /// The map predicts alone where its reading rests on this much observation weight (one
    /// observation splits a weight of 1 between two bins), blended with the fallback below.
    pub const FULL_WEIGHT: f64 = 2.0;
    /// Widest half-width of the reading's kernel, bins.
    pub const MAX_HALF_WIDTH: usize = 3;
    /// The farthest past the edge of what has been seen that the map reads a horizon instant
    /// from which the reference turns back into the map, bins (its fit at the edge continued).
    pub const MAX_BEYOND: f64 = 1.0;
    /// Half-width of the ICI rule's confidence intervals, standard deviations of the fit.
    pub const ICI_GAMMA: f64 = 2.0;
    /// The most a reading of the map weighs the observations, summed over them (a local linear
    /// fit weighs the bins' means by weights summing to 1, some negative where the data lie
    /// unevenly; each mean weighs its observations by positive weights summing to 1). Fits above
    /// it are not used. The largest measured on the accuracy suite's 17 families and the
    /// static-contour experiments was 1.31 (1.44 with a camera's look-ahead rows in the map):
    /// the cap never bound there.
    pub const MAX_READ_GAIN: f64 = 2.0;

    /// A map of `bins` bins of `bin_m` over the path, predicting up to `horizon` instants, for
    /// the `measured` components observed with noise variance `noise_var` (m², the sensor's
    /// declared noise: it sets how widely the map smooths); `fallback` predicts where the map
    /// has nothing.
    pub fn new(
        bin_m: f64,
        bins: usize,
        horizon: usize,
        measured: [bool; 3],
        noise_var: Coords,
        fallback: Box<dyn Predictor>,
    ) -> Result<Self> {
        if !(bin_m.is_finite() && bin_m > 0.0) {
            return Err(Error::InvalidValue {
                field: "map_bin_m",
                value: bin_m,
                reason: "must be positive",
            });
        }
        if let Some(v) = noise_var.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::InvalidValue {
                field: "map noise variance",
                value: *v,
                reason: "must be finite and not negative",
            });
        }
        if bins < 2 {
            return Err(Error::InvalidValue {
                field: "map bins",
                value: bins as f64,
                reason: "at least 2",
            });
        }
        Ok(PathMap {
            bin_m,
            origin: None,
            weight: vec![[0.0; 3]; bins],
            sum: vec![[0.0; 3]; bins],
            square: vec![[0.0; 3]; bins],
            noise_var,
            measured,
            path: vec![f64::NAN; horizon.max(1)],
            mapped: vec![false; horizon.max(1)],
            seen: None,
            fallback,
            prior: None,
            command_limit: None,
        })
    }

    /// With a command limit ([`Predictor::limit_command_gain`]), over the cycles since it was
    /// set: how many smoothed the horizon to keep within it, out of how many predicted the
    /// whole horizon, and the largest weight of a command before the limit. `None` without a
    /// limit.
    pub fn limit_report(&self) -> Option<(u64, u64, f64)> {
        self.command_limit
            .as_ref()
            .map(|l| (l.smoothed, l.cycles, l.peak))
    }

    /// What the map holds, `None` before it has seen anything.
    pub fn state(&self) -> Option<MapState> {
        let (origin_m, seen_m) = (self.origin?, self.seen?);
        let bins = (0..self.weight.len())
            .filter(|&b| self.weight[b].iter().any(|w| *w > 0.0))
            .map(|b| {
                let (w, s) = (self.weight[b], self.sum[b]);
                let mean = std::array::from_fn(|c| if w[c] > 0.0 { s[c] / w[c] } else { 0.0 });
                (b, w, mean)
            })
            .collect();
        Some(MapState {
            bin_m: self.bin_m,
            origin_m,
            seen_m,
            bins,
        })
    }

    /// Every run from now on starts from `prior` (a [`PathMap::state`] of an earlier run on
    /// the same part and reference path): refused unless its bins are this map's width and it
    /// passes [`MapState::check`] for this map.
    pub fn start_from(&mut self, prior: MapState) -> Result<()> {
        if prior.bin_m != self.bin_m {
            return Err(Error::InvalidValue {
                field: "map bin_m",
                value: prior.bin_m,
                reason: "must be the law's map_bin_m",
            });
        }
        prior.check(self.weight.len())?;
        self.prior = Some(prior);
        self.reset();
        Ok(())
    }

    /// The bin below `s` and the fraction towards the next, if both are in the map.
    fn locate(&self, s: f64) -> Option<(usize, f64)> {
        let x = (s - self.origin?) / self.bin_m;
        let i = x.floor();
        (x.is_finite() && i >= 0.0 && (i as usize) + 1 < self.weight.len())
            .then_some((i as usize, x - i))
    }

    /// Adds the coordinate `v` of component `c` observed at `s`, split between the two bins
    /// around it (nothing outside the map, or at a NaN `s`).
    fn add(&mut self, s: f64, c: usize, v: f64) {
        let Some((i, f)) = self.locate(s) else {
            return;
        };
        self.seen = Some(self.seen.map_or((s, s), |(lo, hi)| (lo.min(s), hi.max(s))));
        self.weight[i][c] += 1.0 - f;
        self.sum[i][c] += (1.0 - f) * v;
        self.square[i][c] += (1.0 - f) * (1.0 - f);
        self.weight[i + 1][c] += f;
        self.sum[i + 1][c] += f * v;
        self.square[i + 1][c] += f * f;
    }

    /// The mapped coordinates at `s` and the observation weight they rest on: a local linear
    /// fit of the bins' means around `s` (bin `j` sits at `origin + j·h`) under a triangular
    /// kernel of half-width `R` bins, `R` chosen by the intersection of confidence intervals
    /// (Katkovnik's ICI rule) from the declared noise: the fits for `R = 1` (the interpolation
    /// between the two bins around `s`), 2, … up to [`PathMap::MAX_HALF_WIDTH`] each give an
    /// interval `a_R ± Γ·σ_R` (`σ_R` the fit's standard deviation from the noise variance and
    /// the bins' weights, `Γ` = [`PathMap::ICI_GAMMA`]); the widest `R` whose interval still
    /// meets all the narrower ones is read. Where the contour is smooth for its noise the map
    /// averages widely (a smooth reading, which the feedforward does not amplify), at a corner
    /// or a step the wide fits leave the narrow ones' intervals and it keeps to the nearest
    /// bins. `None` where it holds nothing on one side of `s`.
    ///
    /// `beyond` (bins) evaluates the fit that far from `s` (the edge of what has been seen, for
    /// a reference that turns back just past it: [`PathMap::MAX_BEYOND`]); 0 reads at `s`.
    ///
    /// `kernel[c]` receives how the reading of component `c` weighs the bins' means.
    fn read(&self, s: f64, beyond: f64, kernel: &mut [Kernel; 3]) -> Option<(Coords, f64)> {
        let (lo, hi) = self.seen?;
        if !(lo..=hi).contains(&s) {
            return None;
        }
        let x = (s - self.origin?) / self.bin_m;
        if !x.is_finite() || x < 0.0 || x + 1.0 >= self.weight.len() as f64 {
            return None;
        }
        let i0 = x.floor() as i64;
        let mut o = [0.0; 3];
        let mut held = f64::INFINITY;
        for c in (0..3).filter(|&c| self.measured[c]) {
            // The bins the widest kernel reaches, loaded once: bin `i0 − MAX + 1 + n` at offset
            // `d[n]` from `s`, its weight, weighted sum and squared weights (zero outside).
            let (mut d, mut bw, mut bs, mut bq) =
                ([0.0; SPAN], [0.0; SPAN], [0.0; SPAN], [0.0; SPAN]);
            for n in 0..SPAN {
                let j = i0 - Self::MAX_HALF_WIDTH as i64 + 1 + n as i64;
                d[n] = j as f64 - x;
                if let Some(b) = usize::try_from(j).ok().filter(|&b| b < self.weight.len()) {
                    (bw[n], bs[n], bq[n]) = (self.weight[b][c], self.sum[b][c], self.square[b][c]);
                }
            }
            let mut fit = None;
            // The chosen fit's weights of the bins' means, times its `det`.
            let (mut chosen, mut chosen_det) = ([0.0; SPAN], 1.0);
            // The intersection of the confidence intervals of the fits so far.
            let (mut lower, mut upper) = (f64::NEG_INFINITY, f64::INFINITY);
            for r in 1..=Self::MAX_HALF_WIDTH {
                let (mut s0, mut s1, mut s2, mut t0, mut t1) = (0.0, 0.0, 0.0, 0.0, 0.0);
                let (mut behind, mut ahead) = (0.0, 0.0);
                // Each bin's kernel weight and its kernel² × squared weights, for the fit's
                // weights and variance below.
                let span = (Self::MAX_HALF_WIDTH - r)..(Self::MAX_HALF_WIDTH + r);
                let (mut kw, mut kq) = ([0.0; SPAN], [0.0; SPAN]);
                for n in span.clone() {
                    let k = (1.0 - d[n].abs() / r as f64).max(0.0);
                    let (w, sum) = (k * bw[n], k * bs[n]);
                    (kw[n], kq[n]) = (w, k * k * bq[n]);
                    if d[n] <= 0.0 {
                        behind += w;
                    } else {
                        ahead += w;
                    }
                    s0 += w;
                    s1 += w * d[n];
                    s2 += w * d[n] * d[n];
                    t0 += sum;
                    t1 += sum * d[n];
                }
                // Data on both sides of `s`: the map interpolates, never extrapolates (at the
                // edge of what has been seen, on the first pass, the fallback predicts).
                let det = s0 * s2 - s1 * s1;
                if behind > 0.0 && ahead > 0.0 && det > 1e-12 * s0 * s0 {
                    // The fit weighs bin j's mean by k_j·w_j·g(d_j)/det (summing to 1), at
                    // `beyond` = e bins from `s` g(d) = s2 − s1·d + e·(s0·d − s1); a fit that
                    // weighs them by more than MAX_READ_GAIN in all is not used (the
                    // certificate's bound, [`PathMap::observation_gain`]). Its variance: each
                    // observation's weight in it is k_j·α·g(d_j)/det.
                    let (mut l1, mut var, mut kg) = (0.0, 0.0, [0.0; SPAN]);
                    for n in span {
                        let g = s2 - s1 * d[n] + beyond * (s0 * d[n] - s1);
                        kg[n] = kw[n] * g;
                        l1 += kg[n].abs();
                        var += g.powi(2) * kq[n];
                    }
                    if l1 > Self::MAX_READ_GAIN * det {
                        continue;
                    }
                    let a = (s2 * t0 - s1 * t1 + beyond * (s0 * t1 - s1 * t0)) / det;
                    let var = var * self.noise_var[c] / (det * det);
                    // Where the map is thin it widens at least until it holds FULL_WEIGHT
                    // (the widest thin fit is read if none holds that much); from there on
                    // the intervals decide.
                    if s0 < Self::FULL_WEIGHT {
                        fit = Some((a, s0));
                        (chosen, chosen_det) = (kg, det);
                        continue;
                    }
                    let half = Self::ICI_GAMMA * var.sqrt();
                    lower = lower.max(a - half);
                    upper = upper.min(a + half);
                    if lower > upper {
                        break;
                    }
                    fit = Some((a, s0));
                    (chosen, chosen_det) = (kg, det);
                }
            }
            let (a, w) = fit?;
            kernel[c] = Kernel {
                first: i0 - Self::MAX_HALF_WIDTH as i64 + 1,
                w: chosen.map(|v| v / chosen_det),
            };
            o[c] = a;
            held = held.min(w);
        }
        held.is_finite().then_some((o, held))
    }
}

impl Predictor for PathMap {
    fn name(&self) -> &str {
        "path-map"
    }

    fn reset(&mut self) {
        self.origin = None;
        self.seen = None;
        self.weight.fill([0.0; 3]);
        self.sum.fill([0.0; 3]);
        self.square.fill([0.0; 3]);
        self.path.fill(f64::NAN);
        self.mapped.fill(false);
        self.fallback.reset();
        if let Some(p) = &self.prior {
            self.origin = Some(p.origin_m);
            self.seen = Some(p.seen_m);
            for &(b, w, m) in &p.bins {
                self.weight[b] = w;
                self.sum[b] = std::array::from_fn(|c| w[c] * m[c]);
                // A saved map keeps the weights, not their squares: taken as whole
                // observations, which overstates a bin's variance (by 1.5× for observations
                // that fall evenly between the bins, more where they fall near one).
                self.square[b] = w;
            }
        }
    }

    fn map_state(&self) -> Option<MapState> {
        self.state()
    }

    fn load_map(&mut self, prior: &MapState) -> Result<bool> {
        self.start_from(prior.clone()).map(|()| true)
    }

    fn observe(&mut self, obs: &Observation) {
        self.fallback.observe(obs);
        if !obs.path_m.is_finite() {
            return;
        }
        let half = (self.weight.len() / 2) as f64 * self.bin_m;
        self.origin.get_or_insert(obs.path_m - half);
        let measured = self.measured;
        for c in (0..3).filter(|&c| measured[c]) {
            self.add(obs.path_m, c, obs.o[c]);
        }
        // Look-ahead rows: the first measured component where each row lies on the path.
        if let Some(c) = self.measured.iter().position(|&m| m) {
            for n in 0..obs.ahead_len {
                self.add(obs.ahead_path_m[n], c, obs.ahead_o[n]);
            }
        }
    }

    fn uses_path(&self) -> bool {
        true
    }

    fn own_prediction(&self, i: usize) -> bool {
        self.mapped.get(i).copied().unwrap_or(false)
    }

    /// Each predicted value blends the fallback's and a reading of the map (weights in [0, 1]
    /// that depend on where observations were taken), the reading one of up to
    /// [`PathMap::MAX_HALF_WIDTH`] linear fits (which one, the ICI rule chooses from the
    /// values: a switch among linear maps, each bounded): at most the larger of the fallback's
    /// bound and [`PathMap::MAX_READ_GAIN`]; none without the fallback's.
    fn observation_gain(&self) -> Option<f64> {
        self.fallback
            .observation_gain()
            .map(|b| b.max(Self::MAX_READ_GAIN))
    }

    fn set_path(&mut self, path_m: &[f64]) {
        let n = path_m.len().min(self.path.len());
        self.path[..n].copy_from_slice(&path_m[..n]);
        self.path[n..].fill(f64::NAN);
    }

    fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
        let have = self.fallback.predict(t0_ns, dt_ns, out);
        let mut mapped = false;
        self.mapped.fill(false);
        // Whether a later instant of the horizon lies within what has been seen: then an
        // instant just past its edge is where the reference turns back (a reversal at the
        // path's end), not new ground, and the map reads it as its fit at the edge continues.
        let mut returns = false;
        // A limit on the command's weight applies to a whole horizon (the command is formed
        // from it), not to a prediction of one instant for the supervisor.
        let whole = out.len() == self.path.len();
        let mut kernel = [Kernel::default(); 3];
        for (i, o) in out.iter_mut().enumerate().rev() {
            let s = self.path.get(i).copied().unwrap_or(f64::NAN);
            let mut reading = self.read(s, 0.0, &mut kernel);
            if let (None, true, Some((lo, hi))) = (reading, returns, self.seen) {
                let edge = s.clamp(lo, hi);
                let beyond = (s - edge) / self.bin_m;
                if beyond.abs() <= Self::MAX_BEYOND {
                    reading = self.read(edge, beyond, &mut kernel);
                }
            }
            returns |= self.seen.is_some_and(|(lo, hi)| (lo..=hi).contains(&s));
            if let Some(l) = self.command_limit.as_mut().filter(|_| whole) {
                l.blend[i] = 0.0;
                l.kernels[i] = kernel;
            }
            let Some((m, w)) = reading else {
                continue;
            };
            if let Some(f) = self.mapped.get_mut(i) {
                *f = true;
            }
            // Without a temporal prediction yet the map stands alone.
            let a = if have {
                (w / Self::FULL_WEIGHT).min(1.0)
            } else {
                1.0
            };
            if have {
                for c in 0..3 {
                    o[c] += a * (m[c] - o[c]);
                }
            } else {
                *o = m;
            }
            if let Some(l) = self.command_limit.as_mut().filter(|_| whole) {
                l.blend[i] = a;
            }
            mapped = true;
        }
        if mapped && !have {
            // A loaded map before the first observation: the instants it does not hold take
            // its nearest reading before them (after them where none is before), not what the
            // buffer held.
            let first = self.mapped.iter().position(|&m| m).unwrap_or(0);
            let mut last = out[first];
            for (i, o) in out.iter_mut().enumerate() {
                if self.mapped.get(i).copied().unwrap_or(false) {
                    last = *o;
                } else {
                    *o = last;
                }
            }
        }
        if whole && (have || mapped) {
            self.limit_horizon(out);
        }
        have || mapped
    }

    fn command_gain(&self, c: &[f64]) -> Option<f64> {
        let plain = self.observation_gain()? * c.iter().map(|v| v.abs()).sum::<f64>();
        Some(match &self.command_limit {
            Some(l) if l.rows.iter().any(|r| r.as_slice() == c) => plain.min(l.limit),
            _ => plain,
        })
    }

    /// Takes the limit where the map can bound its commands: its fallback bounds its own
    /// predictions ([`Predictor::observation_gain`]; else no limit makes a bound, and none is
    /// taken). Refused: a row of another length than the horizon, one that does not sum to 1,
    /// or a limit below the map's observation gain (what the current prediction alone may
    /// weigh: no horizon would meet it) or not finite.
    fn limit_command_gain(&mut self, rows: &[Vec<f64>], limit: f64) -> Result<bool> {
        let bad = |field: &'static str, value: f64, reason: &'static str| {
            Err(Error::InvalidValue {
                field,
                value,
                reason,
            })
        };
        if !limit.is_finite() {
            return bad("map command limit", limit, "must be finite");
        }
        let n = self.path.len();
        for r in rows {
            if r.len() != n {
                return bad(
                    "map command weights",
                    r.len() as f64,
                    "one weight per horizon instant",
                );
            }
            let sum: f64 = r.iter().sum();
            if !((sum - 1.0).abs() <= 1e-9 && r.iter().all(|v| v.is_finite())) {
                return bad(
                    "map command weights",
                    sum,
                    "eq. 15's weights of the horizon sum to 1",
                );
            }
        }
        let Some(own) = self.observation_gain() else {
            return Ok(false);
        };
        if limit < own {
            return Err(Error::InvalidValue {
                field: "map command limit",
                value: limit,
                reason: "must be at least what the map's current prediction alone may weigh the observations (its observation gain, 2 with a hold where it has nothing): below it no horizon meets the limit",
            });
        }
        let mut distinct: Vec<Vec<f64>> = Vec::new();
        for r in rows {
            if !distinct.contains(r) {
                distinct.push(r.clone());
            }
        }
        let (degrees, basis, coefficients) = coarsening(&distinct, n);
        self.command_limit = Some(CommandLimit {
            degrees,
            basis,
            coefficients,
            finer: vec![0.0; distinct.len()],
            coarse: vec![0.0; distinct.len()],
            rows: distinct,
            limit,
            kernels: vec![[Kernel::default(); 3]; n],
            blend: vec![0.0; n],
            fallback_row: vec![0.0; n],
            level: vec![0.0; n],
            values: vec![0.0; DEGREES[0]],
            acc: vec![0.0; self.weight.len()],
            touched: Vec::with_capacity(n * SPAN),
            smoothed: 0,
            cycles: 0,
            peak: 0.0,
        });
        Ok(true)
    }
}

impl PathMap {
    /// The command limit at run time. Per measured component and row `c` of eq. 15's weights,
    /// the weight `W` with which the command `Σ_i c_i·x̂(k+i)` rests on the observations is
    /// bounded from this cycle's readings: the fallback's share through its own
    /// [`Predictor::command_gain`] of the weights `c_i·(1 − a_i)`, each bin's mean by
    /// `|Σ_i c_i·a_i·K_i(b)|` (a bin's mean weighs its observations by positive weights summing
    /// to 1). Where the largest exceeds the limit `L`, the horizon is smoothed: replaced by its
    /// least-squares fit by a polynomial through the current value, of the highest degree in
    /// [`DEGREES`] whose command is within `L` (the command of the fitted horizon `T_d·x̂` is
    /// `(T_dᵀ·c)·x̂`, another weighting of the same predictions, summing to 1, and a smooth one:
    /// eq. 15's alternating gains cancel on a polynomial of low degree), blended with the next
    /// finer fit (or the horizon itself) so that the weight is `L` (a convex blend of two
    /// commands weighs the observations at most by the blend of their weights). Degree 0 holds
    /// the current value, which weighs them at most by the map's observation gain, below `L`:
    /// a level always fits. What the fits are made of is fixed by the rows and the horizon
    /// (computed once, [`coarsening`]); per cycle only their weights and the fit itself.
    fn limit_horizon(&mut self, out: &mut [Coords]) {
        let Some(mut l) = self.command_limit.take() else {
            return;
        };
        l.cycles += 1;
        let n = out.len();
        let mut smoothed = false;
        for c in (0..3).filter(|&c| self.measured[c]) {
            // The horizon as predicted.
            for r in 0..l.rows.len() {
                l.level[..n].copy_from_slice(&l.rows[r][..n]);
                l.finer[r] = l.weight_of(&*self.fallback, c, n);
                l.peak = l.peak.max(l.finer[r]);
            }
            if l.finer.iter().all(|&w| w <= l.limit) {
                continue;
            }
            for level in 0..l.degrees.len() {
                for r in 0..l.rows.len() {
                    let o = (r * l.degrees.len() + level) * n;
                    let (lv, coefs) = (&mut l.level, &l.coefficients);
                    lv[..n].copy_from_slice(&coefs[o..o + n]);
                    l.coarse[r] = l.weight_of(&*self.fallback, c, n);
                }
                let peak = l.coarse.iter().copied().fold(0.0, f64::max);
                if peak > l.limit && l.degrees[level] > 0 {
                    l.finer.copy_from_slice(&l.coarse);
                    continue;
                }
                // The blend `λ` of the finer level that keeps every row within L.
                let mut lambda = 1.0f64;
                for r in 0..l.rows.len() {
                    let (wc, wf) = (l.coarse[r], l.finer[r]);
                    if wf > l.limit {
                        lambda = lambda.min(((l.limit - wc) / (wf - wc)).clamp(0.0, 1.0));
                    }
                }
                let coarse_d = l.degrees[level];
                let fine_d = if level == 0 {
                    usize::MAX
                } else {
                    l.degrees[level - 1]
                };
                let x0 = out[0][c];
                // The projections' coefficients on the orthonormal basis (nested by degree).
                let m = n - 1;
                let dmax = l.basis.len() / m.max(1);
                for (jb, a) in l.values[..dmax].iter_mut().enumerate() {
                    let u = &l.basis[jb * m..(jb + 1) * m];
                    *a = (1..n).map(|i| u[i - 1] * (out[i][c] - x0)).sum();
                }
                for i in 1..n {
                    let proj = |d: usize| -> f64 {
                        (0..d.min(dmax))
                            .map(|jb| l.values[jb] * l.basis[jb * m + i - 1])
                            .sum::<f64>()
                    };
                    let coarse = x0 + proj(coarse_d);
                    let fine = if fine_d == usize::MAX {
                        out[i][c]
                    } else {
                        x0 + proj(fine_d)
                    };
                    out[i][c] = coarse + lambda * (fine - coarse);
                }
                smoothed = true;
                break;
            }
        }
        l.smoothed += u64::from(smoothed);
        self.command_limit = Some(l);
    }
}

/// The polynomial degrees a limited horizon is smoothed to, in order (its least-squares fit
/// through the current value by a polynomial of that degree, over the instants after it; 0:
/// the current value held). Those not below the horizon's length less one are skipped.
const DEGREES: [usize; 7] = [8, 6, 4, 3, 2, 1, 0];

/// The coarsening of a horizon of `n` instants for `rows`: the degrees used, the orthonormal
/// basis (columns of `n − 1`), and per row and degree the weights `T_dᵀ·c` of the horizon's
/// instants in the command of the coarsened horizon `T_d·x̂` (summing to 1).
fn coarsening(rows: &[Vec<f64>], n: usize) -> (Vec<usize>, Vec<f64>, Vec<f64>) {
    let m = n.saturating_sub(1);
    let degrees: Vec<usize> = DEGREES
        .iter()
        .copied()
        .filter(|&d| d < m || d == 0)
        .collect();
    let dmax = degrees.first().copied().unwrap_or(0);
    let mut basis = vec![0.0; dmax * m];
    for j in 0..dmax {
        let mut u: Vec<f64> = (1..n)
            .map(|i| (i as f64 / m as f64).powi(j as i32 + 1))
            .collect();
        for k in 0..j {
            let prev = &basis[k * m..(k + 1) * m];
            let dot: f64 = u.iter().zip(prev).map(|(a, b)| a * b).sum();
            for (a, b) in u.iter_mut().zip(prev) {
                *a -= dot * b;
            }
        }
        let norm = u.iter().map(|a| a * a).sum::<f64>().sqrt();
        for (dst, a) in basis[j * m..(j + 1) * m].iter_mut().zip(&u) {
            *dst = a / norm;
        }
    }
    let mut coefficients = Vec::with_capacity(rows.len() * degrees.len() * n);
    for row in rows {
        for &d in &degrees {
            let mut t = vec![0.0; n];
            for j in 0..d {
                let u = &basis[j * m..(j + 1) * m];
                let dot: f64 = (1..n).map(|i| u[i - 1] * row[i]).sum();
                for i in 1..n {
                    t[i] += dot * u[i - 1];
                }
            }
            t[0] = 1.0 - t[1..].iter().sum::<f64>();
            coefficients.extend_from_slice(&t);
        }
    }
    (degrees, basis, coefficients)
}

impl CommandLimit {
    /// The weight of the observations, summed over them, in the command `Σ_i level_i·x̂(k+i)`
    /// of component `c`: the fallback's share through its command gain, the bins' by their
    /// combined weights.
    fn weight_of(&mut self, fallback: &dyn Predictor, c: usize, n: usize) -> f64 {
        for i in 0..n {
            self.fallback_row[i] = self.level[i] * (1.0 - self.blend[i]);
        }
        let mut total = fallback
            .command_gain(&self.fallback_row[..n])
            .unwrap_or(f64::INFINITY);
        for i in (0..n).filter(|&i| self.blend[i] > 0.0 && self.level[i] != 0.0) {
            let k = &self.kernels[i][c];
            let f = self.level[i] * self.blend[i];
            for (m, w) in k.w.iter().enumerate() {
                let b = k.first + m as i64;
                if *w != 0.0 && b >= 0 && (b as usize) < self.acc.len() {
                    self.acc[b as usize] += f * w;
                    self.touched.push(b as usize);
                }
            }
        }
        for &b in &self.touched {
            total += self.acc[b].abs();
            self.acc[b] = 0.0;
        }
        self.touched.clear();
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predict::Hold;

    fn map() -> PathMap {
        PathMap::new(
            0.002,
            1024,
            4,
            [true, false, false],
            [4e-8; 3],
            Box::new(Hold::default()),
        )
        .unwrap()
    }

    /// Uniform in [0, 1) from a xorshift state.
    fn uniform(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// `n` path positions of a random walk from 0: steps of `(u − back)·step`, `u` uniform in
    /// [0, 1) (so a share `back` of them turn back).
    fn walk(uniform: &mut dyn FnMut() -> f64, n: usize, back: f64, step: f64) -> Vec<f64> {
        let mut s = 0.0;
        (0..n)
            .map(|_| {
                s += (uniform() - back) * step;
                s
            })
            .collect()
    }

    /// Observation `j` of value `v(j)` at `positions[j]`, into `m`.
    fn observe_at(m: &mut PathMap, positions: &[f64], v: &dyn Fn(usize) -> f64) {
        for (j, &p) in positions.iter().enumerate() {
            let mut o = Observation::at(j as i64, [v(j), 0.0, 0.0]);
            o.path_m = p;
            m.observe(&o);
        }
    }

    /// An observation at path position `s` of the contour `v(s)`, with rows at `rows` ahead.
    fn obs(s: f64, rows: &[f64], v: impl Fn(f64) -> f64) -> Observation {
        let mut o = Observation::at(0, [v(s), 0.0, 0.0]);
        o.path_m = s;
        for (n, &a) in rows.iter().enumerate() {
            o.ahead_path_m[n] = s + a;
            o.ahead_o[n] = v(s + a);
            o.ahead_t_ns[n] = 1;
        }
        o.ahead_len = rows.len();
        o
    }

    /// The bound the certificate takes on the map's word ([`PathMap::observation_gain`]): for
    /// any sequence of positions (a random walk along the path with reversals, thin and dense
    /// stretches), any horizon positions and any values, no predicted value exceeds the bound
    /// times the largest observation (the ℓ∞ gain), and each observation alone (1, the others
    /// 0) is weighed by at most the bound in absolute sum. The reading is linear for a given
    /// choice of kernel widths; the ICI rule chooses them from the values, so linearity is
    /// checked where the choice does not change (impulses and values far below the noise,
    /// where it keeps the widest).
    #[test]
    fn every_reading_weighs_the_observations_by_at_most_its_bound() {
        let mut seed = 0x1234_5678_9abc_def1u64;
        let mut uniform = move || uniform(&mut seed);
        let bound = map().observation_gain().unwrap();
        assert_eq!(bound, PathMap::MAX_READ_GAIN);
        let mut worst = 0.0f64;
        for _ in 0..400 {
            let n = 2 + (uniform() * 56.0) as usize;
            let positions = walk(&mut uniform, n, 0.4, 0.006);
            let s = positions[n - 1];
            let horizon: Vec<f64> = (0..4).map(|_| s + (uniform() - 0.5) * 0.03).collect();
            // The predictions with observation values `v`.
            let predict = |v: &dyn Fn(usize) -> f64| {
                let mut m = map();
                observe_at(&mut m, &positions, v);
                m.set_path(&horizon);
                let mut out = [[0.0; 3]; 4];
                assert!(m.predict(0, 1, &mut out));
                out.map(|o| o[0])
            };
            // Each observation's weight, with impulses far below the noise (the widest fits the
            // data allow, as for the small values below).
            let weights: Vec<[f64; 4]> = (0..n)
                .map(|j| predict(&|m| if m == j { 1e-9 } else { 0.0 }).map(|w| w * 1e9))
                .collect();
            let values: Vec<f64> = (0..n).map(|_| uniform() - 0.5).collect();
            let got = predict(&|m| values[m]);
            let largest = values.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            // Far below the noise (0.2 mm), where the choice of widths is the same for the
            // impulses and the values: linear.
            let small = predict(&|m| values[m] * 1e-9);
            for i in 0..4 {
                let sum: f64 = weights.iter().map(|w| w[i].abs()).sum();
                worst = worst.max(sum);
                assert!(sum <= bound + 1e-9, "horizon {i}: weights {sum}");
                assert!(
                    got[i].abs() <= bound * largest + 1e-12,
                    "horizon {i}: {}",
                    got[i]
                );
                let linear: f64 = weights.iter().zip(&values).map(|(w, v)| w[i] * v).sum();
                assert!(
                    (small[i] - 1e-9 * linear).abs() < 1e-18,
                    "{} vs {linear}",
                    small[i]
                );
            }
        }
        // The readings do weigh more than one observation's worth (the bound is not vacuous);
        // measured 1.46 at most here (1.28 before the ICI rule widened the fits).
        assert!(worst > 1.0, "{worst}");
    }

    /// The limit on a command's weight ([`Predictor::limit_command_gain`], issue 31 item 5):
    /// with eq. 15's weights of a lagging loop's inverse (alternating, `Σ|c_i|` = 39, one joint's
    /// identified on the Fig. 5 cell, rounded), over random observation sequences and horizons that
    /// cross 0.1 to 2.5 bins per cycle, forwards or back, the command `Σ_i c_i·x̂(k+i)` weighs
    /// the observations — each one's weight measured by an impulse — by at most the limit
    /// (what the certificate takes, [`Predictor::command_gain`]). The limit is not idle: the
    /// same configurations without it weigh them by more, up to several times the limit; and
    /// where they do not, the limit changes no prediction.
    #[test]
    fn a_limited_map_keeps_every_command_within_its_limit() {
        const C: [f64; 15] = [
            4.4, -8.4, -1.7, 4.1, 4.6, 1.6, -1.6, -2.8, -1.7, 0.5, 2.1, 1.7, -0.5, -2.4, 1.1,
        ];
        let limit = 4.0;
        let mut seed = 0x0dd_ba11_cafe_f00du64;
        let mut uniform = move || uniform(&mut seed);
        let new_map = |limited: bool| {
            let mut m = PathMap::new(
                0.002,
                1024,
                C.len(),
                [true, false, false],
                [4e-8; 3],
                Box::new(Hold::default()),
            )
            .unwrap();
            if limited {
                assert!(m.limit_command_gain(&[C.to_vec()], limit).unwrap());
            }
            m
        };
        assert_eq!(new_map(true).command_gain(&C), Some(limit));
        let plain = PathMap::MAX_READ_GAIN * C.iter().map(|c| c.abs()).sum::<f64>();
        assert_eq!(new_map(false).command_gain(&C), Some(plain));
        let (mut exceeded, mut within, mut worst_free) = (0, 0, 0.0f64);
        for _ in 0..200 {
            let n = 4 + (uniform() * 60.0) as usize;
            let positions = walk(&mut uniform, n, 0.3, 0.008);
            let s = positions[n - 1];
            let speed = (0.1 + 2.4 * uniform()) * 0.002 * if uniform() < 0.3 { -1.0 } else { 1.0 };
            let start = s + (uniform() - 0.5) * 0.02;
            let horizon: Vec<f64> = (0..C.len()).map(|i| start + speed * i as f64).collect();
            // The horizon, its command for observation values `v`, and whether the limit
            // smoothed it.
            let predict = |limited: bool, v: &dyn Fn(usize) -> f64| {
                let mut m = new_map(limited);
                observe_at(&mut m, &positions, v);
                m.set_path(&horizon);
                let mut out = [[0.0; 3]; C.len()];
                assert!(m.predict(0, 1, &mut out));
                let command: f64 = C.iter().zip(&out).map(|(c, o)| c * o[0]).sum();
                let smoothed = m.limit_report().is_some_and(|(s, _, _)| s > 0);
                (out.map(|o| o[0]), command, smoothed)
            };
            let weight = |limited: bool| -> f64 {
                (0..n)
                    .map(|j| predict(limited, &|m| if m == j { 1e-9 } else { 0.0 }).1 * 1e9)
                    .map(f64::abs)
                    .sum()
            };
            let (limited, free) = (weight(true), weight(false));
            assert!(limited <= limit + 1e-6, "{limited} > {limit} (free {free})");
            worst_free = worst_free.max(free);
            // Values far below the noise, where the smoother chooses its fits as for the
            // impulses (above it the choice, and with it the weight, depends on the values).
            let values: Vec<f64> = (0..n).map(|_| (uniform() - 0.5) * 1e-9).collect();
            let (with, without) = (
                predict(true, &|m| values[m]),
                predict(false, &|m| values[m]),
            );
            if with.2 {
                exceeded += 1;
            } else {
                within += 1;
                assert_eq!(with, without);
            }
        }
        assert!(exceeded >= 20 && within >= 20, "{exceeded} {within}");
        assert!(worst_free > 2.0 * limit, "{worst_free}");
    }

    /// The smoother's choice can go both ways (issue 31 item 1): on a smooth contour seen
    /// through noise the reading averages beyond the two bins around it, and next to a step
    /// it keeps to the nearest bins. Measured here: smooth 0.026 mm RMS (the narrowest fit
    /// that holds FULL_WEIGHT, `ICI_GAMMA` = 0: 0.036 mm); 12 mm from the step 0.07 and
    /// 0.03 mm off (the widest fit, `ICI_GAMMA` → ∞: 0.77 mm, the step smeared over 24 mm).
    #[test]
    fn the_smoother_widens_on_noise_and_narrows_at_a_step() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        // Sum of 12 uniforms − 6: unit variance.
        let mut gauss = move || (0..12).map(|_| uniform(&mut seed)).sum::<f64>() - 6.0;
        let sigma = 2e-4;
        let fill = |v: &dyn Fn(f64) -> f64, noise: f64, gauss: &mut dyn FnMut() -> f64| {
            let mut m = PathMap::new(
                0.008,
                1024,
                1,
                [true, false, false],
                [sigma * sigma; 3],
                Box::new(Hold::default()),
            )
            .unwrap();
            // Five passes over 0.4 m, an observation every 4 mm, each pass shifted by 0.8 mm.
            for pass in 0..5 {
                for k in 0..100 {
                    let s = k as f64 * 0.004 + pass as f64 * 0.0008;
                    let n = noise * gauss();
                    m.observe(&obs(s, &[], |s| v(s) + n));
                }
            }
            m
        };
        // Smooth: a gentle arc, 0.2 mm of noise.
        let arc = |s: f64| 0.01 * (s / 0.4 * std::f64::consts::PI).sin();
        let m = fill(&arc, sigma, &mut gauss);
        let e: Vec<f64> = (0..300)
            .map(|k| 0.05 + k as f64 * 0.001)
            .map(|s| m.read(s, 0.0, &mut Default::default()).unwrap().0[0] - arc(s))
            .collect();
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
        assert!(rms < 3.1e-5, "smooth: {rms:e}");
        // A 5 mm step at 0.2 m, the same noise: 12 mm from it (1.5 bins) the reading is
        // within 10 % of the step of the truth.
        let step = |s: f64| if s < 0.2 { 0.0 } else { 0.005 };
        let m = fill(&step, sigma, &mut gauss);
        for s in [0.188, 0.212] {
            let err = (m.read(s, 0.0, &mut Default::default()).unwrap().0[0] - step(s)).abs();
            assert!(err < 0.1 * 0.005, "{s}: {err:e}");
        }
    }

    /// A map's state started from is what every run begins with (reset keeps it), reads as
    /// the map it came from, and a state that does not fit is refused.
    #[test]
    fn a_map_starts_every_run_from_its_prior() {
        let v = |s: f64| 0.01 + 0.5 * s;
        let mut first = map();
        for k in 0..20 {
            first.observe(&obs(k as f64 * 0.003, &[], v));
        }
        let state = first.state().unwrap();
        let mut next = map();
        assert!(next.state().is_none());
        next.start_from(state.clone()).unwrap();
        next.reset();
        let (a, _) = first.read(0.02, 0.0, &mut Default::default()).unwrap();
        let (b, _) = next.read(0.02, 0.0, &mut Default::default()).unwrap();
        assert!((a[0] - b[0]).abs() < 1e-15, "{a:?} vs {b:?}");
        assert_eq!(next.state().unwrap().bins.len(), state.bins.len());
        let mut other = state.clone();
        other.bin_m = 0.004;
        assert!(map().start_from(other).is_err());
        let mut other = state.clone();
        other.bins[0].0 = 5000;
        assert!(map().start_from(other).is_err());
        let mut other = state;
        other.bins[0].1[0] = -1.0;
        assert!(map().start_from(other).is_err());
    }

    /// A map loaded from an earlier run predicts before the first observation (its fallback
    /// has nothing yet): every instant of the horizon, those past what it holds from its
    /// nearest reading — none is left as the buffer held it.
    #[test]
    fn a_loaded_map_predicts_the_whole_horizon_before_the_first_observation() {
        let v = |s: f64| 0.01 + 0.5 * s;
        let mut first = map();
        for k in 0..20 {
            first.observe(&obs(k as f64 * 0.003, &[], v));
        }
        let mut next = map();
        next.start_from(first.state().unwrap()).unwrap();
        // Two instants in the map, two past its end (0.057 m).
        next.set_path(&[0.04, 0.05, 0.07, 0.08]);
        let mut out = [[f64::NAN; 3]; 4];
        assert!(next.predict(0, 1, &mut out));
        let (last, _) = next.read(0.05, 0.0, &mut Default::default()).unwrap();
        assert!((out[0][0] - v(0.04)).abs() < 1e-9, "{out:?}");
        assert_eq!(out[2][0], last[0]);
        assert_eq!(out[3][0], last[0]);
        assert!(!next.own_prediction(2) && next.own_prediction(1));
        // Nothing mapped and nothing observed: nothing to predict.
        next.set_path(&[0.2; 4]);
        assert!(!next.predict(0, 1, &mut out));
    }

    /// Look-ahead rows are written where they lie on the path: on the first pass the map is
    /// read ahead of the newest observation, between the rows, as a linear contour is; without
    /// rows there is nothing ahead to read.
    #[test]
    fn rows_ahead_fill_the_map_ahead_of_the_tool() {
        let v = |s: f64| 0.01 + 0.5 * s;
        let (mut with, mut without) = (map(), map());
        for k in 0..10 {
            let s = k as f64 * 0.004;
            with.observe(&obs(s, &[0.01, 0.02, 0.03, 0.04], v));
            without.observe(&obs(s, &[], v));
        }
        // The newest observation at 0.036 m; read 20 mm beyond it.
        let (m, w) = with
            .read(0.056, 0.0, &mut Default::default())
            .expect("rows ahead");
        assert!((m[0] - v(0.056)).abs() < 1e-9, "{m:?}");
        assert!(w > 0.0);
        assert!(without.read(0.056, 0.0, &mut Default::default()).is_none());
        // Behind, both read the contour.
        let (m, _) = without.read(0.018, 0.0, &mut Default::default()).unwrap();
        assert!((m[0] - v(0.018)).abs() < 1e-9, "{m:?}");
    }
}
