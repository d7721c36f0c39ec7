//! The recorder cannot be starved and is never silent (docs/DESIGN.md, "Lose nothing"), through real
//! processes: 64 robots with both cores loaded by other programs record every tick; a
//! recorder paused 3 s records everything when its buffer covers the pause and otherwise ends
//! the run with exit 4 and the missing ranges; a `/dev/shm` too small for the run is refused
//! before anything starts. No test here asserts a wall-clock time.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// `stress-ng --cpu 2` for the life of the value (killed by pid on drop), if installed.
struct Load(Option<Child>);

impl Load {
    fn start() -> Self {
        let c = Command::new("stress-ng")
            .args(["--cpu", "2", "--timeout", "120s", "--quiet"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        Self(c.ok())
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A live viewer that subscribes to every topic and then stops reading (its TCP window and
/// the server's socket buffer fill up): kept open until dropped.
struct StalledViewer {
    _socket: tungstenite::WebSocket<std::net::TcpStream>,
}

impl StalledViewer {
    /// Connects to the live view at `addr` once it listens, subscribes to every advertised
    /// channel, and never reads again.
    fn attach(addr: std::net::SocketAddr, launcher: &mut Started) -> Self {
        use tungstenite::client::IntoClientRequest;
        let t0 = Instant::now();
        let stream = loop {
            if let Ok(s) = std::net::TcpStream::connect(addr) {
                break s;
            }
            assert!(launcher.running(), "the run ended before its live view listened");
            assert!(t0.elapsed() < Duration::from_secs(60), "nothing listens on {addr}");
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut request = format!("ws://{addr}/").into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
        let (mut ws, _) = tungstenite::client::client(request, stream).expect("the live view's handshake");
        let channels = loop {
            let m = ws.read().expect("serverInfo and advertise");
            let v: serde_json::Value = match m {
                tungstenite::Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
                _ => continue,
            };
            if v["op"] == "advertise" {
                break v["channels"].as_array().unwrap().iter().map(|c| c["id"].as_u64().unwrap()).collect::<Vec<_>>();
            }
        };
        let subscriptions: Vec<serde_json::Value> =
            channels.iter().map(|&id| serde_json::json!({ "id": id, "channelId": id })).collect();
        let subscribe = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
        ws.send(tungstenite::Message::text(subscribe.to_string())).unwrap();
        Self { _socket: ws }
    }
}

#[test]
fn sixty_four_robots_on_loaded_cores_record_every_tick() {
    let _one = one_run_at_a_time();
    let load = Load::start();
    assert!(load.0.is_some(), "stress-ng is needed (./scripts/test installs it)");
    let d = domain("l");
    let (_t, dir) = tmp();
    // A viewer connected and stalled through the run changes nothing for it.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let fox = format!("127.0.0.1:{port}");
    let a = ["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--robots", "64", "--duration", "4", "--quiet"];
    let mut launcher = Started::spawn(&d, &[&a[..], &["--foxglove", fox.as_str()]].concat());
    let viewer = StalledViewer::attach(fox.parse().unwrap(), &mut launcher);
    let out = launcher.wait_clean();
    drop(viewer);
    drop(load);
    assert_nothing_left(&d);
    let s = json(&dir.join("summary.json"));
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(s["complete"], true, "{}", s["recorder"]);
    assert_eq!(s["recorder"]["missed"], 0, "{}", s["recorder"]);
    assert_eq!(s["recorder"]["ticks_recorded"], 4000);
}

/// A 6 s run whose recorder is paused 3 s from 1.5 s into it.
fn recorder_paused(tag: &str, dir: &Path, extra: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let _one = one_run_at_a_time();
    let d = domain(tag);
    let mut a = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--duration", "6", "--quiet"];
    a.extend_from_slice(extra);
    let launcher = Started::spawn(&d, &a);
    let t0 = Instant::now();
    while !dir.join("processes/epoch").exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the run never started");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(1700));
    let rec = processes_with(&format!("record --out {}", dir.display()));
    assert_eq!(rec.len(), 1, "one recorder: {rec:?}");
    // SAFETY: signals this test's own recorder by pid.
    unsafe { libc::kill(rec[0] as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs(3));
    // SAFETY: as above.
    unsafe { libc::kill(rec[0] as i32, libc::SIGCONT) };
    let out = launcher.wait();
    assert_nothing_left(&d);
    (out.status.code(), json(&dir.join("summary.json")), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_recorder_paused_3_s_loses_nothing_when_its_buffer_covers_it() {
    let (_t, dir) = tmp();
    let (code, s, err) = recorder_paused("b", &dir, &["--record-buffer", "4"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(s["complete"], true, "{}", s["recorder"]);
    assert_eq!(s["recorder"]["ticks_recorded"], 6000, "{}", s["recorder"]);
}

#[test]
fn a_recorder_paused_longer_than_its_buffer_ends_the_run_with_exit_4_and_says_what_is_missing() {
    let (_t, dir) = tmp();
    let (code, s, err) = recorder_paused("m", &dir, &["--record-buffer", "1"]);
    assert_eq!(code, Some(4), "a run that lost data never exits 0: {err}");
    assert!(err.contains("the recording is incomplete"), "{err}");
    assert_eq!(s["complete"], false);
    assert_eq!(s["ticks"], 6000, "ticks is the ticks run");
    let r = &s["recorder"];
    let gaps = r["gaps"].as_array().unwrap();
    let missed: u64 = gaps.iter().map(|g| g[1].as_u64().unwrap() - g[0].as_u64().unwrap() + 1).sum();
    assert_eq!(r["missed"].as_u64().unwrap(), missed, "{r}");
    assert_eq!(r["ticks_recorded"].as_u64().unwrap() + missed, 6000, "{r}");
    // A 3 s pause with a 1 s buffer: about 2 s lost, in one range.
    assert_eq!(gaps.len(), 1, "{r}");
    assert!((1500..2500).contains(&missed), "{r}");
}

#[test]
fn a_dev_shm_too_small_for_the_run_is_refused_before_anything_starts() {
    // A private mount namespace with a 1 MB tmpfs on /dev/shm.
    let (_t, dir) = tmp();
    let out_dir = dir.join("run");
    let (code, err) = run_on_a_small_tmpfs(Path::new("/dev/shm"), 1, &out_dir, "2");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("/dev/shm has 1.0 MiB free"), "{err}");
    assert!(err.contains("--record-buffer"), "it says how to fix it: {err}");
    assert!(!out_dir.exists(), "nothing started");
}

#[test]
fn a_disk_too_small_for_the_recording_is_refused_before_anything_starts() {
    // A private mount namespace with a 50 MB tmpfs where the run directory would go: a minute of
    // 3 robots records about 300 MB.
    let (_t, dir) = tmp();
    let disk = dir.join("small");
    std::fs::create_dir(&disk).unwrap();
    let out_dir = disk.join("run");
    let (code, err) = run_on_a_small_tmpfs(&disk, 50, &out_dir, "60");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("GB free, and this run's recording needs about 0.3 GB"), "{err}");
    assert!(err.contains("--out on a larger disk"), "it says how to fix it: {err}");
    assert!(!out_dir.exists(), "nothing started");
}

/// `cotransport run --duration SECONDS --out OUT` in a private mount namespace where `mount` is a
/// tmpfs of `mb` MB (needs root: `unshare -m`); its exit code and stderr.
fn run_on_a_small_tmpfs(mount: &Path, mb: u32, out: &Path, seconds: &str) -> (Option<i32>, String) {
    let probe = Command::new("unshare").args(["-m", "true"]).status();
    assert!(probe.is_ok_and(|s| s.success()), "unshare -m is needed (root): this test cannot run here");
    let script = format!(
        "mount -t tmpfs -o size={mb}M tmpfs {} && exec {} run --duration {seconds} --out {}",
        mount.display(),
        exe(),
        out.display()
    );
    let out = Command::new("unshare").args(["-m", "sh", "-c", &script]).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}
