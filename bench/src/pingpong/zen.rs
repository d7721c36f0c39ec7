//! The Zenoh transport: two peer sessions over TCP on loopback, as the runtime's remote
//! controllers use it ([`cotransport_runtime::net`]). A listens on the endpoint's port
//! ([`net::default_endpoint`] of its name) and publishes `bench/<endpoint>/ping`; B connects
//! and answers on `…/pong`. Both publishers are express (no batching); each side blocks in its
//! subscriber's FIFO until the message or the deadline. Zenoh's threads run on the side's core,
//! one priority below it, as the runtime places them. No files.

use std::time::{Duration, Instant};

use cotransport_runtime::message::Wire;
use cotransport_runtime::net::{self, open_session};
use cotransport_runtime::rt::{self, RtRequest};
use cotransport_runtime::{monotonic_ns, Domain, RobotCommand, RobotSample};
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use super::{LinkError, PingLink, PongLink};
use crate::BenchError;

fn err(what: &str) -> impl Fn(zenoh::Error) -> BenchError + '_ {
    move |e| BenchError::Zenoh { what: what.into(), cause: e.to_string() }
}

/// One side: a session, a publisher and a subscriber.
pub(crate) struct ZenohLink<T> {
    publisher: Publisher<'static>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    pending: Option<T>,
    session: Session,
}

impl<T: Wire> ZenohLink<T> {
    fn open(session: Session, endpoint: &str, send: &str, receive: &str) -> Result<Self, BenchError> {
        let publisher = session
            .declare_publisher(format!("bench/{endpoint}/{send}"))
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(err("publisher"))?;
        let subscriber = session
            .declare_subscriber(format!("bench/{endpoint}/{receive}"))
            .with(FifoChannel::new(64))
            .wait()
            .map_err(err("subscriber"))?;
        Ok(Self { publisher, subscriber, pending: None, session })
    }

    fn put<M: Wire>(&self, m: &M) -> Result<(), LinkError> {
        self.publisher.put(m.as_bytes().to_vec()).wait().map_err(|_| LinkError::Closed)
    }

    fn recv(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        if self.pending.is_some() {
            return Ok(true);
        }
        match self.subscriber.recv_timeout(timeout) {
            Ok(Some(s)) => {
                let bytes = s.payload().to_bytes();
                self.pending = Some(T::from_bytes(&bytes).ok_or(LinkError::Malformed(bytes.len()))?);
                Ok(true)
            }
            Ok(None) => Ok(false),
            Err(_) => Err(LinkError::Closed),
        }
    }

    fn take_one(&mut self) -> Result<Option<T>, LinkError> {
        if let Some(v) = self.pending.take() {
            return Ok(Some(v));
        }
        match self.subscriber.try_recv() {
            Ok(Some(s)) => {
                let bytes = s.payload().to_bytes();
                T::from_bytes(&bytes).map(Some).ok_or(LinkError::Malformed(bytes.len()))
            }
            Ok(None) => Ok(None),
            Err(_) => Err(LinkError::Closed),
        }
    }
}

impl<T> Drop for ZenohLink<T> {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}

/// Opens a session whose Zenoh threads run where the runtime puts a controller's
/// ([`net::network_request`] of the side's own placement `rt`), over plain TCP: the bare
/// Zenoh row measures the middleware's own hop.
fn session(rt: &RtRequest, listen: &[String], connect: &[String]) -> Result<Session, BenchError> {
    rt::spawning_at(&net::network_request(rt), || open_session(listen, connect, &net::LinkSecurity::Insecure))
        .0
        .map_err(|e| BenchError::Zenoh { what: "session".into(), cause: e.to_string() })
}

/// A's side: listens.
pub(crate) fn ping(domain: &Domain, rt: &RtRequest) -> Result<ZenohLink<RobotCommand>, BenchError> {
    ZenohLink::open(session(rt, &[net::default_endpoint(domain, true)], &[])?, domain.id(), "ping", "pong")
}

/// B's side: connects (Zenoh retries until A listens), and waits until `deadline` for A's
/// publisher to be there.
pub(crate) fn pong(domain: &Domain, _deadline: Instant, rt: &RtRequest) -> Result<ZenohLink<RobotSample>, BenchError> {
    ZenohLink::open(session(rt, &[], &[net::default_endpoint(domain, true)])?, domain.id(), "pong", "ping")
}

impl PingLink for ZenohLink<RobotCommand> {
    fn send(&mut self, s: &RobotSample) -> Result<(), LinkError> {
        self.put(s)
    }

    fn wait(&mut self, deadline_ns: u64) -> Result<bool, LinkError> {
        self.recv(Duration::from_nanos(deadline_ns.saturating_sub(monotonic_ns())))
    }

    fn take(&mut self) -> Result<Option<RobotCommand>, LinkError> {
        self.take_one()
    }

    fn stop(&mut self) {
        let s = RobotSample { flags: RobotSample::FLAG_STOP, ..Default::default() };
        let _ = self.put(&s);
        // Let the marker leave before the session closes.
        std::thread::sleep(Duration::from_millis(50));
    }
}

impl PongLink for ZenohLink<RobotSample> {
    fn wait(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        self.recv(timeout)
    }

    fn take(&mut self) -> Result<Option<RobotSample>, LinkError> {
        self.take_one()
    }

    fn send(&mut self, c: &RobotCommand) -> Result<(), LinkError> {
        self.put(c)
    }
}
