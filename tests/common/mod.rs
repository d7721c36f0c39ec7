//! Shared by the real-process tests: start `cotransport` processes in a fresh domain and make
//! sure that nothing of them outlives the test, whether it passes or fails.
#![allow(dead_code)]

pub mod netns;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use cotransport_runtime::Domain;

/// One real-time run at a time in this test binary: runs side by side on one core contend —
/// the project's own load, which the timing contract rightly counts as lateness — so a test
/// about one fault or one stall takes this lock for its run, and its figures are that fault's
/// alone. (Test binaries themselves run one after another.)
pub fn one_run_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The test binary's `cotransport`.
pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_cotransport")
}

/// A fresh domain for one test; `tag` (one letter) tells which in a listing.
pub fn domain(tag: &str) -> Domain {
    let d = Domain::unique();
    Domain::named(&format!("{tag}{}", d.id())).unwrap()
}

/// Pids of live processes whose command line mentions `needle`.
pub fn processes_with(needle: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if pid == std::process::id() {
            continue;
        }
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        // Zombies keep their cmdline empty; count only live ones.
        let state = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let zombie = state.split(") ").nth(1).is_some_and(|s| s.starts_with('Z'));
        if cmd.contains(needle) && !zombie {
            out.push(pid);
        }
    }
    out
}

/// Waits until no process of `domain` is alive (they die with their parent), up to `limit`.
pub fn wait_no_processes(domain: &Domain, limit: Duration) -> Vec<u32> {
    let t = Instant::now();
    loop {
        let left = processes_with(&format!("--domain {}", domain.id()));
        if left.is_empty() || t.elapsed() > limit {
            return left;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A process started by a test in a domain: on drop it is killed by its pid, every other
/// process of the domain is killed by pid, and the domain's files (and staged files) are
/// removed.
pub struct Started {
    pub child: Option<Child>,
    pub domain: Domain,
}

impl Started {
    /// Starts `cotransport args...` with stdout and stderr captured.
    pub fn spawn(domain: &Domain, args: &[&str]) -> Self {
        Self::spawn_with_env(domain, args, &[])
    }

    /// [`Started::spawn`] with `env` added to its environment.
    pub fn spawn_with_env(domain: &Domain, args: &[&str], env: &[(&str, &str)]) -> Self {
        let child = Command::new(exe())
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Self { child: Some(child), domain: domain.clone() }
    }

    /// Waits for it to end. (What it left is swept when `self` drops, here: an
    /// [`assert_nothing_left`] after this finds nothing whatever the run left; use
    /// [`Started::wait_clean`] to check.)
    pub fn wait(mut self) -> Output {
        self.child.take().unwrap().wait_with_output().unwrap()
    }

    /// Waits for it to end and asserts that it left nothing of its domain — no process, no
    /// file, nothing staged — before the guard sweeps the domain (so the test still cleans up
    /// when this fails).
    pub fn wait_clean(mut self) -> Output {
        let out = self.child.take().unwrap().wait_with_output().unwrap();
        let procs = wait_no_processes(&self.domain, Duration::from_secs(5));
        let files = self.domain.leftovers();
        let staged = self.domain.stage_dir().exists();
        let id = self.domain.id().to_string();
        drop(self);
        assert!(
            procs.is_empty() && files.is_empty() && !staged,
            "domain {id} left processes {procs:?}, files {files:?}, staged files: {staged}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.child.as_mut().is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }
}

impl Drop for Started {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for pid in processes_with(&format!("--domain {}", self.domain.id())) {
            // SAFETY: signals a process of this test's own domain by pid.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        }
        wait_no_processes(&self.domain, Duration::from_secs(5));
        let _ = self.domain.remove_files();
        let _ = std::fs::remove_dir_all(self.domain.stage_dir());
    }
}

/// `cotransport run` in `domain` into `dir` with extra args, waited for.
pub fn run(domain: &Domain, dir: &Path, args: &[&str]) -> Output {
    let mut a = vec!["run", "--domain", domain.id(), "--out", dir.to_str().unwrap()];
    a.extend_from_slice(args);
    Started::spawn(domain, &a).wait_clean()
}

/// Asserts nothing of the domain is left: no process, no file, nothing staged.
pub fn assert_nothing_left(domain: &Domain) {
    let procs = wait_no_processes(domain, Duration::from_secs(5));
    assert!(procs.is_empty(), "processes of domain {} still alive: {procs:?}", domain.id());
    let files = domain.leftovers();
    assert!(files.is_empty(), "files of domain {} left: {files:?}", domain.id());
    let stage = domain.stage_dir();
    assert!(!stage.exists(), "staged files of domain {} left in {}", domain.id(), stage.display());
}

/// The tick the plant of `domain` is at (its status page), once it runs.
pub fn plant_tick(domain: &Domain) -> Option<u64> {
    cotransport_runtime::status::PlantStatus::open(domain)?.tick()
}

/// Waits until the plant of `domain` has reached `tick`, up to `limit` (the run's own clock:
/// a slow machine only takes longer).
pub fn wait_for_tick(domain: &Domain, tick: u64, limit: Duration) -> bool {
    let t = Instant::now();
    while plant_tick(domain).is_none_or(|k| k < tick) {
        if t.elapsed() > limit {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    true
}

/// Sends `sig` to `pid` (a process the test started).
pub fn signal(pid: u32, sig: i32) {
    // SAFETY: signals a process of this test's own, by pid.
    unsafe { libc::kill(pid as i32, sig) };
}

/// The series in a run directory: `load.csv`'s ticks, and per tick `robots.csv`'s rows.
pub fn series_ticks(dir: &Path) -> (Vec<u64>, Vec<u64>) {
    let read = |name: &str| -> Vec<u64> {
        let text = std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{}/{name}: {e}", dir.display()));
        text.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect()
    };
    (read("load.csv"), read("robots.csv"))
}

/// A temporary directory's path.
pub fn tmp() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().to_path_buf();
    (t, p)
}

/// Every process's log of the run in `dir` (`logs/<name>.log`), each under its name: what a
/// failed run's assertion shows, since its directory goes with the test.
pub fn run_logs(dir: &Path) -> String {
    let mut logs: Vec<_> =
        std::fs::read_dir(dir.join("logs")).into_iter().flatten().flatten().map(|e| e.path()).collect();
    logs.sort();
    logs.iter()
        .map(|p| format!("--- {}\n{}", p.display(), std::fs::read_to_string(p).unwrap_or_else(|e| e.to_string())))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The first tick whose telemetry reports a late command (from the recording), if any.
pub fn first_late_tick(recording: &Path) -> Option<u64> {
    let telemetry = cotransport_record::bag::read_telemetry(recording).unwrap();
    telemetry.iter().find(|t| t.robots.iter().any(|r| r.late > 0)).map(|t| t.tick)
}

/// The ticks of the telemetry in a recording file, as recorded.
pub fn telemetry_ticks(recording: &Path) -> Vec<u64> {
    cotransport_record::bag::read_telemetry(recording).unwrap().iter().map(|t| t.tick).collect()
}

/// Runs the bag judge (`tests/python/check_bag.py`, readers no one here wrote: `rosbags`,
/// `mcap` with `mcap-ros2-support`) on a run directory; returns its report.
pub fn judge_bag(dir: &Path, robots: usize) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_bag.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(dir)
        .arg("--expect-robots")
        .arg(robots.to_string())
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): ./scripts/test installs what the bag judge needs"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the bag judge refused {}:\n{stdout}\n{stderr}\n(./scripts/test installs rosbags, mcap and mcap-ros2-support)",
        dir.display()
    );
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("the bag judge's last line is not JSON ({e}): {stdout}"))
}

/// The lines of a text file.
pub fn lines(p: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(str::to_string).collect()
}

/// Compares a real-time run's series with the simulator's: identical when no command was late,
/// identical up to the first late tick otherwise (the difference is then reported, not hidden).
/// Returns the late count.
pub fn compare_with_simulator(rt: &std::path::Path, sim: &std::path::Path, robots: usize) -> u64 {
    let summary = json(&rt.join("summary.json"));
    let late = summary["late_commands"].as_u64().unwrap();
    let (a, b) = (lines(&rt.join("load.csv")), lines(&sim.join("load.csv")));
    let (ra, rb) = (lines(&rt.join("robots.csv")), lines(&sim.join("robots.csv")));
    assert_eq!(a.len(), b.len(), "every tick recorded");
    assert_eq!(ra.len(), rb.len());
    if late == 0 {
        assert!(a == b, "no late command, yet load.csv differs from the simulator's");
        assert!(ra == rb, "no late command, yet robots.csv differs from the simulator's");
        assert_eq!(std::fs::read(rt.join("summary.json")).ok().map(|_| ()), Some(()));
    } else {
        let first = first_late_tick(&rt.join("recording.mcap")).expect("a late tick in the telemetry") as usize;
        // Row k + 1 (after the header) is tick k. The load's state at the late tick is still
        // exact; the command applied at it (robots.csv's cmd) is the first thing to differ.
        assert!(a[..=first + 1] == b[..=first + 1], "load.csv differs before the first late tick {first}");
        assert!(ra[..=first * robots] == rb[..=first * robots], "robots.csv differs before tick {first}");
        eprintln!("note: {late} late commands (first at tick {first}): the series match the simulator's up to it");
    }
    late
}

/// Builds the example `examples/<name>` as a user builds it (`cargo build --release
/// --manifest-path examples/<name>/Cargo.toml`, into the examples' own `target/`: a cargo of
/// its own beside the one running the tests); its binary's path.
pub fn build_example(name: &str) -> PathBuf {
    let project = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name);
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["build", "--release", "--quiet", "--manifest-path"])
        .arg(project.join("Cargo.toml"))
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .expect("cargo");
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "building examples/{name}: {said}");
    std::fs::canonicalize(project.join("../target/release").join(name)).expect("the built example")
}

/// A program written to `dir` as a shell script; its path.
pub fn script(dir: &Path, name: &str, body: &str) -> String {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    p.display().to_string()
}
