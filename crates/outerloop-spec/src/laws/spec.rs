//! The typed law: [`LawSpec`] by kind, and the parts of a desired-pose law ([`SourceSpec`],
//! [`PredictorSpec`], [`SmoothingSpec`], [`FeedforwardSpec`]), each with only its own fields.

use serde::{Deserialize, Serialize};

use crate::cell::Cell;

use super::*;

/// `[[law]]`: one law to run on the scenario, by `kind`. Each kind, pose source and
/// predictor carries only its own fields, so a field set where it cannot act has nowhere to
/// go; the file's flat table is read into these types by [`flat`] (which refuses such a field
/// and says where it acts).
// Read once per run and never on the control path: its size does not matter, direct matching does.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum LawSpec {
    /// Eq. 1.
    Pd(PdSpec),
    /// Eqs. 6, 16–20.
    Desired(DesiredSpec),
    /// The reference alone (no sensor).
    Reference(ReferenceSpec),
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec::Desired(DesiredSpec::default())
    }
}

/// What the sensor-driven kinds share: how the sensor is read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Sensing {
    /// Estimated sensor gain κ̂ (readings are multiplied by it).
    pub kappa: f64,
    /// Assumed sensing instant relative to the capture stamp, ms (eq. 13's Δk).
    pub time_offset_ms: f64,
    /// The sensor the law follows (scenario index; default: `task.sensor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor: Option<usize>,
}

impl Default for Sensing {
    fn default() -> Self {
        Sensing {
            kappa: 1.0,
            time_offset_ms: 0.0,
            sensor: None,
        }
    }
}

/// `kind = "pd"`: eq. 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PdSpec {
    /// Name in logs and summaries (default: the kind).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// κ̂, Δt̂ and the sensor.
    pub sensing: Sensing,
    /// Proportional gains per sensor-frame component.
    #[serde(deserialize_with = "crate::exact::array")]
    pub kp: [f64; 3],
    /// Derivative gains.
    #[serde(deserialize_with = "crate::exact::array")]
    pub kd: [f64; 3],
    /// Apply eq. 1 every control cycle with the newest sample (false: once per new sample,
    /// our reading of the paper; see docs/scenarios.md).
    pub pd_per_cycle: bool,
}

impl Default for PdSpec {
    fn default() -> Self {
        PdSpec {
            name: None,
            sensing: Sensing::default(),
            kp: [0.3; 3],
            kd: [0.2; 3],
            pd_per_cycle: false,
        }
    }
}

/// `kind = "reference"`: the reference alone.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReferenceSpec {
    /// Name in logs and summaries (default: the kind).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// `kind = "desired"` (the default): eqs. 6, 16–20, 21.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DesiredSpec {
    /// Name in logs and summaries (default: the kind).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// κ̂, Δt̂ and the sensor.
    pub sensing: Sensing,
    /// `source`: where the pose at the sensing instant comes from, with its fields.
    pub source: SourceSpec,
    /// `predictor`: how the sensed object is predicted, with its fields.
    pub predictor: PredictorSpec,
    /// Future cycles computed each cycle.
    pub n_d: usize,
    /// Smooth the desired sensor value (Sect. IV-D): `smoothing = true` and its limits.
    #[serde(with = "flag")]
    pub smoothing: Option<SmoothingSpec>,
    /// The inner loop's feedforward (eq. 15): `none`, `identify` (identified on the scenario's
    /// plant from an excitation run before the law starts), or the path of a parameter file
    /// written by `outerloop identify` (relative to the scenario file). With
    /// `source = "observer"` the observer then runs the identified loop model, and `n_d` is
    /// raised to the feedforward's horizon if smaller.
    pub feedforward: FeedforwardSpec,
    /// Further sensors (scenario indices) fused into the object estimate, each weighted by the
    /// inverse of its declared noise variance (`noise_std²`) and predicted with the law's
    /// predictor. Their mounts must have the primary sensor's orientation.
    pub fuse: Vec<usize>,
    /// Fusion: the desired value of each fused sensor, in its own units (m for cameras, N for
    /// force sensors), sensor-frame x, y, z (omit: `task.desired`, for sensors of the
    /// primary's kind only).
    #[serde(deserialize_with = "crate::exact::rows")]
    pub fuse_desired: Vec<[f64; 3]>,
    /// Fusion: declared rate at which a sensor's estimate ages, m/s; weights become
    /// `1/(σ² + (rate·age)²)` (omit: weights from the noise alone).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fusion_aging_m_per_s: Option<f64>,
    /// With a feedforward that has a force term, on a force sensor: feed the term the desired
    /// contact torques `J(q_d)ᵀ·w_d` (false: no torques, the simpler alternative).
    pub contact_torque: bool,
    /// In a task with `[task.switch]`: duration of the C² blend from the first sensor's target
    /// to the second's, s (0: an instant switch).
    pub switch_ramp_s: f64,
    /// With `task.desired_profile`: feed the future desired poses with the profile's future
    /// values (false: every horizon uses the current value).
    pub profile_look_ahead: bool,
    /// With a force sensor: desired elasticity `E_d` per sensor-frame component, N/m (eq. 21
    /// impedance around the reference; omit for force control).
    #[serde(
        default,
        deserialize_with = "crate::exact::option_array",
        skip_serializing_if = "Option::is_none"
    )]
    pub impedance_n_per_m: Option<[f64; 3]>,
}

impl Default for DesiredSpec {
    fn default() -> Self {
        DesiredSpec {
            name: None,
            sensing: Sensing::default(),
            source: SourceSpec::Measured,
            predictor: PredictorSpec::Hold,
            n_d: 0,
            smoothing: None,
            feedforward: FeedforwardSpec::None,
            fuse: Vec::new(),
            fuse_desired: Vec::new(),
            fusion_aging_m_per_s: None,
            contact_torque: true,
            switch_ramp_s: 0.0,
            profile_look_ahead: true,
            impedance_n_per_m: None,
        }
    }
}

/// `smoothing = true`: the limits of the smoothed desired sensor value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SmoothingSpec {
    /// Largest rate, m/s.
    pub smoothing_max_speed_m_s: f64,
    /// Largest acceleration, m/s².
    pub smoothing_max_accel_m_s2: f64,
}

impl Default for SmoothingSpec {
    fn default() -> Self {
        SmoothingSpec {
            smoothing_max_speed_m_s: 0.1,
            smoothing_max_accel_m_s2: 1.0,
        }
    }
}

/// `Option<T>` written as `false` or `T`'s table (the grouped form of a flag with fields).
mod flag {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Form<T> {
        Off(bool),
        On(T),
    }

    pub fn serialize<T: Serialize, S: Serializer>(v: &Option<T>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_bool(false),
            Some(t) => t.serialize(s),
        }
    }

    pub fn deserialize<'de, T: Deserialize<'de>, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<T>, D::Error> {
        match Form::<T>::deserialize(d)? {
            Form::Off(false) => Ok(None),
            Form::Off(true) => Err(serde::de::Error::custom("true needs its table")),
            Form::On(t) => Ok(Some(t)),
        }
    }
}

/// `source`: where the desired-pose law takes the pose at the sensing instant from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum SourceSpec {
    /// The measured pose at the sensing instant (eq. 6).
    Measured,
    /// The measured pose of the current cycle.
    IgnoreStamp,
    /// Eq. 16: `x_c(k − k_Δ)`.
    Commanded(Lagged),
    /// `x_d(k − k_Δ)`.
    Desired(Lagged),
    /// A loop model driven by the commands.
    Observer(ObserverSpec),
}

/// `source = "commanded"` or `"desired"`: how many cycles back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Lagged {
    /// Eq. 16: `k_Δ`, cycles.
    pub k_delta: usize,
}

impl Default for Lagged {
    fn default() -> Self {
        Lagged { k_delta: 7 }
    }
}

/// `source = "observer"`: its loop model (an identified feedforward's replaces it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObserverSpec {
    /// Dead time, cycles.
    pub observer_dead_time_cycles: usize,
    /// Lag, ms.
    pub observer_time_constant_ms: f64,
}

impl Default for ObserverSpec {
    fn default() -> Self {
        ObserverSpec {
            observer_dead_time_cycles: 1,
            observer_time_constant_ms: 68.0,
        }
    }
}

impl SourceSpec {
    /// Its name.
    pub fn kind(&self) -> SourceKind {
        match self {
            SourceSpec::Measured => SourceKind::Measured,
            SourceSpec::IgnoreStamp => SourceKind::IgnoreStamp,
            SourceSpec::Commanded(_) => SourceKind::Commanded,
            SourceSpec::Desired(_) => SourceKind::Desired,
            SourceSpec::Observer(_) => SourceKind::Observer,
        }
    }

    /// The source `kind` with its fields' defaults.
    pub fn of(kind: SourceKind) -> Self {
        match kind {
            SourceKind::Measured => SourceSpec::Measured,
            SourceKind::IgnoreStamp => SourceSpec::IgnoreStamp,
            SourceKind::Commanded => SourceSpec::Commanded(Lagged::default()),
            SourceKind::Desired => SourceSpec::Desired(Lagged::default()),
            SourceKind::Observer => SourceSpec::Observer(ObserverSpec::default()),
        }
    }
}

/// `predictor`: how the desired-pose law predicts the sensed object (Sect. IV), with the
/// fields of each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PredictorSpec {
    /// Order zero (eq. 5).
    Hold,
    /// Linear extrapolation over the grid latency.
    Linear(Latency),
    /// Eq. 19 with fitted coefficients.
    Extrapolate(Eq19Spec),
    /// Eq. 20 with the simulated environment's true path (an oracle).
    ReferencePath,
    /// A-priori model: constant velocity.
    Conveyor(MotionSpec),
    /// A-priori model: parabola under gravity.
    Parabola(ParabolaSpec),
    /// A-priori model: oscillation of known (or estimated) period.
    Oscillation(OscillationSpec),
    /// Sensors that see ahead (Sect. IV-C): the rows of the recent fields pooled, and every row
    /// in a path map of `map_bin_m` bins (which `map_file` can start from), a supervisor
    /// choosing between the two; `adaptive` beyond the rows
    /// ([`outerloop::predict::look_ahead_mapped`]).
    LookAhead(MapSpec),
    /// The recommended causal predictor: a bank of Kalman predictors (hold, smoothing, first-
    /// and second-order extrapolation over decades of noise density, aware of the sensor's
    /// declared noise), from which the data choose online, each judged by its error at the
    /// measured capture-to-use delay; certified under switching
    /// ([`outerloop::predict::adaptive`], [`outerloop::predict::Supervised`]).
    Adaptive,
    /// The first recommended bank: `adaptive` with eq. 19 adapted online and three more
    /// aggressive white-jerk candidates (not certified: the online ones adapt to the data;
    /// [`outerloop::predict::adaptive_eq19`]).
    AdaptiveEq19(Latency),
    /// A static contour mapped over the reference's path coordinate, read at the positions
    /// the reference will have; `adaptive` where the map has nothing yet
    /// ([`outerloop::predict::PathMap`]).
    Map(MapSpec),
    /// `adaptive` with the path map as one more candidate, judged like the others
    /// ([`outerloop::predict::adaptive_mapped`]).
    AdaptiveMap(MapSpec),
}

/// The grid latency of an extrapolating predictor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Latency {
    /// Grid latency, cycles (omit: derived from the sensor's timing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_cycles: Option<usize>,
}

/// `predictor = "extrapolate"`: eq. 19, from a file or fitted on a simulated test path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Eq19Spec {
    /// Past values.
    pub n_p: usize,
    /// Grid latency, cycles (omit: derived from the sensor's timing, or the latency a
    /// `predictor_file` was fitted at; given with a file, it must agree with it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_cycles: Option<usize>,
    /// Contour seed of the test path it is fitted on (built-in fit only).
    pub fit_contour_seed: u64,
    /// Length of the fitting run, s (built-in fit only).
    pub fit_duration_s: f64,
    /// Ridge regularisation of the fit (built-in fit only).
    pub ridge: f64,
    /// Load `K_e` from this file (written by `outerloop fit-predictor`, relative to the
    /// scenario file) instead of fitting on a test path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predictor_file: Option<String>,
}

impl Default for Eq19Spec {
    fn default() -> Self {
        Eq19Spec {
            n_p: 10,
            latency_cycles: None,
            fit_contour_seed: 1000,
            fit_duration_s: 60.0,
            ridge: 1e-6,
            predictor_file: None,
        }
    }
}

/// What every a-priori motion model has.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionSpec {
    /// Forgetting factor per observation (supervised: chosen from the data instead).
    pub forgetting: f64,
    /// Supervise the model against linear extrapolation (at `latency_cycles`), each judged by
    /// how well it predicted what the sensor later saw; the better one predicts, and a
    /// residual monitor hands over to linear extrapolation as soon as the model's errors
    /// exceed what its past accuracy explains
    /// ([`outerloop::predict::Supervised::monitored`]). The model's forgetting is chosen from
    /// the data ([`outerloop::predict::MotionModel::forgetting_from_data`]). Default (`None`):
    /// on — the model a user gets who says only which motion to expect; `supervise = false` is
    /// the exact a-priori model ([`MotionSpec::supervised`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supervise: Option<bool>,
    /// Supervised: the grid latency of the linear extrapolation it is judged against, cycles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_cycles: Option<usize>,
}

impl Default for MotionSpec {
    fn default() -> Self {
        MotionSpec {
            forgetting: 0.99,
            supervise: None,
            latency_cycles: None,
        }
    }
}

impl MotionSpec {
    /// Whether the model is supervised: `supervise`, by default on.
    pub fn supervised(&self) -> bool {
        self.supervise.unwrap_or(true)
    }
}

/// `predictor = "parabola"`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ParabolaSpec {
    /// Forgetting and supervision.
    #[serde(flatten)]
    pub motion: MotionSpec,
    /// Acceleration per sensor-frame component, m/s².
    #[serde(deserialize_with = "crate::exact::array")]
    pub gravity_m_s2: [f64; 3],
}

/// `predictor = "oscillation"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OscillationSpec {
    /// Forgetting and supervision.
    #[serde(flatten)]
    pub motion: MotionSpec,
    /// Period, s (with `estimate_period`, the initial estimate).
    pub period_s: f64,
    /// Estimate the period online ([`outerloop::predict::MotionModel::estimating_period`]).
    /// Default (`None`): on for a supervised model, off for an exact one
    /// ([`OscillationSpec::estimating_period`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimate_period: Option<bool>,
}

impl Default for OscillationSpec {
    fn default() -> Self {
        OscillationSpec {
            motion: MotionSpec::default(),
            period_s: 1.0,
            estimate_period: None,
        }
    }
}

impl OscillationSpec {
    /// Whether the period is estimated: `estimate_period`, by default as the model is
    /// supervised (the exact model, `supervise = false`, keeps the declared period).
    pub fn estimating_period(&self) -> bool {
        self.estimate_period.unwrap_or(self.motion.supervised())
    }
}

/// `predictor = "map"`, `"adaptive-map"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapSpec {
    /// Width of a bin of the path map (`map`, `adaptive-map`, `look-ahead`), m (default 8 mm: two camera fields of travel at
    /// 0.2 m/s, so that each pass puts about two observations into each bin; 2 mm, the first
    /// default, read the bins' noise as jitter that the 4 ms feedforward amplified,
    /// docs/experiments.md "A static contour as a map").
    pub map_bin_m: f64,
    /// A map saved by an earlier run on the same part and reference path (`outerloop run`
    /// writes `map-<law>.toml` into its output folder, `drive` `<log stem>.map.toml` beside its
    /// log): every run of the law starts from it (omit: from an empty map).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_file: Option<String>,
    /// With a feedforward, where the map's commands can be bounded (`adaptive-map`, whose map
    /// holds where it has nothing): the most one command weighs the observations through the
    /// map, summed over them (eq. 15's weights of the horizon applied to the map's readings;
    /// in a cycle whose readings would weigh them more the map smooths its horizon, a
    /// polynomial fit through its current reading, until they do). The certificate's bound on
    /// the map is this times the command → observation gain.
    pub map_command_limit: f64,
}

impl Default for MapSpec {
    fn default() -> Self {
        MapSpec {
            map_bin_m: 0.008,
            map_file: None,
            map_command_limit: 4.0,
        }
    }
}

impl PredictorSpec {
    /// The path map's settings of a predictor that holds one (`map`, `adaptive-map`,
    /// `look-ahead`).
    pub fn map(&self) -> Option<&MapSpec> {
        match self {
            PredictorSpec::Map(m) | PredictorSpec::AdaptiveMap(m) | PredictorSpec::LookAhead(m) => {
                Some(m)
            }
            _ => None,
        }
    }

    /// [`PredictorSpec::map`], to rewrite.
    pub fn map_mut(&mut self) -> Option<&mut MapSpec> {
        match self {
            PredictorSpec::Map(m) | PredictorSpec::AdaptiveMap(m) | PredictorSpec::LookAhead(m) => {
                Some(m)
            }
            _ => None,
        }
    }

    /// Its name.
    pub fn kind(&self) -> PredictorKind {
        match self {
            PredictorSpec::Hold => PredictorKind::Hold,
            PredictorSpec::Linear(_) => PredictorKind::Linear,
            PredictorSpec::Extrapolate(_) => PredictorKind::Extrapolate,
            PredictorSpec::ReferencePath => PredictorKind::ReferencePath,
            PredictorSpec::Conveyor(_) => PredictorKind::Conveyor,
            PredictorSpec::Parabola(_) => PredictorKind::Parabola,
            PredictorSpec::Oscillation(_) => PredictorKind::Oscillation,
            PredictorSpec::LookAhead(_) => PredictorKind::LookAhead,
            PredictorSpec::Adaptive => PredictorKind::Adaptive,
            PredictorSpec::AdaptiveEq19(_) => PredictorKind::AdaptiveEq19,
            PredictorSpec::Map(_) => PredictorKind::Map,
            PredictorSpec::AdaptiveMap(_) => PredictorKind::AdaptiveMap,
        }
    }

    /// The predictor `kind` with its fields' defaults.
    pub fn of(kind: PredictorKind) -> Self {
        match kind {
            PredictorKind::Hold => PredictorSpec::Hold,
            PredictorKind::Linear => PredictorSpec::Linear(Latency::default()),
            PredictorKind::Extrapolate => PredictorSpec::Extrapolate(Eq19Spec::default()),
            PredictorKind::ReferencePath => PredictorSpec::ReferencePath,
            PredictorKind::Conveyor => PredictorSpec::Conveyor(MotionSpec::default()),
            PredictorKind::Parabola => PredictorSpec::Parabola(ParabolaSpec::default()),
            PredictorKind::Oscillation => PredictorSpec::Oscillation(OscillationSpec::default()),
            PredictorKind::LookAhead => PredictorSpec::LookAhead(MapSpec::default()),
            PredictorKind::Adaptive => PredictorSpec::Adaptive,
            PredictorKind::AdaptiveEq19 => PredictorSpec::AdaptiveEq19(Latency::default()),
            PredictorKind::Map => PredictorSpec::Map(MapSpec::default()),
            PredictorKind::AdaptiveMap => PredictorSpec::AdaptiveMap(MapSpec::default()),
        }
    }

    /// The given grid latency, if this predictor has one and it is set.
    pub fn latency_cycles(&self) -> Option<usize> {
        match self {
            PredictorSpec::Linear(l) | PredictorSpec::AdaptiveEq19(l) => l.latency_cycles,
            PredictorSpec::Extrapolate(e) => e.latency_cycles,
            _ => self.motion().and_then(|m| m.latency_cycles),
        }
    }

    /// The motion model's shared fields, for a motion model (conveyor, parabola, oscillation).
    pub fn motion(&self) -> Option<&MotionSpec> {
        match self {
            PredictorSpec::Conveyor(m) => Some(m),
            PredictorSpec::Parabola(p) => Some(&p.motion),
            PredictorSpec::Oscillation(o) => Some(&o.motion),
            _ => None,
        }
    }

    /// Whether the predictor is a supervised motion model (the default of a motion model).
    pub fn supervised_motion(&self) -> bool {
        self.motion().is_some_and(MotionSpec::supervised)
    }

    /// The grid latency of eq. 19 and linear extrapolation for sensor `sensor`, cycles:
    /// `latency_cycles`, or the oldest its newest sample can be when a cycle uses it —
    /// `⌈(delay + jitter + period) / T⌉` — so that the grid never lies beyond the newest
    /// observation (where it would be extrapolated before eq. 19 extrapolates again).
    pub fn latency(&self, cell: &Cell, sensor: usize) -> usize {
        self.latency_cycles().unwrap_or_else(|| {
            let t = cell.sensors.get(sensor).map(|c| *c.timing());
            let age_ns = t.map_or(0, |t| t.delay_ns + t.jitter_ns + t.schedule.period_ns);
            let cycle = cell.plant.cycle_ns.max(1);
            ((age_ns + cycle - 1) / cycle).max(1) as usize
        })
    }
}

/// `identify_*`: the excitation of `feedforward = "identify"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IdentifySpec {
    /// Excitation length, s.
    pub identify_duration_s: f64,
    /// Largest horizon scanned.
    pub identify_max_n_d: usize,
}

impl Default for IdentifySpec {
    fn default() -> Self {
        IdentifySpec {
            identify_duration_s: 60.0,
            identify_max_n_d: 20,
        }
    }
}

impl LawSpec {
    /// Its kind.
    pub fn kind(&self) -> LawKind {
        match self {
            LawSpec::Pd(_) => LawKind::Pd,
            LawSpec::Desired(_) => LawKind::Desired,
            LawSpec::Reference(_) => LawKind::Reference,
        }
    }

    /// The name given, if any.
    pub fn name(&self) -> Option<&str> {
        match self {
            LawSpec::Pd(p) => p.name.as_deref(),
            LawSpec::Desired(d) => d.name.as_deref(),
            LawSpec::Reference(r) => r.name.as_deref(),
        }
    }

    /// The name used in outputs.
    pub fn display_name(&self) -> String {
        self.name()
            .map_or_else(|| self.kind().to_string(), str::to_owned)
    }

    /// How a sensor-driven law reads its sensor (`None`: the reference law).
    pub fn sensing(&self) -> Option<&Sensing> {
        match self {
            LawSpec::Pd(p) => Some(&p.sensing),
            LawSpec::Desired(d) => Some(&d.sensing),
            LawSpec::Reference(_) => None,
        }
    }

    /// [`LawSpec::sensing`], to change.
    pub fn sensing_mut(&mut self) -> Option<&mut Sensing> {
        match self {
            LawSpec::Pd(p) => Some(&mut p.sensing),
            LawSpec::Desired(d) => Some(&mut d.sensing),
            LawSpec::Reference(_) => None,
        }
    }

    /// The desired-pose law's fields, for one.
    pub fn desired(&self) -> Option<&DesiredSpec> {
        match self {
            LawSpec::Desired(d) => Some(d),
            _ => None,
        }
    }

    /// [`LawSpec::desired`], to change.
    pub fn desired_mut(&mut self) -> Option<&mut DesiredSpec> {
        match self {
            LawSpec::Desired(d) => Some(d),
            _ => None,
        }
    }

    /// The predictor's name, for a desired-pose law.
    pub fn predictor_kind(&self) -> Option<PredictorKind> {
        self.desired().map(|d| d.predictor.kind())
    }

    /// A law from the text of a flat `[[law]]` table (`predictor = "adaptive"`), read as a
    /// scenario file's: the error names the field, its value and why.
    pub fn from_toml(text: &str) -> Result<LawSpec, String> {
        let t: toml::Table = toml::from_str(text).map_err(|e| e.message().to_owned())?;
        flat::from_flat(&t).map_err(|e| format!("{} = {}: {}", e.field, e.value, e.reason))
    }

    /// The law under the name `name`.
    pub fn named(mut self, name: &str) -> Self {
        let n = Some(name.to_owned());
        match &mut self {
            LawSpec::Pd(p) => p.name = n,
            LawSpec::Desired(d) => d.name = n,
            LawSpec::Reference(r) => r.name = n,
        }
        self
    }

    /// The files the law names (its feedforward's parameters, eq. 19's coefficients), as
    /// written (relative to the scenario file), to read or to rewrite.
    pub fn files_mut(&mut self) -> Vec<&mut String> {
        let LawSpec::Desired(d) = self else {
            return Vec::new();
        };
        let mut out = Vec::new();
        if let FeedforwardSpec::File(f) = &mut d.feedforward {
            out.push(f);
        }
        let file = match &mut d.predictor {
            PredictorSpec::Extrapolate(e) => e.predictor_file.as_mut(),
            p => p.map_mut().and_then(|m| m.map_file.as_mut()),
        };
        out.extend(file);
        out
    }

    /// [`LawSpec::files_mut`], to read.
    pub fn files(&self) -> Vec<String> {
        self.clone()
            .files_mut()
            .into_iter()
            .map(|f| f.clone())
            .collect()
    }

    /// The law's primary sensor: `sensor`, or the task's.
    pub fn primary_sensor(&self, cell: &Cell) -> usize {
        self.sensing()
            .and_then(|s| s.sensor)
            .unwrap_or(cell.task.sensor)
    }
}
