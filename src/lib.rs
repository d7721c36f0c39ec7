//! cotransport: the decentralized motion and force control of *Decentralized Collaborative
//! Load Transport by Multiple Robots* as a real-time system. This crate is the `cotransport`
//! command only: its command line ([`cli`], and the tools' and the harness's flags in [`tool_args`] and
//! [`bench_args`]) and the
//! interactive shell ([`shell`]). What the
//! commands do lives in the crates beside it (docs/DESIGN.md, "The layout"): `cotransport-scenario`,
//! `cotransport-sim`, `cotransport-record`, `cotransport-run`, `cotransport-tools` and
//! `cotransport-bench`, over the runtime (`cotransport-runtime`), the plant and the controllers.

pub mod bench_args;
pub mod cli;
pub mod shell;
pub mod tool_args;
