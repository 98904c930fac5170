//! Reference trajectories `x_r(t)` for the components no sensor measures (eqs. 7, 8).
//!
//! [`ArcSweep`] is the paper's experiment (Sect. VI): the tool turns back and forth around the
//! robot base at a constant path speed (0.2 m/s), at fixed height, its orientation turning with
//! the path angle (a tool-oriented task frame). Reversals are smooth: the path speed follows
//! `v·cos(π·τ/T_r)` through each reversal of duration `T_r`, so velocity is continuous and the
//! acceleration bounded by `π·v/T_r`. The run starts at rest in the middle of a reversal at the
//! lower end, so there is no velocity step at `t = 0`.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Pose;

/// A reference trajectory: the pose `x_r` at any instant.
pub trait Reference {
    /// Reference pose at `t_ns` (ns since the start of the run).
    fn pose(&self, t_ns: i64) -> Pose;
    /// Where along its path the reference is at `t_ns`, m: the same value at the same place
    /// on every pass (`None`: a reference without a path coordinate). What a map of a static
    /// contour is keyed by ([`crate::predict::PathMap`]).
    fn path_position(&self, _t_ns: i64) -> Option<f64> {
        None
    }
}

/// A fixed pose (eq. 7: `x_r(k) = x_a(0)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed(pub Pose);

impl Reference for Fixed {
    fn pose(&self, _t_ns: i64) -> Pose {
        self.0
    }
}

/// Back-and-forth motion on a circular arc around the base z axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcSweep {
    radius_m: f64,
    height_m: f64,
    speed_m_s: f64,
    /// Arc-length position (m, from angle 0) of the two turning points.
    s_low: f64,
    s_high: f64,
    reversal_s: f64,
    /// Orientation at path angle 0; at angle φ the orientation is `Rz(φ)·orientation0`.
    orientation0: UnitQuaternion<f64>,
}

/// Parameters of [`ArcSweep`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcSweepParams {
    /// Radius of the arc around the base axis, m.
    pub radius_m: f64,
    /// Height of the flange above the base, m.
    pub height_m: f64,
    /// Path speed outside reversals, m/s (paper: 0.2).
    pub speed_m_s: f64,
    /// Lowest and highest path angle reached, rad (the extremes of the reversals).
    pub angle_min_rad: f64,
    /// See `angle_min_rad`.
    pub angle_max_rad: f64,
    /// Duration of one reversal, s.
    pub reversal_s: f64,
    /// Flange orientation at path angle 0.
    pub orientation0: UnitQuaternion<f64>,
}

impl ArcSweep {
    /// Builds the sweep, checking that every parameter is usable.
    pub fn new(p: &ArcSweepParams) -> Result<Self> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidValue {
                    field,
                    value: v,
                    reason: "must be a positive finite number",
                })
            }
        };
        positive("radius_m", p.radius_m)?;
        positive("speed_m_s", p.speed_m_s)?;
        positive("reversal_s", p.reversal_s)?;
        if !p.height_m.is_finite() {
            return Err(Error::InvalidValue {
                field: "height_m",
                value: p.height_m,
                reason: "must be finite",
            });
        }
        // Each reversal overshoots its turning point by v·T_r/π of arc length.
        let overshoot = p.speed_m_s * p.reversal_s / PI;
        let s_low = p.angle_min_rad * p.radius_m + overshoot;
        let s_high = p.angle_max_rad * p.radius_m - overshoot;
        if s_high.partial_cmp(&s_low) != Some(std::cmp::Ordering::Greater) {
            return Err(Error::InvalidValue {
                field: "angle_max_rad",
                value: p.angle_max_rad,
                reason: "arc too short for the speed and reversal time (needs angle span > 2·v·T_r/(π·r))",
            });
        }
        Ok(ArcSweep {
            radius_m: p.radius_m,
            height_m: p.height_m,
            speed_m_s: p.speed_m_s,
            s_low,
            s_high,
            reversal_s: p.reversal_s,
            orientation0: p.orientation0,
        })
    }

    /// Period of one full back-and-forth cycle, s.
    pub fn period_s(&self) -> f64 {
        2.0 * (self.s_high - self.s_low) / self.speed_m_s + 2.0 * self.reversal_s
    }

    /// Arc length (m) and path speed (m/s) at time `t` (s).
    pub fn arc_position(&self, t: f64) -> (f64, f64) {
        let (v, tr) = (self.speed_m_s, self.reversal_s);
        let tc = (self.s_high - self.s_low) / v;
        let period = self.period_s();
        // Start at rest in the middle of the low reversal.
        let tau = (t + 0.5 * tr).rem_euclid(period);
        let w = PI / tr;
        if tau < tr {
            // Low reversal: speed −v·cos(π τ/T_r), from −v to +v.
            (self.s_low - v / w * (w * tau).sin(), -v * (w * tau).cos())
        } else if tau < tr + tc {
            (self.s_low + v * (tau - tr), v)
        } else if tau < 2.0 * tr + tc {
            let u = tau - tr - tc;
            (self.s_high + v / w * (w * u).sin(), v * (w * u).cos())
        } else {
            (self.s_high - v * (tau - 2.0 * tr - tc), -v)
        }
    }

    /// Path angle (rad) at time `t_ns`.
    pub fn angle(&self, t_ns: i64) -> f64 {
        self.arc_position(t_ns as f64 * 1e-9).0 / self.radius_m
    }

    /// Radius of the arc, m.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }
}

impl Reference for ArcSweep {
    fn pose(&self, t_ns: i64) -> Pose {
        let phi = self.angle(t_ns);
        let (s, c) = phi.sin_cos();
        Isometry3::from_parts(
            Translation3::new(self.radius_m * c, self.radius_m * s, self.height_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), phi) * self.orientation0,
        )
    }

    /// The arc length from path angle 0.
    fn path_position(&self, t_ns: i64) -> Option<f64> {
        Some(self.arc_position(t_ns as f64 * 1e-9).0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sweep() -> ArcSweep {
        ArcSweep::new(&ArcSweepParams {
            radius_m: 1.0,
            height_m: 0.5,
            speed_m_s: 0.2,
            angle_min_rad: -0.5,
            angle_max_rad: 0.5,
            reversal_s: 0.5,
            orientation0: UnitQuaternion::identity(),
        })
        .unwrap()
    }

    #[test]
    fn starts_at_rest_at_the_low_end_and_stays_within_the_angles() {
        let s = sweep();
        let (p0, v0) = s.arc_position(0.0);
        assert_relative_eq!(p0, -0.5, epsilon = 1e-12);
        assert_relative_eq!(v0, 0.0, epsilon = 1e-12);
        let mut lo = f64::MAX;
        let mut hi = f64::MIN;
        for i in 0..100_000 {
            let a = s.angle(i * 1_000_000);
            lo = lo.min(a);
            hi = hi.max(a);
        }
        assert_relative_eq!(lo, -0.5, epsilon = 1e-6);
        assert_relative_eq!(hi, 0.5, epsilon = 1e-6);
    }

    #[test]
    fn velocity_is_continuous_and_speed_is_constant_between_reversals() {
        let s = sweep();
        let dt = 1e-4;
        let mut prev = s.arc_position(0.0);
        let mut max_jump: f64 = 0.0;
        for i in 1..200_000 {
            let cur = s.arc_position(i as f64 * dt);
            max_jump = max_jump.max((cur.1 - prev.1).abs());
            // Position is the integral of the reported speed.
            assert!((cur.0 - prev.0 - 0.5 * (cur.1 + prev.1) * dt).abs() < 1e-7);
            prev = cur;
        }
        // Bounded acceleration π·v/T_r ≈ 1.26 m/s²: per 0.1 ms at most 1.3e-4 m/s.
        assert!(max_jump < 1.3e-4, "{max_jump}");
        let (_, v) = s.arc_position(2.0);
        assert_relative_eq!(v.abs(), 0.2, epsilon = 1e-12);
    }

    #[test]
    fn pose_lies_on_the_arc_with_turning_orientation() {
        let s = sweep();
        let t = 1_234_000_000;
        let x = s.pose(t);
        let phi = s.angle(t);
        assert_relative_eq!(x.translation.vector.xy().norm(), 1.0, epsilon = 1e-12);
        assert_relative_eq!(x.translation.z, 0.5);
        assert_relative_eq!(x.rotation.angle(), phi.abs(), epsilon = 1e-12);
    }

    #[test]
    fn too_short_an_arc_is_rejected_by_name() {
        let mut p = ArcSweepParams {
            radius_m: 1.0,
            height_m: 0.5,
            speed_m_s: 0.2,
            angle_min_rad: -0.01,
            angle_max_rad: 0.01,
            reversal_s: 0.5,
            orientation0: UnitQuaternion::identity(),
        };
        let e = ArcSweep::new(&p).unwrap_err();
        assert!(matches!(
            e,
            Error::InvalidValue {
                field: "angle_max_rad",
                ..
            }
        ));
        p.speed_m_s = f64::NAN;
        assert!(matches!(
            ArcSweep::new(&p).unwrap_err(),
            Error::InvalidValue {
                field: "speed_m_s",
                ..
            }
        ));
    }
}

/// Most points of a [`Profile`].
pub const MAX_PROFILE_POINTS: usize = 16;

/// A piecewise-linear profile over time of up to 16 points, constant before the first and after
/// the last: a time-varying desired sensor value `s_d(k)` (Sect. V), e.g. a force ramp. Fixed
/// size, so evaluating it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    t_ns: [i64; MAX_PROFILE_POINTS],
    v: [[f64; 6]; MAX_PROFILE_POINTS],
    len: usize,
}

impl Profile {
    /// From `(t_ns, value)` points with strictly increasing times.
    pub fn new(points: &[(i64, [f64; 6])]) -> Result<Self> {
        if points.is_empty() || points.len() > MAX_PROFILE_POINTS {
            return Err(Error::InvalidValue {
                field: "profile",
                value: points.len() as f64,
                reason: "needs 1 to 16 points",
            });
        }
        let mut p = Profile {
            t_ns: [0; MAX_PROFILE_POINTS],
            v: [[0.0; 6]; MAX_PROFILE_POINTS],
            len: points.len(),
        };
        for (i, (t, v)) in points.iter().enumerate() {
            if i > 0 && *t <= points[i - 1].0 {
                return Err(Error::InvalidValue {
                    field: "profile",
                    value: *t as f64 * 1e-9,
                    reason: "times must increase strictly",
                });
            }
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(Error::InvalidValue {
                    field: "profile",
                    value: *x,
                    reason: "values must be finite",
                });
            }
            p.t_ns[i] = *t;
            p.v[i] = *v;
        }
        Ok(p)
    }

    /// The value at `t_ns`.
    pub fn at(&self, t_ns: i64) -> [f64; 6] {
        let n = self.len;
        if t_ns <= self.t_ns[0] {
            return self.v[0];
        }
        if t_ns >= self.t_ns[n - 1] {
            return self.v[n - 1];
        }
        let i = self.t_ns[..n].partition_point(|&t| t <= t_ns);
        let (t0, t1) = (self.t_ns[i - 1], self.t_ns[i]);
        let w = (t_ns - t0) as f64 / (t1 - t0) as f64;
        std::array::from_fn(|c| self.v[i - 1][c] + w * (self.v[i][c] - self.v[i - 1][c]))
    }
}

#[cfg(test)]
mod profile_tests {
    use super::*;

    #[test]
    fn profile_interpolates_and_holds_its_ends() {
        let p = Profile::new(&[(0, [10.0; 6]), (2_000_000_000, [30.0; 6])]).unwrap();
        assert_eq!(p.at(-5)[0], 10.0);
        assert!((p.at(500_000_000)[2] - 15.0).abs() < 1e-12);
        assert_eq!(p.at(9_000_000_000)[5], 30.0);
        assert!(Profile::new(&[(1, [0.0; 6]), (1, [1.0; 6])]).is_err());
        assert!(Profile::new(&[]).is_err());
    }
}
