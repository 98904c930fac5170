//! Control laws implementing [`crate::control::ControlLaw`].

mod desired;
mod excite;
mod follow;
mod pd;

pub use desired::{
    DesiredPoseConfig, DesiredPoseLaw, FusionChannel, LawStats, MAX_OBSERVER_DEAD_TIME, PoseSource,
    Smoothing, impedance_weight,
};
pub use excite::ExcitationLaw;
pub use follow::FollowReference;
pub use pd::PdLaw;
