//! QEMU demo: runs the shared preprocessing, in streaming form as a wearable would, on
//! the built-in 250 Hz demo record (APW, PPG, BCG), and prints one JSON line with the
//! window digests and the guest instructions each stage took.
#![no_std]
#![no_main]

use cardiotwin_firmware::board::{self, InstructionCounter};
use cardiotwin_firmware::demo;
use cardiotwin_shared::digest::{digest_f32, digest_i8};
use cardiotwin_shared::{PreprocessError, SignalKind, Stream, WINDOW_LEN};
use cortex_m_rt::entry;
use cortex_m_semihosting::{hprint, hprintln};

static mut STREAM: Stream<WINDOW_LEN> = Stream::idle();

struct ChannelResult {
    init_instructions: u64,
    stream_instructions: u64,
    digest_f32: u64,
    digest_i8: u64,
    saturated: u32,
}

fn run_channel(
    kind: SignalKind,
    s: &mut Stream<WINDOW_LEN>,
    counter: &InstructionCounter,
) -> Result<ChannelResult, PreprocessError> {
    let (cfg, quant) = demo::config(kind)?;
    let (configured, init_instructions) = counter.measure(|| s.configure(demo::RATE_HZ, &cfg, 0));
    configured?;
    let mut q = [0i8; WINDOW_LEN];
    let (result, stream_instructions) = counter.measure(|| {
        for i in 0..demo::SAMPLES {
            if s.push(demo::sample(kind, i))?.is_some()
                && let Some(w) = s.window()
            {
                let r = quant.quantize(w, &mut q);
                return Ok((digest_f32(w), digest_i8(&q), r.saturated));
            }
        }
        Err(PreprocessError::TooShort {
            needed: s.received() + 1,
            got: demo::SAMPLES as u64,
        })
    });
    let (digest_f32, digest_i8, saturated) = result?;
    Ok(ChannelResult {
        init_instructions,
        stream_instructions,
        digest_f32,
        digest_i8,
        saturated,
    })
}

#[entry]
fn main() -> ! {
    let Some(p) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = InstructionCounter::start(p.SYST);
    let loop_iterations = 100_000u32;
    let counted = board::calibrate(&counter, loop_iterations);
    // SAFETY: the only reference to STREAM, taken once before anything else runs.
    let Some(slot) = (unsafe { (&raw mut STREAM).as_mut() }) else {
        board::exit(false)
    };
    hprint!(
        "{{\"board\":\"mps2-an386\",\"record\":\"demo_250hz\",\"rate_hz\":{},\"window\":{},\"calibration\":{{\"loop_instructions\":{},\"counted\":{}}},\"signals\":[",
        demo::RATE_HZ,
        WINDOW_LEN,
        2 * u64::from(loop_iterations),
        counted
    );
    let mut total = 0u64;
    let mut ok = true;
    for (n, kind) in SignalKind::ALL.into_iter().enumerate() {
        let sep = if n == 0 { "" } else { "," };
        match run_channel(kind, slot, &counter) {
            Ok(r) => {
                total += r.init_instructions + r.stream_instructions;
                hprint!(
                    "{sep}{{\"signal\":\"{}\",\"init_instructions\":{},\"stream_instructions\":{},\"digest_f32\":\"{:016x}\",\"digest_i8\":\"{:016x}\",\"saturated\":{}}}",
                    kind.name(),
                    r.init_instructions,
                    r.stream_instructions,
                    r.digest_f32,
                    r.digest_i8,
                    r.saturated
                );
            }
            Err(e) => {
                ok = false;
                hprint!(
                    "{sep}{{\"signal\":\"{}\",\"error\":\"{}\"}}",
                    kind.name(),
                    e
                );
            }
        }
    }
    hprintln!(
        "],\"instructions_total\":{},\"stack_peak_bytes\":{},\"stack_reserved_bytes\":{}}}",
        total,
        board::stack_peak_bytes(),
        board::stack_reserved_bytes()
    );
    board::exit(ok)
}
