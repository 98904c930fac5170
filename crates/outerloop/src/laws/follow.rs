//! Pure position control on the reference, no sensor: `x_d(k) = x_r(t_k)`, `q_c(k) = IK(x_d(k))`.
//!
//! The open-loop baseline and the runner's test law: whatever the sensors say, the robot follows
//! the programmed path.

use crate::control::{ControlLaw, CycleInput, CycleOutput, Status};
use crate::kinematics::{Joints, Robot};
use crate::reference::Reference;

/// Follows the reference trajectory, ignoring sensor data.
#[derive(Debug, Clone)]
pub struct FollowReference<R> {
    robot: Robot,
    reference: R,
    last: Joints,
}

impl<R: Reference> FollowReference<R> {
    /// A law for `robot` following `reference`.
    pub fn new(robot: Robot, reference: R) -> Self {
        FollowReference {
            robot,
            reference,
            last: [0.0; 6],
        }
    }
}

impl<R: Reference> ControlLaw for FollowReference<R> {
    fn name(&self) -> &str {
        "reference"
    }

    fn reset(&mut self, q0: &Joints, _t0_ns: i64) -> crate::Result<()> {
        self.last = *q0;
        Ok(())
    }

    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> crate::Result<()> {
        let x = self.reference.pose(input.t_ns);
        let q = self.robot.ik_nearest(&x, &self.last)?;
        self.last = q;
        output.q_command = q;
        output.x_desired = x;
        output.status = Status::Running;
        Ok(())
    }
}
