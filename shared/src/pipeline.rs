//! The whole chain, in batch form ([`Preprocessor`], [`preprocess_window`]) and in
//! streaming form ([`Stream`]). Both call the same resampling kernel, the same
//! biquads and the same window conditioning in the same order, so a window from the
//! stream equals the batch window at the same offset bit for bit.

use crate::biquad::Cascade;
use crate::checks::RawStats;
use crate::config::SignalConfig;
use crate::error::PreprocessError;
use crate::resample::{MAX_OUTPUTS_PER_INPUT, Resampler, StreamingResampler};
use crate::window::{Conditioning, apply_affine, remove_baseline};

/// Largest window offset either form accepts, model-rate samples (~1 year at 125 Hz;
/// keeps every position computation far from overflow).
pub const MAX_OFFSET: u64 = u32::MAX as u64;

/// What a finished window covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowReport {
    /// Window number in a stream (0 for the batch form).
    pub index: u64,
    /// Model-rate index of the window's first sample.
    pub offset: u64,
    /// First raw sample inside the window.
    pub raw_start: u64,
    /// Raw samples inside the window.
    pub raw_len: u64,
    /// Peak-to-peak of those raw samples, in signal units.
    pub raw_peak_to_peak: f32,
    /// The standardised scalar the window's [`Conditioning`] hands to the context
    /// (`None` for a condition that hands none).
    pub scalar: Option<f32>,
}

/// Batch preprocessing for one channel at one raw rate (reuse it across records).
#[derive(Clone)]
pub struct Preprocessor {
    resampler: Resampler,
    cfg: SignalConfig,
    cond: Conditioning,
}

impl Preprocessor {
    /// Validates `cfg` and builds the resampler for `rate_hz`.
    pub fn new(rate_hz: u32, cfg: &SignalConfig) -> Result<Self, PreprocessError> {
        cfg.validate()?;
        Ok(Self {
            resampler: Resampler::new(rate_hz)?,
            cfg: *cfg,
            cond: Conditioning::KEEP,
        })
    }

    /// The same preprocessing with the model's `cond` between baseline removal and
    /// the affine scaling ([`Conditioning::KEEP`] by default).
    pub fn with_conditioning(mut self, cond: &Conditioning) -> Self {
        self.cond = *cond;
        self
    }

    /// The resampler in use.
    pub fn resampler(&self) -> &Resampler {
        &self.resampler
    }

    /// Largest window offset (model-rate samples) a record of `n_raw` samples allows
    /// for windows of `window_len`, or `None` if it is too short for one.
    pub fn max_offset(&self, n_raw: u64, window_len: usize) -> Option<u64> {
        self.resampler
            .output_len(n_raw)
            .checked_sub(window_len as u64)
    }

    /// Fills `out` with the window of `out.len()` model-rate samples starting at
    /// model-rate index `offset`.
    pub fn window(
        &self,
        raw: &[f32],
        offset: u64,
        out: &mut [f32],
    ) -> Result<WindowReport, PreprocessError> {
        let n = out.len() as u64;
        if n == 0 {
            return Err(PreprocessError::InvalidConfig {
                field: "window length",
                limit: "at least 1 sample",
            });
        }
        if let Some(index) = raw.iter().position(|x| !x.is_finite()) {
            return Err(PreprocessError::NonFinite {
                index: index as u64,
            });
        }
        let r = &self.resampler;
        let got = raw.len() as u64;
        if offset > MAX_OFFSET {
            return Err(PreprocessError::OffsetOutOfRange {
                offset,
                max_offset: self.max_offset(got, out.len()).unwrap_or(0),
            });
        }
        let needed = r.raw_needed(n);
        if got < needed {
            return Err(PreprocessError::TooShort { needed, got });
        }
        if got < r.raw_needed(offset.saturating_add(n)) {
            return Err(PreprocessError::OffsetOutOfRange {
                offset,
                max_offset: self.max_offset(got, out.len()).unwrap_or(0),
            });
        }
        let raw_start = r.first_raw_at(offset);
        let raw_end = r.first_raw_at(offset + n);
        let mut stats = RawStats::new();
        for &x in raw.get(raw_start as usize..raw_end as usize).unwrap_or(&[]) {
            stats.push(x);
        }
        stats.verdict(&self.cfg.checks, r.rate_hz())?;

        let mut cascade = Cascade::new(&self.cfg.band);
        for k in 0..offset + n {
            // In range: `got >= raw_needed(offset + n)` was checked above.
            let y = r.output_at(raw, k).unwrap_or(0.0);
            let f = cascade.step(y);
            if k >= offset {
                out[(k - offset) as usize] = f;
            }
        }
        let scalar = finish_window(out, &self.cfg, &self.cond);
        Ok(WindowReport {
            index: 0,
            offset,
            raw_start,
            raw_len: raw_end - raw_start,
            raw_peak_to_peak: stats.peak_to_peak(),
            scalar,
        })
    }
}

/// One-shot batch form: the window of `out.len()` samples at `offset` (model-rate
/// samples) of the raw record `raw` sampled at `rate_hz`.
pub fn preprocess_window(
    raw: &[f32],
    rate_hz: u32,
    cfg: &SignalConfig,
    offset: u64,
    out: &mut [f32],
) -> Result<WindowReport, PreprocessError> {
    Preprocessor::new(rate_hz, cfg)?.window(raw, offset, out)
}

/// Baseline removal, the conditioning, then affine scaling, shared by both forms
/// (public for callers that hold a band-limited window already); returns the
/// conditioning's standardised scalar.
pub fn finish_window(w: &mut [f32], cfg: &SignalConfig, cond: &Conditioning) -> Option<f32> {
    remove_baseline(w, cfg.baseline);
    let scalar = cond.apply(w);
    apply_affine(w, cfg.affine);
    scalar
}

/// Streaming form: push raw samples as they arrive; consecutive windows of `N`
/// model-rate samples come out at offsets `offset`, `offset + N`, `offset + 2N`, …
/// Fixed-size state (about 12 KB for `N = 1024`), no allocation.
///
/// A window that fails the flat-line or clipping check is reported as an error and
/// skipped; the stream goes on with the next one. A non-finite sample is refused and
/// poisons the stream until [`Stream::reset`], because a dropped sample would shift
/// every later window.
pub struct Stream<const N: usize> {
    cfg: SignalConfig,
    cond: Conditioning,
    scalar: Option<f32>,
    resampler: StreamingResampler,
    cascade: Cascade,
    offset: u64,
    window: [f32; N],
    fill: usize,
    ready: bool,
    window_ok: bool,
    // Outputs that arrived in the same push after a window finished (upsampling).
    pending: [f32; MAX_OUTPUTS_PER_INPUT],
    pending_len: usize,
    produced: u64,
    windows: u64,
    // Raw statistics of the window being filled and of the next one (their raw spans
    // overlap in time because of the resampler's look-ahead).
    stats: [RawStats; 2],
    span: Option<u64>,
    // First raw index of the span after `span` (cached: one division per window).
    span_end: u64,
    failed: Option<PreprocessError>,
}

impl<const N: usize> Stream<N> {
    /// A stream for one channel at `rate_hz`, first window at model-rate `offset`.
    /// (On a small stack prefer [`Stream::idle`] in a static plus
    /// [`Stream::configure`], which build the ~12 KB state in place.)
    pub fn new(rate_hz: u32, cfg: &SignalConfig, offset: u64) -> Result<Self, PreprocessError> {
        let mut s = Self::idle();
        s.configure(rate_hz, cfg, offset)?;
        Ok(s)
    }

    /// An unconfigured stream (125 Hz identity, APW defaults), usable as a `static`
    /// initialiser; call [`Stream::configure`] before pushing real data.
    pub const fn idle() -> Self {
        Self {
            cfg: SignalConfig::default_for(crate::SignalKind::Apw),
            cond: Conditioning::KEEP,
            scalar: None,
            resampler: StreamingResampler::idle(),
            cascade: Cascade::EMPTY,
            offset: 0,
            window: [0.0; N],
            fill: 0,
            ready: false,
            window_ok: false,
            pending: [0.0; MAX_OUTPUTS_PER_INPUT],
            pending_len: 0,
            produced: 0,
            windows: 0,
            stats: [RawStats::new(); 2],
            span: None,
            span_end: 0,
            failed: None,
        }
    }

    /// [`Stream::idle`] written into `slot` in place: the ~12 KB of zeroed buffers are
    /// cleared where they lie, not copied from a constant (which would cost as much
    /// flash on a device) nor built on the stack. Tested equal to [`Stream::idle`].
    pub fn idle_in(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self {
        use core::ptr::addr_of_mut;
        let p = slot.as_mut_ptr();
        // SAFETY: `p` comes from a live `&mut MaybeUninit<Self>` (valid, aligned);
        // every field is written below (`idle_in_covers_every_field` keeps that true)
        // before the slot is read as initialised; 0.0f32 is the all-zero bit pattern.
        unsafe {
            addr_of_mut!((*p).cfg).write(SignalConfig::default_for(crate::SignalKind::Apw));
            addr_of_mut!((*p).cond).write(Conditioning::KEEP);
            addr_of_mut!((*p).scalar).write(None);
            StreamingResampler::write_idle(addr_of_mut!((*p).resampler));
            addr_of_mut!((*p).cascade).write(Cascade::EMPTY);
            addr_of_mut!((*p).offset).write(0);
            core::ptr::write_bytes(addr_of_mut!((*p).window).cast::<f32>(), 0, N);
            addr_of_mut!((*p).fill).write(0);
            addr_of_mut!((*p).ready).write(false);
            addr_of_mut!((*p).window_ok).write(false);
            addr_of_mut!((*p).pending).write([0.0; MAX_OUTPUTS_PER_INPUT]);
            addr_of_mut!((*p).pending_len).write(0);
            addr_of_mut!((*p).produced).write(0);
            addr_of_mut!((*p).windows).write(0);
            addr_of_mut!((*p).stats).write([RawStats::new(); 2]);
            addr_of_mut!((*p).span).write(None);
            addr_of_mut!((*p).span_end).write(0);
            addr_of_mut!((*p).failed).write(None);
            slot.assume_init_mut()
        }
    }

    /// Reconfigures in place for one channel at `rate_hz`, first window at model-rate
    /// `offset`, and starts over. On error the stream is left unchanged.
    pub fn configure(
        &mut self,
        rate_hz: u32,
        cfg: &SignalConfig,
        offset: u64,
    ) -> Result<(), PreprocessError> {
        cfg.validate()?;
        if offset > MAX_OFFSET {
            return Err(PreprocessError::InvalidConfig {
                field: "stream offset",
                limit: "at most 2^32 - 1 model-rate samples",
            });
        }
        // Check the look-ahead bound on a copy of the ratio before touching state.
        let probe = crate::resample::ratio_and_half_taps(rate_hz)?;
        let (up, down, half_taps) = probe;
        // A window's raw span must outlast the look-ahead, or three spans would be
        // open at once.
        if (N as u64 * u64::from(down)) / u64::from(up) <= half_taps as u64 + 2 {
            return Err(PreprocessError::InvalidConfig {
                field: "stream window length",
                limit: "longer than the resampler's look-ahead",
            });
        }
        self.resampler.rebuild(rate_hz)?;
        self.cfg = *cfg;
        self.cond = Conditioning::KEEP;
        self.cascade = Cascade::new(&cfg.band);
        self.offset = offset;
        self.reset();
        Ok(())
    }

    /// [`Stream::configure`] with the model's conditioning between baseline removal
    /// and the affine scaling (read each window's scalar with [`Stream::scalar`]).
    pub fn configure_conditioned(
        &mut self,
        rate_hz: u32,
        cfg: &SignalConfig,
        cond: &Conditioning,
        offset: u64,
    ) -> Result<(), PreprocessError> {
        self.configure(rate_hz, cfg, offset)?;
        self.cond = *cond;
        Ok(())
    }

    /// The standardised context scalar of the last finished window (`None` when
    /// [`Stream::window`] is, or when the conditioning hands none).
    pub fn scalar(&self) -> Option<f32> {
        self.window().and(self.scalar)
    }

    /// Starts over, as if just constructed.
    pub fn reset(&mut self) {
        self.resampler.reset();
        self.cascade.reset();
        self.fill = 0;
        self.ready = false;
        self.window_ok = false;
        self.scalar = None;
        self.pending_len = 0;
        self.produced = 0;
        self.windows = 0;
        self.stats = [RawStats::new(); 2];
        self.span = None;
        self.span_end = self.boundary(0);
        self.failed = None;
    }

    /// Raw samples accepted so far.
    pub fn received(&self) -> u64 {
        self.resampler.received()
    }

    /// The last finished window, valid until the next [`Stream::push`] (`None` if the
    /// last push finished no window or finished one that failed its checks).
    pub fn window(&self) -> Option<&[f32; N]> {
        (self.ready && self.window_ok).then_some(&self.window)
    }

    fn boundary(&self, w: u64) -> u64 {
        self.resampler
            .resampler()
            .first_raw_at(self.offset + w * N as u64)
    }

    /// Pushes one raw sample. Returns `Ok(Some(report))` when it completes a window
    /// (read it with [`Stream::window`]), `Err` when it completes a window that fails
    /// its checks or when the sample is not finite.
    pub fn push(&mut self, x: f32) -> Result<Option<WindowReport>, PreprocessError> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        let i = self.resampler.received();
        if !x.is_finite() {
            let e = PreprocessError::NonFinite { index: i };
            self.failed = Some(e);
            return Err(e);
        }
        if self.ready {
            // The caller has had the finished window; start the next one.
            self.ready = false;
            self.fill = 0;
            for p in 0..self.pending_len {
                self.window[p] = self.pending[p];
            }
            self.fill = self.pending_len;
            self.pending_len = 0;
        }
        // Which window's raw span this sample belongs to.
        if i >= self.span_end {
            let next = self.span.map_or(0, |w| w + 1);
            self.span = Some(next);
            self.span_end = self.boundary(next + 1);
            self.stats[(next % 2) as usize] = RawStats::new();
        }
        if let Some(w) = self.span {
            self.stats[(w % 2) as usize].push(x);
        }

        let produced = self.resampler.push(x);
        let mut result = Ok(None);
        for &y in produced.as_slice() {
            let k = self.produced;
            self.produced += 1;
            let f = self.cascade.step(y);
            if k < self.offset {
                continue;
            }
            if self.ready {
                // A window finished earlier in this push: hold the rest for the next.
                self.pending[self.pending_len] = f;
                self.pending_len += 1;
                continue;
            }
            self.window[self.fill] = f;
            self.fill += 1;
            if self.fill == N {
                result = self.complete();
            }
        }
        result
    }

    /// Checks and conditions the window just filled.
    fn complete(&mut self) -> Result<Option<WindowReport>, PreprocessError> {
        let w = self.windows;
        self.windows += 1;
        let stats = self.stats[(w % 2) as usize];
        let raw_start = self.boundary(w);
        let raw_end = self.boundary(w + 1);
        // Either way the buffer is handed over; the next push starts a new window.
        self.ready = true;
        let verdict = stats.verdict(&self.cfg.checks, self.resampler.resampler().rate_hz());
        if let Err(e) = verdict {
            self.window_ok = false;
            return Err(e);
        }
        self.window_ok = true;
        self.scalar = finish_window(&mut self.window, &self.cfg, &self.cond);
        Ok(Some(WindowReport {
            index: w,
            offset: self.offset + w * N as u64,
            raw_start,
            raw_len: raw_end - raw_start,
            raw_peak_to_peak: stats.peak_to_peak(),
            scalar: self.scalar,
        }))
    }
}

/// Compile-time guard for [`Stream::idle_in`]: names every field without `..`, so a
/// new field stops the build here until `idle_in` writes it too.
#[allow(dead_code)]
fn idle_in_covers_every_field<const N: usize>(s: Stream<N>) {
    let Stream {
        cfg: _,
        cond: _,
        scalar: _,
        resampler: _,
        cascade: _,
        offset: _,
        window: _,
        fill: _,
        ready: _,
        window_ok: _,
        pending: _,
        pending_len: _,
        produced: _,
        windows: _,
        stats: _,
        span: _,
        span_end: _,
        failed: _,
    } = s;
}
