//! The plant process's hard loop (docs/DESIGN.md, "The tick" and "Real time"): on one absolute grid of deadlines, each tick
//! takes the commands that answer the previous sample, samples, integrates one period, then
//! publishes the samples and wakes the controllers — core by core, the other cores' first, one
//! `FUTEX_WAKE` per core where a controller waits (the transport's wake-up: `cotransport-iceoryx2`'s wake board) — and
//! publishes the telemetry last (observers only). Setup ([`PlantLoop::new`],
//! [`PlantLoop::publish_initial`]) allocates; the ticks ([`PlantRun::poll`]) do not, takes no lock, logs
//! nothing, and makes no system call but the deadline sleep and the wake-ups (the clock reads
//! are the vDSO's).
//!
//! The tick's start is the timing contract of docs/DESIGN.md ("Stalls are the machine's"):
//! with [`OverrunPolicy::Delay`] (the default) a tick waits — the grid slips by whole periods —
//! until every controller has had its period of CPU after the previous sample's publish: after
//! a late publish (the plant's own overrun or a stall during its tick), after the plant's own
//! late wake-up (its core stalled, or the process was stopped), and, for a robot whose answer
//! is missing, after any stall the [`StallWatch`](cotransport_core::stall::StallWatch) saw
//! on that robot's core. A command still missing then is late: its controller had its period.
//!
//! Order within a tick: the commands are taken *before* sample `k` is published. A command
//! answering `k − 1` must have arrived before tick `k`'s deadline either way, so this is the
//! order of docs/DESIGN.md, "The tick" for every on-time command; it also keeps a fast controller's answer to
//! sample `k` from displacing the answer to `k − 1` in the one-sample buffer. The step is
//! integrated before the samples go out (they are `y_k`, taken before it): publishing is the
//! tick's last real work, so a controller sharing the plant's core answers without waiting
//! for the integrator.

use std::sync::atomic::{AtomicBool, Ordering};

use cotransport_core::alloc::thread_allocations as allocations;
use cotransport_core::clock::{sleep_until_ns, Clock, Grid, Monotonic};
use cotransport_core::stall::StallView;
use cotransport_core::transport::{PlantStatusBoard, PlantTransport};
use cotransport_core::{monotonic_ns, PlantTelemetry, RobotCommand, RobotSample, LAW_STATE_LEN, MAX_RT_ROBOTS};
use cotransport_kinematics::Planar;
use nalgebra::Vector3;

use cotransport_hardware::{Hardware, HardwareFault, LoadState, Reading, ReadingLimits, TimeBase};

use crate::dynamics::Plant;
use crate::safety::{Gate, SafetyGate};

/// What the plant does when a tick cannot start on time (docs/DESIGN.md, "Stalls are the
/// machine's").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OverrunPolicy {
    /// The tick waits (the grid slips by whole periods) until every controller has had its
    /// period of CPU: a stall delays ticks, never compresses them.
    #[default]
    Delay,
    /// The missed ticks run back to back on the fixed grid (the controllers sharing the
    /// plant's core get no CPU in between and are counted late): the behaviour before the
    /// contract, kept so that the harness can show the difference.
    CatchUp,
}

impl OverrunPolicy {
    /// Every policy, for a command line's choices.
    pub const ALL: [Self; 2] = [Self::Delay, Self::CatchUp];

    /// The CLI's name.
    pub fn name(self) -> &'static str {
        match self {
            OverrunPolicy::Delay => "delay",
            OverrunPolicy::CatchUp => "catch-up",
        }
    }
}

/// How the loop runs.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantLoopConfig {
    /// Ticks to run.
    pub ticks: u64,
    /// Period `T` [s] (the samples' `t_s = k · T`).
    pub period_s: f64,
    /// Period [ns], `T` rounded to the nanosecond (the grid's).
    pub period_ns: u64,
    /// Ticks after which the allocation counter's baseline is taken.
    pub warmup_ticks: u64,
    /// What a tick that cannot start on time does.
    pub overrun: OverrunPolicy,
    /// A wake-up later than this after its deadline is the plant's own stall [ns].
    pub stall_threshold_ns: u64,
    /// The longest a tick waits for a stalled core to come back before it charges the
    /// missing commands as late [ns].
    pub max_stall_wait_ns: u64,
    /// Per robot: the slot of its controller's core in the stall watch (`None`: unknown, e.g.
    /// on another host; the plant's own core is then the one that counts).
    pub controller_slots: Vec<Option<usize>>,
    /// The slot of the plant's own core in the stall watch.
    pub plant_slot: Option<usize>,
}

impl PlantLoopConfig {
    /// A configuration with the contract's defaults: `delay`, a stall from 200 µs (or a fifth
    /// of the period), at most 2 s of waiting for a stalled core, no stall watch.
    pub fn new(ticks: u64, period_s: f64, warmup_ticks: u64) -> Self {
        let period_ns = (period_s * 1e9).round() as u64;
        Self {
            ticks,
            period_s,
            period_ns,
            warmup_ticks,
            overrun: OverrunPolicy::Delay,
            stall_threshold_ns: (period_ns / 5).min(200_000),
            max_stall_wait_ns: 2_000_000_000,
            controller_slots: Vec::new(),
            plant_slot: None,
        }
    }
}

/// Why a tick was late or delayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StallCause {
    /// The machine did not run a core of the run (the plant woke late, the stall watch saw a
    /// stall, or the process was stopped).
    Machine,
    /// The plant's own work overran its period.
    Own,
}

/// One tick that started late or was delayed (the plant's own lateness, apart from the
/// robots').
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PlantStall {
    /// The tick.
    pub tick: u64,
    /// How late the plant woke for it, after its (possibly slipped) deadline [ns].
    pub late_ns: u64,
    /// How far the tick was moved past its deadline to keep the controllers' period [ns].
    pub delay_ns: u64,
    /// Why.
    pub cause: StallCause,
}

/// Most [`PlantStall`] entries a report keeps (preallocated; more are counted).
pub const MAX_STALL_ENTRIES: usize = 4096;

/// The plant's time per phase of its ticks, summed over the run [ns] (divide by `ticks` for a
/// tick's mean): what a tick costs, and how much of it is the physics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TickPhases {
    /// From the wake-up to the model: taking the commands (one receive per robot), and any
    /// wait for a stalled core (the timing contract).
    pub take_ns: u64,
    /// Sampling, the watchdog, the telemetry's fields and the integration step.
    pub model_ns: u64,
    /// Publishing the samples (one iceoryx2 publish per robot), wake-ups excluded.
    pub publish_ns: u64,
    /// Waking the other cores' controllers (their core's waker, or each of them).
    pub wake_other_ns: u64,
    /// Waking the controllers on the plant's own core.
    pub wake_own_ns: u64,
    /// Publishing the telemetry.
    pub telemetry_ns: u64,
}

/// What the loop did.
#[derive(Clone, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct PlantReport {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that started after the next deadline had passed.
    pub overruns: u64,
    /// Late commands per robot.
    pub late: Vec<u32>,
    /// Rejected commands per robot.
    pub rejected: Vec<u32>,
    /// Safe-mode entries per robot.
    pub safe_entries: Vec<u32>,
    /// Heap allocations after warm-up.
    pub allocations_after_warmup: u64,
    /// Ticks counted for the allocations.
    pub counted_ticks: u64,
    /// Stopped early (signal).
    pub stopped: bool,
    /// Failed publishes or receives.
    pub port_errors: u64,
    /// `FUTEX_WAKE` calls made (at most one per core a tick: only where a controller waits).
    #[serde(default)]
    pub wake_calls: u64,
    /// Where the ticks' time went, summed over the run [ns].
    #[serde(default)]
    pub phases: TickPhases,
    /// Ticks that started late or were delayed (at most [`MAX_STALL_ENTRIES`]).
    #[serde(default)]
    pub stalls: Vec<PlantStall>,
    /// Such ticks beyond [`MAX_STALL_ENTRIES`].
    #[serde(default)]
    pub stalls_dropped: u64,
    /// How far the grid slipped in all [ns] (the wall time the run took beyond its simulated
    /// time, but for the last tick's own work).
    #[serde(default)]
    pub slip_ns: u64,
    /// Of it, slipped because of the plant's own work (no stall seen) [ns].
    #[serde(default)]
    pub slip_own_ns: u64,
    /// Wall time from tick 0's deadline to the end of the last tick [ns].
    #[serde(default)]
    pub wall_ns: u64,
    /// The hardware's failed reads and writes ([`Hardware`]); the first stops the run with
    /// an emergency stop.
    #[serde(default)]
    pub hardware_faults: u64,
    /// The first of them, said ([`HardwareFailure`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hardware_failure: Option<String>,
    /// The hardware's time was physical ([`TimeBase::Physical`]): the grid never slipped, and
    /// every overrun is a tick run late on robots that kept moving.
    #[serde(default)]
    pub physical_time: bool,
}

/// A fault of the hardware as the loop saw it: its tick, and what failed (a read, a write, or
/// a reading outside the hardware's [`ReadingLimits`]). Copied in the loop, said after it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HardwareFailure {
    /// [`Hardware::read`] failed.
    Read {
        /// The tick.
        tick: u64,
        /// The implementation's error.
        fault: HardwareFault,
    },
    /// [`Hardware::write`] failed.
    Write {
        /// The tick.
        tick: u64,
        /// The implementation's error.
        fault: HardwareFault,
    },
    /// A reading outside its bound (or not a number).
    Reading {
        /// The tick.
        tick: u64,
        /// The robot (0-based).
        robot: usize,
        /// `position`, `velocity` or `force`.
        quantity: &'static str,
        /// The component (0: θ or the torque, 1: x, 2: y).
        component: usize,
        /// The value read.
        value: f64,
        /// Its bound ([`ReadingLimits`]).
        bound: f64,
    },
}

impl std::fmt::Display for HardwareFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            HardwareFailure::Read { tick, fault } => write!(f, "tick {tick}: the read failed: {fault}"),
            HardwareFailure::Write { tick, fault } => write!(f, "tick {tick}: the write failed: {fault}"),
            HardwareFailure::Reading { tick, robot, quantity, component, value, bound } => {
                let (name, unit) = match (quantity, component) {
                    ("position", 0) => ("θ", "rad"),
                    ("position", 1) => ("x", "m"),
                    ("position", _) => ("y", "m"),
                    ("velocity", 0) => ("θ̇", "rad/s"),
                    ("velocity", 1) => ("ẋ", "m/s"),
                    ("velocity", _) => ("ẏ", "m/s"),
                    (_, 0) => ("torque", "N m"),
                    (_, 1) => ("f_x", "N"),
                    _ => ("f_y", "N"),
                };
                let robot = robot + 1;
                if value.is_finite() {
                    write!(
                        f,
                        "tick {tick}: robot {robot}'s {quantity} reading {name} = {value} {unit} is outside the \
                         hardware's range (|{name}| < {bound} {unit})"
                    )
                } else {
                    let what = if value.is_nan() { "not a number" } else { "infinite" };
                    write!(f, "tick {tick}: robot {robot}'s {quantity} reading {name} is {what}")
                }
            }
        }
    }
}

/// What the timing part of a tick hands its work: the flags of the samples and the timing
/// figures the telemetry reports (all zero in the simulator, which has no timing).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TickInput {
    /// The run's epoch (tick 0's deadline) [ns], stamped on every sample.
    pub epoch_ns: u64,
    /// [`RobotSample::FLAG_STOP`], [`RobotSample::FLAG_LAST`] or 0.
    pub flags: u32,
    /// The tick's (possibly slipped) deadline [ns].
    pub deadline_ns: u64,
    /// How late the plant woke for it [ns].
    pub wake_latency_ns: i64,
    /// When the commands answering the previous sample were taken [ns].
    pub commands_taken_ns: u64,
    /// The previous tick's compute time [ns].
    pub previous_compute_ns: u64,
    /// Overruns so far.
    pub overruns: u64,
    /// How far the grid has slipped [ns].
    pub slip_ns: u64,
    /// How far this tick was delayed for a stalled core [ns].
    pub stall_delay_ns: u64,
    /// Heap allocations since the warm-up.
    pub allocations: u64,
}

/// When a tick's samples went out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Published {
    /// The first sample's stamp [ns].
    pub first_ns: u64,
    /// When the last wake-up was made (the controllers' period counts from it) [ns].
    pub woken_ns: u64,
    /// Wake-up system calls made.
    pub wake_calls: u32,
}

/// The plant's per-tick work, without its timing (docs/DESIGN.md, "The tick"): take the
/// commands that answer the previous sample through the watchdog, sample, integrate, publish
/// and wake. [`PlantRun::poll`] calls it once a tick may go, on the real clock in a real-time
/// run ([`WarmPlant::run`]) and on the simulator's stepped clock. Allocated in
/// [`PlantTick::new`]; no method allocates. The robots are its [`Hardware`] (the built-in
/// physics, [`Plant`], unless a plant program brings its own).
#[derive(Clone, Debug)]
pub struct PlantTick<H: Hardware = Plant> {
    hardware: H,
    /// Period `T` [s].
    period_s: f64,
    /// The next tick to work (`k` of its sample).
    next_tick: u64,
    /// This tick's readings, as the hardware gave them.
    readings: Vec<Reading>,
    /// The force sensor's integrating channel per robot, contact frame and world frame:
    /// `Σ_{j<k} T R(θ_j)ᵀ f_j` and `Σ_{j<k} T f_j` over the readings [N s]
    /// ([`RobotSample::force_integral_ns`]).
    integral: Vec<(Planar, Planar)>,
    /// Per robot: in safe mode (what [`Hardware::write`] is told).
    safe: Vec<bool>,
    /// Failed reads and writes ([`Hardware`]'s faults).
    hardware_faults: u64,
    /// The first of them, to name it.
    first_failure: Option<HardwareFailure>,
    /// The hardware's range of readings ([`Hardware::reading_limits`]).
    limits: ReadingLimits,
    samples: Vec<RobotSample>,
    applied: Vec<Planar>,
    applied_answers: Vec<u64>,
    late: Vec<u32>,
    law_state: Vec<[f64; LAW_STATE_LEN]>,
    /// This tick's on-time command per robot, as taken so far.
    fresh: Vec<Option<RobotCommand>>,
    /// Per robot: its previous command was on time (only such a robot's missing answer can be
    /// a stall's doing: one already late is not waited for).
    was_on_time: Vec<bool>,
    safety: SafetyGate,
    telemetry: Box<PlantTelemetry>,
    /// The load at `t_k` of the last tick worked (before its step).
    sampled: LoadState,
}

impl<H: Hardware> PlantTick<H> {
    /// The work of `hardware`'s ticks of `period_s` through `safety`, at rest before tick 0.
    pub fn new(hardware: H, period_s: f64, safety: SafetyGate) -> Self {
        let n = hardware.robots();
        let mut telemetry = Box::<PlantTelemetry>::default();
        telemetry.robots = n as u32;
        Self {
            sampled: hardware.ground_truth().map_or_else(LoadState::default, |g| *g.load),
            limits: hardware.reading_limits(),
            hardware,
            period_s,
            next_tick: 0,
            readings: vec![Reading::default(); n],
            integral: vec![(Vector3::zeros(), Vector3::zeros()); n],
            safe: vec![false; n],
            hardware_faults: 0,
            first_failure: None,
            samples: vec![RobotSample::default(); n],
            applied: vec![Vector3::zeros(); n],
            applied_answers: vec![u64::MAX; n],
            late: vec![0; n],
            law_state: vec![[0.0; LAW_STATE_LEN]; n],
            fresh: vec![None; n],
            was_on_time: vec![true; n],
            safety,
            telemetry,
        }
    }

    /// The hardware (a simulation's state is `x_{k+1}` once tick `k` is worked).
    pub fn hardware(&self) -> &H {
        &self.hardware
    }

    /// The next tick to work.
    pub fn tick(&self) -> u64 {
        self.next_tick
    }

    /// Period `T` [s].
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The hardware's failed reads and writes so far.
    pub fn hardware_faults(&self) -> u64 {
        self.hardware_faults
    }

    /// The hardware's first fault, if any.
    pub fn first_failure(&self) -> Option<HardwareFailure> {
        self.first_failure
    }

    /// Counts a fault of the hardware, keeping the first.
    #[cold]
    fn fail(&mut self, failure: HardwareFailure) {
        self.hardware_faults += 1;
        self.first_failure.get_or_insert(failure);
    }

    /// The first reading of tick `k` outside the hardware's limits, as a failure.
    #[cold]
    fn reading_failure(&self, k: u64) -> HardwareFailure {
        let outside = self.readings.iter().enumerate().find_map(|(i, r)| Some((i, self.limits.first_outside(r)?)));
        let (robot, (quantity, component, value, bound)) = outside.unwrap_or((0, ("reading", 0, f64::NAN, 0.0)));
        HardwareFailure::Reading { tick: k, robot, quantity, component, value, bound }
    }

    /// The samples `y_k` of the last tick worked, as published.
    pub fn samples(&self) -> &[RobotSample] {
        &self.samples
    }

    /// The load at `t_k` of the last tick worked.
    pub fn sampled_state(&self) -> &LoadState {
        &self.sampled
    }

    /// The commands acting during `[t_k, t_{k+1})` of the last tick worked.
    pub fn applied(&self) -> &[Planar] {
        &self.applied
    }

    /// Robot `i`'s late commands so far.
    pub fn late(&self, i: usize) -> u32 {
        self.late[i]
    }

    /// The watchdog.
    pub fn safety(&self) -> &SafetyGate {
        &self.safety
    }

    /// Forgets the commands taken for the previous tick (the start of a tick's taking).
    #[inline]
    pub fn clear_taken(&mut self) {
        for f in self.fresh.iter_mut() {
            *f = None;
        }
    }

    /// Takes every robot's newest command; keeps those answering sample `k − 1` (`k` ≥ 1).
    /// Returns how many robots still have none; counts failed receives in `errors`.
    #[inline]
    pub fn take<T: PlantTransport>(&mut self, transport: &mut T, k: u64, errors: &mut u64) -> usize {
        let mut missing = 0;
        for i in 0..self.fresh.len() {
            if self.fresh[i].is_some() {
                continue;
            }
            let fresh = &mut self.fresh[i];
            let taken = transport.take_with(i, |c| {
                if c.answers_tick == k - 1 {
                    *fresh = Some(*c);
                }
            });
            if taken.is_err() {
                *errors += 1;
            }
            if self.fresh[i].is_none() {
                missing += 1;
            }
        }
        missing
    }

    /// Whether robot `i`'s answer is missing although its previous one was on time (only
    /// then can a stall be its cause: the timing contract waits for it).
    #[inline]
    fn excusable(&self, i: usize) -> bool {
        self.fresh[i].is_none() && self.was_on_time[i]
    }

    /// Tick `k`'s work once its commands are taken: sample `y_k`, the taken commands through
    /// the watchdog (a missing one counts late), the telemetry's fields (if anyone reads it),
    /// integrate `[t_k, t_{k+1})` (unless stopping), publish `y_k` and wake the controllers,
    /// then the telemetry. Failed publishes are counted in `errors`.
    #[inline]
    pub fn sample_integrate_publish<T: PlantTransport, C: Clock>(
        &mut self,
        transport: &mut T,
        clock: &C,
        k: u64,
        input: &TickInput,
        phases: &mut TickPhases,
        errors: &mut u64,
    ) -> Published {
        let model_from = clock.now_ns();
        let n = self.samples.len();
        let faults_before = self.hardware_faults;
        // 1. sample y_k (the robots' own poses, velocities and forces at t_k).
        self.read_samples(k);
        // 3. the commands answering sample k − 1 (taken before, none is due before tick 1);
        //    through the watchdog: a missing one is held, an invalid one rejected, a robot
        //    lost for too long put in safe mode.
        if k > 0 {
            self.gate_commands(k);
        }
        for i in 0..n {
            self.samples[i].applied_answers = self.applied_answers[i];
            self.samples[i].law_state = self.law_state[i];
        }
        let telemetry = transport.wants_telemetry();
        if telemetry {
            self.fill_telemetry(k, input);
        }
        // 4. integrate [t_k, t_{k+1}) with the taken commands held — before publishing, so
        //    that once the samples are out the plant only sends the telemetry and sleeps:
        //    the controllers (on its core, at lower priority) then run at once. The samples
        //    are y_k either way; integrating first changes no number.
        // A failed read is not written on; a failed read or write makes this tick the last
        // (flagged stop; the run ends with an emergency stop, [`PlantRun::finish`]).
        let mut flags = input.flags;
        if self.hardware_faults > faults_before {
            flags |= RobotSample::FLAG_STOP;
        }
        if flags & RobotSample::FLAG_STOP == 0 {
            match self.hardware.write(k, &self.applied, &self.safe) {
                Ok(()) => self.next_tick = k + 1,
                Err(fault) => {
                    self.fail(HardwareFailure::Write { tick: k, fault });
                    flags |= RobotSample::FLAG_STOP;
                }
            }
        }
        // 2. publish y_k and wake the controllers, each sample stamped as it goes out.
        for s in self.samples.iter_mut() {
            s.flags |= flags;
            s.epoch_ns = input.epoch_ns;
        }
        let before_publish = clock.now_ns();
        let (first, calls) = self.publish_samples(transport, clock, errors, phases);
        let woken = clock.now_ns();
        phases.model_ns += before_publish - model_from;
        // The telemetry last (observers only), stamped with the first sample's publish.
        if telemetry {
            self.telemetry.published_ns = first;
            self.telemetry.flags = flags | (self.telemetry.flags & PlantTelemetry::FLAG_NO_GROUND_TRUTH);
            if transport.telemetry(&self.telemetry).is_err() {
                *errors += 1;
            }
            phases.telemetry_ns += clock.now_ns() - woken;
        }
        Published { first_ns: first, woken_ns: woken, wake_calls: calls }
    }

    /// Step 1 of docs/DESIGN.md, "The tick": every robot's sample `y_k` from the hardware's
    /// readings, with the integrating channel over the readings of every earlier sample; the
    /// load at `t_k` kept if the hardware knows it.
    #[inline]
    fn read_samples(&mut self, k: u64) {
        let read = self.hardware.read(k, &mut self.readings);
        if let Some(truth) = self.hardware.ground_truth() {
            self.sampled = *truth.load;
        }
        // A failed read, or a reading outside the hardware's limits (a NaN too): a fault (the
        // run stops).
        let admitted = self.fill_samples::<true>(k);
        if let Err(fault) = read {
            self.fail(HardwareFailure::Read { tick: k, fault });
        } else if !admitted {
            self.fail(self.reading_failure(k));
        }
    }

    /// The samples of tick `k` from the readings, with the integrating channel so far; with
    /// `ACCUMULATE`, each reading then added to the channel (one pass over the robots). Returns
    /// whether every reading is within the hardware's [`ReadingLimits`] (a NaN never is).
    #[inline]
    fn fill_samples<const ACCUMULATE: bool>(&mut self, k: u64) -> bool {
        let t = k as f64 * self.period_s;
        let mut admitted = true;
        let parts = self.samples.iter_mut().zip(&self.readings).zip(self.integral.iter_mut());
        for (i, ((o, r), (contact, world))) in parts.enumerate() {
            o.tick = k;
            o.t_s = t;
            o.position = r.position;
            o.velocity = r.velocity;
            o.force_n = r.force_n;
            o.robot = i as u32 + 1;
            o.flags = 0;
            o.force_integral_ns = (*contact).into();
            o.force_integral_world_ns = (*world).into();
            admitted &= self.limits.admit(r);
            if ACCUMULATE {
                let f = Vector3::from(r.force_n);
                *contact += cotransport_kinematics::to_contact(r.position[0], &f) * self.period_s;
                *world += f * self.period_s;
            }
        }
        admitted
    }

    /// The telemetry of tick `k`: the state at `t_k`, `f(t_k⁻)`, and what acts during
    /// `[t_k, t_{k+1})`.
    #[inline]
    fn fill_telemetry(&mut self, k: u64, input: &TickInput) {
        let truth = self.hardware.ground_truth();
        let t = &mut self.telemetry;
        t.tick = k;
        t.t_s = k as f64 * self.period_s;
        if truth.is_some() {
            t.flags = input.flags;
            t.pose = self.sampled.pose.into();
            t.velocity = self.sampled.velocity.into();
        } else {
            // Unknown, said so (the summary's load figures are then null).
            t.flags = input.flags | PlantTelemetry::FLAG_NO_GROUND_TRUTH;
            t.pose = [f64::NAN; 3];
            t.velocity = [f64::NAN; 3];
        }
        t.deadline_ns = input.deadline_ns;
        t.wake_latency_ns = input.wake_latency_ns;
        t.commands_taken_ns = input.commands_taken_ns;
        t.previous_compute_ns = input.previous_compute_ns;
        t.overruns = input.overruns;
        t.slip_ns = input.slip_ns;
        t.stall_delay_ns = input.stall_delay_ns;
        t.allocations = input.allocations;
        for i in 0..self.samples.len() {
            t.applied_n[i] = self.applied[i].into();
            t.true_force_n[i] = truth.map_or([f64::NAN; 3], |g| g.true_forces_n[i].into());
            t.late[i] = self.late[i];
            t.applied_answers[i] = self.applied_answers[i];
            t.rejected[i] = self.safety.rejected(i);
            t.safe[i] = u8::from(self.safety.is_safe(i));
        }
    }

    /// Publishes every robot's sample and wakes its controller, the robots whose controllers
    /// wait on another core than the plant's first (they run while the plant publishes for its
    /// own core), each sample stamped as it goes out. Returns the first stamp and the wake-up
    /// system calls made; counts failed publishes in `errors`.
    #[inline]
    fn publish_samples<T: PlantTransport, C: Clock>(
        &mut self,
        transport: &mut T,
        clock: &C,
        errors: &mut u64,
        phases: &mut TickPhases,
    ) -> (u64, u32) {
        let mut first = 0;
        let mut calls = 0;
        let mut published_from = clock.now_ns();
        for plant_core in [false, true] {
            for i in 0..self.samples.len() {
                if transport.on_plant_core(i) != plant_core {
                    continue;
                }
                let s = &mut self.samples[i];
                s.published_ns = clock.now_ns();
                if first == 0 {
                    first = s.published_ns;
                }
                if transport.publish(i, s).is_err() {
                    *errors += 1;
                }
            }
            let before = clock.now_ns();
            calls += transport.wake(plant_core);
            let after = clock.now_ns();
            if plant_core {
                phases.wake_own_ns += after - before;
            } else {
                phases.wake_other_ns += after - before;
            }
            phases.publish_ns += before - published_from;
            published_from = after;
        }
        (first, calls)
    }

    /// Step 3 of docs/DESIGN.md, "The tick", for tick `k`: every robot's taken command
    /// through the watchdog; a missing one counts late (its controller had its period).
    #[inline]
    fn gate_commands(&mut self, k: u64) {
        for i in 0..self.samples.len() {
            let fresh = self.fresh[i];
            self.was_on_time[i] = fresh.is_some();
            let sample = &self.samples[i];
            match self.safety.gate(i, fresh.as_ref(), sample, &mut self.applied[i]) {
                Gate::Applied => {
                    self.applied_answers[i] = k - 1;
                    self.law_state[i] = fresh.map_or([0.0; LAW_STATE_LEN], |c| c.law_state);
                }
                Gate::Rejected => {}
                Gate::Held | Gate::Safe => {
                    if fresh.is_none() {
                        self.late[i] += 1;
                    }
                }
            }
            self.safe[i] = self.safety.is_safe(i);
            if self.safe[i] {
                self.samples[i].flags |= RobotSample::FLAG_SAFE_MODE;
            }
        }
    }
}

/// The plant loop over a transport, being set up: [`PlantTick`]'s work on the timing
/// contract's grid. Its lifecycle is in its types (docs/DESIGN.md, "The lifecycle"): a
/// `PlantLoop` is set up and connected; [`PlantLoop::warm_up_from`] warms it up into a
/// [`WarmPlant`], the only one that can [`WarmPlant::run`] in real time; every tick is then a
/// [`PlantRun::poll`], driven by the real clock ([`WarmPlant::run`]) or by the simulator's
/// stepped clock ([`PlantLoop::start_unwarmed`]). The same code decides both: the stall and slip
/// rules, the wait for a missing answer, the flags, the report.
pub struct PlantLoop<'a, T: PlantTransport, H: Hardware = Plant> {
    work: PlantTick<H>,
    transport: T,
    config: PlantLoopConfig,
    stalls: Option<StallView>,
    status: Option<Box<dyn PlantStatusBoard>>,
    stop: &'a AtomicBool,
}

impl<'a, T: PlantTransport, H: Hardware> PlantLoop<'a, T, H> {
    /// A loop for `hardware` over `transport`; it stops at the next tick once `stop` is set.
    pub fn new(hardware: H, transport: T, safety: SafetyGate, config: PlantLoopConfig, stop: &'a AtomicBool) -> Self {
        let n = hardware.robots();
        assert!(n <= MAX_RT_ROBOTS, "at most {MAX_RT_ROBOTS} robots in a real-time domain");
        Self::for_simulation(hardware, transport, safety, config, stop)
    }

    /// [`PlantLoop::new`] without the real-time domain's robot limit: the simulator's, whose
    /// in-process transport has none.
    pub fn for_simulation(
        hardware: H,
        transport: T,
        safety: SafetyGate,
        config: PlantLoopConfig,
        stop: &'a AtomicBool,
    ) -> Self {
        let mut config = config;
        // Physical time does not pause: the grid never slips, a late tick runs late and counts
        // as an overrun ([`OverrunPolicy::CatchUp`]; docs/RUNTIME.md, "Your own hardware").
        if hardware.time_base() == TimeBase::Physical {
            config.overrun = OverrunPolicy::CatchUp;
        }
        let work = PlantTick::new(hardware, config.period_s, safety);
        Self { work, transport, config, stalls: None, status: None, stop }
    }

    /// Reads the stall watch's stamps when a command is missing (without it, only the
    /// plant's own late wake-ups and publishes are seen).
    pub fn with_stall_view(mut self, view: StallView) -> Self {
        self.stalls = Some(view);
        self
    }

    /// Writes its tick and slip into the domain's status page (or any other board).
    pub fn with_status(mut self, status: impl PlantStatusBoard + 'static) -> Self {
        self.status = Some(Box::new(status));
        self
    }

    /// The transport (to inspect connections during setup).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// What a tick that cannot start on time does (the configuration's, or catch-up for
    /// hardware whose time is physical).
    pub fn overrun(&self) -> OverrunPolicy {
        self.config.overrun
    }

    /// Makes the hardware ready ([`Hardware::start`]), before the warm-up.
    pub fn start_hardware(&mut self) -> Result<(), cotransport_hardware::HardwareFault> {
        self.work.hardware.start()
    }

    /// Publishes sample 0 before the start (the state every controller sees while the plant
    /// waits for them), without waking anyone. It is flagged as warm-up: the run's own
    /// sample 0 comes at tick 0. Read by [`Hardware::read_before_start`], which changes
    /// nothing the run's readings will be (the built-in plant reads a copy, so that the sensor's
    /// noise stream is drawn for the run's samples only, as in the simulator).
    /// A failed read, or one outside the hardware's limits, is the hardware's fault: nothing
    /// is published, the caller does not start.
    pub fn publish_initial(&mut self) -> Result<(), HardwareFailure> {
        let w = &mut self.work;
        w.hardware.read_before_start(&mut w.readings).map_err(|fault| HardwareFailure::Read { tick: 0, fault })?;
        if !w.fill_samples::<false>(0) {
            return Err(w.reading_failure(0));
        }
        for i in 0..w.samples.len() {
            let mut s = w.samples[i];
            s.flags = RobotSample::FLAG_WARMUP;
            let _ = self.transport.publish(i, &s);
        }
        Ok(())
    }

    /// A start for [`PlantLoop::warm_up_from`]: a whole millisecond a little ahead. The run's
    /// epoch is then `start + rounds · period`, known before the warm-up begins.
    pub fn warm_up_start() -> u64 {
        (monotonic_ns() / 1_000_000 + 2) * 1_000_000
    }

    /// Warm-up before tick 0, from `start` [ns, CLOCK_MONOTONIC]: `rounds` times, one period
    /// apart, publishes sample 0 flagged [`RobotSample::FLAG_WARMUP`], wakes every controller
    /// and drains their answers, so that every connection, shared-memory mapping and code path
    /// has been used (and every page faulted in) before the first real tick. Nothing of the
    /// plant's state changes.
    ///
    /// The rounds run on the grid that the ticks continue: the run's epoch (the deadline of
    /// tick 0) is one period after the last round, so there is no idle gap before the first tick.
    pub fn warm_up_from(mut self, start: u64, rounds: u32) -> WarmPlant<'a, T, H> {
        let period = self.config.period_ns;
        let w = &mut self.work;
        for r in 0..rounds {
            sleep_until_ns(start + r as u64 * period);
            let now = monotonic_ns();
            for i in 0..w.samples.len() {
                let _ = self.transport.take(i);
            }
            let kept: Vec<u32> = w.samples.iter().map(|s| s.flags).collect();
            for s in w.samples.iter_mut() {
                s.flags = RobotSample::FLAG_WARMUP;
            }
            w.publish_samples(&mut self.transport, &Monotonic, &mut 0, &mut TickPhases::default());
            for (s, f) in w.samples.iter_mut().zip(kept) {
                s.flags = f;
            }
            let mut t = *w.telemetry;
            t.published_ns = now;
            t.flags = RobotSample::FLAG_WARMUP;
            let _ = self.transport.telemetry(&t);
            // The hardware's write path too, without effect.
            w.hardware.rehearse(&w.applied);
        }
        for i in 0..w.samples.len() {
            let _ = self.transport.take(i);
        }
        WarmPlant { lp: self, epoch_ns: start + rounds as u64 * period }
    }

    /// The ticks from `epoch_ns` without a warm-up: the simulator's, whose in-process
    /// transport has no connection to use nor page to fault in, driven by its stepped clock.
    pub fn start_unwarmed(self, epoch_ns: u64) -> PlantRun<'a, T, H> {
        PlantRun::new(self, epoch_ns)
    }
}

/// A plant loop set up, connected and warmed up ([`PlantLoop::warm_up_from`]): what can run.
pub struct WarmPlant<'a, T: PlantTransport, H: Hardware = Plant> {
    lp: PlantLoop<'a, T, H>,
    epoch_ns: u64,
}

impl<'a, T: PlantTransport, H: Hardware> WarmPlant<'a, T, H> {
    /// The run's epoch: tick 0's deadline [ns, CLOCK_MONOTONIC].
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// Runs the ticks in real time on the grid `epoch + k · period + slip`, the slip growing by
    /// whole periods as the timing contract needs (module docs): [`PlantRun::poll`] on
    /// `CLOCK_MONOTONIC`, with an absolute sleep between polls.
    pub fn run(self) -> PlantReport {
        let mut run = PlantRun::new(self.lp, self.epoch_ns);
        let mut until = run.first_deadline_ns();
        while run.lp.config.ticks > 0 {
            sleep_until_ns(until);
            match run.poll(&Monotonic) {
                PlantPoll::Published { next_ns: Some(t), .. } | PlantPoll::Waiting { until_ns: t } => until = t,
                PlantPoll::Published { next_ns: None, .. } => break,
            }
        }
        run.finish()
    }
}

/// What a [`PlantRun::poll`] did, and when its driver is to poll again (sleep until then).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantPoll {
    /// Tick `tick` was worked and its samples published; the next tick's deadline is
    /// `next_ns` (`None`: it was the run's last tick, or a stop was seen: [`PlantRun::finish`]).
    Published {
        /// The tick published.
        tick: u64,
        /// The next tick's deadline [ns], after any slip the contract needs.
        next_ns: Option<u64>,
    },
    /// Tick `k`'s answer is missing from a controller that could not run (a stall): the tick
    /// waits, with the grid slipped, until `until_ns`, and takes again then.
    Waiting {
        /// When to take again [ns].
        until_ns: u64,
    },
}

/// Where a tick's start stands between two polls.
#[derive(Clone, Copy, Debug)]
enum Phase {
    /// Sleeping to tick `k`'s deadline.
    ToDeadline {
        /// Its deadline before the contract slipped it for a late publish [ns].
        scheduled_ns: u64,
        /// The slip for a late publish, and whose.
        own_slip_ns: u64,
        cause: StallCause,
    },
    /// Woken for tick `k`, waiting with the grid slipped for a controller that could not run.
    ForMissing(Woken),
    /// The run is over.
    Done,
}

/// Tick `k`'s wake-up, kept while it waits for a missing answer.
#[derive(Clone, Copy, Debug)]
struct Woken {
    scheduled_ns: u64,
    own_slip_ns: u64,
    cause: StallCause,
    deadline_ns: u64,
    woke_ns: u64,
    woke_late: bool,
    stopping: bool,
}

/// A plant loop running its ticks: one [`PlantRun::poll`] per wake-up of its driver, which
/// sleeps between them to the time the poll returns. No method but [`PlantRun::finish`]
/// allocates.
pub struct PlantRun<'a, T: PlantTransport, H: Hardware = Plant> {
    lp: PlantLoop<'a, T, H>,
    report: PlantReport,
    grid: Grid,
    epoch_ns: u64,
    k: u64,
    phase: Phase,
    previous: Previous,
    previous_compute_ns: u64,
    alloc_base: u64,
}

impl<'a, T: PlantTransport, H: Hardware> PlantRun<'a, T, H> {
    fn new(lp: PlantLoop<'a, T, H>, epoch_ns: u64) -> Self {
        let (n, period) = (lp.work.samples.len(), lp.config.period_ns);
        let mut report = PlantReport { late: vec![0; n], ..Default::default() };
        report.stalls.reserve_exact(MAX_STALL_ENTRIES);
        if let Some(st) = &lp.status {
            st.set_epoch(epoch_ns);
        }
        let done = lp.config.ticks == 0;
        Self {
            report,
            grid: Grid::new(epoch_ns, period),
            epoch_ns,
            k: 0,
            phase: if done {
                Phase::Done
            } else {
                Phase::ToDeadline { scheduled_ns: epoch_ns, own_slip_ns: 0, cause: StallCause::Own }
            },
            previous: Previous { woke_ns: epoch_ns, published_ns: epoch_ns.saturating_sub(period), late: false },
            previous_compute_ns: 0,
            alloc_base: allocations(),
            lp,
        }
    }

    /// When to poll first: tick 0's deadline [ns].
    pub fn first_deadline_ns(&self) -> u64 {
        self.grid.deadline(0)
    }

    /// The tick's work (the plant, its samples, the watchdog).
    pub fn work(&self) -> &PlantTick<H> {
        &self.lp.work
    }

    /// The transport.
    pub fn transport(&self) -> &T {
        &self.lp.transport
    }

    /// The transport (the simulator drives the controllers' ends of it between polls).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.lp.transport
    }

    /// One wake-up of the loop at `clock`'s now: the start of the tick under the timing
    /// contract (module docs) — its commands taken, and with [`OverrunPolicy::Delay`] the grid
    /// slipped while a controller has not had its period — then, once the tick may go, its
    /// work ([`PlantTick::sample_integrate_publish`]). Polled after the run is over, it
    /// returns the last tick again.
    #[inline]
    pub fn poll<C: Clock>(&mut self, clock: &C) -> PlantPoll {
        let woken = match self.phase {
            Phase::Done => return PlantPoll::Published { tick: self.report.ticks.saturating_sub(1), next_ns: None },
            Phase::ToDeadline { scheduled_ns, own_slip_ns, cause } => {
                let stopping = self.lp.stop.load(Ordering::Relaxed);
                let deadline_ns = self.grid.deadline(self.k);
                let woke_ns = clock.now_ns();
                let woke_late = woke_ns.saturating_sub(deadline_ns) > self.lp.config.stall_threshold_ns;
                let cause = if woke_late { StallCause::Machine } else { cause };
                self.lp.work.clear_taken();
                Woken { scheduled_ns, own_slip_ns, cause, deadline_ns, woke_ns, woke_late, stopping }
            }
            Phase::ForMissing(w) => w,
        };
        let missing = if self.k > 0 {
            self.lp.work.take(&mut self.lp.transport, self.k, &mut self.report.port_errors)
        } else {
            0
        };
        let taken_ns = clock.now_ns();
        let mut woken = woken;
        if missing > 0 && self.lp.config.overrun == OverrunPolicy::Delay && self.k > 0 {
            if let Some(until_ns) = self.wait_for_missing(&woken, taken_ns) {
                woken.cause = StallCause::Machine;
                self.grid.slip_to(self.k, until_ns);
                self.phase = Phase::ForMissing(woken);
                return PlantPoll::Waiting { until_ns: self.grid.deadline(self.k) };
            }
        }
        self.work_tick(clock, &woken, taken_ns)
    }

    /// Until when a missing robot's controller could not run, if the tick is to wait for it:
    /// after the plant's own late wake-up (its core was stalled or the process stopped), and
    /// after any stall of the robot's core seen since the sample went out; never past the
    /// longest wait. Only a robot whose previous answer was on time is waited for.
    #[inline]
    fn wait_for_missing(&self, woken: &Woken, now_ns: u64) -> Option<u64> {
        let w = &self.lp.work;
        let n = w.fresh.len();
        if !(0..n).any(|i| w.excusable(i)) || now_ns >= woken.woke_ns + self.lp.config.max_stall_wait_ns {
            return None;
        }
        let period = self.lp.config.period_ns;
        let mut until = if woken.woke_late { woken.woke_ns + period } else { 0 };
        if let Some(v) = &self.lp.stalls {
            for i in (0..n).filter(|&i| w.excusable(i)) {
                let slot = self.lp.config.controller_slots.get(i).copied().flatten().or(self.lp.config.plant_slot);
                if let Some(t) = slot.and_then(|slot| v.unavailable_after(slot, self.previous.published_ns, now_ns)) {
                    until = until.max(t + period);
                }
            }
        }
        (until > now_ns).then_some(until)
    }

    /// Tick `k`'s work once it may go: the stall entry, the flags and timing figures, the
    /// samples published; then the next tick's deadline, slipped to half a period after this
    /// publish if it came late.
    #[inline]
    fn work_tick<C: Clock>(&mut self, clock: &C, woken: &Woken, taken_ns: u64) -> PlantPoll {
        let k = self.k;
        let config = &self.lp.config;
        let delay_ns = self.grid.deadline(k) - woken.scheduled_ns;
        let late_ns = woken.woke_ns.saturating_sub(woken.deadline_ns);
        if woken.cause == StallCause::Own {
            self.report.slip_own_ns += woken.own_slip_ns;
        }
        if woken.woke_late || delay_ns > 0 {
            let entry = PlantStall { tick: k, late_ns, delay_ns, cause: woken.cause };
            if self.report.stalls.len() < MAX_STALL_ENTRIES {
                self.report.stalls.push(entry);
            } else {
                self.report.stalls_dropped += 1;
            }
        }
        self.report.phases.take_ns += clock.now_ns().saturating_sub(woken.woke_ns);
        if woken.woke_ns > self.grid.deadline(k + 1) {
            self.report.overruns += 1;
        }
        let last = k + 1 == config.ticks;
        let flags = if woken.stopping {
            RobotSample::FLAG_STOP
        } else if last {
            RobotSample::FLAG_LAST
        } else {
            0
        };
        let input = TickInput {
            epoch_ns: self.epoch_ns,
            flags,
            deadline_ns: woken.deadline_ns,
            wake_latency_ns: woken.woke_ns as i64 - woken.deadline_ns as i64,
            commands_taken_ns: taken_ns,
            previous_compute_ns: self.previous_compute_ns,
            overruns: self.report.overruns,
            slip_ns: self.grid.slip_ns,
            stall_delay_ns: delay_ns,
            allocations: if k > config.warmup_ticks { allocations() - self.alloc_base } else { 0 },
        };
        let out = self.lp.work.sample_integrate_publish(
            &mut self.lp.transport,
            clock,
            k,
            &input,
            &mut self.report.phases,
            &mut self.report.port_errors,
        );
        self.report.wake_calls += u64::from(out.wake_calls);
        self.report.ticks = k + 1;
        if let Some(st) = &self.lp.status {
            st.publish(k + 1, self.grid.slip_ns);
        }
        let done = clock.now_ns();
        self.report.wall_ns = done.saturating_sub(self.epoch_ns);
        // The controllers' period counts from when they were woken (the wake-ups are the
        // publish's end): a stall between the samples' stamps and the wake-ups is a late
        // publish too.
        self.previous =
            Previous { woke_ns: woken.woke_ns, published_ns: out.woken_ns, late: woken.cause == StallCause::Machine };
        // A hardware fault ends the run at its tick (flagged stop in its samples).
        if woken.stopping || last || self.lp.work.hardware_faults > 0 {
            self.report.stopped = woken.stopping;
            self.phase = Phase::Done;
            return PlantPoll::Published { tick: k, next_ns: None };
        }
        self.previous_compute_ns = done.saturating_sub(woken.woke_ns);
        if k == config.warmup_ticks {
            cotransport_core::alloc::arm();
            self.alloc_base = allocations();
        }
        self.k = k + 1;
        self.phase = self.next_deadline();
        PlantPoll::Published { tick: k, next_ns: Some(self.grid.deadline(self.k)) }
    }

    /// The next tick's sleep: with [`OverrunPolicy::Delay`], a late publish leaves the
    /// controllers less than their period, so the tick moves to at least half a period after
    /// it (the plant's own overrun, or a stall during its tick: then the machine's).
    #[inline]
    fn next_deadline(&mut self) -> Phase {
        let (k, period) = (self.k, self.lp.config.period_ns);
        let scheduled_ns = self.grid.deadline(k);
        let mut cause = StallCause::Own;
        if self.lp.config.overrun == OverrunPolicy::Delay {
            let earliest = self.previous.published_ns + period / 2;
            if self.grid.slip_to(k, earliest)
                && (self.previous.late
                    || self.plant_core_stalled_after(self.previous.woke_ns, self.previous.published_ns).is_some())
            {
                cause = StallCause::Machine;
            }
        }
        Phase::ToDeadline { scheduled_ns, own_slip_ns: self.grid.deadline(k) - scheduled_ns, cause }
    }

    /// When the plant's own core was last unavailable after `since_ns` (stall watch).
    fn plant_core_stalled_after(&self, since_ns: u64, now_ns: u64) -> Option<u64> {
        let (v, slot) = (self.lp.stalls.as_ref()?, self.lp.config.plant_slot?);
        v.unavailable_after(slot, since_ns, now_ns)
    }

    /// The end of the run: the hardware stopped ([`Hardware::stop`], or
    /// [`Hardware::emergency_stop`] after a fault) and the run's report (allocates: the
    /// per-robot figures).
    pub fn finish(mut self) -> PlantReport {
        let hardware = &mut self.lp.work.hardware;
        if self.lp.work.hardware_faults > 0 {
            hardware.emergency_stop();
        } else {
            hardware.stop();
        }
        self.report()
    }

    /// The report of the ticks so far (allocates: a copy, after the allocations are read).
    pub fn report(&self) -> PlantReport {
        let allocations_after_warmup = allocations() - self.alloc_base;
        let mut report = self.report.clone();
        let (w, n) = (&self.lp.work, self.lp.work.samples.len());
        report.slip_ns = self.grid.slip_ns;
        report.allocations_after_warmup = allocations_after_warmup;
        report.counted_ticks = report.ticks.saturating_sub(self.lp.config.warmup_ticks.saturating_add(1));
        report.late = w.late.clone();
        report.hardware_faults = w.hardware_faults;
        report.hardware_failure = w.first_failure.map(|f| f.to_string());
        report.physical_time = w.hardware.time_base() == TimeBase::Physical;
        report.rejected = (0..n).map(|i| w.safety.rejected(i)).collect();
        report.safe_entries = (0..n).map(|i| w.safety.entries(i)).collect();
        report
    }
}

/// What the previous tick left for the contract.
#[derive(Clone, Copy, Debug)]
struct Previous {
    woke_ns: u64,
    /// When the samples were out and their controllers woken.
    published_ns: u64,
    /// The machine delayed it.
    late: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{LoadParams, PlantModel, RobotBody};
    use crate::safety::SafetyConfig;
    use crate::sensor::ForceSensor;
    use cotransport_core::clock::MockClock;
    use cotransport_core::inproc::InProcess;
    use cotransport_hardware::HardwareFault;
    use cotransport_kinematics::{ring, ContactModel};

    /// The built-in model declared a drive: its time does not pause.
    struct Drive(Plant);

    impl Hardware for Drive {
        fn time_base(&self) -> TimeBase {
            TimeBase::Physical
        }
        fn robots(&self) -> usize {
            self.0.robots()
        }
        fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
            self.0.read(k, out)
        }
        fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault> {
            self.0.write(k, forces_n, safe)
        }
    }

    fn plant() -> (Plant, SafetyGate) {
        let load = LoadParams { mass_kg: 1.0, inertia_kg_m2: 0.005, damping_rot_nms: 2.5, damping_lin_nspm: 0.5 };
        let bodies: Vec<RobotBody> = ring(3, 0.1, 0.3)
            .into_iter()
            .map(|attach_m| RobotBody { attach_m, mass_kg: 1.5, inertia_kg_m2: 0.005 })
            .collect();
        let model = PlantModel::new(ContactModel::Point, load, bodies.clone()).unwrap();
        let plant = Plant::new(model, LoadState::default(), 1e-3, 1, ForceSensor::ideal(3)).unwrap();
        (plant, SafetyGate::new(SafetyConfig::default(), ContactModel::Point.mask(), &bodies, 1e-3))
    }

    /// Ten ticks of `hardware` on the stepped clock, the plant woken 2.5 periods late at tick 3.
    fn ten_ticks_one_late<H: Hardware>(hardware: H, gate: SafetyGate) -> PlantReport {
        let stop = AtomicBool::new(false);
        let config = PlantLoopConfig::new(10, 1e-3, u64::MAX);
        let mut run = PlantLoop::for_simulation(hardware, InProcess::new(3, 1), gate, config, &stop).start_unwarmed(0);
        let clock = MockClock::new(0);
        let (mut at, mut late) = (run.first_deadline_ns(), false);
        loop {
            let mut now = at.max(clock.now_ns());
            if !late && now >= 3_000_000 {
                (now, late) = (now + 2_500_000, true);
            }
            clock.set(now);
            match run.poll(&clock) {
                PlantPoll::Waiting { until_ns } | PlantPoll::Published { next_ns: Some(until_ns), .. } => at = until_ns,
                PlantPoll::Published { next_ns: None, .. } => break,
            }
        }
        run.finish()
    }

    /// A simulation's grid slips after a late tick (its time waits); a drive's never does: the
    /// late tick and those it pushed run late, counted as overruns (docs/RUNTIME.md, "Your own
    /// hardware").
    #[test]
    fn physical_time_never_slips_the_grid_and_counts_the_overruns() {
        let (p, gate) = plant();
        let simulated = ten_ticks_one_late(p.clone(), gate.clone());
        assert!(simulated.slip_ns > 0, "{simulated:?}");
        let physical = ten_ticks_one_late(Drive(p), gate);
        assert_eq!(physical.ticks, 10);
        assert_eq!(physical.slip_ns, 0, "{physical:?}");
        assert!(physical.overruns >= 2, "{physical:?}");
    }
}
