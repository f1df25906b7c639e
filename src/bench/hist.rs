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

#[cfg(test)]
mod tests {
    use super::{add_buckets, new_hist, percentiles, ratio};

    #[test]
    fn percentiles_of_one_to_a_thousand_us() {
        let mut h = new_hist();
        for us in 1..=1000u64 {
            h.record(us * 1000).unwrap();
        }
        let p = percentiles(&h);
        assert_eq!(p.count, 1000);
        assert_eq!(p.min, 1000);
        // 3 significant digits: each value is within 0.1 % of the exact one.
        let near = |v: u64, exact: u64| (v as f64 - exact as f64).abs() <= exact as f64 * 1e-3;
        assert!(near(p.p50, 500_000), "p50 {}", p.p50);
        assert!(near(p.p90, 900_000), "p90 {}", p.p90);
        assert!(near(p.p99, 990_000), "p99 {}", p.p99);
        assert!(near(p.max, 1_000_000), "max {}", p.max);
        assert!((p.mean - 500_500.0).abs() < 500.0, "mean {}", p.mean);
        assert_eq!(p.clamped, 0);
    }

    #[test]
    fn percentiles_of_nothing_are_all_zero() {
        assert_eq!(percentiles(&new_hist()), Default::default());
    }

    #[test]
    fn buckets_are_value_count_pairs_and_zero_counts_as_one_ns() {
        let mut h = new_hist();
        let buckets = serde_json::json!([[1500, 2], [0, 1], ["bad", 3]]);
        add_buckets(&mut h, &buckets, 1);
        assert_eq!(h.len(), 3);
        assert_eq!(h.min(), 1);
        assert_eq!(h.count_at(1500), 2);
        // Scaled (us to ns).
        let mut h = new_hist();
        add_buckets(&mut h, &serde_json::json!([[7, 4]]), 1000);
        assert_eq!((h.len(), h.min()), (4, 7000));
        // Not an array: nothing.
        add_buckets(&mut h, &serde_json::json!({"7": 4}), 1000);
        assert_eq!(h.len(), 4);
    }

    #[test]
    fn ratio_is_none_against_zero() {
        assert_eq!(ratio(3, 2), Some(1.5));
        assert_eq!(ratio(0, 4), Some(0.0));
        assert_eq!(ratio(1, 0), None);
    }
}
