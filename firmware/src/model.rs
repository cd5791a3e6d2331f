//! Loading and validating a `.ctm` model: [`load`] checks the container (magic,
//! version, length, CRC32), decodes the postcard payload in place and validates every
//! shape, index, degree and accumulator bound against [`crate::limits`], so the
//! inference code can never index out of bounds or overflow on a model that loaded.

use crate::format::{
    self, Bound, Cnn, Conv, Guard, InputConditioning, Linear, MadeLayer, Payload, Requant,
};
use crate::kernels::requant::FAST_MIN_SHIFT;
use crate::le::Le;
use crate::limits::*;
use cardiotwin_shared::{Conditioning, SignalConfig, SignalKind};
use core::fmt;
use core::mem::MaybeUninit;
use serde::Deserialize;

/// Why a byte string is not a usable model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadError {
    /// Shorter than the 14-byte header.
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The first 4 bytes are not `CTM1`.
    BadMagic,
    /// A format version this firmware does not read.
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
        /// Version this firmware reads.
        supported: u16,
    },
    /// The header's payload length disagrees with the bytes given.
    LengthMismatch {
        /// Length in the header.
        header: u32,
        /// Payload bytes present.
        actual: usize,
    },
    /// The payload's CRC32 disagrees with the header.
    CrcMismatch {
        /// CRC in the header.
        header: u32,
        /// CRC of the payload.
        actual: u32,
    },
    /// The payload does not decode (postcard), or has bytes after its end.
    Malformed {
        /// What went wrong.
        what: &'static str,
    },
    /// A decoded field breaks a limit or a shape rule.
    Invalid {
        /// The field.
        field: &'static str,
        /// What it must be.
        limit: &'static str,
    },
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooShort { len } => {
                write!(f, "{len} bytes: shorter than the 14-byte .ctm header")
            }
            Self::BadMagic => write!(f, "not a .ctm model (magic is not CTM1)"),
            Self::UnsupportedVersion { found, supported } => {
                write!(
                    f,
                    "format version {found}; this firmware reads version {supported}"
                )
            }
            Self::LengthMismatch { header, actual } => {
                write!(f, "header says {header} payload bytes, {actual} present")
            }
            Self::CrcMismatch { header, actual } => write!(
                f,
                "payload CRC32 {actual:08x} differs from the header's {header:08x} (corrupt file)"
            ),
            Self::Malformed { what } => write!(f, "malformed payload: {what}"),
            Self::Invalid { field, limit } => write!(f, "{field} must be {limit}"),
        }
    }
}

#[cfg(feature = "export")]
impl std::error::Error for LoadError {}

fn invalid(field: &'static str, limit: &'static str) -> LoadError {
    LoadError::Invalid { field, limit }
}

fn check(ok: bool, field: &'static str, limit: &'static str) -> Result<(), LoadError> {
    if ok {
        Ok(())
    } else {
        Err(invalid(field, limit))
    }
}

/// A validated model borrowing its bytes (zero-copy: weights are read in place).
#[derive(Debug, Clone)]
pub struct Model<'a> {
    pub(crate) p: Payload<'a>,
    version: u16,
    cond: heapless::Vec<InputConditioning, MAX_SIGNALS>,
    bounds: heapless::Vec<Bound, MAX_DIM>,
    guard: Option<Guard<'a>>,
    kinds: heapless::Vec<SignalKind, MAX_SIGNALS>,
    per_signal: heapless::Vec<usize, MAX_SIGNALS>,
    scalars: usize,
    features: usize,
    context: usize,
}

/// Shape of one CNN stage, as the runtime executes it ([`cnn_plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Max-pool.
    Pool,
    /// Convolution `i` alone.
    Conv(usize),
    /// Convolutions `i` and `i + 1`, the first computed row by row into a line
    /// buffer (its output is never stored whole).
    Fused(usize),
}

/// The stages of `cnn` in order: the first two convolutions are fused unless a pool
/// sits between them.
pub fn cnn_plan(cnn: &Cnn<'_>) -> impl Iterator<Item = Stage> {
    let n = cnn.convs.len();
    let pa = usize::from(cnn.pool_after);
    let mut v: heapless::Vec<Stage, { 2 * MAX_CONVS + 2 }> = heapless::Vec::new();
    let mut i = 0;
    while i < n {
        if i == pa {
            let _ = v.push(Stage::Pool);
        }
        if i == 0 && n >= 2 && pa != 1 {
            let _ = v.push(Stage::Fused(0));
            i = 2;
        } else {
            let _ = v.push(Stage::Conv(i));
            i += 1;
        }
    }
    if pa >= n {
        let _ = v.push(Stage::Pool);
    }
    v.into_iter()
}

/// Output length of an unpadded convolution, or `None` if the input is too short.
pub fn conv_out_len(len: usize, kernel: usize, stride: usize) -> Option<usize> {
    if kernel == 0 || stride == 0 || len < kernel {
        None
    } else {
        Some((len - kernel) / stride + 1)
    }
}

const ACC_LIMIT: u64 = i32::MAX as u64;

fn check_requant(r: &Requant<'_>, n: usize, field: &'static str) -> Result<(), LoadError> {
    check_requant_min(r, n, field, 0)
}

/// [`check_requant`] for the layers requantised with
/// [`crate::kernels::requant::requant_fast`]: shifts of at least `min`.
fn check_requant_min(
    r: &Requant<'_>,
    n: usize,
    field: &'static str,
    min: u8,
) -> Result<(), LoadError> {
    check(
        r.mult.is_whole() && r.mult.len() == n,
        field,
        "one i32 multiplier per output",
    )?;
    check(r.shift.len() == n, field, "one shift per output")?;
    check(
        r.mult.iter().all(|m| m >= 0),
        field,
        "non-negative multipliers",
    )?;
    check(
        r.shift.iter().all(|s| s <= 62),
        field,
        "shifts of at most 62",
    )?;
    check(
        r.shift.iter().all(|s| s >= min),
        field,
        "shifts of at least 33 (convolutions and MADE layers)",
    )?;
    Ok(())
}

/// Σ|w|·qmax + |b| over row `w`, saturating.
fn row_bound(w: &[i8], qmax: u64, bias: i32) -> u64 {
    let s: u64 = w.iter().map(|&x| u64::from(x.unsigned_abs())).sum();
    s.saturating_mul(qmax)
        .saturating_add(u64::from(bias.unsigned_abs()))
}

/// Validates one convolution (int16 inputs: at most 32768 in magnitude).
fn check_conv(c: &Conv<'_>, c_in: usize, len: usize) -> Result<usize, LoadError> {
    let qmax = 32768u64;
    let (ci, co, k, s) = (
        usize::from(c.c_in),
        usize::from(c.c_out),
        usize::from(c.kernel),
        usize::from(c.stride),
    );
    check(
        ci == c_in,
        "cnns[].convs[].c_in",
        "the previous layer's channels (1 for the first)",
    )?;
    check(
        (1..=MAX_CHANNELS).contains(&co),
        "cnns[].convs[].c_out",
        "1..=64",
    )?;
    check(
        (1..=MAX_KERNEL).contains(&k),
        "cnns[].convs[].kernel",
        "1..=5",
    )?;
    check(
        (1..=MAX_STRIDE).contains(&s),
        "cnns[].convs[].stride",
        "1..=4",
    )?;
    let out = conv_out_len(len, k, s).ok_or(invalid(
        "cnns[].convs[]",
        "given an input at least one kernel long",
    ))?;
    let patch = k * ci;
    check(
        c.weight.len() == co * patch,
        "cnns[].convs[].weight",
        "c_out × kernel × c_in int8 values",
    )?;
    check(
        c.bias.is_whole() && c.bias.len() == co,
        "cnns[].convs[].bias",
        "c_out int32 values",
    )?;
    check_requant_min(&c.requant, co, "cnns[].convs[].requant", FAST_MIN_SHIFT)?;
    let w = c.weight.as_i8();
    for o in 0..co {
        let row = w.get(o * patch..(o + 1) * patch).unwrap_or(&[]);
        check(
            row_bound(row, qmax, c.bias.at(o, 0)) <= ACC_LIMIT,
            "cnns[].convs[].weight",
            "small enough that Σ|w|·32768 + |bias| fits an int32 accumulator",
        )?;
    }
    Ok(out)
}

/// A stage reading `input` bytes from the back of the arena and writing `rows`
/// output rows of `row` bytes from the front fits if, for every output row `t`,
/// `(t + 1)·row ≤ (ACT_ARENA − input) + t·step`: the rows written never reach the
/// bytes later rows read (`step` bytes further per row). Linear in `t`, so the two
/// ends decide.
pub fn stage_fits(input: usize, rows: usize, row: usize, step: usize) -> bool {
    let Some(base) = ACT_ARENA.checked_sub(input) else {
        return false;
    };
    if rows == 0 || rows.saturating_mul(row) > ACT_ARENA {
        return false;
    }
    let ok = |t: usize| (t + 1) * row <= base + t * step;
    ok(0) && ok(rows - 1)
}

/// Validates one CNN for a window of `window` samples; returns its feature count.
fn check_cnn(cnn: &Cnn<'_>, window: usize) -> Result<usize, LoadError> {
    let n = cnn.convs.len();
    check(n >= 1, "cnns[].convs", "1..=6 convolutions")?;
    let pk = usize::from(cnn.pool_kernel);
    check((1..=MAX_POOL).contains(&pk), "cnns[].pool_kernel", "1..=8")?;
    check(
        usize::from(cnn.pool_after) <= n,
        "cnns[].pool_after",
        "at most the number of convolutions",
    )?;
    // Walk the plan exactly as the runtime does, checking the arena each stage.
    let (mut len, mut ch) = (window, 1usize);
    check(
        window <= ACT_ARENA,
        "window_len",
        "within the activation arena",
    )?;
    for st in cnn_plan(cnn) {
        // (output length, channels, bytes read ahead per output row)
        let (nl, nc, step) = match st {
            Stage::Pool => {
                let l = len / pk;
                check(l >= 1, "cnns[].pool_kernel", "no longer than its input")?;
                (l, ch, pk * ch)
            }
            Stage::Conv(i) => {
                let c = cnn.convs.get(i).ok_or(invalid("cnns[].convs", "present"))?;
                (
                    check_conv(c, ch, len)?,
                    usize::from(c.c_out),
                    usize::from(c.stride) * ch,
                )
            }
            Stage::Fused(i) => {
                let a = cnn.convs.get(i).ok_or(invalid("cnns[].convs", "present"))?;
                let b = cnn
                    .convs
                    .get(i + 1)
                    .ok_or(invalid("cnns[].convs", "present"))?;
                let l0 = check_conv(a, ch, len)?;
                let l1 = check_conv(b, usize::from(a.c_out), l0)?;
                check(
                    usize::from(b.kernel) * usize::from(a.c_out) <= MAX_PATCH,
                    "cnns[].convs[1]",
                    "a kernel × c_in patch of at most 320 values",
                )?;
                (
                    l1,
                    usize::from(b.c_out),
                    usize::from(a.stride) * usize::from(b.stride) * ch,
                )
            }
        };
        check(
            stage_fits(len * ch, nl, nc, step),
            "cnns[]",
            "stages that fit the 12 Ki-element int16 activation arena (input at the back, output \
             written from the front without overtaking the reads)",
        )?;
        len = nl;
        ch = nc;
    }
    Ok(len * ch)
}

/// Prefix length of a unit of degree `deg` over `prev` (sorted degrees): the units
/// with degree ≤ `deg` (or < `deg` if `strict`).
pub fn prefix_len(prev: Le<'_, u8>, deg: u8, strict: bool) -> usize {
    prev.iter()
        .take_while(|&d| if strict { d < deg } else { d <= deg })
        .count()
}

fn check_made_layer(
    l: &MadeLayer<'_>,
    prev: Le<'_, u8>,
    dim: usize,
    first: bool,
    extra: u64,
) -> Result<(), LoadError> {
    let h = l.degrees.len();
    check(
        (1..=MAX_HIDDEN).contains(&h),
        "flow.transforms[].layers[].degrees",
        "1..=256 units",
    )?;
    let mut last = 0u8;
    for d in l.degrees.iter() {
        check(
            d >= last,
            "flow.transforms[].layers[].degrees",
            "non-decreasing (units sorted by degree)",
        )?;
        check(
            usize::from(d) < dim.max(1),
            "flow.transforms[].layers[].degrees",
            "below D",
        )?;
        last = d;
    }
    check(
        l.bias.is_whole() && l.bias.len() == h,
        "flow.transforms[].layers[].bias",
        "one int32 per unit",
    )?;
    check_requant_min(
        &l.requant,
        h,
        "flow.transforms[].layers[].requant",
        FAST_MIN_SHIFT,
    )?;
    let w = l.weight.as_i8();
    let mut at = 0usize;
    for (o, d) in l.degrees.iter().enumerate() {
        // The input layer sees inputs of degree ≤ d: inputs 0..d (degrees 1..=D).
        let n = if first {
            usize::from(d)
        } else {
            prefix_len(prev, d, false)
        };
        let row = w.get(at..at + n).ok_or(invalid(
            "flow.transforms[].layers[].weight",
            "the prefix rows the degrees give",
        ))?;
        check(
            row_bound(row, 32767, l.bias.at(o, 0)).saturating_add(extra) <= ACC_LIMIT,
            "flow.transforms[].layers[].weight",
            "small enough that Σ|w|·32767 + |bias| (+ context) fits an int32 accumulator",
        )?;
        at += n;
    }
    check(
        at == w.len(),
        "flow.transforms[].layers[].weight",
        "exactly the prefix rows the degrees give",
    )?;
    Ok(())
}

/// Worst-case |context term| in input-layer accumulator units, for unit `o`.
fn context_bound(m: &format::Made<'_>, o: usize, context: usize, qmax: u64) -> u64 {
    let w = m.context_weight.as_i8();
    let row = w.get(o * context..(o + 1) * context).unwrap_or(&[]);
    let acc = row_bound(row, qmax, 0);
    let mult = u64::from(m.context_requant.mult.at(o, 0).unsigned_abs());
    let sh = u32::from(m.context_requant.shift.at(o, 0));
    (acc.saturating_mul(mult) >> sh).saturating_add(1)
}

fn check_made(
    m: &format::Made<'_>,
    dim: usize,
    context: usize,
    qmax: u64,
) -> Result<(), LoadError> {
    check(
        m.x_inv_scale.is_finite() && m.x_inv_scale > 0.0,
        "flow.transforms[].x_inv_scale",
        "finite and > 0",
    )?;
    check(
        m.input_degrees.len() == dim
            && m.input_degrees
                .iter()
                .enumerate()
                .all(|(i, d)| usize::from(d) == i + 1),
        "flow.transforms[].input_degrees",
        "exactly 1..=D",
    )?;
    let nl = m.layers.len();
    check(
        (1..=MAX_MADE_LAYERS).contains(&nl),
        "flow.transforms[].layers",
        "1..=4 masked layers",
    )?;
    let h1 = m.layers.first().map(|l| l.degrees.len()).unwrap_or(0);
    check(
        m.context_weight.len() == h1 * context,
        "flow.transforms[].context_weight",
        "H₁ × context int8 values",
    )?;
    check_requant(&m.context_requant, h1, "flow.transforms[].context_requant")?;
    let mut prev = m.input_degrees;
    for (li, l) in m.layers.iter().enumerate() {
        let extra = if li == 0 {
            (0..h1)
                .map(|o| context_bound(m, o, context, qmax))
                .max()
                .unwrap_or(0)
        } else {
            0
        };
        check_made_layer(l, prev, dim, li == 0, extra)?;
        prev = l.degrees;
    }
    check(
        m.output_degrees.len() == 2 * dim
            && m.output_degrees
                .iter()
                .enumerate()
                .all(|(i, d)| usize::from(d) == i % dim + 1),
        "flow.transforms[].output_degrees",
        "exactly (i mod D) + 1 for i < 2D",
    )?;
    check(
        m.output_bias.is_whole() && m.output_bias.len() == 2 * dim,
        "flow.transforms[].output_bias",
        "2D int32 values",
    )?;
    check(
        m.output_scale.is_whole()
            && m.output_scale.len() == 2 * dim
            && m.output_scale.iter().all(|s| s.is_finite()),
        "flow.transforms[].output_scale",
        "2D finite f32 values",
    )?;
    let w = m.output_weight.as_i8();
    let mut at = 0;
    for (i, d) in m.output_degrees.iter().enumerate() {
        let n = prefix_len(prev, d, true);
        let row = w.get(at..at + n).ok_or(invalid(
            "flow.transforms[].output_weight",
            "the prefix rows the degrees give",
        ))?;
        check(
            row_bound(row, 32767, m.output_bias.at(i, 0)) <= ACC_LIMIT,
            "flow.transforms[].output_weight",
            "small enough that Σ|w|·32767 + |bias| fits an int32 accumulator",
        )?;
        at += n;
    }
    check(
        at == w.len(),
        "flow.transforms[].output_weight",
        "exactly the prefix rows the degrees give",
    )?;
    Ok(())
}

fn check_linear(l: &Linear<'_>, d_in: usize) -> Result<usize, LoadError> {
    let (i, o) = (usize::from(l.d_in), usize::from(l.d_out));
    check(
        i == d_in,
        "projection.d_in",
        "the concatenated CNN feature count (context scalars included)",
    )?;
    check(
        (1..=MAX_CONTEXT).contains(&o),
        "projection.d_out",
        "1..=256",
    )?;
    check(
        l.weight.len() == i * o,
        "projection.weight",
        "d_out × d_in int8 values",
    )?;
    check(
        l.bias.is_whole() && l.bias.len() == o,
        "projection.bias",
        "d_out int32 values",
    )?;
    check_requant(&l.requant, o, "projection.requant")?;
    let w = l.weight.as_i8();
    for r in 0..o {
        let row = w.get(r * i..(r + 1) * i).unwrap_or(&[]);
        check(
            row_bound(row, 32768, l.bias.at(r, 0)) <= ACC_LIMIT,
            "projection.weight",
            "small enough that Σ|w|·32768 + |bias| fits an int32 accumulator",
        )?;
    }
    Ok(o)
}

/// Validates the inputs' conditioning (one per input); returns the context scalars.
fn check_conditioning(cond: &[InputConditioning], inputs: usize) -> Result<usize, LoadError> {
    check(
        cond.len() == inputs,
        "extension.inputs",
        "one conditioning per input",
    )?;
    let mut n = 0;
    for c in cond {
        if c.conditioning.condition.has_scalar() {
            let a = c.conditioning.scalar;
            check(
                a.shift.is_finite() && a.scale.is_finite() && a.scale != 0.0,
                "extension.inputs[].conditioning.scalar",
                "a finite shift and a finite, non-zero scale",
            )?;
            check(
                c.scalar_inv_scale.is_finite() && c.scalar_inv_scale > 0.0,
                "extension.inputs[].scalar_inv_scale",
                "finite and > 0",
            )?;
            n += 1;
        }
    }
    Ok(n)
}

fn validate(
    p: &Payload<'_>,
    scalars: usize,
    per_signal: &mut heapless::Vec<usize, MAX_SIGNALS>,
) -> Result<(usize, usize), LoadError> {
    check(
        usize::from(p.window_len) == WINDOW_LEN,
        "window_len",
        "1024",
    )?;
    let ns = p.inputs.len();
    check(ns >= 1, "inputs", "1..=3 signals")?;
    check(p.cnns.len() == ns, "cnns", "one CNN per input")?;
    for (i, a) in p.inputs.iter().enumerate() {
        check(
            a.config.validate().is_ok(),
            "inputs[].config",
            "a valid preprocessing configuration",
        )?;
        check(
            a.inv_scale.is_finite() && a.inv_scale > 0.0,
            "inputs[].inv_scale",
            "finite and > 0",
        )?;
        check(
            p.inputs.iter().take(i).all(|b| b.kind != a.kind),
            "inputs",
            "distinct signals",
        )?;
    }
    let mut features = 0usize;
    for c in &p.cnns {
        let n = check_cnn(c, WINDOW_LEN)?;
        per_signal
            .push(n)
            .map_err(|_| invalid("cnns", "at most 3 CNNs"))?;
        features += n;
    }
    // The context scalars follow the CNN features.
    features += scalars;
    check(
        features <= MAX_FEATURES,
        "cnns",
        "at most 2048 features (context scalars included) in all",
    )?;
    let (context, qmax) = match &p.projection {
        Some(l) => (check_linear(l, features)?, 32767u16),
        None => (features, 32767u16),
    };
    let f = &p.flow;
    let dim = usize::from(f.dim);
    check((1..=MAX_DIM).contains(&dim), "flow.dim", "1..=16")?;
    check(
        p.biomarkers.len() == dim,
        "biomarkers",
        "one per flow variable",
    )?;
    check(
        f.log_scale_bound.is_finite() && f.log_scale_bound > 0.0,
        "flow.log_scale_bound",
        "finite and > 0",
    )?;
    check(
        usize::from(f.context) == context,
        "flow.context",
        "the projection's (or features') size",
    )?;
    check(
        f.context_qmax == qmax,
        "flow.context_qmax",
        "32767 (int16 features or projection)",
    )?;
    let nt = f.transforms.len();
    check(nt >= 1, "flow.transforms", "1..=8 transforms")?;
    check(
        f.perms.len() + 1 == nt,
        "flow.perms",
        "one permutation between consecutive transforms",
    )?;
    for perm in &f.perms {
        let mut seen = 0u32;
        check(perm.len() == dim, "flow.perms[]", "D entries")?;
        for v in perm.iter() {
            check(usize::from(v) < dim, "flow.perms[]", "entries below D")?;
            seen |= 1 << v;
        }
        check(
            seen.count_ones() as usize == dim,
            "flow.perms[]",
            "a permutation of 0..D",
        )?;
    }
    for m in &f.transforms {
        check_made(m, dim, context, u64::from(qmax))?;
    }
    let terms: usize = f
        .transforms
        .iter()
        .map(|m| m.layers.first().map(|l| l.degrees.len()).unwrap_or(0))
        .sum();
    check(
        terms <= MAX_CTX_TERMS,
        "flow.transforms[].layers[0]",
        "at most 1024 input-layer units over all transforms",
    )?;
    for b in &p.biomarkers {
        check(
            b.name.0.len() <= MAX_NAME,
            "biomarkers[].name",
            "at most 32 bytes",
        )?;
        check(
            b.unit.0.len() <= MAX_NAME,
            "biomarkers[].unit",
            "at most 32 bytes",
        )?;
        check(
            b.mean.is_finite() && b.std.is_finite() && b.std > 0.0,
            "biomarkers[]",
            "a finite mean and a finite std > 0",
        )?;
    }
    Ok((features, context))
}

/// Parses and validates a `.ctm` model. Never panics, whatever the bytes.
///
/// Returns the [`Model`] by value (≈ 3.4 KB on the M4); a board with a small stack
/// loads into a slot of its own with [`load_into`] instead.
pub fn load(bytes: &[u8]) -> Result<Model<'_>, LoadError> {
    let mut slot = MaybeUninit::uninit();
    load_into(bytes, &mut slot).cloned()
}

/// [`load`] into `slot` (a `static` on a board): the model is decoded in place, so
/// neither it nor a `Result` holding it is ever on the stack. Returns the model in
/// the slot (on error the slot holds nothing usable; load again to reuse it).
pub fn load_into<'a, 's>(
    bytes: &'a [u8],
    slot: &'s mut MaybeUninit<Model<'a>>,
) -> Result<&'s Model<'a>, LoadError> {
    let (payload, version) = check_container(bytes)?;
    let m = empty_in(slot);
    decode_into(payload, version, m)?;
    Ok(m)
}

/// The payload of a `.ctm` file whose header (magic, version, length, CRC) checks.
fn check_container(bytes: &[u8]) -> Result<(&[u8], u16), LoadError> {
    let (head, payload) = bytes
        .split_at_checked(format::HEADER_LEN)
        .ok_or(LoadError::TooShort { len: bytes.len() })?;
    let u16_at = |i: usize| u16::from_le_bytes([head[i], head[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
    #[allow(clippy::indexing_slicing)] // head is exactly HEADER_LEN bytes
    {
        if head[0..4] != format::MAGIC {
            return Err(LoadError::BadMagic);
        }
    }
    let version = u16_at(4);
    if !(format::OLDEST_FORMAT_VERSION..=format::FORMAT_VERSION).contains(&version) {
        return Err(LoadError::UnsupportedVersion {
            found: version,
            supported: format::FORMAT_VERSION,
        });
    }
    let len = u32_at(6);
    if usize::try_from(len).ok() != Some(payload.len()) {
        return Err(LoadError::LengthMismatch {
            header: len,
            actual: payload.len(),
        });
    }
    let crc = u32_at(10);
    let actual = format::crc32(payload);
    if crc != actual {
        return Err(LoadError::CrcMismatch {
            header: crc,
            actual,
        });
    }
    Ok((payload, version))
}

type De<'a> = postcard::Deserializer<'a, postcard::de_flavors::Slice<'a>>;

fn malformed(e: postcard::Error) -> LoadError {
    LoadError::Malformed {
        what: match e {
            postcard::Error::DeserializeUnexpectedEnd => "truncated",
            postcard::Error::DeserializeBadVarint => "bad varint",
            postcard::Error::DeserializeBadBool => "bad bool",
            postcard::Error::DeserializeBadEnum => "bad enum tag",
            postcard::Error::DeserializeBadUtf8 => "bad UTF-8",
            postcard::Error::DeserializeBadOption => "bad option tag",
            _ => "postcard decoding failed",
        },
    }
}

/// One payload field from `de`, written into `dst`.
#[inline(never)]
fn field<'a, T: Deserialize<'a>>(de: &mut De<'a>, dst: &mut T) -> Result<(), LoadError> {
    *dst = T::deserialize(de).map_err(malformed)?;
    Ok(())
}

/// A postcard list decoded element by element into an existing `heapless::Vec`
/// (what `heapless`'s own `Deserialize` does, without building the whole list on
/// the stack and moving it): the same bytes accepted, the same errors.
struct ListInto<'v, T, const N: usize>(&'v mut heapless::Vec<T, N>);

impl<'de, T: Deserialize<'de>, const N: usize> serde::de::Visitor<'de> for ListInto<'_, T, N> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a sequence")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        self.0.clear();
        while let Some(v) = seq.next_element()? {
            if self.0.push(v).is_err() {
                return Err(serde::de::Error::invalid_length(N + 1, &self));
            }
        }
        Ok(())
    }
}

/// One list field from `de`, decoded in place into `dst`.
#[inline(never)]
fn list<'a, T: Deserialize<'a>, const N: usize>(
    de: &mut De<'a>,
    dst: &mut heapless::Vec<T, N>,
) -> Result<(), LoadError> {
    serde::Deserializer::deserialize_seq(de, ListInto(dst)).map_err(malformed)
}

/// Compile-time guard for [`empty_in`]: names every field of `Model`, `Payload` and
/// `Flow` without `..`, so adding a field stops the build here until `empty_in`
/// initialises it too.
#[allow(dead_code)]
fn empty_in_writes_every_field(m: Model<'_>) {
    let Model {
        p:
            crate::format::Payload {
                window_len: _,
                inputs: _,
                cnns: _,
                projection: _,
                flow:
                    crate::format::Flow {
                        dim: _,
                        log_scale_bound: _,
                        context: _,
                        context_qmax: _,
                        transforms: _,
                        perms: _,
                    },
                biomarkers: _,
            },
        version: _,
        cond: _,
        bounds: _,
        guard: _,
        kinds: _,
        per_signal: _,
        scalars: _,
        features: _,
        context: _,
    } = m;
}

/// An empty model in `slot`, the start of an in-place decode: field by field, so
/// only the lengths are written (no model-sized temporary on the stack).
fn empty_in<'s, 'a>(slot: &'s mut MaybeUninit<Model<'a>>) -> &'s mut Model<'a> {
    use core::ptr::addr_of_mut;
    let m = slot.as_mut_ptr();
    // SAFETY: every field of `Model` (and of its `Payload` and `Flow`) is written
    // below through raw pointers into the slot before the reference is made, so the
    // reference points to a fully initialised value.
    unsafe {
        addr_of_mut!((*m).p.window_len).write(0);
        addr_of_mut!((*m).p.inputs).write(heapless::Vec::new());
        addr_of_mut!((*m).p.cnns).write(heapless::Vec::new());
        addr_of_mut!((*m).p.projection).write(None);
        addr_of_mut!((*m).p.flow.dim).write(0);
        addr_of_mut!((*m).p.flow.log_scale_bound).write(0.0);
        addr_of_mut!((*m).p.flow.context).write(0);
        addr_of_mut!((*m).p.flow.context_qmax).write(0);
        addr_of_mut!((*m).p.flow.transforms).write(heapless::Vec::new());
        addr_of_mut!((*m).p.flow.perms).write(heapless::Vec::new());
        addr_of_mut!((*m).p.biomarkers).write(heapless::Vec::new());
        addr_of_mut!((*m).version).write(0);
        addr_of_mut!((*m).cond).write(heapless::Vec::new());
        addr_of_mut!((*m).bounds).write(heapless::Vec::new());
        addr_of_mut!((*m).guard).write(None);
        addr_of_mut!((*m).kinds).write(heapless::Vec::new());
        addr_of_mut!((*m).per_signal).write(heapless::Vec::new());
        addr_of_mut!((*m).scalars).write(0);
        addr_of_mut!((*m).features).write(0);
        addr_of_mut!((*m).context).write(0);
        &mut *m
    }
}

/// Decodes and validates a version-3 payload without the container (the fuzz and
/// property tests use it to reach the parser past the CRC).
pub fn parse_payload(payload: &[u8]) -> Result<Model<'_>, LoadError> {
    parse_payload_v(payload, format::OLDEST_FORMAT_VERSION)
}

/// [`parse_payload`] of a payload of format `version` (3: no extension; 4: the
/// extension follows the version-3 fields).
pub fn parse_payload_v(payload: &[u8], version: u16) -> Result<Model<'_>, LoadError> {
    let mut slot = MaybeUninit::uninit();
    parse_payload_into(payload, version, &mut slot).cloned()
}

/// [`parse_payload_v`] into `slot` (see [`load_into`]).
pub fn parse_payload_into<'a, 's>(
    payload: &'a [u8],
    version: u16,
    slot: &'s mut MaybeUninit<Model<'a>>,
) -> Result<&'s Model<'a>, LoadError> {
    if !(format::OLDEST_FORMAT_VERSION..=format::FORMAT_VERSION).contains(&version) {
        return Err(LoadError::UnsupportedVersion {
            found: version,
            supported: format::FORMAT_VERSION,
        });
    }
    let m = empty_in(slot);
    decode_into(payload, version, m)?;
    Ok(m)
}

/// Validates the guard against a context of `c` values.
fn check_guard(g: &Guard<'_>, c: usize) -> Result<(), LoadError> {
    check(
        g.mean.is_whole() && g.mean.len() == c && g.mean.iter().all(|v| v.is_finite()),
        "extension.guard.mean",
        "one finite f32 per context value",
    )?;
    check(
        g.whiten.len() == c * (c + 1) / 2,
        "extension.guard.whiten",
        "C(C+1)/2 int8 values (the lower triangle)",
    )?;
    check(
        g.row_scale.is_whole()
            && g.row_scale.len() == c
            && g.row_scale.iter().all(|v| v.is_finite() && v >= 0.0),
        "extension.guard.row_scale",
        "one finite, non-negative f32 per context value",
    )?;
    check(
        g.threshold.is_finite() && g.threshold > 0.0,
        "extension.guard.threshold",
        "finite and > 0",
    )?;
    check(
        g.false_alarm > 0.0 && g.false_alarm < 1.0,
        "extension.guard.false_alarm",
        "a rate in (0, 1)",
    )
}

/// Record tags of the format-4 extension (postcard's variant indices of
/// [`crate::format::Record`], in declaration order).
const TAG_INPUTS: u32 = 0;
const TAG_BOUNDS: u32 = 1;
const TAG_GUARD: u32 = 2;

/// The format-4 extension ([`crate::format::Extension`]) decoded from `de` straight into `m`, record
/// by record (postcard writes the list length, then per record its variant index and
/// its list, length first), element by element: the derived visitor of the whole
/// extension would cost ~4 KB of flash, a generic list decoder ~1 KB per type.
/// Each record kind at most once; an unknown kind is refused.
fn decode_extension<'a>(de: &mut De<'a>, m: &mut Model<'a>) -> Result<(), LoadError> {
    let mut records = 0u32;
    field(de, &mut records)?;
    check(
        (1..=MAX_RECORDS as u32).contains(&records),
        "extension.records",
        "1..=4 records (a model without one is version 3)",
    )?;
    let (mut inputs, mut bounds, mut guard) = (false, false, false);
    for _ in 0..records {
        let mut tag = 0u32;
        field(de, &mut tag)?;
        match tag {
            TAG_INPUTS => {
                check(
                    !inputs,
                    "extension.records",
                    "each record kind at most once",
                )?;
                inputs = true;
                let mut n = 0u32;
                field(de, &mut n)?;
                check(
                    n as usize <= MAX_SIGNALS,
                    "extension.inputs",
                    "at most 3 inputs",
                )?;
                m.cond.clear();
                for _ in 0..n {
                    let mut c = InputConditioning::KEEP;
                    field(de, &mut c)?;
                    // Cannot fail: n ≤ the capacity, checked above.
                    let _ = m.cond.push(c);
                }
            }
            TAG_BOUNDS => {
                check(
                    !bounds,
                    "extension.records",
                    "each record kind at most once",
                )?;
                bounds = true;
                let mut n = 0u32;
                field(de, &mut n)?;
                check(
                    n as usize <= MAX_DIM,
                    "extension.bounds",
                    "one bound per biomarker",
                )?;
                m.bounds.clear();
                for _ in 0..n {
                    let mut b = Bound { lo: 0.0, hi: 0.0 };
                    field(de, &mut b)?;
                    let _ = m.bounds.push(b);
                }
                check(
                    m.bounds.len() == usize::from(m.p.flow.dim),
                    "extension.bounds",
                    "one bound per biomarker",
                )?;
                check(
                    m.bounds
                        .iter()
                        .all(|b| b.lo.is_finite() && b.hi.is_finite() && b.lo < b.hi),
                    "extension.bounds[]",
                    "finite with lo < hi",
                )?;
            }
            TAG_GUARD => {
                check(!guard, "extension.records", "each record kind at most once")?;
                guard = true;
                // Its shapes depend on the context size: checked after `validate`.
                m.guard = Some(Guard::deserialize(&mut *de).map_err(malformed)?);
            }
            _ => {
                return Err(LoadError::Malformed {
                    what: "unknown extension record (written by a newer exporter)",
                });
            }
        }
    }
    Ok(())
}

#[inline(never)]
fn decode_into<'a>(payload: &'a [u8], version: u16, m: &mut Model<'a>) -> Result<(), LoadError> {
    // Field by field, each list element by element, straight into the model
    // (postcard writes a struct as its fields in order, nothing else): the derived
    // visitors would hold every field, the finished lists and structs on the stack
    // at once and move them (~16 KB on the M4).
    let mut de = postcard::Deserializer::from_bytes(payload);
    let p = &mut m.p;
    field(&mut de, &mut p.window_len)?;
    list(&mut de, &mut p.inputs)?;
    list(&mut de, &mut p.cnns)?;
    field(&mut de, &mut p.projection)?;
    let f = &mut p.flow;
    field(&mut de, &mut f.dim)?;
    field(&mut de, &mut f.log_scale_bound)?;
    field(&mut de, &mut f.context)?;
    field(&mut de, &mut f.context_qmax)?;
    list(&mut de, &mut f.transforms)?;
    list(&mut de, &mut f.perms)?;
    list(&mut de, &mut p.biomarkers)?;
    m.version = version;
    m.cond.clear();
    m.bounds.clear();
    m.guard = None;
    if version >= 4 {
        decode_extension(&mut de, m)?;
    }
    let rest = de.finalize().unwrap_or(&[]);
    if !rest.is_empty() {
        return Err(LoadError::Malformed {
            what: "bytes after the payload",
        });
    }
    if m.cond.is_empty() {
        for _ in &m.p.inputs {
            m.cond
                .push(InputConditioning::KEEP)
                .map_err(|_| invalid("inputs", "at most 3 signals"))?;
        }
    }
    m.scalars = check_conditioning(&m.cond, m.p.inputs.len())?;
    m.per_signal.clear();
    let (features, context) = validate(&m.p, m.scalars, &mut m.per_signal)?;
    m.features = features;
    m.context = context;
    if let Some(g) = &m.guard {
        check_guard(g, context)?;
    }
    m.kinds.clear();
    for i in &m.p.inputs {
        m.kinds
            .push(i.kind)
            .map_err(|_| invalid("inputs", "at most 3 signals"))?;
    }
    Ok(())
}

impl<'a> Model<'a> {
    /// Input signals, model order.
    pub fn signals(&self) -> &[SignalKind] {
        &self.kinds
    }

    /// Preprocessing of input `i` (model order; the shared crate's default if `i` is
    /// out of range).
    pub fn signal_config(&self, i: usize) -> SignalConfig {
        match self.p.inputs.get(i) {
            Some(a) => a.config,
            None => SignalConfig::default_for(SignalKind::Apw),
        }
    }

    /// Biomarkers (flow variables).
    pub fn dim(&self) -> usize {
        usize::from(self.p.flow.dim)
    }

    /// Name and unit of biomarker `j` (`("", "")` out of range).
    pub fn biomarker(&self, j: usize) -> (&'a str, &'a str) {
        match self.p.biomarkers.get(j) {
            Some(b) => (b.name.as_str(), b.unit.as_str()),
            None => ("", ""),
        }
    }

    /// Samples per input window (1024).
    pub fn window_len(&self) -> usize {
        usize::from(self.p.window_len)
    }

    /// Concatenated CNN features and context scalars (the projection's input).
    pub fn features(&self) -> usize {
        self.features
    }

    /// The `.ctm` format version the model came in (3 or 4).
    pub fn format_version(&self) -> u16 {
        self.version
    }

    /// Conditioning of input `i` (model order; none if `i` is out of range).
    pub fn conditioning(&self, i: usize) -> Conditioning {
        self.cond
            .get(i)
            .map_or(Conditioning::KEEP, |c| c.conditioning)
    }

    /// The bounds every posterior draw stays inside (flow order; empty: none, as in
    /// every version-3 model).
    pub fn bounds(&self) -> &[Bound] {
        &self.bounds
    }

    /// The out-of-distribution guard on the flow's context, if the model has one
    /// ([`Model::context_distance`]).
    pub fn guard(&self) -> Option<&Guard<'a>> {
        self.guard.as_ref()
    }

    /// Context scalars the inputs hand to the flow (0 for a version-3 model).
    pub fn scalars(&self) -> usize {
        self.scalars
    }

    /// Where input `i`'s context scalar goes in the concatenated features and its
    /// int16 quantiser's inverse scale, or `None` if it hands none.
    pub fn scalar_slot(&self, i: usize) -> Option<(usize, f32)> {
        let c = self.cond.get(i)?;
        if !c.conditioning.condition.has_scalar() {
            return None;
        }
        let before = self
            .cond
            .iter()
            .take(i)
            .filter(|c| c.conditioning.condition.has_scalar())
            .count();
        Some((self.features - self.scalars + before, c.scalar_inv_scale))
    }

    /// Features of each input's CNN, model order.
    pub fn feature_counts(&self) -> &[usize] {
        &self.per_signal
    }

    /// Context size handed to the flow.
    pub fn context_size(&self) -> usize {
        self.context
    }

    /// MAF transforms.
    pub fn transforms(&self) -> usize {
        self.p.flow.transforms.len()
    }

    /// The decoded payload (read-only).
    pub fn payload(&self) -> &Payload<'a> {
        &self.p
    }
}
