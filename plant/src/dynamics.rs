//! Reduced load dynamics (docs/DESIGN.md, "The model"):
//! `(M_c + Σ A_iᵀ M_i A_i) ẍ_c = Σ A_iᵀ (F_i − M_i Ȧ_i ẋ_c) − B ẋ_c`,
//! `f_i = F_i − M_i (A_i ẍ_c + Ȧ_i ẋ_c)` (the force robot `i` exerts on the load, eq. (7)
//! with `m_i ẍ_i = F_i − f_i`), integrated by classical RK4 with the commands held constant.

use cotransport_hardware::{GroundTruth, Hardware, HardwareFault, Reading, TimeBase};
use cotransport_kinematics::{attachment_pose, jacobian, ContactModel, Grasp, Planar};
use nalgebra::{Vector2, Vector3};
use thiserror::Error;

use crate::sensor::ForceSensor;

/// The load's mass, inertia and viscous damping (Table I; `B = diag(b_c, b, b)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadParams {
    /// `m_c` [kg].
    pub mass_kg: f64,
    /// `I_c` [kg m²].
    pub inertia_kg_m2: f64,
    /// `b_c`, rotational damping [N m s/rad].
    pub damping_rot_nms: f64,
    /// `b`, translational damping [N s/m] (Table I prints N m s: docs/DESIGN.md, "Corrections to the paper", 7).
    pub damping_lin_nspm: f64,
}

/// One robot's body: where it holds the load and what it weighs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotBody {
    /// `r_i` in the load frame, from the robot to the load centre [m].
    pub attach_m: Vector2<f64>,
    /// `m_i` [kg].
    pub mass_kg: f64,
    /// Rotational inertia [kg m²]; used by the rigid grasp only.
    pub inertia_kg_m2: f64,
}

pub use cotransport_hardware::LoadState;

/// Why a plant cannot be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlantError {
    /// A mass, inertia or damping is negative, zero where it must be positive, or not finite.
    #[error("{what} must be {rule}, got {value}")]
    BadParameter {
        /// Which parameter.
        what: String,
        /// What is allowed.
        rule: &'static str,
        /// The value given.
        value: f64,
    },
    /// The grasp cannot hold the load (fewer than two robots, or singular `AᵀA`).
    #[error("degenerate grasp: {0}")]
    Grasp(String),
    /// The period or number of substeps is not usable.
    #[error("period must be positive and finite and substeps at least 1 (got {period_s} s, {substeps})")]
    BadTiming {
        /// Period given.
        period_s: f64,
        /// Substeps given.
        substeps: u32,
    },
}

/// The load and its robots: everything needed to evaluate the reduced dynamics.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantModel {
    contact: ContactModel,
    load: LoadParams,
    robots: Vec<RobotBody>,
    /// `diag(M_c)` = `(I_c, m_c, m_c)`.
    load_inertia: Planar,
    /// `diag(B)` = `(b_c, b, b)`.
    damping: Planar,
    /// Per robot `diag(M_i)` restricted to the coupled components.
    robot_inertia: Vec<Planar>,
    mask: Planar,
}

fn positive(what: impl Into<String>, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlantError::BadParameter { what: what.into(), rule: "positive and finite", value })
    }
}

fn non_negative(what: impl Into<String>, value: f64) -> Result<(), PlantError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(PlantError::BadParameter { what: what.into(), rule: "non-negative and finite", value })
    }
}

impl PlantModel {
    /// Checks the parameters and the grasp and precomputes the diagonal inertias.
    pub fn new(contact: ContactModel, load: LoadParams, robots: Vec<RobotBody>) -> Result<Self, PlantError> {
        positive("load mass_kg", load.mass_kg)?;
        positive("load inertia_kg_m2", load.inertia_kg_m2)?;
        non_negative("load damping_rot", load.damping_rot_nms)?;
        non_negative("load damping_lin", load.damping_lin_nspm)?;
        for (i, r) in robots.iter().enumerate() {
            positive(format!("robot {} mass_kg", i + 1), r.mass_kg)?;
            if contact == ContactModel::Rigid {
                positive(format!("robot {} inertia_kg_m2", i + 1), r.inertia_kg_m2)?;
            }
            if !(r.attach_m.x.is_finite() && r.attach_m.y.is_finite()) {
                return Err(PlantError::BadParameter {
                    what: format!("robot {} attachment", i + 1),
                    rule: "finite",
                    value: f64::NAN,
                });
            }
        }
        let grasp = Grasp { contact, attach_m: robots.iter().map(|r| r.attach_m).collect() };
        grasp.check().map_err(|e| PlantError::Grasp(format!("{e:?}")))?;
        let mask = contact.mask();
        Ok(Self {
            contact,
            load,
            load_inertia: Vector3::new(load.inertia_kg_m2, load.mass_kg, load.mass_kg),
            damping: Vector3::new(load.damping_rot_nms, load.damping_lin_nspm, load.damping_lin_nspm),
            robot_inertia: robots
                .iter()
                .map(|r| Vector3::new(r.inertia_kg_m2, r.mass_kg, r.mass_kg).component_mul(&mask))
                .collect(),
            robots,
            mask,
        })
    }

    /// The contact model.
    pub fn contact(&self) -> ContactModel {
        self.contact
    }

    /// The load parameters.
    pub fn load(&self) -> &LoadParams {
        &self.load
    }

    /// The robots' bodies.
    pub fn robots(&self) -> &[RobotBody] {
        &self.robots
    }

    /// The grasp geometry (allocates; for setup and analysis).
    pub fn grasp(&self) -> Grasp {
        Grasp { contact: self.contact, attach_m: self.robots.iter().map(|r| r.attach_m).collect() }
    }

    /// Robot `i`'s pose `x_i = φ_i(x_c)` (eq. (2)).
    #[inline]
    pub fn robot_pose(&self, i: usize, s: &LoadState) -> Planar {
        attachment_pose(&s.pose, &self.robots[i].attach_m)
    }

    /// Robot `i`'s velocity `ẋ_i = A_i ẋ_c` (eq. (3)).
    #[inline]
    pub fn robot_velocity(&self, i: usize, s: &LoadState) -> Planar {
        jacobian(s.pose[0], &self.robots[i].attach_m) * s.velocity
    }

    /// The load's acceleration `ẍ_c` under the applied forces `F_i` (reduced dynamics). Only
    /// the coupled components of each `F_i` act (no torque through a point contact).
    ///
    /// Written out with the structure of eq. (4): `A_i = I + a_i e_0ᵀ` with the lever column
    /// `a_i = (0, s r_x + c r_y, −c r_x + s r_y)` and, by eq. (6) corrected,
    /// `Ȧ_i ẋ_c = θ̇² (0, −a_i,y, a_i,x)`. Then `A_iᵀ M_i A_i` and `A_iᵀ u` take a few
    /// multiplications each: one `sin_cos` per evaluation, O(N) with a small constant.
    pub fn acceleration(&self, s: &LoadState, applied: &[Planar]) -> Planar {
        self.acceleration_with(s, applied, s.pose[0].sin_cos())
    }

    #[inline]
    fn acceleration_with(&self, s: &LoadState, applied: &[Planar], (sin, cos): (f64, f64)) -> Planar {
        let w = s.velocity[0];
        let w2 = w * w;
        let (mut m00, mut m01, mut m02, mut m11) = (self.load_inertia[0], 0.0, 0.0, self.load_inertia[1]);
        let mut rhs = -self.damping.component_mul(&s.velocity);
        for ((body, mi), fi) in self.robots.iter().zip(&self.robot_inertia).zip(applied) {
            let (rx, ry) = (body.attach_m.x, body.attach_m.y);
            let (a1, a2) = (sin * rx + cos * ry, -cos * rx + sin * ry);
            let m = mi[1];
            m00 += mi[0] + m * (a1 * a1 + a2 * a2);
            m01 += m * a1;
            m02 += m * a2;
            m11 += m;
            // u = F_i − M_i Ȧ_i ẋ_c, then A_iᵀ u.
            let u1 = fi[1] - m * w2 * (-a2);
            let u2 = fi[2] - m * w2 * a1;
            rhs[0] += fi[0] * self.mask[0] + a1 * u1 + a2 * u2;
            rhs[1] += u1;
            rhs[2] += u2;
        }
        // M_c + Σ A_iᵀ M_i A_i = [[m00, m01, m02], [m01, m11, 0], [m02, 0, m11]] (equal
        // masses in x and y) is symmetric positive definite: eliminate x and y, then solve
        // the Schur complement for θ̈ (which is positive).
        let schur = m00 - (m01 * m01 + m02 * m02) / m11;
        let th = (rhs[0] - (m01 * rhs[1] + m02 * rhs[2]) / m11) / schur;
        Vector3::new(th, (rhs[1] - m01 * th) / m11, (rhs[2] - m02 * th) / m11)
    }

    /// Contact forces `f_i = F_i − M_i (A_i ẍ_c + Ȧ_i ẋ_c)` into `out`; returns `ẍ_c`.
    pub fn contact_forces(&self, s: &LoadState, applied: &[Planar], out: &mut [Planar]) -> Planar {
        let (sin, cos) = s.pose[0].sin_cos();
        let acc = self.acceleration_with(s, applied, (sin, cos));
        let w2 = s.velocity[0] * s.velocity[0];
        for (((body, mi), fi), o) in self.robots.iter().zip(&self.robot_inertia).zip(applied).zip(out.iter_mut()) {
            let (rx, ry) = (body.attach_m.x, body.attach_m.y);
            let (a1, a2) = (sin * rx + cos * ry, -cos * rx + sin * ry);
            // ẍ_i = A_i ẍ_c + Ȧ_i ẋ_c.
            let xdd = Vector3::new(acc[0], acc[1] + a1 * acc[0] - a2 * w2, acc[2] + a2 * acc[0] + a1 * w2);
            *o = fi.component_mul(&self.mask) - mi.component_mul(&xdd);
        }
        acc
    }

    /// Kinetic energy of the load and the robots, `½ ẋ_cᵀ M_c ẋ_c + Σ ½ ẋ_iᵀ M_i ẋ_i` [J].
    pub fn kinetic_energy(&self, s: &LoadState) -> f64 {
        let load = 0.5 * s.velocity.dot(&self.load_inertia.component_mul(&s.velocity));
        let robots: f64 = (0..self.robots.len())
            .map(|i| {
                let v = self.robot_velocity(i, s);
                0.5 * v.dot(&self.robot_inertia[i].component_mul(&v))
            })
            .sum();
        load + robots
    }

    /// Power dissipated by the load's damping, `ẋ_cᵀ B ẋ_c` [W].
    pub fn damping_power(&self, s: &LoadState) -> f64 {
        s.velocity.dot(&self.damping.component_mul(&s.velocity))
    }

    /// One classical RK4 step of length `h` with the applied forces held.
    fn rk4(&self, s: &LoadState, applied: &[Planar], h: f64) -> LoadState {
        let deriv = |st: &LoadState| (st.velocity, self.acceleration(st, applied));
        let add = |st: &LoadState, d: &(Planar, Planar), k: f64| LoadState {
            pose: st.pose + d.0 * k,
            velocity: st.velocity + d.1 * k,
        };
        let k1 = deriv(s);
        let k2 = deriv(&add(s, &k1, h / 2.0));
        let k3 = deriv(&add(s, &k2, h / 2.0));
        let k4 = deriv(&add(s, &k3, h));
        LoadState {
            pose: s.pose + (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0) * (h / 6.0),
            velocity: s.velocity + (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1) * (h / 6.0),
        }
    }
}

/// The plant as the loop runs it (docs/DESIGN.md, "The tick"): state, the forces at the end of the last step,
/// the force sensor. Everything is allocated in [`Plant::new`]; [`Plant::read_into`] and
/// [`Plant::step`] never allocate.
#[derive(Clone, Debug)]
pub struct Plant {
    model: PlantModel,
    state: LoadState,
    period_s: f64,
    substeps: u32,
    /// True `f_i` at the end of the last step, `f_i(t_k⁻)`; zero before the first step.
    forces: Vec<Planar>,
    sensor: ForceSensor,
    /// Steps taken so far (`k` of the next sample).
    tick: u64,
}

impl Plant {
    /// A plant at `initial`, stepping `period_s` in `substeps` RK4 substeps.
    pub fn new(
        model: PlantModel,
        initial: LoadState,
        period_s: f64,
        substeps: u32,
        sensor: ForceSensor,
    ) -> Result<Self, PlantError> {
        if !(period_s.is_finite() && period_s > 0.0) || substeps == 0 {
            return Err(PlantError::BadTiming { period_s, substeps });
        }
        let n = model.robots.len();
        Ok(Self { forces: vec![Vector3::zeros(); n], model, state: initial, period_s, substeps, sensor, tick: 0 })
    }

    /// The model.
    pub fn model(&self) -> &PlantModel {
        &self.model
    }

    /// The load's current state (at `t_k` for the next sample `k`).
    pub fn state(&self) -> &LoadState {
        &self.state
    }

    /// True contact forces `f_i(t_k⁻)` (ground truth, before the sensor model).
    pub fn true_forces(&self) -> &[Planar] {
        &self.forces
    }

    /// The tick of the next sample.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Period `T` [s].
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Step 1 of docs/DESIGN.md, "The tick": every robot's reading `y_k,i = (x_i(t_k), ẋ_i(t_k),
    /// f_i(t_k⁻))`, the force through the sensor model.
    pub fn read_into(&mut self, out: &mut [Reading]) {
        let k = self.tick;
        let st = &self.state;
        let (sin, cos) = st.pose[0].sin_cos();
        let w = st.velocity[0];
        let measured_ns = (k as f64 * self.period_s * 1e9).round() as u64;
        for (body, o) in self.model.robots.iter().zip(out.iter_mut()) {
            let (rx, ry) = (body.attach_m.x, body.attach_m.y);
            // φ_i (eq. (2)) and A_i ẋ_c (eqs. (3), (4)) with one sin_cos for all robots.
            let (a1, a2) = (sin * rx + cos * ry, -cos * rx + sin * ry);
            o.position = [st.pose[0], st.pose[1] - (cos * rx - sin * ry), st.pose[2] - (sin * rx + cos * ry)];
            o.velocity = [w, st.velocity[1] + a1 * w, st.velocity[2] + a2 * w];
            o.measured_ns = measured_ns;
        }
        self.sensor.read_into(k, &self.forces, self.model.mask, out);
    }

    /// Step 4 of docs/DESIGN.md, "The tick": integrate `[t_k, t_{k+1})` with `applied` held, then store
    /// `f_i(t_{k+1}⁻)`.
    pub fn step(&mut self, applied: &[Planar]) {
        let h = self.period_s / self.substeps as f64;
        for _ in 0..self.substeps {
            self.state = self.model.rk4(&self.state, applied, h);
        }
        self.model.contact_forces(&self.state, applied, &mut self.forces);
        self.tick += 1;
    }
}

/// The built-in physics as the plant's hardware: a simulation (its time pauses with its
/// process), with ground truth. Its reads and writes never fail.
impl Hardware for Plant {
    fn time_base(&self) -> TimeBase {
        TimeBase::Simulated
    }

    fn robots(&self) -> usize {
        self.model.robots.len()
    }

    #[inline]
    fn read(&mut self, _k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.read_into(out);
        Ok(())
    }

    #[inline]
    fn write(&mut self, _k: u64, forces_n: &[Planar], _safe: &[bool]) -> Result<(), HardwareFault> {
        self.step(forces_n);
        Ok(())
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        Some(GroundTruth { load: &self.state, true_forces_n: &self.forces })
    }

    /// From a copy, so that the sensor's noise stream is drawn for the run's readings only (as
    /// in the simulator, which never calls this).
    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.clone().read_into(out);
        Ok(())
    }

    /// Steps a copy: the integrator's code path, the state unchanged.
    fn rehearse(&mut self, forces_n: &[Planar]) {
        self.clone().step(forces_n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cotransport_kinematics::jacobian_rate;
    use cotransport_kinematics::ring;
    use nalgebra::Matrix3;

    fn model(contact: ContactModel, damped: bool) -> PlantModel {
        let load = LoadParams {
            mass_kg: 1.0,
            inertia_kg_m2: 0.005,
            damping_rot_nms: if damped { 2.5 } else { 0.0 },
            damping_lin_nspm: if damped { 0.5 } else { 0.0 },
        };
        let robots = ring(3, 0.1, 0.3)
            .into_iter()
            .map(|attach_m| RobotBody { attach_m, mass_kg: 1.5, inertia_kg_m2: 0.005 })
            .collect();
        PlantModel::new(contact, load, robots).unwrap()
    }

    /// Robot dynamics `m_i ẍ_i = F_i − f_i` and load dynamics `M_c ẍ_c = Σ A_iᵀ f_i − B ẋ_c`
    /// both hold with the eliminated forces (eq. (7)).
    #[test]
    fn eliminated_forces_satisfy_both_equations_of_motion() {
        for contact in [ContactModel::Point, ContactModel::Rigid] {
            let m = model(contact, true);
            let s = LoadState { pose: Vector3::new(0.4, 0.1, -0.2), velocity: Vector3::new(1.3, -0.2, 0.5) };
            let applied: Vec<Planar> =
                (0..3).map(|i| Vector3::new(0.1 * i as f64, 3.0 - i as f64, 2.0 * i as f64 - 1.0)).collect();
            let mut f = vec![Vector3::zeros(); 3];
            let acc = m.contact_forces(&s, &applied, &mut f);
            let mask = contact.mask();
            let mut load_side = -m.damping.component_mul(&s.velocity);
            for i in 0..3 {
                let r = &m.robots[i].attach_m;
                let xdd = jacobian(s.pose[0], r) * acc + jacobian_rate(s.pose[0], s.velocity[0], r) * s.velocity;
                let robot_side = m.robot_inertia[i].component_mul(&xdd);
                let expect = applied[i].component_mul(&mask) - f[i];
                assert!((robot_side - expect).norm() < 1e-12, "robot {i} {contact:?}");
                load_side += jacobian(s.pose[0], r).transpose() * f[i];
            }
            assert!((m.load_inertia.component_mul(&acc) - load_side).norm() < 1e-12);
            // And the structured solve agrees with a general one.
            let mut full = Matrix3::from_diagonal(&m.load_inertia);
            let mut rhs = -m.damping.component_mul(&s.velocity);
            for ((body, mi), fi) in m.robots.iter().zip(&m.robot_inertia).zip(&applied) {
                let a = jacobian(s.pose[0], &body.attach_m);
                full += a.transpose() * Matrix3::from_diagonal(mi) * a;
                let ad = jacobian_rate(s.pose[0], s.velocity[0], &body.attach_m);
                rhs += a.transpose() * (fi.component_mul(&mask) - mi.component_mul(&(ad * s.velocity)));
            }
            assert!((full.lu().solve(&rhs).unwrap() - acc).norm() < 1e-12 * acc.norm());
            if contact == ContactModel::Point {
                assert!(f.iter().all(|fi| fi[0] == 0.0), "no torque through a point contact");
            }
        }
    }

    /// Without damping the kinetic energy changes by exactly the work of the held forces,
    /// `Σ F_iᵀ Δx_i` per step (a constant force's work over a path is `F·Δx`), to round-off.
    #[test]
    fn energy_balance_closes_without_damping() {
        for contact in [ContactModel::Point, ContactModel::Rigid] {
            let m = model(contact, false);
            let mut plant = Plant::new(
                m.clone(),
                LoadState { pose: Vector3::zeros(), velocity: Vector3::new(2.0, 0.1, -0.3) },
                1e-3,
                4,
                ForceSensor::ideal(3),
            )
            .unwrap();
            let e0 = m.kinetic_energy(plant.state());
            let mut work = 0.0;
            for k in 0..5000 {
                let t = k as f64 * 1e-3;
                // Forces that change every tick, as a controller's would.
                let applied: Vec<Planar> = (0..3)
                    .map(|i| Vector3::new(0.01 * (t + i as f64).sin(), (3.0 * t + i as f64).cos(), (2.0 * t).sin()))
                    .collect();
                let before: Vec<_> = (0..3).map(|i| m.robot_pose(i, plant.state())).collect();
                plant.step(&applied);
                for i in 0..3 {
                    let dx = m.robot_pose(i, plant.state()) - before[i];
                    work += applied[i].component_mul(&contact.mask()).dot(&dx);
                }
            }
            let e1 = m.kinetic_energy(plant.state());
            let err = (e1 - e0 - work).abs();
            assert!(err < 1e-9 * e0.max(1.0), "{contact:?}: ΔE={} W={work} err={err}", e1 - e0);
        }
    }

    /// The printed eq. (6) (no θ̇ factor) breaks the energy balance: the correction matters.
    /// A free, spinning load held by two robots at unequal radii (so the centripetal terms do
    /// not cancel) keeps its kinetic energy with the corrected `Ȧ_i` and loses it without.
    #[test]
    fn printed_eq6_does_not_conserve_energy() {
        let load = LoadParams { mass_kg: 1.0, inertia_kg_m2: 0.005, damping_rot_nms: 0.0, damping_lin_nspm: 0.0 };
        let robots = [Vector2::new(0.1, 0.0), Vector2::new(-0.05, 0.08)]
            .map(|attach_m| RobotBody { attach_m, mass_kg: 1.5, inertia_kg_m2: 0.005 })
            .to_vec();
        let m = PlantModel::new(ContactModel::Point, load, robots).unwrap();
        let printed = |st: &LoadState| {
            let mut mm = Matrix3::from_diagonal(&m.load_inertia);
            let mut rhs = Vector3::zeros();
            for (b, mi) in m.robots.iter().zip(&m.robot_inertia) {
                let a = jacobian(st.pose[0], &b.attach_m);
                let ad = jacobian_rate(st.pose[0], 1.0, &b.attach_m); // ∂A/∂θ, as printed
                mm += a.transpose() * Matrix3::from_diagonal(mi) * a;
                rhs -= a.transpose() * mi.component_mul(&(ad * st.velocity));
            }
            mm.cholesky().unwrap().solve(&rhs)
        };
        let correct = |st: &LoadState| m.acceleration(st, &[Vector3::zeros(); 2]);
        let run = |acc: &dyn Fn(&LoadState) -> Planar| {
            let mut s = LoadState { pose: Vector3::zeros(), velocity: Vector3::new(4.0, 0.0, 0.0) };
            let h = 1e-4;
            for _ in 0..20_000 {
                let d = |st: &LoadState| (st.velocity, acc(st));
                let add = |st: &LoadState, k: &(Planar, Planar), c: f64| LoadState {
                    pose: st.pose + k.0 * c,
                    velocity: st.velocity + k.1 * c,
                };
                let k1 = d(&s);
                let k2 = d(&add(&s, &k1, h / 2.0));
                let k3 = d(&add(&s, &k2, h / 2.0));
                let k4 = d(&add(&s, &k3, h));
                s.pose += (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0) * (h / 6.0);
                s.velocity += (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1) * (h / 6.0);
            }
            s
        };
        let e0 = m.kinetic_energy(&LoadState { pose: Vector3::zeros(), velocity: Vector3::new(4.0, 0.0, 0.0) });
        let good = (m.kinetic_energy(&run(&correct)) - e0).abs() / e0;
        let bad = (m.kinetic_energy(&run(&printed)) - e0).abs() / e0;
        assert!(good < 1e-10, "corrected eq. (6) drifts by {good}");
        assert!(bad > 1e-2, "printed eq. (6) drifts by only {bad}");
    }

    #[test]
    fn samples_match_the_kinematics() {
        let m = model(ContactModel::Rigid, true);
        let s = LoadState { pose: Vector3::new(0.7, 0.1, -0.2), velocity: Vector3::new(-1.1, 0.3, 0.2) };
        let mut plant = Plant::new(m.clone(), s, 1e-3, 1, ForceSensor::ideal(3)).unwrap();
        let mut y = vec![Reading::default(); 3];
        plant.read_into(&mut y);
        for (i, yi) in y.iter().enumerate() {
            assert!((Vector3::from(yi.position) - m.robot_pose(i, &s)).norm() < 1e-15);
            assert!((Vector3::from(yi.velocity) - m.robot_velocity(i, &s)).norm() < 1e-15);
        }
    }

    #[test]
    fn first_two_samples_carry_zero_force_at_rest() {
        let mut plant =
            Plant::new(model(ContactModel::Point, true), LoadState::default(), 1e-3, 1, ForceSensor::ideal(3)).unwrap();
        let mut y = vec![Reading::default(); 3];
        plant.read_into(&mut y);
        assert!(y.iter().all(|s| s.force_n == [0.0; 3] && s.measured_ns == 0));
        plant.step(&[Vector3::zeros(); 3]);
        plant.read_into(&mut y);
        assert!(y.iter().all(|s| s.force_n == [0.0; 3] && s.measured_ns == 1_000_000));
    }

    #[test]
    fn bad_parameters_are_refused() {
        let load = LoadParams { mass_kg: -1.0, inertia_kg_m2: 0.005, damping_rot_nms: 0.0, damping_lin_nspm: 0.0 };
        let robots = vec![RobotBody { attach_m: Vector2::new(0.1, 0.0), mass_kg: 1.0, inertia_kg_m2: 0.0 }; 2];
        assert!(matches!(
            PlantModel::new(ContactModel::Point, load, robots.clone()),
            Err(PlantError::BadParameter { .. })
        ));
        let load = LoadParams { mass_kg: 1.0, ..load };
        assert!(matches!(PlantModel::new(ContactModel::Point, load, robots), Err(PlantError::Grasp(_))));
    }
}
