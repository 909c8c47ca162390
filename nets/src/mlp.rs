//! Multi-layer perceptron: linear layers with ReLU between them, identity output.

use crate::checkpoint::{CheckpointError, Tensors};
use crate::linalg::{gemm, Operand};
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

/// Activations and backward buffers for one batch size, reused across steps so that
/// training allocates nothing per step.
#[derive(Debug, Clone)]
pub struct MlpWorkspace {
    batch: usize,
    /// `acts[0]` is the input; `acts[l + 1]` the output of layer l (after ReLU if hidden).
    acts: Vec<DMatrix<f32>>,
    /// Gradient w.r.t. the output of the current layer, and of its input (ping-pong).
    delta: DMatrix<f32>,
    delta_prev: DMatrix<f32>,
    d_input: DMatrix<f32>,
}

impl MlpWorkspace {
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The input matrix (`inputs x B`) to fill before [`Mlp::forward`].
    pub fn input_mut(&mut self) -> &mut DMatrix<f32> {
        &mut self.acts[0]
    }

    pub fn input(&self) -> &DMatrix<f32> {
        &self.acts[0]
    }

    /// The output of the last forward pass (`outputs x B`).
    pub fn output(&self) -> &DMatrix<f32> {
        self.acts.last().expect("an MLP has layers")
    }

    /// After [`Mlp::backward`] with `input_grad`: d loss / d input (`inputs x B`).
    pub fn input_grad(&self) -> &DMatrix<f32> {
        &self.d_input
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

    pub fn workspace(&self, batch: usize) -> MlpWorkspace {
        let widest = *self.sizes.iter().max().unwrap();
        MlpWorkspace {
            batch,
            acts: self
                .sizes
                .iter()
                .map(|&s| DMatrix::zeros(s, batch))
                .collect(),
            delta: DMatrix::zeros(widest, batch),
            delta_prev: DMatrix::zeros(widest, batch),
            d_input: DMatrix::zeros(self.inputs(), batch),
        }
    }

    /// Forward pass on `ws.input()`; the result is `ws.output()`.
    pub fn forward(&self, ws: &mut MlpWorkspace) {
        let b = ws.batch;
        for l in 0..self.layers() {
            let s = self.shape(l);
            let (before, after) = ws.acts.split_at_mut(l + 1);
            let x = &before[l];
            let y = &mut after[0];
            let bias = &self.params[s.bias..s.bias + s.outputs];
            for col in y.as_mut_slice().chunks_exact_mut(s.outputs) {
                col.copy_from_slice(bias);
            }
            // W is [out, in] row-major = a column-major (in x out) matrix read transposed.
            let w = Operand::new(&self.params[s.weight..s.bias], s.inputs, s.outputs).t();
            gemm(
                1.0,
                w,
                Operand::new(x.as_slice(), s.inputs, b),
                1.0,
                y.as_mut_slice(),
                s.outputs,
                b,
            );
            if l + 1 < self.layers() {
                for v in y.as_mut_slice() {
                    *v = v.max(0.0);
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
        mut grads: Option<&mut [f32]>,
        input_grad: bool,
    ) {
        let b = ws.batch;
        assert_eq!(d_output.shape(), (self.outputs(), b), "d_output shape");
        if let Some(g) = grads.as_deref() {
            assert_eq!(g.len(), self.params.len(), "gradient buffer size");
        }
        ws.delta.as_mut_slice()[..self.outputs() * b].copy_from_slice(d_output.as_slice());
        for l in (0..self.layers()).rev() {
            let s = self.shape(l);
            let dy = &ws.delta.as_slice()[..s.outputs * b];
            if let Some(g) = grads.as_deref_mut() {
                let x = ws.acts[l].as_slice();
                // dW[o, i] += sum_b dy[o, b] x[i, b]; stored row-major = column-major (in x out),
                // so compute dW^T = x dy^T.
                gemm(
                    1.0,
                    Operand::new(x, s.inputs, b),
                    Operand::new(dy, s.outputs, b).t(),
                    1.0,
                    &mut g[s.weight..s.bias],
                    s.inputs,
                    s.outputs,
                );
                let db = &mut g[s.bias..s.bias + s.outputs];
                for col in dy.chunks_exact(s.outputs) {
                    for (d, v) in db.iter_mut().zip(col) {
                        *d += v;
                    }
                }
            }
            if l == 0 && !input_grad {
                break;
            }
            let w = Operand::new(&self.params[s.weight..s.bias], s.inputs, s.outputs);
            let dx = if l == 0 {
                ws.d_input.as_mut_slice()
            } else {
                &mut ws.delta_prev.as_mut_slice()[..s.inputs * b]
            };
            gemm(1.0, w, Operand::new(dy, s.outputs, b), 0.0, dx, s.inputs, b);
            if l > 0 {
                // ReLU backward, branchless (a data-dependent branch here costs ~35%).
                let h = ws.acts[l].as_slice();
                for (d, &hv) in dx.iter_mut().zip(h) {
                    *d *= (hv > 0.0) as u8 as f32;
                }
                std::mem::swap(&mut ws.delta, &mut ws.delta_prev);
            }
        }
    }

    /// Named tensors in PyTorch's naming and layout (`{prefix}.{l}.weight` is `[out, in]`).
    pub fn export(&self, prefix: &str, out: &mut Tensors) {
        for l in 0..self.layers() {
            let s = self.shape(l);
            out.insert(
                format!("{prefix}.{l}.weight"),
                vec![s.outputs, s.inputs],
                self.params[s.weight..s.bias].to_vec(),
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
            self.params[s.weight..s.bias].copy_from_slice(w);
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
        let w0 = DMatrix::from_row_slice(5, 3, &mlp.params[0..15]);
        let b0 = nalgebra::DVector::from_column_slice(&mlp.params[15..20]);
        let w1 = DMatrix::from_row_slice(2, 5, &mlp.params[20..30]);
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
        let eps = 1e-3;
        for (i, &grad) in grads.iter().enumerate() {
            let orig = mlp.params[i];
            mlp.params[i] = orig + eps;
            let up = loss(&mlp, &mut ws, &r);
            mlp.params[i] = orig - eps;
            let down = loss(&mlp, &mut ws, &r);
            mlp.params[i] = orig;
            let fd = (up - down) / (2.0 * eps as f64);
            assert!(
                (fd - grad as f64).abs() < 2e-3 + 1e-2 * fd.abs(),
                "param {i}: fd {fd} vs {grad}"
            );
        }
        for k in 0..x.len() {
            let mut xp = x.clone();
            xp[k] += eps;
            ws.input_mut().copy_from(&xp);
            let up = loss(&mlp, &mut ws, &r);
            xp[k] -= 2.0 * eps;
            ws.input_mut().copy_from(&xp);
            let down = loss(&mlp, &mut ws, &r);
            let fd = (up - down) / (2.0 * eps as f64);
            assert!(
                (fd - input_grad[k] as f64).abs() < 2e-3 + 1e-2 * fd.abs(),
                "input {k}: fd {fd} vs {}",
                input_grad[k]
            );
        }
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
    fn concat_rows_interleaves_fields_per_sample() {
        let mut m = DMatrix::zeros(3, 2);
        concat_rows(&mut m, &[(&[1.0, 2.0, 3.0, 4.0], 2), (&[9.0, 8.0], 1)]);
        assert_eq!(m.as_slice(), &[1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
    }
}
