use hdrhistogram::Histogram;

/// A latency histogram in ns, 1 ns .. 10 s at 3 significant digits, allocated up front:
/// recording never allocates (out-of-range values are clamped and counted).
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    clamped: u64,
}

const HIGHEST_NS: u64 = 10_000_000_000;

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram.
    pub fn new() -> Self {
        // Bounds are constants that hdrhistogram accepts (1 ≤ low, high ≥ 2·low, sigfig ≤ 5).
        let hist = Histogram::new_with_bounds(1, HIGHEST_NS, 3)
            .unwrap_or_else(|_| unreachable!("constant bounds are valid"));
        Self { hist, clamped: 0 }
    }

    /// Record a value in ns (negative differences are recorded as 0 → clamped to 1).
    #[inline]
    pub fn record(&mut self, ns: i64) {
        let v = ns.clamp(1, HIGHEST_NS as i64) as u64;
        if v as i64 != ns {
            self.clamped += 1;
        }
        self.hist.saturating_record(v);
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Value at quantile q ∈ [0, 1] in ns.
    pub fn quantile(&self, q: f64) -> u64 {
        self.hist.value_at_quantile(q)
    }

    /// Max in ns.
    pub fn max(&self) -> u64 {
        self.hist.max()
    }

    /// The underlying histogram (for merging and serialisation).
    pub fn inner(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// Recorded values as (value ns, count) pairs, for merging and plotting (allocates: call
    /// after the loop).
    pub fn buckets(&self) -> Vec<(u64, u64)> {
        self.hist
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), v.count_at_value()))
            .collect()
    }

    /// Summary with every percentile the reports use (ns).
    pub fn to_json(&self) -> serde_json::Value {
        if self.is_empty() {
            return serde_json::json!({ "count": 0 });
        }
        serde_json::json!({
            "count": self.len(),
            "min": self.hist.min(),
            "mean": self.hist.mean(),
            "p50": self.quantile(0.5),
            "p90": self.quantile(0.9),
            "p99": self.quantile(0.99),
            "p99_9": self.quantile(0.999),
            "p99_99": self.quantile(0.9999),
            "max": self.max(),
            "clamped": self.clamped,
        })
    }
}
