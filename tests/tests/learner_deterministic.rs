//! TD3, TDM and LEAP through all processes: actors run the deterministic policy with exploration
//! noise (weights of A outputs, not the Gaussian's 2 A; TDM's policy also reads the horizon
//! the actor counts down), the learner reports the method's own scalars, and the critic's
//! loss stays finite while the actor's is reported after its delayed steps. For TDM the
//! replay server's batches carry horizons drawn from 0..=tau_max (the learner rejects any
//! other), so about 1 / (tau_max + 1) of the transitions are terminal. For LEAP the weights
//! also carry the planner's critic and decoder, and the evaluation actor plans with them.

use std::time::Duration;
use tests::{test_config_for, Observer, TestRun};
use wire::message::LearnerStatus;

/// Trains `algorithm` until the actors act with trained weights (and, `with_eval`, an
/// evaluation actor reported a round); returns the learner's last status and the logs of
/// the actors.
fn train(algorithm: &str, extra_config: &str, with_eval: bool) -> (LearnerStatus, String) {
    let config = test_config_for(algorithm, 1_000_000) + extra_config;
    let mut run = TestRun::new(algorithm, &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    if with_eval {
        run.start("actor", "eval", &["--eval", "--id", "9"]);
    }
    let mut obs = Observer::new(&run.name);
    let evaluated = |dir: &std::path::Path| {
        let csv = std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default();
        !with_eval || csv.lines().count() >= 2
    };
    let dir = run.dir.join(run.name.as_str());
    obs.wait_for(
        "trained weights in the actors' episodes",
        Duration::from_secs(120),
        |r, l| l.updates >= 500 && r.newest_policy_version > 0 && evaluated(&dir),
    );
    let l = obs.last_learner.clone();
    for name in ["critic_loss", "actor_loss", "q_mean"] {
        let v = l.scalar(name).unwrap_or(f32::NAN);
        assert!(v.is_finite(), "{algorithm}: {name} = {v}: {l:?}");
    }
    assert!(l.scalar("alpha").is_none(), "no temperature: {l:?}");
    // The actors took the weights (a wrong input, head or planner size would have been
    // rejected).
    let mut log = std::fs::read_to_string(run.dir.join("actor-1.log")).unwrap();
    if with_eval {
        log += &std::fs::read_to_string(run.dir.join("eval.log")).unwrap();
    }
    assert!(!log.contains("rejected weights"), "{log}");
    assert_eq!(obs.last_replay.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
    assert!(run.leftover_files().is_empty());
    let learner_log = std::fs::read_to_string(run.dir.join("learner.log")).unwrap();
    assert!(!learner_log.contains("rejected batch"), "{learner_log}");
    (l, log)
}

#[test]
fn td3_trains_through_the_cluster_with_its_own_policy_head() {
    let (l, _) = train("td3", "", false);
    assert!(l.scalar("terminal_fraction").is_none(), "{l:?}");
}

#[test]
fn tdm_trains_on_the_replay_servers_horizons_and_its_actors_count_them_down() {
    let (l, _) = train("tdm", "[tdm]\nmax_horizon = 9\n", false);
    let terminal = l.scalar("terminal_fraction").unwrap();
    // 1/10 of U{0..9}, over a window of batches of 64.
    assert!(
        (0.05..0.15).contains(&terminal),
        "terminal fraction {terminal}"
    );
    let q = l.scalar("q_mean").unwrap();
    assert!(
        q <= 0.0,
        "the vector critic's Q = -|f - g| is never positive: {q}"
    );
}

#[test]
fn leap_sends_its_planner_to_the_actors_and_the_evaluation_actor_plans_with_it() {
    let planner = "[tdm]\nmax_horizon = 9\n[leap]\nsubgoals = 2\ncem_samples = 64\n\
                   cem_iterations = 3\nvae_hidden = [16]\nvae_updates = 100\n";
    let (l, log) = train("leap", planner, true);
    let vae = l.scalar("vae_loss").unwrap();
    assert!(vae.is_finite(), "VAE loss {vae}: {l:?}");
    assert!(l.scalar("terminal_fraction").is_some(), "{l:?}");
    assert!(log.contains("LEAP planning in this evaluation"), "{log}");
}
