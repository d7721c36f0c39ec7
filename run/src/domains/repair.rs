//! The recovery of what a dead run left: the staged files moved into the run directory, the bag's parts
//! repaired and its `metadata.yaml` written anew, the series written from the bag (or a series cut
//! mid-row cut back), and the summary of an interrupted run rebuilt.

use super::*;

/// Moves the staged files into the run directory (a copy across file systems) and removes the
/// staging directory once every file is out of it; returns where they went. Also used after a
/// recorder that did not finish ([`rescue`]).
pub fn unstage(stage: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(stage) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", stage.display())),
    };
    let mut moved = Vec::new();
    for e in entries {
        let from = e.with_context(|| format!("reading {}", stage.display()))?.path();
        if !from.is_file() || from.file_name().is_some_and(|n| n == DESTINATION) {
            continue;
        }
        let to = dir.join(from.file_name().expect("a file name"));
        if std::fs::rename(&from, &to).is_err() {
            std::fs::copy(&from, &to).with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
            std::fs::remove_file(&from).with_context(|| format!("removing {}", from.display()))?;
        }
        moved.push(to);
    }
    std::fs::remove_dir_all(stage)
        .or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) })
        .with_context(|| format!("removing {}", stage.display()))?;
    // The last run out leaves nothing of the user's in /dev/shm.
    if stage.parent() == Some(cotransport_runtime::domain::stage_root().as_path()) {
        cotransport_runtime::domain::remove_stage_root_if_empty();
    }
    Ok(moved)
}

/// The first and the last tick of a series file: the first field of its first row and of its
/// last complete one (reading only its ends).
pub(super) fn series_ticks(path: &Path) -> (Option<u64>, Option<u64>) {
    let Ok(mut f) = std::fs::File::open(path) else { return (None, None) };
    let mut head = vec![0u8; 4096];
    let n = f.read(&mut head).unwrap_or(0);
    let first = String::from_utf8_lossy(&head[..n])
        .split_inclusive('\n')
        .nth(1)
        .filter(|l| l.ends_with('\n'))
        .and_then(|l| l.split(',').next()?.parse().ok());
    let last = tail_lines(path, 1 << 16).ok().and_then(|t| t.lines.last().map(|l| l.tick));
    (first, last)
}

/// A complete line at the end of a series file: where it ends, its first field (the tick) and
/// its third (the robot, in `robots.csv`).
pub(super) struct Line {
    end: u64,
    tick: u64,
    third: Option<u64>,
}

/// The complete lines (`\n`-terminated, after the header) in a file's last `max` bytes.
pub(super) struct Tail {
    lines: Vec<Line>,
    /// The file's length.
    len: u64,
}

pub(super) fn tail_lines(path: &Path, max: u64) -> std::io::Result<Tail> {
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let start = len.saturating_sub(max);
    f.seek(SeekFrom::Start(start))?;
    let mut buf = Vec::with_capacity((len - start) as usize);
    f.read_to_end(&mut buf)?;
    let mut lines = Vec::new();
    let mut pos = 0usize;
    let mut first = true;
    while let Some(i) = buf[pos..].iter().position(|&b| b == b'\n') {
        let line = &buf[pos..pos + i];
        let skip = first; // a header, or a line cut by the tail's start
        first = false;
        pos += i + 1;
        if skip {
            continue;
        }
        let text = String::from_utf8_lossy(line);
        let mut fields = text.splitn(4, ',');
        let Some(tick) = fields.next().and_then(|t| t.parse().ok()) else { continue };
        let third = fields.nth(1).and_then(|f| f.parse().ok());
        lines.push(Line { end: start + pos as u64, tick, third });
    }
    Ok(Tail { lines, len })
}

/// Cuts `load.csv` and `robots.csv` in `dir` back to the last tick that both hold whole (a
/// recorder killed between its writes leaves half a row, or one file a few ticks ahead of the
/// other), and `timing.csv` back to its last complete row. Returns whether anything was cut,
/// and the series' last tick.
pub(crate) fn repair_series(dir: &Path, robots: Option<usize>) -> Result<(bool, Option<u64>)> {
    let (load_path, robots_path) = (dir.join("load.csv"), dir.join("robots.csv"));
    if !load_path.is_file() || !robots_path.is_file() {
        return Ok((false, None));
    }
    let read = |p: &Path, max| tail_lines(p, max).with_context(|| format!("reading {}", p.display()));
    let load = read(&load_path, 1 << 20)?;
    // A tick's robot rows end with robot n; a killed recorder is behind by at most its buffers.
    let rob = read(&robots_path, 8 << 20)?;
    let n = robots.map(|n| n as u64).or_else(|| rob.lines.iter().filter_map(|l| l.third).max());
    let Some(n) = n else { return Ok((false, None)) };
    let last_of_tick = |l: &&Line| l.third == Some(n);
    let (Some(last_load), Some(last_robots)) = (load.lines.last(), rob.lines.iter().rev().find(last_of_tick)) else {
        return Ok((false, None));
    };
    let t = last_load.tick.min(last_robots.tick);
    let load_end = load.lines.iter().rev().find(|l| l.tick <= t);
    let robots_end = load_end.and_then(|e| rob.lines.iter().rev().filter(last_of_tick).find(|l| l.tick == e.tick));
    let (Some(load_end), Some(robots_end)) = (load_end, robots_end) else {
        // The tails do not reach a common tick (they always do: a recorder is behind by at
        // most its buffers): leave the files alone.
        return Ok((false, Some(last_load.tick)));
    };
    let mut cut = false;
    for (path, end, len) in [(&load_path, load_end.end, load.len), (&robots_path, robots_end.end, rob.len)] {
        if end < len {
            truncate(path, end)?;
            cut = true;
        }
    }
    cut |= repair_timing(dir)?;
    Ok((cut, Some(load_end.tick)))
}

/// Cuts `timing.csv` in `dir` back to its last complete row (its recorder was killed mid-write).
/// Returns whether anything was cut.
pub(crate) fn repair_timing(dir: &Path) -> Result<bool> {
    let timing = dir.join("timing.csv");
    if timing.is_file() {
        let t = tail_lines(&timing, 1 << 16).with_context(|| format!("reading {}", timing.display()))?;
        let end = t.lines.last().map_or(0, |l| l.end);
        if end > 0 && end < t.len {
            truncate(&timing, end)?;
            return Ok(true);
        }
    }
    Ok(false)
}

pub(super) fn truncate(path: &Path, len: u64) -> Result<()> {
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .and_then(|f| f.set_len(len))
        .with_context(|| format!("cutting {} to its last complete row", path.display()))
}

/// What a rescue or a repair did.
#[derive(Debug, Default)]
pub struct Rescued {
    /// Files moved out of the staging directory.
    pub moved: Vec<PathBuf>,
    /// MCAP files rewritten readable (their writer was killed before its summary), with the
    /// messages kept.
    pub repaired: Vec<(PathBuf, u64)>,
    /// Whether the series' end was cut back to the last complete tick.
    pub series_cut: bool,
    /// Whether the series were written anew from the bag.
    pub series_derived: bool,
    /// Whether `timing.csv` was cut back to its last complete row.
    pub timing_cut: bool,
    /// The series' last tick.
    pub last_tick: Option<u64>,
}

impl Rescued {
    /// What it did, one line each, for people.
    pub fn lines(&self, dir: &Path) -> Vec<String> {
        let mut out = Vec::new();
        if !self.moved.is_empty() {
            let ticks = self.last_tick.map_or(String::new(), |t| format!(" (series up to tick {t})"));
            out.push(format!("moved {} staged files into {}{ticks}", self.moved.len(), dir.display()));
        }
        for (p, kept) in &self.repaired {
            out.push(format!("repaired {} ({kept} messages kept; its recorder was killed)", p.display()));
        }
        if self.series_cut {
            out.push(format!("cut the series in {} back to their last complete tick", dir.display()));
        }
        if self.timing_cut {
            out.push(format!("cut {}/timing.csv back to its last complete row", dir.display()));
        }
        if self.series_derived {
            let ticks = self.last_tick.map_or(String::new(), |t| format!(", up to tick {t}"));
            out.push(format!("wrote the series in {} from the bag{ticks}", dir.display()));
        }
        out
    }
}

/// Makes a run directory whose recorder was killed readable: every part of the bag gets its
/// summary back ([`cotransport_record::bag::repair`]; a complete file is left alone), the bag's
/// `metadata.yaml` is written anew from its parts (what rosbag2's `ros2 bag reindex` does), and
/// the series end on a complete tick. `robots`: the run's robots, if known.
pub fn repair_run_dir(dir: &Path, robots: Option<usize>) -> Result<Rescued> {
    let mut r = Rescued::default();
    let files = cotransport_record::bag::bag_files(dir).with_context(|| format!("reading {}", dir.display()))?;
    r.repaired = repair_bag_parts(&files)?;
    if !files.is_empty() {
        let custom = bag_custom_data(dir);
        let custom: Vec<(&str, &str)> = custom.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        cotransport_record::bag::write_metadata(dir, &custom)
            .with_context(|| format!("writing the bag's metadata.yaml in {}", dir.display()))?;
    }
    // The series come from the bag (docs/RECORDING.md, "The series come from the bag"): written
    // anew from every part, when the run's descriptor says what ran and the recorder that ended
    // the run did not (they are missing, or a part had to be repaired: its writer was killed).
    let series_whole = dir.join("load.csv").is_file() && dir.join("robots.csv").is_file();
    let desc: Option<RunDescriptor> =
        std::fs::read_to_string(dir.join("run.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    if let (false, Some(desc), true) = (files.is_empty(), desc, !series_whole || !r.repaired.is_empty()) {
        let scenario = desc.scenario().with_context(|| format!("the run's scenario ({}/run.json)", dir.display()))?;
        let derived = cotransport_record::derive::series_from_bag(&files, &scenario, &desc.mode, dir)
            .with_context(|| format!("writing the series in {} from the bag", dir.display()))?;
        r.series_derived = true;
        r.timing_cut = repair_timing(dir)?;
        r.last_tick = derived.last_tick;
        return Ok(r);
    }
    // Series of a recorder before they came from the bag (flushed as it went), or none.
    let (cut, last) = repair_series(dir, robots)?;
    r.series_cut = cut;
    r.last_tick = last;
    Ok(r)
}

/// Gives every part of a bag whose writer was killed before its summary its summary back
/// ([`cotransport_record::bag::repair`]: its complete chunks); a complete part is left alone.
/// Returns the parts repaired, with the messages each kept.
pub(crate) fn repair_bag_parts(files: &[PathBuf]) -> Result<Vec<(PathBuf, u64)>> {
    let mut repaired = Vec::new();
    for p in files {
        if !cotransport_record::bag_metadata::has_summary(p) {
            let kept = cotransport_record::bag::repair(p).with_context(|| format!("repairing {}", p.display()))?;
            repaired.push((p.clone(), kept));
        }
    }
    Ok(repaired)
}

/// The `custom_data` of a repaired bag: what its old `metadata.yaml` said, else what the run's
/// descriptor (`run.json`) says.
pub(super) fn bag_custom_data(dir: &Path) -> Vec<(String, String)> {
    if let Ok(old) = cotransport_record::bag_metadata::BagMetadata::read(dir) {
        if !old.custom_data.is_empty() {
            return old.custom_data;
        }
    }
    let desc: Option<RunDescriptor> =
        std::fs::read_to_string(dir.join("run.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let Some(scenario) = desc.as_ref().and_then(|d| d.scenario().ok()) else { return Vec::new() };
    vec![
        ("scenario".into(), scenario.name.clone()),
        ("mode".into(), desc.map(|d| d.mode).unwrap_or_default()),
        ("period_s".into(), scenario.period_s.to_string()),
        ("robots".into(), scenario.robots.len().to_string()),
    ]
}

/// Moves what a recorder staged in `stage` into the run directory `dir` (created if it is
/// missing), repairs the run directory ([`repair_run_dir`]) and removes the staging directory
/// once everything in it is in `dir`.
pub fn rescue(stage: &Path, dir: &Path, robots: Option<usize>) -> Result<Rescued> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let moved = unstage(stage, dir)?;
    let mut r = repair_run_dir(dir, robots)?;
    r.moved = moved;
    Ok(r)
}

/// The summary of a run whose launcher died, rebuilt from its rescued series as the launcher
/// would have written it: `ticks` = the ticks run up to the death (the plant's status page, or
/// the last tick recorded), `recorder.gaps` the ticks among them missing from the series,
/// `complete` whether there are none, and `interrupted` saying where the run stopped. The
/// recorder's timing figures are kept. Returns a line for the user.
pub fn summarize_interrupted(dir: &Path, desc: &RunDescriptor, plant_tick: Option<u64>) -> Result<String> {
    use cotransport_record::summary::{RecorderSummary, Summary};
    let scenario = desc.scenario().context("the run's scenario (run.json)")?;
    let series = cotransport_record::series::read_series(&scenario, &desc.mode, dir)
        .with_context(|| format!("reading the series back from {}", dir.display()))?;
    let mut sm = series.summary.clone();
    let old: Option<Summary> =
        std::fs::read_to_string(dir.join("summary.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    if old.as_ref().is_some_and(|o| o.recorder.as_ref().is_some_and(|r| r.ticks_run.is_some())) {
        return Ok("the launcher's summary.json is whole: kept".into());
    }
    let recorded = series.ticks_recorded;
    let next_after_last = series.last_tick().map_or(0, |t| t + 1);
    let ticks_run = plant_tick.unwrap_or(0).max(next_after_last);
    let gaps = series.gaps(ticks_run);
    let missed: u64 = gaps.iter().map(|[a, b]| b - a + 1).sum();
    let planned = (scenario.duration_s / scenario.period_s).round() as u64;
    sm.ticks = ticks_run;
    sm.complete = gaps.is_empty();
    sm.timing = old.as_ref().and_then(|o| o.timing.clone());
    let mcap_messages = old.as_ref().and_then(|o| o.recorder.as_ref()).and_then(|r| r.mcap_messages);
    sm.recorder = Some(RecorderSummary {
        ticks_recorded: recorded,
        ticks_run: Some(ticks_run),
        missed,
        gaps,
        restarts: None,
        mcap_messages,
    });
    sm.incidents = series.incidents;
    let why = format!(
        "the launcher (pid {}) died at tick {ticks_run} of {planned}: the run stopped there; `cotransport clean` rescued the recording and rebuilt this summary",
        desc.launcher_pid
    );
    sm.interrupted = Some(why);
    cotransport_record::output::write_summary(dir, None, &sm)?;
    Ok(if missed == 0 {
        format!("summary.json rebuilt: {recorded} ticks recorded of {ticks_run} run (the launcher died at tick {ticks_run} of {planned}), none missing")
    } else {
        format!("summary.json rebuilt: {recorded} ticks recorded of {ticks_run} run, {missed} missing (recorder.gaps)")
    })
}
