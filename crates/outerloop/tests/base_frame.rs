//! Issue 28, item 5: the object's coordinates belong to the object, not to the base frame's
//! origin. The same physical cell — the rig's KR 6/2 sweeping its arc over a wavy contour,
//! a camera 24 ms late, a robot that lags its commands — is described twice: once from the
//! robot's base (the arc about the base axis) and once from a base frame moved by 0.3 m and
//! turned by 30° and 10° (as if the robot's base frame were declared elsewhere; the joints and
//! the world are the same). Every law of the rig must command the same joints in both to
//! 1e-9 rad; and where the robot's orientation lags the turning reference, the target sits on
//! the contour without the `|p| × tilt` bias.

mod common;

use common::rig::{self, CYCLE_NS, Rig};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use outerloop::Pose;
use outerloop::control::{ControlLaw, CycleInput, CycleOutput, LookAhead, Reading, SensorSample};
use outerloop::kinematics::chain::SerialChain;
use outerloop::kinematics::{ClosedFormFrames, Joints, Robot};
use outerloop::reference::Reference;

/// A reference seen from another base frame: `t · inner(t)`.
#[derive(Clone, Copy)]
struct Moved<R> {
    t: Pose,
    inner: R,
}

impl<R: Reference> Reference for Moved<R> {
    fn pose(&self, t_ns: i64) -> Pose {
        self.t * self.inner.pose(t_ns)
    }
    fn path_position(&self, t_ns: i64) -> Option<f64> {
        self.inner.path_position(t_ns)
    }
}

/// The robot whose base frame is `t` in the old one's: same joints, flange `t · forward(q)`.
fn moved_robot(r: &Robot, t: &Pose) -> Robot {
    let mut m = r.clone();
    let mut joints = *r.chain.joints();
    joints[0].origin = t * joints[0].origin;
    m.chain = SerialChain::new(joints, *r.chain.tip());
    m.frames = ClosedFormFrames::new(t * r.frames.base, r.frames.tool);
    m
}

/// The rig `a` described from the base frame `t`: the same arm, start joints and sensor.
fn moved_rig(a: &Rig, t: Pose) -> Rig<Moved<outerloop::reference::ArcSweep>> {
    Rig {
        robot: moved_robot(&a.robot, &t),
        reference: Moved {
            t,
            inner: a.reference,
        },
        q0: a.q0,
        model: a.model,
    }
}

/// The moved base: 0.3 m off, turned 30° about z and 10° about x.
fn shift() -> Pose {
    Pose::from_parts(
        Translation3::new(0.3, -0.2, 0.1),
        UnitQuaternion::from_euler_angles(10f64.to_radians(), 0.0, 30f64.to_radians()),
    )
}

/// The world, in the rig's base frame: a contour about the base axis at radius
/// `r(θ) = 1.01 + wave·sin(3θ)`, seen along a sensor axis from the sensor's position.
struct World {
    wave: f64,
}

impl World {
    fn radius(&self, theta: f64) -> f64 {
        1.01 + self.wave * (3.0 * theta).sin()
    }

    /// The camera's reading `s = uᵀ·(x_s − x_o)`, `x_o` where the line through `p` along `u`
    /// meets the contour (Newton on the distance along the line).
    fn reading(&self, p: &Vector3<f64>, u: &Vector3<f64>) -> f64 {
        let mut lambda = 0.0;
        for _ in 0..30 {
            let f = |l: f64| {
                let q = p + u * l;
                q.x.hypot(q.y) - self.radius(q.y.atan2(q.x))
            };
            let (f0, h) = (f(lambda), 1e-7);
            let d = (f(lambda + h) - f(lambda - h)) / (2.0 * h);
            let step = f0 / d;
            lambda -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        -lambda
    }
}

/// Runs `law` on the physical cell of `truth` (the rig's robot in its own base frame), the law
/// seeing it through its own robot and reference: the actual joints lag the commands
/// (`q_a += alpha·(q_c − q_a)` per cycle), a camera sample every second cycle captured two
/// cycles before it arrives, with three look-ahead rows. Returns the commands, the desired
/// poses (in the law's base frame) and the actual joints, per cycle.
fn run(
    truth: &Rig,
    world: &World,
    law: &mut dyn ControlLaw,
    alpha: f64,
    cycles: usize,
) -> (Vec<Joints>, Vec<Pose>, Vec<Joints>) {
    law.reset(&truth.q0, 0).unwrap();
    let mut q = truth.q0;
    let mut past = vec![truth.q0; 3];
    let (mut commands, mut desired, mut actual) = (Vec::new(), Vec::new(), Vec::new());
    let mut out = CycleOutput::default();
    for k in 0..cycles {
        let t = k as i64 * CYCLE_NS;
        let x = truth.robot.forward(&past[past.len() - 3]);
        let u = x.rotation * Vector3::x();
        let y = x.rotation * Vector3::y();
        let p = x.translation.vector;
        let s = world.reading(&p, &u);
        let mut lookahead = LookAhead::NONE;
        lookahead.len = 3;
        for r in 0..3 {
            let a = 0.01 * (r + 1) as f64;
            lookahead.ahead_m[r] = a;
            lookahead.value_m[r] = world.reading(&(p + y * a), &u);
        }
        let reading = Reading::Position {
            s: Vector3::new(s, 0.0, 0.0),
            lookahead,
        };
        let sample = [0, 1].map(|sensor| SensorSample {
            sensor,
            capture_ns: t - 2 * CYCLE_NS,
            arrival_ns: t,
            reading,
        });
        let samples: &[SensorSample] = if k % 2 == 0 { &sample } else { &[] };
        actual.push(q);
        let input = CycleInput {
            k: k as u64,
            t_ns: t,
            q_actual: Some(q),
            samples,
        };
        law.step(&input, &mut out)
            .unwrap_or_else(|e| panic!("{} at cycle {k}: {e}", law.name()));
        for (a, c) in q.iter_mut().zip(&out.q_command) {
            *a += alpha * (c - *a);
        }
        past.push(q);
        commands.push(out.q_command);
        desired.push(out.x_desired);
    }
    (commands, desired, actual)
}

#[test]
fn every_law_commands_the_same_joints_from_a_moved_base_frame() {
    let a = rig::rig();
    let t = shift();
    let b = moved_rig(&a, t);
    // The moved description is the same arm: the same flange in the world for every posture.
    for q in [a.q0, [0.3, -1.2, 1.4, 0.5, 1.0, -0.4]] {
        let d = (t * a.robot.forward(&q)).inverse() * b.robot.forward(&q);
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12);
    }
    let world = World { wave: 0.004 };
    let n_d = 8;
    let (laws_a, laws_b) = (rig::laws(&a, n_d), rig::laws(&b, n_d));
    assert_eq!(laws_a.len(), laws_b.len());
    let mut checked = 0;
    for (mut la, mut lb) in laws_a.into_iter().zip(laws_b) {
        let name = la.name().to_string();
        let (qa, _, _) = run(&a, &world, la.as_mut(), 0.35, 600);
        let (qb, _, _) = run(&a, &world, lb.as_mut(), 0.35, 600);
        let worst = qa
            .iter()
            .zip(&qb)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{name}: commands {worst:e} rad apart");
        // The run moved: the comparison is not between two robots standing still.
        let travel = (qa[599][0] - qa[0][0]).abs() + (qa[300][0] - qa[0][0]).abs();
        assert!(travel > 0.05, "{name}: A1 moved {travel} rad only");
        checked += 1;
    }
    assert!(checked >= 15, "{checked} laws");
}

/// On a contour concentric with the arc, the target of eq. 6 (hold) is the contour offset by
/// `s_d` wherever the arc is described from: the base on the arc's axis, or 0.3 m away and
/// turned. The robot lags (its orientation 0.024 rad behind the reference while it turns);
/// read along the actual axis from the base origin and placed along the reference axis, the
/// target was off by the tilt times the distance of the sensed point from the origin across the
/// axis (millimetres from the moved base).
#[test]
fn the_target_has_no_bias_when_the_orientation_lags_a_turning_reference() {
    let a = rig::rig();
    let t = shift();
    let b = moved_rig(&a, t);
    let world = World { wave: 0.0 };
    let mut worst_lag: f64 = 0.0;
    for (label, frame) in [("base on the arc's axis", None), ("moved base", Some(t))] {
        let mut law = match frame {
            None => rig::laws(&a, 0).remove(1),
            Some(_) => rig::laws(&b, 0).remove(1),
        };
        assert_eq!(law.name(), "eq6-hold");
        let (_, xd, q) = run(&a, &world, law.as_mut(), 0.1, 700);
        let to_rig = frame.map_or(Pose::identity(), |t| t.inverse());
        let mut worst: f64 = 0.0;
        for k in 100..700 {
            // Only while turning at full speed (away from the reversals at ±0.5 rad).
            let xr = a.reference.pose(k as i64 * CYCLE_NS);
            let theta = xr.translation.vector.y.atan2(xr.translation.vector.x);
            if theta.abs() > 0.4 {
                continue;
            }
            let xs = to_rig * xd[k];
            let r = xs.translation.vector.xy().norm();
            worst = worst.max((r - 1.01).abs());
            let xa = a.robot.forward(&q[k]);
            worst_lag = worst_lag.max(xa.rotation.angle_to(&xr.rotation));
        }
        // Read from the base origin, 10.6 mm from the moved base (and 0 on the axis); without
        // the reference instant of the lag, 0.29 mm (R·(1 − cos 0.024)) from both.
        assert!(
            worst < 1e-6,
            "{label}: target {:.4} mm off the contour",
            worst * 1e3
        );
    }
    assert!(
        worst_lag > 0.01,
        "the orientation lags by {worst_lag} rad only"
    );
}
