//! QEMU inference demo: loads the embedded `.ctm` model, preprocesses the built-in
//! demo record for each model input in streaming form, runs the CNNs (int8 weights,
//! int16 activations), draws 256 posterior samples with the one-pass MAF sampler and
//! summarises them; prints one JSON line with the summaries, the parity digest of the
//! sample bits and the guest instructions of each stage.
#![no_std]
#![no_main]

use cardiotwin_firmware::board::{self, InstructionCounter};
use cardiotwin_firmware::demo_infer::{self, MAX_DIM, SAMPLES, SEED};
use cardiotwin_firmware::verdict::Verdict;
use cardiotwin_firmware::{InferError, Model, Scratch, demo, load_into, summarize};
use cardiotwin_shared::PreprocessError;
use core::mem::MaybeUninit;
use cortex_m_rt::entry;
use cortex_m_semihosting::{hprint, hprintln};

static MODEL: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.ctm"));
const MODEL_NAME: &str = env!("CARDIOTWIN_MODEL_NAME");

static mut SCRATCH: Scratch = Scratch::new();
/// The loaded model (decoded in place: not on the stack). The preprocessing stream
/// and the samples live in the scratch's CNN arena (`Scratch::stream`,
/// `Model::sample_in_scratch`).
static mut MODEL_SLOT: MaybeUninit<Model<'static>> = MaybeUninit::uninit();

enum Failure {
    Pre(PreprocessError),
    Infer(InferError),
    Missing(&'static str),
}

/// Prints `,"key":value` with four decimals (`null` when not finite).
fn print_field(key: &str, v: f32) {
    match demo_infer::fixed4(v) {
        Some((neg, i, f)) => hprint!(",\"{}\":{}{}.{:04}", key, if neg { "-" } else { "" }, i, f),
        None => hprint!(",\"{}\":null", key),
    }
}

fn fail(what: &str, e: Failure) -> ! {
    match e {
        Failure::Pre(e) => hprintln!("{{\"error\":\"{}: {}\"}}", what, e),
        Failure::Infer(e) => hprintln!("{{\"error\":\"{}: {}\"}}", what, e),
        Failure::Missing(e) => hprintln!("{{\"error\":\"{}: {}\"}}", what, e),
    }
    board::exit(false)
}

#[entry]
fn main() -> ! {
    let Some(p) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = InstructionCounter::start(p.SYST);
    // SAFETY: the only references to these statics, taken once here.
    let (Some(scratch), Some(slot)) = (unsafe { (&raw mut SCRATCH).as_mut() }, unsafe {
        (&raw mut MODEL_SLOT).as_mut()
    }) else {
        board::exit(false)
    };
    // Peak stack per stage: the watermark is read, then the stack repainted.
    let mut peaks = [0u32; 5];
    peaks[0] = board::stack_peak_bytes();
    board::repaint_stack();
    // (not through `measure`: that would keep a second copy of the model on the stack)
    let t0 = counter.instructions();
    let model = match load_into(MODEL, slot) {
        Ok(m) => m,
        Err(e) => {
            hprintln!(
                "{{\"error\":\"model {} does not load: {}\"}}",
                MODEL_NAME,
                e
            );
            board::exit(false)
        }
    };
    let i_load = counter.instructions() - t0;
    peaks[1] = peaks[1].max(board::stack_peak_bytes());
    board::repaint_stack();
    let d = model.dim();
    if d > MAX_DIM {
        hprintln!(
            "{{\"error\":\"model has {} biomarkers; the board holds {}\"}}",
            d,
            MAX_DIM
        );
        board::exit(false)
    }
    let (mut i_pre, mut i_cnn, mut i_quality, mut saturated) = (0u64, 0u64, 0u64, 0u32);
    let mut verdict = Verdict::new();
    for (i, &kind) in model.signals().iter().enumerate() {
        let (cfg, cond) = (model.signal_config(i), model.conditioning(i));
        let (r, n) = counter.measure(|| -> Result<(), PreprocessError> {
            let stream = scratch.stream();
            stream.configure_conditioned(demo::RATE_HZ, &cfg, &cond, 0)?;
            for k in 0..demo::SAMPLES {
                if stream.push(demo::sample(kind, k))?.is_some() {
                    return Ok(());
                }
            }
            Err(PreprocessError::TooShort {
                needed: stream.received() + 1,
                got: demo::SAMPLES as u64,
            })
        });
        i_pre += n;
        if let Err(e) = r {
            fail(kind.name(), Failure::Pre(e));
        }
        // The window's signal quality, before the CNN takes the arena over.
        let (q, n) = counter.measure(|| {
            let w = scratch.stream().window();
            w.and_then(|w| verdict.check_window(i, kind, w))
        });
        i_quality += n;
        if q.is_none() {
            fail(kind.name(), Failure::Missing("no finished window to check"));
        }
        let (r, n) = counter.measure(|| model.embed_stream(i, scratch));
        i_cnn += n;
        match r {
            Ok(s) => saturated += s,
            Err(e) => fail(kind.name(), Failure::Infer(e)),
        }
    }
    peaks[2] = peaks[2].max(board::stack_peak_bytes());
    board::repaint_stack();
    let (r, n) = counter.measure(|| model.finish_embed(scratch));
    i_cnn += n;
    if let Err(e) = r {
        fail("context", Failure::Infer(e));
    }
    // The out-of-distribution guard on the context (counted with the CNN stage).
    let (r, n) = counter.measure(|| model.context_distance(scratch));
    i_cnn += n;
    let distance = match r {
        Ok(d) => d,
        Err(e) => fail("guard", Failure::Infer(e)),
    };
    verdict.set_guard(distance, model.guard().map(|g| g.threshold));
    peaks[2] = peaks[2].max(board::stack_peak_bytes());
    board::repaint_stack();
    let (r, i_flow) = counter.measure(|| model.sample_in_scratch(SAMPLES, SEED, scratch));
    let (th, log_q) = match r {
        Ok(s) => s,
        Err(e) => fail("sampling", Failure::Infer(e)),
    };
    peaks[3] = peaks[3].max(board::stack_peak_bytes());
    board::repaint_stack();
    let (sums, i_sum) = counter.measure(|| summarize(th, log_q, SAMPLES, d));
    let sums = match sums {
        Ok(s) => s,
        Err(e) => fail("summaries", Failure::Infer(e)),
    };
    peaks[4] = peaks[4].max(board::stack_peak_bytes());
    board::repaint_stack();
    let digest = demo_infer::digest(th, log_q);
    // The samples borrow the scratch until here.
    let drawn = scratch.drawn();
    let crc = MODEL
        .get(10..14)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .unwrap_or(0);
    hprint!(
        "{{\"board\":\"mps2-an386\",\"model\":\"{}\",\"model_bytes\":{},\"model_crc\":\"{:08x}\",\"samples\":{},\"drawn\":{},\"seed\":{},\"dim\":{},\"saturated_inputs\":{},\"digest\":\"{:016x}\",",
        MODEL_NAME,
        MODEL.len(),
        crc,
        SAMPLES,
        drawn,
        SEED,
        d,
        saturated,
        digest
    );
    match (distance, model.guard()) {
        (Some(v), Some(g)) => {
            hprint!("\"guard\":{{\"outside\":{}", v > g.threshold);
            for (key, x) in [("distance", v), ("threshold", g.threshold)] {
                print_field(key, x);
            }
            hprint!("{}", "},");
        }
        _ => hprint!("\"guard\":null,"),
    }
    hprint!("\"quality\":[");
    for (i, &kind) in model.signals().iter().enumerate() {
        let Some(q) = verdict.quality(i) else {
            continue;
        };
        hprint!(
            "{}{{\"signal\":\"{}\",\"flags\":{}",
            if i == 0 { "" } else { "," },
            kind.name(),
            q.flags.0
        );
        for (key, x) in [
            ("hr_bpm", q.hr_bpm),
            ("periodicity", q.periodicity),
            ("snr_db", q.snr_db),
        ] {
            print_field(key, x);
        }
        hprint!("{}", "}");
    }
    hprint!(
        "],\"hr_agreement\":{},\"verdict\":\"{}\",",
        verdict.hr_agreement(),
        if verdict.suspect() { "suspect" } else { "ok" }
    );
    hprint!("\"summaries\":[");
    for (j, s) in sums.iter().enumerate() {
        let (name, unit) = model.biomarker(j);
        hprint!(
            "{}{{\"name\":\"{}\",\"unit\":\"{}\"",
            if j == 0 { "" } else { "," },
            name,
            unit
        );
        for (key, v) in [
            ("mean", s.mean),
            ("median", s.median),
            ("q05", s.q05),
            ("q95", s.q95),
            ("mode", s.mode),
        ] {
            print_field(key, v);
        }
        hprint!("{}", "}");
    }
    let total = i_pre + i_quality + i_cnn + i_flow + i_sum;
    hprintln!(
        "],\"instructions\":{{\"load\":{},\"preprocess\":{},\"quality\":{},\"cnn\":{},\"flow\":{},\"summaries\":{},\"total\":{}}},\"stack_peak_bytes\":{},\"stack_peak_by_stage\":{{\"start\":{},\"load\":{},\"embed\":{},\"flow\":{},\"summaries\":{}}},\"stack_reserved_bytes\":{}}}",
        i_load,
        i_pre,
        i_quality,
        i_cnn,
        i_flow,
        i_sum,
        total,
        peaks
            .iter()
            .fold(board::stack_peak_bytes(), |a, &b| a.max(b)),
        peaks[0],
        peaks[1],
        peaks[2],
        peaks[3],
        peaks[4],
        board::stack_reserved_bytes()
    );
    board::exit(true)
}
