//! The two schemes the paper argues against, so that its claim ("tighter regulation of force
//! and higher motion speed than leader/follower", §V) can be measured rather than quoted.

use cotransport_core::{RobotCommand, RobotSample};
use cotransport_kinematics::{to_contact, to_world, Grasp, Planar};
use nalgebra::{DVector, Vector3};

use crate::decentralized::{DecentralizedLaw, ForceState, IntegralForceLaw, MotionGains};
use crate::law::ControlLaw;
use crate::trajectory::RobotTrajectory;

/// Centralized squeeze control (18) of [4]: one controller that sees every robot's force and
/// knows the grasp `A`. Motion control is still (14) per robot; the force loop acts only on
/// the squeeze component `f_s` (the projection of `f` on `N(A(θ)ᵀ)`, docs/DESIGN.md, "Corrections to the paper", 4), so
/// `F_s ∈ N(Aᵀ)` and force control does not disturb the motion:
/// `F_s = R(θ)(k_f z + f_sd)`, `z_{k+1} = z_k − T (R(θ)ᵀ f_s − f_sd)`.
#[derive(Clone, Debug)]
pub struct CentralizedSqueezeLaw {
    grasp: Grasp,
    trajectories: Vec<RobotTrajectory>,
    motion: Vec<MotionGains>,
    kf_per_s: f64,
    /// `f_s,des` in the load (contact) frame, projected on `N(A(0)ᵀ)`.
    setpoints: Vec<Planar>,
    z: Vec<Planar>,
    period_s: f64,
    force: Vec<Planar>,
    squeeze: Vec<Planar>,
}

impl CentralizedSqueezeLaw {
    /// A centralized controller for the whole grasp. The set points are projected on the
    /// squeeze subspace, as (18) requires `f_s,des ∈ N(Aᵀ)`.
    pub fn new(
        grasp: Grasp,
        trajectories: Vec<RobotTrajectory>,
        motion: Vec<MotionGains>,
        kf_per_s: f64,
        setpoints: &[Planar],
        period_s: f64,
    ) -> Self {
        let n = grasp.robots();
        let mut projected = vec![Vector3::zeros(); n];
        grasp.squeeze_component_into(0.0, setpoints, &mut projected);
        Self {
            grasp,
            trajectories,
            motion,
            kf_per_s,
            setpoints: projected,
            z: vec![Vector3::zeros(); n],
            period_s,
            force: vec![Vector3::zeros(); n],
            squeeze: vec![Vector3::zeros(); n],
        }
    }

    /// Robot `i`'s squeeze set point in the world at load angle `theta`.
    pub fn setpoint_world(&self, i: usize, theta: f64) -> Planar {
        to_world(theta, &self.setpoints[i])
    }

    /// Robot `i`'s desired position at `t_local_s`.
    pub fn desired(&self, i: usize, t_local_s: f64) -> Planar {
        self.trajectories[i].desired(t_local_s)
    }

    /// Every robot's command from every robot's sample (the load angle read from robot 1's
    /// wrist). Allocation-free.
    pub fn update_all(&mut self, samples: &[RobotSample], t_local_s: &[f64], out: &mut [RobotCommand]) {
        let theta = samples[0].position[0];
        for (f, s) in self.force.iter_mut().zip(samples) {
            *f = s.force();
        }
        self.grasp.squeeze_component_into(theta, &self.force, &mut self.squeeze);
        for i in 0..samples.len() {
            let s = &samples[i];
            let x = s.position();
            let fm = self.motion[i].force(&x, &self.trajectories[i].desired(t_local_s[i]), &s.velocity());
            let fs = to_world(theta, &(self.z[i] * self.kf_per_s + self.setpoints[i]));
            self.z[i] -= (to_contact(theta, &self.squeeze[i]) - self.setpoints[i]) * self.period_s;
            out[i] = RobotCommand::new(s.tick, fm + fs);
        }
    }

    /// The stacked integrator (for inspection).
    pub fn integrators(&self) -> DVector<f64> {
        self.grasp.stack(&self.z)
    }
}

/// A robot's role under leader/follower.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Position-controlled on its trajectory (PD (14)), with its share of the squeeze as a
    /// feed-forward; it ignores its force sensor.
    Leader,
    /// Force-compliant: no position feedback, damping `K_d` only, and integral force control
    /// (20) to its set point. It follows wherever the load goes.
    Follower,
}

/// Leader/follower (master/slave, [13]): one robot controls the motion, the others comply on
/// their own force sensors. Decentralized too, but only the leader drives the load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeaderFollowerLaw {
    /// This robot's role.
    pub role: Role,
    /// Where this robot should be (used by the leader only).
    pub trajectory: RobotTrajectory,
    /// PD gains (the follower uses `K_d` only).
    pub motion: MotionGains,
    /// The force law (the leader uses only its set point as a feed-forward).
    pub force: IntegralForceLaw,
}

/// The rejoin state is the follower's force law ([`ForceState::save`], 7 numbers); the leader's
/// is stateless (zeros).
impl LeaderFollowerLaw {
    /// The follower's motion part: pure damping `-K_d ẋ` (it tracks no trajectory of its own).
    fn follower_damping(&self, v: &Planar) -> Planar {
        -self.motion.kd.component_mul(v)
    }
}

impl ControlLaw for LeaderFollowerLaw {
    const REJOIN_WORDS: usize = ForceState::WORDS;

    #[inline]
    fn update(&mut self, sample: &RobotSample, t_local_s: f64) -> RobotCommand {
        let x = sample.position();
        let v = sample.velocity();
        let u = match self.role {
            Role::Leader => {
                self.motion.force(&x, &self.trajectory.desired(t_local_s), &v) + self.force.setpoint_world(x[0])
            }
            Role::Follower => self.follower_damping(&v) + self.force.step(sample),
        };
        RobotCommand::new(sample.tick, u)
    }

    fn save(&self, out: &mut [f64]) {
        if self.role == Role::Follower {
            self.force.state().save(out);
        }
    }

    fn restore(&mut self, words: &[f64]) {
        if self.role == Role::Follower {
            self.force.set_state(ForceState::restored(words));
        }
    }

    #[inline]
    fn catch_up(&mut self, sample: &RobotSample, _t_local_s: f64) {
        if self.role == Role::Follower {
            self.force.step(sample);
        }
    }

    fn skip_to(&mut self, missed: u64, sample: &RobotSample) {
        if self.role == Role::Follower {
            self.force.skip_to(missed, sample);
        }
    }

    /// The follower's whole command, damping included, starts at the measured force. The leader
    /// is stateless: it has nothing to absorb its PD term with, so a leader coming back far from
    /// its trajectory still steps by `K_p` times that distance.
    fn start_from(&mut self, sample: &RobotSample, _t_local_s: f64) {
        if self.role == Role::Follower {
            let damping = self.follower_damping(&sample.velocity());
            self.force.start_from(sample.position[0], &(sample.force() - damping));
        }
    }

    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        Some(self.trajectory.desired(t_local_s))
    }

    fn setpoint_world(&self, theta: f64) -> Planar {
        self.force.setpoint_world(theta)
    }
}

/// Any law that one robot runs on its own: what a controller process (or the simulator, per
/// robot) holds. Dispatch is a `match`, so the hot path stays monomorphic and allocation-free.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobotLaw {
    /// The paper's decentralized law (14) + (20).
    Decentralized(DecentralizedLaw),
    /// Leader/follower.
    LeaderFollower(LeaderFollowerLaw),
}

/// Each variant's own rejoin layout, in as many numbers as the larger needs.
impl ControlLaw for RobotLaw {
    const REJOIN_WORDS: usize = {
        let (a, b) = (DecentralizedLaw::REJOIN_WORDS, LeaderFollowerLaw::REJOIN_WORDS);
        if a > b {
            a
        } else {
            b
        }
    };

    #[inline]
    fn update(&mut self, sample: &RobotSample, t_local_s: f64) -> RobotCommand {
        match self {
            RobotLaw::Decentralized(l) => l.update(sample, t_local_s),
            RobotLaw::LeaderFollower(l) => l.update(sample, t_local_s),
        }
    }

    fn save(&self, out: &mut [f64]) {
        match self {
            RobotLaw::Decentralized(l) => l.save(&mut out[..DecentralizedLaw::REJOIN_WORDS]),
            RobotLaw::LeaderFollower(l) => l.save(&mut out[..LeaderFollowerLaw::REJOIN_WORDS]),
        }
    }

    fn restore(&mut self, words: &[f64]) {
        match self {
            RobotLaw::Decentralized(l) => l.restore(&words[..DecentralizedLaw::REJOIN_WORDS]),
            RobotLaw::LeaderFollower(l) => l.restore(&words[..LeaderFollowerLaw::REJOIN_WORDS]),
        }
    }

    #[inline]
    fn catch_up(&mut self, sample: &RobotSample, t_local_s: f64) {
        match self {
            RobotLaw::Decentralized(l) => l.catch_up(sample, t_local_s),
            RobotLaw::LeaderFollower(l) => l.catch_up(sample, t_local_s),
        }
    }

    fn skip_to(&mut self, missed: u64, sample: &RobotSample) {
        match self {
            RobotLaw::Decentralized(l) => l.skip_to(missed, sample),
            RobotLaw::LeaderFollower(l) => l.skip_to(missed, sample),
        }
    }

    fn start_from(&mut self, sample: &RobotSample, t_local_s: f64) {
        match self {
            RobotLaw::Decentralized(l) => l.start_from(sample, t_local_s),
            RobotLaw::LeaderFollower(l) => l.start_from(sample, t_local_s),
        }
    }

    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        match self {
            RobotLaw::Decentralized(l) => l.desired(t_local_s),
            RobotLaw::LeaderFollower(l) => l.desired(t_local_s),
        }
    }

    fn setpoint_world(&self, theta: f64) -> Planar {
        match self {
            RobotLaw::Decentralized(l) => l.setpoint_world(theta),
            RobotLaw::LeaderFollower(l) => l.setpoint_world(theta),
        }
    }
}
