//! The scenario file a command works on: named by a path, or the built-in Fig. 5 cable
//! experiment.

use std::path::Path;

use anyhow::Result;
use outerloop_spec::scenario::{PAPER_CABLE, Scenario};

/// A scenario and the name its errors use.
pub struct Loaded {
    /// The scenario.
    pub scenario: Scenario,
    /// Its file, or `<built-in fig5_cable.toml>`.
    pub file: String,
}

/// The scenario at `path`, or the built-in Fig. 5 cable experiment.
pub fn load(path: Option<&Path>) -> Result<Loaded> {
    match path {
        Some(p) => Ok(Loaded {
            scenario: Scenario::load(p)?,
            file: p.display().to_string(),
        }),
        None => {
            let file = "<built-in fig5_cable.toml>".to_owned();
            Ok(Loaded {
                scenario: Scenario::parse(PAPER_CABLE, &file)?,
                file,
            })
        }
    }
}
