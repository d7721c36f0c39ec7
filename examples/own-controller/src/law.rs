//! The paper's law for one robot, written anew through cotransport's law API ([`ControlLaw`]):
//! the decentralized PD motion law (14) plus the contact-frame integral force law (20). Only the
//! trait and the re-exported items of `cotransport-controllers` are used; the project's
//! `controllers/tests/own_law.rs` runs this very file beside the built-in law on scripted samples
//! (queued, lost, safe mode, restart) and finds every command the same, bit for bit.

use cotransport_controllers::{
    to_contact, to_world, ControlLaw, MotionGains, Planar, RobotCommand, RobotSample, RobotTrajectory,
};
use nalgebra::Vector3;

/// One robot's law: `u = −K_p (x − x_des) − K_d ẋ + R(θ)(k_f z + f_sd)` and
/// `z ← z − T (R(θ)ᵀ f − f_sd)`; its rejoin state `(z, k_f, I_{k+1})`, I the force sensor's
/// integrating channel at the next sample (so that lost samples are integrated exactly).
#[derive(Clone, Copy, Debug)]
pub struct OwnLaw {
    trajectory: RobotTrajectory,
    motion: MotionGains,
    kf: f64,
    fsd: Planar,
    period_s: f64,
    z: Planar,
    i_next: Planar,
}

impl OwnLaw {
    /// The law along `trajectory` with PD gains `motion`, integral gain `kf` [1/s], squeeze set
    /// point `fsd` in the contact frame, stepping every `period_s`; `z_0 = 0`.
    pub fn new(trajectory: RobotTrajectory, motion: MotionGains, kf: f64, fsd: Planar, period_s: f64) -> Self {
        Self { trajectory, motion, kf, fsd, period_s, z: Vector3::zeros(), i_next: Vector3::zeros() }
    }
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

    fn start_from(&mut self, s: &RobotSample, t_local_s: f64) {
        // The whole next command, motion part included, equals the measured force.
        let u = self.motion.force(&s.position(), &self.trajectory.desired(t_local_s), &s.velocity());
        if self.kf > 0.0 {
            self.z = (to_contact(s.position[0], &(s.force() - u)) - self.fsd) / self.kf;
        }
    }

    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        Some(self.trajectory.desired(t_local_s))
    }

    fn setpoint_world(&self, theta: f64) -> Planar {
        to_world(theta, &self.fsd)
    }
}
