//! A real-time run's timing figures, as the recorder writes them (`timing` and `recorder` in
//! the summary, `timing.csv` one row per tick) and as `report` and the harness read them back.

use std::path::Path;

use anyhow::{Context, Result};
use cotransport_core::stats::Percentiles;
use serde::{Deserialize, Serialize};

use crate::incidents::{OwnOverruns, PlantStalls};

/// Timing figures of a real-time run (`timing` in the summary), all in microseconds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
pub struct Timing {
    /// Plant wake-up latency: actual − scheduled start of each tick.
    pub plant_wake_latency_us: Percentiles,
    /// Plant compute per tick: wake to the end of the step.
    pub plant_compute_us: Percentiles,
    /// State publish → command send, all robots.
    pub round_trip_us: Percentiles,
    /// State publish → the plant's read of the command (at the next tick), all robots.
    pub command_read_us: Percentiles,
    /// Controller wake-up latency (after the publish in lockstep, after its deadline in free mode).
    pub controller_wake_latency_us: Percentiles,
    /// Controller compute: wake to send.
    pub controller_compute_us: Percentiles,
    /// Heap allocations per tick after warm-up.
    pub allocations_per_tick: Allocations,
    /// Whether SCHED_FIFO and pinning took effect in every real-time process (filled by the
    /// launcher from the processes' reports).
    #[serde(default)]
    pub rt_granted: bool,
    /// Ticks that started after the next deadline had passed.
    pub overruns: u64,
    /// Late commands per robot (1-based order).
    pub late_per_robot: Vec<u32>,
    /// The machine's stalls of the plant (from the plant's report; absent without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant_stalls: Option<PlantStalls>,
    /// Ticks that the plant's own work delayed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub own_overruns: Option<OwnOverruns>,
    /// How far the tick grid slipped in all [ms] (the wall time the run took beyond its
    /// simulated time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip_ms: Option<f64>,
    /// Of it, slipped because of the plant's own work [ms].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip_own_ms: Option<f64>,
    /// The run's wall time over its simulated time (ticks × period).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real_time_factor: Option<f64>,
    /// The recorder's own CPU time by phase (the first recorder instance's), the figure its cost
    /// is judged by.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorder_cpu: Option<RecorderCpu>,
}

/// The recorder's CPU time (its threads', `CLOCK_THREAD_CPUTIME_ID`) by phase, in
/// milliseconds, and per tick recorded (docs/BENCHMARKS.md, "The recorder").
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
pub struct RecorderCpu {
    /// Taking the messages from the subscribers (copies into the inbox).
    pub drain_ms: f64,
    /// Encoding and writing every message of the bag (its own thread, `bag`).
    pub bag_ms: f64,
    /// Assembling complete ticks: the analysis, the relay.
    pub assemble_ms: f64,
    /// Writing the series (CSV) from the bag after the run (cotransport_record::derive): not
    /// part of a tick's work, nor of `per_tick_us`.
    #[serde(default)]
    pub series_after_run_ms: f64,
    /// Flushing `timing.csv` and writing the timing snapshots.
    pub flush_ms: f64,
    /// All of it over the ticks recorded [µs].
    pub per_tick_us: f64,
}

/// Allocations per tick after warm-up.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
pub struct Allocations {
    /// The plant loop.
    pub plant: f64,
    /// The worst controller loop.
    pub controller_max: f64,
}

/// What the recorder saw (`recorder` in the summary).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
pub struct RecorderStats {
    /// Ticks written to the series.
    pub ticks_recorded: u64,
    /// Ticks the plant ran that could not be recorded whole (a state or the telemetry lost).
    pub missed: u64,
    /// Messages written to the MCAP file.
    pub mcap_messages: u64,
}

/// Header of `timing.csv` (one row per tick, nanoseconds; see [`cotransport_core::budget::TickTiming`]).
pub const TIMING_HEADER: &str = "tick,wake_ns,before_publish_ns,round_trip_max_ns,plant_compute_ns,late";

/// Reads a run directory's `timing.csv`.
pub fn read_tick_timing(dir: &Path) -> Result<Vec<cotransport_core::budget::TickTiming>> {
    let t = crate::table::Table::read(&dir.join("timing.csv"))
        .with_context(|| format!("reading {}/timing.csv", dir.display()))?;
    let col = |c: &str| t.col(c).to_vec();
    let (tick, wake, before, rt, compute, late) = (
        col("tick"),
        col("wake_ns"),
        col("before_publish_ns"),
        col("round_trip_max_ns"),
        col("plant_compute_ns"),
        col("late"),
    );
    Ok((0..t.rows())
        .map(|r| cotransport_core::budget::TickTiming {
            tick: tick[r] as u64,
            wake_ns: wake[r] as i64,
            before_publish_ns: before[r] as i64,
            round_trip_max_ns: rt[r] as i64,
            plant_compute_ns: compute[r] as i64,
            late: late[r] as u32,
        })
        .collect())
}
