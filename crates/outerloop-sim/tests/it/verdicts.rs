//! The run verdict must be able to say no in each of its ways, and the certificate of the law
//! as built must agree with it where the linear model applies.

use outerloop_sim::certify::{certify_law, plant_model};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::{Summary, Verdict};
use outerloop_sim::scenario::Scenario;

fn load(file: &str) -> (Scenario, String) {
    let path = format!("{}/../../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
    (Scenario::load(std::path::Path::new(&path)).unwrap(), path)
}

/// Runs the named laws of `s`.
fn run(s: &Scenario, path: &str, laws: &[&str]) -> Vec<Summary> {
    let b = s.build(path).unwrap();
    laws.iter()
        .map(|name| {
            let spec = s.law.iter().find(|l| l.display_name() == *name).unwrap();
            let mut law = spec.build(s, &b.sim, b.reference, path, "law").unwrap();
            b.sim.run(law.as_mut()).summary
        })
        .collect()
}

#[test]
fn eq16_with_hold_at_k_delta_7_is_a_limit_cycle_not_stable() {
    // Fig. 6's eq. 16 + hold: linearly unstable (ρ ≈ 1.0036 per cycle), bounded by the plant's
    // limits; both the nominal and the probed run settle on the same oscillation.
    let (s, path) = load("fig6_cable.toml");
    let r = run(&s, &path, &["eq6,eq16,smooth", "eq19+ff,observer"]);
    assert_eq!(r[0].verdict, Verdict::LimitCycle, "{:?}", r[0]);
    assert!(!r[0].stable);
    assert_eq!(r[1].verdict, Verdict::Stable, "{:?}", r[1]);
    assert!(r[1].stable);
    // The certificate says the same before running.
    let b = s.build(&path).unwrap();
    let plant = plant_model(&b.sim.plant);
    for (name, stable) in [("eq6,eq16,smooth", false), ("eq19+ff,observer", true)] {
        let spec = s.law.iter().find(|l| l.display_name() == name).unwrap();
        let prepared = spec.prepare_on(&s, &b.sim, &path, "law").unwrap();
        let c = certify_law(spec, &prepared, &b.sim.cell(), plant);
        assert_eq!(c.certified(), stable, "{name}: {c:?}");
    }
}

#[test]
fn pd_with_a_long_camera_delay_loses_the_cable_and_says_so() {
    // The paper's PD gains with the camera's delay raised from 24 to 96 ms: the oscillation
    // carries the cable out of the field of view; most samples carry no detection.
    let (mut s, path) = load("fig5_cable.toml");
    s.duration_s = 20.0;
    s.sensor[0].delay_ms = 96.0;
    let r = run(&s, &path, &["pd", "eq6"]);
    assert_eq!(r[0].verdict, Verdict::TargetLost, "{:?}", r[0]);
    assert!(r[0].lost_fraction > 0.25, "{:?}", r[0]);
    assert!(!r[0].stable);
    // Eq. 6 with the stamp keeps it at the same delay.
    assert_eq!(r[1].verdict, Verdict::Stable, "{:?}", r[1]);
    assert!(r[1].lost_fraction < 0.01, "{:?}", r[1]);
}

#[test]
fn saturation_from_amplified_noise_is_not_a_limit_cycle() {
    // Linear extrapolation of a 2 mm-noise camera saturates the plant most of the time, but the
    // loop is stable without the limits: not a limit cycle.
    let (mut s, path) = load("fusion_unequal.toml");
    s.duration_s = 12.0;
    let r = run(&s, &path, &["camera-0-linear"]);
    assert!(r[0].final_saturated_fraction > 0.1, "{:?}", r[0]);
    assert_eq!(r[0].verdict, Verdict::Stable, "{:?}", r[0]);
}

#[test]
fn verdict_is_written_to_the_summary_in_kebab_case() {
    let (mut s, path) = load("fig6_cable.toml");
    s.duration_s = 20.0;
    let r = run(&s, &path, &["eq6,eq16,smooth"]);
    let j = serde_json::to_value(&r[0]).unwrap();
    assert_eq!(j["verdict"], "limit-cycle");
    assert_eq!(j["stable"], false);
}

#[test]
fn force_sensor_certificate_puts_the_kappa_limit_where_the_simulation_finds_it() {
    // Pressing against a block: the loop gain is the sensor's compliance in series with the
    // block's stiffness, so κ̂ may go beyond the camera's limit; the certificate's κ_max must
    // lie between a stable and an unstable simulated κ̂.
    let (mut s, path) = load("block_press.toml");
    s.duration_s = 8.0;
    s.law.retain(|l| l.display_name() == "eq6-smooth");
    let b = s.build(&path).unwrap();
    let spec = s.law[0].clone();
    let prepared = spec.prepare_on(&s, &b.sim, &path, "law").unwrap();
    let c = certify_law(&spec, &prepared, &b.sim.cell(), plant_model(&b.sim.plant));
    let k_max = c.certificate.and_then(|k| k.kappa_max).unwrap();
    assert!(k_max > 3.5 && k_max < 8.0, "{c:?}");
    for (kappa, stable) in [(0.95 * k_max, true), (1.08 * k_max, false)] {
        let mut t = s.clone();
        t.law[0].sensing_mut().unwrap().kappa = kappa;
        let r = run(&t, &path, &["eq6-smooth"]);
        assert_eq!(r[0].stable, stable, "κ̂ {kappa} (limit {k_max}): {:?}", r[0]);
    }
}

#[test]
fn a_run_whose_samples_never_arrive_is_target_lost() {
    // A processing delay longer than the run: every law holds its start for ever. Not stable.
    let (mut s, path) = load("delay_sweep.toml");
    s.duration_s = 6.0;
    s.sensor[0].delay_ms = 50_000.0;
    let r = run(&s, &path, &["pd", "eq6"]);
    for x in &r {
        assert_eq!(x.verdict, Verdict::TargetLost, "{x:?}");
        assert!(!x.stable);
    }
}

/// Issue 29: the switching law certified by small gain, checked in the simulation. On the
/// Fig. 5 cell (and its families' axes that move the loop: the delay, the cycle), every κ̂ the
/// certificate calls stable for the recommended `adaptive + ff` runs stable (probe and
/// limit-cycle checks of the verdict); the first bank, `adaptive-eq19`, is refused by name (its
/// online eq. 19 candidates are not linear), and the map as a candidate is bounded for every
/// reference motion: certified without the feedforward, refused with the identified one (whose
/// weights of the horizon sum to ≈ 41 in absolute value).
#[test]
fn the_certified_switching_law_runs_stable_wherever_the_certificate_says_so() {
    let (base, path) = load("fig5_cable.toml");
    let kb = |kappa: f64| {
        let mut l = outerloop_sim::laws::LawSpec::from_toml(
            "name = \"kb\"\npredictor = \"adaptive\"\nfeedforward = \"identify\"",
        )
        .unwrap();
        l.sensing_mut().unwrap().kappa = kappa;
        l
    };
    let mut certified = 0;
    // (delay, cycle, capture phase): at 4 ms the captures fall on cycle instants unless the
    // camera's phase puts them between cycles.
    for (delay_ms, cycle_ms, phase_ms) in [
        (24.0, 12.0, 0.0),
        (60.0, 12.0, 0.0),
        (24.0, 4.0, 0.0),
        (24.0, 4.0, 1.0),
    ] {
        let mut s = base.clone();
        s.duration_s = 12.0;
        s.sensor[0].delay_ms = delay_ms;
        s.sensor[0].phase_ms = phase_ms;
        s.plant.cycle_ms = cycle_ms;
        s.law = vec![kb(1.0)];
        let b = s.build(&path).unwrap();
        let plant = plant_model(&b.sim.plant);
        let prepared = s.law[0].prepare_on(&s, &b.sim, &path, "law").unwrap();
        let c = certify_law(&s.law[0], &prepared, &b.sim.cell(), plant);
        let k = c.switched.clone().unwrap_or_else(|| panic!("{c:?}"));
        assert!(
            k.stable,
            "delay {delay_ms} ms, cycle {cycle_ms} ms: {}",
            c.describe()
        );
        let (lo, hi) = (k.kappa_min.unwrap(), k.kappa_max.unwrap());
        assert!(lo < 1.0 && hi > 1.0, "{k:?}");
        eprintln!(
            "delay {delay_ms} ms, cycle {cycle_ms} ms, phase {phase_ms} ms: {}",
            c.describe()
        );
        for kappa in [lo * 1.01, 0.5 * (lo + 1.0), 0.5 * (1.0 + hi), hi * 0.99] {
            let mut t = s.clone();
            t.law = vec![kb(kappa)];
            let r = run(&t, &path, &["kb"]);
            assert!(
                r[0].stable,
                "delay {delay_ms} ms, cycle {cycle_ms} ms: κ̂ {kappa} certified in [{lo}, {hi}] but {:?}",
                r[0].verdict
            );
            certified += 1;
        }
    }
    assert_eq!(certified, 16);
    let b = base.build(&path).unwrap();
    let certify = |law: &str| {
        let spec = outerloop_sim::laws::LawSpec::from_toml(law).unwrap();
        let prepared = spec.prepare_on(&base, &b.sim, &path, "law").unwrap();
        certify_law(&spec, &prepared, &b.sim.cell(), plant_model(&b.sim.plant))
    };
    // The first bank: refused, naming the candidate.
    let c = certify("name = \"a\"\npredictor = \"adaptive-eq19\"\nfeedforward = \"identify\"");
    assert!(!c.certified());
    let note = c.note.clone().unwrap_or_default();
    assert!(
        note.contains("online-eq19") && note.contains("not linear"),
        "{note}"
    );
    // The map bounded: without the feedforward each command weighs the observations by at
    // most 2 (its reading) × 1, and through G (2.5 %) that is far below the Kalman
    // candidates' probed gains; with the identified feedforward the map keeps each command
    // within map_command_limit (default 4), so the map is again not the worst candidate and
    // the bank keeps adaptive+ff's κ̂ range. Without a working limit (1000) the bound, 2 ×
    // the horizon's Σ|c_i|, says no.
    let c = certify("name = \"m\"\npredictor = \"adaptive-map\"");
    let k = c.switched.clone().unwrap_or_else(|| panic!("{c:?}"));
    assert!(
        k.stable && k.worst_candidate != "path-map",
        "{}",
        c.describe()
    );
    let c = certify("name = \"m\"\npredictor = \"adaptive-map\"\nfeedforward = \"identify\"");
    let k = c.switched.clone().unwrap_or_else(|| panic!("{c:?}"));
    assert!(
        k.stable && k.worst_candidate != "path-map",
        "{}",
        c.describe()
    );
    let recommended = certify("name = \"a\"\npredictor = \"adaptive\"\nfeedforward = \"identify\"");
    let r = recommended.switched.clone().unwrap();
    assert_eq!((k.kappa_min, k.kappa_max), (r.kappa_min, r.kappa_max));
    let c = certify(
        "name = \"m\"\npredictor = \"adaptive-map\"\nfeedforward = \"identify\"\nmap_command_limit = 1000.0",
    );
    let unlimited = c.switched.clone().unwrap_or_else(|| panic!("{c:?}"));
    assert!(
        !unlimited.stable && unlimited.worst_candidate == "path-map",
        "{}",
        c.describe()
    );
    // And the certified map law runs stable at the ends of its certified range, over passes
    // where the map is read (the Fig. 5 cell reverses every ≈ 5.7 s).
    let (lo, hi) = (k.kappa_min.unwrap(), k.kappa_max.unwrap());
    for kappa in [lo * 1.01, hi * 0.99] {
        let mut t = base.clone();
        t.duration_s = 20.0;
        let mut l = outerloop_sim::laws::LawSpec::from_toml(
            "name = \"m\"\npredictor = \"adaptive-map\"\nfeedforward = \"identify\"",
        )
        .unwrap();
        l.sensing_mut().unwrap().kappa = kappa;
        t.law = vec![l];
        let r = run(&t, &path, &["m"]);
        assert!(r[0].stable, "κ̂ {kappa} in [{lo}, {hi}]: {:?}", r[0].verdict);
    }
    // A camera that sees ahead writes its rows into the map, through a coupling the
    // certificate does not model: refused, even without the feedforward.
    let (la, la_path) = load("lookahead.toml");
    let b = la.build(&la_path).unwrap();
    let spec =
        outerloop_sim::laws::LawSpec::from_toml("name = \"m\"\npredictor = \"adaptive-map\"")
            .unwrap();
    let prepared = spec.prepare_on(&la, &b.sim, &la_path, "law").unwrap();
    let c = certify_law(&spec, &prepared, &b.sim.cell(), plant_model(&b.sim.plant));
    assert!(!c.certified(), "{}", c.describe());
    assert!(c.note.unwrap_or_default().contains("look-ahead rows"));
}
