//! A controller program of the user's own: a binary outside this project that runs its own
//! [`ControlLaw`] as a robot's real-time controller process, started by `cotransport run
//! --controller-program PATH` in place of the built-in `cotransport controller`
//! (docs/RUNTIME.md, "Your own controller"; `examples/own-controller`).
//!
//! The launcher starts the program as it starts the built-in controller, with the documented
//! command line
//!
//! ```text
//! PATH --robot I --domain D --report FILE [--rejoin]
//! ```
//!
//! (`I` 1-based; `--rejoin` for a restart after a crash) and the environment
//! `COTRANSPORT_DOMAIN=D`, `COTRANSPORT_ROBOT=I`, `COTRANSPORT_RUN_DIR=<run directory>`. The
//! program reads the run's configuration from its launcher (the domain's `run.json`: the
//! scenario with every override, the placement), builds its law from it, and hands it to
//! [`main`], which does the rest as the built-in controller does
//! ([`run_controller`](crate::processes::run_controller)): connect, apply the core and
//! SCHED_FIFO priority, wait, answer, rejoin, report.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use cotransport_controllers::ControlLaw;
use cotransport_scenario::ConfigError;
pub use cotransport_scenario::RobotId;

use crate::domains::RunDescriptor;
use crate::processes::{domain_arg, run_controller};
use crate::RunConfig;

/// The environment variable that names the domain of a controller program's run.
pub const ENV_DOMAIN: &str = "COTRANSPORT_DOMAIN";
/// The environment variable that names the robot (1-based) a controller program drives.
pub const ENV_ROBOT: &str = "COTRANSPORT_ROBOT";
/// The environment variable that names the run directory of a controller program's run.
pub const ENV_RUN_DIR: &str = "COTRANSPORT_RUN_DIR";

/// A controller program's documented command line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProgramArgs {
    /// `--robot I`: the robot it drives.
    pub robot: usize,
    /// `--domain D`: the run's domain.
    pub domain: String,
    /// `--report FILE`: where its end-of-run report goes.
    pub report: Option<PathBuf>,
    /// `--rejoin`: a restart after this robot's controller died.
    pub rejoin: bool,
}

impl ProgramArgs {
    /// Parses the documented command line (`args` without the program's name).
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, ConfigError> {
        let usage = "usage: PROGRAM --robot I --domain D [--report FILE] [--rejoin] (as `cotransport run --controller-program` starts it)";
        let bad = |what: String| ConfigError::value("the command line", format!("{what}; {usage}"));
        let (mut robot, mut domain, mut report, mut rejoin) = (None, None, None, false);
        let mut args = args.into_iter();
        while let Some(a) = args.next() {
            let mut value = |name: &str| args.next().ok_or_else(|| bad(format!("{name} needs a value")));
            match a.as_str() {
                "--robot" => {
                    let v = value("--robot")?;
                    robot = Some(v.parse::<usize>().map_err(|_| bad(format!("--robot {v} is not a robot number")))?);
                }
                "--domain" => domain = Some(value("--domain")?),
                "--report" => report = Some(PathBuf::from(value("--report")?)),
                "--rejoin" => rejoin = true,
                other => return Err(bad(format!("unknown argument {other}"))),
            }
        }
        Ok(Self {
            robot: robot.ok_or_else(|| bad("--robot is missing".into()))?,
            domain: domain.ok_or_else(|| bad("--domain is missing".into()))?,
            report,
            rejoin,
        })
    }
}

/// The whole `main` of a controller program: parses its command line, reads its launcher's
/// configuration of the run, asks `make_law` for robot `I`'s law, and runs it as the robot's
/// real-time controller ([`run_controller`]). Errors go to stderr, named; the exit code is
/// the built-in controller's: 0 at the run's end, 2 for bad input (a wrong command line, no
/// launcher, a law `make_law` refuses with a [`ConfigError`]), 3 when the plant is gone, 1
/// for any other failure.
///
/// The program must install [`CountingAllocator`](cotransport_runtime::alloc::CountingAllocator)
/// as its global allocator, so that its report proves the loop allocation-free; without it
/// `main` refuses to run (exit 2).
pub fn main<L, F>(make_law: F) -> ExitCode
where
    L: ControlLaw + Clone,
    F: FnOnce(&RunConfig, RobotId) -> Result<L>,
{
    cotransport_runtime::alloc::init_tracing();
    cotransport_runtime::ipc::quiet_logs();
    let name = std::env::args().next().unwrap_or_else(|| "controller program".into());
    match run(make_law) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {name}: {e:#}");
            ExitCode::from(crate::exit_code(&e))
        }
    }
}

fn run<L, F>(make_law: F) -> Result<ExitCode>
where
    L: ControlLaw + Clone,
    F: FnOnce(&RunConfig, RobotId) -> Result<L>,
{
    let args = ProgramArgs::parse(std::env::args().skip(1))?;
    let cfg = launched_config(&args.domain, "--controller-program")?;
    let n = cfg.scenario.robots.len();
    let robot = RobotId::new(args.robot).filter(|r| r.number() <= n).ok_or_else(|| {
        ConfigError::value(format!("--robot {}", args.robot), format!("out of range, this run has robots 1 to {n}"))
    })?;
    let law = make_law(&cfg, robot).with_context(|| format!("building robot {robot}'s law"))?;
    run_controller(&cfg, robot, law, args.report.as_deref(), args.rejoin)
}

/// What a program of the user's own (a controller's or the plant's) checks before anything
/// else: that it counts its allocations (its report must prove the loop allocation-free), and
/// that a launcher started it with `flag` in `domain`: the run's configuration it wrote there.
/// Either missing is bad input (exit 2), named.
pub(crate) fn launched_config(domain: &str, flag: &str) -> Result<RunConfig> {
    if !cotransport_runtime::alloc::counting() {
        bail!(ConfigError::value(
            "the program",
            "it does not count its allocations: install `#[global_allocator] static A: \
             cotransport_runtime::alloc::CountingAllocator = CountingAllocator;` so that its report proves the loop \
             allocation-free"
        ));
    }
    let d = domain_arg(Some(domain))?;
    let cfg = RunDescriptor::launched_config(&d)?.ok_or_else(|| {
        ConfigError::value(
            format!("--domain {domain}"),
            format!(
                "no launcher's configuration for me there: this program is started by `cotransport run {flag} PATH`, \
                 which writes the run's configuration first"
            ),
        )
    })?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(a: &[&str]) -> Result<ProgramArgs, ConfigError> {
        ProgramArgs::parse(a.iter().map(|s| s.to_string()))
    }

    #[test]
    fn the_documented_command_line_parses_and_a_wrong_one_is_named() {
        let a = parse(&["--robot", "2", "--domain", "d1", "--report", "/r/c.json", "--rejoin"]).unwrap();
        assert_eq!(a, ProgramArgs { robot: 2, domain: "d1".into(), report: Some("/r/c.json".into()), rejoin: true });
        assert!(parse(&["--domain", "d1"]).unwrap_err().to_string().contains("--robot is missing"));
        assert!(parse(&["--robot", "x", "--domain", "d"]).unwrap_err().to_string().contains("not a robot number"));
        assert!(parse(&["--robot", "1", "--domain", "d", "--fast"]).unwrap_err().to_string().contains("--fast"));
        assert!(parse(&["--robot"]).unwrap_err().to_string().contains("needs a value"));
    }
}
