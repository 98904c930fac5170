//! The cell a law is built for: the robot, its position loop, the sensors, the task and the
//! start joints, all as declared data. A robot run resolves it from the scenario file without
//! building any world; the simulator runs the same cell in its simulated environment.

use outerloop::kinematics::{Joints, Robot};

use crate::plant::PlantConfig;
use crate::sensor::SensorConfig;
use crate::task::Task;

/// What a law and its certificate know of the cell they run in.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Robot model (kinematics, limits).
    pub robot: Robot,
    /// The robot's position loop as declared (cycle, lag, limits, compliance).
    pub plant: PlantConfig,
    /// Sensors, indexed as in `SensorSample::sensor`.
    pub sensors: Vec<SensorConfig>,
    /// What the law steers: primary sensor, components, desired value, switch.
    pub task: Task,
    /// Start joints.
    pub q0: Joints,
    /// Seed of every random stream (identification on a simulated cell uses it).
    pub seed: u64,
    /// Stiffness of the surface a force sensor touches, N/m (`None`: no contact surface).
    pub contact_stiffness_n_m: Option<f64>,
}
