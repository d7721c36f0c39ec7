//! The runtime's core, which knows neither physics nor wires: the fixed-size messages
//! exchanged each tick (docs/RUNTIME.md, "Processes"), clocks (absolute-deadline ticker,
//! local clocks with skew, the mock clock of the simulator), real-time setup, the stall watch,
//! timing statistics and the allocation counter; and the seam between the loops and the wires
//! (docs/DESIGN.md, "The tick"): the transport traits, their errors, and the in-process
//! transport. The iceoryx2 transport (`cotransport-iceoryx2`) and the Zenoh one
//! (`cotransport-zenoh`) implement the traits in crates of their own, so that the plant and the
//! laws compile neither.

pub mod alloc;
pub mod budget;
pub mod clock;
pub mod inproc;
pub mod message;
pub mod rt;
pub mod stall;
pub mod stats;
pub mod transport;

pub use clock::{monotonic_ns, Clock, LocalClock, MockClock, Monotonic, Ticker};
pub use message::{MonitorTick, PlantTelemetry, RobotCommand, RobotSample, LAW_STATE_LEN, MAX_RT_ROBOTS};
pub use transport::{ControllerTransport, PlantStatusBoard, PlantTransport, PortError, TransportError};
