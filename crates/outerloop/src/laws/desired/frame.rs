//! The law's object coordinates, independent of where the robot's base frame is (eqs. 17, 18).
//!
//! Eq. 18 read literally, `o_i = u_iᵀ·x_s − κ̂·s_a,i`, is a coordinate along the sensor axis
//! `u_i` *from the base frame's origin*. Placed again along the reference's axis (eq. 17), it
//! is off by `|x_s| × tilt` whenever the two axes differ (the actual orientation lagging a
//! turning reference, a limiter reshaping a command): 6–7 mm at 1.5 m and 0.3°. And when the
//! axis turns, a coordinate from the base origin changes with the turn by `u̇ᵀ·p`, so the
//! signal the predictor sees, and the errors, depend on where the robot is mounted.
//!
//! The law takes every coordinate in the *reference sensor frame of the instant* instead:
//!
//! ```text
//! c_i(p; t) = u_r,i(t)ᵀ·(p − p_r(t)) + ρ_i(t),     ρ̇_i = u_r,i(t)ᵀ·ṗ_r(t)
//! ```
//!
//! `p_r`, `u_r` the reference sensor frame's origin and axes, `ρ_i` the reference's own travel
//! along its axis `i` since the start (0 at the start). A static object keeps its coordinate
//! while the reference moves along an axis (ρ grows as the distance to it shrinks), and a
//! contour parallel to a turning reference keeps its coordinate while the axis turns (the
//! travel of a turn is perpendicular to the axis): on an arc about any centre, the same signal
//! the literal reading gives about the arc's own centre. Everything is a difference of points
//! dotted with axes, so a robot mounted elsewhere sees the same coordinates. The object point
//! is eq. 18's reading along the *actual* sensor axes `u_a` (where the sensor looked), placed
//! at the sensor's standoff along the axes it does not measure:
//! `x_s − Σ_measured u_a,i·κ̂·s_a,i + Σ_unmeasured u_a,i·standoff_i`
//! ([`crate::sensing::SensorModel::standoff_m`]: a camera's working distance, a force sensor's
//! tool tip). Where the actual axes are the reference's, the standoff does not matter; where the
//! sensor tilts by `ε`, an error `e` in it costs `ε·e`.
//!
//! The frame of an observation is the reference's at the instant `τ` nearest which the
//! object point lies across the measured axes: where the robot, lagging its reference along
//! the path, actually looked. `τ` is the nearest of the cycle instants from 0.5 s before the
//! sensing instant `t_s` to 2 cycles after it (ties keep the one nearest `t_s`: a reference at
//! rest keeps `t_s`), refined within a cycle by one Gauss–Newton step. There the coordinate is
//! stationary in `τ`, so an error of `τ` costs nothing to first order. Without it, a contour
//! point seen 0.024 rad behind on a 1 m arc read `R·(1 − cos 0.024)` = 0.29 mm inward.
//! Measured against two simpler rules on the Fig. 5 cell at 1 m/s: one Gauss–Newton step from
//! `t_s` alone jumps at the reversals, where the reference is slow and the robot still far,
//! and put eq. 6 into a limit cycle; matching the *orientation* (the instant whose axes the
//! actual ones had) is exact in a steady turn but not stationary, so the wrist's own motion
//! moved the coordinate, again a limit cycle. The search gives the literal reading's numbers
//! on every shipped arc (about the base axis, where that reading was exact).
//!
//! `ρ` is integrated along the reference at the instants the law evaluates it (the horizon of
//! every cycle), each step `ū_iᵀ·Δp_r` with `ū_i` the mean of the axis at both ends (exact on a
//! circular arc), and kept for as long as the pose history.

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::DesiredPoseLaw;
use crate::geometry::Pose;
use crate::reference::Reference;
use crate::sensing::AxisFrame;

/// Regularisation of the refining step, (m/s)²: below ≈ 1 mm/s of reference speed it shrinks.
const TRAVEL_EPS: f64 = 1e-6;
/// How far back the reference instant of an observation is looked for, s (a robot lagging its
/// reference by more is not following it).
const LAG_WINDOW_S: f64 = 0.5;
/// How many cycles ahead of the sensing instant it is looked for (a robot ahead of its
/// reference).
const LEAD_CYCLES: i64 = 2;

/// The reference's travel `ρ` along its sensor axes at the instants it was evaluated.
pub(super) struct Travel {
    points: VecDeque<(i64, Pose, [f64; 3])>,
    capacity: usize,
}

impl Travel {
    /// Room for `capacity` instants (allocated here, never in a cycle).
    pub(super) fn new(capacity: usize) -> Self {
        Travel {
            points: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// Starts over at `t_ns` with the reference sensor frame `xs` there (ρ = 0).
    pub(super) fn restart(&mut self, t_ns: i64, xs: &Pose) {
        self.points.clear();
        self.points.push_back((t_ns, *xs, [0.0; 3]));
    }

    /// The frame at `t_ns` (reference sensor frame `xs`), the instant kept if it is after the
    /// newest kept.
    pub(super) fn extend(&mut self, t_ns: i64, xs: &Pose) -> AxisFrame {
        let frame = self.frame(t_ns, xs);
        if self.points.back().is_none_or(|(t, _, _)| t_ns > *t) {
            if self.points.len() == self.capacity {
                self.points.pop_front();
            }
            self.points.push_back((t_ns, *xs, frame.rho));
        }
        frame
    }

    /// The frame at `t_ns`, the reference sensor frame being `xs` there: ρ carried from the
    /// newest kept instant not after `t_ns` (the oldest for an earlier one).
    pub(super) fn frame(&self, t_ns: i64, xs: &Pose) -> AxisFrame {
        let j = self.points.partition_point(|(t, _, _)| *t <= t_ns);
        let rho = match self.points.get(j.saturating_sub(1)) {
            Some((_, from, rho)) => carry(from, xs, rho),
            None => [0.0; 3],
        };
        AxisFrame {
            axes: xs.rotation,
            origin: xs.translation.vector,
            rho,
        }
    }
}

/// ρ carried from the frame `from` to the frame `to`: along each axis, the displacement
/// along the mean of the two axes.
fn carry(from: &Pose, to: &Pose, rho: &[f64; 3]) -> [f64; 3] {
    let d = to.translation.vector - from.translation.vector;
    std::array::from_fn(|i| {
        let (a, b) = (
            from.rotation * Vector3::ith(i, 1.0),
            to.rotation * Vector3::ith(i, 1.0),
        );
        let m = a + b;
        let n = m.norm();
        let u = if n > 1e-9 { m / n } else { b };
        rho[i] + u.dot(&d)
    })
}

/// Reference sensor poses by instant, for [`DesiredPoseLaw::observation_frame`]'s scan:
/// consecutive observations search overlapping windows of the cycle grid (a 20 ms camera on a
/// 12 ms cycle meets the same grid offset every third field, 5 cycles on), so most of a
/// window's poses were computed for an earlier observation. Direct-mapped by instant, the
/// slots allocated once; a pose is the same number whether computed now or before, so results
/// do not change (the scan was a quarter of a simulated run's time, docs in README).
pub(super) struct PoseCache {
    slots: Box<[(i64, Pose)]>,
}

impl PoseCache {
    /// Slots (a power of two): more than a scan's window at the shortest cycle in use.
    const SLOTS: usize = 1 << 10;

    pub(super) fn new() -> Self {
        PoseCache {
            slots: vec![(i64::MIN, Pose::identity()); Self::SLOTS].into_boxed_slice(),
        }
    }

    /// The pose at `t`, from the slot if it holds that instant, else `f()` kept there.
    fn get(&mut self, t: i64, f: impl FnOnce() -> Pose) -> Pose {
        let i = ((t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 54) as usize;
        let slot = &mut self.slots[i];
        if slot.0 != t || t == i64::MIN {
            *slot = (t, f());
        }
        slot.1
    }
}

impl<R: Reference> DesiredPoseLaw<R> {
    /// The reference sensor frame at `t_ns`.
    pub(super) fn reference_sensor(&self, t_ns: i64) -> Pose {
        self.poses
            .borrow_mut()
            .get(t_ns, || self.reference.pose(t_ns) * self.sensor.mount)
    }

    /// The reference instant `τ` of an observation at `t_s` of the object point `p_o` (module
    /// docs), and the frame there.
    pub(super) fn observation_frame(&self, t_s: i64, p_o: &Vector3<f64>) -> (i64, AxisFrame) {
        let h = self.cfg.cycle_ns;
        let x0 = self.reference_sensor(t_s);
        // The object point's offset from the reference sensor at `t`, across the measured axes
        // of the reference at `t_s` (along them the offset is what the sensor measures).
        let axes: [Option<Vector3<f64>>; 3] = std::array::from_fn(|i| {
            self.sensor.measured[i].then(|| x0.rotation * Vector3::ith(i, 1.0))
        });
        let across = |x: &Pose| {
            let mut w = p_o - x.translation.vector;
            for u in axes.iter().flatten() {
                w -= u * u.dot(&w);
            }
            w
        };
        // The nearest reference instant on the cycle grid around `t_s` (ties keep the one
        // nearest `t_s`, so a reference at rest keeps `t_s`).
        let back = ((LAG_WINDOW_S.min(self.cfg.history_s) * 1e9) as i64 / h).max(1);
        let (mut best, mut best_d2, mut best_x) = (t_s, across(&x0).norm_squared(), x0);
        for j in (-LEAD_CYCLES..=back).filter(|&j| j != 0) {
            let t = t_s - j * h;
            let x = self.reference_sensor(t);
            let d2 = across(&x).norm_squared();
            if d2 < best_d2 - 1e-18 {
                (best, best_d2, best_x) = (t, d2, x);
            }
        }
        if best_d2 <= 1e-18 {
            return (best, self.travel.frame(best, &best_x));
        }
        // Refined within a cycle by one Gauss–Newton step on the offset.
        let xb = self.reference_sensor(best - h);
        let v = (best_x.translation.vector - xb.translation.vector) / (h as f64 * 1e-9);
        let dt = (v.dot(&across(&best_x)) / (v.norm_squared() + TRAVEL_EPS))
            .clamp(-(h as f64) * 1e-9, h as f64 * 1e-9);
        let tau = best + (dt * 1e9).round() as i64;
        if tau == best {
            return (best, self.travel.frame(best, &best_x));
        }
        let xr = self.reference_sensor(tau);
        (tau, self.travel.frame(tau, &xr))
    }
}
