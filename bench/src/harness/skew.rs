//! The paper's asynchronous start and more: robot 1's clock offset and drift, real time and simulated.

use super::*;

impl Bench {
    pub(super) fn skew(&mut self) -> Result<()> {
        let quick = self.common.quick;
        let offsets: &[f64] = if quick { &[0.0, 0.4, 1.0] } else { &[0.0, 0.1, 0.4, 1.0] };
        let drifts: &[f64] = if quick { &[0.0, 1000.0] } else { &[0.0, 100.0, 1000.0] };
        let cases = [("paper-trapezoid", self.seconds(6.0, 10.0)), ("paper-circle", self.seconds(9.0, 17.0))];
        let combos: Vec<(f64, f64)> = offsets
            .iter()
            .flat_map(|&o| drifts.iter().map(move |&d| (o, d)))
            .filter(|&(o, d)| !quick || d == 0.0 || o == 0.0)
            .collect();
        let pb = self.bar((cases.len() * combos.len()) as u64, "skew");
        let mut table = Vec::new();
        for (scenario, secs) in cases {
            let mut sync: Option<(Summary, Summary)> = None;
            for &(offset, drift) in &combos {
                pb.set_message(format!("skew: {scenario} +{offset} s, {drift} ppm"));
                let skew = format!("robot=1,offset={offset},drift_ppm={drift}");
                let name = format!("skew-{scenario}-{offset}-{drift}");
                let run = self.rt_run(
                    &name,
                    &[scenario.into(), "--duration".into(), secs.to_string(), "--skew".into(), skew.clone()],
                )?;
                let mut s = Scenario::load(scenario)?;
                s.set_duration(secs)?;
                let (robot, clock) = cotransport_run::config::parse_skew(&skew)?;
                s.set_skew(robot.number(), clock)?;
                let mut rec = RunRecorder::new(&s, "sim", None)?;
                Simulator::new(&s).run(&mut rec);
                let sim = rec.finish()?;
                if offset == 0.0 && drift == 0.0 {
                    sync = Some((run.summary.clone(), sim.clone()));
                }
                let (rs, ss) = sync.clone().expect("the synchronized case runs first");
                table.push(json!({
                    "scenario": scenario, "offset_s": offset, "drift_ppm": drift,
                    "real_time": figures(&run.summary), "simulated": figures(&sim),
                    "real_time_vs_sync": ratios(&run.summary, &rs), "simulated_vs_sync": ratios(&sim, &ss),
                    "late_commands": run.summary.late_commands,
                }));
                pb.inc(1);
            }
        }
        pb.finish_and_clear();
        print_skew_table(&table, self.common.quiet);
        // The paper's effect, checked on the simulated figures (the real-time ones equal them
        // when no command was late).
        let find = |sc: &str, off: f64| {
            table.iter().find(|r| {
                r["scenario"] == sc && r["offset_s"].as_f64() == Some(off) && r["drift_ppm"].as_f64() == Some(0.0)
            })
        };
        let get = |r: Option<&Value>, k: &str| r.and_then(|r| r["simulated"][k].as_f64()).unwrap_or(f64::NAN);
        let (t0, t4) = (find("paper-trapezoid", 0.0), find("paper-trapezoid", 0.4));
        let (c0, c1) = (find("paper-circle", 0.0), find("paper-circle", 1.0));
        let larger = get(t4, "max_force_error_n") > 5.0 * get(t0, "max_force_error_n");
        let same_end = (get(t4, "final_tracking_error_m") - get(t0, "final_tracking_error_m")).abs() < 1e-3;
        let persistent = get(c1, "final_force_error_n") > 5.0 * get(c0, "final_force_error_n");
        let g = self.goal(
            "the paper's effect (larger force error when early, same trapezoid end, persistent circle error)",
            larger && same_end && persistent,
            format!(
                "trapezoid max force error {:.2} → {:.2} N, final tracking {:.2} → {:.2} mm; circle final force error {:.3} → {:.3} N",
                get(t0, "max_force_error_n"),
                get(t4, "max_force_error_n"),
                get(t0, "final_tracking_error_m") * 1e3,
                get(t4, "final_tracking_error_m") * 1e3,
                get(c0, "final_force_error_n"),
                get(c1, "final_force_error_n")
            ),
        );
        self.save("skew", json!({ "rows": table, "goal": g }));
        Ok(())
    }
}

fn ratios(s: &Summary, sync: &Summary) -> Value {
    let r = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    json!({
        "max_tracking_error": r(s.max_tracking_error_m, sync.max_tracking_error_m),
        "max_contact_angle": r(s.max_contact_angle_deg, sync.max_contact_angle_deg),
        "max_force_error": r(s.max_force_error_n, sync.max_force_error_n),
    })
}

/// Prints the skew table: per case, real time beside simulated.
fn print_skew_table(table: &[Value], quiet: bool) {
    println_unless_quiet!(
        quiet,
        "\nskew: robot 1's clock ahead by an offset and/or fast by a drift (real time | simulated)"
    );
    println_unless_quiet!(
        quiet,
        "  {:16} {:>6} {:>6} {:>17} {:>17} {:>15} {:>17} {:>17} {:>6}",
        "scenario",
        "off s",
        "ppm",
        "max track mm",
        "max angle °",
        "max force N",
        "final track mm",
        "final force N",
        "late"
    );
    for r in table {
        let (a, b) = (&r["real_time"], &r["simulated"]);
        let pair = |k: &str, scale: f64, prec: usize| {
            format!(
                "{:.p$} | {:.p$}",
                a[k].as_f64().unwrap_or(f64::NAN) * scale,
                b[k].as_f64().unwrap_or(f64::NAN) * scale,
                p = prec
            )
        };
        println_unless_quiet!(
            quiet,
            "  {:16} {:>6} {:>6} {:>17} {:>17} {:>15} {:>17} {:>17} {:>6}",
            r["scenario"].as_str().unwrap_or(""),
            format!("{:.1}", r["offset_s"].as_f64().unwrap_or(0.0)),
            format!("{:.0}", r["drift_ppm"].as_f64().unwrap_or(0.0)),
            pair("max_tracking_error_m", 1e3, 2),
            pair("max_contact_angle_deg", 1.0, 2),
            pair("max_force_error_n", 1.0, 2),
            pair("final_tracking_error_m", 1e3, 2),
            pair("final_force_error_n", 1.0, 3),
            r["late_commands"]
        );
    }
}
