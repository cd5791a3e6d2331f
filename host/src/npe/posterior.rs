//! The posterior API that evaluation and export use: load a trained model, turn
//! signals into model windows, draw samples, evaluate densities, estimate the mode.
//!
//! Densities are over the biomarkers in physical units (the z-score and log
//! transforms' Jacobian included), so the mode is the physical-space mode.

use super::config::Combo;
use super::data::{Records, device_config};
use super::measurement::SensorDraw;
use super::model::NpeModel;
use super::train::{ModelMeta, default_device, load_model};
use crate::util::rng::Rng;
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{Affine, Conditioning, SignalConfig, SignalKind, WINDOW_LEN};
use std::path::Path;

const SAMPLE_STREAM: u64 = 0x5A3B;

/// Model-ready windows for a batch of observations.
#[derive(Debug, Clone, PartialEq)]
pub struct Observations {
    /// Observations.
    pub n: usize,
    /// Per model signal (model order): `[n][1024]` flat, standardised.
    pub windows: Vec<Vec<f32>>,
    /// The input contract's context scalars, standardised, `[n][S]` flat (empty for
    /// a model that takes none).
    pub scalars: Vec<f32>,
}

impl Observations {
    /// The observations `rows` only.
    pub fn select(&self, rows: &[usize]) -> Observations {
        let per = self.scalars.len() / self.n.max(1);
        Observations {
            n: rows.len(),
            scalars: rows
                .iter()
                .flat_map(|&r| self.scalars[r * per..(r + 1) * per].iter().copied())
                .collect(),
            windows: self
                .windows
                .iter()
                .map(|w| {
                    rows.iter()
                        .flat_map(|&r| w[r * WINDOW_LEN..(r + 1) * WINDOW_LEN].iter().copied())
                        .collect()
                })
                .collect(),
        }
    }
}

/// Posterior draws for a batch of observations.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// Observations.
    pub n_obs: usize,
    /// Draws per observation.
    pub n_samples: usize,
    /// Biomarkers.
    pub dim: usize,
    /// `[obs][sample][dim]` flat, physical units.
    pub theta: Vec<f64>,
    /// `log q(θ | x)` per draw, physical units, `[obs][sample]`.
    pub log_prob: Vec<f64>,
}

impl Samples {
    /// Draws of observation `i`, `[sample][dim]` flat.
    pub fn of(&self, i: usize) -> &[f64] {
        let s = self.n_samples * self.dim;
        &self.theta[i * s..(i + 1) * s]
    }

    /// Log densities of observation `i`'s draws.
    pub fn log_prob_of(&self, i: usize) -> &[f64] {
        &self.log_prob[i * self.n_samples..(i + 1) * self.n_samples]
    }

    /// The highest-density draw of each observation (the paper's mode estimate),
    /// `[obs][dim]` flat.
    pub fn mode(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.n_obs * self.dim);
        for i in 0..self.n_obs {
            let lp = self.log_prob_of(i);
            let best = lp
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map(|(k, _)| k)
                .unwrap_or(0);
            out.extend_from_slice(&self.of(i)[best * self.dim..(best + 1) * self.dim]);
        }
        out
    }
}

/// Options of [`Posterior::map_refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    /// Adam steps on the standardised biomarkers.
    pub steps: usize,
    /// Adam step size (standardised units).
    pub lr: f64,
}

impl Default for MapOptions {
    fn default() -> Self {
        Self {
            steps: 200,
            lr: 0.01,
        }
    }
}

/// A trained posterior q(θ | x).
pub struct Posterior {
    model: NpeModel,
    meta: ModelMeta,
    device: Device,
    /// Largest `observations × samples` rows per flow pass.
    pub max_rows: usize,
}

impl Posterior {
    /// Loads a model directory (`model.json` + `model.bpk`) on the default device.
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_on(dir, default_device())
    }

    /// Loads a model directory on `device` (a plain, non-autodiff device).
    pub fn load_on(dir: &Path, device: Device) -> Result<Self> {
        let (model, meta) = load_model(dir, &device)?;
        Ok(Self::from_parts(model, meta, device))
    }

    /// Wraps an in-memory model.
    pub fn from_parts(model: NpeModel, meta: ModelMeta, device: Device) -> Self {
        Self {
            model: model.valid(),
            meta,
            device,
            max_rows: 32_768,
        }
    }

    /// Metadata (config, scaler, affines, dataset).
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The network (for export: `model().export()`).
    pub fn model(&self) -> &NpeModel {
        &self.model
    }

    /// Signal combination.
    pub fn combo(&self) -> &Combo {
        &self.meta.combo
    }

    /// Biomarker keys, in output order.
    pub fn biomarker_names(&self) -> &[String] {
        &self.meta.scaler.names
    }

    /// Biomarker units.
    pub fn biomarker_units(&self) -> &[String] {
        &self.meta.scaler.units
    }

    /// Biomarkers.
    pub fn dim(&self) -> usize {
        self.meta.scaler.dim()
    }

    /// The shared-crate preprocessing config of each input (what the device runs).
    pub fn signal_configs(&self) -> Result<Vec<(SignalKind, SignalConfig)>> {
        self.meta
            .signals
            .iter()
            .map(|s| {
                Ok((
                    s.signal_kind()?,
                    device_config(s.signal_kind()?, s.affine.into()),
                ))
            })
            .collect()
    }

    /// Context scalars the model takes per observation.
    pub fn n_scalars(&self) -> usize {
        self.meta.n_scalars()
    }

    /// Windows for `rows` of preprocessed `records` at `offset` (use
    /// `meta().eval_offset` for test data).
    pub fn observations(
        &self,
        records: &Records,
        rows: &[usize],
        offset: u64,
    ) -> Result<Observations> {
        self.observations_as(records, rows, offset, |_| None)
    }

    /// [`Self::observations`] as the sensors `sensors(row)` (one per model signal, in
    /// model order; `None`: the simulated signals) would give them.
    pub fn observations_as(
        &self,
        records: &Records,
        rows: &[usize],
        offset: u64,
        sensors: impl Fn(usize) -> Option<Vec<SensorDraw>>,
    ) -> Result<Observations> {
        let contract = self.meta.config.data.contract;
        let slots = self
            .meta
            .signals
            .iter()
            .map(|s| records.slot(s.signal_kind()?))
            .collect::<Result<Vec<_>>>()?;
        let mut windows = vec![vec![0.0f32; rows.len() * WINDOW_LEN]; slots.len()];
        let mut scalars = Vec::with_capacity(rows.len() * self.n_scalars());
        for (i, &r) in rows.iter().enumerate() {
            let drawn = sensors(r);
            for (j, (s, &slot)) in self.meta.signals.iter().zip(&slots).enumerate() {
                let v = records.window_as(
                    slot,
                    r,
                    offset,
                    &contract,
                    s.affine.into(),
                    s.scalar.map(Into::into),
                    drawn.as_ref().and_then(|d| d.get(j)),
                    &mut windows[j][i * WINDOW_LEN..(i + 1) * WINDOW_LEN],
                )?;
                scalars.extend(v);
            }
        }
        Ok(Observations {
            n: rows.len(),
            windows,
            scalars,
        })
    }

    /// One observation from raw recordings `(kind, samples, rate_hz)` through the shared
    /// preprocessing (window at model-rate `offset`). Every model signal must be given.
    pub fn observation_from_raw(
        &self,
        raw: &[(SignalKind, &[f32], u32)],
        offset: u64,
    ) -> Result<Observations> {
        let contract = self.meta.config.data.contract;
        let mut windows = Vec::new();
        let mut scalars = Vec::new();
        let mut missing = Vec::new();
        for s in &self.meta.signals {
            let kind = s.signal_kind()?;
            let Some((_, data, rate)) = raw.iter().find(|(k, _, _)| *k == kind) else {
                missing.push(kind.name());
                continue;
            };
            // Exactly the device's preprocessing: the band-limited window (with the
            // device's input checks), the contract's conditioning, the model's scaling.
            let cond = contract.conditioning(kind, s.scalar.map(Into::into));
            let pre = Preprocessor::new(*rate, &device_config(kind, Affine::from(s.affine)))
                .map_err(|e| anyhow::anyhow!("{} at {rate} Hz: {e:?}", kind.name()))?
                .with_conditioning(&cond);
            let mut w = vec![0.0f32; WINDOW_LEN];
            let report = pre
                .window(data, offset, &mut w)
                .map_err(|e| anyhow::anyhow!("{} window at offset {offset}: {e:?}", kind.name()))?;
            scalars.extend(report.scalar);
            windows.push(w);
        }
        if !missing.is_empty() {
            bail!(
                "the {} model needs signal(s) {}",
                self.combo(),
                missing.join(", ")
            );
        }
        Ok(Observations {
            n: 1,
            windows,
            scalars,
        })
    }

    fn check(&self, obs: &Observations) -> Result<()> {
        if obs.windows.len() != self.meta.signals.len()
            || obs.windows.iter().any(|w| w.len() != obs.n * WINDOW_LEN)
            || obs.scalars.len() != obs.n * self.n_scalars()
        {
            bail!(
                "observations hold {} signal(s) of {} windows; the {} model needs {}",
                obs.windows.len(),
                obs.n,
                self.combo(),
                self.meta.signals.len()
            );
        }
        Ok(())
    }

    /// Context vectors `[n, C]` of observations.
    pub fn context(&self, obs: &Observations) -> Result<Tensor<2>> {
        self.check(obs)?;
        let signals = obs
            .windows
            .iter()
            .map(|w| {
                Tensor::from_data(
                    TensorData::new(w.clone(), [obs.n, 1, WINDOW_LEN]),
                    &self.device,
                )
            })
            .collect();
        let s = self.n_scalars();
        let scalars = (s > 0).then(|| {
            Tensor::from_data(
                TensorData::new(obs.scalars.clone(), [obs.n, s]),
                &self.device,
            )
        });
        Ok(self.model.context(signals, scalars))
    }

    fn contexts_chunked(&self, obs: &Observations) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for chunk in (0..obs.n).collect::<Vec<_>>().chunks(256) {
            let c = self.context(&obs.select(chunk))?;
            out.extend(
                c.into_data()
                    .try_to_vec::<f32>()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            );
        }
        Ok(out)
    }

    fn context_size(&self) -> usize {
        self.model.embedding.context_size()
    }

    /// `n_samples` draws per observation. Observation i's base noise comes from
    /// (`seed`, i), so results do not depend on batching.
    pub fn sample(&self, obs: &Observations, n_samples: usize, seed: u64) -> Result<Samples> {
        self.check(obs)?;
        if n_samples == 0 {
            bail!("n_samples must be positive");
        }
        let d = self.dim();
        let c = self.context_size();
        let ctx = self.contexts_chunked(obs)?;
        let per = (self.max_rows / n_samples).max(1);
        let mut theta = Vec::with_capacity(obs.n * n_samples * d);
        let mut log_prob = Vec::with_capacity(obs.n * n_samples);
        let mut phys = vec![0.0f64; d];
        let mut zrow = vec![0.0f64; d];
        for start in (0..obs.n).step_by(per) {
            let end = (start + per).min(obs.n);
            let rows = (end - start) * n_samples;
            let mut z = Vec::with_capacity(rows * d);
            let mut cx = Vec::with_capacity(rows * c);
            for i in start..end {
                let mut rng = Rng::derived(&[seed, i as u64, SAMPLE_STREAM]);
                for _ in 0..n_samples * d {
                    z.push(rng.normal() as f32);
                }
                for _ in 0..n_samples {
                    cx.extend_from_slice(&ctx[i * c..(i + 1) * c]);
                }
            }
            let zt = Tensor::from_data(TensorData::new(z, [rows, d]), &self.device);
            let ct = Tensor::from_data(TensorData::new(cx, [rows, c]), &self.device);
            let (th, lp) = self.model.flow.inverse(zt, ct);
            let th = th
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let lp = lp
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            for r in 0..rows {
                for j in 0..d {
                    zrow[j] = th[r * d + j] as f64;
                }
                self.meta.scaler.from_z(&zrow, &mut phys);
                theta.extend_from_slice(&phys);
                log_prob.push(lp[r] as f64 + self.meta.scaler.log_jacobian(&phys));
            }
        }
        Ok(Samples {
            n_obs: obs.n,
            n_samples,
            dim: d,
            theta,
            log_prob,
        })
    }

    /// `log q(θ_i | x_i)` in physical units for one θ per observation (`[n][dim]`).
    pub fn log_prob(&self, obs: &Observations, theta: &[f64]) -> Result<Vec<f64>> {
        self.check(obs)?;
        let d = self.dim();
        if theta.len() != obs.n * d {
            bail!(
                "log_prob: {} values for {} observations of {d} biomarkers",
                theta.len(),
                obs.n
            );
        }
        let c = self.context_size();
        let ctx = self.contexts_chunked(obs)?;
        let mut out = Vec::with_capacity(obs.n);
        let mut z = vec![0.0f64; d];
        for start in (0..obs.n).step_by(self.max_rows) {
            let end = (start + self.max_rows).min(obs.n);
            let mut zs = Vec::with_capacity((end - start) * d);
            for i in start..end {
                self.meta.scaler.to_z(&theta[i * d..(i + 1) * d], &mut z);
                zs.extend(z.iter().map(|&v| v as f32));
            }
            let zt = Tensor::from_data(TensorData::new(zs, [end - start, d]), &self.device);
            let ct = Tensor::from_data(
                TensorData::new(ctx[start * c..end * c].to_vec(), [end - start, c]),
                &self.device,
            );
            let lp = self.model.flow.log_prob(zt, ct);
            let lp = lp
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            for (k, i) in (start..end).enumerate() {
                out.push(lp[k] as f64 + self.meta.scaler.log_jacobian(&theta[i * d..(i + 1) * d]));
            }
        }
        Ok(out)
    }

    /// The paper's mode estimate: the highest-density draw among `n_samples`.
    pub fn mode(&self, obs: &Observations, n_samples: usize, seed: u64) -> Result<Vec<f64>> {
        Ok(self.sample(obs, n_samples, seed)?.mode())
    }

    /// MAP refinement: Adam ascent on the physical-space log density from `init`
    /// (`[n][dim]`, e.g. [`Posterior::mode`]), in standardised coordinates. A row whose
    /// density would not improve keeps its start.
    pub fn map_refine(
        &self,
        obs: &Observations,
        init: &[f64],
        opts: MapOptions,
    ) -> Result<Vec<f64>> {
        self.check(obs)?;
        let d = self.dim();
        if init.len() != obs.n * d {
            bail!(
                "map_refine: {} values for {} observations of {d} biomarkers",
                init.len(),
                obs.n
            );
        }
        let ad = self.device.clone().autodiff();
        let record = self.model.clone().into_record();
        let ad_model = NpeModel::init(
            &self.meta.config,
            self.meta.signals.len(),
            self.n_scalars(),
            d,
            self.meta.seed,
            &ad,
        )?
        .try_load_record(record)
        .map_err(|e| anyhow::anyhow!("map_refine: {e}"))?;
        let c = self.context_size();
        let ctx = self.contexts_chunked(obs)?;
        let sc = &self.meta.scaler;
        // Physical log density in z: log q(z) + Σ_log −(z·std + mean) (constants dropped).
        let log_w: Vec<f32> = (0..d)
            .map(|j| if sc.log[j] { sc.std[j] as f32 } else { 0.0 })
            .collect();
        let n = obs.n;
        let mut z = vec![0.0f64; n * d];
        for i in 0..n {
            sc.to_z(&init[i * d..(i + 1) * d], &mut z[i * d..(i + 1) * d]);
        }
        let ct = Tensor::from_data(TensorData::new(ctx, [n, c]), &ad);
        let lw = Tensor::<1>::from_data(TensorData::new(log_w, [d]), &ad).unsqueeze_dim::<2>(0);
        let objective = |zv: &[f64]| -> Result<(Vec<f64>, Vec<f64>)> {
            let zf: Vec<f32> = zv.iter().map(|&v| v as f32).collect();
            let zt = Tensor::from_data(TensorData::new(zf, [n, d]), &ad).require_grad();
            let obj = ad_model.flow.log_prob(zt.clone(), ct.clone())
                - (zt.clone() * lw.clone()).sum_dim(1).squeeze_dim::<1>(1);
            let vals = obj
                .to_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let grads = obj.sum().backward();
            let g = zt
                .grad(&grads)
                .context("map_refine: no gradient")?
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Ok((
                vals.iter().map(|&v| v as f64).collect(),
                g.iter().map(|&v| v as f64).collect(),
            ))
        };
        let (start_val, _) = objective(&z)?;
        let z0 = z.clone();
        let (mut m, mut v) = (vec![0.0f64; n * d], vec![0.0f64; n * d]);
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        for step in 1..=opts.steps {
            let (_, g) = objective(&z)?;
            for k in 0..n * d {
                m[k] = b1 * m[k] + (1.0 - b1) * g[k];
                v[k] = b2 * v[k] + (1.0 - b2) * g[k] * g[k];
                let mh = m[k] / (1.0 - b1.powi(step as i32));
                let vh = v[k] / (1.0 - b2.powi(step as i32));
                z[k] += opts.lr * mh / (vh.sqrt() + eps);
            }
        }
        let (end_val, _) = objective(&z)?;
        let mut out = vec![0.0f64; n * d];
        for i in 0..n {
            let src = if end_val[i].is_finite() && end_val[i] >= start_val[i] {
                &z
            } else {
                &z0
            };
            sc.from_z(&src[i * d..(i + 1) * d], &mut out[i * d..(i + 1) * d]);
        }
        Ok(out)
    }
}

/// The conditioning of each input of the model `meta` describes (model order), as
/// the device runs it: empty for the default contract (a version-3 `.ctm`), one per
/// input otherwise.
pub fn conditionings(meta: &ModelMeta) -> Result<Vec<Conditioning>> {
    let contract = meta.config.data.contract;
    if contract.is_default() {
        return Ok(Vec::new());
    }
    meta.signals
        .iter()
        .map(|s| Ok(contract.conditioning(s.signal_kind()?, s.scalar.map(Into::into))))
        .collect()
}
