//! The whole data path through real processes: episodes flow into the replay server,
//! batches reach the learner, weight versions reach the actors (and come back in the
//! episodes they collect); an actor started mid-run contributes; an actor killed with
//! SIGKILL stops nothing and loses nothing already stored; a clean stop leaves no
//! shared-memory files behind; actors start no episode once the run's budget is stored.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn episodes_batches_and_weights_flow_and_actors_come_and_go() {
    let mut run = TestRun::new("flow", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);

    obs.wait_for("episodes to reach the replay server", WAIT, |r, _| {
        r.inserted_episodes >= 3
    });
    obs.wait_for("batches to reach the learner", WAIT, |_, l| {
        l.updates >= 20 && l.consumed_batches >= 20
    });
    obs.wait_for(
        "trained weights to reach an actor and come back in its episodes",
        WAIT,
        |r, _| r.newest_policy_version > 0,
    );
    assert_eq!(obs.last_replay.actor_incarnations, 1);

    // A second actor joins the running cluster and contributes episodes.
    run.start("actor", "actor-2", &["--id", "2"]);
    obs.wait_for("the late actor's episodes", WAIT, |r, _| {
        r.actor_incarnations == 2
    });
    // Both actors are served fairly while the rate limiter throttles inserts: over the next
    // stretch of the run, the late actor delivers about as many episodes as the first.
    let count = |r: &wire::ReplayStatus, id: u64| {
        r.episodes_by_actor
            .iter()
            .find(|e| e.0 == id)
            .map_or(0, |e| e.1)
    };
    let (a0, b0) = (count(&obs.last_replay, 1), count(&obs.last_replay, 2));
    obs.wait_for("60 more episodes", WAIT, |r, _| {
        count(r, 1) + count(r, 2) >= a0 + b0 + 60
    });
    let (da, db) = (
        count(&obs.last_replay, 1) - a0,
        count(&obs.last_replay, 2) - b0,
    );
    assert!(
        db * 3 >= da && da * 3 >= db,
        "unfair service: actor 1 got {da} episodes, actor 2 {db}"
    );

    // SIGKILL the first actor: the run goes on and nothing stored is lost.
    let before = obs.last_replay.clone();
    let updates_before = obs.last_learner.updates;
    run.signal("actor-1", libc::SIGKILL);
    assert_eq!(
        run.wait("actor-1", Duration::from_secs(10)),
        None,
        "SIGKILL ends the process by signal"
    );
    obs.wait_for("more episodes after the kill", WAIT, |r, l| {
        r.inserted_transitions > before.inserted_transitions + 500
            && l.updates > updates_before + 100
    });
    let after = &obs.last_replay;
    assert!(
        after.stored_transitions >= before.stored_transitions,
        "stored data shrank: {before:?} -> {after:?}"
    );
    assert_eq!(
        after.stored_transitions, after.inserted_transitions,
        "capacity is not reached: nothing may be evicted"
    );
    assert_eq!(after.rejected_messages, 0);

    // Clean stop: every role exits with 0 and the run's shared memory is gone, including
    // what the killed actor left (the replay server cleans up after dead processes).
    drop(obs);
    run.stop_all_cleanly();
    let left = run.leftover_files();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

/// An actor that starts before the replay server loses nothing: iceoryx2 delivers to nobody
/// until a subscriber is connected, so the actor resends until the replay server takes it.
#[test]
fn episodes_sent_before_the_replay_server_starts_are_not_lost() {
    let mut run = TestRun::new("early", &test_config(1_000_000));
    run.start("actor", "actor-1", &["--id", "1", "--max-episodes", "3"]);
    std::thread::sleep(Duration::from_secs(2));
    run.start("replay-server", "replay", &[]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the early actor's 3 episodes", WAIT, |r, _| {
        r.inserted_episodes == 3
    });
    assert_eq!(run.wait("actor-1", WAIT), Some(0), "{}", run.log("actor-1"));
    drop(obs);
    run.stop_all_cleanly();
}

/// At `run.env_steps` the training actors start no new episode (without a launcher to stop
/// them): the stored count reaches the budget and then stays put while the actors live on.
#[test]
fn actors_stop_collecting_at_the_runs_budget() {
    let budget = 2_000;
    let mut run = TestRun::new("budget", &test_config(budget));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    for id in ["1", "2"] {
        run.start("actor", &format!("actor-{id}"), &["--id", id]);
    }
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the budget to be stored", WAIT, |r, _| {
        r.inserted_transitions >= budget
    });
    let deadline = std::time::Instant::now() + WAIT;
    while !["actor-1", "actor-2"]
        .iter()
        .all(|a| run.log(a).contains("step budget reached"))
    {
        assert!(
            std::time::Instant::now() < deadline,
            "an actor never noticed the budget:\n{}\n{}",
            run.log("actor-1"),
            run.log("actor-2")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // What was in flight when they noticed lands within a status period or two; after
    // that nothing more arrives, though every actor is still running.
    std::thread::sleep(Duration::from_secs(2));
    obs.wait_for("a status", WAIT, |_, _| true);
    let stored = obs.last_replay.inserted_transitions;
    std::thread::sleep(Duration::from_secs(3));
    obs.wait_for("a later status", WAIT, |_, _| true);
    assert_eq!(
        obs.last_replay.inserted_transitions, stored,
        "episodes kept arriving past the budget"
    );
    drop(obs);
    run.stop_all_cleanly();
}
