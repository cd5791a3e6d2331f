//! Masked autoregressive flow (Papamakarios et al. 2017) over the standardised
//! biomarkers, conditioned on the embedding context.
//!
//! Direction data → noise (density evaluation, one pass per transform): for transform
//! t with conditioner outputs (μ, a) on its input x,
//! `α = B·tanh(a/B)`, `z_i = (x_i − μ_i(x_<i))·exp(−α_i)`, `log|det| = −Σ α_i`;
//! between transforms the variables are reordered, `x'_j = x_{perm[j]}`.
//! The base is the standard normal, so
//! `log q(θ|c) = −½‖z‖² − (D/2)·ln 2π − Σ_t Σ_i α_i`.
//!
//! Sampling inverts each transform with D conditioner passes: starting from x = 0,
//! `x ← z·exp(α(x)) + μ(x)` makes column i exact after pass i.

use super::config::{FlowConfig, Permutation};
use super::made::{Made, MadeWeights};
use crate::util::rng::Rng;
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};

/// ½·ln(2π).
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// The flow.
#[derive(Module, Debug)]
pub struct Maf {
    /// One conditioner per transform, applied in order on the data → noise path.
    pub mades: Vec<Made>,
    /// `perms[t]` reorders the output of transform t before transform t + 1.
    #[module(skip)]
    pub perms: Vec<Vec<usize>>,
    /// Soft bound B of the log-scale.
    #[module(skip)]
    pub log_scale_bound: f64,
    /// Variables D.
    #[module(skip)]
    pub dim: usize,
}

impl Maf {
    /// Seeded initialisation for `dim` variables and a context of `context` features.
    pub fn init(
        cfg: &FlowConfig,
        dim: usize,
        context: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let mades = (0..cfg.transforms)
            .map(|_| {
                Made::init(
                    dim,
                    context,
                    &cfg.hidden,
                    cfg.activation,
                    cfg.zero_init_output,
                    rng,
                    device,
                )
            })
            .collect();
        let perms = (1..cfg.transforms)
            .map(|_| match cfg.permutation {
                Permutation::Reverse => (0..dim).rev().collect(),
                Permutation::Random => {
                    let mut p: Vec<usize> = (0..dim).collect();
                    rng.shuffle(&mut p);
                    p
                }
            })
            .collect();
        Self {
            mades,
            perms,
            log_scale_bound: cfg.log_scale_bound,
            dim,
        }
    }

    fn index(perm: &[usize], device: &Device) -> Tensor<1, Int> {
        let v: Vec<i64> = perm.iter().map(|&p| p as i64).collect();
        Tensor::from_data(TensorData::new(v, [perm.len()]), device)
    }

    fn inverse_perm(perm: &[usize]) -> Vec<usize> {
        let mut inv = vec![0; perm.len()];
        for (j, &p) in perm.iter().enumerate() {
            inv[p] = j;
        }
        inv
    }

    fn alpha(&self, a: Tensor<2>) -> Tensor<2> {
        let b = self.log_scale_bound;
        a.div_scalar(b).tanh().mul_scalar(b)
    }

    /// Data → noise: `(z, log|det ∂z/∂θ|)`, shapes `[batch, D]` and `[batch]`.
    pub fn forward(&self, theta: Tensor<2>, context: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let device = theta.device();
        let [b, _] = theta.dims();
        let mut x = theta;
        let mut logdet: Tensor<1> = Tensor::zeros([b], &device);
        for (t, made) in self.mades.iter().enumerate() {
            if t > 0 {
                x = x.select(1, Self::index(&self.perms[t - 1], &device));
            }
            let ct = made.context_term(context.clone());
            let (mu, a) = made.params(x.clone(), ct);
            let alpha = self.alpha(a);
            x = (x - mu) * alpha.clone().neg().exp();
            logdet = logdet - alpha.sum_dim(1).squeeze_dim::<1>(1);
        }
        (x, logdet)
    }

    /// `log q(θ | c)` per row, `[batch]`.
    pub fn log_prob(&self, theta: Tensor<2>, context: Tensor<2>) -> Tensor<1> {
        let (z, logdet) = self.forward(theta, context);
        standard_normal_log_prob(z) + logdet
    }

    /// Noise → data for given base draws `z` (`[batch, D]`): `(θ, log q(θ | c))`.
    pub fn inverse(&self, z: Tensor<2>, context: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let device = z.device();
        let [b, d] = z.dims();
        let base = standard_normal_log_prob(z.clone());
        let mut sum_alpha: Tensor<1> = Tensor::zeros([b], &device);
        let mut x = z;
        for (t, made) in self.mades.iter().enumerate().rev() {
            let ct = made.context_term(context.clone());
            let mut y: Tensor<2> = Tensor::zeros([b, d], &device);
            let mut last_alpha = None;
            for _ in 0..d {
                let (mu, a) = made.params(y, ct.clone());
                let alpha = self.alpha(a);
                y = x.clone() * alpha.clone().exp() + mu;
                last_alpha = Some(alpha);
            }
            if let Some(alpha) = last_alpha {
                sum_alpha = sum_alpha + alpha.sum_dim(1).squeeze_dim::<1>(1);
            }
            x = y;
            if t > 0 {
                let inv = Self::inverse_perm(&self.perms[t - 1]);
                x = x.select(1, Self::index(&inv, &device));
            }
        }
        (x, base - sum_alpha)
    }

    /// Draws `n` samples per context row with base noise from `rng`: rows are
    /// `[ctx₀ × n, ctx₁ × n, …]`; returns `(θ [rows·n, D], log q [rows·n])`.
    pub fn sample(&self, context: Tensor<2>, n: usize, rng: &mut Rng) -> (Tensor<2>, Tensor<1>) {
        let device = context.device();
        let [rows, c] = context.dims();
        let ctx = context
            .unsqueeze_dim::<3>(1)
            .repeat_dim(1, n)
            .reshape([rows * n, c]);
        let z: Vec<f32> = (0..rows * n * self.dim)
            .map(|_| rng.normal() as f32)
            .collect();
        let z = Tensor::from_data(TensorData::new(z, [rows * n, self.dim]), &device);
        self.inverse(z, ctx)
    }

    /// Plain data for export.
    pub fn export(&self) -> MafWeights {
        MafWeights {
            dim: self.dim,
            log_scale_bound: self.log_scale_bound,
            transforms: self.mades.iter().map(|m| m.export()).collect(),
            perms: self.perms.clone(),
        }
    }
}

/// `log N(z; 0, I)` per row.
pub fn standard_normal_log_prob(z: Tensor<2>) -> Tensor<1> {
    let [_, d] = z.dims();
    z.square()
        .sum_dim(1)
        .squeeze_dim::<1>(1)
        .mul_scalar(-0.5)
        .sub_scalar(d as f64 * HALF_LN_2PI)
}

/// The flow as plain data (formulas in the module docs).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MafWeights {
    /// Variables D.
    pub dim: usize,
    /// Soft bound B: α = B·tanh(a/B).
    pub log_scale_bound: f64,
    /// Conditioners in data → noise order.
    pub transforms: Vec<MadeWeights>,
    /// `perms[t]`: `x'_j = x_{perm[j]}` between transforms t and t + 1.
    pub perms: Vec<Vec<usize>>,
}
