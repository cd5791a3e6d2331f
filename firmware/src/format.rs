//! The `.ctm` container and payload (`docs/design.md`, "File formats").
//!
//! Container, little-endian: `b"CTM1"` magic, `u16` format version, `u32` payload
//! length, `u32` CRC32 (IEEE) of the payload, then the postcard payload
//! ([`Payload`]). Every array in the payload is a byte string read in place
//! ([`Le`]); lists have fixed capacities ([`crate::limits`]).
//!
//! Version 4 is the version-3 payload followed by an [`Extension`]: a list of tagged
//! records ([`Record::Inputs`]: each input's window conditioning and the
//! int16 quantiser of the scalar it hands to the flow's context; [`Record::Bounds`]:
//! the bounds every posterior draw must stay inside; [`Record::Guard`]: the
//! out-of-distribution guard on the flow's context). A version-3 file
//! has no extension and loads as it always did; the exporter writes version 3
//! whenever no record is needed, so older models and their digests stay valid. A new
//! record kind is a new variant at the end: files written before it still decode.
//!
//! Quantisation conventions (the loader checks every shape against them):
//! - activations of the CNN (its input included) are int16 (version 3; ReLU outputs
//!   `0..=32767`), channel-last `[time][channel]`: int8 resolves only ~1/127 of a
//!   range, too coarse for a level the posterior pins to ~0.5 % (MAP from the APW,
//!   which keeps its baseline), and `SMLAD` multiplies int16 activations natively;
//!   weights int8
//!   `[out][k][in]` (patch order), symmetric per output channel; biases int32 in the
//!   accumulator's units; requantisation `(acc·mult + 2^(shift−1)) >> shift`
//!   ([`crate::kernels::requant`]), ReLU fused by clamping to `0..=32767`; the
//!   convolutions' and MADE layers' shifts are 33..=62 (version 2), so the device
//!   requantises with `SMULL`/`ADD`/`ASR` ([`crate::kernels::requant::requant_fast`]);
//! - CNN features (int16) are concatenated `[signal][time][channel]`; the projection
//!   (if any) gives an int16 context, otherwise the features are the context;
//! - MADE hidden units are sorted by degree, so each masked row is a prefix of the
//!   previous layer: its length follows from the degrees and only the prefix is
//!   stored. Hidden activations are int16 (ReLU, `0..=32767`), the flow variables
//!   int16 with a per-transform scale; the shifts and log-scales come out in f32.

use crate::le::{Le, Text};
use crate::limits::{
    MAX_CONVS, MAX_DIM, MAX_MADE_LAYERS, MAX_RECORDS, MAX_SIGNALS, MAX_TRANSFORMS,
};
use cardiotwin_shared::{Conditioning, SignalConfig, SignalKind};
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// File magic.
pub const MAGIC: [u8; 4] = *b"CTM1";
/// Newest payload format version this firmware reads (it reads
/// [`OLDEST_FORMAT_VERSION`] too).
pub const FORMAT_VERSION: u16 = 4;
/// Oldest payload format version this firmware reads (no extension).
pub const OLDEST_FORMAT_VERSION: u16 = 3;
/// Magic + version + length + CRC32.
pub const HEADER_LEN: usize = 14;

/// CRC32 lookup table (reflected polynomial 0xEDB88320), built at compile time:
/// 1 KiB of flash instead of a 16 KiB slicing table.
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC32 (IEEE 802.3, as zlib) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        let i = usize::from((c as u8) ^ b);
        c = CRC_TABLE.get(i).copied().unwrap_or(0) ^ (c >> 8);
    }
    !c
}

/// The 14-byte header of a version-3 `payload`.
pub fn header(payload: &[u8]) -> [u8; HEADER_LEN] {
    header_v(payload, OLDEST_FORMAT_VERSION)
}

/// The 14-byte header of a `payload` of format `version`.
pub fn header_v(payload: &[u8], version: u16) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[0..4].copy_from_slice(&MAGIC);
    h[4..6].copy_from_slice(&version.to_le_bytes());
    h[6..10].copy_from_slice(&(payload.len() as u32).to_le_bytes());
    h[10..14].copy_from_slice(&crc32(payload).to_le_bytes());
    h
}

/// One model input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Input {
    /// Which signal.
    pub kind: SignalKind,
    /// Its preprocessing (the shared crate's; affine scaling included).
    pub config: SignalConfig,
    /// int16 input quantiser: `q = clamp(rint(y · inv_scale), −32767, 32767)`.
    pub inv_scale: f32,
}

/// Per-output-channel fixed-point requantisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Requant<'a> {
    /// Multipliers, `0..2^31`.
    #[serde(borrow)]
    pub mult: Le<'a, i32>,
    /// Right shifts, `0..=62`.
    #[serde(borrow)]
    pub shift: Le<'a, u8>,
}

/// A quantised convolution (no padding, ReLU fused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Conv<'a> {
    /// Input channels.
    pub c_in: u16,
    /// Output channels.
    pub c_out: u16,
    /// Kernel size.
    pub kernel: u8,
    /// Stride.
    pub stride: u8,
    /// int8 `[out][k][in]`.
    #[serde(borrow)]
    pub weight: Le<'a, i8>,
    /// int32 `[out]`, accumulator units.
    #[serde(borrow)]
    pub bias: Le<'a, i32>,
    /// Accumulator → int16 output (ReLU).
    #[serde(borrow)]
    pub requant: Requant<'a>,
}

/// One signal's CNN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cnn<'a> {
    /// Convolutions in order.
    #[serde(borrow)]
    pub convs: Vec<Conv<'a>, MAX_CONVS>,
    /// int8 max-pool (kernel = stride) after this many convolutions.
    pub pool_after: u8,
    /// Max-pool kernel.
    pub pool_kernel: u8,
}

/// A dense layer with an int16 output (no activation): the context projection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Linear<'a> {
    /// Inputs.
    pub d_in: u16,
    /// Outputs.
    pub d_out: u16,
    /// int8 `[out][in]`.
    #[serde(borrow)]
    pub weight: Le<'a, i8>,
    /// int32 `[out]`, accumulator units.
    #[serde(borrow)]
    pub bias: Le<'a, i32>,
    /// Accumulator → int16 output (saturating).
    #[serde(borrow)]
    pub requant: Requant<'a>,
}

/// One masked MADE layer over degree-sorted units (ReLU, int16 output).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MadeLayer<'a> {
    /// Degree of each unit, non-decreasing, `0..D`.
    #[serde(borrow)]
    pub degrees: Le<'a, u8>,
    /// int8 prefix rows, concatenated.
    #[serde(borrow)]
    pub weight: Le<'a, i8>,
    /// int32 `[units]` (for the input layer: both biases are in the context term).
    #[serde(borrow)]
    pub bias: Le<'a, i32>,
    /// Accumulator → int16 hidden unit.
    #[serde(borrow)]
    pub requant: Requant<'a>,
}

/// One MADE conditioner, quantised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Made<'a> {
    /// Flow variables → int16: `q = clamp(rint(x · x_inv_scale), ±32767)`.
    pub x_inv_scale: f32,
    /// Input degrees (exactly `1..=D`).
    #[serde(borrow)]
    pub input_degrees: Le<'a, u8>,
    /// The input layer (`D → H₁`) and the hidden layers.
    #[serde(borrow)]
    pub layers: Vec<MadeLayer<'a>, MAX_MADE_LAYERS>,
    /// Context layer int8 `[H₁][context]` (full, unmasked).
    #[serde(borrow)]
    pub context_weight: Le<'a, i8>,
    /// Context accumulator → input-layer accumulator units (int32, saturating).
    #[serde(borrow)]
    pub context_requant: Requant<'a>,
    /// Output degrees (exactly `(i mod D) + 1` for `i < 2D`).
    #[serde(borrow)]
    pub output_degrees: Le<'a, u8>,
    /// Output prefix rows (μ rows then log-scale rows), int8, concatenated.
    #[serde(borrow)]
    pub output_weight: Le<'a, i8>,
    /// int32 `[2D]`, accumulator units.
    #[serde(borrow)]
    pub output_bias: Le<'a, i32>,
    /// f32 `[2D]`: value = (acc + bias) · scale.
    #[serde(borrow)]
    pub output_scale: Le<'a, f32>,
}

/// The flow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Flow<'a> {
    /// Variables D.
    pub dim: u8,
    /// Soft log-scale bound B: α = B·tanh(a/B).
    pub log_scale_bound: f32,
    /// Context size.
    pub context: u16,
    /// Largest context magnitude (32767: int16 features or projection).
    pub context_qmax: u16,
    /// Conditioners, data → noise order.
    #[serde(borrow)]
    pub transforms: Vec<Made<'a>, MAX_TRANSFORMS>,
    /// `perms[t]`: `x'_j = x_{perm[j]}` between transforms t and t + 1.
    #[serde(borrow)]
    pub perms: Vec<Le<'a, u8>, MAX_TRANSFORMS>,
}

/// One biomarker's name, unit and de-standardisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Biomarker<'a> {
    /// Key (e.g. `co`).
    #[serde(borrow)]
    pub name: Text<'a>,
    /// Unit (e.g. `L/min`).
    #[serde(borrow)]
    pub unit: Text<'a>,
    /// Standardised on the log scale.
    pub log: bool,
    /// z = (g(θ) − mean) / std.
    pub mean: f32,
    /// See `mean`.
    pub std: f32,
}

/// The whole model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Payload<'a> {
    /// Samples per input window.
    pub window_len: u16,
    /// Inputs, model order.
    pub inputs: Vec<Input, MAX_SIGNALS>,
    /// One CNN per input.
    #[serde(borrow)]
    pub cnns: Vec<Cnn<'a>, MAX_SIGNALS>,
    /// Context projection of the concatenated features, if any.
    #[serde(borrow)]
    pub projection: Option<Linear<'a>>,
    /// The flow.
    #[serde(borrow)]
    pub flow: Flow<'a>,
    /// Biomarkers, flow order.
    #[serde(borrow)]
    pub biomarkers: Vec<Biomarker<'a>, MAX_DIM>,
}

/// How one input's window is conditioned before the affine scaling, and the int16
/// quantiser of the context scalar it hands over (format 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputConditioning {
    /// The shared crate's conditioning (condition and scalar standardisation).
    pub conditioning: Conditioning,
    /// Scalar quantiser: `q = clamp(rint(s · scalar_inv_scale), −32767, 32767)`
    /// (unused when the condition hands no scalar).
    pub scalar_inv_scale: f32,
}

impl InputConditioning {
    /// No conditioning, no scalar (every input of a version-3 model).
    pub const KEEP: InputConditioning = InputConditioning {
        conditioning: Conditioning::KEEP,
        scalar_inv_scale: 1.0,
    };
}

/// Hard bounds on one biomarker's posterior draws, physical units: a draw outside
/// the bounds of any biomarker is rejected and drawn again.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bound {
    /// Lowest value a draw may take.
    pub lo: f32,
    /// Highest value a draw may take.
    pub hi: f32,
}

/// The out-of-distribution guard: the Mahalanobis distance of an observation's flow
/// context from the contexts of the training windows, `d² = Σ_k y_k²` with
/// `y_k = row_scale[k] · Σ_{j≤k} whiten[k][j] · (x_j − mean[j])`, `x` the int16
/// context (projection output, or the features without one) as plain numbers and
/// `whiten` the inverse Cholesky factor of the training contexts' covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Guard<'a> {
    /// Mean context of the training windows `[C]`.
    #[serde(borrow)]
    pub mean: Le<'a, f32>,
    /// Lower-triangular rows of the whitening matrix, packed (`C(C+1)/2` int8).
    #[serde(borrow)]
    pub whiten: Le<'a, i8>,
    /// Scale of each whitening row `[C]`.
    #[serde(borrow)]
    pub row_scale: Le<'a, f32>,
    /// `d²` above which the observation lies outside the training windows (set on
    /// held-out simulations at the false-alarm rate below).
    pub threshold: f32,
    /// The false-alarm rate the threshold was set at, on held-out simulations.
    pub false_alarm: f32,
}

/// One record of the format-4 extension (the loader decodes the records by their
/// variant index, `crate::model`'s `TAG_*`: keep the order, append new kinds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Record<'a> {
    /// Per input (model order): its conditioning. The scalars go to the
    /// concatenated features after every CNN's features, in input order.
    Inputs(Vec<InputConditioning, MAX_SIGNALS>),
    /// Per biomarker (flow order): the bounds its draws must stay inside (the
    /// prior's support for a prior parameter, the training range widened by a
    /// margin for the others).
    Bounds(Vec<Bound, MAX_DIM>),
    /// The out-of-distribution guard on the flow's context.
    #[serde(borrow)]
    Guard(Guard<'a>),
}

/// The format-4 extension after the version-3 payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Extension<'a> {
    /// Records, each kind at most once.
    #[serde(borrow)]
    pub records: Vec<Record<'a>, MAX_RECORDS>,
}
