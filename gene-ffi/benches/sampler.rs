//! The C sampler (`gene_sampler_generate`) at `k = 5` with and without KDE storage
//! (`gene_sampler_config.kde_grid_nodes`), through the C ABI, in one run.
//!
//! Two synthetic models of the same shape (6-component states, compiled 8, `k = 5`, hidden 32,
//! 32), their weights one fixed pattern scaled: `collapsed` (scale 0.01: every encoding within a
//! bandwidth or so of the others, what a β = 1 VAE gives, where the exact tree sums nearly every
//! encoding for every candidate) and `spread` (scale 1.5: encodings over many bandwidths). Each
//! generates 1,000 starts (`|Z|` = 10,000 candidates) from 20,000 failed and 4,000 successful
//! states, as a GENE refit at the reference settings does, with no storage (the exact tree, the
//! old path for `k ≥ 2`) and with 262,144 values a KDE (2 MiB, what gene's online generator
//! lends): the expansion for the collapsed model, the tree's bounding boxes for the spread one.
//! Prints one JSON line per case: the best of 5 calls of each (alternating), the speed-up and
//! whether the two outputs are equal bit for bit (they must be on the tree; within the KDE's
//! `1e-6 · sup f` the expansion may accept other candidates).
//!
//! Run: `cargo bench -p gene-ffi --bench sampler`.

use std::time::Instant;

use gene_core::Model;
use gene_core::kde::Bandwidth;
use gene_ffi::{
    gene_result, gene_sampler_config, gene_sampler_config_default, gene_sampler_generate,
    gene_sampler_workspace_size,
};

const DIM: usize = 6;
const FAILED: usize = 20_000;
const SUCCESSFUL: usize = 4_000;
const COUNT: usize = 1_000;
const STORAGE: usize = 1 << 18;

fn blob(scale: f32) -> Vec<u8> {
    let params: Vec<f32> = (0..gene_core::Vae::<8, 5, 32, 32>::params_len(DIM))
        .map(|i| (i as f32 * 0.37).sin() * scale)
        .collect();
    let vae = gene_core::Vae::from_embedded_params(DIM, &[0.0; DIM], &[1.0; DIM], &params);
    let model = Model::<8, 5, 32, 32> {
        vae: vae.expect("valid parameters"),
        bandwidth: Bandwidth::DEFAULT,
    };
    let mut blob = vec![0u8; model.blob_len_embedded(DIM)];
    model.to_blob_embedded(DIM, &mut blob).expect("room");
    blob
}

/// One call with `nodes` values of storage a KDE: milliseconds and the output.
fn generate(blob: &[u8], failed: &[f32], successful: &[f32], nodes: usize) -> (f64, Vec<f32>) {
    let mut cfg = std::mem::MaybeUninit::<gene_sampler_config>::uninit();
    // SAFETY: valid for a write.
    let r = unsafe { gene_sampler_config_default(COUNT, cfg.as_mut_ptr()) };
    assert_eq!(r, gene_result::Ok);
    // SAFETY: written on success.
    let mut cfg = unsafe { cfg.assume_init() };
    cfg.kde_grid_nodes = nodes;
    let mut ws_len = 0usize;
    // SAFETY: valid pointers and lengths.
    let r = unsafe {
        gene_sampler_workspace_size(
            blob.as_ptr(),
            blob.len(),
            FAILED,
            SUCCESSFUL,
            &cfg,
            &mut ws_len,
        )
    };
    assert_eq!(r, gene_result::Ok);
    let mut ws = vec![0u8; ws_len];
    let mut out = vec![0.0f32; COUNT * DIM];
    let t = Instant::now();
    // SAFETY: valid pointers and lengths; the report may be NULL.
    let r = unsafe {
        gene_sampler_generate(
            blob.as_ptr(),
            blob.len(),
            failed.as_ptr(),
            failed.len(),
            successful.as_ptr(),
            successful.len(),
            DIM,
            &cfg,
            ws.as_mut_ptr(),
            ws.len(),
            out.as_mut_ptr(),
            out.len(),
            std::ptr::null_mut(),
        )
    };
    let ms = t.elapsed().as_secs_f64() * 1e3;
    assert_eq!(r, gene_result::Ok);
    (ms, out)
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return; // `cargo test` runs benches once without `--bench`: nothing to check here.
    }
    let state = |j: usize| ((j * 7919) % 1000) as f32 / 1e3;
    let failed: Vec<f32> = (0..FAILED * DIM).map(state).collect();
    let successful: Vec<f32> = (0..SUCCESSFUL * DIM).map(|j| state(j + 17) * 0.5).collect();
    for (case, scale) in [("collapsed", 0.01f32), ("spread", 1.5)] {
        let blob = blob(scale);
        let (mut exact, mut stored) = (f64::INFINITY, f64::INFINITY);
        let (mut out_exact, mut out_stored) = (Vec::new(), Vec::new());
        for _ in 0..5 {
            let (ms, out) = generate(&blob, &failed, &successful, 0);
            exact = exact.min(ms);
            out_exact = out;
            let (ms, out) = generate(&blob, &failed, &successful, STORAGE);
            stored = stored.min(ms);
            out_stored = out;
        }
        println!(
            "{{\"case\":\"{case}\",\"k\":5,\"failed\":{FAILED},\"successful\":{SUCCESSFUL},\
             \"count\":{COUNT},\"candidates\":{},\"no_storage_ms\":{exact:.2},\
             \"storage_ms\":{stored:.2},\"speed_up\":{:.2},\"outputs_equal\":{}}}",
            10 * COUNT,
            exact / stored,
            out_exact == out_stored
        );
    }
}
