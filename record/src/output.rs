//! What a finished run shows: its directory, its summary written down and printed for people.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::incidents::Incident;
use crate::summary::{RecorderSummary, Summary};
use crate::timing::Timing;

/// Where run directories go when no `--out` names one (relative to the working directory).
pub const RUNS_DIR: &str = "runs";

/// A run directory: `out` if given, else `runs/<name>-<mode>-<time>`, created. What an earlier
/// run left there stays (for the commands that write beside a run: identify, sweep).
pub fn run_dir(out: Option<&Path>, name: &str, mode: &str) -> Result<PathBuf> {
    let dir = match out {
        Some(d) => d.to_path_buf(),
        None => PathBuf::from(RUNS_DIR).join(format!("{name}-{mode}-{}", chrono::Local::now().format("%Y%m%d-%H%M%S"))),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating run directory {}", dir.display()))?;
    Ok(dir)
}

/// The files a whole run (`cotransport run`, `cotransport sim`) writes into its directory,
/// beside the bag's parts and the recorders' numbered `timing.<n>.*`: what a new run into the
/// same directory removes first, so that nothing of the old one is read as its own (an old
/// `processes/epoch` timed the new run's faults; an old `recording.2.mcap` joined the new bag).
const RUN_FILES: [&str; 14] = [
    "run.json",
    "scenario.toml",
    "summary.json",
    "load.csv",
    "robots.csv",
    "timing.csv",
    "timing.json",
    "timing.hlog",
    "metadata.yaml",
    "motion.png",
    "path.png",
    "forces.png",
    "squeeze.png",
    "processes/epoch",
];

/// Removes what an earlier whole run left in `dir` (a directory with a `run.json`) before a
/// new one writes there, once the new run has passed every check: its files ([`RUN_FILES`]),
/// the bag's parts ([`crate::bag::bag_files`]), the recorders' `timing.<n>.json/.hlog`, and
/// the processes' reports and logs (`processes/*.json`, `logs/*.log`). Anything else stays.
pub fn clear_previous_run(dir: &Path) -> Result<()> {
    if !dir.join("run.json").is_file() {
        return Ok(());
    }
    let remove = |p: &Path| -> Result<()> {
        match std::fs::remove_file(p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing the earlier run's {}", p.display()))
            }
            _ => Ok(()),
        }
    };
    for name in RUN_FILES {
        remove(&dir.join(name))?;
    }
    for p in crate::bag::bag_files(dir).with_context(|| format!("reading {}", dir.display()))? {
        remove(&p)?;
    }
    let listed = |sub: &str| std::fs::read_dir(dir.join(sub)).into_iter().flatten().flatten().map(|e| e.path());
    let numbered_timing = |p: &Path| {
        p.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_prefix("timing.")).is_some_and(|r| {
            r.split_once('.').is_some_and(|(k, ext)| {
                !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()) && (ext == "json" || ext == "hlog")
            })
        })
    };
    let ext_is = |p: &Path, ext: &str| p.extension().is_some_and(|e| e == ext);
    let stale: Vec<PathBuf> = listed(".")
        .filter(|p| numbered_timing(p))
        .chain(listed("processes").filter(|p| ext_is(p, "json")))
        .chain(listed("logs").filter(|p| ext_is(p, "log")))
        .collect();
    for p in stale {
        remove(&p)?;
    }
    Ok(())
}

/// [`run_dir`] for a whole run: an earlier run's files there are removed first
/// ([`clear_previous_run`]).
pub fn fresh_run_dir(out: Option<&Path>, name: &str, mode: &str) -> Result<PathBuf> {
    let dir = run_dir(out, name, mode)?;
    clear_previous_run(&dir)?;
    Ok(dir)
}

/// Writes the summary to the run directory (and `--summary-json`).
pub fn write_summary(dir: &Path, extra: Option<&Path>, summary: &Summary) -> Result<()> {
    let text = serde_json::to_string_pretty(summary)? + "\n";
    std::fs::write(dir.join("summary.json"), &text)
        .with_context(|| format!("writing {}/summary.json", dir.display()))?;
    if let Some(p) = extra {
        std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Prints the human summary.
pub fn print_summary(s: &Summary) {
    println!(
        "scenario            {} ({}, {} robots, {} contact, {})",
        s.scenario, s.mode, s.robots, s.contact_model, s.law
    );
    println!("ticks               {} at {} ms, late commands {}", s.ticks, s.period_s * 1e3, s.late_commands);
    if s.ground_truth {
        println!(
            "final load pose     θ = {:.5} rad, x = {:.5} m, y = {:.5} m (desired {:.3}, {:.3}, {:.3})",
            s.final_load_pose[0],
            s.final_load_pose[1],
            s.final_load_pose[2],
            s.final_desired_pose[0],
            s.final_desired_pose[1],
            s.final_desired_pose[2]
        );
        println!(
            "tracking error      max {:.3} mm, rms {:.3} mm, final {:.3} mm",
            s.max_tracking_error_m * 1e3,
            s.rms_tracking_error_m * 1e3,
            s.final_tracking_error_m * 1e3
        );
        println!("path deviation      max {:.3} mm off the desired path", s.max_path_deviation_m * 1e3);
    } else {
        println!(
            "load                unknown: the plant has no ground truth (its load pose, tracking error, path \
             deviation and squeeze error are null)"
        );
    }
    println!("contact angle       max {:.3} deg from the inward normal", s.max_contact_angle_deg);
    println!("force error         max {:.3} N, final {:.2e} N", s.max_force_error_n, s.final_force_error_n);
    if s.ground_truth {
        println!("squeeze error       max {:.3} N, final {:.2e} N", s.max_squeeze_error_n, s.final_squeeze_error_n);
    }
    if let Some(t) = &s.timing {
        print_timing(t);
    }
    if let Some(r) = &s.recorder {
        print_recorder(s, r);
    }
    if let Some(t) = &s.transport {
        let robots: Vec<String> = t.zenoh_robots.iter().map(ToString::to_string).collect();
        if t.secure {
            println!("zenoh links         robots {}: mutual TLS, access by identity", robots.join(", "));
        } else {
            println!(
                "zenoh links         robots {}: INSECURE plain TCP (--insecure): any peer that reached {} could read every robot's state and command the robots",
                robots.join(", "),
                t.listen.join(", ")
            );
        }
    }
    if let Some(why) = &s.interrupted {
        println!("INTERRUPTED         {why}");
    }
    if !s.incidents.is_empty() || s.timing.is_some() {
        println!(
            "incidents           {}",
            if s.incidents.is_empty() { "none".to_string() } else { s.incidents.len().to_string() }
        );
    }
    for line in incident_lines(&s.incidents, SHOWN_INCIDENTS) {
        println!("  {line}");
    }
}

/// The printed summary's timing: the latency table, allocations, overruns, real time, stalls.
fn print_timing(t: &Timing) {
    println!("timing [µs]               p50      p99    p99.9      max    count");
    for (name, p) in [
        ("plant wake-up", &t.plant_wake_latency_us),
        ("plant compute", &t.plant_compute_us),
        ("round trip", &t.round_trip_us),
        ("  → plant read", &t.command_read_us),
        ("controller wake-up", &t.controller_wake_latency_us),
        ("controller compute", &t.controller_compute_us),
    ] {
        println!("  {name:20} {:8.1} {:8.1} {:8.1} {:8.1} {:8}", p.p50, p.p99, p.p999, p.max, p.count);
    }
    println!(
        "allocations/tick    plant {}, controllers {} (max); overruns {}; real time {}",
        t.allocations_per_tick.plant,
        t.allocations_per_tick.controller_max,
        t.overruns,
        if t.rt_granted { "granted (SCHED_FIFO, pinned, memory locked)" } else { "NOT fully granted (see logs/)" }
    );
    if let Some(line) = plant_stalls_line(t) {
        println!("plant stalls        {line}");
    }
}

/// The printed summary's recorder line, and what was not recorded.
fn print_recorder(s: &Summary, r: &RecorderSummary) {
    let cpu = s
        .timing
        .as_ref()
        .and_then(|t| t.recorder_cpu.as_ref())
        .map_or(String::new(), |c| format!(", {:.0} µs of CPU per tick", c.per_tick_us));
    println!(
        "recorder            {} ticks recorded, {} missed, {} messages in the bag{cpu}",
        r.ticks_recorded,
        r.missed,
        r.mcap_messages.map_or("an unknown number of".to_string(), |m| m.to_string())
    );
    if !s.complete {
        let ranges: Vec<String> = r.gaps.iter().take(8).map(|g| format!("{}–{}", g[0], g[1])).collect();
        let more = r.gaps.len().saturating_sub(8);
        println!(
            "INCOMPLETE          {} of {} ticks were not recorded (ticks {}{}): every figure above covers only the recorded ticks",
            r.missed,
            s.ticks,
            ranges.join(", "),
            if more > 0 { format!(" and {more} more ranges") } else { String::new() }
        );
    }
}

/// Incidents listed one by one in the printed summary; the rest are counted.
pub const SHOWN_INCIDENTS: usize = 10;

/// The first `shown` incidents, one line each, then `and N more`.
pub fn incident_lines(incidents: &[Incident], shown: usize) -> Vec<String> {
    let mut v: Vec<String> = incidents.iter().take(shown).map(|i| i.describe()).collect();
    if incidents.len() > shown {
        v.push(format!("and {} more (summary.json lists them all)", incidents.len() - shown));
    }
    v
}

/// `3 (92.1 ms in all, longest 80.0 ms); grid slip 86.0 ms, real-time factor 1.021`, from a
/// real-time run's timing (`None` without the plant's report).
pub fn plant_stalls_line(t: &crate::timing::Timing) -> Option<String> {
    let p = t.plant_stalls.as_ref()?;
    let mut line = if p.count == 0 {
        "none".to_string()
    } else {
        format!("{} ({:.1} ms in all, longest {:.1} ms)", p.count, p.total_ms, p.longest_ms)
    };
    if let Some(slip) = t.slip_ms {
        line.push_str(&format!("; grid slip {slip:.1} ms"));
    }
    if let Some(o) = t.own_overruns.as_ref().filter(|o| o.count > 0) {
        line.push_str(&format!("; own overruns {} ({:.1} ms)", o.count, o.total_ms));
    }
    if let Some(f) = t.real_time_factor {
        line.push_str(&format!("; real-time factor {f:.4}"));
    }
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_earlier_runs_files_go_and_the_users_stay() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        let run = ["run.json", "summary.json", "recording.mcap", "recording.2.mcap", "timing.3.json", "timing.1.hlog"];
        let users = ["timing.notes", "timing..json", "recording.x.mcap", "notes.txt"];
        for f in run.iter().chain(&users) {
            std::fs::write(d.join(f), "x").unwrap();
        }
        for sub in ["processes", "logs"] {
            std::fs::create_dir(d.join(sub)).unwrap();
        }
        let (run_sub, users_sub) = (["processes/epoch", "processes/plant.json", "logs/plant.log"], ["logs/notes.txt"]);
        for f in run_sub.iter().chain(&users_sub) {
            std::fs::write(d.join(f), "1").unwrap();
        }
        clear_previous_run(d).unwrap();
        for f in run.iter().chain(&run_sub) {
            assert!(!d.join(f).exists(), "{f} stayed");
        }
        for f in users.iter().chain(&users_sub) {
            assert!(d.join(f).exists(), "{f} went");
        }
        // Without an earlier run's run.json nothing is touched.
        std::fs::write(d.join("summary.json"), "x").unwrap();
        clear_previous_run(d).unwrap();
        assert!(d.join("summary.json").exists());
    }
}
