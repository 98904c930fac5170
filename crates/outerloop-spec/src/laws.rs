//! Laws from scenario files: `[[law]]` tables turned into [`ControlLaw`]s on a [`Cell`]. What
//! only a simulation can offer a law (the eq. 20 oracle, identification and eq. 19's fit on
//! the simulated cell) comes through a [`World`]; a robot's world offers none of it.

use nalgebra::Vector3;
use outerloop::Pose;
use outerloop::control::ControlLaw;
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::laws::{
    DesiredPoseConfig, DesiredPoseLaw, FollowReference, FusionChannel, PdLaw, PoseSource, Smoothing,
};
use outerloop::predict::{
    Extrapolate, Hold, LookAheadPredictor, MotionKind, MotionModel, Predictor, Supervised,
};
use outerloop::reference::{ArcSweep, Fixed, Reference};
use outerloop::sensing::SensorModel;
use serde::{Deserialize, Serialize};

use crate::cell::Cell;
use crate::error::ScenarioError;
use crate::inner::InnerLoopParams;
use crate::learn::World;
use crate::sensor::SensorConfig;

/// The eq. 20 oracle of a world for a sensor model (see [`World::oracle`]).
type Oracle<'a> = dyn Fn(&SensorModel) -> Result<Box<dyn Predictor>, String> + 'a;

/// The reference trajectories a scenario can name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScenarioReference {
    /// The back-and-forth arc.
    Arc(ArcSweep),
    /// A fixed pose.
    Fixed(Fixed),
}

impl Reference for ScenarioReference {
    fn pose(&self, t_ns: i64) -> Pose {
        match self {
            ScenarioReference::Arc(a) => a.pose(t_ns),
            ScenarioReference::Fixed(f) => f.pose(t_ns),
        }
    }
}

/// `kind`: which law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// Eq. 1.
    Pd,
    /// Eqs. 6, 16–20.
    #[default]
    Desired,
    /// The reference alone (no sensor).
    Reference,
}

/// `predictor`: how the desired-pose law predicts the sensed object (Sect. IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PredictorKind {
    /// Order zero (eq. 5).
    #[default]
    Hold,
    /// Linear extrapolation over the grid latency.
    Linear,
    /// Eq. 19 with fitted coefficients.
    Extrapolate,
    /// Eq. 20 with the simulated environment's true path (an oracle).
    ReferencePath,
    /// A-priori model: constant velocity.
    Conveyor,
    /// A-priori model: parabola under gravity.
    Parabola,
    /// A-priori model: oscillation of known period.
    Oscillation,
    /// Sensors that see ahead (Sect. IV-C).
    LookAhead,
    /// The recommended causal predictor: a bank of Kalman predictors (hold, smoothing, first-
    /// and second-order extrapolation over decades of noise density, aware of the sensor's
    /// declared noise) from which the data choose online, each judged by its error at the
    /// measured capture-to-use delay; no latency or horizon to set
    /// ([`outerloop::predict::adaptive`], [`outerloop::predict::Supervised`]).
    Adaptive,
    /// `adaptive` without its online eq. 19 candidates: every candidate linear, so the law
    /// can be certified under switching ([`outerloop::predict::kalman_bank`]).
    KalmanBank,
}

/// `source`: where the desired-pose law takes the pose at the sensing instant from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// The measured pose at the sensing instant (eq. 6).
    #[default]
    Measured,
    /// The measured pose of the current cycle.
    IgnoreStamp,
    /// Eq. 16: `x_c(k − k_Δ)`.
    Commanded,
    /// `x_d(k − k_Δ)`.
    Desired,
    /// A loop model driven by the commands.
    Observer,
}

/// `feedforward`: `none`, `identify` (on the simulated plant) or a parameter file.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum FeedforwardSpec {
    /// No feedforward: `x_c = x_d(k)`.
    #[default]
    None,
    /// Identified on the scenario's simulated plant before the law starts.
    Identify,
    /// A file written by `outerloop identify` (relative to the scenario).
    File(String),
}

impl From<String> for FeedforwardSpec {
    fn from(s: String) -> Self {
        match s.as_str() {
            "none" => FeedforwardSpec::None,
            "identify" => FeedforwardSpec::Identify,
            _ => FeedforwardSpec::File(s),
        }
    }
}

impl From<FeedforwardSpec> for String {
    fn from(f: FeedforwardSpec) -> Self {
        f.to_string()
    }
}

/// The names as written in scenario files.
macro_rules! names {
    ($t:ty { $($v:ident => $n:literal),* $(,)? }) => {
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self { $(<$t>::$v => $n),* })
            }
        }
    };
}
names!(LawKind { Pd => "pd", Desired => "desired", Reference => "reference" });
names!(PredictorKind {
    Hold => "hold", Linear => "linear", Extrapolate => "extrapolate",
    ReferencePath => "reference-path", Conveyor => "conveyor", Parabola => "parabola",
    Oscillation => "oscillation", LookAhead => "look-ahead", Adaptive => "adaptive",
    KalmanBank => "kalman-bank",
});
names!(SourceKind {
    Measured => "measured", IgnoreStamp => "ignore-stamp", Commanded => "commanded",
    Desired => "desired", Observer => "observer",
});

impl std::fmt::Display for FeedforwardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FeedforwardSpec::None => f.write_str("none"),
            FeedforwardSpec::Identify => f.write_str("identify"),
            FeedforwardSpec::File(p) => f.write_str(p),
        }
    }
}

/// `[[law]]`: one law to run on the scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LawSpec {
    /// `pd` (eq. 1), `desired` (eqs. 6, 16–20) or `reference` (no sensor).
    pub kind: LawKind,
    /// Name in logs and summaries (default: the kind).
    pub name: Option<String>,
    /// PD: proportional gains per sensor-frame component.
    #[serde(deserialize_with = "crate::exact::array")]
    pub kp: [f64; 3],
    /// PD: derivative gains.
    #[serde(deserialize_with = "crate::exact::array")]
    pub kd: [f64; 3],
    /// PD: apply eq. 1 every control cycle with the newest sample (false: once per new
    /// sample, our reading of the paper; see docs/scenarios.md).
    pub pd_per_cycle: bool,
    /// Estimated sensor gain κ̂ (readings are multiplied by it).
    pub kappa: f64,
    /// Assumed sensing instant relative to the capture stamp, ms (eq. 13's Δk).
    pub time_offset_ms: f64,
    /// Desired law: `measured`, `ignore-stamp`, `commanded` (eq. 16: x_c(k − k_Δ)), `desired`
    /// (x_d(k − k_Δ), the feedforward's input) or `observer`.
    pub source: SourceKind,
    /// Eq. 16: `k_Δ`, cycles.
    pub k_delta: usize,
    /// Observer: dead time, cycles.
    pub observer_dead_time_cycles: usize,
    /// Observer: lag, ms.
    pub observer_time_constant_ms: f64,
    /// Desired law: `hold`, `linear`, `extrapolate` (eq. 19 fitted offline), `reference-path`
    /// (eq. 20 with the true path), `conveyor`, `parabola`, `oscillation`, `look-ahead`,
    /// `adaptive` (the recommended causal predictor: Kalman predictors and eq. 19 adapted
    /// online, chosen by the data) or `kalman-bank` (its Kalman predictors only: certifiable).
    pub predictor: PredictorKind,
    /// Future cycles computed each cycle.
    pub n_d: usize,
    /// Eq. 19: past values.
    pub n_p: usize,
    /// Eq. 19, linear and adaptive (its online eq. 19): grid latency, cycles (omit: derived
    /// from the sensor's timing, or the latency a `predictor_file` was fitted at; given with a
    /// file, it must agree with it).
    pub latency_cycles: Option<usize>,
    /// Eq. 19: contour seed of the test path it is fitted on.
    pub fit_contour_seed: u64,
    /// Eq. 19: length of the fitting run, s.
    pub fit_duration_s: f64,
    /// Eq. 19: ridge regularisation of the fit.
    pub ridge: f64,
    /// Motion models: forgetting factor per observation (with `supervise`, chosen from the
    /// data instead).
    pub forgetting: f64,
    /// Motion models: supervise the model against linear extrapolation (at
    /// `latency_cycles`), each judged by how well it predicted what the sensor later saw; the
    /// better one predicts, and a residual monitor hands over to linear extrapolation as soon
    /// as the model's errors exceed what its past accuracy explains
    /// ([`outerloop::predict::Supervised::monitored`]). The model's forgetting is chosen from
    /// the data ([`MotionModel::forgetting_from_data`]); with `estimate_period`, the model with
    /// the declared period and the one estimating it are both candidates.
    pub supervise: bool,
    /// Oscillation model: period, s (with `estimate_period`, the initial estimate).
    pub period_s: f64,
    /// Oscillation model: estimate the period online ([`MotionModel::estimating_period`]).
    pub estimate_period: bool,
    /// Parabola model: acceleration per sensor-frame component, m/s².
    #[serde(deserialize_with = "crate::exact::array")]
    pub gravity_m_s2: [f64; 3],
    /// Smooth the desired sensor value (Sect. IV-D).
    pub smoothing: bool,
    /// Smoothing: largest rate, m/s.
    pub smoothing_max_speed_m_s: f64,
    /// Smoothing: largest acceleration, m/s².
    pub smoothing_max_accel_m_s2: f64,
    /// Desired law: the inner loop's feedforward (eq. 15): `none`, `identify` (identified on
    /// the scenario's plant from an excitation run before the law starts), or the path of a
    /// parameter file written by `outerloop identify` (relative to the scenario file). With
    /// `source = "observer"` the observer then runs the identified loop model, and `n_d` is
    /// raised to the feedforward's horizon if smaller.
    pub feedforward: FeedforwardSpec,
    /// `feedforward = "identify"`: excitation length, s.
    pub identify_duration_s: f64,
    /// `feedforward = "identify"`: largest horizon scanned.
    pub identify_max_n_d: usize,
    /// Desired law: further sensors (scenario indices) fused into the object estimate, each
    /// weighted by the inverse of its declared noise variance (`noise_std²`) and predicted with
    /// the law's predictor. Their mounts must have the primary sensor's orientation.
    pub fuse: Vec<usize>,
    /// Fusion: the desired value of each fused sensor, in its own units (m for cameras, N for
    /// force sensors), sensor-frame x, y, z (omit: `task.desired`, for sensors of the
    /// primary's kind only).
    #[serde(deserialize_with = "crate::exact::rows")]
    pub fuse_desired: Vec<[f64; 3]>,
    /// Fusion: declared rate at which a sensor's estimate ages, m/s; weights become
    /// `1/(σ² + (rate·age)²)` (omit: weights from the noise alone).
    pub fusion_aging_m_per_s: Option<f64>,
    /// The sensor the law follows (scenario index; default: `task.sensor`).
    pub sensor: Option<usize>,
    /// Desired law with a feedforward that has a force term, on a force sensor: feed the term
    /// the desired contact torques `J(q_d)ᵀ·w_d` (false: no torques, the simpler alternative).
    pub contact_torque: bool,
    /// Desired law in a task with `[task.switch]`: duration of the C² blend from the first
    /// sensor's target to the second's, s (0: an instant switch).
    pub switch_ramp_s: f64,
    /// Desired law with `task.desired_profile`: feed the future desired poses with the profile's
    /// future values (false: every horizon uses the current value).
    pub profile_look_ahead: bool,
    /// Desired law with a force sensor: desired elasticity `E_d` per sensor-frame component,
    /// N/m (eq. 21 impedance around the reference; omit for force control).
    #[serde(default, deserialize_with = "crate::exact::option_array")]
    pub impedance_n_per_m: Option<[f64; 3]>,
    /// `predictor = "extrapolate"`: load `K_e` from this file (written by
    /// `outerloop fit-predictor`, relative to the scenario file) instead of fitting on a test
    /// path.
    pub predictor_file: Option<String>,
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec {
            kind: LawKind::Desired,
            name: None,
            kp: [0.3; 3],
            kd: [0.2; 3],
            pd_per_cycle: false,
            kappa: 1.0,
            time_offset_ms: 0.0,
            source: SourceKind::Measured,
            k_delta: 7,
            observer_dead_time_cycles: 1,
            observer_time_constant_ms: 68.0,
            predictor: PredictorKind::Hold,
            n_d: 0,
            n_p: 10,
            latency_cycles: None,
            fit_contour_seed: 1000,
            fit_duration_s: 60.0,
            ridge: 1e-6,
            forgetting: 0.99,
            supervise: false,
            period_s: 1.0,
            estimate_period: false,
            gravity_m_s2: [0.0; 3],
            smoothing: false,
            smoothing_max_speed_m_s: 0.1,
            smoothing_max_accel_m_s2: 1.0,
            feedforward: FeedforwardSpec::None,
            identify_duration_s: 60.0,
            identify_max_n_d: 20,
            predictor_file: None,
            impedance_n_per_m: None,
            profile_look_ahead: true,
            fuse: Vec::new(),
            fuse_desired: Vec::new(),
            fusion_aging_m_per_s: None,
            sensor: None,
            switch_ramp_s: 0.0,
            contact_torque: true,
        }
    }
}

/// The sensor model a law uses for the scenario's primary sensor (mount and measured components
/// as configured; compliance for force sensors).
pub fn sensor_model(cell: &Cell) -> SensorModel {
    sensor_model_of(cell, cell.task.sensor, &cell.task.components)
}

/// Declared measurement variance of sensor `i` per component, m² (floored at (1 µm)²).
fn noise_variance(cell: &Cell, i: usize) -> [f64; 3] {
    let sd = cell.sensors[i].noise_std().max(1e-6);
    [sd * sd; 3]
}

/// Declared measurement variance of the object coordinates the law derives from sensor
/// `model.sensor`, m² per component: the camera's noise, or a force sensor's noise through its
/// compliance (floored at (1 µm)²).
fn object_noise_variance(cell: &Cell, model: &SensorModel) -> [f64; 3] {
    let sd = cell.sensors[model.sensor].noise_std();
    std::array::from_fn(|c| {
        let c_m_per_n = model.compliance_m_per_n[c];
        let m = if c_m_per_n > 0.0 { sd * c_m_per_n } else { sd };
        m.max(1e-6).powi(2)
    })
}

/// The sensor model of sensor `i` measuring the counted `components` (the first three).
pub fn sensor_model_of(cell: &Cell, i: usize, c: &[bool; 6]) -> SensorModel {
    let mut m = SensorModel::position(i, *cell.sensors[i].mount(), [c[0], c[1], c[2]]);
    if let SensorConfig::Force(f) = &cell.sensors[i] {
        let d = f.compliance.diagonal();
        m.compliance_m_per_n = [d[0], d[1], d[2]];
    }
    m
}

impl LawSpec {
    /// Refuses a field that is set (differs from its default) where it cannot act: a field of
    /// another law kind, predictor or pose source, smoothing limits without smoothing,
    /// identification settings without `feedforward = "identify"`, an impedance on a component
    /// the task does not sense. Returns the field, its value and why.
    pub fn silent_field(&self, cell: &Cell) -> Option<(&'static str, String, String)> {
        let d = LawSpec::default();
        let desired_only = self.kind != LawKind::Desired;
        let mut checks: Vec<(&'static str, bool, String, String)> = vec![
            (
                "kp",
                self.kp != d.kp && self.kind != LawKind::Pd,
                format!("{:?}", self.kp),
                "only the PD law (kind = \"pd\") has gains".into(),
            ),
            (
                "kd",
                self.kd != d.kd && self.kind != LawKind::Pd,
                format!("{:?}", self.kd),
                "only the PD law (kind = \"pd\") has gains".into(),
            ),
            (
                "pd_per_cycle",
                self.pd_per_cycle && self.kind != LawKind::Pd,
                "true".into(),
                "only the PD law (kind = \"pd\") has it".into(),
            ),
        ];
        let not_desired = format!("does nothing for kind = \"{}\"", self.kind);
        for (f, set, v) in [
            (
                "source",
                self.source != d.source,
                format!("\"{}\"", self.source),
            ),
            (
                "predictor",
                self.predictor != d.predictor,
                format!("\"{}\"", self.predictor),
            ),
            (
                "feedforward",
                self.feedforward != d.feedforward,
                format!("\"{}\"", self.feedforward),
            ),
            ("n_d", self.n_d != d.n_d, self.n_d.to_string()),
            ("smoothing", self.smoothing, "true".into()),
            ("fuse", !self.fuse.is_empty(), format!("{:?}", self.fuse)),
            (
                "impedance_n_per_m",
                self.impedance_n_per_m.is_some(),
                format!("{:?}", self.impedance_n_per_m),
            ),
        ] {
            checks.push((f, set && desired_only, v, not_desired.clone()));
        }
        if self.kind == LawKind::Desired {
            let extrapolating = matches!(
                self.predictor,
                PredictorKind::Extrapolate
                    | PredictorKind::Linear
                    | PredictorKind::Adaptive
                    | PredictorKind::LookAhead
            );
            let fitted = self.predictor == PredictorKind::Extrapolate;
            let built_in_fit = fitted && self.predictor_file.is_none();
            let needs = |what: &str| format!("acts only with {what}");
            checks.extend([
                ("k_delta", self.k_delta != d.k_delta && !matches!(self.source, SourceKind::Commanded | SourceKind::Desired), self.k_delta.to_string(), needs("source = \"commanded\" or \"desired\"")),
                ("observer_dead_time_cycles", self.observer_dead_time_cycles != d.observer_dead_time_cycles && self.source != SourceKind::Observer, self.observer_dead_time_cycles.to_string(), needs("source = \"observer\"")),
                ("observer_time_constant_ms", self.observer_time_constant_ms != d.observer_time_constant_ms && self.source != SourceKind::Observer, self.observer_time_constant_ms.to_string(), needs("source = \"observer\"")),
                ("n_p", self.n_p != d.n_p && !fitted, self.n_p.to_string(), needs("predictor = \"extrapolate\"")),
                ("latency_cycles", self.latency_cycles.is_some() && !extrapolating && !self.supervise, format!("{:?}", self.latency_cycles), needs("predictor = \"extrapolate\", \"linear\", \"adaptive\" or \"look-ahead\" (its fallback), or a supervised motion model")),
                ("predictor_file", self.predictor_file.is_some() && !fitted, format!("{:?}", self.predictor_file), needs("predictor = \"extrapolate\"")),
                ("fit_contour_seed", self.fit_contour_seed != d.fit_contour_seed && !built_in_fit, self.fit_contour_seed.to_string(), needs("the built-in eq. 19 fit (predictor = \"extrapolate\" without predictor_file)")),
                ("fit_duration_s", self.fit_duration_s != d.fit_duration_s && !built_in_fit, self.fit_duration_s.to_string(), needs("the built-in eq. 19 fit (predictor = \"extrapolate\" without predictor_file)")),
                ("ridge", self.ridge != d.ridge && !built_in_fit, self.ridge.to_string(), needs("the built-in eq. 19 fit")),
                ("forgetting", self.forgetting != d.forgetting && !matches!(self.predictor, PredictorKind::Conveyor | PredictorKind::Parabola | PredictorKind::Oscillation), self.forgetting.to_string(), needs("a motion model (conveyor, parabola, oscillation)")),
                ("supervise", self.supervise && !matches!(self.predictor, PredictorKind::Conveyor | PredictorKind::Parabola | PredictorKind::Oscillation), "true".into(), needs("a motion model (conveyor, parabola, oscillation)")),
                ("forgetting", self.forgetting != d.forgetting && self.supervise, self.forgetting.to_string(), "is chosen from the data with supervise = true".into()),
                ("period_s", self.period_s != d.period_s && self.predictor != PredictorKind::Oscillation, self.period_s.to_string(), needs("predictor = \"oscillation\"")),
                ("estimate_period", self.estimate_period && self.predictor != PredictorKind::Oscillation, "true".into(), needs("predictor = \"oscillation\"")),
                ("gravity_m_s2", self.gravity_m_s2 != d.gravity_m_s2 && self.predictor != PredictorKind::Parabola, format!("{:?}", self.gravity_m_s2), needs("predictor = \"parabola\"")),
                ("smoothing_max_speed_m_s", self.smoothing_max_speed_m_s != d.smoothing_max_speed_m_s && !self.smoothing, self.smoothing_max_speed_m_s.to_string(), needs("smoothing = true")),
                ("smoothing_max_accel_m_s2", self.smoothing_max_accel_m_s2 != d.smoothing_max_accel_m_s2 && !self.smoothing, self.smoothing_max_accel_m_s2.to_string(), needs("smoothing = true")),
                ("identify_duration_s", self.identify_duration_s != d.identify_duration_s && self.feedforward != FeedforwardSpec::Identify, self.identify_duration_s.to_string(), needs("feedforward = \"identify\"")),
                ("identify_max_n_d", self.identify_max_n_d != d.identify_max_n_d && self.feedforward != FeedforwardSpec::Identify, self.identify_max_n_d.to_string(), needs("feedforward = \"identify\"")),
                ("switch_ramp_s", self.switch_ramp_s != d.switch_ramp_s && cell.task.switch.is_none(), self.switch_ramp_s.to_string(), needs("a [task.switch]")),
                ("fuse_desired", !self.fuse_desired.is_empty() && self.fuse.is_empty(), format!("{:?}", self.fuse_desired), needs("fused sensors (fuse = [...])")),
                ("profile_look_ahead", !self.profile_look_ahead && cell.task.profile.is_none(), "false".into(), needs("task.desired_profile")),
            ]);
            if let Some(e) = self.impedance_n_per_m
                && let Some(c) = (0..3).find(|&c| e[c] != 0.0 && !cell.task.components[c])
            {
                checks.push((
                    "impedance_n_per_m",
                    true,
                    format!("{e:?}"),
                    format!(
                        "component {} is not in task.components: an impedance acts only on a sensed component",
                        ["x", "y", "z"][c]
                    ),
                ));
            }
        }
        checks
            .into_iter()
            .find(|(_, set, _, _)| *set)
            .map(|(f, _, v, why)| (f, v, why))
    }

    /// The grid latency of eq. 19 and linear extrapolation for sensor `sensor`, cycles:
    /// `latency_cycles`, or the oldest its newest sample can be when a cycle uses it —
    /// `⌈(delay + jitter + period) / T⌉` — so that the grid never lies beyond the newest
    /// observation (where it would be extrapolated before eq. 19 extrapolates again).
    pub fn latency(&self, cell: &Cell, sensor: usize) -> usize {
        self.latency_cycles.unwrap_or_else(|| {
            let t = cell.sensors.get(sensor).map(|c| *c.timing());
            let age_ns = t.map_or(0, |t| t.delay_ns + t.jitter_ns + t.schedule.period_ns);
            let cycle = cell.plant.cycle_ns.max(1);
            ((age_ns + cycle - 1) / cycle).max(1) as usize
        })
    }

    /// The name used in outputs.
    pub fn display_name(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.kind.to_string())
    }

    /// The law's primary sensor and its model (κ̂ and Δt̂ applied), after checking the fields
    /// every kind shares.
    pub(crate) fn primary_model(
        &self,
        cell: &Cell,
        file: &str,
        field: &str,
    ) -> Result<(usize, SensorModel), ScenarioError> {
        let err = |f: &str, v: String, reason: &str| ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.{f}"),
            value: v,
            reason: reason.to_owned(),
        };
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(err("kappa", self.kappa.to_string(), "must be positive"));
        }
        if !self.time_offset_ms.is_finite() {
            return Err(err(
                "time_offset_ms",
                self.time_offset_ms.to_string(),
                "must be finite",
            ));
        }
        let primary = self.sensor.unwrap_or(cell.task.sensor);
        if primary >= cell.sensors.len() {
            return Err(err(
                "sensor",
                primary.to_string(),
                "the scenario has no sensor with this index",
            ));
        }
        let mut model = sensor_model_of(cell, primary, &cell.task.components);
        model.kappa = self.kappa;
        model.time_offset_ns = (self.time_offset_ms * 1e6).round() as i64;
        Ok((primary, model))
    }

    /// The predictor of the primary sensor exactly as [`LawSpec::build_prepared`] builds it (at
    /// the law's horizon), for a certificate; an eq. 20 oracle is not offered (`Err`).
    pub fn primary_predictor(
        &self,
        prepared: &Prepared,
        cell: &Cell,
    ) -> Result<Box<dyn Predictor>, String> {
        let (_, model) = self
            .primary_model(cell, "certificate", "law")
            .map_err(|e| e.to_string())?;
        let (_, n_d) = self.source_and_horizon(prepared).map_err(str::to_owned)?;
        let spec = LawSpec {
            n_d,
            ..self.clone()
        };
        let oracle = |_: &SensorModel| Err("the oracle is not certified".to_owned());
        spec.predictor(
            prepared.extrapolation.as_ref(),
            cell,
            &oracle,
            &model,
            "certificate",
            "law",
        )
        .map_err(|e| e.to_string())
    }

    /// Builds the law on `cell` from what [`LawSpec::prepare`] learned (no scenario: everything
    /// learned is in `prepared`); `world` offers the oracle predictor, if it has one.
    pub fn build_prepared(
        &self,
        prepared: &Prepared,
        cell: &Cell,
        reference: ScenarioReference,
        world: &dyn World,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn ControlLaw + Send>, ScenarioError> {
        let err = |f: &str, v: String, reason: &str| ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.{f}"),
            value: v,
            reason: reason.to_owned(),
        };
        let name = self.display_name();
        if let Some((f, v, why)) = self.silent_field(cell) {
            return Err(err(f, v, &why));
        }
        let (primary, model) = self.primary_model(cell, file, field)?;
        let oracle = |m: &SensorModel| world.oracle(reference, m);
        // The task's switch applies to laws that follow the task's sensor.
        let switch = cell.task.switch.filter(|_| primary == cell.task.sensor);
        let desired = Vector3::new(
            cell.task.desired[0],
            cell.task.desired[1],
            cell.task.desired[2],
        );
        let robot = cell.robot.clone();
        match self.kind {
            LawKind::Reference => Ok(Box::new(Named(
                name,
                FollowReference::new(robot, reference),
            ))),
            LawKind::Pd => {
                if switch.is_some() {
                    return Err(err(
                        "kind",
                        "\"pd\"".into(),
                        "the PD law follows one sensor and cannot switch: set its sensor = i",
                    ));
                }
                for (f, v) in [("kp", self.kp), ("kd", self.kd)] {
                    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                        return Err(err(f, x.to_string(), "must be finite"));
                    }
                }
                let mut pd = PdLaw::new(name, robot, reference, model, desired, self.kp, self.kd);
                if self.pd_per_cycle {
                    pd = pd.per_cycle();
                }
                Ok(match cell.task.profile {
                    Some(p) => Box::new(pd.with_desired_profile(p)),
                    None => Box::new(pd),
                })
            }
            LawKind::Desired => {
                let params = prepared.inner.clone();
                let (source, n_d) = self
                    .source_and_horizon(prepared)
                    .map_err(|why| err("source", format!("\"{}\"", self.source), why))?;
                let spec = LawSpec {
                    n_d,
                    ..self.clone()
                };
                let predictor = spec.predictor(
                    prepared.extrapolation.as_ref(),
                    cell,
                    &oracle,
                    &model,
                    file,
                    field,
                )?;
                let smoothing = self.smoothing.then_some(Smoothing {
                    max_speed_m_s: self.smoothing_max_speed_m_s,
                    max_accel_m_s2: self.smoothing_max_accel_m_s2,
                });
                let cfg = DesiredPoseConfig {
                    cycle_ns: cell.plant.cycle_ns,
                    n_d,
                    source,
                    history_s: 2.0,
                    smoothing,
                };
                let mut law =
                    DesiredPoseLaw::new(name, robot, reference, model, desired, predictor, cfg)
                        .map_err(|e| err("kind", "\"desired\"".into(), &e.to_string()))?;
                // A further sensor with the law's predictor (fitted on that sensor for eq. 19),
                // weighted by its declared noise variance.
                let channel = |f: &str, j: usize, components: &[bool; 6], desired: &[f64]| {
                    if j >= cell.sensors.len() || j == primary {
                        return Err(err(
                            f,
                            j.to_string(),
                            "must name another sensor of the scenario",
                        ));
                    }
                    let mut model = sensor_model_of(cell, j, components);
                    model.kappa = self.kappa;
                    Ok(FusionChannel {
                        model,
                        predictor: spec.predictor(
                            prepared.channel(j),
                            cell,
                            &oracle,
                            &model,
                            file,
                            field,
                        )?,
                        variance_m2: noise_variance(cell, j),
                        desired: Vector3::new(desired[0], desired[1], desired[2]),
                        // Out of contact a force sensor says nothing about the surface: below
                        // three noise deviations a reading is not an observation.
                        contact_threshold_n: match &cell.sensors[j] {
                            SensorConfig::Force(f) => Some(3.0 * f.noise_std_n),
                            SensorConfig::Camera(_) => None,
                        },
                    })
                };
                if !self.fuse.is_empty() {
                    if cell.task.profile.is_some() {
                        return Err(err(
                            "fuse",
                            format!("{:?}", self.fuse),
                            "fused sensors keep task.desired: not combinable with task.desired_profile",
                        ));
                    }
                    // Fusion weighs by the declared noise: every fused sensor and the primary
                    // must declare one (a 0 would take all the weight).
                    for &j in std::iter::once(&primary).chain(&self.fuse) {
                        if cell.sensors.get(j).is_some_and(|c| c.noise_std() <= 0.0) {
                            return Err(err(
                                "fuse",
                                format!("{:?}", self.fuse),
                                &format!(
                                    "sensor {j} declares noise_std = 0: fusion weighs sensors by their declared noise, so give each fused sensor its noise_std"
                                ),
                            ));
                        }
                    }
                    if !self.fuse_desired.is_empty() && self.fuse_desired.len() != self.fuse.len() {
                        return Err(err(
                            "fuse_desired",
                            format!("{:?}", self.fuse_desired),
                            &format!(
                                "needs one value per fused sensor ({} for fuse = {:?})",
                                self.fuse.len(),
                                self.fuse
                            ),
                        ));
                    }
                    let is_force =
                        |j: usize| matches!(cell.sensors.get(j), Some(SensorConfig::Force(_)));
                    let channels = self
                        .fuse
                        .iter()
                        .enumerate()
                        .map(|(n, &j)| {
                            let own = match self.fuse_desired.get(n) {
                                Some(v) => *v,
                                None if is_force(j) != is_force(primary) => {
                                    return Err(err(
                                        "fuse_desired",
                                        "[]".into(),
                                        &format!(
                                            "sensor {j} is a {} and the primary a {}: its desired value has other units (N or m), give fuse_desired",
                                            if is_force(j) { "force sensor" } else { "camera" },
                                            if is_force(primary) { "force sensor" } else { "camera" }
                                        ),
                                    ));
                                }
                                None => [desired[0], desired[1], desired[2]],
                            };
                            channel("fuse", j, &cell.task.components, &own)
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    law = law
                        .with_fusion(noise_variance(cell, primary), channels)
                        .map_err(|e| err("fuse", format!("{:?}", self.fuse), &e.to_string()))?;
                    if let Some(a) = self.fusion_aging_m_per_s {
                        law = law.with_fusion_aging(a).map_err(|e| {
                            err("fusion_aging_m_per_s", a.to_string(), &e.to_string())
                        })?;
                    }
                } else if let Some(a) = self.fusion_aging_m_per_s {
                    return Err(err(
                        "fusion_aging_m_per_s",
                        a.to_string(),
                        "needs fused sensors (fuse = [...])",
                    ));
                }
                if let Some(w) = switch {
                    if !self.fuse.is_empty() {
                        return Err(err(
                            "fuse",
                            format!("{:?}", self.fuse),
                            "cannot be combined with a switched task",
                        ));
                    }
                    let ns = |s: f64| (s * 1e9).round() as i64;
                    // A switched-to force sensor approaches the surface on its out-of-contact
                    // readings (the force law's approach), so no contact gating here.
                    let ch = FusionChannel {
                        contact_threshold_n: None,
                        ..channel(
                            "task.switch.to_sensor",
                            w.sensor,
                            &w.components,
                            w.desired.as_slice(),
                        )?
                    };
                    law = law
                        .with_switch(ch, w.at_ns, ns(self.switch_ramp_s))
                        .map_err(|e| {
                            err(
                                "switch_ramp_s",
                                self.switch_ramp_s.to_string(),
                                &e.to_string(),
                            )
                        })?;
                }
                if let Some(p) = cell.task.profile {
                    law = law.with_desired_profile(p, self.profile_look_ahead);
                }
                if let Some(e) = self.impedance_n_per_m {
                    law = law.with_impedance(e).map_err(|er| {
                        err("impedance_n_per_m", format!("{e:?}"), &er.to_string())
                    })?;
                }
                if let Some(p) = params {
                    let ff_err = |e: outerloop::Error| {
                        err(
                            "feedforward",
                            format!("\"{}\"", self.feedforward),
                            &e.to_string(),
                        )
                    };
                    law = p
                        .feedforward()
                        .and_then(|ff| law.with_feedforward(Box::new(ff)))
                        .map_err(ff_err)?;
                    // A force term and a force sensor: feed it the desired contact torques.
                    if let (true, false, SensorConfig::Force(f)) = (
                        self.contact_torque,
                        p.k_tau.is_empty(),
                        &cell.sensors[primary],
                    ) {
                        law = law.with_contact_torque(f.tip_m).map_err(ff_err)?;
                    }
                }
                Ok(Box::new(law))
            }
        }
    }

    /// The desired-pose law's pose source and horizon `n_d` with what `prepared` holds: an
    /// identified loop model replaces the observer's declared one, and the feedforward's
    /// horizon raises `n_d`.
    pub fn source_and_horizon(
        &self,
        prepared: &Prepared,
    ) -> Result<(PoseSource, usize), &'static str> {
        let inner = prepared.inner.as_ref();
        let source = match self.source {
            SourceKind::Measured => PoseSource::Measured,
            SourceKind::IgnoreStamp => PoseSource::MeasuredIgnoringStamp,
            SourceKind::Commanded => PoseSource::Commanded {
                k_delta: self.k_delta,
            },
            SourceKind::Desired => PoseSource::Desired {
                k_delta: self.k_delta,
            },
            SourceKind::Observer => PoseSource::Observer(match inner {
                Some(p) => p.observer.model(),
                None => outerloop::feedforward::LagModel {
                    dead_time_cycles: self.observer_dead_time_cycles,
                    time_constant_s: self.observer_time_constant_ms * 1e-3,
                    rms_error_rad: 0.0,
                },
            }),
        };
        Ok((source, inner.map_or(self.n_d, |p| p.n_d.max(self.n_d))))
    }

    /// The predictor; `extrapolation` is the prepared eq. 19 of this sensor, `oracle` the
    /// world's eq. 20 oracle for a sensor model.
    fn predictor(
        &self,
        extrapolation: Option<&Extrapolate>,
        cell: &Cell,
        oracle: &Oracle<'_>,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn Predictor>, ScenarioError> {
        let err = |f: &str, v: String, reason: String| ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.{f}"),
            value: v,
            reason,
        };
        let cycle = cell.plant.cycle_ns;
        let adaptive = || {
            outerloop::predict::adaptive(
                object_noise_variance(cell, model),
                model.measured,
                self.latency(cell, model.sensor),
                cycle,
                self.n_d,
            )
            .map_err(|e| {
                err(
                    "predictor",
                    format!("\"{}\"", self.predictor),
                    e.to_string(),
                )
            })
        };
        Ok(match self.predictor {
            PredictorKind::Hold => Box::new(Hold::default()),
            PredictorKind::Linear => Box::new(
                Extrapolate::linear(self.latency(cell, model.sensor), cycle, self.n_d).map_err(
                    |e| {
                        err(
                            "latency_cycles",
                            self.latency(cell, model.sensor).to_string(),
                            e.to_string(),
                        )
                    },
                )?,
            ),
            PredictorKind::Extrapolate => match extrapolation {
                Some(e) => Box::new(e.clone()),
                None => {
                    return Err(err(
                        "predictor",
                        "\"extrapolate\"".into(),
                        "eq. 19 was not prepared for this sensor (build with LawSpec::prepare first)".into(),
                    ));
                }
            },
            PredictorKind::ReferencePath => oracle(model)
                .map_err(|why| err("predictor", format!("\"{}\"", self.predictor), why))?,
            PredictorKind::Conveyor | PredictorKind::Parabola | PredictorKind::Oscillation => {
                let kind = match self.predictor {
                    PredictorKind::Conveyor => MotionKind::Conveyor,
                    PredictorKind::Parabola => MotionKind::Parabola {
                        gravity: self.gravity_m_s2,
                    },
                    _ => MotionKind::Oscillation {
                        period_s: self.period_s,
                    },
                };
                // The noisiest measured component's variance: what the data are judged against.
                let r = object_noise_variance(cell, model);
                let r = (0..3)
                    .filter(|&c| model.measured[c])
                    .map(|c| r[c])
                    .fold(0.0, f64::max);
                let motion = |forgetting: f64, estimate_period: bool| {
                    let m = MotionModel::new(kind, forgetting)?;
                    if estimate_period {
                        m.estimating_period(r)
                    } else {
                        Ok(m)
                    }
                };
                let motion_err = |e: outerloop::Error| {
                    err(
                        "predictor",
                        format!("\"{}\"", self.predictor),
                        e.to_string(),
                    )
                };
                if self.supervise {
                    let fallback =
                        Extrapolate::linear(self.latency(cell, model.sensor), cycle, self.n_d)
                            .map_err(|e| {
                                err(
                                    "latency_cycles",
                                    self.latency(cell, model.sensor).to_string(),
                                    e.to_string(),
                                )
                            })?;
                    let mut bank: Vec<Box<dyn Predictor>> = vec![Box::new(fallback)];
                    let periods: &[bool] = if self.estimate_period {
                        &[false, true]
                    } else {
                        &[false]
                    };
                    for &estimate in periods {
                        let m = motion(self.forgetting, estimate)
                            .and_then(|m| m.forgetting_from_data(r))
                            .map_err(motion_err)?;
                        bank.push(Box::new(m));
                    }
                    Box::new(
                        Supervised::new(bank)
                            .map_err(|e| err("supervise", "true".into(), e.to_string()))?
                            .monitored()
                            .judged_at(outerloop::predict::ADAPTIVE_JUDGED),
                    )
                } else {
                    Box::new(motion(self.forgetting, self.estimate_period).map_err(motion_err)?)
                }
            }
            // Beyond the rows, or with none ahead, the recommended causal predictor.
            PredictorKind::LookAhead => {
                Box::new(LookAheadPredictor::new(Some(Box::new(adaptive()?))))
            }
            PredictorKind::Adaptive => Box::new(adaptive()?),
            PredictorKind::KalmanBank => Box::new(
                outerloop::predict::kalman_bank(object_noise_variance(cell, model), model.measured)
                    .map_err(|e| {
                        err(
                            "predictor",
                            format!("\"{}\"", self.predictor),
                            e.to_string(),
                        )
                    })?,
            ),
        })
    }
}

/// What a law learned before it runs (see [`LawSpec::prepare`]).
#[derive(Debug, Clone, Default)]
pub struct Prepared {
    /// The inner loop's feedforward gains and loop model (`feedforward` not `none`).
    pub inner: Option<InnerLoopParams>,
    /// The primary sensor's eq. 19 coefficients (`predictor = "extrapolate"`).
    pub extrapolation: Option<Extrapolate>,
    /// Eq. 19 of each fused or switched-to sensor, by scenario index.
    pub channels: Vec<(usize, Extrapolate)>,
    /// Where each part came from, one line each (provenance of the files, or the simulation).
    pub origins: Vec<String>,
    /// The files among them whose provenance says they were fitted on a simulation (`drive`
    /// refuses them unless its config says `simulated_artifacts = true`).
    pub simulated_files: Vec<String>,
}

impl Prepared {
    /// Eq. 19 prepared for sensor `j` (a fused or switched-to sensor).
    pub fn channel(&self, j: usize) -> Option<&Extrapolate> {
        self.channels.iter().find(|(k, _)| *k == j).map(|(_, e)| e)
    }
}

/// A law under another name.
struct Named<L>(String, L);

impl<L: ControlLaw> ControlLaw for Named<L> {
    fn name(&self) -> &str {
        &self.0
    }
    fn reset(&mut self, q0: &outerloop::kinematics::Joints, t0: i64) -> outerloop::Result<()> {
        self.1.reset(q0, t0)
    }
    fn step(
        &mut self,
        input: &outerloop::control::CycleInput<'_>,
        output: &mut outerloop::control::CycleOutput,
    ) -> outerloop::Result<()> {
        self.1.step(input, output)
    }
    fn finished(&self) -> bool {
        self.1.finished()
    }
    fn sent(&mut self, q_sent: &outerloop::kinematics::Joints, t_ns: i64) {
        self.1.sent(q_sent, t_ns)
    }
}

/// A fixed pose from position (m) and KUKA A B C (deg).
pub fn fixed_pose(xyz: [f64; 3], abc_deg: [f64; 3]) -> Pose {
    let a = abc_deg.map(f64::to_radians);
    pose_from_xyz_abc(xyz[0], xyz[1], xyz[2], a[0], a[1], a[2])
}

pub use crate::predictor_file::{ExtrapolationFile, MAX_HORIZONS, MAX_LATENCY_CYCLES};
