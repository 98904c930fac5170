//! Laws from scenario files: `[[law]]` tables turned into [`ControlLaw`]s on a [`Cell`]. What
//! only a simulation can offer a law (the eq. 20 oracle, identification and eq. 19's fit on
//! the simulated cell) comes through a [`World`]; a robot's world offers none of it.

use outerloop::Pose;
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::predict::Extrapolate;
use outerloop::reference::{ArcSweep, Fixed, Reference};
use serde::{Deserialize, Serialize};

use crate::cell::Cell;
use crate::inner::InnerLoopParams;

mod build;
pub(crate) use build::law_error;
mod check;
mod sensors;

pub use sensors::*;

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

    fn path_position(&self, t_ns: i64) -> Option<f64> {
        match self {
            ScenarioReference::Arc(a) => a.path_position(t_ns),
            ScenarioReference::Fixed(f) => f.path_position(t_ns),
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
    /// A static contour mapped over the reference's path coordinate, read at the positions
    /// the reference will have; `adaptive` where the map has nothing yet
    /// ([`outerloop::predict::PathMap`], bins of `map_bin_m`).
    Map,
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
    KalmanBank => "kalman-bank", Map => "map",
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
    /// online, chosen by the data), `kalman-bank` (its Kalman predictors only: certifiable) or
    /// `map` (a static contour mapped over the path; `adaptive` where the map has nothing).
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
    /// `map`: width of a bin of the path map, m.
    pub map_bin_m: f64,
    /// Motion models: forgetting factor per observation (with `supervise`, chosen from the
    /// data instead).
    pub forgetting: f64,
    /// Motion models: supervise the model against linear extrapolation (at
    /// `latency_cycles`), each judged by how well it predicted what the sensor later saw; the
    /// better one predicts, and a residual monitor hands over to linear extrapolation as soon
    /// as the model's errors exceed what its past accuracy explains
    /// ([`outerloop::predict::Supervised::monitored`]). The model's forgetting is chosen from
    /// the data ([`MotionModel::forgetting_from_data`]); with `estimate_period`, the model with
    /// the declared period and the one estimating it are both candidates. Default (`None`):
    /// on for a motion model — the model a user gets who says only which motion to expect;
    /// `supervise = false` is the exact a-priori model ([`LawSpec::supervised`]).
    pub supervise: Option<bool>,
    /// Oscillation model: period, s (with `estimate_period`, the initial estimate).
    pub period_s: f64,
    /// Oscillation model: estimate the period online ([`MotionModel::estimating_period`]).
    /// Default (`None`): on for a supervised oscillation model, off for an exact one
    /// ([`LawSpec::estimating_period`]).
    pub estimate_period: Option<bool>,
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
            map_bin_m: 0.002,
            forgetting: 0.99,
            supervise: None,
            period_s: 1.0,
            estimate_period: None,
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

impl LawSpec {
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

    /// Whether the predictor is an a-priori motion model (conveyor, parabola, oscillation).
    pub fn is_motion_model(&self) -> bool {
        matches!(
            self.predictor,
            PredictorKind::Conveyor | PredictorKind::Parabola | PredictorKind::Oscillation
        )
    }

    /// Whether a motion model is supervised: `supervise`, by default on.
    pub fn supervised(&self) -> bool {
        self.supervise.unwrap_or(self.is_motion_model())
    }

    /// Whether an oscillation model estimates its period: `estimate_period`, by default as it
    /// is supervised (the exact model, `supervise = false`, keeps the declared period).
    pub fn estimating_period(&self) -> bool {
        self.estimate_period
            .unwrap_or(self.predictor == PredictorKind::Oscillation && self.supervised())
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

/// A fixed pose from position (m) and KUKA A B C (deg).
pub fn fixed_pose(xyz: [f64; 3], abc_deg: [f64; 3]) -> Pose {
    let a = abc_deg.map(f64::to_radians);
    pose_from_xyz_abc(xyz[0], xyz[1], xyz[2], a[0], a[1], a[2])
}

pub use crate::predictor_file::{ExtrapolationFile, MAX_HORIZONS, MAX_LATENCY_CYCLES};
