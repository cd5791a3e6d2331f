//! The DSP convolution's operations on one widened int16 patch: the patch buffer,
//! copying and widening into it, the 4-channel dot product and whole requantised
//! output groups. Each checks lengths and alignment, then runs its `asm!` body in
//! [`super::m4`] on the Cortex-M4 (`SMLAD`: two 16×16 multiplies added to a 32-bit
//! accumulator in one instruction); off the M4 the same loops run in plain Rust over
//! the same data layout, so host tests exercise the layouts too.
//!
//! Accumulators wrap like the instructions do; the loader proves no model overflows.

#[cfg(cardiotwin_dsp)]
use super::m4;

/// Bytes of the [`PatchBuf`]; a widened patch is placed so that it ends exactly at
/// the buffer's end, which is aligned to this, so the `SMLAD` loop stops on the
/// pointer's low bits (`TST`) and needs no counter register.
pub const PATCH_BUF_BYTES: usize = 1024;

/// The int16 patch buffer of the DSP convolution (see [`PATCH_BUF_BYTES`]).
#[repr(C, align(1024))]
#[derive(Debug, Clone)]
pub struct PatchBuf(pub [i16; PATCH_BUF_BYTES / 2]);

impl PatchBuf {
    /// Zeroed.
    pub const fn new() -> Self {
        Self([0; PATCH_BUF_BYTES / 2])
    }
}

impl Default for PatchBuf {
    fn default() -> Self {
        Self::new()
    }
}

/// Copies `min(src.len(), dst.len())` int16 values; on the M4, when both are 4-byte
/// aligned, 16 values per `LDM`/`STM` pair and the rest in words, in line
/// (`m4::copy_i16_aligned`).
#[inline]
pub fn copy_i16(src: &[i16], dst: &mut [i16]) {
    let n = src.len().min(dst.len());
    #[allow(unused_mut)]
    let mut done = 0usize;
    #[cfg(cardiotwin_dsp)]
    if (src.as_ptr() as usize).is_multiple_of(4) && (dst.as_ptr() as usize).is_multiple_of(4) {
        // SAFETY: both slices hold n values and are word-aligned.
        unsafe { m4::copy_i16_aligned(src.as_ptr(), dst.as_mut_ptr(), n) };
        done = n;
    }
    if let (Some(d), Some(s)) = (dst.get_mut(done..n), src.get(done..n)) {
        for (d, &s) in d.iter_mut().zip(s) {
            *d = s;
        }
    }
}

/// Widens `blocks` blocks of 4 int8 values of `src` to int16, block `b` into
/// `dst[16b..16b + 4]` (the weight layout of [`dot4_i16`]); on the M4 one `LDR`, two
/// `SXTB16`, two `PKH` and one `STRD` per block. Nothing is written if a length
/// disagrees.
#[inline]
pub fn widen_blocks(src: &[i8], dst: &mut [i16], blocks: usize) {
    if blocks == 0 || src.len() < 4 * blocks || dst.len() < 16 * blocks - 12 {
        return;
    }
    #[cfg(cardiotwin_dsp)]
    if (dst.as_ptr() as usize).is_multiple_of(4) {
        // SAFETY: reads 4·blocks bytes of src (plain LDR: unaligned-capable) and
        // writes 4 values at each of dst[16b..], b < blocks (lengths checked above;
        // dst word-aligned for STRD).
        unsafe { m4::widen_blocks(src.as_ptr(), dst.as_mut_ptr(), blocks) };
        return;
    }
    for (d, s4) in dst.chunks_mut(16).zip(src.chunks_exact(4)).take(blocks) {
        for (d, &v) in d.iter_mut().zip(s4) {
            *d = i16::from(v);
        }
    }
}

/// Dot products of 4 output channels with one widened int16 patch of `blocks`
/// blocks of 4, added into `acc`.
///
/// Layout: block `b` of the group is `w[16b + 4ch + j]` for channel `ch`, `x[4b + j]`
/// the patch (both in natural order). On the M4 the patch must be the last
/// `4·blocks` values of a [`PatchBuf`] (checked; otherwise the plain loop runs: same
/// result); the loop does 2 blocks (32 MACs) in 24 instructions: one `LDRD` of the
/// patch, `LDM`s of 4 weight words, 8 `SMLAD`s per block.
#[inline]
pub fn dot4_i16(w: &[i16], x: &[i16], blocks: usize, acc: &mut [i32; 4]) {
    #[cfg(cardiotwin_dsp)]
    {
        let end = x.as_ptr() as usize + 8 * blocks;
        let ok = blocks > 0
            && w.len() >= 16 * blocks
            && x.len() == 4 * blocks
            && (w.as_ptr() as usize).is_multiple_of(4)
            && end.is_multiple_of(PATCH_BUF_BYTES)
            && 8 * blocks <= PATCH_BUF_BYTES;
        if ok {
            // SAFETY: bounds and alignment checked above: the loops read exactly
            // 16·blocks weights and 4·blocks inputs, the inputs ending at a
            // PATCH_BUF_BYTES boundary (the loop's stop condition).
            unsafe { m4::dot4_asm(w.as_ptr(), x.as_ptr(), blocks, acc) };
            return;
        }
    }
    dot4_plain(w, x, blocks, acc);
}

/// [`dot4_i16`] in plain Rust.
pub fn dot4_plain(w: &[i16], x: &[i16], blocks: usize, acc: &mut [i32; 4]) {
    for (wb, xb) in w.chunks_exact(16).zip(x.chunks_exact(4)).take(blocks) {
        for (a, wc) in acc.iter_mut().zip(wb.chunks_exact(4)) {
            let mut s = 0i32;
            for (&wv, &xv) in wc.iter().zip(xb) {
                s = s.wrapping_add(i32::from(wv) * i32::from(xv));
            }
            *a = a.wrapping_add(s);
        }
    }
}

/// Whole output groups of one convolution position: for each of the first `groups`
/// groups, the [`dot4_i16`] sums of its 4 channels plus their biases, requantised
/// (`coef`: [`crate::kernels::conv::GROUP_WORDS`] words per group: 4 biases, then
/// `(mult, rc, s)` per channel, `s` in 1..=30) and clamped to `0..=32767` into
/// `out[4g..4g + 4]`; a last group that `out` holds only 1–3 outputs of (`c_out` not
/// a multiple of 4) is written through a 4-value buffer and only those outputs
/// copied. On the M4 one `asm!` block does it all and returns `true`;
/// elsewhere, or if a length or alignment disagrees, nothing is written and it
/// returns `false` (the caller computes the groups itself).
#[inline]
pub fn conv_groups(
    w: &[i16],
    x: &[i16],
    blocks: usize,
    coef: &[i32],
    out: &mut [i16],
    groups: usize,
) -> bool {
    #[cfg(cardiotwin_dsp)]
    {
        let end = x.as_ptr() as usize + 8 * blocks;
        let ok = groups > 0
            && blocks > 0
            && w.len() >= 16 * blocks * groups
            && x.len() == 4 * blocks
            && coef.len() >= 16 * groups
            && out.len() > 4 * (groups - 1)
            && (w.as_ptr() as usize).is_multiple_of(4)
            && end.is_multiple_of(PATCH_BUF_BYTES)
            && 8 * blocks <= PATCH_BUF_BYTES;
        if ok {
            let whole = out.len() >= 4 * groups;
            // A partial last group: all groups into a buffer (the asm writes every
            // value before it is read), then only `out.len()` values copied.
            // Words: copy_i16's LDM path needs both sides word-aligned.
            let mut buf = core::mem::MaybeUninit::<[u32; MAX_OUT / 2]>::uninit();
            if !whole && 4 * groups > MAX_OUT {
                return false;
            }
            let p = m4::GroupParams {
                w: w.as_ptr(),
                x: x.as_ptr(),
                coef: coef.as_ptr(),
                out: if whole {
                    out.as_mut_ptr()
                } else {
                    buf.as_mut_ptr().cast()
                },
                groups,
                odd: blocks & 1,
                rem: (blocks / 2) % 3,
            };
            // SAFETY: lengths and alignment checked above (4·groups ≤ MAX_OUT for
            // the buffer); see `m4::conv_groups_asm`.
            unsafe { m4::conv_groups_asm(&p) };
            if !whole {
                // SAFETY: the asm wrote the first 4·groups > out.len() values.
                let src = unsafe { core::slice::from_raw_parts(buf.as_ptr().cast(), out.len()) };
                copy_i16(src, out);
            }
            return true;
        }
    }
    let _ = (w, x, blocks, coef, out, groups);
    false
}

/// Outputs of one [`conv_groups`] call staged in its buffer (partial last group).
#[cfg(cardiotwin_dsp)]
const MAX_OUT: usize = crate::limits::MAX_CHANNELS.next_multiple_of(4);
