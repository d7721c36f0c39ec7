//! A run's configuration, resolved and validated once: [`RunConfig`].
//!
//! The launcher (`cotransport run`) builds it from the command line and the scenario (the
//! scenario file with `--robots`, `--duration`, `--skew`, `--fault` and `--squeeze-from`
//! applied, the placement checked against this machine, the supervision policy, the
//! timeouts) and writes it into the domain's descriptor (`<domain root>/run.json`) and the run
//! directory (`run.json`). Every process it starts reads it back from the domain: nothing of the
//! configuration travels as arguments, and no child parses or validates it again
//! (docs/RUNTIME.md, "The run's configuration"). A process started by hand, with no launcher
//! of its own, builds its configuration from its own flags the same way. `domains::read_run_config`
//! reads a finished run's configuration back, to repeat or replay it exactly.

use std::path::{Path, PathBuf};

use cotransport_certs::Role;
use cotransport_runtime::net::{self, TransportKind};
use cotransport_runtime::rt::{self, RtRequest};
use cotransport_runtime::{Domain, LocalClock, MAX_RT_ROBOTS};
use serde::{Deserialize, Serialize};

use cotransport_scenario::scenario::{LawKind, RestartPolicy, RunMode, Scenario, TimeMode};
use cotransport_scenario::{ConfigError, RobotId};
use cotransport_sim::identify::{apply_identified_setpoint, IdentifyReport};

/// The scenario and its overrides as asked (on the command line, or in an older `run.json`):
/// what [`ScenarioSource::resolve`] turns into a validated [`Scenario`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScenarioSource {
    /// The scenario file (absolute once written down) or the name of a shipped one.
    pub scenario: String,
    /// The run length [s] (`--duration`).
    #[serde(default)]
    pub duration: Option<f64>,
    /// A generated ring of this many robots instead of the scenario's (`--robots`).
    #[serde(default)]
    pub robots: Option<usize>,
    /// Clock skews, `robot=1,offset=0.4,drift_ppm=100` (`--skew`).
    #[serde(default)]
    pub skew: Vec<String>,
    /// Faults, `KIND:key=value,...` (`--fault`).
    #[serde(default)]
    pub fault: Vec<String>,
    /// An identification report to build the squeeze set point from (`--squeeze-from`).
    #[serde(default)]
    pub squeeze_from: Option<PathBuf>,
}

impl ScenarioSource {
    /// The same with absolute paths, so that a process started elsewhere reads the same files.
    pub fn absolute(mut self) -> Self {
        if Path::new(&self.scenario).exists() {
            if let Ok(p) = std::fs::canonicalize(&self.scenario) {
                self.scenario = p.display().to_string();
            }
        }
        self.squeeze_from = self.squeeze_from.map(|p| std::fs::canonicalize(&p).unwrap_or(p));
        self
    }

    /// The scenario with every override applied, validated.
    pub fn resolve(&self) -> Result<Scenario, ConfigError> {
        let mut s = Scenario::load(&self.scenario)?;
        if let Some(n) = self.robots {
            s.with_ring(n)?;
        }
        if let Some(d) = self.duration {
            s.set_duration(d)?;
        }
        for spec in &self.skew {
            let (robot, clock) = parse_skew(spec)?;
            s.set_skew(robot.number(), clock)?;
        }
        for spec in &self.fault {
            let f = cotransport_scenario::faults::parse_flag(spec)?
                .validate(s.robots.len(), s.duration_s)
                .map_err(|(_, msg)| ConfigError::value(format!("--fault {spec}"), msg))?;
            s.faults.push(f);
        }
        if let Some(file) = &self.squeeze_from {
            let path = file.display().to_string();
            let text = std::fs::read_to_string(file)
                .map_err(|e| ConfigError::File { path: path.clone(), problem: format!("cannot read it: {e}") })?;
            let report: IdentifyReport = serde_json::from_str(&text)
                .map_err(|e| ConfigError::File { path, problem: format!("not an identification report ({e})") })?;
            let removed = apply_identified_setpoint(&mut s, &report)?;
            eprintln!(
                "squeeze set point projected on the identified {}-dimensional subspace ({removed:.3} N removed)",
                report.squeeze_dim
            );
        }
        Ok(s)
    }
}

/// Parses `robot=1,offset=0.4,drift_ppm=100` (`--skew`).
pub fn parse_skew(spec: &str) -> Result<(RobotId, LocalClock), ConfigError> {
    let what = || format!("--skew {spec}");
    let (mut robot, mut offset, mut drift) = (None, 0.0, 0.0);
    for part in spec.split(',') {
        let (k, v) = part.split_once('=').ok_or_else(|| {
            ConfigError::value(what(), "expected key=value pairs like robot=1,offset=0.4,drift_ppm=100")
        })?;
        let num = |v: &str| -> Result<f64, ConfigError> {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| ConfigError::value(what(), format!("{k} = '{v}' is not a finite number")))
        };
        match k.trim() {
            "robot" => {
                robot = Some(v.trim().parse::<usize>().ok().and_then(RobotId::new).ok_or_else(|| {
                    ConfigError::value(what(), format!("robot = '{v}' is not a robot number (1, 2, ...)"))
                })?)
            }
            "offset" | "offset_s" => offset = num(v)?,
            "drift_ppm" | "drift" => drift = num(v)?,
            other => {
                return Err(ConfigError::value(
                    what(),
                    format!("unknown key '{other}' (allowed: robot, offset, drift_ppm)"),
                ))
            }
        }
    }
    let robot = robot.ok_or_else(|| ConfigError::value(what(), "robot=N is required"))?;
    Ok((robot, LocalClock::new(offset, drift)))
}

/// Parses `--controller-program` (`PATH` for every robot, `ROBOT=PATH` for one, repeatable; a
/// robot's own over the one for all) for a run of `robots` robots: each robot's program
/// (absolute), at its [`RobotId::index`], `None` for the built-in controller; empty when no
/// program is given. A program that does not exist, is not a file or is not executable is
/// refused here, before anything starts.
pub fn controller_programs(specs: &[String], robots: usize) -> Result<Vec<Option<PathBuf>>, ConfigError> {
    if specs.is_empty() {
        return Ok(Vec::new());
    }
    let (mut all, mut own) = (None, vec![None; robots]);
    for spec in specs {
        let what = || format!("--controller-program {spec}");
        // `ROBOT=PATH` only when what precedes `=` is a number: a path may contain `=`.
        let (robot, path) = match spec.split_once('=') {
            Some((r, p)) if !r.is_empty() && r.bytes().all(|b| b.is_ascii_digit()) => {
                let robot = r.parse::<usize>().ok().and_then(RobotId::new).filter(|id| id.number() <= robots);
                let robot = robot.ok_or_else(|| {
                    ConfigError::value(what(), format!("robot {r} is out of range, this run has robots 1 to {robots}"))
                })?;
                (Some(robot), p)
            }
            _ => (None, spec.as_str()),
        };
        let path = program_path(path).map_err(|problem| ConfigError::value(what(), problem))?;
        match robot {
            Some(r) => own[r.index()] = Some(path),
            None => all = Some(path),
        }
    }
    Ok(own.into_iter().map(|p| p.or_else(|| all.clone())).collect())
}

/// Parses `--plant-program PATH`: the plant process's program (absolute). A program that does
/// not exist, is not a file or is not executable is refused here, before anything starts.
pub fn plant_program(spec: Option<&str>) -> Result<Option<PathBuf>, ConfigError> {
    spec.map(|p| program_path(p).map_err(|problem| ConfigError::value(format!("--plant-program {p}"), problem)))
        .transpose()
}

/// `path` as an absolute path to an executable file, or what is wrong with it.
fn program_path(path: &str) -> Result<PathBuf, String> {
    use std::os::unix::fs::PermissionsExt;
    if path.is_empty() {
        return Err("the program's path is empty".into());
    }
    let p = Path::new(path);
    let meta =
        std::fs::metadata(p).map_err(|e| format!("{path}: not found ({e}); give the path of the built program"))?;
    if !meta.is_file() {
        return Err(format!("{path} is not a file"));
    }
    if meta.permissions().mode() & 0o111 == 0 {
        return Err(format!("{path} is not executable (chmod +x it, or give the built binary)"));
    }
    std::fs::canonicalize(p).map_err(|e| format!("{path}: {e}"))
}

/// Ticks (and answered samples) before the allocation counters' baselines are taken.
pub const WARMUP_TICKS: u64 = 100;
/// Warm-up exchanges (one per period) between the start barrier and tick 0.
pub const WARMUP_ROUNDS: u32 = 200;

/// The plant's default core: the last one (the launcher and the recorder, unpinned, get the
/// others).
pub fn default_core() -> usize {
    rt::cores().saturating_sub(1)
}

/// Up to this many robots, the controllers share the plant's core by default.
pub const SAME_CORE_ROBOTS: usize = 8;

/// The controllers' default cores, chosen by measurement on this 2-vCPU VM after the futex
/// wake-up (docs/BENCHMARKS.md, "The wake-up, the tick and the placement"; `scripts/study/placement.sh`): up to 8 robots
/// all real-time processes on the plant's core (a wake-up on the other, idle vCPU costs more
/// than queueing behind the plant); with more, spread over every core.
pub fn default_controller_cores(robots: usize) -> Vec<usize> {
    if robots <= SAME_CORE_ROBOTS {
        vec![default_core()]
    } else {
        (0..rt::cores()).collect()
    }
}

fn default_record_buffer() -> f64 {
    cotransport_runtime::ipc::RECORD_BUFFER_S
}

fn default_bag_split() -> u64 {
    cotransport_record::bag::SPLIT_MIB_DEFAULT
}

/// Where and how the real-time processes run: the scenario's `[runtime]` table with the flags
/// on top, checked against this machine ([`Placement::check`]).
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
    /// Robots whose controllers talk Zenoh, bridged in the plant's process.
    #[serde(default)]
    pub zenoh_robots: Vec<RobotId>,
    /// The plant's Zenoh endpoints (empty: [`net::default_endpoint`]).
    #[serde(default)]
    pub listen: Vec<String>,
    /// The endpoint Zenoh controllers connect to, `{robot}` replaced (none: the plant's first).
    #[serde(default)]
    pub connect: Option<String>,
    /// Plain TCP for the Zenoh links instead of mutual TLS (`--insecure`): anyone who reaches
    /// the plant's endpoint is a peer (docs/ZENOH.md, "Nobody gets in").
    #[serde(default)]
    pub insecure: bool,
    /// The Zenoh links' certificates (`--certs`, a directory `cotransport certs` made); `None`:
    /// the launcher makes short-lived ones in the domain's private directory
    /// ([`Placement::certs_dir`]) and they go with it when the run ends.
    #[serde(default)]
    pub certs: Option<std::path::PathBuf>,
    /// What the plant does when a tick cannot start on time (docs/DESIGN.md, "Stalls are the
    /// machine's").
    #[serde(default)]
    pub overrun: cotransport_plant::OverrunPolicy,
    /// How long the recorder may fall behind and lose nothing [s] (`--record-buffer`).
    #[serde(default = "default_record_buffer")]
    pub record_buffer_s: f64,
    /// The size a bag file grows to before the recorder goes on in the next [MiB]
    /// (`--bag-split`; 0: one file per recorder).
    #[serde(default = "default_bag_split")]
    pub bag_split_mib: u64,
    /// Where the recorder serves the live view (Foxglove's WebSocket protocol, `--foxglove`);
    /// `None`: no live view.
    #[serde(default)]
    pub foxglove: Option<std::net::SocketAddr>,
}

impl Placement {
    /// Checks it against this machine (cores, priorities, endpoints) for `robots` robots.
    pub fn check(&self, robots: usize) -> Result<(), ConfigError> {
        if !(self.record_buffer_s.is_finite() && self.record_buffer_s > 0.0 && self.record_buffer_s <= 60.0) {
            return Err(ConfigError::value(
                format!("--record-buffer {}", self.record_buffer_s),
                "give the seconds the recorder may fall behind, more than 0 and at most 60",
            ));
        }
        for e in &self.listen {
            net::check_endpoint(e, self.insecure).map_err(|m| ConfigError::value("--listen", m))?;
        }
        if let Some(c) = &self.connect {
            net::check_endpoint(&c.replace("{robot}", "1"), self.insecure)
                .map_err(|m| ConfigError::value("--connect", m))?;
        }
        if let (true, Some(dir)) = (self.insecure, &self.certs) {
            return Err(ConfigError::value(
                format!("--certs {}", dir.display()),
                "--insecure runs plain TCP, which uses no certificates: drop one of the two",
            ));
        }
        for (what, core) in std::iter::once(("--plant-core", self.plant_core))
            .chain(self.controller_cores.iter().map(|c| ("--controller-cores", Some(*c))))
        {
            rt::check(&RtRequest { core, ..Default::default() })
                .map_err(|e| ConfigError::value(what, e.to_string()))?;
        }
        for (what, prio) in [
            ("--plant-priority", self.plant_priority),
            ("--controller-priority", self.controller_priority),
            ("--recorder-priority", self.recorder_priority),
        ] {
            rt::check(&RtRequest { fifo_priority: prio, ..Default::default() })
                .map_err(|e| ConfigError::value(what, e.to_string()))?;
        }
        if let (Some(rec), Some(c)) = (self.recorder_priority, self.controller_priority) {
            if rec + 1 >= c {
                return Err(ConfigError::value(
                    format!("--recorder-priority {rec}"),
                    format!(
                        "must be below the controllers' {c} and their network path's {}: it must never delay a loop",
                        c.saturating_sub(1)
                    ),
                ));
            }
        }
        for (i, robot) in self.zenoh_robots.iter().enumerate() {
            if robot.number() > robots {
                return Err(ConfigError::value(
                    format!("--zenoh-robots {robot}"),
                    format!("out of range, this scenario has robots 1 to {robots}"),
                ));
            }
            if self.zenoh_robots[..i].contains(robot) {
                return Err(ConfigError::value("--zenoh-robots", format!("robot {robot} is listed twice")));
            }
        }
        Ok(())
    }

    /// Whether `robot`'s controller talks Zenoh.
    pub fn over_zenoh(&self, robot: RobotId) -> bool {
        self.zenoh_robots.contains(&robot)
    }

    /// The transport of `robot`'s controller.
    pub fn transport(&self, robot: RobotId) -> TransportKind {
        if self.over_zenoh(robot) {
            TransportKind::Zenoh
        } else {
            TransportKind::Iceoryx2
        }
    }

    /// The plant's Zenoh endpoints in `domain`.
    pub fn listen_endpoints(&self, domain: &Domain) -> Vec<String> {
        if self.listen.is_empty() {
            vec![net::default_endpoint(domain, self.insecure)]
        } else {
            self.listen.clone()
        }
    }

    /// Where the Zenoh links' certificates are: `--certs`, else the domain's private
    /// directory's `certs/` (made by the launcher, [`crate::links::prepare`]).
    pub fn certs_dir(&self, domain: &Domain) -> std::path::PathBuf {
        self.certs.clone().unwrap_or_else(|| domain.root().join("certs"))
    }

    /// The Zenoh links' security for `role` in `domain` (the plant's bridges every Zenoh robot;
    /// a controller its own robot), its files checked, valid for the `run_s` seconds from now
    /// that the links must last (exit 2 on a bad one, naming it).
    pub fn link_security(&self, role: Role, domain: &Domain, run_s: f64) -> Result<net::LinkSecurity, ConfigError> {
        if self.insecure {
            return Ok(net::LinkSecurity::Insecure);
        }
        let dir = self.certs_dir(domain);
        if self.certs.is_none() && !dir.exists() {
            return Err(ConfigError::value(
                "--certs",
                format!(
                    "the Zenoh links are mutual TLS and this process has no certificates: give --certs DIR with ca.pem and {0}.pem/{0}.key (`cotransport certs` makes them), or --insecure for plain TCP",
                    role.name()
                ),
            ));
        }
        let files = cotransport_certs::check_for_run(&dir, role, run_s)
            .map_err(|e| ConfigError::value("--certs", e.to_string()))?;
        Ok(match role {
            Role::Plant => {
                let robots: Vec<usize> = self.zenoh_robots.iter().map(|r| r.number()).collect();
                net::LinkSecurity::plant(files, domain, &robots)
            }
            Role::Robot(i) => net::LinkSecurity::controller(files, domain, i),
        })
    }

    /// The endpoint `robot`'s Zenoh controller connects to.
    pub fn connect_endpoint(&self, domain: &Domain, robot: RobotId) -> String {
        match &self.connect {
            Some(c) => c.replace("{robot}", &robot.to_string()),
            None => self.listen_endpoints(domain).swap_remove(0),
        }
    }

    /// The plant's real-time request.
    pub fn plant_request(&self) -> RtRequest {
        RtRequest {
            core: self.plant_core,
            fifo_priority: self.plant_priority,
            lock_memory: true,
            require: self.require,
        }
    }

    /// `robot`'s controller core.
    pub fn controller_core(&self, robot: RobotId) -> usize {
        self.controller_cores[robot.index() % self.controller_cores.len()]
    }

    /// The cores the stall watch covers: the plant's and every local controller's.
    pub fn watched_cores(&self, robots: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self.plant_core.into_iter().collect();
        for r in RobotId::all(robots).filter(|r| !self.over_zenoh(*r)) {
            let c = self.controller_core(r);
            if !v.contains(&c) {
                v.push(c);
            }
        }
        v
    }

    /// `robot`'s controller's real-time request.
    pub fn controller_request(&self, robot: RobotId) -> RtRequest {
        RtRequest {
            core: Some(self.controller_core(robot)),
            fifo_priority: self.controller_priority,
            lock_memory: true,
            require: self.require,
        }
    }

    /// The depth of the recorder's buffers and of every service's history, in samples.
    pub fn record_depth(&self, period_s: f64) -> usize {
        cotransport_runtime::ipc::record_depth(self.record_buffer_s, period_s)
    }
}

/// What the launcher does when a controller or the recorder dies (`[supervision]`, flags on
/// top).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Supervision {
    /// Restart a dead controller or not.
    pub restart: RestartPolicy,
    /// Restarts allowed per controller (and for the recorder).
    pub max_restarts: u32,
    /// Wait before a restart [s].
    pub backoff_s: f64,
}

impl Default for Supervision {
    fn default() -> Self {
        Self { restart: RestartPolicy::default(), max_restarts: 3, backoff_s: 0.1 }
    }
}

/// The version of [`RunConfig`]'s layout in `run.json`.
pub const CONFIG_VERSION: u32 = 1;

/// A run's configuration: everything every process of the run must agree on, resolved and
/// validated (see the module's documentation).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunConfig {
    /// [`CONFIG_VERSION`].
    pub version: u32,
    /// What was asked: the scenario and its overrides (absolute paths), for the record.
    pub source: ScenarioSource,
    /// The scenario with every override applied.
    pub scenario: Scenario,
    /// Where and how the processes run.
    pub placement: Placement,
    /// Restarts.
    pub supervision: Supervision,
    /// How long the plant waits for every controller and the recorder [s].
    pub connect_timeout_s: f64,
    /// A controller or recorder that sees no sample this long decides the plant is gone [s].
    pub plant_timeout_s: f64,
    /// The command each controller is started through, `{robot}` replaced (`run` only).
    #[serde(default)]
    pub controller_wrapper: Option<String>,
    /// The program each robot's controller is, at its [`RobotId::index`] (absolute; `None`:
    /// the built-in `cotransport controller`); empty when every robot's is built in (`run` only,
    /// `--controller-program`).
    #[serde(default)]
    pub controller_programs: Vec<Option<PathBuf>>,
    /// The plant process's program (absolute; `None`: the built-in `cotransport plant`), `run`
    /// only, `--plant-program` (module [`crate::plant_program`]).
    #[serde(default)]
    pub plant_program: Option<PathBuf>,
    /// Whether the recorder writes straight to the run directory (`--no-stage`).
    #[serde(default)]
    pub no_stage: bool,
    /// The domain (set by the launcher; a process started by hand has its `--domain`).
    #[serde(default)]
    pub domain: Option<String>,
    /// The run directory (absolute; set by the launcher).
    #[serde(default)]
    pub run_dir: Option<PathBuf>,
    /// Where the recorder stages its large files, if it does (set by the launcher).
    #[serde(default)]
    pub stage: Option<PathBuf>,
}

impl RunConfig {
    /// The configuration of a simulated run of `scenario` (resolved from `source`): lockstep on
    /// the sample's time, nothing placed, as `cotransport sim` writes it into its run directory
    /// (`run.json`) so that the run can be repeated or replayed like a real-time one.
    pub fn simulated(source: ScenarioSource, scenario: Scenario, run_dir: &Path) -> Self {
        Self {
            version: CONFIG_VERSION,
            source: source.absolute(),
            scenario,
            placement: Placement {
                plant_core: None,
                controller_cores: Vec::new(),
                plant_priority: None,
                controller_priority: None,
                recorder_priority: None,
                require: false,
                mode: RunMode::Lockstep,
                time: TimeMode::Sample,
                zenoh_robots: Vec::new(),
                listen: Vec::new(),
                connect: None,
                insecure: false,
                certs: None,
                overrun: cotransport_plant::OverrunPolicy::default(),
                record_buffer_s: default_record_buffer(),
                bag_split_mib: default_bag_split(),
                foxglove: None,
            },
            supervision: Supervision::default(),
            connect_timeout_s: 0.0,
            plant_timeout_s: 0.0,
            controller_wrapper: None,
            controller_programs: Vec::new(),
            plant_program: None,
            no_stage: true,
            domain: None,
            run_dir: std::fs::canonicalize(run_dir).ok(),
            stage: None,
        }
    }

    /// The period [ns].
    pub fn period_ns(&self) -> u64 {
        (self.scenario.period_s * 1e9).round() as u64
    }

    /// The run's robots.
    pub fn robots(&self) -> impl Iterator<Item = RobotId> + Clone {
        RobotId::all(self.scenario.robots.len())
    }

    /// The centralized baseline in real time is one process over every robot's iceoryx2
    /// ports on one core (`cotransport controller --centralized`): lockstep, no Zenoh, no
    /// controller program, no fault aimed at one robot's controller.
    fn check_centralized(&self) -> Result<(), ConfigError> {
        let conflict = |what: &str| {
            Err(ConfigError::Conflict(format!(
                "law = \"centralized\" runs as one controller process wired to every robot over iceoryx2 in lockstep: {what}"
            )))
        };
        if !self.placement.zenoh_robots.is_empty() {
            return conflict("it cannot talk Zenoh; drop --transport zenoh / --zenoh-robots");
        }
        if self.placement.mode == RunMode::Free {
            return conflict("it answers every robot's sample of a tick at once; drop --mode free");
        }
        if !self.controller_programs.is_empty() {
            return conflict("--controller-program replaces per-robot controllers; drop it");
        }
        if self.controller_wrapper.is_some() {
            return conflict(
                "--controller-wrapper starts per-robot controllers (e.g. in a robot's network namespace); drop it",
            );
        }
        if let Some(f) = self.scenario.faults.iter().find(|f| f.robot().is_some()) {
            return conflict(&format!(
                "a fault aimed at one robot's controller ({}) would hit every robot's; drop it",
                f.kind().name()
            ));
        }
        Ok(())
    }

    /// Robot `robot`'s controller program, `None` for the built-in controller.
    pub fn controller_program(&self, robot: RobotId) -> Option<&Path> {
        self.controller_programs.get(robot.index()).and_then(|p| p.as_deref())
    }

    /// The checks a real-time run needs beyond the scenario's and the placement's own: the
    /// scenario fits the runtime, the supervision's numbers are usable, and no plant stall
    /// outlasts the remote controllers' patience.
    pub fn check_real_time(&self) -> Result<(), ConfigError> {
        check_real_time_scenario(&self.scenario)?;
        self.placement.check(self.scenario.robots.len())?;
        if !(self.supervision.backoff_s.is_finite() && self.supervision.backoff_s >= 0.0) {
            return Err(ConfigError::value(
                "--restart-backoff",
                "must be zero or a positive number of seconds".to_string(),
            ));
        }
        if self.scenario.law == LawKind::Centralized {
            self.check_centralized()?;
        }
        // A controller on this host waits for a paused plant (it sees the plant's process); one
        // over Zenoh goes by --plant-timeout and would take a longer pause for the plant's death.
        if !self.placement.zenoh_robots.is_empty() {
            if let Some(d) =
                self.scenario.faults.iter().filter_map(|f| f.plant_pause_s()).find(|&d| d >= self.plant_timeout_s)
            {
                return Err(ConfigError::Conflict(format!(
                    "stall-plant: duration_s = {d} s is not shorter than --plant-timeout ({} s): the controllers over Zenoh would take the paused plant for dead; raise --plant-timeout",
                    self.plant_timeout_s
                )));
            }
        }
        Ok(())
    }
}

/// Refuses what the real-time runtime cannot run: more robots than a domain carries.
pub fn check_real_time_scenario(s: &Scenario) -> Result<(), ConfigError> {
    if s.robots.len() > MAX_RT_ROBOTS {
        return Err(ConfigError::SimulatorOnly(format!(
            "{} robots: a real-time domain carries at most {MAX_RT_ROBOTS} (one process each); use `cotransport sim` for more",
            s.robots.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_programs_are_checked_and_a_robot_s_own_wins() {
        let dir = tempfile::tempdir().unwrap();
        let (exe, plain) = (dir.path().join("own"), dir.path().join("plain"));
        std::fs::write(&exe, "#!/bin/sh\n").unwrap();
        std::fs::write(&plain, "").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        let (e, p) = (exe.display().to_string(), plain.display().to_string());
        let abs = std::fs::canonicalize(&exe).unwrap();

        assert_eq!(controller_programs(&[], 3).unwrap(), Vec::<Option<PathBuf>>::new());
        assert_eq!(controller_programs(std::slice::from_ref(&e), 2).unwrap(), vec![Some(abs.clone()); 2]);
        let mixed = controller_programs(&[format!("2={e}")], 3).unwrap();
        assert_eq!(mixed, vec![None, Some(abs.clone()), None]);

        let err = |specs: &[String]| controller_programs(specs, 3).unwrap_err().to_string();
        assert!(err(&[format!("4={e}")]).contains("robot 4 is out of range"), "{}", err(&[format!("4={e}")]));
        assert!(err(&[format!("0={e}")]).contains("out of range"));
        assert!(err(std::slice::from_ref(&p)).contains("not executable"), "{}", err(&[p]));
        assert!(err(&["/no/such/program".into()]).contains("not found"));
        assert!(err(&[dir.path().display().to_string()]).contains("is not a file"));
    }
}
