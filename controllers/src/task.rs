//! A controller's per-sample work, without its waiting (docs/DESIGN.md, "The tick"): take
//! every queued sample of its robot (catch up on the older ones, answer the newest), the
//! bumpless start after the plant's safe mode, the local time, the law's update, the stamps,
//! the send. [`crate::process::run`] calls it on every wake-up of a real-time controller; the
//! simulator calls it once per tick over the in-process transport with a mock clock. The
//! centralized baseline, which sees every robot, has its own task over every robot's
//! transport ([`CentralizedTask`]). Set up in `new`; no method allocates (but the history a
//! restarted controller reads once).

use cotransport_core::alloc::thread_allocations as allocations;
use cotransport_core::clock::Clock;
use cotransport_core::transport::{ControllerTransport, Sent};
use cotransport_core::{LocalClock, RobotCommand, RobotSample, LAW_STATE_LEN};
use nalgebra::Vector3;

use crate::baseline::CentralizedSqueezeLaw;
use crate::fault::JumpingClock;
use crate::law::{ControlLaw, ForceState};
use crate::process::{ControllerConfig, ControllerReport, Ending, TimeSource, RESUME_BLEND_S};

/// What a wake-up's work came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Sample `tick` of the run that started at `epoch_ns` was answered (or its answer
    /// withheld by the transport, an injected drop: then `last` is false); `last`: it was the
    /// run's last.
    Answered {
        /// The sample's tick.
        tick: u64,
        /// The run's epoch [ns].
        epoch_ns: u64,
        /// The run's last sample.
        last: bool,
    },
    /// No new sample.
    Idle,
    /// The plant stopped the run.
    Stopped,
}

/// One robot's controller task: its law and what the law's answers depend on between samples.
#[derive(Clone, Debug)]
pub struct ControllerTask<L> {
    law: L,
    cfg: ControllerConfig,
    report: ControllerReport,
    last_tick: Option<u64>,
    /// A restart still to read its history.
    resuming: bool,
    backlog: Vec<RobotSample>,
    backlog_next: usize,
    /// The newest sample taken.
    newest: RobotSample,
    /// What remains of a resumed integrator's blend.
    blend: Option<Vector3<f64>>,
    /// The blend's fraction per tick.
    alpha: f64,
    was_safe: bool,
    /// The local clock (with the plan's clock jump, if any).
    clock: JumpingClock,
    alloc_base: u64,
    t_local_s: f64,
}

impl<L: ControlLaw + Copy> ControllerTask<L> {
    /// The task of `cfg.robot`'s controller running `law`; `rejoin`: a restart after a crash
    /// (it resumes from the history, see [`crate::process::run`]).
    pub fn new(law: L, cfg: ControllerConfig, rejoin: bool) -> Self {
        Self {
            law,
            report: ControllerReport {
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
            },
            alpha: (cfg.period_ns as f64 * 1e-9 / RESUME_BLEND_S).min(1.0),
            cfg,
            last_tick: None,
            resuming: rejoin,
            backlog: Vec::new(),
            backlog_next: 0,
            newest: RobotSample::default(),
            blend: None,
            was_safe: false,
            clock: JumpingClock::new(cfg.clock, &cfg.faults),
            alloc_base: allocations(),
            t_local_s: 0.0,
        }
    }

    /// The law.
    pub fn law(&self) -> &L {
        &self.law
    }

    /// The law, to hand back to the caller once the task is done.
    pub fn into_law(self) -> L {
        self.law
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The local time of the last sample answered [s].
    pub fn t_local_s(&self) -> f64 {
        self.t_local_s
    }

    /// What the task did so far (the allocation figures are the loop's).
    pub fn report(&self) -> &ControllerReport {
        &self.report
    }

    /// Counts a wake-up without a new sample or a failed wait (the loop's part of the report).
    pub fn report_mut(&mut self) -> &mut ControllerReport {
        &mut self.report
    }

    /// The work of one wake-up at `woke` (its grid's deadline `scheduled` in free mode): take
    /// every queued sample, catch up on all but the newest, answer the newest.
    #[inline]
    pub fn step<T: ControllerTransport, C: Clock>(
        &mut self,
        transport: &mut T,
        clock: &C,
        woke: u64,
        scheduled: Option<u64>,
    ) -> Step {
        if self.resuming && !self.resume(transport) {
            return Step::Idle;
        }
        match self.take(transport, clock) {
            Taken::Newest => {}
            Taken::Nothing => {
                self.report.idle_wakeups += 1;
                return Step::Idle;
            }
            Taken::Stop => return Step::Stopped,
        }
        let sample = &self.newest;
        // Samples that never reached this controller (paused, or dead, longer than its queue
        // holds): the law's state advances over them from the sensor's integral.
        bridge_gap(&mut self.law, self.last_tick, sample);
        if self.report.first_tick.is_none() {
            self.report.first_tick = Some(sample.tick);
            if sample.tick > 0 && self.last_tick.is_none() {
                // Joining a running system with nothing to resume from: no force step.
                self.law.start_from(sample);
            }
        }
        blend_after_safe_mode(&mut self.law, &mut self.blend, &mut self.was_safe, self.alpha, sample);
        let (tick, epoch_ns, published_ns) = (sample.tick, sample.epoch_ns, sample.published_ns);
        let last = sample.flags & RobotSample::FLAG_LAST != 0;
        let t_local = local_time(&self.clock, self.cfg.time, sample, woke);
        self.t_local_s = t_local;
        let mut c = self.law.update(sample, t_local);
        c.law_state = self.law.force_state().map_or([0.0; LAW_STATE_LEN], ForceState::to_array);
        self.last_tick = Some(tick);
        let latency = match scheduled {
            Some(d) => woke as i64 - d as i64,
            None => woke as i64 - published_ns as i64,
        };
        let answered = self.report.answered + 1;
        if answered == self.cfg.warmup {
            cotransport_core::alloc::arm();
            self.alloc_base = allocations();
        }
        let alloc = if answered > self.cfg.warmup { allocations() - self.alloc_base } else { 0 };
        stamp(&mut c, self.cfg.robot, t_local, woke, latency, alloc);
        c.sent_ns = clock.now_ns();
        match transport.send_answer(&c) {
            Ok(Sent::Delivered) => {}
            Ok(Sent::Withheld) => return Step::Answered { tick, epoch_ns, last: false },
            Err(_) => self.report.port_errors += 1,
        }
        self.report.answered = answered;
        Step::Answered { tick, epoch_ns, last }
    }

    /// Heap allocations since the warm-up (the loop's report).
    pub fn allocations_after_warmup(&self) -> u64 {
        allocations() - self.alloc_base
    }

    /// A restart: reads the history first (setup, once) to find where the dead one stopped.
    /// `false` while there is none yet.
    fn resume<T: ControllerTransport>(&mut self, transport: &mut T) -> bool {
        let mut history = Vec::new();
        while let Ok(Some(s)) = transport.next_sample() {
            if s.robot == self.cfg.robot && s.flags & (RobotSample::FLAG_WARMUP | RobotSample::FLAG_STOP) == 0 {
                history.push(s);
            }
        }
        let Some(last) = history.last() else { return false };
        self.resuming = false;
        if last.applied_answers != u64::MAX {
            self.law.set_force_state(ForceState::from_array(last.law_state));
            self.last_tick = Some(last.applied_answers);
        }
        self.backlog = history;
        self.backlog_next = 0;
        true
    }

    /// Takes every queued sample (the history first after a restart): answers warm-up ones on
    /// a copy of the law, catches up on all but the newest, keeps the newest in `newest`.
    #[inline]
    fn take<T: ControllerTransport, C: Clock>(&mut self, transport: &mut T, clock: &C) -> Taken {
        let mut taken = Taken::Nothing;
        loop {
            let mut kind = Kind::Old;
            let mut warm = None;
            let got = if self.backlog_next < self.backlog.len() {
                self.backlog_next += 1;
                let s = self.backlog[self.backlog_next - 1];
                self.sort(&s, &mut kind, &mut taken, &mut warm);
                true
            } else {
                let (law, newest, last_tick, report) =
                    (&mut self.law, &mut self.newest, &mut self.last_tick, &mut self.report);
                let robot = self.cfg.robot;
                match transport.take_sample(|s| {
                    kind = classify(s, robot, *last_tick);
                    match kind {
                        Kind::Live => keep(law, newest, last_tick, &mut taken, s),
                        Kind::WarmUp => warm = Some(*s),
                        _ => {}
                    }
                }) {
                    Ok(got) => got,
                    Err(_) => {
                        report.port_errors += 1;
                        false
                    }
                }
            };
            if !got {
                break;
            }
            match kind {
                Kind::Foreign => self.report.foreign += 1,
                Kind::Stop => {
                    self.report.ending = Ending::Stopped;
                    return Taken::Stop;
                }
                Kind::WarmUp => {
                    if let Some(s) = warm {
                        self.warm_up(transport, clock, &s);
                    }
                }
                Kind::Old | Kind::Live => {}
            }
        }
        taken
    }

    /// A sample of the history: classified and kept like a live one.
    fn sort(&mut self, s: &RobotSample, kind: &mut Kind, taken: &mut Taken, warm: &mut Option<RobotSample>) {
        *kind = classify(s, self.cfg.robot, self.last_tick);
        match kind {
            Kind::Live => keep(&mut self.law, &mut self.newest, &mut self.last_tick, taken, s),
            Kind::WarmUp => *warm = Some(*s),
            _ => {}
        }
    }

    /// A warm-up sample: exercises the law on a copy (its state stays untouched) and the send
    /// path.
    fn warm_up<T: ControllerTransport, C: Clock>(&mut self, transport: &mut T, clock: &C, s: &RobotSample) {
        let mut scratch = self.law;
        let mut c = scratch.update(s, self.cfg.clock.read(s.t_s));
        c.answers_tick = RobotCommand::WARMUP;
        c.robot = self.cfg.robot;
        c.sent_ns = clock.now_ns();
        if transport.send(&c).is_err() {
            self.report.port_errors += 1;
        }
    }
}

/// The centralized baseline's task: one controller over every robot's transport, answering
/// every robot's newest sample at once (centralized squeeze control (18)). Not a real-time
/// process (the runtime refuses it); it fits the same seam so that the simulator runs it the
/// way it runs the per-robot tasks.
#[derive(Clone, Debug)]
pub struct CentralizedTask {
    law: CentralizedSqueezeLaw,
    clocks: Vec<LocalClock>,
    samples: Vec<RobotSample>,
    t_local_s: Vec<f64>,
    commands: Vec<RobotCommand>,
}

impl CentralizedTask {
    /// The task running `law` for robots with local clocks `clocks` (one per robot).
    pub fn new(law: CentralizedSqueezeLaw, clocks: Vec<LocalClock>) -> Self {
        let n = clocks.len();
        Self {
            law,
            clocks,
            samples: vec![RobotSample::default(); n],
            t_local_s: vec![0.0; n],
            commands: vec![RobotCommand::default(); n],
        }
    }

    /// Every robot's local time at the last samples answered [s].
    pub fn t_local_s(&self) -> &[f64] {
        &self.t_local_s
    }

    /// The work of one wake-up at `woke` over every robot's transport (robot `i` + 1's at
    /// `i`): each one's newest sample, the law over all of them, each command sent on its own
    /// robot's transport. [`Step::Idle`] until every robot has a new sample.
    pub fn step<T: ControllerTransport, C: Clock>(&mut self, transports: &mut [T], clock: &C, woke: u64) -> Step {
        let mut fresh = 0;
        for (i, t) in transports.iter_mut().enumerate() {
            if let Ok(Some(s)) = t.newest() {
                if s.robot as usize == i + 1 && s.flags & RobotSample::FLAG_WARMUP == 0 {
                    self.samples[i] = s;
                    fresh += 1;
                }
            }
        }
        if fresh < transports.len() {
            return Step::Idle;
        }
        let s0 = self.samples[0];
        if s0.flags & RobotSample::FLAG_STOP != 0 {
            return Step::Stopped;
        }
        for ((tl, clock), s) in self.t_local_s.iter_mut().zip(&self.clocks).zip(&self.samples) {
            *tl = clock.read(s.t_s);
        }
        self.law.update_all(&self.samples, &self.t_local_s, &mut self.commands);
        for (i, t) in transports.iter_mut().enumerate() {
            let c = &mut self.commands[i];
            let latency = woke as i64 - self.samples[i].published_ns as i64;
            stamp(c, i as u32 + 1, self.t_local_s[i], woke, latency, 0);
            c.sent_ns = clock.now_ns();
            let _ = t.send(c);
        }
        Step::Answered { tick: s0.tick, epoch_ns: s0.epoch_ns, last: s0.flags & RobotSample::FLAG_LAST != 0 }
    }
}

/// Back from the plant's safe mode: start bumpless, then blend (time constant
/// [`RESUME_BLEND_S`], fraction `alpha` per tick) into the state the law has caught up to.
#[inline]
fn blend_after_safe_mode<L: ControlLaw>(
    law: &mut L,
    blend: &mut Option<Vector3<f64>>,
    was_safe: &mut bool,
    alpha: f64,
    sample: &RobotSample,
) {
    let safe = sample.flags & RobotSample::FLAG_SAFE_MODE != 0;
    if safe && !*was_safe {
        if let Some(cont) = law.force_state() {
            law.start_from(sample);
            if let Some(b) = law.force_state() {
                *blend = Some(cont.z - b.z);
            }
        }
    }
    *was_safe = safe;
    let Some(rest) = *blend else { return };
    if let Some(mut st) = law.force_state() {
        let step = rest * alpha;
        st.z += step;
        law.set_force_state(st);
        let rest = rest - step;
        *blend = (rest.norm() > 1e-12).then_some(rest);
    }
}

/// What a queued sample is to the controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// Another robot's (never delivered by a correct transport: counted).
    Foreign,
    /// The plant's stop.
    Stop,
    /// A warm-up round's.
    WarmUp,
    /// One the law has taken already.
    Old,
    /// A new one.
    Live,
}

#[inline]
fn classify(s: &RobotSample, robot: u32, last_tick: Option<u64>) -> Kind {
    if s.robot != robot {
        Kind::Foreign
    } else if s.flags & RobotSample::FLAG_STOP != 0 {
        Kind::Stop
    } else if s.flags & RobotSample::FLAG_WARMUP != 0 {
        Kind::WarmUp
    } else if last_tick.is_some_and(|t| s.tick <= t) {
        Kind::Old
    } else {
        Kind::Live
    }
}

/// A new sample `s` becomes the newest; the previous newest, if any, is caught up on (the law
/// advances over it without answering).
#[inline]
fn keep<L: ControlLaw>(
    law: &mut L,
    newest: &mut RobotSample,
    last_tick: &mut Option<u64>,
    taken: &mut Taken,
    s: &RobotSample,
) {
    if *taken == Taken::Newest {
        bridge_gap(law, *last_tick, newest);
        law.catch_up(newest);
        *last_tick = Some(newest.tick);
    }
    *newest = *s;
    *taken = Taken::Newest;
}

/// What taking the queued samples found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Taken {
    /// Nothing new.
    Nothing,
    /// A new newest sample (in `newest`).
    Newest,
    /// The plant's stop.
    Stop,
}

/// The local time a controller reads for `sample` woken at `woke` (docs/DESIGN.md, "The
/// tick"): its clock over the sample's `t_k`, or over the wall time since the epoch.
#[inline]
fn local_time(clock: &JumpingClock, time: TimeSource, sample: &RobotSample, woke: u64) -> f64 {
    match time {
        TimeSource::Sample => clock.read(sample.tick, sample.t_s),
        TimeSource::Wall => clock.read(sample.tick, woke.saturating_sub(sample.epoch_ns) as f64 * 1e-9),
    }
}

/// A command's stamps before it is sent (its `sent_ns` is stamped last, by the caller).
#[inline]
fn stamp(c: &mut RobotCommand, robot: u32, t_local_s: f64, woke: u64, wake_latency_ns: i64, allocations: u64) {
    c.robot = robot;
    c.t_local_s = t_local_s;
    c.received_ns = woke;
    c.wake_latency_ns = wake_latency_ns;
    c.allocations = allocations;
}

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
