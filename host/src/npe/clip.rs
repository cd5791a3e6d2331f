//! Global-norm gradient clipping, as PyTorch's `clip_grad_norm_` (used by sbi):
//! the L2 norm over all parameters' gradients together; if it exceeds `max_norm`,
//! every gradient is multiplied by `max_norm / (norm + 1e-6)`. (burn's own clipping
//! acts per parameter.)

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    parts: Vec<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.parts.push(g.square().sum());
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads
                .register::<D>(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// Global L2 norm of the gradients of `module`'s parameters.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f64 {
    let mut v = SquaredNorm {
        grads,
        parts: Vec::new(),
    };
    module.visit(&mut v);
    if v.parts.is_empty() {
        return 0.0;
    }
    let total: f32 = Tensor::cat(v.parts, 0).sum().into_scalar();
    (total as f64).sqrt()
}

/// Clips in place; returns the norm before clipping (NaN/inf norms leave the
/// gradients unchanged, as PyTorch does without `error_if_nonfinite`).
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let norm = global_norm(module, grads);
    let coef = max_norm / (norm + 1e-6);
    if norm.is_finite() && coef < 1.0 {
        let mut s = Scale {
            grads,
            factor: coef,
        };
        module.visit(&mut s);
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::npe::layers::Dense;
    use crate::util::rng::Rng;
    use burn::tensor::{Device, TensorData};

    fn grads_of(layer: &Dense, scale: f32, dev: &Device) -> GradientsParams {
        // loss = scale · Σ (x·W + b) with x = [1, 2, 3]: ∂/∂W[i][o] = scale·x_i, ∂/∂b = scale.
        let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 3]), dev);
        let loss = layer.forward(x).sum().mul_scalar(scale);
        GradientsParams::from_grads(loss.backward(), layer)
    }

    fn flat(layer: &Dense, g: &GradientsParams) -> Vec<f32> {
        let mut v = g
            .get::<2>(layer.weight.id)
            .map(|t| t.into_data().try_to_vec::<f32>().unwrap_or_default())
            .unwrap_or_default();
        v.extend(
            g.get::<1>(layer.bias.id)
                .map(|t| t.into_data().try_to_vec::<f32>().unwrap_or_default())
                .unwrap_or_default(),
        );
        v
    }

    #[test]
    fn global_norm_clipping_scales_all_gradients_together() {
        let dev = Device::flex().autodiff();
        let layer = Dense::init(3, 2, false, &mut Rng::new(1), &dev);
        // Per output: x (3 weights) and 1 bias → Σ g² = 2·(1 + 4 + 9 + 1)·scale².
        let scale = 2.0f32;
        let want = (2.0f64 * 15.0).sqrt() * scale as f64;
        let mut g = grads_of(&layer, scale, &dev);
        let before = flat(&layer, &g);
        let norm = clip_global_norm(&layer, &mut g, 1.0);
        assert!((norm - want).abs() < 1e-5 * want, "norm {norm} vs {want}");
        let after = flat(&layer, &g);
        let new_norm = after
            .iter()
            .map(|v| (*v as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((new_norm - 1.0).abs() < 1e-5, "clipped norm {new_norm}");
        // Same direction: every component scaled by the same factor (PyTorch's
        // max_norm / (norm + 1e-6)).
        let f = 1.0 / (want + 1e-6);
        for (a, b) in before.iter().zip(&after) {
            assert!(((*a as f64) * f - *b as f64).abs() < 1e-6);
        }
        // Below the bound nothing changes.
        let mut g = grads_of(&layer, 0.01, &dev);
        let before = flat(&layer, &g);
        clip_global_norm(&layer, &mut g, 1.0);
        assert_eq!(before, flat(&layer, &g));
    }
}
