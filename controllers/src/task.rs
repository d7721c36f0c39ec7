//! A controller's per-sample work, without its waiting (docs/DESIGN.md, "The tick"): take
//! every queued sample of its robot (catch up on the older ones, answer the newest), the
//! bumpless start after the plant's safe mode, the local time, the law's update, the stamps,
//! the send. The one controller loop ([`crate::process::ControllerLoop`]) calls it on every
//! wake-up, in a real-time process ([`crate::process::run`]) and in the simulator alike. The
//! centralized baseline, which sees every robot, has its own task over every robot's
//! transport ([`CentralizedTask`]); both are a [`WakeTask`], the loop's one interface. Set up in `new`; no method allocates (but the history a
//! restarted controller reads once).

use std::time::Duration;

use cotransport_core::alloc::thread_allocations as allocations;
use cotransport_core::clock::Clock;
use cotransport_core::transport::{ControllerTransport, PortError, Sent};
use cotransport_core::{LocalClock, RobotCommand, RobotSample, LAW_STATE_LEN};

use crate::baseline::CentralizedSqueezeLaw;
use crate::config::{ControllerConfig, TimeSource};
use crate::fault::JumpingClock;
use crate::law::{rejoin, rejoin_state, rejoin_words, ControlLaw};
use crate::report::{ControllerReport, Ending};

/// How long a resumed controller takes to move its law's rejoin state from the bumpless value
/// to the one it would have had (time constant): no force step at the hand-over from the
/// plant's safe mode, and, after it, the state the law would have had without the fault, so the
/// load still reaches its target.
pub const RESUME_BLEND_S: f64 = 0.3;

/// What a wake-up's work came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeOutcome {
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

/// The work a controller's loop wakes for ([`crate::process::ControllerLoop`], docs/DESIGN.md,
/// "The lifecycle"): one robot's [`ControllerTask`] over its own transport, or the centralized
/// baseline's [`CentralizedTask`] over every robot's. Both share the one loop, its waits, its
/// timeouts and its endings.
pub trait WakeTask<P: ?Sized> {
    /// Waits up to `timeout` for the plant's wake-up on `ports` (`Ok(false)`: none came).
    fn wait(ports: &mut P, timeout: Duration) -> Result<bool, PortError>;

    /// The work of one wake-up at `woke_ns` (`scheduled_ns`: its own timer's deadline in free
    /// mode, `None` when the plant woke it).
    fn step<C: Clock>(&mut self, ports: &mut P, clock: &C, woke_ns: u64, scheduled_ns: Option<u64>) -> WakeOutcome;

    /// Counts a failed wait.
    fn wait_failed(&mut self);

    /// What the task did, as its process reports it (the loop sets how it ended).
    fn final_report(&self) -> ControllerReport;
}

impl<L: ControlLaw + Clone, T: ControllerTransport> WakeTask<T> for ControllerTask<L> {
    #[inline]
    fn wait(ports: &mut T, timeout: Duration) -> Result<bool, PortError> {
        ports.wait_wake(timeout)
    }

    #[inline]
    fn step<C: Clock>(&mut self, ports: &mut T, clock: &C, woke_ns: u64, scheduled_ns: Option<u64>) -> WakeOutcome {
        ControllerTask::step(self, ports, clock, woke_ns, scheduled_ns)
    }

    fn wait_failed(&mut self) {
        self.report.port_errors += 1;
    }

    fn final_report(&self) -> ControllerReport {
        let mut r = self.report.clone();
        r.allocations_after_warmup = self.allocations_after_warmup();
        r.counted = r.answered.saturating_sub(self.cfg.warmup);
        r
    }
}

impl<T: ControllerTransport> WakeTask<[T]> for CentralizedTask {
    /// Every robot's slot is in one wake group (the controller's core's): the first robot's
    /// wait is the wake-up of all.
    #[inline]
    fn wait(ports: &mut [T], timeout: Duration) -> Result<bool, PortError> {
        ports[0].wait_wake(timeout)
    }

    #[inline]
    fn step<C: Clock>(&mut self, ports: &mut [T], clock: &C, woke_ns: u64, _scheduled_ns: Option<u64>) -> WakeOutcome {
        CentralizedTask::step(self, ports, clock, woke_ns)
    }

    fn wait_failed(&mut self) {
        self.port_errors += 1;
    }

    fn final_report(&self) -> ControllerReport {
        ControllerReport {
            robot: 0,
            answered: self.answered,
            caught_up: 0,
            bridged: self.skipped,
            foreign: self.foreign,
            idle_wakeups: self.idle,
            allocations_after_warmup: self.allocations_after_warmup(),
            counted: if self.warmup == u64::MAX { 0 } else { self.answered.saturating_sub(self.warmup) },
            port_errors: self.port_errors,
            first_tick: self.first_tick,
            faulted: 0,
            ending: Ending::PlantLost,
        }
    }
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
    /// What remains of the blend of the law's rejoin state after the safe mode (its first
    /// `L::REJOIN_WORDS` numbers).
    blend: Option<[f64; LAW_STATE_LEN]>,
    /// The blend's fraction per tick.
    alpha: f64,
    was_safe: bool,
    /// The local clock (with the plan's clock jump, if any).
    clock: JumpingClock,
    alloc_base: u64,
    t_local_s: f64,
}

impl<L: ControlLaw + Clone> ControllerTask<L> {
    /// The task of `cfg.robot`'s controller running `law`; `rejoin`: a restart after a crash
    /// (it resumes from the history, see [`crate::process::run`]). A law whose
    /// [`ControlLaw::REJOIN_WORDS`] exceeds [`LAW_STATE_LEN`] does not compile here.
    pub fn new(law: L, cfg: ControllerConfig, rejoin: bool) -> Self {
        let _ = rejoin_words::<L>();
        Self {
            law,
            report: ControllerReport {
                robot: cfg.robot,
                answered: 0,
                caught_up: 0,
                bridged: 0,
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
    ) -> WakeOutcome {
        if self.resuming && !self.resume(transport) {
            return WakeOutcome::Idle;
        }
        match self.take(transport, clock) {
            Taken::Newest => {}
            Taken::Nothing => {
                self.report.idle_wakeups += 1;
                return WakeOutcome::Idle;
            }
            Taken::Stop => return WakeOutcome::Stopped,
        }
        let sample = &self.newest;
        // Samples that never reached this controller (paused, or dead, longer than its queue
        // holds): the law's state advances over them from the sensor's integral.
        self.report.bridged += bridge_gap(&mut self.law, self.last_tick, sample);
        let t_local = local_time(&self.clock, self.cfg.time, sample, woke);
        self.t_local_s = t_local;
        if self.report.first_tick.is_none() {
            self.report.first_tick = Some(sample.tick);
            if sample.tick > 0 && self.last_tick.is_none() {
                // Joining a running system with nothing to resume from: no force step.
                self.law.start_from(sample, t_local);
            }
        }
        blend_after_safe_mode(&mut self.law, &mut self.blend, &mut self.was_safe, self.alpha, sample, t_local);
        let (tick, epoch_ns, published_ns) = (sample.tick, sample.epoch_ns, sample.published_ns);
        let last = sample.flags & RobotSample::FLAG_LAST != 0;
        let mut c = self.law.update(sample, t_local);
        c.law_state = rejoin_state(&self.law);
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
            Ok(Sent::Withheld) => return WakeOutcome::Answered { tick, epoch_ns, last: false },
            Err(_) => self.report.port_errors += 1,
        }
        self.report.answered = answered;
        WakeOutcome::Answered { tick, epoch_ns, last }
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
            rejoin(&mut self.law, &last.law_state);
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
                self.classify(&s, &mut kind, &mut taken, &mut warm);
                true
            } else {
                let (law, newest, last_tick, report, local) =
                    (&mut self.law, &mut self.newest, &mut self.last_tick, &mut self.report, &self.clock);
                let robot = self.cfg.robot;
                match transport.take_sample(|s| {
                    kind = classify(s, robot, *last_tick);
                    match kind {
                        Kind::Live => keep(law, local, newest, last_tick, &mut taken, report, s),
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
    fn classify(&mut self, s: &RobotSample, kind: &mut Kind, taken: &mut Taken, warm: &mut Option<RobotSample>) {
        *kind = classify(s, self.cfg.robot, self.last_tick);
        match kind {
            Kind::Live => {
                keep(&mut self.law, &self.clock, &mut self.newest, &mut self.last_tick, taken, &mut self.report, s)
            }
            Kind::WarmUp => *warm = Some(*s),
            _ => {}
        }
    }

    /// A warm-up sample: exercises the law on a clone (its state stays untouched) and the send
    /// path.
    fn warm_up<T: ControllerTransport, C: Clock>(&mut self, transport: &mut T, clock: &C, s: &RobotSample) {
        let mut scratch = self.law.clone();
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
/// every robot's newest sample at once (centralized squeeze control (18)). The simulator runs
/// it the way it runs the per-robot tasks; in real time it is the one process
/// `cotransport controller --centralized`, the only one wired to every robot (docs/RUNTIME.md,
/// "The centralized baseline in real time").
#[derive(Clone, Debug)]
pub struct CentralizedTask {
    law: CentralizedSqueezeLaw,
    clocks: Vec<LocalClock>,
    samples: Vec<RobotSample>,
    t_local_s: Vec<f64>,
    commands: Vec<RobotCommand>,
    /// Ticks answered.
    answered: u64,
    /// Ticks between two answered ones that the law never saw (it reads only the newest).
    skipped: u64,
    /// The last tick answered.
    last_tick: Option<u64>,
    /// Answers before the allocation count's baseline is taken (`u64::MAX`: never, the
    /// simulator's).
    warmup: u64,
    alloc_base: u64,
    /// Samples of another robot than their transport's (a broken wiring: must stay 0).
    foreign: u64,
    /// Failed receives, sends and waits.
    port_errors: u64,
    /// Wake-ups that answered nothing (a warm-up round, or not every robot's sample new yet).
    idle: u64,
    /// The first tick answered.
    first_tick: Option<u64>,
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
            answered: 0,
            skipped: 0,
            last_tick: None,
            warmup: u64::MAX,
            alloc_base: 0,
            foreign: 0,
            port_errors: 0,
            idle: 0,
            first_tick: None,
        }
    }

    /// Counts the calling thread's heap allocations after `warmup` answered ticks, stamped in
    /// every command (a real-time process's loop; the simulator's task counts none).
    pub fn counting_allocations_after(mut self, warmup: u64) -> Self {
        self.warmup = warmup;
        self
    }

    /// Ticks answered so far.
    pub fn answered(&self) -> u64 {
        self.answered
    }

    /// Ticks the law never saw between two it answered (it reads only each robot's newest
    /// sample; a late wake-up skips the older ones), so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Samples that came on another robot's transport (must stay 0), and failed receives and
    /// sends, so far.
    pub fn errors(&self) -> (u64, u64) {
        (self.foreign, self.port_errors)
    }

    /// Heap allocations of the calling thread since the warm-up ended (0 before).
    pub fn allocations_after_warmup(&self) -> u64 {
        if self.answered > self.warmup {
            allocations() - self.alloc_base
        } else {
            0
        }
    }

    /// Every robot's local time at the last samples answered [s].
    pub fn t_local_s(&self) -> &[f64] {
        &self.t_local_s
    }

    /// The work of one wake-up at `woke` over every robot's transport (robot `i` + 1's at
    /// `i`): each one's newest sample, the law over all of them, each command sent on its own
    /// robot's transport. [`WakeOutcome::Idle`] until every robot has a new sample.
    pub fn step<T: ControllerTransport, C: Clock>(
        &mut self,
        transports: &mut [T],
        clock: &C,
        woke: u64,
    ) -> WakeOutcome {
        let (mut fresh, mut warm) = (0, 0);
        for (i, t) in transports.iter_mut().enumerate() {
            match t.newest() {
                Ok(Some(s)) if s.robot as usize != i + 1 => self.foreign += 1,
                Ok(Some(s)) => {
                    self.samples[i] = s;
                    if s.flags & RobotSample::FLAG_WARMUP == 0 {
                        fresh += 1;
                    } else {
                        warm += 1;
                    }
                }
                Ok(None) => {}
                Err(_) => self.port_errors += 1,
            }
        }
        if warm == transports.len() {
            self.warm_up(transports, clock);
            self.idle += 1;
            return WakeOutcome::Idle;
        }
        if fresh < transports.len() {
            self.idle += 1;
            return WakeOutcome::Idle;
        }
        let s0 = self.samples[0];
        if s0.flags & RobotSample::FLAG_STOP != 0 {
            return WakeOutcome::Stopped;
        }
        for ((tl, clock), s) in self.t_local_s.iter_mut().zip(&self.clocks).zip(&self.samples) {
            *tl = clock.read(s.t_s);
        }
        self.law.update_all(&self.samples, &self.t_local_s, &mut self.commands);
        self.answered += 1;
        if let Some(t) = self.last_tick {
            self.skipped += s0.tick.saturating_sub(t + 1);
        }
        self.last_tick = Some(s0.tick);
        self.first_tick.get_or_insert(s0.tick);
        if self.answered == self.warmup {
            self.alloc_base = allocations();
        }
        let alloc = self.allocations_after_warmup();
        for (i, t) in transports.iter_mut().enumerate() {
            let c = &mut self.commands[i];
            let latency = woke as i64 - self.samples[i].published_ns as i64;
            stamp(c, i as u32 + 1, self.t_local_s[i], woke, latency, alloc);
            c.sent_ns = clock.now_ns();
            if t.send(c).is_err() {
                self.port_errors += 1;
            }
        }
        WakeOutcome::Answered { tick: s0.tick, epoch_ns: s0.epoch_ns, last: s0.flags & RobotSample::FLAG_LAST != 0 }
    }

    /// A warm-up round (every robot's sample flagged [`RobotSample::FLAG_WARMUP`]): the law run
    /// on a clone (its state stays untouched) and every command sent, marked
    /// [`RobotCommand::WARMUP`], so that the law's and the sends' code paths and pages are warm
    /// before tick 0 (as [`ControllerTask`] does for one robot).
    fn warm_up<T: ControllerTransport, C: Clock>(&mut self, transports: &mut [T], clock: &C) {
        let mut scratch = self.law.clone();
        for ((tl, clock), s) in self.t_local_s.iter_mut().zip(&self.clocks).zip(&self.samples) {
            *tl = clock.read(s.t_s);
        }
        scratch.update_all(&self.samples, &self.t_local_s, &mut self.commands);
        for (i, t) in transports.iter_mut().enumerate() {
            let c = &mut self.commands[i];
            c.answers_tick = RobotCommand::WARMUP;
            c.robot = i as u32 + 1;
            c.sent_ns = clock.now_ns();
            if t.send(c).is_err() {
                self.port_errors += 1;
            }
        }
    }
}

/// Back from the plant's safe mode (docs/DESIGN.md, "Exact recovery"): on the first answered
/// sample that finds the robot in safe mode the law starts bumpless ([`ControlLaw::start_from`]),
/// then its rejoin state is blended (time constant [`RESUME_BLEND_S`], fraction `alpha` per
/// tick) from the bumpless value into the one it had caught up to, word by word over its
/// [`ControlLaw::REJOIN_WORDS`] numbers (for the paper's law only the integrator `z` differs,
/// the words `start_from` leaves alone get zero steps).
#[inline]
fn blend_after_safe_mode<L: ControlLaw>(
    law: &mut L,
    blend: &mut Option<[f64; LAW_STATE_LEN]>,
    was_safe: &mut bool,
    alpha: f64,
    sample: &RobotSample,
    t_local_s: f64,
) {
    let n = rejoin_words::<L>();
    let safe = sample.flags & RobotSample::FLAG_SAFE_MODE != 0;
    if safe && !*was_safe {
        let caught_up = rejoin_state(law);
        law.start_from(sample, t_local_s);
        if n > 0 {
            let bumpless = rejoin_state(law);
            let mut rest = [0.0; LAW_STATE_LEN];
            for ((r, c), b) in rest.iter_mut().zip(&caught_up).zip(&bumpless).take(n) {
                *r = c - b;
            }
            *blend = Some(rest);
        }
    }
    *was_safe = safe;
    let Some(mut rest) = *blend else { return };
    let mut words = rejoin_state(law);
    let mut left = 0.0;
    for (w, r) in words.iter_mut().zip(rest.iter_mut()).take(n) {
        let step = *r * alpha;
        *w += step;
        *r -= step;
        left += *r * *r;
    }
    rejoin(law, &words);
    *blend = (left.sqrt() > 1e-12).then_some(rest);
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
/// advances over it without answering, at the local time of its `t_k` on `clock`), counted
/// in `report`.
#[inline]
fn keep<L: ControlLaw>(
    law: &mut L,
    clock: &JumpingClock,
    newest: &mut RobotSample,
    last_tick: &mut Option<u64>,
    taken: &mut Taken,
    report: &mut ControllerReport,
    s: &RobotSample,
) {
    if *taken == Taken::Newest {
        report.bridged += bridge_gap(law, *last_tick, newest);
        law.catch_up(newest, clock.read(newest.tick, newest.t_s));
        report.caught_up += 1;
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
/// never saw ([`ControlLaw::skip_to`]); nothing when there is no gap. Returns how many
/// samples it bridged.
#[inline]
fn bridge_gap<L: ControlLaw>(law: &mut L, last_tick: Option<u64>, s: &RobotSample) -> u64 {
    match last_tick {
        Some(t) if s.tick > t + 1 => {
            law.skip_to(s.tick - t - 1, s);
            s.tick - t - 1
        }
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use cotransport_core::clock::MockClock;
    use cotransport_core::inproc::InProcess;
    use cotransport_core::transport::PlantTransport;
    use nalgebra::Vector3;

    use super::*;
    use crate::config::Mode;
    use crate::fault::FaultPlan;

    /// A law written as a user would, through the trait only: PI on `x` to `x* = 0.1 + t`, with
    /// the integrator and the local time of its last answer as its rejoin state (two numbers),
    /// and a bumpless start that sets the integrator to the measured force.
    #[derive(Clone, Copy, Debug, Default, PartialEq)]
    struct UserPi {
        integral: f64,
        last_t: f64,
    }

    impl ControlLaw for UserPi {
        const REJOIN_WORDS: usize = 2;

        fn update(&mut self, s: &RobotSample, t_local_s: f64) -> RobotCommand {
            let e = 0.1 + t_local_s - s.position[1];
            let u = 50.0 * e + self.integral;
            self.integral += 1e-3 * (e - s.force_n[1]);
            self.last_t = t_local_s;
            RobotCommand::new(s.tick, Vector3::new(0.0, u, 0.0))
        }
        fn save(&self, out: &mut [f64]) {
            out.copy_from_slice(&[self.integral, self.last_t]);
        }
        fn restore(&mut self, w: &[f64]) {
            (self.integral, self.last_t) = (w[0], w[1]);
        }
        fn start_from(&mut self, s: &RobotSample, _t_local_s: f64) {
            self.integral = s.force_n[1];
        }
    }

    fn config(offset_s: f64) -> ControllerConfig {
        ControllerConfig {
            robot: 1,
            mode: Mode::Lockstep,
            time: TimeSource::Sample,
            clock: LocalClock::new(offset_s, 0.0),
            period_ns: 1_000_000,
            plant_timeout: Duration::MAX,
            start_timeout: Duration::MAX,
            warmup: u64::MAX,
            faults: FaultPlan::default(),
        }
    }

    /// Sample `k` of a scripted run; `applied`: the command the drive echoes, if any.
    fn sample(k: u64, applied: Option<&RobotCommand>, flags: u32) -> RobotSample {
        let kf = k as f64;
        RobotSample {
            tick: k,
            t_s: kf * 1e-3,
            position: [0.0, 0.1 + 0.002 * (kf * 0.05).sin(), 0.0],
            force_n: [0.0, 3.0 * (kf * 0.01).cos(), 0.0],
            robot: 1,
            flags,
            applied_answers: applied.map_or(u64::MAX, |c| c.answers_tick),
            law_state: applied.map_or([0.0; LAW_STATE_LEN], |c| c.law_state),
            ..Default::default()
        }
    }

    /// Publishes `samples` to the task's lane, wakes it and steps it once; the command it sent.
    fn step(task: &mut ControllerTask<UserPi>, bus: &mut InProcess, samples: &[RobotSample]) -> Option<RobotCommand> {
        for s in samples {
            bus.publish(0, s).unwrap();
        }
        bus.wake(false);
        let clock = MockClock::new(0);
        let lane = bus.lane(0);
        lane.wait_wake(Duration::ZERO).unwrap();
        task.step(lane, &clock, 0, None);
        bus.take(0).unwrap()
    }

    /// The task saves a user law's rejoin words into every command (the rest zero), catches up
    /// on queued samples at their own local time, and a restarted task resumes from the words
    /// the plant echoes: its commands are the ones the uninterrupted controller sends.
    #[test]
    fn a_user_law_rejoins_from_its_own_words() {
        let mut bus = InProcess::new(1, 64);
        let mut alive = ControllerTask::new(UserPi::default(), config(0.25), false);
        let mut sent: Vec<RobotCommand> = Vec::new();
        for k in 0..40 {
            let c = step(&mut alive, &mut bus, &[sample(k, sent.last(), 0)]).unwrap();
            assert_eq!(c.answers_tick, k);
            assert_eq!(&c.law_state[..2], &[alive.law().integral, alive.law().last_t]);
            assert!(c.law_state[2..].iter().all(|&w| w == 0.0));
            assert_eq!(c.t_local_s, k as f64 * 1e-3 + 0.25);
            sent.push(c);
        }
        // The controller dies after answering 39; the drive holds (and echoes) command 39.
        // The uninterrupted one finds 40..45 queued: it catches up on 40..44 and answers 45.
        let held: Vec<RobotSample> = (40..46).map(|k| sample(k, sent.last(), 0)).collect();
        let mut stepped = alive.clone();
        let reference = step(&mut stepped, &mut bus, &held).unwrap();
        assert_eq!(reference.answers_tick, 45);
        let mut caught = *alive.law();
        for s in &held[..5] {
            caught.catch_up(s, s.t_s + 0.25);
        }
        let direct = caught.update(&held[5], held[5].t_s + 0.25);
        assert_eq!((reference.force_n, *stepped.law()), (direct.force_n, caught));
        // A restart reads the service's history (the whole run so far) and resumes.
        let history: Vec<RobotSample> =
            (0..40).map(|k| sample(k, k.checked_sub(1).map(|j| &sent[j as usize]), 0)).collect();
        let mut restarted = ControllerTask::new(UserPi::default(), config(0.25), true);
        let mut bus2 = InProcess::new(1, 128);
        let all: Vec<RobotSample> = history.iter().chain(&held).copied().collect();
        let c = step(&mut restarted, &mut bus2, &all).unwrap();
        assert_eq!(c.answers_tick, 45);
        assert_eq!(c.force_n, reference.force_n);
        assert_eq!(c.law_state, reference.law_state);
        assert_eq!(restarted.report().first_tick, Some(45));
    }

    /// Back from the plant's safe mode the task starts a user law bumpless and blends its rejoin
    /// words back into the caught-up state with the time constant: the first command carries the
    /// bumpless integrator, the state then converges to the uninterrupted one.
    #[test]
    fn a_user_law_is_blended_back_after_the_safe_mode() {
        let mut bus = InProcess::new(1, 4);
        let mut task = ControllerTask::new(UserPi::default(), config(0.0), false);
        let mut twin = UserPi::default();
        let mut last = None;
        for k in 0..100 {
            last = step(&mut task, &mut bus, &[sample(k, last.as_ref(), 0)]);
            twin.update(&sample(k, None, 0), k as f64 * 1e-3);
        }
        assert_eq!(task.law().integral, twin.integral);
        // Sample 100 finds the robot in safe mode: the law answers from the measured force.
        let s = sample(100, None, RobotSample::FLAG_SAFE_MODE);
        let c = step(&mut task, &mut bus, &[s]).unwrap();
        let alpha = 1e-3 / RESUME_BLEND_S;
        let caught_up = twin.integral;
        let gap = caught_up - s.force_n[1];
        let e = 0.1 + 0.1 - s.position[1];
        assert!((c.force_n[1] - (50.0 * e + s.force_n[1] + gap * alpha)).abs() < 1e-12, "{c:?}");
        twin.update(&s, 0.1);
        for k in 101..12_000u64 {
            let s = sample(k, None, 0);
            step(&mut task, &mut bus, &[s]);
            twin.update(&s, k as f64 * 1e-3);
            let left = (task.law().integral - twin.integral).abs();
            // Exponential with time constant RESUME_BLEND_S (the integrators' own steps are the
            // same in both, since they do not depend on the integrator).
            let bound = gap.abs() * (1.0 - alpha).powi((k - 99) as i32) + 1e-12;
            assert!(left <= bound * (1.0 + 1e-9), "tick {k}: {left} > {bound}");
        }
        // The blend ends once what is left is below 1e-12: the uninterrupted state, to rounding.
        assert!((task.law().integral - twin.integral).abs() < 1e-11);
        assert!(gap.abs() > 0.1, "the test needs a step to blend: {gap}");
    }
}
