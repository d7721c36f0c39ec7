//! A controller process's loop: wake, read its own robot's newest sample, run the law, send
//! the command. The law is the very function the simulator calls. Two modes (DESIGN §3):
//! `lockstep` wakes on the plant's event; `free` runs its own periodic timer (an independent
//! DSP clock, optionally drifting) and answers the newest sample. Setup allocates;
//! [`run`]'s ticks do not.

use std::time::Duration;

use cotransport_runtime::alloc::allocations;
use cotransport_runtime::ipc::ControllerTransport;
use cotransport_runtime::{monotonic_ns, LocalClock, RobotCommand, RobotSample, Ticker};

use crate::law::ControlLaw;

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

/// Which time the controller's clock transforms (DESIGN §3).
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
    /// Samples answered before the allocation counter's baseline is taken.
    pub warmup: u64,
}

/// How the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Ending {
    /// Answered the run's last sample.
    Last,
    /// The plant stopped the run.
    Stopped,
    /// No sample for longer than the timeout: the plant is gone.
    PlantLost,
}

/// What the loop did.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ControllerReport {
    /// Robot (1-based).
    pub robot: u32,
    /// Samples answered.
    pub answered: u64,
    /// Samples of another robot that reached this controller (must stay 0).
    pub foreign: u64,
    /// Wake-ups with no new sample (free mode: timer ticks without a fresh sample).
    pub idle_wakeups: u64,
    /// Heap allocations after warm-up.
    pub allocations_after_warmup: u64,
    /// Samples counted for the allocations.
    pub counted: u64,
    /// Failed sends or receives.
    pub port_errors: u64,
    /// How it ended.
    pub ending: Ending,
}

/// Runs the controller until the run's last sample, a stop, or the plant's disappearance.
pub fn run<T: ControllerTransport, L: ControlLaw + Copy>(
    law: &mut L,
    transport: &mut T,
    cfg: &ControllerConfig,
) -> ControllerReport {
    let mut r = ControllerReport {
        robot: cfg.robot,
        answered: 0,
        foreign: 0,
        idle_wakeups: 0,
        allocations_after_warmup: 0,
        counted: 0,
        port_errors: 0,
        ending: Ending::PlantLost,
    };
    let mut alloc_base = allocations();
    let mut last_tick: Option<u64> = None;
    let mut last_seen = monotonic_ns();
    let timeout_ns = cfg.plant_timeout.as_nanos() as u64;
    let poll = cfg.plant_timeout.min(Duration::from_millis(100));
    // Free mode: the timer grid starts at the run's epoch, known from the first sample.
    let mut grid: Option<Ticker> = None;
    let mut j: u64 = 0;
    loop {
        let (woke, scheduled) = match (cfg.mode, grid) {
            (Mode::Lockstep, _) | (Mode::Free { .. }, None) => match transport.wait_wake(poll) {
                Ok(true) => (monotonic_ns(), None),
                Ok(false) => {
                    if monotonic_ns().saturating_sub(last_seen) > timeout_ns {
                        r.ending = Ending::PlantLost;
                        break;
                    }
                    continue;
                }
                Err(_) => {
                    r.port_errors += 1;
                    continue;
                }
            },
            (Mode::Free { .. }, Some(t)) => {
                let (w, _) = t.wait(j);
                let d = t.deadline(j);
                j += 1;
                (w, Some(d))
            }
        };
        let sample = match transport.newest() {
            Ok(Some(s)) => s,
            Ok(None) => {
                r.idle_wakeups += 1;
                if monotonic_ns().saturating_sub(last_seen) > timeout_ns {
                    r.ending = Ending::PlantLost;
                    break;
                }
                continue;
            }
            Err(_) => {
                r.port_errors += 1;
                continue;
            }
        };
        last_seen = woke;
        if sample.robot != cfg.robot {
            r.foreign += 1;
            continue;
        }
        if sample.flags & RobotSample::FLAG_STOP != 0 {
            r.ending = Ending::Stopped;
            break;
        }
        if sample.flags & RobotSample::FLAG_WARMUP != 0 {
            // Exercise the law on a copy (its state stays untouched) and the send path.
            let mut scratch = *law;
            let mut c = scratch.update(&sample, cfg.clock.read(sample.t_s));
            c.answers_tick = RobotCommand::WARMUP;
            c.robot = cfg.robot;
            c.sent_ns = monotonic_ns();
            if transport.send(&c).is_err() {
                r.port_errors += 1;
            }
            continue;
        }
        if let (Mode::Free { phase_ns }, None) = (cfg.mode, grid) {
            // Own grid: T/(1 + drift), starting `phase` after the plant's deadline of this tick.
            let period = (cfg.period_ns as f64 / (1.0 + cfg.clock.drift)).round() as u64;
            let start = sample.epoch_ns + sample.tick * cfg.period_ns + phase_ns;
            grid = Some(Ticker { epoch_ns: start, period_ns: period });
        }
        if last_tick.is_some_and(|t| sample.tick <= t) {
            r.idle_wakeups += 1;
            continue;
        }
        let t_local = match cfg.time {
            TimeSource::Sample => cfg.clock.read(sample.t_s),
            TimeSource::Wall => cfg.clock.read(woke.saturating_sub(sample.epoch_ns) as f64 * 1e-9),
        };
        let mut c = law.update(&sample, t_local);
        c.robot = cfg.robot;
        c.t_local_s = t_local;
        c.received_ns = woke;
        c.wake_latency_ns = match scheduled {
            Some(d) => woke as i64 - d as i64,
            None => woke as i64 - sample.published_ns as i64,
        };
        r.answered += 1;
        if r.answered == cfg.warmup {
            cotransport_runtime::alloc::arm();
            alloc_base = allocations();
        }
        c.allocations = if r.answered > cfg.warmup { allocations() - alloc_base } else { 0 };
        c.sent_ns = monotonic_ns();
        if transport.send(&c).is_err() {
            r.port_errors += 1;
        }
        last_tick = Some(sample.tick);
        if sample.flags & RobotSample::FLAG_LAST != 0 {
            r.ending = Ending::Last;
            break;
        }
    }
    r.allocations_after_warmup = allocations() - alloc_base;
    r.counted = r.answered.saturating_sub(cfg.warmup);
    r
}
