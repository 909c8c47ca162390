//! Skew-Fit through real processes: with `skew_fit.enabled`, the replay server trains its
//! density model as episodes arrive and publishes exploration goals; actors collect episodes
//! toward them (flagged in the episode header, counted by the replay server per actor); an
//! actor killed with SIGKILL and started again receives them again.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(120);

fn skew_fit_config() -> String {
    test_config(1_000_000)
        + r#"
[skew_fit]
enabled = true
hidden = [32, 32]
latent = 2
batch_size = 64
warmup_steps = 1000
warmup_every = 300
warmup_batches = 50
every = 300
batches = 30
goal_pool = 64
"#
}

fn skew_goal_episodes(r: &wire::ReplayStatus, id: u64) -> u64 {
    r.skew_goal_episodes_by_actor
        .iter()
        .find(|e| e.0 == id)
        .map_or(0, |e| e.1)
}

#[test]
fn density_model_trains_and_actors_get_exploration_goals_again_after_a_restart() {
    // Relabel a fifth of the goals from p_skewed, and start every episode at the hard test's
    // start: exploration from one place.
    let config = skew_fit_config()
        .replace("[actor]\n", "[actor]\nstart = \"hard_test\"\n")
        .replace(
            "[replay]\n",
            "[replay.her]\noriginal = 0.2\nbuffer = 0.2\nfuture = 0.4\nskewed = 0.2\n[replay]\n",
        );
    let mut run = TestRun::new("skewfit", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-7", &["--id", "7"]);
    let mut obs = Observer::new(&run.name);

    obs.wait_for("the density model's first rounds", WAIT, |r, _| {
        r.density_version >= 2
    });
    obs.wait_for("episodes collected toward Skew-Fit goals", WAIT, |r, _| {
        skew_goal_episodes(r, 7) >= 3
    });
    obs.wait_for("the learner to train on skewed batches", WAIT, |_, l| {
        l.updates >= 50
    });
    // Before the first model the actor fell back to the environment's goals: its first
    // episodes (at least the 300 transitions before the first round) are not flagged.
    let episodes = |r: &wire::ReplayStatus, id: u64| {
        r.episodes_by_actor
            .iter()
            .find(|e| e.0 == id)
            .map_or(0, |e| e.1)
    };
    assert!(
        skew_goal_episodes(&obs.last_replay, 7) < episodes(&obs.last_replay, 7),
        "{:?}",
        obs.last_replay
    );
    assert!(
        run.log("replay").contains("density model refreshed"),
        "{}",
        run.log("replay")
    );

    // Kill the actor, start it again under the same id: the new incarnation gets the
    // current goal pool at once (latest-value channel) and collects toward it.
    run.signal("actor-7", libc::SIGKILL);
    assert_eq!(run.wait("actor-7", Duration::from_secs(10)), None);
    // Whatever the dead actor had sent is stored within a status period or two.
    std::thread::sleep(Duration::from_secs(2));
    obs.wait_for("status after the kill", WAIT, |_, _| true);
    let before = skew_goal_episodes(&obs.last_replay, 7);
    let version_before = obs.last_replay.density_version;
    run.start("actor", "actor-7b", &["--id", "7"]);
    obs.wait_for("the restarted actor's Skew-Fit episodes", WAIT, |r, _| {
        skew_goal_episodes(r, 7) >= before + 3 && r.actor_incarnations >= 2
    });
    assert!(
        run.log("actor-7b")
            .contains("exploration goals from Skew-Fit"),
        "{}",
        run.log("actor-7b")
    );
    // The model keeps training on the new data.
    obs.wait_for("another density round", WAIT, |r, _| {
        r.density_version > version_before
    });
    assert_eq!(obs.last_replay.rejected_messages, 0);

    // Restart the replay server from its checkpoint: the density model comes back with it.
    let version = obs.last_replay.density_version;
    run.signal("replay", libc::SIGTERM);
    assert_eq!(run.wait("replay", WAIT), Some(0), "{}", run.log("replay"));
    run.start("replay-server", "replay-2", &["--resume"]);
    let deadline = std::time::Instant::now() + WAIT;
    while !run.log("replay-2").contains("replay server ready") {
        assert!(
            std::time::Instant::now() < deadline,
            "{}",
            run.log("replay-2")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let log = run.log("replay-2");
    assert!(log.contains("resumed the Skew-Fit model"), "{log}");
    let resumed: u64 = log
        .split("density_version=")
        .nth(1)
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    assert!(
        resumed >= version,
        "resumed version {resumed} < {version}:\n{log}"
    );
    drop(obs);
    run.stop_all_cleanly();
    let left = run.leftover_files();
    assert!(left.is_empty(), "files left behind: {left:?}");
}
