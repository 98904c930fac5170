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
//! - [`Kalman`]: polynomials driven by white noise, updated at their own sensing instants.
//! - [`OnlineExtrapolate`]: eq. (19) with its coefficients adapted online.
//! - [`Supervised`]: candidates judged by how well each predicted what the sensor later saw;
//!   [`adaptive`] is the recommended bank of Kalman candidates, certified under switching.
//! - [`PathMap`]: a static contour mapped over the reference's path coordinate, read at the
//!   positions the reference will have (a temporal predictor where the map has nothing).
//!
//! One file per predictor: `hold`, `track` (the observation window the grid predictors read),
//! `extrapolate`, `online`, `reference_path`, `motion`, `kalman`, `supervised`, `adaptive`,
//! `lookahead`, `map`; this module holds the [`Predictor`] trait and the shared argument checks.
//!
//! After construction no predictor allocates.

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
    /// The predictors this one switches among (a supervised bank's candidates), for a
    /// certificate ([`crate::certify::certify_switched`]); `None` for one that does not switch.
    fn candidates_mut(&mut self) -> Option<&mut [Box<dyn Predictor>]> {
        None
    }
    /// A copy in its current state, if the predictor can be copied (a certificate measures a
    /// candidate's responses from copies of one run instead of running it again each time).
    fn try_clone(&self) -> Option<Box<dyn Predictor>> {
        None
    }
    /// The reference's path coordinate at the instants of the next [`Predictor::predict`]
    /// (`t0 + i·dt`; NaN where the reference has none), for a predictor that maps the object
    /// over the path ([`PathMap`]); the others ignore it.
    fn set_path(&mut self, _path_m: &[f64]) {}
    /// Whether [`Predictor::set_path`] is read (the law evaluates the reference's path
    /// coordinates over the horizon only then).
    fn uses_path(&self) -> bool {
        false
    }
    /// Whether the last prediction of horizon instant `i` came from this predictor's own model
    /// rather than from a fallback inside it (a [`PathMap`]: read from the map, not where it
    /// has nothing). A [`Supervised`] bank judges a candidate only on its own predictions.
    fn own_prediction(&self, _i: usize) -> bool {
        true
    }
    /// A bound, for *every* reference motion and observation schedule, on how much one
    /// predicted value weighs the observation values: the predictor is linear in them and
    /// `Σ_m |∂x̂(i)/∂o_m| ≤` this for every horizon instant `i` and cycle. A certificate uses it
    /// for a predictor whose response cannot be probed at rest because it reads the reference's
    /// path ([`PathMap`]; [`crate::certify::certify_switched`]); `None`: no such bound.
    fn observation_gain(&self) -> Option<f64> {
        None
    }
    /// A bound, for every reference motion and observation schedule, on how much a command
    /// formed from the predicted horizon as `Σ_i c_i·x̂(k+i)` (eq. 15's weights of the
    /// horizon, `c`, [`crate::certify::horizon_coefficients`]) weighs the
    /// observation values, summed over them: [`Predictor::observation_gain`] times `Σ_i |c_i|`
    /// unless the predictor knows better (a hold predicts one value for every instant:
    /// `|Σ_i c_i|`; a [`PathMap`] that limits its horizon for these weights,
    /// [`Predictor::limit_command_gain`]: its limit). `None`: no such bound.
    fn command_gain(&self, c: &[f64]) -> Option<f64> {
        self.observation_gain()
            .map(|b| b * c.iter().map(|v| v.abs()).sum::<f64>())
    }
    /// From now on, keep [`Predictor::command_gain`] of every row of `rows` (eq. 15's weights
    /// of the horizon, one row per joint, each summing to 1) at most `limit` by limiting the
    /// predicted horizon at run time, where this predictor can ([`PathMap`]: it flattens its
    /// horizon towards its current reading in a cycle whose weights would exceed it; a
    /// supervised bank passes it to its candidates). Returns whether any predictor took it.
    fn limit_command_gain(&mut self, rows: &[Vec<f64>], limit: f64) -> Result<bool> {
        let _ = (rows, limit);
        Ok(false)
    }
    /// What a path map in this predictor holds after a run ([`PathMap::state`]; a bank's from
    /// its map candidate), to save for the next run on the same part; `None` without a map.
    fn map_state(&self) -> Option<MapState> {
        None
    }
    /// Starts every run of a path map in this predictor from `prior` ([`PathMap::start_from`]);
    /// `Ok(false)` for a predictor without a map.
    fn load_map(&mut self, prior: &MapState) -> Result<bool> {
        let _ = prior;
        Ok(false)
    }
    /// This predictor on component `c` as the certificate's linear model, if it is a fixed
    /// linear map of the observations (hold, eq. 19 and linear extrapolation); `None` for one
    /// that adapts to the data or switches. The certificate takes its model from here, so the
    /// model is the predictor as built, not a second copy of its arithmetic.
    fn linear_model(&self, _c: usize) -> Option<crate::certify::PredictorModel> {
        None
    }
}

mod adaptive;
mod extrapolate;
mod hold;
mod kalman;
mod lookahead;
mod map;
mod motion;
mod online;
mod reference_path;
mod supervised;
#[cfg(test)]
mod tests;
mod track;

pub use adaptive::{
    ADAPTIVE_JUDGED, ADAPTIVE_WEIGHT, MAX_CANDIDATES, adaptive, adaptive_eq19, adaptive_mapped,
    look_ahead_mapped,
};
pub use extrapolate::Extrapolate;
pub use hold::Hold;
pub use kalman::Kalman;
pub use lookahead::LookAheadPredictor;
pub use map::{MapState, PathMap};
pub use motion::{MotionKind, MotionModel};
pub use online::OnlineExtrapolate;
pub use reference_path::{KnownPath, ReferencePath};
pub use supervised::Supervised;
pub use track::Track;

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

/// Refuses a bank of `n` candidates outside 1..=[`MAX_CANDIDATES`].
fn check_candidates(n: usize) -> Result<()> {
    if n == 0 || n > MAX_CANDIDATES {
        return Err(Error::InvalidValue {
            field: "candidates",
            value: n as f64,
            reason: "must be 1..=MAX_CANDIDATES (17)",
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
