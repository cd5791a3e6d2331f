//! Per-signal 1D CNN feature extractor (paper §II.G; `docs/design.md` Inference):
//! conv1d(1→40,k3,s2) → conv(40→40,k3,s2) → conv(40→40,k3,s2) → maxpool(k3) →
//! conv(40→20,k3) → conv(20→10,k3), ReLU after every convolution, no padding.
//! Each signal has its own CNN; the flattened features (channel-major, `[c][t]`) are
//! concatenated in the combination's signal order and optionally projected linearly
//! to a context size.

use super::config::EmbeddingConfig;
use super::layers::{Conv1dLayer, ConvWeights, Dense, DenseWeights};
use crate::util::rng::Rng;
use anyhow::Result;
use burn::module::Module;
use burn::tensor::activation::relu;
use burn::tensor::module::max_pool1d;
use burn::tensor::ops::MaxPoolOptions;
use burn::tensor::{Device, Tensor};

/// One signal's CNN.
#[derive(Module, Debug)]
pub struct SignalCnn {
    /// The convolutions, in order.
    pub convs: Vec<Conv1dLayer>,
    /// Max-pool after this many convolutions.
    pub pool_after: usize,
    /// Max-pool kernel (= stride).
    pub pool_kernel: usize,
}

impl SignalCnn {
    /// Seeded initialisation.
    pub fn init(cfg: &EmbeddingConfig, rng: &mut Rng, device: &Device) -> Self {
        let mut c_in = 1;
        let mut convs = Vec::new();
        for (&c_out, &s) in cfg.channels.iter().zip(&cfg.strides) {
            convs.push(Conv1dLayer::init(c_in, c_out, cfg.kernel, s, rng, device));
            c_in = c_out;
        }
        Self {
            convs,
            pool_after: cfg.pool_after,
            pool_kernel: cfg.pool_kernel,
        }
    }

    /// `[batch, 1, len] → [batch, features]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let mut h = x;
        for (i, conv) in self.convs.iter().enumerate() {
            if i == self.pool_after {
                h = self.pool(h);
            }
            h = relu(conv.forward(h));
        }
        if self.pool_after >= self.convs.len() {
            h = self.pool(h);
        }
        let [b, c, l] = h.dims();
        h.reshape([b, c * l])
    }

    fn pool(&self, h: Tensor<3>) -> Tensor<3> {
        max_pool1d(h, MaxPoolOptions::new([self.pool_kernel]))
    }
}

/// The embedding of one combination: a CNN per signal and an optional projection.
#[derive(Module, Debug)]
pub struct Embedding {
    /// One CNN per input signal, in the combination's order.
    pub cnns: Vec<SignalCnn>,
    /// Linear projection of the concatenated features, if configured.
    pub projection: Option<Dense>,
    /// Concatenated feature size (before projection), context scalars included.
    pub features: usize,
    /// Context scalars appended after the CNN features (the input contract's levels
    /// and amplitudes; 0 for the `.ctm` format 3 contract).
    pub scalars: usize,
}

impl Embedding {
    /// Seeded initialisation for `n_signals` inputs of `window_len` samples and
    /// `n_scalars` context scalars.
    pub fn init(
        cfg: &EmbeddingConfig,
        n_signals: usize,
        n_scalars: usize,
        window_len: usize,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self> {
        let per = cfg.features_per_signal(window_len)?;
        let cnns = (0..n_signals)
            .map(|_| SignalCnn::init(cfg, rng, device))
            .collect();
        let features = per * n_signals + n_scalars;
        let projection = cfg
            .context
            .map(|c| Dense::init(features, c, false, rng, device));
        Ok(Self {
            cnns,
            projection,
            features,
            scalars: n_scalars,
        })
    }

    /// Context size handed to the flow.
    pub fn context_size(&self) -> usize {
        match &self.projection {
            Some(p) => p.dims().1,
            None => self.features,
        }
    }

    /// One `[batch, 1, len]` tensor per signal, and the `[batch, scalars]` context
    /// scalars if the embedding takes any → `[batch, context]`.
    pub fn forward(&self, signals: Vec<Tensor<3>>, scalars: Option<Tensor<2>>) -> Tensor<2> {
        let mut feats: Vec<Tensor<2>> = self
            .cnns
            .iter()
            .zip(signals)
            .map(|(cnn, x)| cnn.forward(x))
            .collect();
        if self.scalars > 0
            && let Some(s) = scalars
        {
            feats.push(s);
        }
        let cat = if feats.len() == 1 {
            feats.into_iter().next().unwrap_or_else(|| unreachable!())
        } else {
            Tensor::cat(feats, 1)
        };
        match &self.projection {
            Some(p) => p.forward(cat),
            None => cat,
        }
    }

    /// Plain-data weights for export.
    pub fn export(&self) -> EmbeddingWeights {
        EmbeddingWeights {
            cnns: self
                .cnns
                .iter()
                .map(|c| CnnWeights {
                    convs: c.convs.iter().map(|l| l.export()).collect(),
                    pool_after: c.pool_after,
                    pool_kernel: c.pool_kernel,
                })
                .collect(),
            features: self.features,
            scalars: self.scalars,
            projection: self.projection.as_ref().map(|p| p.export()),
        }
    }
}

/// One CNN as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CnnWeights {
    /// Convolutions in order (ReLU after each).
    pub convs: Vec<ConvWeights>,
    /// Max-pool (kernel = stride = `pool_kernel`) after this many convolutions.
    pub pool_after: usize,
    /// Max-pool kernel.
    pub pool_kernel: usize,
}

/// The embedding as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EmbeddingWeights {
    /// One CNN per signal, combination order; features flattened `[channel][time]`.
    pub cnns: Vec<CnnWeights>,
    /// Concatenated feature size (context scalars included).
    pub features: usize,
    /// Context scalars after the CNN features.
    #[serde(default)]
    pub scalars: usize,
    /// Linear projection (no activation), if any.
    pub projection: Option<DenseWeights>,
}
