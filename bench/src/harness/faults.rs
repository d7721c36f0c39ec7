//! One run per fault kind on the paper's trapezoid: detection, peak errors, recovery, data lost, leftovers.

use super::*;

impl Bench {
    pub(super) fn faults(&mut self) -> Result<()> {
        // (fault, with both overrun policies): the stalls show the timing contract against the
        // back-to-back catch-up it replaced.
        let specs: [(&str, bool); 12] = [
            ("kill:robot=2,at=2.0", false),
            ("stall:robot=1,at=2.0,for=0.3", false),
            ("delay:robot=1,at=2.0,for=0.5,by=0.0015", false),
            ("drop:robot=3,at=2.0,for=1.0,every=5", false),
            ("garbage:robot=3,at=2.0,for=0.005,value=nan", false),
            ("garbage:robot=3,at=2.0,for=0.1,value=huge", false),
            ("clock-jump:robot=1,at=2.0,by=0.3", false),
            ("kill-recorder:at=2.0", false),
            ("kill-plant:at=3.0", false),
            ("stall-plant:at=2.0,for=0.08", true),
            ("stall:robot=2,at=2.0,for=1.5", true),
            ("stall:robot=2,at=2.0,for=5", true),
        ];
        let runs: Vec<(&str, Option<&str>)> = specs
            .iter()
            .flat_map(|&(spec, both)| {
                let policies: &[Option<&str>] = if both { &[Some("delay"), Some("catch-up")] } else { &[None] };
                policies.iter().map(move |&p| (spec, p))
            })
            .collect();
        const SECONDS: &str = "10";
        let pb = self.bar(1 + runs.len() as u64, "faults: without a fault");
        let reference = self.rt_run("faults-none", &["paper-trapezoid".into(), "--duration".into(), SECONDS.into()])?;
        let end = reference.summary.final_load_pose;
        pb.inc(1);
        let mut rows = Vec::new();
        for (i, (spec, overrun)) in runs.iter().enumerate() {
            let label = overrun.map_or(spec.to_string(), |p| format!("{spec} --overrun {p}"));
            pb.set_message(format!("faults: {label}"));
            let mut args: Vec<String> =
                vec!["paper-trapezoid".into(), "--duration".into(), SECONDS.into(), "--fault".into(), spec.to_string()];
            if let Some(p) = overrun {
                args.extend(["--overrun".into(), p.to_string()]);
            }
            let (run, code) = self.rt_run_allowing(&format!("faults-{i}"), &args, &[0, 3])?;
            rows.push(fault_row(spec, *overrun, code, &run, &end));
            pb.inc(1);
        }
        pb.finish_and_clear();
        print_fault_tables(&rows, &reference.summary, SECONDS, self.common.quiet);
        self.save("faults", json!({ "seconds": SECONDS, "rows": rows, "reference": figures(&reference.summary) }));
        Ok(())
    }
}

/// A fault run's row of the robustness tables: detection, safe mode and recovery after the
/// injection, peak and final errors, how far it ended from the fault-free end `end`, the late
/// commands and safe-mode ticks, the plant's stalls, restarts, data lost and leftovers.
fn fault_row(spec: &str, overrun: Option<&str>, code: i32, run: &RtRun, end: &[f64; 3]) -> Value {
    let sm = &run.summary;
    // The first outcome as it stands in summary.json (its keys are the table's columns).
    let f = sm.faults.as_ref().and_then(|f| f.first()).map_or(Value::Null, |f| json!(f));
    let missed = sm.recorder.as_ref().map_or(0, |r| r.missed);
    let tick = |k: &str| f[k].as_i64();
    let ms = |a: Option<i64>, b: Option<i64>| match (a, b) {
        (Some(a), Some(b)) => format!("{} ms", b - a),
        _ => "—".into(),
    };
    let lost = missed + f["ticks_lost"].as_u64().unwrap_or(0);
    let leftovers = cotransport_run::supervisor::stale_domains().len();
    let safe_ticks: u64 = sm
        .incidents
        .iter()
        .filter(|i| i.kind == cotransport_record::incidents::IncidentKind::SafeMode)
        .map(|i| i.last_tick - i.first_tick + 1)
        .sum();
    let stalls = run.timing().ok().and_then(|t| t.plant_stalls);
    json!({
        "fault": spec, "overrun": overrun, "exit": code,
        "detection": ms(tick("injected_tick"), tick("detected_tick")),
        "safe_mode_after": ms(tick("injected_tick"), tick("safe_tick")),
        "recovery": ms(tick("injected_tick"), tick("recovered_tick")),
        "peak_tracking_error_mm": f["peak_tracking_error_m"].as_f64().unwrap_or(0.0) * 1e3,
        "peak_force_error_n": f["peak_force_error_n"].as_f64().unwrap_or(0.0),
        "final_tracking_error_mm": sm.final_tracking_error_m * 1e3,
        "end_off_fault_free_mm": (sm.final_load_pose[1] - end[1]).hypot(sm.final_load_pose[2] - end[2]) * 1e3,
        "late_commands": sm.late_commands, "safe_mode_ticks": safe_ticks,
        "max_contact_angle_deg": sm.max_contact_angle_deg, "max_force_error_n": sm.max_force_error_n,
        "plant_stalls": stalls.as_ref().map(|p| p.count), "plant_stall_longest_ms": stalls.as_ref().map(|p| p.longest_ms),
        "incidents": sm.incidents.len(),
        "restarts": f["restarts"], "ticks_lost": lost, "leftovers": leftovers, "outcome": f,
    })
}

/// Prints the robustness tables: every fault, then the stalls under both overrun policies.
fn print_fault_tables(rows: &[Value], reference: &Summary, seconds: &str, q: bool) {
    let label = |r: &Value| {
        let fault = r["fault"].as_str().unwrap_or("");
        r["overrun"].as_str().map_or(format!("`{fault}`"), |p| format!("`{fault}` `--overrun {p}`"))
    };
    println_unless_quiet!(q,
        "\nfaults: one run each, paper-trapezoid {seconds} s (without a fault: max tracking error {:.1} mm, max force error {:.2} N, final error {:.2} mm)",
        reference.max_tracking_error_m * 1e3,
        reference.max_force_error_n,
        reference.final_tracking_error_m * 1e3
    );
    println_unless_quiet!(q, "| fault | detection | safe mode after | recovery | peak tracking error | peak force error | final tracking error | restarts | data lost | leftovers |");
    println_unless_quiet!(q, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        println_unless_quiet!(
            q,
            "| {} | {} | {} | {} | {:.1} mm | {:.2} N | {:.2} mm | {} | {} ticks | {} |",
            label(r),
            r["detection"].as_str().unwrap_or(""),
            r["safe_mode_after"].as_str().unwrap_or(""),
            r["recovery"].as_str().unwrap_or(""),
            r["peak_tracking_error_mm"].as_f64().unwrap_or(0.0),
            r["peak_force_error_n"].as_f64().unwrap_or(0.0),
            r["final_tracking_error_mm"].as_f64().unwrap_or(0.0),
            r["restarts"],
            r["ticks_lost"],
            r["leftovers"]
        );
    }
    println_unless_quiet!(
        q,
        "\nstalls, the timing contract (`--overrun delay`, the default) against back-to-back catch-up (without a fault: max contact angle {:.2}°)",
        reference.max_contact_angle_deg
    );
    println_unless_quiet!(q, "| fault | late commands | safe-mode ticks | max contact angle | max force error | end off the fault-free end | plant stalls (longest) |");
    println_unless_quiet!(q, "|---|---:|---:|---:|---:|---:|---:|");
    for r in rows.iter().filter(|r| !r["overrun"].is_null()) {
        println_unless_quiet!(
            q,
            "| {} | {} | {} | {:.2}° | {:.2} N | {:.3} mm | {} ({:.1} ms) |",
            label(r),
            r["late_commands"],
            r["safe_mode_ticks"],
            r["max_contact_angle_deg"].as_f64().unwrap_or(0.0),
            r["max_force_error_n"].as_f64().unwrap_or(0.0),
            r["end_off_fault_free_mm"].as_f64().unwrap_or(0.0),
            r["plant_stalls"],
            r["plant_stall_longest_ms"].as_f64().unwrap_or(0.0)
        );
    }
}
