//! A real-time run through real processes: its typed configuration, built and validated once
//! and read by every child ([`config`]); the launcher's supervision ([`supervisor`]: processes
//! by name, fault injection, restarts, shutdown); the entry points of the processes it starts
//! ([`processes`]: plant, controller, recorder); a controller program of the user's own
//! ([`program`]) and a plant program of the user's own ([`plant_program`]); the recorder process ([`recorder`]); this
//! user's domains and the recovery of what a dead run left ([`domains`]); progress bars
//! ([`progress`]). docs/DESIGN.md, "The processes"; docs/RUNTIME.md.

pub mod config;
pub mod domains;
pub mod lifecycle;
pub mod links;
pub mod plant_program;
pub mod processes;
pub mod program;
pub mod progress;
pub mod recorder;
pub mod supervisor;

pub use config::RunConfig;
pub use domains::read_run_config;

/// The exit code of an error: 2 for bad input ([`ConfigError`](cotransport_scenario::ConfigError), [`ScenarioError`](cotransport_scenario::ScenarioError),
/// [`UsageError`](cotransport_scenario::UsageError): nothing was started), else 1.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    for c in e.chain() {
        if let Some(c) = c.downcast_ref::<cotransport_scenario::ConfigError>() {
            return c.exit_code();
        }
        if c.downcast_ref::<cotransport_scenario::ScenarioError>().is_some()
            || c.downcast_ref::<cotransport_scenario::UsageError>().is_some()
        {
            return cotransport_scenario::EXIT_BAD_INPUT;
        }
        // A recording of another format (the JSON one before the ROS 2 bag) is bad input.
        if let Some(cotransport_record::bag::BagError::NotABag { .. }) = c.downcast_ref() {
            return cotransport_scenario::EXIT_BAD_INPUT;
        }
    }
    1
}
