//! A controller process's loop: wake, read its own robot's newest sample, run the law, send
//! the command. The law is the very function the simulator calls. Two modes (docs/DESIGN.md, "The tick"):
//! `lockstep` wakes on the plant's event; `free` runs its own periodic timer (an independent
//! DSP clock, optionally drifting) and answers the newest sample. Setup allocates;
//! [`run`]'s ticks do not.

use std::time::Duration;

use cotransport_core::clock::Monotonic;
use cotransport_core::transport::ControllerTransport;
use cotransport_core::{monotonic_ns, Ticker};

pub use crate::config::{ControllerConfig, Mode, TimeSource};
use crate::fault::FaultyTransport;
pub use crate::fault::{ControllerFault, FaultPlan, Garbage};
use crate::law::ControlLaw;
pub use crate::report::{ControllerReport, Ending};
use crate::task::{ControllerTask, WakeOutcome};

/// Runs the controller until the run's last sample, a stop, or the plant's disappearance.
///
/// Every queued sample is taken in order: the older ones (missed while stalled, late, or —
/// after a restart — while dead, from the service's history) only advance the law's state
/// ([`ControlLaw::catch_up`]), the newest is answered. When the controller, coming back,
/// finds its robot in the plant's safe mode, the law starts bumpless ([`ControlLaw::start_from`]: for the paper's law, the force
/// output equals the measured force) and its rejoin state is blended, with time constant
/// [`crate::task::RESUME_BLEND_S`], into the state it would have had.
///
/// With `rejoin` (a restart after a crash), the first samples come from the state service's
/// history: the newest carries, echoed by the plant, the rejoin state of the last command the
/// dead controller got applied and the tick it answered; the law resumes from it
/// ([`ControlLaw::restore`]) and catches up on every later sample in the history, and over
/// any gap (an outage longer than the history, or a queue that overflowed while it was
/// paused) through the sensor's integrating channel ([`ControlLaw::skip_to`]), so an outage of
/// any length is caught up exactly.
///
/// `plant_alive` is asked only when no sample came for the plant timeout: a plant that is
/// alive but paused (its process stopped, its host stalled — docs/DESIGN.md, "Stalls are the
/// machine's") is waited for; only a plant that is gone ends the loop.
///
/// The controller's injected faults (`cfg.faults`) are the transport's: every command goes
/// through a [`FaultyTransport`] (its faults counted in the report's `faulted`).
pub fn run<T: ControllerTransport, L: ControlLaw + Clone>(
    law: &mut L,
    transport: &mut T,
    cfg: &ControllerConfig,
    rejoin: bool,
    mut plant_alive: impl FnMut() -> bool,
) -> ControllerReport {
    let mut transport = FaultyTransport::new(transport, cfg.faults);
    let mut task = ControllerTask::new(law.clone(), *cfg, rejoin);
    let mut ending = Ending::PlantLost;
    let mut last_seen = monotonic_ns();
    // Until the first sample, the start barrier's patience; then the plant's timeout.
    let mut timeout_ns = cfg.start_timeout.max(cfg.plant_timeout).as_nanos() as u64;
    let poll = cfg.plant_timeout.min(Duration::from_millis(100));
    // Free mode: the timer grid starts at the run's epoch, known from the first sample.
    let mut grid: Option<Ticker> = None;
    let mut j: u64 = 0;
    loop {
        let (woke, scheduled) = match (cfg.mode, grid) {
            (Mode::Lockstep, _) | (Mode::Free { .. }, None) => match transport.wait_wake(poll) {
                Ok(true) => (monotonic_ns(), None),
                Ok(false) => {
                    let now = monotonic_ns();
                    if now.saturating_sub(last_seen) > timeout_ns {
                        if plant_alive() {
                            last_seen = now;
                            continue;
                        }
                        break;
                    }
                    continue;
                }
                Err(_) => {
                    task.report_mut().port_errors += 1;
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
        match task.step(&mut transport, &Monotonic, woke, scheduled) {
            WakeOutcome::Stopped => {
                ending = Ending::Stopped;
                break;
            }
            WakeOutcome::Idle => {
                let now = monotonic_ns();
                if now.saturating_sub(last_seen) > timeout_ns {
                    if plant_alive() {
                        last_seen = now;
                        continue;
                    }
                    break;
                }
            }
            WakeOutcome::Answered { tick, epoch_ns, last } => {
                last_seen = woke;
                timeout_ns = cfg.plant_timeout.as_nanos() as u64;
                if let (Mode::Free { phase_ns }, None) = (cfg.mode, grid) {
                    // Own grid: T/(1 + drift), starting `phase` after the plant's deadline of
                    // this tick.
                    let period = (cfg.period_ns as f64 / (1.0 + cfg.clock.drift)).round() as u64;
                    let start = epoch_ns + tick * cfg.period_ns + phase_ns;
                    grid = Some(Ticker { epoch_ns: start, period_ns: period });
                }
                if last {
                    ending = Ending::Last;
                    break;
                }
            }
        }
    }
    let mut r = task.report().clone();
    r.ending = ending;
    r.faulted = transport.faulted();
    r.allocations_after_warmup = task.allocations_after_warmup();
    r.counted = r.answered.saturating_sub(cfg.warmup);
    *law = task.into_law();
    r
}
