//! The command line as a user meets it: bad input gets a located message and exit code 2.

use std::process::{Command, Output};

fn cotransport(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cotransport")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn typo_in_a_scenario_file_names_file_line_column_and_allowed_keys() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("typo.toml");
    let text =
        cotransport::builtin::get("paper-trapezoid").unwrap().replace("damping_lin_nspm = 0.5", "damping_lin = 0.5");
    std::fs::write(&bad, text).unwrap();
    let o = cotransport(&["sim", bad.to_str().unwrap(), "--out", dir.path().join("run").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("typo.toml:14:1") && e.contains("unknown field `damping_lin`") && e.contains("damping_lin_nspm"),
        "{e}"
    );
    assert!(!dir.path().join("run").exists(), "nothing is started on bad input");
}

#[test]
fn impossible_values_and_flags_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("neg.toml");
    std::fs::write(&bad, cotransport::builtin::get("paper-trapezoid").unwrap().replace("kp = 200.0", "kp = -200.0"))
        .unwrap();
    let o = cotransport(&["sim", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("neg.toml:26:6") && stderr(&o).contains("gains.kp"), "{}", stderr(&o));
    for args in [
        vec!["sim", "no-such-scenario"],
        vec!["sim", "paper-trapezoid", "--skew", "robot=9,offset=0.4"],
        vec!["sim", "paper-trapezoid", "--skew", "robot=1,ofset=0.4"],
        vec!["sim", "paper-trapezoid", "--robots", "1"],
        vec!["sim", "paper-trapezoid", "--duration", "nan"],
        vec!["identify", "identify", "--sigma", "-1"],
    ] {
        let o = cotransport(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).starts_with("error: "), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn every_shipped_scenario_parses() {
    let o = cotransport(&["scenarios"]);
    assert!(o.status.success());
    let list = String::from_utf8_lossy(&o.stdout);
    for name in [
        "paper-trapezoid",
        "paper-circle",
        "paper-trapezoid-async-0.4",
        "paper-trapezoid-async-1.0",
        "paper-circle-async-0.4",
        "paper-circle-async-1.0",
        "dual-arm",
        "identify",
    ] {
        assert!(list.contains(name), "{name} missing from\n{list}");
        let file = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        cotransport::Scenario::from_file(std::path::Path::new(&file)).unwrap();
    }
}

#[test]
fn identify_writes_a_report_that_sim_can_use() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("id.json");
    let o = cotransport(&[
        "identify",
        "identify",
        "--setpoints",
        "8",
        "--sigma",
        "0.001",
        "--summary-json",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(v["squeeze_dim"], 3);
    assert_eq!(v["singular_values"].as_array().unwrap().len(), 8);
    let summary = dir.path().join("s.json");
    let o = cotransport(&[
        "sim",
        "paper-trapezoid",
        "--squeeze-from",
        report.to_str().unwrap(),
        "--out",
        dir.path().join("run").to_str().unwrap(),
        "--summary-json",
        summary.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&summary).unwrap()).unwrap();
    for key in [
        "scenario",
        "ticks",
        "late_commands",
        "final_load_pose",
        "max_tracking_error_m",
        "max_contact_angle_deg",
        "max_force_error_n",
        "final_squeeze_error_n",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    // The estimate is off by < 1° (it scales with σ), so the projected set point is within
    // about 0.2 N of a consistent one (of 17 N).
    assert!(s["final_squeeze_error_n"].as_f64().unwrap() < 0.3, "{}", s["final_squeeze_error_n"]);
    // The dual arm's basis does not fit the three-robot scenario: a clear error, exit 2.
    let o = cotransport(&["identify", "dual-arm", "--summary-json", report.to_str().unwrap()]);
    assert!(o.status.success());
    let o = cotransport(&["sim", "paper-trapezoid", "--squeeze-from", report.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("identify this scenario's grasp"), "{}", stderr(&o));
}
