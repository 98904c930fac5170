//! Kinematics of non-redundant 6-axis arms: general chains (forward kinematics, Jacobian,
//! damped-least-squares IK), the closed-form OPW solver, robot models with limits.

pub mod chain;
pub mod closed;
pub mod models;
pub mod opw;
pub mod robot;
pub mod ur;

pub use chain::{DOF, DhRow, DlsOptions, Jacobian, JointSpec, Joints, SerialChain};
pub use closed::ClosedFormFrames;
pub use opw::{IkSolutions, OpwParameters, wrap_angle};
pub use robot::{JointLimit, Robot, SingularityThresholds};
