//! TD3 through all processes: actors run its deterministic policy with exploration noise
//! (weights of A outputs, not the Gaussian's 2 A), the learner reports its own scalars, and
//! the critic's loss stays finite while the actor's is reported after its delayed steps.

use std::time::Duration;
use tests::{test_config_for, Observer, TestRun};

#[test]
fn td3_trains_through_the_cluster_with_its_own_policy_head() {
    let mut run = TestRun::new("td3", &test_config_for("td3", 1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for(
        "trained TD3 weights in the actors' episodes",
        Duration::from_secs(120),
        |r, l| l.updates >= 500 && r.newest_policy_version > 0,
    );
    let l = &obs.last_learner;
    for name in ["critic_loss", "actor_loss", "q_mean"] {
        let v = l.scalar(name).unwrap_or(f32::NAN);
        assert!(v.is_finite(), "{name} = {v}: {l:?}");
    }
    assert!(l.scalar("alpha").is_none(), "TD3 has no temperature: {l:?}");
    // The actor took the weights (a wrong head size would have been rejected and counted).
    let log = std::fs::read_to_string(run.dir.join("actor-1.log")).unwrap();
    assert!(!log.contains("rejected weights"), "{log}");
    assert_eq!(obs.last_replay.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
    assert!(run.leftover_files().is_empty());
}
