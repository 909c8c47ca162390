use super::*;
use rand::SeedableRng;
use wire::layout::BatchLayout;

const DIMS: EpisodeLayout = EpisodeLayout {
    len: 0,
    obs_dim: 2,
    goal_dim: 2,
    act_dim: 2,
};
const REWARD: GoalReward = GoalReward::xy(2, 0.5);
const SPEC: envs::EnvSpec = envs::EnvSpec {
    obs_dim: 2,
    goal_dim: 2,
    act_dim: 2,
    max_episode_steps: 100,
};

/// An episode walking along x from `x0` in unit steps; the goal is far away.
fn episode(x0: f32, len: u32) -> (EpisodeLayout, Vec<f32>) {
    let layout = EpisodeLayout { len, ..DIMS };
    let mut data = vec![0.0; layout.payload_len()];
    let v = layout.split_mut(&mut data).unwrap();
    for t in 0..=len as usize {
        v.observations[2 * t] = x0 + t as f32;
        v.achieved_goals[2 * t] = x0 + t as f32;
    }
    for t in 0..len as usize {
        v.actions[2 * t] = 1.0;
    }
    v.desired_goal.copy_from_slice(&[1000.0, 1000.0]);
    (layout, data)
}

fn batch_layout(batch: u32, subgoals: u32) -> BatchLayout {
    BatchLayout {
        batch,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals,
        max_horizon: 0,
        achieved: false,
    }
}

fn insert(buf: &mut EpisodeBuffer, x0: f32, len: u32) {
    let (l, d) = episode(x0, len);
    buf.insert(l, &l.split(&d).unwrap(), 1, 1).unwrap();
}

fn sample(
    buf: &mut EpisodeBuffer,
    her: &HerFractions,
    b: u32,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Vec<f32>, RelabelCounts) {
    let l = batch_layout(b, 0);
    let mut data = vec![0.0; l.payload_len()];
    let c = buf.sample(her, 0, rng, l.split_mut(&mut data).unwrap(), None);
    (data, c)
}

#[test]
fn eviction_removes_whole_oldest_episodes() {
    let mut buf = EpisodeBuffer::new(10, DIMS, REWARD);
    insert(&mut buf, 0.0, 4);
    insert(&mut buf, 100.0, 4);
    assert_eq!(buf.len(), 8);
    insert(&mut buf, 200.0, 4); // needs 4, has 2: evicts the first episode only
    assert_eq!(buf.len(), 8);
    assert_eq!(buf.stored_episodes(), 2);
    let starts: Vec<usize> = buf.episodes().map(|e| e.start).collect();
    assert_eq!(starts, vec![4, 8]); // the third wrapped around the ring
                                    // Every stored transition belongs to the 2nd or 3rd episode, and stays contiguous.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let her = HerFractions {
        original: 0.0,
        buffer: 0.0,
        future: 1.0,
        skewed: 0.0,
    };
    let (data, _) = sample(&mut buf, &her, 512, &mut rng);
    let l = batch_layout(512, 0);
    let v = l.split(&data).unwrap();
    for k in 0..512 {
        let x = v.obs[2 * k];
        assert!(
            (100.0..104.0).contains(&x) || (200.0..204.0).contains(&x),
            "{x}"
        );
        assert_eq!(v.next_obs[2 * k], x + 1.0);
        // future goals come from the same episode, at or after s'.
        let gx = v.goal[2 * k];
        assert!(
            gx >= x + 1.0 && gx <= (x / 100.0).floor() * 100.0 + 4.0,
            "{x} -> {gx}"
        );
    }
    assert_eq!(
        buf.insert(
            EpisodeLayout { len: 11, ..DIMS },
            &episode(0.0, 11).0.split(&episode(0.0, 11).1).unwrap(),
            1,
            1
        ),
        Err(InsertError::TooLong {
            len: 11,
            capacity: 10
        })
    );
}

#[test]
fn subgoal_candidates_are_stored_states() {
    let mut buf = EpisodeBuffer::new(100, DIMS, REWARD);
    insert(&mut buf, 0.0, 10);
    insert(&mut buf, 50.0, 10);
    let l = batch_layout(64, 64);
    let mut data = vec![0.0; l.payload_len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    buf.sample(
        &HerFractions::default(),
        0,
        &mut rng,
        l.split_mut(&mut data).unwrap(),
        None,
    );
    let v = l.split(&data).unwrap();
    let mut seen = std::collections::HashSet::new();
    for s in v.subgoals.chunks(2) {
        // Stored observations: x in 0..10 or 50..60, integral, y = 0.
        assert!(
            s[1] == 0.0
                && s[0].fract() == 0.0
                && ((0.0..10.0).contains(&s[0]) || (50.0..60.0).contains(&s[0])),
            "{s:?}"
        );
        seen.insert(s[0] as i32);
    }
    assert!(
        seen.len() > 10,
        "candidates should spread over the buffer: {seen:?}"
    );
}

#[test]
fn her_fractions_hold_over_many_batches() {
    let mut buf = EpisodeBuffer::new(10_000, DIMS, REWARD);
    for e in 0..50 {
        insert(&mut buf, e as f32 * 1000.0, 100);
    }
    let her = HerFractions::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut total = RelabelCounts::default();
    let (mut own_goal, mut n) = (0usize, 0usize);
    for _ in 0..200 {
        let (data, c) = sample(&mut buf, &her, 256, &mut rng);
        total.original += c.original;
        total.buffer += c.buffer;
        total.future += c.future;
        let l = batch_layout(256, 0);
        let v = l.split(&data).unwrap();
        own_goal += v.goal.chunks(2).filter(|g| g[0] == 1000.0).count();
        n += 256;
    }
    let frac = |c: usize| c as f64 / n as f64;
    // 51,200 draws: the standard error of a fraction near 0.4 is ~0.002.
    assert!((frac(total.original) - 0.2).abs() < 0.01, "{total:?}");
    assert!((frac(total.buffer) - 0.4).abs() < 0.01, "{total:?}");
    assert!((frac(total.future) - 0.4).abs() < 0.01, "{total:?}");
    // The goals themselves show it: the own goal (1000, 1000) appears exactly as counted.
    assert_eq!(own_goal, total.original);
}

#[test]
fn skewed_goals_follow_the_given_weights() {
    let mut buf = EpisodeBuffer::new(100, DIMS, REWARD);
    insert(&mut buf, 0.0, 10);
    insert(&mut buf, 50.0, 10);
    let her = HerFractions {
        original: 0.0,
        buffer: 0.0,
        future: 0.0,
        skewed: 1.0,
    };
    // All weight on slot 13: the second episode's 4th transition, next state x = 54.
    let mut tree = SumTree::new(100);
    tree.set(13, 2.0);
    let l = batch_layout(256, 0);
    let mut data = vec![0.0; l.payload_len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let c = buf.sample(
        &her,
        0,
        &mut rng,
        l.split_mut(&mut data).unwrap(),
        Some(&tree),
    );
    assert_eq!(c.skewed, 256);
    let v = l.split(&data).unwrap();
    assert!(
        v.goal.chunks(2).all(|g| g == [54.0, 0.0]),
        "{:?}",
        &v.goal[..8]
    );
    // Without weights, the skewed share falls back to uniform buffer states.
    let c = buf.sample(&her, 0, &mut rng, l.split_mut(&mut data).unwrap(), None);
    assert_eq!(c.skewed, 256);
    let v = l.split(&data).unwrap();
    let distinct: std::collections::HashSet<i32> = v.goal.chunks(2).map(|g| g[0] as i32).collect();
    assert!(distinct.len() > 10, "{distinct:?}");
}

#[test]
fn contents_round_trip_through_a_checkpoint_and_bad_ones_are_refused() {
    let mut buf = EpisodeBuffer::new(30, DIMS, REWARD);
    for e in 0..5 {
        insert(&mut buf, e as f32 * 100.0, 8); // wraps: 40 > 30, the oldest evicted
    }
    let mut t = Tensors::default();
    buf.export(&mut t);
    let t = Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap();
    let mut back = EpisodeBuffer::new(30, DIMS, REWARD);
    back.import(&t).unwrap();
    assert_eq!(
        (back.len(), back.stored_episodes()),
        (buf.len(), buf.stored_episodes())
    );
    assert_eq!(back.inserted_transitions(), 40);
    // The same transitions in the same order, and future relabelling still in-episode.
    let (mut a, mut b) = (Tensors::default(), Tensors::default());
    buf.export(&mut a);
    back.export(&mut b);
    assert_eq!(a, b);
    let her = HerFractions {
        original: 0.0,
        buffer: 0.0,
        future: 1.0,
        skewed: 0.0,
    };
    let (data, _) = sample(
        &mut back,
        &her,
        256,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(6),
    );
    let l = batch_layout(256, 0);
    let v = l.split(&data).unwrap();
    for k in 0..256 {
        let (x, gx) = (v.obs[2 * k], v.goal[2 * k]);
        assert!(
            gx > x && gx <= (x / 100.0).floor() * 100.0 + 8.0,
            "{x} -> {gx}"
        );
    }
    // Too big for a smaller buffer, or inconsistent: refused, and nothing changes.
    let mut small = EpisodeBuffer::new(10, DIMS, REWARD);
    assert!(small.import(&t).is_err());
    assert!(small.is_empty());
    let mut fresh = EpisodeBuffer::new(30, DIMS, REWARD);
    let mut wrong = t.clone();
    wrong.insert_u64("episodes".into(), vec![2, 4], vec![8, 1, 1, 1, 0, 1, 1, 1]);
    let err = fresh.import(&wrong).unwrap_err().to_string();
    assert!(err.contains("episode 1 (len, success"), "{err}");
    wrong.insert_u64("episodes".into(), vec![1, 4], vec![8, 2, 1, 1]);
    assert!(fresh.import(&wrong).is_err());
    wrong.insert_u64("episodes".into(), vec![1, 3], vec![8, 1, 1]);
    assert!(fresh.import(&wrong).is_err());
    let mut wrong = t.clone();
    wrong
        .metadata
        .insert("inserted_transitions".into(), "3".into());
    assert!(fresh.import(&wrong).is_err());
    assert!(fresh.is_empty());
}

/// A checkpoint written when the episodes were a metadata string: `len:success:sender:
/// incarnation` entries, `;`-separated.
fn legacy_checkpoint(t: &Tensors, episodes: &str) -> Tensors {
    let mut old = Tensors::default();
    for (name, shape, data) in t.iter() {
        old.insert(name.into(), shape.to_vec(), data.to_vec());
    }
    old.metadata = t.metadata.clone();
    old.metadata.insert("episodes".into(), episodes.into());
    Tensors::from_bytes(&old.to_bytes().unwrap(), "old").unwrap()
}

#[test]
fn episode_ids_round_trip_exactly_and_old_checkpoints_still_load() {
    let mut buf = EpisodeBuffer::new(30, DIMS, REWARD);
    let ids = [(u64::MAX - 3, 1 << 40), ((1 << 24) + 1, 7)];
    for (k, (sender, incarnation)) in ids.into_iter().enumerate() {
        let (l, d) = episode(k as f32 * 100.0, 4 + k as u32);
        buf.insert(l, &l.split(&d).unwrap(), sender, incarnation)
            .unwrap();
    }
    let ids_of = |b: &EpisodeBuffer| -> Vec<(usize, u64, u64)> {
        (b.episodes.iter())
            .map(|e| (e.len, e.sender_id, e.incarnation))
            .collect()
    };
    let expected = vec![(4, ids[0].0, ids[0].1), (5, ids[1].0, ids[1].1)];
    assert_eq!(ids_of(&buf), expected);
    let mut t = Tensors::default();
    buf.export(&mut t);
    let t = Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap();
    let mut back = EpisodeBuffer::new(30, DIMS, REWARD);
    back.import(&t).unwrap();
    assert_eq!(ids_of(&back), expected);
    // The same contents from the earlier format.
    let text = format!(
        "4:0:{}:{};5:0:{}:{}",
        ids[0].0, ids[0].1, ids[1].0, ids[1].1
    );
    let mut old = EpisodeBuffer::new(30, DIMS, REWARD);
    old.import(&legacy_checkpoint(&t, &text)).unwrap();
    assert_eq!(ids_of(&old), expected);
    let (mut a, mut b) = (Tensors::default(), Tensors::default());
    back.export(&mut a);
    old.export(&mut b);
    assert_eq!(a, b);
    // The header (safetensors' limit is 100 MB) does not grow with the episodes stored.
    let mut many = EpisodeBuffer::new(20_000, DIMS, REWARD);
    for k in 0..10_000 {
        insert(&mut many, k as f32, 1);
    }
    let mut t_many = Tensors::default();
    many.export(&mut t_many);
    let bytes = t_many.to_bytes().unwrap();
    let header = u64::from_le_bytes(bytes[..8].try_into().unwrap());
    assert!(header < 2048, "{header} header bytes for 10,000 episodes");
    for bad in [
        "4:0:1:1;x",
        "4:0:1",
        "4:0:1:1:1;5:0:1:1",
        "4:0:-1:1;5:0:1:1",
    ] {
        let mut fresh = EpisodeBuffer::new(30, DIMS, REWARD);
        let err = fresh.import(&legacy_checkpoint(&t, bad)).unwrap_err();
        assert!(err.to_string().contains("episode entry"), "{bad}: {err}");
    }
}

#[test]
fn future_index_is_uniform_over_t_to_end() {
    let mut buf = EpisodeBuffer::new(100, DIMS, REWARD);
    insert(&mut buf, 0.0, 10);
    let her = HerFractions {
        original: 0.0,
        buffer: 0.0,
        future: 1.0,
        skewed: 0.0,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    // For transitions at t = 6 (obs x = 6), the goal x must be uniform over {7, 8, 9, 10}.
    let mut hist = [0usize; 4];
    for _ in 0..400 {
        let (data, _) = sample(&mut buf, &her, 256, &mut rng);
        let l = batch_layout(256, 0);
        let v = l.split(&data).unwrap();
        for k in 0..256 {
            if v.obs[2 * k] == 6.0 {
                hist[(v.goal[2 * k] - 7.0) as usize] += 1;
            }
        }
    }
    let n: usize = hist.iter().sum();
    for h in hist {
        assert!((h as f64 / n as f64 - 0.25).abs() < 0.03, "{hist:?}");
    }
}

#[test]
fn rewards_and_dones_are_recomputed_for_the_relabelled_goal() {
    let mut buf = EpisodeBuffer::new(1000, DIMS, REWARD);
    insert(&mut buf, 0.0, 50);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (data, _) = sample(&mut buf, &HerFractions::default(), 1024, &mut rng);
    let l = batch_layout(1024, 0);
    let v = l.split(&data).unwrap();
    let (mut dones, mut not_done) = (0, 0);
    for k in 0..1024 {
        assert_eq!(v.reward[k], -1.0);
        let d = ((v.next_obs[2 * k] - v.goal[2 * k]).powi(2)
            + (v.next_obs[2 * k + 1] - v.goal[2 * k + 1]).powi(2))
        .sqrt();
        assert_eq!(v.done[k], (d < 0.5) as u8 as f32, "distance {d}");
        if v.done[k] == 1.0 {
            dones += 1
        } else {
            not_done += 1
        }
    }
    assert!(dones > 0 && not_done > 0);
    assert_eq!(buf.recent_success(10), 0.0);
}

#[test]
fn without_terminal_success_the_same_batch_has_no_dones() {
    let mut config = config::ExperimentConfig::default();
    config.replay.capacity = 1000;
    let mut terminal = EpisodeBuffer::for_run(&config, &SPEC, REWARD).unwrap();
    config.replay.success_is_terminal = false;
    let mut never = EpisodeBuffer::for_run(&config, &SPEC, REWARD).unwrap();
    let mut batches = Vec::new();
    for buf in [&mut terminal, &mut never] {
        insert(buf, 0.0, 50);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        batches.push(sample(buf, &HerFractions::default(), 1024, &mut rng).0);
    }
    let l = batch_layout(1024, 0);
    let (a, b) = (l.split(&batches[0]).unwrap(), l.split(&batches[1]).unwrap());
    assert_eq!(
        (a.goal, a.reward, a.next_obs),
        (b.goal, b.reward, b.next_obs)
    );
    assert!(a.done.contains(&1.0), "relabelled goals reach their goal");
    assert!(b.done.iter().all(|&d| d == 0.0));
}

#[test]
fn horizons_are_uniform_whole_numbers_and_achieved_goals_are_those_of_s_and_s_next() {
    let mut buf = EpisodeBuffer::new(100, DIMS, REWARD);
    // Achieved goals apart from the observations (y = 7), so the two cannot be confused.
    let (l, mut d) = episode(0.0, 20);
    let v = l.split_mut(&mut d).unwrap();
    for t in 0..=20 {
        v.achieved_goals[2 * t + 1] = 7.0;
    }
    buf.insert(l, &l.split(&d).unwrap(), 1, 1).unwrap();
    let l = BatchLayout {
        max_horizon: 4,
        achieved: true,
        ..batch_layout(2000, 0)
    };
    let mut data = vec![0.0; l.payload_len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    let her = HerFractions::default();
    buf.sample(&her, 4, &mut rng, l.split_mut(&mut data).unwrap(), None);
    let v = l.validate(&data).unwrap();
    let mut counts = [0usize; 5];
    for &tau in v.horizon {
        counts[tau as usize] += 1;
    }
    // 2000 draws of U{0..=4}: about 400 each.
    assert!(
        counts.iter().all(|&c| (300..500).contains(&c)),
        "{counts:?}"
    );
    for k in 0..2000 {
        let (next, achieved) = (
            &v.next_obs[2 * k..2 * k + 2],
            &v.next_achieved[2 * k..2 * k + 2],
        );
        assert_eq!(achieved, [next[0], 7.0], "transition {k}");
        let (obs, achieved) = (&v.obs[2 * k..2 * k + 2], &v.achieved[2 * k..2 * k + 2]);
        assert_eq!(achieved, [obs[0], 7.0], "transition {k}");
    }
}

/// A multi-step DisCo episode (every subtask, 25 steps each) as the actor records it: the
/// first state's goal, which the later subtasks replace.
fn disco_episode() -> (EpisodeLayout, Vec<f32>, Vec<Vec<f32>>) {
    use envs::{DiscoFlatWorld, EnvRng, GoalEnv};
    let mut env = DiscoFlatWorld::new(None, &config::DiscoConfig::default(), 4).unwrap();
    let task = env.sample_hard_task(&mut EnvRng::seed_from_u64(2));
    env.reset(&task).unwrap();
    let spec = env.spec();
    let layout = spec.episode_layout(100);
    let mut data = vec![0.0; layout.payload_len()];
    let v = layout.split_mut(&mut data).unwrap();
    let (o, g) = (spec.obs_dim, spec.goal_dim);
    let mut goals = Vec::new();
    v.desired_goal.copy_from_slice(env.desired_goal());
    for t in 0..=100 {
        v.observations[t * o..(t + 1) * o].copy_from_slice(env.observation());
        v.achieved_goals[t * g..(t + 1) * g].copy_from_slice(env.achieved_goal());
        goals.push(env.desired_goal().to_vec());
        if t < 100 {
            let a = [(0.3 * t as f32).sin(), (0.17 * t as f32).cos(), 1.0];
            v.actions[3 * t..3 * t + 3].copy_from_slice(&a);
            env.step(&a);
        }
    }
    (layout, data, goals)
}

#[test]
fn disco_goals_are_rebuilt_per_state_and_relabelled_ones_score_by_their_distribution() {
    use envs::disco::{DiscoGoals, GOAL_DIM};
    use envs::distribution::GoalDistribution;
    let (layout, data, goals) = disco_episode();
    let reward = envs::disco::describe(None, 4).goal_reward;
    let fitted = DiscoGoals::fit(&config::DiscoConfig::default(), 4).unwrap();
    let mut buf = EpisodeBuffer::new(1000, EpisodeLayout { len: 0, ..layout }, reward)
        .with_disco(Some(fitted));
    buf.insert(layout, &layout.split(&data).unwrap(), 1, 1)
        .unwrap();
    let l = BatchLayout {
        obs_dim: 10,
        goal_dim: GOAL_DIM as u32,
        act_dim: 3,
        ..batch_layout(400, 0)
    };
    let ep = layout.split(&data).unwrap();
    // The steps whose state is `obs` (an agent pressed against a wall repeats its state).
    let steps_of = |obs: &[f32]| -> Vec<usize> {
        (0..100)
            .filter(|&t| &ep.observations[t * 10..(t + 1) * 10] == obs)
            .collect()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    // Unrelabelled: each transition's goal is the one its state pursued, though the episode
    // message carries only the first.
    let own = HerFractions {
        original: 1.0,
        buffer: 0.0,
        future: 0.0,
        skewed: 0.0,
    };
    let mut d = vec![0.0; l.payload_len()];
    buf.sample(&own, 0, &mut rng, l.split_mut(&mut d).unwrap(), None);
    let v = l.validate(&d).unwrap();
    let mut late = 0;
    for k in 0..400 {
        let steps = steps_of(&v.obs[k * 10..(k + 1) * 10]);
        let goal = &v.goal[k * GOAL_DIM..(k + 1) * GOAL_DIM];
        let t = steps.iter().find(|&&t| goals[t] == goal);
        assert!(t.is_some(), "transition {k} (steps {steps:?}): {goal:?}");
        late += (t >= Some(&25)) as usize;
    }
    assert!(late > 200, "{late}");
    // Relabelled: rewards are each goal's log-likelihood of s', done its success.
    let mut d = vec![0.0; l.payload_len()];
    buf.sample(
        &HerFractions::default(),
        0,
        &mut rng,
        l.split_mut(&mut d).unwrap(),
        None,
    );
    let v = l.validate(&d).unwrap();
    for k in 0..400 {
        let omega = &v.goal[k * GOAL_DIM..(k + 1) * GOAL_DIM];
        let dist = GoalDistribution::from_goal(10, omega).unwrap();
        let next = &v.next_obs[k * 10..(k + 1) * 10];
        let r = dist.reward(next);
        assert!(
            (f64::from(v.reward[k]) - r).abs() < 1e-3 * r.abs().max(1.0),
            "{k}"
        );
        assert_eq!(v.done[k], (-2.0 * r < 1.0) as u8 as f32, "{k}: {r}");
    }
}

#[test]
fn bytes_per_transition_is_what_the_storage_allocates() {
    let layout = EpisodeLayout {
        len: 0,
        obs_dim: 5,
        goal_dim: 3,
        act_dim: 2,
    };
    let capacity = 1000;
    let buf = EpisodeBuffer::new(capacity, layout, GoalReward::xy(3, 0.5));
    let floats = [
        &buf.obs,
        &buf.next_obs,
        &buf.action,
        &buf.achieved_next,
        &buf.achieved,
        &buf.desired,
    ]
    .iter()
    .map(|v| v.len())
    .sum::<usize>();
    let allocated = floats * 4 + buf.remaining.len() * 4;
    assert_eq!(
        EpisodeBuffer::bytes_per_transition(&layout) * capacity,
        allocated
    );
    // The U-maze's dimensions (2, 2, 2): 52 bytes.
    assert_eq!(EpisodeBuffer::bytes_per_transition(&DIMS), 52);
}

#[test]
fn a_capacity_beyond_the_machines_memory_is_an_error_naming_it() {
    let mut config = config::ExperimentConfig::default();
    for capacity in [100_000_000_000_000, usize::MAX] {
        config.replay.capacity = capacity;
        let Err(err) = EpisodeBuffer::for_run(&config, &SPEC, REWARD) else {
            panic!("a replay capacity of {capacity} was accepted");
        };
        assert!(matches!(err, BufferError::TooLarge { .. }), "{err}");
        assert!(err.to_string().contains("replay.capacity"), "{err}");
    }
    config.replay.capacity = 1000;
    assert!(EpisodeBuffer::for_run(&config, &SPEC, REWARD).is_ok());
    // An episode of the environment's length must fit, whoever sets that length (here
    // the spec, as a maze file's own max_episode_steps does).
    config.replay.capacity = 99;
    let Err(err) = EpisodeBuffer::for_run(&config, &SPEC, REWARD) else {
        panic!("a capacity below one episode was accepted");
    };
    assert!(
        matches!(err, BufferError::EpisodeTooLong { steps: 100, .. }),
        "{err}"
    );
}
