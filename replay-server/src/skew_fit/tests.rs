use super::*;
use envs::GoalReward;
use rand::SeedableRng;
use wire::layout::EpisodeLayout;

const DIMS: EpisodeLayout = EpisodeLayout {
    len: 0,
    obs_dim: 2,
    goal_dim: 2,
    act_dim: 2,
};

fn config() -> SkewFitConfig {
    SkewFitConfig {
        enabled: true,
        alpha: -1.0,
        hidden: vec![32, 32],
        latent: 2,
        batch_size: 64,
        lr: 3e-3,
        refresh_chunk: 64,
        warmup_steps: 0,
        warmup_every: 100,
        every: 100,
        batches: 300,
        warmup_batches: 300,
        ..SkewFitConfig::default()
    }
}

/// An episode of `len` transitions whose states all sit at `at` (plus a tiny spread).
fn insert(
    buf: &mut EpisodeBuffer,
    skew: &mut SkewFit,
    at: [f32; 2],
    len: u32,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Inserted {
    let layout = EpisodeLayout { len, ..DIMS };
    let mut data = vec![0.0; layout.payload_len()];
    let v = layout.split_mut(&mut data).unwrap();
    for t in 0..=len as usize {
        let jitter = [rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05)];
        for k in 0..2 {
            v.observations[2 * t + k] = at[k] + jitter[k];
            v.achieved_goals[2 * t + k] = at[k] + jitter[k];
        }
    }
    let ins = buf
        .insert(layout, &layout.split(&data).unwrap(), 1, 1)
        .unwrap();
    skew.on_insert(buf, &ins, rng);
    ins
}

fn run_round(buf: &EpisodeBuffer, skew: &mut SkewFit, rng: &mut rand_chacha::ChaCha8Rng) -> Round {
    for _ in 0..100_000 {
        if let (_, Some(round)) = skew.work(buf, rng) {
            return round;
        }
    }
    panic!("no round finished");
}

fn setup() -> (EpisodeBuffer, SkewFit, rand_chacha::ChaCha8Rng) {
    let reward = GoalReward::xy(2, 0.5);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let buf = EpisodeBuffer::new(1000, DIMS, reward);
    let skew = SkewFit::new(&config(), &[(-2.0, 2.0), (-2.0, 2.0)], 1000, &mut rng);
    (buf, skew, rng)
}

#[test]
fn rare_states_outweigh_common_ones_after_training_and_refresh() {
    let (mut buf, mut skew, mut rng) = setup();
    // 19 episodes at (-1, 0) for every one at (1, 1).
    let mut rare = Vec::new();
    for e in 0..40 {
        let ins = if e % 20 == 7 {
            let ins = insert(&mut buf, &mut skew, [1.0, 1.0], 10, &mut rng);
            rare.push(ins.start);
            ins
        } else {
            insert(&mut buf, &mut skew, [-1.0, 0.0], 10, &mut rng)
        };
        assert_eq!(skew.slot_version(ins.start), 0);
    }
    assert_eq!(skew.version(), 0);
    assert!(
        skew.sampler().is_none(),
        "no p_skewed before a model exists"
    );
    let before: Vec<f64> = (0..400).map(|s| skew.weight(s)).collect();
    assert!(before.iter().all(|&w| w == 1.0), "uniform before any model");
    let round = run_round(&buf, &mut skew, &mut rng);
    assert_eq!((round.version, skew.version()), (1, 1));
    assert!(round.loss.is_finite() && round.alpha == -1.0 && round.stored == 400);
    // Skewed weights concentrate p_skewed: fewer effective states than stored ones.
    assert!(
        round.effective_states > 1.0 && round.effective_states < 300.0,
        "{round:?}"
    );
    // Every stored slot now carries version 1, and the weights changed.
    assert!((0..400).all(|s| skew.slot_version(s) == 1));
    let common_slot = 0;
    let rare_slot = rare[0] + 3;
    assert!(
        skew.weight(rare_slot) > 5.0 * skew.weight(common_slot),
        "rare {} vs common {}",
        skew.weight(rare_slot),
        skew.weight(common_slot)
    );
    // p_skewed draws the rare 5% far more often than 5% of the time.
    let tree = skew.sampler().unwrap();
    let draws = 4000;
    let rare_draws = (0..draws)
        .filter(|_| {
            rare.iter()
                .any(|&r| (r..r + 10).contains(&tree.sample(&mut rng).unwrap()))
        })
        .count();
    assert!(
        rare_draws as f64 / draws as f64 > 0.2,
        "{rare_draws} of {draws}"
    );
}

#[test]
fn inserts_between_refreshes_get_the_current_version_and_evictions_zero_weight() {
    let (mut buf, mut skew, mut rng) = setup();
    for _ in 0..12 {
        insert(&mut buf, &mut skew, [-1.0, 0.0], 10, &mut rng);
    }
    run_round(&buf, &mut skew, &mut rng);
    let common = insert(&mut buf, &mut skew, [-1.0, 0.0], 10, &mut rng);
    let novel = insert(&mut buf, &mut skew, [1.5, -1.5], 10, &mut rng);
    assert_eq!(skew.slot_version(novel.start), 1);
    assert!(skew.weight(novel.start) > skew.weight(common.start));
    // Fill the buffer past its capacity: evicted slots that were not reused weigh 0.
    for _ in 0..90 {
        insert(&mut buf, &mut skew, [-1.0, 0.0], 11, &mut rng);
    }
    let stored = (0..1000).filter(|&s| buf.is_stored(s)).count();
    assert_eq!(stored, buf.len());
    for s in 0..1000 {
        if !buf.is_stored(s) {
            assert_eq!(skew.weight(s), 0.0, "slot {s}");
        }
    }
    // Goals are stored states (or VAE samples) only once a model exists.
    let goals = skew.goals(16, &buf, &mut rng).unwrap();
    assert_eq!(goals.len(), 32);
    assert!(goals.iter().all(|v| v.is_finite() && v.abs() < 2.0));
}

#[test]
fn the_model_and_its_weights_survive_a_checkpoint() {
    let (mut buf, mut skew, mut rng) = setup();
    let mut rare = 0;
    for e in 0..20 {
        let at = if e == 5 { [1.0, 1.0] } else { [-1.0, 0.0] };
        let ins = insert(&mut buf, &mut skew, at, 10, &mut rng);
        if e == 5 {
            rare = ins.start + 4;
        }
    }
    run_round(&buf, &mut skew, &mut rng);
    let mut t = nets::Tensors::default();
    skew.export(&mut t);
    let t = nets::Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap();
    let mut other_rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    let mut back = SkewFit::new(&config(), &[(-2.0, 2.0), (-2.0, 2.0)], 1000, &mut other_rng);
    back.import(&t, &buf, &mut other_rng).unwrap();
    assert_eq!(back.version(), 1);
    assert!((0..200).all(|s| back.slot_version(s) == 1));
    assert!(back.sampler().is_some());
    assert!(
        back.weight(rare) > 5.0 * back.weight(0),
        "{} vs {}",
        back.weight(rare),
        back.weight(0)
    );
    // A checkpoint of another model size is refused, and the model stays usable.
    let small = SkewFitConfig {
        hidden: vec![8],
        ..config()
    };
    let mut other = SkewFit::new(&small, &[(-2.0, 2.0), (-2.0, 2.0)], 1000, &mut other_rng);
    assert!(other.import(&t, &buf, &mut other_rng).is_err());
    assert_eq!(other.version(), 0);
}

#[test]
fn goals_can_be_samples_of_the_model() {
    let (mut buf, _, mut rng) = setup();
    let config = SkewFitConfig {
        goals: SkewFitGoals::Vae,
        ..config()
    };
    let mut skew = SkewFit::new(&config, &[(-2.0, 2.0), (-2.0, 2.0)], 1000, &mut rng);
    for _ in 0..12 {
        insert(&mut buf, &mut skew, [-1.0, 0.5], 10, &mut rng);
    }
    assert!(
        skew.goals(8, &buf, &mut rng).is_none(),
        "no goals before a model"
    );
    run_round(&buf, &mut skew, &mut rng);
    let goals = skew.goals(512, &buf, &mut rng).unwrap();
    assert_eq!(goals.len(), 1024);
    // Samples of a model fit to states near (-1, 0.5), with its decoder noise (0.15 of
    // the half-width 2, i.e. 0.3 units): centred there.
    let mean = |k: usize| goals.iter().skip(k).step_by(2).sum::<f32>() / 512.0;
    assert!(
        (mean(0) + 1.0).abs() < 0.2 && (mean(1) - 0.5).abs() < 0.2,
        "{} {}",
        mean(0),
        mean(1)
    );
}

#[test]
fn warm_up_rounds_keep_uniform_weights() {
    let (mut buf, _, mut rng) = setup();
    let config = SkewFitConfig {
        warmup_steps: 10_000,
        warmup_batches: 20,
        ..config()
    };
    let mut skew = SkewFit::new(&config, &[(-2.0, 2.0), (-2.0, 2.0)], 1000, &mut rng);
    for e in 0..20 {
        let at = if e == 3 { [1.0, 1.0] } else { [-1.0, 0.0] };
        insert(&mut buf, &mut skew, at, 10, &mut rng);
    }
    let round = run_round(&buf, &mut skew, &mut rng);
    assert_eq!((round.alpha, round.batches), (0.0, 20));
    assert!((round.effective_states - 200.0).abs() < 1e-6, "{round:?}");
    assert!((0..200).all(|s| skew.weight(s) == 1.0));
}
