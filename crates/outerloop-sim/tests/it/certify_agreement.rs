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

use outerloop::control::CycleOutput;
use outerloop_sim::certify::{certify_law, plant_model};
use outerloop_sim::laws::{LawKind, LawSpec, PredictorKind, Prepared, SourceKind};
use outerloop_sim::prelude::*;
use outerloop_sim::scenario::Scenario;

const PUSH_M: f64 = 1e-10;
const CYCLES: u64 = 1500;
const WINDOW: usize = 10;

fn fig5() -> (Scenario, String) {
    let path = format!(
        "{}/../../experiments/fig5_cable.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    (Scenario::load(std::path::Path::new(&path)).unwrap(), path)
}

/// Per-cycle growth of a push's effect on the flange position (nominal vs pushed run), from
/// the envelope over windows where it is above rounding and below the linear limit: the larger
/// of two pushes' (one at one cycle, one of alternating signs over five cycles). Each run is a
/// power iteration from its push; a push at one instant excites the modes of the periodic loop
/// by the phase it falls on and can leave the dominant one too weak to show within the linear
/// range (measured: κ̂ 1.5, 60 ms, 20 ms camera, eq. 19 + ff + eq. 16: one push reads 1.090,
/// rounding noise as the push 1.10–1.13 against the certificate's 1.128), and the other push
/// can do the same elsewhere, so neither alone is the measurement.
fn simulated_growth(s: &Scenario, path: &str, spec: &LawSpec, prepared: &Prepared) -> f64 {
    const SIGNS: [f64; 5] = [1.0, -1.0, -1.0, 1.0, -1.0];
    growth_after_push(s, path, spec, prepared, &SIGNS[..1])
        .max(growth_after_push(s, path, spec, prepared, &SIGNS))
}

/// [`simulated_growth`] for a push of `signs[i]`·[`PUSH_M`] at cycle 50 + i.
fn growth_after_push(
    s: &Scenario,
    path: &str,
    spec: &LawSpec,
    prepared: &Prepared,
    signs: &[f64],
) -> f64 {
    let b = s.build(path).unwrap();
    let k_push = 50u64;
    let mut runs = Vec::new();
    for push in [false, true] {
        let mut law = spec
            .build_prepared(
                prepared,
                &b.sim.cell(),
                b.reference,
                &outerloop_sim::prepare::SimWorld {
                    scenario: s,
                    sim: &b.sim,
                },
                path,
                "law",
            )
            .unwrap();
        law.reset(&b.sim.q0, 0).unwrap();
        let mut st = b.sim.stepper();
        let mut out = CycleOutput::default();
        let mut xs = Vec::new();
        for k in 0..CYCLES {
            let q = st.actual();
            let x = b.sim.robot.forward(&q);
            xs.push(x.translation.vector);
            if push && (k_push..k_push + signs.len() as u64).contains(&k) {
                let sign = signs[(k - k_push) as usize];
                st.push(&((x.rotation * nalgebra::Vector3::x()) * (PUSH_M * sign)));
            }
            let input = st.input();
            if law.step(&input, &mut out).is_err() {
                break;
            }
            st.advance(&out.q_command);
        }
        runs.push(xs);
    }
    let n = runs[0].len().min(runs[1].len());
    let d: Vec<f64> = (k_push as usize + 1..n)
        .map(|k| (runs[0][k] - runs[1][k]).norm())
        .collect();
    let env: Vec<f64> = d
        .chunks_exact(WINDOW)
        .skip(1)
        .map(|w| w.iter().copied().fold(0.0, f64::max))
        .collect();
    let valid: Vec<(usize, f64)> = env
        .iter()
        .copied()
        .enumerate()
        .take_while(|(_, e)| *e < 1e-3 && e.is_finite())
        .filter(|(_, e)| *e > 3e-13)
        .collect();
    // The push excites fast modes strongly: fit ln(envelope) over the later half only.
    let late = &valid[valid.len() / 2..];
    if late.len() < 3 {
        return 0.0; // gone to rounding within a few windows: fast decay
    }
    let n = late.len() as f64;
    let mx = late.iter().map(|(i, _)| *i as f64).sum::<f64>() / n;
    let my = late.iter().map(|(_, e)| e.ln()).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, e) in late {
        sxy += (*i as f64 - mx) * (e.ln() - my);
        sxx += (*i as f64 - mx).powi(2);
    }
    (sxy / sxx / WINDOW as f64).exp()
}

#[test]
fn certificate_and_simulation_agree_on_a_grid_of_200_points() {
    let (base, path) = fig5();
    // The learned parts once, on the Fig. 5 cell: feedforward and eq. 19 (fitted on another
    // contour); every grid point uses them as artifacts.
    let learned = base
        .law
        .iter()
        .find(|l| l.display_name() == "eq19+ff")
        .unwrap()
        .clone();
    let b0 = base.build(&path).unwrap();
    let prepared = learned.prepare_on(&base, &b0.sim, &path, "law").unwrap();
    let without_ff = Prepared {
        inner: None,
        ..prepared.clone()
    };
    let desired = |source: SourceKind, k_delta: usize, predictor: PredictorKind| LawSpec {
        kind: LawKind::Desired,
        source,
        k_delta,
        predictor,
        n_p: if predictor == PredictorKind::Extrapolate {
            10
        } else {
            LawSpec::default().n_p
        },
        ..LawSpec::default()
    };
    let hold = Prepared::default();
    let variants: Vec<(&str, LawSpec, &Prepared)> = vec![
        (
            "pd",
            LawSpec {
                kind: LawKind::Pd,
                ..LawSpec::default()
            },
            &hold,
        ),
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
                    let spec = LawSpec {
                        kappa,
                        name: Some(name.to_string()),
                        ..spec.clone()
                    };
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
