//! The certificate's soundness, measured (issue 29 item 6): on a grid of laws × κ̂ × unknown
//! delay (the true capture earlier than its stamp says) × the robot's true loop (dead time and lags
//! varied around the identified one), every point the certificate calls stable must be stable
//! in the simulation — a push's effect on the flange must not grow (`crate::push`, in the
//! linear regime: the cable at rest on the reference, no noise, no jitter). Three claims are
//! checked at each point:
//!
//! - **direct**: the certificate computed on the true loop and the true sensor timing;
//! - **plant margins**: the certificate on the identified loop, the true loop inside its
//!   printed plant margins (dead time and lags each varied alone, as the margins are stated);
//! - **delay margin**: the certificate on the identified loop and the declared sensor, the
//!   point's unknown delay inside its printed unknown-delay margin.
//!
//! Also measured: how conservative the direct certificate is (the simulated-stable points it
//! does not certify). The switching law (`adaptive`) is certified by small gain under
//! arbitrary switching, which is sufficient only: its conservatism is the interesting number.
//! `cargo test -p outerloop-sim --test it soundness:: -- --nocapture` prints the counts per
//! law (with `SOUNDNESS_POINTS=1` every point, with `SOUNDNESS_NOTES=1` every certificate).

use crate::push::{CYCLES, desired, fig5_learned, simulated_growth};
use outerloop_sim::certify::{certify_law, plant_margins, plant_model};
use outerloop_sim::laws::{LawSpec, PdSpec, PredictorKind, Prepared, SourceKind};
use outerloop_sim::prelude::*;
use outerloop_sim::scenario::Scenario;

/// A push's effect growing by more than this per cycle is unstable in the simulation (×20 over
/// the 1,500 cycles), by less than [`DECAYS`] stable; between the two the envelope fit does not
/// tell a slow growth from a slow decay, and the point counts for neither (as in
/// `certify_agreement`).
const GROWS: f64 = 1.002;
/// See [`GROWS`].
const DECAYS: f64 = 0.998;

/// The true loops: (dead-time cycles, factor on both lags), the identified one first.
const PLANTS: [(usize, f64); 7] = [
    (1, 1.0),
    (0, 1.0),
    (2, 1.0),
    (4, 1.0),
    (1, 0.5),
    (1, 1.5),
    (1, 3.0),
];

/// The cell at rest on the cable with `plant` as the robot's true loop and an unknown delay of
/// `unknown_ms`: the true capture that much earlier than its stamp, the arrival unchanged (as
/// the certificate's delay margin has it, `outerloop::certify::with_unknown_delay`). Without
/// `noise` the camera is exact; a switching law keeps the declared noise, which its Kalman
/// candidates are tuned to (with none they extrapolate without smoothing, another law); the
/// noise is the same in the pushed and the unpushed run, so their difference is the push's.
fn at_rest(base: &Scenario, (dead, lag): (usize, f64), unknown_ms: f64, noise: bool) -> Scenario {
    let mut s = base.clone();
    s.duration_s = CYCLES as f64 * 0.012 + 0.1;
    s.environment.amplitude_m = 0.0;
    s.reference.kind = "fixed".into();
    s.reference.xyz_m = [1.0, 0.0, 0.5];
    if !noise {
        s.sensor[0].noise_std = 0.0;
    }
    s.sensor[0].jitter_ms = 0.0;
    let c = &mut s.sensor[0];
    c.phase_ms = (c.phase_ms - unknown_ms).rem_euclid(c.period_ms);
    c.delay_ms += unknown_ms;
    c.stamp_error_ms = unknown_ms;
    s.plant.dead_time_cycles = dead;
    s.plant.filter_time_constant_ms *= lag;
    s.plant.loop_time_constant_ms *= lag;
    s.law.clear();
    s
}

/// One grid point's claims and measurement.
struct Point {
    law: &'static str,
    line: String,
    direct: bool,
    margins: bool,
    delay: bool,
    growth: f64,
}

/// Eq. 1 at its default gains.
fn pd() -> LawSpec {
    LawSpec::Pd(PdSpec::default())
}

/// `law` named `name` at κ̂ `kappa`.
fn at_kappa(law: &LawSpec, name: &str, kappa: f64) -> LawSpec {
    let mut l = law.clone().named(name);
    l.sensing_mut().expect("a sensor-driven law").kappa = kappa;
    l
}

/// The laws of the grid, with what each was prepared with.
fn laws(prepared: &Prepared) -> Vec<(&'static str, LawSpec, Prepared)> {
    let hold = Prepared::default();
    let ff = Prepared {
        extrapolation: None,
        ..prepared.clone()
    };
    vec![
        ("pd", pd(), hold.clone()),
        (
            "eq6",
            desired(SourceKind::Measured, 7, PredictorKind::Hold),
            hold.clone(),
        ),
        (
            "eq6+ff",
            desired(SourceKind::Measured, 7, PredictorKind::Hold),
            ff.clone(),
        ),
        (
            "eq16 k4",
            desired(SourceKind::Commanded, 4, PredictorKind::Hold),
            hold.clone(),
        ),
        (
            "eq19+ff",
            desired(SourceKind::Measured, 7, PredictorKind::Extrapolate),
            prepared.clone(),
        ),
        (
            "eq19+ff observer",
            desired(SourceKind::Observer, 7, PredictorKind::Extrapolate),
            prepared.clone(),
        ),
        (
            "adaptive+ff",
            desired(SourceKind::Measured, 7, PredictorKind::Adaptive),
            ff,
        ),
    ]
}

/// Every point of the grid: `kappas` × `unknown_ms` × [`PLANTS`] for each law (the switching
/// law at `switched_kappas` only: each of its certificates is a small-gain bound over every
/// candidate's loop, a second or so).
fn grid(kappas: &[f64], unknown_ms: &[f64], switched_kappas: &[f64]) -> Vec<Point> {
    // The learned parts once, on the identified (nominal) cell.
    let (base, path, prepared) = fig5_learned();
    let mut points = Vec::new();
    for (name, law, prep) in laws(&prepared) {
        let switched = law.predictor_kind() == Some(PredictorKind::Adaptive);
        let nb = at_rest(&base, PLANTS[0], 0.0, switched)
            .build(&path)
            .unwrap();
        let identified = plant_model(&nb.sim.plant);
        let cell = nb.sim.cell();
        for &kappa in if switched { switched_kappas } else { kappas } {
            let spec = at_kappa(&law, name, kappa);
            // What the user is shown: the certificate on the identified loop and the declared
            // sensor, with its plant and unknown-delay margins.
            let nominal = certify_law(&spec, &prep, &cell, identified);
            let margins = plant_margins(&spec, &prep, &cell, identified);
            let delay_margin_ms = nominal
                .certificate
                .and_then(|c| c.delay_margin_ms)
                .or(nominal.switched.as_ref().and_then(|c| c.delay_margin_ms))
                .filter(|_| nominal.certified());
            for &offset_ms in unknown_ms {
                for &(dead, lag) in &PLANTS {
                    let s = at_rest(&base, (dead, lag), offset_ms, switched);
                    let b = s.build(&path).unwrap();
                    let truth = b.sim.cell();
                    let direct = certify_law(&spec, &prep, &truth, plant_model(&b.sim.plant));
                    let in_margins = offset_ms == 0.0
                        && margins.is_some_and(|m| {
                            let (lo, hi) = m.dead_time_cycles;
                            let (f_lo, f_hi) = m.lag_factor;
                            (lag == 1.0 && (lo..=hi).contains(&dead))
                                || (dead == m.nominal_dead_time && (f_lo..=f_hi).contains(&lag))
                        });
                    let in_delay =
                        (dead, lag) == PLANTS[0] && delay_margin_ms.is_some_and(|m| offset_ms <= m);
                    if std::env::var_os("SOUNDNESS_NOTES").is_some() {
                        eprintln!("{name} {offset_ms} {dead} {lag}: {}", direct.describe());
                    }
                    let growth = simulated_growth(&s, &path, &spec, &prep);
                    points.push(Point {
                        law: name,
                        line: format!(
                            "{name:17} κ̂ {kappa:3.1} unknown delay {offset_ms:5.1} ms dead {dead} lag ×{lag:3.1}: certified {} / margins {} / delay margin {}, simulated growth {growth:.5}",
                            direct.certified(),
                            in_margins,
                            in_delay
                        ),
                        direct: direct.certified(),
                        margins: in_margins,
                        delay: in_delay,
                        growth,
                    });
                }
            }
        }
    }
    points
}

/// No point any claim calls stable grows in the simulation; the grid holds both verdicts (the
/// certificate can say no). Prints, per law, how many simulated-stable points the direct
/// certificate leaves uncertified.
fn check(points: &[Point]) {
    let false_stable: Vec<&str> = points
        .iter()
        .filter(|p| (p.direct || p.margins || p.delay) && p.growth > GROWS)
        .map(|p| p.line.as_str())
        .collect();
    let count = |f: &dyn Fn(&Point) -> bool| points.iter().filter(|p| f(p)).count();
    let stable = count(&|p| p.growth < DECAYS);
    let unstable = count(&|p| p.growth > GROWS);
    let uncertified = count(&|p| p.growth < DECAYS && !p.direct);
    eprintln!(
        "soundness: {} points, {stable} simulated stable, {unstable} unstable, {} undecided; the certificate leaves {uncertified} of the stable ones uncertified ({:.0} %); {} false \"stable\"",
        points.len(),
        points.len() - stable - unstable,
        100.0 * uncertified as f64 / stable.max(1) as f64,
        false_stable.len()
    );
    let mut laws: Vec<&str> = Vec::new();
    for p in points {
        if !laws.contains(&p.law) {
            laws.push(p.law);
        }
    }
    for law in laws {
        let of = |f: &dyn Fn(&Point) -> bool| count(&|p| p.law == law && f(p));
        eprintln!(
            "  {law:17} {:3} points: {:3} stable ({:3} certified), {:3} unstable",
            of(&|_| true),
            of(&|p| p.growth < DECAYS),
            of(&|p| p.growth < DECAYS && p.direct),
            of(&|p| p.growth > GROWS),
        );
    }
    if std::env::var_os("SOUNDNESS_POINTS").is_some() {
        for p in points {
            eprintln!("  {}", p.line);
        }
    }
    assert!(
        false_stable.is_empty(),
        "certified but growing:\n{}",
        false_stable.join("\n")
    );
    assert!(unstable > 0 && points.iter().any(|p| p.direct));
}

#[test]
fn no_point_the_certificate_calls_stable_grows_in_the_simulation() {
    let points = grid(&[0.3, 1.0, 2.0, 3.0], &[0.0, 12.0, 36.0, 100.0], &[1.0]);
    check(&points);
    // Each claim says yes somewhere off the identified loop or with a stamp error, so each is
    // exercised.
    assert!(
        points
            .iter()
            .any(|p| p.margins && !p.line.contains("dead 1 lag ×1.0"))
    );
    assert!(
        points
            .iter()
            .any(|p| p.delay && !p.line.contains("delay   0.0"))
    );
}

/// Every family of the accuracy suite at rest on its cable (its cycle, processing delay,
/// noise, jitter and losses kept; the jitter and the losses make the loop time-varying, which
/// the certificate bounds by the worse of the nominal delay and delay ± jitter and does not
/// analyse for losses): every law the certificate calls stable on a family's cell does not
/// grow there. The same seeds in the pushed and the unpushed run, so their difference is the
/// push's response through the same jitter and losses.
#[test]
fn no_family_of_the_suite_gets_a_false_stable() {
    let fams = outerloop_sim::suite::families();
    let laws = [
        ("pd", pd()),
        ("eq6", desired(SourceKind::Measured, 7, PredictorKind::Hold)),
        (
            "eq16 k4",
            desired(SourceKind::Commanded, 4, PredictorKind::Hold),
        ),
        (
            "adaptive",
            desired(SourceKind::Measured, 7, PredictorKind::Adaptive),
        ),
    ];
    let mut points = Vec::new();
    for (i, f) in fams.iter().enumerate() {
        let mut s = f.instance(i, outerloop_sim::suite::Role::Eval, 0.0);
        s.duration_s = CYCLES as f64 * s.plant.cycle_ms * 1e-3 + 0.1;
        s.environment.amplitude_m = 0.0;
        s.reference.kind = "fixed".into();
        s.reference.xyz_m = [1.0, 0.0, 0.5];
        let path = format!("<suite family {}>", f.name);
        let b = s.build(&path).unwrap();
        let (cell, plant) = (b.sim.cell(), plant_model(&b.sim.plant));
        let none = Prepared::default();
        for (name, law) in &laws {
            for kappa in [1.0, 2.0] {
                let spec = at_kappa(law, name, kappa);
                let c = certify_law(&spec, &none, &cell, plant);
                let growth = simulated_growth(&s, &path, &spec, &none);
                points.push(Point {
                    law: name,
                    line: format!(
                        "{:12} {name:12} κ̂ {kappa:3.1}: certified {}, simulated growth {growth:.5}",
                        f.name,
                        c.certified()
                    ),
                    direct: c.certified(),
                    margins: false,
                    delay: false,
                    growth,
                });
            }
        }
    }
    check(&points);
}

/// Fused and switched sensors certified as a blend (the largest of the sensors' small-gain
/// loop gains, under any convex weights): at rest on each file's cell, every κ̂ the
/// certificate vouches for (both ends and the configured one) is stable in the simulation; the
/// certificate can say no (κ̂ beyond its range: not certified) and refuses fusion weights that
/// age over the horizon.
#[test]
fn blended_sensors_are_stable_wherever_their_certificate_says_so() {
    let mut checked = 0;
    for (file, name) in [
        ("fusion_cameras.toml", "fused"),
        ("fusion_unequal.toml", "fused-linear"),
        ("fusion_camera_force.toml", "camera+force"),
        ("switch_camera_force.toml", "blended-1s"),
    ] {
        let path = format!("{}/../../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
        let mut s = Scenario::load(std::path::Path::new(&path)).unwrap();
        s.duration_s = CYCLES as f64 * s.plant.cycle_ms * 1e-3 + 0.1;
        s.environment.amplitude_m = 0.0;
        for c in &mut s.sensor {
            c.jitter_ms = 0.0;
        }
        let spec = s
            .law
            .iter()
            .find(|l| l.display_name() == name)
            .unwrap()
            .clone();
        let b = s.build(&path).unwrap();
        let prepared = spec.prepare_on(&s, &b.sim, &path, "law").unwrap();
        let cert = |kappa: f64| {
            let l = at_kappa(&spec, name, kappa);
            (
                certify_law(&l, &prepared, &b.sim.cell(), plant_model(&b.sim.plant)),
                l,
            )
        };
        let (c, _) = cert(1.0);
        let k = c
            .switched
            .clone()
            .unwrap_or_else(|| panic!("{file}: {c:?}"));
        assert!(k.stable, "{file}: {}", c.describe());
        let (lo, hi) = (k.kappa_min.unwrap(), k.kappa_max.unwrap());
        for kappa in [lo.max(0.05) * 1.01, 1.0, hi * 0.99] {
            let (c, l) = cert(kappa);
            assert!(c.certified(), "{file} κ̂ {kappa}: {}", c.describe());
            let g = simulated_growth(&s, &path, &l, &prepared);
            eprintln!("{file} {name}: κ̂ {kappa:.3} certified, growth {g:.5}");
            assert!(
                g < GROWS,
                "{file}: κ̂ {kappa} certified in [{lo}, {hi}], growth {g}"
            );
            checked += 1;
        }
        let (c, _) = cert(hi * 1.05);
        assert!(
            !c.certified(),
            "{file}: κ̂ beyond the range: {}",
            c.describe()
        );
    }
    assert_eq!(checked, 12);
    // Aging weights differ over the horizon: refused, by name.
    let path = format!(
        "{}/../../experiments/fusion_unequal.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let s = Scenario::load(std::path::Path::new(&path)).unwrap();
    let spec = s
        .law
        .iter()
        .find(|l| l.display_name() == "fused-hold-aging")
        .unwrap();
    let b = s.build(&path).unwrap();
    let prepared = spec.prepare_on(&s, &b.sim, &path, "law").unwrap();
    let c = certify_law(spec, &prepared, &b.sim.cell(), plant_model(&b.sim.plant));
    assert!(!c.certified());
    assert!(c.note.unwrap_or_default().contains("fusion_aging_m_per_s"));
}
