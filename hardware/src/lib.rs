//! The hardware interface: what the plant's hard loop asks of the robots each tick
//! (docs/RUNTIME.md, "Your own hardware"; docs/DESIGN.md, "The tick").
//!
//! The runtime keeps everything but the robots: the tick grid, the wait for the controllers'
//! answers, the watchdog and its safe-mode gate (a robot in safe mode is still written: the
//! gate computes its force), the force sensor's integrating channel (the runtime integrates
//! every reading it is given), the telemetry, the recorder's data, the faults and the summary.
//! An implementation only reads and writes, tick by tick:
//!
//! 1. [`Hardware::read`] — every robot's [`Reading`] at `t_k`: its pose, velocity and contact
//!    force, stamped by the hardware's own clock;
//! 2. [`Hardware::write`] — every robot's force for `[t_k, t_{k+1})`, after the runtime has put
//!    the controllers' commands through its watchdog.
//!
//! Both run on the real-time core, under `SCHED_FIFO`, between a deadline and the samples'
//! publish: they must not block, allocate, lock, log or print (the loop's allocation counter
//! counts them with the rest). The built-in physics (`cotransport_plant::Plant`) is one
//! implementation; a drive bus, another simulator or a fake robot behind a socket are others.
//!
//! A simulation's time can pause when its process stalls; a drive's cannot
//! ([`TimeBase`]): the runtime then never slips its grid, and counts every overrun.

use cotransport_kinematics::Planar;
use thiserror::Error;

/// The load's state: its pose `x_c = (θ, x, y)` and velocity `ẋ_c` (a simulation's ground truth).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LoadState {
    /// `x_c` [rad, m, m].
    pub pose: Planar,
    /// `ẋ_c` [rad/s, m/s, m/s].
    pub velocity: Planar,
}

/// One robot's reading at `t_k` (the paper's `y_k,i = (x_i, ẋ_i, f_i)`, eq. (13)), in the
/// world frame: what its controller is sent, with the runtime's integrating channel.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Reading {
    /// The end effector's pose `x_i` [rad, m, m].
    pub position: [f64; 3],
    /// Its velocity `ẋ_i` [rad/s, m/s, m/s].
    pub velocity: [f64; 3],
    /// The measured contact force `f_i` [N m, N, N] (the force sensor's reading, noise and all).
    pub force_n: [f64; 3],
    /// When the hardware measured it, on its own clock [ns]; a simulation gives `k · T`.
    pub measured_ns: u64,
}

/// The range of every reading the hardware can give (its sensors' ratings, its workspace):
/// each component's magnitude `|v| < bound` (strictly: a saturated sensor reads its bound).
/// A reading outside it, or one that is not a number, is a fault of its tick: the run stops
/// with an emergency stop, the reading named (docs/RUNTIME.md, "Your own hardware").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadingLimits {
    /// Bounds of the pose `x_i` [rad, m, m].
    pub position: [f64; 3],
    /// Bounds of the velocity `ẋ_i` [rad/s, m/s, m/s].
    pub velocity: [f64; 3],
    /// Bounds of the contact force `f_i` [N m, N, N] (the force sensor's rated range).
    pub force_n: [f64; 3],
}

impl ReadingLimits {
    /// No bound but finiteness (a simulation's readings): an infinity or a NaN is still a fault.
    pub const FINITE: ReadingLimits =
        ReadingLimits { position: [f64::INFINITY; 3], velocity: [f64::INFINITY; 3], force_n: [f64::INFINITY; 3] };

    /// Whether every value of `r` is within its bound (false for a NaN or an infinity). One
    /// comparison per value, no branch: it runs on every reading of every tick.
    #[inline]
    pub fn admit(&self, r: &Reading) -> bool {
        let within = |v: &[f64; 3], b: &[f64; 3]| (v[0].abs() < b[0]) & (v[1].abs() < b[1]) & (v[2].abs() < b[2]);
        within(&r.position, &self.position) & within(&r.velocity, &self.velocity) & within(&r.force_n, &self.force_n)
    }

    /// A bound that cannot be one — NaN, zero or negative — as (quantity, component, bound):
    /// the runtime refuses such limits before the start (every reading would be a fault).
    pub fn invalid_bound(&self) -> Option<(&'static str, usize, f64)> {
        let parts = [("position", &self.position), ("velocity", &self.velocity), ("force", &self.force_n)];
        parts.into_iter().find_map(|(name, b)| {
            (0..3).find(|&j| b[j].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)).map(|j| (name, j, b[j]))
        })
    }

    /// The first value of `r` outside its bound, as (quantity, component, value, bound), or
    /// `None` if [`admit`](Self::admit) holds. Off the hot path: it names a fault.
    pub fn first_outside(&self, r: &Reading) -> Option<(&'static str, usize, f64, f64)> {
        let parts = [("position", &r.position, &self.position), ("velocity", &r.velocity, &self.velocity)];
        let parts = parts.into_iter().chain([("force", &r.force_n, &self.force_n)]);
        for (name, v, b) in parts {
            if let Some(j) = (0..3).find(|&j| v[j].abs().partial_cmp(&b[j]) != Some(std::cmp::Ordering::Less)) {
                return Some((name, j, v[j], b[j]));
            }
        }
        None
    }
}

impl Default for ReadingLimits {
    fn default() -> Self {
        Self::FINITE
    }
}

/// What only a simulation knows: the load's state at `t_k` and the true contact forces
/// `f_i(t_k⁻)` before any sensor. Without it the summary has no tracking error, path deviation
/// or final pose (docs/RUNTIME.md, "Your own hardware").
#[derive(Clone, Copy, Debug)]
pub struct GroundTruth<'a> {
    /// The load at `t_k`.
    pub load: &'a LoadState,
    /// Every robot's true contact force `f_i(t_k⁻)` [N m, N, N].
    pub true_forces_n: &'a [Planar],
}

/// Whether the hardware's time can pause (docs/DESIGN.md, "Stalls are the machine's").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeBase {
    /// A simulation: its time advances only when it is written, so a stalled plant delays its
    /// ticks (the grid slips) and the run stays exact.
    Simulated,
    /// Physical time: the robots keep moving whatever the plant does. The grid never slips; a
    /// tick that cannot start on time runs late and is counted as an overrun.
    Physical,
}

/// A read or a write that failed, tick by tick: counted and reported by the runtime, which
/// then stops the run with an emergency stop. Holds no allocation (it is made in the loop).
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
#[error("{what} ({}code {code})", robot.map_or(String::new(), |r| format!("robot {}, ", r + 1)))]
pub struct HardwareFault {
    /// The robot it concerns (0-based), if one.
    pub robot: Option<usize>,
    /// What failed, in a few words.
    pub what: &'static str,
    /// The implementation's own code (a bus error number, …).
    pub code: i32,
}

/// The robots behind the plant (module docs). An implementation is built in the plant process
/// before the loop starts, then driven by it: [`start`](Hardware::start) once, then each tick
/// [`read`](Hardware::read) and, unless the run is stopping, [`write`](Hardware::write), and at
/// the end [`stop`](Hardware::stop) (or [`emergency_stop`](Hardware::emergency_stop) after a
/// fault).
///
/// A drive's side of the contract: if the runtime stops calling `write` within a deadline the
/// implementation states (a few periods), the implementation goes safe by itself (its own
/// watchdog, in the drive or the driver): the runtime may be killed at any moment.
///
/// ```
/// use cotransport_hardware::{Hardware, HardwareFault, Reading, TimeBase};
/// use cotransport_kinematics::Planar;
///
/// /// One robot on a frictionless rail: x'' = F / m, contact-free.
/// struct Rail { x_m: f64, v_mps: f64, mass_kg: f64, period_s: f64 }
///
/// impl Hardware for Rail {
///     fn time_base(&self) -> TimeBase { TimeBase::Simulated }
///     fn robots(&self) -> usize { 1 }
///     fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
///         out[0] = Reading {
///             position: [0.0, self.x_m, 0.0],
///             velocity: [0.0, self.v_mps, 0.0],
///             force_n: [0.0; 3],
///             measured_ns: (k as f64 * self.period_s * 1e9) as u64,
///         };
///         Ok(())
///     }
///     fn write(&mut self, _k: u64, forces_n: &[Planar], _safe: &[bool]) -> Result<(), HardwareFault> {
///         self.v_mps += forces_n[0].y / self.mass_kg * self.period_s;
///         self.x_m += self.v_mps * self.period_s;
///         Ok(())
///     }
/// }
///
/// let mut rail = Rail { x_m: 0.0, v_mps: 0.0, mass_kg: 2.0, period_s: 1e-3 };
/// let mut r = [Reading::default()];
/// for k in 0..1000 {
///     rail.read(k, &mut r).unwrap();
///     rail.write(k, &[Planar::new(0.0, 2.0, 0.0)], &[false]).unwrap();
/// }
/// assert!((rail.v_mps - 1.0).abs() < 1e-9); // 1 m/s² for 1 s
/// ```
pub trait Hardware {
    /// Whether its time can pause ([`TimeBase`]).
    fn time_base(&self) -> TimeBase;

    /// How many robots it drives (the scenario's).
    fn robots(&self) -> usize;

    /// Reads every robot's state at `t_k` into `out` (one [`Reading`] per robot, in order).
    /// On the hot path: no blocking, no allocation.
    fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault>;

    /// Applies every robot's force `F_i` [N m, N, N] for `[t_k, t_{k+1})`; `safe[i]` says robot
    /// i is in safe mode (its force is the safe mode's, computed by the runtime: a drive may also
    /// engage its own). A simulation advances its time here. On the hot path.
    fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault>;

    /// The ground truth at the last [`read`](Hardware::read), if the hardware has any: a
    /// simulation does, robots do not.
    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        None
    }

    /// The range of its readings ([`ReadingLimits`]): the runtime checks every reading of every
    /// tick against it. The default admits any finite value (a simulation); a drive gives its
    /// sensors' rated ranges and its workspace.
    fn reading_limits(&self) -> ReadingLimits {
        ReadingLimits::FINITE
    }

    /// Reads every robot's state before the start without changing what the next
    /// [`read`](Hardware::read) returns (the sample the controllers see while the plant waits
    /// for them). The default reads tick 0, right for hardware whose reading has no side
    /// effect; a simulation whose sensor draws noise reads a copy.
    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.read(0, out)
    }

    /// Runs the code path of a [`write`](Hardware::write) without any effect, before tick 0
    /// (the warm-up: pages faulted in, caches filled). A simulation steps a copy; a drive,
    /// which cannot be copied, does nothing (the default).
    fn rehearse(&mut self, _forces_n: &[Planar]) {}

    /// Makes the robots ready to be written (a drive: enable, release brakes), before the
    /// warm-up. The default has nothing to do.
    fn start(&mut self) -> Result<(), HardwareFault> {
        Ok(())
    }

    /// Brings the robots to rest and disables them, after the last tick.
    fn stop(&mut self) {}

    /// Stops the robots at once (a fault: a failed read or write, a reading outside its
    /// [`ReadingLimits`]).
    /// Must not block; the default is [`stop`](Hardware::stop).
    fn emergency_stop(&mut self) {
        self.stop();
    }
}

/// A boxed implementation is one: a program that picks its hardware at run time (a model by
/// name, a bus by configuration) hands the runtime a `Box<dyn Hardware>`.
impl<H: Hardware + ?Sized> Hardware for Box<H> {
    fn time_base(&self) -> TimeBase {
        (**self).time_base()
    }

    fn robots(&self) -> usize {
        (**self).robots()
    }

    #[inline]
    fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        (**self).read(k, out)
    }

    #[inline]
    fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault> {
        (**self).write(k, forces_n, safe)
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        (**self).ground_truth()
    }

    fn reading_limits(&self) -> ReadingLimits {
        (**self).reading_limits()
    }

    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        (**self).read_before_start(out)
    }

    fn rehearse(&mut self, forces_n: &[Planar]) {
        (**self).rehearse(forces_n)
    }

    fn start(&mut self) -> Result<(), HardwareFault> {
        (**self).start()
    }

    fn stop(&mut self) {
        (**self).stop()
    }

    fn emergency_stop(&mut self) {
        (**self).emergency_stop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_admit_what_is_within_and_name_the_first_value_outside() {
        let limits =
            ReadingLimits { position: [f64::INFINITY, 1.0, 1.0], velocity: [2.0; 3], force_n: [5.0, 100.0, 100.0] };
        let mut r = Reading {
            position: [3.0, 0.5, -0.5],
            velocity: [0.0, 1.9, -1.9],
            force_n: [4.0, 99.0, -99.0],
            measured_ns: 0,
        };
        assert!(limits.admit(&r) && limits.first_outside(&r).is_none());
        r.force_n[2] = -100.0; // a saturated sensor reads its bound: outside
        assert!(!limits.admit(&r));
        assert_eq!(limits.first_outside(&r), Some(("force", 2, -100.0, 100.0)));
        r.force_n[2] = 0.0;
        r.velocity[0] = f64::NAN;
        assert!(
            !limits.admit(&r)
                && limits.first_outside(&r).is_some_and(|(q, j, v, _)| q == "velocity" && j == 0 && v.is_nan())
        );
        // Unbounded still refuses what is not finite.
        let mut r = Reading::default();
        assert!(ReadingLimits::FINITE.admit(&r));
        r.position[1] = f64::INFINITY;
        assert!(!ReadingLimits::FINITE.admit(&r));
        assert_eq!(ReadingLimits::FINITE.first_outside(&r), Some(("position", 1, f64::INFINITY, f64::INFINITY)));
        assert_eq!(ReadingLimits::FINITE.invalid_bound(), None);
        let bad = ReadingLimits { velocity: [1.0, f64::NAN, 0.0], ..ReadingLimits::FINITE };
        assert!(bad.invalid_bound().is_some_and(|(q, j, b)| q == "velocity" && j == 1 && b.is_nan()));
        let fault = HardwareFault { robot: Some(1), what: "the drive refused the set point", code: 5 };
        assert_eq!(fault.to_string(), "the drive refused the set point (robot 2, code 5)");
        assert_eq!(HardwareFault { robot: None, ..fault }.to_string(), "the drive refused the set point (code 5)");
    }
}
