//! The domain's iceoryx2 services and the ports each process holds (docs/DESIGN.md, "The processes").
//!
//! Per robot `i` (1-based): `robot/<i>/state` (plant → controller i, and observers) and
//! `robot/<i>/command` (controller i → plant, and observers); and `plant/telemetry` (plant →
//! observers only). "Sample k is out" is not an iceoryx2 event (one Unix datagram per
//! listener) but a futex word per core ([`crate::wake`]): one `FUTEX_WAKE` per core a tick.
//! Every service has exactly one publisher (a second one is refused), a buffer sized for the
//! newest sample for the loop's subscribers and deeper ones for observers, a history as deep
//! as the observers' buffers, sized in seconds of the run ([`record_depth`],
//! `--record-buffer`, 2 s by default: a recorder paused or restarted within it loses
//! nothing), and safe overflow (a slow observer loses its oldest samples; the publisher never
//! blocks).
//!
//! Setup and the hot path are different types: [`PlantPorts::create`],
//! [`ControllerPorts::open`] and [`ObserverPorts::open`] allocate and fail with a
//! [`TransportError`] that says what and where; the loops only call the [`PlantTransport`]
//! and [`ControllerTransport`] methods, which fail with the small `Copy` [`PortError`].
//!
//! Version: iceoryx2 0.9.3, pinned. 0.10.0 allocates a reference-counted block on every loan
//! (`loan_uninit`/`send_copy`); 0.9.3 does not, and every hot-path call here (loan, send,
//! receive) is allocation-free. The tests count it.

use std::time::{Duration, Instant};

use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe as ps_factory;

use crate::domain::Domain;
use crate::message::{MonitorTick, PlantTelemetry, RobotCommand, RobotSample};
use crate::wake::{WakeBoard, WakeListener};
use crate::Shm;

pub use crate::transport::{ControllerTransport, PlantTransport, PortError, TransportError};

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
    let err = |cause: String| TransportError::Middleware {
        middleware: "iceoryx2",
        what: format!("creating node '{name}' in domain {}", domain.id()),
        cause,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&domain.config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| err(format!("{e:?}")))
}

type PsFactory<T> = ps_factory::PortFactory<Ipc, Shm<T>, ()>;
type Pub<T> = Publisher<Ipc, Shm<T>, ()>;
type Sub<T> = Subscriber<Ipc, Shm<T>, ()>;

/// A message the domain's services carry (the core's messages, [`Shm`]-wrapped: a `where
/// Shm<T>: ZeroCopySend` goes with it).
trait Payload: Copy + std::fmt::Debug + 'static {}
impl<T: Copy + std::fmt::Debug + 'static> Payload for T {}

/// The one publish of every port: loans a chunk of shared memory, writes `value` into it and
/// sends it (no allocation with iceoryx2 0.9.3).
#[inline]
fn send<T: Payload>(publisher: &Pub<T>, value: &T) -> Result<(), PortError>
where
    Shm<T>: ZeroCopySend,
{
    let s = publisher.loan_uninit().map_err(|_| PortError::Loan)?;
    s.write_payload(Shm(*value)).send().map_err(|_| PortError::Send)?;
    Ok(())
}

/// The one receive of every port: hands the oldest waiting message to `f` where it lies in
/// shared memory (zero-copy); `None` when nothing waits.
#[inline]
fn receive_with<T: Payload, R>(sub: &Sub<T>, f: impl FnOnce(&T) -> R) -> Result<Option<R>, PortError>
where
    Shm<T>: ZeroCopySend,
{
    Ok(sub.receive().map_err(|_| PortError::Receive)?.map(|s| f(&s.payload().0)))
}

/// The oldest waiting message, copied out.
#[inline]
fn receive<T: Payload>(sub: &Sub<T>) -> Result<Option<T>, PortError>
where
    Shm<T>: ZeroCopySend,
{
    receive_with(sub, |v| *v)
}

fn create_ps<T: Payload>(node: &Node<Ipc>, name: &ServiceName, depth: usize) -> Result<PsFactory<T>, TransportError>
where
    Shm<T>: ZeroCopySend,
{
    node.service_builder(name)
        .publish_subscribe::<Shm<T>>()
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

/// Opens a publish-subscribe service, retrying until `deadline` (the plant may still be
/// starting).
fn open_ps<T: Payload>(
    node: &Node<Ipc>,
    domain: &Domain,
    name: &ServiceName,
    started: Instant,
    wait: Duration,
) -> Result<PsFactory<T>, TransportError>
where
    Shm<T>: ZeroCopySend,
{
    loop {
        match node.service_builder(name).publish_subscribe::<Shm<T>>().open() {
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

fn port_err<'a>(port: &'static str, service: &'a ServiceName) -> impl Fn(String) -> TransportError + 'a {
    move |cause| TransportError::Port { port, service: service.to_string(), cause }
}

/// Service names of robot `robot` (1-based): its state and its command.
pub fn robot_services(domain: &Domain, robot: usize) -> (ServiceName, ServiceName) {
    (domain.service(&format!("robot/{robot}/state")), domain.service(&format!("robot/{robot}/command")))
}

/// Name of the telemetry service.
pub fn telemetry_service(domain: &Domain) -> ServiceName {
    domain.service("plant/telemetry")
}

struct PlantRobot {
    state: Pub<RobotSample>,
    command: Sub<RobotCommand>,
    state_service: PsFactory<RobotSample>,
    command_service: PsFactory<RobotCommand>,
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
    wake: WakeBoard,
    /// The wake group of the plant's own core (its controllers are woken last).
    plant_group: Option<usize>,
    telemetry: Pub<PlantTelemetry>,
    telemetry_service: PsFactory<PlantTelemetry>,
    node: Node<Ipc>,
}

impl PlantPorts {
    /// Creates the domain's services for `robots` robots and the plant's ports on them, with
    /// observer buffers and histories of `depth` samples ([`record_depth`]).
    pub fn create(domain: &Domain, robots: usize, depth: usize) -> Result<Self, TransportError> {
        let node = node(domain, "plant")?;
        // The wake page before the services: a controller that found its services finds it.
        let wake = WakeBoard::create(domain).map_err(|e| TransportError::Service {
            service: WakeBoard::path(domain).display().to_string(),
            cause: format!("cannot create the wake page: {e}"),
        })?;
        let mut list = Vec::with_capacity(robots);
        for r in 1..=robots {
            let (sn, cn) = robot_services(domain, r);
            let state_service = create_ps::<RobotSample>(&node, &sn, depth)?;
            let command_service = create_ps::<RobotCommand>(&node, &cn, depth)?;
            let state =
                state_service.publisher_builder().create().map_err(|e| port_err("publisher", &sn)(format!("{e:?}")))?;
            let command = command_service
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|e| port_err("subscriber", &cn)(format!("{e:?}")))?;
            list.push(PlantRobot { state, command, state_service, command_service });
        }
        let tn = telemetry_service(domain);
        let telemetry_service = create_ps::<PlantTelemetry>(&node, &tn, depth)?;
        let telemetry =
            telemetry_service.publisher_builder().create().map_err(|e| port_err("publisher", &tn)(format!("{e:?}")))?;
        Ok(Self { robots: list, wake, plant_group: None, telemetry, telemetry_service, node })
    }

    /// The plant's core, once it is pinned (setup): the controllers waiting on it are woken
    /// after every other core's. `None`: no core is the plant's.
    pub fn set_plant_core(&mut self, core: Option<usize>) {
        self.plant_group = core.map(|c| c % crate::wake::CORE_GROUPS);
    }

    /// Who is not connected yet: a controller is connected when its robot's command service
    /// has a publisher and its state a subscriber; the recorder
    /// (when `recorder`) when telemetry has a subscriber and every state and command service
    /// one more.
    pub fn missing(&self, recorder: bool) -> Missing {
        let mut m = Missing::default();
        let observers = usize::from(recorder);
        for (i, r) in self.robots.iter().enumerate() {
            let cmd = r.command_service.dynamic_config();
            let controller =
                cmd.number_of_publishers() >= 1 && r.state_service.dynamic_config().number_of_subscribers() >= 1;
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
        send(&self.robots[robot].state, sample)
    }

    #[inline]
    fn on_plant_core(&self, robot: usize) -> bool {
        self.plant_group.is_some() && self.wake.robot_group(robot) == self.plant_group
    }

    #[inline]
    fn wake(&mut self, plant_core: bool) -> u32 {
        let mut used = self.wake.used_groups();
        let mut calls = 0;
        while used != 0 {
            let g = used.trailing_zeros() as usize;
            used &= used - 1;
            if (Some(g) == self.plant_group) == plant_core {
                calls += u32::from(self.wake.wake(g));
            }
        }
        calls
    }

    #[inline]
    fn take(&mut self, robot: usize) -> Result<Option<RobotCommand>, PortError> {
        // The plant's command buffer holds one sample (the newest, safe overflow): one receive.
        receive(&self.robots[robot].command)
    }

    #[inline]
    fn take_with(&mut self, robot: usize, f: impl FnOnce(&RobotCommand)) -> Result<bool, PortError> {
        // Zero-copy: the command is read where it lies in shared memory.
        Ok(receive_with(&self.robots[robot].command, f)?.is_some())
    }

    #[inline]
    fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), PortError> {
        send(&self.telemetry, t)
    }
}

/// A robot's state subscriber (deep buffer) and its wake-up, as a controller (or a bridge
/// standing in for one) holds them. The wake group is its thread's core, found at its first
/// wait (the process pins itself after opening its ports).
struct StateSide {
    state: Sub<RobotSample>,
    wake: Wake,
    state_service: PsFactory<RobotSample>,
}

/// A wake-up before and after the first wait.
enum Wake {
    /// The page, and the robot (0-based) it waits for.
    Board(Option<WakeBoard>, usize),
    /// Waiting in its core's group.
    Listening(WakeListener),
}

impl Wake {
    #[inline]
    fn wait(&mut self, timeout: Duration) -> bool {
        if let Wake::Board(board, robot) = self {
            let Some(b) = board.take() else { return false };
            *self = Wake::Listening(b.listen(*robot, crate::wake::own_group()));
        }
        match self {
            Wake::Listening(l) => l.wait(timeout),
            Wake::Board(..) => false,
        }
    }
}

impl StateSide {
    fn open(
        node: &Node<Ipc>,
        domain: &Domain,
        robot: usize,
        sn: &ServiceName,
        started: Instant,
        wait: Duration,
    ) -> Result<Self, TransportError> {
        let state_service = open_ps::<RobotSample>(node, domain, sn, started, wait)?;
        let state = state_service
            .subscriber_builder()
            .buffer_size(OBSERVER_BUFFER)
            .create()
            .map_err(|e| port_err("subscriber", sn)(format!("{e:?}")))?;
        let board = WakeBoard::open(domain).ok_or_else(|| TransportError::Service {
            service: WakeBoard::path(domain).display().to_string(),
            cause: "the plant's wake page is missing or short".into(),
        })?;
        Ok(Self { state, wake: Wake::Board(Some(board), robot - 1), state_service })
    }
}

/// One controller's ports: its own robot's state, command and wake-up, nothing else.
pub struct ControllerPorts {
    state: Sub<RobotSample>,
    command: Pub<RobotCommand>,
    wake: Wake,
    _services: (PsFactory<RobotSample>, PsFactory<RobotCommand>),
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
        Self::open_as(domain, robot, &format!("controller-{robot}"), wait, rejoin)
    }

    /// [`ControllerPorts::open`] by a node named `node_name` (what the wiring check lists as
    /// the subscriber): `controller-centralized` for the centralized baseline's one process,
    /// which holds every robot's ports.
    pub fn open_as(
        domain: &Domain,
        robot: usize,
        node_name: &str,
        wait: Duration,
        rejoin: bool,
    ) -> Result<Self, TransportError> {
        Self::try_open(domain, robot, node_name, wait, rejoin).inspect_err(|_| remove_if_unused(domain))
    }

    fn try_open(
        domain: &Domain,
        robot: usize,
        node_name: &str,
        wait: Duration,
        rejoin: bool,
    ) -> Result<Self, TransportError> {
        let node = node(domain, node_name)?;
        let (sn, cn) = robot_services(domain, robot);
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
        let StateSide { state, wake, state_service } = StateSide::open(&node, domain, robot, &sn, started, wait)?;
        Ok(Self { state, command, wake, _services: (state_service, command_service), _node: node })
    }

    /// Connects the command publisher to the plant now.
    pub fn update_connections(&self) {
        let _ = self.command.update_connections();
    }
}

impl ControllerTransport for ControllerPorts {
    #[inline]
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        Ok(self.wake.wait(timeout))
    }

    #[inline]
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        receive(&self.state)
    }

    #[inline]
    fn take_sample(&mut self, f: impl FnOnce(&RobotSample)) -> Result<bool, PortError> {
        // Zero-copy: the sample is read where it lies in shared memory.
        Ok(receive_with(&self.state, f)?.is_some())
    }

    #[inline]
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        send(&self.command, command)
    }
}

/// The plant-side half of a bridged robot's ports, the direction plant → controller: robot
/// `robot`'s state (subscriber, deep buffer) and wake-up (listener), as its controller would
/// hold them. A bridge thread in the plant's process forwards what arrives to a remote
/// controller ([`crate::net`]).
pub struct StateTap {
    state: Sub<RobotSample>,
    wake: Wake,
    _service: PsFactory<RobotSample>,
    _node: Node<Ipc>,
}

impl StateTap {
    /// Opens robot `robot`'s (1-based) state and wake-up services, waiting up to `wait`.
    pub fn open(domain: &Domain, robot: usize, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, &format!("bridge-{robot}-state"))?;
        let (sn, _) = robot_services(domain, robot);
        let StateSide { state, wake, state_service } =
            StateSide::open(&node, domain, robot, &sn, Instant::now(), wait)?;
        Ok(Self { state, wake, _service: state_service, _node: node })
    }

    /// Waits up to `timeout` for the plant's wake-up; `true` if it came.
    pub fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        Ok(self.wake.wait(timeout))
    }

    /// The oldest sample not yet taken.
    pub fn next_sample(&self) -> Result<Option<RobotSample>, PortError> {
        receive(&self.state)
    }
}

/// The plant-side half of a bridged robot's ports, the direction controller → plant: robot
/// `robot`'s command publisher (the one publisher of the service, so a local controller for a
/// bridged robot is refused).
pub struct CommandPort {
    command: Pub<RobotCommand>,
    _service: PsFactory<RobotCommand>,
    _node: Node<Ipc>,
}

impl CommandPort {
    /// Opens robot `robot`'s (1-based) command service and its publisher, waiting up to `wait`.
    pub fn open(domain: &Domain, robot: usize, wait: Duration) -> Result<Self, TransportError> {
        let node = node(domain, &format!("bridge-{robot}-command"))?;
        let (_, cn) = robot_services(domain, robot);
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
        send(&self.command, command)
    }
}

/// An observer's ports (recorder, monitor): read-only subscriptions to everything, with deep
/// buffers.
pub struct ObserverPorts {
    states: Vec<Sub<RobotSample>>,
    commands: Vec<Sub<RobotCommand>>,
    telemetry: Sub<PlantTelemetry>,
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
            let (sn, cn) = robot_services(domain, r);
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

    /// Hands up to `max` waiting samples of robot `robot` (0-based) to `f`, oldest first;
    /// returns how many. An observer that is behind takes every stream a batch at a time, so
    /// that no stream's oldest samples are overwritten while it works through another's.
    pub fn drain_states(&self, robot: usize, max: usize, f: impl FnMut(&RobotSample)) -> Result<usize, PortError> {
        drain(&self.states[robot], max, f)
    }

    /// Hands up to `max` waiting commands of robot `robot` (0-based) to `f`, oldest first;
    /// returns how many.
    pub fn drain_commands(&self, robot: usize, max: usize, f: impl FnMut(&RobotCommand)) -> Result<usize, PortError> {
        drain(&self.commands[robot], max, f)
    }

    /// Hands up to `max` waiting telemetry samples to `f`, oldest first; returns how many.
    pub fn drain_telemetry(&self, max: usize, f: impl FnMut(&PlantTelemetry)) -> Result<usize, PortError> {
        drain(&self.telemetry, max, f)
    }
}

/// The one drain of every observer: hands up to `max` of a subscriber's waiting messages to
/// `f`, oldest first, where they lie; returns how many.
fn drain<T: Payload>(sub: &Sub<T>, max: usize, mut f: impl FnMut(&T)) -> Result<usize, PortError>
where
    Shm<T>: ZeroCopySend,
{
    let mut taken = 0;
    while taken < max && receive_with(sub, &mut f)?.is_some() {
        taken += 1;
    }
    Ok(taken)
}

/// Name of the recorder's relay service (analysed ticks for monitors).
pub fn relay_service(domain: &Domain) -> ServiceName {
    domain.service("recorder/monitor")
}

fn relay_factory(node: &Node<Ipc>, name: &ServiceName) -> Result<PsFactory<MonitorTick>, TransportError> {
    node.service_builder(name)
        .publish_subscribe::<Shm<MonitorTick>>()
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
    publisher: Pub<MonitorTick>,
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
        send(&self.publisher, tick)
    }
}

/// A monitor's subscription to the recorder's relay.
pub struct RelaySubscriber {
    subscriber: Sub<MonitorTick>,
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
        drain(&self.subscriber, usize::MAX, &mut f).map(|_| ())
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
        let (sn, cn) = robot_services(domain, r);
        if let Ok(s) = node.service_builder(&sn).publish_subscribe::<Shm<RobotSample>>().open() {
            look(sn, &mut |list| {
                s.dynamic_config().list_subscribers(|d| {
                    list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                    CallbackProgression::Continue
                })
            });
        }
        if let Ok(s) = node.service_builder(&cn).publish_subscribe::<Shm<RobotCommand>>().open() {
            look(cn, &mut |list| {
                s.dynamic_config().list_subscribers(|d| {
                    list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                    CallbackProgression::Continue
                })
            });
        }
    }
    let tn = telemetry_service(domain);
    if let Ok(s) = node.service_builder(&tn).publish_subscribe::<Shm<PlantTelemetry>>().open() {
        look(tn, &mut |list| {
            s.dynamic_config().list_subscribers(|d| {
                list.push(names.get(&format!("{:?}", d.node_id)).cloned().unwrap_or_else(|| "?".into()));
                CallbackProgression::Continue
            })
        });
    }
    out
}
