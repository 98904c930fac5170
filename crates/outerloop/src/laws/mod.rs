//! Control laws implementing [`crate::control::ControlLaw`].

mod follow;

pub use follow::FollowReference;
