//! A robot lost while the load moves (docs/DESIGN.md, "Safe mode keeps the grasp"), in the
//! simulator, whose stepped clock pauses a controller as `--fault stall` pauses its process:
//! under the default safe mode (`comply`) the held robot keeps its squeeze, carries its share of
//! its own mass and the others carry it along, so the grasp holds — every robot's force within
//! 10° of its inward normal and 2 N of its set point, the load's end within 1 mm of the
//! fault-free end — for each robot and each pair of robots lost 0.3 s or 1.5 s from 1.5, 2.0 or
//! 2.5 s, on the paper's trapezoid and circle. `hold-squeeze`, which holds the position at the
//! loss, crushes the grasp in the same faults; `comply` without the drive's own mass is at the
//! bounds with two robots lost (9.4°, 1.95 N).

use cotransport_plant::SafeMode;
use cotransport_record::summary::RunRecorder;
use cotransport_scenario::Scenario;
use cotransport_sim::{InjectedStall, Simulator};

/// The worst over each set of robots in `lost` (0-based) lost together: (max contact angle
/// [deg], max force error [N], distance of the end from the fault-free end [m]).
fn worst_loss(name: &str, mode: SafeMode, inertia_fraction: f64, lost: &[&[usize]]) -> (f64, f64, f64) {
    let mut s = Scenario::load(name).unwrap();
    s.safety.mode = mode;
    s.safety.comply_inertia_fraction = inertia_fraction;
    let summary = |stalls: Vec<InjectedStall>| {
        let mut rec = RunRecorder::new(&s, "sim", None).unwrap();
        Simulator::with_stalls(&s, stalls).run(&mut rec);
        rec.finish().unwrap()
    };
    let clean = summary(Vec::new()).final_load_pose;
    let (mut angle, mut force, mut end) = (0.0f64, 0.0f64, 0.0f64);
    for robots in lost {
        for at_ms in [1500u64, 2000, 2500] {
            for for_ms in [300u64, 1500] {
                let stalls = robots
                    .iter()
                    .map(|&robot| InjectedStall::Controller {
                        robot,
                        at_ns: at_ms * 1_000_000,
                        for_ns: for_ms * 1_000_000,
                    })
                    .collect();
                let r = summary(stalls);
                angle = angle.max(r.max_contact_angle_deg);
                force = force.max(r.max_force_error_n);
                let p = r.final_load_pose;
                end = end.max((p[1] - clean[1]).hypot(p[2] - clean[2]));
            }
        }
    }
    (angle, force, end)
}

const ONE: &[&[usize]] = &[&[0], &[1], &[2]];
const TWO: &[&[usize]] = &[&[0, 1], &[0, 2], &[1, 2]];

/// The default `comply`'s share of its own mass.
const INERTIA: f64 = 0.8;

#[test]
fn comply_keeps_the_grasp_when_one_robot_is_lost_mid_move() {
    for name in ["paper-trapezoid", "paper-circle"] {
        let (angle, force, end) = worst_loss(name, SafeMode::Comply, INERTIA, ONE);
        assert!(angle <= 10.0, "{name}: max contact angle {angle:.2}°");
        assert!(force <= 2.0, "{name}: max force error {force:.3} N");
        assert!(end <= 1e-3, "{name}: ends {:.3} mm from the fault-free end", end * 1e3);
    }
}

/// Two of three lost: the last robot carries the load, and the drives their own arms
/// (measured: 5.4° and 1.2 N at worst; without the drives' own mass 9.4° and 1.95 N on the
/// trapezoid, at the bounds).
#[test]
fn comply_keeps_the_grasp_when_two_robots_are_lost_mid_move() {
    assert_eq!(cotransport_plant::SafetyConfig::default().comply_inertia_fraction, INERTIA);
    for name in ["paper-trapezoid", "paper-circle"] {
        let (angle, force, end) = worst_loss(name, SafeMode::Comply, INERTIA, TWO);
        assert!(angle <= 10.0, "{name}: max contact angle {angle:.2}°");
        assert!(force <= 2.0, "{name}: max force error {force:.3} N");
        assert!(end <= 1e-3, "{name}: ends {:.3} mm from the fault-free end", end * 1e3);
    }
    // Without the drives' own mass the margin is gone (the robots 1.5 kg, the load 1 kg).
    let (angle, _, _) = worst_loss("paper-trapezoid", SafeMode::Comply, 0.0, TWO);
    assert!(angle > 9.0, "comply without the drive's own mass: {angle:.2}°");
}

#[test]
fn holding_the_position_at_the_loss_crushes_the_grasp_in_the_same_faults() {
    let (angle, force, _) = worst_loss("paper-trapezoid", SafeMode::HoldSqueeze, INERTIA, ONE);
    assert!(angle > 45.0 && force > 10.0, "hold-squeeze: {angle:.1}°, {force:.1} N");
}
