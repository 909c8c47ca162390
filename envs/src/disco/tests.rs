use super::*;
use crate::distribution::GoalDistribution;
use crate::flat_world::{random_state_of, STATE_DIM};

const SUBTASK_AT: usize = subtask_at(STATE_DIM);
/// One subtask per object of the thesis' world.
const SUBTASKS: usize = OBJECTS;

fn goals(relabel_mean: bool, relabel_covariance: bool) -> DiscoGoals {
    DiscoGoals::fit(
        &DiscoConfig {
            relabel_mean,
            relabel_covariance,
            ..DiscoConfig::default()
        },
        OBJECTS,
    )
    .unwrap()
}

fn env() -> DiscoFlatWorld {
    DiscoFlatWorld::new(None, &DiscoConfig::default(), OBJECTS).unwrap()
}

#[test]
fn each_subtask_weighs_its_own_object_and_puts_it_where_the_final_state_has_it() {
    for objects in [2, OBJECTS] {
        each_subtask_weighs_its_own_object(objects);
    }
}

fn each_subtask_weighs_its_own_object(objects: usize) {
    let g = DiscoGoals::fit(&DiscoConfig::default(), objects).unwrap();
    assert_eq!(g.subtasks(), objects);
    let n = state_dim(objects);
    let mut rng = EnvRng::seed_from_u64(3);
    let final_state = random_state_of(objects, &mut rng);
    for i in 0..objects {
        let mut omega = vec![0.0; goal_dim(objects)];
        g.goal(i, &final_state, &mut omega);
        let d = GoalDistribution::from_goal(n, &omega).unwrap();
        // After the smoothing only object i's two coordinates keep a weight (the other
        // coordinates' variance is ~5.3 against the examples' noise of 0.01^2; the two
        // weighed ones differ by their 30 noisy examples' variances).
        for r in 0..n {
            for c in 0..n {
                let expected = (r == c && r / 2 == i) as u8 as f64;
                assert!(
                    (d.precision[(r, c)] - expected).abs() < 5e-3,
                    "subtask {i}: precision[{r}, {c}] = {}",
                    d.precision[(r, c)]
                );
            }
        }
        for k in [2 * i, 2 * i + 1] {
            assert!(
                (d.mean[k] - f64::from(final_state[k])).abs() < 0.05,
                "subtask {i}: mean[{k}] = {} for s_f {}",
                d.mean[k],
                final_state[k]
            );
        }
        // So the reward is -1/2 of object i's squared distance to its final place.
        let mut s = random_state_of(objects, &mut rng);
        s[2 * i] = final_state[2 * i] + 1.5;
        s[2 * i + 1] = final_state[2 * i + 1];
        assert!(
            (d.reward(&s) + 0.5 * 1.5 * 1.5).abs() < 0.05,
            "{}",
            d.reward(&s)
        );
    }
}

#[test]
fn the_packed_reward_matches_the_dense_quadratic_form() {
    // Random omegas with off-diagonal precision entries: GoalReward's packed sum against
    // GoalDistribution's nalgebra (s - mu)^T P (s - mu).
    let reward = describe(None, OBJECTS).goal_reward;
    let mut rng = EnvRng::seed_from_u64(9);
    let rows = 5;
    let (mut achieved, mut desired) = (Vec::new(), Vec::new());
    for _ in 0..rows {
        let mut a: Vec<f32> = (0..GOAL_DIM).map(|_| rng.random_range(-4.0..4.0)).collect();
        a[SUBTASK_AT] = 1.0;
        let omega: Vec<f32> = (0..GOAL_DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
        achieved.extend(a);
        desired.extend(omega);
    }
    let mut out = vec![0.0; rows];
    reward.compute_reward(&achieved, &desired, &mut out);
    for k in 0..rows {
        let d = GoalDistribution::from_goal(STATE_DIM, &desired[k * GOAL_DIM..(k + 1) * GOAL_DIM])
            .unwrap();
        let expected = d.reward(&achieved[k * GOAL_DIM..k * GOAL_DIM + STATE_DIM]);
        assert!(
            (f64::from(out[k]) - expected).abs() < 1e-3 * expected.abs().max(1.0),
            "row {k}: {} vs {expected}",
            out[k]
        );
    }
}

#[test]
fn the_multi_step_test_runs_every_subtask_in_order_and_the_context_rebuilds_each_goal() {
    for objects in [2, OBJECTS] {
        the_multi_step_test_in_a_world_of(objects);
    }
}

fn the_multi_step_test_in_a_world_of(objects: usize) {
    let config = DiscoConfig::default();
    let mut e = DiscoFlatWorld::new(None, &config, objects).unwrap();
    let g = DiscoGoals::fit(&config, objects).unwrap();
    let mut rng = EnvRng::seed_from_u64(1);
    let task = e.sample_hard_task(&mut rng);
    e.reset(&task).unwrap();
    let mut seen = Vec::new();
    let mut rebuilt = vec![0.0; goal_dim(objects)];
    for t in 0..100 {
        assert_eq!(e.subtask(), t / (100 / objects), "step {t}");
        seen.push(e.subtask());
        // What the replay server does for an unrelabelled draw: the goal from the state's
        // achieved goal alone.
        g.original(e.achieved_goal(), &mut rebuilt);
        assert_eq!(rebuilt, e.desired_goal(), "step {t}");
        assert_eq!(&e.achieved_goal()[..state_dim(objects)], e.observation());
        e.step(&[0.3, -0.2, 1.0]);
    }
    seen.dedup();
    assert_eq!(seen, (0..objects).collect::<Vec<_>>());
}

#[test]
fn each_subtask_is_also_scored_at_its_own_segments_end() {
    // Two objects, both at their places from the start, the agent on object 0, whose place
    // is (-2, -2). Segment 0 (steps 0..50) waits; segment 1 carries object 0 away to the
    // far corner: object 0 was placed when its segment ended, but not at the episode's end.
    let mut e = DiscoFlatWorld::new(None, &DiscoConfig::default(), 2).unwrap();
    let mut task = e.sample_hard_task(&mut EnvRng::seed_from_u64(3));
    task.goal[..2].copy_from_slice(&[-2.0, -2.0]);
    task.start[..4].copy_from_slice(&task.goal[..4]);
    task.start[4..6].copy_from_slice(&[-2.0, -2.0]);
    e.reset(&task).unwrap();
    for t in 0..100 {
        assert!(
            e.segment_success().is_empty(),
            "step {t}: a segment still runs"
        );
        let carry = t >= 50;
        e.step(&[
            carry as u8 as f32,
            carry as u8 as f32,
            if carry { 1.0 } else { -1.0 },
        ]);
        if t == 49 {
            assert_eq!(e.at_segment_end, vec![Some(true), None]);
        }
    }
    assert_eq!(e.segment_success(), vec![true, true]);
    assert_eq!(e.subtask_success(), vec![false, true]);
    assert_eq!(e.score(), Some(1.0));
    // Object 1 away from its place: not placed at its segment's end either.
    let mut task = e.sample_hard_task(&mut EnvRng::seed_from_u64(4));
    task.start[2] = -task.goal[2].signum() * 3.0;
    task.start[3] = -task.goal[3].signum() * 3.0;
    e.reset(&task).unwrap();
    for _ in 0..100 {
        e.step(&[0.0, 0.0, -1.0]);
    }
    assert!(!e.segment_success()[1]);
    // Three subtasks of 34, 34 and 32 steps: the last ends at the horizon.
    let mut e = DiscoFlatWorld::new(None, &DiscoConfig::default(), 3).unwrap();
    e.reset(&e.sample_hard_task(&mut EnvRng::seed_from_u64(5)))
        .unwrap();
    for t in 0..100 {
        e.step(&[0.0, 0.0, -1.0]);
        let ended = e.at_segment_end.iter().filter(|s| s.is_some()).count();
        assert_eq!(
            ended,
            [34, 68, 100].iter().filter(|&&end| t + 1 >= end).count()
        );
    }
    assert_eq!(e.segment_success().len(), 3);
}

#[test]
fn the_single_task_and_single_subtask_episodes_have_no_segments_to_score() {
    let single = DiscoConfig {
        task: config::DiscoTask::Single,
        ..DiscoConfig::default()
    };
    let mut e = DiscoFlatWorld::new(None, &single, 2).unwrap();
    e.reset(&e.sample_hard_task(&mut EnvRng::seed_from_u64(6)))
        .unwrap();
    for _ in 0..100 {
        e.step(&[0.0, 0.0, -1.0]);
    }
    assert!(e.segment_success().is_empty());
    // A training episode pursuing one subtask only leaves the others unscored.
    let never_switch = DiscoConfig {
        switch_prob: 0.0,
        ..DiscoConfig::default()
    };
    let mut e = DiscoFlatWorld::new(None, &never_switch, 2).unwrap();
    e.reset(&e.sample_task(&mut EnvRng::seed_from_u64(7)))
        .unwrap();
    assert_eq!(e.schedule.len(), 1);
    for _ in 0..100 {
        e.step(&[0.0, 0.0, -1.0]);
    }
    assert!(e.segment_success().is_empty());
}

#[test]
fn training_episodes_switch_subtasks_as_often_as_configured() {
    let mut e = env();
    e.reseed(5);
    let mut rng = EnvRng::seed_from_u64(2);
    let (mut switching, n) = (0, 2000);
    let mut single = [0usize; SUBTASKS];
    for _ in 0..n {
        e.reset(&e.sample_task(&mut rng)).unwrap();
        match e.schedule.len() {
            1 => single[e.schedule[0]] += 1,
            SUBTASKS => {
                let mut order = e.schedule.clone();
                order.sort_unstable();
                assert_eq!(order, vec![0, 1, 2, 3]);
                switching += 1;
            }
            other => panic!("a schedule of {other} subtasks"),
        }
    }
    // 0.5 +- 4 standard errors; single subtasks uniform.
    assert!(
        (switching as f64 / n as f64 - 0.5).abs() < 0.045,
        "{switching}"
    );
    for c in single {
        assert!((c as f64 - 250.0).abs() < 70.0, "{single:?}");
    }
}

#[test]
fn relabelling_moves_the_mean_and_the_covariance_only_where_switched_on() {
    let mut e = env();
    let mut rng = EnvRng::seed_from_u64(4);
    e.reset(&e.sample_hard_task(&mut rng)).unwrap();
    let own = e.achieved_goal().to_vec();
    for _ in 0..30 {
        e.step(&[1.0, 1.0, 1.0]);
    }
    let source = e.achieved_goal().to_vec();
    let own_final = &own[STATE_DIM..SUBTASK_AT];
    let precision_of = |omega: &[f32]| omega[STATE_DIM..].to_vec();
    let (mut original, mut out) = (vec![0.0; GOAL_DIM], vec![0.0; GOAL_DIM]);
    let all = goals(true, true);
    all.original(&own, &mut original);
    let precisions: Vec<Vec<f32>> = (0..SUBTASKS)
        .map(|i| {
            let mut o = vec![0.0; GOAL_DIM];
            all.goal(i, own_final, &mut o);
            precision_of(&o)
        })
        .collect();
    let mut r = EnvRng::seed_from_u64(8);

    // Neither: the original goal.
    goals(false, false).relabelled(&own, Some(&source), &mut r, &mut out);
    assert_eq!(out, original);

    // Mean only: subtask 0 kept, s_f from the source state.
    let mut expected = vec![0.0; GOAL_DIM];
    all.goal(0, &source[..STATE_DIM], &mut expected);
    goals(true, false).relabelled(&own, Some(&source), &mut r, &mut out);
    assert_eq!(out, expected);

    // Covariance only: s_f kept, every subtask drawn over many relabels.
    let mut drawn = [false; SUBTASKS];
    for _ in 0..50 {
        goals(false, true).relabelled(&own, Some(&source), &mut r, &mut out);
        let i = precisions
            .iter()
            .position(|p| *p == precision_of(&out))
            .expect("a subtask's precision");
        drawn[i] = true;
        all.goal(i, own_final, &mut expected);
        assert_eq!(out, expected);
    }
    assert_eq!(drawn, [true; SUBTASKS]);

    // Fresh final states from the environment: in the square, different each time.
    let mut fresh = Vec::new();
    for _ in 0..3 {
        goals(true, false).relabelled(&own, None, &mut r, &mut out);
        fresh.push(out[..STATE_DIM].to_vec());
    }
    assert_ne!(fresh[0], fresh[1]);
}

#[test]
fn the_score_counts_objects_placed_and_bad_tasks_are_refused() {
    let mut e = env();
    let mut rng = EnvRng::seed_from_u64(6);
    let mut task = e.sample_hard_task(&mut rng);
    // Start with objects 0 and 2 already at their final places.
    for k in [0, 2] {
        task.start[2 * k] = task.goal[2 * k];
        task.start[2 * k + 1] = task.goal[2 * k + 1];
    }
    for k in [1, 3] {
        task.start[2 * k] = -task.goal[2 * k].signum() * 3.0;
        task.start[2 * k + 1] = -task.goal[2 * k + 1].signum() * 3.0;
    }
    e.reset(&task).unwrap();
    assert_eq!(e.score(), Some(2.0));
    assert_eq!(e.subtask_success(), vec![true, false, true, false]);
    assert!(!e.is_success());
    let short = Task {
        start: task.start.clone(),
        goal: task.goal[..STATE_DIM].to_vec(),
    };
    assert!(matches!(e.reset(&short), Err(EnvError::Shape { .. })));
    let mut odd = task.clone();
    odd.goal[STATE_DIM] = 0.5;
    assert!(matches!(e.reset(&odd), Err(EnvError::Invalid(_))));
}

#[test]
fn the_single_task_weighs_object_0_at_the_target_and_relabels_its_mean_to_states() {
    // The thesis' 4-object world and the DisCo authors' one-object world.
    for objects in [1, OBJECTS] {
        the_single_task_in_a_world_of(objects);
    }
}

fn the_single_task_in_a_world_of(objects: usize) {
    let config = DiscoConfig {
        task: config::DiscoTask::Single,
        ..DiscoConfig::default()
    };
    let mut e = DiscoFlatWorld::new(None, &config, objects).unwrap();
    let (n, goal_dim) = (state_dim(objects), goal_dim(objects));
    assert_eq!(e.spec().goal_dim, goal_dim);
    assert_eq!(e.spec().obs_dim, n);
    let mut rng = EnvRng::seed_from_u64(12);
    e.reset(&e.sample_task(&mut rng)).unwrap();
    assert_eq!(e.schedule, vec![0]);
    assert_eq!(e.desired_goal().len(), goal_dim);
    assert_eq!(e.achieved_goal().len(), goal_dim);
    let d = GoalDistribution::from_goal(n, e.desired_goal()).unwrap();
    for r in 0..n {
        for c in 0..n {
            let expected = (r == c && r < 2) as u8 as f64;
            assert!((d.precision[(r, c)] - expected).abs() < 1e-3, "[{r}, {c}]");
        }
    }
    for k in 0..2 {
        assert!((d.mean[k] - f64::from(flat_world::TARGET[k])).abs() < 0.01);
    }
    // The hard test is the same task; relabelling puts the mean at the source state.
    let g = DiscoGoals::fit(&config, objects).unwrap();
    let own = e.achieved_goal().to_vec();
    let mut out = vec![0.0; goal_dim];
    g.original(&own, &mut out);
    assert_eq!(out, e.desired_goal());
    let source: Vec<f32> = (0..goal_dim).map(|k| k as f32 * 0.1 - 3.0).collect();
    g.relabelled(&own, Some(&source), &mut EnvRng::seed_from_u64(0), &mut out);
    assert_eq!(&out[..n], &source[..n]);
    assert_eq!(&out[n..], &e.desired_goal()[n..]);
    // A fresh final state is one of this world's states.
    g.relabelled(&own, None, &mut EnvRng::seed_from_u64(1), &mut out);
    assert!(out[..n].iter().all(|v| v.abs() <= flat_world::HALF));
    // Score: object 0 within 1 of the target.
    let mut start = random_state_of(objects, &mut rng);
    start[..2].copy_from_slice(&[flat_world::TARGET[0] + 0.5, flat_world::TARGET[1]]);
    let mut goal = start.clone();
    goal.push(1.0);
    e.reset(&Task { start, goal }).unwrap();
    assert_eq!(e.score(), Some(1.0));
    assert!(e.is_success());
    assert!(e.subtask_success().is_empty());
}
