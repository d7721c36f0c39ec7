//! Nobody gets in (docs/ZENOH.md, "Nobody gets in"): a run over Zenoh is mutual TLS with the
//! run's certificates and access control by identity. Intruders — Zenoh's own Python peer
//! (tests/python/intruder.py), at the plant's endpoint while the paper's trapezoid runs — over
//! plain TCP, TLS without a certificate, TLS with a certificate of another CA, a certificate of
//! the run's CA that names no one (an identity access control cannot read), and a valid
//! `robot-3` certificate going for robot 2's keys: none receives another robot's sample, none
//! has an admission, a history or a command accepted, and the run ends where the simulator's
//! does. The same intruder with `--insecure` reads every robot and reaches the bridges: what the
//! flag gives away, measured. Bad certificates get exit 2 before anything starts, naming the
//! file and the fix. No test here asserts a wall-clock time.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use cotransport_runtime::Domain;
use serde_json::Value;

/// `cotransport certs --out DIR --robots 3`.
fn make_certs(dir: &Path) {
    let out = Command::new(exe()).args(["certs", "--out", dir.to_str().unwrap(), "--robots", "3"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `cotransport run` over Zenoh in `d` into `dir` with `extra` flags, in the background, once
/// something listens on the plant's loopback endpoint.
fn start_run(d: &Domain, dir: &Path, extra: &[&str]) -> (Started, u16) {
    let port = cotransport_runtime::net::default_port(d);
    let mut args = vec!["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--transport", "zenoh", "--quiet"];
    args.extend_from_slice(extra);
    let mut run = Started::spawn(d, &args);
    wait_listening(port, &mut run);
    (run, port)
}

/// Waits until something listens on the loopback port (the plant's bridge is up).
fn wait_listening(port: u16, run: &mut Started) {
    let until = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(run.running(), "the run ended before it listened");
        assert!(Instant::now() < until, "nothing listened on {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// An intruder for `seconds`: `endpoint`, optionally a CA to trust and a certificate of its own.
struct Intruder {
    what: &'static str,
    child: Child,
}

impl Intruder {
    fn start(what: &'static str, endpoint: &str, d: &Domain, tls: &[(&str, PathBuf)], seconds: f64) -> Self {
        Self::start_in(None, what, endpoint, d, tls, seconds)
    }

    /// The same in network namespace `netns` (another host).
    fn start_in(
        netns: Option<&str>,
        what: &'static str,
        endpoint: &str,
        d: &Domain,
        tls: &[(&str, PathBuf)],
        seconds: f64,
    ) -> Self {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/intruder.py");
        let mut cmd = in_netns(netns, "python3");
        cmd.arg(script).args(["--endpoint", endpoint, "--domain", d.id(), "--robot", "2"]);
        cmd.args(["--seconds", &seconds.to_string()]);
        for (flag, path) in tls {
            cmd.arg(flag).arg(path);
        }
        let child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("python3 with eclipse-zenoh");
        Self { what, child }
    }

    /// Its report (it exits by itself after its seconds).
    fn report(self) -> (&'static str, Value) {
        let out = self.child.wait_with_output().unwrap();
        assert!(out.status.success(), "{}: {}", self.what, String::from_utf8_lossy(&out.stderr));
        (self.what, serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{}: {e}", self.what)))
    }
}

/// `program`, in network namespace `netns` if one is given.
fn in_netns(netns: Option<&str>, program: &str) -> Command {
    match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns, program]);
            c
        }
        None => Command::new(program),
    }
}

/// An intruder's TLS files (`--ca`, `--cert`, `--key` and their paths).
type TlsFiles = Vec<(&'static str, PathBuf)>;

/// The intruders, each for 3 s, at the plant's endpoint `host:port` (from network namespace
/// `netns` if given): plain TCP; TLS without a certificate; another CA's robot-2 certificate;
/// (with `nameless`) a certificate of the run's CA naming no one (`nobody.pem` in `ours`); and
/// robot 3's own certificate going for robot 2. Those with a certificate trust the run's CA.
fn start_intruders(
    netns: Option<&str>,
    host: &str,
    port: u16,
    d: &Domain,
    ours: &Path,
    theirs: &Path,
    nameless: bool,
) -> Vec<Intruder> {
    let (tls, tcp) = (format!("tls/{host}:{port}"), format!("tcp/{host}:{port}"));
    let ca = ("--ca", ours.join("ca.pem"));
    let with = |dir: &Path, stem: &str| {
        vec![ca.clone(), ("--cert", dir.join(format!("{stem}.pem"))), ("--key", dir.join(format!("{stem}.key")))]
    };
    let mut kinds: Vec<(&'static str, &str, TlsFiles)> = vec![
        ("plain TCP", &tcp, Vec::new()),
        ("TLS without a certificate", &tls, vec![ca.clone()]),
        ("TLS with another CA's robot-2 certificate", &tls, with(theirs, "robot-2")),
    ];
    if nameless {
        kinds.push(("the run's CA's certificate naming no one", &tls, with(ours, "nobody")));
    }
    kinds.push(("robot-3's certificate going for robot 2", &tls, with(ours, "robot-3")));
    kinds.into_iter().map(|(what, endpoint, files)| Intruder::start_in(netns, what, endpoint, d, &files, 3.0)).collect()
}

/// What no intruder may get: another robot's sample (robot 3's certificate may see what robot 3
/// may see, nothing of robots 1 and 2; the others nothing at all, not even the plant's token), an
/// answer on robot 2's admission or history. It did try (it published commands throughout).
fn assert_kept_out(what: &str, r: &Value) {
    let samples = r["samples"].as_object().unwrap();
    for robot in ["1", "2"] {
        assert!(!samples.contains_key(robot), "{what} received robot {robot}'s samples: {r}");
    }
    if what.starts_with("robot-3") {
        assert!(samples.keys().all(|k| k == "3"), "{what}: {r}");
        // It got in (a valid certificate): what it was kept from, the access control kept it from.
        assert_eq!(r["plant_token_seen"], 1, "{what} never reached the plant, so its refusals prove nothing: {r}");
    } else {
        assert!(samples.is_empty(), "{what}: {r}");
        assert_eq!(r["plant_token_seen"], 0, "{what} reached the plant: {r}");
    }
    assert_eq!(r["admit_replies"], 0, "{what} was answered on robot 2's admission: {r}");
    assert_eq!(r["history_replies"], 0, "{what} was answered robot 2's history: {r}");
    assert!(r["commands_sent"].as_u64().unwrap() > 100, "{what}: {r}");
}

/// How far the run of summary `s` ended from the simulator's run of the same `seconds` [m]: a
/// lockstep run without late commands ends there exactly.
fn apart_from_simulator(s: &Value, seconds: &str) -> f64 {
    let (_u, sim_dir) = tmp();
    let sim = simulated(&sim_dir, seconds);
    let (p, q) = (&s["final_load_pose"], &sim["final_load_pose"]);
    let d = |i: usize| p[i].as_f64().unwrap() - q[i].as_f64().unwrap();
    d(1).hypot(d(2))
}

/// The simulator's summary of the same run (its end: a lockstep run without late commands ends
/// there exactly).
fn simulated(dir: &Path, duration: &str) -> Value {
    let out = Command::new(exe())
        .args(["sim", "paper-trapezoid", "--duration", duration, "--out", dir.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    json(&dir.join("summary.json"))
}

fn bridge(s: &Value, robot: u64) -> &Value {
    s["transport"]["bridges"].as_array().unwrap().iter().find(|b| b["robot"] == robot).expect("the robot's bridge")
}

#[test]
fn intruders_at_the_plants_endpoint_get_nothing_and_move_nothing() {
    let _one = one_run_at_a_time();
    let (_c, tmpdir) = tmp();
    let (ours, theirs) = (tmpdir.join("ours"), tmpdir.join("theirs"));
    make_certs(&ours);
    make_certs(&theirs);
    // A certificate of the run's own CA that names no identity: access control cannot read who
    // it is, and must deny it.
    cotransport_certs::issue(&ours, None, "nobody", &cotransport_certs::MakeOptions::valid_for_days(0, Vec::new(), 1))
        .unwrap();
    let d = domain("zt");
    let (_t, dir) = tmp();
    let (run, port) = start_run(&d, &dir, &["--certs", ours.to_str().unwrap(), "--duration", "8"]);
    let intruders = start_intruders(None, "127.0.0.1", port, &d, &ours, &theirs, true);
    // An unauthenticated client chooses the server's key exchange: the plant offers only the
    // fast ones (transport-zenoh's install_tls_provider; P-384 cost ~1 ms a refused handshake).
    let default = key_exchange_with(port, None);
    assert!(default.as_deref().is_some_and(|k| k.starts_with("X25519")), "OpenSSL's default got {default:?}");
    assert_eq!(key_exchange_with(port, Some("P-384")), None, "the plant agreed to P-384");
    for (what, r) in intruders.into_iter().map(Intruder::report) {
        eprintln!("{what}: {r}");
        assert_kept_out(what, &r);
    }
    let out = run.wait_clean();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    // The plant's log keeps what Zenoh refused (its own words, Zenoh 1.10): each handshake and
    // the identity its access control could not read.
    let log = std::fs::read_to_string(dir.join("logs/plant.log")).unwrap();
    eprintln!(
        "the plant's log of the links:\n{}",
        log.lines().filter(|l| l.contains("zenoh")).collect::<Vec<_>>().join("\n")
    );
    for refused in [
        "received corrupt message",               // plain TCP at a TLS endpoint
        "peer sent no certificates",              // TLS without a certificate
        "invalid peer certificate: BadSignature", // another CA's
        "did not match any configured ACL subject. Default permission `Deny`", // naming no one
    ] {
        assert!(log.contains(refused), "the plant's log lacks '{refused}':\n{log}");
    }
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["transport"]["secure"], true);
    // No intruder's command, token or query reached a bridge, and every controller was its
    // robot's own.
    for robot in 1..=3 {
        let b = bridge(&s, robot);
        assert_eq!(b["refused"], 0, "robot {robot}'s bridge saw foreign commands: {b}");
        assert_eq!(b["malformed"], 0, "{b}");
        assert!(b["commands"].as_u64().unwrap() > 7000, "{b}");
    }
    // The load went where it goes without intruders.
    let apart = apart_from_simulator(&s, "8");
    eprintln!("late commands {}, end {:.6} mm from the simulator's", s["late_commands"], apart * 1e3);
    assert!(apart < 1e-4, "ends {:.4} mm from the simulator's end", apart * 1e3);
}

/// What `--insecure` gives away: the same intruder over plain TCP reads every robot's state, is
/// answered robot 2's history and admission, and its commands reach robot 2's bridge (which
/// refuses them only because another controller holds the robot).
#[test]
fn an_insecure_run_admits_the_intruder() {
    let _one = one_run_at_a_time();
    let d = domain("zi");
    let (_t, dir) = tmp();
    let (run, port) = start_run(&d, &dir, &["--insecure", "--duration", "6"]);
    // Once the run's controllers hold their robots: the intruder then takes nothing but what
    // the flag gives away to anyone (one that comes first is admitted: docs/ZENOH.md).
    assert!(wait_for_tick(&d, 300, Duration::from_secs(30)), "the run never ticked");
    let (what, r) = Intruder::start("plain TCP", &format!("tcp/127.0.0.1:{port}"), &d, &[], 2.0).report();
    eprintln!("{what} (--insecure): {r}");
    let out = run.wait_clean();
    assert_nothing_left(&d);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    for robot in ["1", "2", "3"] {
        assert!(r["samples"][robot].as_u64().unwrap_or(0) > 100, "robot {robot}'s samples: {r}");
    }
    assert!(r["history_replies"].as_u64().unwrap() >= 1, "{r}");
    assert!(r["admit_replies"].as_u64().unwrap() >= 1, "{r}");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["transport"]["secure"], false);
    let b = bridge(&s, 2);
    eprintln!("robot 2's bridge: {b}");
    assert!(b["refused"].as_u64().unwrap() > 100, "the intruder's commands did not reach the bridge: {b}");
}

/// A bad certificate directory: exit 2 before anything starts, naming the file and the fix.
#[test]
fn bad_certificates_are_refused_with_exit_2_naming_the_file() {
    let (_c, tmpdir) = tmp();
    let good = tmpdir.join("good");
    make_certs(&good);
    let other = tmpdir.join("other");
    make_certs(&other);
    let variant = |name: &str, change: &dyn Fn(&Path)| -> PathBuf {
        let dir = tmpdir.join(name);
        std::fs::create_dir(&dir).unwrap();
        for e in std::fs::read_dir(&good).unwrap().flatten() {
            std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
        }
        change(&dir);
        dir
    };
    use std::os::unix::fs::PermissionsExt;
    let expired = tmpdir.join("expired");
    let now = time::OffsetDateTime::now_utc();
    let opts = cotransport_certs::MakeOptions {
        robots: 3,
        hosts: Vec::new(),
        not_before: now - time::Duration::days(10),
        not_after: now - time::Duration::days(1),
    };
    cotransport_certs::make(&expired, &opts).unwrap();
    let cases: Vec<(PathBuf, String)> = vec![
        (
            variant("swapped", &|d| {
                std::fs::copy(d.join("robot-3.pem"), d.join("robot-2.pem")).unwrap();
                std::fs::copy(d.join("robot-3.key"), d.join("robot-2.key")).unwrap();
            }),
            "robot-2.pem is the certificate of 'robot-3', not of 'robot-2'".into(),
        ),
        (
            variant("open", &|d| {
                std::fs::set_permissions(d.join("robot-1.key"), std::fs::Permissions::from_mode(0o644)).unwrap()
            }),
            "robot-1.key: private key permissions 0644 are too open (readable by others); run `chmod 600".into(),
        ),
        (
            variant("wrong-ca", &|d| {
                std::fs::copy(other.join("ca.pem"), d.join("ca.pem")).unwrap();
            }),
            "plant.pem is not signed by the CA in".into(),
        ),
        (variant("no-key", &|d| std::fs::remove_file(d.join("plant.key")).unwrap()), "plant.key: ".into()),
        (expired.clone(), "ca.pem is valid from".into()),
    ];
    for (dir, want) in cases {
        let d = domain("zc");
        // --out names an earlier run's directory: refused before anything starts, it stays whole.
        let (_t, out_dir) = tmp();
        for f in ["run.json", "summary.json", "recording.mcap"] {
            std::fs::write(out_dir.join(f), "the earlier run").unwrap();
        }
        let out = run(&d, &out_dir, &["--transport", "zenoh", "--certs", dir.to_str().unwrap(), "--duration", "1"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", dir.display());
        assert!(err.contains(&want), "{}: wanted '{want}' in: {err}", dir.display());
        for f in ["run.json", "summary.json", "recording.mcap"] {
            let kept = std::fs::read_to_string(out_dir.join(f)).unwrap_or_default();
            assert_eq!(kept, "the earlier run", "{f} of the earlier run in --out was touched");
        }
        assert_nothing_left(&d);
    }
    // Valid now, but not until the run would end: refused, not left to close the links halfway.
    let short = tmpdir.join("short");
    let opts = cotransport_certs::MakeOptions { not_after: now + time::Duration::hours(1), ..opts };
    cotransport_certs::make(
        &short,
        &cotransport_certs::MakeOptions { not_before: now - time::Duration::minutes(1), ..opts },
    )
    .unwrap();
    let d = domain("zc");
    let (_t, out_dir) = tmp();
    let out = run(
        &d,
        &out_dir,
        &["--transport", "zenoh", "--certs", short.to_str().unwrap(), "--duration", "7200", "--no-stage"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("ca.pem expires at") && err.contains("before this run ends"), "{err}");
    assert!(!out_dir.join("run.json").exists(), "{err}");
    assert_nothing_left(&d);
    // --insecure with --certs, and a plain endpoint without --insecure.
    let d = domain("zc");
    let (_t, out_dir) = tmp();
    let g = good.to_str().unwrap();
    for (args, want) in [
        (vec!["--insecure", "--certs", g], "--insecure runs plain TCP, which uses no certificates"),
        (vec!["--listen", "tcp/127.0.0.1:17555"], "'tcp/127.0.0.1:17555' is plain TCP"),
        (vec!["--insecure", "--listen", "tls/127.0.0.1:17555"], "--insecure runs plain TCP: use tcp/127.0.0.1:17555"),
    ] {
        let out = run(&d, &out_dir, &[&["--transport", "zenoh"], &args[..]].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_nothing_left(&d);
    }
}

/// Network namespaces for robots 1–3 and a fourth, the intruder's host, routed to the plant's
/// host; the certificates (ours, valid for the plant's addresses, and another CA's); and a run
/// of `seconds` with each controller in its own namespace, started and listening.
struct HostedRun {
    d: Domain,
    h: common::netns::Hosts,
    tag: String,
    ours: PathBuf,
    theirs: PathBuf,
    port: u16,
    dir: PathBuf,
    run: Started,
    _tmp: (tempfile::TempDir, tempfile::TempDir),
}

impl HostedRun {
    fn start(tag: &str, seconds: &str, extra: &[&str]) -> Option<Self> {
        let d = domain(tag);
        let tag = common::netns::short(&d);
        let Some(h) = common::netns::hosts(&tag, 2, 4) else {
            // There is no loopback stand-in for "another host": say that nothing was tested.
            eprintln!("skipped: the intruders' own host needs network namespaces");
            return None;
        };
        common::netns::ip(&["-n", &h.ns(4), "route", "add", "default", "via", &h.host_ip(4)]).unwrap();
        let (c, tmpdir) = tmp();
        let (ours, theirs) = (tmpdir.join("ours"), tmpdir.join("theirs"));
        let host_ips: Vec<String> = (1..=3).map(|r| h.host_ip(r)).collect();
        let mut certs = vec!["certs", "--out", ours.to_str().unwrap(), "--robots", "3"];
        for ip in &host_ips {
            certs.extend(["--host", ip.as_str()]);
        }
        let out = Command::new(exe()).args(&certs).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        make_certs(&theirs);
        let port = cotransport_runtime::net::default_port(&d);
        let (t, dir) = tmp();
        let mut args: Vec<String> =
            ["run", "--domain", d.id(), "--out", dir.to_str().unwrap(), "--quiet", "--duration", seconds]
                .into_iter()
                .map(String::from)
                .collect();
        args.extend(["--certs".into(), ours.display().to_string()]);
        args.extend(extra.iter().map(|a| a.to_string()));
        args.extend(h.run_args(3, port));
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let mut run = Started::spawn(&d, &a);
        let until = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect((h.host_ip(1).as_str(), port)).is_err() {
            assert!(run.running() && Instant::now() < until, "the plant never listened");
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_secs(1));
        Some(Self { d, h, tag, ours, theirs, port, dir, run, _tmp: (c, t) })
    }

    /// Waits for the run's end (exit 0, nothing left) and returns its summary, having checked
    /// that no bridge saw a foreign command and that the load ended where the simulator's does.
    fn finish(self, seconds: &str) -> Value {
        let out = self.run.wait_clean();
        assert_nothing_left(&self.d);
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        let s = json(&self.dir.join("summary.json"));
        for robot in 1..=3 {
            assert_eq!(bridge(&s, robot)["refused"], 0, "{}", bridge(&s, robot));
        }
        let apart = apart_from_simulator(&s, seconds);
        let safe = s["incidents"].as_array().unwrap().iter().filter(|i| i["kind"] == "safe-mode").count();
        eprintln!(
            "late commands {} of {}, plant stalls {} ({:.1} ms), safe-mode episodes {safe}, end {:.6} mm from the simulator's",
            s["late_commands"],
            s["ticks"].as_u64().unwrap() * 3,
            s["timing"]["plant_stalls"]["count"],
            s["timing"]["plant_stalls"]["total_ms"].as_f64().unwrap_or(0.0),
            apart * 1e3
        );
        assert!(apart < 1e-4, "ends {:.4} mm from the simulator's end", apart * 1e3);
        drop(self.h);
        assert!(common::netns::namespaces_left(&self.tag).is_empty());
        s
    }
}

/// What `cotransport certs` makes, judged by openssl rather than by the crate's own check:
/// every role's certificate verifies against the CA for both TLS purposes (a Zenoh peer
/// listens and connects), names its role and carries the `--host` in its subject alternative
/// names; none verifies after its end.
#[test]
fn every_role_certificate_is_judged_by_openssl() {
    let (_t, tmpdir) = tmp();
    let dir = tmpdir.join("lab");
    let out = Command::new(exe())
        .args(["certs", "--out", dir.to_str().unwrap(), "--robots", "2", "--host", "10.0.0.1", "--days", "3"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let openssl = |args: &[&str]| {
        let o = Command::new("openssl").args(args).output().unwrap();
        (o.status.success(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
    };
    let ca = dir.join("ca.pem");
    let after_end = (time::OffsetDateTime::now_utc() + time::Duration::days(4)).unix_timestamp().to_string();
    for role in ["plant", "robot-1", "robot-2"] {
        let cert = dir.join(format!("{role}.pem"));
        let (c, a) = (ca.to_str().unwrap(), cert.to_str().unwrap());
        for purpose in ["sslserver", "sslclient"] {
            let (ok, said) = openssl(&["verify", "-CAfile", c, "-purpose", purpose, a]);
            assert!(ok, "{role} as {purpose}: {said}");
        }
        let (_, subject) = openssl(&["x509", "-in", a, "-noout", "-subject"]);
        assert!(subject.contains(&format!("CN = {role}")) || subject.contains(&format!("CN={role}")), "{subject}");
        let (_, san) = openssl(&["x509", "-in", a, "-noout", "-ext", "subjectAltName"]);
        assert!(san.contains("IP Address:10.0.0.1") && san.contains("DNS:localhost"), "{role}: {san}");
        let (ok, said) = openssl(&["verify", "-CAfile", c, "-attime", &after_end, a]);
        assert!(!ok && said.contains("expired"), "{role} verifies after its end: {said}");
        // P-256 keys (certs::KEY_ALGORITHM): a P-384 key made each handshake several times dearer.
        let (_, text) = openssl(&["x509", "-in", a, "-noout", "-text"]);
        assert!(text.contains("ASN1 OID: prime256v1"), "{role}'s key is not P-256: {text}");
    }
}

/// The key exchange the plant's TLS endpoint at `port` agrees to with OpenSSL's client offering
/// `groups` (OpenSSL's default list when `None`): its "Server Temp Key" line, or `None` when it
/// agrees to none (the handshake refused before any key exchange).
fn key_exchange_with(port: u16, groups: Option<&str>) -> Option<String> {
    let mut c = Command::new("openssl");
    c.args(["s_client", "-connect", &format!("127.0.0.1:{port}")]);
    if let Some(g) = groups {
        c.args(["-groups", g]);
    }
    let out = c.stdin(Stdio::null()).output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    said.lines().find_map(|l| l.strip_prefix("Server Temp Key: ")).map(str::to_owned)
}

#[test]
fn certs_add_gives_a_joining_robot_its_certificate_and_keeps_the_others() {
    let (_t, tmpdir) = tmp();
    let dir = tmpdir.join("lab");
    make_certs(&dir);
    let before: Vec<Vec<u8>> =
        ["ca.pem", "ca.key", "plant.pem", "robot-3.key"].iter().map(|f| std::fs::read(dir.join(f)).unwrap()).collect();
    let add = |robots: &str| {
        Command::new(exe())
            .args(["certs", "--out", dir.to_str().unwrap(), "--robots", robots, "--add"])
            .output()
            .unwrap()
    };
    let out = add("4");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("robot-4.pem"));
    let after: Vec<Vec<u8>> =
        ["ca.pem", "ca.key", "plant.pem", "robot-3.key"].iter().map(|f| std::fs::read(dir.join(f)).unwrap()).collect();
    assert_eq!(before, after, "the CA and the existing roles are kept");
    let files = cotransport_certs::check(&dir, cotransport_certs::Role::Robot(4)).unwrap();
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(std::fs::metadata(&files.key).unwrap().permissions().mode() & 0o777, 0o600);
    // Verified by a reader no one here wrote.
    let verify = Command::new("openssl")
        .args(["verify", "-CAfile", dir.join("ca.pem").to_str().unwrap(), files.cert.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(verify.status.success(), "{}", String::from_utf8_lossy(&verify.stdout));
    // Nothing left to add; no CA to add to.
    assert!(String::from_utf8_lossy(&add("4").stdout).contains("nothing to add"));
    let none = Command::new(exe())
        .args(["certs", "--out", tmpdir.join("none").to_str().unwrap(), "--robots", "1", "--add"])
        .output()
        .unwrap();
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("holds no CA to add to"));
}

/// The intruders from another host (a network namespace of their own, routed to the plant's
/// host) while each controller runs in its own: nothing gets in, and the load ends where the
/// simulator's does. (The intruders' own processes share this machine's two cores with the
/// run: what they cost it is printed, not judged; on a real network they are another host's.)
#[test]
fn intruders_from_another_host_get_nothing() {
    let _one = one_run_at_a_time();
    let Some(r) = HostedRun::start("zh", "8", &[]) else { return };
    let intruders = start_intruders(Some(&r.h.ns(4)), &r.h.host_ip(1), r.port, &r.d, &r.ours, &r.theirs, false);
    for (what, report) in intruders.into_iter().map(Intruder::report) {
        eprintln!("{what} (another host): {report}");
        assert_kept_out(what, &report);
    }
    r.finish("8");
}

/// The refused handshakes and the connections closed unread (a source over its limit) that a
/// plant's log names (vendor/README.md).
fn refusals_logged(log: &str) -> (u64, u64) {
    let lines = log.lines().filter(|l| l.contains("TLS handshake with") && l.contains("refused"));
    lines.fold((0, 0), |(handshakes, closed), l| {
        let n =
            l.split_once(" connections from ").and_then(|(before, _)| before.rsplit(' ').next()?.parse::<u64>().ok());
        (handshakes + 1, closed + n.unwrap_or(0))
    })
}

/// A flood of 100 TLS handshakes a second without a certificate at the plant's endpoint from
/// another host, for 6 s of a run, and robot 2's controller killed halfway through it: every
/// attempt refused, none answered, each in the plant's log, at most 10 handshakes a second done
/// (the rest closed unread by the per-source limit); the plant's descriptors stay flat
/// (Zenoh 1.10's listener, pausing 100 ms after each refusal, let them pile up: vendor/README.md);
/// the restarted controller reconnects through the flood within 2 s; no other robot loses its
/// link long enough for safe mode (a growing file table once stopped every Zenoh link of the
/// plant for 25–30 ms: `reserve_file_table`); the load ends where the simulator's does.
#[test]
fn a_handshake_flood_from_another_host_is_refused_and_a_restart_gets_through() {
    let _one = one_run_at_a_time();
    let Some(r) = HostedRun::start("zd", "10", &["--fault", "kill:robot=2,at=3.5"]) else { return };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/flood.py");
    let plant_fds = || {
        let pid = processes_with(&format!("plant --expect-recorder --epoch-file {}", r.dir.display()));
        let pid = pid.first().expect("the plant's process");
        std::fs::read_dir(format!("/proc/{pid}/fd")).expect("the plant's descriptors").count()
    };
    let fds_before = plant_fds();
    assert!(fds_before > 0);
    let flood = in_netns(Some(&r.h.ns(4)), "python3")
        .arg(script)
        .args(["--host", &r.h.host_ip(1), "--port", &r.port.to_string(), "--rate", "100", "--seconds", "6"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    let fds_during = plant_fds();
    let flooded: Value = serde_json::from_slice(&flood.wait_with_output().unwrap().stdout).unwrap();
    eprintln!("the flood: {flooded}; the plant's open descriptors {fds_before} before, {fds_during} 5 s into it");
    // How many attempts the pacing managed depends on the machine; each one is judged.
    let attempts = flooded["attempts"].as_u64().unwrap();
    assert!(attempts > 0 && flooded["refused"] == attempts, "{flooded}");
    assert_eq!(flooded["answered"], 0, "a handshake without a certificate got in: {flooded}");
    // Refused handshakes are let go at once, not held in a queue.
    assert!(fds_during < fds_before + 100, "the plant holds {fds_during} descriptors (from {fds_before})");
    let log = std::fs::read_to_string(r.dir.join("logs/plant.log")).unwrap_or_default();
    let (handshakes, closed) = refusals_logged(&log);
    eprintln!("the plant's log: {handshakes} handshakes refused, {closed} connections closed unread");
    // A client that gave up before its handshake began leaves no line, nor do the connections
    // closed after the last refusal (fewer than a second's allowance); nearly all are logged.
    assert!((handshakes + closed) * 10 >= attempts * 9, "the plant's log names {handshakes} + {closed} of {attempts}");
    // One source gets 10 failed handshakes a second and a burst of 10 (vendor/README.md): the
    // rest of its connections are closed before any TLS work.
    assert!(handshakes <= 10 * 7 + 10, "{handshakes} handshakes of one source in 6 s");
    assert!(closed > 0, "the limit closed none of {attempts} connections");
    let s = r.finish("10");
    let f = &s["faults"][0];
    let tick = |k: &str| f[k].as_i64().unwrap_or_else(|| panic!("{k}: {f}"));
    eprintln!(
        "robot 2 killed at tick {}, restarted and recovered at tick {}",
        tick("injected_tick"),
        tick("recovered_tick")
    );
    assert_eq!(f["restarts"], 1, "{f}");
    assert!(tick("recovered_tick") - tick("injected_tick") < 2000, "recovered within 2 s through the flood: {f}");
    for i in s["incidents"].as_array().unwrap() {
        eprintln!("incident {i}");
        assert!(!(i["kind"] == "safe-mode" && i["robot"] != 2), "a robot the flood should not touch went safe: {i}");
    }
}
