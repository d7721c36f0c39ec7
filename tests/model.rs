//! The paper's claims and the model's properties, checked from first principles through the
//! simulator (no stored outputs).

use cotransport_controllers::{DecentralizedLaw, RobotLaw, RobotTrajectory, SetpointFrame, Trajectory};
use cotransport_kinematics::{attachment_pose, jacobian, Planar};
use cotransport_record::summary::{RunRecorder, Table};
use cotransport_scenario::scenario::{LawKind, Scenario};
use cotransport_sim::identify::{apply_identified_setpoint, identify};
use cotransport_sim::{Controllers, Observer, Simulator, TickView};
use nalgebra::{Matrix3, Vector3};

/// Collects the squeeze error and the largest per-robot force error over time windows.
#[derive(Default)]
struct Windows {
    rows: Vec<(f64, f64, f64)>, // (t, squeeze error, largest force error)
    analysis: Option<cotransport_record::summary::Analysis>,
}

impl Observer for Windows {
    fn observe(&mut self, v: &TickView<'_>) {
        let a = self.analysis.as_mut().unwrap();
        let row = a.analyse(v);
        let ferr = row.robots.iter().map(|r| (r.sample.force() - r.setpoint_world).norm()).fold(0.0, f64::max);
        self.rows.push((row.t_s, row.squeeze_error_n, ferr));
    }
}

fn windows(s: &Scenario) -> Vec<(f64, f64, f64)> {
    let mut w = Windows { rows: Vec::new(), analysis: Some(cotransport_record::summary::Analysis::new(s)) };
    Simulator::new(s).run(&mut w);
    w.rows
}

fn max_in(rows: &[(f64, f64, f64)], lo: f64, hi: f64, pick: fn(&(f64, f64, f64)) -> f64) -> f64 {
    rows.iter().filter(|r| r.0 >= lo && r.0 < hi).map(pick).fold(0.0, f64::max)
}

fn summary(s: &Scenario) -> cotransport_record::Summary {
    let mut rec = RunRecorder::new(s, "sim", None).unwrap();
    Simulator::new(s).run(&mut rec);
    rec.finish().unwrap()
}

/// Decentralized force control: while the load moves, the motion disturbs each robot's force
/// (its `R(A)` part), but the squeeze component stays at the set point (§III-B).
#[test]
fn squeeze_component_stays_at_the_setpoint_while_the_load_moves() {
    for law in [LawKind::Decentralized, LawKind::Centralized] {
        let mut s = Scenario::load("paper-trapezoid").unwrap();
        s.law = law;
        let rows = windows(&s);
        let moving_squeeze = max_in(&rows, 1.0, 3.0, |r| r.1);
        let moving_force = max_in(&rows, 1.0, 3.0, |r| r.2);
        let stacked_setpoint = s.stacked_setpoint().norm(); // 17.3 N
        assert!(moving_squeeze < 1e-4 * stacked_setpoint, "{law:?}: squeeze error {moving_squeeze} N during the move");
        assert!(moving_force > 50.0 * moving_squeeze, "{law:?}: the move does disturb the forces ({moving_force} N)");
        assert!(rows.last().unwrap().1 < 1e-9, "{law:?}: converged squeeze");
    }
}

/// Newton's method on eq. (15), `Σ A_iᵀ K_p,i (φ_i(x_c) − x_des,i) = 0`, for the load pose.
fn solve_eq15(s: &Scenario, desired: &[Planar], start: Planar) -> Planar {
    let residual = |xc: &Planar| -> Planar {
        s.robots
            .iter()
            .zip(desired)
            .map(|(r, xd)| {
                let a = jacobian(xc[0], &r.body.attach_m);
                a.transpose() * r.motion.kp.component_mul(&(attachment_pose(xc, &r.body.attach_m) - xd))
            })
            .sum()
    };
    let mut x = start;
    for _ in 0..50 {
        let r = residual(&x);
        let mut jac = Matrix3::zeros();
        for c in 0..3 {
            let mut h = Vector3::zeros();
            h[c] = 1e-7;
            jac.set_column(c, &((residual(&(x + h)) - residual(&(x - h))) / 2e-7));
        }
        x -= jac.lu().solve(&r).unwrap();
    }
    x
}

/// Proposition 1: under motion control only, an infeasible set point settles at the unique
/// `x*` of eq. (15); the simulator's steady state matches a direct solve.
#[test]
fn infeasible_setpoint_settles_at_the_solution_of_eq15() {
    for name in ["identify", "identify-rigid"] {
        let s = Scenario::load(name).unwrap();
        let offsets =
            [Vector3::new(0.02, 0.004, -0.003), Vector3::new(-0.01, -0.002, 0.006), Vector3::new(0.0, 0.005, 0.001)];
        let mask = s.contact.mask();
        let laws = (0..3)
            .map(|i| {
                RobotLaw::Decentralized(DecentralizedLaw {
                    trajectory: RobotTrajectory {
                        load: Trajectory::Hold { pose: s.initial_pose },
                        attach_m: s.robots[i].body.attach_m,
                        offset: offsets[i].component_mul(&mask),
                    },
                    motion: s.robots[i].motion,
                    force: None,
                })
            })
            .collect();
        // 20 s: the simulator runs a scenario's ticks, no more.
        let mut long = s.clone();
        long.set_duration(20.0).unwrap();
        let mut sim = Simulator::with_controllers(&long, Controllers::PerRobot(laws));
        for _ in 0..20_000 {
            sim.tick(&mut ());
        }
        let desired: Vec<Planar> = (0..3)
            .map(|i| attachment_pose(&s.initial_pose, &s.robots[i].body.attach_m) + offsets[i].component_mul(&mask))
            .collect();
        let xc = solve_eq15(&s, &desired, Vector3::zeros());
        let sim_pose = sim.plant().state().pose;
        assert!((sim_pose - xc).norm() < 1e-9, "{name}: simulator {sim_pose} vs eq. (15) {xc}");
        assert!(xc[0].abs() > 1e-3, "{name}: the infeasible set point does rotate the load ({})", xc[0]);
        // And the steady force lies in N(Aᵀ): the load is in equilibrium.
        let f: Vec<Planar> = sim.samples().iter().map(|x| x.force()).collect();
        assert!(s.grasp().net_wrench(sim_pose[0], &f).norm() < 1e-9);
    }
}

/// Proposition 2 in practice: identification finds `2N − 3` directions for three point
/// robots, `3N − 3` for the rigid grasp and one for the dual arm, each close to the truth.
#[test]
fn identification_finds_the_squeeze_dimension() {
    for (name, dim) in [("identify", 3), ("identify-rigid", 6), ("dual-arm", 1)] {
        let s = Scenario::load(name).unwrap();
        let r = identify(&s, &mut |_, _| {}).unwrap();
        assert_eq!(r.squeeze_dim, dim, "{name}: singular values {:?}", r.singular_values.last());
        assert_eq!(r.expected_dim, dim);
        assert!(r.principal_angle_deg < 2.0, "{name}: {}°", r.principal_angle_deg);
        assert_eq!(r.singular_values.len(), s.identify.setpoints);
        // The first experiment gives one direction, each further one at most one more.
        assert_eq!(r.singular_values[0].len(), 1);
        // Beyond the dominant ones, one small singular value from the rotated steady states,
        // the rest round-off.
        let last = r.singular_values.last().unwrap();
        assert!(last[dim] < 0.05 * last[0] && last[dim] > 1e-6 * last[0], "{name}: {last:?}");
        if last.len() > dim + 1 {
            assert!(last[dim + 1] < 1e-9 * last[0], "{name}: {last:?}");
        }
    }
}

/// An identified basis gives a consistent squeeze set point without the grasp geometry: a
/// rough, inconsistent guess (each robot's normal off by a few degrees) leaves the load off
/// target; projected on the identified subspace it does not.
#[test]
fn identified_basis_builds_a_consistent_setpoint() {
    let id = identify(&Scenario::load("identify").unwrap(), &mut |_, _| {}).unwrap();
    let mut rough = Scenario::load("paper-trapezoid").unwrap();
    let skewed: Vec<Planar> = rough
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| cotransport_kinematics::to_world([0.08, -0.05, 0.06][i], &r.setpoint_n))
        .collect();
    rough.set_setpoints(&skewed);
    let mut projected = rough.clone();
    let removed = apply_identified_setpoint(&mut projected, &id).unwrap();
    assert!(removed > 0.5, "the guess was inconsistent by {removed} N");
    let a = summary(&rough);
    let b = summary(&projected);
    assert!(
        a.final_tracking_error_m > 20.0 * b.final_tracking_error_m,
        "{} vs {}",
        a.final_tracking_error_m,
        b.final_tracking_error_m
    );
    assert!(b.final_squeeze_error_n < 0.5, "{}", b.final_squeeze_error_n);
}

/// docs/DESIGN.md, "Corrections to the paper", 5: with the load's damping, the integral force law keeps a memory of the damping
/// impulse, `Σ z_i`, and the load stops short of the target by `k_f b d / (N K_p)`; without
/// damping it reaches `x*` exactly (Theorem 1).
#[test]
fn damping_leaves_the_predicted_steady_offset() {
    let s = Scenario::load("paper-trapezoid").unwrap();
    let d = (0.3f64.powi(2) + 0.1f64.powi(2)).sqrt();
    let predicted = s.kf_per_s * s.load.damping_lin_nspm * d / (3.0 * s.robots[0].motion.kp[1]);
    let mut long = s.clone();
    long.set_duration(30.0).unwrap();
    let damped = summary(&long);
    let rel = (damped.final_tracking_error_m - predicted).abs() / predicted;
    assert!(rel < 0.02, "offset {} m, predicted {predicted} m", damped.final_tracking_error_m);
    let mut undamped = long.clone();
    undamped.load.damping_lin_nspm = 0.0;
    undamped.load.damping_rot_nms = 0.0;
    let free = summary(&undamped);
    assert!(free.final_tracking_error_m < 1e-6, "undamped offset {}", free.final_tracking_error_m);
}

/// docs/DESIGN.md, "The model": a world-frame set point fails once the load is rotated (here it starts at
/// 0.5 rad and is to hold there): the load spins away and the robots end up pulling. The
/// contact-frame set point turns with the wrist and converges.
#[test]
fn world_frame_setpoint_fails_under_a_rotated_start_and_contact_frame_converges() {
    let mut s = Scenario::load("paper-trapezoid").unwrap();
    s.initial_pose = Vector3::new(0.5, 0.0, 0.0);
    s.trajectory = Trajectory::Hold { pose: s.initial_pose };
    s.set_duration(30.0).unwrap();
    let contact = summary(&s);
    assert!((contact.final_load_pose[0] - 0.5).abs() < 1e-9);
    assert!(contact.final_squeeze_error_n < 1e-9 && contact.max_contact_angle_deg < 1e-6, "{contact:?}");
    s.frame = SetpointFrame::World;
    let world = summary(&s);
    assert!((world.final_load_pose[0] - 0.5).abs() > 1.0, "world frame stayed at {}", world.final_load_pose[0]);
    assert!(world.max_contact_angle_deg > 90.0);
}

/// The asynchronous start (Figs. 10–12): one robot's clock ahead makes a larger force error
/// and contact angle; the trapezoid still ends at the same place, the circle keeps an error.
#[test]
fn asynchronous_start_raises_force_error_and_only_the_circle_keeps_it() {
    let sync = summary(&Scenario::load("paper-trapezoid").unwrap());
    let early = summary(&Scenario::load("paper-trapezoid-async-0.4").unwrap());
    assert!(early.max_force_error_n > 10.0 * sync.max_force_error_n);
    assert!(early.max_contact_angle_deg > 5.0 * sync.max_contact_angle_deg);
    let d: f64 = (0..3).map(|k| (early.final_load_pose[k] - sync.final_load_pose[k]).abs()).sum();
    assert!(d < 1e-4, "same steady state: {:?} vs {:?}", early.final_load_pose, sync.final_load_pose);
    assert!(early.final_force_error_n < 1e-9);
    let circle = summary(&Scenario::load("paper-circle").unwrap());
    let circle_early = summary(&Scenario::load("paper-circle-async-1.0").unwrap());
    assert!(circle.final_force_error_n < 0.2);
    assert!(circle_early.final_force_error_n > 1.0, "persistent force error {}", circle_early.final_force_error_n);
    assert!(circle_early.max_path_deviation_m > 5.0 * circle.max_path_deviation_m);
}

/// The paper's argument against leader/follower: the same move gives a far larger force error
/// than the decentralized law, and it gets worse with speed.
#[test]
fn leader_follower_regulates_force_worse() {
    let mut dec = Scenario::load("paper-trapezoid").unwrap();
    let mut lf = dec.clone();
    lf.law = LawKind::LeaderFollower;
    let (d2, l2) = (summary(&dec), summary(&lf));
    assert!(l2.max_force_error_n > 10.0 * d2.max_force_error_n, "{} vs {}", l2.max_force_error_n, d2.max_force_error_n);
    for s in [&mut dec, &mut lf] {
        if let Trajectory::Trapezoid { duration_s, accel_s, .. } = &mut s.trajectory {
            *duration_s = 1.0;
            *accel_s = 0.25;
        }
    }
    let (d1, l1) = (summary(&dec), summary(&lf));
    assert!(l1.max_force_error_n > l2.max_force_error_n && d1.max_force_error_n > d2.max_force_error_n);
    assert!(l1.max_force_error_n > 10.0 * d1.max_force_error_n);
}

/// The simulator is deterministic: the same scenario writes the same bytes twice, through the
/// CLI, with sensor noise on.
#[test]
fn same_scenario_gives_bit_identical_output() {
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("noisy.toml");
    let text = cotransport_scenario::builtin::get("paper-circle").unwrap().to_string()
        + "\n[sensor]\nnoise_std_n = 0.05\nseed = 9\n";
    std::fs::write(&scen, text).unwrap();
    let run = |out: &str| {
        let st = std::process::Command::new(env!("CARGO_BIN_EXE_cotransport"))
            .args(["sim", scen.to_str().unwrap(), "--out", dir.path().join(out).to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    };
    run("a");
    run("b");
    for f in ["load.csv", "robots.csv", "summary.json"] {
        let a = std::fs::read(dir.path().join("a").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("b").join(f)).unwrap();
        assert!(a.len() > 100 && a == b, "{f} differs");
    }
    // And the CSV reads back with one row per tick and robot.
    let t = Table::read(&dir.path().join("a/robots.csv")).unwrap();
    assert_eq!(t.rows(), 17_000 * 3);
    assert_eq!(t.col("robot")[4], 2.0);
}
