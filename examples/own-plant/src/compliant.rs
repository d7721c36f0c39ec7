//! Compliant grasps: a model that is not the paper's. Each robot is a point mass of its own
//! that holds the load through a spring and a damper at its attachment point, instead of the
//! paper's rigid grasp (which eliminates the contact forces, eq. (7)):
//!
//! ```text
//! f_i   = k (p_i − φ_i(x_c)) + c (ṗ_i − A_i ẋ_c)        (the grasp's force on the load, x and y)
//! m_i p̈_i = F_i − f_i                                    (robot i)
//! M_c ẍ_c = Σ A_iᵀ f_i − B ẋ_c                            (the load, eq. (1) with these forces)
//! ```
//!
//! integrated with RK4 in enough substeps a period for its stiffest mode ([`substeps`]), every
//! buffer allocated in [`CompliantGrasp::new`]. Each robot reads its own position and velocity (θ the load's: the
//! wrist turns with it) and the grasp's force, ideally.

use cotransport_hardware::{GroundTruth, Hardware, HardwareFault, LoadState, Reading, TimeBase};
use cotransport_kinematics::{attachment_pose, jacobian, Planar};
use nalgebra::{Vector2, Vector3};

/// RK4 substeps of a period `period_s` for `springs` holding a load of mass and inertia
/// `load_inertia` with robots of masses `robot_mass_kg` at `attach_m`: enough that `h λ ≤ 0.5`
/// for an estimate λ of the largest rate, the sum of the stiffest natural frequency's bound
/// (`√(k/m_i + N k/M_c + N k r²/I_c)`) and of the damping rates' (`c/m_i + N c/M_c + N c r²/I_c`).
/// For the paper's three robots: λ ≈ 2 800 s⁻¹, 6 substeps at 1 ms; the count grows with N
/// (RK4 diverges beyond h λ ≈ 2.8).
pub fn substeps(
    springs: Springs,
    load_inertia: Planar,
    robot_mass_kg: &[f64],
    attach_m: &[Vector2<f64>],
    period_s: f64,
) -> u32 {
    let n = robot_mass_kg.len() as f64;
    let lightest = robot_mass_kg.iter().copied().fold(f64::INFINITY, f64::min);
    let r2 = attach_m.iter().map(|r| r.norm_squared()).fold(0.0, f64::max);
    let per_mass = 1.0 / lightest + n / load_inertia[1] + n * r2 / load_inertia[0];
    let rate = (springs.stiffness_npm * per_mass).sqrt() + springs.damping_nspm * per_mass;
    (period_s * rate / 0.5).ceil().max(1.0) as u32
}

/// The grasps' spring and damper, the same at every robot.
#[derive(Clone, Copy, Debug)]
pub struct Springs {
    /// Stiffness `k` [N/m].
    pub stiffness_npm: f64,
    /// Damping `c` [N s/m].
    pub damping_nspm: f64,
}

impl Default for Springs {
    /// 20 kN/m (10 N of squeeze compresses a grasp by 0.5 mm), damped at ζ ≈ 0.7 for a 1.5 kg
    /// robot on it.
    fn default() -> Self {
        Self { stiffness_npm: 20_000.0, damping_nspm: 240.0 }
    }
}

/// What does not change: the grasps, the bodies.
#[derive(Clone, Debug)]
struct Params {
    springs: Springs,
    attach_m: Vec<Vector2<f64>>,
    robot_mass_kg: Vec<f64>,
    /// `diag(M_c)` and `diag(B)`.
    load_inertia: Planar,
    load_damping: Planar,
}

/// The load and robots on compliant grasps (module docs).
#[derive(Clone, Debug)]
pub struct CompliantGrasp {
    params: Params,
    period_s: f64,
    substeps: u32,
    /// `[x_c, ẋ_c, (p_i, ṗ_i) for each robot]`.
    state: Vec<f64>,
    /// RK4's stages and its trial state.
    k: [Vec<f64>; 4],
    trial: Vec<f64>,
    /// What the ground truth shows: the load, and the grasps' forces at the end of the last step.
    load: LoadState,
    forces_n: Vec<Planar>,
}

const LOAD: usize = 6;
const ROBOT: usize = 4;

impl CompliantGrasp {
    /// The scenario's load and robots, at rest, each robot at its attachment point (springs
    /// relaxed).
    pub fn new(s: &cotransport_scenario::Scenario, springs: Springs) -> Self {
        let n = s.robots.len();
        let attach_m: Vec<Vector2<f64>> = s.robots.iter().map(|r| r.body.attach_m).collect();
        let mut state = vec![0.0; LOAD + ROBOT * n];
        state[..3].copy_from_slice(s.initial_pose.as_slice());
        for (i, r) in attach_m.iter().enumerate() {
            let a = attachment_pose(&s.initial_pose, r);
            state[LOAD + ROBOT * i] = a[1];
            state[LOAD + ROBOT * i + 1] = a[2];
        }
        let l = &s.load;
        let params = Params {
            springs,
            robot_mass_kg: s.robots.iter().map(|r| r.body.mass_kg).collect(),
            attach_m,
            load_inertia: Vector3::new(l.inertia_kg_m2, l.mass_kg, l.mass_kg),
            load_damping: Vector3::new(l.damping_rot_nms, l.damping_lin_nspm, l.damping_lin_nspm),
        };
        let substeps = substeps(springs, params.load_inertia, &params.robot_mass_kg, &params.attach_m, s.period_s);
        Self {
            params,
            period_s: s.period_s,
            substeps,
            k: std::array::from_fn(|_| vec![0.0; state.len()]),
            trial: state.clone(),
            load: LoadState { pose: s.initial_pose, velocity: Vector3::zeros() },
            forces_n: vec![Vector3::zeros(); n],
            state,
        }
    }

    /// One period under the robots' forces `applied`: its RK4 substeps, then the load's state
    /// and the grasps' forces at its end.
    fn step(&mut self, applied: &[Planar]) {
        let h = self.period_s / self.substeps as f64;
        let p = &self.params;
        let [k1, k2, k3, k4] = &mut self.k;
        for _ in 0..self.substeps {
            derivative(p, &self.state, applied, k1, &mut self.forces_n);
            trial(&mut self.trial, &self.state, 0.5 * h, k1);
            derivative(p, &self.trial, applied, k2, &mut self.forces_n);
            trial(&mut self.trial, &self.state, 0.5 * h, k2);
            derivative(p, &self.trial, applied, k3, &mut self.forces_n);
            trial(&mut self.trial, &self.state, h, k3);
            derivative(p, &self.trial, applied, k4, &mut self.forces_n);
            for (i, x) in self.state.iter_mut().enumerate() {
                *x += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        // The forces at the period's end (they do not depend on `applied`).
        derivative(p, &self.state, applied, k1, &mut self.forces_n);
        let s = &self.state;
        self.load = LoadState { pose: Vector3::new(s[0], s[1], s[2]), velocity: Vector3::new(s[3], s[4], s[5]) };
    }
}

/// `out = x + c · d`.
fn trial(out: &mut [f64], x: &[f64], c: f64, d: &[f64]) {
    for ((o, x), d) in out.iter_mut().zip(x).zip(d) {
        *o = x + c * d;
    }
}

/// The time derivative of `state` under the robots' forces `applied` into `out` (module docs);
/// the grasps' forces on the load into `forces_n`.
fn derivative(p: &Params, state: &[f64], applied: &[Planar], out: &mut [f64], forces_n: &mut [Planar]) {
    let q = Vector3::new(state[0], state[1], state[2]);
    let v = Vector3::new(state[3], state[4], state[5]);
    let mut load_force = -p.load_damping.component_mul(&v);
    for (i, r) in p.attach_m.iter().enumerate() {
        let j = LOAD + ROBOT * i;
        let (pos, vel) = (Vector2::new(state[j], state[j + 1]), Vector2::new(state[j + 2], state[j + 3]));
        let a = attachment_pose(&q, r);
        let jac = jacobian(q[0], r);
        let va = jac * v;
        let f = (pos - Vector2::new(a[1], a[2])) * p.springs.stiffness_npm
            + (vel - Vector2::new(va[1], va[2])) * p.springs.damping_nspm;
        let f3 = Vector3::new(0.0, f.x, f.y);
        load_force += jac.transpose() * f3;
        forces_n[i] = f3;
        out[j] = vel.x;
        out[j + 1] = vel.y;
        out[j + 2] = (applied[i][1] - f.x) / p.robot_mass_kg[i];
        out[j + 3] = (applied[i][2] - f.y) / p.robot_mass_kg[i];
    }
    out[..3].copy_from_slice(v.as_slice());
    out[3..6].copy_from_slice(load_force.component_div(&p.load_inertia).as_slice());
}

/// A simulation with ground truth; its reads and writes never fail.
impl Hardware for CompliantGrasp {
    fn time_base(&self) -> TimeBase {
        TimeBase::Simulated
    }

    fn robots(&self) -> usize {
        self.params.attach_m.len()
    }

    /// Each robot's own position and velocity (the wrist's angle the load's), the grasp's force.
    fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        let s = &self.state;
        let measured_ns = (k as f64 * self.period_s * 1e9).round() as u64;
        for (i, (o, f)) in out.iter_mut().zip(&self.forces_n).enumerate() {
            let j = LOAD + ROBOT * i;
            o.position = [s[0], s[j], s[j + 1]];
            o.velocity = [s[3], s[j + 2], s[j + 3]];
            o.force_n = [0.0, f[1], f[2]];
            o.measured_ns = measured_ns;
        }
        Ok(())
    }

    fn write(&mut self, _k: u64, forces_n: &[Planar], _safe: &[bool]) -> Result<(), HardwareFault> {
        self.step(forces_n);
        Ok(())
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        Some(GroundTruth { load: &self.load, true_forces_n: &self.forces_n })
    }

    fn rehearse(&mut self, forces_n: &[Planar]) {
        self.clone().step(forces_n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's three robots get 6 substeps; 64 on a ring get more, and stay stable.
    #[test]
    fn the_substeps_follow_the_stiffest_mode() {
        let mut s = cotransport_scenario::Scenario::load("paper-trapezoid").unwrap();
        assert_eq!(CompliantGrasp::new(&s, Springs::default()).substeps, 6);
        s.with_ring(64).unwrap();
        let mut m = CompliantGrasp::new(&s, Springs::default());
        assert!(m.substeps > 6, "{}", m.substeps);
        let inward: Vec<Planar> = s.robots.iter().map(|r| r.setpoint_n).collect();
        for _ in 0..2000 {
            m.step(&inward);
        }
        assert!(m.load.pose.norm() < 1e-6 && m.state.iter().all(|x| x.is_finite()), "{:?}", m.load);
    }

    /// At rest with no force the grasps stay relaxed; pushed inward by every robot, the load
    /// stays put (the pushes balance) and each grasp carries the push.
    #[test]
    fn balanced_pushes_squeeze_the_grasps_and_leave_the_load_at_rest() {
        let s = cotransport_scenario::Scenario::load("paper-trapezoid").unwrap();
        let mut m = CompliantGrasp::new(&s, Springs::default());
        let inward: Vec<Planar> = s.robots.iter().map(|r| r.setpoint_n).collect();
        for _ in 0..3000 {
            m.step(&inward);
        }
        assert!(m.load.pose.norm() < 1e-9 && m.load.velocity.norm() < 1e-9, "{:?}", m.load);
        for (f, want) in m.forces_n.iter().zip(&inward) {
            assert!((f - want).norm() < 1e-6, "grasp force {f} for a push of {want}");
        }
    }
}
