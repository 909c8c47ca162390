//! A run claims its name on this machine: a second launcher of the same name (in another
//! run directory) and a replay server started alone for it are refused with an error that
//! names the holder, while the run's own roles (restarts included) and attached actors go
//! on. A killed launcher's claim is taken over by the next one.

use std::process::Command;
use std::time::Duration;
use tests::{bin_dir, test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);

/// Runs `bin` for `run`'s name in a run directory of its own; returns (exit code, stderr).
fn start_elsewhere(run: &TestRun, bin: &str) -> (Option<i32>, String) {
    let other_dir = run.dir.join("elsewhere");
    std::fs::create_dir_all(&other_dir).unwrap();
    let out = Command::new(bin_dir().join(bin))
        .args(["--config", &run.config.display().to_string()])
        .args(["--run", run.name.as_str()])
        .args(["--run-dir", &other_dir.display().to_string()])
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_second_run_of_the_same_name_is_refused_and_a_dead_claim_is_taken_over() {
    let mut run = TestRun::new("claim", &test_config(1_000_000_000));
    let launcher = run.start("cluster", "cluster", &["--no-eval"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the run to train", WAIT, |r, l| {
        r.inserted_episodes > 0 && l.updates > 0
    });
    for bin in ["cluster", "replay-server"] {
        let (code, stderr) = start_elsewhere(&run, bin);
        assert_eq!(
            code,
            Some(1),
            "{bin} started beside a running run:\n{stderr}"
        );
        let holder = format!("launcher pid {launcher}");
        assert!(
            stderr.contains("already running") && stderr.contains(&holder),
            "{bin}: the error must name the running launcher ({holder}):\n{stderr}"
        );
    }
    // An actor attaches to the running run as before.
    run.start("actor", "attached", &["--id", "9"]);
    obs.wait_for("the attached actor's episodes", WAIT, |r, _| {
        r.episodes_by_actor.iter().any(|&(id, n)| id == 9 && n > 0)
    });
    // The launcher dies without cleaning up: its claim dies with it, and its roles stop
    // on their own (they follow their launcher).
    let log = run.log("cluster");
    let pids: Vec<i32> = ["replay-server", "learner", "actor-1"]
        .iter()
        .map(|r| tests::role_pid(&log, r).unwrap_or_else(|| panic!("no pid for {r}:\n{log}")))
        .collect();
    run.signal("cluster", libc::SIGKILL);
    assert_eq!(run.wait("cluster", Duration::from_secs(10)), None);
    drop(obs);
    run.signal("attached", libc::SIGTERM);
    run.wait("attached", Duration::from_secs(20));
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    // SAFETY: signal 0 only checks that the process exists.
    while pids.iter().any(|&p| unsafe { libc::kill(p, 0) } == 0) {
        assert!(
            std::time::Instant::now() < deadline,
            "roles outlived their launcher"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        !transport::claim::RunClaim::is_held(&run.name),
        "a dead launcher's claim"
    );
    let next = Command::new(bin_dir().join("cluster"))
        .args(run.role_args())
        .args(["--no-eval", "--env-steps", "2000"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&next.stderr);
    assert!(
        next.status.success(),
        "the next run of the name was refused:\n{stderr}"
    );
}
