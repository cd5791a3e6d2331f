//! Every `asm!` block of the kernels, for the Cortex-M4's DSP extension (ARMv7E-M), in
//! one file so they can be audited together (the board support in `board.rs` keeps
//! its own): `SMLAD` (two 16×16 multiplies added to a 32-bit accumulator in one
//! instruction), `SXTB16` (bytes 0 and 2 sign-extended into two 16-bit lanes),
//! `SMMLA`/`SMMUL`/`USAT` requantisation, `LDM`/`STM` copies.
//!
//! Each function is the M4 body of a safe kernel in [`super::conv`],
//! [`super::conv_dsp`] or [`super::made`], which checks the lengths and alignments
//! its `# Safety` section names before calling it and runs the same operation in
//! plain Rust elsewhere.
//! Accumulators wrap like the instructions do; the loader proves no model overflows.
//! Compiled only where `build.rs` sets `cardiotwin_dsp`.

use super::made::{BlockRun, LANE_BYTES, LANES, UnitRec, tail_word};

/// The word-aligned part of [`copy_i16`](super::conv_dsp::copy_i16): 16 values per
/// `LDM`/`STM` pair, then 8, then words and a last halfword, all in line.
///
/// # Safety
/// `src` and `dst` hold `n` readable and writable values and are both word-aligned.
#[inline(always)]
pub(super) unsafe fn copy_i16_aligned(src: *const i16, dst: *mut i16, n: usize) {
    let chunks = n / 16;
    if chunks > 0 {
        // SAFETY: reads and writes 16·chunks ≤ n values of the two buffers,
        // both word-aligned.
        unsafe {
            core::arch::asm!(
                "2:",
                "ldm {s}!, {{r2, r3, r4, r5, r8, r9, r10, r11}}",
                "stm {d}!, {{r2, r3, r4, r5, r8, r9, r10, r11}}",
                "subs {c}, {c}, #1",
                "bne 2b",
                s = inout(reg) src => _,
                d = inout(reg) dst => _,
                c = inout(reg) chunks => _,
                out("r2") _, out("r3") _, out("r4") _, out("r5") _,
                out("r8") _, out("r9") _, out("r10") _, out("r11") _,
                options(nostack),
            );
        }
    }
    let mut done = 16 * chunks;
    if n - done >= 8 {
        // SAFETY: 8 more values of each buffer, still word-aligned.
        unsafe {
            core::arch::asm!(
                "ldm {s}, {{r2, r3, r4, r5}}",
                "stm {d}, {{r2, r3, r4, r5}}",
                s = in(reg) src.add(done),
                d = in(reg) dst.add(done),
                out("r2") _, out("r3") _, out("r4") _, out("r5") _,
                options(nostack),
            );
        }
        done += 8;
    }
    // The last < 8 values in line: a scalar loop here becomes a `memcpy`
    // call (~100 instructions for 4 values).
    let rem = n - done;
    // SAFETY: rem < 8 more values of each buffer from `done` (a multiple of 8:
    // word-aligned); words first, then one halfword if rem is odd.
    unsafe {
        let (mut s, mut d) = (src.add(done), dst.add(done));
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
}

/// [`widen_blocks`](super::conv_dsp::widen_blocks) on the M4: one `LDR`, two `SXTB16`,
/// two `PKH` and one `STRD` per block.
///
/// # Safety
/// `src` holds `4·blocks` readable bytes (plain `LDR`: any alignment); `dst` is
/// word-aligned with 4 writable values at each `16b`, `b < blocks`; `blocks ≥ 1`.
#[inline(always)]
pub(super) unsafe fn widen_blocks(src: *const i8, dst: *mut i16, blocks: usize) {
    // SAFETY: the caller's contract.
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
            s = inout(reg) src => _,
            d = inout(reg) dst => _,
            n = inout(reg) blocks => _,
            w = out(reg) _,
            a = out(reg) _,
            b = out(reg) _,
            options(nostack),
        );
    }
}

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

/// [`dot4_i16`](super::conv_dsp::dot4_i16) on the M4.
///
/// # Safety
/// As `dot4_i16` checks: `16·blocks` word-aligned weights at `pw`, the `4·blocks`
/// patch values at `px` ending at a [`PATCH_BUF_BYTES`](super::conv_dsp::PATCH_BUF_BYTES) boundary, `blocks ≥ 1`.
pub(super) unsafe fn dot4_asm(pw: *const i16, px: *const i16, blocks: usize, acc: &mut [i32; 4]) {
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

/// What [`conv_groups_asm`] copies onto its stack frame (word offsets fixed).
#[repr(C)]
pub(super) struct GroupParams {
    pub(super) w: *const i16,    // 0: the current group's weights
    pub(super) x: *const i16,    // 4: the patch (ends at a PATCH_BUF_BYTES boundary)
    pub(super) coef: *const i32, // 8: the current group's coefficients
    pub(super) out: *mut i16,    // 12: the current group's outputs
    pub(super) groups: usize,    // 16: groups left (≥ 1)
    pub(super) odd: usize,       // 20: blocks mod 2
    pub(super) rem: usize,       // 24: (blocks / 2) mod 3
}

/// # Safety
/// `p` as [`conv_groups`](super::conv_dsp::conv_groups) builds it: `groups ≥ 1` groups of `16·blocks` weights,
/// 16 coefficient words and 4 outputs each, the patch of `blocks ≥ 1` blocks ending
/// at a [`PATCH_BUF_BYTES`](super::conv_dsp::PATCH_BUF_BYTES) boundary, weights word-aligned.
pub(super) unsafe fn conv_groups_asm(p: &GroupParams) {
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

/// [`dot2_made`](super::made::dot2_made)'s full groups on the M4.
///
/// # Safety
/// `4·groups` readable weights at `pa` and `pb` (any alignment) and inputs at `px`
/// (word-aligned), `groups ≥ 1`.
pub(super) unsafe fn dot2_made_asm(
    pa: *const i8,
    pb: *const i8,
    px: *const i16,
    groups: usize,
) -> (i32, i32) {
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

/// [`dot_made`](super::made::dot_made)'s full groups on the M4.
///
/// # Safety
/// `4·groups` readable weights at `pw` (any alignment) and inputs at `px`
/// (word-aligned), `groups ≥ 1`.
pub(super) unsafe fn dot_made_asm(pw: *const i8, px: *const i16, groups: usize) -> i32 {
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
macro_rules! lanes_tail {
    () => {
        concat!(
            "sxtb16 r9, r8\n",
            "sxtb16 r8, r8, ror #8\n",
            lanes_smlad8!(),
        )
    };
}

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

/// [`dot4_lanes`](super::made::dot4_lanes) on the M4.
///
/// # Safety
/// `x` is a [`LaneBuf`]'s values; `n ≤ LANE_UNITS` and `n ≤ w.len()`.
#[inline(always)]
pub(super) unsafe fn dot4_lanes_asm(w: &[i8], n: usize, x: &[i16], acc: &mut [i32; LANES]) {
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

/// [`lanes_run`](super::made::lanes_run) on the M4.
///
/// # Safety
/// `b` as [`BlockRun::new`] built it, `units` holding its `count + 1` records, `x`
/// and `out` a [`LaneBuf`]'s values (the input and the output layer).
#[inline(always)]
pub(super) unsafe fn lanes_run_asm(
    b: &BlockRun<'_>,
    units: *const UnitRec,
    x: &[i16],
    out: &mut [i16],
) {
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

/// [`conv_k3c1_pair`](super::conv::conv_k3c1_pair) on the M4: 2 rows of a channel in
/// 17 instructions (`SMLAD`, `SMLATB`/`SMLATT`, `SMMUL`, `USAT … ASR #1`). `x` is
/// `[xa0 | xa1 << 16, xb0 | xb1 << 16, xa2 | xb2 << 16]`; row b's outputs are `off`
/// bytes after row a's.
///
/// # Safety
/// `pk` holds `4·co` readable words (co ≥ 1); `ya` and `ya + off` bytes each hold `co`
/// writable values.
#[inline(always)]
pub(super) unsafe fn conv_k3c1_pair(
    pk: *const i32,
    co: usize,
    x: [u32; 3],
    ya: *mut i16,
    off: usize,
) {
    let [xa01, xb01, x2] = x;
    // SAFETY: the caller's contract.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldm r12!, {{r2, r3, r4, r5}}",
            "smlad r8, r2, r1, r4",
            "smlad r4, r2, r0, r4",
            "smlatb r4, r3, r9, r4",
            "smlatt r8, r3, r9, r8",
            "smmul r4, r4, r5",
            "smmul r8, r8, r5",
            "asr r4, r4, r3",
            "asr r8, r8, r3",
            "add r4, r4, #1",
            "add r8, r8, #1",
            "usat r4, #15, r4, asr #1",
            "usat r8, #15, r8, asr #1",
            "strh r8, [r10, r11]",
            "strh r4, [r10], #2",
            "subs lr, lr, #1",
            "bne 2b",
            in("r0") xa01,
            in("r1") xb01,
            in("r9") x2,
            inout("r10") ya => _,
            in("r11") off,
            inout("r12") pk => _,
            inout("lr") co => _,
            out("r2") _, out("r3") _, out("r4") _, out("r5") _, out("r8") _,
            options(nostack),
        );
    }
}
