//! The firmware side of `cardiotwin export-model` (feature `export`, std; never in a
//! board image): the f32 model description the host converts its trained network
//! into ([`FloatModel`]), quantisation to `.ctm` bytes ([`quantize`]), and the f32
//! reference posterior ([`float_posterior`]) that draws the same base noise as the
//! integer path, for fidelity tests.
//!
//! Layout conventions (the host's): convolutions `[out][in][k]`, dense layers
//! `[out][in]` (MADE weights already masked), CNN features flattened `[channel][time]`
//! per signal and concatenated in model order; MADE outputs `[μ(0..D), a(D..2D)]`,
//! α = B·tanh(a/B); data → noise `z = (x − μ(x))·exp(−α(x))`, with `x'_j =
//! x_{perms[t−1][j]}` before transform `t > 0`; base N(0, I).

mod float;
mod guard;
mod optq;
mod quant;
pub mod synthetic;

use alloc::string::String;
use alloc::vec::Vec;
use cardiotwin_shared::{Conditioning, SignalConfig, SignalKind};

pub use float::{float_features, float_features_scalars, float_posterior, float_posterior_scalars};
pub use guard::{GuardSpec, fit_guard, guard_distance, with_threshold};
pub use quant::quantize;

/// One convolution (no padding), ReLU after it.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatConv {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// `[c_out][c_in][kernel]`.
    pub weight: Vec<f32>,
    /// `[c_out]`.
    pub bias: Vec<f32>,
}

/// One signal's CNN: ReLU after every convolution, a max-pool (kernel = stride =
/// `pool_kernel`, floor) after `pool_after` convolutions (after the last if
/// `pool_after == convs.len()`), features flattened `[channel][time]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatCnn {
    /// Convolutions in order.
    pub convs: Vec<FloatConv>,
    /// The pool comes after this many convolutions.
    pub pool_after: usize,
    /// Pool kernel.
    pub pool_kernel: usize,
}

/// A dense layer `y = W·x + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatDense {
    /// Inputs.
    pub d_in: usize,
    /// Outputs.
    pub d_out: usize,
    /// `[d_out][d_in]` (already masked for MADE layers).
    pub weight: Vec<f32>,
    /// `[d_out]`.
    pub bias: Vec<f32>,
}

/// One MADE conditioner (ReLU): `h₁ = relu(input·x + b_in + context·c + b_ctx)`,
/// `h_{k+1} = relu(hidden[k]·h_k + b)`, `output·h_last + b = [μ(0..D), a(D..2D)]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatMade {
    /// Masked `D → H₁`.
    pub input: FloatDense,
    /// Dense `context → H₁`.
    pub context: FloatDense,
    /// Masked hidden layers.
    pub hidden: Vec<FloatDense>,
    /// Masked `H_last → 2D`.
    pub output: FloatDense,
    /// `1..=D`.
    pub input_degrees: Vec<usize>,
    /// Degrees of each hidden layer's units (input layer first).
    pub hidden_degrees: Vec<Vec<usize>>,
    /// `(i mod D) + 1` for `i < 2D`.
    pub output_degrees: Vec<usize>,
}

/// The flow.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatFlow {
    /// Variables D.
    pub dim: usize,
    /// B in α = B·tanh(a/B).
    pub log_scale_bound: f32,
    /// Conditioners, data → noise order.
    pub transforms: Vec<FloatMade>,
    /// `perms[t]`: `x'_j = x_{perm[j]}` between transforms t and t + 1.
    pub perms: Vec<Vec<usize>>,
}

/// One biomarker: `z = (g(θ) − mean) / std`, `g = ln` if `log`.
#[derive(Debug, Clone, PartialEq)]
pub struct BiomarkerSpec {
    /// Key.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Standardised on the log scale.
    pub log: bool,
    /// Mean of g(θ).
    pub mean: f32,
    /// Std of g(θ).
    pub std: f32,
}

/// The trained model in f32, as the host exports it.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatModel {
    /// Inputs, combination order.
    pub signals: Vec<SignalKind>,
    /// Preprocessing per input (affine scaling included).
    pub preprocess: Vec<SignalConfig>,
    /// Conditioning per input (between baseline removal and the affine scaling), or
    /// empty: every input [`Conditioning::KEEP`] (a version-3 model). Each input whose
    /// condition hands a scalar adds one context input after all CNN features, in
    /// input order, as the host's embedding appends them.
    pub conditioning: Vec<Conditioning>,
    /// One CNN per input.
    pub cnns: Vec<FloatCnn>,
    /// Linear projection of the concatenated features (no activation), if any.
    pub projection: Option<FloatDense>,
    /// The flow.
    pub flow: FloatFlow,
    /// Biomarkers, flow order.
    pub biomarkers: Vec<BiomarkerSpec>,
    /// `[lo, hi]` per biomarker (flow order, physical units) that every posterior draw
    /// must stay inside (rejection), or empty: no bounds.
    pub bounds: Vec<[f32; 2]>,
    /// The out-of-distribution guard on the quantised model's context
    /// ([`fit_guard`]), or `None`.
    pub guard: Option<GuardSpec>,
}

impl FloatModel {
    /// Conditioning of input `i` ([`Conditioning::KEEP`] when none is given).
    pub fn conditioning(&self, i: usize) -> Conditioning {
        self.conditioning
            .get(i)
            .copied()
            .unwrap_or(Conditioning::KEEP)
    }

    /// Context scalars the inputs hand to the flow.
    pub fn scalars(&self) -> usize {
        (0..self.signals.len())
            .filter(|&i| self.conditioning(i).condition.has_scalar())
            .count()
    }
}

/// Calibration data for the activation ranges.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Calibration {
    /// `[case][signal][1024]`: preprocessed f32 windows as the float CNN takes them.
    pub windows: Vec<Vec<Vec<f32>>>,
    /// `[case][scalar]`: the standardised context scalars (empty when the model
    /// takes none).
    pub scalars: Vec<Vec<f32>>,
    /// `[case][dim]`: standardised true biomarkers (for the flow's ranges).
    pub theta_z: Vec<Vec<f32>>,
}

/// Precision choices of [`quantize`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QuantizeOptions {
    /// Percentile of |activation| over the calibration set that maps to int16 32767
    /// (CNN inputs and activations; larger values clip). Default 100: int16 has
    /// resolution to spare, so nothing is clipped on calibration data.
    pub cnn_percentile: f32,
    /// Headroom factor over the largest calibration value for the int16 flow
    /// variables, hidden units and projection output (int16 has resolution to spare,
    /// so nothing is clipped on calibration data).
    pub int16_headroom: f32,
    /// Bias correction (Nagel et al. 2019): fold the mean error the int8 weight
    /// rounding makes on the calibration inputs, Σ (w − ŵ)·E[x], into each output's
    /// bias. Inputs after a ReLU are positive, so that error is mostly a shift.
    #[serde(default = "yes")]
    pub bias_correction: bool,
    /// Error-compensating rounding of the convolution weights (OPTQ, Frantar et al.
    /// 2023): each row is rounded one weight at a time on the same int8 grid, every
    /// rounding error moved onto the weights not yet rounded so that the error of the
    /// layer's output on the calibration patches is least.
    #[serde(default = "yes")]
    pub error_compensation: bool,
}

fn yes() -> bool {
    true
}

impl Default for QuantizeOptions {
    fn default() -> Self {
        Self {
            cnn_percentile: 100.0,
            int16_headroom: 2.0,
            bias_correction: true,
            error_compensation: true,
        }
    }
}

/// Why a model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// A shape or value breaks a rule of the float model or a firmware limit.
    #[error("{field}: {problem}")]
    Invalid {
        /// The layer or field, with indices.
        field: String,
        /// What is wrong, with the limit.
        problem: String,
    },
    /// The quantised model does not pass the firmware's own loader.
    #[error("the quantised model does not load: {0}")]
    Load(crate::LoadError),
    /// The f32 reference path failed.
    #[error("f32 reference: {0}")]
    Infer(crate::InferError),
}

pub(crate) fn invalid(field: impl Into<String>, problem: impl Into<String>) -> BuildError {
    BuildError::Invalid {
        field: field.into(),
        problem: problem.into(),
    }
}
