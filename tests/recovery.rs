//! A silent controller keeps the grasp, and one that comes back resumes its law exactly
//! (docs/DESIGN.md, "Safe mode keeps the grasp" and "Exact recovery"), through real
//! processes: robot 2's controller paused 1.5 s at rest and mid-move, robots 1 and 2 paused
//! 1.5 s mid-move, robot 2's killed and restarted after 2 s. At rest the load ends where the fault-free run ends (the simulator's end, which
//! a fault-free real-time run equals) and every robot's force stays near its inward normal
//! for the whole run; mid-move too, the default safe mode (`comply`) keeping the grasp while
//! the others carry the held robot along.
//! No test here asserts a wall-clock time.

mod common;

use std::path::Path;

use common::*;
use serde_json::Value;

/// `cotransport sim paper-trapezoid` into `dir`: the fault-free end.
fn simulated(dir: &Path) -> Value {
    let out = std::process::Command::new(exe())
        .args(["sim", "paper-trapezoid", "--out", dir.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    json(&dir.join("summary.json"))
}

/// The paper's trapezoid through real processes with `extra` flags; asserts exit 0 and that
/// nothing is left; returns the summary.
fn faulted(tag: &str, dir: &Path, extra: &[&str]) -> Value {
    let _one = one_run_at_a_time();
    let d = domain(tag);
    let out = run(&d, dir, extra);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    json(&dir.join("summary.json"))
}

/// Distance between the final load positions of two summaries [m].
fn end_apart(a: &Value, b: &Value) -> f64 {
    let (p, q) = (&a["final_load_pose"], &b["final_load_pose"]);
    let d = |i: usize| p[i].as_f64().unwrap() - q[i].as_f64().unwrap();
    d(1).hypot(d(2))
}

/// Robot 2's safe-mode ticks from the series: (first, last, count).
fn safe_ticks(dir: &Path, robot: usize) -> Option<(u64, u64, usize)> {
    let t = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
    let (tick, r, safe) = (t.col("tick"), t.col("robot"), t.col("safe"));
    let ticks: Vec<u64> =
        (0..t.rows()).filter(|&i| r[i] as usize == robot && safe[i] == 1.0).map(|i| tick[i] as u64).collect();
    Some((*ticks.first()?, *ticks.last()?, ticks.len()))
}

/// The summary's incidents of `kind` for robot `robot`.
fn incidents(s: &Value, kind: &str, robot: u64) -> Vec<Value> {
    s["incidents"]
        .as_array()
        .expect("incidents in the summary")
        .iter()
        .filter(|i| i["kind"] == kind && i["robot"] == robot)
        .cloned()
        .collect()
}

/// The plant's own slip between ticks `from` and `to` [ms]: its stalls (the host's, which
/// pause simulated time, docs/DESIGN.md, "Stalls are the machine's") as the summary lists
/// them. A fault that lasts T of wall time lasts T minus this slip in the plant's ticks.
fn slip_ms(s: &Value, from: u64, to: u64) -> f64 {
    s["incidents"]
        .as_array()
        .expect("incidents in the summary")
        .iter()
        .filter(|i| i["kind"] == "plant-stall")
        .filter(|i| (from..=to).contains(&i["first_tick"].as_u64().unwrap()))
        .map(|i| i["duration_ms"].as_f64().unwrap())
        .sum()
}

fn report(what: &str, s: &Value, fault_free: &Value, dir: &Path) {
    eprintln!(
        "{what}: end {:.4} mm from the fault-free end, max contact angle {:.2}°, late {}, robot 2 in safe mode {:?}",
        end_apart(s, fault_free) * 1e3,
        s["max_contact_angle_deg"],
        s["late_commands"],
        safe_ticks(dir, 2)
    );
}

#[test]
fn a_controller_paused_at_rest_keeps_the_grasp_and_the_load_ends_where_it_would() {
    let (_s, sim_dir) = tmp();
    let fault_free = simulated(&sim_dir);
    let (_t, dir) = tmp();
    let s = faulted("ra", &dir, &["--fault", "stall:robot=2,at=5,for=1.5"]);
    report("paused 1.5 s at rest", &s, &fault_free, &dir);
    let (first, last, n) = safe_ticks(&dir, 2).expect("robot 2 went to safe mode while paused");
    // The 1.5 s of the pause are wall time: in the plant's ticks, the watchdog's 20 before safe
    // mode, the episode, and the plant's own slip meanwhile (on a VM whose host steals CPU, a
    // few hundred ms of it) cover it (to 0.1 s).
    let slip = slip_ms(&s, 5000, last);
    assert!(first > 5000 && last < 10_000, "safe mode {first}..{last} ({n} ticks)");
    assert!(n as f64 + 20.0 + slip > 1400.0, "safe mode {first}..{last} ({n} ticks, the plant slipped {slip:.0} ms)");
    assert!(end_apart(&s, &fault_free) < 1e-4, "ends within 0.1 mm of the fault-free end");
    // The episode and the re-entry: every robot's force within 10° of its inward normal.
    let angle = s["max_contact_angle_deg"].as_f64().unwrap();
    assert!(angle < 10.0, "max contact angle {angle}°");
    assert_eq!(s["recorder"]["missed"], 0);
    // The summary names what happened.
    assert_eq!(incidents(&s, "controller-stall", 2).len(), 1, "{}", s["incidents"]);
    assert_eq!(incidents(&s, "safe-mode", 2).len(), 1, "{}", s["incidents"]);
}

/// The goals of docs/DESIGN.md, "Safe mode keeps the grasp", for a run whose robots were lost
/// mid-move: every force within 10° of its inward normal and within 2 N of its set point, the
/// end within 1 mm of the fault-free end, the squeeze settled.
fn assert_grasp_kept(s: &Value, fault_free: &Value) {
    let angle = s["max_contact_angle_deg"].as_f64().unwrap();
    assert!(angle <= 10.0, "max contact angle {angle}°");
    let force = s["max_force_error_n"].as_f64().unwrap();
    assert!(force <= 2.0, "max force error {force} N");
    let apart = end_apart(s, fault_free);
    assert!(apart < 1e-3, "ends {:.3} mm from the fault-free end", apart * 1e3);
    assert!(s["final_squeeze_error_n"].as_f64().unwrap() < 1e-3, "{}", s["final_squeeze_error_n"]);
}

/// Robots `robots` paused 1.5 s from 1.5 s (mid-move) through real processes: each went to
/// safe mode and is named in the incidents, and the grasp held ([`assert_grasp_kept`]).
fn lost_mid_move(tag: &str, robots: &[u64]) {
    let (_s, sim_dir) = tmp();
    let fault_free = simulated(&sim_dir);
    let (_t, dir) = tmp();
    let faults: Vec<String> = robots.iter().map(|r| format!("stall:robot={r},at=1.5,for=1.5")).collect();
    let args: Vec<&str> = faults.iter().flat_map(|f| ["--fault", f.as_str()]).collect();
    let s = faulted(tag, &dir, &args);
    report(&format!("robots {robots:?} paused 1.5 s mid-move"), &s, &fault_free, &dir);
    for &robot in robots {
        assert!(safe_ticks(&dir, robot as usize).is_some(), "robot {robot} went to safe mode while paused");
        assert!(!incidents(&s, "controller-stall", robot).is_empty(), "{}", s["incidents"]);
    }
    assert_grasp_kept(&s, &fault_free);
}

/// The default safe mode (`comply`) keeps the held robot's squeeze, carries its share of its own
/// mass and lets the others carry it along (docs/DESIGN.md, "Safe mode keeps the grasp"): the
/// grasp holds mid-move (`hold-squeeze`, which holds the position at the loss, gives 128°, 27 N
/// and 1.1 mm).
#[test]
fn a_controller_paused_mid_move_keeps_the_grasp_and_the_load_ends_where_it_would() {
    lost_mid_move("rm", &[2]);
}

/// Robots 1 and 2 lost through the end of the motion (1.5 s to 3 s): robot 3 alone stops the
/// load, the worst of the simulator's grid.
#[test]
fn two_controllers_paused_mid_move_keep_the_grasp_and_the_load_ends_where_it_would() {
    lost_mid_move("r2", &[1, 2]);
}

#[test]
fn a_controller_killed_and_restarted_after_2_s_resumes_exactly() {
    let (_s, sim_dir) = tmp();
    let fault_free = simulated(&sim_dir);
    let (_t, dir) = tmp();
    let s = faulted("rk", &dir, &["--fault", "kill:robot=2,at=4.5", "--restart-backoff", "2"]);
    report("killed at rest, restarted after 2 s", &s, &fault_free, &dir);
    let f = &s["faults"][0];
    assert_eq!(f["restarts"], 1, "{f}");
    let (first, last, n) = safe_ticks(&dir, 2).expect("robot 2 in safe mode while its controller was dead");
    // A 2-s back-off of wall time: in the plant's ticks, less its own slip meanwhile.
    let slip = slip_ms(&s, first.saturating_sub(20), last);
    assert!(n as f64 + slip > 1500.0, "{n} ticks in safe mode (a 2 s back-off; the plant slipped {slip:.0} ms)");
    assert!(end_apart(&s, &fault_free) < 1e-4, "ends within 0.1 mm of the fault-free end");
    let angle = s["max_contact_angle_deg"].as_f64().unwrap();
    assert!(angle < 10.0, "max contact angle {angle}°");
    assert_eq!(incidents(&s, "restart", 2).len(), 1, "{}", s["incidents"]);
    assert_eq!(incidents(&s, "safe-mode", 2).len(), 1, "{}", s["incidents"]);
}
