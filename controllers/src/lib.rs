//! What a robot's controller computes (paper §III): its desired trajectory, the decentralized
//! PD motion law (14) and integral force law (20) with optional gain adaptation (§III-B.1),
//! the two baselines the paper argues against (centralized squeeze control (18) and
//! leader/follower), and squeeze-subspace identification (Proposition 2).
//!
//! A law is a plain struct with one hot method, [`ControlLaw::update`], a pure function of the
//! robot's own sample and its local time that never allocates; its whole state is one `Copy`
//! struct. The simulator and the controller process call the very same code.

pub mod baseline;
pub mod fault;
pub mod identify;
pub mod law;
pub mod process;
pub mod task;
pub mod trajectory;

pub use baseline::{CentralizedSqueezeLaw, LeaderFollowerLaw, RobotLaw, Role};
pub use identify::{principal_angles, project_on_basis, SqueezeIdentifier};
pub use law::{
    ControlLaw, DecentralizedLaw, ForceGains, ForceState, GainAdaptation, IntegralForceLaw, MotionGains, SetpointFrame,
};
pub use task::{CentralizedTask, ControllerTask, Step};
pub use trajectory::{RobotTrajectory, Trajectory, TrajectoryError};
