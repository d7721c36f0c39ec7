//! A controller process's loop: wake, read its own robot's newest sample, run the law, send
//! the command. The law is the very function the simulator calls. Two modes (DESIGN §3):
//! `lockstep` wakes on the plant's event; `free` runs its own periodic timer (an independent
//! DSP clock, optionally drifting) and answers the newest sample. Setup allocates;
//! [`run`]'s ticks do not.

use std::time::Duration;

use cotransport_runtime::alloc::thread_allocations as allocations;
use cotransport_runtime::ipc::ControllerTransport;
use cotransport_runtime::{monotonic_ns, LocalClock, RobotCommand, RobotSample, Ticker, LAW_STATE_LEN};

use crate::law::{ControlLaw, ForceState};
use nalgebra::Vector3;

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

/// What a `garbage` fault sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Garbage {
    /// NaN.
    Nan,
    /// +∞.
    Inf,
    /// −∞.
    NegInf,
    /// 1e6 N.
    Huge,
}

impl Garbage {
    fn value(self) -> f64 {
        match self {
            Garbage::Nan => f64::NAN,
            Garbage::Inf => f64::INFINITY,
            Garbage::NegInf => f64::NEG_INFINITY,
            Garbage::Huge => 1e6,
        }
    }
}

/// Faults this controller injects into its own answers (fault injection), by sample tick:
/// each window is `[from, to)`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FaultPlan {
    /// Delay every answer by `ns` (late commands).
    pub delay: Option<(u64, u64, u64)>,
    /// Drop every `k`-th command.
    pub drop: Option<(u64, u64, u64)>,
    /// Send garbage instead of the command.
    pub garbage: Option<(u64, u64, Garbage)>,
    /// From this tick on, the local clock reads `by` seconds more.
    pub clock_jump: Option<(u64, f64)>,
}

fn within<V: Copy>(w: Option<(u64, u64, V)>, tick: u64) -> Option<V> {
    w.filter(|&(a, b, _)| tick >= a && tick < b).map(|(_, _, v)| v)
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
    /// Injected faults (none normally).
    pub faults: FaultPlan,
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
    /// The first sample answered (greater than 0: a rejoining controller started bumpless).
    pub first_tick: Option<u64>,
    /// Commands dropped, delayed or garbled by injected faults.
    pub faulted: u64,
    /// How it ended.
    pub ending: Ending,
}

/// How long a resumed controller takes to move its integrator from the bumpless value to the
/// one it would have had (time constant): no force step at the hand-over from the plant's safe
/// mode, and, after it, the state the law would have had without the fault, so the load still
/// reaches its target.
pub const RESUME_BLEND_S: f64 = 0.3;

/// Advances `law` over the samples between the last one it took (`last_tick`) and `s` that it
/// never saw ([`ControlLaw::skip_to`]); nothing when there is no gap.
#[inline]
fn bridge_gap<L: ControlLaw>(law: &mut L, last_tick: Option<u64>, s: &RobotSample) {
    if let Some(t) = last_tick {
        if s.tick > t + 1 {
            law.skip_to(s.tick - t - 1, s);
        }
    }
}

/// Runs the controller until the run's last sample, a stop, or the plant's disappearance.
///
/// Every queued sample is taken in order: the older ones (missed while stalled, late, or —
/// after a restart — while dead, from the service's history) only advance the law's state
/// ([`ControlLaw::catch_up`]), the newest is answered. When the robot comes back from the
/// plant's safe mode, the force integrator starts bumpless (its output equal to the measured
/// force) and is blended, with time constant [`RESUME_BLEND_S`], into the state it would have had.
///
/// With `rejoin` (a restart after a crash), the first samples come from the state service's
/// history: the newest carries, echoed by the plant, the law state of the last command the
/// dead controller got applied and the tick it answered; the law resumes from it and catches
/// up on every later sample in the history, and over any gap (an outage longer than the
/// history, or a queue that overflowed while it was paused) through the sensor's integrating
/// channel ([`ControlLaw::skip_to`]), so an outage of any length is caught up exactly.
///
/// `plant_alive` is asked only when no sample came for the plant timeout: a plant that is
/// alive but paused (its process stopped, its host stalled — docs/DESIGN.md, "Stalls are the
/// machine's") is waited for; only a plant that is gone ends the loop.
pub fn run<T: ControllerTransport, L: ControlLaw + Copy>(
    law: &mut L,
    transport: &mut T,
    cfg: &ControllerConfig,
    rejoin: bool,
    mut plant_alive: impl FnMut() -> bool,
) -> ControllerReport {
    let mut r = ControllerReport {
        robot: cfg.robot,
        answered: 0,
        foreign: 0,
        idle_wakeups: 0,
        allocations_after_warmup: 0,
        counted: 0,
        port_errors: 0,
        first_tick: None,
        faulted: 0,
        ending: Ending::PlantLost,
    };
    let mut dropped_window = 0u64;
    let mut alloc_base = allocations();
    let mut last_tick: Option<u64> = None;
    let mut resuming = rejoin;
    // A restart's history, taken before the live samples (allocated once, at the start).
    let mut backlog: Vec<RobotSample> = Vec::new();
    let mut backlog_next = 0usize;
    // The blend of a resumed integrator: what remains to be moved, and the fraction per tick.
    let mut blend: Option<Vector3<f64>> = None;
    let alpha = (cfg.period_ns as f64 * 1e-9 / RESUME_BLEND_S).min(1.0);
    let mut was_safe = false;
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
        // A restart: read the history first (setup, once) to find where the dead one stopped.
        if resuming {
            let mut history = Vec::new();
            while let Ok(Some(s)) = transport.next_sample() {
                if s.robot == cfg.robot && s.flags & (RobotSample::FLAG_WARMUP | RobotSample::FLAG_STOP) == 0 {
                    history.push(s);
                }
            }
            let Some(last) = history.last() else { continue };
            resuming = false;
            if last.applied_answers != u64::MAX {
                law.set_force_state(ForceState::from_array(last.law_state));
                last_tick = Some(last.applied_answers);
            }
            backlog = history;
            backlog_next = 0;
        }
        // Take every queued sample: catch up on all but the newest, answer the newest.
        let mut newest: Option<RobotSample> = None;
        let mut stop = false;
        loop {
            let s = if backlog_next < backlog.len() {
                backlog_next += 1;
                backlog[backlog_next - 1]
            } else {
                match transport.next_sample() {
                    Ok(Some(s)) => s,
                    Ok(None) => break,
                    Err(_) => {
                        r.port_errors += 1;
                        break;
                    }
                }
            };
            if s.robot != cfg.robot {
                r.foreign += 1;
                continue;
            }
            if s.flags & RobotSample::FLAG_STOP != 0 {
                stop = true;
                break;
            }
            if s.flags & RobotSample::FLAG_WARMUP != 0 {
                // Exercise the law on a copy (its state stays untouched) and the send path.
                let mut scratch = *law;
                let mut c = scratch.update(&s, cfg.clock.read(s.t_s));
                c.answers_tick = RobotCommand::WARMUP;
                c.robot = cfg.robot;
                c.sent_ns = monotonic_ns();
                if transport.send(&c).is_err() {
                    r.port_errors += 1;
                }
                continue;
            }
            if last_tick.is_some_and(|t| s.tick <= t) {
                continue;
            }
            if let Some(prev) = newest.replace(s) {
                bridge_gap(law, last_tick, &prev);
                law.catch_up(&prev);
                last_tick = Some(prev.tick);
            }
        }
        if stop {
            r.ending = Ending::Stopped;
            break;
        }
        let Some(sample) = newest else {
            r.idle_wakeups += 1;
            let now = monotonic_ns();
            if now.saturating_sub(last_seen) > timeout_ns {
                if plant_alive() {
                    last_seen = now;
                    continue;
                }
                r.ending = Ending::PlantLost;
                break;
            }
            continue;
        };
        last_seen = woke;
        timeout_ns = cfg.plant_timeout.as_nanos() as u64;
        // Samples that never reached this controller (paused, or dead, longer than its queue
        // holds): the law's state advances over them from the sensor's integral.
        bridge_gap(law, last_tick, &sample);
        if let (Mode::Free { phase_ns }, None) = (cfg.mode, grid) {
            // Own grid: T/(1 + drift), starting `phase` after the plant's deadline of this tick.
            let period = (cfg.period_ns as f64 / (1.0 + cfg.clock.drift)).round() as u64;
            let start = sample.epoch_ns + sample.tick * cfg.period_ns + phase_ns;
            grid = Some(Ticker { epoch_ns: start, period_ns: period });
        }
        if r.first_tick.is_none() {
            r.first_tick = Some(sample.tick);
            if sample.tick > 0 && last_tick.is_none() {
                // Joining a running system with nothing to resume from: no force step.
                law.start_from(&sample);
            }
        }
        // Back from the plant's safe mode: start bumpless, then blend into the state the law
        // has caught up to.
        let safe = sample.flags & RobotSample::FLAG_SAFE_MODE != 0;
        if safe && !was_safe {
            if let Some(cont) = law.force_state() {
                law.start_from(&sample);
                if let Some(b) = law.force_state() {
                    blend = Some(cont.z - b.z);
                }
            }
        }
        was_safe = safe;
        if let (Some(rest), Some(mut st)) = (blend, law.force_state()) {
            let step = rest * alpha;
            st.z += step;
            law.set_force_state(st);
            let rest = rest - step;
            blend = (rest.norm() > 1e-12).then_some(rest);
        }
        let jump = cfg.faults.clock_jump.filter(|&(at, _)| sample.tick >= at).map_or(0.0, |(_, by)| by);
        let t_local = jump
            + match cfg.time {
                TimeSource::Sample => cfg.clock.read(sample.t_s),
                TimeSource::Wall => cfg.clock.read(woke.saturating_sub(sample.epoch_ns) as f64 * 1e-9),
            };
        let mut c = law.update(&sample, t_local);
        c.law_state = law.force_state().map_or([0.0; LAW_STATE_LEN], ForceState::to_array);
        last_tick = Some(sample.tick);
        if let Some(g) = within(cfg.faults.garbage, sample.tick) {
            c.force_n = [g.value(); 3];
            r.faulted += 1;
        }
        if let Some(every) = within(cfg.faults.drop, sample.tick) {
            dropped_window += 1;
            if dropped_window.is_multiple_of(every) {
                r.faulted += 1;
                continue;
            }
        }
        if let Some(ns) = within(cfg.faults.delay, sample.tick) {
            cotransport_runtime::clock::sleep_until_ns(woke + ns);
            r.faulted += 1;
        }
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
        if sample.flags & RobotSample::FLAG_LAST != 0 {
            r.ending = Ending::Last;
            break;
        }
    }
    r.allocations_after_warmup = allocations() - alloc_base;
    r.counted = r.answered.saturating_sub(cfg.warmup);
    r
}
