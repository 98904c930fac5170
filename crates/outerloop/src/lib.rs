#![doc = include_str!("../../../README.md")]

pub mod error;
pub mod geometry;
pub mod kinematics;

pub use error::{Error, Result, SingularityKind};
pub use geometry::{Pose, Selection, Vec6};
