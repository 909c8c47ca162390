//! A hostile publisher on the policy-weights channel: malformed weight messages (wrong magic,
//! protocol version, kind or run id, wrong length, NaN, infinity), all stamped with a weight
//! version the learner never reaches, are rejected by the actor, which keeps the learner's
//! weights and keeps collecting; its count of rejected weights is in its log at the stop.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};
use transport::{Channel, Transport};
use wire::message::{MessageHeader, MessageKind};

const WAIT: Duration = Duration::from_secs(90);
const HOSTILE_VERSION: u64 = 1 << 40;

#[test]
fn malformed_weights_are_rejected_and_never_used() {
    let mut run = TestRun::new("hostile-w", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("trained weights in the actor's episodes", WAIT, |r, _| {
        r.newest_policy_version > 0
    });

    let transport = Transport::open(&run.name, "hostile").unwrap();
    // Longer than any policy of the test config, so a length can be wrong both ways.
    let publisher = transport
        .f32_publisher(Channel::Weights, 100_000, 2)
        .unwrap();
    type Tamper = fn(&mut MessageHeader, &mut Vec<f32>);
    let cases: [Tamper; 8] = [
        |h, _| h.magic ^= 1,
        |h, _| h.version += 1,
        |h, _| h.kind = MessageKind::Episode as u32,
        |h, _| h.run_id ^= 0xbeef,
        |_, p| p.truncate(10),
        |_, p| p.resize(100_000, 0.1),
        |_, p| p[7] = f32::NAN,
        |_, p| p[0] = f32::INFINITY,
    ];
    let mut delivered = 0u64;
    for _ in 0..100 {
        for tamper in &cases {
            let mut header = MessageHeader::new(MessageKind::Weights, run.name.id(), 0, 0);
            header.model_version = HOSTILE_VERSION;
            // A plausible length: what a [32, 32] policy for 2-d states and goals has.
            let mut payload = vec![0.01f32; (4 * 32 + 32) + (32 * 32 + 32) + (32 * 4 + 4)];
            tamper(&mut header, &mut payload);
            let sample = publisher.loan_slice_uninit(payload.len()).unwrap();
            let mut sample = sample.write_from_slice(&payload);
            *sample.user_header_mut() = header;
            std::thread::sleep(Duration::from_micros(300));
            delivered += (sample.send().unwrap() > 0) as u64;
        }
    }
    assert!(delivered > 0, "no hostile weights reached the actor");

    // The actor goes on with the learner's weights: more episodes, never the hostile version.
    let before = obs.last_replay.inserted_episodes;
    obs.wait_for("more episodes from the actor", WAIT, |r, _| {
        r.inserted_episodes >= before + 5
    });
    assert!(
        obs.last_replay.newest_policy_version < HOSTILE_VERSION,
        "an episode used hostile weights: {:?}",
        obs.last_replay
    );
    drop((obs, publisher, transport));
    run.stop_all_cleanly();
    // Weights are a latest-value channel (a slow reader sees only the newest), so the actor
    // rejects at most what was delivered, and at least one.
    let log = run.log("actor-1");
    let rejected = tests::log_count(&log, "actor stopping", "rejected_weights")
        .unwrap_or_else(|| panic!("no rejection count in the actor's log:\n{log}"));
    assert!(
        (1..=delivered).contains(&rejected),
        "rejected {rejected} of {delivered} delivered"
    );
    assert!(run.leftover_files().is_empty());
}
