//! Issue 31: a static contour as a map over the path (`predictor = "map"`). Measured on the
//! Fig. 5 cell, whose arc passes over the same cable every ≈ 5.7 s, on the evaluated contour and
//! on two contours it was not written for (other seeds), per pass: on the first pass the map
//! has nothing ahead and the law is the recommended `adaptive` (within 2 %); on later passes it
//! reads the contour where the tool will be and the error falls towards the oracle's. Where the
//! reference has no path coordinate (a fixed pose over a moving part) the map never predicts
//! and the law is `adaptive` exactly.

use outerloop_sim::laws::{
    DesiredSpec, FeedforwardSpec, IdentifySpec, LawSpec, PredictorKind, PredictorSpec,
};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::LogRow;
use outerloop_sim::scenario::Scenario;

fn load(file: &str) -> (Scenario, String) {
    let path = format!("{}/../../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
    (Scenario::load(std::path::Path::new(&path)).unwrap(), path)
}

fn law(name: &str, predictor: PredictorKind) -> LawSpec {
    LawSpec::Desired(DesiredSpec {
        name: Some(name.into()),
        predictor: PredictorSpec::of(predictor),
        feedforward: FeedforwardSpec::Identify(IdentifySpec::default()),
        ..DesiredSpec::default()
    })
}

/// The rows of each law in `laws` on `s`.
fn rows(s: &Scenario, path: &str, laws: &[LawSpec]) -> Vec<Vec<LogRow>> {
    let b = s.build(path).unwrap();
    laws.iter()
        .map(|spec| {
            let mut l = spec.build(s, &b.sim, b.reference, path, "law").unwrap();
            let r = b.sim.run(l.as_mut());
            assert!(r.summary.stable, "{:?}", r.summary);
            r.rows
        })
        .collect()
}

/// RMS ground-truth error over `[from, to)` s, m.
fn rms(rows: &[LogRow], from: f64, to: f64) -> f64 {
    let e: Vec<f64> = rows
        .iter()
        .filter(|r| (from..to).contains(&(r.t_ns as f64 * 1e-9)))
        .map(|r| r.error_m)
        .collect();
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

/// The rows of `adaptive` and of `other` on `file` (with `contour_seed`, if given, and
/// `duration_s`, if given).
fn against_adaptive(
    file: &str,
    seed: Option<u64>,
    duration_s: Option<f64>,
    other: PredictorKind,
) -> (Vec<LogRow>, Vec<LogRow>) {
    let (mut s, path) = load(file);
    if seed.is_some() {
        s.environment.contour_seed = seed;
    }
    if let Some(d) = duration_s {
        s.duration_s = d;
    }
    let mut r = rows(
        &s,
        &path,
        &[
            law("adaptive", PredictorKind::Adaptive),
            law("other", other),
        ],
    );
    let b = r.pop().unwrap();
    (r.pop().unwrap(), b)
}

/// Whether two runs commanded the same joints in every cycle.
fn same_commands(a: &[LogRow], b: &[LogRow]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.q_command == y.q_command)
}

#[test]
fn the_map_learns_a_static_contour_pass_by_pass() {
    for seed in [None, Some(7), Some(23)] {
        let (adaptive, map) = &against_adaptive("fig5_cable.toml", seed, None, PredictorKind::Map);
        // The first pass after the start-up (2–5 s: the map holds only what lies behind).
        let (a1, m1) = (rms(adaptive, 2.0, 5.0), rms(map, 2.0, 5.0));
        assert!(m1 <= 1.02 * a1, "seed {seed:?}: first pass {m1} vs {a1}");
        // The last passes (20–30 s).
        let (a, m) = (rms(adaptive, 20.0, 30.0), rms(map, 20.0, 30.0));
        assert!(m < 0.6 * a, "seed {seed:?}: later passes {m} vs {a}");
        // From the second pass on, every 5 s below 0.8× the first pass, and the last below
        // the second: the error falls as the passes add up.
        let passes: Vec<f64> = (1..6)
            .map(|p| rms(map, 5.0 * p as f64, 5.0 * (p + 1) as f64))
            .collect();
        assert!(
            passes.iter().all(|&p| p < 0.8 * m1) && passes[4] < passes[0],
            "seed {seed:?}: first {m1}, then {passes:?}"
        );
    }
}

#[test]
fn without_a_path_coordinate_the_map_is_its_fallback() {
    let (a, m) = against_adaptive("moving_conveyor.toml", None, Some(6.0), PredictorKind::Map);
    assert!(
        same_commands(&a, &m),
        "the map predicted without a path coordinate"
    );
}

/// The map as a candidate of the supervised bank (`adaptive-map`): the same commands as
/// `adaptive` until the supervisor first chooses the map (never on the first pass, where the
/// map holds nothing ahead), then better on the later passes over a static contour; without a
/// path coordinate it is `adaptive` exactly.
#[test]
fn the_supervised_bank_takes_the_map_only_where_it_predicts_better() {
    for seed in [None, Some(7), Some(23)] {
        let (adaptive, mapped) =
            &against_adaptive("fig5_cable.toml", seed, None, PredictorKind::AdaptiveMap);
        // The first pass: the same commands (to the reference's first reversal, ≈ 5.7 s).
        let first = adaptive
            .iter()
            .zip(mapped)
            .take_while(|(a, _)| a.t_ns < 5_000_000_000)
            .all(|(a, m)| a.q_command == m.q_command);
        assert!(first, "seed {seed:?}: the map was chosen on the first pass");
        // The start of the second pass (the reversal at ≈ 5.7 s): the map is judged only on
        // what it reads itself, from the reversal on, not on its fallback's first pass, so it
        // takes over at once (0.21–0.37× here; judged on its fallback too, 0.52–0.96×).
        let (a, m) = (rms(adaptive, 6.0, 8.0), rms(mapped, 6.0, 8.0));
        assert!(m < 0.7 * a, "seed {seed:?}: second pass {m} vs {a}");
        let (a, m) = (rms(adaptive, 20.0, 30.0), rms(mapped, 20.0, 30.0));
        assert!(m < 0.9 * a, "seed {seed:?}: later passes {m} vs {a}");
    }
    let (a, m) = against_adaptive(
        "moving_conveyor.toml",
        None,
        Some(6.0),
        PredictorKind::AdaptiveMap,
    );
    assert!(
        same_commands(&a, &m),
        "the map candidate predicted without a path coordinate"
    );
}

/// A contour that is not the same from pass to pass (the part sways by 5 mm with a 7 s period,
/// not a multiple of the passes): the map alone follows what it saw a pass ago and is far off;
/// the supervised bank leaves the map and stays within 6 % of `adaptive` (measured 3.7 %: it
/// takes the map just after each reversal, where the spots were seen a moment ago and agree,
/// and leaves it as they age; ≤ 5.1 % over 1–20 mm of sway, docs/experiments.md). The verdict
/// on the map can say no, and says it here.
#[test]
fn on_a_swaying_contour_the_bank_leaves_the_map() {
    let (mut s, path) = load("static_map.toml");
    s.environment.sway_m = [0.005, 0.0, 0.0];
    s.environment.sway_period_s = 7.0;
    let r = rows(
        &s,
        &path,
        &[
            law("adaptive", PredictorKind::Adaptive),
            law("map", PredictorKind::Map),
            law("adaptive-map", PredictorKind::AdaptiveMap),
        ],
    );
    let (a, m, am) = (
        rms(&r[0], 2.0, 30.0),
        rms(&r[1], 2.0, 30.0),
        rms(&r[2], 2.0, 30.0),
    );
    assert!(
        m > 3.0 * a,
        "the map alone on a swaying contour: {m} vs {a}"
    );
    assert!(am < 1.06 * a, "the bank with the map: {am} vs {a}");
    assert!(am < 0.2 * m, "the bank follows the map: {am} vs {m}");
}

/// Issue 31 item 5: the map saved after a run (what `outerloop run` and `drive` write) starts
/// the next run on the same part — the same contour, other camera noise (`seed = 2`,
/// `contour_seed` kept) — from what the first saw: its first pass is below half of the first
/// run's and of `adaptive`'s, and the whole run below the first run's. A file that does not
/// fit the law (other bins) or is tampered with is refused naming the field.
#[test]
fn a_saved_map_starts_the_next_run_on_the_same_part() {
    let (s, path) = load("static_map.toml");
    let b = s.build(&path).unwrap();
    let spec = law("map", PredictorKind::Map);
    let mut l = spec.build(&s, &b.sim, b.reference, &path, "law").unwrap();
    let (first, map) = b
        .sim
        .run_keeping_map(l.as_mut(), &mut outerloop_sim::runner::Discard);
    assert!(first.stable);
    let map = map.expect("the map law holds a map after its run");
    let dir = std::env::temp_dir().join(format!("outerloop-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = outerloop_sim::map_file::MapFile::from_state(
        &map,
        outerloop_sim::artifact::Provenance {
            tool: "test".into(),
            source: path.clone(),
            source_kind: "simulation".into(),
            robot: None,
            cycle_ms: 12.0,
            rows: first.cycles as usize,
            residual: None,
            created_utc: "2026-12-24T00:00:00Z".into(),
        },
    );
    let saved = dir.join("map.toml");
    std::fs::write(&saved, file.to_toml()).unwrap();
    // The next run: the same part, other noise.
    let (mut next, _) = load("static_map.toml");
    next.seed = 2;
    next.environment.contour_seed = Some(s.environment.contour_seed.unwrap_or(s.seed));
    let loaded = |bin_m: f64| {
        let mut l = law("map, loaded", PredictorKind::Map);
        if let LawSpec::Desired(d) = &mut l
            && let PredictorSpec::Map(m) = &mut d.predictor
        {
            m.map_file = Some(saved.display().to_string());
            m.map_bin_m = bin_m;
        }
        l
    };
    let r = rows(
        &next,
        &path,
        &[
            law("adaptive", PredictorKind::Adaptive),
            law("map", PredictorKind::Map),
            loaded(0.008),
        ],
    );
    let (a1, m1, l1) = (
        rms(&r[0], 2.0, 5.0),
        rms(&r[1], 2.0, 5.0),
        rms(&r[2], 2.0, 5.0),
    );
    eprintln!("first pass: adaptive {a1:e}, map {m1:e}, loaded map {l1:e}");
    assert!(l1 < 0.5 * m1 && l1 < 0.5 * a1, "{l1} vs {m1}, {a1}");
    let (m, l) = (rms(&r[1], 2.0, 30.0), rms(&r[2], 2.0, 30.0));
    assert!(l < m, "over the run: loaded {l} vs {m}");
    // Another bin width: refused, naming the file and both widths.
    let b2 = next.build(&path).unwrap();
    let e = loaded(0.004)
        .prepare_on(&next, &b2.sim, &path, "law")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("map_file") && e.contains("0.008") && e.contains("0.004"),
        "{e}"
    );
    // Tampered files: each refused naming what is wrong.
    let text = file.to_toml();
    let first_bin = format!("index = {}", map.bins[0].0);
    // The first line starting with `key` replaced by `line`.
    let with_line = |key: &str, line: &str| {
        let at = text.find(key).unwrap();
        let end = at + text[at..].find('\n').unwrap();
        format!("{}{line}{}", &text[..at], &text[end..])
    };
    for (bad, expect) in [
        (
            with_line("weight = [", "weight = [-1.0, 0.0, 0.0]"),
            "weight",
        ),
        (with_line("mean = [", "mean = [nan, 0.0, 0.0]"), "mean"),
        (text.replacen(&first_bin, "index = 4096", 1), "index"),
        (
            text.replacen(&first_bin, &format!("index = {}", map.bins[1].0), 1),
            "twice",
        ),
        (text.replacen("bin_m = 0.008", "bin_m = -1.0", 1), "bin_m"),
        (
            text.replacen("[provenance]", "[provenance]\nextra = 1", 1),
            "extra",
        ),
        (
            text.split("[provenance]").next().unwrap().to_owned(),
            "provenance",
        ),
    ] {
        std::fs::write(&saved, &bad).unwrap();
        let e = loaded(0.008)
            .prepare_on(&next, &b2.sim, &path, "law")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("map_file") && e.contains(expect),
            "{expect}: {e}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 31 item 3: the look-ahead law writes its camera's rows into the path map and reads
/// them from it where the contour is static. With rows on one side only (after each reversal
/// every row lies behind the tool) the map keeps what the rows saw on the way out: below half
/// of `adaptive` (measured 0.25×; the pooled rows of the recent fields alone were 0.83×). On
/// a part that sways between passes the map is wrong, and the law's supervisor keeps to the
/// recent rows: far below the map alone (measured 0.13×).
#[test]
fn the_look_ahead_law_reads_its_rows_from_the_map_where_the_contour_is_static() {
    let ahead_only = |name: &str, p: PredictorKind| {
        let mut l = law(name, p);
        if let LawSpec::Desired(d) = &mut l {
            d.sensing.sensor = Some(1);
        }
        l
    };
    // The RMS after the start-up of two laws on the look-ahead cell with `sway_m` of sway.
    let pair = |sway_m: f64, laws: [LawSpec; 2]| {
        let (mut s, path) = load("lookahead.toml");
        s.environment.sway_m = [sway_m, 0.0, 0.0];
        s.environment.sway_period_s = 7.0;
        let r = rows(&s, &path, &laws);
        (rms(&r[0], 2.0, 30.0), rms(&r[1], 2.0, 30.0))
    };
    let (a, la) = pair(
        0.0,
        [
            law("adaptive", PredictorKind::Adaptive),
            ahead_only("look-ahead", PredictorKind::LookAhead),
        ],
    );
    assert!(la < 0.5 * a, "static: look-ahead {la} vs adaptive {a}");
    let (la, m) = pair(
        0.005,
        [
            ahead_only("look-ahead", PredictorKind::LookAhead),
            ahead_only("map", PredictorKind::Map),
        ],
    );
    assert!(
        la < 0.25 * m,
        "swaying: look-ahead {la} vs the map alone {m}"
    );
}
