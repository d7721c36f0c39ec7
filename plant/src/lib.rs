//! The plant: the paper's load held by N robots (§II, docs/DESIGN.md, "The model"), integrated one period at a
//! time under the timing contract of docs/DESIGN.md, "The tick", and the contact-force sensor model.
//!
//! The constraint `x_i = φ_i(x_c)` is eliminated, so only the load's pose and velocity are
//! state; a step costs O(N) whatever N is (the system matrix is 3×3).

pub mod dynamics;
pub mod observe;
pub mod process;
pub mod safety;
pub mod sensor;

pub use dynamics::{LoadParams, LoadState, Plant, PlantError, PlantModel, RobotBody};
pub use process::{
    HardwareFailure, OverrunPolicy, PlantLoop, PlantLoopConfig, PlantPoll, PlantReport, PlantRun, PlantStall,
    PlantTick, Published, StallCause, TickInput, TickPhases, WarmPlant, MAX_STALL_ENTRIES,
};
pub use safety::{Gate, SafeMode, SafetyConfig, SafetyGate};
pub use sensor::{ForceSensor, ForceSensorConfig};
