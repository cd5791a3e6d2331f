//! The embedding on integers: each window → int16 (the model's input quantiser) →
//! its CNN (channel-last int16 activations in one arena, input at the back and output
//! at the front of each stage, the first convolution computed row by row into a line
//! buffer) → int16 features, concatenated → the context (int16 projection, or the
//! features themselves).

use crate::error::InferError;
use crate::format::{Cnn, Conv};
use crate::kernels::Path;
use crate::kernels::conv::{
    Coeffs, Prepared, conv_at, conv_at_dsp, conv_k3c1_pair, dsp_shape, is_k3c1, prepare_w16,
    widen_patch,
};
use crate::kernels::conv_dsp::PatchBuf;
use crate::kernels::dense::dot_i8_i16;
use crate::kernels::requant::requant_i16;
use crate::limits::*;
use crate::model::{Model, Stage, cnn_plan, conv_out_len};

/// 8-byte aligned storage (the DSP loops load pairs of words).
#[repr(C, align(8))]
#[derive(Debug, Clone, Copy)]
pub struct A8<T>(pub T);

/// Working memory of one CNN. Activations live in one arena: each stage reads its
/// input from the back and writes its output from the front (the loader proves the
/// writes never overtake the reads), then the output moves to the back for the next
/// stage.
#[derive(Debug, Clone)]
#[repr(C)]
pub struct CnnScratch {
    patch: PatchBuf,
    /// 8-byte aligned: between CNN runs it is lent to a preprocessing stream and to
    /// the sample buffers ([`crate::Scratch::stream`], [`crate::Model::sample_in_scratch`]).
    arena: A8<[i16; ACT_ARENA]>,
    rows: [i16; MAX_PATCH],
    tmp: [i16; MAX_PATCH],
}

impl CnnScratch {
    /// Zeroed.
    pub const fn new() -> Self {
        Self {
            patch: PatchBuf::new(),
            arena: A8([0; ACT_ARENA]),
            rows: [0; MAX_PATCH],
            tmp: [0; MAX_PATCH],
        }
    }
}

impl CnnScratch {
    /// The activation arena's storage (`2 × ACT_ARENA` bytes, 8-byte aligned), for
    /// the other uses it is lent to between CNN runs.
    pub(crate) fn arena_ptr(&mut self) -> *mut u8 {
        (&raw mut self.arena.0).cast()
    }
}

impl Default for CnnScratch {
    fn default() -> Self {
        Self::new()
    }
}

const INTERNAL: InferError = InferError::Internal {
    what: "a CNN buffer the loader sized was too small",
};

/// One layer ready to run: its DSP weights (if the path is DSP and they fit).
struct Layer<'c, 'a> {
    c: &'c Conv<'a>,
    dsp: Option<(Prepared, usize, Coeffs)>,
    patch: usize,
    /// The DSP path runs this layer on [`conv_k3c1_pair`] (`dsp` then holds its
    /// records and no weights).
    pair: bool,
}

impl Layer<'_, '_> {
    /// The [`conv_k3c1_pair`] records, if this layer runs on that kernel.
    fn pair(&self) -> Option<&Coeffs> {
        match &self.dsp {
            Some((_, _, k)) if self.pair => Some(k),
            _ => None,
        }
    }

    /// Rows `r` and `r + 1` of a [`Layer::pair`] layer: `input` holds its rows from
    /// `p0` (row `r`'s first sample) with stride `st`; outputs into `ya`, `yb`.
    /// Returns `false` if an input is missing.
    fn two_rows(
        &self,
        k: &Coeffs,
        input: &[i16],
        p0: usize,
        st: usize,
        ya: &mut [i16],
        yb: &mut [i16],
    ) -> bool {
        let x3 = |at: usize| -> Option<[i16; 3]> { input.get(at..at + 3)?.try_into().ok() };
        let (Some(xa), Some(xb)) = (x3(p0), x3(p0 + st)) else {
            return false;
        };
        conv_k3c1_pair(k, usize::from(self.c.c_out), xa, xb, ya, yb);
        true
    }

    /// Stages the patch (widened into `pb` on the DSP path, copied into `tmp`
    /// otherwise), so the output may then overwrite the input.
    #[inline]
    fn load(&self, patch: &[i16], pb: &mut PatchBuf, tmp: &mut [i16]) {
        match &self.dsp {
            Some((sh, _, _)) if !self.pair => {
                widen_patch(patch, sh.blocks, pb);
            }
            _ => {
                if let Some(t) = tmp.get_mut(..patch.len()) {
                    t.copy_from_slice(patch);
                }
            }
        }
    }

    /// The outputs of the staged patch.
    #[inline]
    fn compute(&self, w16: &[i16], pb: &PatchBuf, tmp: &[i16], out: &mut [i16]) {
        match &self.dsp {
            Some((sh, at, k)) if !self.pair => {
                let n = 4 * sh.blocks;
                let x = pb.0.get(pb.0.len().saturating_sub(n)..).unwrap_or(&[]);
                conv_at_dsp(*sh, k, w16.get(*at..).unwrap_or(&[]), x, out)
            }
            _ => conv_at(self.c, tmp.get(..self.patch).unwrap_or(&[]), out),
        }
    }
}

/// Prepares `c`'s DSP weights in `w16` from `*at` on (and advances `*at` past
/// them), if the path is DSP and they fit; otherwise the layer runs portably.
/// Layers are built one at a time (each holds ~0.9 KB of coefficients), not as an
/// array that is mapped and moved.
fn layer<'c, 'a>(c: &'c Conv<'a>, path: Path, w16: &mut [i16], at: &mut usize) -> Layer<'c, 'a> {
    let pair = path == Path::Dsp && is_k3c1(c);
    let dsp = match path {
        Path::Portable => None,
        Path::Dsp if pair => Some((dsp_shape(c), *at, Coeffs::new_k3c1(c))),
        Path::Dsp => w16
            .get_mut(*at..)
            .and_then(|w| prepare_w16(c, w))
            .map(|sh| {
                let r = (sh, *at, Coeffs::new(c));
                *at += sh.len();
                r
            }),
    };
    Layer {
        c,
        dsp,
        patch: usize::from(c.kernel) * usize::from(c.c_in),
        pair,
    }
}

/// One whole convolution layer: `input` holds `len` channel-last rows of `c.c_in`;
/// writes the output rows into `out`. `w16`/`pb` are the DSP scratch. Returns the
/// output length, `None` if a buffer is too small.
pub fn conv_layer(
    c: &Conv<'_>,
    input: &[i16],
    len: usize,
    path: Path,
    w16: &mut [i16],
    pb: &mut PatchBuf,
    out: &mut [i16],
) -> Option<usize> {
    let (k, st, ci, co) = (
        usize::from(c.kernel),
        usize::from(c.stride),
        usize::from(c.c_in),
        usize::from(c.c_out),
    );
    let nl = conv_out_len(len, k, st)?;
    let l = layer(c, path, w16, &mut 0);
    let mut from = 0;
    if let Some(kp) = l.pair() {
        // Two rows at a time (an odd last row below).
        for (t, o) in out.chunks_exact_mut(2 * co).take(nl / 2).enumerate() {
            let (ya, yb) = o.split_at_mut_checked(co)?;
            if !l.two_rows(kp, input, 2 * t * st * ci, st * ci, ya, yb) {
                return None;
            }
        }
        from = nl & !1;
    }
    let mut tmp = [0i16; MAX_PATCH];
    for (t, o) in out.chunks_exact_mut(co).take(nl).enumerate().skip(from) {
        let patch = input.get(t * st * ci..(t * st + k) * ci)?;
        l.load(patch, pb, &mut tmp);
        l.compute(w16, pb, &tmp, o);
    }
    Some(nl)
}

/// One convolution over the arena: input `len` rows of `ci` at the back, output from
/// the front.
fn conv_in_arena(
    l: &Layer<'_, '_>,
    s: &mut CnnScratch,
    w16: &[i16],
    len: usize,
    ci: usize,
) -> Result<usize, InferError> {
    let (k, st, co) = (
        usize::from(l.c.kernel),
        usize::from(l.c.stride),
        usize::from(l.c.c_out),
    );
    let nl = conv_out_len(len, k, st).ok_or(INTERNAL)?;
    let base = ACT_ARENA.checked_sub(len * ci).ok_or(INTERNAL)?;
    let mut from = 0;
    if let Some(kp) = l.pair().filter(|_| st * ci + 3 <= 2 * MAX_KERNEL + 2) {
        // Two rows at a time: both inputs are read before the outputs are written,
        // which stay behind the reads (the loader's rule).
        for t in (0..nl / 2).map(|t| 2 * t) {
            let mut xs = [0i16; 2 * MAX_KERNEL + 2];
            let p0 = base + t * st * ci;
            let n = (st * ci + 3).min(xs.len());
            xs.get_mut(..n)
                .ok_or(INTERNAL)?
                .copy_from_slice(s.arena.0.get(p0..p0 + n).ok_or(INTERNAL)?);
            let o = s.arena.0.get_mut(t * co..(t + 2) * co).ok_or(INTERNAL)?;
            let (ya, yb) = o.split_at_mut_checked(co).ok_or(INTERNAL)?;
            if !l.two_rows(kp, &xs, 0, st * ci, ya, yb) {
                return Err(INTERNAL);
            }
        }
        from = nl & !1;
    }
    for t in from..nl {
        let p0 = base + t * st * ci;
        let patch = s.arena.0.get(p0..p0 + k * ci).ok_or(INTERNAL)?;
        l.load(patch, &mut s.patch, &mut s.tmp);
        let out = s.arena.0.get_mut(t * co..(t + 1) * co).ok_or(INTERNAL)?;
        l.compute(w16, &s.patch, &s.tmp, out);
    }
    Ok(nl)
}

/// Runs one signal's CNN on its preprocessed window; writes the int16 features
/// (`[time][channel]`) into `feats` and returns their count. Returns how many
/// window samples saturated the int16 input range in the second value. `w16` is the
/// DSP weight scratch.
pub fn run_cnn(
    cnn: &Cnn<'_>,
    inv_scale: f32,
    window: &[f32],
    path: Path,
    s: &mut CnnScratch,
    w16: &mut [i16],
    feats: &mut [i16],
) -> Result<(usize, u32), InferError> {
    let n0 = window.len();
    let back = ACT_ARENA.checked_sub(n0).ok_or(INTERNAL)?;
    let dst = s.arena.0.get_mut(back..).ok_or(INTERNAL)?;
    let saturated = quantize_input(window, inv_scale, dst);
    run_cnn_from_arena(cnn, n0, path, s, w16, feats).map(|n| (n, saturated))
}

/// The model's int16 input quantiser: `window` into `dst`; returns how many samples
/// saturated.
pub(crate) fn quantize_input(window: &[f32], inv_scale: f32, dst: &mut [i16]) -> u32 {
    let mut saturated = 0u32;
    for (q, &y) in dst.iter_mut().zip(window) {
        let r = libm::rintf(y * inv_scale);
        let c = r.clamp(-32767.0, 32767.0);
        saturated += u32::from(c != r);
        *q = c as i16;
    }
    saturated
}

/// [`run_cnn`] on an input of `n0` samples already quantised into the back of the
/// arena; returns the feature count.
pub(crate) fn run_cnn_from_arena(
    cnn: &Cnn<'_>,
    n0: usize,
    path: Path,
    s: &mut CnnScratch,
    w16: &mut [i16],
    feats: &mut [i16],
) -> Result<usize, InferError> {
    let (mut len, mut ch) = (n0, 1usize);
    let mut first = true;
    for st in cnn_plan(cnn) {
        if !first {
            // The previous output (at the front) becomes this stage's input (back).
            let n = len * ch;
            let to = ACT_ARENA.checked_sub(n).ok_or(INTERNAL)?;
            s.arena.0.copy_within(..n, to);
        }
        first = false;
        // One function per stage kind (not inlined), so their frames (a fused
        // stage holds two layers' coefficients) never add up on the stack.
        (len, ch) = match st {
            Stage::Pool => pool_stage(cnn, s, len, ch)?,
            Stage::Conv(i) => {
                let c = cnn.convs.get(i).ok_or(INTERNAL)?;
                conv_stage(c, path, s, w16, len, ch)?
            }
            Stage::Fused(i) => {
                let a = cnn.convs.get(i).ok_or(INTERNAL)?;
                let b = cnn.convs.get(i + 1).ok_or(INTERNAL)?;
                fused_stage(a, b, path, s, w16, len, ch)?
            }
        };
    }
    let n = len * ch;
    feats
        .get_mut(..n)
        .ok_or(INTERNAL)?
        .copy_from_slice(s.arena.0.get(..n).ok_or(INTERNAL)?);
    Ok(n)
}

/// Max-pool stage over the arena; returns the output length and channels.
#[inline(never)]
fn pool_stage(
    cnn: &Cnn<'_>,
    s: &mut CnnScratch,
    len: usize,
    ch: usize,
) -> Result<(usize, usize), InferError> {
    let k = usize::from(cnn.pool_kernel).max(1);
    let nl = len / k;
    let base = ACT_ARENA.checked_sub(len * ch).ok_or(INTERNAL)?;
    for t in 0..nl {
        let mut m = [i16::MIN; MAX_CHANNELS];
        for j in 0..k {
            let r0 = base + (t * k + j) * ch;
            let row = s.arena.0.get(r0..r0 + ch).ok_or(INTERNAL)?;
            for (a, &b) in m.iter_mut().zip(row) {
                *a = (*a).max(b);
            }
        }
        let out = s.arena.0.get_mut(t * ch..(t + 1) * ch).ok_or(INTERNAL)?;
        out.copy_from_slice(m.get(..ch).ok_or(INTERNAL)?);
    }
    Ok((nl, ch))
}

/// One convolution stage over the arena; returns the output length and channels.
#[inline(never)]
fn conv_stage(
    c: &Conv<'_>,
    path: Path,
    s: &mut CnnScratch,
    w16: &mut [i16],
    len: usize,
    ch: usize,
) -> Result<(usize, usize), InferError> {
    let l = layer(c, path, w16, &mut 0);
    Ok((conv_in_arena(&l, s, w16, len, ch)?, usize::from(c.c_out)))
}

/// Two fused convolutions over the arena, the first computed row by row into the
/// line buffer; returns the output length and channels.
#[inline(never)]
fn fused_stage(
    a: &Conv<'_>,
    b: &Conv<'_>,
    path: Path,
    s: &mut CnnScratch,
    w16: &mut [i16],
    len: usize,
    ch: usize,
) -> Result<(usize, usize), InferError> {
    let (k0, s0, c0) = (
        usize::from(a.kernel),
        usize::from(a.stride),
        usize::from(a.c_out),
    );
    let (k1, s1, c1) = (
        usize::from(b.kernel),
        usize::from(b.stride),
        usize::from(b.c_out),
    );
    let l0 = conv_out_len(len, k0, s0).ok_or(INTERNAL)?;
    let nl = conv_out_len(l0, k1, s1).ok_or(INTERNAL)?;
    let mut at = 0;
    let la = layer(a, path, w16, &mut at);
    let lb = layer(b, path, w16, &mut at);
    let base = ACT_ARENA.checked_sub(len * ch).ok_or(INTERNAL)?;
    let keep = k1.saturating_sub(s1);
    let rl = k1 * c0;
    if rl > MAX_PATCH {
        return Err(INTERNAL);
    }
    for t in 0..nl {
        // Rows t·s1 .. t·s1 + k1 of the first convolution; the ones the
        // previous position computed are shifted down, not recomputed.
        let fresh_from = if t == 0 || keep == 0 {
            0
        } else {
            s.rows.copy_within(s1 * c0..rl, 0);
            keep
        };
        let mut j = fresh_from;
        if let Some(kp) = la.pair() {
            while j + 1 < k1 {
                let p0 = base + (t * s1 + j) * s0 * ch;
                let o = s.rows.get_mut(j * c0..(j + 2) * c0).ok_or(INTERNAL)?;
                let (ya, yb) = o.split_at_mut_checked(c0).ok_or(INTERNAL)?;
                if !la.two_rows(kp, &s.arena.0, p0, s0 * ch, ya, yb) {
                    return Err(INTERNAL);
                }
                j += 2;
            }
        }
        for j in j..k1 {
            let r = t * s1 + j;
            let p0 = base + r * s0 * ch;
            let patch = s.arena.0.get(p0..p0 + k0 * ch).ok_or(INTERNAL)?;
            la.load(patch, &mut s.patch, &mut s.tmp);
            let dst = s.rows.get_mut(j * c0..(j + 1) * c0).ok_or(INTERNAL)?;
            la.compute(w16, &s.patch, &s.tmp, dst);
        }
        let rows = s.rows.get(..rl).ok_or(INTERNAL)?;
        lb.load(rows, &mut s.patch, &mut s.tmp);
        let out = s.arena.0.get_mut(t * c1..(t + 1) * c1).ok_or(INTERNAL)?;
        lb.compute(w16, &s.patch, &s.tmp, out);
    }
    Ok((nl, c1))
}

/// Feature offset of input `i` in the concatenated features.
pub fn feature_offset(model: &Model<'_>, i: usize) -> usize {
    model.feature_counts().iter().take(i).sum()
}

/// The int16 context projection of the concatenated features (if the model has one).
pub fn project(model: &Model<'_>, feats: &[i16], ctx16: &mut [i16]) -> Result<(), InferError> {
    if let Some(l) = &model.payload().projection {
        let (d_in, d_out) = (usize::from(l.d_in), usize::from(l.d_out));
        let f = feats.get(..d_in).ok_or(INTERNAL)?;
        let w = l.weight.as_i8();
        for (o, c) in ctx16.iter_mut().take(d_out).enumerate() {
            let row = w.get(o * d_in..(o + 1) * d_in).unwrap_or(&[]);
            let acc = l.bias.at(o, 0).wrapping_add(dot_i8_i16(row, f));
            *c = requant_i16(acc, l.requant.mult.at(o, 0), l.requant.shift.at(o, 0));
        }
    }
    Ok(())
}
