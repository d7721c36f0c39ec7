//! A plant program of the user's own: a binary outside this project that runs its own
//! [`Hardware`] (real robots, another simulator, a fake robot behind a socket) as the run's
//! real-time plant process, started by `cotransport run --plant-program PATH` in place of the
//! built-in `cotransport plant` (docs/RUNTIME.md, "Your own hardware"; `examples/own-plant`).
//!
//! The launcher starts the program as it starts the built-in plant, with the documented command
//! line
//!
//! ```text
//! PATH --expect-recorder --epoch-file FILE --domain D --report FILE
//! ```
//!
//! and the environment `COTRANSPORT_DOMAIN=D`, `COTRANSPORT_RUN_DIR=<run directory>`. The
//! program reads the run's configuration from its launcher (the domain's `run.json`: the
//! scenario with every override, the placement), builds its hardware from it, and hands it to
//! [`main`], which does the rest as the built-in plant does
//! ([`plant_main_with`](crate::processes::plant_main_with)): the domain's services, the remote
//! robots' bridge, the wait for every controller and the recorder, the core and SCHED_FIFO
//! priority, the warm-up, the hard loop with its watchdog and telemetry, the report.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use cotransport_hardware::Hardware;
use cotransport_scenario::ConfigError;

use crate::processes::{plant_main_with, PlantOptions};
use crate::RunConfig;

/// The environment variable that names the domain of a plant program's run.
pub const ENV_DOMAIN: &str = "COTRANSPORT_DOMAIN";
/// The environment variable that names the run directory of a plant program's run.
pub const ENV_RUN_DIR: &str = "COTRANSPORT_RUN_DIR";

/// A plant program's documented command line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlantProgramArgs {
    /// `--domain D`: the run's domain.
    pub domain: String,
    /// `--report FILE`: where its end-of-run report goes.
    pub report: Option<PathBuf>,
    /// `--epoch-file FILE`: where the run's epoch goes before the warm-up.
    pub epoch_file: Option<PathBuf>,
    /// `--expect-recorder`: wait for the recorder too.
    pub expect_recorder: bool,
}

impl PlantProgramArgs {
    /// Parses the documented command line (`args` without the program's name).
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, ConfigError> {
        let usage = "usage: PROGRAM [--expect-recorder] [--epoch-file FILE] --domain D [--report FILE] \
                     (as `cotransport run --plant-program` starts it)";
        let bad = |what: String| ConfigError::value("the command line", format!("{what}; {usage}"));
        let (mut domain, mut report, mut epoch_file, mut expect_recorder) = (None, None, None, false);
        let mut args = args.into_iter();
        while let Some(a) = args.next() {
            let mut value = |name: &str| args.next().ok_or_else(|| bad(format!("{name} needs a value")));
            match a.as_str() {
                "--domain" => domain = Some(value("--domain")?),
                "--report" => report = Some(PathBuf::from(value("--report")?)),
                "--epoch-file" => epoch_file = Some(PathBuf::from(value("--epoch-file")?)),
                "--expect-recorder" => expect_recorder = true,
                other => return Err(bad(format!("unknown argument {other}"))),
            }
        }
        let domain = domain.ok_or_else(|| bad("--domain is missing".into()))?;
        Ok(Self { domain, report, epoch_file, expect_recorder })
    }
}

/// The whole `main` of a plant program: parses its command line, reads its launcher's
/// configuration of the run, asks `make_hardware` for the run's hardware, and runs it as the
/// run's real-time plant process ([`plant_main_with`]). Errors go to stderr, named; the exit
/// code is the built-in plant's: 0 at the run's end, 2 for bad input (a wrong command line, no
/// launcher, hardware `make_hardware` refuses with a [`ConfigError`], or that drives another
/// number of robots than the scenario), 130 when stopped, 1 for any other failure (a hardware
/// fault: its emergency stop).
///
/// The program must install [`CountingAllocator`](cotransport_runtime::alloc::CountingAllocator)
/// as its global allocator, so that its report proves the loop allocation-free; without it
/// `main` refuses to run (exit 2).
pub fn main<H, F>(make_hardware: F) -> ExitCode
where
    H: Hardware,
    F: FnOnce(&RunConfig) -> Result<H>,
{
    cotransport_runtime::alloc::init_tracing();
    cotransport_runtime::ipc::quiet_logs();
    let name = std::env::args().next().unwrap_or_else(|| "plant program".into());
    match run(make_hardware) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {name}: {e:#}");
            ExitCode::from(crate::exit_code(&e))
        }
    }
}

fn run<H, F>(make_hardware: F) -> Result<ExitCode>
where
    H: Hardware,
    F: FnOnce(&RunConfig) -> Result<H>,
{
    let args = PlantProgramArgs::parse(std::env::args().skip(1))?;
    let cfg = crate::program::launched_config(&args.domain, "--plant-program")?;
    let opts = PlantOptions {
        expect_recorder: args.expect_recorder,
        report: args.report.as_deref(),
        epoch_file: args.epoch_file.as_deref(),
    };
    plant_main_with(&cfg, &opts, make_hardware)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(a: &[&str]) -> Result<PlantProgramArgs, ConfigError> {
        PlantProgramArgs::parse(a.iter().map(|s| s.to_string()))
    }

    #[test]
    fn the_documented_command_line_parses_and_a_wrong_one_is_named() {
        let a =
            parse(&["--expect-recorder", "--epoch-file", "/r/e", "--domain", "d1", "--report", "/r/p.json"]).unwrap();
        let want = PlantProgramArgs {
            domain: "d1".into(),
            report: Some("/r/p.json".into()),
            epoch_file: Some("/r/e".into()),
            expect_recorder: true,
        };
        assert_eq!(a, want);
        for (args, said) in [
            (&["--report", "x"][..], "--domain is missing"),
            (&["--domain"][..], "--domain needs a value"),
            (&["--domain", "d", "--robot", "1"][..], "unknown argument --robot"),
        ] {
            let e = parse(args).unwrap_err().to_string();
            assert!(e.contains(said) && e.contains("usage:"), "{args:?}: {e}");
        }
    }
}
