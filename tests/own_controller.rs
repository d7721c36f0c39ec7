//! A controller of the user's own (`examples/own-controller`, its own Cargo project: the
//! paper's law written anew through the law API) started by `cotransport run
//! --controller-program` for every robot, and for robot 2 only beside the built-in ones: the
//! program really is what runs (seen in the process table), and every command it sent is the
//! built-in law's, bit for bit (`cotransport replay` of the run, which feeds the recorded samples
//! through the built-in law of the run's configuration); with no late command the whole run is
//! the simulator's. Bad programs are refused, or named, with the documented exit codes.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use common::*;
use cotransport_runtime::Domain;

fn text(o: &std::process::Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The example built as a user builds it ([`build_example`]); once per test binary.
fn own_controller() -> &'static Path {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| build_example("own-controller"))
}

/// Starts `cotransport run` in `d` into `dir`; while it runs, the live processes whose command
/// line starts with the own controller's path, as `(pid, robot)`, once the plant ticks.
fn run_watching(d: &Domain, dir: &Path, args: &[&str]) -> (std::process::Output, Vec<(u32, String)>) {
    let mut a = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "3"];
    a.extend_from_slice(args);
    let started = Started::spawn(d, &a);
    assert!(wait_for_tick(d, 500, Duration::from_secs(30)), "the plant never reached tick 500");
    let program = own_controller().display().to_string();
    let mut seen = Vec::new();
    for pid in processes_with(&format!("{program} --robot")) {
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let words: Vec<String> = String::from_utf8_lossy(&cmd).split('\0').map(str::to_string).collect();
        if words.first() == Some(&program) {
            let robot = words.iter().skip_while(|w| *w != "--robot").nth(1).cloned().unwrap_or_default();
            seen.push((pid, robot));
        }
    }
    seen.sort_by(|a, b| a.1.cmp(&b.1));
    (started.wait_clean(), seen)
}

/// Every command the run's controllers sent equals the built-in law's on the same samples;
/// the run's series are the simulator's (up to the first late tick, if a command was late).
fn assert_built_in_law(dir: &Path, tmp: &Path) {
    let o = Command::new(exe()).arg("replay").arg(dir).arg("--json").output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["first_difference"].is_null(), "{r}");
    assert!(r["compared"].as_u64().unwrap() >= 3 * 2990, "{r}");
    let s = json(&dir.join("summary.json"));
    // The program counts its allocations (program::main refuses to run otherwise): none.
    assert_eq!(s["timing"]["allocations_per_tick"]["controller_max"], 0.0, "{}", s["timing"]);
    let sim = tmp.join("sim");
    let o = Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", "3", "--quiet", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    compare_with_simulator(dir, &sim, 3);
}

#[test]
fn every_robot_s_own_controller_is_the_built_in_law_bit_for_bit() {
    let program = own_controller().display().to_string();
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let (d, dir) = (domain("o"), tmp.join("own"));
    let (out, seen) = run_watching(&d, &dir, &["--controller-program", &program]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let robots: Vec<&str> = seen.iter().map(|(_, r)| r.as_str()).collect();
    assert_eq!(robots, ["1", "2", "3"], "own-controller processes while running: {seen:?}");
    assert_built_in_law(&dir, &tmp);
}

#[test]
fn a_mixed_run_robot_2_own_the_others_built_in() {
    let program = own_controller().display().to_string();
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let (d, dir) = (domain("m"), tmp.join("mixed"));
    let (out, seen) = run_watching(&d, &dir, &["--controller-program", &format!("2={program}")]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let robots: Vec<&str> = seen.iter().map(|(_, r)| r.as_str()).collect();
    assert_eq!(robots, ["2"], "own-controller processes while running: {seen:?}");
    assert_built_in_law(&dir, &tmp);
}

#[test]
fn bad_programs_get_clear_errors() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let run_with = |tag: &str, program: &str, extra: &[&str]| {
        let d = domain(tag);
        let dir = tmp.join(tag);
        let mut a = vec!["--duration", "1", "--controller-program", program];
        a.extend_from_slice(extra);
        let out = run(&d, &dir, &a);
        assert_nothing_left(&d);
        out
    };

    // Refused before anything starts: exit 2, the flag and the problem named.
    let o = run_with("a", "/no/such/own-controller", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--controller-program /no/such/own-controller") && text(&o).contains("not found"));
    let plain = tmp.join("plain");
    std::fs::write(&plain, "").unwrap();
    let o = run_with("b", plain.to_str().unwrap(), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("not executable"), "{}", text(&o));
    let o = run_with("c", &format!("7={}", own_controller().display()), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("robot 7 is out of range"), "{}", text(&o));

    // Exits at once (and again, restarted): the run fails, naming robot 2's controller.
    let dies = script(&tmp, "dies", "echo 'own law: no gains' >&2; exit 4");
    let o = run_with("d", &format!("2={dies}"), &["--connect-timeout", "3"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let said = text(&o);
    assert!(said.contains("the run did not start") && said.contains("robot 2's controller did not connect"), "{said}");
    let log = std::fs::read_to_string(tmp.join("d/logs/controller-2.log")).unwrap();
    assert!(log.contains("own law: no gains"), "its stderr is in its log: {log}");

    // Never connects: the plant's connect timeout names it.
    let sleeps = script(&tmp, "sleeps", "exec sleep 60");
    let o = run_with("e", &format!("3={sleeps}"), &["--connect-timeout", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let said = text(&o);
    assert!(said.contains("the run did not start") && said.contains("robot 3's controller did not connect"), "{said}");
}
