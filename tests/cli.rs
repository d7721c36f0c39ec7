//! The command line as a user meets it: bad input gets a located message and exit code 2;
//! completions, man pages, `--quiet` and `--json` for scripts.

mod common;

use std::process::{Command, Output};

use common::{assert_nothing_left, domain, exe, json, tmp};

fn cotransport(args: &[&str]) -> Output {
    Command::new(exe()).args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn typo_in_a_scenario_file_names_file_line_column_and_allowed_keys() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("typo.toml");
    let text = cotransport_scenario::builtin::get("paper-trapezoid")
        .unwrap()
        .replace("damping_lin_nspm = 0.5", "damping_lin = 0.5");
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
    std::fs::write(
        &bad,
        cotransport_scenario::builtin::get("paper-trapezoid").unwrap().replace("kp = 200.0", "kp = -200.0"),
    )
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
        // A fault the simulator cannot inject is refused, not left out.
        vec!["sim", "paper-trapezoid", "--fault", "kill:robot=2,at=3"],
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
        cotransport_scenario::Scenario::from_file(std::path::Path::new(&file)).unwrap();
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

#[test]
fn bash_completions_name_the_subcommands() {
    let o = cotransport(&["completions", "bash"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let script = stdout(&o);
    assert!(script.contains("_cotransport()") && script.contains("complete -F _cotransport"), "{script}");
    // The top-level word list: the first `opts="..."` that offers subcommands.
    let top = script
        .lines()
        .map(str::trim)
        .filter_map(|l| l.strip_prefix("opts=\"").and_then(|l| l.strip_suffix('"')))
        .find(|opts| opts.split(' ').any(|w| w == "sim"))
        .unwrap_or_else(|| panic!("no top-level word list in\n{script}"));
    let words: Vec<&str> = top.split(' ').collect();
    for sub in ["run", "sim", "monitor", "report", "identify", "paper", "bench", "completions", "man"] {
        assert!(words.contains(&sub), "{sub} missing from the top-level completions: {top}");
    }
    // `run`'s own flags are completed too.
    assert!(script.contains("--duration") && script.contains("--quiet"), "no run flags in the script");
    // It is a valid bash script.
    if let Ok(check) = Command::new("bash").arg("-n").arg("/dev/stdin").stdin(std::process::Stdio::piped()).spawn() {
        use std::io::Write;
        let mut check = check;
        check.stdin.take().unwrap().write_all(script.as_bytes()).unwrap();
        assert!(check.wait().unwrap().success(), "bash -n rejects the completion script");
    }
}

#[test]
fn zsh_completions_work_and_a_bad_shell_exits_2() {
    let o = cotransport(&["completions", "zsh"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let script = stdout(&o);
    assert!(script.starts_with("#compdef cotransport"), "{}", &script[..script.len().min(200)]);
    for sub in ["'run:", "'sim:", "'monitor:", "'report:"] {
        assert!(script.contains(sub), "{sub} missing from the zsh completions");
    }
    let o = cotransport(&["completions", "tcsh"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("invalid value 'tcsh'") && stderr(&o).contains("bash"), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
}

#[test]
fn man_writes_a_page_per_visible_subcommand() {
    let (_t, dir) = tmp();
    let out = dir.join("man");
    let o = cotransport(&["man", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed: Vec<String> = stdout(&o).lines().map(str::to_string).collect();
    for (file, title) in [("cotransport.1", "cotransport"), ("cotransport-run.1", "cotransport-run")] {
        let path = out.join(file);
        assert!(listed.contains(&path.display().to_string()), "{file} not listed in {listed:?}");
        let page = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The title comes first: only the preamble's string definitions (.ie/.el) precede it.
        let first = page.lines().find(|l| !l.starts_with(".ie") && !l.starts_with(".el")).unwrap_or("");
        assert!(first.starts_with(&format!(".TH {title} 1 ")), "{file} starts with {first:?}");
        assert!(page.contains(".SH NAME") && page.contains(".SH SYNOPSIS"), "{file}:\n{page}");
    }
    let run = std::fs::read_to_string(out.join("cotransport-run.1")).unwrap();
    assert!(run.contains("\\-\\-duration") && run.contains("\\-\\-quiet"), "{run}");
    let top = std::fs::read_to_string(out.join("cotransport.1")).unwrap();
    assert!(top.contains(".SH SUBCOMMANDS") && top.contains("cotransport\\-run(1)"), "{top}");
    // One page per visible subcommand, nested ones too; none for the hidden bench peer.
    for file in ["cotransport-sim.1", "cotransport-monitor.1", "cotransport-report.1", "cotransport-bench-jitter.1"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    assert!(!out.join("cotransport-bench-peer.1").exists());
    assert_eq!(listed.len(), std::fs::read_dir(&out).unwrap().count(), "every file written is listed");
    // A directory that cannot be made: exit 1, naming it.
    std::fs::write(dir.join("file"), "").unwrap();
    let bad = dir.join("file").join("man");
    let o = cotransport(&["man", "--out", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).starts_with("error: ") && stderr(&o).contains(bad.to_str().unwrap()), "{}", stderr(&o));
}

/// The simulator injects a paused controller (and a paused plant) through its stepped clock:
/// robot 2 paused 50 ms from sample 1 700's publish misses 49 answers (tests/sim_stalls.rs
/// has why), and a paused plant changes no number.
#[test]
fn sim_injects_the_stalls_it_is_given() {
    let (_t, dir) = tmp();
    let run = |name: &str, fault: &str| {
        let out = dir.join(name);
        let mut args = vec!["sim", "paper-trapezoid", "--duration", "3", "--quiet", "--out", out.to_str().unwrap()];
        if !fault.is_empty() {
            args.extend(["--fault", fault]);
        }
        let o = cotransport(&args);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        out
    };
    let clean = run("clean", "");
    let paused = run("paused", "stall:robot=2,at=1.7,for=0.05");
    assert_eq!(json(&clean.join("summary.json"))["late_commands"], 0);
    assert_eq!(json(&paused.join("summary.json"))["late_commands"], 49);
    let plant = run("plant", "stall-plant:at=1.7005,for=0.2");
    for f in ["robots.csv", "load.csv"] {
        assert!(std::fs::read(clean.join(f)).unwrap() == std::fs::read(plant.join(f)).unwrap(), "{f} differs");
    }
}

#[test]
fn sim_quiet_prints_nothing_and_still_writes_the_summary() {
    let (_t, dir) = tmp();
    let run = dir.join("run");
    let o = cotransport(&["sim", "paper-trapezoid", "--duration", "0.5", "--quiet", "--out", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "stdout: {}", stdout(&o));
    let s = json(&run.join("summary.json"));
    assert_eq!(s["scenario"], "paper-trapezoid");
    assert_eq!(s["ticks"], 500);
    // Without --quiet the same run prints its summary: the flag is what silenced it.
    let o = cotransport(&["sim", "paper-trapezoid", "--duration", "0.5", "--out", run.to_str().unwrap()]);
    assert!(o.status.success() && stdout(&o).contains("tracking error"), "{}", stdout(&o));
    // --quiet and --json contradict each other.
    let o = cotransport(&["sim", "paper-trapezoid", "--quiet", "--json", "--out", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    // Bad input is still reported on stderr.
    let o = cotransport(&["sim", "no-such-scenario", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(o.stdout.is_empty() && stderr(&o).starts_with("error: "), "{}", stderr(&o));
}

#[test]
fn identify_json_is_the_report_and_quiet_is_silent() {
    let (_t, dir) = tmp();
    let file = dir.join("id.json");
    let args = ["identify", "identify", "--setpoints", "5", "--sigma", "0.001"];
    let o = cotransport(&[&args[..], &["--json", "--summary-json", file.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is the JSON report only");
    assert_eq!(printed["squeeze_dim"], 3);
    assert_eq!(printed["singular_values"].as_array().unwrap().len(), 5);
    assert_eq!(printed, json(&file), "--json prints what --summary-json writes");
    let o = cotransport(&[&args[..], &["--quiet"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "stdout: {}", stdout(&o));
    // No progress bar without a terminal either.
    let o = cotransport(&args);
    assert!(o.status.success() && stdout(&o).contains("squeeze dimension   3"), "{}", stdout(&o));
    assert!(!stderr(&o).contains("identify identify"), "a bar was drawn: {}", stderr(&o));
}

#[test]
fn run_quiet_prints_nothing_and_writes_the_summary() {
    let d = domain("q");
    let (_t, dir) = tmp();
    let o = common::run(&d, &dir, &["--duration", "0.5", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "stdout: {}", stdout(&o));
    assert!(!stderr(&o).contains("running paper-trapezoid"), "{}", stderr(&o));
    assert!(!stderr(&o).contains(" ticks"), "a progress bar was drawn: {}", stderr(&o));
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["ticks"], 500);
    assert_nothing_left(&d);
}
