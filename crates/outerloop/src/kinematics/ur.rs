//! Closed-form inverse kinematics of Universal-Robots-type arms: axes 2, 3 and 4 parallel, an
//! offset (non-spherical) wrist, described by the standard DH table that UR publishes
//!
//! ```text
//! joint   d    a    α
//!   1     d1   0    π/2
//!   2     0    a2   0
//!   3     0    a3   0
//!   4     d4   0    π/2
//!   5     d5   0   −π/2
//!   6     d6   0    0
//! ```
//!
//! with the controller's joint values the DH angles (no offsets, no sign changes). Derivation:
//! in frame 1 the offsets along the parallel axes add up to `d4`, so the wrist-2 origin
//! `p₅ = p − d6·a` satisfies `p₅ₓ·sin θ1 − p₅ᵧ·cos θ1 = d4` (two θ1); the tool axis's
//! component along `z1` is `cos θ5` (two θ5); the tool x and y axes' components along `z1` are
//! `sin θ5·cos θ6` and `−sin θ5·sin θ6` (θ6); what is left is a planar two-link arm in the plane
//! of axes 2–4 (two θ3, then θ2 and θ4). Every candidate is checked by forward kinematics
//! before it is returned. Allocation-free.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::kinematics::chain::{DOF, Joints};
use crate::kinematics::opw::{IkSolutions, wrap_angle};

/// The DH lengths of a UR-type arm (m; `a2`, `a3` negative on UR's own arms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrParameters {
    /// Base to shoulder height.
    pub d1: f64,
    /// Upper arm.
    pub a2: f64,
    /// Forearm.
    pub a3: f64,
    /// Shoulder offset (wrist 1).
    pub d4: f64,
    /// Wrist 2.
    pub d5: f64,
    /// Wrist 3 to flange.
    pub d6: f64,
}

/// Tolerance on the forward-kinematics check of each candidate, m (and rad).
const CHECK: f64 = 1e-7;

impl UrParameters {
    const ALPHA: [f64; DOF] = [
        std::f64::consts::FRAC_PI_2,
        0.0,
        0.0,
        std::f64::consts::FRAC_PI_2,
        -std::f64::consts::FRAC_PI_2,
        0.0,
    ];

    fn d(&self) -> [f64; DOF] {
        [self.d1, 0.0, 0.0, self.d4, self.d5, self.d6]
    }
    fn a(&self) -> [f64; DOF] {
        [0.0, self.a2, self.a3, 0.0, 0.0, 0.0]
    }

    /// `A_i(θ) = Rz(θ)·Tz(d_i)·Tx(a_i)·Rx(α_i)`.
    fn link(&self, i: usize, theta: f64) -> Pose {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        ) * Isometry3::from_parts(
            Translation3::new(self.a()[i], 0.0, self.d()[i]),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), Self::ALPHA[i]),
        )
    }

    /// Singularity measures for joints `q`: `(wrist, elbow, shoulder)` = (`|sin θ5|`,
    /// `|sin θ3|`, the wrist-2 origin's distance from axis 1 within the arm's plane, m — zero
    /// where the two shoulder branches meet).
    pub fn singularity_measures(&self, q: &Joints) -> (f64, f64, f64) {
        let p5 = (0..4)
            .fold(Pose::identity(), |t, i| t * self.link(i, q[i]))
            .transform_point(&nalgebra::Point3::new(0.0, 0.0, self.d5));
        (
            q[4].sin().abs(),
            q[2].sin().abs(),
            (p5.x * p5.x + p5.y * p5.y - self.d4 * self.d4)
                .max(0.0)
                .sqrt(),
        )
    }

    /// Forward kinematics of the DH table (flange = DH frame 6).
    pub fn forward(&self, q: &Joints) -> Pose {
        (0..DOF).fold(Pose::identity(), |t, i| t * self.link(i, q[i]))
    }

    /// Every solution (up to 8), joints wrapped into `(−π, π]`, limits not applied; at the wrist
    /// singularity (`sin θ5 = 0`) θ6 is taken as `q6_hint`. [`Error::OutOfReach`] when there is
    /// none.
    pub fn inverse(&self, pose: &Pose, q6_hint: f64) -> Result<IkSolutions> {
        self.solve(pose, q6_hint, None)
    }

    /// The solution on the branch of `like` (its shoulder, wrist and elbow), if the pose has
    /// one there: one candidate instead of eight, for following a smooth path.
    pub fn inverse_on_branch(&self, pose: &Pose, like: &Joints) -> Result<Option<Joints>> {
        let sols = match self.solve(pose, like[5], Some(like)) {
            Ok(s) => s,
            Err(Error::OutOfReach { .. }) => return Ok(None),
            Err(e) => return Err(e),
        };
        Ok(sols.as_slice().first().copied())
    }

    /// The solutions, or with `branch` only the one of its shoulder (θ1 nearer to it), wrist
    /// (sign of sin θ5) and elbow (sign of sin θ3).
    fn solve(&self, pose: &Pose, q6_hint: f64, branch: Option<&Joints>) -> Result<IkSolutions> {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let (n, o, a) = (m.column(0), m.column(1), m.column(2));
        let p = pose.translation.vector;
        if !(p.iter().all(|v| v.is_finite()) && m.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidValue {
                field: "pose",
                value: f64::NAN,
                reason: "pose must be finite",
            });
        }
        let p5 = p - a * self.d6;
        let reach = p5.x.hypot(p5.y);
        let mut out = IkSolutions::EMPTY;
        if reach < self.d4.abs() {
            return Err(self.out_of_reach(reach));
        }
        let psi = p5.y.atan2(p5.x);
        let phi = (self.d4 / reach).clamp(-1.0, 1.0).asin();
        let shoulders = [psi + phi, psi + std::f64::consts::PI - phi];
        let near = |t: f64, like: f64| wrap_angle(t - like).abs();
        let shoulders = pick(
            &shoulders,
            branch.map(|b| near(shoulders[0], b[0]) <= near(shoulders[1], b[0])),
        );
        for &t1 in shoulders {
            let (s1, c1) = t1.sin_cos();
            let c5 = (a.x * s1 - a.y * c1).clamp(-1.0, 1.0);
            let base5 = c5.acos();
            let wrists = [base5, -base5];
            let wrists = pick(&wrists, branch.map(|b| b[4].sin() >= 0.0));
            for &t5 in wrists {
                let s5 = t5.sin();
                let t6 = if s5.abs() < 1e-12 {
                    q6_hint
                } else {
                    let (nz, oz) = (n.x * s1 - n.y * c1, o.x * s1 - o.y * c1);
                    (-oz / s5).atan2(nz / s5)
                };
                // The planar arm of joints 2–4: T14 = A1⁻¹ · T06 · (A5·A6)⁻¹.
                let t14 = self.link(0, t1).inverse()
                    * pose
                    * (self.link(4, t5) * self.link(5, t6)).inverse();
                let (x, y) = (t14.translation.vector.x, t14.translation.vector.y);
                let c3 = (x * x + y * y - self.a2 * self.a2 - self.a3 * self.a3)
                    / (2.0 * self.a2 * self.a3);
                if c3.abs() > 1.0 + 1e-12 || c3.is_nan() {
                    continue;
                }
                let base3 = c3.clamp(-1.0, 1.0).acos();
                // The rotation of T14 is Rz(θ2 + θ3 + θ4)·Rx(α4).
                let rz = t14.rotation
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -Self::ALPHA[3]);
                let rzm = rz.to_rotation_matrix();
                let sum = rzm[(1, 0)].atan2(rzm[(0, 0)]);
                let elbows = [base3, -base3];
                let elbows = pick(&elbows, branch.map(|b| b[2].sin() >= 0.0));
                for &t3 in elbows {
                    let t2 = y.atan2(x) - (self.a3 * t3.sin()).atan2(self.a2 + self.a3 * t3.cos());
                    let t4 = sum - t2 - t3;
                    let q = [t1, t2, t3, t4, t5, t6].map(wrap_angle);
                    let f = self.forward(&q);
                    let dp = (f.translation.vector - p).norm();
                    let dr = (f.rotation.inverse() * pose.rotation).angle();
                    let duplicate = out.as_slice().iter().any(|s| {
                        s.iter()
                            .zip(&q)
                            .all(|(u, v)| wrap_angle(u - v).abs() < 1e-9)
                    });
                    if dp < CHECK && dr < CHECK && !duplicate {
                        out.push(q);
                    }
                }
            }
        }
        if out.is_empty() {
            return Err(self.out_of_reach(reach));
        }
        Ok(out)
    }

    fn out_of_reach(&self, reach: f64) -> Error {
        Error::OutOfReach {
            distance_m: reach,
            min_m: self.d4.abs(),
            max_m: self.a2.abs() + self.a3.abs() + self.d5.abs() + self.d6.abs(),
        }
    }
}

/// Both candidates of a pair, or (`first` given) only the first or only the second.
fn pick(pair: &[f64; 2], first: Option<bool>) -> &[f64] {
    match first {
        None => pair,
        Some(true) => &pair[..1],
        Some(false) => &pair[1..],
    }
}

/// UR parameters of a chain, if it is a UR-type arm in UR's DH frames (the flange frame and
/// joint zeros of [`UrParameters::forward`], as in UR's published DH tables): the flange
/// position is linear in `d1, a2, a3, d4, d5, d6` for given joint angles, so they are a
/// least-squares fit over sample postures; the result is accepted only if its forward
/// kinematics equals the chain's on 1,000 postures to 1e-9 m and 1e-9 rad and its inverse
/// returns every one of 100 postures. A chain in other frames (a base or tool frame turned
/// against UR's, joint zeros elsewhere) or of another geometry gets `None`.
pub fn detect(chain: &crate::kinematics::chain::SerialChain) -> Option<UrParameters> {
    let p = fit(chain)?;
    crate::kinematics::chain::closed_form_matches(
        chain,
        |q| p.forward(q),
        |x, q| p.inverse(x, q[5]).ok(),
    )
    .then_some(p)
}

/// The least-squares fit of [`detect`] without its check: the UR lengths that best place the
/// chain's flange origin, assuming UR's DH base and joint zeros.
pub fn fit(chain: &crate::kinematics::chain::SerialChain) -> Option<UrParameters> {
    use nalgebra::{DMatrix, DVector};
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut posture = move || -> Joints {
        std::array::from_fn(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 170f64.to_radians()
        })
    };
    let unit = UrParameters {
        d1: 0.0,
        a2: 0.0,
        a3: 0.0,
        d4: 0.0,
        d5: 0.0,
        d6: 0.0,
    };
    let n = 24;
    let mut m = DMatrix::<f64>::zeros(3 * n, 6);
    let mut y = DVector::<f64>::zeros(3 * n);
    for k in 0..n {
        let q = posture();
        // Column per parameter: where a unit of it moves the flange.
        let mut frame = Pose::identity();
        let mut cols = [Vector3::zeros(); 6];
        for i in 0..DOF {
            let turn = frame
                * Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]),
                );
            // a2, a3 act along the turned x axis; d1, d4, d5, d6 along its z axis.
            let along = if matches!(i, 1 | 2) {
                Vector3::x()
            } else {
                Vector3::z()
            };
            cols[i] = turn.rotation * along;
            frame *= unit.link(i, q[i]);
        }
        let p = chain.forward(&q).translation.vector;
        for c in 0..6 {
            for r in 0..3 {
                m[(3 * k + r, c)] = cols[c][r];
            }
        }
        for r in 0..3 {
            y[3 * k + r] = p[r];
        }
    }
    let x = m.svd(true, true).solve(&y, 1e-12).ok()?;
    Some(UrParameters {
        d1: x[0],
        a2: x[1],
        a3: x[2],
        d4: x[3],
        d5: x[4],
        d6: x[5],
    })
}
