#![doc = include_str!("../../../README.md")]

pub mod calibrate;
pub mod certify;
pub mod clock;
pub mod control;
pub mod error;
pub mod feedforward;
pub mod geometry;
pub mod history;
pub mod kinematics;
pub mod laws;
mod numeric;
pub mod predict;
pub mod reference;
pub mod safety;
pub mod sensing;
pub mod stability;
pub mod trig;

pub use error::{Error, Result, SingularityKind};
pub use geometry::{Pose, Selection, Vec6};
