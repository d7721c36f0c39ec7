//! What a robot's controller computes (paper §III): its desired trajectory, the decentralized
//! PD motion law (14) and integral force law (20) with optional gain adaptation (§III-B.1),
//! the two baselines the paper argues against (centralized squeeze control (18) and
//! leader/follower), and squeeze-subspace identification (Proposition 2); and the controller's
//! per-sample task and real-time loop that run any such law.
//!
//! **The law API** is [`ControlLaw`] (module [`law`]): a decentralized law is a plain struct
//! with one required, hot method, [`ControlLaw::update`] — a pure function of the robot's own
//! sample and its local time to its command that never allocates — and provided methods with
//! defaults for a stateless law: its rejoin state of the size it needs
//! ([`ControlLaw::REJOIN_WORDS`], [`ControlLaw::save`], [`ControlLaw::restore`], carried in the
//! commands and echoed by the plant so that a restarted controller resumes), the recovery
//! hooks ([`ControlLaw::catch_up`], [`ControlLaw::skip_to`], [`ControlLaw::start_from`]) and
//! what it aims at, for recording ([`ControlLaw::desired`], [`ControlLaw::setpoint_world`]).
//! The paper's law ([`DecentralizedLaw`]) and the decentralized baselines
//! ([`LeaderFollowerLaw`], [`RobotLaw`]) are implementations like any other; a law written
//! outside this crate needs only the items re-exported here ([`RobotSample`],
//! [`RobotCommand`], [`Planar`], [`LAW_STATE_LEN`], the wrist rotations [`to_world`] and
//! [`to_contact`]); `tests/own_law.rs` writes the paper's law anew that way.
//!
//! [`ControllerTask`] runs a law on its robot's samples (catch-up, rejoin, safe-mode hand-over,
//! local time, stamps, send); [`process::ControllerLoop`] runs it (or the centralized baseline's
//! [`CentralizedTask`]) on every wake-up, blocked in a real-time process ([`process::run`]) and
//! handed its wake-ups by the simulator: the very same loop.

pub mod baseline;
pub mod config;
pub mod decentralized;
pub mod fault;
pub mod identify;
pub mod law;
pub mod process;
pub mod report;
pub mod task;
pub mod trajectory;

pub use baseline::{CentralizedSqueezeLaw, LeaderFollowerLaw, RobotLaw, Role};
pub use cotransport_core::{RobotCommand, RobotSample, LAW_STATE_LEN};
pub use cotransport_kinematics::{to_contact, to_world, Planar};
pub use decentralized::{
    DecentralizedLaw, ForceGains, ForceState, GainAdaptation, IntegralForceLaw, MotionGains, SetpointFrame,
};
pub use identify::{principal_angles, project_on_basis, SqueezeIdentifier};
pub use law::ControlLaw;
pub use task::{CentralizedTask, ControllerTask, WakeOutcome};
pub use trajectory::{RobotTrajectory, Trajectory, TrajectoryError};
