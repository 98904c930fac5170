//! `certify` against the simulation, on a grid of κ̂ × sensor delay × sensor period × law (pose
//! source, k_Δ, predictor, feedforward): in the linear regime — the cable exactly on the
//! reference (no contour, no noise, no jitter), a 1 µm push — the growth per cycle of the
//! push's effect in the simulation must agree with the certificate's spectral radius: the
//! same stable/unstable verdict wherever the radius is not within 0.2 % of 1, and the same
//! growth rate where both are unstable (the exponent `ln ρ` within 20 %; measured over the
//! later half of 1500 cycles, a growth below 1 % per cycle is still mixed with neighbouring
//! modes and may read as low as half). On this grid (260 points, 146 of them unstable;
//! 2026-12-18, with the instrumented feedforward of n_d = 14) the median ratio of the exponents
//! is 1.001, 90 % lie within 0.93–1.07 and all within 0.79–1.13 (2026-12-15, least-squares
//! feedforward of n_d = 4, one push per point: 0.997 and 0.90–1.04).

use crate::push::{CYCLES, desired, fig5_learned, simulated_growth};
use outerloop_sim::certify::{certify_law, plant_model};
use outerloop_sim::laws::{LawSpec, PdSpec, PredictorKind, Prepared, SourceKind};
use outerloop_sim::prelude::*;

#[test]
fn certificate_and_simulation_agree_on_a_grid_of_200_points() {
    let (base, path, prepared) = fig5_learned();
    let without_ff = Prepared {
        inner: None,
        ..prepared.clone()
    };
    let hold = Prepared::default();
    let variants: Vec<(&str, LawSpec, &Prepared)> = vec![
        ("pd", LawSpec::Pd(PdSpec::default()), &hold),
        (
            "eq6",
            desired(SourceKind::Measured, 7, PredictorKind::Hold),
            &hold,
        ),
        (
            "eq16 k4 hold",
            desired(SourceKind::Commanded, 4, PredictorKind::Hold),
            &hold,
        ),
        (
            "eq16 k7 hold",
            desired(SourceKind::Commanded, 7, PredictorKind::Hold),
            &hold,
        ),
        (
            "eq19",
            desired(SourceKind::Measured, 7, PredictorKind::Extrapolate),
            &without_ff,
        ),
        (
            "eq19+ff",
            desired(SourceKind::Measured, 7, PredictorKind::Extrapolate),
            &prepared,
        ),
        (
            "eq19+ff eq16 k5",
            desired(SourceKind::Commanded, 5, PredictorKind::Extrapolate),
            &prepared,
        ),
        (
            "eq19+ff observer",
            desired(SourceKind::Observer, 7, PredictorKind::Extrapolate),
            &prepared,
        ),
        (
            "eq19+ff x_d",
            desired(SourceKind::Desired, 0, PredictorKind::Extrapolate),
            &prepared,
        ),
    ];
    let mut points = 0;
    let mut disagree = Vec::new();
    let (mut n_stable, mut n_unstable) = (0, 0);
    for kappa in [0.5, 1.0, 1.5, 2.5, 3.5] {
        for delay_ms in [0.0, 24.0, 60.0] {
            for period_ms in [12.0, 20.0] {
                let mut s = base.clone();
                s.duration_s = CYCLES as f64 * 0.012 + 0.1;
                s.environment.amplitude_m = 0.0;
                // At rest on the cable: the nominal run stays at zero error to rounding.
                s.reference.kind = "fixed".into();
                s.reference.xyz_m = [1.0, 0.0, 0.5];
                s.sensor[0].noise_std = 0.0;
                s.sensor[0].jitter_ms = 0.0;
                s.sensor[0].delay_ms = delay_ms;
                s.sensor[0].period_ms = period_ms;
                s.law.clear();
                let b = s.build(&path).unwrap();
                let plant = plant_model(&b.sim.plant);
                for (name, spec, prep) in &variants {
                    let mut spec = spec.clone().named(name);
                    spec.sensing_mut().unwrap().kappa = kappa;
                    let c = certify_law(&spec, prep, &b.sim.cell(), plant);
                    let Some(cert) = c.certificate else {
                        // x_d(k) without delay: the sample's instant is always newer than the
                        // newest stand-in pose, as in the law, which then never uses a sample.
                        let note = c.note.unwrap_or_default();
                        assert!(note.contains("no sample is ever usable"), "{name}: {note}");
                        assert_eq!(delay_ms, 0.0, "{name}");
                        continue;
                    };
                    let rho = cert.spectral_radius;
                    let sim = simulated_growth(&s, &path, &spec, prep);
                    points += 1;
                    let line = format!(
                        "κ {kappa} delay {delay_ms} period {period_ms} {name}: certify {rho:.5}, simulation {sim:.5}"
                    );
                    if (rho - 1.0).abs() <= 0.002 {
                        continue;
                    }
                    if rho < 1.0 {
                        n_stable += 1;
                    } else {
                        n_unstable += 1;
                    }
                    let same_side = (rho < 1.0) == (sim < 1.0);
                    // Growth: the exponent within 20 %; a slow one (< 1 % per cycle) is still
                    // mixed with its neighbours after 1500 cycles and may read low, to 50 %.
                    let ratio = sim.ln() / rho.ln();
                    let low = if rho.ln() > 0.01 { 0.8 } else { 0.5 };
                    let growth_ok = rho < 1.0 || (low..=1.2).contains(&ratio);
                    if !(same_side && growth_ok) {
                        disagree.push(line);
                    }
                }
            }
        }
    }
    assert!(points >= 200, "{points}");
    // The grid must exercise both answers.
    assert!(
        n_stable >= 50 && n_unstable >= 50,
        "{n_stable} {n_unstable}"
    );
    assert!(
        disagree.is_empty(),
        "{} of {points} disagree:\n{}",
        disagree.len(),
        disagree.join("\n")
    );
}
