//! Recovery keeps the data, a held domain says who holds it, and several users share the
//! machine — through real processes. Every test cleans up after itself whether it passes or
//! fails (the `Started` guards and [`UserRun`] kill by pid and remove the domain's files), and
//! none asserts wall-clock time: a run's progress is read from the plant's ticks.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::*;
use cotransport_runtime::domain::{self, DomainsRoot};
use cotransport_runtime::Domain;

/// Reads a bag file with the Python `mcap` reader and `mcap-ros2-support`'s decoder: the
/// telemetry's ticks and whether the file has its summary.
const PYTHON_READER: &str = r#"
import json, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
ticks = []
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages(topics=["/plant/telemetry"]):
        ticks.append(decoded.tick)
    summary = reader.get_summary()
print(json.dumps({
    "count": len(ticks),
    "first": min(ticks) if ticks else None,
    "last": max(ticks) if ticks else None,
    "consecutive": sorted(ticks) == list(range(min(ticks), max(ticks) + 1)) if ticks else True,
    "summary": summary is not None and summary.statistics is not None,
}))
"#;

/// What the Python `mcap` reader finds in `path`.
fn python_reads(path: &Path) -> serde_json::Value {
    let out = Command::new("python3").arg("-c").arg(PYTHON_READER).arg(path).output().unwrap_or_else(|e| {
        panic!("cannot run python3 ({e}): install Python 3, then run ./scripts/test, which installs the `mcap` readers")
    });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("No module named"),
        "the Python `mcap` readers are missing: ./scripts/test installs them\n{stderr}"
    );
    assert!(out.status.success(), "the Python mcap reader failed on {}:\n{stderr}", path.display());
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Asserts that the Python `mcap` reader reads `path` whole (with its summary) and finds the
/// telemetry of ticks 0 to its last without a gap; returns the last.
fn readable_mcap(path: &Path) -> u64 {
    let mcap = python_reads(path);
    assert_eq!(mcap["summary"], true, "{}: {mcap}", path.display());
    assert_eq!(mcap["first"], 0, "{mcap}");
    assert_eq!(mcap["consecutive"], true, "{mcap}");
    mcap["last"].as_u64().unwrap()
}

/// `cotransport ARGS` as this user, waited for.
fn cli(args: &[&str]) -> Output {
    Command::new(exe()).args(args).stdin(Stdio::null()).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Asserts the series in `dir` are whole: `load.csv` has the ticks `0..=K` without a gap, and
/// `robots.csv` three rows per tick; returns K.
fn whole_series(dir: &Path) -> u64 {
    let (load, robots) = series_ticks(dir);
    let last = *load.last().expect("a recorded tick");
    assert_eq!(load, (0..=last).collect::<Vec<_>>(), "ticks 0..={last} without a gap");
    let per_tick: Vec<u64> = load.iter().flat_map(|&t| [t, t, t]).collect();
    assert!(robots == per_tick, "robots.csv: {} rows for {} ticks", robots.len(), load.len());
    last
}

/// Starts a 3-robot run of `seconds` in `d`, waits until its plant reaches tick 3000 (3 s into
/// the run, in the run's own time), and SIGKILLs its launcher — and `also` (its recorder, by
/// name) if given. Returns the plant's tick as it died and the run directory.
fn kill_three_seconds_in(d: &Domain, dir: &Path, also_recorder: bool) -> (Started, u64) {
    let run = Started::spawn(d, &["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "10"]);
    assert!(wait_for_tick(d, 3000, Duration::from_secs(60)), "the run never reached tick 3000");
    if also_recorder {
        let recorder = processes_with(&format!("record --out {}", dir.display()));
        assert_eq!(recorder.len(), 1, "{recorder:?}");
        signal(recorder[0], libc::SIGKILL);
    }
    signal(run.pid(), libc::SIGKILL);
    // Its children die with it (the recorder once it has finished its files).
    let left = wait_no_processes(d, Duration::from_secs(30));
    assert!(left.is_empty(), "processes outlived the launcher: {left:?}");
    let died_at = plant_tick(d).expect("the plant's status page survives it");
    (run, died_at)
}

#[test]
fn a_killed_launcher_loses_no_recorded_tick_and_clean_keeps_them() {
    let _one = one_run_at_a_time();
    let d = domain("k");
    let (_t, tmp) = tmp();
    let dir = tmp.join("run");
    let (run, died_at) = kill_three_seconds_in(&d, &dir, false);
    assert!(!d.leftovers().is_empty(), "a crashed launcher leaves the domain's files");
    let listed = cli(&["domains", "--json"]);
    let all: serde_json::Value = serde_json::from_slice(&listed.stdout).unwrap();
    let entry = all.as_array().unwrap().iter().find(|e| e["domain"] == d.id()).cloned().expect("listed");
    assert_eq!(entry["state"], "stale", "{entry}");
    assert!(entry["recording"]["last_tick"].as_u64().is_some_and(|t| t >= 3000), "its recording is shown: {entry}");
    let out = cli(&["clean", d.id()]);
    assert!(out.status.success(), "{}{}", text(&out.stdout), text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("removing domain {}", d.id())), "{}", text(&out.stdout));
    assert_nothing_left(&d);
    // Every tick up to the kill: the recorder finished what it held when its launcher died
    // (the tick the plant was in may be half published).
    let last = whole_series(&dir);
    assert!(last + 1 >= died_at, "series end at tick {last}, the plant died at tick {died_at}");
    // The MCAP file was finished, not cut: all of them there too.
    assert_eq!(readable_mcap(&dir.join("recording.mcap")), last);
    let meta = cotransport_record::bag_metadata::BagMetadata::read(&dir).expect("the recorder wrote metadata.yaml");
    assert_eq!(meta.files.iter().map(|f| f.path.as_str()).collect::<Vec<_>>(), ["recording.mcap"]);
    // The summary says where the run stopped and that nothing run before it was lost.
    assert!(text(&out.stdout).contains("summary.json rebuilt"), "{}", text(&out.stdout));
    let sm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let ticks = sm["ticks"].as_u64().unwrap();
    assert!(
        ticks >= died_at && ticks <= last + 2,
        "ticks run {ticks}: the plant died at {died_at}, series end at {last}"
    );
    assert_eq!(sm["recorder"]["ticks_recorded"].as_u64(), Some(last + 1), "{sm}");
    assert_eq!(sm["recorder"]["ticks_run"].as_u64(), Some(ticks), "{sm}");
    assert_eq!(sm["complete"], serde_json::Value::Bool(ticks == last + 1), "{sm}");
    let why = sm["interrupted"].as_str().unwrap_or_default();
    assert!(why.contains(&format!("pid {}", run.pid())) && why.contains("of 10000"), "{why}");
    drop(run);
}

#[test]
fn clean_moves_what_a_killed_recorder_staged_into_the_run_directory_and_repairs_it() {
    let _one = one_run_at_a_time();
    let d = domain("j");
    let (_t, tmp) = tmp();
    let dir = tmp.join("run");
    // The launcher and its recorder killed at once: the files stay staged, the MCAP unfinished.
    let (run, _) = kill_three_seconds_in(&d, &dir, true);
    // Staged: the bag, not yet the series (they are written from it when the run ends).
    assert!(d.stage_dir().join("recording.mcap").exists(), "staged in {}", d.stage_dir().display());
    assert!(!d.stage_dir().join("load.csv").exists() && !dir.join("load.csv").exists());
    let dry = cli(&["clean", "--dry-run", d.id()]);
    assert!(text(&dry.stdout).contains(&format!("would move {}", d.stage_dir().display())), "{}", text(&dry.stdout));
    assert!(d.stage_dir().exists(), "--dry-run moves nothing");
    // A new run in the domain is refused and pointed to the recovery.
    let again = cli(&["run", "--domain", d.id(), "--out", tmp.join("again").to_str().unwrap(), "--duration", "1"]);
    let err = text(&again.stderr);
    assert_eq!(again.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("domain {} is stale", d.id())) && err.contains("cotransport clean"), "{err}");
    assert!(err.contains(&format!("launcher pid {}", run.pid())) && err.contains(&dir.display().to_string()), "{err}");
    let out = cli(&["clean", d.id()]);
    let said = text(&out.stdout);
    assert!(out.status.success(), "{said}{}", text(&out.stderr));
    assert!(said.contains(&format!("staged files into {}", dir.display())), "{said}");
    assert!(said.contains("repaired") && said.contains("recording.mcap"), "{said}");
    assert!(said.contains(&format!("wrote the series in {} from the bag", dir.display())), "{said}");
    assert_nothing_left(&d);
    // Repaired: its complete chunks (the bag's last, unfinished chunk is lost: 1 MiB, under a
    // second at 3 robots).
    let kept = readable_mcap(&dir.join("recording.mcap"));
    assert!(kept >= 2000, "the MCAP file keeps ticks 0–{kept} of 3 000");
    // The series hold what the bag holds: every tick up to its last whole one (the telemetry
    // of the last drain may be in the bag without every robot's state).
    let last = whole_series(&dir);
    assert!(last <= kept && kept - last < 20, "the series end at tick {last}, the bag's telemetry at {kept}");
    // And the bag's metadata.yaml written anew from the repaired part.
    let meta = cotransport_record::bag_metadata::BagMetadata::read(&dir).expect("clean wrote metadata.yaml");
    assert_eq!(meta.files.iter().map(|f| f.path.as_str()).collect::<Vec<_>>(), ["recording.mcap"]);
    assert_eq!(meta.message_count(), meta.files[0].message_count);
    assert!(meta.message_count() > 0);
    drop(run);
}

#[test]
fn a_second_run_in_a_held_domain_is_told_who_holds_it() {
    let _one = one_run_at_a_time();
    let d = domain("h");
    let (_t, tmp) = tmp();
    let dir = tmp.join("first");
    let first = Started::spawn(&d, &["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "3"]);
    assert!(wait_for_tick(&d, 1, Duration::from_secs(30)), "the first run never started");
    let second_dir = tmp.join("second");
    // (Not a `Started`: its cleanup would end the first run's processes.)
    let second = cli(&["run", "--domain", d.id(), "--out", second_dir.to_str().unwrap()]);
    let err = text(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    let dir = std::fs::canonicalize(&dir).unwrap();
    for part in [
        format!("domain {} is held by a running run", d.id()),
        format!("launcher pid {}", first.pid()),
        " ago".to_string(),
        format!("run directory {}", dir.display()),
    ] {
        assert!(err.contains(&part), "{part:?} in {err}");
    }
    assert!(!err.contains(domain::SHM_DIR) && err.lines().count() == 1, "who, not a list of files: {err}");
    assert!(!second_dir.exists(), "nothing of the second run started");
    let out = first.wait();
    assert!(out.status.success(), "the first run is not disturbed: {}", text(&out.stderr));
    assert_nothing_left(&d);
}

/// A dead run's remains, made by hand: a descriptor naming a launcher that is gone and a
/// staging directory with a series. No real-time process is involved.
#[test]
fn a_stale_domain_is_refused_with_its_recovery_and_clean_rescues_its_staged_files() {
    let d = domain("s");
    let (_t, tmp) = tmp();
    let dir = tmp.join("run");
    let gone = Command::new("true").spawn().unwrap();
    let pid = gone.id();
    let _ = gone.wait_with_output();
    let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64() - 130.0;
    let guard = Started { child: None, domain: d.clone() };
    let root = d.create_root().unwrap();
    let desc = serde_json::json!({
        "domain": d.id(), "scenario": {"scenario": "paper-trapezoid", "skew": [], "fault": []},
        "name": "paper-trapezoid", "robots": 3, "mode": "lockstep", "run_dir": dir,
        "launcher_pid": pid, "started_unix_s": started,
    });
    std::fs::write(root.join("run.json"), desc.to_string()).unwrap();
    let stage = d.stage_dir();
    domain::private_dir(&domain::stage_root()).unwrap();
    domain::private_dir(&stage).unwrap();
    std::fs::write(stage.join("load.csv"), "tick,t_s\n0,0\n1,0.001\n2,0.0").unwrap();
    std::fs::write(stage.join("robots.csv"), "tick,t_s,robot\n0,0,1\n0,0,2\n0,0,3\n1,0.001,1\n1,0.001,2\n1,0.001,3\n")
        .unwrap();
    let out = cli(&["run", "--domain", d.id(), "--out", tmp.join("new").to_str().unwrap()]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for part in [
        format!("domain {} is stale", d.id()),
        format!("launcher pid {pid}, started 2 min ago, run directory {}", dir.display()),
        "`cotransport clean` moves its staged recording".into(),
    ] {
        assert!(err.contains(&part), "{part:?} in {err}");
    }
    let listed: serde_json::Value = serde_json::from_slice(&cli(&["domains", "--json"]).stdout).unwrap();
    let entry = listed.as_array().unwrap().iter().find(|e| e["domain"] == d.id()).cloned().expect("listed");
    assert_eq!(entry["state"], "stale");
    assert_eq!(entry["recording"]["state"], "staged", "{entry}");
    assert_eq!(
        (entry["recording"]["first_tick"].as_u64(), entry["recording"]["last_tick"].as_u64()),
        (Some(0), Some(1))
    );
    let table = text(&cli(&["domains"]).stdout);
    assert!(table.contains("recording: ticks 0–1") && table.contains("staged in"), "{table}");
    let out = cli(&["clean", d.id()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(!stage.exists() && d.leftovers().is_empty(), "{}", text(&out.stdout));
    assert_eq!(series_ticks(&dir), (vec![0, 1], vec![0, 0, 0, 1, 1, 1]), "moved, cut back to the last whole tick");
    drop(guard);
}

#[test]
fn operating_system_errors_name_the_operation_and_the_path() {
    let (_t, tmp) = tmp();
    let file = tmp.join("a-file");
    std::fs::write(&file, "").unwrap();
    let out = cli(&["run", "--out", file.join("run").to_str().unwrap(), "--duration", "1"]);
    let err = text(&out.stderr);
    assert_ne!(out.status.code(), Some(0));
    assert!(err.contains(&format!("creating run directory {}", file.join("run").display())), "{err}");
    let out = cli(&["sim", "--out", file.join("sim").to_str().unwrap(), "--duration", "0.01"]);
    assert!(text(&out.stderr).contains(&format!("{}", file.join("sim").display())), "{}", text(&out.stderr));
}

// ---- Several users ----------------------------------------------------------------------

/// The unprivileged user the test runs as beside root.
const USER: &str = "cotransport-test";

/// A second unprivileged user: the one whose predictable names `USER` takes first.
const VICTIM: &str = "cotransport-test2";

/// The uid of `USER`, creating the user if it is missing (as root). `None` (with the reason
/// printed) when not root.
fn test_user() -> Option<u32> {
    named_user(USER)
}

/// The uid of `name`, creating the user if it is missing (as root). `None` (with the reason
/// printed) when not root.
fn named_user(name: &str) -> Option<u32> {
    if domain::uid() != 0 {
        eprintln!("skipped: running two users side by side needs root (to create `{name}` and run as it)");
        return None;
    }
    let id = || Command::new("id").args(["-u", name]).output().unwrap();
    if !id().status.success() {
        let made = Command::new("useradd")
            .args(["--system", "--no-create-home", "--shell", "/usr/sbin/nologin", name])
            .output()
            .unwrap();
        assert!(made.status.success(), "useradd {name}: {}", text(&made.stderr));
    }
    Some(text(&id().stdout).trim().parse().unwrap())
}

/// A directory that `uid` owns (mode 0700).
fn owned_dir(path: &Path, uid: u32) -> PathBuf {
    std::fs::create_dir_all(path).unwrap();
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: chown of a directory this test made.
    assert_eq!(unsafe { libc::chown(c.as_ptr(), uid, uid) }, 0);
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700)).unwrap();
    path.to_path_buf()
}

/// The binary, where the test user can run it (a copy when the build's directories are closed
/// to other users).
fn exe_for(uid: u32, scratch: &Path) -> PathBuf {
    let ok = Command::new("runuser").args(["-u", USER, "--", exe(), "--version"]).output().unwrap();
    if ok.status.success() {
        return PathBuf::from(exe());
    }
    let copy = owned_dir(&scratch.join("bin"), uid).join("cotransport");
    std::fs::copy(exe(), &copy).unwrap();
    copy
}

/// `cotransport ARGS` as the test user, with `env` added.
fn as_user(bin: &Path, env: &[(&str, &Path)], args: &[&str]) -> Command {
    as_named(USER, bin, env, args)
}

/// `cotransport ARGS` as user `name`, with `env` added.
fn as_named(name: &str, bin: &Path, env: &[(&str, &Path)], args: &[&str]) -> Command {
    let mut c = Command::new("runuser");
    c.args(["-u", name, "--", "env"]);
    for (k, v) in env {
        c.arg(format!("{k}={}", v.display()));
    }
    c.arg(bin).args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// A domain of the test user's: on drop its processes are killed by pid and its files (in the
/// user's root, in `/dev/shm`, staged) are removed, as root.
struct UserRun {
    domain: Domain,
    uid: u32,
    child: Option<std::process::Child>,
}

impl UserRun {
    fn root(&self) -> PathBuf {
        DomainsRoot::resolve(self.uid, None).path.join(self.domain.id())
    }
    fn shm(&self) -> Vec<PathBuf> {
        let prefix = self.domain.prefix();
        std::fs::read_dir(domain::SHM_DIR)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    }
    fn wait(&mut self) -> Output {
        self.child.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for UserRun {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for pid in processes_with(&format!("--domain {}", self.domain.id())) {
            signal(pid, libc::SIGKILL);
        }
        wait_no_processes(&self.domain, Duration::from_secs(5));
        let _ = std::fs::remove_dir_all(self.root());
        for p in self.shm() {
            let _ = std::fs::remove_file(p);
        }
        let _ = std::fs::remove_dir_all(format!("/dev/shm/cotransport-stage-{}/{}", self.uid, self.domain.id()));
    }
}

/// The ids in `cotransport domains --json`'s output.
fn listed(out: &Output) -> Vec<String> {
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().iter().map(|e| e["domain"].as_str().unwrap().to_string()).collect()
}

#[test]
fn two_users_run_side_by_side_and_keep_to_their_own_domains() {
    let Some(uid) = test_user() else { return };
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let scratch = owned_dir(&tmp.join("user"), uid);
    let bin = exe_for(uid, &tmp);
    // The user inherits root's XDG_RUNTIME_DIR (as `runuser` passes it on): not theirs, so
    // their domains go to /tmp/cotransport-<uid>.
    let roots_xdg = tmp.join("xdg");
    std::fs::create_dir(&roots_xdg).unwrap();
    let env = [("XDG_RUNTIME_DIR", roots_xdg.as_path())];
    let user_cmd = |args: &[&str]| as_user(&bin, &env, args).output().unwrap();
    // The simulator, as the user.
    let sim = user_cmd(&["sim", "--duration", "0.5", "--out", scratch.join("sim").to_str().unwrap(), "--quiet"]);
    assert!(sim.status.success(), "sim as {USER}: {}", text(&sim.stderr));

    // Root's run and the user's, side by side.
    let rd = domain("r");
    let (_rt, root_dir) = common::tmp();
    let root_run =
        Started::spawn(&rd, &["run", "--domain", rd.id(), "--out", root_dir.to_str().unwrap(), "--duration", "4"]);
    let mut ud = UserRun { domain: domain("u"), uid, child: None };
    let user_dir = scratch.join("run");
    ud.child = Some(
        as_user(
            &bin,
            &env,
            &["run", "--domain", ud.domain.id(), "--out", user_dir.to_str().unwrap(), "--duration", "4"],
        )
        .spawn()
        .unwrap(),
    );
    assert!(wait_for_tick(&rd, 500, Duration::from_secs(60)), "root's run never ticked");
    let t = std::time::Instant::now();
    while !ud.root().join("run.json").exists() {
        assert!(t.elapsed() < Duration::from_secs(60), "the user's run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Each sees its own domain only; the user's clean touches nothing of root's.
    let mine = listed(&cli(&["domains", "--json"]));
    assert!(mine.contains(&rd.id().to_string()) && !mine.contains(&ud.domain.id().to_string()), "root sees {mine:?}");
    let theirs = listed(&user_cmd(&["domains", "--json"]));
    assert!(
        theirs.contains(&ud.domain.id().to_string()) && !theirs.contains(&rd.id().to_string()),
        "{USER} sees {theirs:?}"
    );
    let cleaned = user_cmd(&["clean"]);
    assert!(cleaned.status.success(), "{}", text(&cleaned.stderr));
    assert!(rd.root().exists() && !rd.leftovers().is_empty(), "root's running domain is untouched");
    let out = root_run.wait();
    assert!(out.status.success(), "root's run: {}", text(&out.stderr));
    let uout = ud.wait();
    assert!(uout.status.success(), "{USER}'s run: {}", text(&uout.stderr));
    assert!(user_dir.join("summary.json").exists() && user_dir.join("recording.mcap").exists());
    assert_nothing_left(&rd);
    // The user's root: theirs, closed to others; their staging root went with their last run
    // (nothing of theirs is left in /dev/shm).
    use std::os::unix::fs::MetadataExt;
    let p = DomainsRoot::resolve(uid, None).path;
    let m = std::fs::metadata(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!((m.uid(), m.mode() & 0o777), (uid, 0o700), "{}", p.display());
    let stage_root = PathBuf::from(format!("/dev/shm/cotransport-stage-{uid}"));
    assert!(!stage_root.exists(), "{} is left after the user's last run", stage_root.display());

    // A user's stale domain: root's clean leaves it; the user's recovers it.
    let mut sd = UserRun { domain: domain("v"), uid, child: None };
    let stale_dir = scratch.join("stale");
    sd.child = Some(
        as_user(
            &bin,
            &env,
            &["run", "--domain", sd.domain.id(), "--out", stale_dir.to_str().unwrap(), "--duration", "10"],
        )
        .spawn()
        .unwrap(),
    );
    let t = std::time::Instant::now();
    while !stale_dir.join("processes/epoch").exists() || !stale_dir.join("logs/recorder.log").exists() {
        assert!(t.elapsed() < Duration::from_secs(60), "the user's second run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    let launcher = processes_with(&format!("run --domain {}", sd.domain.id()));
    for pid in &launcher {
        signal(*pid, libc::SIGKILL);
    }
    assert!(!launcher.is_empty());
    assert!(wait_no_processes(&sd.domain, Duration::from_secs(30)).is_empty());
    let before = sd.shm();
    assert!(!before.is_empty() && sd.root().exists(), "the user's stale domain left files");
    // Root may delete anything: its clean, told the user's domain, leaves it alone all the same.
    let root_clean = cli(&["clean", sd.domain.id()]);
    assert!(
        text(&root_clean.stdout).contains(&format!("no domain {} of yours", sd.domain.id())),
        "{}",
        text(&root_clean.stdout)
    );
    assert_eq!(sd.shm(), before, "root's clean leaves another user's shared memory alone");
    assert!(sd.root().exists());
    let theirs = listed(&user_cmd(&["domains", "--json"]));
    assert!(theirs.contains(&sd.domain.id().to_string()), "{theirs:?}");
    let cleaned = user_cmd(&["clean"]);
    assert!(
        text(&cleaned.stdout).contains(&format!("removing domain {}", sd.domain.id())),
        "{}",
        text(&cleaned.stdout)
    );
    assert!(sd.shm().is_empty() && !sd.root().exists(), "the user's clean removed it");
    assert!(stale_dir.join("load.csv").exists(), "its recording is in its run directory");
    drop(sd);
    drop(ud);
}

#[test]
fn a_domains_root_that_another_user_made_is_refused_by_name() {
    let Some(uid) = test_user() else { return };
    let (_t, tmp) = tmp();
    // The user's own runtime directory, in which root made `cotransport` first.
    let xdg = owned_dir(&tmp.join("x"), uid);
    std::fs::create_dir(xdg.join("cotransport")).unwrap();
    let bin = exe_for(uid, &tmp);
    let out = as_user(
        &bin,
        &[("XDG_RUNTIME_DIR", xdg.as_path())],
        &["run", "--duration", "1", "--out", "/nonexistent-not-used"],
    )
    .output()
    .unwrap();
    let err = text(&out.stderr);
    assert_ne!(out.status.code(), Some(0));
    assert!(
        err.contains(&format!("{} belongs to uid 0, not to you (uid {uid})", xdg.join("cotransport").display())),
        "{err}"
    );
}

/// Tries, as the test user, to read and to write each of `files` and to list each of `dirs` and
/// create a file in it; returns what it managed (nothing, when the run is closed to it).
fn what_the_user_reaches(files: &[PathBuf], dirs: &[PathBuf]) -> Vec<String> {
    const PROBE: &str = r#"for f; do
  case "$f" in
    dir:*) d=${f#dir:}
      ls "$d" >/dev/null 2>&1 && echo "listed $d"
      (: > "$d/intruder") 2>/dev/null && rm -f "$d/intruder" && echo "created a file in $d" ;;
    *) head -c1 "$f" >/dev/null 2>&1 && echo "read $f"
      (: >> "$f") 2>/dev/null && echo "opened for writing $f" ;;
  esac
done
echo probed"#;
    let mut c = Command::new("runuser");
    c.args(["-u", USER, "--", "sh", "-c", PROBE, "probe"]);
    c.args(files).args(dirs.iter().map(|d| format!("dir:{}", d.display())));
    let out = c.output().unwrap();
    let said = text(&out.stdout);
    assert!(said.trim_end().ends_with("probed"), "the probe did not run: {said} {}", text(&out.stderr));
    said.lines().filter(|l| *l != "probed").map(str::to_string).collect()
}

#[test]
fn another_user_can_neither_read_nor_write_a_running_domain() {
    let Some(uid) = test_user() else { return };
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let bin = exe_for(uid, &tmp);
    let rd = domain("cl");
    let (_rt, dir) = common::tmp();
    let run = Started::spawn(&rd, &["run", "--domain", rd.id(), "--out", dir.to_str().unwrap(), "--duration", "4"]);
    assert!(wait_for_tick(&rd, 1000, Duration::from_secs(60)), "the run never ticked");
    // Everything the run has while it runs: its shared memory (the services' segments and
    // connections, the status page, the wake page), its root and descriptor, its staging
    // directory and the bag, timing and series staged in it.
    let mut files: Vec<PathBuf> = std::fs::read_dir(domain::SHM_DIR)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&rd.prefix()))
        .map(|e| e.path())
        .collect();
    for page in [cotransport_runtime::status::PlantStatus::path(&rd), cotransport_runtime::wake::WakeBoard::path(&rd)] {
        assert!(files.contains(&page), "{} is among the run's objects", page.display());
    }
    let services = files.len();
    let stage = rd.stage_dir();
    let staged: Vec<PathBuf> = std::fs::read_dir(&stage).unwrap().flatten().map(|e| e.path()).collect();
    assert!(staged.iter().any(|p| p.extension().is_some_and(|x| x == "mcap")), "the bag is staged: {staged:?}");
    files.extend(staged);
    files.push(rd.root().join("run.json"));
    let dirs = [rd.root(), stage.clone(), domain::stage_root(), domain::DomainsRoot::current().path.clone()];
    let reached = what_the_user_reaches(&files, &dirs);
    assert!(reached.is_empty(), "{USER} reached a run of root's: {reached:#?}");
    eprintln!("{USER} read, wrote and listed none of {} shared-memory objects, {} staged files, the descriptor and {} directories", services, files.len() - services - 1, dirs.len());
    // Through the tools: the user's monitor and domains do not see root's domain.
    let monitor = as_user(&bin, &[], &["monitor", rd.id(), "--batch", "--last-only", "--wait", "1"]).output().unwrap();
    assert_ne!(monitor.status.code(), Some(0), "{USER}'s monitor attached: {}", text(&monitor.stdout));
    assert!(text(&monitor.stderr).contains("has no run descriptor"), "{}", text(&monitor.stderr));
    eprintln!("{USER}'s monitor: {}", text(&monitor.stderr).trim());
    // The run is unaffected: it completes whole, and leaves nothing.
    let out = run.wait();
    assert!(out.status.success(), "{}", text(&out.stderr));
    whole_series(&dir);
    assert_nothing_left(&rd);
}

/// Removes, as root, what the test planted (a symbolic link itself, never its target).
struct Planted(Vec<PathBuf>);

impl Drop for Planted {
    fn drop(&mut self) {
        for p in &self.0 {
            match std::fs::symlink_metadata(p) {
                Ok(m) if m.is_dir() => drop(std::fs::remove_dir_all(p)),
                Ok(_) => drop(std::fs::remove_file(p)),
                Err(_) => {}
            }
        }
    }
}

#[test]
fn names_another_user_made_first_are_refused_by_name_and_never_followed() {
    use std::os::unix::fs::MetadataExt;
    let (Some(attacker), Some(victim)) = (test_user(), named_user(VICTIM)) else { return };
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let bin = exe_for(victim, &tmp);
    // The attacker's directory, open to everyone: where a followed name would write.
    let trap = owned_dir(&tmp.join("trap"), attacker);
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&trap, std::fs::Permissions::from_mode(0o777)).unwrap();
    let scratch = owned_dir(&tmp.join("victim"), victim);
    let precious = scratch.join("precious");
    std::fs::write(&precious, b"the victim's own file").unwrap();
    let root = PathBuf::from(format!("/tmp/cotransport-{victim}"));
    let stage_root = PathBuf::from(format!("/dev/shm/cotransport-stage-{victim}"));
    let fixed = domain("pl");
    let page = cotransport_runtime::status::PlantStatus::path(&fixed);
    // What an earlier, killed run of this test may have left goes first; the rest at the end.
    drop(Planted(vec![root.clone(), stage_root.clone(), page.clone()]));
    let _planted = Planted(vec![root.clone(), stage_root.clone(), page.clone()]);
    // The attacker's commands, as the attacker.
    let attack = |script: &str| {
        let out = Command::new("runuser").args(["-u", USER, "--", "sh", "-c", script]).output().unwrap();
        assert!(out.status.success(), "{script}: {}", text(&out.stderr));
    };
    let as_root_remove = |p: &Path| drop(Planted(vec![p.to_path_buf()]));
    // The victim's XDG_RUNTIME_DIR is not theirs: their domains go to /tmp/cotransport-<uid>.
    let no_xdg = tmp.join("no-xdg");
    let victim_run = |n: usize, extra: &[&str]| {
        let out_dir = scratch.join(format!("run{n}"));
        let mut args = vec!["run", "--duration", "0.5", "--out", out_dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = as_named(VICTIM, &bin, &[("XDG_RUNTIME_DIR", no_xdg.as_path())], &args).output().unwrap();
        (out.status.code(), text(&out.stderr))
    };
    // Each root, made first as a link into the trap and as the attacker's own directory.
    let mut cases: Vec<(String, String, Vec<&str>, String)> = Vec::new();
    for (name, path) in [("the domains' root", &root), ("the staging root", &stage_root)] {
        let p = path.display();
        cases.push((
            format!("{name} as a symbolic link"),
            format!("ln -s {} {p}", trap.display()),
            vec![],
            format!("{p} is not a directory (a symbolic link or a file is there)"),
        ));
        cases.push((
            format!("{name} as the attacker's directory"),
            format!("mkdir -m 777 {p}"),
            vec![],
            format!("{p} belongs to uid {attacker}, not to you (uid {victim})"),
        ));
    }
    cases.push((
        "a domain's status page as a symbolic link to the victim's file".into(),
        format!("ln -s {} {}", precious.display(), page.display()),
        vec!["--domain", fixed.id()],
        format!("domain {} is used by another user (uid {attacker})", fixed.id()),
    ));
    for (n, (what, plant, extra, expected)) in cases.iter().enumerate() {
        attack(plant);
        let (code, err) = victim_run(n, extra);
        assert!(code.is_some_and(|c| c != 0) && err.contains(expected.as_str()), "{what}: exit {code:?}, {err}");
        eprintln!("{what}: exit {code:?}: {}", err.lines().last().unwrap_or(""));
        // Refused before anything started: not even the run directory was made.
        let out_dir = scratch.join(format!("run{n}"));
        assert!(!out_dir.exists(), "{what}: the run started before it was refused: {err}");
        let in_trap: Vec<_> = std::fs::read_dir(&trap).unwrap().flatten().map(|e| e.path()).collect();
        assert!(in_trap.is_empty(), "{what}: the victim wrote into the attacker's directory: {in_trap:?}");
        assert_eq!(std::fs::read(&precious).unwrap(), b"the victim's own file", "{what}");
        // Nothing of the refused run is left (read before the planted names go): no domain in
        // the victim's root (or in the attacker's directory there), nothing of theirs in /dev/shm.
        let left: Vec<_> = std::fs::read_dir(&root).into_iter().flatten().flatten().map(|e| e.path()).collect();
        assert!(left.is_empty(), "{what}: the refused run left {left:?}");
        let shm: Vec<_> = std::fs::read_dir(domain::SHM_DIR)
            .unwrap()
            .flatten()
            .filter(|e| e.metadata().is_ok_and(|m| m.uid() == victim))
            .map(|e| e.path())
            .collect();
        assert!(shm.is_empty(), "{what}: the refused run left {shm:?}");
        for p in [&root, &stage_root, &page] {
            if std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() == attacker) {
                as_root_remove(p);
            }
        }
    }
    // With nothing planted, the victim's run goes (the refusals were the names', not the user's).
    let (code, err) = victim_run(cases.len(), &[]);
    assert_eq!(code, Some(0), "{err}");
}
