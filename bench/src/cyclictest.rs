//! rt-tests' `cyclictest`, the reference for timer wake-up latency, where it is installed:
//! run with a histogram and read back into a [`LatencyHistogram`], so that it compares
//! directly with [`crate::timer`].

use std::path::PathBuf;
use std::process::Command;

use cotransport_runtime::stats::LatencyHistogram;

use crate::hist::record_n;
use crate::machine::which;
use crate::BenchError;

/// Histogram range asked of cyclictest (µs): latencies at or above it are overflows.
pub const MAX_US: u64 = 10_000;

/// Where `cyclictest` is on `PATH`, if anywhere.
pub fn path() -> Option<PathBuf> {
    which("cyclictest")
}

/// Runs `cyclictest -m -a CORE -p PRIORITY -i INTERVAL_US -l LOOPS -q -h MAX_US --default-system`
/// (one thread, memory locked, pinned, SCHED_FIFO, absolute `clock_nanosleep`) and returns its latency
/// histogram; `None` when cyclictest is not installed. It needs the privileges SCHED_FIFO
/// and `mlockall` need; refused, it exits with an error, reported as
/// [`BenchError::Cyclictest`].
pub fn run(core: usize, priority: u8, interval_us: u64, loops: u64) -> Result<Option<LatencyHistogram>, BenchError> {
    let Some(exe) = path() else { return Ok(None) };
    if interval_us == 0 || loops == 0 {
        return Err(BenchError::BadConfig("cyclictest needs a positive interval and loop count".into()));
    }
    let out = Command::new(&exe)
        .args(["-m", "-a", &core.to_string(), "-p", &priority.to_string(), "-i", &interval_us.to_string()])
        .args(["-l", &loops.to_string(), "-q", "-h", &MAX_US.to_string()])
        // By default cyclictest writes 0 to /dev/cpu_dma_latency, which on this VM turns the
        // guest's haltpoll idle off and halves its wake-up latency: it would measure another
        // power setting, not another method. The runtime and the bare timer loop leave the
        // system's setting alone, so cyclictest does too.
        .arg("--default-system")
        .output()
        .map_err(|e| BenchError::Cyclictest {
            what: format!("{} could not be run", exe.display()),
            detail: e.to_string(),
        })?;
    if !out.status.success() {
        return Err(BenchError::Cyclictest {
            what: format!("exited with {}", out.status),
            detail: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    parse(&String::from_utf8_lossy(&out.stdout)).map(Some)
}

/// Reads cyclictest's `-h` output (not `-H`'s, whose extra total column would count twice):
/// one line per 1 µs bucket, `BUCKET COUNT…` (a count column per thread), and the `#` summary
/// lines. Bucket `b` (latency in `[b, b+1)` µs, truncated as cyclictest truncates) is recorded
/// at `b` µs; overflows (latencies at or above the histogram range) are recorded at the
/// largest reported `# Max Latencies` (an upper bound for each of them), or at the range's
/// end if the maximum is missing. All threads are merged.
pub fn parse(text: &str) -> Result<LatencyHistogram, BenchError> {
    let mut h = LatencyHistogram::new();
    let mut buckets = 0_u64;
    let mut overflows = 0_u64;
    let mut max_us: Option<u64> = None;
    let numbers = |s: &str| -> Result<Vec<u64>, BenchError> {
        s.split_whitespace()
            .map(|t| t.parse::<u64>().map_err(|_| BenchError::CyclictestOutput(format!("'{t}' in line '{s}'"))))
            .collect()
    };
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(comment) = line.strip_prefix('#') {
            let comment = comment.trim();
            if let Some(rest) = comment.strip_prefix("Max Latencies:") {
                max_us = numbers(rest)?.into_iter().max();
            } else if let Some(rest) = comment.strip_prefix("Histogram Overflows:") {
                overflows = numbers(rest)?.into_iter().sum();
            }
            continue;
        }
        let v = numbers(line)?;
        if v.len() < 2 {
            return Err(BenchError::CyclictestOutput(format!("bucket line '{line}' has no count")));
        }
        let bucket = v[0];
        buckets = buckets.max(bucket + 1);
        record_n(&mut h, (bucket * 1000) as i64, v[1..].iter().sum());
    }
    if buckets == 0 && overflows == 0 {
        return Err(BenchError::CyclictestOutput("no histogram lines (was it run with -h?)".into()));
    }
    let overflow_at_us = max_us.unwrap_or(buckets).max(buckets);
    record_n(&mut h, (overflow_at_us * 1000) as i64, overflows);
    Ok(h)
}
