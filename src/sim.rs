//! The in-process simulator: DESIGN §3 step by step, with no processes and no clock. A
//! real-time run in lockstep mode with `sample` time and no late command produces the same
//! numbers, because both run the same plant and the same laws in the same order.

use cotransport_controllers::{CentralizedSqueezeLaw, ControlLaw, RobotLaw};
use cotransport_kinematics::Planar;
use cotransport_plant::{LoadState, Plant, SafetyGate};
use cotransport_runtime::{LocalClock, RobotCommand, RobotSample};
use nalgebra::Vector3;

use crate::scenario::Scenario;

/// The controllers of a run: one law per robot, or the centralized baseline.
#[derive(Clone, Debug)]
pub enum Controllers {
    /// Every robot runs its own law on its own sample.
    PerRobot(Vec<RobotLaw>),
    /// One controller sees every robot (centralized squeeze control (18)).
    Centralized(Box<CentralizedSqueezeLaw>),
}

impl Controllers {
    /// The scenario's controllers.
    pub fn from_scenario(s: &Scenario) -> Self {
        match s.robot_law(0) {
            Some(_) => {
                Controllers::PerRobot((0..s.robots.len()).map(|i| s.robot_law(i).expect("per-robot law")).collect())
            }
            None => Controllers::Centralized(Box::new(s.centralized_law())),
        }
    }

    /// Every robot's command answering its sample, each at its own local time.
    #[inline]
    pub fn update_all(&mut self, samples: &[RobotSample], t_local_s: &[f64], out: &mut [RobotCommand]) {
        match self {
            Controllers::PerRobot(laws) => {
                for ((law, (s, t)), o) in laws.iter_mut().zip(samples.iter().zip(t_local_s)).zip(out.iter_mut()) {
                    *o = law.update(s, *t);
                }
            }
            Controllers::Centralized(c) => c.update_all(samples, t_local_s, out),
        }
    }
}

/// What a tick shows an observer (the recorder, the summary, a test): the ground truth and
/// what crossed the wires.
#[derive(Clone, Copy, Debug)]
pub struct TickView<'a> {
    /// Tick `k`.
    pub tick: u64,
    /// `t_k` [s].
    pub t_s: f64,
    /// The load at `t_k`.
    pub load: &'a LoadState,
    /// Every robot's sample `y_k,i`.
    pub samples: &'a [RobotSample],
    /// The commands applied during `[t_k, t_{k+1})` (those answering sample `k − 1`).
    pub applied: &'a [Planar],
    /// Every robot's local time at sample `k`.
    pub t_local_s: &'a [f64],
    /// Every robot's watchdog status at tick `k`.
    pub status: &'a [RobotStatus],
}

/// A robot's watchdog status at a tick, as the plant sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RobotStatus {
    /// In safe mode (its commands are not applied).
    pub safe: bool,
    /// Late (missing) commands so far.
    pub late: u32,
    /// Rejected commands (NaN, infinite, over the limit) so far.
    pub rejected: u32,
}

/// Something that watches a run tick by tick.
pub trait Observer {
    /// Called once per tick, after the commands for the step are taken and before it is
    /// integrated.
    fn observe(&mut self, view: &TickView<'_>);
}

impl Observer for () {
    fn observe(&mut self, _: &TickView<'_>) {}
}

/// The simulator. Everything is allocated in [`Simulator::new`]; [`Simulator::tick`] does not
/// allocate (the observer may).
#[derive(Clone, Debug)]
pub struct Simulator {
    plant: Plant,
    controllers: Controllers,
    clocks: Vec<LocalClock>,
    samples: Vec<RobotSample>,
    t_local_s: Vec<f64>,
    /// Commands computed from the last sample; they act during the next step.
    commands: Vec<RobotCommand>,
    applied: Vec<Planar>,
    gate: SafetyGate,
    status: Vec<RobotStatus>,
    ticks: u64,
}

impl Simulator {
    /// A simulator for `scenario`, at rest at its initial pose.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_controllers(scenario, Controllers::from_scenario(scenario))
    }

    /// A simulator for `scenario` running `controllers` instead of the scenario's laws
    /// (squeeze identification runs motion control only).
    pub fn with_controllers(scenario: &Scenario, controllers: Controllers) -> Self {
        let n = scenario.robots.len();
        Self {
            plant: scenario.plant(),
            controllers,
            clocks: scenario.robots.iter().map(|r| r.clock).collect(),
            samples: vec![RobotSample::default(); n],
            t_local_s: vec![0.0; n],
            commands: vec![RobotCommand::default(); n],
            applied: vec![Vector3::zeros(); n],
            gate: scenario.safety_gate(),
            status: vec![RobotStatus::default(); n],
            ticks: scenario.ticks(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The last samples taken.
    pub fn samples(&self) -> &[RobotSample] {
        &self.samples
    }

    /// Ticks the scenario runs.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// One tick of DESIGN §3: sample, publish (the controllers answer), take the commands that
    /// answer the previous sample, integrate `[t_k, t_{k+1})`.
    #[inline]
    pub fn tick(&mut self, observer: &mut impl Observer) {
        // 1. sample y_k.
        self.plant.sample_into(&mut self.samples);
        let k = self.plant.tick();
        let t = k as f64 * self.plant.period_s();
        // 3. take: the commands answering sample k − 1 (none before the first: zero), through
        //    the plant's watchdog (it only acts on an invalid command here: none is ever late).
        if k > 0 {
            for i in 0..self.applied.len() {
                self.gate.gate(i, Some(&self.commands[i]), &self.samples[i], &mut self.applied[i]);
                self.status[i] = RobotStatus { safe: self.gate.is_safe(i), late: 0, rejected: self.gate.rejected(i) };
                if self.status[i].safe {
                    self.samples[i].flags |= RobotSample::FLAG_SAFE_MODE;
                }
            }
        }
        // 2. publish: every controller answers y_k at its own local time; its command acts
        //    from t_{k+1}.
        for (tl, clock) in self.t_local_s.iter_mut().zip(&self.clocks) {
            *tl = clock.read(t);
        }
        observer.observe(&TickView {
            tick: k,
            t_s: t,
            load: self.plant.state(),
            samples: &self.samples,
            applied: &self.applied,
            t_local_s: &self.t_local_s,
            status: &self.status,
        });
        self.controllers.update_all(&self.samples, &self.t_local_s, &mut self.commands);
        // 4. integrate with the taken commands held.
        self.plant.step(&self.applied);
    }

    /// Runs every tick of the scenario.
    pub fn run(&mut self, observer: &mut impl Observer) {
        while self.plant.tick() < self.ticks {
            self.tick(observer);
        }
    }
}
