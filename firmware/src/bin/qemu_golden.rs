//! QEMU golden-vector runner: reads the golden file from the host through semihosting
//! (path from the semihosting command line, default `shared/golden/preprocess.ctgv`),
//! runs every case with the shared crate on the Cortex-M4F, prints one line per case
//! and a JSON summary, and exits 0 only if every case matches the host's digests.
#![no_std]
#![no_main]

use cardiotwin_firmware::board::{self, HostFile};
use cardiotwin_shared::golden::{self, ByteSource};
use cardiotwin_shared::{PreprocessError, Stream, WINDOW_LEN};
use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;

const DEFAULT_PATH: &str = "shared/golden/preprocess.ctgv";
/// Largest case: 2000 Hz for ~8.3 s.
const MAX_RAW: usize = 20_000;

static mut RAW: [f32; MAX_RAW] = [0.0; MAX_RAW];
static mut BYTES: [u8; 4096] = [0; 4096];
static mut STREAM: Stream<WINDOW_LEN> = Stream::idle();

struct Source(HostFile);

impl ByteSource for Source {
    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), PreprocessError> {
        self.0
            .read_exact(buf)
            .map_err(|_| PreprocessError::MalformedGolden {
                what: "semihosting read came back short",
                at: 0,
            })
    }
}

#[entry]
fn main() -> ! {
    let mut line = [0u8; 512];
    // The last argument ending in .ctgv, if any.
    let path = board::cmdline(&mut line)
        .and_then(|c| c.split(' ').rev().find(|a| a.ends_with(".ctgv")))
        .unwrap_or(DEFAULT_PATH);
    let file = match HostFile::open(path) {
        Ok(f) => f,
        Err(e) => {
            hprintln!("cannot open golden file {}: {:?}", path, e);
            board::exit(false)
        }
    };
    // SAFETY: the only references to these statics, taken once here.
    let (Some(raw), Some(bytes), Some(stream)) = (unsafe {
        (
            (&raw mut RAW).as_mut(),
            (&raw mut BYTES).as_mut(),
            (&raw mut STREAM).as_mut(),
        )
    }) else {
        board::exit(false)
    };
    let mut src = Source(file);
    let result = golden::run_file(&mut src, raw, bytes, stream, |h, r, expected| {
        let verdict = if r.passes(expected) { "ok" } else { "FAIL" };
        hprintln!(
            "case {} {}: batch status {} f32 {:016x} i8 {:016x} sat {} | stream status {} f32 {:016x} | expected status {} f32 {:016x} i8 {:016x} sat {}",
            h.name_str(),
            verdict,
            r.batch.status,
            r.batch.digest_f32,
            r.batch.digest_i8,
            r.batch.saturated,
            r.stream.status,
            r.stream.digest_f32,
            expected.status,
            expected.digest_f32,
            expected.digest_i8,
            expected.saturated
        );
    });
    match result {
        Ok(s) => {
            hprintln!(
                "{{\"golden\":\"{}\",\"cases\":{},\"passed\":{},\"stack_peak_bytes\":{}}}",
                path,
                s.cases,
                s.passed,
                board::stack_peak_bytes()
            );
            board::exit(s.cases > 0 && s.passed == s.cases)
        }
        Err(e) => {
            hprintln!("golden file {}: {}", path, e);
            board::exit(false)
        }
    }
}
