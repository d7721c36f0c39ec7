//! `cotransport run`: the launcher's supervision of a real-time run.
//!
//! It validates everything first (so bad input starts nothing), spawns the plant, the recorder
//! and one controller per robot in their own process group (the terminal's Ctrl-C reaches only
//! the launcher), and then, every few milliseconds:
//! - injects the faults that are its to inject (`kill`, `stall`, `kill-recorder`, `kill-plant`,
//!   `stall-plant`) when the plant reaches their tick (its status page; the plant writes its
//!   epoch before the warm-up, the clock until its first tick);
//! - restarts a controller that died (policy `on-failure`, with a maximum count and a back-off;
//!   the new one rejoins the running domain and starts bumpless) and a recorder that died (it
//!   appends to the series; the services' history of 512 samples bridges the gap);
//! - ends the run when the plant ends (normally, on a stop, or by dying).
//!
//! At the end — and on every other way out: an error, a panic — it stops everything in order,
//! kills by pid whatever does not stop, moves the staged files into the run directory and
//! repairs what killed recorders left ([`crate::domains::rescue`]), only then removes the
//! domain's files, and writes the run's summary from the series (so it covers every recorder's part), with the
//! merged timing, the plant's own stalls, the faults (when each was injected, detected and
//! recovered from) and the incidents, injected or not ([`crate::incidents`]).
//!
//! Exit codes: 0 the run completed (incidents and survived faults included: the summary says
//! what happened), 1 it failed (a process, the summary, leftover files), 2 bad input (nothing
//! started), 3 the plant died, 130 interrupted.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use cotransport_runtime::domain::DomainError;
use cotransport_runtime::stats::{read_interval_log, write_interval_log, LatencyHistogram};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::{monotonic_ns, Domain};
use serde::{Deserialize, Serialize};

use crate::cli::{prepare, print_summary, run_dir, write_summary, OutputArgs, RuntimeArgs, ScenarioArgs, UsageError};
use crate::domains::{refusal, Rescued};
// The domains' listing, where the launcher's users have found it.
pub use crate::domains::{list_domains, stale_domains, RunDescriptor};
use crate::faults::{Fault, FaultKind};
use crate::incidents::{self, Incident, IncidentKind, PlantTiming, StallEpisode};
use crate::launcher::{check_runtime_scenario, read_reports, staging_dir, Placement};
use crate::progress;
use crate::record::{replay, Summary, Table};
use crate::recorder::{Allocations, Timing};
use crate::scenario::{RestartPolicy, Scenario, TimeMode};

/// A started process of the run.
struct Proc {
    child: Child,
    status: Option<ExitStatus>,
}

impl Proc {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(st)) = self.child.try_wait() {
                self.status = Some(st);
            }
        }
        self.status
    }

    fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: signals our own child by its pid.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let t = Instant::now();
        loop {
            if let Some(s) = self.poll() {
                return Some(s);
            }
            if t.elapsed() >= limit {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Ends the process: waits up to `grace`, then SIGCONT (a stalled one) and SIGKILL by pid,
    /// then reaps it.
    fn end(&mut self, grace: Duration) -> ExitStatus {
        if let Some(s) = self.wait_for(grace) {
            return s;
        }
        self.signal(libc::SIGCONT);
        self.signal(libc::SIGKILL);
        let s = self.child.wait().expect("reap child");
        self.status = Some(s);
        s
    }
}

/// How long the recorder may take to finish its files once asked (SIGTERM).
const RECORDER_GRACE: Duration = Duration::from_secs(10);

/// Everything the launcher started, and the run's data. It is ended on every way out (the
/// run's end, an early return, a panic): the recorder is asked to finish its files, the rest
/// is killed, what the recorder staged is moved into the run directory and repaired, and only
/// then are the domain's files removed.
struct Run {
    domain: Domain,
    /// The plant, the recorder, then the controllers.
    procs: Vec<Proc>,
    /// The run directory.
    dir: PathBuf,
    /// The recorder's staging directory, if it stages.
    stage: Option<PathBuf>,
    robots: usize,
    ended: bool,
}

impl Run {
    /// Ends what still runs, keeps the recording (see [`crate::domains::rescue`]) and removes
    /// the domain's files (also when the recording could not be moved: it stays staged, and
    /// `cotransport clean` tries again).
    fn end(&mut self) -> Result<Rescued> {
        self.ended = true;
        // The plant and the controllers first: nothing new reaches the recorder.
        for (_, p) in self.procs.iter_mut().enumerate().filter(|(i, _)| *i != 1) {
            p.signal(libc::SIGCONT);
            p.signal(libc::SIGKILL);
            p.end(Duration::ZERO);
        }
        if let Some(recorder) = self.procs.get_mut(1) {
            recorder.signal(libc::SIGCONT);
            recorder.signal(libc::SIGTERM);
            recorder.end(RECORDER_GRACE);
        }
        let rescued = match &self.stage {
            Some(stage) if stage.exists() => crate::domains::rescue(stage, &self.dir, Some(self.robots)),
            _ => crate::domains::repair_run_dir(&self.dir, Some(self.robots)),
        };
        let removed = self.domain.remove_files();
        let rescued = rescued.context("keeping the recording")?;
        removed?;
        Ok(rescued)
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if !self.ended {
            if let Err(e) = self.end() {
                eprintln!("error: {e:#}");
            }
        }
    }
}

/// The child-process arguments that reproduce the scenario and its overrides.
fn scenario_args(sa: &ScenarioArgs) -> Vec<String> {
    let abs = |p: &str| std::fs::canonicalize(p).map(|p| p.display().to_string()).unwrap_or_else(|_| p.to_string());
    let mut v = vec![if Path::new(&sa.scenario).exists() { abs(&sa.scenario) } else { sa.scenario.clone() }];
    if let Some(d) = sa.duration {
        v.extend(["--duration".into(), d.to_string()]);
    }
    if let Some(n) = sa.robots {
        v.extend(["--robots".into(), n.to_string()]);
    }
    for s in &sa.skew {
        v.extend(["--skew".into(), s.clone()]);
    }
    for f in &sa.fault {
        v.extend(["--fault".into(), f.clone()]);
    }
    if let Some(f) = &sa.squeeze_from {
        v.extend(["--squeeze-from".into(), abs(&f.display().to_string())]);
    }
    v
}

fn spawn(dir: &Path, name: &str, args: &[String]) -> Result<Proc> {
    spawn_through(dir, name, &[], args)
}

/// Spawns the binary with `args`, through `wrapper` (a command that execs it, e.g.
/// `ip netns exec NS`) when not empty.
fn spawn_through(dir: &Path, name: &str, wrapper: &[String], args: &[String]) -> Result<Proc> {
    let exe = std::env::current_exe().context("locating the cotransport binary")?;
    let path = dir.join("logs").join(format!("{name}.log"));
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    use std::os::unix::process::CommandExt;
    let mut cmd = match wrapper.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    let child = cmd
        .args(args)
        .stdin(Stdio::null())
        .stdout(log.try_clone().with_context(|| format!("duplicating the descriptor of {}", path.display()))?)
        .stderr(log)
        .process_group(0)
        .spawn()
        .with_context(|| format!("starting the {name} process"))?;
    Ok(Proc { child, status: None })
}

fn log_tail(dir: &Path, name: &str) -> String {
    let text = std::fs::read_to_string(dir.join("logs").join(format!("{name}.log"))).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(3)..].join(" | ")
}

/// What happened to one injected fault (`faults` in the summary).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FaultOutcome {
    /// The fault's kind.
    pub kind: String,
    /// Its robot (1-based), for controller faults.
    pub robot: Option<usize>,
    /// The tick it was injected at.
    pub injected_tick: Option<u64>,
    /// The first tick the system saw it: a missing or rejected command at the plant, the
    /// recorder's or plant's death at the launcher. `null` when nothing could see it (a
    /// clock jump leaves the commands valid and on time).
    pub detected_tick: Option<u64>,
    /// The first tick its robot was in safe mode, if it got there.
    pub safe_tick: Option<u64>,
    /// The first tick from which everything was back to normal (commands applied on time, no
    /// safe mode; a restarted recorder recording), or `null`.
    pub recovered_tick: Option<u64>,
    /// Restarts of the process it hit.
    pub restarts: u32,
    /// Largest distance of the load from its desired position from the injection to 1 s after
    /// the recovery (or the end) [m].
    pub peak_tracking_error_m: f64,
    /// Largest ‖f_i − f_sd,i‖ over the robots in the same window [N].
    pub peak_force_error_n: f64,
    /// Ticks the recording lacks because of it.
    pub ticks_lost: u64,
}

/// A fault the launcher injected, or one the controllers inject on their own.
struct Injection {
    fault: Fault,
    done: bool,
    injected_tick: Option<u64>,
    detected_tick: Option<u64>,
    cont_at: Option<u64>,
}

impl Injection {
    /// The index in the run's processes of what the launcher signals for it.
    fn target(&self) -> Option<usize> {
        match self.fault.kind {
            FaultKind::KillPlant | FaultKind::StallPlant => Some(0),
            FaultKind::KillRecorder | FaultKind::StallRecorder => Some(1),
            _ => self.fault.robot.map(|r| 1 + r),
        }
    }
}

/// A process the launcher restarted: a robot's controller, or (`robot: None`) the recorder.
struct Restarted {
    robot: Option<usize>,
    /// The plant's tick when the launcher saw it dead.
    died_tick: Option<u64>,
    /// … and when it started the new one.
    started_tick: Option<u64>,
}

/// The run's clock in ticks, as the launcher reads it: the plant's status page (the tick the
/// plant is at; the grid slips behind the wall clock in a stall), or, until the plant runs its
/// first tick, `CLOCK_MONOTONIC` since the epoch the plant wrote before its warm-up.
struct RunClock {
    domain: Domain,
    epoch_file: PathBuf,
    period_ns: u64,
    epoch: Option<u64>,
    status: Option<PlantStatus>,
}

impl RunClock {
    fn new(domain: &Domain, epoch_file: &Path, period_ns: u64) -> Self {
        Self { domain: domain.clone(), epoch_file: epoch_file.into(), period_ns, epoch: None, status: None }
    }

    /// Looks for the epoch and the status page until it has both; true when the epoch has
    /// just become known.
    fn poll(&mut self) -> bool {
        if self.status.is_none() {
            self.status = PlantStatus::open(&self.domain);
        }
        if self.epoch.is_some() {
            return false;
        }
        self.epoch = std::fs::read_to_string(&self.epoch_file).ok().and_then(|t| t.trim().parse().ok());
        self.epoch.is_some()
    }

    /// The tick the plant is at (`None` before its epoch).
    fn tick(&self) -> Option<u64> {
        // The page's tick counts once the plant has started its ticks (it sets the epoch then;
        // a page just made reads zeros).
        let paged = self.status.as_ref().filter(|p| p.epoch_ns().is_some()).and_then(PlantStatus::tick);
        paged.or_else(|| self.epoch.and_then(|e| monotonic_ns().checked_sub(e)).map(|d| d / self.period_ns))
    }
}

/// Supervision settings.
struct Policy {
    restart: RestartPolicy,
    max_restarts: u32,
    backoff: Duration,
}

/// `cotransport run`: the whole real-time run.
pub fn run(sa: &ScenarioArgs, oa: &OutputArgs, ra: &RuntimeArgs) -> Result<ExitCode> {
    let s = prepare(sa)?;
    check_runtime_scenario(&s)?;
    let placement = Placement::resolve(&s, ra)?;
    let policy = Policy {
        restart: ra.restart.or(s.supervision.restart).unwrap_or_default(),
        max_restarts: ra.max_restarts.or(s.supervision.max_restarts).unwrap_or(3),
        backoff: Duration::from_secs_f64(ra.restart_backoff.or(s.supervision.backoff_s).unwrap_or(0.1)),
    };
    if ra.restart_backoff.is_some_and(|b| !(b.is_finite() && b >= 0.0)) {
        bail!(UsageError("--restart-backoff must be zero or a positive number of seconds".into()));
    }
    // A controller on this host waits for a paused plant (it sees the plant's process); one
    // over Zenoh goes by --plant-timeout and would take a longer pause for the plant's death.
    if let Some(f) = s.faults.iter().find(|f| {
        f.kind == FaultKind::StallPlant
            && f.duration_s.unwrap_or(0.0) >= ra.plant_timeout
            && !placement.zenoh_robots.is_empty()
    }) {
        bail!(UsageError(format!(
            "stall-plant: duration_s = {} s is not shorter than --plant-timeout ({} s): the controllers over Zenoh would take the paused plant for dead; raise --plant-timeout",
            f.duration_s.unwrap_or(0.0),
            ra.plant_timeout
        )));
    }
    let domain = match &ra.domain {
        Some(d) => Domain::named(d).map_err(|e| UsageError(e.to_string()))?,
        None => Domain::unique(),
    };
    if let Some(why) = refusal(&domain) {
        bail!(UsageError(why));
    }
    // Shared memory before anything exists: a run that would not fit is refused now.
    let stage = staging_dir(&s, &domain, ra.no_stage);
    crate::launcher::shm_preflight(&s, &placement, stage.is_some())?;
    // The claim: of two launchers that start in one domain at once, one creates its root.
    match domain.create_root() {
        Ok(_) => {}
        Err(DomainError::Taken { .. }) => bail!(UsageError(refusal(&domain).unwrap_or_else(|| format!(
            "domain {} is being started by another run; pick another --domain",
            domain.id()
        )))),
        Err(e) => return Err(e.into()),
    }
    let n = s.robots.len();
    let dir = match run_dir(oa.out.as_deref(), &s.name, placement.mode.name()) {
        Ok(dir) => dir,
        Err(e) => {
            let _ = domain.remove_files();
            return Err(e);
        }
    };
    let mut run = Run {
        domain: domain.clone(),
        procs: Vec::new(),
        dir: dir.clone(),
        stage: stage.clone(),
        robots: n,
        ended: false,
    };
    let scenario_file = dir.join("scenario.toml");
    std::fs::write(&scenario_file, &s.text).with_context(|| format!("writing {}", scenario_file.display()))?;
    for sub in ["logs", "processes"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
    }
    crate::launcher::catch_stop_signals();
    let period_ns = (s.period_s * 1e9).round() as u64;
    // The domain's descriptor, for `cotransport domains` and `cotransport monitor`.
    let descriptor = RunDescriptor {
        domain: domain.id().into(),
        scenario: {
            // Absolute paths: an observer started elsewhere reads the same files.
            let mut a = sa.clone();
            if Path::new(&a.scenario).exists() {
                a.scenario = std::fs::canonicalize(&a.scenario)
                    .with_context(|| format!("resolving {}", a.scenario))?
                    .display()
                    .to_string();
            }
            a.squeeze_from = a.squeeze_from.map(|p| std::fs::canonicalize(&p).unwrap_or(p));
            a
        },
        name: s.name.clone(),
        robots: n,
        mode: placement.mode.name().into(),
        run_dir: std::fs::canonicalize(&dir).unwrap_or_else(|_| dir.clone()),
        launcher_pid: std::process::id(),
        plant_core: placement.plant_core,
        period_s: s.period_s,
        started_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
    };
    let descriptor = serde_json::to_string_pretty(&descriptor)?;
    for p in [domain.root().join("run.json"), dir.join("run.json")] {
        std::fs::write(&p, &descriptor).with_context(|| format!("writing {}", p.display()))?;
    }
    let common: Vec<String> = {
        let mut v = scenario_args(sa);
        v.extend(placement.args());
        v.extend(["--domain".into(), domain.id().into()]);
        v.extend([
            "--connect-timeout".into(),
            ra.connect_timeout.to_string(),
            "--plant-timeout".into(),
            ra.plant_timeout.to_string(),
        ]);
        v
    };
    let epoch_file = dir.join("processes").join("epoch");
    let report_arg = |name: &str| {
        vec!["--report".to_string(), dir.join("processes").join(format!("{name}.json")).display().to_string()]
    };
    let recorder_args = |instance: u32| {
        let mut a = vec![
            "record".to_string(),
            "--out".into(),
            dir.display().to_string(),
            "--instance".into(),
            instance.to_string(),
        ];
        if let Some(st) = &stage {
            a.extend(["--stage".into(), st.display().to_string()]);
        }
        a.extend(common.clone());
        a
    };
    let controller_args = |robot: usize, rejoin: bool| {
        let mut a = vec!["controller".to_string(), "--robot".into(), robot.to_string()];
        if rejoin {
            a.push("--rejoin".into());
        }
        a.extend(common.clone());
        a.extend(report_arg(&format!("controller-{robot}")));
        a
    };

    // `--controller-wrapper`, per robot.
    let wrapper = |robot: usize| -> Vec<String> {
        ra.controller_wrapper
            .as_deref()
            .map(|w| w.split_whitespace().map(|p| p.replace("{robot}", &robot.to_string())).collect())
            .unwrap_or_default()
    };
    let mut plant_args =
        vec!["plant".to_string(), "--expect-recorder".into(), "--epoch-file".into(), epoch_file.display().to_string()];
    plant_args.extend(common.clone());
    plant_args.extend(report_arg("plant"));
    run.procs.push(spawn(&dir, "plant", &plant_args)?);
    let mut recorder_instance = 1u32;
    run.procs.push(spawn(&dir, "recorder", &recorder_args(1))?);
    for r in 1..=n {
        run.procs.push(spawn_through(&dir, &format!("controller-{r}"), &wrapper(r), &controller_args(r, false))?);
    }
    if !oa.json && !oa.quiet {
        eprintln!(
            "running {} with {n} robots in domain {} ({} mode, {} time, plant on core {:?}, controllers on {:?}){}",
            s.name,
            domain.id(),
            placement.mode.name(),
            match placement.time {
                TimeMode::Sample => "sample",
                TimeMode::Wall => "wall",
            },
            placement.plant_core,
            placement.controller_cores,
            if s.faults.is_empty() { String::new() } else { format!(", {} faults", s.faults.len()) }
        );
    }

    let mut injections: Vec<Injection> = s
        .faults
        .iter()
        .map(|f| Injection { fault: *f, done: false, injected_tick: None, detected_tick: None, cont_at: None })
        .collect();
    let mut restarts = vec![0u32; n + 1];
    let mut restarted: Vec<Restarted> = Vec::new();
    let mut recorder_restarts = 0u32;
    // A recorder waiting for its back-off (since when, the tick it died), or given up on (why).
    let mut pending_recorder: Option<(Instant, Option<u64>)> = None;
    let mut recorder_gone: Option<String> = None;
    let mut pending_restart: Vec<Option<(Instant, Option<u64>)>> = vec![None; n + 1];
    let mut clock = RunClock::new(&domain, &epoch_file, period_ns);
    let mut interrupted = false;
    let mut failure: Option<String> = None;
    let mut plant_killed = false;
    let mut lost_for_good: Vec<usize> = Vec::new();
    // Progress in the plant's ticks (hidden with --quiet, --json or no terminal); what the
    // loop prints meanwhile goes through `pb.suspend`.
    let total_ticks = s.ticks();
    let pb = progress::bar_in(
        total_ticks,
        &format!("run {}: starting", s.name),
        " ticks",
        progress::wanted(oa.quiet, oa.json),
    );
    // The supervision loop: the run ends when the plant ends.
    loop {
        if crate::launcher::stop_requested() && !interrupted {
            interrupted = true;
            run.procs[0].signal(libc::SIGTERM);
        }
        if clock.poll() {
            pb.set_message(format!("run {}", s.name));
        }
        if let Some(tick) = clock.tick() {
            let now = monotonic_ns();
            pb.set_position(tick.min(total_ticks));
            for inj in injections.iter_mut().filter(|i| i.fault.kind.by_launcher()) {
                let at = (inj.fault.at_s / s.period_s).round() as u64;
                if !inj.done && tick >= at {
                    inj.done = true;
                    inj.injected_tick = Some(tick);
                    if let Some(p) = inj.target().and_then(|t| run.procs.get(t)) {
                        if inj.fault.kind.pauses() {
                            p.signal(libc::SIGSTOP);
                            // For its whole duration of wall time from when it began (this loop
                            // may notice `at` a few ms late; the injected tick says when).
                            inj.cont_at = Some(now + (inj.fault.duration_s.unwrap_or(0.0) * 1e9) as u64);
                        } else {
                            p.signal(libc::SIGKILL);
                        }
                        if inj.fault.kind == FaultKind::KillPlant {
                            plant_killed = true;
                        }
                    }
                }
            }
        }
        // A stopped process is let go after its duration, whatever the plant's tick (a
        // stopped plant's does not move).
        let now = monotonic_ns();
        for inj in injections.iter_mut() {
            if inj.cont_at.is_some_and(|c| now >= c) {
                if let Some(p) = inj.target().and_then(|t| run.procs.get(t)) {
                    p.signal(libc::SIGCONT);
                }
                inj.cont_at = None;
            }
        }
        if run.procs[0].poll().is_some() {
            break;
        }
        // A dead recorder is restarted after the policy's back-off, at most --max-restarts
        // times (no restart loop): it appends to the series, the services' history bridges it.
        if recorder_gone.is_none() {
            if let Some(st) = run.procs[1].poll() {
                if !st.success() {
                    match pending_recorder {
                        None => {
                            let died = clock.tick();
                            let killed_by_us =
                                injections.iter().any(|i| i.fault.kind == FaultKind::KillRecorder && i.done);
                            if let Some(inj) = injections
                                .iter_mut()
                                .find(|i| i.fault.kind == FaultKind::KillRecorder && i.detected_tick.is_none())
                            {
                                inj.detected_tick = died;
                            }
                            let why = died_of(&st);
                            if recorder_restarts >= policy.max_restarts {
                                let tail = log_tail(&dir, "recorder");
                                pb.suspend(|| {
                                    eprintln!(
                                        "warning: the recorder died ({why}): {tail}; it was restarted {recorder_restarts} times (--max-restarts): the rest of the run is not recorded"
                                    )
                                });
                                recorder_gone = Some(why);
                            } else {
                                if !killed_by_us && failure.is_none() {
                                    let tail = log_tail(&dir, "recorder");
                                    pb.suspend(|| {
                                        eprintln!("warning: the recorder died ({why}): {tail}; restarting it")
                                    });
                                }
                                pending_recorder = Some((Instant::now() + policy.backoff, died));
                            }
                        }
                        Some((at, died)) if Instant::now() >= at => {
                            pending_recorder = None;
                            recorder_instance += 1;
                            recorder_restarts += 1;
                            run.procs[1] = spawn(&dir, "recorder", &recorder_args(recorder_instance))?;
                            restarted.push(Restarted { robot: None, died_tick: died, started_tick: clock.tick() });
                        }
                        Some(_) => {}
                    }
                }
            }
        }
        // Dead controllers: restarted after the back-off (policy on-failure), or left dead.
        for r in 1..=n {
            let idx = 1 + r;
            if let Some(st) = run.procs[idx].poll() {
                if st.success() || lost_for_good.contains(&r) {
                    continue;
                }
                match pending_restart[r] {
                    None if policy.restart == RestartPolicy::OnFailure && restarts[r] < policy.max_restarts => {
                        pending_restart[r] = Some((Instant::now() + policy.backoff, clock.tick()));
                    }
                    None => {
                        pb.suspend(|| {
                            eprintln!(
                                "warning: controller {r} died ({st}) and is not restarted: robot {r} stays in safe mode"
                            )
                        });
                        lost_for_good.push(r);
                    }
                    Some((at, died)) if Instant::now() >= at => {
                        pending_restart[r] = None;
                        restarts[r] += 1;
                        run.procs[idx] =
                            spawn_through(&dir, &format!("controller-{r}"), &wrapper(r), &controller_args(r, true))?;
                        restarted.push(Restarted { robot: Some(r), died_tick: died, started_tick: clock.tick() });
                    }
                    Some(_) => {}
                }
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    pb.set_message(format!("run {}: stopping, writing the summary", s.name));
    let plant_status = run.procs[0].end(Duration::ZERO);
    let plant_died = !plant_status.success() && !interrupted;
    let died_at = clock.tick();
    if let Some(inj) = injections.iter_mut().find(|i| i.fault.kind == FaultKind::KillPlant && i.done) {
        inj.detected_tick = died_at;
    }
    // Controllers stop on the plant's last (or stop) sample, or notice it is gone.
    let grace = Duration::from_secs_f64(ra.plant_timeout + 1.0);
    for p in run.procs.iter_mut().skip(2) {
        p.end(grace);
    }
    // The recorder flushes last.
    let rec_status = run.procs[1].end(Duration::from_secs(60));
    // What the recorder left staged goes into the run directory, a killed recorder's MCAP is
    // repaired, then the domain's files are removed.
    if let Err(e) = run.end() {
        failure = Some(format!("{e:#}"));
    }
    let leftovers = domain.leftovers();

    if plant_died && !plant_killed && failure.is_none() {
        failure = Some(format!("the plant failed ({}): {}", died_of(&plant_status), log_tail(&dir, "plant")));
    }
    // The summary, from the series (every recorder's part), timing and faults.
    let summary = match final_summary(&s, &placement, &dir, n, &injections, &restarts, &restarted, recorder_restarts) {
        Ok(mut sm) => {
            if !placement.zenoh_robots.is_empty() {
                let reports = crate::launcher::read_reports(&dir);
                let bridges = reports.iter().find(|r| r.name == "plant").map(|r| r.bridges.clone()).unwrap_or_default();
                sm.transport = Some(serde_json::json!({
                    "zenoh_robots": placement.zenoh_robots,
                    "listen": placement.listen_endpoints(&domain),
                    "connect": (1..=n).filter(|r| placement.over_zenoh(*r)).map(|r| placement.connect_endpoint(&domain, r)).collect::<Vec<_>>(),
                    "bridges": bridges,
                }));
            }
            write_summary(&dir, oa.summary_json.as_deref(), &sm)?;
            Some(sm)
        }
        Err(e) => {
            if failure.is_none() {
                failure = Some(format!("no summary ({rec_status}): {e:#}; recorder: {}", log_tail(&dir, "recorder")));
            }
            None
        }
    };
    let figures = match (&summary, oa.plots) {
        (Some(_), true) => crate::plots::run_figures(&dir, &s.name)?,
        _ => Vec::new(),
    };
    pb.finish_and_clear();
    if let Some(sm) = &summary {
        if oa.json {
            println!("{}", serde_json::to_string_pretty(sm)?);
        } else if !oa.quiet {
            print_summary(sm);
            println!("run directory       {}", dir.display());
            println!("recording           {}", dir.join("recording.mcap").display());
            for f in figures {
                println!("plot                {}", f.display());
            }
        }
    }
    if !leftovers.is_empty() {
        eprintln!("error: files of domain {} are left: {leftovers:?}", domain.id());
        return Ok(ExitCode::from(1));
    }
    if plant_died {
        eprintln!(
            "error: the plant died ({}) at tick {}: the run ended; every process stopped, the recording covers every tick that happened",
            died_of(&plant_status),
            died_at.map_or("?".into(), |t| t.to_string())
        );
        return Ok(ExitCode::from(3));
    }
    if let Some(f) = failure {
        eprintln!("error: {f}");
        return Ok(ExitCode::from(1));
    }
    // A run that lost data never exits 0.
    if let Some(sm) = summary.as_ref().filter(|sm| !sm.complete) {
        let missed = sm.recorder.as_ref().map_or(0, |r| r["missed"].as_u64().unwrap_or(0));
        eprintln!(
            "error: the recording is incomplete: {missed} of {} ticks were not recorded (summary.json: recorder.gaps); the recorder fell behind by more than --record-buffer ({} s)",
            sm.ticks, placement.record_buffer_s
        );
        return Ok(ExitCode::from(EXIT_INCOMPLETE));
    }
    if interrupted {
        eprintln!("interrupted: every process stopped, the recording is complete up to the last tick");
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// How a process ended, in words; a SIGBUS names its likely cause (a full `/dev/shm`).
fn died_of(st: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    if st.signal() == Some(libc::SIGBUS) {
        let free = crate::launcher::free_bytes(Path::new(cotransport_runtime::domain::SHM_DIR))
            .map_or("?".into(), |b| format!("{:.1} MiB", b as f64 / (1024.0 * 1024.0)));
        format!("SIGBUS: shared memory ran out — {} has {free} free", cotransport_runtime::domain::SHM_DIR)
    } else {
        st.to_string()
    }
}

/// Exit code of a run that completed but whose recording misses ticks (`complete: false`).
pub const EXIT_INCOMPLETE: u8 = 4;

/// Merges the recorder instances' timing snapshots (`timing.<i>.json`, `timing.<i>.hlog`).
fn merged_timing(dir: &Path, late_per_robot: Vec<u32>) -> Result<(Timing, Vec<(String, LatencyHistogram)>)> {
    let mut hs: Vec<(String, LatencyHistogram)> = Vec::new();
    let mut alloc = Allocations::default();
    let mut overruns = 0;
    let mut found = false;
    for i in 1.. {
        let (j, h) = (dir.join(format!("timing.{i}.json")), dir.join(format!("timing.{i}.hlog")));
        if !j.exists() {
            if i > 8 {
                break;
            }
            continue;
        }
        found = true;
        let text = std::fs::read_to_string(&j).with_context(|| format!("reading {}", j.display()))?;
        let t: Timing = serde_json::from_str(&text).with_context(|| format!("parsing {}", j.display()))?;
        alloc.plant = alloc.plant.max(t.allocations_per_tick.plant);
        alloc.controller_max = alloc.controller_max.max(t.allocations_per_tick.controller_max);
        overruns = overruns.max(t.overruns);
        let log = std::fs::read(&h).with_context(|| format!("reading {}", h.display()))?;
        for (tag, hist) in read_interval_log(&log).with_context(|| format!("parsing {}", h.display()))? {
            match hs.iter_mut().find(|(t, _)| *t == tag) {
                Some((_, m)) => m.merge(&hist),
                None => hs.push((tag, hist)),
            }
        }
    }
    if !found {
        bail!("no timing snapshot in {}", dir.display());
    }
    let get = |tag: &str| hs.iter().find(|(t, _)| t == tag).map(|(_, h)| h.percentiles()).unwrap_or_default();
    let timing = Timing {
        plant_wake_latency_us: get("plant_wake"),
        plant_compute_us: get("plant_compute"),
        round_trip_us: get("round_trip"),
        command_read_us: get("command_read"),
        controller_wake_latency_us: get("controller_wake"),
        controller_compute_us: get("controller_compute"),
        allocations_per_tick: alloc,
        rt_granted: false,
        overruns,
        late_per_robot,
        ..Default::default()
    };
    Ok((timing, hs))
}

#[allow(clippy::too_many_arguments)]
fn final_summary(
    s: &Scenario,
    placement: &Placement,
    dir: &Path,
    n: usize,
    injections: &[Injection],
    restarts: &[u32],
    restarted: &[Restarted],
    recorder_restarts: u32,
) -> Result<Summary> {
    let mut sm = replay(s, placement.mode.name(), dir)
        .with_context(|| format!("reading the series back from {}", dir.display()))?;
    let table = |name: &str| {
        let p = dir.join(name);
        Table::read(&p).with_context(|| format!("reading {}", p.display()))
    };
    let (robots, load) = (table("robots.csv")?, table("load.csv")?);
    let late_col = robots.col("late");
    let last = load.rows().saturating_sub(1) * n;
    let late: Vec<u32> = (0..n).map(|i| late_col.get(last + i).copied().unwrap_or(0.0) as u32).collect();
    let (mut timing, hs) = merged_timing(dir, late)?;
    let reports = read_reports(dir);
    timing.rt_granted = reports.iter().filter(|r| r.name == "plant" || r.name.starts_with("controller-")).count() > n
        && reports.iter().all(|r| r.rt_requested && r.rt.pinned && r.rt.fifo && r.rt.locked);
    // The plant's own lateness, apart from the robots' (none from a killed plant).
    let period_ns = (s.period_s * 1e9).round() as u64;
    let plant = reports
        .iter()
        .find(|r| r.name == "plant")
        .and_then(|r| r.plant.as_ref())
        .map(|p| PlantTiming::from_report(p, period_ns));
    if let Some(t) = &plant {
        timing.slip_ms = Some(t.slip_ms);
        timing.slip_own_ms = Some(t.slip_own_ms);
        timing.real_time_factor = Some(t.real_time_factor);
        timing.plant_stalls = Some(t.plant_stalls.clone());
        timing.own_overruns = Some(t.own_overruns.clone());
    }
    let plant = plant.unwrap_or_default();
    // The merged timing as the single-recorder files a run normally has.
    let (json, hlog) = (dir.join("timing.json"), dir.join("timing.hlog"));
    std::fs::write(&json, serde_json::to_string_pretty(&timing)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let mut log = std::fs::File::create(&hlog).with_context(|| format!("creating {}", hlog.display()))?;
    let refs: Vec<(&str, &LatencyHistogram)> = hs.iter().map(|(t, h)| (t.as_str(), h)).collect();
    write_interval_log(&mut log, s.duration_s, &refs).with_context(|| format!("writing {}", hlog.display()))?;
    // Ticks: the plant's report, or (a killed plant) the last tick recorded.
    let ticks_run = reports.iter().find(|r| r.name == "plant").and_then(|r| r.plant.as_ref()).map(|p| p.ticks);
    let ticks_col = load.col("tick");
    let recorded = load.rows() as u64;
    let last_tick = ticks_col.last().map_or(0, |t| *t as u64);
    let ticks_run = ticks_run.unwrap_or(last_tick + 1);
    let gaps = crate::record::missing_ranges(ticks_col, ticks_run);
    let mut mcap_messages = 0;
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("recording") && name.ends_with(".mcap") {
            if let Ok(bytes) = std::fs::read(e.path()) {
                mcap_messages +=
                    mcap::MessageStream::new(&bytes).map(|s| s.take_while(|m| m.is_ok()).count()).unwrap_or(0) as u64;
            }
        }
    }
    // `ticks` is the ticks run; what the recorder missed is said, never hidden (exit 4).
    sm.ticks = ticks_run;
    sm.complete = gaps.is_empty();
    sm.timing = Some(serde_json::to_value(&timing)?);
    sm.recorder = Some(serde_json::json!({
        "ticks_recorded": recorded,
        "ticks_run": ticks_run,
        "missed": gaps.iter().map(|[a, b]| b - a + 1).sum::<u64>(),
        "gaps": gaps,
        "restarts": recorder_restarts,
        "mcap_messages": mcap_messages,
    }));
    if !injections.is_empty() {
        let outcomes = outcomes(s, &robots, &load, n, injections, restarts, recorder_restarts, &plant.episodes);
        sm.faults = Some(serde_json::to_value(outcomes)?);
    }
    // Incidents, whoever caused them.
    let mut incidents = incidents::from_series(&robots, &load, n, s.period_s);
    incidents.extend(plant.incidents(period_ns));
    incidents.extend(restarted.iter().filter_map(|r| {
        let first = r.died_tick.or(r.started_tick)?;
        let last = r.started_tick.unwrap_or(first).max(first);
        Some(Incident {
            kind: if r.robot.is_some() { IncidentKind::Restart } else { IncidentKind::RecorderRestart },
            robot: r.robot,
            first_tick: first,
            last_tick: last,
            duration_ms: (last - first + 1) as f64 * s.period_s * 1e3,
        })
    }));
    incidents::sort(&mut incidents);
    sm.incidents = incidents;
    Ok(sm)
}

/// When each fault was detected and recovered from, and what it cost, from the series (and,
/// for a stalled plant, from its stall episodes).
#[allow(clippy::too_many_arguments)]
fn outcomes(
    s: &Scenario,
    robots: &Table,
    load: &Table,
    n: usize,
    injections: &[Injection],
    restarts: &[u32],
    recorder_restarts: u32,
    plant_stalls: &[StallEpisode],
) -> Vec<FaultOutcome> {
    let ticks = load.col("tick");
    let track = load.col("tracking_error_m");
    let (safe, late, rejected) = (robots.col("safe"), robots.col("late"), robots.col("rejected"));
    let force_err = |row: usize| {
        let g = |c: &str| robots.col(c)[row];
        ((g("f_tau") - g("fsd_tau")).powi(2) + (g("f_x") - g("fsd_x")).powi(2) + (g("f_y") - g("fsd_y")).powi(2)).sqrt()
    };
    let row_of = |tick: u64| ticks.iter().position(|&t| t as u64 >= tick);
    let per_second = (1.0 / s.period_s).round() as u64;
    injections
        .iter()
        .map(|inj| {
            let f = &inj.fault;
            let planned = (f.at_s / s.period_s).round() as u64;
            let injected = inj.injected_tick.or(if f.kind.by_launcher() { None } else { Some(planned) });
            let mut o = FaultOutcome {
                kind: f.kind.name().into(),
                robot: f.robot,
                injected_tick: injected,
                detected_tick: inj.detected_tick,
                safe_tick: None,
                recovered_tick: None,
                restarts: f.robot.map_or(0, |r| restarts[r]),
                peak_tracking_error_m: 0.0,
                peak_force_error_n: 0.0,
                ticks_lost: 0,
            };
            let Some(start) = injected.and_then(row_of) else { return o };
            if f.kind == FaultKind::ClockJump {
                // The commands stay valid and on time: nothing in the plant can see it (a late
                // command now would be the machine's, not the fault's). Only its cost is measured.
            } else if let Some(r) = f.robot {
                let i = r - 1;
                let at = |row: usize| row * n + i;
                let changed = |row: usize| {
                    row > 0 && (late[at(row)] > late[at(row - 1)] || rejected[at(row)] > rejected[at(row - 1)])
                };
                let detected = (start..load.rows()).find(|&row| changed(row) || safe[at(row)] > 0.0);
                o.detected_tick = detected.map(|row| ticks[row] as u64);
                o.safe_tick = (start..load.rows()).find(|&row| safe[at(row)] > 0.0).map(|row| ticks[row] as u64);
                if let Some(d) = detected {
                    // Recovered: on time, valid and out of safe mode for 10 ticks in a row.
                    const CALM: usize = 10;
                    o.recovered_tick = (d + 1..load.rows().saturating_sub(CALM))
                        .find(|&row| (row..row + CALM).all(|q| safe[at(q)] == 0.0 && !changed(q)))
                        .map(|row| ticks[row] as u64);
                }
            } else if f.kind == FaultKind::StallPlant {
                // Seen by the plant itself: the stall episode that the pause is (it woke late);
                // over when the ticks run on time again. A robot in safe mode meanwhile would be
                // the machine's stall charged to a controller.
                let tick = injected.unwrap_or(0);
                if let Some(e) = plant_stalls.iter().find(|e| e.last_tick >= tick) {
                    o.detected_tick = Some(e.first_tick.max(tick));
                    o.recovered_tick = Some(e.last_tick + 1);
                }
                let end = o.recovered_tick.map_or(load.rows(), |t| row_of(t + per_second).unwrap_or(load.rows()));
                o.safe_tick =
                    (start..end).find(|&row| (0..n).any(|i| safe[row * n + i] > 0.0)).map(|row| ticks[row] as u64);
            } else if f.kind == FaultKind::StallRecorder {
                // Nothing in the loops sees it; what it cost is what the recording misses.
                let pause_end = injected.unwrap_or(0) + (f.duration_s.unwrap_or(0.0) / s.period_s) as u64;
                o.ticks_lost = (start.max(1)..load.rows())
                    .filter(|&row| ticks[row - 1] as u64 <= pause_end + per_second)
                    .map(|row| (ticks[row] - ticks[row - 1]) as u64 - 1)
                    .sum();
            } else if f.kind == FaultKind::KillRecorder {
                // Recovered when the restarted recorder's rows resume; lost what is missing.
                let gap_start = (start.max(1)..load.rows()).find(|&row| ticks[row] - ticks[row - 1] > 1.0);
                o.ticks_lost = gap_start.map_or(0, |row| (ticks[row] - ticks[row - 1]) as u64 - 1);
                o.recovered_tick = o.detected_tick.map(|d| d.max(gap_start.map_or(d, |row| ticks[row] as u64)));
                o.restarts = recorder_restarts;
            }
            let end_tick = o.recovered_tick.map_or(u64::MAX, |t| t + per_second);
            let end = row_of(end_tick).unwrap_or(load.rows());
            for (row, tr) in track.iter().enumerate().take(end).skip(start) {
                o.peak_tracking_error_m = o.peak_tracking_error_m.max(*tr);
                for i in 0..n {
                    o.peak_force_error_n = o.peak_force_error_n.max(force_err(row * n + i));
                }
            }
            o
        })
        .collect()
}
