//! MAF sampling on the integer path (noise → data).
//!
//! Each MADE's hidden units are stored sorted by degree, so every masked row is a
//! prefix of its input layer. Inverting a transform needs output i (μ_i, a_i) only
//! after the variables `0..i` are known; [`invert_lanes`] computes each hidden
//! unit exactly once, as soon as the variables its degree covers are final, and output
//! i right after: one conditioner pass per transform, for [`LANES`] draws at once (each
//! weight row read once for all of them; [`sample_lanes`] takes all draws through one
//! transform before the next, so the transform's unit records and block schedule
//! are prepared once, [`prepare`]). [`invert_naive`] recomputes the
//! whole conditioner D times (as the float model's `inverse` does); both give the
//! same bits, because output i only ever reads final inputs in either order.
//!
//! The context term of the input layer (`W_c·c` plus both biases, in the input
//! layer's accumulator units) is computed once per observation ([`context_terms`]).
//! Variables enter the MADE as int16 (`x · x_inv_scale`), hidden units are int16
//! (ReLU), μ and the raw log-scale come out in f32; α = B·tanh(a/B),
//! x = z·exp(α) + μ, with `libm` only.

use crate::error::InferError;
use crate::format::{Made, MadeLayer};
use crate::kernels::dense::{dot_i8, dot_i8_i16};
use crate::kernels::fastmath;
use crate::kernels::made::{
    BlockRun, LANE_UNITS, LANES, LaneBuf, UnitRec, dot_made, dot4_lanes2, lane_index, lanes_run,
};
use crate::kernels::requant::{requant, requant_fast};
use crate::limits::*;
use crate::model::Model;

/// ½·ln(2π).
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Unit records of one transform ([`prepare`]): [`LANE_UNITS`] per layer, and
/// one more that the last unit's look-ahead reads.
pub const UNIT_RECS: usize = MAX_MADE_LAYERS * LANE_UNITS + 1;

/// Working memory of the flow.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct FlowScratch {
    work: Work,
    pub(crate) ctx_term: [i32; MAX_CTX_TERMS],
    /// The records of the transform being inverted (layer `l`, unit `u` at
    /// `l · LANE_UNITS + u`).
    units: [UnitRec; UNIT_RECS],
    /// Explicit tail padding: the struct has no padding bytes, so a union that
    /// starts it whole (`Scratch`) holds only initialised bytes.
    pad: [u8; FLOW_PAD],
}

const FLOW_BYTES: usize = core::mem::size_of::<Work>()
    + core::mem::size_of::<[i32; MAX_CTX_TERMS]>()
    + core::mem::size_of::<[UnitRec; UNIT_RECS]>();
const FLOW_PAD: usize = FLOW_BYTES.next_multiple_of(core::mem::align_of::<Work>()) - FLOW_BYTES;
const _: () = assert!(core::mem::size_of::<FlowScratch>() == FLOW_BYTES + FLOW_PAD);

const _: () = assert!(LANE_UNITS * LANES >= MAX_HIDDEN && LANE_UNITS >= MAX_DIM);

/// Hidden units and quantised variables of the transform being inverted.
///
/// Each is a [`LaneBuf`]: [`LANES`] draws in the lane layout for [`invert_lanes`]
/// (models whose layers fit [`LANE_UNITS`]), or one draw's values in order for the
/// single-draw samplers.
#[derive(Debug, Clone, Copy)]
pub struct Work {
    h: [LaneBuf; MAX_MADE_LAYERS],
    xq: LaneBuf,
}

impl Work {
    /// Zeroed.
    pub const fn new() -> Self {
        Self {
            h: [LaneBuf([0; LANE_UNITS * LANES]); MAX_MADE_LAYERS],
            xq: LaneBuf([0; LANE_UNITS * LANES]),
        }
    }
}

impl Default for Work {
    fn default() -> Self {
        Self::new()
    }
}

impl FlowScratch {
    /// Zeroed.
    pub const fn new() -> Self {
        Self {
            work: Work::new(),
            ctx_term: [0; MAX_CTX_TERMS],
            units: [UnitRec::ZERO; UNIT_RECS],
            pad: [0; FLOW_PAD],
        }
    }
}

impl Default for FlowScratch {
    fn default() -> Self {
        Self::new()
    }
}

/// How a transform is inverted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampler {
    /// Each hidden unit once, in degree order, [`LANES`] draws at a time (the
    /// default). A model with a layer wider than [`LANE_UNITS`] falls back to
    /// [`Sampler::Naive`] (same bits, slower).
    OnePass,
    /// The whole conditioner D times (reference, for tests and cost comparison).
    Naive,
}

const INTERNAL: InferError = InferError::Internal {
    what: "a flow buffer the loader sized was too small",
};

/// The context enters as int16: the projection, or the CNN features themselves (format
/// v3; `I8` stays for int8 contexts).
#[derive(Clone, Copy)]
pub enum Context<'c> {
    /// Projection output.
    I16(&'c [i16]),
    /// CNN features (no projection).
    I8(&'c [i8]),
}

/// Fills `fs.ctx_term` for every transform from the context: one pass per
/// observation.
pub fn context_terms(
    model: &Model<'_>,
    ctx: Context<'_>,
    fs: &mut FlowScratch,
) -> Result<(), InferError> {
    let f = &model.payload().flow;
    let c = usize::from(f.context);
    let mut at = 0usize;
    for m in &f.transforms {
        let l0 = m.layers.first().ok_or(INTERNAL)?;
        let w = m.context_weight.as_i8();
        for o in 0..l0.degrees.len() {
            let row = w.get(o * c..(o + 1) * c).unwrap_or(&[]);
            let acc = match ctx {
                Context::I16(x) => dot_i8_i16(row, x),
                Context::I8(x) => dot_i8(row, x),
            };
            let r = requant(
                acc,
                m.context_requant.mult.at(o, 0),
                m.context_requant.shift.at(o, 0),
            );
            *fs.ctx_term.get_mut(at).ok_or(INTERNAL)? = r.saturating_add(l0.bias.at(o, 0));
            at += 1;
        }
    }
    Ok(())
}

/// Where each transform's context terms start in [`FlowScratch`].
pub fn ctx_offset(model: &Model<'_>, t: usize) -> usize {
    model
        .payload()
        .flow
        .transforms
        .iter()
        .take(t)
        .map(|m| m.layers.first().map(|l| l.degrees.len()).unwrap_or(0))
        .sum()
}

/// `clamp(rint(y · inv), ±32767)` (NaN → 0). Below 2^22 in magnitude,
/// `(v + 1.5·2^23) − 1.5·2^23` is exactly `rintf(v)` (round half to even: the sum
/// lies in [2^23, 2^24], where the spacing is 1, and the constant is even), without
/// `libm`'s call and branches.
#[inline]
fn quant_x(y: f32, inv: f32) -> i16 {
    const ROUNDER: f32 = 12_582_912.0;
    let v = y * inv;
    // Inside ±32767 the rounded value needs no clamp. Outside, rint(v) is at least
    // 32767 in magnitude, so the clamped value is ±32767 by the sign alone (as the
    // saturation above 2^22 gives): one compare on the common path.
    if v.abs() <= 32_767.0 {
        let r = (v + ROUNDER) - ROUNDER;
        return r as i32 as i16;
    }
    if v.is_nan() {
        0
    } else if v > 0.0 {
        32767
    } else {
        -32767
    }
}

#[inline]
pub(crate) fn alpha(a: f32, bound: f32) -> f32 {
    bound * fastmath::tanh(a / bound)
}

/// One hidden unit `o` of `layer` over the first `n` values of `input`.
#[inline]
fn unit(layer: &MadeLayer<'_>, o: usize, off: usize, n: usize, acc0: i32, input: &[i16]) -> i16 {
    let w = layer.weight.as_i8().get(off..off + n).unwrap_or(&[]);
    let acc = acc0.wrapping_add(dot_made(w, input, n));
    requant_fast(
        acc,
        layer.requant.mult.at(o, 0),
        layer.requant.shift.at(o, 62),
    )
    .clamp(0, 32767) as i16
}

#[inline]
fn output(m: &Made<'_>, i: usize, off: usize, n: usize, h: &[i16]) -> f32 {
    let w = m.output_weight.as_i8().get(off..off + n).unwrap_or(&[]);
    let acc = m.output_bias.at(i, 0).wrapping_add(dot_made(w, h, n));
    acc as f32 * m.output_scale.at(i, 0.0)
}

/// The one-pass schedule of one transform, from its degrees (built and checked
/// against the weight, bias and requantisation lengths per [`sample_one`] call, so
/// the inner loops read without bounds checks).
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    nl: usize,
    /// `cnt[l][k]`: units of layer `l` with degree ≤ `k`.
    cnt: [[u16; MAX_DIM]; MAX_MADE_LAYERS],
    /// Start of the log-scale rows in the output weights.
    a_start: usize,
    /// Every layer fits the lane buffers ([`invert_lanes`] runs).
    lanes: bool,
}

/// The [`Plan`] of `m` for `dim` variables and `ctx` context terms, or `None` if any
/// length disagrees with the degrees (never for a model that loaded).
pub fn plan(m: &Made<'_>, dim: usize, ctx: usize) -> Option<Plan> {
    let nl = m.layers.len();
    if dim == 0 || dim > MAX_DIM || nl == 0 || nl > MAX_MADE_LAYERS {
        return None;
    }
    let mut p = Plan {
        nl,
        cnt: [[0; MAX_DIM]; MAX_MADE_LAYERS],
        a_start: 0,
        lanes: m.layers.iter().all(|l| l.degrees.len() <= LANE_UNITS),
    };
    for (l, layer) in m.layers.iter().enumerate() {
        let units = layer.degrees.len();
        let row = p.cnt.get_mut(l)?;
        let mut last = 0u8;
        for d in layer.degrees.iter() {
            if d < last || usize::from(d) >= dim {
                return None;
            }
            last = d;
            for c in row.iter_mut().skip(usize::from(d)) {
                *c += 1;
            }
        }
        if units > MAX_HIDDEN
            || layer.bias.len() < units
            || layer.requant.mult.len() < units
            || layer.requant.shift.len() < units
            || (l == 0 && ctx < units)
        {
            return None;
        }
        // Σ over degrees of (units of that degree) × (their prefix length).
        let mut need = 0usize;
        let mut prev = 0usize;
        for k in 0..dim {
            let c = usize::from(*p.cnt.get(l)?.get(k)?);
            let n = if l == 0 {
                k
            } else {
                usize::from(*p.cnt.get(l - 1)?.get(k)?)
            };
            need += (c - prev) * n;
            prev = c;
        }
        if need != layer.weight.len() {
            return None;
        }
    }
    let last = p.cnt.get(nl - 1)?;
    let half: usize = last.iter().take(dim).map(|&c| usize::from(c)).sum();
    if 2 * half != m.output_weight.len()
        || m.output_bias.len() < 2 * dim
        || m.output_scale.len() < 2 * dim
    {
        return None;
    }
    p.a_start = half;
    Some(p)
}

/// `p.cnt[l][k]` (0 out of range).
#[inline(always)]
fn cnt(p: &Plan, l: usize, k: usize) -> usize {
    usize::from(p.cnt.get(l).and_then(|r| r.get(k)).copied().unwrap_or(0))
}

/// Lanes of draws: `[lane][variable]`.
pub type LaneVars = [[f32; MAX_DIM]; LANES];

/// `(z·exp(α) + μ, α)` from the μ and log-scale accumulators (inlined into the
/// lane loop: its constants stay in registers across lanes).
#[inline(always)]
fn affine(am: i32, aa: i32, sm: f32, sa: f32, bound: f32, z: f32) -> (f32, f32) {
    let mu = am as f32 * sm;
    let al = alpha(aa as f32 * sa, bound);
    // Inside ±87 `exp_small` gives `exp`'s bits without its range checks (NaN and
    // larger |α| take `exp`).
    let e = if al.abs() < 87.0 {
        fastmath::exp_small(al)
    } else {
        fastmath::exp(al)
    };
    (z * e + mu, al)
}

/// The degree blocks of one transform: layer `l`'s block of degree `k` at
/// `k · MAX_MADE_LAYERS + l`.
pub type Runs<'a> = [BlockRun<'a>; MAX_DIM * MAX_MADE_LAYERS];

/// Prepares transform `m` for [`invert_lanes`], once for every batch of draws:
/// `units` gets each hidden unit's record ([`UnitRec`]: bias or context term, tail
/// word, requantisation, output slot; layer `l`'s unit `u` at `l · LANE_UNITS + u`)
/// and `runs` each degree block ([`Runs`]), in the schedule of [`invert_lanes`].
/// Returns `false` if `p` does not fit the lanes or a length disagrees (never for a
/// plan that built).
pub fn prepare<'m>(
    m: &Made<'m>,
    p: &Plan,
    ctx_term: &[i32],
    dim: usize,
    units: &mut [UnitRec],
    runs: &mut Runs<'m>,
) -> bool {
    let nl = p.nl.min(MAX_MADE_LAYERS).min(m.layers.len());
    let dim = dim.min(MAX_DIM);
    if !p.lanes || units.len() < nl * LANE_UNITS + 1 {
        return false;
    }
    for r in runs.iter_mut() {
        *r = BlockRun::EMPTY;
    }
    for (l, layer) in m.layers.iter().enumerate().take(nl) {
        let w = layer.weight.as_i8();
        let (mut u, mut off) = (0usize, 0usize);
        for k in 0..dim {
            let n = if l == 0 { k } else { cnt(p, l - 1, k) };
            let (u0, off0) = (u, off);
            while u < cnt(p, l, k) {
                let bias = if l == 0 {
                    ctx_term.get(u).copied().unwrap_or(0)
                } else {
                    layer.bias.at(u, 0)
                };
                let row = w.get(off..off + n).unwrap_or(&[]);
                let r = UnitRec::new(
                    u,
                    bias,
                    row,
                    n,
                    layer.requant.mult.at(u, 0),
                    layer.requant.shift.at(u, 62),
                );
                let Some(slot) = units.get_mut(l * LANE_UNITS + u) else {
                    return false;
                };
                *slot = r;
                u += 1;
                off += n;
            }
            if u > u0 {
                let rows = w.get(off0..).unwrap_or(&[]);
                let b = BlockRun::new(rows, n, u - u0, l * LANE_UNITS + u0, units.len());
                let (Some(b), Some(slot)) = (b, runs.get_mut(k * MAX_MADE_LAYERS + l)) else {
                    return false;
                };
                *slot = b;
            }
        }
    }
    true
}

/// Inverts transform `m` (noise side `z` → data side `y`) for [`LANES`] draws at
/// once (`z`: up to [`LANES`] draws of `dim` variables one after the other, lanes
/// past them see zeros; `y[lane]`: the first `dim` variables), computing each hidden
/// unit once, in degree order: the units of one degree as one block ([`lanes_run`],
/// from the transform's `units` and `runs`, [`prepare`]), each weight row read once
/// for all lanes, then output `k` ([`dot4_lanes2`]). Returns Σ α per lane (zeros if
/// `p` does not fit the lanes).
#[allow(clippy::too_many_arguments)]
pub fn invert_lanes(
    m: &Made<'_>,
    p: &Plan,
    units: &[UnitRec],
    runs: &Runs<'_>,
    bound: f32,
    dim: usize,
    z: &[f32],
    y: &mut LaneVars,
    fs: &mut Work,
) -> [f32; LANES] {
    let mut sum = [0.0f32; LANES];
    let dim = dim.min(MAX_DIM);
    let nl = p.nl.min(MAX_MADE_LAYERS).min(m.layers.len());
    if nl == 0 || !p.lanes {
        return sum;
    }
    let (mut off_mu, mut off_a) = (0usize, p.a_start);
    let Work { h, xq } = fs;
    let inv = m.x_inv_scale;
    let ow = m.output_weight.as_i8();
    for k in 0..dim {
        for l in 0..nl {
            let Some(run) = runs.get(k * MAX_MADE_LAYERS + l) else {
                break;
            };
            let (lo, hi) = h.split_at_mut(l);
            let Some(out) = hi.first_mut() else { break };
            let input = lo.last().unwrap_or(xq);
            lanes_run(run, units, input, out);
        }
        let n = cnt(p, nl - 1, k);
        let Some(hl) = h.get(nl - 1) else { break };
        // SAFETY: k < dim and the output bias/scale hold 2·dim values (`plan`).
        let (bm, ba, sm, sa) = unsafe {
            (
                m.output_bias.get_unchecked(k),
                m.output_bias.get_unchecked(dim + k),
                m.output_scale.get_unchecked(k),
                m.output_scale.get_unchecked(dim + k),
            )
        };
        let mut am = [bm; LANES];
        let mut aa = [ba; LANES];
        dot4_lanes2(
            ow.get(off_mu..).unwrap_or(&[]),
            ow.get(off_a..).unwrap_or(&[]),
            n,
            hl,
            &mut am,
            &mut aa,
        );
        off_mu += n;
        off_a += n;
        let at = lane_index(LANE_UNITS, k, 0);
        for lane in 0..LANES {
            let zk = z.get(lane * dim + k).copied().unwrap_or(0.0);
            let (v, al) = affine(am[lane], aa[lane], sm, sa, bound, zk);
            sum[lane] += al;
            if let Some(yk) = y.get_mut(lane).and_then(|r| r.get_mut(k)) {
                *yk = v;
            }
            if let Some(q) = xq.0.get_mut(at + 4 * lane) {
                *q = quant_x(v, inv);
            }
        }
    }
    sum
}

/// Inverts transform `m` by running the whole conditioner D times (each pass makes
/// one more variable exact). Returns Σ α of the last pass.
pub fn invert_naive(
    m: &Made<'_>,
    ctx_term: &[i32],
    bound: f32,
    z: &[f32],
    y: &mut [f32],
    fs: &mut Work,
) -> f32 {
    let dim = z.len().min(y.len()).min(MAX_DIM);
    let nl = m.layers.len().min(MAX_MADE_LAYERS);
    let Some(last) = m.layers.get(nl.wrapping_sub(1)) else {
        return 0.0;
    };
    let h = &mut fs.h;
    let xq = &mut fs.xq.0;
    for v in y.iter_mut() {
        *v = 0.0;
    }
    let mut sum = 0.0f32;
    let mut next_y = [0.0f32; MAX_DIM];
    for _ in 0..dim {
        for (q, &v) in xq.iter_mut().zip(y.iter()) {
            *q = quant_x(v, m.x_inv_scale);
        }
        for l in 0..nl {
            let Some(layer) = m.layers.get(l) else { break };
            let prev = if l == 0 {
                m.input_degrees
            } else {
                m.layers
                    .get(l - 1)
                    .map(|p| p.degrees)
                    .unwrap_or(m.input_degrees)
            };
            let (lo, hi) = h.split_at_mut(l);
            let Some(dst) = hi.first_mut() else { break };
            let dst = &mut dst.0;
            let input: &[i16] = if l == 0 {
                &xq[..]
            } else {
                lo.get(l - 1).map(|r| &r.0[..]).unwrap_or(&[])
            };
            let (mut off, mut p) = (0usize, 0usize);
            for (o, d) in layer.degrees.iter().enumerate().take(MAX_HIDDEN) {
                // Prefix length: inputs (or previous units) of degree ≤ d.
                while p < prev.len() && prev.at(p, u8::MAX) <= d {
                    p += 1;
                }
                let acc0 = if l == 0 {
                    ctx_term.get(o).copied().unwrap_or(0)
                } else {
                    layer.bias.at(o, 0)
                };
                if let Some(slot) = dst.get_mut(o) {
                    *slot = unit(layer, o, off, p, acc0, input);
                }
                off += p;
            }
        }
        let hl = h.get(nl - 1).map(|r| &r.0[..]).unwrap_or(&[]);
        let (mut off, mut p) = (0usize, 0usize);
        let mut raw = [0.0f32; 2 * MAX_DIM];
        for (i, r) in raw.iter_mut().enumerate().take(2 * dim) {
            if i == dim {
                p = 0;
            }
            let d = (i % dim.max(1)) + 1;
            while p < last.degrees.len() && usize::from(last.degrees.at(p, u8::MAX)) < d {
                p += 1;
            }
            *r = output(m, i, off, p, hl);
            off += p;
        }
        sum = 0.0;
        for k in 0..dim {
            let mu = raw.get(k).copied().unwrap_or(0.0);
            let al = alpha(raw.get(dim + k).copied().unwrap_or(0.0), bound);
            sum += al;
            if let Some(s) = next_y.get_mut(k) {
                *s = z.get(k).copied().unwrap_or(0.0) * fastmath::exp(al) + mu;
            }
        }
        for (a, &b) in y.iter_mut().zip(next_y.iter()) {
            *a = b;
        }
    }
    sum
}

/// The [`Plan`] of every transform (`None` where a length disagrees).
pub type Plans = [Option<Plan>; MAX_TRANSFORMS];

/// Plans of all of `model`'s transforms.
pub fn plans(model: &Model<'_>) -> Plans {
    let f = &model.payload().flow;
    let dim = usize::from(f.dim);
    let mut out = [None; MAX_TRANSFORMS];
    for (t, (m, slot)) in f.transforms.iter().zip(out.iter_mut()).enumerate() {
        let h1 = m.layers.first().map(|l| l.degrees.len()).unwrap_or(0);
        let room = MAX_CTX_TERMS.saturating_sub(ctx_offset(model, t));
        *slot = plan(m, dim, room.min(h1));
    }
    out
}

/// Draws one sample with [`invert_naive`]: base noise from `rng`, through every
/// transform (noise → data). Writes the standardised sample into `theta_z` and
/// returns `log q(θ_z | c)`.
pub fn sample_one(
    model: &Model<'_>,
    rng: &mut crate::rng::Rng,
    fs: &mut FlowScratch,
    theta_z: &mut [f32],
) -> Result<f32, InferError> {
    let f = &model.payload().flow;
    let dim = usize::from(f.dim);
    let mut x = [0.0f32; MAX_DIM];
    let mut y = [0.0f32; MAX_DIM];
    let xs = x.get_mut(..dim).ok_or(INTERNAL)?;
    let mut sq = 0.0f32;
    for v in xs.iter_mut() {
        *v = rng.normal();
        sq += *v * *v;
    }
    let mut log_q = -0.5 * sq - dim as f32 * HALF_LN_2PI;
    let nt = f.transforms.len();
    let ctx_len = fs.ctx_term.len();
    let mut ct_end = ctx_offset(model, nt).min(ctx_len);
    for t in (0..nt).rev() {
        let m = f.transforms.get(t).ok_or(INTERNAL)?;
        let h1 = m.layers.first().map(|l| l.degrees.len()).unwrap_or(0);
        let ct_start = ct_end.checked_sub(h1).ok_or(INTERNAL)?;
        let ct = fs.ctx_term.get(ct_start..ct_end).ok_or(INTERNAL)?;
        ct_end = ct_start;
        let xs = x.get(..dim).ok_or(INTERNAL)?;
        let ys = y.get_mut(..dim).ok_or(INTERNAL)?;
        let sa = invert_naive(m, ct, f.log_scale_bound, xs, ys, &mut fs.work);
        log_q -= sa;
        if t > 0 {
            let perm = f.perms.get(t - 1).ok_or(INTERNAL)?;
            for (j, &v) in y.iter().enumerate().take(dim) {
                if let Some(s) = x.get_mut(usize::from(perm.at(j, 0))) {
                    *s = v;
                }
            }
        } else {
            x = y;
        }
    }
    theta_z
        .get_mut(..dim)
        .ok_or(INTERNAL)?
        .copy_from_slice(x.get(..dim).ok_or(INTERNAL)?);
    Ok(log_q)
}

/// The plans let [`invert_lanes`] run every transform.
fn lanes_fit(model: &Model<'_>, plans: &Plans) -> bool {
    let nt = model.payload().flow.transforms.len();
    nt <= plans.len() && plans.iter().take(nt).all(|p| p.is_some_and(|p| p.lanes))
}

/// Draws `log_q.len()` samples with [`invert_lanes`]: the base noise of draw 0, then
/// of draw 1, … (the order [`sample_one`] would draw them in), then each transform
/// for all draws, [`LANES`] at a time, its unit records and blocks prepared once
/// ([`prepare`]). Writes the standardised samples into `theta_z`
/// (`log_q.len() × dim`, the draws between transforms too) and `log q(θ_z | c)` into
/// `log_q`. The same operations per draw as draw-by-draw order, so the same bits.
fn sample_lanes(
    model: &Model<'_>,
    plans: &Plans,
    rng: &mut crate::rng::Rng,
    fs: &mut FlowScratch,
    theta_z: &mut [f32],
    log_q: &mut [f32],
) -> Result<(), InferError> {
    let f = &model.payload().flow;
    let dim = usize::from(f.dim);
    if dim == 0 || dim > MAX_DIM {
        return Err(INTERNAL);
    }
    let theta_z = theta_z.get_mut(..log_q.len() * dim).ok_or(INTERNAL)?;
    for (row, l) in theta_z.chunks_exact_mut(dim).zip(log_q.iter_mut()) {
        let mut sq = 0.0f32;
        for v in row.iter_mut() {
            *v = rng.normal();
            sq += *v * *v;
        }
        *l = -0.5 * sq - dim as f32 * HALF_LN_2PI;
    }
    let nt = f.transforms.len();
    let FlowScratch {
        ctx_term,
        work,
        units,
        ..
    } = fs;
    let mut ct_end = ctx_offset(model, nt).min(ctx_term.len());
    let mut y: LaneVars = [[0.0; MAX_DIM]; LANES];
    let mut runs: Runs<'_> = [BlockRun::EMPTY; MAX_DIM * MAX_MADE_LAYERS];
    for t in (0..nt).rev() {
        let m = f.transforms.get(t).ok_or(INTERNAL)?;
        let h1 = m.layers.first().map(|l| l.degrees.len()).unwrap_or(0);
        let ct_start = ct_end.checked_sub(h1).ok_or(INTERNAL)?;
        let ct = ctx_term.get(ct_start..ct_end).ok_or(INTERNAL)?;
        ct_end = ct_start;
        let p = plans.get(t).copied().flatten().ok_or(INTERNAL)?;
        if !prepare(m, &p, ct, dim, units, &mut runs) {
            return Err(INTERNAL);
        }
        let perm = match t {
            0 => None,
            _ => Some(f.perms.get(t - 1).ok_or(INTERNAL)?),
        };
        for (rows, lq) in theta_z.chunks_mut(LANES * dim).zip(log_q.chunks_mut(LANES)) {
            let sa = invert_lanes(
                m,
                &p,
                units,
                &runs,
                f.log_scale_bound,
                dim,
                rows,
                &mut y,
                work,
            );
            for (l, s) in lq.iter_mut().zip(sa) {
                *l -= s;
            }
            for (row, ys) in rows.chunks_exact_mut(dim).zip(y.iter()) {
                match perm {
                    Some(perm) => {
                        for (j, &v) in ys.iter().enumerate().take(dim) {
                            if let Some(s) = row.get_mut(usize::from(perm.at(j, 0))) {
                                *s = v;
                            }
                        }
                    }
                    None => row.copy_from_slice(ys.get(..dim).ok_or(INTERNAL)?),
                }
            }
        }
    }
    Ok(())
}

/// Draws `log_q.len()` samples into `theta_z` (`log_q.len() × dim`, standardised)
/// and `log_q`: with [`sample_lanes`] ([`LANES`] at a time) for
/// [`Sampler::OnePass`] on a model whose layers fit; one [`sample_one`] per draw
/// otherwise. Either way the same bits for the same generator state.
pub fn sample_batch(
    model: &Model<'_>,
    plans: &Plans,
    sampler: Sampler,
    rng: &mut crate::rng::Rng,
    fs: &mut FlowScratch,
    theta_z: &mut [f32],
    log_q: &mut [f32],
) -> Result<(), InferError> {
    let dim = usize::from(model.payload().flow.dim);
    if dim == 0 || theta_z.len() < log_q.len() * dim {
        return Err(INTERNAL);
    }
    if sampler == Sampler::OnePass && lanes_fit(model, plans) {
        sample_lanes(model, plans, rng, fs, theta_z, log_q)?;
    } else {
        for (row, lq) in theta_z.chunks_exact_mut(dim).zip(log_q.iter_mut()) {
            *lq = sample_one(model, rng, fs, row)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rounding trick of [`quant_x`] equals `rintf` + clamp everywhere.
    #[test]
    fn quant_x_equals_rintf() {
        let old = |y: f32, inv: f32| -> i16 {
            let r = libm::rintf(y * inv);
            if r.is_nan() {
                0
            } else {
                r.clamp(-32767.0, 32767.0) as i16
            }
        };
        let mut bits = 0x1234_5678u32;
        for i in 0..400_000u32 {
            bits ^= bits << 13;
            bits ^= bits >> 17;
            bits ^= bits << 5;
            let y = if i % 2 == 0 {
                f32::from_bits(bits)
            } else {
                (bits as i32 as f32) * 1e-9
            };
            for inv in [1.0f32, 4091.93, 2566.2] {
                assert_eq!(quant_x(y, inv), old(y, inv), "{y} · {inv}");
            }
        }
        for y in [
            0.5f32,
            1.5,
            2.5,
            -0.5,
            -1.5,
            -32767.5,
            32767.5,
            32767.0,
            -32767.0,
            32766.5,
            -32766.5,
            f32::from_bits(32767.0f32.to_bits() + 1),
            f32::from_bits(32767.0f32.to_bits() - 1),
            -f32::from_bits(32767.0f32.to_bits() + 1),
            32768.0,
            4_194_303.5,
            4_194_304.0,
            -4_194_304.5,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -0.0,
        ] {
            assert_eq!(quant_x(y, 1.0), old(y, 1.0), "{y}");
        }
    }
}
