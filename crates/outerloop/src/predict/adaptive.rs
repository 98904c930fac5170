//! The recommended causal predictor: a supervised bank of Kalman predictors (and the banks
//! built on it: with the path map, and the first one with eq. 19 adapted online).

use super::{Coords, Hold, Kalman, LookAheadPredictor, OnlineExtrapolate, Predictor, Supervised};
use crate::error::Result;

/// The recommended causal predictor (`predictor = "adaptive"`): a [`Supervised`] bank of
/// random walks, white-acceleration and white-jerk [`Kalman`] models over decades of noise
/// density (so hold, smoothing, and first- and second-order extrapolation are all candidates),
/// judged by their errors [`ADAPTIVE_JUDGED`] cycles ahead. `r` is the sensor's declared noise
/// variance per component, m²; components not `measured` are held.
///
/// Every candidate is linear in the observations, so the law is certified under switching
/// ([`crate::certify::certify_switched`]). The bank was first built with two candidates of
/// eq. 19 adapted online and three more aggressive white-jerk ones ([`adaptive_eq19`]); the
/// online ones are not linear (no certificate covers them), the white-jerk ones of 10², 10³
/// and 10⁴ m²/s⁵ break the small gain on the Fig. 5 cell (loop gains 1.02, 1.76, 2.60; the
/// others ≤ 0.44) and are never chosen on the 17 families of the accuracy suite, where this
/// bank's RMS is 0.99× that one's in the geometric mean (docs/experiments.md).
pub fn adaptive(r: Coords, measured: [bool; 3]) -> Result<Supervised> {
    bank(r, measured, None)
}

/// The first recommended bank (`predictor = "adaptive-eq19"`): [`adaptive`] with eq. 19
/// adapted online ([`OnlineExtrapolate`], at grid latency `latency_cycles`, `n_p = 10`) and
/// the white-jerk candidates of 10², 10³ and 10⁴ m²/s⁵ besides. Not certified: the online
/// candidates adapt their coefficients to the data.
pub fn adaptive_eq19(
    r: Coords,
    measured: [bool; 3],
    latency_cycles: usize,
    cycle_ns: i64,
    n_d: usize,
) -> Result<Supervised> {
    bank(r, measured, Some((latency_cycles, cycle_ns, n_d)))
}

/// [`adaptive`] with a map of the contour over the path as one more candidate
/// (`predictor = "adaptive-map"`: [`super::PathMap`] of `bins` bins of `bin_m`, holding where
/// it has nothing), judged like the others: chosen where the contour is static and mapped,
/// never where it moves. The map is linear in the observations but reads them where the
/// reference is, so the certificate bounds it for every reference motion
/// ([`super::PathMap::observation_gain`]; with a feedforward, the weight it keeps each command
/// within, [`Predictor::limit_command_gain`]) instead of probing it at rest.
pub fn adaptive_mapped(
    r: Coords,
    measured: [bool; 3],
    n_d: usize,
    (bin_m, bins): (f64, usize),
) -> Result<Supervised> {
    let mut s = adaptive(r, measured)?;
    let map = super::PathMap::new(bin_m, bins, n_d + 1, measured, r, Box::new(Hold::default()))?;
    s.push(Box::new(map))?;
    Ok(s)
}

/// Sect. IV-C with the rows in the map (`predictor = "look-ahead"`): a [`Supervised`] choice
/// between the pooled rows of the recent fields ([`LookAheadPredictor`], beyond them
/// [`adaptive`]) and a [`super::PathMap`] of `bins` bins of `bin_m` into which every row is
/// written where it lies on the path (the pooled rows where it has nothing), judged like the
/// bank's candidates: on a static contour the map, which keeps what the rows saw through a
/// reversal and over every pass, on a contour that moves between passes the recent rows.
pub fn look_ahead_mapped(
    r: Coords,
    measured: [bool; 3],
    n_d: usize,
    (bin_m, bins): (f64, usize),
) -> Result<Supervised> {
    let pooled = || -> Result<Box<dyn Predictor>> {
        Ok(Box::new(LookAheadPredictor::new(Some(Box::new(adaptive(
            r, measured,
        )?)))))
    };
    let map = super::PathMap::new(bin_m, bins, n_d + 1, measured, r, pooled()?)?;
    Ok(Supervised::new(vec![pooled()?, Box::new(map)])?
        .judged_at(ADAPTIVE_JUDGED)
        .weighted(ADAPTIVE_WEIGHT))
}

/// The Kalman candidates, and with `online = (latency, cycle, n_d)` the online eq. 19 ones.
fn bank(r: Coords, measured: [bool; 3], online: Option<(usize, i64, usize)>) -> Result<Supervised> {
    let mut bank: Vec<Box<dyn Predictor>> = Vec::with_capacity(MAX_CANDIDATES);
    for (order, exps) in [
        (0, &[-6, -4, -2, 0][..]),
        (1, &[-3, -1, 1, 3]),
        (2, &[-1, 0, 1, 2, 3, 4]),
    ] {
        for &e in exps {
            if online.is_none() && order == 2 && e > KALMAN_BANK_MAX_JERK_EXPONENT {
                continue;
            }
            bank.push(Box::new(Kalman::new(order, 10f64.powi(e), r, measured)?));
        }
    }
    if let Some((latency_cycles, cycle_ns, n_d)) = online {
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
    }
    Ok(Supervised::new(bank)?
        .judged_at(ADAPTIVE_JUDGED)
        .weighted(ADAPTIVE_WEIGHT))
}

/// The largest noise density exponent (`10^e` m²/s⁵) of [`adaptive`]'s white-jerk
/// candidates.
const KALMAN_BANK_MAX_JERK_EXPONENT: i32 = 1;

/// Cycles ahead of the current instant at which [`adaptive`] judges its candidates (not 0, so
/// that a sensor without delay is judged too).
pub const ADAPTIVE_JUDGED: usize = 2;

/// Weight of each new error in [`adaptive`]'s mean squares: a memory of about 30 observations,
/// longer than a motion model's supervision ([`Supervised::WEIGHT`]) because neighbouring
/// candidates of the bank differ little and would otherwise take turns.
pub const ADAPTIVE_WEIGHT: f64 = 0.03;

/// Forgetting factors per cycle of [`adaptive_eq19`]'s online eq. 19 candidates.
const ADAPTIVE_FORGETTING: [f64; 2] = [0.998, 0.9998];

/// Largest number of candidates a [`Supervised`] predictor judges.
pub const MAX_CANDIDATES: usize = 17;
