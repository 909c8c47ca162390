//! `replay.csv`: one row a second, each column named next to its value.

use transport::role::CsvRow;

/// One status window of the replay server.
#[derive(Debug, Default)]
pub struct ReplayRow {
    pub inserted_transitions: u64,
    pub inserted_episodes: u64,
    pub stored_transitions: u64,
    pub sampled_batches: u64,
    pub rejected: u64,
    pub recent_success: f32,
    /// Samples per insert the rate limiter observed.
    pub sample_ratio: f64,
    pub fill_us_median: f32,
    pub coverage_entropy: f64,
    pub coverage_uniform: f64,
    pub density_version: u64,
    pub vae_loss: Option<f32>,
    pub skew_goal_episodes: u64,
    pub goal_entropy: Option<f64>,
    pub effective_states: Option<f64>,
    /// Queue depths, each bounded by design: episodes held in place waiting for the rate
    /// limiter, batches written ahead, batches handed to the learner and not yet consumed.
    pub pending_episodes: usize,
    pub prefetched_batches: usize,
    pub batches_in_flight: u64,
    pub policy_lag: LagSummary,
}

impl CsvRow for ReplayRow {
    fn columns(&self) -> Vec<(&'static str, String)> {
        let opt =
            |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
        let lag = &self.policy_lag;
        vec![
            ("unix_s", format!("{:.3}", wire::unix_nanos() as f64 * 1e-9)),
            (
                "inserted_transitions",
                self.inserted_transitions.to_string(),
            ),
            ("inserted_episodes", self.inserted_episodes.to_string()),
            ("stored_transitions", self.stored_transitions.to_string()),
            ("sampled_batches", self.sampled_batches.to_string()),
            ("rejected", self.rejected.to_string()),
            ("recent_success", format!("{:.4}", self.recent_success)),
            ("sample_ratio", format!("{:.3}", self.sample_ratio)),
            ("fill_us_median", format!("{:.1}", self.fill_us_median)),
            ("coverage_entropy", format!("{:.4}", self.coverage_entropy)),
            ("coverage_uniform", format!("{:.4}", self.coverage_uniform)),
            ("density_version", self.density_version.to_string()),
            ("vae_loss", opt(self.vae_loss.map(f64::from), 4)),
            ("skew_goal_episodes", self.skew_goal_episodes.to_string()),
            ("goal_entropy", opt(self.goal_entropy, 4)),
            ("effective_states", opt(self.effective_states, 0)),
            ("pending_episodes", self.pending_episodes.to_string()),
            ("prefetched_batches", self.prefetched_batches.to_string()),
            ("batches_in_flight", self.batches_in_flight.to_string()),
            ("policy_lag_mean", lag.mean.clone()),
            ("policy_lag_p50", lag.p50.clone()),
            ("policy_lag_p95", lag.p95.clone()),
            ("policy_lag_max", lag.max.clone()),
        ]
    }
}

/// Mean, median, 95th percentile and maximum of one status window's policy lags, as CSV
/// fields (empty when no episode arrived).
#[derive(Debug, Default)]
pub struct LagSummary {
    mean: String,
    p50: String,
    p95: String,
    max: String,
}

impl LagSummary {
    pub fn of(lags: &mut [f32]) -> Self {
        if lags.is_empty() {
            return Self::default();
        }
        let mut at = |q: f32| format!("{:.0}", transport::report::percentile(lags, q));
        let (p50, p95, max) = (at(0.5), at(0.95), at(1.0));
        // Summed in sorted order (the percentiles sorted them).
        let mean = lags.iter().sum::<f32>() / lags.len() as f32;
        Self {
            mean: format!("{mean:.1}"),
            p50,
            p95,
            max,
        }
    }
}
