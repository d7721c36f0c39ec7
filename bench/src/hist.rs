//! Lossless text form of a [`LatencyHistogram`]: HdrHistogram's V2 format with deflate
//! (the format of HdrHistogram interval logs, readable by every HdrHistogram library), in
//! standard base64. Every bucket count survives, so every percentile, the minimum and the
//! maximum of the decoded histogram equal the original's.

use base64::engine::general_purpose::STANDARD;
use base64::Engine;
use cotransport_runtime::stats::LatencyHistogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2DeflateSerializer};
use hdrhistogram::Histogram;

use crate::BenchError;

/// Encodes `h` as base64 of its V2 + deflate serialization.
pub fn encode(h: &LatencyHistogram) -> String {
    let mut bytes = Vec::new();
    V2DeflateSerializer::new()
        .serialize(h.histogram(), &mut bytes)
        // Writing to memory cannot fail, and u64 counts always fit the format.
        .expect("serializing a histogram to memory");
    STANDARD.encode(bytes)
}

/// Decodes what [`encode`] produced (or any V2 / V2 + deflate histogram in base64).
pub fn decode(text: &str) -> Result<LatencyHistogram, BenchError> {
    let bytes = STANDARD.decode(text.trim()).map_err(|e| BenchError::Histogram(format!("not base64: {e}")))?;
    let h: Histogram<u64> = Deserializer::new()
        .deserialize(&mut bytes.as_slice())
        .map_err(|e| BenchError::Histogram(format!("not an HdrHistogram V2 blob: {e:?}")))?;
    Ok(from_histogram(&h))
}

/// Records `n` values of `ns` (the runtime's histogram records one at a time; O(`n`)).
pub fn record_n(h: &mut LatencyHistogram, ns: i64, n: u64) {
    h.record_n_ns(ns, n);
}

/// A [`LatencyHistogram`] with the values of `h`: each bucket's count recorded at the
/// bucket's highest equivalent value, which falls in the same bucket of a histogram with the
/// same precision (3 digits) — the runtime's. Takes time proportional to `h.len()`.
pub fn from_histogram(h: &Histogram<u64>) -> LatencyHistogram {
    LatencyHistogram::from_histogram(h)
}

/// `#[serde(with = "crate::hist::serde_base64")]` for a [`LatencyHistogram`] field: the histogram
/// as its [`encode`]d string.
pub mod serde_base64 {
    use cotransport_runtime::stats::LatencyHistogram;
    use serde::{Deserialize, Deserializer, Serializer};

    /// Serializes as [`super::encode`]'s string.
    pub fn serialize<S: Serializer>(h: &LatencyHistogram, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&super::encode(h))
    }

    /// Deserializes with [`super::decode`].
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<LatencyHistogram, D::Error> {
        let text = String::deserialize(d)?;
        super::decode(&text).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_is_lossless() {
        let mut h = LatencyHistogram::new();
        for (i, ns) in
            [0_i64, 1, 999, 1_000, 1_234, 17_771, 17_772, 250_000, 3_000_000, 59_999_999_999].iter().enumerate()
        {
            record_n(&mut h, *ns, i as u64 + 1);
        }
        let text = encode(&h);
        let back = decode(&text).unwrap();
        assert_eq!(back.histogram(), h.histogram());
        assert_eq!(back.count(), h.count());
        assert_eq!(back.max_ns(), h.max_ns());
        assert_eq!(back.histogram().min(), h.histogram().min());
        for q in [0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0] {
            assert_eq!(back.quantile_ns(q), h.quantile_ns(q), "quantile {q}");
        }
        // Encoding the decoded histogram again gives the same text.
        assert_eq!(encode(&back), text);
        let empty = decode(&encode(&LatencyHistogram::new())).unwrap();
        assert_eq!(empty.count(), 0);
    }

    #[test]
    fn garbage_is_refused() {
        assert!(matches!(decode("not base64!"), Err(BenchError::Histogram(_))));
        assert!(matches!(decode("aGVsbG8gd29ybGQ="), Err(BenchError::Histogram(_))));
    }
}
