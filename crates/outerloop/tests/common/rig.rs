//! A synthetic cell shared by the allocation test and the `law_step` benchmark: the paper's
//! KR 6/2 sweeping an arc at 0.2 m/s, a camera sample every second 12 ms cycle captured 24 ms
//! before it arrives, an ideal robot (`q_a(k+1) = q_c(k)`), and every law and predictor.

#![allow(dead_code)]

use std::f64::consts::FRAC_PI_2;

use nalgebra::Vector3;
use outerloop::control::{ControlLaw, CycleInput, CycleOutput, LookAhead, Reading, SensorSample};
use outerloop::feedforward::{FeedforwardGains, JointFeedforward};
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::kinematics::{DOF, Joints, Robot, models::kr6_2};
use outerloop::laws::{
    DesiredPoseConfig, DesiredPoseLaw, FusionChannel, PdLaw, PoseSource, Smoothing,
};
use outerloop::predict::{
    Coords, Extrapolate, Hold, KnownPath, LookAheadPredictor, MAX_NP, MotionKind, MotionModel,
    PathMap, Predictor, ReferencePath,
};
use outerloop::reference::{ArcSweep, ArcSweepParams, Reference};
use outerloop::sensing::SensorModel;

pub const CYCLE_NS: i64 = 12_000_000;

pub struct Rig<R = ArcSweep> {
    pub robot: Robot,
    pub reference: R,
    pub q0: Joints,
    pub model: SensorModel,
}

pub fn rig() -> Rig {
    let robot = kr6_2();
    let reference = ArcSweep::new(&ArcSweepParams {
        radius_m: 1.0,
        height_m: 0.5,
        speed_m_s: 0.2,
        angle_min_rad: -0.5,
        angle_max_rad: 0.5,
        reversal_s: 0.5,
        orientation0: pose_from_xyz_abc(0.0, 0.0, 0.0, 0.0, std::f64::consts::PI, 0.0).rotation,
    })
    .unwrap();
    let q0 = robot
        .ik_nearest(
            &reference.pose(0),
            &[0.0, -FRAC_PI_2, FRAC_PI_2, 0.0, FRAC_PI_2, 0.0],
        )
        .unwrap();
    let model = SensorModel::position(0, outerloop::Pose::identity(), [true, false, false]);
    Rig {
        robot,
        reference,
        q0,
        model,
    }
}

/// A known path for eq. 20: a slow wave.
struct Wave;

impl KnownPath for Wave {
    fn coordinates(&self, t_ns: i64) -> Coords {
        [1.0 + 0.01 * (t_ns as f64 * 1e-9).sin(), 0.0, 0.0]
    }
}

fn eq19(n_p: usize, n_d: usize) -> Extrapolate {
    let k = (0..=n_d)
        .map(|i| {
            let mut row = [[0.0; 3]; MAX_NP];
            // Linear extrapolation in the first coefficient; the others tiny but computed.
            row[0] = [(4 + i) as f64; 3];
            for r in row.iter_mut().take(n_p).skip(1) {
                *r = [1e-6; 3];
            }
            row
        })
        .collect();
    Extrapolate::new(4, CYCLE_NS, n_p, k).unwrap()
}

/// A feedforward of horizon `n_d` with plausible gains.
pub fn feedforward(n_d: usize) -> JointFeedforward {
    JointFeedforward::new(FeedforwardGains {
        k_q: (1..=n_d).map(|i| [0.5 / i as f64; DOF]).collect(),
        k_tau: vec![[-1e-4; DOF]; n_d + 1],
    })
    .unwrap()
}

fn desired<R: Reference + Copy>(
    rig: &Rig<R>,
    name: &str,
    predictor: Box<dyn Predictor>,
    source: PoseSource,
    n_d: usize,
    smoothing: bool,
) -> DesiredPoseLaw<R> {
    desired_with(rig, rig.model, name, predictor, source, n_d, smoothing)
}

fn desired_with<R: Reference + Copy>(
    rig: &Rig<R>,
    model: SensorModel,
    name: &str,
    predictor: Box<dyn Predictor>,
    source: PoseSource,
    n_d: usize,
    smoothing: bool,
) -> DesiredPoseLaw<R> {
    DesiredPoseLaw::new(
        name,
        rig.robot.clone(),
        rig.reference,
        model,
        Vector3::zeros(),
        predictor,
        DesiredPoseConfig {
            cycle_ns: CYCLE_NS,
            n_d,
            source,
            history_s: 2.0,
            smoothing: smoothing.then_some(Smoothing {
                max_speed_m_s: 0.1,
                max_accel_m_s2: 1.0,
            }),
        },
    )
    .unwrap()
}

/// Every law and predictor, with horizon `n_d` where the law has one. Pose sources that
/// model the robot are matched to the rig's ideal one (one cycle of delay).
pub fn laws<R: Reference + Copy + Send + 'static>(
    rig: &Rig<R>,
    n_d: usize,
) -> Vec<Box<dyn ControlLaw + Send>> {
    let m = PoseSource::Measured;
    let models: [(&str, MotionKind); 3] = [
        ("conveyor", MotionKind::Conveyor),
        (
            "parabola",
            MotionKind::Parabola {
                gravity: [0.0, 0.0, -9.81],
            },
        ),
        ("oscillation", MotionKind::Oscillation { period_s: 1.0 }),
    ];
    let mut v: Vec<Box<dyn ControlLaw + Send>> = vec![
        Box::new(PdLaw::new(
            "pd",
            rig.robot.clone(),
            rig.reference,
            rig.model,
            Vector3::zeros(),
            [0.3; 3],
            [0.2; 3],
        )),
        Box::new(desired(
            rig,
            "eq6-hold",
            Box::new(Hold::default()),
            m,
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "eq6-ignore-stamp",
            Box::new(Hold::default()),
            PoseSource::MeasuredIgnoringStamp,
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "eq16",
            Box::new(Hold::default()),
            PoseSource::Commanded { k_delta: 1 },
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "observer",
            Box::new(Hold::default()),
            PoseSource::Observer(outerloop::feedforward::LagModel {
                dead_time_cycles: 0,
                time_constant_s: 0.0,
                rms_error_rad: 0.0,
            }),
            n_d,
            false,
        )),
        Box::new(desired(rig, "eq19", Box::new(eq19(10, n_d)), m, n_d, false)),
        Box::new(desired(
            rig,
            "eq20",
            Box::new(ReferencePath::new(Wave)),
            m,
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "look-ahead",
            Box::new(LookAheadPredictor::default()),
            m,
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "map",
            Box::new(
                PathMap::new(
                    0.002,
                    4096,
                    n_d + 1,
                    rig.model.measured,
                    [1e-8; 3],
                    Box::new(Hold::default()),
                )
                .unwrap(),
            ),
            m,
            n_d,
            false,
        )),
        Box::new(desired(
            rig,
            "smoothed",
            Box::new(Hold::default()),
            m,
            n_d,
            true,
        )),
        Box::new(
            desired(rig, "eq19+ff", Box::new(eq19(10, n_d)), m, n_d, false)
                .with_feedforward(Box::new(feedforward(n_d)))
                .unwrap(),
        ),
    ];
    // The recommended causal law: the adaptive bank with the feedforward.
    v.push(Box::new(
        desired(
            rig,
            "adaptive+ff",
            Box::new(outerloop::predict::adaptive([1e-8; 3], rig.model.measured).unwrap()),
            m,
            n_d,
            false,
        )
        .with_feedforward(Box::new(feedforward(n_d)))
        .unwrap(),
    ));
    // The bank with the path map, its commands limited for the feedforward's weights (the
    // certified map law, `predictor = "adaptive-map"` with a feedforward).
    let mut bank =
        outerloop::predict::adaptive_mapped([1e-8; 3], rig.model.measured, n_d, (0.002, 4096))
            .unwrap();
    let ff = feedforward(n_d);
    let rows: Vec<Vec<f64>> = (0..DOF)
        .map(|j| {
            let k: Vec<f64> = ff.gains().k_q.iter().map(|row| row[j]).collect();
            outerloop::certify::horizon_coefficients(&k, n_d)
        })
        .collect();
    assert!(bank.limit_command_gain(&rows, 4.0).unwrap());
    v.push(Box::new(
        desired(rig, "adaptive-map+ff", Box::new(bank), m, n_d, false)
            .with_feedforward(Box::new(ff))
            .unwrap(),
    ));
    // The force term fed desired contact torques (a force sensor model; the rig's readings pass
    // through it as positions).
    let force_model = SensorModel {
        compliance_m_per_n: [1e-3; 3],
        ..rig.model
    };
    let force = desired_with(
        rig,
        force_model,
        "ff+tau",
        Box::new(Hold::default()),
        m,
        n_d,
        false,
    );
    v.push(Box::new(
        force
            .with_feedforward(Box::new(feedforward(n_d)))
            .and_then(|l| l.with_contact_torque(Vector3::new(0.0, 0.0, 0.1)))
            .unwrap(),
    ));
    let channel = |measured: [bool; 3]| FusionChannel {
        model: SensorModel::position(1, outerloop::Pose::identity(), measured),
        predictor: Box::new(Hold::default()),
        variance_m2: [1e-6; 3],
        desired: Vector3::new(0.001, 0.0, 0.0),
        contact_threshold_n: None,
    };
    v.push(Box::new(
        desired(rig, "fused", Box::new(Hold::default()), m, n_d, false)
            .with_fusion([4e-6; 3], vec![channel([true, false, false])])
            .and_then(|l| l.with_fusion_aging(0.05))
            .unwrap(),
    ));
    // Switched at cycle 400 (inside the allocation test's measured steps) onto a sensor
    // measuring x and z.
    v.push(Box::new(
        desired(rig, "switched", Box::new(Hold::default()), m, n_d, false)
            .with_switch(channel([true, false, true]), 400 * CYCLE_NS, 50 * CYCLE_NS)
            .unwrap(),
    ));
    for (name, kind) in models {
        v.push(Box::new(desired(
            rig,
            name,
            Box::new(MotionModel::new(kind, 0.99).unwrap()),
            m,
            n_d,
            false,
        )));
    }
    v
}

/// Drives a law on the rig: every cycle the actual joints are the last command (an ideal
/// robot), every second cycle a camera sample arrives, captured 24 ms (two cycles) earlier, of
/// an object 5 mm from the reference oscillating at 2 rad/s (with three look-ahead rows).
pub struct Driver {
    pub k: u64,
    pub q: Joints,
    past: [Joints; 4],
    pub out: CycleOutput,
}

impl Driver {
    pub fn new(rig: &Rig, law: &mut dyn ControlLaw) -> Self {
        law.reset(&rig.q0, 0).unwrap();
        Driver {
            k: 0,
            q: rig.q0,
            past: [rig.q0; 4],
            out: CycleOutput::default(),
        }
    }

    /// One cycle.
    pub fn step(&mut self, rig: &Rig, law: &mut dyn ControlLaw) {
        let t = self.k as i64 * CYCLE_NS;
        let tc = t - 2 * CYCLE_NS;
        // q_a(k − 2) = q_c(k − 3) on the ideal robot.
        let x = rig.robot.forward(&self.past[(self.k as usize + 1) % 4]);
        let u = x.rotation * Vector3::x();
        let xr = rig.reference.pose(tc);
        let o = u.dot(&xr.translation.vector) + 0.005 + 0.005 * (tc as f64 * 1e-9 * 2.0).sin();
        let s = u.dot(&x.translation.vector) - o;
        let mut lookahead = LookAhead::NONE;
        lookahead.len = 3;
        for r in 0..3 {
            lookahead.ahead_m[r] = 0.01 * (r + 1) as f64;
            lookahead.value_m[r] = s;
        }
        let reading = Reading::Position {
            s: Vector3::new(s, 0.0, 0.0),
            lookahead,
        };
        // The same reading as sensor 1 too, for the fused and switched laws.
        let sample = [0, 1].map(|sensor| SensorSample {
            sensor,
            capture_ns: tc,
            arrival_ns: t,
            reading,
        });
        let samples: &[SensorSample] = if self.k.is_multiple_of(2) {
            &sample
        } else {
            &[]
        };
        let input = CycleInput {
            k: self.k,
            t_ns: t,
            q_actual: Some(self.q),
            samples,
        };
        if let Err(e) = law.step(&input, &mut self.out) {
            panic!("{} at cycle {}: {e}", law.name(), self.k);
        }
        self.q = self.out.q_command;
        self.past[self.k as usize % 4] = self.q;
        self.k += 1;
    }
}
