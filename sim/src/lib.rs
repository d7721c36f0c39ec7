//! The in-process simulator: the real-time plant's tick and the real controller tasks, driven
//! one after the other over the in-process transport with a mock clock (docs/DESIGN.md, "The
//! tick"). A real-time run in lockstep mode with `sample` time and no late command produces the
//! same numbers, because both run the very same per-tick code in the same order; only the
//! timing (deadline sleeps, wake-ups, stalls) is the real-time loops' own.

use std::time::Duration;

pub mod identify;

use cotransport_controllers::process::{ControllerConfig, FaultPlan, Mode, TimeSource};
use cotransport_controllers::{CentralizedSqueezeLaw, CentralizedTask, ControlLaw, ControllerTask, RobotLaw};
use cotransport_core::clock::MockClock;
use cotransport_core::inproc::InProcess;
use cotransport_core::transport::ControllerTransport;
use cotransport_core::{RobotCommand, RobotSample};
use cotransport_plant::{Plant, PlantTick, TickInput, TickPhases};

use cotransport_scenario::scenario::Scenario;

/// What a tick shows an observer: the plant's words (`cotransport_plant::observe`), so that
/// the recording builds without the simulator.
pub use cotransport_plant::observe::{Observer, RobotStatus, TickView};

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

/// The controller tasks a simulator drives: the real ones ([`ControllerTask`],
/// [`CentralizedTask`]), one step per tick.
#[derive(Clone, Debug)]
enum Tasks {
    PerRobot(Vec<ControllerTask<RobotLaw>>),
    Centralized(Box<CentralizedTask>),
}

/// The simulator: the real plant tick ([`PlantTick`]) and the real controller tasks, driven
/// tick after tick over the in-process transport with a mock clock (docs/DESIGN.md, "The
/// tick"): no second copy of the timing contract. Everything is allocated in
/// [`Simulator::new`]; [`Simulator::tick`] does not allocate (the observer may).
#[derive(Clone, Debug)]
pub struct Simulator {
    plant: PlantTick,
    bus: InProcess,
    tasks: Tasks,
    clock: MockClock,
    period_ns: u64,
    t_local_s: Vec<f64>,
    sent: Vec<Option<RobotCommand>>,
    status: Vec<RobotStatus>,
    phases: TickPhases,
    errors: u64,
    ticks: u64,
}

impl Simulator {
    /// A simulator for `scenario`, at rest at its initial pose.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_controllers(scenario, Controllers::from_scenario(scenario))
    }

    /// Fills the plant's telemetry every tick and shows it to the observer
    /// ([`TickView::telemetry`]), as the real-time plant publishes it (a recording wants it;
    /// the analysis alone does not, and skips its cost).
    pub fn with_telemetry(mut self) -> Self {
        self.bus = std::mem::replace(&mut self.bus, InProcess::new(0, 1)).with_telemetry();
        self
    }

    /// A simulator for `scenario` running `controllers` instead of the scenario's laws
    /// (squeeze identification runs motion control only).
    pub fn with_controllers(scenario: &Scenario, controllers: Controllers) -> Self {
        let n = scenario.robots.len();
        let period_ns = (scenario.period_s * 1e9).round() as u64;
        let tasks = match controllers {
            Controllers::PerRobot(laws) => Tasks::PerRobot(
                laws.into_iter()
                    .enumerate()
                    .map(|(i, law)| ControllerTask::new(law, sim_config(scenario, i, period_ns), false))
                    .collect(),
            ),
            Controllers::Centralized(law) => Tasks::Centralized(Box::new(CentralizedTask::new(
                *law,
                scenario.robots.iter().map(|r| r.clock).collect(),
            ))),
        };
        Self {
            plant: PlantTick::new(scenario.plant(), scenario.safety_gate()),
            // Lockstep: each controller takes its sample in the tick it is published.
            bus: InProcess::new(n, 1),
            tasks,
            clock: MockClock::new(0),
            period_ns,
            t_local_s: vec![0.0; n],
            sent: vec![None; n],
            status: vec![RobotStatus::default(); n],
            phases: TickPhases::default(),
            errors: 0,
            ticks: scenario.ticks(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        self.plant.plant()
    }

    /// The last samples taken.
    pub fn samples(&self) -> &[RobotSample] {
        self.plant.samples()
    }

    /// Ticks the scenario runs.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// One tick of docs/DESIGN.md, "The tick", at `t_k` on the mock clock: the plant takes the
    /// commands answering sample `k − 1` through its watchdog, samples, integrates and
    /// publishes `y_k` (the real-time plant loop's [`PlantTick::sample_integrate_publish`]); every controller
    /// answers `y_k` at its own local time (the real-time controller's task step); its
    /// command acts from `t_{k+1}`.
    #[inline]
    pub fn tick(&mut self, observer: &mut impl Observer) {
        let k = self.plant.tick();
        let now = k * self.period_ns;
        self.clock.set(now);
        self.plant.clear_taken();
        if k > 0 {
            self.plant.take(&mut self.bus, k, &mut self.errors);
        }
        let flags = if k + 1 == self.ticks { RobotSample::FLAG_LAST } else { 0 };
        let input = TickInput { flags, ..TickInput::default() };
        self.plant.sample_integrate_publish(&mut self.bus, &self.clock, k, &input, &mut self.phases, &mut self.errors);
        match &mut self.tasks {
            Tasks::PerRobot(tasks) => {
                for (i, task) in tasks.iter_mut().enumerate() {
                    let lane = self.bus.lane(i);
                    if let Ok(true) = lane.wait_wake(Duration::ZERO) {
                        task.step(lane, &self.clock, now, None);
                    }
                    self.t_local_s[i] = task.t_local_s();
                    self.sent[i] = lane.sent().copied();
                }
            }
            Tasks::Centralized(task) => {
                task.step(self.bus.lanes(), &self.clock, now);
                self.t_local_s.copy_from_slice(task.t_local_s());
                for (sent, lane) in self.sent.iter_mut().zip(self.bus.lanes().iter()) {
                    *sent = lane.sent().copied();
                }
            }
        }
        let gate = self.plant.safety();
        for (i, st) in self.status.iter_mut().enumerate() {
            *st = RobotStatus { safe: gate.is_safe(i), late: self.plant.late(i), rejected: gate.rejected(i) };
        }
        observer.observe(&TickView {
            tick: k,
            t_s: k as f64 * self.plant.plant().period_s(),
            load: self.plant.sampled_state(),
            samples: self.plant.samples(),
            applied: self.plant.applied(),
            t_local_s: &self.t_local_s,
            sent: &self.sent,
            status: &self.status,
            telemetry: self.bus.telemetry(),
        });
    }

    /// Runs every tick of the scenario.
    pub fn run(&mut self, observer: &mut impl Observer) {
        while self.plant.tick() < self.ticks {
            self.tick(observer);
        }
    }
}

/// Robot `i`'s (0-based) controller in the simulator: lockstep, on the sample's time, its own
/// local clock, no fault, no allocation accounting.
fn sim_config(scenario: &Scenario, i: usize, period_ns: u64) -> ControllerConfig {
    ControllerConfig {
        robot: i as u32 + 1,
        mode: Mode::Lockstep,
        time: TimeSource::Sample,
        clock: scenario.robots[i].clock,
        period_ns,
        plant_timeout: Duration::MAX,
        start_timeout: Duration::MAX,
        warmup: u64::MAX,
        faults: FaultPlan::default(),
    }
}
