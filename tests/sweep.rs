//! `cotransport sweep`: the cartesian product of swept scenario keys, in the simulator (in
//! parallel) and through real processes (`--rt`).

mod common;

use std::process::Command;

use common::{exe, json, tmp};
use serde_json::Value;

fn csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

/// The asynchronous-start sweep of the issue: 11 rows, and the rows at 0.4 s and 1.0 s are the
/// shipped asynchronous cases, figure for figure.
#[test]
fn a_sweep_of_robot_1s_offset_has_the_shipped_asynchronous_cases_among_its_rows() {
    let (_t, dir) = tmp();
    let out = dir.join("sweep");
    let o = Command::new(exe())
        .args(["sweep", "paper-trapezoid", "--set", "skew.1.offset_s=0:1:0.1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, rows) = csv(&out.join("sweep.csv"));
    assert_eq!(header[0], "skew.1.offset_s");
    assert_eq!(rows.len(), 11);
    let offsets: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(offsets, ["0.0", "0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "0.7", "0.8", "0.9", "1.0"]);
    let sweep = json(&out.join("sweep.json"));
    let columns: Vec<&str> = sweep["columns"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    for (row, case) in [(4, "paper-trapezoid-async-0.4"), (10, "paper-trapezoid-async-1.0")] {
        let sim = Command::new(exe()).args(["sim", case, "--json", "--out"]).arg(dir.join(case)).output().unwrap();
        assert!(sim.status.success());
        let summary: Value = serde_json::from_slice(&sim.stdout).unwrap();
        let cells = sweep["rows"][row].as_array().unwrap();
        let mut compared = 0;
        for (key, v) in summary.as_object().unwrap() {
            if key == "scenario" || !v.is_number() {
                continue;
            }
            let at = columns.iter().position(|c| c == key).unwrap_or_else(|| panic!("no column {key}"));
            assert_eq!(&cells[at], v, "{case}: {key}");
            compared += 1;
        }
        assert!(compared >= 10, "{case}: only {compared} figures compared");
    }
    // One plot per figure of merit against the key, and the markdown table.
    assert!(out.join("max_force_error_n-vs-skew_1_offset_s.png").exists());
    assert!(out.join("max_contact_angle_deg-vs-skew_1_offset_s.png").exists());
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| 0.") || l.starts_with("| 1.")).count(), 11);
}

/// Two keys and two seeds: the product, every row's scenario written and valid.
#[test]
fn two_keys_and_seeds_make_their_product() {
    let (_t, dir) = tmp();
    let out = dir.join("sweep");
    let o = Command::new(exe())
        .args(["sweep", "paper-trapezoid", "--set", "gains.kf=2,5,8", "--set", "sensor.noise_std_n=0,0.05"])
        .args(["--set", "duration_s=2", "--seeds", "2", "--jobs", "3", "-q", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, rows) = csv(&out.join("sweep.csv"));
    assert_eq!(&header[..4], ["gains.kf", "sensor.noise_std_n", "duration_s", "seed"]);
    assert_eq!(rows.len(), 3 * 2 * 2);
    assert_eq!(std::fs::read_dir(out.join("scenarios")).unwrap().count(), 12);
    let ticks = header.iter().position(|c| c == "ticks").unwrap();
    assert!(rows.iter().all(|r| r[ticks] == "2000"));
    // With noise the two seeds differ; without it they are the same run.
    let f = header.iter().position(|c| c == "max_force_error_n").unwrap();
    let at = |kf: &str, noise: &str, seed: &str| {
        rows.iter().find(|r| r[0] == kf && r[1] == noise && r[3] == seed).unwrap()[f].clone()
    };
    assert_eq!(at("5", "0", "1"), at("5", "0", "2"));
    assert_ne!(at("5", "0.05", "1"), at("5", "0.05", "2"));
}

/// A typo'd key, a bad range, an impossible value: exit 2, the key named, nothing written.
#[test]
fn bad_sets_start_nothing_and_say_what() {
    let (_t, dir) = tmp();
    for (set, says) in [
        ("gains.kff=1,2", "unknown field `kff`"),
        ("gains.kf=1:0:0.5", "never reaches B"),
        ("gains.kf=5,-1", "gains.kf"),
        ("gains.kf", "expected KEY=VALUES"),
        ("gains.kf.x=1", "gains.kf.x"),
    ] {
        let out = dir.join("never");
        let o =
            Command::new(exe()).args(["sweep", "paper-trapezoid", "--set", set, "--out"]).arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(says), "{set}: {err}");
        assert!(!out.exists(), "{set}: wrote {}", out.display());
    }
}

/// `--rt`: every row through real processes, one after another, each run's own directory and
/// summary, nothing of any row's domain left behind.
#[test]
fn a_real_time_sweep_runs_each_row_through_real_processes() {
    let _one = common::one_run_at_a_time();
    let (_t, dir) = tmp();
    let out = dir.join("sweep");
    let child = Command::new(exe())
        .args(["sweep", "paper-trapezoid", "--set", "duration_s=1", "--set", "gains.kf=5,6", "--rt", "-q", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, rows) = csv(&out.join("sweep.csv"));
    assert_eq!(rows.len(), 2);
    let (mode, ticks, code) = (
        header.iter().position(|c| c == "mode").unwrap(),
        header.iter().position(|c| c == "ticks").unwrap(),
        header.iter().position(|c| c == "exit_code").unwrap(),
    );
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[mode], "lockstep", "row {i}: not a real-time run");
        assert_eq!(r[ticks], "1000");
        assert_eq!(r[code], "0");
        assert!(out.join(format!("runs/row-{:04}/summary.json", i + 1)).exists());
        let domain = cotransport_runtime::Domain::named(&format!("w{pid:x}-{}", i + 1)).unwrap();
        common::assert_nothing_left(&domain);
    }
    assert_eq!(json(&out.join("sweep.json"))["mode"], "rt");
}
