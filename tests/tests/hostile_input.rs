//! A hostile publisher on the episodes channel: thousands of malformed episodes (wrong magic,
//! protocol version, kind or run id; wrong shapes; lengths out of range or not matching the
//! payload; NaN and infinity; oversized) are each rejected and counted by the replay server,
//! none is stored, and training goes on with the real actor's episodes.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};
use transport::{Channel, Transport};
use wire::layout::EpisodeLayout;
use wire::message::{MessageHeader, MessageKind};

const WAIT: Duration = Duration::from_secs(90);
/// Values of the oversized episode's payload (10 000 transitions); the publisher's segment is
/// made that large up front.
const OVERSIZED: usize = 10_001 * 2 * 2 + 10_000 * 2 + 2;

#[test]
fn malformed_episodes_are_rejected_counted_and_never_stored() {
    let mut run = TestRun::new("hostile", &test_config(1_000_000));
    run.start("replay-server", "replay", &[]);
    run.start("learner", "learner", &[]);
    let mut obs = Observer::new(&run.name);
    obs.wait_for("the replay server's first status", WAIT, |_, _| true);

    // The point maze: obs 2, goal 2, action 2, horizon 200 (the U-maze's).
    let good = EpisodeLayout {
        len: 10,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };
    let transport = Transport::open(&run.name, "hostile").unwrap();
    let publisher = transport
        .f32_publisher(Channel::Episodes, OVERSIZED, 2)
        .unwrap();
    type Tamper = fn(&mut MessageHeader, &mut Vec<f32>);
    let cases: [(&str, Tamper); 10] = [
        ("magic", |h, _| h.magic ^= 1),
        ("version", |h, _| h.version += 1),
        ("kind", |h, _| h.kind = MessageKind::Batch as u32),
        ("run id", |h, _| h.run_id ^= 0xdead),
        ("obs_dim", |h, _| h.dims[1] = 3),
        ("zero length", |h, _| h.dims[0] = 0),
        ("too long", |h, p| {
            h.dims[0] = 10_000;
            p.resize(
                EpisodeLayout {
                    len: 10_000,
                    ..good_layout()
                }
                .payload_len(),
                0.0,
            );
        }),
        ("truncated", |_, p| {
            p.truncate(p.len() - 3);
        }),
        ("NaN", |_, p| p[5] = f32::NAN),
        ("infinity", |_, p| {
            let n = p.len();
            p[n - 1] = f32::INFINITY;
        }),
    ];
    // Returns whether the message reached the replay server.
    let send = |tamper: Tamper| {
        let mut header = MessageHeader::new(MessageKind::Episode, run.name.id(), 666, 1);
        header.dims = good.to_dims();
        let mut payload = vec![0.5f32; good.payload_len()];
        tamper(&mut header, &mut payload);
        let sample = publisher.loan_slice_uninit(payload.len()).unwrap();
        let mut sample = sample.write_from_slice(&payload);
        *sample.user_header_mut() = header;
        // Paced like a fast actor: unpaced, most sends of a burst reach nobody (send() = 0,
        // iceoryx2's used-chunk list full, #1511; actors resend those). Measured unpaced, 6
        // bursts of 2000: 0-1996 reported delivered, and every one of them (5163 in all)
        // was received and rejected; none that send() counted was lost.
        std::thread::sleep(Duration::from_micros(300));
        sample.send().unwrap() > 0
    };
    // Sends reach nobody until iceoryx2 has connected the new publisher (and, measured here,
    // now and then after): count what reached the replay server.
    let rounds = 200;
    let mut delivered = 0u64;
    for _ in 0..rounds {
        for (_, tamper) in &cases {
            delivered += send(*tamper) as u64;
        }
    }
    let total = (rounds * cases.len()) as u64;
    assert!(
        delivered * 10 >= total * 9,
        "only {delivered} of {total} delivered"
    );
    let sent = delivered;
    obs.wait_for("every malformed episode to be rejected", WAIT, |r, _| {
        r.rejected_messages >= sent
    });
    assert_eq!(obs.last_replay.rejected_messages, sent);
    assert_eq!(
        obs.last_replay.inserted_episodes, 0,
        "nothing hostile is stored"
    );

    // The run goes on: a real actor's episodes are stored and trained on.
    run.start("actor", "actor-1", &["--id", "1"]);
    obs.wait_for("real episodes and updates", WAIT, |r, l| {
        r.inserted_episodes >= 3 && l.updates >= 20
    });
    assert_eq!(obs.last_replay.rejected_messages, sent);
    assert!(
        obs.last_replay
            .episodes_by_actor
            .iter()
            .all(|(id, _)| *id == 1),
        "{:?}",
        obs.last_replay.episodes_by_actor
    );
    assert!(
        run.log("replay").contains("rejected message"),
        "rejections are logged"
    );
    drop((publisher, transport, obs));
    run.stop_all_cleanly();
}

fn good_layout() -> EpisodeLayout {
    EpisodeLayout {
        len: 10,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    }
}
