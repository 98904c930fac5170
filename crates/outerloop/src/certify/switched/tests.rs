//! Unit tests of `switched`.

use super::super::{PredictorModel, SensorTiming, spectral_radius};
use super::*;
use crate::predict::{Extrapolate, Hold, Kalman, OnlineExtrapolate};
use crate::stability::PlantModel;

/// The Fig. 5 kind of cell: 12 ms, a 50 Hz camera 20 ms late, a lagging loop.
fn cell(kappa: f64, latency: Option<usize>, n_d: usize, dead: usize, lag_s: f64) -> LoopModel {
    LoopModel {
        plant: PlantModel {
            cycle_s: 0.012,
            dead_time_cycles: dead,
            filter_time_constant_s: 0.5 * lag_s,
            loop_time_constant_s: lag_s,
            substeps: 4,
        },
        sensor: SensorTiming {
            period_ns: 20_000_000,
            phase_ns: 3_000_000,
            delay_ns: 20_000_000,
            stamp_error_ns: 0,
            gain: 1.0,
        },
        law: LawModel::Desired(DesiredModel {
            kappa,
            time_offset_ns: 0,
            source: PoseSource::Measured,
            predictor: match latency {
                None => PredictorModel::Hold,
                Some(l) => PredictorModel::Extrapolate {
                    latency_cycles: l,
                    k: (0..=n_d).map(|i| vec![(l + i) as f64]).collect(),
                },
            },
            n_d,
            k_q: Vec::new(),
            impedance_weight: 0.0,
        }),
    }
}

fn candidate(latency: Option<usize>, n_d: usize) -> Box<dyn Predictor> {
    match latency {
        None => Box::new(Hold::default()),
        Some(l) => Box::new(Extrapolate::linear(l, 12_000_000, n_d).unwrap()),
    }
}

/// Soundness against an independent analysis: a bank of one fixed candidate is an LTI
/// loop, whose spectral radius the periodic model gives exactly. Small gain may say "not
/// shown" where the loop is stable (conservative), never "stable" where it is not.
#[test]
fn small_gain_never_calls_a_loop_stable_that_the_spectral_radius_calls_unstable() {
    let (mut both, mut spectral_only, mut cases) = (0, 0, 0);
    for latency in [None, Some(3), Some(5)] {
        for (dead, lag) in [(1, 0.03), (2, 0.06), (3, 0.12)] {
            for kappa in [0.3, 0.6, 0.9, 0.97, 1.0, 1.03, 1.1, 1.4, 1.8, 2.5] {
                let n_d = 4;
                let m = cell(kappa, latency, n_d, dead, lag);
                let rho = spectral_radius(&m).unwrap();
                let mut bank = vec![candidate(latency, n_d)];
                let k = certify_switched(std::slice::from_ref(&m), &mut bank, 0, false).unwrap();
                cases += 1;
                assert!(
                    !k.stable || rho < 1.0,
                    "κ̂ {kappa}, latency {latency:?}, dead {dead}, lag {lag}: small gain {} but ρ {rho}",
                    k.loop_gain
                );
                if rho < 1.0 {
                    if k.stable {
                        both += 1;
                    } else {
                        spectral_only += 1;
                    }
                }
            }
        }
    }
    eprintln!(
        "{cases} loops: {both} stable by both, {spectral_only} stable by the spectral radius only"
    );
    // It says yes often enough to be of use, and not everywhere.
    assert!(both >= cases / 4, "{both} of {cases} certified");
    assert!(spectral_only > 0, "never conservative: suspicious");
}

/// κ̂ = κ with the measured pose: the observations hardly depend on the motion (eq. 12),
/// and even a bank with an aggressive extrapolation is certified; far from κ it is not.
#[test]
fn a_calibrated_gain_certifies_a_bank_and_a_wrong_one_does_not() {
    let r = [1e-8; 3];
    let bank = || -> Vec<Box<dyn Predictor>> {
        vec![
            Box::new(Hold::default()),
            Box::new(Kalman::new(0, 1e-4, r, [true; 3]).unwrap()),
            Box::new(Kalman::new(1, 1e-1, r, [true; 3]).unwrap()),
            candidate(Some(4), 4),
        ]
    };
    let m = cell(1.0, None, 4, 1, 0.05);
    let k = certify_switched(std::slice::from_ref(&m), &mut bank(), 0, false).unwrap();
    assert!(k.stable, "{k:?}");
    let (lo, hi) = (k.kappa_min.unwrap(), k.kappa_max.unwrap());
    assert!(lo < 1.0 && hi > 1.0 && hi < 2.0, "{k:?}");
    // Outside its range the verdict is no.
    for kappa in [lo * 0.9, hi * 1.1] {
        let m = cell(kappa, None, 4, 1, 0.05);
        let k = certify_switched(std::slice::from_ref(&m), &mut bank(), 0, false).unwrap();
        assert!(!k.stable, "κ̂ {kappa}: {k:?}");
    }
}

/// Online eq. 19 adapts its coefficients to the data: not linear, named.
#[test]
fn a_nonlinear_candidate_is_named_and_not_certified() {
    let m = cell(1.0, None, 4, 1, 0.05);
    let mut bank: Vec<Box<dyn Predictor>> = vec![
        Box::new(Hold::default()),
        Box::new(OnlineExtrapolate::new([true; 3], 4, 12_000_000, 10, 4, 0.998).unwrap()),
    ];
    let e = certify_switched(std::slice::from_ref(&m), &mut bank, 0, false).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("online-eq19") && text.contains("not linear"),
        "{text}"
    );
}
