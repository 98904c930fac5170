//! Issue 29, item 3: the certificate's plant margins — how far the robot's true loop may be
//! from the one certified — checked against the simulation at their edges: the Fig. 5 PD law
//! near its stability edge (`pd-best`) stays stable at the largest dead time and lag factor the
//! margins allow and is not stable one step beyond; eq. 6 stays stable at the far end of its
//! (much wider) margins.

use outerloop_sim::certify::{plant_margins, plant_model};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Verdict;
use outerloop_sim::scenario::Scenario;

fn fig5() -> (Scenario, String) {
    let path = format!(
        "{}/../../experiments/fig5_cable.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    (Scenario::load(std::path::Path::new(&path)).unwrap(), path)
}

/// The verdict of law `name` of `s` with the plant's dead time and lags as given.
fn verdict(s: &Scenario, path: &str, name: &str, dead: usize, lag_factor: f64) -> Verdict {
    let mut s = s.clone();
    s.law.retain(|l| l.display_name() == name);
    s.plant.dead_time_cycles = dead;
    s.plant.filter_time_constant_ms *= lag_factor;
    s.plant.loop_time_constant_ms *= lag_factor;
    let b = s.build(path).unwrap();
    let mut law = s.law[0]
        .build(&s, &b.sim, b.reference, path, "law[0]")
        .unwrap();
    b.sim.run(law.as_mut()).summary.verdict
}

#[test]
fn the_plant_margins_hold_at_their_edges_and_not_beyond() {
    let (s, path) = fig5();
    let b = s.build(&path).unwrap();
    let plant = plant_model(&b.sim.plant);
    let margins = |name: &str| {
        let (i, spec) = s
            .law
            .iter()
            .enumerate()
            .find(|(_, l)| l.display_name() == name)
            .unwrap();
        let prepared = spec
            .prepare_on(&s, &b.sim, &path, &format!("law[{i}]"))
            .unwrap();
        plant_margins(spec, &prepared, &b.sim.cell(), plant).expect("certified")
    };
    let d0 = s.plant.dead_time_cycles;
    let pd = margins("pd-best");
    let (_, d_hi) = pd.dead_time_cycles;
    let (_, f_hi) = pd.lag_factor;
    assert!(
        d_hi < d0 + 8 && f_hi < 5.0,
        "{pd:?}: the PD's margins end in the scan"
    );
    assert_eq!(
        verdict(&s, &path, "pd-best", d_hi, 1.0),
        Verdict::Stable,
        "{pd:?}"
    );
    assert_ne!(
        verdict(&s, &path, "pd-best", d_hi + 1, 1.0),
        Verdict::Stable,
        "{pd:?}"
    );
    assert_eq!(
        verdict(&s, &path, "pd-best", d0, f_hi),
        Verdict::Stable,
        "{pd:?}"
    );
    let beyond = [1.25, 1.5, 2.0, 3.0, 5.0]
        .into_iter()
        .find(|&f| f > f_hi)
        .unwrap();
    assert_ne!(
        verdict(&s, &path, "pd-best", d0, beyond),
        Verdict::Stable,
        "{pd:?} ×{beyond}"
    );
    let eq6 = margins("eq6");
    assert!(eq6.dead_time_cycles.1 > d_hi + 4, "{eq6:?} against {pd:?}");
    assert_eq!(
        verdict(&s, &path, "eq6", eq6.dead_time_cycles.1, eq6.lag_factor.1),
        Verdict::Stable,
        "{eq6:?}"
    );
}
