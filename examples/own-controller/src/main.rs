//! `own-controller`: the paper's decentralized law — PD motion control (14) plus integral force
//! control (20) in the robot's contact frame — written anew, outside cotransport, through its
//! law API ([`ControlLaw`]), and run as a robot's real-time controller process by
//! [`cotransport_run::program::main`]. `cotransport run --controller-program PATH` starts it in
//! place of the built-in controller; `cotransport replay RUN_DIR` then checks every command it
//! sent against the built-in law's, bit for bit.

use anyhow::{bail, Result};
use cotransport_controllers::{
    to_contact, to_world, ControlLaw, MotionGains, Planar, RobotCommand, RobotLaw, RobotSample, RobotTrajectory,
    SetpointFrame,
};
use cotransport_run::RunConfig;
use nalgebra::Vector3;

/// Counts allocations, so that the run's report proves the loop allocation-free (required).
#[global_allocator]
static ALLOCATOR: cotransport_runtime::alloc::CountingAllocator = cotransport_runtime::alloc::CountingAllocator;

/// One robot's law: `u = −K_p (x − x_des) − K_d ẋ + R(θ)(k_f z + f_sd)` and
/// `z ← z − T (R(θ)ᵀ f − f_sd)`; its rejoin state `(z, k_f, I_{k+1})`, I the force sensor's
/// integrating channel at the next sample (so that lost samples are integrated exactly).
#[derive(Clone, Copy, Debug)]
struct OwnLaw {
    trajectory: RobotTrajectory,
    motion: MotionGains,
    kf: f64,
    fsd: Planar,
    period_s: f64,
    z: Planar,
    i_next: Planar,
}

impl ControlLaw for OwnLaw {
    const REJOIN_WORDS: usize = 7;

    fn update(&mut self, s: &RobotSample, t_local_s: f64) -> RobotCommand {
        let u = self.motion.force(&s.position(), &self.trajectory.desired(t_local_s), &s.velocity());
        let out = to_world(s.position[0], &(self.z * self.kf + self.fsd));
        self.catch_up(s, t_local_s);
        RobotCommand::new(s.tick, u + out)
    }

    fn save(&self, out: &mut [f64]) {
        let (z, i) = (self.z, self.i_next);
        out.copy_from_slice(&[z[0], z[1], z[2], self.kf, i[0], i[1], i[2]]);
    }

    fn restore(&mut self, w: &[f64]) {
        (self.z, self.kf, self.i_next) = (Vector3::new(w[0], w[1], w[2]), w[3], Vector3::new(w[4], w[5], w[6]));
    }

    fn catch_up(&mut self, s: &RobotSample, _t_local_s: f64) {
        let measured = to_contact(s.position[0], &s.force());
        self.z -= (measured - self.fsd) * self.period_s;
        self.i_next = Vector3::from(s.force_integral_ns) + measured * self.period_s;
    }

    fn skip_to(&mut self, missed: u64, s: &RobotSample) {
        let now = Vector3::from(s.force_integral_ns);
        self.z -= now - self.i_next - self.fsd * (missed as f64 * self.period_s);
        self.i_next = now;
    }

    fn start_from(&mut self, s: &RobotSample) {
        if self.kf > 0.0 {
            self.z = (to_contact(s.position[0], &s.force()) - self.fsd) / self.kf;
        }
    }

    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        Some(self.trajectory.desired(t_local_s))
    }

    fn setpoint_world(&self, theta: f64) -> Planar {
        to_world(theta, &self.fsd)
    }
}

/// Robot `i`'s law from the run's scenario: its trajectory, gains and squeeze set point.
fn law(cfg: &RunConfig, robot: cotransport_run::program::RobotId) -> Result<OwnLaw> {
    let s = &cfg.scenario;
    let i = robot.index();
    let decentralized = matches!(s.robot_law(i), Some(RobotLaw::Decentralized(_)));
    if !decentralized || s.frame != SetpointFrame::Contact || s.adaptation.is_some() {
        bail!("own-controller implements the paper's decentralized law in the contact frame without gain adaptation; this scenario asks for another");
    }
    Ok(OwnLaw {
        trajectory: s.robot_trajectory(i),
        motion: s.robots[i].motion,
        kf: s.kf_per_s,
        fsd: s.robots[i].setpoint_n,
        period_s: s.period_s,
        z: Vector3::zeros(),
        i_next: Vector3::zeros(),
    })
}

fn main() -> std::process::ExitCode {
    cotransport_run::program::main(law)
}
