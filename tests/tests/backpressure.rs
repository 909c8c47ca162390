//! Backpressure under load: with 8 actors on a 2-core machine, the rate limiter holds the
//! samples-per-insert window exactly (episodes are inserted whole, so the upper edge may be
//! passed by one episode), every actor keeps being served, and the replay server's and the
//! learner's memory stay flat.

use std::time::{Duration, Instant};
use tests::{test_config, Observer, TestRun};

/// Resident memory of a process in KiB.
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap()
}

#[test]
fn many_actors_keep_the_sample_ratio_and_memory_flat() {
    // test_config: samples_per_insert 64, min_size_to_sample 300, error_buffer 12800,
    // batch 64; the U-maze's episodes last at most 200 steps.
    let (spi, min_size, error_buffer, longest) = (64.0, 300.0, 12_800.0, 200.0);
    let config_text = test_config(1_000_000);
    let config = config::ExperimentConfig::from_toml(&config_text).unwrap();
    let layout = envs::spec(&config.env).unwrap().episode_layout(0);
    let transition_bytes = replay::buffer::EpisodeBuffer::bytes_per_transition(&layout);
    let mut run = TestRun::new("load", &config_text);
    let replay = run.start("replay-server", "replay", &[]);
    let learner = run.start("learner", "learner", &[]);
    let actors = 8;
    for id in 1..=actors {
        let id = id.to_string();
        run.start("actor", &format!("actor-{id}"), &["--id", &id]);
    }
    let mut obs = Observer::new(&run.name);
    obs.wait_for("every actor's episodes", Duration::from_secs(90), |r, l| {
        r.episodes_by_actor.len() == actors && l.updates >= 100
    });
    let rss_start = (rss_kib(replay), rss_kib(learner));
    let inserted_start = obs.last_replay.inserted_transitions;
    let started = Instant::now();
    let mut checks = 0;
    while started.elapsed() < Duration::from_secs(12) {
        std::thread::sleep(Duration::from_millis(500));
        obs.wait_for("a status", Duration::from_secs(5), |_, _| true);
        let r = &obs.last_replay;
        let diff = r.inserted_transitions as f64 * spi - r.sampled_batches as f64 * 64.0;
        let centre = spi * min_size;
        assert!(
            diff >= centre - error_buffer && diff <= centre + error_buffer + spi * longest,
            "samples-per-insert window broken: inserts {} x {spi} - samples {} = {diff}",
            r.inserted_transitions,
            r.sampled_batches * 64
        );
        checks += 1;
    }
    assert!(checks >= 10);
    let before: Vec<(u64, u64)> = obs.last_replay.episodes_by_actor.clone();
    obs.wait_for(
        "every actor served again",
        Duration::from_secs(60),
        |r, _| {
            r.episodes_by_actor
                .iter()
                .zip(&before)
                .all(|(now, then)| now.1 > then.1)
        },
    );
    // Flat: beyond a fixed slack, the replay server may grow only by the buffer's pages touched
    // as it fills (52 bytes per stored U-maze transition, ~5 MiB at the ~1e5 transitions a fast
    // machine inserts here). Anything else would be a leak or an unbounded queue. The learner
    // holds no per-transition state at all.
    let inserted = obs.last_replay.inserted_transitions - inserted_start;
    let fill_kib = (inserted as usize * transition_bytes) as f64 / 1024.0;
    let rss_end = (rss_kib(replay), rss_kib(learner));
    for (what, a, b, fill) in [
        ("replay server", rss_start.0, rss_end.0, fill_kib),
        ("learner", rss_start.1, rss_end.1, 0.0),
    ] {
        assert!(
            b as f64 <= a as f64 * 1.10 + 4096.0 + fill,
            "{what} memory grew from {a} KiB to {b} KiB ({inserted} transitions inserted, \
             {fill:.0} KiB of buffer fill allowed)"
        );
    }
    assert_eq!(obs.last_replay.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
}
