//! General serial chains of six revolute joints: forward kinematics, geometric Jacobian and
//! damped-least-squares inverse kinematics.
//!
//! A chain is stored URDF-style: joint `i` sits at a fixed `origin` relative to the frame of
//! link `i−1` and turns about a unit `axis` expressed in that joint frame, so
//!
//! ```text
//! X_B6(q) = Π_i ( origin_i · Rot(axis_i, q_i) ) · tip
//! ```
//!
//! Denavit–Hartenberg tables (standard convention, `T_i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i)`,
//! `θ_i = sign_i·q_i + offset_i`) are converted into this form on construction, so one FK
//! routine serves both descriptions. Nothing here allocates.

use nalgebra::{Isometry3, Matrix6, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Pose, Vec6, pose_difference};

/// Number of joints of the arms handled here (non-redundant 6-axis arms).
pub const DOF: usize = 6;

/// A joint vector (rad), in the robot controller's own joint convention.
pub type Joints = [f64; DOF];

/// A 6×6 geometric Jacobian: rows `[v; ω]` (linear velocity of the tip point, angular velocity),
/// both in the base frame, columns per joint.
pub type Jacobian = Matrix6<f64>;

/// One revolute joint: where it sits on its parent link and which way it turns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSpec {
    /// Pose of the joint frame in the parent link's frame (m).
    pub origin: Pose,
    /// Unit rotation axis in the joint frame; positive joint values turn right-handed about it.
    pub axis: Unit<Vector3<f64>>,
}

impl JointSpec {
    /// A joint at position `xyz` (m) with roll-pitch-yaw `rpy` (rad, URDF convention
    /// `R = Rz(yaw)·Ry(pitch)·Rx(roll)`) turning about `axis` (normalised here).
    ///
    /// Returns [`Error::InvalidValue`] for a zero or non-finite axis.
    pub fn urdf(xyz: [f64; 3], rpy: [f64; 3], axis: [f64; 3]) -> Result<Self> {
        let a = Vector3::from(axis);
        let n = a.norm();
        if !(n.is_finite() && n > 1e-12) {
            return Err(Error::InvalidValue {
                field: "joint axis",
                value: n,
                reason: "axis must be a finite non-zero vector",
            });
        }
        Ok(JointSpec {
            origin: Isometry3::from_parts(
                Translation3::new(xyz[0], xyz[1], xyz[2]),
                UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
            ),
            axis: Unit::new_unchecked(a / n),
        })
    }
}

/// One row of a standard Denavit–Hartenberg table plus the map from the controller's joint value
/// `q` to the DH angle: `θ = sign·q + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// Offset along the previous z axis (m).
    pub d: f64,
    /// Length along the new x axis (m).
    pub a: f64,
    /// Twist about the new x axis (rad).
    pub alpha: f64,
    /// `θ = sign·q + offset` (rad).
    pub offset: f64,
    /// `+1.0` or `−1.0`.
    pub sign: f64,
}

/// A serial chain of six revolute joints with a fixed tip (flange) frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialChain {
    joints: [JointSpec; DOF],
    tip: Pose,
}

impl SerialChain {
    /// A chain from URDF-style joints and the fixed pose of the tip in the last link.
    pub fn new(joints: [JointSpec; DOF], tip: Pose) -> Self {
        SerialChain { joints, tip }
    }

    /// A chain from a standard DH table; `tip` is appended after the last DH frame.
    pub fn from_dh(rows: &[DhRow; DOF], tip: Pose) -> Self {
        let z = Vector3::z_axis();
        let mut prev = Pose::identity(); // M_{i-1} = Tz(d)·Tx(a)·Rx(α) of the previous row
        let joints = std::array::from_fn(|i| {
            let r = rows[i];
            let origin = prev * UnitQuaternion::from_axis_angle(&z, r.offset);
            prev = dh_link(&r);
            JointSpec {
                origin,
                axis: if r.sign < 0.0 { -z } else { z },
            }
        });
        SerialChain {
            joints,
            tip: prev * tip,
        }
    }

    /// The joint descriptions.
    pub fn joints(&self) -> &[JointSpec; DOF] {
        &self.joints
    }

    /// The fixed tip frame in the last link.
    pub fn tip(&self) -> &Pose {
        &self.tip
    }

    /// Forward kinematics: the tip pose `X_BT(q)` in the base frame.
    pub fn forward(&self, q: &Joints) -> Pose {
        let mut x = Pose::identity();
        for (j, &qi) in self.joints.iter().zip(q) {
            x *= j.origin;
            x.rotation = turned(&x.rotation, &j.axis, qi);
        }
        x * self.tip
    }

    /// Tip pose and geometric Jacobian at the tip origin (rows `[v; ω]` in the base frame).
    pub fn jacobian(&self, q: &Joints) -> (Pose, Jacobian) {
        let mut x = Pose::identity();
        let mut axes = [Vector3::zeros(); DOF];
        let mut points = [Vector3::zeros(); DOF];
        for (i, (j, &qi)) in self.joints.iter().zip(q).enumerate() {
            x *= j.origin;
            axes[i] = x.rotation * j.axis.into_inner();
            points[i] = x.translation.vector;
            x.rotation = turned(&x.rotation, &j.axis, qi);
        }
        let tip = x * self.tip;
        let p = tip.translation.vector;
        let mut jac = Jacobian::zeros();
        for i in 0..DOF {
            let v = axes[i].cross(&(p - points[i]));
            let w = axes[i];
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
        }
        (tip, jac)
    }

    /// Damped-least-squares numeric inverse kinematics from the start vector `q0`:
    /// `q ← q + Jᵀ(J·Jᵀ + λ²I)⁻¹·e` with `e` the [`pose_difference`] to the target and the
    /// step length limited to `options.max_step` (rad). Bounded iterations, no allocation.
    pub fn inverse_dls(&self, target: &Pose, q0: &Joints, options: &DlsOptions) -> Result<Joints> {
        let mut q = *q0;
        let lambda2 = options.damping * options.damping;
        for _ in 0..options.max_iterations {
            let (x, jac) = self.jacobian(&q);
            let e = pose_difference(&x, target);
            if converged(&e, options) {
                return Ok(q);
            }
            let a = jac * jac.transpose() + Matrix6::identity() * lambda2;
            let Some(chol) = a.cholesky() else {
                break;
            };
            let mut dq = jac.transpose() * chol.solve(&e);
            let n = dq.amax();
            if n > options.max_step {
                dq *= options.max_step / n;
            }
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
        }
        let e = pose_difference(&self.forward(&q), target);
        if converged(&e, options) {
            return Ok(q);
        }
        Err(Error::NoConvergence {
            iterations: options.max_iterations,
            position_error_m: e.fixed_rows::<3>(0).norm(),
            rotation_error_rad: e.fixed_rows::<3>(3).norm(),
        })
    }
}

fn converged(e: &Vec6, o: &DlsOptions) -> bool {
    e.fixed_rows::<3>(0).norm() <= o.position_tolerance_m
        && e.fixed_rows::<3>(3).norm() <= o.rotation_tolerance_rad
}

/// `Tz(d)·Tx(a)·Rx(α)`: the fixed part of a standard DH transform.
fn dh_link(r: &DhRow) -> Pose {
    Isometry3::from_parts(
        Translation3::new(r.a, 0.0, r.d),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r.alpha),
    )
}

/// Settings of [`SerialChain::inverse_dls`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlsOptions {
    /// Iteration budget (default 100).
    pub max_iterations: usize,
    /// Damping λ in m-equivalent units (default 1e-3); larger is more robust near
    /// singularities, slower far from them.
    pub damping: f64,
    /// Largest joint change per iteration, rad (default 0.2).
    pub max_step: f64,
    /// Position tolerance, m (default 1e-10).
    pub position_tolerance_m: f64,
    /// Rotation tolerance, rad (default 1e-10).
    pub rotation_tolerance_rad: f64,
}

impl Default for DlsOptions {
    fn default() -> Self {
        DlsOptions {
            max_iterations: 100,
            damping: 1e-3,
            max_step: 0.2,
            position_tolerance_m: 1e-10,
            rotation_tolerance_rad: 1e-10,
        }
    }
}

/// Whether a closed form (`forward`, and `inverse` given the pose and the posture it came
/// from as a hint) is `chain`: equal forward kinematics on 1,000 seeded postures within ±170°
/// (1e-9 m, 1e-9 rad), and the first 100 of them among the inverse's solutions. How detected
/// closed-form parameters are accepted.
pub(crate) fn closed_form_matches(
    chain: &SerialChain,
    forward: impl Fn(&Joints) -> Pose,
    inverse: impl Fn(&Pose, &Joints) -> Option<crate::kinematics::opw::IkSolutions>,
) -> bool {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for k in 0..1000 {
        let q: Joints = std::array::from_fn(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 170f64.to_radians()
        });
        let (a, b) = (forward(&q), chain.forward(&q));
        if (a.translation.vector - b.translation.vector).norm() > 1e-9
            || a.rotation.angle_to(&b.rotation) > 1e-9
        {
            return false;
        }
        if k < 100 {
            let Some(sols) = inverse(&b, &q) else {
                return false;
            };
            let back = sols.as_slice().iter().any(|s| {
                s.iter()
                    .zip(&q)
                    .all(|(u, v)| (u - v).sin().abs() < 1e-6 && (u - v).cos() > 0.0)
            });
            if !back {
                return false;
            }
        }
    }
    true
}

/// `r · R(axis, angle)`, `R` the unit quaternion `(cos ½angle, axis·sin ½angle)`. About ±z
/// (every DH joint) the product is written out: each component of the quaternion product then
/// has two non-zero terms, so the result is the general product's to the bit (up to the sign
/// of zeros), at half its multiplications.
fn turned(r: &UnitQuaternion<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> UnitQuaternion<f64> {
    let (s, c) = crate::trig::sin_cos(angle / 2.0);
    if axis.x != 0.0 || axis.y != 0.0 {
        return r * UnitQuaternion::new_unchecked(Quaternion::from_parts(c, axis.into_inner() * s));
    }
    let k = axis.z * s;
    let a = r.quaternion();
    UnitQuaternion::new_unchecked(Quaternion::new(
        a.w * c - a.k * k,
        a.i * c + a.j * k,
        a.j * c - a.i * k,
        a.w * k + a.k * c,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::FRAC_PI_2;

    /// A planar two-link arm (plus four joints at the tip) whose FK is known by hand.
    fn planar() -> SerialChain {
        let z = [0.0, 0.0, 1.0];
        SerialChain::new(
            [
                JointSpec::urdf([0.0; 3], [0.0; 3], z).unwrap(),
                JointSpec::urdf([1.0, 0.0, 0.0], [0.0; 3], z).unwrap(),
                JointSpec::urdf([0.5, 0.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0]).unwrap(),
                JointSpec::urdf([0.0; 3], [0.0; 3], [0.0, 1.0, 0.0]).unwrap(),
                JointSpec::urdf([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]).unwrap(),
                JointSpec::urdf([0.0; 3], [0.0; 3], z).unwrap(),
            ],
            Pose::identity(),
        )
    }

    #[test]
    fn planar_forward_by_hand() {
        let c = planar();
        let x = c.forward(&[FRAC_PI_2, -FRAC_PI_2, 0.0, 0.0, 0.0, 0.0]);
        assert_relative_eq!(
            x.translation.vector,
            Vector3::new(0.5, 1.0, 0.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn zero_axis_is_an_error() {
        let e = JointSpec::urdf([0.0; 3], [0.0; 3], [0.0; 3]).unwrap_err();
        assert!(matches!(
            e,
            Error::InvalidValue {
                field: "joint axis",
                ..
            }
        ));
    }

    #[test]
    fn dh_single_link_matches_definition() {
        let row = DhRow {
            d: 0.3,
            a: 0.2,
            alpha: FRAC_PI_2,
            offset: 0.1,
            sign: -1.0,
        };
        let zero = DhRow {
            d: 0.0,
            a: 0.0,
            alpha: 0.0,
            offset: 0.0,
            sign: 1.0,
        };
        let c = SerialChain::from_dh(&[row, zero, zero, zero, zero, zero], Pose::identity());
        let q = 0.7;
        let theta = -q + 0.1;
        let expect = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        ) * dh_link(&row);
        let x = c.forward(&[q, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_relative_eq!(x.to_homogeneous(), expect.to_homogeneous(), epsilon = 1e-12);
    }
}
