//! The command line: flags are parsed and validated here, in one place; every subcommand is
//! a function of its parsed arguments. Exit codes: 0 success, 1 a run that failed or broke a
//! budget, 2 bad input (scenario, flags).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::config::{ConfigError, Placement, RobotId, RunConfig, ScenarioSource, Supervision, CONFIG_VERSION};
use crate::identify::identify;
use crate::paper;
use crate::plots;
use crate::progress;
use crate::record::{RunRecorder, Summary};
use crate::scenario::{RunMode, Scenario, ScenarioError, TimeMode};
use crate::sim::Simulator;
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

/// cotransport: decentralized collaborative load transport (the paper's motion and force
/// control) as a zero-copy shared-memory real-time system.
#[derive(Parser, Debug)]
#[command(name = "cotransport", version, about, long_about = None)]
pub struct Cli {
    /// What to do; with none, the paper's three-robot trapezoid through real processes
    /// (`cotransport run --plots`).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a scenario through real processes at 1 kHz: plant, one controller per robot,
    /// recorder, over iceoryx2 shared memory (with no scenario: the paper's trapezoid).
    Run(RunArgs),
    /// Run a scenario through the deterministic in-process simulator (docs/DESIGN.md, "The tick").
    Sim(SimArgs),
    /// Identify the squeeze subspace from infeasible set points (Proposition 2).
    Identify(IdentifyArgs),
    /// Reproduce every paper case through the simulator: figures and a results table.
    Paper(PaperArgs),
    /// One scenario over the cartesian product of swept parameters (`--set gains.kf=1:10:1`),
    /// in the simulator on every core (or `--rt`): sweep.csv, sweep.json, sweep.md and plots.
    Sweep(crate::sweep::SweepArgs),
    /// List the scenarios shipped with cotransport.
    Scenarios,
    /// A report from run directories: paper-style and timing plots, report.md; with two, a
    /// comparison on the same axes.
    Report {
        /// The run directory (and, to compare, a second one).
        #[arg(required = true, num_args = 1..=2)]
        runs: Vec<PathBuf>,
        /// Print the files written as JSON.
        #[arg(long)]
        json: bool,
    },
    /// List the running and stale domains on this machine (processes, age, robots).
    Domains {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Recover and remove your stale domains (runs whose processes are all gone, e.g. after a
    /// crashed launcher): what a recorder staged is moved into its run directory (the MCAP
    /// repaired) before the domain's files are removed.
    Clean {
        /// Only these domains (default: every stale one of yours).
        domains: Vec<String>,
        /// Only list them.
        #[arg(long)]
        dry_run: bool,
    },
    /// A live terminal dashboard of a running domain (the newest by default), read-only.
    Monitor(crate::monitor::MonitorArgs),
    /// Shell completions for bash, zsh, fish, elvish or PowerShell, on stdout.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// The man pages (cotransport.1 and one per subcommand), generated from this command line.
    Man {
        /// Directory to write them to.
        #[arg(long, default_value = "man")]
        out: PathBuf,
    },
    /// The plant process (normally started by `cotransport run`).
    Plant(PlantArgs),
    /// One robot's controller process (normally started by `cotransport run`).
    Controller(ControllerArgs),
    /// The recorder process (normally started by `cotransport run`).
    Record(RecordArgs),
    /// The latency harness: jitter, round trip, clock skew, scale, loop-timing budget.
    Bench(crate::bench::BenchArgs),
    /// A baseline process of the latency harness (started by `cotransport bench`).
    #[command(hide = true)]
    BenchPeer(crate::bench::PeerArgs),
}

/// The scenario and its overrides (converted into a [`ScenarioSource`], then resolved into the
/// run's configuration: [`run_config`]).
#[derive(Args, Debug, Clone, Default)]
pub struct ScenarioArgs {
    /// Scenario file, or the name of a shipped one (`cotransport scenarios`).
    #[arg(default_value = "paper-trapezoid")]
    pub scenario: String,
    /// Override the run length [s].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Replace the robots by a generated ring of N.
    #[arg(long)]
    pub robots: Option<usize>,
    /// Clock skew of one robot: `robot=1,offset=0.4,drift_ppm=100` (repeatable).
    #[arg(long, value_name = "SPEC")]
    pub skew: Vec<String>,
    /// Build the squeeze set point from an identified basis (`cotransport identify --summary-json`)
    /// instead of the grasp geometry: the scenario's set point projected on it.
    #[arg(long, value_name = "FILE")]
    pub squeeze_from: Option<PathBuf>,
    /// Inject a fault: `KIND:key=value,...`, e.g. `kill:robot=2,at=3.0`,
    /// `stall:robot=1,at=2,for=0.5`, `delay:robot=1,at=2,for=1,by=0.005`,
    /// `drop:robot=3,at=1,for=2,every=5`, `garbage:robot=2,at=2,for=0.1,value=nan`,
    /// `clock-jump:robot=1,at=3,by=0.5`, `kill-recorder:at=2`, `kill-plant:at=4`,
    /// `stall-plant:at=4,for=0.08` (repeatable).
    #[arg(long, value_name = "SPEC")]
    pub fault: Vec<String>,
}

/// Where results go.
#[derive(Args, Debug, Clone, Default)]
pub struct OutputArgs {
    /// Run directory for the time series, summary and plots [default: runs/<scenario>-<mode>-<time>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the summary JSON here.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// Write PNG plots into the run directory.
    #[arg(long)]
    pub plots: bool,
    /// Print only the summary JSON.
    #[arg(long)]
    pub json: bool,
    /// Print nothing but errors; the exit code tells the outcome.
    #[arg(long, short, conflicts_with = "json")]
    pub quiet: bool,
}

/// How the real-time processes run (flags override the scenario's `[runtime]` table).
#[derive(Args, Debug, Clone)]
pub struct RuntimeArgs {
    /// The run's domain id (default: a fresh unique one).
    #[arg(long)]
    pub domain: Option<String>,
    /// Controllers wake on the plant's event (`lockstep`) or on their own timers (`free`).
    #[arg(long, value_enum)]
    pub mode: Option<RunMode>,
    /// The time controllers' clocks transform: the sample's (`sample`) or CLOCK_MONOTONIC (`wall`).
    #[arg(long, value_enum)]
    pub time: Option<TimeMode>,
    /// Core of the plant [default: the last core].
    #[arg(long)]
    pub plant_core: Option<usize>,
    /// Cores of the controllers, round-robin, e.g. `1` or `0,1` [default: the plant's core for up to 8 robots (SAME_CORE_ROBOTS, measured: docs/BENCHMARKS.md), else all cores].
    #[arg(long, value_delimiter = ',')]
    pub controller_cores: Option<Vec<usize>>,
    /// SCHED_FIFO priority of the plant [default: 80].
    #[arg(long)]
    pub plant_priority: Option<u8>,
    /// SCHED_FIFO priority of the controllers [default: 79].
    #[arg(long)]
    pub controller_priority: Option<u8>,
    /// How long the recorder may fall behind (paused, restarted, starved) and lose nothing:
    /// the depth of its buffers and of every service's history, in seconds of the run. Costs
    /// shared memory (checked before the start) [default: 2].
    #[arg(long, value_name = "SECONDS")]
    pub record_buffer: Option<f64>,
    /// SCHED_FIFO priority of the recorder, below every controller (and the network path one
    /// below them); by default it runs at normal scheduling, nice −20 (a real-time recorder
    /// starves the kernel's softirq threads, which carry the network path's packets).
    #[arg(long)]
    pub recorder_priority: Option<u8>,
    /// Normal scheduling (no SCHED_FIFO).
    #[arg(long)]
    pub no_rt: bool,
    /// Fail if SCHED_FIFO, pinning or memory locking is refused (default: warn once).
    #[arg(long)]
    pub require_rt: bool,
    /// How long the plant waits for every controller and the recorder [s].
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout: f64,
    /// A controller or recorder that sees no sample this long decides the plant is gone [s].
    #[arg(long, default_value_t = 0.5)]
    pub plant_timeout: f64,
    /// Let the recorder write straight to the run directory instead of staging the large files
    /// in RAM (/dev/shm) and moving them at the end.
    #[arg(long)]
    pub no_stage: bool,
    /// Restart a controller that dies (`on-failure`, default) or not (`never`).
    #[arg(long, value_enum)]
    pub restart: Option<crate::scenario::RestartPolicy>,
    /// Restarts allowed per controller [default: 3].
    #[arg(long)]
    pub max_restarts: Option<u32>,
    /// Wait before restarting a controller [s, default: 0.1].
    #[arg(long)]
    pub restart_backoff: Option<f64>,
    /// The controllers' transport: iceoryx2 shared memory, or Zenoh over the network (every
    /// robot; see --zenoh-robots for a mix) [default: iceoryx2].
    #[arg(long, value_parser = parse_transport)]
    pub transport: Option<cotransport_runtime::net::TransportKind>,
    /// Robots whose controllers talk Zenoh (bridged in the plant's process), the others
    /// iceoryx2, e.g. `3` or `2,3`.
    #[arg(long, value_delimiter = ',')]
    pub zenoh_robots: Option<Vec<usize>>,
    /// The plant's Zenoh endpoints, e.g. `tcp/169.254.1.1:7447` [default: loopback, a port
    /// derived from the domain].
    #[arg(long, value_delimiter = ',')]
    pub listen: Option<Vec<String>>,
    /// The plant's endpoint a Zenoh controller connects to; `{robot}` is replaced by the
    /// robot's number [default: the plant's first endpoint].
    #[arg(long)]
    pub connect: Option<String>,
    /// (`run`) Start each controller through this command, `{robot}` replaced, e.g.
    /// `ip netns exec robot{robot}` (it must exec the controller, so that its pid is the
    /// controller's).
    #[arg(long)]
    pub controller_wrapper: Option<String>,
    /// What the plant does when a tick cannot start on time: `delay` (default) waits, slipping
    /// the grid by whole periods, until every controller has had its period of CPU after a
    /// stall of the machine or an overrun; `catch-up` runs the missed ticks back to back on the
    /// fixed grid (the behaviour before; the controllers on the plant's core are then late).
    #[arg(long, value_parser = parse_overrun)]
    pub overrun: Option<cotransport_plant::OverrunPolicy>,
}

fn parse_overrun(s: &str) -> Result<cotransport_plant::OverrunPolicy, String> {
    match s {
        "delay" => Ok(cotransport_plant::OverrunPolicy::Delay),
        "catch-up" => Ok(cotransport_plant::OverrunPolicy::CatchUp),
        _ => Err(format!("'{s}' is not an overrun policy: use delay or catch-up")),
    }
}

fn parse_transport(s: &str) -> Result<cotransport_runtime::net::TransportKind, String> {
    use cotransport_runtime::net::TransportKind;
    [TransportKind::Iceoryx2, TransportKind::Zenoh]
        .into_iter()
        .find(|t| t.name() == s)
        .ok_or_else(|| format!("'{s}': expected iceoryx2 or zenoh"))
}

impl Default for RuntimeArgs {
    fn default() -> Self {
        Self {
            domain: None,
            mode: None,
            time: None,
            plant_core: None,
            controller_cores: None,
            plant_priority: None,
            controller_priority: None,
            recorder_priority: None,
            record_buffer: None,
            no_rt: false,
            require_rt: false,
            connect_timeout: 10.0,
            plant_timeout: 0.5,
            overrun: None,
            no_stage: false,
            restart: None,
            max_restarts: None,
            restart_backoff: None,
            transport: None,
            zenoh_robots: None,
            listen: None,
            connect: None,
            controller_wrapper: None,
        }
    }
}

/// `cotransport run`.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    /// The scenario.
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    /// Outputs.
    pub output: OutputArgs,
    #[command(flatten)]
    /// Real-time settings.
    pub runtime: RuntimeArgs,
}

/// `cotransport sim`.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    #[command(flatten)]
    /// The scenario.
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    /// Outputs.
    pub output: OutputArgs,
}

/// `cotransport plant`.
#[derive(Args, Debug, Clone)]
pub struct PlantArgs {
    #[command(flatten)]
    /// The scenario.
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    /// Real-time settings.
    pub runtime: RuntimeArgs,
    /// Also wait for the recorder before starting.
    #[arg(long)]
    pub expect_recorder: bool,
    /// Write the end-of-run report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the run's epoch (CLOCK_MONOTONIC ns of tick 0) here before the warm-up.
    #[arg(long)]
    pub epoch_file: Option<PathBuf>,
}

/// `cotransport controller`.
#[derive(Args, Debug, Clone)]
pub struct ControllerArgs {
    #[command(flatten)]
    /// The scenario.
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    /// Real-time settings.
    pub runtime: RuntimeArgs,
    /// The robot (1-based) this controller drives.
    #[arg(long)]
    pub robot: usize,
    /// Write the end-of-run report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Rejoin a running domain after this robot's controller died: wait for iceoryx2 to clean
    /// up the dead one's publisher (a live second controller is still refused).
    #[arg(long)]
    pub rejoin: bool,
}

/// `cotransport record`.
#[derive(Args, Debug, Clone)]
pub struct RecordArgs {
    #[command(flatten)]
    /// The scenario.
    pub scenario: ScenarioArgs,
    #[command(flatten)]
    /// Real-time settings (the domain and mode).
    pub runtime: RuntimeArgs,
    /// Run directory (a recorder the launcher started has its run's).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the large files here during the run and move them to the run directory at the end.
    #[arg(long)]
    pub stage: Option<PathBuf>,
    /// Which recorder of the run this is (2, 3, … after restarts: it appends to the series).
    #[arg(long, default_value_t = 1)]
    pub instance: u32,
}

/// `cotransport identify`.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// Scenario file or shipped name.
    #[arg(default_value = "identify")]
    pub scenario: String,
    /// Number of random infeasible set points K.
    #[arg(long)]
    pub setpoints: Option<usize>,
    /// Standard deviation of the set-point perturbation [m].
    #[arg(long)]
    pub sigma: Option<f64>,
    /// Seed of the perturbations.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the result (singular values, basis, dimension) here.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// Write Figs. 2 and 3 analogues.
    #[arg(long)]
    pub plots: bool,
    /// Directory for plots and the report [default: runs/<scenario>-identify-<time>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print only the identification report (the `--summary-json` document) on stdout.
    #[arg(long)]
    pub json: bool,
    /// Print nothing but errors; the exit code tells the outcome.
    #[arg(long, short, conflicts_with = "json")]
    pub quiet: bool,
}

/// `cotransport paper`.
#[derive(Args, Debug)]
pub struct PaperArgs {
    /// Directory for the figures and the results table.
    #[arg(long, default_value = "runs/paper")]
    pub out: PathBuf,
    /// Print nothing but errors; the exit code tells the outcome.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs the command line and maps errors to exit codes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// The exit code of an error: 2 for bad input ([`ConfigError`], [`ScenarioError`],
/// [`UsageError`]: nothing was started), else 1.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    for c in e.chain() {
        if let Some(c) = c.downcast_ref::<ConfigError>() {
            return c.exit_code();
        }
        if c.downcast_ref::<ScenarioError>().is_some() || c.downcast_ref::<UsageError>().is_some() {
            return crate::config::EXIT_BAD_INPUT;
        }
    }
    1
}

/// A flag of a command other than the run's (`identify`, `monitor`, `bench`) that cannot be
/// used (exit code 2). The run's own are [`ConfigError`]s.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        None => {
            let sa = ScenarioArgs { scenario: "paper-trapezoid".into(), ..Default::default() };
            let out = OutputArgs { plots: true, ..Default::default() };
            crate::supervisor::run(run_config(&sa, &RuntimeArgs::default())?, &out.output())
        }
        Some(Command::Run(a)) => crate::supervisor::run(run_config(&a.scenario, &a.runtime)?, &a.output.output()),
        Some(Command::Clean { domains, dry_run }) => crate::domains::clean(&domains, dry_run),
        Some(Command::Domains { json }) => crate::domains::domains(json),
        Some(Command::Report { runs, json }) => crate::report::main(&runs, json),
        Some(Command::Monitor(a)) => crate::monitor::main(&a),
        Some(Command::Completions { shell }) => crate::shell::completions(shell),
        Some(Command::Man { out }) => crate::shell::man_pages(&out),
        Some(Command::Sim(a)) => sim(&a.scenario, &a.output),
        Some(Command::Identify(a)) => identify_cmd(a),
        Some(Command::Sweep(a)) => crate::sweep::main(&a),
        Some(Command::Paper(a)) => {
            paper::reproduce(&a.out, a.quiet)?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Scenarios) => {
            for (name, text) in crate::builtin::SCENARIOS {
                let s = Scenario::parse(text, name, name)?;
                println!("{name:28} {}", s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Plant(a)) => {
            let cfg = child_config(&a.scenario, &a.runtime)?;
            let opts = crate::launcher::PlantOptions {
                expect_recorder: a.expect_recorder,
                report: a.report.as_deref(),
                epoch_file: a.epoch_file.as_deref(),
            };
            let r = crate::launcher::plant_main(&cfg, &opts);
            crate::launcher::leave_domain(&cfg, a.report.is_some());
            r
        }
        Some(Command::Controller(a)) => {
            let cfg = child_config(&a.scenario, &a.runtime)?;
            let n = cfg.scenario.robots.len();
            let robot = RobotId::new(a.robot).filter(|r| r.number() <= n).ok_or_else(|| {
                ConfigError::value(
                    format!("--robot {}", a.robot),
                    format!("out of range, this scenario has robots 1 to {n}"),
                )
            })?;
            let r = crate::launcher::controller_main(&cfg, robot, a.report.as_deref(), a.rejoin);
            crate::launcher::leave_domain(&cfg, a.report.is_some());
            r
        }
        Some(Command::Bench(a)) => crate::bench::main(&a),
        Some(Command::BenchPeer(a)) => crate::bench::peer(&a),
        Some(Command::Record(a)) => {
            let cfg = child_config(&a.scenario, &a.runtime)?;
            let out = a.out.clone().or_else(|| cfg.run_dir.clone()).ok_or_else(|| {
                ConfigError::value("--out", "the run directory is required (no launcher's configuration names one)")
            })?;
            let stage = a.stage.clone().or_else(|| cfg.stage.clone());
            crate::launcher::record_main(&cfg, &out, stage.as_deref(), a.instance)
        }
    }
}

/// The configuration of a plant, controller or recorder process: its launcher's
/// ([`RunConfig::launched`]: nothing parsed or validated again), or, started by hand, one built
/// from its own flags.
fn child_config(sa: &ScenarioArgs, ra: &RuntimeArgs) -> Result<RunConfig> {
    let domain = crate::launcher::domain_arg(ra.domain.as_deref())?;
    if let Some(cfg) = RunConfig::launched(&domain)? {
        return Ok(cfg);
    }
    let mut cfg = run_config(sa, ra)?;
    cfg.domain = Some(domain.id().into());
    Ok(cfg)
}

impl OutputArgs {
    /// The run's outputs.
    pub fn output(&self) -> crate::supervisor::Output {
        crate::supervisor::Output {
            out: self.out.clone(),
            summary_json: self.summary_json.clone(),
            plots: self.plots,
            json: self.json,
            quiet: self.quiet,
        }
    }
}

impl ScenarioArgs {
    /// The scenario and its overrides as asked (absolute paths).
    pub fn source(&self) -> ScenarioSource {
        ScenarioSource {
            scenario: self.scenario.clone(),
            duration: self.duration,
            robots: self.robots,
            skew: self.skew.clone(),
            fault: self.fault.clone(),
            squeeze_from: self.squeeze_from.clone(),
        }
        .absolute()
    }
}

/// The real-time run's configuration from the command line and the scenario: the scenario with
/// its overrides, the placement and supervision (flags over the scenario's `[runtime]` and
/// `[supervision]` tables), the timeouts; validated for a real-time run. The one place where
/// the command line's types become the run's.
pub fn run_config(sa: &ScenarioArgs, ra: &RuntimeArgs) -> Result<RunConfig, ConfigError> {
    let source = sa.source();
    let scenario = source.resolve()?;
    crate::config::check_real_time_scenario(&scenario)?;
    let placement = placement(&scenario, ra)?;
    let sup = &scenario.supervision;
    let supervision = Supervision {
        restart: ra.restart.or(sup.restart).unwrap_or_default(),
        max_restarts: ra.max_restarts.or(sup.max_restarts).unwrap_or(Supervision::default().max_restarts),
        backoff_s: ra.restart_backoff.or(sup.backoff_s).unwrap_or(Supervision::default().backoff_s),
    };
    let cfg = RunConfig {
        version: CONFIG_VERSION,
        source,
        scenario,
        placement,
        supervision,
        connect_timeout_s: ra.connect_timeout,
        plant_timeout_s: ra.plant_timeout,
        controller_wrapper: ra.controller_wrapper.clone(),
        no_stage: ra.no_stage,
        domain: ra.domain.clone(),
        run_dir: None,
        stage: None,
    };
    cfg.check_real_time()?;
    Ok(cfg)
}

/// The scenario's `[runtime]` table with the flags on top.
fn placement(s: &crate::scenario::Scenario, a: &RuntimeArgs) -> Result<Placement, ConfigError> {
    let r = &s.runtime;
    let fifo = !a.no_rt;
    Ok(Placement {
        plant_core: a.plant_core.or(r.plant_core).or(Some(crate::config::default_core())),
        controller_cores: a
            .controller_cores
            .clone()
            .or_else(|| r.controller_cores.clone())
            .unwrap_or_else(|| crate::config::default_controller_cores(s.robots.len())),
        plant_priority: fifo.then(|| a.plant_priority.or(r.plant_priority).unwrap_or(80)),
        controller_priority: fifo.then(|| a.controller_priority.or(r.controller_priority).unwrap_or(79)),
        recorder_priority: fifo.then_some(a.recorder_priority).flatten().filter(|&p| p > 0),
        require: a.require_rt,
        mode: a.mode.or(r.mode).unwrap_or_default(),
        time: a.time.or(r.time).unwrap_or_default(),
        zenoh_robots: zenoh_robots(s, a)?,
        listen: a.listen.clone().or_else(|| r.listen.clone()).unwrap_or_default(),
        connect: a.connect.clone().or_else(|| r.connect.clone()),
        overrun: a.overrun.unwrap_or_default(),
        record_buffer_s: a.record_buffer.unwrap_or(cotransport_runtime::ipc::RECORD_BUFFER_S),
    })
}

/// Robots over Zenoh: `--zenoh-robots` (or the scenario's), else every robot with
/// `--transport zenoh`, else none.
fn zenoh_robots(s: &crate::scenario::Scenario, a: &RuntimeArgs) -> Result<Vec<RobotId>, ConfigError> {
    use cotransport_runtime::net::TransportKind;
    let r = &s.runtime;
    let n = s.robots.len();
    let transport = a.transport.or(r.transport).unwrap_or_default();
    let list = match a.zenoh_robots.clone().or_else(|| r.zenoh_robots.clone()) {
        Some(l) => l,
        None if transport == TransportKind::Zenoh => (1..=n).collect(),
        None => Vec::new(),
    };
    if transport == TransportKind::Iceoryx2 && a.transport.is_some() && !list.is_empty() {
        return Err(ConfigError::Conflict(
            "--transport iceoryx2 and --zenoh-robots contradict each other: drop one".into(),
        ));
    }
    list.into_iter()
        .map(|robot| {
            RobotId::new(robot).ok_or_else(|| {
                ConfigError::value(
                    format!("--zenoh-robots {robot}"),
                    format!("out of range, this scenario has robots 1 to {n}"),
                )
            })
        })
        .collect()
}

/// Loads a scenario by path or shipped name ([`Scenario::load`]).
pub fn load_scenario(arg: &str) -> Result<Scenario, ScenarioError> {
    Scenario::load(arg)
}

/// A fresh run directory: `out` if given, else `runs/<name>-<mode>-<time>`.
pub fn run_dir(out: Option<&Path>, name: &str, mode: &str) -> Result<PathBuf> {
    let dir = match out {
        Some(d) => d.to_path_buf(),
        None => PathBuf::from("runs").join(format!("{name}-{mode}-{}", chrono::Local::now().format("%Y%m%d-%H%M%S"))),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating run directory {}", dir.display()))?;
    Ok(dir)
}

/// Writes the summary to the run directory (and `--summary-json`).
pub fn write_summary(dir: &Path, extra: Option<&Path>, summary: &Summary) -> Result<()> {
    let text = serde_json::to_string_pretty(summary)? + "\n";
    std::fs::write(dir.join("summary.json"), &text)
        .with_context(|| format!("writing {}/summary.json", dir.display()))?;
    if let Some(p) = extra {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Prints the human summary.
pub fn print_summary(s: &Summary) {
    println!(
        "scenario            {} ({}, {} robots, {} contact, {})",
        s.scenario, s.mode, s.robots, s.contact_model, s.law
    );
    println!("ticks               {} at {} ms, late commands {}", s.ticks, s.period_s * 1e3, s.late_commands);
    println!(
        "final load pose     θ = {:.5} rad, x = {:.5} m, y = {:.5} m (desired {:.3}, {:.3}, {:.3})",
        s.final_load_pose[0],
        s.final_load_pose[1],
        s.final_load_pose[2],
        s.final_desired_pose[0],
        s.final_desired_pose[1],
        s.final_desired_pose[2]
    );
    println!(
        "tracking error      max {:.3} mm, rms {:.3} mm, final {:.3} mm",
        s.max_tracking_error_m * 1e3,
        s.rms_tracking_error_m * 1e3,
        s.final_tracking_error_m * 1e3
    );
    println!("path deviation      max {:.3} mm off the desired path", s.max_path_deviation_m * 1e3);
    println!("contact angle       max {:.3} deg from the inward normal", s.max_contact_angle_deg);
    println!("force error         max {:.3} N, final {:.2e} N", s.max_force_error_n, s.final_force_error_n);
    println!("squeeze error       max {:.3} N, final {:.2e} N", s.max_squeeze_error_n, s.final_squeeze_error_n);
    if let Some(t) = s.timing.as_ref().and_then(|t| serde_json::from_value::<crate::recorder::Timing>(t.clone()).ok()) {
        println!("timing [µs]               p50      p99    p99.9      max    count");
        for (name, p) in [
            ("plant wake-up", &t.plant_wake_latency_us),
            ("plant compute", &t.plant_compute_us),
            ("round trip", &t.round_trip_us),
            ("  → plant read", &t.command_read_us),
            ("controller wake-up", &t.controller_wake_latency_us),
            ("controller compute", &t.controller_compute_us),
        ] {
            println!("  {name:20} {:8.1} {:8.1} {:8.1} {:8.1} {:8}", p.p50, p.p99, p.p999, p.max, p.count);
        }
        println!(
            "allocations/tick    plant {}, controllers {} (max); overruns {}; real time {}",
            t.allocations_per_tick.plant,
            t.allocations_per_tick.controller_max,
            t.overruns,
            if t.rt_granted { "granted (SCHED_FIFO, pinned, memory locked)" } else { "NOT fully granted (see logs/)" }
        );
        if let Some(line) = plant_stalls_line(&t) {
            println!("plant stalls        {line}");
        }
    }
    if let Some(r) = &s.recorder {
        println!(
            "recorder            {} ticks recorded, {} missed, {} MCAP messages",
            r["ticks_recorded"], r["missed"], r["mcap_messages"]
        );
        if !s.complete {
            let ranges: Vec<String> =
                r["gaps"].as_array().into_iter().flatten().take(8).map(|g| format!("{}–{}", g[0], g[1])).collect();
            let more = r["gaps"].as_array().map_or(0, |g| g.len().saturating_sub(8));
            println!(
                "INCOMPLETE          {} of {} ticks were not recorded (ticks {}{}): every figure above covers only the recorded ticks",
                r["missed"],
                s.ticks,
                ranges.join(", "),
                if more > 0 { format!(" and {more} more ranges") } else { String::new() }
            );
        }
    }
    if let Some(why) = &s.interrupted {
        println!("INTERRUPTED         {why}");
    }
    if !s.incidents.is_empty() || s.timing.is_some() {
        println!(
            "incidents           {}",
            if s.incidents.is_empty() { "none".to_string() } else { s.incidents.len().to_string() }
        );
    }
    for line in incident_lines(&s.incidents, SHOWN_INCIDENTS) {
        println!("  {line}");
    }
}

/// Incidents listed one by one in the printed summary; the rest are counted.
pub const SHOWN_INCIDENTS: usize = 10;

/// The first `shown` incidents, one line each, then `and N more`.
pub fn incident_lines(incidents: &[crate::incidents::Incident], shown: usize) -> Vec<String> {
    let mut v: Vec<String> = incidents.iter().take(shown).map(|i| i.describe()).collect();
    if incidents.len() > shown {
        v.push(format!("and {} more (summary.json lists them all)", incidents.len() - shown));
    }
    v
}

/// `3 (92.1 ms in all, longest 80.0 ms); grid slip 86.0 ms, real-time factor 1.021`, from a
/// real-time run's timing (`None` without the plant's report).
pub fn plant_stalls_line(t: &crate::recorder::Timing) -> Option<String> {
    let p = t.plant_stalls.as_ref()?;
    let mut line = if p.count == 0 {
        "none".to_string()
    } else {
        format!("{} ({:.1} ms in all, longest {:.1} ms)", p.count, p.total_ms, p.longest_ms)
    };
    if let Some(slip) = t.slip_ms {
        line.push_str(&format!("; grid slip {slip:.1} ms"));
    }
    if let Some(o) = t.own_overruns.as_ref().filter(|o| o.count > 0) {
        line.push_str(&format!("; own overruns {} ({:.1} ms)", o.count, o.total_ms));
    }
    if let Some(f) = t.real_time_factor {
        line.push_str(&format!("; real-time factor {f:.4}"));
    }
    Some(line)
}

fn sim(sa: &ScenarioArgs, a: &OutputArgs) -> Result<ExitCode> {
    let s = sa.source().resolve()?;
    let dir = run_dir(a.out.as_deref(), &s.name, "sim")?;
    let scenario_file = dir.join("scenario.toml");
    std::fs::write(&scenario_file, &s.text).with_context(|| format!("writing {}", scenario_file.display()))?;
    let mut rec = RunRecorder::new(&s, "sim", Some(&dir))
        .with_context(|| format!("creating the series files in {}", dir.display()))?;
    let started = std::time::Instant::now();
    Simulator::new(&s).run(&mut rec);
    let elapsed = started.elapsed();
    let summary = rec.finish().context("writing the series")?;
    write_summary(&dir, a.summary_json.as_deref(), &summary)?;
    let figures = if a.plots { plots::run_figures(&dir, &s.name)? } else { Vec::new() };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if !a.quiet {
        print_summary(&summary);
        println!("simulated           {} s in {:.1} ms", s.duration_s, elapsed.as_secs_f64() * 1e3);
        println!("run directory       {}", dir.display());
        for f in figures {
            println!("plot                {}", f.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn identify_cmd(a: IdentifyArgs) -> Result<ExitCode> {
    let mut s = load_scenario(&a.scenario)?;
    if let Some(k) = a.setpoints {
        if k == 0 || k > 10_000 {
            bail!(UsageError(format!("--setpoints {k}: between 1 and 10000")));
        }
        s.identify.setpoints = k;
    }
    if let Some(sigma) = a.sigma {
        if !(sigma.is_finite() && sigma > 0.0) {
            bail!(UsageError(format!("--sigma {sigma}: must be a positive number of metres")));
        }
        s.identify.sigma_m = sigma;
    }
    if let Some(seed) = a.seed {
        s.identify.seed = seed;
    }
    let pb =
        progress::bar(s.identify.setpoints as u64, &format!("identify {}", s.name), progress::wanted(a.quiet, a.json));
    let report = identify(&s, &mut |done, _| pb.set_position(done as u64));
    pb.finish_and_clear();
    let report = report?;
    let text = serde_json::to_string_pretty(&report)? + "\n";
    if let Some(p) = &a.summary_json {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    // What is printed: the human lines, the JSON report, or nothing.
    let human = !a.json && !a.quiet;
    let say = |line: String| {
        if human {
            println!("{line}");
        }
    };
    say(format!(
        "scenario            {} ({} robots, {} contact)",
        report.scenario, report.robots, report.contact_model
    ));
    say(format!("experiments         {} (σ = {} m, seed {})", report.setpoints, report.sigma_m, report.seed));
    let last = report.singular_values.last().cloned().unwrap_or_default();
    say(format!("singular values     {}", last.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>().join(" ")));
    say(format!(
        "squeeze dimension   {} found (threshold {} of the largest), {} from the geometry",
        report.squeeze_dim, report.threshold, report.expected_dim
    ));
    say(format!("principal angle     {:.4} deg (largest, against the true N(Aᵀ))", report.principal_angle_deg));
    if a.plots || a.out.is_some() {
        let dir = run_dir(a.out.as_deref(), &s.name, "identify")?;
        std::fs::write(dir.join("identify.json"), &text)
            .with_context(|| format!("writing {}/identify.json", dir.display()))?;
        if a.plots {
            let r = s.robots[0].body.attach_m.norm();
            for f in plots::identify_figures(&dir, &report, r)? {
                say(format!("plot                {}", f.display()));
            }
        }
        say(format!("run directory       {}", dir.display()));
    }
    if a.json {
        print!("{text}");
    }
    Ok(ExitCode::SUCCESS)
}
