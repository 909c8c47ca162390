//! Helpers for integration tests: locate the role binaries, start roles as real processes
//! of a uniquely named run, observe the run through its own status channels, and check the
//! shared-memory files it leaves.
//!
//! The role binaries must be built first (`cargo build --release --bins`; the project's
//! test script does it).

use config::RunName;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use transport::{Channel, ControlSubscriber, Transport};
use wire::message::{ControlMessage, LearnerStatus, ReplayStatus};

/// Directory of the workspace's binaries for the profile this test was built with.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps layout")
        .to_path_buf();
    for bin in ["replay-server", "learner", "actor", "cluster", "lockstep"] {
        assert!(
            dir.join(bin).exists(),
            "{} is missing: build the role binaries first (cargo build --release --bins)",
            dir.join(bin).display()
        );
    }
    dir
}

/// A small, fast experiment config for tests (tiny networks, early sampling).
pub fn test_config(env_steps: u64) -> String {
    test_config_for("sac", env_steps)
}

/// [`test_config`] for a given method (`sac`, `ris`, `td3`).
pub fn test_config_for(algorithm: &str, env_steps: u64) -> String {
    format!(
        r#"
[run]
env_steps = {env_steps}
actors = 1
[algorithm]
name = "{algorithm}"
hidden = [32, 32]
[learner]
batch_size = 64
publish_every = 5
log_every_s = 0.5
[replay]
capacity = 2000000
samples_per_insert = 64.0
min_size_to_sample = 300
error_buffer = 12800.0
prefetch = 2
[actor]
random_steps = 300
[eval]
interval_env_steps = 500
hard_episodes = 2
train_goal_episodes = 2
"#
    )
}

/// A run with a unique name and its own directory; kills its processes when dropped.
pub struct TestRun {
    pub name: RunName,
    pub dir: PathBuf,
    pub config: PathBuf,
    children: Vec<(String, Child)>,
}

impl TestRun {
    pub fn new(tag: &str, config_text: &str) -> Self {
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_micros()
            % 1_000_000_000;
        let name = RunName::new(&format!("t-{tag}-{}-{stamp}", std::process::id())).unwrap();
        let dir = std::env::temp_dir().join("gcrl-tests").join(name.as_str());
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("config.toml");
        std::fs::write(&config, config_text).unwrap();
        Self {
            name,
            dir,
            config,
            children: Vec::new(),
        }
    }

    pub fn role_args(&self) -> Vec<String> {
        vec![
            "--config".into(),
            self.config.display().to_string(),
            "--run".into(),
            self.name.to_string(),
            "--run-dir".into(),
            self.dir.display().to_string(),
        ]
    }

    /// Starts `bin` with the run's arguments plus `extra`; output goes to `<label>.log`.
    pub fn start(&mut self, bin: &str, label: &str, extra: &[&str]) -> u32 {
        self.start_wrapped(&[], bin, label, extra)
    }

    /// [`Self::start`] under a wrapper command that execs the role (e.g. `ip netns exec NS`,
    /// `nsenter ...`), so that signals still reach the role itself.
    pub fn start_wrapped(
        &mut self,
        wrapper: &[String],
        bin: &str,
        label: &str,
        extra: &[&str],
    ) -> u32 {
        let log = std::fs::File::create(self.dir.join(format!("{label}.log"))).unwrap();
        let exe = bin_dir().join(bin);
        let mut command = match wrapper.split_first() {
            Some((first, rest)) => {
                let mut c = Command::new(first);
                c.args(rest).arg(&exe);
                c
            }
            None => Command::new(&exe),
        };
        let child = command
            .args(self.role_args())
            .args(extra)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {bin}: {e}"));
        let pid = child.id();
        self.children.push((label.to_string(), child));
        pid
    }

    pub fn signal(&mut self, label: &str, signal: i32) {
        let (_, child) = self
            .children
            .iter_mut()
            .find(|(l, _)| l == label)
            .expect("no such role");
        // SAFETY: plain syscall on a child we spawned.
        unsafe { libc::kill(child.id() as i32, signal) };
    }

    /// Waits for a role to exit and returns its exit code (None: killed by a signal).
    pub fn wait(&mut self, label: &str, timeout: Duration) -> Option<i32> {
        let idx = self
            .children
            .iter()
            .position(|(l, _)| l == label)
            .expect("no such role");
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.children[idx].1.try_wait().unwrap() {
                self.children.remove(idx);
                return status.code();
            }
            assert!(
                Instant::now() < deadline,
                "{label} did not exit within {timeout:?}\n{}",
                self.log(label)
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM to every remaining role; asserts that each exits cleanly with code 0.
    pub fn stop_all_cleanly(&mut self) {
        let labels: Vec<String> = self.children.iter().map(|(l, _)| l.clone()).collect();
        for l in &labels {
            self.signal(l, libc::SIGTERM);
        }
        for l in &labels {
            let code = self.wait(l, Duration::from_secs(20));
            assert_eq!(code, Some(0), "{l} did not stop cleanly\n{}", self.log(l));
        }
    }

    pub fn log(&self, label: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{label}.log"))).unwrap_or_default()
    }

    /// Shared-memory and iceoryx2 files of this run that still exist, except the domain's
    /// persistent node counter that iceoryx2 keeps by design (see `transport::run_files`).
    pub fn leftover_files(&self) -> Vec<PathBuf> {
        transport::run_files(&self.name)
            .into_iter()
            .filter(|p| !p.to_string_lossy().ends_with(".global_mgmt"))
            .collect()
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        for (_, child) in self.children.iter_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
        transport::remove_run_files(&self.name);
    }
}

/// Watches a run through its status channels, like any other participant.
pub struct Observer {
    replay: ControlSubscriber,
    learner: ControlSubscriber,
    pub last_replay: ReplayStatus,
    pub last_learner: LearnerStatus,
    /// Every distinct learner status seen, oldest first.
    pub learner_history: Vec<LearnerStatus>,
    /// The last status message that failed validation, if any (e.g. role binaries built
    /// from older sources than this test: rebuild them with `cargo build --release --bins`).
    pub last_invalid: Option<String>,
    // Declared last: dropped after its ports.
    _transport: Transport,
}

impl Observer {
    pub fn new(run: &RunName) -> Self {
        let transport = Transport::open(run, "observer").unwrap();
        Self {
            replay: transport.control_subscriber(Channel::ReplayStatus).unwrap(),
            learner: transport
                .control_subscriber(Channel::LearnerStatus)
                .unwrap(),
            last_replay: ReplayStatus::default(),
            last_learner: LearnerStatus::default(),
            learner_history: Vec::new(),
            last_invalid: None,
            _transport: transport,
        }
    }

    /// Takes every status message that arrived since the last call.
    pub fn poll(&mut self) {
        for subscriber in [&self.replay, &self.learner] {
            while let Some(message) = subscriber.receive().unwrap() {
                match message {
                    Ok(ControlMessage::Replay(s)) => self.last_replay = s,
                    Ok(ControlMessage::Learner(s)) => {
                        if self.learner_history.last() != Some(&s) {
                            self.learner_history.push(s.clone());
                        }
                        self.last_learner = s;
                    }
                    Ok(other) => self.last_invalid = Some(format!("unexpected {other:?}")),
                    Err(e) => self.last_invalid = Some(e.to_string()),
                }
            }
        }
    }

    /// Polls until `done(replay, learner)` holds; panics with `what` after `timeout`.
    pub fn wait_for(
        &mut self,
        what: &str,
        timeout: Duration,
        done: impl Fn(&ReplayStatus, &LearnerStatus) -> bool,
    ) {
        self.wait_until(what, timeout, |o| done(&o.last_replay, &o.last_learner))
    }

    /// Polls until `done(self)` holds (e.g. on the learner's history); panics with `what`
    /// after `timeout`.
    pub fn wait_until(&mut self, what: &str, timeout: Duration, done: impl Fn(&Self) -> bool) {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            if done(self) {
                let waited =
                    timeout.saturating_sub(deadline.saturating_duration_since(Instant::now()));
                eprintln!("waited {:.1} s for {what}", waited.as_secs_f32());
                return;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}; last replay status {:?}, learner status {:?}, \
                 last invalid status message: {:?} (stale role binaries? cargo build --release --bins)",
                self.last_replay,
                self.last_learner,
                self.last_invalid
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// The number a role logged as `key=N` on the first log line containing `line` (e.g. the
/// counts of an "actor stopping" line).
pub fn log_count(log: &str, line: &str, key: &str) -> Option<u64> {
    log.lines()
        .find(|l| l.contains(line))?
        .split(&format!("{key}="))
        .nth(1)?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The pid the launcher logged for `role` (its latest start).
pub fn role_pid(log: &str, role: &str) -> Option<i32> {
    log.lines()
        .rev()
        .filter(|l| l.contains(" started ") && l.contains(&format!("role=\"{role}\"")))
        .filter_map(|l| {
            l.split("pid=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .next()
}
