//! Golden vectors: one set of cases, checked in as a binary file, that the host test
//! suite and the Cortex-M4F test binary both run and compare by digest.
//!
//! Layout (little-endian):
//!
//! ```text
//! file    = "CTGV" u32:version u32:cases case*
//! case    = header(68 B) f32[n_raw] expected(24 B)
//! header  = name[32] u32:kind u32:rate_hz u32:offset u32:windows
//!           f32:shift f32:scale f32:q_scale i32:q_zero u32:n_raw
//! kind    = signal code | condition code << 8
//! expected= u32:status u64:digest_f32 u64:digest_i8 u32:saturated
//! ```
//!
//! A case runs the default configuration of its signal kind with the case's affine
//! constants and its [`Condition`] (identity standardisation of the scalar; the
//! scalar's bits follow each window's in the f32 digest), takes `windows`
//! consecutive windows of [`WINDOW_LEN`] samples starting
//! at `offset` in batch form, quantises them, and also pushes the whole record
//! through a [`Stream`]; `status` is 0 or the [`PreprocessError::code`] of the first
//! error, the digests cover every window in order. The stream must agree with the
//! batch form exactly, and both with the expected values.

use crate::WINDOW_LEN;
use crate::config::{Affine, SignalConfig, SignalKind};
use crate::digest::Fnv64;
use crate::error::PreprocessError;
use crate::pipeline::{Preprocessor, Stream};
use crate::quantize::Quantizer;
use crate::window::{Condition, Conditioning};

/// File magic.
pub const MAGIC: [u8; 4] = *b"CTGV";
/// Format version.
pub const VERSION: u32 = 1;
/// Bytes of the file header.
pub const FILE_HEADER_LEN: usize = 12;
/// Bytes of a case header.
pub const CASE_HEADER_LEN: usize = 68;
/// Bytes of a case's expected values.
pub const EXPECTED_LEN: usize = 24;
/// Bytes of a case name.
pub const NAME_LEN: usize = 32;

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut w = [0u8; 4];
    if let Some(s) = b.get(at..at + 4) {
        w.copy_from_slice(s);
    }
    u32::from_le_bytes(w)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut w = [0u8; 8];
    if let Some(s) = b.get(at..at + 8) {
        w.copy_from_slice(s);
    }
    u64::from_le_bytes(w)
}

/// Reads the file header; returns the number of cases.
pub fn parse_file_header(b: &[u8; FILE_HEADER_LEN]) -> Result<u32, PreprocessError> {
    if b[..4] != MAGIC {
        return Err(PreprocessError::MalformedGolden {
            what: "bad magic (expected CTGV)",
            at: 0,
        });
    }
    if u32_at(b, 4) != VERSION {
        return Err(PreprocessError::MalformedGolden {
            what: "unsupported version",
            at: 4,
        });
    }
    Ok(u32_at(b, 8))
}

/// Writes the file header.
pub fn file_header(cases: u32) -> [u8; FILE_HEADER_LEN] {
    let mut b = [0u8; FILE_HEADER_LEN];
    b[..4].copy_from_slice(&MAGIC);
    b[4..8].copy_from_slice(&VERSION.to_le_bytes());
    b[8..12].copy_from_slice(&cases.to_le_bytes());
    b
}

/// The inputs of one case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseHeader {
    /// NUL-padded ASCII name.
    pub name: [u8; NAME_LEN],
    /// Signal kind code ([`SignalKind::code`]).
    pub kind: u32,
    /// Raw rate, Hz.
    pub rate_hz: u32,
    /// First window's offset, model-rate samples.
    pub offset: u32,
    /// Consecutive windows to take.
    pub windows: u32,
    /// Affine shift.
    pub shift: f32,
    /// Affine scale.
    pub scale: f32,
    /// Quantiser scale.
    pub q_scale: f32,
    /// Quantiser zero point.
    pub q_zero: i32,
    /// Raw samples that follow.
    pub n_raw: u32,
}

impl CaseHeader {
    /// Decodes a header.
    pub fn parse(b: &[u8; CASE_HEADER_LEN]) -> Self {
        let mut name = [0u8; NAME_LEN];
        name.copy_from_slice(&b[..NAME_LEN]);
        let f = |at| f32::from_bits(u32_at(b, at));
        Self {
            name,
            kind: u32_at(b, 32),
            rate_hz: u32_at(b, 36),
            offset: u32_at(b, 40),
            windows: u32_at(b, 44),
            shift: f(48),
            scale: f(52),
            q_scale: f(56),
            q_zero: u32_at(b, 60) as i32,
            n_raw: u32_at(b, 64),
        }
    }

    /// Encodes a header.
    pub fn to_bytes(&self) -> [u8; CASE_HEADER_LEN] {
        let mut b = [0u8; CASE_HEADER_LEN];
        b[..NAME_LEN].copy_from_slice(&self.name);
        let words = [
            self.kind,
            self.rate_hz,
            self.offset,
            self.windows,
            self.shift.to_bits(),
            self.scale.to_bits(),
            self.q_scale.to_bits(),
            self.q_zero as u32,
            self.n_raw,
        ];
        for (k, w) in words.iter().enumerate() {
            let at = NAME_LEN + 4 * k;
            b[at..at + 4].copy_from_slice(&w.to_le_bytes());
        }
        b
    }

    /// The name as text (up to the first NUL; `?` if not UTF-8).
    pub fn name_str(&self) -> &str {
        let end = self.name.iter().position(|&c| c == 0).unwrap_or(NAME_LEN);
        core::str::from_utf8(&self.name[..end]).unwrap_or("?")
    }

    /// Builds a name field from text (truncated to 32 bytes).
    pub fn name_from(text: &str) -> [u8; NAME_LEN] {
        let mut name = [0u8; NAME_LEN];
        for (d, s) in name.iter_mut().zip(text.bytes()) {
            *d = s;
        }
        name
    }
}

/// What a case produced (or must produce).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Outcome {
    /// 0, or the code of the first error.
    pub status: u32,
    /// Digest of the f32 bits of every window, in order.
    pub digest_f32: u64,
    /// Digest of the quantised windows.
    pub digest_i8: u64,
    /// Saturated values over all windows.
    pub saturated: u32,
}

impl Outcome {
    /// Decodes expected values.
    pub fn parse(b: &[u8; EXPECTED_LEN]) -> Self {
        Self {
            status: u32_at(b, 0),
            digest_f32: u64_at(b, 4),
            digest_i8: u64_at(b, 12),
            saturated: u32_at(b, 20),
        }
    }

    /// Encodes expected values.
    pub fn to_bytes(&self) -> [u8; EXPECTED_LEN] {
        let mut b = [0u8; EXPECTED_LEN];
        b[..4].copy_from_slice(&self.status.to_le_bytes());
        b[4..12].copy_from_slice(&self.digest_f32.to_le_bytes());
        b[12..20].copy_from_slice(&self.digest_i8.to_le_bytes());
        b[20..24].copy_from_slice(&self.saturated.to_le_bytes());
        b
    }
}

/// Batch and streaming results of one case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaseResult {
    /// Batch form.
    pub batch: Outcome,
    /// Streaming form (its digests cover the same windows).
    pub stream: Outcome,
}

impl CaseResult {
    /// True when the stream agrees with the batch form and both with `expected`.
    pub fn passes(&self, expected: &Outcome) -> bool {
        self.batch == *expected && self.stream == *expected
    }
}

/// Decodes raw samples from little-endian bytes into `out`; returns how many.
pub fn decode_f32s(bytes: &[u8], out: &mut [f32]) -> usize {
    let mut n = 0;
    for (chunk, slot) in bytes.chunks_exact(4).zip(out.iter_mut()) {
        let mut w = [0u8; 4];
        w.copy_from_slice(chunk);
        *slot = f32::from_le_bytes(w);
        n += 1;
    }
    n
}

fn setup(h: &CaseHeader) -> Result<(SignalConfig, Conditioning, Quantizer), PreprocessError> {
    let kind = u8::try_from(h.kind & 0xFF)
        .ok()
        .and_then(SignalKind::from_code)
        .ok_or(PreprocessError::MalformedGolden {
            what: "unknown signal kind",
            at: 32,
        })?;
    let condition = u8::try_from(h.kind >> 8)
        .ok()
        .and_then(Condition::from_code)
        .ok_or(PreprocessError::MalformedGolden {
            what: "unknown window condition",
            at: 33,
        })?;
    let cond = Conditioning {
        condition,
        scalar: Affine::IDENTITY,
    };
    let mut cfg = SignalConfig::default_for(kind);
    cfg.affine = Affine {
        shift: h.shift,
        scale: h.scale,
    };
    Ok((cfg, cond, Quantizer::new(h.q_scale, h.q_zero)?))
}

fn fold(
    window: &[f32],
    scalar: Option<f32>,
    q: &Quantizer,
    f: &mut Fnv64,
    i: &mut Fnv64,
    saturated: &mut u32,
) {
    let mut qbuf = [0i8; WINDOW_LEN];
    let r = q.quantize(window, &mut qbuf);
    f.f32s(window);
    if let Some(s) = scalar {
        f.f32s(&[s]);
    }
    i.i8s(&qbuf[..window.len().min(WINDOW_LEN)]);
    *saturated += r.saturated;
}

/// Runs one case in batch form.
pub fn run_batch(h: &CaseHeader, raw: &[f32]) -> Outcome {
    let (mut f, mut i, mut saturated) = (Fnv64::new(), Fnv64::new(), 0u32);
    let status = (|| {
        let (cfg, cond, q) = setup(h)?;
        let pre = Preprocessor::new(h.rate_hz, &cfg)?.with_conditioning(&cond);
        let mut w = [0.0f32; WINDOW_LEN];
        for k in 0..u64::from(h.windows) {
            let r = pre.window(raw, u64::from(h.offset) + k * WINDOW_LEN as u64, &mut w)?;
            fold(&w, r.scalar, &q, &mut f, &mut i, &mut saturated);
        }
        Ok::<(), PreprocessError>(())
    })();
    Outcome {
        status: status.err().map_or(0, |e| e.code()),
        digest_f32: f.finish(),
        digest_i8: i.finish(),
        saturated,
    }
}

/// Runs one case in streaming form, pushing the raw samples one at a time into
/// `stream` (reconfigured in place, so a board can keep its ~12 KB in a static).
pub fn run_stream(h: &CaseHeader, raw: &[f32], stream: &mut Stream<WINDOW_LEN>) -> Outcome {
    let (mut f, mut i, mut saturated) = (Fnv64::new(), Fnv64::new(), 0u32);
    let status = (|| {
        let (cfg, cond, q) = setup(h)?;
        stream.configure_conditioned(h.rate_hz, &cfg, &cond, u64::from(h.offset))?;
        let s = stream;
        let mut done = 0u32;
        for &x in raw {
            if done == h.windows {
                break;
            }
            if s.push(x)?.is_some() {
                if let Some(w) = s.window() {
                    fold(w, s.scalar(), &q, &mut f, &mut i, &mut saturated);
                }
                done += 1;
            }
        }
        if done < h.windows {
            // Same classification as the batch form for a record that ends early.
            let pre = Preprocessor::new(h.rate_hz, &cfg)?;
            let got = raw.len() as u64;
            let needed = pre.resampler().raw_needed(WINDOW_LEN as u64);
            return Err(if got < needed {
                PreprocessError::TooShort { needed, got }
            } else {
                PreprocessError::OffsetOutOfRange {
                    offset: u64::from(h.offset) + u64::from(done) * WINDOW_LEN as u64,
                    max_offset: pre.max_offset(got, WINDOW_LEN).unwrap_or(0),
                }
            });
        }
        Ok::<(), PreprocessError>(())
    })();
    Outcome {
        status: status.err().map_or(0, |e| e.code()),
        digest_f32: f.finish(),
        digest_i8: i.finish(),
        saturated,
    }
}

/// Runs one case both ways.
pub fn run_case(h: &CaseHeader, raw: &[f32], stream: &mut Stream<WINDOW_LEN>) -> CaseResult {
    CaseResult {
        batch: run_batch(h, raw),
        stream: run_stream(h, raw, stream),
    }
}

/// Where a golden file's bytes come from (memory on the host, semihosting on a board).
pub trait ByteSource {
    /// Fills `buf` completely or fails.
    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), PreprocessError>;
}

impl ByteSource for &[u8] {
    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), PreprocessError> {
        if self.len() < buf.len() {
            return Err(PreprocessError::MalformedGolden {
                what: "file ends inside a record",
                at: 0,
            });
        }
        let (head, tail) = self.split_at(buf.len());
        buf.copy_from_slice(head);
        *self = tail;
        Ok(())
    }
}

/// Totals of a golden-file run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Cases run.
    pub cases: u32,
    /// Cases that passed.
    pub passed: u32,
}

/// Runs every case of a golden file, calling `report` after each.
///
/// `raw` holds one case's samples (its length bounds `n_raw`), `bytes` is scratch for
/// reading them (`4 × raw.len()` bytes is enough; smaller works in chunks).
pub fn run_file<S: ByteSource>(
    src: &mut S,
    raw: &mut [f32],
    bytes: &mut [u8],
    stream: &mut Stream<WINDOW_LEN>,
    mut report: impl FnMut(&CaseHeader, &CaseResult, &Outcome),
) -> Result<Summary, PreprocessError> {
    let mut fh = [0u8; FILE_HEADER_LEN];
    src.read_exact(&mut fh)?;
    let cases = parse_file_header(&fh)?;
    let mut summary = Summary::default();
    let chunk = (bytes.len() / 4) * 4;
    if chunk == 0 {
        return Err(PreprocessError::MalformedGolden {
            what: "scratch buffer smaller than one sample",
            at: 0,
        });
    }
    for _ in 0..cases {
        let mut hb = [0u8; CASE_HEADER_LEN];
        src.read_exact(&mut hb)?;
        let h = CaseHeader::parse(&hb);
        let n = h.n_raw as usize;
        if n > raw.len() {
            return Err(PreprocessError::MalformedGolden {
                what: "case has more raw samples than the buffer holds",
                at: 64,
            });
        }
        let mut filled = 0;
        while filled < n {
            let take = (n - filled).min(chunk / 4);
            src.read_exact(&mut bytes[..take * 4])?;
            filled += decode_f32s(&bytes[..take * 4], &mut raw[filled..filled + take]);
        }
        let mut eb = [0u8; EXPECTED_LEN];
        src.read_exact(&mut eb)?;
        let expected = Outcome::parse(&eb);
        let result = run_case(&h, &raw[..n], stream);
        summary.cases += 1;
        summary.passed += u32::from(result.passes(&expected));
        report(&h, &result, &expected);
    }
    Ok(summary)
}
