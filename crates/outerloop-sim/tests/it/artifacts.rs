//! Issue 32: learned artifacts are validated like scenarios. A tampered feedforward or
//! predictor file is refused by `load`, naming the field, before any law or certificate is
//! built from it.

use outerloop_sim::inner::InnerLoopParams;
use outerloop_sim::laws::ExtrapolationFile;

const PARAMS: &str = "cycle_ms = 12.0
n_d = 1
k_q = [[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]]
[observer]
dead_time_cycles = 2
time_constant_ms = 30.0
rms_error_rad = 0.001
[fit]
samples = 10
residual_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
target_rms_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
scan = []
";

const PREDICTOR: &str = "cycle_ms = 12.0
latency_cycles = 2
n_p = 1
k = [[[1.0, 0.0, 0.0]], [[2.0, 0.0, 0.0]]]
observations = 50
";

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("outerloop-artifacts-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn tampered_feedforward_files_are_refused_by_name() {
    let d = dir("ff");
    let path = d.join("inner.toml");
    std::fs::write(&path, PARAMS).unwrap();
    assert!(InnerLoopParams::load(&path).is_ok());
    for (from, to, want) in [
        ("cycle_ms = 12.0", "cycle_ms = nan", "cycle_ms = NaN"),
        ("cycle_ms = 12.0", "cycle_ms = 0.0", "cycle_ms = 0"),
        (
            "time_constant_ms = 30.0",
            "time_constant_ms = nan",
            "observer.time_constant_ms = NaN",
        ),
        (
            "dead_time_cycles = 2",
            "dead_time_cycles = 4096",
            "observer.dead_time_cycles = 4096",
        ),
        (
            "rms_error_rad = 0.001",
            "rms_error_rad = -1.0",
            "observer.rms_error_rad = -1",
        ),
        ("k_q = [[1.0, 1.0,", "k_q = [[nan, 1.0,", "k_q[0]"),
        ("n_d = 1", "n_d = 2", "n_d = 2: k_q has 1 rows"),
    ] {
        std::fs::write(&path, PARAMS.replace(from, to)).unwrap();
        let e = InnerLoopParams::load(&path).unwrap_err();
        assert!(e.contains("inner.toml") && e.contains(want), "{to}: {e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn tampered_predictor_files_are_refused_by_name() {
    let d = dir("p");
    let path = d.join("predictor.toml");
    std::fs::write(&path, PREDICTOR).unwrap();
    let f = ExtrapolationFile::load(&path).unwrap();
    assert!(f.extrapolate(12_000_000, 1).is_ok());
    // A NaN cycle no longer passes the comparison with the law's cycle.
    let mut nan = f.clone();
    nan.cycle_ms = f64::NAN;
    assert!(nan.extrapolate(12_000_000, 1).is_err());
    for (from, to, want) in [
        ("cycle_ms = 12.0", "cycle_ms = nan", "cycle_ms = NaN"),
        (
            "latency_cycles = 2",
            "latency_cycles = 4611686018427387904",
            "latency_cycles = 4611686018427387904",
        ),
        ("n_p = 1", "n_p = 0", "n_p = 0"),
        ("[[2.0, 0.0, 0.0]]", "[[inf, 0.0, 0.0]]", "k[1] holds inf"),
    ] {
        std::fs::write(&path, PREDICTOR.replace(from, to)).unwrap();
        let e = ExtrapolationFile::load(&path).unwrap_err();
        assert!(
            e.contains("predictor.toml") && e.contains(want),
            "{to}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}
