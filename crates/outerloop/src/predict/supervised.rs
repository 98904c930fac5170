//! Candidates judged by how well each predicted what the sensor later saw.

use super::{Coords, MAX_CANDIDATES, Predictor};
use crate::error::Result;
use crate::sensing::Observation;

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
/// Only the candidate in use predicts the whole horizon. A candidate that reads the path (a
/// [`PathMap`](super::PathMap)) is judged only where it read its map
/// ([`Predictor::own_prediction`]), not on its fallback's answers where it has none (the first
/// pass): its mean square starts at its first error of its own and it may take over after
/// [`Supervised::WARM_UP`] of them. Allocation-free after construction.
///
/// Two uses: an a-priori [`MotionModel`](super::MotionModel) supervised by linear extrapolation
/// (it hands over when the motion is not what the model assumes), and `predictor = "adaptive"`, a bank of
/// [`Kalman`](super::Kalman) predictors ([`adaptive`](super::adaptive); with online eq. 19
/// besides, [`adaptive_eq19`](super::adaptive_eq19)) from which the data choose.
pub struct Supervised {
    candidates: Vec<Box<dyn Predictor>>,
    ring_t: [i64; SUPERVISED_RING],
    ring: Box<[[Coords; MAX_CANDIDATES]; SUPERVISED_RING]>,
    head: usize,
    len: usize,
    ms: [f64; MAX_CANDIDATES],
    /// Errors judged of each candidate that reads the path (judged only where it read its map).
    own: [usize; MAX_CANDIDATES],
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
        super::check_candidates(candidates.len())?;
        Ok(Supervised {
            candidates,
            ring_t: [0; SUPERVISED_RING],
            ring: Box::new([[[f64::NAN; 3]; MAX_CANDIDATES]; SUPERVISED_RING]),
            head: 0,
            len: 0,
            ms: [0.0; MAX_CANDIDATES],
            own: [0; MAX_CANDIDATES],
            judged: 0,
            current: 0,
            judged_index: 0,
            weight: Self::WEIGHT,
            monitored: false,
            cusum: [[0.0; 2]; 3],
            scratch: vec![[0.0; 3]],
        })
    }

    /// Adds a candidate (at most [`MAX_CANDIDATES`] in all).
    pub fn push(&mut self, candidate: Box<dyn Predictor>) -> Result<()> {
        super::check_candidates(self.candidates.len() + 1)?;
        self.candidates.push(candidate);
        Ok(())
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

    /// Turns the residual monitor on or off (tests compare the two on one bank).
    #[cfg(test)]
    pub(super) fn set_monitored(&mut self, on: bool) {
        self.monitored = on;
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
    fn candidates_mut(&mut self) -> Option<&mut [Box<dyn Predictor>]> {
        Some(&mut self.candidates)
    }
    fn limit_command_gain(&mut self, rows: &[Vec<f64>], limit: f64) -> Result<bool> {
        let mut any = false;
        for c in &mut self.candidates {
            any |= c.limit_command_gain(rows, limit)?;
        }
        Ok(any)
    }
    fn uses_path(&self) -> bool {
        self.candidates.iter().any(|c| c.uses_path())
    }
    fn map_state(&self) -> Option<super::MapState> {
        self.candidates.iter().find_map(|c| c.map_state())
    }
    fn load_map(&mut self, prior: &super::MapState) -> crate::Result<bool> {
        for c in &mut self.candidates {
            if c.load_map(prior)? {
                return Ok(true);
            }
        }
        Ok(false)
    }
    fn set_path(&mut self, path_m: &[f64]) {
        for c in &mut self.candidates {
            c.set_path(path_m);
        }
    }
    fn reset(&mut self) {
        for c in &mut self.candidates {
            c.reset();
        }
        self.len = 0;
        self.head = 0;
        self.ms = [0.0; MAX_CANDIDATES];
        self.own = [0; MAX_CANDIDATES];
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
                    // A candidate that reads the path is silent where it has no map (the first
                    // pass): its mean square starts at its first error, not from zero.
                    let path = self.candidates[i].uses_path();
                    let weight = if first || (path && self.own[i] == 0) {
                        1.0
                    } else {
                        self.weight
                    };
                    self.ms[i] += weight * (sq - self.ms[i]);
                    self.own[i] += usize::from(path);
                }
            }
            self.judged += 1;
            if self.judged >= Self::WARM_UP {
                let n = self.candidates.len();
                // A candidate that reads the path may take over once it has been judged
                // WARM_UP times on its own predictions.
                let eligible =
                    |i: usize| !self.candidates[i].uses_path() || self.own[i] >= Self::WARM_UP;
                let best = (0..n).fold(self.current, |b, i| {
                    if eligible(i) && self.ms[i] < self.ms[b] {
                        i
                    } else {
                        b
                    }
                });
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
        let mut current_has = false;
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
            // Judged only on its own predictions (not a path map's fallback).
            let own = self.candidates[i].own_prediction(j);
            self.ring[head][i] = judged.filter(|_| own).unwrap_or([f64::NAN; 3]);
            any |= judged.is_some();
            current_has |= i == self.current && judged.is_some();
        }
        self.ring_t[head] = t0_ns + j as i64 * dt_ns;
        self.head = (head + 1) % SUPERVISED_RING;
        self.len = (self.len + 1).min(SUPERVISED_RING);
        if !current_has && any {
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
