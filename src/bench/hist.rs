//! Latency histograms [ns] and the figures taken of them.

use fuzzyloop_rt::Percentiles;
use hdrhistogram::Histogram;
use serde_json::Value;

pub(super) fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3)
        .unwrap_or_else(|_| unreachable!("constant bounds are valid"))
}

pub(super) fn add_buckets(h: &mut Histogram<u64>, buckets: &Value, scale: u64) {
    if let Some(arr) = buckets.as_array() {
        for b in arr {
            if let (Some(v), Some(c)) = (b[0].as_u64(), b[1].as_u64()) {
                h.saturating_record_n((v * scale).max(1), c);
            }
        }
    }
}

/// Every percentile of a histogram in ns (all 0 when empty).
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    Percentiles {
        count: h.len(),
        min: h.min(),
        mean: h.mean(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p99_9: h.value_at_quantile(0.999),
        p99_99: h.value_at_quantile(0.9999),
        max: h.max(),
        clamped: 0,
    }
}

pub(super) fn ratio(x: u64, y: u64) -> Option<f64> {
    (y > 0).then(|| x as f64 / y as f64)
}
