//! Safety of the commanded joint stream, independent of the robot protocol: joint limits, a
//! workspace box, a cap on the total correction relative to the start pose (as KUKA's
//! AXISCORRMON), a cap per cycle, velocity and acceleration limits (the command stays C¹ in
//! position and its acceleration bounded), and a sensor watchdog.
//!
//! Every decision is returned with its cause so that the caller logs it; nothing is limited
//! silently. A violation of a hard limit (non-finite value, joint limit, workspace, total
//! correction) *stops*: from then on the output brakes each joint to rest at the acceleration
//! limit, without reversing, and stays there.

use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints, Robot};

/// A 1-D velocity- and acceleration-limited tracker (time-optimal braking), stepped once a cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tracker {
    /// Position.
    pub x: f64,
    /// Velocity.
    pub v: f64,
}

impl Tracker {
    /// At rest at `x`.
    pub fn at(x: f64) -> Self {
        Tracker { x, v: 0.0 }
    }

    /// Moves towards `target` for `dt` with `|v| ≤ max_speed`, `|a| ≤ max_accel`.
    pub fn step(&mut self, target: f64, max_speed: f64, max_accel: f64, dt: f64) {
        let e = target - self.x;
        let a_step = max_accel * dt;
        // Close enough to arrive this step, within both limits.
        if e.abs() <= (0.5 * a_step * dt).min(max_speed * dt) && self.v.abs() <= a_step {
            self.x = target;
            self.v = 0.0;
            return;
        }
        // Speed from which braking at max_accel ends at the target (one step of look-ahead).
        let v_des = e.signum() * max_speed.min((2.0 * max_accel * e.abs()).sqrt());
        self.v += (v_des - self.v).clamp(-a_step, a_step);
        self.x += self.v * dt;
    }
}

/// The limits the monitor enforces. Angles in rad, positions in m, time in s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Largest change of the requested command per cycle, per joint.
    pub max_step: Joints,
    /// Largest distance of the command from the start pose, per joint (AXISCORRMON).
    pub max_total: Joints,
    /// Speed limit per joint, rad/s.
    pub max_speed: Joints,
    /// Acceleration limit per joint, rad/s².
    pub max_accel: Joints,
    /// Workspace box of the flange position, lower corner (m, base frame).
    pub workspace_min: [f64; 3],
    /// Upper corner.
    pub workspace_max: [f64; 3],
}

impl SafetyLimits {
    /// Checks that every limit is positive and the box is not empty.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("max_step", &self.max_step),
            ("max_total", &self.max_total),
            ("max_speed", &self.max_speed),
            ("max_accel", &self.max_accel),
        ] {
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                return Err(Error::InvalidValue {
                    field,
                    value: *x,
                    reason: "every joint's limit must be positive and finite",
                });
            }
        }
        for i in 0..3 {
            let (lo, hi) = (self.workspace_min[i], self.workspace_max[i]);
            if lo.is_nan() || hi.is_nan() || lo >= hi {
                return Err(Error::InvalidValue {
                    field: "workspace",
                    value: self.workspace_min[i],
                    reason: "lower corner must lie below the upper corner on every axis",
                });
            }
        }
        Ok(())
    }
}

/// Why the monitor intervened. Joints are 1-based (A1..A6), angles in rad, positions in m;
/// [`std::fmt::Display`] says it as a sentence in the pendant's units (A1..A6, degrees, mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cause {
    /// A requested joint value was NaN or infinite (1-based joint).
    NonFinite {
        /// Joint.
        joint: usize,
    },
    /// A joint limit would be violated.
    JointLimit {
        /// Joint (1-based).
        joint: usize,
        /// Requested value, rad.
        value: f64,
        /// The limit, rad.
        limit: f64,
    },
    /// The flange would leave the workspace box.
    Workspace {
        /// Axis 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// Requested coordinate, m.
        value: f64,
    },
    /// The total correction from the start pose would exceed its cap.
    TotalCorrection {
        /// Joint (1-based).
        joint: usize,
        /// Requested correction, rad.
        value: f64,
        /// The cap, rad.
        limit: f64,
    },
    /// The requested step exceeded the per-cycle cap.
    Step {
        /// Joint (1-based).
        joint: usize,
        /// Requested step, rad.
        value: f64,
    },
    /// Speed or acceleration limiting changed the command.
    Dynamics {
        /// Joint (1-based).
        joint: usize,
    },
    /// The robot does not do what was commanded (see [`FollowingMonitor`]).
    Following {
        /// Joint (1-based).
        joint: usize,
        /// How far the actual position is outside the band of expected ones (signed), rad.
        error: f64,
        /// The tolerance, rad.
        tolerance: f64,
        /// The robot moves as if it added each correction to the last one (RSI `#RELATIVE`).
        relative: bool,
    },
    /// The law's sensor has been silent for longer than prediction may bridge.
    SensorLost,
    /// The law failed or returned a non-finite command.
    LawFailed,
    /// The operator stopped the run (Ctrl-C, SIGTERM).
    Operator,
    /// The robot stopped sending.
    RobotSilent,
    /// This many robot frames in a row were answered late or not at all (the driver stalled).
    Late {
        /// Frames in a row.
        cycles: u64,
    },
    /// The robot's clock does not advance by the configured cycle.
    Handshake {
        /// IPOC change per frame seen.
        step: u64,
        /// IPOC change per frame expected.
        expected: u64,
    },
    /// The pose the robot started at is outside the robot model's joint limits: nothing may move.
    StartPose,
    /// Stopped by the caller for another reason.
    External,
    /// The law's motion is complete (an identification run).
    Finished,
}

impl std::fmt::Display for Cause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let deg = f64::to_degrees;
        match *self {
            Cause::NonFinite { joint } => write!(f, "the law asked for a non-finite value on A{joint}"),
            Cause::JointLimit { joint, value, limit } => write!(
                f,
                "A{joint} would reach {:.3}°, beyond its joint limit of {:.3}°",
                deg(value),
                deg(limit)
            ),
            Cause::Workspace { axis, value } => write!(
                f,
                "the flange would leave the workspace box: {} = {:.1} mm",
                ["x", "y", "z"][axis.min(2)],
                value * 1e3
            ),
            Cause::TotalCorrection { joint, value, limit } => write!(
                f,
                "the correction on A{joint} would be {:.3}° from the start pose, beyond max_total_deg = {:.3}°",
                deg(value),
                deg(limit)
            ),
            Cause::Step { joint, value } => write!(
                f,
                "the law asked A{joint} to move {:.4}° in one cycle (capped at max_step_deg)",
                deg(value)
            ),
            Cause::Dynamics { joint } => {
                write!(f, "A{joint} was shaped to the speed and acceleration limits")
            }
            Cause::Following { joint, error, tolerance, relative } => {
                write!(
                    f,
                    "A{joint} is {:.3}° beyond where the commands could have brought it (outside the band from the ideal to the slowest allowed response; tolerance {:.3}°)",
                    deg(error),
                    deg(tolerance)
                )?;
                if relative {
                    f.write_str(": the robot adds each correction to the last one, as RSI does with #RELATIVE; configure RSI_ON(#ABSOLUTE)")
                } else {
                    f.write_str(": a blocked axis, a robot not applying the commands as sent (RSI mode, EGM deviation limits) or a wrong loop model ([following] params from `outerloop identify`)")
                }
            }
            Cause::SensorLost => f.write_str(
                "the sensor has been silent for longer than the watchdog lets prediction bridge",
            ),
            Cause::LawFailed => f.write_str("the control law failed or returned a non-finite command"),
            Cause::Operator => f.write_str("stopped by the operator (Ctrl-C or SIGTERM)"),
            Cause::RobotSilent => f.write_str("the robot stopped sending"),
            Cause::Late { cycles } => write!(
                f,
                "{cycles} robot frames in a row were not answered in time (the driver stalled)"
            ),
            Cause::Handshake { step, expected } => write!(
                f,
                "the robot's IPOC advances by {step} per frame, but the configured cycle and IPOC unit expect {expected}: check cycle_ms and ipoc_unit"
            ),
            Cause::StartPose => f.write_str(
                "the robot's start pose is outside the robot model's joint limits (or the monitor could not be built): holding it",
            ),
            Cause::External => f.write_str("stopped by the caller"),
            Cause::Finished => f.write_str("the motion is complete"),
        }
    }
}

/// What the monitor did this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// The request passed unchanged.
    Passed,
    /// The request was shaped (cause: the first joint affected).
    Limited(Cause),
    /// Stopping (or stopped): the output brakes to rest. The cause is the first violation.
    Stopping(Cause),
}

/// Filters the requested joint command each cycle (see the module docs).
#[derive(Debug, Clone)]
pub struct SafetyMonitor {
    robot: Robot,
    limits: SafetyLimits,
    start: Joints,
    last_request: Joints,
    out: [Tracker; DOF],
    stopped: Option<Cause>,
}

impl SafetyMonitor {
    /// A monitor starting at rest at `start` (the pose RSI was switched on at).
    pub fn new(robot: Robot, limits: SafetyLimits, start: &Joints) -> Result<Self> {
        limits.validate()?;
        robot.check_limits(start)?;
        Ok(SafetyMonitor {
            robot,
            limits,
            start: *start,
            last_request: *start,
            out: start.map(Tracker::at),
            stopped: None,
        })
    }

    /// The current output command.
    pub fn output(&self) -> Joints {
        self.out.map(|t| t.x)
    }

    /// The request the output is shaped towards: the last request after the step cap (what
    /// the limiter will deliver if the request stays; the capped excess is dropped).
    pub fn retained(&self) -> Joints {
        self.last_request
    }

    /// The cause of the stop, if stopping.
    pub fn stopped(&self) -> Option<Cause> {
        self.stopped
    }

    /// Whether the output is at rest (every joint's velocity zero).
    pub fn at_rest(&self) -> bool {
        self.out.iter().all(|t| t.v == 0.0)
    }

    /// The robot did not take the last commands (answers it counted late) and holds `q`: the
    /// output continues from `q` at rest, so that the next command is again at most one step
    /// from what the robot holds (not two or more from it).
    pub fn held_at(&mut self, q: &Joints) {
        for (t, &x) in self.out.iter_mut().zip(q) {
            t.x = x;
            t.v = 0.0;
        }
    }

    /// Stops from outside (watchdog, robot silence, operator).
    pub fn stop(&mut self, cause: Cause) {
        self.stopped.get_or_insert(cause);
    }

    /// One cycle of `dt` s with the requested command; returns the command to send.
    pub fn step(&mut self, requested: &Joints, dt: f64) -> (Joints, Verdict) {
        if self.stopped.is_none()
            && let Some(cause) = self.violation(requested)
        {
            self.stopped = Some(cause);
        }
        let l = self.limits;
        if let Some(cause) = self.stopped {
            // Brake at the acceleration limit, never reversing.
            for j in 0..DOF {
                let t = &mut self.out[j];
                t.v -= t.v.signum() * t.v.abs().min(l.max_accel[j] * dt);
                t.x += t.v * dt;
            }
            return (self.output(), Verdict::Stopping(cause));
        }
        // Synchronous: the whole joint-space step is scaled, never one joint alone, so the
        // joints keep their proportions and the tool its path and orientation (joint-by-joint
        // shaping tilted the tool by up to 8° at 2 ms and turned certified PD laws unstable).
        let mut verdict = Verdict::Passed;
        let step: Joints = std::array::from_fn(|j| requested[j] - self.last_request[j]);
        let (scale, tightest) = (0..DOF)
            .filter(|&j| step[j].abs() > l.max_step[j])
            .map(|j| (l.max_step[j] / step[j].abs(), j))
            .fold(
                (1.0, None),
                |(s, at), (r, j)| if r < s { (r, Some(j)) } else { (s, at) },
            );
        if let Some(j) = tightest {
            verdict = Verdict::Limited(Cause::Step {
                joint: j + 1,
                value: step[j],
            });
        }
        let target: Joints = std::array::from_fn(|j| self.last_request[j] + scale * step[j]);
        self.last_request = target;
        // The output, too, moves at most `max_step` per cycle.
        let v_max: Joints = std::array::from_fn(|j| l.max_speed[j].min(l.max_step[j] / dt));
        let reachable = (0..DOF).all(|j| {
            let v_req = (target[j] - self.out[j].x) / dt;
            v_req.abs() <= v_max[j] && (v_req - self.out[j].v).abs() <= l.max_accel[j] * dt
        });
        if reachable {
            // A request reachable within the limits passes exactly.
            for j in 0..DOF {
                let t = &mut self.out[j];
                t.v = (target[j] - t.x) / dt;
                t.x = target[j];
            }
            return (self.output(), verdict);
        }
        let slowest = match self.along_the_line(&target, &v_max, dt) {
            Some(j) => j,
            None => self.bent_towards(&target, &v_max, dt),
        };
        if verdict == Verdict::Passed {
            verdict = Verdict::Limited(Cause::Dynamics { joint: slowest + 1 });
        }
        (self.output(), verdict)
    }

    /// The synchronous step when the output already moves along the line to `target` (or
    /// rests): a time-optimal 1-D motion along the line with the path's speed and acceleration
    /// limits (each joint's limit over its share of the line, the tightest), so every joint
    /// stays on the line. `None` if the output's velocity points elsewhere (the target turned):
    /// then the acceleration limits cannot keep it on the new line this cycle. Returns the
    /// joint whose limit binds.
    fn along_the_line(&mut self, target: &Joints, v_max: &Joints, dt: f64) -> Option<usize> {
        let l = self.limits;
        let e: Joints = std::array::from_fn(|j| target[j] - self.out[j].x);
        let dist = e.iter().map(|x| x * x).sum::<f64>().sqrt();
        if dist <= 0.0 {
            return None;
        }
        let u: Joints = std::array::from_fn(|j| e[j] / dist);
        let v_par: f64 = (0..DOF).map(|j| self.out[j].v * u[j]).sum();
        let (mut vp_max, mut ap_max, mut binding) = (f64::INFINITY, f64::INFINITY, 0);
        for j in (0..DOF).filter(|&j| u[j] != 0.0) {
            let (v, a) = (v_max[j] / u[j].abs(), l.max_accel[j] / u[j].abs());
            if v.min(a * dt) < vp_max.min(ap_max * dt) {
                binding = j;
            }
            vp_max = vp_max.min(v);
            ap_max = ap_max.min(a);
        }
        let mut along = Tracker { x: -dist, v: v_par };
        along.step(0.0, vp_max, ap_max, dt);
        let moved = along.x + dist;
        let fits = (0..DOF)
            .all(|j| (along.v * u[j] - self.out[j].v).abs() <= l.max_accel[j] * dt * (1.0 + 1e-9));
        if !fits {
            return None;
        }
        for j in 0..DOF {
            let t = &mut self.out[j];
            t.x = if along.x == 0.0 {
                target[j]
            } else {
                t.x + moved * u[j]
            };
            t.v = along.v * u[j];
        }
        Some(binding)
    }

    /// The step when the output's velocity points off the line to `target`: each joint's
    /// time-optimal step towards it, then all joints advance by the smallest fraction of their
    /// remaining way that any of them can, within each joint's acceleration and speed (the
    /// path bends while the velocities come into proportion). Returns the slowest joint.
    fn bent_towards(&mut self, target: &Joints, v_max: &Joints, dt: f64) -> usize {
        let l = self.limits;
        let mut lambda = 1.0f64;
        let mut slowest = 0;
        for j in 0..DOF {
            let e = target[j] - self.out[j].x;
            if e.abs() <= 1e-12 {
                continue;
            }
            let mut free = self.out[j];
            free.step(target[j], v_max[j], l.max_accel[j], dt);
            let f = ((free.x - self.out[j].x) / e).clamp(0.0, 1.0);
            if f < lambda {
                lambda = f;
                slowest = j;
            }
        }
        for j in 0..DOF {
            let t = &mut self.out[j];
            let a_step = l.max_accel[j] * dt;
            let v = (lambda * (target[j] - t.x) / dt)
                .clamp(t.v - a_step, t.v + a_step)
                .clamp(-v_max[j], v_max[j]);
            t.x += v * dt;
            t.v = v;
        }
        slowest
    }

    fn violation(&self, q: &Joints) -> Option<Cause> {
        if let Some(j) = q.iter().position(|v| !v.is_finite()) {
            return Some(Cause::NonFinite { joint: j + 1 });
        }
        if let Err(Error::JointLimit {
            joint,
            value,
            limit,
        }) = self.robot.check_limits(q)
        {
            return Some(Cause::JointLimit {
                joint,
                value,
                limit,
            });
        }
        for j in 0..DOF {
            let d = q[j] - self.start[j];
            if d.abs() > self.limits.max_total[j] {
                return Some(Cause::TotalCorrection {
                    joint: j + 1,
                    value: d,
                    limit: self.limits.max_total[j],
                });
            }
        }
        let p = self.robot.forward(q).translation.vector;
        for i in 0..3 {
            if p[i] < self.limits.workspace_min[i] || p[i] > self.limits.workspace_max[i] {
                return Some(Cause::Workspace {
                    axis: i,
                    value: p[i],
                });
            }
        }
        None
    }
}

mod following;
pub use following::{
    COMMISSIONING_DEAD_TIME_S, COMMISSIONING_LAG_S, FollowingMonitor, MAX_FOLLOWING_DEAD_TIME,
};

/// State of a sensor as the watchdog sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorState {
    /// A sample arrived within the expected period.
    Fresh,
    /// No sample for longer than expected: the law continues on its prediction.
    Predicting {
        /// Time since the last sample, ns.
        age_ns: i64,
    },
    /// Silent for longer than the prediction may bridge: bring the correction to hold.
    Hold,
}

/// Sensor watchdog: samples are expected every `expected_ns`; after `predict_for_ns` without
/// one the law's prediction is no longer trusted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorWatchdog {
    /// Longest normal gap between samples, ns.
    pub expected_ns: i64,
    /// How long prediction may bridge a dropout, ns.
    pub predict_for_ns: i64,
    last_ns: Option<i64>,
    /// A watchdog for a law that reads no sensor: always fresh.
    off: bool,
}

impl SensorWatchdog {
    /// A watchdog that has seen no sample yet (it reports `Hold` until the first one).
    pub fn new(expected_ns: i64, predict_for_ns: i64) -> Result<Self> {
        if expected_ns <= 0 || predict_for_ns < 0 {
            return Err(Error::InvalidValue {
                field: "watchdog",
                value: expected_ns as f64,
                reason: "expected gap must be positive and the prediction window ≥ 0",
            });
        }
        Ok(SensorWatchdog {
            expected_ns,
            predict_for_ns,
            last_ns: None,
            off: false,
        })
    }

    /// The watchdog of a law that reads no sensor (a reference motion, an excitation): it
    /// never holds the robot for want of samples.
    pub fn off() -> Self {
        SensorWatchdog {
            expected_ns: i64::MAX,
            predict_for_ns: 0,
            last_ns: None,
            off: true,
        }
    }

    /// Whether this watchdog watches a sensor ([`SensorWatchdog::off`] does not).
    pub fn watches(&self) -> bool {
        !self.off
    }

    /// A sample arrived at `t_ns`.
    pub fn sample(&mut self, t_ns: i64) {
        self.last_ns = Some(self.last_ns.map_or(t_ns, |l| l.max(t_ns)));
    }

    /// The state at `now_ns`.
    pub fn state(&self, now_ns: i64) -> SensorState {
        if self.off {
            return SensorState::Fresh;
        }
        let Some(last) = self.last_ns else {
            return SensorState::Hold;
        };
        let age = now_ns - last;
        if age <= self.expected_ns {
            SensorState::Fresh
        } else if age <= self.expected_ns + self.predict_for_ns {
            SensorState::Predicting { age_ns: age }
        } else {
            SensorState::Hold
        }
    }
}

#[cfg(test)]
mod tests;
