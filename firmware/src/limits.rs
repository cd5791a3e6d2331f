//! Compile-time limits: every `.ctm` model is validated against them at load, and
//! they size [`crate::Scratch`] (no heap anywhere).

/// Input signals of one model (apw, ppg, bcg).
pub const MAX_SIGNALS: usize = 3;
/// Samples per model window.
pub const WINDOW_LEN: usize = cardiotwin_shared::WINDOW_LEN;
/// Convolutions per signal CNN.
pub const MAX_CONVS: usize = 6;
/// Channels of any convolution.
pub const MAX_CHANNELS: usize = 64;
/// Convolution kernel size.
pub const MAX_KERNEL: usize = 5;
/// Convolution stride.
pub const MAX_STRIDE: usize = 4;
/// Max-pool kernel.
pub const MAX_POOL: usize = 8;
/// One convolution's `kernel × c_in` patch.
pub const MAX_PATCH: usize = MAX_KERNEL * MAX_CHANNELS;
/// int16 activation arena of one CNN, in elements (24 KiB): each stage reads its input
/// from the back and writes its output from the front, overlapping where the writes stay behind the
/// reads (the first convolution is computed row by row, so its output is never
/// stored whole). See [`crate::model::stage_fits`].
pub const ACT_ARENA: usize = 12 * 1024;
/// Weights of one convolution widened to int16 for the DSP kernel (padded to groups
/// of 4 output channels and patches of a multiple of 4).
pub const MAX_CONV_W16: usize = 5 * 1024;
/// Concatenated CNN features of all signals.
pub const MAX_FEATURES: usize = 2048;
/// Outputs of the context projection (int16).
pub const MAX_CONTEXT: usize = 256;
/// Biomarkers (flow variables).
pub const MAX_DIM: usize = 16;
/// MAF transforms.
pub const MAX_TRANSFORMS: usize = 8;
/// Masked layers before a MADE's output layer (its input layer included).
pub const MAX_MADE_LAYERS: usize = 4;
/// Units of any MADE hidden layer.
pub const MAX_HIDDEN: usize = 256;
/// Draws per kept posterior sample before a model with bounds gives up
/// ([`crate::InferError::OutsideBounds`]): an acceptance rate below 1/16 means the
/// posterior lies mostly outside what the model was trained on.
pub const MAX_DRAWS_PER_SAMPLE: usize = 16;
/// Records in a format-4 extension.
pub const MAX_RECORDS: usize = 4;
/// Bytes of a biomarker name or unit.
pub const MAX_NAME: usize = 32;
/// Posterior draws one call may ask for (the caller's buffers hold them).
pub const MAX_SAMPLES: usize = 1 << 20;

/// Context terms of all transforms' input layers (the flow's precomputed context
/// products, [`crate::flow::Context`]).
pub const MAX_CTX_TERMS: usize = 1024;
