//! The identification step of the real-robot procedure (`excite` → `identify`) against a plant
//! nobody here wrote (issue 27): a six-joint arm in the MuJoCo physics engine (rigid bodies
//! with coupled inertias, a PD position servo per joint, gravity compensated), run by
//! `tests/peers/mujoco_arm.py` in a virtual environment this test creates (`pip install
//! mujoco`). The arm replays the commands of `outerloop excite` cycle by cycle at 2 ms with
//! encoder noise and late commands (a share of the cycles keeps the previous command), so
//! repeated runs differ as runs on a robot do.
//!
//! Checked: the recommended `n_d` and the loop model's dead time are the same on four runs
//! that differ only in their noise and late cycles; the loop model's mean delay is the one
//! the servo's known dynamics give (2ζ/ω for the second-order loop the peer sets up at the
//! start pose, 26.7 ms); and the identified feedforward tracks a path the excitation never took,
//! on the arm itself, far better than the plain commands.

use crate::common;

use outerloop::feedforward::{Feedforward, JointFeedforward};
use outerloop::kinematics::{DOF, Joints};
use outerloop_spec::inner::InnerLoopParams;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{bin, temp};

const CYCLE_S: f64 = 0.002;
const OMEGA: f64 = 60.0;
const ZETA: f64 = 0.8;

/// A Python with MuJoCo, in a virtual environment under the test's target folder (made once).
fn python() -> PathBuf {
    let env = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mujoco-venv");
    let py = env.join("bin/python");
    let ready = env.join("ready");
    if !ready.exists() {
        let ok = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&env)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "python3 -m venv {} failed", env.display());
        let ok = Command::new(&py)
            .args(["-m", "pip", "install", "--quiet", "mujoco==4.1.0", "numpy"])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "pip install mujoco into {} failed", env.display());
        std::fs::write(&ready, "").unwrap();
    }
    py
}

/// Runs the arm on `commands` (a CSV with `q_command_*` columns) and writes its log to `out`.
fn arm(py: &Path, commands: &Path, out: &Path, noise_rad: f64, late: f64, seed: u64) {
    let peer = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/mujoco_arm.py");
    let o = Command::new(py)
        .arg(peer)
        .arg("--commands")
        .arg(commands)
        .arg("--out")
        .arg(out)
        .args(["--cycle-ms", &(CYCLE_S * 1e3).to_string()])
        .args(["--omega", &OMEGA.to_string(), "--zeta", &ZETA.to_string()])
        .args(["--noise-rad", &noise_rad.to_string()])
        .args(["--late-fraction", &late.to_string()])
        .args(["--seed", &seed.to_string()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "mujoco_arm.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The `q_command_*` and `q_actual_*` columns of a log.
fn columns(path: &Path) -> (Vec<Joints>, Vec<Joints>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: String| head.iter().position(|h| *h == name);
    let cmd: Vec<usize> = (1..=DOF)
        .map(|j| at(format!("q_command_a{j}_rad")).unwrap())
        .collect();
    let act: Vec<Option<usize>> = (1..=DOF)
        .map(|j| at(format!("q_actual_a{j}_rad")))
        .collect();
    let (mut qc, mut qa) = (Vec::new(), Vec::new());
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap_or(0.0)).collect();
        qc.push(std::array::from_fn(|j| v[cmd[j]]));
        qa.push(std::array::from_fn(|j| act[j].map_or(0.0, |c| v[c])));
    }
    (qc, qa)
}

fn write_commands(path: &Path, q: &[Joints]) {
    let mut s: String = (1..=DOF)
        .map(|j| format!("q_command_a{j}_rad"))
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    for r in q {
        let row: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn identification_on_a_physics_engine_arm_is_repeatable_and_its_feedforward_tracks() {
    let py = python();
    let dir = temp("physics-plant");
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/fig5_cable_ur5e.toml");
    let ex = dir.join("excitation");
    let o = bin()
        .arg("excite")
        .arg(&scenario)
        .arg("--out")
        .arg(&ex)
        .args(["--duration-s", "20"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let commands = ex.join("log.csv");

    let mut found = Vec::new();
    for seed in 0..4 {
        let log = dir.join(format!("arm-{seed}.csv"));
        arm(&py, &commands, &log, 1e-5, 0.05, seed);
        let params = dir.join(format!("params-{seed}.toml"));
        let o = bin()
            .arg("identify")
            .arg(&log)
            .arg("--out")
            .arg(&params)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        found.push(InnerLoopParams::load(&params).unwrap());
    }
    let picks: Vec<(usize, usize, f64)> = found
        .iter()
        .map(|p| {
            (
                p.n_d,
                p.observer.dead_time_cycles,
                p.observer.time_constant_ms,
            )
        })
        .collect();
    eprintln!("n_d, dead cycles, lag ms per run: {picks:?}");
    let (lo, hi) = picks
        .iter()
        .fold((usize::MAX, 0), |(l, h), p| (l.min(p.0), h.max(p.0)));
    assert!(
        hi - lo <= 1,
        "n_d differs between identical runs: {picks:?}"
    );
    assert!(
        picks.iter().all(|p| p.1 == picks[0].1),
        "dead time differs: {picks:?}"
    );
    let truth = 2.0 * ZETA / OMEGA;
    for p in &picks {
        let delay = p.1 as f64 * CYCLE_S + p.2 * 1e-3;
        assert!(
            (delay - truth).abs() <= CYCLE_S + 0.1 * truth,
            "loop model {p:?}: mean delay {delay} s against the servo's {truth} s"
        );
    }

    // A path the excitation never took, around the excitation's start.
    let (qc, _) = columns(&commands);
    let q0 = qc[0];
    let p = &found[0];
    let n = (8.0 / CYCLE_S) as usize;
    let qd: Vec<Joints> = (0..n + p.n_d)
        .map(|k| {
            let t = k as f64 * CYCLE_S;
            let fade = 1.0 - (-t).exp();
            std::array::from_fn(|j| {
                q0[j]
                    + fade
                        * (0.15 * ((0.9 + 0.17 * j as f64) * t).sin()
                            + 0.04 * (2.7 * t + j as f64).sin())
            })
        })
        .collect();
    let mut ff: JointFeedforward = p.feedforward().unwrap();
    ff.reset(&qd[0]);
    let with_ff: Vec<Joints> = (0..n)
        .map(|k| {
            let mut out = [0.0; DOF];
            ff.command(&qd[k..=k + p.n_d], &[], &mut out);
            out
        })
        .collect();
    let tracking = |commands: &[Joints], name: &str| -> f64 {
        let c = dir.join(format!("{name}-commands.csv"));
        let log = dir.join(format!("{name}.csv"));
        write_commands(&c, commands);
        arm(&py, &c, &log, 0.0, 0.0, 0);
        let (_, qa) = columns(&log);
        let from = (2.0 / CYCLE_S) as usize;
        let e: f64 = (from..n)
            .map(|k| (0..DOF).map(|j| (qa[k][j] - qd[k][j]).powi(2)).sum::<f64>())
            .sum();
        (e / ((n - from) * DOF) as f64).sqrt()
    };
    let plain = tracking(&qd[..n], "plain");
    let fed = tracking(&with_ff, "feedforward");
    eprintln!("unseen path on the arm: {plain:.3e} rad without feedforward, {fed:.3e} rad with");
    assert!(fed < plain / 20.0, "{fed:e} vs {plain:e}");
}
