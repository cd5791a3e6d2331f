//! Why inference refused or failed: the one error type of the inference path, at the
//! bottom of the module order (`crate` docs), so every stage can return it without
//! importing the stage that assembles them.

use core::fmt;

/// Why inference refused or failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InferError {
    /// Not one window per model input.
    WrongSignalCount {
        /// Model inputs.
        expected: usize,
        /// Windows given.
        got: usize,
    },
    /// A window of the wrong length.
    WrongWindowLength {
        /// Input index (model order).
        signal: usize,
        /// Samples per window.
        expected: usize,
        /// Samples given.
        got: usize,
    },
    /// A NaN or infinity in a window.
    NonFinite {
        /// Input index (model order).
        signal: usize,
        /// Sample index.
        index: usize,
    },
    /// Zero samples asked for.
    NoSamples,
    /// More samples than [`MAX_SAMPLES`](crate::limits::MAX_SAMPLES).
    TooManySamples {
        /// Asked for.
        requested: usize,
        /// Limit.
        limit: usize,
    },
    /// An output buffer too small for `n` samples.
    BufferTooSmall {
        /// `samples` or `log_q`.
        buffer: &'static str,
        /// Values needed.
        needed: usize,
        /// Values available.
        got: usize,
    },
    /// [`Model::sample`] before [`Model::embed`] on this scratch.
    NotEmbedded,
    /// Summaries of an inconsistent sample set.
    BadSummaryInput {
        /// What was wrong.
        what: &'static str,
    },
    /// [`Model::embed_stream`] without a finished window in [`Scratch::stream`].
    NoWindow,
    /// Not one context scalar per input that hands one (format 4).
    WrongScalarCount {
        /// Scalars the model takes.
        expected: usize,
        /// Scalars given.
        got: usize,
    },
    /// An input that hands a context scalar was embedded without it.
    MissingScalar {
        /// Input index (model order).
        signal: usize,
    },
    /// A context scalar that is NaN or infinite, or given for an input without one.
    BadScalar {
        /// Input index (model order).
        signal: usize,
    },
    /// Too few draws fell inside the model's bounds ([`Model::bounds`]): the
    /// posterior lies outside what the model was trained on.
    OutsideBounds {
        /// Draws inside the bounds.
        accepted: usize,
        /// Draws made.
        drawn: usize,
    },
    /// A shape the loader validated did not fit at run time (a bug, never a panic).
    Internal {
        /// Which buffer.
        what: &'static str,
    },
}

impl fmt::Display for InferError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::WrongSignalCount { expected, got } => {
                write!(f, "{got} window(s) given; the model takes {expected}")
            }
            Self::WrongWindowLength {
                signal,
                expected,
                got,
            } => write!(
                f,
                "window {signal} has {got} samples; the model takes {expected}"
            ),
            Self::NonFinite { signal, index } => {
                write!(f, "window {signal} sample {index} is not finite")
            }
            Self::NoSamples => write!(f, "at least one posterior sample is needed"),
            Self::TooManySamples { requested, limit } => {
                write!(f, "{requested} samples requested; at most {limit}")
            }
            Self::BufferTooSmall {
                buffer,
                needed,
                got,
            } => {
                write!(f, "{buffer} holds {got} values; {needed} needed")
            }
            Self::NotEmbedded => write!(f, "sample() called before embed() on this scratch"),
            Self::NoWindow => write!(f, "embed_stream() without a finished window in the stream"),
            Self::WrongScalarCount { expected, got } => {
                write!(
                    f,
                    "{got} context scalar(s) given; the model takes {expected}"
                )
            }
            Self::MissingScalar { signal } => {
                write!(f, "input {signal} hands a context scalar and none was set")
            }
            Self::OutsideBounds { accepted, drawn } => write!(
                f,
                "only {accepted} of {drawn} posterior draws fall inside the model's bounds: the input is outside what it was trained on"
            ),
            Self::BadScalar { signal } => write!(
                f,
                "input {signal}'s context scalar is not finite or the input takes none"
            ),
            Self::BadSummaryInput { what } => write!(f, "summaries: {what}"),
            Self::Internal { what } => write!(f, "internal error: {what}"),
        }
    }
}

#[cfg(feature = "export")]
impl std::error::Error for InferError {}
