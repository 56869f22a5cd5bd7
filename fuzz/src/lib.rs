//! Shared pieces of the fuzz targets: real model blobs to mutate (trained once per process
//! through the C ABI, as a simulator would make them), the checksum fix-up that lets mutations
//! reach the checks behind the CRC, and the oracle on result codes.

use std::sync::OnceLock;

use gene_ffi::*;

/// Model shapes `(state_dim, latent_dim)` the targets train seed blobs for: the smallest compiled
/// class, a padded one and a 37-D-like one.
pub const SHAPES: [(usize, usize); 3] = [(2, 1), (3, 2), (17, 5)];

/// A result code no input may produce: a panic caught at the boundary or an internal error are
/// bugs, whatever the input.
pub fn check_code(code: gene_result, call: &str) {
    assert!(
        !matches!(code, gene_result::Panic | gene_result::Internal),
        "{call} returned {code:?}: a bug, not bad input"
    );
}

/// Panic (a finding) unless `code` is `Ok`.
fn expect_ok(code: gene_result, call: &str) {
    assert_eq!(code, gene_result::Ok, "{call} on the seed generator");
}

/// `gene_config_default(state_dim)`; `state_dim` must be in 1..=64.
pub fn default_config(state_dim: usize) -> gene_config {
    let mut cfg = std::mem::MaybeUninit::<gene_config>::uninit();
    // SAFETY: `cfg` is valid for a write of one config.
    expect_ok(
        unsafe { gene_config_default(state_dim, cfg.as_mut_ptr()) },
        "config_default",
    );
    // SAFETY: written by `gene_config_default` (it returned Ok).
    unsafe { cfg.assume_init() }
}

/// A model blob trained on a deterministic walk of `state_dim` components with `latent_dim`
/// encodings, by the online generator's first refit.
fn train_blob(state_dim: usize, latent_dim: usize) -> Vec<u8> {
    let mut cfg = default_config(state_dim);
    cfg.period = 8;
    cfg.latent_dim = latent_dim;
    cfg.vae_epochs = 2;
    let mut g: *mut gene_generator = std::ptr::null_mut();
    // SAFETY: valid config and out pointer.
    expect_ok(unsafe { gene_generator_new(&cfg, &mut g) }, "generator_new");
    let mut state = vec![0.0f32; state_dim];
    for episode in 0..cfg.period {
        for t in 0..12 {
            for (i, x) in state.iter_mut().enumerate() {
                *x = ((episode * 7 + t * (i + 1)) % 13) as f32 / 13.0 - 0.5 * i as f32;
            }
            // SAFETY: live handle, `state` holds `state_dim` floats.
            expect_ok(
                unsafe { gene_generator_observe(g, state.as_ptr(), state_dim) },
                "observe",
            );
        }
        // SAFETY: live handle.
        expect_ok(
            unsafe { gene_generator_end_episode(g, episode % 3 == 0) },
            "end_episode",
        );
    }
    let mut len = 0usize;
    // SAFETY: live handle; a NULL buffer of length 0 asks for the size.
    let code = unsafe { gene_generator_save_model(g, std::ptr::null_mut(), 0, &mut len) };
    assert_eq!(code, gene_result::BufferTooSmall, "save_model size query");
    let mut blob = vec![0u8; len];
    // SAFETY: live handle; `blob` holds `len` bytes.
    expect_ok(
        unsafe { gene_generator_save_model(g, blob.as_mut_ptr(), len, &mut len) },
        "save_model",
    );
    // SAFETY: a live handle from `gene_generator_new`, freed once.
    unsafe { gene_generator_free(g) };
    blob
}

/// The seed blob for `SHAPES[i % SHAPES.len()]`, trained on first use.
pub fn seed_blob(i: usize) -> &'static [u8] {
    static BLOBS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    let blobs = BLOBS.get_or_init(|| SHAPES.iter().map(|&(s, k)| train_blob(s, k)).collect());
    &blobs[i % blobs.len()]
}

/// Rewrite the trailing CRC-32 so a mutated blob passes the checksum and reaches the checks
/// after it (shapes, values, trailing bytes).
pub fn fix_crc(blob: &mut [u8]) {
    if blob.len() >= 4 {
        let n = blob.len();
        let crc = gene_core::model::crc32(&blob[..n - 4]);
        blob[n - 4..].copy_from_slice(&crc.to_le_bytes());
    }
}
