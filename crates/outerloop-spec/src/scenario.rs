//! Scenarios in TOML: plain serde structs with defaults, validated after parsing with errors that
//! name the file, the field and the value, then resolved by [`Scenario::resolve`] into a
//! [`Cell`] (the simulator adds its environment and makes a simulation of it). Field-by-field documentation with units and defaults: `docs/scenarios.md`.
//!
//! Time fields are in milliseconds (`_ms`) or seconds (`_s`) as their names say, angles in
//! degrees (`_deg`), everything else SI; the simulator converts to nanoseconds and radians.

use std::fmt;
use std::path::Path;

use nalgebra::{Matrix6, Vector3};
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::kinematics::{Joints, Robot};
use outerloop::reference::{ArcSweep, ArcSweepParams, Fixed, Reference};
use outerloop::{Pose, Vec6};
use serde::{Deserialize, Serialize};

use crate::cell::Cell;
use crate::laws::{LawSpec, ScenarioReference};
use crate::plant::{MAX_DEAD_TIME, MAX_SUBSTEPS, PlantConfig};
use crate::sensor::{CameraConfig, ForceConfig, SensorConfig, Timing};
use crate::task::{MetricsConfig, Task, TaskSwitch};
use crate::time::{Periodic, ns_from_ms};

pub use crate::error::ScenarioError;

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
    /// Laws to run (in order).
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
pub const PAPER_CABLE: &str = include_str!("../../../experiments/fig5_cable.toml");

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

/// Validation helpers whose errors name the scenario file, the field and the value.
pub struct Check<'a> {
    file: &'a str,
}

impl<'a> Check<'a> {
    /// Checks for `file`.
    pub fn new(file: &'a str) -> Self {
        Check { file }
    }

    /// An error at `field` with `value`.
    pub fn err(&self, field: &str, value: impl fmt::Display, reason: &str) -> ScenarioError {
        ScenarioError {
            file: self.file.to_owned(),
            field: field.to_owned(),
            value: value.to_string(),
            reason: reason.to_owned(),
        }
    }

    /// A positive finite number.
    pub fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a positive finite number"))
        }
    }

    /// A finite number ≥ 0.
    pub fn non_negative(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a finite number ≥ 0"))
        }
    }

    /// Every value finite.
    pub fn finite(&self, field: &str, v: &[f64]) -> Result<(), ScenarioError> {
        match v.iter().find(|x| !x.is_finite()) {
            Some(x) => Err(self.err(field, x, "must be finite")),
            None => Ok(()),
        }
    }

    /// A probability in [0, 1].
    pub fn probability(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a probability in [0, 1]"))
        }
    }

    fn components(
        &self,
        field: &str,
        names: &[String],
        allowed: &[&str],
    ) -> Result<[bool; 6], ScenarioError> {
        let mut out = [false; 6];
        if names.is_empty() {
            return Err(self.err(field, "[]", "name at least one component"));
        }
        for n in names {
            match allowed.iter().position(|a| a == n) {
                Some(i) => out[i] = true,
                None => {
                    return Err(self.err(
                        field,
                        format!("\"{n}\""),
                        &format!("unknown component (use {})", allowed.join(", ")),
                    ));
                }
            }
        }
        Ok(out)
    }
}

fn mount(s: &SensorSpec) -> Pose {
    let a = s.mount_abc_deg.map(f64::to_radians);
    pose_from_xyz_abc(
        s.mount_xyz_m[0],
        s.mount_xyz_m[1],
        s.mount_xyz_m[2],
        a[0],
        a[1],
        a[2],
    )
}

/// A TOML parse error of `text` (from `file`) as an error naming the line, the key and its value.
pub fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> ScenarioError {
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
    let (field, value) = line
        .and_then(|l| key_at_line(text, l).map(|(k, v)| (format!("line {l}: {k}"), v)))
        .unwrap_or_else(|| {
            (
                line.map_or_else(|| "scenario".to_owned(), |l| format!("line {l}")),
                String::new(),
            )
        });
    ScenarioError {
        file: file.to_owned(),
        field,
        value,
        reason: e.message().replace('\n', " "),
    }
}

impl Scenario {
    /// Parses scenario text; `file` names the source in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ScenarioError> {
        toml::from_str(text).map_err(|e| toml_error(text, file, &e))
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

    /// Validates every field and resolves the cell. `file` names the source in errors and its
    /// folder resolves relative paths. `world` builds what the caller adds to the cell (the
    /// simulator: its environment), validated after the reference and before the sensors as it
    /// always was, so a file with several errors names the same one first.
    pub fn resolve<W>(
        &self,
        file: &str,
        world: impl FnOnce(&Check<'_>) -> Result<W, ScenarioError>,
    ) -> Result<(Resolved, W), ScenarioError> {
        crate::limits::check(self, file)?;
        crate::limits::check_work(self, 1, file)?;
        let c = Check { file };
        for (i, l) in self.law.iter().enumerate() {
            let name = l.display_name();
            if let Some(j) = self.law[..i].iter().position(|m| m.display_name() == name) {
                return Err(c.err(
                    &format!("law[{i}].name"),
                    format!("\"{name}\""),
                    &format!("law[{j}] has that name already: names must be unique (give `name`)"),
                ));
            }
        }
        let robot: Robot = match &self.robot_urdf {
            Some(_) if self.robot != Scenario::default().robot => {
                return Err(c.err(
                    "robot_urdf",
                    format!("with robot = \"{}\"", self.robot),
                    "give robot (a model's name) or robot_urdf (a file's chain), not both",
                ));
            }
            Some(u) => {
                let base = Path::new(file).parent().unwrap_or(Path::new("."));
                let path = base.join(&u.file);
                let text = crate::input::read_text(&path, crate::input::Kind::Urdf)
                    .map_err(|e| c.err("robot_urdf.file", format!("\"{}\"", u.file), &e))?;
                crate::robots::from_urdf(&text, &path.display().to_string(), &u.base, &u.tip)
                    .map_err(|e| c.err("robot_urdf", format!("\"{}\"", u.file), &e))?
            }
            None => crate::robots::by_name(&self.robot)
                .map_err(|e| c.err("robot", format!("\"{}\"", self.robot), &e))?,
        };
        // A URDF's continuous joint without <limit> has no speed: fk/ik need none, a run does.
        if let Some(j) = robot.unknown_speed_joint() {
            return Err(c.err(
                "robot_urdf",
                format!("A{}", j + 1),
                &format!(
                    "joint {} has no speed limit (a continuous joint without <limit velocity=…>): a run needs every joint's speed",
                    j + 1
                ),
            ));
        }
        let duration_s = c.positive("duration_s", self.duration_s)?;

        let p = &self.plant;
        let cycle_ns = ns_from_ms(c.positive("plant.cycle_ms", p.cycle_ms)?);
        if cycle_ns < 100_000 {
            return Err(c.err("plant.cycle_ms", p.cycle_ms, "must be at least 0.1 ms"));
        }
        if p.dead_time_cycles > MAX_DEAD_TIME {
            return Err(c.err(
                "plant.dead_time_cycles",
                p.dead_time_cycles,
                &format!("at most {MAX_DEAD_TIME}"),
            ));
        }
        if !(1..=MAX_SUBSTEPS).contains(&p.substeps) {
            return Err(c.err(
                "plant.substeps",
                p.substeps,
                &format!("must be in 1..={MAX_SUBSTEPS}"),
            ));
        }
        let speed_scale = c.positive("plant.speed_scale", p.speed_scale)?;
        let accel_time = c.positive("plant.accel_time_s", p.accel_time_s)?;
        c.finite(
            "plant.joint_compliance_rad_per_nm",
            &p.joint_compliance_rad_per_nm,
        )?;
        if let Some(v) = p.joint_compliance_rad_per_nm.iter().find(|v| **v < 0.0) {
            return Err(c.err("plant.joint_compliance_rad_per_nm", v, "must be ≥ 0"));
        }
        let max_speed = robot.max_speed.map(|v| v * speed_scale);
        let plant = PlantConfig {
            cycle_ns,
            dead_time_cycles: p.dead_time_cycles,
            filter_time_constant_s: c
                .non_negative("plant.filter_time_constant_ms", p.filter_time_constant_ms)?
                * 1e-3,
            loop_time_constant_s: c
                .non_negative("plant.loop_time_constant_ms", p.loop_time_constant_ms)?
                * 1e-3,
            substeps: p.substeps,
            max_speed,
            max_accel: max_speed.map(|v| v / accel_time),
            noise_std_rad: c.non_negative("plant.noise_std_rad", p.noise_std_rad)?,
            joint_compliance: p.joint_compliance_rad_per_nm,
            reports_actual: p.reports_actual,
        };

        let r = &self.reference;
        c.finite("reference.tool_abc_deg", &r.tool_abc_deg)?;
        let abc = r.tool_abc_deg.map(f64::to_radians);
        let orientation0 = pose_from_xyz_abc(0.0, 0.0, 0.0, abc[0], abc[1], abc[2]).rotation;
        let reference = match r.kind.as_str() {
            "arc" => ScenarioReference::Arc(
                ArcSweep::new(&ArcSweepParams {
                    radius_m: r.radius_m,
                    height_m: r.height_m,
                    speed_m_s: r.speed_m_s,
                    angle_min_rad: r.angle_min_deg.to_radians(),
                    angle_max_rad: r.angle_max_deg.to_radians(),
                    reversal_s: r.reversal_s,
                    orientation0,
                })
                .map_err(|e| match e {
                    outerloop::Error::InvalidValue {
                        field,
                        value,
                        reason,
                    } => {
                        let (field, value) = match field {
                            "angle_max_rad" => ("angle_max_deg", value.to_degrees()),
                            f => (f, value),
                        };
                        c.err(&format!("reference.{field}"), value, reason)
                    }
                    other => c.err("reference", "", &other.to_string()),
                })?,
            ),
            "fixed" => {
                c.finite("reference.xyz_m", &r.xyz_m)?;
                let mut x = pose_from_xyz_abc(0.0, 0.0, 0.0, abc[0], abc[1], abc[2]);
                x.translation.vector = Vector3::from(r.xyz_m);
                ScenarioReference::Fixed(Fixed(x))
            }
            other => {
                return Err(c.err("reference.kind", format!("\"{other}\""), "use arc or fixed"));
            }
        };

        let world = world(&c)?;
        let contact_stiffness_n_m = self.environment.contact_stiffness(&c)?;
        let sensors = self.build_sensors(&c)?;

        let t = &self.task;
        if t.sensor >= sensors.len() {
            return Err(c.err(
                "task.sensor",
                t.sensor,
                &format!("only {} sensor(s) defined", sensors.len()),
            ));
        }
        c.finite("task.desired", &t.desired)?;
        let components = c.components(
            "task.components",
            &t.components,
            &["x", "y", "z", "rx", "ry", "rz"],
        )?;
        if matches!(sensors[t.sensor], SensorConfig::Camera(_))
            && components[3..].iter().any(|&b| b)
        {
            return Err(c.err(
                "task.components",
                format!("{:?}", t.components),
                "a camera measures positions only (x, y, z)",
            ));
        }

        let switch = match &t.switch {
            None => None,
            Some(w) => {
                if w.to_sensor >= sensors.len() || w.to_sensor == t.sensor {
                    return Err(c.err(
                        "task.switch.to_sensor",
                        w.to_sensor,
                        "must name another sensor of the scenario",
                    ));
                }
                if !t.desired_profile.is_empty() {
                    return Err(c.err(
                        "task.switch",
                        "",
                        "a switched task cannot also have a desired_profile",
                    ));
                }
                c.finite("task.switch.to_desired", &w.to_desired)?;
                let at_s = c.non_negative("task.switch.at_s", w.at_s)?;
                let components = c.components(
                    "task.switch.to_components",
                    &w.to_components,
                    &["x", "y", "z", "rx", "ry", "rz"],
                )?;
                if components[3..].iter().any(|&b| b) {
                    return Err(c.err(
                        "task.switch.to_components",
                        format!("{:?}", w.to_components),
                        "a switched task steers positions or forces only (x, y, z)",
                    ));
                }
                Some(TaskSwitch {
                    at_ns: ns_from_ms(at_s * 1e3),
                    sensor: w.to_sensor,
                    components,
                    desired: Vec6::from(w.to_desired),
                })
            }
        };

        let m = &self.metrics;
        let metrics = MetricsConfig {
            startup_ns: ns_from_ms(c.non_negative("metrics.startup_s", m.startup_s)? * 1e3),
            divergence_m: c.positive("metrics.divergence_m", m.divergence_m)?,
            probe: m.probe,
            probe_m: c.positive("metrics.probe_m", m.probe_m)?,
            probe_decay: c.positive("metrics.probe_decay", m.probe_decay)?,
        };

        let q0 = match self.start_joints_deg {
            Some(q) => {
                c.finite("start_joints_deg", &q)?;
                let q: Joints = q.map(f64::to_radians);
                robot.check_limits(&q).map_err(|e| {
                    c.err(
                        "start_joints_deg",
                        format!("{:?}", self.start_joints_deg.unwrap_or_default()),
                        &e.to_string(),
                    )
                })?;
                q
            }
            None => default_start(&robot, &reference.pose(0), &c)?,
        };

        let profile = if t.desired_profile.is_empty() {
            None
        } else {
            let points: Vec<(i64, [f64; 6])> = t
                .desired_profile
                .iter()
                .map(|(ts, v)| (ns_from_ms(ts * 1e3), *v))
                .collect();
            Some(outerloop::reference::Profile::new(&points).map_err(|e| {
                c.err(
                    "task.desired_profile",
                    format!("{} points", points.len()),
                    &e.to_string(),
                )
            })?)
        };
        Ok((
            Resolved {
                cell: Cell {
                    robot,
                    plant,
                    sensors,
                    task: Task {
                        sensor: t.sensor,
                        components,
                        desired: Vec6::from(t.desired),
                        profile,
                        switch,
                    },
                    q0,
                    seed: self.seed,
                    contact_stiffness_n_m,
                },
                reference,
                duration_ns: ns_from_ms(duration_s * 1e3),
                metrics,
            },
            world,
        ))
    }

    fn build_sensors(&self, c: &Check<'_>) -> Result<Vec<SensorConfig>, ScenarioError> {
        if self.sensor.is_empty() {
            return Err(c.err("sensor", "[]", "define at least one [[sensor]]"));
        }
        let mut out = Vec::with_capacity(self.sensor.len());
        for (i, s) in self.sensor.iter().enumerate() {
            let f = |name: &str| format!("sensor[{i}].{name}");
            let period_ns = ns_from_ms(c.positive(&f("period_ms"), s.period_ms)?);
            let timing = Timing {
                schedule: Periodic {
                    period_ns,
                    phase_ns: ns_from_ms(c.non_negative(&f("phase_ms"), s.phase_ms)?),
                },
                delay_ns: ns_from_ms(c.non_negative(&f("delay_ms"), s.delay_ms)?),
                jitter_ns: ns_from_ms(c.non_negative(&f("jitter_ms"), s.jitter_ms)?),
                loss_probability: c.probability(&f("loss_probability"), s.loss_probability)?,
                stamp_error_ns: {
                    c.finite(&f("stamp_error_ms"), &[s.stamp_error_ms])?;
                    ns_from_ms(s.stamp_error_ms)
                },
            };
            if timing.jitter_ns > timing.delay_ns {
                return Err(c.err(
                    &f("jitter_ms"),
                    s.jitter_ms,
                    "must not exceed delay_ms (no sample can arrive before it is taken)",
                ));
            }
            c.finite(&f("mount_xyz_m"), &s.mount_xyz_m)?;
            c.finite(&f("mount_abc_deg"), &s.mount_abc_deg)?;
            let noise = c.non_negative(&f("noise_std"), s.noise_std)?;
            match s.kind.as_str() {
                "camera" => {
                    let m = c.components(&f("measured"), &s.measured, &["x", "y", "z"])?;
                    if s.lookahead_m.len() > outerloop::control::MAX_LOOKAHEAD {
                        return Err(c.err(
                            &f("lookahead_m"),
                            s.lookahead_m.len(),
                            &format!("at most {} rows", outerloop::control::MAX_LOOKAHEAD),
                        ));
                    }
                    c.finite(&f("lookahead_m"), &s.lookahead_m)?;
                    out.push(SensorConfig::Camera(CameraConfig {
                        timing,
                        mount: mount(s),
                        measured: [m[0], m[1], m[2]],
                        scale: c.positive(&f("scale"), s.scale)?,
                        noise_std_m: noise,
                        fov_half_width_m: c.positive(&f("fov_half_width_m"), s.fov_half_width_m)?,
                        lookahead_m: s.lookahead_m.clone(),
                    }));
                }
                "force" => {
                    c.finite(&f("tip_m"), &s.tip_m)?;
                    let mut diag = [0.0; 6];
                    for k in 0..3 {
                        diag[k] = c.positive(&f("compliance_m_per_n"), s.compliance_m_per_n[k])?;
                        diag[k + 3] =
                            c.positive(&f("compliance_rad_per_nm"), s.compliance_rad_per_nm[k])?;
                    }
                    out.push(SensorConfig::Force(Box::new(ForceConfig {
                        timing,
                        mount: mount(s),
                        tip_m: Vector3::from(s.tip_m),
                        compliance: Matrix6::from_diagonal(&Vec6::from(diag)),
                        noise_std_n: noise,
                    })));
                }
                other => {
                    return Err(c.err(&f("kind"), format!("\"{other}\""), "use camera or force"));
                }
            }
        }
        Ok(out)
    }
}

/// The least distance from a joint limit a default start keeps, rad (5°).
const START_MARGIN: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// The default start posture for the reference pose `x0`: the inverse kinematics nearest the
/// arm's home (an arm from a URDF: its zero posture); if that lies within 5° of a joint limit,
/// the solution within limits farthest from them. Refused naming the joint when every
/// solution lies within 5° of a limit (give `start_joints_deg`).
fn default_start(robot: &Robot, x0: &Pose, c: &Check<'_>) -> Result<Joints, ScenarioError> {
    let home = robot.home.unwrap_or([0.0; 6]);
    let near = robot
        .ik_nearest(x0, &home)
        .map_err(|e| c.err("reference", "", &format!("start pose not reachable: {e}")))?;
    if robot.limit_margin(&near) >= START_MARGIN {
        return Ok(near);
    }
    let best = robot
        .ik_all(x0)
        .ok()
        .into_iter()
        .flat_map(|s| s.as_slice().to_vec())
        .filter_map(|q| robot.within_turns(&q))
        .chain(std::iter::once(near))
        .max_by(|a, b| robot.limit_margin(a).total_cmp(&robot.limit_margin(b)))
        .unwrap_or(near);
    if robot.limit_margin(&best) < START_MARGIN {
        let j = (0..6)
            .min_by(|&a, &b| {
                let m =
                    |i: usize| (best[i] - robot.limits[i].min).min(robot.limits[i].max - best[i]);
                m(a).total_cmp(&m(b))
            })
            .unwrap_or(0);
        return Err(c.err(
            "start_joints_deg",
            "(default)",
            &format!(
                "every inverse-kinematics solution of the reference's start pose lies within 5° of a joint limit (the best: A{} at {:.1}°): give start_joints_deg",
                j + 1,
                best[j].to_degrees()
            ),
        ));
    }
    Ok(best)
}

/// The field (`law[4].n_d`) and value written on line `line` (1-based) of a TOML text, when
/// that line is a `key = value` line: the key after the enclosing `[table]` or the n-th
/// `[[array]]` header.
fn key_at_line(text: &str, line: usize) -> Option<(String, String)> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?;
    let code = here.split('#').next().unwrap_or("");
    let (key, value) = code.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let mut section = String::new();
    for l in lines[..line - 1].iter().rev() {
        let t = l.trim();
        if let Some(name) = t.strip_prefix("[[").and_then(|t| t.split("]]").next()) {
            let name = name.trim();
            let index = lines[..line - 1]
                .iter()
                .filter(|x| {
                    x.trim()
                        .strip_prefix("[[")
                        .and_then(|t| t.split("]]").next())
                        .map(str::trim)
                        == Some(name)
                })
                .count()
                - 1;
            section = format!("{name}[{index}].");
            break;
        }
        if let Some(name) = t.strip_prefix('[').and_then(|t| t.split(']').next()) {
            section = format!("{}.", name.trim());
            break;
        }
    }
    Some((format!("{section}{key}"), value.trim().to_owned()))
}
