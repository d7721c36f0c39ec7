//! `own-controller`: the paper's decentralized law — PD motion control (14) plus integral force
//! control (20) in the robot's contact frame — written anew, outside cotransport, through its
//! law API ([`ControlLaw`]), and run as a robot's real-time controller process by
//! [`cotransport_run::program::main`]. `cotransport run --controller-program PATH` starts it in
//! place of the built-in controller; `cotransport replay RUN_DIR` then checks every command it
//! sent against the built-in law's, bit for bit.

mod law;

use anyhow::{bail, Result};
use cotransport_controllers::{RobotLaw, SetpointFrame};
use cotransport_run::RunConfig;
use law::OwnLaw;

/// Counts allocations, so that the run's report proves the loop allocation-free (required).
#[global_allocator]
static ALLOCATOR: cotransport_runtime::alloc::CountingAllocator = cotransport_runtime::alloc::CountingAllocator;

/// Robot `i`'s law from the run's scenario: its trajectory, gains and squeeze set point.
fn law(cfg: &RunConfig, robot: cotransport_run::program::RobotId) -> Result<OwnLaw> {
    let s = &cfg.scenario;
    let i = robot.index();
    let decentralized = matches!(s.robot_law(i), Some(RobotLaw::Decentralized(_)));
    if !decentralized || s.frame != SetpointFrame::Contact || s.adaptation.is_some() {
        bail!("own-controller implements the paper's decentralized law in the contact frame without gain adaptation; this scenario asks for another");
    }
    Ok(OwnLaw::new(s.robot_trajectory(i), s.robots[i].motion, s.kf_per_s, s.robots[i].setpoint_n, s.period_s))
}

fn main() -> std::process::ExitCode {
    cotransport_run::program::main(law)
}
