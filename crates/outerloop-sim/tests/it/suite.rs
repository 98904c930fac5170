//! The accuracy suite: instances that share no path, goals that can say no, and the ranking of
//! the laws on a short Fig. 5 family.

use outerloop_sim::prelude::*;
use outerloop_sim::runner::Verdict;
use outerloop_sim::suite::{self, FamilyResult, LawResult, Role, Settings};

/// Every family's fitting and evaluated instances, and every two families, differ in their
/// contour seed and noise seed; the two instances of a family are different paths.
#[test]
fn suite_instances_never_share_a_path() {
    let fams = suite::families();
    let mut seeds = std::collections::HashSet::new();
    for (i, f) in fams.iter().enumerate() {
        let fit = f.instance(i, Role::Fit, 5.0);
        let eval = f.instance(i, Role::Eval, 5.0);
        for s in [&fit, &eval] {
            assert!(seeds.insert(s.seed), "{}: seed {} reused", f.name, s.seed);
            assert!(
                seeds.insert(s.environment.contour_seed.unwrap() + 1_000_000),
                "{}: contour seed reused",
                f.name
            );
        }
        let (a, b) = (fit.build("fit").unwrap(), eval.build("eval").unwrap());
        let truth = |sim: &outerloop_sim::runner::Simulation| match &sim.env {
            outerloop_sim::env::Environment::Contour { contour, .. } => (0..50)
                .map(|k| contour.radius(-0.15 + 0.006 * k as f64))
                .collect::<Vec<_>>(),
            _ => panic!("{}: not a contour", f.name),
        };
        assert_ne!(
            truth(&a.sim),
            truth(&b.sim),
            "{}: the same path twice",
            f.name
        );
    }
}

fn law(name: &str, rms_mm: f64, verdict: Verdict) -> LawResult {
    LawResult {
        law: name.into(),
        rms_m: rms_mm * 1e-3,
        max_m: 2.0 * rms_mm * 1e-3,
        verdict,
        gains: None,
        first_pass_rms_m: rms_mm * 1e-3,
        later_passes_rms_m: rms_mm * 1e-3,
    }
}

fn family(name: &str, pd: f64, adaptive: f64, floor: f64, verdict: Verdict) -> FamilyResult {
    FamilyResult {
        family: name.into(),
        axis: "shape".into(),
        what: String::new(),
        laws: vec![
            law("pd-eval", pd, Verdict::Stable),
            law("eq19+ff", floor, Verdict::Stable),
            law("eq19+ff-x", floor * 1.1, Verdict::Stable),
            law(suite::RECOMMENDED, adaptive, verdict),
            // The map over repeated passes: 0.7× the recommended law, the same first pass.
            LawResult {
                first_pass_rms_m: adaptive * 1e-3,
                ..law(suite::STATIC_CONTOUR, 0.7 * adaptive, verdict)
            },
            law("floor", floor, Verdict::Stable),
            law("oracle", 0.1, Verdict::Stable),
        ],
    }
}

/// The goals are met by numbers that meet them and missed otherwise; a recommended law that is
/// not stable counts as infinitely bad, whatever its RMS.
#[test]
fn suite_goals_can_say_no() {
    let met =
        |rs: &[FamilyResult]| -> Vec<bool> { suite::goals(rs).iter().map(|g| g.met).collect() };
    let good = vec![
        family("a", 1.0, 0.5, 0.45, Verdict::Stable),
        family("b", 1.0, 0.55, 0.5, Verdict::Stable),
        family("c", 1.0, 0.8, 0.7, Verdict::Stable),
    ];
    // The map law: 0.7 × (0.5, 0.55, 0.8) = 0.35, 0.385, 0.56 of the PD.
    assert_eq!(met(&good), [true, true, true, true, true, true, true]);
    // One family where the PD wins: the per-family goal fails, the median still holds.
    let mut one_bad = good.clone();
    one_bad[2] = family("c", 1.0, 1.05, 1.0, Verdict::Stable);
    assert_eq!(met(&one_bad), [true, false, true, true, true, true, true]);
    // Far from the floor.
    let mut far = good.clone();
    far[0] = family("a", 1.0, 0.5, 0.3, Verdict::Stable);
    assert_eq!(met(&far), [true, true, false, true, true, true, true]);
    // A limit cycle with a small RMS is not a result (and moves the median to 0.8).
    let mut cycling = good.clone();
    cycling[1] = family("b", 1.0, 0.1, 0.5, Verdict::LimitCycle);
    assert!(cycling[1].r1().is_infinite());
    assert_eq!(
        met(&cycling),
        [false, false, false, true, false, false, false]
    );
    // The map law: above 0.4× in the median, above 0.9× somewhere, a worse first pass.
    let mut map = good.clone();
    for f in &mut map {
        f.laws[4].rms_m *= 1.3;
    }
    assert!(!met(&map)[4]);
    map[2].laws[4].rms_m = 0.95e-3;
    assert!(!met(&map)[5]);
    let mut first = good.clone();
    first[0].laws[4].first_pass_rms_m *= 1.05;
    assert_eq!(met(&first), [true, true, true, true, true, true, false]);
}

/// On a short Fig. 5 family: the recommended law beats the PD tuned on the very instance it is
/// measured on, is within 1.25× of the in-sample eq. 19 floor, and the oracle is below both.
#[test]
fn suite_ranks_the_laws_on_the_fig5_family() {
    let settings = Settings {
        duration_s: 10.0,
        kp: vec![0.2, 0.4],
        kd: vec![0.3, 0.6],
        refine: false,
    };
    let fams = suite::families();
    let r = suite::run_family(0, &fams[0], &settings).unwrap();
    let names: Vec<&str> = r.laws.iter().map(|l| l.law.as_str()).collect();
    assert_eq!(
        names,
        [
            "pd-paper",
            "pd-fit",
            "pd-eval",
            "eq6",
            "eq19+ff",
            "eq19+ff-x",
            "adaptive+ff",
            "adaptive-eq19+ff",
            "map+ff",
            "adaptive-map+ff",
            "floor",
            "oracle"
        ]
    );
    for l in &r.laws {
        assert_eq!(l.verdict, Verdict::Stable, "{}", l.law);
    }
    let (adaptive, pd, floor, oracle) = (
        r.score(suite::RECOMMENDED),
        r.score("pd-eval"),
        r.score("floor"),
        r.score("oracle"),
    );
    assert!(
        adaptive < 0.8 * pd,
        "adaptive {adaptive:e} vs tuned PD {pd:e}"
    );
    // The certified bank keeps the accuracy of the first one (with online eq. 19).
    let eq19 = r.score("adaptive-eq19+ff");
    assert!(
        adaptive < 1.1 * eq19,
        "adaptive {adaptive:e} vs adaptive-eq19 {eq19:e}"
    );
    assert!(
        adaptive < 1.25 * floor,
        "adaptive {adaptive:e} vs floor {floor:e}"
    );
    assert!(oracle < 0.5 * adaptive.min(floor), "oracle {oracle:e}");
    // Per pass (the arc turns back after ≈ 5.7 s): every law has both; the map, with nothing
    // ahead on the first pass, is no worse than the recommended law there (issue 31: ≤ 1.02×),
    // and better on the later pass.
    for l in &r.laws {
        assert!(
            l.first_pass_rms_m > 0.0 && l.later_passes_rms_m > 0.0,
            "{}: {} / {}",
            l.law,
            l.first_pass_rms_m,
            l.later_passes_rms_m
        );
    }
    let pass = |name: &str| {
        let l = r.laws.iter().find(|l| l.law == name).unwrap();
        (l.first_pass_rms_m, l.later_passes_rms_m)
    };
    let ((a1, a2), (m1, m2)) = (pass(suite::RECOMMENDED), pass("map+ff"));
    assert!(m1 <= 1.02 * a1, "first pass: map {m1:e}, adaptive {a1:e}");
    assert!(m2 < 0.8 * a2, "later passes: map {m2:e}, adaptive {a2:e}");
    // The PD tuned on the evaluated instance is at least as good as the one tuned elsewhere.
    assert!(pd <= r.score("pd-fit") + 1e-12);
    // Unknown families are refused by name.
    let e = suite::run(Some(&["fig6".into()]), &settings)
        .unwrap_err()
        .to_string();
    assert!(e.contains("fig6") && e.contains("fig5"), "{e}");
}
