//! `cotransport report RUN_DIR [OTHER_RUN_DIR]`: from a run directory (simulated or real
//! time), the paper-style plots (load motion, paths, contact forces and angles), the timing
//! plots (latency distributions from `timing.hlog`, the budget breakdown from `timing.csv`) and
//! `report.md`, a markdown summary with the figures. With two run directories it also
//! compares them on the same axes (`compare.md` and `compare-*.png` in the first).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use cotransport_runtime::budget::{self, BudgetRule};
use cotransport_runtime::stats::read_interval_log;

use cotransport_record::plots::{self, Line, Panel, RunSeries, COLORS, INK};
use cotransport_record::summary::Summary;

/// What a report wrote.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The figures.
    pub figures: Vec<PathBuf>,
    /// The markdown file.
    pub markdown: PathBuf,
}

fn rel(dir: &Path, p: &Path) -> String {
    p.strip_prefix(dir).unwrap_or(p).display().to_string()
}

/// The report of one run directory.
pub fn report(dir: &Path) -> Result<Report> {
    let s = Summary::read_run_dir(dir)?;
    let mut figures = plots::run_figures(dir, &s.scenario)?;
    let mut md = String::new();
    let _ = writeln!(md, "# Run report: {}\n", s.scenario);
    let _ = writeln!(
        md,
        "{} robots, {} contact, {} law, {} mode; {} ticks of {} ms; {} late commands.\n",
        s.robots,
        s.contact_model,
        s.law,
        s.mode,
        s.ticks,
        s.period_s * 1e3,
        s.late_commands
    );
    if !s.ground_truth {
        let _ = writeln!(
            md,
            "The plant had no ground truth (hardware): the load's figures are unknown, the robots' own are \
             measured.\n"
        );
    }
    let _ = writeln!(md, "| figure of merit | value |\n|---|---:|");
    let mm = |v: f64| known(v, |v| format!("{:.2} mm", v * 1e3));
    let pose = s.final_load_pose;
    for (k, v) in [
        ("max tracking error", mm(s.max_tracking_error_m)),
        ("final tracking error", mm(s.final_tracking_error_m)),
        ("max deviation off the path", mm(s.max_path_deviation_m)),
        ("max contact angle", format!("{:.2}°", s.max_contact_angle_deg)),
        ("max force error", format!("{:.3} N", s.max_force_error_n)),
        ("max squeeze error", known(s.max_squeeze_error_n, |v| format!("{v:.3} N"))),
        ("final squeeze error", known(s.final_squeeze_error_n, |v| format!("{v:.1e} N"))),
        ("final load pose (θ, x, y)", known(pose[0], |_| format!("({:.4}, {:.4}, {:.4})", pose[0], pose[1], pose[2]))),
    ] {
        let _ = writeln!(md, "| {k} | {v} |");
    }
    timing_section(dir, &s, &mut md, &mut figures)?;
    incidents_and_faults(&s, &mut md);
    let _ = writeln!(md, "\n## Figures\n");
    for f in &figures {
        let _ = writeln!(md, "![{}]({})\n", rel(dir, f), rel(dir, f));
    }
    let markdown = dir.join("report.md");
    std::fs::write(&markdown, md).with_context(|| format!("writing {}", markdown.display()))?;
    Ok(Report { figures, markdown })
}

/// A real-time run's timing: the latency table and plot (`timing.hlog`) and the loop-timing
/// budget (`timing.csv`), appended to `md`; their figures to `figures`.
fn timing_section(dir: &Path, s: &Summary, md: &mut String, figures: &mut Vec<PathBuf>) -> Result<()> {
    if let Ok(text) = std::fs::read(dir.join("timing.hlog")) {
        let hs = read_interval_log(&text)?;
        let _ =
            writeln!(md, "\n## Timing\n\n| [µs] | p50 | p99 | p99.9 | max | count |\n|---|---:|---:|---:|---:|---:|");
        for (tag, h) in &hs {
            let p = h.percentiles();
            let _ =
                writeln!(md, "| {tag} | {:.1} | {:.1} | {:.1} | {:.1} | {} |", p.p50, p.p99, p.p999, p.max, p.count);
        }
        let pick: Vec<(&str, &cotransport_runtime::stats::LatencyHistogram)> = hs
            .iter()
            .filter(|(t, _)| ["plant_wake", "plant_compute", "round_trip", "controller_wake"].contains(&t.as_str()))
            .map(|(t, h)| (t.as_str(), h))
            .collect();
        let p = dir.join("latency.png");
        plots::percentile_plot(&p, &format!("{}: latency distributions", s.scenario), &pick)?;
        figures.push(p);
    }
    if dir.join("timing.csv").exists() {
        let mut ticks = cotransport_record::timing::read_tick_timing(dir)?;
        ticks.pop();
        let v = budget::check(&ticks, BudgetRule { budget_us: s.period_s * 1e6, quantile: 0.999, fail_on_late: false });
        let p = plots::budget_plot(&dir.join("budget.png"), &v)?;
        let _ = writeln!(
            md,
            "\nLoop-timing budget (deadline → last command, per tick): p99.9 {:.1} µs of {:.0} µs — {}.",
            v.critical_at_quantile_us,
            v.rule.budget_us,
            if v.pass { "within budget" } else { "over budget" }
        );
        figures.push(p);
    }
    Ok(())
}

/// The plant's stalls, the incidents and the faults' outcomes, appended to `md`.
fn incidents_and_faults(s: &Summary, md: &mut String) {
    let timing = s.timing.clone();
    if let Some(line) = timing.as_ref().and_then(cotransport_record::output::plant_stalls_line) {
        let _ = writeln!(md, "\nPlant stalls (ticks the machine delayed, never charged to a robot): {line}.");
    }
    if !s.incidents.is_empty() || timing.is_some() {
        let _ = writeln!(md, "\n## Incidents\n");
        if s.incidents.is_empty() {
            let _ = writeln!(md, "None: no robot in safe mode, no controller stall or restart, no plant stall.");
        } else {
            let _ = writeln!(md, "| incident | robot | first tick | last tick | duration |\n|---|---:|---:|---:|---:|");
            for i in &s.incidents {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.1} ms |",
                    i.kind.name(),
                    i.robot.map_or("—".into(), |r| r.to_string()),
                    i.first_tick,
                    i.last_tick,
                    i.duration_ms
                );
            }
        }
    }
    if let Some(faults) = &s.faults {
        let _ = writeln!(
            md,
            "\n## Faults\n\n| fault | robot | injected | detected | safe mode | recovered | restarts | peak tracking error | peak force error |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        let t = |v: Option<u64>| v.map_or("—".into(), |v| v.to_string());
        for f in faults {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.2} N |",
                f.kind,
                f.robot.map_or("—".into(), |r| r.to_string()),
                t(f.injected_tick),
                t(f.detected_tick),
                t(f.safe_tick),
                t(f.recovered_tick),
                f.restarts,
                known(f.peak_tracking_error_m, |v| format!("{:.1} mm", v * 1e3)),
                f.peak_force_error_n
            );
        }
    }
}

/// A figure as `show` writes it, or "unknown" when it is not a number (a load figure of a
/// run without ground truth, docs/RUNTIME.md "Your own hardware").
fn known(v: f64, show: impl Fn(f64) -> String) -> String {
    if v.is_nan() {
        "unknown".into()
    } else {
        show(v)
    }
}

/// Compares run `b` with run `a` on the same axes, into `a`.
pub fn compare(a: &Path, b: &Path) -> Result<Report> {
    let (sa, sb) = (Summary::read_run_dir(a)?, Summary::read_run_dir(b)?);
    let (ra, rb) = (RunSeries::read(a)?, RunSeries::read(b)?);
    let name_b = b.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "b".into());
    // The mode only when it tells the runs apart (titles stay within the figure's width).
    let label =
        |s: &Summary| if sa.mode == sb.mode { s.scenario.clone() } else { format!("{} ({})", s.scenario, s.mode) };
    let (la, lb) = (label(&sa), label(&sb));
    let pair = |col: &str| {
        vec![Line::solid(la.clone(), COLORS[0], ra.load_xy(col)), Line::solid(lb.clone(), COLORS[1], rb.load_xy(col))]
    };
    let mut figures = Vec::new();
    let p = a.join(format!("compare-{name_b}-motion.png"));
    let mut x = pair("x");
    x.push(Line::dashed("desired", INK, ra.load_xy("x_des")));
    let mut y = pair("y");
    y.push(Line::dashed("desired", INK, ra.load_xy("y_des")));
    plots::panels(
        &p,
        &format!("{la} vs {lb}: load motion"),
        "time [s]",
        &[Panel::new("x [m]", x), Panel::new("y [m]", y), Panel::new("off the path [m]", pair("path_deviation_m"))],
    )?;
    figures.push(p);
    let p = a.join(format!("compare-{name_b}-forces.png"));
    let force = |s: &RunSeries| s.robot_map(1, |g| (g("t_s"), g("f_x").hypot(g("f_y"))));
    let angle = |s: &RunSeries| s.robot_map(1, |g| (g("t_s"), g("contact_angle_deg")));
    plots::panels(
        &p,
        &format!("{la} vs {lb}: robot 1's contact force"),
        "time [s]",
        &[
            Panel::new(
                "‖f_1‖ [N]",
                vec![Line::solid(la.clone(), COLORS[0], force(&ra)), Line::solid(lb.clone(), COLORS[1], force(&rb))],
            ),
            Panel::new(
                "robot 1 angle from normal [deg]",
                vec![Line::solid(la.clone(), COLORS[0], angle(&ra)), Line::solid(lb.clone(), COLORS[1], angle(&rb))],
            ),
            Panel::new("‖f_s − f_sd‖ [N]", pair("squeeze_error_n")),
        ],
    )?;
    figures.push(p);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# {la} vs {lb}\n\n| figure of merit | {} | {} | ratio |\n|---|---:|---:|---:|",
        a.display(),
        b.display()
    );
    for (k, va, vb, unit, scale) in [
        ("max tracking error", sa.max_tracking_error_m, sb.max_tracking_error_m, "mm", 1e3),
        ("final tracking error", sa.final_tracking_error_m, sb.final_tracking_error_m, "mm", 1e3),
        ("max off the path", sa.max_path_deviation_m, sb.max_path_deviation_m, "mm", 1e3),
        ("max contact angle", sa.max_contact_angle_deg, sb.max_contact_angle_deg, "°", 1.0),
        ("max force error", sa.max_force_error_n, sb.max_force_error_n, "N", 1.0),
        ("final force error", sa.final_force_error_n, sb.final_force_error_n, "N", 1.0),
        ("late commands", sa.late_commands as f64, sb.late_commands as f64, "", 1.0),
    ] {
        let (va, vb) = (va * scale, vb * scale);
        if !(va.is_finite() && vb.is_finite()) {
            // A run without ground truth has no load figures.
            let shown = |v: f64| known(v, |v| format!("{v:.3} {unit}"));
            let _ = writeln!(md, "| {k} | {} | {} | — |", shown(va), shown(vb));
            continue;
        }
        // Counts print whole; a ratio to a value that prints as zero (round-off, e.g. 1e-16 mm
        // off the path) would be noise, so it is left out.
        let digits = if unit.is_empty() { 0 } else { 3 };
        let ratio = if va >= 0.5 * 10f64.powi(-digits) { format!("{:.2}×", vb / va) } else { "—".into() };
        let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
        let _ = writeln!(md, "| {k} | {va:.digits$}{unit} | {vb:.digits$}{unit} | {ratio} |", digits = digits as usize);
    }
    for f in &figures {
        let _ = writeln!(md, "\n![{}]({})", rel(a, f), rel(a, f));
    }
    let markdown = a.join(format!("compare-{name_b}.md"));
    std::fs::write(&markdown, md).with_context(|| format!("writing {}", markdown.display()))?;
    Ok(Report { figures, markdown })
}

/// `cotransport report`.
pub fn main(dirs: &[PathBuf], json: bool) -> Result<ExitCode> {
    let mut written = Vec::new();
    let r = report(&dirs[0])?;
    written.push(r.markdown.clone());
    written.extend(r.figures);
    if let Some(b) = dirs.get(1) {
        let c = compare(&dirs[0], b)?;
        written.push(c.markdown.clone());
        written.extend(c.figures);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&written)?);
    } else {
        for w in written {
            println!("{}", w.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
