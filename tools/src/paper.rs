//! `cotransport paper`: every paper case through the simulator, its figures (analogues of
//! Figs. 2–12 and 15, and overlays for the asynchronous cases), the baselines side by side, and
//! a results table in markdown and JSON.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use cotransport_controllers::Trajectory;
use serde::Serialize;

use cotransport_record::plots::{self, Line, Panel, RunSeries, COLORS, INK};
use cotransport_record::summary::{RunRecorder, Summary};
use cotransport_run::progress;
use cotransport_scenario::scenario::LawKind;
use cotransport_scenario::Scenario;
use cotransport_sim::identify::{identify, IdentifyReport};
use cotransport_sim::Simulator;

/// The cases the paper shows, in its order.
pub const CASES: &[&str] = &[
    "paper-trapezoid",
    "paper-circle",
    "paper-trapezoid-async-0.4",
    "paper-trapezoid-async-1.0",
    "paper-circle-async-0.4",
    "paper-circle-async-1.0",
    "dual-arm",
    "dual-arm-async",
];

/// One baseline comparison row.
#[derive(Clone, Debug, Serialize)]
pub struct BaselineRow {
    /// Control scheme.
    pub law: String,
    /// Duration of the trapezoid move [s].
    pub move_s: f64,
    /// The run's summary.
    pub summary: Summary,
}

/// Everything `cotransport paper` measured.
#[derive(Clone, Debug, Serialize)]
pub struct PaperResults {
    /// Per case.
    pub cases: Vec<Summary>,
    /// Identification of the three-robot point grasp (Figs. 2, 3).
    pub identify: IdentifyReport,
    /// Identification of the rigid grasp.
    pub identify_rigid: IdentifyReport,
    /// Identification of the dual arm (Fig. 15).
    pub identify_dual_arm: IdentifyReport,
    /// Decentralized vs centralized vs leader/follower at three speeds.
    pub baselines: Vec<BaselineRow>,
}

/// Runs `s` through the simulator into `dir` and returns its summary.
pub fn simulate_into(s: &Scenario, dir: &Path) -> Result<Summary> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(dir.join("scenario.toml"), &s.text)?;
    let mut rec = RunRecorder::new(s, "sim", Some(dir))?;
    Simulator::new(s).run(&mut rec);
    let summary = rec.finish()?;
    cotransport_record::output::write_summary(dir, None, &summary)?;
    Ok(summary)
}

fn overlay(
    out: &Path,
    file: &str,
    title: &str,
    runs: &[(&str, &Path)],
    panels_of: &dyn Fn(&RunSeries, usize, &str) -> Vec<Line>,
    labels: &[&str],
) -> Result<PathBuf> {
    let series: Vec<RunSeries> = runs.iter().map(|(_, d)| RunSeries::read(d)).collect::<Result<_, _>>()?;
    let mut panels = Vec::new();
    for (p, y) in labels.iter().enumerate() {
        let mut lines = Vec::new();
        for (j, (name, _)) in runs.iter().enumerate() {
            let mut ls = panels_of(&series[j], p, name);
            for l in &mut ls {
                if !l.dashed {
                    l.color = COLORS[j % COLORS.len()];
                }
            }
            lines.extend(ls);
        }
        panels.push(Panel::new(*y, lines));
    }
    let path = out.join(file);
    plots::panels(&path, title, "time [s]", &panels)?;
    Ok(path)
}

/// The identifications `cotransport paper` makes: scenario and figure prefix.
const IDENTIFICATIONS: &[(&str, &str)] =
    &[("identify", "fig02_03"), ("identify-rigid", "rigid"), ("dual-arm", "fig15_dual_arm")];

/// The baselines' move durations [s], each under every scheme.
const BASELINE_MOVES_S: [f64; 3] = [2.0, 1.0, 0.5];

/// The baselines' schemes.
const BASELINE_LAWS: [LawKind; 3] = [LawKind::Decentralized, LawKind::Centralized, LawKind::LeaderFollower];

/// Runs every case into `out` and writes `results.md` and `results.json` there; with `quiet`
/// nothing is printed (and no progress bar is drawn).
pub fn reproduce(out: &Path, quiet: bool) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // One step per simulated case, identification and baseline run.
    let steps = CASES.len() + IDENTIFICATIONS.len() + BASELINE_LAWS.len() * BASELINE_MOVES_S.len();
    let pb = progress::bar(steps as u64, "paper", progress::wanted(quiet, false));
    let say = |line: String| {
        if !quiet {
            pb.suspend(|| println!("{line}"));
        }
    };
    let cases = simulate_cases(out, &pb, &say)?;
    numbered_figures(out)?;
    // The asynchronous start as a curve: robot 1's offset from 0 to 1 s, the paper's two
    // cases (0.4 s and 1.0 s, run above) marked on it.
    pb.set_message("paper: asynchronous start, 0 to 1 s");
    async_start_curve(out, &cases)?;

    let ids = identifications(out, &pb, &say)?;
    let baselines = baseline_runs(out, &pb)?;
    let ids: [IdentifyReport; 3] = ids.try_into().expect("three identifications");
    let [identify, identify_rigid, identify_dual_arm] = ids;
    let results = PaperResults { cases, identify, identify_rigid, identify_dual_arm, baselines };
    std::fs::write(out.join("results.json"), serde_json::to_string_pretty(&results)? + "\n")?;
    let md = results_markdown(&results);
    std::fs::write(out.join("results.md"), &md)?;
    pb.finish_and_clear();
    if !quiet {
        println!("\n{md}");
        println!("figures and run directories in {}", out.display());
    }
    Ok(())
}

/// Every case of [`CASES`] simulated into `out/<case>`, with its figures; their summaries.
fn simulate_cases(out: &Path, pb: &progress::ProgressBar, say: &dyn Fn(String)) -> Result<Vec<Summary>> {
    let mut cases = Vec::new();
    for name in CASES {
        pb.set_message(format!("paper: {name}"));
        let s = Scenario::load(name)?;
        let dir = out.join(name);
        let summary = simulate_into(&s, &dir)?;
        plots::run_figures(&dir, name)?;
        pb.inc(1);
        say(format!(
            "{name:28} max tracking {:7.2} mm  path {:6.2} mm  angle {:6.2}°  force err {:6.3} N  final squeeze err {:.1e} N",
            summary.max_tracking_error_m * 1e3,
            summary.max_path_deviation_m * 1e3,
            summary.max_contact_angle_deg,
            summary.max_force_error_n,
            summary.final_squeeze_error_n
        ));
        cases.push(summary);
    }
    Ok(cases)
}

/// The paper's figures in its numbering (Figs. 4–12), from the cases' run directories.
fn numbered_figures(out: &Path) -> Result<()> {
    // The figures in the paper's numbering.
    let copy = |from: &str, file: &str, to: &str| -> Result<()> {
        std::fs::copy(out.join(from).join(file), out.join(to))
            .map(|_| ())
            .with_context(|| format!("copying {from}/{file}"))
    };
    copy("paper-trapezoid", "motion.png", "fig04_trapezoid_motion.png")?;
    copy("paper-trapezoid", "path.png", "fig05_trapezoid_path.png")?;
    copy("paper-trapezoid", "forces.png", "fig06_trapezoid_forces.png")?;
    copy("paper-circle", "motion.png", "fig07_circle_motion.png")?;
    copy("paper-circle", "path.png", "fig08_circle_path.png")?;
    copy("paper-circle", "forces.png", "fig09_circle_forces.png")?;

    let d = |n: &str| out.join(n);
    let (t0, t4, t10) = (d("paper-trapezoid"), d("paper-trapezoid-async-0.4"), d("paper-trapezoid-async-1.0"));
    let trap = [("synchronized", t0.as_path()), ("robot 1 +0.4 s", t4.as_path()), ("robot 1 +1.0 s", t10.as_path())];
    let motion = |s: &RunSeries, p: usize, name: &str| -> Vec<Line> {
        let (col, des) = [("x", "x_des"), ("y", "y_des"), ("path_deviation_m", "")][p];
        let mut v = vec![Line::solid(name, INK, s.load_xy(col))];
        if !des.is_empty() && name == "synchronized" {
            v.push(Line::dashed("desired", INK, s.load_xy(des)));
        }
        v
    };
    overlay(
        out,
        "fig10_trapezoid_async.png",
        "Trapezoid, robot 1's clock ahead (Fig. 10)",
        &trap,
        &motion,
        &["x [m]", "y [m]", "off the path [m]"],
    )?;
    let (c0, c4, c10) = (d("paper-circle"), d("paper-circle-async-0.4"), d("paper-circle-async-1.0"));
    let circ = [("synchronized", c0.as_path()), ("robot 1 +0.4 s", c4.as_path()), ("robot 1 +1.0 s", c10.as_path())];
    overlay(
        out,
        "fig11_circle_async.png",
        "Circle, robot 1's clock ahead (Fig. 11)",
        &circ,
        &motion,
        &["x [m]", "y [m]", "off the path [m]"],
    )?;
    let forces = |s: &RunSeries, p: usize, name: &str| -> Vec<Line> {
        let pts = if p == 0 {
            s.robot_map(1, |g| (g("t_s"), g("f_x").hypot(g("f_y"))))
        } else {
            s.robot_map(1, |g| (g("t_s"), g("contact_angle_deg")))
        };
        vec![Line::solid(name, INK, pts)]
    };
    overlay(
        out,
        "fig12_circle_async_forces.png",
        "Circle, robot 1's contact force with its clock ahead (Fig. 12)",
        &circ,
        &forces,
        &["‖f_1‖ [N]", "robot 1 angle from normal [deg]"],
    )?;

    Ok(())
}

/// The squeeze-subspace identifications (Figs. 2, 3, 15) into `out/identify-<name>`.
fn identifications(out: &Path, pb: &progress::ProgressBar, say: &dyn Fn(String)) -> Result<Vec<IdentifyReport>> {
    // Identification (Figs. 2, 3, 15).
    let mut ids = Vec::new();
    for &(name, prefix) in IDENTIFICATIONS {
        pb.set_message(format!("paper: identify {name}"));
        let s = Scenario::load(name)?;
        let report = identify(&s, &mut |_, _| {})?;
        let dir = out.join(format!("identify-{name}"));
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("identify.json"), serde_json::to_string_pretty(&report)? + "\n")?;
        for f in plots::identify_figures(&dir, &report, s.robots[0].body.attach_m.norm())? {
            let file = f.file_name().unwrap().to_string_lossy().into_owned();
            std::fs::copy(&f, out.join(format!("{prefix}_{file}")))?;
        }
        pb.inc(1);
        say(format!(
            "identify {name:19} {} of {} directions found, principal angle {:.3}°, singular values {}",
            report.squeeze_dim,
            report.expected_dim,
            report.principal_angle_deg,
            report.singular_values.last().unwrap().iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>().join(" ")
        ));
        ids.push(report);
    }

    Ok(ids)
}

/// The baselines: the same move at three speeds under each scheme, into `out/baselines`.
fn baseline_runs(out: &Path, pb: &progress::ProgressBar) -> Result<Vec<BaselineRow>> {
    // Baselines: the same move at three speeds under each scheme.
    let mut baselines = Vec::new();
    for law in BASELINE_LAWS {
        for move_s in BASELINE_MOVES_S {
            let mut s = Scenario::load("paper-trapezoid")?;
            s.law = law;
            if let Trajectory::Trapezoid { duration_s, accel_s, .. } = &mut s.trajectory {
                *duration_s = move_s;
                *accel_s = move_s / 4.0;
            }
            s.name = format!("baseline-{}-{move_s}s", law.name());
            pb.set_message(format!("paper: {}", s.name));
            let summary = simulate_into(&s, &out.join("baselines").join(&s.name))?;
            pb.inc(1);
            baselines.push(BaselineRow { law: law.name().into(), move_s, summary });
        }
    }

    Ok(baselines)
}

/// Robot 1's clock offsets of the asynchronous-start curve [s].
pub const ASYNC_OFFSETS: &str = "0:1:0.05";

/// `async_start.png`: max force error and max contact angle against robot 1's clock offset,
/// trapezoid and circle (a sweep of `skew.1.offset_s`), with the paper's asynchronous cases
/// (Figs. 10–12) drawn as large dots on the curves.
fn async_start_curve(out: &Path, cases: &[Summary]) -> Result<PathBuf> {
    let axis = crate::sweep::parse_set(&format!("skew.1.offset_s={ASYNC_OFFSETS}"))?;
    let xs: Vec<f64> = axis.values.iter().filter_map(|v| v.as_f64()).collect();
    let mut force = Vec::new();
    let mut angle = Vec::new();
    for (k, (base, label)) in [("paper-trapezoid", "trapezoid"), ("paper-circle", "circle")].into_iter().enumerate() {
        let rows = crate::sweep::rows(&Scenario::load(base)?, std::slice::from_ref(&axis), None)?;
        let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
        let outcomes = crate::sweep::simulate_all(&rows, jobs, &|| {});
        let figure = |key: &str| -> Result<Vec<(f64, f64)>> {
            xs.iter()
                .zip(&outcomes)
                .map(|(&x, o)| {
                    let y = o.summary.as_ref().and_then(|s| s.get(key)).and_then(|v| v.as_f64());
                    y.map(|y| (x, y)).with_context(|| format!("{base} at offset {x} s: {:?}", o.error))
                })
                .collect()
        };
        let color = COLORS[k];
        force.push(Line::solid(label, color, figure("max_force_error_n")?).with_dots());
        angle.push(Line::solid(label, color, figure("max_contact_angle_deg")?).with_dots());
        let paper: Vec<&Summary> = cases.iter().filter(|c| c.scenario.starts_with(&format!("{base}-async-"))).collect();
        let at = |c: &Summary| if c.scenario.ends_with("-1.0") { 1.0 } else { 0.4 };
        let name = format!("{label}: the paper's cases");
        force.push(Line::dots_only(&name, color, paper.iter().map(|c| (at(c), c.max_force_error_n)).collect()));
        angle.push(Line::dots_only(&name, color, paper.iter().map(|c| (at(c), c.max_contact_angle_deg)).collect()));
    }
    let path = out.join("async_start.png");
    plots::panels(
        &path,
        "Asynchronous start: robot 1's clock ahead by 0 to 1 s",
        "robot 1's clock offset [s]",
        &[
            Panel::new("max force error [N]", force).legend_left(),
            Panel::new("max contact angle [deg]", angle).legend_left(),
        ],
    )?;
    Ok(path)
}

/// The results as markdown tables (pasted into the README).
pub fn results_markdown(r: &PaperResults) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "| case | max tracking error | max off path | max contact angle | max force error | final squeeze error | final pose (θ, x, y) |");
    let _ = writeln!(m, "|---|---:|---:|---:|---:|---:|---|");
    for s in &r.cases {
        let _ = writeln!(
            m,
            "| {} | {:.2} mm | {:.2} mm | {:.2}° | {:.3} N | {:.1e} N | ({:.4}, {:.4}, {:.4}) |",
            s.scenario,
            s.max_tracking_error_m * 1e3,
            s.max_path_deviation_m * 1e3,
            s.max_contact_angle_deg,
            s.max_force_error_n,
            s.final_squeeze_error_n,
            s.final_load_pose[0],
            s.final_load_pose[1],
            s.final_load_pose[2]
        );
    }
    let _ = writeln!(m, "\n| identification | directions found | expected | largest principal angle | singular values after the last experiment |");
    let _ = writeln!(m, "|---|---:|---:|---:|---|");
    for id in [&r.identify, &r.identify_rigid, &r.identify_dual_arm] {
        let _ = writeln!(
            m,
            "| {} ({} {}, K = {}) | {} | {} | {:.3}° | {} |",
            id.scenario,
            id.robots,
            id.contact_model,
            id.setpoints,
            id.squeeze_dim,
            id.expected_dim,
            id.principal_angle_deg,
            id.singular_values.last().unwrap().iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>().join(", ")
        );
    }
    let _ = writeln!(m, "\n| scheme | move time | max tracking error | max contact angle | max force error | max squeeze error | final position error |");
    let _ = writeln!(m, "|---|---:|---:|---:|---:|---:|---:|");
    for b in &r.baselines {
        let s = &b.summary;
        let _ = writeln!(
            m,
            "| {} | {} s | {:.2} mm | {:.2}° | {:.3} N | {:.3} N | {:.2} mm |",
            b.law,
            b.move_s,
            s.max_tracking_error_m * 1e3,
            s.max_contact_angle_deg,
            s.max_force_error_n,
            s.max_squeeze_error_n,
            s.final_tracking_error_m * 1e3
        );
    }
    m
}
