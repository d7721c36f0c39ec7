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
    let t = cotransport::record::Table::read(&dir.join("load.csv")).unwrap();
    let ticks_col = t.col("tick");
    assert!(ticks_col.iter().enumerate().all(|(i, &k)| k as usize == i), "consecutive ticks from 0");
    assert!(t.col("x").iter().chain(t.col("theta").iter()).all(|v| v.is_finite()), "the load's state stays finite");
    let mut telemetry = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("recording") && name.ends_with(".mcap") {
            let bytes = std::fs::read(e.path()).unwrap();
            assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "{name} has its summary (complete or repaired)");
            for m in mcap::MessageStream::new(&bytes).unwrap() {
                let m = m.unwrap();
                if m.channel.topic == "/plant/telemetry" {
                    let v: Value = serde_json::from_slice(&m.data).unwrap();
                    telemetry.insert(v["tick"].as_u64().unwrap());
                }
            }
        }
    }
    let n = telemetry.len() as u64;
    assert!(n >= ticks && n <= ticks + cut, "the recording has every tick's telemetry: {n} for {ticks}");
}

const WATCHDOG: i64 = 20;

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
    let robots = cotransport::record::Table::read(&dir.join("robots.csv")).unwrap();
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
    let recovered = tick(&f["recovered_tick"]);
    assert!(recovered >= injected + 300 && recovered <= injected + 400, "recovers as the stall ends: {f}");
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
        let robots = cotransport::record::Table::read(&dir.join("robots.csv")).unwrap();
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
    assert!(dir.join("recording.2.mcap").exists());
    // The loop did not notice: no robot ever went to safe mode.
    let robots = cotransport::record::Table::read(&dir.join("robots.csv")).unwrap();
    assert!(robots.col("safe").iter().all(|&v| v == 0.0));
    covers_every_tick(&dir, &s, 5000);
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

#[test]
fn the_domain_is_private_to_its_user() {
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
    let stage = Path::new("/dev/shm").join(format!("cotransport-run-{}", d.id()));
    if stage.exists() {
        assert_eq!(std::fs::metadata(&stage).unwrap().permissions().mode() & 0o077, 0);
    }
    assert!(started.wait().status.success());
    assert_nothing_left(&d);
}
