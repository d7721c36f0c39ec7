//! Ping-pong baselines: process A ("ping", plays the plant) sends a [`RobotSample`] on an
//! absolute 1 kHz grid, process B ("pong", plays a controller) wakes up blocked, answers a
//! [`RobotCommand`], and A blocks for the reply. The same exchange over three transports:
//!
//! - **`iceoryx2`**: the runtime's own ports, unchanged — A holds
//!   [`PlantPorts`](cotransport_runtime::ipc::PlantPorts) for one robot (publish the sample,
//!   notify `robot/1/wake`), B holds
//!   [`ControllerPorts`](cotransport_runtime::ipc::ControllerPorts) (poll the wake
//!   listener's file descriptor, `try_wait_all`, newest sample, send the command), exactly as
//!   the runtime's plant and controller do. The runtime's plant never blocks for commands;
//!   for A to block, B also notifies a reply event `robot/1/reply` after sending, and A polls
//!   that listener's descriptor the same way. Domain: [`Domain::named`]`(endpoint)`.
//! - **`uds`**: a connected `SOCK_SEQPACKET` Unix socket: reliable, ordered, message
//!   boundaries kept (one `send` is one `recv`, like a datagram) and connection-oriented, so a
//!   vanished peer is seen (`recv` returns 0) instead of waited out. B binds and listens at
//!   `$TMPDIR/cotransport-bench-<endpoint>/pong.sock` (directory mode 0700), accepts one
//!   connection and then unlinks the socket and its directory at once — a connected pair needs
//!   no file; A connects.
//! - **`udp`**: loopback datagrams, B on `127.0.0.1:P`, A on `127.0.0.1:P+1`, each socket
//!   bound and connected to the other, with `P = 20000 + 2·(FNV-1a(endpoint) mod 6000)`
//!   ([`udp_ports`]): below Linux's ephemeral range (32768–60999), so no client socket of the
//!   machine takes it. No files.
//!
//! On the sockets the payload is the raw bytes of the `#[repr(C)]` structs (both processes are
//! the same binary on the same machine; see `sock.rs`). B blocks in `poll` then `recv`s one
//! message per wake-up; A blocks in `ppoll` until the reply or the next deadline.
//!
//! Protocol: A sends probes (`FLAG_WARMUP`, ticks counting down from `u64::MAX`) every 10 ms
//! until B answers one, so either may start first (each side also retries its connect or open
//! for [`Timeouts::connect`]). Then `warmup` exchanges (`FLAG_WARMUP`) and
//! `exchanges` measured ones on the grid, sample `tick` = grid index, then a stop marker
//! (`FLAG_STOP`). An exchange whose reply has not arrived by the next deadline is a timeout;
//! a late reply is discarded by its tick. B serves until the stop marker, the connection's
//! end (uds) or [`Timeouts::idle`] without a sample.
//!
//! Per measured exchange: `publish_to_reply = reply.sent_ns − published_ns` (the runtime's
//! "round trip": state publish → command send) and `round_trip = reply arrival at A −
//! published_ns`; both `CLOCK_MONOTONIC`, comparable across processes.
//!
//! Cleanup: every file of the endpoint is gone when both sides have returned: the uds socket
//! and directory right after `accept` (A removes them again if they reappear); iceoryx2's
//! files by A, which waits for B's nodes to leave the domain and then calls
//! [`Domain::remove_files`] (B does the same if it finds no other node alive when it ends).

mod iox;
mod sock;
mod zen;

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use cotransport_runtime::alloc;
use cotransport_runtime::ipc::PortError;
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::{monotonic_ns, Domain, RobotCommand, RobotSample, Ticker};
use serde::{Deserialize, Serialize};

pub use sock::{udp_ports, uds_dir, uds_path};

use crate::BenchError;

/// The transport of a ping-pong.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Transport {
    /// iceoryx2 shared memory with event wake-ups: the runtime's ports.
    #[serde(rename = "iceoryx2")]
    Iceoryx2,
    /// A connected Unix `SOCK_SEQPACKET` socket.
    #[serde(rename = "uds")]
    UnixSocket,
    /// Loopback UDP.
    #[serde(rename = "udp")]
    Udp,
    /// Zenoh peers over loopback TCP: the runtime's network transport.
    #[serde(rename = "zenoh")]
    Zenoh,
}

impl Transport {
    /// Every transport.
    pub const ALL: [Transport; 4] = [Transport::Iceoryx2, Transport::UnixSocket, Transport::Udp, Transport::Zenoh];

    /// `iceoryx2`, `uds` or `udp`.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::UnixSocket => "uds",
            Transport::Udp => "udp",
            Transport::Zenoh => "zenoh",
        }
    }
}

impl fmt::Display for Transport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Transport {
    type Err = BenchError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Transport::ALL.into_iter().find(|t| t.name() == s).ok_or_else(|| BenchError::UnknownTransport(s.into()))
    }
}

/// How long each side waits for the other by default.
pub const DEFAULT_CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// How long B waits for a sample before giving up, by default.
pub const DEFAULT_IDLE_TIMEOUT: Duration = Duration::from_secs(5);
/// How often A probes until B answers.
pub const PROBE_INTERVAL: Duration = Duration::from_millis(10);

/// Side A's settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PingConfig {
    /// Transport.
    pub transport: Transport,
    /// Name both sides derive their addresses, paths or iceoryx2 domain from: 1 to 12
    /// characters `a-z`, `0-9`, `-` (an iceoryx2 domain id, for every transport).
    pub endpoint: String,
    /// Measured exchanges.
    pub exchanges: u64,
    /// Period of the exchanges, ns.
    pub period_ns: u64,
    /// Real-time setup of A (applied after the connection is set up, before the probe).
    pub rt: RtRequest,
    /// Exchanges on the grid before the measured ones (not recorded).
    pub warmup: u64,
}

impl PingConfig {
    /// 5000 exchanges at 1 kHz after 100 warm-up exchanges, no real-time request.
    pub fn new(transport: Transport, endpoint: &str) -> Self {
        Self {
            transport,
            endpoint: endpoint.into(),
            exchanges: 5000,
            period_ns: 1_000_000,
            rt: RtRequest::default(),
            warmup: 100,
        }
    }
}

/// Side B's settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PongConfig {
    /// Transport.
    pub transport: Transport,
    /// The endpoint A uses.
    pub endpoint: String,
    /// Real-time setup of B (applied once connected).
    pub rt: RtRequest,
}

impl PongConfig {
    /// No real-time request.
    pub fn new(transport: Transport, endpoint: &str) -> Self {
        Self { transport, endpoint: endpoint.into(), rt: RtRequest::default() }
    }
}

/// How long each side waits for the other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timeouts {
    /// A: for B to listen (uds) and to answer the first probe. B: for A to connect (uds) or
    /// to create its services (iceoryx2).
    pub connect: Duration,
    /// B stops after this long without a sample; A waits this long for B's nodes to leave
    /// (iceoryx2) before it removes the domain's files.
    pub idle: Duration,
}

impl Default for Timeouts {
    /// [`DEFAULT_CONNECT_TIMEOUT`] and [`DEFAULT_IDLE_TIMEOUT`].
    fn default() -> Self {
        Self { connect: DEFAULT_CONNECT_TIMEOUT, idle: DEFAULT_IDLE_TIMEOUT }
    }
}

/// What A measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PingResult {
    /// Transport.
    pub transport: Transport,
    /// Endpoint.
    pub endpoint: String,
    /// Period, ns.
    pub period_ns: u64,
    /// Warm-up exchanges (not recorded).
    pub warmup: u64,
    /// Measured exchanges attempted: `round_trip.count() + timeouts`.
    pub exchanges: u64,
    /// Measured exchanges without a reply before the next deadline (failed sends and
    /// overruns included).
    pub timeouts: u64,
    /// Of the timeouts, those where A itself woke up after the next deadline (its core
    /// stalled; no transport could have answered in time).
    pub overruns: u64,
    /// Failed sends and receives during the measured exchanges.
    pub errors: u64,
    /// The first of them, if any.
    pub first_error: Option<String>,
    /// Probes sent until B answered.
    pub probes: u64,
    /// `reply.sent_ns − published_ns` per answered exchange.
    #[serde(with = "crate::hist::serde_base64")]
    pub publish_to_reply: LatencyHistogram,
    /// `reply arrival − published_ns` per answered exchange.
    #[serde(with = "crate::hist::serde_base64")]
    pub round_trip: LatencyHistogram,
    /// A's own wake-up latency (woke − deadline) per measured exchange: the timer's floor
    /// under the same load.
    #[serde(with = "crate::hist::serde_base64")]
    pub wake: LatencyHistogram,
    /// Heap allocations of A during the measured exchanges; `None` when the process does not
    /// count them (no counting allocator).
    pub allocations_in_loop: Option<u64>,
    /// What A's real-time request got.
    pub granted: RtGranted,
    /// Files of the endpoint still present after A's cleanup (empty unless B outlived A's
    /// wait for it, [`Timeouts::idle`]).
    pub leftovers: Vec<PathBuf>,
}

impl PingResult {
    /// JSON, the histograms losslessly encoded ([`crate::hist`]).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a PingResult serializes")
    }

    /// Reads what [`PingResult::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, BenchError> {
        Ok(serde_json::from_str(text)?)
    }
}

/// How B's service ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PongEnding {
    /// A sent the stop marker.
    Stopped,
    /// A closed the connection (uds).
    PeerClosed,
    /// No sample for the idle timeout.
    Idle,
    /// Every call failed, many times in a row.
    Failed,
}

/// What B did.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PongReport {
    /// Transport.
    pub transport: Transport,
    /// Endpoint.
    pub endpoint: String,
    /// Measured samples answered.
    pub answered: u64,
    /// Probe and warm-up samples answered.
    pub warmup_answered: u64,
    /// Wake-ups without a sample.
    pub idle_wakeups: u64,
    /// Failed waits, receives and sends.
    pub errors: u64,
    /// The first of them, if any.
    pub first_error: Option<String>,
    /// How it ended.
    pub ending: PongEnding,
    /// Heap allocations of B from its first measured sample on; `None` when the process does
    /// not count them.
    pub allocations_in_loop: Option<u64>,
    /// What B's real-time request got.
    pub granted: RtGranted,
}

impl PongReport {
    /// JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a PongReport serializes")
    }

    /// Reads what [`PongReport::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, BenchError> {
        Ok(serde_json::from_str(text)?)
    }
}

/// Files of `endpoint` for `transport` that exist now (after both sides are done: none).
pub fn leftovers(transport: Transport, endpoint: &str) -> Vec<PathBuf> {
    match transport {
        Transport::Iceoryx2 => Domain::named(endpoint).map(|d| d.leftovers()).unwrap_or_default(),
        Transport::UnixSocket => [uds_path(endpoint), uds_dir(endpoint)].into_iter().filter(|p| p.exists()).collect(),
        Transport::Udp | Transport::Zenoh => Vec::new(),
    }
}

/// A hot-path failure: no allocation, no text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LinkError {
    /// An iceoryx2 port failed.
    Port(PortError),
    /// A system call failed with this `errno`.
    Os(i32),
    /// The peer closed the connection.
    Closed,
    /// A message of this many bytes, not the expected size.
    Malformed(usize),
}

impl fmt::Display for LinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkError::Port(e) => write!(f, "iceoryx2: {e}"),
            LinkError::Os(errno) => write!(f, "{}", std::io::Error::from_raw_os_error(*errno)),
            LinkError::Closed => f.write_str("connection closed by the peer"),
            LinkError::Malformed(n) => write!(f, "message of {n} bytes, not a sample or command"),
        }
    }
}

impl From<PortError> for LinkError {
    fn from(e: PortError) -> Self {
        LinkError::Port(e)
    }
}

/// Side A of a transport. Dropping it sends the stop marker (if [`PingLink::stop`] was not
/// called) and removes the endpoint's files.
pub(crate) trait PingLink {
    /// Sends a sample (and wakes B).
    fn send(&mut self, s: &RobotSample) -> Result<(), LinkError>;
    /// Blocks until something may be read or `deadline_ns` (`CLOCK_MONOTONIC`) passes;
    /// `false` at the deadline.
    fn wait(&mut self, deadline_ns: u64) -> Result<bool, LinkError>;
    /// A reply, if one is there (never blocks).
    fn take(&mut self) -> Result<Option<RobotCommand>, LinkError>;
    /// Sends the stop marker (once).
    fn stop(&mut self);
}

/// Side B of a transport.
pub(crate) trait PongLink {
    /// Blocks until A's wake-up or `timeout`; `false` on timeout.
    fn wait(&mut self, timeout: Duration) -> Result<bool, LinkError>;
    /// The sample that woke it (iceoryx2: the newest one), if any.
    fn take(&mut self) -> Result<Option<RobotSample>, LinkError>;
    /// Sends a reply (and wakes A).
    fn send(&mut self, c: &RobotCommand) -> Result<(), LinkError>;
}

/// The iceoryx2 domain (and, for every transport, the check) of an endpoint name.
fn endpoint_domain(endpoint: &str) -> Result<Domain, BenchError> {
    Domain::named(endpoint).map_err(|_| BenchError::BadEndpoint(endpoint.into()))
}

fn no_peer(transport: Transport, endpoint: &str, peer: &'static str, started: Instant) -> BenchError {
    BenchError::NoPeer {
        transport: transport.name().into(),
        endpoint: endpoint.into(),
        peer,
        waited_s: started.elapsed().as_secs_f64(),
    }
}

/// Runs side A: connects (or creates the services), applies `cfg.rt`, probes until B
/// answers, then runs the exchanges and stops B. Returns when B has left and the endpoint's
/// files are removed. Waits [`Timeouts::default`].
pub fn ping(cfg: &PingConfig) -> Result<PingResult, BenchError> {
    ping_with(cfg, &Timeouts::default())
}

/// [`ping`] with other timeouts.
pub fn ping_with(cfg: &PingConfig, timeouts: &Timeouts) -> Result<PingResult, BenchError> {
    let domain = endpoint_domain(&cfg.endpoint)?;
    if cfg.period_ns == 0 || cfg.exchanges == 0 {
        return Err(BenchError::BadConfig("ping needs a positive period and at least one exchange".into()));
    }
    cotransport_runtime::ipc::quiet_logs();
    let started = Instant::now();
    let deadline = started + timeouts.connect;
    let t = timeouts;
    let mut result = match cfg.transport {
        Transport::Iceoryx2 => run_ping(iox::IoxPing::open(&domain, deadline, t.idle)?, cfg, t, started)?,
        Transport::UnixSocket => {
            run_ping(sock::SocketLink::uds_ping(&cfg.endpoint, started, deadline)?, cfg, t, started)?
        }
        Transport::Udp => run_ping(sock::SocketLink::udp_ping(&cfg.endpoint)?, cfg, t, started)?,
        Transport::Zenoh => run_ping(zen::ping(&domain, &cfg.rt)?, cfg, t, started)?,
    };
    result.leftovers = leftovers(cfg.transport, &cfg.endpoint);
    Ok(result)
}

/// Outcome of one exchange.
enum Exchange {
    /// The reply and when it arrived.
    Reply(RobotCommand, u64),
    /// No reply before the deadline.
    Timeout,
}

/// Sends `sample` and blocks until its reply or `deadline_ns`. Allocation-free.
#[inline]
fn exchange<L: PingLink>(link: &mut L, sample: &RobotSample, deadline_ns: u64) -> Result<Exchange, LinkError> {
    link.send(sample)?;
    loop {
        if !link.wait(deadline_ns)? {
            return Ok(Exchange::Timeout);
        }
        while let Some(c) = link.take()? {
            if c.answers_tick == sample.tick {
                return Ok(Exchange::Reply(c, monotonic_ns()));
            }
        }
    }
}

/// The ticks of probes: counting down from here, never a grid index.
const PROBE_TICK: u64 = u64::MAX;

/// Sends probes (warm-up samples counting down from [`PROBE_TICK`]) every
/// [`PROBE_INTERVAL`] until side B answers one, or the connect timeout; the probes sent.
fn probe_until_answered<L: PingLink>(
    link: &mut L,
    sample: &mut RobotSample,
    cfg: &PingConfig,
    timeouts: &Timeouts,
    started: Instant,
) -> Result<u64, BenchError> {
    let mut probes = 0_u64;
    loop {
        if started.elapsed() > timeouts.connect {
            return Err(no_peer(cfg.transport, &cfg.endpoint, "pong", started));
        }
        sample.tick = PROBE_TICK - probes;
        sample.published_ns = monotonic_ns();
        probes += 1;
        // B may not be there yet: failures here (UDP's ECONNREFUSED) only mean "try again".
        let _ = link.send(sample);
        let until = monotonic_ns() + PROBE_INTERVAL.as_nanos() as u64;
        loop {
            match link.wait(until) {
                Ok(true) => loop {
                    match link.take() {
                        Ok(Some(c)) if c.answers_tick == sample.tick => return Ok(probes),
                        Ok(Some(_)) => {}
                        Ok(None) => break,
                        Err(LinkError::Closed) => {
                            return Err(BenchError::PeerLost { transport: cfg.transport.name().into(), exchanges: 0 })
                        }
                        Err(_) => break,
                    }
                },
                Ok(false) => break,
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(1));
                    break;
                }
            }
        }
    }
}

fn run_ping<L: PingLink>(
    mut link: L,
    cfg: &PingConfig,
    timeouts: &Timeouts,
    started: Instant,
) -> Result<PingResult, BenchError> {
    let counting = alloc::counting();
    let mut publish_to_reply = LatencyHistogram::new();
    let mut round_trip = LatencyHistogram::new();
    let mut wake = LatencyHistogram::new();
    let granted = rt::apply(&cfg.rt)?;

    // Probe until B answers.
    let mut sample = RobotSample { robot: 1, flags: RobotSample::FLAG_WARMUP, ..Default::default() };
    let probes = probe_until_answered(&mut link, &mut sample, cfg, timeouts, started)?;

    // The exchanges, on the grid. Nothing below allocates until the loop ends.
    let ticker = Ticker { epoch_ns: monotonic_ns() + cfg.period_ns, period_ns: cfg.period_ns };
    sample.epoch_ns = ticker.epoch_ns;
    let total = cfg.warmup + cfg.exchanges;
    let (mut timeouts, mut overruns, mut errors) = (0_u64, 0_u64, 0_u64);
    let mut first_error: Option<LinkError> = None;
    let mut alloc_base = alloc::allocations();
    for j in 0..total {
        let measured = j >= cfg.warmup;
        if j == cfg.warmup {
            alloc::arm();
            alloc_base = alloc::allocations();
        }
        let (woke, late_ns) = ticker.wait(j);
        let next = ticker.deadline(j + 1);
        if measured {
            wake.record_ns(late_ns);
            overruns += u64::from(woke >= next);
        }
        sample.tick = j;
        sample.t_s = (j * cfg.period_ns) as f64 * 1e-9;
        sample.flags = if measured { 0 } else { RobotSample::FLAG_WARMUP };
        sample.published_ns = monotonic_ns();
        match exchange(&mut link, &sample, next) {
            Ok(Exchange::Reply(c, arrived)) => {
                if measured {
                    publish_to_reply.record_ns(c.sent_ns as i64 - sample.published_ns as i64);
                    round_trip.record_ns(arrived as i64 - sample.published_ns as i64);
                }
            }
            Ok(Exchange::Timeout) => timeouts += u64::from(measured),
            Err(LinkError::Closed) => {
                return Err(BenchError::PeerLost { transport: cfg.transport.name().into(), exchanges: j })
            }
            Err(e) => {
                timeouts += u64::from(measured);
                errors += u64::from(measured);
                if measured {
                    first_error.get_or_insert(e);
                }
            }
        }
    }
    let allocations = alloc::allocations() - alloc_base;
    link.stop();
    drop(link);
    Ok(PingResult {
        transport: cfg.transport,
        endpoint: cfg.endpoint.clone(),
        period_ns: cfg.period_ns,
        warmup: cfg.warmup,
        exchanges: cfg.exchanges,
        timeouts,
        overruns,
        errors,
        first_error: first_error.map(|e| e.to_string()),
        probes,
        publish_to_reply,
        round_trip,
        wake,
        allocations_in_loop: counting.then_some(allocations),
        granted,
        leftovers: Vec::new(),
    })
}

/// Runs side B: connects (or opens A's services, waiting for them), applies `cfg.rt`, then
/// answers every sample until the stop marker, the end of the connection or the idle
/// timeout. Waits [`Timeouts::default`].
pub fn pong(cfg: &PongConfig) -> Result<PongReport, BenchError> {
    pong_with(cfg, &Timeouts::default())
}

/// [`pong`] with other timeouts.
pub fn pong_with(cfg: &PongConfig, timeouts: &Timeouts) -> Result<PongReport, BenchError> {
    let domain = endpoint_domain(&cfg.endpoint)?;
    cotransport_runtime::ipc::quiet_logs();
    let started = Instant::now();
    let deadline = started + timeouts.connect;
    let idle = timeouts.idle;
    match cfg.transport {
        Transport::Iceoryx2 => run_pong(iox::IoxPong::open(&domain, started, timeouts.connect)?, cfg, idle),
        Transport::UnixSocket => run_pong(sock::SocketLink::uds_pong(&cfg.endpoint, started, deadline)?, cfg, idle),
        Transport::Udp => run_pong(sock::SocketLink::udp_pong(&cfg.endpoint)?, cfg, idle),
        Transport::Zenoh => run_pong(zen::pong(&domain, deadline, &cfg.rt)?, cfg, idle),
    }
}

/// Consecutive failures after which B gives up.
const MAX_CONSECUTIVE_ERRORS: u64 = 1000;

fn run_pong<L: PongLink>(mut link: L, cfg: &PongConfig, idle: Duration) -> Result<PongReport, BenchError> {
    let counting = alloc::counting();
    let granted = rt::apply(&cfg.rt)?;
    let poll = idle.min(Duration::from_millis(100));
    let idle_ns = idle.as_nanos() as u64;
    let (mut answered, mut warmup_answered, mut idle_wakeups, mut errors, mut consecutive) = (0, 0, 0, 0, 0);
    let mut first_error: Option<LinkError> = None;
    let mut alloc_base: Option<u64> = None;
    let mut last_seen = monotonic_ns();
    let mut fail = |e: LinkError, errors: &mut u64, consecutive: &mut u64| {
        *errors += 1;
        *consecutive += 1;
        first_error.get_or_insert(e);
    };
    let ending = loop {
        if consecutive >= MAX_CONSECUTIVE_ERRORS {
            break PongEnding::Failed;
        }
        match link.wait(poll) {
            Ok(true) => {}
            Ok(false) => {
                if monotonic_ns().saturating_sub(last_seen) > idle_ns {
                    break PongEnding::Idle;
                }
                continue;
            }
            Err(e) => {
                fail(e, &mut errors, &mut consecutive);
                continue;
            }
        }
        let woke = monotonic_ns();
        let s = match link.take() {
            Ok(Some(s)) => s,
            Ok(None) => {
                idle_wakeups += 1;
                if woke.saturating_sub(last_seen) > idle_ns {
                    break PongEnding::Idle;
                }
                continue;
            }
            Err(LinkError::Closed) => break PongEnding::PeerClosed,
            Err(e) => {
                fail(e, &mut errors, &mut consecutive);
                continue;
            }
        };
        last_seen = woke;
        if s.flags & RobotSample::FLAG_STOP != 0 {
            break PongEnding::Stopped;
        }
        let measured = s.flags & RobotSample::FLAG_WARMUP == 0;
        if measured && alloc_base.is_none() {
            alloc::arm();
            alloc_base = Some(alloc::allocations());
        }
        let mut c = RobotCommand {
            answers_tick: s.tick,
            t_local_s: s.t_s,
            robot: s.robot,
            received_ns: woke,
            wake_latency_ns: woke as i64 - s.published_ns as i64,
            allocations: alloc_base.map_or(0, |b| alloc::allocations() - b),
            ..Default::default()
        };
        c.sent_ns = monotonic_ns();
        match link.send(&c) {
            Ok(()) => {
                consecutive = 0;
                if measured {
                    answered += 1;
                } else {
                    warmup_answered += 1;
                }
            }
            Err(e) => fail(e, &mut errors, &mut consecutive),
        }
    };
    let allocations = alloc_base.map_or(0, |b| alloc::allocations() - b);
    drop(link);
    Ok(PongReport {
        transport: cfg.transport,
        endpoint: cfg.endpoint.clone(),
        answered,
        warmup_answered,
        idle_wakeups,
        errors,
        first_error: first_error.map(|e| e.to_string()),
        ending,
        allocations_in_loop: counting.then_some(allocations),
        granted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transport_names_round_trip() {
        for t in Transport::ALL {
            assert_eq!(t.to_string().parse::<Transport>().unwrap(), t);
            assert_eq!(serde_json::to_string(&t).unwrap(), format!("\"{t}\""));
        }
        assert!(matches!("tcp".parse::<Transport>(), Err(BenchError::UnknownTransport(_))));
    }

    #[test]
    fn bad_settings_start_nothing() {
        let mut cfg = PingConfig::new(Transport::Udp, "Bad_Name");
        assert!(matches!(ping(&cfg), Err(BenchError::BadEndpoint(_))));
        cfg.endpoint = "ok".into();
        cfg.exchanges = 0;
        assert!(matches!(ping(&cfg), Err(BenchError::BadConfig(_))));
        assert!(matches!(pong(&PongConfig::new(Transport::Iceoryx2, "")), Err(BenchError::BadEndpoint(_))));
    }
}
