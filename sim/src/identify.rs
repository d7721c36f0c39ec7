//! Squeeze-subspace identification through the simulator (Proposition 2; paper Figs. 2, 3, 15):
//! random, deliberately infeasible set points under motion control only, each run until the
//! robots have settled (detected, not waited for), the steady errors `K_p (x* − x_des)`
//! collected, their singular values after each experiment, the estimated basis and its
//! dimension. The true `N(Aᵀ)` is used for validation only (`principal_angle_deg`).
//!
//! Units: for a rigid grasp a robot's rotational components are expressed at its grasp radius
//! `R_i` (the angle perturbation is `σ/R_i`, a torque is divided by `R_i`), so that every
//! component of `g` is a force and the SVD does not just rank units.

use cotransport_controllers::{
    principal_angles, DecentralizedLaw, RobotLaw, RobotTrajectory, SqueezeIdentifier, Trajectory,
};
use cotransport_kinematics::{to_contact, ContactModel, Planar};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use thiserror::Error;

use crate::{Controllers, Simulator};
use cotransport_scenario::scenario::Scenario;

/// Why identification failed.
#[derive(Debug, Error)]
pub enum IdentifyError {
    /// An experiment did not settle.
    #[error("experiment {experiment} did not reach a steady state within {limit_s} s (velocity still {velocity:.3e}); lower identify.sigma_m or check the gains")]
    NotSettled {
        /// 1-based experiment number.
        experiment: usize,
        /// The time limit.
        limit_s: f64,
        /// The largest robot speed at the limit.
        velocity: f64,
    },
    /// Bad options.
    #[error("{0}")]
    Options(String),
}

/// The identification's result is a scenario's input too (`--squeeze-from`): its types live
/// with the scenario, so that the recording's plots build without the simulator.
pub use cotransport_scenario::identified::{Experiment, IdentifyReport};

/// Projects the scenario's set point on an identified squeeze subspace (`--squeeze-from`),
/// in the report's units. Returns the norm of the part removed [N].
pub fn apply_identified_setpoint(
    s: &mut Scenario,
    report: &IdentifyReport,
) -> Result<f64, cotransport_scenario::scenario::ScenarioError> {
    let (u, w) = report.scaled_basis();
    let g = s.stacked_setpoint();
    if u.nrows() != g.len() {
        return Err(cotransport_scenario::scenario::ScenarioError::Override(format!(
            "the identified basis has {} rows but this scenario stacks {} set-point components ({} robots, {} contact); identify this scenario's grasp",
            u.nrows(),
            g.len(),
            s.robots.len(),
            s.contact.name()
        )));
    }
    let scaled = g.component_mul(&w);
    let p = &u * (u.transpose() * &scaled);
    let physical = p.component_div(&w);
    let removed = (&g - &physical).norm();
    let v = s.grasp().unstack(&physical);
    s.set_setpoints(&v);
    Ok(removed)
}

/// One experiment's set-point offsets: per robot, a normal draw of `sigma_m` on each
/// identified axis (a torque's divided by the robot's lever arm).
fn random_offsets(s: &Scenario, first: usize, normal: &Normal<f64>, rng: &mut ChaCha8Rng) -> Vec<Planar> {
    (0..s.robots.len())
        .map(|i| {
            let r = s.robots[i].body.attach_m.norm();
            let mut d = Vector3::zeros();
            for c in first..3 {
                let v: f64 = normal.sample(rng);
                d[c] = if c == 0 { v / r } else { v };
            }
            d
        })
        .collect()
}

/// Holds the load at its initial pose with each robot's set point moved by `offsets` (motion
/// control only) until the stacked position-error force `g` settles (every robot at rest and
/// `g` still within 1e-11 of itself over `check_every` ticks), for at most `limit` ticks.
/// Returns the tick, `g` and the simulator then; the largest speed when it did not settle.
fn settle(
    s: &Scenario,
    offsets: &[Planar],
    limit: u64,
    check_every: u64,
) -> Result<(u64, DVector<f64>, Simulator), f64> {
    let (n, first, dof) = (s.robots.len(), s.contact.first_axis(), s.contact.dof());
    let hold = Trajectory::Hold { pose: s.initial_pose };
    let laws = (0..n)
        .map(|i| {
            RobotLaw::Decentralized(DecentralizedLaw {
                trajectory: RobotTrajectory { load: hold, attach_m: s.robots[i].body.attach_m, offset: offsets[i] },
                motion: s.robots[i].motion,
                force: None,
            })
        })
        .collect();
    // The run lasts as long as the experiment may (ticks past a scenario's end are not run).
    let mut long = s.clone();
    long.duration_s = s.duration_s.max((limit + 1) as f64 * s.period_s);
    let mut sim = Simulator::with_controllers(&long, Controllers::PerRobot(laws));
    let mut last_g: Option<DVector<f64>> = None;
    for k in 1..=limit {
        sim.tick(&mut ());
        if k % check_every != 0 {
            continue;
        }
        let samples = sim.samples();
        let g = DVector::from_iterator(
            n * dof,
            samples.iter().enumerate().flat_map(|(i, smp)| {
                let x = smp.position();
                let xd =
                    cotransport_kinematics::attachment_pose(&s.initial_pose, &s.robots[i].body.attach_m) + offsets[i];
                let gi = s.robots[i].motion.kp.component_mul(&(x - xd));
                (first..3).map(move |c| gi[c])
            }),
        );
        let speed = samples.iter().map(|smp| smp.velocity().norm()).fold(0.0, f64::max);
        if let Some(prev) = &last_g {
            if speed < 1e-10 && (&g - prev).norm() <= 1e-11 * g.norm().max(1e-300) {
                return Ok((k, g, sim));
            }
        }
        last_g = Some(g);
    }
    Err(sim.samples().iter().map(|smp| smp.velocity().norm()).fold(0.0, f64::max))
}

/// The principal angles [deg] between the identified `basis` and the true squeeze subspace,
/// in the same frame and units (validation only: the identification never sees the truth).
fn angles_to_truth(s: &Scenario, theta0: f64, basis: &DMatrix<f64>, w: &DVector<f64>) -> Vec<f64> {
    let truth = s.grasp().squeeze_basis(theta0);
    let grasp = s.grasp();
    let truth_scaled = DMatrix::from_columns(
        &(0..truth.ncols())
            .map(|c| {
                let v: Vec<Planar> =
                    grasp.unstack(&truth.column(c).into_owned()).iter().map(|v| to_contact(theta0, v)).collect();
                grasp.stack(&v).component_mul(w)
            })
            .collect::<Vec<_>>(),
    );
    principal_angles(basis, &truth_scaled).into_iter().map(f64::to_degrees).collect()
}

/// Runs the identification.
pub fn identify(s: &Scenario, progress: &mut dyn FnMut(usize, usize)) -> Result<IdentifyReport, IdentifyError> {
    let opts = s.identify;
    let n = s.robots.len();
    let contact = s.contact;
    let first = contact.first_axis();
    let theta0 = s.initial_pose[0];
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let normal =
        Normal::new(0.0, opts.sigma_m).map_err(|e| IdentifyError::Options(format!("identify.sigma_m: {e}")))?;
    // Scale of each stacked component (1 for forces, 1/R_i for torques).
    let scale: Vec<f64> = (0..n)
        .flat_map(|i| {
            let r = s.robots[i].body.attach_m.norm();
            (first..3).map(move |c| if c == 0 { 1.0 / r } else { 1.0 })
        })
        .collect();
    let w = DVector::from_vec(scale.clone());
    let mut id = SqueezeIdentifier::new();
    let mut singular_values = Vec::with_capacity(opts.setpoints);
    let mut experiments = Vec::with_capacity(opts.setpoints);
    let limit_s = 120.0;
    let limit = (limit_s / s.period_s) as u64;
    let check_every = ((0.05 / s.period_s) as u64).max(1);
    for e in 0..opts.setpoints {
        progress(e, opts.setpoints);
        let offsets = random_offsets(s, first, &normal, &mut rng);
        let (k, g, sim) = settle(s, &offsets, limit, check_every).map_err(|speed| IdentifyError::NotSettled {
            experiment: e + 1,
            limit_s,
            velocity: speed,
        })?;
        // Into the load frame at the start (the set point's contact frame), scaled units.
        let per_robot = s.grasp().unstack(&g);
        let turned: Vec<Planar> = per_robot.iter().map(|v| to_contact(theta0, v)).collect();
        id.add(s.grasp().stack(&turned).component_mul(&w));
        singular_values.push(id.singular_values());
        let samples = sim.samples();
        experiments.push(Experiment {
            feasible: (0..n)
                .map(|i| cotransport_kinematics::attachment_pose(&s.initial_pose, &s.robots[i].body.attach_m).into())
                .collect(),
            infeasible: (0..n)
                .map(|i| {
                    (cotransport_kinematics::attachment_pose(&s.initial_pose, &s.robots[i].body.attach_m) + offsets[i])
                        .into()
                })
                .collect(),
            steady: samples.iter().map(|smp| smp.position).collect(),
            load_pose: sim.plant().state().pose.into(),
            settle_s: k as f64 * s.period_s,
        });
    }
    progress(opts.setpoints, opts.setpoints);
    let squeeze_dim = id.dimension(opts.threshold);
    let basis = id.basis(opts.threshold);
    let expected_dim = match contact {
        ContactModel::Point => 2 * n - 3,
        ContactModel::Rigid => 3 * n - 3,
    };
    let angles = angles_to_truth(s, theta0, &basis, &w);
    Ok(IdentifyReport {
        scenario: s.name.clone(),
        contact_model: contact.name().to_string(),
        robots: n,
        setpoints: opts.setpoints,
        sigma_m: opts.sigma_m,
        seed: opts.seed,
        threshold: opts.threshold,
        singular_values,
        squeeze_dim,
        expected_dim,
        principal_angle_deg: angles.iter().copied().fold(0.0, f64::max),
        principal_angles_deg: angles,
        basis: (0..basis.nrows()).map(|r| basis.row(r).iter().copied().collect()).collect(),
        component_scale: scale,
        settle_s: experiments.iter().map(|e| e.settle_s).collect(),
        experiments,
    })
}
