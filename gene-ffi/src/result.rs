//! Result codes, the per-thread last error message, and the two macros every entry point goes
//! through: [`ffi_boundary!`] (no panic crosses into C) and [`check_null!`].

use std::cell::RefCell;
use std::ffi::c_char;

use gene_host::starts::StartError;
use gene_host::vae::VaeError;

/// What a fallible gene function did. `GENE_RESULT_OK` is 0; every other value names one kind of
/// failure. Values are fixed and never reused: new codes get new numbers.
///
/// After a failure, `gene_last_error_message` gives a human-readable description, and the
/// object the call was made on is unchanged and stays usable.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(non_camel_case_types)]
pub enum gene_result {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullArgument = 1,
    /// A setting or argument is out of its documented range (T = 0, p > 1, k = 9, an unknown
    /// mode, ...).
    InvalidArgument = 2,
    /// A buffer length does not match the state size (or is not a multiple of it).
    DimensionMismatch = 3,
    /// A state holds NaN or ±infinity.
    NonFiniteState = 4,
    /// The caller's output buffer is too small; where a function has a `written` output it
    /// receives the size needed.
    BufferTooSmall = 5,
    /// The caller's workspace is smaller than `gene_sampler_workspace_size` says it must be.
    WorkspaceTooSmall = 6,
    /// Both state buffers are empty: there is nothing to model.
    EmptyBuffers = 7,
    /// Rejection sampling ran out of its draw budget (`max_tries_per_state · T`).
    TooManyRejections = 8,
    /// No model yet: the generator has not completed a refit.
    NoModel = 9,
    /// The model blob does not start with the `GENE` magic: it is not a model.
    ModelBadMagic = 10,
    /// The model blob was written by an unsupported format version.
    ModelUnsupportedVersion = 11,
    /// The model blob is shorter than its header says.
    ModelTruncated = 12,
    /// The model blob's checksum does not match: it was corrupted.
    ModelChecksumMismatch = 13,
    /// The model's shapes are not supported by this build (state size above 64, hidden sizes
    /// other than 32, 32, encoding dimension outside 1..=8).
    ModelShapeMismatch = 14,
    /// The model blob holds invalid values or is not well formed, or (from
    /// `gene_sampler_generate`) its weights, finite, overflow `f32` when it decodes a state.
    ModelMalformed = 15,
    /// VAE training failed during a refit (the episode was still recorded).
    TrainingFailed = 16,
    /// A bug: a Rust panic was caught at the boundary. Please report it.
    Panic = 17,
    /// An error this version of the C ABI has no code for (a newer gene-core error).
    Internal = 18,
    /// VAE training diverged during a refit: the loss, a weight or the reconstruction error
    /// became NaN or infinite, or the trained VAE decoded a start state to NaN or infinity
    /// (typically a learning rate too large for the data). The episode
    /// was still recorded, the previous starts are kept and the next period retries.
    TrainingDiverged = 19,
    /// A function was called on a generator handle while another call on the same handle was
    /// still running (from inside its validity callback): nothing was done.
    ReentrantCall = 20,
    /// The interrupt callback (`gene_generator_set_interrupt`) stopped a refit: the episode
    /// was still recorded, the buffers and the previous starts are kept and the next period
    /// retries.
    Interrupted = 21,
}

impl gene_result {
    /// The static NUL-terminated name of this code.
    pub(crate) fn name(self) -> &'static str {
        match self {
            gene_result::Ok => "GENE_RESULT_OK\0",
            gene_result::NullArgument => "GENE_RESULT_NULL_ARGUMENT\0",
            gene_result::InvalidArgument => "GENE_RESULT_INVALID_ARGUMENT\0",
            gene_result::DimensionMismatch => "GENE_RESULT_DIMENSION_MISMATCH\0",
            gene_result::NonFiniteState => "GENE_RESULT_NON_FINITE_STATE\0",
            gene_result::BufferTooSmall => "GENE_RESULT_BUFFER_TOO_SMALL\0",
            gene_result::WorkspaceTooSmall => "GENE_RESULT_WORKSPACE_TOO_SMALL\0",
            gene_result::EmptyBuffers => "GENE_RESULT_EMPTY_BUFFERS\0",
            gene_result::TooManyRejections => "GENE_RESULT_TOO_MANY_REJECTIONS\0",
            gene_result::NoModel => "GENE_RESULT_NO_MODEL\0",
            gene_result::ModelBadMagic => "GENE_RESULT_MODEL_BAD_MAGIC\0",
            gene_result::ModelUnsupportedVersion => "GENE_RESULT_MODEL_UNSUPPORTED_VERSION\0",
            gene_result::ModelTruncated => "GENE_RESULT_MODEL_TRUNCATED\0",
            gene_result::ModelChecksumMismatch => "GENE_RESULT_MODEL_CHECKSUM_MISMATCH\0",
            gene_result::ModelShapeMismatch => "GENE_RESULT_MODEL_SHAPE_MISMATCH\0",
            gene_result::ModelMalformed => "GENE_RESULT_MODEL_MALFORMED\0",
            gene_result::TrainingFailed => "GENE_RESULT_TRAINING_FAILED\0",
            gene_result::Panic => "GENE_RESULT_PANIC\0",
            gene_result::Internal => "GENE_RESULT_INTERNAL\0",
            gene_result::TrainingDiverged => "GENE_RESULT_TRAINING_DIVERGED\0",
            gene_result::ReentrantCall => "GENE_RESULT_REENTRANT_CALL\0",
            gene_result::Interrupted => "GENE_RESULT_INTERRUPTED\0",
        }
    }

    /// Every code, in value order (for `gene_result_str` and the tests).
    pub(crate) const ALL: [gene_result; 22] = [
        gene_result::Ok,
        gene_result::NullArgument,
        gene_result::InvalidArgument,
        gene_result::DimensionMismatch,
        gene_result::NonFiniteState,
        gene_result::BufferTooSmall,
        gene_result::WorkspaceTooSmall,
        gene_result::EmptyBuffers,
        gene_result::TooManyRejections,
        gene_result::NoModel,
        gene_result::ModelBadMagic,
        gene_result::ModelUnsupportedVersion,
        gene_result::ModelTruncated,
        gene_result::ModelChecksumMismatch,
        gene_result::ModelShapeMismatch,
        gene_result::ModelMalformed,
        gene_result::TrainingFailed,
        gene_result::Panic,
        gene_result::Internal,
        gene_result::TrainingDiverged,
        gene_result::ReentrantCall,
        gene_result::Interrupted,
    ];
}

impl From<gene_core::Error> for gene_result {
    fn from(e: gene_core::Error) -> Self {
        use gene_core::Error as E;
        match e {
            E::NonFiniteState { .. } => gene_result::NonFiniteState,
            E::DimensionMismatch { .. } => gene_result::DimensionMismatch,
            E::EmptyBuffers => gene_result::EmptyBuffers,
            E::InsufficientStorage { .. } => gene_result::WorkspaceTooSmall,
            E::InvalidParameter(_) => gene_result::InvalidArgument,
            E::TooManyRejections { .. } => gene_result::TooManyRejections,
            E::TruncatedModel => gene_result::ModelTruncated,
            E::BadMagic => gene_result::ModelBadMagic,
            E::UnsupportedVersion { .. } => gene_result::ModelUnsupportedVersion,
            E::ModelShapeMismatch { .. } => gene_result::ModelShapeMismatch,
            E::ChecksumMismatch => gene_result::ModelChecksumMismatch,
            E::MalformedModel | E::NonFiniteDecoding { .. } => gene_result::ModelMalformed,
            E::BufferTooSmall { .. } => gene_result::BufferTooSmall,
            E::Interrupted => gene_result::Interrupted,
            _ => gene_result::Internal,
        }
    }
}

impl From<&StartError> for gene_result {
    fn from(e: &StartError) -> Self {
        match e {
            StartError::DimensionMismatch { .. } => gene_result::DimensionMismatch,
            StartError::NonFiniteState { .. } => gene_result::NonFiniteState,
            StartError::InvalidConfig(_) => gene_result::InvalidArgument,
            StartError::Vae(VaeError::Diverged { .. }) => gene_result::TrainingDiverged,
            StartError::Vae(_) => gene_result::TrainingFailed,
            // The online generator trained this VAE itself: weights that decode to a
            // non-finite state mean its training went wrong, not a caller's blob.
            StartError::Core(gene_core::Error::NonFiniteDecoding { .. }) => {
                gene_result::TrainingDiverged
            }
            StartError::Core(c) => (*c).into(),
            StartError::Interrupted => gene_result::Interrupted,
            _ => gene_result::Internal,
        }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Record `message` as this thread's last error and return `code` (for `return fail(..)`).
pub(crate) fn fail(code: gene_result, message: impl std::fmt::Display) -> gene_result {
    LAST_ERROR.with(|m| {
        let mut m = m.borrow_mut();
        m.clear();
        use std::fmt::Write;
        // Writing to a String cannot fail.
        let _ = write!(m, "{message}");
    });
    code
}

/// [`fail`] with the code and message of a gene-core error.
pub(crate) fn fail_core(e: gene_core::Error) -> gene_result {
    fail(e.into(), e)
}

/// [`fail`] with the code and message of a GENE-loop error.
pub(crate) fn fail_start(e: &StartError) -> gene_result {
    fail(e.into(), e)
}

/// Run `f` with this thread's last error message.
pub(crate) fn with_last_error<T>(f: impl FnOnce(&str) -> T) -> T {
    LAST_ERROR.with(|m| f(&m.borrow()))
}

/// Wrap the body of an `extern "C"` function that returns [`gene_result`]: a panic inside it
/// becomes `GENE_RESULT_PANIC` (with its message as the last error) instead of unwinding into C.
macro_rules! ffi_boundary {
    ($body:block) => {{
        match ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(
            || -> $crate::result::gene_result { $body },
        )) {
            Ok(code) => code,
            Err(payload) => {
                let what = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                $crate::result::fail(
                    $crate::result::gene_result::Panic,
                    format_args!("internal panic (a bug in gene): {what}"),
                )
            }
        }
    }};
}

/// Return `GENE_RESULT_NULL_ARGUMENT` (naming the argument) if any of the pointers is NULL.
macro_rules! check_null {
    ($($p:ident),+ $(,)?) => {
        $(
            if $p.is_null() {
                return $crate::result::fail(
                    $crate::result::gene_result::NullArgument,
                    concat!("argument `", stringify!($p), "` is NULL"),
                );
            }
        )+
    };
}

pub(crate) use {check_null, ffi_boundary};

/// A slice of `len` elements at `ptr`. NULL is allowed only for `len == 0`; a length whose byte
/// size overflows is `GENE_RESULT_INVALID_ARGUMENT`.
///
/// # Safety
/// When non-NULL, `ptr` must point to `len` initialised elements valid for the call.
pub(crate) unsafe fn slice_in<'a, T>(
    ptr: *const T,
    len: usize,
    name: &str,
) -> Result<&'a [T], gene_result> {
    if len == 0 {
        return Ok(&[]);
    }
    if ptr.is_null() {
        return Err(fail(
            gene_result::NullArgument,
            format_args!("argument `{name}` is NULL with a length of {len}"),
        ));
    }
    if len
        .checked_mul(size_of::<T>())
        .is_none_or(|b| b > isize::MAX as usize)
    {
        return Err(fail(
            gene_result::InvalidArgument,
            format_args!("length of `{name}` ({len}) is too large"),
        ));
    }
    // SAFETY: non-NULL, the caller guarantees `len` valid elements, and the byte size fits
    // `isize` (checked above).
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// The mutable counterpart of [`slice_in`].
///
/// # Safety
/// When non-NULL, `ptr` must point to `len` writable elements, not aliased during the call.
pub(crate) unsafe fn slice_out<'a, T>(
    ptr: *mut T,
    len: usize,
    name: &str,
) -> Result<&'a mut [T], gene_result> {
    if len == 0 {
        return Ok(&mut []);
    }
    if ptr.is_null() {
        return Err(fail(
            gene_result::NullArgument,
            format_args!("argument `{name}` is NULL with a length of {len}"),
        ));
    }
    if len
        .checked_mul(size_of::<T>())
        .is_none_or(|b| b > isize::MAX as usize)
    {
        return Err(fail(
            gene_result::InvalidArgument,
            format_args!("length of `{name}` ({len}) is too large"),
        ));
    }
    // SAFETY: as in `slice_in`, and the caller guarantees exclusive access.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
}

/// A short static NUL-terminated description of a result code, e.g. `"GENE_RESULT_OK"`. Never
/// NULL; a value that is no code gives `"GENE_RESULT_UNKNOWN"`. (The argument is a plain
/// `uint32_t`, which `gene_result` is in C, so any value is safe to pass.) Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn gene_result_str(result: u32) -> *const c_char {
    let name = gene_result::ALL
        .iter()
        .find(|r| **r as u32 == result)
        .map_or("GENE_RESULT_UNKNOWN\0", |r| r.name());
    name.as_ptr().cast()
}

/// Copy this thread's last error message (from the most recent failed gene call on this thread)
/// into `buf` as a NUL-terminated string of `len` bytes at most; `*written` gets its length
/// without the NUL. An empty message means no call has failed on this thread yet.
///
/// `GENE_RESULT_BUFFER_TOO_SMALL` when `len` is not enough: `*written` then gets the number of
/// bytes `buf` needs (NUL included) and `buf` is untouched. `buf` may be NULL when `len` is 0
/// (to ask for the size). This call does not change the last error. Thread-safe (the message is
/// per thread).
///
/// # Safety
/// `buf` must point to `len` writable bytes (or be NULL with `len` 0); `written` must be valid
/// for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_last_error_message(
    buf: *mut c_char,
    len: usize,
    written: *mut usize,
) -> gene_result {
    // Failures of this function must not overwrite the message it reports.
    match std::panic::catch_unwind(|| {
        // The arguments first, so that the code does not depend on the message's length.
        if written.is_null() || (buf.is_null() && len > 0) {
            return gene_result::NullArgument;
        }
        with_last_error(|m| {
            let needed = m.len() + 1;
            if len < needed {
                // SAFETY: `written` is non-NULL and the caller guarantees it is writable.
                unsafe { *written = needed };
                return gene_result::BufferTooSmall;
            }
            // SAFETY: `buf` is non-NULL (`len >= needed > 0`) and holds `len >= needed` writable bytes; the message is valid UTF-8 and
            // does not overlap the caller's buffer.
            unsafe {
                std::ptr::copy_nonoverlapping(m.as_ptr(), buf.cast::<u8>(), m.len());
                *buf.add(m.len()) = 0;
                *written = m.len();
            }
            gene_result::Ok
        })
    }) {
        Ok(code) => code,
        Err(_) => gene_result::Panic,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_dense_and_named_after_themselves() {
        for (i, r) in gene_result::ALL.iter().enumerate() {
            assert_eq!(*r as u32, i as u32);
            // SAFETY: gene_result_str returns a static NUL-terminated string.
            let s = unsafe { std::ffi::CStr::from_ptr(gene_result_str(i as u32)) };
            assert_eq!(s.to_bytes_with_nul(), r.name().as_bytes());
        }
        // SAFETY: as above.
        let s = unsafe { std::ffi::CStr::from_ptr(gene_result_str(1000)) };
        assert_eq!(s.to_str().unwrap(), "GENE_RESULT_UNKNOWN");
    }

    #[test]
    fn a_panic_becomes_a_result_code_with_a_message() {
        fn boom() -> gene_result {
            ffi_boundary!({
                let v: Vec<u8> = Vec::new();
                if v.is_empty() {
                    panic!("deliberate");
                }
                gene_result::Ok
            })
        }
        assert_eq!(boom(), gene_result::Panic);
        assert!(with_last_error(|m| m.contains("deliberate")));
    }
}
