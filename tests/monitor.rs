//! `cotransport monitor`: its rendering against recorded runs (ratatui's test backend), its
//! live feed attached to real runs (what it shows must be what the recorder recorded), and a
//! headless check in tmux that reads the screen of the interactive dashboard.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use cotransport_tools::monitor::{render_text, MonitorState};

fn summary(dir: &Path) -> serde_json::Value {
    json(&dir.join("summary.json"))
}

/// The dashboard's line of robot `r` (1-based), split into its cells.
fn robot_cells(screen: &str, r: usize) -> Vec<String> {
    screen
        .lines()
        .map(|l| l.trim_matches('│').split_whitespace().map(str::to_string).collect::<Vec<_>>())
        .find(|c| c.len() == 14 && c[0] == r.to_string())
        .unwrap_or_else(|| panic!("no line for robot {r} in\n{screen}"))
}

/// The incidents panel: how many it says there are, and the lines it lists.
fn incident_panel(screen: &str) -> (usize, Vec<String>) {
    let mut lines = screen.lines().skip_while(|l| !l.starts_with("┌ incidents"));
    let title = lines.next().unwrap_or_else(|| panic!("no incidents panel in\n{screen}"));
    let count = title
        .strip_prefix("┌ incidents: ")
        .and_then(|t| t.split([' ', ',']).next())
        .map_or(0, |n| n.parse().unwrap_or_else(|_| panic!("{title}")));
    let listed = lines
        .take_while(|l| l.starts_with('│'))
        .map(|l| l.trim_matches('│').trim().to_string())
        .filter(|l| !l.is_empty() && l != "none so far")
        .collect();
    (count, listed)
}

/// The summary's incidents as the dashboard writes them.
fn described(dir: &Path) -> Vec<String> {
    cotransport_record::Summary::read_run_dir(dir).unwrap().incidents.iter().map(|i| i.describe()).collect()
}

fn pose_line(s: &serde_json::Value) -> String {
    let p: Vec<f64> = s["final_load_pose"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    format!("{:+.4} rad  {:+.4} m  {:+.4} m", p[0], p[1], p[2])
}

#[test]
fn monitor_renders_a_recorded_simulated_run() {
    let (_t, dir) = tmp();
    let out = Command::new(exe())
        .args(["sim", "paper-trapezoid-async-0.4", "--out", dir.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    let st = MonitorState::from_run_dir(&dir).unwrap();
    let screen = render_text(&st, 120, 36);
    assert!(screen.contains("paper-trapezoid-async-0.4 · sim · 3 robots"), "{screen}");
    assert!(screen.contains("tick 9999 / 10000"), "{screen}");
    assert!(screen.contains("ticks seen 10000 (from tick 0)   missed 0"), "{screen}");
    assert!(screen.contains("ended — recorded run, 10000 ticks, 0 late commands"), "{screen}");
    // The load's last pose and the run's largest tracking error are the summary's.
    assert!(screen.contains(&pose_line(&s)), "final pose {} not in\n{screen}", pose_line(&s));
    let max_mm = s["max_tracking_error_m"].as_f64().unwrap() * 1e3;
    assert!(screen.contains(&format!("(max {max_mm:.3} mm)")), "max tracking error {max_mm:.3} mm not in\n{screen}");
    // The largest contact angle over the robots is the summary's; every robot is in normal
    // mode with no late or rejected command; a simulation has no round trips.
    let angles: Vec<f64> = (1..=3).map(|r| robot_cells(&screen, r)[5].parse().unwrap()).collect();
    let max_angle = s["max_contact_angle_deg"].as_f64().unwrap();
    assert_eq!(format!("{:.2}", angles.iter().copied().fold(0.0, f64::max)), format!("{max_angle:.2}"));
    assert!(angles.iter().all(|&a| a > 0.0), "the skewed run tilts every force: {angles:?}");
    for r in 1..=3 {
        let c = robot_cells(&screen, r);
        assert_eq!(&c[8..12], ["0", "0", "ok", "—"], "robot {r}: {c:?}");
    }
    // The path plot is drawn (braille points) with its legend.
    assert!(screen.contains("load path (x, y) [m] vs desired") && screen.contains("desired"));
    assert!(screen.chars().any(|c| ('\u{2801}'..='\u{28ff}').contains(&c)), "no plotted path in\n{screen}");
}

#[test]
fn monitor_replays_a_faulted_real_time_recording() {
    let d = domain("m");
    let (_t, dir) = tmp();
    let out = run(&d, &dir, &["--duration", "2", "--fault", "kill:robot=2,at=1.0", "--restart", "never"]);
    assert!(out.status.success(), "the run completes: {}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&d);
    let s = summary(&dir);
    let late = s["timing"]["late_per_robot"].as_array().unwrap().clone();
    let st = MonitorState::from_run_dir(&dir).unwrap();
    let screen = render_text(&st, 120, 36);
    let c2 = robot_cells(&screen, 2);
    assert_eq!(c2[10], "SAFE", "robot 2 is held in safe mode: {c2:?}\n{screen}");
    assert_eq!(c2[8], late[1].to_string(), "robot 2's late commands");
    assert!(late[1].as_u64().unwrap() > 900, "robot 2 missed the second half: {late:?}");
    let c1 = robot_cells(&screen, 1);
    assert_eq!(c1[10], "ok");
    // Robot 1's round trips come from the recorded histogram.
    let p99 = s["timing"]["round_trip_us"]["p99"].as_f64().unwrap();
    assert!(p99 > 0.0);
    assert!(screen.contains("round trip [µs] p50 "), "{screen}");
    assert!(screen.contains(&pose_line(&s)), "{screen}");
    // The incidents are the summary's, the latest first.
    let all = described(&dir);
    let (count, listed) = incident_panel(&screen);
    assert_eq!(count, all.len(), "{screen}");
    let latest: Vec<String> = all.iter().rev().take(3).cloned().collect();
    assert_eq!(listed, latest, "{screen}");
    assert!(all.iter().any(|i| i.starts_with("safe-mode robot 2 ")), "{all:?}");
    assert!(all.iter().any(|i| i.starts_with("controller-stall robot 2 ")), "{all:?}");
}

/// Waits until the launcher of `d` has written its descriptor.
fn wait_descriptor(d: &cotransport_runtime::Domain) {
    let t = Instant::now();
    while !d.root().join("run.json").exists() {
        assert!(t.elapsed() < Duration::from_secs(20), "the run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn monitor_attached_live_sees_what_the_recorder_records_and_releases_the_domain() {
    let d = domain("n");
    let (_t, dir) = tmp();
    let launcher = Started::spawn(
        &d,
        &[
            "run",
            "--domain",
            d.id(),
            "--out",
            dir.to_str().unwrap(),
            "--duration",
            "3",
            "--fault",
            "kill:robot=3,at=1.5",
            "--restart",
            "never",
        ],
    );
    wait_descriptor(&d);
    let monitor = Command::new(exe())
        .args(["monitor", d.id(), "--batch", "--last-only", "--interval-ms", "100"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _guard = KillOnDrop(monitor.id());
    let mon = monitor.wait_with_output().unwrap();
    let out = launcher.wait();
    let screen = String::from_utf8_lossy(&mon.stdout).to_string();
    assert!(mon.status.success(), "monitor failed: {}\n{screen}", String::from_utf8_lossy(&mon.stderr));
    assert!(out.status.success(), "the run completes: {}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&d);
    let s = summary(&dir);
    assert!(screen.contains("ended — the run finished: 3000 ticks"), "{screen}");
    assert!(screen.contains(&format!("· {} · paper-trapezoid · lockstep · 3 robots", d.id())), "{screen}");
    assert!(screen.contains("tick 2999 / 3000"), "{screen}");
    assert!(
        screen.contains(&pose_line(&s)),
        "the monitor's last pose is the recorded one ({})\n{screen}",
        pose_line(&s)
    );
    let late = s["timing"]["late_per_robot"].as_array().unwrap().clone();
    for r in 1..=3 {
        let c = robot_cells(&screen, r);
        assert_eq!(c[8], late[r - 1].to_string(), "robot {r}'s late commands: {c:?}");
        assert_eq!(c[10], if r == 3 { "SAFE" } else { "ok" }, "robot {r}: {c:?}");
        assert_ne!(c[11], "—", "robot {r}'s round trips were timed: {c:?}");
    }
    // What it saw of the robots' incidents is what the summary derives from the series:
    // robot 3 silent and in safe mode from its death to the end.
    let (count, listed) = incident_panel(&screen);
    assert!(count >= 2, "{screen}");
    let all = described(&dir);
    for l in listed.iter().filter(|l| l.contains(" robot ")) {
        assert!(all.contains(l), "{l} is not in the summary's {all:?}");
    }
    assert!(all.iter().any(|i| i.starts_with("safe-mode robot 3 ")), "{all:?}");
    // The monitor observed the whole run from its first ticks, missed none, and the
    // recorder (another observer beside it) recorded every tick.
    assert!(screen.contains("missed 0"), "{screen}");
    assert_eq!(s["recorder"]["missed"], 0);
    assert_eq!(s["recorder"]["ticks_recorded"], 3000);
}

#[test]
fn monitor_errors_name_the_problem_and_exit_2() {
    let out = Command::new(exe()).args(["monitor", "zz-nope", "--wait", "0.2"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("domain zz-nope has no run descriptor"), "{err}");
    let out = Command::new(exe()).args(["monitor", "--from", "/nonexistent-run"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent-run is not a run directory"));
    let out = Command::new(exe()).args(["monitor", "--from", "/tmp", "--size", "20x5"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--size 20x5: expected COLUMNSxROWS"));
}

/// Kills a process by pid on drop (a test that fails midway leaves nothing running).
struct KillOnDrop(u32);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // SAFETY: signals a process this test started, by pid (harmless if it has ended).
        unsafe { libc::kill(self.0 as i32, libc::SIGKILL) };
    }
}

/// Pids of the monitor processes attached to domain `id` (not the tmux server that started
/// one, whose command line names it too).
fn monitors_of(id: &str) -> Vec<u32> {
    processes_with(&format!("monitor {id} --interval-ms"))
        .into_iter()
        .filter(|pid| std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| c.starts_with(exe().as_bytes())))
        .collect()
}

/// A private tmux server, killed on drop.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn cmd(&self, args: &[&str]) -> std::process::Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux is installed (.ci/run installs it)")
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.cmd(&["capture-pane", "-p", "-t", "mon"]).stdout).to_string()
    }

    fn wait_screen(&self, what: &str, limit: Duration) -> String {
        let t = Instant::now();
        loop {
            let s = self.screen();
            if s.contains(what) || t.elapsed() > limit {
                return s;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd(&["kill-server"]);
    }
}

#[test]
fn monitor_in_tmux_shows_the_live_run_survives_its_end_and_quits_on_q() {
    let d = domain("o");
    let (_t, dir) = tmp();
    let launcher = Started::spawn(&d, &["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "4"]);
    wait_descriptor(&d);
    // Attach mid-run, when the loops are past their warm-up: a monitor connecting then must not
    // make the real-time processes allocate (it reads the recorder's relay, not their services).
    std::thread::sleep(Duration::from_millis(1500));
    let tmux = Tmux { socket: format!("cotransport-test-{}", d.id()) };
    let cmd = format!("exec {} monitor {} --interval-ms 100", exe(), d.id());
    let st = tmux.cmd(&["new-session", "-d", "-s", "mon", "-x", "120", "-y", "36", &cmd]);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let running = tmux.wait_screen("% running", Duration::from_secs(15));
    assert!(running.contains("% running"), "the dashboard never showed a running tick:\n{running}");
    assert!(running.contains(&format!("cotransport monitor · {}", d.id())), "{running}");
    assert_eq!((1..=3).map(|r| robot_cells(&running, r)[10].clone()).collect::<Vec<_>>(), ["ok", "ok", "ok"]);
    let out = launcher.wait();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ended = tmux.wait_screen("the run finished: 4000 ticks", Duration::from_secs(10));
    assert!(ended.contains("ended — the run finished: 4000 ticks"), "the monitor did not say the run ended:\n{ended}");
    // It keeps its picture after the end and has released the domain.
    assert!(ended.contains("tick 3999 / 4000"), "{ended}");
    assert_nothing_left(&d);
    let s = summary(&dir);
    assert_eq!(s["timing"]["allocations_per_tick"]["plant"], 0.0, "{}", s["timing"]);
    assert_eq!(s["timing"]["allocations_per_tick"]["controller_max"], 0.0, "{}", s["timing"]);
    let monitors = monitors_of(d.id());
    assert_eq!(monitors.len(), 1, "the monitor is still up after the run");
    tmux.cmd(&["send-keys", "-t", "mon", "q"]);
    let t = Instant::now();
    while !monitors_of(d.id()).is_empty() {
        assert!(t.elapsed() < Duration::from_secs(5), "q did not quit the monitor");
        std::thread::sleep(Duration::from_millis(50));
    }
}
