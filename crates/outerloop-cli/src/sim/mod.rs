//! Simulation commands: run, compare, sweep, stability, excite, identify, plot.
//!
//! One module per command family; everything public is re-exported here under `sim::`.

use std::path::{Path, PathBuf};

use anyhow::Result;
use outerloop_sim::scenario::Scenario;

pub use crate::cell::{Loaded, load};

mod certify;
mod fit;
mod identify;
mod plot_log;
mod run;
mod stability;
mod sweep;

pub use certify::*;
pub use fit::*;
pub use identify::*;
pub use plot_log::*;
pub use run::*;
pub use stability::*;
pub use sweep::*;

/// The simulated cell of `scenario` as a law's world (`drive` with `simulated_artifacts`).
pub fn simulated_world(
    scenario: &Scenario,
    file: &str,
) -> Result<Box<dyn outerloop_spec::learn::World>, outerloop_spec::scenario::ScenarioError> {
    Ok(Box::new(outerloop_sim::prepare::SimulatedCell::build(
        scenario, file,
    )?))
}

/// Default output folder for a scenario.
pub fn default_out(scenario: Option<&Path>) -> PathBuf {
    let stem = scenario
        .and_then(|p| p.file_stem())
        .map_or("fig5_cable".to_owned(), |s| {
            s.to_string_lossy().into_owned()
        });
    PathBuf::from("out").join(stem)
}
