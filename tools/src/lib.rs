//! The operator's tools over runs: the live dashboard ([`monitor`]), reports and comparisons of
//! run directories ([`report`]), every paper case with its figures ([`paper`]) and parameter
//! sweeps ([`sweep`]).

pub mod monitor;
pub mod paper;
pub mod report;
pub mod sweep;
