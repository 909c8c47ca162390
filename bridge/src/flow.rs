//! Which weight version may cross the link now (throttled, latest-only). Whether an
//! episode is new, and the windows of unacknowledged episodes, are `wire::delivery`'s.

use std::time::{Duration, Instant};

/// Latest-only, throttled forwarding of policy weights (`[bridge]` in the config).
///
/// A version is sent once it is at least `every_updates` newer than the last one sent and
/// `every` has passed since then; a newer version offered meanwhile replaces the waiting one
/// (counted as superseded). A version older than the last one sent means the learner started
/// afresh: it is sent at once.
pub struct WeightThrottle<T> {
    every_updates: u64,
    every: Duration,
    last_sent: Option<(u64, Instant)>,
    waiting: Option<(u64, T)>,
    superseded: u64,
}

impl<T> WeightThrottle<T> {
    pub fn new(every_updates: u64, every: Duration) -> Self {
        Self {
            every_updates,
            every,
            last_sent: None,
            waiting: None,
            superseded: 0,
        }
    }

    /// Offers a newly published version; `message` is what would be sent.
    pub fn offer(&mut self, version: u64, message: T) {
        if let Some((v, _)) = &self.waiting {
            if *v >= version && version >= self.last_sent.map_or(0, |(v, _)| v) {
                return; // not newer than what already waits
            }
            self.superseded += 1;
        }
        self.waiting = Some((version, message));
    }

    /// The version to send now, if one waits and its time has come.
    pub fn poll(&mut self, now: Instant) -> Option<(u64, T)> {
        let version = self.waiting.as_ref()?.0;
        let due = match self.last_sent {
            None => true,
            Some((last, _)) if version < last => true,
            Some((last, _)) if version == last => {
                self.waiting = None; // the same version again (e.g. a learner restarted from it)
                return None;
            }
            Some((last, at)) => {
                version - last >= self.every_updates && now.duration_since(at) >= self.every
            }
        };
        if !due {
            return None;
        }
        self.last_sent = Some((version, now));
        self.waiting.take()
    }

    /// Versions replaced by a newer one before they were sent.
    pub fn superseded(&self) -> u64 {
        self.superseded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn throttle_sends_the_first_version_then_waits_for_both_spacings() {
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        let mut t = WeightThrottle::new(100, s);
        t.offer(10, "a");
        assert_eq!(t.poll(t0), Some((10, "a")));
        assert_eq!(t.poll(t0), None, "nothing waits");
        t.offer(50, "b");
        assert_eq!(t.poll(t0 + 2 * s), None, "only 40 updates newer");
        t.offer(110, "c");
        assert_eq!(t.superseded(), 1);
        assert_eq!(t.poll(t0 + s / 2), None, "100 updates newer but too soon");
        assert_eq!(t.poll(t0 + s), Some((110, "c")));
    }

    #[test]
    fn throttle_keeps_the_newest_and_handles_restarted_learners() {
        let t0 = Instant::now();
        let mut t = WeightThrottle::new(0, Duration::ZERO);
        t.offer(5, 'x');
        t.offer(7, 'y');
        t.offer(6, 'z'); // older than what waits: ignored
        assert_eq!(t.poll(t0), Some((7, 'y')));
        t.offer(7, 'y');
        assert_eq!(t.poll(t0), None, "the same version is not sent twice");
        t.offer(3, 'n'); // a learner that started afresh
        assert_eq!(t.poll(t0), Some((3, 'n')));
    }

    #[test]
    fn zero_spacings_forward_every_version() {
        let t0 = Instant::now();
        let mut t = WeightThrottle::new(0, Duration::ZERO);
        for v in 1..5u64 {
            t.offer(v, v);
            assert_eq!(t.poll(t0), Some((v, v)));
        }
        assert_eq!(t.superseded(), 0);
    }
}
