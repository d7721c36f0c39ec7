//! A stall of the machine is never a controller's fault (docs/DESIGN.md, "Stalls are the
//! machine's"), through real processes: the plant process stopped 80 ms mid-move (what a host
//! stall of its vCPU looks like from inside), and the controllers' core taken away for 50 ms
//! by a thread above every process of the run (what the host not running that vCPU looks like
//! to the run). With the default `--overrun delay` no command is late and the series are the
//! simulator's, byte for byte; `--overrun catch-up` shows what the contract prevents.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;

/// `cotransport sim paper-trapezoid` into `dir`.
fn simulate(dir: &Path, extra: &[&str]) {
    let mut a = vec!["sim", "paper-trapezoid", "--out", dir.to_str().unwrap(), "--quiet"];
    a.extend_from_slice(extra);
    let out = std::process::Command::new(exe()).args(&a).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Waits until the run in `dir` is `seconds` past its epoch.
fn until_run_time(dir: &Path, seconds: f64) {
    let t0 = Instant::now();
    let epoch: u64 = loop {
        if let Some(e) = std::fs::read_to_string(dir.join("processes/epoch")).ok().and_then(|t| t.trim().parse().ok()) {
            break e;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the run never started");
        std::thread::sleep(Duration::from_millis(10));
    };
    let at = epoch + (seconds * 1e9) as u64;
    std::thread::sleep(Duration::from_nanos(at.saturating_sub(cotransport_runtime::monotonic_ns())));
}

fn same_file(a: &Path, b: &Path) -> bool {
    std::fs::read(a).unwrap() == std::fs::read(b).unwrap()
}

/// The plant's report's stall entries whose tick was moved by at least `ms`.
fn delays_of_at_least(dir: &Path, ms: f64) -> Vec<(u64, f64)> {
    let p = json(&dir.join("processes/plant.json"));
    p["plant"]["stalls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["tick"].as_u64().unwrap(), s["delay_ns"].as_f64().unwrap() / 1e6))
        .filter(|&(_, d)| d >= ms)
        .collect()
}

/// Runs the trapezoid for 6 s with `extra`, and at 2.1 s of the run calls `disturb(plant pid)`;
/// the summary, and the plant's tick just before the disturbance. (That tick is below 2100 when
/// the machine stalled the run before: each such stall slips the grid, by design.)
fn disturbed(tag: &str, dir: &Path, extra: &[&str], disturb: impl FnOnce(u32)) -> (serde_json::Value, u64) {
    let _one = one_run_at_a_time();
    let d = domain(tag);
    let mut a = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "6", "--quiet"];
    a.extend_from_slice(extra);
    let launcher = Started::spawn(&d, &a);
    until_run_time(dir, 2.1);
    let plant =
        processes_with(&format!("plant --expect-recorder --epoch-file {}", dir.join("processes/epoch").display()));
    assert_eq!(plant.len(), 1, "one plant process: {plant:?}");
    let tick = plant_tick(&d).expect("the plant's status page names its tick");
    disturb(plant[0]);
    let out = launcher.wait();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    (json(&dir.join("summary.json")), tick)
}

fn pause(pid: u32, ms: u64) {
    // SAFETY: signals this test's own plant process by pid.
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(ms));
    // SAFETY: as above.
    unsafe { libc::kill(pid as i32, libc::SIGCONT) };
}

#[test]
fn a_plant_paused_80_ms_mid_move_delays_ticks_and_changes_no_number() {
    let (_s, sim) = tmp();
    simulate(&sim, &["--duration", "6"]);
    let (_t, dir) = tmp();
    let (s, _) = disturbed("sp", &dir, &[], |pid| pause(pid, 80));
    assert_eq!(s["late_commands"], 0, "no command is charged to a controller");
    assert!(same_file(&dir.join("load.csv"), &sim.join("load.csv")), "load.csv is the simulator's");
    assert!(same_file(&dir.join("robots.csv"), &sim.join("robots.csv")), "robots.csv is the simulator's");
    // The pause delays the next tick by its length less what of it fell before that tick's
    // deadline: at least 80 ms less one period (the same rule as the core's stall below).
    let delayed = delays_of_at_least(&dir, 79.0);
    assert!(!delayed.is_empty(), "the plant's report names the delayed tick");
    eprintln!("ticks delayed by the pause: {delayed:?}");
}

#[test]
fn the_old_catch_up_makes_the_same_pause_a_controller_fault() {
    let (_t, dir) = tmp();
    let (s, _) = disturbed("sc", &dir, &["--overrun", "catch-up"], |pid| pause(pid, 80));
    let late = s["late_commands"].as_u64().unwrap();
    // 80 ticks run back to back, three robots sharing the plant's core: most of them late.
    assert!(late >= 100, "{late} late commands");
    assert!(delays_of_at_least(&dir, 1.0).is_empty(), "catch-up never moves a tick");
}

/// The host not running the controllers' vCPU, as the run sees it: a thread pinned to that
/// core above every process of the run (SCHED_FIFO 90) keeps it for `ms` — a bounded spin in
/// the test, standing in for the machine.
fn take_core(core: usize, ms: u64) {
    std::thread::spawn(move || {
        assert!(core_affinity::set_for_current(core_affinity::CoreId { id: core }));
        let p = libc::sched_param { sched_priority: 90 };
        // SAFETY: sets this thread's own policy.
        assert_eq!(unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) }, 0, "SCHED_FIFO refused");
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(ms) {
            std::hint::spin_loop();
        }
    })
    .join()
    .unwrap();
}

#[test]
fn a_stall_of_the_controllers_core_is_waited_for() {
    assert!(cotransport_runtime::rt::cores() >= 2, "this test needs two cores (controllers on the other one)");
    let (_s, sim) = tmp();
    simulate(&sim, &["--duration", "6"]);
    let (_t, dir) = tmp();
    // Plant on core 1, the three controllers on core 0: the plant itself never stalls here.
    let (s, at) = disturbed("sk", &dir, &["--plant-core", "1", "--controller-cores", "0"], |_| take_core(0, 50));
    assert_eq!(s["late_commands"], 0, "no command is charged to a controller");
    assert!(same_file(&dir.join("load.csv"), &sim.join("load.csv")), "load.csv is the simulator's");
    // The tick waits until the core is back (+ one period), the grid slipping by whole
    // periods: by the stall's length less what of it fell before that tick's deadline — when
    // the stall began after the controllers had answered, one period less (49 or 50 ms). The
    // stall begins at tick `at` (2.1 s of the run's wall time, fewer ticks if the machine
    // stalled the run before); a host stall elsewhere does not count.
    let delayed = delays_of_at_least(&dir, 49.0);
    assert!(
        delayed.iter().any(|&(k, _)| (at..at + 300).contains(&k)),
        "the plant waited for the core to come back from tick {at} on: {delayed:?}"
    );
    eprintln!("ticks delayed by the core's stall: {delayed:?}");
}

/// The main job under `stress-ng --cpu 2 --vm 1` for its whole run: stress-ng runs at normal
/// priority, below every process of the run, so what it leaves is the host's stalls, which the
/// grid absorbs — the series are the simulator's.
#[test]
fn the_main_job_under_load_is_the_simulator() {
    let (_s, sim) = tmp();
    simulate(&sim, &[]);
    let _one = one_run_at_a_time();
    let mut load = std::process::Command::new("stress-ng")
        .args(["--cpu", "2", "--vm", "1", "--timeout", "60s", "--quiet"])
        .spawn()
        .expect("stress-ng (./scripts/test installs it)");
    let d = domain("sl");
    let (_t, dir) = tmp();
    let out = run(&d, &dir, &["--quiet"]);
    let _ = load.kill();
    let _ = load.wait();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["late_commands"], 0, "{}", s["timing"]);
    assert!(same_file(&dir.join("load.csv"), &sim.join("load.csv")), "load.csv is the simulator's");
    assert!(same_file(&dir.join("robots.csv"), &sim.join("robots.csv")), "robots.csv is the simulator's");
}
