//! Closed-loop checks of the simulator: sensor timing, runner determinism and logging, the
//! stability verdict, scenario validation.

use outerloop::control::{ControlLaw, CycleInput, CycleOutput, Reading, SensorSample, Status};
use outerloop::geometry::{Pose, apply_difference};
use outerloop::kinematics::{Joints, Robot};
use outerloop::laws::FollowReference;
use outerloop::reference::Reference;
use outerloop::{Result, Vec6};
use outerloop_sim::laws::ScenarioReference;
use outerloop_sim::prelude::*;
use outerloop_sim::scenario::{Built, Scenario};

fn paper(duration_s: f64, probe: bool) -> Built {
    let mut s = Scenario::paper_cable();
    s.duration_s = duration_s;
    s.metrics.probe = probe;
    s.build("<test>").unwrap()
}

/// Follows the reference and records every delivered sample with the cycle time it was used at.
struct Recorder {
    inner: FollowReference<ScenarioReference>,
    seen: Vec<(SensorSample, i64)>,
}

impl ControlLaw for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn reset(&mut self, q0: &Joints, t0: i64) -> Result<()> {
        self.seen.clear();
        self.inner.reset(q0, t0)
    }
    fn step(&mut self, input: &CycleInput<'_>, out: &mut CycleOutput) -> Result<()> {
        self.seen
            .extend(input.samples.iter().map(|s| (*s, input.t_ns)));
        self.inner.step(input, out)
    }
}

#[test]
fn camera_samples_have_exact_stamps_and_the_configured_delay_and_jitter() {
    let b = paper(60.0, false);
    let mut law = Recorder {
        inner: FollowReference::new(b.sim.robot.clone(), b.reference),
        seen: Vec::new(),
    };
    let r = b.sim.run(&mut law);
    assert!(r.summary.fault.is_none());
    let seen = &law.seen;
    // 60 s of 20 ms fields: captures 0, 20, ..., and every one delivered before the end.
    assert!(seen.len() >= 2995, "{}", seen.len());
    for (i, (s, _)) in seen.iter().enumerate() {
        assert_eq!(
            s.capture_ns,
            i as i64 * 20_000_000,
            "capture stamp of field {i}"
        );
    }
    let delays: Vec<f64> = seen
        .iter()
        .map(|(s, _)| (s.arrival_ns - s.capture_ns) as f64 * 1e-6)
        .collect();
    let n = delays.len() as f64;
    let mean = delays.iter().sum::<f64>() / n;
    let std = (delays.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
    let (lo, hi) = delays
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &d| (a.min(d), b.max(d)));
    assert!((mean - 24.0).abs() < 0.1, "mean delay {mean} ms");
    // Uniform ±2 ms: standard deviation 2/√3 = 1.155 ms.
    assert!(
        (std - 2.0 / 3f64.sqrt()).abs() < 0.05,
        "jitter std {std} ms"
    );
    assert!(lo >= 22.0 && hi <= 26.0, "{lo}..{hi}");
    // Capture to the control step that uses it: the paper's ≈ 30 ms.
    let to_use: f64 = seen
        .iter()
        .map(|(s, t)| (t - s.capture_ns) as f64 * 1e-6)
        .sum::<f64>()
        / n;
    assert!((to_use - 30.0).abs() < 1.0, "capture to use {to_use} ms");
    // Used no earlier than arrival, and at the first cycle after it.
    for (s, t) in seen {
        assert!(*t >= s.arrival_ns && *t - s.arrival_ns < 12_000_000);
    }
}

#[test]
fn runs_are_deterministic_and_log_every_cycle() {
    let b = paper(5.0, false);
    let run = || {
        let mut law = FollowReference::new(b.sim.robot.clone(), b.reference);
        b.sim.run(&mut law)
    };
    let (a, c) = (run(), run());
    // Rows hold NaN where no sample arrived, so compare the logs as written.
    let csv = |r: &outerloop_sim::runner::RunResult| {
        let mut buf = Vec::new();
        outerloop_sim::output::write_log(&mut buf, "m", &[("law", &r.rows)]).unwrap();
        String::from_utf8(buf).unwrap()
    };
    assert_eq!(csv(&a), csv(&c));
    assert!(csv(&a).starts_with("law,k,t_s,q_command_a1_rad,"));
    // Streamed while the run goes, the log and the samples are the same records, and the
    // summary the same.
    let (mut log, mut samples) = (Vec::new(), Vec::new());
    let mut law = FollowReference::new(b.sim.robot.clone(), b.reference);
    let mut sink = outerloop_sim::output::CsvSink::new("law", &mut log, &mut samples);
    let streamed = b.sim.run_into(&mut law, &mut sink);
    sink.finish().unwrap();
    let body = csv(&a);
    assert_eq!(
        String::from_utf8(log).unwrap(),
        body[body.find('\n').unwrap() + 1..]
    );
    let mut buf = Vec::new();
    outerloop_sim::output::write_samples(&mut buf, &[("law", &a.samples)]).unwrap();
    let all = String::from_utf8(buf).unwrap();
    assert_eq!(
        String::from_utf8(samples).unwrap(),
        all[all.find('\n').unwrap() + 1..]
    );
    assert_eq!(streamed, a.summary);
    assert_eq!(a.summary, c.summary);
    assert_eq!(a.rows.len() as u64, b.sim.cycles() + 1);
    for (k, r) in a.rows.iter().enumerate() {
        assert_eq!(r.k, k as u64);
        assert_eq!(r.t_ns, k as i64 * 12_000_000);
    }
    // A different seed gives a different contour and so different errors.
    let mut s = Scenario::paper_cable();
    s.duration_s = 5.0;
    s.metrics.probe = false;
    s.seed = 2;
    let b2 = s.build("<test>").unwrap();
    let mut law = FollowReference::new(b2.sim.robot.clone(), b2.reference);
    let d = b2.sim.run(&mut law);
    assert_ne!(a.summary.rms_error_m, d.summary.rms_error_m);
}

#[test]
fn open_loop_error_is_the_cable_offset_seen_by_the_robot() {
    // Without feedback the tool follows the 1 m arc (lagging by the plant), so the error is the
    // cable's offset from the arc: bounded by the 30 mm amplitude plus the robot's lag error.
    let b = paper(20.0, true);
    let mut law = FollowReference::new(b.sim.robot.clone(), b.reference);
    let r = b.sim.run(&mut law);
    let s = &r.summary;
    assert!(s.fault.is_none());
    assert!(s.stable, "{s:?}");
    assert!(s.rms_error_m > 0.005 && s.max_error_m < 0.035, "{s:?}");
    assert!(s.probe_ratio.unwrap() < 0.05);
    // Ground truth = |r_tool − r_cable| up to noise: check one row by hand.
    let row = &r.rows[1000];
    assert!((row.true_value.abs() - row.error_m).abs() < 1e-12);
}

/// A deliberately simple accumulating law on the camera's x component,
/// `x_c(k) = x_c(k−1) + g·R_s·(s_d − s_a)` (eq. 1 with K_d = 0), for the verdict tests.
struct Integrating {
    robot: Robot,
    reference: ScenarioReference,
    gain: f64,
    offset: f64,
    q: Joints,
}

impl ControlLaw for Integrating {
    fn name(&self) -> &str {
        "integrating"
    }
    fn reset(&mut self, q0: &Joints, _t0: i64) -> Result<()> {
        self.q = *q0;
        self.offset = 0.0;
        Ok(())
    }
    fn step(&mut self, input: &CycleInput<'_>, out: &mut CycleOutput) -> Result<()> {
        for s in input.samples {
            if let Reading::Position { s, .. } = s.reading {
                self.offset -= self.gain * s.x;
            }
        }
        let xr = self.reference.pose(input.t_ns);
        // Offset along the flange x axis (radially inwards).
        let dir = xr.rotation * nalgebra::Vector3::x();
        let d = dir * self.offset;
        let xd: Pose = apply_difference(&xr, &Vec6::new(d.x, d.y, d.z, 0.0, 0.0, 0.0));
        self.q = self.robot.ik_nearest(&xd, &self.q)?;
        out.q_command = self.q;
        out.x_desired = xd;
        out.status = Status::Running;
        Ok(())
    }
}

#[test]
fn verdict_separates_a_stable_from_an_unstable_gain() {
    let b = paper(12.0, true);
    let mut verdicts = Vec::new();
    for gain in [0.1, 1.5] {
        let mut law = Integrating {
            robot: b.sim.robot.clone(),
            reference: b.reference,
            gain,
            offset: 0.0,
            q: b.sim.q0,
        };
        let r = b.sim.run(&mut law);
        verdicts.push((
            gain,
            r.summary.stable,
            r.summary.probe_ratio,
            r.summary.fault.clone(),
        ));
    }
    assert!(verdicts[0].1, "gain 0.1 should be stable: {verdicts:?}");
    assert!(!verdicts[1].1, "gain 1.5 should be unstable: {verdicts:?}");
}

#[test]
fn scenario_errors_name_file_field_and_value() {
    let e = Scenario::parse("duration_s = 10\n[plant]\ncycle_ms = 0\n", "a.toml")
        .unwrap()
        .build("a.toml")
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "a.toml: plant.cycle_ms = 0: out of range: must be 0.1 … 1000"
    );
    let e = Scenario::parse("[plant]\ncycle_mz = 12\n", "b.toml").unwrap_err();
    let text = e.to_string();
    assert!(
        text.starts_with("b.toml: line 2:") && text.contains("cycle_mz"),
        "{text}"
    );
    assert!(!text.contains('\n'));
    let e = Scenario::parse("[[sensor]]\nkind = \"lidar\"\n", "c.toml")
        .unwrap()
        .build("c.toml")
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "c.toml: sensor[0].kind = \"lidar\": use camera or force"
    );
    // Settings that would measure nothing or hold NaN are refused.
    for (text, field) in [
        ("[environment]\nz_m = nan\n", "environment.z_m"),
        (
            "[environment]\nkind = \"oscillation\"\nphase_deg = nan\n",
            "environment.phase_deg",
        ),
    ] {
        let e = Scenario::parse(text, "n.toml")
            .unwrap()
            .build("n.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(&format!("n.toml: {field} = ")), "{e}");
    }
    // Law specs are typed: a misspelt predictor, pose source or kind is refused at parse time
    // with its line and the valid names.
    for (field, bad, valid) in [
        ("predictor", "extrapolat", "`extrapolate`"),
        ("source", "comanded", "`commanded`"),
        ("kind", "pid", "`pd`"),
    ] {
        let text = format!("[[law]]\n{field} = \"{bad}\"\n");
        let e = Scenario::parse(&text, "l.toml").unwrap_err().to_string();
        assert!(
            e.starts_with("l.toml: line 2:") && e.contains(bad) && e.contains(valid),
            "{e}"
        );
    }
    let e = Scenario::parse("robot = \"kr5\"\n", "d.toml")
        .unwrap()
        .build("d.toml")
        .unwrap_err();
    assert!(
        e.to_string()
            .starts_with("d.toml: robot = \"kr5\": unknown robot model")
    );
    let e = Scenario::parse("[[sensor]]\ndelay_ms = 1\njitter_ms = 3\n", "e.toml")
        .unwrap()
        .build("e.toml")
        .unwrap_err();
    assert_eq!(e.field, "sensor[0].jitter_ms");
    // A camera's standoff lies along the axes it does not measure.
    let e = Scenario::parse("[[sensor]]\nstandoff_m = [0.01, 0.0, 0.5]\n", "s.toml")
        .unwrap()
        .build("s.toml")
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "s.toml: sensor[0].standoff_m[0] = 0.01: is along the measured axis x: the reading says where the object is there; give the standoff along the unmeasured axes only"
    );
    let e = Scenario::parse("[[sensor]]\nstandoff_m = [0.0, 0.0, 11.0]\n", "s.toml")
        .unwrap()
        .build("s.toml")
        .unwrap_err();
    assert!(
        e.to_string()
            .starts_with("s.toml: sensor[0].standoff_m[2] = 11: out of range"),
        "{e}"
    );
    let e = Scenario::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/x.toml: file: cannot read")
    );
}

#[test]
fn built_in_scenario_parses_and_builds() {
    let s = Scenario::paper_cable();
    assert_eq!(s.name, "fig5-cable");
    let b = s.build("<built-in>").unwrap();
    assert_eq!(b.sim.plant.cycle_ns, 12_000_000);
    assert!((b.sim.plant.time_constant_s() - 0.080).abs() < 1e-12);
}

/// docs/scenarios.md names every field a scenario file can hold.
#[test]
fn scenario_reference_documents_every_field() {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/scenarios.md"
    ))
    .unwrap();
    let mut s = outerloop_sim::scenario::Scenario::default();
    // A law of every kind, source and predictor: every field of a law appears once.
    use outerloop_sim::laws::{
        DesiredSpec, FeedforwardSpec, LawSpec, PdSpec, PredictorKind, PredictorSpec, ReferenceSpec,
        SourceKind, SourceSpec,
    };
    s.law.push(LawSpec::Pd(PdSpec::default()).named("x"));
    s.law.push(LawSpec::Reference(ReferenceSpec::default()));
    for p in PredictorKind::ALL {
        s.law.push(LawSpec::Desired(DesiredSpec {
            predictor: PredictorSpec::of(*p),
            smoothing: Some(Default::default()),
            feedforward: FeedforwardSpec::Identify(Default::default()),
            ..Default::default()
        }));
    }
    for k in SourceKind::ALL {
        s.law.push(LawSpec::Desired(DesiredSpec {
            source: SourceSpec::of(*k),
            ..Default::default()
        }));
    }
    s.start_joints_deg = Some([0.0; 6]);
    s.environment.contour_seed = Some(1);
    s.environment.csv = Some("x.csv".into());
    s.task.switch = Some(Default::default());
    let v = toml::Value::try_from(&s).unwrap();
    let mut missing = Vec::new();
    fn walk(v: &toml::Value, doc: &str, missing: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    if !doc.contains(&format!("| `{k}` |")) {
                        missing.push(k.clone());
                    }
                    walk(x, doc, missing);
                }
            }
            toml::Value::Array(a) => a.iter().for_each(|x| walk(x, doc, missing)),
            _ => {}
        }
    }
    walk(&v, &doc, &mut missing);
    assert!(missing.is_empty(), "docs/scenarios.md lacks {missing:?}");
    // The range column says what `limits` checks.
    for r in outerloop_sim::limits::RANGES {
        let leaf = r.path.rsplit('.').next().unwrap();
        let row = format!("| `{leaf}` |");
        let range = format!("| {} |", r.describe());
        assert!(
            doc.lines()
                .any(|l| l.starts_with(&row) && l.contains(&range)),
            "docs/scenarios.md: the row of {} lacks its range {range}",
            r.path
        );
    }
}

/// The built-in eq. 19 fit must not fit on the evaluated path, `latency_cycles` must not be
/// silently ignored next to a predictor file, and a robot without actual positions can still
/// use the built-in fit (its test path runs with the law's own pose stand-in).
#[test]
fn eq19_fit_refuses_in_sample_paths_and_contradicting_latency() {
    use outerloop_sim::laws::{ExtrapolationFile, LawSpec};
    let try_build = |s: &Scenario, spec: &LawSpec, file: &str| {
        let b = s.build(file).unwrap();
        spec.build(s, &b.sim, b.reference, file, "law[0]")
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    let eq19_fields = "predictor = \"extrapolate\"\nn_p = 4\n";
    let eq19 = LawSpec::from_toml(&format!("{eq19_fields}fit_duration_s = 10.0")).unwrap();
    let mut s = Scenario::paper_cable();
    s.duration_s = 3.0;
    // One component of one wavelength: another seed only shifts the phase.
    s.environment.components = 1;
    (
        s.environment.min_wavelength_m,
        s.environment.max_wavelength_m,
    ) = (1.0, 1.0);
    let e = try_build(&s, &eq19, "a.toml").unwrap_err();
    assert!(
        e.contains("one-component") && e.contains("predictor_file"),
        "{e}"
    );
    // In a band of wavelengths another seed draws another wavelength: a new instance.
    (
        s.environment.min_wavelength_m,
        s.environment.max_wavelength_m,
    ) = (0.4, 1.2);
    assert!(try_build(&s, &eq19, "a.toml").is_ok());
    (
        s.environment.min_wavelength_m,
        s.environment.max_wavelength_m,
    ) = (0.3, 3.0);
    // The fit seed equal to the contour's own seed.
    s.environment.components = 6;
    s.environment.contour_seed = Some(1000);
    let e = try_build(&s, &eq19, "a.toml").unwrap_err();
    assert!(e.contains("own seed"), "{e}");
    s.environment.contour_seed = None;
    assert!(try_build(&s, &eq19, "a.toml").is_ok());
    // No actual positions: the fit runs with eq. 16 too.
    let mut blind = s.clone();
    blind.plant.reports_actual = false;
    let eq16 = LawSpec::from_toml(&format!(
        "{eq19_fields}fit_duration_s = 10.0\nsource = \"commanded\"\nk_delta = 4"
    ))
    .unwrap();
    try_build(&blind, &eq16, "a.toml").unwrap();
    // A predictor file fitted at latency 4, and a law that says 6.
    let dir = std::env::temp_dir().join(format!("outerloop-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = ExtrapolationFile {
        cycle_ms: 12.0,
        latency_cycles: 4,
        n_p: 1,
        k: vec![vec![[4.0; 3]]; 1],
        observations: 100,
        provenance: None,
    };
    std::fs::write(dir.join("p.toml"), f.to_toml()).unwrap();
    let scenario_file = dir.join("s.toml").display().to_string();
    let with_latency = |l: usize| {
        LawSpec::from_toml(&format!(
            "{eq19_fields}predictor_file = \"p.toml\"\nlatency_cycles = {l}"
        ))
        .unwrap()
    };
    let with_file = with_latency(6);
    let e = try_build(&s, &with_file, &scenario_file).unwrap_err();
    assert!(
        e.contains("latency_cycles = 6") && e.contains("latency of 4 cycles"),
        "{e}"
    );
    let agreeing = with_latency(4);
    try_build(&s, &agreeing, &scenario_file).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A field that cannot act where it is written is refused with the reason, never ignored.
#[test]
fn fields_that_cannot_act_are_refused() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable.toml"
    ))
    .unwrap();
    let head = base.split("[[law]]").next().unwrap().to_owned();
    for (law, field, why) in [
        (
            "kind = \"pd\"\npredictor = \"linear\"",
            "predictor",
            "kind = \"pd\"",
        ),
        ("kp = [0.5, 0.5, 0.5]", "kp", "acts only with kind = \"pd\""),
        (
            "kind = \"pd\"\nperiod_s = 2.0",
            "period_s",
            "kind = \"desired\" and predictor = \"oscillation\"",
        ),
        (
            "kind = \"reference\"\nkappa = 2.0",
            "kappa",
            "kind = \"reference\"",
        ),
        ("kapa = 1.0", "kapa", "did you mean kappa"),
        (
            "identify_duration_s = 5.0",
            "identify_duration_s",
            "feedforward = \"identify\"",
        ),
        (
            "predictor = \"adaptive\"\nlatency_cycles = 3",
            "latency_cycles",
            "predictor = \"linear\"",
        ),
        (
            "predictor = \"conveyor\"\nsupervise = false\nlatency_cycles = 3",
            "latency_cycles",
            "supervised motion model",
        ),
        (
            "predictor = \"extrapolate\"\npredictor_file = \"p.toml\"\nfit_duration_s = 5.0",
            "fit_duration_s",
            "built-in eq. 19 fit",
        ),
        (
            "fuse_desired = [[0.0, 0.0, 0.0]]",
            "fuse_desired",
            "fused sensors",
        ),
        ("smoothing = 1", "smoothing", "true or false"),
        ("predictor = \"bogus\"", "predictor", "unknown variant"),
        (
            "source = \"observer\"\nk_delta = 3",
            "k_delta",
            "source = \"commanded\"",
        ),
        (
            "smoothing_max_speed_m_s = 0.5",
            "smoothing_max_speed_m_s",
            "smoothing = true",
        ),
        (
            "profile_look_ahead = false",
            "profile_look_ahead",
            "desired_profile",
        ),
        ("n_p = 4", "n_p", "extrapolate"),
        ("k_delta = 3", "k_delta", "commanded"),
        ("period_s = 2.0", "period_s", "oscillation"),
        ("estimate_period = true", "estimate_period", "oscillation"),
        (
            "predictor = \"conveyor\"\nsupervise = true\nforgetting = 0.9",
            "forgetting",
            "chosen from the data",
        ),
        // Supervised is the default of a motion model: a fixed forgetting needs it off.
        (
            "predictor = \"conveyor\"\nforgetting = 0.9",
            "forgetting",
            "supervise = false",
        ),
        ("supervise = false", "supervise", "predictor = \"conveyor\""),
        ("switch_ramp_s = 1.0", "switch_ramp_s", "task.switch"),
        // The limit on the map's commands acts where the certificate bounds them.
        (
            "predictor = \"map\"\nfeedforward = \"identify\"\nmap_command_limit = 8.0",
            "map_command_limit",
            "predictor = \"adaptive-map\" and a feedforward",
        ),
        (
            "predictor = \"adaptive-map\"\nmap_command_limit = 8.0",
            "map_command_limit",
            "predictor = \"adaptive-map\" and a feedforward",
        ),
        (
            "predictor = \"adaptive\"\nmap_command_limit = 8.0",
            "map_command_limit",
            "predictor = \"look-ahead\"",
        ),
    ] {
        let text = format!("{head}[[law]]\n{law}\n");
        // Refused as the file is read, or (what depends on the task) as the law is built.
        let e = match Scenario::parse(&text, "f.toml") {
            Err(e) => e.to_string(),
            Ok(s) => {
                let b = s.build("f.toml").unwrap();
                match s.law[0].build(&s, &b.sim, b.reference, "f.toml", "law[0]") {
                    Ok(_) => panic!("{law}: accepted"),
                    Err(e) => e.to_string(),
                }
            }
        };
        assert!(
            e.contains(&format!("law[0].{field}")) && e.contains(why),
            "{law}: {e}"
        );
    }
    // An impedance on a component the task does not sense (force sensor, z only).
    let force = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/block_impedance.toml"
    ))
    .unwrap();
    let head = force.split("[[law]]").next().unwrap().to_owned();
    let text = format!("{head}[[law]]\nimpedance_n_per_m = [1000.0, 0.0, 0.0]\n");
    let s = Scenario::parse(&text, "g.toml").unwrap();
    let b = s.build("g.toml").unwrap();
    let e = match s.law[0].build(&s, &b.sim, b.reference, "g.toml", "law[0]") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("impedance_n_per_m") && e.contains("not in task.components"),
        "{e}"
    );
}
