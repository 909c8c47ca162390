//! Actors on another host, through the zenoh bridge. Two "hosts" are Linux network
//! namespaces joined by a veth pair; the actor host also gets its own /dev/shm and
//! /tmp/iceoryx2 (a mount namespace), so its iceoryx2 domain is as separate as on another
//! machine. Replay server, learner and the hub bridge run in one namespace, the remote bridge
//! and two actors in the other. Training must advance on episodes that crossed the link and
//! on weights that came back; then the link is cut for longer than the zenoh lease (the
//! session really dies) and restored: the remote side reconnects and resends what was in
//! flight, the hub drops the repeats, and at the end every episode the actors reported
//! handed over is stored exactly once.
//!
//! Needs the bridge binary (`cargo build --release -p bridge`), so the default suite lists
//! it as ignored; `deploy/test.sh --zenoh` builds the bridge and runs it. Where network
//! namespaces cannot be made (no root, no iproute2 / util-linux) it fails and says why: a
//! run that asked for this test must not pass without it.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};
use tests::{bin_dir, test_config, Observer, TestRun};

/// A zenoh lease far below the default 10 s, so that a 6 s cut closes the session.
const ZENOH_CONFIG: &str = "{ transport: { link: { tx: { lease: 2000 } } } }";
const CUT: Duration = Duration::from_secs(6);

fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0])
        .args(&args[1..])
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Two namespaces, a veth pair between them, and the actor host's mount namespace;
/// removed on drop.
struct Hosts {
    hub: String,
    remote: String,
    hub_if: String,
    mounts: PathBuf,
}

const MOUNT_DIR: &str = "/run/gcrl-test-mnt";
const HUB_IP: &str = "10.77.0.1";
const REMOTE_IP: &str = "10.77.0.2";

impl Hosts {
    fn create() -> Result<Self, String> {
        let id = std::process::id();
        let hosts = Self {
            hub: format!("gcrl-hub-{id}"),
            remote: format!("gcrl-act-{id}"),
            hub_if: "veth-hub".into(),
            mounts: PathBuf::from(MOUNT_DIR).join(format!("act-{id}")),
        };
        let (h, r) = (hosts.hub.as_str(), hosts.remote.as_str());
        sh(&["ip", "netns", "add", h])?;
        sh(&["ip", "netns", "add", r])?;
        sh(&[
            "ip", "link", "add", "veth-hub", "netns", h, "type", "veth", "peer", "name",
            "veth-act", "netns", r,
        ])?;
        for (ns, dev, ip) in [(h, "veth-hub", HUB_IP), (r, "veth-act", REMOTE_IP)] {
            sh(&[
                "ip",
                "-n",
                ns,
                "addr",
                "add",
                &format!("{ip}/24"),
                "dev",
                dev,
            ])?;
            sh(&["ip", "-n", ns, "link", "set", dev, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        // A persistent mount namespace for the actor host, with private shared-memory dirs.
        std::fs::create_dir_all(MOUNT_DIR).map_err(|e| format!("{MOUNT_DIR}: {e}"))?;
        if sh(&["mountpoint", "-q", MOUNT_DIR]).is_err() {
            sh(&["mount", "--bind", MOUNT_DIR, MOUNT_DIR])?;
            sh(&["mount", "--make-private", MOUNT_DIR])?;
        }
        std::fs::write(&hosts.mounts, "").map_err(|e| e.to_string())?;
        let mounts = format!("--mount={}", hosts.mounts.display());
        sh(&[
            "unshare",
            &mounts,
            "--propagation",
            "private",
            "sh",
            "-c",
            "mount -t tmpfs tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && \
             mount -t tmpfs tmpfs /tmp/iceoryx2",
        ])?;
        Ok(hosts)
    }

    fn on_hub(&self) -> Vec<String> {
        ["ip", "netns", "exec", &self.hub]
            .map(String::from)
            .to_vec()
    }

    fn on_remote(&self) -> Vec<String> {
        vec![
            "nsenter".into(),
            format!("--net=/run/netns/{}", self.remote),
            format!("--mount={}", self.mounts.display()),
            "--".into(),
        ]
    }

    fn link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        sh(&["ip", "-n", &self.hub, "link", "set", &self.hub_if, state]).unwrap();
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = sh(&["umount", &self.mounts.display().to_string()]);
        let _ = std::fs::remove_file(&self.mounts);
        let _ = sh(&["ip", "netns", "del", &self.hub]);
        let _ = sh(&["ip", "netns", "del", &self.remote]);
    }
}

/// Per-actor report lines: (incarnation, sequence, transitions).
fn reported(path: &std::path::Path) -> Vec<(u64, u64, u64)> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<u64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[0], f[1], f[2])
        })
        .collect()
}

/// The last row of a bridge's stats CSV, by column name.
fn bridge_stats(path: &std::path::Path) -> std::collections::HashMap<String, u64> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let last = lines.last().unwrap_or_default();
    header
        .iter()
        .zip(last.split(','))
        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
        .collect()
}

#[test]
#[ignore = "needs the zenoh bridge and root: deploy/test.sh --zenoh runs it"]
fn actors_in_another_namespace_train_through_the_bridge_and_survive_a_cut_link() {
    assert!(
        bin_dir().join("bridge").exists(),
        "the bridge binary is not built: cargo build --release -p bridge (deploy/test.sh --zenoh does)"
    );
    let hosts = Hosts::create().unwrap_or_else(|e| {
        panic!("cannot create network namespaces here (needs root, iproute2, util-linux): {e}")
    });
    let mut run = TestRun::new("zenoh", &test_config(1_000_000));
    let zenoh_config = run.dir.join("zenoh.json5");
    std::fs::write(&zenoh_config, ZENOH_CONFIG).unwrap();
    let zenoh_config = zenoh_config.display().to_string();
    let endpoint = format!("tcp/{HUB_IP}:7447");
    let (hub, remote) = (hosts.on_hub(), hosts.on_remote());
    run.start_wrapped(&hub, "replay-server", "replay", &[]);
    run.start_wrapped(&hub, "learner", "learner", &[]);
    let hub_bridge = [
        "--listen",
        &endpoint,
        "--zenoh-config",
        &zenoh_config,
        "--name",
        "hub",
    ];
    run.start_wrapped(&hub, "bridge", "hub-bridge", &hub_bridge);
    let remote_bridge = [
        "--connect",
        &endpoint,
        "--zenoh-config",
        &zenoh_config,
        "--name",
        "act",
    ];
    run.start_wrapped(&remote, "bridge", "act-bridge", &remote_bridge);
    let reports: Vec<PathBuf> = (1..=2)
        .map(|i| run.dir.join(format!("report-{i}.csv")))
        .collect();
    for (i, report) in reports.iter().enumerate() {
        let id = (i + 1).to_string();
        let report = report.display().to_string();
        run.start_wrapped(
            &remote,
            "actor",
            &format!("actor-{id}"),
            &["--id", &id, "--report", &report],
        );
    }

    // The observer sits on the hub's iceoryx2 domain (the host's /dev/shm).
    let mut obs = Observer::new(&run.name);
    obs.wait_for(
        "episodes from the actor host",
        Duration::from_secs(60),
        |r, _| r.inserted_episodes >= 5,
    );
    obs.wait_for(
        "training on them, and episodes collected with trained weights",
        Duration::from_secs(90),
        |r, l| l.updates >= 100 && r.newest_policy_version > 0,
    );
    assert_eq!(obs.last_replay.actor_incarnations, 2);

    // Watch the learner through the cut: the longest time without a new update.
    let watch = |obs: &mut Observer, for_: Duration, longest: &mut Duration| {
        let until = Instant::now() + for_;
        let (mut updates, mut since) = (obs.last_learner.updates, Instant::now());
        while Instant::now() < until {
            obs.poll();
            if obs.last_learner.updates > updates {
                (updates, since) = (obs.last_learner.updates, Instant::now());
            }
            *longest = (*longest).max(since.elapsed());
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let mut longest_stall = Duration::ZERO;
    watch(&mut obs, Duration::from_secs(3), &mut longest_stall);
    let before = obs.last_replay.clone();
    hosts.link(false);
    watch(&mut obs, CUT, &mut longest_stall);
    let during = obs.last_replay.clone();
    hosts.link(true);
    obs.wait_for(
        "episodes again after the cut",
        Duration::from_secs(60),
        |r, _| r.inserted_episodes >= during.inserted_episodes + 5,
    );
    let version_after_cut = obs.last_learner.weight_version;
    obs.wait_for(
        "episodes collected with weights sent after the cut",
        Duration::from_secs(60),
        |r, _| r.newest_policy_version >= version_after_cut,
    );
    watch(&mut obs, Duration::from_secs(3), &mut longest_stall);
    let act_log = std::fs::read_to_string(run.dir.join("act-bridge.log")).unwrap_or_default();
    eprintln!(
        "episodes stored: {} before the cut, {} at its end, {} now; longest learner stall {:.1} s",
        before.inserted_episodes,
        during.inserted_episodes,
        obs.last_replay.inserted_episodes,
        longest_stall.as_secs_f32()
    );
    assert!(
        act_log.contains("link down") && act_log.contains("link up"),
        "the remote bridge saw no reconnection:\n{act_log}"
    );
    // The learner trains from its buffer meanwhile; only the rate limiter may pause it, and
    // not for longer than the cut plus the reconnection (retry period 2 s).
    assert!(
        longest_stall < CUT + Duration::from_secs(4),
        "the learner stalled for {longest_stall:?}"
    );

    // Stop the actors, let the remote bridge's window drain, then account.
    for i in 1..=2 {
        let label = format!("actor-{i}");
        run.signal(&label, libc::SIGTERM);
        assert_eq!(
            run.wait(&label, Duration::from_secs(20)),
            Some(0),
            "{}",
            run.log(&label)
        );
    }
    let episodes: Vec<(u64, u64, u64)> = reports.iter().flat_map(|p| reported(p)).collect();
    let transitions: u64 = episodes.iter().map(|e| e.2).sum();
    obs.wait_for(
        "every reported episode stored",
        Duration::from_secs(30),
        |r, _| r.inserted_episodes >= episodes.len() as u64,
    );
    std::thread::sleep(Duration::from_secs(2));
    obs.wait_for("the final status", Duration::from_secs(5), |_, _| true);
    let r = &obs.last_replay;
    let run_path = run.dir.join(run.name.as_str());
    let hub_stats = bridge_stats(&run_path.join("bridge-hub.csv"));
    let act_stats = bridge_stats(&run_path.join("bridge-act.csv"));
    eprintln!(
        "reported {} episodes / {transitions} transitions; stored {} / {}; hub bridge: {} \
         repeats dropped, {} missing, {} rejected; remote bridge resent {}",
        episodes.len(),
        r.inserted_episodes,
        r.inserted_transitions,
        hub_stats["duplicates"],
        hub_stats["missing"],
        hub_stats["episodes_rejected"],
        act_stats["episodes_resent"],
    );
    assert_eq!(
        r.inserted_episodes,
        episodes.len() as u64,
        "stored episodes"
    );
    assert_eq!(r.inserted_transitions, transitions, "stored transitions");
    assert_eq!(r.rejected_messages, 0);
    assert_eq!(hub_stats["episodes_rejected"], 0);
    assert!(hub_stats["weights_sent"] > 0 && act_stats["weights_forwarded"] > 0);
    run.stop_all_cleanly();
}
