//! The posterior on the device: validated windows → embedding → context terms →
//! samples in physical units with their log densities, and per-biomarker summaries.
//! Every stage is also callable on its own ([`Model::embed`], [`Model::sample`]) so a
//! board can count instructions per stage.

use crate::embed::A8;
use crate::embed::{self, CnnScratch};
use crate::flow::{self, Context, FlowScratch, Sampler};
use crate::kernels::{Path, fastmath};
use crate::limits::*;
use crate::model::Model;
use crate::rng::Rng;
use cardiotwin_shared::Stream;
use core::fmt;

pub use crate::error::InferError;

/// The CNN's widened weights and the flow's working memory share one region: the
/// first is dead once the features exist, the second is only written from then on.
#[derive(Clone, Copy)]
#[repr(C)]
union Shared {
    w16: A8<[i16; MAX_CONV_W16]>,
    flow: FlowScratch,
}

// The union starts through its larger field, the flow's (no padding bytes), so both
// fields read initialised bytes only.
const _: () = assert!(
    core::mem::size_of::<FlowScratch>() >= core::mem::size_of::<A8<[i16; MAX_CONV_W16]>>()
        && core::mem::size_of::<Shared>() == core::mem::size_of::<FlowScratch>()
);

/// The preprocessing stream a [`Scratch`] lends ([`Scratch::stream`]).
pub type WindowStream = Stream<WINDOW_LEN>;

/// What the CNN's activation arena holds between CNN runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lent {
    /// Integers (activations, or samples written as f32 bits).
    Ints,
    /// A [`WindowStream`] at its start.
    Stream,
}

// The stream sits at the start of the arena, the quantised window is written to its
// back (`WINDOW_LEN` int16) while the stream's window is read: they must not overlap.
const _: () = assert!(
    core::mem::size_of::<WindowStream>() + 2 * WINDOW_LEN <= 2 * ACT_ARENA
        && core::mem::align_of::<WindowStream>() <= 8
);

/// Fixed-size working memory of one inference (no heap; `const` so a board can put it
/// in a static, the host boxes it).
///
/// Its CNN activation arena (24 KiB) is dead between CNN runs, and is lent out then:
/// to the preprocessing stream of the next signal ([`Scratch::stream`], embedded by
/// [`Model::embed_stream`]) and, after the last signal, to the posterior samples
/// ([`Model::sample_in_scratch`]), so a board needs no RAM of its own for either.
/// (Not `Clone`: the arena may hold a stream.)
pub struct Scratch {
    cnn: CnnScratch,
    shared: Shared,
    feats: [i16; MAX_FEATURES],
    ctx16: [i16; MAX_CONTEXT],
    embedded: bool,
    /// Bit `i`: input `i`'s context scalar is set for the observation being embedded.
    scalars_set: u8,
    /// Draws the last sampling call made (more than it kept when bounds rejected some).
    drawn: usize,
    lent: Lent,
}

impl fmt::Debug for Scratch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Scratch")
            .field("embedded", &self.embedded)
            .finish_non_exhaustive()
    }
}

impl Scratch {
    /// Zeroed scratch.
    pub const fn new() -> Self {
        Self {
            cnn: CnnScratch::new(),
            shared: Shared {
                flow: FlowScratch::new(),
            },
            feats: [0; MAX_FEATURES],
            ctx16: [0; MAX_CONTEXT],
            embedded: false,
            scalars_set: 0,
            drawn: 0,
            lent: Lent::Ints,
        }
    }

    /// A preprocessing stream for the next signal, in the CNN's activation arena
    /// (idle, or as the last call left it: [`WindowStream::configure`] it, push the
    /// raw samples until a window is ready, then [`Model::embed_stream`]). Running a
    /// CNN or sampling into the scratch ends it (the next call starts an idle one).
    pub fn stream(&mut self) -> &mut WindowStream {
        let p = self.cnn.arena_ptr().cast::<WindowStream>();
        if self.lent != Lent::Stream {
            // In place: `p.write(WindowStream::idle())` would keep a 12.7 KB constant
            // in flash to copy from.
            // SAFETY: the arena is 8-byte aligned and large enough (asserted above);
            // nothing else references it while `self` is borrowed mutably.
            WindowStream::idle_in(unsafe {
                &mut *p.cast::<core::mem::MaybeUninit<WindowStream>>()
            });
            self.lent = Lent::Stream;
        }
        // SAFETY: a stream was written there (just now, or by an earlier call: `lent`
        // says so), and the reference borrows `self` mutably.
        unsafe { &mut *p }
    }

    /// Gives the arena back to the integers: a stream in it is overwritten with zeros
    /// (its padding bytes are not valid integers).
    fn end_stream(&mut self) {
        if self.lent == Lent::Stream {
            // SAFETY: the stream's bytes, inside the arena; no reference to it lives.
            unsafe {
                core::ptr::write_bytes(
                    self.cnn.arena_ptr(),
                    0,
                    core::mem::size_of::<WindowStream>(),
                )
            };
            self.lent = Lent::Ints;
        }
    }

    /// Draws the last sampling call made: its sample count, or more when the model's
    /// bounds rejected some (acceptance rate = samples / drawn).
    pub fn drawn(&self) -> usize {
        self.drawn
    }

    /// The int16 flow context of the last embedded observation of `model` (its
    /// projection output, or its features without a projection): what the guard
    /// ([`Model::context_distance`]) measures.
    pub fn context(&self, model: &Model<'_>) -> &[i16] {
        let c = model.context_size();
        let all: &[i16] = if model.payload().projection.is_some() {
            &self.ctx16
        } else {
            &self.feats
        };
        all.get(..c).unwrap_or(&[])
    }

    /// The int16 CNN features of the last [`Model::embed`].
    pub fn features(&self) -> &[i16] {
        &self.feats
    }

    /// What one CNN run writes: its scratch, the widened-weights region and the
    /// features from offset `off` on.
    fn cnn_parts(
        &mut self,
        off: usize,
    ) -> Result<(&mut CnnScratch, &mut [i16], &mut [i16]), InferError> {
        let dst = self
            .feats
            .get_mut(off..)
            .ok_or(InferError::Internal { what: "features" })?;
        // SAFETY: both union fields are plain integer arrays, valid for any bits, and
        // the union was initialised whole (through its larger field).
        let w16 = unsafe { &mut self.shared.w16.0 };
        Ok((&mut self.cnn, w16, dst))
    }

    fn flow(&mut self) -> &mut FlowScratch {
        // SAFETY: both union fields are plain integer arrays, valid for any bits, and
        // the union was initialised whole (through its larger field).
        unsafe { &mut self.shared.flow }
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// What one posterior call did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PosteriorStats {
    /// Samples returned.
    pub samples: usize,
    /// Draws made for them: `samples`, or more when the model's bounds rejected some
    /// (acceptance rate = samples / drawn).
    pub drawn: usize,
    /// Window samples that saturated the int16 input range.
    pub saturated_inputs: u32,
}

impl<'a> Model<'a> {
    fn check_windows(&self, windows: &[&[f32]]) -> Result<(), InferError> {
        let ns = self.signals().len();
        if windows.len() != ns {
            return Err(InferError::WrongSignalCount {
                expected: ns,
                got: windows.len(),
            });
        }
        for (signal, w) in windows.iter().enumerate() {
            if w.len() != self.window_len() {
                return Err(InferError::WrongWindowLength {
                    signal,
                    expected: self.window_len(),
                    got: w.len(),
                });
            }
            if let Some(index) = w.iter().position(|v| !v.is_finite()) {
                return Err(InferError::NonFinite { signal, index });
            }
        }
        Ok(())
    }

    /// Embeds one observation (one preprocessed window per input, model order) and
    /// computes the flow's context terms into `scratch`. Returns the input samples
    /// that saturated int16.
    pub fn embed(&self, windows: &[&[f32]], scratch: &mut Scratch) -> Result<u32, InferError> {
        self.embed_with(windows, scratch, Path::DEFAULT)
    }

    /// [`Model::embed`] with an explicit kernel path.
    pub fn embed_with(
        &self,
        windows: &[&[f32]],
        scratch: &mut Scratch,
        path: Path,
    ) -> Result<u32, InferError> {
        self.embed_scalars_with(windows, &[], scratch, path)
    }

    /// [`Model::embed`] of a model whose inputs hand context scalars (format 4):
    /// `scalars` holds one standardised scalar per such input, in input order (the
    /// preprocessing's [`cardiotwin_shared::WindowReport::scalar`]).
    pub fn embed_scalars(
        &self,
        windows: &[&[f32]],
        scalars: &[f32],
        scratch: &mut Scratch,
    ) -> Result<u32, InferError> {
        self.embed_scalars_with(windows, scalars, scratch, Path::DEFAULT)
    }

    /// [`Model::embed_scalars`] with an explicit kernel path.
    pub fn embed_scalars_with(
        &self,
        windows: &[&[f32]],
        scalars: &[f32],
        scratch: &mut Scratch,
        path: Path,
    ) -> Result<u32, InferError> {
        scratch.embedded = false;
        scratch.scalars_set = 0;
        self.check_windows(windows)?;
        if scalars.len() != self.scalars() {
            return Err(InferError::WrongScalarCount {
                expected: self.scalars(),
                got: scalars.len(),
            });
        }
        let mut sat = 0u32;
        let mut next = scalars.iter();
        for (i, w) in windows.iter().enumerate() {
            sat += self.embed_signal_with(i, w, scratch, path)?;
            if self.scalar_slot(i).is_some() {
                let v = next.next().copied().unwrap_or(f32::NAN);
                sat += self.set_scalar(i, v, scratch)?;
            }
        }
        self.finish_embed(scratch)?;
        Ok(sat)
    }

    /// Sets input `i`'s standardised context scalar for the observation being
    /// embedded (format 4; after or before its [`Model::embed_signal`], before
    /// [`Model::finish_embed`]). Returns 1 if it saturated int16, else 0.
    pub fn set_scalar(
        &self,
        i: usize,
        value: f32,
        scratch: &mut Scratch,
    ) -> Result<u32, InferError> {
        scratch.embedded = false;
        let Some((at, inv)) = self.scalar_slot(i) else {
            return Err(InferError::BadScalar { signal: i });
        };
        if !value.is_finite() {
            return Err(InferError::BadScalar { signal: i });
        }
        let dst = scratch
            .feats
            .get_mut(at..at + 1)
            .ok_or(InferError::Internal { what: "features" })?;
        let sat = embed::quantize_input(&[value], inv, dst);
        scratch.scalars_set |= 1 << i;
        Ok(sat)
    }

    /// Streaming form of [`Model::embed`] for a device that preprocesses one signal
    /// at a time: runs input `i`'s CNN on its window (no other window needs to be
    /// kept). Call it for every input, then [`Model::finish_embed`].
    pub fn embed_signal(
        &self,
        i: usize,
        window: &[f32],
        scratch: &mut Scratch,
    ) -> Result<u32, InferError> {
        self.embed_signal_with(i, window, scratch, Path::DEFAULT)
    }

    /// [`Model::embed_signal`] with an explicit kernel path.
    pub fn embed_signal_with(
        &self,
        i: usize,
        window: &[f32],
        scratch: &mut Scratch,
        path: Path,
    ) -> Result<u32, InferError> {
        scratch.embedded = false;
        scratch.end_stream();
        let ns = self.signals().len();
        let (Some(cnn), Some(input)) = (self.payload().cnns.get(i), self.payload().inputs.get(i))
        else {
            return Err(InferError::WrongSignalCount {
                expected: ns,
                got: i + 1,
            });
        };
        check_window(i, window, self.window_len())?;
        let (cs, w16, dst) = scratch.cnn_parts(embed::feature_offset(self, i))?;
        let (_, sat) = embed::run_cnn(cnn, input.inv_scale, window, path, cs, w16, dst)?;
        Ok(sat)
    }

    /// [`Model::embed_signal`] of the window in [`Scratch::stream`] (which ends the
    /// stream): the window is quantised straight out of the arena, so it never needs
    /// RAM of its own.
    pub fn embed_stream(&self, i: usize, scratch: &mut Scratch) -> Result<u32, InferError> {
        self.embed_stream_with(i, scratch, Path::DEFAULT)
    }

    /// [`Model::embed_stream`] with an explicit kernel path.
    pub fn embed_stream_with(
        &self,
        i: usize,
        scratch: &mut Scratch,
        path: Path,
    ) -> Result<u32, InferError> {
        scratch.embedded = false;
        let ns = self.signals().len();
        let (Some(cnn), Some(input)) = (self.payload().cnns.get(i), self.payload().inputs.get(i))
        else {
            return Err(InferError::WrongSignalCount {
                expected: ns,
                got: i + 1,
            });
        };
        if scratch.lent != Lent::Stream {
            return Err(InferError::NoWindow);
        }
        let n0 = self.window_len();
        let back = ACT_ARENA
            .checked_sub(n0)
            .ok_or(InferError::Internal { what: "window" })?;
        let base = scratch.cnn.arena_ptr();
        // SAFETY: `lent` says a stream is at the start of the arena; the window is
        // read through a shared reference to it while the quantised input is written
        // through a slice of the arena's last `n0` int16, which the assertion above
        // keeps clear of the stream's bytes; neither outlives this block.
        let sat = unsafe {
            let stream = &*base.cast::<WindowStream>();
            let Some(window) = stream.window() else {
                return Err(InferError::NoWindow);
            };
            check_window(i, window, n0)?;
            let dst = core::slice::from_raw_parts_mut(base.cast::<i16>().add(back), n0);
            (
                embed::quantize_input(window, input.inv_scale, dst),
                stream.scalar(),
            )
        };
        let (mut sat, scalar) = sat;
        scratch.end_stream();
        if self.scalar_slot(i).is_some() {
            let v = scalar.ok_or(InferError::MissingScalar { signal: i })?;
            sat += self.set_scalar(i, v, scratch)?;
        }
        let (cs, w16, dst) = scratch.cnn_parts(embed::feature_offset(self, i))?;
        embed::run_cnn_from_arena(cnn, n0, path, cs, w16, dst)?;
        Ok(sat)
    }

    /// Projection and the flow's context terms, after every input's
    /// [`Model::embed_signal`].
    pub fn finish_embed(&self, scratch: &mut Scratch) -> Result<(), InferError> {
        for i in 0..self.signals().len() {
            if self.scalar_slot(i).is_some() && scratch.scalars_set & (1 << i) == 0 {
                return Err(InferError::MissingScalar { signal: i });
            }
        }
        scratch.scalars_set = 0;
        embed::project(self, &scratch.feats, &mut scratch.ctx16)?;
        let Scratch {
            shared,
            feats,
            ctx16,
            ..
        } = scratch;
        let ctx = if self.payload().projection.is_some() {
            Context::I16(ctx16)
        } else {
            Context::I16(feats)
        };
        // SAFETY: see `Scratch::w16`.
        flow::context_terms(self, ctx, unsafe { &mut shared.flow })?;
        scratch.embedded = true;
        Ok(())
    }

    /// The guard's squared Mahalanobis distance ([`crate::format::Guard`]) of the
    /// observation last embedded into `scratch` from the training windows' contexts,
    /// or `None` for a model without a guard. Above [`Model::guard`]'s threshold the
    /// observation lies outside what the model was trained on.
    pub fn context_distance(&self, scratch: &Scratch) -> Result<Option<f32>, InferError> {
        let Some(g) = self.guard() else {
            return Ok(None);
        };
        if !scratch.embedded {
            return Err(InferError::NotEmbedded);
        }
        let c = self.context_size();
        let x = if self.payload().projection.is_some() {
            scratch.ctx16.get(..c)
        } else {
            scratch.feats.get(..c)
        }
        .ok_or(InferError::Internal { what: "context" })?;
        let w = g.whiten.as_i8();
        let (mut d2, mut at) = (0.0f32, 0usize);
        for k in 0..c {
            let row = w
                .get(at..at + k + 1)
                .ok_or(InferError::Internal { what: "guard" })?;
            let mut acc = 0.0f32;
            for (j, (&wv, &xv)) in row.iter().zip(x).enumerate() {
                acc += f32::from(wv) * (f32::from(xv) - g.mean.at(j, 0.0));
            }
            at += k + 1;
            let y = acc * g.row_scale.at(k, 0.0);
            d2 += y * y;
        }
        Ok(Some(d2))
    }

    /// Draws `n` samples for the observation last embedded into `scratch`: `samples`
    /// (`n × dim`, physical units) and `log_q` (`n`, physical-space log density,
    /// de-standardisation Jacobian included).
    pub fn sample(
        &self,
        n: usize,
        seed: u64,
        scratch: &mut Scratch,
        samples: &mut [f32],
        log_q: &mut [f32],
    ) -> Result<(), InferError> {
        self.sample_with(n, seed, Sampler::OnePass, scratch, samples, log_q)
    }

    /// [`Model::sample`] with an explicit sampler.
    pub fn sample_with(
        &self,
        n: usize,
        seed: u64,
        sampler: Sampler,
        scratch: &mut Scratch,
        samples: &mut [f32],
        log_q: &mut [f32],
    ) -> Result<(), InferError> {
        if !scratch.embedded {
            return Err(InferError::NotEmbedded);
        }
        scratch.drawn = 0;
        scratch.drawn = self.draw(n, seed, sampler, scratch.flow(), samples, log_q)?;
        Ok(())
    }

    /// [`Model::sample`] into the scratch's activation arena (free once the last
    /// signal is embedded) instead of the caller's buffers: returns `(samples,
    /// log_q)`, valid until the scratch is next used. Holds `n × (dim + 1) ≤ 6144`
    /// values (256 draws of 16 biomarkers fit), otherwise
    /// [`InferError::BufferTooSmall`].
    pub fn sample_in_scratch<'s>(
        &self,
        n: usize,
        seed: u64,
        scratch: &'s mut Scratch,
    ) -> Result<(&'s [f32], &'s [f32]), InferError> {
        if !scratch.embedded {
            return Err(InferError::NotEmbedded);
        }
        let d = self.dim();
        let room = ACT_ARENA / 2;
        let need = n.saturating_mul(d + 1);
        if need > room {
            return Err(InferError::BufferTooSmall {
                buffer: "scratch arena (samples and log_q)",
                needed: need,
                got: room,
            });
        }
        scratch.end_stream();
        let base = scratch.cnn.arena_ptr().cast::<f32>();
        // SAFETY: the arena is 8-byte aligned, `room` f32 long, holds only
        // initialised integers (`end_stream`), valid f32 bits; the slice borrows
        // the scratch (through `'s`) and is disjoint from the flow's scratch.
        let all = unsafe { core::slice::from_raw_parts_mut(base, room) };
        let (samples, rest) = all.split_at_mut(n * d);
        let log_q = rest.get_mut(..n).unwrap_or(&mut []);
        // SAFETY: see `Scratch::flow`.
        let fs = unsafe { &mut scratch.shared.flow };
        scratch.drawn = 0;
        let drawn = self.draw(n, seed, Sampler::OnePass, fs, samples, log_q)?;
        scratch.drawn = drawn;
        Ok((samples, log_q))
    }

    /// `n` draws into `samples`/`log_q` (physical units); returns how many draws were
    /// made. With bounds ([`Model::bounds`]) a draw outside them is rejected and drawn
    /// again in its own row, the generator running on (round after round over the
    /// rows still rejected, in row order), so every accepted draw keeps its row and
    /// its base noise; at most [`MAX_DRAWS_PER_SAMPLE`]` × n` draws, else
    /// [`InferError::OutsideBounds`]. `log_q` then gains `ln(drawn / n)`, the
    /// truncated posterior's normalisation at the measured acceptance rate.
    fn draw(
        &self,
        n: usize,
        seed: u64,
        sampler: Sampler,
        fs: &mut FlowScratch,
        samples: &mut [f32],
        log_q: &mut [f32],
    ) -> Result<usize, InferError> {
        let d = self.dim();
        check_buffers(n, d, samples.len(), log_q.len())?;
        let mut rng = Rng::new(seed);
        let plans = flow::plans(self);
        let short = InferError::Internal {
            what: "output buffers",
        };
        let samples = samples.get_mut(..n * d).ok_or(short)?;
        let log_q = log_q.get_mut(..n).ok_or(short)?;
        // −Σ ln std: the de-standardisation's constant Jacobian, once for every round.
        let log_std: f32 = self
            .payload()
            .biomarkers
            .iter()
            .map(|b| fastmath::ln(b.std))
            .fold(0.0, |a, v| a + v);
        flow::sample_batch(self, &plans, sampler, &mut rng, fs, samples, log_q)?;
        self.destandardise(samples, log_q, log_std);
        let bounds = self.bounds();
        if bounds.is_empty() {
            return Ok(n);
        }
        // A rejected row is marked by a NaN log density until a draw inside lands.
        let mut missing = mark_outside(samples, log_q, d, bounds);
        let mut drawn = n;
        let mut row = [0.0f32; crate::kernels::made::LANES * MAX_DIM];
        let mut lq = [0.0f32; crate::kernels::made::LANES];
        while missing > 0 {
            let mut k = 0;
            while k < n {
                // The next (up to LANES) rejected rows, drawn as one batch.
                let mut at = [0usize; crate::kernels::made::LANES];
                let mut m = 0;
                while k < n && m < crate::kernels::made::LANES {
                    if log_q.get(k).is_some_and(|v| v.is_nan()) {
                        at[m] = k;
                        m += 1;
                    }
                    k += 1;
                }
                if m == 0 {
                    break;
                }
                if drawn >= MAX_DRAWS_PER_SAMPLE.saturating_mul(n) {
                    return Err(InferError::OutsideBounds {
                        accepted: n - missing,
                        drawn,
                    });
                }
                let (rows, lqs) = (
                    row.get_mut(..m * d).ok_or(short)?,
                    lq.get_mut(..m).ok_or(short)?,
                );
                flow::sample_batch(self, &plans, sampler, &mut rng, fs, rows, lqs)?;
                self.destandardise(rows, lqs, log_std);
                drawn += m;
                for (r, &dst) in at.iter().take(m).enumerate() {
                    let new = rows.get(r * d..(r + 1) * d).ok_or(short)?;
                    if inside(new, bounds) {
                        samples
                            .get_mut(dst * d..(dst + 1) * d)
                            .ok_or(short)?
                            .copy_from_slice(new);
                        *log_q.get_mut(dst).ok_or(short)? = lqs.get(r).copied().ok_or(short)?;
                        missing -= 1;
                    }
                }
            }
        }
        if drawn > n {
            let c = fastmath::ln(drawn as f32 / n as f32);
            for lq in log_q.iter_mut() {
                *lq += c;
            }
        }
        Ok(drawn)
    }

    /// Standardised draws and their base log densities → physical units and
    /// physical-space log densities, in place (`log_std` = Σ ln std).
    fn destandardise(&self, samples: &mut [f32], log_q: &mut [f32], log_std: f32) {
        let d = self.dim();
        let bio = &self.payload().biomarkers;
        for (row, lq) in samples.chunks_exact_mut(d.max(1)).zip(log_q.iter_mut()) {
            let lz = *lq;
            let mut jac = -log_std;
            for (v, b) in row.iter_mut().zip(bio) {
                let phi = *v * b.std + b.mean;
                if b.log {
                    jac -= phi;
                    *v = fastmath::exp(phi);
                } else {
                    *v = phi;
                }
            }
            *lq = lz + jac;
        }
    }

    /// The whole posterior for one observation: [`Model::embed`] then
    /// [`Model::sample`] with `n` draws from `seed`.
    pub fn posterior(
        &self,
        windows: &[&[f32]],
        n: usize,
        seed: u64,
        scratch: &mut Scratch,
        samples: &mut [f32],
        log_q: &mut [f32],
    ) -> Result<PosteriorStats, InferError> {
        self.posterior_scalars(windows, &[], n, seed, scratch, samples, log_q)
    }

    /// [`Model::posterior`] of a model whose inputs hand context scalars
    /// ([`Model::embed_scalars`]).
    #[allow(clippy::too_many_arguments)]
    pub fn posterior_scalars(
        &self,
        windows: &[&[f32]],
        scalars: &[f32],
        n: usize,
        seed: u64,
        scratch: &mut Scratch,
        samples: &mut [f32],
        log_q: &mut [f32],
    ) -> Result<PosteriorStats, InferError> {
        check_buffers(n, self.dim(), samples.len(), log_q.len())?;
        let saturated_inputs = self.embed_scalars(windows, scalars, scratch)?;
        self.sample(n, seed, scratch, samples, log_q)?;
        Ok(PosteriorStats {
            samples: n,
            drawn: scratch.drawn,
            saturated_inputs,
        })
    }
}

/// Whether a draw lies inside every bound.
fn inside(row: &[f32], bounds: &[crate::format::Bound]) -> bool {
    row.iter()
        .zip(bounds)
        .all(|(v, b)| *v >= b.lo && *v <= b.hi)
}

/// Marks every row of `samples` outside `bounds` by a NaN `log_q`; returns how many.
fn mark_outside(
    samples: &[f32],
    log_q: &mut [f32],
    d: usize,
    bounds: &[crate::format::Bound],
) -> usize {
    let mut missing = 0;
    for (row, lq) in samples.chunks_exact(d.max(1)).zip(log_q.iter_mut()) {
        if !inside(row, bounds) {
            *lq = f32::NAN;
            missing += 1;
        }
    }
    missing
}

/// Window `i` has the model's length and only finite values.
fn check_window(i: usize, window: &[f32], len: usize) -> Result<(), InferError> {
    if window.len() != len {
        return Err(InferError::WrongWindowLength {
            signal: i,
            expected: len,
            got: window.len(),
        });
    }
    if let Some(index) = window.iter().position(|v| !v.is_finite()) {
        return Err(InferError::NonFinite { signal: i, index });
    }
    Ok(())
}

fn check_buffers(n: usize, d: usize, samples: usize, log_q: usize) -> Result<(), InferError> {
    if n == 0 {
        return Err(InferError::NoSamples);
    }
    if n > MAX_SAMPLES {
        return Err(InferError::TooManySamples {
            requested: n,
            limit: MAX_SAMPLES,
        });
    }
    if samples < n * d {
        return Err(InferError::BufferTooSmall {
            buffer: "samples",
            needed: n * d,
            got: samples,
        });
    }
    if log_q < n {
        return Err(InferError::BufferTooSmall {
            buffer: "log_q",
            needed: n,
            got: log_q,
        });
    }
    Ok(())
}

/// One biomarker's posterior summary (physical units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    /// Sample mean.
    pub mean: f32,
    /// Median (linear interpolation between order statistics).
    pub median: f32,
    /// 5 % quantile.
    pub q05: f32,
    /// 95 % quantile.
    pub q95: f32,
    /// Mode estimate: the value in the highest-density sample (the paper's).
    pub mode: f32,
}

/// Summaries of every biomarker, flow order.
pub type Summaries = heapless::Vec<Summary, MAX_DIM>;

/// Columns up to this many samples are sorted on the stack; longer ones use an exact
/// selection that needs no buffer.
const SORT_BUF: usize = 512;

/// Sorts `v` ascending: a least-significant-byte radix sort through `tmp` (at least
/// as long as `v`; a shorter one leaves `v` as it was). Four counting passes, each
/// skipped when every key has the same byte there: ~15 k instructions for 256 keys on
/// the Cortex-M4F where Shell's sort took ~45 k, in a few hundred bytes of flash.
fn radix_sort(v: &mut [u32], tmp: &mut [u32]) {
    let n = v.len();
    let Some(tmp) = tmp.get_mut(..n) else {
        return;
    };
    let (mut src, mut dst): (&mut [u32], &mut [u32]) = (v, tmp);
    let mut in_tmp = false;
    for shift in [0u32, 8, 16, 24] {
        let mut count = [0usize; 256];
        for &k in src.iter() {
            count[((k >> shift) & 0xFF) as usize] += 1;
        }
        if count.contains(&n) {
            continue;
        }
        let mut at = 0;
        for c in count.iter_mut() {
            let here = *c;
            *c = at;
            at += here;
        }
        for &k in src.iter() {
            let slot = &mut count[((k >> shift) & 0xFF) as usize];
            if let Some(d) = dst.get_mut(*slot) {
                *d = k;
            }
            *slot += 1;
        }
        core::mem::swap(&mut src, &mut dst);
        in_tmp = !in_tmp;
    }
    if in_tmp {
        // `src` holds the sorted keys and is `tmp`; `dst` is `v`.
        dst.copy_from_slice(src);
    }
}

/// Maps an f32 to a u32 whose unsigned order is the float total order.
fn key(v: f32) -> u32 {
    let b = v.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

fn unkey(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// The `r`-th smallest (0-based) of column `j` by bitwise selection on the keys.
fn select(samples: &[f32], n: usize, dim: usize, j: usize, r: usize) -> f32 {
    let col = |i: usize| key(samples.get(i * dim + j).copied().unwrap_or(0.0));
    let (mut prefix, mut rank) = (0u32, r);
    for bit in (0..32).rev() {
        let mask_hi = if bit == 31 {
            0
        } else {
            !((1u32 << (bit + 1)) - 1)
        };
        // Among keys matching the prefix so far, count those with this bit clear.
        let zeros = (0..n)
            .filter(|&i| {
                let k = col(i);
                k & mask_hi == prefix & mask_hi && k & (1 << bit) == 0
            })
            .count();
        if rank >= zeros {
            rank -= zeros;
            prefix |= 1 << bit;
        }
    }
    unkey(prefix)
}

fn quantile(sorted_at: &dyn Fn(usize) -> f32, n: usize, p: f32) -> f32 {
    let pos = p * (n - 1) as f32;
    let lo = libm::floorf(pos) as usize;
    let hi = (lo + 1).min(n - 1);
    let f = pos - lo as f32;
    let (a, b) = (sorted_at(lo), sorted_at(hi));
    a + (b - a) * f
}

/// Per-biomarker mean, median, 5 %/95 % quantiles and mode estimate of `n` samples
/// (`samples`: `n × dim`, `log_q`: `n`).
pub fn summarize(
    samples: &[f32],
    log_q: &[f32],
    n: usize,
    dim: usize,
) -> Result<Summaries, InferError> {
    if n == 0 {
        return Err(InferError::BadSummaryInput { what: "no samples" });
    }
    if dim == 0 || dim > MAX_DIM {
        return Err(InferError::BadSummaryInput {
            what: "dim must be 1..=16",
        });
    }
    if samples.len() < n * dim || log_q.len() < n {
        return Err(InferError::BadSummaryInput {
            what: "fewer values than n × dim samples and n log densities",
        });
    }
    let best = log_q
        .iter()
        .take(n)
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| k)
        .unwrap_or(0);
    let mut out = Summaries::new();
    let mut buf = [0u32; SORT_BUF];
    let mut tmp = [0u32; SORT_BUF];
    for j in 0..dim {
        let mut sum = 0.0f32;
        for i in 0..n {
            sum += samples.get(i * dim + j).copied().unwrap_or(0.0);
        }
        let mode = samples.get(best * dim + j).copied().unwrap_or(0.0);
        let (median, q05, q95) = if n <= SORT_BUF {
            // Sorted as keys (integer compares): the same order as `total_cmp`, and
            // `unkey` gives the same bits back.
            let col = buf.get_mut(..n).unwrap_or(&mut []);
            for (i, c) in col.iter_mut().enumerate() {
                *c = key(samples.get(i * dim + j).copied().unwrap_or(0.0));
            }
            radix_sort(col, &mut tmp);
            let col: &[u32] = col;
            let at = |i: usize| col.get(i).map_or(0.0, |&k| unkey(k));
            (
                quantile(&at, n, 0.5),
                quantile(&at, n, 0.05),
                quantile(&at, n, 0.95),
            )
        } else {
            let at = |i: usize| select(samples, n, dim, j, i);
            (
                quantile(&at, n, 0.5),
                quantile(&at, n, 0.05),
                quantile(&at, n, 0.95),
            )
        };
        let _ = out.push(Summary {
            mean: sum / n as f32,
            median,
            q05,
            q95,
            mode,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summaries_sort_and_select_agree() {
        let n = 700;
        let dim = 2;
        let mut rng = Rng::new(5);
        let s: [f32; 1400] = core::array::from_fn(|_| rng.normal());
        let lq: [f32; 700] = core::array::from_fn(|i| -(i as f32));
        let big = summarize(&s, &lq, n, dim).unwrap();
        // The same column through the sorting path (first 512 samples only differ).
        for j in 0..dim {
            let mut col: [f32; 700] = core::array::from_fn(|i| s[i * dim + j]);
            col.sort_unstable_by(|a, b| a.total_cmp(b));
            let at = |i: usize| col[i];
            assert_eq!(big[j].median, quantile(&at, n, 0.5));
            assert_eq!(big[j].q05, quantile(&at, n, 0.05));
            assert_eq!(big[j].q95, quantile(&at, n, 0.95));
            assert_eq!(big[j].mode, s[j]);
        }
        assert!(summarize(&s, &lq, 0, 2).is_err());
    }

    #[test]
    fn radix_sort_sorts() {
        let mut x = 0x9E37_79B9u32;
        for n in [0usize, 1, 2, 3, 7, 64, 255, 256, 512] {
            let mut v: std::vec::Vec<u32> = (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x % 97
                })
                .collect();
            let mut want = v.clone();
            want.sort_unstable();
            let mut tmp = std::vec![0u32; n];
            radix_sort(&mut v, &mut tmp);
            assert_eq!(v, want, "n = {n}");
            // Full-width keys: every pass runs, the result ends in `v`.
            let mut w: std::vec::Vec<u32> = (0..n)
                .map(|i| (i as u32).wrapping_mul(0x9E37_79B9) ^ x)
                .collect();
            let mut want = w.clone();
            want.sort_unstable();
            radix_sort(&mut w, &mut tmp);
            assert_eq!(w, want, "n = {n}, full keys");
        }
    }

    /// The on-stack path sorts keys: the same bits as sorting the floats by
    /// `total_cmp` (signed zeros, infinities and NaNs included).
    #[test]
    fn key_sort_equals_total_cmp_sort() {
        let mut rng = Rng::new(11);
        let special = [
            0.0f32,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        for (case, n) in [1usize, 2, 3, 20, 256, 511, 512].into_iter().enumerate() {
            let dim = 3;
            let s: std::vec::Vec<f32> = (0..n * dim)
                .map(|i| match (i + case) % 7 {
                    0 => special[(i / 7) % special.len()],
                    1 => f32::from_bits(rng.next_u32()),
                    _ => rng.normal(),
                })
                .collect();
            let lq: std::vec::Vec<f32> = (0..n).map(|i| -(i as f32)).collect();
            let got = summarize(&s, &lq, n, dim).unwrap();
            for j in 0..dim {
                let mut col: std::vec::Vec<f32> = (0..n).map(|i| s[i * dim + j]).collect();
                col.sort_unstable_by(|a, b| a.total_cmp(b));
                let at = |i: usize| col[i];
                for (g, p) in [(got[j].median, 0.5), (got[j].q05, 0.05), (got[j].q95, 0.95)] {
                    assert_eq!(
                        g.to_bits(),
                        quantile(&at, n, p).to_bits(),
                        "n {n} col {j} p {p}"
                    );
                }
            }
        }
    }
}
