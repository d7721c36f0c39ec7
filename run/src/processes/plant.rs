//! The plant process (`cotransport plant`): its steps in the types ([`Lifecycle`],
//! docs/DESIGN.md, "The lifecycle"). Set up: the domain's services, the remote robots' bridge,
//! the status page and the loop, sample 0 published. Connect: every controller and the recorder,
//! then the services' connections. Warm up: the stall watch and the other cores' wakers, the
//! plant's own real time, then the warm-up rounds on the grid the ticks continue. Run: the hard
//! loop. Report: the plant's report, the bridges'.

use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use cotransport_hardware::Hardware;
use cotransport_plant::{OverrunPolicy, PlantLoop, PlantLoopConfig, PlantReport, WarmPlant};
use cotransport_runtime::ipc::{PlantPorts, TransportError};
use cotransport_runtime::net::{self, Bridge, BridgeReport, TransportKind};
use cotransport_runtime::rt::{RtGranted, RtRequest};
use cotransport_runtime::stall::{StallWatch, StallWatchConfig};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::wake::CoreWaker;
use cotransport_runtime::Domain;
use cotransport_scenario::ConfigError;

use super::{apply_real_time, catch_stop_signals, config_domain, die_with_parent, write_report, ProcessReport, STOP};
use crate::config::{RunConfig, WARMUP_ROUNDS, WARMUP_TICKS};
use crate::lifecycle::{run_process, Lifecycle};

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

/// `cotransport plant`: the plant process with the built-in model ([`plant_main_with`]).
pub fn plant_main(cfg: &RunConfig, opts: &PlantOptions<'_>) -> Result<ExitCode> {
    plant_main_with(cfg, opts, |cfg: &RunConfig| Ok(cfg.scenario.plant()))
}

/// The plant process over the hardware `make_hardware` builds for `cfg` (the built-in model,
/// or a plant program's own: module [`crate::plant_program`]): creates the domain's services,
/// publishes sample 0, waits for every controller (and the recorder), then runs the hard loop
/// ([`PlantProcess`]'s steps).
pub fn plant_main_with<H, F>(cfg: &RunConfig, opts: &PlantOptions<'_>, make_hardware: F) -> Result<ExitCode>
where
    H: Hardware,
    F: FnOnce(&RunConfig) -> Result<H>,
{
    run_process(PlantProcess { cfg, opts: *opts, make_hardware, hardware: std::marker::PhantomData })
}

/// The plant process of the run `cfg`, over the hardware `make_hardware` builds.
pub struct PlantProcess<'a, H, F> {
    cfg: &'a RunConfig,
    opts: PlantOptions<'a>,
    make_hardware: F,
    hardware: std::marker::PhantomData<fn() -> H>,
}

/// The plant set up: its loop over the domain's services, sample 0 published; the bridge.
pub struct PlantSetUp<'a, H: Hardware> {
    cfg: &'a RunConfig,
    opts: PlantOptions<'a>,
    domain: Domain,
    lp: PlantLoop<'static, PlantPorts, H>,
    bridge: Option<Bridge>,
}

/// The plant with every peer connected.
pub struct PlantConnected<'a, H: Hardware>(PlantSetUp<'a, H>);

/// The plant warmed up, in real time, with its helpers running.
pub struct PlantReady<'a, H: Hardware> {
    opts: PlantOptions<'a>,
    warm: WarmPlant<'static, PlantPorts, H>,
    watch: Option<StallWatch>,
    wakers: Vec<CoreWaker>,
    bridge: Option<Bridge>,
    granted: RtGranted,
    req: RtRequest,
}

/// What the plant's run came to.
pub struct PlantOutcome<'a> {
    report: Option<&'a Path>,
    plant: PlantReport,
    bridges: Vec<BridgeReport>,
    granted: RtGranted,
    req: RtRequest,
}

impl<'a, H, F> Lifecycle for PlantProcess<'a, H, F>
where
    H: Hardware,
    F: FnOnce(&RunConfig) -> Result<H>,
{
    type SetUp = PlantSetUp<'a, H>;
    type Connected = PlantConnected<'a, H>;
    type Ready = PlantReady<'a, H>;
    type Outcome = PlantOutcome<'a>;

    /// The hardware built (it must drive the scenario's robots), the services (the controllers
    /// on the plant's core are woken after the other cores'), the bridge, the status page, the
    /// loop; sample 0 published.
    fn set_up(self) -> Result<PlantSetUp<'a, H>> {
        let cfg = self.cfg;
        die_with_parent(libc::SIGKILL);
        catch_stop_signals();
        let (s, placement) = (&cfg.scenario, &cfg.placement);
        let hardware = (self.make_hardware)(cfg).context("building the plant's hardware")?;
        if hardware.robots() != s.robots.len() {
            bail!(ConfigError::value(
                "the plant's hardware",
                format!("it drives {} robots, the scenario has {}", hardware.robots(), s.robots.len())
            ));
        }
        if let Some((quantity, j, bound)) = hardware.reading_limits().invalid_bound() {
            bail!(ConfigError::value(
                "the plant's hardware",
                format!(
                    "its reading_limits() bound {bound} of the {quantity}'s component {j} cannot be one: every bound \
                     must be positive (f64::INFINITY for none)"
                )
            ));
        }
        let domain = config_domain(cfg)?;
        let mut ports = PlantPorts::create(&domain, s.robots.len(), placement.record_depth(s.period_s))?;
        ports.set_plant_core(placement.plant_core);
        let bridge = start_bridge(cfg, &domain)?;
        let status = PlantStatus::create(&domain)
            .with_context(|| format!("creating {}", PlantStatus::path(&domain).display()))?;
        let mut lp =
            PlantLoop::new(hardware, ports, s.safety_gate(), plant_loop_config(cfg), &STOP).with_status(status);
        lp.publish_initial().map_err(|e| anyhow!("the plant's hardware, before the start: {e}"))?;
        Ok(PlantSetUp { cfg, opts: self.opts, domain, lp, bridge })
    }

    /// Every controller and the recorder (if expected), then the services' connections.
    fn connect(p: PlantSetUp<'a, H>) -> Result<PlantConnected<'a, H>> {
        wait_for_peers(&p.lp, p.opts.expect_recorder, p.cfg, &p.domain)?;
        p.lp.transport().update_connections();
        Ok(PlantConnected(p))
    }

    /// The stall watch and the other cores' wakers, started before the plant pins itself (their
    /// threads must be free to go to every core); the plant's real time; the epoch written
    /// (the launcher times its faults from it); the warm-up rounds.
    fn warm_up(PlantConnected(p): PlantConnected<'a, H>) -> Result<PlantReady<'a, H>> {
        let watch = start_stall_watch(p.cfg, p.lp.overrun())?;
        let wakers = start_core_wakers(p.cfg, &p.domain);
        let req = p.cfg.placement.plant_request();
        let granted = apply_real_time(&req, "plant")?;
        let mut lp = p.lp;
        if let Some(w) = &watch {
            lp = lp.with_stall_view(w.view());
        }
        lp.start_hardware().map_err(|e| anyhow!("starting the plant's hardware: {e}"))?;
        let start = PlantLoop::<PlantPorts>::warm_up_start();
        if let Some(f) = p.opts.epoch_file {
            let epoch = start + WARMUP_ROUNDS as u64 * p.cfg.period_ns();
            std::fs::write(f, epoch.to_string()).with_context(|| format!("writing {}", f.display()))?;
        }
        let warm = lp.warm_up_from(start, WARMUP_ROUNDS);
        Ok(PlantReady { opts: p.opts, warm, watch, wakers, bridge: p.bridge, granted, req })
    }

    /// The hard loop; then its helpers stop, and the bridges, given time to forward the last
    /// sample and its answer.
    fn run(r: PlantReady<'a, H>) -> Result<PlantOutcome<'a>> {
        let plant = r.warm.run();
        drop(r.watch);
        drop(r.wakers);
        let bridges = r.bridge.map(|b| {
            std::thread::sleep(Duration::from_millis(50));
            b.stop()
        });
        let (report, granted, req) = (r.opts.report, r.granted, r.req);
        Ok(PlantOutcome { report, plant, bridges: bridges.unwrap_or_default(), granted, req })
    }

    /// The plant's report; exit 130 when stopped early, 1 after a hardware fault (its
    /// emergency stop).
    fn report(o: PlantOutcome<'a>) -> Result<ExitCode> {
        let (stopped, faults, ticks) = (o.plant.stopped, o.plant.hardware_faults, o.plant.ticks);
        let failure = o.plant.hardware_failure.clone().unwrap_or_default();
        write_report(
            o.report,
            &ProcessReport {
                name: "plant".into(),
                pid: std::process::id(),
                rt: o.granted,
                rt_requested: o.req.fifo_priority.is_some(),
                plant: Some(o.plant),
                controller: None,
                bridges: o.bridges,
                transport: TransportKind::Iceoryx2,
            },
        )?;
        if faults > 0 {
            bail!(
                "the hardware failed ({failure}; {faults} fault(s) in all): emergency stop after tick {}",
                ticks.saturating_sub(1)
            );
        }
        Ok(if stopped { ExitCode::from(130) } else { ExitCode::SUCCESS })
    }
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
    let security = placement.link_security(cotransport_certs::Role::Plant, domain, cfg.scenario.duration_s)?;
    let b = Bridge::start(domain, &remote, &listen, &security, wait, prio, core).map_err(|e| match e {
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
    let mut config = PlantLoopConfig::new(s.ticks(), s.period_s, WARMUP_TICKS);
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
fn wait_for_peers<H: Hardware>(
    lp: &PlantLoop<'_, PlantPorts, H>,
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
fn start_stall_watch(cfg: &RunConfig, overrun: OverrunPolicy) -> Result<Option<StallWatch>> {
    let placement = &cfg.placement;
    let Some(p) = placement.plant_priority.filter(|_| overrun == OverrunPolicy::Delay) else {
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
