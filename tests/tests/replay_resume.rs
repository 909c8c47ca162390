//! The replay server survives SIGKILL: the launcher restarts it, it restores its newest
//! intact checkpoint, and the learner and the actors carry on with it. A bit-flipped
//! checkpoint is reported and the previous one used instead, and the log after it brings
//! back everything stored since.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn a_killed_replay_server_comes_back_with_its_data_and_the_run_goes_on() {
    let config = test_config(1_000_000)
        .replace("[run]\n", "[run]\nrestart_backoff_s = 0.2\n")
        .replace("[replay]\n", "[replay]\ncheckpoint_every_s = 1.0\n");
    let mut run = TestRun::new("replaykill", &config);
    run.start("cluster", "cluster", &["--no-eval"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("data and training", WAIT, |r, l| {
        r.inserted_transitions >= 3000 && l.updates >= 100
    });
    std::thread::sleep(Duration::from_millis(1500)); // at least one checkpoint
    obs.wait_for("a fresh status", WAIT, |_, _| true);
    let before = obs.last_replay.clone();
    let updates_before = obs.last_learner.updates;
    let pid = tests::role_pid(&run.log("cluster"), "replay-server").unwrap();
    // SAFETY: plain syscall on a pid of this test's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    // The restarted server starts from its checkpoint (at most ~1 s older than the kill),
    // not from zero, and everything goes on.
    obs.wait_for("the restarted replay server", WAIT, |r, _| {
        r.inserted_transitions > before.inserted_transitions + 1000
    });
    obs.wait_for("training after the restart", WAIT, |_, l| {
        l.updates > updates_before + 200
    });
    let log = run.log("cluster");
    assert!(log.contains("role died; restarting it"), "{log}");
    let replay_log = std::fs::read_to_string(
        run.dir
            .join(run.name.as_str())
            .join("logs/replay-server.log"),
    )
    .unwrap();
    assert!(
        replay_log.contains("resumed from the replay checkpoint"),
        "{replay_log}"
    );
    // Its batch sampler and Skew-Fit generators continue from the checkpoint too.
    assert!(
        !replay_log.contains("the generator starts from run.seed"),
        "{replay_log}"
    );
    drop(obs);
    run.signal("cluster", libc::SIGINT);
    assert_eq!(run.wait("cluster", WAIT), Some(0), "{}", run.log("cluster"));
}

#[test]
fn a_corrupt_replay_checkpoint_is_reported_and_the_previous_one_used_and_two_stop_the_start() {
    let config =
        test_config(1_000_000).replace("[replay]\n", "[replay]\ncheckpoint_every_s = 0.5\n");
    let mut run = TestRun::new("replaycorrupt", &config);
    run.start("replay-server", "replay", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    run.start("learner", "learner", &[]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("data", WAIT, |r, _| r.inserted_transitions >= 2000);
    std::thread::sleep(Duration::from_secs(2)); // two generations of checkpoints
    run.signal("actor-1", libc::SIGTERM);
    assert_eq!(run.wait("actor-1", WAIT), Some(0));
    // A status published after the actor's last episodes were stored (once a second).
    std::thread::sleep(Duration::from_millis(1500));
    obs.wait_for("a status after the actor stopped", WAIT, |_, _| true);
    let stored_at_stop = obs.last_replay.inserted_transitions;
    run.signal("replay", libc::SIGTERM);
    assert_eq!(run.wait("replay", WAIT), Some(0), "{}", run.log("replay"));
    let dir = run.dir.join(run.name.as_str());
    let current = dir.join("replay.safetensors");
    let previous = nets::Tensors::load(&dir.join("replay.prev.safetensors")).unwrap();
    let expected: u64 = previous.metadata["inserted_transitions"].parse().unwrap();
    let mut bytes = std::fs::read(&current).unwrap();
    let i = bytes.len() - 9;
    bytes[i] ^= 0x04;
    std::fs::write(&current, &bytes).unwrap();
    run.start("replay-server", "replay-2", &["--resume"]);
    let deadline = std::time::Instant::now() + WAIT;
    let log = loop {
        let log = run.log("replay-2");
        if log.contains("replay server ready") {
            break log;
        }
        assert!(std::time::Instant::now() < deadline, "{log}");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(
        log.contains("ignoring a replay checkpoint") && log.contains("is corrupt"),
        "{log}"
    );
    assert!(
        log.contains(&format!(
            "resumed from the replay checkpoint stored={expected} "
        )),
        "expected the previous checkpoint's {expected} transitions:\n{log}"
    );
    // The damaged one is set aside, so the next checkpoint keeps the one resumed from.
    assert_eq!(
        std::fs::read(dir.join("replay.rejected.safetensors")).unwrap(),
        bytes
    );
    // The previous checkpoint, then the log after it: everything stored at the stop.
    assert!(
        log.contains("replayed the replay log after the checkpoint"),
        "{log}"
    );
    obs.wait_for("its status", WAIT, |r, _| {
        r.inserted_transitions == stored_at_stop
    });
    drop(obs);
    run.stop_all_cleanly();
    // Both generations damaged: the start stops, naming each, instead of starting empty
    // (which would overwrite them at the next checkpoint).
    let previous = dir.join("replay.prev.safetensors");
    for path in [&current, &previous] {
        let mut bytes = std::fs::read(path).unwrap();
        let i = bytes.len() - 17;
        bytes[i] ^= 0x10;
        std::fs::write(path, &bytes).unwrap();
    }
    run.start("replay-server", "replay-3", &["--resume"]);
    let code = run.wait("replay-3", WAIT);
    let log = run.log("replay-3");
    assert!(code.is_some_and(|c| c != 0), "exit {code:?}\n{log}");
    let error = log
        .lines()
        .find(|l| l.contains("no replay checkpoint can be resumed"))
        .unwrap_or_else(|| panic!("no final error in:\n{log}"));
    for file in [&current, &previous] {
        assert!(error.contains(&*file.to_string_lossy()), "{error}");
    }
}
