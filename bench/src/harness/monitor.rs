//! A live monitor attached mid-run against none, alternating: it must not disturb the real-time processes.

use super::*;

impl Bench {
    /// A run with `cotransport monitor` attached `attach_after` into it (in batch mode, the
    /// way a script would): the run and how many ticks the monitor saw.
    pub(super) fn monitored_run(&self, name: &str, args: &[String], attach_after: Duration) -> Result<(RtRun, u64)> {
        let dir = self.dir.join("runs").join(name);
        let domain = cotransport_runtime::Domain::unique();
        let exe = std::env::current_exe()?;
        let run = Command::new(&exe)
            .arg("run")
            .args(args)
            .args(["--domain", domain.id(), "--out", &dir.display().to_string(), "--json"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting the {name} run"))?;
        std::thread::sleep(attach_after);
        let monitor = Command::new(&exe)
            .args(["monitor", domain.id(), "--batch", "--last-only", "--interval-ms", "100", "--wait", "20"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("starting the monitor")?;
        let out = run.wait_with_output()?;
        let mon = monitor.wait_with_output()?;
        if !out.status.success() {
            bail!("the {name} run failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
        }
        if !mon.status.success() {
            bail!("the monitor of {name} failed ({}): {}", mon.status, String::from_utf8_lossy(&mon.stderr).trim());
        }
        let screen = String::from_utf8_lossy(&mon.stdout);
        let seen = screen
            .split("ticks seen ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .with_context(|| format!("the monitor's last frame has no tick count:\n{screen}"))?;
        let summary: Summary =
            serde_json::from_slice(&out.stdout).with_context(|| format!("the {name} run's summary"))?;
        Ok((RtRun { dir, summary }, seen))
    }

    pub(super) fn monitor(&mut self, pairs: usize) -> Result<()> {
        let seconds = self.seconds(5.0, 10.0);
        let args = vec!["paper-trapezoid".to_string(), "--duration".into(), seconds.to_string()];
        let attach = Duration::from_secs_f64(seconds * 0.3);
        let pb = self.bar(2 * pairs as u64, "monitor");
        #[derive(Default)]
        struct Arm {
            runs: u64,
            late: u64,
            missed: u64,
            plant_alloc: f64,
            controller_alloc: f64,
            seen: u64,
            round_trip: LatencyHistogram,
            plant_wake: LatencyHistogram,
        }
        let mut arms = [Arm::default(), Arm::default()];
        for i in 0..pairs {
            // Alternate the order, so a drift of the machine's load does not favour one arm.
            let order = if i % 2 == 0 { [false, true] } else { [true, false] };
            for with in order {
                pb.set_message(format!("monitor: pair {}/{pairs}, {}", i + 1, if with { "with" } else { "without" }));
                let name = format!("monitor-{i}-{}", if with { "with" } else { "without" });
                let (run, seen) =
                    if with { self.monitored_run(&name, &args, attach)? } else { (self.rt_run(&name, &args)?, 0) };
                let t = run.timing()?;
                let a = &mut arms[with as usize];
                a.runs += 1;
                a.seen += seen;
                a.late += run.summary.late_commands;
                a.missed += run.summary.recorder.as_ref().map_or(0, |r| r.missed);
                a.plant_alloc = a.plant_alloc.max(t.allocations_per_tick.plant);
                a.controller_alloc = a.controller_alloc.max(t.allocations_per_tick.controller_max);
                a.round_trip.merge(&run.histogram("round_trip")?);
                a.plant_wake.merge(&run.histogram("plant_wake")?);
                pb.inc(1);
            }
        }
        pb.finish_and_clear();
        let ticks_per_run = (seconds * 1000.0).round() as u64;
        println_unless_quiet!(
            self.common.quiet,
            "\nmonitor: {pairs} pairs of paper-trapezoid {seconds} s runs; the monitor attaches {:.1} s in",
            attach.as_secs_f64()
        );
        println_unless_quiet!(self.common.quiet, "| | runs | late commands | recorder missed | round trip p50 / p99 / p99.9 [µs] | plant wake-up p99 / p99.9 [µs] | allocations per tick (plant, controllers) | ticks the monitor saw |");
        println_unless_quiet!(self.common.quiet, "|---|---:|---:|---:|---:|---:|---:|---:|");
        let mut rows = Vec::new();
        for (label, a) in [("without a monitor", &arms[0]), ("with a monitor", &arms[1])] {
            let (rt, w) = (a.round_trip.percentiles(), a.plant_wake.percentiles());
            println_unless_quiet!(
                self.common.quiet,
                "| {label} | {} | {} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} | {}, {} | {} |",
                a.runs,
                a.late,
                a.missed,
                rt.p50,
                rt.p99,
                rt.p999,
                w.p99,
                w.p999,
                a.plant_alloc,
                a.controller_alloc,
                if label.starts_with("with ") {
                    format!("{} of {}", a.seen, a.runs * ticks_per_run)
                } else {
                    "—".into()
                }
            );
            rows.push(json!({ "arm": label, "runs": a.runs, "late_commands": a.late, "recorder_missed": a.missed,
                "round_trip_us": rt, "plant_wake_us": w, "allocations_per_tick_plant": a.plant_alloc,
                "allocations_per_tick_controller_max": a.controller_alloc, "ticks_seen_by_monitor": a.seen }));
        }
        let ratio = |f: fn(&Percentiles) -> f64, h: fn(&Arm) -> &LatencyHistogram| {
            let (a, b) = (f(&h(&arms[1]).percentiles()), f(&h(&arms[0]).percentiles()));
            if b > 0.0 {
                a / b
            } else {
                f64::NAN
            }
        };
        let rt_ratio = ratio(|p| p.p99, |a| &a.round_trip);
        let wake_ratio = ratio(|p| p.p99, |a| &a.plant_wake);
        println_unless_quiet!(
            self.common.quiet,
            "  with / without: round trip p99 {rt_ratio:.2}×, plant wake-up p99 {wake_ratio:.2}×"
        );
        let goal = self.goal(
            "a monitor makes the real-time processes allocate nothing",
            arms[1].plant_alloc == 0.0 && arms[1].controller_alloc == 0.0,
            format!("{} (plant), {} (controllers) allocations per tick", arms[1].plant_alloc, arms[1].controller_alloc),
        );
        self.save(
            "monitor",
            json!({ "seconds": seconds, "attach_after_s": attach.as_secs_f64(), "rows": rows,
                "ratio_round_trip_p99": rt_ratio, "ratio_plant_wake_p99": wake_ratio, "goal": goal }),
        );
        Ok(())
    }
}
