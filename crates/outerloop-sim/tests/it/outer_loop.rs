//! The outer loop's claims, measured in the simulator: stability under known delays (eq. 12),
//! the κ limit (eqs. 13, 14) against the stability analysis, prediction (eqs. 19, 20), and the
//! κ / Δk calibration.

use nalgebra::{Unit, Vector3};
use outerloop::calibrate::calibrate_gain_and_offset;
use outerloop::control::ControlLaw;
use outerloop::geometry::Pose;
use outerloop::laws::{DesiredPoseConfig, DesiredPoseLaw, FollowReference, PdLaw, PoseSource};
use outerloop::predict::{Extrapolate, Hold, Predictor, Track};
use outerloop::reference::{Fixed, Reference};
use outerloop::sensing::{Observation, SensorModel, observations_from_log};
use outerloop::stability::{LoopLaw, PlantModel, analyse};
use outerloop_sim::env::Environment;
use outerloop_sim::laws::{LawSpec, ScenarioReference};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Simulation;
use outerloop_sim::scenario::Scenario;
use outerloop_sim::sensor::SensorConfig;

const MS: i64 = 1_000_000;

/// The paper's plant and camera, looking at a static point on the table 10 mm (along the flange
/// x axis) from where the fixed reference puts the tool.
fn static_target(duration_s: f64, delay_ms: i64) -> (Simulation, Pose) {
    let mut s = Scenario::paper_cable();
    s.duration_s = duration_s;
    let b = s.build("<test>").unwrap();
    let x0 = b.reference.pose(0);
    let mut sim = b.sim;
    let u = x0.rotation * Vector3::x();
    sim.env = Environment::Block {
        point: x0.translation.vector + u * 0.01 - Vector3::new(0.0, 0.0, 0.5),
        normal: Unit::new_normalize(Vector3::z()),
        stiffness_n_m: f64::INFINITY,
    };
    if let SensorConfig::Camera(c) = &mut sim.sensors[0] {
        c.timing.delay_ns = delay_ms * MS;
        c.timing.jitter_ns = 0;
        c.noise_std_m = 0.0;
        c.fov_half_width_m = 1.0;
    }
    (sim, x0)
}

fn model() -> SensorModel {
    SensorModel::position(0, Pose::identity(), [true, false, false])
}

fn config(sim: &Simulation, source: PoseSource) -> DesiredPoseConfig {
    DesiredPoseConfig {
        cycle_ns: sim.plant.cycle_ns,
        n_d: 0,
        source,
        history_s: 2.0,
        smoothing: None,
    }
}

fn desired_law(sim: &Simulation, x0: Pose, source: PoseSource) -> DesiredPoseLaw<Fixed> {
    let cfg = config(sim, source);
    DesiredPoseLaw::new(
        "eq6",
        sim.robot.clone(),
        Fixed(x0),
        model(),
        Vector3::zeros(),
        Box::new(Hold::default()),
        cfg,
    )
    .unwrap()
}

/// Eq. (12): with the sensing instant known, the desired-pose law is stable for any delay and
/// settles on a static target without remaining error. The PD law with the paper's gains
/// (K_p = 0.3, K_d = 0.2; one update per 20 ms camera field) loses stability between 30 ms and
/// 60 ms of delay on the simulated KR 6 / KRC1 (lag 80 ms, 12 ms cycle).
#[test]
fn known_delays_leave_the_desired_pose_law_stable_while_pd_loses_stability() {
    for delay in [0, 30, 60, 120, 240] {
        let (sim, x0) = static_target(12.0, delay);
        let mut eq6 = desired_law(&sim, x0, PoseSource::Measured);
        let r = sim.run(&mut eq6);
        let s = &r.summary;
        assert!(s.stable, "eq. 6 at {delay} ms: {s:?}");
        assert!(s.final_rms_error_m < 1e-6, "eq. 6 at {delay} ms: {s:?}");
        let mut pd = PdLaw::new(
            "pd",
            sim.robot.clone(),
            Fixed(x0),
            model(),
            Vector3::zeros(),
            [0.3; 3],
            [0.2; 3],
        );
        let p = sim.run(&mut pd).summary;
        let expect_stable = delay <= 30;
        assert_eq!(p.stable, expect_stable, "PD at {delay} ms: {p:?}");
        if expect_stable {
            assert!(p.final_rms_error_m < 1e-6, "PD at {delay} ms: {p:?}");
        }
    }
}

/// Ignoring the stamp (using x_a(k) instead of x_a at the sensing instant) is what an unknown
/// delay costs: fine at 30 ms, unstable at 240 ms.
#[test]
fn ignoring_the_stamp_loses_stability_at_long_delays() {
    for (delay, stable) in [(30, true), (240, false)] {
        let (sim, x0) = static_target(12.0, delay);
        let mut law = desired_law(&sim, x0, PoseSource::MeasuredIgnoringStamp);
        let s = sim.run(&mut law).summary;
        assert_eq!(s.stable, stable, "{delay} ms: {s:?}");
    }
}

/// An ideal inner loop (x_a(k+1) = x_c(k)) with a camera synchronous to the 12 ms cycle.
fn ideal(delay_cycles: i64, duration_s: f64) -> (Simulation, Pose) {
    let (mut sim, x0) = static_target(duration_s, delay_cycles * 12);
    sim.plant.dead_time_cycles = 0;
    sim.plant.filter_time_constant_s = 0.0;
    sim.plant.loop_time_constant_s = 0.0;
    sim.plant.max_speed = [1e6; 6];
    sim.plant.max_accel = [1e12; 6];
    if let SensorConfig::Camera(c) = &mut sim.sensors[0] {
        c.timing.schedule.period_ns = 12 * MS;
    }
    sim.metrics.divergence_m = 1.0;
    (sim, x0)
}

/// With the ideal inner loop eq. (13) gives e(k+1) = (1 − κ)·e(k) (for any delay the poles are
/// the (D+1)-th roots of 1 − κ): stable exactly for 0 < κ < 2. The stability analysis and the
/// simulation's verdict agree on every point of a κ × delay grid.
#[test]
fn kappa_delay_grid_simulation_agrees_with_the_analysis() {
    for delay in [0usize, 1, 3, 5] {
        for kappa in [0.5, 1.0, 1.5, 1.9, 2.1, 2.5] {
            let (sim, x0) = ideal(delay as i64, 8.0);
            // κ̂ scales the readings (the paper's wrong distance estimate).
            let mut m = model();
            m.kappa = kappa;
            let mut law = DesiredPoseLaw::new(
                "eq6",
                sim.robot.clone(),
                Fixed(x0),
                m,
                Vector3::zeros(),
                Box::new(Hold::default()),
                config(&sim, PoseSource::Measured),
            )
            .unwrap();
            let s = sim.run(&mut law).summary;
            let a = analyse(
                &PlantModel::ideal(0.012),
                LoopLaw::DesiredMeasured,
                delay,
                kappa,
                0.0,
            )
            .unwrap();
            assert_eq!(
                s.stable, a.stable,
                "κ {kappa}, delay {delay}: sim {s:?}, analysis {a:?}"
            );
            assert_eq!(a.stable, kappa < 2.0, "κ {kappa}, delay {delay}: {a:?}");
        }
    }
}

/// Eq. (19) fitted offline on one contour predicts a different (held-out) contour better than
/// order-zero hold: the object coordinate at the current cycle, from observations delayed by the
/// camera, compared with the true coordinate.
#[test]
fn fitted_extrapolation_predicts_a_held_out_contour_better_than_hold() {
    let run_on = |seed: u64| {
        let mut s = Scenario::paper_cable();
        s.duration_s = 60.0;
        s.metrics.probe = false;
        s.environment.contour_seed = Some(seed);
        let b = s.build("<test>").unwrap();
        let mut law = LawSpec::default()
            .build(&s, &b.sim, b.reference, "<test>", "law")
            .unwrap();
        let r = b.sim.run(law.as_mut());
        let m = outerloop_sim::laws::sensor_model(&b.sim.cell());
        observations_from_log(&b.sim.robot, &m, &r.actual_joints(), &r.samples)
    };
    let train = run_on(101);
    let test = run_on(202);
    let (lat, n_d) = (4, 10);
    let mut ex = Extrapolate::fit(&train, lat, 12 * MS, 10, n_d, 1e-6).unwrap();
    let mut hold = Hold::default();
    let mut truth = Track::new(test.len());
    for &(t, o) in &test {
        truth.insert(t, o);
    }
    let (mut e_ex, mut e_hold, mut n) = (0.0, 0.0, 0usize);
    let mut next = 0;
    let mut a = vec![[0.0; 3]; n_d + 1];
    let mut b = vec![[0.0; 3]; n_d + 1];
    let end = test.last().unwrap().0 - 200 * MS;
    let mut t = 2_000 * MS;
    while t < end {
        // Each observation becomes available 26 ms after its instant (24 ms + waiting).
        while next < test.len() && test[next].0 + 26 * MS <= t {
            let o = Observation::at(test[next].0, test[next].1);
            ex.observe(&o);
            hold.observe(&o);
            next += 1;
        }
        assert!(ex.predict(t, 12 * MS, &mut a) && hold.predict(t, 12 * MS, &mut b));
        for i in 0..=n_d {
            let tr = truth.at(t + i as i64 * 12 * MS).unwrap()[0];
            e_ex += (a[i][0] - tr).powi(2);
            e_hold += (b[i][0] - tr).powi(2);
            n += 1;
        }
        t += 12 * MS;
    }
    let (r_ex, r_hold) = ((e_ex / n as f64).sqrt(), (e_hold / n as f64).sqrt());
    eprintln!(
        "held-out prediction RMS over horizons 0..=10: eq. 19 {r_ex:.3e} m, hold {r_hold:.3e} m"
    );
    assert!(r_ex < 0.5 * r_hold, "eq. 19 {r_ex:e} vs hold {r_hold:e}");
}

/// Eq. (20) with the true path on an ideal robot (no lag; the feedforward, identified on this
/// plant, commands one cycle ahead) leaves only the camera noise: with 0.2 mm noise the error
/// stays within 1.5× the noise, and without noise it vanishes (< 1 % of what hold leaves).
#[test]
fn reference_path_with_the_true_contour_leaves_noise_level_error() {
    use outerloop_sim::laws::PredictorKind;
    let run = |noise: f64, predictor: PredictorKind| {
        let mut s = Scenario::paper_cable();
        s.duration_s = 20.0;
        s.metrics.probe = false;
        s.plant.dead_time_cycles = 0;
        s.plant.filter_time_constant_ms = 0.0;
        s.plant.loop_time_constant_ms = 0.0;
        s.plant.speed_scale = 100.0;
        s.plant.accel_time_s = 0.001;
        s.sensor[0].noise_std = noise;
        let b = s.build("<test>").unwrap();
        let spec = LawSpec::Desired(outerloop_sim::laws::DesiredSpec {
            predictor: outerloop_sim::laws::PredictorSpec::of(predictor),
            feedforward: outerloop_sim::laws::FeedforwardSpec::Identify(
                outerloop_sim::laws::IdentifySpec {
                    identify_duration_s: 20.0,
                    identify_max_n_d: 4,
                },
            ),
            ..Default::default()
        });
        let mut law = spec
            .build(&s, &b.sim, b.reference, "<test>", "law")
            .unwrap();
        b.sim.run(law.as_mut()).summary
    };
    let noisy = run(2e-4, PredictorKind::ReferencePath);
    assert!(noisy.rms_error_m < 1.5 * 2e-4, "{noisy:?}");
    let (oracle, hold) = (
        run(0.0, PredictorKind::ReferencePath),
        run(0.0, PredictorKind::Hold),
    );
    assert!(
        oracle.rms_error_m < 0.01 * hold.rms_error_m,
        "{oracle:?} vs {hold:?}"
    );
}

/// A reference oscillating ±20 mm along the flange x axis at 0.5 Hz around a fixed pose.
#[derive(Clone, Copy)]
struct Wobble(Pose);

impl Reference for Wobble {
    fn pose(&self, t_ns: i64) -> Pose {
        let mut x = self.0;
        let u = x.rotation * Vector3::x();
        x.translation.vector += u * 0.02 * (std::f64::consts::PI * t_ns as f64 * 1e-9).sin();
        x
    }
}

/// κ and Δt recovered from a run over a static object: camera gain 1.25 (so κ̂ = 0.8) and
/// capture stamps reported 8 ms late (so Δt̂ = −8 ms).
#[test]
fn calibration_recovers_gain_and_time_offset() {
    let (mut sim, x0) = static_target(20.0, 24);
    if let SensorConfig::Camera(c) = &mut sim.sensors[0] {
        c.scale = 1.25;
        c.timing.stamp_error_ns = 8 * MS;
        c.noise_std_m = 5e-5;
    }
    sim.metrics.probe = false;
    let mut law = FollowReference::new(sim.robot.clone(), Wobble(x0));
    let r = sim.run(&mut law);
    let cal = calibrate_gain_and_offset(
        &sim.robot,
        &model(),
        &r.actual_joints(),
        &r.samples,
        50 * MS,
    )
    .unwrap();
    assert!((cal.kappa - 0.8).abs() < 0.01, "{cal:?}");
    assert!((cal.time_offset_ns + 8 * MS).abs() < MS, "{cal:?}");
    assert!(cal.residual_m < 2e-4, "{cal:?}");
}

/// The Sect. IV-D smoothing removes the start-up step: no saturated cycle, same tracking after.
#[test]
fn smoothing_removes_the_start_up_saturation() {
    let mut s = Scenario::paper_cable();
    s.duration_s = 10.0;
    s.metrics.probe = false;
    let b = s.build("<test>").unwrap();
    let run = |smoothing: bool| {
        let spec = LawSpec::Desired(outerloop_sim::laws::DesiredSpec {
            smoothing: smoothing.then(outerloop_sim::laws::SmoothingSpec::default),
            ..Default::default()
        });
        let mut law = spec
            .build(&s, &b.sim, b.reference, "<test>", "law")
            .unwrap();
        b.sim.run(law.as_mut()).summary
    };
    let (raw, smooth) = (run(false), run(true));
    assert!(raw.saturated_cycles > 0, "{raw:?}");
    assert_eq!(smooth.saturated_cycles, 0, "{smooth:?}");
    assert!((smooth.rms_error_m - raw.rms_error_m).abs() < 0.1 * raw.rms_error_m);
}

#[test]
fn scenario_reference_is_usable_by_every_law() {
    let s = Scenario::paper_cable();
    let b = s.build("<test>").unwrap();
    assert!(matches!(b.reference, ScenarioReference::Arc(_)));
    let mut f = FollowReference::new(b.sim.robot.clone(), b.reference);
    assert!(f.reset(&b.sim.q0, 0).is_ok());
}
