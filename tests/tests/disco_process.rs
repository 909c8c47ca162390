//! Conditional DisCo RL through all processes on Flat World: actors send episodes whose
//! goals are 65-value distributions (and change between subtasks inside an episode), the
//! replay server rebuilds and relabels them from each state's context, the learner trains
//! on them, and the evaluation actor reports the multi-step test's score (objects placed,
//! 0..=4) beside its success.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};

#[test]
fn disco_trains_on_flat_world_and_scores_the_multi_step_test() {
    let config =
        test_config(1_000_000) + "[env]\nkind = \"flat_world\"\n[env.disco]\nexamples = 20\n";
    let mut run = TestRun::new("disco", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    run.start("actor", "eval", &["--eval", "--id", "9"]);
    let mut obs = Observer::new(&run.name);
    let dir = run.dir.join(run.name.as_str());
    let evaluations = |dir: &std::path::Path| {
        let csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default();
        csv.lines().count().saturating_sub(1)
    };
    obs.wait_for(
        "DisCo updates and two evaluations",
        Duration::from_secs(120),
        |r, l| l.updates >= 300 && r.newest_policy_version > 0 && evaluations(&dir) >= 2,
    );
    let l = obs.last_learner.clone();
    for name in ["critic_loss", "actor_loss"] {
        let v = l.scalar(name).unwrap_or(f32::NAN);
        assert!(v.is_finite(), "{name} = {v}: {l:?}");
    }
    assert_eq!(obs.last_replay.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
    assert!(run.leftover_files().is_empty());
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    let header: Vec<&str> = eval.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|&h| h == name).unwrap();
    let (score, success) = (column("hard_score"), column("hard_success"));
    let subtasks = column("hard_subtask_success");
    let segments = column("hard_segment_success");
    for line in eval.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let s: f32 = fields[score].parse().unwrap();
        let p: f32 = fields[success].parse().unwrap();
        // A mean over episodes of 0..=4 objects; success (all four) cannot exceed score / 4.
        assert!((0.0..=4.0).contains(&s), "{line}");
        assert!(p <= s / 4.0 + 1e-6, "{line}");
        // Per subtask, rates: at the episode's end (object i placed) and at the end of the
        // subtask's own segment.
        let rates = |column: usize| -> Vec<f32> {
            let r: Vec<f32> = fields[column]
                .split(';')
                .map(|v| v.parse().unwrap())
                .collect();
            assert_eq!(r.len(), 4, "{line}");
            assert!(r.iter().all(|r| (0.0..=1.0).contains(r)), "{line}");
            r
        };
        let (at_end, at_segment_end) = (rates(subtasks), rates(segments));
        // The rates at the end sum to the score, to their rounding.
        let sum: f32 = at_end.iter().sum();
        assert!((sum - s).abs() < 0.021, "{line}");
        // The success (all four placed) cannot exceed any one subtask's rate.
        assert!(at_end.iter().all(|&r| p <= r + 1e-6), "{line}");
        // The last segment ends with the episode.
        assert_eq!(at_segment_end[3], at_end[3], "{line}");
    }
}
