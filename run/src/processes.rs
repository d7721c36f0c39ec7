//! The real-time run: the launcher (`cotransport run`) and the entry points of the processes
//! it starts (`cotransport plant`, `cotransport controller`, `cotransport record`).
//!
//! The launcher validates everything first (scenario, flags, cores) so that bad input starts
//! nothing; then it spawns the plant, the recorder and one controller per robot in their own
//! process group (the terminal's Ctrl-C reaches only the launcher), supervises them, and at
//! the end — or on Ctrl-C/SIGTERM — stops them in order (the plant first, so every controller
//! sees its stop flag; the recorder last, so it flushes), kills by pid whatever does not stop,
//! and removes the domain's shared memory and iceoryx2 files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use cotransport_controllers::process::{
    self as controller_process, run_loop, ControllerConfig, ControllerLoop, ControllerReport, Ending, LoopTiming, Mode,
};
use cotransport_controllers::task::WakeTask;
use cotransport_plant::{OverrunPolicy, PlantLoop, PlantLoopConfig, PlantReport};
use cotransport_runtime::ipc::{ControllerPorts, PlantPorts, TransportError};
use cotransport_runtime::net::{self, Bridge, BridgeReport, TransportKind, ZenohControllerPorts};
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::stall::{StallWatch, StallWatchConfig};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::wake::CoreWaker;
use cotransport_runtime::Domain;
use serde::{Deserialize, Serialize};

use crate::config::{Placement, RunConfig, WARMUP_ROUNDS, WARMUP_TICKS};
use crate::recorder::{record, RecorderOptions, Stop};
use cotransport_scenario::scenario::Scenario;
use cotransport_scenario::{ConfigError, RobotId};

/// The recorder's niceness by default: normal scheduling with the largest share, so that a
/// loaded machine's programs (nice 0) cannot starve it. Not SCHED_FIFO by default
/// (`--recorder-priority` still asks for it): a real-time recorder busy on a core starves the
/// kernel's softirq threads, where veth packets of controllers over Zenoh in network
/// namespaces are processed. Both measured: docs/BENCHMARKS.md, "Measured reasons in the code".
pub const RECORDER_NICE: i32 = -20;

// The placement is part of the run's configuration; its defaults are where its users found them.

/// What a plant or controller process reports at its end (`processes/<name>.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProcessReport {
    /// `plant` or `controller-<i>`.
    pub name: String,
    /// Process id.
    pub pid: u32,
    /// What real time it got.
    pub rt: RtGranted,
    /// Whether it was asked for SCHED_FIFO and pinning at all.
    pub rt_requested: bool,
    /// The plant loop's report.
    pub plant: Option<PlantReport>,
    /// The controller loop's report.
    pub controller: Option<ControllerReport>,
    /// The plant's Zenoh bridges, one per remote robot (none without Zenoh).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bridges: Vec<BridgeReport>,
    /// The controller's transport.
    #[serde(default)]
    pub transport: TransportKind,
}

impl ProcessReport {
    /// A controller process's report: its loop's, what real time it asked for and got.
    fn controller(
        name: String,
        rt: RtGranted,
        req: &RtRequest,
        r: &ControllerReport,
        transport: TransportKind,
    ) -> Self {
        Self {
            name,
            pid: std::process::id(),
            rt,
            rt_requested: req.fifo_priority.is_some(),
            plant: None,
            controller: Some(r.clone()),
            bridges: Vec::new(),
            transport,
        }
    }
}

/// A controller's transport error: a second controller for a robot, or no plant, is the run's
/// wiring (bad input, exit 2); anything else is a failure.
fn controller_port_error(e: TransportError) -> anyhow::Error {
    match e {
        e @ (TransportError::SecondPublisher { .. } | TransportError::NoPlant { .. }) => {
            anyhow::Error::new(ConfigError::Wiring(e))
        }
        e => anyhow::Error::new(e),
    }
}

fn write_report(path: Option<&Path>, r: &ProcessReport) -> Result<()> {
    if let Some(p) = path {
        std::fs::write(p, serde_json::to_string_pretty(r)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Dies with the launcher: a child asks the kernel for `signal` when its parent exits.
fn die_with_parent(signal: i32) {
    // SAFETY: plain prctl.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, signal as libc::c_ulong, 0, 0, 0) };
}

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: i32) {
    SIGNAL.store(sig, Ordering::Relaxed);
    STOP.store(true, Ordering::Relaxed);
}

/// Whether SIGINT or SIGTERM arrived.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// SIGINT and SIGTERM set the stop flag (async-signal-safe: one atomic store).
pub fn catch_stop_signals() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: installs a handler that only stores to atomics.
        unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
    }
}

/// What the plant process does beside its run's configuration (its command line's own flags).
#[derive(Clone, Copy, Debug, Default)]
pub struct PlantOptions<'a> {
    /// Also wait for the recorder before starting.
    pub expect_recorder: bool,
    /// Write the end-of-run report here.
    pub report: Option<&'a Path>,
    /// Write the run's epoch (CLOCK_MONOTONIC ns of tick 0) here before the warm-up.
    pub epoch_file: Option<&'a Path>,
}

/// The domain a configuration names, in the user's domains' root.
fn config_domain(cfg: &RunConfig) -> Result<Domain> {
    domain_arg(cfg.domain.as_deref())
}

/// `cotransport plant`: creates the domain's services, publishes sample 0, waits for every
/// controller (and the recorder), then runs the hard loop. Its steps: set up (the services, the
/// remote robots' bridge, the loop), connect ([`wait_for_peers`]), the real-time helpers and the
/// plant's own real time, warm up, run, report.
pub fn plant_main(cfg: &RunConfig, opts: &PlantOptions<'_>) -> Result<ExitCode> {
    let PlantOptions { expect_recorder, report, epoch_file } = *opts;
    die_with_parent(libc::SIGKILL);
    catch_stop_signals();
    let domain = config_domain(cfg)?;
    let (mut lp, bridge) = set_up_plant(cfg, &domain)?;
    wait_for_peers(&lp, expect_recorder, cfg, &domain)?;
    lp.transport().update_connections();
    // The stall watch and the other cores' wakers are started before the plant pins itself:
    // their threads must be free to go to every core.
    let watch = start_stall_watch(cfg)?;
    let wakers = start_core_wakers(cfg, &domain);
    let req = cfg.placement.plant_request();
    let granted = apply_real_time(&req, "plant")?;
    if let Some(w) = &watch {
        lp = lp.with_stall_view(w.view());
    }
    let start = PlantLoop::<PlantPorts>::warm_up_start();
    if let Some(f) = epoch_file {
        // Before the warm-up: the launcher times its faults from the epoch.
        let epoch = start + WARMUP_ROUNDS as u64 * cfg.period_ns();
        std::fs::write(f, epoch.to_string()).with_context(|| format!("writing {}", f.display()))?;
    }
    let r = lp.warm_up_from(start, WARMUP_ROUNDS).run();
    drop(watch);
    drop(wakers);
    // The loop is over: give the bridges time to forward the last sample and its answer.
    let bridges = bridge.map(|b| {
        std::thread::sleep(Duration::from_millis(50));
        b.stop()
    });
    write_report(
        report,
        &ProcessReport {
            name: "plant".into(),
            pid: std::process::id(),
            rt: granted,
            rt_requested: req.fifo_priority.is_some(),
            plant: Some(r.clone()),
            controller: None,
            bridges: bridges.unwrap_or_default(),
            transport: TransportKind::Iceoryx2,
        },
    )?;
    Ok(if r.stopped { ExitCode::from(130) } else { ExitCode::SUCCESS })
}

/// The plant's set-up: its services, the remote robots' bridge, the status page and the loop,
/// with sample 0 published (what every controller sees while the plant waits for them).
fn set_up_plant<'a>(cfg: &RunConfig, domain: &Domain) -> Result<(PlantLoop<'a, PlantPorts>, Option<Bridge>)> {
    let (s, placement) = (&cfg.scenario, &cfg.placement);
    let mut ports = PlantPorts::create(domain, s.robots.len(), placement.record_depth(s.period_s))?;
    // The controllers on the plant's core are woken after the other cores' (module wake).
    ports.set_plant_core(placement.plant_core);
    let bridge = start_bridge(cfg, domain)?;
    let status =
        PlantStatus::create(domain).with_context(|| format!("creating {}", PlantStatus::path(domain).display()))?;
    let mut lp = PlantLoop::new(s.plant(), ports, s.safety_gate(), plant_loop_config(cfg), &STOP).with_status(status);
    lp.publish_initial();
    Ok((lp, bridge))
}

/// The remote robots' bridge, if the run has any: its threads start now, before real time is
/// applied, on the plant's core below its priority (Zenoh's own threads too), off the loop's
/// thread. An endpoint that cannot be listened on is the user's `--listen` (exit 2).
fn start_bridge(cfg: &RunConfig, domain: &Domain) -> Result<Option<Bridge>> {
    let placement = &cfg.placement;
    if placement.zenoh_robots.is_empty() {
        return Ok(None);
    }
    let listen = placement.listen_endpoints(domain);
    let wait = Duration::from_secs_f64(cfg.connect_timeout_s);
    let (prio, core) = (placement.controller_priority, placement.plant_core);
    let remote: Vec<usize> = placement.zenoh_robots.iter().map(|r| r.number()).collect();
    let b = Bridge::start(domain, &remote, &listen, wait, prio, core).map_err(|e| match e {
        TransportError::Middleware { middleware: net::MIDDLEWARE, .. } => anyhow::Error::new(ConfigError::value(
            "--listen",
            format!("{e} (listening on {}; is the address this host's, and the port free?)", listen.join(", ")),
        )),
        e => anyhow::Error::new(e),
    })?;
    Ok(Some(b))
}

/// The hard loop's configuration for `cfg`: its ticks and period, the overrun policy, the
/// longest wait for a stalled core, and which stall-watch slot watches the plant's core and each
/// robot's controller's.
fn plant_loop_config(cfg: &RunConfig) -> PlantLoopConfig {
    let (s, placement) = (&cfg.scenario, &cfg.placement);
    let mut config = PlantLoopConfig::new(s.ticks(), cfg.period_ns(), WARMUP_TICKS);
    config.overrun = placement.overrun;
    // Waiting for a stalled core never outlasts the controllers' patience with the plant.
    config.max_stall_wait_ns = config.max_stall_wait_ns.min((cfg.plant_timeout_s * 0.5e9) as u64);
    let watched = placement.watched_cores(s.robots.len());
    config.plant_slot = placement.plant_core.and_then(|c| watched.iter().position(|&w| w == c));
    config.controller_slots = cfg
        .robots()
        .map(|r| {
            let core = (!placement.over_zenoh(r)).then(|| placement.controller_core(r));
            core.and_then(|c| watched.iter().position(|&w| w == c))
        })
        .collect();
    config
}

/// Waits until every controller (and the recorder, if expected) has connected, for
/// `--connect-timeout`; names who did not.
fn wait_for_peers(
    lp: &PlantLoop<'_, PlantPorts>,
    expect_recorder: bool,
    cfg: &RunConfig,
    domain: &Domain,
) -> Result<()> {
    let started = Instant::now();
    let timeout = Duration::from_secs_f64(cfg.connect_timeout_s);
    loop {
        let missing = lp.transport().missing(expect_recorder);
        if missing.none() {
            return Ok(());
        }
        if STOP.load(Ordering::Relaxed) {
            bail!("stopped while waiting for the controllers");
        }
        if started.elapsed() > timeout {
            let mut what: Vec<String> = missing.controllers.iter().map(|r| format!("robot {r}'s controller")).collect();
            if missing.recorder {
                what.push("the recorder".into());
            }
            bail!(
                "{} did not connect to domain {} within {:.1} s (--connect-timeout)",
                what.join(", "),
                domain.id(),
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The stall watch, one priority above the plant on every core of the run, only under
/// SCHED_FIFO with the delay policy (at normal priority it would take the run's own load for
/// stalls); `None` when it cannot be above the run everywhere.
fn start_stall_watch(cfg: &RunConfig) -> Result<Option<StallWatch>> {
    let placement = &cfg.placement;
    let Some(p) = placement.plant_priority.filter(|_| placement.overrun == OverrunPolicy::Delay) else {
        return Ok(None);
    };
    let watched = placement.watched_cores(cfg.scenario.robots.len());
    let watch_cfg = StallWatchConfig::for_period(cfg.period_ns(), Some(p.saturating_add(1).min(99)));
    let w = StallWatch::start(&watched, watch_cfg).context("starting the stall watch")?;
    for m in &w.warnings {
        eprintln!("warning: plant: {m}");
    }
    // A watch that is not above the run everywhere would take its load for stalls.
    if w.warnings.is_empty() {
        Ok(Some(w))
    } else {
        eprintln!("warning: plant: the stall watch is off; only the plant's own stalls are seen");
        Ok(None)
    }
}

/// The wake-ups of the other cores' controllers are made on those cores (module
/// cotransport_runtime::wake), by a thread one priority above the controllers on each.
fn start_core_wakers(cfg: &RunConfig, domain: &Domain) -> Vec<CoreWaker> {
    let placement = &cfg.placement;
    let (Some(p), Some(plant_core)) = (placement.controller_priority, placement.plant_core) else {
        return Vec::new();
    };
    let mut cores: Vec<usize> = cfg
        .robots()
        .filter(|&r| !placement.over_zenoh(r))
        .map(|r| placement.controller_core(r))
        .filter(|&c| c != plant_core)
        .collect();
    cores.sort_unstable();
    cores.dedup();
    cores
        .into_iter()
        .filter_map(|c| {
            CoreWaker::start(domain, c, p.saturating_add(1).min(99))
                .inspect_err(|e| eprintln!("warning: plant: {e}; the plant wakes core {c}'s controllers itself"))
                .ok()
        })
        .collect()
}

/// A controller's ports: the loop is generic over [`ControllerTransport`]; this picks one.
enum Transport {
    Iceoryx2(Box<ControllerPorts>),
    Zenoh(Box<ZenohControllerPorts>),
}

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
pub fn run_controller<L: cotransport_controllers::ControlLaw + Clone>(
    cfg: &RunConfig,
    robot: RobotId,
    mut law: L,
    report: Option<&Path>,
    rejoin: bool,
) -> Result<ExitCode> {
    ignore_the_terminal();
    let domain = config_domain(cfg)?;
    let mut ports = open_controller_ports(cfg, &domain, robot, rejoin)?;
    let req = cfg.placement.controller_request(robot);
    let granted = apply_real_time(&req, &format!("controller {robot}"))?;
    let ctl = controller_config(cfg, robot);
    let plant_alive = plant_alive_check(&domain);
    let (r, transport) = match &mut ports {
        Transport::Iceoryx2(p) => {
            (controller_process::run(&mut law, p.as_mut(), &ctl, rejoin, plant_alive), TransportKind::Iceoryx2)
        }
        Transport::Zenoh(p) => {
            (controller_process::run(&mut law, p.as_mut(), &ctl, rejoin, plant_alive), TransportKind::Zenoh)
        }
    };
    drop(ports);
    let name = format!("controller {robot}");
    write_report(report, &ProcessReport::controller(format!("controller-{robot}"), granted, &req, &r, transport))?;
    controller_exit(&name, &r, cfg)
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
        Transport::Zenoh(Box::new(
            ZenohControllerPorts::open(domain, robot.number(), &[connect], wait, rejoin, &net)
                .map_err(controller_port_error)?,
        ))
    } else {
        let p = ControllerPorts::open(domain, robot.number(), wait, rejoin).map_err(controller_port_error)?;
        p.update_connections();
        Transport::Iceoryx2(Box::new(p))
    })
}

/// Pins and raises the calling process as `req` asks; says what it could not get.
fn apply_real_time(req: &RtRequest, who: &str) -> Result<RtGranted> {
    let granted = rt::apply(req)?;
    for w in &granted.warnings {
        eprintln!("warning: {who}: {w}");
    }
    Ok(granted)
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
    ignore_the_terminal();
    let s = &cfg.scenario;
    let domain = config_domain(cfg)?;
    let wait = Duration::from_secs_f64(cfg.connect_timeout_s);
    let mut ports = Vec::with_capacity(s.robots.len());
    for r in cfg.robots() {
        let p = ControllerPorts::open_as(&domain, r.number(), CENTRALIZED_CONTROLLER, wait, false)
            .map_err(controller_port_error)?;
        p.update_connections();
        ports.push(p);
    }
    let first = RobotId::new(1).expect("robot 1");
    let req = cfg.placement.controller_request(first);
    let granted = apply_real_time(&req, CENTRALIZED_CONTROLLER)?;
    // Every robot's slot in this core's wake group, before the first real wait.
    for p in ports.iter_mut() {
        let _ = cotransport_runtime::transport::ControllerTransport::wait_wake(p, Duration::ZERO);
    }
    let clocks = s.robots.iter().map(|r| r.clock).collect();
    let task = cotransport_controllers::CentralizedTask::new(s.centralized_law(), clocks)
        .counting_allocations_after(WARMUP_TICKS);
    let timing = LoopTiming { mode: Mode::Lockstep, drift: 0.0, ..LoopTiming::of(&controller_config(cfg, first)) };
    let mut lp = ControllerLoop::new(task, timing, cotransport_runtime::monotonic_ns());
    let ending = run_loop(&mut lp, ports.as_mut_slice(), plant_alive_check(&domain));
    let mut r = WakeTask::<[ControllerPorts]>::final_report(lp.task());
    r.ending = ending;
    drop(ports);
    let name = CENTRALIZED_CONTROLLER.to_string();
    write_report(report, &ProcessReport::controller(name, granted, &req, &r, TransportKind::Iceoryx2))?;
    controller_exit(CENTRALIZED_CONTROLLER, &r, cfg)
}

/// A process started by hand (not by a launcher, which passes `--report` and cleans up after
/// the run) that leaves its domain last removes the domain's files.
pub fn leave_domain(cfg: &RunConfig, launched: bool) {
    if let (false, Some(d)) = (launched, cfg.domain.as_deref().and_then(|id| Domain::named(id).ok())) {
        cotransport_runtime::ipc::remove_if_unused(&d);
    }
}

/// `cotransport record`: records the run of `cfg` into `out`, staging its large files in
/// `stage` if given.
pub fn record_main(cfg: &RunConfig, out: &Path, stage: Option<&Path>, instance: u32) -> Result<ExitCode> {
    // The launcher's death (SIGTERM from the kernel, or a new parent) and a SIGTERM of its own
    // stop the recorder cleanly once it records: it records what it holds and finishes its
    // files. (While it connects, SIGTERM ends it at once: there is nothing to finish.)
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    die_with_parent(libc::SIGTERM);
    // SAFETY: setting a signal disposition; the recorder ends with the run, not the terminal.
    unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
    let connected = || {
        catch_stop_signals();
        // SAFETY: as above (catching SIGINT too would let the terminal's Ctrl-C stop it), and
        // SIGHUP stops it cleanly too: the kernel sends it (then SIGCONT) to a stopped
        // recorder whose launcher died, its process group orphaned.
        unsafe {
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            libc::signal(libc::SIGHUP, on_signal as *const () as libc::sighandler_t);
        }
    };
    let stop = move || {
        // SAFETY: getppid has no preconditions.
        if unsafe { libc::getppid() } != parent {
            Some(Stop::Orphaned)
        } else {
            stop_requested().then_some(Stop::Asked)
        }
    };
    let (s, placement) = (&cfg.scenario, &cfg.placement);
    let domain = config_domain(cfg)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    recorder_priority(placement)?;
    let recorded = record(&RecorderOptions {
        domain: &domain,
        dir: out,
        stage,
        instance,
        scenario: s,
        mode: placement.mode.name(),
        connect_wait: Duration::from_secs_f64(cfg.connect_timeout_s),
        plant_timeout: Duration::from_secs_f64(cfg.plant_timeout_s.max(3.0)),
        connected: &connected,
        stop: &stop,
        foxglove: placement.foxglove,
    });
    match recorded {
        Ok(_) => Ok(ExitCode::SUCCESS),
        Err(e) => match e.downcast::<TransportError>() {
            Ok(t @ TransportError::NoPlant { .. }) => Err(anyhow::Error::new(ConfigError::Wiring(t))),
            Ok(t) => Err(anyhow::Error::new(t)),
            Err(e) => Err(e),
        },
    }
}

/// The recorder's priority: normal scheduling at the highest share (nice −20), so that a loaded
/// machine's normal-priority programs cannot starve it and it stays below the kernel's own
/// softirq and I/O threads, which a SCHED_FIFO recorder starved (docs/RUNTIME.md, "Real time and
/// placement"); SCHED_FIFO only when `--recorder-priority` asks.
fn recorder_priority(placement: &Placement) -> Result<()> {
    if placement.recorder_priority.is_some() {
        let req =
            RtRequest { core: None, fifo_priority: placement.recorder_priority, lock_memory: false, require: false };
        apply_real_time(&req, "recorder")?;
        return Ok(());
    }
    // SAFETY: plain system call on this process.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, RECORDER_NICE) } != 0 {
        eprintln!(
            "warning: recorder: nice {RECORDER_NICE} refused ({}); normal priority",
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// The domain of `--domain`, in the user's domains' root (created private, checked to be
/// theirs, before iceoryx2 uses it).
pub fn domain_arg(id: Option<&str>) -> Result<Domain> {
    let d = match id {
        Some(d) => Domain::named(d).map_err(|e| ConfigError::Domain(e.to_string()))?,
        None => bail!(ConfigError::Domain("--domain D is required".into())),
    };
    cotransport_runtime::domain::DomainsRoot::current().ensure()?;
    Ok(d)
}

/// Largest estimated size of the staged files (bytes) for which the recorder stages in RAM.
pub const STAGE_LIMIT_BYTES: f64 = 1024.0 * 1024.0 * 1024.0;

/// Where the recorder stages its large files: the user's `/dev/shm/cotransport-stage-<uid>/<domain>`
/// ([`Domain::stage_dir`]) when the run is small enough to keep in RAM (about 0.7 kB per robot
/// and tick), else nowhere.
pub(crate) fn staging_dir(s: &Scenario, domain: &Domain, disabled: bool) -> Option<PathBuf> {
    let estimate = s.ticks() as f64 * (300.0 + 700.0 * s.robots.len() as f64);
    if disabled || estimate > STAGE_LIMIT_BYTES || !Path::new(cotransport_runtime::domain::SHM_DIR).is_dir() {
        if !disabled && estimate > STAGE_LIMIT_BYTES {
            eprintln!(
                "note: the recording (~{:.1} GB) is written straight to disk; on a VM this can stall the real-time core",
                estimate / 1e9
            );
        }
        return None;
    }
    Some(domain.stage_dir())
}

/// What a run of `s` needs in `/dev/shm` [bytes]: the domain's services at `placement`'s
/// record buffer, and the staged recording when `staged` (its estimate, as [`staging_dir`]).
pub fn shm_need(s: &Scenario, placement: &Placement, staged: bool) -> (u64, u64) {
    let services = cotransport_runtime::ipc::shm_bytes(s.robots.len(), placement.record_depth(s.period_s));
    let stage = if staged { (s.ticks() as f64 * (300.0 + 700.0 * s.robots.len() as f64)) as u64 } else { 0 };
    (services, stage)
}

/// Free bytes in the file system of `path` (`statvfs`), `None` if it cannot be asked.
pub fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a valid C string and a statvfs to fill.
    (unsafe { libc::statvfs(c.as_ptr(), &mut st) } == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// Before anything starts: refuses (a usage error, exit 2) a run whose shared memory and staged
/// recording would not fit in `/dev/shm` — a process would die of SIGBUS mid-run.
pub fn shm_preflight(s: &Scenario, placement: &Placement, staged: bool) -> Result<()> {
    let shm = Path::new(cotransport_runtime::domain::SHM_DIR);
    let Some(free) = free_bytes(shm) else { return Ok(()) };
    let (services, stage) = shm_need(s, placement, staged);
    // A margin for iceoryx2's management segments and the page rounding of each segment.
    let need = (services + stage) + (services + stage) / 10 + 4 * 1024 * 1024;
    if need > free {
        let mb = |b: u64| b as f64 / (1024.0 * 1024.0);
        bail!(ConfigError::Resources(format!(
            "{} has {:.1} MiB free, and this run needs about {:.1} MiB there ({:.1} MiB for the domain's services with \
             --record-buffer {} s, {:.1} MiB for the staged recording): free space in {0}, or shorten --record-buffer \
             or --duration, or write the recording straight to disk with --no-stage",
            shm.display(),
            mb(free),
            mb(need),
            mb(services),
            placement.record_buffer_s,
            mb(stage)
        )));
    }
    Ok(())
}

/// The processes' end-of-run reports in a run directory.
pub fn read_reports(dir: &Path) -> Vec<ProcessReport> {
    let mut v: Vec<ProcessReport> = std::fs::read_dir(dir.join("processes"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .filter_map(|t| serde_json::from_str(&t).ok())
        .collect();
    v.sort_by(|a, b| a.name.cmp(&b.name));
    v
}

/// The run directory's process reports, keyed for tests.
pub fn report_path(dir: &Path, name: &str) -> PathBuf {
    dir.join("processes").join(format!("{name}.json"))
}
