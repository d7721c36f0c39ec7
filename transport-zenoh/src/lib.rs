//! Zenoh: the network transport for controllers on other hosts (iceoryx2 stops at the
//! machine's edge).
//!
//! The plant's loop does not change: it still talks iceoryx2 to every robot. For a robot whose
//! controller is remote, a [`Bridge`] in the plant's process holds that robot's iceoryx2 ports
//! as its controller would ([`StateTap`], [`CommandPort`]) and forwards each sample to Zenoh
//! and each command back, on threads of its own (Zenoh allocates and locks; none of that
//! enters the plant's loop, whose allocation count is its own thread's). The remote
//! controller runs the same loop over [`ZenohControllerPorts`], an implementation of the same
//! [`ControllerTransport`]. Messages travel as their bytes ([`Wire`]).
//!
//! Placement: the whole network path (Zenoh's threads, the bridge's) runs on its loop's core
//! at SCHED_FIFO one below the loop's priority ([`network_request`]): at normal priority, or on
//! the other, idle core, each of its six thread hops per round trip can wait for a time slice
//! or for a vCPU to wake, and a round trip takes much longer (measured: docs/BENCHMARKS.md, "Measured reasons in the code").
//!
//! Keys carry the domain: `cotransport/<domain>/robot/<i>/state` (plant → controller) and
//! `…/command/<zid>` (controller → plant, `zid` its Zenoh session id). The plant declares the
//! liveliness token `cotransport/<domain>/plant` once its bridges run. A controller asks the
//! bridge for admission (`…/robot/<i>/admit/<zid>`, a queryable of the bridge, which sees the
//! tokens of every peer connected to it) and is refused while another controller holds the
//! robot (one controller per robot); admitted, it declares `…/robot/<i>/controller/<zid>`. The
//! bridge forwards commands of the admitted controller only. It opens its iceoryx2 ports when
//! a controller token appears, so the plant's start barrier waits for remote controllers
//! exactly as for local ones, and names the missing robots.
//!
//! Sessions are Zenoh peers (no router), with multicast and gossip scouting off: they talk to
//! the endpoints they are given and to no other address. Their links are mutual TLS with the
//! run's certificates and access control by identity ([`LinkSecurity`], [`security`]); plain
//! TCP only when the user says `--insecure`.

pub mod security;
pub use security::LinkSecurity;

use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use cotransport_core::message::Wire;
use cotransport_core::rt;
/// The transport kinds and the bridge's figures are the core's words (the scenario and the
/// recording use them without building Zenoh).
pub use cotransport_core::transport::{BridgeReport, TransportKind};
use cotransport_core::{ControllerTransport, PortError, RobotCommand, RobotSample, TransportError};
use cotransport_iceoryx2::ipc::{CommandPort, StateTap, OBSERVER_BUFFER};
use cotransport_iceoryx2::Domain;

/// The middleware's name in [`TransportError::Middleware`].
pub const MIDDLEWARE: &str = "Zenoh";

/// How long a bridge thread or a wait on a token sleeps between looks.
const POLL: Duration = Duration::from_millis(20);

/// Checks a Zenoh endpoint (`tls/HOST:PORT`, `tls/[fe80::1%veth0]:7447`, `tcp/…` with
/// `insecure`); the error says what is wrong and how to fix it.
pub fn check_endpoint(endpoint: &str, insecure: bool) -> Result<(), String> {
    let bad = |why: String| format!("'{endpoint}' is not a Zenoh endpoint ({why}); expected e.g. tls/127.0.0.1:7447");
    let e = zenoh::config::EndPoint::from_str(endpoint).map_err(|e| bad(e.to_string()))?;
    match (e.protocol().as_str(), insecure) {
        ("tls", false) | ("tcp", true) => Ok(()),
        ("tcp", false) => Err(format!(
            "'{endpoint}' is plain TCP: anyone who reaches it could read every robot's state and command the robots; use tls/{} (mutual TLS with the run's certificates, --certs), or say --insecure to accept that",
            e.address()
        )),
        ("tls", true) => Err(format!(
            "'{endpoint}' is TLS, but --insecure runs plain TCP: use tcp/{} with --insecure, or drop --insecure",
            e.address()
        )),
        (p, _) => Err(bad(format!("protocol '{p}': this build links Zenoh over tls (and tcp with --insecure) only"))),
    }
}

/// The host part of an endpoint (`tls/10.0.0.1:7447` → `10.0.0.1`, `tls/[fe80::1%veth0]:7447`
/// → `fe80::1`): what a certificate must name for the link to verify.
pub fn endpoint_host(endpoint: &str) -> Option<String> {
    let e = zenoh::config::EndPoint::from_str(endpoint).ok()?;
    let address = e.address();
    let a = address.as_str();
    let host = match a.strip_prefix('[') {
        Some(rest) => rest.split(']').next()?.split('%').next()?,
        None => a.rsplit_once(':').map_or(a, |(h, _)| h),
    };
    Some(host.to_string())
}

/// The port of the plant's default endpoint for a domain, derived from the domain id
/// (10000–29999, below Linux's ephemeral range), so parallel runs do not meet.
pub fn default_port(domain: &Domain) -> u16 {
    let h =
        domain.id().bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3));
    10_000 + (h % 20_000) as u16
}

/// The plant's default endpoint for a domain: loopback, [`default_port`]; `tls`, or `tcp` when
/// `insecure`.
pub fn default_endpoint(domain: &Domain, insecure: bool) -> String {
    format!("{}/127.0.0.1:{}", if insecure { "tcp" } else { "tls" }, default_port(domain))
}

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> TransportError + '_ {
    move |e| TransportError::Middleware { middleware: MIDDLEWARE, what: what.into(), cause: e.to_string() }
}

/// What of Zenoh's own log a process keeps by default (`RUST_LOG` replaces it): warnings (a
/// TLS handshake refused, a peer unreachable) and the peers its access control matches to no
/// identity (one line per session: everything they send is denied).
pub const DEFAULT_LOG: &str = "warn,zenoh::net::routing::interceptor::access_control=info";

/// Sends Zenoh's log to stderr (the process's log in a run), filtered by `RUST_LOG` or
/// [`DEFAULT_LOG`], plain text. Once per process ([`open_session`] calls it before every
/// session; later calls do nothing). Zenoh logs from its own threads, never from a loop.
pub fn init_log() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG));
    let subscriber = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_target(true)
        .with_env_filter(filter)
        .finish();
    let _ = tracing_subscriber::util::SubscriberInitExt::try_init(subscriber);
}

/// Installs the process's TLS crypto provider before Zenoh builds its TLS configurations:
/// ring's (Zenoh's own choice), with only the fast key exchanges, X25519 then P-256. A TLS 1.3
/// server takes the first group in the *client's* list that it supports, so an unauthenticated
/// client picks the server's work: rustls 0.23's ring provider also offers P-384, for which
/// ring has no optimized code, and a flood client asking for it (OpenSSL's does) cost the
/// plant's Zenoh accept thread ~1 ms per refused handshake on the loop's core; the handshake
/// with X25519 costs a fraction of that (docs/ZENOH.md, "A flood of handshakes"). Zenoh installs ring's
/// default only where none is installed yet.
// ring's provider is deprecated in rustls 0.23.49 for lacking post-quantum key exchange; it is
// the provider Zenoh 1.10 itself installs, and aws-lc-rs would add a C toolchain to the build.
#[allow(deprecated)]
fn install_tls_provider() {
    use rustls::crypto::ring::{default_provider, kx_group};
    let provider =
        rustls::crypto::CryptoProvider { kx_groups: vec![kx_group::X25519, kx_group::SECP256R1], ..default_provider() };
    // Once per process: a second session finds it installed.
    let _ = provider.install_default();
}

/// Opens a Zenoh peer session that listens on `listen` and connects to `connect`, with
/// scouting off (it reaches no address it was not given), its links secured by `security`.
pub fn open_session(listen: &[String], connect: &[String], security: &LinkSecurity) -> Result<Session, TransportError> {
    init_log();
    install_tls_provider();
    // Zenoh opens a descriptor for every connection it accepts, from the thread that also
    // drives the links: the table must not grow under it while the loops run.
    if let Err(e) = rt::reserve_file_table() {
        eprintln!("warning: the file table could not be grown before Zenoh starts ({e}): a flood of connections may delay the links");
    }
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        // Keep trying the plant forever (a link that comes back reconnects), without failing
        // the session's opening when it is not up yet.
        ("connect/timeout_ms", "-1".into()),
        ("connect/exit_on_failure", "false".into()),
        ("listen/exit_on_failure", "true".into()),
    ]
    .into_iter()
    .chain(security.config_entries())
    {
        c.insert_json5(key, &value).map_err(|e| TransportError::Middleware {
            middleware: MIDDLEWARE,
            what: format!("config {key}"),
            cause: e.to_string(),
        })?;
    }
    zenoh::open(c).wait().map_err(zerr("opening the Zenoh session"))
}

/// Where the network path (Zenoh's threads, the bridge's sender and command threads) of a
/// loop placed by `loop_req` runs: the loop's core, at SCHED_FIFO one below the loop, so that
/// the loops preempt it and normal-priority work never delays it (Zenoh's threads sleep on
/// their sockets and channels between messages: no spinning). Memory locking is the process's,
/// not asked again.
pub fn network_request(loop_req: &rt::RtRequest) -> rt::RtRequest {
    rt::RtRequest {
        core: loop_req.core,
        fifo_priority: loop_req.fifo_priority.map(|p| p.saturating_sub(1).max(1)),
        ..Default::default()
    }
}

/// Key of robot `robot`'s `what` (`state`, `command`, `controller`) in `domain`.
pub fn robot_key(domain: &Domain, robot: usize, what: &str) -> String {
    format!("cotransport/{}/robot/{robot}/{what}", domain.id())
}

/// Key of the plant's liveliness token in `domain`.
pub fn plant_key(domain: &Domain) -> String {
    format!("cotransport/{}/plant", domain.id())
}

/// Whether a liveliness token matching `key` is alive (asks the connected peers).
fn token_alive(session: &Session, key: &str) -> Result<bool, TransportError> {
    let replies =
        session.liveliness().get(key).timeout(Duration::from_millis(200)).wait().map_err(zerr("liveliness query"))?;
    while let Ok(reply) = replies.recv() {
        if reply.result().is_ok() {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Waits until a token matching `key` is alive, up to `wait` (or until `stop`).
fn wait_token(session: &Session, key: &str, wait: Duration, stop: &AtomicBool) -> Result<bool, TransportError> {
    let started = Instant::now();
    loop {
        if token_alive(session, key)? {
            return Ok(true);
        }
        if started.elapsed() >= wait || stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        std::thread::sleep(POLL);
    }
}

/// Asks the plant's bridge whether the controller `zid` may take robot `robot`: `Some(true)`
/// admitted, `Some(false)` another controller holds it, `None` no bridge for this robot.
fn admission(
    session: &Session,
    domain: &Domain,
    robot: usize,
    zid: &str,
    rejoin: bool,
) -> Result<Option<bool>, TransportError> {
    let replies = session
        .get(robot_key(domain, robot, &format!("admit/{zid}")))
        .payload(if rejoin { "rejoin" } else { "join" })
        .timeout(Duration::from_secs(1))
        .wait()
        .map_err(zerr("admission query"))?;
    while let Ok(reply) = replies.recv() {
        if let Ok(s) = reply.result() {
            return Ok(Some(s.payload().to_bytes().as_ref() == b"ok"));
        }
    }
    Ok(None)
}

/// Samples a bridge queues for a slow or cut link (10 s at 1 kHz, 1.6 MB, allocated once);
/// beyond, a sample is dropped and counted as `lost`.
const OUTBOX_SAMPLES: usize = 10_000;

/// Of a backlog that queued while the link was stuck, how many of the newest samples the
/// bridge still sends (the controller bridges the others from the sensor's integral).
const BACKLOG_SENT: usize = 8;

/// How long an admitted controller has to declare its token before the robot is free again.
const ADMIT_GRACE: Duration = Duration::from_secs(5);

/// A restarted controller takes over from a holder that has sent no command for this long
/// (the plant's watchdog has long given up on it): the dead one's token may outlive it until
/// its link is found closed.
const STALE_HOLDER: Duration = Duration::from_millis(250);

/// Who may command a bridged robot: the controller the bridge admitted, while its token is
/// alive (the bridge sees the tokens of the peers connected to it).
#[derive(Default)]
struct Admission {
    /// Session ids with a live controller token for the robot.
    live: std::sync::Mutex<Vec<String>>,
    /// The admitted session: its id, when it was admitted or last sent a command, and whether
    /// its token has been seen (it stays the holder after its token goes, so that its last
    /// commands in flight still count; a newcomer may then take the robot).
    holder: std::sync::Mutex<Option<Holder>>,
}

/// The admitted controller of a bridged robot.
struct Holder {
    zid: String,
    at: Instant,
    had_token: bool,
}

impl Admission {
    /// Admits `zid` unless another live or just-admitted controller holds the robot; a
    /// restart (`rejoin`) takes over from a holder silent for [`STALE_HOLDER`].
    fn admit(&self, zid: &str, rejoin: bool) -> bool {
        let (Ok(live), Ok(mut holder)) = (self.live.lock(), self.holder.lock()) else { return false };
        let admitted = Some(Holder { zid: zid.to_string(), at: Instant::now(), had_token: false });
        if rejoin && holder.as_ref().is_none_or(|h| h.zid == zid || h.at.elapsed() > STALE_HOLDER) {
            *holder = admitted;
            return true;
        }
        let other_live = live.iter().any(|z| z != zid && holder.as_ref().is_none_or(|h| h.zid == *z));
        let other_pending = holder
            .as_ref()
            .is_some_and(|h| h.zid != zid && (live.contains(&h.zid) || (!h.had_token && h.at.elapsed() < ADMIT_GRACE)));
        if other_live || other_pending {
            return false;
        }
        *holder = admitted;
        true
    }

    /// Whether commands from `zid` are the admitted controller's (and notes that it is alive).
    fn accepts(&self, zid: &str) -> bool {
        let Ok(mut h) = self.holder.lock() else { return false };
        match h.as_mut() {
            Some(holder) if holder.zid == zid => {
                holder.at = Instant::now();
                true
            }
            _ => false,
        }
    }

    /// A controller token appeared (`alive`) or went.
    fn token(&self, zid: &str, alive: bool) {
        if let Ok(mut live) = self.live.lock() {
            live.retain(|z| z != zid);
            if alive {
                live.push(zid.to_string());
            }
        }
        if let Ok(mut holder) = self.holder.lock() {
            if let Some(h) = holder.as_mut().filter(|h| h.zid == zid) {
                h.had_token |= alive;
            }
        }
    }
}

/// The last chunk of a key expression (a session id in `…/controller/<zid>`).
fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or("")
}

/// A controller's ports over Zenoh: its own robot's state (subscriber, a FIFO of 512 samples so
/// that it catches up after a stall as on iceoryx2) and command (publisher), and its
/// liveliness token. The sample that wakes it is kept for the next [`next_sample`]. A
/// restarted controller first gets the bridge's history of the robot's last 512 samples (as
/// the iceoryx2 service's history gives it), so it resumes the dead one's law state and
/// catches up on every sample since.
///
/// [`next_sample`]: ControllerTransport::next_sample
pub struct ZenohControllerPorts {
    state: Subscriber<FifoChannelHandler<Sample>>,
    command: Publisher<'static>,
    pending: Option<RobotSample>,
    backlog: std::collections::VecDeque<RobotSample>,
    /// Live samples up to this tick are in the backlog already.
    backlog_until: Option<u64>,
    malformed: u64,
    _token: LivelinessToken,
    session: Session,
}

impl ZenohControllerPorts {
    /// Connects to the plant at `connect` (its links secured by `security`: for robot `robot`'s
    /// identity, [`LinkSecurity::controller`]), waits up to `wait` for its token (else
    /// [`TransportError::NoPlant`]), refuses to start while another controller holds robot
    /// `robot`'s token ([`TransportError::SecondPublisher`]; with `rejoin`, a restart, it waits
    /// up to `wait` for the dead one's to go), then opens its ports and declares its token.
    ///
    /// `net`: where Zenoh's threads in this process run (they inherit it,
    /// [`rt::spawning_at`]): the controller's core, one priority below its loop ([`network_request`]), so that
    /// the network path to the controller's loop is never queued behind normal-priority work
    /// nor waits for another core to wake up; the default leaves them as the caller is.
    pub fn open(
        domain: &Domain,
        robot: usize,
        connect: &[String],
        security: &LinkSecurity,
        wait: Duration,
        rejoin: bool,
        net: &rt::RtRequest,
    ) -> Result<Self, TransportError> {
        rt::spawning_at(net, || Self::open_here(domain, robot, connect, security, wait, rejoin)).0
    }

    fn open_here(
        domain: &Domain,
        robot: usize,
        connect: &[String],
        security: &LinkSecurity,
        wait: Duration,
        rejoin: bool,
    ) -> Result<Self, TransportError> {
        let session = open_session(&[], connect, security)?;
        let never = AtomicBool::new(false);
        let started = Instant::now();
        if !wait_token(&session, &plant_key(domain), wait, &never)? {
            let _ = session.close().wait();
            return Err(TransportError::NoPlant {
                domain: domain.id().into(),
                service: format!("{} at {}", plant_key(domain), connect.join(", ")),
                waited_s: started.elapsed().as_secs_f64(),
            });
        }
        // Admission: the plant's bridge, which sees every controller's token, says whether
        // this robot is free (peers do not relay each other's tokens, so asking around would
        // not see a controller connected to the plant only).
        let zid = session.zid().to_string();
        loop {
            match admission(&session, domain, robot, &zid, rejoin)? {
                Some(true) => break,
                Some(false) if rejoin && started.elapsed() < wait => std::thread::sleep(POLL),
                Some(false) => {
                    let _ = session.close().wait();
                    return Err(TransportError::SecondPublisher { robot, domain: domain.id().into() });
                }
                None => {
                    let _ = session.close().wait();
                    return Err(TransportError::Middleware {
                        middleware: MIDDLEWARE,
                        what: format!("robot {robot}"),
                        cause: format!(
                            "the plant of domain {} does not bridge it over Zenoh (see its --zenoh-robots)",
                            domain.id()
                        ),
                    });
                }
            }
        }
        let token_key = robot_key(domain, robot, &format!("controller/{zid}"));
        let state = session
            .declare_subscriber(robot_key(domain, robot, "state"))
            .with(FifoChannel::new(OBSERVER_BUFFER))
            .wait()
            .map_err(zerr("state subscriber"))?;
        let command = session
            .declare_publisher(robot_key(domain, robot, &format!("command/{zid}")))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(zerr("command publisher"))?;
        // A restart: the history, asked for after subscribing (so nothing falls between).
        let mut backlog = std::collections::VecDeque::new();
        if rejoin {
            let replies = session
                .get(robot_key(domain, robot, "history"))
                .timeout(wait.min(Duration::from_secs(2)))
                .wait()
                .map_err(zerr("history query"))?;
            while let Ok(reply) = replies.recv() {
                if let Ok(s) = reply.result() {
                    let bytes = s.payload().to_bytes();
                    backlog.extend(
                        bytes.chunks_exact(std::mem::size_of::<RobotSample>()).filter_map(RobotSample::from_bytes),
                    );
                }
            }
        }
        let backlog_until = backlog.back().map(|s: &RobotSample| s.tick);
        // Last: the bridge opens the plant's side when it sees the token, and by then both
        // declarations above have reached it (one link, in order).
        let token = session.liveliness().declare_token(token_key).wait().map_err(zerr("liveliness token"))?;
        Ok(Self { state, command, pending: None, backlog, backlog_until, malformed: 0, _token: token, session })
    }

    /// Messages of the wrong size received so far (dropped).
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// The sample's value; `None` for a malformed one (counted) or a live one the history
    /// already gave.
    fn decode(&mut self, s: Sample) -> Option<RobotSample> {
        let bytes = s.payload().to_bytes();
        let v = RobotSample::from_bytes(&bytes);
        self.malformed += u64::from(v.is_none());
        v.filter(|v| self.backlog_until.is_none_or(|t| v.tick > t || v.flags & RobotSample::FLAG_WARMUP != 0))
    }
}

impl Drop for ZenohControllerPorts {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}

impl ControllerTransport for ZenohControllerPorts {
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        if self.pending.is_some() || !self.backlog.is_empty() {
            return Ok(true);
        }
        match self.state.recv_timeout(timeout) {
            Ok(Some(s)) => {
                self.pending = self.decode(s);
                Ok(true)
            }
            Ok(None) => Ok(false),
            Err(_) => Err(PortError::Wait),
        }
    }

    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        if let Some(s) = self.backlog.pop_front() {
            return Ok(Some(s));
        }
        if let Some(s) = self.pending.take() {
            return Ok(Some(s));
        }
        loop {
            match self.state.try_recv() {
                Ok(Some(s)) => {
                    if let Some(v) = self.decode(s) {
                        return Ok(Some(v));
                    }
                }
                Ok(None) => return Ok(None),
                Err(_) => return Err(PortError::Receive),
            }
        }
    }

    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        self.command.put(command.as_bytes().to_vec()).wait().map_err(|_| PortError::Send)
    }
}

/// Counters shared by a bridge's two threads.
#[derive(Default)]
struct BridgeCounters {
    samples: AtomicU64,
    commands: AtomicU64,
    refused: AtomicU64,
    lost: AtomicU64,
    skipped: AtomicU64,
    malformed: AtomicU64,
    errors: AtomicU64,
}

/// The plant's side of the remote robots: per robot, two threads that forward between its
/// iceoryx2 services and Zenoh, opened when its controller's token appears. The plant's token
/// is declared as soon as they run.
pub struct Bridge {
    threads: Vec<(usize, JoinHandle<Option<String>>)>,
    counters: Vec<(usize, Arc<BridgeCounters>)>,
    done: Arc<AtomicBool>,
    _admission: Vec<(Subscriber<()>, zenoh::query::Queryable<()>)>,
    _token: LivelinessToken,
    session: Session,
}

impl Bridge {
    /// Listens on `listen` (secured by `security`: [`LinkSecurity::plant`]) and bridges `robots`
    /// (1-based) of `domain`, whose iceoryx2 services the plant has created. A bridge waits for its controller as long as the plant's start
    /// barrier does (`wait`).
    ///
    /// `tap_priority`: the SCHED_FIFO priority of the threads that drain the robots' taps (the
    /// controllers' priority), so that other real-time processes on the machine cannot starve
    /// them past the tap's 512 samples. The rest of the path (the bridge's sender and command
    /// threads, Zenoh's own) runs one below it ([`network_request`]), above every
    /// normal-priority thread; `None` leaves them all at normal priority. `core`: where all
    /// of them run (the plant's core: a wake-up on another, idle core of a VM is slow).
    pub fn start(
        domain: &Domain,
        robots: &[usize],
        listen: &[String],
        security: &LinkSecurity,
        wait: Duration,
        tap_priority: Option<u8>,
        core: Option<usize>,
    ) -> Result<Self, TransportError> {
        let net = network_request(&rt::RtRequest { core, fifo_priority: tap_priority, ..Default::default() });
        rt::spawning_at(&net, || Self::start_here(domain, robots, listen, security, wait, tap_priority)).0
    }

    fn start_here(
        domain: &Domain,
        robots: &[usize],
        listen: &[String],
        security: &LinkSecurity,
        wait: Duration,
        tap_priority: Option<u8>,
    ) -> Result<Self, TransportError> {
        let session = open_session(listen, &[], security)?;
        let done = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let mut counters = Vec::new();
        let mut declarations = Vec::new();
        for &robot in robots {
            let c = Arc::new(BridgeCounters::default());
            counters.push((robot, c.clone()));
            let adm = Arc::new(Admission::default());
            let a = adm.clone();
            let tokens = session
                .liveliness()
                .declare_subscriber(robot_key(domain, robot, "controller/*"))
                .history(true)
                .callback(move |s| {
                    a.token(last_chunk(s.key_expr().as_str()), s.kind() == zenoh::sample::SampleKind::Put)
                })
                .wait()
                .map_err(zerr("controller token subscriber"))?;
            let a = adm.clone();
            let admit = session
                .declare_queryable(robot_key(domain, robot, "admit/*"))
                .callback(move |q| {
                    let rejoin = q.payload().is_some_and(|p| p.to_bytes().as_ref() == b"rejoin");
                    let ok = a.admit(last_chunk(q.key_expr().as_str()), rejoin);
                    let verdict: &[u8] = if ok { b"ok" } else { b"taken" };
                    let _ = q.reply(q.key_expr().clone(), verdict.to_vec()).wait();
                })
                .wait()
                .map_err(zerr("admission queryable"))?;
            declarations.push((tokens, admit));
            let spawn = |name: String, f: Box<dyn FnOnce() -> Result<(), TransportError> + Send>| {
                std::thread::Builder::new().name(name).spawn(move || f().err().map(|e| e.to_string())).map_err(|e| {
                    TransportError::Middleware {
                        middleware: MIDDLEWARE,
                        what: "bridge thread".into(),
                        cause: e.to_string(),
                    }
                })
            };
            let (s, d, dn, cc) = (session.clone(), domain.clone(), done.clone(), c.clone());
            threads.push((
                robot,
                spawn(
                    format!("bridge-{robot}-down"),
                    Box::new(move || forward_states(&s, &d, robot, wait, tap_priority, &dn, &cc)),
                )?,
            ));
            let (s, d, dn, cc) = (session.clone(), domain.clone(), done.clone(), c);
            threads.push((
                robot,
                spawn(
                    format!("bridge-{robot}-up"),
                    Box::new(move || forward_commands(&s, &d, robot, wait, &dn, &cc, &adm)),
                )?,
            ));
        }
        let token = session.liveliness().declare_token(plant_key(domain)).wait().map_err(zerr("plant token"))?;
        Ok(Self { threads, counters, done, _admission: declarations, _token: token, session })
    }

    /// Stops the threads, closes the session, and says what each robot's bridge did.
    pub fn stop(self) -> Vec<BridgeReport> {
        self.done.store(true, Ordering::Relaxed);
        // Closing first unblocks a sender stuck on a cut link.
        let _ = self.session.close().wait();
        let mut failures: Vec<(usize, String)> = Vec::new();
        for (robot, t) in self.threads {
            if let Ok(Some(f)) = t.join() {
                failures.push((robot, f));
            }
        }
        self.counters
            .iter()
            .map(|(robot, c)| BridgeReport {
                robot: *robot,
                samples: c.samples.load(Ordering::Relaxed),
                commands: c.commands.load(Ordering::Relaxed),
                refused: c.refused.load(Ordering::Relaxed),
                lost: c.lost.load(Ordering::Relaxed),
                skipped: c.skipped.load(Ordering::Relaxed),
                malformed: c.malformed.load(Ordering::Relaxed),
                errors: c.errors.load(Ordering::Relaxed),
                failure: failures.iter().find(|(r, _)| r == robot).map(|(_, f)| f.clone()),
            })
            .collect()
    }
}

/// Whether a controller token of `robot` appeared within `wait` (before `done`): a bridge
/// opens the robot's iceoryx2 side only then, which is what the plant's start barrier sees.
fn controller_arrived(
    s: &Session,
    d: &Domain,
    robot: usize,
    wait: Duration,
    done: &AtomicBool,
) -> Result<bool, TransportError> {
    wait_token(s, &robot_key(d, robot, "controller/*"), wait, done)
}

/// Plant → controller: every sample of the robot, in order, as the plant wakes it.
fn forward_states(
    s: &Session,
    d: &Domain,
    robot: usize,
    wait: Duration,
    tap_priority: Option<u8>,
    done: &AtomicBool,
    c: &BridgeCounters,
) -> Result<(), TransportError> {
    if !controller_arrived(s, d, robot, wait, done)? {
        return Ok(());
    }
    let mut tap = StateTap::open(d, robot, wait)?;
    // Every sample of a link that keeps up reaches the controller: while the link is full
    // (slow, or its host starved of CPU), the sender blocks and this thread keeps draining the
    // tap into the queue between them (10 s of samples), so the tap's buffer (512 samples)
    // never overflows. After the link was stuck (cut), the sender sends only the newest
    // BACKLOG_SENT of what queued meanwhile: the controller bridges the rest from the sensor's
    // integrating channel (`ControlLaw::skip_to`), and the burst that a whole backlog made
    // when robot 2's cut link came back held robots 1 and 3 past their watchdog
    // (tests/zenoh.rs's link cut, 3 of 8 runs). Drop instead of Block lost samples of links
    // that were only slow (tests/conformance.rs, on a host stealing a third of the CPU).
    let publisher = s
        .declare_publisher(robot_key(d, robot, "state"))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zerr("state publisher"))?;
    // The last samples, for a restarted controller (the iceoryx2 service's history, over Zenoh).
    let history =
        Arc::new(std::sync::Mutex::new(std::collections::VecDeque::<RobotSample>::with_capacity(OBSERVER_BUFFER)));
    let h = history.clone();
    let _queryable = s
        .declare_queryable(robot_key(d, robot, "history"))
        .callback(move |q| {
            let bytes: Vec<u8> =
                h.lock().map(|v| v.iter().flat_map(|s| s.as_bytes().to_vec()).collect()).unwrap_or_default();
            let _ = q.reply(q.key_expr().clone(), bytes).wait();
        })
        .wait()
        .map_err(zerr("history queryable"))?;
    // Preallocated: the reader runs at the controllers' priority and must not allocate.
    let (queue, outbox) = std::sync::mpsc::sync_channel::<RobotSample>(OUTBOX_SAMPLES);
    std::thread::scope(|scope| {
        scope.spawn(move || send_states(&publisher, &outbox, c));
        // The sender (spawned above, at the network priority like Zenoh's threads) may fall
        // behind; this reader must keep up with the plant, the queue behind it holds 10 s.
        if tap_priority.is_some() {
            let req = rt::RtRequest { fifo_priority: tap_priority, ..Default::default() };
            let _ = rt::apply(&req);
        }
        read_states(&mut tap, &history, &queue, done, c);
        // Ends the sender once it has sent what is queued (or, on a cut link, when the
        // session closes).
        drop(queue);
    });
    Ok(())
}

/// The state sender's loop: every sample from `outbox` onto the link, in order; after a put
/// that blocked (a stuck link), only the newest [`BACKLOG_SENT`] of what queued meanwhile (the
/// others counted skipped). Ends when the reader drops its end of the queue.
fn send_states(publisher: &Publisher<'_>, outbox: &std::sync::mpsc::Receiver<RobotSample>, c: &BridgeCounters) {
    let mut newest = std::collections::VecDeque::with_capacity(BACKLOG_SENT);
    while let Ok(sample) = outbox.recv() {
        newest.push_back(sample);
        // What queued while the last put blocked: only its newest go out.
        while let Ok(s) = outbox.try_recv() {
            if newest.len() == BACKLOG_SENT {
                newest.pop_front();
                c.skipped.fetch_add(1, Ordering::Relaxed);
            }
            newest.push_back(s);
        }
        while let Some(s) = newest.pop_front() {
            match publisher.put(s.as_bytes().to_vec()).wait() {
                Ok(()) => c.samples.fetch_add(1, Ordering::Relaxed),
                Err(_) => c.errors.fetch_add(1, Ordering::Relaxed),
            };
        }
    }
}

/// The state reader's loop, at the controllers' priority: every sample the plant publishes for
/// the robot, from its tap into the history (for a restarted controller) and the sender's
/// queue, counting the ticks the tap dropped and a queue full for [`OUTBOX_SAMPLES`] ticks as
/// lost; until `done`.
fn read_states(
    tap: &mut StateTap,
    history: &std::sync::Mutex<std::collections::VecDeque<RobotSample>>,
    queue: &std::sync::mpsc::SyncSender<RobotSample>,
    done: &AtomicBool,
    c: &BridgeCounters,
) {
    let mut last: Option<u64> = None;
    while !done.load(Ordering::Relaxed) {
        if tap.wait_wake(Duration::from_millis(100)).is_err() {
            c.errors.fetch_add(1, Ordering::Relaxed);
        }
        loop {
            match tap.next_sample() {
                Ok(Some(sample)) => {
                    // Ticks the tap's buffer dropped (it was not drained in time).
                    if sample.flags & RobotSample::FLAG_WARMUP == 0 {
                        if let Some(l) = last {
                            c.lost.fetch_add(sample.tick.saturating_sub(l + 1), Ordering::Relaxed);
                        }
                        last = Some(sample.tick);
                    }
                    if let Ok(mut v) = history.lock() {
                        if v.len() == OBSERVER_BUFFER {
                            v.pop_front();
                        }
                        v.push_back(sample);
                    }
                    match queue.try_send(sample) {
                        Ok(()) => {}
                        // The link has been stuck for OUTBOX_SAMPLES ticks.
                        Err(std::sync::mpsc::TrySendError::Full(_)) => {
                            c.lost.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                            c.errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    c.errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
        }
    }
}

/// Controller → plant: every command, published into the robot's iceoryx2 command service.
fn forward_commands(
    s: &Session,
    d: &Domain,
    robot: usize,
    wait: Duration,
    done: &AtomicBool,
    c: &BridgeCounters,
    admission: &Admission,
) -> Result<(), TransportError> {
    if !controller_arrived(s, d, robot, wait, done)? {
        return Ok(());
    }
    let port = CommandPort::open(d, robot, wait)?;
    let commands = s
        .declare_subscriber(robot_key(d, robot, "command/*"))
        .with(FifoChannel::new(64))
        .wait()
        .map_err(zerr("command subscriber"))?;
    while !done.load(Ordering::Relaxed) {
        match commands.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(sample)) if !admission.accepts(last_chunk(sample.key_expr().as_str())) => {
                // Not the admitted controller's: never reaches the plant.
                c.refused.fetch_add(1, Ordering::Relaxed);
            }
            Ok(Some(sample)) => match RobotCommand::from_bytes(&sample.payload().to_bytes()) {
                // A command must name the robot whose key it came on: one that names another
                // (or none) is malformed, never forwarded.
                Some(cmd) if cmd.robot as usize == robot => {
                    if port.send(&cmd).is_ok() {
                        c.commands.fetch_add(1, Ordering::Relaxed);
                    } else {
                        c.errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                _ => {
                    c.malformed.fetch_add(1, Ordering::Relaxed);
                }
            },
            Ok(None) => {}
            Err(_) => {
                c.errors.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(POLL);
            }
        }
    }
    Ok(())
}
