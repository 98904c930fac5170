//! The interface every control law implements, used alike by the simulator, the real-time
//! driver and the benchmarks.
//!
//! Sampling semantics (as Drake's discrete systems): at control cycle `k` (time `t_k`) the law
//! receives the robot's actual joints measured at `t_k` (if the interface reports them) and every
//! sensor sample that has *arrived* by `t_k`, each stamped with its *capture* time; it writes the
//! commanded joints `q_c(k)` that the robot's position loop holds until `t_{k+1}`.
//!
//! Nothing here allocates: samples are `Copy` and fixed-size, and a law's `step` receives a slice.

use crate::geometry::{Pose, Vec6};
use crate::kinematics::Joints;
use nalgebra::Vector3;

/// Most look-ahead rows one camera sample carries (Sect. IV-C of the paper).
pub const MAX_LOOKAHEAD: usize = 8;

/// Contour positions a camera sees ahead of (or behind) the tool in one field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LookAhead {
    /// Number of valid rows.
    pub len: usize,
    /// Signed distance of each row along the sensor's y axis (the direction of travel), m.
    pub ahead_m: [f64; MAX_LOOKAHEAD],
    /// Measured value of the sensed component in that row (sensor frame, m), same convention
    /// as [`Reading::Position`].
    pub value_m: [f64; MAX_LOOKAHEAD],
}

impl LookAhead {
    /// No look-ahead rows.
    pub const NONE: LookAhead = LookAhead {
        len: 0,
        ahead_m: [0.0; MAX_LOOKAHEAD],
        value_m: [0.0; MAX_LOOKAHEAD],
    };
}

/// What a sensor measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    /// Position of the tool relative to the sensed object in the sensor frame,
    /// `s_a = R_sᵀ·(x_a − x_o)` (the paper's eq. 11), m. Only the sensor's measured components
    /// carry information.
    Position {
        /// `s_a`, m.
        s: Vector3<f64>,
        /// Rows ahead of the tool, if the sensor has any.
        lookahead: LookAhead,
    },
    /// Force and torque on the tool, sensor frame, `[f; τ]` (N, N·m).
    Wrench(Vec6),
    /// The sensor saw nothing usable (lost detection, object outside the field of view).
    Lost,
}

/// One sensor sample with its time stamps (integer nanoseconds of the run's clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// Index of the sensor in the scenario / driver configuration.
    pub sensor: usize,
    /// Instant of measurement (e.g. middle of the exposure), ns.
    pub capture_ns: i64,
    /// Instant the sample became available to the controller, ns.
    pub arrival_ns: i64,
    /// The measurement.
    pub reading: Reading,
}

/// Inputs of one control cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleInput<'a> {
    /// Cycle index `k` (0 at the start of the run).
    pub k: u64,
    /// Time of this cycle `t_k`, ns.
    pub t_ns: i64,
    /// Actual joints measured at `t_k`, if the robot interface reports them.
    pub q_actual: Option<Joints>,
    /// Samples arrived since the previous cycle, in arrival order.
    pub samples: &'a [SensorSample],
}

/// How the law is running this cycle (separate from errors).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Status {
    /// Normal operation on fresh data.
    #[default]
    Running,
    /// No usable sensor data yet or any more: continuing on the prediction / reference.
    Holding,
}

/// Outputs of one control cycle, written in place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutput {
    /// Commanded joints `q_c(k)`, rad.
    pub q_command: Joints,
    /// Desired flange pose `x_d(k)` the law aims at (for logs and plots).
    pub x_desired: Pose,
    /// Run state.
    pub status: Status,
}

impl Default for CycleOutput {
    fn default() -> Self {
        CycleOutput {
            q_command: [0.0; 6],
            x_desired: Pose::identity(),
            status: Status::Running,
        }
    }
}

/// A control law: computes commanded joints each cycle.
pub trait ControlLaw {
    /// Short name for logs and summaries (e.g. `pd`, `eq6`).
    fn name(&self) -> &str;

    /// Prepares a run starting at joints `q0` at time `t0_ns` (eq. 2: `x_c(0) = x_a(0)`).
    fn reset(&mut self, q0: &Joints, t0_ns: i64) -> crate::Result<()>;

    /// One control cycle. Must not allocate.
    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> crate::Result<()>;

    /// Whether a law with an end (an identification motion) has completed; a driver then
    /// brings the robot to rest and ends the run.
    fn finished(&self) -> bool {
        false
    }

    /// This cycle's command was not sent as the law gave it: a safety limiter sent `q_sent`
    /// instead (at the cycle of `t_ns`). A law that accumulates its command (eq. 1) takes the
    /// sent one as its state, so it does not wind up against the limiter (back-calculation);
    /// a law that computes its command anew from the pose at the sensing instant (eq. 6) needs
    /// nothing. Called only when the command was changed. Must not allocate.
    fn sent(&mut self, q_sent: &Joints, t_ns: i64) {
        let _ = (q_sent, t_ns);
    }

    /// What a path map in the law's predictor holds ([`crate::predict::MapState`]), to save
    /// after a run for the next one on the same part; `None` for a law without a map.
    fn map_state(&self) -> Option<crate::predict::MapState> {
        None
    }
}
