//! The shared-memory transport (docs/RUNTIME.md, "Processes"; docs/DESIGN.md, "The layout"): a run's domain and its
//! iceoryx2 services, the plant's, a controller's and an observer's ports, which implement the
//! core's [`PlantTransport`](cotransport_core::PlantTransport) and
//! [`ControllerTransport`](cotransport_core::ControllerTransport) zero-copy, the futex wake
//! board that says "sample k is out" ([`wake`]), and the plant's status page ([`status`]).

pub mod domain;
pub mod ipc;
mod shm;
mod shm_page;
pub mod status;
pub mod wake;

pub use domain::Domain;
pub use shm::Shm;

use cotransport_core::{message, rt, transport};
