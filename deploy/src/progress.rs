//! The launcher's live view of a run. On a terminal (stdout), one status block redrawn in
//! place: a progress bar over the step budget with its ETA, then environment steps/s,
//! updates/s, training and hard-test success, restarts and rejected messages, rounded to
//! what can be read. Elsewhere (CI, pipes, files) a plain `progress` log line every
//! period, with the same numbers and the same rounding. Log lines written while the block is
//! shown go above it (the log writer suspends the block around each write).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::sync::OnceLock;
use tracing::info;

/// One period's numbers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Snapshot {
    pub env_steps: u64,
    pub budget: u64,
    pub episodes: u64,
    pub updates: u64,
    pub env_steps_per_s: f64,
    pub updates_per_s: f64,
    pub train_success: f32,
    pub hard_success: f32,
    pub restarts: u32,
    pub rejected: u64,
}

/// A rate with three significant figures at most (1234 -> "1234", 12.345 -> "12.3").
pub fn rate(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    // Decided on the rounded magnitude, so that 99.97 reads "100", not "100.0".
    let digits = if v.abs() >= 99.95 {
        0
    } else if v.abs() >= 9.995 {
        1
    } else {
        2
    };
    format!("{v:.digits$}")
}

/// A success rate with two decimals, "-" before the first measurement.
pub fn fraction(v: f32) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "-".into()
    }
}

/// The status block's text below the bar.
pub fn status_lines(s: &Snapshot) -> String {
    format!(
        "env steps/s {}   updates/s {}   episodes {}   updates {}\n\
         success: training goals {}   hard test {}   restarts {}   rejected {}",
        rate(s.env_steps_per_s),
        rate(s.updates_per_s),
        s.episodes,
        s.updates,
        fraction(s.train_success),
        fraction(s.hard_success),
        s.restarts,
        s.rejected,
    )
}

/// The bar shown on a terminal, shared with the log writer.
static BAR: OnceLock<ProgressBar> = OnceLock::new();

/// Writes log lines to stderr, above the status block when one is shown.
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match BAR.get() {
            Some(bar) => bar.suspend(|| std::io::stderr().write_all(buf))?,
            None => std::io::stderr().write_all(buf)?,
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// The launcher's logging: as every role's (RUST_LOG, default info), through [`LogWriter`].
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(transport::role::log_filter())
        .with_writer(|| LogWriter)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

pub enum Display {
    Block(ProgressBar),
    Lines,
}

impl Display {
    /// A status block when stdout is a terminal, plain lines otherwise.
    pub fn new(budget: u64) -> Self {
        if !std::io::stdout().is_terminal() {
            return Display::Lines;
        }
        let bar = ProgressBar::with_draw_target(Some(budget), ProgressDrawTarget::stdout());
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:40.cyan/blue} {human_pos}/{human_len} env steps  {percent}%  ETA {eta}\n{msg}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        let _ = BAR.set(bar.clone());
        Display::Block(bar)
    }

    pub fn update(&self, s: &Snapshot) {
        match self {
            Display::Block(bar) => {
                bar.set_position(s.env_steps.min(s.budget));
                bar.set_message(status_lines(s));
            }
            Display::Lines => info!(
                env_steps = s.env_steps,
                budget = s.budget,
                env_steps_per_s = %rate(s.env_steps_per_s),
                updates = s.updates,
                updates_per_s = %rate(s.updates_per_s),
                train_success = %fraction(s.train_success),
                hard_success = %fraction(s.hard_success),
                restarts = s.restarts,
                rejected = s.rejected,
                "progress"
            ),
        }
    }

    /// Leaves the last block on screen.
    pub fn finish(&self) {
        if let Display::Block(bar) = self {
            bar.abandon();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_rounded_to_what_can_be_read() {
        assert_eq!(rate(1283.875244140625), "1284");
        assert_eq!(rate(47.13), "47.1");
        assert_eq!(rate(99.97), "100");
        assert_eq!(rate(9.999), "10.0");
        assert_eq!(rate(0.5), "0.50");
        assert_eq!(rate(f64::NAN), "-");
        assert_eq!(fraction(0.090_909_09), "0.09");
        assert_eq!(fraction(f32::NAN), "-");
        let s = Snapshot {
            env_steps_per_s: 208.4,
            updates_per_s: 199.96,
            train_success: 0.5,
            hard_success: f32::NAN,
            restarts: 1,
            rejected: 2,
            ..Snapshot::default()
        };
        let text = status_lines(&s);
        assert!(
            text.contains("env steps/s 208") && text.contains("updates/s 200"),
            "{text}"
        );
        assert!(text.contains("training goals 0.50   hard test -"), "{text}");
        assert!(text.contains("restarts 1   rejected 2"), "{text}");
    }
}
