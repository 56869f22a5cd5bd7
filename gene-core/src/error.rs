//! The one error type of gene-core: every bad input maps to a variant, nothing panics.

use core::fmt;

/// Everything that can go wrong in gene-core. Each variant names the bad input; the object
/// that returned it is left exactly as it was before the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Error {
    /// A state (or encoding) held NaN or ±inf in component `index`.
    NonFiniteState {
        /// The first non-finite component.
        index: usize,
    },
    /// A state slice had `got` components where `expected` were required.
    DimensionMismatch {
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// Both buffers (failed and successful states) are empty: there is nothing to model.
    EmptyBuffers,
    /// The caller asked for `requested` items but the storage holds only `capacity`.
    InsufficientStorage {
        /// Items asked for.
        requested: usize,
        /// Items the storage can hold.
        capacity: usize,
    },
    /// A parameter is out of its documented range (bandwidth ≤ 0, ε < 0, T = 0, ...).
    InvalidParameter(&'static str),
    /// Rejection sampling accepted only `accepted` of the `requested` encodings within its
    /// budget of `tries` draws.
    TooManyRejections {
        /// Encodings accepted before the budget ran out.
        accepted: usize,
        /// Encodings asked for.
        requested: usize,
        /// Draws made.
        tries: usize,
    },
    /// The model blob ended before the model did.
    TruncatedModel,
    /// The model blob does not start with the `GENE` magic: it is not a model.
    BadMagic,
    /// The model blob was written by an unsupported format version.
    UnsupportedVersion {
        /// The version this build reads.
        supported: u16,
        /// The version in the blob.
        found: u16,
    },
    /// The model blob is for other shapes than the type it is loaded into.
    ModelShapeMismatch {
        /// Which shape differs ("state_dim", "latent_dim", "hidden1", "hidden2").
        field: &'static str,
        /// The size of the type.
        expected: u32,
        /// The size in the blob.
        found: u32,
    },
    /// The model blob's checksum does not match its contents: it was corrupted.
    ChecksumMismatch,
    /// The model blob is not valid postcard, or holds invalid values (NaN weights, ...).
    MalformedModel,
    /// The VAE decoded an accepted encoding to a state with NaN or ±inf in component `index`:
    /// the model's weights (finite, so it loaded) overflow `f32` on the way out. Nothing was
    /// generated; such a model cannot be used.
    NonFiniteDecoding {
        /// The first non-finite component of the decoded state.
        index: usize,
    },
    /// The output buffer for a serialised model is too small.
    BufferTooSmall {
        /// Bytes required.
        required: usize,
    },
    /// The caller's check said stop ([`crate::generate_interruptible`]); nothing was
    /// generated.
    Interrupted,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::NonFiniteState { index } => {
                write!(f, "state component {index} is NaN or infinite")
            }
            Error::DimensionMismatch { expected, got } => {
                write!(f, "expected {expected} components, got {got}")
            }
            Error::EmptyBuffers => f.write_str("both state buffers are empty"),
            Error::InsufficientStorage {
                requested,
                capacity,
            } => {
                write!(
                    f,
                    "asked for {requested} items but the storage holds {capacity}"
                )
            }
            Error::InvalidParameter(what) => write!(f, "invalid parameter: {what}"),
            Error::TooManyRejections {
                accepted,
                requested,
                tries,
            } => write!(
                f,
                "rejection sampling accepted {accepted} of {requested} encodings in {tries} tries"
            ),
            Error::TruncatedModel => f.write_str("model blob is truncated"),
            Error::BadMagic => f.write_str("not a gene model blob (bad magic)"),
            Error::UnsupportedVersion { supported, found } => write!(
                f,
                "model format version {found} is not supported (this build reads {supported})"
            ),
            Error::ModelShapeMismatch {
                field,
                expected,
                found,
            } => {
                write!(f, "model {field} is {found}, expected {expected}")
            }
            Error::ChecksumMismatch => f.write_str("model blob checksum mismatch (corrupted)"),
            Error::MalformedModel => f.write_str("model blob is malformed"),
            Error::NonFiniteDecoding { index } => write!(
                f,
                "the model decoded a state with a non-finite component {index}: its weights \
                 overflow f32"
            ),
            Error::BufferTooSmall { required } => {
                write!(f, "output buffer too small: {required} bytes required")
            }
            Error::Interrupted => f.write_str("generation interrupted by the caller's check"),
        }
    }
}

impl core::error::Error for Error {}

/// Result alias of gene-core.
pub type Result<T> = core::result::Result<T, Error>;

/// The index of the first non-finite component of `x`, as an error.
pub(crate) fn check_finite(x: &[f32]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFiniteState { index }),
        None => Ok(()),
    }
}
