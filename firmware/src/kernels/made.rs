//! The MADE layers' dot products: one int8 row (or two) against int16 inputs in the
//! reordered group layout, and the batched sampler's [`LANES`] draws at once — a row
//! against all lanes ([`dot4_lanes`]) and a whole degree block of hidden units with
//! its requantisation ([`lanes_run`]). On the Cortex-M4 each runs its `asm!` body in
//! [`super::m4`] (`SXTB16` unpacks a word of weights into two 16-bit lanes for
//! `SMLAD`); elsewhere plain Rust gives the same sums from the same layouts.
//!
//! Accumulators wrap like the instructions do; the loader proves no model overflows.

#[cfg(cardiotwin_dsp)]
use super::m4;
use super::requant::FAST_MIN_SHIFT;
#[cfg(not(cardiotwin_dsp))]
use super::requant::requant_split;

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
                unsafe { m4::dot2_made_asm(wa.as_ptr(), wb.as_ptr(), x.as_ptr(), groups) };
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
            let mut acc = unsafe { m4::dot_made_asm(w.as_ptr(), x.as_ptr(), groups) };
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

/// Reorders a natural int8 row into the [`dot_made`] layout.
pub fn reorder_made_row(row: &mut [i8]) {
    for g in row.chunks_exact_mut(4) {
        g.swap(1, 2);
    }
}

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
pub(super) fn tail_word(w: &[i8], n: usize) -> u32 {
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
        m4::dot4_lanes_asm(w, n, &x.0, acc)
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
            m4::dot4_lanes_asm(w, n, &x.0, acc)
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
        m4::lanes_run_asm(b, units.as_ptr(), &x.0, &mut out.0)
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
