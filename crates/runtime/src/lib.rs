//! The parts every cotransport process shares and that know no physics: the fixed-size
//! messages exchanged each tick (DESIGN §2), the domain and its iceoryx2 services, clocks
//! (absolute-deadline ticker, local clocks with skew), real-time setup, timing statistics and
//! the allocation counter; and the Zenoh bridge for controllers on other hosts.

pub mod alloc;
pub mod budget;
pub mod clock;
pub mod domain;
pub mod inproc;
pub mod ipc;
pub mod message;
pub mod net;
pub mod rt;
mod shm_page;
pub mod stall;
pub mod stats;
pub mod status;
pub mod transport;
pub mod wake;

pub use clock::{monotonic_ns, LocalClock, Ticker};
pub use domain::Domain;
pub use message::{MonitorTick, PlantTelemetry, RobotCommand, RobotSample, LAW_STATE_LEN, MAX_RT_ROBOTS};
