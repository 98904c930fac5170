//! Built-in robot models, each with its public source.
//!
//! Frames: the base frame is KUKA's `$ROBROOT` (origin on the A1 axis at the foot, z up, x
//! forward at A1 = 0). The flange frame is the ROS-Industrial `tool0` frame, z axis normal to
//! the mounting flange pointing away from the robot (the OPW end frame). Joint values are the
//! KUKA controller's A1..A6 (A1 positive clockwise seen from above, as the pendant shows),
//! which are also the joint values of the ROS-Industrial URDFs (there A1, A4, A6 axes are
//! negated to match).

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::kinematics::chain::{DhRow, JointSpec, SerialChain};
use crate::kinematics::opw::OpwParameters;
use crate::kinematics::robot::{JointLimit, Robot};

/// Names accepted by [`by_name`].
pub const NAMES: &str = "kr6-2, kr6-r900-sixx";

/// A built-in model by its command-line name.
pub fn by_name(name: &str) -> Result<Robot> {
    match name {
        "kr6-2" => Ok(kr6_2()),
        "kr6-r900-sixx" => Ok(kr6_r900_sixx()),
        _ => Err(Error::UnknownRobot {
            name: name.to_owned(),
            known: NAMES,
        }),
    }
}

const KUKA_SIGNS: [f64; 6] = [-1.0, 1.0, 1.0, -1.0, 1.0, -1.0];
const KUKA_OFFSETS: [f64; 6] = [0.0, -FRAC_PI_2, 0.0, 0.0, 0.0, 0.0];

/// KUKA's home posture A1..A6 = 0, −90, 90, 0, 90, 0 deg (the default start's hint of the
/// models shipped).
pub const KUKA_HOME: crate::kinematics::Joints = [
    0.0,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_2,
    0.0,
    std::f64::consts::FRAC_PI_2,
    0.0,
];

/// KUKA KR 6/2 (KRC1 era), the arm of the paper's experiment.
///
/// Chain: standard DH table of the ARTE toolbox (repository 4rtur1t0/ARTE,
/// `robots/KUKA/KR6_2/parameters.m`): d = [0.675, 0, 0, −0.67, 0, −0.115] m,
/// a = [0.26, 0.68, −0.035, 0, 0, 0] m, α = [−π/2, 0, π/2, −π/2, π/2, π]. ARTE's zero is KUKA's
/// A2 = −90°, A3 = +90° and its θ2 carries an offset of −π/2; with KUKA's A1 sense this gives
/// θ_DH = [−A1, A2, A3 − π/2, A4, A5, A6]. ARTE's last frame is our `tool0` flange turned by π
/// about z, so the tip adds `Rz(π)`.
///
/// The same geometry is the KR 16/2 of ROS-Industrial `kuka_experimental`
/// (`kuka_kr16_support/config/opw_parameters_kr16_2.yaml`: a1 0.26, a2 0.035, c1 0.675,
/// c2 0.68, c3 0.67) with the KR 6/2's shorter wrist, c4 = 0.115 m.
/// Limits (deg): A1 ±185, A2 −155/+35, A3 −130/+154, A4 ±350, A5 ±130, A6 ±350; speeds (deg/s)
/// 156, 156, 156, 343, 362, 659 (ARTE `parameters.m`).
pub fn kr6_2() -> Robot {
    let row = |d: f64, a: f64, alpha: f64, offset: f64, sign: f64| DhRow {
        d,
        a,
        alpha,
        offset,
        sign,
    };
    let rows = [
        row(0.675, 0.26, -FRAC_PI_2, 0.0, -1.0),
        row(0.0, 0.68, 0.0, 0.0, 1.0),
        row(0.0, -0.035, FRAC_PI_2, -FRAC_PI_2, 1.0),
        row(-0.67, 0.0, -FRAC_PI_2, 0.0, 1.0),
        row(0.0, 0.0, FRAC_PI_2, 0.0, 1.0),
        row(-0.115, 0.0, PI, 0.0, 1.0),
    ];
    let tip = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI),
    );
    Robot {
        name: "kr6-2".into(),
        description: "KUKA KR 6/2 (KRC1), DH table of the ARTE toolbox".into(),
        chain: SerialChain::from_dh(&rows, tip),
        frames: crate::kinematics::ClosedFormFrames::identity(),
        home: Some(KUKA_HOME),
        opw: Some(OpwParameters {
            a1: 0.26,
            a2: 0.035,
            b: 0.0,
            c1: 0.675,
            c2: 0.68,
            c3: 0.67,
            c4: 0.115,
            offsets: KUKA_OFFSETS,
            signs: KUKA_SIGNS,
        }),
        ur: None,
        limits: [
            JointLimit::deg(-185.0, 185.0),
            JointLimit::deg(-155.0, 35.0),
            JointLimit::deg(-130.0, 154.0),
            JointLimit::deg(-350.0, 350.0),
            JointLimit::deg(-130.0, 130.0),
            JointLimit::deg(-350.0, 350.0),
        ],
        max_speed: [156.0, 156.0, 156.0, 343.0, 362.0, 659.0].map(f64::to_radians),
    }
}

/// KUKA KR 6 R900 sixx (KR AGILUS), a current KR 6.
///
/// Chain: ROS-Industrial `kuka_experimental`, `kuka_kr6_support/urdf/kr6r900sixx_macro.xacro`
/// (joint origins a1 (0, 0, 0.400), a2 (0.025, 0, 0), a3 (0.455, 0, 0), a4 (0, 0, 0.035),
/// a5 (0.420, 0, 0), a6 (0.080, 0, 0); axes −z, y, y, −x, y, −x; `tool0` = `Ry(90°)` after
/// link 6). Limits and speeds from the same file.
///
/// OPW parameters derived from those origins: a1 0.025, a2 −0.035, c1 0.400, c2 0.455,
/// c3 0.420, c4 0.080. (The package's `opw_parameters_kr6r900_2.yaml`, a2 −0.025 and c4 0.090,
/// belongs to the newer KR 6 R900-2, whose xacro has exactly those offsets.)
pub fn kr6_r900_sixx() -> Robot {
    let j = |xyz: [f64; 3], axis: [f64; 3]| JointSpec {
        origin: Isometry3::translation(xyz[0], xyz[1], xyz[2]),
        axis: nalgebra::Unit::new_normalize(Vector3::from(axis)),
    };
    let joints = [
        j([0.0, 0.0, 0.400], [0.0, 0.0, -1.0]),
        j([0.025, 0.0, 0.0], [0.0, 1.0, 0.0]),
        j([0.455, 0.0, 0.0], [0.0, 1.0, 0.0]),
        j([0.0, 0.0, 0.035], [-1.0, 0.0, 0.0]),
        j([0.420, 0.0, 0.0], [0.0, 1.0, 0.0]),
        j([0.080, 0.0, 0.0], [-1.0, 0.0, 0.0]),
    ];
    let tool0: Pose = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2),
    );
    Robot {
        name: "kr6-r900-sixx".into(),
        description: "KUKA KR 6 R900 sixx (KR AGILUS), ROS-Industrial kuka_experimental URDF"
            .into(),
        chain: SerialChain::new(joints, tool0),
        frames: crate::kinematics::ClosedFormFrames::identity(),
        home: Some(KUKA_HOME),
        opw: Some(OpwParameters {
            a1: 0.025,
            a2: -0.035,
            b: 0.0,
            c1: 0.400,
            c2: 0.455,
            c3: 0.420,
            c4: 0.080,
            offsets: KUKA_OFFSETS,
            signs: KUKA_SIGNS,
        }),
        ur: None,
        limits: [
            JointLimit::deg(-170.0, 170.0),
            JointLimit::deg(-190.0, 45.0),
            JointLimit::deg(-120.0, 156.0),
            JointLimit::deg(-185.0, 185.0),
            JointLimit::deg(-120.0, 120.0),
            JointLimit::deg(-350.0, 350.0),
        ],
        max_speed: [360.0, 300.0, 360.0, 381.0, 388.0, 615.0].map(f64::to_radians),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// KUKA home A1..A6 = 0, −90°, 90°, 0, 0, 0: upper arm vertical, forearm horizontal forward,
    /// flange facing forward (tool0 z = base x, tool0 x = base −z).
    const HOME: [f64; 6] = [0.0, -FRAC_PI_2, FRAC_PI_2, 0.0, 0.0, 0.0];

    fn check_home(r: &Robot, expect: Vector3<f64>) {
        let x = r.forward(&HOME);
        assert_relative_eq!(x.translation.vector, expect, epsilon = 1e-12);
        assert_relative_eq!(x.rotation * Vector3::z(), Vector3::x(), epsilon = 1e-12);
        assert_relative_eq!(x.rotation * Vector3::x(), -Vector3::z(), epsilon = 1e-12);
        let o = r.opw.unwrap().forward(&HOME);
        assert_relative_eq!(o.to_homogeneous(), x.to_homogeneous(), epsilon = 1e-12);
    }

    #[test]
    fn kr6_2_home_by_hand() {
        // From the ARTE DH lengths: x = a1 + |d4| + |d6| = 0.26 + 0.67 + 0.115 = 1.045 m,
        // z = d1 + a2 + a3 = 0.675 + 0.68 − 0.035 = 1.320 m (the forearm sits 35 mm below the
        // elbow axis), y = 0.
        check_home(&kr6_2(), Vector3::new(1.045, 0.0, 1.320));
    }

    #[test]
    fn kr6_r900_sixx_home_by_hand() {
        // From the URDF origins: x = 0.025 + 0.420 + 0.080 = 0.525 m,
        // z = 0.400 + 0.455 + 0.035 = 0.890 m, y = 0.
        check_home(&kr6_r900_sixx(), Vector3::new(0.525, 0.0, 0.890));
    }

    #[test]
    fn unknown_name_lists_the_known_ones() {
        let e = by_name("kr5").unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown robot model 'kr5' (known: kr6-2, kr6-r900-sixx)"
        );
        assert_eq!(by_name("kr6-2").unwrap().name, "kr6-2");
    }
}
