//! The replay server's write-ahead log under fire: SIGKILLed six times at random moments
//! (two of them while a checkpoint is being written, the others during the log appends
//! that go on all the time) in a run with two actors, restarted each time with `--resume`.
//! At the end every episode an actor was told is durable is stored exactly once, with the
//! content it sent (per actor incarnation: the same episodes, in order, with the same
//! lengths and CRC-32 of their states; after them at most the actor's window of episodes
//! still unacknowledged when it stopped), and training went on after the last kill. And a
//! damaged record in the log costs that episode alone, its actor's later ones kept; a whole
//! record holding an episode no actor's message could carry is dropped, named, never stored.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tests::{test_config, Observer, TestRun};

const WAIT: Duration = Duration::from_secs(90);
const KILLS: usize = 6;

/// (sequence, transitions, CRC-32 of the states) per actor incarnation, in report order.
type Episodes = BTreeMap<u64, Vec<(u64, u64, u64)>>;

fn reported(paths: &[std::path::PathBuf]) -> Episodes {
    let mut out = Episodes::new();
    for path in paths {
        for line in std::fs::read_to_string(path).unwrap().lines().skip(1) {
            let f: Vec<u64> = line.split(',').map(|v| v.parse().unwrap()).collect();
            out.entry(f[0]).or_default().push((f[1], f[2], f[3]));
        }
    }
    out
}

/// What the replay server's checkpoint holds, per incarnation in stored order:
/// (transitions, CRC-32 of the episode's `obs` rows).
fn stored(checkpoint: &nets::Tensors) -> BTreeMap<u64, Vec<(u64, u64)>> {
    let (_, shape, obs) = checkpoint
        .iter()
        .find(|(name, _, _)| *name == "obs")
        .expect("obs");
    let width = shape[1];
    let mut out: BTreeMap<u64, Vec<(u64, u64)>> = BTreeMap::new();
    let mut row = 0;
    // One row per episode: len, success, sender_id, incarnation.
    for f in checkpoint.u64_rows("episodes", 4).unwrap().chunks_exact(4) {
        let (len, incarnation) = (f[0] as usize, f[3]);
        let mut h = crc32fast::Hasher::new();
        for v in &obs[row * width..(row + len) * width] {
            h.update(&v.to_le_bytes());
        }
        row += len;
        out.entry(incarnation)
            .or_default()
            .push((len as u64, u64::from(h.finalize())));
    }
    out
}

#[test]
fn durable_episodes_survive_random_kills_of_the_replay_server_exactly_once() {
    let config =
        test_config(1_000_000).replace("[replay]\n", "[replay]\ncheckpoint_every_s = 0.7\n");
    let mut run = TestRun::new("wal", &config);
    let reports: Vec<_> = (1..=2)
        .map(|i| run.dir.join(format!("report-{i}.csv")))
        .collect();
    run.start("replay-server", "replay-0", &[]);
    run.start("learner", "learner", &[]);
    for (i, report) in reports.iter().enumerate() {
        let id = (i + 1).to_string();
        run.start(
            "actor",
            &format!("actor-{id}"),
            &["--id", &id, "--report", &report.display().to_string()],
        );
    }
    let mut obs = Observer::new(&run.name);
    obs.wait_for("training", WAIT, |_, l| l.updates >= 50);
    let checkpoint_tmp = run
        .dir
        .join(run.name.as_str())
        .join("replay.safetensors.tmp");
    // A fixed sequence of "random" moments (a linear congruential generator, seeded).
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next_delay = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1);
        Duration::from_millis(200 + (state >> 33) % 1300)
    };
    let mut during_checkpoint = 0;
    for k in 0..KILLS {
        let label = format!("replay-{k}");
        if k % 3 == 1 {
            // Wait for a checkpoint write to be under way, then kill the writer mid-way.
            let deadline = Instant::now() + Duration::from_secs(20);
            while !checkpoint_tmp.exists() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_micros(200));
            }
            during_checkpoint += checkpoint_tmp.exists() as usize;
        } else {
            std::thread::sleep(next_delay());
        }
        run.signal(&label, libc::SIGKILL);
        assert_eq!(run.wait(&label, WAIT), None, "{label} was to be killed");
        let before = obs.last_replay.inserted_episodes;
        run.start("replay-server", &format!("replay-{}", k + 1), &["--resume"]);
        obs.wait_for(
            "the restarted server to store new episodes",
            WAIT,
            |r, _| r.inserted_episodes > before,
        );
    }
    assert!(
        during_checkpoint >= 1,
        "no kill landed during a checkpoint write"
    );
    let updates = obs.last_learner.updates;
    obs.wait_for("training after the last kill", WAIT, |_, l| {
        l.updates > updates + 100
    });
    // Actors stop cleanly (waiting for the acknowledgement of what they hold), then the
    // replay server writes its last checkpoint.
    for i in 1..=2 {
        let label = format!("actor-{i}");
        run.signal(&label, libc::SIGTERM);
        assert_eq!(run.wait(&label, WAIT), Some(0), "{}", run.log(&label));
    }
    let last = format!("replay-{KILLS}");
    run.signal(&last, libc::SIGTERM);
    assert_eq!(run.wait(&last, WAIT), Some(0), "{}", run.log(&last));
    let log = run.log(&last);
    assert!(
        log.contains("replayed the replay log after the checkpoint"),
        "{log}"
    );
    drop(obs);

    let reported = reported(&reports);
    let checkpoint =
        nets::Tensors::load(&run.dir.join(run.name.as_str()).join("replay.safetensors")).unwrap();
    let stored = stored(&checkpoint);
    let total: usize = reported.values().map(Vec::len).sum();
    assert!(total > 20, "too few durable episodes: {total}");
    assert_eq!(
        reported.keys().collect::<Vec<_>>(),
        stored.keys().collect::<Vec<_>>(),
        "actor incarnations"
    );
    for (incarnation, episodes) in &reported {
        // Acknowledged in sequence order, each once.
        let seqs: Vec<u64> = episodes.iter().map(|e| e.0).collect();
        let expected: Vec<u64> = (0..seqs.len() as u64).collect();
        assert_eq!(
            seqs, expected,
            "incarnation {incarnation}: acknowledged sequences"
        );
        // Stored in the same order with the same content; after them at most the actor's
        // window of episodes it left without an acknowledgement (a slow learner holds
        // inserts back).
        let want: Vec<(u64, u64)> = episodes.iter().map(|&(_, len, crc)| (len, crc)).collect();
        let have = &stored[incarnation];
        assert!(
            have.len() >= want.len() && have.len() - want.len() <= 16,
            "incarnation {incarnation}: {} stored, {} acknowledged",
            have.len(),
            want.len()
        );
        let first_difference = want.iter().zip(have).position(|(w, h)| w != h);
        assert_eq!(
            first_difference, None,
            "incarnation {incarnation}: stored episodes (transitions, CRC of the states) differ"
        );
    }
    run.stop_all_cleanly();
}

#[test]
fn a_damaged_log_record_costs_that_episode_only() {
    // No checkpoint during the run: the log holds every episode.
    let config =
        test_config(1_000_000).replace("[replay]\n", "[replay]\ncheckpoint_every_s = 3600.0\n");
    let mut run = TestRun::new("walgap", &config);
    run.start("replay-server", "replay-0", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("episodes in the log", WAIT, |r, _| r.inserted_episodes >= 6);
    for role in ["actor-1", "learner"] {
        run.signal(role, libc::SIGKILL);
        assert_eq!(run.wait(role, WAIT), None);
    }
    run.signal("replay-0", libc::SIGKILL);
    assert_eq!(run.wait("replay-0", WAIT), None);
    drop(obs);
    let wal = run.dir.join(run.name.as_str()).join("replay-wal");
    let segment = std::fs::read_dir(&wal)
        .unwrap()
        .map(|e| e.unwrap().path())
        .max()
        .unwrap();
    let mut bytes = std::fs::read(&segment).unwrap();
    let record_len =
        |at: usize| 12 + u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
    let mut starts = vec![0];
    while *starts.last().unwrap() < bytes.len() {
        let at = *starts.last().unwrap();
        starts.push(at + record_len(at));
    }
    let logged = starts.len() - 1;
    assert!(logged >= 6, "{logged} records");
    bytes[starts[1] + 12 + 40] ^= 0x55; // the second episode's data
    std::fs::write(&segment, &bytes).unwrap();
    // Resumed, the server takes every other episode of the log, and acknowledges the
    // actor's newest: the gap is accepted, not waited for.
    run.start("replay-server", "replay-1", &["--resume"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the log replayed", WAIT, |r, _| {
        r.inserted_episodes as usize >= logged - 1
    });
    assert_eq!(obs.last_replay.inserted_episodes as usize, logged - 1);
    drop(obs);
    run.signal("replay-1", libc::SIGTERM);
    assert_eq!(run.wait("replay-1", WAIT), Some(0));
    let log = run.log("replay-1");
    assert!(
        log.contains("missing from the damaged replay log") && log.contains("lost=1"),
        "{log}"
    );
    run.stop_all_cleanly();
}

#[test]
fn an_invalid_episode_in_the_log_is_dropped_and_named_never_stored() {
    use replay::wal::{EpisodeOrigin, Wal};
    use wire::layout::EpisodeLayout;
    let text = test_config(1_000_000);
    let config = config::ExperimentConfig::from_toml(&text).unwrap();
    let spec = envs::describe(&config.env).unwrap().spec;
    let too_long = spec.max_episode_steps as u32 + 1;
    // Whole records (their checksums hold) that no actor's message could have carried.
    for (case, len, poisoned) in [
        ("nan", 3, true),
        ("empty", 0, false),
        ("long", too_long, false),
    ] {
        let mut run = TestRun::new(&format!("walbad-{case}"), &text);
        let (mut wal, _, _) = Wal::open(
            &run.dir.join(run.name.as_str()).join("replay-wal"),
            0,
            false,
        )
        .unwrap();
        let layout = EpisodeLayout {
            len,
            ..spec.episode_layout(0)
        };
        let mut payload = vec![0.5; layout.payload_len()];
        if poisoned {
            payload[1] = f32::NAN;
        }
        let origin = EpisodeOrigin {
            sender_id: 1,
            incarnation: 7,
            sequence: 41,
            model_version: 0,
            flags: 0,
        };
        wal.append(origin, layout, &payload).unwrap();
        wal.commit().unwrap();
        drop(wal);
        run.start("replay-server", "replay", &["--resume"]);
        let deadline = Instant::now() + WAIT;
        while !run.log("replay").contains("replay server ready") {
            assert!(Instant::now() < deadline, "{case}: {}", run.log("replay"));
            std::thread::sleep(Duration::from_millis(50));
        }
        run.signal("replay", libc::SIGTERM);
        assert_eq!(run.wait("replay", WAIT), Some(0), "{case}");
        let log = run.log("replay");
        assert!(
            log.contains("skipped an invalid episode of the replay log")
                && log.contains("sequence=41")
                && log.contains("invalid=1"),
            "{case}: {log}"
        );
        // Dropped, never stored: the checkpoint written at the stop holds no episode.
        let checkpoint =
            nets::Tensors::load(&run.dir.join(run.name.as_str()).join("replay.safetensors"))
                .unwrap();
        assert!(
            checkpoint.u64_rows("episodes", 4).unwrap().is_empty(),
            "{case}"
        );
    }
}
