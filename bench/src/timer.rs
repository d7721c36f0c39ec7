//! The bare timer loop, cyclictest's method in-process: the runtime's [`Ticker`] on an
//! absolute grid of deadlines, wake-up latency (woke − deadline) recorded per tick. It is the
//! floor under every loop of the runtime: a plant tick can never start earlier than this.

use cotransport_runtime::alloc;
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::{monotonic_ns, Ticker};
use serde::{Deserialize, Serialize};

use crate::BenchError;

/// Ticks slept before the recorded ones (caches, page tables, the timer's own first wake-up).
pub const WARMUP_TICKS: u64 = 10;

/// A timer run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TimerResult {
    /// Period, ns.
    pub period_ns: u64,
    /// Recorded ticks (after [`WARMUP_TICKS`]).
    pub ticks: u64,
    /// Wake-up latency per recorded tick.
    #[serde(with = "crate::hist::serde_base64")]
    pub latency: LatencyHistogram,
    /// Heap allocations during the recorded ticks; `None` when the process does not count
    /// them (no counting allocator installed).
    pub allocations_in_loop: Option<u64>,
    /// What the real-time request got.
    pub granted: RtGranted,
}

impl TimerResult {
    /// JSON, the histogram losslessly encoded ([`crate::hist`]).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a TimerResult serializes")
    }

    /// Reads what [`TimerResult::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, BenchError> {
        Ok(serde_json::from_str(text)?)
    }
}

/// Applies `rt` to the calling thread (and `mlockall` to the process), then sleeps on
/// [`WARMUP_TICKS`]` + ticks` absolute deadlines `period_ns` apart, recording the wake-up
/// latency of the last `ticks`. The calling thread keeps the real-time settings afterwards.
/// The loop does not allocate.
pub fn measure(period_ns: u64, ticks: u64, rt: &RtRequest) -> Result<TimerResult, BenchError> {
    if period_ns == 0 {
        return Err(BenchError::BadConfig("the timer period must be positive".into()));
    }
    let counting = alloc::counting();
    let mut latency = LatencyHistogram::new();
    let granted = rt::apply(rt)?;
    let ticker = Ticker { epoch_ns: monotonic_ns() + period_ns, period_ns };
    for k in 0..WARMUP_TICKS {
        ticker.wait(k);
    }
    alloc::arm();
    let before = alloc::allocations();
    for k in WARMUP_TICKS..WARMUP_TICKS + ticks {
        let (_, late_ns) = ticker.wait(k);
        latency.record_ns(late_ns);
    }
    let allocations = alloc::allocations() - before;
    Ok(TimerResult { period_ns, ticks, latency, allocations_in_loop: counting.then_some(allocations), granted })
}

/// [`measure`]'s histogram alone.
pub fn run(period_ns: u64, ticks: u64, rt: &RtRequest) -> Result<LatencyHistogram, BenchError> {
    measure(period_ns, ticks, rt).map(|r| r.latency)
}
