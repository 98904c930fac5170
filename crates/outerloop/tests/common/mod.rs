pub mod alloc;
pub mod rig;
