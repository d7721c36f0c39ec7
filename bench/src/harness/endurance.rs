//! An hour under load (docs/BENCHMARKS.md, "An hour under load"): one long run of the paper's
//! circle, lap after lap — with `--stress`, `stress-ng --cpu 2 --vm 1` at normal priority beside
//! it — in the style of OSADL's long-term latency plots — per minute the plant's wake-up and the round trip
//! (max and p99.99), late commands and host stalls; every process's resident memory at the start
//! and the end, `/dev/shm` use, the bytes the recorder wrote, ticks recorded against ticks run.

use std::collections::BTreeMap;

use super::*;

/// How often the run's processes are sampled while it runs.
const SAMPLE_EVERY: Duration = Duration::from_secs(5);
/// The first sample that counts as the start: once this many ticks have run (the warm-up, the
/// recorder's first chunks and the histograms' first buckets are then in place).
const START_AFTER_TICKS: u64 = 10_000;
/// Most a process's resident memory may grow from the start to the end [kB].
const RSS_GROWTH_LIMIT_KB: u64 = 1024;

/// One look at the run's processes while it runs.
#[derive(Clone, Debug, Serialize)]
struct Sample {
    /// Since the run was started [s].
    t_s: f64,
    /// The plant's tick then.
    tick: u64,
    /// `/dev/shm` in use [bytes].
    shm_used_bytes: u64,
    /// Each process's resident memory [kB], by name (`plant`, `recorder`, `controller-<i>`,
    /// `launcher`).
    rss_kb: BTreeMap<String, u64>,
    /// Bytes the recorder has written to storage so far (`/proc/<pid>/io`).
    recorder_written_bytes: Option<u64>,
}

/// One minute of the run, from its `timing.csv`.
#[derive(Clone, Debug, Default, Serialize)]
struct Minute {
    minute: u64,
    ticks: u64,
    wake_max_us: f64,
    wake_p9999_us: f64,
    round_trip_max_us: f64,
    round_trip_p9999_us: f64,
    late_commands: u64,
    /// Ticks the plant woke more than a period late (the host took its core).
    host_stalls: u64,
}

impl Bench {
    /// `bench endurance`: one run of `minutes` of the paper's circle with `robots` robots,
    /// sampled as it goes (under the bench's `--stress` load if it has one).
    pub(super) fn endurance(&mut self, minutes: f64, robots: usize, bag_split_mib: Option<u64>) -> Result<()> {
        let load = self.common.stress;
        let secs = (minutes * 60.0).round();
        if !(secs >= 60.0 && secs.is_finite()) {
            bail!(cotransport_scenario::UsageError(format!(
                "--minutes {minutes}: at least 1 (the table has a row per minute)"
            )));
        }
        let id = format!("e{:x}", std::process::id() & 0xffff);
        let domain = cotransport_runtime::Domain::named(&id)?;
        let dir = self.dir.join("runs").join("endurance");
        let args = ["run", "paper-circle", "--robots", &robots.to_string(), "--duration", &secs.to_string()];
        let split = bag_split_mib.map(|mib| ["--bag-split".to_string(), mib.to_string()]);
        let mut child = Command::new(std::env::current_exe()?)
            .args(args)
            .args(split.iter().flatten())
            .args(["--out", &dir.display().to_string(), "--domain", &id, "--json"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting the endurance run")?;
        let (stdout, stderr) = (drain(child.stdout.take()), drain(child.stderr.take()));
        let pb = progress::bar_in(secs as u64, "endurance", " s", progress::wanted(self.common.quiet, false));
        let started = Instant::now();
        let mut samples = Vec::new();
        let mut status = None;
        let code = loop {
            if let Some(st) = child.try_wait()? {
                break st;
            }
            if status.is_none() {
                status = cotransport_runtime::status::PlantStatus::open(&domain);
            }
            let tick = status.as_ref().and_then(|s| s.tick());
            if let Some(tick) = tick {
                samples.push(sample(started, tick, child.id(), &id));
                pb.set_position((tick / 1000).min(secs as u64));
            }
            std::thread::sleep(SAMPLE_EVERY);
        };
        pb.finish_and_clear();
        drop(status);
        let (out, err) = (stdout.join().unwrap_or_default(), stderr.join().unwrap_or_default());
        if !code.success() {
            bail!("the endurance run failed ({code}): {}", err.trim());
        }
        let summary: Summary = serde_json::from_str(&out).context("the endurance run's summary")?;
        let per_minute = minutes_of(&dir, summary.period_s)?;
        self.endurance_report(&EnduranceRun { dir, summary, samples, per_minute, load, robots, secs })
    }

    /// Prints and saves what the endurance run gave, with its goals and its plot.
    fn endurance_report(&mut self, r: &EnduranceRun) -> Result<()> {
        let q = self.common.quiet;
        println_unless_quiet!(
            q,
            "endurance: {} robots, the paper's circle for {} min{}",
            r.robots,
            r.secs / 60.0,
            if r.load { ", under the --stress load" } else { ", no load (--stress adds one)" }
        );
        print_minutes(q, &r.per_minute);
        let (first, last) = memory_ends(&r.samples);
        let mut goals = Vec::new();
        let mut memory = Vec::new();
        for (name, start) in first.map(|s| &s.rss_kb).into_iter().flatten() {
            let end = last.and_then(|s| s.rss_kb.get(name)).copied();
            let growth = end.map(|e| e as i64 - *start as i64);
            memory.push(json!({ "process": name, "rss_kb_start": start, "rss_kb_end": end, "growth_kb": growth }));
            println_unless_quiet!(
                q,
                "  resident memory {name:>14}: {start} kB → {} kB",
                end.map_or("—".into(), |e| e.to_string())
            );
        }
        let worst = memory
            .iter()
            .filter_map(|m| m["growth_kb"].as_i64().map(|g| (g, m["process"].clone())))
            .max_by_key(|x| x.0);
        goals.push(match worst {
            Some((g, who)) => self.goal(
                "every process's resident memory grows ≤ 1 MiB from the start to the end",
                g <= RSS_GROWTH_LIMIT_KB as i64,
                format!("largest growth {g} kB ({})", who.as_str().unwrap_or("?")),
            ),
            None => self.goal("every process's resident memory grows ≤ 1 MiB", false, "no samples".into()),
        });
        let summary_kb = after_the_run(&r.samples);
        if let Some(kb) = summary_kb {
            println_unless_quiet!(q, "  after the run, the launcher writing the summary: {kb} kB resident at most");
        }
        let rec = r.summary.recorder.clone().unwrap_or_default();
        let ticks_run = rec.ticks_run.unwrap_or(r.summary.ticks);
        goals.push(self.goal(
            "every tick run is recorded",
            rec.missed == 0 && rec.ticks_recorded == ticks_run,
            format!("{} of {ticks_run} ticks recorded, {} missed", rec.ticks_recorded, rec.missed),
        ));
        let written = r.samples.iter().rev().find_map(|s| s.recorder_written_bytes);
        let recording = dir_bytes(&r.dir);
        let bag_files = cotransport_record::bag::bag_files(&r.dir).map(|f| f.len()).unwrap_or(0);
        let shm: Vec<u64> = r.samples.iter().map(|s| s.shm_used_bytes).collect();
        let late: u64 = r.per_minute.iter().map(|m| m.late_commands).sum();
        let stalls: u64 = r.per_minute.iter().map(|m| m.host_stalls).sum();
        println_unless_quiet!(
            q,
            "  ticks {ticks_run}, late commands {late}, host stalls {stalls} ticks; /dev/shm {} → {} kB (max {} kB); the run directory {:.1} MB (the bag in {bag_files} files){}",
            shm.first().copied().unwrap_or(0) / 1024,
            shm.last().copied().unwrap_or(0) / 1024,
            shm.iter().max().copied().unwrap_or(0) / 1024,
            recording as f64 / 1e6,
            written.map_or(String::new(), |w| format!(", the recorder wrote {:.1} MB", w as f64 / 1e6))
        );
        let plot = self.dir.join("endurance.png");
        endurance_plot(&plot, &r.per_minute)?;
        println_unless_quiet!(q, "  plot {}", plot.display());
        self.save(
            "endurance",
            json!({
                "robots": r.robots, "seconds": r.secs, "load": r.load, "run": r.dir,
                "ticks_run": ticks_run, "ticks_recorded": rec.ticks_recorded, "missed": rec.missed,
                "late_commands": late, "host_stalls": stalls, "per_minute": r.per_minute,
                "memory": memory, "launcher_after_run_kb": summary_kb, "shm_used_bytes": shm, "recording_bytes": recording, "bag_files": bag_files,
                "recorder_written_bytes": written, "samples": r.samples, "goals": goals,
                "plot": plot,
            }),
        );
        Ok(())
    }
}

/// The per-minute table.
fn print_minutes(q: bool, minutes: &[Minute]) {
    println_unless_quiet!(
        q,
        "  {:>6} {:>8} {:>12} {:>14} {:>10} {:>12} {:>6} {:>7}",
        "minute",
        "ticks",
        "wake max µs",
        "wake p99.99",
        "rt max",
        "rt p99.99",
        "late",
        "stalls"
    );
    for m in minutes {
        println_unless_quiet!(
            q,
            "  {:>6} {:>8} {:>12.1} {:>14.1} {:>10.1} {:>12.1} {:>6} {:>7}",
            m.minute,
            m.ticks,
            m.wake_max_us,
            m.wake_p9999_us,
            m.round_trip_max_us,
            m.round_trip_p9999_us,
            m.late_commands,
            m.host_stalls
        );
    }
}

/// What the endurance run left to report.
struct EnduranceRun {
    dir: PathBuf,
    summary: Summary,
    samples: Vec<Sample>,
    per_minute: Vec<Minute>,
    load: bool,
    robots: usize,
    secs: f64,
}

/// A thread reading `pipe` to its end (so that a full pipe never blocks the run).
fn drain(pipe: Option<impl std::io::Read + Send + 'static>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut text);
        }
        text
    })
}

/// The run's processes now: the launcher (`launcher`) and every process of domain `id`.
fn sample(started: Instant, tick: u64, launcher: u32, id: &str) -> Sample {
    let needle = format!("--domain\0{id}\0");
    let mut rss_kb = BTreeMap::new();
    let mut recorder_written_bytes = None;
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|p| p.parse::<u32>().ok()) else { continue };
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).into_owned();
        let name = if pid == launcher {
            "launcher".to_string()
        } else if cmd.contains(&needle) {
            process_name(&cmd)
        } else {
            continue;
        };
        if let Some(kb) = proc_field(&format!("/proc/{pid}/status"), "VmRSS:") {
            if name == "recorder" {
                recorder_written_bytes = proc_field(&format!("/proc/{pid}/io"), "write_bytes:");
            }
            rss_kb.insert(name, kb);
        }
    }
    Sample { t_s: started.elapsed().as_secs_f64(), tick, shm_used_bytes: shm_used(), rss_kb, recorder_written_bytes }
}

/// A process's name from its command line (NUL-separated): `plant`, `recorder`,
/// `controller-<i>`, or its subcommand.
fn process_name(cmd: &str) -> String {
    let words: Vec<&str> = cmd.split('\0').collect();
    match words.get(1).copied() {
        Some("record") => "recorder".into(),
        Some("controller") => match words.iter().position(|w| *w == "--robot") {
            Some(i) => format!("controller-{}", words.get(i + 1).unwrap_or(&"?")),
            None => "controller-centralized".into(),
        },
        Some(other) => other.into(),
        None => "?".into(),
    }
}

/// `/dev/shm` in use [bytes].
fn shm_used() -> u64 {
    let Ok(path) = std::ffi::CString::new("/dev/shm") else { return 0 };
    // SAFETY: statvfs(3) fills the struct it is given; both pointers are valid for the call.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(path.as_ptr(), &mut st) } != 0 {
        return 0;
    }
    (st.f_blocks - st.f_bfree) as u64 * st.f_frsize as u64
}

/// The bytes of the files in `dir`, recursively.
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// The samples that stand for the start (the first once [`START_AFTER_TICKS`] have run) and
/// the end (the last taken while the plant still ran: after it, the launcher reads the series
/// to write the summary, which is not the run's steady state; [`after_the_run`] says that part).
fn memory_ends(samples: &[Sample]) -> (Option<&Sample>, Option<&Sample>) {
    let running = |s: &&Sample| s.rss_kb.contains_key("plant");
    (samples.iter().filter(running).find(|s| s.tick >= START_AFTER_TICKS), samples.iter().rfind(running))
}

/// The launcher's largest resident memory once the plant had ended (the summary's reading of
/// the series) [kB].
fn after_the_run(samples: &[Sample]) -> Option<u64> {
    samples.iter().filter(|s| !s.rss_kb.contains_key("plant")).filter_map(|s| s.rss_kb.get("launcher")).max().copied()
}

/// The run's minutes from its `timing.csv`: each minute's ticks' wake-ups and round trips
/// (the slowest robot's, per tick), late commands and host stalls.
fn minutes_of(dir: &Path, period_s: f64) -> Result<Vec<Minute>> {
    let ticks = cotransport_record::timing::read_tick_timing(dir)?;
    let per_minute = (60.0 / period_s).round() as u64;
    let period_ns = (period_s * 1e9) as i64;
    let mut out = Vec::new();
    for chunk in ticks.chunk_by(|a, b| a.tick / per_minute == b.tick / per_minute) {
        let (mut wake, mut rt) = (LatencyHistogram::new(), LatencyHistogram::new());
        let mut m = Minute { minute: chunk[0].tick / per_minute, ticks: chunk.len() as u64, ..Minute::default() };
        for t in chunk {
            wake.record_ns(t.wake_ns);
            if t.late == 0 {
                rt.record_ns(t.round_trip_max_ns);
            }
            m.late_commands += u64::from(t.late);
            m.host_stalls += u64::from(t.wake_ns > period_ns);
        }
        let us = |ns: u64| ns as f64 / 1e3;
        (m.wake_max_us, m.wake_p9999_us) = (us(wake.max_ns()), us(wake.quantile_ns(0.9999)));
        (m.round_trip_max_us, m.round_trip_p9999_us) = (us(rt.max_ns()), us(rt.quantile_ns(0.9999)));
        out.push(m);
    }
    Ok(out)
}

/// The per-minute plot: the plant's wake-up and the round trip, max and p99.99 per minute.
fn endurance_plot(path: &Path, minutes: &[Minute]) -> Result<()> {
    let line = |label: &str, color: usize, f: &dyn Fn(&Minute) -> f64| {
        plots::Line::solid(label, plots::COLORS[color], minutes.iter().map(|m| (m.minute as f64, f(m))).collect())
    };
    let panels = [
        plots::Panel::new(
            "plant wake-up [µs]",
            vec![line("max", 1, &|m| m.wake_max_us), line("p99.99", 0, &|m| m.wake_p9999_us)],
        ),
        plots::Panel::new(
            "round trip [µs]",
            vec![line("max", 1, &|m| m.round_trip_max_us), line("p99.99", 0, &|m| m.round_trip_p9999_us)],
        ),
    ];
    plots::panels(path, "per minute of the run", "minute", &panels)?;
    Ok(())
}
