//! f32 model + calibration → `.ctm` bytes.
//!
//! Precision (see `format`): CNN int16 activations, input included (scales from the
//! `cnn_percentile` of |activation| on the calibration windows; int8 could not
//! resolve MAP from the APW's level), int8 weights per output channel, int32 biases; projection output and the whole flow in int16
//! activations (scales from the largest calibration value × `int16_headroom`) with
//! int8 weights: int16 keeps the flow's requantisation error ~100× below int8, which
//! the |ΔR²| ≤ 0.005 target needs, at no extra cost on the `SMLAD` path.
//! Every accumulator's worst case (Σ|w|·|x|max + |b|) is kept below 2^31 by the
//! choice of weight scales, and the firmware loader re-checks it. Conv rows are rounded
//! with OPTQ's error compensation ([`super::optq`]) and every row is bias-corrected
//! (`QuantizeOptions`).

use super::float::{Prepared, SortedLayer, alpha, made_forward, max_pool};
use super::optq::{Compensator, SecondMoment};
use super::{BuildError, Calibration, FloatModel, QuantizeOptions, invalid};
use crate::format::{
    self, Biomarker, Bound, Cnn, Conv, Extension, Flow, Guard, Input, InputConditioning, Linear,
    Made, MadeLayer, Payload, Record, Requant,
};
use crate::kernels::made::reorder_made_row;
use crate::kernels::requant::{FAST_MIN_SHIFT, encode, encode_min_shift};
use crate::le::{Le, Text};
use crate::limits::WINDOW_LEN;
use alloc::format;
use alloc::vec;
use alloc::vec::Vec;
use cardiotwin_shared::Conditioning;

const ACC_ROOM: f64 = 1_073_741_824.0; // 2^30: room for |bias| and the context term
/// OPTQ's diagonal damping, as a fraction of the mean input second moment.
const OPTQ_DAMP: f64 = 0.01;

fn bytes_i8(v: &[i8]) -> Vec<u8> {
    v.iter().map(|&x| x as u8).collect()
}
fn bytes_i32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn qrow(w: &[f32], scale: f64) -> Vec<i8> {
    w.iter()
        .map(|&v| (f64::from(v) / scale).round().clamp(-127.0, 127.0) as i8)
        .collect()
}

/// Σ|q| of an int8 row.
fn l1_i8(q: &[i8]) -> f64 {
    q.iter().map(|&v| f64::from(v).abs()).sum()
}

fn qbias(b: f64, unit: f64) -> i32 {
    (b / unit).round().clamp(-2_147_483_000.0, 2_147_483_000.0) as i32
}

fn absmax(w: &[f32]) -> f64 {
    w.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()))
}

/// Requant tables as bytes.
struct OReq {
    m: Vec<u8>,
    s: Vec<u8>,
}

impl OReq {
    fn new(ratios: &[f64]) -> Self {
        let (m, s): (Vec<i32>, Vec<u8>) = ratios.iter().map(|&r| encode(r)).unzip();
        Self {
            m: bytes_i32(&m),
            s,
        }
    }
    /// For the layers requantised with `requant_fast`: shifts ≥ 33.
    fn fast(ratios: &[f64]) -> Self {
        let (m, s): (Vec<i32>, Vec<u8>) = ratios
            .iter()
            .map(|&r| encode_min_shift(r, FAST_MIN_SHIFT))
            .unzip();
        Self {
            m: bytes_i32(&m),
            s,
        }
    }
    fn view(&self) -> Requant<'_> {
        Requant {
            mult: Le::new(&self.m),
            shift: Le::new(&self.s),
        }
    }
}

struct OConv {
    c_in: u16,
    c_out: u16,
    kernel: u8,
    stride: u8,
    w: Vec<u8>,
    b: Vec<u8>,
    r: OReq,
}

struct OCnn {
    convs: Vec<OConv>,
    pool_after: u8,
    pool_kernel: u8,
}

struct OLinear {
    d_in: u16,
    d_out: u16,
    w: Vec<u8>,
    b: Vec<u8>,
    r: OReq,
}

struct OLayer {
    deg: Vec<u8>,
    w: Vec<u8>,
    b: Vec<u8>,
    r: OReq,
}

struct OMade {
    x_inv: f32,
    in_deg: Vec<u8>,
    layers: Vec<OLayer>,
    cw: Vec<u8>,
    cr: OReq,
    out_deg: Vec<u8>,
    ow: Vec<u8>,
    ob: Vec<u8>,
    osc: Vec<u8>,
}

/// Strided samples of |activation| plus the exact maximum, for percentiles.
#[derive(Default, Clone)]
struct Range {
    samples: Vec<f32>,
    max: f32,
}

impl Range {
    fn add(&mut self, v: &[f32], keep: usize) {
        let step = (v.len() / keep.max(1)).max(1);
        for (i, &x) in v.iter().enumerate() {
            let a = x.abs();
            if a > self.max {
                self.max = a;
            }
            if i % step == 0 {
                self.samples.push(a);
            }
        }
    }
    fn percentile(&mut self, p: f32) -> f64 {
        if self.samples.is_empty() || p >= 100.0 {
            return f64::from(self.max);
        }
        self.samples.sort_by(|a, b| a.total_cmp(b));
        let k = ((f64::from(p) / 100.0) * (self.samples.len() - 1) as f64).round() as usize;
        f64::from(self.samples[k.min(self.samples.len() - 1)])
    }
}

/// Per-channel means of a layer input over the calibration set.
#[derive(Default, Clone)]
struct ChannelMean {
    sum: Vec<f64>,
    n: f64,
}

impl ChannelMean {
    /// Adds channel-last values `v` of `ch` channels.
    fn add(&mut self, v: &[f32], ch: usize) {
        if self.sum.len() != ch {
            self.sum = vec![0.0; ch];
        }
        for row in v.chunks_exact(ch.max(1)) {
            for (a, &x) in self.sum.iter_mut().zip(row) {
                *a += f64::from(x);
            }
            self.n += 1.0;
        }
    }

    fn mean(&self, c: usize) -> f64 {
        self.sum.get(c).map_or(0.0, |s| s / self.n.max(1.0))
    }
}

/// Σ (w_j − q_j·scale)·mean(j): the mean error of a quantised row on the calibration
/// inputs (added to the bias it is corrected).
fn rounding_shift(w: &[f32], q: &[i8], scale: f64, mean: impl Fn(usize) -> f64) -> f64 {
    w.iter()
        .zip(q)
        .enumerate()
        .map(|(j, (&v, &qv))| (f64::from(v) - f64::from(qv) * scale) * mean(j))
        .sum()
}

/// Largest multiplier the shift ≥ 33 requantisation represents (just under 2^−2).
const FAST_MAX: f64 = 0.2499;

/// Coarsens a layer's output scale where a multiplier would exceed [`FAST_MAX`]
/// (never for realistic layers: it needs |w|max · input range ≥ 32 × output range).
fn fit_fast(ratio: &mut [f64], s_out: &mut f64) {
    let mx = ratio.iter().fold(0.0f64, |m, &r| m.max(r));
    if mx > FAST_MAX {
        let f = mx / FAST_MAX;
        *s_out *= f;
        for r in ratio.iter_mut() {
            *r /= f;
        }
    }
}

fn floor_scale(range: f64, q: f64) -> f64 {
    (range / q).max(1e-12)
}

/// Quantises `model` with activation ranges from `calib` into complete `.ctm` bytes
/// (checked by the firmware's own loader before they are returned).
pub fn quantize(
    model: &FloatModel,
    calib: &Calibration,
    opts: &QuantizeOptions,
) -> Result<Vec<u8>, BuildError> {
    let ns = model.signals.len();
    if ns == 0 || model.cnns.len() != ns || model.preprocess.len() != ns {
        return Err(invalid(
            "signals",
            format!(
                "{ns} signals with {} CNNs and {} preprocessing configs",
                model.cnns.len(),
                model.preprocess.len()
            ),
        ));
    }
    let dim = model.flow.dim;
    if model.biomarkers.len() != dim || dim == 0 || dim > crate::limits::MAX_DIM {
        return Err(invalid(
            "flow.dim",
            format!(
                "{dim} variables with {} biomarkers (1..=16)",
                model.biomarkers.len()
            ),
        ));
    }
    let cases = calib.windows.len().min(calib.theta_z.len());
    if cases == 0 {
        return Err(invalid(
            "calibration",
            "needs at least one case with windows and theta_z",
        ));
    }
    if !(opts.cnn_percentile > 0.0 && opts.cnn_percentile <= 100.0 && opts.int16_headroom >= 1.0) {
        return Err(invalid(
            "options",
            "cnn_percentile in (0, 100] and int16_headroom ≥ 1",
        ));
    }
    let n_scalars = model.scalars();
    if !(model.conditioning.is_empty() || model.conditioning.len() == ns) {
        return Err(invalid(
            "conditioning",
            format!(
                "{} entries for {ns} inputs (one per input, or none)",
                model.conditioning.len()
            ),
        ));
    }
    if n_scalars > 0 && calib.scalars.len() < cases {
        return Err(invalid(
            "calibration.scalars",
            format!("{n_scalars} context scalars per case for all {cases} cases"),
        ));
    }
    let prep = Prepared::new(model)?;
    let keep = (65_536 / cases).clamp(64, 4096);
    let mut scalar_max = vec![0.0f32; n_scalars];

    // ---- calibration: float forward passes, ranges per stage ----
    let mut cnn_ranges: Vec<Vec<Range>> = model
        .cnns
        .iter()
        .map(|c| vec![Range::default(); c.convs.len() + 1])
        .collect();
    // Means of every conv input (pooled where the CNN pools), of the CNN features and
    // of every MADE layer input, for the bias correction.
    let mut conv_means: Vec<Vec<ChannelMean>> = model
        .cnns
        .iter()
        .map(|c| vec![ChannelMean::default(); c.convs.len()])
        .collect();
    // Second moments of every conv input patch, for the error-compensating rounding.
    let mut conv_moments: Vec<Vec<SecondMoment>> = model
        .cnns
        .iter()
        .map(|c| vec![SecondMoment::default(); c.convs.len()])
        .collect();
    let mut feat_mean = ChannelMean::default();
    let mut made_means: Vec<Vec<ChannelMean>> = prep
        .mades
        .iter()
        .map(|m| vec![ChannelMean::default(); m.layers.len() + 1])
        .collect();
    let mut proj_max = 0.0f32;
    let nt = prep.mades.len();
    let mut x_max = vec![0.0f32; nt];
    let mut h_max: Vec<Vec<f32>> = prep
        .mades
        .iter()
        .map(|m| vec![0.0f32; m.layers.len()])
        .collect();
    for c in 0..cases {
        let ws: Vec<&[f32]> = calib.windows[c].iter().map(|w| w.as_slice()).collect();
        if ws.len() != ns
            || ws
                .iter()
                .any(|w| w.len() != WINDOW_LEN || w.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(
                format!("calibration.windows[{c}]"),
                format!("{ns} finite windows of {WINDOW_LEN}"),
            ));
        }
        let scal: &[f32] = calib.scalars.get(c).map_or(&[], |v| v.as_slice());
        if scal.len() != n_scalars || scal.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                format!("calibration.scalars[{c}]"),
                format!("{n_scalars} finite values"),
            ));
        }
        for (m, v) in scalar_max.iter_mut().zip(scal) {
            *m = m.max(v.abs());
        }
        let (feats, ctx) = prep.context(model, &ws, scal, &mut |s, i, v| {
            cnn_ranges[s][i].add(v, keep);
            let cnn = &model.cnns[s];
            if (opts.bias_correction || opts.error_compensation) && i < cnn.convs.len() {
                let ch = if i == 0 { 1 } else { cnn.convs[i - 1].c_out };
                let pooled;
                let input = if i == cnn.pool_after {
                    pooled = max_pool(v, ch, cnn.pool_kernel);
                    &pooled[..]
                } else {
                    v
                };
                if opts.bias_correction {
                    conv_means[s][i].add(input, ch);
                }
                if opts.error_compensation {
                    let c = &cnn.convs[i];
                    conv_moments[s][i].add_patches(input, ch, c.kernel, c.stride);
                }
            }
        });
        if opts.bias_correction {
            feat_mean.add(&feats, feats.len());
        }
        if prep.projection.is_some() {
            proj_max = ctx.iter().fold(proj_max, |m, v| m.max(v.abs()));
        }
        let cts = prep.context_terms(&ctx);
        let mut x = calib.theta_z[c].clone();
        if x.len() != dim || x.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                format!("calibration.theta_z[{c}]"),
                format!("{dim} finite values"),
            ));
        }
        for t in 0..nt {
            if t > 0 {
                let p = &model.flow.perms[t - 1];
                x = (0..dim).map(|j| x[p[j]]).collect();
            }
            x_max[t] = x.iter().fold(x_max[t], |m, v| m.max(v.abs()));
            let (hs, out) = made_forward(&prep.mades[t], &cts[t], &x);
            for (l, h) in hs.iter().enumerate() {
                h_max[t][l] = h.iter().fold(h_max[t][l], |m, &v| m.max(v));
            }
            if opts.bias_correction {
                made_means[t][0].add(&x, x.len());
                for (l, h) in hs.iter().enumerate() {
                    made_means[t][l + 1].add(h, h.len());
                }
            }
            for k in 0..dim {
                let al = alpha(out[dim + k], model.flow.log_scale_bound);
                x[k] = (x[k] - out[k]) * crate::kernels::fastmath::exp(-al);
            }
        }
    }
    if model.flow.perms.len() + 1 != nt
        || model.flow.perms.iter().any(|p| {
            let mut s = p.clone();
            s.sort_unstable();
            s != (0..dim).collect::<Vec<_>>()
        })
    {
        return Err(invalid(
            "flow.perms",
            "one permutation of 0..D between consecutive transforms",
        ));
    }

    // ---- CNNs ----
    let mut inputs = Vec::new();
    let mut ocnns = Vec::new();
    let mut feat_scale = Vec::new(); // per signal
    for (s, cnn) in model.cnns.iter().enumerate() {
        let r = &mut cnn_ranges[s];
        let s_in = floor_scale(r[0].percentile(opts.cnn_percentile), 32767.0);
        inputs.push(Input {
            kind: model.signals[s],
            config: model.preprocess[s],
            inv_scale: (1.0 / s_in) as f32,
        });
        let mut s_prev = s_in;
        let mut convs = Vec::new();
        for (i, c) in cnn.convs.iter().enumerate() {
            let field = format!("cnns[{s}].convs[{i}]");
            if c.weight.len() != c.c_out * c.c_in * c.kernel || c.bias.len() != c.c_out {
                return Err(invalid(
                    field,
                    "weight must be c_out × c_in × kernel, bias c_out",
                ));
            }
            if c.weight.iter().chain(&c.bias).any(|v| !v.is_finite()) {
                return Err(invalid(field, "non-finite weights"));
            }
            let s_out = floor_scale(r[i + 1].percentile(opts.cnn_percentile), 32767.0);
            let comp = Compensator::new(&conv_moments[s][i], OPTQ_DAMP)
                .filter(|m| m.len() == c.c_in * c.kernel);
            let (mut w, mut b, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
            for o in 0..c.c_out {
                // [o][i][k] → [o][k][i]
                let row: Vec<f32> = (0..c.kernel)
                    .flat_map(|k| (0..c.c_in).map(move |ci| (ci, k)))
                    .map(|(ci, k)| c.weight[(o * c.c_in + ci) * c.kernel + k])
                    .collect();
                let bias = f64::from(c.bias[o]);
                // Σ|q_w|·32768 (int16 inputs) within ACC_ROOM.
                let l1: f64 = row.iter().map(|v| f64::from(v.abs())).sum();
                let sw = (absmax(&row) / 127.0)
                    .max(bias.abs() / (s_prev * ACC_ROOM))
                    .max(l1 * 32768.0 / ACC_ROOM)
                    .max(1e-30);
                let plain = qrow(&row, sw);
                // The compensated row must keep the accumulator bound of the plain one.
                let bound = ACC_ROOM.max(l1_i8(&plain) * 32768.0);
                let q = comp
                    .as_ref()
                    .map(|m| m.round_row(&row, sw))
                    .filter(|q| l1_i8(q) * 32768.0 <= bound)
                    .unwrap_or(plain);
                let cm = &conv_means[s][i];
                let shift = if opts.bias_correction {
                    rounding_shift(&row, &q, sw, |j| cm.mean(j % c.c_in))
                } else {
                    0.0
                };
                w.extend(q);
                b.push(qbias(bias + shift, s_prev * sw));
                ratio.push(s_prev * sw / s_out);
            }
            let mut s_out = s_out;
            fit_fast(&mut ratio, &mut s_out);
            convs.push(OConv {
                c_in: c.c_in as u16,
                c_out: c.c_out as u16,
                kernel: c.kernel as u8,
                stride: c.stride as u8,
                w: bytes_i8(&w),
                b: bytes_i32(&b),
                r: OReq::fast(&ratio),
            });
            s_prev = s_out;
        }
        feat_scale.push(s_prev);
        ocnns.push(OCnn {
            convs,
            pool_after: cnn.pool_after as u8,
            pool_kernel: cnn.pool_kernel as u8,
        });
    }
    // Scale of each firmware feature (its signal's last activation scale).
    let mut fscale = Vec::new();
    for (s, cnn) in model.cnns.iter().enumerate() {
        let (t, c) = super::float::cnn_out_shape(cnn, WINDOW_LEN)?;
        fscale.extend(core::iter::repeat_n(feat_scale[s], t * c));
    }
    // The context scalars follow, each quantised to int16 on its own scale.
    let scalar_scale: Vec<f64> = scalar_max
        .iter()
        .map(|&m| floor_scale(f64::from(m) * f64::from(opts.int16_headroom), 32767.0))
        .collect();
    fscale.extend(&scalar_scale);

    // ---- projection ----
    let s_ctx = floor_scale(
        f64::from(proj_max) * f64::from(opts.int16_headroom),
        32767.0,
    );
    let oproj = match &prep.projection {
        Some((rows, bias)) => {
            let (mut w, mut b, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
            for (row, &bb) in rows.iter().zip(bias) {
                // Fold each feature's scale into its weight: the accumulator is then
                // in units of the weight scale alone.
                let folded: Vec<f32> = row
                    .iter()
                    .zip(&fscale)
                    .map(|(&v, &s)| (f64::from(v) * s) as f32)
                    .collect();
                let l1: f64 = folded.iter().map(|v| f64::from(v.abs())).sum();
                let sw = (absmax(&folded) / 127.0)
                    .max(f64::from(bb).abs() / ACC_ROOM)
                    .max(l1 * 32768.0 / ACC_ROOM)
                    .max(1e-30);
                let q = qrow(&folded, sw);
                let shift = if opts.bias_correction {
                    rounding_shift(&folded, &q, sw, |j| feat_mean.mean(j) / fscale[j])
                } else {
                    0.0
                };
                w.extend(q);
                b.push(qbias(f64::from(bb) + shift, sw));
                ratio.push(sw / s_ctx);
            }
            Some(OLinear {
                d_in: fscale.len() as u16,
                d_out: rows.len() as u16,
                w: bytes_i8(&w),
                b: bytes_i32(&b),
                r: OReq::new(&ratio),
            })
        }
        None => None,
    };
    // Real value of one context quantum, per context input.
    let cscale: Vec<f64> = match &oproj {
        Some(p) => vec![s_ctx; usize::from(p.d_out)],
        None => fscale.clone(),
    };
    let ctx_qmax: f64 = 32767.0;

    // ---- flow ----
    let mut omades = Vec::new();
    for (t, m) in prep.mades.iter().enumerate() {
        let s_x = floor_scale(
            f64::from(x_max[t]) * f64::from(opts.int16_headroom),
            32767.0,
        );
        let mut s_h: Vec<f64> = h_max[t]
            .iter()
            .map(|&h| floor_scale(f64::from(h) * f64::from(opts.int16_headroom), 32767.0))
            .collect();
        let mut layers = Vec::new();
        let mut cw = Vec::new();
        let mut cratio = Vec::new();
        for (l, layer) in m.layers.iter().enumerate() {
            let SortedLayer {
                degrees,
                rows,
                bias,
            } = layer;
            let s_in = if l == 0 { s_x } else { s_h[l - 1] };
            let (mut w, mut b, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
            for (o, row) in rows.iter().enumerate() {
                let bb = f64::from(bias[o]);
                let mut need = bb.abs();
                let mut crow = Vec::new();
                if l == 0 {
                    let folded: Vec<f32> = m.context[o]
                        .iter()
                        .zip(&cscale)
                        .map(|(&v, &s)| (f64::from(v) * s) as f32)
                        .collect();
                    need +=
                        folded.iter().map(|v| f64::from(v.abs())).sum::<f64>() * ctx_qmax * 1.01;
                    crow = folded;
                }
                let sw = (absmax(row) / 127.0)
                    .max(need / (s_in * ACC_ROOM))
                    .max(1e-30);
                let mut q = qrow(row, sw);
                let mm = &made_means[t][l];
                let shift = if opts.bias_correction {
                    rounding_shift(row, &q, sw, |j| mm.mean(j))
                } else {
                    0.0
                };
                reorder_made_row(&mut q);
                w.extend(q);
                b.push(qbias(bb + shift, s_in * sw));
                ratio.push(s_in * sw / s_h[l]);
                if l == 0 {
                    let swc = (absmax(&crow) / 127.0).max(1e-30);
                    cw.extend(qrow(&crow, swc));
                    cratio.push(swc / (s_in * sw));
                }
            }
            fit_fast(&mut ratio, &mut s_h[l]);
            layers.push(OLayer {
                deg: degrees.clone(),
                w: bytes_i8(&w),
                b: bytes_i32(&b),
                r: OReq::fast(&ratio),
            });
        }
        let s_last = *s_h.last().unwrap_or(&1.0);
        let (mut ow, mut ob, mut osc) = (Vec::new(), Vec::new(), Vec::new());
        for (row, &bb) in m.out_rows.iter().zip(&m.out_bias) {
            let bb = f64::from(bb);
            let sw = (absmax(row) / 127.0)
                .max(bb.abs() / (s_last * ACC_ROOM))
                .max(1e-30);
            let mut q = qrow(row, sw);
            let mm = &made_means[t][m.layers.len()];
            let shift = if opts.bias_correction {
                rounding_shift(row, &q, sw, |j| mm.mean(j))
            } else {
                0.0
            };
            reorder_made_row(&mut q);
            ow.extend(q);
            ob.push(qbias(bb + shift, s_last * sw));
            osc.push((s_last * sw) as f32);
        }
        omades.push(OMade {
            x_inv: (1.0 / s_x) as f32,
            in_deg: (1..=dim as u8).collect(),
            layers,
            cw: bytes_i8(&cw),
            cr: OReq::new(&cratio),
            out_deg: (0..2 * dim).map(|i| (i % dim + 1) as u8).collect(),
            ow: bytes_i8(&ow),
            ob: bytes_i32(&ob),
            osc: bytes_f32(&osc),
        });
    }
    let perms: Vec<Vec<u8>> = model
        .flow
        .perms
        .iter()
        .map(|p| p.iter().map(|&v| v as u8).collect())
        .collect();
    let bios: Vec<(Vec<u8>, Vec<u8>)> = model
        .biomarkers
        .iter()
        .map(|b| (b.name.as_bytes().to_vec(), b.unit.as_bytes().to_vec()))
        .collect();

    // ---- payload (borrowing the owned buffers) ----
    let cap = |what: &str| {
        invalid(
            what,
            "more entries than the firmware's fixed capacity (see firmware/src/limits.rs)",
        )
    };
    let mut p_inputs = heapless::Vec::new();
    for i in inputs {
        p_inputs.push(i).map_err(|_| cap("signals"))?;
    }
    let mut p_cnns = heapless::Vec::new();
    for c in &ocnns {
        let mut convs = heapless::Vec::new();
        for v in &c.convs {
            convs
                .push(Conv {
                    c_in: v.c_in,
                    c_out: v.c_out,
                    kernel: v.kernel,
                    stride: v.stride,
                    weight: Le::new(&v.w),
                    bias: Le::new(&v.b),
                    requant: v.r.view(),
                })
                .map_err(|_| cap("cnns[].convs"))?;
        }
        p_cnns
            .push(Cnn {
                convs,
                pool_after: c.pool_after,
                pool_kernel: c.pool_kernel,
            })
            .map_err(|_| cap("cnns"))?;
    }
    let mut transforms = heapless::Vec::new();
    for m in &omades {
        let mut layers = heapless::Vec::new();
        for l in &m.layers {
            layers
                .push(MadeLayer {
                    degrees: Le::new(&l.deg),
                    weight: Le::new(&l.w),
                    bias: Le::new(&l.b),
                    requant: l.r.view(),
                })
                .map_err(|_| cap("flow.transforms[].layers"))?;
        }
        transforms
            .push(Made {
                x_inv_scale: m.x_inv,
                input_degrees: Le::new(&m.in_deg),
                layers,
                context_weight: Le::new(&m.cw),
                context_requant: m.cr.view(),
                output_degrees: Le::new(&m.out_deg),
                output_weight: Le::new(&m.ow),
                output_bias: Le::new(&m.ob),
                output_scale: Le::new(&m.osc),
            })
            .map_err(|_| cap("flow.transforms"))?;
    }
    let mut p_perms = heapless::Vec::new();
    for p in &perms {
        p_perms.push(Le::new(p)).map_err(|_| cap("flow.perms"))?;
    }
    let mut p_bios = heapless::Vec::new();
    for (b, (name, unit)) in model.biomarkers.iter().zip(&bios) {
        p_bios
            .push(Biomarker {
                name: Text(Le::new(name)),
                unit: Text(Le::new(unit)),
                log: b.log,
                mean: b.mean,
                std: b.std,
            })
            .map_err(|_| cap("biomarkers"))?;
    }
    let context = match &oproj {
        Some(p) => p.d_out,
        None => fscale.len() as u16,
    };
    let payload = Payload {
        window_len: WINDOW_LEN as u16,
        inputs: p_inputs,
        cnns: p_cnns,
        projection: oproj.as_ref().map(|p| Linear {
            d_in: p.d_in,
            d_out: p.d_out,
            weight: Le::new(&p.w),
            bias: Le::new(&p.b),
            requant: p.r.view(),
        }),
        flow: Flow {
            dim: dim as u8,
            log_scale_bound: model.flow.log_scale_bound,
            context,
            context_qmax: ctx_qmax as u16,
            transforms,
            perms: p_perms,
        },
        biomarkers: p_bios,
    };
    let mut body = postcard::to_allocvec(&payload)
        .map_err(|e| invalid("payload", format!("postcard: {e}")))?;
    // Version 4 only when a record is needed, so every model without conditioning
    // keeps its version-3 bytes.
    let guard_bytes = model.guard.as_ref().map(|g| {
        (
            bytes_f32(&g.mean),
            bytes_i8(&g.whiten),
            bytes_f32(&g.row_scale),
        )
    });
    let mut version = format::OLDEST_FORMAT_VERSION;
    let mut ext = Extension::default();
    if (0..ns).any(|i| model.conditioning(i) != Conditioning::KEEP) {
        let mut conds = heapless::Vec::new();
        let mut next = scalar_scale.iter();
        for i in 0..ns {
            let c = model.conditioning(i);
            let scalar_inv_scale = if c.condition.has_scalar() {
                next.next().map_or(1.0, |s| (1.0 / s) as f32)
            } else {
                1.0
            };
            conds
                .push(InputConditioning {
                    conditioning: c,
                    scalar_inv_scale,
                })
                .map_err(|_| cap("conditioning"))?;
        }
        ext.records
            .push(Record::Inputs(conds))
            .map_err(|_| cap("extension.records"))?;
    }
    if !model.bounds.is_empty() {
        if model.bounds.len() != dim {
            return Err(invalid(
                "bounds",
                format!("{} bounds for {dim} biomarkers", model.bounds.len()),
            ));
        }
        let mut b = heapless::Vec::new();
        for &[lo, hi] in &model.bounds {
            b.push(Bound { lo, hi }).map_err(|_| cap("bounds"))?;
        }
        ext.records
            .push(Record::Bounds(b))
            .map_err(|_| cap("extension.records"))?;
    }
    if let (Some(g), Some((mean, whiten, row_scale))) = (&model.guard, &guard_bytes) {
        if !(g.threshold.is_finite() && g.threshold > 0.0) {
            return Err(invalid(
                "guard.threshold",
                "set it on held-out windows (export::with_threshold) before quantising",
            ));
        }
        ext.records
            .push(Record::Guard(Guard {
                mean: Le::new(mean),
                whiten: Le::new(whiten),
                row_scale: Le::new(row_scale),
                threshold: g.threshold,
                false_alarm: g.false_alarm,
            }))
            .map_err(|_| cap("extension.records"))?;
    }
    if !ext.records.is_empty() {
        let tail = postcard::to_allocvec(&ext)
            .map_err(|e| invalid("extension", format!("postcard: {e}")))?;
        body.extend_from_slice(&tail);
        version = format::FORMAT_VERSION;
    }
    let mut out = format::header_v(&body, version).to_vec();
    out.extend_from_slice(&body);
    crate::load(&out).map_err(BuildError::Load)?;
    Ok(out)
}
