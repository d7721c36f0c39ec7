//! The latency harness itself: its budget verdict and exit status on synthetic runs, the shape
//! of bench.json, and one real (short) suite.

mod common;

use std::path::Path;
use std::process::Command;

use common::{exe, json, tmp};

/// A run directory with a synthetic timing.csv: `slow_every` ticks in `n` take 1.5 ms.
fn synthetic_run(dir: &Path, n: u64, slow_every: u64, late_at: Option<u64>) {
    std::fs::create_dir_all(dir).unwrap();
    let s = Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", "1", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(s.status.success());
    let mut csv = String::from(cotransport_record::timing::TIMING_HEADER);
    csv.push('\n');
    for k in 0..n {
        let rt = if slow_every > 0 && k % slow_every == 0 { 1_460_000 } else { 60_000 };
        let late = u32::from(late_at == Some(k));
        csv.push_str(&format!("{k},30000,10000,{rt},25000,{late}\n"));
    }
    std::fs::write(dir.join("timing.csv"), csv).unwrap();
}

fn budget(run: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = vec!["bench", "budget", "--run", run.to_str().unwrap(), "--out", out.to_str().unwrap()];
    a.extend_from_slice(extra);
    Command::new(exe()).args(&a).output().unwrap()
}

#[test]
fn budget_verdict_gates_with_the_exit_status() {
    let (_t, dir) = tmp();
    // 0.2 % of the ticks over a 1 ms period: p99.9 broken, exit 1.
    synthetic_run(&dir.join("slow"), 10_000, 500, None);
    let o = budget(&dir.join("slow"), &dir.join("b1"), &[]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("FAIL") && out.contains("exceeds the budget of 1000.0 µs"), "{out}");
    let report = json(&dir.join("b1/bench.json"));
    let v = &report["suites"]["budget"]["verdict"];
    assert_eq!(v["pass"], false);
    assert_eq!(v["ticks_over_budget"], 20); // ticks 0, 500, …, 9500
    assert!(report["budget_broken"].as_bool().unwrap());
    for key in ["kernel_release", "cpu_model", "cores", "preemption", "sched_fifo"] {
        assert!(!report["machine"][key].is_null(), "machine.{key} missing: {}", report["machine"]);
    }
    assert!(dir.join("b1/budget.png").exists());
    // Within budget: exit 0; a late command breaks it only with --fail-on-late.
    synthetic_run(&dir.join("ok"), 10_000, 0, Some(42));
    let o = budget(&dir.join("ok"), &dir.join("b2"), &[]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let o = budget(&dir.join("ok"), &dir.join("b3"), &["--fail-on-late"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 late commands"));
    // A tighter budget than the period.
    let o = budget(&dir.join("ok"), &dir.join("b4"), &["--budget-us", "50"]);
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn jitter_suite_measures_the_timer_the_plant_and_cyclictest_side_by_side() {
    let (_t, dir) = tmp();
    let o = Command::new(exe()).args(["bench", "jitter", "--quick", "--out", dir.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = json(&dir.join("bench.json"));
    let rows = report["suites"]["jitter"]["rows"].as_array().unwrap();
    assert_eq!(rows[0]["name"], "bare timer loop (baseline)");
    assert!(rows[0]["ratio_p99"].is_null());
    let plant = rows.iter().find(|r| r["name"].as_str().unwrap().starts_with("plant loop")).unwrap();
    assert_eq!(plant["percentiles"]["count"], 5000);
    assert!(plant["ratio_p99"].as_f64().unwrap() > 0.0);
    assert_eq!(rows[0]["percentiles"]["count"].as_u64().unwrap(), 5000);
    assert!(report["suites"]["jitter"]["goal"]["met"].is_boolean());
    let installed = report["suites"]["jitter"]["cyclictest_installed"].as_bool().unwrap();
    assert_eq!(installed, rows.iter().any(|r| r["name"] == "cyclictest"));
    assert!(dir.join("jitter.hlog").exists() && dir.join("jitter.png").exists());
    let log = std::fs::read(dir.join("jitter.hlog")).unwrap();
    let back = cotransport_runtime::stats::read_interval_log(&log).unwrap();
    assert_eq!(back.len(), rows.len());
}

/// The skew transform of a controller's local clock, read back from a real run: robot 1's
/// process evaluated its trajectory at `t_local = (1 + drift) t_k + offset` for every sample,
/// the other robots at `t_k`.
#[test]
fn controllers_apply_the_skew_transform_of_their_clock() {
    let (_t, dir) = tmp();
    let d = common::domain("k");
    let out = common::run(&d, &dir, &["--duration", "1", "--skew", "robot=1,offset=0.4,drift_ppm=1000"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    common::assert_nothing_left(&d);
    let t = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
    let (ts, robot, local) = (t.col("t_s"), t.col("robot"), t.col("t_local_s"));
    let mut checked = 0;
    for r in 0..t.rows() {
        let expect = if robot[r] == 1.0 { (1.0 + 1000e-6) * ts[r] + 0.4 } else { ts[r] };
        assert_eq!(local[r], expect, "row {r}: robot {} at t = {}", robot[r], ts[r]);
        checked += 1;
    }
    assert_eq!(checked, 3000);
}

/// `bench endurance` for its shortest length, one minute: the per-minute row is the run's own
/// ticks (60 000, from its timing.csv), every process of the run was sampled at the start and
/// the end, every tick run was recorded, the plot is drawn. (The hour itself is
/// docs/BENCHMARKS.md's, "An hour under load".)
#[test]
fn endurance_samples_every_process_and_reports_each_minute() {
    let _one = common::one_run_at_a_time();
    let (_t, dir) = tmp();
    let o = Command::new(exe())
        .args(["bench", "endurance", "--minutes", "1", "--quiet", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = json(&dir.join("bench.json"))["suites"]["endurance"].clone();
    let minutes = e["per_minute"].as_array().unwrap();
    assert_eq!(minutes.len(), 1, "{e}");
    assert_eq!(minutes[0]["ticks"], 60_000, "{e}");
    assert_eq!((e["ticks_run"].clone(), e["missed"].clone()), (60_000.into(), 0.into()), "{e}");
    let sampled: Vec<&str> = e["memory"].as_array().unwrap().iter().map(|m| m["process"].as_str().unwrap()).collect();
    for p in ["launcher", "plant", "recorder", "controller-1", "controller-2", "controller-3"] {
        assert!(sampled.contains(&p), "{p} was not sampled: {sampled:?}");
    }
    assert!(e["memory"].as_array().unwrap().iter().all(|m| m["rss_kb_end"].as_u64().is_some_and(|kb| kb > 0)), "{e}");
    let stalls: u64 = minutes.iter().map(|m| m["host_stalls"].as_u64().unwrap()).sum();
    assert_eq!(e["host_stalls"], stalls, "{e}");
    assert!(dir.join("endurance.png").exists());
}
