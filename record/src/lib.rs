//! What a run leaves behind, the same for the simulator and the real-time recorder, and what
//! reads it back: the per-tick analysis, the series and the summary ([`summary`]), the series read back ([`table`], in one pass [`series`]), the
//! incidents ([`incidents`]), the real-time timing figures ([`timing`]), the recording, a ROS 2 bag
//! ([`bag`], [`bag_metadata`], [`ros2`]), the monitor's relayed figures ([`relay`]), the PNG figures ([`plots`]) and the
//! run directory and printed summary ([`output`]). The process that records a real-time run is
//! `cotransport_run::recorder`.

pub mod bag;
pub mod bag_metadata;
pub mod derive;
pub mod faults;
pub mod incidents;
pub mod output;
pub mod plots;
pub mod relay;
pub mod ros2;
pub mod series;
pub mod summary;
pub mod table;
pub mod timing;

pub use summary::{RunRecorder, Summary};
pub use table::Table;
