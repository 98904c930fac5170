//! Sensors as declared data: timing, mount, noise, gain, compliance (the simulator samples
//! them, `outerloop-sim::sensor`; the law factory and the certificate read them).

use nalgebra::{Matrix6, Vector3};
use outerloop::Pose;

use crate::time::Periodic;

/// When a sensor samples and how late its data arrive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Sampling schedule (capture instants).
    pub schedule: Periodic,
    /// Mean processing delay from capture to arrival, ns.
    pub delay_ns: i64,
    /// Uniform jitter of the delay, ± ns.
    pub jitter_ns: i64,
    /// Probability that a sample carries no detection.
    pub loss_probability: f64,
    /// Error of the reported capture stamp (reported − true), ns: a badly synchronised clock.
    pub stamp_error_ns: i64,
}

/// A camera seeing the object (cable, moving part) relative to itself.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Sampling and delay.
    pub timing: Timing,
    /// Pose of the camera frame in the flange frame.
    pub mount: Pose,
    /// Which of the sensor-frame position components (x, y, z) it measures.
    pub measured: [bool; 3],
    /// True gain κ of the measurement (1: calibrated).
    pub scale: f64,
    /// Standard deviation of the measurement noise, m.
    pub noise_std_m: f64,
    /// Half width of the field of view in the image plane (x, y), m.
    pub fov_half_width_m: f64,
    /// Look-ahead rows: signed distances along the camera's y axis, m (at most 8).
    pub lookahead_m: Vec<f64>,
    /// Where the object lies along the camera's unmeasured axes (its working distance along
    /// the view axis), camera frame, m; 0 on measured axes.
    pub standoff_m: Vector3<f64>,
}

/// A compliant force/torque sensor between flange and tool.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceConfig {
    /// Sampling and delay.
    pub timing: Timing,
    /// Pose of the sensor frame in the flange frame.
    pub mount: Pose,
    /// Tool tip in the sensor frame, m.
    pub tip_m: Vector3<f64>,
    /// Compliance `C = E_s⁻¹` in the sensor frame: m/N, rad/(N·m).
    pub compliance: Matrix6<f64>,
    /// Standard deviation of the force noise, N (torque noise: this times 0.01 m).
    pub noise_std_n: f64,
}

/// One sensor of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorConfig {
    /// A camera.
    Camera(CameraConfig),
    /// A force/torque sensor.
    Force(Box<ForceConfig>),
}

impl SensorConfig {
    /// The sensor's timing.
    pub fn timing(&self) -> &Timing {
        match self {
            SensorConfig::Camera(c) => &c.timing,
            SensorConfig::Force(f) => &f.timing,
        }
    }

    /// The declared noise as a position, m: the camera's noise, or the force noise through the
    /// compliance along x.
    pub fn noise_std(&self) -> f64 {
        match self {
            SensorConfig::Camera(c) => c.noise_std_m,
            SensorConfig::Force(f) => f.noise_std_n * f.compliance[(0, 0)],
        }
    }

    /// Where the sensed object lies along the sensor's unmeasured axes, sensor frame, m (the
    /// law's [`outerloop::sensing::SensorModel::standoff_m`]): a camera's declared standoff, a
    /// force sensor's tool tip (the contact).
    pub fn standoff_m(&self) -> Vector3<f64> {
        match self {
            SensorConfig::Camera(c) => c.standoff_m,
            SensorConfig::Force(f) => f.tip_m,
        }
    }

    /// The sensor's mount on the flange.
    pub fn mount(&self) -> &Pose {
        match self {
            SensorConfig::Camera(c) => &c.mount,
            SensorConfig::Force(f) => &f.mount,
        }
    }
}
