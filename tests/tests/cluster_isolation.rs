//! Two runs side by side on one machine never see each other: each replay server counts
//! only its own actors, and a message stamped with another run's id is rejected and counted.

use std::time::Duration;
use tests::{test_config, Observer, TestRun};
use transport::{Channel, Transport};
use wire::layout::EpisodeLayout;
use wire::message::{MessageHeader, MessageKind};

const WAIT: Duration = Duration::from_secs(90);

#[test]
fn two_runs_on_one_machine_stay_apart() {
    let mut a = TestRun::new("iso-a", &test_config(1_000_000));
    let mut b = TestRun::new("iso-b", &test_config(1_000_000));
    for run in [&mut a, &mut b] {
        run.start("replay-server", "replay", &[]);
        run.start("learner", "learner", &[]);
        run.start("actor", "actor-1", &["--id", "1"]);
    }
    b.start("actor", "actor-2", &["--id", "2"]);
    let mut obs_a = Observer::new(&a.name);
    let mut obs_b = Observer::new(&b.name);
    obs_b.wait_for("both of run b's actors", WAIT, |r, l| {
        r.actor_incarnations == 2 && l.updates > 10
    });
    obs_a.wait_for("run a to train", WAIT, |r, l| {
        r.inserted_episodes > 5 && l.updates > 10
    });
    assert_eq!(
        obs_a.last_replay.actor_incarnations, 1,
        "run a saw run b's actors"
    );

    // An episode with run b's id, sent on run a's channel, is rejected and counted by a.
    let transport = Transport::open(&a.name, "intruder").unwrap();
    let publisher = transport.f32_publisher(Channel::Episodes, 64, 1).unwrap();
    let layout = EpisodeLayout {
        len: 2,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };
    let mut sample = publisher
        .loan_slice_uninit(layout.payload_len())
        .unwrap()
        .write_from_fn(|_| 0.5);
    let header = sample.user_header_mut();
    *header = MessageHeader::new(MessageKind::Episode, b.name.id(), 99, 1);
    header.dims = layout.to_dims();
    sample.send().unwrap();
    obs_a.wait_for("the foreign episode to be rejected", WAIT, |r, _| {
        r.rejected_messages == 1
    });
    obs_b.wait_for("a fresh status of run b", WAIT, |r, _| {
        r.inserted_episodes > 0
    });
    assert_eq!(obs_b.last_replay.rejected_messages, 0);
    drop(publisher);
    drop(transport);
    drop((obs_a, obs_b));
    a.stop_all_cleanly();
    b.stop_all_cleanly();
    assert!(a.leftover_files().is_empty() && b.leftover_files().is_empty());
}
