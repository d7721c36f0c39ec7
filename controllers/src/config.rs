//! A controller's settings: what [`crate::task::ControllerTask`] needs to answer its robot's
//! samples (its robot, its local clock and time source, its period, its warm-up and injected
//! faults) and what the real-time loop [`crate::process::run`] adds (its wake-up mode and
//! timeouts). Built once, at setup, by whoever starts the controller (the launcher, the
//! simulator).

use std::time::Duration;

use cotransport_core::LocalClock;

use crate::fault::FaultPlan;

/// How the controller is woken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// On the plant's wake-up event, once per sample.
    #[default]
    Lockstep,
    /// On its own timer: period `T / (1 + drift)` (a fast clock ticks more often), phase
    /// `phase_ns` after each of the plant's deadlines at the start.
    Free {
        /// Delay of the controller's grid after the plant's [ns].
        phase_ns: u64,
    },
}

/// Which time the controller's clock transforms (docs/DESIGN.md, "The tick").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TimeSource {
    /// The sample's simulated time `t_k` (reproducible; the simulator's).
    #[default]
    Sample,
    /// `CLOCK_MONOTONIC` since the run's epoch.
    Wall,
}

/// A controller loop's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// This controller's robot (1-based).
    pub robot: u32,
    /// Wake-up mode.
    pub mode: Mode,
    /// Time source.
    pub time: TimeSource,
    /// Its local clock (skew injection).
    pub clock: LocalClock,
    /// Nominal period [ns].
    pub period_ns: u64,
    /// No sample for this long means the plant is gone.
    pub plant_timeout: Duration,
    /// Before the first sample, how long to wait for it (the plant's start barrier may wait
    /// for other, slower controllers first).
    pub start_timeout: Duration,
    /// Samples answered before the allocation counter's baseline is taken.
    pub warmup: u64,
    /// Injected faults (none normally): [`crate::process::run`] sends through a
    /// [`crate::fault::FaultyTransport`] and the task reads a [`crate::fault::JumpingClock`]
    /// that follow it.
    pub faults: FaultPlan,
}
