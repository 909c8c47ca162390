//! Episode delivery between a sender and the replay server, whatever carries it: per
//! (actor, incarnation) sequence numbers tell new episodes from repeats, a sender keeps a
//! window of unacknowledged episodes to send again, and the receiver's acknowledgements
//! are the highest sequence taken per incarnation. The zenoh bridge uses all three.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

/// Whether an episode from the link is new: per (actor, incarnation), sequence numbers must
/// increase. Repeats are duplicates (dropped); jumps count the episodes that went missing on
/// the way (sessions lost with data in flight).
#[derive(Default)]
pub struct EpisodeSequences {
    last: HashMap<(u64, u64), u64>,
}

#[derive(Debug, PartialEq, Eq)]
pub enum Admission {
    New {
        missing: u64,
    },
    Duplicate,
    /// ([`EpisodeSequences::admit_next`]) Not the next one of its incarnation: an earlier
    /// episode is missing and this one waits for it to be sent again.
    OutOfOrder {
        expected: u64,
    },
}

impl EpisodeSequences {
    /// (actor, incarnation, highest sequence) of every incarnation seen, in no order.
    pub fn entries(&self) -> impl Iterator<Item = EpisodeId> + '_ {
        self.last.iter().map(|(&(a, i), &s)| (a, i, s))
    }

    /// Sequences as [`Self::entries`] listed them.
    pub fn from_entries(entries: impl IntoIterator<Item = EpisodeId>) -> Self {
        Self {
            last: entries.into_iter().map(|(a, i, s)| ((a, i), s)).collect(),
        }
    }

    /// Admits only the next episode of its incarnation (sequence 0 for an incarnation never
    /// seen): a receiver that acknowledges the highest sequence it holds must hold every
    /// one below it, so a gap (episodes lost with a crashed receiver) is refused until the
    /// sender fills it by sending its window again, in order.
    pub fn admit_next(&mut self, sender: u64, incarnation: u64, sequence: u64) -> Admission {
        let expected = self
            .last
            .get(&(sender, incarnation))
            .map_or(0, |&last| last + 1);
        match sequence.cmp(&expected) {
            std::cmp::Ordering::Less => Admission::Duplicate,
            std::cmp::Ordering::Greater => Admission::OutOfOrder { expected },
            std::cmp::Ordering::Equal => {
                self.last.insert((sender, incarnation), sequence);
                Admission::New { missing: 0 }
            }
        }
    }

    pub fn admit(&mut self, sender: u64, incarnation: u64, sequence: u64) -> Admission {
        match self.last.insert((sender, incarnation), sequence) {
            // First sight of this incarnation: earlier episodes may have come through an
            // earlier bridge, so nothing counts as missing.
            None => Admission::New { missing: 0 },
            Some(last) if sequence <= last => {
                self.last.insert((sender, incarnation), last);
                Admission::Duplicate
            }
            Some(last) => Admission::New {
                missing: sequence - last - 1,
            },
        }
    }
}

/// (actor id, incarnation, sequence) of one episode.
pub type EpisodeId = (u64, u64, u64);

/// A sender's window of episodes sent but not yet acknowledged (the zenoh bridge's remote
/// side, toward the hub's replay server).
///
/// Why a window on top of zenoh's own flow control: under the rate limiter's backpressure
/// the replay server takes episodes slowly for minutes on end. Letting zenoh's `Block`
/// carry that fills every buffer between the two hosts (zenoh queues, both TCP buffers)
/// with stale episodes, and once one put has waited longer than zenoh's
/// `wait_before_close` the session is closed with all of them. Measured here without the
/// window: the remote bridge had put 3345 episodes into zenoh while the replay server took
/// 88, then zenoh logged "Unable to push non droppable network message ... Closing
/// transport". With at most `capacity` episodes in flight the pipe stays shallow.
///
/// Episodes stay in the window (bytes included) until acknowledged, so that the ones a
/// broken session swallowed are sent again; the hub drops the repeats by sequence number.
pub struct SendWindow<T = Vec<u8>> {
    capacity: usize,
    in_flight: VecDeque<(EpisodeId, T)>,
    last_progress: Instant,
}

impl<T> SendWindow<T> {
    pub fn new(capacity: usize, now: Instant) -> Self {
        Self {
            capacity: capacity.max(1),
            in_flight: VecDeque::new(),
            last_progress: now,
        }
    }

    pub fn has_room(&self) -> bool {
        self.in_flight.len() < self.capacity
    }

    pub fn len(&self) -> usize {
        self.in_flight.len()
    }

    pub fn is_empty(&self) -> bool {
        self.in_flight.is_empty()
    }

    /// Records a sent episode; returns its payload (to send).
    pub fn push(&mut self, id: EpisodeId, payload: T, now: Instant) -> &T {
        if self.in_flight.is_empty() {
            self.last_progress = now;
        }
        self.in_flight.push_back((id, payload));
        &self.in_flight.back().expect("just pushed").1
    }

    /// [`Self::acknowledge`], handing each episode that leaves the window to `left`.
    pub fn acknowledge_with(
        &mut self,
        acks: &[EpisodeId],
        now: Instant,
        mut left: impl FnMut(EpisodeId, T),
    ) -> usize {
        let highest: HashMap<(u64, u64), u64> = acks.iter().map(|&(a, i, s)| ((a, i), s)).collect();
        let acked = |&(a, i, s): &EpisodeId| highest.get(&(a, i)).is_some_and(|&h| s <= h);
        let mut kept = VecDeque::with_capacity(self.in_flight.len());
        let mut removed = 0;
        for (id, payload) in self.in_flight.drain(..) {
            if acked(&id) {
                left(id, payload);
                removed += 1;
            } else {
                kept.push_back((id, payload));
            }
        }
        self.in_flight = kept;
        if removed > 0 {
            self.last_progress = now;
        }
        removed
    }

    /// Drops every episode at or below an acknowledged sequence of its incarnation; returns
    /// how many left the window.
    pub fn acknowledge(&mut self, acks: &[EpisodeId], now: Instant) -> usize {
        self.acknowledge_with(acks, now, |_, _| {})
    }

    /// Whether nothing was acknowledged for `after` while episodes wait: then they are sent
    /// again (a session that broke and came back lost them).
    pub fn stalled(&self, now: Instant, after: Duration) -> bool {
        !self.in_flight.is_empty() && now.duration_since(self.last_progress) >= after
    }

    /// Every episode of the window, oldest first, for sending again.
    pub fn resend(&mut self, now: Instant) -> impl Iterator<Item = &T> {
        self.last_progress = now;
        self.in_flight.iter().map(|(_, p)| p)
    }
}

/// The hub side's record of what the replay server took, per (actor, incarnation): the
/// highest sequence, for the remote sides' windows. Incarnations silent for `keep` are
/// forgotten (bounded memory; their actors are gone).
pub struct Deliveries {
    highest: HashMap<(u64, u64), (u64, Instant)>,
    keep: Duration,
}

impl Deliveries {
    pub fn new(keep: Duration) -> Self {
        Self {
            highest: HashMap::new(),
            keep,
        }
    }

    pub fn record(&mut self, (actor, incarnation, sequence): EpisodeId, now: Instant) {
        let entry = self
            .highest
            .entry((actor, incarnation))
            .or_insert((sequence, now));
        entry.0 = entry.0.max(sequence);
        entry.1 = now;
    }

    /// The acknowledgement to publish now.
    pub fn acks(&mut self, now: Instant) -> Vec<EpisodeId> {
        let keep = self.keep;
        self.highest
            .retain(|_, (_, seen)| now.duration_since(*seen) < keep);
        let mut acks: Vec<EpisodeId> = self
            .highest
            .iter()
            .map(|(&(a, i), &(s, _))| (a, i, s))
            .collect();
        acks.sort_unstable();
        acks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_tell_new_duplicate_and_missing_episodes_apart() {
        let mut s = EpisodeSequences::default();
        assert_eq!(s.admit(1, 9, 4), Admission::New { missing: 0 });
        assert_eq!(s.admit(1, 9, 5), Admission::New { missing: 0 });
        assert_eq!(s.admit(1, 9, 5), Admission::Duplicate);
        assert_eq!(s.admit(1, 9, 3), Admission::Duplicate);
        assert_eq!(s.admit(1, 9, 8), Admission::New { missing: 2 });
        assert_eq!(
            s.admit(1, 10, 0),
            Admission::New { missing: 0 },
            "new incarnation"
        );
        assert_eq!(
            s.admit(2, 9, 0),
            Admission::New { missing: 0 },
            "other actor"
        );
        assert_eq!(s.admit(1, 9, 9), Admission::New { missing: 0 });
    }

    #[test]
    fn the_window_fills_empties_on_acks_and_resends_when_stalled() {
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        let mut w = SendWindow::new(2, t0);
        w.push((1, 7, 0), vec![0], t0);
        assert!(w.has_room());
        w.push((1, 7, 1), vec![1], t0);
        assert!(!w.has_room());
        assert!(!w.stalled(t0 + s / 2, s));
        assert!(w.stalled(t0 + s, s));
        assert_eq!(
            w.acknowledge(&[(1, 8, 5), (2, 7, 5)], t0),
            0,
            "other incarnations"
        );
        let again: Vec<Vec<u8>> = w.resend(t0 + s).cloned().collect();
        assert_eq!(again, vec![vec![0], vec![1]]);
        assert!(!w.stalled(t0 + s, s), "resending restarts the clock");
        assert_eq!(w.acknowledge(&[(1, 7, 0)], t0 + s), 1);
        assert!(w.has_room());
        assert_eq!(w.acknowledge(&[(1, 7, 1)], t0 + s), 1);
        assert!(w.is_empty());
        assert!(!w.stalled(t0 + 10 * s, s), "nothing waits");
    }

    #[test]
    fn deliveries_keep_the_highest_sequence_and_forget_silent_incarnations() {
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        let mut d = Deliveries::new(10 * s);
        d.record((1, 7, 3), t0);
        d.record((1, 7, 2), t0);
        d.record((2, 9, 0), t0 + 5 * s);
        assert_eq!(d.acks(t0 + 5 * s), vec![(1, 7, 3), (2, 9, 0)]);
        assert_eq!(d.acks(t0 + 12 * s), vec![(2, 9, 0)]);
    }

    #[test]
    fn in_order_admission_refuses_gaps_until_they_are_filled() {
        let mut s = EpisodeSequences::default();
        assert_eq!(s.admit_next(1, 9, 1), Admission::OutOfOrder { expected: 0 });
        assert_eq!(s.admit_next(1, 9, 0), Admission::New { missing: 0 });
        assert_eq!(s.admit_next(1, 9, 0), Admission::Duplicate);
        assert_eq!(s.admit_next(1, 9, 3), Admission::OutOfOrder { expected: 1 });
        for q in 1..=3 {
            assert_eq!(s.admit_next(1, 9, q), Admission::New { missing: 0 });
        }
        assert_eq!(s.entries().collect::<Vec<_>>(), [(1, 9, 3)]);
    }
}
