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
                    overrun: Default::default(),
                    record_buffer_s: cotransport_runtime::ipc::RECORD_BUFFER_S,
                    foxglove: None,
                },
                scenario,
                supervision: Supervision::default(),
                connect_timeout_s: 10.0,
                plant_timeout_s: 0.5,
                controller_wrapper: None,
                controller_programs: Vec::new(),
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

/// Moves the staged files into the run directory (a copy across file systems) and removes the
/// staging directory once every file is out of it; returns where they went. Also used after a
/// recorder that did not finish ([`rescue`]).
pub fn unstage(stage: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(stage) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", stage.display())),
    };
    let mut moved = Vec::new();
    for e in entries {
        let from = e.with_context(|| format!("reading {}", stage.display()))?.path();
        if !from.is_file() || from.file_name().is_some_and(|n| n == DESTINATION) {
            continue;
        }
        let to = dir.join(from.file_name().expect("a file name"));
        if std::fs::rename(&from, &to).is_err() {
            std::fs::copy(&from, &to).with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
            std::fs::remove_file(&from).with_context(|| format!("removing {}", from.display()))?;
        }
        moved.push(to);
    }
    std::fs::remove_dir_all(stage)
        .or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) })
        .with_context(|| format!("removing {}", stage.display()))?;
    // The last run out leaves nothing of the user's in /dev/shm.
    if stage.parent() == Some(cotransport_runtime::domain::stage_root().as_path()) {
        cotransport_runtime::domain::remove_stage_root_if_empty();
    }
    Ok(moved)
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

/// A live (not zombie) process of this user's: its pid and arguments.
struct OwnProcess {
    pid: u32,
    args: Vec<String>,
    stopped: bool,
}

/// Every live process of this user's but this one.
fn own_processes() -> Vec<OwnProcess> {
    let me = domain::uid();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_string_lossy().parse().ok()?;
            if pid == std::process::id() || e.metadata().ok()?.uid() != me {
                return None;
            }
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            let state = stat.rsplit_once(") ")?.1.chars().next()?;
            let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
            let args = cmd.split(|&b| b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
            (state != 'Z').then_some(OwnProcess { pid, args, stopped: state == 'T' || state == 't' })
        })
        .collect()
}

/// Whether `args` name domain `id` (`--domain ID` or `--domain=ID`, exactly).
fn names_domain(args: &[String], id: &str) -> bool {
    args.windows(2).any(|w| w[0] == "--domain" && w[1] == id)
        || args.iter().any(|a| a.strip_prefix("--domain=") == Some(id))
}

/// Pids of this user's live processes of a domain (its id is on their command line).
pub fn domain_processes(d: &Domain) -> Vec<u32> {
    own_processes().into_iter().filter(|p| names_domain(&p.args, d.id())).map(|p| p.pid).collect()
}

/// Whether any process of this user's in the domain is alive.
pub fn domain_alive(d: &Domain) -> bool {
    !domain_processes(d).is_empty()
}

/// When a live process of this user's started (Unix time, to the second).
fn process_started_unix_s(pid: u32) -> Option<f64> {
    let dir = PathBuf::from(format!("/proc/{pid}"));
    if std::fs::metadata(&dir).ok()?.uid() != domain::uid() {
        return None;
    }
    let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
    let fields: Vec<&str> = stat.rsplit_once(") ")?.1.split_whitespace().collect();
    // After the command: state is field 3 of proc(5), starttime field 22.
    if fields.first() == Some(&"Z") {
        return None;
    }
    let ticks: f64 = fields.get(19)?.parse().ok()?;
    let boot: f64 = std::fs::read_to_string("/proc/stat")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("btime ")?.trim().parse().ok())?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(boot + ticks / hz)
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
    /// The recording in `dir`, if it holds a series.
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

/// The first and the last tick of a series file: the first field of its first row and of its
/// last complete one (reading only its ends).
fn series_ticks(path: &Path) -> (Option<u64>, Option<u64>) {
    let Ok(mut f) = std::fs::File::open(path) else { return (None, None) };
    let mut head = vec![0u8; 4096];
    let n = f.read(&mut head).unwrap_or(0);
    let first = String::from_utf8_lossy(&head[..n])
        .split_inclusive('\n')
        .nth(1)
        .filter(|l| l.ends_with('\n'))
        .and_then(|l| l.split(',').next()?.parse().ok());
    let last = tail_lines(path, 1 << 16).ok().and_then(|t| t.lines.last().map(|l| l.tick));
    (first, last)
}

/// A complete line at the end of a series file: where it ends, its first field (the tick) and
/// its third (the robot, in `robots.csv`).
struct Line {
    end: u64,
    tick: u64,
    third: Option<u64>,
}

/// The complete lines (`\n`-terminated, after the header) in a file's last `max` bytes.
struct Tail {
    lines: Vec<Line>,
    /// The file's length.
    len: u64,
}

fn tail_lines(path: &Path, max: u64) -> std::io::Result<Tail> {
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let start = len.saturating_sub(max);
    f.seek(SeekFrom::Start(start))?;
    let mut buf = Vec::with_capacity((len - start) as usize);
    f.read_to_end(&mut buf)?;
    let mut lines = Vec::new();
    let mut pos = 0usize;
    let mut first = true;
    while let Some(i) = buf[pos..].iter().position(|&b| b == b'\n') {
        let line = &buf[pos..pos + i];
        let skip = first; // a header, or a line cut by the tail's start
        first = false;
        pos += i + 1;
        if skip {
            continue;
        }
        let text = String::from_utf8_lossy(line);
        let mut fields = text.splitn(4, ',');
        let Some(tick) = fields.next().and_then(|t| t.parse().ok()) else { continue };
        let third = fields.nth(1).and_then(|f| f.parse().ok());
        lines.push(Line { end: start + pos as u64, tick, third });
    }
    Ok(Tail { lines, len })
}

/// Cuts `load.csv` and `robots.csv` in `dir` back to the last tick that both hold whole (a
/// recorder killed between its writes leaves half a row, or one file a few ticks ahead of the
/// other), and `timing.csv` back to its last complete row. Returns whether anything was cut,
/// and the series' last tick.
pub(crate) fn repair_series(dir: &Path, robots: Option<usize>) -> Result<(bool, Option<u64>)> {
    let (load_path, robots_path) = (dir.join("load.csv"), dir.join("robots.csv"));
    if !load_path.is_file() || !robots_path.is_file() {
        return Ok((false, None));
    }
    let read = |p: &Path, max| tail_lines(p, max).with_context(|| format!("reading {}", p.display()));
    let load = read(&load_path, 1 << 20)?;
    // A tick's robot rows end with robot n; a killed recorder is behind by at most its buffers.
    let rob = read(&robots_path, 8 << 20)?;
    let n = robots.map(|n| n as u64).or_else(|| rob.lines.iter().filter_map(|l| l.third).max());
    let Some(n) = n else { return Ok((false, None)) };
    let last_of_tick = |l: &&Line| l.third == Some(n);
    let (Some(last_load), Some(last_robots)) = (load.lines.last(), rob.lines.iter().rev().find(last_of_tick)) else {
        return Ok((false, None));
    };
    let t = last_load.tick.min(last_robots.tick);
    let load_end = load.lines.iter().rev().find(|l| l.tick <= t);
    let robots_end = load_end.and_then(|e| rob.lines.iter().rev().filter(last_of_tick).find(|l| l.tick == e.tick));
    let (Some(load_end), Some(robots_end)) = (load_end, robots_end) else {
        // The tails do not reach a common tick (they always do: a recorder is behind by at
        // most its buffers): leave the files alone.
        return Ok((false, Some(last_load.tick)));
    };
    let mut cut = false;
    for (path, end, len) in [(&load_path, load_end.end, load.len), (&robots_path, robots_end.end, rob.len)] {
        if end < len {
            truncate(path, end)?;
            cut = true;
        }
    }
    cut |= repair_timing(dir)?;
    Ok((cut, Some(load_end.tick)))
}

/// Cuts `timing.csv` in `dir` back to its last complete row (its recorder was killed mid-write).
/// Returns whether anything was cut.
pub(crate) fn repair_timing(dir: &Path) -> Result<bool> {
    let timing = dir.join("timing.csv");
    if timing.is_file() {
        let t = tail_lines(&timing, 1 << 16).with_context(|| format!("reading {}", timing.display()))?;
        let end = t.lines.last().map_or(0, |l| l.end);
        if end > 0 && end < t.len {
            truncate(&timing, end)?;
            return Ok(true);
        }
    }
    Ok(false)
}

fn truncate(path: &Path, len: u64) -> Result<()> {
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .and_then(|f| f.set_len(len))
        .with_context(|| format!("cutting {} to its last complete row", path.display()))
}

/// What a rescue or a repair did.
#[derive(Debug, Default)]
pub struct Rescued {
    /// Files moved out of the staging directory.
    pub moved: Vec<PathBuf>,
    /// MCAP files rewritten readable (their writer was killed before its summary), with the
    /// messages kept.
    pub repaired: Vec<(PathBuf, u64)>,
    /// Whether the series' end was cut back to the last complete tick.
    pub series_cut: bool,
    /// Whether the series were written anew from the bag.
    pub series_derived: bool,
    /// The series' last tick.
    pub last_tick: Option<u64>,
}

impl Rescued {
    /// What it did, one line each, for people.
    pub fn lines(&self, dir: &Path) -> Vec<String> {
        let mut out = Vec::new();
        if !self.moved.is_empty() {
            let ticks = self.last_tick.map_or(String::new(), |t| format!(" (series up to tick {t})"));
            out.push(format!("moved {} staged files into {}{ticks}", self.moved.len(), dir.display()));
        }
        for (p, kept) in &self.repaired {
            out.push(format!("repaired {} ({kept} messages kept; its recorder was killed)", p.display()));
        }
        if self.series_cut {
            out.push(format!("cut the series in {} back to their last complete tick", dir.display()));
        }
        if self.series_derived {
            let ticks = self.last_tick.map_or(String::new(), |t| format!(", up to tick {t}"));
            out.push(format!("wrote the series in {} from the bag{ticks}", dir.display()));
        }
        out
    }
}

/// Makes a run directory whose recorder was killed readable: every part of the bag gets its
/// summary back ([`cotransport_record::bag::repair`]; a complete file is left alone), the bag's
/// `metadata.yaml` is written anew from its parts (what rosbag2's `ros2 bag reindex` does), and
/// the series end on a complete tick. `robots`: the run's robots, if known.
pub fn repair_run_dir(dir: &Path, robots: Option<usize>) -> Result<Rescued> {
    let mut r = Rescued::default();
    let files = cotransport_record::bag::bag_files(dir).with_context(|| format!("reading {}", dir.display()))?;
    for p in &files {
        let complete = std::fs::read(p).ok().is_some_and(|b| mcap::Summary::read(&b).ok().flatten().is_some());
        if !complete {
            let kept = cotransport_record::bag::repair(p).with_context(|| format!("repairing {}", p.display()))?;
            r.repaired.push((p.clone(), kept));
        }
    }
    if !files.is_empty() {
        let custom = bag_custom_data(dir);
        let custom: Vec<(&str, &str)> = custom.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        cotransport_record::bag::write_metadata(dir, &custom)
            .with_context(|| format!("writing the bag's metadata.yaml in {}", dir.display()))?;
    }
    // The series come from the bag (docs/RECORDING.md, "The series come from the bag"): written
    // anew from every part the rescue kept, when the run's descriptor says what ran.
    let desc: Option<RunDescriptor> =
        std::fs::read_to_string(dir.join("run.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    if let (false, Some(desc)) = (files.is_empty(), desc) {
        let scenario = desc.scenario().with_context(|| format!("the run's scenario ({}/run.json)", dir.display()))?;
        let derived = cotransport_record::derive::series_from_bag(&files, &scenario, &desc.mode, dir)
            .with_context(|| format!("writing the series in {} from the bag", dir.display()))?;
        r.series_derived = true;
        r.series_cut = repair_timing(dir)?;
        r.last_tick = derived.last_tick;
        return Ok(r);
    }
    let (cut, last) = repair_series(dir, robots)?;
    r.series_cut = cut;
    r.last_tick = last;
    Ok(r)
}

/// The `custom_data` of a repaired bag: what its old `metadata.yaml` said, else what the run's
/// descriptor (`run.json`) says.
fn bag_custom_data(dir: &Path) -> Vec<(String, String)> {
    if let Ok(old) = cotransport_record::bag_metadata::BagMetadata::read(dir) {
        if !old.custom_data.is_empty() {
            return old.custom_data;
        }
    }
    let desc: Option<RunDescriptor> =
        std::fs::read_to_string(dir.join("run.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let Some(scenario) = desc.as_ref().and_then(|d| d.scenario().ok()) else { return Vec::new() };
    vec![
        ("scenario".into(), scenario.name.clone()),
        ("mode".into(), desc.map(|d| d.mode).unwrap_or_default()),
        ("period_s".into(), scenario.period_s.to_string()),
        ("robots".into(), scenario.robots.len().to_string()),
    ]
}

/// Moves what a recorder staged in `stage` into the run directory `dir` (created if it is
/// missing), repairs the run directory ([`repair_run_dir`]) and removes the staging directory
/// once everything in it is in `dir`.
pub fn rescue(stage: &Path, dir: &Path, robots: Option<usize>) -> Result<Rescued> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let moved = unstage(stage, dir)?;
    let mut r = repair_run_dir(dir, robots)?;
    r.moved = moved;
    Ok(r)
}

/// The summary of a run whose launcher died, rebuilt from its rescued series as the launcher
/// would have written it: `ticks` = the ticks run up to the death (the plant's status page, or
/// the last tick recorded), `recorder.gaps` the ticks among them missing from the series,
/// `complete` whether there are none, and `interrupted` saying where the run stopped. The
/// recorder's timing figures are kept. Returns a line for the user.
pub fn summarize_interrupted(dir: &Path, desc: &RunDescriptor, plant_tick: Option<u64>) -> Result<String> {
    use cotransport_record::summary::{missing_ranges, RecorderSummary, Summary, Table};
    let scenario = desc.scenario().context("the run's scenario (run.json)")?;
    let mut sm = cotransport_record::summary::summary_from_series(&scenario, &desc.mode, dir)
        .with_context(|| format!("reading the series back from {}", dir.display()))?;
    let old: Option<Summary> =
        std::fs::read_to_string(dir.join("summary.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    if old.as_ref().is_some_and(|o| o.recorder.as_ref().is_some_and(|r| r.ticks_run.is_some())) {
        return Ok("the launcher's summary.json is whole: kept".into());
    }
    let table = |name: &str| {
        let p = dir.join(name);
        Table::read(&p).with_context(|| format!("reading {}", p.display()))
    };
    let (robots, load) = (table("robots.csv")?, table("load.csv")?);
    let ticks_col = load.col("tick");
    let recorded = load.rows() as u64;
    let next_after_last = ticks_col.last().map_or(0, |t| *t as u64 + 1);
    let ticks_run = plant_tick.unwrap_or(0).max(next_after_last);
    let gaps = missing_ranges(ticks_col, ticks_run);
    let missed: u64 = gaps.iter().map(|[a, b]| b - a + 1).sum();
    let planned = (scenario.duration_s / scenario.period_s).round() as u64;
    sm.ticks = ticks_run;
    sm.complete = gaps.is_empty();
    sm.timing = old.as_ref().and_then(|o| o.timing.clone());
    let mcap_messages = old.as_ref().and_then(|o| o.recorder.as_ref()).and_then(|r| r.mcap_messages);
    sm.recorder = Some(RecorderSummary {
        ticks_recorded: recorded,
        ticks_run: Some(ticks_run),
        missed,
        gaps,
        restarts: None,
        mcap_messages,
    });
    sm.incidents = cotransport_record::incidents::from_series(&robots, &load, scenario.robots.len(), scenario.period_s);
    let why = format!(
        "the launcher (pid {}) died at tick {ticks_run} of {planned}: the run stopped there; `cotransport clean` rescued the recording and rebuilt this summary",
        desc.launcher_pid
    );
    sm.interrupted = Some(why);
    cotransport_record::output::write_summary(dir, None, &sm)?;
    Ok(if missed == 0 {
        format!("summary.json rebuilt: {recorded} ticks recorded of {ticks_run} run (the launcher died at tick {ticks_run} of {planned}), none missing")
    } else {
        format!("summary.json rebuilt: {recorded} ticks recorded of {ticks_run} run, {missed} missing (recorder.gaps)")
    })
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

/// `cotransport domains`.
pub fn domains(json: bool) -> Result<ExitCode> {
    let list = list_domains();
    if json {
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(ExitCode::SUCCESS);
    }
    let root = DomainsRoot::current();
    println!("domains of uid {} in {}", domain::uid(), root.path.display());
    if let Some(note) = &root.note {
        println!("note: {note}");
    }
    if list.is_empty() {
        println!("no domain");
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:14} {:8} {:>6} {:>9} {:>7}  {:28} run directory",
        "domain", "state", "procs", "age", "robots", "scenario"
    );
    for d in &list {
        println!(
            "{:14} {:8} {:>6} {:>9} {:>7}  {:28} {}",
            d.domain,
            d.state,
            d.processes.len(),
            d.age_s.map_or("?".into(), ago),
            d.robots.map_or("?".into(), |r| r.to_string()),
            d.scenario.clone().unwrap_or_else(|| "?".into()),
            d.run_dir.as_ref().map_or("?".into(), |p| p.display().to_string())
        );
        if let Some(r) = &d.recording {
            println!("{:14} {}", "", r.describe());
        }
    }
    Ok(ExitCode::SUCCESS)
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

/// How long `clean` waits for the processes of a domain whose launcher is gone (its recorder
/// finishing its files).
const ENDING_WAIT: Duration = Duration::from_secs(30);

/// Waits for the processes of a domain whose launcher died: its plant and controllers die
/// with it, its recorder finishes its files first. A stopped one is continued (a stopped
/// process never sees the signal that ends it). True when they are all gone.
fn wait_for_ending(d: &Domain) -> bool {
    let t = Instant::now();
    loop {
        let procs: Vec<OwnProcess> = own_processes().into_iter().filter(|p| names_domain(&p.args, d.id())).collect();
        if procs.is_empty() {
            return true;
        }
        if t.elapsed() > ENDING_WAIT {
            return false;
        }
        for p in procs.iter().filter(|p| p.stopped) {
            // SAFETY: continues a stopped process of this user's own domain, by pid.
            unsafe { libc::kill(p.pid as i32, libc::SIGCONT) };
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `cotransport clean [DOMAIN…]`: for each of this user's stale domains (those named, or
/// all), moves what its recorder staged into the run directory (repairing the recording), then
/// removes the domain's files. A domain whose launcher is gone but whose recorder still
/// finishes its files is waited for. Staged files with nowhere to go are left (and listed by
/// `cotransport domains`).
pub fn clean(only: &[String], dry_run: bool) -> Result<ExitCode> {
    for id in only {
        Domain::named(id).map_err(|e| ConfigError::Domain(e.to_string()))?;
    }
    let mut any = false;
    let mut failed = false;
    let mine = own_domains();
    for id in only.iter().filter(|id| !mine.iter().any(|d| d.id() == id.as_str())) {
        println!("no domain {id} of yours");
    }
    for d in mine.into_iter().filter(|d| only.is_empty() || only.iter().any(|id| id == d.id())) {
        let desc = RunDescriptor::read(&d);
        let procs = domain_processes(&d);
        if !procs.is_empty() {
            let ending = desc.as_ref().is_some_and(|r| !r.launcher_alive());
            if !ending {
                if !only.is_empty() {
                    println!("domain {} is running (processes {procs:?}): left alone", d.id());
                }
                continue;
            }
            if dry_run {
                println!("ending domain {} (its launcher is gone; processes {procs:?} still finishing)", d.id());
                continue;
            }
            println!("domain {}: its launcher is gone; waiting for processes {procs:?} to finish their files", d.id());
            if !wait_for_ending(&d) {
                println!(
                    "domain {}: processes {:?} still alive after {ENDING_WAIT:?}: left alone",
                    d.id(),
                    domain_processes(&d)
                );
                continue;
            }
        }
        let files = d.leftovers();
        let stage = d.stage_dir();
        let staged = stage.exists();
        if files.is_empty() && !staged {
            continue;
        }
        any = true;
        let what =
            if staged { format!("{} files, and staged data", files.len()) } else { format!("{} files", files.len()) };
        println!("{} domain {} ({what})", if dry_run { "stale" } else { "removing" }, d.id());
        let robots = desc.as_ref().map(|r| r.robots);
        if dry_run {
            match (staged, destination(&stage, desc.as_ref())) {
                (true, Some(to)) => println!("  would move {} into {}", stage.display(), to.display()),
                (true, None) => println!("  would leave {} (no run directory to move it into)", stage.display()),
                (false, _) => {}
            }
            continue;
        }
        // The recording first: nothing of the domain goes before it is safe.
        let rescued = match (staged, destination(&stage, desc.as_ref())) {
            (true, Some(to)) => Some(rescue(&stage, &to, robots).map(|r| (r, to))),
            (true, None) => {
                failed = true;
                eprintln!(
                    "error: domain {}: its staged files have no run directory to go to (no descriptor): left in {}",
                    d.id(),
                    stage.display()
                );
                None
            }
            (false, _) => desc
                .as_ref()
                .filter(|r| r.run_dir.is_dir())
                .map(|r| repair_run_dir(&r.run_dir, robots).map(|x| (x, r.run_dir.clone()))),
        };
        match rescued {
            Some(Ok((r, to))) => {
                for line in r.lines(&to) {
                    println!("  {line}");
                }
                if let Some(desc) = desc.as_ref().filter(|_| to.join("load.csv").is_file()) {
                    let plant_tick = cotransport_runtime::status::PlantStatus::open(&d).and_then(|s| s.tick());
                    match summarize_interrupted(&to, desc, plant_tick) {
                        Ok(line) => println!("  {line}"),
                        // The recording is safe either way: a summary that cannot be rebuilt
                        // (a series without the columns of one) is said, not a failure.
                        Err(e) => {
                            eprintln!("warning: domain {}: {}/summary.json not rebuilt: {e:#}", d.id(), to.display())
                        }
                    }
                }
            }
            Some(Err(e)) => {
                failed = true;
                eprintln!("error: domain {}: {e:#}; what is staged stays in {}", d.id(), stage.display());
            }
            None => {}
        }
        d.remove_files().with_context(|| format!("removing domain {}", d.id()))?;
    }
    if !any && only.is_empty() {
        println!("no stale domain");
    }
    Ok(if failed { ExitCode::from(1) } else { ExitCode::SUCCESS })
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
