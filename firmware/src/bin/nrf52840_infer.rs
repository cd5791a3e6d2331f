//! nRF52840 inference demo (plain cortex-m-rt, no semihosting): runs the same
//! pipeline as `qemu-infer` on the built-in demo record and leaves the summaries and
//! the DWT cycle counts in `RESULT` for a debugger (`probe-rs`) to read; then sleeps.
#![no_std]
#![no_main]

use cardiotwin_firmware::demo_infer::{self, MAX_DIM, SAMPLES, SEED};
use cardiotwin_firmware::verdict::Verdict;
use cardiotwin_firmware::{Model, Scratch, Summary, demo, load_into, summarize};
use core::mem::MaybeUninit;
use cortex_m::peripheral::DWT;
use cortex_m_rt::entry;

static MODEL: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.ctm"));

static mut SCRATCH: Scratch = Scratch::new();
/// The loaded model (decoded in place: not on the stack). The preprocessing stream
/// and the samples live in the scratch's CNN arena (`Scratch::stream`,
/// `Model::sample_in_scratch`).
static mut MODEL_SLOT: MaybeUninit<Model<'static>> = MaybeUninit::uninit();

/// What the run left for the debugger: status (0 running, 1 ok, 2 error), cycles,
/// parity digest, the out-of-distribution verdict, summaries.
#[repr(C)]
pub struct Result {
    /// 0 running, 1 done, 2 failed.
    pub status: u32,
    /// Core cycles of the whole inference (DWT CYCCNT).
    pub cycles: u32,
    /// Parity digest of the samples (as `qemu-infer` prints it).
    pub digest: u64,
    /// 1 when the verdict is suspect (a signal-quality check, the heart-rate agreement
    /// or the embedding guard fired), else 0.
    pub suspect: u32,
    /// Each input's failed signal-quality checks (`quality::Flags`, model order).
    pub quality_flags: [u8; 4],
    /// The embedding guard's distance (NaN: the model has no guard).
    pub guard_distance: f32,
    /// Per-biomarker summaries.
    pub summaries: [Summary; MAX_DIM],
}

#[unsafe(no_mangle)]
static mut RESULT: Result = Result {
    status: 0,
    cycles: 0,
    digest: 0,
    suspect: 0,
    quality_flags: [0; 4],
    guard_distance: f32::NAN,
    summaries: [Summary {
        mean: 0.0,
        median: 0.0,
        q05: 0.0,
        q95: 0.0,
        mode: 0.0,
    }; MAX_DIM],
};

fn run(result: &mut Result) -> Option<()> {
    // SAFETY: the only references to these statics, taken once here.
    let scratch = unsafe { (&raw mut SCRATCH).as_mut()? };
    // SAFETY: as above.
    let slot = unsafe { (&raw mut MODEL_SLOT).as_mut()? };
    let model = load_into(MODEL, slot).ok()?;
    let d = model.dim();
    let mut verdict = Verdict::new();
    for (i, &kind) in model.signals().iter().enumerate() {
        let stream = scratch.stream();
        stream
            .configure_conditioned(
                demo::RATE_HZ,
                &model.signal_config(i),
                &model.conditioning(i),
                0,
            )
            .ok()?;
        let mut done = false;
        for k in 0..demo::SAMPLES {
            if stream.push(demo::sample(kind, k)).ok()?.is_some() {
                done = true;
                break;
            }
        }
        if !done {
            return None;
        }
        let q = verdict.check_window(i, kind, stream.window()?)?;
        *result.quality_flags.get_mut(i)? = q.flags.0;
        model.embed_stream(i, scratch).ok()?;
    }
    model.finish_embed(scratch).ok()?;
    let distance = model.context_distance(scratch).ok()?;
    verdict.set_guard(distance, model.guard().map(|g| g.threshold));
    result.guard_distance = distance.unwrap_or(f32::NAN);
    result.suspect = u32::from(verdict.suspect());
    let (th, log_q) = model.sample_in_scratch(SAMPLES, SEED, scratch).ok()?;
    let sums = summarize(th, log_q, SAMPLES, d).ok()?;
    for (dst, s) in result.summaries.iter_mut().zip(sums.iter()) {
        *dst = *s;
    }
    result.digest = demo_infer::digest(th, log_q);
    Some(())
}

#[entry]
fn main() -> ! {
    let mut cp = match cortex_m::Peripherals::take() {
        Some(p) => p,
        None => loop {
            cortex_m::asm::wfi();
        },
    };
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();
    // SAFETY: the only reference to RESULT.
    if let Some(result) = unsafe { (&raw mut RESULT).as_mut() } {
        let t0 = DWT::cycle_count();
        let ok = run(result).is_some();
        result.cycles = DWT::cycle_count().wrapping_sub(t0);
        result.status = if ok { 1 } else { 2 };
    }
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {
        cortex_m::asm::bkpt();
    }
}
