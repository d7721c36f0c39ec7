//! Property tests: the scenario parser and the plant's command validation hold for any input.

use cotransport_plant::{LoadState, Plant, SafetyConfig};
use cotransport_runtime::RobotCommand;
use cotransport_scenario::Scenario;
use nalgebra::Vector3;
use proptest::prelude::*;

const BASE: &str = include_str!("../scenarios/paper-trapezoid.toml");

fn junk() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("-1e308".to_string()),
        Just("0".to_string()),
        Just("\"text\"".to_string()),
        Just("[1, 2".to_string()),
        Just("{ a = 1 }".to_string()),
        Just("true".to_string()),
        Just("[[]]".to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        "[a-z_]{0,12}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Any value of any key replaced by anything: the parser answers Ok or a located error,
    /// never panics; an accepted scenario has finite, positive physical parameters.
    #[test]
    fn the_parser_never_panics_on_a_mutated_scenario(line in 0usize..60, value in junk(), drop_line in any::<bool>()) {
        let lines: Vec<&str> = BASE.lines().collect();
        let i = line % lines.len();
        let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        if drop_line {
            out.remove(i);
        } else if let Some((key, _)) = lines[i].split_once('=') {
            out[i] = format!("{key}= {value}");
        } else {
            out.insert(i, format!("junk_key = {value}"));
        }
        let text = out.join("\n");
        match Scenario::parse(&text, "fuzz.toml", "fuzz") {
            Ok(s) => {
                prop_assert!(s.period_s > 0.0 && s.period_s.is_finite());
                prop_assert!(s.load.mass_kg > 0.0 && s.load.inertia_kg_m2 > 0.0);
                prop_assert!(s.robots.iter().all(|r| r.body.mass_kg > 0.0 && r.motion.kp.iter().all(|v| v.is_finite())));
                prop_assert!(s.robots.len() >= 2);
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("fuzz.toml:"), "{}", msg);
            }
        }
    }

    /// Arbitrary bytes as a scenario file.
    #[test]
    fn the_parser_never_panics_on_arbitrary_text(text in "\\PC{0,400}") {
        let _ = Scenario::parse(&text, "fuzz.toml", "fuzz");
    }

    /// Any command, NaN, infinite or huge included, through the watchdog into the plant: the
    /// applied forces stay within the actuator limit and the plant's state stays finite.
    #[test]
    fn no_command_makes_the_plant_state_non_finite(
        commands in prop::collection::vec((any::<f64>(), any::<f64>(), any::<f64>(), any::<bool>()), 1..300)
    ) {
        let s = cotransport_scenario::Scenario::load("paper-trapezoid").unwrap();
        let mut plant: Plant = s.plant();
        let mut gate = s.safety_gate();
        let mut applied = vec![Vector3::zeros(); 3];
        let mut samples = vec![cotransport_runtime::RobotSample::default(); 3];
        let mut readings = vec![cotransport_hardware::Reading::default(); 3];
        for (k, &(a, b, c, missing)) in commands.iter().enumerate() {
            plant.read_into(&mut readings);
            for (o, r) in samples.iter_mut().zip(&readings) {
                (o.position, o.velocity, o.force_n) = (r.position, r.velocity, r.force_n);
            }
            for i in 0..3 {
                let cmd = RobotCommand {
                    answers_tick: k as u64,
                    robot: i as u32 + 1,
                    force_n: [a, b * (i as f64 + 1.0), c],
                    ..Default::default()
                };
                gate.gate(i, (!missing).then_some(&cmd), &samples[i], &mut applied[i]);
                prop_assert!(applied[i].iter().all(|v| v.is_finite()));
                prop_assert!(applied[i][1].hypot(applied[i][2]) <= SafetyConfig::default().max_force_n + 1e-9
                    || gate.is_safe(i), "applied {}", applied[i]);
            }
            plant.step(&applied);
            let st: &LoadState = plant.state();
            prop_assert!(st.pose.iter().chain(st.velocity.iter()).all(|v| v.is_finite()), "tick {}: {:?}", k, st);
        }
    }
}
