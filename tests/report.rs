//! `cotransport report`: the files it writes from simulated and real-time run directories, the
//! figures in its markdown against the run's summary, the two-run comparison, and bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;

const PNG_MAGIC: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

fn cotransport(args: &[&str]) -> std::process::Output {
    Command::new(exe()).args(args).output().unwrap()
}

fn sim(scenario: &str, dir: &Path) {
    let o = cotransport(&["sim", scenario, "--out", dir.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `report ARGS --json`: the files it says it wrote.
fn report(dirs: &[&Path]) -> Vec<PathBuf> {
    let mut args = vec!["report"];
    args.extend(dirs.iter().map(|d| d.to_str().unwrap()));
    args.push("--json");
    let o = cotransport(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice::<Vec<PathBuf>>(&o.stdout).expect("--json prints the list of files")
}

/// A PNG with a picture in it: the magic bytes, the plots' size, and more than a blank
/// canvas compresses to.
fn assert_plot(p: &Path) {
    let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(bytes[..8], PNG_MAGIC, "{} is not a PNG", p.display());
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert!(width >= 640 && height >= 400, "{}: {width}×{height}", p.display());
    assert!(bytes.len() > 20_000, "{}: {} bytes, a blank canvas?", p.display(), bytes.len());
}

fn names(files: &[PathBuf]) -> Vec<String> {
    files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect()
}

/// The row `| key | value |` of a markdown table.
fn row<'a>(md: &'a str, key: &str) -> &'a str {
    md.lines().find(|l| l.starts_with(&format!("| {key} |"))).unwrap_or_else(|| panic!("no row '{key}' in:\n{md}"))
}

#[test]
fn report_of_a_simulated_run_and_comparison_with_an_asynchronous_one() {
    let (_t, root) = tmp();
    let (a, b) = (root.join("sync"), root.join("async-0.4"));
    sim("paper-trapezoid", &a);
    sim("paper-trapezoid-async-0.4", &b);

    let files = report(&[&a]);
    assert_eq!(names(&files), ["report.md", "motion.png", "path.png", "forces.png", "squeeze.png"]);
    let md = std::fs::read_to_string(a.join("report.md")).unwrap();
    for f in &files[1..] {
        assert!(f.starts_with(&a), "{} is in the run directory", f.display());
        assert_plot(f);
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(md.contains(&format!("![{name}]({name})")), "report.md links {name}:\n{md}");
    }
    // The figures are the summary's.
    let s = json(&a.join("summary.json"));
    assert!(md.starts_with("# Run report: paper-trapezoid\n"), "{md}");
    assert!(md.contains(&format!("{} ticks of 1 ms; {} late commands", s["ticks"], s["late_commands"])), "{md}");
    let mm = |k: &str| format!("{:.2} mm", s[k].as_f64().unwrap() * 1e3);
    assert_eq!(row(&md, "max tracking error"), format!("| max tracking error | {} |", mm("max_tracking_error_m")));
    assert_eq!(
        row(&md, "final tracking error"),
        format!("| final tracking error | {} |", mm("final_tracking_error_m"))
    );
    let angle = format!("{:.2}°", s["max_contact_angle_deg"].as_f64().unwrap());
    assert_eq!(row(&md, "max contact angle"), format!("| max contact angle | {angle} |"));
    let force = format!("{:.3} N", s["max_force_error_n"].as_f64().unwrap());
    assert_eq!(row(&md, "max force error"), format!("| max force error | {force} |"));
    let p = s["final_load_pose"].as_array().unwrap();
    let pose = format!("({:.4}, {:.4}, {:.4})", p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
    assert_eq!(row(&md, "final load pose (θ, x, y)"), format!("| final load pose (θ, x, y) | {pose} |"));
    // A simulated run has no timing to report.
    assert!(!md.contains("## Timing") && !a.join("latency.png").exists(), "{md}");

    let files = report(&[&a, &b]);
    let n = names(&files);
    assert_eq!(n[5..], ["compare-async-0.4.md", "compare-async-0.4-motion.png", "compare-async-0.4-forces.png"]);
    for f in &files[6..] {
        assert!(f.starts_with(&a), "the comparison goes into the first run: {}", f.display());
        assert_plot(f);
    }
    let cmp = std::fs::read_to_string(a.join("compare-async-0.4.md")).unwrap();
    let sb = json(&b.join("summary.json"));
    let get = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    // The paper's effect (Figs. 10-11): the robot that starts early makes the force error larger,
    // and the trapezoid ends in the same steady state.
    let (fa, fb) = (get(&s, "max_force_error_n"), get(&sb, "max_force_error_n"));
    assert!(fb > 5.0 * fa, "async {fb} N vs sync {fa} N");
    assert_eq!(row(&cmp, "max force error"), format!("| max force error | {fa:.3} N | {fb:.3} N | {:.2}× |", fb / fa));
    let (ea, eb) = (get(&s, "final_tracking_error_m"), get(&sb, "final_tracking_error_m"));
    assert_eq!(
        row(&cmp, "final tracking error"),
        format!("| final tracking error | {:.3} mm | {:.3} mm | {:.2}× |", ea * 1e3, eb * 1e3, eb / ea)
    );
    assert!(row(&cmp, "final tracking error").ends_with("| 1.00× |"), "{cmp}");
    for f in ["compare-async-0.4-motion.png", "compare-async-0.4-forces.png"] {
        assert!(cmp.contains(&format!("![{f}]({f})")), "{cmp}");
    }
}

#[test]
fn report_of_a_real_time_run_has_its_timing_and_budget() {
    let d = domain("r");
    let (_t, dir) = tmp();
    let out = run(&d, &dir, &["--duration", "1.5"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&d);
    let files = report(&[&dir]);
    assert_eq!(
        names(&files),
        ["report.md", "motion.png", "path.png", "forces.png", "squeeze.png", "latency.png", "budget.png"]
    );
    for f in &files[1..] {
        assert_plot(f);
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let s = json(&dir.join("summary.json"));
    assert!(md.contains(&format!("1500 ticks of 1 ms; {} late commands", s["late_commands"])), "{md}");
    assert!(md.contains("## Timing"), "{md}");
    // Every tick's wake-up is in the plant's histogram; three robots answer (nearly) every tick.
    let wake: Vec<&str> = row(&md, "plant_wake").split('|').map(str::trim).collect();
    assert_eq!(wake[6], "1500", "{md}");
    let p50: f64 = wake[2].parse().unwrap();
    let max: f64 = wake[5].parse().unwrap();
    assert!(p50 > 0.0 && p50 <= max, "{md}");
    let trips: u64 = row(&md, "round_trip").split('|').map(str::trim).nth(6).unwrap().parse().unwrap();
    assert!(trips > 1400 && trips <= 3 * 1500, "{trips} round trips");
    assert!(md.contains("Loop-timing budget (deadline → last command, per tick): p99.9"), "{md}");
    assert!(md.contains("within budget") || md.contains("over budget"), "{md}");
    // The plant's own stalls and the incidents, as the summary has them (whatever this
    // machine did during the run).
    let stalls = &s["timing"]["plant_stalls"];
    let line = md.lines().find(|l| l.starts_with("Plant stalls (ticks the machine delayed")).expect(&md);
    let count = stalls["count"].as_u64().unwrap();
    if count == 0 {
        assert!(line.contains(": none;"), "{line}");
    } else {
        assert!(
            line.contains(&format!(
                ": {count} ({:.1} ms in all, longest {:.1} ms)",
                stalls["total_ms"].as_f64().unwrap(),
                stalls["longest_ms"].as_f64().unwrap()
            )),
            "{line}"
        );
    }
    assert!(
        line.contains(&format!("real-time factor {:.4}", s["timing"]["real_time_factor"].as_f64().unwrap())),
        "{line}"
    );
    assert!(md.contains("\n## Incidents\n"), "{md}");
    let incidents = s["incidents"].as_array().unwrap();
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| {
            ["| plant-stall |", "| safe-mode |", "| controller-stall |", "| restart |", "| recorder-restart |"]
                .iter()
                .any(|k| l.starts_with(k))
        })
        .collect();
    assert_eq!(rows.len(), incidents.len(), "{md}");
    for (r, i) in rows.iter().zip(incidents) {
        assert!(r.starts_with(&format!("| {} | ", i["kind"].as_str().unwrap())), "{r} for {i}");
        assert!(r.contains(&format!("| {} | {} |", i["first_tick"], i["last_tick"])), "{r} for {i}");
    }
    if incidents.is_empty() {
        assert!(md.contains("None: no robot in safe mode"), "{md}");
    }
}

#[test]
fn report_of_a_run_summarized_before_incidents() {
    let (_t, dir) = tmp();
    sim("paper-trapezoid", &dir);
    let path = dir.join("summary.json");
    let mut s = json(&path);
    assert_eq!(s["incidents"], serde_json::json!([]), "a simulated run has none");
    s.as_object_mut().unwrap().remove("incidents");
    std::fs::write(&path, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    report(&[&dir]);
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(!md.contains("## Incidents"), "a simulated run reports no incidents: {md}");
}

#[test]
fn report_of_a_directory_that_is_not_a_run_exits_2_and_writes_nothing() {
    let (_t, dir) = tmp();
    let o = cotransport(&["report", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("{} is not a run directory", dir.display())), "{err}");
    assert!(err.contains("`cotransport run` and `cotransport sim` make them"), "{err}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "nothing written");
    std::fs::write(dir.join("summary.json"), "{\"scenario\": 3}").unwrap();
    let o = cotransport(&["report", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("summary.json is not a cotransport summary"));
}
