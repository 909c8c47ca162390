//! The launcher end to end: a small budget trains, evaluates, writes metrics, a checkpoint
//! PyTorch-compatible names, and stops every process cleanly; bad configs and flags fail
//! with errors that name the problem; a SIGKILLed launcher's roles stop cleanly on their own.

use std::process::Command;
use std::time::Duration;
use tests::{bin_dir, test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn launcher_trains_to_its_budget_and_cleans_up() {
    // The S-maze: it has an increasing-horizon goal set, which evaluation covers too.
    let config = format!("{}\n[env]\nmaze = \"S\"\n", test_config(3000));
    let run = TestRun::new("launch", &config);
    // An earlier run of the same name: set aside, not mixed into this one.
    let run_path = run.dir.join(run.name.as_str());
    std::fs::create_dir_all(&run_path).unwrap();
    std::fs::write(run_path.join("eval.csv"), "an earlier run's rows\n").unwrap();
    let out = Command::new(bin_dir().join("cluster"))
        .args(run.role_args())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "cluster failed:\n{stderr}");
    assert!(stderr.contains("step budget reached"), "{stderr}");
    assert!(stderr.contains("held an earlier run"), "{stderr}");
    assert!(
        stderr.contains("(1 earlier run of this name kept beside it, 0.0 MB in all)"),
        "{stderr}"
    );
    let fresh = std::fs::read_to_string(run_path.join("eval.csv")).unwrap();
    assert!(!fresh.contains("an earlier run"), "{fresh}");
    let earlier: Vec<_> = std::fs::read_dir(&run.dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.to_string_lossy()
                .contains(&format!("{}.earlier-", run.name))
        })
        .collect();
    assert_eq!(earlier.len(), 1, "{earlier:?}");
    assert_eq!(
        std::fs::read_to_string(earlier[0].join("eval.csv")).unwrap(),
        "an earlier run's rows\n"
    );
    // Without a terminal: plain progress lines, numbers rounded, no escape sequences.
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains(" progress "))
        .collect();
    assert!(!lines.is_empty(), "{stderr}");
    assert!(!stderr.contains('\x1b'), "escape sequences in piped output");
    for line in &lines {
        for key in [
            "env_steps=",
            "env_steps_per_s=",
            "updates_per_s=",
            "train_success=",
        ] {
            assert!(line.contains(key), "{line}");
        }
        let success = line.split("train_success=").nth(1).unwrap();
        let value = success.split_whitespace().next().unwrap();
        assert!(value == "-" || value.len() == 4, "two decimals: {line}");
    }
    assert!(
        out.stdout.is_empty(),
        "nothing on stdout without a terminal"
    );
    let dir = run.dir.join(run.name.as_str());
    for (file, min_rows) in [
        ("progress.csv", 1),
        ("learner.csv", 1),
        ("replay.csv", 1),
        ("eval.csv", 1),
    ] {
        let text =
            std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(
            text.lines().count() > min_rows,
            "{file} has no data rows:\n{text}"
        );
    }
    // Every evaluation reports the 8 goals of the S-maze's goal set, as rates.
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    let header: Vec<&str> = eval.lines().next().unwrap().split(',').collect();
    let column = header
        .iter()
        .position(|&h| h == "goal_set_success")
        .unwrap();
    for row in eval.lines().skip(1) {
        let goals: Vec<f32> = row
            .split(',')
            .nth(column)
            .unwrap()
            .split(';')
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(goals.len(), 8, "{row}");
        assert!(goals.iter().all(|g| (0.0..=1.0).contains(g)), "{row}");
    }
    // The budget's evaluation (its last multiple of the 500-step interval) is in: the
    // launcher waits for it where it has not run yet (python/tests/test_gym_actor.py
    // checks that case, whose evaluations are slow).
    let last_eval: u64 = eval
        .lines()
        .last()
        .and_then(|row| row.split(',').nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap();
    assert!(last_eval >= 3000, "{eval}");
    // The last progress row reached the budget.
    let progress = std::fs::read_to_string(dir.join("progress.csv")).unwrap();
    let steps: u64 = progress
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(steps >= 3000, "{progress}");
    let ckpt = nets::Tensors::load(&dir.join("learner.safetensors")).unwrap();
    for name in [
        "policy.0.weight",
        "critic1.2.bias",
        "critic2_target.0.weight",
        "log_alpha",
    ] {
        assert!(ckpt.names().any(|n| n == name), "checkpoint lacks {name}");
    }
    assert!(ckpt.get("policy.0.weight", &[32, 4]).is_ok());
    // The launcher is the last one out: it removes even the domain's node counter.
    let all = transport::run_files(&run.name);
    assert!(all.is_empty(), "{all:?}");
}

#[test]
fn bad_configs_and_flags_fail_with_a_named_reason() {
    let bad = TestRun::new("badcfg", "[replay]\nerror_buffer = 1.0\n");
    for bin in ["cluster", "replay-server", "learner", "actor"] {
        let out = Command::new(bin_dir().join(bin))
            .args(bad.role_args())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{bin} accepted a deadlocking rate limiter"
        );
        assert!(stderr.contains("replay.error_buffer"), "{bin}: {stderr}");
    }
    let maze = TestRun::new("badmaze", "[env]\nmaze = \"/nonexistent/maze.toml\"\n");
    let out = Command::new(bin_dir().join("cluster"))
        .args(maze.role_args())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("/nonexistent/maze.toml"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("started"),
        "nothing may start with a bad maze: {stderr}"
    );
    // Each cause once: an error that shows its cause in its message does not also chain it.
    let once = |stderr: &str, cause: &str| {
        assert_eq!(
            stderr.matches(cause).count(),
            1,
            "`{cause}` not once in: {stderr}"
        );
    };
    once(&stderr, "No such file or directory");
    let out = Command::new(bin_dir().join("cluster"))
        .args(["--config", "/nonexistent/c.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    once(
        &String::from_utf8_lossy(&out.stderr),
        "No such file or directory",
    );
    let named = TestRun::new("badname", "");
    let config = named.config.display().to_string();
    let out = Command::new(bin_dir().join("cluster"))
        .args(["--config", &config, "--run", "a/b"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    once(&String::from_utf8_lossy(&out.stderr), "may only contain");
    let unknown = TestRun::new("unknown", "[learner]\nbatchsize = 3\n");
    let out = Command::new(bin_dir().join("learner"))
        .args(unknown.role_args())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("batchsize"));
    let mkl = TestRun::new("badmkl", "");
    let out = Command::new(bin_dir().join("learner"))
        .args(mkl.role_args())
        .env("GCRL_MKL_LIB", "/nonexistent/libmkl_rt.so.2")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("GCRL_MKL_LIB") && stderr.contains("/nonexistent/libmkl_rt.so.2"),
        "{stderr}"
    );
    let out = Command::new(bin_dir().join("actor"))
        .args(["--config", "x.toml", "--bogus-flag"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--bogus-flag"));
    let out = Command::new(bin_dir().join("actor"))
        .args(["--config", "/nonexistent/c.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/c.toml"));
    let out = Command::new(bin_dir().join("cluster"))
        .args(named.role_args())
        .args(["--zenoh-config", "/nonexistent/z.json5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--zenoh-config"));
    // Bridge endpoints and the bridge's binary are checked before any role starts.
    let no_bridge = named.dir.join("bin-without-bridge");
    std::fs::create_dir_all(&no_bridge).unwrap();
    for bin in ["replay-server", "learner", "actor"] {
        let _ = std::os::unix::fs::symlink(bin_dir().join(bin), no_bridge.join(bin));
    }
    let bin_dir_arg = no_bridge.display().to_string();
    for (flags, named_in_error) in [
        (
            vec!["--bridge-listen", "garbage"],
            "--bridge-listen: endpoint `garbage`",
        ),
        (vec!["--connect", ""], "--connect: endpoint ``"),
        (
            vec!["--bridge-listen", "tcp/0.0.0.0:7447"],
            "every interface",
        ),
        (
            vec![
                "--bridge-listen",
                "tcp/127.0.0.1:7447",
                "--bin-dir",
                &bin_dir_arg,
            ],
            "bin-without-bridge/bridge not found",
        ),
    ] {
        let out = Command::new(bin_dir().join("cluster"))
            .args(named.role_args())
            .args(&flags)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flags:?}: {stderr}");
        assert!(stderr.contains(named_in_error), "{flags:?}: {stderr}");
        assert!(
            !stderr.contains("started"),
            "{flags:?} started a role: {stderr}"
        );
    }
    // The Skew-Fit oracle experiment names its flags, the experiment settings' included.
    for (flag, value) in [
        ("--batches", "0"),
        ("--rollouts", "0"),
        ("--batch-size", "0"),
    ] {
        let out = Command::new(bin_dir().join("skewfit-four-rooms"))
            .args(["--alpha", "-1", "--iterations", "1", flag, value])
            .arg("--out")
            .arg(named.dir.join("four-rooms.csv"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag} {value}: {stderr}");
        assert!(stderr.contains(flag), "{flag} {value}: {stderr}");
    }
    // A core role's own fatal error reaches the launcher's: here the replay server finds
    // that its buffer does not fit the machine.
    let huge = TestRun::new(
        "hugecap",
        "[replay]\ncapacity = 100000000000000\n[run]\nrestart_limit = 0\n",
    );
    let out = Command::new(bin_dir().join("cluster"))
        .args(huge.role_args())
        .arg("--no-eval")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("its last error") && stderr.contains("replay.capacity"),
        "{stderr}"
    );
    // A log filter never hides the fatal error, and one that does not parse is named.
    for (filter, named) in [
        ("off", false),
        ("cluster=debug", false),
        ("learner=verbose", true),
    ] {
        for bin in ["cluster", "replay-server", "learner", "actor"] {
            let out = Command::new(bin_dir().join(bin))
                .args(["--config", "/nonexistent/c.toml"])
                .env("RUST_LOG", filter)
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{bin}, RUST_LOG={filter}");
            assert_eq!(
                stderr.matches("/nonexistent/c.toml").count(),
                1,
                "{bin}: {stderr}"
            );
            assert_eq!(stderr.contains("RUST_LOG"), named, "{bin}: {stderr}");
        }
    }
}

#[test]
fn ctrl_c_stops_every_role_and_removes_the_runs_shared_memory() {
    let run = TestRun::new("ctrlc", &test_config(1_000_000_000));
    let child = Command::new(bin_dir().join("cluster"))
        .args(run.role_args())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the learner trains (the progress CSV shows updates), then press "Ctrl-C".
    let progress = run.dir.join(run.name.as_str()).join("progress.csv");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(90);
    loop {
        let text = std::fs::read_to_string(&progress).unwrap_or_default();
        let updates = text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').nth(3)?.parse::<u64>().ok())
            .max()
            .unwrap_or(0);
        if updates > 0 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no training progress:\n{text}"
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    assert!(
        !transport::run_files(&run.name).is_empty(),
        "a running cluster has shared memory"
    );
    // SAFETY: plain syscall on our child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("Ctrl-C"), "{stderr}");
    for role in ["replay-server", "learner", "actor-1", "eval"] {
        assert!(
            stderr.contains(&format!("stopped role={role} status=exit status: 0")),
            "{role} did not exit cleanly:\n{stderr}"
        );
    }
    let left = transport::run_files(&run.name);
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_killed_learner_is_restarted_with_its_checkpoint_and_the_run_finishes() {
    let config = test_config(4000)
        .replace("[run]\n", "[run]\nrestart_backoff_s = 0.2\n")
        .replace("[learner]\n", "[learner]\ncheckpoint_every = 20\n");
    let mut run = TestRun::new("supervise", &config);
    run.start("cluster", "cluster", &["--no-eval"]);
    let mut obs = tests::Observer::new(&run.name);
    obs.wait_for(
        "the learner to train",
        std::time::Duration::from_secs(60),
        |_, l| l.updates >= 50,
    );
    let pid = tests::role_pid(&run.log("cluster"), "learner").expect("the launcher logs role pids");
    // SAFETY: plain syscall on a pid of this test's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    drop(obs);
    let code = run.wait("cluster", std::time::Duration::from_secs(120));
    let log = run.log("cluster");
    assert_eq!(code, Some(0), "{log}");
    assert!(
        log.contains("role died; restarting it") && log.contains("step budget reached"),
        "{log}"
    );
    assert_ne!(
        tests::role_pid(&log, "learner"),
        Some(pid),
        "a new learner process ran"
    );
    let learner_log =
        std::fs::read_to_string(run.dir.join(run.name.as_str()).join("logs/learner.log")).unwrap();
    assert!(
        learner_log.contains("resumed from the checkpoint"),
        "{learner_log}"
    );
}

#[test]
fn a_role_past_its_restart_limit_stops_the_run_with_an_error() {
    let config = test_config(1_000_000).replace("[run]\n", "[run]\nrestart_limit = 0\n");
    let mut run = TestRun::new("limit", &config);
    run.start("cluster", "cluster", &["--no-eval"]);
    let mut obs = tests::Observer::new(&run.name);
    obs.wait_for(
        "the learner to train",
        std::time::Duration::from_secs(60),
        |_, l| l.updates >= 5,
    );
    drop(obs);
    let pid = tests::role_pid(&run.log("cluster"), "learner").expect("the launcher logs role pids");
    // SAFETY: plain syscall on a pid of this test's run.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let code = run.wait("cluster", std::time::Duration::from_secs(60));
    let log = run.log("cluster");
    assert_eq!(code, Some(1), "{log}");
    assert!(log.contains("restart_limit"), "{log}");
    let left = run.leftover_files();
    assert!(left.is_empty(), "files left behind: {left:?}");
}

#[test]
fn a_killed_launcher_takes_its_roles_down_cleanly() {
    let mut run = TestRun::new("orphans", &test_config(1_000_000_000));
    run.start("cluster", "cluster", &[]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the learner to train", WAIT, |_, l| l.updates > 0);
    let log = run.log("cluster");
    let roles = ["replay-server", "learner", "actor-1", "eval"];
    let pids: Vec<i32> = roles
        .iter()
        .map(|r| tests::role_pid(&log, r).unwrap_or_else(|| panic!("no pid for {r}:\n{log}")))
        .collect();
    run.signal("cluster", libc::SIGKILL);
    assert_eq!(run.wait("cluster", Duration::from_secs(10)), None);
    // SAFETY: signal 0 only checks that the process exists.
    let alive = || -> Vec<i32> {
        (pids.iter().copied())
            .filter(|&p| unsafe { libc::kill(p, 0) } == 0)
            .collect()
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while !alive().is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "roles {:?} outlived their launcher",
            alive()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // They stopped as on Ctrl-C, not by a kill: the learner wrote its final checkpoint.
    let logs = run.dir.join(run.name.as_str()).join("logs");
    let learner = std::fs::read_to_string(logs.join("learner.log")).unwrap();
    assert!(
        learner.contains("learner stopping; checkpoint written"),
        "{learner}"
    );
    let left = run.leftover_files();
    println!("files left by the roles of a killed launcher: {left:?}");
}

#[test]
fn on_a_terminal_the_launcher_shows_one_status_block() {
    // `script` runs the launcher on a pseudo-terminal and copies what it draws.
    let run = TestRun::new("tty", &test_config(2000));
    let cluster = bin_dir().join("cluster");
    let mut command = cluster.display().to_string();
    for arg in run.role_args() {
        command.push(' ');
        command.push_str(&arg);
    }
    let out = Command::new("script")
        .args(["-qfec", &command, "/dev/null"])
        .output()
        .expect("util-linux's script runs the launcher on a pseudo-terminal");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "cluster failed:\n{text}");
    for part in [
        "env steps  ",
        "ETA",
        "env steps/s ",
        "updates/s ",
        "success: training goals ",
        "hard test ",
        "restarts 0",
        "rejected 0",
    ] {
        assert!(text.contains(part), "no `{part}` in the block:\n{text}");
    }
    // The bar reached the budget, and the periodic plain lines are not printed.
    assert!(text.contains("2,000/2,000 env steps"), "{text}");
    assert!(!text.contains(" progress env_steps="), "{text}");
    // Log lines still appear (above the block).
    assert!(text.contains("step budget reached"), "{text}");
}
