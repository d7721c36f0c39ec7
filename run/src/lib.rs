//! A real-time run through real processes: its typed configuration, built and validated once
//! and read by every child ([`config`]); the launcher's supervision ([`supervisor`]: processes
//! by name, fault injection, restarts, shutdown); the entry points of the processes it starts
//! ([`processes`]: plant, controller, recorder); a controller program of the user's own
//! ([`program`]); the recorder process ([`recorder`]); this
//! user's domains and the recovery of what a dead run left ([`domains`]); progress bars
//! ([`progress`]). docs/DESIGN.md, "The processes"; docs/RUNTIME.md.

pub mod config;
pub mod domains;
pub mod processes;
pub mod program;
pub mod progress;
pub mod recorder;
pub mod supervisor;

pub use config::RunConfig;
pub use domains::read_run_config;
