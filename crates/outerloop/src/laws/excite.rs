//! The identification motion as a law: the excitation trajectory of
//! [`crate::feedforward::Excitation`] around the pose the robot stands at when the run starts,
//! commanded open loop, so that a driver can run it on a robot through its safety monitor and
//! log the joints for `identify`. The law reports itself [finished](ControlLaw::finished) once
//! the motion has ramped out at the start pose.

use crate::control::{ControlLaw, CycleInput, CycleOutput, Status};
use crate::error::Result;
use crate::feedforward::{Excitation, ExcitationLimits, ExcitationPlan};
use crate::kinematics::{DOF, Joints};

/// Harmonics per joint of the multisine.
const HARMONICS: usize = 8;

/// Open-loop excitation around the start pose.
pub struct ExcitationLaw {
    /// Room around the start pose per joint, rad (the trajectory stays inside `±room`).
    room: Joints,
    /// The robot's joint limits and the allowed speed and acceleration.
    limits: ExcitationLimits,
    fraction: f64,
    /// The multisine and its peaks, planned before the first cycle (the slow part: a 4 ms
    /// controller's first answer came 7–15 ms late when it was built inside that cycle).
    plan: Result<ExcitationPlan>,
    duration_s: f64,
    excitation: Option<Excitation>,
    q0: Joints,
    t0_ns: i64,
    done: bool,
}

impl ExcitationLaw {
    /// A motion of `duration_s` with frequencies up to `f_max_hz`, using `fraction` of the
    /// room, speed and acceleration given (the tightest per joint); the robot's joint limits in
    /// `limits` bound the room too.
    pub fn new(
        room: Joints,
        limits: ExcitationLimits,
        duration_s: f64,
        f_max_hz: f64,
        fraction: f64,
    ) -> Self {
        ExcitationLaw {
            room,
            limits,
            fraction,
            plan: Excitation::plan(duration_s, HARMONICS, f_max_hz),
            duration_s,
            excitation: None,
            q0: [0.0; DOF],
            t0_ns: 0,
            done: false,
        }
    }
}

impl ControlLaw for ExcitationLaw {
    fn name(&self) -> &str {
        "excitation"
    }

    fn reset(&mut self, q0: &Joints, t0_ns: i64) -> Result<()> {
        let limits = ExcitationLimits {
            min: std::array::from_fn(|j| (q0[j] - self.room[j]).max(self.limits.min[j])),
            max: std::array::from_fn(|j| (q0[j] + self.room[j]).min(self.limits.max[j])),
            ..self.limits
        };
        let plan = self.plan.as_ref().map_err(Clone::clone)?;
        self.excitation = Some(plan.around(q0, &limits, self.fraction)?);
        self.q0 = *q0;
        self.t0_ns = t0_ns;
        self.done = false;
        Ok(())
    }

    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> Result<()> {
        let t = (input.t_ns - self.t0_ns) as f64 * 1e-9;
        output.q_command = match &self.excitation {
            Some(e) => e.at(t),
            None => self.q0,
        };
        self.done = t > self.duration_s;
        output.status = Status::Running;
        Ok(())
    }

    fn finished(&self) -> bool {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::CycleInput;

    #[test]
    fn excitation_stays_in_its_room_ends_at_the_start_and_says_finished() {
        let q0 = [0.5, -1.0, 1.5, 0.0, 0.8, 0.0];
        let room = [0.2, 0.1, 0.1, 0.3, 0.3, 0.3];
        let limits = ExcitationLimits {
            min: [-3.0; DOF],
            max: [3.0; DOF],
            max_speed: [1.0; DOF],
            max_accel: [5.0; DOF],
        };
        let mut law = ExcitationLaw::new(room, limits, 10.0, 2.0, 0.5);
        law.reset(&q0, 1_000).unwrap();
        let mut out = CycleOutput::default();
        let (mut moved, mut prev) = (0.0f64, q0);
        let dt = 0.012;
        let mut k = 0u64;
        while !law.finished() {
            let t_ns = 1_000 + (k as f64 * dt * 1e9) as i64;
            let input = CycleInput {
                k,
                t_ns,
                q_actual: Some(q0),
                samples: &[],
            };
            law.step(&input, &mut out).unwrap();
            for j in 0..DOF {
                let d = out.q_command[j] - q0[j];
                assert!(d.abs() <= 0.5 * room[j] + 1e-9, "joint {j}: {d}");
                // Speed within half the allowed 1 rad/s.
                assert!((out.q_command[j] - prev[j]).abs() <= 0.5 * dt + 1e-9);
                moved = moved.max(d.abs());
            }
            prev = out.q_command;
            k += 1;
            assert!(k < 2_000, "never finished");
        }
        assert!(moved > 0.01, "it must move: {moved}");
        for j in 0..DOF {
            assert!((out.q_command[j] - q0[j]).abs() < 1e-9, "ends at the start");
        }
        // A start outside the robot's limits is refused at reset.
        assert!(law.reset(&[4.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0).is_err());
    }
}
