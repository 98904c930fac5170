//! What a run is judged on: the task (which sensor, which components, which desired value,
//! an optional switch) and the metric settings.

use outerloop::Vec6;

use crate::time::NS_PER_S;

/// What the error is measured on: the primary sensor's true reading against its desired value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Task {
    /// Index of the primary sensor.
    pub sensor: usize,
    /// Components of the sensor's reading that count (position x, y, z or wrench f, τ).
    pub components: [bool; 6],
    /// Desired sensor value `s_d` (m for cameras, N / N·m for force sensors).
    pub desired: Vec6,
    /// Time-varying `s_d(t)` instead of `desired`, if set.
    pub profile: Option<outerloop::reference::Profile>,
    /// From a time on, the task is another sensor's (Sect. V switching).
    pub switch: Option<TaskSwitch>,
}

/// The second phase of a switched task: from `at_ns` the error is measured on this sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskSwitch {
    /// Start of the phase, ns.
    pub at_ns: i64,
    /// Index of the sensor.
    pub sensor: usize,
    /// Counted components of its reading.
    pub components: [bool; 6],
    /// Its desired value (m for cameras, N / N·m for force sensors).
    pub desired: Vec6,
}

impl Task {
    /// The task's sensor, counted components and desired value at `t_ns`.
    pub fn at(&self, t_ns: i64) -> (usize, [bool; 6], Vec6) {
        match self.switch {
            Some(s) if t_ns >= s.at_ns => (s.sensor, s.components, s.desired),
            _ => (
                self.sensor,
                self.components,
                self.profile
                    .map_or(self.desired, |p| Vec6::from(p.at(t_ns))),
            ),
        }
    }
}

/// Metric and verdict settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsConfig {
    /// Cycles before this time are excluded from RMS and maximum error, ns.
    pub startup_ns: i64,
    /// A ground-truth error beyond this is divergence, m.
    pub divergence_m: f64,
    /// Run the disturbance probe (doubles the run time).
    pub probe: bool,
    /// Size of the probe displacement, m.
    pub probe_m: f64,
    /// The probe's effect must fall below this fraction of its peak by the end of the run.
    pub probe_decay: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig {
            startup_ns: 2 * NS_PER_S,
            divergence_m: 0.1,
            probe: true,
            probe_m: 1e-3,
            probe_decay: 0.2,
        }
    }
}
