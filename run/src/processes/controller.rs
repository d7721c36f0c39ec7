//! The controller processes (`cotransport controller`, and `--centralized` for the baseline
//! that sees every robot): their steps in the types ([`Lifecycle`], docs/DESIGN.md, "The
//! lifecycle"). Set up: the terminal ignored, the domain, the controller's settings. Connect:
//! its ports (iceoryx2, or Zenoh for a robot on another host), connected to the plant's
//! services. Warm up: its real time (the plant's warm-up rounds are answered by the loop like
//! any sample). Run: the one controller loop. Report: its report and its exit code.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Result};
use cotransport_controllers::process::{
    self as controller_process, run_loop, ControllerConfig, ControllerLoop, ControllerReport, Ending, LoopTiming, Mode,
};
use cotransport_controllers::task::WakeTask;
use cotransport_controllers::{CentralizedTask, ControlLaw};
use cotransport_runtime::ipc::ControllerPorts;
use cotransport_runtime::net::{self, TransportKind, ZenohControllerPorts};
use cotransport_runtime::rt::{RtGranted, RtRequest};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::Domain;
use cotransport_scenario::RobotId;

use super::{apply_real_time, config_domain, controller_port_error, die_with_parent, write_report, ProcessReport};
use crate::config::{RunConfig, WARMUP_TICKS};
use crate::lifecycle::{run_process, Lifecycle};

/// `cotransport controller`: `robot`'s controller process, running the scenario's own law
/// for it ([`Scenario::robot_law`](cotransport_scenario::Scenario::robot_law)).
pub fn controller_main(cfg: &RunConfig, robot: RobotId, report: Option<&Path>, rejoin: bool) -> Result<ExitCode> {
    let law = cfg.scenario.robot_law(robot.index()).expect("checked: per-robot law");
    run_controller(cfg, robot, law, report, rejoin)
}

/// Runs `law` as robot `robot`'s real-time controller process of the run `cfg` — what the
/// built-in controller does, for any [`ControlLaw`](cotransport_controllers::ControlLaw):
/// connects to the domain (iceoryx2, or Zenoh for a robot the placement puts there), applies
/// the placement's core and SCHED_FIFO priority, waits for the plant, answers every sample
/// ([`controller_process::run`]: catch-up, rejoin after a restart with `rejoin`, safe-mode
/// hand-over, the injected faults), and at the end writes its report to `report` (as
/// `processes/controller-<i>.json`). The exit code is the controller's documented one: 0 at
/// the run's end or a stop, 3 when the plant is gone; a broken wiring is an error.
pub fn run_controller<L: ControlLaw + Clone>(
    cfg: &RunConfig,
    robot: RobotId,
    law: L,
    report: Option<&Path>,
    rejoin: bool,
) -> Result<ExitCode> {
    run_process(ControllerProcess { cfg, robot, law, report, rejoin })
}

/// `cotransport controller --centralized`: the centralized baseline (paper (18)) as one
/// real-time process wired to every robot — the one process the decentralized runtime ever
/// wires to more than its own robot, to measure what the paper argues against. It opens every
/// robot's ports (iceoryx2, nodes named [`CENTRALIZED_CONTROLLER`]), is placed on the
/// controllers' one core, waits on that core's wake word (every robot's slot registered in
/// it, so the word is bumped once every robot's sample is out), and answers each tick once it
/// has every robot's sample ([`CentralizedTask`](cotransport_controllers::CentralizedTask)):
/// lockstep only, no per-robot faults, no wrapper (the launcher refuses those), and never
/// restarted, whatever `--restart` says (its failure fails the run).
pub fn centralized_main(cfg: &RunConfig, report: Option<&Path>) -> Result<ExitCode> {
    run_process(CentralizedProcess { cfg, report })
}

/// Robot `robot`'s controller process of the run `cfg`, running `law`.
pub struct ControllerProcess<'a, L> {
    cfg: &'a RunConfig,
    robot: RobotId,
    law: L,
    report: Option<&'a Path>,
    rejoin: bool,
}

/// A controller set up: its domain and settings, and what it runs.
pub struct ControllerSetUp<'a, T> {
    cfg: &'a RunConfig,
    report: Option<&'a Path>,
    domain: Domain,
    /// The process's name in messages (`controller 2`, `controller-centralized`).
    who: String,
    /// Its report's name (`controller-2`, `controller-centralized`).
    name: String,
    req: RtRequest,
    task: T,
}

/// A controller connected to the plant's services over `P`.
pub struct ControllerConnected<'a, T, P> {
    s: ControllerSetUp<'a, T>,
    ports: P,
}

/// A controller in real time, ready for the plant's first sample.
pub struct ControllerReady<'a, T, P> {
    c: ControllerConnected<'a, T, P>,
    granted: RtGranted,
}

/// What a controller's run came to.
pub struct ControllerOutcome<'a> {
    cfg: &'a RunConfig,
    report: Option<&'a Path>,
    who: String,
    name: String,
    req: RtRequest,
    granted: RtGranted,
    r: ControllerReport,
    transport: TransportKind,
}

/// What one robot's controller runs: its law, its settings, whether it rejoins after a crash.
pub struct RobotTask<L> {
    law: L,
    ctl: ControllerConfig,
    rejoin: bool,
}

impl<'a, L: ControlLaw + Clone> Lifecycle for ControllerProcess<'a, L> {
    type SetUp = ControllerSetUp<'a, RobotTask<L>>;
    type Connected = ControllerConnected<'a, RobotTask<L>, Transport>;
    type Ready = ControllerReady<'a, RobotTask<L>, Transport>;
    type Outcome = ControllerOutcome<'a>;

    fn set_up(self) -> Result<Self::SetUp> {
        ignore_the_terminal();
        let (cfg, robot) = (self.cfg, self.robot);
        Ok(ControllerSetUp {
            cfg,
            report: self.report,
            domain: config_domain(cfg)?,
            who: format!("controller {robot}"),
            name: controller_name(robot),
            req: cfg.placement.controller_request(robot),
            task: RobotTask { law: self.law, ctl: controller_config(cfg, robot), rejoin: self.rejoin },
        })
    }

    fn connect(s: Self::SetUp) -> Result<Self::Connected> {
        let robot = RobotId::new(s.task.ctl.robot as usize).expect("a robot of the run");
        let ports = open_controller_ports(s.cfg, &s.domain, robot, s.task.rejoin)?;
        Ok(ControllerConnected { s, ports })
    }

    fn warm_up(c: Self::Connected) -> Result<Self::Ready> {
        let granted = apply_real_time(&c.s.req, &c.s.who)?;
        Ok(ControllerReady { c, granted })
    }

    /// [`controller_process::run`] over its transport; a paused plant is waited for.
    fn run(r: Self::Ready) -> Result<ControllerOutcome<'a>> {
        let ControllerReady { c: ControllerConnected { s, mut ports }, granted } = r;
        let RobotTask { mut law, ctl, rejoin } = s.task;
        let plant_alive = plant_alive_check(&s.domain);
        let (r, transport) = match &mut ports {
            Transport::Iceoryx2(p) => {
                (controller_process::run(&mut law, p.as_mut(), &ctl, rejoin, plant_alive), TransportKind::Iceoryx2)
            }
            Transport::Zenoh(p) => {
                (controller_process::run(&mut law, p.as_mut(), &ctl, rejoin, plant_alive), TransportKind::Zenoh)
            }
        };
        drop(ports);
        let (cfg, report, who, name, req) = (s.cfg, s.report, s.who, s.name, s.req);
        Ok(ControllerOutcome { cfg, report, who, name, req, granted, r, transport })
    }

    fn report(o: ControllerOutcome<'a>) -> Result<ExitCode> {
        report_controller(o)
    }
}

/// The centralized baseline's one controller process of the run `cfg`.
pub struct CentralizedProcess<'a> {
    cfg: &'a RunConfig,
    report: Option<&'a Path>,
}

impl<'a> Lifecycle for CentralizedProcess<'a> {
    type SetUp = ControllerSetUp<'a, CentralizedTask>;
    type Connected = ControllerConnected<'a, CentralizedTask, Vec<ControllerPorts>>;
    type Ready = ControllerReady<'a, CentralizedTask, Vec<ControllerPorts>>;
    type Outcome = ControllerOutcome<'a>;

    fn set_up(self) -> Result<Self::SetUp> {
        ignore_the_terminal();
        let (cfg, s) = (self.cfg, &self.cfg.scenario);
        let clocks = s.robots.iter().map(|r| r.clock).collect();
        Ok(ControllerSetUp {
            cfg,
            report: self.report,
            domain: config_domain(cfg)?,
            who: CENTRALIZED_CONTROLLER.into(),
            name: CENTRALIZED_CONTROLLER.into(),
            // On the controllers' one core: robot 1's.
            req: cfg.placement.controller_request(first_robot()),
            task: CentralizedTask::new(s.centralized_law(), clocks).counting_allocations_after(WARMUP_TICKS),
        })
    }

    /// Every robot's ports, connected to the plant's services.
    fn connect(s: Self::SetUp) -> Result<Self::Connected> {
        let wait = Duration::from_secs_f64(s.cfg.connect_timeout_s);
        let mut ports = Vec::with_capacity(s.cfg.scenario.robots.len());
        for r in s.cfg.robots() {
            let p = ControllerPorts::open_as(&s.domain, r.number(), CENTRALIZED_CONTROLLER, wait, false)
                .map_err(controller_port_error)?;
            p.update_connections();
            ports.push(p);
        }
        Ok(ControllerConnected { s, ports })
    }

    /// Real time, then every robot's slot in this core's wake group, before the first wait.
    fn warm_up(mut c: Self::Connected) -> Result<Self::Ready> {
        let granted = apply_real_time(&c.s.req, &c.s.who)?;
        for p in c.ports.iter_mut() {
            let _ = cotransport_runtime::transport::ControllerTransport::wait_wake(p, Duration::ZERO);
        }
        Ok(ControllerReady { c, granted })
    }

    /// The one controller loop over every robot's ports, lockstep.
    fn run(r: Self::Ready) -> Result<ControllerOutcome<'a>> {
        let ControllerReady { c: ControllerConnected { s, mut ports }, granted } = r;
        let timing =
            LoopTiming { mode: Mode::Lockstep, drift: 0.0, ..LoopTiming::of(&controller_config(s.cfg, first_robot())) };
        let mut lp = ControllerLoop::new(s.task, timing, cotransport_runtime::monotonic_ns());
        let ending = run_loop(&mut lp, ports.as_mut_slice(), plant_alive_check(&s.domain));
        let mut r = WakeTask::<[ControllerPorts]>::final_report(lp.task());
        r.ending = ending;
        drop(ports);
        let (cfg, report, who, name, req) = (s.cfg, s.report, s.who, s.name, s.req);
        Ok(ControllerOutcome { cfg, report, who, name, req, granted, r, transport: TransportKind::Iceoryx2 })
    }

    fn report(o: ControllerOutcome<'a>) -> Result<ExitCode> {
        report_controller(o)
    }
}

/// Robot 1.
fn first_robot() -> RobotId {
    RobotId::new(1).expect("robot 1")
}

/// A controller's report, then its exit: a broken wiring is an error; the plant gone is exit 3.
fn report_controller(o: ControllerOutcome<'_>) -> Result<ExitCode> {
    let process = ProcessReport::controller(o.name, o.granted, &o.req, &o.r, o.transport);
    write_report(o.report, &process)?;
    controller_exit(&o.who, &o.r, o.cfg)
}

/// A controller's ports: the loop is generic over [`ControllerTransport`]; this picks one.
pub enum Transport {
    Iceoryx2(Box<ControllerPorts>),
    Zenoh(Box<ZenohControllerPorts>),
}

/// The launcher stops controllers through the plant's stop flag, and a controller dies with
/// its launcher: it ignores the terminal's interrupt.
fn ignore_the_terminal() {
    die_with_parent(libc::SIGKILL);
    // SAFETY: setting a signal disposition.
    unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
}

/// `robot`'s controller ports: Zenoh for a robot on another host, else iceoryx2, connected.
fn open_controller_ports(cfg: &RunConfig, domain: &Domain, robot: RobotId, rejoin: bool) -> Result<Transport> {
    let placement = &cfg.placement;
    let wait = Duration::from_secs_f64(cfg.connect_timeout_s);
    Ok(if placement.over_zenoh(robot) {
        // Before real time: Zenoh's threads start on the controller's core, one priority below
        // its loop.
        let connect = placement.connect_endpoint(domain, robot);
        let net = net::network_request(&placement.controller_request(robot));
        // A restarted controller joins a run whose certificates were checked to its end.
        let lasting_s = if rejoin { 0.0 } else { cfg.scenario.duration_s };
        let security = placement.link_security(cotransport_certs::Role::Robot(robot.number()), domain, lasting_s)?;
        Transport::Zenoh(Box::new(
            ZenohControllerPorts::open(domain, robot.number(), &[connect], &security, wait, rejoin, &net)
                .map_err(controller_port_error)?,
        ))
    } else {
        let p = ControllerPorts::open(domain, robot.number(), wait, rejoin).map_err(controller_port_error)?;
        p.update_connections();
        Transport::Iceoryx2(Box::new(p))
    })
}

/// `robot`'s controller's settings in the run `cfg`.
fn controller_config(cfg: &RunConfig, robot: RobotId) -> ControllerConfig {
    let (s, placement) = (&cfg.scenario, &cfg.placement);
    let period_ns = cfg.period_ns();
    ControllerConfig {
        robot: robot.number() as u32,
        mode: placement.mode.controller_mode(period_ns),
        time: placement.time.into(),
        clock: s.robots[robot.index()].clock,
        period_ns,
        plant_timeout: Duration::from_secs_f64(cfg.plant_timeout_s),
        start_timeout: Duration::from_secs_f64(cfg.connect_timeout_s),
        warmup: WARMUP_TICKS,
        faults: cotransport_scenario::faults::controller_plan(&s.faults, robot, s.period_s),
    }
}

/// Whether the plant of `domain` is alive: a paused plant is waited for, only a gone one ends a
/// controller (on this host its status page names its pid; a remote controller has no page and
/// goes by the timeout). The page is opened on the first question.
fn plant_alive_check(domain: &Domain) -> impl FnMut() -> bool + '_ {
    let mut status: Option<PlantStatus> = None;
    move || {
        status = status.take().or_else(|| PlantStatus::open(domain));
        status.as_ref().is_some_and(PlantStatus::plant_alive)
    }
}

/// A controller's exit: a broken wiring is an error; the plant gone is exit 3.
fn controller_exit(who: &str, r: &ControllerReport, cfg: &RunConfig) -> Result<ExitCode> {
    if r.foreign > 0 {
        bail!("{who} received {} samples of other robots: the wiring is broken", r.foreign);
    }
    Ok(match r.ending {
        Ending::Last | Ending::Stopped => ExitCode::SUCCESS,
        Ending::PlantLost => {
            eprintln!("{who}: no sample for {} s: the plant is gone", cfg.plant_timeout_s);
            ExitCode::from(3)
        }
    })
}

/// The name of the centralized baseline's one controller process: its report
/// (`processes/controller-centralized.json`), its log and its iceoryx2 nodes (what the wiring
/// check lists as every robot's state subscriber).
pub const CENTRALIZED_CONTROLLER: &str = "controller-centralized";

/// Robot `robot`'s controller's name: its process report's, and its log's (`logs/<name>.log`).
pub fn controller_name(robot: impl std::fmt::Display) -> String {
    format!("controller-{robot}")
}
