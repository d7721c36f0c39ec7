//! N robots against the machine's floor at the same N: round trip, late commands, CPU load, ratios.

use super::*;

impl Bench {
    /// One floor run ([`crate::floor`]) of `n` bare controllers woken by
    /// `broadcast`, on the runtime's cores and priorities, in a `bench-peer floor` process
    /// (killed and reaped if the harness gives up on it; its region file removed if it left one).
    pub(super) fn floor(&self, broadcast: Broadcast, n: usize, ticks: u64) -> Result<FloorResult> {
        let cores: Vec<String> = default_controller_cores(n).iter().map(|c| c.to_string()).collect();
        let child = PeerChild(Some(self.peer(&[
            "floor".into(),
            "--broadcast".into(),
            broadcast.to_string(),
            "--robots".into(),
            n.to_string(),
            "--ticks".into(),
            ticks.to_string(),
            "--plant-core".into(),
            default_core().to_string(),
            "--controller-cores".into(),
            cores.join(","),
        ])?));
        let pid = child.id();
        let out = child.output(&format!("floor ({broadcast}, {n} robots)"));
        for f in crate::floor::leftovers(pid) {
            let _ = std::fs::remove_file(f);
        }
        FloorResult::from_json(out?.trim()).with_context(|| format!("the floor's result ({broadcast}, {n} robots)"))
    }

    /// The paper's trapezoid under the centralized law, written into the bench directory.
    fn centralized_trapezoid(&self) -> Result<PathBuf> {
        let file = self.dir.join("centralized.toml");
        let trapezoid = cotransport_scenario::builtin::get("paper-trapezoid").context("the shipped trapezoid")?;
        let central_text = trapezoid.replacen("law = \"decentralized\"", "law = \"centralized\"", 1);
        anyhow::ensure!(central_text != trapezoid, "the shipped trapezoid no longer says law = \"decentralized\"");
        std::fs::write(&file, central_text).with_context(|| format!("writing {}", file.display()))?;
        Ok(file)
    }

    /// The centralized baseline at `n` robots for `secs`: its scheme's figures, or its error
    /// (then also a failed goal).
    fn centralized_run(&mut self, file: &Path, n: usize, secs: f64) -> Value {
        let central = self.rt_run(
            &format!("scale-{n}-centralized"),
            &[file.display().to_string(), "--robots".into(), n.to_string(), "--duration".into(), secs.to_string()],
        );
        match central {
            Ok(r) => scheme_json("centralized", &r),
            Err(e) => {
                self.failed_goals.push(format!("scale: the {n}-robot centralized run: {e:#}"));
                json!({ "scheme": "centralized", "error": format!("{e:#}") })
            }
        }
    }

    pub(super) fn scale(&mut self) -> Result<()> {
        let secs = self.seconds(3.0, 10.0);
        let ticks = (secs * 1000.0) as u64;
        let ns: &[usize] = &[3, 8, 16, 32, 64, 128];
        let compared: &[(usize, Broadcast)] =
            &[(3, Broadcast::Eventfd), (3, Broadcast::Iceoryx2), (64, Broadcast::Eventfd), (64, Broadcast::Iceoryx2)];
        // The centralized baseline (one process wired to every robot) beside the decentralized
        // runtime, up to 64 robots: the paper's argument for decentralization in real time.
        let centralized_ns: &[usize] = &[3, 8, 16, 32, 64];
        let centralized_file = self.centralized_trapezoid()?;
        println_unless_quiet!(self.common.quiet);
        let pb = self.bar((2 * ns.len() + compared.len() + centralized_ns.len()) as u64, "scale");
        let mut table = Vec::new();
        let mut schemes = Vec::new();
        let mut floors: Vec<(usize, Broadcast, FloorResult)> = Vec::new();
        for &n in ns {
            pb.set_message(format!("scale: the floor, {n} bare processes (futex)"));
            let floor = self.floor(Broadcast::Futex, n, ticks)?;
            pb.inc(1);
            pb.set_message(format!("scale: {n} robots"));
            let before = cpu_times();
            let run = self.rt_run(
                &format!("scale-{n}"),
                &["paper-trapezoid".into(), "--robots".into(), n.to_string(), "--duration".into(), secs.to_string()],
            );
            let load = cpu_load(&before, &cpu_times());
            let decentralized = run.as_ref().ok().map(|r| scheme_json("decentralized", r));
            let row = scale_row(n, run, &floor, load);
            if let Some(e) = row["error"].as_str() {
                self.failed_goals.push(format!("scale: the {n}-robot run: {e}"));
            }
            table.push(row);
            floors.push((n, Broadcast::Futex, floor));
            pb.inc(1);
            if centralized_ns.contains(&n) {
                pb.set_message(format!("scale: {n} robots, the centralized baseline"));
                let central = self.centralized_run(&centralized_file, n, secs);
                schemes.push(json!({ "robots": n, "decentralized": decentralized, "centralized": central }));
                pb.inc(1);
            }
        }
        for &(n, b) in compared {
            pb.set_message(format!("scale: the floor, {n} bare processes ({b})"));
            let r = self.floor(b, n, ticks)?;
            floors.push((n, b, r));
            pb.inc(1);
        }
        pb.finish_and_clear();
        let q = self.common.quiet;
        print_scale_runtime(secs, &table, q);
        print_scale_floor(secs, &table, q);
        print_broadcasts(&floors, q);
        print_schemes(secs, &schemes, q);
        let broadcasts: Vec<Value> = floors.iter().map(|(n, b, r)| floor_json(*n, *b, r)).collect();
        let goals = self.scale_goals(&table);
        let named: Vec<(String, &LatencyHistogram)> = floors
            .iter()
            .flat_map(|(n, b, r)| {
                [
                    (format!("floor {b} N={n} per reply"), &r.per_reply),
                    (format!("floor {b} N={n} last reply"), &r.last_reply),
                ]
            })
            .collect();
        self.hlog("scale", secs, &named.iter().map(|(n, h)| (n.as_str(), *h)).collect::<Vec<_>>())?;
        self.save(
            "scale",
            json!({ "seconds": secs, "rows": table, "broadcasts": broadcasts, "schemes": schemes, "goals": goals }),
        );
        Ok(())
    }

    /// The goals at the domain's limit, 128 robots: the runtime's late rate ≤ 1.5 × the
    /// floor's in the same run (the floor itself misses replies there), its own slip ≤ 0.1 % of
    /// the run, every tick recorded.
    fn scale_goals_at_the_limit(&mut self, r: &Value) -> Vec<Value> {
        let (late, floor_late) = (r["late_rate"].as_f64(), r["floor"]["late_rate"].as_f64());
        let what = "128 robots: late rate ≤ 1.5 × the floor's";
        let late_goal = match (late, floor_late) {
            (Some(a), Some(b)) => self.goal(
                what,
                a <= 1.5 * b,
                format!("{a:.2e} vs {b:.2e}{}", if b > 0.0 { format!(" ({:.2}×)", a / b) } else { String::new() }),
            ),
            _ => self.goal(what, false, format!("runtime {late:?}, floor {floor_late:?} (missing)")),
        };
        let what = "128 robots: the plant's own slip ≤ 0.1 % of the run";
        let slip_goal = match r["slip_own_fraction"].as_f64() {
            Some(x) => self.goal(what, x <= 1e-3, format!("{:.4} %", x * 100.0)),
            None => self.goal(what, false, "no slip figure (missing)".into()),
        };
        let what = "128 robots: every tick recorded";
        let recorded_goal = match r["ticks_missed"].as_u64() {
            Some(m) => self.goal(what, m == 0, format!("{m} ticks missed")),
            None => self.goal(what, false, "no recorder figure (missing)".into()),
        };
        vec![late_goal, slip_goal, recorded_goal]
    }

    /// The scale goals: the runtime against the floor measured in the same run.
    pub(super) fn scale_goals(&mut self, table: &[Value]) -> Vec<Value> {
        let row = |n: usize| table.iter().find(|r| r["robots"] == n).cloned().unwrap_or(Value::Null);
        let (r64, r3) = (row(64), row(3));
        let f = |r: &Value, path: &[&str]| path.iter().fold(r, |v, k| &v[*k]).as_f64();
        let mut goals = Vec::new();
        let plant50 = f(&r64, &["plant_compute_us", "p50"]);
        let rtf = f(&r64, &["real_time_factor"]);
        println_unless_quiet!(
            self.common.quiet,
            "\n  64 robots: plant tick (compute) p50 {}, real-time factor {}",
            plant50.map_or("—".into(), |x| format!("{x:.1} µs")),
            rtf.map_or("— (not in the summary)".into(), |x| format!("{x:.4}"))
        );
        let late64 = f(&r64, &["late_rate"]);
        goals.push(match (late64, rtf) {
            (Some(l), Some(x)) => self.goal(
                "64 robots: late rate ≤ 1e-4 at real-time factor 1.000",
                l <= 1e-4 && format!("{x:.3}") == "1.000",
                format!("late rate {l:.2e}, real-time factor {x:.4}"),
            ),
            _ => self.goal(
                "64 robots: late rate ≤ 1e-4 at real-time factor 1.000",
                false,
                format!("late rate {late64:?}, real-time factor {rtf:?} (missing)"),
            ),
        });
        for (n, r) in [(3, &r3), (64, &r64)] {
            let against = [
                ("round trip", ["round_trip_us", "p99"], "per-reply", ["floor", "per_reply_us", "p99"]),
                (
                    "critical path (deadline → last command)",
                    ["critical_path_us", "p99"],
                    "last-reply",
                    ["floor", "last_reply_us", "p99"],
                ),
            ];
            for (ours, ours_at, theirs, theirs_at) in against {
                let (a, b) = (f(r, &ours_at), f(r, &theirs_at));
                let what = format!("{n} robots: {ours} p99 ≤ 1.2 × the floor's {theirs} p99");
                goals.push(match (a, b) {
                    (Some(a), Some(b)) if b > 0.0 => {
                        self.goal(&what, a <= 1.2 * b, format!("{a:.1} µs vs {b:.1} µs ({:.2}×)", a / b))
                    }
                    _ => self.goal(&what, false, format!("runtime {a:?} µs, floor {b:?} µs (missing)")),
                });
            }
            // The floor's last reply counts from its publish, after its wake-up: the same span
            // of the runtime's, said beside the goal (not a goal of its own).
            if let (Some(a), Some(b)) =
                (f(r, &["publish_to_last_command_us", "p99"]), f(r, &["floor", "last_reply_us", "p99"]))
            {
                println_unless_quiet!(
                    self.common.quiet,
                    "  {n} robots: from the samples' publish to the last command p99 {a:.1} µs ({:.2}× the floor's last reply)",
                    a / b.max(f64::MIN_POSITIVE)
                );
            }
        }
        goals.extend(self.scale_goals_at_the_limit(&row(128)));
        goals.push(match plant50 {
            Some(p) => self.goal("64 robots: plant tick p50 ≤ 100 µs", p <= 100.0, format!("{p:.1} µs")),
            None => self.goal("64 robots: plant tick p50 ≤ 100 µs", false, "no 64-robot run".into()),
        });
        goals
    }
}

/// A floor run's figures as JSON (histograms as percentiles, µs).
fn floor_json(n: usize, b: Broadcast, r: &FloorResult) -> Value {
    json!({
        "robots": n, "broadcast": b.to_string(), "ticks": r.ticks,
        "per_reply_us": r.per_reply.percentiles(), "last_reply_us": r.last_reply.percentiles(),
        "plant_wake_us": r.plant_wake.percentiles(), "broadcast_cost_us": r.broadcast_cost.percentiles(),
        "late": r.late, "missing": r.missing, "missing_after_stall": r.missing_after_stall,
        "replies": r.replies_expected, "late_rate": r.late_rate(), "missing_rate": r.missing_rate(),
        "incomplete_ticks": r.incomplete_ticks, "overruns": r.overruns, "slips": r.slips,
        "core_stalls": r.core_stalls, "longest_core_stall_us": r.longest_core_stall_ns as f64 / 1e3,
        "misrouted": r.misrouted,
        "wake_errors": r.wake_errors, "allocations_in_loop": r.allocations_in_loop,
        "plant_rt_granted": r.granted.fifo && r.granted.pinned && r.granted.locked,
        "controllers_rt_complete": r.controllers_rt_complete, "region_bytes": r.region_bytes,
    })
}

/// One row of `bench scale`: the runtime's run at `n` robots (or why it failed), the floor at
/// the same `n`, and the ratios between them.
fn scale_row(n: usize, run: Result<RtRun>, floor: &FloorResult, load: Vec<f64>) -> Value {
    let mut row = json!({ "robots": n, "floor": floor_json(n, Broadcast::Futex, floor),
        "controller_cores": default_controller_cores(n), "cpu_load_per_core": load });
    let timing = run.and_then(|run| Ok((run.timing()?, run)));
    let (t, run) = match timing {
        Ok(x) => x,
        Err(e) => {
            row["error"] = json!(format!("{e:#}"));
            return row;
        }
    };
    let commands = t.round_trip_us.count + run.summary.late_commands;
    let (fp, rp) = (floor.per_reply.percentiles(), &t.round_trip_us);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    row["round_trip_us"] = json!(t.round_trip_us);
    row["plant_compute_us"] = json!(t.plant_compute_us);
    row["plant_wake_latency_us"] = json!(t.plant_wake_latency_us);
    row["late_commands"] = json!(run.summary.late_commands);
    row["commands"] = json!(commands);
    row["late_rate"] = json!(run.summary.late_commands as f64 / commands.max(1) as f64);
    row["overruns"] = json!(t.overruns);
    row["allocations_per_tick"] = json!(t.allocations_per_tick);
    row["real_time_factor"] = json!(t.real_time_factor);
    row["ratio_to_floor"] = json!({ "p50": ratio(rp.p50, fp.p50), "p99": ratio(rp.p99, fp.p99) });
    let ticks = run.summary.ticks.max(1) as f64;
    row["slip_own_fraction"] = json!(t.slip_own_ms.map(|ms| ms / (ticks * run.summary.period_s * 1e3)));
    row["ticks_missed"] = json!(run.summary.recorder.as_ref().map(|r| r.missed));
    match critical_paths(&run.dir) {
        Ok((critical, from_publish)) => {
            row["critical_path_us"] = json!(critical);
            row["publish_to_last_command_us"] = json!(from_publish);
        }
        Err(e) => row["critical_path_error"] = json!(format!("{e:#}")),
    }
    row["run"] = json!(run.dir);
    row
}

/// Per tick of a run (its `timing.csv`, the last tick left out as `bench budget` does: its
/// commands are the run's end): the critical path, deadline → the tick's last command
/// (docs/RUNTIME.md, "Timing contract"), and the same from the start of the samples' publish
/// (the floor's own start: it has no wake-up of its own in its last reply).
fn critical_paths(dir: &Path) -> Result<(Percentiles, Percentiles)> {
    let mut ticks = cotransport_record::timing::read_tick_timing(dir)?;
    ticks.pop();
    let (mut critical, mut from_publish) = (LatencyHistogram::new(), LatencyHistogram::new());
    for t in ticks.iter().filter(|t| t.late == 0) {
        critical.record_ns(t.critical_ns());
        from_publish.record_ns(t.critical_ns() - t.wake_ns - t.before_publish_ns);
    }
    Ok((critical.percentiles(), from_publish.percentiles()))
}

fn print_scale_runtime(secs: f64, table: &[Value], quiet: bool) {
    println_unless_quiet!(quiet, "scale: the runtime, {secs} s per run, default placement");
    println_unless_quiet!(
        quiet,
        "  {:>6} {:>10} {:>10} {:>10} {:>10} {:>14} {:>10} {:>14} {:>16}",
        "robots",
        "rt p50 µs",
        "rt p99",
        "rt p99.9",
        "rt max",
        "late / total",
        "overruns",
        "plant p99 µs",
        "CPU per core %"
    );
    for r in table {
        let load: Vec<String> = r["cpu_load_per_core"]
            .as_array()
            .map(|a| a.iter().map(|v| format!("{:.0}", v.as_f64().unwrap_or(0.0) * 100.0)).collect())
            .unwrap_or_default();
        if let Some(e) = r["error"].as_str() {
            println_unless_quiet!(quiet, "  {:>6} run failed: {e}", r["robots"].as_u64().unwrap_or(0));
            continue;
        }
        let p = &r["round_trip_us"];
        let g = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        println_unless_quiet!(
            quiet,
            "  {:>6} {:10.1} {:10.1} {:10.1} {:10.1} {:>14} {:>10} {:14.1} {:>16}",
            r["robots"].as_u64().unwrap_or(0),
            g(&p["p50"]),
            g(&p["p99"]),
            g(&p["p999"]),
            g(&p["max"]),
            format!("{} / {}", r["late_commands"], r["commands"]),
            r["overruns"].as_u64().unwrap_or(0),
            g(&r["plant_compute_us"]["p99"]),
            load.join(" ")
        );
    }
}

/// One scheme's run in `bench scale`'s comparison: round trip, late rate, figures of merit.
fn scheme_json(scheme: &str, run: &RtRun) -> Value {
    let s = &run.summary;
    let rt = run.timing().ok().map(|t| t.round_trip_us);
    let commands = rt.as_ref().map_or(0, |r| r.count) + s.late_commands;
    json!({ "scheme": scheme, "round_trip_us": rt, "late_commands": s.late_commands,
        "late_rate": s.late_commands as f64 / commands.max(1) as f64,
        "max_force_error_n": s.max_force_error_n, "max_tracking_error_m": s.max_tracking_error_m,
        "max_contact_angle_deg": s.max_contact_angle_deg, "run": run.dir })
}

fn print_schemes(secs: f64, schemes: &[Value], quiet: bool) {
    println_unless_quiet!(quiet, "\nscale: decentralized (one process per robot) against centralized (one process, every robot), {secs} s per run");
    println_unless_quiet!(
        quiet,
        "  {:>6} {:>14} {:>12} {:>12} {:>14} {:>12} {:>12}",
        "robots",
        "decentral p99",
        "late rate",
        "force err N",
        "central p99",
        "late rate",
        "force err N"
    );
    let cell = |v: &Value| -> [String; 3] {
        if v.is_null() || v.get("error").is_some() {
            return ["failed".into(), "—".into(), "—".into()];
        }
        [
            v["round_trip_us"]["p99"].as_f64().map_or("—".into(), |x| format!("{x:.1} µs")),
            v["late_rate"].as_f64().map_or("—".into(), |x| format!("{x:.1e}")),
            v["max_force_error_n"].as_f64().map_or("—".into(), |x| format!("{x:.3}")),
        ]
    };
    for s in schemes {
        let ([d1, d2, d3], [c1, c2, c3]) = (cell(&s["decentralized"]), cell(&s["centralized"]));
        let n = s["robots"].as_u64().unwrap_or(0);
        println_unless_quiet!(quiet, "  {n:>6} {d1:>14} {d2:>12} {d3:>12} {c1:>14} {c2:>12} {c3:>12}");
    }
}

fn print_scale_floor(secs: f64, table: &[Value], quiet: bool) {
    println_unless_quiet!(
        quiet,
        "\nscale: the machine's floor (bare plant FIFO 80 + N bare controllers FIFO 79, same cores, one futex broadcast a tick, {secs} s) and the runtime as ratios to it"
    );
    println_unless_quiet!(
        quiet,
        "  {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11} {:>11} {:>9} {:>9} {:>7} {:>7} {:>11}",
        "robots",
        "floor p50",
        "p99",
        "p99.9",
        "last p50",
        "last p99",
        "floor late",
        "floor miss",
        "rt p50",
        "rt p99",
        "×p50",
        "×p99",
        "rt late"
    );
    let g = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    for r in table {
        let (f, l) = (&r["floor"]["per_reply_us"], &r["floor"]["last_reply_us"]);
        let failed = r["error"].is_string();
        let rt = |k: &str, w: usize| {
            if failed {
                format!("{:>w$}", "—")
            } else {
                format!("{:w$.1}", g(&r["round_trip_us"][k]))
            }
        };
        let x =
            |k: &str| if failed { format!("{:>7}", "—") } else { format!("{:6.2}×", g(&r["ratio_to_floor"][k])) };
        println_unless_quiet!(
            quiet,
            "  {:>6} {:9.1} {:9.1} {:9.1} {:9.1} {:9.1} {:>11} {:>11} {} {} {} {} {:>11}",
            r["robots"].as_u64().unwrap_or(0),
            g(&f["p50"]),
            g(&f["p99"]),
            g(&f["p999"]),
            g(&l["p50"]),
            g(&l["p99"]),
            format!("{:.1e}", g(&r["floor"]["late_rate"])),
            format!("{:.1e}", g(&r["floor"]["missing_rate"])),
            rt("p50", 9),
            rt("p99", 9),
            x("p50"),
            x("p99"),
            if failed { "—".to_string() } else { format!("{:.1e}", g(&r["late_rate"])) }
        );
    }
    println_unless_quiet!(
        quiet,
        "  [µs] floor: per reply = reply stamp − broadcast stamp; last = slowest reply of each tick"
    );
    println_unless_quiet!(quiet, "  floor late = replies missing at the next tick though their core was not seen stalled (the runtime's rule) / replies; miss = all missing / replies");
    println_unless_quiet!(quiet, "  rt: state publish → command send (all robots); ×: rt ÷ floor per reply at the same N; rt late = late commands / commands");
}

fn print_broadcasts(floors: &[(usize, Broadcast, FloorResult)], quiet: bool) {
    println_unless_quiet!(
        quiet,
        "\nscale: broadcasts compared in the same harness (bare processes, same cores and priorities)"
    );
    println_unless_quiet!(
        quiet,
        "  {:>6} {:9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>20}",
        "robots",
        "broadcast",
        "reply p50",
        "p99",
        "p99.9",
        "last p50",
        "last p99",
        "wake p50",
        "wake p99",
        "late (miss) / replies"
    );
    let mut ns: Vec<usize> = floors.iter().filter(|(_, b, _)| *b != Broadcast::Futex).map(|(n, _, _)| *n).collect();
    ns.dedup();
    for n in ns {
        for (_, b, r) in floors.iter().filter(|(m, _, _)| *m == n) {
            let (p, l, w) = (r.per_reply.percentiles(), r.last_reply.percentiles(), r.broadcast_cost.percentiles());
            println_unless_quiet!(
                quiet,
                "  {:>6} {:9} {:9.1} {:9.1} {:9.1} {:9.1} {:9.1} {:10.1} {:10.1} {:>20}",
                n,
                b.to_string(),
                p.p50,
                p.p99,
                p.p999,
                l.p50,
                l.p99,
                w.p50,
                w.p99,
                format!("{} ({}) / {}", r.late, r.missing, r.replies_expected)
            );
        }
        let lowest = |q: fn(&Percentiles) -> f64| {
            floors
                .iter()
                .filter(|(m, _, _)| *m == n)
                .min_by(|a, b| q(&a.2.last_reply.percentiles()).total_cmp(&q(&b.2.last_reply.percentiles())))
                .map_or("—".to_string(), |(_, b, _)| b.to_string())
        };
        println_unless_quiet!(
            quiet,
            "  {:>6} lowest last reply in this run: p50 {}, p99 {} (one run each: differences of a few µs are noise)",
            n,
            lowest(|p| p.p50),
            lowest(|p| p.p99)
        );
    }
    println_unless_quiet!(
        quiet,
        "  [µs] wake = what the broadcast costs the plant per tick (stamp → the wake call(s) returned)"
    );
}

/// Per-core `(busy, total)` jiffies from /proc/stat.
fn cpu_times() -> Vec<(u64, u64)> {
    std::fs::read_to_string("/proc/stat")
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .map(|l| {
            let v: Vec<u64> = l.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
            let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
            let total: u64 = v.iter().sum();
            (total - idle, total)
        })
        .collect()
}

/// Busy fraction of each core between two readings.
fn cpu_load(a: &[(u64, u64)], b: &[(u64, u64)]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| (y.0 - x.0) as f64 / (y.1 - x.1).max(1) as f64).collect()
}
