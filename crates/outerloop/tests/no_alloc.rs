//! The real-time paths allocate nothing after construction: a counting global allocator
//! (counting per thread, so parallel tests do not disturb each other) proves it.

use outerloop::kinematics::DlsOptions;
use outerloop::kinematics::models::{kr6_2, kr6_r900_sixx};

mod common;

use common::alloc::allocations;

#[test]
fn counter_sees_an_allocation() {
    let (n, v) = allocations(|| vec![1u8; 16]);
    assert!(n >= 1 && v.len() == 16);
}

#[test]
fn kinematics_allocate_nothing() {
    for robot in [kr6_2(), kr6_r900_sixx()] {
        let q = [0.3, -1.1, 1.2, 0.4, 0.9, -0.5];
        let (n, ()) = allocations(|| {
            for _ in 0..100 {
                let pose = robot.forward(&q);
                let (_, jac) = robot.jacobian(&q);
                assert!(jac[(0, 0)].is_finite());
                let all = robot.ik_all(&pose).unwrap();
                assert!(!all.is_empty());
                let near = robot.ik_nearest(&pose, &q).unwrap();
                assert!(near.iter().all(|v| v.is_finite()));
                let start = [0.35, -1.05, 1.15, 0.45, 0.85, -0.45];
                let sol = robot
                    .chain
                    .inverse_dls(&pose, &start, &DlsOptions::default())
                    .unwrap();
                assert!(sol.iter().all(|v| v.is_finite()));
                // Errors carry no heap data on these paths either.
                let far = outerloop::Pose::translation(5.0, 0.0, 0.0);
                assert!(robot.ik_nearest(&far, &q).is_err());
            }
        });
        assert_eq!(n, 0, "{}: {n} allocations", robot.name);
    }
}

/// Every law's step, with every predictor and the feedforward, allocates nothing after a
/// warm-up (the horizon n_d = 20 of the benchmark).
#[test]
fn every_law_step_allocates_nothing() {
    let rig = common::rig::rig();
    for mut law in common::rig::laws(&rig, 20) {
        let mut d = common::rig::Driver::new(&rig, law.as_mut());
        for _ in 0..300 {
            d.step(&rig, law.as_mut());
        }
        let (n, ()) = allocations(|| {
            for _ in 0..500 {
                d.step(&rig, law.as_mut());
            }
        });
        assert_eq!(n, 0, "{}: {n} allocations in 500 steps", law.name());
        assert!(d.q.iter().all(|v| v.is_finite()), "{}", law.name());
    }
}

#[test]
fn feedforward_step_allocates_nothing() {
    use outerloop::feedforward::Feedforward;
    let mut ff = common::rig::feedforward(20);
    let qd = [[0.1; 6]; 21];
    let tau = [[1.0; 6]; 21];
    let mut out = [0.0; 6];
    let (n, ()) = allocations(|| {
        for _ in 0..1000 {
            ff.command(&qd, &tau, &mut out);
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn safety_monitor_allocates_nothing() {
    use outerloop::safety::{Cause, SafetyLimits, SafetyMonitor};
    let q0 = [0.0, -1.4, 1.5, 0.0, 0.8, 0.0];
    let limits = SafetyLimits {
        max_step: [0.01; 6],
        max_total: [0.2; 6],
        max_speed: [1.0; 6],
        max_accel: [10.0; 6],
        workspace_min: [-2.0, -2.0, 0.2],
        workspace_max: [2.0, 2.0, 2.0],
    };
    let mut m = SafetyMonitor::new(kr6_2(), limits, &q0).unwrap();
    let (n, ()) = allocations(|| {
        for k in 0..1000 {
            let mut q = q0;
            q[0] += 0.1 * (k as f64 * 0.01).sin();
            m.step(&q, 0.004);
        }
        m.stop(Cause::External);
        m.step(&q0, 0.004);
    });
    assert_eq!(n, 0);
}
