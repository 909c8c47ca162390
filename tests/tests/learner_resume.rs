//! The learner survives SIGKILL: restarted with `--resume` it continues from its last
//! checkpoint with its update counter and weight version intact, and the run goes on; a
//! checkpoint that cannot be used is reported and the generation before it resumed; with
//! none before it, a bit-flipped or forged checkpoint is refused with an error naming the file.

use nets::Tensors;
use std::time::Duration;
use tests::{log_count, test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);

/// Starts a learner with `--resume` that must refuse its checkpoint: exit status 1; its log.
fn refused_resume(run: &mut TestRun, label: &str) -> String {
    run.start("learner", label, &["--resume"]);
    let code = run.wait(label, Duration::from_secs(30));
    let log = run.log(label);
    assert_eq!(code, Some(1), "{log}");
    log
}

fn counter(t: &Tensors, key: &str) -> u64 {
    t.metadata[key].parse().unwrap()
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_refuses_a_corrupt_one() {
    let config =
        test_config(1_000_000).replace("[learner]\n", "[learner]\ncheckpoint_every = 20\n");
    let mut run = TestRun::new("resume", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("60 updates", WAIT, |_, l| l.updates >= 60);

    run.signal("learner", libc::SIGKILL);
    assert_eq!(run.wait("learner", Duration::from_secs(10)), None);
    let path = run.dir.join(run.name.as_str()).join("learner.safetensors");
    let saved = Tensors::load(&path).expect("a complete checkpoint survives SIGKILL");
    let (updates, version) = (
        counter(&saved, "updates"),
        counter(&saved, "weight_version"),
    );
    assert!(
        updates >= 40 && updates % 20 == 0,
        "checkpoint at {updates} updates"
    );

    // Restarted with --resume: every status it publishes continues from the checkpoint.
    let seen = obs.learner_history.len();
    run.start("learner", "learner-2", &["--resume"]);
    obs.wait_for("training to continue", WAIT, |_, l| {
        l.updates >= updates + 50
    });
    let after = &obs.learner_history[seen..];
    assert!(!after.is_empty());
    for s in after {
        assert!(
            s.updates >= updates && s.weight_version >= version,
            "restarted from scratch? {s:?} after a checkpoint at {updates} / {version}"
        );
    }
    assert!(run.log("learner-2").contains("resumed from the checkpoint"));

    // A clean stop writes a final checkpoint. Resumed on another maze of the same
    // dimensions, the learner refuses (its checkpoint names its [env]).
    run.signal("learner-2", libc::SIGTERM);
    assert_eq!(run.wait("learner-2", Duration::from_secs(20)), Some(0));
    std::fs::write(&run.config, format!("{config}[env]\nmaze = \"S\"\n")).unwrap();
    let log = refused_resume(&mut run, "learner-other-maze");
    assert!(
        log.contains("another environment") && log.contains("maze = \"S\""),
        "{log}"
    );
    // ... and so it does for another method (its learner.csv, whose columns differ and
    // would be refused first, moved away).
    let csv = run.dir.join(run.name.as_str()).join("learner.csv");
    std::fs::rename(&csv, csv.with_extension("csv.sac")).unwrap();
    std::fs::write(
        &run.config,
        config.replace("name = \"sac\"", "name = \"td3\""),
    )
    .unwrap();
    let log = refused_resume(&mut run, "learner-other-method");
    assert!(
        log.contains("holds a sac learner, this config trains td3"),
        "{log}"
    );
    std::fs::write(&run.config, &config).unwrap();
    std::fs::rename(csv.with_extension("csv.sac"), &csv).unwrap();
    let good = std::fs::read(&path).unwrap();
    // A run on a maze file is not resumed once the file was edited: the checkpoint, here
    // forged to be one of such a run, holds the file's digest.
    let maze = run.dir.join("corridor.toml");
    std::fs::write(&maze, include_str!("../../envs/mazes/U.toml")).unwrap();
    let on_file = format!("{config}[env]\nmaze = \"{}\"\n", maze.display());
    let mut forged = Tensors::load(&path).unwrap();
    let parsed = config::ExperimentConfig::from_toml(&on_file).unwrap();
    forged.metadata.extend(parsed.env_metadata());
    forged.save(&path).unwrap();
    std::fs::write(&run.config, &on_file).unwrap();
    let edited = include_str!("../../envs/mazes/U.toml").to_string() + "\n# edited\n";
    std::fs::write(&maze, edited).unwrap();
    let log = refused_resume(&mut run, "learner-edited-maze");
    assert!(
        log.contains("corridor.toml has changed since the checkpoint"),
        "{log}"
    );
    std::fs::write(&run.config, &config).unwrap();
    std::fs::write(&path, &good).unwrap();
    // A counter no run reaches (a forged checkpoint, its checksum recomputed) is refused,
    // and the learner resumes from the generation before it instead.
    let prev = path.with_file_name("learner.prev.safetensors");
    let prev_updates = counter(
        &Tensors::load(&prev).expect("the generation before"),
        "updates",
    );
    let mut forged = Tensors::load(&path).unwrap();
    forged
        .metadata
        .insert("updates".into(), u64::MAX.to_string());
    forged.save(&path).unwrap();
    let seen = obs.learner_history.len();
    run.start("learner", "learner-fallback", &["--resume"]);
    obs.wait_until(
        "the learner resumed from the generation before",
        WAIT,
        |o| o.learner_history.len() >= seen + 3,
    );
    run.signal("learner-fallback", libc::SIGTERM);
    assert_eq!(
        run.wait("learner-fallback", Duration::from_secs(20)),
        Some(0)
    );
    let log = run.log("learner-fallback");
    assert!(
        log.contains("ignoring a learner checkpoint that cannot be used")
            && log.contains("lacks a valid `updates`"),
        "{log}"
    );
    let resumed = log
        .lines()
        .find(|l| l.contains("resumed from the checkpoint"))
        .unwrap_or_else(|| panic!("{log}"));
    assert!(resumed.contains("learner.prev.safetensors"), "{resumed}");
    assert_eq!(
        log_count(&log, "resumed from the checkpoint", "updates"),
        Some(prev_updates)
    );
    // The forged one was set aside, so the fallback's checkpoints never pushed out the
    // generation it resumed from for it.
    let rejected = path.with_file_name("learner.rejected.safetensors");
    assert_eq!(
        Tensors::load(&rejected).unwrap().metadata["updates"],
        u64::MAX.to_string()
    );
    let kept = counter(&Tensors::load(&prev).unwrap(), "updates");
    assert!((prev_updates..1 << 53).contains(&kept), "{kept}");
    // With no generation before it, the forged one stops the start.
    std::fs::remove_file(&prev).unwrap();
    forged.save(&path).unwrap();
    let log = refused_resume(&mut run, "learner-forged");
    assert!(
        log.contains("lacks a valid `updates`")
            && log.contains("no learner checkpoint can be resumed"),
        "{log}"
    );
    std::fs::write(&path, good).unwrap();
    // Flip one bit of the checkpoint's data and resume again.
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 5;
    bytes[last] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let log = refused_resume(&mut run, "learner-3");
    assert!(
        log.contains("corrupt") && log.contains("learner.safetensors"),
        "{log}"
    );
    drop(obs);
    run.stop_all_cleanly();
}

/// A learner whose updates diverge (learning rates of 1e30 drive its networks to NaN
/// within a few updates) stops with an error saying so, before any non-finite weights reach
/// the actors or a checkpoint.
#[test]
fn a_diverging_learner_stops_naming_it_and_publishes_nothing_non_finite() {
    let config = format!(
        "{}[sac]\ncritic_lr = 1e30\nactor_lr = 1e30\n",
        test_config(1_000_000).replace("[learner]\n", "[learner]\ncheckpoint_every = 20\n")
    );
    let mut run = TestRun::new("diverge", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    assert_eq!(run.wait("learner", WAIT), Some(1));
    let log = run.log("learner");
    assert!(log.contains("training diverged"), "{log}");
    let path = run.dir.join(run.name.as_str()).join("learner.safetensors");
    if path.exists() {
        Tensors::load(&path).expect("a checkpoint from before the divergence");
    }
    run.signal("actor-1", libc::SIGTERM);
    assert_eq!(run.wait("actor-1", Duration::from_secs(20)), Some(0));
    let log = run.log("actor-1");
    assert!(log.contains("rejected_weights=0"), "{log}");
}
