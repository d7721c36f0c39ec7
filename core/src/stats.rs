//! Timing statistics in HdrHistogram: full latency distributions (never the mean alone),
//! their percentiles, and HdrHistogram interval logs that standard tools read.

use std::io::{self, Write};

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest latency a histogram holds exactly: 60 s (larger values saturate).
pub const MAX_NS: u64 = 60_000_000_000;

/// A latency distribution in nanoseconds, 3 significant digits, 1 ns to 60 s. Recording never
/// allocates (the buckets are sized at creation).
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    h: Histogram<u64>,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Percentiles of a distribution in microseconds, and its count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Median [µs].
    pub p50: f64,
    /// 90th percentile [µs].
    pub p90: f64,
    /// 99th percentile [µs].
    pub p99: f64,
    /// 99.9th percentile [µs].
    pub p999: f64,
    /// Largest value [µs].
    pub max: f64,
    /// Number of values.
    pub count: u64,
}

impl LatencyHistogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self { h: Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid bounds") }
    }

    /// Records one latency; negative values count as 0, values beyond 60 s as 60 s.
    #[inline]
    pub fn record_ns(&mut self, ns: i64) {
        self.h.saturating_record(ns.max(0) as u64);
    }

    /// Records `n` values of `ns` at once (negative values count as 0).
    #[inline]
    pub fn record_n_ns(&mut self, ns: i64, n: u64) {
        // (A zero count would still move the histogram's min and max.)
        if n > 0 {
            self.h.saturating_record_n(ns.max(0) as u64, n);
        }
    }

    /// Adds every value of `other`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        self.h.add(&other.h).expect("same bounds");
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.h.len()
    }

    /// The value at `quantile` (0–1) [ns].
    pub fn quantile_ns(&self, quantile: f64) -> u64 {
        self.h.value_at_quantile(quantile)
    }

    /// Largest value [ns].
    pub fn max_ns(&self) -> u64 {
        self.h.max()
    }

    /// Percentiles in microseconds.
    pub fn percentiles(&self) -> Percentiles {
        if self.h.is_empty() {
            return Percentiles::default();
        }
        let us = |ns: u64| ns as f64 / 1e3;
        Percentiles {
            p50: us(self.h.value_at_quantile(0.5)),
            p90: us(self.h.value_at_quantile(0.9)),
            p99: us(self.h.value_at_quantile(0.99)),
            p999: us(self.h.value_at_quantile(0.999)),
            max: us(self.h.max()),
            count: self.h.len(),
        }
    }

    /// `(value [µs], percentile [0–100])` pairs of the distribution, for percentile plots.
    pub fn percentile_curve(&self) -> Vec<(f64, f64)> {
        if self.h.is_empty() {
            return Vec::new();
        }
        self.h
            .iter_quantiles(2)
            .map(|v| (self.h.highest_equivalent(v.value_iterated_to()) as f64 / 1e3, v.quantile_iterated_to() * 100.0))
            .collect()
    }

    /// The underlying histogram.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.h
    }

    /// Wraps a histogram read back from a log (its values in nanoseconds).
    pub fn from_histogram(h: &Histogram<u64>) -> Self {
        let mut out = Self::new();
        for v in h.iter_recorded() {
            out.h.saturating_record_n(v.value_iterated_to(), v.count_at_value());
        }
        out
    }
}

/// Writes tagged histograms as one HdrHistogram interval log (readable by `HistogramLogProcessor`
/// and the HdrHistogram libraries), values in nanoseconds.
pub fn write_interval_log(
    out: &mut impl Write,
    duration_s: f64,
    histograms: &[(&str, &LatencyHistogram)],
) -> io::Result<()> {
    let mut ser = V2DeflateSerializer::new();
    let start = std::time::SystemTime::now();
    let mut log = IntervalLogWriterBuilder::new()
        .add_comment("cotransport timing, values in nanoseconds")
        .with_start_time(start)
        .with_base_time(start)
        .with_max_value_divisor(1e3)
        .begin_log_with(out, &mut ser)?;
    for (tag, h) in histograms {
        let tag = Tag::new(tag).ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, format!("bad tag {tag}")))?;
        log.write_histogram(
            h.histogram(),
            std::time::Duration::ZERO,
            std::time::Duration::from_secs_f64(duration_s),
            Some(tag),
        )
        .map_err(|e| io::Error::other(format!("{e:?}")))?;
    }
    Ok(())
}

/// Reads the tagged histograms of an interval log written by [`write_interval_log`].
pub fn read_interval_log(text: &[u8]) -> io::Result<Vec<(String, LatencyHistogram)>> {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let mut de = Deserializer::new();
    let mut out = Vec::new();
    for entry in IntervalLogIterator::new(text) {
        let entry = entry.map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("{e:?}")))?;
        if let LogEntry::Interval(ih) = entry {
            let bytes = base64_decode(ih.encoded_histogram())
                .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "bad base64 in the log"))?;
            let h: Histogram<u64> = de
                .deserialize(&mut bytes.as_slice())
                .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("{e:?}")))?;
            let tag = ih.tag().map(|t| t.as_str().to_string()).unwrap_or_default();
            out.push((tag, LatencyHistogram::from_histogram(&h)));
        }
    }
    Ok(out)
}

/// Standard base64 (the interval log's encoding) without a dependency.
fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        })
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=' && !c.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= val(c)? << (18 - 6 * i);
        }
        let n = chunk.len() * 6 / 8;
        for i in 0..n {
            out.push((acc >> (16 - 8 * i)) as u8);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_samples() {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000 {
            h.record_ns(us * 1000);
        }
        let p = h.percentiles();
        assert_eq!(p.count, 1000);
        let close = |a: f64, b: f64| (a - b).abs() <= b * 1e-3;
        assert!(close(p.p50, 500.0), "{p:?}");
        assert!(close(p.p90, 900.0), "{p:?}");
        assert!(close(p.p99, 990.0), "{p:?}");
        assert!(close(p.p999, 999.0), "{p:?}");
        assert!(close(p.max, 1000.0), "{p:?}");
        h.record_ns(-5);
        assert_eq!(h.count(), 1001);
        let mut g = LatencyHistogram::new();
        g.merge(&h);
        assert_eq!(g.count(), 1001);
        assert_eq!(LatencyHistogram::new().percentiles(), Percentiles::default());
    }

    #[test]
    fn interval_log_is_written() {
        let mut h = LatencyHistogram::new();
        h.record_ns(42_000);
        let mut buf = Vec::new();
        write_interval_log(&mut buf, 1.0, &[("plant_wake", &h)]).unwrap();
        let text = String::from_utf8(buf.clone()).unwrap();
        assert!(text.contains("#[StartTime:") && text.contains("Tag=plant_wake,"), "{text}");
        let back = read_interval_log(&buf).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].0, "plant_wake");
        assert_eq!(back[0].1.count(), 1);
        assert_eq!(back[0].1.percentiles(), h.percentiles());
    }
}
