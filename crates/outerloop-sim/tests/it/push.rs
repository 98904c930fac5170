//! The growth per cycle of a push's effect in the simulation (certify_agreement, soundness).

use outerloop::control::CycleOutput;
use outerloop_sim::laws::{
    DesiredSpec, LawSpec, PredictorKind, PredictorSpec, Prepared, SourceKind, SourceSpec,
};
use outerloop_sim::prelude::*;
use outerloop_sim::scenario::Scenario;

/// The Fig. 5 experiment and its path, with the learned parts of its `eq19+ff` law prepared
/// once on its cell (feedforward and eq. 19, fitted on another contour): every grid point uses
/// them as artifacts.
/// A desired-pose law with `source` (`k_delta` where it has one) and `predictor`.
pub fn desired(source: SourceKind, k_delta: usize, predictor: PredictorKind) -> LawSpec {
    let mut source = SourceSpec::of(source);
    if let SourceSpec::Commanded(l) | SourceSpec::Desired(l) = &mut source {
        l.k_delta = k_delta;
    }
    LawSpec::Desired(DesiredSpec {
        source,
        predictor: PredictorSpec::of(predictor),
        ..DesiredSpec::default()
    })
}

pub fn fig5_learned() -> (Scenario, String, Prepared) {
    let path = format!(
        "{}/../../experiments/fig5_cable.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let base = Scenario::load(std::path::Path::new(&path)).unwrap();
    let learned = base
        .law
        .iter()
        .find(|l| l.display_name() == "eq19+ff")
        .unwrap()
        .clone();
    let b0 = base.build(&path).unwrap();
    let prepared = learned.prepare_on(&base, &b0.sim, &path, "law").unwrap();
    (base, path, prepared)
}

/// The push on the flange, m: far inside the linear range.
pub const PUSH_M: f64 = 1e-10;
/// Cycles simulated after the start.
pub const CYCLES: u64 = 1500;
/// Cycles per window of the envelope.
pub const WINDOW: usize = 10;

/// Per-cycle growth of a push's effect on the flange position (nominal vs pushed run), from
/// the envelope over windows where it is above rounding and below the linear limit: the larger
/// of two pushes' (one at one cycle, one of alternating signs over five cycles). Each run is a
/// power iteration from its push; a push at one instant excites the modes of the periodic loop
/// by the phase it falls on and can leave the dominant one too weak to show within the linear
/// range (measured: κ̂ 1.5, 60 ms, 20 ms camera, eq. 19 + ff + eq. 16: one push reads 1.090,
/// rounding noise as the push 1.10–1.13 against the certificate's 1.128), and the other push
/// can do the same elsewhere, so neither alone is the measurement.
pub fn simulated_growth(s: &Scenario, path: &str, spec: &LawSpec, prepared: &Prepared) -> f64 {
    const SIGNS: [f64; 5] = [1.0, -1.0, -1.0, 1.0, -1.0];
    growth_after_push(s, path, spec, prepared, &SIGNS[..1])
        .max(growth_after_push(s, path, spec, prepared, &SIGNS))
}

/// [`simulated_growth`] for a push of `signs[i]`·[`PUSH_M`] at cycle 50 + i.
pub fn growth_after_push(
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
