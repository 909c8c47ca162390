//! Twin critics Q1, Q2 with Polyak targets (Fujimoto et al. 2018), shared by SAC and RIS:
//! forward passes that take the minimum of the pair, the regression step onto a target, and
//! the gradient of min_i Q_i with respect to the action.

use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, polyak, Adam, Mlp, MlpWorkspace, TanhGaussian};
use rand::Rng;
use wire::layout::BatchView;

/// Whether the Bellman target subtracts the next action's entropy bonus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EntropyTerm {
    /// SAC: min_i Qtarg_i(s', a', g) - alpha log pi(a' | s', g).
    Soft(f32),
    /// RIS (paper Eq. 7): min_i Qtarg_i(s', a', g) alone; its policy regularisation is the
    /// KL to the subgoal prior, in the actor loss only.
    None,
}

/// Sizes of the (s, a, g) inputs of the critics.
#[derive(Debug, Clone, Copy)]
pub struct Dims {
    pub obs: usize,
    pub act: usize,
    pub goal: usize,
}

#[derive(Clone)]
pub struct TwinCritic {
    pub nets: [Mlp; 2],
    pub targets: [Mlp; 2],
    opts: [Adam; 2],
    grads: [Vec<f32>; 2],
    dims: Dims,
}

/// Buffers of one batch size (a pair of workspaces and the gradient scratch).
pub struct TwinWorkspace {
    ws: [MlpWorkspace; 2],
    /// Whether the two critics run as two tasks of the thread team, one critic per thread
    /// (each workspace then single-threaded), rather than each splitting its columns.
    paired: bool,
    /// d loss / d Q_i per column, one row per critic.
    d_q: [DMatrix<f32>; 2],
    /// The columns where critic i is the smaller (ties: critic 0).
    smaller: [Vec<usize>; 2],
    /// Each thread's input gradients of its columns, side by side (paired critics).
    compact: [Vec<f32>; 2],
    /// After [`TwinCritic::min_q_action_grad`]: the gradient w.r.t. the actions (`A x B`).
    pub d_action: DMatrix<f32>,
    /// After [`TwinCritic::min_input_grad`]: the gradient w.r.t. the whole input
    /// `[s; a; g]` (`(obs + act + goal) x B`).
    pub d_input: DMatrix<f32>,
}

impl TwinWorkspace {
    pub fn batch(&self) -> usize {
        self.d_q[0].ncols()
    }
}

/// Calls `f(i, &mut items[i])` for both critics: as two tasks of the thread team when
/// `paired`, else one after the other.
fn for_both<T: Send>(paired: bool, items: &mut [T; 2], f: impl Fn(usize, &mut T) + Sync) {
    if paired {
        nets::parallel::for_each_mut(items, f);
    } else {
        for (i, item) in items.iter_mut().enumerate() {
            f(i, item);
        }
    }
}

/// The columns of each critic (`smaller[i]`, together every column once) cut into two
/// halves of the same size (the first takes the odd one): critic 0's columns, then critic
/// 1's, cut in the middle. `[thread][critic]`.
fn halves(smaller: &[Vec<usize>; 2]) -> [[&[usize]; 2]; 2] {
    let half = (smaller[0].len() + smaller[1].len()).div_ceil(2);
    let first0 = smaller[0].len().min(half);
    let (a0, b0) = smaller[0].split_at(first0);
    let (a1, b1) = smaller[1].split_at(half - first0);
    [[a0, a1], [b0, b1]]
}

impl TwinCritic {
    /// Two critics of `sizes` (`[obs + act + goal, hidden..., 1]`), targets equal to them.
    pub fn new(sizes: &[usize], dims: Dims, lr: f32, rng: &mut impl Rng) -> Self {
        assert_eq!(
            sizes[0],
            dims.obs + dims.act + dims.goal,
            "critic input size"
        );
        let nets = [Mlp::new(sizes, rng), Mlp::new(sizes, rng)];
        let n = nets[0].params.len();
        Self {
            targets: nets.clone(),
            opts: [Adam::new(n, lr), Adam::new(n, lr)],
            grads: [vec![0.0; n], vec![0.0; n]],
            nets,
            dims,
        }
    }

    /// Buffers of one batch size, for every pass. With [`nets::parallel::threads`] at 2
    /// the two critics run side by side, one thread each on all the columns (no gradient
    /// reduction, half the fork-joins, products twice as wide as split columns); with
    /// another count each critic splits its columns over the threads (the team does not
    /// nest, so pairing would leave threads beyond two idle).
    pub fn workspace(&self, batch: usize) -> TwinWorkspace {
        let (paired, threads) = Self::thread_use();
        let ws = [
            self.nets[0].workspace_with_threads(batch, threads),
            self.nets[1].workspace_with_threads(batch, threads),
        ];
        self.twin_workspace(ws, paired, self.nets[0].inputs())
    }

    /// Buffers for forward passes only ([`Self::target_min`], [`Self::online_min`]).
    pub fn forward_workspace(&self, batch: usize) -> TwinWorkspace {
        let (paired, threads) = Self::thread_use();
        let ws = [
            self.nets[0].forward_workspace_with_threads(batch, threads),
            self.nets[1].forward_workspace_with_threads(batch, threads),
        ];
        self.twin_workspace(ws, paired, 0)
    }

    /// (whether the critics run side by side, threads per critic) for workspaces made now.
    fn thread_use() -> (bool, usize) {
        match nets::parallel::threads() {
            2 => (true, 1),
            t => (false, t),
        }
    }

    /// Wraps the two critics' workspaces; `input_rows` sizes `d_input` (0 when unused).
    fn twin_workspace(
        &self,
        ws: [MlpWorkspace; 2],
        paired: bool,
        input_rows: usize,
    ) -> TwinWorkspace {
        let batch = ws[0].batch();
        let input_cols = if input_rows == 0 { 0 } else { batch };
        TwinWorkspace {
            ws,
            paired,
            d_q: [DMatrix::zeros(1, batch), DMatrix::zeros(1, batch)],
            smaller: [Vec::with_capacity(batch), Vec::with_capacity(batch)],
            compact: [vec![0.0; input_rows * batch], vec![0.0; input_rows * batch]],
            d_action: DMatrix::zeros(self.dims.act, batch),
            d_input: DMatrix::zeros(input_rows, input_cols),
        }
    }

    fn forward_pair(
        &self,
        targets: bool,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
    ) {
        let d = self.dims;
        let nets = if targets { &self.targets } else { &self.nets };
        for_both(ws.paired, &mut ws.ws, |i, w| {
            concat_rows(w.input_mut(), &[(obs, d.obs), (act, d.act), (goal, d.goal)]);
            nets[i].forward(w);
        });
    }

    fn min_into(ws: &TwinWorkspace, out: &mut [f32]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = Self::smaller_at(ws, j).1;
        }
    }

    /// `out[j] = min_i Qtarg_i(s_j, a_j, g_j)`.
    pub fn target_min(
        &self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        out: &mut [f32],
    ) {
        self.forward_pair(true, ws, obs, act, goal);
        Self::min_into(ws, out);
    }

    /// `out[j] = min_i Q_i(s_j, a_j, g_j)` with the online critics.
    pub fn online_min(
        &self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        out: &mut [f32],
    ) {
        self.forward_pair(false, ws, obs, act, goal);
        Self::min_into(ws, out);
    }

    /// min_i Qtarg_i(s', a', g) per column into `q_min`, with a' ~ pi(.|s', g) drawn here
    /// (the policy's workspace and head keep the draw and its log pi).
    pub fn next_target_min(
        &self,
        ws: &mut TwinWorkspace,
        (policy, policy_ws, head): (&Mlp, &mut MlpWorkspace, &mut TanhGaussian),
        rng: &mut impl Rng,
        batch: &BatchView,
        q_min: &mut [f32],
    ) {
        let d = self.dims;
        concat_rows(
            policy_ws.input_mut(),
            &[(batch.next_obs, d.obs), (batch.goal, d.goal)],
        );
        policy.forward(policy_ws);
        head.sample(policy_ws.output(), rng);
        self.target_min(
            ws,
            batch.next_obs,
            head.action.as_slice(),
            batch.goal,
            q_min,
        );
    }

    /// The twin critics' Bellman target with a' ~ pi(.|s', g) drawn here (the policy's
    /// workspace and head keep the draw):
    ///   y_j = r_j + gamma (1 - done_j) (min_i Qtarg_i(s'_j, a'_j, g_j) [- alpha log pi(a'_j)])
    #[allow(clippy::too_many_arguments)]
    pub fn bellman_target(
        &self,
        ws: &mut TwinWorkspace,
        (policy, policy_ws, head): (&Mlp, &mut MlpWorkspace, &mut TanhGaussian),
        rng: &mut impl Rng,
        batch: &BatchView,
        gamma: f32,
        entropy: EntropyTerm,
        y: &mut [f32],
    ) {
        self.next_target_min(ws, (policy, policy_ws, &mut *head), rng, batch, y);
        for (j, y) in y.iter_mut().enumerate() {
            let next_v = match entropy {
                EntropyTerm::Soft(alpha) => *y - alpha * head.log_prob[j],
                EntropyTerm::None => *y,
            };
            *y = batch.reward[j] + gamma * (1.0 - batch.done[j]) * next_v;
        }
    }

    /// One Adam step of each critic on L = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2, and with
    /// `target_tau` each target's Polyak step after its critic's (as [`Self::update_targets`];
    /// here on the thread that stepped the critic, whose parameters are still in its cache).
    /// Returns (L, mean Q).
    pub fn regress(
        &mut self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        y: &[f32],
        target_tau: Option<f32>,
    ) -> (f32, f32) {
        let d = self.dims;
        let inv_b = 1.0 / y.len() as f32;
        let [w0, w1] = &mut ws.ws;
        let [d0, d1] = &mut ws.d_q;
        let [n0, n1] = &mut self.nets;
        let [t0, t1] = &mut self.targets;
        let [g0, g1] = &mut self.grads;
        let [o0, o1] = &mut self.opts;
        let mut critics = [(w0, d0, n0, t0, g0, o0), (w1, d1, n1, t1, g1, o1)];
        for_both(
            ws.paired,
            &mut critics,
            |_, (w, d_q, net, target, grads, opt)| {
                concat_rows(w.input_mut(), &[(obs, d.obs), (act, d.act), (goal, d.goal)]);
                net.forward(w);
                for ((&q, dq), &t) in w.output().iter().zip(d_q.iter_mut()).zip(y) {
                    *dq = (q - t) * inv_b;
                }
                net.backward(w, d_q, Some(grads), false);
                opt.step(&mut net.params, grads);
                if let Some(tau) = target_tau {
                    polyak(&mut target.params, &net.params, tau);
                }
            },
        );
        // The loss at the outputs before the step (the workspaces keep them).
        let (mut loss, mut q_sum) = (0.0, 0.0);
        for w in &ws.ws {
            for (&q, &t) in w.output().iter().zip(y) {
                loss += 0.5 * (q - t) * (q - t) * inv_b;
                q_sum += q;
            }
        }
        (loss, 0.5 * q_sum * inv_b)
    }

    /// Forward of the online critics at (s, a, g), then `ws.d_action = coeff * d min_i Q_i / d a`
    /// per column (through the smaller critic; ties go to Q1). Returns sum_j min_i Q_i.
    pub fn min_q_action_grad(
        &self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        coeff: f32,
    ) -> f32 {
        self.forward_pair(false, ws, obs, act, goal);
        let q_min_sum = (0..ws.batch()).map(|j| Self::smaller_at(ws, j).1).sum();
        ws.d_q.iter_mut().for_each(|d| d.fill(coeff));
        let action_rows = self.dims.obs..self.dims.obs + self.dims.act;
        self.backward_min(ws, Some(action_rows));
        q_min_sum
    }

    /// Forward of the online critic Q1 alone at (s, a, g), then `ws.d_action = coeff *
    /// d Q1 / d a` per column (TD3's actor follows Q1, Fujimoto et al. 2018 Algorithm 1).
    /// Returns sum_j Q1(s_j, a_j, g_j).
    pub fn q1_action_grad(
        &self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        coeff: f32,
    ) -> f32 {
        let d = self.dims;
        let b = ws.batch();
        let w = &mut ws.ws[0];
        concat_rows(w.input_mut(), &[(obs, d.obs), (act, d.act), (goal, d.goal)]);
        self.nets[0].forward(w);
        let q_sum = w.output().iter().sum();
        ws.d_q[0].fill(coeff);
        let rows = d.obs..d.obs + d.act;
        w.set_input_grad_rows(rows.clone());
        let all = &mut ws.smaller[0];
        all.clear();
        all.extend(0..b);
        self.nets[0].input_grad_of_columns(w, &ws.d_q[0], all);
        let dx = w.input_grad();
        for j in 0..b {
            for (k, row) in rows.clone().enumerate() {
                ws.d_action[(k, j)] = dx[(row, j)];
            }
        }
        q_sum
    }

    /// After [`Self::online_min`] on `ws` (made by [`Self::workspace`]): `ws.d_input` =
    /// d/d[s; a; g] of sum_j coeff_j min_i Q_i(s_j, a_j, g_j), through the smaller critic.
    pub fn min_input_grad(&self, ws: &mut TwinWorkspace, coeff: &[f32]) {
        for d in ws.d_q.iter_mut() {
            d.as_mut_slice().copy_from_slice(coeff);
        }
        self.backward_min(ws, None);
    }

    /// (index of the smaller critic, its value) at column j; ties go to Q1.
    fn smaller_at(ws: &TwinWorkspace, j: usize) -> (usize, f32) {
        let (q1, q2) = (ws.ws[0].output()[j], ws.ws[1].output()[j]);
        if q1 <= q2 {
            (0, q1)
        } else {
            (1, q2)
        }
    }

    /// Backpropagates the per-column coefficients in `ws.d_q` through the smaller critic of
    /// each column to the input: the rows `rows` (the action) into `ws.d_action`, or with
    /// `None` the whole input into `ws.d_input`. Each critic's pass runs only on the columns
    /// where it is the smaller (the other columns' gradient through it is 0).
    fn backward_min(&self, ws: &mut TwinWorkspace, rows: Option<std::ops::Range<usize>>) {
        let b = ws.batch();
        // Only the rows asked for: the first layer's input gradient then skips the others.
        let wanted = rows.clone().unwrap_or(0..self.nets[0].inputs());
        for w in ws.ws.iter_mut() {
            w.set_input_grad_rows(wanted.clone());
        }
        let mut smaller = std::mem::take(&mut ws.smaller);
        for (i, cols) in smaller.iter_mut().enumerate() {
            cols.clear();
            cols.extend((0..b).filter(|&j| Self::smaller_at(ws, j).0 == i));
        }
        if ws.paired {
            self.backward_min_paired(ws, &smaller, rows.is_some());
        } else {
            for (i, w) in ws.ws.iter_mut().enumerate() {
                self.nets[i].input_grad_of_columns(w, &ws.d_q[i], &smaller[i]);
            }
            let out = match &rows {
                Some(_) => &mut ws.d_action,
                None => &mut ws.d_input,
            };
            out.fill(0.0);
            for w in &ws.ws {
                let dx = w.input_grad();
                match &rows {
                    Some(r) => nets::kernels::add_row_block(
                        out.as_mut_slice(),
                        r.len(),
                        dx.as_slice(),
                        dx.nrows(),
                        r.start,
                    ),
                    None => *out += dx,
                }
            }
        }
        ws.smaller = smaller;
    }

    /// [`Self::backward_min`] with one thread per half of the columns: critic 0's columns,
    /// then critic 1's, cut in the middle, so both threads have the same work however the
    /// columns divide between the critics. (With one critic per thread, one thread would
    /// wait for the critic that is the smaller on more columns: in SAC's training on the
    /// point U-maze that is 63% of them on average, at times 88%.) Each column's gradient
    /// comes from one critic alone, so the cut moves no column to another critic; the
    /// products over fewer columns can round differently in the last bit. Each value is
    /// written as `dx + 0`, the sum with the other critic's zero (a -0 becomes +0) of the
    /// unpaired path.
    fn backward_min_paired(&self, ws: &mut TwinWorkspace, smaller: &[Vec<usize>; 2], action: bool) {
        let r = ws.ws[0].input_grad_rows().len();
        let shares = halves(smaller);
        let mut tasks = [0, 1].map(|t| {
            (
                ws.ws[t].lend_grad_scratch(),
                std::mem::take(&mut ws.compact[t]),
            )
        });
        let (critics, d_q) = (&ws.ws, &ws.d_q);
        nets::parallel::for_each_mut(&mut tasks, |t, (scratch, out)| {
            let mut at = 0;
            for (i, cols) in shares[t].iter().enumerate() {
                let len = cols.len() * r;
                let out = &mut out[at..at + len];
                self.nets[i].input_grad_columns_into(&critics[i], scratch, &d_q[i], cols, out);
                at += len;
            }
        });
        let dst = if action {
            &mut ws.d_action
        } else {
            &mut ws.d_input
        };
        let dst = dst.as_mut_slice();
        for (t, (scratch, out)) in tasks.into_iter().enumerate() {
            let columns = shares[t].iter().flat_map(|cols| cols.iter());
            for (&c, dx) in columns.zip(out.chunks_exact(r.max(1))) {
                for (d, &v) in dst[c * r..(c + 1) * r].iter_mut().zip(dx) {
                    *d = v + 0.0;
                }
            }
            ws.ws[t].restore_grad_scratch(scratch);
            ws.compact[t] = out;
        }
    }

    /// FLOPs per column of [`Self::regress`]: both critics forward, then backward to their
    /// weights.
    pub fn regress_flops(&self) -> f64 {
        let q = &self.nets[0];
        2.0 * (q.forward_flops() + q.weight_backward_flops())
    }

    /// FLOPs per column of [`Self::target_min`] (and [`Self::online_min`]): both forward.
    pub fn min_flops(&self) -> f64 {
        2.0 * self.nets[0].forward_flops()
    }

    /// FLOPs per column of [`Self::min_q_action_grad`]: both critics forward, then the smaller
    /// one's backward to the action rows of its input (one critic per column).
    pub fn min_q_action_grad_flops(&self) -> f64 {
        let q = &self.nets[0];
        let action_part = q.first_layer_flops() * self.dims.act as f64 / q.inputs() as f64;
        self.min_flops() + q.forward_flops() - q.first_layer_flops() + action_part
    }

    pub fn update_targets(&mut self, tau: f32) {
        for (target, net) in self.targets.iter_mut().zip(&self.nets) {
            polyak(&mut target.params, &net.params, tau);
        }
    }

    pub fn export(&self, out: &mut Tensors) {
        for i in 0..2 {
            self.nets[i].export(&format!("critic{}", i + 1), out);
            self.targets[i].export(&format!("critic{}_target", i + 1), out);
            self.opts[i].export(&format!("critic{}.adam", i + 1), out);
        }
    }

    pub fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        for i in 0..2 {
            self.nets[i].import(&format!("critic{}", i + 1), tensors)?;
            self.targets[i].import(&format!("critic{}_target", i + 1), tensors)?;
            self.opts[i].import(&format!("critic{}.adam", i + 1), tensors)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::halves;

    #[test]
    fn the_halves_share_the_columns_evenly_however_the_critics_divide_them() {
        for b in [0usize, 1, 2, 7, 256] {
            for n0 in 0..=b {
                // Critic 0 the smaller on every third column up to n0 of them, say.
                let mut cols: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
                for j in 0..b {
                    let to0 = cols[0].len() < n0 && (j % 3 == 0 || b - j <= n0 - cols[0].len());
                    cols[if to0 { 0 } else { 1 }].push(j);
                }
                assert_eq!(cols[0].len(), n0);
                let h = halves(&cols);
                let sizes = h.map(|t| t[0].len() + t[1].len());
                assert_eq!(sizes, [b.div_ceil(2), b / 2], "b = {b}, n0 = {n0}");
                for i in 0..2 {
                    let joined: Vec<usize> = [h[0][i], h[1][i]].concat();
                    assert_eq!(joined, cols[i], "critic {i}'s columns, in order, once");
                }
            }
        }
    }
}
