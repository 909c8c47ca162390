//! A hostile publisher on the batches channel: malformed training batches (wrong magic,
//! protocol version, kind or run id, wrong shapes, wrong length, NaN, infinity) reach the
//! learner beside the replay server's. Every one is rejected and counted (learner.csv and
//! the learner's stop line), none counts toward the replay server's send credit (which
//! would let it send more than the learner's queue holds, and block), and training goes on
//! with finite losses.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};
use transport::{Channel, Transport};
use wire::layout::BatchLayout;
use wire::message::{MessageHeader, MessageKind};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn malformed_batches_are_rejected_counted_and_do_not_disturb_training() {
    let mut run = TestRun::new("hostile-b", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    run.start("actor", "actor-1", &["--id", "1"]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("training", WAIT, |_, l| l.updates >= 50);

    // The test config's batch: 64 transitions of 2-d states and goals, 2-d actions (SAC: no
    // subgoal candidates).
    let layout = BatchLayout {
        batch: 64,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: 0,
        max_horizon: 0,
        achieved: false,
    };
    let transport = Transport::open(&run.name, "hostile").unwrap();
    let publisher = transport
        .f32_publisher(Channel::Batches, layout.payload_len() * 2, 2)
        .unwrap();
    type Tamper = fn(&mut MessageHeader, &mut Vec<f32>);
    let cases: [Tamper; 9] = [
        |h, _| h.magic ^= 1,
        |h, _| h.version += 1,
        |h, _| h.kind = MessageKind::Episode as u32,
        |h, _| h.run_id ^= 0xbeef,
        |h, _| h.dims[1] = 3,  // obs_dim
        |h, _| h.dims[0] = 65, // batch size
        |_, p| p.truncate(100),
        |_, p| p[5] = f32::NAN,
        |_, p| p[0] = f32::NEG_INFINITY,
    ];
    let mut sent = 0u64;
    for _ in 0..40 {
        for tamper in &cases {
            let mut header = MessageHeader::new(MessageKind::Batch, run.name.id(), 0, 0);
            header.dims = layout.to_dims();
            let mut payload = vec![0.25f32; layout.payload_len()];
            tamper(&mut header, &mut payload);
            // Sent like the roles send lossless data: again until a subscriber took it (a send
            // can reach nobody while iceoryx2's used-chunk list is full, iceoryx2 #1511).
            for _ in 0..5000 {
                let sample = publisher.loan_slice_uninit(payload.len()).unwrap();
                let mut sample = sample.write_from_slice(&payload);
                *sample.user_header_mut() = header;
                if sample.send().unwrap() > 0 {
                    sent += 1;
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    assert_eq!(
        sent,
        40 * cases.len() as u64,
        "every hostile batch reached the learner"
    );

    let (updates, sampled) = (obs.last_learner.updates, obs.last_replay.sampled_batches);
    obs.wait_for("training after the flood", WAIT, |r, l| {
        l.updates >= updates + 100 && r.sampled_batches >= sampled + 100
    });
    assert!(
        obs.last_learner
            .scalar("critic_loss")
            .unwrap_or(f32::NAN)
            .is_finite()
            && obs
                .last_learner
                .scalar("actor_loss")
                .unwrap_or(f32::NAN)
                .is_finite()
    );
    // learner.csv reports the rejections (a row every 0.5 s).
    std::thread::sleep(Duration::from_secs(2));
    let csv = std::fs::read_to_string(run.dir.join(run.name.as_str()).join("learner.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = header.iter().position(|&c| c == "rejected").unwrap();
    let rejected: u64 = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(column)
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(rejected, sent, "rejected batches in learner.csv");
    drop((obs, publisher, transport));
    run.stop_all_cleanly();
    // The credit: the learner counted as consumed only batches the replay server sampled.
    let field = |label: &str, line: &str, key: &str| -> u64 {
        let log = run.log(label);
        tests::log_count(&log, line, key)
            .unwrap_or_else(|| panic!("no {key} in the {label} log:\n{log}"))
    };
    let consumed = field("learner", "learner stopping", "consumed");
    let sampled = field("replay", "replay server stopping", "batches");
    assert!(
        consumed <= sampled,
        "consumed {consumed} > sampled {sampled}"
    );
    assert_eq!(field("learner", "learner stopping", "rejected"), sent);
    assert!(run.leftover_files().is_empty());
}
