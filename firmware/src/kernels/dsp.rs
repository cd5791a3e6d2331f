//! The Cortex-M4 DSP inner loops (`SMLAD`: two 16×16 multiplies added to a 32-bit
//! accumulator in one instruction; `SXTB16`: sign-extends bytes 0 and 2 into two
//! 16-bit lanes), in stable `core::arch::asm!`. Off the M4 the same loops run in plain
//! Rust over the same data layout, so host tests exercise the layouts too.
//!
//! Accumulators wrap like the instructions do; the loader proves no model overflows.

/// The target has the DSP extension (ARMv7E-M: Cortex-M4/M7; set by `build.rs`
/// from the target name, since `target_feature = "dsp"` is unstable).
pub const HAS_DSP: bool = cfg!(cardiotwin_dsp);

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
/// aligned, 16 values per `LDM`/`STM` pair and the rest in words, in line.
#[inline]
pub fn copy_i16(src: &[i16], dst: &mut [i16]) {
    let n = src.len().min(dst.len());
    #[allow(unused_mut)]
    let mut done = 0usize;
    #[cfg(cardiotwin_dsp)]
    {
        let aligned =
            (src.as_ptr() as usize).is_multiple_of(4) && (dst.as_ptr() as usize).is_multiple_of(4);
        let chunks = n / 16;
        if aligned {
            if chunks > 0 {
                // SAFETY: reads and writes 16·chunks ≤ n values of the two slices,
                // both word-aligned.
                unsafe {
                    core::arch::asm!(
                        "2:",
                        "ldm {s}!, {{r2, r3, r4, r5, r8, r9, r10, r11}}",
                        "stm {d}!, {{r2, r3, r4, r5, r8, r9, r10, r11}}",
                        "subs {c}, {c}, #1",
                        "bne 2b",
                        s = inout(reg) src.as_ptr() => _,
                        d = inout(reg) dst.as_mut_ptr() => _,
                        c = inout(reg) chunks => _,
                        out("r2") _, out("r3") _, out("r4") _, out("r5") _,
                        out("r8") _, out("r9") _, out("r10") _, out("r11") _,
                        options(nostack),
                    );
                }
            }
            done = 16 * chunks;
            if n - done >= 8 {
                // SAFETY: 8 more values of each slice, still word-aligned.
                unsafe {
                    core::arch::asm!(
                        "ldm {s}, {{r2, r3, r4, r5}}",
                        "stm {d}, {{r2, r3, r4, r5}}",
                        s = in(reg) src.as_ptr().add(done),
                        d = in(reg) dst.as_mut_ptr().add(done),
                        out("r2") _, out("r3") _, out("r4") _, out("r5") _,
                        options(nostack),
                    );
                }
                done += 8;
            }
            // The last < 8 values in line: a scalar loop here becomes a `memcpy`
            // call (~100 instructions for 4 values).
            let rem = n - done;
            // SAFETY: rem < 8 more values of each slice from `done` (a multiple of 8:
            // word-aligned); words first, then one halfword if rem is odd.
            unsafe {
                let (mut s, mut d) = (src.as_ptr().add(done), dst.as_mut_ptr().add(done));
                for _ in 0..rem / 2 {
                    core::arch::asm!(
                        "ldr {t}, [{s}], #4",
                        "str {t}, [{d}], #4",
                        s = inout(reg) s,
                        d = inout(reg) d,
                        t = out(reg) _,
                        options(nostack),
                    );
                }
                if rem & 1 == 1 {
                    *d = *s;
                }
                let _ = (&mut s, &mut d);
            }
            done = n;
        }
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
        unsafe {
            core::arch::asm!(
                "2:",
                "ldr {w}, [{s}], #4",
                "sxtb16 {a}, {w}",
                "sxtb16 {b}, {w}, ror #8",
                "pkhbt {w}, {a}, {b}, lsl #16",
                "pkhtb {b}, {b}, {a}, asr #16",
                "strd {w}, {b}, [{d}], #32",
                "subs {n}, {n}, #1",
                "bne 2b",
                s = inout(reg) src.as_ptr() => _,
                d = inout(reg) dst.as_mut_ptr() => _,
                n = inout(reg) blocks => _,
                w = out(reg) _,
                a = out(reg) _,
                b = out(reg) _,
                options(nostack),
            );
        }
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
            unsafe { dot4_asm(w.as_ptr(), x.as_ptr(), blocks, acc) };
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

#[cfg(cardiotwin_dsp)]
macro_rules! dot4_block {
    () => {
        concat!(
            "ldrd r8, r9, [r12], #8\n",
            "ldm lr!, {{r2, r3, r4, r5}}\n",
            "smlad r0, r2, r8, r0\n",
            "smlad r0, r3, r9, r0\n",
            "smlad r1, r4, r8, r1\n",
            "smlad r1, r5, r9, r1\n",
            "ldm lr!, {{r2, r3, r4, r5}}\n",
            "smlad r10, r2, r8, r10\n",
            "smlad r10, r3, r9, r10\n",
            "smlad r11, r4, r8, r11\n",
            "smlad r11, r5, r9, r11\n",
        )
    };
}

#[cfg(cardiotwin_dsp)]
unsafe fn dot4_asm(pw: *const i16, px: *const i16, blocks: usize, acc: &mut [i32; 4]) {
    let [mut a0, mut a1, mut a2, mut a3] = *acc;
    let (mut pw, mut px) = (pw, px);
    if blocks & 1 == 1 {
        // SAFETY: the caller guarantees the reads (one block here).
        unsafe {
            core::arch::asm!(
                dot4_block!(),
                inout("r0") a0, inout("r1") a1, inout("r10") a2, inout("r11") a3,
                inout("r12") px, inout("lr") pw,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
                options(nostack, readonly),
            );
        }
    }
    if blocks >= 2 {
        // SAFETY: the caller guarantees the reads; the patch ends at a
        // PATCH_BUF_BYTES boundary, where the loop stops (an even number of blocks
        // is left).
        unsafe {
            core::arch::asm!(
                "2:",
                dot4_block!(),
                dot4_block!(),
                "tst r12, #0x3fc",
                "bne 2b",
                inout("r0") a0, inout("r1") a1, inout("r10") a2, inout("r11") a3,
                inout("r12") px => _, inout("lr") pw => _,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _, out("r9") _,
                options(nostack, readonly),
            );
        }
    }
    let _ = (pw, px);
    *acc = [a0, a1, a2, a3];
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
            let p = GroupParams {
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
            // the buffer); see `conv_groups_asm`.
            unsafe { conv_groups_asm(&p) };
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

/// What [`conv_groups_asm`] copies onto its stack frame (word offsets fixed).
#[cfg(cardiotwin_dsp)]
#[repr(C)]
struct GroupParams {
    w: *const i16,    // 0: the current group's weights
    x: *const i16,    // 4: the patch (ends at a PATCH_BUF_BYTES boundary)
    coef: *const i32, // 8: the current group's coefficients
    out: *mut i16,    // 12: the current group's outputs
    groups: usize,    // 16: groups left (≥ 1)
    odd: usize,       // 20: blocks mod 2
    rem: usize,       // 24: (blocks / 2) mod 3
}

/// # Safety
/// `p` as [`conv_groups`] builds it: `groups ≥ 1` groups of `16·blocks` weights,
/// 16 coefficient words and 4 outputs each, the patch of `blocks ≥ 1` blocks ending
/// at a [`PATCH_BUF_BYTES`] boundary, weights word-aligned.
#[cfg(cardiotwin_dsp)]
unsafe fn conv_groups_asm(p: &GroupParams) {
    // SAFETY: see the function's contract; the asm keeps a 28-byte frame below sp
    // and restores sp before it ends.
    unsafe {
        core::arch::asm!(
            "ldm r0, {{r1, r2, r3, r4, r5, r8, r9}}",
            "push {{r1, r2, r3, r4, r5, r8, r9}}",
            "1:",
            "ldr r8, [sp, #8]",
            "ldm r8!, {{r0, r1, r10, r11}}",
            "str r8, [sp, #8]",
            "ldr r12, [sp, #4]",
            "ldr lr, [sp, #0]",
            "ldr r2, [sp, #20]",
            "cbz r2, 3f",
            dot4_block!(),
            "tst r12, #0x3fc",
            "beq 4f",
            // Pairs of blocks, 3 pairs per loop: enter so that the first pass does
            // (pairs mod 3) pairs (3 if 0).
            "3:",
            "ldr r2, [sp, #24]",
            "cbz r2, 5f",
            "cmp r2, #1",
            "beq 7f",
            "b 6f",
            "5:",
            dot4_block!(),
            dot4_block!(),
            "6:",
            dot4_block!(),
            dot4_block!(),
            "7:",
            dot4_block!(),
            dot4_block!(),
            "tst r12, #0x3fc",
            "bne 5b",
            "4:",
            "str lr, [sp, #0]",
            "ldr r8, [sp, #8]",
            "ldr lr, [sp, #12]",
            "ldm r8!, {{r2, r3, r4}}",
            "smmla r12, r0, r2, r3",
            "asr r12, r12, r4",
            "usat r12, #15, r12",
            "strh r12, [lr], #2",
            "ldm r8!, {{r2, r3, r4}}",
            "smmla r12, r1, r2, r3",
            "asr r12, r12, r4",
            "usat r12, #15, r12",
            "strh r12, [lr], #2",
            "ldm r8!, {{r2, r3, r4}}",
            "smmla r12, r10, r2, r3",
            "asr r12, r12, r4",
            "usat r12, #15, r12",
            "strh r12, [lr], #2",
            "ldm r8!, {{r2, r3, r4}}",
            "smmla r12, r11, r2, r3",
            "asr r12, r12, r4",
            "usat r12, #15, r12",
            "strh r12, [lr], #2",
            "str r8, [sp, #8]",
            "str lr, [sp, #12]",
            "ldr r2, [sp, #16]",
            "subs r2, r2, #1",
            "str r2, [sp, #16]",
            "bne 1b",
            "add sp, sp, #28",
            inout("r0") p as *const GroupParams => _,
            out("r1") _, out("r2") _, out("r3") _, out("r4") _, out("r5") _,
            out("r8") _, out("r9") _, out("r10") _, out("r11") _, out("r12") _,
            out("lr") _,
        );
    }
}

/// Two MADE rows of the same prefix length `n` ([`dot_made`] layout) against the
/// same int16 inputs: `(wa · x, wb · x)`, each input word feeding both rows.
#[inline]
pub fn dot2_made(wa: &[i8], wb: &[i8], x: &[i16], n: usize) -> (i32, i32) {
    #[cfg(cardiotwin_dsp)]
    {
        let groups = n / 4;
        let ok = groups > 0
            && wa.len() >= n
            && wb.len() >= n
            && x.len() >= n
            && (x.as_ptr() as usize).is_multiple_of(4);
        if ok {
            // SAFETY: bounds and the alignment of x checked; weights are read with
            // plain (unaligned-capable) LDR.
            let (mut a, mut b) =
                unsafe { dot2_made_asm(wa.as_ptr(), wb.as_ptr(), x.as_ptr(), groups) };
            let t = 4 * groups;
            if let (Some(ta), Some(tb), Some(xt)) = (wa.get(t..n), wb.get(t..n), x.get(t..n)) {
                for ((&p, &q), &v) in ta.iter().zip(tb).zip(xt) {
                    a = a.wrapping_add(i32::from(p) * i32::from(v));
                    b = b.wrapping_add(i32::from(q) * i32::from(v));
                }
            }
            return (a, b);
        }
    }
    (dot_made_plain(wa, x, n), dot_made_plain(wb, x, n))
}

#[cfg(cardiotwin_dsp)]
unsafe fn dot2_made_asm(pa: *const i8, pb: *const i8, px: *const i16, groups: usize) -> (i32, i32) {
    let (mut a, mut b) = (0i32, 0i32);
    // SAFETY: the caller guarantees 4·groups readable weights in both rows and
    // inputs (inputs 4-byte aligned); the asm only reads memory.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {wa}, [{pa}], #4",
            "ldr {wb}, [{pb}], #4",
            "ldrd {x0}, {x1}, [{px}], #8",
            "sxtb16 {t}, {wa}",
            "sxtb16 {wa}, {wa}, ror #8",
            "smlad {a}, {t}, {x0}, {a}",
            "smlad {a}, {wa}, {x1}, {a}",
            "sxtb16 {t}, {wb}",
            "sxtb16 {wb}, {wb}, ror #8",
            "smlad {b}, {t}, {x0}, {b}",
            "smlad {b}, {wb}, {x1}, {b}",
            "subs {g}, {g}, #1",
            "bne 2b",
            pa = inout(reg) pa => _,
            pb = inout(reg) pb => _,
            px = inout(reg) px => _,
            g = inout(reg) groups => _,
            a = inout(reg) a,
            b = inout(reg) b,
            wa = out(reg) _,
            wb = out(reg) _,
            x0 = out(reg) _,
            x1 = out(reg) _,
            t = out(reg) _,
            options(nostack, readonly),
        );
    }
    (a, b)
}

/// Dot product of an int8 MADE row stored in reordered groups of 4 (`[w0, w2, w1,
/// w3]`, so `SXTB16` yields `(w0, w1)` and `(w2, w3)` directly) with int16 inputs;
/// the `n % 4` tail is stored in natural order. `x` must hold `n` values.
#[inline]
pub fn dot_made(w: &[i8], x: &[i16], n: usize) -> i32 {
    #[cfg(cardiotwin_dsp)]
    {
        let groups = n / 4;
        let ok =
            groups > 0 && w.len() >= n && x.len() >= n && (x.as_ptr() as usize).is_multiple_of(4);
        if ok {
            // SAFETY: bounds and the alignment of x checked; weights are read with
            // plain (unaligned-capable) LDR.
            let mut acc = unsafe { dot_made_asm(w.as_ptr(), x.as_ptr(), groups) };
            let (wt, xt) = (w.get(4 * groups..n), x.get(4 * groups..n));
            if let (Some(wt), Some(xt)) = (wt, xt) {
                for (&a, &b) in wt.iter().zip(xt) {
                    acc = acc.wrapping_add(i32::from(a) * i32::from(b));
                }
            }
            return acc;
        }
    }
    dot_made_plain(w, x, n)
}

/// [`dot_made`] in plain Rust.
pub fn dot_made_plain(w: &[i8], x: &[i16], n: usize) -> i32 {
    let groups = n / 4;
    let mut acc = 0i32;
    for (wg, xg) in w.chunks_exact(4).zip(x.chunks_exact(4)).take(groups) {
        if let ([w0, w2, w1, w3], [x0, x1, x2, x3]) = (wg, xg) {
            let s = i32::from(*w0) * i32::from(*x0)
                + i32::from(*w1) * i32::from(*x1)
                + i32::from(*w2) * i32::from(*x2)
                + i32::from(*w3) * i32::from(*x3);
            acc = acc.wrapping_add(s);
        }
    }
    let tail = w.get(4 * groups..n).zip(x.get(4 * groups..n));
    if let Some((wt, xt)) = tail {
        for (&a, &b) in wt.iter().zip(xt) {
            acc = acc.wrapping_add(i32::from(a) * i32::from(b));
        }
    }
    acc
}

#[cfg(cardiotwin_dsp)]
unsafe fn dot_made_asm(pw: *const i8, px: *const i16, groups: usize) -> i32 {
    let mut acc = 0i32;
    // SAFETY: the caller guarantees 4·groups readable weights and inputs (inputs
    // 4-byte aligned); the asm only reads memory and writes its operand registers.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {w}, [{pw}], #4",
            "ldrd {x0}, {x1}, [{px}], #8",
            "sxtb16 {we}, {w}",
            "sxtb16 {wo}, {w}, ror #8",
            "smlad {a}, {we}, {x0}, {a}",
            "smlad {a}, {wo}, {x1}, {a}",
            "subs {n}, {n}, #1",
            "bne 2b",
            pw = inout(reg) pw => _,
            px = inout(reg) px => _,
            n = inout(reg) groups => _,
            a = inout(reg) acc,
            w = out(reg) _,
            x0 = out(reg) _,
            x1 = out(reg) _,
            we = out(reg) _,
            wo = out(reg) _,
            options(nostack, readonly),
        );
    }
    acc
}

/// Reorders a natural int8 row into the [`dot_made`] layout.
pub fn reorder_made_row(row: &mut [i8]) {
    for g in row.chunks_exact_mut(4) {
        g.swap(1, 2);
    }
}

use super::requant::FAST_MIN_SHIFT;
#[cfg(not(cardiotwin_dsp))]
use super::requant::requant_split;

/// Draws processed together by [`dot4_lanes`] (the "lanes" of the batched MADE
/// sampler).
pub const LANES: usize = 4;

/// Units per lane of a [`LaneBuf`].
pub const LANE_UNITS: usize = 64;
/// Bytes of a [`LaneBuf`] (a power of two).
pub const LANE_BYTES: usize = LANE_UNITS * LANES * 2;

/// [`LANES`] lanes of [`LANE_UNITS`] int16 values in the [`lane_index`] layout,
/// aligned to its size (the `SMLAD` loops stop at its end).
#[derive(Debug, Clone, Copy)]
#[repr(C, align(512))]
pub struct LaneBuf(pub [i16; LANE_UNITS * LANES]);

const _: () = assert!(
    core::mem::size_of::<LaneBuf>() == LANE_BYTES
        && core::mem::align_of::<LaneBuf>() == LANE_BYTES
        && LANE_BYTES.is_power_of_two()
);

/// Element `(u, lane)` of a lane buffer of `cap` units (`cap` a multiple of 4): the
/// units form groups of 4, stored in reverse group order (group `j` is the
/// `j`-th block of 16 values counted from the buffer's end), each group holding the
/// 4 values of lane 0, then lane 1, … So the first `g` groups of every lane are one
/// contiguous block that ends at the buffer's end, where the `SMLAD` loop stops on
/// the pointer's low bits (the buffer is aligned to its size).
#[inline(always)]
pub const fn lane_index(cap: usize, u: usize, lane: usize) -> usize {
    (cap / 4 - 1 - u / 4) * 16 + 4 * lane + (u & 3)
}

/// The `n % 4` natural-order tail of a [`dot_made`] row as one word in the reordered
/// group layout (zeros past the tail).
#[inline(always)]
fn tail_word(w: &[i8], n: usize) -> u32 {
    let t = w.get(n & !3..n).unwrap_or(&[]);
    let b = |i: usize| u32::from(t.get(i).copied().unwrap_or(0) as u8);
    b(0) | (b(1) << 16) | (b(2) << 8)
}

/// One MADE row (`n` weights, [`dot_made`] layout) against the first `n` units of
/// all [`LANES`] lanes of `x`: `acc[lane] += Σ w[i]·x[i, lane]`, each weight word
/// unpacked once for the 4 lanes (nothing if `n` exceeds `w` or [`LANE_UNITS`]).
///
/// On the M4 the loop does 2 groups (32 MACs) in 28 instructions: one `LDR` and two
/// `SXTB16` of the weights, two `LDM`s of 4 input words, 8 `SMLAD`s per group; the
/// tail group's weight word is built in Rust. Elsewhere plain Rust gives the same
/// sums.
#[inline(never)]
pub fn dot4_lanes(w: &[i8], n: usize, x: &LaneBuf, acc: &mut [i32; LANES]) {
    if n > LANE_UNITS || w.len() < n {
        return;
    }
    #[cfg(cardiotwin_dsp)]
    // SAFETY: n ≤ LANE_UNITS, so the ceil(n/4) groups read lie in x, which ends at a
    // LANE_BYTES boundary (its alignment: the loop's stop); n ≤ w.len() weights are
    // read (the tail through `tail_word`).
    unsafe {
        dot4_lanes_asm(w, n, &x.0, acc)
    };
    #[cfg(not(cardiotwin_dsp))]
    dot4_lanes_plain(w, n, &x.0, acc, LANE_UNITS);
}

/// [`dot4_lanes`] for two rows over the same `n` units of `x` (a MADE output's μ
/// and log-scale rows) in one call: `am += wm·x`, `aa += wa·x` (each row skipped if
/// `n` exceeds it or [`LANE_UNITS`]).
#[inline(never)]
pub fn dot4_lanes2(
    wm: &[i8],
    wa: &[i8],
    n: usize,
    x: &LaneBuf,
    am: &mut [i32; LANES],
    aa: &mut [i32; LANES],
) {
    if n > LANE_UNITS {
        return;
    }
    for (w, acc) in [(wm, am), (wa, aa)] {
        if w.len() < n {
            continue;
        }
        #[cfg(cardiotwin_dsp)]
        // SAFETY: as in `dot4_lanes`: n ≤ LANE_UNITS and n ≤ w.len().
        unsafe {
            dot4_lanes_asm(w, n, &x.0, acc)
        };
        #[cfg(not(cardiotwin_dsp))]
        dot4_lanes_plain(w, n, &x.0, acc, LANE_UNITS);
    }
}

/// [`dot4_lanes`] in plain Rust (`cap` units per lane).
pub fn dot4_lanes_plain(w: &[i8], n: usize, x: &[i16], acc: &mut [i32; LANES], cap: usize) {
    let n = n.min(w.len()).min(cap);
    for g in 0..n.div_ceil(4) {
        let word = if 4 * g + 4 <= n {
            match w.get(4 * g..4 * g + 4) {
                Some(&[a, b, c, d]) => [a, c, b, d],
                _ => [0; 4],
            }
        } else {
            let t = tail_word(w, n).to_le_bytes();
            [t[0] as i8, t[2] as i8, t[1] as i8, t[3] as i8]
        };
        add_group(word, g, x, acc, cap);
    }
}

/// `acc[lane] += word · x[group g, lane]` (weights in natural order).
fn add_group(word: [i8; 4], g: usize, x: &[i16], acc: &mut [i32; LANES], cap: usize) {
    for (lane, a) in acc.iter_mut().enumerate() {
        let base = lane_index(cap, 4 * g, lane);
        let xs = x.get(base..base + 4).unwrap_or(&[0; 4]);
        let mut s = 0i32;
        for (&wv, &xv) in word.iter().zip(xs) {
            s = s.wrapping_add(i32::from(wv) * i32::from(xv));
        }
        *a = a.wrapping_add(s);
    }
}

#[cfg(cardiotwin_dsp)]
macro_rules! lanes_smlad8 {
    () => {
        concat!(
            "ldm r12!, {{r2, r3, r4, r5}}\n",
            "smlad r0, r9, r2, r0\n",
            "smlad r0, r8, r3, r0\n",
            "smlad r1, r9, r4, r1\n",
            "smlad r1, r8, r5, r1\n",
            "ldm r12!, {{r2, r3, r4, r5}}\n",
            "smlad r10, r9, r2, r10\n",
            "smlad r10, r8, r3, r10\n",
            "smlad r11, r9, r4, r11\n",
            "smlad r11, r8, r5, r11\n",
        )
    };
}

/// The tail group: its weight word (reordered, from the record) is in r8.
#[cfg(cardiotwin_dsp)]
macro_rules! lanes_tail {
    () => {
        concat!(
            "sxtb16 r9, r8\n",
            "sxtb16 r8, r8, ror #8\n",
            lanes_smlad8!(),
        )
    };
}

#[cfg(cardiotwin_dsp)]
macro_rules! lanes_group {
    () => {
        concat!(
            "ldr r8, [lr], #-4\n",
            "sxtb16 r9, r8\n",
            "sxtb16 r8, r8, ror #8\n",
            lanes_smlad8!(),
        )
    };
}

/// # Safety
/// `x` is a [`LaneBuf`]'s values; `n ≤ LANE_UNITS` and `n ≤ w.len()`.
#[cfg(cardiotwin_dsp)]
#[inline(always)]
unsafe fn dot4_lanes_asm(w: &[i8], n: usize, x: &[i16], acc: &mut [i32; LANES]) {
    let [mut a0, mut a1, mut a2, mut a3] = *acc;
    let groups = n / 4;
    let total = n.div_ceil(4);
    // SAFETY: total ≤ LANE_UNITS / 4 groups, so this stays inside x.
    let mut px = unsafe { x.as_ptr().add(x.len() - 16 * total) };
    if n & 3 != 0 {
        let wt = tail_word(w, n);
        // SAFETY: reads the tail group (8 words) of x.
        unsafe {
            core::arch::asm!(
                "sxtb16 r9, r8",
                "sxtb16 r8, r8, ror #8",
                lanes_smlad8!(),
                inout("r0") a0, inout("r1") a1, inout("r10") a2, inout("r11") a3,
                inout("r12") px, inout("r8") wt => _,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r9") _,
                options(nostack, readonly, preserves_flags),
            );
        }
    }
    if groups > 0 {
        // The full groups from the last one down: weights read backwards, inputs
        // forwards up to the buffer's end.
        // SAFETY: groups ≥ 1 and 4·groups ≤ n ≤ w.len().
        let mut pw = unsafe { w.as_ptr().add(4 * (groups - 1)) };
        if groups & 1 == 1 {
            // SAFETY: one group: 1 weight word, 8 input words, all inside the slices.
            unsafe {
                core::arch::asm!(
                    lanes_group!(),
                    inout("r0") a0, inout("r1") a1, inout("r10") a2, inout("r11") a3,
                    inout("r12") px, inout("lr") pw,
                    out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _,
                    out("r9") _,
                    options(nostack, readonly, preserves_flags),
                );
            }
        }
        if groups >= 2 {
            // SAFETY: an even number of groups is left; the loop ends when px reaches
            // x's end (BYTES-aligned; every earlier position inside x is not).
            unsafe {
                core::arch::asm!(
                    "2:",
                    lanes_group!(),
                    lanes_group!(),
                    "tst r12, #{mask}",
                    "bne 2b",
                    // (px moves in 32-byte groups: its low 5 bits stay 0; the rest
                    // fits an immediate)
                    mask = const (LANE_BYTES - 1) & !31,
                    inout("r0") a0, inout("r1") a1, inout("r10") a2, inout("r11") a3,
                    inout("r12") px => _, inout("lr") pw => _,
                    out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _,
                    out("r9") _,
                    options(nostack, readonly),
                );
            }
        }
        let _ = (px, pw);
    }
    *acc = [a0, a1, a2, a3];
}

/// One MADE hidden unit as [`lanes_run`] reads it: its bias (the context term in the
/// first layer), its row's `n mod 4` tail word, its requantisation and its output
/// slot. Built once per transform ([`UnitRec::new`]) and read by every batch of
/// draws, so the kernel does no per-call or per-unit setup beyond loading it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct UnitRec {
    // Word offsets are fixed: the asm loads (bias, tail) and (mult, rc, out) pairs.
    bias: i32,
    /// The tail in the reordered group layout (zeros past the tail; 0 without one).
    tail: u32,
    mult: i32,
    /// `2^(s−1)` for `s = shift − 32` in 1..=30 (the asm recovers `s` with `CLZ`).
    rc: i32,
    /// Byte offset of lane 0 of the unit in the output [`LaneBuf`] (always inside it).
    out: u32,
}

impl UnitRec {
    /// All zeros (a valid record: output slot of unit 0).
    pub const ZERO: Self = Self {
        bias: 0,
        tail: 0,
        mult: 0,
        rc: 0,
        out: 0,
    };

    /// Unit `u` (clamped below [`LANE_UNITS`]) with bias `bias`, the `n` weights of
    /// its row (`row`, [`dot_made`] layout; a shorter row's missing tail weights read
    /// as 0) and requantisation `(mult, shift)` (shift clamped to 33..=62, the
    /// loader's rule for these layers).
    pub fn new(u: usize, bias: i32, row: &[i8], n: usize, mult: i32, shift: u8) -> Self {
        let s = u32::from(shift.clamp(FAST_MIN_SHIFT, 62)) - 32;
        Self {
            bias,
            tail: tail_word(row, n),
            mult,
            rc: 1 << (s - 1),
            out: 2 * lane_index(LANE_UNITS, u.min(LANE_UNITS - 1), 0) as u32,
        }
    }

    /// `s` from `rc` (what the asm's `CLZ` gives).
    #[cfg(not(cardiotwin_dsp))]
    fn s(&self) -> u32 {
        32 - self.rc.leading_zeros()
    }
}

/// One degree block of a MADE hidden layer, prepared once per transform
/// ([`BlockRun::new`]) and run for every batch of draws by [`lanes_run`]: `count`
/// units whose rows (`n` weights each, [`dot_made`] layout) follow each other and
/// whose records are `units[first..first + count]`. What the kernel needs per block
/// is computed here once, not per call.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct BlockRun<'a> {
    // Read by the asm (word offsets fixed): byte offsets of the first record and of
    // the record pointer after the last unit (record `first + count`'s third word),
    // the first row's last full weight group (rows are read backwards; may point
    // before the rows when they have no full group, then it is never read), the
    // byte offset of the first input group read in the input `LaneBuf`, `n + 4·g`
    // (from one row's first group − 4 to the next row's last), and the row shape
    // (`2·c + t`: `t` = a tail, `c` = 0, 1, even or odd ≥ 3 full groups `g`), the
    // index of the unit loop's entry (`TBB`).
    rec: usize,
    end: usize,
    w: *const i8,
    px0: usize,
    adv: usize,
    mode: usize,
    g: usize,
    first: usize,
    count: usize,
    n: usize,
    rows: &'a [i8],
}

impl<'a> BlockRun<'a> {
    /// No units (skipped by [`lanes_run`]).
    pub const EMPTY: Self = Self {
        rec: 0,
        end: 0,
        w: core::ptr::null(),
        px0: 0,
        adv: 0,
        mode: 0,
        g: 0,
        first: 0,
        count: 0,
        n: 0,
        rows: &[],
    };

    /// `count` rows of `n` weights from the start of `rows`, records from
    /// `units[first]` on; `None` if `n` exceeds [`LANE_UNITS`], the rows are short or
    /// the block (and the record after it, which the kernel reads ahead) does not
    /// lie in `units_len` records.
    pub fn new(
        rows: &'a [i8],
        n: usize,
        count: usize,
        first: usize,
        units_len: usize,
    ) -> Option<Self> {
        let rows = rows.get(..count.checked_mul(n)?)?;
        if n > LANE_UNITS || first.checked_add(count)? >= units_len {
            return None;
        }
        let g = n / 4;
        let rec = core::mem::size_of::<UnitRec>();
        let c = match g {
            0 | 1 => g,
            _ => 2 + (g & 1),
        };
        Some(Self {
            rec: rec * first,
            end: rec * (first + count) + 8,
            w: rows.as_ptr().wrapping_add(4 * g).wrapping_sub(4),
            px0: LANE_BYTES - 32 * n.div_ceil(4),
            adv: n + 4 * g,
            mode: 2 * c + usize::from(n & 3 != 0),
            g,
            first,
            count,
            n,
            rows,
        })
    }
}

/// Runs `b` for all [`LANES`] lanes against the input lanes `x`, with the records
/// `units` it was built for: `out[u, lane] = clamp(requant(bias[u] + Σ w·x), 0,
/// 32767)` for its units. Nothing for an empty block or one whose records `units`
/// does not hold. On the M4 one `asm!` block runs the whole block (the
/// [`dot4_lanes`] loop, requantisation and stores); elsewhere plain Rust gives the
/// same values from the same records.
#[inline(never)]
pub fn lanes_run(b: &BlockRun<'_>, units: &[UnitRec], x: &LaneBuf, out: &mut LaneBuf) {
    if b.count == 0 || b.first + b.count >= units.len() {
        return;
    }
    #[cfg(cardiotwin_dsp)]
    // SAFETY: `BlockRun::new` checked its rows (count ≥ 1 rows of n ≤ LANE_UNITS
    // weights; only their full groups are read) and the record offsets, which lie
    // in `units` (count + 1 records from `first`, checked above); every record's
    // output slot lies in a LaneBuf (`UnitRec`'s invariant); the ceil(n/4) input
    // groups from px0 end at x's end; its mode is below 8 (the TBB table's length).
    unsafe {
        lanes_run_asm(b, units.as_ptr(), &x.0, &mut out.0)
    };
    #[cfg(not(cardiotwin_dsp))]
    {
        let (n, g) = (b.n, b.g);
        let recs = units.get(b.first..b.first + b.count).unwrap_or(&[]);
        for (i, r) in recs.iter().enumerate() {
            let mut acc = [r.bias; LANES];
            let row = b.rows.get(i * n..i * n + 4 * g).unwrap_or(&[]);
            dot4_lanes_plain(row, 4 * g, &x.0, &mut acc, LANE_UNITS);
            if n & 3 != 0 {
                let t = r.tail.to_le_bytes();
                let word = [t[0] as i8, t[2] as i8, t[1] as i8, t[3] as i8];
                add_group(word, g, &x.0, &mut acc, LANE_UNITS);
            }
            let at = r.out as usize / 2;
            if let Some(dst) = out.0.get_mut(at..at + 4 * LANES - 3) {
                for (lane, &a) in acc.iter().enumerate() {
                    dst[4 * lane] = requant_split(a, r.mult, r.rc, r.s()).clamp(0, 32767) as i16;
                }
            }
        }
    }
}

/// # Safety
/// `b` as [`BlockRun::new`] built it, `units` holding its `count + 1` records, `x`
/// and `out` a [`LaneBuf`]'s values (the input and the output layer).
#[cfg(cardiotwin_dsp)]
#[inline(always)]
unsafe fn lanes_run_asm(b: &BlockRun<'_>, units: *const UnitRec, x: &[i16], out: &mut [i16]) {
    // SAFETY: see the function's contract; the asm keeps its 24-byte frame below
    // sp and restores sp before it ends.
    unsafe {
        core::arch::asm!(
            "ldm r0, {{r4, r5, r8, r9, r10, r11}}",
            "add r4, r4, r1",
            "add r5, r5, r1",
            "add r9, r9, r2",
            "mov lr, r8",
            // Frame: 0 out, 4 record, 8 end, 12 px0, 16 adv, 20 mode.
            "push {{r3, r4, r5, r9, r10, r11}}",
            "ldm r4!, {{r0, r8}}",
            "mov r2, r4",
            // One unit: r0 its bias, r8 its tail word, r2 its record's mult. The
            // block's row shape picks the entry (every unit of a block has the same).
            "1:",
            "mov r1, r0",
            "mov r10, r0",
            "mov r11, r0",
            "str r2, [sp, #4]",
            "ldr r12, [sp, #12]",
            "ldr r3, [sp, #20]",
            "tbb [pc, r3]",
            "0:",
            ".byte (5f - 0b) / 2",  // no full group, no tail
            ".byte (16f - 0b) / 2", // tail only
            ".byte (14f - 0b) / 2", // one group
            ".byte (13f - 0b) / 2", // tail, one group
            ".byte (12f - 0b) / 2", // an even number of groups
            ".byte (15f - 0b) / 2", // tail, an even number
            ".byte (11f - 0b) / 2", // an odd number ≥ 3
            ".byte (10f - 0b) / 2", // tail, an odd number ≥ 3
            "10:",
            lanes_tail!(),
            "11:",
            lanes_group!(),
            "12:",
            lanes_group!(),
            lanes_group!(),
            "tst r12, #{mask}",
            "bne 12b",
            "b 5f",
            "13:",
            lanes_tail!(),
            "14:",
            lanes_group!(),
            "b 5f",
            "15:",
            lanes_tail!(),
            "b 12b",
            "16:",
            lanes_tail!(),
            // Requantise the 4 lanes and store them: s = 32 − clz(rc).
            "5:",
            "ldr r2, [sp, #4]",
            "ldm r2!, {{r4, r5, r9}}",
            "ldr r3, [sp]",
            "add r9, r9, r3",
            "clz r8, r5",
            "rsb r8, r8, #32",
            "smmla r3, r0, r4, r5",
            "asr r3, r3, r8",
            "usat r3, #15, r3",
            "strh r3, [r9]",
            "smmla r3, r1, r4, r5",
            "asr r3, r3, r8",
            "usat r3, #15, r3",
            "strh r3, [r9, #8]",
            "smmla r3, r10, r4, r5",
            "asr r3, r3, r8",
            "usat r3, #15, r3",
            "strh r3, [r9, #16]",
            "smmla r3, r11, r4, r5",
            "asr r3, r3, r8",
            "usat r3, #15, r3",
            "strh r3, [r9, #24]",
            // The next unit's bias and tail (the record after the block's last
            // unit once more), and its row.
            "ldm r2!, {{r0, r8}}",
            "ldr r3, [sp, #16]",
            "add lr, lr, r3",
            "ldr r3, [sp, #8]",
            "cmp r2, r3",
            "bne 1b",
            "add sp, sp, #24",
            mask = const (LANE_BYTES - 1) & !31,
            inout("r0") b as *const BlockRun<'_> => _,
            inout("r1") units => _,
            inout("r2") x.as_ptr() => _,
            inout("r3") out.as_mut_ptr() => _,
            out("r4") _, out("r5") _, out("r8") _, out("r9") _, out("r10") _,
            out("r11") _, out("r12") _, out("lr") _,
        );
    }
}
