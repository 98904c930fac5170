//! Simulator for outerloop: the robot's position loop, delayed asynchronous sensors,
//! environments with ground truth, a closed-loop runner with metrics, TOML scenarios.
//!
//! Deterministic given a scenario's seed; time in integer nanoseconds. The cell and the laws
//! as data (scenario files, law specs, artifacts, certificates) are `outerloop-spec`'s; its
//! modules are re-exported here under their old paths.

pub use outerloop_spec::{
    artifact, certify, error, exact, input, limits, map_file, robots, safety_limits, time,
};

pub mod env;
pub mod inner;
pub mod laws;
pub mod output;
pub mod plant;
pub mod prepare;
pub mod rng;
pub mod runner;
pub mod scenario;
pub mod sensor;
pub mod suite;

/// The traits that make a scenario a simulation and build its laws on it.
pub mod prelude {
    pub use crate::prepare::Prepare;
    pub use crate::scenario::ScenarioExt;
}
