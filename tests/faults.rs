//! Fault injection through real processes: for each fault, the bound on detection (in ticks),
//! the bound on the load's error while the robot is lost, the run's completion (or, for the
//! plant, its clean end with exit code 3), a recording that covers every tick, and nothing
//! left behind.

mod common;

use std::path::Path;

use common::*;
use serde_json::Value;

/// The paper's trapezoid for `seconds` with `faults`, in a fresh domain; returns the exit code
/// and the summary.
fn faulty_run(tag: &str, dir: &Path, seconds: &str, extra: &[&str]) -> (Option<i32>, Value) {
    let _one = one_run_at_a_time();
    let d = domain(tag);
    let mut args = vec!["--duration", seconds];
    args.extend_from_slice(extra);
    let out = run(&d, dir, &args);
    assert_nothing_left(&d);
    let summary = json(&dir.join("summary.json"));
    eprintln!("{tag}: {}", summary["faults"]);
    (out.status.code(), summary)
}

fn the_fault(s: &Value) -> &Value {
    let f = s["faults"].as_array().expect("faults in the summary");
    assert_eq!(f.len(), 1);
    &f[0]
}

fn tick(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("a tick, got {v}"))
}

/// Every tick the plant ran is in the series and in the recording, and the MCAP files read.
fn covers_every_tick(dir: &Path, s: &Value, ticks: u64) {
    covers_every_tick_but(dir, s, ticks, 0)
}

/// The same, allowing `cut` more ticks in the recording than in the series (a plant killed in
/// the middle of a tick published its telemetry but not all its samples).
fn covers_every_tick_but(dir: &Path, s: &Value, ticks: u64, cut: u64) {
    let r = &s["recorder"];
    assert_eq!(r["ticks_run"], ticks, "{r}");
    assert_eq!(r["ticks_recorded"], ticks, "{r}");
    assert_eq!(r["missed"], 0, "{r}");
    let t = cotransport_record::summary::Table::read(&dir.join("load.csv")).unwrap();
    let ticks_col = t.col("tick");
    assert!(ticks_col.iter().enumerate().all(|(i, &k)| k as usize == i), "consecutive ticks from 0");
    assert!(t.col("x").iter().chain(t.col("theta").iter()).all(|v| v.is_finite()), "the load's state stays finite");
    let mut telemetry = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("recording") && name.ends_with(".mcap") {
            let bytes = std::fs::read(e.path()).unwrap();
            assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "{name} has its summary (complete or repaired)");
            telemetry.extend(telemetry_ticks(&e.path()));
        }
    }
    let n = telemetry.len() as u64;
    assert!(n >= ticks && n <= ticks + cut, "the recording has every tick's telemetry: {n} for {ticks}");
}

const WATCHDOG: i64 = 20;

/// The summary's incidents of `kind` (of robot `robot`, 1-based, or of no robot).
fn incidents<'a>(s: &'a Value, kind: &str, robot: Option<u64>) -> Vec<&'a Value> {
    s["incidents"]
        .as_array()
        .expect("incidents in the summary")
        .iter()
        .filter(|i| i["kind"] == kind && i["robot"].as_u64() == robot)
        .collect()
}

/// The summary's incidents of robots other than `robot`.
fn other_robots_incidents(s: &Value, robot: u64) -> Vec<&Value> {
    s["incidents"].as_array().unwrap().iter().filter(|i| i["robot"].as_u64().is_some_and(|r| r != robot)).collect()
}

/// The grid's slip of a real-time run, in ticks (what a stall of the machine took from a
/// wall-clock window of the run).
fn slip_ticks(s: &Value) -> i64 {
    (s["timing"]["slip_ms"].as_f64().expect("timing.slip_ms") / (s["period_s"].as_f64().unwrap() * 1e3)).ceil() as i64
}

#[test]
fn killed_controller_is_restarted_and_the_load_still_reaches_its_target() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("k", &dir, "7", &["--fault", "kill:robot=2,at=2.0"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    let injected = tick(&f["injected_tick"]);
    assert!(tick(&f["detected_tick"]) - injected <= 5, "detected within 5 ticks: {f}");
    assert!(tick(&f["safe_tick"]) - tick(&f["detected_tick"]) <= WATCHDOG + 2, "safe mode after the watchdog: {f}");
    assert_eq!(f["restarts"], 1);
    assert!(tick(&f["recovered_tick"]) - injected < 1000, "recovered within a second: {f}");
    assert!(f["peak_tracking_error_m"].as_f64().unwrap() < 0.1, "{f}");
    // The load reaches its target (the damping offset of 1.3 mm, as without the fault) and the
    // squeeze force converges again.
    assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3, "{}", s["final_tracking_error_m"]);
    assert!(s["final_squeeze_error_n"].as_f64().unwrap() < 1e-3, "{}", s["final_squeeze_error_n"]);
    // The incidents name it: the restart, the silence and the safe mode, all of robot 2.
    let restart = incidents(&s, "restart", Some(2));
    assert_eq!(restart.len(), 1, "{}", s["incidents"]);
    assert!(
        tick(&restart[0]["first_tick"]) >= injected
            && restart[0]["last_tick"].as_u64() >= restart[0]["first_tick"].as_u64()
    );
    let stall = incidents(&s, "controller-stall", Some(2));
    assert_eq!(stall.len(), 1, "{}", s["incidents"]);
    assert!(tick(&stall[0]["first_tick"]) - injected <= 5, "{}", s["incidents"]);
    assert!(tick(&stall[0]["last_tick"]) >= tick(&restart[0]["last_tick"]), "silent until the new one answers");
    assert_eq!(incidents(&s, "safe-mode", Some(2)).len(), 1, "{}", s["incidents"]);
    // A controller's death costs the controllers sharing its core a few ticks at most: the
    // kernel frees the dead process's locked memory (~26 MB) at its real-time priority on their
    // core (docs/RUNTIME.md, "When a controller goes quiet": 1–3 late commands each, measured before and
    // after the futex wake-up alike). Nothing else of the other robots may be an incident.
    for i in other_robots_incidents(&s, 2) {
        let first = tick(&i["first_tick"]);
        assert!(
            i["kind"] == "controller-stall"
                && first >= injected
                && first <= injected + 3
                && tick(&i["last_tick"]) - first < 5,
            "{}",
            s["incidents"]
        );
    }
    covers_every_tick(&dir, &s, 7000);
    let rep = json(&dir.join("processes/controller-2.json"));
    assert!(rep["controller"]["first_tick"].as_u64().unwrap() > 2000, "the report is the restarted one's");
}

#[test]
fn a_controller_lost_for_good_leaves_its_robot_holding_and_the_load_bounded() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("n", &dir, "6", &["--fault", "kill:robot=2,at=2.0", "--restart", "never"]);
    assert_eq!(code, Some(0), "the run completes");
    let f = the_fault(&s);
    assert!(f["recovered_tick"].is_null());
    assert_eq!(f["restarts"], 0);
    // Robot 2's drive holds where it was: the load stays within 0.25 m of its path's target
    // (measured 0.18 m; with `zero` or `damping` it drifts without bound).
    assert!(s["max_tracking_error_m"].as_f64().unwrap() < 0.25, "{}", s["max_tracking_error_m"]);
    covers_every_tick(&dir, &s, 6000);
    let robots = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
    let last = robots.rows() - 3;
    assert_eq!(robots.col("safe")[last + 1], 1.0, "robot 2 is in safe mode at the end");
}

#[test]
fn stalled_controller_is_detected_held_and_resumes_where_it_left() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("s", &dir, "6", &["--fault", "stall:robot=1,at=1.5,for=0.3"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    let injected = tick(&f["injected_tick"]);
    assert!(tick(&f["detected_tick"]) - injected <= 5, "{f}");
    assert!(tick(&f["safe_tick"]) - tick(&f["detected_tick"]) <= WATCHDOG + 2, "{f}");
    // The incidents name it: robot 1's controller was silent, and in safe mode meanwhile.
    let stall = incidents(&s, "controller-stall", Some(1));
    assert_eq!(stall.len(), 1, "{}", s["incidents"]);
    let (first, last) = (tick(&stall[0]["first_tick"]), tick(&stall[0]["last_tick"]));
    assert!(first - injected <= 5, "{}", s["incidents"]);
    // Silent for the 300 ms it was stopped, less what a stall of the machine took from them
    // (the plant's grid slips then: fewer ticks in the same wall time).
    assert!(last - first + 1 + slip_ticks(&s) >= 295, "{}; slip {} ticks", s["incidents"], slip_ticks(&s));
    let safe = incidents(&s, "safe-mode", Some(1));
    assert_eq!(safe.len(), 1, "{}", s["incidents"]);
    assert_eq!(tick(&safe[0]["first_tick"]), tick(&f["safe_tick"]));
    assert!(tick(&safe[0]["last_tick"]) <= last + 1, "out of safe mode at its first answer: {}", s["incidents"]);
    assert!(other_robots_incidents(&s, 1).is_empty(), "{}", s["incidents"]);
    // Recovers as the stall ends (in the plant's ticks, whatever the machine did meanwhile).
    let recovered = tick(&f["recovered_tick"]);
    assert!(recovered > last && recovered <= last + 20, "recovers as the stall ends: {f}; {}", s["incidents"]);
    assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3);
    covers_every_tick(&dir, &s, 6000);
}

#[test]
fn delayed_and_dropped_commands_are_counted_late() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("d", &dir, "5", &["--fault", "delay:robot=1,at=2,for=0.5,by=0.0015"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    assert!(tick(&f["detected_tick"]) - tick(&f["injected_tick"]) <= 3, "{f}");
    assert!(s["timing"]["late_per_robot"][0].as_u64().unwrap() >= 490, "every delayed answer is late: {}", s["timing"]);
    assert!(tick(&f["recovered_tick"]) <= 2510, "{f}");
    assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3);
    covers_every_tick(&dir, &s, 5000);

    let (_t2, dir2) = tmp();
    let (code, s) = faulty_run("p", &dir2, "5", &["--fault", "drop:robot=3,at=2,for=1,every=5"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    assert!(f["safe_tick"].is_null(), "one command in five missing never reaches the watchdog: {f}");
    let late = s["timing"]["late_per_robot"][2].as_u64().unwrap();
    assert!((200..400).contains(&late), "200 dropped commands, plus the machine's own late ones: {late}");
    assert!(s["max_force_error_n"].as_f64().unwrap() < 1.0, "the held command bridges a dropped one");
    covers_every_tick(&dir2, &s, 5000);
}

#[test]
fn garbage_commands_are_rejected_and_never_integrated() {
    for (tag, value) in [("g", "nan"), ("i", "-inf"), ("h", "huge")] {
        let (_t, dir) = tmp();
        let spec = format!("garbage:robot=3,at=2,for=0.005,value={value}");
        let (code, s) = faulty_run(tag, &dir, "4", &["--fault", &spec]);
        assert_eq!(code, Some(0), "{value}");
        let f = the_fault(&s);
        assert_eq!(tick(&f["detected_tick"]), tick(&f["injected_tick"]) + 1, "{value}: rejected at once: {f}");
        assert!(f["safe_tick"].is_null(), "{value}: 5 rejected commands stay within the watchdog");
        let robots = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
        let rejected = robots.col("rejected")[robots.rows() - 1];
        assert_eq!(rejected, 5.0, "{value}: five rejected");
        // Never integrated: no applied command and no state is anything but finite and bounded.
        assert!(robots.col("cmd_x").iter().all(|v| v.is_finite() && v.abs() < 500.0), "{value}");
        assert!(s["max_tracking_error_m"].as_f64().unwrap() < 0.05, "{value}: {}", s["max_tracking_error_m"]);
        covers_every_tick(&dir, &s, 4000);
    }
}

#[test]
fn a_clock_jump_is_invisible_to_the_plant_but_the_load_recovers() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("c", &dir, "6", &["--fault", "clock-jump:robot=1,at=2,by=0.3"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    assert!(f["detected_tick"].is_null(), "valid, on-time commands: nothing to detect: {f}");
    assert!(f["peak_force_error_n"].as_f64().unwrap() > 1.0, "but it disturbs the forces: {f}");
    assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3);
    covers_every_tick(&dir, &s, 6000);
}

#[test]
fn a_killed_recorder_is_restarted_and_nothing_is_lost() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("r", &dir, "5", &["--fault", "kill-recorder:at=2"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    assert!(tick(&f["detected_tick"]) - tick(&f["injected_tick"]) <= 20, "{f}");
    assert_eq!(f["restarts"], 1);
    assert_eq!(f["ticks_lost"], 0, "the services' history bridges the restart: {f}");
    assert_eq!(s["recorder"]["restarts"], 1);
    assert_eq!(incidents(&s, "recorder-restart", None).len(), 1, "{}", s["incidents"]);
    assert!(dir.join("recording.2.mcap").exists());
    // The loop did not notice: no robot ever went to safe mode.
    let robots = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
    assert!(robots.col("safe").iter().all(|&v| v == 0.0));
    covers_every_tick(&dir, &s, 5000);
    // The restarted recorder wrote the series itself, from both parts (the killed one's
    // repaired first): no error in its log, none left to the launcher's rescue.
    let log = std::fs::read_to_string(dir.join("logs/recorder.log")).unwrap();
    assert!(!log.contains("error"), "the recorder's log: {log}");
    let cpu = &s["timing"]["recorder_cpu"];
    assert!(cpu["series_after_run_ms"].as_f64().unwrap() > 0.0, "the last recorder's work is counted: {cpu}");
}

/// The bag split into 1-MiB files (docs/RECORDING.md, "Split files") and its recorder killed
/// mid-run: each recorder's files follow each other, the restarted one's after the killed one's
/// (its last file repaired), and the whole bag, read by readers no one here wrote, holds every tick.
#[test]
fn a_split_bag_with_a_killed_recorder_holds_every_tick_in_order() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("rs", &dir, "5", &["--fault", "kill-recorder:at=2", "--bag-split", "1"]);
    assert_eq!(code, Some(0));
    assert_eq!(s["recorder"]["restarts"], 1);
    let names: Vec<String> = cotransport_record::bag::bag_files(&dir)
        .unwrap()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let parts: Vec<(u32, u32)> = names.iter().map(|n| cotransport_record::bag::part_of(n).unwrap()).collect();
    assert!(parts.contains(&(1, 2)) && parts.contains(&(2, 2)), "both recorders split: {names:?}");
    for w in parts.windows(2) {
        let next = if w[1].0 == w[0].0 { (w[0].0, w[0].1 + 1) } else { (w[0].0 + 1, 1) };
        assert_eq!(w[1], next, "no file missing: {names:?}");
    }
    covers_every_tick(&dir, &s, 5000);
    let judged = judge_bag(&dir, 3);
    assert!(judged["topics"]["/plant/telemetry"].as_u64().unwrap() >= 5000, "{judged}");
}

#[test]
fn a_dead_plant_ends_the_run_cleanly_with_exit_code_3() {
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("q", &dir, "6", &["--fault", "kill-plant:at=2"]);
    assert_eq!(code, Some(3));
    let f = the_fault(&s);
    assert!(tick(&f["detected_tick"]) - tick(&f["injected_tick"]) <= 20, "the launcher sees it at once: {f}");
    let ran = s["recorder"]["ticks_run"].as_u64().unwrap();
    assert!((1990..=2010).contains(&ran), "{ran}");
    covers_every_tick_but(&dir, &s, ran, 1);
    for r in 1..=3 {
        let log = std::fs::read_to_string(dir.join(format!("logs/controller-{r}.log"))).unwrap();
        assert!(log.contains("the plant is gone"), "controller {r} noticed: {log}");
    }
}

/// The figures of merit: what the timing contract makes equal to the simulator's.
const FIGURES: [&str; 12] = [
    "ticks",
    "late_commands",
    "final_load_pose",
    "final_desired_pose",
    "max_tracking_error_m",
    "final_tracking_error_m",
    "rms_tracking_error_m",
    "max_path_deviation_m",
    "max_contact_angle_deg",
    "max_force_error_n",
    "final_force_error_n",
    "max_squeeze_error_n",
];

/// `cotransport sim` of the paper's trapezoid for `seconds`: its summary.
fn simulated(seconds: &str) -> Value {
    let (_t, dir) = tmp();
    let o = std::process::Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", seconds, "--quiet", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    json(&dir.join("summary.json"))
}

/// The figures of merit of `s` are `sim`'s, exactly.
fn assert_figures_equal(s: &Value, sim: &Value) {
    for k in FIGURES {
        assert_eq!(s[k], sim[k], "{k}: real time {} vs simulator {}", s[k], sim[k]);
    }
}

#[test]
fn a_stalled_plant_is_the_machines_stall_and_changes_no_number() {
    // What a host stall looks like to the plant: the launcher stops it for 80 ms mid-move.
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("t", &dir, "4", &["--fault", "stall-plant:at=2,for=0.08"]);
    assert_eq!(code, Some(0), "a run with incidents completes with 0");
    let f = the_fault(&s);
    assert_eq!(f["kind"], "stall-plant");
    assert!(f["robot"].is_null());
    let injected = tick(&f["injected_tick"]);
    assert!((0..=2).contains(&(tick(&f["detected_tick"]) - injected)), "the plant sees its own late wake-up: {f}");
    assert!(tick(&f["recovered_tick"]) > tick(&f["detected_tick"]), "{f}");
    assert!(f["safe_tick"].is_null(), "no robot in safe mode: {f}");
    // No late command is charged to any robot: each had its period in CPU time.
    assert_eq!(s["late_commands"], 0, "{}", s["timing"]["late_per_robot"]);
    assert!(s["timing"]["late_per_robot"].as_array().unwrap().iter().all(|l| l == 0));
    // `plant_stalls` reports it, and the incidents name it (and nothing of any robot).
    let stalls = &s["timing"]["plant_stalls"];
    assert!(stalls["count"].as_u64().unwrap() >= 1, "{stalls}");
    assert!(stalls["ticks"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t[0].as_i64().is_some_and(|k| k - injected <= 2 && k >= injected)));
    let plant = incidents(&s, "plant-stall", None);
    let this = plant
        .iter()
        .find(|i| tick(&i["first_tick"]) <= injected + 2 && tick(&i["last_tick"]) >= injected)
        .unwrap_or_else(|| panic!("a plant-stall incident at tick {injected}: {}", s["incidents"]));
    // At least the pause (less the part of a period it may have overlapped a sleep with).
    assert!(this["duration_ms"].as_f64().unwrap() >= 40.0, "{this}");
    assert!(stalls["longest_ms"].as_f64().unwrap() >= this["duration_ms"].as_f64().unwrap());
    let robots: Vec<&Value> = s["incidents"].as_array().unwrap().iter().filter(|i| !i["robot"].is_null()).collect();
    assert!(robots.is_empty(), "no safe mode, no controller stall: {robots:?}");
    assert!(s["timing"]["real_time_factor"].as_f64().unwrap() > 1.0, "the pause made the run longer than real time");
    // The figures of merit are the simulator's, exactly: the timing contract delays the
    // ticks, it does not change them.
    assert_figures_equal(&s, &simulated("4"));
    covers_every_tick(&dir, &s, 4000);
}

#[test]
fn a_plant_paused_past_every_timeout_is_waited_for() {
    // 3.5 s: beyond the controllers' --plant-timeout (0.5 s) and the recorder's (3 s). Both
    // see the plant's process alive and wait; the run goes on as if nothing happened.
    let (_t, dir) = tmp();
    let (code, s) = faulty_run("w", &dir, "4", &["--fault", "stall-plant:at=2,for=3.5"]);
    assert_eq!(code, Some(0));
    assert_eq!(s["late_commands"], 0);
    assert_eq!(
        incidents(&s, "plant-stall", None).len(),
        s["incidents"].as_array().unwrap().len(),
        "{}",
        s["incidents"]
    );
    assert!(s["timing"]["plant_stalls"]["longest_ms"].as_f64().unwrap() >= 3000.0, "{}", s["timing"]["plant_stalls"]);
    assert_eq!(s["recorder"]["restarts"], 0);
    assert_figures_equal(&s, &simulated("4"));
    covers_every_tick(&dir, &s, 4000);
}

#[test]
fn a_stall_plant_fault_is_checked_before_anything_starts() {
    for (spec, extra, needle) in [
        ("stall-plant:robot=1,at=1,for=0.05", None, "stall-plant takes no robot"),
        ("stall-plant:at=1", None, "stall-plant needs duration_s"),
        ("stall-plant:at=1,for=-0.1", None, "duration_s must be positive"),
        ("stall-plant:at=1,for=0.05,every=3", None, "stall-plant does not take every"),
        ("stall-plant:at=99,for=0.05", None, "must lie within the run"),
        // A controller over Zenoh goes by the timeout (one on this host sees the plant alive).
        ("stall-plant:at=1,for=0.5", Some("--zenoh-robots=3"), "not shorter than --plant-timeout"),
    ] {
        let d = domain("v");
        let (_t, dir) = tmp();
        let mut args = vec!["--duration", "2", "--fault", spec];
        args.extend(extra);
        let out = run(&d, &dir.join("run"), &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{spec}: {err}");
        assert!(err.contains(needle), "{spec}: {err}");
        assert!(!dir.join("run").exists(), "{spec}: nothing started");
        assert_nothing_left(&d);
    }
    // The same in a scenario file, located.
    let text = cotransport_scenario::builtin::get("paper-trapezoid").unwrap().to_string()
        + "\n[[fault]]\nkind = \"stall-plant\"\nat_s = 2.0\nduration_s = 0.08\n";
    let s = cotransport_scenario::Scenario::parse(&text, "stalls.toml", "stalls").unwrap();
    assert_eq!(s.faults[0], cotransport_scenario::faults::Fault::StallPlant { at_s: 2.0, duration_s: 0.08 });
    let bad = text.replace("duration_s = 0.08\n", "robot = 2\n");
    let e = cotransport_scenario::Scenario::parse(&bad, "stalls.toml", "stalls").unwrap_err().to_string();
    assert!(e.contains("stalls.toml") && e.contains("stall-plant takes no robot"), "{e}");
}

#[test]
fn the_domain_is_private_to_its_user() {
    let _one = one_run_at_a_time();
    let (_t, dir) = tmp();
    let d = domain("u");
    let started = Started::spawn(&d, &["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "3"]);
    let t0 = std::time::Instant::now();
    while d.leftovers().len() < 10 && t0.elapsed() < std::time::Duration::from_secs(10) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    use std::os::unix::fs::PermissionsExt;
    let files = d.leftovers();
    assert!(files.len() >= 10, "{files:?}");
    for f in files {
        let mode = std::fs::metadata(&f).unwrap().permissions().mode();
        assert_eq!(mode & 0o022, 0, "{} is writable by others ({mode:o})", f.display());
    }
    for private in [d.stage_dir(), cotransport_runtime::domain::stage_root(), d.root().parent().unwrap().to_path_buf()]
    {
        if private.exists() {
            assert_eq!(std::fs::metadata(&private).unwrap().permissions().mode() & 0o077, 0, "{}", private.display());
        }
    }
    assert!(started.wait().status.success());
    assert_nothing_left(&d);
}

/// A run into a directory an earlier run used starts clean: the earlier run's epoch (which
/// timed the new run's faults from the old start), its process reports and its later bag parts
/// are gone before the new run begins, so the fault lands where it was asked for.
#[test]
fn a_reused_run_directory_keeps_nothing_of_the_earlier_run() {
    let (_t, dir) = tmp();
    std::fs::create_dir_all(dir.join("processes")).unwrap();
    std::fs::write(dir.join("run.json"), "{}").unwrap();
    // An epoch of long ago, a controller report of a robot this run does not have, a stray part.
    std::fs::write(dir.join("processes/epoch"), "1000").unwrap();
    std::fs::write(dir.join("processes/controller-9.json"), "{}").unwrap();
    std::fs::write(dir.join("recording.2.mcap"), "an earlier run's part").unwrap();
    std::fs::write(dir.join("notes.txt"), "the user's own").unwrap();
    let (code, s) = faulty_run("u", &dir, "3", &["--fault", "stall:robot=2,at=1.5,for=0.3"]);
    assert_eq!(code, Some(0));
    let f = the_fault(&s);
    let injected = tick(&f["injected_tick"]);
    assert!((1495..=1510).contains(&injected), "the stall was injected at tick {injected}, not 1 500: {f}");
    assert!(!dir.join("processes/controller-9.json").exists() && !dir.join("recording.2.mcap").exists());
    assert!(dir.join("notes.txt").exists(), "files a run does not write stay");
    covers_every_tick(&dir, &s, 3000);
}
