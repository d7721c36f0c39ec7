//! The command line: flags are parsed and validated here, in one place; every subcommand is
//! a function of its parsed arguments. Exit codes: 0 success, 1 a run that failed or broke a
//! budget, 2 bad input (scenario, flags).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, CommandFactory, Parser, Subcommand};
use cotransport_record::bag::SimRecording;
use cotransport_record::output::{fresh_run_dir, print_summary, run_dir, write_summary};
use cotransport_record::plots;
use cotransport_record::summary::RunRecorder;
use cotransport_run::config::{Placement, RunConfig, ScenarioSource, Supervision, CONFIG_VERSION};
use cotransport_run::domains::RunDescriptor;
use cotransport_run::progress;
use cotransport_scenario::scenario::{RestartPolicy, RunMode, Scenario, TimeMode};
use cotransport_scenario::{ConfigError, RobotId, UsageError};
use cotransport_sim::identify::identify;
use cotransport_sim::Simulator;
use cotransport_tools::paper;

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
    Sweep(crate::tool_args::SweepArgs),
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
    /// Feed a run's recorded samples through a law, open loop, and compare the commands with
    /// the ones its controllers sent, bit for bit (exit 0 identical, 1 a difference).
    Replay {
        /// The run directory (of `cotransport run` or `cotransport sim`).
        run_dir: PathBuf,
        /// Replay through this scenario's law instead of the run's own (the run's overrides,
        /// `--robots`, `--skew`, `--squeeze-from`, still apply).
        #[arg(long, value_name = "FILE")]
        scenario: Option<String>,
        /// Print the report as JSON.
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
    Monitor(crate::tool_args::MonitorArgs),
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
    /// Make the certificates of the Zenoh links: a CA and one certificate per role (`plant`,
    /// `robot-1` … `robot-N`, the role in the certificate's common name), for `--certs` on
    /// `run`, `plant` and `controller` (docs/ZENOH.md, "Nobody gets in").
    Certs {
        /// Directory to write them to (made 0700; a directory that holds a CA is refused unless
        /// --add).
        #[arg(long)]
        out: PathBuf,
        /// Add to the CA already in --out the roles that have no certificate yet (a robot
        /// joining: `--robots 4 --add` makes robot-4 only); the existing ones are kept.
        #[arg(long)]
        add: bool,
        /// Robots: certificates robot-1 … robot-N.
        #[arg(long)]
        robots: usize,
        /// A host name or address the plant is reached at (repeatable; `localhost` and
        /// 127.0.0.1 are always in): a controller checks the plant's certificate against the
        /// host of its `--connect` endpoint.
        #[arg(long = "host", value_name = "NAME")]
        hosts: Vec<String>,
        /// Days the certificates are valid.
        #[arg(long, default_value_t = cotransport_certs::DEFAULT_VALID_DAYS)]
        days: u32,
    },
    /// The plant process (normally started by `cotransport run`).
    Plant(PlantArgs),
    /// One robot's controller process (normally started by `cotransport run`).
    Controller(ControllerArgs),
    /// The recorder process (normally started by `cotransport run`).
    Record(RecordArgs),
    /// The latency harness: jitter, round trip, clock skew, scale, loop-timing budget.
    Bench(crate::bench_args::BenchArgs),
    /// A baseline process of the latency harness (started by `cotransport bench`).
    #[command(hide = true)]
    BenchPeer(crate::bench_args::PeerArgs),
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
    #[arg(long, value_parser = named(&RunMode::ALL, RunMode::name))]
    pub mode: Option<RunMode>,
    /// The time controllers' clocks transform: the sample's (`sample`) or CLOCK_MONOTONIC (`wall`).
    #[arg(long, value_parser = named(&TimeMode::ALL, TimeMode::name))]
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
    /// Split the bag into files of about this size, as rosbag2's --max-bag-size does; 0 keeps
    /// one file per recorder. Bounds the recorder's memory on long runs (each file's index
    /// stays in memory until the file ends) [default: 256].
    #[arg(long, value_name = "MiB")]
    pub bag_split: Option<u64>,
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
    /// Serve the running system live to Foxglove or Lichtblick (Foxglove's WebSocket protocol,
    /// foxglove.websocket.v1) from the recorder, at ADDR [default: 127.0.0.1:8765]: the same
    /// topics and types as the recording, the per-tick ones every 10 ms (docs/RECORDING.md).
    /// Viewers never slow the run; an address in use is refused before the start.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<String>,
    /// Let the recorder write straight to the run directory instead of staging the large files
    /// in RAM (/dev/shm) and moving them at the end.
    #[arg(long)]
    pub no_stage: bool,
    /// Restart a controller that dies (`on-failure`, default) or not (`never`).
    #[arg(long, value_parser = named(&RestartPolicy::ALL, RestartPolicy::name))]
    pub restart: Option<RestartPolicy>,
    /// Restarts allowed per controller [default: 3].
    #[arg(long)]
    pub max_restarts: Option<u32>,
    /// Wait before restarting a controller [s, default: 0.1].
    #[arg(long)]
    pub restart_backoff: Option<f64>,
    /// The controllers' transport: iceoryx2 shared memory, or Zenoh over the network (every
    /// robot; see --zenoh-robots for a mix) [default: iceoryx2].
    #[arg(long, value_parser = named(&cotransport_runtime::net::TransportKind::ALL, cotransport_runtime::net::TransportKind::name))]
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
    /// The Zenoh links' certificates: a directory `cotransport certs` made (each process uses
    /// its role's files: `ca.pem`, `plant.pem`/`.key`, `robot-<i>.pem`/`.key`) [default for
    /// `run`: short-lived ones made for the run and deleted at its end].
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
    /// Plain TCP for the Zenoh links instead of mutual TLS: anyone who reaches the plant's
    /// endpoint can read every robot's state and command the robots (docs/ZENOH.md says what
    /// was measured). Endpoints are then `tcp/…`.
    #[arg(long)]
    pub insecure: bool,
    /// (`run`) Start each controller through this command, `{robot}` replaced, e.g.
    /// `ip netns exec robot{robot}` (it must exec the controller, so that its pid is the
    /// controller's).
    #[arg(long)]
    pub controller_wrapper: Option<String>,
    /// (`run`) Start this program instead of the built-in controller, for every robot (`PATH`)
    /// or one (`ROBOT=PATH`); repeatable, a robot's own over the one for all. It gets the
    /// built-in controller's command line and placement (docs/RUNTIME.md, "Your own controller").
    #[arg(long, value_name = "[ROBOT=]PATH")]
    pub controller_program: Vec<String>,
    /// (`run`) Start this program instead of the built-in plant: a binary running its own
    /// hardware (robots, another simulator) through the plant's loop. It gets the built-in
    /// plant's command line and placement (docs/RUNTIME.md, "Your own hardware").
    #[arg(long, value_name = "PATH")]
    pub plant_program: Option<String>,
    /// What the plant does when a tick cannot start on time: `delay` (default) waits, slipping
    /// the grid by whole periods, until every controller has had its period of CPU after a
    /// stall of the machine or an overrun; `catch-up` runs the missed ticks back to back on the
    /// fixed grid (the behaviour before; the controllers on the plant's core are then late).
    #[arg(long, value_parser = named(&cotransport_plant::OverrunPolicy::ALL, cotransport_plant::OverrunPolicy::name))]
    pub overrun: Option<cotransport_plant::OverrunPolicy>,
}

/// A command-line value that is one of a library's choices, by the name scenario files use
/// (`--help` lists them; a typo is refused with the list). The libraries take the typed value
/// and know nothing of the command line.
fn named<T: Copy + Send + Sync + 'static>(
    all: &'static [T],
    name: fn(T) -> &'static str,
) -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(all.iter().map(|&v| name(v)))
        .map(move |s| *all.iter().find(|&&v| name(v) == s).expect("clap accepted one of the names"))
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
            bag_split: None,
            foxglove: None,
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
            certs: None,
            insecure: false,
            controller_wrapper: None,
            controller_program: Vec::new(),
            plant_program: None,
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
    #[arg(long, required_unless_present = "centralized")]
    pub robot: Option<usize>,
    /// The centralized baseline's one controller, wired to every robot (`law = "centralized"`;
    /// docs/RUNTIME.md, "The centralized baseline in real time").
    #[arg(long, conflicts_with_all = ["robot", "rejoin"])]
    pub centralized: bool,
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

/// The exit code of an error ([`cotransport_run::exit_code`]).
pub use cotransport_run::exit_code;

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        None => {
            let sa = ScenarioArgs { scenario: "paper-trapezoid".into(), ..Default::default() };
            let out = OutputArgs { plots: true, ..Default::default() };
            cotransport_run::supervisor::run(run_config(&sa, &RuntimeArgs::default())?, &out.output())
        }
        Some(Command::Run(a)) => {
            cotransport_run::supervisor::run(run_config(&a.scenario, &a.runtime)?, &a.output.output())
        }
        Some(Command::Clean { domains, dry_run }) => cotransport_run::domains::clean(&domains, dry_run),
        Some(Command::Domains { json }) => cotransport_run::domains::domains(json),
        Some(Command::Report { runs, json }) => cotransport_tools::report::main(&runs, json),
        Some(Command::Monitor(a)) => cotransport_tools::monitor::main(&a.into()),
        Some(Command::Replay { run_dir, scenario, json }) => replay_cmd(&run_dir, scenario.as_deref(), json),
        Some(Command::Certs { out, add, robots, hosts, days }) => certs_cmd(&out, add, robots, hosts, days),
        Some(Command::Completions { shell }) => crate::shell::completions(Cli::command(), shell),
        Some(Command::Man { out }) => crate::shell::man_pages(Cli::command(), &out),
        Some(Command::Sim(a)) => sim(&a.scenario, &a.output),
        Some(Command::Identify(a)) => identify_cmd(a),
        Some(Command::Sweep(a)) => cotransport_tools::sweep::main(&a.into()),
        Some(Command::Paper(a)) => {
            paper::reproduce(&a.out, a.quiet)?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Scenarios) => {
            for (name, text) in cotransport_scenario::builtin::SCENARIOS {
                let s = Scenario::parse(text, name, name)?;
                println!("{name:28} {}", s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Plant(a)) => {
            served_by_the_recorder(&a.runtime, "plant")?;
            let cfg = child_config(&a.scenario, &a.runtime)?;
            let opts = cotransport_run::processes::PlantOptions {
                expect_recorder: a.expect_recorder,
                report: a.report.as_deref(),
                epoch_file: a.epoch_file.as_deref(),
            };
            let r = cotransport_run::processes::plant_main(&cfg, &opts);
            cotransport_run::processes::leave_domain(&cfg, a.report.is_some());
            r
        }
        Some(Command::Controller(a)) => controller_cmd(&a),
        Some(Command::Bench(a)) => cotransport_bench::harness::main(&a.into()),
        Some(Command::BenchPeer(a)) => cotransport_bench::harness::peer(&a.into()),
        Some(Command::Record(a)) => {
            let cfg = child_config(&a.scenario, &a.runtime)?;
            let out = a.out.clone().or_else(|| cfg.run_dir.clone()).ok_or_else(|| {
                ConfigError::value("--out", "the run directory is required (no launcher's configuration names one)")
            })?;
            let stage = a.stage.clone().or_else(|| cfg.stage.clone());
            cotransport_run::processes::record_main(&cfg, &out, stage.as_deref(), a.instance)
        }
    }
}

/// `cotransport controller`: robot `--robot I`'s controller, or (`--centralized`) the
/// centralized baseline's one controller; each must match the scenario's law.
fn controller_cmd(a: &ControllerArgs) -> Result<ExitCode> {
    served_by_the_recorder(&a.runtime, "controller")?;
    let cfg = child_config(&a.scenario, &a.runtime)?;
    let centralized = cfg.scenario.law == cotransport_scenario::scenario::LawKind::Centralized;
    let Some(number) = a.robot.filter(|_| !centralized) else {
        if !a.centralized {
            return Err(ConfigError::value(
                format!("--robot {}", a.robot.unwrap_or(0)),
                "the scenario's law is \"centralized\": its one controller is `cotransport controller --centralized`",
            )
            .into());
        }
        if !centralized {
            return Err(ConfigError::value(
                "--centralized",
                "the scenario's law is not \"centralized\": start one controller per robot with --robot I",
            )
            .into());
        }
        let r = cotransport_run::processes::centralized_main(&cfg, a.report.as_deref());
        cotransport_run::processes::leave_domain(&cfg, a.report.is_some());
        return r;
    };
    let n = cfg.scenario.robots.len();
    let robot = RobotId::new(number).filter(|r| r.number() <= n).ok_or_else(|| {
        ConfigError::value(format!("--robot {number}"), format!("out of range, this scenario has robots 1 to {n}"))
    })?;
    let r = cotransport_run::processes::controller_main(&cfg, robot, a.report.as_deref(), a.rejoin);
    cotransport_run::processes::leave_domain(&cfg, a.report.is_some());
    r
}

/// The configuration of a plant, controller or recorder process: its launcher's
/// ([`RunDescriptor::launched_config`]: nothing parsed or validated again), or, started by hand, one built
/// from its own flags.
fn child_config(sa: &ScenarioArgs, ra: &RuntimeArgs) -> Result<RunConfig> {
    let domain = cotransport_run::processes::domain_arg(ra.domain.as_deref())?;
    if let Some(cfg) = RunDescriptor::launched_config(&domain)? {
        return Ok(cfg);
    }
    let mut cfg = run_config(sa, ra)?;
    cfg.domain = Some(domain.id().into());
    Ok(cfg)
}

impl OutputArgs {
    /// The run's outputs.
    pub fn output(&self) -> cotransport_run::supervisor::Output {
        cotransport_run::supervisor::Output {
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
    cotransport_run::config::check_real_time_scenario(&scenario)?;
    let mut placement = placement(&scenario, ra)?;
    if scenario.law == cotransport_scenario::scenario::LawKind::Centralized {
        // One process: the controllers' first core.
        placement.controller_cores.truncate(1);
    }
    let n = scenario.robots.len();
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
        controller_programs: cotransport_run::config::controller_programs(&ra.controller_program, n)?,
        plant_program: cotransport_run::config::plant_program(ra.plant_program.as_deref())?,
        no_stage: ra.no_stage,
        domain: ra.domain.clone(),
        run_dir: None,
        stage: None,
    };
    cfg.check_real_time()?;
    Ok(cfg)
}

/// The scenario's `[runtime]` table with the flags on top.
fn placement(s: &cotransport_scenario::scenario::Scenario, a: &RuntimeArgs) -> Result<Placement, ConfigError> {
    let r = &s.runtime;
    let fifo = !a.no_rt;
    Ok(Placement {
        plant_core: a.plant_core.or(r.plant_core).or(Some(cotransport_run::config::default_core())),
        controller_cores: a
            .controller_cores
            .clone()
            .or_else(|| r.controller_cores.clone())
            .unwrap_or_else(|| cotransport_run::config::default_controller_cores(s.robots.len())),
        plant_priority: fifo.then(|| a.plant_priority.or(r.plant_priority).unwrap_or(80)),
        controller_priority: fifo.then(|| a.controller_priority.or(r.controller_priority).unwrap_or(79)),
        recorder_priority: fifo.then_some(a.recorder_priority).flatten().filter(|&p| p > 0),
        require: a.require_rt,
        mode: a.mode.or(r.mode).unwrap_or_default(),
        time: a.time.or(r.time).unwrap_or_default(),
        zenoh_robots: zenoh_robots(s, a)?,
        listen: a.listen.clone().or_else(|| r.listen.clone()).unwrap_or_default(),
        connect: a.connect.clone().or_else(|| r.connect.clone()),
        insecure: a.insecure,
        certs: a.certs.clone().or_else(|| r.certs.clone()).map(|d| std::path::absolute(&d).unwrap_or(d)),
        overrun: a.overrun.unwrap_or_default(),
        record_buffer_s: a.record_buffer.unwrap_or(cotransport_runtime::ipc::RECORD_BUFFER_S),
        bag_split_mib: a.bag_split.unwrap_or(cotransport_record::bag::SPLIT_MIB_DEFAULT),
        foxglove: a.foxglove.as_deref().map(foxglove_addr).transpose()?,
    })
}

/// `--foxglove` on a process that does not serve the live view (the recorder does): refused
/// rather than ignored.
fn served_by_the_recorder(a: &RuntimeArgs, process: &str) -> Result<(), ConfigError> {
    match a.foxglove.as_deref() {
        Some(addr) => Err(ConfigError::value(
            format!("--foxglove {addr}"),
            format!(
                "the {process} does not serve the live view: the recorder does (`cotransport run --foxglove` or `cotransport record --foxglove`)"
            ),
        )),
        None => Ok(()),
    }
}

/// `--foxglove ADDR`: a socket address (`127.0.0.1:8765`, `[::1]:8765`, `0.0.0.0:9000`) that
/// this machine can listen on now — checked before anything starts (exit 2), by binding it.
fn foxglove_addr(text: &str) -> Result<std::net::SocketAddr, ConfigError> {
    let addr: std::net::SocketAddr = text.parse().map_err(|_| {
        ConfigError::value(
            format!("--foxglove {text}"),
            "give an address and port to listen on, e.g. 127.0.0.1:8765 (this machine only) or 0.0.0.0:8765",
        )
    })?;
    if addr.port() != 0 {
        std::net::TcpListener::bind(addr).map_err(|e| {
            let why = match e.kind() {
                std::io::ErrorKind::AddrInUse => "the address is already in use (another program, perhaps another run, listens there): stop it or choose another port".to_string(),
                std::io::ErrorKind::AddrNotAvailable => "no network interface of this machine has that address: use 127.0.0.1 or 0.0.0.0".to_string(),
                _ => format!("cannot listen there ({e})"),
            };
            ConfigError::value(format!("--foxglove {text}"), why)
        })?;
    }
    Ok(addr)
}

/// Robots over Zenoh: `--zenoh-robots` (or the scenario's), else every robot with
/// `--transport zenoh`, else none.
fn zenoh_robots(s: &cotransport_scenario::scenario::Scenario, a: &RuntimeArgs) -> Result<Vec<RobotId>, ConfigError> {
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

fn sim(sa: &ScenarioArgs, a: &OutputArgs) -> Result<ExitCode> {
    let s = sa.source().resolve()?;
    // Before anything is written: a fault the simulator cannot inject is refused, not left out.
    let stalls = cotransport_sim::injected_stalls(&s)?;
    let dir = fresh_run_dir(a.out.as_deref(), &s.name, "sim")?;
    let scenario_file = dir.join("scenario.toml");
    std::fs::write(&scenario_file, &s.text).with_context(|| format!("writing {}", scenario_file.display()))?;
    let cfg = RunConfig::simulated(sa.source(), s.clone(), &dir);
    let descriptor = serde_json::to_string_pretty(&RunDescriptor::new(&cfg))? + "\n";
    std::fs::write(dir.join("run.json"), descriptor).with_context(|| format!("writing {}/run.json", dir.display()))?;
    let rec = RunRecorder::new(&s, "sim", Some(&dir))
        .with_context(|| format!("creating the series files in {}", dir.display()))?;
    let mcap = SimRecording::create(&dir.join("recording.mcap"), &s)?;
    let started = std::time::Instant::now();
    let mut observers = (rec, mcap);
    let mut simulator = Simulator::with_stalls(&s, stalls).with_telemetry();
    simulator.run(&mut observers);
    let elapsed = started.elapsed();
    let (mut rec, mcap) = observers;
    // The late commands, as the real-time recorder counts them from the plant's report.
    rec.summary_mut().add_late(simulator.plant_report().late.iter().map(|&l| u64::from(l)).sum());
    mcap.finish()?;
    let (period, robots) = (s.period_s.to_string(), s.robots.len().to_string());
    cotransport_record::bag::write_metadata(
        &dir,
        &[
            ("scenario", s.name.as_str()),
            ("mode", "sim"),
            ("period_s", period.as_str()),
            ("robots", robots.as_str()),
            ("ground_truth", "true"),
        ],
    )?;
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

/// `cotransport certs`: the CA and every role's certificate in `out`, or with `add` the roles
/// missing from the CA there (exit 2 on a directory that already holds a CA, or none with
/// `add`, or a host name a certificate cannot carry).
fn certs_cmd(out: &std::path::Path, add: bool, robots: usize, hosts: Vec<String>, days: u32) -> Result<ExitCode> {
    if !(1..=cotransport_runtime::MAX_RT_ROBOTS).contains(&robots) || days == 0 {
        return Err(ConfigError::value(
            format!("--robots {robots} --days {days}"),
            format!("give 1 to {} robots and at least 1 day", cotransport_runtime::MAX_RT_ROBOTS),
        )
        .into());
    }
    let opts = cotransport_certs::MakeOptions::valid_for_days(robots, hosts, days);
    if add {
        if !out.join(cotransport_certs::CA_CERT).exists() {
            return Err(ConfigError::value(
                "--add",
                format!(
                    "{} holds no CA to add to: make one with `cotransport certs --out {0}` (without --add)",
                    out.display()
                ),
            )
            .into());
        }
        let written = cotransport_certs::add(out, &opts).map_err(|e| ConfigError::value("--out", e.to_string()))?;
        if written.is_empty() {
            println!(
                "nothing to add: the plant and robot-1 … robot-{robots} have certificates in {} already",
                out.display()
            );
            return Ok(ExitCode::SUCCESS);
        }
        println!(
            "added {} certificate(s) to the CA in {} (the others kept; none ends after the CA): give each new host ca.pem and its role's .pem and .key only",
            written.len() / 2,
            out.display()
        );
        for p in written {
            println!("  {}", p.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let written = cotransport_certs::make(out, &opts).map_err(|e| ConfigError::value("--out", e.to_string()))?;
    println!(
        "made a CA and {} certificates in {} (valid {days} days; keys 0600): give each host ca.pem and its role's .pem and .key only, keep ca.key off the robots' hosts",
        robots + 1,
        out.display()
    );
    for p in written {
        println!("  {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn replay_cmd(dir: &std::path::Path, scenario: Option<&str>, json: bool) -> Result<ExitCode> {
    let r = cotransport_tools::replay::replay(dir, scenario)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else if let (Some(first), Some(largest)) = (r.first_difference, r.largest_difference) {
        println!(
            "first difference at tick {}, robot {}: |ΔF| {:.3e}, |Δt_local| {:.3e} s ({} of {} commands differ; the largest |ΔF| {:.3e} at tick {}, robot {})",
            first.tick, first.robot, first.force_n, first.t_local_s, r.differing, r.compared, largest.force_n, largest.tick, largest.robot
        );
    } else {
        println!("identical: {} commands, bit for bit ({} controller restarts replayed)", r.compared, r.restarts);
    }
    Ok(if r.identical() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn identify_cmd(a: IdentifyArgs) -> Result<ExitCode> {
    let mut s = Scenario::load(&a.scenario)?;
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

#[cfg(test)]
mod config_tests {
    use super::{run_config, RuntimeArgs, ScenarioArgs};
    use cotransport_record::summary::RunRecorder;
    use cotransport_run::config::{parse_skew, RunConfig};
    use cotransport_run::domains::{read_run_config, RunDescriptor};
    use cotransport_runtime::LocalClock;
    use cotransport_scenario::scenario::{RunMode, Scenario};
    use cotransport_scenario::{ConfigError, RobotId};
    use cotransport_sim::Simulator;

    fn config(sa: ScenarioArgs) -> RunConfig {
        let ra = RuntimeArgs { no_rt: true, zenoh_robots: Some(vec![2]), ..Default::default() };
        run_config(&sa, &ra).expect("a usable configuration")
    }

    fn simulated(s: &Scenario) -> cotransport_record::summary::Summary {
        let mut rec = RunRecorder::new(s, "sim", None).unwrap();
        Simulator::new(s).run(&mut rec);
        rec.finish().unwrap()
    }

    /// What a child reads back is the launcher's configuration exactly: the same JSON, and a
    /// run of its scenario identical to the launcher's to the last bit (a generated ring, skew
    /// and noise included: every f64 survives the round trip).
    #[test]
    fn a_configuration_reads_back_exactly() {
        let text = cotransport_scenario::builtin::get("paper-trapezoid").unwrap().to_string()
            + "\n[sensor]\nnoise_std_n = 0.3\nbias_n = [0.01, 0.2, -0.1]\ndelay_ticks = 2\nseed = 7\n";
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("noisy.toml");
        std::fs::write(&file, text).unwrap();
        let cfg = config(ScenarioArgs {
            scenario: file.display().to_string(),
            duration: Some(0.5),
            robots: Some(5),
            skew: vec!["robot=3,offset=0.013,drift_ppm=77".into()],
            fault: vec!["garbage:robot=4,at=0.2,for=0.01,value=inf".into(), "kill:robot=1,at=0.3".into()],
            squeeze_from: None,
        });
        let json = serde_json::to_string(&cfg).unwrap();
        let back: RunConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
        assert_eq!(back.scenario.robots, cfg.scenario.robots);
        assert_eq!(back.scenario.faults, cfg.scenario.faults);
        assert_eq!(back.placement, cfg.placement);
        assert_eq!(back.placement.zenoh_robots, vec![RobotId::new(2).unwrap()]);
        assert_eq!(back.scenario.robots[2].clock, LocalClock::new(0.013, 77.0));
        let (a, b) = (simulated(&cfg.scenario), simulated(&back.scenario));
        assert_eq!(serde_json::to_value(&a).unwrap(), serde_json::to_value(&b).unwrap());
        assert_eq!(a.robots, 5);
    }

    /// A run directory's `run.json` gives its configuration back; one written before the
    /// configuration existed (only the scenario's sources) is resolved again.
    #[test]
    fn a_run_directory_gives_its_configuration_back() {
        let mut cfg =
            config(ScenarioArgs { scenario: "paper-trapezoid".into(), duration: Some(2.0), ..Default::default() });
        let dir = tempfile::tempdir().unwrap();
        cfg.domain = Some("t1".into());
        cfg.run_dir = Some(dir.path().to_path_buf());
        let desc = RunDescriptor::new(&cfg);
        std::fs::write(dir.path().join("run.json"), serde_json::to_string_pretty(&desc).unwrap()).unwrap();
        let back = read_run_config(dir.path()).unwrap();
        assert_eq!((back.scenario.duration_s, back.domain.as_deref()), (2.0, Some("t1")));
        assert_eq!(back.source, cfg.source);
        let old = serde_json::json!({
            "domain": "t2", "scenario": {"scenario": "paper-trapezoid", "robots": 4, "skew": [], "fault": []},
            "name": "paper-trapezoid", "robots": 4, "mode": "free", "run_dir": dir.path(),
            "launcher_pid": 1, "started_unix_s": 0.0,
        });
        std::fs::write(dir.path().join("run.json"), old.to_string()).unwrap();
        let back = read_run_config(dir.path()).unwrap();
        assert_eq!((back.scenario.robots.len(), back.placement.mode), (4, RunMode::Free));
        std::fs::write(dir.path().join("run.json"), "{}").unwrap();
        let e = read_run_config(dir.path()).unwrap_err();
        assert!(matches!(e, ConfigError::File { .. }) && e.to_string().contains("not a run descriptor"), "{e}");
    }

    #[test]
    fn robot_ids_count_from_one_and_index_from_zero() {
        assert_eq!(RobotId::new(0), None);
        let r = RobotId::new(3).unwrap();
        assert_eq!((r.number(), r.index(), r.to_string()), (3, 2, "3".to_string()));
        assert_eq!(RobotId::from_index(2), r);
        assert_eq!(RobotId::all(3).map(RobotId::number).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(serde_json::to_string(&r).unwrap(), "3");
        assert_eq!(serde_json::from_str::<RobotId>("3").unwrap(), r);
        assert!(serde_json::from_str::<RobotId>("0").is_err());
    }

    /// Bad input is a [`ConfigError`] naming the flag, with exit code 2.
    #[test]
    fn bad_settings_are_config_errors_with_exit_code_2() {
        let sa = ScenarioArgs { scenario: "paper-trapezoid".into(), ..Default::default() };
        for (ra, needle) in [
            (RuntimeArgs { record_buffer: Some(0.0), ..Default::default() }, "--record-buffer 0: give the seconds"),
            (RuntimeArgs { zenoh_robots: Some(vec![4]), ..Default::default() }, "--zenoh-robots 4: out of range"),
            (RuntimeArgs { zenoh_robots: Some(vec![0]), ..Default::default() }, "--zenoh-robots 0: out of range"),
            (RuntimeArgs { restart_backoff: Some(-1.0), ..Default::default() }, "--restart-backoff: must be zero"),
        ] {
            let e = run_config(&sa, &ra).unwrap_err();
            assert!(e.to_string().contains(needle), "{e}");
            assert_eq!(e.exit_code(), 2);
        }
        let e = parse_skew("robot=0,offset=1").unwrap_err();
        assert!(e.to_string().starts_with("--skew robot=0,offset=1: robot = '0' is not a robot number"), "{e}");
    }
}
