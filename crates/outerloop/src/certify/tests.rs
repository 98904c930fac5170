//! Unit tests of `certify`.

use super::*;
use crate::stability::{LoopLaw, analyse};

fn camera_every_cycle(cycle_ns: i64, delay_cycles: i64) -> SensorTiming {
    SensorTiming {
        period_ns: cycle_ns,
        phase_ns: 0,
        delay_ns: delay_cycles * cycle_ns,
        stamp_error_ns: 0,
        gain: 1.0,
    }
}

fn desired(kappa: f64, source: PoseSource) -> LawModel {
    LawModel::Desired(DesiredModel {
        kappa,
        time_offset_ns: 0,
        source,
        predictor: PredictorModel::Hold,
        n_d: 0,
        k_q: Vec::new(),
        impedance_weight: 0.0,
    })
}

fn krc1_cycle_level() -> PlantModel {
    PlantModel {
        cycle_s: 0.012,
        dead_time_cycles: 1,
        filter_time_constant_s: 0.0,
        loop_time_constant_s: 0.044,
        substeps: 1,
    }
}

#[test]
fn ideal_loop_has_radius_one_minus_kappa_to_the_one_over_delay_plus_one() {
    let t = 12_000_000;
    for d in [0, 1, 3, 5] {
        // (κ = 1 is nilpotent: its eigenvalue 0 is found only to ε^(1/n).)
        for kappa in [0.5, 1.5, 1.9, 2.1] {
            let m = LoopModel {
                plant: PlantModel::ideal(0.012),
                sensor: camera_every_cycle(t, d),
                law: desired(kappa, PoseSource::Measured),
            };
            let rho = spectral_radius(&m).unwrap();
            let expect = (1.0f64 - kappa).abs().powf(1.0 / (d as f64 + 1.0));
            assert!(
                (rho - expect).abs() < 1e-6,
                "d {d} κ {kappa}: {rho} vs {expect}"
            );
        }
    }
}

#[test]
fn agrees_with_the_characteristic_polynomial_where_both_apply() {
    // Cycle-level plant with one lag, one sample per cycle: the polynomial analysis of
    // `stability` (exact ZOH of the lag = the sub-step recursion with one sub-step).
    let plant = krc1_cycle_level();
    let t = 12_000_000;
    for d in [0usize, 2, 5] {
        for kappa in [0.4, 1.0, 1.6, 2.4] {
            for (law, poly) in [
                (
                    desired(kappa, PoseSource::Measured),
                    LoopLaw::DesiredMeasured,
                ),
                (
                    desired(kappa, PoseSource::Commanded { k_delta: 4 }),
                    LoopLaw::DesiredCommanded { k_delta: 4 },
                ),
                (
                    LawModel::Pd {
                        kappa,
                        kp: 0.3,
                        kd: 0.2,
                        per_cycle: false,
                    },
                    LoopLaw::Pd { kp: 0.3, kd: 0.2 },
                ),
            ] {
                let m = LoopModel {
                    plant,
                    sensor: camera_every_cycle(t, d as i64),
                    law,
                };
                let a = spectral_radius(&m).unwrap();
                let b = analyse(&plant, poly, d, kappa, 0.0)
                    .unwrap()
                    .spectral_radius;
                assert!((a - b).abs() < 1e-6, "d {d} κ {kappa} {poly:?}: {a} vs {b}");
            }
        }
    }
}

#[test]
fn a_slower_sensor_changes_the_pd_limit_and_not_the_desired_law() {
    let plant = krc1_cycle_level();
    let pd = LawModel::Pd {
        kappa: 1.0,
        kp: 0.3,
        kd: 0.2,
        per_cycle: false,
    };
    let every = LoopModel {
        plant,
        sensor: camera_every_cycle(12_000_000, 2),
        law: pd.clone(),
    };
    let slow = LoopModel {
        sensor: SensorTiming {
            period_ns: 20_000_000,
            ..every.sensor
        },
        ..every.clone()
    };
    let (a, b) = (
        spectral_radius(&every).unwrap(),
        spectral_radius(&slow).unwrap(),
    );
    assert!((a - b).abs() > 1e-3, "{a} {b}");
    let d = LoopModel {
        law: desired(1.0, PoseSource::Measured),
        ..slow
    };
    assert!(spectral_radius(&d).unwrap() < 1.0);
}

#[test]
fn per_cycle_pd_equals_per_sample_when_a_sample_comes_every_cycle_and_differs_otherwise() {
    let plant = krc1_cycle_level();
    let pd = |per_cycle| LawModel::Pd {
        kappa: 1.0,
        kp: 0.3,
        kd: 0.2,
        per_cycle,
    };
    let every = |law| LoopModel {
        plant,
        sensor: camera_every_cycle(12_000_000, 2),
        law,
    };
    let (a, b) = (
        spectral_radius(&every(pd(false))).unwrap(),
        spectral_radius(&every(pd(true))).unwrap(),
    );
    assert!((a - b).abs() < 1e-9, "{a} {b}");
    let slow = |law| LoopModel {
        sensor: SensorTiming {
            period_ns: 20_000_000,
            ..camera_every_cycle(12_000_000, 2)
        },
        ..every(law)
    };
    let (a, b) = (
        spectral_radius(&slow(pd(false))).unwrap(),
        spectral_radius(&slow(pd(true))).unwrap(),
    );
    // Counting a 20 ms sample in every 12 ms cycle raises the loop gain.
    assert!(b > a + 1e-3, "{a} {b}");
}

#[test]
fn certificate_finds_the_kappa_limit_two_on_the_ideal_loop_and_can_say_no() {
    let t = 12_000_000;
    let m = LoopModel {
        plant: PlantModel::ideal(0.012),
        sensor: camera_every_cycle(t, 0),
        law: desired(1.0, PoseSource::Measured),
    };
    let c = certify(&m).unwrap();
    assert!(c.stable);
    assert!((c.kappa_max.unwrap() - 2.0).abs() < 0.01, "{c:?}");
    assert!(c.kappa_min.unwrap() < 0.01, "{c:?}");
    // An unknown delay of a whole cycle at κ = 1: e(k+1) = e(k) − e(k−1): |z| = 1 —
    // marginal; the margin lies below one cycle.
    let margin = c.delay_margin_ms.unwrap();
    assert!(margin > 0.0 && margin < 12.0, "{c:?}");
    let bad = LoopModel {
        law: desired(2.5, PoseSource::Measured),
        ..m
    };
    let c = certify(&bad).unwrap();
    assert!(!c.stable && c.kappa_max.is_none() && c.delay_margin_ms.is_none());
}

#[test]
fn refuses_what_it_cannot_analyse() {
    let mut m = LoopModel {
        plant: PlantModel::ideal(0.012),
        sensor: camera_every_cycle(12_000_000, 0),
        law: desired(1.0, PoseSource::Measured),
    };
    m.sensor.period_ns = 12_000_001;
    assert!(spectral_radius(&m).is_err());
    m.sensor.period_ns = 0;
    assert!(spectral_radius(&m).is_err());
    m.sensor.period_ns = 1; // 12 million samples per cycle
    assert!(spectral_radius(&m).is_err());
    m.sensor.period_ns = 12_000_000;
    m.sensor.delay_ns = 1_000_000_000_000; // 1000 s of history
    assert!(spectral_radius(&m).is_err());
    m.sensor.delay_ns = 0;
    m.law = desired(1.0, PoseSource::Commanded { k_delta: 1_000_000 });
    assert!(spectral_radius(&m).is_err());
}
