//! The in-process simulator: the real-time plant's loop and the real controller loops, driven
//! in one thread over the in-process transport by a stepped clock (docs/DESIGN.md, "The tick"
//! and "The lifecycle"). A real-time run in lockstep mode with `sample` time and no late
//! command produces the same numbers, because both run the very same loops in the same order;
//! only the clock differs (`CLOCK_MONOTONIC` and absolute sleeps there, a time set by the
//! driver here), and the simulator's clock can inject the stalls the machine would
//! ([`InjectedStall`]).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

pub mod identify;

use cotransport_controllers::process::{
    ControllerConfig, ControllerLoop, ControllerReport, FaultPlan, LoopTiming, Mode, TimeSource,
};
use cotransport_controllers::task::WakeTask;
use cotransport_controllers::{CentralizedSqueezeLaw, CentralizedTask, ControlLaw, ControllerTask, RobotLaw};
use cotransport_core::clock::{Clock, MockClock};
use cotransport_core::inproc::{InProcess, Lane};
use cotransport_core::stall::{StallView, StallWatchConfig};
use cotransport_core::{RobotCommand, RobotSample};
use cotransport_plant::{Plant, PlantLoop, PlantLoopConfig, PlantPoll, PlantReport, PlantRun};

use cotransport_scenario::faults::Fault;
use cotransport_scenario::scenario::Scenario;
use cotransport_scenario::UsageError;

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

/// The controller loops a simulator drives: the real ones ([`ControllerLoop`] over
/// [`ControllerTask`] or [`CentralizedTask`]), handed their wake-ups between the plant's polls.
enum Loops {
    PerRobot(Vec<ControllerLoop<ControllerTask<RobotLaw>>>),
    Centralized(Box<ControllerLoop<CentralizedTask>>),
}

/// The simulator's plant never stops early: its stop flag is never set.
static NEVER_STOPPED: AtomicBool = AtomicBool::new(false);

/// A disturbance the simulator injects through its stepped clock (docs/DESIGN.md, "Stalls are
/// the machine's"), from `at_ns` for `for_ns` on that clock (tick `k`'s deadline is `k · T`
/// until the grid slips).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InjectedStall {
    /// The plant's process is not run: a deadline that falls in the stall is woken for at its
    /// end, late.
    Plant {
        /// Start [ns].
        at_ns: u64,
        /// Length [ns].
        for_ns: u64,
    },
    /// Robot `robot`'s (0-based) controller process is not run (paused); its core runs on, so
    /// the stall watch sees nothing and its missing answers are late.
    Controller {
        /// The robot, 0-based.
        robot: usize,
        /// Start [ns].
        at_ns: u64,
        /// Length [ns].
        for_ns: u64,
    },
    /// Robot `robot`'s controller's core is not run (the host stalled it): the controller
    /// cannot run, and the stall watch sees the core's beats stop.
    ControllerCore {
        /// The robot, 0-based.
        robot: usize,
        /// Start [ns].
        at_ns: u64,
        /// Length [ns].
        for_ns: u64,
    },
}

impl InjectedStall {
    /// Its interval on the stepped clock, `[from, until)` [ns].
    fn span(&self) -> (u64, u64) {
        let (InjectedStall::Plant { at_ns, for_ns }
        | InjectedStall::Controller { at_ns, for_ns, .. }
        | InjectedStall::ControllerCore { at_ns, for_ns, .. }) = *self;
        (at_ns, at_ns + for_ns)
    }

    /// Whether it keeps robot `i`'s controller from running at `t_ns`.
    fn holds_controller(&self, i: usize, t_ns: u64) -> bool {
        let (from, until) = self.span();
        matches!(*self, InjectedStall::Controller { robot, .. } | InjectedStall::ControllerCore { robot, .. }
            if robot == i && from <= t_ns && t_ns < until)
    }

    /// What `fault` of a scenario is in the simulator: a controller paused (`stall`) or the
    /// plant paused (`stall-plant`), from `at` seconds after the run's start (tick 0) on the
    /// stepped clock. `None` for a fault the simulator cannot inject: a process killed, the
    /// recorder (there is none), or a fault of the controller's wrappers (a command garbled,
    /// dropped or delayed, a clock jump), which need real processes.
    pub fn from_fault(fault: &Fault) -> Option<Self> {
        let ns = |s: f64| (s * 1e9).round() as u64;
        match *fault {
            Fault::Stall { robot, at_s, duration_s } => {
                Some(InjectedStall::Controller { robot: robot.index(), at_ns: ns(at_s), for_ns: ns(duration_s) })
            }
            Fault::StallPlant { at_s, duration_s } => {
                Some(InjectedStall::Plant { at_ns: ns(at_s), for_ns: ns(duration_s) })
            }
            _ => None,
        }
    }
}

/// Every fault of `scenario` as the simulator injects it ([`InjectedStall::from_fault`]); the
/// first it cannot inject is refused (bad input, exit 2: never silently left out).
pub fn injected_stalls(scenario: &Scenario) -> Result<Vec<InjectedStall>, UsageError> {
    let centralized = scenario.law == cotransport_scenario::scenario::LawKind::Centralized;
    scenario
        .faults
        .iter()
        .map(|f| {
            if centralized && matches!(f, Fault::Stall { .. }) {
                // One controller for every robot: a robot's own controller cannot pause (the
                // real-time launcher refuses per-robot faults for it too).
                return Err(UsageError(
                    "the centralized baseline has one controller for every robot: a `stall` of one robot's controller does not exist; use a per-robot law".into(),
                ));
            }
            InjectedStall::from_fault(f).ok_or_else(|| {
                UsageError(format!(
                    "the simulator injects `stall` and `stall-plant` faults only; `{}` needs real processes: run it with `cotransport run`",
                    f.kind().name()
                ))
            })
        })
        .collect()
}

/// The simulator: the real plant loop ([`PlantRun`]) and the real controller loops, driven in
/// one thread over the in-process transport by a stepped clock (docs/DESIGN.md, "The tick" and
/// "The lifecycle"): the clock is set to each time the plant asks to be polled at, and the
/// controllers the plant woke are run between its polls. No second copy of the timing
/// contract: the stall and slip rules and the wait for a missing answer are the plant loop's
/// own. Everything is allocated in [`Simulator::new`]; [`Simulator::tick`] does not allocate
/// (the observer may).
pub struct Simulator {
    plant: PlantRun<'static, InProcess>,
    loops: Loops,
    clock: MockClock,
    /// When the plant is to be polled next (`None`: the run is over).
    next_ns: Option<u64>,
    stalls: Vec<InjectedStall>,
    /// The stall watch the simulator stamps (only when a controller's core is stalled).
    watch: Option<StallView>,
    t_local_s: Vec<f64>,
    sent: Vec<Option<RobotCommand>>,
    status: Vec<RobotStatus>,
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
        self.plant.transport_mut().keep_telemetry();
        self
    }

    /// A simulator for `scenario` running `controllers` instead of the scenario's laws
    /// (squeeze identification runs motion control only).
    pub fn with_controllers(scenario: &Scenario, controllers: Controllers) -> Self {
        Self::build(scenario, controllers, Vec::new())
    }

    /// A simulator for `scenario` whose stepped clock injects `stalls` (the timing contract's
    /// tests: a stalled plant, a paused controller, a stalled core).
    pub fn with_stalls(scenario: &Scenario, stalls: Vec<InjectedStall>) -> Self {
        Self::build(scenario, Controllers::from_scenario(scenario), stalls)
    }

    fn build(scenario: &Scenario, controllers: Controllers, stalls: Vec<InjectedStall>) -> Self {
        let n = scenario.robots.len();
        let period_ns = (scenario.period_s * 1e9).round() as u64;
        let loops = match controllers {
            Controllers::PerRobot(laws) => Loops::PerRobot(
                laws.into_iter()
                    .enumerate()
                    .map(|(i, law)| {
                        let cfg = sim_config(scenario, i, period_ns);
                        ControllerLoop::new(ControllerTask::new(law, cfg, false), LoopTiming::of(&cfg), 0)
                    })
                    .collect(),
            ),
            Controllers::Centralized(law) => {
                let task = CentralizedTask::new(*law, scenario.robots.iter().map(|r| r.clock).collect());
                Loops::Centralized(Box::new(ControllerLoop::new(
                    task,
                    LoopTiming::of(&sim_config(scenario, 0, period_ns)),
                    0,
                )))
            }
        };
        let mut config = PlantLoopConfig::new(scenario.ticks(), scenario.period_s, u64::MAX);
        let cores_stalled = stalls.iter().any(|s| matches!(s, InjectedStall::ControllerCore { .. }));
        let watch = cores_stalled.then(|| {
            // One core per robot's controller; the plant's own is not watched.
            config.controller_slots = (0..n).map(Some).collect();
            StallView::stamped_by_driver(n, StallWatchConfig::for_period(period_ns, None))
        });
        // Lockstep: each controller takes its sample in the tick it is published.
        let mut lp = PlantLoop::for_simulation(
            scenario.plant(),
            InProcess::new(n, 1),
            scenario.safety_gate(),
            config,
            &NEVER_STOPPED,
        );
        if let Some(v) = &watch {
            lp = lp.with_stall_view(v.clone());
        }
        let plant = lp.start_unwarmed(0);
        let mut sim = Self {
            next_ns: (scenario.ticks() > 0).then(|| plant.first_deadline_ns()),
            plant,
            loops,
            clock: MockClock::new(0),
            stalls,
            watch,
            t_local_s: vec![0.0; n],
            sent: vec![None; n],
            status: vec![RobotStatus::default(); n],
            ticks: scenario.ticks(),
        };
        sim.next_ns = sim.next_ns.map(|t| sim.plant_runs_at(t));
        sim
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        self.plant.work().hardware()
    }

    /// The last samples taken.
    pub fn samples(&self) -> &[RobotSample] {
        self.plant.work().samples()
    }

    /// Ticks the scenario runs.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The plant loop's report so far (its stalls, late commands, slip), as its process would
    /// write it (allocates).
    pub fn plant_report(&self) -> PlantReport {
        self.plant.report()
    }

    /// Every controller's report so far, as its process would write it (the centralized
    /// baseline's is one, robot 0).
    pub fn controller_reports(&self) -> Vec<ControllerReport> {
        match &self.loops {
            Loops::PerRobot(loops) => loops.iter().map(|lp| WakeTask::<Lane>::final_report(lp.task())).collect(),
            Loops::Centralized(lp) => vec![WakeTask::<[Lane]>::final_report(lp.task())],
        }
    }

    /// One tick of docs/DESIGN.md, "The tick": the plant loop polled at each time it asks for
    /// on the stepped clock (its deadline, and while it waits for a controller that could not
    /// run, each later take) until it publishes `y_k`; every controller it woke answers `y_k`
    /// at once (their commands act from `t_{k+1}`); the observer sees the tick. After the
    /// run's last tick it does nothing.
    #[inline]
    pub fn tick(&mut self, observer: &mut impl Observer) {
        while let Some(now) = self.next_ns {
            self.advance_to(now);
            // A controller whose core or process has come back runs at once (without injected
            // stalls every wake-up was handed on after the last publish: nothing to do).
            if !self.stalls.is_empty() {
                self.run_controllers();
            }
            match self.plant.poll(&self.clock) {
                PlantPoll::Waiting { until_ns } => self.next_ns = Some(self.plant_runs_at(until_ns)),
                PlantPoll::Published { tick, next_ns } => {
                    self.run_controllers();
                    self.observe(tick, observer);
                    self.next_ns = next_ns.map(|t| self.plant_runs_at(t));
                    return;
                }
            }
        }
    }

    /// Runs every tick of the scenario.
    pub fn run(&mut self, observer: &mut impl Observer) {
        while self.next_ns.is_some() {
            self.tick(observer);
        }
    }

    /// When the plant, asking to be polled at `t_ns`, runs: at `t_ns`, or at the end of an
    /// injected stall of the plant that covers it.
    #[inline]
    fn plant_runs_at(&self, t_ns: u64) -> u64 {
        let mut t = t_ns;
        for s in &self.stalls {
            if let (InjectedStall::Plant { .. }, (from, until)) = (s, s.span()) {
                if from <= t && t < until {
                    t = until;
                }
            }
        }
        t
    }

    /// Sets the stepped clock to `now_ns` and stamps the stall watch as its threads would have.
    #[inline]
    fn advance_to(&mut self, now_ns: u64) {
        self.clock.set(now_ns);
        let Some(v) = &self.watch else { return };
        for i in 0..self.t_local_s.len() {
            let mut running = true;
            let mut ended = None;
            for s in &self.stalls {
                if let (InjectedStall::ControllerCore { robot, .. }, (from, until)) = (s, s.span()) {
                    if *robot == i && from <= now_ns {
                        if now_ns < until {
                            running = false;
                        } else {
                            ended = ended.max(Some(until));
                        }
                    }
                }
            }
            v.stamp(i, now_ns, running, ended);
        }
    }

    /// Every controller loop that can run now is handed its wake-up (a loop the plant did not
    /// wake does nothing).
    #[inline]
    fn run_controllers(&mut self) {
        let now = self.clock.now_ns();
        let bus = self.plant.transport_mut();
        match &mut self.loops {
            Loops::PerRobot(loops) => {
                for (i, lp) in loops.iter_mut().enumerate() {
                    if self.stalls.iter().any(|s| s.holds_controller(i, now)) {
                        continue;
                    }
                    // The loop's ending needs nothing more here: the plant's last tick ends the run.
                    let _ = lp.poll_without_waiting(bus.lane(i), &self.clock);
                }
            }
            Loops::Centralized(lp) => {
                let _ = lp.poll_without_waiting(bus.lanes(), &self.clock);
            }
        }
    }

    /// Shows tick `k` to the observer: the plant's samples and applied commands, every
    /// controller's local time and the command it sent, the watchdog's view.
    #[inline]
    fn observe(&mut self, k: u64, observer: &mut impl Observer) {
        let bus = self.plant.transport_mut();
        match &self.loops {
            Loops::PerRobot(loops) => {
                for (i, lp) in loops.iter().enumerate() {
                    self.t_local_s[i] = lp.task().t_local_s();
                    self.sent[i] = bus.lane(i).sent().copied();
                }
            }
            Loops::Centralized(lp) => {
                self.t_local_s.copy_from_slice(lp.task().t_local_s());
                for (sent, lane) in self.sent.iter_mut().zip(bus.lanes().iter()) {
                    *sent = lane.sent().copied();
                }
            }
        }
        let work = self.plant.work();
        let gate = work.safety();
        for (i, st) in self.status.iter_mut().enumerate() {
            *st = RobotStatus { safe: gate.is_safe(i), late: work.late(i), rejected: gate.rejected(i) };
        }
        observer.observe(&TickView {
            tick: k,
            t_s: k as f64 * work.period_s(),
            load: work.sampled_state(),
            samples: work.samples(),
            applied: work.applied(),
            t_local_s: &self.t_local_s,
            sent: &self.sent,
            status: &self.status,
            telemetry: self.plant.transport().telemetry(),
        });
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
