//! The trained burn model → the firmware's f32 model description
//! ([`FloatModel`]), without any rounding: every weight is copied bit for bit.
//!
//! Layouts match on both sides: convolutions `[out][in][k]`, dense layers `[out][in]`
//! (MADE weights already multiplied by their masks), features flattened channel-major
//! and concatenated in the model's signal order, MADE outputs μ then the raw
//! log-scales, permutations `x'_j = x_{perm[j]}` between transforms. The
//! preprocessing of each input is what the device runs (`Posterior::signal_configs`),
//! its conditioning the model's input contract (none for the default contract, so the
//! export stays `.ctm` format 3), the biomarker de-standardisation the model's scaler.

use crate::npe::config::Activation;
use crate::npe::embedding::CnnWeights;
use crate::npe::layers::DenseWeights;
use crate::npe::made::MadeWeights;
use crate::npe::{ModelMeta, ModelWeights, Posterior};
use anyhow::{Result, bail};
use cardiotwin_firmware::export::{
    BiomarkerSpec, FloatCnn, FloatConv, FloatDense, FloatFlow, FloatMade, FloatModel,
};
use cardiotwin_shared::{SignalConfig, SignalKind};

/// The firmware description of a loaded posterior.
pub fn float_model(post: &Posterior) -> Result<FloatModel> {
    float_model_from(&post.model().export(), post.meta(), &post.signal_configs()?)
}

/// The firmware description of plain weights with their metadata and the device
/// preprocessing of each input (model order).
pub fn float_model_from(
    w: &ModelWeights,
    meta: &ModelMeta,
    inputs: &[(SignalKind, SignalConfig)],
) -> Result<FloatModel> {
    let n_sig = meta.signals.len();
    if inputs.len() != n_sig || w.embedding.cnns.len() != n_sig {
        bail!(
            "model has {} CNN(s) and {} input config(s) for {} signal(s)",
            w.embedding.cnns.len(),
            inputs.len(),
            n_sig
        );
    }
    let scaler = &meta.scaler;
    let d = scaler.dim();
    if w.flow.dim != d {
        bail!("flow over {} variables, scaler over {d}", w.flow.dim);
    }
    for (j, name) in scaler.names.iter().enumerate() {
        if !(scaler.std[j].is_finite() && scaler.std[j] > 0.0 && scaler.mean[j].is_finite()) {
            bail!("biomarker '{name}' has an unusable standardisation");
        }
    }
    let conditioning = crate::npe::posterior::conditionings(meta)?;
    let transforms = w
        .flow
        .transforms
        .iter()
        .enumerate()
        .map(|(t, m)| made(m).map_err(|e| e.context(format!("flow transform {t}"))))
        .collect::<Result<Vec<_>>>()?;
    Ok(FloatModel {
        signals: inputs.iter().map(|(k, _)| *k).collect(),
        preprocess: inputs.iter().map(|(_, c)| *c).collect(),
        conditioning,
        cnns: w.embedding.cnns.iter().map(cnn).collect(),
        projection: w.embedding.projection.as_ref().map(dense),
        flow: FloatFlow {
            dim: d,
            log_scale_bound: w.flow.log_scale_bound as f32,
            transforms,
            perms: w.flow.perms.clone(),
        },
        biomarkers: (0..d)
            .map(|j| BiomarkerSpec {
                name: scaler.names[j].clone(),
                unit: scaler.units[j].clone(),
                log: scaler.log[j],
                mean: scaler.mean[j] as f32,
                std: scaler.std[j] as f32,
            })
            .collect(),
        // Set by the exporter (`export::bounds`), which knows the dataset.
        bounds: Vec::new(),
        guard: None,
    })
}

fn cnn(c: &CnnWeights) -> FloatCnn {
    FloatCnn {
        convs: c
            .convs
            .iter()
            .map(|l| FloatConv {
                c_in: l.c_in,
                c_out: l.c_out,
                kernel: l.kernel,
                stride: l.stride,
                weight: l.weight.clone(),
                bias: l.bias.clone(),
            })
            .collect(),
        pool_after: c.pool_after,
        pool_kernel: c.pool_kernel,
    }
}

fn dense(d: &DenseWeights) -> FloatDense {
    FloatDense {
        d_in: d.d_in,
        d_out: d.d_out,
        weight: d.weight.clone(),
        bias: d.bias.clone(),
    }
}

fn made(m: &MadeWeights) -> Result<FloatMade> {
    if m.activation != Activation::Relu {
        bail!(
            "MADE activation {:?}: the firmware runs ReLU conditioners only (train with flow.activation = \"relu\")",
            m.activation
        );
    }
    Ok(FloatMade {
        input: dense(&m.input),
        context: dense(&m.context),
        hidden: m.hidden.iter().map(dense).collect(),
        output: dense(&m.output),
        input_degrees: m.input_degrees.clone(),
        hidden_degrees: m.hidden_degrees.clone(),
        output_degrees: m.output_degrees.clone(),
    })
}
