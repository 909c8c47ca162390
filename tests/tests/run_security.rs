//! Every shared-memory segment and iceoryx2 file of a run belongs to the user who started it
//! and is private to that user (no group or world access): another user can neither read the
//! run's data nor attach to it. (Trust model: docs/DESIGN.md, "Who can attach".)

use std::os::unix::fs::MetadataExt;
use std::time::Duration;
use tests::{test_config, Observer, TestRun};

#[test]
fn a_runs_files_are_private_to_its_user() {
    let mut run = TestRun::new("private", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("episodes and batches", Duration::from_secs(90), |r, l| {
        r.inserted_episodes >= 3 && l.updates > 0
    });
    let me = std::fs::metadata("/proc/self").unwrap().uid();
    let files = transport::run_files(&run.name);
    assert!(files.len() > 10, "a running cluster has files: {files:?}");
    for path in &files {
        let Ok(meta) = std::fs::symlink_metadata(path) else {
            continue; // removed meanwhile
        };
        assert_eq!(meta.uid(), me, "{} is not ours", path.display());
        assert_eq!(
            meta.mode() & 0o077,
            0,
            "{} is accessible to others: mode {:o}",
            path.display(),
            meta.mode() & 0o777
        );
    }
    drop(obs);
    run.stop_all_cleanly();
}
