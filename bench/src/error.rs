//! The crate's one error type.

use cotransport_runtime::ipc::{PortError, TransportError};
use cotransport_runtime::rt::RtError;
use thiserror::Error;

/// A baseline could not be measured, or a result could not be read back.
#[derive(Debug, Error)]
pub enum BenchError {
    /// The real-time request is impossible (no such core, bad priority) or was required and
    /// refused.
    #[error("real-time setup: {0}")]
    Rt(#[from] RtError),
    /// The endpoint name cannot name an iceoryx2 domain (it must for every transport, so that
    /// one name means the same on all of them).
    #[error("endpoint '{0}' is not valid: use 1 to 12 characters a-z, 0-9 and '-'")]
    BadEndpoint(String),
    /// A setting is out of range (zero period, zero exchanges, …).
    #[error("bad configuration: {0}")]
    BadConfig(String),
    /// A transport name other than `iceoryx2`, `uds` or `udp`.
    #[error("unknown transport '{0}': use iceoryx2, uds or udp")]
    UnknownTransport(String),
    /// A broadcast name other than `futex`, `eventfd` or `iceoryx2`.
    #[error("unknown broadcast '{0}': use futex, eventfd or iceoryx2")]
    UnknownBroadcast(String),
    /// The floor's controllers could not be set up or failed.
    #[error("floor: {0}")]
    Floor(String),
    /// The runtime's iceoryx2 services or ports could not be set up.
    #[error("iceoryx2: {0}")]
    Transport(#[from] TransportError),
    /// A Zenoh session or declaration of the Zenoh ping-pong failed.
    #[error("zenoh {what}: {cause}")]
    Zenoh {
        /// What was being set up.
        what: String,
        /// Zenoh's error.
        cause: String,
    },
    /// The benchmark's own iceoryx2 service (the reply event) could not be set up.
    #[error("iceoryx2 {what}: {cause}")]
    Iceoryx2 {
        /// What was being set up.
        what: String,
        /// iceoryx2's error.
        cause: String,
    },
    /// An iceoryx2 operation failed outside the measured loop (probe, stop marker).
    #[error("iceoryx2 operation failed: {0}")]
    Port(#[from] PortError),
    /// A system call on a socket, file or directory failed.
    #[error("{what}: {source}")]
    Io {
        /// The call and its object.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The other side did not show up (connect, open or first probe) in time.
    #[error("no peer on {transport} endpoint '{endpoint}' after {waited_s:.1} s: is the {peer} side running?")]
    NoPeer {
        /// Transport name.
        transport: String,
        /// Endpoint name.
        endpoint: String,
        /// Which side was expected: `ping` or `pong`.
        peer: &'static str,
        /// How long it was waited for.
        waited_s: f64,
    },
    /// The connection to the other side closed during the measured exchanges.
    #[error("the pong side closed the {transport} connection after {exchanges} exchanges")]
    PeerLost {
        /// Transport name.
        transport: String,
        /// Exchanges completed (warm-up included) before it closed.
        exchanges: u64,
    },
    /// A result's JSON is malformed or does not describe this type.
    #[error("result JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// An encoded histogram is not valid base64 or not an HdrHistogram V2 (deflate) blob.
    #[error("encoded histogram: {0}")]
    Histogram(String),
    /// `cyclictest` could not be started or exited with an error.
    #[error("cyclictest {what}: {detail}")]
    Cyclictest {
        /// What failed (`could not be run`, `exited with …`).
        what: String,
        /// Its standard error, or the operating system's error.
        detail: String,
    },
    /// `cyclictest`'s output holds no histogram this crate can read.
    #[error("cannot read cyclictest's histogram output: {0}")]
    CyclictestOutput(String),
}

impl BenchError {
    pub(crate) fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io { what: what.into(), source }
    }
}
