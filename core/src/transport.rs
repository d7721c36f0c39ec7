//! The seam between the loops and the wires (docs/DESIGN.md, "The tick"): what the plant loop
//! and a controller loop need from a transport each tick ([`PlantTransport`],
//! [`ControllerTransport`]), and how setting one up or using one fails ([`TransportError`],
//! [`PortError`]). Three transports implement them: iceoryx2 shared memory ([`crate::ipc`]),
//! Zenoh for controllers on other hosts ([`crate::net`]), and the in-process one the simulator
//! drives ([`crate::inproc`]); one conformance suite (`tests/conformance.rs`) runs against all
//! three.

use std::time::Duration;

use thiserror::Error;

use crate::message::{PlantTelemetry, RobotCommand, RobotSample};

/// The transport a robot's controller talks over.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// iceoryx2 shared memory (same machine; the default).
    #[default]
    Iceoryx2,
    /// Zenoh over the network, bridged in the plant's process.
    Zenoh,
}

impl TransportKind {
    /// Every transport, for a command line's choices.
    pub const ALL: [Self; 2] = [Self::Iceoryx2, Self::Zenoh];

    /// `iceoryx2` or `zenoh`.
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

/// What one robot's bridge did, for the plant's report.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BridgeReport {
    /// The robot (1-based).
    pub robot: usize,
    /// Samples forwarded to the remote controller.
    pub samples: u64,
    /// Commands forwarded to the plant.
    pub commands: u64,
    /// Commands from a controller the bridge did not admit (dropped).
    #[serde(default)]
    pub refused: u64,
    /// Samples the bridge never saw (ticks missing between two it forwarded), or dropped
    /// because the link was stuck for longer than its queue (10 s).
    #[serde(default)]
    pub lost: u64,
    /// Samples of a backlog not sent: after the link was stuck, only the newest few of what
    /// queued meanwhile go out (the controller bridges the others from the sensor's integral).
    #[serde(default)]
    pub skipped: u64,
    /// Messages of the wrong size (dropped).
    pub malformed: u64,
    /// Failed sends or receives.
    pub errors: u64,
    /// Why a direction gave up early, if it did.
    pub failure: Option<String>,
}

/// A service or port could not be set up.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TransportError {
    /// The middleware under the transport (`middleware`: its name, e.g. "iceoryx2" or "Zenoh")
    /// failed while `what` was being done: a node, a session, a declaration, a setting.
    #[error("{middleware}: {what}: {cause}")]
    Middleware {
        /// The middleware's name.
        middleware: &'static str,
        /// What was being done, e.g. "creating node 'plant' in domain 2fde-c9a1".
        what: String,
        /// The middleware's own error, as it tells it.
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
        /// The middleware's error.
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
    /// Whether robot `robot`'s controller waits on the plant's own core: its sample goes out
    /// after the other cores' have been woken (they run while the plant publishes the rest).
    fn on_plant_core(&self, robot: usize) -> bool;
    /// Wakes the controllers of the other cores (`plant_core` false: their samples are out)
    /// or of the plant's own core ("sample k is out"). Returns the system calls it made (one
    /// per core with a waiter; none for free-running controllers, which do not wait).
    fn wake(&mut self, plant_core: bool) -> u32;
    /// Robot `robot`'s newest command, if one arrived since the last take.
    fn take(&mut self, robot: usize) -> Result<Option<RobotCommand>, PortError>;
    /// Hands robot `robot`'s newest command, if one arrived since the last take, to `f` where
    /// it lies (no copy out of the transport where it can do so); `true` if there was one.
    #[inline]
    fn take_with(&mut self, robot: usize, f: impl FnOnce(&RobotCommand)) -> Result<bool, PortError>
    where
        Self: Sized,
    {
        Ok(self.take(robot)?.map(|c| f(&c)).is_some())
    }
    /// Publishes the telemetry.
    fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), PortError>;
    /// Whether anyone reads the telemetry: without a reader (the simulator) the loop neither
    /// fills nor publishes it.
    fn wants_telemetry(&self) -> bool {
        true
    }
}

/// What a controller loop needs from a transport each tick.
pub trait ControllerTransport {
    /// Waits up to `timeout` for the plant's wake-up event; `true` if it came.
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError>;
    /// The oldest sample not yet taken (the buffer holds up to 512: after a stall the
    /// controller catches up on every sample it missed, in order).
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError>;
    /// Hands the oldest sample not yet taken to `f` where it lies (no copy out of the
    /// transport where it can do so); `true` if there was one.
    #[inline]
    fn take_sample(&mut self, f: impl FnOnce(&RobotSample)) -> Result<bool, PortError>
    where
        Self: Sized,
    {
        Ok(self.next_sample()?.map(|s| f(&s)).is_some())
    }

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
    /// Sends the answer to a sample and says what became of it: a wrapper may withhold it on
    /// purpose (the controllers' drop fault), which the caller must not count as answered.
    #[inline]
    fn send_answer(&mut self, command: &RobotCommand) -> Result<Sent, PortError> {
        self.send(command).map(|()| Sent::Delivered)
    }
}

/// What became of a command handed to [`ControllerTransport::send_answer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sent {
    /// On its way to the plant.
    Delivered,
    /// Withheld on purpose (an injected drop): the plant never sees it.
    Withheld,
}

/// A borrowed transport is a transport (a wrapper may own either).
impl<T: ControllerTransport> ControllerTransport for &mut T {
    #[inline]
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        (**self).wait_wake(timeout)
    }
    #[inline]
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        (**self).next_sample()
    }
    #[inline]
    fn take_sample(&mut self, f: impl FnOnce(&RobotSample)) -> Result<bool, PortError> {
        (**self).take_sample(f)
    }
    #[inline]
    fn newest(&mut self) -> Result<Option<RobotSample>, PortError> {
        (**self).newest()
    }
    #[inline]
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        (**self).send(command)
    }
    #[inline]
    fn send_answer(&mut self, command: &RobotCommand) -> Result<Sent, PortError> {
        (**self).send_answer(command)
    }
}

/// Where the plant loop writes its progress for other processes (the shared-memory status
/// page of `cotransport-iceoryx2`): the run's epoch once, then its tick and slip each tick.
pub trait PlantStatusBoard {
    /// The run's epoch (tick 0's deadline) [ns].
    fn set_epoch(&self, epoch_ns: u64);
    /// Ticks done and the grid's slip so far [ns].
    fn publish(&self, tick: u64, slip_ns: u64);
}
