//! The entry points of the processes a run starts (`cotransport plant`, `cotransport
//! controller`, `cotransport record`), each one [`Lifecycle`](crate::lifecycle::Lifecycle) run
//! step by step (docs/DESIGN.md, "The lifecycle"): the plant in [`plant`], the controllers and
//! the centralized baseline in [`controller`], the recorder in [`crate::recorder`]. Here, what
//! they share: the report a process leaves for the launcher, the stop signals, the domain,
//! real time, and the `/dev/shm` preflight the launcher runs before anything starts.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

use anyhow::{bail, Context, Result};
use cotransport_controllers::process::ControllerReport;
use cotransport_plant::PlantReport;
use cotransport_runtime::ipc::TransportError;
use cotransport_runtime::net::{BridgeReport, TransportKind};
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::Domain;
use serde::{Deserialize, Serialize};

use crate::config::{Placement, RunConfig};
use cotransport_scenario::scenario::Scenario;
use cotransport_scenario::ConfigError;

mod controller;
mod plant;

pub use crate::recorder::record_main;
pub use controller::{
    centralized_main, controller_main, controller_name, run_controller, CentralizedProcess, ControllerConnected,
    ControllerOutcome, ControllerProcess, ControllerReady, ControllerSetUp, RobotTask, Transport,
    CENTRALIZED_CONTROLLER,
};
pub use plant::{
    plant_main, plant_main_with, PlantConnected, PlantOptions, PlantOutcome, PlantProcess, PlantReady, PlantSetUp,
};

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
    pub(crate) fn controller(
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
pub(crate) fn controller_port_error(e: TransportError) -> anyhow::Error {
    match e {
        e @ (TransportError::SecondPublisher { .. } | TransportError::NoPlant { .. }) => {
            anyhow::Error::new(ConfigError::Wiring(e))
        }
        e => anyhow::Error::new(e),
    }
}

pub(crate) fn write_report(path: Option<&Path>, r: &ProcessReport) -> Result<()> {
    if let Some(p) = path {
        std::fs::write(p, serde_json::to_string_pretty(r)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Dies with the launcher: a child asks the kernel for `signal` when its parent exits.
pub(crate) fn die_with_parent(signal: i32) {
    // SAFETY: plain prctl.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, signal as libc::c_ulong, 0, 0, 0) };
}

pub(crate) static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

pub(crate) extern "C" fn on_signal(sig: i32) {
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

/// The domain a configuration names, in the user's domains' root.
pub(crate) fn config_domain(cfg: &RunConfig) -> Result<Domain> {
    domain_arg(cfg.domain.as_deref())
}

/// A process started by hand (not by a launcher, which passes `--report` and cleans up after
/// the run) that leaves its domain last removes the domain's files.
pub fn leave_domain(cfg: &RunConfig, launched: bool) {
    if let (false, Some(d)) = (launched, cfg.domain.as_deref().and_then(|id| Domain::named(id).ok())) {
        cotransport_runtime::ipc::remove_if_unused(&d);
    }
}

/// Pins and raises the calling process as `req` asks; says what it could not get.
pub(crate) fn apply_real_time(req: &RtRequest, who: &str) -> Result<RtGranted> {
    let granted = rt::apply(req)?;
    for w in &granted.warnings {
        eprintln!("warning: {who}: {w}");
    }
    Ok(granted)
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

/// What the recording of `s` takes on disk [bytes], about: the bag (0.3 kB a tick and 0.7 kB per
/// robot and tick, as [`staging_dir`] estimates it) and the series derived from it after the run
/// (0.6 of the bag: 465 MB for 2 minutes of 3 robots, 288 MB of it the bag, measured), with a
/// margin.
pub fn disk_need(s: &Scenario) -> u64 {
    let bag = s.ticks() as f64 * (300.0 + 700.0 * s.robots.len() as f64);
    (bag * 1.7) as u64 + 64 * 1024 * 1024
}

/// Before anything starts: refuses (exit 2) a run whose recording would not fit on the disk
/// that `out` (the run directory to be, or the nearest directory above it that exists) is on —
/// a recorder that fills the disk an hour in loses the rest of the run.
pub fn disk_preflight(s: &Scenario, out: &Path) -> Result<()> {
    let Some(existing) = out.ancestors().find(|p| p.is_dir()) else { return Ok(()) };
    let Some(free) = free_bytes(existing) else { return Ok(()) };
    let need = disk_need(s);
    if need > free {
        let gb = |b: u64| b as f64 / 1e9;
        bail!(ConfigError::Resources(format!(
            "the file system of {} has {:.1} GB free, and this run's recording needs about {:.1} GB ({} robots for {} s: \
             the bag and the series derived from it, docs/RECORDING.md): --out on a larger disk, or a shorter --duration \
             or fewer --robots",
            existing.display(),
            gb(free),
            gb(need),
            s.robots.len(),
            s.duration_s
        )));
    }
    Ok(())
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
