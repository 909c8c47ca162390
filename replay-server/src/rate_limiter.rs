//! Reverb's `SampleToInsertRatio` rate limiter.
//!
//! With `spi` samples per insert, `diff = inserts * spi - samples` must stay within
//! `[spi * min_size - error_buffer, spi * min_size + error_buffer]`: sampling waits while it
//! would push `diff` below the window (or fewer than `min_size` items were inserted),
//! inserting waits while it would push `diff` above it. Units here are transitions: an
//! episode of T transitions is T inserts, a batch of B is B samples. Episodes are inserted
//! whole, so an insert may overshoot the upper bound by at most one episode (Reverb inserts
//! item by item); the config validation keeps the window wide enough that both sides can
//! always make progress.

#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    samples_per_insert: f64,
    min_size: u64,
    min_diff: f64,
    max_diff: f64,
    inserts: u64,
    samples: u64,
}

impl RateLimiter {
    pub fn new(samples_per_insert: f64, min_size: u64, error_buffer: f64) -> Self {
        let centre = samples_per_insert * min_size as f64;
        Self {
            samples_per_insert,
            min_size,
            min_diff: centre - error_buffer,
            max_diff: centre + error_buffer,
            inserts: 0,
            samples: 0,
        }
    }

    fn diff(&self) -> f64 {
        self.inserts as f64 * self.samples_per_insert - self.samples as f64
    }

    /// Whether one more insert is allowed now.
    pub fn can_insert(&self) -> bool {
        self.inserts < self.min_size || self.diff() + self.samples_per_insert <= self.max_diff
    }

    /// Whether sampling `n` items is allowed now.
    pub fn can_sample(&self, n: u64) -> bool {
        self.inserts >= self.min_size && self.diff() - n as f64 >= self.min_diff
    }

    /// Transitions inserted and sampled so far (a checkpoint keeps them).
    pub fn counts(&self) -> (u64, u64) {
        (self.inserts, self.samples)
    }

    /// Continues from counts of [`Self::counts`].
    pub fn restore(&mut self, inserts: u64, samples: u64) {
        (self.inserts, self.samples) = (inserts, samples);
    }

    pub fn record_insert(&mut self, n: u64) {
        self.inserts += n;
    }

    pub fn record_sample(&mut self, n: u64) {
        self.samples += n;
    }

    pub fn inserts(&self) -> u64 {
        self.inserts
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Samples actually drawn per inserted item so far.
    pub fn observed_ratio(&self) -> f64 {
        if self.inserts == 0 {
            0.0
        } else {
            self.samples as f64 / self.inserts as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_is_sampled_before_min_size() {
        let mut r = RateLimiter::new(4.0, 100, 64.0);
        assert!(!r.can_sample(1));
        r.record_insert(99);
        assert!(!r.can_sample(1));
        r.record_insert(1);
        assert!(r.can_sample(32));
    }

    #[test]
    fn window_arithmetic_matches_reverb() {
        // spi 2, min size 10, error buffer 8: diff must stay in [12, 28].
        let mut r = RateLimiter::new(2.0, 10, 8.0);
        r.record_insert(10); // diff 20
        assert!(r.can_sample(8)); // -> 12
        assert!(!r.can_sample(9)); // -> 11 < 12
        r.record_sample(8); // diff 12
        assert!(r.can_insert()); // -> 14
        r.record_insert(8); // diff 28
        assert!(!r.can_insert()); // -> 30 > 28
        r.record_sample(2); // diff 26
        assert!(r.can_insert()); // -> 28
    }

    #[test]
    fn alternating_producer_and_consumer_keep_the_ratio() {
        let (spi, batch) = (8.0, 32u64);
        let mut r = RateLimiter::new(spi, 256, 2.0 * spi.max(batch as f64));
        // Greedy loop: insert 5-transition episodes when allowed, else sample.
        for _ in 0..100_000 {
            if r.can_sample(batch) {
                r.record_sample(batch);
            } else {
                assert!(r.can_insert(), "deadlock: neither side may proceed");
                r.record_insert(5);
            }
        }
        let expected_samples = r.inserts() as f64 * spi - spi * 256.0;
        assert!(
            (r.samples() as f64 - expected_samples).abs()
                <= 2.0 * spi.max(batch as f64) + 5.0 * spi
        );
    }
}
