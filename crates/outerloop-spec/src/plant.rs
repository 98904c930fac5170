//! The robot's position loop as declared data: the parameters a scenario gives it (the
//! simulator runs them, `outerloop-sim::plant`; the certificate models them).

use outerloop::kinematics::{DOF, Robot};

/// Most dead-time cycles supported.
pub const MAX_DEAD_TIME: usize = 32;
/// Most sub-steps per cycle supported.
pub const MAX_SUBSTEPS: usize = 64;

/// Plant parameters (SI units; the scenario file converts from ms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantConfig {
    /// Interface cycle, ns.
    pub cycle_ns: i64,
    /// Dead time, whole cycles.
    pub dead_time_cycles: usize,
    /// Built-in filter time constant τ_f, s (0: no filter).
    pub filter_time_constant_s: f64,
    /// Position-loop time constant τ_p, s (0: the loop follows the filter output exactly).
    pub loop_time_constant_s: f64,
    /// Sub-steps per cycle.
    pub substeps: usize,
    /// Velocity limit per joint, rad/s.
    pub max_speed: [f64; DOF],
    /// Acceleration limit per joint, rad/s².
    pub max_accel: [f64; DOF],
    /// Standard deviation of the reported joint positions, rad.
    pub noise_std_rad: f64,
    /// Joint compliance per joint, rad/(N·m): deflection under external torque.
    pub joint_compliance: [f64; DOF],
    /// Whether the interface reports actual joints at all (false: the eq. 16 case).
    pub reports_actual: bool,
}

impl PlantConfig {
    /// The paper's KR 6 with KRC1: 12 ms cycle, ≈ 80 ms total time constant, limits from the
    /// robot model, acceleration limit reaching full speed in 0.2 s (an assumption: KUKA does not
    /// publish joint accelerations).
    pub fn krc1(robot: &Robot) -> Self {
        PlantConfig {
            cycle_ns: 12_000_000,
            dead_time_cycles: 1,
            filter_time_constant_s: 0.024,
            loop_time_constant_s: 0.044,
            substeps: 12,
            max_speed: robot.max_speed,
            max_accel: robot.max_speed.map(|v| v / 0.2),
            noise_std_rad: 0.0,
            joint_compliance: [0.0; DOF],
            reports_actual: true,
        }
    }

    /// Total mean delay of the unsaturated loop, s: `d·T + τ_f + τ_p`.
    pub fn time_constant_s(&self) -> f64 {
        self.dead_time_cycles as f64 * self.cycle_ns as f64 * 1e-9
            + self.filter_time_constant_s
            + self.loop_time_constant_s
    }
}
