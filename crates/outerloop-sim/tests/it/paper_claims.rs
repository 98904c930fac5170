//! The paper's qualitative claims (Sect. VI, Figs. 5 and 6) on shortened runs of the
//! experiments' scenarios, asserting what the simulation measures — including where it
//! disagrees with the paper (eq. 16 with k_Δ = 7; see docs/experiments.md).

use outerloop_sim::laws::{
    DesiredSpec, FeedforwardSpec, IdentifySpec, LawSpec, MotionSpec, OscillationSpec,
    PredictorKind, PredictorSpec,
};

/// `law` with its desired-pose fields changed by `f`.
fn with(law: &LawSpec, f: impl FnOnce(&mut DesiredSpec)) -> LawSpec {
    let mut l = law.clone();
    f(l.desired_mut().expect("a desired-pose law"));
    l
}

/// The desired-pose law with an identified feedforward (a 20 s excitation) and `predictor`.
fn with_ff(predictor: PredictorSpec) -> LawSpec {
    LawSpec::Desired(DesiredSpec {
        predictor,
        feedforward: FeedforwardSpec::Identify(IdentifySpec {
            identify_duration_s: 20.0,
            ..IdentifySpec::default()
        }),
        ..DesiredSpec::default()
    })
}
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Summary;
use outerloop_sim::scenario::Scenario;

/// An experiment's scenario and its path.
fn load(file: &str) -> (Scenario, String) {
    let path = format!("{}/../../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
    (Scenario::load(std::path::Path::new(&path)).unwrap(), path)
}

fn run(file: &str, duration_s: f64) -> Vec<Summary> {
    let (mut s, path) = load(file);
    s.duration_s = duration_s;
    run_laws(&s, &path)
}

/// Every law of scenario `s` (read from `path`).
fn run_laws(s: &Scenario, path: &str) -> Vec<Summary> {
    let b = s.build(path).unwrap();
    s.law
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            let mut law = spec
                .build(s, &b.sim, b.reference, path, &format!("law[{i}]"))
                .unwrap();
            b.sim.run(law.as_mut()).summary
        })
        .collect()
}

fn get<'a>(s: &'a [Summary], law: &str) -> &'a Summary {
    s.iter().find(|x| x.law == law).unwrap()
}

#[test]
fn fig5_extrapolation_with_feedforward_beats_pd_which_beats_basic_eq6() {
    let s = run("fig5_cable.toml", 12.0);
    let (pd, eq6, eq19) = (get(&s, "pd"), get(&s, "eq6"), get(&s, "eq19+ff"));
    assert!(pd.stable && eq6.stable && eq19.stable, "{s:#?}");
    // "slightly superior to our basic approach"
    assert!(pd.rms_error_m < eq6.rms_error_m, "{pd:?} {eq6:?}");
    // "by far superior when using an extrapolation according to (19)"
    assert!(eq19.rms_error_m < 0.6 * pd.rms_error_m, "{eq19:?} {pd:?}");
    assert!(eq19.rms_error_m < 0.7 * get(&s, "pd-best").rms_error_m);
    assert!(get(&s, "eq20+ff").rms_error_m < eq19.rms_error_m);
}

#[test]
fn fig6_kappa_two_is_bounded_and_eq16_with_extrapolation_is_not_in_this_plant() {
    let s = run("fig6_cable.toml", 12.0);
    let pd = get(&s, "pd");
    // κ = 2 with a smoothed start: bounded, about as good as PD (paper: "slightly superior").
    let k2 = get(&s, "eq6,kappa=2,smooth");
    assert!(
        k2.stable && k2.rms_error_m < 1.2 * pd.rms_error_m,
        "{k2:?} {pd:?}"
    );
    // Measured disagreement: eq. 16 (x_c(k − 7)) with eq. 19 and feedforward is unstable on the
    // dead-time + two-lag KRC1 model, while the identified-model observer matches the
    // measured-pose result of Fig. 5.
    assert!(!get(&s, "eq19+ff,eq16").stable);
    let obs = get(&s, "eq19+ff,observer");
    let measured = get(&run("fig5_cable.toml", 12.0), "eq19+ff").rms_error_m;
    assert!(
        obs.stable && (obs.rms_error_m - measured).abs() < 0.1 * measured,
        "{obs:?} vs {measured}"
    );
    // eq. 16 alone (hold) stays bounded (no divergence), though marginal: the probe verdict
    // depends on the run length (stable over 30 s, not over 12 s).
    let e16 = get(&s, "eq6,eq16,smooth");
    assert!(e16.fault.is_none() && e16.max_error_m < 0.01, "{e16:?}");
}

#[test]
fn force_contour_and_block_pressing_keep_the_camera_ordering() {
    let s = run("force_contour.toml", 12.0);
    let (pd, eq6, eq19) = (get(&s, "pd"), get(&s, "eq6"), get(&s, "eq19+ff"));
    assert!(pd.stable && eq6.stable && eq19.stable, "{s:#?}");
    assert!(eq19.rms_error_m < pd.rms_error_m && pd.rms_error_m < eq6.rms_error_m);

    // Pressing: eq. 6 reaches the 20 N set-point without overshoot, PD overshoots.
    let (sc, path) = load("block_press.toml");
    let b = sc.build(&path).unwrap();
    let peak = |i: usize| {
        let mut law = sc.law[i]
            .build(&sc, &b.sim, b.reference, &path, "law")
            .unwrap();
        let r = b.sim.run(law.as_mut());
        assert!(r.summary.stable, "{:?}", r.summary);
        r.rows
            .iter()
            .map(|row| -row.true_value)
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
    };
    let (pd_peak, eq6_peak) = (peak(0), peak(1));
    assert!(
        eq6_peak < 21.0 && eq6_peak > 19.0,
        "eq. 6 peak {eq6_peak} N"
    );
    assert!(pd_peak > 30.0, "PD peak {pd_peak} N");
}

/// Sect. V, moving objects: an a-priori motion model with online-adapted parameters predicts
/// an oscillating and a conveyed part far better than eq. 19 (linear extrapolation), which in
/// turn beats hold.
#[test]
fn motion_models_beat_extrapolation_on_moving_objects() {
    for (file, duration_s) in [
        ("moving_oscillation.toml", 8.0),
        ("moving_conveyor.toml", 8.0),
        ("moving_parabola.toml", 4.0),
    ] {
        let s = run(file, duration_s);
        let (hold, linear, model) = (get(&s, "eq6+ff"), get(&s, "linear+ff"), get(&s, "model+ff"));
        assert!(
            hold.stable && linear.stable && model.stable,
            "{file}: {s:#?}"
        );
        assert!(
            model.rms_error_m * 3.0 < linear.rms_error_m,
            "{file}: {model:?} vs {linear:?}"
        );
        assert!(
            linear.rms_error_m < hold.rms_error_m,
            "{file}: {linear:?} vs {hold:?}"
        );
    }
}

/// Sect. V impedance (eq. 21): in steady state every law satisfies
/// `E_d·(x − x_r) + (f − f_d) = 0` along the pressing direction, so E_d = 0 reaches the desired
/// 20 N, a stiff E_d holds the reference (the force the compliances give there), and E_d in
/// between lands where the equation says.
#[test]
fn impedance_settles_where_eq_21_says() {
    let (sc, path) = load("block_impedance.toml");
    let b = sc.build(&path).unwrap();
    let z_r = 0.49;
    let f_d = -20.0;
    let mut forces = Vec::new();
    for (i, e_d) in [(0usize, 0.0), (1, 1000.0), (2, 1e6)] {
        let mut law = sc.law[i]
            .build(&sc, &b.sim, b.reference, &path, "law")
            .unwrap();
        let r = b.sim.run(law.as_mut());
        assert!(r.summary.stable, "{:?}", r.summary);
        let tail = &r.rows[r.rows.len() - 200..];
        let z = tail.iter().map(|x| x.x_actual.z).sum::<f64>() / tail.len() as f64;
        let f = tail.iter().map(|x| x.true_value).sum::<f64>() / tail.len() as f64;
        let residual = e_d * (z - z_r) + (f - f_d);
        assert!(
            residual.abs() < 0.05,
            "E_d {e_d}: residual {residual} N (z {z}, f {f})"
        );
        forces.push(f);
    }
    assert!((forces[0] - f_d).abs() < 0.05);
    assert!(
        forces[0] < forces[1] && forces[1] < forces[2] && forces[2] < -4.0,
        "{forces:?}"
    );
}

/// Sect. V time-varying s_d(k): a force profile (10 → 30 → 10 N) is tracked far better when the
/// future desired poses use the profile's future values than with the current value only.
#[test]
fn a_known_force_profile_is_tracked_when_its_future_feeds_the_feedforward() {
    let s = run("force_profile.toml", 9.0);
    let (now, ahead) = (get(&s, "current-sd+ff"), get(&s, "profile-sd+ff"));
    assert!(now.stable && ahead.stable, "{s:#?}");
    assert!(
        ahead.rms_error_m * 5.0 < now.rms_error_m,
        "{ahead:?} vs {now:?}"
    );
}

/// Sect. V fusion: two equally noisy cameras fused with inverse-variance weights beat the
/// better of them alone on average over six contour and noise seeds, with hold and with the
/// adaptive predictor (whose prediction leaves more of the error to the noise). With hold, where
/// the lag dominates, and on some seeds with the adaptive predictor too, a seed may gain
/// nothing (within 2 %).
#[test]
fn fused_cameras_beat_the_better_single_camera() {
    let s = run("fusion_cameras.toml", 12.0);
    let best = get(&s, "camera-0")
        .rms_error_m
        .min(get(&s, "camera-1").rms_error_m);
    let fused = get(&s, "fused");
    assert!(
        fused.stable && fused.rms_error_m < best,
        "{fused:?} vs {best}"
    );
    let hold = LawSpec::default();
    let adaptive = with_ff(PredictorSpec::of(PredictorKind::Adaptive));
    for (name, law, each_below, mean_below) in [
        ("hold", hold, 1.02, 0.97),
        ("adaptive", adaptive, 1.02, 0.93),
    ] {
        let mut ratios = Vec::new();
        for seed in 1..=6 {
            let laws = [
                ("0", law.clone()),
                ("1", with(&law, |d| d.sensing.sensor = Some(1))),
                ("fused", with(&law, |d| d.fuse = vec![1])),
            ];
            let s = run_variant(
                "fusion_cameras.toml",
                |s| {
                    s.duration_s = 12.0;
                    s.seed = seed;
                },
                &laws,
            );
            let best = get(&s, "0").rms_error_m.min(get(&s, "1").rms_error_m);
            let fused = get(&s, "fused");
            println!(
                "{name}, seed {seed}: better single {:.3} mm, fused {:.3} mm",
                best * 1e3,
                fused.rms_error_m * 1e3
            );
            assert!(
                fused.stable && fused.rms_error_m < each_below * best,
                "{name}, seed {seed}: {fused:?} vs {best}"
            );
            ratios.push(fused.rms_error_m / best);
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!(mean < mean_below, "{name}: {ratios:?}");
    }
}

/// Sect. V switching, mechanics: until the switch the law is exactly the primary sensor's;
/// after an instant or a blended switch to the other camera it keeps tracking.
#[test]
fn switching_hands_over_between_sensors() {
    let (mut sc, path) = load("fusion_cameras.toml");
    sc.duration_s = 12.0;
    sc.metrics.probe = false;
    let b = sc.build(&path).unwrap();
    let alone = {
        let mut law = sc.law[0]
            .build(&sc, &b.sim, b.reference, &path, "law")
            .unwrap();
        b.sim.run(law.as_mut())
    };
    sc.task.switch = Some(outerloop_sim::scenario::TaskSwitchSpec {
        to_sensor: 1,
        at_s: 5.0,
        ..Default::default()
    });
    let b = sc.build(&path).unwrap();
    for ramp in [0.0, 0.5] {
        let spec = with(&sc.law[0], |d| d.switch_ramp_s = ramp);
        let mut law = spec.build(&sc, &b.sim, b.reference, &path, "law").unwrap();
        let r = b.sim.run(law.as_mut());
        let k_switch = (5.0 / 0.012) as usize;
        for k in 0..k_switch {
            assert_eq!(
                r.rows[k].q_command, alone.rows[k].q_command,
                "ramp {ramp}, cycle {k}"
            );
        }
        assert!(
            r.summary.stable && r.summary.max_error_m < 0.01,
            "ramp {ramp}: {:?}",
            r.summary
        );
    }
}

/// Sect. V switching from a camera (radial offset and height) to a force sensor (radial force
/// only) during motion: the C² blend of the two targets over 1 s keeps the desired and the actual
/// accelerations around the switch far below an instant switch's, and ends in the same contact.
#[test]
fn blended_switching_limits_the_acceleration_of_an_instant_switch() {
    let (mut sc, path) = load("switch_camera_force.toml");
    sc.duration_s = 14.0;
    let b = sc.build(&path).unwrap();
    let at = sc.task.switch.as_ref().unwrap().at_s;
    // Peak acceleration (second difference) of a position within [at − 0.1 s, at + 1.5 s].
    let peak = |rows: &[outerloop_sim::runner::LogRow],
                x: &dyn Fn(usize) -> nalgebra::Vector3<f64>| {
        (1..rows.len() - 1)
            .filter(|&i| {
                let t = rows[i].t_ns as f64 * 1e-9;
                t >= at - 0.1 && t <= at + 1.5
            })
            .map(|i| (x(i + 1) - 2.0 * x(i) + x(i - 1)).norm() / 0.012f64.powi(2))
            .fold(0.0, f64::max)
    };
    let mut out = Vec::new();
    for spec in &sc.law {
        let mut law = spec.build(&sc, &b.sim, b.reference, &path, "law").unwrap();
        let r = b.sim.run(law.as_mut());
        let a_d = peak(&r.rows, &|i| r.rows[i].x_desired);
        let a_a = peak(&r.rows, &|i| r.rows[i].x_actual);
        // Radial force over the last 2 s: compliance-scaled error (1 mm ≙ 1 N).
        let tail: Vec<f64> = r
            .rows
            .iter()
            .filter(|x| x.t_ns >= 12_000_000_000)
            .map(|x| x.error_m)
            .collect();
        let tail_rms = (tail.iter().map(|e| e * e).sum::<f64>() / tail.len() as f64).sqrt();
        println!(
            "{}: peak accel around the switch desired {a_d:.2} m/s², actual {a_a:.2} m/s²; force error after 12 s {:.2} N RMS",
            spec.display_name(),
            tail_rms * 1e3
        );
        assert!(r.summary.stable, "{:?}", r.summary);
        out.push((a_d, a_a, tail_rms));
    }
    let (instant, blended) = (out[0], out[1]);
    assert!(
        instant.0 > 5.0 * blended.0,
        "desired: {instant:?} vs {blended:?}"
    );
    assert!(
        instant.1 > 2.0 * blended.1,
        "actual: {instant:?} vs {blended:?}"
    );
    // Both press 10 N against the wall in the end (the error is the force's, not the camera's).
    assert!(
        instant.2 < 0.002 && blended.2 < 0.002,
        "{instant:?} vs {blended:?}"
    );
}

/// Eq. 15's force term on a compliant arm: fed the desired contact torques, the feedforward
/// pre-deflects the joints and the force follows its profile; without them eq. 6 keeps a
/// steady offset (it assumes the robot reaches x_d), which PD's integration removes only slowly.
#[test]
fn contact_torques_remove_the_deflection_offset_of_a_compliant_arm() {
    let s = run("compliant_press.toml", 10.0);
    let (pd, eq6, ff, tau) = (
        get(&s, "pd"),
        get(&s, "eq6"),
        get(&s, "ff"),
        get(&s, "ff+tau"),
    );
    for x in [pd, eq6, ff, tau] {
        assert!(x.stable, "{x:?}");
    }
    // The offset: over 1 N (1 mm ≙ 1 N) at the end without the torques.
    assert!(
        eq6.final_rms_error_m > 1e-3 && ff.final_rms_error_m > 1e-3,
        "{eq6:?} {ff:?}"
    );
    assert!(tau.rms_error_m < 0.1 * ff.rms_error_m, "{tau:?} vs {ff:?}");
    assert!(tau.rms_error_m < 0.5 * pd.rms_error_m, "{tau:?} vs {pd:?}");
}

/// Fusion of unequal sensors (a fast noisy camera, a slow accurate one with a longer delay):
/// with eq. 19's linear prediction the fused estimate beats the better single sensor; with hold,
/// inverse-variance weights favour the accurate but staler camera and the fusion loses to the
/// fresh one (the weights know the noise, not the age: asserted as measured), unless the weights
/// let each estimate age.
#[test]
fn fusion_of_unequal_sensors_needs_prediction() {
    let s = run("fusion_unequal.toml", 15.0);
    for x in &s {
        assert!(x.stable, "{x:?}");
    }
    let rms = |law: &str| get(&s, law).rms_error_m;
    let best_linear = rms("camera-0-linear").min(rms("camera-1-linear"));
    assert!(rms("fused-linear") < 0.97 * best_linear, "{s:?}");
    let best_hold = rms("camera-0-hold").min(rms("camera-1-hold"));
    assert!(rms("fused-hold") > best_hold, "{s:?}");
    // Weights that let the estimates age remove most of that loss.
    assert!(rms("fused-hold-aging") < rms("fused-hold"), "{s:?}");
    assert!(rms("fused-hold-aging") < 1.02 * best_hold, "{s:?}");
}

#[test]
fn fig6_comes_out_on_a_near_pure_delay_plant() {
    // The same ≈ 80 ms as 6 dead cycles + 8 ms: eq. 16 with k_Δ = 7, eq. 19 and the
    // feedforward is "only slightly affected" (as good as the observer), and κ = 2 is bounded.
    let s = run("fig6_pure_delay.toml", 20.0);
    let e16 = get(&s, "eq19+ff,eq16,smooth");
    let obs = get(&s, "eq19+ff,observer");
    assert!(e16.stable && obs.stable, "{e16:?} {obs:?}");
    assert!(e16.rms_error_m < 1.2 * obs.rms_error_m, "{e16:?} {obs:?}");
    assert!(get(&s, "eq6,kappa=2,smooth").stable);
    // x_d(k) as the stand-in stays unstable on either plant.
    assert!(!get(&s, "eq19+ff,x_d,smooth").stable);
}

#[test]
fn pd_applied_every_cycle_with_the_paper_gains_diverges_once_per_sample_it_does_not() {
    let (mut s, path) = load("fig5_cable.toml");
    s.duration_s = 12.0;
    s.law.retain(|l| l.display_name() == "pd");
    let mut per_cycle = s.law[0].clone().named("pd-per-cycle");
    let LawSpec::Pd(p) = &mut per_cycle else {
        panic!("the PD law")
    };
    p.pd_per_cycle = true;
    s.law.push(per_cycle);
    let b = s.build(&path).unwrap();
    let r: Vec<Summary> = s
        .law
        .iter()
        .map(|spec| {
            let mut law = spec.build(&s, &b.sim, b.reference, &path, "law").unwrap();
            b.sim.run(law.as_mut()).summary
        })
        .collect();
    assert!(r[0].stable, "{:?}", r[0]);
    assert!(!r[1].stable && r[1].fault.is_some(), "{:?}", r[1]);
}

#[test]
fn smoothed_force_steps_do_not_overshoot() {
    // s_d steps 25 → 5 → 18 N. The smoothing now runs over the whole horizon of s_d, so the
    // feedforward's future targets agree with the current one: the force stays within the
    // steps' range to 0.5 N (before: 64 N after the 25 → 5 step, and lift-off to 0 N).
    let (mut s, path) = load("force_steps.toml");
    s.duration_s = 8.0;
    let b = s.build(&path).unwrap();
    let spec = s
        .law
        .iter()
        .find(|l| l.display_name() == "stepped+ff,smooth")
        .unwrap();
    let mut law = spec.build(&s, &b.sim, b.reference, &path, "law").unwrap();
    let r = b.sim.run(law.as_mut());
    let force = |a: f64, z: f64| -> (f64, f64) {
        r.rows
            .iter()
            .filter(|x| x.t_ns as f64 * 1e-9 >= a && (x.t_ns as f64 * 1e-9) < z)
            .map(|x| -x.true_value)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    let (lo, hi) = force(3.0, 5.0); // 25 → 5 N
    assert!(lo > 4.5 && hi < 25.5, "{lo} {hi}");
    let (lo, hi) = force(5.0, 8.0); // 5 → 18 N
    assert!(lo > 4.5 && hi < 18.5, "{lo} {hi}");
}

#[test]
fn impedance_on_a_compliant_arm_settles_where_eq_21_says() {
    // The force term is fed the torques of the force each target implies: eq. 21 holds to
    // 0.02 N for E_d ≤ 2000 N/m (before: −0.87 and −3.97 N), and to 10 µm of position at
    // 10⁶ N/m (before: 3.7 mm); without torques the deflection stays (7.1 N).
    let (sc, path) = load("compliant_impedance.toml");
    let b = sc.build(&path).unwrap();
    let (z_r, f_d) = (0.49, -20.0);
    for (name, e_d, ok) in [
        ("force+tau", 0.0, 0.02),
        ("impedance-1000+tau", 1000.0, 0.02),
        ("impedance-2000+tau", 2000.0, 0.02),
        ("impedance-1e6+tau", 1e6, 10.0),
        ("impedance-2000,no-tau", 2000.0, -1.0),
    ] {
        let spec = sc.law.iter().find(|l| l.display_name() == name).unwrap();
        let mut law = spec.build(&sc, &b.sim, b.reference, &path, "law").unwrap();
        let r = b.sim.run(law.as_mut());
        assert!(r.summary.stable, "{name}: {:?}", r.summary);
        let tail = &r.rows[r.rows.len() - 200..];
        let z = tail.iter().map(|x| x.x_actual.z).sum::<f64>() / tail.len() as f64;
        let f = tail.iter().map(|x| x.true_value).sum::<f64>() / tail.len() as f64;
        let residual = e_d * (z - z_r) + (f - f_d);
        if ok < 0.0 {
            assert!(residual.abs() > 1.0, "{name}: {residual} N");
        } else if e_d > 1e5 {
            assert!((residual / e_d).abs() < ok * 1e-6, "{name}: {residual} N");
        } else {
            assert!(residual.abs() < ok, "{name}: {residual} N (z {z}, f {f})");
        }
    }
}

#[test]
fn a_force_sensor_fused_with_a_camera_counts_only_in_contact() {
    // Clear of the wall the force sensor carries no information: the fused law equals the
    // camera alone (before: 2.05 mm against 1.16, the force channel's zero readings pulling
    // the estimate). Pressing 10 mm into the wall, with the force sensor's own target in N,
    // fusion helps.
    let (mut s, path) = load("fusion_camera_force.toml");
    s.duration_s = 12.0;
    let rms = |s: &Scenario| -> (f64, f64) {
        let b = s.build(&path).unwrap();
        let r: Vec<f64> = ["camera", "camera+force"]
            .iter()
            .map(|n| {
                let spec = s.law.iter().find(|l| l.display_name() == *n).unwrap();
                let mut law = spec.build(s, &b.sim, b.reference, &path, "law").unwrap();
                let r = b.sim.run(law.as_mut()).summary;
                assert!(r.stable, "{n}: {r:?}");
                r.rms_error_m
            })
            .collect();
        (r[0], r[1])
    };
    let (camera, fused) = rms(&s);
    assert!(
        (fused - camera).abs() < 0.02 * camera,
        "clear: {fused} vs {camera}"
    );
    s.task.desired[0] = -0.01;
    let (camera, fused) = rms(&s);
    assert!(fused < 0.95 * camera, "pressing: {fused} vs {camera}");
    // Across kinds the force sensor needs its own target; every fused sensor a noise.
    let mut t = s.clone();
    t.law[1].desired_mut().unwrap().fuse_desired.clear();
    let b = t.build(&path).unwrap();
    let e = match t.law[1].build(&t, &b.sim, b.reference, &path, "law[1]") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("fuse_desired") && e.contains("units"), "{e}");
    let mut t = s.clone();
    t.sensor[1].noise_std = 0.0;
    let b = t.build(&path).unwrap();
    let e = match t.law[1].build(&t, &b.sim, b.reference, &path, "law[1]") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("noise_std = 0"), "{e}");
}

#[test]
fn a_supervised_motion_model_notices_when_it_is_wrong() {
    // Steady motion: as good as the exact model (within 2×). A drifting period: never worse
    // than linear extrapolation by more than 10 %, and with the period estimated far better.
    // Speed steps, a stop and a restart: never worse than linear by more than 10 % (the
    // residual monitor hands over within three observations of a change).
    for (file, duration_s) in [
        ("moving_oscillation.toml", 12.0),
        ("moving_conveyor.toml", 8.0),
        ("moving_parabola.toml", 4.0),
    ] {
        let s = run(file, duration_s);
        let (model, sup) = (get(&s, "model+ff"), get(&s, "model+ff,supervised"));
        assert!(
            sup.stable && sup.rms_error_m < 2.0 * model.rms_error_m,
            "{file}: {sup:?} vs {model:?}"
        );
    }
    let s = run("moving_oscillation_drift.toml", 10.0);
    let linear = get(&s, "linear+ff");
    for law in ["model+ff,supervised", "model+ff,period,supervised"] {
        let sup = get(&s, law);
        assert!(
            sup.rms_error_m < 1.1 * linear.rms_error_m,
            "{sup:?} vs {linear:?}"
        );
    }
    assert!(get(&s, "model+ff,period,supervised").rms_error_m < 0.3 * linear.rms_error_m);
    assert!(get(&s, "model+ff").rms_error_m > 5.0 * linear.rms_error_m);
    let s = run("moving_conveyor_steps.toml", 20.0);
    let (linear, model, sup) = (
        get(&s, "linear+ff"),
        get(&s, "model+ff"),
        get(&s, "model+ff,supervised"),
    );
    assert!(
        sup.rms_error_m < 0.1 * model.rms_error_m,
        "{sup:?} vs {model:?}"
    );
    assert!(
        sup.rms_error_m < 1.1 * linear.rms_error_m,
        "{sup:?} vs {linear:?}"
    );
}

/// Issue 31, item 6: a motion model given without `supervise` is the supervised one (and an
/// oscillation model estimates its period): the default is the model that holds when the
/// motion is not what was declared. On the drifting oscillation it is far better than the
/// exact model and than linear extrapolation; on the conveyor's speed steps it is not worse
/// than linear by more than 10 %; on steady motion within 2× of the exact model.
#[test]
fn a_motion_model_is_supervised_by_default() {
    let defaulted = |file: &str, exact: &str| {
        let (mut s, path) = load(file);
        let spec = s
            .law
            .iter()
            .find(|l| l.display_name() == exact)
            .unwrap()
            .clone();
        let mut d = spec.named("default");
        let p = &mut d.desired_mut().unwrap().predictor;
        let m = match p {
            PredictorSpec::Conveyor(m) => m,
            PredictorSpec::Parabola(x) => &mut x.motion,
            PredictorSpec::Oscillation(o) => {
                o.estimate_period = None;
                &mut o.motion
            }
            _ => panic!("{file}: {exact} is no motion model"),
        };
        assert_eq!(
            m.supervise,
            Some(false),
            "{file}: {exact} is the exact model"
        );
        // Supervised by default: the supervised model's forgetting is the data's.
        *m = MotionSpec::default();
        assert!(p.supervised_motion());
        s.law.push(d);
        run_laws(&s, &path)
    };
    let s = defaulted("moving_oscillation_drift.toml", "model+ff");
    let (linear, exact, d) = (
        get(&s, "linear+ff"),
        get(&s, "model+ff"),
        get(&s, "default"),
    );
    assert!(
        d.stable && d.rms_error_m < 0.3 * linear.rms_error_m,
        "{d:?} vs {linear:?}"
    );
    assert!(
        d.rms_error_m < 0.05 * exact.rms_error_m,
        "{d:?} vs {exact:?}"
    );
    let s = defaulted("moving_conveyor_steps.toml", "model+ff");
    let (linear, d) = (get(&s, "linear+ff"), get(&s, "default"));
    assert!(
        d.stable && d.rms_error_m < 1.1 * linear.rms_error_m,
        "{d:?} vs {linear:?}"
    );
    for file in [
        "moving_oscillation.toml",
        "moving_conveyor.toml",
        "moving_parabola.toml",
    ] {
        let s = defaulted(file, "model+ff");
        let (exact, d) = (get(&s, "model+ff"), get(&s, "default"));
        assert!(
            d.stable && d.rms_error_m < 2.0 * exact.rms_error_m,
            "{file}: {d:?} vs {exact:?}"
        );
    }
}

/// Runs the laws `laws` (name, spec) on `scenario` changed by `change`.
fn run_variant(
    file: &str,
    change: impl Fn(&mut Scenario),
    laws: &[(&str, LawSpec)],
) -> Vec<Summary> {
    let (mut s, path) = load(file);
    change(&mut s);
    s.law = laws
        .iter()
        .map(|(name, spec)| spec.clone().named(name))
        .collect();
    run_laws(&s, &path)
}

/// Issue 18's goals on motion none of the experiments has: oscillations whose period is off
/// by −10…+10 % or drifts either way, and conveyors that slow down, reverse, stop and go.
#[test]
fn supervised_motion_models_hold_on_families_of_changing_motion() {
    let linear = with_ff(PredictorSpec::of(PredictorKind::Linear));
    let osc = |period_s: f64, estimate_period: bool, supervise: bool| {
        with_ff(PredictorSpec::Oscillation(OscillationSpec {
            period_s,
            estimate_period: Some(estimate_period),
            motion: MotionSpec {
                supervise: Some(supervise),
                ..MotionSpec::default()
            },
        }))
    };
    // (true period, drift s/s): the model declares 2.0 s.
    for (period, drift) in [
        (1.8, 0.0),
        (2.04, 0.0),
        (2.2, 0.0),
        (2.5, -0.05),
        (2.0, 0.05),
    ] {
        let s = run_variant(
            "moving_oscillation_drift.toml",
            |s| {
                s.duration_s = 9.0;
                s.environment.period_s = period;
                s.environment.period_drift_s_per_s = drift;
            },
            &[
                ("linear", linear.clone()),
                ("fixed", osc(2.0, false, false)),
                ("estimated", osc(2.0, true, true)),
            ],
        );
        let (lin, fixed, est) = (get(&s, "linear"), get(&s, "fixed"), get(&s, "estimated"));
        println!(
            "oscillation T = {period} s, drift {drift} s/s: linear {:.3}, fixed 2.0 s {:.3}, \
             estimated+supervised {:.3} mm",
            lin.rms_error_m * 1e3,
            fixed.rms_error_m * 1e3,
            est.rms_error_m * 1e3
        );
        assert!(
            est.stable && est.rms_error_m < 0.3 * lin.rms_error_m,
            "T = {period} s, drift {drift}: {est:?} vs {lin:?}"
        );
        assert!(
            est.rms_error_m < 0.2 * fixed.rms_error_m,
            "{est:?} vs {fixed:?}"
        );
    }
    // The exact period, with 0.2 and 2 mm of noise: estimating it costs less than 2×.
    for noise in [0.0002, 0.002] {
        let s = run_variant(
            "moving_oscillation_drift.toml",
            |s| {
                s.duration_s = 9.0;
                s.environment.period_drift_s_per_s = 0.0;
                s.sensor[0].noise_std = noise;
            },
            &[
                ("exact", osc(2.0, false, false)),
                ("estimated", osc(2.0, true, true)),
            ],
        );
        let (exact, est) = (get(&s, "exact"), get(&s, "estimated"));
        println!(
            "oscillation T = 2.0 s, noise {noise} m: exact {:.3}, estimated+supervised {:.3} mm",
            exact.rms_error_m * 1e3,
            est.rms_error_m * 1e3
        );
        assert!(
            est.rms_error_m < 2.0 * exact.rms_error_m,
            "{est:?} vs {exact:?}"
        );
    }
    // The wrong model altogether: an oscillation (period estimated) on a conveyor's speed
    // steps. The estimate may not wander off to mimic a ramp by a slow sine (it stays within
    // MotionModel::PERIOD_RANGE of the declared period): the supervision stays with linear.
    let s = run_variant(
        "moving_conveyor_steps.toml",
        |_| {},
        &[
            ("linear", linear.clone()),
            ("oscillation", osc(2.0, true, true)),
        ],
    );
    let (lin, wrong) = (get(&s, "linear"), get(&s, "oscillation"));
    println!(
        "conveyor speed steps, oscillation model estimated + supervised: linear {:.3}, model {:.3} mm",
        lin.rms_error_m * 1e3,
        wrong.rms_error_m * 1e3
    );
    assert!(
        wrong.rms_error_m < 1.1 * lin.rms_error_m,
        "{wrong:?} vs {lin:?}"
    );
    let conveyor = with_ff(PredictorSpec::Conveyor(MotionSpec {
        supervise: Some(true),
        ..MotionSpec::default()
    }));
    let v = |x: f64| [x, 0.0, 0.0];
    for (start, changes) in [
        (-0.03, vec![(7.0, v(-0.012)), (12.0, v(-0.025))]),
        (
            -0.02,
            vec![(6.0, v(0.02)), (10.5, v(-0.02)), (15.3, v(0.0))],
        ),
        (
            -0.015,
            vec![
                (5.0, v(0.0)),
                (6.0, v(-0.015)),
                (9.0, v(0.0)),
                (9.5, v(-0.015)),
            ],
        ),
    ] {
        let s = run_variant(
            "moving_conveyor_steps.toml",
            |s| {
                s.environment.velocity_m_s = v(start);
                s.environment.speed_changes = changes.clone();
            },
            &[("linear", linear.clone()), ("supervised", conveyor.clone())],
        );
        let (lin, sup) = (get(&s, "linear"), get(&s, "supervised"));
        println!(
            "conveyor {start} m/s then {changes:?}: linear {:.3}, supervised {:.3} mm",
            lin.rms_error_m * 1e3,
            sup.rms_error_m * 1e3
        );
        assert!(
            sup.stable && sup.rms_error_m < 1.1 * lin.rms_error_m,
            "{changes:?}: {sup:?} vs {lin:?}"
        );
    }
}

/// Sect. IV-C on the Fig. 5 cell: rows 10–40 mm ahead of and behind the camera centre beat the
/// best causal law without look-ahead and come within 1.3 × of the oracle, and rows on one side
/// only still beat the causal law through the reversals of the back-and-forth path (behind the
/// tool, the adaptive predictor takes over instead of holding the last row).
#[test]
fn look_ahead_rows_help_in_both_directions_of_travel() {
    let s = run("lookahead.toml", 14.0);
    for x in &s {
        assert!(x.stable, "{x:?}");
    }
    let (eq19, adaptive) = (get(&s, "eq19+ff"), get(&s, "adaptive+ff"));
    let (both, ahead) = (get(&s, "look-ahead+ff"), get(&s, "ahead-only+ff"));
    let best = eq19.rms_error_m.min(adaptive.rms_error_m);
    assert!(both.rms_error_m < 0.7 * best, "{both:?} vs {best:e}");
    assert!(ahead.rms_error_m < best, "{ahead:?} vs {best:e}");
    // The oracle is no floor for pooled rows: it shifts the true path by the newest field's
    // noise, the rows average theirs out. Since the feedforward's horizon is chosen for noise
    // (issue 27) the look-ahead law is within 1.3 × of it (issue 31's goal; before: 1.9 ×).
    let oracle = get(&s, "eq20+ff");
    assert!(
        both.rms_error_m < 1.3 * oracle.rms_error_m,
        "{both:?} vs {oracle:?}"
    );
}

/// A contact phase inside one run: the wall stands over path angles 0…30° only. Where it
/// stands, fusing the force sensor beats the camera alone; where it does not, the force sensor
/// is no observation and the fused law equals the camera alone.
#[test]
fn fusion_across_kinds_follows_a_contact_phase_within_one_run() {
    let (mut s, path) = load("fusion_contact_phase.toml");
    s.duration_s = 14.0;
    let b = s.build(&path).unwrap();
    let phases: Vec<(f64, f64)> = ["camera", "camera+force"]
        .iter()
        .map(|n| {
            let spec = s.law.iter().find(|l| l.display_name() == *n).unwrap();
            let mut law = spec.build(&s, &b.sim, b.reference, &path, "law").unwrap();
            let r = b.sim.run(law.as_mut());
            assert!(r.summary.stable, "{n}: {:?}", r.summary);
            let (mut contact, mut free) = (Vec::new(), Vec::new());
            for row in r.rows.iter().filter(|r| r.t_ns >= 2_000_000_000) {
                let phi = row.x_actual.y.atan2(row.x_actual.x);
                if phi >= 0.0 { &mut contact } else { &mut free }.push(row.error_m);
            }
            let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
            assert!(contact.len() > 200 && free.len() > 200);
            (rms(&contact), rms(&free))
        })
        .collect();
    let ((camera_c, camera_f), (fused_c, fused_f)) = (phases[0], phases[1]);
    assert!(
        fused_c < 0.95 * camera_c,
        "in contact: {fused_c:e} vs {camera_c:e}"
    );
    assert!(
        (fused_f - camera_f).abs() < 0.03 * camera_f,
        "free: {fused_f:e} vs {camera_f:e}"
    );
}

/// The Fig. 5 cell on one of the shipped ABB, FANUC and UR models (assumed loop dynamics):
/// every law but the KR 6/2's tuned PD is stable, and the recommended law beats the paper's PD
/// by more than 2×. One test per arm, so that the harness runs them side by side.
fn fig5_cell_runs_on(file: &str) {
    let s = run(file, 12.0);
    for x in s.iter().filter(|x| x.law != "pd-best") {
        assert!(x.stable, "{file}: {x:?}");
    }
    let (pd, adaptive) = (get(&s, "pd"), get(&s, "adaptive+ff"));
    assert!(
        adaptive.rms_error_m < 0.5 * pd.rms_error_m,
        "{file}: {adaptive:?} vs {pd:?}"
    );
    assert!(get(&s, "eq20+ff").rms_error_m < adaptive.rms_error_m);
}

#[test]
fn the_fig5_cell_runs_on_the_irb120() {
    fig5_cell_runs_on("fig5_cable_irb120.toml");
}

#[test]
fn the_fig5_cell_runs_on_the_ur5e() {
    fig5_cell_runs_on("fig5_cable_ur5e.toml");
}

#[test]
fn the_fig5_cell_runs_on_the_irb2400() {
    fig5_cell_runs_on("fig5_cable_irb2400.toml");
}

#[test]
fn the_fig5_cell_runs_on_the_m10ia() {
    fig5_cell_runs_on("fig5_cable_m10ia.toml");
}

#[test]
fn the_fig5_cell_runs_on_the_ur10e() {
    fig5_cell_runs_on("fig5_cable_ur10e.toml");
}
