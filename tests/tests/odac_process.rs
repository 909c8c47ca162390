//! ODAC through all processes on Box 2D: the replay server's batches carry the achieved
//! goals of s and s' (the learner rejects a batch without them), the learner reports its
//! model's likelihood, the dynamic discount within (0, 0.99] and a positive reward scale,
//! and the evaluation actor measures the final distance after the whole horizon (Box 2D
//! episodes do not end at the goal).

use std::time::Duration;
use tests::{test_config_for, Observer, TestRun};

#[test]
fn odac_trains_on_box_2d_with_the_models_rewards_and_discounts() {
    let config = test_config_for("odac", 1_000_000) + "[env]\nkind = \"box_2d\"\n[odac]\n";
    let mut run = TestRun::new("odac", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    run.start("actor", "eval", &["--eval", "--id", "9"]);
    let mut obs = Observer::new(&run.name);
    let dir = run.dir.join(run.name.as_str());
    let evaluated = |dir: &std::path::Path| {
        let csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default();
        csv.lines().count() >= 2
    };
    obs.wait_for(
        "ODAC updates and an evaluation",
        Duration::from_secs(120),
        |r, l| l.updates >= 400 && r.newest_policy_version > 0 && evaluated(&dir),
    );
    let l = obs.last_learner.clone();
    for name in ["critic_loss", "actor_loss", "model_nll", "reward"] {
        let v = l.scalar(name).unwrap_or(f32::NAN);
        assert!(v.is_finite(), "{name} = {v}: {l:?}");
    }
    let discount = l.scalar("discount").unwrap();
    assert!(discount > 0.0 && discount <= 0.99, "discount {discount}");
    assert!(l.scalar("reward_scale").unwrap() > 0.0, "{l:?}");
    assert_eq!(obs.last_replay.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
    assert!(run.leftover_files().is_empty());
    let learner_log = std::fs::read_to_string(run.dir.join("learner.log")).unwrap();
    assert!(!learner_log.contains("rejected batch"), "{learner_log}");
    // Every evaluation episode ran the whole 100-step horizon: its final distance is a
    // real distance (not cut at the goal), finite and within the world's diagonal.
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    let header: Vec<&str> = eval.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|&h| h == "hard_final_distance")
        .unwrap();
    for line in eval.lines().skip(1) {
        let d: f32 = line.split(',').nth(col).unwrap().parse().unwrap();
        assert!((0.0..=11.4).contains(&d), "{line}");
    }
}
