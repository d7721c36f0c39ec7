//! `cotransport run`: the launcher's supervision of a real-time run.
//!
//! [`run`] is a short sequence of named steps: claim the domain, prepare the run directory
//! (with the run's configuration in `run.json`, which every process reads), start the
//! processes, supervise them, shut them down, summarize, report. The supervision is a
//! [`Supervisor`] with its processes by name ([`Processes`]: the plant, the recorder, one
//! controller per [`RobotId`]), a [`FaultInjector`] and a [`Restarts`] policy:
//! - the injector injects the faults that are the launcher's (`kill`, `stall`,
//!   `kill-recorder`, `kill-plant`, `stall-plant`, `stall-recorder`) when the plant reaches
//!   their tick (its status page; the plant writes its epoch before the warm-up, the clock
//!   until its first tick);
//! - the restart policy restarts a controller that died (`on-failure`, with a maximum count
//!   and a back-off; the new one rejoins the running domain and starts bumpless) and a
//!   recorder that died (it appends to the series; the services' history bridges the gap);
//! - the run ends when the plant ends (normally, on a stop, or by dying).
//!
//! At the end — and on every other way out: an error, a panic — the processes are stopped in
//! order, whatever does not stop is killed by pid, the staged files are moved into the run
//! directory and what killed recorders left is repaired ([`crate::domains::rescue`]), only then
//! are the domain's files removed; the run's summary is written from the series (so it covers
//! every recorder's part), with the merged timing, the plant's own stalls, the faults (when each
//! was injected, detected and recovered from) and the incidents ([`cotransport_record::incidents`]).
//!
//! Exit codes: 0 the run completed (incidents and survived faults included: the summary says
//! what happened), 1 it failed (a process, the summary, leftover files), 2 bad input (nothing
//! started; a plant that refused its input before the start, exit 2, included), 3 the plant died, 4 the recording misses ticks, 130 interrupted.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use cotransport_runtime::domain::DomainError;
use cotransport_runtime::stats::{read_interval_log, write_interval_log, LatencyHistogram};
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::{monotonic_ns, Domain};

use crate::config::{RunConfig, Supervision};
use crate::domains::{refusal, Rescued};
use cotransport_record::output::{fresh_run_dir, print_summary, write_summary};
use cotransport_scenario::{ConfigError, RobotId};
// The domains' listing, where the launcher's users have found it.
use crate::config::Placement;
pub use crate::domains::{list_domains, stale_domains, RunDescriptor};
use crate::processes::{read_reports, staging_dir};
use crate::progress;
use cotransport_record::faults::FaultOutcome;
use cotransport_record::incidents::{self, Incident, IncidentKind, PlantTiming, StallEpisode};
use cotransport_record::series::read_series;
use cotransport_record::summary::{RecorderSummary, TransportSummary};
use cotransport_record::summary::{Summary, Table};
use cotransport_record::timing::{Allocations, Timing};
use cotransport_scenario::faults::{Fault, FaultKind, Target};
use cotransport_scenario::scenario::{RestartPolicy, Scenario};

/// Where a run's results go and what is printed (`cotransport run`'s output flags).
#[derive(Clone, Debug, Default)]
pub struct Output {
    /// The run directory [default: `runs/<scenario>-<mode>-<time>`].
    pub out: Option<PathBuf>,
    /// Also write the summary JSON here.
    pub summary_json: Option<PathBuf>,
    /// Write PNG plots into the run directory.
    pub plots: bool,
    /// Print only the summary JSON.
    pub json: bool,
    /// Print nothing but errors.
    pub quiet: bool,
}

impl Output {
    /// Whether the human lines are printed.
    fn human(&self) -> bool {
        !self.json && !self.quiet
    }
}

/// A started process of the run. One dropped while it runs is killed (and reaped).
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

    /// Kills it now (SIGCONT, SIGKILL) and reaps it.
    fn kill(&mut self) -> ExitStatus {
        self.signal(libc::SIGCONT);
        self.signal(libc::SIGKILL);
        self.end(Duration::ZERO)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.status.is_none() {
            self.kill();
        }
    }
}

/// How long the recorder may take to finish its files once asked (SIGTERM).
const RECORDER_GRACE: Duration = Duration::from_secs(10);

/// How long the recorder may take, once the plant has ended, to write the series from the bag
/// and its summary: a minute, or more for a long run (2 µs per robot-tick measured on this
/// project's VM — 715 ms for 2 min of 3 robots — allowed 20 µs, ten times that).
fn recorder_finish_grace(cfg: &RunConfig) -> Duration {
    let s = &cfg.scenario;
    let robot_ticks = (s.duration_s / s.period_s) * s.robots.len() as f64;
    Duration::from_secs(60).max(Duration::from_secs_f64(robot_ticks * 20e-6))
}

/// How the launcher starts the run's processes. Their command lines are the documented
/// `cotransport plant|controller|record --domain D …` with only the process's own flags: each
/// reads the run's configuration from the domain (docs/RUNTIME.md, "The run's configuration").
struct Spawner {
    exe: PathBuf,
    dir: PathBuf,
    domain: String,
    wrapper: Option<String>,
    /// `--controller-program`s, at each robot's index.
    programs: Vec<Option<PathBuf>>,
    /// `--plant-program`.
    plant_program: Option<PathBuf>,
}

impl Spawner {
    fn new(cfg: &RunConfig, dir: &Path) -> Result<Self> {
        Ok(Self {
            exe: std::env::current_exe().context("locating the cotransport binary")?,
            dir: dir.to_path_buf(),
            domain: cfg.domain.clone().unwrap_or_default(),
            wrapper: cfg.controller_wrapper.clone(),
            programs: cfg.controller_programs.clone(),
            plant_program: cfg.plant_program.clone(),
        })
    }

    /// The epoch file the plant writes (CLOCK_MONOTONIC ns of tick 0).
    fn epoch_file(&self) -> PathBuf {
        self.dir.join("processes").join("epoch")
    }

    fn report(&self, name: &str) -> String {
        self.dir.join("processes").join(format!("{name}.json")).display().to_string()
    }

    /// The plant and the recorder lead with the flags by which their run is found (`plant
    /// --expect-recorder --epoch-file <run>/processes/epoch`, `record --out <run>`), as an
    /// operator's `pgrep -f` and the tests look for them. A `--plant-program` gets the same
    /// arguments after its path (no `plant`) and the environment of module
    /// [`crate::plant_program`].
    fn plant(&self) -> Result<Proc> {
        let epoch = self.epoch_file().display().to_string();
        let report = self.report("plant");
        let flags = ["--expect-recorder", "--epoch-file", &epoch, "--domain", &self.domain, "--report", &report];
        let Some(program) = &self.plant_program else {
            return self.spawn("plant", &[], &[&["plant"][..], &flags[..]].concat());
        };
        let env = [
            (crate::plant_program::ENV_DOMAIN, self.domain.clone()),
            (crate::plant_program::ENV_RUN_DIR, self.dir.display().to_string()),
        ];
        self.spawn_program(program, "plant", &[], &flags, &env)
    }

    fn recorder(&self, instance: u32) -> Result<Proc> {
        let (out, instance) = (self.dir.display().to_string(), instance.to_string());
        self.spawn("recorder", &[], &["record", "--out", &out, "--instance", &instance, "--domain", &self.domain])
    }

    /// Robot `robot`'s controller: `cotransport controller --robot I [--rejoin] --domain D
    /// --report FILE`, or its `--controller-program` with the same arguments after the
    /// program's path (no `controller`) and the environment of module [`crate::program`].
    fn controller(&self, robot: RobotId, rejoin: bool) -> Result<Proc> {
        let name = crate::processes::controller_name(robot);
        let report = self.report(&name);
        let number = robot.to_string();
        let program = self.programs.get(robot.index()).and_then(|p| p.as_deref());
        let mut args = if program.is_some() { vec![] } else { vec!["controller"] };
        args.extend(["--robot", &number]);
        if rejoin {
            args.push("--rejoin");
        }
        args.extend(["--domain", &self.domain, "--report", &report]);
        // `--controller-wrapper`, per robot.
        let wrapper: Vec<String> = self
            .wrapper
            .as_deref()
            .map(|w| w.split_whitespace().map(|p| p.replace("{robot}", &number)).collect())
            .unwrap_or_default();
        let env = [
            (crate::program::ENV_DOMAIN, self.domain.clone()),
            (crate::program::ENV_ROBOT, number.clone()),
            (crate::program::ENV_RUN_DIR, self.dir.display().to_string()),
        ];
        self.spawn_program(program.unwrap_or(&self.exe), &name, &wrapper, &args, &env)
    }

    /// The centralized baseline's one controller: `cotransport controller --centralized
    /// --domain D --report <run>/processes/controller-centralized.json`.
    fn centralized(&self) -> Result<Proc> {
        let name = crate::processes::CENTRALIZED_CONTROLLER;
        let report = self.report(name);
        self.spawn(name, &[], &["controller", "--centralized", "--domain", &self.domain, "--report", &report])
    }

    /// Spawns the binary with `args` in its own process group, its output appended to
    /// `logs/<name>.log`, through `wrapper` (a command that execs it, e.g. `ip netns exec NS`)
    /// when not empty.
    fn spawn(&self, name: &str, wrapper: &[String], args: &[&str]) -> Result<Proc> {
        self.spawn_program(&self.exe, name, wrapper, args, &[])
    }

    /// [`Spawner::spawn`] for `program`, with `env` set.
    fn spawn_program(
        &self,
        program: &Path,
        name: &str,
        wrapper: &[String],
        args: &[&str],
        env: &[(&str, String)],
    ) -> Result<Proc> {
        let path = self.dir.join("logs").join(format!("{name}.log"));
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        use std::os::unix::process::CommandExt;
        let mut cmd = match wrapper.split_first() {
            Some((first, rest)) => {
                let mut c = Command::new(first);
                c.args(rest).arg(program);
                c
            }
            None => Command::new(program),
        };
        let child = cmd
            .args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(log.try_clone().with_context(|| format!("duplicating the descriptor of {}", path.display()))?)
            .stderr(log)
            .process_group(0)
            .spawn()
            .with_context(|| format!("starting the {name} process ({})", program.display()))?;
        Ok(Proc { child, status: None })
    }
}

/// The run's processes, by name. Dropped (an early error, a panic), they are stopped in order
/// ([`Processes::stop`]).
struct Processes {
    plant: Proc,
    recorder: Proc,
    /// One per robot, at its [`RobotId::index`] (none for the centralized baseline).
    controllers: Vec<Proc>,
    /// The centralized baseline's one controller, wired to every robot (`law = "centralized"`).
    centralized: Option<Proc>,
}

impl Processes {
    /// Starts the plant, the recorder (instance 1) and every robot's controller (whatever was
    /// started is killed if one cannot be).
    /// `centralized`: one controller for every robot instead.
    fn start(spawner: &Spawner, robots: impl Iterator<Item = RobotId>, centralized: bool) -> Result<Self> {
        let plant = spawner.plant()?;
        let recorder = spawner.recorder(1)?;
        if centralized {
            let one = spawner.centralized()?;
            return Ok(Self { plant, recorder, controllers: Vec::new(), centralized: Some(one) });
        }
        let controllers = robots.map(|r| spawner.controller(r, false)).collect::<Result<Vec<_>>>()?;
        Ok(Self { plant, recorder, controllers, centralized: None })
    }

    fn controller(&mut self, robot: RobotId) -> &mut Proc {
        &mut self.controllers[robot.index()]
    }

    /// The process a launcher-side fault hits.
    fn target(&self, t: Target) -> Option<&Proc> {
        match t {
            Target::Plant => Some(&self.plant),
            Target::Recorder => Some(&self.recorder),
            Target::Controller(r) => self.controllers.get(r.index()),
        }
    }

    /// Ends what still runs: the plant and the controllers first (killed: nothing new reaches
    /// the recorder), then the recorder, asked (SIGTERM) to finish its files.
    fn stop(&mut self) {
        for p in std::iter::once(&mut self.plant).chain(self.controllers.iter_mut()).chain(self.centralized.iter_mut())
        {
            p.kill();
        }
        self.recorder.signal(libc::SIGCONT);
        self.recorder.signal(libc::SIGTERM);
        self.recorder.end(RECORDER_GRACE);
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The claimed domain and its run directory. Ended on every way out (the run's end, an early
/// return, a panic): what the recorder staged is moved into the run directory and repaired,
/// and only then are the domain's files removed.
struct DomainGuard {
    domain: Domain,
    dir: PathBuf,
    /// The recorder's staging directory, if it stages.
    stage: Option<PathBuf>,
    robots: usize,
    ended: bool,
}

impl DomainGuard {
    /// Keeps the recording (see [`crate::domains::rescue`]) and removes the domain's files
    /// (also when the recording could not be moved: it stays staged, and `cotransport clean`
    /// tries again). The processes must have ended.
    fn end(&mut self) -> Result<Rescued> {
        self.ended = true;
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

impl Drop for DomainGuard {
    fn drop(&mut self) {
        if !self.ended {
            if let Err(e) = self.end() {
                eprintln!("error: {e:#}");
            }
        }
    }
}

fn log_tail(dir: &Path, name: &str) -> String {
    let text = std::fs::read_to_string(dir.join("logs").join(format!("{name}.log"))).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(3)..].join(" | ")
}

/// What a process said last in its log, as `": …"` to append to a message (nothing when it
/// said nothing, e.g. SIGKILLed).
fn said_in_log(dir: &Path, name: &str) -> String {
    let tail = log_tail(dir, name);
    if tail.is_empty() {
        tail
    } else {
        format!(": {tail}")
    }
}

/// The last error a process said in its log (its `error: …` line, without the prefix).
fn error_in_log(dir: &Path, name: &str) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("logs").join(format!("{name}.log"))).ok()?;
    text.lines().rev().find_map(|l| l.strip_prefix("error: ")).map(String::from)
}

/// What the controllers that failed said last as their error, as `"; robot 2's controller: …"`
/// (robots that said the same thing together): beside the plant's "did not connect", the
/// controller's side says why (e.g. no plant at the address it was given).
fn failed_controllers_said(dir: &Path, ends: &[ExitStatus]) -> String {
    let mut said: Vec<(Vec<usize>, String)> = Vec::new();
    for robot in ends.iter().enumerate().filter(|(_, st)| !st.success()).map(|(i, _)| i + 1) {
        let Some(error) = error_in_log(dir, &crate::processes::controller_name(robot)) else { continue };
        match said.iter_mut().find(|(_, e)| *e == error) {
            Some((robots, _)) => robots.push(robot),
            None => said.push((vec![robot], error)),
        }
    }
    said.iter()
        .map(|(robots, error)| match robots.as_slice() {
            [one] => format!("; robot {one}'s controller: {error}"),
            many => {
                let list: Vec<String> = many.iter().map(usize::to_string).collect();
                format!("; the controllers of robots {}: {error}", list.join(", "))
            }
        })
        .collect()
}

/// A fault of the run: one the launcher injects, or one the controllers inject on their own.
struct Injection {
    fault: Fault,
    done: bool,
    injected_tick: Option<u64>,
    detected_tick: Option<u64>,
    /// When a stopped process is let go (CLOCK_MONOTONIC ns).
    cont_at: Option<u64>,
}

/// The launcher's fault injection: it signals the process a fault targets when the plant
/// reaches the fault's tick, and lets a stopped one go after its duration.
struct FaultInjector {
    injections: Vec<Injection>,
    period_s: f64,
}

impl FaultInjector {
    fn new(faults: &[Fault], period_s: f64) -> Self {
        let injections = faults
            .iter()
            .map(|f| Injection { fault: *f, done: false, injected_tick: None, detected_tick: None, cont_at: None })
            .collect();
        Self { injections, period_s }
    }

    /// Injects the launcher's faults whose tick has come (the plant is at `tick`), and lets
    /// the stopped processes go whose pause is over — whatever the plant's tick (a stopped
    /// plant's does not move).
    fn step(&mut self, tick: Option<u64>, procs: &Processes) {
        let now = monotonic_ns();
        if let Some(tick) = tick {
            for inj in self.injections.iter_mut().filter(|i| !i.done && i.fault.kind().by_launcher()) {
                if tick < inj.fault.at_tick(self.period_s) {
                    continue;
                }
                inj.done = true;
                inj.injected_tick = Some(tick);
                let Some(p) = inj.fault.target().and_then(|t| procs.target(t)) else { continue };
                match inj.fault.pause_s() {
                    Some(pause) => {
                        p.signal(libc::SIGSTOP);
                        // For its whole duration of wall time from when it began (this loop
                        // may notice `at` a few ms late; the injected tick says when).
                        inj.cont_at = Some(now + (pause * 1e9) as u64);
                    }
                    None => p.signal(libc::SIGKILL),
                }
            }
        }
        for inj in self.injections.iter_mut().filter(|i| i.cont_at.is_some_and(|c| now >= c)) {
            if let Some(p) = inj.fault.target().and_then(|t| procs.target(t)) {
                p.signal(libc::SIGCONT);
            }
            inj.cont_at = None;
        }
    }

    fn injected(&self, kind: FaultKind) -> bool {
        self.injections.iter().any(|i| i.fault.kind() == kind && i.done)
    }

    /// The recorder died at `tick`: a `kill-recorder` not yet seen is seen now. Whether the
    /// launcher killed it.
    fn recorder_died(&mut self, tick: Option<u64>) -> bool {
        if let Some(inj) =
            self.injections.iter_mut().find(|i| i.fault.kind() == FaultKind::KillRecorder && i.detected_tick.is_none())
        {
            inj.detected_tick = tick;
        }
        self.injected(FaultKind::KillRecorder)
    }

    /// The plant ended at `tick`: a `kill-plant` is seen then.
    fn plant_ended(&mut self, tick: Option<u64>) {
        if let Some(inj) = self.injections.iter_mut().find(|i| i.fault.kind() == FaultKind::KillPlant && i.done) {
            inj.detected_tick = tick;
        }
    }
}

/// A process the launcher restarted: a robot's controller, or (`robot: None`) the recorder.
struct Restarted {
    robot: Option<RobotId>,
    /// The plant's tick when the launcher saw it dead.
    died_tick: Option<u64>,
    /// … and when it started the new one.
    started_tick: Option<u64>,
}

/// A dead process waiting for its restart: when it may be restarted, and the tick it died.
type Pending = Option<(Instant, Option<u64>)>;

/// The restart policy at work: a dead controller is restarted after the back-off (policy
/// `on-failure`, at most `max_restarts` times) or left dead; a dead recorder likewise (it
/// appends to the series; the services' history bridges the gap).
struct Restarts {
    policy: Supervision,
    /// Per robot: restarts so far, a pending restart, given up on.
    controller_count: Vec<u32>,
    controller_pending: Vec<Pending>,
    lost_for_good: Vec<RobotId>,
    recorder_count: u32,
    recorder_instance: u32,
    recorder_pending: Pending,
    /// Why the recorder is given up on.
    recorder_gone: Option<String>,
    restarted: Vec<Restarted>,
}

impl Restarts {
    fn new(policy: Supervision, robots: usize) -> Self {
        Self {
            policy,
            controller_count: vec![0; robots],
            controller_pending: vec![None; robots],
            lost_for_good: Vec::new(),
            recorder_count: 0,
            recorder_instance: 1,
            recorder_pending: None,
            recorder_gone: None,
            restarted: Vec::new(),
        }
    }

    fn backoff(&self) -> Duration {
        Duration::from_secs_f64(self.policy.backoff_s)
    }

    /// Restarts of `robot`'s controller.
    fn of(&self, robot: RobotId) -> u32 {
        self.controller_count[robot.index()]
    }

    /// A dead recorder: restarted after the back-off, at most `max_restarts` times (no restart
    /// loop). `quiet` (a failure is already reported) keeps its warning back.
    fn recorder(&mut self, s: &mut SupervisionRound<'_>, quiet: bool) -> Result<()> {
        if self.recorder_gone.is_some() {
            return Ok(());
        }
        let Some(st) = s.procs.recorder.poll() else { return Ok(()) };
        if st.success() {
            return Ok(());
        }
        match self.recorder_pending {
            None => {
                let died = s.clock.tick();
                let killed_by_us = s.injector.recorder_died(died);
                let why = died_of(&st);
                let tail = log_tail(&s.spawner.dir, "recorder");
                if self.recorder_count >= self.policy.max_restarts {
                    let n = self.recorder_count;
                    s.pb.suspend(|| {
                        eprintln!(
                            "warning: the recorder died ({why}): {tail}; it was restarted {n} times (--max-restarts): the rest of the run is not recorded"
                        )
                    });
                    self.recorder_gone = Some(why);
                } else {
                    if !killed_by_us && !quiet {
                        s.pb.suspend(|| eprintln!("warning: the recorder died ({why}): {tail}; restarting it"));
                    }
                    self.recorder_pending = Some((Instant::now() + self.backoff(), died));
                }
            }
            Some((at, died)) if Instant::now() >= at => {
                self.recorder_pending = None;
                self.recorder_instance += 1;
                self.recorder_count += 1;
                s.procs.recorder = s.spawner.recorder(self.recorder_instance)?;
                self.restarted.push(Restarted { robot: None, died_tick: died, started_tick: s.clock.tick() });
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// Dead controllers: restarted after the back-off (policy `on-failure`), or left dead.
    fn controllers(&mut self, s: &mut SupervisionRound<'_>) -> Result<()> {
        for r in RobotId::all(self.controller_count.len()) {
            let Some(st) = s.procs.controller(r).poll() else { continue };
            if st.success() || self.lost_for_good.contains(&r) {
                continue;
            }
            let i = r.index();
            match self.controller_pending[i] {
                None if self.policy.restart == RestartPolicy::OnFailure
                    && self.controller_count[i] < self.policy.max_restarts =>
                {
                    self.controller_pending[i] = Some((Instant::now() + self.backoff(), s.clock.tick()));
                }
                None => {
                    s.pb.suspend(|| {
                        eprintln!(
                            "warning: controller {r} died ({st}) and is not restarted: robot {r} stays in safe mode"
                        )
                    });
                    self.lost_for_good.push(r);
                }
                Some((at, died)) if Instant::now() >= at => {
                    self.controller_pending[i] = None;
                    self.controller_count[i] += 1;
                    *s.procs.controller(r) = s.spawner.controller(r, true)?;
                    self.restarted.push(Restarted { robot: Some(r), died_tick: died, started_tick: s.clock.tick() });
                }
                Some(_) => {}
            }
        }
        Ok(())
    }
}

/// The launcher's handles a round of supervision (the restart policy) works with.
struct SupervisionRound<'a> {
    procs: &'a mut Processes,
    spawner: &'a Spawner,
    clock: &'a RunClock,
    injector: &'a mut FaultInjector,
    pb: &'a indicatif::ProgressBar,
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

/// `cotransport run`: the whole real-time run of `cfg` (built and validated by
/// `cotransport::cli::run_config`).
pub fn run(mut cfg: RunConfig, out: &Output) -> Result<ExitCode> {
    let domain = claim_domain(&mut cfg)?;
    // The links' certificates before the run directory: a bad --certs leaves an earlier run
    // in --out as it was.
    if let Err(e) = crate::links::prepare(&cfg, &domain) {
        let _ = domain.remove_files();
        return Err(e.into());
    }
    let guard = prepare_run_dir(&mut cfg, domain, out)?;
    let mut sup = Supervisor::start(cfg, guard, out)?;
    sup.supervise()?;
    let ending = sup.shut_down();
    let summary = sup.summarize(&ending);
    sup.report(summary, ending, out)
}

/// Claims the run's domain (its `--domain`, or a fresh one) after checking that nothing holds
/// it and that the run fits in shared memory; records it, and the recorder's staging
/// directory, in `cfg`.
fn claim_domain(cfg: &mut RunConfig) -> Result<Domain> {
    let domain = match &cfg.domain {
        Some(d) => Domain::named(d).map_err(|e| ConfigError::Domain(e.to_string()))?,
        None => Domain::unique(),
    };
    if let Some(why) = refusal(&domain) {
        bail!(ConfigError::Domain(why));
    }
    // Shared memory before anything exists: a run that would not fit is refused now.
    let stage = staging_dir(&cfg.scenario, &domain, cfg.no_stage);
    crate::processes::shm_preflight(&cfg.scenario, &cfg.placement, stage.is_some())?;
    // The staging root's name in /dev/shm is predictable: one that another user made first (a
    // directory, a symbolic link) is refused now, by name, not when the recorder starts.
    let stage_root = cotransport_runtime::domain::stage_root();
    if stage.is_some() && std::fs::symlink_metadata(&stage_root).is_ok() {
        cotransport_runtime::domain::private_dir(&stage_root)?;
    }
    // The claim: of two launchers that start in one domain at once, one creates its root.
    match domain.create_root() {
        Ok(_) => {}
        Err(DomainError::Taken { .. }) => bail!(ConfigError::Domain(refusal(&domain).unwrap_or_else(|| format!(
            "domain {} is being started by another run; pick another --domain",
            domain.id()
        )))),
        Err(e) => return Err(e.into()),
    }
    cfg.domain = Some(domain.id().into());
    cfg.stage = stage;
    Ok(domain)
}

/// Creates the run directory (its `scenario.toml`, `logs/`, `processes/`) and writes the run's
/// descriptor, with its configuration, to the domain's root and the run directory: what every
/// process reads. From here on the domain is ended on every way out.
fn prepare_run_dir(cfg: &mut RunConfig, domain: Domain, out: &Output) -> Result<DomainGuard> {
    // The disk before the run directory: a run whose recording would not fit is refused now.
    let planned = out.out.clone().unwrap_or_else(|| PathBuf::from(cotransport_record::output::RUNS_DIR));
    if let Err(e) = crate::processes::disk_preflight(&cfg.scenario, &planned) {
        let _ = domain.remove_files();
        return Err(e);
    }
    let dir = match fresh_run_dir(out.out.as_deref(), &cfg.scenario.name, cfg.placement.mode.name()) {
        Ok(dir) => dir,
        Err(e) => {
            let _ = domain.remove_files();
            return Err(e);
        }
    };
    let guard = DomainGuard {
        domain: domain.clone(),
        dir: dir.clone(),
        stage: cfg.stage.clone(),
        robots: cfg.scenario.robots.len(),
        ended: false,
    };
    let scenario_file = dir.join("scenario.toml");
    std::fs::write(&scenario_file, &cfg.scenario.text)
        .with_context(|| format!("writing {}", scenario_file.display()))?;
    for sub in ["logs", "processes"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
    }
    // Absolute: an observer started elsewhere reads the same files.
    cfg.run_dir = Some(std::fs::canonicalize(&dir).unwrap_or_else(|_| dir.clone()));
    let descriptor = serde_json::to_string_pretty(&RunDescriptor::new(cfg))? + "\n";
    for p in [domain.root().join("run.json"), dir.join("run.json")] {
        std::fs::write(&p, &descriptor).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(guard)
}

/// How the supervision ended.
struct Ending {
    interrupted: bool,
    plant_status: ExitStatus,
    plant_died: bool,
    died_at: Option<u64>,
    rec_status: ExitStatus,
    failure: Option<String>,
    /// The plant's last words in its log, when it died (a hardware fault's emergency stop).
    plant_said: String,
    /// The plant refused its input before the start (its exit 2: a plant program's hardware
    /// for another number of robots, a configuration it rejects): the run's exit is 2 too.
    bad_input: bool,
    leftovers: Vec<PathBuf>,
}

/// The launcher at work: the run's processes by name, its fault injector and restart policy.
/// (Field order is drop order: on an early way out the processes stop before the domain's
/// guard keeps the recording and removes the domain's files.)
struct Supervisor {
    procs: Processes,
    guard: DomainGuard,
    cfg: RunConfig,
    spawner: Spawner,
    clock: RunClock,
    injector: FaultInjector,
    restarts: Restarts,
    pb: indicatif::ProgressBar,
    interrupted: bool,
    failure: Option<String>,
    /// The centralized baseline's controller died (said once: every robot is then in safe mode).
    centralized_died: bool,
    /// When the processes were started.
    started: Instant,
    /// Why the plant was stopped before it made the domain's services, if it was.
    never_started: Option<String>,
}

impl Supervisor {
    /// Starts every process of the run (the launcher catches Ctrl-C and SIGTERM from now on).
    fn start(cfg: RunConfig, guard: DomainGuard, out: &Output) -> Result<Self> {
        crate::processes::catch_stop_signals();
        let spawner = Spawner::new(&cfg, &guard.dir)?;
        let centralized = cfg.scenario.law == cotransport_scenario::scenario::LawKind::Centralized;
        let procs = Processes::start(&spawner, cfg.robots(), centralized)?;
        let (s, p) = (&cfg.scenario, &cfg.placement);
        if out.human() {
            eprintln!(
                "running {} with {} robots in domain {} ({} mode, {} time, plant on core {:?}, controllers on {:?}){}",
                s.name,
                s.robots.len(),
                guard.domain.id(),
                p.mode.name(),
                p.time.name(),
                p.plant_core,
                p.controller_cores,
                if s.faults.is_empty() { String::new() } else { format!(", {} faults", s.faults.len()) }
            );
        }
        // Progress in the plant's ticks (hidden with --quiet, --json or no terminal); what the
        // loop prints meanwhile goes through `pb.suspend`.
        let pb = progress::bar_in(
            s.ticks(),
            &format!("run {}: starting", s.name),
            " ticks",
            progress::wanted(out.quiet, out.json),
        );
        Ok(Self {
            clock: RunClock::new(&guard.domain, &spawner.epoch_file(), cfg.period_ns()),
            injector: FaultInjector::new(&s.faults, s.period_s),
            // The centralized baseline's one process is not restarted (below).
            restarts: Restarts::new(cfg.supervision, if centralized { 0 } else { s.robots.len() }),
            centralized_died: false,
            started: Instant::now(),
            never_started: None,
            procs,
            guard,
            spawner,
            pb,
            interrupted: false,
            failure: None,
            cfg,
        })
    }

    /// The supervision loop, every 2 ms until the plant ends: a stop request, the run's clock
    /// and progress, the faults, the restarts.
    fn supervise(&mut self) -> Result<()> {
        let name = self.cfg.scenario.name.clone();
        let total = self.cfg.scenario.ticks();
        loop {
            if crate::processes::stop_requested() && !self.interrupted {
                self.interrupted = true;
                self.procs.plant.signal(libc::SIGTERM);
            }
            if self.clock.poll() {
                self.pb.set_message(format!("run {name}"));
            }
            let tick = self.clock.tick();
            if let Some(t) = tick {
                self.pb.set_position(t.min(total));
            }
            self.injector.step(tick, &self.procs);
            if self.procs.plant.poll().is_some() {
                return Ok(());
            }
            self.stop_a_plant_that_never_starts();
            let quiet = self.failure.is_some();
            let mut step = SupervisionRound {
                procs: &mut self.procs,
                spawner: &self.spawner,
                clock: &self.clock,
                injector: &mut self.injector,
                pb: &self.pb,
            };
            self.restarts.recorder(&mut step, quiet)?;
            self.restarts.controllers(&mut step)?;
            if let Some(st) = self.procs.centralized.as_mut().and_then(Proc::poll) {
                if !st.success() && !self.centralized_died {
                    self.centralized_died = true;
                    let said = said_in_log(&self.guard.dir, crate::processes::CENTRALIZED_CONTROLLER);
                    self.pb.suspend(|| {
                        eprintln!(
                            "warning: the centralized controller died ({st}){said}; it is not restarted, every robot stays in safe mode"
                        )
                    });
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// A plant program that has made no status page `--connect-timeout` after it was started
    /// (it never hands its hardware to the runtime, or hangs building it) is killed: the run did
    /// not start. (The built-in plant makes its page at once, and its own connect timeout
    /// covers what follows.)
    fn stop_a_plant_that_never_starts(&mut self) {
        let Some(program) = &self.cfg.plant_program else { return };
        let limit = Duration::from_secs_f64(self.cfg.connect_timeout_s);
        if self.clock.status.is_some() || self.never_started.is_some() || self.started.elapsed() < limit {
            return;
        }
        let what = format!("the plant program {}", program.display());
        self.never_started = Some(format!(
            "{what} made no services in domain {} within {:.1} s (--connect-timeout), and was stopped; \
             a plant program must hand its hardware to cotransport_run::plant_program::main (docs/RUNTIME.md, \
             \"Your own hardware\"){}",
            self.guard.domain.id(),
            limit.as_secs_f64(),
            said_in_log(&self.guard.dir, "plant")
        ));
        self.procs.plant.signal(libc::SIGKILL);
    }

    /// Stops everything in order once the plant has ended: the controllers stop on its last (or
    /// stop) sample or notice it is gone; the recorder flushes last; then the recording is kept
    /// and the domain's files are removed.
    fn shut_down(&mut self) -> Ending {
        self.pb.set_message(format!("run {}: stopping, writing the summary", self.cfg.scenario.name));
        let plant_status = self.procs.plant.end(Duration::ZERO);
        let died_at = self.clock.tick();
        // A plant that failed before its first tick (a controller that never connected, a
        // controller program that exits at once) did not die mid-run: the run did not start,
        // and the plant's own reason says why (exit 1, below).
        let failed_to_start = !plant_status.success() && !self.interrupted && died_at.is_none();
        let plant_died = !plant_status.success() && !self.interrupted && !failed_to_start;
        self.injector.plant_ended(died_at);
        let grace = Duration::from_secs_f64(self.cfg.plant_timeout_s + 1.0);
        let controller_ends: Vec<ExitStatus> = self.procs.controllers.iter_mut().map(|p| p.end(grace)).collect();
        // The centralized baseline's one controller is every robot's: its failure is the run's.
        let centralized = self.procs.centralized.as_mut().map(|p| p.end(grace)).filter(|st| !st.success());
        let rec_status = self.procs.recorder.end(recorder_finish_grace(&self.cfg));
        self.procs.stop();
        let mut failure = self.failure.take();
        if let Err(e) = self.guard.end() {
            failure = Some(format!("{e:#}"));
        }
        let leftovers = self.guard.domain.leftovers();
        let plant_reason = || {
            let said = error_in_log(&self.guard.dir, "plant").unwrap_or_else(|| log_tail(&self.guard.dir, "plant"));
            format!("the plant failed ({}): {said}", died_of(&plant_status))
        };
        if failed_to_start {
            let why = self.never_started.take().unwrap_or_else(plant_reason);
            let theirs = failed_controllers_said(&self.guard.dir, &controller_ends);
            failure = Some(format!("the run did not start: {why}{theirs}"));
        } else if plant_died && !self.injector.injected(FaultKind::KillPlant) && failure.is_none() {
            failure = Some(plant_reason());
        }
        if let (Some(st), None, false) = (centralized, &failure, plant_died) {
            failure = Some(format!(
                "the centralized controller failed ({st}){}; every robot was left in safe mode from then on",
                said_in_log(&self.guard.dir, crate::processes::CENTRALIZED_CONTROLLER)
            ));
        }
        let plant_said = if plant_died { said_in_log(&self.guard.dir, "plant") } else { String::new() };
        Ending {
            interrupted: self.interrupted,
            plant_status,
            plant_died,
            died_at,
            rec_status,
            failure,
            plant_said,
            bad_input: failed_to_start && plant_status.code() == Some(2),
            leftovers,
        }
    }

    /// The run's summary from the series (every recorder's part), timing, faults and the
    /// transport, written to the run directory; `None` (the failure says why) if there is none.
    fn summarize(&self, ending: &Ending) -> Result<Summary, String> {
        let (cfg, dir) = (&self.cfg, &self.guard.dir);
        let r = &self.restarts;
        let mut sm = match final_summary(cfg, dir, &self.injector.injections, r) {
            Ok(sm) => sm,
            Err(e) => {
                return Err(format!(
                    "no summary ({}): {e:#}; recorder: {}",
                    ending.rec_status,
                    log_tail(dir, "recorder")
                ))
            }
        };
        let p = &cfg.placement;
        if !p.zenoh_robots.is_empty() {
            let domain = &self.guard.domain;
            let reports = read_reports(dir);
            let bridges = reports.iter().find(|r| r.name == "plant").map(|r| r.bridges.clone()).unwrap_or_default();
            sm.transport = Some(TransportSummary {
                zenoh_robots: p.zenoh_robots.clone(),
                listen: p.listen_endpoints(domain),
                connect: cfg.robots().filter(|r| p.over_zenoh(*r)).map(|r| p.connect_endpoint(domain, r)).collect(),
                bridges,
                secure: !p.insecure,
            });
        }
        Ok(sm)
    }

    /// Writes and prints the summary, the plots and the outcome; the exit code.
    fn report(self, summary: Result<Summary, String>, mut ending: Ending, out: &Output) -> Result<ExitCode> {
        let dir = &self.guard.dir;
        let summary = match summary {
            Ok(sm) => Some(sm),
            Err(why) => {
                ending.failure.get_or_insert(why);
                None
            }
        };
        if let Some(sm) = &summary {
            write_summary(dir, out.summary_json.as_deref(), sm)?;
        }
        let figures = match (&summary, out.plots) {
            (Some(_), true) => cotransport_record::plots::run_figures(dir, &self.cfg.scenario.name)?,
            _ => Vec::new(),
        };
        self.pb.finish_and_clear();
        if let Some(sm) = &summary {
            if out.json {
                println!("{}", serde_json::to_string_pretty(sm)?);
            } else if !out.quiet {
                print_summary(sm);
                println!("run directory       {}", dir.display());
                println!("recording           {} (a ROS 2 bag: metadata.yaml, recording.mcap)", dir.display());
                for f in figures {
                    println!("plot                {}", f.display());
                }
            }
        }
        Ok(ExitCode::from(exit_code(&ending, summary.as_ref(), &self.cfg.placement, &self.guard.domain)))
    }
}

/// The run's exit code from how it ended, said on stderr.
fn exit_code(ending: &Ending, summary: Option<&Summary>, placement: &Placement, domain: &Domain) -> u8 {
    if !ending.leftovers.is_empty() {
        eprintln!("error: files of domain {} are left: {:?}", domain.id(), ending.leftovers);
        return 1;
    }
    if ending.plant_died {
        eprintln!(
            "error: the plant died ({}) at tick {}{}; the run ended: every process stopped, the recording covers every tick that happened",
            died_of(&ending.plant_status),
            ending.died_at.map_or("?".into(), |t| t.to_string()),
            ending.plant_said
        );
        return 3;
    }
    if let Some(f) = &ending.failure {
        eprintln!("error: {f}");
        return if ending.bad_input { 2 } else { 1 };
    }
    // A run that lost data never exits 0.
    if let Some(sm) = summary.filter(|sm| !sm.complete) {
        let missed = sm.recorder.as_ref().map_or(0, |r| r.missed);
        eprintln!(
            "error: the recording is incomplete: {missed} of {} ticks were not recorded (summary.json: recorder.gaps); the recorder fell behind by more than --record-buffer ({} s)",
            sm.ticks, placement.record_buffer_s
        );
        return EXIT_INCOMPLETE;
    }
    if ending.interrupted {
        eprintln!("interrupted: every process stopped, the recording is complete up to the last tick");
        return 130;
    }
    0
}

/// How a process ended, in words; a SIGBUS names its likely cause (a full `/dev/shm`).
fn died_of(st: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    if st.signal() == Some(libc::SIGBUS) {
        let free = crate::processes::free_bytes(Path::new(cotransport_runtime::domain::SHM_DIR))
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
    let mut recorder_cpu: Option<cotransport_record::timing::RecorderCpu> = None;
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
        // The first recorder's figures per tick (it records the run unless it was restarted);
        // the series after the run are the last one's work.
        recorder_cpu = match (recorder_cpu, t.recorder_cpu) {
            (Some(mut first), Some(later)) => {
                first.series_after_run_ms = first.series_after_run_ms.max(later.series_after_run_ms);
                Some(first)
            }
            (first, later) => first.or(later),
        };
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
        recorder_cpu,
        ..Default::default()
    };
    Ok((timing, hs))
}

fn final_summary(cfg: &RunConfig, dir: &Path, injections: &[Injection], restarts: &Restarts) -> Result<Summary> {
    let (s, n) = (&cfg.scenario, cfg.scenario.robots.len());
    // One pass, row by row: an hour's series do not fit in memory whole.
    let series = read_series(s, cfg.placement.mode.name(), dir)
        .with_context(|| format!("reading the series back from {}", dir.display()))?;
    let mut sm = series.summary.clone();
    let (mut timing, hs) = merged_timing(dir, series.last_late.clone())?;
    let reports = read_reports(dir);
    let controllers = if s.law == cotransport_scenario::scenario::LawKind::Centralized { 1 } else { n };
    timing.rt_granted = reports.iter().filter(|r| r.name == "plant" || r.name.starts_with("controller-")).count()
        > controllers
        && reports.iter().all(|r| r.rt_requested && r.rt.pinned && r.rt.fifo && r.rt.locked);
    // The plant's own lateness, apart from the robots' (none from a killed plant).
    let period_ns = cfg.period_ns();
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
    write_merged_timing(dir, &timing, &hs, s.duration_s)?;
    // Ticks: the plant's report, or (a killed plant) the last tick recorded.
    let ticks_run = reports.iter().find(|r| r.name == "plant").and_then(|r| r.plant.as_ref()).map(|p| p.ticks);
    let recorded = series.ticks_recorded;
    let ticks_run = ticks_run.unwrap_or(series.last_tick().unwrap_or(0) + 1);
    let gaps = series.gaps(ticks_run);
    let mcap_messages = bag_message_count(dir);
    // `ticks` is the ticks run; what the recorder missed is said, never hidden (exit 4).
    sm.ticks = ticks_run;
    sm.complete = gaps.is_empty();
    sm.timing = Some(timing);
    sm.recorder = Some(RecorderSummary {
        ticks_recorded: recorded,
        ticks_run: Some(ticks_run),
        missed: gaps.iter().map(|[a, b]| b - a + 1).sum::<u64>(),
        gaps,
        restarts: Some(restarts.recorder_count),
        mcap_messages,
    });
    if !injections.is_empty() {
        // The columns a fault's outcome looks at, whole (it looks back and ahead of each).
        let table = |name: &str, columns: &[&str]| {
            let p = dir.join(name);
            Table::read_columns(&p, columns).with_context(|| format!("reading {}", p.display()))
        };
        let robots =
            table("robots.csv", &["safe", "late", "rejected", "f_tau", "f_x", "f_y", "fsd_tau", "fsd_x", "fsd_y"])?;
        let load = table("load.csv", &["tick", "tracking_error_m"])?;
        sm.faults = Some(outcomes(s, &robots, &load, injections, restarts, &plant.episodes));
    }
    // Incidents, whoever caused them.
    let incidents = series.incidents;
    let plant_incidents = plant.incidents(period_ns);
    // An overrun's ticks run back to back (physical time catches up): a controller late
    // within one had no period to answer in, the plant's doing, not a controller stall.
    let mut incidents = incidents::without_overrun_ticks(incidents, &plant_incidents, s.period_s);
    incidents.extend(plant_incidents);
    incidents.extend(restart_incidents(restarts, s.period_s));
    incidents::sort(&mut incidents);
    sm.incidents = incidents;
    Ok(sm)
}

/// The merged timing written as the single-recorder files a run normally has (`timing.json`,
/// `timing.hlog`).
fn write_merged_timing(dir: &Path, timing: &Timing, hs: &[(String, LatencyHistogram)], seconds: f64) -> Result<()> {
    let (json, hlog) = (dir.join("timing.json"), dir.join("timing.hlog"));
    std::fs::write(&json, serde_json::to_string_pretty(timing)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let mut log = std::fs::File::create(&hlog).with_context(|| format!("creating {}", hlog.display()))?;
    let refs: Vec<(&str, &LatencyHistogram)> = hs.iter().map(|(t, h)| (t.as_str(), h)).collect();
    write_interval_log(&mut log, seconds, &refs).with_context(|| format!("writing {}", hlog.display()))
}

/// The bag's messages: its `metadata.yaml`, which the last recorder wrote from its parts'
/// summaries, counts them (reading every part again, hundreds of MB at 128 robots, would only
/// repeat it); without it (a recorder that died before writing it), the parts' own summaries.
fn bag_message_count(dir: &Path) -> Option<u64> {
    cotransport_record::bag_metadata::BagMetadata::read(dir)
        .ok()
        .or_else(|| {
            let names: Vec<String> = cotransport_record::bag::bag_files(dir)
                .ok()?
                .iter()
                .filter_map(|p| p.file_name()?.to_str().map(str::to_string))
                .collect();
            cotransport_record::bag_metadata::from_mcap_files(dir, &names).ok()
        })
        .map(|m| m.message_count())
}

/// A controller's or the recorder's restart as an incident: from the tick it died (or, unknown,
/// was started again) to the tick it was started again.
fn restart_incidents(restarts: &Restarts, period_s: f64) -> impl Iterator<Item = Incident> + '_ {
    restarts.restarted.iter().filter_map(move |r| {
        let first = r.died_tick.or(r.started_tick)?;
        let last = r.started_tick.unwrap_or(first).max(first);
        Some(Incident {
            kind: if r.robot.is_some() { IncidentKind::Restart } else { IncidentKind::RecorderRestart },
            robot: r.robot.map(RobotId::number),
            first_tick: first,
            last_tick: last,
            duration_ms: (last - first + 1) as f64 * period_s * 1e3,
        })
    })
}

/// When each fault was detected and recovered from, and what it cost, from the series (and,
/// for a stalled plant, from its stall episodes).
fn outcomes(
    s: &Scenario,
    robots: &Table,
    load: &Table,
    injections: &[Injection],
    restarts: &Restarts,
    plant_stalls: &[StallEpisode],
) -> Vec<FaultOutcome> {
    let n = s.robots.len();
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
            let kind = f.kind();
            let injected = inj.injected_tick.or(if kind.by_launcher() { None } else { Some(f.at_tick(s.period_s)) });
            let mut o = FaultOutcome {
                kind: kind.name().into(),
                robot: f.robot(),
                injected_tick: injected,
                detected_tick: inj.detected_tick,
                safe_tick: None,
                recovered_tick: None,
                restarts: f.robot().map_or(0, |r| restarts.of(r)),
                peak_tracking_error_m: 0.0,
                peak_force_error_n: 0.0,
                ticks_lost: 0,
            };
            let Some(start) = injected.and_then(row_of) else { return o };
            if kind == FaultKind::ClockJump {
                // The commands stay valid and on time: nothing in the plant can see it (a late
                // command now would be the machine's, not the fault's). Only its cost is measured.
            } else if let Some(r) = f.robot() {
                let i = r.index();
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
            } else if kind == FaultKind::StallPlant {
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
            } else if kind == FaultKind::StallRecorder {
                // Nothing in the loops sees it; what it cost is what the recording misses.
                let pause_end = injected.unwrap_or(0) + (f.pause_s().unwrap_or(0.0) / s.period_s) as u64;
                o.ticks_lost = (start.max(1)..load.rows())
                    .filter(|&row| ticks[row - 1] as u64 <= pause_end + per_second)
                    .map(|row| (ticks[row] - ticks[row - 1]) as u64 - 1)
                    .sum();
            } else if kind == FaultKind::KillRecorder {
                // Recovered when the restarted recorder's rows resume; lost what is missing.
                let gap_start = (start.max(1)..load.rows()).find(|&row| ticks[row] - ticks[row - 1] > 1.0);
                o.ticks_lost = gap_start.map_or(0, |row| (ticks[row] - ticks[row - 1]) as u64 - 1);
                o.recovered_tick = o.detected_tick.map(|d| d.max(gap_start.map_or(d, |row| ticks[row] as u64)));
                o.restarts = restarts.recorder_count;
            }
            let end_tick = o.recovered_tick.map_or(u64::MAX, |t| t + per_second);
            let end = row_of(end_tick).unwrap_or(load.rows());
            for (row, tr) in track.iter().enumerate().take(end).skip(start) {
                // Unknown without ground truth (NaN rows): NaN, not the maximum's 0.
                o.peak_tracking_error_m = if tr.is_nan() { f64::NAN } else { o.peak_tracking_error_m.max(*tr) };
                for i in 0..n {
                    o.peak_force_error_n = o.peak_force_error_n.max(force_err(row * n + i));
                }
            }
            o
        })
        .collect()
}
