use super::*;
use wire::message::{encode_control, EvalReport, LearnerStatus};

const RUN: u64 = 77;

fn expected() -> Expected {
    Expected {
        run_id: RUN,
        episode: EpisodeLayout {
            len: 0,
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
        },
        max_episode_len: 10,
    }
}

/// An episode as it would cross the link, decoded on the other side.
fn episode_over_the_link(
    len: u32,
    tamper: impl Fn(&mut MessageHeader, &mut Vec<f32>),
) -> (MessageHeader, Vec<f32>) {
    let layout = EpisodeLayout {
        len,
        ..expected().episode
    };
    let mut header = MessageHeader::new(MessageKind::Episode, RUN, 1, 2);
    header.dims = layout.to_dims();
    let mut payload = vec![0.5f32; layout.payload_len()];
    tamper(&mut header, &mut payload);
    let bytes = f32::encode(&header, &payload);
    let mut out = Vec::new();
    let h = f32::decode(&bytes, &mut out).unwrap();
    (h, out)
}

fn control(message: &ControlMessage, run_id: u64) -> (MessageHeader, Vec<u8>) {
    let payload = encode_control(message);
    let header = MessageHeader::new(MessageKind::Control, run_id, 0, 0);
    let mut out = Vec::new();
    let h = u8::decode(&u8::encode(&header, &payload), &mut out).unwrap();
    (h, out)
}

fn reason(r: Result<Option<ControlMessage>, ValidationError>) -> &'static str {
    r.map(|_| "ok").unwrap_or_else(|e| e.reason())
}

#[test]
fn episodes_from_the_link_get_the_replay_servers_checks() {
    let e = expected();
    let check = |(h, p): (MessageHeader, Vec<f32>)| {
        reason(e.check(Channel::Episodes, &h, Payload::F32(&p)))
    };
    assert_eq!(check(episode_over_the_link(3, |_, _| {})), "ok");
    assert_eq!(
        check(episode_over_the_link(3, |_, p| p[4] = f32::NAN)),
        "non_finite"
    );
    assert_eq!(
        check(episode_over_the_link(3, |h, _| h.run_id = RUN + 1)),
        "run_id"
    );
    assert_eq!(
        check(episode_over_the_link(3, |h, _| h.version += 1)),
        "version"
    );
    assert_eq!(
        check(episode_over_the_link(3, |_, p| {
            p.pop();
        })),
        "layout"
    );
    assert_eq!(
        check(episode_over_the_link(11, |_, _| {})),
        "layout",
        "too long"
    );
    assert_eq!(
        check(episode_over_the_link(3, |h, _| h.dims[1] = 3)),
        "layout",
        "obs_dim"
    );
    // An episode's bytes cut anywhere: framing or layout catches it.
    let (h, p) = episode_over_the_link(3, |_, _| {});
    let bytes = f32::encode(&h, &p);
    for cut in [
        0,
        10,
        wire::link::HEADER_BYTES,
        bytes.len() - 4,
        bytes.len() - 1,
    ] {
        let mut out = Vec::new();
        let verdict = match f32::decode(&bytes[..cut], &mut out) {
            Err(err) => ValidationError::from(err).reason(),
            Ok(h) => reason(e.check(Channel::Episodes, &h, Payload::F32(&out))),
        };
        assert_ne!(verdict, "ok", "cut at {cut}");
    }
}

#[test]
fn control_messages_must_belong_to_their_channel_and_run() {
    let e = expected();
    let learner = ControlMessage::Learner(LearnerStatus::default());
    let eval = ControlMessage::Eval(EvalReport::default());
    let check = |channel, (h, p): (MessageHeader, Vec<u8>)| {
        reason(e.check(channel, &h, Payload::Bytes(&p)))
    };
    assert_eq!(check(Channel::LearnerStatus, control(&learner, RUN)), "ok");
    assert_eq!(check(Channel::Eval, control(&eval, RUN)), "ok");
    assert_eq!(
        check(Channel::ReplayStatus, control(&learner, RUN)),
        "decode"
    );
    assert_eq!(
        check(Channel::LearnerStatus, control(&learner, RUN + 1)),
        "run_id"
    );
    let (h, mut p) = control(&eval, RUN);
    p.push(0);
    assert_eq!(check(Channel::Eval, (h, p)), "decode", "trailing byte");
    // f32 payloads on a control channel and vice versa are refused, never misread.
    let (h, p) = episode_over_the_link(3, |_, _| {});
    assert_eq!(reason(e.check(Channel::Eval, &h, Payload::F32(&p))), "kind");
}

#[test]
fn weights_and_goals_from_the_link_are_checked() {
    let e = expected();
    let mut h = MessageHeader::new(MessageKind::Weights, RUN, 0, 0);
    let check = |ch, h: &MessageHeader, p: &[f32]| reason(e.check(ch, h, Payload::F32(p)));
    assert_eq!(check(Channel::Weights, &h, &[0.1, 0.2]), "ok");
    assert_eq!(
        check(Channel::Weights, &h, &[0.1, f32::INFINITY]),
        "non_finite"
    );
    h.kind = MessageKind::Goals as u32;
    assert_eq!(check(Channel::Weights, &h, &[0.1]), "kind");
    h.dims = wire::layout::GoalPoolLayout {
        count: 2,
        goal_dim: 2,
    }
    .to_dims();
    assert_eq!(check(Channel::Goals, &h, &[0.0; 4]), "ok");
    assert_eq!(check(Channel::Goals, &h, &[0.0; 3]), "layout");
}
