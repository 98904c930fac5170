//! Poses, the 6-vector pose difference used as control error, interpolation and selection
//! matrices.
//!
//! Conventions (used throughout the crate):
//! - A pose is an [`Isometry3<f64>`]: `X_BT` is the pose of frame `T` in frame `B`, metres.
//! - A *pose difference* (also: twist-like 6-vector, control error Δx) is
//!   `[Δp; Δφ]` with the position difference `Δp = p_to − p_from` (m) and the rotation vector
//!   `Δφ = log(R_to · R_fromᵀ)` (rad), both expressed in the *base* frame. So
//!   `apply_difference(from, pose_difference(from, to)) == to`.
//! - Component order of every 6-vector: `x, y, z, rx, ry, rz`, matching the geometric
//!   Jacobian of [`crate::kinematics`] (linear rows first).
//! - KUKA's `A B C` angles are intrinsic Z-Y'-X'' Euler angles: `R = Rz(A)·Ry(B)·Rx(C)`.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A rigid pose `X_AB` (rotation and translation, metres).
pub type Pose = Isometry3<f64>;

/// A 6-vector of pose components `[x, y, z, rx, ry, rz]` (m, rad).
pub type Vec6 = Vector6<f64>;

/// The pose difference `[p_to − p_from; log(R_to·R_fromᵀ)]`, expressed in the base frame.
///
/// This is the control error of the paper's eq. (8) for the unsensed components
/// (`x_r − x_a`), and the quantity driven to zero by the numeric inverse kinematics.
pub fn pose_difference(from: &Pose, to: &Pose) -> Vec6 {
    let dp = to.translation.vector - from.translation.vector;
    let dr = (to.rotation * from.rotation.inverse()).scaled_axis();
    Vec6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Applies a pose difference to a pose: translation added, rotation `exp(Δφ)` applied from the
/// left (in the base frame). Inverse of [`pose_difference`].
pub fn apply_difference(pose: &Pose, delta: &Vec6) -> Pose {
    let dp = Vector3::new(delta[0], delta[1], delta[2]);
    let dr = UnitQuaternion::from_scaled_axis(Vector3::new(delta[3], delta[4], delta[5]));
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dp),
        dr * pose.rotation,
    )
}

/// Interpolates between two poses: linear in position, spherical-linear in rotation, with
/// `s = 0` giving `a` and `s = 1` giving `b` (values outside `[0, 1]` extrapolate).
pub fn interpolate(a: &Pose, b: &Pose, s: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    // Shortest arc: q and −q are the same rotation, so pick the sign of `b` nearer to `a`.
    let qa = a.rotation;
    let mut qb = b.rotation;
    if qa.coords.dot(&qb.coords) < 0.0 {
        qb = UnitQuaternion::new_unchecked(-qb.into_inner());
    }
    let rel = (qb * qa.inverse()).scaled_axis();
    let r = UnitQuaternion::from_scaled_axis(rel * s) * qa;
    Isometry3::from_parts(Translation3::from(t), r)
}

/// Builds a pose from a position (m) and KUKA `A B C` angles (rad, `R = Rz(A)·Ry(B)·Rx(C)`).
pub fn pose_from_xyz_abc(x: f64, y: f64, z: f64, a: f64, b: f64, c: f64) -> Pose {
    // nalgebra's from_euler_angles(roll, pitch, yaw) is Rz(yaw)·Ry(pitch)·Rx(roll).
    let r = Rotation3::from_euler_angles(c, b, a);
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Splits a pose into position (m) and KUKA `A B C` angles (rad), the inverse of
/// [`pose_from_xyz_abc`], with `B` in `[−π/2, π/2]`. At `B = ±90°` (gimbal lock) only `A ∓ C` is
/// defined; `C` is then reported as 0.
pub fn xyz_abc_from_pose(pose: &Pose) -> [f64; 6] {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    // R = Rz(A)·Ry(B)·Rx(C): r20 = −sin B, r00 = cos A cos B, r10 = sin A cos B,
    // r21 = cos B sin C, r22 = cos B cos C.
    let cos_b = m[(0, 0)].hypot(m[(1, 0)]);
    let b = (-m[(2, 0)]).atan2(cos_b);
    let (a, c) = if cos_b > 1e-12 {
        (m[(1, 0)].atan2(m[(0, 0)]), m[(2, 1)].atan2(m[(2, 2)]))
    } else {
        // With C = 0: r01 = −sin A, r11 = cos A for both B = +90° and B = −90°.
        ((-m[(0, 1)]).atan2(m[(1, 1)]), 0.0)
    };
    let p = pose.translation.vector;
    [p.x, p.y, p.z, a, b, c]
}

/// Which of the six pose components a sensor measures: the selection matrix `S` of the paper's
/// eq. (9), kept diagonal (a component is either sensed or follows the reference).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Selection {
    /// `measured[i]` is true when component `i` (`x, y, z, rx, ry, rz`) is sensed.
    pub measured: [bool; 6],
}

impl Selection {
    /// No component sensed: pure position control on the reference.
    pub const NONE: Selection = Selection {
        measured: [false; 6],
    };

    /// Selection of the given component indices (0..6); indices ≥ 6 are ignored.
    pub fn of(components: &[usize]) -> Self {
        let mut measured = [false; 6];
        for &i in components {
            if i < 6 {
                measured[i] = true;
            }
        }
        Selection { measured }
    }

    /// The diagonal selection matrix `S` as a 6-vector of 0/1.
    pub fn diagonal(&self) -> Vec6 {
        Vec6::from_fn(|i, _| if self.measured[i] { 1.0 } else { 0.0 })
    }

    /// Eq. (9) on 6-vectors: component `i` from `measured` where sensed, else from `other`.
    pub fn combine(&self, measured: &Vec6, other: &Vec6) -> Vec6 {
        Vec6::from_fn(|i, _| {
            if self.measured[i] {
                measured[i]
            } else {
                other[i]
            }
        })
    }

    /// Number of sensed components.
    pub fn count(&self) -> usize {
        self.measured.iter().filter(|&&m| m).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::FRAC_PI_2;

    fn sample_pose() -> Pose {
        pose_from_xyz_abc(0.4, -0.2, 1.1, 0.3, -0.7, 2.0)
    }

    #[test]
    fn difference_and_apply_are_inverse() {
        let a = sample_pose();
        let b = pose_from_xyz_abc(0.5, 0.1, 0.9, -1.2, 0.4, -2.9);
        let d = pose_difference(&a, &b);
        let b2 = apply_difference(&a, &d);
        assert_relative_eq!(b2.to_homogeneous(), b.to_homogeneous(), epsilon = 1e-12);
        assert_relative_eq!(pose_difference(&a, &a).norm(), 0.0, epsilon = 1e-15);
    }

    #[test]
    fn abc_round_trip_and_kuka_convention() {
        let p = sample_pose();
        let v = xyz_abc_from_pose(&p);
        let q = pose_from_xyz_abc(v[0], v[1], v[2], v[3], v[4], v[5]);
        assert_relative_eq!(p.to_homogeneous(), q.to_homogeneous(), epsilon = 1e-12);
        // A = 90° alone turns the x axis onto y (rotation about z).
        let r = pose_from_xyz_abc(0.0, 0.0, 0.0, FRAC_PI_2, 0.0, 0.0);
        assert_relative_eq!(r * Vector3::x(), Vector3::y(), epsilon = 1e-15);
        // B = 90° alone turns x onto −z (rotation about y).
        let r = pose_from_xyz_abc(0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0);
        assert_relative_eq!(r * Vector3::x(), -Vector3::z(), epsilon = 1e-15);
        // Gimbal lock: B = 90° reports C = 0 and puts the whole turn on A.
        let g = pose_from_xyz_abc(0.0, 0.0, 0.0, 0.4, FRAC_PI_2, 0.0);
        let v = xyz_abc_from_pose(&g);
        assert_relative_eq!(v[3], 0.4, epsilon = 1e-12);
        assert_relative_eq!(v[4], FRAC_PI_2, epsilon = 1e-12);
        assert_eq!(v[5], 0.0);
        let g2 = pose_from_xyz_abc(0.0, 0.0, 0.0, v[3], v[4], v[5]);
        assert_relative_eq!(g.to_homogeneous(), g2.to_homogeneous(), epsilon = 1e-12);
        let g = pose_from_xyz_abc(0.0, 0.0, 0.0, 0.4, -FRAC_PI_2, 0.3);
        let v = xyz_abc_from_pose(&g);
        let g2 = pose_from_xyz_abc(0.0, 0.0, 0.0, v[3], v[4], v[5]);
        assert_relative_eq!(g.to_homogeneous(), g2.to_homogeneous(), epsilon = 1e-12);
        // Intrinsic order: first A about z, then B about the new y.
        let r = pose_from_xyz_abc(0.0, 0.0, 0.0, FRAC_PI_2, FRAC_PI_2, 0.0);
        assert_relative_eq!(r * Vector3::x(), -Vector3::z(), epsilon = 1e-15);
        assert_relative_eq!(r * Vector3::z(), Vector3::y(), epsilon = 1e-15);
    }

    #[test]
    fn interpolation_endpoints_and_midpoint() {
        let a = sample_pose();
        let b = pose_from_xyz_abc(0.6, 0.0, 1.0, 0.3, -0.7, 2.0 + 1.0);
        assert_relative_eq!(
            interpolate(&a, &b, 0.0).to_homogeneous(),
            a.to_homogeneous(),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            interpolate(&a, &b, 1.0).to_homogeneous(),
            b.to_homogeneous(),
            epsilon = 1e-12
        );
        let m = interpolate(&a, &b, 0.5);
        let d1 = pose_difference(&a, &m);
        let d2 = pose_difference(&m, &b);
        assert_relative_eq!(d1, d2, epsilon = 1e-12);
    }

    #[test]
    fn interpolation_takes_the_short_way_round() {
        let a = Pose::identity();
        let b = pose_from_xyz_abc(0.0, 0.0, 0.0, 3.0, 0.0, 0.0);
        // The same rotation with the other quaternion sign must give the same path.
        let b_neg = Isometry3::from_parts(
            b.translation,
            UnitQuaternion::new_unchecked(-b.rotation.into_inner()),
        );
        let m1 = interpolate(&a, &b, 0.5);
        let m2 = interpolate(&a, &b_neg, 0.5);
        assert_relative_eq!(m1.to_homogeneous(), m2.to_homogeneous(), epsilon = 1e-12);
        assert_relative_eq!(m1.rotation.angle(), 1.5, epsilon = 1e-12);
    }

    #[test]
    fn selection_combines_components() {
        let s = Selection::of(&[1, 5, 9]);
        assert_eq!(s.count(), 2);
        let m = Vec6::repeat(1.0);
        let o = Vec6::repeat(2.0);
        let c = s.combine(&m, &o);
        assert_eq!(c, Vec6::new(2.0, 1.0, 2.0, 2.0, 2.0, 1.0));
        assert_eq!(s.diagonal(), Vec6::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0));
        assert_eq!(Selection::NONE.count(), 0);
    }
}
