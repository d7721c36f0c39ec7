//! A plant of the user's own (`examples/own-plant`, its own Cargo project: the run's robots and
//! load behind the hardware interface) started by `cotransport run --plant-program`: the program
//! really is what runs (seen in the process table); through it the paper's model gives the
//! simulator's run bit for bit with no late command, allocation-free, every tick recorded; the
//! second model, compliant grasps, is carried to the target by the paper's law (and `replay`
//! and `report` work on its recording); bad programs
//! are refused or named, with the documented exit codes, nothing left behind.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::Duration;

use common::*;
use cotransport_runtime::Domain;

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The example built as a user builds it ([`build_example`]); once per test binary.
fn own_plant() -> &'static Path {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| build_example("own-plant"))
}

/// The example's second program, the fake robot (built with it).
fn fake_robot() -> PathBuf {
    own_plant().with_file_name("fake-robot")
}

/// A fake robot process, killed by its pid when dropped (a failing test leaves none).
struct FakeRobot(std::process::Child);

impl FakeRobot {
    /// Starts it on `socket` for `seconds`, its report to `report`; once its socket exists.
    fn start(socket: &Path, seconds: &str, report: &Path) -> Self {
        let child = Command::new(fake_robot())
            .arg("--socket")
            .arg(socket)
            .args(["--scenario", "paper-trapezoid", "--seconds", seconds, "--watchdog-ms", "100", "--report"])
            .arg(report)
            .spawn()
            .expect("the fake robot");
        let robot = Self(child);
        let until = std::time::Instant::now() + Duration::from_secs(10);
        while !socket.exists() {
            assert!(std::time::Instant::now() < until, "the fake robot made no socket");
            std::thread::sleep(Duration::from_millis(10));
        }
        robot
    }

    /// Its report, once it has ended.
    fn report(mut self, report: &Path) -> serde_json::Value {
        let st = self.0.wait().unwrap();
        assert!(st.success(), "the fake robot failed: {st}");
        json(report)
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `cotransport run --plant-program own-plant` for `seconds` with `env`; while it runs,
/// whether the plant process is the program (its command line starts with the program's path).
fn run_own_plant(d: &Domain, dir: &Path, seconds: &str, env: &[(&str, &str)]) -> (Output, bool) {
    let program = own_plant().display().to_string();
    let args = ["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", seconds, "--plant-program"];
    let mut a = args.to_vec();
    a.push(&program);
    let started = Started::spawn_with_env(d, &a, env);
    assert!(wait_for_tick(d, 500, Duration::from_secs(30)), "the plant never reached tick 500");
    let is_program = processes_with(&format!("{program} --expect-recorder")).iter().any(|pid| {
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        String::from_utf8_lossy(&cmd).split('\0').next() == Some(program.as_str())
    });
    (started.wait_clean(), is_program)
}

#[test]
fn the_paper_model_through_a_plant_program_is_the_simulator_bit_for_bit() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let (d, dir) = (domain("p"), tmp.join("own"));
    let (out, is_program) = run_own_plant(&d, &dir, "3", &[]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert!(is_program, "the plant process was not the program");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["complete"], true, "every tick recorded: {}", s["recorder"]);
    // The program counts its allocations (plant_program::main refuses to run otherwise): none.
    assert_eq!(s["timing"]["allocations_per_tick"]["plant"], 0.0, "{}", s["timing"]);
    let sim = tmp.join("sim");
    let o = Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", "3", "--quiet", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    compare_with_simulator(&dir, &sim, 3);
}

#[test]
fn the_paper_law_carries_a_load_on_compliant_grasps_to_the_target() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let (d, dir) = (domain("c"), tmp.join("compliant"));
    let (out, is_program) = run_own_plant(&d, &dir, "6", &[("OWN_PLANT_MODEL", "compliant")]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert!(is_program);
    let s = json(&dir.join("summary.json"));
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {s}"));
    eprintln!(
        "compliant grasps: final tracking error {:.3} mm (max {:.1} mm), final squeeze error {:.3} N (max force error {:.2} N), late {}",
        f("final_tracking_error_m") * 1e3,
        f("max_tracking_error_m") * 1e3,
        f("final_squeeze_error_n"),
        f("max_force_error_n"),
        s["late_commands"]
    );
    assert_eq!(s["complete"], true);
    assert!(f("final_tracking_error_m") < 5e-3, "the load did not reach the target: {s}");
    assert!(f("final_squeeze_error_n") < 0.5, "the squeeze did not settle: {s}");
    // The tools read only the recording: replay finds every command the built-in law's, report
    // draws the run.
    let o = Command::new(exe()).arg("replay").arg(&dir).arg("--json").output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["first_difference"].is_null() && r["compared"].as_u64().unwrap() >= 3 * 5990, "{r}");
    let o = Command::new(exe()).arg("report").arg(&dir).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(dir.join("squeeze.png").exists() && dir.join("path.png").exists(), "{}", text(&o));
}

#[test]
fn bad_plant_programs_get_clear_errors() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let run_with = |tag: &str, program: &str, extra: &[&str]| {
        let d = domain(tag);
        let dir = tmp.join(tag);
        let mut a = vec!["--duration", "1", "--plant-program", program];
        a.extend_from_slice(extra);
        let out = run(&d, &dir, &a);
        assert_nothing_left(&d);
        out
    };

    // Refused before anything starts: exit 2, the flag and the problem named.
    let o = run_with("a", "/no/such/own-plant", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--plant-program /no/such/own-plant") && text(&o).contains("not found"), "{}", text(&o));
    let plain = tmp.join("plain");
    std::fs::write(&plain, "").unwrap();
    let o = run_with("b", plain.to_str().unwrap(), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("not executable"), "{}", text(&o));

    // Exits at once: the run fails, its stderr in the plant's log.
    let dies = script(&tmp, "dies", "echo 'own plant: no bus' >&2; exit 4");
    let o = run_with("d", &dies, &["--connect-timeout", "3"]);
    let said = text(&o);
    eprintln!("a plant program that exits at once: exit {:?}: {said}", o.status.code());
    assert!(!o.status.success(), "{said}");
    let log = std::fs::read_to_string(tmp.join("d/logs/plant.log")).unwrap();
    assert!(log.contains("own plant: no bus"), "its stderr is in its log: {log}");

    // Never makes the domain's services: stopped after --connect-timeout, named.
    let sleeps = script(&tmp, "sleeps", "exec sleep 60");
    let o = run_with("e", &sleeps, &["--connect-timeout", "2"]);
    let said = text(&o);
    eprintln!("a plant program that never starts: exit {:?}: {said}", o.status.code());
    assert_eq!(o.status.code(), Some(1), "{said}");
    assert!(said.contains("the run did not start") && said.contains("made no services"), "{said}");

    // Started by hand, not by a launcher: refused, exit 2, what to do said (the allocator check
    // before it is the controller program's code, tests/own_controller.rs).
    let d = domain("h");
    let o = Command::new(own_plant()).args(["--expect-recorder", "--domain", d.id()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("no launcher's configuration for me there"), "{}", text(&o));
    assert_nothing_left(&d);

    // Reads NaN from tick 500: a hardware fault, the run stops there with an emergency stop.
    let program = own_plant().display().to_string();
    let faulty = |tag: &str, fault: &str| {
        let (d, dir) = (domain(tag), tmp.join(tag));
        let a =
            ["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "2", "--plant-program", &program];
        let out = Started::spawn_with_env(&d, &a, &[("OWN_PLANT_FAULT", fault)]).wait_clean();
        assert_nothing_left(&d);
        (out, dir)
    };
    let (o, dir) = faulty("f", "nan:500");
    let said = text(&o);
    eprintln!("a plant program that reads NaN: exit {:?}: {said}", o.status.code());
    assert!(!o.status.success(), "{said}");
    assert_eq!(o.status.code(), Some(3), "the plant ended the run: {said}");
    assert!(
        said.contains("the hardware failed (tick 500: robot 1's force reading f_x is not a number; 1 fault(s) in all): emergency stop after tick 500"),
        "{said}"
    );
    let plant = json(&dir.join("processes/plant.json"));
    assert_eq!(plant["plant"]["hardware_faults"], 1, "{plant}");
    assert_eq!(plant["plant"]["ticks"], 501, "the faulty tick is the last: {plant}");

    // Reads a force beyond the sensor's rated range at tick 700: the same, the reading named.
    let (o, dir) = faulty("r", "range:700");
    let said = text(&o);
    eprintln!("a plant program that reads out of range: exit {:?}: {said}", o.status.code());
    assert_eq!(o.status.code(), Some(3), "the plant ended the run: {said}");
    assert!(
        said.contains(
            "tick 700: robot 2's force reading f_y = 2500 N is outside the hardware's range (|f_y| < 2000 N)"
        ),
        "{said}"
    );
    let plant = json(&dir.join("processes/plant.json"));
    assert_eq!(plant["plant"]["ticks"], 701, "the faulty tick is the last: {plant}");

    // Fails tick 600's write (a bus error): the same, the implementation's error named.
    let (o, _) = faulty("w", "write:600");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(3), "{said}");
    assert!(said.contains("tick 600: the write failed: the drive refused the set point (robot 3, code 5)"), "{said}");

    // Reads NaN before the start: nothing is published, the run does not start.
    let (o, _) = faulty("z", "nan:0");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(1), "{said}");
    assert!(
        said.contains("the run did not start")
            && said.contains(
                "the plant's hardware, before the start: tick 0: robot 1's force reading f_x is not a number"
            ),
        "{said}"
    );

    // Drives another number of robots than the scenario: refused before the start, exit 2.
    let (o, _) = faulty("n", "robots:4");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(2), "{said}");
    assert!(said.contains("the plant's hardware: it drives 4 robots, the scenario has 3"), "{said}");

    // Blocks 30 ms in tick 500's write (a simulation: its time waits): an overrun of the
    // plant's own, the grid slips by it, the run completes with the overrun on record.
    let (o, dir) = faulty("g", "stall:500:30");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let plant = json(&dir.join("processes/plant.json"));
    let p = &plant["plant"];
    eprintln!(
        "a plant program that overruns: stalls {}, slip {} ns, of it its own {} ns",
        p["stalls"], p["slip_ns"], p["slip_own_ns"]
    );
    let own = p["stalls"].as_array().unwrap().iter().any(|st| st["cause"] == "own" && st["tick"] == 501);
    assert!(own, "no overrun of the plant's own at tick 501: {p}");
    assert!(p["slip_own_ns"].as_u64().unwrap() >= 30_000_000, "{p}");
}

/// The fake robot — the paper's model as a process of its own, on its own clock that never
/// pauses, behind a socket — driven by the plant program (`OWN_PLANT_MODEL=fake:SOCKET`):
/// physical time, so the plant's grid never slips, and the paper's law carries the load over
/// two unsynchronized clocks. When the runtime stops calling it — at the run's end, or killed
/// mid-run — the fake robot goes safe by its own watchdog, never before its deadline (100 ms here, so
/// that the host's stalls of tens of milliseconds do not trip it mid-run).
#[test]
fn a_fake_robot_is_driven_in_physical_time_and_goes_safe_by_itself_when_the_runtime_stops() {
    let _one = one_run_at_a_time();
    let (_t, tmp) = tmp();
    let socket = tmp.join("robot.sock");
    let model = format!("fake:{}", socket.display());

    // A whole run: the robot outlives it, and goes safe once the plant stops writing.
    let report = tmp.join("fake-1.json");
    let robot = FakeRobot::start(&socket, "8", &report);
    let (d, dir) = (domain("k"), tmp.join("fake"));
    let (out, is_program) = run_own_plant(&d, &dir, "4", &[("OWN_PLANT_MODEL", &model)]);
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert!(is_program);
    let s = json(&dir.join("summary.json"));
    let plant = json(&dir.join("processes/plant.json"));
    let r = robot.report(&report);
    eprintln!(
        "the fake robot: final tracking error {:.3} mm, late {}, the plant's slip {} ns, overruns {}; the robot: {r}",
        s["final_tracking_error_m"].as_f64().unwrap() * 1e3,
        s["late_commands"],
        plant["plant"]["slip_ns"],
        plant["plant"]["overruns"]
    );
    assert_eq!(plant["plant"]["slip_ns"], 0, "physical time slipped: {}", plant["plant"]);
    assert!(s["final_tracking_error_m"].as_f64().unwrap() < 5e-3, "{s}");
    assert!(r["commands"].as_u64().unwrap() >= 3900, "{r}");
    assert!(!r["went_safe_at_step"].is_null(), "the robot never went safe after the run: {r}");
    // Never before its deadline (how long after it depends on the machine: printed, not judged).
    let silence = r["silence_before_safe_ms"].as_f64().unwrap();
    assert!(silence >= 100.0, "it went safe {silence} ms after the last command, before its deadline: {r}");

    // Hardware without ground truth, as real robots are (the driver hides the fake robot's),
    // that overruns: 30 ms in tick 1500's write. The grid does not slip; the overrun is an
    // incident, not the controllers' stall; the load's figures are unknown (null), the robots'
    // own remain; the recording says so, as readers no one here wrote see it; report and replay
    // work on it.
    let report = tmp.join("fake-3.json");
    let robot = FakeRobot::start(&socket, "8", &report);
    let (d, dir) = (domain("m"), tmp.join("blind"));
    let env =
        [("OWN_PLANT_MODEL", model.as_str()), ("OWN_PLANT_GROUND_TRUTH", "none"), ("OWN_PLANT_FAULT", "stall:1500:30")];
    let (out, _) = run_own_plant(&d, &dir, "4", &env);
    assert_nothing_left(&d);
    let said = text(&out);
    assert_eq!(out.status.code(), Some(0), "{said}");
    drop(robot);
    assert!(said.contains("load                unknown: the plant has no ground truth"), "{said}");
    let s = json(&dir.join("summary.json"));
    let plant = json(&dir.join("processes/plant.json"));
    eprintln!("no ground truth, an overrun: incidents {}, plant {}", s["incidents"], plant["plant"]["overruns"]);
    assert_eq!(s["ground_truth"], false, "{s}");
    for unknown in [
        "final_tracking_error_m",
        "max_tracking_error_m",
        "rms_tracking_error_m",
        "max_path_deviation_m",
        "max_squeeze_error_n",
    ] {
        assert!(s[unknown].is_null(), "{unknown} should be unknown: {s}");
    }
    assert!(s["final_load_pose"].as_array().unwrap().iter().all(|v| v.is_null()), "{s}");
    assert!(
        s["max_force_error_n"].as_f64().unwrap().is_finite() && s["max_contact_angle_deg"].as_f64().is_some(),
        "{s}"
    );
    assert_eq!(plant["plant"]["slip_ns"], 0, "physical time slipped: {}", plant["plant"]);
    assert_eq!(plant["plant"]["physical_time"], true, "{}", plant["plant"]);
    let incidents = s["incidents"].as_array().unwrap();
    // (The machine's own stalls are overruns too on physical time: the one of tick 1501 is the program's.)
    let overrun = incidents
        .iter()
        .find(|i| {
            i["kind"] == "overrun" && i["first_tick"].as_u64() <= Some(1501) && i["last_tick"].as_u64() >= Some(1501)
        })
        .unwrap_or_else(|| panic!("no overrun at tick 1501: {s}"));
    assert!(overrun["duration_ms"].as_f64().unwrap() >= 25.0, "{overrun}");
    let within = |i: &serde_json::Value| {
        i["first_tick"].as_u64() >= overrun["first_tick"].as_u64()
            && i["last_tick"].as_u64() <= overrun["last_tick"].as_u64()
    };
    assert!(
        !incidents.iter().any(|i| i["kind"] == "controller-stall" && within(i)),
        "the overrun's late commands charged to a controller: {s}"
    );
    let judged = judge_bag(&dir, 3);
    assert_eq!(judged["ground_truth"], false, "{judged}");
    assert_eq!(judged["topics"]["/load/pose"], 0, "{judged}");
    assert_eq!(judged["telemetry_checked"], 4000, "{judged}");
    let o = Command::new(exe()).args(["report", dir.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("| final tracking error | unknown |") && !md.contains("NaN"), "{md}");
    let o = Command::new(exe()).args(["replay", dir.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success() && text(&o).contains("identical"), "{}", text(&o));

    // The plant killed mid-run: the robot goes safe by itself.
    let report = tmp.join("fake-2.json");
    let robot = FakeRobot::start(&socket, "6", &report);
    let (d, dir) = (domain("l"), tmp.join("killed"));
    let program = own_plant().display().to_string();
    let a = ["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "4", "--plant-program", &program];
    let started = Started::spawn_with_env(&d, &a, &[("OWN_PLANT_MODEL", &model)]);
    assert!(wait_for_tick(&d, 1500, Duration::from_secs(30)), "the plant never reached tick 1500");
    for pid in processes_with(&format!("{program} --expect-recorder")) {
        signal(pid, libc::SIGKILL);
    }
    let out = started.wait_clean();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(3), "the plant died: {}", text(&out));
    let r = robot.report(&report);
    eprintln!("the plant killed: the robot {r}");
    let (safe, steps) = (r["went_safe_at_step"].as_u64().unwrap(), r["steps"].as_u64().unwrap());
    assert!(safe < steps && r["commands"].as_u64().unwrap() >= 1400, "{r}");
    // Never before its deadline (how long after it depends on the machine: printed, not judged).
    let silence = r["silence_before_safe_ms"].as_f64().unwrap();
    assert!(silence >= 100.0, "it went safe {silence} ms after the last command, before its deadline: {r}");
}
