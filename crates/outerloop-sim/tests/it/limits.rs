//! Generated bad inputs: every numeric scenario field of `outerloop_sim::limits::RANGES`, set to
//! NaN, ±infinity, just outside its range and far outside, is refused with an error that names
//! the field (with its array index) — before anything is simulated.

use outerloop_sim::prelude::*;
use std::time::{Duration, Instant};

use outerloop_sim::limits::{MAX_CYCLES_TOTAL, RANGES};
use outerloop_sim::scenario::Scenario;

/// The Fig. 5 scenario with a second sensor and a switch, so that every field exists to be
/// spoiled.
fn base() -> String {
    with_extras(Scenario::paper_cable())
}

/// `s` as text, with a second camera and a task switch to it.
fn with_extras(s: Scenario) -> String {
    let mut text = s.to_toml().unwrap();
    text.push_str("\n[[sensor]]\nkind = \"camera\"\nmeasured = [\"x\"]\nnoise_std = 0.0002\n");
    text.push_str("\n[task.switch]\nto_sensor = 1\nat_s = 5.0\nto_components = [\"x\"]\nto_desired = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n");
    text
}

/// The base in which the field at `path` acts (a field written where it does not act is
/// refused as such, before its range: the range would not be what is checked): the section's
/// kind that reads it, and for a law's field a law that reads it.
fn base_for(path: &str) -> String {
    let mut s = Scenario::paper_cable();
    let e = &mut s.environment;
    match path {
        "reference.xyz_m" => s.reference.kind = "fixed".into(),
        "environment.step_m" => e.shape = "steps".into(),
        "environment.wall_from_deg" | "environment.wall_to_deg" | "environment.stiffness_n_m" => {
            e.wall = "outside".into()
        }
        "environment.point_m" | "environment.normal" => e.kind = "block".into(),
        "environment.velocity_m_s" | "environment.speed_changes" => e.kind = "conveyor".into(),
        "environment.gravity_m_s2" => e.kind = "parabola".into(),
        "sensor.tip_m" | "sensor.compliance_m_per_n" | "sensor.compliance_rad_per_nm" => {
            s.sensor[0].kind = "force".into()
        }
        "environment.amplitude_vec_m"
        | "environment.period_s"
        | "environment.phase_deg"
        | "environment.period_drift_s_per_s" => e.kind = "oscillation".into(),
        _ => {}
    }
    if let Some(field) = path.strip_prefix("law.") {
        let fields = match field {
            "kp" | "kd" => "kind = \"pd\"",
            "k_delta" => "source = \"commanded\"",
            "observer_dead_time_cycles" | "observer_time_constant_ms" => "source = \"observer\"",
            "n_p" | "fit_duration_s" | "ridge" => "predictor = \"extrapolate\"",
            "latency_cycles" => "predictor = \"linear\"",
            "map_bin_m" => "predictor = \"map\"",
            "map_command_limit" => "predictor = \"adaptive-map\"\nfeedforward = \"identify\"",
            "forgetting" => "predictor = \"conveyor\"\nsupervise = false",
            "period_s" => "predictor = \"oscillation\"",
            "gravity_m_s2" => "predictor = \"parabola\"",
            "smoothing_max_speed_m_s" | "smoothing_max_accel_m_s2" => "smoothing = true",
            "identify_duration_s" | "identify_max_n_d" => "feedforward = \"identify\"",
            "fuse" | "fuse_desired" | "fusion_aging_m_per_s" => "fuse = [1]",
            _ => "",
        };
        s.law = vec![outerloop_sim::laws::LawSpec::from_toml(fields).unwrap()];
    }
    with_extras(s)
}

/// `key = value` written into the section of `path` (`sensor.delay_ms` → the first
/// `[[sensor]]`), replacing the key there if present, else appended to that section.
fn with_value(text: &str, path: &str, value: &str) -> String {
    let (section, key) = match path.rsplit_once('.') {
        Some((s, k)) => (s, k),
        None => ("", path),
    };
    let header_table = format!("[{section}]");
    let header_array = format!("[[{section}]]");
    let mut out = Vec::new();
    let mut inside = section.is_empty();
    let mut seen_section = section.is_empty();
    let mut done = false;
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            if inside && !done {
                out.push(format!("{key} = {value}"));
                done = true;
            }
            inside = !seen_section && (t == header_table || t == header_array);
            seen_section |= inside;
        }
        if inside && !done && t.split('=').next().map(str::trim) == Some(key) {
            out.push(format!("{key} = {value}"));
            done = true;
            continue;
        }
        out.push(line.to_owned());
    }
    if !done {
        if !seen_section {
            out.push(header_table);
        }
        out.push(format!("{key} = {value}"));
    }
    out.join("\n") + "\n"
}

/// How the field is written: scalar, array of three or six, or a list of `[t, [..]]` points.
fn shape(path: &str) -> &'static str {
    match path {
        "environment.speed_changes" => "points3",
        "task.desired_profile" => "points6",
        "task.desired"
        | "task.switch.to_desired"
        | "start_joints_deg"
        | "plant.joint_compliance_rad_per_nm" => "six",
        "law.fuse" | "sensor.lookahead_m" => "list",
        "law.fuse_desired" => "list3",
        _ if path.ends_with("_m")
            && (path.contains("xyz")
                || path.contains("point")
                || path.contains("tip")
                || path.contains("amplitude_vec")) =>
        {
            "three"
        }
        "reference.tool_abc_deg"
        | "sensor.mount_abc_deg"
        | "environment.normal"
        | "environment.velocity_m_s"
        | "environment.gravity_m_s2"
        | "sensor.compliance_m_per_n"
        | "sensor.compliance_rad_per_nm"
        | "law.kp"
        | "law.kd"
        | "law.gravity_m_s2"
        | "law.impedance_n_per_m" => "three",
        _ => "scalar",
    }
}

fn written(path: &str, v: &str) -> String {
    match shape(path) {
        "six" => format!("[{v}, 0.0, 0.0, 0.0, 0.0, 0.0]"),
        "three" => format!("[{v}, 0.0, 0.0]"),
        "list" => format!("[{v}]"),
        "list3" => format!("[[{v}, 0.0, 0.0]]"),
        "points3" => format!("[[1.0, [{v}, 0.0, 0.0]]]"),
        "points6" => format!("[[1.0, [{v}, 0.0, 0.0, 0.0, 0.0, 0.0]]]"),
        _ => v.to_owned(),
    }
}

fn integer(path: &str) -> bool {
    [
        "plant.dead_time_cycles",
        "plant.substeps",
        "environment.components",
        "task.sensor",
        "task.switch.to_sensor",
        "law.k_delta",
        "law.observer_dead_time_cycles",
        "law.n_d",
        "law.n_p",
        "law.latency_cycles",
        "law.identify_max_n_d",
        "law.fuse",
        "law.sensor",
    ]
    .contains(&path)
}

/// Values outside the range of one field.
fn bad_values(r: &outerloop_sim::limits::Range) -> Vec<String> {
    if integer(r.path) {
        let mut v = vec![format!("{}", r.max as i64 + 1), "1000000000000".to_owned()];
        v.push(if r.min >= 1.0 {
            format!("{}", r.min as i64 - 1)
        } else {
            "-1".to_owned()
        });
        v.push("nan".to_owned());
        return v;
    }
    let mut v = vec!["nan".to_owned(), "-inf".to_owned()];
    if r.max.is_finite() {
        v.push("inf".to_owned());
        v.push(format!("{:e}", r.max * 2.0 + 1.0));
    }
    v.push(if r.min_open {
        format!("{:e}", r.min)
    } else {
        format!("{:e}", r.min - (r.min.abs() * 0.5 + 1.0))
    });
    v
}

#[test]
fn every_numeric_field_out_of_range_is_refused_by_name() {
    let base = base();
    // The base itself is accepted.
    Scenario::parse(&base, "base.toml")
        .unwrap()
        .build("base.toml")
        .unwrap();
    let mut cases = 0;
    let started = Instant::now();
    for r in RANGES {
        let leaf = r.path.rsplit('.').next().unwrap();
        let base = base_for(r.path);
        for v in bad_values(r) {
            let text = with_value(&base, r.path, &written(r.path, &v));
            let t = Instant::now();
            let err = match Scenario::parse(&text, "bad.toml") {
                Err(e) => e,
                Ok(s) => match s.build("bad.toml") {
                    Err(e) => e,
                    Ok(_) => panic!("{} = {v} was accepted", r.path),
                },
            };
            let msg = err.to_string();
            assert!(
                msg.contains(leaf) && !msg.contains('\n'),
                "{} = {v}: the error does not name the field on one line: {msg}",
                r.path
            );
            // Refused for its value, not for where it is written.
            assert!(!msg.contains("does nothing"), "{} = {v}: {msg}", r.path);
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "{} = {v}: {:?}",
                r.path,
                t.elapsed()
            );
            cases += 1;
        }
    }
    assert!(cases >= 300, "{cases} cases");
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn runs_above_the_work_bound_are_refused_before_they_start() {
    let mut s = Scenario::paper_cable();
    // 12 ms cycle: MAX_CYCLES_TOTAL cycles are 18,000 s for one law.
    s.duration_s = MAX_CYCLES_TOTAL * 0.012 * 1.01;
    let e = s.build("long.toml").unwrap_err().to_string();
    assert!(e.contains("duration_s") && e.contains("cycles"), "{e}");
    let e = outerloop_sim::limits::check_work(&Scenario::paper_cable(), 1000, "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("compare --laws"), "{e}");
    // Two laws of the same name.
    let mut s = Scenario::paper_cable();
    let dup = s.law[0].clone();
    s.law.push(dup);
    let e = s.build("dup.toml").unwrap_err().to_string();
    let field = format!("law[{}].name", s.law.len() - 1);
    assert!(e.contains(&field) && e.contains("unique"), "{e}");
}

/// Issue 32: an array of the wrong length is refused naming the field and both lengths (serde's
/// fixed arrays took the first values of a longer one and dropped the rest). Every numeric
/// array of the base scenario is tried one longer and one shorter.
#[test]
fn arrays_of_the_wrong_length_are_refused_by_name() {
    let text = base();
    let mut cases = 0;
    for (i, line) in text.lines().enumerate() {
        let Some((key, value)) = line.split_once(" = [") else {
            continue;
        };
        let inner = value.trim_end_matches(']');
        if inner.is_empty() || inner.contains('"') || inner.contains('[') {
            continue;
        }
        let n = inner.split(',').count();
        let longer = format!("{key} = [{inner}, 99.0]");
        let shorter = format!(
            "{key} = [{}]",
            inner.split(',').take(n - 1).collect::<Vec<_>>().join(",")
        );
        for (spoiled, found) in [(longer, n + 1), (shorter, n - 1)] {
            let t: Vec<String> = text
                .lines()
                .enumerate()
                .map(|(j, l)| {
                    if j == i {
                        spoiled.clone()
                    } else {
                        l.to_owned()
                    }
                })
                .collect();
            let e = match Scenario::parse(&t.join("\n"), "arrays.toml") {
                Ok(s) => match s.build("arrays.toml") {
                    Ok(_) => panic!("{spoiled}: accepted"),
                    Err(e) => e.to_string(),
                },
                Err(e) => e.to_string(),
            };
            let key = key.trim();
            assert!(
                e.contains(key) && (e.contains(&format!("found {found}")) || e.contains("length")),
                "{spoiled}: {e}"
            );
            cases += 1;
        }
    }
    assert!(cases >= 8, "{cases} cases");
}
