//! A robot lost while the load moves (docs/DESIGN.md, "Safe mode keeps the grasp"), in the
//! simulator, whose stepped clock pauses a controller as `--fault stall` pauses its process:
//! under the default safe mode (`comply`) the held robot keeps its squeeze and the two others
//! carry it along, so the grasp holds — every robot's force within 10° of its inward normal and
//! 2 N of its set point, the load's end within 1 mm of the fault-free end — for each robot lost
//! 0.3 s or 1.5 s from 1.5, 2.0 or 2.5 s, on the paper's trapezoid and circle. `hold-squeeze`,
//! which holds the position at the loss, crushes the grasp in the same faults.

use cotransport_plant::SafeMode;
use cotransport_record::summary::RunRecorder;
use cotransport_scenario::Scenario;
use cotransport_sim::{InjectedStall, Simulator};

/// The worst over one robot lost at a time: (max contact angle [deg], max force error [N],
/// distance of the end from the fault-free end [m]).
fn worst_single_loss(name: &str, mode: SafeMode) -> (f64, f64, f64) {
    let mut s = Scenario::load(name).unwrap();
    s.safety.mode = mode;
    let summary = |stalls: Vec<InjectedStall>| {
        let mut rec = RunRecorder::new(&s, "sim", None).unwrap();
        Simulator::with_stalls(&s, stalls).run(&mut rec);
        rec.finish().unwrap()
    };
    let clean = summary(Vec::new()).final_load_pose;
    let (mut angle, mut force, mut end) = (0.0f64, 0.0f64, 0.0f64);
    for robot in 0..3 {
        for at_ms in [1500u64, 2000, 2500] {
            for for_ms in [300u64, 1500] {
                let stall = InjectedStall::Controller { robot, at_ns: at_ms * 1_000_000, for_ns: for_ms * 1_000_000 };
                let r = summary(vec![stall]);
                angle = angle.max(r.max_contact_angle_deg);
                force = force.max(r.max_force_error_n);
                let p = r.final_load_pose;
                end = end.max((p[1] - clean[1]).hypot(p[2] - clean[2]));
            }
        }
    }
    (angle, force, end)
}

#[test]
fn comply_keeps_the_grasp_when_one_robot_is_lost_mid_move() {
    for name in ["paper-trapezoid", "paper-circle"] {
        let (angle, force, end) = worst_single_loss(name, SafeMode::Comply);
        assert!(angle <= 10.0, "{name}: max contact angle {angle:.2}°");
        assert!(force <= 2.0, "{name}: max force error {force:.3} N");
        assert!(end <= 1e-3, "{name}: ends {:.3} mm from the fault-free end", end * 1e3);
    }
}

#[test]
fn holding_the_position_at_the_loss_crushes_the_grasp_in_the_same_faults() {
    let (angle, force, _) = worst_single_loss("paper-trapezoid", SafeMode::HoldSqueeze);
    assert!(angle > 45.0 && force > 10.0, "hold-squeeze: {angle:.1}°, {force:.1} N");
}
