//! This user's domains on this machine: `cotransport domains`, the refusal of a domain that is
//! held, and the recovery of what a dead run left — `cotransport clean`, and the launcher on
//! its way out — which moves the recorder's staged files into the run directory and repairs
//! them (an MCAP file without its summary, a series cut mid-row) before anything of the domain
//! is removed. Staged files are never deleted: what has nowhere to go stays, and is listed.
//!
//! Everything here is the user's own: the domains' root is per user
//! ([`cotransport_runtime::domain::DomainsRoot`]), and only the user's processes and
//! shared-memory objects are counted, waited for or removed (root's `clean` leaves other
//! users' domains alone).

use std::io::{Read, Seek, SeekFrom};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use cotransport_runtime::domain::{self, DomainsRoot};
use cotransport_runtime::Domain;
use serde::{Deserialize, Serialize};

use crate::config::{Placement, RunConfig, ScenarioSource, Supervision, CONFIG_VERSION};
use cotransport_scenario::scenario::{RunMode, Scenario};
use cotransport_scenario::ConfigError;

mod commands;
mod processes;
mod repair;

pub use commands::{clean, domains};
use processes::*;
pub use processes::{domain_alive, domain_processes};
use repair::*;
pub(crate) use repair::{repair_bag_parts, repair_timing};
pub use repair::{repair_run_dir, rescue, summarize_interrupted, unstage, Rescued};

/// A running domain's descriptor (`<domain root>/run.json`, and a copy in the run directory),
/// written by the launcher: who runs the domain, for `cotransport domains`, `monitor` and
/// `clean`, and the run's whole configuration, which every process the launcher starts reads
/// (docs/RUNTIME.md, "The run's configuration").
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunDescriptor {
    /// Domain id.
    pub domain: String,
    /// The run's configuration, resolved and validated by the launcher.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<RunConfig>,
    /// The scenario and its overrides, as a launcher before [`RunConfig`] wrote them (read
    /// only, for older run directories and domains).
    #[serde(default, skip_serializing)]
    pub scenario: Option<ScenarioSource>,
    /// The scenario's name.
    pub name: String,
    /// Number of robots.
    pub robots: usize,
    /// `lockstep` or `free`.
    pub mode: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The launcher's pid.
    pub launcher_pid: u32,
    /// The plant's core, if pinned (an observer keeps off it).
    #[serde(default)]
    pub plant_core: Option<usize>,
    /// The run's period [s].
    #[serde(default)]
    pub period_s: f64,
    /// When the run started (Unix time) [s].
    pub started_unix_s: f64,
}

impl RunDescriptor {
    /// The configuration of the run in the domain whose launcher is this process's parent
    /// (`<domain root>/run.json`), if there is one: what a process the launcher started runs
    /// with. A process started by hand has another parent and builds its own (`None`). A
    /// launcher's descriptor that cannot be read is an error, never a silent fallback to the
    /// defaults.
    pub fn launched_config(domain: &Domain) -> Result<Option<RunConfig>, ConfigError> {
        let path = domain.root().join("run.json");
        let Ok(text) = std::fs::read_to_string(&path) else { return Ok(None) };
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u64;
        let file = |problem: String| ConfigError::File { path: path.display().to_string(), problem };
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| file(format!("not JSON ({e})")))?;
        if v["launcher_pid"].as_u64() != Some(parent) {
            return Ok(None);
        }
        let d: RunDescriptor =
            serde_json::from_value(v).map_err(|e| file(format!("not a run descriptor of this version ({e})")))?;
        d.config.map(Some).ok_or_else(|| file("my launcher wrote no configuration".into()))
    }

    /// The descriptor of `domain`, if it has one.
    pub fn read(domain: &Domain) -> Option<Self> {
        serde_json::from_str(&std::fs::read_to_string(domain.root().join("run.json")).ok()?).ok()
    }

    /// The descriptor of a run with `config` (its domain, run directory and placement set),
    /// launched by this process now.
    pub fn new(config: &RunConfig) -> Self {
        Self {
            domain: config.domain.clone().unwrap_or_default(),
            name: config.scenario.name.clone(),
            robots: config.scenario.robots.len(),
            mode: config.placement.mode.name().into(),
            run_dir: config.run_dir.clone().unwrap_or_default(),
            launcher_pid: std::process::id(),
            plant_core: config.placement.plant_core,
            period_s: config.scenario.period_s,
            started_unix_s: unix_now(),
            config: Some(config.clone()),
            scenario: None,
        }
    }

    /// Whether the launcher it names is alive: the same process, started before the
    /// descriptor was written (not a later one that got its pid).
    pub fn launcher_alive(&self) -> bool {
        process_started_unix_s(self.launcher_pid).is_some_and(|t| t <= self.started_unix_s + 2.0)
    }

    /// The run's scenario: the configuration's, or (an older descriptor) its sources resolved.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        match (&self.config, &self.scenario) {
            (Some(c), _) => Ok(c.scenario.clone()),
            (None, Some(src)) => src.resolve(),
            (None, None) => Err(ConfigError::File {
                path: "run.json".into(),
                problem: "names no configuration and no scenario".into(),
            }),
        }
    }

    /// The run's configuration; for an older descriptor (no configuration, only the scenario's
    /// sources) the scenario resolved again, its domain, run directory, mode and plant core as
    /// written, the rest the defaults. `None` when it names neither.
    pub fn run_config(&self) -> Option<Result<RunConfig, ConfigError>> {
        if let Some(c) = &self.config {
            return Some(Ok(c.clone()));
        }
        let src = self.scenario.as_ref()?;
        Some(src.resolve().map(|scenario| {
            let mode = if self.mode == RunMode::Free.name() { RunMode::Free } else { RunMode::Lockstep };
            RunConfig {
                version: CONFIG_VERSION,
                source: src.clone(),
                placement: Placement {
                    plant_core: self.plant_core,
                    controller_cores: crate::config::default_controller_cores(scenario.robots.len()),
                    plant_priority: None,
                    controller_priority: None,
                    recorder_priority: None,
                    require: false,
                    mode,
                    time: Default::default(),
                    zenoh_robots: Vec::new(),
                    listen: Vec::new(),
                    connect: None,
                    insecure: false,
                    certs: None,
                    overrun: Default::default(),
                    record_buffer_s: cotransport_runtime::ipc::RECORD_BUFFER_S,
                    bag_split_mib: cotransport_record::bag::SPLIT_MIB_DEFAULT,
                    foxglove: None,
                },
                scenario,
                supervision: Supervision::default(),
                connect_timeout_s: 10.0,
                plant_timeout_s: 0.5,
                controller_wrapper: None,
                controller_programs: Vec::new(),
                plant_program: None,
                no_stage: false,
                domain: Some(self.domain.clone()),
                run_dir: Some(self.run_dir.clone()),
                stage: None,
            }
        }))
    }
}

/// The configuration a run directory was run with (its `run.json`), to repeat or replay the
/// run exactly. A `run.json` of a version before `RunConfig` carries only the scenario and
/// its overrides: its scenario is resolved again, and the rest is the defaults.
pub fn read_run_config(dir: &Path) -> Result<RunConfig, ConfigError> {
    let path = dir.join("run.json");
    let file = |problem: String| ConfigError::File { path: path.display().to_string(), problem };
    let text = std::fs::read_to_string(&path).map_err(|e| file(format!("cannot read it: {e}")))?;
    let d: RunDescriptor = serde_json::from_str(&text).map_err(|e| file(format!("not a run descriptor ({e})")))?;
    d.run_config().ok_or_else(|| file("names no configuration and no scenario".into()))?
}

/// The file in a staging directory that names the run directory its files belong to (the
/// recorder writes it when it creates the staging directory).
pub const DESTINATION: &str = ".run-dir";

/// Seconds since the Unix epoch.
fn unix_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// A duration for people: `12 s`, `3 min`, `2.5 h`, `4 days`.
pub fn ago(seconds: f64) -> String {
    let s = seconds.max(0.0);
    if s < 90.0 {
        format!("{s:.0} s")
    } else if s < 90.0 * 60.0 {
        format!("{:.0} min", s / 60.0)
    } else if s < 48.0 * 3600.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.0} days", s / 86400.0)
    }
}

/// What a domain's recorder wrote, and where it is now.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Recording {
    /// `staged` (still in `/dev/shm`: `cotransport clean` moves it into the run directory) or
    /// `run directory` (moved there already, by the recorder or a rescue).
    pub state: String,
    /// Where.
    pub path: PathBuf,
    /// The first tick of its series (`load.csv`).
    pub first_tick: Option<u64>,
    /// The last tick whose row is complete.
    pub last_tick: Option<u64>,
    /// The size of the files [bytes].
    pub bytes: u64,
}

impl Recording {
    /// The recording in `dir`, if it holds a series or a bag.
    fn in_dir(dir: &Path, state: &str) -> Option<Self> {
        // The series are written from the bag when the run ends: a live or killed recorder's
        // directory holds only the bag's parts.
        let load = dir.join("load.csv");
        let bag = cotransport_record::bag::bag_files(dir).is_ok_and(|f| !f.is_empty());
        if !load.is_file() && !bag {
            return None;
        }
        let bytes = std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.metadata().ok())
            .fold(0, |sum, m| if m.is_file() { sum + m.len() } else { sum });
        let (first_tick, last_tick) = series_ticks(&load);
        Some(Self { state: state.into(), path: dir.into(), first_tick, last_tick, bytes })
    }

    /// `ticks 0–2999 (4.1 MB) staged in …` for the listing.
    fn describe(&self) -> String {
        let ticks = match (self.first_tick, self.last_tick) {
            (Some(a), Some(b)) => format!("ticks {a}–{b}"),
            _ if !self.path.join("load.csv").is_file() => "a bag, its series not written yet".into(),
            _ => "no complete tick".into(),
        };
        let size = format!("{:.1} MB", self.bytes as f64 / 1e6);
        if self.state == "staged" {
            format!(
                "recording: {ticks} ({size}) staged in {}: `cotransport clean` moves it into the run directory",
                self.path.display()
            )
        } else {
            format!("recording: {ticks} ({size}) in the run directory")
        }
    }
}

/// Where a staging directory's files belong: the run directory its recorder named, else the
/// one the domain's descriptor names.
fn destination(stage: &Path, desc: Option<&RunDescriptor>) -> Option<PathBuf> {
    std::fs::read_to_string(stage.join(DESTINATION))
        .ok()
        .map(|t| PathBuf::from(t.trim_end_matches('\n')))
        .filter(|p| p.is_absolute())
        .or_else(|| desc.map(|r| r.run_dir.clone()))
}

/// A domain of this user's on this machine, as `cotransport domains` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct DomainInfo {
    /// Domain id.
    pub domain: String,
    /// `running`; `ending` (its launcher is gone, its recorder finishing its files); or
    /// `stale` (every process gone: `cotransport clean` recovers its recording and removes it).
    pub state: String,
    /// Live processes of the domain (pids).
    pub processes: Vec<u32>,
    /// Seconds since the run started, if known.
    pub age_s: Option<f64>,
    /// Robots, if known.
    pub robots: Option<usize>,
    /// Scenario name, if known.
    pub scenario: Option<String>,
    /// Run directory, if known.
    pub run_dir: Option<PathBuf>,
    /// Files of the domain on the machine (shared memory and its root).
    pub files: usize,
    /// What its recorder wrote and where it is (stale and ending domains).
    pub recording: Option<Recording>,
}

/// This user's domains: every name under the domains' root, with staged files, or with
/// shared-memory objects of this user's.
fn own_domains() -> Vec<Domain> {
    let names = |dir: &Path| -> Vec<Domain> {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| Domain::named(&e.file_name().to_string_lossy()).ok())
            .collect()
    };
    let mut all = names(&DomainsRoot::current().path);
    all.extend(names(&domain::stage_root()));
    all.extend(domain::own_shm_domains());
    all.sort_by(|a, b| a.id().cmp(b.id()));
    all.dedup();
    all
}

fn info(d: &Domain, now: f64) -> DomainInfo {
    let desc = RunDescriptor::read(d);
    let procs = domain_processes(d);
    let state = match (&desc, procs.is_empty()) {
        (_, true) => "stale",
        (Some(r), false) if !r.launcher_alive() => "ending",
        _ => "running",
    };
    let recording = (state != "running")
        .then(|| {
            let stage = d.stage_dir();
            Recording::in_dir(&stage, "staged")
                .or_else(|| Recording::in_dir(desc.as_ref()?.run_dir.as_path(), "run directory"))
        })
        .flatten();
    DomainInfo {
        domain: d.id().into(),
        state: state.into(),
        processes: procs,
        age_s: desc.as_ref().map(|r| now - r.started_unix_s),
        robots: desc.as_ref().map(|r| r.robots),
        scenario: desc.as_ref().map(|r| r.name.clone()),
        run_dir: desc.map(|r| r.run_dir),
        files: d.leftovers().len(),
        recording,
    }
}

/// This user's domains on this machine, newest first.
pub fn list_domains() -> Vec<DomainInfo> {
    let now = unix_now();
    let mut out: Vec<DomainInfo> = own_domains().iter().map(|d| info(d, now)).collect();
    out.sort_by(|a, b| a.age_s.unwrap_or(f64::MAX).total_cmp(&b.age_s.unwrap_or(f64::MAX)));
    out
}

/// Why domain `d` cannot be used for a new run, if it cannot: who holds it (the launcher's
/// pid, how long ago it started, its run directory), or that a run that is gone left it (and
/// how to recover it), or that another user's run uses the name.
pub fn refusal(d: &Domain) -> Option<String> {
    let id = d.id();
    if let Some((path, owner)) = d.foreign_object() {
        return Some(format!(
            "domain {id} is used by another user (uid {owner}) on this machine ({}); pick another --domain",
            path.display()
        ));
    }
    let files = d.leftovers();
    let stage = d.stage_dir();
    let staged = stage.exists();
    if files.is_empty() && !staged {
        return None;
    }
    let desc = RunDescriptor::read(d);
    let procs = domain_processes(d);
    let pids = procs.iter().map(u32::to_string).collect::<Vec<_>>().join(", ");
    let now = unix_now();
    let who = |r: &RunDescriptor| {
        format!(
            "launcher pid {}, started {} ago, run directory {}",
            r.launcher_pid,
            ago(now - r.started_unix_s),
            r.run_dir.display()
        )
    };
    let recovery = if staged {
        format!(
            "; `cotransport clean` moves its staged recording ({}) into its run directory and removes the rest",
            stage.display()
        )
    } else {
        "; `cotransport clean` removes them".into()
    };
    Some(match (desc, procs.is_empty()) {
        (Some(r), false) if r.launcher_alive() => format!(
            "domain {id} is held by a running run ({}); pick another --domain, or stop that run first (Ctrl-C in its terminal, or `kill {}`)",
            who(&r),
            r.launcher_pid
        ),
        (Some(r), false) => format!(
            "domain {id} is held by a run whose launcher is gone ({}): its processes {pids} are ending; pick another --domain, or wait for them and run `cotransport clean`",
            who(&r)
        ),
        (None, false) => format!(
            "domain {id} is held by processes {pids} (not started by `cotransport run`: no descriptor in {}); pick another --domain",
            d.root().display()
        ),
        (Some(r), true) => format!(
            "domain {id} is stale: its run ({}) is gone and left its files{recovery}; or pick another --domain",
            who(&r)
        ),
        (None, true) => format!(
            "domain {id} is stale: a run that is gone left {} files ({}){recovery}; or pick another --domain",
            files.len() + usize::from(staged),
            files.first().unwrap_or(&stage).display()
        ),
    })
}

/// This user's stale domains: those with files (shared memory, a root, staged files) and no
/// live process. With each, what it left.
pub fn stale_domains() -> Vec<(Domain, Vec<PathBuf>)> {
    own_domains()
        .into_iter()
        .filter(|d| !domain_alive(d))
        .map(|d| {
            let mut files = d.leftovers();
            if d.stage_dir().exists() {
                files.push(d.stage_dir());
            }
            (d, files)
        })
        .filter(|(_, f)| !f.is_empty())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_arguments_match_exactly() {
        let a = |s: &str| s.split(' ').map(str::to_string).collect::<Vec<_>>();
        assert!(names_domain(&a("cotransport plant --domain ab-1 --robots 3"), "ab-1"));
        assert!(names_domain(&a("cotransport plant --domain=ab-1"), "ab-1"));
        assert!(!names_domain(&a("cotransport plant --domain ab-12"), "ab-1"));
        assert!(!names_domain(&a("cotransport plant --domain ab"), "ab-1"));
    }

    #[test]
    fn ages_read_well() {
        assert_eq!(ago(12.4), "12 s");
        assert_eq!(ago(180.0), "3 min");
        assert_eq!(ago(9000.0), "2.5 h");
        assert_eq!(ago(3.0 * 86400.0), "3 days");
    }

    #[test]
    fn a_series_cut_mid_row_ends_on_its_last_complete_tick() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path();
        let load = "tick,t_s,x\n0,0,1\n1,0.001,1\n2,0.002,1\n3,0.0";
        let robots = "tick,t_s,robot,x\n0,0,1,5\n0,0,2,5\n1,0.001,1,5\n1,0.001,2,5\n2,0.002,1,5\n2,0.0";
        std::fs::write(dir.join("load.csv"), load).unwrap();
        std::fs::write(dir.join("robots.csv"), robots).unwrap();
        std::fs::write(dir.join("timing.csv"), "tick,wake_ns\n0,1\n1,2\n2,").unwrap();
        let (cut, last) = repair_series(dir, None).unwrap();
        assert_eq!((cut, last), (true, Some(1)));
        let read = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap();
        assert_eq!(read("load.csv"), "tick,t_s,x\n0,0,1\n1,0.001,1\n");
        assert_eq!(read("robots.csv"), "tick,t_s,robot,x\n0,0,1,5\n0,0,2,5\n1,0.001,1,5\n1,0.001,2,5\n");
        assert_eq!(read("timing.csv"), "tick,wake_ns\n0,1\n1,2\n");
        assert_eq!(repair_series(dir, Some(2)).unwrap(), (false, Some(1)), "a whole series is left alone");
        assert_eq!(series_ticks(&dir.join("load.csv")), (Some(0), Some(1)));
    }
}
