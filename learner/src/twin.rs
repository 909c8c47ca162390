//! Twin critics Q1, Q2 with Polyak targets (Fujimoto et al. 2018), shared by SAC and RIS:
//! forward passes that take the minimum of the pair, the regression step onto a target, and
//! the gradient of min_i Q_i with respect to the action.

use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, polyak, Adam, Mlp, MlpWorkspace};
use rand::Rng;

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
    d_q: DMatrix<f32>,
    /// After [`TwinCritic::min_q_action_grad`]: the gradient w.r.t. the actions (`A x B`).
    pub d_action: DMatrix<f32>,
}

impl TwinWorkspace {
    pub fn batch(&self) -> usize {
        self.d_q.ncols()
    }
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

    pub fn workspace(&self, batch: usize) -> TwinWorkspace {
        TwinWorkspace {
            ws: [self.nets[0].workspace(batch), self.nets[1].workspace(batch)],
            d_q: DMatrix::zeros(1, batch),
            d_action: DMatrix::zeros(self.dims.act, batch),
        }
    }

    /// Buffers for forward passes only ([`Self::target_min`], [`Self::online_min`]).
    pub fn forward_workspace(&self, batch: usize) -> TwinWorkspace {
        TwinWorkspace {
            ws: [
                self.nets[0].forward_workspace(batch),
                self.nets[1].forward_workspace(batch),
            ],
            d_q: DMatrix::zeros(1, batch),
            d_action: DMatrix::zeros(self.dims.act, batch),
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
        for (net, w) in nets.iter().zip(ws.ws.iter_mut()) {
            concat_rows(w.input_mut(), &[(obs, d.obs), (act, d.act), (goal, d.goal)]);
            net.forward(w);
        }
    }

    fn min_into(ws: &TwinWorkspace, out: &mut [f32]) {
        let (q1, q2) = (ws.ws[0].output().as_slice(), ws.ws[1].output().as_slice());
        for ((o, a), b) in out.iter_mut().zip(q1).zip(q2) {
            *o = a.min(*b);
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

    /// One Adam step of each critic on L = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2.
    /// Returns (L, mean Q).
    pub fn regress(
        &mut self,
        ws: &mut TwinWorkspace,
        obs: &[f32],
        act: &[f32],
        goal: &[f32],
        y: &[f32],
    ) -> (f32, f32) {
        self.forward_pair(false, ws, obs, act, goal);
        let inv_b = 1.0 / y.len() as f32;
        let (mut loss, mut q_sum) = (0.0, 0.0);
        for i in 0..2 {
            for ((&q, d), &t) in ws.ws[i].output().iter().zip(ws.d_q.iter_mut()).zip(y) {
                let err = q - t;
                loss += 0.5 * err * err * inv_b;
                q_sum += q;
                *d = err * inv_b;
            }
            self.grads[i].fill(0.0);
            self.nets[i].backward(&mut ws.ws[i], &ws.d_q, Some(&mut self.grads[i]), false);
            self.opts[i].step(&mut self.nets[i].params, &self.grads[i]);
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
        let b = ws.batch();
        let (mut q_min_sum, d) = (0.0, self.dims);
        ws.d_action.fill(0.0);
        for i in 0..2 {
            let (qi, qo) = (
                ws.ws[i].output().as_slice(),
                ws.ws[1 - i].output().as_slice(),
            );
            for j in 0..b {
                let is_min = if i == 0 {
                    qi[j] <= qo[j]
                } else {
                    qi[j] < qo[j]
                };
                ws.d_q[j] = if is_min { coeff } else { 0.0 };
                if is_min {
                    q_min_sum += qi[j];
                }
            }
            self.nets[i].backward(&mut ws.ws[i], &ws.d_q, None, true);
            let dx = ws.ws[i].input_grad();
            for j in 0..b {
                for k in 0..d.act {
                    ws.d_action[(k, j)] += dx[(d.obs + k, j)];
                }
            }
        }
        q_min_sum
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
        }
    }

    pub fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        for i in 0..2 {
            self.nets[i].import(&format!("critic{}", i + 1), tensors)?;
            self.targets[i].import(&format!("critic{}_target", i + 1), tensors)?;
        }
        Ok(())
    }
}
