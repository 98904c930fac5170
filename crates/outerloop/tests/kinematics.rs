//! Property tests of the kinematics: FK → IK round trips, Jacobian against finite differences,
//! our chain FK against the closed-form OPW FK and against the independent `rs-opw-kinematics`.
//! All randomness is seeded, so every run checks the same configurations.

use std::f64::consts::TAU;

use outerloop::geometry::{Pose, apply_difference, pose_difference};
use outerloop::kinematics::models::{kr6_2, kr6_r900_sixx};
use outerloop::kinematics::{DlsOptions, Joints, Robot, SingularityThresholds, wrap_angle};
use outerloop::{Error, SingularityKind, Vec6};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};

const POS_TOL: f64 = 1e-9;
const ROT_TOL: f64 = 1e-9;

fn runner(cases: u32, seed: u64) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(seed),
        ..Config::default()
    })
}

/// Joint vectors uniformly within the model's limits.
fn joints_within(robot: &Robot) -> impl Strategy<Value = Joints> + use<> {
    let l = robot.limits;
    (
        l[0].min..=l[0].max,
        l[1].min..=l[1].max,
        l[2].min..=l[2].max,
        l[3].min..=l[3].max,
        l[4].min..=l[4].max,
        l[5].min..=l[5].max,
    )
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

fn pose_close(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = pose_difference(a, b);
    (d.fixed_rows::<3>(0).norm(), d.fixed_rows::<3>(3).norm())
}

fn same_mod_2pi(a: &Joints, b: &Joints, tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| wrap_angle(x - y).abs() < tol)
}

fn fk_ik_round_trip(robot: Robot, seed: u64) {
    let strategy = joints_within(&robot);
    let thresholds = SingularityThresholds::default();
    runner(10_000, seed)
        .run(&strategy, |q| {
            let pose = robot.forward(&q);
            let sols = robot
                .ik_all(&pose)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(!sols.is_empty());
            for s in sols.as_slice() {
                let (dp, dr) = pose_close(&robot.forward(s), &pose);
                prop_assert!(
                    dp < POS_TOL && dr < ROT_TOL,
                    "solution {s:?} off by {dp:e} m, {dr:e} rad"
                );
            }
            // Near a singularity the individual joint values of the coupled axes are
            // ill-conditioned; away from them one solution must reproduce q.
            if robot.check_singularity(&q, &thresholds).is_ok() {
                prop_assert!(
                    sols.as_slice().iter().any(|s| same_mod_2pi(s, &q, 1e-7)),
                    "no solution reproduces {q:?}: {:?}",
                    sols.as_slice()
                );
                // The nearest solution within limits is q itself, not a 2π-shifted copy.
                let n = robot
                    .ik_nearest(&pose, &q)
                    .map_err(|e| TestCaseError::fail(e.to_string()))?;
                for (a, b) in n.iter().zip(&q) {
                    prop_assert!((a - b).abs() < 1e-7, "nearest {n:?} differs from {q:?}");
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn kr6_2_fk_ik_round_trip_10k() {
    fk_ik_round_trip(kr6_2(), 0x6b72_3602);
}

#[test]
fn kr6_r900_sixx_fk_ik_round_trip_10k() {
    fk_ik_round_trip(kr6_r900_sixx(), 0x6b72_3609);
}

fn jacobian_matches_finite_differences(robot: Robot, seed: u64) {
    let strategy = joints_within(&robot);
    runner(1_000, seed)
        .run(&strategy, |q| {
            let (x0, jac) = robot.jacobian(&q);
            let h = 1e-6;
            for j in 0..6 {
                let mut qp = q;
                let mut qm = q;
                qp[j] += h;
                qm[j] -= h;
                // Central difference of the pose difference: [v; ω] per unit joint motion.
                let dp = pose_difference(&x0, &robot.forward(&qp));
                let dm = pose_difference(&x0, &robot.forward(&qm));
                let col: Vec6 = (dp - dm) / (2.0 * h);
                let err = (col - jac.column(j)).amax();
                prop_assert!(err < 1e-6, "joint {j}: |J − FD| = {err:e} at {q:?}");
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn kr6_2_jacobian_matches_finite_differences() {
    jacobian_matches_finite_differences(kr6_2(), 11);
}

#[test]
fn kr6_r900_sixx_jacobian_matches_finite_differences() {
    jacobian_matches_finite_differences(kr6_r900_sixx(), 12);
}

/// rs-opw-kinematics with the same ROS-Industrial parameters, as an independent implementation.
fn rs_opw(robot: &Robot) -> rs_opw_kinematics::kinematics_impl::OPWKinematics {
    use rs_opw_kinematics::parameters::opw_kinematics::Parameters;
    let p = robot.opw.unwrap();
    rs_opw_kinematics::kinematics_impl::OPWKinematics::new(Parameters {
        a1: p.a1,
        a2: p.a2,
        b: p.b,
        c1: p.c1,
        c2: p.c2,
        c3: p.c3,
        c4: p.c4,
        offsets: p.offsets,
        sign_corrections: p.signs.map(|s| s as i8),
        ..Parameters::new()
    })
}

fn three_forward_kinematics_agree(robot: Robot, seed: u64) {
    use rs_opw_kinematics::kinematic_traits::Kinematics;
    let other = rs_opw(&robot);
    let strategy = joints_within(&robot);
    runner(1_000, seed)
        .run(&strategy, |q| {
            let ours = robot.forward(&q);
            let closed = robot.opw.unwrap().forward(&q);
            let theirs = other.forward(&q);
            let t = theirs.translation;
            let r = theirs.rotation;
            let theirs = Pose::from_parts(
                nalgebra::Translation3::new(t.x, t.y, t.z),
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    r.w, r.x, r.y, r.z,
                )),
            );
            for other in [closed, theirs] {
                let (dp, dr) = pose_close(&ours, &other);
                prop_assert!(
                    dp < 1e-9 && dr < 1e-9,
                    "FK differs by {dp:e} m, {dr:e} rad at {q:?}"
                );
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn kr6_2_chain_fk_agrees_with_closed_form_and_rs_opw() {
    three_forward_kinematics_agree(kr6_2(), 21);
}

#[test]
fn kr6_r900_sixx_chain_fk_agrees_with_closed_form_and_rs_opw() {
    three_forward_kinematics_agree(kr6_r900_sixx(), 22);
}

#[test]
fn dls_converges_from_a_nearby_start() {
    let robot = kr6_2();
    let strategy = joints_within(&robot);
    runner(500, 31)
        .run(
            &(strategy, proptest::array::uniform6(-0.2..0.2f64)),
            |(q, dq)| {
                let target = robot.forward(&q);
                let start: Joints = std::array::from_fn(|i| q[i] + dq[i]);
                let opts = DlsOptions::default();
                match robot.chain.inverse_dls(&target, &start, &opts) {
                    Ok(sol) => {
                        let (dp, dr) = pose_close(&robot.forward(&sol), &target);
                        prop_assert!(dp < 1e-9 && dr < 1e-9);
                    }
                    // Allowed only where the arm is (nearly) singular.
                    Err(Error::NoConvergence { .. }) => {
                        prop_assert!(
                            robot
                                .check_singularity(&q, &SingularityThresholds::default())
                                .is_err()
                        );
                    }
                    Err(e) => return Err(TestCaseError::fail(e.to_string())),
                }
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn out_of_reach_is_reported_with_distances() {
    let robot = kr6_2();
    let far = Pose::translation(3.0, 0.0, 1.0);
    match robot.ik_nearest(&far, &[0.0; 6]) {
        Err(Error::OutOfReach {
            distance_m,
            min_m,
            max_m,
        }) => {
            assert!(distance_m > max_m, "{distance_m} vs {max_m}");
            assert!(min_m < max_m);
        }
        other => panic!("expected OutOfReach, got {other:?}"),
    }
}

#[test]
fn joint_limit_names_the_joint() {
    let robot = kr6_2();
    // A5 = 0 is allowed, but reaching this pose with A2 beyond its +35° limit is not: bend A2
    // forward past the limit and ask for that pose. The nearest alternative configurations
    // (other arm/elbow branches) must be rejected too, or be far from the request.
    let q = [
        0.0,
        50f64.to_radians(),
        20f64.to_radians(),
        0.0,
        30f64.to_radians(),
        0.0,
    ];
    let pose = robot.forward(&q);
    let e = robot.check_limits(&q).unwrap_err();
    assert_eq!(
        e,
        Error::JointLimit {
            joint: 2,
            value: q[1],
            limit: 35f64.to_radians()
        }
    );
    assert!(
        e.to_string()
            .starts_with("joint limit: joint A2 would be at")
    );
    if let Ok(sol) = robot.ik_nearest(&pose, &q) {
        robot.check_limits(&sol).unwrap();
    }
}

#[test]
fn singularities_are_named_with_their_measure() {
    let robot = kr6_2();
    let th = SingularityThresholds::default();
    let wrist = [0.1, -1.2, 1.4, 0.3, 1e-4, 0.2];
    match robot.check_singularity(&wrist, &th) {
        Err(Error::Singular { kind, measure, .. }) => {
            assert_eq!(kind, SingularityKind::Wrist);
            assert!((measure - 1e-4).abs() < 1e-9);
        }
        other => panic!("expected wrist singularity, got {other:?}"),
    }
    // Stretched arm: θ3 + ψ3 = 0, i.e. A3 = −atan2(a2, c3).
    let psi3 = robot.opw.unwrap().a2.atan2(robot.opw.unwrap().c3);
    let elbow = [0.1, -1.2, -psi3, 0.3, 0.8, 0.2];
    match robot.check_singularity(&elbow, &th) {
        Err(Error::Singular { kind, measure, .. }) => {
            assert_eq!(kind, SingularityKind::Elbow);
            assert!(measure < 1e-12);
        }
        other => panic!("expected elbow singularity, got {other:?}"),
    }
    assert!(
        robot
            .check_singularity(&[0.1, -1.2, 1.4, 0.3, 0.8, 0.2], &th)
            .is_ok()
    );
}

#[test]
fn wrist_singular_pose_keeps_a4_and_reaches_the_pose() {
    let robot = kr6_2();
    let q = [0.2, -1.0, 1.3, 0.7, 0.0, -0.4];
    let pose = robot.forward(&q);
    let current = [0.2, -1.0, 1.3, 0.5, 0.01, -0.2];
    let sol = robot.ik_nearest(&pose, &current).unwrap();
    assert!(
        (sol[3] - 0.5).abs() < 1e-9,
        "A4 kept at its current value: {sol:?}"
    );
    let (dp, dr) = pose_close(&robot.forward(&sol), &pose);
    assert!(dp < 1e-9 && dr < 1e-9);
}

#[test]
fn nearest_uses_the_turn_nearest_the_current_value() {
    // A6 spans ±350°: a target reached with A6 = 170° is also reached with −190°; starting from
    // −180° the nearest is −190°.
    let robot = kr6_2();
    let q = [0.0, -1.2, 1.4, 0.3, 0.8, 170f64.to_radians()];
    let pose = robot.forward(&q);
    let near = [0.0, -1.2, 1.4, 0.3, 0.8, -180f64.to_radians()];
    let sol = robot.ik_nearest(&pose, &near).unwrap();
    assert!(
        (sol[5] - (170f64.to_radians() - TAU)).abs() < 1e-9,
        "{sol:?}"
    );
}

#[test]
fn non_finite_input_is_an_error_not_a_panic() {
    let robot = kr6_2();
    let bad = apply_difference(&robot.forward(&[0.0; 6]), &Vec6::repeat(f64::NAN));
    assert!(matches!(
        robot.ik_all(&bad),
        Err(Error::InvalidValue { .. })
    ));
    let good = robot.forward(&[0.0, -1.0, 1.0, 0.0, 0.5, 0.0]);
    let nan = [f64::NAN; 6];
    assert!(matches!(
        robot.ik_nearest(&good, &nan),
        Err(Error::InvalidValue { .. })
    ));
}

/// Following a path: from a start near the true joints (away from singularities), the same-branch solver returns the
/// true joints (as `ik_nearest` does) and always a solution that maps back to the pose.
fn ik_track_matches_ik_nearest(robot: Robot, seed: u64) {
    let mut runner = runner(5_000, seed);
    let strategy = (joints_within(&robot), prop::array::uniform6(-0.02f64..0.02));
    runner
        .run(&strategy, |(q, dq)| {
            // Away from singularities, where a 0.02 rad step cannot cross a branch boundary.
            let (wrist, elbow, shoulder) = robot.opw.unwrap().singularity_measures(&q);
            prop_assume!(wrist > 0.05 && elbow > 0.05 && shoulder > 0.05);
            let pose = robot.forward(&q);
            let current: Joints = std::array::from_fn(|j| q[j] + dq[j]);
            prop_assume!(robot.check_limits(&current).is_ok());
            let t = robot.ik_track(&pose, &current).unwrap();
            let n = robot.ik_nearest(&pose, &current).unwrap();
            let (dp, dr) = pose_close(&robot.forward(&t), &pose);
            prop_assert!(dp < 1e-9 && dr < 1e-9, "{dp} {dr}");
            prop_assert!(
                t.iter().zip(&n).all(|(a, b)| (a - b).abs() < 1e-9),
                "track {t:?} nearest {n:?}"
            );
            Ok(())
        })
        .unwrap();
}

#[test]
fn kr6_2_ik_track_matches_ik_nearest() {
    ik_track_matches_ik_nearest(kr6_2(), 31);
}

#[test]
fn kr6_r900_sixx_ik_track_matches_ik_nearest() {
    ik_track_matches_ik_nearest(kr6_r900_sixx(), 32);
}

/// At the shoulder singularity (the wrist centre on axis 1) every A1 reaches the pose; the
/// solution nearest to the current joints keeps their A1 instead of the direction of a
/// rounding residual.
#[test]
fn ik_nearest_at_the_shoulder_singularity_keeps_the_current_a1() {
    let mut checked = 0;
    for robot in [kr6_2(), kr6_r900_sixx()] {
        let wrist_centre = |q: &Joints| {
            let x = robot.forward(q);
            x.translation.vector - x.rotation * nalgebra::Vector3::z() * robot.opw.unwrap().c4
        };
        // A2 such that the wrist centre's distance from axis 1 (signed along the arm's plane)
        // vanishes, by bisection.
        let mut q: Joints = [0.7, -1.2, 1.9, 0.3, 0.6, -0.4];
        let signed = |q: &Joints| {
            let c = wrist_centre(q);
            c.x * q[0].cos() + c.y * q[0].sin()
        };
        // The first sign change of the distance over A2 within its limits, for some A3.
        let (l2, l3) = (robot.limits[1], robot.limits[2]);
        let span = |l: outerloop::kinematics::JointLimit, n: usize| -> Vec<f64> {
            (0..=n)
                .map(|i| l.min + (l.max - l.min) * i as f64 / n as f64)
                .collect()
        };
        let found = span(l3, 60).into_iter().find_map(|a3| {
            let at = |a2: f64| {
                let mut p = q;
                (p[1], p[2]) = (a2, a3);
                signed(&p)
            };
            span(l2, 200)
                .windows(2)
                .find(|w| at(w[0]) * at(w[1]) < 0.0)
                .map(|w| (a3, w[0], w[1]))
        });
        let Some((a3, w0, w1)) = found else {
            panic!("{}: the wrist centre never crosses axis 1", robot.name)
        };
        q[2] = a3;
        let at = |a2: f64| {
            let mut p = q;
            p[1] = a2;
            signed(&p)
        };
        let (mut lo, mut hi) = (w0, w1);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if at(lo) * at(mid) <= 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        q[1] = 0.5 * (lo + hi);
        let c = wrist_centre(&q);
        assert!(c.x.hypot(c.y) < 1e-9, "{}: {c:?}", robot.name);
        if robot.check_limits(&q).is_err() {
            continue;
        }
        let pose = robot.forward(&q);
        let got = robot.ik_nearest(&pose, &q).unwrap();
        let (dp, dr) = pose_close(&robot.forward(&got), &pose);
        assert!(dp < 1e-9 && dr < 1e-9, "{}: not the pose", robot.name);
        let far = got
            .iter()
            .zip(&q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            far < 1e-6,
            "{}: {got:?} is not the current {q:?}",
            robot.name
        );
        checked += 1;
    }
    assert!(checked >= 1);
}

/// `wrap_angle`'s shortcut within a turn gives `rem_euclid`'s result to the bit, at the
/// boundaries (±0, ±π, ±2π and their neighbours) and on seeded random angles of any size.
#[test]
fn wrap_angle_equals_the_rem_euclid_formula_to_the_bit() {
    use std::f64::consts::PI;
    let reference = |a: f64| {
        let w = a.rem_euclid(TAU);
        if w > PI { w - TAU } else { w }
    };
    let mut angles = vec![0.0, -0.0, 1e-300, -1e-300, 1e-17, -1e-17];
    for b in [PI, TAU, 3.0 * PI, 100.0] {
        for v in [b, b.next_up(), b.next_down()] {
            angles.extend([v, -v]);
        }
    }
    let mut rng = 99u64;
    for _ in 0..100_000 {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        angles.push(u * [1.0, 4.0 * PI, 50.0, 1e6][(rng & 3) as usize]);
    }
    for a in angles {
        assert_eq!(wrap_angle(a).to_bits(), reference(a).to_bits(), "{a:e}");
    }
    assert!(wrap_angle(f64::NAN).is_nan());
}

/// Along a path, the branch carried from one solution to the next gives the same joints, to
/// the bit, as finding the branch from the previous joints at every pose (`ik_track`); a pose
/// out of reach on the branch (a jump in the path) falls back the same way.
#[test]
fn ik_track_next_carrying_the_branch_equals_ik_track() {
    for (robot, seed) in [(kr6_2(), 41), (kr6_r900_sixx(), 42)] {
        let mut runner = runner(500, seed);
        let strategy = (joints_within(&robot), prop::array::uniform6(-0.01f64..0.01));
        runner
            .run(&strategy, |(q0, dq)| {
                let mut prev_carried = q0;
                let mut prev_plain = q0;
                let mut branch = None;
                for i in 1..=8 {
                    // Every fourth step a larger jump.
                    let k = if i % 4 == 0 { 30.0 } else { 1.0 } * i as f64;
                    let q: Joints = std::array::from_fn(|j| q0[j] + k * dq[j]);
                    let pose = robot.forward(&q);
                    let a = robot.ik_track_next(&pose, &prev_carried, &mut branch);
                    let b = robot.ik_track(&pose, &prev_plain);
                    match (a, b) {
                        (Ok(a), Ok(b)) => {
                            prop_assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
                            prev_carried = a;
                            prev_plain = b;
                        }
                        (Err(_), Err(_)) => break,
                        (a, b) => prop_assert!(false, "{a:?} vs {b:?}"),
                    }
                }
                Ok(())
            })
            .unwrap();
    }
}

/// The chain's forward kinematics (its joint turns about ±z written out) equals the general
/// product of each joint's origin and axis-angle turn (the half angle's sine and cosine from
/// libm, as the kinematics take them), to the bit up to the sign of zeros.
#[test]
fn chain_forward_equals_the_general_product() {
    use nalgebra::{Quaternion, UnitQuaternion};
    for (robot, seed) in [(kr6_2(), 43), (kr6_r900_sixx(), 44)] {
        let chain = &robot.chain;
        let mut runner = runner(2_000, seed);
        runner
            .run(&joints_within(&robot), |q| {
                let mut x = Pose::identity();
                for (j, &qi) in chain.joints().iter().zip(&q) {
                    let (sn, cs) = libm::sincos(qi / 2.0);
                    let turn = UnitQuaternion::new_unchecked(Quaternion::from_parts(
                        cs,
                        j.axis.into_inner() * sn,
                    ));
                    x = x * j.origin * turn;
                }
                let general = x * chain.tip();
                let fast = chain.forward(&q);
                prop_assert!(fast.translation.vector == general.translation.vector);
                prop_assert!(fast.rotation.coords == general.rotation.coords);
                Ok(())
            })
            .unwrap();
    }
}
