//! Skew-Fit in the replay server: the goal distribution p_skewed over the stored states
//! (thesis §3.2.2, "Variance Reduction", and appendix C.2.3.4), kept as one weight per physical slot of the
//! [`EpisodeBuffer`] in a [`SumTree`].
//!
//! Work is cut into small units that the server's loop runs between its other duties
//! ([`SkewFit::work`]: one VAE batch, or one chunk of a refresh), so that neither training
//! nor a full refresh ever stalls inserts or batches for longer than one unit (a few ms).
//!
//! - **Schedule**: a round starts every `warmup_every` inserted transitions while fewer
//!   than `warmup_steps` were inserted, then every `every`; it trains `warmup_batches`
//!   (resp. `batches`) VAE batches drawn from the current p_skewed, then refreshes.
//!   During the warm-up the weights use alpha = 0 (uniform: plain MLE, the thesis' warm-up,
//!   because early density estimates are noise); so the first round after it still trains
//!   on uniform weights, and skews from its refresh on.
//! - **Refresh**: the freshly trained VAE estimates log q of every stored slot, chunk by
//!   chunk, while the old weights (in the tree) keep serving; slots inserted during
//!   the refresh are re-estimated at its end; then the new model is published as the next
//!   version, every stored slot's weight is rebuilt from its new log q and tagged with it.
//! - **Between refreshes**, an inserted state gets its log q from the published model on
//!   insert (tagged with that version) and a weight against the last refresh's reference
//!   (see [`crate::density`]); an evicted slot's weight becomes 0.

use crate::buffer::{EpisodeBuffer, Inserted};
use crate::density::{skew_weight, weight_reference, DensityModel, Model};
use crate::sum_tree::SumTree;
use config::{SkewFitConfig, SkewFitGoals};
use rand::Rng;
use std::time::Instant;

enum Phase {
    Idle,
    Training {
        left: u32,
        steps: u32,
        loss_sum: f64,
        started: Instant,
    },
    Refreshing {
        /// The round's training figures, completed when the refresh ends.
        round: Round,
        /// Next physical slot to estimate.
        cursor: usize,
        /// Episodes inserted since the refresh began: re-estimated at its end.
        inserted: Vec<(usize, usize)>,
        started: Instant,
    },
}

/// What a finished round did (for logs and metrics).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Round {
    pub version: u64,
    /// Mean VAE loss over the round's batches.
    pub loss: f32,
    pub batches: u32,
    /// The exponent of the new weights (0 during the warm-up).
    pub alpha: f32,
    pub train_seconds: f32,
    pub refresh_seconds: f32,
    pub stored: usize,
    /// Kish's effective sample size of the new weights, (sum w)^2 / sum w^2: the number of
    /// stored states p_skewed effectively draws from (`stored` when uniform, 1 when one
    /// state takes all the mass).
    pub effective_states: f64,
}

pub struct SkewFit {
    config: SkewFitConfig,
    model: DensityModel,
    /// log q per physical slot, from the model version in `slot_version` (0: none yet);
    /// during a refresh, the slots it has passed hold the next version's estimates.
    log_q: Vec<f32>,
    slot_version: Vec<u64>,
    tree: SumTree,
    /// Exponent and reference of the current weights.
    alpha: f32,
    reference: f32,
    next_round_at: u64,
    phase: Phase,
    last_round: Option<Round>,
    rows: Vec<f32>,
    slots: Vec<usize>,
    estimates: Vec<f32>,
}

impl SkewFit {
    /// `bounds` are the goal space's per-coordinate bounds; `capacity` the buffer's.
    pub fn new(
        config: &SkewFitConfig,
        bounds: &[(f32, f32)],
        capacity: usize,
        rng: &mut impl Rng,
    ) -> Self {
        Self {
            config: config.clone(),
            model: DensityModel::new(config, bounds, rng),
            log_q: vec![0.0; capacity],
            slot_version: vec![0; capacity],
            tree: SumTree::new(capacity),
            alpha: 0.0,
            reference: 0.0,
            next_round_at: config.warmup_every.min(config.every),
            phase: Phase::Idle,
            last_round: None,
            rows: Vec::new(),
            slots: Vec::new(),
            estimates: Vec::new(),
        }
    }

    /// The published model's version: 0 until the first round ends.
    pub fn version(&self) -> u64 {
        self.model.version()
    }

    pub fn last_round(&self) -> Option<Round> {
        self.last_round
    }

    /// p_skewed over physical slots, once a model exists.
    pub fn sampler(&self) -> Option<&SumTree> {
        (self.version() > 0 && self.tree.total() > 0.0).then_some(&self.tree)
    }

    /// The model version a slot's weight comes from (0: estimated before any model).
    pub fn slot_version(&self, slot: usize) -> u64 {
        self.slot_version[slot]
    }

    /// A slot's unnormalised weight.
    pub fn weight(&self, slot: usize) -> f64 {
        self.tree.get(slot)
    }

    /// The density model, the weights' exponent and reference, and the schedule, for a
    /// checkpoint (the weights themselves are estimated again on restore).
    pub fn export(&self, out: &mut nets::Tensors) {
        self.model.export(out);
        for (key, value) in [
            ("skew_fit.alpha", self.alpha.to_string()),
            ("skew_fit.reference", self.reference.to_string()),
            ("skew_fit.next_round_at", self.next_round_at.to_string()),
        ] {
            out.metadata.insert(key.into(), value);
        }
    }

    /// Restores what [`Self::export`] wrote and re-estimates the weights of every state of
    /// `buffer` with the restored model (a round in progress at the checkpoint is lost).
    pub fn import(
        &mut self,
        t: &nets::Tensors,
        buffer: &EpisodeBuffer,
        rng: &mut impl Rng,
    ) -> Result<(), nets::CheckpointError> {
        let get = |key: &str| {
            t.metadata
                .get(key)
                .ok_or_else(|| nets::CheckpointError::Missing(key.into()))
        };
        let bad = |key: &str| nets::CheckpointError::Invalid(format!("`{key}`"));
        let alpha: f32 = get("skew_fit.alpha")?
            .parse()
            .map_err(|_| bad("skew_fit.alpha"))?;
        let reference: f32 = get("skew_fit.reference")?
            .parse()
            .map_err(|_| bad("skew_fit.reference"))?;
        let next: u64 = get("skew_fit.next_round_at")?
            .parse()
            .map_err(|_| bad("skew_fit.next_round_at"))?;
        if !(alpha.is_finite() && reference.is_finite()) {
            return Err(bad("skew_fit.alpha / skew_fit.reference"));
        }
        self.model.import(t)?;
        (self.alpha, self.reference, self.next_round_at) = (alpha, reference, next);
        self.phase = Phase::Idle;
        let all = Inserted {
            start: 0,
            len: buffer.len(),
            evicted: Vec::new(),
        };
        self.on_insert(buffer, &all, rng);
        Ok(())
    }

    /// Keeps the weights in step with an insert into `buffer`.
    pub fn on_insert(&mut self, buffer: &EpisodeBuffer, inserted: &Inserted, rng: &mut impl Rng) {
        let cap = buffer.capacity();
        for &(start, len) in &inserted.evicted {
            for slot in (start..start + len).map(|i| i % cap) {
                if !buffer.is_stored(slot) {
                    self.tree.set(slot, 0.0);
                    self.slot_version[slot] = 0;
                }
            }
        }
        let slots = (inserted.start..inserted.start + inserted.len).map(|i| i % cap);
        self.slots.clear();
        self.slots.extend(slots);
        let model = (self.version() > 0).then_some(Model::Published);
        self.estimate_slots(buffer, model, rng);
        let version = self.version();
        for (&slot, &l) in self.slots.iter().zip(&self.estimates) {
            self.log_q[slot] = l;
            self.slot_version[slot] = version;
            self.tree
                .set(slot, skew_weight(l, self.alpha, self.reference));
        }
        if let Phase::Refreshing { inserted: seen, .. } = &mut self.phase {
            seen.push((inserted.start, inserted.len));
        }
    }

    /// log q of the slots in `self.slots` into `self.estimates` (0 without a model).
    fn estimate_slots(&mut self, buffer: &EpisodeBuffer, model: Option<Model>, rng: &mut impl Rng) {
        let g = buffer.goal_dim();
        let rows = buffer.achieved_rows();
        self.estimates.clear();
        self.estimates.resize(self.slots.len(), 0.0);
        let Some(model) = model else { return };
        let chunk = self.model.chunk();
        for (slots, out) in self
            .slots
            .chunks(chunk)
            .zip(self.estimates.chunks_mut(chunk))
        {
            self.rows.clear();
            for &s in slots {
                self.rows.extend_from_slice(&rows[s * g..(s + 1) * g]);
            }
            self.model.log_likelihood(model, &self.rows, rng, out);
        }
    }

    /// Runs one unit of pending work (a VAE batch or a refresh chunk); returns whether there
    /// was any, and the round when this unit finished one.
    pub fn work(&mut self, buffer: &EpisodeBuffer, rng: &mut impl Rng) -> (bool, Option<Round>) {
        let inserted = buffer.inserted_transitions();
        match &mut self.phase {
            Phase::Idle => {
                if buffer.is_empty() || inserted < self.next_round_at {
                    return (false, None);
                }
                let warm = inserted < self.config.warmup_steps;
                let (every, batches) = if warm {
                    (self.config.warmup_every, self.config.warmup_batches)
                } else {
                    (self.config.every, self.config.batches)
                };
                self.next_round_at = inserted + every;
                self.phase = Phase::Training {
                    left: batches,
                    steps: 0,
                    loss_sum: 0.0,
                    started: Instant::now(),
                };
                (true, None)
            }
            Phase::Training {
                left,
                steps,
                loss_sum,
                started,
            } => {
                let g = buffer.goal_dim();
                let rows = buffer.achieved_rows();
                let tree = (self.tree.total() > 0.0).then_some(&self.tree);
                let loss = self.model.train_step(
                    |rng, row| {
                        let slot = tree
                            .and_then(|t| t.sample(rng))
                            .unwrap_or_else(|| buffer.random_slot(rng));
                        row.copy_from_slice(&rows[slot * g..(slot + 1) * g]);
                    },
                    rng,
                );
                *loss_sum += loss.loss as f64;
                *steps += 1;
                *left -= 1;
                if *left == 0 {
                    let round = Round {
                        version: self.model.version() + 1,
                        loss: (*loss_sum / *steps as f64) as f32,
                        batches: *steps,
                        alpha: 0.0,
                        train_seconds: started.elapsed().as_secs_f32(),
                        refresh_seconds: 0.0,
                        stored: 0,
                        effective_states: 0.0,
                    };
                    self.phase = Phase::Refreshing {
                        round,
                        cursor: 0,
                        inserted: Vec::new(),
                        started: Instant::now(),
                    };
                }
                (true, None)
            }
            Phase::Refreshing { cursor, .. } => {
                let cap = buffer.capacity();
                self.slots.clear();
                let mut next = *cursor;
                while next < cap && self.slots.len() < self.model.chunk() {
                    if buffer.is_stored(next) {
                        self.slots.push(next);
                    }
                    next += 1;
                }
                *cursor = next;
                let done = next == cap;
                self.estimate_slots(buffer, Some(Model::Trained), rng);
                for (&slot, &l) in self.slots.iter().zip(&self.estimates) {
                    self.log_q[slot] = l;
                }
                if !done {
                    return (true, None);
                }
                (true, Some(self.finish_refresh(buffer, rng)))
            }
        }
    }

    fn finish_refresh(&mut self, buffer: &EpisodeBuffer, rng: &mut impl Rng) -> Round {
        let Phase::Refreshing {
            round,
            inserted,
            started,
            ..
        } = std::mem::replace(&mut self.phase, Phase::Idle)
        else {
            unreachable!("finish_refresh outside a refresh")
        };
        let cap = buffer.capacity();
        self.slots.clear();
        for (start, len) in inserted {
            self.slots.extend((start..start + len).map(|i| i % cap));
        }
        self.slots.retain(|&s| buffer.is_stored(s));
        self.estimate_slots(buffer, Some(Model::Trained), rng);
        for (&slot, &l) in self.slots.iter().zip(&self.estimates) {
            self.log_q[slot] = l;
        }
        self.model.publish();
        let version = self.model.version();
        self.alpha = if buffer.inserted_transitions() >= self.config.warmup_steps {
            self.config.alpha
        } else {
            0.0
        };
        let stored = |s: &usize| buffer.is_stored(*s);
        self.reference =
            weight_reference((0..cap).filter(stored).map(|s| self.log_q[s]), self.alpha);
        let (log_q, alpha, reference) = (&self.log_q, self.alpha, self.reference);
        self.tree.rebuild((0..cap).map(|s| {
            if buffer.is_stored(s) {
                skew_weight(log_q[s], alpha, reference)
            } else {
                0.0
            }
        }));
        let (mut sum, mut sum_sq) = (0.0f64, 0.0f64);
        for (s, v) in self.slot_version.iter_mut().enumerate() {
            *v = if buffer.is_stored(s) { version } else { 0 };
            let w = self.tree.get(s);
            sum += w;
            sum_sq += w * w;
        }
        let round = Round {
            alpha: self.alpha,
            refresh_seconds: started.elapsed().as_secs_f32(),
            stored: buffer.len(),
            effective_states: if sum_sq > 0.0 {
                sum * sum / sum_sq
            } else {
                0.0
            },
            ..round
        };
        self.last_round = Some(round);
        round
    }

    /// `count` exploration goals (rows of the goal space), or `None` before the first model.
    pub fn goals(
        &self,
        count: usize,
        buffer: &EpisodeBuffer,
        rng: &mut impl Rng,
    ) -> Option<Vec<f32>> {
        let tree = self.sampler()?;
        Some(match self.config.goals {
            SkewFitGoals::Vae => self.model.sample_goals(count, rng),
            SkewFitGoals::Skewed => {
                let g = buffer.goal_dim();
                let rows = buffer.achieved_rows();
                (0..count)
                    .flat_map(|_| {
                        let s = tree.sample(rng).expect("a positive total");
                        rows[s * g..(s + 1) * g].iter().copied()
                    })
                    .collect()
            }
        })
    }
}

#[cfg(test)]
mod tests;
