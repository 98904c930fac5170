//! outerloop-spec: the cell and the laws as data. Scenario files are parsed and validated
//! here (every error names the file, the field and the value), resolved into a [`cell::Cell`]
//! without building any simulated world, and each `[[law]]` is prepared from the files it
//! names ([`learn`]) and built on the cell ([`laws`]) with its certificate ([`certify`]).
//! Artifacts (inner-loop parameters, eq. 19 coefficients, provenance) live here too.
//!
//! The simulator (`outerloop-sim`) adds the world (environments, simulated plants and
//! sensors) and what only a simulation can offer a law; `outerloop drive` needs this crate
//! and the driver crate only.

pub mod artifact;
pub mod cell;
pub mod certify;
pub mod error;
pub mod exact;
pub mod inner;
pub mod input;
pub mod laws;
pub mod learn;
pub mod limits;
pub mod map_file;
pub mod plant;
pub mod predictor_file;
pub mod robots;
pub mod safety_limits;
pub mod samples;
pub mod scenario;
pub mod sensor;
pub mod task;
pub mod time;
