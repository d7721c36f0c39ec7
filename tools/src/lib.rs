//! The operator's tools over runs: the live dashboard ([`monitor`]), reports and comparisons of
//! run directories ([`report`]), replays of a recorded run through a law ([`replay`]), every paper case with its figures ([`paper`]) and parameter
//! sweeps ([`sweep`]).

pub mod monitor;
pub mod paper;
pub mod replay;
pub mod report;
pub mod sweep;
