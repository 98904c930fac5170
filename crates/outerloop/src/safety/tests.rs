//! Unit tests of `safety`.

use super::*;
use crate::kinematics::models::kr6_2;

const DT: f64 = 0.004;

fn limits() -> SafetyLimits {
    SafetyLimits {
        max_step: [0.01; DOF],
        max_total: [0.2; DOF],
        max_speed: [1.0; DOF],
        max_accel: [10.0; DOF],
        workspace_min: [-2.0, -2.0, 0.2],
        workspace_max: [2.0, 2.0, 2.0],
    }
}

const Q0: Joints = [0.0, -1.4, 1.5, 0.0, 0.8, 0.0];

/// Distance of `q` from the joint-space line through `a` and `b`, rad.
fn off_line(q: &Joints, a: &Joints, b: &Joints) -> f64 {
    let d: Joints = std::array::from_fn(|j| b[j] - a[j]);
    let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
    let r: Joints = std::array::from_fn(|j| q[j] - a[j]);
    let s = r.iter().zip(&d).map(|(x, y)| x * y).sum::<f64>() / n;
    r.iter()
        .zip(&d)
        .map(|(x, y)| (x - s * y / n).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Issue 27: the limiter shapes synchronously. A jump of the request to a pose the joints
/// reach at different paces (the sensor's update of a PD law) is followed on the straight
/// joint-space line — the tool keeps its path and orientation — within the step, speed and
/// acceleration limits, and arrives. Joint by joint (the old shaping, the same trackers)
/// the path leaves the line by degrees and tilts the tool.
#[test]
fn a_limited_jump_is_shaped_on_the_straight_joint_line() {
    let robot = kr6_2();
    let l = SafetyLimits {
        max_speed: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
        max_accel: [5.0, 5.0, 5.0, 10.0, 10.0, 10.0],
        ..limits()
    };
    let deg = 1f64.to_radians();
    let goal: Joints = std::array::from_fn(|j| Q0[j] + [6.0, -2.0, 4.0, 0.5, 8.0, -1.0][j] * deg);
    let mut m = SafetyMonitor::new(robot.clone(), l, &Q0).unwrap();
    let mut per_joint = Q0.map(Tracker::at);
    let (mut prev_q, mut prev_v) = (Q0, [0.0; DOF]);
    let (mut worst_sync, mut worst_joint) = (0.0f64, 0.0f64);
    let (mut tilt_sync, mut tilt_joint) = (0.0f64, 0.0f64);
    let tilt = |q: &Joints| {
        // The tool axis against the axis on the line's nearest point.
        let d: Joints = std::array::from_fn(|j| goal[j] - Q0[j]);
        let n2 = d.iter().map(|x| x * x).sum::<f64>();
        let s = (0..DOF).map(|j| (q[j] - Q0[j]) * d[j]).sum::<f64>() / n2;
        let on: Joints = std::array::from_fn(|j| Q0[j] + s * d[j]);
        let (za, zb) = (
            robot.forward(q).rotation * nalgebra::Vector3::z(),
            robot.forward(&on).rotation * nalgebra::Vector3::z(),
        );
        za.angle(&zb)
    };
    let mut arrived = None;
    for k in 0..400 {
        let (q, verdict) = m.step(&goal, DT);
        assert!(!matches!(verdict, Verdict::Stopping(_)), "{verdict:?}");
        for j in 0..DOF {
            let v = (q[j] - prev_q[j]) / DT;
            assert!(
                (q[j] - prev_q[j]).abs() <= l.max_step[j] + 1e-12,
                "step A{}",
                j + 1
            );
            assert!(v.abs() <= l.max_speed[j] + 1e-9, "speed A{}", j + 1);
            assert!(
                (v - prev_v[j]).abs() <= l.max_accel[j] * DT + 1e-9,
                "accel A{}",
                j + 1
            );
            prev_v[j] = v;
        }
        prev_q = q;
        if arrived.is_none() {
            worst_sync = worst_sync.max(off_line(&q, &Q0, &goal));
            tilt_sync = tilt_sync.max(tilt(&q));
        }
        for j in 0..DOF {
            let v_max = l.max_speed[j].min(l.max_step[j] / DT);
            per_joint[j].step(goal[j], v_max, l.max_accel[j], DT);
        }
        let qj = per_joint.map(|t| t.x);
        worst_joint = worst_joint.max(off_line(&qj, &Q0, &goal));
        tilt_joint = tilt_joint.max(tilt(&qj));
        if arrived.is_none() && q == goal {
            arrived = Some(k);
        }
    }
    // On the way: on the line to rounding. It arrives with a speed the request's last step
    // allowed and settles around the goal within 0.12 mrad (the pass-through of reachable
    // requests checks one step's acceleration, not the stop after it, joint by joint too).
    assert!(arrived.is_some(), "never arrived: {prev_q:?}");
    assert!(worst_sync < 1e-9, "off the line by {worst_sync} rad");
    // (1.5e-8: the floor of an angle from a dot product.)
    assert!(tilt_sync < 1e-7, "tilted by {tilt_sync} rad");
    assert!(
        off_line(&prev_q, &goal, &Q0) < 1e-9
            && (0..DOF).all(|j| (prev_q[j] - goal[j]).abs() < 1e-9),
        "{prev_q:?}"
    );
    assert!(worst_joint > 0.02, "joint by joint: {worst_joint} rad");
    assert!(
        tilt_joint > 0.005,
        "joint by joint: tilted by {tilt_joint} rad"
    );
}

#[test]
fn small_smooth_requests_pass_unchanged() {
    let mut m = SafetyMonitor::new(kr6_2(), limits(), &Q0).unwrap();
    for k in 0..500 {
        let t = k as f64 * DT;
        let mut q = Q0;
        q[0] += 0.05 * (1.0 - (t).cos());
        let (out, v) = m.step(&q, DT);
        assert_eq!(v, Verdict::Passed, "cycle {k}");
        assert!((out[0] - q[0]).abs() < 1e-12);
    }
}

#[test]
fn steps_are_capped_and_shaped_within_speed_and_acceleration() {
    let mut m = SafetyMonitor::new(kr6_2(), limits(), &Q0).unwrap();
    let mut q = Q0;
    q[1] += 0.15;
    let (mut prev, mut v_prev) = (Q0, [0.0; DOF]);
    let mut limited = 0;
    for _ in 0..200 {
        let (out, v) = m.step(&q, DT);
        if matches!(v, Verdict::Limited(_)) {
            limited += 1;
        }
        for j in 0..DOF {
            let vel = (out[j] - prev[j]) / DT;
            assert!(vel.abs() <= 1.0 + 1e-9, "speed {vel}");
            assert!(((vel - v_prev[j]) / DT).abs() <= 10.0 + 1e-6, "accel");
            v_prev[j] = vel;
        }
        prev = out;
    }
    assert!(limited > 0);
    assert!((m.output()[1] - q[1]).abs() < 1e-9, "reaches the request");
}

#[test]
fn hard_violations_stop_smoothly_and_name_the_cause() {
    type Expect = fn(&Cause) -> bool;
    let cases: [(Joints, Expect); 4] = [
        ([f64::NAN, -1.4, 1.5, 0.0, 0.8, 0.0], |c| {
            matches!(c, Cause::NonFinite { joint: 1 })
        }),
        ([0.0, -1.4, 1.5, 0.0, 0.8, 0.3], |c| {
            matches!(c, Cause::TotalCorrection { joint: 6, .. })
        }),
        ([0.0, -1.4, 1.5, 0.0, 2.5, 0.0], |c| {
            matches!(
                c,
                Cause::JointLimit { joint: 5, .. } | Cause::TotalCorrection { .. }
            )
        }),
        ([0.0, -1.4, 1.5, 0.0, 0.8, 0.0], |_| true),
    ];
    for (i, (bad, expect)) in cases.iter().enumerate() {
        let mut m = SafetyMonitor::new(kr6_2(), limits(), &Q0).unwrap();
        // Get moving first.
        let mut q = Q0;
        for k in 0..50 {
            q[0] = Q0[0] + 0.002 * k as f64;
            m.step(&q, DT);
        }
        if i == 3 {
            m.stop(Cause::External);
        }
        let (_, v) = m.step(bad, DT);
        let Verdict::Stopping(cause) = v else {
            panic!("case {i}: {v:?}");
        };
        assert!(expect(&cause), "case {i}: {cause:?}");
        // Braking: A1 slows monotonically to rest without reversing, then stays.
        let mut prev = m.output()[0];
        let mut last_v = f64::INFINITY;
        for _ in 0..100 {
            let (out, v) = m.step(&q, DT);
            assert!(matches!(v, Verdict::Stopping(_)));
            let vel = (out[0] - prev) / DT;
            assert!(vel >= -1e-12 && vel <= last_v + 1e-9, "case {i}: {vel}");
            last_v = vel;
            prev = out[0];
        }
        assert!(last_v.abs() < 1e-12);
    }
}

#[test]
fn workspace_box_stops() {
    let mut l = limits();
    l.workspace_max[0] = 0.5;
    let mut m = SafetyMonitor::new(kr6_2(), l, &Q0).unwrap();
    let (_, v) = m.step(&Q0, DT);
    assert!(
        matches!(v, Verdict::Stopping(Cause::Workspace { axis: 0, .. })),
        "{v:?}"
    );
    let mut bad = limits();
    bad.max_speed[2] = 0.0;
    assert!(SafetyMonitor::new(kr6_2(), bad, &Q0).is_err());
}

#[test]
fn watchdog_predicts_then_holds() {
    let mut w = SensorWatchdog::new(25_000_000, 200_000_000).unwrap();
    assert_eq!(w.state(0), SensorState::Hold);
    w.sample(0);
    assert_eq!(w.state(20_000_000), SensorState::Fresh);
    assert_eq!(
        w.state(100_000_000),
        SensorState::Predicting {
            age_ns: 100_000_000
        }
    );
    assert_eq!(w.state(300_000_000), SensorState::Hold);
    w.sample(290_000_000);
    assert_eq!(w.state(300_000_000), SensorState::Fresh);
    assert!(SensorWatchdog::new(0, 1).is_err());
    assert!(w.watches());
}

#[test]
fn a_watchdog_that_is_off_never_holds() {
    let mut w = SensorWatchdog::off();
    assert!(!w.watches());
    for t in [0, 1, i64::MAX / 2, i64::MAX] {
        assert_eq!(w.state(t), SensorState::Fresh);
    }
    w.sample(5);
    assert_eq!(w.state(i64::MAX), SensorState::Fresh);
}
