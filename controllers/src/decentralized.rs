//! The decentralized motion and force control law (paper §III): `F_i = F_m,i + F_s,i` with the
//! PD motion law (14) and the integral force law (20), `C(s) = k_f/s`, discretized as docs/DESIGN.md, "The tick"
//! fixes: the output uses the integrator state from before the sample, then the state is
//! updated with the sample.
//!
//! ```text
//! u_k     = −K_p (x_k − x_des(t_local,k)) − K_d ẋ_k + R(θ_k) (k_f z_k + f_sd)
//! z_{k+1} = z_k − T (R(θ_k)ᵀ f_k − f_sd),   z_0 = 0
//! ```
//! `f_sd` and `z` live in the robot's contact (wrist) frame, turned by its own wrist angle
//! `θ_k`; a world-frame set point (drop the rotations) is kept as an option to show why it fails
//! once the load rotates.

use cotransport_core::{RobotCommand, RobotSample};
use cotransport_kinematics::{to_contact, to_world, Planar};
use nalgebra::Vector3;

use crate::law::ControlLaw;
use crate::trajectory::RobotTrajectory;

/// Diagonal PD gains per axis `(θ, x, y)` of eq. (14). A point contact has zero rotational
/// gains (its orientation is not a degree of freedom).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionGains {
    /// `K_p,i` [N m/rad, N/m, N/m].
    pub kp: Planar,
    /// `K_d,i` [N m s/rad, N s/m, N s/m].
    pub kd: Planar,
}

impl MotionGains {
    /// Eq. (14) for one robot: `F_m,i = −K_p,i (x_i − x_des,i) − K_d,i ẋ_i`.
    #[inline]
    pub fn force(&self, x: &Planar, x_des: &Planar, v: &Planar) -> Planar {
        -self.kp.component_mul(&(x - x_des)) - self.kd.component_mul(v)
    }
}

/// The frame the squeeze set point `f_sd,i` is held in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SetpointFrame {
    /// The robot's wrist frame, turned by its own angle (docs/DESIGN.md, "The model"; default).
    #[default]
    Contact,
    /// A constant world-frame vector (unstable once the load rotates; for comparison).
    World,
}

/// The gain adaptation of §III-B.1, `k̇_f,i = −α (k_f,i − k_f,i,nom) + β ‖f_i − f_sd,i‖²`:
/// the integral gain rises with the force error and relaxes to its nominal value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainAdaptation {
    /// `α` [1/s].
    pub alpha_per_s: f64,
    /// `β` [1/(s² N²)].
    pub beta: f64,
}

/// Parameters of the integral force law (20).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceGains {
    /// Nominal integral gain `k_f` [1/s].
    pub kf_per_s: f64,
    /// `f_sd,i` in the set point's frame, `(τ, fx, fy)` [N m, N, N].
    pub setpoint_n: Planar,
    /// The frame `f_sd,i` is held in.
    pub frame: SetpointFrame,
    /// Optional gain adaptation.
    pub adaptation: Option<GainAdaptation>,
}

/// The integral force law's whole state: the integrator `z` and the current gain, with the
/// reading of the sensor's integrating channel that goes with `z` (what it will read at the
/// next sample if that sample reaches the law).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceState {
    /// The integrator `z_i` (set-point frame) [N s].
    pub z: Planar,
    /// The current integral gain `k_f,i` [1/s].
    pub kf_per_s: f64,
    /// `I_{k+1}` in the set point's frame after the law took sample `k` [N s].
    pub integral_next_ns: Planar,
}

impl ForceState {
    /// Numbers of its rejoin layout ([`ForceState::save`]).
    pub const WORDS: usize = 7;

    /// Its rejoin layout, `(z_τ, z_x, z_y, k_f, I_τ, I_x, I_y)`: the integrator, the gain, and
    /// the sensor's integral that goes with it, into `out[..7]` (docs/DESIGN.md, "Exact
    /// recovery").
    #[inline]
    pub fn save(&self, out: &mut [f64]) {
        let (z, i) = (self.z, self.integral_next_ns);
        out[..Self::WORDS].copy_from_slice(&[z[0], z[1], z[2], self.kf_per_s, i[0], i[1], i[2]]);
    }

    /// From its rejoin layout ([`ForceState::save`]).
    #[inline]
    pub fn restored(w: &[f64]) -> Self {
        Self { z: Vector3::new(w[0], w[1], w[2]), kf_per_s: w[3], integral_next_ns: Vector3::new(w[4], w[5], w[6]) }
    }
}

/// The decentralized integral force law (20) with `C(s) = k_f/s`, in discrete time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntegralForceLaw {
    gains: ForceGains,
    state: ForceState,
    period_s: f64,
}

impl IntegralForceLaw {
    /// A force law with `z_0 = 0`, stepping every `period_s`.
    pub fn new(gains: ForceGains, period_s: f64) -> Self {
        Self {
            state: ForceState { z: Vector3::zeros(), kf_per_s: gains.kf_per_s, integral_next_ns: Vector3::zeros() },
            gains,
            period_s,
        }
    }

    /// The parameters.
    pub fn gains(&self) -> &ForceGains {
        &self.gains
    }

    /// The current state.
    pub fn state(&self) -> ForceState {
        self.state
    }

    /// Replaces the state (a restarted controller resumes from a saved or estimated state).
    pub fn set_state(&mut self, state: ForceState) {
        self.state = state;
    }

    #[inline]
    fn world_to_setpoint_frame(&self, theta: f64, v: &Planar) -> Planar {
        match self.gains.frame {
            SetpointFrame::Contact => to_contact(theta, v),
            SetpointFrame::World => *v,
        }
    }

    #[inline]
    fn setpoint_frame_to_world(&self, theta: f64, v: &Planar) -> Planar {
        match self.gains.frame {
            SetpointFrame::Contact => to_world(theta, v),
            SetpointFrame::World => *v,
        }
    }

    /// `f_sd,i` in the world frame at wrist angle `theta`.
    #[inline]
    pub fn setpoint_world(&self, theta: f64) -> Planar {
        self.setpoint_frame_to_world(theta, &self.gains.setpoint_n)
    }

    /// Sets the integrator so that the output `R(θ)(k_f z + f_sd)` equals `force` (world
    /// frame): a bumpless start from the force the robot measures.
    pub fn start_from(&mut self, theta: f64, force: &Planar) {
        if self.state.kf_per_s > 0.0 {
            self.state.z = (self.world_to_setpoint_frame(theta, force) - self.gains.setpoint_n) / self.state.kf_per_s;
        }
    }

    /// The sample's integrating channel in the set point's frame.
    #[inline]
    fn integral_of(&self, sample: &RobotSample) -> Planar {
        match self.gains.frame {
            SetpointFrame::Contact => Vector3::from(sample.force_integral_ns),
            SetpointFrame::World => Vector3::from(sample.force_integral_world_ns),
        }
    }

    /// One sample of eq. (20): returns `F_s,i = R(θ) (k_f z_k + f_sd)` (world frame), then
    /// updates `z_{k+1} = z_k − T (R(θ)ᵀ f_k − f_sd)` (and `k_f` if adaptation is on).
    #[inline]
    pub fn step(&mut self, sample: &RobotSample) -> Planar {
        let (theta, force) = (sample.position[0], sample.force());
        let fsd = self.gains.setpoint_n;
        let out = self.setpoint_frame_to_world(theta, &(self.state.z * self.state.kf_per_s + fsd));
        let measured = self.world_to_setpoint_frame(theta, &force);
        let err = measured - fsd;
        self.state.z -= err * self.period_s;
        self.state.integral_next_ns = self.integral_of(sample) + measured * self.period_s;
        if let Some(GainAdaptation { alpha_per_s, beta }) = self.gains.adaptation {
            let kf = self.state.kf_per_s;
            self.state.kf_per_s =
                kf + self.period_s * (-alpha_per_s * (kf - self.gains.kf_per_s) + beta * err.norm_squared());
        }
        out
    }

    /// [`ControlLaw::skip_to`] for eq. (20): over samples `k0+1 … k−1` that the law never saw,
    /// `z_k = z_{k0+1} − (I_k − I_{k0+1}) + (k − k0 − 1) T f_sd`, exact for any outage since
    /// the sensor's channel `I` integrated the same readings (to rounding). The adapted gain,
    /// which depends on each error's square, is kept as it was (docs/DESIGN.md).
    pub fn skip_to(&mut self, missed: u64, sample: &RobotSample) {
        let now = self.integral_of(sample);
        self.state.z -= now - self.state.integral_next_ns - self.gains.setpoint_n * (missed as f64 * self.period_s);
        self.state.integral_next_ns = now;
    }
}

/// The paper's decentralized law for one robot: PD motion control (14) on its own desired
/// position plus (optionally) integral force control (20) on its own force sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecentralizedLaw {
    /// Where this robot should be.
    pub trajectory: RobotTrajectory,
    /// `K_p,i`, `K_d,i`.
    pub motion: MotionGains,
    /// The force law; `None` runs motion control only (squeeze identification).
    pub force: Option<IntegralForceLaw>,
}

/// The rejoin state is the force law's ([`ForceState::save`], 7 numbers; zeros without force
/// control): the motion law (14) is stateless.
impl ControlLaw for DecentralizedLaw {
    const REJOIN_WORDS: usize = ForceState::WORDS;

    #[inline]
    fn update(&mut self, sample: &RobotSample, t_local_s: f64) -> RobotCommand {
        let x = sample.position();
        let mut u = self.motion.force(&x, &self.trajectory.desired(t_local_s), &sample.velocity());
        if let Some(force) = self.force.as_mut() {
            u += force.step(sample);
        }
        RobotCommand::new(sample.tick, u)
    }

    fn save(&self, out: &mut [f64]) {
        if let Some(f) = &self.force {
            f.state().save(out);
        }
    }

    fn restore(&mut self, words: &[f64]) {
        if let Some(f) = self.force.as_mut() {
            f.set_state(ForceState::restored(words));
        }
    }

    /// Only the force law (20) advances; the motion part is not computed.
    #[inline]
    fn catch_up(&mut self, sample: &RobotSample, _t_local_s: f64) {
        if let Some(f) = self.force.as_mut() {
            f.step(sample);
        }
    }

    fn skip_to(&mut self, missed: u64, sample: &RobotSample) {
        if let Some(f) = self.force.as_mut() {
            f.skip_to(missed, sample);
        }
    }

    /// The force law's integrator is set so that the whole command, motion part (14)
    /// included, equals the force the robot measures now ([`IntegralForceLaw::start_from`]):
    /// a robot coming back far from its trajectory (its partners moved the load while it was
    /// lost) does not step by `K_p` times that distance; the blend back of the integrator
    /// brings the motion part in smoothly (docs/DESIGN.md, "Safe mode keeps the grasp").
    fn start_from(&mut self, sample: &RobotSample, t_local_s: f64) {
        if let Some(f) = self.force.as_mut() {
            let desired = self.trajectory.desired(t_local_s);
            let motion = self.motion.force(&sample.position(), &desired, &sample.velocity());
            f.start_from(sample.position[0], &(sample.force() - motion));
        }
    }

    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        Some(self.trajectory.desired(t_local_s))
    }

    fn setpoint_world(&self, theta: f64) -> Planar {
        self.force.map_or_else(Vector3::zeros, |f| f.setpoint_world(theta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Trajectory;
    use nalgebra::Vector2;

    fn law(frame: SetpointFrame) -> DecentralizedLaw {
        DecentralizedLaw {
            trajectory: RobotTrajectory {
                load: Trajectory::Hold { pose: Vector3::zeros() },
                attach_m: Vector2::new(-0.1, 0.0),
                offset: Vector3::zeros(),
            },
            motion: MotionGains { kp: Vector3::new(0.0, 200.0, 200.0), kd: Vector3::new(0.0, 40.0, 40.0) },
            force: Some(IntegralForceLaw::new(
                ForceGains { kf_per_s: 5.0, setpoint_n: Vector3::new(0.0, -10.0, 0.0), frame, adaptation: None },
                1e-3,
            )),
        }
    }

    fn sample(position: [f64; 3], velocity: [f64; 3], force_n: [f64; 3]) -> RobotSample {
        RobotSample { tick: 7, position, velocity, force_n, ..Default::default() }
    }

    /// The output function on fixed inputs, no simulator (Drake-style): eq. (14) + (20).
    #[test]
    fn first_output_is_pd_plus_setpoint_feedforward() {
        let mut l = law(SetpointFrame::Contact);
        // The robot sits at (0.1, 0) = φ(0) for r = (−0.1, 0); move it 1 cm in x, 2 cm/s in y.
        let c = l.update(&sample([0.0, 0.11, 0.0], [0.0, 0.0, 0.02], [0.0, 0.0, 0.0]), 0.0);
        assert_eq!(c.answers_tick, 7);
        let expect = [0.0, -200.0 * 0.01 - 10.0, -40.0 * 0.02];
        for k in 0..3 {
            assert!((c.force_n[k] - expect[k]).abs() < 1e-12, "{:?} vs {expect:?}", c.force_n);
        }
        // The integrator moved by −T (f − f_sd) = −1e-3 · (0 − (−10)) in x.
        let z = l.force.unwrap().state().z;
        assert!((z - Vector3::new(0.0, -0.01, 0.0)).norm() < 1e-15);
        let c2 = l.update(&sample([0.0, 0.1, 0.0], [0.0; 3], [0.0; 3]), 0.0);
        assert!((c2.force_n[1] - (5.0 * -0.01 - 10.0)).abs() < 1e-12);
    }

    #[test]
    fn contact_frame_setpoint_turns_with_the_wrist() {
        let theta = std::f64::consts::FRAC_PI_2;
        let mut l = law(SetpointFrame::Contact);
        let x = l.trajectory.desired(0.0);
        let c = l.update(&sample([theta, x[1], x[2]], [0.0; 3], [0.0; 3]), 0.0);
        // (−10, 0) in the wrist frame is (0, −10) in the world at θ = π/2.
        assert!((c.force_n[1]).abs() < 1e-12 && (c.force_n[2] + 10.0).abs() < 1e-12, "{:?}", c.force_n);
        let mut w = law(SetpointFrame::World);
        let c = w.update(&sample([theta, x[1], x[2]], [0.0; 3], [0.0; 3]), 0.0);
        assert!((c.force_n[1] + 10.0).abs() < 1e-12 && c.force_n[2].abs() < 1e-12);
        // A measured force equal to the turned set point leaves the integrator at rest.
        let mut l = law(SetpointFrame::Contact);
        l.update(&sample([theta, x[1], x[2]], [0.0; 3], [0.0, 0.0, -10.0]), 0.0);
        assert!(l.force.unwrap().state().z.norm() < 1e-15);
    }

    #[test]
    fn bumpless_start_outputs_the_measured_force() {
        let mut l = law(SetpointFrame::Contact);
        let x = l.trajectory.desired(0.0);
        let measured = [0.0, -7.5, 2.5];
        // 20 mm from its trajectory and moving: the motion part is far from zero.
        let s = RobotSample {
            tick: 500,
            position: [0.3, x[1] + 0.02, x[2] - 0.01],
            velocity: [0.0, 0.05, 0.0],
            force_n: measured,
            ..Default::default()
        };
        assert!(l.motion.force(&s.position(), &x, &s.velocity()).norm() > 1.0);
        l.start_from(&s, 0.0);
        // The first command, motion part included, is exactly the measured force.
        let c = l.update(&s, 0.0);
        assert!((c.force() - Vector3::from(measured)).norm() < 1e-12, "{:?}", c.force_n);
    }

    /// Skipping samples through the sensor's integral gives the state that catching up on
    /// each of them gives (the plant's channel integrates the very readings the samples carry).
    #[test]
    fn skipping_over_the_integral_equals_catching_up() {
        use cotransport_kinematics::to_contact;
        for frame in [SetpointFrame::Contact, SetpointFrame::World] {
            let (mut stepped, mut skipped) = (law(frame), law(frame));
            let mut integral = (Vector3::zeros(), Vector3::zeros());
            let mut samples = Vec::new();
            for k in 0..2000u64 {
                let theta = 0.3 * (k as f64 * 1e-3).sin();
                let f = [0.0, -10.0 + (k as f64 * 0.01).cos(), 2.0 * (k as f64 * 0.003).sin()];
                let s = RobotSample {
                    tick: k,
                    position: [theta, 0.1, 0.0],
                    force_n: f,
                    force_integral_ns: integral.0.into(),
                    force_integral_world_ns: integral.1.into(),
                    ..Default::default()
                };
                integral.0 += to_contact(theta, &Vector3::from(f)) * 1e-3;
                integral.1 += Vector3::from(f) * 1e-3;
                samples.push(s);
            }
            // Both answer samples 0..10; then one catches up on 10..1990, the other skips them.
            for s in &samples[..10] {
                stepped.update(s, 0.0);
                skipped.update(s, 0.0);
            }
            for s in &samples[10..1990] {
                stepped.catch_up(s, 0.0);
            }
            skipped.skip_to(1980, &samples[1990]);
            let (a, b) = (stepped.force.unwrap().state(), skipped.force.unwrap().state());
            assert!((a.z - b.z).norm() < 1e-10 * a.z.norm().max(1.0), "{frame:?}: {} vs {}", a.z, b.z);
            let (ca, cb) = (stepped.update(&samples[1990], 0.0), skipped.update(&samples[1990], 0.0));
            assert!((ca.force() - cb.force()).norm() < 1e-9, "{frame:?}");
        }
    }

    /// The rejoin state is `(z, k_f, I_{k+1})`, padded with zeros (docs/DESIGN.md, "Exact
    /// recovery"); a law resumed from it answers as the one that wrote it.
    #[test]
    fn a_law_resumed_from_its_rejoin_state_answers_as_the_original() {
        use crate::law::{rejoin, rejoin_state};
        let mut l = law(SetpointFrame::Contact);
        let mut f = l.force.unwrap();
        f.gains.adaptation = Some(GainAdaptation { alpha_per_s: 2.0, beta: 0.1 });
        l.force = Some(f);
        let s = |k: u64| RobotSample {
            tick: k,
            position: [0.01 * k as f64, 0.1, 0.0],
            force_n: [0.0, -9.0, 1.0 + 0.1 * k as f64],
            force_integral_ns: [0.0, -0.009 * k as f64, 0.002 * k as f64],
            ..Default::default()
        };
        for k in 0..50 {
            l.update(&s(k), 0.0);
        }
        let st = l.force.unwrap().state();
        let words = rejoin_state(&l);
        assert_eq!(
            words,
            [
                st.z[0],
                st.z[1],
                st.z[2],
                st.kf_per_s,
                st.integral_next_ns[0],
                st.integral_next_ns[1],
                st.integral_next_ns[2],
                0.0
            ]
        );
        let mut resumed = law(SetpointFrame::Contact);
        resumed.force = Some(f);
        rejoin(&mut resumed, &words);
        assert_eq!(resumed, l);
        for k in 50..60 {
            assert_eq!(resumed.update(&s(k), 0.0), l.update(&s(k), 0.0));
        }
        // Without force control there is nothing to carry.
        let mut motion_only = l;
        motion_only.force = None;
        assert_eq!(rejoin_state(&motion_only), [0.0; cotransport_core::LAW_STATE_LEN]);
    }

    #[test]
    fn adaptation_raises_the_gain_with_the_error_and_relaxes_it() {
        let mut l = law(SetpointFrame::Contact);
        let mut f = l.force.unwrap();
        f.gains.adaptation = Some(GainAdaptation { alpha_per_s: 2.0, beta: 0.1 });
        l.force = Some(f);
        let x = l.trajectory.desired(0.0);
        for _ in 0..100 {
            l.update(&sample(x.into(), [0.0; 3], [0.0; 3]), 0.0); // 10 N error
        }
        let kf = l.force.unwrap().state().kf_per_s;
        assert!(kf > 5.5, "{kf}");
        for _ in 0..20_000 {
            l.update(&sample(x.into(), [0.0; 3], [0.0, -10.0, 0.0]), 0.0); // no error
        }
        assert!((l.force.unwrap().state().kf_per_s - 5.0).abs() < 1e-6);
    }
}
