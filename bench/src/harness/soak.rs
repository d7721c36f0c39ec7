//! The paper's scenarios back to back with random (seeded) faults, for a while: totals and memory.

use super::*;

impl Bench {
    pub(super) fn soak(&mut self, minutes: f64, seed: u64) -> Result<()> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let cases =
            ["paper-trapezoid", "paper-circle", "paper-trapezoid-async-0.4", "paper-circle-async-1.0", "dual-arm"];
        let budget = Duration::from_secs_f64(minutes * 60.0);
        let started = Instant::now();
        let (rss0, avail0) = memory();
        let pb = progress::bar_in(budget.as_secs(), "soak", " s", progress::wanted(self.common.quiet, false));
        let mut totals = json!({"runs": 0, "ticks": 0, "ticks_recorded": 0, "incomplete_runs": 0, "faults": 0, "detected": 0, "recovered": 0, "restarts": 0,
            "late_commands": 0, "missed_ticks": 0, "runs_with_leftovers": 0, "failed_runs": 0, "plant_killed": 0,
            "launcher_kills": 0, "ticks_after_kill": 0});
        let mut runs = Vec::new();
        let mut i = 0;
        while started.elapsed() < budget {
            i += 1;
            let plan = self.plan_soak_run(&mut rng, &cases)?;
            let (scenario, faults, args) = (plan.case, &plan.faults, &plan.args);
            pb.set_message(format!(
                "run {i}: {scenario}, {}",
                if faults.is_empty() { "no fault".into() } else { faults.join(" ") }
            ));
            pb.set_position(started.elapsed().as_secs().min(budget.as_secs()));
            let name = format!("soak-{i:04}");
            add_total(&mut totals, "runs", 1);
            add_total(&mut totals, "faults", faults.len() as u64);
            // One run in eight has its launcher SIGKILLed, then its domain cleaned: every tick
            // run up to the kill must be in the rescued run directory.
            let planned = (plan.seconds / plan.period_s).round() as u64;
            let kill_at = (rng.random_range(0..8) == 0).then(|| (rng.random_range(0.2..0.8) * planned as f64) as u64);
            let result = match kill_at {
                Some(k) => {
                    add_total(&mut totals, "launcher_kills", 1);
                    self.rt_run_killed(&name, args, k).map(|run| (run, 137))
                }
                None => self.rt_run_allowing(&name, args, &[0, 3, cotransport_run::supervisor::EXIT_INCOMPLETE as i32]),
            };
            match result {
                Ok((run, code)) => {
                    let end = SoakEnd { code, kill_at, planned };
                    runs.push(count_soak_run(&mut totals, &name, &plan, &run, &end));
                }
                Err(e) => {
                    add_total(&mut totals, "failed_runs", 1);
                    runs.push(json!({"run": name, "scenario": scenario, "faults": faults, "error": format!("{e:#}")}));
                }
            }
            let stale = cotransport_run::supervisor::stale_domains();
            add_total(&mut totals, "runs_with_leftovers", u64::from(!stale.is_empty()));
        }
        pb.finish_and_clear();
        let (rss1, avail1) = memory();
        totals["resident_kb_start"] = json!(rss0);
        totals["resident_kb_end"] = json!(rss1);
        totals["available_kb_start"] = json!(avail0);
        totals["available_kb_end"] = json!(avail1);
        totals["minutes"] = json!(started.elapsed().as_secs_f64() / 60.0);
        print_soak_totals(&totals, seed, started.elapsed().as_secs_f64(), self.common.stress, self.common.quiet);
        self.save("soak", json!({ "seed": seed, "totals": totals, "runs": runs }));
        Ok(())
    }

    /// One soak run's plan: a random case of `cases`, one run in six at 64 robots, up to two
    /// random faults, and the recorder's buffer covering its longest pause.
    fn plan_soak_run(&self, rng: &mut rand_chacha::ChaCha8Rng, cases: &[&'static str]) -> Result<SoakPlan> {
        use rand::RngExt;
        let scenario = cases[rng.random_range(0..cases.len())];
        let s = Scenario::load(scenario)?;
        let seconds = s.duration_s.min(self.seconds(4.0, 10.0));
        // One run in six carries 64 robots (a generated ring) instead of the scenario's.
        let robots = if rng.random_range(0..6) == 0 { 64 } else { s.robots.len() };
        let faults: Vec<String> = (0..rng.random_range(0..=2)).map(|_| random_fault(rng, seconds, robots)).collect();
        // The recorder's buffer covers its longest pause, so that nothing recorded is lost.
        let longest_pause = faults
            .iter()
            .filter(|f| f.starts_with("stall-recorder:"))
            .filter_map(|f| f.split("for=").nth(1).and_then(|v| v.parse::<f64>().ok()))
            .fold(0.0, f64::max);
        let record_buffer = (longest_pause + 1.0).max(cotransport_runtime::ipc::RECORD_BUFFER_S);
        let mut args = vec![
            scenario.to_string(),
            "--duration".into(),
            seconds.to_string(),
            "--record-buffer".into(),
            format!("{record_buffer:.1}"),
        ];
        if robots != s.robots.len() {
            args.extend(["--robots".into(), robots.to_string()]);
        }
        for f in &faults {
            args.extend(["--fault".into(), f.clone()]);
        }
        let clocks_agree = s.robots.iter().all(|r| r.clock.is_ideal());
        Ok(SoakPlan { case: scenario, period_s: s.period_s, robots, clocks_agree, faults, args, seconds })
    }
}

/// Adds `v` to the soak's total `k`.
fn add_total(t: &mut Value, k: &str, v: u64) {
    t[k] = json!(t[k].as_u64().unwrap_or(0) + v);
}

/// One soak run before it runs.
struct SoakPlan {
    /// The shipped scenario.
    case: &'static str,
    period_s: f64,
    robots: usize,
    /// Every robot's clock is the reference (no asynchronous start).
    clocks_agree: bool,
    /// Its `--fault` specs.
    faults: Vec<String>,
    /// The `cotransport run` arguments.
    args: Vec<String>,
    seconds: f64,
}

/// How a soak run ended.
struct SoakEnd {
    /// Its exit code (137: its launcher was SIGKILLed).
    code: i32,
    /// The tick at which its launcher was SIGKILLed, if it was.
    kill_at: Option<u64>,
    /// Its planned ticks.
    planned: u64,
}

/// Adds a finished soak run to the totals; its row for `bench.json`.
fn count_soak_run(totals: &mut Value, name: &str, plan: &SoakPlan, run: &RtRun, end: &SoakEnd) -> Value {
    let (scenario, robots, faults) = (plan.case, plan.robots, &plan.faults);
    let SoakEnd { code, kill_at, planned } = *end;
    if kill_at.is_some() {
        add_total(totals, "ticks_after_kill", planned.saturating_sub(run.summary.ticks));
    }
    add_total(totals, "ticks", run.summary.ticks);
    let recorded = run.summary.recorder.as_ref().map(|r| r.ticks_recorded);
    add_total(totals, "ticks_recorded", recorded.unwrap_or(0));
    add_total(totals, "incomplete_runs", u64::from(!run.summary.complete));
    add_total(totals, "late_commands", run.summary.late_commands);
    add_total(totals, "plant_killed", u64::from(code == 3));
    add_total(totals, "missed_ticks", run.summary.recorder.as_ref().map_or(0, |r| r.missed));
    // The grasp when robots' controllers are lost: the worst over the runs whose faults are all
    // kills and pauses of controllers, in scenarios whose robots start together (an
    // asynchronous start's own force errors are the paper's result, 5-35°, not a fault's; a
    // clock jump or garbage is another fault).
    let lost_only = faults.iter().all(|f| f.starts_with("kill:") || f.starts_with("stall:"));
    // A run whose launcher was killed has a partial summary: not counted.
    if !faults.is_empty() && lost_only && plan.clocks_agree && kill_at.is_none() {
        for (k, v) in [
            ("worst_contact_angle_deg", run.summary.max_contact_angle_deg),
            ("worst_force_error_n", run.summary.max_force_error_n),
        ] {
            totals[k] = json!(totals[k].as_f64().unwrap_or(0.0).max(v));
        }
    }
    for f in run.summary.faults.iter().flatten() {
        add_total(totals, "detected", u64::from(f.detected_tick.is_some()));
        add_total(totals, "recovered", u64::from(f.recovered_tick.is_some()));
        add_total(totals, "restarts", u64::from(f.restarts));
    }
    let row = json!({"run": name, "scenario": scenario, "robots": robots, "faults": faults, "exit": code,
            "launcher_killed_at": kill_at,
            "ticks": run.summary.ticks, "ticks_recorded": recorded, "complete": run.summary.complete,
            "late": run.summary.late_commands, "outcomes": run.summary.faults});
    // Keep the disk bounded: a soak's runs are summarized, their series dropped.
    for f in ["robots.csv", "load.csv"] {
        let _ = std::fs::remove_file(run.dir.join(f));
    }
    row
}

/// Prints the soak's totals.
fn print_soak_totals(totals: &Value, seed: u64, seconds: f64, stress: bool, quiet: bool) {
    let (rss0, rss1, avail0, avail1) = (
        &totals["resident_kb_start"],
        &totals["resident_kb_end"],
        totals["available_kb_start"].as_u64().unwrap_or(0),
        totals["available_kb_end"].as_u64().unwrap_or(0),
    );
    println_unless_quiet!(
        quiet,
        "\nsoak: {:.1} minutes, seed {seed}{}",
        seconds / 60.0,
        if stress { ", under load" } else { "" }
    );
    for k in [
        "runs",
        "ticks",
        "ticks_recorded",
        "incomplete_runs",
        "faults",
        "detected",
        "recovered",
        "restarts",
        "late_commands",
        "missed_ticks",
        "plant_killed",
        "launcher_kills",
        "ticks_after_kill",
        "failed_runs",
        "runs_with_leftovers",
    ] {
        println_unless_quiet!(quiet, "  {k:22} {}", totals[k]);
    }
    // Over the runs whose faults lost a robot's controller (0 when none did).
    let worst = |k: &str| totals[k].as_f64().unwrap_or(0.0);
    println_unless_quiet!(
        quiet,
        "  {:22} {:.2}° from the inward normal, {:.2} N from the set point (runs that only lost controllers)",
        "worst grasp",
        worst("worst_contact_angle_deg"),
        worst("worst_force_error_n")
    );
    println_unless_quiet!(quiet, "  {:22} {} kB → {} kB (this process)", "resident memory", rss0, rss1);
    println_unless_quiet!(quiet, "  {:22} {} MB → {} MB (machine)", "available memory", avail0 / 1024, avail1 / 1024);
}

/// Resident memory of this process [kB] and the machine's available memory [kB].
fn memory() -> (u64, u64) {
    let kb = |path, key| proc_field(path, key).unwrap_or(0);
    (kb("/proc/self/status", "VmRSS:"), kb("/proc/meminfo", "MemAvailable:"))
}

/// One random fault for a run of `seconds` with `robots` robots.
fn random_fault(rng: &mut impl rand::RngExt, seconds: f64, robots: usize) -> String {
    let robot = rng.random_range(1..=robots);
    let at = rng.random_range(0.2..0.7) * seconds;
    // Half the controllers lost are lost while the load moves: the trapezoids move from 1 s to
    // 3 s (the circles all the time), and a run lasts at least 4 s.
    let mid_move = if rng.random_range(0..2) == 0 { rng.random_range(1.0..3.0f64).min(0.7 * seconds) } else { at };
    match rng.random_range(0..100) {
        0..=17 => format!("kill:robot={robot},at={mid_move:.3}"),
        18..=31 => format!("stall:robot={robot},at={mid_move:.3},for={:.3}", rng.random_range(0.05..1.5)),
        32..=45 => format!(
            "delay:robot={robot},at={at:.3},for={:.3},by={:.4}",
            rng.random_range(0.1..1.0),
            rng.random_range(0.0012..0.003)
        ),
        46..=57 => {
            format!(
                "drop:robot={robot},at={at:.3},for={:.3},every={}",
                rng.random_range(0.2..2.0),
                rng.random_range(2..10)
            )
        }
        58..=70 => {
            let v = ["nan", "inf", "-inf", "huge"][rng.random_range(0..4)];
            format!("garbage:robot={robot},at={at:.3},for={:.3},value={v}", rng.random_range(0.001..0.05))
        }
        71..=79 => format!("clock-jump:robot={robot},at={at:.3},by={:.3}", rng.random_range(-0.5..0.5)),
        80..=84 => format!("kill-recorder:at={at:.3}"),
        85..=88 => format!("stall-plant:at={at:.3},for={:.3}", rng.random_range(0.01..0.2)),
        89..=97 => format!("stall-recorder:at={at:.3},for={:.3}", rng.random_range(0.1..3.0)),
        _ => format!("kill-plant:at={at:.3}"),
    }
}
