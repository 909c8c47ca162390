//! Mutation tests of everything that parses outside input (a stable-toolchain stand-in for
//! fuzzing: cargo-fuzz needs nightly, which this project's machines do not have). Valid
//! inputs are mutated (bit flips, byte replacements, truncations, insertions, splices) and
//! every parser must answer `Ok` or `Err`, never panic; whatever it accepts must pass its
//! own validation. Iterations per target: `ROBUSTNESS_ITERS` (default 20 000, seeded, a few
//! seconds); `bench/robustness.sh` runs them longer.

use config::ExperimentConfig;
use rand::{Rng, SeedableRng};
use wire::layout::{BatchLayout, EpisodeLayout, GoalPoolLayout};
use wire::message::{
    decode_control, encode_control, ControlMessage, EvalReport, LearnerStatus, ReplayStatus,
};

fn iterations() -> usize {
    std::env::var("ROBUSTNESS_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000)
}

/// One random mutation of `input`.
fn mutate(input: &[u8], rng: &mut impl Rng, dictionary: &[&[u8]]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let at = if v.is_empty() {
            0
        } else {
            rng.random_range(0..v.len())
        };
        match rng.random_range(0..6) {
            0 if !v.is_empty() => v[at] ^= 1 << rng.random_range(0..8),
            1 if !v.is_empty() => v[at] = rng.random(),
            2 => v.truncate(at),
            3 => {
                let token = dictionary[rng.random_range(0..dictionary.len())];
                v.splice(at..at, token.iter().copied());
            }
            4 if !v.is_empty() => {
                let end = rng.random_range(at..v.len());
                v.drain(at..end);
            }
            _ => v.insert(at.min(v.len()), rng.random()),
        }
    }
    v
}

fn no_panic<T>(what: &str, input: &[u8], f: impl FnOnce() -> T) -> T {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(_) => panic!(
            "{what} panicked on input {:?}",
            String::from_utf8_lossy(input)
        ),
    }
}

#[test]
fn config_parsing_never_panics_and_accepts_only_valid_configs() {
    let seeds = [
        include_str!("../../deploy/configs/point-u-ris.toml"),
        include_str!("../../deploy/configs/point-u-skewfit.toml"),
    ];
    let dictionary: &[&[u8]] = &[
        b"=",
        b"[",
        b"]",
        b"\n",
        b"\"",
        b"-1",
        b"0",
        b"1e40",
        b"nan",
        b"inf",
        b"true",
        b"[skew_fit]",
        b"[replay.her]",
        b"skewed = 0.5",
        b"alpha = ",
        b"hidden = []",
        b"threads = 300",
        b"\xff\xfe",
        b"{",
        b"}",
        b",",
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut accepted, mut rejected) = (0, 0);
    for i in 0..iterations() {
        let input = mutate(seeds[i % 2].as_bytes(), &mut rng, dictionary);
        let text = String::from_utf8_lossy(&input);
        match no_panic("config parsing", &input, || {
            ExperimentConfig::from_toml(&text)
        }) {
            Ok(config) => {
                config.validate().expect("an accepted config is valid");
                accepted += 1;
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                rejected += 1;
            }
        }
    }
    assert!(
        accepted > 0 && rejected > 0,
        "{accepted} accepted, {rejected} rejected"
    );
}

#[test]
fn control_message_decoding_never_panics() {
    let messages = [
        ControlMessage::Replay(ReplayStatus {
            episodes_by_actor: vec![(1, 20), (2, 5)],
            skew_goal_episodes_by_actor: vec![(1, 3)],
            ..ReplayStatus::default()
        }),
        ControlMessage::Learner(LearnerStatus::default()),
        ControlMessage::Eval(EvalReport {
            goal_set_success: vec![0.5; 8],
            ..EvalReport::default()
        }),
        ControlMessage::Consumed {
            incarnation: 7,
            batches: 1 << 40,
        },
        ControlMessage::Delivered {
            episodes: vec![(1, u64::MAX, 3), (2, 5, 0)],
        },
        ControlMessage::Durable {
            server: 9,
            episodes: vec![(1, 2, 3)],
        },
    ];
    let encoded: Vec<Vec<u8>> = messages.iter().map(encode_control).collect();
    for (m, e) in messages.iter().zip(&encoded) {
        assert_eq!(&decode_control(e).unwrap(), m);
    }
    let dictionary: &[&[u8]] = &[&[0xff; 9], &[0; 8], &[0xfc, 0xff, 0xff, 0xff, 0xff], &[3]];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    for i in 0..iterations() {
        let input = mutate(&encoded[i % encoded.len()], &mut rng, dictionary);
        no_panic("control decoding", &input, || decode_control(&input).ok());
    }
}

#[test]
fn payload_layouts_never_panic_on_any_shape_or_length() {
    let expected = EpisodeLayout {
        len: 0,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };
    let batch = BatchLayout {
        batch: 4,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: 4,
        max_horizon: 0,
        achieved: false,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let pick = |rng: &mut rand_chacha::ChaCha8Rng| match rng.random_range(0..4) {
        0 => 0,
        1 => u32::MAX,
        2 => rng.random_range(0..8),
        _ => rng.random(),
    };
    for _ in 0..iterations() {
        let dims: [u32; 8] = std::array::from_fn(|_| pick(&mut rng));
        let len = rng.random_range(0..2000);
        let mut payload: Vec<f32> = (0..len).map(|_| rng.random_range(-1.0..1.0)).collect();
        if rng.random_bool(0.2) && !payload.is_empty() {
            let i = rng.random_range(0..payload.len());
            payload[i] = f32::NAN;
        }
        let input = format!("{dims:?} / {len}");
        no_panic("episode layout", input.as_bytes(), || {
            if let Ok(l) = EpisodeLayout::from_dims(&dims, expected, 200) {
                let _ = l.validate(&payload);
            }
        });
        no_panic("batch layout", input.as_bytes(), || {
            if let Ok(l) = BatchLayout::from_dims(&dims, batch) {
                let _ = l.validate(&payload);
            }
        });
        no_panic("goal pool layout", input.as_bytes(), || {
            if let Ok(l) = GoalPoolLayout::from_dims(&dims, 2) {
                let _ = l.validate(&payload);
            }
        });
    }
}
