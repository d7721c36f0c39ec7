//! The centralized baseline (paper (18)) in real time: one controller process wired to every
//! robot — the only process the runtime ever wires to more than its own robot, named
//! `controller-centralized` in the wiring — through real processes and real iceoryx2 shared
//! memory; with no late command the run is the simulator's, byte for byte, and `cotransport
//! replay` finds every command it sent again. What it cannot do
//! (per-robot faults, free mode, Zenoh, controller programs) is refused before anything starts.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;

fn text(o: &std::process::Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The shipped trapezoid with `law = "centralized"`.
fn centralized_scenario(dir: &Path) -> String {
    let text = cotransport_scenario::builtin::get("paper-trapezoid").unwrap();
    let central = text.replacen("law = \"decentralized\"", "law = \"centralized\"", 1);
    assert_ne!(central, text, "the shipped trapezoid's law line moved");
    let file = dir.join("centralized.toml");
    std::fs::write(&file, central).unwrap();
    file.display().to_string()
}

#[test]
fn one_process_wired_to_every_robot_runs_the_centralized_law_as_the_simulator_does() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let file = centralized_scenario(&tmp);
    let (d, rt, sim) = (domain("z"), tmp.join("rt"), tmp.join("sim"));
    let started =
        Started::spawn(&d, &["run", &file, "--domain", d.id(), "--out", rt.to_str().unwrap(), "--duration", "3"]);
    let t0 = Instant::now();
    while !rt.join("logs/plant.log").exists() || !d.root().join("nodes").exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "the plant never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Every robot's state goes to the one centralized controller (and the recorder); its
    // commands to the plant (and the recorder); no per-robot controller exists.
    let wiring = loop {
        let w = cotransport_runtime::ipc::subscribers_by_service(&d, 3);
        let full = |(s, subs): &(String, Vec<String>)| subs.len() == if s.ends_with("/telemetry") { 1 } else { 2 };
        if w.len() == 7 && w.iter().all(full) && w.iter().all(|(_, s)| !s.contains(&"?".to_string())) {
            break w;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the run never connected: {w:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    for (service, mut subs) in wiring {
        subs.sort();
        match service.rsplit('/').next().unwrap() {
            "state" => assert_eq!(subs, ["controller-centralized", "recorder"], "{service}"),
            "command" => assert_eq!(subs, ["plant", "recorder"], "{service}"),
            _ => assert_eq!(subs, ["recorder"], "{service}"),
        }
    }
    let controllers = processes_with(&format!("controller --centralized --domain {}", d.id()));
    assert_eq!(controllers.len(), 1, "one centralized controller process: {controllers:?}");
    assert!(processes_with(&format!("controller --robot 1 --domain {}", d.id())).is_empty());
    let out = started.wait_clean();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));

    let s = json(&rt.join("summary.json"));
    assert_eq!(s["law"], "centralized");
    assert_eq!(s["timing"]["allocations_per_tick"]["controller_max"], 0.0, "{}", s["timing"]);
    let report = json(&rt.join("processes/controller-centralized.json"));
    assert_eq!(report["controller"]["answered"], 3000, "{report}");
    let o = std::process::Command::new(exe())
        .args(["sim", &file, "--duration", "3", "--quiet", "--out", sim.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    // Replayed through the centralized law of the run's configuration: every command the
    // process sent, bit for bit; with kf changed, a difference.
    let replay = |extra: &[&str]| {
        std::process::Command::new(exe()).arg("replay").arg(&rt).args(extra).arg("--json").output().unwrap()
    };
    let same = replay(&[]);
    assert_eq!(same.status.code(), Some(0), "{}", text(&same));
    let r: serde_json::Value = serde_json::from_slice(&same.stdout).unwrap();
    assert_eq!(r["compared"], 3 * 3000, "{r}");
    let kf = tmp.join("kf.toml");
    let central = std::fs::read_to_string(&file).unwrap();
    assert!(central.contains("kf = 5.0"), "the shipped trapezoid's kf moved");
    std::fs::write(&kf, central.replace("kf = 5.0", "kf = 2.5")).unwrap();
    let changed = replay(&["--scenario", kf.to_str().unwrap()]);
    assert_eq!(changed.status.code(), Some(1), "{}", text(&changed));
    let d: serde_json::Value = serde_json::from_slice(&changed.stdout).unwrap();
    assert!(d["first_difference"]["tick"].as_u64().unwrap() <= 2, "{d}");

    compare_with_simulator(&rt, &sim, 3);
}

#[test]
fn what_the_centralized_process_cannot_do_is_refused_before_anything_starts() {
    let (_t, tmp) = tmp();
    let file = centralized_scenario(&tmp);
    for (tag, extra, says) in [
        ("f", &["--mode", "free"][..], "drop --mode free"),
        ("k", &["--fault", "kill:robot=2,at=0.5"][..], "a fault aimed at one robot's controller (kill)"),
        ("n", &["--transport", "zenoh"][..], "cannot talk Zenoh"),
        ("p", &["--controller-program", "/bin/true"][..], "--controller-program replaces per-robot controllers"),
    ] {
        let d = domain(tag);
        let out = run(&d, &tmp.join(tag), &[&[file.as_str(), "--duration", "1"][..], extra].concat());
        assert_nothing_left(&d);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", text(&out));
        assert!(text(&out).contains(says), "{extra:?}: {}", text(&out));
    }
    // A per-robot controller started by hand for a centralized scenario, and the other way round.
    let d = domain("h");
    let o = std::process::Command::new(exe())
        .args(["controller", "--domain", d.id(), "--robot", "1", &file, "--no-rt"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("controller --centralized"), "{}", text(&o));
    let o = std::process::Command::new(exe())
        .args(["controller", "--domain", d.id(), "--centralized", "paper-trapezoid", "--no-rt"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("not \"centralized\""), "{}", text(&o));
    assert_nothing_left(&d);
}

#[test]
fn a_dead_centralized_controller_fails_the_run() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let file = centralized_scenario(&tmp);
    let (d, dir) = (domain("y"), tmp.join("dead"));
    let started =
        Started::spawn(&d, &["run", &file, "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "3"]);
    assert!(wait_for_tick(&d, 1000, Duration::from_secs(30)), "the run never reached tick 1000");
    let pids = processes_with(&format!("controller --centralized --domain {}", d.id()));
    assert_eq!(pids.len(), 1, "{pids:?}");
    signal(pids[0], libc::SIGKILL);
    let out = started.wait_clean();
    // Every robot lost its controller: the run fails, and says which process failed.
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("the centralized controller failed (signal: 9 (SIGKILL))"), "{}", text(&out));
}
