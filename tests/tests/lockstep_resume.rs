//! Issue 6's resume guarantee, whole-run: in the single-actor synchronous mode
//! (`lockstep`), a run SIGKILLed at random moments and continued with `--resume` ends with
//! the same networks, optimiser moments, replay contents and counters, bit for bit, as the
//! same run left alone. SAC and RIS on the point U-maze, and ODAC on Box 2D (whose steps
//! draw action noise from the environment's own generator), with a replay capacity small
//! enough that the buffer wraps and evicts (the restored buffer must sample as the original
//! one would).

use nets::Tensors;
use std::path::Path;
use std::time::{Duration, Instant};
use tests::TestRun;

const WAIT: Duration = Duration::from_secs(120);

fn config(algorithm: &str) -> String {
    let env = if algorithm == "odac" {
        "[env]\nkind = \"box_2d\""
    } else {
        ""
    };
    format!(
        r#"
{env}
[run]
env_steps = 60000
seed = 7
[algorithm]
name = "{algorithm}"
hidden = [64, 64]
[learner]
batch_size = 64
publish_every = 5
[replay]
capacity = 5000
samples_per_insert = 8.0
min_size_to_sample = 300
error_buffer = 800.0
[actor]
random_steps = 300
"#
    )
}

fn checkpoint(run: &TestRun) -> std::path::PathBuf {
    run.dir.join(run.name.as_str()).join("lockstep.safetensors")
}

/// The checkpoint file's inode: every checkpoint is a new file renamed into place, so it
/// changes with each one (unlike a timestamp, whatever the file system's resolution).
fn generation(path: &Path) -> Option<u64> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).map(|m| m.ino()).ok()
}

/// Asserts two checkpoints hold the same tensors (f32 compared as bits, u64 as values) and
/// metadata.
fn assert_same_bits(a: &Tensors, b: &Tensors) {
    let (names_a, names_b): (Vec<_>, Vec<_>) = (a.names().collect(), b.names().collect());
    assert_eq!(names_a, names_b, "different tensors");
    for ((name, shape_a, da), (_, shape_b, db)) in a.iter().zip(b.iter()) {
        assert_eq!(shape_a, shape_b, "{name}: shape");
        let differing = da
            .iter()
            .zip(db)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        assert_eq!(
            differing,
            0,
            "{name}: {differing} of {} values differ",
            da.len()
        );
    }
    let (ints_a, ints_b): (Vec<_>, Vec<_>) = (a.iter_u64().collect(), b.iter_u64().collect());
    assert_eq!(ints_a, ints_b, "different u64 tensors");
    assert_eq!(a.metadata, b.metadata, "different metadata");
}

/// Kills the run's `label` process at an arbitrary moment after it has written `after`
/// more checkpoints; asserts it was still running (the kill interrupted it).
fn kill_mid_run(run: &mut TestRun, label: &str, after: u32, jitter: Duration) {
    let path = checkpoint(run);
    let (mut seen, mut last) = (0, generation(&path));
    let deadline = Instant::now() + WAIT;
    while seen < after {
        assert!(
            Instant::now() < deadline,
            "no checkpoints\n{}",
            run.log(label)
        );
        std::thread::sleep(Duration::from_millis(2));
        let now = generation(&path);
        if now.is_some() && now != last {
            (seen, last) = (seen + 1, now);
        }
    }
    std::thread::sleep(jitter);
    run.signal(label, libc::SIGKILL);
    assert_eq!(
        run.wait(label, Duration::from_secs(10)),
        None,
        "{label} ended before the kill: make the run longer\n{}",
        run.log(label)
    );
}

fn resumed_at(log: &str) -> u64 {
    tests::log_count(log, "resumed from the checkpoint", "episodes")
        .unwrap_or_else(|| panic!("no resume line in\n{log}"))
}

fn interrupted_run_matches_uninterrupted(algorithm: &str) {
    let text = config(algorithm);
    let mut straight = TestRun::new(&format!("lock-{algorithm}-a"), &text);
    straight.start("lockstep", "run", &["--checkpoint-every", "5"]);
    let started = Instant::now();
    assert_eq!(
        straight.wait("run", WAIT),
        Some(0),
        "{}",
        straight.log("run")
    );
    let took = started.elapsed();
    let expected = Tensors::load(&checkpoint(&straight)).unwrap();

    // Kill moments vary from run to run: each after 10-29 more checkpoints (the buffer
    // wraps after about 60 episodes) plus 0-19 ms.
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    let kills = [
        (10 + stamp % 20, stamp / 20 % 20),
        (10 + stamp / 400 % 20, stamp / 8000 % 20),
    ];
    println!("{algorithm}: uninterrupted run {took:?}; kills (checkpoints, ms): {kills:?}");
    let mut broken = TestRun::new(&format!("lock-{algorithm}-b"), &text);
    broken.start("lockstep", "run-1", &["--checkpoint-every", "5"]);
    for (i, (after, ms)) in kills.into_iter().enumerate() {
        let label = format!("run-{}", i + 1);
        kill_mid_run(
            &mut broken,
            &label,
            after,
            Duration::from_millis(u64::from(ms)),
        );
        let next = format!("run-{}", i + 2);
        broken.start("lockstep", &next, &["--checkpoint-every", "5", "--resume"]);
    }
    assert_eq!(
        broken.wait("run-3", WAIT),
        Some(0),
        "{}",
        broken.log("run-3")
    );

    let (first, second) = (
        resumed_at(&broken.log("run-2")),
        resumed_at(&broken.log("run-3")),
    );
    let total: u64 = expected.metadata["episodes"].parse().unwrap();
    println!("{algorithm}: resumed at episodes {first} and {second} of {total}");
    assert!(0 < first && first < second && second < total);
    assert_same_bits(&Tensors::load(&checkpoint(&broken)).unwrap(), &expected);
}

#[test]
fn a_killed_and_resumed_sac_run_ends_bit_for_bit_like_an_uninterrupted_one() {
    interrupted_run_matches_uninterrupted("sac");
}

#[test]
fn a_killed_and_resumed_ris_run_ends_bit_for_bit_like_an_uninterrupted_one() {
    interrupted_run_matches_uninterrupted("ris");
}

#[test]
fn a_killed_and_resumed_odac_run_on_noisy_box_2d_ends_bit_for_bit_like_an_uninterrupted_one() {
    interrupted_run_matches_uninterrupted("odac");
}

#[test]
fn resume_refuses_another_config_and_a_fresh_start_refuses_to_overwrite() {
    let text = config("sac").replace("env_steps = 60000", "env_steps = 2000");
    let mut run = TestRun::new("lock-config", &text);
    run.start("lockstep", "run", &[]);
    assert_eq!(run.wait("run", WAIT), Some(0), "{}", run.log("run"));

    run.start("lockstep", "again", &[]);
    assert_eq!(run.wait("again", WAIT), Some(1));
    assert!(
        run.log("again").contains("pass --resume"),
        "{}",
        run.log("again")
    );

    std::fs::write(&run.config, text.replace("seed = 7", "seed = 8")).unwrap();
    run.start("lockstep", "other", &["--resume"]);
    assert_eq!(run.wait("other", WAIT), Some(1));
    assert!(
        run.log("other")
            .contains("written with another config (run.seed: 7 -> 8;"),
        "{}",
        run.log("other")
    );
}
