//! Laws from scenario files: `[[law]]` tables turned into [`outerloop::control::ControlLaw`]s on a [`crate::cell::Cell`]. What
//! only a simulation can offer a law (the eq. 20 oracle, identification and eq. 19's fit on
//! the simulated cell) comes through a [`crate::learn::World`]; a robot's world offers none of it.

use outerloop::Pose;
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::predict::Extrapolate;
use outerloop::reference::{ArcSweep, Fixed, Reference};
use serde::{Deserialize, Serialize};

use crate::inner::InnerLoopParams;

mod build;
pub(crate) use build::law_error;
pub(crate) use build::sees_ahead;
mod check;
pub mod flat;
mod sensors;
mod spec;

pub use sensors::*;
pub use spec::*;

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
    /// The first recommended bank: `adaptive` with eq. 19 adapted online (not certified;
    /// [`outerloop::predict::adaptive_eq19`]).
    AdaptiveEq19,
    /// A static contour mapped over the reference's path coordinate, read at the positions
    /// the reference will have; `adaptive` where the map has nothing yet
    /// ([`outerloop::predict::PathMap`], bins of `map_bin_m`).
    Map,
    /// `adaptive` with the path map as one more candidate, judged like the others
    /// ([`outerloop::predict::adaptive_mapped`]).
    AdaptiveMap,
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

/// `feedforward`: `none`, `identify` (on the simulated plant, with its excitation) or a
/// parameter file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "FeedforwardForm", into = "FeedforwardForm")]
pub enum FeedforwardSpec {
    /// No feedforward: `x_c = x_d(k)`.
    #[default]
    None,
    /// Identified on the scenario's simulated plant before the law starts.
    Identify(IdentifySpec),
    /// A file written by `outerloop identify` (relative to the scenario).
    File(String),
}

/// [`FeedforwardSpec`] grouped: `kind` and the kind's fields.
#[derive(Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
enum FeedforwardForm {
    None,
    Identify(IdentifySpec),
    File { path: String },
}

impl From<FeedforwardForm> for FeedforwardSpec {
    fn from(f: FeedforwardForm) -> Self {
        match f {
            FeedforwardForm::None => FeedforwardSpec::None,
            FeedforwardForm::Identify(i) => FeedforwardSpec::Identify(i),
            FeedforwardForm::File { path } => FeedforwardSpec::File(path),
        }
    }
}

impl From<FeedforwardSpec> for FeedforwardForm {
    fn from(f: FeedforwardSpec) -> Self {
        match f {
            FeedforwardSpec::None => FeedforwardForm::None,
            FeedforwardSpec::Identify(i) => FeedforwardForm::Identify(i),
            FeedforwardSpec::File(path) => FeedforwardForm::File { path },
        }
    }
}

/// The names as written in scenario files.
macro_rules! names {
    ($t:ty { $($v:ident => $n:literal),* $(,)? }) => {
        impl $t {
            /// Every value, in the order of the docs.
            pub const ALL: &[$t] = &[$(<$t>::$v),*];
        }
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
    AdaptiveEq19 => "adaptive-eq19", Map => "map", AdaptiveMap => "adaptive-map",
});
names!(SourceKind {
    Measured => "measured", IgnoreStamp => "ignore-stamp", Commanded => "commanded",
    Desired => "desired", Observer => "observer",
});

impl std::fmt::Display for FeedforwardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FeedforwardSpec::None => f.write_str("none"),
            FeedforwardSpec::Identify(_) => f.write_str("identify"),
            FeedforwardSpec::File(p) => f.write_str(p),
        }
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
    /// The path map a run starts from (`map_file`).
    pub map: Option<outerloop::predict::MapState>,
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
