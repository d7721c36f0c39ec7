//! The plant process's hard loop (DESIGN §3, §4): on one absolute grid of deadlines, each tick
//! takes the commands that answer the previous sample, samples, integrates one period, then
//! publishes the samples, wakes every controller and publishes the telemetry. Setup ([`PlantLoop::new`],
//! [`PlantLoop::publish_initial`]) allocates; [`PlantLoop::run`] does not, takes no lock, logs
//! nothing, and makes no system call but the deadline sleep, the notifications and the clock
//! reads.
//!
//! Order within a tick: the commands are taken *before* sample `k` is published. A command
//! answering `k − 1` must have arrived before tick `k`'s deadline either way, so this is the
//! order of DESIGN §3 for every on-time command; it also keeps a fast controller's answer to
//! sample `k` from displacing the answer to `k − 1` in the one-sample buffer. The step is
//! integrated before the samples go out (they are `y_k`, taken before it): publishing is the
//! tick's last real work, so a controller sharing the plant's core answers without waiting
//! for the integrator.

use std::sync::atomic::{AtomicBool, Ordering};

use cotransport_kinematics::Planar;
use cotransport_runtime::alloc::thread_allocations as allocations;
use cotransport_runtime::ipc::PlantTransport;
use cotransport_runtime::{monotonic_ns, PlantTelemetry, RobotSample, Ticker, MAX_RT_ROBOTS};
use nalgebra::Vector3;

use crate::dynamics::Plant;
use crate::safety::{Gate, SafetyGate};

/// How the loop runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlantLoopConfig {
    /// Ticks to run.
    pub ticks: u64,
    /// Period [ns].
    pub period_ns: u64,
    /// Ticks after which the allocation counter's baseline is taken.
    pub warmup_ticks: u64,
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
    /// Failed publishes, notifications or receives.
    pub port_errors: u64,
}

/// The plant loop over a transport.
pub struct PlantLoop<'a, T: PlantTransport> {
    plant: Plant,
    transport: T,
    samples: Vec<RobotSample>,
    applied: Vec<Planar>,
    applied_answers: Vec<u64>,
    late: Vec<u32>,
    law_state: Vec<[f64; 4]>,
    safety: SafetyGate,
    telemetry: Box<PlantTelemetry>,
    config: PlantLoopConfig,
    stop: &'a AtomicBool,
}

impl<'a, T: PlantTransport> PlantLoop<'a, T> {
    /// A loop for `plant` over `transport`; it stops at the next tick once `stop` is set.
    pub fn new(plant: Plant, transport: T, safety: SafetyGate, config: PlantLoopConfig, stop: &'a AtomicBool) -> Self {
        let n = plant.model().robots().len();
        assert!(n <= MAX_RT_ROBOTS, "at most {MAX_RT_ROBOTS} robots in a real-time domain");
        let mut telemetry = Box::<PlantTelemetry>::default();
        telemetry.robots = n as u32;
        Self {
            plant,
            transport,
            samples: vec![RobotSample::default(); n],
            applied: vec![Vector3::zeros(); n],
            applied_answers: vec![u64::MAX; n],
            late: vec![0; n],
            law_state: vec![[0.0; 4]; n],
            safety,
            telemetry,
            config,
            stop,
        }
    }

    /// The transport (to inspect connections during setup).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// Publishes sample 0 before the start (the state every controller sees while the plant
    /// waits for them), without waking anyone. It is flagged as warm-up: the run's own
    /// sample 0 comes at tick 0.
    pub fn publish_initial(&mut self) {
        self.plant.sample_into(&mut self.samples);
        for i in 0..self.samples.len() {
            let mut s = self.samples[i];
            s.flags = RobotSample::FLAG_WARMUP;
            let _ = self.transport.publish(i, &s);
        }
    }

    /// Warm-up before tick 0: `rounds` times, one period apart, publishes sample 0 flagged
    /// [`RobotSample::FLAG_WARMUP`], wakes every controller and drains their answers, so that
    /// every connection, shared-memory mapping and code path has been used (and every page
    /// faulted in) before the first real tick. Nothing of the plant's state changes.
    ///
    /// The rounds run on the grid that the ticks continue: returns the epoch (the deadline of
    /// tick 0, one period after the last round), so there is no idle gap before the first tick.
    pub fn warm_up(&mut self, rounds: u32) -> u64 {
        self.warm_up_from(Self::warm_up_start(), rounds)
    }

    /// A start for [`PlantLoop::warm_up_from`]: a whole millisecond a little ahead. The run's
    /// epoch is then `start + rounds · period`, known before the warm-up begins.
    pub fn warm_up_start() -> u64 {
        (monotonic_ns() / 1_000_000 + 2) * 1_000_000
    }

    /// [`PlantLoop::warm_up`] from a given start; returns the epoch.
    pub fn warm_up_from(&mut self, start: u64, rounds: u32) -> u64 {
        let period = self.config.period_ns;
        for r in 0..rounds {
            cotransport_runtime::clock::sleep_until_ns(start + r as u64 * period);
            let now = monotonic_ns();
            for i in 0..self.samples.len() {
                let _ = self.transport.take(i);
                let mut s = self.samples[i];
                s.flags = RobotSample::FLAG_WARMUP;
                s.published_ns = now;
                let _ = self.transport.publish(i, &s);
                let _ = self.transport.notify(i);
            }
            let mut t = *self.telemetry;
            t.flags = RobotSample::FLAG_WARMUP;
            let _ = self.transport.telemetry(&t);
            // The integrator's code path too, on a copy.
            let mut scratch = self.plant.clone();
            scratch.step(&self.applied);
        }
        for i in 0..self.samples.len() {
            let _ = self.transport.take(i);
        }
        start + rounds as u64 * period
    }

    /// Runs the ticks on the grid `epoch_ns + k · period`.
    pub fn run(mut self, epoch_ns: u64) -> PlantReport {
        let ticker = Ticker { epoch_ns, period_ns: self.config.period_ns };
        let n = self.samples.len();
        let mut report = PlantReport { late: vec![0; n], ..Default::default() };
        let mut previous_compute = 0u64;
        let mut alloc_base = allocations();
        let last = self.config.ticks.saturating_sub(1);
        for k in 0..self.config.ticks {
            let stopping = self.stop.load(Ordering::Relaxed);
            let (woke, latency) = ticker.wait(k);
            if woke > ticker.deadline(k + 1) {
                report.overruns += 1;
            }
            // 1. sample y_k (the robots' own poses, velocities and forces at t_k).
            self.plant.sample_into(&mut self.samples);
            // 3. take the commands answering sample k − 1 (none is due before tick 1), through
            //    the watchdog: a missing one is held, an invalid one rejected, a robot lost for
            //    too long put in safe mode.
            let taken = monotonic_ns();
            for i in 0..n {
                let fresh = match self.transport.take(i) {
                    Ok(Some(c)) if k > 0 && c.answers_tick == k - 1 => Some(c),
                    Ok(_) => None,
                    Err(_) => {
                        report.port_errors += 1;
                        None
                    }
                };
                if k == 0 {
                    continue;
                }
                let (x, v) = (self.samples[i].position(), self.samples[i].velocity());
                match self.safety.gate(i, fresh.as_ref(), &x, &v, &mut self.applied[i]) {
                    Gate::Applied => {
                        self.applied_answers[i] = k - 1;
                        self.law_state[i] = fresh.map_or([0.0; 4], |c| c.law_state);
                    }
                    Gate::Rejected => {}
                    Gate::Held | Gate::Safe => {
                        if fresh.is_none() {
                            self.late[i] += 1;
                        }
                    }
                }
                if self.safety.is_safe(i) {
                    self.samples[i].flags |= RobotSample::FLAG_SAFE_MODE;
                }
            }
            for i in 0..n {
                self.samples[i].applied_answers = self.applied_answers[i];
                self.samples[i].law_state = self.law_state[i];
            }
            let flags = if stopping {
                RobotSample::FLAG_STOP
            } else if k == last {
                RobotSample::FLAG_LAST
            } else {
                0
            };
            // Telemetry: the state at t_k, f(t_k⁻), and what acts during [t_k, t_{k+1}).
            let t = &mut self.telemetry;
            let state = *self.plant.state();
            t.tick = k;
            t.t_s = k as f64 * self.plant.period_s();
            t.flags = flags;
            t.pose = state.pose.into();
            t.velocity = state.velocity.into();
            t.deadline_ns = ticker.deadline(k);
            t.wake_latency_ns = latency;
            t.commands_taken_ns = taken;
            t.previous_compute_ns = previous_compute;
            t.overruns = report.overruns;
            t.allocations = if k > self.config.warmup_ticks { allocations() - alloc_base } else { 0 };
            for i in 0..n {
                t.applied_n[i] = self.applied[i].into();
                t.true_force_n[i] = self.plant.true_forces()[i].into();
                t.late[i] = self.late[i];
                t.applied_answers[i] = self.applied_answers[i];
                t.rejected[i] = self.safety.rejected(i);
                t.safe[i] = u8::from(self.safety.is_safe(i));
            }
            // 4. integrate [t_k, t_{k+1}) with the taken commands held — before publishing, so
            //    that once the samples are out the plant only sends the telemetry and sleeps:
            //    the controllers (on its core, at lower priority) then run at once. The samples
            //    are y_k either way; integrating first changes no number.
            if !stopping {
                self.plant.step(&self.applied);
            }
            // The telemetry goes first (observers only), stamped with the samples' publish time.
            let published = monotonic_ns();
            t.published_ns = published;
            if self.transport.telemetry(t).is_err() {
                report.port_errors += 1;
            }
            // 2. publish y_k and wake every controller: the tick's last work.
            for i in 0..n {
                let s = &mut self.samples[i];
                s.flags |= flags;
                s.published_ns = published;
                s.epoch_ns = epoch_ns;
                if self.transport.publish(i, s).is_err() || self.transport.notify(i).is_err() {
                    report.port_errors += 1;
                }
            }
            report.ticks = k + 1;
            if stopping {
                report.stopped = true;
                break;
            }
            previous_compute = monotonic_ns().saturating_sub(woke);
            if k == self.config.warmup_ticks {
                cotransport_runtime::alloc::arm();
                alloc_base = allocations();
            }
        }
        report.allocations_after_warmup = allocations() - alloc_base;
        report.counted_ticks = report.ticks.saturating_sub(self.config.warmup_ticks + 1);
        report.late = self.late.clone();
        report.rejected = (0..n).map(|i| self.safety.rejected(i)).collect();
        report.safe_entries = (0..n).map(|i| self.safety.entries(i)).collect();
        report
    }
}
