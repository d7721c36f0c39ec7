//! `cotransport sweep`: one scenario run over the cartesian product of swept parameters — in
//! the simulator, in parallel on every core, or (`--rt`) through real processes one run after
//! another — with a table (`sweep.csv`, `sweep.json`, `sweep.md`) and one plot of each figure
//! of merit against each swept key.
//!
//! A key is a dotted path into the scenario file (`gains.kf`, `trajectory.duration_s`,
//! `sensor.noise_std_n`, …); a number in the path selects, in an array of tables, the table
//! whose `robot` is that number (`skew.1.offset_s` is robot 1's `[[skew]]` entry, created if
//! the scenario has none). Every row's scenario is built and validated before anything runs, so
//! a typo'd key or an impossible value starts nothing (exit 2) and names the row and the key.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::Value as Json;
use thiserror::Error;

use cotransport_record::plots::{self, Line, Panel};
use cotransport_record::summary::RunRecorder;
use cotransport_scenario::{Scenario, UsageError};
use cotransport_sim::Simulator;

/// What `cotransport sweep` runs (the binary parses its flags into these).
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// The scenario (a file or a shipped name, as for `sim`).
    pub scenario: String,
    /// `KEY=VALUES` specs: a dotted key into the scenario and its values, `A:B:STEP` or a
    /// comma list; several make a cartesian product.
    pub set: Vec<String>,
    /// Run every combination with sensor-noise seeds 1..=N.
    pub seeds: Option<u64>,
    /// Through real processes at 1 kHz instead of the simulator.
    pub rt: bool,
    /// Output directory (`None`: `runs/<scenario>-sweep-<time>`).
    pub out: Option<PathBuf>,
    /// Parallel simulator runs (`None`: every core).
    pub jobs: Option<usize>,
    /// Print nothing but errors and the output directory.
    pub quiet: bool,
}

/// A bad `--set` (exit code 2: nothing ran).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SweepError {
    /// Not `KEY=VALUES`.
    #[error("--set {0}: expected KEY=VALUES, e.g. gains.kf=1:10:1 or skew.1.offset_s=0,0.4,1")]
    Syntax(String),
    /// A value that is not what its form needs.
    #[error("--set {spec}: {why}")]
    Values {
        /// The `--set` argument.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// The key cannot be placed in the scenario's table.
    #[error("--set {key}: {why}")]
    Key {
        /// The key.
        key: String,
        /// What is in the way.
        why: String,
    },
    /// The same key twice.
    #[error("--set {0} is given twice")]
    Duplicate(String),
}

/// The most runs one sweep makes (a typo like `0:1000:0.001` × another key should not start a
/// day of work).
pub const MAX_RUNS: usize = 100_000;

/// The most runs of a `--rt` sweep (each takes its scenario's duration in real time).
pub const MAX_RT_RUNS: usize = 9_999;

/// One swept key and its values.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Axis {
    /// The key, as given.
    pub key: String,
    /// Its values, in order.
    pub values: Vec<SweepValue>,
}

/// A value of a swept key.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SweepValue {
    /// A whole number (written to the scenario as a TOML integer).
    Int(i64),
    /// A real number.
    Float(f64),
    /// `true` / `false`.
    Bool(bool),
    /// Anything else (`law=centralized`).
    Text(String),
}

impl SweepValue {
    fn toml(&self) -> toml::Value {
        match self {
            SweepValue::Int(i) => toml::Value::Integer(*i),
            SweepValue::Float(x) => toml::Value::Float(*x),
            SweepValue::Bool(b) => toml::Value::Boolean(*b),
            SweepValue::Text(s) => toml::Value::String(s.clone()),
        }
    }

    /// The value as an x coordinate (`None` for text).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            SweepValue::Int(i) => Some(*i as f64),
            SweepValue::Float(x) => Some(*x),
            SweepValue::Bool(b) => Some(f64::from(u8::from(*b))),
            SweepValue::Text(_) => None,
        }
    }
}

impl std::fmt::Display for SweepValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SweepValue::Int(i) => write!(f, "{i}"),
            SweepValue::Float(x) => write!(f, "{x}"),
            SweepValue::Bool(b) => write!(f, "{b}"),
            SweepValue::Text(s) => write!(f, "{s}"),
        }
    }
}

/// A decimal literal as `mantissa · 10^-scale`.
fn decimal(text: &str) -> Option<(i128, u32)> {
    let t = text.trim();
    let (neg, digits) = match t.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, t.strip_prefix('+').unwrap_or(t)),
    };
    let (int, frac) = digits.split_once('.').unwrap_or((digits, ""));
    if int.is_empty() && frac.is_empty()
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
        || int.len() + frac.len() > 30
    {
        return None;
    }
    let m: i128 = format!("{int}{frac}").parse().ok()?;
    Some((if neg { -m } else { m }, frac.len() as u32))
}

/// `A:B:STEP` → A + i·STEP for i = 0, 1, … while ≤ B (≥ B for a negative step), each computed
/// as an integer over a power of ten, so the values are the nearest doubles of the decimals
/// (0:1:0.1 gives 0.4 and 0.7 exactly as written, not 0.30000000000000004).
pub fn range_values(spec: &str, text: &str) -> Result<Vec<SweepValue>, SweepError> {
    let bad = |why: String| SweepError::Values { spec: spec.to_string(), why };
    let parts: Vec<&str> = text.split(':').collect();
    let [a, b, step] = parts[..] else {
        return Err(bad(format!("'{text}': a range is A:B:STEP")));
    };
    let parse = |s: &str| decimal(s).ok_or_else(|| bad(format!("'{s}' is not a decimal number")));
    let ((a, da), (b, db), (st, ds)) = (parse(a)?, parse(b)?, parse(step)?);
    let scale = da.max(db).max(ds);
    if scale > 15 {
        return Err(bad("more than 15 decimals".into()));
    }
    let up = |m: i128, d: u32| m * 10i128.pow(scale - d);
    let (a, b, st) = (up(a, da), up(b, db), up(st, ds));
    if st == 0 {
        return Err(bad("STEP must not be 0".into()));
    }
    if (b - a).signum() * st.signum() < 0 {
        return Err(bad(format!("STEP {} never reaches B from A", step_text(st, scale))));
    }
    let n = (b - a) / st + 1;
    if n as usize > MAX_RUNS {
        return Err(bad(format!("{n} values; at most {MAX_RUNS}")));
    }
    let denom = 10f64.powi(scale as i32);
    Ok((0..n)
        .map(|i| {
            let m = a + i * st;
            if scale == 0 && i64::try_from(m).is_ok() {
                SweepValue::Int(m as i64)
            } else {
                SweepValue::Float(m as f64 / denom)
            }
        })
        .collect())
}

fn step_text(m: i128, scale: u32) -> String {
    format!("{}", m as f64 / 10f64.powi(scale as i32))
}

/// A comma list: integers, reals, booleans or words.
fn list_values(spec: &str, text: &str) -> Result<Vec<SweepValue>, SweepError> {
    text.split(',')
        .map(|v| {
            let v = v.trim();
            if v.is_empty() {
                return Err(SweepError::Values { spec: spec.to_string(), why: "an empty value in the list".into() });
            }
            Ok(if let Ok(i) = v.parse::<i64>() {
                SweepValue::Int(i)
            } else if let Ok(x) = v.parse::<f64>() {
                if !x.is_finite() {
                    return Err(SweepError::Values { spec: spec.to_string(), why: format!("'{v}' is not finite") });
                }
                SweepValue::Float(x)
            } else if let Ok(b) = v.parse::<bool>() {
                SweepValue::Bool(b)
            } else {
                SweepValue::Text(v.to_string())
            })
        })
        .collect()
}

/// Parses one `--set KEY=VALUES`.
pub fn parse_set(spec: &str) -> Result<Axis, SweepError> {
    let (key, values) = spec.split_once('=').ok_or_else(|| SweepError::Syntax(spec.to_string()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) || values.trim().is_empty() {
        return Err(SweepError::Syntax(spec.to_string()));
    }
    let values = if values.contains(':') { range_values(spec, values.trim())? } else { list_values(spec, values)? };
    Ok(Axis { key: key.to_string(), values })
}

/// Sets `key` (dotted; a number selects the array-of-tables entry whose `robot` it is) in
/// `table` to `value`, creating tables on the way.
pub fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), SweepError> {
    let err = |why: String| SweepError::Key { key: key.to_string(), why };
    let segments: Vec<&str> = key.split('.').collect();
    let (last, path) = segments.split_last().expect("a key has a segment");
    let mut here = table;
    let mut i = 0;
    while i < path.len() {
        let seg = path[i];
        let next_is_robot = path.get(i + 1).and_then(|s| s.parse::<i64>().ok());
        if let Some(robot) = next_is_robot {
            let entry = here.entry(seg.to_string()).or_insert_with(|| toml::Value::Array(Vec::new()));
            let toml::Value::Array(items) = entry else {
                return Err(err(format!("'{seg}' is not a list of per-robot tables (like [[skew]])")));
            };
            let pos = items.iter().position(|t| t.get("robot").and_then(toml::Value::as_integer) == Some(robot));
            let pos = match pos {
                Some(p) => p,
                None => {
                    let mut t = toml::Table::new();
                    t.insert("robot".into(), toml::Value::Integer(robot));
                    items.push(toml::Value::Table(t));
                    items.len() - 1
                }
            };
            here = items[pos].as_table_mut().ok_or_else(|| err(format!("'{seg}' holds something not a table")))?;
            i += 2;
        } else {
            let entry = here.entry(seg.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            here = entry.as_table_mut().ok_or_else(|| err(format!("'{seg}' is a value, not a table")))?;
            i += 1;
        }
    }
    here.insert(last.to_string(), value);
    Ok(())
}

/// One run of the sweep: its swept values, its seed, and its validated scenario.
#[derive(Clone, Debug)]
pub struct Row {
    /// One value per axis, in the axes' order.
    pub values: Vec<SweepValue>,
    /// The sensor seed (`--seeds`).
    pub seed: Option<u64>,
    /// The scenario with the values set.
    pub scenario: Scenario,
}

/// Every combination of the axes (the last axis fastest), each with every seed, as validated
/// scenarios of `base`.
pub fn rows(base: &Scenario, axes: &[Axis], seeds: Option<u64>) -> Result<Vec<Row>> {
    let table: toml::Table =
        base.text.parse().with_context(|| format!("the scenario {} is not a TOML table", base.name))?;
    let total = axes.iter().map(|a| a.values.len()).product::<usize>() * seeds.unwrap_or(1) as usize;
    if total > MAX_RUNS {
        bail!(UsageError(format!("the sweep makes {total} runs; at most {MAX_RUNS}")));
    }
    let mut out = Vec::with_capacity(total);
    let mut index = vec![0usize; axes.len()];
    loop {
        for seed in seeds.map_or(vec![None], |n| (1..=n).map(Some).collect()) {
            let mut t = table.clone();
            let values: Vec<SweepValue> = axes.iter().zip(&index).map(|(a, &i)| a.values[i].clone()).collect();
            for (a, v) in axes.iter().zip(&values) {
                set_key(&mut t, &a.key, v.toml()).map_err(|e| UsageError(e.to_string()))?;
            }
            if let Some(seed) = seed {
                let s = i64::try_from(seed).map_err(|_| UsageError(format!("--seeds {seed}: too large")))?;
                set_key(&mut t, "sensor.seed", toml::Value::Integer(s)).map_err(|e| UsageError(e.to_string()))?;
            }
            let text = toml::to_string(&t).context("writing a row's scenario")?;
            let label = describe(axes, &values, seed);
            let file = format!("--set: {} row {} ({label}), line", base.name, out.len() + 1);
            let scenario = Scenario::parse(&text, &file, &base.name).map_err(|e| UsageError(e.to_string()))?;
            out.push(Row { values, seed, scenario });
        }
        // The next combination, last axis fastest.
        let mut k = axes.len();
        loop {
            if k == 0 {
                return Ok(out);
            }
            k -= 1;
            index[k] += 1;
            if index[k] < axes[k].values.len() {
                break;
            }
            index[k] = 0;
        }
    }
}

fn describe(axes: &[Axis], values: &[SweepValue], seed: Option<u64>) -> String {
    let mut s: Vec<String> = axes.iter().zip(values).map(|(a, v)| format!("{}={v}", a.key)).collect();
    if let Some(seed) = seed {
        s.push(format!("seed={seed}"));
    }
    s.join(", ")
}

/// A run's outcome: its summary as JSON (the keys of `summary.json`), or why it has none.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    /// The summary (`None`: the run failed).
    pub summary: Option<Json>,
    /// The exit code (`--rt`; 0 in the simulator).
    pub exit_code: i32,
    /// Why the run failed.
    pub error: Option<String>,
}

/// One row's simulation: the summary of `cotransport sim` for its scenario.
fn simulate(s: &Scenario) -> Outcome {
    let result = RunRecorder::new(s, "sim", None).and_then(|mut rec| {
        Simulator::new(s).run(&mut rec);
        rec.finish()
    });
    match result.map(serde_json::to_value) {
        Ok(Ok(v)) => Outcome { summary: Some(v), exit_code: 0, error: None },
        Ok(Err(e)) => Outcome { summary: None, exit_code: 1, error: Some(e.to_string()) },
        Err(e) => Outcome { summary: None, exit_code: 1, error: Some(e.to_string()) },
    }
}

/// Runs the rows in the simulator on `jobs` threads, in any order; `done` is called after each.
pub fn simulate_all(rows: &[Row], jobs: usize, done: &(dyn Fn() + Sync)) -> Vec<Outcome> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; rows.len()]);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, rows.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(row) = rows.get(i) else { break };
                let o = simulate(&row.scenario);
                results.lock().expect("no worker panics holding it")[i] = Some(o);
                done();
            });
        }
    });
    results.into_inner().expect("workers joined").into_iter().map(|o| o.expect("every row ran")).collect()
}

/// One row through real processes: `cotransport run FILE --domain D --out DIR --quiet`, its
/// summary read back from `DIR/summary.json`.
fn run_real_time(exe: &Path, scenario_file: &Path, dir: &Path, domain: &str) -> Outcome {
    let status = std::process::Command::new(exe)
        .arg("run")
        .arg(scenario_file)
        .arg("--domain")
        .arg(domain)
        .arg("--out")
        .arg(dir)
        .arg("--quiet")
        .stdin(std::process::Stdio::null())
        .status();
    let code = match status {
        Ok(s) => s.code().unwrap_or(128 + 9),
        Err(e) => {
            return Outcome { summary: None, exit_code: 1, error: Some(format!("starting {}: {e}", exe.display())) }
        }
    };
    let summary = std::fs::read_to_string(dir.join("summary.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let error = (code != 0).then(|| format!("cotransport run exited {code} (see {})", dir.display()));
    Outcome { summary, exit_code: code, error }
}

/// The domain of `--rt` row `row` (1-based): `w<pid, hex>-<row>`, unique on the machine while
/// this sweep lives, so that its processes and files can be found (`cotransport domains`).
pub fn row_domain(row: usize) -> String {
    format!("w{:x}-{row}", std::process::id())
}

/// The summary's scalar fields, flattened (`final_load_pose.0`, …), in the summary's order.
pub fn flatten(summary: &Json) -> Vec<(String, Json)> {
    fn walk(prefix: &str, v: &Json, out: &mut Vec<(String, Json)>) {
        match v {
            Json::Object(m) => {
                for (k, v) in m {
                    walk(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out);
                }
            }
            // Numbers, or nulls where a figure is unknown (a pose without ground truth).
            Json::Array(items) if items.iter().all(|x| x.is_number() || x.is_null()) => {
                for (i, x) in items.iter().enumerate() {
                    out.push((format!("{prefix}.{i}"), x.clone()));
                }
            }
            Json::Array(_) => {}
            other => out.push((prefix.to_string(), other.clone())),
        }
    }
    let mut out = Vec::new();
    walk("", summary, &mut out);
    out
}

/// The figures of merit plotted against each key: the summary's error, angle and late-command
/// figures.
pub fn figures_of_merit(columns: &[String]) -> Vec<String> {
    columns
        .iter()
        .filter(|c| {
            !c.contains('.')
                && (c.starts_with("max_") || c.starts_with("final_") || c.starts_with("rms_") || *c == "late_commands")
        })
        .cloned()
        .collect()
}

fn csv_field(v: &Json) -> String {
    let s = match v {
        Json::String(s) => s.clone(),
        Json::Null => String::new(),
        other => other.to_string(),
    };
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s
    }
}

/// The sweep's table: a column per swept key (named as given), `seed` with `--seeds`, then the
/// summary's keys (the union over the rows, in first-seen order), `exit_code` and `error`.
pub struct Table {
    /// Column names.
    pub columns: Vec<String>,
    /// Cells, row by row.
    pub cells: Vec<Vec<Json>>,
}

/// Builds the table of `rows` and their outcomes.
pub fn table(axes: &[Axis], rows: &[Row], outcomes: &[Outcome], seeds: bool) -> Table {
    let flat: Vec<Vec<(String, Json)>> =
        outcomes.iter().map(|o| o.summary.as_ref().map(flatten).unwrap_or_default()).collect();
    let mut summary_cols: Vec<String> = Vec::new();
    for f in &flat {
        for (k, _) in f {
            if !summary_cols.contains(k) {
                summary_cols.push(k.clone());
            }
        }
    }
    let mut columns: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    if seeds {
        columns.push("seed".into());
    }
    columns.extend(summary_cols.iter().cloned());
    columns.extend(["exit_code".to_string(), "error".to_string()]);
    let cells = rows
        .iter()
        .zip(outcomes)
        .zip(&flat)
        .map(|((row, o), f)| {
            let mut c: Vec<Json> = row.values.iter().map(|v| serde_json::to_value(v).unwrap_or(Json::Null)).collect();
            if seeds {
                c.push(row.seed.map_or(Json::Null, Json::from));
            }
            for col in &summary_cols {
                c.push(f.iter().find(|(k, _)| k == col).map_or(Json::Null, |(_, v)| v.clone()));
            }
            c.push(Json::from(o.exit_code));
            c.push(o.error.clone().map_or(Json::Null, Json::from));
            c
        })
        .collect();
    Table { columns, cells }
}

fn write_csv(path: &Path, t: &Table) -> Result<()> {
    let mut s = t.columns.iter().map(|c| csv_field(&Json::from(c.as_str()))).collect::<Vec<_>>().join(",") + "\n";
    for row in &t.cells {
        s += &row.iter().map(csv_field).collect::<Vec<_>>().join(",");
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

fn short(v: &Json) -> String {
    match v {
        Json::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) {
                format!("{x:.3e}")
            } else {
                format!("{x:.4}")
            }
        }
        Json::Null => String::new(),
        Json::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn write_md(path: &Path, header: &str, axes: &[Axis], t: &Table, seeds: bool) -> Result<()> {
    let merit = figures_of_merit(&t.columns);
    let mut cols: Vec<usize> = (0..axes.len() + usize::from(seeds)).collect();
    cols.extend(merit.iter().filter_map(|m| t.columns.iter().position(|c| c == m)));
    cols.extend(t.columns.iter().position(|c| c == "exit_code"));
    let mut s =
        format!("{header}\n\n| {} |\n|", cols.iter().map(|&i| t.columns[i].as_str()).collect::<Vec<_>>().join(" | "));
    s += &"---:|".repeat(cols.len());
    s.push('\n');
    for row in &t.cells {
        let _ = writeln!(s, "| {} |", cols.iter().map(|&i| short(&row[i])).collect::<Vec<_>>().join(" | "));
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// A file-name-safe form of a key.
fn slug(key: &str) -> String {
    key.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' }).collect()
}

/// One PNG per figure of merit per numeric swept key: the figure against the key, one line per
/// combination of the other keys (and seed).
fn write_plots(dir: &Path, name: &str, axes: &[Axis], rows: &[Row], t: &Table, seeds: bool) -> Result<Vec<PathBuf>> {
    let merit = figures_of_merit(&t.columns);
    let mut files = Vec::new();
    for (k, axis) in axes.iter().enumerate() {
        if axis.values.iter().any(|v| v.as_f64().is_none()) || axis.values.len() < 2 {
            continue;
        }
        // Rows grouped by every other key's value and the seed.
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        for (i, row) in rows.iter().enumerate() {
            let mut label: Vec<String> = axes
                .iter()
                .zip(&row.values)
                .enumerate()
                .filter(|(j, _)| *j != k)
                .map(|(_, (a, v))| format!("{}={v}", a.key))
                .collect();
            if seeds {
                label.push(format!("seed={}", row.seed.unwrap_or(0)));
            }
            let label = label.join(", ");
            match groups.iter_mut().find(|(l, _)| *l == label) {
                Some((_, g)) => g.push(i),
                None => groups.push((label, vec![i])),
            }
        }
        for m in &merit {
            let Some(col) = t.columns.iter().position(|c| c == m) else { continue };
            let lines: Vec<Line> = groups
                .iter()
                .enumerate()
                .map(|(g, (label, members))| {
                    let mut pts: Vec<(f64, f64)> = members
                        .iter()
                        .filter_map(|&i| Some((rows[i].values[k].as_f64()?, t.cells[i][col].as_f64()?)))
                        .collect();
                    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    Line::solid(label.clone(), plots::COLORS[g % plots::COLORS.len()], pts).with_dots()
                })
                .collect();
            let path = dir.join(format!("{}-vs-{}.png", slug(m), slug(&axis.key)));
            plots::panels(
                &path,
                &format!("{name}: {m} against {}", axis.key),
                &axis.key,
                &[Panel::new(m.clone(), lines)],
            )
            .with_context(|| format!("drawing {}", path.display()))?;
            files.push(path);
        }
    }
    Ok(files)
}

/// What `sweep.json` holds.
#[derive(Serialize)]
struct SweepFile<'a> {
    scenario: &'a str,
    mode: &'a str,
    axes: &'a [Axis],
    seeds: Option<u64>,
    runs: usize,
    failed: usize,
    wall_s: f64,
    columns: &'a [String],
    rows: &'a [Vec<Json>],
}

/// The sweep's axes from its `--set` specs, each key once; `--seeds 0` and `--jobs 0` refused.
fn checked_axes(a: &SweepOptions) -> Result<Vec<Axis>> {
    let mut axes: Vec<Axis> = Vec::new();
    for spec in &a.set {
        let axis = parse_set(spec).map_err(|e| UsageError(e.to_string()))?;
        if axes.iter().any(|x| x.key == axis.key) {
            bail!(UsageError(SweepError::Duplicate(axis.key).to_string()));
        }
        axes.push(axis);
    }
    if a.seeds == Some(0) {
        bail!(UsageError("--seeds 0: at least 1".into()));
    }
    if a.jobs == Some(0) {
        bail!(UsageError("--jobs 0: at least 1".into()));
    }
    Ok(axes)
}

/// Each row's scenario file, `scenarios/row-NNNN.toml` in the sweep's directory (what a
/// real-time row runs, and what a user reruns).
fn write_row_scenarios(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let scen_dir = dir.join("scenarios");
    std::fs::create_dir_all(&scen_dir).with_context(|| format!("creating {}", scen_dir.display()))?;
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let f = scen_dir.join(format!("row-{:04}.toml", i + 1));
            std::fs::write(&f, &r.scenario.text).with_context(|| format!("writing {}", f.display()))?;
            Ok(f)
        })
        .collect()
}

/// `cotransport sweep`: exit 0 when every run completed, 1 when one failed (its row says why),
/// 2 for bad input (nothing ran).
pub fn main(a: &SweepOptions) -> Result<ExitCode> {
    let base = Scenario::load(&a.scenario)?;
    let axes = checked_axes(a)?;
    let rows = rows(&base, &axes, a.seeds)?;
    if a.rt && rows.len() > MAX_RT_RUNS {
        bail!(UsageError(format!(
            "--rt: the sweep makes {} real-time runs (at least {} s each); at most {MAX_RT_RUNS}",
            rows.len(),
            base.duration_s
        )));
    }
    let mode = if a.rt { "rt" } else { "sim" };
    let dir = cotransport_record::output::run_dir(a.out.as_deref(), &base.name, "sweep")?;
    let files = write_row_scenarios(&dir, &rows)?;
    let pb = cotransport_run::progress::bar(rows.len() as u64, &format!("sweep {} ({mode})", base.name), !a.quiet);
    let started = Instant::now();
    let outcomes = if a.rt {
        let exe = std::env::current_exe().context("finding the cotransport binary")?;
        let runs = dir.join("runs");
        files
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let o = run_real_time(&exe, f, &runs.join(format!("row-{:04}", i + 1)), &row_domain(i + 1));
                pb.inc(1);
                o
            })
            .collect::<Vec<_>>()
    } else {
        let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        simulate_all(&rows, jobs, &|| pb.inc(1))
    };
    let wall_s = started.elapsed().as_secs_f64();
    pb.finish_and_clear();
    let failed = outcomes.iter().filter(|o| o.exit_code != 0 || o.summary.is_none()).count();
    let t = table(&axes, &rows, &outcomes, a.seeds.is_some());
    write_csv(&dir.join("sweep.csv"), &t)?;
    let file = SweepFile {
        scenario: &base.name,
        mode,
        axes: &axes,
        seeds: a.seeds,
        runs: rows.len(),
        failed,
        wall_s,
        columns: &t.columns,
        rows: &t.cells,
    };
    let json = serde_json::to_string_pretty(&file)? + "\n";
    std::fs::write(dir.join("sweep.json"), json).with_context(|| format!("writing {}/sweep.json", dir.display()))?;
    let header = format!(
        "# Sweep of {} ({mode}): {} runs in {wall_s:.1} s{}",
        base.name,
        rows.len(),
        if failed > 0 { format!(", {failed} failed") } else { String::new() }
    );
    write_md(&dir.join("sweep.md"), &header, &axes, &t, a.seeds.is_some())?;
    let plots = write_plots(&dir, &base.name, &axes, &rows, &t, a.seeds.is_some())?;
    if !a.quiet {
        println!("sweep               {} ({mode}), {} runs in {wall_s:.1} s, {failed} failed", base.name, rows.len());
        for o in outcomes.iter().filter_map(|o| o.error.as_deref()) {
            println!("  failed            {o}");
        }
        println!("table               {}", dir.join("sweep.csv").display());
        println!("plots               {} in {}", plots.len(), dir.display());
    } else {
        println!("{}", dir.display());
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floats(v: &[SweepValue]) -> Vec<f64> {
        v.iter().map(|x| x.as_f64().unwrap()).collect()
    }

    #[test]
    fn a_decimal_range_hits_its_literals_exactly() {
        let v = range_values("k", "0:1:0.1").unwrap();
        assert_eq!(v.len(), 11);
        let literals = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
        assert_eq!(floats(&v), literals);
        // The naive sum drifts: 0.1 + 0.1 + 0.1 != 0.3.
        assert_ne!((0..3).fold(0.0, |acc, _| acc + 0.1), 0.3);
        assert_eq!(range_values("k", "1:-1:-0.5").unwrap().len(), 5);
        assert_eq!(
            range_values("k", "2:4:1").unwrap(),
            vec![SweepValue::Int(2), SweepValue::Int(3), SweepValue::Int(4)]
        );
        // B not on the grid: up to B.
        assert_eq!(floats(&range_values("k", "0:1:0.3").unwrap()), [0.0, 0.3, 0.6, 0.9]);
    }

    #[test]
    fn bad_ranges_and_lists_say_why() {
        for bad in ["0:1", "0:1:0", "1:0:0.1", "a:1:0.1", "0:1:1e-3"] {
            let e = range_values("k=".to_string().as_str(), bad).unwrap_err();
            assert!(matches!(e, SweepError::Values { .. }), "{bad}: {e}");
        }
        assert!(matches!(parse_set("gains.kf"), Err(SweepError::Syntax(_))));
        assert!(matches!(parse_set("gains..kf=1"), Err(SweepError::Syntax(_))));
        assert!(parse_set("gains.kf=1,,2").is_err());
        assert_eq!(
            parse_set("law=decentralized,centralized").unwrap().values,
            vec![SweepValue::Text("decentralized".into()), SweepValue::Text("centralized".into())]
        );
    }

    #[test]
    fn keys_reach_nested_tables_and_per_robot_entries() {
        let mut t: toml::Table = "[gains]\nkf = 5.0\n[[skew]]\nrobot = 2\noffset_s = 0.1\n".parse().unwrap();
        set_key(&mut t, "gains.kf", toml::Value::Float(1.5)).unwrap();
        set_key(&mut t, "skew.2.offset_s", toml::Value::Float(0.7)).unwrap();
        set_key(&mut t, "skew.1.drift_ppm", toml::Value::Float(100.0)).unwrap();
        set_key(&mut t, "sensor.noise_std_n", toml::Value::Float(0.2)).unwrap();
        assert_eq!(t["gains"]["kf"].as_float(), Some(1.5));
        let skew = t["skew"].as_array().unwrap();
        assert_eq!(skew.len(), 2);
        assert_eq!(skew[0]["offset_s"].as_float(), Some(0.7));
        assert_eq!(skew[1]["robot"].as_integer(), Some(1));
        assert_eq!(skew[1]["drift_ppm"].as_float(), Some(100.0));
        assert_eq!(t["sensor"]["noise_std_n"].as_float(), Some(0.2));
        assert!(matches!(set_key(&mut t, "gains.kf.x", toml::Value::Float(1.0)), Err(SweepError::Key { .. })));
    }
}
