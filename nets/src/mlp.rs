//! Multi-layer perceptron: linear layers with ReLU between them, identity output.

use crate::checkpoint::{CheckpointError, Tensors};
use crate::kernels;
use crate::linalg::{gemm, gemm_strided, Operand};
use nalgebra::DMatrix;
use rand::Rng;

#[derive(Debug, Clone, Copy)]
struct LayerShape {
    inputs: usize,
    outputs: usize,
    weight: usize,
    bias: usize,
}

/// Parameters of an MLP in one flat buffer (see the crate docs for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    pub params: Vec<f32>,
}

/// Columns one pass pushes through all layers before the next: 256 columns of 256 hidden
/// units are 256 KiB per layer, so a block's activations stay in the L2 cache between a
/// layer's product and the next one's, and the bias/ReLU passes run on cached data.
const BLOCK_COLS: usize = 256;
/// A shard (one thread's share of the batch) gets at least this many columns.
const MIN_SHARD_COLS: usize = 64;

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
    batch: usize,
    /// Columns per shard (the last shard may have fewer).
    shard_cols: usize,
    input: DMatrix<f32>,
    output: DMatrix<f32>,
    d_input: DMatrix<f32>,
    /// The input rows whose gradient [`Mlp::backward`] computes (all unless restricted).
    input_grad_rows: std::ops::Range<usize>,
    /// See [`Mlp::forward_workspace_with_prefix`].
    prefix: Option<Prefix>,
    shards: Vec<Shard>,
}

/// Leading input rows shared by groups of columns: column c reads them from column
/// `c % cols` of `input`, and the first layer's product with them is computed once per
/// prefix column (`product`, `outputs of layer 0 x cols`).
#[derive(Debug, Clone)]
struct Prefix {
    rows: usize,
    input: DMatrix<f32>,
    product: DMatrix<f32>,
}

#[derive(Debug, Clone)]
struct Shard {
    scratch: Scratch,
    /// With several shards: this shard's output, input gradient and parameter gradients,
    /// gathered into the workspace after the parallel part (one shard writes in place).
    output: Vec<f32>,
    d_input: Vec<f32>,
    grads: Vec<f32>,
}

#[derive(Debug, Clone)]
struct Scratch {
    /// Output of hidden layer l (after ReLU), `sizes[l + 1] x cols`, or only one block wide
    /// in a forward-only workspace.
    hidden: Vec<DMatrix<f32>>,
    /// Whether `hidden` keeps every column (needed by the backward pass).
    for_backward: bool,
    /// Gradient w.r.t. the output of the current layer and of its input (ping-pong),
    /// one block wide.
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl MlpWorkspace {
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Copies the shards' input gradients side by side into [`Self::input_grad`].
    fn gather_input_grads(&mut self) {
        let n_in = self.d_input.nrows();
        let dx = self.d_input.as_mut_slice();
        for (i, shard) in self.shards.iter().enumerate() {
            let start = i * self.shard_cols * n_in;
            dx[start..start + shard.d_input.len()].copy_from_slice(&shard.d_input);
        }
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
    /// `sizes` = [inputs, hidden..., outputs]. Initialised like PyTorch's `nn.Linear`:
    /// weights and biases uniform in +-1/sqrt(fan_in).
    pub fn new(sizes: &[usize], rng: &mut impl Rng) -> Self {
        assert!(
            sizes.len() >= 2 && sizes.iter().all(|&s| s > 0),
            "bad MLP sizes {sizes:?}"
        );
        let mut mlp = Self {
            sizes: sizes.to_vec(),
            params: vec![0.0; Self::count_params(sizes)],
        };
        for l in 0..mlp.layers() {
            let s = mlp.shape(l);
            let bound = 1.0 / (s.inputs as f32).sqrt();
            for p in &mut mlp.params[s.weight..s.weight + s.inputs * s.outputs] {
                *p = rng.random_range(-bound..bound);
            }
            for p in &mut mlp.params[s.bias..s.bias + s.outputs] {
                *p = rng.random_range(-bound..bound);
            }
        }
        mlp
    }

    pub fn count_params(sizes: &[usize]) -> usize {
        sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    pub fn outputs(&self) -> usize {
        *self.sizes.last().unwrap()
    }

    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    fn shape(&self, l: usize) -> LayerShape {
        let offset = Self::count_params(&self.sizes[..=l]);
        let (inputs, outputs) = (self.sizes[l], self.sizes[l + 1]);
        LayerShape {
            inputs,
            outputs,
            weight: offset,
            bias: offset + inputs * outputs,
        }
    }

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
        // Per-shard copies exist only with several shards; backward buffers only for backward.
        let own = |n: usize| if shards > 1 { vec![0.0; n] } else { Vec::new() };
        let own_backward = |n: usize| if for_backward { own(n) } else { Vec::new() };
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
                    output: own(self.outputs() * cols),
                    d_input: own_backward(self.inputs() * cols),
                    grads: own_backward(self.params.len()),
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

    /// Forward pass on `ws.input()`; the result is `ws.output()`.
    pub fn forward(&self, ws: &mut MlpWorkspace) {
        let n_out = self.outputs();
        let n_in = ws.input.nrows();
        if let Some(p) = ws.prefix.as_mut() {
            let s = self.shape(0);
            let w = Operand::new(
                &self.params[s.weight..][..p.rows * s.outputs],
                s.outputs,
                p.rows,
            );
            let cols = p.input.ncols();
            let x = Operand::new(p.input.as_slice(), p.rows, cols);
            gemm(1.0, w, x, 0.0, p.product.as_mut_slice(), s.outputs, cols);
        }
        let prefix = ws.prefix.as_ref().map(|p| (p.rows, p.product.as_slice()));
        if ws.shards.len() == 1 {
            let shard = &mut ws.shards[0];
            self.forward_shard(
                &mut shard.scratch,
                ws.input.as_slice(),
                ws.output.as_mut_slice(),
                prefix.map(|(rows, product)| (rows, product, 0)),
            );
            return;
        }
        let (input, shard_cols) = (ws.input.as_slice(), ws.shard_cols);
        crate::parallel::for_each_mut(&mut ws.shards, |i, shard| {
            let (start, cols) = (i * shard_cols, shard.output.len() / n_out);
            let x = &input[start * n_in..(start + cols) * n_in];
            let prefix = prefix.map(|(rows, product)| (rows, product, start));
            self.forward_shard(&mut shard.scratch, x, &mut shard.output, prefix);
        });
        let out = ws.output.as_mut_slice();
        for (i, shard) in ws.shards.iter().enumerate() {
            let start = i * ws.shard_cols * n_out;
            out[start..start + shard.output.len()].copy_from_slice(&shard.output);
        }
    }

    /// Forward pass of one shard. With `prefix = (rows, product, first column)`, `input`
    /// lacks the first `rows` input rows, whose product with the first layer is column
    /// `c mod P` of `product` for the shard's column c (counted from `first column`).
    fn forward_shard(
        &self,
        scratch: &mut Scratch,
        input: &[f32],
        output: &mut [f32],
        prefix: Option<(usize, &[f32], usize)>,
    ) {
        let cols = output.len() / self.outputs();
        let last = self.layers() - 1;
        for c0 in (0..cols).step_by(BLOCK_COLS) {
            let n = BLOCK_COLS.min(cols - c0);
            // Column of this block in the hidden buffers.
            let h0 = if scratch.for_backward { c0 } else { 0 };
            for l in 0..=last {
                let s = self.shape(l);
                let (before, after) = scratch.hidden.split_at_mut(l.min(last));
                // Input rows this product reads (the prefix's are added below).
                let skip = if l == 0 { prefix.map_or(0, |p| p.0) } else { 0 };
                let k = s.inputs - skip;
                let x = if l == 0 {
                    &input[c0 * k..(c0 + n) * k]
                } else {
                    &before[l - 1].as_slice()[h0 * s.inputs..(h0 + n) * s.inputs]
                };
                let y = if l == last {
                    &mut output[c0 * s.outputs..(c0 + n) * s.outputs]
                } else {
                    &mut after[0].as_mut_slice()[h0 * s.outputs..(h0 + n) * s.outputs]
                };
                let w = &self.params[s.weight + skip * s.outputs..s.bias];
                let w = Operand::new(w, s.outputs, k);
                gemm(1.0, w, Operand::new(x, k, n), 0.0, y, s.outputs, n);
                if let (0, Some((_, product, first))) = (l, prefix) {
                    kernels::add_periodic_columns(y, product, s.outputs, first + c0);
                }
                let bias = &self.params[s.bias..s.bias + s.outputs];
                if l < last {
                    kernels::add_bias_relu(y, bias);
                } else {
                    kernels::add_bias(y, bias);
                }
            }
        }
    }

    /// Backward pass of the last forward pass, given d loss / d output (`outputs x B`).
    /// Adds the parameter gradients to `grads` (same layout as `params`) unless it is
    /// `None`; with `input_grad`, leaves d loss / d input in [`MlpWorkspace::input_grad`].
    pub fn backward(
        &self,
        ws: &mut MlpWorkspace,
        d_output: &DMatrix<f32>,
        grads: Option<&mut [f32]>,
        input_grad: bool,
    ) {
        let b = ws.batch;
        assert_eq!(d_output.shape(), (self.outputs(), b), "d_output shape");
        if let Some(g) = grads.as_deref() {
            assert_eq!(g.len(), self.params.len(), "gradient buffer size");
        }
        assert!(
            ws.shards[0].scratch.for_backward,
            "backward on a forward-only workspace (made by Mlp::forward_workspace)"
        );
        let (n_in, n_out) = (self.inputs(), self.outputs());
        if ws.shards.len() == 1 {
            let dx = input_grad.then_some(ws.d_input.as_mut_slice());
            let shard = &mut ws.shards[0];
            self.backward_shard(
                &mut shard.scratch,
                ws.input.as_slice(),
                d_output.as_slice(),
                grads,
                dx,
                ws.input_grad_rows.clone(),
            );
            return;
        }
        let (input, shard_cols) = (ws.input.as_slice(), ws.shard_cols);
        let with_grads = grads.is_some();
        let rows = ws.input_grad_rows.clone();
        crate::parallel::for_each_mut(&mut ws.shards, |i, shard| {
            let (start, cols) = (i * shard_cols, shard.output.len() / n_out);
            let x = &input[start * n_in..(start + cols) * n_in];
            let dy = &d_output.as_slice()[start * n_out..(start + cols) * n_out];
            let Shard {
                scratch,
                d_input,
                grads,
                ..
            } = shard;
            if with_grads {
                grads.fill(0.0);
            }
            let g = with_grads.then_some(grads.as_mut_slice());
            let dx = input_grad.then_some(d_input.as_mut_slice());
            self.backward_shard(scratch, x, dy, g, dx, rows.clone());
        });
        // Gather in shard order: input gradients side by side, parameter gradients summed.
        if input_grad {
            ws.gather_input_grads();
        }
        if let Some(g) = grads {
            for shard in &ws.shards {
                kernels::add_assign(g, &shard.grads);
            }
        }
    }

    /// The input gradient alone (no parameter gradients) of the last forward pass, through
    /// the columns `cols` only (strictly increasing): column `cols[k]` of
    /// [`MlpWorkspace::input_grad`] gets d loss / d input from column `cols[k]` of `d_output`
    /// (`outputs x B`), every other column 0 (rows of [`MlpWorkspace::set_input_grad_rows`]).
    /// Equal to [`Self::backward`] with `d_output` zeroed outside `cols`, at the cost of
    /// `cols.len()` columns instead of B: the twin critics' min sends each column's gradient
    /// through one critic only.
    pub fn input_grad_of_columns(
        &self,
        ws: &mut MlpWorkspace,
        d_output: &DMatrix<f32>,
        cols: &[usize],
    ) {
        let b = ws.batch;
        assert_eq!(d_output.shape(), (self.outputs(), b), "d_output shape");
        assert!(
            cols.windows(2).all(|w| w[0] < w[1]) && cols.last().is_none_or(|&c| c < b),
            "columns must be increasing and below the batch size {b}"
        );
        assert!(
            ws.shards[0].scratch.for_backward,
            "backward on a forward-only workspace (made by Mlp::forward_workspace)"
        );
        let n_out = self.outputs();
        let rows = ws.input_grad_rows.clone();
        let shard_cols = ws.shard_cols;
        // The shard of column c is c / shard_cols; `cols` is sorted, so each shard's share
        // is one run of it.
        let share = |i: usize| {
            let lo = cols.partition_point(|&c| c < i * shard_cols);
            let hi = cols.partition_point(|&c| c < (i + 1) * shard_cols);
            &cols[lo..hi]
        };
        if ws.shards.len() == 1 {
            let dx = ws.d_input.as_mut_slice();
            self.input_grad_shard(
                &mut ws.shards[0].scratch,
                d_output.as_slice(),
                cols,
                0,
                dx,
                rows,
            );
            return;
        }
        crate::parallel::for_each_mut(&mut ws.shards, |i, shard| {
            let start = i * shard_cols;
            let n = shard.output.len() / n_out;
            let dy = &d_output.as_slice()[start * n_out..(start + n) * n_out];
            let dx = &mut shard.d_input;
            self.input_grad_shard(&mut shard.scratch, dy, share(i), start, dx, rows.clone());
        });
        ws.gather_input_grads();
    }

    /// [`Self::input_grad_of_columns`] for one shard: `d_output` and `d_input` are the
    /// shard's columns, `cols` its share of the columns counted from the batch's first,
    /// `first` the shard's first column.
    fn input_grad_shard(
        &self,
        scratch: &mut Scratch,
        d_output: &[f32],
        cols: &[usize],
        first: usize,
        d_input: &mut [f32],
        input_rows: std::ops::Range<usize>,
    ) {
        let (n_in, n_out) = (self.inputs(), self.outputs());
        for col in d_input.chunks_exact_mut(n_in) {
            col[input_rows.clone()].fill(0.0);
        }
        let last = self.layers() - 1;
        let Scratch {
            hidden,
            delta,
            delta_prev,
            ..
        } = scratch;
        for block in cols.chunks(BLOCK_COLS) {
            let n = block.len();
            // The block's columns of d loss / d output, side by side.
            for (k, &c) in block.iter().enumerate() {
                let c = c - first;
                delta[k * n_out..(k + 1) * n_out]
                    .copy_from_slice(&d_output[c * n_out..(c + 1) * n_out]);
            }
            for l in (1..=last).rev() {
                let s = self.shape(l);
                let w = Operand::new(&self.params[s.weight..s.bias], s.outputs, s.inputs).t();
                let dy = Operand::new(&delta[..s.outputs * n], s.outputs, n);
                let dx = &mut delta_prev[..s.inputs * n];
                gemm(1.0, w, dy, 0.0, dx, s.inputs, n);
                // ReLU backward with the activations of the block's columns.
                let h = hidden[l - 1].as_slice();
                for (k, &c) in block.iter().enumerate() {
                    let c = c - first;
                    let hc = &h[c * s.inputs..(c + 1) * s.inputs];
                    kernels::relu_backward(&mut dx[k * s.inputs..(k + 1) * s.inputs], hc);
                }
                std::mem::swap(delta, delta_prev);
            }
            // First layer: only the rows asked for, into a compact block, then scattered.
            let s = self.shape(0);
            let r = &input_rows;
            let w_rows = &self.params[s.weight + r.start * s.outputs..][..r.len() * s.outputs];
            let w_rows = Operand::new(w_rows, s.outputs, r.len()).t();
            let dy = Operand::new(&delta[..s.outputs * n], s.outputs, n);
            let dx = &mut delta_prev[..r.len() * n];
            gemm(1.0, w_rows, dy, 0.0, dx, r.len(), n);
            for (k, &c) in block.iter().enumerate() {
                let c = c - first;
                d_input[c * n_in + r.start..c * n_in + r.end]
                    .copy_from_slice(&dx[k * r.len()..(k + 1) * r.len()]);
            }
        }
    }

    /// Backward pass of one shard, block by block: `input` and `d_output` are the shard's
    /// columns of the workspace input and of d loss / d output.
    fn backward_shard(
        &self,
        scratch: &mut Scratch,
        input: &[f32],
        d_output: &[f32],
        mut grads: Option<&mut [f32]>,
        mut d_input: Option<&mut [f32]>,
        input_rows: std::ops::Range<usize>,
    ) {
        let cols = d_output.len() / self.outputs();
        let last = self.layers() - 1;
        let Scratch {
            hidden,
            delta,
            delta_prev,
            ..
        } = scratch;
        for c0 in (0..cols).step_by(BLOCK_COLS) {
            let n = BLOCK_COLS.min(cols - c0);
            for l in (0..=last).rev() {
                let s = self.shape(l);
                let dy = if l == last {
                    &d_output[c0 * s.outputs..(c0 + n) * s.outputs]
                } else {
                    &delta[..s.outputs * n]
                };
                let x = if l == 0 {
                    &input[c0 * s.inputs..(c0 + n) * s.inputs]
                } else {
                    &hidden[l - 1].as_slice()[c0 * s.inputs..(c0 + n) * s.inputs]
                };
                if let Some(g) = grads.as_deref_mut() {
                    // dW += dy x^T (out x in, column-major like W).
                    gemm(
                        1.0,
                        Operand::new(dy, s.outputs, n),
                        Operand::new(x, s.inputs, n).t(),
                        1.0,
                        &mut g[s.weight..s.bias],
                        s.outputs,
                        s.inputs,
                    );
                    kernels::add_column_sums(&mut g[s.bias..s.bias + s.outputs], dy);
                }
                // dx = W^T dy.
                let w = Operand::new(&self.params[s.weight..s.bias], s.outputs, s.inputs).t();
                if l == 0 {
                    if let Some(dx) = d_input.as_deref_mut() {
                        // Rows r of W^T dy: W's columns r (contiguous in column-major).
                        let r = &input_rows;
                        let w_rows =
                            &self.params[s.weight + r.start * s.outputs..][..r.len() * s.outputs];
                        let w_rows = Operand::new(w_rows, s.outputs, r.len()).t();
                        let dx = &mut dx[c0 * s.inputs + r.start..(c0 + n) * s.inputs];
                        let dy = Operand::new(dy, s.outputs, n);
                        gemm_strided(1.0, w_rows, dy, 0.0, dx, r.len(), n, s.inputs);
                    }
                    break;
                }
                let dx = &mut delta_prev[..s.inputs * n];
                gemm(1.0, w, Operand::new(dy, s.outputs, n), 0.0, dx, s.inputs, n);
                // ReLU backward, branchless (a data-dependent branch here costs ~35%).
                kernels::relu_backward(dx, x);
                std::mem::swap(delta, delta_prev);
            }
        }
    }

    /// Named tensors in PyTorch's naming and layout (`{prefix}.{l}.weight` is `[out, in]`
    /// row-major, i.e. the transpose of the column-major storage here).
    pub fn export(&self, prefix: &str, out: &mut Tensors) {
        for l in 0..self.layers() {
            let s = self.shape(l);
            let w = &self.params[s.weight..s.bias];
            let mut row_major = vec![0.0; w.len()];
            for (i, col) in w.chunks_exact(s.outputs).enumerate() {
                for (o, &v) in col.iter().enumerate() {
                    row_major[o * s.inputs + i] = v;
                }
            }
            out.insert(
                format!("{prefix}.{l}.weight"),
                vec![s.outputs, s.inputs],
                row_major,
            );
            out.insert(
                format!("{prefix}.{l}.bias"),
                vec![s.outputs],
                self.params[s.bias..s.bias + s.outputs].to_vec(),
            );
        }
    }

    /// Loads parameters written by [`Self::export`]; shapes must match exactly.
    pub fn import(&mut self, prefix: &str, tensors: &Tensors) -> Result<(), CheckpointError> {
        for l in 0..self.layers() {
            let s = self.shape(l);
            let w = tensors.get(&format!("{prefix}.{l}.weight"), &[s.outputs, s.inputs])?;
            let b = tensors.get(&format!("{prefix}.{l}.bias"), &[s.outputs])?;
            let dst = &mut self.params[s.weight..s.bias];
            for (o, row) in w.chunks_exact(s.inputs).enumerate() {
                for (i, &v) in row.iter().enumerate() {
                    dst[o + i * s.outputs] = v;
                }
            }
            self.params[s.bias..s.bias + s.outputs].copy_from_slice(b);
        }
        Ok(())
    }
}

/// Writes column `j` of `dst` as the concatenation of row `j` of each part (row-major per
/// sample), e.g. a critic input `[s; a; g]` from three batch fields.
pub fn concat_rows(dst: &mut DMatrix<f32>, parts: &[(&[f32], usize)]) {
    let rows: usize = parts.iter().map(|p| p.1).sum();
    assert_eq!(dst.nrows(), rows, "concat_rows: row count");
    let b = dst.ncols();
    for (data, dim) in parts {
        assert_eq!(data.len(), dim * b, "concat_rows: part size");
    }
    for (j, col) in dst.as_mut_slice().chunks_exact_mut(rows).enumerate() {
        let mut at = 0;
        for (data, dim) in parts {
            col[at..at + dim].copy_from_slice(&data[j * dim..(j + 1) * dim]);
            at += dim;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::gradcheck::{check_in, Tolerance};
    use rand::SeedableRng;

    pub fn rng() -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(11)
    }

    pub fn random_matrix(rows: usize, cols: usize, rng: &mut impl Rng) -> DMatrix<f32> {
        DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0))
    }

    /// Loss = sum(output .* r) in f64, for finite differences.
    fn loss(mlp: &Mlp, ws: &mut MlpWorkspace, r: &DMatrix<f32>) -> f64 {
        mlp.forward(ws);
        ws.output()
            .iter()
            .zip(r.iter())
            .map(|(a, b)| (*a as f64) * (*b as f64))
            .sum()
    }

    #[test]
    fn forward_matches_a_naive_implementation() {
        let mut rng = rng();
        let mlp = Mlp::new(&[3, 5, 2], &mut rng);
        let mut ws = mlp.workspace(4);
        let x = random_matrix(3, 4, &mut rng);
        ws.input_mut().copy_from(&x);
        mlp.forward(&mut ws);
        let w0 = DMatrix::from_column_slice(5, 3, &mlp.params[0..15]);
        let b0 = nalgebra::DVector::from_column_slice(&mlp.params[15..20]);
        let w1 = DMatrix::from_column_slice(2, 5, &mlp.params[20..30]);
        let b1 = nalgebra::DVector::from_column_slice(&mlp.params[30..32]);
        let mut h = &w0 * &x;
        for mut c in h.column_iter_mut() {
            c += &b0;
        }
        h.apply(|v| *v = v.max(0.0));
        let mut y = &w1 * &h;
        for mut c in y.column_iter_mut() {
            c += &b1;
        }
        assert!((ws.output() - y).abs().max() < 1e-5);
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = rng();
        let mut mlp = Mlp::new(&[4, 7, 6, 3], &mut rng);
        let b = 5;
        let mut ws = mlp.workspace(b);
        let x = random_matrix(4, b, &mut rng);
        let r = random_matrix(3, b, &mut rng);
        ws.input_mut().copy_from(&x);
        loss(&mlp, &mut ws, &r);
        let mut grads = vec![0.0; mlp.params.len()];
        mlp.backward(&mut ws, &r, Some(&mut grads), true);
        let input_grad = ws.input_grad().clone();
        let tol = Tolerance {
            abs: 2e-3,
            rel: 1e-2,
        };
        check_in(
            &mut mlp,
            |m| &mut m.params[..],
            &grads,
            1e-3,
            tol,
            |m| loss(m, &mut ws, &r),
        )
        .unwrap_or_else(|m| panic!("param {m}"));
        check_in(
            &mut ws,
            |ws| ws.input_mut().as_mut_slice(),
            input_grad.as_slice(),
            1e-3,
            tol,
            |ws| loss(&mlp, ws, &r),
        )
        .unwrap_or_else(|m| panic!("input {m}"));
        assert_eq!(ws.input(), &x, "the input is restored");
    }

    #[test]
    fn gradients_accumulate_and_can_be_skipped() {
        let mut rng = rng();
        let mlp = Mlp::new(&[2, 3, 1], &mut rng);
        let mut ws = mlp.workspace(2);
        ws.input_mut().copy_from(&random_matrix(2, 2, &mut rng));
        mlp.forward(&mut ws);
        let d = DMatrix::from_element(1, 2, 1.0);
        let mut g1 = vec![0.0; mlp.params.len()];
        mlp.backward(&mut ws, &d, Some(&mut g1), false);
        let mut g2 = g1.clone();
        mlp.backward(&mut ws, &d, Some(&mut g2), false);
        for (a, b) in g1.iter().zip(&g2) {
            assert!((2.0 * a - b).abs() < 1e-6);
        }
        mlp.backward(&mut ws, &d, None, true);
        assert_eq!(ws.input_grad().shape(), (2, 2));
    }

    #[test]
    fn shards_and_blocks_give_the_single_thread_result() {
        // 700 columns: 3 shards of 234/234/232, each more than one block of BLOCK_COLS.
        let mut rng = rng();
        let mlp = Mlp::new(&[5, 300, 260, 3], &mut rng);
        let b = 700;
        let x = random_matrix(5, b, &mut rng);
        let d = random_matrix(3, b, &mut rng);
        let run = |ws: &mut MlpWorkspace| {
            ws.input_mut().copy_from(&x);
            mlp.forward(ws);
            let mut g = vec![0.5; mlp.params.len()];
            mlp.backward(ws, &d, Some(&mut g), true);
            (ws.output().clone(), ws.input_grad().clone(), g)
        };
        let mut one = mlp.workspace_with_threads(b, 1);
        let mut three = mlp.workspace_with_threads(b, 3);
        assert_eq!((one.shards(), three.shards()), (1, 3));
        let (y1, dx1, g1) = run(&mut one);
        let (y3, dx3, g3) = run(&mut three);
        assert!((&y1 - &y3).abs().max() < 1e-5);
        assert!((&dx1 - &dx3).abs().max() < 1e-5);
        let worst = g1
            .iter()
            .zip(&g3)
            .map(|(a, b)| (a - b).abs() / (1.0 + a.abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "gradients differ by {worst}");
        // Same thread count, same bits.
        let mut again = mlp.workspace_with_threads(b, 3);
        assert_eq!(run(&mut again).2, g3);
    }

    #[test]
    fn a_restricted_input_gradient_matches_those_rows_of_the_full_one() {
        let mut rng = rng();
        let mlp = Mlp::new(&[7, 20, 3], &mut rng);
        let b = 300;
        let x = random_matrix(7, b, &mut rng);
        let d = random_matrix(3, b, &mut rng);
        let mut full = mlp.workspace_with_threads(b, 2);
        let mut part = mlp.workspace_with_threads(b, 2);
        part.set_input_grad_rows(2..5);
        for ws in [&mut full, &mut part] {
            ws.input_mut().copy_from(&x);
            mlp.forward(ws);
            mlp.backward(ws, &d, None, true);
        }
        let (f, p) = (full.input_grad(), part.input_grad());
        for j in 0..b {
            for r in 2..5 {
                assert!((f[(r, j)] - p[(r, j)]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn the_input_gradient_of_some_columns_is_the_masked_full_one() {
        // 700 columns over 1 and 3 shards (several blocks each), all input rows and some.
        let mut rng = rng();
        let mlp = Mlp::new(&[7, 300, 260, 2], &mut rng);
        let b = 700;
        let x = random_matrix(7, b, &mut rng);
        let d = random_matrix(2, b, &mut rng);
        let cols: Vec<usize> = (0..b).filter(|j| (j * 7919) % 5 < 2).collect();
        let mut masked = DMatrix::zeros(2, b);
        for &j in &cols {
            masked.set_column(j, &d.column(j));
        }
        for (threads, rows) in [(1, 0..7), (3, 0..7), (1, 2..5), (3, 2..5)] {
            let mut full = mlp.workspace_with_threads(b, threads);
            let mut some = mlp.workspace_with_threads(b, threads);
            for ws in [&mut full, &mut some] {
                ws.set_input_grad_rows(rows.clone());
                ws.input_mut().copy_from(&x);
                mlp.forward(ws);
            }
            mlp.backward(&mut full, &masked, None, true);
            // Stale values from an earlier call must not survive in the other columns.
            mlp.input_grad_of_columns(&mut some, &d, &(0..b).collect::<Vec<_>>());
            mlp.input_grad_of_columns(&mut some, &d, &cols);
            let (f, s) = (full.input_grad(), some.input_grad());
            for j in 0..b {
                for r in rows.clone() {
                    let (fv, sv) = (f[(r, j)], s[(r, j)]);
                    assert!(
                        (fv - sv).abs() < 1e-6 * (1.0 + fv.abs()),
                        "{threads} threads, row {r}, column {j}: {fv} vs {sv}"
                    );
                }
            }
        }
        let mut ws = mlp.workspace_with_threads(b, 1);
        mlp.forward(&mut ws);
        let unsorted = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            mlp.input_grad_of_columns(&mut ws, &d, &[3, 1])
        }));
        assert!(unsorted.is_err(), "unsorted columns are refused");
    }

    #[test]
    fn a_shared_prefix_gives_the_same_output_as_the_full_input() {
        // Columns [p_(c mod 3); x_c] over several blocks and two shards.
        let mut rng = rng();
        let mlp = Mlp::new(&[5, 24, 24, 2], &mut rng);
        let (b, period) = (3 * 250, 3);
        let p = random_matrix(2, period, &mut rng);
        let x = random_matrix(3, b, &mut rng);
        let mut full = mlp.workspace_with_threads(b, 2);
        for c in 0..b {
            for r in 0..2 {
                full.input_mut()[(r, c)] = p[(r, c % period)];
            }
            for r in 0..3 {
                full.input_mut()[(2 + r, c)] = x[(r, c)];
            }
        }
        mlp.forward(&mut full);
        let mut shared = mlp.forward_workspace_with_prefix(b, 2, period);
        shared.prefix_input_mut().copy_from(&p);
        shared.input_mut().copy_from(&x);
        mlp.forward(&mut shared);
        assert!((full.output() - shared.output()).abs().max() < 1e-5);
    }

    #[test]
    fn forward_only_workspaces_match_and_refuse_backward() {
        let mut rng = rng();
        let mlp = Mlp::new(&[4, 32, 32, 2], &mut rng);
        let b = 3 * BLOCK_COLS + 17;
        let x = random_matrix(4, b, &mut rng);
        let mut train = mlp.workspace_with_threads(b, 2);
        let mut fwd = mlp.forward_workspace(b);
        train.input_mut().copy_from(&x);
        fwd.input_mut().copy_from(&x);
        mlp.forward(&mut train);
        mlp.forward(&mut fwd);
        assert!((train.output() - fwd.output()).abs().max() < 1e-6);
        let d = DMatrix::zeros(2, b);
        let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            mlp.backward(&mut fwd, &d, None, true)
        }));
        assert!(refused.is_err());
    }

    #[test]
    fn exported_weights_are_pytorch_layout() {
        // y = W x + b with W read as [out, in] row-major from the export.
        let mut rng = rng();
        let mlp = Mlp::new(&[3, 2], &mut rng);
        let mut t = Tensors::default();
        mlp.export("net", &mut t);
        let w = t.get("net.0.weight", &[2, 3]).unwrap();
        let bias = t.get("net.0.bias", &[2]).unwrap();
        let mut ws = mlp.workspace(1);
        ws.input_mut().copy_from_slice(&[1.0, -2.0, 0.5]);
        mlp.forward(&mut ws);
        for o in 0..2 {
            let y = w[o * 3] - 2.0 * w[o * 3 + 1] + 0.5 * w[o * 3 + 2] + bias[o];
            assert!((ws.output()[o] - y).abs() < 1e-6);
        }
        let mut back = Mlp::new(&[3, 2], &mut rng);
        back.import("net", &t).unwrap();
        assert_eq!(back.params, mlp.params);
    }

    #[test]
    fn concat_rows_interleaves_fields_per_sample() {
        let mut m = DMatrix::zeros(3, 2);
        concat_rows(&mut m, &[(&[1.0, 2.0, 3.0, 4.0], 2), (&[9.0, 8.0], 1)]);
        assert_eq!(m.as_slice(), &[1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
    }
}
