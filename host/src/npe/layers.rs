//! Building blocks with explicit, seeded initialisation and plain-data weight access
//! (for export): dense and 1D convolution layers.

use crate::util::rng::Rng;
use burn::module::{Module, Param};
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// A tensor of `shape` with entries U(−bound, bound) from `rng`.
pub fn uniform_tensor<const D: usize>(
    shape: [usize; D],
    bound: f64,
    rng: &mut Rng,
    device: &Device,
) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| rng.uniform_range(-bound, bound) as f32)
        .collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Weight `[d_in, d_out]` and bias `[d_out]` with PyTorch's default init
/// U(±1/√d_in), or zeros: shared by [`Dense`] and the masked MADE layers.
pub fn dense_init(
    d_in: usize,
    d_out: usize,
    zero: bool,
    rng: &mut Rng,
    device: &Device,
) -> (Tensor<2>, Tensor<1>) {
    if zero {
        return (
            Tensor::zeros([d_in, d_out], device),
            Tensor::zeros([d_out], device),
        );
    }
    let bound = 1.0 / (d_in as f64).sqrt();
    (
        uniform_tensor([d_in, d_out], bound, rng, device),
        uniform_tensor([d_out], bound, rng, device),
    )
}

/// Reads a tensor back as `f32` values (row-major).
pub fn to_vec<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.to_data().try_to_vec::<f32>().unwrap_or_default()
}

/// `y = x·W + b`, `W` stored `[in, out]` (burn's convention).
#[derive(Module, Debug)]
pub struct Dense {
    /// `[in, out]`.
    pub weight: Param<Tensor<2>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
}

impl Dense {
    /// PyTorch's default init: weight and bias U(±1/√in); `zero` gives all zeros.
    pub fn init(d_in: usize, d_out: usize, zero: bool, rng: &mut Rng, device: &Device) -> Self {
        let (w, b) = dense_init(d_in, d_out, zero, rng, device);
        Self {
            weight: Param::from_tensor(w),
            bias: Param::from_tensor(b),
        }
    }

    /// `[batch, in] → [batch, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val()) + self.bias.val().unsqueeze_dim::<2>(0)
    }

    /// `(in, out)`.
    pub fn dims(&self) -> (usize, usize) {
        let [i, o] = self.weight.val().dims();
        (i, o)
    }

    /// Plain-data weights: `[out][in]` row-major (the usual export layout) and bias.
    pub fn export(&self) -> DenseWeights {
        let (d_in, d_out) = self.dims();
        let w = to_vec(&self.weight.val());
        let mut out_in = vec![0.0f32; d_in * d_out];
        for i in 0..d_in {
            for o in 0..d_out {
                out_in[o * d_in + i] = w[i * d_out + o];
            }
        }
        DenseWeights {
            d_in,
            d_out,
            weight: out_in,
            bias: to_vec(&self.bias.val()),
            mask: None,
        }
    }
}

/// A dense layer's weights as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DenseWeights {
    /// Inputs.
    pub d_in: usize,
    /// Outputs.
    pub d_out: usize,
    /// `[d_out][d_in]`, row-major (already multiplied by the mask for MADE layers).
    pub weight: Vec<f32>,
    /// `[d_out]`.
    pub bias: Vec<f32>,
    /// MADE connectivity `[d_out][d_in]` (1 = connected), `None` for dense layers.
    pub mask: Option<Vec<u8>>,
}

/// Unpadded 1D convolution, weight `[out, in, kernel]`.
#[derive(Module, Debug)]
pub struct Conv1dLayer {
    /// `[out, in, kernel]`.
    pub weight: Param<Tensor<3>>,
    /// `[out]`.
    pub bias: Param<Tensor<1>>,
    /// Stride.
    pub stride: usize,
}

impl Conv1dLayer {
    /// PyTorch's default init: U(±1/√(in·kernel)).
    pub fn init(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let bound = 1.0 / ((c_in * kernel) as f64).sqrt();
        Self {
            weight: Param::from_tensor(uniform_tensor([c_out, c_in, kernel], bound, rng, device)),
            bias: Param::from_tensor(uniform_tensor([c_out], bound, rng, device)),
            stride,
        }
    }

    /// `[batch, in, len] → [batch, out, (len − kernel)/stride + 1]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        conv1d(
            x,
            self.weight.val(),
            Some(self.bias.val()),
            ConvOptions::new([self.stride], [0], [1], 1),
        )
    }

    /// Plain-data weights.
    pub fn export(&self) -> ConvWeights {
        let [c_out, c_in, kernel] = self.weight.val().dims();
        ConvWeights {
            c_in,
            c_out,
            kernel,
            stride: self.stride,
            weight: to_vec(&self.weight.val()),
            bias: to_vec(&self.bias.val()),
        }
    }
}

/// A convolution's weights as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ConvWeights {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// `[c_out][c_in][kernel]`, row-major.
    pub weight: Vec<f32>,
    /// `[c_out]`.
    pub bias: Vec<f32>,
}
