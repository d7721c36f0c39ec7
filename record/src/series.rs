//! One pass over a run's series (`load.csv` and `robots.csv`), row by row: its summary, its
//! incidents, which ticks are recorded and the last row's late counts — in the memory of a
//! row, whatever the run's length. Reading the tables whole took the launcher to 2.84 GB after
//! an hour of 3 robots (docs/BENCHMARKS.md, "An hour under load"), and would not fit an hour
//! of 128.

use std::io;
use std::path::Path;

use cotransport_plant::observe::RobotStatus;
use cotransport_plant::LoadState;
use cotransport_scenario::scenario::Scenario;
use nalgebra::Vector3;

use crate::incidents::{Incident, IncidentTracker};
use crate::summary::{RobotRow, Summary, SummaryBuilder, TickRow};
use crate::table::CsvRows;

/// The `load.csv` columns a pass reads, in the order of its rows.
const LOAD_COLUMNS: [&str; 14] = [
    "tick",
    "t_s",
    "theta",
    "x",
    "y",
    "theta_dot",
    "x_dot",
    "y_dot",
    "theta_des",
    "x_des",
    "y_des",
    "tracking_error_m",
    "path_deviation_m",
    "squeeze_error_n",
];
/// The `robots.csv` columns a pass reads, in the order of its rows.
const ROBOT_COLUMNS: [&str; 9] =
    ["f_tau", "f_x", "f_y", "fsd_tau", "fsd_x", "fsd_y", "contact_angle_deg", "late", "safe"];

/// What one pass over a run's series gives ([`read_series`]).
#[derive(Clone, Debug)]
pub struct SeriesPass {
    /// The summary of the recorded ticks (the same numbers as the streaming summary of the
    /// run); late commands are the last row's counts.
    pub summary: Summary,
    /// Safe-mode episodes and controller stalls, from each robot's `safe` and `late`.
    pub incidents: Vec<Incident>,
    /// Rows of `load.csv`: ticks recorded.
    pub ticks_recorded: u64,
    /// The recorded ticks as runs of consecutive ticks `[first, last]`, in the file's order.
    pub recorded_runs: Vec<[u64; 2]>,
    /// Each robot's late commands so far at the last row (0 without rows).
    pub last_late: Vec<u32>,
}

impl SeriesPass {
    /// The last row's tick.
    pub fn last_tick(&self) -> Option<u64> {
        self.recorded_runs.last().map(|r| r[1])
    }

    /// The ticks of the first `ticks_run` that the series miss, as ranges `[first, last]`
    /// ([`crate::summary::missing_ranges`]).
    pub fn gaps(&self, ticks_run: u64) -> Vec<[u64; 2]> {
        missing_from_runs(&self.recorded_runs, ticks_run)
    }
}

/// Adds `tick` to `runs` (runs of consecutive ticks, in order of arrival).
pub(crate) fn extend_runs(runs: &mut Vec<[u64; 2]>, tick: u64) {
    match runs.last_mut() {
        Some(r) if r[1].checked_add(1) == Some(tick) => r[1] = tick,
        _ => runs.push([tick, tick]),
    }
}

/// The ticks `0..ticks_run` not in `runs` (runs of consecutive recorded ticks, in order), as
/// ranges; a tick at or past `ticks_run` ends the look (a stray one does not count).
pub(crate) fn missing_from_runs(runs: &[[u64; 2]], ticks_run: u64) -> Vec<[u64; 2]> {
    let mut out = Vec::new();
    let mut next = 0u64;
    for &[first, last] in runs {
        if first >= ticks_run {
            break;
        }
        if first > next {
            out.push([next, first - 1]);
        }
        next = next.max(last.min(ticks_run - 1) + 1);
        if last >= ticks_run {
            break;
        }
    }
    if next < ticks_run {
        out.push([next, ticks_run - 1]);
    }
    out
}

/// Reads `dir`'s `load.csv` and `robots.csv` (`scenario`'s robots per tick, robot 1 first)
/// once, row by row. A column missing, a robot row too many or too few, a field that is not
/// a number: an `InvalidData` error that names the file.
pub fn read_series(scenario: &Scenario, mode: &str, dir: &Path) -> io::Result<SeriesPass> {
    let n = scenario.robots.len();
    let mut load = CsvRows::open(&dir.join("load.csv"), &LOAD_COLUMNS)?;
    let mut robots = CsvRows::open(&dir.join("robots.csv"), &ROBOT_COLUMNS)?;
    let mut b = SummaryBuilder::new(scenario, mode);
    let mut tracker = IncidentTracker::new(n, scenario.period_s);
    let mut rows = vec![RobotRow::default(); n];
    let mut last_late = vec![0u32; n];
    let (mut ticks, mut robot_rows, mut runs) = (0u64, 0u64, Vec::new());
    let mut short = false;
    while let Some(l) = load.next_row()? {
        let tick = l[0] as u64;
        for (i, row) in rows.iter_mut().enumerate() {
            let Some(r) = robots.next_row()? else {
                short = true;
                break;
            };
            robot_rows += 1;
            row.sample.force_n = [r[0], r[1], r[2]];
            row.setpoint_world = Vector3::new(r[3], r[4], r[5]);
            row.contact_angle_deg = r[6];
            last_late[i] = r[7] as u32;
            tracker.observe(i, tick, RobotStatus { safe: r[8] > 0.0, late: r[7] as u32, rejected: 0 });
        }
        ticks += 1;
        if short {
            break;
        }
        b.add(&TickRow {
            tick,
            t_s: l[1],
            load: LoadState { pose: Vector3::new(l[2], l[3], l[4]), velocity: Vector3::new(l[5], l[6], l[7]) },
            desired: Vector3::new(l[8], l[9], l[10]),
            tracking_error_m: l[11],
            path_deviation_m: l[12],
            squeeze_error_n: l[13],
            robots: &rows,
        });
        extend_runs(&mut runs, tick);
    }
    let extra = count_rest(&mut robots)?;
    if short || extra > 0 {
        let ticks = ticks + count_rest(&mut load)?;
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}: {} robot rows for {ticks} ticks of {n} robots", dir.display(), robot_rows + extra),
        ));
    }
    if ticks > 0 {
        b.add_late(last_late.iter().map(|&l| u64::from(l)).sum());
    }
    Ok(SeriesPass {
        summary: b.finish(),
        incidents: tracker.finish(),
        ticks_recorded: ticks,
        recorded_runs: runs,
        last_late,
    })
}

/// The rows left in `rows`.
fn count_rest(rows: &mut CsvRows) -> io::Result<u64> {
    let mut left = 0;
    while rows.next_row()?.is_some() {
        left += 1;
    }
    Ok(left)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::missing_ranges;

    #[test]
    fn gaps_from_runs_are_the_missing_ranges_of_the_ticks() {
        let cases: [(&[u64], u64); 6] = [
            (&[0, 1, 2, 3], 4),
            (&[2, 3, 7, 9], 12),
            (&[], 3),
            (&[0, 1, 5], 2),
            (&[0, 1, 2, 3, 4], 3),
            (&[3, 4, 1, 2, 8], 10),
        ];
        for (ticks, run) in cases {
            let mut runs = Vec::new();
            ticks.iter().for_each(|&t| extend_runs(&mut runs, t));
            let as_f64: Vec<f64> = ticks.iter().map(|&t| t as f64).collect();
            let mut naive = Vec::new();
            let mut next = 0;
            for &t in ticks {
                if t >= run {
                    break;
                }
                if t > next {
                    naive.push([next, t - 1]);
                }
                next = next.max(t + 1);
            }
            if next < run {
                naive.push([next, run - 1]);
            }
            assert_eq!(missing_from_runs(&runs, run), naive, "{ticks:?} of {run}");
            assert_eq!(missing_ranges(&as_f64, run), naive, "{ticks:?} of {run}");
        }
    }
}
