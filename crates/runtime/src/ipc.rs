//! The domain's iceoryx2 services and the ports each process holds (DESIGN §2).
//!
//! Per robot `i` (1-based): `robot/<i>/state` (plant → controller i, and observers),
//! `robot/<i>/command` (controller i → plant, and observers) and the event `robot/<i>/wake`
//! ("sample k is out"); and `plant/telemetry` (plant → observers only). Every service has
//! exactly one publisher (a second one is refused), a buffer sized for the newest sample for
//! the loop's subscribers and deeper ones for observers, a history as deep as the observers'
//! buffers, sized in seconds of the run ([`record_depth`], `--record-buffer`, 2 s by default:
//! a recorder paused or restarted within it loses nothing), and safe overflow (a slow observer loses its oldest samples; the
//! publisher never blocks).
//!
//! Setup and the hot path are different types: [`PlantPorts::create`],
//! [`ControllerPorts::open`] and [`ObserverPorts::open`] allocate and fail with a
//! [`TransportError`] that says what and where; the loops only call the [`PlantTransport`]
//! and [`ControllerTransport`] methods, which fail with the small `Copy` [`PortError`].
//!
//! Version: iceoryx2 0.9.3, pinned. 0.10.0 allocates a reference-counted block on every loan
//! (`loan_uninit`/`send_copy`); 0.9.3 does not, and with the listener's file descriptor waited
//! on by `poll` (not the WaitSet, which allocates two vectors per wake-up in both versions, and
//! not 0.9.3's `timed_wait_*`, which formats an error string per call) every hot-path call is
//! allocation-free. The tests count it.

use std::time::{Duration, Instant};

use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};
use thiserror::Error;

use crate::domain::Domain;
use crate::message::{MonitorTick, PlantTelemetry, RobotCommand, RobotSample};

/// The iceoryx2 service type (inter-process).
pub type Ipc = iceoryx2::service::ipc::Service;

/// Subscribers a state, command or telemetry service accepts: the loop's, the recorder's and
/// two spare (monitors subscribe to the recorder's relay instead, see [`RelayPublisher`]).
pub const MAX_SUBSCRIBERS: usize = 4;
/// Monitors the recorder's relay accepts at once.
pub const MAX_MONITORS: usize = 4;
/// A monitor's buffer of relayed ticks (it drains every few tens of milliseconds).
pub const RELAY_BUFFER: usize = 256;
/// A controller's (and a Zenoh bridge's) queue of its robot's samples: what it catches up on
/// one by one after a short pause (longer gaps are bridged by the sensor's integral).
pub const OBSERVER_BUFFER: usize = 512;
/// Default depth of the recorder's buffers and of every service's history, in seconds of the
/// run: a recorder paused or restarted within it loses nothing ([`record_depth`]).
pub const RECORD_BUFFER_S: f64 = 2.0;

/// The recorder's buffer and every service's history in samples, for `buffer_s` seconds at
/// period `period_s` (never less than [`OBSERVER_BUFFER`]).
pub fn record_depth(buffer_s: f64, period_s: f64) -> usize {
    ((buffer_s / period_s).ceil() as usize).max(OBSERVER_BUFFER)
}

/// What the domain's services take in shared memory for `robots` robots at `depth`
/// ([`record_depth`]) [bytes]: each publisher's data segment holds, per iceoryx2's rule,
/// `max_subscribers · (buffer + 2 borrowed) + history + loaned` samples.
pub fn shm_bytes(robots: usize, depth: usize) -> u64 {
    let samples = (MAX_SUBSCRIBERS * (depth + 2) + depth + 2) as u64;
    let per_robot = samples * (std::mem::size_of::<RobotSample>() + std::mem::size_of::<RobotCommand>()) as u64;
    robots as u64 * per_robot + samples * std::mem::size_of::<PlantTelemetry>() as u64
}

/// A service or port could not be set up.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TransportError {
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node '{node}' in domain {domain}: {cause}")]
    Node {
        /// Node name.
        node: String,
        /// Domain id.
        domain: String,
        /// iceoryx2's error.
        cause: String,
    },
    /// A service could not be created (the plant) or opened (everyone else).
    #[error("service {service}: {cause}")]
    Service {
        /// Full service name.
        service: String,
        /// What went wrong.
        cause: String,
    },
    /// Another controller already publishes this robot's commands.
    #[error("robot {robot} already has a controller in domain {domain} (one publisher per command service): refusing to start a second one")]
    SecondPublisher {
        /// 1-based robot.
        robot: usize,
        /// Domain id.
        domain: String,
    },
    /// A port could not be created.
    #[error("{port} on {service}: {cause}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Full service name.
        service: String,
        /// iceoryx2's error.
        cause: String,
    },
    /// A Zenoh session, declaration or setting failed.
    #[error("zenoh: {what}: {cause}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// Zenoh's error.
        cause: String,
    },
    /// The plant's services did not appear in time.
    #[error("no plant in domain {domain} after {waited_s:.1} s (service {service} does not exist); is `cotransport plant --domain {domain}` running?")]
    NoPlant {
        /// Domain id.
        domain: String,
        /// The service looked for.
        service: String,
        /// How long it was looked for.
        waited_s: f64,
    },
}

/// A hot-path operation failed (no allocation, no text).
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum PortError {
    /// No shared-memory chunk could be loaned.
    #[error("loan failed")]
    Loan,
    /// A sample could not be delivered.
    #[error("send failed")]
    Send,
    /// A sample could not be received.
    #[error("receive failed")]
    Receive,
    /// The wake-up event could not be sent.
    #[error("notify failed")]
    Notify,
    /// Waiting for the wake-up event failed.
    #[error("wait failed")]
    Wait,
}

/// What the plant loop needs from a transport each tick.
pub trait PlantTransport {
    /// Publishes robot `robot`'s (0-based) sample.
    fn publish(&mut self, robot: usize, sample: &RobotSample) -> Result<(), PortError>;
    /// Wakes robot `robot`'s controller ("sample k is out").
    fn notify(&mut self, robot: usize) -> Result<(), PortError>;
    /// Robot `robot`'s newest command, if one arrived since the last take.
    fn take(&mut self, robot: usize) -> Result<Option<RobotCommand>, PortError>;
    /// Publishes the telemetry.
    fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), PortError>;
}

/// What a controller loop needs from a transport each tick.
pub trait ControllerTransport {
    /// Waits up to `timeout` for the plant's wake-up event; `true` if it came.
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError>;
    /// The oldest sample not yet taken (the buffer holds up to 512: after a stall the
    /// controller catches up on every sample it missed, in order).
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError>;

    /// The newest sample, draining the older ones.
    fn newest(&mut self) -> Result<Option<RobotSample>, PortError> {
        let mut newest = None;
        while let Some(s) = self.next_sample()? {
            newest = Some(s);
        }
        Ok(newest)
    }
    /// Sends a command.
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError>;
}

/// Makes iceoryx2 log errors only. Its warnings (e.g. a notification that a stalled
/// controller's full socket cannot take) format large structures on the heap and write to
/// stderr — inside the loop that must do neither. What they report is counted by the loops
/// instead (late commands). Call it first thing in every process.
pub fn quiet_logs() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}

/// Creates a node of the domain with iceoryx2's signal handling disabled (the launcher owns
/// the signals).
pub fn node(domain: &Domain, name: &str) -> Result<Node<Ipc>, TransportError> {
    let err = |cause: String| TransportError::Node { node: name.into(), domain: domain.id().into(), cause };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&domain.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| err(format!("{e:?}")))
}

type PsFactory<T> = ps_factory::PortFactory<Ipc, T, ()>;
type EventFactory = event_factory::PortFactory<Ipc>;

fn create_ps<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &ServiceName,
    depth: usize,
) -> Result<PsFactory<T>, TransportError> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(depth)
        .history_size(depth)
        .enable_safe_overflow(true)
        .create()
        .map_err(|e| TransportError::Service {
            service: name.to_string(),
            cause: format!("cannot create it ({e:?}); is another plant running in this domain?"),
        })
}

fn create_event(node: &Node<Ipc>, name: &ServiceName) -> Result<EventFactory, TransportError> {
    node.service_builder(name)
        .event()
        .max_notifiers(1)
        .max_listeners(2)
        .create()
        .map_err(|e| TransportError::Service { service: name.to_string(), cause: format!("cannot create it ({e:?})") })
}

/// Opens a publish-subscribe service, retrying until `deadline` (the plant may still be
/// starting).
fn open_ps<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    domain: &Domain,
    name: &ServiceName,
    started: Instant,
    wait: Duration,
) -> Result<PsFactory<T>, TransportError> {
    loop {
        match node.service_builder(name).publish_subscribe::<T>().open() {
            Ok(f) => return Ok(f),
            Err(iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::DoesNotExist)
            | Err(iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::InsufficientPermissions)
                if started.elapsed() < wait =>
            {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::DoesNotExist) => {
                return Err(TransportError::NoPlant {
                    domain: domain.id().into(),
                    service: name.to_string(),
                    waited_s: started.elapsed().as_secs_f64(),
                })
            }
            Err(e) => {
                return Err(TransportError::Service {
                    service: name.to_string(),
                    cause: format!("cannot open it ({e:?})"),
                })
            }
        }
    }
}

/// Opens an event service, retrying until `wait` has passed since `started`.
fn open_event(
    node: &Node<Ipc>,
    domain: &Domain,
    name: &ServiceName,
    started: Instant,
    wait: Duration,
) -> Result<EventFactory, TransportError> {
    use iceoryx2::service::builder::event::EventOpenError;
    loop {
        match node.service_builder(name).event().open() {
            Ok(f) => return Ok(f),
            Err(EventOpenError::DoesNotExist) | Err(EventOpenError::InsufficientPermissions)
                if started.elapsed() < wait =>
            {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(EventOpenError::DoesNotExist) => {
                return Err(TransportError::NoPlant {
                    domain: domain.id().into(),
                    service: name.to_string(),
                    waited_s: started.elapsed().as_secs_f64(),
                })
            }
            Err(e) => {
                return Err(TransportError::Service {
                    service: name.to_string(),
                    cause: format!("cannot open it ({e:?})"),
                })
            }
        }
    }
}

fn port_err<'a>(port: &'static str, service: &'a ServiceName) -> impl Fn(String) -> TransportError + 'a {
    move |cause| TransportError::Port { port, service: service.to_string(), cause }
}

/// Service names of robot `robot` (1-based).
pub fn robot_services(domain: &Domain, robot: usize) -> (ServiceName, ServiceName, ServiceName) {
    (
        domain.service(&format!("robot/{robot}/state")),
        domain.service(&format!("robot/{robot}/command")),
        domain.service(&format!("robot/{robot}/wake")),
    )
}

/// Name of the telemetry service.
pub fn telemetry_service(domain: &Domain) -> ServiceName {
    domain.service("plant/telemetry")
}

struct PlantRobot {
    state: Publisher<Ipc, RobotSample, ()>,
    command: Subscriber<Ipc, RobotCommand, ()>,
    wake: Notifier<Ipc>,
    state_service: PsFactory<RobotSample>,
    command_service: PsFactory<RobotCommand>,
    wake_service: EventFactory,
}

/// Who has not connected yet, for the start barrier's message.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Missing {
    /// Robots (1-based) whose controller is not connected.
    pub controllers: Vec<usize>,
    /// The recorder (expected but not subscribed to everything yet).
    pub recorder: bool,
}

impl Missing {
    /// Nobody is missing.
    pub fn none(&self) -> bool {
        self.controllers.is_empty() && !self.recorder
    }
}

/// The plant's ports: it creates every service of the domain. (Fields drop in order: the
/// ports, then the services, then the node, which can then remove its own files.)
pub struct PlantPorts {
    robots: Vec<PlantRobot>,
    telemetry: Publisher<Ipc, PlantTelemetry, ()>,
    telemetry_service: PsFactory<PlantTelemetry>,
    node: Node<Ipc>,
}

impl PlantPorts {
    /// Creates the domain's services for `robots` robots and the plant's ports on them, with
    /// observer buffers and histories of `depth` samples ([`record_depth`]).
    pub fn create(domain: &Domain, robots: usize, depth: usize) -> Result<Self, TransportError> {
        let node = node(domain, "plant")?;
        let mut list = Vec::with_capacity(robots);
        for r in 1..=robots {
            let (sn, cn, wn) = robot_services(domain, r);
            let state_service = create_ps::<RobotSample>(&node, &sn, depth)?;
            let command_service = create_ps::<RobotCommand>(&node, &cn, depth)?;
            let wake_service = create_event(&node, &wn)?;
            let state =
                state_service.publisher_builder().create().map_err(|e| port_err("publisher", &sn)(format!("{e:?}")))?;
            let command = command_service
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|e| port_err("subscriber", &cn)(format!("{e:?}")))?;
            let wake =
                wake_service.notifier_builder().create().map_err(|e| port_err("notifier", &wn)(format!("{e:?}")))?;
            list.push(PlantRobot { state, command, wake, state_service, command_service, wake_service });
        }
        let tn = telemetry_service(domain);
        let telemetry_service = create_ps::<PlantTelemetry>(&node, &tn, depth)?;
        let telemetry =
            telemetry_service.publisher_builder().create().map_err(|e| port_err("publisher", &tn)(format!("{e:?}")))?;
        Ok(Self { robots: list, telemetry, telemetry_service, node })
    }

    /// Who is not connected yet: a controller is connected when its robot's command service
    /// has a publisher, its state a subscriber and its wake event a listener; the recorder
    /// (when `recorder`) when telemetry has a subscriber and every state and command service
    /// one more.
    pub fn missing(&self, recorder: bool) -> Missing {
        let mut m = Missing::default();
        let observers = usize::from(recorder);
        for (i, r) in self.robots.iter().enumerate() {
            let cmd = r.command_service.dynamic_config();
            let controller = cmd.number_of_publishers() >= 1
                && r.state_service.dynamic_config().number_of_subscribers() >= 1
                && r.wake_service.dynamic_config().number_of_listeners() >= 1;
            if !controller {
                m.controllers.push(i + 1);
            }
            if recorder
                && (cmd.number_of_subscribers() < 1 + observers
                    || r.state_service.dynamic_config().number_of_subscribers() < usize::from(controller) + observers)
            {
                m.recorder = true;
            }
        }
        if recorder && self.telemetry_service.dynamic_config().number_of_subscribers() < 1 {
            m.recorder = true;
        }
        m
    }

    /// Connects the publishers to every subscriber now, during setup, not in the first ticks.
    pub fn update_connections(&self) {
        for r in &self.robots {
            let _ = r.state.update_connections();
        }
        let _ = self.telemetry.update_connections();
    }

    /// The plant's node (for inspection in tests).
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }
}

impl PlantTransport for PlantPorts {
    #[inline]
    fn publish(&mut self, robot: usize, sample: &RobotSample) -> Result<(), PortError> {
        let s = self.robots[robot].state.loan_uninit().map_err(|_| PortError::Loan)?;
        s.write_payload(*sample).send().map_err(|_| PortError::Send)?;
        Ok(())
    }

    #[inline]
    fn notify(&mut self, robot: usize) -> Result<(), PortError> {
        self.robots[robot].wake.notify().map(|_| ()).map_err(|_| PortError::Notify)
    }

    #[inline]
    fn take(&mut self, robot: usize) -> Result<Option<RobotCommand>, PortError> {
        let mut newest = None;
        while let Some(s) = self.robots[robot].command.receive().map_err(|_| PortError::Receive)? {
            newest = Some(*s.payload());
        }
        Ok(newest)
    }

    #[inline]
    fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), PortError> {
        let s = self.telemetry.loan_uninit().map_err(|_| PortError::Loan)?;
        s.write_payload(*t).send().map_err(|_| PortError::Send)?;
        Ok(())
    }
}

/// A robot's state subscriber (deep buffer) and wake-up listener, as a controller (or a
/// bridge standing in for one) holds them.
struct StateSide {
    state: Subscriber<Ipc, RobotSample, ()>,
    wake: Listener<Ipc>,
    fd: i32,
    state_service: PsFactory<RobotSample>,
    wake_service: EventFactory,
}

impl StateSide {
    fn open(
        node: &Node<Ipc>,
        domain: &Domain,
        (sn, wn): (&ServiceName, &ServiceName),
        started: Instant,
        wait: Duration,
    ) -> Result<Self, TransportError> {
        let state_service = open_ps::<RobotSample>(node, domain, sn, started, wait)?;
        let state = state_service
            .subscriber_builder()
            .buffer_size(OBSERVER_BUFFER)
            .create()
            .map_err(|e| port_err("subscriber", sn)(format!("{e:?}")))?;
        let wake_service = open_event(node, domain, wn, started, wait)?;
        let wake = wake_service.listener_builder().create().map_err(|e| port_err("listener", wn)(format!("{e:?}")))?;
        // SAFETY: the descriptor stays owned by the listener, which its owner keeps as long as it.
        let fd = unsafe { wake.file_descriptor().native_handle() };
        Ok(Self { state, wake, fd, state_service, wake_service })
    }
}

/// One controller's ports: its own robot's state, command and wake-up, nothing else.
pub struct ControllerPorts {
    state: Subscriber<Ipc, RobotSample, ()>,
    command: Publisher<Ipc, RobotCommand, ()>,
    wake: Listener<Ipc>,
    fd: i32,
    _services: (PsFactory<RobotSample>, PsFactory<RobotCommand>, EventFactory),
    _node: Node<Ipc>,
}

impl ControllerPorts {
    /// Opens robot `robot`'s (1-based) services, waiting up to `wait` for the plant to create
    /// them. The command publisher comes first, so a second controller for the same robot is
    /// refused before it touches anything else.
    ///
    /// With `rejoin` (a restart after this robot's controller died), a publisher still
    /// registered by the dead process is cleaned up (iceoryx2's dead-node cleanup) and the
    /// creation retried until `wait` has passed; a live second controller is refused either way.
    pub fn open(domain: &Domain, robot: usize, wait: Duration, rejoin: bool) -> Result<Self, TransportError> {
        Self::try_open(domain, robot, wait, rejoin).inspect_err(|_| remove_if_unused(domain))
    }

    fn try_open(domain: &Domain, robot: usize, wait: Duration, rejoin: bool) -> Result<Self, TransportError> {
        let node = node(domain, &format!("controller-{robot}"))?;
        let (sn, cn, wn) = robot_services(domain, robot);
        let started = Instant::now();
        let command_service = open_ps::<RobotCommand>(&node, domain, &cn, started, wait)?;
        let command = loop {
            match command_service.publisher_builder().create() {
                Ok(p) => break p,
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) if rejoin && started.elapsed() < wait => {
                    Node::<Ipc>::try_cleanup_dead_nodes(&domain.config());
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                    return Err(TransportError::SecondPublisher { robot, domain: domain.id().into() })
                }
                Err(e) => return Err(port_err("publisher", &cn)(format!("{e:?}"))),
            }
        };
        let StateSide { state, wake, fd, state_service, wake_service } =
            StateSide::open(&node, domain, (&sn, &wn), started, wait)?;
        Ok(Self { state, command, wake, fd, _services: (state_service, command_service, wake_service), _node: node })
    }

    /// Connects the command publisher to the plant now.
    pub fn update_connections(&self) {
        let _ = self.command.update_connections();
    }
}

/// Waits up to `timeout` on a listener's descriptor, then drains its events (`poll` and
/// `try_wait_all`: both allocation-free, unlike the WaitSet); `true` if an event came.
#[inline]
fn wait_listener(fd: i32, listener: &Listener<Ipc>, timeout: Duration) -> Result<bool, PortError> {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd.
    let r = unsafe { libc::poll(&mut pfd, 1, ms) };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted { Ok(false) } else { Err(PortError::Wait) };
    }
    if r == 0 {
        return Ok(false);
    }
    listener.try_wait_all(|_| {}).map_err(|_| PortError::Wait)?;
    Ok(true)
}

impl ControllerTransport for ControllerPorts {
    #[inline]
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        wait_listener(self.fd, &self.wake, timeout)
    }

    #[inline]
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        Ok(self.state.receive().map_err(|_| PortError::Receive)?.map(|s| *s.payload()))
    }

    #[inline]
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        let s = self.command.loan_uninit().map_err(|_| PortError::Loan)?;
        s.write_payload(*command).send().map_err(|_| PortError::Send)?;
        Ok(())
    }
}

/// The plant-side half of a bridged robot's ports, the direction plant → controller: robot
/// `robot`'s state (subscriber, deep buffer) and wake-up (listener), as its controller would
/// hold them. A bridge thread in the plant's process forwards what arrives to a remote
/// controller ([`crate::net`]).
pub struct StateTap {
    state: Subscriber<Ipc, RobotSample, ()>,
    wake: Listener<Ipc>,
    fd: i32,
    _services: (PsFactory<RobotSample>, EventFactory),
    _node: Node<Ipc>,
}

impl StateTap {
    /// Opens robot `robot`'s (1-based) state and wake-up services, waiting up to `wait`.
    pub fn open(domain: &Domain, robot: usize, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, &format!("bridge-{robot}-state"))?;
        let (sn, _, wn) = robot_services(domain, robot);
        let started = Instant::now();
        let StateSide { state, wake, fd, state_service, wake_service } =
            StateSide::open(&node, domain, (&sn, &wn), started, wait)?;
        Ok(Self { state, wake, fd, _services: (state_service, wake_service), _node: node })
    }

    /// Waits up to `timeout` for the plant's wake-up event; `true` if it came.
    pub fn wait_wake(&self, timeout: Duration) -> Result<bool, PortError> {
        wait_listener(self.fd, &self.wake, timeout)
    }

    /// The oldest sample not yet taken.
    pub fn next_sample(&self) -> Result<Option<RobotSample>, PortError> {
        Ok(self.state.receive().map_err(|_| PortError::Receive)?.map(|s| *s.payload()))
    }
}

/// The plant-side half of a bridged robot's ports, the direction controller → plant: robot
/// `robot`'s command publisher (the one publisher of the service, so a local controller for a
/// bridged robot is refused).
pub struct CommandPort {
    command: Publisher<Ipc, RobotCommand, ()>,
    _service: PsFactory<RobotCommand>,
    _node: Node<Ipc>,
}

impl CommandPort {
    /// Opens robot `robot`'s (1-based) command service and its publisher, waiting up to `wait`.
    pub fn open(domain: &Domain, robot: usize, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, &format!("bridge-{robot}-command"))?;
        let (_, cn, _) = robot_services(domain, robot);
        let service = open_ps::<RobotCommand>(&node, domain, &cn, Instant::now(), wait)?;
        let command = service.publisher_builder().create().map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => {
                TransportError::SecondPublisher { robot, domain: domain.id().into() }
            }
            e => port_err("publisher", &cn)(format!("{e:?}")),
        })?;
        let _ = command.update_connections();
        Ok(Self { command, _service: service, _node: node })
    }

    /// Publishes a command.
    pub fn send(&self, command: &RobotCommand) -> Result<(), PortError> {
        let s = self.command.loan_uninit().map_err(|_| PortError::Loan)?;
        s.write_payload(*command).send().map_err(|_| PortError::Send)?;
        Ok(())
    }
}

/// An observer's ports (recorder, monitor): read-only subscriptions to everything, with deep
/// buffers.
pub struct ObserverPorts {
    states: Vec<Subscriber<Ipc, RobotSample, ()>>,
    commands: Vec<Subscriber<Ipc, RobotCommand, ()>>,
    telemetry: Subscriber<Ipc, PlantTelemetry, ()>,
    _services: Vec<(PsFactory<RobotSample>, PsFactory<RobotCommand>)>,
    _telemetry_service: PsFactory<PlantTelemetry>,
    _node: Node<Ipc>,
}

impl ObserverPorts {
    /// Subscribes `name` (a node name: `recorder`, `monitor`) to every service of `robots`
    /// robots, waiting up to `wait` for the plant.
    pub fn open(domain: &Domain, name: &str, robots: usize, wait: Duration) -> Result<Self, TransportError> {
        Self::try_open(domain, name, robots, wait).inspect_err(|_| remove_if_unused(domain))
    }

    fn try_open(domain: &Domain, name: &str, robots: usize, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, name)?;
        let started = Instant::now();
        let tn = telemetry_service(domain);
        let telemetry_service = open_ps::<PlantTelemetry>(&node, domain, &tn, started, wait)?;
        // As deep as the plant made the services (`--record-buffer`).
        let depth = telemetry_service.static_config().subscriber_max_buffer_size();
        let telemetry = telemetry_service
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(|e| port_err("subscriber", &tn)(format!("{e:?}")))?;
        let mut services = Vec::with_capacity(robots);
        let mut states = Vec::with_capacity(robots);
        let mut commands = Vec::with_capacity(robots);
        for r in 1..=robots {
            let (sn, cn, _) = robot_services(domain, r);
            let ss = open_ps::<RobotSample>(&node, domain, &sn, started, wait)?;
            let cs = open_ps::<RobotCommand>(&node, domain, &cn, started, wait)?;
            states.push(
                ss.subscriber_builder()
                    .buffer_size(depth)
                    .create()
                    .map_err(|e| port_err("subscriber", &sn)(format!("{e:?}")))?,
            );
            commands.push(
                cs.subscriber_builder()
                    .buffer_size(depth)
                    .create()
                    .map_err(|e| port_err("subscriber", &cn)(format!("{e:?}")))?,
            );
            services.push((ss, cs));
        }
        Ok(Self {
            states,
            commands,
            telemetry,
            _services: services,
            _telemetry_service: telemetry_service,
            _node: node,
        })
    }

    /// Number of robots observed.
    pub fn robots(&self) -> usize {
        self.states.len()
    }

    /// Hands every waiting sample of robot `robot` (0-based) to `f`, oldest first.
    pub fn drain_states(&self, robot: usize, mut f: impl FnMut(&RobotSample)) -> Result<(), PortError> {
        while let Some(s) = self.states[robot].receive().map_err(|_| PortError::Receive)? {
            f(s.payload());
        }
        Ok(())
    }

    /// Hands every waiting command of robot `robot` (0-based) to `f`, oldest first.
    pub fn drain_commands(&self, robot: usize, mut f: impl FnMut(&RobotCommand)) -> Result<(), PortError> {
        while let Some(s) = self.commands[robot].receive().map_err(|_| PortError::Receive)? {
            f(s.payload());
        }
        Ok(())
    }

    /// Hands every waiting telemetry sample to `f`, oldest first.
    pub fn drain_telemetry(&self, mut f: impl FnMut(&PlantTelemetry)) -> Result<(), PortError> {
        while let Some(s) = self.telemetry.receive().map_err(|_| PortError::Receive)? {
            f(s.payload());
        }
        Ok(())
    }
}

/// Name of the recorder's relay service (analysed ticks for monitors).
pub fn relay_service(domain: &Domain) -> ServiceName {
    domain.service("recorder/monitor")
}

fn relay_factory(node: &Node<Ipc>, name: &ServiceName) -> Result<PsFactory<MonitorTick>, TransportError> {
    node.service_builder(name)
        .publish_subscribe::<MonitorTick>()
        // A restarted recorder takes over while its dead predecessor's publisher is cleaned up.
        .max_publishers(2)
        .max_subscribers(MAX_MONITORS)
        .subscriber_max_buffer_size(RELAY_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| TransportError::Service { service: name.to_string(), cause: format!("cannot create it ({e:?})") })
}

/// The recorder's relay of analysed ticks to monitors. Monitors subscribe here, never to the
/// real-time processes' services, so attaching one costs the plant and the controllers
/// nothing; a slow monitor loses its oldest ticks (safe overflow), it never slows the recorder.
pub struct RelayPublisher {
    publisher: Publisher<Ipc, MonitorTick, ()>,
    _service: PsFactory<MonitorTick>,
}

impl RelayPublisher {
    /// Creates (or, after a recorder restart, reopens) the relay of `domain` on the
    /// observer's node.
    pub fn create(observer: &ObserverPorts, domain: &Domain) -> Result<Self, TransportError> {
        let name = relay_service(domain);
        let service = relay_factory(&observer._node, &name)?;
        let publisher =
            service.publisher_builder().create().map_err(|e| port_err("publisher", &name)(format!("{e:?}")))?;
        Ok(Self { publisher, _service: service })
    }

    /// Sends one tick to every monitor.
    pub fn publish(&self, tick: &MonitorTick) -> Result<(), PortError> {
        let s = self.publisher.loan_uninit().map_err(|_| PortError::Loan)?;
        s.write_payload(*tick).send().map_err(|_| PortError::Send)?;
        Ok(())
    }
}

/// A monitor's subscription to the recorder's relay.
pub struct RelaySubscriber {
    subscriber: Subscriber<Ipc, MonitorTick, ()>,
    _service: PsFactory<MonitorTick>,
    _node: Node<Ipc>,
}

impl RelaySubscriber {
    /// Subscribes to the relay of `domain`, waiting up to `wait` for the recorder to create it.
    pub fn open(domain: &Domain, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, "monitor")?;
        let name = relay_service(domain);
        let started = Instant::now();
        let service =
            open_ps::<MonitorTick>(&node, domain, &name, started, wait).inspect_err(|_| remove_if_unused(domain))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(RELAY_BUFFER)
            .create()
            .map_err(|e| port_err("subscriber", &name)(format!("{e:?}")))?;
        Ok(Self { subscriber, _service: service, _node: node })
    }

    /// Hands every waiting tick to `f`, oldest first.
    pub fn drain(&self, mut f: impl FnMut(&MonitorTick)) -> Result<(), PortError> {
        while let Some(s) = self.subscriber.receive().map_err(|_| PortError::Receive)? {
            f(s.payload());
        }
        Ok(())
    }
}

/// After a failed open (this process's node is gone again): when no node of the domain is
/// alive any more — there was no plant, or everything ended — the files this process's
/// iceoryx2 node created are removed, so a failure leaves nothing behind.
/// Removes the domain's files if none of its nodes is alive (the last process out of a domain
/// that no launcher cleans up after).
pub fn remove_if_unused(domain: &Domain) {
    if !nodes(domain).iter().any(|(_, alive)| *alive) {
        let _ = domain.remove_files();
    }
}

/// The nodes of a domain and their state, by name: `(name, alive)`.
pub fn nodes(domain: &Domain) -> Vec<(String, bool)> {
    let mut out = Vec::new();
    let _ = Node::<Ipc>::list(&domain.config(), |state| {
        match state {
            NodeState::Alive(v) => {
                out.push((v.details().as_ref().map(|d| d.name().to_string()).unwrap_or_default(), true))
            }
            NodeState::Dead(v) => {
                out.push((v.details().as_ref().map(|d| d.name().to_string()).unwrap_or_default(), false))
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    out
}

/// For every robot service of the domain, the names of the nodes subscribed to it:
/// `(service, [node names])`. Lets a test check the wiring (decentralization).
pub fn subscribers_by_service(domain: &Domain, robots: usize) -> Vec<(String, Vec<String>)> {
    let mut names = std::collections::HashMap::new();
    let _ = Node::<Ipc>::list(&domain.config(), |state| {
        if let NodeState::Alive(v) = state {
            if let Some(d) = v.details() {
                names.insert(format!("{:?}", v.id()), d.name().to_string());
            }
        }
        CallbackProgression::Continue
    });
    let Ok(node) = node(domain, "inspector") else { return Vec::new() };
    let mut out = Vec::new();
    let mut look = |name: ServiceName, subs: &mut dyn FnMut(&mut Vec<String>)| {
        let mut list = Vec::new();
        subs(&mut list);
        out.push((name.to_string(), list));
    };
    for r in 1..=robots {
        let (sn, cn, _) = robot_services(domain, r);
        if let Ok(s) = node.service_builder(&sn).publish_subscribe::<RobotSample>().open() {
            look(sn, &mut |list| {
                s.dynamic_config().list_subscribers(|d| {
                    list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                    CallbackProgression::Continue
                })
            });
        }
        if let Ok(s) = node.service_builder(&cn).publish_subscribe::<RobotCommand>().open() {
            look(cn, &mut |list| {
                s.dynamic_config().list_subscribers(|d| {
                    list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                    CallbackProgression::Continue
                })
            });
        }
    }
    let tn = telemetry_service(domain);
    if let Ok(s) = node.service_builder(&tn).publish_subscribe::<PlantTelemetry>().open() {
        look(tn, &mut |list| {
            s.dynamic_config().list_subscribers(|d| {
                list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                CallbackProgression::Continue
            })
        });
    }
    out
}
