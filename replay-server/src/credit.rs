//! The replay server's send credit toward the learner: batches go out only while the
//! learner holds fewer than [`SendCredit::queue`] unconsumed ones, so its shared-memory
//! queue never fills and a send never blocks. The learner's acks carry its incarnation and
//! the count of batches it has consumed; a new incarnation (a restarted learner, or one that
//! outlived a restart of this server) starts the count afresh.

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SendCredit {
    queue: u64,
    sent: u64,
    /// `sent` when the current learner incarnation was first heard of.
    sent_base: u64,
    /// Batches the current incarnation consumed of those this process sent.
    consumed: u64,
    /// The incarnation's own count when this process first heard of it.
    consumed_base: u64,
    incarnation: u64,
}

impl SendCredit {
    /// Credit for a learner that may hold `queue` batches.
    pub fn new(queue: u64) -> Self {
        Self {
            queue,
            sent: 0,
            sent_base: 0,
            consumed: 0,
            consumed_base: 0,
            incarnation: 0,
        }
    }

    /// The learner `incarnation` reports `consumed` batches taken in all.
    pub fn on_ack(&mut self, incarnation: u64, consumed: u64) {
        if incarnation != self.incarnation {
            // Whatever was in flight to the old learner is gone; credit starts from here.
            self.incarnation = incarnation;
            self.sent_base = self.sent;
            self.consumed_base = consumed;
        }
        // No more than this process sent it: a count beyond that (a forged or garbled ack)
        // would otherwise overflow the bound's sum, or let any number of batches out at
        // once. Each such ack still frees what is in flight, as a true one may.
        self.consumed = consumed
            .saturating_sub(self.consumed_base)
            .min(self.sent - self.sent_base);
    }

    /// Whether one more batch may go out now.
    pub fn may_send(&self) -> bool {
        self.sent - self.sent_base < self.consumed + self.queue
    }

    pub fn record_send(&mut self) {
        self.sent += 1;
    }

    /// Batches handed to the current learner and not yet consumed.
    pub fn in_flight(&self) -> u64 {
        (self.sent - self.sent_base).saturating_sub(self.consumed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn send_all(c: &mut SendCredit) -> u64 {
        let mut n = 0;
        while c.may_send() {
            c.record_send();
            n += 1;
        }
        n
    }

    #[test]
    fn an_ack_beyond_what_was_sent_frees_at_most_what_is_in_flight() {
        let mut c = SendCredit::new(2);
        c.on_ack(7, 0);
        assert_eq!(send_all(&mut c), 2);
        c.on_ack(7, u64::MAX);
        // It can have consumed the 2 it was sent, no more.
        assert_eq!((c.in_flight(), send_all(&mut c)), (0, 2));
        c.on_ack(7, u64::MAX);
        assert_eq!((c.in_flight(), send_all(&mut c)), (0, 2));
        assert_eq!(c.in_flight(), 2);
    }

    #[test]
    fn the_learner_holds_at_most_its_queue() {
        let mut c = SendCredit::new(2);
        c.on_ack(7, 0);
        assert_eq!(send_all(&mut c), 2);
        assert_eq!(c.in_flight(), 2);
        c.on_ack(7, 1);
        assert_eq!((c.in_flight(), send_all(&mut c)), (1, 1));
        // A repeated (lossy, re-announced) ack gives no new credit.
        c.on_ack(7, 1);
        assert_eq!(send_all(&mut c), 0);
        c.on_ack(7, 3);
        assert_eq!(send_all(&mut c), 2);
    }

    #[test]
    fn a_new_learner_starts_afresh_from_its_own_count() {
        let mut c = SendCredit::new(2);
        c.on_ack(1, 0);
        send_all(&mut c);
        // The old learner died holding two batches; the new one has consumed 40 batches of
        // an earlier server (it outlived a restart of this one).
        c.on_ack(2, 40);
        assert_eq!(c.in_flight(), 0);
        assert_eq!(send_all(&mut c), 2);
        c.on_ack(2, 41);
        assert_eq!(send_all(&mut c), 1);
    }

    #[test]
    fn a_zero_queue_sends_nothing_whatever_the_acks_say() {
        let mut c = SendCredit::new(0);
        assert!(!c.may_send());
        for consumed in [0, 1, u64::MAX] {
            c.on_ack(5, consumed);
            assert!(!c.may_send());
        }
    }
}
