//! cotransport: the decentralized motion and force control of *Decentralized Collaborative
//! Load Transport by Multiple Robots* as a real-time system. This crate is the `cotransport`
//! command: scenarios, the in-process simulator, identification, recording and plots.
//! Physics lives in `cotransport-plant`, control in `cotransport-controllers`, geometry in
//! `cotransport-kinematics`, messages and timing in `cotransport-runtime`.

pub mod bench;
pub mod builtin;
pub mod cli;
pub mod config;
pub mod domains;
pub mod faults;
pub mod identify;
pub mod incidents;
pub mod launcher;
pub mod mcap_log;
pub mod monitor;
pub mod paper;
pub mod plots;
pub mod progress;
pub mod record;
pub mod recorder;
pub mod report;
pub mod scenario;
pub mod scenario_serde;
pub mod shell;
pub mod sim;
pub mod supervisor;
pub mod sweep;

pub use record::{RunRecorder, Summary};
pub use scenario::{Scenario, ScenarioError};
pub use sim::Simulator;
