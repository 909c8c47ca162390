//! Whole-episode storage as a structure of arrays over a ring of `capacity` transitions.
//! Episodes occupy contiguous (modulo capacity) ranges; when space is needed the oldest
//! whole episodes are evicted, so a stored episode is never truncated.
//!
//! HER relabelling happens at sample time (RIS paper appendix B, "Experience relabelling": 20% own goal, 40% buffer, 40% future): each sampled transition keeps
//! its own goal, or takes the achieved goal of a transition drawn uniformly from the buffer,
//! or of a future transition j of its own episode with j uniform over [t, T-1] (0-based, so
//! j = t relabels with its own next state: immediate success). Reward and done are then
//! recomputed for the chosen goal with the environment's vectorised functions.

use crate::SumTree;
use config::HerFractions;
use envs::disco::DiscoGoals;
use envs::GoalReward;
use nets::{CheckpointError, Tensors};
use rand::Rng;
use std::collections::VecDeque;
use wire::layout::{BatchViewMut, EpisodeLayout, EpisodeView};

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum InsertError {
    #[error("episode of {len} transitions exceeds the replay capacity of {capacity}")]
    TooLong { len: usize, capacity: usize },
    #[error("episode shapes {got:?} differ from the buffer's {expected:?}")]
    Shape {
        got: EpisodeLayout,
        expected: EpisodeLayout,
    },
}

/// Why a run's buffer cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum BufferError {
    #[error("fitting DisCo's goals: {0}")]
    Disco(envs::EnvError),
    #[error(
        "replay.capacity = {capacity} transitions cannot hold one episode of the \
         environment's {steps} steps"
    )]
    EpisodeTooLong { capacity: usize, steps: usize },
    #[error(
        "replay.capacity = {capacity} transitions of {bytes_per_transition} bytes each need \
         {} GB, more than the {} GB of memory this process may use",
        gigabytes(*needed), gigabytes(*memory)
    )]
    TooLarge {
        capacity: usize,
        bytes_per_transition: usize,
        needed: u128,
        memory: u128,
    },
}

fn gigabytes(bytes: u128) -> String {
    format!("{:.1}", bytes as f64 / 1e9)
}

/// The memory this process may use, in bytes: the machine's (`MemTotal` of /proc/meminfo),
/// or less where its cgroup sets `memory.max` (a container's limit); `None` where neither
/// can be read.
fn memory_limit() -> Option<u128> {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|info| {
            let kib = info.lines().find_map(|l| l.strip_prefix("MemTotal:"))?;
            Some(kib.trim().strip_suffix("kB")?.trim().parse::<u128>().ok()? * 1024)
        });
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|v| v.trim().parse::<u128>().ok()); // "max": no limit
    match (total, cgroup) {
        (Some(t), Some(c)) => Some(t.min(c)),
        (t, c) => t.or(c),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeMeta {
    pub start: usize,
    pub len: usize,
    pub success: bool,
    pub sender_id: u64,
    pub incarnation: u64,
}

/// Checkpoint tensor of the stored episodes, oldest first: one u64 row of these per episode.
const EPISODES: &str = "episodes";
const EPISODE_FIELDS: [&str; 4] = ["len", "success", "sender_id", "incarnation"];

/// The episode rows of a checkpoint written before they were a tensor: metadata entries
/// `len:success:sender_id:incarnation`, `;`-separated.
fn legacy_episode_rows(text: &str) -> Result<Vec<u64>, CheckpointError> {
    let mut rows = Vec::new();
    for item in text.split(';').filter(|s| !s.is_empty()) {
        let fields: Option<Vec<u64>> = item.split(':').map(|v| v.parse().ok()).collect();
        match fields {
            Some(f) if f.len() == EPISODE_FIELDS.len() => rows.extend(f),
            _ => return Err(CheckpointError::Invalid(format!("episode entry `{item}`"))),
        }
    }
    Ok(rows)
}

/// Where an insert put its episode and what it evicted (physical slot ranges, modulo the
/// capacity), so that per-slot state kept elsewhere (Skew-Fit's weights) can follow.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Inserted {
    pub start: usize,
    pub len: usize,
    /// `(start, len)` of every evicted episode.
    pub evicted: Vec<(usize, usize)>,
}

/// How many goals of a batch came from each relabelling source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RelabelCounts {
    pub original: usize,
    pub buffer: usize,
    pub future: usize,
    pub skewed: usize,
}

/// Where a sampled transition's goal comes from.
#[derive(Clone, Copy)]
enum GoalSource {
    /// The episode's own.
    Original,
    /// The next state of a slot drawn from the whole buffer.
    Buffer(usize),
    /// The next state of this slot (a future state of the episode, or a Skew-Fit draw).
    Slot(usize),
}

pub struct EpisodeBuffer {
    capacity: usize,
    layout: EpisodeLayout,
    reward: GoalReward,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    achieved_next: Vec<f32>,
    /// The achieved goal of each slot's own state.
    achieved: Vec<f32>,
    desired: Vec<f32>,
    /// Transitions after this one in its episode (T - 1 - t).
    remaining: Vec<u32>,
    episodes: VecDeque<EpisodeMeta>,
    /// Physical index of the oldest stored transition.
    tail: usize,
    size: usize,
    inserted_transitions: u64,
    inserted_episodes: u64,
    success_sum: usize,
    /// Achieved goals of the sampled next states (scratch, reused across batches).
    sampled_achieved: Vec<f32>,
    /// DisCo's goals, rebuilt from each state's context instead of copied whole.
    disco: Option<DiscoGoals>,
    /// The done flag is the success (else never set): `replay.success_is_terminal`.
    success_is_terminal: bool,
}

impl EpisodeBuffer {
    /// `layout.len` is ignored: only the dimensions matter.
    pub fn new(capacity: usize, layout: EpisodeLayout, reward: GoalReward) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        let (o, g, a) = (
            layout.obs_dim as usize,
            layout.goal_dim as usize,
            layout.act_dim as usize,
        );
        Self {
            capacity,
            layout: EpisodeLayout { len: 0, ..layout },
            reward,
            obs: vec![0.0; capacity * o],
            next_obs: vec![0.0; capacity * o],
            action: vec![0.0; capacity * a],
            achieved_next: vec![0.0; capacity * g],
            achieved: vec![0.0; capacity * g],
            desired: vec![0.0; capacity * g],
            remaining: vec![0; capacity],
            episodes: VecDeque::new(),
            tail: 0,
            size: 0,
            inserted_transitions: 0,
            inserted_episodes: 0,
            success_sum: 0,
            sampled_achieved: Vec::new(),
            disco: None,
            success_is_terminal: true,
        }
    }

    /// Bytes a stored transition of `layout`'s dimensions occupies in the per-slot arrays:
    /// its state, next state, action, the achieved goals of both (DisCo's context included),
    /// the desired goal, and the count of transitions after it. Per-episode records and
    /// Skew-Fit's weights are not counted.
    pub fn bytes_per_transition(layout: &EpisodeLayout) -> usize {
        let (o, g, a) = (
            layout.obs_dim as usize,
            layout.goal_dim as usize,
            layout.act_dim as usize,
        );
        (2 * o + a + 3 * g) * std::mem::size_of::<f32>() + std::mem::size_of::<u32>()
    }

    /// The buffer a run's config describes for its environment's `spec`: its capacity
    /// (room for one whole episode, and no more memory than the machine has), DisCo's goal
    /// rebuilder where the environment has DisCo goals, and whether success is terminal.
    pub fn for_run(
        config: &config::ExperimentConfig,
        spec: &envs::EnvSpec,
        reward: GoalReward,
    ) -> Result<Self, BufferError> {
        let rc = &config.replay;
        if spec.max_episode_steps > rc.capacity {
            return Err(BufferError::EpisodeTooLong {
                capacity: rc.capacity,
                steps: spec.max_episode_steps,
            });
        }
        let layout = spec.episode_layout(0);
        let bytes_per_transition = Self::bytes_per_transition(&layout);
        let needed = rc.capacity as u128 * bytes_per_transition as u128;
        if let Some(memory) = memory_limit().filter(|&m| needed > m) {
            return Err(BufferError::TooLarge {
                capacity: rc.capacity,
                bytes_per_transition,
                needed,
                memory,
            });
        }
        let disco = envs::disco::goals_for(&config.env).map_err(BufferError::Disco)?;
        let mut buffer = Self::new(rc.capacity, layout, reward).with_disco(disco);
        buffer.success_is_terminal = rc.success_is_terminal;
        Ok(buffer)
    }

    /// Goals are DisCo's distributions: a sampled transition's goal is rebuilt from its
    /// state's context (unrelabelled) or relabelled as [`DiscoGoals::relabelled`] says, the
    /// `buffer` share drawing the final state fresh from the environment.
    pub fn with_disco(mut self, goals: Option<DiscoGoals>) -> Self {
        self.disco = goals;
        self
    }

    pub fn len(&self) -> usize {
        self.size
    }

    pub fn is_empty(&self) -> bool {
        self.size == 0
    }

    pub fn episodes(&self) -> impl Iterator<Item = &EpisodeMeta> {
        self.episodes.iter()
    }

    pub fn stored_episodes(&self) -> usize {
        self.episodes.len()
    }

    pub fn inserted_transitions(&self) -> u64 {
        self.inserted_transitions
    }

    pub fn inserted_episodes(&self) -> u64 {
        self.inserted_episodes
    }

    /// Success rate of the newest `n` stored episodes w.r.t. their own goal.
    pub fn recent_success(&self, n: usize) -> f32 {
        let take = n.min(self.episodes.len());
        if take == 0 {
            return 0.0;
        }
        let s = self
            .episodes
            .iter()
            .rev()
            .take(take)
            .filter(|e| e.success)
            .count();
        s as f32 / take as f32
    }

    /// Stores a validated episode whole, evicting the oldest episodes as needed.
    pub fn insert(
        &mut self,
        layout: EpisodeLayout,
        ep: &EpisodeView,
        sender_id: u64,
        incarnation: u64,
    ) -> Result<Inserted, InsertError> {
        if (EpisodeLayout { len: 0, ..layout }) != self.layout {
            return Err(InsertError::Shape {
                got: layout,
                expected: self.layout,
            });
        }
        let t_len = layout.len as usize;
        if t_len > self.capacity {
            return Err(InsertError::TooLong {
                len: t_len,
                capacity: self.capacity,
            });
        }
        let mut evicted = Vec::new();
        while self.capacity - self.size < t_len {
            let old = self
                .episodes
                .pop_front()
                .expect("size > 0 implies an episode");
            evicted.push((old.start, old.len));
            self.tail = (self.tail + old.len) % self.capacity;
            self.size -= old.len;
            self.success_sum -= old.success as usize;
        }
        let (o, g, a) = (
            self.layout.obs_dim as usize,
            self.layout.goal_dim as usize,
            self.layout.act_dim as usize,
        );
        let start = (self.tail + self.size) % self.capacity;
        for t in 0..t_len {
            let i = (start + t) % self.capacity;
            self.obs[i * o..(i + 1) * o].copy_from_slice(&ep.observations[t * o..(t + 1) * o]);
            self.next_obs[i * o..(i + 1) * o]
                .copy_from_slice(&ep.observations[(t + 1) * o..(t + 2) * o]);
            self.action[i * a..(i + 1) * a].copy_from_slice(&ep.actions[t * a..(t + 1) * a]);
            self.achieved_next[i * g..(i + 1) * g]
                .copy_from_slice(&ep.achieved_goals[(t + 1) * g..(t + 2) * g]);
            self.achieved[i * g..(i + 1) * g]
                .copy_from_slice(&ep.achieved_goals[t * g..(t + 1) * g]);
            self.desired[i * g..(i + 1) * g].copy_from_slice(ep.desired_goal);
            self.remaining[i] = (t_len - 1 - t) as u32;
        }
        let last = &ep.achieved_goals[t_len * g..(t_len + 1) * g];
        let success = self.reward.distance(last, ep.desired_goal) < self.reward.success_radius;
        self.episodes.push_back(EpisodeMeta {
            start,
            len: t_len,
            success,
            sender_id,
            incarnation,
        });
        self.size += t_len;
        self.success_sum += success as usize;
        self.inserted_transitions += t_len as u64;
        self.inserted_episodes += 1;
        Ok(Inserted {
            start,
            len: t_len,
            evicted,
        })
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn goal_dim(&self) -> usize {
        self.layout.goal_dim as usize
    }

    /// Whether physical slot `slot` holds a stored transition.
    pub fn is_stored(&self, slot: usize) -> bool {
        (slot + self.capacity - self.tail) % self.capacity < self.size
    }

    /// The achieved goal of each slot's next state (`capacity` rows of `goal_dim`, by
    /// physical slot; only stored slots hold data): the states Skew-Fit models.
    pub fn achieved_rows(&self) -> &[f32] {
        &self.achieved_next
    }

    /// Entropy (nats) of the stored achieved goals' first two coordinates on a grid of
    /// `cell`-sized squares over `bounds`: how much of the space the data covers.
    pub fn coverage_entropy(&self, bounds: &[(f32, f32)], cell: f32) -> f64 {
        let g = self.goal_dim();
        let points = (0..self.size).map(|logical| {
            let i = self.physical(logical);
            (self.achieved_next[i * g], self.achieved_next[i * g + 1])
        });
        envs::grid_entropy(points, bounds, cell)
    }

    /// Everything stored, oldest first, as checkpoint tensors: the transition arrays, the
    /// episodes (u64 rows of [`EPISODE_FIELDS`]) and the insert counters.
    pub fn export(&self, out: &mut Tensors) {
        let (o, g, a) = (
            self.layout.obs_dim as usize,
            self.layout.goal_dim as usize,
            self.layout.act_dim as usize,
        );
        let gather = |data: &[f32], width: usize| -> Vec<f32> {
            let mut v = Vec::with_capacity(self.size * width);
            for logical in 0..self.size {
                let i = self.physical(logical);
                v.extend_from_slice(&data[i * width..(i + 1) * width]);
            }
            v
        };
        let n = self.size;
        out.insert("obs".into(), vec![n, o], gather(&self.obs, o));
        out.insert("next_obs".into(), vec![n, o], gather(&self.next_obs, o));
        out.insert("action".into(), vec![n, a], gather(&self.action, a));
        out.insert(
            "achieved_next".into(),
            vec![n, g],
            gather(&self.achieved_next, g),
        );
        out.insert("achieved".into(), vec![n, g], gather(&self.achieved, g));
        out.insert("desired".into(), vec![n, g], gather(&self.desired, g));
        let episodes: Vec<u64> = (self.episodes.iter())
            .flat_map(|e| [e.len as u64, e.success as u64, e.sender_id, e.incarnation])
            .collect();
        let rows = vec![self.episodes.len(), EPISODE_FIELDS.len()];
        out.insert_u64(EPISODES.into(), rows, episodes);
        out.metadata.insert(
            "inserted_transitions".into(),
            self.inserted_transitions.to_string(),
        );
        out.metadata.insert(
            "inserted_episodes".into(),
            self.inserted_episodes.to_string(),
        );
    }

    /// Replaces the contents with what [`Self::export`] wrote (same shapes; at most the
    /// capacity). Nothing changes when the checkpoint does not fit.
    pub fn import(&mut self, t: &Tensors) -> Result<(), CheckpointError> {
        let meta = |key: &str| {
            t.metadata
                .get(key)
                .ok_or_else(|| CheckpointError::Missing(key.to_string()))
        };
        let bad = |what: String| CheckpointError::Invalid(what);
        let legacy;
        let rows = match t.metadata.get(EPISODES) {
            Some(text) if !t.contains(EPISODES) => {
                legacy = legacy_episode_rows(text)?;
                &legacy[..]
            }
            _ => t.u64_rows(EPISODES, EPISODE_FIELDS.len())?,
        };
        let mut episodes = VecDeque::new();
        let mut start = 0usize;
        for (i, row) in rows.chunks_exact(EPISODE_FIELDS.len()).enumerate() {
            let &[len, success, sender_id, incarnation] = row else {
                unreachable!("chunks of EPISODE_FIELDS.len()")
            };
            let len = usize::try_from(len).unwrap_or(usize::MAX);
            if len == 0 || success > 1 {
                return Err(bad(format!(
                    "episode {i} ({} = {row:?}): a length of 0 or a success that is not 0 or 1",
                    EPISODE_FIELDS.join(", ")
                )));
            }
            episodes.push_back(EpisodeMeta {
                start,
                len,
                success: success == 1,
                sender_id,
                incarnation,
            });
            start = start
                .checked_add(len)
                .filter(|&s| s <= self.capacity)
                .ok_or_else(|| {
                    bad(format!(
                    "its episodes hold more transitions than replay.capacity = {}: resume with \
                     the capacity it was written with (or larger)",
                    self.capacity
                ))
                })?;
        }
        let n = start;
        let (o, g, a) = (
            self.layout.obs_dim as usize,
            self.layout.goal_dim as usize,
            self.layout.act_dim as usize,
        );
        let arrays = [
            (t.get("obs", &[n, o])?, o),
            (t.get("next_obs", &[n, o])?, o),
            (t.get("action", &[n, a])?, a),
            (t.get("achieved_next", &[n, g])?, g),
            (t.get("achieved", &[n, g])?, g),
            (t.get("desired", &[n, g])?, g),
        ];
        let counter = |key: &str| -> Result<u64, CheckpointError> {
            meta(key)?
                .parse()
                .map_err(|_| bad(format!("`{key}` is not a count")))
        };
        let (inserted_transitions, inserted_episodes) = (
            counter("inserted_transitions")?,
            counter("inserted_episodes")?,
        );
        if inserted_transitions < n as u64 || inserted_episodes < episodes.len() as u64 {
            return Err(bad("insert counters below what is stored".into()));
        }
        for ((src, width), dst) in arrays.into_iter().zip([
            &mut self.obs,
            &mut self.next_obs,
            &mut self.action,
            &mut self.achieved_next,
            &mut self.achieved,
            &mut self.desired,
        ]) {
            dst[..n * width].copy_from_slice(src);
        }
        for e in &episodes {
            for t in 0..e.len {
                self.remaining[e.start + t] = (e.len - 1 - t) as u32;
            }
        }
        self.success_sum = episodes.iter().filter(|e| e.success).count();
        self.episodes = episodes;
        (self.tail, self.size) = (0, n);
        self.inserted_transitions = inserted_transitions;
        self.inserted_episodes = inserted_episodes;
        Ok(())
    }

    /// A stored slot drawn uniformly.
    pub fn random_slot(&self, rng: &mut impl Rng) -> usize {
        self.physical(rng.random_range(0..self.size))
    }

    fn physical(&self, logical: usize) -> usize {
        (self.tail + logical) % self.capacity
    }

    /// Fills `out` with a relabelled batch (its length decides the batch size). `skewed`
    /// weighs the physical slots for the `her.skewed` goals (Skew-Fit's p_skewed); without
    /// it, or while all its weights are 0, those goals come from the whole buffer uniformly.
    /// When `out` has room for horizons (TDM), each transition gets tau ~ U{0..=max_horizon}
    /// (thesis appendix D.1.1.1); when it has room for achieved goals, those of s' and s.
    pub fn sample(
        &mut self,
        her: &HerFractions,
        max_horizon: u32,
        rng: &mut impl Rng,
        out: BatchViewMut,
        skewed: Option<&SumTree>,
    ) -> RelabelCounts {
        assert!(!self.is_empty(), "sampling from an empty buffer");
        let (o, g, a) = (
            self.layout.obs_dim as usize,
            self.layout.goal_dim as usize,
            self.layout.act_dim as usize,
        );
        let b = out.reward.len();
        let mut counts = RelabelCounts::default();
        self.sampled_achieved.resize(b * g, 0.0);
        let buffer_threshold = her.original + her.buffer;
        let future_threshold = buffer_threshold + her.future;
        for k in 0..b {
            let i = self.physical(rng.random_range(0..self.size));
            out.obs[k * o..(k + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            if !out.achieved.is_empty() {
                out.achieved[k * g..(k + 1) * g]
                    .copy_from_slice(&self.achieved[i * g..(i + 1) * g]);
            }
            out.next_obs[k * o..(k + 1) * o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.action[k * a..(k + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
            self.sampled_achieved[k * g..(k + 1) * g]
                .copy_from_slice(&self.achieved_next[i * g..(i + 1) * g]);
            let u: f32 = rng.random();
            let source = if u < her.original {
                counts.original += 1;
                GoalSource::Original
            } else if u < buffer_threshold {
                counts.buffer += 1;
                GoalSource::Buffer(self.physical(rng.random_range(0..self.size)))
            } else if her.skewed == 0.0 || u < future_threshold {
                counts.future += 1;
                let j = (i + rng.random_range(0..=self.remaining[i] as usize)) % self.capacity;
                GoalSource::Slot(j)
            } else {
                counts.skewed += 1;
                let j = skewed
                    .and_then(|tree| tree.sample(rng))
                    .unwrap_or_else(|| self.physical(rng.random_range(0..self.size)));
                GoalSource::Slot(j)
            };
            let out_goal = &mut out.goal[k * g..(k + 1) * g];
            let own = &self.achieved[i * g..(i + 1) * g];
            let slot = |j: usize| &self.achieved_next[j * g..(j + 1) * g];
            match (&self.disco, source) {
                (None, GoalSource::Original) => {
                    out_goal.copy_from_slice(&self.desired[i * g..(i + 1) * g])
                }
                (None, GoalSource::Buffer(j) | GoalSource::Slot(j)) => {
                    out_goal.copy_from_slice(slot(j))
                }
                (Some(d), GoalSource::Original) => d.original(own, out_goal),
                (Some(d), GoalSource::Buffer(_)) => d.relabelled(own, None, rng, out_goal),
                (Some(d), GoalSource::Slot(j)) => d.relabelled(own, Some(slot(j)), rng, out_goal),
            }
        }
        // Recompute reward and done for the relabelled goals: done = success of s' w.r.t. g
        // (or never).
        self.reward
            .compute_reward(&self.sampled_achieved, out.goal, out.reward);
        if self.success_is_terminal {
            self.reward
                .is_success(&self.sampled_achieved, out.goal, out.done);
        } else {
            out.done.fill(0.0);
        }
        self.sample_states(rng, out.subgoals);
        for tau in out.horizon.iter_mut() {
            *tau = rng.random_range(0..=max_horizon) as f32;
        }
        if !out.next_achieved.is_empty() {
            out.next_achieved.copy_from_slice(&self.sampled_achieved);
        }
        counts
    }

    /// Fills `out` (rows of `obs_dim`) with full states drawn uniformly from the buffer:
    /// the subgoal candidates of RIS's high-level policy.
    pub fn sample_states(&self, rng: &mut impl Rng, out: &mut [f32]) {
        let o = self.layout.obs_dim as usize;
        for row in out.chunks_exact_mut(o) {
            let i = self.physical(rng.random_range(0..self.size));
            row.copy_from_slice(&self.obs[i * o..(i + 1) * o]);
        }
    }
}

#[cfg(test)]
mod tests;
