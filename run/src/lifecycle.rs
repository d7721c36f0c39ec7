//! The steps every process of a run goes through, in the types (docs/DESIGN.md, "The
//! lifecycle"): set up, connect, warm up, run, report. Each step consumes what the one before
//! made and makes what the next one takes, so none can be skipped, forgotten or done out of
//! order; every entry point is [`run_process`] over its process's [`Lifecycle`], and reads like
//! every other.

use std::process::ExitCode;

use anyhow::Result;

/// A process of a run, step by step. `self` is what it starts from (the run's configuration
/// and its own command line); every step's output is the next step's only input.
pub trait Lifecycle: Sized {
    /// Set up: its own resources (ports or services, files, configuration), nothing
    /// connected yet.
    type SetUp;
    /// Connected to every peer it needs.
    type Connected;
    /// In real time and warmed up: ready for the run's first tick.
    type Ready;
    /// What the run came to.
    type Outcome;

    /// Set up.
    fn set_up(self) -> Result<Self::SetUp>;

    /// Connect.
    fn connect(set_up: Self::SetUp) -> Result<Self::Connected>;

    /// Apply real time and warm up.
    fn warm_up(connected: Self::Connected) -> Result<Self::Ready>;

    /// Run until the run's last tick, a stop, or the plant's end.
    fn run(ready: Self::Ready) -> Result<Self::Outcome>;

    /// Report (write what the process tells the launcher) and say how it ends.
    fn report(outcome: Self::Outcome) -> Result<ExitCode>;
}

/// Runs `process` through its steps, in order.
pub fn run_process<P: Lifecycle>(process: P) -> Result<ExitCode> {
    let set_up = process.set_up()?;
    let connected = P::connect(set_up)?;
    let ready = P::warm_up(connected)?;
    let outcome = P::run(ready)?;
    P::report(outcome)
}
