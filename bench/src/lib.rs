//! The latency harness's baselines: what the machine and the transports can do without
//! cotransport's control loops, measured with the runtime's own clocks, real-time setup,
//! histograms and (for iceoryx2) its own ports.
//!
//! - [`timer`]: the bare absolute-deadline timer loop (cyclictest's method, in-process);
//! - [`cyclictest`]: rt-tests' `cyclictest`, where installed, parsed into a histogram;
//! - [`pingpong`]: a plant-like process A and a controller-like process B exchanging a
//!   [`RobotSample`](cotransport_runtime::RobotSample) and a
//!   [`RobotCommand`](cotransport_runtime::RobotCommand) at 1 kHz over iceoryx2, a Unix
//!   `SOCK_SEQPACKET` socket or loopback UDP;
//! - [`floor`]: the machine's floor under the runtime at N robots: a bare plant process waking
//!   N bare controller processes once a tick with one futex broadcast (or, to compare, one
//!   eventfd or iceoryx2 event each), each answering through its own shared-memory slot;
//! - [`machine`]: what the numbers were measured on;
//! - [`hist`]: lossless text encoding of the histograms, so that results cross process
//!   boundaries as JSON.
//!
//! - [`harness`]: `cotransport bench`, the suites that measure the real runtime (the same
//!   processes a user runs) beside these baselines in one run, with distributions and ratios.
//!
//! Each baseline is a plain function; the harness and the `cotransport` binary's hidden
//! subcommands call them.

pub mod cyclictest;
mod error;
pub mod floor;
pub mod harness;
pub mod hist;
pub mod machine;
pub mod pingpong;
pub mod timer;

pub use error::BenchError;
pub use floor::{Broadcast, FloorConfig, FloorResult};
pub use pingpong::{
    ping, ping_with, pong, pong_with, PingConfig, PingResult, PongConfig, PongEnding, PongReport, Timeouts, Transport,
};
pub use timer::TimerResult;
