//! `cotransport bench`: the latency harness. Every suite measures the real runtime (it starts
//! `cotransport run` as a child, the same processes a user runs) side by side with the
//! baselines a user would otherwise pick, in one run, on the same cores and priorities, and
//! reports distributions (p50 … max, count) and ratios to the baseline measured in that run.
//!
//! Output, in the bench directory: `bench.json` (every figure and the machine's description),
//! `<suite>.hlog` (HdrHistogram interval logs), PNG plots, the run directories of the real-time
//! runs, and a human table on stdout.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use crate::floor::{Broadcast, FloorConfig, FloorResult};
use crate::pingpong::{PingConfig, PingResult, PongConfig, Transport};
use anyhow::{bail, Context, Result};
use cotransport_runtime::budget::{self, BudgetRule, BudgetVerdict};
use cotransport_runtime::rt::RtRequest;
use cotransport_runtime::stats::{read_interval_log, write_interval_log, LatencyHistogram, Percentiles};
use indicatif::ProgressBar;
use serde::Serialize;
use serde_json::{json, Value};

use cotransport_record::plots;
use cotransport_record::summary::{RunRecorder, Summary};
use cotransport_run::config::{default_controller_cores, default_core};
use cotransport_run::progress;
use cotransport_scenario::Scenario;
use cotransport_sim::Simulator;

/// `println!` unless `--quiet` (the first argument).
macro_rules! println_unless_quiet {
    ($quiet:expr) => {
        if !$quiet {
            println!()
        }
    };
    ($quiet:expr, $($arg:tt)*) => {
        if !$quiet {
            println!($($arg)*)
        }
    };
}

mod budget_check;
mod endurance;
mod faults;
mod jitter;
mod monitor;
mod peers;
mod roundtrip;
mod scale;
mod skew;
mod soak;

pub use peers::{peer, PeerRole};

/// What `cotransport bench` runs (the binary parses its flags into these).
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The suite.
    pub suite: Suite,
    /// Options of every suite.
    pub common: BenchCommon,
}

/// Options shared by the suites.
#[derive(Debug, Clone)]
pub struct BenchCommon {
    /// A short version: fewer and shorter runs.
    pub quick: bool,
    /// Load the machine during the measurement (stress-ng where installed, else a built-in
    /// CPU and memory hog; unpinned, normal priority).
    pub stress: bool,
    /// Directory for bench.json, the logs, the plots and the runs [default: runs/bench-<time>].
    pub out: Option<PathBuf>,
    /// The loop-timing budget for the critical path [µs, default: the period].
    pub budget_us: Option<f64>,
    /// Any late command breaks the budget too.
    pub fail_on_late: bool,
    /// Print nothing but errors; the exit code tells the outcome (bench.json is written all the same).
    pub quiet: bool,
}

/// The suites.
#[derive(Debug, Clone)]
pub enum Suite {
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
        run: Option<PathBuf>,
    },
    /// One run per fault kind on the paper's trapezoid: detection, peak errors, recovery, data
    /// lost, leftovers (the README's robustness table).
    Faults,
    /// A live monitor attached mid-run against none, alternating: late commands, round trips,
    /// plant wake-ups and allocations of the real-time processes (it must not disturb them).
    Monitor {
        /// Pairs of runs (one without, one with a monitor).
        pairs: usize,
    },
    /// The paper's scenarios back to back with random faults (seeded), for a while: totals of
    /// ticks, faults, detections, restarts, late commands, leftovers and memory.
    Soak {
        /// How long [minutes].
        minutes: f64,
        /// Seed of the scenario and fault choices.
        seed: u64,
    },
    /// One long run of the paper's circle, sampled per minute: wake-up and round trip (max,
    /// p99.99), late commands, host stalls, resident memory, `/dev/shm`, disk, ticks recorded.
    Endurance {
        /// How long [minutes].
        minutes: f64,
        /// Robots.
        robots: usize,
        /// The run's `--bag-split` [MiB], if given.
        bag_split: Option<u64>,
    },
}

/// One row of a latency table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// What was measured.
    pub name: String,
    /// Its distribution [µs].
    pub percentiles: Percentiles,
    /// p99 against the table's baseline (the first row) measured in the same run.
    pub ratio_p99: Option<f64>,
}

fn rows(named: &[(&str, &LatencyHistogram)]) -> Vec<Row> {
    let base = named.first().map(|(_, h)| h.percentiles().p99).unwrap_or(0.0);
    named
        .iter()
        .enumerate()
        .map(|(i, (n, h))| {
            let p = h.percentiles();
            Row { name: n.to_string(), percentiles: p, ratio_p99: (i > 0 && base > 0.0).then(|| p.p99 / base) }
        })
        .collect()
}

fn print_table(title: &str, rows: &[Row], quiet: bool) {
    println_unless_quiet!(quiet, "\n{title}");
    println_unless_quiet!(
        quiet,
        "  {:34} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "[µs]",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "count",
        "p99 ratio"
    );
    for r in rows {
        let p = &r.percentiles;
        let ratio = r.ratio_p99.map_or("baseline".to_string(), |x| format!("{x:.2}×"));
        println_unless_quiet!(
            quiet,
            "  {:34} {:9.1} {:9.1} {:9.1} {:9.1} {:9.1} {:8} {:>9}",
            r.name,
            p.p50,
            p.p90,
            p.p99,
            p.p999,
            p.max,
            p.count,
            ratio
        );
    }
}

/// Load on the machine during a measurement, ended by pid when dropped.
struct Stress {
    child: Child,
    what: String,
}

impl Stress {
    fn start(seconds: u64) -> Result<Self> {
        let (child, what) = if which("stress-ng") {
            let c = Command::new("stress-ng")
                .args(["--cpu", "2", "--vm", "1", "--vm-bytes", "256M", "--timeout", &format!("{seconds}s"), "--quiet"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("starting stress-ng")?;
            (c, "stress-ng --cpu 2 --vm 1 --vm-bytes 256M".to_string())
        } else {
            let c = Command::new(std::env::current_exe()?)
                .args(["bench-peer", "hog", "--seconds", &seconds.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("starting the built-in hog")?;
            (c, "built-in hog (2 CPU threads, 256 MiB memory churn)".to_string())
        };
        Ok(Self { child, what })
    }
}

impl Drop for Stress {
    fn drop(&mut self) {
        // SAFETY: signals our own child by pid; stress-ng forwards SIGTERM to its workers.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The number of a `key: value [kB]` line of a `/proc` file (`/proc/<pid>/status`, `/proc/<pid>/io`,
/// `/proc/meminfo`), `None` if the file or the line is not there.
fn proc_field(path: &str, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines().find(|l| l.starts_with(key))?.split_whitespace().nth(1)?.parse().ok()
}

fn which(exe: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(exe).is_file()))
}

/// The bench's state: where results go, what has been measured.
struct Bench {
    dir: PathBuf,
    common: BenchCommon,
    results: serde_json::Map<String, Value>,
    failed_goals: Vec<String>,
    budget_broken: bool,
}

/// A real-time run made by the harness.
struct RtRun {
    dir: PathBuf,
    summary: Summary,
}

impl RtRun {
    fn histogram(&self, tag: &str) -> Result<LatencyHistogram> {
        let text = std::fs::read(self.dir.join("timing.hlog"))?;
        read_interval_log(&text)?
            .into_iter()
            .find(|(t, _)| t == tag)
            .map(|(_, h)| h)
            .with_context(|| format!("no {tag} histogram in {}/timing.hlog", self.dir.display()))
    }

    fn timing(&self) -> Result<cotransport_record::timing::Timing> {
        self.summary.timing.clone().context("a real-time summary has timing")
    }
}

impl Bench {
    /// A progress bar of `len` steps (hidden with `--quiet` or when stdout is not a terminal).
    fn bar(&self, len: u64, what: &str) -> ProgressBar {
        progress::bar(len, what, progress::wanted(self.common.quiet, false))
    }

    /// `cotransport run` with `args` into `runs/<name>`.
    fn rt_run(&self, name: &str, args: &[String]) -> Result<RtRun> {
        self.rt_run_allowing(name, args, &[0]).map(|(r, _)| r)
    }

    /// The same, accepting the exit codes in `ok` (a run whose plant is killed ends with 3).
    fn rt_run_allowing(&self, name: &str, args: &[String], ok: &[i32]) -> Result<(RtRun, i32)> {
        let dir = self.dir.join("runs").join(name);
        let out = Command::new(std::env::current_exe()?)
            .arg("run")
            .args(args)
            .args(["--out", &dir.display().to_string(), "--json"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .with_context(|| format!("starting the {name} run"))?;
        let code = out.status.code().unwrap_or(-1);
        if !ok.contains(&code) {
            bail!("the {name} run failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
        }
        let summary: Summary =
            serde_json::from_slice(&out.stdout).with_context(|| format!("the {name} run's summary"))?;
        Ok((RtRun { dir, summary }, code))
    }

    /// A real-time run whose launcher is SIGKILLed once its plant reaches `kill_at_tick`,
    /// followed by `cotransport clean` of its domain, as a user recovers one: the run
    /// directory's summary is the one `clean` rebuilt from the rescued series.
    fn rt_run_killed(&self, name: &str, args: &[String], kill_at_tick: u64) -> Result<RtRun> {
        let dir = self.dir.join("runs").join(name);
        // Short: iceoryx2's socket paths bound a domain id (`domain::MAX_ID_LEN`).
        let id = format!("k{:x}-{}", std::process::id() & 0xffff, name.trim_start_matches("soak-"));
        let domain = cotransport_runtime::Domain::named(&id)?;
        let mut child = Command::new(std::env::current_exe()?)
            .arg("run")
            .args(args)
            .args(["--out", &dir.display().to_string(), "--domain", &id, "--quiet"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting the {name} run"))?;
        let t = Instant::now();
        let mut status = None;
        loop {
            if let Some(st) = child.try_wait()? {
                let mut err = String::new();
                if let Some(mut e) = child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                bail!("the {name} run ended ({st}) before its launcher was to be killed: {}", err.trim());
            }
            if status.is_none() {
                status = cotransport_runtime::status::PlantStatus::open(&domain);
            }
            if status.as_ref().and_then(|s| s.tick()).is_some_and(|k| k >= kill_at_tick) {
                break;
            }
            if t.elapsed() > Duration::from_secs(120) {
                let _ = child.kill();
                let _ = child.wait();
                bail!("the {name} run never reached tick {kill_at_tick}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(status);
        child.kill().with_context(|| format!("killing the {name} run's launcher"))?;
        child.wait()?;
        let out = Command::new(std::env::current_exe()?)
            .args(["clean", &id])
            .stdin(Stdio::null())
            .output()
            .with_context(|| format!("cleaning domain {id}"))?;
        if !out.status.success() {
            bail!(
                "`cotransport clean {id}` failed after the {name} run's launcher was killed ({}): {}{}",
                out.status,
                String::from_utf8_lossy(&out.stdout).trim(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let summary = Summary::read_run_dir(&dir)?;
        if summary.interrupted.is_none() {
            bail!("the {name} run's summary after `clean` does not say that it was interrupted");
        }
        Ok(RtRun { dir, summary })
    }

    fn seconds(&self, quick: f64, full: f64) -> f64 {
        if self.common.quick {
            quick
        } else {
            full
        }
    }

    fn save(&mut self, suite: &str, value: Value) {
        self.results.insert(suite.to_string(), value);
    }

    fn goal(&mut self, what: &str, met: bool, detail: String) -> Value {
        let line = format!("{} {what}: {detail}", if met { "met    " } else { "NOT met" });
        println_unless_quiet!(self.common.quiet, "  goal {line}");
        if !met {
            self.failed_goals.push(format!("{what}: {detail}"));
        }
        json!({ "goal": what, "met": met, "detail": detail })
    }

    fn hlog(&self, suite: &str, seconds: f64, hs: &[(&str, &LatencyHistogram)]) -> Result<()> {
        let tagged: Vec<(String, &LatencyHistogram)> =
            hs.iter().map(|(n, h)| (n.replace([' ', '(', ')', ',', '.', '/', '='], "_"), *h)).collect();
        let refs: Vec<(&str, &LatencyHistogram)> = tagged.iter().map(|(n, h)| (n.as_str(), *h)).collect();
        let mut f = std::fs::File::create(self.dir.join(format!("{suite}.hlog")))?;
        write_interval_log(&mut f, seconds, &refs)?;
        Ok(())
    }

    fn percentile_plot(&self, file: &str, title: &str, hs: &[(&str, &LatencyHistogram)]) -> Result<PathBuf> {
        let path = self.dir.join(file);
        plots::percentile_plot(&path, title, hs)?;
        Ok(path)
    }

    fn peer(&self, args: &[String]) -> Result<Child> {
        Command::new(std::env::current_exe()?)
            .arg("bench-peer")
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting a bench peer")
    }

    fn peer_output(child: Child, what: &str) -> Result<String> {
        let out = child.wait_with_output()?;
        if !out.status.success() {
            bail!("the {what} failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
        }
        Ok(String::from_utf8(out.stdout)?)
    }

    // ----------------------------------------------------------------------------------------
}

/// A `bench-peer` process, killed (by pid) and reaped if dropped before its output was read.
struct PeerChild(Option<Child>);

impl PeerChild {
    fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, |c| c.id())
    }

    /// Waits for it and returns its standard output; an error if it failed.
    fn output(mut self, what: &str) -> Result<String> {
        let child = self.0.take().expect("a peer child is read once");
        Bench::peer_output(child, what)
    }
}

impl Drop for PeerChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn figures(s: &Summary) -> Value {
    json!({
        "max_tracking_error_m": s.max_tracking_error_m, "max_path_deviation_m": s.max_path_deviation_m,
        "max_contact_angle_deg": s.max_contact_angle_deg, "max_force_error_n": s.max_force_error_n,
        "final_tracking_error_m": s.final_tracking_error_m, "final_force_error_n": s.final_force_error_n,
        "final_squeeze_error_n": s.final_squeeze_error_n,
    })
}

/// Runs `cotransport bench`.
pub fn main(a: &BenchOptions) -> Result<ExitCode> {
    let dir = cotransport_record::output::run_dir(
        a.common.out.as_deref(),
        "bench",
        if a.common.quick { "quick" } else { "full" },
    )?;
    let machine = crate::machine::describe();
    let mut b = Bench {
        dir: dir.clone(),
        common: a.common.clone(),
        results: Default::default(),
        failed_goals: Vec::new(),
        budget_broken: false,
    };
    let started = Instant::now();
    println_unless_quiet!(
        a.common.quiet,
        "cotransport bench on {} ({} cores, kernel {}, {}), SCHED_FIFO {}{}",
        machine.cpu_model,
        machine.cores,
        machine.kernel_release,
        machine.preemption,
        if machine.sched_fifo { "granted" } else { "NOT granted" },
        if a.common.quick { ", quick" } else { "" }
    );
    let _stress = if a.common.stress {
        // Long enough for the whole bench (an endurance run's minutes, and its end, included).
        let endurance = match a.suite {
            Suite::Endurance { minutes, .. } if minutes.is_finite() => (minutes * 60.0) as u64 + 300,
            _ => 0,
        };
        let s = Stress::start(endurance.max(if a.common.quick { 600 } else { 3600 }))?;
        println_unless_quiet!(a.common.quiet, "load: {} (unpinned, normal priority)", s.what);
        Some(s)
    } else {
        None
    };
    match &a.suite {
        Suite::All => {
            b.jitter()?;
            b.roundtrip()?;
            b.skew()?;
            b.scale()?;
            b.budget(None)?;
        }
        Suite::Jitter => b.jitter()?,
        Suite::Roundtrip => b.roundtrip()?,
        Suite::Skew => b.skew()?,
        Suite::Scale => b.scale()?,
        Suite::Budget { run } => b.budget(run.as_deref())?,
        Suite::Faults => b.faults()?,
        Suite::Monitor { pairs } => {
            if *pairs == 0 {
                bail!(cotransport_scenario::UsageError("--pairs 0: at least one pair of runs".into()));
            }
            b.monitor(*pairs)?
        }
        Suite::Soak { minutes, seed } => {
            if !(minutes.is_finite() && *minutes > 0.0) {
                bail!(cotransport_scenario::UsageError(format!("--minutes {minutes}: must be a positive number")));
            }
            b.soak(*minutes, *seed)?
        }
        Suite::Endurance { minutes, robots, bag_split } => {
            if !(1..=cotransport_runtime::MAX_RT_ROBOTS).contains(robots) {
                bail!(cotransport_scenario::UsageError(format!(
                    "--robots {robots}: 1 to {} in a real-time domain",
                    cotransport_runtime::MAX_RT_ROBOTS
                )));
            }
            b.endurance(*minutes, *robots, *bag_split)?
        }
    }
    let report = json!({
        "machine": machine,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "quick": a.common.quick,
        "stress": _stress.as_ref().map(|s| s.what.clone()),
        "seconds": started.elapsed().as_secs_f64(),
        "suites": b.results,
        "goals_not_met": b.failed_goals,
        "budget_broken": b.budget_broken,
    });
    std::fs::write(dir.join("bench.json"), serde_json::to_string_pretty(&report)? + "\n")?;
    println_unless_quiet!(a.common.quiet, "\nresults in {} (bench.json, *.hlog, *.png, runs/)", dir.display());
    Ok(if b.budget_broken { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
