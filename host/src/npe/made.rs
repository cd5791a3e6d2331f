//! MADE conditioner (Germain et al. 2015) with explicit degree masks, as in nflows /
//! sbi (non-random degrees): inputs have degrees 1..=D, hidden units cycle through
//! 1..=D−1, a hidden unit of degree k sees inputs of degree ≤ k, and output i (degree
//! i) sees hidden units of degree < i. So output i depends only on inputs `0..i`.
//!
//! The context (embedding features) enters the first hidden layer through a dense,
//! unmasked layer: `h₁ = act(M₁⊙W₁·x + W_c·c + b₁ + b_c)`.
//!
//! Output layout: `2·D` units, `[0, D)` the shifts μ, `[D, 2D)` the raw log-scales a.

use super::config::Activation;
use super::layers::{Dense, DenseWeights, dense_init, to_vec};
use crate::util::rng::Rng;
use burn::module::{Module, Param};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

/// Degrees of the inputs: `1..=d`.
pub fn input_degrees(d: usize) -> Vec<usize> {
    (1..=d).collect()
}

/// Degrees of a hidden layer of `width` units for `d` inputs (nflows' sequential
/// assignment): `k mod max(1, d−1) + min(1, d−1)`.
pub fn hidden_degrees(width: usize, d: usize) -> Vec<usize> {
    let m = (d.max(2)) - 1;
    let base = d.min(2) - 1;
    (0..width).map(|k| k % m + base).collect()
}

/// Mask `[in][out]`: hidden layers connect `out ≥ in`, the output layer `out > in`.
pub fn mask(in_deg: &[usize], out_deg: &[usize], strict: bool) -> Vec<u8> {
    let mut m = vec![0u8; in_deg.len() * out_deg.len()];
    for (i, &di) in in_deg.iter().enumerate() {
        for (o, &dout) in out_deg.iter().enumerate() {
            let on = if strict { dout > di } else { dout >= di };
            m[i * out_deg.len() + o] = u8::from(on);
        }
    }
    m
}

/// A dense layer whose weight is multiplied by a fixed 0/1 mask.
#[derive(Module, Debug)]
pub struct MaskedDense {
    /// `[in, out]` (entries under a 0 mask are trained but never used).
    pub weight: Param<Tensor<2>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
    /// `[in, out]` 0/1 constant (not a parameter; rebuilt from the degrees).
    pub mask: Tensor<2>,
    /// Degrees of the inputs.
    #[module(skip)]
    pub in_degrees: Vec<usize>,
    /// Degrees of the outputs.
    #[module(skip)]
    pub out_degrees: Vec<usize>,
    /// `out > in` (output layer) rather than `out ≥ in`.
    #[module(skip)]
    pub strict: bool,
}

impl MaskedDense {
    /// PyTorch-default initialisation (U(±1/√in)), or zeros.
    pub fn init(
        in_degrees: Vec<usize>,
        out_degrees: Vec<usize>,
        strict: bool,
        zero: bool,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let (d_in, d_out) = (in_degrees.len(), out_degrees.len());
        let (w, b) = dense_init(d_in, d_out, zero, rng, device);
        let m: Vec<f32> = mask(&in_degrees, &out_degrees, strict)
            .into_iter()
            .map(f32::from)
            .collect();
        Self {
            weight: Param::from_tensor(w),
            bias: Param::from_tensor(b),
            mask: Tensor::from_data(TensorData::new(m, [d_in, d_out]), device),
            in_degrees,
            out_degrees,
            strict,
        }
    }

    /// `[batch, in] → [batch, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val() * self.mask.clone()) + self.bias.val().unsqueeze_dim::<2>(0)
    }

    /// Plain data, `[out][in]`, weight already multiplied by the mask.
    pub fn export(&self) -> DenseWeights {
        let (d_in, d_out) = (self.in_degrees.len(), self.out_degrees.len());
        let w = to_vec(&self.weight.val());
        let m = mask(&self.in_degrees, &self.out_degrees, self.strict);
        let mut weight = vec![0.0f32; d_in * d_out];
        let mut mask_oi = vec![0u8; d_in * d_out];
        for i in 0..d_in {
            for o in 0..d_out {
                let on = m[i * d_out + o];
                mask_oi[o * d_in + i] = on;
                weight[o * d_in + i] = if on == 1 { w[i * d_out + o] } else { 0.0 };
            }
        }
        DenseWeights {
            d_in,
            d_out,
            weight,
            bias: to_vec(&self.bias.val()),
            mask: Some(mask_oi),
        }
    }
}

/// Applies the configured non-linearity.
pub fn activate(x: Tensor<2>, act: Activation) -> Tensor<2> {
    match act {
        Activation::Relu => relu(x),
        Activation::Tanh => x.tanh(),
    }
}

/// One MADE conditioner for `dim` variables with a context.
#[derive(Module, Debug)]
pub struct Made {
    /// Masked `D → H₁`.
    pub input_layer: MaskedDense,
    /// Dense, unmasked `C → H₁` (the context).
    pub context_layer: Dense,
    /// Masked `H_k → H_{k+1}`.
    pub hidden_layers: Vec<MaskedDense>,
    /// Masked (strict) `H_last → 2·D`: shifts then raw log-scales.
    pub output_layer: MaskedDense,
    /// Hidden non-linearity.
    #[module(skip)]
    pub activation: Activation,
    /// Number of autoregressive variables.
    #[module(skip)]
    pub dim: usize,
}

impl Made {
    /// Seeded initialisation; `zero_output` zeroes the output layer (identity transform).
    pub fn init(
        dim: usize,
        context: usize,
        hidden: &[usize],
        activation: Activation,
        zero_output: bool,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let in_deg = input_degrees(dim);
        let first = hidden.first().copied().unwrap_or(1);
        let mut prev = hidden_degrees(first, dim);
        let input_layer =
            MaskedDense::init(in_deg.clone(), prev.clone(), false, false, rng, device);
        let context_layer = Dense::init(context, first, false, rng, device);
        let mut hidden_layers = Vec::new();
        for &w in hidden.iter().skip(1) {
            let next = hidden_degrees(w, dim);
            hidden_layers.push(MaskedDense::init(
                prev.clone(),
                next.clone(),
                false,
                false,
                rng,
                device,
            ));
            prev = next;
        }
        let mut out_deg = in_deg.clone();
        out_deg.extend(in_deg.iter().copied());
        let output_layer = MaskedDense::init(prev, out_deg, true, zero_output, rng, device);
        Self {
            input_layer,
            context_layer,
            hidden_layers,
            output_layer,
            activation,
            dim,
        }
    }

    /// The context's contribution to the first hidden layer, `[batch, H₁]` (computed
    /// once per observation and reused across the autoregressive passes).
    pub fn context_term(&self, context: Tensor<2>) -> Tensor<2> {
        self.context_layer.forward(context)
    }

    /// `(μ, a)`, each `[batch, D]`, from inputs `[batch, D]` and a context term.
    pub fn params(&self, x: Tensor<2>, context_term: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let mut h = activate(self.input_layer.forward(x) + context_term, self.activation);
        for layer in &self.hidden_layers {
            h = activate(layer.forward(h), self.activation);
        }
        let out = self.output_layer.forward(h);
        let d = self.dim;
        (out.clone().narrow(1, 0, d), out.narrow(1, d, d))
    }

    /// Plain data for export.
    pub fn export(&self) -> MadeWeights {
        MadeWeights {
            dim: self.dim,
            activation: self.activation,
            input: self.input_layer.export(),
            context: self.context_layer.export(),
            hidden: self.hidden_layers.iter().map(|l| l.export()).collect(),
            output: self.output_layer.export(),
            input_degrees: self.input_layer.in_degrees.clone(),
            hidden_degrees: std::iter::once(self.input_layer.out_degrees.clone())
                .chain(self.hidden_layers.iter().map(|l| l.out_degrees.clone()))
                .collect(),
            output_degrees: self.output_layer.out_degrees.clone(),
        }
    }
}

/// One MADE as plain data (see the module docs for the formulas and layout).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MadeWeights {
    /// Variables D.
    pub dim: usize,
    /// Hidden non-linearity.
    pub activation: Activation,
    /// Masked `D → H₁`.
    pub input: DenseWeights,
    /// Dense context `C → H₁` (added before the first activation).
    pub context: DenseWeights,
    /// Masked hidden layers.
    pub hidden: Vec<DenseWeights>,
    /// Masked output `H → 2D` (μ then a).
    pub output: DenseWeights,
    /// Input degrees (1..=D).
    pub input_degrees: Vec<usize>,
    /// Degrees of each hidden layer's units.
    pub hidden_degrees: Vec<Vec<usize>>,
    /// Output degrees (1..=D, twice).
    pub output_degrees: Vec<usize>,
}
