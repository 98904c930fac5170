//! A robot model: a serial chain for forward kinematics and the Jacobian, a closed-form OPW
//! solver for inverse kinematics where the arm has that geometry (else damped least squares on
//! the chain), joint limits and maximum joint speeds.
//!
//! Everything is sized at construction; [`Robot::forward`], [`Robot::jacobian`],
//! [`Robot::ik_all`] and [`Robot::ik_nearest`] allocate nothing.

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result, SingularityKind};
use crate::geometry::Pose;
use crate::kinematics::chain::{DOF, DlsOptions, Jacobian, Joints, SerialChain};
use crate::kinematics::opw::{Branch, IkSolutions, OpwParameters};
use crate::kinematics::ur::UrParameters;

/// Lower and upper position limit of one joint (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lowest allowed value (rad).
    pub min: f64,
    /// Highest allowed value (rad).
    pub max: f64,
}

impl JointLimit {
    /// Limits given in degrees (as data sheets give them).
    pub fn deg(min: f64, max: f64) -> Self {
        JointLimit {
            min: min.to_radians(),
            max: max.to_radians(),
        }
    }

    /// True when `v` lies within the limits (inclusive).
    pub fn contains(&self, v: f64) -> bool {
        v >= self.min && v <= self.max
    }

    /// True when the range spans more than a full turn, so a value and the value ± 2π may both
    /// be allowed.
    pub fn wraps(&self) -> bool {
        self.max - self.min > TAU
    }
}

/// Thresholds below which [`Robot::check_singularity`] reports a singular configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularityThresholds {
    /// Minimum `|sin A5|` (default `sin 2°`).
    pub wrist: f64,
    /// Minimum sine of the elbow angle (default `sin 2°`).
    pub elbow: f64,
    /// Minimum distance of the wrist centre from the A1 axis, m (default 0.02).
    pub shoulder_m: f64,
}

impl Default for SingularityThresholds {
    fn default() -> Self {
        SingularityThresholds {
            wrist: 2f64.to_radians().sin(),
            elbow: 2f64.to_radians().sin(),
            shoulder_m: 0.02,
        }
    }
}

/// A 6-axis arm model with limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Short name used on the command line (e.g. `kr6-2`).
    pub name: String,
    /// Human-readable description with the public source of the data.
    pub description: String,
    /// Chain used for forward kinematics and the Jacobian.
    pub chain: SerialChain,
    /// Closed-form parameters used for inverse kinematics, for arms of OPW geometry (parallel
    /// axes 2 and 3, spherical wrist); `None`: damped least squares on the chain
    /// ([`Robot::DLS`]) unless `ur` is given.
    pub opw: Option<OpwParameters>,
    /// Closed-form parameters of a UR-type arm (offset wrist), if the chain is one (checked
    /// against the chain where a model sets it); used when `opw` is `None`.
    pub ur: Option<UrParameters>,
    /// The constant frames around the closed form (`opw` or `ur`): the chain's flange is
    /// `base · closed_form(q) · tool` ([`crate::kinematics::closed`]); identity for a chain that
    /// is the closed form itself.
    pub frames: crate::kinematics::ClosedFormFrames,
    /// The arm's declared home posture, what a scenario's default start is nearest to
    /// (`None`: an arm from a URDF, whose zero posture is used).
    pub home: Option<Joints>,
    /// Position limits per joint.
    pub limits: [JointLimit; DOF],
    /// Maximum joint speed per joint (rad/s; NaN: unknown, a URDF continuous joint without
    /// `<limit>`, which kinematics does not need and a run refuses).
    pub max_speed: [f64; DOF],
}

impl Robot {
    /// The numeric inverse kinematics of arms without closed form: damped least squares from
    /// the current joints, tolerances 1e-10 m and rad.
    pub const DLS: DlsOptions = DlsOptions {
        max_iterations: 100,
        damping: 1e-3,
        max_step: 0.2,
        position_tolerance_m: 1e-10,
        rotation_tolerance_rad: 1e-10,
    };

    /// Flange pose in the robot base frame.
    pub fn forward(&self, q: &Joints) -> Pose {
        self.chain.forward(q)
    }

    /// Flange pose and geometric Jacobian (rows `[v; ω]`, base frame).
    pub fn jacobian(&self, q: &Joints) -> (Pose, Jacobian) {
        self.chain.jacobian(q)
    }

    /// All closed-form solutions (up to 8), joints wrapped into `(−π, π]`, limits not applied.
    /// Without a closed form: the distinct solutions damped least squares reaches from the
    /// corners of the arm's first three joints' ranges (at most 8, not all that exist).
    pub fn ik_all(&self, pose: &Pose) -> Result<IkSolutions> {
        match (&self.opw, &self.ur) {
            (Some(opw), _) => opw.inverse(&self.frames.to_arm(pose), 0.0),
            (None, Some(ur)) => ur.inverse(&self.frames.to_arm(pose), 0.0),
            (None, None) => self.dls_all(pose),
        }
    }

    /// How inverse kinematics is solved for this arm, in words.
    pub fn ik_method(&self) -> &'static str {
        match (&self.opw, &self.ur) {
            (Some(_), _) => "closed form (OPW)",
            (None, Some(_)) => "closed form (UR)",
            (None, None) => "damped least squares from several seeds",
        }
    }

    /// Seeds of [`Robot::ik_all`] without a closed form: each of joints 1–3 at a quarter and at
    /// three quarters of its range (clamped to ±π), the wrist at two points of its ranges (a
    /// wrist flip apart), 16 seeds; the first 8 distinct solutions reached, each FK-checked by
    /// the solver's own tolerance.
    fn dls_all(&self, pose: &Pose) -> Result<IkSolutions> {
        let mut out = IkSolutions::EMPTY;
        let mut last = None;
        for seed in 0..16 {
            if out.len() == IkSolutions::CAPACITY {
                break;
            }
            let corner = seed % 8;
            let flip = seed >= 8;
            let q0: Joints = std::array::from_fn(|j| {
                let l = self.limits[j];
                let (lo, hi) = (
                    l.min.max(-std::f64::consts::PI),
                    l.max.min(std::f64::consts::PI),
                );
                if j < 3 {
                    let f = if corner >> j & 1 == 1 { 0.75 } else { 0.25 };
                    lo + f * (hi - lo)
                } else {
                    let f = if flip && j == 4 { 0.2 } else { 0.5 };
                    lo + f * (hi - lo) + 0.1
                }
            });
            match self.chain.inverse_dls(pose, &q0, &Self::DLS) {
                Ok(q) => {
                    let q = q.map(crate::kinematics::opw::wrap_angle);
                    let new = out.as_slice().iter().all(|s| {
                        s.iter()
                            .zip(&q)
                            .map(|(a, b)| (a - b).abs())
                            .fold(0.0, f64::max)
                            > 1e-6
                    });
                    if new {
                        out.push(q);
                    }
                }
                Err(e) => last = Some(e),
            }
        }
        match (out.is_empty(), last) {
            (true, Some(e)) => Err(e),
            _ => Ok(out),
        }
    }

    /// The solution nearest to `current` (Euclidean distance in joint space) that respects the
    /// joint limits, trying for every joint whose range exceeds a full turn the equivalent
    /// values ± 2π as well.
    ///
    /// Errors: [`Error::OutOfReach`] when no solution exists, [`Error::JointLimit`] naming the
    /// joint of the least-violating solution when every solution leaves the limits,
    /// [`Error::InvalidValue`] for a non-finite `current`.
    pub fn ik_nearest(&self, pose: &Pose, current: &Joints) -> Result<Joints> {
        if let Some(&bad) = current.iter().find(|v| !v.is_finite()) {
            return Err(Error::InvalidValue {
                field: "current joints",
                value: bad,
                reason: "joint values must be finite",
            });
        }
        let sols = match (&self.opw, &self.ur) {
            (Some(opw), _) => {
                opw.inverse_near(&self.frames.to_arm(pose), current[0], current[3])?
            }
            (None, Some(ur)) => ur.inverse(&self.frames.to_arm(pose), current[5])?,
            (None, None) => return self.dls_nearest(pose, current),
        };
        let mut best: Option<(f64, Joints)> = None;
        // Least violation over all solutions: (amount, joint index, value, limit).
        let mut least: Option<(f64, usize, f64, f64)> = None;
        'solutions: for s in sols.as_slice() {
            let mut q = [0.0; DOF];
            for j in 0..DOF {
                match self.nearest_within(j, s[j], current[j]) {
                    Ok(v) => q[j] = v,
                    Err((v, limit)) => {
                        let amount = (v - limit).abs();
                        if least.is_none_or(|l| amount < l.0) {
                            least = Some((amount, j, v, limit));
                        }
                        continue 'solutions;
                    }
                }
            }
            let d: f64 = q.iter().zip(current).map(|(a, b)| (a - b) * (a - b)).sum();
            if best.is_none_or(|b| d < b.0) {
                best = Some((d, q));
            }
        }
        match (best, least) {
            (Some((_, q)), _) => Ok(q),
            (None, Some((_, j, value, limit))) => Err(Error::JointLimit {
                joint: j + 1,
                value,
                limit,
            }),
            (None, None) => unreachable_no_solutions(),
        }
    }

    /// Inverse kinematics for following a smooth path from `current`: the solution on
    /// `current`'s branch (arm, elbow, wrist flip) when it lies within limits and no joint moves
    /// more than 0.5 rad, else [`Robot::ik_nearest`]. Same result as `ik_nearest` away from
    /// branch switches, at about a third of the cost.
    pub fn ik_track(&self, pose: &Pose, current: &Joints) -> Result<Joints> {
        self.ik_track_next(pose, current, &mut None)
    }

    /// [`Robot::ik_track`] along a sequence of poses, each from the solution before it:
    /// `branch` carries that solution's closed-form branch (start with `None`: found from
    /// `current`), so that it is not recomputed from the joints at every pose. It is `None`
    /// again after a solution that left the branch.
    pub fn ik_track_next(
        &self,
        pose: &Pose,
        current: &Joints,
        branch: &mut Option<Branch>,
    ) -> Result<Joints> {
        let on_branch = match (&self.opw, &self.ur) {
            _ if !current.iter().all(|v| v.is_finite()) => None,
            (Some(opw), _) => {
                let b = branch.unwrap_or_else(|| opw.branch_of(current));
                opw.inverse_on(&self.frames.to_arm(pose), current, b)?
                    .map(|s| (s, Some(b)))
            }
            (None, Some(ur)) => ur
                .inverse_on_branch(&self.frames.to_arm(pose), current)?
                .map(|s| (s, None)),
            (None, None) => None,
        };
        *branch = None;
        if let Some((s, b)) = on_branch {
            let mut q = [0.0; DOF];
            let mut ok = true;
            for j in 0..DOF {
                match self.nearest_within(j, s[j], current[j]) {
                    Ok(v) if (v - current[j]).abs() <= 0.5 => q[j] = v,
                    _ => {
                        ok = false;
                        break;
                    }
                }
            }
            if ok {
                *branch = b;
                return Ok(q);
            }
        }
        self.ik_nearest(pose, current)
    }

    /// Without a closed form: damped least squares from `current` (the solution it converges
    /// to is the one on `current`'s branch, for small steps the nearest), within the limits.
    /// Where it stalls (a singularity between `current` and the pose), the nearest of the
    /// solutions reached from [`Robot::ik_all`]'s seeds.
    fn dls_nearest(&self, pose: &Pose, current: &Joints) -> Result<Joints> {
        self.dls_nearest_of(pose, current, false)
    }

    /// The solution within limits nearest to `current` among every one found: for an arm with
    /// a closed form [`Robot::ik_nearest`]; without, damped least squares from `current` and
    /// from the 16 seeds of [`Robot::ik_all`] (DLS from a far hint converges to whatever branch
    /// is downhill, not the nearest). For a one-off query (`outerloop ik --near`); a cycle
    /// tracking a path uses [`Robot::ik_nearest`], whose DLS starts from the last solution.
    pub fn ik_nearest_exhaustive(&self, pose: &Pose, current: &Joints) -> Result<Joints> {
        match (&self.opw, &self.ur) {
            (None, None) => self.dls_nearest_of(pose, current, true),
            _ => self.ik_nearest(pose, current),
        }
    }

    /// DLS from `current`, and (when it stalls, or `exhaustive`) the nearest of every
    /// solution of [`Robot::dls_all`] and that one.
    fn dls_nearest_of(&self, pose: &Pose, current: &Joints, exhaustive: bool) -> Result<Joints> {
        let within = |s: &Joints| -> Result<Joints> {
            let mut q = [0.0; DOF];
            for j in 0..DOF {
                q[j] = self
                    .nearest_within(j, s[j], current[j])
                    .map_err(|(value, limit)| Error::JointLimit {
                        joint: j + 1,
                        value,
                        limit,
                    })?;
            }
            Ok(q)
        };
        let dist =
            |q: &Joints| -> f64 { q.iter().zip(current).map(|(a, b)| (a - b) * (a - b)).sum() };
        let mut best: Option<(f64, Joints)> = None;
        let mut last = match self.chain.inverse_dls(pose, current, &Self::DLS) {
            Ok(s) => match within(&s) {
                Ok(q) if !exhaustive => return Ok(q),
                Ok(q) => {
                    best = Some((dist(&q), q));
                    None
                }
                Err(e) => Some(e),
            },
            Err(e) => Some(e),
        };
        let all = match self.dls_all(pose) {
            Ok(all) => all,
            Err(e) => return best.map(|b| b.1).ok_or(last.unwrap_or(e)),
        };
        for s in all.as_slice() {
            match within(s) {
                Ok(q) => {
                    let d = dist(&q);
                    if best.is_none_or(|b| d < b.0) {
                        best = Some((d, q));
                    }
                }
                Err(e) => last = Some(e),
            }
        }
        match (best, last) {
            (Some((_, q)), _) => Ok(q),
            (None, Some(e)) => Err(e),
            (None, None) => unreachable_no_solutions(),
        }
    }

    /// `q` with each joint on the turn (`± 2π`) that lies within its limits, nearest `q`
    /// itself; `None` if some joint has none (a solution wrapped to `(−π, π]` may be outside
    /// while its next turn is allowed and used).
    pub fn within_turns(&self, q: &Joints) -> Option<Joints> {
        let mut out = *q;
        for j in 0..DOF {
            out[j] = self.nearest_within(j, q[j], q[j]).ok()?;
        }
        Some(out)
    }

    /// Every solution of `pose` ([`Robot::ik_all`]) as listed for a person: each on the turn of
    /// each joint that lies within its limits where there is one (`true`: a wrapped −170.6° is
    /// listed as the +189.4° the limits allow), else as wrapped (`false`: outside the limits).
    /// Allocates; not for a control step.
    pub fn ik_listed(&self, pose: &Pose) -> Result<Vec<(Joints, bool)>> {
        Ok(self
            .ik_all(pose)?
            .as_slice()
            .iter()
            .map(|q| self.within_turns(q).map_or((*q, false), |w| (w, true)))
            .collect())
    }

    /// The first joint (0-based) without a known positive speed limit (a URDF continuous
    /// joint without `<limit>`), if any: kinematics needs none, a run does.
    pub fn unknown_speed_joint(&self) -> Option<usize> {
        (0..DOF).find(|&j| !(self.max_speed[j] > 0.0 && self.max_speed[j].is_finite()))
    }

    /// The smallest distance of `q` from a joint limit over the joints, rad (negative: outside).
    pub fn limit_margin(&self, q: &Joints) -> f64 {
        (0..DOF)
            .map(|j| (q[j] - self.limits[j].min).min(self.limits[j].max - q[j]))
            .fold(f64::INFINITY, f64::min)
    }

    /// The value `v + n·2π` nearest `near` within joint `j`'s limits, or the nearest value and
    /// the limit it violates.
    fn nearest_within(&self, j: usize, v: f64, near: f64) -> Result<f64, (f64, f64)> {
        let lim = self.limits[j];
        // Within half a turn the nearest turn is `v` itself: the rounding gives ±0 turns there
        // (added with its sign, so that the result is the same to the bit).
        let d = near - v;
        let base = if d.abs() < PI {
            v + 0.0f64.copysign(d)
        } else {
            v + (d / TAU).round() * TAU
        };
        if lim.contains(base) {
            return Ok(base);
        }
        // The neighbouring turns, nearer one first.
        let (first, second) = if base > near {
            (base - TAU, base + TAU)
        } else {
            (base + TAU, base - TAU)
        };
        for c in [first, second] {
            if lim.contains(c) {
                return Ok(c);
            }
        }
        let limit = if base > lim.max { lim.max } else { lim.min };
        Err((base, limit))
    }

    /// Joint-limit check: the first joint outside its limits as [`Error::JointLimit`].
    pub fn check_limits(&self, q: &Joints) -> Result<()> {
        for (j, (&v, lim)) in q.iter().zip(&self.limits).enumerate() {
            if !lim.contains(v) {
                let limit = if v > lim.max { lim.max } else { lim.min };
                return Err(Error::JointLimit {
                    joint: j + 1,
                    value: v,
                    limit,
                });
            }
        }
        Ok(())
    }

    /// Reports the first singularity (wrist, elbow, shoulder) whose distance measure falls below
    /// its threshold as [`Error::Singular`]: the closed form's measures (OPW or UR). An arm
    /// without one has no named singularities; it is reported (as a wrist singularity) where the
    /// Jacobian's smallest singular value falls below `th.wrist` times a 0.1 m lever arm.
    pub fn check_singularity(&self, q: &Joints, th: &SingularityThresholds) -> Result<()> {
        let (w, e, s) = match (&self.opw, &self.ur) {
            (Some(opw), _) => opw.singularity_measures(q),
            (None, Some(ur)) => ur.singularity_measures(q),
            (None, None) => {
                let (_, jac) = self.jacobian(q);
                let s = jac.singular_values().min();
                let threshold = th.wrist * 0.1;
                return if s < threshold {
                    Err(Error::Singular {
                        kind: SingularityKind::Wrist,
                        measure: s,
                        threshold,
                    })
                } else {
                    Ok(())
                };
            }
        };
        for (kind, measure, threshold) in [
            (SingularityKind::Wrist, w, th.wrist),
            (SingularityKind::Elbow, e, th.elbow),
            (SingularityKind::Shoulder, s, th.shoulder_m),
        ] {
            if measure < threshold {
                return Err(Error::Singular {
                    kind,
                    measure,
                    threshold,
                });
            }
        }
        Ok(())
    }
}

/// `opw.inverse` returns an error instead of an empty set, so an empty set cannot reach here;
/// answer with the reach error rather than panic should that ever change.
fn unreachable_no_solutions() -> Result<Joints> {
    Err(Error::OutOfReach {
        distance_m: f64::NAN,
        min_m: f64::NAN,
        max_m: f64::NAN,
    })
}
