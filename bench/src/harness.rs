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
use clap::{Args, Subcommand};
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
macro_rules! say {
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

/// `cotransport bench`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// The suite.
    #[command(subcommand)]
    pub suite: Suite,
    #[command(flatten)]
    /// Options of every suite.
    pub common: BenchCommon,
}

/// Options shared by the suites.
#[derive(Args, Debug, Clone)]
pub struct BenchCommon {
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
    say!(quiet, "\n{title}");
    say!(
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
        say!(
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
        say!(self.common.quiet, "  goal {line}");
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

    fn jitter(&mut self) -> Result<()> {
        let secs = self.seconds(5.0, 30.0);
        let ticks = (secs * 1000.0) as u64;
        let core = default_core();
        let pb = self.bar(3, "jitter");
        pb.set_message("jitter: bare timer loop");
        let timer = self.peer(&[
            "timer".into(),
            "--core".into(),
            core.to_string(),
            "--priority".into(),
            "80".into(),
            "--ticks".into(),
            ticks.to_string(),
        ])?;
        let bare = crate::hist::decode(Self::peer_output(timer, "timer loop")?.trim())?;
        pb.inc(1);
        pb.set_message("jitter: cyclictest");
        let cyclic = crate::cyclictest::run(core, 80, 1000, ticks)?;
        pb.inc(1);
        pb.set_message("jitter: the plant's loop in a real run");
        let run = self.rt_run("jitter-plant", &["paper-trapezoid".into(), "--duration".into(), secs.to_string()])?;
        let plant = run.histogram("plant_wake")?;
        pb.finish_and_clear();
        let mut named: Vec<(&str, &LatencyHistogram)> = vec![("bare timer loop (baseline)", &bare)];
        if let Some(c) = &cyclic {
            named.push(("cyclictest", c));
        }
        named.push(("plant loop (real run, 3 robots)", &plant));
        let table = rows(&named);
        print_table(
            &format!("jitter: wake-up latency at 1 kHz, SCHED_FIFO 80, core {core}, {secs} s each"),
            &table,
            self.common.quiet,
        );
        let (bp, pp) = (bare.percentiles().p99, plant.percentiles().p99);
        let goal = self.goal(
            "plant p99 wake-up ≤ 1.1 × bare timer's",
            pp <= 1.1 * bp,
            format!("{pp:.1} µs vs {bp:.1} µs ({:.2}×)", pp / bp),
        );
        self.hlog("jitter", secs, &named)?;
        let plot = self.percentile_plot("jitter.png", "Wake-up latency (1 kHz, SCHED_FIFO 80)", &named)?;
        self.save(
            "jitter",
            json!({ "seconds": secs, "core": core, "rows": table, "cyclictest_installed": cyclic.is_some(), "goal": goal, "plot": plot, "run": run.dir }),
        );
        Ok(())
    }

    fn roundtrip(&mut self) -> Result<()> {
        let secs = self.seconds(5.0, 30.0);
        let exchanges = (secs * 1000.0) as u64;
        let plant_core = default_core();
        let controller_core = default_controller_cores(3)[0];
        let transports = Transport::ALL;
        let pb = self.bar(2 + transports.len() as u64, "roundtrip");
        let mut base = Vec::new();
        for t in transports {
            pb.set_message(format!("roundtrip: {t} ping-pong"));
            let endpoint = format!("bp{}", cotransport_runtime::Domain::unique().id().replace('-', ""));
            let endpoint = endpoint[..endpoint.len().min(12)].to_string();
            let pong = self.peer(&[
                "pong".into(),
                "--transport".into(),
                t.to_string(),
                "--endpoint".into(),
                endpoint.clone(),
                "--core".into(),
                controller_core.to_string(),
                "--priority".into(),
                "79".into(),
            ])?;
            let ping = self.peer(&[
                "ping".into(),
                "--transport".into(),
                t.to_string(),
                "--endpoint".into(),
                endpoint.clone(),
                "--core".into(),
                plant_core.to_string(),
                "--priority".into(),
                "80".into(),
                "--exchanges".into(),
                exchanges.to_string(),
            ])?;
            let r = PingResult::from_json(Self::peer_output(ping, &format!("{t} ping"))?.trim())?;
            Self::peer_output(pong, &format!("{t} pong"))?;
            base.push((t, r));
            pb.inc(1);
        }
        pb.set_message("roundtrip: the runtime (3 robots)");
        let run =
            self.rt_run("roundtrip-runtime", &["paper-trapezoid".into(), "--duration".into(), secs.to_string()])?;
        let runtime = run.histogram("round_trip")?;
        let first = run.histogram("round_trip_first")?;
        pb.inc(1);
        pb.set_message("roundtrip: the runtime over Zenoh (3 robots)");
        let zrun = self.rt_run(
            "roundtrip-runtime-zenoh",
            &["paper-trapezoid".into(), "--duration".into(), secs.to_string(), "--transport".into(), "zenoh".into()],
        )?;
        let zruntime = zrun.histogram("round_trip")?;
        let zfirst = zrun.histogram("round_trip_first")?;
        pb.finish_and_clear();
        let names: Vec<String> = base.iter().map(|(t, _)| format!("{t} ping-pong, publish → reply")).collect();
        let mut named: Vec<(&str, &LatencyHistogram)> = Vec::new();
        for ((_, r), n) in base.iter().zip(&names) {
            named.push((n.as_str(), &r.publish_to_reply));
        }
        named.push(("runtime, robot 1 (woken first)", &first));
        named.push(("runtime, all 3 robots", &runtime));
        named.push(("runtime over Zenoh, robot 1", &zfirst));
        named.push(("runtime over Zenoh, all 3 robots", &zruntime));
        let table = rows(&named);
        print_table(
            &format!("roundtrip: {} B request, {} B reply, plant side on core {plant_core} (FIFO 80), controller side on core {controller_core} (FIFO 79), {secs} s", std::mem::size_of::<cotransport_runtime::RobotSample>(), std::mem::size_of::<cotransport_runtime::RobotCommand>()),
            &table,
            self.common.quiet,
        );
        let full: Vec<(String, &LatencyHistogram)> =
            base.iter().map(|(t, r)| (format!("{t} ping-pong, full round trip"), &r.round_trip)).collect();
        let full_rows = rows(&full.iter().map(|(n, h)| (n.as_str(), *h)).collect::<Vec<_>>());
        print_table("roundtrip: the baselines' full round trip (reply received back)", &full_rows, self.common.quiet);
        let rt99 = runtime.percentiles().p99;
        let first99 = first.percentiles().p99;
        let iox99 = base[0].1.publish_to_reply.percentiles().p99;
        let uds99 = base[1].1.publish_to_reply.percentiles().p99;
        let udp99 = base[2].1.publish_to_reply.percentiles().p99;
        let g1 = self.goal(
            "runtime p99 (robot 1, one exchange like the ping-pong) ≤ 1.2 × bare iceoryx2 ping-pong's",
            first99 <= 1.2 * iox99,
            format!("{first99:.1} µs vs {iox99:.1} µs ({:.2}×)", first99 / iox99),
        );
        let g1_all = self.goal(
            "runtime p99 (all 3 robots, queued on one core) ≤ 1.2 × bare iceoryx2 ping-pong's",
            rt99 <= 1.2 * iox99,
            format!("{rt99:.1} µs vs {iox99:.1} µs ({:.2}×)", rt99 / iox99),
        );
        let g2 = self.goal(
            "runtime p99 (robot 1) below the socket baselines'",
            first99 < uds99 && first99 < udp99,
            format!("{first99:.1} µs vs Unix socket {uds99:.1} µs, UDP {udp99:.1} µs"),
        );
        say!(self.common.quiet,
            "  (the runtime's robots share the plant's core: each tick robot k also waits for the k − 1 woken before it)"
        );
        let z99 = zruntime.percentiles().p99;
        let zen99 = base[3].1.publish_to_reply.percentiles().p99;
        say!(
            self.common.quiet,
            "  over Zenoh (bridged in the plant, TCP on loopback): round trip p99 {z99:.1} µs, {:.1}× the runtime on iceoryx2, {:.2}× the bare Zenoh ping-pong; {} late commands against {} on iceoryx2",
            z99 / rt99.max(1e-9),
            z99 / zen99.max(1e-9),
            zrun.summary.late_commands,
            run.summary.late_commands
        );
        self.hlog("roundtrip", secs, &named)?;
        let plot = self.percentile_plot("roundtrip.png", "State publish → command send (1 kHz)", &named)?;
        let timeouts: Vec<Value> = base
            .iter()
            .map(|(t, r)| json!({ "transport": t.to_string(), "timeouts": r.timeouts, "exchanges": r.exchanges }))
            .collect();
        self.save(
            "roundtrip",
            json!({ "seconds": secs, "plant_core": plant_core, "controller_core": controller_core, "rows": table, "full_round_trip": full_rows, "baseline_timeouts": timeouts, "runtime_late_commands": run.summary.late_commands, "zenoh_runtime_late_commands": zrun.summary.late_commands, "goals": [g1, g1_all, g2], "plot": plot, "run": run.dir, "zenoh_run": zrun.dir }),
        );
        Ok(())
    }

    fn skew(&mut self) -> Result<()> {
        let quick = self.common.quick;
        let offsets: &[f64] = if quick { &[0.0, 0.4, 1.0] } else { &[0.0, 0.1, 0.4, 1.0] };
        let drifts: &[f64] = if quick { &[0.0, 1000.0] } else { &[0.0, 100.0, 1000.0] };
        let cases = [("paper-trapezoid", self.seconds(6.0, 10.0)), ("paper-circle", self.seconds(9.0, 17.0))];
        let combos: Vec<(f64, f64)> = offsets
            .iter()
            .flat_map(|&o| drifts.iter().map(move |&d| (o, d)))
            .filter(|&(o, d)| !quick || d == 0.0 || o == 0.0)
            .collect();
        let pb = self.bar((cases.len() * combos.len()) as u64, "skew");
        let mut table = Vec::new();
        for (scenario, secs) in cases {
            let mut sync: Option<(Summary, Summary)> = None;
            for &(offset, drift) in &combos {
                pb.set_message(format!("skew: {scenario} +{offset} s, {drift} ppm"));
                let skew = format!("robot=1,offset={offset},drift_ppm={drift}");
                let name = format!("skew-{scenario}-{offset}-{drift}");
                let run = self.rt_run(
                    &name,
                    &[scenario.into(), "--duration".into(), secs.to_string(), "--skew".into(), skew.clone()],
                )?;
                let mut s = Scenario::load(scenario)?;
                s.set_duration(secs)?;
                let (robot, clock) = cotransport_run::config::parse_skew(&skew)?;
                s.set_skew(robot.number(), clock)?;
                let mut rec = RunRecorder::new(&s, "sim", None)?;
                Simulator::new(&s).run(&mut rec);
                let sim = rec.finish()?;
                if offset == 0.0 && drift == 0.0 {
                    sync = Some((run.summary.clone(), sim.clone()));
                }
                let (rs, ss) = sync.clone().expect("the synchronized case runs first");
                table.push(json!({
                    "scenario": scenario, "offset_s": offset, "drift_ppm": drift,
                    "real_time": figures(&run.summary), "simulated": figures(&sim),
                    "real_time_vs_sync": ratios(&run.summary, &rs), "simulated_vs_sync": ratios(&sim, &ss),
                    "late_commands": run.summary.late_commands,
                }));
                pb.inc(1);
            }
        }
        pb.finish_and_clear();
        say!(
            self.common.quiet,
            "\nskew: robot 1's clock ahead by an offset and/or fast by a drift (real time | simulated)"
        );
        say!(
            self.common.quiet,
            "  {:16} {:>6} {:>6} {:>17} {:>17} {:>15} {:>17} {:>17} {:>6}",
            "scenario",
            "off s",
            "ppm",
            "max track mm",
            "max angle °",
            "max force N",
            "final track mm",
            "final force N",
            "late"
        );
        for r in &table {
            let (a, b) = (&r["real_time"], &r["simulated"]);
            let pair = |k: &str, scale: f64, prec: usize| {
                format!(
                    "{:.p$} | {:.p$}",
                    a[k].as_f64().unwrap_or(f64::NAN) * scale,
                    b[k].as_f64().unwrap_or(f64::NAN) * scale,
                    p = prec
                )
            };
            say!(
                self.common.quiet,
                "  {:16} {:>6} {:>6} {:>17} {:>17} {:>15} {:>17} {:>17} {:>6}",
                r["scenario"].as_str().unwrap_or(""),
                format!("{:.1}", r["offset_s"].as_f64().unwrap_or(0.0)),
                format!("{:.0}", r["drift_ppm"].as_f64().unwrap_or(0.0)),
                pair("max_tracking_error_m", 1e3, 2),
                pair("max_contact_angle_deg", 1.0, 2),
                pair("max_force_error_n", 1.0, 2),
                pair("final_tracking_error_m", 1e3, 2),
                pair("final_force_error_n", 1.0, 3),
                r["late_commands"]
            );
        }
        // The paper's effect, checked on the simulated figures (the real-time ones equal them
        // when no command was late).
        let find = |sc: &str, off: f64| {
            table.iter().find(|r| {
                r["scenario"] == sc && r["offset_s"].as_f64() == Some(off) && r["drift_ppm"].as_f64() == Some(0.0)
            })
        };
        let get = |r: Option<&Value>, k: &str| r.and_then(|r| r["simulated"][k].as_f64()).unwrap_or(f64::NAN);
        let (t0, t4) = (find("paper-trapezoid", 0.0), find("paper-trapezoid", 0.4));
        let (c0, c1) = (find("paper-circle", 0.0), find("paper-circle", 1.0));
        let larger = get(t4, "max_force_error_n") > 5.0 * get(t0, "max_force_error_n");
        let same_end = (get(t4, "final_tracking_error_m") - get(t0, "final_tracking_error_m")).abs() < 1e-3;
        let persistent = get(c1, "final_force_error_n") > 5.0 * get(c0, "final_force_error_n");
        let g = self.goal(
            "the paper's effect (larger force error when early, same trapezoid end, persistent circle error)",
            larger && same_end && persistent,
            format!(
                "trapezoid max force error {:.2} → {:.2} N, final tracking {:.2} → {:.2} mm; circle final force error {:.3} → {:.3} N",
                get(t0, "max_force_error_n"),
                get(t4, "max_force_error_n"),
                get(t0, "final_tracking_error_m") * 1e3,
                get(t4, "final_tracking_error_m") * 1e3,
                get(c0, "final_force_error_n"),
                get(c1, "final_force_error_n")
            ),
        );
        self.save("skew", json!({ "rows": table, "goal": g }));
        Ok(())
    }

    /// One floor run ([`crate::floor`]) of `n` bare controllers woken by
    /// `broadcast`, on the runtime's cores and priorities, in a `bench-peer floor` process
    /// (killed and reaped if the harness gives up on it; its region file removed if it left one).
    fn floor(&self, broadcast: Broadcast, n: usize, ticks: u64) -> Result<FloorResult> {
        let cores: Vec<String> = default_controller_cores(n).iter().map(|c| c.to_string()).collect();
        let child = PeerChild(Some(self.peer(&[
            "floor".into(),
            "--broadcast".into(),
            broadcast.to_string(),
            "--robots".into(),
            n.to_string(),
            "--ticks".into(),
            ticks.to_string(),
            "--plant-core".into(),
            default_core().to_string(),
            "--controller-cores".into(),
            cores.join(","),
        ])?));
        let pid = child.id();
        let out = child.output(&format!("floor ({broadcast}, {n} robots)"));
        for f in crate::floor::leftovers(pid) {
            let _ = std::fs::remove_file(f);
        }
        FloorResult::from_json(out?.trim()).with_context(|| format!("the floor's result ({broadcast}, {n} robots)"))
    }

    fn scale(&mut self) -> Result<()> {
        let secs = self.seconds(3.0, 10.0);
        let ticks = (secs * 1000.0) as u64;
        let ns: &[usize] = &[3, 8, 16, 32, 64, 128];
        let compared: &[(usize, Broadcast)] =
            &[(3, Broadcast::Eventfd), (3, Broadcast::Iceoryx2), (64, Broadcast::Eventfd), (64, Broadcast::Iceoryx2)];
        // The centralized baseline (one process wired to every robot) beside the decentralized
        // runtime, up to 64 robots: the paper's argument for decentralization in real time.
        let centralized_ns: &[usize] = &[3, 8, 16, 32, 64];
        let centralized_file = self.dir.join("centralized.toml");
        let trapezoid = cotransport_scenario::builtin::get("paper-trapezoid").context("the shipped trapezoid")?;
        let central_text = trapezoid.replacen("law = \"decentralized\"", "law = \"centralized\"", 1);
        anyhow::ensure!(central_text != trapezoid, "the shipped trapezoid no longer says law = \"decentralized\"");
        std::fs::write(&centralized_file, central_text)
            .with_context(|| format!("writing {}", centralized_file.display()))?;
        say!(self.common.quiet);
        let pb = self.bar((2 * ns.len() + compared.len() + centralized_ns.len()) as u64, "scale");
        let mut table = Vec::new();
        let mut schemes = Vec::new();
        let mut floors: Vec<(usize, Broadcast, FloorResult)> = Vec::new();
        for &n in ns {
            pb.set_message(format!("scale: the floor, {n} bare processes (futex)"));
            let floor = self.floor(Broadcast::Futex, n, ticks)?;
            pb.inc(1);
            pb.set_message(format!("scale: {n} robots"));
            let before = cpu_times();
            let run = self.rt_run(
                &format!("scale-{n}"),
                &["paper-trapezoid".into(), "--robots".into(), n.to_string(), "--duration".into(), secs.to_string()],
            );
            let load = cpu_load(&before, &cpu_times());
            let decentralized = run.as_ref().ok().map(|r| scheme_json("decentralized", r));
            let row = scale_row(n, run, &floor, load);
            if let Some(e) = row["error"].as_str() {
                self.failed_goals.push(format!("scale: the {n}-robot run: {e}"));
            }
            table.push(row);
            floors.push((n, Broadcast::Futex, floor));
            pb.inc(1);
            if centralized_ns.contains(&n) {
                pb.set_message(format!("scale: {n} robots, the centralized baseline"));
                let file = centralized_file.display().to_string();
                let central = self.rt_run(
                    &format!("scale-{n}-centralized"),
                    &[file, "--robots".into(), n.to_string(), "--duration".into(), secs.to_string()],
                );
                let central = match central {
                    Ok(r) => scheme_json("centralized", &r),
                    Err(e) => {
                        self.failed_goals.push(format!("scale: the {n}-robot centralized run: {e:#}"));
                        json!({ "scheme": "centralized", "error": format!("{e:#}") })
                    }
                };
                schemes.push(json!({ "robots": n, "decentralized": decentralized, "centralized": central }));
                pb.inc(1);
            }
        }
        for &(n, b) in compared {
            pb.set_message(format!("scale: the floor, {n} bare processes ({b})"));
            let r = self.floor(b, n, ticks)?;
            floors.push((n, b, r));
            pb.inc(1);
        }
        pb.finish_and_clear();
        let q = self.common.quiet;
        print_scale_runtime(secs, &table, q);
        print_scale_floor(secs, &table, q);
        print_broadcasts(&floors, q);
        print_schemes(secs, &schemes, q);
        let broadcasts: Vec<Value> = floors.iter().map(|(n, b, r)| floor_json(*n, *b, r)).collect();
        let goals = self.scale_goals(&table);
        let named: Vec<(String, &LatencyHistogram)> = floors
            .iter()
            .flat_map(|(n, b, r)| {
                [
                    (format!("floor {b} N={n} per reply"), &r.per_reply),
                    (format!("floor {b} N={n} last reply"), &r.last_reply),
                ]
            })
            .collect();
        self.hlog("scale", secs, &named.iter().map(|(n, h)| (n.as_str(), *h)).collect::<Vec<_>>())?;
        self.save(
            "scale",
            json!({ "seconds": secs, "rows": table, "broadcasts": broadcasts, "schemes": schemes, "goals": goals }),
        );
        Ok(())
    }

    /// The goals for the runtime against the floor measured in the same run.
    fn scale_goals(&mut self, table: &[Value]) -> Vec<Value> {
        let row = |n: usize| table.iter().find(|r| r["robots"] == n).cloned().unwrap_or(Value::Null);
        let (r64, r3) = (row(64), row(3));
        let f = |r: &Value, path: &[&str]| path.iter().fold(r, |v, k| &v[*k]).as_f64();
        let mut goals = Vec::new();
        let plant50 = f(&r64, &["plant_compute_us", "p50"]);
        let rtf = f(&r64, &["real_time_factor"]);
        say!(
            self.common.quiet,
            "\n  64 robots: plant tick (compute) p50 {}, real-time factor {}",
            plant50.map_or("—".into(), |x| format!("{x:.1} µs")),
            rtf.map_or("— (not in the summary)".into(), |x| format!("{x:.4}"))
        );
        let late64 = f(&r64, &["late_rate"]);
        goals.push(match (late64, rtf) {
            (Some(l), Some(x)) => self.goal(
                "64 robots: late rate ≤ 1e-4 at real-time factor 1.000",
                l <= 1e-4 && format!("{x:.3}") == "1.000",
                format!("late rate {l:.2e}, real-time factor {x:.4}"),
            ),
            _ => self.goal(
                "64 robots: late rate ≤ 1e-4 at real-time factor 1.000",
                false,
                format!("late rate {late64:?}, real-time factor {rtf:?} (missing)"),
            ),
        });
        for (n, limit, r) in [(64, 1.5, &r64), (3, 1.2, &r3)] {
            let (rt99, fl99) = (f(r, &["round_trip_us", "p99"]), f(r, &["floor", "per_reply_us", "p99"]));
            let what = format!("{n} robots: round trip p99 ≤ {limit} × the floor's per-reply p99");
            goals.push(match (rt99, fl99) {
                (Some(a), Some(b)) if b > 0.0 => {
                    self.goal(&what, a <= limit * b, format!("{a:.1} µs vs {b:.1} µs ({:.2}×)", a / b))
                }
                _ => self.goal(&what, false, format!("runtime {rt99:?} µs, floor {fl99:?} µs (missing)")),
            });
        }
        goals.push(match plant50 {
            Some(p) => self.goal("64 robots: plant tick p50 ≤ 100 µs", p <= 100.0, format!("{p:.1} µs")),
            None => self.goal("64 robots: plant tick p50 ≤ 100 µs", false, "no 64-robot run".into()),
        });
        goals
    }

    fn faults(&mut self) -> Result<()> {
        // (fault, with both overrun policies): the stalls show the timing contract against the
        // back-to-back catch-up it replaced.
        let specs: [(&str, bool); 12] = [
            ("kill:robot=2,at=2.0", false),
            ("stall:robot=1,at=2.0,for=0.3", false),
            ("delay:robot=1,at=2.0,for=0.5,by=0.0015", false),
            ("drop:robot=3,at=2.0,for=1.0,every=5", false),
            ("garbage:robot=3,at=2.0,for=0.005,value=nan", false),
            ("garbage:robot=3,at=2.0,for=0.1,value=huge", false),
            ("clock-jump:robot=1,at=2.0,by=0.3", false),
            ("kill-recorder:at=2.0", false),
            ("kill-plant:at=3.0", false),
            ("stall-plant:at=2.0,for=0.08", true),
            ("stall:robot=2,at=2.0,for=1.5", true),
            ("stall:robot=2,at=2.0,for=5", true),
        ];
        let runs: Vec<(&str, Option<&str>)> = specs
            .iter()
            .flat_map(|&(spec, both)| {
                let policies: &[Option<&str>] = if both { &[Some("delay"), Some("catch-up")] } else { &[None] };
                policies.iter().map(move |&p| (spec, p))
            })
            .collect();
        const SECONDS: &str = "10";
        let pb = self.bar(1 + runs.len() as u64, "faults: without a fault");
        let reference = self.rt_run("faults-none", &["paper-trapezoid".into(), "--duration".into(), SECONDS.into()])?;
        let end = reference.summary.final_load_pose;
        pb.inc(1);
        let mut rows = Vec::new();
        for (i, (spec, overrun)) in runs.iter().enumerate() {
            let label = overrun.map_or(spec.to_string(), |p| format!("{spec} --overrun {p}"));
            pb.set_message(format!("faults: {label}"));
            let mut args: Vec<String> =
                vec!["paper-trapezoid".into(), "--duration".into(), SECONDS.into(), "--fault".into(), spec.to_string()];
            if let Some(p) = overrun {
                args.extend(["--overrun".into(), p.to_string()]);
            }
            let (run, code) = self.rt_run_allowing(&format!("faults-{i}"), &args, &[0, 3])?;
            let sm = &run.summary;
            // The first outcome as it stands in summary.json (its keys are the table's columns).
            let f = sm.faults.as_ref().and_then(|f| f.first()).map_or(Value::Null, |f| json!(f));
            let missed = sm.recorder.as_ref().map_or(0, |r| r.missed);
            let tick = |k: &str| f[k].as_i64();
            let ms = |a: Option<i64>, b: Option<i64>| match (a, b) {
                (Some(a), Some(b)) => format!("{} ms", b - a),
                _ => "—".into(),
            };
            let lost = missed + f["ticks_lost"].as_u64().unwrap_or(0);
            let leftovers = cotransport_run::supervisor::stale_domains().len();
            let safe_ticks: u64 = sm
                .incidents
                .iter()
                .filter(|i| i.kind == cotransport_record::incidents::IncidentKind::SafeMode)
                .map(|i| i.last_tick - i.first_tick + 1)
                .sum();
            let stalls = run.timing().ok().and_then(|t| t.plant_stalls);
            rows.push(json!({
                "fault": spec, "overrun": overrun, "exit": code,
                "detection": ms(tick("injected_tick"), tick("detected_tick")),
                "safe_mode_after": ms(tick("injected_tick"), tick("safe_tick")),
                "recovery": ms(tick("injected_tick"), tick("recovered_tick")),
                "peak_tracking_error_mm": f["peak_tracking_error_m"].as_f64().unwrap_or(0.0) * 1e3,
                "peak_force_error_n": f["peak_force_error_n"].as_f64().unwrap_or(0.0),
                "final_tracking_error_mm": sm.final_tracking_error_m * 1e3,
                "end_off_fault_free_mm": (sm.final_load_pose[1] - end[1]).hypot(sm.final_load_pose[2] - end[2]) * 1e3,
                "late_commands": sm.late_commands, "safe_mode_ticks": safe_ticks,
                "max_contact_angle_deg": sm.max_contact_angle_deg, "max_force_error_n": sm.max_force_error_n,
                "plant_stalls": stalls.as_ref().map(|p| p.count), "plant_stall_longest_ms": stalls.as_ref().map(|p| p.longest_ms),
                "incidents": sm.incidents.len(),
                "restarts": f["restarts"], "ticks_lost": lost, "leftovers": leftovers, "outcome": f,
            }));
            pb.inc(1);
        }
        pb.finish_and_clear();
        let q = self.common.quiet;
        let label = |r: &Value| {
            let fault = r["fault"].as_str().unwrap_or("");
            r["overrun"].as_str().map_or(format!("`{fault}`"), |p| format!("`{fault}` `--overrun {p}`"))
        };
        say!(q,
            "\nfaults: one run each, paper-trapezoid {SECONDS} s (without a fault: max tracking error {:.1} mm, max force error {:.2} N, final error {:.2} mm)",
            reference.summary.max_tracking_error_m * 1e3,
            reference.summary.max_force_error_n,
            reference.summary.final_tracking_error_m * 1e3
        );
        say!(q, "| fault | detection | safe mode after | recovery | peak tracking error | peak force error | final tracking error | restarts | data lost | leftovers |");
        say!(q, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &rows {
            say!(
                q,
                "| {} | {} | {} | {} | {:.1} mm | {:.2} N | {:.2} mm | {} | {} ticks | {} |",
                label(r),
                r["detection"].as_str().unwrap_or(""),
                r["safe_mode_after"].as_str().unwrap_or(""),
                r["recovery"].as_str().unwrap_or(""),
                r["peak_tracking_error_mm"].as_f64().unwrap_or(0.0),
                r["peak_force_error_n"].as_f64().unwrap_or(0.0),
                r["final_tracking_error_mm"].as_f64().unwrap_or(0.0),
                r["restarts"],
                r["ticks_lost"],
                r["leftovers"]
            );
        }
        say!(
            q,
            "\nstalls, the timing contract (`--overrun delay`, the default) against back-to-back catch-up (without a fault: max contact angle {:.2}°)",
            reference.summary.max_contact_angle_deg
        );
        say!(q, "| fault | late commands | safe-mode ticks | max contact angle | max force error | end off the fault-free end | plant stalls (longest) |");
        say!(q, "|---|---:|---:|---:|---:|---:|---:|");
        for r in rows.iter().filter(|r| !r["overrun"].is_null()) {
            say!(
                q,
                "| {} | {} | {} | {:.2}° | {:.2} N | {:.3} mm | {} ({:.1} ms) |",
                label(r),
                r["late_commands"],
                r["safe_mode_ticks"],
                r["max_contact_angle_deg"].as_f64().unwrap_or(0.0),
                r["max_force_error_n"].as_f64().unwrap_or(0.0),
                r["end_off_fault_free_mm"].as_f64().unwrap_or(0.0),
                r["plant_stalls"],
                r["plant_stall_longest_ms"].as_f64().unwrap_or(0.0)
            );
        }
        self.save("faults", json!({ "seconds": SECONDS, "rows": rows, "reference": figures(&reference.summary) }));
        Ok(())
    }

    /// A run with `cotransport monitor` attached `attach_after` into it (in batch mode, the
    /// way a script would): the run and how many ticks the monitor saw.
    fn monitored_run(&self, name: &str, args: &[String], attach_after: Duration) -> Result<(RtRun, u64)> {
        let dir = self.dir.join("runs").join(name);
        let domain = cotransport_runtime::Domain::unique();
        let exe = std::env::current_exe()?;
        let run = Command::new(&exe)
            .arg("run")
            .args(args)
            .args(["--domain", domain.id(), "--out", &dir.display().to_string(), "--json"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting the {name} run"))?;
        std::thread::sleep(attach_after);
        let monitor = Command::new(&exe)
            .args(["monitor", domain.id(), "--batch", "--last-only", "--interval-ms", "100", "--wait", "20"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting the monitor")?;
        let out = run.wait_with_output()?;
        let mon = monitor.wait_with_output()?;
        if !out.status.success() {
            bail!("the {name} run failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
        }
        if !mon.status.success() {
            bail!("the monitor of {name} failed ({}): {}", mon.status, String::from_utf8_lossy(&mon.stderr).trim());
        }
        let screen = String::from_utf8_lossy(&mon.stdout);
        let seen = screen
            .split("ticks seen ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .with_context(|| format!("the monitor's last frame has no tick count:\n{screen}"))?;
        let summary: Summary =
            serde_json::from_slice(&out.stdout).with_context(|| format!("the {name} run's summary"))?;
        Ok((RtRun { dir, summary }, seen))
    }

    fn monitor(&mut self, pairs: usize) -> Result<()> {
        let seconds = self.seconds(5.0, 10.0);
        let args = vec!["paper-trapezoid".to_string(), "--duration".into(), seconds.to_string()];
        let attach = Duration::from_secs_f64(seconds * 0.3);
        let pb = self.bar(2 * pairs as u64, "monitor");
        #[derive(Default)]
        struct Arm {
            runs: u64,
            late: u64,
            missed: u64,
            plant_alloc: f64,
            controller_alloc: f64,
            seen: u64,
            round_trip: LatencyHistogram,
            plant_wake: LatencyHistogram,
        }
        let mut arms = [Arm::default(), Arm::default()];
        for i in 0..pairs {
            // Alternate the order, so a drift of the machine's load does not favour one arm.
            let order = if i % 2 == 0 { [false, true] } else { [true, false] };
            for with in order {
                pb.set_message(format!("monitor: pair {}/{pairs}, {}", i + 1, if with { "with" } else { "without" }));
                let name = format!("monitor-{i}-{}", if with { "with" } else { "without" });
                let (run, seen) =
                    if with { self.monitored_run(&name, &args, attach)? } else { (self.rt_run(&name, &args)?, 0) };
                let t = run.timing()?;
                let a = &mut arms[with as usize];
                a.runs += 1;
                a.seen += seen;
                a.late += run.summary.late_commands;
                a.missed += run.summary.recorder.as_ref().map_or(0, |r| r.missed);
                a.plant_alloc = a.plant_alloc.max(t.allocations_per_tick.plant);
                a.controller_alloc = a.controller_alloc.max(t.allocations_per_tick.controller_max);
                a.round_trip.merge(&run.histogram("round_trip")?);
                a.plant_wake.merge(&run.histogram("plant_wake")?);
                pb.inc(1);
            }
        }
        pb.finish_and_clear();
        let ticks_per_run = (seconds * 1000.0).round() as u64;
        say!(
            self.common.quiet,
            "\nmonitor: {pairs} pairs of paper-trapezoid {seconds} s runs; the monitor attaches {:.1} s in",
            attach.as_secs_f64()
        );
        say!(self.common.quiet, "| | runs | late commands | recorder missed | round trip p50 / p99 / p99.9 [µs] | plant wake-up p99 / p99.9 [µs] | allocations per tick (plant, controllers) | ticks the monitor saw |");
        say!(self.common.quiet, "|---|---:|---:|---:|---:|---:|---:|---:|");
        let mut rows = Vec::new();
        for (label, a) in [("without a monitor", &arms[0]), ("with a monitor", &arms[1])] {
            let (rt, w) = (a.round_trip.percentiles(), a.plant_wake.percentiles());
            say!(
                self.common.quiet,
                "| {label} | {} | {} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} | {}, {} | {} |",
                a.runs,
                a.late,
                a.missed,
                rt.p50,
                rt.p99,
                rt.p999,
                w.p99,
                w.p999,
                a.plant_alloc,
                a.controller_alloc,
                if label.starts_with("with ") {
                    format!("{} of {}", a.seen, a.runs * ticks_per_run)
                } else {
                    "—".into()
                }
            );
            rows.push(json!({ "arm": label, "runs": a.runs, "late_commands": a.late, "recorder_missed": a.missed,
                "round_trip_us": rt, "plant_wake_us": w, "allocations_per_tick_plant": a.plant_alloc,
                "allocations_per_tick_controller_max": a.controller_alloc, "ticks_seen_by_monitor": a.seen }));
        }
        let ratio = |f: fn(&Percentiles) -> f64, h: fn(&Arm) -> &LatencyHistogram| {
            let (a, b) = (f(&h(&arms[1]).percentiles()), f(&h(&arms[0]).percentiles()));
            if b > 0.0 {
                a / b
            } else {
                f64::NAN
            }
        };
        let rt_ratio = ratio(|p| p.p99, |a| &a.round_trip);
        let wake_ratio = ratio(|p| p.p99, |a| &a.plant_wake);
        say!(self.common.quiet, "  with / without: round trip p99 {rt_ratio:.2}×, plant wake-up p99 {wake_ratio:.2}×");
        let goal = self.goal(
            "a monitor makes the real-time processes allocate nothing",
            arms[1].plant_alloc == 0.0 && arms[1].controller_alloc == 0.0,
            format!("{} (plant), {} (controllers) allocations per tick", arms[1].plant_alloc, arms[1].controller_alloc),
        );
        self.save(
            "monitor",
            json!({ "seconds": seconds, "attach_after_s": attach.as_secs_f64(), "rows": rows,
                "ratio_round_trip_p99": rt_ratio, "ratio_plant_wake_p99": wake_ratio, "goal": goal }),
        );
        Ok(())
    }

    fn soak(&mut self, minutes: f64, seed: u64) -> Result<()> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let cases =
            ["paper-trapezoid", "paper-circle", "paper-trapezoid-async-0.4", "paper-circle-async-1.0", "dual-arm"];
        let budget = Duration::from_secs_f64(minutes * 60.0);
        let started = Instant::now();
        let (rss0, avail0) = memory();
        let pb = progress::bar_in(budget.as_secs(), "soak", " s", progress::wanted(self.common.quiet, false));
        let mut totals = json!({"runs": 0, "ticks": 0, "ticks_recorded": 0, "incomplete_runs": 0, "faults": 0, "detected": 0, "recovered": 0, "restarts": 0,
            "late_commands": 0, "missed_ticks": 0, "runs_with_leftovers": 0, "failed_runs": 0, "plant_killed": 0,
            "launcher_kills": 0, "ticks_after_kill": 0});
        let mut runs = Vec::new();
        let add = |t: &mut Value, k: &str, v: u64| t[k] = json!(t[k].as_u64().unwrap_or(0) + v);
        let mut i = 0;
        while started.elapsed() < budget {
            i += 1;
            let scenario = cases[rng.random_range(0..cases.len())];
            let s = Scenario::load(scenario)?;
            let seconds = s.duration_s.min(self.seconds(4.0, 10.0));
            // One run in six carries 64 robots (a generated ring) instead of the scenario's.
            let robots = if rng.random_range(0..6) == 0 { 64 } else { s.robots.len() };
            let faults: Vec<String> =
                (0..rng.random_range(0..=2)).map(|_| random_fault(&mut rng, seconds, robots)).collect();
            // The recorder's buffer covers its longest pause, so that nothing recorded is lost.
            let longest_pause = faults
                .iter()
                .filter(|f| f.starts_with("stall-recorder:"))
                .filter_map(|f| f.split("for=").nth(1).and_then(|v| v.parse::<f64>().ok()))
                .fold(0.0, f64::max);
            let record_buffer = (longest_pause + 1.0).max(cotransport_runtime::ipc::RECORD_BUFFER_S);
            pb.set_message(format!(
                "run {i}: {scenario}, {}",
                if faults.is_empty() { "no fault".into() } else { faults.join(" ") }
            ));
            pb.set_position(started.elapsed().as_secs().min(budget.as_secs()));
            let mut args = vec![
                scenario.to_string(),
                "--duration".into(),
                seconds.to_string(),
                "--record-buffer".into(),
                format!("{record_buffer:.1}"),
            ];
            if robots != s.robots.len() {
                args.extend(["--robots".into(), robots.to_string()]);
            }
            for f in &faults {
                args.extend(["--fault".into(), f.clone()]);
            }
            let name = format!("soak-{i:04}");
            add(&mut totals, "runs", 1);
            add(&mut totals, "faults", faults.len() as u64);
            // One run in eight has its launcher SIGKILLed, then its domain cleaned: every tick
            // run up to the kill must be in the rescued run directory.
            let planned = (seconds / s.period_s).round() as u64;
            let kill_at = (rng.random_range(0..8) == 0).then(|| (rng.random_range(0.2..0.8) * planned as f64) as u64);
            let result = match kill_at {
                Some(k) => {
                    add(&mut totals, "launcher_kills", 1);
                    self.rt_run_killed(&name, &args, k).map(|run| (run, 137))
                }
                None => {
                    self.rt_run_allowing(&name, &args, &[0, 3, cotransport_run::supervisor::EXIT_INCOMPLETE as i32])
                }
            };
            match result {
                Ok((run, code)) => {
                    if kill_at.is_some() {
                        add(&mut totals, "ticks_after_kill", planned.saturating_sub(run.summary.ticks));
                    }
                    add(&mut totals, "ticks", run.summary.ticks);
                    let recorded = run.summary.recorder.as_ref().map(|r| r.ticks_recorded);
                    add(&mut totals, "ticks_recorded", recorded.unwrap_or(0));
                    add(&mut totals, "incomplete_runs", u64::from(!run.summary.complete));
                    add(&mut totals, "late_commands", run.summary.late_commands);
                    add(&mut totals, "plant_killed", u64::from(code == 3));
                    add(&mut totals, "missed_ticks", run.summary.recorder.as_ref().map_or(0, |r| r.missed));
                    for f in run.summary.faults.iter().flatten() {
                        add(&mut totals, "detected", u64::from(f.detected_tick.is_some()));
                        add(&mut totals, "recovered", u64::from(f.recovered_tick.is_some()));
                        add(&mut totals, "restarts", u64::from(f.restarts));
                    }
                    runs.push(
                        json!({"run": name, "scenario": scenario, "robots": robots, "faults": faults, "exit": code,
                        "launcher_killed_at": kill_at,
                        "ticks": run.summary.ticks, "ticks_recorded": recorded, "complete": run.summary.complete,
                        "late": run.summary.late_commands, "outcomes": run.summary.faults}),
                    );
                    // Keep the disk bounded: a soak's runs are summarized, their series dropped.
                    for f in ["robots.csv", "load.csv"] {
                        let _ = std::fs::remove_file(run.dir.join(f));
                    }
                }
                Err(e) => {
                    add(&mut totals, "failed_runs", 1);
                    runs.push(json!({"run": name, "scenario": scenario, "faults": faults, "error": format!("{e:#}")}));
                }
            }
            let stale = cotransport_run::supervisor::stale_domains();
            add(&mut totals, "runs_with_leftovers", u64::from(!stale.is_empty()));
        }
        pb.finish_and_clear();
        let (rss1, avail1) = memory();
        totals["resident_kb_start"] = json!(rss0);
        totals["resident_kb_end"] = json!(rss1);
        totals["available_kb_start"] = json!(avail0);
        totals["available_kb_end"] = json!(avail1);
        totals["minutes"] = json!(started.elapsed().as_secs_f64() / 60.0);
        say!(
            self.common.quiet,
            "\nsoak: {:.1} minutes, seed {seed}{}",
            started.elapsed().as_secs_f64() / 60.0,
            if self.common.stress { ", under load" } else { "" }
        );
        for k in [
            "runs",
            "ticks",
            "ticks_recorded",
            "incomplete_runs",
            "faults",
            "detected",
            "recovered",
            "restarts",
            "late_commands",
            "missed_ticks",
            "plant_killed",
            "launcher_kills",
            "ticks_after_kill",
            "failed_runs",
            "runs_with_leftovers",
        ] {
            say!(self.common.quiet, "  {k:22} {}", totals[k]);
        }
        say!(self.common.quiet, "  {:22} {} kB → {} kB (this process)", "resident memory", rss0, rss1);
        say!(self.common.quiet, "  {:22} {} MB → {} MB (machine)", "available memory", avail0 / 1024, avail1 / 1024);
        self.save("soak", json!({ "seed": seed, "totals": totals, "runs": runs }));
        Ok(())
    }

    fn budget(&mut self, existing: Option<&Path>) -> Result<()> {
        let (dir, period_us) = match existing {
            Some(d) => {
                let s: Summary = serde_json::from_str(
                    &std::fs::read_to_string(d.join("summary.json"))
                        .with_context(|| format!("{}/summary.json", d.display()))?,
                )?;
                (d.to_path_buf(), s.period_s * 1e6)
            }
            None => {
                let pb = self.bar(1, "budget: a real-time run");
                let run = self.rt_run(
                    "budget",
                    &["paper-trapezoid".into(), "--duration".into(), self.seconds(5.0, 30.0).to_string()],
                )?;
                pb.finish_and_clear();
                (run.dir, run.summary.period_s * 1e6)
            }
        };
        let mut ticks = cotransport_record::timing::read_tick_timing(&dir)?;
        ticks.pop(); // the last tick's answer is never applied and is not timed
        let rule = BudgetRule {
            budget_us: self.common.budget_us.unwrap_or(period_us),
            quantile: 0.999,
            fail_on_late: self.common.fail_on_late,
        };
        let v = budget::check(&ticks, rule);
        print_budget(&v, &dir, self.common.quiet);
        let plot = plots::budget_plot(&self.dir.join("budget.png"), &v)?;
        if !v.pass {
            self.budget_broken = true;
        }
        self.save("budget", json!({ "verdict": v, "run": dir, "plot": plot }));
        Ok(())
    }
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

/// A floor run's figures as JSON (histograms as percentiles, µs).
fn floor_json(n: usize, b: Broadcast, r: &FloorResult) -> Value {
    json!({
        "robots": n, "broadcast": b.to_string(), "ticks": r.ticks,
        "per_reply_us": r.per_reply.percentiles(), "last_reply_us": r.last_reply.percentiles(),
        "plant_wake_us": r.plant_wake.percentiles(), "broadcast_cost_us": r.broadcast_cost.percentiles(),
        "late": r.late, "missing": r.missing, "missing_after_stall": r.missing_after_stall,
        "replies": r.replies_expected, "late_rate": r.late_rate(), "missing_rate": r.missing_rate(),
        "incomplete_ticks": r.incomplete_ticks, "overruns": r.overruns, "slips": r.slips,
        "core_stalls": r.core_stalls, "longest_core_stall_us": r.longest_core_stall_ns as f64 / 1e3,
        "misrouted": r.misrouted,
        "wake_errors": r.wake_errors, "allocations_in_loop": r.allocations_in_loop,
        "plant_rt_granted": r.granted.fifo && r.granted.pinned && r.granted.locked,
        "controllers_rt_complete": r.controllers_rt_complete, "region_bytes": r.region_bytes,
    })
}

/// One row of `bench scale`: the runtime's run at `n` robots (or why it failed), the floor at
/// the same `n`, and the ratios between them.
fn scale_row(n: usize, run: Result<RtRun>, floor: &FloorResult, load: Vec<f64>) -> Value {
    let mut row = json!({ "robots": n, "floor": floor_json(n, Broadcast::Futex, floor),
        "controller_cores": default_controller_cores(n), "cpu_load_per_core": load });
    let timing = run.and_then(|run| Ok((run.timing()?, run)));
    let (t, run) = match timing {
        Ok(x) => x,
        Err(e) => {
            row["error"] = json!(format!("{e:#}"));
            return row;
        }
    };
    let commands = t.round_trip_us.count + run.summary.late_commands;
    let (fp, rp) = (floor.per_reply.percentiles(), &t.round_trip_us);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    row["round_trip_us"] = json!(t.round_trip_us);
    row["plant_compute_us"] = json!(t.plant_compute_us);
    row["plant_wake_latency_us"] = json!(t.plant_wake_latency_us);
    row["late_commands"] = json!(run.summary.late_commands);
    row["commands"] = json!(commands);
    row["late_rate"] = json!(run.summary.late_commands as f64 / commands.max(1) as f64);
    row["overruns"] = json!(t.overruns);
    row["allocations_per_tick"] = json!(t.allocations_per_tick);
    row["real_time_factor"] = json!(t.real_time_factor);
    row["ratio_to_floor"] = json!({ "p50": ratio(rp.p50, fp.p50), "p99": ratio(rp.p99, fp.p99) });
    row["run"] = json!(run.dir);
    row
}

fn print_scale_runtime(secs: f64, table: &[Value], quiet: bool) {
    say!(quiet, "scale: the runtime, {secs} s per run, default placement");
    say!(
        quiet,
        "  {:>6} {:>10} {:>10} {:>10} {:>10} {:>14} {:>10} {:>14} {:>16}",
        "robots",
        "rt p50 µs",
        "rt p99",
        "rt p99.9",
        "rt max",
        "late / total",
        "overruns",
        "plant p99 µs",
        "CPU per core %"
    );
    for r in table {
        let load: Vec<String> = r["cpu_load_per_core"]
            .as_array()
            .map(|a| a.iter().map(|v| format!("{:.0}", v.as_f64().unwrap_or(0.0) * 100.0)).collect())
            .unwrap_or_default();
        if let Some(e) = r["error"].as_str() {
            say!(quiet, "  {:>6} run failed: {e}", r["robots"].as_u64().unwrap_or(0));
            continue;
        }
        let p = &r["round_trip_us"];
        let g = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        say!(
            quiet,
            "  {:>6} {:10.1} {:10.1} {:10.1} {:10.1} {:>14} {:>10} {:14.1} {:>16}",
            r["robots"].as_u64().unwrap_or(0),
            g(&p["p50"]),
            g(&p["p99"]),
            g(&p["p999"]),
            g(&p["max"]),
            format!("{} / {}", r["late_commands"], r["commands"]),
            r["overruns"].as_u64().unwrap_or(0),
            g(&r["plant_compute_us"]["p99"]),
            load.join(" ")
        );
    }
}

/// One scheme's run in `bench scale`'s comparison: round trip, late rate, figures of merit.
fn scheme_json(scheme: &str, run: &RtRun) -> Value {
    let s = &run.summary;
    let rt = run.timing().ok().map(|t| t.round_trip_us);
    let commands = rt.as_ref().map_or(0, |r| r.count) + s.late_commands;
    json!({ "scheme": scheme, "round_trip_us": rt, "late_commands": s.late_commands,
        "late_rate": s.late_commands as f64 / commands.max(1) as f64,
        "max_force_error_n": s.max_force_error_n, "max_tracking_error_m": s.max_tracking_error_m,
        "max_contact_angle_deg": s.max_contact_angle_deg, "run": run.dir })
}

fn print_schemes(secs: f64, schemes: &[Value], quiet: bool) {
    say!(quiet, "\nscale: decentralized (one process per robot) against centralized (one process, every robot), {secs} s per run");
    say!(
        quiet,
        "  {:>6} {:>14} {:>12} {:>12} {:>14} {:>12} {:>12}",
        "robots",
        "decentral p99",
        "late rate",
        "force err N",
        "central p99",
        "late rate",
        "force err N"
    );
    let cell = |v: &Value| -> [String; 3] {
        if v.is_null() || v.get("error").is_some() {
            return ["failed".into(), "—".into(), "—".into()];
        }
        [
            v["round_trip_us"]["p99"].as_f64().map_or("—".into(), |x| format!("{x:.1} µs")),
            v["late_rate"].as_f64().map_or("—".into(), |x| format!("{x:.1e}")),
            v["max_force_error_n"].as_f64().map_or("—".into(), |x| format!("{x:.3}")),
        ]
    };
    for s in schemes {
        let ([d1, d2, d3], [c1, c2, c3]) = (cell(&s["decentralized"]), cell(&s["centralized"]));
        let n = s["robots"].as_u64().unwrap_or(0);
        say!(quiet, "  {n:>6} {d1:>14} {d2:>12} {d3:>12} {c1:>14} {c2:>12} {c3:>12}");
    }
}

fn print_scale_floor(secs: f64, table: &[Value], quiet: bool) {
    say!(
        quiet,
        "\nscale: the machine's floor (bare plant FIFO 80 + N bare controllers FIFO 79, same cores, one futex broadcast a tick, {secs} s) and the runtime as ratios to it"
    );
    say!(
        quiet,
        "  {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11} {:>11} {:>9} {:>9} {:>7} {:>7} {:>11}",
        "robots",
        "floor p50",
        "p99",
        "p99.9",
        "last p50",
        "last p99",
        "floor late",
        "floor miss",
        "rt p50",
        "rt p99",
        "×p50",
        "×p99",
        "rt late"
    );
    let g = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    for r in table {
        let (f, l) = (&r["floor"]["per_reply_us"], &r["floor"]["last_reply_us"]);
        let failed = r["error"].is_string();
        let rt = |k: &str, w: usize| {
            if failed {
                format!("{:>w$}", "—")
            } else {
                format!("{:w$.1}", g(&r["round_trip_us"][k]))
            }
        };
        let x =
            |k: &str| if failed { format!("{:>7}", "—") } else { format!("{:6.2}×", g(&r["ratio_to_floor"][k])) };
        say!(
            quiet,
            "  {:>6} {:9.1} {:9.1} {:9.1} {:9.1} {:9.1} {:>11} {:>11} {} {} {} {} {:>11}",
            r["robots"].as_u64().unwrap_or(0),
            g(&f["p50"]),
            g(&f["p99"]),
            g(&f["p999"]),
            g(&l["p50"]),
            g(&l["p99"]),
            format!("{:.1e}", g(&r["floor"]["late_rate"])),
            format!("{:.1e}", g(&r["floor"]["missing_rate"])),
            rt("p50", 9),
            rt("p99", 9),
            x("p50"),
            x("p99"),
            if failed { "—".to_string() } else { format!("{:.1e}", g(&r["late_rate"])) }
        );
    }
    say!(quiet, "  [µs] floor: per reply = reply stamp − broadcast stamp; last = slowest reply of each tick");
    say!(quiet, "  floor late = replies missing at the next tick though their core was not seen stalled (the runtime's rule) / replies; miss = all missing / replies");
    say!(quiet, "  rt: state publish → command send (all robots); ×: rt ÷ floor per reply at the same N; rt late = late commands / commands");
}

fn print_broadcasts(floors: &[(usize, Broadcast, FloorResult)], quiet: bool) {
    say!(quiet, "\nscale: broadcasts compared in the same harness (bare processes, same cores and priorities)");
    say!(
        quiet,
        "  {:>6} {:9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>20}",
        "robots",
        "broadcast",
        "reply p50",
        "p99",
        "p99.9",
        "last p50",
        "last p99",
        "wake p50",
        "wake p99",
        "late (miss) / replies"
    );
    let mut ns: Vec<usize> = floors.iter().filter(|(_, b, _)| *b != Broadcast::Futex).map(|(n, _, _)| *n).collect();
    ns.dedup();
    for n in ns {
        for (_, b, r) in floors.iter().filter(|(m, _, _)| *m == n) {
            let (p, l, w) = (r.per_reply.percentiles(), r.last_reply.percentiles(), r.broadcast_cost.percentiles());
            say!(
                quiet,
                "  {:>6} {:9} {:9.1} {:9.1} {:9.1} {:9.1} {:9.1} {:10.1} {:10.1} {:>20}",
                n,
                b.to_string(),
                p.p50,
                p.p99,
                p.p999,
                l.p50,
                l.p99,
                w.p50,
                w.p99,
                format!("{} ({}) / {}", r.late, r.missing, r.replies_expected)
            );
        }
        let lowest = |q: fn(&Percentiles) -> f64| {
            floors
                .iter()
                .filter(|(m, _, _)| *m == n)
                .min_by(|a, b| q(&a.2.last_reply.percentiles()).total_cmp(&q(&b.2.last_reply.percentiles())))
                .map_or("—".to_string(), |(_, b, _)| b.to_string())
        };
        say!(
            quiet,
            "  {:>6} lowest last reply in this run: p50 {}, p99 {} (one run each: differences of a few µs are noise)",
            n,
            lowest(|p| p.p50),
            lowest(|p| p.p99)
        );
    }
    say!(quiet, "  [µs] wake = what the broadcast costs the plant per tick (stamp → the wake call(s) returned)");
}

/// Resident memory of this process [kB] and the machine's available memory [kB].
fn memory() -> (u64, u64) {
    let field = |text: &str, key: &str| {
        text.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    (field(&status, "VmRSS:"), field(&meminfo, "MemAvailable:"))
}

/// One random fault for a run of `seconds` with `robots` robots.
fn random_fault(rng: &mut impl rand::RngExt, seconds: f64, robots: usize) -> String {
    let robot = rng.random_range(1..=robots);
    let at = rng.random_range(0.2..0.7) * seconds;
    match rng.random_range(0..100) {
        0..=17 => format!("kill:robot={robot},at={at:.3}"),
        18..=31 => format!("stall:robot={robot},at={at:.3},for={:.3}", rng.random_range(0.05..0.5)),
        32..=45 => format!(
            "delay:robot={robot},at={at:.3},for={:.3},by={:.4}",
            rng.random_range(0.1..1.0),
            rng.random_range(0.0012..0.003)
        ),
        46..=57 => {
            format!(
                "drop:robot={robot},at={at:.3},for={:.3},every={}",
                rng.random_range(0.2..2.0),
                rng.random_range(2..10)
            )
        }
        58..=70 => {
            let v = ["nan", "inf", "-inf", "huge"][rng.random_range(0..4)];
            format!("garbage:robot={robot},at={at:.3},for={:.3},value={v}", rng.random_range(0.001..0.05))
        }
        71..=79 => format!("clock-jump:robot={robot},at={at:.3},by={:.3}", rng.random_range(-0.5..0.5)),
        80..=84 => format!("kill-recorder:at={at:.3}"),
        85..=88 => format!("stall-plant:at={at:.3},for={:.3}", rng.random_range(0.01..0.2)),
        89..=97 => format!("stall-recorder:at={at:.3},for={:.3}", rng.random_range(0.1..3.0)),
        _ => format!("kill-plant:at={at:.3}"),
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

fn ratios(s: &Summary, sync: &Summary) -> Value {
    let r = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    json!({
        "max_tracking_error": r(s.max_tracking_error_m, sync.max_tracking_error_m),
        "max_contact_angle": r(s.max_contact_angle_deg, sync.max_contact_angle_deg),
        "max_force_error": r(s.max_force_error_n, sync.max_force_error_n),
    })
}

fn print_budget(v: &BudgetVerdict, dir: &Path, quiet: bool) {
    say!(quiet, "\nbudget: deadline → last command sent, per tick ({} ticks of {})", v.ticks, dir.display());
    say!(quiet, "  {:34} {:>9} {:>9} {:>9} {:>9} {:>9}", "[µs]", "p50", "p99", "p99.9", "max", "count");
    for (n, p) in [
        ("plant wake-up", &v.wake_us),
        ("plant work before publishing", &v.before_publish_us),
        ("slowest round trip", &v.round_trip_max_us),
        ("critical path (sum per tick)", &v.critical_us),
        ("plant compute (whole tick)", &v.plant_compute_us),
    ] {
        say!(quiet, "  {:34} {:9.1} {:9.1} {:9.1} {:9.1} {:9}", n, p.p50, p.p99, p.p999, p.max, p.count);
    }
    say!(
        quiet,
        "  budget {:.0} µs at p{}{}: {} ({} ticks over, {} late commands){}",
        v.rule.budget_us,
        v.rule.quantile * 100.0,
        if v.rule.fail_on_late { ", no late command" } else { "" },
        if v.pass { "PASS" } else { "FAIL" },
        v.ticks_over_budget,
        v.late,
        if v.pass { String::new() } else { format!(" — {}", v.reason) }
    );
}

/// Per-core `(busy, total)` jiffies from /proc/stat.
fn cpu_times() -> Vec<(u64, u64)> {
    std::fs::read_to_string("/proc/stat")
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .map(|l| {
            let v: Vec<u64> = l.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
            let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
            let total: u64 = v.iter().sum();
            (total - idle, total)
        })
        .collect()
}

/// Busy fraction of each core between two readings.
fn cpu_load(a: &[(u64, u64)], b: &[(u64, u64)]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| (y.0 - x.0) as f64 / (y.1 - x.1).max(1) as f64).collect()
}

/// Runs `cotransport bench`.
pub fn main(a: &BenchArgs) -> Result<ExitCode> {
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
    say!(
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
        let s = Stress::start(if a.common.quick { 600 } else { 3600 })?;
        say!(a.common.quiet, "load: {} (unpinned, normal priority)", s.what);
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
    say!(a.common.quiet, "\nresults in {} (bench.json, *.hlog, *.png, runs/)", dir.display());
    Ok(if b.budget_broken { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

/// `cotransport bench-peer`: the baselines' processes (started by the harness).
#[derive(Args, Debug, Clone)]
pub struct PeerArgs {
    /// Which peer.
    #[command(subcommand)]
    pub role: PeerRole,
}

/// A baseline process.
#[derive(Subcommand, Debug, Clone)]
pub enum PeerRole {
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

fn rt_request(core: usize, priority: u8) -> RtRequest {
    RtRequest { core: Some(core), fifo_priority: Some(priority), lock_memory: true, require: false }
}

/// Runs a baseline process.
pub fn peer(a: &PeerArgs) -> Result<ExitCode> {
    match &a.role {
        PeerRole::Timer { core, priority, ticks } => {
            let h = crate::timer::run(1_000_000, *ticks, &rt_request(*core, *priority))?;
            println!("{}", crate::hist::encode(&h));
        }
        PeerRole::Ping { transport, endpoint, core, priority, exchanges } => {
            let r = crate::pingpong::ping(&PingConfig {
                transport: *transport,
                endpoint: endpoint.clone(),
                exchanges: *exchanges,
                period_ns: 1_000_000,
                rt: rt_request(*core, *priority),
                warmup: 200,
            })?;
            println!("{}", r.to_json());
        }
        PeerRole::Pong { transport, endpoint, core, priority } => {
            crate::pingpong::pong(&PongConfig {
                transport: *transport,
                endpoint: endpoint.clone(),
                rt: rt_request(*core, *priority),
            })?;
        }
        PeerRole::Floor { broadcast, robots, ticks, plant_core, controller_cores } => {
            let mut cfg =
                FloorConfig::new(*broadcast, *robots).runtime_placement(*plant_core, controller_cores.clone());
            cfg.ticks = *ticks;
            println!("{}", crate::floor::run(&cfg)?.to_json());
        }
        PeerRole::Hog { seconds } => hog(*seconds),
    }
    Ok(ExitCode::SUCCESS)
}

/// Two spinning threads and one that churns 256 MiB, at normal priority, for `seconds`.
fn hog(seconds: u64) {
    let end = Instant::now() + Duration::from_secs(seconds);
    let mut threads = Vec::new();
    for _ in 0..2 {
        threads.push(std::thread::spawn(move || {
            let mut x = 1u64;
            while Instant::now() < end {
                for _ in 0..100_000 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                std::hint::black_box(x);
            }
        }));
    }
    threads.push(std::thread::spawn(move || {
        while Instant::now() < end {
            let mut v = vec![0u8; 256 << 20];
            for i in (0..v.len()).step_by(4096) {
                v[i] = i as u8;
            }
            std::hint::black_box(&v);
        }
    }));
    for t in threads {
        let _ = t.join();
    }
}
