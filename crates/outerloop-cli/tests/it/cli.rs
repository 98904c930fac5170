//! The `outerloop` command end to end: the default run writes its outputs and reproduces the
//! ordering of the paper's Fig. 5; bad input gets errors that name the problem.

use outerloop_sim::prelude::*;
use std::process::Command;

use crate::common;
use common::{LIMITS, bin, fig5_head, free, temp};

#[test]
fn default_run_writes_log_summary_and_plots() {
    let out = temp("run");
    let o = bin().args(["run", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "log.csv",
        "samples.csv",
        "summary.json",
        "errors.png",
        "errors.svg",
    ] {
        let m = std::fs::metadata(out.join(f)).unwrap();
        assert!(m.len() > 1000, "{f}: {} bytes", m.len());
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rms = |law: &str| {
        s.as_array()
            .unwrap()
            .iter()
            .find(|x| x["law"] == law)
            .unwrap_or_else(|| panic!("{law} missing"))["rms_error_m"]
            .as_f64()
            .unwrap()
    };
    // Fig. 5: PD slightly better than the basic eq. 6, eq. 19 + feedforward by far the best
    // causal law, eq. 20 with the true contour the floor.
    assert!(rms("pd") < rms("eq6"));
    assert!(rms("eq19+ff") < 0.6 * rms("pd"));
    assert!(rms("eq20+ff") < rms("eq19+ff"));
    // κ̂ and Δt̂ (eq. 13) need a static object: on this moving contour `calibrate` says no,
    // naming the residual; a bad range is refused.
    let o = bin().arg("calibrate").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("does not look static") || err.contains("search bound"),
        "{err}"
    );
    assert!(!out.join("calibration.toml").exists());
    let o = bin()
        .args(["calibrate", "--max-offset-ms", "0"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-offset-ms 0"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn excite_then_identify_writes_parameters() {
    let out = temp("identify");
    let o = bin()
        .args(["excite", "--duration-s", "20", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let params = out.join("params.toml");
    let o = bin()
        .arg("identify")
        .arg(out.join("log.csv"))
        .arg("--out")
        .arg(&params)
        .args(["--max-n-d", "10"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&params).unwrap();
    assert!(
        text.contains("k_q") && text.contains("[observer]"),
        "{text}"
    );
    // A scenario loads the file (relative to the scenario's folder).
    let scenario = outerloop_sim_scenario_with_feedforward("params.toml");
    std::fs::write(out.join("s.toml"), scenario).unwrap();
    let o = bin()
        .arg("run")
        .arg(out.join("s.toml"))
        .arg("--no-plot")
        .arg("--out")
        .arg(out.join("run"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Issue 32: the file says it was fitted on a simulation, and `drive` refuses it for a
    // robot unless the config says simulated_artifacts = true.
    assert!(text.contains("source_kind = \"simulation\""), "{text}");
    std::fs::write(
        out.join("cell.toml"),
        outerloop_sim_scenario_with_feedforward("params.toml"),
    )
    .unwrap();
    drive_config(&out, "eq6+ff", "127.0.0.1:0".parse().unwrap());
    let drive = std::fs::read_to_string(out.join("drive.toml")).unwrap();
    let o = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml", "--allow-uncertified"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("feedforward = \"params.toml\" fitted on a simulation"),
        "{err}"
    );
    std::fs::write(
        out.join("drive.toml"),
        drive.replace(
            "law = \"eq6+ff\"\n",
            "law = \"eq6+ff\"\nsimulated_artifacts = true\n",
        ),
    )
    .unwrap();
    let o = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml", "--allow-uncertified"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("fitted on a simulation"), "{err}");
    assert!(err.contains("no frame from the robot"), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
}

fn outerloop_sim_scenario_with_feedforward(file: &str) -> String {
    let head = fig5_head(5.0);
    format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6+ff\"\nfeedforward = \"{file}\"\n")
}

#[test]
fn errors_name_the_problem() {
    let out = temp("errors");
    let scenario = out.join("bad.toml");
    std::fs::write(&scenario, "name = \"x\"\nduration_s = -1.0\n").unwrap();
    let o = bin().arg("run").arg(&scenario).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("bad.toml") && e.contains("duration_s"), "{e}");

    let fig5 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable.toml"
    );
    let o = bin()
        .args(["compare", fig5, "--laws", "pd,nonsense"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("nonsense") && e.contains("eq19+ff"), "{e}");

    let o = bin()
        .args(["sweep", fig5, "--param", "sensor.7.delay_ms=1,2"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("index 7 out of range"), "{e}");

    let log = out.join("log.csv");
    std::fs::write(&log, "t_s,q_command_a1_rad\n0.0,1.0\n").unwrap();
    let o = bin().arg("identify").arg(&log).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("log.csv") && e.contains("q_command_a2_rad"),
        "{e}"
    );
    // A run whose start-up covers it all would measure nothing.
    let short = out.join("short.toml");
    std::fs::write(
        &short,
        std::fs::read_to_string(fig5)
            .unwrap()
            .replace("startup_s = 2.0", "startup_s = 40.0"),
    )
    .unwrap();
    let o = bin().arg("run").arg(&short).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("metrics.startup_s = 40"), "{e}");
    // Numbers that mean nothing are refused, naming the flag (exit 2, no panic).
    let exc = out.join("exc");
    for (args, flag) in [
        (vec!["excite", "--torque-nm", "nan"], "--torque-nm"),
        (vec!["excite", "--duration-s", "1e9"], "--duration-s"),
        (vec!["stability", "--law", "pd", "--kp", "nan"], "--kp"),
    ] {
        let o = bin().args(&args).arg("--out").arg(&exc).output();
        // `stability` has no --out: run it without.
        let o = if args[0] == "stability" {
            bin().args(&args).output().unwrap()
        } else {
            o.unwrap()
        };
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(flag), "{args:?}: {e}");
    }
    let o = bin()
        .args(["excite", "--duration-s", "5", "--out"])
        .arg(&exc)
        .output()
        .unwrap();
    assert!(o.status.success());
    let o = bin()
        .arg("identify")
        .arg(exc.join("log.csv"))
        .args(["--max-n-d", "0", "--out"])
        .arg(out.join("p.toml"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-n-d 0"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn stability_reports_the_pd_crossover() {
    let o = bin()
        .args([
            "stability",
            "--law",
            "pd",
            "--json",
            "--delay-ms",
            "0,12,24,36",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let stable: Vec<bool> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["stable"].as_bool().unwrap())
        .collect();
    // One sample per 12 ms cycle on the KRC1 model: PD (0.3, 0.2) is stable up to one cycle
    // of delay and unstable from two on (the library test states the same).
    assert_eq!(stable, [true, true, false, false]);
    let o = bin()
        .args([
            "stability",
            "--law",
            "desired",
            "--json",
            "--delay-ms",
            "0,120,240,480",
        ])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v.as_array().unwrap().iter().all(|r| r["stable"] == true));
}

#[test]
fn fit_predictor_from_a_logged_run_feeds_a_scenario() {
    let out = temp("fit");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable.toml"
    ))
    .unwrap();
    let head = base.split("[[law]]").next().unwrap().to_owned();
    let train = head
        .replace("duration_s = 30.0", "duration_s = 20.0")
        .replace("seed = 1", "seed = 7");
    std::fs::write(
        out.join("train.toml"),
        format!("{train}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
    let run = |args: &[&str]| {
        let o = bin().current_dir(&out).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    run(&["run", "train.toml", "--no-plot", "--out", "train"]);
    run(&[
        "fit-predictor",
        "train",
        "--scenario",
        "train.toml",
        "--n-d",
        "2",
        "--out",
        "predictor.toml",
    ]);
    let test = head.replace("duration_s = 30.0", "duration_s = 8.0");
    std::fs::write(
        out.join("test.toml"),
        format!("{test}[[law]]\nkind = \"desired\"\nname = \"eq19\"\npredictor = \"extrapolate\"\npredictor_file = \"predictor.toml\"\nn_d = 2\n"),
    )
    .unwrap();
    run(&["run", "test.toml", "--no-plot", "--out", "test"]);
    // A law needing more horizons than the file holds is refused, naming the field.
    std::fs::write(
        out.join("bad.toml"),
        format!("{test}[[law]]\nkind = \"desired\"\npredictor = \"extrapolate\"\npredictor_file = \"predictor.toml\"\nn_d = 5\n"),
    )
    .unwrap();
    let o = bin()
        .current_dir(&out)
        .args(["run", "bad.toml", "--no-plot"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("predictor_file") && e.contains("n_d + 1 = 6"),
        "{e}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// The full stack over UDP: `outerloop drive` against `outerloop-rsi-peer` (the simulated
/// Fig. 5 cell) for 5 s. With no late answer, the robot's trajectory equals the in-process run
/// of the same law with the same seed (the safety limits are generous, so they do not act).
#[test]
fn drive_against_the_peer_reproduces_the_in_process_run() {
    drive_against_the_peer("rsi");
}

/// The same over ABB EGM (joint mode, absolute set-points in degrees), on the same driver core.
#[test]
fn drive_over_egm_reproduces_the_in_process_run() {
    drive_against_the_peer("egm");
}

#[test]
fn drive_over_ur_rtde_and_the_reverse_interface_reproduces_the_in_process_run() {
    drive_against_the_peer("ur");
}

fn drive_against_the_peer(protocol: &str) {
    let out = temp(&format!("drive-{protocol}"));
    let head = fig5_head(5.0);
    std::fs::write(
        out.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
    let (robot, sensor) = (free(), free());
    let limits = common::WIDE_LIMITS;
    // UR: the peer's RTDE server; `listen` is the driver's reverse port (TCP).
    let rtde = common::free_tcp();
    let rtde_port = if protocol == "ur" {
        format!("rtde_port = {}\n", rtde.port())
    } else {
        String::new()
    };
    std::fs::write(
        out.join("drive.toml"),
        common::drive_toml(
            robot,
            &format!("protocol = \"{protocol}\"\n"),
            &format!("sensor_listen = \"{sensor}\"\n{rtde_port}"),
            limits,
            (40.0, 500.0),
            "",
        ),
    )
    .unwrap();
    let mut drive = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml"])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let peer = Command::new(env!("CARGO_BIN_EXE_outerloop-rsi-peer"))
        .current_dir(&out)
        .args([
            "cell.toml",
            "--driver",
            &robot.to_string(),
            "--sensor",
            &sensor.to_string(),
            "--out",
            "peer.csv",
            "--protocol",
            protocol,
            "--rtde-listen",
            &rtde.to_string(),
        ])
        .output()
        .unwrap();
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );
    let status = drive.wait().unwrap();
    assert!(status.success());
    let peer_out = String::from_utf8_lossy(&peer.stdout).to_string();
    let late: u64 = peer_out
        .split(", ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    // Every cycle is in the driver's log.
    let log = std::fs::read_to_string(out.join("drive-log.csv")).unwrap();
    let cycles = log.lines().filter(|l| !l.starts_with('#')).count() - 1;
    assert!(cycles as u64 + late >= 416, "{cycles} logged, {late} late");
    // The in-process run.
    let s = outerloop_sim::scenario::Scenario::load(&out.join("cell.toml")).unwrap();
    let b = s.build("cell.toml").unwrap();
    let law = s.law[0]
        .build(&s, &b.sim, b.reference, "cell.toml", "law")
        .unwrap();
    // The drive's safety monitor with the config's limits, in the loop as in the drive (at the
    // first camera field eq. 6 asks A3 for more than the robot's speed, which the monitor
    // limits).
    let robot = b.sim.robot.clone();
    let speed = robot.max_speed;
    let limits = outerloop::safety::SafetyLimits {
        max_step: [10f64.to_radians(); 6],
        max_total: [90f64.to_radians(); 6],
        max_speed: speed,
        max_accel: speed.map(|v| v / 0.0001),
        workspace_min: [-3.0; 3],
        workspace_max: [3.0; 3],
    };
    let mut monitored = Monitored {
        law,
        monitor: None,
        robot,
        limits,
        dt: b.sim.plant.cycle_ns as f64 * 1e-9,
    };
    let direct = b.sim.run(&mut monitored);
    let mut r = csv::Reader::from_path(out.join("peer.csv")).unwrap();
    let mut worst = 0.0f64;
    for (row, rec) in direct.rows.iter().zip(r.records()) {
        let rec = rec.unwrap();
        for j in 0..6 {
            let q: f64 = rec[2 + j].parse().unwrap();
            worst = worst.max((q - row.q_actual[j]).abs());
        }
    }
    if late == 0 {
        assert!(worst < 1e-6, "largest joint difference {worst} rad");
    } else {
        // A missed deadline on a loaded machine changes the trajectory; it must stay sane.
        assert!(late < 20, "{late} late answers");
        eprintln!("{late} late answers; largest joint difference {worst} rad");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// The row of law `name` in `certify --json` output.
fn law_of(v: &serde_json::Value, name: &str) -> serde_json::Value {
    v.as_array()
        .unwrap()
        .iter()
        .find(|x| x["law"] == name)
        .unwrap_or_else(|| panic!("{name} missing: {v}"))
        .clone()
}

#[test]
fn certify_json_calls_eq16_with_eq19_unstable_and_the_observer_stable() {
    let o = bin()
        .args(["certify", "--json"])
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../experiments/fig6_cable.toml"
        ))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let law = |name: &str| law_of(&v, name);
    for key in [
        "law",
        "spectral_radius",
        "stable",
        "kappa_min",
        "kappa_max",
        "delay_margin_ms",
    ] {
        assert!(law("pd").get(key).is_some(), "{key}");
    }
    for unstable in ["eq19,eq16", "eq19+ff,eq16", "eq6,eq16,smooth"] {
        let l = law(unstable);
        assert_eq!(l["stable"], false, "{l}");
        assert!(l["spectral_radius"].as_f64().unwrap() > 1.0, "{l}");
    }
    let obs = law("eq19+ff,observer");
    assert_eq!(obs["stable"], true, "{obs}");
    assert!(obs["delay_margin_ms"].as_f64().unwrap() > 5.0, "{obs}");
    // The κ limit at the simulator's timing (eq. 6 with the measured pose): 3.18 at the nominal
    // delay, 3.08 for the worse of 24 ± 2 ms; the simulation is stable at 3.1, not at 3.15.
    let k = law("eq6,kappa=2")["kappa_max"].as_f64().unwrap();
    assert!((k - 3.08).abs() < 0.03, "{k}");
}

/// Issue 29, item 5: a scenario's certified κ̂ range is checked from the cell's own start (the
/// start-up and the plant's limits, which the linear certificate leaves out): `eq6,kappa=2` is
/// certified but does not stay stable from the start, its smoothed start does; on the Fig. 5
/// cell eq. 6's range from the start is narrower than the certified one, and it is the edge of
/// the simulation: stable at its top, not 10 % above.
#[test]
fn certify_checks_the_kappa_range_from_the_cells_start() {
    let exp = |f: &str| format!("{}/../../experiments/{f}", env!("CARGO_MANIFEST_DIR"));
    let json = |f: &str| -> serde_json::Value {
        let o = bin().args(["certify", "--json", &exp(f)]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let v = json("fig6_cable.toml");
    let s = &law_of(&v, "eq6,kappa=2")["from_start"];
    assert_eq!(s["own_kappa_stable"], false, "{s}");
    assert!(s["kappa_range"].is_null(), "{s}");
    let s = &law_of(&v, "eq6,kappa=2,smooth")["from_start"];
    assert_eq!(s["own_kappa_stable"], true, "{s}");
    // An uncertified law gets no check.
    assert!(law_of(&v, "eq19,eq16")["from_start"].is_null());
    let v = json("fig5_cable.toml");
    let eq6 = law_of(&v, "eq6");
    let hi = eq6["from_start"]["kappa_range"][1].as_f64().unwrap();
    let certified = eq6["kappa_max"].as_f64().unwrap();
    assert!(hi > 1.2 && hi < 0.9 * certified, "{hi} of {certified}");
    // The edge, run by `outerloop run` as a user would.
    let dir = temp("from-start");
    let head = std::fs::read_to_string(exp("fig5_cable.toml"))
        .unwrap()
        .split("[[law]]")
        .next()
        .unwrap()
        .replace("duration_s = 30.0", "duration_s = 10.0");
    let stable_at = |kappa: f64| -> bool {
        let f = dir.join(format!("k{kappa}.toml"));
        std::fs::write(
            &f,
            format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\nkappa = {kappa}\n"),
        )
        .unwrap();
        let out = dir.join(format!("out{kappa}"));
        let o = bin()
            .arg("run")
            .arg(&f)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        s.as_array().map_or(&s, |a| &a[0])["stable"] == true
    };
    assert!(stable_at(hi));
    assert!(!stable_at(1.1 * hi));
    let o = bin()
        .args(["certify", &exp("fig5_cable.toml")])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("from the cell's start") && text.contains("small signals only"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 29: a switching law on the Fig. 5 cell — the first bank, `adaptive-eq19`, refused
/// naming its nonlinear candidate, the recommended `adaptive` certified under switching in text
/// and JSON, and `--candidates` naming the candidates that would break the bound.
#[test]
fn certify_says_which_switching_law_it_can_vouch_for_and_why() {
    let dir = temp("certify-switched");
    let cell = dir.join("cell.toml");
    std::fs::write(
        &cell,
        format!(
            "{}[[law]]\nkind = \"desired\"\nname = \"eq19-bank+ff\"\npredictor = \"adaptive-eq19\"\nfeedforward = \"identify\"\n\n[[law]]\nkind = \"desired\"\nname = \"adaptive+ff\"\npredictor = \"adaptive\"\nfeedforward = \"identify\"\n",
            fig5_head(5.0)
        ),
    )
    .unwrap();
    let o = bin()
        .args(["certify", "--json"])
        .arg(&cell)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let law = |name: &str| law_of(&v, name);
    let first = law("eq19-bank+ff");
    assert_eq!(first["stable"], false, "{first}");
    let why = first["note"].as_str().unwrap_or_default();
    assert!(
        why.contains("online-eq19") && why.contains("not linear"),
        "{why}"
    );
    let kb = law("adaptive+ff");
    assert_eq!(kb["stable"], true, "{kb}");
    let gain = kb["switched_loop_gain"].as_f64().unwrap();
    assert!(gain > 0.0 && gain < 1.0, "{kb}");
    let (lo, hi) = (
        kb["kappa_min"].as_f64().unwrap(),
        kb["kappa_max"].as_f64().unwrap(),
    );
    assert!(lo < 1.0 && 1.0 < hi && hi < 2.0, "{kb}");
    let o = bin()
        .args(["certify", "--candidates"])
        .arg(&cell)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("eq19-bank+ff: each candidate alone"),
        "{text}"
    );
    // Within the first bank, the most aggressive white-jerk candidates break the bound.
    let section = text
        .split("adaptive+ff: each candidate alone")
        .next()
        .unwrap();
    assert!(
        section.contains("NOT CERTIFIED") && section.contains("stable"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A drive config for `law` of `cell.toml` in `dir`, listening on `robot`.
fn drive_config(dir: &std::path::Path, law: &str, robot: std::net::SocketAddr) {
    std::fs::write(
        dir.join("drive.toml"),
        format!(
            r#"scenario = "cell.toml"
law = "{law}"
[rsi]
listen = "{robot}"
robot_ip = "127.0.0.1"
sen_type = "ImFree"
silence_ms = 500
cycle_ms = 12
connect_timeout_ms = 300
{LIMITS}[watchdog]
expected_ms = 40.0
predict_ms = 300.0
[log]
file = "log.csv"
capacity = 1000
"#
        ),
    )
    .unwrap();
}

#[test]
fn drive_refuses_an_uncertified_law_before_any_cycle() {
    let out = temp("uncertified");
    let head = fig5_head(5.0);
    std::fs::write(
        out.join("cell.toml"),
        format!(
            "{head}[[law]]\nkind = \"desired\"\nname = \"eq16\"\nsource = \"commanded\"\nk_delta = 7\n[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"
        ),
    )
    .unwrap();
    let robot = common::free();
    // Eq. 16 with k_Δ = 7 on the declared loop model (2 cycles + 60 ms): unstable, refused
    // with exit 2 before the socket is even opened.
    drive_config(&out, "eq16", robot);
    let o = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("not certified") && err.contains("UNSTABLE"),
        "{err}"
    );
    assert!(err.contains("--allow-uncertified"), "{err}");
    assert!(!out.join("log.csv").exists());
    // With the override it goes on to wait for the robot (none comes: exit 2 on the timeout).
    let o = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml", "--allow-uncertified"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("driving an uncertified law"), "{err}");
    assert!(err.contains("no frame from the robot"), "{err}");
    // Eq. 6 is certified on the same model, and the margins are printed.
    drive_config(&out, "eq6", robot);
    let o = bin()
        .current_dir(&out)
        .args(["certify", "drive.toml"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("stable, κ̂ stable in"),
        "{text}"
    );
    assert!(text.contains("declared [following] model"), "{text}");
    // An unknown protocol, and RSI's stop element with EGM or UR, are refused naming the
    // field.
    let drive = std::fs::read_to_string(out.join("drive.toml")).unwrap();
    // Drives `text` as bad.toml: exit 2 with one error line, which is returned.
    let refused = |text: &str| {
        std::fs::write(out.join("bad.toml"), text).unwrap();
        let o = bin()
            .current_dir(&out)
            .args(["drive", "bad.toml"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{text}: {err}");
        let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{err}");
        errors[0].to_owned()
    };
    for (edit, field) in [
        ("protocol = \"profinet\"\n", "protocol"),
        ("protocol = \"egm\"\n", "rsi.stop_element"),
        ("protocol = \"ur\"\n", "rsi.stop_element"),
    ] {
        let text = format!("{edit}{drive}").replace(
            "sen_type = \"ImFree\"",
            "sen_type = \"ImFree\"\nstop_element = \"Stop\"",
        );
        let err = refused(&text);
        assert!(err.contains(field), "{field}: {err}");
    }
    // Issue 32: watchdog and silence values are refused by name, not turned into others.
    for (from, to, want) in [
        (
            "expected_ms = 40.0",
            "expected_ms = inf",
            "watchdog.expected_ms = inf",
        ),
        (
            "expected_ms = 40.0",
            "expected_ms = nan",
            "watchdog.expected_ms = NaN",
        ),
        (
            "predict_ms = 300.0",
            "predict_ms = -1.0",
            "watchdog.predict_ms = -1",
        ),
        ("silence_ms = 500", "silence_ms = 0", "rsi.silence_ms = 0"),
        (
            "connect_timeout_ms = 300",
            "connect_timeout_ms = 0",
            "rsi.connect_timeout_ms = 0",
        ),
    ] {
        assert!(drive.contains(from), "{from}");
        let err = refused(&drive.replace(from, to));
        assert!(err.contains(want), "{to}: {err}");
    }
    // Issue 32: real-time values no kernel takes are refused by name (cpu = 4096 panicked).
    for (section, want) in [
        ("[realtime]\ncpu = 4096\n", "realtime.cpu = 4096"),
        (
            "[realtime]\nfifo_priority = 0\n",
            "realtime.fifo_priority = 0",
        ),
        (
            "[realtime]\nfifo_priority = 100\n",
            "realtime.fifo_priority = 100",
        ),
    ] {
        let err = refused(&format!("{drive}{section}"));
        assert!(err.contains(want), "{section}: {err}");
    }
    // Issue 32: a seventh joint value is refused, not dropped.
    let err = refused(&drive.replace(
        "max_step_deg = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]",
        "max_step_deg = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 9.0]",
    ));
    assert!(
        err.contains("max_step_deg") && err.contains("expected 6 values, found 7"),
        "{err}"
    );
    // Issue 32: the log is opened before any socket and never overwrites an input of the run.
    let cell_before = std::fs::read(out.join("cell.toml")).unwrap();
    std::fs::create_dir_all(out.join("adir")).unwrap();
    for (file, want) in [
        ("cell.toml", "is an input of this run"),
        ("bad.toml", "is an input of this run"),
        ("adir", "is a directory"),
        ("nodir/log.csv", "cannot be created"),
    ] {
        let text = drive.replace("file = \"log.csv\"", &format!("file = \"{file}\""));
        let err = refused(&text);
        assert!(
            err.contains("log.file") && err.contains(want),
            "{file}: {err}"
        );
        assert!(!err.contains("waiting for the robot"), "{err}");
    }
    assert_eq!(std::fs::read(out.join("cell.toml")).unwrap(), cell_before);
    for capacity in ["0", "1000000000000"] {
        let text = drive.replace("capacity = 1000", &format!("capacity = {capacity}"));
        let err = refused(&text);
        assert!(err.contains("log.capacity"), "{capacity}: {err}");
    }
    // Issue 32: a string that the answer to the robot would carry is refused by name, cut to a
    // readable length, before any socket opens (a quote would forge elements on the wire).
    let long = "x".repeat(2000);
    for (sen_type, stop, want) in [
        (
            "ImFree\\\"><AK A1=\\\"5",
            None,
            "rsi.sen_type = \"ImFree\"><AK A1=\"5\"",
        ),
        (long.as_str(), None, "(2000 bytes)"),
        ("Im Free", None, "rsi.sen_type"),
        ("ImFree", Some("Stop></Sen"), "rsi.stop_element"),
    ] {
        let mut text = drive.replace(
            "sen_type = \"ImFree\"",
            &format!("sen_type = \"{sen_type}\""),
        );
        if let Some(stop) = stop {
            text = text.replace("[rsi]\n", &format!("[rsi]\nstop_element = \"{stop}\"\n"));
        }
        let err = refused(&text);
        assert!(
            err.contains(want) && err.contains("letters, digits and _"),
            "{want}: {err}"
        );
        assert!(err.len() < 300, "{err}");
    }
    // Built without ROS 2 (the default), a [ros2] section is refused saying how to build it.
    #[cfg(not(feature = "ros2"))]
    {
        let err = refused(&format!("{drive}[ros2]\ndomain_id = 0\n"));
        assert!(
            err.contains("[ros2]") && err.contains("--features ros2"),
            "{err}"
        );
    }
    // A bad [ros2] section is refused naming the field and value before any DDS traffic.
    #[cfg(feature = "ros2")]
    {
        let cam = "[[ros2.sensor]]\ntopic = \"/cam\"\ntype = \"geometry_msgs/msg/PointStamped\"\n";
        for (section, want) in [
            (
                "[ros2]\ndomain_id = 400\n".to_owned(),
                "ros2.domain_id = 400",
            ),
            ("[ros2]\nflavour = 1\n".to_owned(), "flavour"),
            ("[ros2]\ninterface = \"lo\"\n".to_owned(), "interface"),
            (
                "[ros2]\ninterface = \"192.0.2.1\"\n".to_owned(),
                "interface = 192.0.2.1: not an address of this machine",
            ),
            (
                "[ros2]\ninterface = \"0.0.0.0\"\n".to_owned(),
                "ros2.interface = 0.0.0.0: is the unspecified address",
            ),
            (
                "[ros2]\ninterface = \"239.255.0.1\"\n".to_owned(),
                "is a multicast address",
            ),
            (
                cam.replace("/cam", "/my cam"),
                "the character ' ' (at 3) is not allowed",
            ),
            (
                cam.replace("/cam", &format!("/{}", "c".repeat(100_000))),
                "at most 253",
            ),
            (cam.replace("/cam", "cam"), "ros2.sensor.0.topic = \"cam\""),
            (
                cam.replace("PointStamped", "WrenchStamped"),
                "ros2.sensor.0.type = \"geometry_msgs/msg/WrenchStamped\": the scenario's sensor 0 is a camera",
            ),
            (cam.replace("Point", "Twist"), "ros2.sensor.0.type"),
            (
                format!("{cam}sensor = 3\n"),
                "ros2.sensor.0.sensor = 3: the scenario has 1 sensor(s)",
            ),
            (format!("{cam}clock = \"gps\"\n"), "clock"),
            (
                format!("{cam}max_age_ms = -1.0\n"),
                "ros2.sensor.0.max_age_ms = -1",
            ),
            (
                format!("{cam}min_latency_ms = 5.0\n"),
                "ros2.sensor.0.min_latency_ms = 5: only with clock",
            ),
            (
                format!("{cam}clock = \"estimate\"\nmin_latency_ms = nan\n"),
                "ros2.sensor.0.min_latency_ms = NaN",
            ),
            (
                "[ros2]\n[ros2.publish]\nrate_hz = 1000.0\n".to_owned(),
                "ros2.publish.rate_hz = 1000",
            ),
            (
                "[ros2]\n[ros2.publish]\nnamespace = \"robot\"\n".to_owned(),
                "ros2.publish.namespace",
            ),
        ] {
            let err = refused(&format!("{drive}{section}"));
            assert!(err.contains(want), "{section}: wanted {want}: {err}");
        }
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// A law with the drive's safety monitor between it and the robot.
struct Monitored {
    law: Box<dyn outerloop::control::ControlLaw + Send>,
    monitor: Option<outerloop::safety::SafetyMonitor>,
    robot: outerloop::kinematics::Robot,
    limits: outerloop::safety::SafetyLimits,
    dt: f64,
}

impl outerloop::control::ControlLaw for Monitored {
    fn name(&self) -> &str {
        self.law.name()
    }
    fn reset(&mut self, q0: &outerloop::kinematics::Joints, t0_ns: i64) -> outerloop::Result<()> {
        self.monitor = Some(outerloop::safety::SafetyMonitor::new(
            self.robot.clone(),
            self.limits,
            q0,
        )?);
        self.law.reset(q0, t0_ns)
    }
    fn step(
        &mut self,
        input: &outerloop::control::CycleInput<'_>,
        output: &mut outerloop::control::CycleOutput,
    ) -> outerloop::Result<()> {
        self.law.step(input, output)?;
        if let Some(m) = self.monitor.as_mut() {
            output.q_command = m.step(&output.q_command, self.dt).0;
        }
        Ok(())
    }
}

/// Bad values for the numeric flags: each refused with exit code 2, on one line naming the
/// flag (or its value), quickly; and numbers in exponent form and negative numbers are taken
/// as numbers.
#[test]
fn bad_flag_values_are_refused_by_name() {
    let fig5 = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable.toml"
    );
    let out = temp("flags");
    let o = out.to_str().unwrap().to_owned();
    let excite = out.join("exc");
    let e = bin()
        .args(["excite", "--duration-s", "3", "--out"])
        .arg(&excite)
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let log = excite.join("log.csv");
    let log = log.to_str().unwrap();
    let params = format!("{o}/p.toml");
    // (arguments, a word the error must contain)
    let mut cases: Vec<(Vec<String>, &str)> = Vec::new();
    let mut add = |args: &[&str], word: &'static str| {
        cases.push((args.iter().map(|s| s.to_string()).collect(), word));
    };
    for (flag, bad) in [
        ("--kp", "nan"),
        ("--kp", "-1"),
        ("--kp", "1e9"),
        ("--kd", "inf"),
        ("--kd", "-0.5"),
        ("--kappa", "-1"),
        ("--kappa", "0"),
        ("--kappa", "nan"),
        ("--offset-ms", "nan"),
        ("--offset-ms", "1e9"),
        ("--cycle-ms", "-1"),
        ("--cycle-ms", "0"),
        ("--cycle-ms", "1e9"),
        ("--cycle-ms", "nan"),
        ("--k-delta", "100000000"),
        ("--k-delta", "-1"),
        ("--dead-time-cycles", "1000000000"),
        ("--dead-time-cycles", "-3"),
        ("--filter-ms", "-1"),
        ("--filter-ms", "inf"),
        ("--loop-ms", "nan"),
        ("--loop-ms", "-2e3"),
        ("--delay-ms", "-12"),
        ("--delay-ms", "5"),
        ("--delay-ms", "1e9"),
        ("--delay-ms", "nan"),
    ] {
        add(&["stability", flag, bad], flag.trim_start_matches('-'));
    }
    add(&["stability", "--offset-ms", "5"], "offset-ms");
    add(&["stability", "--law", "pid"], "law");
    for (flag, bad) in [
        ("--duration-s", "-1"),
        ("--duration-s", "1e5"),
        ("--duration-s", "nan"),
        ("--duration-s", "0"),
        ("--torque-nm", "nan"),
        ("--torque-nm", "-5"),
        ("--torque-nm", "inf"),
    ] {
        add(
            &["excite", flag, bad, "--out", &o],
            flag.trim_start_matches('-'),
        );
    }
    for (flag, bad) in [
        ("--max-n-d", "0"),
        ("--max-n-d", "-1"),
        ("--max-n-d", "1000000000"),
        ("--max-n-d", "nan"),
        ("--ridge", "nan"),
        ("--ridge", "-1"),
        ("--ridge", "inf"),
    ] {
        add(
            &["identify", log, flag, bad, "--out", &params],
            flag.trim_start_matches('-'),
        );
    }
    for (flag, bad) in [
        ("--n-p", "0"),
        ("--n-p", "1000"),
        ("--n-p", "-2"),
        ("--n-d", "100000000"),
        ("--latency-cycles", "-1"),
        ("--latency-cycles", "1000000000"),
        ("--ridge", "nan"),
        ("--ridge", "-1e-3"),
    ] {
        add(
            &["fit-predictor", &o, flag, bad, "--out", &params],
            flag.trim_start_matches('-'),
        );
    }
    // Issue 32: special files are refused by what they are, before anything opens them (a
    // FIFO blocked forever, /dev/zero read 1 GiB).
    let fifo = format!("{o}/fifo");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.is_ok_and(|s| s.success()) {
        add(&["run", &fifo, "--out", &o], "is a FIFO");
        add(&["certify", &fifo], "is a FIFO");
        add(&["drive", &fifo], "is a FIFO");
        add(&["identify", &fifo, "--out", &params], "is a FIFO");
        add(&["plot", &fifo], "is a FIFO");
        add(
            &[
                "fk", "--urdf", &fifo, "--base", "b", "--tip", "t", "0", "0", "0", "0", "0", "0",
            ],
            "is a FIFO",
        );
    }
    add(&["run", "/dev/zero", "--out", &o], "is a device");
    add(
        &[
            "fk",
            "--urdf",
            "/dev/zero",
            "--base",
            "b",
            "--tip",
            "t",
            "0",
            "0",
            "0",
            "0",
            "0",
            "0",
        ],
        "is a device",
    );
    add(&["sweep", &o, "--param", "seed=1,2"], "is a directory");
    add(&["fk", "--robot", "kr6-2", "0", "0", "0", "0", "0"], "A6");
    add(
        &["fk", "--robot", "kr6-2", "0", "nan", "0", "0", "0", "0"],
        "nan",
    );
    add(
        &["fk", "--robot", "nosuch", "0", "0", "0", "0", "0", "0"],
        "nosuch",
    );
    add(&["ik", "1e9", "0", "0", "0", "0", "0"], "reach");
    // Robot models from URDF: a missing file, flags without each other, bad links, a file
    // that is not URDF, an arm that is not 6-axis, a NaN origin; a shipped arm out of reach.
    let ur = format!("{o}/ur.urdf");
    let shipped = outerloop_sim::robots::shipped_urdf("ur5e").unwrap();
    std::fs::write(&ur, shipped).unwrap();
    let bad = format!("{o}/bad.urdf");
    std::fs::write(
        &bad,
        shipped.replacen("xyz=\"0 0 0.1625\"", "xyz=\"0 0 nan\"", 1),
    )
    .unwrap();
    let junk = format!("{o}/junk.urdf");
    std::fs::write(&junk, "<robot name=\"x\"><link").unwrap();
    let zeros = ["0", "0", "0", "0", "0", "0"];
    let urdf_case = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["fk"].iter().chain(extra).map(|s| s.to_string()).collect();
        v.extend(zeros.iter().map(|s| s.to_string()));
        v
    };
    for (extra, word) in [
        (
            vec!["--urdf", "/nonexistent.urdf", "--base", "a", "--tip", "b"],
            "nonexistent",
        ),
        (vec!["--urdf", ur.as_str()], "--base"),
        (vec!["--base", "base"], "--urdf"),
        (
            vec!["--urdf", ur.as_str(), "--base", "base", "--tip", "hand"],
            "hand",
        ),
        (
            vec![
                "--urdf",
                ur.as_str(),
                "--base",
                "base",
                "--tip",
                "wrist_2_link",
            ],
            "5 moving joints",
        ),
        (
            vec!["--urdf", bad.as_str(), "--base", "base", "--tip", "tool0"],
            "joint \"shoulder_pan_joint\"",
        ),
        (
            vec!["--urdf", junk.as_str(), "--base", "base", "--tip", "tool0"],
            "junk.urdf",
        ),
        (
            vec![
                "--robot",
                "ur5e",
                "--urdf",
                ur.as_str(),
                "--base",
                "base",
                "--tip",
                "tool0",
            ],
            "--urdf",
        ),
    ] {
        let args = urdf_case(&extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        add(&args, word);
    }
    for robot in ["ur5e", "irb120"] {
        add(
            &["ik", "--robot", robot, "3000", "0", "0", "0", "0", "0"],
            "reach",
        );
    }
    add(
        &["ik", "--near", "0,0", "1000", "0", "500", "0", "180", "0"],
        "near",
    );
    add(&["run", fig5, "--out", fig5], "--out");
    add(
        &["sweep", fig5, "--param", "sensor.0.delay_ms=nan"],
        "delay_ms",
    );
    add(&["sweep", fig5, "--param", "duration_s=1e9"], "duration_s");
    add(&["sweep", fig5, "--param", "nosuch=1"], "nosuch");
    add(&["sweep", fig5, "--param", "law.0.kp"], "PATH=");
    // The grid is counted before it is expanded (300 × 300 one-second points ran for minutes).
    let values: Vec<String> = (0..300).map(|i| format!("{}", 1 + i)).collect();
    let (delays, kappas) = (
        format!("sensor.0.delay_ms={}", values.join(",")),
        format!("duration_s={}", values.join(",")),
    );
    add(
        &["sweep", fig5, "--param", &delays, "--param", &kappas],
        "90000 points",
    );
    add(&["suite", "--families", "fig6", "--out", &o], "fig6");
    add(&["compare", fig5, "--laws", "nosuch"], "nosuch");
    add(&["certify", "/nonexistent.toml"], "nonexistent");
    // A drive config without [rsi] is read as a drive config, and says so.
    let norsi = format!("{o}/norsi.toml");
    std::fs::write(&norsi, "scenario = \"cell.toml\"\nlaw = \"eq6\"\n").unwrap();
    add(&["certify", &norsi], "missing field `rsi`");
    add(&["plot", "/nonexistent.csv"], "nonexistent");
    add(&["drive", "/nonexistent.toml"], "nonexistent");
    let n = cases.len();
    for (args, word) in cases {
        let t = std::time::Instant::now();
        let o = bin().args(&args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        let first = e.lines().find(|l| l.starts_with("error")).unwrap_or("");
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            first.to_lowercase().contains(&word.to_lowercase()),
            "{args:?}: the error line does not name {word}: {e}"
        );
        assert!(t.elapsed().as_secs() < 10, "{args:?}: {:?}", t.elapsed());
    }
    assert!(n >= 60, "{n} cases");
    // Negative and exponent-form numbers are numbers.
    let o = bin()
        .args([
            "fk", "--robot", "kr6-2", "0", "-90", "90", "0", "-5e-17", "0",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["stability", "--offset-ms", "-1.2e1", "--kappa", "1.5e0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&out).unwrap();
}

/// Each run writes its resolved scenario; run again from it, it gives the same numbers, and
/// `plot` reads it: `--radial` is refused for a force task.
#[test]
fn a_run_writes_its_scenario_and_plot_reads_it() {
    let out = temp("resolved");
    let block = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/block_press.toml"
    );
    let first = out.join("first");
    let o = bin()
        .args(["run", block, "--no-plot", "--out"])
        .arg(&first)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again = out.join("again");
    let o = bin()
        .arg("run")
        .arg(first.join("scenario.toml"))
        .args(["--no-plot", "--out"])
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rms = |dir: &std::path::Path| -> Vec<f64> {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x["rms_error_task"].as_f64().unwrap())
            .collect()
    };
    assert_eq!(rms(&first), rms(&again));
    let o = bin()
        .arg("plot")
        .arg(first.join("log.csv"))
        .arg("--radial")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--radial") && e.contains("force"), "{e}");
    let o = bin()
        .arg("plot")
        .arg(first.join("log.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&out).unwrap();
}

/// Flags of `fk` and `ik` may follow the six numbers (which may be negative, in exponent
/// form): the same answer as with the flags first.
#[test]
fn fk_and_ik_take_their_flags_after_the_numbers_too() {
    let out = |line: &str| {
        let args: Vec<&str> = line.split_whitespace().collect();
        let o = bin().args(&args).output().unwrap();
        assert!(
            o.status.success(),
            "{line}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let before = out("ik --near 0,-90,90,0,0,0 1045 0 1320 0 90 0");
    let after = out("ik 1045 0 1320 0 90 0 --near 0,-90,90,0,0,0");
    assert_eq!(before, after);
    assert!(after.contains("nearest"), "{after}");
    let inline = out("ik 1045 0 1320 0 90 -5e-17 --near=0,-90,90,0,0,0");
    assert!(inline.contains("nearest"), "{inline}");
    let fk = out("fk 0 -90 90 0 -5e-17 0 --json --robot kr6-2");
    let v: serde_json::Value = serde_json::from_str(&fk).unwrap();
    assert!(v.is_object() || v.is_array(), "{fk}");
    // A flag the command does not have is still refused by name.
    let o = bin()
        .args(["fk", "0", "-90", "90", "0", "0", "0", "--nope"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--nope"));
}

/// A robot run resolves its cell from the scenario without building the simulated world: a
/// scenario whose contour is a CSV file that is not there cannot be simulated (certified as a
/// scenario, the simulator builds its environment and names the missing file), yet its law
/// certifies and prepares as a drive config, because nothing of the environment but a contact
/// stiffness is read for a robot.
#[test]
fn a_drive_builds_no_simulated_world() {
    let out = temp("no-world");
    // A CSV contour in place of the generated one (whose fields would be refused: no effect).
    let fig5 = fig5_head(5.0);
    let (env, sensors) = (
        fig5.find("[environment]").unwrap(),
        fig5.find("[[sensor]]").unwrap(),
    );
    let head = format!(
        "{}[environment]\nkind = \"contour\"\ncsv = \"not-here.csv\"\n\n{}",
        &fig5[..env],
        &fig5[sensors..]
    );
    assert!(head.contains("not-here.csv"), "{head}");
    std::fs::write(
        out.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
    let o = bin()
        .current_dir(&out)
        .args(["certify", "cell.toml"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("environment.csv") && err.contains("not-here.csv"),
        "{err}"
    );
    let robot = common::free();
    drive_config(&out, "eq6", robot);
    let o = bin()
        .current_dir(&out)
        .args(["certify", "drive.toml"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("stable, κ̂ stable in"),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Issue 32: a log longer than a command reads is refused at the bound, naming it, before more
/// is held (a 10-million-row drive log aborted `identify` at an 805 MB allocation). `identify`
/// regresses on at most 200,000 rows; one more is refused, exactly 200,000 are read.
#[test]
fn a_log_beyond_the_row_bound_is_refused_naming_it() {
    use std::io::Write;
    let out = temp("rows");
    let write = |rows: usize| {
        let path = out.join(format!("log{rows}.csv"));
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut head = vec!["t_s".to_owned()];
        for k in ["q_command", "q_actual"] {
            head.extend((1..=6).map(|j| format!("{k}_a{j}_rad")));
        }
        writeln!(w, "{}", head.join(",")).unwrap();
        for k in 0..rows {
            let t = k as f64 * 0.004;
            let q = (t * 3.0).sin() * 0.1;
            writeln!(w, "{t},{q},{q},{q},{q},{q},{q},{q},{q},{q},{q},{q},{q}").unwrap();
        }
        path
    };
    let long = write(200_001);
    let o = bin().arg("identify").arg(&long).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("more than 200000 rows") && err.contains("head -n 200001"),
        "{err}"
    );
    // At the bound it is read (and then judged on its content: this one never excites).
    let at = write(200_000);
    let o = bin().arg("identify").arg(&at).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("more than 200000 rows"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Issue 28, item 4: a fitting run (eq. 19's built-in fit: eq. 6 + hold on a test path) that
/// faults is named in the refusal, not reported as too few observations to fit on.
#[test]
fn a_faulted_fitting_run_is_named() {
    let out = temp("fit-fault");
    // A divergence bound of 0.1 mm: the fitting run, which starts off the contour, "diverges" at
    // once.
    let head = fig5_head(5.0).replacen("[metrics]", "[metrics]\ndivergence_m = 0.0001", 1);
    assert!(head.contains("divergence_m"), "{head}");
    std::fs::write(
        out.join("cell.toml"),
        format!(
            "{head}[[law]]\nkind = \"desired\"\nname = \"eq19\"\npredictor = \"extrapolate\"\n"
        ),
    )
    .unwrap();
    let o = bin()
        .arg("run")
        .arg(out.join("cell.toml"))
        .arg("--out")
        .arg(out.join("o"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("the fitting run") && err.contains("faulted") && err.contains("diverged"),
        "{err}"
    );
}

/// Issue 29, item 3: `drive` refuses a law whose plant margins are narrower than the
/// identification's uncertainty (the loop models that fit the identification log nearly as
/// well), and drives when they lie within. Here eq. 6 + the file's feedforward is stable for
/// lags ×0.25…×5+ of the identified 50 ms: a file whose fitting models reach down to 5 ms is
/// refused, one of 30…80 ms is driven.
#[test]
fn drive_refuses_an_identification_less_certain_than_the_margins() {
    let out = temp("margins");
    std::fs::write(
        out.join("cell.toml"),
        format!(
            "{}[[law]]\nkind = \"desired\"\nname = \"eq6ff\"\nfeedforward = \"inner.toml\"\nkappa = 2.0\n",
            fig5_head(5.0)
        ),
    )
    .unwrap();
    let inner = |lags: &str| {
        format!(
            "cycle_ms = 12.0\nn_d = 2\nk_q = [[0.1, 0.1, 0.1, 0.1, 0.1, 0.1], [0.05, 0.05, 0.05, 0.05, 0.05, 0.05]]\nk_tau = []\n[observer]\ndead_time_cycles = 2\ntime_constant_ms = 50.0\nrms_error_rad = 0.0001\n[observer.spread]\ndead_time_cycles = [1, 7]\ntime_constant_ms = {lags}\n[fit]\nsamples = 1000\nresidual_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\ntarget_rms_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nscan = [[1, 0.1], [2, 0.05]]\n"
        )
    };
    let robot = common::free();
    drive_config(&out, "eq6ff", robot);
    for (lags, refused) in [("[5.0, 80.0]", true), ("[30.0, 80.0]", false)] {
        std::fs::write(out.join("inner.toml"), inner(lags)).unwrap();
        let o = bin()
            .current_dir(&out)
            .args(["drive", "drive.toml"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(
            err.contains("is not pinned down within the law's plant margins"),
            refused,
            "{lags}: {err}"
        );
        assert_eq!(
            err.contains("no frame from the robot"),
            !refused,
            "{lags}: {err}"
        );
    }
}

/// Limits that act in normal operation are said before the robot (issue 27): `run` on a
/// scenario with the drive's `[limits]` names each law whose commands they changed in more
/// than 10 % of the cycles, and `certify` says the certificate leaves them out; with limits
/// that only guard (`WIDE_LIMITS`) or none, neither says a word.
#[test]
fn limits_that_shape_most_cycles_are_said_by_run_and_certify() {
    let dir = temp("limits-said");
    let law = "[[law]]\nkind = \"desired\"\nname = \"eq6\"\n";
    for (name, limits, said) in [
        ("tight", LIMITS, true),
        ("wide", common::WIDE_LIMITS, false),
        ("none", "", false),
    ] {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, format!("{}{limits}\n{law}", fig5_head(4.0))).unwrap();
        let o = bin()
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(dir.join(name))
            .arg("--no-plot")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout);
        let line = out.lines().find(|l| l.starts_with("limits:"));
        assert_eq!(line.is_some(), said, "{name}: {out}");
        if let Some(line) = line {
            assert!(line.contains("eq6 "), "{line}");
        }
        let o = bin().arg("certify").arg(&file).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let noted = String::from_utf8_lossy(&o.stdout).contains("leaves out the [limits]");
        assert_eq!(noted, !limits.is_empty(), "{name}");
    }
}

/// Issue 31 item 5: `outerloop run` saves the path map of each law that holds one beside its
/// log (`map-<law>.toml`, with its provenance), and a law's `map_file` reads it back on the
/// next run.
#[test]
fn run_saves_the_path_map_and_the_next_run_reads_it() {
    let dir = temp("map-save");
    let text = std::fs::read_to_string(format!(
        "{}/../../experiments/static_map.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
    .replace("duration_s = 30.0", "duration_s = 8.0");
    assert!(text.contains("duration_s = 8.0"));
    std::fs::write(dir.join("cell.toml"), &text).unwrap();
    let o = bin()
        .args(["run", "cell.toml", "--out", "first"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let saved = std::fs::read_to_string(dir.join("first/map-map+ff.toml")).unwrap();
    assert!(
        saved.contains("[provenance]") && saved.contains("tool = \"outerloop run"),
        "{saved}"
    );
    // Only a law with a map writes one.
    assert!(!dir.join("first/map-adaptive+ff.toml").exists());
    // The next run reads it, into the map law and into a look-ahead law (whose rows go into
    // a map of the same bins), and saves the look-ahead law's map in turn.
    let look_ahead = "\n[[law]]\nkind = \"desired\"\nname = \"la\"\npredictor = \"look-ahead\"\nmap_file = \"first/map-map+ff.toml\"\n";
    std::fs::write(
        dir.join("cell.toml"),
        text.replacen(
            "\npredictor = \"map\"",
            "\npredictor = \"map\"\nmap_file = \"first/map-map+ff.toml\"",
            1,
        ) + look_ahead,
    )
    .unwrap();
    let o = bin()
        .args(["run", "cell.toml", "--out", "second"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("second/map-la.toml").exists());
    // A map_file on a predictor without a map: refused where it acts.
    std::fs::write(
        dir.join("cell.toml"),
        text.replacen(
            "\npredictor = \"adaptive\"",
            "\npredictor = \"adaptive\"\nmap_file = \"first/map-map+ff.toml\"",
            1,
        ),
    )
    .unwrap();
    let o = bin()
        .args(["run", "cell.toml", "--out", "third"])
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("map_file") && err.contains("look-ahead"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
