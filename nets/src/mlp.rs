//! Multi-layer perceptron: linear layers with ReLU between them, identity output.

use crate::checkpoint::{CheckpointError, Tensors};
use crate::kernels;
use crate::linalg::{self, gemm, gemm_strided, Operand};
use nalgebra::DMatrix;
use rand::Rng;

mod workspace;
use workspace::Scratch;
pub use workspace::{GradScratch, MlpWorkspace};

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

    /// FLOPs of one column's forward products: 2 x inputs x outputs per layer.
    pub fn forward_flops(&self) -> f64 {
        self.sizes
            .windows(2)
            .map(|w| 2.0 * (w[0] * w[1]) as f64)
            .sum()
    }

    /// FLOPs of one column's product in the first layer alone: a backward pass without the
    /// input gradient skips it, one with the gradient of some input rows only does that part.
    pub fn first_layer_flops(&self) -> f64 {
        2.0 * (self.sizes[0] * self.sizes[1]) as f64
    }

    /// FLOPs of one column's backward pass to the weights without the input gradient: every
    /// layer's weight gradient, every layer's input gradient but the first's.
    pub fn weight_backward_flops(&self) -> f64 {
        2.0 * self.forward_flops() - self.first_layer_flops()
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

    /// Forward pass on `ws.input()`; the result is `ws.output()`.
    pub fn forward(&self, ws: &mut MlpWorkspace) {
        let n_out = self.outputs();
        let n_in = ws.input.nrows();
        if let Some(p) = ws.prefix.as_mut() {
            // The shared rows' product, its columns split over the shards' threads.
            let s = self.shape(0);
            let w = Operand::new(
                &self.params[s.weight..][..p.rows * s.outputs],
                s.outputs,
                p.rows,
            );
            let (rows, input) = (p.rows, p.input.as_slice());
            let part = p.input.ncols().div_ceil(ws.shards.len());
            let product = p.product.as_mut_slice();
            crate::parallel::for_each_mut_with_piece(
                &mut ws.shards,
                product,
                part * s.outputs,
                |i, _, y| {
                    let cols = y.len() / s.outputs;
                    if cols == 0 {
                        return;
                    }
                    let x = &input[i * part * rows..][..cols * rows];
                    gemm(1.0, w, Operand::new(x, rows, cols), 0.0, y, s.outputs, cols);
                },
            );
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
        let out = ws.output.as_mut_slice();
        crate::parallel::for_each_mut_with_piece(
            &mut ws.shards,
            out,
            shard_cols * n_out,
            |i, shard, out| {
                let (start, cols) = (i * shard_cols, out.len() / n_out);
                let x = &input[start * n_in..(start + cols) * n_in];
                let prefix = prefix.map(|(rows, product)| (rows, product, start));
                self.forward_shard(&mut shard.scratch, x, out, prefix);
            },
        );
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
                let bias = &self.params[s.bias..s.bias + s.outputs];
                if l < last && skip == 0 {
                    linalg::relu_layer(w, x, bias, y, s.outputs, n, k);
                    continue;
                }
                gemm(
                    1.0,
                    Operand::new(w, s.outputs, k),
                    Operand::new(x, k, n),
                    0.0,
                    y,
                    s.outputs,
                    n,
                );
                if let (0, Some((_, product, first))) = (l, prefix) {
                    kernels::add_periodic_columns(y, product, s.outputs, first + c0);
                }
                if l < last {
                    kernels::add_bias_relu(y, bias);
                } else {
                    kernels::add_bias(y, bias);
                }
            }
        }
    }

    /// Backward pass of the last forward pass, given d loss / d output (`outputs x B`).
    /// Writes the parameter gradients into `grads` (same layout as `params`; what it held
    /// before is overwritten, so callers need not zero it) unless it is `None`; with
    /// `input_grad`, leaves d loss / d input in [`MlpWorkspace::input_grad`].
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
        let (input, shard_cols, b) = (ws.input.as_slice(), ws.shard_cols, ws.batch);
        let with_grads = grads.is_some();
        let rows = ws.input_grad_rows.clone();
        // Shard 0 writes its parameter gradients into `grads` itself; the others into their
        // own buffers, added to `grads` in shard order after the parallel part.
        let first_grads = std::sync::Mutex::new(grads);
        // Each shard writes its columns of the input gradient in place (none without it).
        let dx_all = if input_grad {
            ws.d_input.as_mut_slice()
        } else {
            &mut []
        };
        crate::parallel::for_each_mut_with_piece(
            &mut ws.shards,
            dx_all,
            shard_cols * n_in,
            |i, shard, dx| {
                let start = i * shard_cols;
                let cols = shard_cols.min(b - start);
                let x = &input[start * n_in..(start + cols) * n_in];
                let dy = &d_output.as_slice()[start * n_out..(start + cols) * n_out];
                // Only shard 0 locks it, so the lock is never contended.
                let mut first = (i == 0).then(|| first_grads.lock().unwrap());
                let g = match first.as_mut() {
                    Some(g) => g.as_deref_mut(),
                    None => with_grads.then_some(shard.grads.as_mut_slice()),
                };
                let dx = input_grad.then_some(dx);
                self.backward_shard(&mut shard.scratch, x, dy, g, dx, rows.clone());
            },
        );
        if let Some(g) = first_grads.into_inner().unwrap() {
            let rest = &ws.shards[1..];
            crate::parallel::add_all(g, rest.len(), |k| &rest[k].grads);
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
        let n_in = self.inputs();
        crate::parallel::for_each_mut_with_piece(
            &mut ws.shards,
            ws.d_input.as_mut_slice(),
            shard_cols * n_in,
            |i, shard, dx| {
                let start = i * shard_cols;
                let n = dx.len() / n_in;
                let dy = &d_output.as_slice()[start * n_out..(start + n) * n_out];
                self.input_grad_shard(&mut shard.scratch, dy, share(i), start, dx, rows.clone());
            },
        );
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
        let n_in = self.inputs();
        for col in d_input.chunks_exact_mut(n_in) {
            col[input_rows.clone()].fill(0.0);
        }
        let Scratch {
            hidden,
            delta,
            delta_prev,
            ..
        } = scratch;
        let r = input_rows.clone();
        let scratch = (&mut *delta, &mut *delta_prev);
        self.input_grad_blocks(
            hidden,
            scratch,
            d_output,
            cols,
            first,
            r.clone(),
            |block, dx| {
                for (k, &c) in block.iter().enumerate() {
                    let c = c - first;
                    d_input[c * n_in + r.start..c * n_in + r.end]
                        .copy_from_slice(&dx[k * r.len()..(k + 1) * r.len()]);
                }
            },
        );
    }

    /// The input gradient through the columns `cols` (strictly increasing) of the last
    /// forward pass on the one-shard workspace `ws`, from `d_output` (`outputs x B`), with
    /// the backward buffers `scratch` lent by any workspace of the same network shape and
    /// batch ([`MlpWorkspace::lend_grad_scratch`]): column k of `out` (`rows x cols.len()`
    /// for the rows of [`MlpWorkspace::set_input_grad_rows`]) gets column `cols[k]`'s. Two
    /// threads can so share the columns of one network's pass, each with its own scratch
    /// (the twin critics' min-Q gradient splits its columns evenly this way, whichever
    /// critic is the smaller on more of them).
    pub fn input_grad_columns_into(
        &self,
        ws: &MlpWorkspace,
        scratch: &mut GradScratch,
        d_output: &DMatrix<f32>,
        cols: &[usize],
        out: &mut [f32],
    ) {
        let b = ws.batch;
        assert_eq!(ws.shards.len(), 1, "a one-shard workspace");
        assert!(
            ws.shards[0].scratch.for_backward,
            "backward on a forward-only workspace (made by Mlp::forward_workspace)"
        );
        assert_eq!(d_output.shape(), (self.outputs(), b), "d_output shape");
        assert!(
            cols.windows(2).all(|w| w[0] < w[1]) && cols.last().is_none_or(|&c| c < b),
            "columns must be increasing and below the batch size {b}"
        );
        let r = ws.input_grad_rows.clone();
        assert_eq!(out.len(), r.len() * cols.len(), "output size");
        let widest = self.sizes.iter().max().copied().unwrap_or(0);
        let needed = widest * BLOCK_COLS.min(b);
        assert!(
            scratch.delta.len() >= needed && scratch.delta_prev.len() >= needed,
            "scratch lent by a workspace of another shape"
        );
        let hidden = &ws.shards[0].scratch.hidden;
        let mut written = 0;
        let bufs = (&mut scratch.delta, &mut scratch.delta_prev);
        self.input_grad_blocks(hidden, bufs, d_output.as_slice(), cols, 0, r, |_, dx| {
            out[written..written + dx.len()].copy_from_slice(dx);
            written += dx.len();
        });
    }

    /// The input gradient's passes over `cols` in blocks of [`BLOCK_COLS`]: `d_output` and
    /// `hidden` hold the columns from `first` on, and `emit(block, dx)` receives each
    /// block's gradient in the rows `input_rows`, column after column.
    #[allow(clippy::too_many_arguments)]
    fn input_grad_blocks(
        &self,
        hidden: &[DMatrix<f32>],
        (delta, delta_prev): (&mut Vec<f32>, &mut Vec<f32>),
        d_output: &[f32],
        cols: &[usize],
        first: usize,
        input_rows: std::ops::Range<usize>,
        mut emit: impl FnMut(&[usize], &[f32]),
    ) {
        let n_out = self.outputs();
        let last = self.layers() - 1;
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
            // First layer: only the rows asked for, into a compact block.
            let s = self.shape(0);
            let r = &input_rows;
            let w_rows = &self.params[s.weight + r.start * s.outputs..][..r.len() * s.outputs];
            let w_rows = Operand::new(w_rows, s.outputs, r.len()).t();
            let dy = Operand::new(&delta[..s.outputs * n], s.outputs, n);
            let dx = &mut delta_prev[..r.len() * n];
            gemm(1.0, w_rows, dy, 0.0, dx, r.len(), n);
            emit(block, dx);
        }
    }

    /// Backward pass of one shard, block by block: `input` and `d_output` are the shard's
    /// columns of the workspace input and of d loss / d output. The first block writes the
    /// parameter gradients, the later ones add to them.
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
        if cols == 0 {
            if let Some(g) = grads {
                g.fill(0.0);
            }
            return;
        }
        let last = self.layers() - 1;
        let Scratch {
            hidden,
            delta,
            delta_prev,
            ..
        } = scratch;
        for c0 in (0..cols).step_by(BLOCK_COLS) {
            let n = BLOCK_COLS.min(cols - c0);
            // 0 in the first block: its products overwrite what `grads` held.
            let keep = if c0 == 0 { 0.0 } else { 1.0 };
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
                    // dW = keep dW + dy x^T (out x in, column-major like W).
                    gemm(
                        1.0,
                        Operand::new(dy, s.outputs, n),
                        Operand::new(x, s.inputs, n).t(),
                        keep,
                        &mut g[s.weight..s.bias],
                        s.outputs,
                        s.inputs,
                    );
                    let db = &mut g[s.bias..s.bias + s.outputs];
                    if keep == 0.0 {
                        db.fill(0.0);
                    }
                    kernels::add_column_sums(db, dy);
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
        // Every layer is found and shaped right before any is written: a failed import
        // leaves the network as it was.
        let found = (0..self.layers())
            .map(|l| {
                let s = self.shape(l);
                let w = tensors.get(&format!("{prefix}.{l}.weight"), &[s.outputs, s.inputs])?;
                let b = tensors.get(&format!("{prefix}.{l}.bias"), &[s.outputs])?;
                Ok((s, w, b))
            })
            .collect::<Result<Vec<_>, CheckpointError>>()?;
        for (s, w, b) in found {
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
pub(crate) mod tests;
