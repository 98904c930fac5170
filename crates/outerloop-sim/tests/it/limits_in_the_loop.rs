//! Issue 27: the drive's safety limits in the simulated loop (`[limits]` in a scenario). With
//! the example drive configs' limits, every law the certificate calls stable stays stable on
//! the 12 ms Fig. 5 cell, the 4 ms Fig. 5 cell and the 2 ms UR5e cell; the PD law keeps its stability only
//! because it does not wind up against the limiter (a PD that ignores what was sent loses it).

use outerloop::control::{ControlLaw, CycleInput, CycleOutput};
use outerloop::kinematics::Joints;
use outerloop_sim::certify::{certify_law, plant_model};
use outerloop_sim::laws::LawSpec;
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Verdict;
use outerloop_sim::safety_limits::LimitsSpec;
use outerloop_sim::scenario::Scenario;

/// `[limits]` of experiments/drive_peer.toml.
fn example_limits() -> LimitsSpec {
    LimitsSpec {
        max_step_deg: [0.5, 0.5, 0.5, 1.0, 1.0, 1.0],
        max_total_deg: [70.0, 20.0, 20.0, 30.0, 30.0, 30.0],
        speed_fraction: 0.5,
        accel_time_s: 0.2,
        workspace_min_mm: [-1500.0, -1500.0, 200.0],
        workspace_max_mm: [1500.0, 1500.0, 1500.0],
    }
}

fn cell(name: &str, laws: &[&str]) -> (Scenario, String) {
    let path = format!(
        "{}/../../experiments/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut s = Scenario::load(std::path::Path::new(&path)).unwrap();
    s.law.retain(|l| laws.contains(&l.display_name().as_str()));
    assert_eq!(s.law.len(), laws.len(), "{name}");
    s.limits = Some(example_limits());
    (s, path)
}

/// A law that never hears what the limiter sent (a PD without anti-windup).
struct Deaf(Box<dyn ControlLaw + Send>);

impl ControlLaw for Deaf {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn reset(&mut self, q0: &Joints, t0: i64) -> outerloop::Result<()> {
        self.0.reset(q0, t0)
    }
    fn step(&mut self, i: &CycleInput<'_>, o: &mut CycleOutput) -> outerloop::Result<()> {
        self.0.step(i, o)
    }
}

/// Runs each law of `s` with the limits; (name, verdict, rms m, limited share).
fn runs(s: &Scenario, path: &str, deaf: bool) -> Vec<(String, Verdict, f64, f64)> {
    let b = s.build(path).unwrap();
    let plant = plant_model(&b.sim.plant);
    s.law
        .iter()
        .enumerate()
        .map(|(i, spec): (usize, &LawSpec)| {
            let field = format!("law[{i}]");
            let prepared = spec.prepare_on(s, &b.sim, path, &field).unwrap();
            let cert = certify_law(spec, &prepared, &b.sim.cell(), plant);
            let law = spec.build(s, &b.sim, b.reference, path, &field).unwrap();
            let mut law: Box<dyn ControlLaw + Send> = if deaf { Box::new(Deaf(law)) } else { law };
            let r = b.sim.run(law.as_mut()).summary;
            let limited = r.limited_cycles.expect("limits in the loop") as f64 / r.cycles as f64;
            // Only certified laws are held to stability (all of these are).
            assert!(
                cert.certified(),
                "{}: {}",
                spec.display_name(),
                cert.describe()
            );
            eprintln!(
                "{}: {} {:.3} mm, {:.0} % of the cycles limited",
                path.rsplit('/').next().unwrap_or(path),
                r.law,
                r.rms_error_m * 1e3,
                100.0 * limited
            );
            assert!(
                r.limit_stop.is_none() || deaf,
                "{}: {:?}",
                r.law,
                r.limit_stop
            );
            (r.law, r.verdict, r.rms_error_m, limited)
        })
        .collect()
}

#[test]
fn certified_laws_stay_stable_under_the_example_limits_at_12_ms() {
    let (s, path) = cell("fig5_cable", &["pd", "pd-best", "eq6", "adaptive+ff"]);
    let r = runs(&s, &path, false);
    for (law, verdict, rms, limited) in &r {
        assert_eq!(
            *verdict,
            Verdict::Stable,
            "{law}: {rms} m, {limited} limited"
        );
        assert!(*rms < 2e-3, "{law}: {rms} m");
    }
    // The limiter acts (the measure is not vacuous): on 3 % of the PD's cycles, 18 % of eq. 6's.
    assert!(r.iter().all(|x| x.3 > 0.01), "{r:?}");
    // Without anti-windup the PD near its stability edge is not stable under the same limits.
    let (deaf_s, _) = cell("fig5_cable", &["pd-best"]);
    let d = runs(&deaf_s, &path, true);
    assert_ne!(d[0].1, Verdict::Stable, "{d:?}");
}

#[test]
fn certified_laws_stay_stable_under_the_example_limits_at_2_ms() {
    let (s, path) = cell("fig5_cable_ur5e", &["pd", "eq6", "adaptive+ff"]);
    // At 2 ms the example accel_time_s = 0.2 s shapes nearly every cycle (a 20 ms sensor's
    // updates are steps): the desired-pose laws stay within 1.5 mm, the PD stays stable but
    // far from its unlimited 0.82 mm.
    stable_though_shaped(&runs(&s, &path, false));
}

/// Every law stable, eq. 6 within 1.5 mm and adaptive + ff within 0.5 mm, while the limits
/// shape more than 90 % of every law's cycles.
fn stable_though_shaped(r: &[(String, Verdict, f64, f64)]) {
    for (law, verdict, rms, limited) in r {
        assert_eq!(
            *verdict,
            Verdict::Stable,
            "{law}: {rms} m, {limited} limited"
        );
    }
    let rms = |name: &str| r.iter().find(|x| x.0 == name).unwrap().2;
    assert!(rms("eq6") < 1.5e-3 && rms("adaptive+ff") < 0.5e-3, "{r:?}");
    assert!(r.iter().all(|x| x.3 > 0.9), "{r:?}");
}

#[test]
fn certified_laws_stay_stable_under_the_example_limits_at_4_ms() {
    // The 4 ms Fig. 5 cell with the Fig. 5 laws (its file holds eq. 6 only). As at 2 ms, the
    // acceleration limit shapes nearly every cycle: every law stays stable, the desired-pose
    // laws within 1.5 mm (measured eq. 6 1.13, adaptive + ff 0.26 mm), the PD laws at 15–16 mm.
    let (mut s, path) = cell("fig5_cable_4ms", &["eq6"]);
    let (laws, _) = cell("fig5_cable", &["pd", "pd-best", "adaptive+ff"]);
    s.law.extend(laws.law);
    stable_though_shaped(&runs(&s, &path, false));
}
