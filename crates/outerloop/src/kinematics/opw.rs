//! Closed-form kinematics of ortho-parallel arms with a spherical wrist (OPW).
//!
//! Geometry and formulas after M. Brandstötter, A. Angerer, M. Hofbaur, "An Analytical Solution
//! of the Inverse Kinematics Problem of Industrial Serial Manipulators with an Ortho-parallel
//! Basis and a Spherical Wrist", Austrian Robotics Workshop 2014. The seven lengths
//! `a1, a2, b, c1, c2, c3, c4` describe the arm in its *OPW zero posture* (arm upright, all
//! frames aligned with the base, axes 1, 4, 6 along z and 2, 3, 5 along y).
//!
//! Joint conventions follow the ROS-Industrial `opw_kinematics` parameter files so that their
//! values can be copied verbatim: the model angle is `θ_i = sign_i·q_i − offset_i` for the
//! controller's joint value `q_i`.
//!
//! Why our own solver beside `rs-opw-kinematics`: its `inverse` returns a `Vec` per call, and the
//! control step must not allocate. This one writes up to eight solutions into a fixed array;
//! `benches/kinematics.rs` measures both side by side and the tests check both agree.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::kinematics::chain::{DOF, Joints};
use crate::trig;

/// The OPW parameters of an arm plus its joint-convention map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpwParameters {
    /// Shoulder offset along x in the zero posture (m).
    pub a1: f64,
    /// Elbow offset: wrist centre offset from the upper-arm line, along x (m).
    pub a2: f64,
    /// Lateral offset along y (m).
    pub b: f64,
    /// Height of the shoulder axis above the base (m).
    pub c1: f64,
    /// Upper-arm length (m).
    pub c2: f64,
    /// Forearm length, elbow axis to wrist centre (m).
    pub c3: f64,
    /// Wrist centre to flange (m).
    pub c4: f64,
    /// `θ = sign·q − offset` (rad).
    pub offsets: [f64; DOF],
    /// `±1` per joint.
    pub signs: [f64; DOF],
}

/// A branch of the inverse kinematics: front or back arm, elbow sign, wrist flipped or not
/// (with the arm's constant ψ3, so that the solves along a path do not recompute it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Branch {
    back: bool,
    elbow: f64,
    flipped: bool,
    psi3: f64,
}

/// Up to eight inverse-kinematics solutions, in a fixed array (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolutions {
    q: [Joints; 8],
    len: usize,
}

impl IkSolutions {
    /// The most solutions held.
    pub const CAPACITY: usize = 8;

    pub(crate) const EMPTY: IkSolutions = IkSolutions {
        q: [[0.0; DOF]; 8],
        len: 0,
    };

    /// The solutions found, each wrapped into `(−π, π]` per joint.
    pub fn as_slice(&self) -> &[Joints] {
        &self.q[..self.len]
    }

    /// Number of solutions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the pose has no solution.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub(crate) fn push(&mut self, q: Joints) {
        if self.len < 8 {
            self.q[self.len] = q;
            self.len += 1;
        }
    }
}

/// Wraps an angle into `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    // `rem_euclid`'s own arithmetic for |a| < 2π (nearly every call), without its `fmod`.
    let w = if (0.0..TAU).contains(&a) {
        a
    } else if a < 0.0 && a > -TAU {
        a + TAU
    } else {
        a.rem_euclid(TAU)
    };
    if w > PI { w - TAU } else { w }
}

/// Numerical slack for `acos` arguments at the boundary of the workspace.
const ACOS_SLACK: f64 = 1e-12;
/// Below this `sin θ5` the wrist is treated as exactly singular (θ4, θ6 coupled).
const WRIST_EPS: f64 = 1e-12;

impl OpwParameters {
    /// Model angles θ from controller joints q.
    pub fn to_model(&self, q: &Joints) -> Joints {
        std::array::from_fn(|i| self.signs[i] * q[i] - self.offsets[i])
    }

    /// Controller joints q from model angles θ, wrapped into `(−π, π]`.
    pub fn from_model(&self, t: &Joints) -> Joints {
        std::array::from_fn(|i| wrap_angle((t[i] + self.offsets[i]) * self.signs[i]))
    }

    fn k(&self) -> f64 {
        self.a2.hypot(self.c3)
    }

    fn psi3(&self) -> f64 {
        self.a2.atan2(self.c3)
    }

    /// Forward kinematics in closed form: flange pose for controller joints `q`.
    pub fn forward(&self, q: &Joints) -> Pose {
        let t = self.to_model(q);
        let c = self.wrist_centre_model(&t);
        let r = wrist_base_rotation(trig::sin_cos(t[0]), t[1] + t[2])
            * rz(t[3])
            * Rotation3::from_axis_angle(&Vector3::y_axis(), t[4])
            * rz(t[5]);
        let u = c + r * Vector3::new(0.0, 0.0, self.c4);
        Isometry3::from_parts(
            Translation3::from(u),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    fn wrist_centre_model(&self, t: &Joints) -> Vector3<f64> {
        let (k, psi3) = (self.k(), self.psi3());
        let cx1 = self.c2 * t[1].sin() + k * (t[1] + t[2] + psi3).sin() + self.a1;
        let cy1 = self.b;
        let cz1 = self.c2 * t[1].cos() + k * (t[1] + t[2] + psi3).cos();
        let (s1, c1) = t[0].sin_cos();
        Vector3::new(cx1 * c1 - cy1 * s1, cx1 * s1 + cy1 * c1, cz1 + self.c1)
    }

    /// Wrist centre (m, base frame) for controller joints `q`.
    pub fn wrist_centre(&self, q: &Joints) -> Vector3<f64> {
        self.wrist_centre_model(&self.to_model(q))
    }

    /// Singularity measures for controller joints `q`: `(wrist, elbow, shoulder)` =
    /// (`|sin θ5|`, `|sin(θ3 + ψ3)|`, distance of the wrist centre from the A1 axis in m).
    pub fn singularity_measures(&self, q: &Joints) -> (f64, f64, f64) {
        let t = self.to_model(q);
        let c = self.wrist_centre_model(&t);
        (
            t[4].sin().abs(),
            (t[2] + self.psi3()).sin().abs(),
            (c.x * c.x + c.y * c.y).sqrt(),
        )
    }

    /// All inverse-kinematics solutions (up to 8) for the flange pose, in controller joints
    /// wrapped into `(−π, π]`. Joint limits are not applied here.
    ///
    /// At a wrist singularity (`sin θ5 ≈ 0`) only `θ4 ± θ6` is determined; the solver then keeps
    /// A4 at `wrist_hint_q4` (controller convention, rad) and puts the rest on A6. At the
    /// shoulder singularity (the wrist centre on axis 1) any A1 reaches the pose; the solver
    /// then takes [`OpwParameters::inverse_near`]'s hint, here 0.
    ///
    /// Returns [`Error::OutOfReach`] when no solution exists and [`Error::InvalidValue`] for a
    /// non-finite pose.
    pub fn inverse(&self, pose: &Pose, wrist_hint_q4: f64) -> Result<IkSolutions> {
        self.inverse_near(pose, 0.0, wrist_hint_q4)
    }

    /// [`OpwParameters::inverse`] with a hint for A1 too (controller convention, rad), used
    /// where A1 is not determined (the shoulder singularity).
    pub fn inverse_near(
        &self,
        pose: &Pose,
        shoulder_hint_q1: f64,
        wrist_hint_q4: f64,
    ) -> Result<IkSolutions> {
        let p = self.prepare(pose, self.signs[0] * shoulder_hint_q1 - self.offsets[0])?;
        let mut out = IkSolutions::EMPTY;
        let hint4 = self.signs[3] * wrist_hint_q4 - self.offsets[3];
        // Front (s1) and back (s2) reaching arm, each elbow up and down.
        for back in [false, true] {
            for elbow in [-1.0, 1.0] {
                if let Some((t1, t2, t3)) = self.arm(&p, back, elbow, self.psi3()) {
                    let sc1 = p.sin_cos1(back, t1);
                    self.wrist(&p.rm, (t1, sc1), t2, t3, hint4, None, |q| out.push(q));
                }
            }
        }
        if out.is_empty() {
            return Err(p.out_of_reach(self));
        }
        Ok(out)
    }

    /// The one solution on the same branch (front/back arm, elbow, wrist flip) as the
    /// controller joints `like`, or `None` if that branch cannot reach the pose. About four
    /// times cheaper than [`OpwParameters::inverse`]; for following a smooth path.
    pub fn inverse_on_branch(&self, pose: &Pose, like: &Joints) -> Result<Option<Joints>> {
        self.inverse_on(pose, like, self.branch_of(like))
    }

    /// The branch (front/back arm, elbow, wrist flip) of the controller joints `q`.
    pub fn branch_of(&self, q: &Joints) -> Branch {
        let t = self.to_model(q);
        let psi3 = self.psi3();
        // Elbow: θ3 = −sgn·acos3 − ψ3 with acos3 ∈ [0, π].
        let elbow = if wrap_angle(t[2] + psi3) > 0.0 {
            -1.0
        } else {
            1.0
        };
        // Arm: the wrist centre lies in front of axis 1 (along the rotated x) on the front branch.
        let reach = self.c2 * trig::sin(t[1]) + self.k() * trig::sin(t[1] + t[2] + psi3) + self.a1;
        Branch {
            back: reach < 0.0,
            elbow,
            // Wrist: the unflipped solution has θ5 ∈ [0, π].
            flipped: wrap_angle(t[4]) < 0.0,
            psi3,
        }
    }

    /// [`OpwParameters::inverse_on_branch`] on a known `branch` ([`OpwParameters::branch_of`]
    /// `like`, or of the solution before it along a path), `like` giving the hints.
    pub fn inverse_on(&self, pose: &Pose, like: &Joints, branch: Branch) -> Result<Option<Joints>> {
        let t = self.to_model(like);
        let p = self.prepare(pose, t[0])?;
        let Some((t1, t2, t3)) = self.arm(&p, branch.back, branch.elbow, branch.psi3) else {
            return Ok(None);
        };
        let mut out = None;
        let sc1 = p.sin_cos1(branch.back, t1);
        self.wrist(&p.rm, (t1, sc1), t2, t3, t[3], Some(branch.flipped), |q| {
            out.get_or_insert(q);
        });
        Ok(out)
    }

    /// `hint_t1`: θ1 (model convention) where the wrist centre is on axis 1.
    fn prepare(&self, pose: &Pose, hint_t1: f64) -> Result<Prepared> {
        let u = pose.translation.vector;
        if !(u.iter().all(|v| v.is_finite()) && pose.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::InvalidValue {
                field: "pose",
                value: f64::NAN,
                reason: "pose must be finite",
            });
        }
        let rm = *pose.rotation.to_rotation_matrix().matrix();
        let c = u - rm.column(2) * self.c4;
        let (a1, b) = (self.a1, self.b);
        let rho2 = c.x * c.x + c.y * c.y - b * b;
        let nx1 = rho2.max(0.0).sqrt() - a1;
        let h = c.z - self.c1;
        let s1_2 = nx1 * nx1 + h * h;
        let s2_2 = (nx1 + 2.0 * a1) * (nx1 + 2.0 * a1) + h * h;
        // On axis 1 (within 1 nm) the direction of the wrist centre is undetermined.
        let on_axis = c.x * c.x + c.y * c.y < 1e-18;
        let base = if on_axis {
            hint_t1
        } else {
            trig::atan2(c.y, c.x)
        };
        // (No offset along y, the usual case: atan2(0, x > 0) is exactly 0.)
        let phi = if b == 0.0 && nx1 + a1 > 0.0 {
            0.0
        } else {
            b.atan2(nx1 + a1)
        };
        // Without a lateral offset θ1 is the wrist centre's direction (front arm) or its
        // opposite (back arm): its sine and cosine are the direction's, no `sin_cos` needed.
        let sin_cos1 = (phi == 0.0 && !on_axis).then(|| {
            let r = (c.x * c.x + c.y * c.y).sqrt();
            [(c.y / r, c.x / r), (-c.y / r, -c.x / r)]
        });
        Ok(Prepared {
            rm,
            nx1,
            h,
            s_2: [s1_2, s2_2],
            theta1: [base - phi, base + phi - PI],
            sin_cos1,
        })
    }

    /// θ1..θ3 of one arm branch, if reachable (`psi3` = [`Self::psi3`]).
    fn arm(&self, p: &Prepared, back: bool, elbow: f64, psi3: f64) -> Option<(f64, f64, f64)> {
        let (a1, c2) = (self.a1, self.c2);
        let k2 = self.a2 * self.a2 + self.c3 * self.c3;
        let k = k2.sqrt();
        let i = usize::from(back);
        let s_2 = p.s_2[i];
        let s = s_2.sqrt();
        let acos2 = clamped_acos((s_2 + c2 * c2 - k2) / (2.0 * s * c2))?;
        let acos3 = clamped_acos((s_2 - c2 * c2 - k2) / (2.0 * c2 * k))?;
        let lead = if back {
            -trig::atan2(p.nx1 + 2.0 * a1, p.h)
        } else {
            trig::atan2(p.nx1, p.h)
        };
        Some((p.theta1[i], elbow * acos2 + lead, -elbow * acos3 - psi3))
    }

    /// Emits the wrist solutions for an arm (θ1 with its sine and cosine): both flips, or only
    /// `only_flipped`'s.
    #[allow(clippy::too_many_arguments)]
    fn wrist(
        &self,
        rm: &Matrix3<f64>,
        (t1, sin_cos1): (f64, (f64, f64)),
        t2: f64,
        t3: f64,
        hint4: f64,
        only_flipped: Option<bool>,
        mut emit: impl FnMut(Joints),
    ) {
        let r0c = wrist_base_rotation(sin_cos1, t2 + t3);
        let rce = r0c.matrix().transpose() * rm;
        // (Entries of a rotation: no overflow for `hypot` to guard against.)
        let s5 = (rce[(0, 2)] * rce[(0, 2)] + rce[(1, 2)] * rce[(1, 2)]).sqrt();
        let c5 = rce[(2, 2)];
        if s5 > WRIST_EPS {
            let t5 = trig::atan2(s5, c5);
            let t4 = trig::atan2(rce[(1, 2)], rce[(0, 2)]);
            let t6 = trig::atan2(rce[(2, 1)], -rce[(2, 0)]);
            if only_flipped != Some(true) {
                emit(self.from_model(&[t1, t2, t3, t4, t5, t6]));
            }
            if only_flipped != Some(false) {
                emit(self.from_model(&[t1, t2, t3, t4 + PI, -t5, t6 + PI]));
            }
        } else {
            // Rz(θ4)·Ry(0 or π)·Rz(θ6): only θ4 + θ6 (θ5 = 0) or θ6 − θ4 (θ5 = π) is defined.
            let t4 = hint4;
            if c5 > 0.0 {
                let sum = rce[(1, 0)].atan2(rce[(0, 0)]);
                emit(self.from_model(&[t1, t2, t3, t4, 0.0, sum - t4]));
            } else {
                let diff = rce[(1, 0)].atan2(-rce[(0, 0)]);
                emit(self.from_model(&[t1, t2, t3, t4, PI, diff + t4]));
            }
        }
    }
}

/// Quantities of one pose shared by every branch.
struct Prepared {
    rm: Matrix3<f64>,
    nx1: f64,
    h: f64,
    /// Squared shoulder-to-wrist distances of the front and back arm.
    s_2: [f64; 2],
    /// θ1 of the front and back arm.
    theta1: [f64; 2],
    /// Their sines and cosines where known without computing them.
    sin_cos1: Option<[(f64, f64); 2]>,
}

impl Prepared {
    /// `(sin θ1, cos θ1)` of the front or `back` arm, whose θ1 is `t1`.
    fn sin_cos1(&self, back: bool, t1: f64) -> (f64, f64) {
        self.sin_cos1
            .map_or_else(|| trig::sin_cos(t1), |sc| sc[usize::from(back)])
    }

    fn out_of_reach(&self, opw: &OpwParameters) -> Error {
        let k = opw.k();
        Error::OutOfReach {
            distance_m: self.s_2[0].min(self.s_2[1]).sqrt(),
            min_m: (opw.c2 - k).abs(),
            max_m: opw.c2 + k,
        }
    }
}

fn rz(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), a)
}

/// `Rz(θ1)·Ry(θ2 + θ3)` from `(sin θ1, cos θ1)`: orientation of the wrist base in the OPW
/// model, written out (its zeros and one exact, at a third of the general product's cost).
fn wrist_base_rotation((s1, c1): (f64, f64), t23: f64) -> Rotation3<f64> {
    let (s, c) = trig::sin_cos(t23);
    #[rustfmt::skip]
    let m = Matrix3::new(
        c1 * c, -s1, c1 * s,
        s1 * c, c1, s1 * s,
        -s, 0.0, c,
    );
    Rotation3::from_matrix_unchecked(m)
}

fn clamped_acos(x: f64) -> Option<f64> {
    if !x.is_finite() || x.abs() > 1.0 + ACOS_SLACK {
        None
    } else {
        Some(x.clamp(-1.0, 1.0).acos())
    }
}

/// OPW parameters of a chain, if it is an OPW arm: found from the chain alone (a URDF's joints),
/// then checked. Joint offsets of axes 1–5 are searched among multiples of 90°, A6's offset is
/// any angle (it absorbs a tool frame turned about the flange axis); signs are ±1.
///
/// Method: the wrist centre — where axes 4 and 5 meet — is, for the right signs and offsets
/// of A1–A3, linear in `a1, a2, b, c1, c2, c3` (`c3·sin φ + a2·cos φ` and `c3·cos φ − a2·sin φ`
/// with `φ = θ2 + θ3`), so each of the 512 candidates is a least-squares fit over sample
/// postures and the one that fits exactly wins. With the arm fixed, the wrist's signs and
/// offsets are the candidates for which the chain's flange orientation is the OPW orientation
/// turned by one constant angle about the flange axis; `c4` is the flange's distance from the
/// wrist centre along that axis. The result is accepted only if its forward kinematics equals
/// the chain's on 1,000 postures to 1e-9 m and 1e-9 rad and its inverse returns every one of
/// 100 postures; otherwise `None` (an offset wrist, a tool offset off the flange axis, axes
/// that are not ortho-parallel).
pub fn detect(chain: &crate::kinematics::chain::SerialChain) -> Option<OpwParameters> {
    let samples = wrist_samples(chain)?;
    // Several arm fits can be exact (mirrored signs and offsets that put the wrist centre in
    // the same places, e.g. 16 on a KR 120 from `base_link`), their residuals apart by
    // rounding only: each is tried, in the order of their residuals, until one has a wrist.
    fit_arm(&samples)
        .into_iter()
        .find_map(|arm| fit_wrist(chain, &samples, arm))
}

/// A sample posture, the wrist centre there and the chain's flange pose.
type WristSample = (Joints, Vector3<f64>, Pose);

/// The chain's wrist centre (where axes 4 and 5 meet) and flange at 24 deterministic postures
/// within ±170° (None where axes 4 and 5 do not meet).
fn wrist_samples(chain: &crate::kinematics::chain::SerialChain) -> Option<Vec<WristSample>> {
    // Deterministic sample postures (a small LCG), within ±170°.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut posture = || -> Joints {
        std::array::from_fn(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 170f64.to_radians()
        })
    };
    let frames = |q: &Joints| {
        let mut x = Pose::identity();
        let mut axes = [(Vector3::zeros(), Vector3::zeros()); DOF];
        for (i, j) in chain.joints().iter().enumerate() {
            x *= j.origin;
            axes[i] = (x.translation.vector, x.rotation * j.axis.into_inner());
            x *= UnitQuaternion::from_axis_angle(&j.axis, q[i]);
        }
        (axes, x * chain.tip())
    };
    // Where axes 4 and 5 meet (None if they do not).
    let wrist = |axes: &[(Vector3<f64>, Vector3<f64>); DOF]| -> Option<Vector3<f64>> {
        let ((p, u), (r, v)) = (axes[3], axes[4]);
        let w = p - r;
        let (a, b, c, d, e) = (u.dot(&u), u.dot(&v), v.dot(&v), u.dot(&w), v.dot(&w));
        let den = a * c - b * b;
        if den.abs() < 1e-12 {
            return None;
        }
        let (s, t) = ((b * e - c * d) / den, (a * e - b * d) / den);
        let (x, y) = (p + u * s, r + v * t);
        ((x - y).norm() < 1e-9).then_some((x + y) * 0.5)
    };
    (0..24)
        .map(|_| {
            let q = posture();
            let (axes, tip) = frames(&q);
            wrist(&axes).map(|c| (q, c, tip))
        })
        .collect::<Option<_>>()
}

/// Stage 1: the signs and offsets of A1–A3 and the six lengths that put the wrist centre of
/// every sample where the chain has it, by least squares over every quarter-turn offset and
/// sign; every exact fit (residual ≤ 1e-9 m), the smallest residual first.
fn fit_arm(samples: &[WristSample]) -> Vec<OpwParameters> {
    use nalgebra::{DMatrix, DVector};
    let quarter = [0.0, PI / 2.0, PI, -PI / 2.0];
    let signs2 = [1.0, -1.0];
    // (residual, signs, offsets, lengths) of the exact arm candidates.
    type Arm = (f64, [f64; 3], [f64; 3], [f64; 6]);
    let mut exact: Vec<Arm> = Vec::new();
    for s1 in signs2 {
        for s2 in signs2 {
            for s3 in signs2 {
                for o1 in quarter {
                    for o2 in quarter {
                        for o3 in quarter {
                            let n = samples.len();
                            let mut m = DMatrix::<f64>::zeros(3 * n, 6);
                            let mut y = DVector::<f64>::zeros(3 * n);
                            for (k, (q, c, _)) in samples.iter().enumerate() {
                                let t1 = s1 * q[0] - o1;
                                let t2 = s2 * q[1] - o2;
                                let phi = t2 + s3 * q[2] - o3;
                                let (sn1, cs1) = t1.sin_cos();
                                // cx1 = a1 + c2 sin t2 + c3 sin φ + a2 cos φ; cy1 = b;
                                // world = (cx1 cs1 − b sn1, cx1 sn1 + b cs1, c1 + c2 cos t2 + c3 cos φ − a2 sin φ)
                                // unknowns [a1, a2, b, c1, c2, c3]
                                let rx = [1.0, phi.cos(), 0.0, 0.0, t2.sin(), phi.sin()];
                                for u in 0..6 {
                                    m[(3 * k, u)] = rx[u] * cs1;
                                    m[(3 * k + 1, u)] = rx[u] * sn1;
                                }
                                m[(3 * k, 2)] = -sn1;
                                m[(3 * k + 1, 2)] = cs1;
                                m[(3 * k + 2, 1)] = -phi.sin();
                                m[(3 * k + 2, 3)] = 1.0;
                                m[(3 * k + 2, 4)] = t2.cos();
                                m[(3 * k + 2, 5)] = phi.cos();
                                y[3 * k] = c.x;
                                y[3 * k + 1] = c.y;
                                y[3 * k + 2] = c.z;
                            }
                            let Ok(x) = m.clone().svd(true, true).solve(&y, 1e-12) else {
                                continue;
                            };
                            let r = (&m * &x - &y).norm() / (n as f64).sqrt();
                            if r <= 1e-9 {
                                exact.push((
                                    r,
                                    [s1, s2, s3],
                                    [o1, o2, o3],
                                    std::array::from_fn(|i| x[i]),
                                ));
                            }
                        }
                    }
                }
            }
        }
    }
    // Stable: equal residuals keep the loop's order (the one the single best fit had).
    exact.sort_by(|a, b| a.0.total_cmp(&b.0));
    exact
        .into_iter()
        .map(|(_, s123, o123, l)| OpwParameters {
            a1: l[0],
            a2: l[1],
            b: l[2],
            c1: l[3],
            c2: l[4],
            c3: l[5],
            c4: 0.0,
            offsets: [o123[0], o123[1], o123[2], 0.0, 0.0, 0.0],
            signs: [s123[0], s123[1], s123[2], 1.0, 1.0, 1.0],
        })
        .collect()
}

/// Stage 2: the wrist's signs and offsets (A4–A6) and `c4`, the chain's flange being the OPW
/// flange turned about its z axis; the parameters whose closed form matches the chain.
fn fit_wrist(
    chain: &crate::kinematics::chain::SerialChain,
    samples: &[WristSample],
    arm: OpwParameters,
) -> Option<OpwParameters> {
    let quarter = [0.0, PI / 2.0, PI, -PI / 2.0];
    let signs2 = [1.0, -1.0];
    for s4 in signs2 {
        for s5 in signs2 {
            for s6 in signs2 {
                for o4 in quarter {
                    for o5 in quarter {
                        let mut p = arm;
                        p.signs[3..].copy_from_slice(&[s4, s5, s6]);
                        p.offsets[3] = o4;
                        p.offsets[4] = o5;
                        let mut beta = None;
                        let mut c4 = None;
                        let ok = samples.iter().all(|(q, c, tip)| {
                            let t = p.to_model(q);
                            let r = wrist_base_rotation(trig::sin_cos(t[0]), t[1] + t[2])
                                * rz(t[3])
                                * Rotation3::from_axis_angle(&Vector3::y_axis(), t[4])
                                * rz(t[5]);
                            let rel = r.inverse() * tip.rotation.to_rotation_matrix();
                            let m = rel.matrix();
                            // A turn about z only.
                            if (m[(2, 2)] - 1.0).abs() > 1e-9 {
                                return false;
                            }
                            let b = m[(1, 0)].atan2(m[(0, 0)]);
                            let d = r.inverse() * (tip.translation.vector - c);
                            if d.x.hypot(d.y) > 1e-9 {
                                return false;
                            }
                            let same = |v: &mut Option<f64>, x: f64, wrap: bool| {
                                let e = v.map_or(0.0, |v0| {
                                    let d = x - v0;
                                    if wrap { d.sin().atan2(d.cos()) } else { d }
                                });
                                v.get_or_insert(x);
                                e.abs() < 1e-9
                            };
                            same(&mut beta, b, true) && same(&mut c4, d.z, false)
                        });
                        if !ok {
                            continue;
                        }
                        let (Some(b), Some(c4)) = (beta, c4) else {
                            continue;
                        };
                        p.offsets[5] = -b;
                        p.c4 = c4;
                        if crate::kinematics::chain::closed_form_matches(
                            chain,
                            |q| p.forward(q),
                            |x, q| p.inverse(x, q[3]).ok(),
                        ) {
                            return Some(p);
                        }
                    }
                }
            }
        }
    }
    None
}
