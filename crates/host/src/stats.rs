//! Fixed-memory percentiles for long live runs.
//!
//! A loop at 1 kHz measures a million latencies in under 17 minutes; keeping them all to sort
//! at exit would grow without bound. [`Histogram`] counts values in linear buckets of a fixed
//! resolution up to a ceiling (with the exact maximum kept aside), so a percentile is exact to
//! one bucket whatever the run's length.

/// Counts of non-negative values in buckets of `resolution` up to `ceiling`.
#[derive(Clone, PartialEq)]
pub struct Histogram {
    resolution: f64,
    buckets: Vec<u32>,
    /// Values at or above the ceiling (and non-finite ones).
    overflow: u64,
    /// Non-finite values (counted, not summed).
    non_finite: u64,
    count: u64,
    sum: f64,
    max: f64,
}

impl Histogram {
    /// Buckets of `resolution` covering `[0, ceiling)`; e.g. `(1e-6, 0.1)`: 1 µs up to 100 ms
    /// in 400 kB. Degenerate arguments give a single bucket.
    pub fn new(resolution: f64, ceiling: f64) -> Self {
        let n = if resolution > 0.0 && ceiling > resolution {
            (ceiling / resolution).ceil().min(1e7) as usize
        } else {
            1
        };
        Self {
            resolution: if resolution > 0.0 { resolution } else { 1.0 },
            buckets: vec![0; n],
            overflow: 0,
            non_finite: 0,
            count: 0,
            sum: 0.0,
            max: 0.0,
        }
    }

    /// Adds one value (negative values count as zero).
    pub fn record(&mut self, value: f64) {
        self.count += 1;
        if !value.is_finite() {
            self.overflow += 1;
            self.non_finite += 1;
            return;
        }
        let v = value.max(0.0);
        self.sum += v;
        self.max = self.max.max(v);
        let i = (v / self.resolution) as usize;
        match self.buckets.get_mut(i) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest finite value recorded (0 if none).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Mean of the finite values (0 if none).
    pub fn mean(&self) -> f64 {
        let finite = self.count.saturating_sub(self.non_finite);
        if finite == 0 {
            0.0
        } else {
            self.sum / finite as f64
        }
    }

    /// The `p`-th percentile (`p` in [0, 100]) by the workspace's one definition
    /// ([`mpcc::metrics::percentile`]: linear interpolation between the closest ranks, rank
    /// `p/100·(n − 1)`), each rank's value being the centre of its bucket (or the maximum,
    /// beyond the ceiling): exact to one bucket. 0 when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = p.clamp(0.0, 100.0) / 100.0 * (self.count - 1) as f64;
        let (lo, hi) = (rank.floor() as u64, rank.ceil() as u64);
        let (a, b) = (self.value_at(lo), self.value_at(hi));
        a + (rank - lo as f64) * (b - a)
    }

    /// The value of 0-based rank `rank` among the recorded values, to one bucket.
    fn value_at(&self, rank: u64) -> f64 {
        let mut seen = 0u64;
        for (i, &b) in self.buckets.iter().enumerate() {
            seen += u64::from(b);
            if seen > rank {
                return ((i as f64 + 0.5) * self.resolution).min(self.max);
            }
        }
        self.max
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.count)
            .field("median", &self.percentile(50.0))
            .field("p99", &self.percentile(99.0))
            .field("max", &self.max)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_exact_to_a_bucket() {
        let mut h = Histogram::new(1e-6, 0.1);
        for i in 1..=1000 {
            h.record(f64::from(i) * 1e-6);
        }
        assert_eq!(h.count(), 1000);
        assert!(
            (h.percentile(50.0) - 500e-6).abs() <= 1e-6,
            "{}",
            h.percentile(50.0)
        );
        assert!((h.percentile(99.0) - 990e-6).abs() <= 1e-6);
        assert!((h.max() - 1000e-6).abs() < 1e-12);
        assert!((h.mean() - 500.5e-6).abs() < 1e-9);
    }

    #[test]
    fn the_definition_is_the_workspace_one_to_a_bucket() {
        // Deterministic, unevenly spread values (a xorshift stream).
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut values = Vec::new();
        let mut h = Histogram::new(1e-6, 0.1);
        for _ in 0..2_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = (x % 30_000) as f64 * 1e-6 * ((x >> 40) % 3 + 1) as f64;
            values.push(v);
            h.record(v);
        }
        for p in [0.0, 10.0, 50.0, 90.0, 99.0, 99.9, 100.0] {
            let exact = mpcc::metrics::percentile(&mut values.clone(), p);
            assert!(
                (h.percentile(p) - exact).abs() <= 1e-6,
                "p{p}: {} vs {exact}",
                h.percentile(p)
            );
        }
    }

    #[test]
    fn values_past_the_ceiling_report_the_maximum() {
        let mut h = Histogram::new(1e-3, 1.0);
        h.record(0.5);
        h.record(7.0);
        assert_eq!(h.percentile(100.0), 7.0);
        assert!((h.percentile(0.0) - 0.5005).abs() < 1e-9);
        assert!((h.percentile(50.0) - (0.5005 + 7.0) / 2.0).abs() < 1e-9);
        assert_eq!(Histogram::new(1.0, 1.0).percentile(50.0), 0.0);
    }
}
