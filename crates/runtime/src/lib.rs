//! The parts every cotransport process shares and that know no physics: the fixed-size
//! messages exchanged each tick (DESIGN §2), the local clocks with skew (DESIGN §3).

pub mod clock;
pub mod message;

pub use clock::LocalClock;
pub use message::{PlantTelemetry, RobotCommand, RobotSample, MAX_RT_ROBOTS};
