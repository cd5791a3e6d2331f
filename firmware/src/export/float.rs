//! The f32 reference: the float model re-expressed in the firmware's layouts
//! (channel-last features, degree-sorted MADE units with prefix rows), its forward
//! passes (also used to calibrate the quantiser), and [`float_posterior`], which
//! samples with the very same base draws and arithmetic order as the integer path.

use super::{BuildError, FloatCnn, FloatDense, FloatMade, FloatModel, invalid};
use crate::flow::HALF_LN_2PI;
use crate::limits::WINDOW_LEN;
use crate::rng::Rng;
use alloc::format;
use alloc::vec;
use alloc::vec::Vec;

/// Output `(len, channels)` of every stage of a CNN, in the runtime's order (pool
/// where `pool_after` puts it).
pub(crate) fn cnn_out_shape(cnn: &FloatCnn, len: usize) -> Result<(usize, usize), BuildError> {
    let (mut l, mut c) = (len, 1usize);
    for (i, conv) in cnn.convs.iter().enumerate() {
        if i == cnn.pool_after {
            l /= cnn.pool_kernel.max(1);
        }
        if conv.kernel == 0 || conv.stride == 0 || l < conv.kernel {
            return Err(invalid(
                format!("cnn conv {i}"),
                "input shorter than the kernel",
            ));
        }
        l = (l - conv.kernel) / conv.stride + 1;
        c = conv.c_out;
    }
    if cnn.pool_after >= cnn.convs.len() {
        l /= cnn.pool_kernel.max(1);
    }
    Ok((l, c))
}

/// Runs a CNN in f32 on one window; activations channel-last `[t][c]`. `record(stage,
/// values)` sees the input (stage 0) and each convolution's output (stage i + 1).
/// Max-pool of channel-last `x` (`ch` channels) with kernel `k` (a partial last window
/// is dropped, as the firmware does).
pub(crate) fn max_pool(x: &[f32], ch: usize, k: usize) -> Vec<f32> {
    let n = x.len() / ch.max(1) / k.max(1);
    let mut o = vec![f32::MIN; n * ch];
    for t in 0..n {
        for j in 0..k {
            for c in 0..ch {
                o[t * ch + c] = o[t * ch + c].max(x[(t * k + j) * ch + c]);
            }
        }
    }
    o
}

pub(crate) fn cnn_forward(
    cnn: &FloatCnn,
    window: &[f32],
    record: &mut dyn FnMut(usize, &[f32]),
) -> Vec<f32> {
    record(0, window);
    let mut x = window.to_vec();
    let (mut len, mut ch) = (window.len(), 1usize);
    let pool = |x: &[f32], len: usize, ch: usize, k: usize| (max_pool(x, ch, k), len / k.max(1));
    for (i, conv) in cnn.convs.iter().enumerate() {
        if i == cnn.pool_after {
            (x, len) = pool(&x, len, ch, cnn.pool_kernel);
        }
        let (k, s, ci, co) = (conv.kernel, conv.stride, conv.c_in, conv.c_out);
        let nl = (len - k) / s + 1;
        let mut y = vec![0.0f32; nl * co];
        for t in 0..nl {
            for o in 0..co {
                let mut acc = conv.bias[o];
                for kk in 0..k {
                    for c in 0..ci {
                        acc += conv.weight[(o * ci + c) * k + kk] * x[(t * s + kk) * ch + c];
                    }
                }
                y[t * co + o] = acc.max(0.0);
            }
        }
        record(i + 1, &y);
        x = y;
        len = nl;
        ch = co;
    }
    if cnn.pool_after >= cnn.convs.len() {
        (x, _) = pool(&x, len, ch, cnn.pool_kernel);
    }
    x
}

/// `host[f]` for each firmware feature index `f`: the host flattens `[c][t]` per
/// signal, the firmware `[t][c]`; the context scalars follow in both, in input order.
pub(crate) fn feature_order(model: &FloatModel) -> Result<Vec<usize>, BuildError> {
    let mut order = Vec::new();
    let mut off = 0;
    for cnn in &model.cnns {
        let (t_len, c_len) = cnn_out_shape(cnn, WINDOW_LEN)?;
        for t in 0..t_len {
            for c in 0..c_len {
                order.push(off + c * t_len + t);
            }
        }
        off += t_len * c_len;
    }
    order.extend(off..off + model.scalars());
    Ok(order)
}

/// `windows` (one per input) and `scalars` (one per input that hands one) fit
/// `model`.
fn check_observation(
    model: &FloatModel,
    windows: &[&[f32]],
    scalars: &[f32],
) -> Result<(), BuildError> {
    if windows.len() != model.cnns.len() {
        return Err(BuildError::Infer(crate::InferError::WrongSignalCount {
            expected: model.cnns.len(),
            got: windows.len(),
        }));
    }
    if scalars.len() != model.scalars() {
        return Err(BuildError::Infer(crate::InferError::WrongScalarCount {
            expected: model.scalars(),
            got: scalars.len(),
        }));
    }
    if let Some(i) = scalars.iter().position(|v| !v.is_finite()) {
        return Err(BuildError::Infer(crate::InferError::BadScalar {
            signal: i,
        }));
    }
    for (signal, w) in windows.iter().enumerate() {
        if w.len() != WINDOW_LEN {
            return Err(BuildError::Infer(crate::InferError::WrongWindowLength {
                signal,
                expected: WINDOW_LEN,
                got: w.len(),
            }));
        }
        if let Some(index) = w.iter().position(|v| !v.is_finite()) {
            return Err(BuildError::Infer(crate::InferError::NonFinite {
                signal,
                index,
            }));
        }
    }
    Ok(())
}

/// The concatenated f32 CNN features of one observation in the float model's own
/// layout (`[channel][time]` per signal, model order): the columns of
/// `FloatModel::projection`, or of every MADE's context layer when there is none.
/// Host-side (export) helper, e.g. for data-aware factorisations of the context map.
pub fn float_features(model: &FloatModel, windows: &[&[f32]]) -> Result<Vec<f32>, BuildError> {
    float_features_scalars(model, windows, &[])
}

/// [`float_features`] of a model whose inputs hand context scalars: they follow the
/// CNN features.
pub fn float_features_scalars(
    model: &FloatModel,
    windows: &[&[f32]],
    scalars: &[f32],
) -> Result<Vec<f32>, BuildError> {
    check_observation(model, windows, scalars)?;
    let order = feature_order(model)?;
    let mut feats = Vec::with_capacity(order.len());
    for (cnn, w) in model.cnns.iter().zip(windows) {
        feats.extend(cnn_forward(cnn, w, &mut |_, _| {}));
    }
    feats.extend_from_slice(scalars);
    let mut host = vec![0.0f32; order.len()];
    for (f, &h) in order.iter().enumerate() {
        host[h] = feats[f];
    }
    Ok(host)
}

/// A dense layer with its columns in firmware feature order.
pub(crate) fn permute_columns(d: &FloatDense, order: &[usize]) -> Vec<Vec<f32>> {
    (0..d.d_out)
        .map(|o| order.iter().map(|&h| d.weight[o * d.d_in + h]).collect())
        .collect()
}

/// One MADE layer over degree-sorted units with prefix rows.
#[derive(Debug, Clone)]
pub(crate) struct SortedLayer {
    pub degrees: Vec<u8>,
    pub rows: Vec<Vec<f32>>,
    pub bias: Vec<f32>,
}

/// A MADE re-expressed for one-pass inversion.
#[derive(Debug, Clone)]
pub(crate) struct SortedMade {
    /// Input layer first; its bias is `b_in + b_ctx`.
    pub layers: Vec<SortedLayer>,
    /// `[H₁ sorted][context]`, firmware feature order.
    pub context: Vec<Vec<f32>>,
    /// `2D` prefix rows, μ then a.
    pub out_rows: Vec<Vec<f32>>,
    pub out_bias: Vec<f32>,
}

fn stable_sort_perm(deg: &[usize]) -> Vec<usize> {
    let mut p: Vec<usize> = (0..deg.len()).collect();
    p.sort_by_key(|&i| deg[i]);
    p
}

fn check_dense(d: &FloatDense, d_in: usize, d_out: usize, field: &str) -> Result<(), BuildError> {
    if d.d_in != d_in || d.d_out != d_out || d.weight.len() != d_in * d_out || d.bias.len() != d_out
    {
        return Err(invalid(
            field,
            format!(
                "{}×{} with {} weights and {} biases; expected {d_out}×{d_in}",
                d.d_out,
                d.d_in,
                d.weight.len(),
                d.bias.len()
            ),
        ));
    }
    if d.weight.iter().chain(&d.bias).any(|v| !v.is_finite()) {
        return Err(invalid(field, "non-finite weights"));
    }
    Ok(())
}

/// Sorts a MADE's hidden units by degree and cuts its rows to the prefixes the
/// degrees allow (masked-out weights must be zero).
pub(crate) fn sort_made(
    m: &FloatMade,
    t: usize,
    dim: usize,
    ctx_cols: &[usize],
) -> Result<SortedMade, BuildError> {
    let f = |what: &str| format!("flow.transforms[{t}].{what}");
    if m.input_degrees != (1..=dim).collect::<Vec<_>>() {
        return Err(invalid(f("input_degrees"), "must be 1..=D"));
    }
    let od: Vec<usize> = (0..2 * dim).map(|i| i % dim + 1).collect();
    if m.output_degrees != od {
        return Err(invalid(
            f("output_degrees"),
            "must be (i mod D) + 1 for i < 2D",
        ));
    }
    let nl = m.hidden.len() + 1;
    if m.hidden_degrees.len() != nl {
        return Err(invalid(
            f("hidden_degrees"),
            format!("{} lists for {nl} hidden layers", m.hidden_degrees.len()),
        ));
    }
    for (l, d) in m.hidden_degrees.iter().enumerate() {
        if d.iter().any(|&v| v >= dim.max(1)) {
            return Err(invalid(
                f(&format!("hidden_degrees[{l}]")),
                "degrees must be below D",
            ));
        }
    }
    let h1 = m.hidden_degrees[0].len();
    check_dense(&m.input, dim, h1, &f("input"))?;
    check_dense(&m.context, m.context.d_in, h1, &f("context"))?;
    if m.context.d_in != ctx_cols.len() {
        return Err(invalid(
            f("context.d_in"),
            format!("{} for a context of {}", m.context.d_in, ctx_cols.len()),
        ));
    }
    let mut layers = Vec::new();
    let mut prev_perm: Vec<usize> = (0..dim).collect();
    let mut prev_deg: Vec<usize> = m.input_degrees.clone();
    let mut context = Vec::new();
    for l in 0..nl {
        let deg = &m.hidden_degrees[l];
        let d = if l == 0 { &m.input } else { &m.hidden[l - 1] };
        check_dense(d, prev_deg.len(), deg.len(), &f(&format!("layers[{l}]")))?;
        let perm = stable_sort_perm(deg);
        let sorted_prev: Vec<usize> = prev_perm.iter().map(|&i| prev_deg[i]).collect();
        let mut rows = Vec::new();
        let mut bias = Vec::new();
        for &o in &perm {
            let n = sorted_prev.iter().take_while(|&&pd| pd <= deg[o]).count();
            let full: Vec<f32> = prev_perm
                .iter()
                .map(|&j| d.weight[o * d.d_in + j])
                .collect();
            if full[n..].iter().any(|&w| w != 0.0) {
                return Err(invalid(
                    f(&format!("layers[{l}].weight")),
                    "non-zero weight outside the MADE mask (weights must be masked)",
                ));
            }
            rows.push(full[..n].to_vec());
            bias.push(if l == 0 {
                d.bias[o] + m.context.bias[o]
            } else {
                d.bias[o]
            });
            if l == 0 {
                context.push(
                    ctx_cols
                        .iter()
                        .map(|&h| m.context.weight[o * m.context.d_in + h])
                        .collect(),
                );
            }
        }
        layers.push(SortedLayer {
            degrees: perm.iter().map(|&o| deg[o] as u8).collect(),
            rows,
            bias,
        });
        prev_deg = deg.clone();
        prev_perm = perm;
    }
    let last = prev_deg.len();
    check_dense(&m.output, last, 2 * dim, &f("output"))?;
    let sorted_last: Vec<usize> = prev_perm.iter().map(|&i| prev_deg[i]).collect();
    let mut out_rows = Vec::new();
    for (i, &d) in od.iter().enumerate() {
        let n = sorted_last.iter().take_while(|&&pd| pd < d).count();
        let full: Vec<f32> = prev_perm
            .iter()
            .map(|&j| m.output.weight[i * last + j])
            .collect();
        if full[n..].iter().any(|&w| w != 0.0) {
            return Err(invalid(
                f("output.weight"),
                "non-zero weight outside the MADE mask",
            ));
        }
        out_rows.push(full[..n].to_vec());
    }
    Ok(SortedMade {
        layers,
        context,
        out_rows,
        out_bias: m.output.bias.clone(),
    })
}

fn dot(w: &[f32], x: &[f32]) -> f32 {
    let mut s = 0.0f32;
    for (a, b) in w.iter().zip(x) {
        s += a * b;
    }
    s
}

/// Everything the f32 reference needs, prepared once per model.
pub(crate) struct Prepared {
    pub projection: Option<(Vec<Vec<f32>>, Vec<f32>)>,
    pub mades: Vec<SortedMade>,
}

impl Prepared {
    pub fn new(model: &FloatModel) -> Result<Self, BuildError> {
        let order = feature_order(model)?;
        let projection = match &model.projection {
            Some(p) => {
                check_dense(p, order.len(), p.d_out, "projection")?;
                Some((permute_columns(p, &order), p.bias.clone()))
            }
            None => None,
        };
        let ctx_cols: Vec<usize> = match &model.projection {
            Some(p) => (0..p.d_out).collect(),
            None => order.clone(),
        };
        let dim = model.flow.dim;
        let mades = model
            .flow
            .transforms
            .iter()
            .enumerate()
            .map(|(t, m)| sort_made(m, t, dim, &ctx_cols))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { projection, mades })
    }

    /// Features (firmware order, context scalars last) and context of one
    /// observation.
    pub fn context(
        &self,
        model: &FloatModel,
        windows: &[&[f32]],
        scalars: &[f32],
        record: &mut dyn FnMut(usize, usize, &[f32]),
    ) -> (Vec<f32>, Vec<f32>) {
        let mut feats = Vec::new();
        for (s, (cnn, w)) in model.cnns.iter().zip(windows).enumerate() {
            feats.extend(cnn_forward(cnn, w, &mut |i, v| record(s, i, v)));
        }
        feats.extend_from_slice(scalars);
        let ctx = match &self.projection {
            Some((rows, b)) => rows
                .iter()
                .zip(b)
                .map(|(r, &bb)| dot(r, &feats) + bb)
                .collect(),
            None => feats.clone(),
        };
        (feats, ctx)
    }

    /// Context terms of every transform's input layer.
    pub fn context_terms(&self, ctx: &[f32]) -> Vec<Vec<f32>> {
        self.mades
            .iter()
            .map(|m| {
                m.context
                    .iter()
                    .zip(&m.layers[0].bias)
                    .map(|(r, &b)| dot(r, ctx) + b)
                    .collect()
            })
            .collect()
    }
}

/// `α = B·tanh(a/B)`, as the integer path computes it.
pub(crate) fn alpha(a: f32, bound: f32) -> f32 {
    crate::flow::alpha(a, bound)
}

/// Hidden layers of a sorted MADE at `x` (all units; `hidden[l][o]`), then μ, a.
pub(crate) fn made_forward(m: &SortedMade, ct: &[f32], x: &[f32]) -> (Vec<Vec<f32>>, Vec<f32>) {
    let mut hs: Vec<Vec<f32>> = Vec::new();
    for (l, layer) in m.layers.iter().enumerate() {
        let input: &[f32] = if l == 0 { x } else { &hs[l - 1] };
        let acc0 = |o: usize| if l == 0 { ct[o] } else { layer.bias[o] };
        let h: Vec<f32> = layer
            .rows
            .iter()
            .enumerate()
            .map(|(o, r)| (acc0(o) + dot(r, input)).max(0.0))
            .collect();
        hs.push(h);
    }
    let last = hs.last().cloned().unwrap_or_default();
    let out = m
        .out_rows
        .iter()
        .zip(&m.out_bias)
        .map(|(r, &b)| dot(r, &last) + b)
        .collect();
    (hs, out)
}

/// Inverts a sorted MADE in f32 (variable by variable; each output reads only final
/// inputs, as on the integer path).
fn invert(m: &SortedMade, ct: &[f32], bound: f32, z: &[f32]) -> (Vec<f32>, f32) {
    let d = z.len();
    let mut y = vec![0.0f32; d];
    let mut sum = 0.0f32;
    for k in 0..d {
        let (_, out) = made_forward(m, ct, &y);
        let al = alpha(out[d + k], bound);
        y[k] = z[k] * crate::kernels::fastmath::exp(al) + out[k];
        sum += al;
    }
    (y, sum)
}

/// The f32 reference posterior: `n` samples (`n × dim`, physical units) and their
/// physical-space log densities, with the same base draws (`Rng::new(seed)`) and
/// de-standardisation as [`crate::Model::posterior`].
pub fn float_posterior(
    model: &FloatModel,
    windows: &[&[f32]],
    n: usize,
    seed: u64,
) -> Result<(Vec<f32>, Vec<f32>), BuildError> {
    float_posterior_scalars(model, windows, &[], n, seed)
}

/// [`float_posterior`] of a model whose inputs hand context scalars (one per such
/// input, in input order, standardised), as [`crate::Model::posterior_scalars`].
pub fn float_posterior_scalars(
    model: &FloatModel,
    windows: &[&[f32]],
    scalars: &[f32],
    n: usize,
    seed: u64,
) -> Result<(Vec<f32>, Vec<f32>), BuildError> {
    check_observation(model, windows, scalars)?;
    if n == 0 {
        return Err(BuildError::Infer(crate::InferError::NoSamples));
    }
    let prep = Prepared::new(model)?;
    let (_, ctx) = prep.context(model, windows, scalars, &mut |_, _, _| {});
    let cts = prep.context_terms(&ctx);
    let d = model.flow.dim;
    let mut log_std = 0.0f32;
    for b in &model.biomarkers {
        log_std += crate::kernels::fastmath::ln(b.std);
    }
    let mut rng = Rng::new(seed);
    let mut samples = Vec::with_capacity(n * d);
    let mut log_q = Vec::with_capacity(n);
    // Rejection outside the bounds as the device does it: every row drawn once, then
    // round after round each row still outside drawn again in row order, so both
    // consume the same base draws and an accepted draw keeps its row.
    let inside = |x: &[f32]| {
        model.bounds.is_empty()
            || x.iter()
                .zip(&model.bounds)
                .all(|(v, b)| *v >= b[0] && *v <= b[1])
    };
    let mut ok = Vec::with_capacity(n);
    for _ in 0..n {
        let (x, lq) = draw_one(model, &prep, &cts, &mut rng, log_std);
        ok.push(inside(&x));
        samples.extend_from_slice(&x);
        log_q.push(lq);
    }
    let mut drawn = n;
    let mut missing = ok.iter().filter(|v| !**v).count();
    while missing > 0 {
        for k in 0..n {
            if ok[k] {
                continue;
            }
            if drawn >= crate::limits::MAX_DRAWS_PER_SAMPLE.saturating_mul(n) {
                return Err(BuildError::Infer(crate::InferError::OutsideBounds {
                    accepted: n - missing,
                    drawn,
                }));
            }
            let (x, lq) = draw_one(model, &prep, &cts, &mut rng, log_std);
            drawn += 1;
            if inside(&x) {
                samples[k * d..(k + 1) * d].copy_from_slice(&x);
                log_q[k] = lq;
                ok[k] = true;
                missing -= 1;
            }
        }
    }
    if drawn > n {
        let c = crate::kernels::fastmath::ln(drawn as f32 / n as f32);
        for lq in log_q.iter_mut() {
            *lq += c;
        }
    }
    Ok((samples, log_q))
}

/// One draw of the f32 reference: physical-unit sample and its log density.
fn draw_one(
    model: &FloatModel,
    prep: &Prepared,
    cts: &[Vec<f32>],
    rng: &mut Rng,
    log_std: f32,
) -> (Vec<f32>, f32) {
    let d = model.flow.dim;
    let bound = model.flow.log_scale_bound;
    let mut x: Vec<f32> = Vec::with_capacity(d);
    let mut sq = 0.0f32;
    for _ in 0..d {
        let v = rng.normal();
        sq += v * v;
        x.push(v);
    }
    let mut lq = -0.5 * sq - d as f32 * HALF_LN_2PI;
    for t in (0..prep.mades.len()).rev() {
        let (y, sa) = invert(&prep.mades[t], &cts[t], bound, &x);
        lq -= sa;
        if t > 0 {
            for (j, &v) in y.iter().enumerate() {
                x[model.flow.perms[t - 1][j]] = v;
            }
        } else {
            x = y;
        }
    }
    let mut jac = -log_std;
    for (v, b) in x.iter_mut().zip(&model.biomarkers) {
        let phi = *v * b.std + b.mean;
        if b.log {
            jac -= phi;
            *v = crate::kernels::fastmath::exp(phi);
        } else {
            *v = phi;
        }
    }
    (x, lq + jac)
}
