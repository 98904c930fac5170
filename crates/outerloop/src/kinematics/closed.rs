//! Closed forms behind constant frames: a chain is factored as a fixed base transform × a
//! closed-form arm (OPW or UR) × a fixed tool transform, so a URDF whose base is turned, tilted
//! or offset (a robot on a wall, a `base_link` turned π from the DH base) or whose tool frame
//! is offset, tilted or written with rounded constants (`rpy="3.1415926 -1.570796 0"`) still
//! gets its closed form.
//!
//! The factoring needs no tolerance on the constants: the base frame is built from the chain
//! itself — its origin on axis 1, z along axis 1, x along `axis 2 × axis 1` at the zero posture
//! — and the tool frame is whatever stands between joint 6's frame (turned so that z is axis 6)
//! and the chain's tip. The arm between is then searched as before (quarter-turn joint offsets,
//! signs), and the whole is accepted only if the composed closed form equals the chain's forward
//! kinematics on 1,000 postures to 1e-9 and its inverse returns 100 of them.

use nalgebra::{Rotation3, Unit, UnitQuaternion, Vector3};

use crate::geometry::Pose;
use crate::kinematics::chain::{JointSpec, SerialChain};
use crate::kinematics::opw::OpwParameters;
use crate::kinematics::ur::UrParameters;

/// Constant frames around a closed form: the chain's flange is `base · closed_form(q) · tool`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedFormFrames {
    /// The closed form's base in the chain's base frame.
    pub base: Pose,
    /// The chain's flange in the closed form's flange frame.
    pub tool: Pose,
    identity: bool,
}

impl ClosedFormFrames {
    /// No frames: the closed form is the chain.
    pub fn identity() -> Self {
        ClosedFormFrames {
            base: Pose::identity(),
            tool: Pose::identity(),
            identity: true,
        }
    }

    /// Frames `base` and `tool`.
    pub fn new(base: Pose, tool: Pose) -> Self {
        ClosedFormFrames {
            base,
            tool,
            identity: false,
        }
    }

    /// Whether there are none.
    pub fn is_identity(&self) -> bool {
        self.identity
    }

    /// A flange pose of the chain as the closed form's flange pose (unchanged without frames).
    pub fn to_arm(&self, pose: &Pose) -> Pose {
        if self.identity {
            *pose
        } else {
            self.base.inverse() * pose * self.tool.inverse()
        }
    }

    /// A closed form's flange pose as the chain's.
    pub fn from_arm(&self, pose: &Pose) -> Pose {
        if self.identity {
            *pose
        } else {
            self.base * pose * self.tool
        }
    }
}

/// The closed form of a chain, if it has one, and the frames around it: OPW or UR on the chain
/// as it is, else on the chain factored behind its base and tool frames.
pub fn detect(
    chain: &SerialChain,
) -> (
    Option<OpwParameters>,
    Option<UrParameters>,
    ClosedFormFrames,
) {
    if let Some(p) = crate::kinematics::opw::detect(chain) {
        return (Some(p), None, ClosedFormFrames::identity());
    }
    if let Some(p) = crate::kinematics::ur::detect(chain) {
        return (None, Some(p), ClosedFormFrames::identity());
    }
    let Some((core, frames)) = factor(chain) else {
        return (None, None, ClosedFormFrames::identity());
    };
    let matches = |fwd: &dyn Fn(&crate::kinematics::Joints) -> Pose,
                   inv: &dyn Fn(
        &Pose,
        &crate::kinematics::Joints,
    ) -> Option<crate::kinematics::IkSolutions>| {
        crate::kinematics::chain::closed_form_matches(
            chain,
            |q| frames.from_arm(&fwd(q)),
            |x, q| inv(&frames.to_arm(x), q),
        )
    };
    if let Some(p) = crate::kinematics::opw::detect(&core)
        && matches(&|q| p.forward(q), &|x, q| p.inverse(x, q[3]).ok())
    {
        return (Some(p), None, frames);
    }
    // UR: its DH base may be turned by quarter turns about axis 1 against the one built here
    // (a `base_link` is turned π from it); the lengths are fitted on the flange origin (joint
    // 6's frame), the tool frame then follows from one posture and the whole is checked.
    for k in 0..4 {
        let turn = Pose::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                k as f64 * std::f64::consts::FRAC_PI_2,
            ),
        );
        let base = frames.base * turn;
        let mut joints = *core.joints();
        joints[0].origin = base.inverse() * chain.joints()[0].origin;
        let at_joint6 = SerialChain::new(joints, Pose::identity());
        let Some(p) = crate::kinematics::ur::fit(&at_joint6) else {
            continue;
        };
        let q0 = [0.3, -1.1, 0.9, -0.7, 1.2, 0.4];
        let tool = (base * p.forward(&q0)).inverse() * chain.forward(&q0);
        let f = ClosedFormFrames::new(base, tool);
        if crate::kinematics::chain::closed_form_matches(
            chain,
            |q| f.from_arm(&p.forward(q)),
            |x, q| p.inverse(&f.to_arm(x), q[5]).ok(),
        ) {
            return (None, Some(p), f);
        }
    }
    (None, None, ClosedFormFrames::identity())
}

/// The chain between its base frame and its tool frame, and those frames (see the module docs).
fn factor(chain: &SerialChain) -> Option<(SerialChain, ClosedFormFrames)> {
    let j = chain.joints();
    let o1 = j[0].origin;
    let u1 = o1.rotation * j[0].axis.into_inner();
    let u2 = (o1 * j[1].origin).rotation * j[1].axis.into_inner();
    let x = u2.cross(&u1);
    if x.norm() < 1e-9 {
        return None;
    }
    let x = x.normalize();
    let y = u1.cross(&x);
    let r = Rotation3::from_basis_unchecked(&[x, y, u1]);
    let base = Pose::from_parts(o1.translation, UnitQuaternion::from_rotation_matrix(&r));
    let mut joints = *j;
    joints[0] = JointSpec {
        origin: base.inverse() * o1,
        axis: j[0].axis,
    };
    // Joint 6's frame turned so that its z is axis 6.
    let a6: Unit<Vector3<f64>> = j[5].axis;
    let turn =
        UnitQuaternion::rotation_between(&Vector3::z(), &a6.into_inner()).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
    let flange = Pose::from_parts(nalgebra::Translation3::identity(), turn);
    let tool = flange.inverse() * chain.tip();
    Some((
        SerialChain::new(joints, flange),
        ClosedFormFrames::new(base, tool),
    ))
}
