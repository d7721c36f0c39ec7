//! The flags of the latency harness (`bench`) and of its baseline processes (`bench-peer`),
//! parsed here, in the binary, into the typed options `cotransport-bench` takes.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use cotransport_bench::floor::Broadcast;
use cotransport_bench::harness::{BenchCommon, BenchOptions, PeerRole, Suite};
use cotransport_bench::pingpong::Transport;

/// `cotransport bench`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// The suite.
    #[command(subcommand)]
    pub suite: SuiteArg,
    #[command(flatten)]
    /// Options of every suite.
    pub common: BenchCommonArgs,
}

/// Options shared by the suites.
#[derive(Args, Debug, Clone)]
pub struct BenchCommonArgs {
    /// A short version: fewer and shorter runs.
    #[arg(long, global = true)]
    pub quick: bool,
    /// Load the machine during the measurement (stress-ng where installed, else a built-in
    /// CPU and memory hog; unpinned, normal priority).
    #[arg(long, global = true)]
    pub stress: bool,
    /// Directory for bench.json, the logs, the plots and the runs [default: runs/bench-<time>].
    #[arg(long, global = true)]
    pub out: Option<PathBuf>,
    /// The loop-timing budget for the critical path [µs, default: the period].
    #[arg(long, global = true)]
    pub budget_us: Option<f64>,
    /// Any late command breaks the budget too.
    #[arg(long, global = true)]
    pub fail_on_late: bool,
    /// Print nothing but errors; the exit code tells the outcome (bench.json is written all the same).
    #[arg(long, short, global = true)]
    pub quiet: bool,
}

/// The suites.
#[derive(Subcommand, Debug, Clone)]
pub enum SuiteArg {
    /// Every suite in turn.
    All,
    /// Wake-up latency: a bare absolute-deadline timer loop, cyclictest, and the plant's loop.
    Jitter,
    /// State → command exchange: the runtime against bare iceoryx2, Unix-socket and UDP ping-pongs.
    Roundtrip,
    /// The paper's asynchronous start and more: robot 1's clock offset and drift, real time and simulated.
    Skew,
    /// N = 3, 8, 16, 32, 64, 128 robots: round trip, late commands, CPU load, and the machine's
    /// floor at the same N (bare processes woken by one futex broadcast) with ratios to it.
    Scale,
    /// The loop-timing budget check (exit status 1 when broken).
    Budget {
        /// Check an existing run directory instead of making a run.
        #[arg(long)]
        run: Option<PathBuf>,
    },
    /// One run per fault kind on the paper's trapezoid: detection, peak errors, recovery, data
    /// lost, leftovers (the README's robustness table).
    Faults,
    /// A live monitor attached mid-run against none, alternating: late commands, round trips,
    /// plant wake-ups and allocations of the real-time processes (it must not disturb them).
    Monitor {
        /// Pairs of runs (one without, one with a monitor).
        #[arg(long, default_value_t = 3)]
        pairs: usize,
    },
    /// The paper's scenarios back to back with random faults (seeded), for a while: totals of
    /// ticks, faults, detections, restarts, late commands, leftovers and memory.
    Soak {
        /// How long [minutes].
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Seed of the scenario and fault choices.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// One long run of the paper's circle (with --stress: stress-ng beside it), per minute: the
    /// plant's wake-up and the round trip (max, p99.99), late commands, host stalls; every
    /// process's resident memory at the start and the end, /dev/shm, disk written, ticks
    /// recorded against ticks run; a plot (docs/BENCHMARKS.md, "An hour under load").
    Endurance {
        /// How long [minutes].
        #[arg(long, default_value_t = 60.0)]
        minutes: f64,
        /// Robots.
        #[arg(long, default_value_t = 3)]
        robots: usize,
        /// The run's `--bag-split` (the bag's file size [MiB]; 0: one file) [default: the run's].
        #[arg(long, value_name = "MiB")]
        bag_split: Option<u64>,
    },
}

/// `cotransport bench-peer`: the baselines' processes (started by the harness).
#[derive(Args, Debug, Clone)]
pub struct PeerArgs {
    /// Which peer.
    #[command(subcommand)]
    pub role: PeerRoleArg,
}

/// A baseline process.
#[derive(Subcommand, Debug, Clone)]
pub enum PeerRoleArg {
    /// The bare timer loop: prints its encoded histogram.
    Timer {
        /// Core.
        #[arg(long)]
        core: usize,
        /// SCHED_FIFO priority.
        #[arg(long)]
        priority: u8,
        /// Ticks at 1 kHz.
        #[arg(long)]
        ticks: u64,
    },
    /// The plant side of a ping-pong: prints its result as JSON.
    Ping {
        /// Transport.
        #[arg(long)]
        transport: Transport,
        /// Endpoint name shared with the pong.
        #[arg(long)]
        endpoint: String,
        /// Core.
        #[arg(long)]
        core: usize,
        /// SCHED_FIFO priority.
        #[arg(long)]
        priority: u8,
        /// Exchanges at 1 kHz.
        #[arg(long)]
        exchanges: u64,
    },
    /// The controller side of a ping-pong.
    Pong {
        /// Transport.
        #[arg(long)]
        transport: Transport,
        /// Endpoint name shared with the ping.
        #[arg(long)]
        endpoint: String,
        /// Core.
        #[arg(long)]
        core: usize,
        /// SCHED_FIFO priority.
        #[arg(long)]
        priority: u8,
    },
    /// The machine's floor: a bare plant and N forked bare controllers woken once a tick by one
    /// broadcast; prints its result as JSON.
    Floor {
        /// How the plant wakes the controllers: futex, eventfd or iceoryx2.
        #[arg(long)]
        broadcast: Broadcast,
        /// Controllers.
        #[arg(long)]
        robots: usize,
        /// Ticks at 1 kHz.
        #[arg(long)]
        ticks: u64,
        /// The plant's core (SCHED_FIFO 80).
        #[arg(long)]
        plant_core: usize,
        /// The controllers' cores (SCHED_FIFO 79): robot i on the ((i − 1) mod count)-th.
        #[arg(long, value_delimiter = ',', required = true)]
        controller_cores: Vec<usize>,
    },
    /// A CPU and memory hog for `--stress` where stress-ng is missing.
    Hog {
        /// How long.
        #[arg(long)]
        seconds: u64,
    },
}

impl From<BenchArgs> for BenchOptions {
    fn from(a: BenchArgs) -> Self {
        let BenchCommonArgs { quick, stress, out, budget_us, fail_on_late, quiet } = a.common;
        let suite = match a.suite {
            SuiteArg::All => Suite::All,
            SuiteArg::Jitter => Suite::Jitter,
            SuiteArg::Roundtrip => Suite::Roundtrip,
            SuiteArg::Skew => Suite::Skew,
            SuiteArg::Scale => Suite::Scale,
            SuiteArg::Budget { run } => Suite::Budget { run },
            SuiteArg::Faults => Suite::Faults,
            SuiteArg::Monitor { pairs } => Suite::Monitor { pairs },
            SuiteArg::Soak { minutes, seed } => Suite::Soak { minutes, seed },
            SuiteArg::Endurance { minutes, robots, bag_split } => Suite::Endurance { minutes, robots, bag_split },
        };
        Self { suite, common: BenchCommon { quick, stress, out, budget_us, fail_on_late, quiet } }
    }
}

impl From<PeerArgs> for PeerRole {
    fn from(a: PeerArgs) -> Self {
        match a.role {
            PeerRoleArg::Timer { core, priority, ticks } => PeerRole::Timer { core, priority, ticks },
            PeerRoleArg::Ping { transport, endpoint, core, priority, exchanges } => {
                PeerRole::Ping { transport, endpoint, core, priority, exchanges }
            }
            PeerRoleArg::Pong { transport, endpoint, core, priority } => {
                PeerRole::Pong { transport, endpoint, core, priority }
            }
            PeerRoleArg::Floor { broadcast, robots, ticks, plant_core, controller_cores } => {
                PeerRole::Floor { broadcast, robots, ticks, plant_core, controller_cores }
            }
            PeerRoleArg::Hog { seconds } => PeerRole::Hog { seconds },
        }
    }
}
