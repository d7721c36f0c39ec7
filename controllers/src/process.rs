//! A controller process's loop: wake, read its own robot's newest sample, run the law, send
//! the command. The law is the very function the simulator calls. Two modes (docs/DESIGN.md, "The tick"):
//! `lockstep` wakes on the plant's event; `free` runs its own periodic timer (an independent
//! DSP clock, optionally drifting) and answers the newest sample. Setup allocates;
//! [`run`]'s ticks do not.
//!
//! The loop is in step form ([`ControllerLoop`], docs/DESIGN.md, "The lifecycle"): it says what
//! to wait for next ([`ControllerLoop::next_wait`]) and what a wake-up, a timer or a quiet wait
//! does. A real-time process blocks in the wait ([`run_loop`]); the simulator, which runs every
//! loop in one thread, hands each loop its wake-ups between the plant's polls
//! ([`ControllerLoop::poll_without_waiting`]). The centralized baseline runs the same loop over
//! its [`CentralizedTask`](crate::CentralizedTask).

use std::time::Duration;

use cotransport_core::clock::{sleep_until_ns, Clock, Monotonic};
use cotransport_core::transport::ControllerTransport;
use cotransport_core::{monotonic_ns, Ticker};

pub use crate::config::{ControllerConfig, Mode, TimeSource};
use crate::fault::FaultyTransport;
pub use crate::fault::{ControllerFault, FaultPlan, Garbage};
use crate::law::ControlLaw;
pub use crate::report::{ControllerReport, Ending};
use crate::task::{ControllerTask, WakeOutcome, WakeTask};

/// How a controller's loop waits: its wake-up mode and its patience with the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopTiming {
    /// Woken by the plant, or by its own timer.
    pub mode: Mode,
    /// The plant's period [ns].
    pub period_ns: u64,
    /// The local clock's rate error (free mode: its timer's period is `T / (1 + drift)`).
    pub drift: f64,
    /// No sample for this long means the plant is gone (asked of `plant_alive` first).
    pub plant_timeout: Duration,
    /// Before the first sample, how long to wait for it.
    pub start_timeout: Duration,
}

impl LoopTiming {
    /// A robot controller's timing, from its settings.
    pub fn of(cfg: &ControllerConfig) -> Self {
        Self {
            mode: cfg.mode,
            period_ns: cfg.period_ns,
            drift: cfg.clock.drift,
            plant_timeout: cfg.plant_timeout,
            start_timeout: cfg.start_timeout,
        }
    }
}

/// What the loop waits for next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerWait {
    /// The plant's wake-up, for at most `timeout` (then [`ControllerLoop::quiet`]).
    Wake {
        /// The longest wait before the loop looks at the plant's timeout.
        timeout: Duration,
    },
    /// Its own timer's deadline [ns] (free mode, once the grid is known).
    Until(u64),
}

/// A controller's loop in step form, over any [`WakeTask`]: the plant's timeout, the free
/// mode's own grid, the endings. One copy of these rules for every controller of a run, the
/// simulator's included.
pub struct ControllerLoop<K> {
    task: K,
    timing: LoopTiming,
    /// The timeout now: until the first sample the start barrier's patience, then the plant's.
    timeout_ns: u64,
    /// The longest single wait for a wake-up.
    poll: Duration,
    last_seen_ns: u64,
    /// Free mode: the timer's grid, from the first sample's epoch.
    grid: Option<Ticker>,
    /// The next of the grid's ticks.
    j: u64,
}

/// `d` in nanoseconds, `u64::MAX` for anything longer (`Duration::MAX`: never).
fn saturating_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl<K> ControllerLoop<K> {
    /// The loop of `task`, started at `now_ns`.
    pub fn new(task: K, timing: LoopTiming, now_ns: u64) -> Self {
        Self {
            task,
            timing,
            timeout_ns: saturating_ns(timing.start_timeout.max(timing.plant_timeout)),
            poll: timing.plant_timeout.min(Duration::from_millis(100)),
            last_seen_ns: now_ns,
            grid: None,
            j: 0,
        }
    }

    /// The task.
    pub fn task(&self) -> &K {
        &self.task
    }

    /// The task, once the loop is over.
    pub fn into_task(self) -> K {
        self.task
    }

    /// What to wait for next.
    #[inline]
    pub fn next_wait(&self) -> ControllerWait {
        match (self.timing.mode, self.grid) {
            (Mode::Free { .. }, Some(t)) => ControllerWait::Until(t.deadline(self.j)),
            _ => ControllerWait::Wake { timeout: self.poll },
        }
    }

    /// The plant woke the loop at `woke_ns`: the task's work. `Some`: the loop is over.
    #[inline]
    pub fn woke<P: ?Sized, C: Clock>(
        &mut self,
        ports: &mut P,
        clock: &C,
        woke_ns: u64,
        plant_alive: &mut impl FnMut() -> bool,
    ) -> Option<Ending>
    where
        K: WakeTask<P>,
    {
        self.work(ports, clock, woke_ns, None, plant_alive)
    }

    /// The loop's own timer fired at `woke_ns` (free mode): the task's work on the grid's
    /// deadline. `Some`: the loop is over.
    #[inline]
    pub fn timer<P: ?Sized, C: Clock>(
        &mut self,
        ports: &mut P,
        clock: &C,
        woke_ns: u64,
        plant_alive: &mut impl FnMut() -> bool,
    ) -> Option<Ending>
    where
        K: WakeTask<P>,
    {
        let scheduled = self.grid.map(|t| t.deadline(self.j));
        self.j += 1;
        self.work(ports, clock, woke_ns, scheduled, plant_alive)
    }

    /// A wait for the wake-up ended without one at `now_ns`: past the timeout, the plant is
    /// asked whether it is alive (a paused plant is waited for, docs/DESIGN.md, "Stalls are the
    /// machine's"). `Some(Ending::PlantLost)`: it is gone.
    #[inline]
    pub fn quiet(&mut self, now_ns: u64, plant_alive: &mut impl FnMut() -> bool) -> Option<Ending> {
        if now_ns.saturating_sub(self.last_seen_ns) <= self.timeout_ns {
            return None;
        }
        if plant_alive() {
            self.last_seen_ns = now_ns;
            return None;
        }
        Some(Ending::PlantLost)
    }

    /// A wait that failed (counted in the task's report).
    pub fn wait_failed<P: ?Sized>(&mut self)
    where
        K: WakeTask<P>,
    {
        self.task.wait_failed();
    }

    /// For a driver that never blocks (the simulator, at `clock`'s now): the task's work if the
    /// plant has woken the loop, or its timer is due. `Some`: the loop is over.
    #[inline]
    pub fn poll_without_waiting<P: ?Sized, C: Clock>(&mut self, ports: &mut P, clock: &C) -> Option<Ending>
    where
        K: WakeTask<P>,
    {
        let now = clock.now_ns();
        match self.next_wait() {
            ControllerWait::Wake { .. } => match K::wait(ports, Duration::ZERO) {
                Ok(true) => self.woke(ports, clock, now, &mut || true),
                Ok(false) => None,
                Err(_) => {
                    self.task.wait_failed();
                    None
                }
            },
            ControllerWait::Until(d) if now >= d => self.timer(ports, clock, now, &mut || true),
            ControllerWait::Until(_) => None,
        }
    }

    /// One wake-up's work and what it means for the loop: an answer resets the timeout (and,
    /// in free mode, the first one lays the timer's grid); no answer for the timeout asks
    /// whether the plant is alive.
    #[inline]
    fn work<P: ?Sized, C: Clock>(
        &mut self,
        ports: &mut P,
        clock: &C,
        woke_ns: u64,
        scheduled_ns: Option<u64>,
        plant_alive: &mut impl FnMut() -> bool,
    ) -> Option<Ending>
    where
        K: WakeTask<P>,
    {
        match self.task.step(ports, clock, woke_ns, scheduled_ns) {
            WakeOutcome::Stopped => Some(Ending::Stopped),
            WakeOutcome::Idle => self.quiet(clock.now_ns(), plant_alive),
            WakeOutcome::Answered { tick, epoch_ns, last } => {
                self.last_seen_ns = woke_ns;
                self.timeout_ns = saturating_ns(self.timing.plant_timeout);
                if let (Mode::Free { phase_ns }, None) = (self.timing.mode, self.grid) {
                    // Own grid: T/(1 + drift), starting `phase` after the plant's deadline of
                    // this tick.
                    let period = (self.timing.period_ns as f64 / (1.0 + self.timing.drift)).round() as u64;
                    let start = epoch_ns + tick * self.timing.period_ns + phase_ns;
                    self.grid = Some(Ticker { epoch_ns: start, period_ns: period });
                }
                last.then_some(Ending::Last)
            }
        }
    }
}

/// Runs `lp` in real time until it ends: blocks in the plant's wake-up (or sleeps to its own
/// timer), then hands the wake-up to the loop. `plant_alive` is asked only when no sample came
/// for the timeout. Returns how it ended.
pub fn run_loop<P: ?Sized, K: WakeTask<P>>(
    lp: &mut ControllerLoop<K>,
    ports: &mut P,
    mut plant_alive: impl FnMut() -> bool,
) -> Ending {
    loop {
        let ended = match lp.next_wait() {
            ControllerWait::Wake { timeout } => match K::wait(ports, timeout) {
                Ok(true) => lp.woke(ports, &Monotonic, monotonic_ns(), &mut plant_alive),
                Ok(false) => lp.quiet(monotonic_ns(), &mut plant_alive),
                Err(_) => {
                    // Counted, and a port that keeps failing still ends once the plant is gone.
                    lp.wait_failed::<P>();
                    lp.quiet(monotonic_ns(), &mut plant_alive)
                }
            },
            ControllerWait::Until(deadline) => {
                let woke = sleep_until_ns(deadline);
                lp.timer(ports, &Monotonic, woke, &mut plant_alive)
            }
        };
        if let Some(ending) = ended {
            return ending;
        }
    }
}

/// Runs the controller until the run's last sample, a stop, or the plant's disappearance.
///
/// Every queued sample is taken in order: the older ones (missed while stalled, late, or —
/// after a restart — while dead, from the service's history) only advance the law's state
/// ([`ControlLaw::catch_up`]), the newest is answered. When the controller, coming back,
/// finds its robot in the plant's safe mode, the law starts bumpless
/// ([`ControlLaw::start_from`]: for the paper's law, the whole command, motion part included,
/// equals the measured force) and its rejoin state is blended, with time constant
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
    plant_alive: impl FnMut() -> bool,
) -> ControllerReport {
    let mut transport = FaultyTransport::new(transport, cfg.faults);
    let task = ControllerTask::new(law.clone(), *cfg, rejoin);
    let mut lp = ControllerLoop::new(task, LoopTiming::of(cfg), monotonic_ns());
    let ending = run_loop(&mut lp, &mut transport, plant_alive);
    let task = lp.into_task();
    let mut r = WakeTask::<FaultyTransport<&mut T>>::final_report(&task);
    r.ending = ending;
    r.faulted = transport.faulted();
    *law = task.into_law();
    r
}
