//! Issue 32, item 9: hostile drive configs and artifacts, generated. Every case below is a
//! valid drive config with one field made hostile (NaN, infinities, negative, huge, the wrong
//! type, an array of the wrong length, markup, a huge string, a special file, a missing or
//! foreign field); each must be refused naming the field, with exit status 2, no panic, no
//! hang, and never accepted (a config the driver accepts waits for the robot, which never
//! comes: "no frame from the robot"). The base config itself must be accepted, so the check can
//! say yes too.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common;
use common::{fig5_head, temp};

/// The valid base: each line `key = value` under its section, so one can be replaced.
fn base(listen: &str) -> Vec<(&'static str, String, String)> {
    let l = |s: &'static str, k: &str, v: &str| (s, k.to_owned(), v.to_owned());
    vec![
        l("", "scenario", "\"cell.toml\""),
        l("", "law", "\"eq6ff\""),
        l("", "protocol", "\"rsi\""),
        l("rsi", "listen", &format!("\"{listen}\"")),
        l("rsi", "robot_ip", "\"127.0.0.1\""),
        l("rsi", "sen_type", "\"ImFree\""),
        l("rsi", "silence_ms", "500"),
        l("rsi", "cycle_ms", "12"),
        l("rsi", "connect_timeout_ms", "150"),
        l("rsi", "session_gap_ms", "100.0"),
        l("rsi", "confirm_frames", "3"),
        l("rsi", "max_late_cycles", "5"),
        l("limits", "max_step_deg", "[0.5, 0.5, 0.5, 1.0, 1.0, 1.0]"),
        l(
            "limits",
            "max_total_deg",
            "[70.0, 20.0, 20.0, 30.0, 30.0, 30.0]",
        ),
        l("limits", "speed_fraction", "0.5"),
        l("limits", "accel_time_s", "0.2"),
        l("limits", "workspace_min_mm", "[-1500.0, -1500.0, 200.0]"),
        l("limits", "workspace_max_mm", "[1500.0, 1500.0, 1500.0]"),
        l("watchdog", "expected_ms", "40.0"),
        l("watchdog", "predict_ms", "300.0"),
        l(
            "following",
            "tolerance_deg",
            "[0.5, 0.5, 0.5, 0.5, 0.5, 0.5]",
        ),
        l("following", "dead_time_cycles", "2"),
        l("following", "time_constant_ms", "60.0"),
        l("log", "file", "\"log.csv\""),
        l("log", "capacity", "1000"),
    ]
}

fn render(lines: &[(&'static str, String, String)]) -> String {
    let mut out = String::new();
    for section in [
        "",
        "rsi",
        "limits",
        "watchdog",
        "following",
        "log",
        "realtime",
    ] {
        let these: Vec<_> = lines.iter().filter(|l| l.0 == section).collect();
        if these.is_empty() {
            continue;
        }
        if !section.is_empty() {
            out.push_str(&format!("[{section}]\n"));
        }
        for (_, k, v) in these {
            out.push_str(&format!("{k} = {v}\n"));
        }
    }
    out
}

/// One hostile case: the base with `(section, key)` set to `value` (`None`: removed).
struct Case {
    section: &'static str,
    key: &'static str,
    value: Option<String>,
}

fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    let mut add = |section: &'static str, key: &'static str, values: &[&str]| {
        for v in values {
            out.push(Case {
                section,
                key,
                value: Some((*v).to_owned()),
            });
        }
    };
    let floats_pos = [
        "nan", "inf", "-inf", "-1.0", "0.0", "1e308", "\"1\"", "[1.0]",
    ];
    let ints_pos = ["-1", "0", "1e3", "\"5\"", "9223372036854775807", "nan"];
    let six = [
        "[0.5, 0.5, 0.5, 1.0, 1.0]",
        "[0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 99.0]",
        "[nan, 0.5, 0.5, 1.0, 1.0, 1.0]",
        "[inf, 0.5, 0.5, 1.0, 1.0, 1.0]",
        "[-0.5, 0.5, 0.5, 1.0, 1.0, 1.0]",
        "0.5",
        "[\"a\", 0.5, 0.5, 1.0, 1.0, 1.0]",
    ];
    let three = [
        "[1.0, 2.0]",
        "[1.0, 2.0, 3.0, 4.0]",
        "[nan, 0.0, 0.0]",
        "[inf, 0.0, 0.0]",
        "1.0",
    ];
    let long = format!("\"{}\"", "x".repeat(5000));
    let strings = [
        "\"ImFree\\\"><AK A1=\\\"5\"",
        "\"\"",
        "\"Im Free\"",
        "\"ÄÖÜ\"",
        long.as_str(),
        "5",
    ];
    add("rsi", "sen_type", &strings);
    add("rsi", "stop_element", &strings);
    add(
        "rsi",
        "listen",
        &[
            "\"999.0.0.1:1\"",
            "\"localhost\"",
            "\"\"",
            "5",
            "\"127.0.0.1:99999\"",
        ],
    );
    add(
        "rsi",
        "robot_ip",
        &["\"999.0.0.1\"", "\"\"", "\"127.0.0.1:5\"", "7"],
    );
    add(
        "rsi",
        "sensor_listen",
        &["\"x\"", "\"127.0.0.1:70000\"", "1"],
    );
    add("rsi", "silence_ms", &ints_pos);
    add(
        "rsi",
        "connect_timeout_ms",
        &["-1", "0", "\"1\"", "nan", "1e3"],
    );
    add(
        "rsi",
        "cycle_ms",
        &["0", "-4", "7", "1000000", "\"12\"", "12.5"],
    );
    add("rsi", "robot_port", &["-1", "70000", "\"1\""]);
    add("rsi", "ipoc_unit", &["\"seconds\"", "\"\"", "1"]);
    add("rsi", "ak_reference", &["\"ASpos\"", "\"\"", "2"]);
    add(
        "rsi",
        "session_gap_ms",
        &["nan", "inf", "-1.0", "0.0", "1e308", "\"1\""],
    );
    add("rsi", "confirm_frames", &["0", "-1", "100000", "\"3\""]);
    add("rsi", "stop_frames", &["0", "-1", "100000000", "\"3\""]);
    add("rsi", "max_late_cycles", &["0", "-1", "100000", "\"5\""]);
    add("rsi", "rtde_port", &["30004", "0"]);
    add("rsi", "unknown_field", &["1"]);
    add("rsi", "listen", &["\"127.0.0.1:-1\"", "\"[::1]\"", "[1]"]);
    add(
        "rsi",
        "silence_ms",
        &["1e308", "inf", "-inf", "18446744073709551616"],
    );
    add(
        "rsi",
        "connect_timeout_ms",
        &["inf", "18446744073709551616"],
    );
    add("limits", "speed_fraction", &["-inf", "1e308", "[0.5]"]);
    add("watchdog", "expected_ms", &["1e-300", "100000.0"]);
    add("watchdog", "predict_ms", &["-inf", "[1.0]", "1000000.0"]);
    add("log", "capacity", &["inf", "nan", "-9223372036854775808"]);
    add("log", "file", &["\"inner.toml\"", "\"/dev/null\""]);
    add("realtime", "fifo_priority", &["1000000", "nan", "1.5"]);
    add("realtime", "cpu", &["18446744073709551616", "1.5", "nan"]);
    add(
        "following",
        "tolerance_deg",
        &["[nan, nan, nan, nan, nan, nan]", "[]"],
    );
    add("following", "dead_time_cycles", &["1.5", "[2]"]);
    add("", "protocol", &["\"kuka\"", "\"\"", "\"RSI\"", "1"]);
    add("", "law", &["\"nope\"", "\"\"", "1"]);
    add(
        "",
        "scenario",
        &["\"missing.toml\"", "\"/dev/zero\"", "\".\"", "\"\"", "1"],
    );
    add("", "simulated_artifacts", &["\"yes\"", "1"]);
    add("", "stray", &["1"]);
    for k in ["max_step_deg", "max_total_deg"] {
        add("limits", k, &six);
    }
    add(
        "limits",
        "speed_fraction",
        &["nan", "inf", "0.0", "-0.5", "1.5", "\"0.5\""],
    );
    add("limits", "accel_time_s", &floats_pos);
    for k in ["workspace_min_mm", "workspace_max_mm"] {
        add("limits", k, &three);
    }
    add("limits", "workspace_min_mm", &["[2000.0, 2000.0, 2000.0]"]);
    add("watchdog", "expected_ms", &floats_pos);
    add(
        "watchdog",
        "predict_ms",
        &["nan", "inf", "-1.0", "1e308", "\"1\""],
    );
    add("following", "tolerance_deg", &six);
    add(
        "following",
        "tolerance_deg",
        &[
            "[0.0, 0.5, 0.5, 0.5, 0.5, 0.5]",
            "[91.0, 0.5, 0.5, 0.5, 0.5, 0.5]",
        ],
    );
    add(
        "following",
        "dead_time_cycles",
        &["-1", "33", "1000000", "\"2\"", "nan"],
    );
    add(
        "following",
        "time_constant_ms",
        &["nan", "inf", "-1.0", "1e308", "2001.0", "\"60\""],
    );
    add(
        "following",
        "params",
        &["\"missing.toml\"", "\"/dev/zero\"", "\".\"", "1"],
    );
    add("following", "commissioning", &["\"no\"", "1"]);
    add("following", "enabled", &["\"true\"", "2"]);
    add(
        "log",
        "file",
        &[
            "\"cell.toml\"",
            "\"drive.toml\"",
            "\".\"",
            "\"no/such/dir/log.csv\"",
            "\"\"",
            "1",
        ],
    );
    add(
        "log",
        "capacity",
        &[
            "0",
            "-1",
            "1000000000000",
            "9223372036854775807",
            "1e3",
            "\"9\"",
        ],
    );
    add("realtime", "fifo_priority", &["0", "100", "-5", "\"50\""]);
    add("realtime", "cpu", &["4096", "-1", "\"0\""]);
    add("realtime", "lock_memory", &["\"yes\"", "1"]);
    add("realtime", "busy_poll", &["\"yes\"", "1"]);
    for (section, key) in [
        ("", "scenario"),
        ("", "law"),
        ("rsi", "listen"),
        ("rsi", "robot_ip"),
        ("rsi", "sen_type"),
        ("rsi", "silence_ms"),
        ("limits", "max_step_deg"),
        ("limits", "speed_fraction"),
        ("watchdog", "expected_ms"),
        ("log", "file"),
    ] {
        out.push(Case {
            section,
            key,
            value: None,
        });
    }
    out
}

/// Runs `outerloop drive drive.toml` in `dir` with a deadline; (status, stderr).
fn drive(dir: &Path) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_outerloop"))
        .current_dir(dir)
        .args(["drive", "drive.toml"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (status.code(), err);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return (None, "hung (killed after 20 s)".into());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A scratch folder with the cell, a valid feedforward file and a FIFO-free layout.
fn folder(name: &str) -> PathBuf {
    let dir = temp(name);
    std::fs::write(
        dir.join("cell.toml"),
        format!(
            "{}[[law]]\nkind = \"desired\"\nname = \"eq6ff\"\nfeedforward = \"inner.toml\"\n",
            fig5_head(5.0)
        ),
    )
    .unwrap();
    std::fs::write(dir.join("inner.toml"), INNER).unwrap();
    dir
}

/// A valid inner-loop parameter file at 12 ms (n_d = 2).
const INNER: &str = r#"cycle_ms = 12.0
n_d = 2
k_q = [[0.1, 0.1, 0.1, 0.1, 0.1, 0.1], [0.05, 0.05, 0.05, 0.05, 0.05, 0.05]]
k_tau = []
[observer]
dead_time_cycles = 2
time_constant_ms = 50.0
rms_error_rad = 0.0001
[fit]
samples = 1000
residual_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
target_rms_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
scan = [[1, 0.1], [2, 0.05]]
"#;

/// Each of `cases` (text, the name its refusal must contain) written as `file` in `dir` must be
/// refused by `drive`; then `valid` written there is accepted (the run waits for the robot).
fn judge_files(dir: &Path, file: &str, valid: &str, cases: &[(String, &str)]) {
    let mut failures = Vec::new();
    for (text, named) in cases {
        std::fs::write(dir.join(file), text).unwrap();
        let what: String = text.chars().take(80).collect();
        if let Some(f) = judge(dir, &format!("{file} {what:?}"), named) {
            failures.push(f);
        }
    }
    std::fs::write(dir.join(file), valid).unwrap();
    let (_, err) = drive(dir);
    assert!(err.contains("no frame from the robot"), "{err}");
    assert!(
        failures.is_empty(),
        "{} of {}:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

fn judge(dir: &Path, what: &str, named: &str) -> Option<String> {
    let (code, err) = drive(dir);
    let accepted = err.contains("no frame from the robot");
    let ok = code == Some(2) && !accepted && err.contains(named) && !err.contains("panicked");
    (!ok).then(|| format!("{what}: exit {code:?}, names \"{named}\": {}", err.trim()))
}

#[test]
fn hostile_drive_configs_are_refused_by_name() {
    let dir = folder("hostile-drive");
    let listen = "127.0.0.1:0";
    // The base is accepted (it waits for the robot and times out).
    std::fs::write(dir.join("drive.toml"), render(&base(listen))).unwrap();
    let (code, err) = drive(&dir);
    assert!(
        code == Some(2) && err.contains("no frame from the robot"),
        "the base config: {code:?} {err}"
    );
    let all = cases();
    let mut failures = Vec::new();
    for c in &all {
        let mut lines = base(listen);
        lines.retain(|l| !(l.0 == c.section && l.1 == c.key));
        if let Some(v) = &c.value {
            lines.push((c.section, c.key.to_owned(), v.clone()));
        }
        std::fs::write(dir.join("drive.toml"), render(&lines)).unwrap();
        // The log target may have been created by an earlier case.
        let _ = std::fs::remove_file(dir.join("log.csv"));
        let what = format!(
            "[{}] {} = {}",
            c.section,
            c.key,
            c.value
                .as_deref()
                .map_or("(missing)".to_owned(), |v| v.chars().take(60).collect())
        );
        if let Some(f) = judge(&dir, &what, c.key) {
            failures.push(f);
        }
        // Inputs the case named must survive it.
        assert!(
            dir.join("cell.toml").exists()
                && std::fs::read_to_string(dir.join("cell.toml"))
                    .unwrap()
                    .contains("[[law]]"),
            "{what} damaged the cell"
        );
    }
    assert!(
        failures.is_empty(),
        "{} of {} not refused by name:\n{}",
        failures.len(),
        all.len(),
        failures.join("\n")
    );
    assert!(all.len() >= 200, "{} cases", all.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sensor_socket_on_the_robots_port_is_refused_by_name() {
    let dir = folder("hostile-ports");
    // Refused before anything binds, so the port may be any.
    for sensor in ["127.0.0.1:49391", "0.0.0.0:49391"] {
        let mut lines = base("127.0.0.1:49391");
        lines.push(("rsi", "sensor_listen".into(), format!("\"{sensor}\"")));
        std::fs::write(dir.join("drive.toml"), render(&lines)).unwrap();
        let f = judge(&dir, sensor, "rsi.sensor_listen");
        assert!(f.is_none(), "{f:?}");
    }
    // A port of its own is fine.
    let mut lines = base("127.0.0.1:0");
    lines.push(("rsi", "sensor_listen".into(), "\"127.0.0.1:0\"".into()));
    std::fs::write(dir.join("drive.toml"), render(&lines)).unwrap();
    let (_, err) = drive(&dir);
    assert!(err.contains("no frame from the robot"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn hostile_feedforward_files_are_refused_by_name() {
    let dir = folder("hostile-inner");
    std::fs::write(dir.join("drive.toml"), render(&base("127.0.0.1:0"))).unwrap();
    let mutate = |from: &str, to: &str| {
        assert!(INNER.contains(from), "{from}");
        INNER.replacen(from, to, 1)
    };
    let cases: Vec<(String, &str)> = vec![
        (mutate("cycle_ms = 12.0", "cycle_ms = nan"), "cycle_ms"),
        (mutate("cycle_ms = 12.0", "cycle_ms = inf"), "cycle_ms"),
        (mutate("cycle_ms = 12.0", "cycle_ms = 4.0"), "cycle"),
        (mutate("cycle_ms = 12.0", "cycle_ms = -12.0"), "cycle_ms"),
        (mutate("n_d = 2", "n_d = 3"), "n_d"),
        (mutate("n_d = 2", "n_d = -1"), "n_d"),
        (mutate("n_d = 2", "n_d = 4611686018427387904"), "n_d"),
        (
            mutate(
                "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                "[0.1, 0.1, 0.1, 0.1, 0.1]",
            ),
            "k_q",
        ),
        (
            mutate(
                "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 9.0]",
            ),
            "k_q",
        ),
        (
            mutate(
                "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                "[nan, 0.1, 0.1, 0.1, 0.1, 0.1]",
            ),
            "k_q",
        ),
        (
            mutate(
                "[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                "[inf, 0.1, 0.1, 0.1, 0.1, 0.1]",
            ),
            "k_q",
        ),
        (
            mutate("k_tau = []", "k_tau = [[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]]"),
            "k_tau",
        ),
        (
            mutate("dead_time_cycles = 2", "dead_time_cycles = 1000"),
            "dead_time_cycles",
        ),
        (
            mutate("dead_time_cycles = 2", "dead_time_cycles = -2"),
            "dead_time_cycles",
        ),
        (
            mutate("time_constant_ms = 50.0", "time_constant_ms = nan"),
            "time_constant_ms",
        ),
        (
            mutate("time_constant_ms = 50.0", "time_constant_ms = -5.0"),
            "time_constant_ms",
        ),
        (
            mutate("time_constant_ms = 50.0", "time_constant_ms = 1e308"),
            "time_constant_ms",
        ),
        (
            mutate("rms_error_rad = 0.0001", "rms_error_rad = nan"),
            "rms_error_rad",
        ),
        (
            mutate("rms_error_rad = 0.0001", "rms_error_rad = -1.0"),
            "rms_error_rad",
        ),
        (mutate("samples = 1000", "samples = -1"), "samples"),
        (
            mutate(
                "residual_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
                "residual_rad = [0.0]",
            ),
            "residual_rad",
        ),
        (
            mutate("cycle_ms = 12.0", "cycle_ms = 12.0\nextra = 1"),
            "extra",
        ),
        (mutate("[observer]", "[observers]"), "observer"),
        ("".to_owned(), "cycle_ms"),
        ("cycle_ms = \"12\"".to_owned(), "cycle_ms"),
        ("\u{0}\u{1}binary".to_owned(), "inner.toml"),
        (format!("{INNER}# {}\n", "x".repeat(17 << 20)), "inner.toml"),
    ];
    judge_files(&dir, "inner.toml", INNER, &cases);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A valid eq. 19 file at 12 ms (latency 3, n_p 2, horizons 0..=2).
const PREDICTOR: &str = r#"cycle_ms = 12.0
latency_cycles = 3
n_p = 2
k = [[[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]], [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]], [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]]
observations = 1000
"#;

#[test]
fn hostile_predictor_files_are_refused_by_name() {
    let dir = folder("hostile-predictor");
    std::fs::write(
        dir.join("cell.toml"),
        format!(
            "{}[[law]]\nkind = \"desired\"\nname = \"eq6ff\"\npredictor = \"extrapolate\"\npredictor_file = \"predictor.toml\"\nn_d = 2\n",
            fig5_head(5.0)
        ),
    )
    .unwrap();
    std::fs::write(dir.join("drive.toml"), render(&base("127.0.0.1:0"))).unwrap();
    let mutate = |from: &str, to: &str| {
        assert!(PREDICTOR.contains(from), "{from}");
        PREDICTOR.replacen(from, to, 1)
    };
    let row = "[[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]";
    let cases: Vec<(String, &str)> = vec![
        (mutate("cycle_ms = 12.0", "cycle_ms = nan"), "cycle_ms"),
        (mutate("cycle_ms = 12.0", "cycle_ms = inf"), "cycle_ms"),
        (mutate("cycle_ms = 12.0", "cycle_ms = 4.0"), "cycle"),
        (mutate("cycle_ms = 12.0", "cycle_ms = 0.0"), "cycle_ms"),
        (
            mutate("latency_cycles = 3", "latency_cycles = 4611686018427387904"),
            "latency_cycles",
        ),
        (
            mutate("latency_cycles = 3", "latency_cycles = -3"),
            "latency_cycles",
        ),
        (
            mutate("latency_cycles = 3", "latency_cycles = 1000000"),
            "latency_cycles",
        ),
        (mutate("n_p = 2", "n_p = 3"), "n_p"),
        (mutate("n_p = 2", "n_p = 0"), "n_p"),
        (mutate("n_p = 2", "n_p = -1"), "n_p"),
        (mutate(row, "[[nan, 1.0, 1.0], [0.5, 0.5, 0.5]]"), "k"),
        (mutate(row, "[[inf, 1.0, 1.0], [0.5, 0.5, 0.5]]"), "k"),
        (mutate(row, "[[1.0, 1.0], [0.5, 0.5, 0.5]]"), "k"),
        (mutate(row, "[[1.0, 1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]"), "k"),
        (mutate(row, "[[1.0, 1.0, 1.0]]"), "k"),
        (
            mutate("observations = 1000", "observations = -1"),
            "observations",
        ),
        (
            mutate("observations = 1000", "observations = 1000\nwhat = 1"),
            "what",
        ),
        (mutate("cycle_ms = 12.0", "cycle_ms = \"12\""), "cycle_ms"),
        ("k = 1".to_owned(), "predictor.toml"),
        (format!("{PREDICTOR}[provenance]\ntool = 1\n"), "tool"),
        ("\u{0}\u{1}".to_owned(), "predictor.toml"),
    ];
    judge_files(&dir, "predictor.toml", PREDICTOR, &cases);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Hostile URDF files, generated from the shipped IRB 120: each read by `outerloop fk --urdf`
/// is refused with exit status 2 and a message naming the file, no panic, no hang; the
/// original is accepted.
#[test]
fn hostile_urdf_files_are_refused_by_name() {
    let dir = temp("hostile-urdf");
    let good = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../outerloop-spec/robots/irb120.urdf"
    ))
    .unwrap();
    let sub = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replacen(from, to, 1)
    };
    let deep = format!(
        "<robot name=\"x\">{}{}</robot>",
        "<a>".repeat(100_000),
        "</a>".repeat(100_000)
    );
    let cases: Vec<(String, &str)> = vec![
        (good.clone(), "accepted"),
        (String::new(), "empty"),
        ("not xml at all".into(), "text"),
        ("<robot name=\"x\"></robot>".into(), "no links"),
        (deep, "deep"),
        (
            sub("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>"),
            "zero axis",
        ),
        (
            sub("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"nan 0 1\"/>"),
            "nan axis",
        ),
        (sub("type=\"revolute\"", "type=\"prismatic\""), "prismatic"),
        (sub("type=\"revolute\"", "type=\"floating\""), "floating"),
        (
            sub("<parent link=\"base_link\"/>", "<parent link=\"link_3\"/>"),
            "cycle",
        ),
        (
            sub("<parent link=\"base_link\"/>", "<parent link=\"nowhere\"/>"),
            "dangling parent",
        ),
        (
            sub("<origin xyz=\"0 0 0.29\"", "<origin xyz=\"0 0 1e308\""),
            "far origin",
        ),
        (
            sub("<origin xyz=\"0 0 0.29\"", "<origin xyz=\"0 0 nan\""),
            "nan origin",
        ),
        (
            sub("lower=\"-2.8797932657906435\"", "lower=\"3.5\""),
            "lower above upper",
        ),
        (
            sub("velocity=\"4.363323129985824\"", "velocity=\"0\""),
            "zero velocity",
        ),
        (
            sub("velocity=\"4.363323129985824\"", "velocity=\"-1\""),
            "negative velocity",
        ),
        (
            sub("</joint>", "<mimic joint=\"joint_4\"/></joint>"),
            "mimic",
        ),
        (
            sub(
                "<link name=\"link_6\"/>",
                "<link name=\"link_6\"/><joint name=\"twin\" type=\"fixed\"><parent link=\"link_1\"/><child link=\"link_6\"/></joint>",
            ),
            "two parents",
        ),
        (
            format!("{good}<!-- {} -->", "x".repeat(65 << 20)),
            "oversized",
        ),
    ];
    let mut failures = Vec::new();
    for (text, what) in &cases {
        let path = dir.join("arm.urdf");
        std::fs::write(&path, text).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_outerloop"))
            .args(["fk", "--urdf"])
            .arg(&path)
            .args([
                "--base",
                "base_link",
                "--tip",
                "tool0",
                "0",
                "0",
                "0",
                "0",
                "0",
                "0",
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let accepted = o.status.success();
        let ok = if *what == "accepted" {
            accepted
        } else {
            o.status.code() == Some(2) && err.contains("arm.urdf") && !err.contains("panicked")
        };
        if !ok {
            failures.push(format!(
                "{what}: exit {:?}: {}",
                o.status.code(),
                err.trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}
