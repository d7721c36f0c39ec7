//! `cotransport replay`: a run's recorded samples through a law, open loop, against the commands
//! its controllers sent (docs/RECORDING.md, "Replay"). Identical with the run's own scenario, a
//! first differing tick with `kf` changed, for a simulated run, a real-time run (with a late
//! command or none: the controller's output is compared, not the plant's) and a run whose
//! controller was killed and restarted.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::*;

fn replay(dir: &Path, extra: &[&str]) -> Output {
    let mut c = Command::new(exe());
    c.arg("replay").arg(dir).args(extra);
    c.output().expect("cotransport replay")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The shipped trapezoid with the integral force gain `kf` changed from 5.0.
fn with_kf(dir: &Path, kf: &str) -> String {
    let text = cotransport_scenario::builtin::get("paper-trapezoid").unwrap();
    assert!(text.contains("kf = 5.0"), "the shipped trapezoid's kf moved");
    let file = dir.join(format!("kf-{kf}.toml"));
    std::fs::write(&file, text.replace("kf = 5.0", &format!("kf = {kf}"))).unwrap();
    file.display().to_string()
}

/// Identical with the run's scenario; with `kf` changed, the first difference is the first
/// command after the force law has seen a force (samples 0 and 1 carry none), exit 1.
fn check_identical_then_kf(dir: &Path, tmp: &Path) -> serde_json::Value {
    let same = replay(dir, &["--json"]);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    let r: serde_json::Value = serde_json::from_slice(&same.stdout).unwrap();
    assert!(r["first_difference"].is_null(), "{r}");
    let human = replay(dir, &[]);
    assert!(String::from_utf8_lossy(&human.stdout).starts_with("identical: "), "{}", text(&human));

    let changed = replay(dir, &["--scenario", &with_kf(tmp, "2.5"), "--json"]);
    assert_eq!(changed.status.code(), Some(1), "{}", text(&changed));
    let d: serde_json::Value = serde_json::from_slice(&changed.stdout).unwrap();
    let first = &d["first_difference"];
    // Robot order within a tick: robot 1 first. The integrator z starts at 0 and its output
    // k_f·z differs only once z ≠ 0, i.e. from the answer to the first sample that carries a
    // force error; samples 0 and 1 carry f = 0 but z integrates −f_sd from sample 0 on.
    let tick = first["tick"].as_u64().unwrap();
    assert!(tick <= 2, "first difference at tick {tick}: {d}");
    assert_eq!(first["robot"], 1, "{d}");
    assert!(d["largest_difference"]["force_n"].as_f64().unwrap() > 0.0, "{d}");
    let human = replay(dir, &["--scenario", &with_kf(tmp, "2.5")]);
    assert!(
        String::from_utf8_lossy(&human.stdout).starts_with(&format!("first difference at tick {tick}, robot 1")),
        "{}",
        text(&human)
    );
    r
}

#[test]
fn a_simulated_run_replays_identically_and_a_changed_gain_differs() {
    let (_t, tmp) = tmp();
    let dir = tmp.join("sim");
    let out = Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", "2", "--robots", "4", "--quiet", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let r = check_identical_then_kf(&dir, &tmp);
    // Every robot answers every tick in the simulator: 4 robots × 2000 ticks.
    assert_eq!(r["compared"], 4 * 2000, "{r}");
}

#[test]
fn a_real_time_run_replays_identically_and_a_changed_gain_differs() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let dir = tmp.join("rt");
    let d = domain("p");
    let out = run(&d, &dir, &["--duration", "2"]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let r = check_identical_then_kf(&dir, &tmp);
    let s = json(&dir.join("summary.json"));
    // Every command the controllers sent was recorded and replayed (late ones included).
    assert!(r["compared"].as_u64().unwrap() >= 3 * 1990, "{r} {}", s["late_commands"]);
}

#[test]
fn a_run_with_a_restarted_controller_replays_identically() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let dir = tmp.join("restart");
    let d = domain("q");
    let out = run(&d, &dir, &["--duration", "3", "--fault", "kill:robot=2,at=1.5", "--restart-backoff", "0.2"]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["faults"][0]["restarts"], 1, "{}", s["faults"]);
    let o = replay(&dir, &["--json"]);
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!(r["restarts"], 1, "{r}");
}

#[test]
fn a_directory_without_a_recording_is_bad_input() {
    let (_t, tmp) = tmp();
    let o = replay(&tmp, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("run.json"), "{}", text(&o));
}
