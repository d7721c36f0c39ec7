//! The loop-timing budget check of a run (exit status 1 when broken).

use super::*;

impl Bench {
    pub(super) fn budget(&mut self, existing: Option<&Path>) -> Result<()> {
        let (dir, period_us) = match existing {
            Some(d) => {
                let s: Summary = serde_json::from_str(
                    &std::fs::read_to_string(d.join("summary.json"))
                        .with_context(|| format!("{}/summary.json", d.display()))?,
                )?;
                (d.to_path_buf(), s.period_s * 1e6)
            }
            None => {
                let pb = self.bar(1, "budget: a real-time run");
                let run = self.rt_run(
                    "budget",
                    &["paper-trapezoid".into(), "--duration".into(), self.seconds(5.0, 30.0).to_string()],
                )?;
                pb.finish_and_clear();
                (run.dir, run.summary.period_s * 1e6)
            }
        };
        let mut ticks = cotransport_record::timing::read_tick_timing(&dir)?;
        ticks.pop(); // the last tick's answer is never applied and is not timed
        let rule = BudgetRule {
            budget_us: self.common.budget_us.unwrap_or(period_us),
            quantile: 0.999,
            fail_on_late: self.common.fail_on_late,
        };
        let v = budget::check(&ticks, rule);
        print_budget(&v, &dir, self.common.quiet);
        let plot = plots::budget_plot(&self.dir.join("budget.png"), &v)?;
        if !v.pass {
            self.budget_broken = true;
        }
        self.save("budget", json!({ "verdict": v, "run": dir, "plot": plot }));
        Ok(())
    }
}

fn print_budget(v: &BudgetVerdict, dir: &Path, quiet: bool) {
    println_unless_quiet!(
        quiet,
        "\nbudget: deadline → last command sent, per tick ({} ticks of {})",
        v.ticks,
        dir.display()
    );
    println_unless_quiet!(
        quiet,
        "  {:34} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "[µs]",
        "p50",
        "p99",
        "p99.9",
        "max",
        "count"
    );
    for (n, p) in [
        ("plant wake-up", &v.wake_us),
        ("plant work before publishing", &v.before_publish_us),
        ("slowest round trip", &v.round_trip_max_us),
        ("critical path (sum per tick)", &v.critical_us),
        ("plant compute (whole tick)", &v.plant_compute_us),
    ] {
        println_unless_quiet!(
            quiet,
            "  {:34} {:9.1} {:9.1} {:9.1} {:9.1} {:9}",
            n,
            p.p50,
            p.p99,
            p.p999,
            p.max,
            p.count
        );
    }
    println_unless_quiet!(
        quiet,
        "  budget {:.0} µs at p{}{}: {} ({} ticks over, {} late commands){}",
        v.rule.budget_us,
        v.rule.quantile * 100.0,
        if v.rule.fail_on_late { ", no late command" } else { "" },
        if v.pass { "PASS" } else { "FAIL" },
        v.ticks_over_budget,
        v.late,
        if v.pass { String::new() } else { format!(" — {}", v.reason) }
    );
}
