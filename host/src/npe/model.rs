//! The NPE model: per-signal CNN embedding + conditional MAF, and its plain-data view.

use super::config::NpeConfig;
use super::embedding::{Embedding, EmbeddingWeights};
use super::maf::{Maf, MafWeights};
use crate::util::rng::Rng;
use anyhow::Result;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Stream label of the weight-initialisation generator.
const INIT_STREAM: u64 = 0x1417;

/// Embedding + flow for one signal combination.
#[derive(Module, Debug)]
pub struct NpeModel {
    /// Signals → context.
    pub embedding: Embedding,
    /// Posterior over the standardised biomarkers given the context.
    pub flow: Maf,
}

impl NpeModel {
    /// Seeded initialisation for `n_signals` inputs, `n_scalars` context scalars and
    /// `dim` biomarkers.
    pub fn init(
        cfg: &NpeConfig,
        n_signals: usize,
        n_scalars: usize,
        dim: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        cfg.validate()?;
        let mut rng = Rng::derived(&[seed, INIT_STREAM]);
        let embedding = Embedding::init(
            &cfg.embedding,
            n_signals,
            n_scalars,
            cardiotwin_shared::WINDOW_LEN,
            &mut rng,
            device,
        )?;
        let flow = Maf::init(&cfg.flow, dim, embedding.context_size(), &mut rng, device);
        Ok(Self { embedding, flow })
    }

    /// One `[batch, 1, 1024]` tensor per signal and the context scalars
    /// `[batch, S]` (if the model takes any) → context `[batch, C]`.
    pub fn context(&self, signals: Vec<Tensor<3>>, scalars: Option<Tensor<2>>) -> Tensor<2> {
        self.embedding.forward(signals, scalars)
    }

    /// `log q(θ_z | x)` per row for standardised biomarkers `θ_z` `[batch, D]`.
    pub fn log_prob(
        &self,
        signals: Vec<Tensor<3>>,
        scalars: Option<Tensor<2>>,
        theta_z: Tensor<2>,
    ) -> Tensor<1> {
        let ctx = self.context(signals, scalars);
        self.flow.log_prob(theta_z, ctx)
    }

    /// Plain-data weights (for export and inspection).
    pub fn export(&self) -> ModelWeights {
        ModelWeights {
            embedding: self.embedding.export(),
            flow: self.flow.export(),
        }
    }

    /// Parameter counts.
    pub fn param_counts(&self) -> ParamCounts {
        let w = self.export();
        let dense = |d: &super::layers::DenseWeights| d.weight.len() + d.bias.len();
        let nonzero = |d: &super::layers::DenseWeights| {
            d.mask
                .as_ref()
                .map(|m| m.iter().filter(|&&v| v == 1).count())
                .unwrap_or(d.weight.len())
                + d.bias.len()
        };
        let cnn: usize = w
            .embedding
            .cnns
            .iter()
            .flat_map(|c| c.convs.iter())
            .map(|c| c.weight.len() + c.bias.len())
            .sum();
        let cnn_biases: usize = w
            .embedding
            .cnns
            .iter()
            .flat_map(|c| c.convs.iter())
            .map(|c| c.bias.len())
            .sum();
        let projection = w.embedding.projection.as_ref().map(dense).unwrap_or(0);
        let mut flow = 0;
        let mut flow_nonzero = 0;
        let mut biases = cnn_biases
            + w.embedding
                .projection
                .as_ref()
                .map(|p| p.bias.len())
                .unwrap_or(0);
        for m in &w.flow.transforms {
            for d in std::iter::once(&m.input)
                .chain(std::iter::once(&m.context))
                .chain(m.hidden.iter())
                .chain(std::iter::once(&m.output))
            {
                flow += dense(d);
                flow_nonzero += nonzero(d);
                biases += d.bias.len();
            }
        }
        let total = cnn + projection + flow;
        ParamCounts {
            cnn,
            projection,
            flow,
            flow_unmasked: flow_nonzero,
            total,
            biases,
            int8_bytes: (total - biases) + 4 * biases,
        }
    }
}

/// Parameter counts of a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ParamCounts {
    /// All CNN weights and biases.
    pub cnn: usize,
    /// Context projection.
    pub projection: usize,
    /// Flow (dense count, masked-out weights included).
    pub flow: usize,
    /// Flow weights a mask leaves connected, plus biases.
    pub flow_unmasked: usize,
    /// `cnn + projection + flow`.
    pub total: usize,
    /// Of which biases.
    pub biases: usize,
    /// Bytes as int8 weights and int32 biases, masked weights stored densely.
    pub int8_bytes: usize,
}

/// The model as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModelWeights {
    /// CNNs and projection.
    pub embedding: EmbeddingWeights,
    /// Flow.
    pub flow: MafWeights,
}
