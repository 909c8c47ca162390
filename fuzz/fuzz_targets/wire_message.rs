//! A message as it arrives from a network link (the zenoh bridge): framing, header, and the
//! validation of every payload kind must reject garbage without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use wire::layout::{EpisodeLayout, GoalPoolLayout};
use wire::message::{check_control, check_weights};
use wire::link;

const RUN: u64 = 0x5eed;

fuzz_target!(|data: &[u8]| {
    let Ok((original, payload)) = link::decode(data) else {
        return;
    };
    // Encoding what was decoded gives the same bytes back.
    assert_eq!(link::encode(&original, payload), data);
    let mut header = original;
    // Let the fuzzer reach past the run-id check: the first byte picks our run id.
    if data.first().is_some_and(|b| b & 1 == 1) {
        header.run_id = RUN;
    }
    let _ = check_control(&header, payload, RUN);
    let Ok(n) = wire::f32_len(payload) else {
        return;
    };
    let mut values = vec![0.0f32; n];
    wire::read_f32(payload, &mut values);
    let expected = EpisodeLayout {
        len: 0,
        obs_dim: 4,
        goal_dim: 2,
        act_dim: 2,
    };
    if let Ok(layout) = EpisodeLayout::check_message(&header, &values, RUN, expected, 100) {
        let view = layout.split(&values).expect("a checked episode splits");
        assert!(view.observations.iter().all(|v| v.is_finite()));
    }
    let _ = check_weights(&header, &values, RUN);
    let _ = GoalPoolLayout::check_message(&header, &values, RUN, 2);
});
