//! Controllers over Zenoh: the paper's trapezoid with every controller in its own network
//! namespace, reaching the plant over a veth pair with link-local addresses only; a mixed
//! deployment (one robot over Zenoh, the others on iceoryx2); and faults over the network (a
//! remote controller killed and restarted, a link cut and restored).

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::netns::*;
use common::*;
use cotransport_runtime::Domain;
use serde_json::Value;

/// One Zenoh run at a time: each starts a plant and three controllers at SCHED_FIFO plus
/// Zenoh's threads; five at once on two cores starve a restarted controller's start-up (a
/// restart that takes longer than the 512-sample history cannot resume the dead one's state).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The `run` flags for every controller over Zenoh in domain `d`: through the namespaces of
/// `hosts`, or over loopback where there are none.
fn over_zenoh(hosts: Option<&Hosts>, d: &Domain) -> Vec<String> {
    match hosts {
        Some(h) => h.run_args(3, cotransport_runtime::net::default_port(d)),
        None => vec!["--transport".into(), "zenoh".into()],
    }
}

/// A thread of the network path (Zenoh's runtime, `rx-0`, `tx-0`, …, and the bridge's uplink)
/// as the kernel schedules it.
#[derive(Debug)]
#[allow(dead_code)]
struct NetThread {
    name: String,
    /// Scheduling policy (1: SCHED_FIFO).
    policy: u32,
    priority: u32,
    /// `Cpus_allowed_list`.
    cpus: String,
}

/// The network path's threads of process `pid`.
fn net_threads(pid: u32) -> Vec<NetThread> {
    let zenoh = |n: &str| {
        n.split_once('-').is_some_and(|(k, i)| {
            ["rx", "tx", "net", "acc", "app"].contains(&k) && i.chars().all(|c| c.is_ascii_digit())
        })
    };
    let mut v = Vec::new();
    for e in std::fs::read_dir(format!("/proc/{pid}/task")).into_iter().flatten().flatten() {
        let path = e.path();
        let name = std::fs::read_to_string(path.join("comm")).unwrap_or_default().trim().to_string();
        if !(zenoh(&name) || name.ends_with("-up")) {
            continue;
        }
        let stat = std::fs::read_to_string(path.join("stat")).unwrap_or_default();
        // Fields after the command: state is field 3, rt_priority 40, policy 41.
        let f: Vec<&str> = stat.rsplit_once(") ").map_or("", |(_, r)| r).split_whitespace().collect();
        let status = std::fs::read_to_string(path.join("status")).unwrap_or_default();
        let cpus = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap_or("").trim();
        v.push(NetThread {
            name,
            priority: f.get(37).and_then(|x| x.parse().ok()).unwrap_or(0),
            policy: f.get(38).and_then(|x| x.parse().ok()).unwrap_or(0),
            cpus: cpus.to_string(),
        });
    }
    v
}

fn report(dir: &Path, name: &str) -> Value {
    json(&dir.join("processes").join(format!("{name}.json")))
}

/// What every Zenoh run must show: the bridges forwarded every sample of every remote robot,
/// the late commands are counted per robot, the plant's loop allocated nothing.
fn check_transport(dir: &Path, s: &Value, remote: &[usize], ticks: u64) {
    let t = &s["transport"];
    assert_eq!(t["zenoh_robots"], serde_json::json!(remote), "{t}");
    let bridges = t["bridges"].as_array().unwrap();
    assert_eq!(bridges.len(), remote.len(), "{t}");
    for b in bridges {
        // The initial sample, 200 warm-up rounds, then every tick: sent, or skipped as the old
        // part of a backlog after the link was stuck.
        let (sent, skipped) = (b["samples"].as_u64().unwrap(), b["skipped"].as_u64().unwrap());
        assert!(sent + skipped >= ticks + 200, "{b}");
        assert!(b["commands"].as_u64().unwrap() > 0, "{b}");
        assert_eq!(b["malformed"], 0, "{b}");
        assert_eq!(b["lost"], 0, "the bridge saw every tick: {b}");
        assert_eq!(b["refused"], 0, "{b}");
        assert!(b["failure"].is_null(), "{b}");
    }
    let late: u64 = s["timing"]["late_per_robot"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(late, s["late_commands"].as_u64().unwrap(), "{}", s["timing"]);
    assert_eq!(s["timing"]["allocations_per_tick"]["plant"], 0.0, "{}", s["timing"]);
    for r in 1..=3 {
        let want = if remote.contains(&r) { "zenoh" } else { "iceoryx2" };
        assert_eq!(report(dir, &format!("controller-{r}"))["transport"], want, "controller {r}");
    }
}

/// Runs `attempt` (a whole run, returning its summary) once and judges it with `check`. There
/// is no second attempt: a host stall delays the plant's ticks and cannot fail a run
/// (docs/DESIGN.md, "Stalls are the machine's"; `timing.plant_stalls` says what it did).
fn judged(attempt: impl FnOnce() -> (Value, tempfile::TempDir), check: impl FnOnce(&Value, &Path)) {
    let (s, t) = attempt();
    check(&s, t.path());
}

#[test]
fn trapezoid_with_every_controller_in_its_own_network_namespace() {
    let _one = serial();
    let tag = &short(&domain("zn"));
    let hosts = hosts(tag, 1, 3);
    let port_used = std::cell::Cell::new(0);
    judged(
        || {
            let d = domain("zn");
            port_used.set(cotransport_runtime::net::default_port(&d));
            let (t, dir) = tmp();
            let mut args: Vec<String> = vec!["--duration".into(), "8".into()];
            args.extend(over_zenoh(hosts.as_ref(), &d));
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            let mut full = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap()];
            full.extend_from_slice(&a);
            let launcher = Started::spawn(&d, &full);
            // Mid-run: each namespace's connections go to its own pair's host side, nowhere else.
            if let Some(h) = &hosts {
                let t0 = Instant::now();
                while !dir.join("processes/epoch").exists() {
                    assert!(t0.elapsed() < Duration::from_secs(30), "the run never started");
                    std::thread::sleep(Duration::from_millis(50));
                }
                std::thread::sleep(Duration::from_secs(1));
                for r in 1..=3 {
                    let peers = h.peers(r);
                    assert!(!peers.is_empty(), "robot {r}'s namespace has no connection");
                    assert!(
                        peers.iter().all(|p| *p == h.host_ip(r)),
                        "robot {r} talks to {peers:?}, not only {}",
                        h.host_ip(r)
                    );
                }
            }
            let out = launcher.wait();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            assert_nothing_left(&d);
            (json(&dir.join("summary.json")), t)
        },
        |s, dir| {
            // The load reaches its target (the damping offset of 1.3 mm, as on iceoryx2).
            assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3, "{}", s["final_tracking_error_m"]);
            assert!(s["final_squeeze_error_n"].as_f64().unwrap() < 1e-3, "{}", s["final_squeeze_error_n"]);
            assert_eq!(s["recorder"]["missed"], 0);
            check_transport(dir, s, &[1, 2, 3], 8000);
            if let Some(h) = &hosts {
                assert_eq!(s["transport"]["connect"][1], format!("tls/{}:{}", h.host_ip(2), port_used.get()));
            }
        },
    );
    drop(hosts);
    assert!(namespaces_left(tag).is_empty(), "{:?}", namespaces_left(tag));
}

#[test]
fn mixed_deployment_bridges_only_the_remote_robot() {
    let _one = serial();
    let d = domain("zm");
    let (_t, dir) = tmp();
    let launcher = Started::spawn(
        &d,
        &["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "3", "--zenoh-robots", "3"],
    );
    let t0 = Instant::now();
    while !dir.join("processes/epoch").exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Mid-run, where the network path's threads are: the plant's and the Zenoh controller's.
    let placed: Vec<(String, Vec<NetThread>)> = processes_with(&format!("--domain {}", d.id()))
        .into_iter()
        .filter_map(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
            let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
            let robot = args.iter().position(|a| a == "--robot").and_then(|i| args.get(i + 1));
            let name = match (args.get(1).map(String::as_str), robot.map(String::as_str)) {
                (Some("plant"), _) => "plant".to_string(),
                (Some("controller"), Some("3")) => "controller-3".to_string(),
                _ => return None,
            };
            Some((name, net_threads(pid)))
        })
        .collect();
    // One controller per robot, whatever the transport: a second one for the bridged robot is
    // refused over Zenoh (its token is held) and over iceoryx2 (the bridge holds the publisher).
    for transport in ["zenoh", "iceoryx2"] {
        let rogue = Command::new(exe())
            .args(["controller", "--domain", d.id(), "--robot", "3", "--transport", transport])
            .args(["--connect-timeout", "2", "--no-rt"])
            .output()
            .unwrap();
        assert_eq!(rogue.status.code(), Some(2), "{transport}");
        let err = String::from_utf8_lossy(&rogue.stderr);
        assert!(err.contains(&format!("robot 3 already has a controller in domain {}", d.id())), "{transport}: {err}");
    }
    let out = launcher.wait();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&d);
    let s = json(&dir.join("summary.json"));
    check_transport(&dir, &s, &[3], 3000);
    // Zenoh's threads (and the bridge's uplink) run on their loop's core, SCHED_FIFO one below
    // the controllers' 79: the plant's and the controller's (default placement: the last core).
    assert_eq!(
        placed.iter().map(|(n, _)| n.as_str()).collect::<std::collections::BTreeSet<_>>().len(),
        2,
        "{placed:?}"
    );
    if report(&dir, "plant")["rt"]["fifo"] == true {
        let core = (cotransport_runtime::rt::cores() - 1).to_string();
        for (name, threads) in &placed {
            assert!(
                threads.iter().any(|t| t.name.starts_with("rx-")),
                "{name}: no Zenoh receive thread in {threads:?}"
            );
            for t in threads {
                assert_eq!((t.policy, t.priority, t.cpus.as_str()), (1, 78, core.as_str()), "{name}: {t:?}");
            }
        }
    } else {
        eprintln!("real time not granted here: the network path's placement is not checked");
    }
    // The local controllers stay allocation-free; the Zenoh one allocates in Zenoh's put/recv.
    let alloc = |r: usize| report(&dir, &format!("controller-{r}"))["controller"]["allocations_after_warmup"].as_u64();
    assert_eq!((alloc(1), alloc(2)), (Some(0), Some(0)));
    assert!(alloc(3).unwrap() > 0, "the Zenoh controller's allocations are counted, not hidden");
}

#[test]
fn zenoh_bad_input_is_refused_with_exit_2_and_nothing_started() {
    let _one = serial();
    let d = domain("zb");
    for (args, want) in [
        (vec!["--zenoh-robots", "4"], "--zenoh-robots 4: out of range, this scenario has robots 1 to 3"),
        (vec!["--zenoh-robots", "2,2"], "--zenoh-robots: robot 2 is listed twice"),
        (
            vec!["--transport", "zenoh", "--listen", "carrier-pigeon/x"],
            "--listen: 'carrier-pigeon/x' is not a Zenoh endpoint",
        ),
        (
            vec!["--transport", "udp"],
            "invalid value 'udp' for '--transport <TRANSPORT>'\n  [possible values: iceoryx2, zenoh]",
        ),
    ] {
        let (_t, dir) = tmp();
        let out = run(&d, &dir, &args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
        assert_nothing_left(&d);
    }
    // A controller over Zenoh with no certificates says how to get them.
    let controller = ["controller", "--domain", d.id(), "--robot", "1", "--transport", "zenoh", "--no-rt"];
    let out = Started::spawn(&d, &controller).wait();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("give --certs DIR with ca.pem and robot-1.pem/robot-1.key"), "{err}");
    assert_nothing_left(&d);
    // One with no plant at its endpoint says so.
    let out = Started::spawn(&d, &[&controller[..], &["--insecure", "--connect-timeout", "0.5"]].concat()).wait();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(&format!("no plant in domain {}", d.id())));
    assert_nothing_left(&d);
    // A run whose controllers are sent where the plant is not: the plant's side and the
    // controllers' both said, each robot's once (exit 1: the run did not start).
    let (_t, dir) = tmp();
    let nowhere = "tcp/127.0.0.2:9";
    let out = run(&d, &dir, &["--transport", "zenoh", "--insecure", "--connect", nowhere, "--connect-timeout", "1"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("robot 3's controller did not connect to domain"), "{err}");
    assert!(err.contains(&format!("; the controllers of robots 1, 2, 3: no plant in domain {}", d.id())), "{err}");
    assert!(err.contains(&format!("at {nowhere} does not exist")), "{err}");
    assert_nothing_left(&d);
}

/// A test run killed with its namespaces up (its drop never ran) leaves their addresses on
/// this host; the next hosts of the same block remove them instead of routing into them.
#[test]
fn a_killed_test_runs_namespaces_are_removed_by_the_next() {
    let _one = serial();
    let (old, new) = (short(&domain("zr")), short(&domain("zr")));
    let Some(h) = hosts(&old, 4, 2) else {
        eprintln!("skipped: no network namespaces here, so none can be left");
        return;
    };
    let mut gone = Command::new("true").spawn().unwrap();
    gone.wait().unwrap();
    for r in 1..=2 {
        std::fs::write(owners_dir().join(h.ns(r)), gone.id().to_string()).unwrap();
    }
    std::mem::forget(h);
    let h = hosts(&new, 4, 2).expect("the block's addresses are free again");
    assert!(namespaces_left(&old).is_empty(), "{:?}", namespaces_left(&old));
    // The new pair is the one its address routes to.
    let route = Command::new("ip").args(["route", "get", &h.inner_ip(1)]).output().unwrap();
    let route = String::from_utf8_lossy(&route.stdout);
    assert!(route.contains(&format!("dev {} ", h.host_if(1))), "{route}");
    drop(h);
    assert!(namespaces_left(&new).is_empty());
}

fn the_fault(s: &Value) -> &Value {
    let f = s["faults"].as_array().expect("faults in the summary");
    assert_eq!(f.len(), 1);
    &f[0]
}

/// One whole `run` in a fresh domain with the flags `args` gives for it: it succeeds and leaves
/// nothing behind. Its summary, and the directory that holds it.
fn run_in_fresh_domain(tag: &str, args: impl Fn(&Domain) -> Vec<String>) -> (Value, tempfile::TempDir) {
    let d = domain(tag);
    let (t, dir) = tmp();
    let a = args(&d);
    let out = run(&d, &dir, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), run_logs(&dir));
    assert_nothing_left(&d);
    (json(&dir.join("summary.json")), t)
}

/// The run's one fault, checked detected within 5 ticks of its injection and held after its
/// detection; its ticks by name.
fn detected_and_held(s: &Value) -> impl Fn(&str) -> i64 + '_ {
    let f = the_fault(s);
    let t = move |k: &str| f[k].as_i64().unwrap_or_else(|| panic!("{k}: {f}"));
    assert!(t("detected_tick") - t("injected_tick") <= 5, "detected within 5 ticks: {f}");
    assert!(t("safe_tick") >= t("detected_tick"), "{f}");
    t
}

#[test]
fn remote_controller_killed_is_detected_held_restarted_and_recovers() {
    let _one = serial();
    let tag = &short(&domain("zk"));
    let hosts = hosts(tag, 2, 3);
    judged(
        || {
            run_in_fresh_domain("zk", |d| {
                let mut args: Vec<String> =
                    ["--duration", "7", "--fault", "kill:robot=2,at=2.0"].map(String::from).to_vec();
                args.extend(over_zenoh(hosts.as_ref(), d));
                args
            })
        },
        |s, dir| {
            let t = detected_and_held(s);
            assert_eq!(the_fault(s)["restarts"], 1, "{}", the_fault(s));
            // A restart over the network: a new process, a new Zenoh session, the bridge resumes.
            assert!(t("recovered_tick") - t("injected_tick") < 2000, "recovered within 2 s: {}", the_fault(s));
            assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3, "{}", s["final_tracking_error_m"]);
            assert!(s["final_squeeze_error_n"].as_f64().unwrap() < 1e-3, "{}", s["final_squeeze_error_n"]);
            assert_eq!(s["recorder"]["missed"], 0);
            check_transport(dir, s, &[1, 2, 3], 7000);
        },
    );
    drop(hosts);
    assert!(namespaces_left(tag).is_empty());
}

#[test]
fn link_cut_and_restored_sends_the_robot_to_safe_mode_and_back() {
    let _one = serial();
    let d = domain("zl");
    let tag = &short(&d);
    let Some(h) = hosts(tag, 3, 3) else {
        // Loopback cannot be cut per robot; a stall of robot 2's controller as long as the cut
        // is the same condition for the plant: detection, safe mode, recovery, target.
        eprintln!("no network namespaces: the link cut is tested as a 0.2 s stall of robot 2's controller");
        judged(
            || {
                run_in_fresh_domain("zl", |_| {
                    ["--duration", "7", "--transport", "zenoh", "--fault", "stall:robot=2,at=4,for=0.2"]
                        .map(String::from)
                        .to_vec()
                })
            },
            |s, dir| {
                let t = detected_and_held(s);
                assert!((200..400).contains(&(t("recovered_tick") - t("injected_tick"))), "{}", the_fault(s));
                assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3, "{}", s["final_tracking_error_m"]);
                check_transport(dir, s, &[1, 2, 3], 7000);
            },
        );
        return;
    };
    const CUT: u64 = 4000;
    let still_down = std::cell::Cell::new(0);
    judged(
        || {
            let d = domain("zl");
            let (t, dir) = tmp();
            let args = h.run_args(3, cotransport_runtime::net::default_port(&d));
            let mut full = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "7"];
            full.extend(args.iter().map(String::as_str));
            let launcher = Started::spawn(&d, &full);
            // Robot 2's link goes down at tick CUT of the run (the plant's own tick: a stall
            // slips the grid behind the wall clock), for 0.2 s. TCP then retransmits after its
            // backoff, so the robot is lost for longer than the cut: 0.2-0.65 s in these runs.
            // The cut is at rest (the trapezoid moves from 1 s to 3 s): a robot lost for 0.6 s
            // while the load moves still breaks the grasp (0.14 m off at the end, in one run
            // cut at 2 s), which is an open issue of its own, not this link's.
            assert!(wait_for_tick(&d, CUT, Duration::from_secs(40)), "the run never reached tick {CUT}");
            ip(&["link", "set", &h.host_if(2), "down"]).unwrap();
            std::thread::sleep(Duration::from_millis(200));
            // The link is still down at this tick (the grid may slip, under load, behind the
            // 0.2 s of wall time).
            still_down.set(plant_tick(&d).unwrap());
            ip(&["link", "set", &h.host_if(2), "up"]).unwrap();
            let out = launcher.wait();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            assert_nothing_left(&d);
            (json(&dir.join("summary.json")), t)
        },
        |s, dir| {
            let robots = cotransport_record::summary::Table::read(&dir.join("robots.csv")).unwrap();
            let (tick, robot, safe) = (robots.col("tick"), robots.col("robot"), robots.col("safe"));
            let safe_ticks = |r: usize| -> Vec<u64> {
                (0..robots.rows())
                    .filter(|&i| robot[i] as usize == r && safe[i] == 1.0)
                    .map(|i| tick[i] as u64)
                    .collect()
            };
            let lost = safe_ticks(2);
            eprintln!("robot 2 in safe mode at ticks {:?}..{:?} ({} ticks)", lost.first(), lost.last(), lost.len());
            eprintln!("incidents: {}", s["incidents"]);
            // Detection: the watchdog holds robot 2 soon after the cut ...
            let first = *lost.iter().find(|&&t| t >= CUT).expect("robot 2 went to safe mode while its link was down");
            assert!((CUT..CUT + 100).contains(&first), "safe mode from tick {first}");
            // ... it recovers once the link is back (TCP retransmits what was queued) ...
            let episodes = |r: u64| -> Vec<(u64, u64)> {
                s["incidents"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|i| i["kind"] == "safe-mode" && i["robot"] == r)
                    .map(|i| (i["first_tick"].as_u64().unwrap(), i["last_tick"].as_u64().unwrap()))
                    .collect()
            };
            let cut = episodes(2).into_iter().find(|e| (CUT..CUT + 100).contains(&e.0)).expect("the cut's episode");
            let down = still_down.get();
            assert!((down..down + 1000).contains(&cut.1), "safe mode until tick {} (link down at {down})", cut.1);
            // ... and no robot loses its commands otherwise. Said plainly: one thing still can
            // make a remote robot late past the watchdog — a stall of the plant's core, on which
            // the network path runs (the bridge, Zenoh's threads), when the path needs more than
            // the period after it to drain (the plant waits one period). Such an episode must
            // begin within 50 ticks after a plant stall the plant itself reported, and is named
            // on stderr; any other fails the test.
            let stalls: Vec<u64> = s["incidents"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|i| i["kind"] == "plant-stall")
                .map(|i| i["last_tick"].as_u64().unwrap())
                .collect();
            for r in 1..=3u64 {
                for e in episodes(r).into_iter().filter(|e| *e != cut) {
                    let after_stall = stalls.iter().any(|&t| e.0 >= t && e.0 <= t + 50);
                    assert!(
                        after_stall,
                        "robot {r} in safe mode at ticks {}..{} without a plant stall before it",
                        e.0, e.1
                    );
                    eprintln!(
                        "robot {r} in safe mode at ticks {}..{}, after a plant stall (the limit above)",
                        e.0, e.1
                    );
                }
            }
            assert!(s["final_tracking_error_m"].as_f64().unwrap() < 3e-3, "{}", s["final_tracking_error_m"]);
            assert!(s["max_tracking_error_m"].as_f64().unwrap() < 0.1, "{}", s["max_tracking_error_m"]);
            assert_eq!(s["recorder"]["missed"], 0);
            check_transport(dir, s, &[1, 2, 3], 7000);
            // The cut link's backlog (0.2 s and more of samples) was not sent whole once the
            // link came back: only its newest few went out, the rest were skipped (the
            // controller bridged them from the sensor's integral, and the load still ended on
            // target above).
            // Over plain TCP the put blocked while the link was down and the backlog was skipped;
            // over TLS it does not block (measured, 2 runs: nothing skipped, one put failed with
            // the link, the other robots never left normal mode, above): either way the cut
            // shows in the bridge's counters (docs/ZENOH.md, "Nobody gets in").
            let bridges = s["transport"]["bridges"].as_array().unwrap();
            let robot2 = bridges.iter().find(|b| b["robot"] == 2).expect("robot 2's bridge");
            let (skipped, errors) = (robot2["skipped"].as_u64().unwrap(), robot2["errors"].as_u64().unwrap());
            assert!(skipped > 0 || errors > 0, "robot 2's backlog was sent whole: {robot2}");
        },
    );
    drop(h);
    assert!(namespaces_left(tag).is_empty());
}
