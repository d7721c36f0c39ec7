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
    self as controller_process, ControllerConfig, ControllerReport, Ending, Mode, TimeSource,
};
use cotransport_plant::{OverrunPolicy, PlantLoop, PlantLoopConfig, PlantReport};
use cotransport_runtime::ipc::{ControllerPorts, PlantPorts, TransportError};
use cotransport_runtime::net::{self, Bridge, BridgeReport, TransportKind, ZenohControllerPorts};
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::stall::{StallWatch, StallWatchConfig};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::wake::CoreWaker;
use cotransport_runtime::{Domain, MAX_RT_ROBOTS};
use serde::{Deserialize, Serialize};

use crate::cli::{prepare, RuntimeArgs, ScenarioArgs, UsageError};
use crate::recorder::{record, RecorderOptions, Stop};
use crate::scenario::{LawKind, RunMode, Scenario, TimeMode};

/// The recorder's niceness by default: normal scheduling with the largest share, so that a
/// loaded machine's programs (nice 0) cannot starve it (measured: at 64 robots under
/// `stress-ng --cpu 2` it recorded 1 458 of 8 000 ticks at nice 0). Not SCHED_FIFO by default
/// (`--recorder-priority` still asks for it): a real-time recorder busy on a core starves the
/// kernel's softirq threads, and with controllers over Zenoh in network namespaces (veth
/// packets are processed there) every robot's answers stalled for 3–35 ms in bursts.
pub const RECORDER_NICE: i32 = -20;

/// Ticks (and answered samples) before the allocation counters' baselines are taken.
pub const WARMUP_TICKS: u64 = 100;
/// Warm-up exchanges (one per period) between the start barrier and tick 0.
pub const WARMUP_ROUNDS: u32 = 200;

/// Where and how the real-time processes run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Plant core.
    pub plant_core: Option<usize>,
    /// Controller cores, assigned round-robin.
    pub controller_cores: Vec<usize>,
    /// Plant SCHED_FIFO priority (`None`: normal scheduling).
    pub plant_priority: Option<u8>,
    /// Controller SCHED_FIFO priority.
    pub controller_priority: Option<u8>,
    /// Recorder SCHED_FIFO priority (unpinned: measured, pinning it to the other core made
    /// more late commands at 64 robots).
    #[serde(default)]
    pub recorder_priority: Option<u8>,
    /// Fail instead of warning when real time is refused.
    pub require: bool,
    /// Wake-up mode.
    pub mode: RunMode,
    /// Time source.
    pub time: TimeMode,
    /// Robots (1-based) whose controllers talk Zenoh, bridged in the plant's process.
    #[serde(default)]
    pub zenoh_robots: Vec<usize>,
    /// The plant's Zenoh endpoints (empty: [`net::default_endpoint`]).
    #[serde(default)]
    pub listen: Vec<String>,
    /// The endpoint Zenoh controllers connect to, `{robot}` replaced (none: the plant's first).
    #[serde(default)]
    pub connect: Option<String>,
    /// What the plant does when a tick cannot start on time (docs/DESIGN.md, "Stalls are the
    /// machine's").
    #[serde(default)]
    pub overrun: OverrunPolicy,
    /// How long the recorder may fall behind and lose nothing [s] (`--record-buffer`).
    #[serde(default = "default_record_buffer")]
    pub record_buffer_s: f64,
}

fn default_record_buffer() -> f64 {
    cotransport_runtime::ipc::RECORD_BUFFER_S
}

/// The plant's default core: the last one (the launcher and the recorder, unpinned, get the
/// others).
pub fn default_core() -> usize {
    rt::cores().saturating_sub(1)
}

/// Up to this many robots, the controllers share the plant's core by default.
pub const SAME_CORE_ROBOTS: usize = 8;

/// The controllers' default cores, chosen by measurement on this 2-vCPU VM after the futex
/// wake-up (docs/BENCHMARKS.md, "Placement"; `scripts/study/placement.sh`): up to 8 robots
/// all real-time processes on the plant's core (a wake-up on the other, idle vCPU costs more
/// than queueing behind the plant: round trip p99 32 µs against 69 µs for 3 robots, 88 µs
/// against 130 µs for 8); with more, spread over every core (p50 76 µs against 99 µs for 16
/// robots, 93 µs against 133 µs for 32, 174 µs against 351 µs and 136 late commands against
/// 1 461 for 64).
pub fn default_controller_cores(robots: usize) -> Vec<usize> {
    if robots <= SAME_CORE_ROBOTS {
        vec![default_core()]
    } else {
        (0..rt::cores()).collect()
    }
}

impl Placement {
    /// The scenario's `[runtime]` table with the flags on top; checked against the machine.
    pub fn resolve(s: &Scenario, a: &RuntimeArgs) -> Result<Self> {
        let r = &s.runtime;
        let fifo = !a.no_rt;
        let p = Placement {
            plant_core: a.plant_core.or(r.plant_core).or(Some(default_core())),
            controller_cores: a
                .controller_cores
                .clone()
                .or_else(|| r.controller_cores.clone())
                .unwrap_or_else(|| default_controller_cores(s.robots.len())),
            plant_priority: fifo.then(|| a.plant_priority.or(r.plant_priority).unwrap_or(80)),
            controller_priority: fifo.then(|| a.controller_priority.or(r.controller_priority).unwrap_or(79)),
            recorder_priority: fifo.then_some(a.recorder_priority).flatten().filter(|&p| p > 0),
            require: a.require_rt,
            mode: a.mode.or(r.mode).unwrap_or_default(),
            time: a.time.or(r.time).unwrap_or_default(),
            zenoh_robots: Self::zenoh_robots(s, a)?,
            listen: a.listen.clone().or_else(|| r.listen.clone()).unwrap_or_default(),
            connect: a.connect.clone().or_else(|| r.connect.clone()),
            overrun: a.overrun.unwrap_or_default(),
            record_buffer_s: a.record_buffer.unwrap_or(cotransport_runtime::ipc::RECORD_BUFFER_S),
        };
        if !(p.record_buffer_s.is_finite() && p.record_buffer_s > 0.0 && p.record_buffer_s <= 60.0) {
            bail!(UsageError(format!(
                "--record-buffer {}: give the seconds the recorder may fall behind, more than 0 and at most 60",
                p.record_buffer_s
            )));
        }
        for e in &p.listen {
            net::check_endpoint(e).map_err(|m| UsageError(format!("--listen: {m}")))?;
        }
        if let Some(c) = &p.connect {
            net::check_endpoint(&c.replace("{robot}", "1")).map_err(|m| UsageError(format!("--connect: {m}")))?;
        }
        for (what, core) in std::iter::once(("--plant-core", p.plant_core))
            .chain(p.controller_cores.iter().map(|c| ("--controller-cores", Some(*c))))
        {
            rt::check(&RtRequest { core, ..Default::default() }).map_err(|e| UsageError(format!("{what}: {e}")))?;
        }
        for (what, prio) in [
            ("--plant-priority", p.plant_priority),
            ("--controller-priority", p.controller_priority),
            ("--recorder-priority", p.recorder_priority),
        ] {
            rt::check(&RtRequest { fifo_priority: prio, ..Default::default() })
                .map_err(|e| UsageError(format!("{what}: {e}")))?;
        }
        if let (Some(rec), Some(c)) = (p.recorder_priority, p.controller_priority) {
            if rec + 1 >= c {
                bail!(UsageError(format!(
                    "--recorder-priority {rec} must be below the controllers' {c} and their network path's {}: it must never delay a loop",
                    c.saturating_sub(1)
                )));
            }
        }
        Ok(p)
    }

    /// Robots over Zenoh: `--zenoh-robots` (or the scenario's), else every robot with
    /// `--transport zenoh`, else none.
    fn zenoh_robots(s: &Scenario, a: &RuntimeArgs) -> Result<Vec<usize>> {
        let r = &s.runtime;
        let n = s.robots.len();
        let transport = a.transport.or(r.transport).unwrap_or_default();
        let list = match a.zenoh_robots.clone().or_else(|| r.zenoh_robots.clone()) {
            Some(l) => l,
            None if transport == TransportKind::Zenoh => (1..=n).collect(),
            None => Vec::new(),
        };
        if transport == TransportKind::Iceoryx2 && a.transport.is_some() && !list.is_empty() {
            bail!(UsageError("--transport iceoryx2 and --zenoh-robots contradict each other: drop one".into()));
        }
        for (i, &robot) in list.iter().enumerate() {
            if !(1..=n).contains(&robot) {
                bail!(UsageError(format!("--zenoh-robots {robot}: out of range, this scenario has robots 1 to {n}")));
            }
            if list[..i].contains(&robot) {
                bail!(UsageError(format!("--zenoh-robots: robot {robot} is listed twice")));
            }
        }
        Ok(list)
    }

    /// Whether robot `robot`'s controller talks Zenoh.
    pub fn over_zenoh(&self, robot: usize) -> bool {
        self.zenoh_robots.contains(&robot)
    }

    /// The plant's Zenoh endpoints in `domain`.
    pub fn listen_endpoints(&self, domain: &Domain) -> Vec<String> {
        if self.listen.is_empty() {
            vec![net::default_endpoint(domain)]
        } else {
            self.listen.clone()
        }
    }

    /// The endpoint robot `robot`'s Zenoh controller connects to.
    pub fn connect_endpoint(&self, domain: &Domain, robot: usize) -> String {
        match &self.connect {
            Some(c) => c.replace("{robot}", &robot.to_string()),
            None => self.listen_endpoints(domain).swap_remove(0),
        }
    }

    fn plant_request(&self) -> RtRequest {
        RtRequest {
            core: self.plant_core,
            fifo_priority: self.plant_priority,
            lock_memory: true,
            require: self.require,
        }
    }

    /// Robot `robot`'s (1-based) controller core.
    pub fn controller_core(&self, robot: usize) -> usize {
        self.controller_cores[(robot - 1) % self.controller_cores.len()]
    }

    /// The cores the stall watch covers: the plant's and every local controller's.
    pub fn watched_cores(&self, robots: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self.plant_core.into_iter().collect();
        for r in (1..=robots).filter(|r| !self.over_zenoh(*r)) {
            let c = self.controller_core(r);
            if !v.contains(&c) {
                v.push(c);
            }
        }
        v
    }

    fn controller_request(&self, robot: usize) -> RtRequest {
        RtRequest {
            core: Some(self.controller_core(robot)),
            fifo_priority: self.controller_priority,
            lock_memory: true,
            require: self.require,
        }
    }

    /// The flags that reproduce this placement in a child process.
    pub(crate) fn args(&self) -> Vec<String> {
        let mut v = vec![
            "--mode".into(),
            self.mode.name().into(),
            "--time".into(),
            match self.time {
                TimeMode::Sample => "sample".into(),
                TimeMode::Wall => "wall".into(),
            },
            "--controller-cores".into(),
            self.controller_cores.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(","),
        ];
        if let Some(c) = self.plant_core {
            v.extend(["--plant-core".into(), c.to_string()]);
        }
        match (self.plant_priority, self.controller_priority) {
            (Some(p), Some(c)) => {
                v.extend(["--plant-priority".into(), p.to_string(), "--controller-priority".into(), c.to_string()])
            }
            _ => v.push("--no-rt".into()),
        }
        if let Some(r) = self.recorder_priority {
            v.extend(["--recorder-priority".into(), r.to_string()]);
        }
        if self.require {
            v.push("--require-rt".into());
        }
        if !self.zenoh_robots.is_empty() {
            v.extend([
                "--zenoh-robots".into(),
                self.zenoh_robots.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(","),
            ]);
        }
        if !self.listen.is_empty() {
            v.extend(["--listen".into(), self.listen.join(",")]);
        }
        if let Some(c) = &self.connect {
            v.extend(["--connect".into(), c.clone()]);
        }
        v.extend(["--overrun".into(), self.overrun.name().into()]);
        v.extend(["--record-buffer".into(), self.record_buffer_s.to_string()]);
        v
    }

    /// The depth of the recorder's buffers and of every service's history, in samples.
    pub fn record_depth(&self, period_s: f64) -> usize {
        cotransport_runtime::ipc::record_depth(self.record_buffer_s, period_s)
    }
}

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
pub(crate) fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// SIGINT and SIGTERM set the stop flag (async-signal-safe: one atomic store).
pub(crate) fn catch_stop_signals() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: installs a handler that only stores to atomics.
        unsafe { libc::signal(sig, on_signal as *const () as libc::sighandler_t) };
    }
}

/// `cotransport plant`: creates the domain's services, publishes sample 0, waits for every
/// controller (and the recorder), then runs the hard loop.
pub fn plant_main(
    sa: &ScenarioArgs,
    ra: &RuntimeArgs,
    expect_recorder: bool,
    report: Option<&Path>,
    epoch_file: Option<&Path>,
) -> Result<ExitCode> {
    die_with_parent(libc::SIGKILL);
    catch_stop_signals();
    let s = prepare(sa)?;
    check_runtime_scenario(&s)?;
    let placement = Placement::resolve(&s, ra)?;
    let domain = domain_arg(ra)?;
    let mut ports = PlantPorts::create(&domain, s.robots.len(), placement.record_depth(s.period_s))?;
    // The controllers on the plant's core are woken after the other cores' (module wake).
    ports.set_plant_core(placement.plant_core);
    // Remote robots: their bridge threads start now, before real time is applied, on the
    // plant's core below its priority (Zenoh's own threads too), off the loop's thread.
    let bridge = if placement.zenoh_robots.is_empty() {
        None
    } else {
        let listen = placement.listen_endpoints(&domain);
        let wait = Duration::from_secs_f64(ra.connect_timeout);
        let (prio, core) = (placement.controller_priority, placement.plant_core);
        let b = Bridge::start(&domain, &placement.zenoh_robots, &listen, wait, prio, core).map_err(|e| match e {
            TransportError::Zenoh { .. } => anyhow::Error::new(UsageError(format!(
                "{e} (listening on {}; is the address this host's, and the port free? --listen)",
                listen.join(", ")
            ))),
            e => anyhow::Error::new(e),
        })?;
        Some(b)
    };
    let period_ns = (s.period_s * 1e9).round() as u64;
    let mut config = PlantLoopConfig::new(s.ticks(), period_ns, WARMUP_TICKS);
    config.overrun = placement.overrun;
    // Waiting for a stalled core never outlasts the controllers' patience with the plant.
    config.max_stall_wait_ns = config.max_stall_wait_ns.min((ra.plant_timeout * 0.5e9) as u64);
    let watched = placement.watched_cores(s.robots.len());
    config.plant_slot = placement.plant_core.and_then(|c| watched.iter().position(|&w| w == c));
    config.controller_slots = (1..=s.robots.len())
        .map(|r| {
            let core = (!placement.over_zenoh(r)).then(|| placement.controller_core(r));
            core.and_then(|c| watched.iter().position(|&w| w == c))
        })
        .collect();
    let status =
        PlantStatus::create(&domain).with_context(|| format!("creating {}", PlantStatus::path(&domain).display()))?;
    let mut lp = PlantLoop::new(s.plant(), ports, s.safety_gate(), config.clone(), &STOP).with_status(status);
    lp.publish_initial();
    let started = Instant::now();
    let timeout = Duration::from_secs_f64(ra.connect_timeout);
    loop {
        let missing = lp.transport().missing(expect_recorder);
        if missing.none() {
            break;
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
    lp.transport().update_connections();
    // The stall watch, one priority above the plant on every core of the run (only under
    // SCHED_FIFO: at normal priority it would take the run's own load for stalls). Started
    // before the plant pins itself: its threads must be free to go to every core.
    let watch = match placement.plant_priority {
        Some(p) if placement.overrun == OverrunPolicy::Delay => {
            let cfg = StallWatchConfig::for_period(period_ns, Some(p.saturating_add(1).min(99)));
            let w = StallWatch::start(&watched, cfg).context("starting the stall watch")?;
            for m in &w.warnings {
                eprintln!("warning: plant: {m}");
            }
            // A watch that is not above the run everywhere would take its load for stalls.
            if w.warnings.is_empty() {
                Some(w)
            } else {
                eprintln!("warning: plant: the stall watch is off; only the plant's own stalls are seen");
                None
            }
        }
        _ => None,
    };
    // The wake-ups of the other cores' controllers are made on those cores (module
    // cotransport_runtime::wake), by a thread one priority above the controllers: started,
    // like the watch, before the plant pins itself.
    let wakers: Vec<CoreWaker> = match (placement.controller_priority, placement.plant_core) {
        (Some(p), Some(plant_core)) => {
            let mut cores: Vec<usize> = (1..=s.robots.len())
                .filter(|&r| !placement.over_zenoh(r))
                .map(|r| placement.controller_core(r))
                .filter(|&c| c != plant_core)
                .collect();
            cores.sort_unstable();
            cores.dedup();
            cores
                .into_iter()
                .filter_map(|c| {
                    CoreWaker::start(&domain, c, p.saturating_add(1).min(99))
                        .inspect_err(|e| {
                            eprintln!("warning: plant: {e}; the plant wakes core {c}'s controllers itself")
                        })
                        .ok()
                })
                .collect()
        }
        _ => Vec::new(),
    };
    let req = placement.plant_request();
    let granted = rt::apply(&req)?;
    for w in &granted.warnings {
        eprintln!("warning: plant: {w}");
    }
    if let Some(w) = &watch {
        lp = lp.with_stall_view(w.view());
    }
    let start = PlantLoop::<PlantPorts>::warm_up_start();
    let epoch = start + WARMUP_ROUNDS as u64 * config.period_ns;
    if let Some(f) = epoch_file {
        // Before the warm-up: the launcher times its faults from the epoch.
        std::fs::write(f, epoch.to_string()).with_context(|| format!("writing {}", f.display()))?;
    }
    let epoch = lp.warm_up_from(start, WARMUP_ROUNDS);
    let r = lp.run(epoch);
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

/// A controller's ports: the loop is generic over [`ControllerTransport`]; this picks one.
enum Transport {
    Iceoryx2(Box<ControllerPorts>),
    Zenoh(Box<ZenohControllerPorts>),
}

/// `cotransport controller`: one robot's controller process.
pub fn controller_main(
    sa: &ScenarioArgs,
    ra: &RuntimeArgs,
    robot: usize,
    report: Option<&Path>,
    rejoin: bool,
) -> Result<ExitCode> {
    die_with_parent(libc::SIGKILL);
    // The launcher stops controllers through the plant's stop flag; ignore the terminal's.
    // SAFETY: setting a signal disposition.
    unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
    let s = prepare(sa)?;
    check_runtime_scenario(&s)?;
    let n = s.robots.len();
    if !(1..=n).contains(&robot) {
        bail!(UsageError(format!("--robot {robot}: out of range, this scenario has robots 1 to {n}")));
    }
    let placement = Placement::resolve(&s, ra)?;
    let domain = domain_arg(ra)?;
    let mut law = s.robot_law(robot - 1).expect("checked: per-robot law");
    let usage = |e: TransportError| match e {
        e @ (TransportError::SecondPublisher { .. } | TransportError::NoPlant { .. }) => {
            anyhow::Error::new(UsageError(e.to_string()))
        }
        e => anyhow::Error::new(e),
    };
    let wait = Duration::from_secs_f64(ra.connect_timeout);
    let mut ports = if placement.over_zenoh(robot) {
        // Before real time: Zenoh's threads start on the controller's core, one priority below
        // its loop.
        let connect = placement.connect_endpoint(&domain, robot);
        let net = net::network_request(&placement.controller_request(robot));
        Transport::Zenoh(Box::new(
            ZenohControllerPorts::open(&domain, robot, &[connect], wait, rejoin, &net).map_err(usage)?,
        ))
    } else {
        let p = ControllerPorts::open(&domain, robot, wait, rejoin).map_err(usage)?;
        p.update_connections();
        Transport::Iceoryx2(Box::new(p))
    };
    let req = placement.controller_request(robot);
    let granted = rt::apply(&req)?;
    for w in &granted.warnings {
        eprintln!("warning: controller {robot}: {w}");
    }
    let period_ns = (s.period_s * 1e9).round() as u64;
    let cfg = ControllerConfig {
        robot: robot as u32,
        mode: match placement.mode {
            RunMode::Lockstep => Mode::Lockstep,
            RunMode::Free => Mode::Free { phase_ns: period_ns / 2 },
        },
        time: match placement.time {
            TimeMode::Sample => TimeSource::Sample,
            TimeMode::Wall => TimeSource::Wall,
        },
        clock: s.robots[robot - 1].clock,
        period_ns,
        plant_timeout: Duration::from_secs_f64(ra.plant_timeout),
        start_timeout: wait,
        warmup: WARMUP_TICKS,
        faults: crate::faults::controller_plan(&s.faults, robot, s.period_s),
    };
    // A paused plant is waited for; only a gone one ends the controller (on this host: its
    // status page names its pid; a remote controller has no page and goes by the timeout).
    let mut status: Option<PlantStatus> = None;
    let plant_alive = || {
        if status.is_none() {
            status = PlantStatus::open(&domain);
        }
        status.as_ref().is_some_and(PlantStatus::plant_alive)
    };
    let r = match &mut ports {
        Transport::Iceoryx2(p) => controller_process::run(&mut law, p.as_mut(), &cfg, rejoin, plant_alive),
        Transport::Zenoh(p) => controller_process::run(&mut law, p.as_mut(), &cfg, rejoin, plant_alive),
    };
    let transport = match &ports {
        Transport::Iceoryx2(_) => TransportKind::Iceoryx2,
        Transport::Zenoh(_) => TransportKind::Zenoh,
    };
    drop(ports);
    write_report(
        report,
        &ProcessReport {
            name: format!("controller-{robot}"),
            pid: std::process::id(),
            rt: granted,
            rt_requested: req.fifo_priority.is_some(),
            plant: None,
            controller: Some(r.clone()),
            bridges: Vec::new(),
            transport,
        },
    )?;
    if r.foreign > 0 {
        bail!("controller {robot} received {} samples of other robots: the wiring is broken", r.foreign);
    }
    Ok(match r.ending {
        Ending::Last | Ending::Stopped => ExitCode::SUCCESS,
        Ending::PlantLost => {
            eprintln!("controller {robot}: no sample for {} s: the plant is gone", ra.plant_timeout);
            ExitCode::from(3)
        }
    })
}

/// A process started by hand (not by a launcher, which passes `--report` and cleans up after
/// the run) that leaves its domain last removes the domain's files.
pub fn leave_domain(ra: &RuntimeArgs, launched: bool) {
    if let (false, Some(d)) = (launched, ra.domain.as_deref().and_then(|id| Domain::named(id).ok())) {
        cotransport_runtime::ipc::remove_if_unused(&d);
    }
}

/// `cotransport record`.
pub fn record_main(
    sa: &ScenarioArgs,
    ra: &RuntimeArgs,
    out: &Path,
    stage: Option<&Path>,
    instance: u32,
) -> Result<ExitCode> {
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
    let s = prepare(sa)?;
    let placement = Placement::resolve(&s, ra)?;
    let domain = domain_arg(ra)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Normal scheduling at the highest share (nice −20): a loaded machine's normal-priority
    // programs cannot starve it, and it stays below the kernel's own softirq and I/O threads,
    // which a SCHED_FIFO recorder starved (docs/RUNTIME.md, "Real time and placement").
    // SAFETY: plain system call on this process.
    if placement.recorder_priority.is_none() && unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, RECORDER_NICE) } != 0
    {
        eprintln!(
            "warning: recorder: nice {RECORDER_NICE} refused ({}); normal priority",
            std::io::Error::last_os_error()
        );
    }
    if placement.recorder_priority.is_some() {
        let req =
            RtRequest { core: None, fifo_priority: placement.recorder_priority, lock_memory: false, require: false };
        for w in rt::apply(&req)?.warnings {
            eprintln!("warning: recorder: {w}");
        }
    }
    let recorded = record(&RecorderOptions {
        domain: &domain,
        dir: out,
        stage,
        instance,
        scenario: &s,
        mode: placement.mode.name(),
        connect_wait: Duration::from_secs_f64(ra.connect_timeout),
        plant_timeout: Duration::from_secs_f64(ra.plant_timeout.max(3.0)),
        connected: &connected,
        stop: &stop,
    });
    match recorded {
        Ok(_) => Ok(ExitCode::SUCCESS),
        Err(e)
            if e.downcast_ref::<cotransport_runtime::ipc::TransportError>()
                .is_some_and(|t| matches!(t, cotransport_runtime::ipc::TransportError::NoPlant { .. })) =>
        {
            Err(anyhow::Error::new(UsageError(e.to_string())))
        }
        Err(e) => Err(e),
    }
}

/// The domain of `--domain`, in the user's domains' root (created private, checked to be
/// theirs, before iceoryx2 uses it).
fn domain_arg(ra: &RuntimeArgs) -> Result<Domain> {
    let d = match &ra.domain {
        Some(d) => Domain::named(d).map_err(|e| UsageError(e.to_string()))?,
        None => bail!(UsageError("--domain D is required".into())),
    };
    cotransport_runtime::domain::DomainsRoot::current().ensure()?;
    Ok(d)
}

pub(crate) fn check_runtime_scenario(s: &Scenario) -> Result<()> {
    if s.robots.len() > MAX_RT_ROBOTS {
        bail!(UsageError(format!(
            "{} robots: a real-time domain carries at most {MAX_RT_ROBOTS} (one process each); use `cotransport sim` for more",
            s.robots.len()
        )));
    }
    if s.law == LawKind::Centralized {
        bail!(UsageError(
            "law = \"centralized\" is one controller that sees every robot; the real-time runtime runs one isolated process per robot. Run the centralized baseline with `cotransport sim`".into()
        ));
    }
    Ok(())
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
        bail!(UsageError(format!(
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
