//! int8-weight convolution of int16 activations at one output position (all output
//! channels): `out[o] = relu(requant(bias[o] + Σ w[o][k][i] · patch[k][i]))`, the
//! patch being `kernel` consecutive channel-last input rows. Portable form on the int8
//! weights; DSP form on int16 weights prepared per layer ([`prepare_w16`]) and a patch
//! copied once per position ([`widen_patch`]), 4 output channels per `SMLAD` loop. Both compute the
//! same int32 accumulators and the same requantisation.

use super::dense::dot_i8_i16;
use super::dsp::{self, PatchBuf};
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

/// Widens `c`'s weights into `w16` in the [`dsp::dot4_i16`] layout (values of a
/// block in natural order, zero-padded); `None` if `w16` is too small or the patch
/// does not fit a [`dsp::PatchBuf`] (the caller then runs the portable kernel).
pub fn prepare_w16(c: &Conv<'_>, w16: &mut [i16]) -> Option<Prepared> {
    let sh = dsp_shape(c);
    if 8 * sh.blocks > dsp::PATCH_BUF_BYTES {
        return None;
    }
    let dst = w16.get_mut(..sh.len())?;
    dst.fill(0);
    let p = usize::from(c.kernel) * usize::from(c.c_in);
    let w = c.weight.as_i8();
    let gl = 16 * sh.blocks;
    // Row `o` goes to group o / 4, channel slot o % 4 of every block.
    for (o, row) in w
        .chunks_exact(p.max(1))
        .take(usize::from(c.c_out))
        .enumerate()
    {
        let Some(gd) = dst.get_mut((o / 4) * gl..(o / 4 + 1) * gl) else {
            break;
        };
        let mut src = row.chunks_exact(4);
        let mut blk = gd.chunks_exact_mut(16);
        for (s4, d16) in (&mut src).zip(&mut blk) {
            if let (Some([d0, d1, d2, d3]), [a, b, c, e]) =
                (d16.get_mut(4 * (o & 3)..4 * (o & 3) + 4), s4)
            {
                *d0 = i16::from(*a);
                *d1 = i16::from(*b);
                *d2 = i16::from(*c);
                *d3 = i16::from(*e);
            }
        }
        if let Some(d16) = blk.next() {
            let at = 4 * (o & 3);
            for (d, &v) in d16.iter_mut().skip(at).zip(src.remainder()) {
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
/// [`dsp::conv_groups`] loop reads).
#[derive(Debug, Clone)]
pub struct Coeffs {
    pk: [i32; MAX_CHANNELS.div_ceil(4) * GROUP_WORDS],
}

impl Coeffs {
    /// Decodes `c`'s bias and requantisation (shifts clamped to 33..=62, which the
    /// loader enforces).
    pub fn new(c: &Conv<'_>) -> Self {
        let mut k = Self {
            pk: [0; MAX_CHANNELS.div_ceil(4) * GROUP_WORDS],
        };
        let co = usize::from(c.c_out).min(MAX_CHANNELS);
        for (g, q) in k.pk.chunks_exact_mut(GROUP_WORDS).enumerate() {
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

/// Copies a patch into the end of `pb` (zero-padded to `4·blocks`, natural order,
/// the [`dsp::dot4_i16`] layout); returns the staged patch.
#[inline]
pub fn widen_patch<'p>(patch: &[i16], blocks: usize, pb: &'p mut PatchBuf) -> &'p [i16] {
    let n = (4 * blocks).min(pb.0.len());
    let start = pb.0.len() - n;
    let dst = pb.0.get_mut(start..).unwrap_or(&mut []);
    let m = patch.len().min(n);
    if let (Some(d), Some(s)) = (dst.get_mut(..m), patch.get(..m)) {
        dsp::copy_i16(s, d);
    }
    if let Some(z) = dst.get_mut(m..) {
        z.fill(0);
    }
    dst
}

/// DSP form of [`conv_at`] on a patch already widened by [`widen_patch`]: `w16` from
/// [`prepare_w16`] for this layer. On the M4 the groups whose 4 outputs all exist run
/// in one [`dsp::conv_groups`] call; the rest (and everything elsewhere) in Rust.
#[inline]
pub fn conv_at_dsp(sh: Prepared, k: &Coeffs, w16: &[i16], patch16: &[i16], out: &mut [i16]) {
    let gl = 16 * sh.blocks;
    let full = (out.len() / 4).min(sh.groups);
    let done = if dsp::conv_groups(w16, patch16, sh.blocks, &k.pk, out, full) {
        full
    } else {
        0
    };
    for (g, (wg, y)) in w16
        .chunks_exact(gl.max(1))
        .zip(out.chunks_mut(4))
        .take(sh.groups)
        .enumerate()
        .skip(done)
    {
        let Some(q) = k.pk.get(GROUP_WORDS * g..GROUP_WORDS * (g + 1)) else {
            return;
        };
        let mut acc = [0i32; 4];
        if let Some(b) = q.get(..4) {
            acc.copy_from_slice(b);
        }
        dsp::dot4_i16(wg, patch16, sh.blocks, &mut acc);
        for (ch, v) in y.iter_mut().enumerate() {
            let at = 4 + 3 * ch;
            if let (Some(&a), Some(&[m, rc, s])) = (acc.get(ch), q.get(at..at + 3)) {
                *v = requant_split(a, m, rc, s as u32).clamp(0, 32767) as i16;
            }
        }
    }
}
