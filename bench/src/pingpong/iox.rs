//! The iceoryx2 transport: the runtime's [`PlantPorts`] (A) and [`ControllerPorts`] (B) for
//! robot 1 of the endpoint's domain, plus a reply event `robot/1/reply` (B notifies after
//! sending the command; A waits on it) — the only thing the runtime does not have, since its
//! plant never blocks for commands.

use std::mem::ManuallyDrop;
use std::time::{Duration, Instant};

use cotransport_runtime::ipc::{
    self, ControllerPorts, ControllerTransport, Ipc, PlantPorts, PlantTransport, PortError, TransportError,
};
use cotransport_runtime::{Domain, RobotCommand, RobotSample};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;

use super::sock::poll_until;
use super::{LinkError, PingLink, PongLink, Transport};
use crate::BenchError;

/// Name (in the domain) of the reply event.
const REPLY: &str = "robot/1/reply";
/// B's second node, holding the reply notifier (the runtime's `controller-1` node belongs to
/// its [`ControllerPorts`]).
const PONG_NODE: &str = "pong";
/// A's node, made by [`PlantPorts`].
const PING_NODE: &str = "plant";

/// Opens or creates the reply event (either side may come first), retrying until `deadline`
/// while the other side is creating it.
fn reply_event(node: &Node<Ipc>, domain: &Domain, deadline: Instant) -> Result<EventFactory<Ipc>, BenchError> {
    let name = domain.service(REPLY);
    loop {
        match node.service_builder(&name).event().max_notifiers(1).max_listeners(1).open_or_create() {
            Ok(f) => return Ok(f),
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => {
                return Err(BenchError::Iceoryx2 { what: format!("reply event {name}"), cause: format!("{e:?}") })
            }
        }
    }
}

fn port_error(what: &str, e: impl std::fmt::Debug) -> BenchError {
    BenchError::Iceoryx2 { what: what.into(), cause: format!("{e:?}") }
}

/// Whether a node other than `own` is alive in the domain.
fn others_alive(domain: &Domain, own: &[&str]) -> bool {
    ipc::nodes(domain).iter().any(|(name, alive)| *alive && !own.contains(&name.as_str()))
}

/// Removes the domain's files (nodes' management files, the root directory) if no node of it
/// is alive: this process has dropped its own, and the other side has left or never came.
fn remove_files_if_alone(domain: &Domain) {
    if !others_alive(domain, &[]) {
        let _ = domain.remove_files();
    }
}

/// A's ports. Fields drop in order: ports, services, then the plant's node.
struct PingPorts {
    listener: Listener<Ipc>,
    _reply: EventFactory<Ipc>,
    plant: PlantPorts,
}

/// Side A.
pub(crate) struct IoxPing {
    ports: ManuallyDrop<PingPorts>,
    fd: i32,
    domain: Domain,
    wait: Duration,
    stopped: bool,
}

impl IoxPing {
    /// Creates the domain's services for one robot and the reply event's listener. Files a
    /// dead run of the same endpoint left (no node alive) are removed first.
    pub(crate) fn open(domain: &Domain, deadline: Instant, wait: Duration) -> Result<Self, BenchError> {
        if !domain.leftovers().is_empty() && !others_alive(domain, &[]) {
            domain.remove_files().map_err(|e| BenchError::io(format!("removing stale files of {}", domain.id()), e))?;
        }
        Self::open_ports(domain, deadline, wait).inspect_err(|_| remove_files_if_alone(domain))
    }

    fn open_ports(domain: &Domain, deadline: Instant, wait: Duration) -> Result<Self, BenchError> {
        let plant = PlantPorts::create(domain, 1, cotransport_runtime::ipc::OBSERVER_BUFFER)?;
        let reply = reply_event(plant.node(), domain, deadline)?;
        let listener = reply.listener_builder().create().map_err(|e| port_error("reply listener", e))?;
        // SAFETY: the descriptor stays owned by the listener, which lives as long as `self`.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Self {
            ports: ManuallyDrop::new(PingPorts { listener, _reply: reply, plant }),
            fd,
            domain: domain.clone(),
            wait,
            stopped: false,
        })
    }
}

impl PingLink for IoxPing {
    #[inline]
    fn send(&mut self, s: &RobotSample) -> Result<(), LinkError> {
        self.ports.plant.publish(0, s)?;
        // No core is the plant's here: every waiting core's group is woken.
        self.ports.plant.wake(false);
        Ok(())
    }

    #[inline]
    fn wait(&mut self, deadline_ns: u64) -> Result<bool, LinkError> {
        if !poll_until(self.fd, deadline_ns)? {
            return Ok(false);
        }
        self.ports.listener.try_wait_all(|_| {}).map_err(|_| LinkError::Port(PortError::Wait))?;
        Ok(true)
    }

    #[inline]
    fn take(&mut self) -> Result<Option<RobotCommand>, LinkError> {
        Ok(self.ports.plant.take(0)?)
    }

    fn stop(&mut self) {
        if !self.stopped {
            self.stopped = true;
            let stop = RobotSample { robot: 1, flags: RobotSample::FLAG_STOP, ..Default::default() };
            let _ = self.send(&stop);
        }
    }
}

impl Drop for IoxPing {
    /// Stops B, waits (up to the connect timeout) for B's nodes to leave, drops the ports and
    /// removes the domain's files — unless B is still alive.
    fn drop(&mut self) {
        self.stop();
        let t0 = Instant::now();
        while others_alive(&self.domain, &[PING_NODE]) && t0.elapsed() < self.wait {
            std::thread::sleep(Duration::from_millis(2));
        }
        // SAFETY: dropped once, here; never used afterwards.
        unsafe { ManuallyDrop::drop(&mut self.ports) };
        remove_files_if_alone(&self.domain);
    }
}

/// B's ports. Fields drop in order: the reply notifier and service, their node, then the
/// runtime's controller ports.
struct PongPorts {
    notifier: Notifier<Ipc>,
    _reply: EventFactory<Ipc>,
    _node: Node<Ipc>,
    ports: ControllerPorts,
}

/// Side B.
pub(crate) struct IoxPong {
    ports: ManuallyDrop<PongPorts>,
    domain: Domain,
}

impl IoxPong {
    /// Opens robot 1's services as the runtime's controller does (waiting for A to create
    /// them), and the reply event's notifier.
    pub(crate) fn open(domain: &Domain, started: Instant, wait: Duration) -> Result<Self, BenchError> {
        Self::open_ports(domain, started, wait).inspect_err(|_| remove_files_if_alone(domain))
    }

    fn open_ports(domain: &Domain, started: Instant, wait: Duration) -> Result<Self, BenchError> {
        let ports = ControllerPorts::open(domain, 1, wait, false).map_err(|e| match e {
            TransportError::NoPlant { .. } => super::no_peer(Transport::Iceoryx2, domain.id(), "ping", started),
            e => e.into(),
        })?;
        ports.update_connections();
        let node = ipc::node(domain, PONG_NODE)?;
        let reply = reply_event(&node, domain, started + wait)?;
        let notifier = reply.notifier_builder().create().map_err(|e| port_error("reply notifier", e))?;
        Ok(Self {
            ports: ManuallyDrop::new(PongPorts { notifier, _reply: reply, _node: node, ports }),
            domain: domain.clone(),
        })
    }
}

impl PongLink for IoxPong {
    #[inline]
    fn wait(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        Ok(self.ports.ports.wait_wake(timeout)?)
    }

    #[inline]
    fn take(&mut self) -> Result<Option<RobotSample>, LinkError> {
        Ok(self.ports.ports.newest()?)
    }

    #[inline]
    fn send(&mut self, c: &RobotCommand) -> Result<(), LinkError> {
        self.ports.ports.send(c)?;
        self.ports.notifier.notify().map_err(|_| LinkError::Port(PortError::Notify))?;
        Ok(())
    }
}

impl Drop for IoxPong {
    /// Drops the ports; removes the domain's files if nobody else is left (A died).
    fn drop(&mut self) {
        // SAFETY: dropped once, here; never used afterwards.
        unsafe { ManuallyDrop::drop(&mut self.ports) };
        remove_files_if_alone(&self.domain);
    }
}
