//! What every role reports the same way: rejected messages (counted always, logged at
//! powers of two, so a hostile flood never becomes a log flood) and percentiles of a
//! window's samples.

use std::collections::HashMap;
use std::fmt::Display;
use tracing::warn;

/// Logs the `n`-th rejection of a `what` (1-based) when `n` is a power of two.
pub fn warn_rejected(what: &str, n: u64, reason: &str, detail: &dyn Display) {
    if n.is_power_of_two() {
        warn!(what, reason, count = n, "rejected {what}: {detail}");
    }
}

/// Rejected messages of one kind, counted by reason.
#[derive(Debug)]
pub struct Rejections {
    what: &'static str,
    by_reason: HashMap<&'static str, u64>,
    total: u64,
}

impl Rejections {
    /// Counts for messages called `what` in the log ("batch", "episode", ...).
    pub fn new(what: &'static str) -> Self {
        Self {
            what,
            by_reason: HashMap::new(),
            total: 0,
        }
    }

    pub fn count(&mut self, reason: &'static str, detail: &dyn Display) {
        self.total += 1;
        let n = self.by_reason.entry(reason).or_default();
        *n += 1;
        warn_rejected(self.what, *n, reason, detail);
    }

    pub fn total(&self) -> u64 {
        self.total
    }
}

/// The `q`-quantile of `values` by nearest rank (sorts them in place); NaN when empty.
pub fn percentile(values: &mut [f32], q: f32) -> f32 {
    if values.is_empty() {
        return f32::NAN;
    }
    values.sort_unstable_by(f32::total_cmp);
    values[((values.len() - 1) as f32 * q).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&mut v, 0.5), 3.0);
        assert_eq!(percentile(&mut v, 0.0), 1.0);
        assert_eq!(percentile(&mut v, 1.0), 5.0);
        assert_eq!(percentile(&mut v, 0.9), 5.0);
        assert!(percentile(&mut [], 0.5).is_nan());
    }

    #[test]
    fn rejections_count_every_one_by_reason() {
        let mut r = Rejections::new("batch");
        for _ in 0..5 {
            r.count("shape", &"bad shape");
        }
        r.count("nan", &"NaN");
        assert_eq!(r.total(), 6);
        assert_eq!(r.by_reason["shape"], 5);
    }
}
