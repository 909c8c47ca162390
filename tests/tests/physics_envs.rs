//! The rapier3d environments through every process, unchanged roles: RIS on the ant U-maze
//! (31-number states, 8 actions) and SAC+HER on push-and-reach (two-point goals). Episodes
//! reach the replay server, batches the learner, trained weights the actors; the learner's
//! subgoal probe measures RIS on the ant.

use std::time::Duration;
use tests::{test_config_for, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(120);

fn runs_through_the_cluster(tag: &str, algorithm: &str, env: &str) {
    let config = format!("{}\n[env]\n{env}\n", test_config_for(algorithm, 1_000_000));
    let mut run = TestRun::new(tag, &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("episodes to reach the replay server", WAIT, |r, _| {
        r.inserted_episodes >= 5
    });
    obs.wait_for("100 updates", WAIT, |_, l| l.updates >= 100);
    obs.wait_for("trained weights to come back in episodes", WAIT, |r, _| {
        r.newest_policy_version > 0
    });
    let l = &obs.last_learner;
    let scalar = |name: &str| l.scalar(name).unwrap_or(f32::NAN);
    assert!(
        scalar("critic_loss").is_finite() && scalar("actor_loss").is_finite(),
        "{l:?}"
    );
    if algorithm == "ris" {
        assert!(
            scalar("high_loss").is_finite() && scalar("kl").is_finite(),
            "{l:?}"
        );
        // The Figure-4 subgoal probe runs on the ant's full states too.
        // (A NaN fails both.)
        let (error, in_bounds) = (scalar("subgoal_error"), scalar("subgoal_in_bounds"));
        assert!(error > 0.0 && error.is_finite(), "{l:?}");
        assert!((0.0..=1.0).contains(&in_bounds), "{l:?}");
    } else {
        // SAC reports its own scalars only: no columns of another method.
        assert!(
            l.scalar("high_loss").is_none() && l.scalar("subgoal_error").is_none(),
            "{l:?}"
        );
    }
    let r = &obs.last_replay;
    assert_eq!(r.rejected_messages, 0, "{r:?}");
    drop(obs);
    run.stop_all_cleanly();
    assert!(run.leftover_files().is_empty());
}

#[test]
fn ris_trains_on_the_ant_maze() {
    runs_through_the_cluster(
        "ant",
        "ris",
        "kind = \"ant_maze\"\nmaze = \"U\"\nmax_episode_steps = 60",
    );
}

#[test]
fn sac_trains_on_push_and_reach() {
    runs_through_the_cluster(
        "push",
        "sac",
        "kind = \"push_and_reach\"\nmax_episode_steps = 50",
    );
}
