//! What a run leaves behind, the same for the simulator and the real-time recorder, and what
//! reads it back: the per-tick analysis, the series and the summary ([`summary`]), the series read back ([`table`]), the
//! incidents ([`incidents`]), the real-time timing figures ([`timing`]), the MCAP file
//! ([`mcap`]), the monitor's relayed figures ([`relay`]), the PNG figures ([`plots`]) and the
//! run directory and printed summary ([`output`]). The process that records a real-time run is
//! `cotransport_run::recorder`.

pub mod faults;
pub mod incidents;
pub mod mcap;
pub mod output;
pub mod plots;
pub mod relay;
pub mod summary;
pub mod table;
pub mod timing;

pub use summary::{RunRecorder, Summary};
pub use table::Table;
