//! A hostile publisher on the Skew-Fit exploration-goals channel: malformed goal pools
//! (wrong magic, protocol version, kind or run id, wrong goal dimension, empty or oversized
//! pools, wrong length, NaN, infinity) reach an actor of a Skew-Fit run whose density model
//! never trains (so no genuine pool exists). The actor rejects every one, keeps collecting
//! with the environment's own goals, never flags an episode as Skew-Fit's, and reports its
//! count of rejected pools when it stops.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};
use transport::{Channel, Transport};
use wire::layout::{GoalPoolLayout, MAX_GOAL_POOL};
use wire::message::{MessageHeader, MessageKind};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn malformed_goal_pools_are_rejected_and_never_used() {
    // Skew-Fit on, but its model's first training round never comes: no genuine goals.
    let config = test_config(1_000_000)
        + "[skew_fit]\nenabled = true\nhidden = [32, 32]\nlatent = 2\nbatch_size = 64\n\
           warmup_steps = 1000000000\nwarmup_every = 1000000000\nevery = 1000000000\n";
    let mut run = TestRun::new("hostile-g", &config);
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("episodes", WAIT, |r, _| r.inserted_episodes >= 3);

    let transport = Transport::open(&run.name, "hostile").unwrap();
    let publisher = transport.f32_publisher(Channel::Goals, 64 * 2, 2).unwrap();
    let pool = GoalPoolLayout {
        count: 8,
        goal_dim: 2,
    };
    type Tamper = fn(&mut MessageHeader, &mut Vec<f32>);
    let cases: [Tamper; 10] = [
        |h, _| h.magic ^= 1,
        |h, _| h.version += 1,
        |h, _| h.kind = MessageKind::Weights as u32,
        |h, _| h.run_id ^= 0xbeef,
        |h, _| h.dims[1] = 3,
        |h, _| h.dims[0] = 0,
        |h, _| h.dims[0] = MAX_GOAL_POOL + 1,
        |_, p| p.truncate(5),
        |_, p| p[3] = f32::NAN,
        |_, p| p[0] = f32::INFINITY,
    ];
    let mut delivered = 0u64;
    for _ in 0..100 {
        for tamper in &cases {
            let mut header = MessageHeader::new(MessageKind::Goals, run.name.id(), 0, 0);
            header.dims = pool.to_dims();
            header.model_version = 1;
            let mut payload = vec![1.0f32; pool.payload_len()];
            tamper(&mut header, &mut payload);
            let sample = publisher.loan_slice_uninit(payload.len()).unwrap();
            let mut sample = sample.write_from_slice(&payload);
            *sample.user_header_mut() = header;
            std::thread::sleep(Duration::from_micros(300));
            delivered += (sample.send().unwrap() > 0) as u64;
        }
    }
    assert!(delivered > 0, "no hostile goal pool reached the actor");

    let before = obs.last_replay.inserted_episodes;
    obs.wait_for("more episodes from the actor", WAIT, |r, _| {
        r.inserted_episodes >= before + 5
    });
    assert!(
        obs.last_replay
            .skew_goal_episodes_by_actor
            .iter()
            .all(|e| e.1 == 0),
        "an episode pursued a hostile goal: {:?}",
        obs.last_replay
    );
    assert_eq!(
        obs.last_replay.density_version, 0,
        "no genuine model existed"
    );
    drop((obs, publisher, transport));
    run.stop_all_cleanly();
    // A latest-value channel: the actor sees at most what was delivered, and at least one.
    let log = run.log("actor-1");
    let rejected = tests::log_count(&log, "actor stopping", "rejected_goals")
        .unwrap_or_else(|| panic!("no rejection count in the actor's log:\n{log}"));
    assert!(
        (1..=delivered).contains(&rejected),
        "rejected {rejected} of {delivered} delivered"
    );
    assert!(run.leftover_files().is_empty());
}
