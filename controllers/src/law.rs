//! The law API: what a decentralized control law is to the runtime (paper §III; docs/DESIGN.md,
//! "The model" and "Exact recovery"). A law is one robot's controller as a pure function of that
//! robot's own sample and its own local time, plus the law's own state; the runtime
//! ([`crate::task::ControllerTask`], run by the simulator and by [`crate::process::run`]) owns
//! everything else: waiting, the queue, the local clock, the stamps, the send, the rejoin after
//! a restart and the hand-over after the plant's safe mode.
//!
//! The paper's law ([`crate::DecentralizedLaw`]) and the decentralized baselines
//! ([`crate::LeaderFollowerLaw`], [`crate::RobotLaw`]) implement [`ControlLaw`] through this
//! trait only, as an out-of-tree law would. A law of a user's own runs as a robot's real-time
//! controller process through one call, `cotransport_run::program::main` (a crate above this
//! one; `examples/own-controller` and docs/RUNTIME.md, "Your own controller").

use cotransport_core::{RobotCommand, RobotSample, LAW_STATE_LEN};
use cotransport_kinematics::Planar;

/// A decentralized control law run by one robot: a pure function of the robot's own sample and
/// its local time (plus the law's own state), with no I/O and no allocation (docs/DESIGN.md,
/// "The model": each robot's law uses its own signals only).
///
/// Only [`ControlLaw::update`] is required, and it is the only hot method: the runtime calls it
/// once per answered sample. Everything else is provided with a default that is right for a
/// stateless law:
///
/// - **Rejoin state** ([`ControlLaw::REJOIN_WORDS`], [`ControlLaw::save`],
///   [`ControlLaw::restore`]): after every answer the runtime saves the law's state into the
///   command's [`RobotCommand::law_state`]; the plant echoes the last applied command's words
///   in every later sample ([`RobotSample::law_state`]), and a controller restarted after a
///   crash restores them from the newest sample and resumes where the dead one stopped
///   (docs/DESIGN.md, "Exact recovery"). The layout is the law's own; the plant never reads it.
/// - **Recovery** ([`ControlLaw::catch_up`], [`ControlLaw::skip_to`],
///   [`ControlLaw::start_from`]): samples the controller took but did not answer, samples that
///   never reached it, and the bumpless start of a controller joining a running system or
///   coming back to find its robot in the plant's safe mode. There the runtime blends the
///   rejoin words from their bumpless value back into their caught-up value (time constant
///   [`crate::task::RESUME_BLEND_S`]), so a law with state gets that hand-over for free.
/// - **Recording** ([`ControlLaw::desired`], [`ControlLaw::setpoint_world`]): what the law aims
///   at, for the recorder and the summary.
///
/// A law that a [`crate::ControllerTask`] runs must also be `Clone` (a warm-up answer runs on a
/// clone, so the law's state stays untouched before the run).
///
/// # Example
///
/// A PD law to a fixed point, stateless: it implements the hot method and says where it aims.
///
/// ```
/// use cotransport_controllers::{ControlLaw, Planar, RobotCommand, RobotSample};
///
/// /// `u = K_p (x* − x) − K_d ẋ`, per axis.
/// #[derive(Clone)]
/// struct Pd {
///     target: Planar,
///     kp: Planar,
///     kd: Planar,
/// }
///
/// impl ControlLaw for Pd {
///     fn update(&mut self, sample: &RobotSample, _t_local_s: f64) -> RobotCommand {
///         let u = self.kp.component_mul(&(self.target - sample.position()))
///             - self.kd.component_mul(&sample.velocity());
///         RobotCommand::new(sample.tick, u)
///     }
///
///     fn desired(&self, _t_local_s: f64) -> Option<Planar> {
///         Some(self.target)
///     }
/// }
///
/// let mut law = Pd {
///     target: Planar::new(0.0, 0.3, 0.1),
///     kp: Planar::new(0.0, 200.0, 200.0),
///     kd: Planar::new(0.0, 40.0, 40.0),
/// };
/// // Robot at (0.29, 0.1), moving at 0.05 m/s in x: 200 · 0.01 − 40 · 0.05 = 0 N in x.
/// let sample = RobotSample {
///     tick: 42,
///     position: [0.0, 0.29, 0.1],
///     velocity: [0.0, 0.05, 0.0],
///     ..Default::default()
/// };
/// let command = law.update(&sample, 0.042);
/// assert_eq!(command.answers_tick, 42);
/// assert!(command.force_n[1].abs() < 1e-12 && command.force_n[2].abs() < 1e-12);
/// // Stateless: nothing to save for a restart.
/// assert_eq!(Pd::REJOIN_WORDS, 0);
/// assert_eq!(cotransport_controllers::law::rejoin_state(&law), [0.0; cotransport_controllers::LAW_STATE_LEN]);
/// ```
pub trait ControlLaw {
    /// How many numbers of the rejoin state this law uses (what [`ControlLaw::save`] writes and
    /// [`ControlLaw::restore`] reads): 0 for a stateless law, at most [`LAW_STATE_LEN`]. The
    /// bound is checked at compile time wherever the runtime uses the law ([`rejoin_state`],
    /// [`rejoin`]).
    const REJOIN_WORDS: usize = 0;

    /// The command answering `sample` (its `answers_tick` is `sample.tick`), with anything
    /// time-dependent evaluated at the robot's local time `t_local_s` [s]. The hot method:
    /// called once per answered sample; it must not allocate, lock, log or block.
    fn update(&mut self, sample: &RobotSample, t_local_s: f64) -> RobotCommand;

    /// Writes the law's state into `out` (length [`ControlLaw::REJOIN_WORDS`], arrives zeroed),
    /// in the law's own layout: whatever [`ControlLaw::restore`] needs to resume. Called after
    /// every answer. Default: nothing (a stateless law).
    fn save(&self, out: &mut [f64]) {
        let _ = out;
    }

    /// Replaces the law's state by `words` (length [`ControlLaw::REJOIN_WORDS`]), written by
    /// [`ControlLaw::save`] in an earlier controller's last applied command: a restarted
    /// controller resumes from it. Default: nothing.
    fn restore(&mut self, words: &[f64]) {
        let _ = words;
    }

    /// Integrates a sample the controller took but did not answer (it was stalled or late and
    /// found newer samples queued), at the local time of the sample's own `t_k`: the state
    /// advances exactly as if it had answered, so nothing is forgotten; no command is made.
    /// Default: [`ControlLaw::update`] with the command dropped (right for any law; override it
    /// to skip work that only makes the command).
    #[inline]
    fn catch_up(&mut self, sample: &RobotSample, t_local_s: f64) {
        let _ = self.update(sample, t_local_s);
    }

    /// Advances the state over `missed` samples that never reached the controller (it was
    /// paused, or dead, for longer than its queue holds), up to — not including — `sample`,
    /// from what `sample` carries of them: the robot's own integrating force channel
    /// ([`RobotSample::force_integral_ns`]). A law whose state integrates the force advances it
    /// exactly for an outage of any length (docs/DESIGN.md, "Exact recovery"). Default:
    /// nothing (a stateless law; a stateful one that does not override it forgets the gap).
    fn skip_to(&mut self, missed: u64, sample: &RobotSample) {
        let _ = (missed, sample);
    }

    /// Prepares a bumpless start from `sample` at local time `t_local_s` (the time the next
    /// [`ControlLaw::update`] gets): the next command should not step from what the drive
    /// applies now, which for a robot in the plant's safe mode is about the force it measures
    /// (docs/DESIGN.md, "Safe mode keeps the grasp"). Called when a controller joins a running
    /// system with nothing to resume from, and when a controller coming back finds its robot
    /// in the plant's safe mode (the runtime then blends the rejoin words back to their
    /// caught-up value, so whatever the start absorbed comes back in with time constant
    /// [`crate::task::RESUME_BLEND_S`]). Default: nothing.
    fn start_from(&mut self, sample: &RobotSample, t_local_s: f64) {
        let _ = (sample, t_local_s);
    }

    /// Where the robot should be at local time `t_local_s`, `(θ, x, y)` (for recording; not
    /// called in the loop). Default: `None`, the law follows no trajectory.
    fn desired(&self, t_local_s: f64) -> Option<Planar> {
        let _ = t_local_s;
        None
    }

    /// The squeeze force this robot regulates to, `(τ, fx, fy)` in the world at wrist angle
    /// `theta` (for recording). Default: zero, the law runs no force control.
    fn setpoint_world(&self, theta: f64) -> Planar {
        let _ = theta;
        Planar::zeros()
    }
}

/// `L::REJOIN_WORDS`, refused at compile time when it exceeds the message's [`LAW_STATE_LEN`]
/// (the error names this function where the runtime is instantiated for `L`).
///
/// A law that fits compiles:
///
/// ```
/// use cotransport_controllers::{law::rejoin_words, ControlLaw, RobotCommand, RobotSample, LAW_STATE_LEN};
///
/// struct Fits;
/// impl ControlLaw for Fits {
///     const REJOIN_WORDS: usize = LAW_STATE_LEN;
///     fn update(&mut self, s: &RobotSample, _: f64) -> RobotCommand {
///         RobotCommand::new(s.tick, Default::default())
///     }
/// }
/// assert_eq!(rejoin_words::<Fits>(), LAW_STATE_LEN);
/// ```
///
/// One word more does not:
///
/// ```compile_fail,E0080
/// use cotransport_controllers::{law::rejoin_words, ControlLaw, RobotCommand, RobotSample, LAW_STATE_LEN};
///
/// struct TooBig;
/// impl ControlLaw for TooBig {
///     const REJOIN_WORDS: usize = LAW_STATE_LEN + 1;
///     fn update(&mut self, s: &RobotSample, _: f64) -> RobotCommand {
///         RobotCommand::new(s.tick, Default::default())
///     }
/// }
/// assert_eq!(rejoin_words::<TooBig>(), LAW_STATE_LEN + 1);
/// ```
#[inline(always)]
pub const fn rejoin_words<L: ControlLaw>() -> usize {
    const {
        assert!(L::REJOIN_WORDS <= LAW_STATE_LEN, "ControlLaw::REJOIN_WORDS exceeds LAW_STATE_LEN");
    }
    L::REJOIN_WORDS
}

/// The rejoin state a command carries for `law`: [`ControlLaw::save`] into its first
/// [`ControlLaw::REJOIN_WORDS`] numbers, the rest zero.
#[inline]
pub fn rejoin_state<L: ControlLaw>(law: &L) -> [f64; LAW_STATE_LEN] {
    let mut words = [0.0; LAW_STATE_LEN];
    law.save(&mut words[..rejoin_words::<L>()]);
    words
}

/// Resumes `law` from a rejoin state (as a sample echoes it): [`ControlLaw::restore`] from its
/// first [`ControlLaw::REJOIN_WORDS`] numbers.
#[inline]
pub fn rejoin<L: ControlLaw>(law: &mut L, state: &[f64; LAW_STATE_LEN]) {
    law.restore(&state[..rejoin_words::<L>()]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A proportional-integral law on `x` with a three-number state: the rejoin helpers round
    /// it through the message's array.
    #[derive(Clone, Copy, Default)]
    struct Pi {
        integral: f64,
        count: f64,
        last_t: f64,
    }

    impl ControlLaw for Pi {
        const REJOIN_WORDS: usize = 3;
        fn update(&mut self, s: &RobotSample, t_local_s: f64) -> RobotCommand {
            let e = -s.position[1];
            let u = 10.0 * e + self.integral;
            self.integral += 1e-3 * e;
            self.count += 1.0;
            self.last_t = t_local_s;
            RobotCommand::new(s.tick, Vector3::new(0.0, u, 0.0))
        }
        fn save(&self, out: &mut [f64]) {
            out.copy_from_slice(&[self.integral, self.count, self.last_t]);
        }
        fn restore(&mut self, w: &[f64]) {
            (self.integral, self.count, self.last_t) = (w[0], w[1], w[2]);
        }
    }

    #[test]
    fn the_rejoin_state_round_trips_and_pads_with_zeros() {
        let mut a = Pi::default();
        for k in 0..5u64 {
            a.update(&RobotSample { tick: k, position: [0.0, 0.1 * k as f64, 0.0], ..Default::default() }, k as f64);
        }
        let state = rejoin_state(&a);
        assert_eq!(&state[..3], &[a.integral, 5.0, 4.0]);
        assert!(state[3..].iter().all(|&w| w == 0.0));
        let mut b = Pi::default();
        rejoin(&mut b, &state);
        assert_eq!((b.integral, b.count, b.last_t), (a.integral, a.count, a.last_t));
    }

    /// The provided methods of a minimal law: catching up is an update without a command,
    /// nothing else touches the state, nothing is aimed at.
    #[test]
    fn a_minimal_law_gets_sensible_defaults() {
        let mut a = Pi::default();
        let s = RobotSample { tick: 1, position: [0.0, 0.5, 0.0], ..Default::default() };
        a.catch_up(&s, 0.25);
        assert_eq!((a.integral, a.count, a.last_t), (-0.5e-3, 1.0, 0.25));
        a.skip_to(100, &s);
        a.start_from(&s, 0.0);
        assert_eq!((a.integral, a.count), (-0.5e-3, 1.0));
        assert_eq!(a.desired(1.0), None);
        assert_eq!(a.setpoint_world(0.3), Planar::zeros());
    }
}
