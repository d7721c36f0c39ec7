//! The law API is enough to write the paper's law outside the crate: the decentralized PD
//! motion law (14) plus the contact-frame integral force law (20), written anew through the
//! public API only by `examples/own-controller` (its `src/law.rs`, included here), is run through the controller task beside the built-in
//! `DecentralizedLaw` on the same scripted samples — answered one by one, queued (caught up),
//! lost (skipped over through the sensor's integral), in the plant's safe mode (bumpless start
//! and blend) and across a restart (rejoin from the echoed state) — and every command is the
//! same, bit for bit.

use std::time::Duration;

use cotransport_controllers::process::{ControllerConfig, FaultPlan, Mode, TimeSource};
use cotransport_controllers::{
    to_contact, ControlLaw, ControllerTask, DecentralizedLaw, ForceGains, IntegralForceLaw, MotionGains, Planar,
    RobotCommand, RobotSample, RobotTrajectory, SetpointFrame, Trajectory,
};
use cotransport_core::clock::MockClock;
use cotransport_core::inproc::InProcess;
use cotransport_core::transport::{ControllerTransport, PlantTransport};
use cotransport_core::LocalClock;
use nalgebra::{Vector2, Vector3};

/// The law of `examples/own-controller`, the very file that program runs.
#[path = "../../examples/own-controller/src/law.rs"]
mod own_controller_law;
use own_controller_law::OwnLaw;

const T: f64 = 1e-3;

fn parts() -> (RobotTrajectory, MotionGains, f64, Planar) {
    let load = Trajectory::Trapezoid {
        start: Vector3::zeros(),
        target: Vector3::new(0.2, 0.3, 0.1),
        start_s: 0.2,
        duration_s: 1.5,
        accel_s: 0.4,
    };
    let trajectory = RobotTrajectory { load, attach_m: Vector2::new(-0.1, 0.05), offset: Vector3::zeros() };
    let motion = MotionGains { kp: Vector3::new(5.0, 200.0, 200.0), kd: Vector3::new(1.0, 40.0, 40.0) };
    (trajectory, motion, 5.0, Vector3::new(0.0, -10.0, 2.0))
}

fn builtin() -> DecentralizedLaw {
    let (trajectory, motion, kf, fsd) = parts();
    let gains = ForceGains { kf_per_s: kf, setpoint_n: fsd, frame: SetpointFrame::Contact, adaptation: None };
    DecentralizedLaw { trajectory, motion, force: Some(IntegralForceLaw::new(gains, T)) }
}

fn own() -> OwnLaw {
    let (trajectory, motion, kf, fsd) = parts();
    OwnLaw::new(trajectory, motion, kf, fsd, T)
}

fn config() -> ControllerConfig {
    ControllerConfig {
        robot: 1,
        mode: Mode::Lockstep,
        time: TimeSource::Sample,
        clock: LocalClock::new(0.3, 150.0),
        period_ns: 1_000_000,
        plant_timeout: Duration::MAX,
        start_timeout: Duration::MAX,
        warmup: u64::MAX,
        faults: FaultPlan::default(),
    }
}

/// Sample `k` of a scripted robot: moving, its force varying, its wrist turning, its sensor
/// integrating in the contact frame; in safe mode over ticks 1500..1700.
fn samples(ticks: u64) -> Vec<RobotSample> {
    let mut integral = Vector3::zeros();
    (0..ticks)
        .map(|k| {
            let t = k as f64 * T;
            let theta = 0.3 * (0.7 * t).sin();
            let f = Vector3::new(0.01 * (3.0 * t).cos(), -10.0 + 2.0 * (1.3 * t).cos(), 3.0 * (0.4 * t).sin());
            let s = RobotSample {
                tick: k,
                t_s: t,
                position: [theta, 0.1 + 0.07 * t, 0.05 * t],
                velocity: [0.2 * (0.7 * t).cos(), 0.07, 0.05],
                force_n: f.into(),
                robot: 1,
                flags: if (1500..1700).contains(&k) { RobotSample::FLAG_SAFE_MODE } else { 0 },
                force_integral_ns: integral.into(),
                ..Default::default()
            };
            integral += to_contact(theta, &f) * T;
            s
        })
        .collect()
}

/// What the controller gets at one wake-up: these ticks published (in order; a tick left out
/// never reaches it), or a restart that reads them as the service's history.
enum Wake {
    Publish(std::ops::Range<u64>),
    Restart(std::ops::Range<u64>),
}

/// Runs `law` through the task over `script`; the commands sent (the drive echoes the last one
/// in later samples, as the plant does).
fn run<L: ControlLaw + Clone>(law: L, all: &[RobotSample], script: &[Wake]) -> Vec<RobotCommand> {
    let clock = MockClock::new(0);
    let mut bus = InProcess::new(1, 64);
    let mut task = ControllerTask::new(law.clone(), config(), false);
    let mut sent: Vec<RobotCommand> = Vec::new();
    for wake in script {
        let ticks = match wake {
            Wake::Publish(r) => r.clone(),
            Wake::Restart(r) => {
                task = ControllerTask::new(law.clone(), config(), true);
                bus = InProcess::new(1, 512);
                r.clone()
            }
        };
        for k in ticks {
            let mut s = all[k as usize];
            if let Some(c) = sent.last() {
                (s.applied_answers, s.law_state) = (c.answers_tick, c.law_state);
            } else {
                s.applied_answers = u64::MAX;
            }
            bus.publish(0, &s).unwrap();
        }
        bus.wake(false);
        let lane = bus.lane(0);
        lane.wait_wake(Duration::ZERO).unwrap();
        task.step(lane, &clock, 0, None);
        sent.extend(bus.take(0).unwrap());
    }
    sent
}

fn bits(c: &RobotCommand) -> Vec<u64> {
    let words = c.force_n.iter().copied().chain([c.t_local_s]).chain(c.law_state.iter().copied());
    std::iter::once(c.answers_tick).chain(words.map(f64::to_bits)).collect()
}

#[test]
fn the_paper_s_law_written_through_the_api_is_the_built_in_one_bit_for_bit() {
    let all = samples(4000);
    let mut script: Vec<Wake> = (0..1000).map(|k| Wake::Publish(k..k + 1)).collect();
    script.push(Wake::Publish(1000..1040)); // stalled: 39 caught up, the newest answered
    script.push(Wake::Publish(1300..1301)); // 1040..1300 never arrived: skipped over
    script.extend((1301..1400).map(|k| Wake::Publish(k..k + 1)));
    script.push(Wake::Publish(1400..1600)); // more than the queue holds, into the safe mode
    script.extend((1600..2500).map(|k| Wake::Publish(k..k + 1)));
    script.push(Wake::Restart(2100..2600)); // killed after 2499, restarted at 2599
    script.extend((2600..4000).map(|k| Wake::Publish(k..k + 1)));
    let (a, b) = (run(builtin(), &all, &script), run(own(), &all, &script));
    // 1000 one by one, the newest of the stall, 1300, 1301..1399, the newest of the overflow,
    // 1600..2499, the restart's 2599, 2600..3999.
    assert_eq!(a.len(), 3403);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(x), bits(y), "tick {}: {x:?} vs {y:?}", x.answers_tick);
    }
    // The safe mode mattered (its bumpless start and blend change the commands), and so did
    // the restart (a fresh law that did not rejoin answers 2599 differently).
    let mut calm = all.clone();
    calm.iter_mut().for_each(|s| s.flags = 0);
    let at = |cs: &[RobotCommand], k: u64| *cs.iter().find(|c| c.answers_tick == k).unwrap();
    assert_ne!(bits(&at(&run(builtin(), &calm, &script), 1599)), bits(&at(&a, 1599)));
    let fresh = run(builtin(), &all, &[Wake::Publish(2599..2600)]);
    assert_ne!(bits(&at(&fresh, 2599)), bits(&at(&a, 2599)));
}
