//! Scenarios in TOML: plain serde structs with defaults, validated after parsing with errors that
//! name the file, the field and the value, then resolved by [`Scenario::resolve`] into a
//! [`Cell`] (the simulator adds its environment and makes a simulation of it). Field-by-field documentation with units and defaults: `docs/scenarios.md`.
//!
//! Time fields are in milliseconds (`_ms`) or seconds (`_s`) as their names say, angles in
//! degrees (`_deg`), everything else SI; the simulator converts to nanoseconds and radians.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cell::Cell;
use crate::laws::{LawSpec, ScenarioReference};
use crate::task::MetricsConfig;

pub use crate::error::ScenarioError;

mod acts;
mod check;
mod resolve;

pub use check::*;

/// The whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Name used in outputs.
    pub name: String,
    /// Seed of every random stream.
    pub seed: u64,
    /// Run length, s.
    pub duration_s: f64,
    /// Robot model name (`kr6-2`, `kr6-r900-sixx`, `irb120`, `ur5e`).
    pub robot: String,
    /// Any other 6-axis arm: the chain of a URDF file (instead of `robot`).
    pub robot_urdf: Option<UrdfSpec>,
    /// Start joints in degrees; default: inverse kinematics of the reference at t = 0.
    #[serde(default, deserialize_with = "crate::exact::option_array")]
    pub start_joints_deg: Option<[f64; 6]>,
    /// Robot position loop.
    pub plant: PlantSpec,
    /// Reference trajectory for the unsensed components.
    pub reference: ReferenceSpec,
    /// The world.
    pub environment: EnvironmentSpec,
    /// Sensors (index = position in this list).
    pub sensor: Vec<SensorSpec>,
    /// What the error is measured on.
    pub task: TaskSpec,
    /// Metrics and stability verdict.
    pub metrics: MetricsSpec,
    /// The drive's safety limits in the simulated loop (as `[limits]` of a drive config):
    /// every command is shaped and checked as `drive` would before it reaches the plant.
    /// Absent: no limiter (the plant's own speed and acceleration limits only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<crate::safety_limits::LimitsSpec>,
    /// Laws to run (in order), each a flat table ([`crate::laws::flat`]).
    #[serde(
        deserialize_with = "crate::laws::flat::deserialize",
        serialize_with = "crate::laws::flat::serialize"
    )]
    pub law: Vec<LawSpec>,
}

/// `[robot_urdf]`: a robot model from a URDF file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UrdfSpec {
    /// The URDF file (relative to the scenario file).
    pub file: String,
    /// The chain's base link (the controller's base frame).
    pub base: String,
    /// The chain's tip link (the flange).
    pub tip: String,
}

/// `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSpec {
    /// Interface cycle, ms.
    pub cycle_ms: f64,
    /// Dead time, cycles.
    pub dead_time_cycles: usize,
    /// Built-in filter time constant, ms.
    pub filter_time_constant_ms: f64,
    /// Position-loop time constant, ms.
    pub loop_time_constant_ms: f64,
    /// Integration sub-steps per cycle.
    pub substeps: usize,
    /// Factor on the robot model's maximum joint speeds.
    pub speed_scale: f64,
    /// Time to reach full speed at the acceleration limit, s.
    pub accel_time_s: f64,
    /// Noise of the reported joints, rad.
    pub noise_std_rad: f64,
    /// Joint compliance, rad/(N·m), per joint.
    #[serde(deserialize_with = "crate::exact::array")]
    pub joint_compliance_rad_per_nm: [f64; 6],
    /// Whether the interface reports actual joints.
    pub reports_actual: bool,
}

impl Default for PlantSpec {
    fn default() -> Self {
        PlantSpec {
            cycle_ms: 12.0,
            dead_time_cycles: 1,
            filter_time_constant_ms: 24.0,
            loop_time_constant_ms: 44.0,
            substeps: 12,
            speed_scale: 1.0,
            accel_time_s: 0.2,
            noise_std_rad: 0.0,
            joint_compliance_rad_per_nm: [0.0; 6],
            reports_actual: true,
        }
    }
}

/// `[reference]`: the paper's back-and-forth arc around the base, or a fixed pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceSpec {
    /// `arc` or `fixed`.
    pub kind: String,
    /// Fixed: flange position, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub xyz_m: [f64; 3],
    /// Arc radius, m.
    pub radius_m: f64,
    /// Flange height above the base, m.
    pub height_m: f64,
    /// Path speed, m/s.
    pub speed_m_s: f64,
    /// Lowest path angle, deg.
    pub angle_min_deg: f64,
    /// Highest path angle, deg.
    pub angle_max_deg: f64,
    /// Duration of a reversal, s.
    pub reversal_s: f64,
    /// Flange orientation (arc: at path angle 0) as KUKA A B C, deg.
    #[serde(deserialize_with = "crate::exact::array")]
    pub tool_abc_deg: [f64; 3],
}

impl Default for ReferenceSpec {
    fn default() -> Self {
        ReferenceSpec {
            kind: "arc".into(),
            xyz_m: [1.0, 0.0, 0.5],
            radius_m: 1.0,
            height_m: 0.5,
            speed_m_s: 0.2,
            angle_min_deg: -30.0,
            angle_max_deg: 30.0,
            reversal_s: 0.5,
            tool_abc_deg: [0.0, 180.0, 0.0],
        }
    }
}

/// `[environment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentSpec {
    /// `contour`, `block`, `conveyor`, `parabola` or `oscillation`.
    pub kind: String,
    /// Contour: mean radius, m.
    pub radius_m: f64,
    /// Contour: height of the table, m.
    pub z_m: f64,
    /// Contour: largest offset from the mean radius, m.
    pub amplitude_m: f64,
    /// Contour: shortest wavelength, m.
    pub min_wavelength_m: f64,
    /// Contour: longest wavelength, m.
    pub max_wavelength_m: f64,
    /// Contour: spectral decay exponent.
    pub smoothness: f64,
    /// Contour: number of sinusoids.
    pub components: usize,
    /// Contour: `harmonics` (sinusoids in the band of wavelengths), `triangle` (a triangle wave
    /// of `amplitude_m`, one wavelength from the band), `steps` (steps of `step_m` within
    /// ±`amplitude_m`, spaced by lengths from the band) or `line` (a straight line at distance
    /// `radius_m` whose normal lies within ±3° of the base x axis); each drawn from
    /// `contour_seed`.
    pub shape: String,
    /// Contour `steps`: height of a step, m.
    pub step_m: f64,
    /// Contour: seed of the shape (default: the scenario seed).
    pub contour_seed: Option<u64>,
    /// Contour: CSV file of `angle_rad,radius_m` rows instead of a generated shape (relative
    /// paths are taken from the scenario file's folder).
    pub csv: Option<String>,
    /// Contour: `none`, `outside` or `inside` (solid side of a wall for force sensing).
    pub wall: String,
    /// Contour wall: the path angle from which it stands, deg (with `wall_to_deg`: a contact
    /// phase within one run; default: everywhere).
    pub wall_from_deg: f64,
    /// Contour wall: the path angle up to which it stands, deg.
    pub wall_to_deg: f64,
    /// Wall or block stiffness, N/m (`inf` for rigid).
    pub stiffness_n_m: f64,
    /// Block: a point on the face, m; moving objects: start/centre position, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub point_m: [f64; 3],
    /// Block: outward normal of the face.
    #[serde(deserialize_with = "crate::exact::array")]
    pub normal: [f64; 3],
    /// Conveyor: velocity, m/s; parabola: start velocity, m/s.
    #[serde(deserialize_with = "crate::exact::array")]
    pub velocity_m_s: [f64; 3],
    /// Parabola: gravity, m/s².
    #[serde(deserialize_with = "crate::exact::array")]
    pub gravity_m_s2: [f64; 3],
    /// Oscillation: amplitude vector, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub amplitude_vec_m: [f64; 3],
    /// Oscillation: period, s.
    pub period_s: f64,
    /// Oscillation: phase, deg.
    pub phase_deg: f64,
    /// Oscillation: drift of the period, s per s (the period at t is `period_s + r·t`).
    pub period_drift_s_per_s: f64,
    /// Conveyor: velocity changes `[[t_s, [vx, vy, vz]], …]` (speed changes, stops, restarts;
    /// at most 8, times increasing).
    pub speed_changes: Vec<(f64, [f64; 3])>,
    /// Contour: the part it lies on sways by `sway_m · sin(2πt / sway_period_s)` (base frame,
    /// m): a contour that is not the same from pass to pass (zero: it does not move).
    #[serde(deserialize_with = "crate::exact::array")]
    pub sway_m: [f64; 3],
    /// Contour sway: period, s.
    pub sway_period_s: f64,
}

impl Default for EnvironmentSpec {
    fn default() -> Self {
        EnvironmentSpec {
            kind: "contour".into(),
            radius_m: 1.0,
            z_m: 0.0,
            amplitude_m: 0.03,
            min_wavelength_m: 0.3,
            max_wavelength_m: 3.0,
            smoothness: 1.0,
            components: 6,
            shape: "harmonics".into(),
            step_m: 0.016,
            contour_seed: None,
            csv: None,
            wall: "none".into(),
            wall_from_deg: -180.0,
            wall_to_deg: 180.0,
            stiffness_n_m: f64::INFINITY,
            point_m: [1.0, 0.0, 0.0],
            normal: [0.0, 0.0, 1.0],
            velocity_m_s: [0.0; 3],
            gravity_m_s2: [0.0, 0.0, -9.81],
            amplitude_vec_m: [0.0, 0.0, 0.0],
            period_s: 1.0,
            phase_deg: 0.0,
            period_drift_s_per_s: 0.0,
            speed_changes: Vec::new(),
            sway_m: [0.0; 3],
            sway_period_s: 10.0,
        }
    }
}

/// `[[sensor]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// `camera` or `force`.
    pub kind: String,
    /// Sampling period, ms.
    pub period_ms: f64,
    /// Instant of the first capture, ms.
    pub phase_ms: f64,
    /// Mean processing delay from capture to arrival, ms.
    pub delay_ms: f64,
    /// Uniform jitter of the delay, ± ms.
    pub jitter_ms: f64,
    /// Probability of a lost detection per sample.
    pub loss_probability: f64,
    /// Error of the reported capture stamp (reported − true), ms.
    pub stamp_error_ms: f64,
    /// Sensor position in the flange frame, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub mount_xyz_m: [f64; 3],
    /// Sensor orientation in the flange frame, KUKA A B C, deg.
    #[serde(deserialize_with = "crate::exact::array")]
    pub mount_abc_deg: [f64; 3],
    /// Camera: measured components of the sensor frame, from `x`, `y`, `z`.
    pub measured: Vec<String>,
    /// Camera: true gain κ of the measurement.
    pub scale: f64,
    /// Camera: noise, m; force: noise, N.
    pub noise_std: f64,
    /// Camera: half width of the field of view, m.
    pub fov_half_width_m: f64,
    /// Camera: look-ahead rows, signed distances along the camera y axis, m.
    pub lookahead_m: Vec<f64>,
    /// Camera: where the object lies along the camera's unmeasured axes (its working distance
    /// along the view axis z), camera frame, m; 0 on measured axes. Where the camera tilts
    /// against the reference (a lagging robot), the image moves by tilt × standoff, which the
    /// law takes into account with it.
    #[serde(deserialize_with = "crate::exact::array")]
    pub standoff_m: [f64; 3],
    /// Force: tool tip in the sensor frame, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub tip_m: [f64; 3],
    /// Force: translational compliance along x, y, z, m/N.
    #[serde(deserialize_with = "crate::exact::array")]
    pub compliance_m_per_n: [f64; 3],
    /// Force: rotational compliance about x, y, z, rad/(N·m).
    #[serde(deserialize_with = "crate::exact::array")]
    pub compliance_rad_per_nm: [f64; 3],
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            kind: "camera".into(),
            period_ms: 20.0,
            phase_ms: 0.0,
            delay_ms: 24.0,
            jitter_ms: 2.0,
            loss_probability: 0.0,
            stamp_error_ms: 0.0,
            mount_xyz_m: [0.0; 3],
            mount_abc_deg: [0.0; 3],
            measured: vec!["x".into()],
            scale: 1.0,
            noise_std: 0.0,
            fov_half_width_m: 0.05,
            lookahead_m: Vec::new(),
            standoff_m: [0.0; 3],
            tip_m: [0.0, 0.0, 0.1],
            compliance_m_per_n: [1e-4; 3],
            compliance_rad_per_nm: [1e-3; 3],
        }
    }
}

/// `[task]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskSpec {
    /// Index of the primary sensor.
    pub sensor: usize,
    /// Counted components: `x y z` (position or force), `rx ry rz` (torque).
    pub components: Vec<String>,
    /// Desired sensor value `s_d`: m for cameras, N and N·m for force sensors.
    #[serde(deserialize_with = "crate::exact::array")]
    pub desired: [f64; 6],
    /// Time-varying `s_d(t)` (Sect. V): up to 16 `[t_s, [six values]]` points, linear between
    /// them and constant outside (empty: the constant `desired`).
    pub desired_profile: Vec<(f64, [f64; 6])>,
    /// `[task.switch]`: from a time on, the task is another sensor's (Sect. V switching).
    pub switch: Option<TaskSwitchSpec>,
}

impl Default for TaskSpec {
    fn default() -> Self {
        TaskSpec {
            sensor: 0,
            components: vec!["x".into()],
            desired: [0.0; 6],
            desired_profile: Vec::new(),
            switch: None,
        }
    }
}

/// `[task.switch]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskSwitchSpec {
    /// Index of the sensor the task switches to.
    pub to_sensor: usize,
    /// When, s.
    pub at_s: f64,
    /// Its counted components.
    pub to_components: Vec<String>,
    /// Its desired value: m for cameras, N and N·m for force sensors.
    #[serde(deserialize_with = "crate::exact::array")]
    pub to_desired: [f64; 6],
}

impl Default for TaskSwitchSpec {
    fn default() -> Self {
        TaskSwitchSpec {
            to_sensor: 1,
            at_s: 0.0,
            to_components: vec!["x".into()],
            to_desired: [0.0; 6],
        }
    }
}

/// `[metrics]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsSpec {
    /// Excluded from RMS/maximum error, s.
    pub startup_s: f64,
    /// Error beyond which a run has diverged, m.
    pub divergence_m: f64,
    /// Run the disturbance probe for the stability verdict.
    pub probe: bool,
    /// Probe displacement, m.
    pub probe_m: f64,
    /// Largest allowed remaining fraction of the probe's effect at the end.
    pub probe_decay: f64,
}

impl Default for MetricsSpec {
    fn default() -> Self {
        let m = MetricsConfig::default();
        MetricsSpec {
            startup_s: m.startup_ns as f64 * 1e-9,
            divergence_m: m.divergence_m,
            probe: m.probe,
            probe_m: m.probe_m,
            probe_decay: m.probe_decay,
        }
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "scenario".into(),
            seed: 1,
            duration_s: 20.0,
            robot: "kr6-2".into(),
            robot_urdf: None,
            start_joints_deg: None,
            plant: PlantSpec::default(),
            reference: ReferenceSpec::default(),
            environment: EnvironmentSpec::default(),
            sensor: vec![SensorSpec::default()],
            task: TaskSpec::default(),
            metrics: MetricsSpec::default(),
            limits: None,
            law: Vec::new(),
        }
    }
}

/// The paper's experiment (Sect. VI), built into the binary: KR 6/2 with KRC1 (12 ms, ≈ 80 ms),
/// camera fields every 20 ms with ≈ 30 ms from capture to use, radial component sensed, tool
/// turning back and forth around the base at 0.2 m/s.
pub const PAPER_CABLE: &str = include_str!("../../../../experiments/fig5_cable.toml");

impl EnvironmentSpec {
    /// The wall's or block's stiffness, N/m (`inf`: rigid), checked.
    pub fn stiffness(&self, c: &Check<'_>) -> Result<f64, ScenarioError> {
        if self.stiffness_n_m > 0.0 && !self.stiffness_n_m.is_nan() {
            Ok(self.stiffness_n_m)
        } else {
            Err(c.err(
                "environment.stiffness_n_m",
                self.stiffness_n_m,
                "must be > 0 (inf for rigid)",
            ))
        }
    }

    /// The stiffness of the surface a force sensor touches, N/m: a block's, a contour's wall's;
    /// `None` without a contact surface.
    pub fn contact_stiffness(&self, c: &Check<'_>) -> Result<Option<f64>, ScenarioError> {
        match (self.kind.as_str(), self.wall.as_str()) {
            ("block", _) | ("contour", "outside" | "inside") => self.stiffness(c).map(Some),
            _ => Ok(None),
        }
    }
}

/// A scenario resolved into what a law needs and what a run is judged on: the cell (robot,
/// position loop, sensors, task, start joints), the reference trajectory, the run length and
/// the metric settings. No world is built: the simulator adds its environment
/// (`outerloop_sim::scenario::ScenarioExt::build`), a robot run needs none.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The cell.
    pub cell: Cell,
    /// The reference trajectory `x_r(t)`.
    pub reference: ScenarioReference,
    /// Run length, ns.
    pub duration_ns: i64,
    /// Metrics.
    pub metrics: MetricsConfig,
}

impl Scenario {
    /// Parses scenario text; `file` names the source in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let s = toml::from_str(text).map_err(|e| toml_error(text, file, &e))?;
        let doc: toml::Table = toml::from_str(text).map_err(|e| toml_error(text, file, &e))?;
        acts::check_written(&doc, file).map_err(|mut e| {
            if let Some(l) = check::line_of(text, &e.field) {
                e.field = format!("line {l}: {}", e.field);
            }
            e
        })?;
        Ok(s)
    }

    /// The scenario as TOML text: every field that acts written out (defaults included), none
    /// that does not (a fixed reference has no arc), so it parses back to the same scenario.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        let mut doc = toml::Table::try_from(self)?;
        acts::strip_dead(&mut doc);
        toml::to_string(&doc)
    }

    /// Reads and parses a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = crate::input::read_text(path, crate::input::Kind::Scenario).map_err(|e| {
            ScenarioError {
                file: file.clone(),
                field: "file".into(),
                value: String::new(),
                // The error names the file already.
                reason: e
                    .strip_prefix(&format!("{file}: "))
                    .unwrap_or(&e)
                    .to_owned(),
            }
        })?;
        Self::parse(&text, &file)
    }

    /// The built-in paper experiment.
    pub fn paper_cable() -> Self {
        Self::parse(PAPER_CABLE, "<built-in fig5_cable>").unwrap_or_default()
    }
}
