//! Fault injection: actors SIGKILLed every few seconds while training (and started again
//! under the same id, each time a new incarnation). Every episode an actor reported as held
//! durably by the replay server is stored whole; beyond those only the killed actors'
//! unacknowledged windows may be stored; and training never stalls.

use std::collections::HashSet;
use std::time::{Duration, Instant};
use tests::{test_config, Observer, TestRun};

const ACTORS: usize = 3;

#[test]
fn killed_actors_lose_nothing_they_reported_and_training_goes_on() {
    let mut run = TestRun::new("kills", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    let dir = run.dir.clone();
    let report = |id: usize| dir.join(format!("report-{id}.csv"));
    let reports: Vec<String> = (1..=ACTORS)
        .map(|id| report(id).display().to_string())
        .collect();
    let start_actor = |run: &mut TestRun, id: usize, n: usize| {
        let label = format!("actor-{id}-{n}");
        let args = ["--id", &id.to_string(), "--report", &reports[id - 1]].map(String::from);
        run.start(
            "actor",
            &label,
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
        );
        label
    };
    let mut labels: Vec<String> = (1..=ACTORS)
        .map(|id| start_actor(&mut run, id, 0))
        .collect();
    let mut obs = Observer::new(&run.name);
    obs.wait_for("training", Duration::from_secs(90), |_, l| l.updates >= 50);

    // For 30 s: every 2 s SIGKILL one actor (round robin) and start it again; the learner
    // must keep updating in every 5 s window.
    let started = Instant::now();
    let (mut kills, mut last_updates, mut window) =
        (0usize, obs.last_learner.updates, Instant::now());
    while started.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_secs(2));
        let id = kills % ACTORS + 1;
        run.signal(&labels[id - 1], libc::SIGKILL);
        run.wait(&labels[id - 1], Duration::from_secs(10));
        kills += 1;
        labels[id - 1] = start_actor(&mut run, id, kills);
        obs.wait_for("a status", Duration::from_secs(5), |_, _| true);
        if window.elapsed() >= Duration::from_secs(5) {
            let now = obs.last_learner.updates;
            assert!(now > last_updates, "training stalled at {now} updates");
            (last_updates, window) = (now, Instant::now());
        }
    }
    // Stop the actors cleanly, give the replay server a moment to store what it holds.
    for label in &labels {
        run.signal(label, libc::SIGTERM);
        assert_eq!(
            run.wait(label, Duration::from_secs(20)),
            Some(0),
            "{}",
            run.log(label)
        );
    }
    std::thread::sleep(Duration::from_secs(3));
    obs.wait_for("the final status", Duration::from_secs(5), |_, _| true);

    let (mut reported_transitions, mut reported_episodes) = (0u64, 0u64);
    let mut incarnations = HashSet::new();
    for path in (1..=ACTORS).map(report) {
        for line in std::fs::read_to_string(path).unwrap().lines().skip(1) {
            let f: Vec<u64> = line.split(',').map(|v| v.parse().unwrap()).collect();
            incarnations.insert(f[0]);
            reported_transitions += f[2];
            reported_episodes += 1;
        }
    }
    let r = &obs.last_replay;
    eprintln!(
        "{kills} kills, {} incarnations: reported {reported_episodes} episodes / \
         {reported_transitions} transitions, stored {} / {}",
        incarnations.len(),
        r.inserted_episodes,
        r.inserted_transitions
    );
    assert!(kills >= 10 && incarnations.len() >= kills);
    // Nothing acknowledged is lost; a killed actor may leave at most its window stored but
    // unreported (it died before the acknowledgement reached it).
    let window = 16 * kills as u64;
    assert!(r.inserted_episodes >= reported_episodes, "{r:?}");
    assert!(r.inserted_transitions >= reported_transitions, "{r:?}");
    assert!(r.inserted_episodes - reported_episodes <= window, "{r:?}");
    assert_eq!(
        r.stored_transitions, r.inserted_transitions,
        "capacity not reached"
    );
    assert_eq!(r.rejected_messages, 0);
    drop(obs);
    run.stop_all_cleanly();
}
