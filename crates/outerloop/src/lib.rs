#![doc = include_str!("../../../README.md")]

pub mod control;
pub mod error;
pub mod geometry;
pub mod kinematics;
pub mod laws;
pub mod reference;

pub use error::{Error, Result, SingularityKind};
pub use geometry::{Pose, Selection, Vec6};
