//! The run's configuration is built and validated once, by the launcher, and every process it
//! starts reads it from the domain (docs/RUNTIME.md, "The run's configuration"): the children's
//! command lines carry no scenario or runtime flag, yet they run the launcher's scenario,
//! overrides and placement, and the run directory's `run.json` gives that configuration back.

mod common;

use std::time::Duration;

use common::*;

fn cmdline(pid: u32) -> Option<String> {
    let c = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    Some(String::from_utf8_lossy(&c).replace('\0', " "))
}

#[test]
fn the_children_run_the_launchers_configuration_not_their_arguments() {
    let d = domain("c");
    let (_t, dir) = tmp();
    let out_dir = dir.join("run");
    let started = Started::spawn(
        &d,
        &[
            "run",
            "--domain",
            d.id(),
            "--out",
            out_dir.to_str().unwrap(),
            "--duration",
            "3",
            "--robots",
            "4",
            "--skew",
            "robot=2,offset=0.02",
            "--fault",
            "delay:robot=3,at=1,for=0.5,by=0.002",
            "--no-rt",
        ],
    );
    assert!(wait_for_tick(&d, 200, Duration::from_secs(60)), "the run never started");
    let children: Vec<String> = processes_with(&format!("--domain {}", d.id()))
        .into_iter()
        .filter(|&p| p != started.pid())
        .filter_map(cmdline)
        .collect();
    assert_eq!(children.len(), 6, "the plant, the recorder and 4 controllers: {children:?}");
    for c in &children {
        for flag in ["--robots", "--skew", "--fault", "--duration", "--no-rt", "paper-trapezoid"] {
            assert!(!c.contains(flag), "{flag} travels as an argument: {c}");
        }
    }
    let out = started.wait();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&d);
    // The run had the launcher's configuration: 4 robots, robot 3's delayed answers late,
    // normal scheduling asked for by every process (--no-rt reached them through it).
    let s = json(&out_dir.join("summary.json"));
    assert_eq!(s["robots"], 4, "{s}");
    let late = s["timing"]["late_per_robot"].as_array().expect("late commands per robot").clone();
    assert_eq!(late.len(), 4);
    assert!(late[2].as_u64().unwrap() > 250, "robot 3's answers delayed 2 ms for 500 ticks: {late:?}");
    for name in ["plant", "controller-1", "controller-4"] {
        let r = json(&out_dir.join("processes").join(format!("{name}.json")));
        assert_eq!(r["rt_requested"], false, "{name}: {r}");
    }
    // … and the run directory gives it back.
    let cfg = cotransport_run::read_run_config(&out_dir).unwrap();
    assert_eq!(cfg.scenario.robots.len(), 4);
    assert_eq!(cfg.scenario.robots[1].clock.offset_s, 0.02);
    assert_eq!(cfg.scenario.duration_s, 3.0);
    let f = cfg.scenario.faults[0];
    assert_eq!((f.kind().name(), f.robot().map(|r| r.number())), ("delay", Some(3)));
    assert_eq!(cfg.placement.plant_priority, None);
}
