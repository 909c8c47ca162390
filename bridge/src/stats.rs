//! Counters of one bridge, shared by its threads, written once a second to
//! `runs/<run>/bridge-<name>.csv` and logged when the bridge stops.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use tracing::warn;
use transport::report::warn_rejected;
use transport::role::CsvWriter;
use transport::Channel;
use wire::message::ValidationError;

/// The channels that cross the link.
pub const BRIDGED: [Channel; 7] = [
    Channel::Episodes,
    Channel::EpisodeAcks,
    Channel::Eval,
    Channel::Weights,
    Channel::Goals,
    Channel::ReplayStatus,
    Channel::LearnerStatus,
];

#[derive(Default)]
struct PerChannel {
    /// Put on the link (messages, wire bytes).
    sent: AtomicU64,
    sent_bytes: AtomicU64,
    /// Taken from the link, and of those republished locally.
    received: AtomicU64,
    received_bytes: AtomicU64,
    forwarded: AtomicU64,
    rejected: AtomicU64,
}

#[derive(Default)]
pub struct Stats {
    channels: [PerChannel; BRIDGED.len()],
    send_errors: AtomicU64,
    duplicates: AtomicU64,
    missing: AtomicU64,
    superseded: AtomicU64,
    resent: AtomicU64,
}

fn index(channel: Channel) -> usize {
    BRIDGED
        .iter()
        .position(|&c| c == channel)
        .expect("only bridged channels are counted")
}

impl Stats {
    pub fn sent(&self, channel: Channel, bytes: usize) {
        let c = &self.channels[index(channel)];
        c.sent.fetch_add(1, Relaxed);
        c.sent_bytes.fetch_add(bytes as u64, Relaxed);
    }

    pub fn received(&self, channel: Channel, bytes: usize) {
        let c = &self.channels[index(channel)];
        c.received.fetch_add(1, Relaxed);
        c.received_bytes.fetch_add(bytes as u64, Relaxed);
    }

    pub fn forwarded(&self, channel: Channel) {
        self.channels[index(channel)]
            .forwarded
            .fetch_add(1, Relaxed);
    }

    /// Counts a rejected message; logs it at powers of two (a flood must not flood the log).
    pub fn reject(&self, channel: Channel, e: &ValidationError) {
        let n = self.channels[index(channel)].rejected.fetch_add(1, Relaxed) + 1;
        warn_rejected(channel.name(), n, e.reason(), e);
    }

    pub fn send_error(&self, channel: Channel, e: &str) {
        let n = self.send_errors.fetch_add(1, Relaxed) + 1;
        if n.is_power_of_two() {
            warn!(
                channel = channel.name(),
                errors = n,
                "zenoh put failed: {e}"
            );
        }
    }

    pub fn duplicate(&self) {
        self.duplicates.fetch_add(1, Relaxed);
    }

    pub fn missing(&self, n: u64) {
        if n > 0 {
            let total = self.missing.fetch_add(n, Relaxed) + n;
            warn!(
                missing = n,
                total, "episodes missing in an actor's sequence (lost on the link)"
            );
        }
    }

    pub fn resent(&self, n: u64) {
        self.resent.fetch_add(n, Relaxed);
    }

    pub fn set_superseded(&self, n: u64) {
        self.superseded.store(n, Relaxed);
    }

    pub fn rejected(&self) -> u64 {
        self.channels.iter().map(|c| c.rejected.load(Relaxed)).sum()
    }

    pub fn csv_header() -> String {
        let mut fields = vec!["unix_s".to_string()];
        for c in BRIDGED {
            let n = c.name().replace('-', "_");
            for f in [
                "sent",
                "sent_bytes",
                "received",
                "received_bytes",
                "forwarded",
                "rejected",
            ] {
                fields.push(format!("{n}_{f}"));
            }
        }
        fields.extend(
            [
                "send_errors",
                "duplicates",
                "missing",
                "weights_superseded",
                "episodes_resent",
            ]
            .map(String::from),
        );
        fields.join(",")
    }

    pub fn write_row(&self, csv: &mut CsvWriter) -> std::io::Result<()> {
        let mut row = vec![format!("{:.3}", wire::unix_nanos() as f64 * 1e-9)];
        for c in &self.channels {
            for v in [
                &c.sent,
                &c.sent_bytes,
                &c.received,
                &c.received_bytes,
                &c.forwarded,
                &c.rejected,
            ] {
                row.push(v.load(Relaxed).to_string());
            }
        }
        for v in [
            &self.send_errors,
            &self.duplicates,
            &self.missing,
            &self.superseded,
            &self.resent,
        ] {
            row.push(v.load(Relaxed).to_string());
        }
        csv.row(&row)
    }

    /// One line for the log: messages sent / republished per channel, and the anomalies.
    pub fn summary(&self) -> String {
        let mut parts: Vec<String> = BRIDGED
            .iter()
            .zip(&self.channels)
            .map(|(ch, c)| {
                format!(
                    "{} sent={} forwarded={}",
                    ch.name(),
                    c.sent.load(Relaxed),
                    c.forwarded.load(Relaxed)
                )
            })
            .collect();
        parts.push(format!(
            "rejected={} duplicates={} missing={} resent={} send_errors={}",
            self.rejected(),
            self.duplicates.load(Relaxed),
            self.missing.load(Relaxed),
            self.resent.load(Relaxed),
            self.send_errors.load(Relaxed)
        ));
        parts.join("; ")
    }
}
