//! The runtime as cotransport's processes use it, under one name: the core
//! (`cotransport-core`: messages, clocks, real-time setup, statistics, the transport seam)
//! and both transports (`cotransport-iceoryx2`, `cotransport-zenoh`). The plant and the laws
//! depend on the core only; this crate is for the binary and the harness, which wire the
//! transports (docs/DESIGN.md, "The layout").

pub use cotransport_core::{alloc, budget, clock, inproc, message, rt, stall, stats, transport};
pub use cotransport_core::{
    monotonic_ns, Clock, LocalClock, MockClock, MonitorTick, Monotonic, PlantTelemetry, RobotCommand, RobotSample,
    Ticker, LAW_STATE_LEN, MAX_RT_ROBOTS,
};
pub use cotransport_iceoryx2::{domain, ipc, status, wake, Domain};
pub use cotransport_zenoh as net;
