//! Synthetic models with random weights (PyTorch-style U(±1/√fan_in) init, the
//! host's MADE degrees and masks) and synthetic windows: test fixtures for the
//! quantiser, the loader and the QEMU parity tests before (and besides) a trained
//! model.

use super::{
    BiomarkerSpec, Calibration, FloatCnn, FloatConv, FloatDense, FloatFlow, FloatMade, FloatModel,
};
use crate::limits::WINDOW_LEN;
use crate::rng::Rng;
use alloc::string::ToString;
use alloc::vec::Vec;
use cardiotwin_shared::{Affine, Condition, Conditioning, SignalConfig, SignalKind};

/// Shape of a synthetic model.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSpec {
    /// Inputs (apw, ppg, bcg, in that order, the first `signals`).
    pub signals: usize,
    /// Output channels of each convolution.
    pub channels: Vec<usize>,
    /// Stride of each convolution.
    pub strides: Vec<usize>,
    /// Kernel size.
    pub kernel: usize,
    /// Pool after this many convolutions.
    pub pool_after: usize,
    /// Pool kernel.
    pub pool_kernel: usize,
    /// Context projection size, if any.
    pub context: Option<usize>,
    /// MAF transforms.
    pub transforms: usize,
    /// MADE hidden widths.
    pub hidden: Vec<usize>,
    /// Flow variables.
    pub dim: usize,
    /// Inputs conditioned as a format-4 model's are ([`conditioning`]): the APW
    /// centred with its level to the context, the PPG normalised with ln RMS to the
    /// context, the BCG normalised.
    pub conditioned: bool,
}

/// The conditioning of a [`SyntheticSpec::conditioned`] model's inputs (apw, ppg,
/// bcg order): every kind of condition, two of them handing a scalar.
pub fn conditioning(signals: usize) -> Vec<Conditioning> {
    let scalar = Affine {
        shift: 0.5,
        scale: 2.0,
    };
    [
        Condition::Centre,
        Condition::NormaliseLn,
        Condition::Normalise,
    ]
    .into_iter()
    .take(signals)
    .map(|condition| Conditioning { condition, scalar })
    .collect()
}

impl SyntheticSpec {
    /// The `device` preset's shapes (`docs/design.md` CNN, context 48, 5 × MADE [64, 64],
    /// 13 biomarkers, 3 signals).
    pub fn device() -> Self {
        Self {
            signals: 3,
            channels: alloc::vec![40, 40, 40, 20, 10],
            strides: alloc::vec![2, 2, 2, 1, 1],
            kernel: 3,
            pool_after: 3,
            pool_kernel: 3,
            context: Some(48),
            transforms: 5,
            hidden: alloc::vec![64, 64],
            dim: 13,
            conditioned: false,
        }
    }

    /// A small model for fast host tests.
    pub fn small() -> Self {
        Self {
            signals: 2,
            channels: alloc::vec![8, 8, 4],
            strides: alloc::vec![2, 2, 1],
            kernel: 3,
            pool_after: 2,
            pool_kernel: 4,
            context: Some(12),
            transforms: 3,
            hidden: alloc::vec![24, 24],
            dim: 5,
            conditioned: false,
        }
    }
}

const NAMES: [(&str, &str, bool); 13] = [
    ("lv_ees", "mmHg/mL", true),
    ("co", "L/min", true),
    ("hr", "bpm", false),
    ("map", "mmHg", false),
    ("cvp", "mmHg", false),
    ("mpap", "mmHg", false),
    ("pcwp", "mmHg", false),
    ("svr", "dyn·s·cm⁻⁵", true),
    ("pvr", "dyn·s·cm⁻⁵", true),
    ("lv_ef", "%", false),
    ("rv_ef", "%", false),
    ("lv_edv", "mL", false),
    ("lv_esv", "mL", false),
];

fn uniform(rng: &mut Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n)
        .map(|_| (rng.uniform() * 2.0 - 1.0) * bound)
        .collect()
}

fn dense(rng: &mut Rng, d_in: usize, d_out: usize) -> FloatDense {
    let b = 1.0 / (d_in as f32).sqrt();
    FloatDense {
        d_in,
        d_out,
        weight: uniform(rng, d_in * d_out, b),
        bias: uniform(rng, d_out, b),
    }
}

fn masked(rng: &mut Rng, in_deg: &[usize], out_deg: &[usize], strict: bool) -> FloatDense {
    let mut d = dense(rng, in_deg.len(), out_deg.len());
    for (o, &od) in out_deg.iter().enumerate() {
        for (i, &id) in in_deg.iter().enumerate() {
            let on = if strict { od > id } else { od >= id };
            if !on {
                d.weight[o * in_deg.len() + i] = 0.0;
            }
        }
    }
    d
}

fn hidden_degrees(width: usize, d: usize) -> Vec<usize> {
    let m = d.max(2) - 1;
    let base = d.min(2) - 1;
    (0..width).map(|k| k % m + base).collect()
}

/// A random model of shape `spec`.
pub fn model(spec: &SyntheticSpec, seed: u64) -> FloatModel {
    let mut rng = Rng::new(seed);
    let kinds = [SignalKind::Apw, SignalKind::Ppg, SignalKind::Bcg];
    let signals: Vec<SignalKind> = kinds.iter().copied().take(spec.signals).collect();
    let cnns: Vec<FloatCnn> = signals
        .iter()
        .map(|_| {
            let mut c_in = 1;
            let convs = spec
                .channels
                .iter()
                .zip(&spec.strides)
                .map(|(&c_out, &stride)| {
                    let b = 1.0 / ((c_in * spec.kernel) as f32).sqrt();
                    let conv = FloatConv {
                        c_in,
                        c_out,
                        kernel: spec.kernel,
                        stride,
                        weight: uniform(&mut rng, c_out * c_in * spec.kernel, b),
                        bias: uniform(&mut rng, c_out, b),
                    };
                    c_in = c_out;
                    conv
                })
                .collect();
            FloatCnn {
                convs,
                pool_after: spec.pool_after,
                pool_kernel: spec.pool_kernel,
            }
        })
        .collect();
    let per = {
        let probe = FloatCnn {
            convs: cnns[0].convs.clone(),
            pool_after: spec.pool_after,
            pool_kernel: spec.pool_kernel,
        };
        let (t, c) = super::float::cnn_out_shape(&probe, WINDOW_LEN).unwrap_or((1, 1));
        t * c
    };
    let conditioning = if spec.conditioned {
        conditioning(spec.signals)
    } else {
        Vec::new()
    };
    let scalars = conditioning
        .iter()
        .filter(|c| c.condition.has_scalar())
        .count();
    let features = per * spec.signals + scalars;
    let projection = spec.context.map(|c| dense(&mut rng, features, c));
    let ctx = spec.context.unwrap_or(features);
    let d = spec.dim;
    let in_deg: Vec<usize> = (1..=d).collect();
    let out_deg: Vec<usize> = (0..2 * d).map(|i| i % d + 1).collect();
    let transforms = (0..spec.transforms)
        .map(|_| {
            let hd: Vec<Vec<usize>> = spec.hidden.iter().map(|&w| hidden_degrees(w, d)).collect();
            let input = masked(&mut rng, &in_deg, &hd[0], false);
            let context = dense(&mut rng, ctx, hd[0].len());
            let hidden = (1..hd.len())
                .map(|l| masked(&mut rng, &hd[l - 1], &hd[l], false))
                .collect();
            let output = masked(&mut rng, &hd[hd.len() - 1], &out_deg, true);
            FloatMade {
                input,
                context,
                hidden,
                output,
                input_degrees: in_deg.clone(),
                hidden_degrees: hd,
                output_degrees: out_deg.clone(),
            }
        })
        .collect();
    let perms = (1..spec.transforms)
        .map(|t| {
            let mut p: Vec<usize> = (0..d).collect();
            if t % 2 == 1 {
                p.reverse();
            } else {
                for i in (1..d).rev() {
                    let j = (rng.next_u32() as usize) % (i + 1);
                    p.swap(i, j);
                }
            }
            p
        })
        .collect();
    let biomarkers = (0..d)
        .map(|j| {
            let (name, unit, log) = NAMES[j % NAMES.len()];
            BiomarkerSpec {
                name: name.to_string(),
                unit: unit.to_string(),
                log,
                mean: if log {
                    1.0 + 0.1 * j as f32
                } else {
                    50.0 + 3.0 * j as f32
                },
                std: if log { 0.3 } else { 10.0 + j as f32 },
            }
        })
        .collect();
    FloatModel {
        preprocess: signals
            .iter()
            .map(|&k| SignalConfig::default_for(k))
            .collect(),
        conditioning,
        signals,
        cnns,
        projection,
        flow: FloatFlow {
            dim: d,
            log_scale_bound: 3.0,
            transforms,
            perms,
        },
        biomarkers,
        bounds: Vec::new(),
        guard: None,
    }
}

/// One synthetic observation: `signals` pulse-like windows of roughly unit scale.
pub fn windows(signals: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng::new(seed ^ 0x5EED);
    (0..signals)
        .map(|s| {
            let f = 0.01 + 0.004 * rng.uniform() + 0.002 * s as f32;
            let ph = rng.uniform() * core::f32::consts::TAU;
            (0..WINDOW_LEN)
                .map(|i| {
                    let t = i as f32 * f * core::f32::consts::TAU + ph;
                    libm::sinf(t) + 0.4 * libm::sinf(2.0 * t + 0.7) + 0.05 * rng.normal()
                })
                .collect()
        })
        .collect()
}

/// `cases` synthetic calibration cases for `model`.
pub fn calibration(model: &FloatModel, cases: usize, seed: u64) -> Calibration {
    let mut rng = Rng::new(seed);
    Calibration {
        windows: (0..cases)
            .map(|c| windows(model.signals.len(), seed.wrapping_add(c as u64 * 7919)))
            .collect(),
        theta_z: (0..cases)
            .map(|_| (0..model.flow.dim).map(|_| rng.normal()).collect())
            .collect(),
        scalars: (0..cases)
            .map(|c| scalars(model, c as u64 ^ seed))
            .collect(),
    }
}

/// One synthetic observation's standardised context scalars (empty when `model`
/// takes none).
pub fn scalars(model: &FloatModel, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed ^ 0x5CA1);
    (0..model.scalars()).map(|_| rng.normal()).collect()
}
