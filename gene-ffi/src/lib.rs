//! # gene-ffi
//!
//! The C ABI of gene (`include/gene.h`, generated from this crate by the pinned cbindgen).
//!
//! Two ways to use GENE from C or C++:
//!
//! - **Online generator** (`gene_generator_*`, trains on the host): the simulator reports every
//!   state of an episode (`gene_generator_observe`) and its outcome
//!   (`gene_generator_end_episode`); every `T` episodes the handle trains a VAE and generates
//!   `T` start states; `gene_generator_next_start` says where the next episode starts. A
//!   validity callback lets the simulator refuse states it cannot start from. The trained model
//!   can be saved (`gene_generator_save_model`) for the inference path.
//! - **Inference only** (`gene_sampler_*`, `gene_model_info_get`, gene-core, no heap): a model
//!   blob, state buffers the caller fills, one caller-owned workspace; for firmware.
//!
//! Conventions (after rustls-ffi and regex's rure): every fallible function returns a
//! [`gene_result`]; arguments are the handle first, then inputs, then outputs; every buffer is
//! followed by its `size_t` length; outputs are written only on success (documented exceptions:
//! the needed size on `GENE_RESULT_BUFFER_TOO_SMALL`); a `const` handle is not changed;
//! `gene_last_error_message` describes the last failure on the calling thread. Every body runs
//! inside `catch_unwind`, so no panic crosses into C, and every pointer is checked for NULL.
//!
//! Thread safety is stated per type: a `gene_generator` is used by one thread at a time; the
//! `gene_sampler_*` and `gene_model_info_get` functions are reentrant (they share nothing but
//! their arguments); the last error message is per thread.
#![deny(missing_docs)]
// The C names (`gene_result`, `gene_config`, ...) are the API.
#![allow(non_camel_case_types)]

mod generator;
mod result;
mod sampler;

pub use generator::*;
pub use result::{gene_last_error_message, gene_result, gene_result_str};
pub use sampler::*;

/// The library version as a NUL-terminated string, e.g. `"0.3.0"`. Never NULL; static storage.
/// Compare it with the header's `GENE_VERSION_MAJOR` / `_MINOR` / `_PATCH` to check that the
/// library linked is the one compiled against. Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn gene_version() -> *const core::ffi::c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

#[cfg(test)]
mod tests {
    #[test]
    fn version_matches_cargo() {
        // SAFETY: gene_version returns a pointer to a static NUL-terminated string.
        let v = unsafe { core::ffi::CStr::from_ptr(super::gene_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}
