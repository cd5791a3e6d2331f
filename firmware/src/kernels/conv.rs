//! int8-weight convolution of int16 activations at one output position (all output
//! channels): `out[o] = relu(requant(bias[o] + Σ w[o][k][i] · patch[k][i]))`, the
//! patch being `kernel` consecutive channel-last input rows. Portable form on the int8
//! weights; DSP form on int16 weights prepared per layer ([`prepare_w16`]) and a patch
//! copied once per position ([`widen_patch`]), 4 output channels per `SMLAD` loop. Both compute the
//! same int32 accumulators and the same requantisation.

use super::conv_dsp::{self, PatchBuf};
use super::dense::dot_i8_i16;
#[cfg(cardiotwin_dsp)]
use super::m4;
use super::requant::{FAST_MIN_SHIFT, requant_relu_i16, requant_split};
use crate::format::Conv;
use crate::limits::MAX_CHANNELS;

/// Portable: writes `c_out` outputs for `patch` (`kernel × c_in` values).
pub fn conv_at(c: &Conv<'_>, patch: &[i16], out: &mut [i16]) {
    let p = usize::from(c.kernel) * usize::from(c.c_in);
    let w = c.weight.as_i8();
    for (o, y) in out.iter_mut().take(usize::from(c.c_out)).enumerate() {
        let row = w.get(o * p..(o + 1) * p).unwrap_or(&[]);
        let acc = c.bias.at(o, 0).wrapping_add(dot_i8_i16(row, patch));
        *y = requant_relu_i16(acc, c.requant.mult.at(o, 0), c.requant.shift.at(o, 0));
    }
}

/// Shape of a layer's DSP weights: groups of 4 output channels, blocks of 4 inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Prepared {
    /// Groups of 4 output channels (the last one padded with zero weights).
    pub groups: usize,
    /// Blocks of 4 patch values (the last one padded with zeros).
    pub blocks: usize,
}

impl Prepared {
    /// int16 weights this layer needs.
    pub const fn len(&self) -> usize {
        self.groups * self.blocks * 16
    }

    /// No weights.
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The DSP shape of `c`.
pub fn dsp_shape(c: &Conv<'_>) -> Prepared {
    let p = usize::from(c.kernel) * usize::from(c.c_in);
    Prepared {
        groups: usize::from(c.c_out).div_ceil(4),
        blocks: p.div_ceil(4),
    }
}

/// Widens `c`'s weights into `w16` in the [`conv_dsp::dot4_i16`] layout (values of a
/// block in natural order, zero-padded); `None` if `w16` is too small or the patch
/// does not fit a [`conv_dsp::PatchBuf`] (the caller then runs the portable kernel).
pub fn prepare_w16(c: &Conv<'_>, w16: &mut [i16]) -> Option<Prepared> {
    let sh = dsp_shape(c);
    if 8 * sh.blocks > conv_dsp::PATCH_BUF_BYTES {
        return None;
    }
    let dst = w16.get_mut(..sh.len())?;
    let p = usize::from(c.kernel) * usize::from(c.c_in);
    let co = usize::from(c.c_out);
    if !(co.is_multiple_of(4) && p.is_multiple_of(4)) {
        // Padding channels or values: zero first (full layers write every value).
        dst.fill(0);
    }
    let w = c.weight.as_i8();
    let gl = 16 * sh.blocks;
    // Row `o` goes to group o / 4, channel slot o % 4 of every block.
    for (o, row) in w.chunks_exact(p.max(1)).take(co).enumerate() {
        let at = (o / 4) * gl + 4 * (o & 3);
        let Some(gd) = dst.get_mut(at..(o / 4 + 1) * gl) else {
            break;
        };
        let full = p / 4;
        conv_dsp::widen_blocks(row, gd, full);
        if let (Some(d), Some(t)) = (gd.get_mut(16 * full..), row.get(4 * full..)) {
            for (d, &v) in d.iter_mut().zip(t) {
                *d = i16::from(v);
            }
        }
    }
    Some(sh)
}

/// Words of one group's coefficients in a [`Coeffs`]: the 4 biases, then
/// `(mult, rc, s)` of each channel.
pub const GROUP_WORDS: usize = 16;

/// Per-channel bias and split requantisation of one layer, decoded once per layer,
/// packed per group of 4 channels ([`GROUP_WORDS`] words each; the layout the
/// [`conv_dsp::conv_groups`] loop reads).
#[derive(Debug, Clone)]
pub struct Coeffs {
    pk: [i32; MAX_CHANNELS.div_ceil(4) * GROUP_WORDS],
}

impl Coeffs {
    /// Decodes `c`'s bias and requantisation (shifts clamped to 33..=62, which the
    /// loader enforces). Always in line: called out of line it builds its 1 KiB
    /// result in its own frame, on top of a fused CNN stage's (+940 B peak stack).
    #[inline(always)]
    pub fn new(c: &Conv<'_>) -> Self {
        let mut k = Self {
            pk: [0; MAX_CHANNELS.div_ceil(4) * GROUP_WORDS],
        };
        let co = usize::from(c.c_out).min(MAX_CHANNELS);
        // Only the groups the layer has (the rest stay zero, never read).
        for (g, q) in
            k.pk.chunks_exact_mut(GROUP_WORDS)
                .take(co.div_ceil(4))
                .enumerate()
        {
            for ch in 0..4 {
                let o = 4 * g + ch;
                let (b, m, sh) = if o < co {
                    let sh = u32::from(c.requant.shift.at(o, 62).clamp(FAST_MIN_SHIFT, 62)) - 32;
                    (c.bias.at(o, 0), c.requant.mult.at(o, 0), sh)
                } else {
                    (0, 0, 1)
                };
                if let Some([qb]) = q.get_mut(ch..ch + 1) {
                    *qb = b;
                }
                let at = 4 + 3 * ch;
                if let Some([qm, qr, qs]) = q.get_mut(at..at + 3) {
                    *qm = m;
                    *qr = 1 << (sh - 1);
                    *qs = sh as i32;
                }
            }
        }
        k
    }
}

/// Whether `c` runs on the two-row `c_in = 1`, kernel-3 kernel ([`conv_k3c1_pair`])
/// on the DSP path (the first convolution of every device CNN).
pub fn is_k3c1(c: &Conv<'_>) -> bool {
    c.c_in == 1 && c.kernel == 3 && usize::from(c.c_out) <= MAX_CHANNELS
}

impl Coeffs {
    /// Records of an [`is_k3c1`] layer for [`conv_k3c1_pair`]: per channel
    /// `[w0 | w1 << 16, w2 << 16 | (s − 1), bias, mult]` (`s = shift − 32`, shifts
    /// clamped to 33..=62 as in [`Coeffs::new`]).
    pub fn new_k3c1(c: &Conv<'_>) -> Self {
        let mut k = Self {
            pk: [0; MAX_CHANNELS.div_ceil(4) * GROUP_WORDS],
        };
        let co = usize::from(c.c_out).min(MAX_CHANNELS);
        let w = c.weight.as_i8();
        for (o, (q, r)) in
            k.pk.chunks_exact_mut(4)
                .zip(w.chunks_exact(3))
                .take(co)
                .enumerate()
        {
            if let ([q0, q1, q2, q3], [w0, w1, w2]) = (q, r) {
                let sh = u32::from(c.requant.shift.at(o, 62).clamp(FAST_MIN_SHIFT, 62)) - 32;
                let h = |v: i8| u32::from(i16::from(v) as u16);
                *q0 = (h(*w0) | (h(*w1) << 16)) as i32;
                *q1 = ((h(*w2) << 16) | (sh - 1)) as i32;
                *q2 = c.bias.at(o, 0);
                *q3 = c.requant.mult.at(o, 0);
            }
        }
        k
    }
}

/// Two rows of an [`is_k3c1`] layer (records from [`Coeffs::new_k3c1`]): inputs `xa`
/// and `xb` (the 3 samples of each row), the `co` outputs into `ya` and `yb`. Same
/// values as [`conv_at`]: `((hi(acc·mult) >> (s − 1)) + 1) >> 1` is
/// `(hi + 2^(s−1)) >> s` exactly. On the M4 one `asm!` loop does 2 rows of a channel
/// in 17 instructions (`SMLAD`, `SMLATB`/`SMLATT`, `SMMUL`, `USAT … ASR #1`).
pub fn conv_k3c1_pair(
    k: &Coeffs,
    co: usize,
    xa: [i16; 3],
    xb: [i16; 3],
    ya: &mut [i16],
    yb: &mut [i16],
) {
    let co = co.min(MAX_CHANNELS).min(ya.len()).min(yb.len());
    if co == 0 {
        return;
    }
    #[cfg(cardiotwin_dsp)]
    {
        let h = |v: i16| u32::from(v as u16);
        let (xa01, xb01) = (h(xa[0]) | (h(xa[1]) << 16), h(xb[0]) | (h(xb[1]) << 16));
        let x2 = h(xa[2]) | (h(xb[2]) << 16);
        let off = (yb.as_mut_ptr() as usize).wrapping_sub(ya.as_mut_ptr() as usize);
        // SAFETY: co ≤ MAX_CHANNELS records (4 words each) are read from k.pk, and co
        // values written to each of ya and yb (co ≤ their lengths).
        unsafe { m4::conv_k3c1_pair(k.pk.as_ptr(), co, [xa01, xb01, x2], ya.as_mut_ptr(), off) };
    }
    #[cfg(not(cardiotwin_dsp))]
    for (o, q) in k.pk.chunks_exact(4).take(co).enumerate() {
        if let &[r0, r1, b, m] = q {
            let (w0, w1, w2) = (
                i32::from(r0 as i16),
                i32::from((r0 >> 16) as i16),
                i32::from((r1 >> 16) as i16),
            );
            let s1 = (r1 & 0xff) as u32;
            for (x, y) in [(&xa, &mut *ya), (&xb, &mut *yb)] {
                let acc = b
                    .wrapping_add(w0 * i32::from(x[0]))
                    .wrapping_add(w1 * i32::from(x[1]))
                    .wrapping_add(w2 * i32::from(x[2]));
                let hi = ((i64::from(acc) * i64::from(m)) >> 32) as i32;
                if let Some(v) = y.get_mut(o) {
                    *v = (((hi >> (s1 & 31)) + 1) >> 1).clamp(0, 32767) as i16;
                }
            }
        }
    }
}

/// Copies a patch into the end of `pb` (zero-padded to `4·blocks`, natural order,
/// the [`conv_dsp::dot4_i16`] layout); returns the staged patch.
#[inline]
pub fn widen_patch<'p>(patch: &[i16], blocks: usize, pb: &'p mut PatchBuf) -> &'p [i16] {
    let n = (4 * blocks).min(pb.0.len());
    let start = pb.0.len() - n;
    let dst = pb.0.get_mut(start..).unwrap_or(&mut []);
    let m = patch.len().min(n);
    if let (Some(d), Some(s)) = (dst.get_mut(..m), patch.get(..m)) {
        conv_dsp::copy_i16(s, d);
    }
    if m < n
        && let Some(z) = dst.get_mut(m..)
    {
        z.fill(0);
    }
    dst
}

/// DSP form of [`conv_at`] on a patch already widened by [`widen_patch`]: `w16` from
/// [`prepare_w16`] for this layer. On the M4 all groups (a partial last one included)
/// run in one [`conv_dsp::conv_groups`] call; elsewhere in Rust.
#[inline]
pub fn conv_at_dsp(sh: Prepared, k: &Coeffs, w16: &[i16], patch16: &[i16], out: &mut [i16]) {
    let gl = 16 * sh.blocks;
    if conv_dsp::conv_groups(w16, patch16, sh.blocks, &k.pk, out, sh.groups) {
        return;
    }
    for (g, (wg, y)) in w16
        .chunks_exact(gl.max(1))
        .zip(out.chunks_mut(4))
        .take(sh.groups)
        .enumerate()
    {
        let Some(q) = k.pk.get(GROUP_WORDS * g..GROUP_WORDS * (g + 1)) else {
            return;
        };
        let mut acc = [0i32; 4];
        if let Some(b) = q.get(..4) {
            acc.copy_from_slice(b);
        }
        conv_dsp::dot4_i16(wg, patch16, sh.blocks, &mut acc);
        for (ch, v) in y.iter_mut().enumerate() {
            let at = 4 + 3 * ch;
            if let (Some(&a), Some(&[m, rc, s])) = (acc.get(ch), q.get(at..at + 3)) {
                *v = requant_split(a, m, rc, s as u32).clamp(0, 32767) as i16;
            }
        }
    }
}
