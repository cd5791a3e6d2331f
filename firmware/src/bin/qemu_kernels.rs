//! QEMU kernel check: the portable and DSP (`SMLAD`) kernels on seeded random
//! shapes must agree exactly (the MADE lane blocks against a plain reference for
//! every row length); measures conv MACs per guest instruction on a
//! device-sized layer (40→40, k3, s2, 511 rows) for both paths, and one-pass vs
//! naive MAF sampling on the embedded model (bits compared too). Prints one JSON
//! line; exits 1 on any mismatch.
#![no_std]
#![no_main]

use cardiotwin_firmware::board::{self, InstructionCounter};
use cardiotwin_firmware::embed::conv_layer;
use cardiotwin_firmware::flow::Sampler;
use cardiotwin_firmware::format::{Conv, Requant};
use cardiotwin_firmware::kernels::Path;
use cardiotwin_firmware::kernels::conv_dsp::PatchBuf;
use cardiotwin_firmware::kernels::made::{
    BlockRun, LANE_UNITS, LANES, LaneBuf, UnitRec, dot_made, dot_made_plain, lane_index, lanes_run,
};
use cardiotwin_firmware::kernels::requant::requant_fast;
use cardiotwin_firmware::le::Le;
use cardiotwin_firmware::rng::Rng;
use cardiotwin_firmware::{Scratch, demo, load};
use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;

static MODEL: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.ctm"));

const MAXW: usize = 64 * 64 * 3;
const MAXL: usize = 20 * 1024;
static mut W: [u8; MAXW] = [0; MAXW];
static mut B: [u8; 64 * 4] = [0; 64 * 4];
static mut M: [u8; 64 * 4] = [0; 64 * 4];
static mut S: [u8; 64] = [0; 64];
static mut X: [i16; MAXL] = [0; MAXL];
static mut OUT_P: [i16; 24 * 1024] = [0; 24 * 1024];
static mut OUT_D: [i16; 24 * 1024] = [0; 24 * 1024];
static mut W16: cardiotwin_firmware::embed::A8<[i16; 5 * 1024]> =
    cardiotwin_firmware::embed::A8([0; 5 * 1024]);
static mut P16: PatchBuf = PatchBuf::new();
static mut SCRATCH: Scratch = Scratch::new();
static mut LX: LaneBuf = LaneBuf([0; LANE_UNITS * LANES]);
static mut LO: LaneBuf = LaneBuf([0; LANE_UNITS * LANES]);
static mut SAMP: [f32; 8 * 16] = [0.0; 8 * 16];
static mut SAMP2: [f32; 8 * 16] = [0.0; 8 * 16];

/// A static's only mutable reference.
///
/// # Safety
/// Called once per static, before anything else touches it.
unsafe fn st<T>(p: *mut T) -> &'static mut T {
    // SAFETY: see the function's contract.
    unsafe { &mut *p }
}

struct Bufs {
    w: &'static mut [u8; MAXW],
    b: &'static mut [u8; 256],
    m: &'static mut [u8; 256],
    s: &'static mut [u8; 64],
    x: &'static mut [i16; MAXL],
    op: &'static mut [i16; 24 * 1024],
    od: &'static mut [i16; 24 * 1024],
    w16: &'static mut [i16; 5 * 1024],
    p16: &'static mut PatchBuf,
}

/// One layer's figures as a JSON member: name, MACs, portable and DSP instructions.
struct Row(&'static str, u64, u64, u64);

impl core::fmt::Display for Row {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let Row(name, macs, p, d) = *self;
        write!(
            f,
            "\"{name}\":{{\"macs\":{macs},\"portable_instructions\":{p},\"dsp_instructions\":{d},\"dsp_macs_per_kilo_instruction\":{}}}",
            macs * 1000 / d.max(1)
        )
    }
}

/// Runs one random layer on both paths; returns (MACs, portable instr, dsp instr, equal).
fn layer(
    bf: &mut Bufs,
    rng: &mut Rng,
    ci: usize,
    co: usize,
    stride: usize,
    len: usize,
    c: &InstructionCounter,
) -> (u64, u64, u64, bool) {
    let k = 3usize;
    let n_w = co * k * ci;
    for v in bf.w.iter_mut().take(n_w) {
        *v = (rng.next_u32() % 255) as u8;
    }
    for o in 0..co {
        let bias = (rng.next_u32() % 20001) as i32 - 10000;
        bf.b[4 * o..4 * o + 4].copy_from_slice(&bias.to_le_bytes());
        let mult = (1i32 << 30) + (rng.next_u32() >> 2) as i32;
        bf.m[4 * o..4 * o + 4].copy_from_slice(&mult.to_le_bytes());
        bf.s[o] = 40 + (rng.next_u32() % 4) as u8;
    }
    for v in bf.x.iter_mut().take(len * ci) {
        *v = (rng.next_u32() % 32768) as i16;
    }
    let conv = Conv {
        c_in: ci as u16,
        c_out: co as u16,
        kernel: k as u8,
        stride: stride as u8,
        weight: Le::new(&bf.w[..n_w]),
        bias: Le::new(&bf.b[..4 * co]),
        requant: Requant {
            mult: Le::new(&bf.m[..4 * co]),
            shift: Le::new(&bf.s[..co]),
        },
    };
    let input = &bf.x[..len * ci];
    let (np, ip) =
        c.measure(|| conv_layer(&conv, input, len, Path::Portable, bf.w16, bf.p16, bf.op));
    let (nd, id) = c.measure(|| conv_layer(&conv, input, len, Path::Dsp, bf.w16, bf.p16, bf.od));
    let nl = np.unwrap_or(0);
    let eq = np.is_some() && np == nd && bf.op[..nl * co] == bf.od[..nl * co];
    ((nl * co * ci * k) as u64, ip, id, eq)
}

#[entry]
fn main() -> ! {
    let Some(p) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = InstructionCounter::start(p.SYST);
    // SAFETY: the only references to these statics, taken once here.
    let mut bf = unsafe {
        Bufs {
            w: st(&raw mut W),
            b: st(&raw mut B),
            m: st(&raw mut M),
            s: st(&raw mut S),
            x: st(&raw mut X),
            op: st(&raw mut OUT_P),
            od: st(&raw mut OUT_D),
            w16: &mut st(&raw mut W16).0,
            p16: st(&raw mut P16),
        }
    };
    let mut rng = Rng::new(2024);
    let mut ok = true;
    let mut cases = 0u32;
    // Random shapes: identity only.
    for _ in 0..24 {
        let ci = 1 + (rng.next_u32() % 40) as usize;
        let co = 1 + (rng.next_u32() % 40) as usize;
        let st = 1 + (rng.next_u32() % 2) as usize;
        let len = 3 + (rng.next_u32() % 60) as usize;
        let (_, _, _, eq) = layer(&mut bf, &mut rng, ci, co, st, len, &counter);
        ok &= eq;
        cases += 1;
    }
    // MADE dot products of every length up to 70.
    let mut xs = cardiotwin_firmware::embed::A8([0i16; 72]);
    let mut ws = [0i8; 72];
    for n in 0..=70usize {
        for v in xs.0.iter_mut() {
            *v = (rng.next_u32() % 65535) as i32 as i16;
        }
        for v in ws.iter_mut() {
            *v = (rng.next_u32() % 255) as u8 as i8;
        }
        ok &= dot_made(&ws, &xs.0, n) == dot_made_plain(&ws, &xs.0, n);
        cases += 1;
    }
    // MADE degree blocks on the lanes (`lanes_run`, the one-pass sampler's kernel):
    // every row length up to LANE_UNITS (all tail and group-count shapes), 1–3 units
    // at random slots, against `dot_made_plain` per lane and `requant_fast`.
    // SAFETY: the only references to these statics.
    let (lx, lo) = unsafe { (st(&raw mut LX), st(&raw mut LO)) };
    for n in 0..=LANE_UNITS {
        let count = 1 + n % 3;
        let u0 = rng.next_u32() as usize % (LANE_UNITS - count + 1);
        for v in lx.0.iter_mut() {
            *v = ((rng.next_u32() % 65535) as i32 - 32767) as i16;
        }
        let mut w = [0i8; 3 * LANE_UNITS];
        for v in w.iter_mut() {
            *v = (rng.next_u32() % 255) as u8 as i8;
        }
        let w = &w[..count * n];
        let mut recs = [UnitRec::ZERO; 4];
        let mut rq = [(0i32, 0i32, 0u8); 3];
        for (i, (r, q)) in recs.iter_mut().zip(rq.iter_mut()).take(count).enumerate() {
            let bias = (rng.next_u32() % 20001) as i32 - 10000;
            let mult = (1i32 << 30) + (rng.next_u32() >> 2) as i32;
            let shift = 36 + (rng.next_u32() % 16) as u8;
            *r = UnitRec::new(u0 + i, bias, &w[i * n..(i + 1) * n], n, mult, shift);
            *q = (bias, mult, shift);
        }
        let Some(b) = BlockRun::new(w, n, count, 0, recs.len()) else {
            ok = false;
            continue;
        };
        lo.0.fill(0);
        lanes_run(&b, &recs, lx, lo);
        for (i, &(bias, mult, shift)) in rq.iter().enumerate().take(count) {
            for lane in 0..LANES {
                let mut xs = [0i16; LANE_UNITS];
                for (j, v) in xs.iter_mut().enumerate() {
                    *v = lx.0[lane_index(LANE_UNITS, j, lane)];
                }
                let acc = bias.wrapping_add(dot_made_plain(&w[i * n..(i + 1) * n], &xs, n));
                let want = requant_fast(acc, mult, shift).clamp(0, 32767) as i16;
                ok &= lo.0[lane_index(LANE_UNITS, u0 + i, lane)] == want;
            }
        }
        // Nothing outside the block's slots.
        for u in (0..LANE_UNITS).filter(|u| !(u0..u0 + count).contains(u)) {
            for lane in 0..LANES {
                ok &= lo.0[lane_index(LANE_UNITS, u, lane)] == 0;
            }
        }
        cases += 1;
    }
    // Device-sized layers (the device CNN's shapes and lengths): MACs per instruction.
    let (m2, p2, d2, e2) = layer(&mut bf, &mut rng, 40, 40, 2, 511, &counter);
    let (m4, p4, d4, e4) = layer(&mut bf, &mut rng, 40, 20, 1, 42, &counter);
    let (m3, p3, d3, e3) = layer(&mut bf, &mut rng, 20, 10, 1, 40, &counter);
    // The first convolution's shape (c_in = 1: the two-row kernel, an odd row count).
    let (m1, p1, d1, e1) = layer(&mut bf, &mut rng, 1, 40, 2, 1024, &counter);
    ok &= e2 && e4 && e3 && e1;
    // One-pass vs naive sampling on the embedded model.
    let (mut one, mut naive, mut same) = (0u64, 0u64, false);
    if let Ok(model) = load(MODEL) {
        // SAFETY: the only references to these statics.
        let (scratch, a, b) =
            unsafe { (st(&raw mut SCRATCH), st(&raw mut SAMP), st(&raw mut SAMP2)) };
        let d = model.dim().min(16);
        let n = 4usize;
        let mut lq = [0.0f32; 4];
        let mut lq2 = [0.0f32; 4];
        // The demo record, streamed and embedded as the inference demo does (an
        // observation inside the model's bounds, so both samplers draw).
        let mut embedded = true;
        for (i, &kind) in model.signals().iter().enumerate() {
            let stream = scratch.stream();
            let ready = stream
                .configure_conditioned(
                    demo::RATE_HZ,
                    &model.signal_config(i),
                    &model.conditioning(i),
                    0,
                )
                .is_ok()
                && (0..demo::SAMPLES)
                    .any(|k| matches!(stream.push(demo::sample(kind, k)), Ok(Some(_))));
            embedded &= ready && model.embed_stream(i, scratch).is_ok();
        }
        if embedded && model.finish_embed(scratch).is_ok() {
            let (r1, i1) = counter.measure(|| {
                model.sample_with(n, 7, Sampler::OnePass, scratch, &mut a[..n * d], &mut lq)
            });
            let (r2, i2) = counter.measure(|| {
                model.sample_with(n, 7, Sampler::Naive, scratch, &mut b[..n * d], &mut lq2)
            });
            one = i1 / n as u64;
            naive = i2 / n as u64;
            same = r1.is_ok()
                && r2.is_ok()
                && a[..n * d]
                    .iter()
                    .zip(&b[..n * d])
                    .all(|(x, y)| x.to_bits() == y.to_bits())
                && lq.iter().zip(&lq2).all(|(x, y)| x.to_bits() == y.to_bits());
        }
    }
    ok &= same;
    hprintln!(
        "{{\"kernels\":\"portable vs dsp\",\"cases\":{},\"identical\":{},{},{},{},{},\"sampling\":{{\"one_pass_instructions_per_sample\":{},\"naive_instructions_per_sample\":{},\"bit_identical\":{}}}}}",
        cases,
        ok,
        Row("conv_40x40_s2", m2, p2, d2),
        Row("conv_40x20_s1", m4, p4, d4),
        Row("conv_20x10_s1", m3, p3, d3),
        Row("conv_1x40_s2", m1, p1, d1),
        one,
        naive,
        same
    );
    board::exit(ok)
}
