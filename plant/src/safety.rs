//! The plant's watchdog and command validation: what the robots' drives do when their
//! controller goes quiet or talks nonsense. A command that is NaN, infinite or beyond the
//! actuator limit is never integrated: it is rejected, counted, and treated as missing. A robot
//! whose command is missing for more than `watchdog_ticks` ticks goes to its safe mode and is
//! flagged in its samples and the telemetry; it recovers on the first valid, on-time command.
//!
//! Safe modes (docs/DESIGN.md, "Safe mode keeps the grasp"): a robot whose controller is
//! silent is holding a load together with others. The default, `comply`, keeps pushing with the
//! force its own sensor read at the loss, turned with its wrist, and holds no position: the
//! squeeze goes on, the others' integral force laws see no change, and while they move the load
//! the held robot is carried along instead of fighting them; a robot faster than a bound is
//! pushing into free space (the grasp is gone) and holds where it is. `hold-squeeze` holds the
//! position it had at the loss as well (a stiff PD: the brake of a real arm), which at rest is
//! the same and mid-move crushes the grasp; `hold-command` adds the last applied command
//! instead of the measured force; `hold` is the stiff PD alone (the robot stops squeezing and
//! the others' squeeze pushes it: at rest its force turns to pull); `damping` (`−D ẋ_i`) and
//! `zero` (no force) let go, so the others' integrators wind up and the load drifts for as long
//! as the robot is lost. docs/RUNTIME.md's table measures each.

use cotransport_core::{RobotCommand, RobotSample};
use cotransport_kinematics::{to_contact, to_world, Planar};
use nalgebra::Vector3;

use crate::RobotBody;

/// What a robot's drive does without valid commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeMode {
    /// Hold the position at the loss (stiff PD) and keep the force measured then (turned with
    /// the wrist): the squeeze goes on.
    HoldSqueeze,
    /// Keep pushing with the force measured at the loss (turned with the wrist) and hold no
    /// position: the robot yields along the motion the others give the load, so the held robot
    /// does not fight them; the drive also carries a share of its own robot's inertia
    /// ([`SafetyConfig::comply_inertia_fraction`] of `m_i` times its own measured
    /// acceleration), so the others do not have to drag the lost robot's mass. Once its speed exceeds [`SafetyConfig::comply_max_speed_mps`] (it
    /// is pushing into free space: the grasp is gone) it falls back to `hold-squeeze` where it
    /// is, until its controller is back. The default: at rest it is `hold-squeeze`'s equal, and
    /// mid-move it does not crush the grasp (docs/DESIGN.md, "Safe mode keeps the grasp").
    #[default]
    Comply,
    /// Hold the position at the loss (stiff PD) plus the last applied command (turned with
    /// the wrist).
    HoldCommand,
    /// Hold the position at the loss (stiff PD) only.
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
    /// them, docs/DESIGN.md, "The tick").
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
    /// `comply`: the robot's linear speed beyond which it is taken to push into free space
    /// (the grasp gone) and holds where it is [m/s].
    pub comply_max_speed_mps: f64,
    /// `comply`: the share of its own robot's mass the drive accelerates by itself, in
    /// `[0, 1)`: it adds `β m_i a_i` to the kept force, `a_i` the robot's own acceleration over
    /// the last period (from its own velocities). 0 leaves the others to drag the lost robot's
    /// mass (two robots lost: the last one carries the load and 2 × 1.5 kg of arms through one
    /// point contact); it is a positive feedback on a one-period-old estimate, kept below 1 for
    /// margin against delay and compliance (docs/DESIGN.md, "Safe mode keeps the grasp").
    pub comply_inertia_fraction: f64,
}

impl SafeMode {
    /// The name in scenarios and on the CLI.
    pub fn name(self) -> &'static str {
        match self {
            SafeMode::HoldSqueeze => "hold-squeeze",
            SafeMode::Comply => "comply",
            SafeMode::HoldCommand => "hold-command",
            SafeMode::Hold => "hold",
            SafeMode::Damping => "damping",
            SafeMode::Zero => "zero",
        }
    }

    /// Every mode, the default first.
    pub const ALL: [SafeMode; 6] = [
        SafeMode::Comply,
        SafeMode::HoldSqueeze,
        SafeMode::HoldCommand,
        SafeMode::Hold,
        SafeMode::Damping,
        SafeMode::Zero,
    ];
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            watchdog_ticks: 20,
            mode: SafeMode::Comply,
            max_force_n: 500.0,
            max_torque_nm: 50.0,
            hold_kp: 2000.0,
            hold_kd: 100.0,
            damping_nspm: 40.0,
            comply_max_speed_mps: 0.5,
            comply_inertia_fraction: 0.8,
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
    /// The force kept while held (`hold-squeeze`, `hold-command`, `comply`), in the wrist
    /// frame at the loss.
    keep_contact: Planar,
    /// `comply`: it went too fast and holds at `hold` from then on.
    comply_fell_back: bool,
    /// The robot's velocity at the previous tick (for its acceleration).
    velocity_before: Planar,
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
    /// `β m_i / T` per robot: the `comply` inertia term's gain on a velocity change [kg/s].
    inertia_per_s: Vec<f64>,
}

impl SafetyGate {
    /// A gate for `robots` (their attachment radii give the rotational hold gains, their masses
    /// the `comply` inertia term), gated every `period_s`.
    pub fn new(config: SafetyConfig, mask: Planar, robots: &[RobotBody], period_s: f64) -> Self {
        let n = robots.len();
        Self {
            config,
            watch: vec![Watch::default(); n],
            rejected: vec![0; n],
            entries: vec![0; n],
            mask,
            radius2: robots.iter().map(|r| r.attach_m.norm_squared()).collect(),
            inertia_per_s: robots.iter().map(|r| config.comply_inertia_fraction * r.mass_kg / period_s).collect(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Whether the command is one robot `i`'s (0-based) drive may apply: it names that robot,
    /// and its force is finite and within the limits.
    #[inline]
    pub fn valid(&self, i: usize, c: &RobotCommand) -> bool {
        let f = c.force_n;
        c.robot as usize == i + 1
            && f.iter().all(|v| v.is_finite())
            && f[1].hypot(f[2]) <= self.config.max_force_n
            && (f[0] * self.mask[0]).abs() <= self.config.max_torque_nm
    }

    /// Decides robot `i`'s applied force for this tick. `fresh` is its command if it answers
    /// the previous sample (else `None`); `sample` its own sample of this tick (pose, velocity,
    /// measured force); `applied` holds the last applied force on entry and this tick's on exit.
    #[inline]
    pub fn gate(&mut self, i: usize, fresh: Option<&RobotCommand>, sample: &RobotSample, applied: &mut Planar) -> Gate {
        let (x, v) = (&sample.position(), &sample.velocity());
        let valid = fresh.filter(|c| self.valid(i, c));
        let rejected = fresh.is_some() && valid.is_none();
        if rejected {
            self.rejected[i] += 1;
        }
        let w = &mut self.watch[i];
        let velocity_change = v - w.velocity_before;
        w.velocity_before = *v;
        if let Some(c) = valid {
            w.missing = 0;
            w.safe = false;
            w.comply_fell_back = false;
            *applied = Vector3::from(c.force_n);
            return Gate::Applied;
        }
        w.missing = w.missing.saturating_add(1);
        if !w.safe && w.missing > self.config.watchdog_ticks {
            w.safe = true;
            w.hold = *x;
            w.keep_contact = match self.config.mode {
                SafeMode::HoldSqueeze | SafeMode::Comply => to_contact(x[0], &sample.force()),
                SafeMode::HoldCommand => to_contact(x[0], applied),
                _ => Vector3::zeros(),
            };
            self.entries[i] += 1;
        }
        if !w.safe {
            return if rejected { Gate::Rejected } else { Gate::Held };
        }
        let c = &self.config;
        if c.mode == SafeMode::Comply && !w.comply_fell_back && v[1].hypot(v[2]) > c.comply_max_speed_mps {
            // Pushing into free space: hold here.
            w.comply_fell_back = true;
            w.hold = *x;
        }
        *applied = match c.mode {
            SafeMode::Comply if !w.comply_fell_back => {
                // Linear only: the wrist's own inertia is not the grasp's burden.
                let inertia = self.inertia_per_s[i] * Vector3::new(0.0, velocity_change[1], velocity_change[2]);
                let mut f = to_world(x[0], &w.keep_contact) + inertia;
                // Within the actuator's limit (the inertia term can be large at a jolt).
                let linear = f[1].hypot(f[2]);
                if linear > c.max_force_n {
                    let scale = c.max_force_n / linear;
                    (f[1], f[2]) = (f[1] * scale, f[2] * scale);
                }
                f
            }
            SafeMode::Zero => Vector3::zeros(),
            SafeMode::Damping => -c.damping_nspm * v,
            SafeMode::Hold | SafeMode::HoldSqueeze | SafeMode::HoldCommand | SafeMode::Comply => {
                let r2 = self.radius2[i];
                let kp = Vector3::new(c.hold_kp * r2, c.hold_kp, c.hold_kp);
                let kd = Vector3::new(c.hold_kd * r2, c.hold_kd, c.hold_kd);
                -kp.component_mul(&(x - w.hold)) - kd.component_mul(v) + to_world(x[0], &w.keep_contact)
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

    /// Robot 1's command of force `f` (the gate's robot 0).
    fn cmd(f: [f64; 3]) -> RobotCommand {
        RobotCommand { force_n: f, robot: 1, ..Default::default() }
    }

    /// One robot of 1.5 kg holding 0.1 m from the load's centre, gated every millisecond.
    fn new_gate(config: SafetyConfig) -> SafetyGate {
        let body = RobotBody { attach_m: nalgebra::Vector2::new(0.1, 0.0), mass_kg: 1.5, inertia_kg_m2: 0.0 };
        SafetyGate::new(config, Vector3::new(0.0, 1.0, 1.0), &[body], 0.001)
    }

    fn at(x: Planar, v: Planar, f: [f64; 3]) -> RobotSample {
        RobotSample { position: x.into(), velocity: v.into(), force_n: f, ..Default::default() }
    }

    #[test]
    fn invalid_commands_are_rejected_and_count_as_missing() {
        let mut g = new_gate(SafetyConfig { watchdog_ticks: 2, ..Default::default() });
        let s = at(Vector3::new(0.0, 0.1, 0.2), Vector3::zeros(), [0.0; 3]);
        let mut a = Vector3::zeros();
        assert_eq!(g.gate(0, Some(&cmd([0.0, 3.0, 4.0])), &s, &mut a), Gate::Applied);
        assert_eq!(a, Vector3::new(0.0, 3.0, 4.0));
        for bad in [[0.0, f64::NAN, 0.0], [0.0, f64::INFINITY, 0.0], [0.0, 400.0, 400.0]] {
            let before = a;
            assert_eq!(g.gate(0, Some(&cmd(bad)), &s, &mut a), Gate::Rejected, "{bad:?}");
            assert_eq!(a, before, "a rejected command is never applied");
            g.gate(0, Some(&cmd([0.0, 1.0, 1.0])), &s, &mut a);
        }
        // A command that names another robot (or none, as an all-zero one a rogue peer sends)
        // is never applied either.
        for robot in [0, 2] {
            let before = a;
            let other = RobotCommand { robot, ..cmd([0.0, 2.0, 2.0]) };
            assert_eq!(g.gate(0, Some(&other), &s, &mut a), Gate::Rejected, "robot {robot}");
            assert_eq!(a, before);
            g.gate(0, Some(&cmd([0.0, 1.0, 1.0])), &s, &mut a);
        }
        assert_eq!(g.rejected(0), 5);
        // A torque through a point contact is not applied, so it is not limited either.
        assert_eq!(g.gate(0, Some(&cmd([1e6, 1.0, 1.0])), &s, &mut a), Gate::Applied);
    }

    #[test]
    fn the_watchdog_enters_safe_mode_and_recovers() {
        for mode in SafeMode::ALL {
            let mut g = new_gate(SafetyConfig { watchdog_ticks: 3, mode, ..Default::default() });
            let mut a = Vector3::new(0.0, 5.0, 0.0);
            // At the loss the sensor reads a squeeze of (−4, 1) N.
            let s0 = at(Vector3::new(0.0, 0.1, 0.0), Vector3::zeros(), [0.0, -4.0, 1.0]);
            for k in 0..3 {
                assert_eq!(g.gate(0, None, &s0, &mut a), Gate::Held, "tick {k}");
                assert_eq!(a, Vector3::new(0.0, 5.0, 0.0), "the last command is held");
            }
            assert_eq!(g.gate(0, None, &s0, &mut a), Gate::Safe);
            assert!(g.is_safe(0));
            let s = at(Vector3::new(0.0, 0.11, 0.0), Vector3::new(0.0, 0.5, 0.0), [0.0; 3]);
            g.gate(0, None, &s, &mut a);
            let hold = Vector3::new(0.0, -2000.0 * 0.01 - 100.0 * 0.5, 0.0);
            let expect = match mode {
                SafeMode::HoldSqueeze => hold + Vector3::new(0.0, -4.0, 1.0),
                // No position held: the kept force, plus 0.8 of its 1.5 kg accelerated by the
                // 0.5 m/s gained in this 1 ms (600 N), within the 500 N actuator limit.
                SafeMode::Comply => {
                    let f: Planar = Vector3::new(0.0, -4.0 + 0.8 * 1.5 * 0.5 / 0.001, 1.0);
                    f * (500.0 / f[1].hypot(f[2]))
                }
                SafeMode::HoldCommand => hold + Vector3::new(0.0, 5.0, 0.0),
                SafeMode::Hold => hold,
                SafeMode::Damping => Vector3::new(0.0, -40.0 * 0.5, 0.0),
                SafeMode::Zero => Vector3::zeros(),
            };
            assert!((a - expect).norm() < 1e-12, "{mode:?}: {a}");
            // The kept force turns with the wrist.
            if mode == SafeMode::HoldSqueeze {
                let turned = at(Vector3::new(std::f64::consts::FRAC_PI_2, 0.1, 0.0), Vector3::zeros(), [0.0; 3]);
                let mask = Vector3::new(0.0, 1.0, 1.0);
                let mut b = a;
                g.gate(0, None, &turned, &mut b);
                assert!((b - Vector3::new(0.0, -1.0, -4.0).component_mul(&mask)).norm() < 1e-9, "{b}");
            }
            assert_eq!(g.gate(0, Some(&cmd([0.0, 1.0, 2.0])), &s, &mut a), Gate::Applied);
            assert!(!g.is_safe(0));
            assert_eq!(g.entries(0), 1);
        }
    }

    /// `comply` keeps the force and yields; a robot faster than the bound is pushing into free
    /// space and holds where it found itself, until its controller is back.
    #[test]
    fn comply_yields_and_falls_back_to_holding_when_too_fast() {
        // Without the inertia term (its own test below): the force alone.
        let config = SafetyConfig {
            watchdog_ticks: 1,
            mode: SafeMode::Comply,
            comply_inertia_fraction: 0.0,
            ..Default::default()
        };
        let mut g = new_gate(config);
        let mut a = Vector3::zeros();
        let lost = at(Vector3::new(0.0, 0.1, 0.0), Vector3::zeros(), [0.0, -4.0, 1.0]);
        g.gate(0, None, &lost, &mut a);
        assert_eq!(g.gate(0, None, &lost, &mut a), Gate::Safe);
        // Carried along by the others, 0.3 m/s and 2 cm from where it was lost: the force alone.
        let carried = at(Vector3::new(0.0, 0.12, 0.0), Vector3::new(0.0, 0.3, 0.0), [0.0; 3]);
        g.gate(0, None, &carried, &mut a);
        assert!((a - Vector3::new(0.0, -4.0, 1.0)).norm() < 1e-12, "{a}");
        // Faster than the bound (0.5 m/s): it holds there, the force kept.
        let fast = at(Vector3::new(0.0, 0.13, 0.0), Vector3::new(0.0, 0.6, 0.0), [0.0; 3]);
        g.gate(0, None, &fast, &mut a);
        assert!((a - Vector3::new(0.0, -100.0 * 0.6 - 4.0, 1.0)).norm() < 1e-9, "{a}");
        // And stays holding when slow again.
        let slow = at(Vector3::new(0.0, 0.14, 0.0), Vector3::zeros(), [0.0; 3]);
        g.gate(0, None, &slow, &mut a);
        assert!((a - Vector3::new(0.0, -2000.0 * 0.01 - 4.0, 1.0)).norm() < 1e-9, "{a}");
        // Back on the first valid command; a later loss complies again.
        assert_eq!(g.gate(0, Some(&cmd([0.0, 1.0, 2.0])), &slow, &mut a), Gate::Applied);
        g.gate(0, None, &lost, &mut a);
        g.gate(0, None, &lost, &mut a);
        g.gate(0, None, &carried, &mut a);
        assert!((a - Vector3::new(0.0, -4.0, 1.0)).norm() < 1e-12, "{a}");
    }

    /// `comply` carries its share of its own robot's mass: `β m Δv / T` on top of the kept
    /// force, linear axes only, and nothing while the robot's velocity is steady.
    #[test]
    fn comply_accelerates_its_own_mass() {
        let config = SafetyConfig { watchdog_ticks: 1, mode: SafeMode::Comply, ..Default::default() };
        assert_eq!(config.comply_inertia_fraction, 0.8);
        let mut g = new_gate(config);
        let mut a = Vector3::zeros();
        let lost = at(Vector3::new(0.0, 0.1, 0.0), Vector3::zeros(), [0.0, -4.0, 1.0]);
        g.gate(0, None, &lost, &mut a);
        assert_eq!(g.gate(0, None, &lost, &mut a), Gate::Safe);
        // 2 mm/s gained in x and lost in y, and 1 rad/s in θ, in the 1 ms since the last tick.
        let v = Vector3::new(1.0, 0.002, -0.002);
        g.gate(0, None, &at(Vector3::new(0.0, 0.1, 0.0), v, [0.0; 3]), &mut a);
        let expect = Vector3::new(0.0, -4.0 + 0.8 * 1.5 * 2.0, 1.0 - 0.8 * 1.5 * 2.0);
        assert!((a - expect).norm() < 1e-9, "{a}");
        // Steady: the kept force alone.
        g.gate(0, None, &at(Vector3::new(0.0, 0.1, 0.0), v, [0.0; 3]), &mut a);
        assert!((a - Vector3::new(0.0, -4.0, 1.0)).norm() < 1e-12, "{a}");
    }
}
