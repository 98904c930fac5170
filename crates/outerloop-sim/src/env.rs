//! Environments with ground truth over time: contours (cables) on a table around the robot base,
//! blocks to press against, moving objects.
//!
//! An environment answers two questions: *where is the sensed object* seen from a tool pose
//! (for cameras; the ground truth `x_o` of eq. 11), and *is the tool tip in contact* (for force
//! sensors: depth and outward normal).

use std::f64::consts::TAU;

use nalgebra::{Unit, Vector3};
use outerloop::Pose;

use crate::rng::SimRng;

/// A closed contour around the base axis: radius `r(φ)` as a function of the path angle `φ`, at
/// a fixed height. Periodic in φ (period 2π) so any path angle has a value.
#[derive(Debug, Clone, PartialEq)]
pub struct Contour {
    /// Height of the contour (table surface), m.
    pub z_m: f64,
    kind: ContourKind,
}

#[derive(Debug, Clone, PartialEq)]
enum ContourKind {
    /// `r(φ) = r0 + Σ a_i sin(n_i φ + p_i)` with integer `n_i` (periodic).
    Harmonics {
        r0: f64,
        terms: Vec<(f64, f64, f64)>,
    },
    /// Samples `(φ_i, r_i)` sorted by angle within one turn, Catmull-Rom interpolated.
    Table { angle: Vec<f64>, radius: Vec<f64> },
    /// Samples `(φ_i, r_i)` sorted by angle, linear between them (corners and steps).
    Polyline { angle: Vec<f64>, radius: Vec<f64> },
}

/// Shapes with corners: a triangle wave or steps around the mean radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cornered {
    /// A triangle wave of `amplitude_m` with one wavelength, log-uniform in the band.
    Triangle,
    /// Steps of `step_m` (up or down, bounded by `amplitude_m`), spaced log-uniform in the band
    /// of wavelengths; each rises over 1 mm of arc.
    Steps {
        /// Height of each step, m.
        step_m: f64,
    },
}

/// Parameters of a generated contour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContourParams {
    /// Mean radius, m.
    pub radius_m: f64,
    /// Height, m.
    pub z_m: f64,
    /// Largest radial offset from the mean radius, m.
    pub amplitude_m: f64,
    /// Shortest wavelength along the arc at the mean radius, m (smaller: steeper, rougher).
    pub min_wavelength_m: f64,
    /// Longest wavelength, m.
    pub max_wavelength_m: f64,
    /// Spectral decay: the amplitude of a component of wavelength λ scales as
    /// `(λ/λ_max)^smoothness` (0: white within the band; 2: smooth).
    pub smoothness: f64,
    /// Number of sinusoidal components.
    pub components: usize,
}

impl Contour {
    /// A contour generated from `rng` (deterministic for a seed): `components` sinusoids with
    /// wavelengths log-uniform in the band, random phases, scaled so that the largest offset over
    /// the full turn equals `amplitude_m`.
    pub fn generate(p: &ContourParams, rng: &mut SimRng) -> Self {
        let circumference = TAU * p.radius_m;
        let mut terms = Vec::with_capacity(p.components);
        for _ in 0..p.components {
            let l = p.min_wavelength_m.ln();
            let h = p.max_wavelength_m.ln();
            let lambda = rng.uniform(l, h).exp();
            // Integer harmonic number keeps the contour periodic in φ.
            let n = (circumference / lambda).round().max(1.0);
            let lambda = circumference / n;
            let a = (lambda / p.max_wavelength_m).powf(p.smoothness);
            terms.push((a, n, rng.uniform(0.0, TAU)));
        }
        let mut c = Contour {
            z_m: p.z_m,
            kind: ContourKind::Harmonics {
                r0: p.radius_m,
                terms,
            },
        };
        let peak = (0..20_000)
            .map(|i| (c.radius(i as f64 * TAU / 20_000.0) - p.radius_m).abs())
            .fold(0.0, f64::max);
        if let ContourKind::Harmonics { terms, .. } = &mut c.kind {
            let scale = if peak > 0.0 {
                p.amplitude_m / peak
            } else {
                0.0
            };
            for t in terms.iter_mut() {
                t.0 *= scale;
            }
        }
        c
    }

    /// A contour with corners (see [`Cornered`]) over one turn, deterministic for `rng`'s seed;
    /// uses the radius, height, amplitude and band of `p`.
    pub fn cornered(p: &ContourParams, shape: Cornered, rng: &mut SimRng) -> Self {
        let r0 = p.radius_m;
        let arc = |s: f64| s / r0; // arc length at the mean radius → angle
        let (lo, hi) = (p.min_wavelength_m.ln(), p.max_wavelength_m.ln());
        let (mut angle, mut radius) = (Vec::new(), Vec::new());
        match shape {
            Cornered::Triangle => {
                let lambda = rng.uniform(lo, hi).exp();
                let mut s = -std::f64::consts::PI * r0 - rng.uniform(0.0, lambda);
                let mut up = rng.uniform(0.0, 1.0) < 0.5;
                while arc(s) < std::f64::consts::PI + arc(lambda) {
                    angle.push(arc(s));
                    radius.push(r0 + if up { p.amplitude_m } else { -p.amplitude_m });
                    up = !up;
                    s += 0.5 * lambda;
                }
            }
            Cornered::Steps { step_m } => {
                let rise = 0.001;
                let mut s = -std::f64::consts::PI * r0;
                let mut level = 0.0f64;
                angle.push(arc(s));
                radius.push(r0);
                while arc(s) < std::f64::consts::PI {
                    s += rng.uniform(lo, hi).exp();
                    angle.push(arc(s));
                    radius.push(r0 + level);
                    let up = rng.uniform(0.0, 1.0) < 0.5;
                    let next = level + if up { step_m } else { -step_m };
                    level = if next.abs() > p.amplitude_m + 1e-12 {
                        level - next.signum() * step_m
                    } else {
                        next
                    };
                    angle.push(arc(s + rise));
                    radius.push(r0 + level);
                }
            }
        }
        Contour {
            z_m: p.z_m,
            kind: ContourKind::Polyline { angle, radius },
        }
    }

    /// A straight line (in the table plane) expressed as a contour: `r(φ) = d / cos(φ − φ_n)`,
    /// the line at distance `d` from the base axis with normal direction `φ_n`. Valid for
    /// `|φ − φ_n| < 90°`.
    pub fn straight(distance_m: f64, normal_angle_rad: f64, z_m: f64, span_rad: f64) -> Self {
        let n = 721;
        let angle: Vec<f64> = (0..n)
            .map(|i| normal_angle_rad - span_rad + 2.0 * span_rad * i as f64 / (n - 1) as f64)
            .collect();
        let radius = angle
            .iter()
            .map(|a| distance_m / (a - normal_angle_rad).cos())
            .collect();
        Contour {
            z_m,
            kind: ContourKind::Table { angle, radius },
        }
    }

    /// A contour from samples `(angle_rad, radius_m)`, strictly increasing in angle. Between
    /// samples the radius is Catmull-Rom interpolated; outside, the end values are held.
    pub fn from_samples(angle: Vec<f64>, radius: Vec<f64>, z_m: f64) -> Self {
        Contour {
            z_m,
            kind: ContourKind::Table { angle, radius },
        }
    }

    /// Radius of the contour at path angle `phi`, m.
    pub fn radius(&self, phi: f64) -> f64 {
        match &self.kind {
            ContourKind::Harmonics { r0, terms } => {
                r0 + terms
                    .iter()
                    .map(|&(a, n, p)| a * outerloop::trig::sin(n * phi + p))
                    .sum::<f64>()
            }
            ContourKind::Table { angle, radius } => catmull_rom(angle, radius, phi),
            ContourKind::Polyline { angle, radius } => polyline(angle, radius, phi),
        }
    }

    /// Largest `|dr/ds|` (radial slope per arc length) over `[φ0, φ1]`, sampled.
    pub fn max_slope(&self, phi0: f64, phi1: f64) -> f64 {
        let n = 10_000;
        let dphi = (phi1 - phi0) / n as f64;
        (0..n)
            .map(|i| {
                let a = phi0 + i as f64 * dphi;
                let r = self.radius(a);
                (self.radius(a + dphi) - r).abs() / (r * dphi)
            })
            .fold(0.0, f64::max)
    }

    /// The contour point at path angle `phi`.
    pub fn point(&self, phi: f64) -> Vector3<f64> {
        let r = self.radius(phi);
        Vector3::new(r * phi.cos(), r * phi.sin(), self.z_m)
    }
}

/// The interval `[x[i], x[i+1]]` holding `t`, or the value outside the samples (the end
/// values held; NaN without samples).
fn bracket(x: &[f64], y: &[f64], t: f64) -> Result<usize, f64> {
    let n = x.len();
    if n == 0 {
        return Err(f64::NAN);
    }
    if n == 1 || t <= x[0] {
        return Err(y[0]);
    }
    if t >= x[n - 1] {
        return Err(y[n - 1]);
    }
    Ok(x.partition_point(|&v| v <= t) - 1)
}

fn polyline(x: &[f64], y: &[f64], t: f64) -> f64 {
    match bracket(x, y, t) {
        Ok(i) => y[i] + (t - x[i]) / (x[i + 1] - x[i]) * (y[i + 1] - y[i]),
        Err(v) => v,
    }
}

fn catmull_rom(x: &[f64], y: &[f64], t: f64) -> f64 {
    let i = match bracket(x, y, t) {
        Ok(i) => i,
        Err(v) => return v,
    };
    let n = x.len();
    let (x1, x2) = (x[i], x[i + 1]);
    let (y1, y2) = (y[i], y[i + 1]);
    // Tangents from neighbours (one-sided at the ends), scaled to the interval.
    let m1 = if i > 0 {
        (y2 - y[i - 1]) / (x2 - x[i - 1])
    } else {
        (y2 - y1) / (x2 - x1)
    };
    let m2 = if i + 2 < n {
        (y[i + 2] - y1) / (x[i + 2] - x1)
    } else {
        (y2 - y1) / (x2 - x1)
    };
    let h = x2 - x1;
    let s = (t - x1) / h;
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * y1
        + (s3 - 2.0 * s2 + s) * h * m1
        + (-2.0 * s3 + 3.0 * s2) * y2
        + (s3 - s2) * h * m2
}

/// Most velocity changes of a conveyor.
pub const MAX_SPEED_CHANGES: usize = 8;

/// Motion of a point object over time.
// Copy and allocation-free: the conveyor's fixed list of changes (≈ 260 bytes) is the price.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Conveyor: `p(t) = p0 + ∫ v`, the belt velocity `velocity` until the first change, then
    /// each `changes[i] = (t_i, v_i)` from `t_i` on (a speed change, a stop with `v = 0`, a
    /// restart).
    Conveyor {
        /// Start position, m.
        p0: Vector3<f64>,
        /// Belt velocity, m/s.
        velocity: Vector3<f64>,
        /// Velocity changes, time-ordered; the first `n_changes` are used.
        changes: [(f64, Vector3<f64>); MAX_SPEED_CHANGES],
        /// Number of changes.
        n_changes: usize,
    },
    /// Free flight: `p(t) = p0 + v0·t + ½·g·t²`.
    Parabola {
        /// Start position, m.
        p0: Vector3<f64>,
        /// Start velocity, m/s.
        v0: Vector3<f64>,
        /// Gravity, m/s² (e.g. `[0, 0, −9.81]`).
        gravity: Vector3<f64>,
    },
    /// Oscillation: `p(t) = centre + amplitude·sin(φ(t) + phase)` with a period drifting
    /// linearly, `T(t) = T₀ + r·t`: `φ(t) = 2π ∫ dt/T = (2π/r)·ln(1 + r·t/T₀)` (`2π t/T₀` for
    /// `r = 0`).
    Oscillation {
        /// Centre, m.
        centre: Vector3<f64>,
        /// Amplitude vector, m.
        amplitude: Vector3<f64>,
        /// Period T₀ at t = 0, s.
        period_s: f64,
        /// Phase, rad.
        phase_rad: f64,
        /// Drift of the period `r`, s per s (0: a steady oscillation).
        period_drift: f64,
    },
}

impl Motion {
    /// Position at time `t` (s).
    pub fn position(&self, t: f64) -> Vector3<f64> {
        match *self {
            Motion::Conveyor {
                p0,
                velocity,
                changes,
                n_changes,
            } => {
                let (mut p, mut v, mut from) = (p0, velocity, 0.0);
                for &(at, next) in &changes[..n_changes] {
                    if t <= at {
                        break;
                    }
                    p += v * (at - from);
                    (v, from) = (next, at);
                }
                p + v * (t - from)
            }
            Motion::Parabola { p0, v0, gravity } => p0 + v0 * t + gravity * (0.5 * t * t),
            Motion::Oscillation {
                centre,
                amplitude,
                period_s,
                phase_rad,
                period_drift,
            } => {
                let phi = if period_drift.abs() < 1e-12 {
                    TAU * t / period_s
                } else {
                    TAU / period_drift * (1.0 + period_drift * t / period_s).ln()
                };
                centre + amplitude * (phi + phase_rad).sin()
            }
        }
    }
}

/// A swaying contour's shift at `t` (s): `a·sin(2πt/T)`; zero without sway.
fn sway_at(sway: Option<(Vector3<f64>, f64)>, t: f64) -> Vector3<f64> {
    sway.map_or_else(Vector3::zeros, |(a, period_s)| {
        a * (TAU * t / period_s).sin()
    })
}

/// Contact of the tool tip with the environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Penetration of the undeflected tip, m (> 0).
    pub depth_m: f64,
    /// Unit normal pointing out of the environment (the direction of the force on the tool).
    pub normal: Unit<Vector3<f64>>,
    /// Environment stiffness along the normal, N/m (`f64::INFINITY`: rigid).
    pub stiffness_n_m: f64,
}

/// Which side of a contour wall is solid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WallSide {
    /// Solid beyond the contour (`r > r(φ)`): the tool presses outwards.
    Outside,
    /// Solid inside (`r < r(φ)`): the tool presses inwards.
    Inside,
}

/// The world around the robot.
// `Moving` carries the conveyor's fixed list of changes (see [`Motion`]).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Environment {
    /// A cable on the table (seen by cameras) which may also be a wall (felt by force sensors).
    Contour {
        /// The contour.
        contour: Contour,
        /// If set, the contour is a vertical wall on that side with this stiffness (N/m).
        wall: Option<(WallSide, f64)>,
        /// The path angles (rad, from, to) over which the wall stands; elsewhere the contour is
        /// only a line to see (a contact phase within one run).
        wall_span_rad: (f64, f64),
        /// The part the contour lies on sways: the contour is shifted by `a·sin(2πt/T)`
        /// (amplitude `a`, m, base frame; period `T`, s), so it is not the same from pass to
        /// pass. `None`: it does not move.
        sway: Option<(Vector3<f64>, f64)>,
    },
    /// A block with a plane face (Fig. 4 of the paper).
    Block {
        /// A point on the face, m.
        point: Vector3<f64>,
        /// Outward unit normal of the face.
        normal: Unit<Vector3<f64>>,
        /// Stiffness, N/m (`f64::INFINITY` for rigid).
        stiffness_n_m: f64,
    },
    /// A moving point object (seen by cameras).
    Moving(Motion),
}

impl Environment {
    /// The stiffness of the surface a force sensor touches, N/m: the block's, the contour's
    /// wall's; `None` without a contact surface.
    pub fn contact_stiffness(&self) -> Option<f64> {
        match self {
            Environment::Block { stiffness_n_m, .. } => Some(*stiffness_n_m),
            Environment::Contour {
                wall: Some((_, k)), ..
            } => Some(*k),
            _ => None,
        }
    }

    /// The sensed object point seen from the tool at time `t` (s), looking `ahead_m` along the
    /// travel direction `travel` (unit, base frame; only used by contours). `None` if there is
    /// nothing to see.
    pub fn object_point(
        &self,
        t: f64,
        tool: &Pose,
        travel: &Vector3<f64>,
        ahead_m: f64,
    ) -> Option<Vector3<f64>> {
        match self {
            Environment::Contour { contour, sway, .. } => {
                let d = sway_at(*sway, t);
                let p = tool.translation.vector + travel * ahead_m - d;
                Some(contour.point(p.y.atan2(p.x)) + d)
            }
            Environment::Block { point, .. } => Some(*point),
            Environment::Moving(m) => Some(m.position(t)),
        }
    }

    /// Contact of the (undeflected) tool tip at `tip` (base frame) at time `t`.
    pub fn contact(&self, t: f64, tip: &Vector3<f64>) -> Option<Contact> {
        match self {
            Environment::Contour {
                contour,
                wall: Some((side, k)),
                wall_span_rad: (from, to),
                sway,
            } => {
                let tip = &(tip - sway_at(*sway, t));
                let phi = tip.y.atan2(tip.x);
                if phi < *from || phi > *to {
                    return None;
                }
                let r_tip = tip.xy().norm();
                let r_wall = contour.radius(phi);
                let radial = Unit::new_normalize(Vector3::new(phi.cos(), phi.sin(), 0.0));
                let (depth, normal) = match side {
                    WallSide::Outside => (r_tip - r_wall, -radial),
                    WallSide::Inside => (r_wall - r_tip, radial),
                };
                (depth > 0.0).then_some(Contact {
                    depth_m: depth,
                    normal,
                    stiffness_n_m: *k,
                })
            }
            Environment::Block {
                point,
                normal,
                stiffness_n_m,
            } => {
                let depth = (point - tip).dot(normal);
                (depth > 0.0).then_some(Contact {
                    depth_m: depth,
                    normal: *normal,
                    stiffness_n_m: *stiffness_n_m,
                })
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn params() -> ContourParams {
        ContourParams {
            radius_m: 1.0,
            z_m: 0.0,
            amplitude_m: 0.03,
            min_wavelength_m: 0.2,
            max_wavelength_m: 2.0,
            smoothness: 1.0,
            components: 6,
        }
    }

    #[test]
    fn generated_contour_is_deterministic_periodic_and_scaled() {
        let a = Contour::generate(&params(), &mut SimRng::new(7, 2));
        let b = Contour::generate(&params(), &mut SimRng::new(7, 2));
        let c = Contour::generate(&params(), &mut SimRng::new(8, 2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_relative_eq!(a.radius(0.3), a.radius(0.3 + TAU), epsilon = 1e-12);
        let peak = (0..50_000)
            .map(|i| (a.radius(i as f64 * TAU / 50_000.0) - 1.0).abs())
            .fold(0.0, f64::max);
        assert_relative_eq!(peak, 0.03, epsilon = 1e-5);
        // Steepness grows as the shortest wavelength shrinks.
        let mut rough = params();
        rough.min_wavelength_m = 0.05;
        rough.max_wavelength_m = 0.1;
        let r = Contour::generate(&rough, &mut SimRng::new(7, 2));
        assert!(r.max_slope(-1.0, 1.0) > a.max_slope(-1.0, 1.0));
    }

    #[test]
    fn cornered_contours_have_their_corners_and_steps() {
        let p = ContourParams {
            amplitude_m: 0.02,
            min_wavelength_m: 0.4,
            max_wavelength_m: 1.2,
            ..params()
        };
        let tri = Contour::cornered(&p, Cornered::Triangle, &mut SimRng::new(3, 2));
        let r: Vec<f64> = (0..4000)
            .map(|i| tri.radius(-1.0 + i as f64 * 5e-4) - 1.0)
            .collect();
        let peak = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 0.02).abs() < 1e-4, "triangle peak {peak}");
        // Piecewise linear: second differences vanish except at a few corners.
        let bends = r
            .windows(3)
            .filter(|w| (w[0] - 2.0 * w[1] + w[2]).abs() > 1e-9)
            .count();
        assert!((2..40).contains(&bends), "{bends} bends");
        let steps = Contour::cornered(
            &p,
            Cornered::Steps { step_m: 0.016 },
            &mut SimRng::new(3, 2),
        );
        let r: Vec<f64> = (0..4000)
            .map(|i| steps.radius(-1.0 + i as f64 * 5e-4) - 1.0)
            .collect();
        assert!(r.iter().all(|v| v.abs() <= 0.02 + 1e-12));
        let jumps: Vec<f64> = r
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| d.abs() > 1e-6)
            .collect();
        assert!(!jumps.is_empty() && jumps.iter().all(|d| d.abs() <= 0.016 + 1e-9));
        let other = Contour::cornered(
            &p,
            Cornered::Steps { step_m: 0.016 },
            &mut SimRng::new(4, 2),
        );
        assert_ne!(steps, other, "another seed is another instance");
    }

    #[test]
    fn straight_line_contour_is_a_line() {
        let c = Contour::straight(0.8, 0.2, 0.0, 1.0);
        for phi in [-0.5, 0.0, 0.2, 0.7, 1.1] {
            let p = c.point(phi);
            let n = Vector3::new(0.2f64.cos(), 0.2f64.sin(), 0.0);
            assert_relative_eq!(p.dot(&n), 0.8, epsilon = 1e-6);
        }
    }

    #[test]
    fn table_interpolation_hits_the_samples() {
        let c = Contour::from_samples(vec![0.0, 0.5, 1.0, 1.5], vec![1.0, 1.1, 1.0, 0.9], 0.0);
        assert_relative_eq!(c.radius(0.5), 1.1);
        assert_relative_eq!(c.radius(1.0), 1.0);
        assert_relative_eq!(c.radius(-1.0), 1.0);
        let m = c.radius(0.75);
        assert!(m > 1.0 && m < 1.1);
    }

    #[test]
    fn block_contact_depth_and_normal() {
        let e = Environment::Block {
            point: Vector3::new(0.0, 0.0, 0.3),
            normal: Vector3::z_axis(),
            stiffness_n_m: 1e5,
        };
        assert!(e.contact(0.0, &Vector3::new(1.0, 0.0, 0.31)).is_none());
        let c = e.contact(0.0, &Vector3::new(1.0, 0.0, 0.298)).unwrap();
        assert_relative_eq!(c.depth_m, 0.002, epsilon = 1e-12);
        assert_eq!(c.normal, Vector3::z_axis());
    }

    #[test]
    fn motions_follow_their_equations() {
        let g = Vector3::new(0.0, 0.0, -9.81);
        let m = Motion::Parabola {
            p0: Vector3::new(0.0, 0.0, 1.0),
            v0: Vector3::new(1.0, 0.0, 4.0),
            gravity: g,
        };
        let p = m.position(0.5);
        assert_relative_eq!(p, Vector3::new(0.5, 0.0, 1.0 + 2.0 - 0.5 * 9.81 * 0.25));
        let o = Motion::Oscillation {
            centre: Vector3::zeros(),
            amplitude: Vector3::new(0.0, 0.01, 0.0),
            period_s: 0.8,
            phase_rad: 0.0,
            period_drift: 0.0,
        };
        assert_relative_eq!(o.position(0.2).y, 0.01, epsilon = 1e-15);
        let mut c = Motion::Conveyor {
            p0: Vector3::zeros(),
            velocity: Vector3::new(0.1, 0.0, 0.0),
            changes: [(0.0, Vector3::zeros()); MAX_SPEED_CHANGES],
            n_changes: 0,
        };
        assert_relative_eq!(c.position(3.0).x, 0.3, epsilon = 1e-15);
        // Speed 0.1 → stop at 2 s → 0.3 m/s from 4 s.
        if let Motion::Conveyor {
            changes, n_changes, ..
        } = &mut c
        {
            changes[0] = (2.0, Vector3::zeros());
            changes[1] = (4.0, Vector3::new(0.3, 0.0, 0.0));
            *n_changes = 2;
        }
        assert_relative_eq!(c.position(1.0).x, 0.1, epsilon = 1e-15);
        assert_relative_eq!(c.position(3.0).x, 0.2, epsilon = 1e-15);
        assert_relative_eq!(c.position(5.0).x, 0.5, epsilon = 1e-15);
        // A period drifting from 2 s by 0.05 s/s: the phase advances by 2π per current period.
        let d = Motion::Oscillation {
            centre: Vector3::zeros(),
            amplitude: Vector3::new(0.0, 1.0, 0.0),
            period_s: 2.0,
            phase_rad: 0.0,
            period_drift: 0.05,
        };
        // φ(t) = ∫ 2π/T(τ) dτ, integrated numerically.
        let (mut phi, dt) = (0.0, 1e-4);
        for k in 0..100_000 {
            let tau = (k as f64 + 0.5) * dt;
            phi += TAU / (2.0 + 0.05 * tau) * dt;
            if (k + 1) % 25_000 == 0 {
                let t = (k + 1) as f64 * dt;
                assert_relative_eq!(d.position(t).y, phi.sin(), epsilon = 1e-6);
            }
        }
    }
}
