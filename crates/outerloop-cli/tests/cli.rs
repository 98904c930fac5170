//! The command line as a user runs it.

use std::process::{Command, Output};

fn outerloop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_outerloop"))
        .args(args)
        .output()
        .expect("run outerloop")
}

#[test]
fn fk_prints_the_home_pose_in_mm_and_degrees() {
    let out = outerloop(&["fk", "--robot", "kr6-2", "0", "-90", "90", "0", "0", "0"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("X 1045.000  Y 0.000  Z 1320.000  A 0.000  B 90.000  C 0.000"),
        "{text}"
    );
}

#[test]
fn fk_json_then_ik_json_contains_the_joints() {
    let q = ["12", "-70", "80", "25", "40", "-30"];
    let mut args = vec!["fk", "--robot", "kr6-r900-sixx", "--json"];
    args.extend(q);
    let out = outerloop(&args);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = v["position_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let abc: Vec<f64> = v["abc_rad"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let pose: Vec<String> = [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]
        .into_iter()
        .chain(abc.iter().map(|a| a.to_degrees()))
        .map(|x| format!("{x:.12}"))
        .collect();
    let mut args = vec!["ik", "--robot", "kr6-r900-sixx", "--json", "--"];
    args.extend(pose.iter().map(String::as_str));
    let out = outerloop(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let want: Vec<f64> = q
        .iter()
        .map(|s| s.parse::<f64>().unwrap().to_radians())
        .collect();
    let found = v["solutions"].as_array().unwrap().iter().any(|s| {
        s["joints_rad"]
            .as_array()
            .unwrap()
            .iter()
            .zip(&want)
            .all(|(a, b)| (a.as_f64().unwrap() - b).abs() < 1e-6)
    });
    assert!(found, "{v}");
}

#[test]
fn bad_input_exits_2_with_a_named_error() {
    let out = outerloop(&["fk", "--robot", "kr5", "0", "0", "0", "0", "0", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(
        err.trim(),
        "error: --robot: unknown robot model 'kr5' (known: kr6-2, kr6-r900-sixx)"
    );
    let out = outerloop(&["ik", "3000", "0", "0", "0", "0", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("pose out of reach")
    );
    let out = outerloop(&["fk", "1", "2", "3"]);
    assert_eq!(out.status.code(), Some(2));
    let out = outerloop(&["fk", "0", "nan", "0", "0", "0", "0"]);
    assert_eq!(out.status.code(), Some(2));
}
