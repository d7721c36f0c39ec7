//! The core's messages as iceoryx2 payloads: a transparent wrapper that implements
//! `ZeroCopySend` (the core does not know iceoryx2), with the type names the messages always
//! had, so that processes built separately still match.

use iceoryx2::prelude::ZeroCopySend;

use crate::message::{MonitorTick, PlantTelemetry, RobotCommand, RobotSample};

/// A message in shared memory: the same bytes as `T` (`repr(transparent)`).
#[repr(transparent)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shm<T>(pub T);

macro_rules! zero_copy {
    ($t:ty, $name:literal) => {
        // SAFETY: `$t` is `#[repr(C)]` plain data (numbers and arrays of numbers, no pointer),
        // and `Shm` is transparent over it.
        unsafe impl ZeroCopySend for Shm<$t> {
            unsafe fn type_name() -> &'static str {
                $name
            }
        }
    };
}

zero_copy!(RobotSample, "cotransport::RobotSample");
zero_copy!(RobotCommand, "cotransport::RobotCommand");
zero_copy!(PlantTelemetry, "cotransport::PlantTelemetry");
zero_copy!(MonitorTick, "cotransport::MonitorTick");
