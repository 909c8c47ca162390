//! An MLP's per-batch buffers: activations, gradients and per-thread shards.

use super::{Mlp, BLOCK_COLS, MIN_SHARD_COLS};
use nalgebra::DMatrix;

/// Activations and backward buffers for one batch size, reused across steps so that
/// training allocates nothing per step.
///
/// The batch's columns are split into shards, one per thread (see [`Mlp::workspace`]);
/// each shard keeps its own activations and scratch, so forward and backward passes run
/// the shards in parallel ([`crate::parallel`]) with no locking. Parameter gradients of the
/// shards are summed in shard order, so a given thread count gives the same result on
/// every run.
#[derive(Debug, Clone)]
pub struct MlpWorkspace {
    pub(super) batch: usize,
    /// Columns per shard (the last shard may have fewer).
    pub(super) shard_cols: usize,
    pub(super) input: DMatrix<f32>,
    pub(super) output: DMatrix<f32>,
    pub(super) d_input: DMatrix<f32>,
    /// The input rows whose gradient [`Mlp::backward`] computes (all unless restricted).
    pub(super) input_grad_rows: std::ops::Range<usize>,
    /// See [`Mlp::forward_workspace_with_prefix`].
    pub(super) prefix: Option<Prefix>,
    pub(super) shards: Vec<Shard>,
}

/// Leading input rows shared by groups of columns: column c reads them from column
/// `c % cols` of `input`, and the first layer's product with them is computed once per
/// prefix column (`product`, `outputs of layer 0 x cols`).
#[derive(Debug, Clone)]
pub(super) struct Prefix {
    pub(super) rows: usize,
    pub(super) input: DMatrix<f32>,
    pub(super) product: DMatrix<f32>,
}

#[derive(Debug, Clone)]
pub(super) struct Shard {
    pub(super) scratch: Scratch,
    /// The parameter gradients of this shard's columns, for every shard but the first
    /// (which adds its own to the caller's buffer); summed into it after the parallel part.
    /// Outputs and input gradients need no per-shard copy: each shard writes its columns.
    pub(super) grads: Vec<f32>,
}

#[derive(Debug, Clone)]
pub(super) struct Scratch {
    /// Output of hidden layer l (after ReLU), `sizes[l + 1] x cols`, or only one block wide
    /// in a forward-only workspace.
    pub(super) hidden: Vec<DMatrix<f32>>,
    /// Whether `hidden` keeps every column (needed by the backward pass).
    pub(super) for_backward: bool,
    /// Gradient w.r.t. the output of the current layer and of its input (ping-pong),
    /// one block wide.
    pub(super) delta: Vec<f32>,
    pub(super) delta_prev: Vec<f32>,
}

/// The backward buffers of a one-shard workspace, lent to another thread's
/// [`Mlp::input_grad_columns_into`] ([`MlpWorkspace::lend_grad_scratch`]).
#[derive(Debug, Default)]
pub struct GradScratch {
    pub(super) delta: Vec<f32>,
    pub(super) delta_prev: Vec<f32>,
}

impl MlpWorkspace {
    /// Takes out this one-shard workspace's backward buffers (its activations stay; its own
    /// backward passes need the buffers back first: [`Self::restore_grad_scratch`]).
    pub fn lend_grad_scratch(&mut self) -> GradScratch {
        assert_eq!(self.shards.len(), 1, "a one-shard workspace");
        let s = &mut self.shards[0].scratch;
        GradScratch {
            delta: std::mem::take(&mut s.delta),
            delta_prev: std::mem::take(&mut s.delta_prev),
        }
    }

    /// Puts back what [`Self::lend_grad_scratch`] took.
    pub fn restore_grad_scratch(&mut self, scratch: GradScratch) {
        let s = &mut self.shards[0].scratch;
        s.delta = scratch.delta;
        s.delta_prev = scratch.delta_prev;
    }

    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Number of shards (threads) the passes are split over.
    pub fn shards(&self) -> usize {
        self.shards.len()
    }

    /// The input matrix (`inputs x B`) to fill before [`Mlp::forward`].
    pub fn input_mut(&mut self) -> &mut DMatrix<f32> {
        &mut self.input
    }

    pub fn input(&self) -> &DMatrix<f32> {
        &self.input
    }

    /// The output of the last forward pass (`outputs x B`).
    pub fn output(&self) -> &DMatrix<f32> {
        &self.output
    }

    /// After [`Mlp::backward`] with `input_grad`: d loss / d input (`inputs x B`; only the
    /// rows of [`Self::set_input_grad_rows`] are written).
    pub fn input_grad(&self) -> &DMatrix<f32> {
        &self.d_input
    }

    /// The shared leading input rows of a workspace made by
    /// [`Mlp::forward_workspace_with_prefix`] (`prefix_rows x prefix_cols`).
    pub fn prefix_input_mut(&mut self) -> &mut DMatrix<f32> {
        &mut self
            .prefix
            .as_mut()
            .expect("a workspace made by Mlp::forward_workspace_with_prefix")
            .input
    }

    /// The input rows whose gradient the backward passes compute
    /// ([`Self::set_input_grad_rows`]).
    pub fn input_grad_rows(&self) -> std::ops::Range<usize> {
        self.input_grad_rows.clone()
    }

    /// Restricts the input gradient to `rows` (e.g. a critic's action rows, when only
    /// d/d action is needed): the first layer's product then skips the other rows.
    pub fn set_input_grad_rows(&mut self, rows: std::ops::Range<usize>) {
        assert!(
            rows.start <= rows.end && rows.end <= self.input.nrows(),
            "input gradient rows {rows:?} outside 0..{}",
            self.input.nrows()
        );
        self.input_grad_rows = rows;
    }
}

impl Mlp {
    /// A workspace for `batch` columns, split over [`crate::parallel::threads`] threads.
    pub fn workspace(&self, batch: usize) -> MlpWorkspace {
        self.workspace_with_threads(batch, crate::parallel::threads())
    }

    /// A workspace for forward passes only (no [`Self::backward`]): the hidden activations
    /// of one block are overwritten by the next, so a large batch (the RIS prior's I x B
    /// columns) runs in a cache-sized footprint.
    pub fn forward_workspace(&self, batch: usize) -> MlpWorkspace {
        self.make_workspace(batch, crate::parallel::threads(), false)
    }

    /// A forward-only workspace for inputs `[p_(c mod P); x_c]` whose first `prefix_rows`
    /// rows repeat with period `prefix_cols` (the RIS prior: the state s_j paired with I
    /// subgoals). [`MlpWorkspace::input_mut`] then holds only the `inputs - prefix_rows`
    /// other rows, [`MlpWorkspace::prefix_input_mut`] the `prefix_rows x prefix_cols`
    /// shared ones, and the first layer multiplies the shared rows once per prefix column.
    pub fn forward_workspace_with_prefix(
        &self,
        batch: usize,
        prefix_rows: usize,
        prefix_cols: usize,
    ) -> MlpWorkspace {
        assert!(
            prefix_rows < self.inputs() && prefix_cols > 0,
            "prefix of {prefix_rows} rows x {prefix_cols} columns for {} inputs",
            self.inputs()
        );
        let mut ws = self.make_workspace(batch, crate::parallel::threads(), false);
        ws.input = DMatrix::zeros(self.inputs() - prefix_rows, batch);
        ws.prefix = Some(Prefix {
            rows: prefix_rows,
            input: DMatrix::zeros(prefix_rows, prefix_cols),
            product: DMatrix::zeros(self.sizes[1], prefix_cols),
        });
        ws
    }

    /// A workspace whose passes use at most `threads` threads (fewer for small batches).
    pub fn workspace_with_threads(&self, batch: usize, threads: usize) -> MlpWorkspace {
        self.make_workspace(batch, threads, true)
    }

    /// [`Self::forward_workspace`] with at most `threads` threads.
    pub fn forward_workspace_with_threads(&self, batch: usize, threads: usize) -> MlpWorkspace {
        self.make_workspace(batch, threads, false)
    }

    fn make_workspace(&self, batch: usize, threads: usize, for_backward: bool) -> MlpWorkspace {
        let shards = threads.clamp(1, batch.div_ceil(MIN_SHARD_COLS).max(1));
        let shard_cols = batch.div_ceil(shards).max(1);
        let shards = batch.div_ceil(shard_cols).max(1);
        let widest = *self.sizes.iter().max().unwrap();
        let block = BLOCK_COLS.min(shard_cols);
        let hidden = &self.sizes[1..self.sizes.len() - 1];
        // Backward buffers only for backward.
        let scratch_backward = |n: usize| {
            if for_backward {
                vec![0.0; n]
            } else {
                Vec::new()
            }
        };
        let shards = (0..shards)
            .map(|i| {
                let cols = shard_cols.min(batch - i * shard_cols);
                Shard {
                    scratch: Scratch {
                        hidden: hidden
                            .iter()
                            .map(|&h| DMatrix::zeros(h, if for_backward { cols } else { block }))
                            .collect(),
                        for_backward,
                        delta: scratch_backward(widest * block),
                        delta_prev: scratch_backward(widest * block),
                    },
                    grads: if i > 0 {
                        scratch_backward(self.params.len())
                    } else {
                        Vec::new()
                    },
                }
            })
            .collect();
        MlpWorkspace {
            batch,
            shard_cols,
            input: DMatrix::zeros(self.inputs(), batch),
            output: DMatrix::zeros(self.outputs(), batch),
            d_input: if for_backward {
                DMatrix::zeros(self.inputs(), batch)
            } else {
                DMatrix::zeros(0, 0)
            },
            input_grad_rows: 0..self.inputs(),
            prefix: None,
            shards,
        }
    }
}
