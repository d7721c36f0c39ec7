//! The plant's watchdog and command validation: what the robots' drives do when their
//! controller goes quiet or talks nonsense. A command that is NaN, infinite or beyond the
//! actuator limit is never integrated: it is rejected, counted, and treated as missing. A robot
//! whose command is missing for more than `watchdog_ticks` ticks goes to its safe mode and is
//! flagged in its samples and the telemetry; it recovers on the first valid, on-time command.
//!
//! Safe modes: `hold` (the drive holds the position it had when the controller was lost, a
//! stiff PD: the brake of a real arm), `damping` (`−D ẋ_i`) or `zero` (no force). `hold` is the
//! default because it is the only one that keeps the load bounded: the other robots' integral
//! force laws keep pushing towards their squeeze set points, which a limp robot no longer
//! balances, so with `zero` or `damping` their integrators wind up and the load drifts for as
//! long as the robot is lost (measured in the README's robustness table).

use cotransport_kinematics::Planar;
use cotransport_runtime::RobotCommand;
use nalgebra::Vector3;

/// What a robot's drive does without valid commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SafeMode {
    /// Hold the position at the loss (stiff PD).
    #[default]
    Hold,
    /// Damping only, `−D ẋ_i`.
    Damping,
    /// No force.
    Zero,
}

/// The watchdog's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Ticks without a valid, on-time command before the safe mode (the held command bridges
    /// them, DESIGN §3).
    pub watchdog_ticks: u32,
    /// What the drive does then.
    pub mode: SafeMode,
    /// Actuator limit on the force `‖(fx, fy)‖` [N].
    pub max_force_n: f64,
    /// Actuator limit on the torque `|τ|` [N m].
    pub max_torque_nm: f64,
    /// `hold`: stiffness [N/m, and N m/rad scaled by the grasp radius²].
    pub hold_kp: f64,
    /// `hold`: damping [N s/m].
    pub hold_kd: f64,
    /// `damping`: `D` [N s/m].
    pub damping_nspm: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            watchdog_ticks: 20,
            mode: SafeMode::Hold,
            max_force_n: 500.0,
            max_torque_nm: 50.0,
            hold_kp: 2000.0,
            hold_kd: 100.0,
            damping_nspm: 40.0,
        }
    }
}

/// What happened to one robot's command at one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gate {
    /// A valid, on-time command was applied.
    Applied,
    /// No on-time command: the last applied one is held (still within the watchdog).
    Held,
    /// The command was rejected (non-finite or over the limit) and treated as missing.
    Rejected,
    /// The robot is in safe mode.
    Safe,
}

/// Per-robot watchdog state.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
struct Watch {
    missing: u32,
    safe: bool,
    hold: Planar,
}

/// The watchdog of every robot. Preallocated; [`SafetyGate::gate`] never allocates.
#[derive(Clone, Debug)]
pub struct SafetyGate {
    config: SafetyConfig,
    watch: Vec<Watch>,
    /// Rejected commands per robot.
    rejected: Vec<u32>,
    /// Times each robot entered safe mode.
    entries: Vec<u32>,
    mask: Planar,
    radius2: Vec<f64>,
}

impl SafetyGate {
    /// A gate for robots whose attachment radii are `radius_m` (for the rotational hold gains).
    pub fn new(config: SafetyConfig, mask: Planar, radius_m: &[f64]) -> Self {
        let n = radius_m.len();
        Self {
            config,
            watch: vec![Watch::default(); n],
            rejected: vec![0; n],
            entries: vec![0; n],
            mask,
            radius2: radius_m.iter().map(|r| r * r).collect(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Whether the command is one the drive may apply.
    #[inline]
    pub fn valid(&self, c: &RobotCommand) -> bool {
        let f = c.force_n;
        f.iter().all(|v| v.is_finite())
            && f[1].hypot(f[2]) <= self.config.max_force_n
            && (f[0] * self.mask[0]).abs() <= self.config.max_torque_nm
    }

    /// Decides robot `i`'s applied force for this tick. `fresh` is its command if it answers
    /// the previous sample (else `None`); `x`, `v` its current pose and velocity; `applied` holds
    /// the last applied force on entry and this tick's on exit.
    #[inline]
    pub fn gate(
        &mut self,
        i: usize,
        fresh: Option<&RobotCommand>,
        x: &Planar,
        v: &Planar,
        applied: &mut Planar,
    ) -> Gate {
        let valid = fresh.filter(|c| self.valid(c));
        let rejected = fresh.is_some() && valid.is_none();
        if rejected {
            self.rejected[i] += 1;
        }
        let w = &mut self.watch[i];
        if let Some(c) = valid {
            w.missing = 0;
            w.safe = false;
            *applied = Vector3::from(c.force_n);
            return Gate::Applied;
        }
        w.missing = w.missing.saturating_add(1);
        if !w.safe && w.missing > self.config.watchdog_ticks {
            w.safe = true;
            w.hold = *x;
            self.entries[i] += 1;
        }
        if !w.safe {
            return if rejected { Gate::Rejected } else { Gate::Held };
        }
        let c = &self.config;
        *applied = match c.mode {
            SafeMode::Zero => Vector3::zeros(),
            SafeMode::Damping => -c.damping_nspm * v,
            SafeMode::Hold => {
                let r2 = self.radius2[i];
                let kp = Vector3::new(c.hold_kp * r2, c.hold_kp, c.hold_kp);
                let kd = Vector3::new(c.hold_kd * r2, c.hold_kd, c.hold_kd);
                -kp.component_mul(&(x - w.hold)) - kd.component_mul(v)
            }
        }
        .component_mul(&self.mask);
        Gate::Safe
    }

    /// Robot `i` is in safe mode.
    #[inline]
    pub fn is_safe(&self, i: usize) -> bool {
        self.watch[i].safe
    }

    /// Rejected commands of robot `i`.
    pub fn rejected(&self, i: usize) -> u32 {
        self.rejected[i]
    }

    /// How often robot `i` entered safe mode.
    pub fn entries(&self, i: usize) -> u32 {
        self.entries[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(f: [f64; 3]) -> RobotCommand {
        RobotCommand { force_n: f, ..Default::default() }
    }

    #[test]
    fn invalid_commands_are_rejected_and_count_as_missing() {
        let mut g = SafetyGate::new(
            SafetyConfig { watchdog_ticks: 2, ..Default::default() },
            Vector3::new(0.0, 1.0, 1.0),
            &[0.1],
        );
        let (x, v) = (Vector3::new(0.0, 0.1, 0.2), Vector3::zeros());
        let mut a = Vector3::zeros();
        assert_eq!(g.gate(0, Some(&cmd([0.0, 3.0, 4.0])), &x, &v, &mut a), Gate::Applied);
        assert_eq!(a, Vector3::new(0.0, 3.0, 4.0));
        for bad in [[0.0, f64::NAN, 0.0], [0.0, f64::INFINITY, 0.0], [0.0, 400.0, 400.0]] {
            let before = a;
            assert_eq!(g.gate(0, Some(&cmd(bad)), &x, &v, &mut a), Gate::Rejected, "{bad:?}");
            assert_eq!(a, before, "a rejected command is never applied");
            g.gate(0, Some(&cmd([0.0, 1.0, 1.0])), &x, &v, &mut a);
        }
        assert_eq!(g.rejected(0), 3);
        // A torque through a point contact is not applied, so it is not limited either.
        assert_eq!(g.gate(0, Some(&cmd([1e6, 1.0, 1.0])), &x, &v, &mut a), Gate::Applied);
    }

    #[test]
    fn the_watchdog_enters_safe_mode_and_recovers() {
        for mode in [SafeMode::Hold, SafeMode::Damping, SafeMode::Zero] {
            let mut g = SafetyGate::new(
                SafetyConfig { watchdog_ticks: 3, mode, ..Default::default() },
                Vector3::new(0.0, 1.0, 1.0),
                &[0.1],
            );
            let mut a = Vector3::new(0.0, 5.0, 0.0);
            let x0 = Vector3::new(0.0, 0.1, 0.0);
            for k in 0..3 {
                assert_eq!(g.gate(0, None, &x0, &Vector3::zeros(), &mut a), Gate::Held, "tick {k}");
                assert_eq!(a, Vector3::new(0.0, 5.0, 0.0), "the last command is held");
            }
            assert_eq!(g.gate(0, None, &x0, &Vector3::zeros(), &mut a), Gate::Safe);
            assert!(g.is_safe(0));
            let (x, v) = (Vector3::new(0.0, 0.11, 0.0), Vector3::new(0.0, 0.5, 0.0));
            g.gate(0, None, &x, &v, &mut a);
            let expect = match mode {
                SafeMode::Hold => Vector3::new(0.0, -2000.0 * 0.01 - 100.0 * 0.5, 0.0),
                SafeMode::Damping => Vector3::new(0.0, -40.0 * 0.5, 0.0),
                SafeMode::Zero => Vector3::zeros(),
            };
            assert!((a - expect).norm() < 1e-12, "{mode:?}: {a}");
            assert_eq!(g.gate(0, Some(&cmd([0.0, 1.0, 2.0])), &x, &v, &mut a), Gate::Applied);
            assert!(!g.is_safe(0));
            assert_eq!(g.entries(0), 1);
        }
    }
}
