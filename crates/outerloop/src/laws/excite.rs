//! The identification motion as a law: the excitation trajectory of
//! [`crate::feedforward::Excitation`] around the pose the robot stands at when the run starts,
//! commanded open loop, so that a driver can run it on a robot through its safety monitor and
//! log the joints for `identify`. The law reports itself [finished](ControlLaw::finished) once
//! the motion has ramped out at the start pose.

use crate::control::{ControlLaw, CycleInput, CycleOutput, Status};
use crate::error::Result;
use crate::feedforward::{Excitation, ExcitationLimits};
use crate::kinematics::{DOF, Joints};

/// Harmonics per joint of the multisine.
const HARMONICS: usize = 8;

/// Open-loop excitation around the start pose.
pub struct ExcitationLaw {
    /// Room around the start pose per joint, rad (the trajectory stays inside `±room`).
    room: Joints,
    /// Joint position limits of the robot, rad.
    min: Joints,
    max: Joints,
    max_speed: Joints,
    max_accel: Joints,
    duration_s: f64,
    f_max_hz: f64,
    fraction: f64,
    excitation: Option<Excitation>,
    q0: Joints,
    t0_ns: i64,
    done: bool,
}

impl ExcitationLaw {
    /// A motion of `duration_s` with frequencies up to `f_max_hz`, using `fraction` of the
    /// room, speed and acceleration given (the tightest per joint); the robot's joint limits
    /// `min`/`max` bound the room too.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        room: Joints,
        min: Joints,
        max: Joints,
        max_speed: Joints,
        max_accel: Joints,
        duration_s: f64,
        f_max_hz: f64,
        fraction: f64,
    ) -> Self {
        ExcitationLaw {
            room,
            min,
            max,
            max_speed,
            max_accel,
            duration_s,
            f_max_hz,
            fraction,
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
            min: std::array::from_fn(|j| (q0[j] - self.room[j]).max(self.min[j])),
            max: std::array::from_fn(|j| (q0[j] + self.room[j]).min(self.max[j])),
            max_speed: self.max_speed,
            max_accel: self.max_accel,
        };
        self.excitation = Some(Excitation::new(
            q0,
            &limits,
            self.duration_s,
            HARMONICS,
            self.f_max_hz,
            self.fraction,
        )?);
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
