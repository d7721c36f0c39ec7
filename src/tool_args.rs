//! The flags of the operator's tools (`monitor`, `sweep`), parsed here, in the binary, into the
//! typed options the library crates take.

use std::path::PathBuf;

use clap::Args;
use cotransport_tools::monitor::MonitorOptions;
use cotransport_tools::sweep::SweepOptions;

/// `cotransport monitor` arguments.
#[derive(Args, Debug, Clone)]
pub struct MonitorArgs {
    /// The domain to attach to [default: the newest running one, see `cotransport domains`].
    pub domain: Option<String>,
    /// Show a finished run from its run directory instead of a live domain.
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "domain")]
    pub from: Option<PathBuf>,
    /// Screen refresh interval [ms].
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(20..=10_000))]
    pub interval_ms: u64,
    /// Print plain-text frames on stdout (one per interval, until the run ends) instead of the
    /// dashboard: for scripts and logs. Implied when stdout is not a terminal.
    #[arg(long)]
    pub batch: bool,
    /// With --batch, print only the last frame (when the run ends).
    #[arg(long, requires = "batch")]
    pub last_only: bool,
    /// Frame size of --batch, COLUMNSxROWS.
    #[arg(long, default_value = "120x36", value_name = "COLSxROWS")]
    pub size: String,
    /// How long to wait for a named domain to start, and for its recorder's relay [s].
    #[arg(long, default_value_t = 10.0)]
    pub wait: f64,
}

impl From<MonitorArgs> for MonitorOptions {
    fn from(a: MonitorArgs) -> Self {
        let MonitorArgs { domain, from, interval_ms, batch, last_only, size, wait } = a;
        Self { domain, from, interval_ms, batch, last_only, size, wait }
    }
}

/// `cotransport sweep` arguments.
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    /// The scenario (a file or a shipped name, as for `sim`).
    pub scenario: String,
    /// `KEY=VALUES`: a dotted key into the scenario and its values, `A:B:STEP` (A + i·STEP up
    /// to B, computed in decimal so that 0.4 is exactly 0.4) or a comma list (`1,2.5,4`);
    /// repeat for a cartesian product.
    #[arg(long = "set", value_name = "KEY=VALUES", required = true)]
    pub set: Vec<String>,
    /// Run every combination with sensor-noise seeds 1..=N (`sensor.seed`; a `seed` column).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Through real processes at 1 kHz (`cotransport run`), one run after another, instead of
    /// the simulator.
    #[arg(long)]
    pub rt: bool,
    /// Output directory (default: `runs/<scenario>-sweep-<time>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Parallel simulator runs (default: every core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print nothing but errors and the output directory.
    #[arg(long, short)]
    pub quiet: bool,
}

impl From<SweepArgs> for SweepOptions {
    fn from(a: SweepArgs) -> Self {
        let SweepArgs { scenario, set, seeds, rt, out, jobs, quiet } = a;
        Self { scenario, set, seeds, rt, out, jobs, quiet }
    }
}
