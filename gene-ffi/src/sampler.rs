//! Inference only, no heap: load a model blob (from `gene_generator_save_model` or gene-host),
//! fit the KDEs on state buffers the caller fills, and generate `T` start states, all inside one
//! workspace buffer the caller owns (gene-core's [`generate`] over a borrowed [`Workspace`]).
//!
//! The model is loaded into a compiled shape, gene-core's (`gene_core::shape`, the table the
//! online generator uses too): state sizes up to 2, 4, 8, 16, 32 or 64 (the blob's state size
//! is embedded exactly, zero padded, in the smallest that fits), `k` = 1..=8, hidden sizes
//! 32, 32. The loaded model, the padded states and every scratch array live in the workspace;
//! `gene_sampler_workspace_size` gives its size.

use std::mem::MaybeUninit;

use gene_core::kde::{Bandwidth, Encoded, Method};
use gene_core::model::peek_header;
use gene_core::shape::{AtShape, UnsupportedShape};
use gene_core::{
    GenerationReport, GeneratorConfig, Model, Workspace, WorkspaceLens, candidate_count,
};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use crate::generator::{GENE_MODE_GENE, GENE_MODE_GENE_E, output_mode};
use crate::result::{check_null, fail, fail_core, ffi_boundary, gene_result, slice_in, slice_out};

/// Largest state size the inference path loads (components).
pub const GENE_SAMPLER_MAX_STATE_DIM: usize = 64;
/// Largest encoding dimension `k` the inference path loads.
pub const GENE_SAMPLER_MAX_LATENT_DIM: usize = 8;

// The C constants are literals (cbindgen writes them out); they are gene-core's limits.
const _: () = assert!(
    GENE_SAMPLER_MAX_STATE_DIM == gene_core::shape::MAX_STATE_DIM
        && GENE_SAMPLER_MAX_LATENT_DIM == gene_core::shape::MAX_LATENT_DIM
);

/// Settings of one inference-only generation. Fill it with `gene_sampler_config_default`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_camel_case_types)]
pub struct gene_sampler_config {
    /// `T`: start states to generate, 1..=1,000,000.
    pub count: usize,
    /// KDE bandwidth `h`, in [1e-6, 1e3]; 0 means the model's own (default 0).
    pub bandwidth: f32,
    /// Rejection-sampling envelope slack `ε`, in [0, 1e9] (default 0.1).
    pub epsilon: f32,
    /// `|Z|`, candidate encodings, 0..=10,000,000; 0 means `10·count` (default 0).
    pub candidates: usize,
    /// Rejection-sampling draws allowed per generated state, 1..=100,000, and
    /// `count · max_tries_per_state` at most 1,000,000,000 (default 1,000).
    pub max_tries_per_state: usize,
    /// Storage of each of the two KDEs (`f0`, `f1`), in 8-byte values, 0..=1,048,576 (default
    /// 0: the exact k-d tree for every query, no storage). With `k = 1` it holds the KDE's
    /// interpolation grid (one value a node; a grid too short for the encodings' range is not an
    /// error: the tree is used). With `k ≥ 2` it holds the Taylor expansion taken when the
    /// encodings collapse (a candidate then sees most of them and the tree would sum them all),
    /// and otherwise the k-d tree's bounding boxes (the same densities, bit for bit, sooner);
    /// since 0.3.0 (0.2.x ignored it at `k ≥ 2`), which is why the minor version changed.
    /// 262,144 (2 MiB a KDE) is what gene's online generator lends; an expansion needs at least
    /// `2·k·128` values and takes what fits. A call that fits an expansion needs a larger stack:
    /// at `k = 8` 128 KiB is too little and 160 KiB enough (measured, test and release builds
    /// on x86-64 with AVX-512), where 64 KiB serves every call without one. Any setting stays
    /// within `1e-6 · sup f` of the exact densities.
    pub kde_grid_nodes: usize,
    /// `GENE_MODE_GENE` or `GENE_MODE_GENE_E` (default `GENE_MODE_GENE`).
    pub mode: u32,
    /// `GENE_OUTPUT_DECODED` or `GENE_OUTPUT_NEAREST_BUFFERED` (default decoded).
    pub output: u32,
    /// Seed of the candidates and rejection sampling; same seed, inputs and model give
    /// bit-identical states (default 0).
    pub seed: u64,
}

/// Write the default inference settings for `count` start states into `*out`.
/// `GENE_RESULT_INVALID_ARGUMENT` for `count` outside 1..=1,000,000. Thread-safe.
///
/// # Safety
/// `out` must be valid for a write of one `gene_sampler_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_sampler_config_default(
    count: usize,
    out: *mut gene_sampler_config,
) -> gene_result {
    ffi_boundary!({
        check_null!(out);
        if !(1..=MAX_COUNT).contains(&count) {
            return fail(gene_result::InvalidArgument, "count must be in 1..=1000000");
        }
        let d = GeneratorConfig::default();
        let cfg = gene_sampler_config {
            count,
            bandwidth: 0.0,
            epsilon: d.epsilon,
            candidates: d.candidates,
            max_tries_per_state: d.max_tries_per_state,
            kde_grid_nodes: 0,
            mode: GENE_MODE_GENE,
            output: crate::generator::GENE_OUTPUT_DECODED,
            seed: 0,
        };
        // SAFETY: non-NULL (checked), valid for a write.
        unsafe { out.write(cfg) };
        gene_result::Ok
    })
}

/// What a model blob holds.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(non_camel_case_types)]
pub struct gene_model_info {
    /// Components of a state.
    pub state_dim: usize,
    /// `k`, dimension of the encodings.
    pub latent_dim: usize,
    /// Hidden sizes of encoder and decoder.
    pub hidden: [usize; 2],
    /// The KDE bandwidth the model was exported with, in [1e-6, 1e3] (a blob holding another
    /// is `GENE_RESULT_MODEL_MALFORMED`).
    pub bandwidth: f32,
}

/// What one inference-only generation saw and did.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(non_camel_case_types)]
pub struct gene_sampler_report {
    /// `|B0|`, failed states given.
    pub failed: usize,
    /// `|B1|`, successful states given.
    pub successful: usize,
    /// `|Z|`, candidates drawn.
    pub candidates: usize,
    /// Rejection-sampling draws made.
    pub tries: usize,
    /// `max f` over the candidates.
    pub max_score: f64,
    /// Largest per-axis extent of the encodings, in bandwidths (near 1: posterior collapse).
    pub spread_in_bandwidths: f32,
    /// Generated states taken from the successful buffer (nearest-buffered output only).
    pub from_successful: usize,
}

impl<const K: usize> From<GenerationReport<K>> for gene_sampler_report {
    fn from(r: GenerationReport<K>) -> Self {
        Self {
            failed: r.failed,
            successful: r.successful,
            candidates: r.candidates,
            tries: r.tries,
            max_score: r.max_score,
            spread_in_bandwidths: r.spread_in_bandwidths,
            from_successful: r.from_successful,
        }
    }
}

/// Run `f` at the compiled shape (gene-core's) that holds a model of `state_dim` components
/// and `k` encoding dimensions; a shape with none is `GENE_RESULT_MODEL_SHAPE_MISMATCH`.
fn dispatch<T, F: AtShape<Output = Result<T, gene_result>>>(
    state_dim: usize,
    k: usize,
    f: F,
) -> Result<T, gene_result> {
    gene_core::shape::dispatch(state_dim, k, f).unwrap_or_else(|e| {
        Err(fail(
            gene_result::ModelShapeMismatch,
            match e {
                UnsupportedShape::LatentDim(k) => {
                    format!("model latent_dim {k} is outside 1..=8")
                }
                _ => format!("model state_dim {state_dim} is outside 1..=64"),
            },
        ))
    })
}

/// The header's shapes, checked against what this build loads.
fn shapes(blob: &[u8]) -> Result<(usize, usize), gene_result> {
    let h = peek_header(blob).map_err(fail_core)?;
    if (h.hidden1, h.hidden2) != (32, 32) {
        return Err(fail(
            gene_result::ModelShapeMismatch,
            format_args!(
                "model hidden sizes are {}, {}; this build loads 32, 32",
                h.hidden1, h.hidden2
            ),
        ));
    }
    Ok((h.state_dim as usize, h.latent_dim as usize))
}

/// Bytes of one workspace region of `n` values of `T`, with the worst-case alignment padding.
fn region<T>(n: usize) -> Option<usize> {
    n.checked_mul(size_of::<T>())?
        .checked_add(align_of::<T>() - 1)
}

/// Largest `count`.
const MAX_COUNT: usize = 1_000_000;
/// Largest `candidates`.
const MAX_CANDIDATES: usize = 10_000_000;
/// Largest `max_tries_per_state`.
const MAX_TRIES_PER_STATE: usize = 100_000;
/// Largest draw budget of one call, `count · max_tries_per_state`.
const MAX_TRIES: usize = 1_000_000_000;
/// Largest `kde_grid_nodes`.
const MAX_KDE_GRID_NODES: usize = 1 << 20;

/// Check every field of `cfg` against its documented range, so that no caller's number sizes a
/// workspace region or a loop unchecked.
fn check_config(cfg: &gene_sampler_config) -> Result<(), gene_result> {
    let invalid = |what: &str| Err(fail(gene_result::InvalidArgument, what));
    if !(1..=MAX_COUNT).contains(&cfg.count) {
        return invalid("count must be in 1..=1000000");
    }
    if !(cfg.bandwidth == 0.0 || Bandwidth::RANGE.contains(&cfg.bandwidth)) {
        return invalid("bandwidth must be 0 (the model's) or in [1e-6, 1e3]");
    }
    if !(0.0..=1e9).contains(&cfg.epsilon) {
        return invalid("epsilon must be in [0, 1e9]");
    }
    if cfg.candidates > MAX_CANDIDATES {
        return invalid("candidates must be in 0..=10000000");
    }
    if !(1..=MAX_TRIES_PER_STATE).contains(&cfg.max_tries_per_state) {
        return invalid("max_tries_per_state must be in 1..=100000");
    }
    // Both factors are bounded above, so the product cannot overflow.
    if cfg.count * cfg.max_tries_per_state > MAX_TRIES {
        return invalid("count * max_tries_per_state must be at most 1000000000");
    }
    if cfg.kde_grid_nodes > MAX_KDE_GRID_NODES {
        return invalid("kde_grid_nodes must be in 0..=1048576");
    }
    Ok(())
}

/// gene-core's buffer lengths of one generation for `cfg` (`|Z|` saturates at `usize::MAX`,
/// which no workspace holds).
fn lens<const K: usize>(n0: usize, n1: usize, cfg: &gene_sampler_config) -> WorkspaceLens {
    WorkspaceLens {
        // gene-core asks grid nodes of `k = 1` only; here the storage serves every `k` (the
        // expansion or the tree's boxes for `k ≥ 2`, `kde_grid_nodes`' docs).
        grid: cfg.kde_grid_nodes,
        ..Workspace::<K>::lens(
            n0,
            n1,
            candidate_count(cfg.candidates, cfg.count),
            cfg.kde_grid_nodes,
        )
    }
}

/// Workspace bytes for shape `SC`, `K` (see `gene_sampler_workspace_size`).
fn workspace_len<const SC: usize, const K: usize>(
    n0: usize,
    n1: usize,
    cfg: &gene_sampler_config,
) -> Result<usize, gene_result> {
    let lens = lens::<K>(n0, n1, cfg);
    let parts = [
        region::<Model<SC, K, 32, 32>>(1),
        region::<[f32; SC]>(n0),
        region::<[f32; SC]>(n1),
        region::<Encoded<K>>(lens.failed_encodings),
        region::<Encoded<K>>(lens.successful_encodings),
        region::<f64>(lens.grid),
        region::<f64>(lens.grid),
        region::<[f32; K]>(lens.candidates),
        region::<f32>(lens.candidates),
        region::<[f32; SC]>(cfg.count),
    ];
    parts
        .into_iter()
        .try_fold(0usize, |acc, p| acc.checked_add(p?))
        .ok_or_else(|| {
            fail(
                gene_result::InvalidArgument,
                "workspace size overflows size_t",
            )
        })
}

/// Hands out aligned, zero-filled typed regions of the caller's workspace, front to back.
struct Carver<'a> {
    rest: &'a mut [u8],
}

impl<'a> Carver<'a> {
    /// `n` zeroed values of `T` (every `T` here is plain `f32`/`f64`/`u32` data, for which zero
    /// bytes are a valid value); `None` when the workspace is exhausted.
    fn zeroed<T: Copy>(&mut self, n: usize) -> Option<&'a mut [T]> {
        let rest = std::mem::take(&mut self.rest);
        let pad = rest.as_ptr().align_offset(align_of::<T>());
        let bytes = n.checked_mul(size_of::<T>())?;
        if pad.checked_add(bytes)? > rest.len() {
            return None;
        }
        let (_, tail) = rest.split_at_mut(pad);
        let (mine, tail) = tail.split_at_mut(bytes);
        self.rest = tail;
        mine.fill(0);
        // SAFETY: `mine` is `n · size_of::<T>()` bytes, aligned for `T` (padded above), borrowed
        // exclusively for `'a`, and all-zero bytes are a valid `T` for the plain-data types
        // this is called with (`f32`, `f64`, arrays of them, `Encoded` = `f32`s and a `u32`).
        Some(unsafe { std::slice::from_raw_parts_mut(mine.as_mut_ptr().cast::<T>(), n) })
    }

    /// Move `value` into the workspace; `None` when it is exhausted.
    fn place<T>(&mut self, value: T) -> Option<&'a mut T> {
        let rest = std::mem::take(&mut self.rest);
        let pad = rest.as_ptr().align_offset(align_of::<T>());
        if pad.checked_add(size_of::<T>())? > rest.len() {
            return None;
        }
        let (_, tail) = rest.split_at_mut(pad);
        let (mine, tail) = tail.split_at_mut(size_of::<T>());
        self.rest = tail;
        let p = mine.as_mut_ptr().cast::<T>();
        // SAFETY: `p` is aligned for `T` and has `size_of::<T>()` bytes borrowed exclusively
        // for `'a`; writing initialises it. `T` (a `Model`) has no destructor to skip.
        unsafe {
            p.write(value);
            Some(&mut *p)
        }
    }
}

/// The inputs of one generation.
struct Job<'a> {
    blob: &'a [u8],
    failed: &'a [f32],
    successful: &'a [f32],
    state_dim: usize,
    cfg: &'a gene_sampler_config,
    workspace: &'a mut [u8],
    out: &'a mut [f32],
}

fn too_small(needed: usize, have: usize) -> gene_result {
    fail(
        gene_result::WorkspaceTooSmall,
        format_args!("the workspace needs {needed} bytes, it has {have}"),
    )
}

/// Copy `states` (flat, `dim` per state) into padded form, refusing non-finite values.
fn pad_into<const SC: usize>(
    states: &[f32],
    dim: usize,
    padded: &mut [[f32; SC]],
    name: &str,
) -> Result<(), gene_result> {
    for (i, (s, p)) in states.chunks_exact(dim).zip(padded.iter_mut()).enumerate() {
        if let Some(c) = s.iter().position(|v| !v.is_finite()) {
            return Err(fail(
                gene_result::NonFiniteState,
                format_args!("{name} state {i} component {c} is NaN or infinite"),
            ));
        }
        p[..dim].copy_from_slice(s);
    }
    Ok(())
}

/// One generation at the compiled shape; its report and how `f0` and `f1` were evaluated.
fn generate_in<const SC: usize, const K: usize>(
    job: Job<'_>,
) -> Result<(gene_sampler_report, [Option<Method>; 2]), gene_result> {
    let dim = job.state_dim;
    let (n0, n1) = (job.failed.len() / dim, job.successful.len() / dim);
    let cfg = job.cfg;
    // The whole blob is checked first, so a corrupted one is always a `GENE_RESULT_MODEL_*`;
    // the model itself is then loaded in place in the workspace, never on the caller's stack.
    let (blob_dim, blob_bandwidth) =
        Model::<SC, K, 32, 32>::check_blob_embedded(job.blob).map_err(fail_core)?;
    if blob_dim != dim {
        return Err(fail(
            gene_result::DimensionMismatch,
            format_args!("state_dim is {dim} but the model's is {blob_dim}"),
        ));
    }
    let needed = workspace_len::<SC, K>(n0, n1, cfg)?;
    let have = job.workspace.len();
    if have < needed {
        return Err(too_small(needed, have));
    }
    let bandwidth = if cfg.bandwidth == 0.0 {
        blob_bandwidth
    } else {
        Bandwidth::new(cfg.bandwidth).map_err(fail_core)?
    };
    let gen_cfg = GeneratorConfig {
        bandwidth,
        epsilon: cfg.epsilon,
        candidates: cfg.candidates,
        max_tries_per_state: cfg.max_tries_per_state,
        mode: match cfg.mode {
            GENE_MODE_GENE => gene_core::Mode::Gene,
            GENE_MODE_GENE_E => gene_core::Mode::GeneE,
            m => {
                return Err(fail(
                    gene_result::InvalidArgument,
                    format_args!("mode {m} is neither GENE_MODE_GENE nor GENE_MODE_GENE_E"),
                ));
            }
        },
        output: output_mode(cfg.output)?,
    };
    let lens = lens::<K>(n0, n1, cfg);
    let mut carve = Carver {
        rest: job.workspace,
    };
    let short = || too_small(needed, have);
    let slot = carve
        .place(MaybeUninit::<Model<SC, K, 32, 32>>::uninit())
        .ok_or_else(short)?;
    let (model, _) = Model::init_from_blob_embedded(slot, job.blob).map_err(fail_core)?;
    let failed = carve.zeroed::<[f32; SC]>(n0).ok_or_else(short)?;
    let successful = carve.zeroed::<[f32; SC]>(n1).ok_or_else(short)?;
    pad_into(job.failed, dim, failed, "failed")?;
    pad_into(job.successful, dim, successful, "successful")?;
    let ws = Workspace {
        failed_encodings: carve
            .zeroed::<Encoded<K>>(lens.failed_encodings)
            .ok_or_else(short)?,
        successful_encodings: carve
            .zeroed::<Encoded<K>>(lens.successful_encodings)
            .ok_or_else(short)?,
        failed_grid: carve.zeroed::<f64>(lens.grid).ok_or_else(short)?,
        successful_grid: carve.zeroed::<f64>(lens.grid).ok_or_else(short)?,
        candidates: carve
            .zeroed::<[f32; K]>(lens.candidates)
            .ok_or_else(short)?,
        scores: carve.zeroed::<f32>(lens.candidates).ok_or_else(short)?,
    };
    let staged = carve.zeroed::<[f32; SC]>(cfg.count).ok_or_else(short)?;
    let mut rng = Pcg64::seed_from_u64(cfg.seed);
    let report = gene_core::generate(
        &model.vae, failed, successful, ws, &gen_cfg, cfg.count, staged, &mut rng,
    )
    .map_err(fail_core)?;
    // Only now, on success, the caller's output.
    for (o, s) in job.out.chunks_exact_mut(dim).zip(staged.iter()) {
        o.copy_from_slice(&s[..dim]);
    }
    let methods = [report.failed_method, report.successful_method];
    Ok((report.into(), methods))
}

impl AtShape for Job<'_> {
    type Output = Result<(gene_sampler_report, [Option<Method>; 2]), gene_result>;
    fn at<const SC: usize, const K: usize>(self) -> Self::Output {
        generate_in::<SC, K>(self)
    }
}

/// What a blob holds, from every check of loading it at its compiled shape (nothing built).
struct Info<'a>(&'a [u8]);

impl AtShape for Info<'_> {
    type Output = Result<gene_model_info, gene_result>;
    fn at<const SC: usize, const K: usize>(self) -> Self::Output {
        let (state_dim, bandwidth) =
            Model::<SC, K, 32, 32>::check_blob_embedded(self.0).map_err(fail_core)?;
        Ok(gene_model_info {
            state_dim,
            latent_dim: K,
            hidden: [32, 32],
            bandwidth: bandwidth.get(),
        })
    }
}

/// The workspace bytes of a generation at the compiled shape.
struct WorkspaceSize<'a> {
    n0: usize,
    n1: usize,
    cfg: &'a gene_sampler_config,
}

impl AtShape for WorkspaceSize<'_> {
    type Output = Result<usize, gene_result>;
    fn at<const SC: usize, const K: usize>(self) -> Self::Output {
        workspace_len::<SC, K>(self.n0, self.n1, self.cfg)
    }
}

/// Check a model blob completely (magic, version, length, checksum, shapes, values) and write
/// what it holds into `*out`. Errors: the `GENE_RESULT_MODEL_*` codes. Builds no model: its
/// stack use does not grow with the model's size. Thread-safe.
///
/// # Safety
/// `model` must point to `model_len` bytes; `out` must be valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_model_info_get(
    model: *const u8,
    model_len: usize,
    out: *mut gene_model_info,
) -> gene_result {
    ffi_boundary!({
        check_null!(model, out);
        // SAFETY: `model` points to `model_len` bytes (caller's contract).
        let blob = match unsafe { slice_in(model, model_len, "model") } {
            Ok(b) => b,
            Err(code) => return code,
        };
        let info = match shapes(blob).and_then(|(s, k)| dispatch(s, k, Info(blob))) {
            Ok(i) => i,
            Err(code) => return code,
        };
        // SAFETY: non-NULL (checked), valid for a write.
        unsafe { out.write(info) };
        gene_result::Ok
    })
}

/// Write into `*out` the workspace bytes `gene_sampler_generate` needs for this model,
/// `n_failed` and `n_successful` buffered states (counts of states, not floats) and `*cfg`.
/// Only the model's header is read here (`gene_sampler_generate` checks the whole blob).
///
/// The workspace holds, each region padded to its alignment: the loaded model
/// (`4·(67·S + 98·k + 2178)` bytes, for the compiled state size `S` = 2, 4, 8, 16, 32 or 64 that
/// holds the model's: 9,640 bytes for `S` = 2, `k` = 1; 29,000 for `S` = 64, `k` = 8), the failed and
/// successful states padded to `S` floats (`4·S` bytes each), their encodings (`4·(k + 1)` bytes
/// each), two KDE storages (`8·kde_grid_nodes` bytes each), `|Z|` candidates and
/// scores (`4·(k + 1)` bytes each) and `count` staged output states (`4·S` bytes each). For
/// example a 2-component state (compiled 2), `k` = 1, 2,000 + 2,000 states, `count` 200 and
/// `|Z|` = 2,000: 91,278 bytes (test `workspace_example_in_the_docs`).
/// Thread-safe; no heap.
///
/// # Safety
/// `model` must point to `model_len` bytes; `cfg` to a `gene_sampler_config`; `out` must be
/// valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_sampler_workspace_size(
    model: *const u8,
    model_len: usize,
    n_failed: usize,
    n_successful: usize,
    cfg: *const gene_sampler_config,
    out: *mut usize,
) -> gene_result {
    ffi_boundary!({
        check_null!(model, cfg, out);
        // SAFETY: `model` points to `model_len` bytes (caller's contract).
        let blob = match unsafe { slice_in(model, model_len, "model") } {
            Ok(b) => b,
            Err(code) => return code,
        };
        // SAFETY: non-NULL, points to a config (caller's contract); read by copy.
        let cfg = unsafe { cfg.read() };
        if let Err(code) = check_config(&cfg) {
            return code;
        }
        let size = shapes(blob).and_then(|(s, k)| {
            let size = WorkspaceSize {
                n0: n_failed,
                n1: n_successful,
                cfg: &cfg,
            };
            dispatch(s, k, size)
        });
        match size {
            Ok(size) => {
                // SAFETY: non-NULL (checked), valid for a write.
                unsafe { out.write(size) };
                gene_result::Ok
            }
            Err(code) => code,
        }
    })
}

/// Generate `cfg->count` start states from a model blob and the caller's state buffers, with no
/// heap: encode every state, fit the KDEs of failed (`B0`) and successful (`B1`) states, draw
/// candidates, keep `count` by rejection sampling and decode them (or take the nearest buffered
/// states) into `out`.
///
/// - `failed` / `successful`: states flattened, `state_dim` floats each, lengths in floats
///   (multiples of `state_dim`). Either may be empty (NULL with length 0), not both.
/// - `state_dim` must be the model's.
/// - `workspace`: at least `gene_sampler_workspace_size` bytes, any alignment; its contents on
///   return are unspecified (it holds no state between calls).
/// - `out`: at least `count · state_dim` floats; written only on success.
/// - `report`: may be NULL; else written on success.
///
/// Errors, with outputs untouched: `GENE_RESULT_NULL_ARGUMENT`, the `GENE_RESULT_MODEL_*` codes,
/// `GENE_RESULT_DIMENSION_MISMATCH` (a length not a multiple of `state_dim`, or `state_dim` not
/// the model's), `GENE_RESULT_NON_FINITE_STATE`, `GENE_RESULT_EMPTY_BUFFERS`,
/// `GENE_RESULT_WORKSPACE_TOO_SMALL`, `GENE_RESULT_BUFFER_TOO_SMALL` (`out`),
/// `GENE_RESULT_INVALID_ARGUMENT` (a setting), `GENE_RESULT_TOO_MANY_REJECTIONS`.
///
/// Deterministic: the same blob, states, settings and seed give bit-identical states. The model
/// is loaded in place in the workspace, so stack use does not grow with it: the largest shape
/// (state size 64, `k` = 8) generates on a 28 KiB thread stack (release build). Thread-safe:
/// calls share nothing but what the caller passes.
///
/// # Safety
/// Every pointer must point to its length of valid elements (`out` and `workspace` writable and
/// not overlapping the inputs); `cfg` to a config.
// The C signature: every buffer followed by its length, so the count is what it is.
#[allow(clippy::too_many_arguments)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_sampler_generate(
    model: *const u8,
    model_len: usize,
    failed: *const f32,
    failed_len: usize,
    successful: *const f32,
    successful_len: usize,
    state_dim: usize,
    cfg: *const gene_sampler_config,
    workspace: *mut u8,
    workspace_len: usize,
    out: *mut f32,
    out_len: usize,
    report: *mut gene_sampler_report,
) -> gene_result {
    ffi_boundary!({
        check_null!(model, cfg, workspace, out);
        // SAFETY: non-NULL, points to a config (caller's contract); read by copy.
        let cfg = unsafe { cfg.read() };
        if let Err(code) = check_config(&cfg) {
            return code;
        }
        // SAFETY: each pointer points to its length of elements (caller's contract).
        let inputs = unsafe {
            (|| {
                Ok::<_, gene_result>((
                    slice_in(model, model_len, "model")?,
                    slice_in(failed, failed_len, "failed")?,
                    slice_in(successful, successful_len, "successful")?,
                    slice_out(workspace, workspace_len, "workspace")?,
                    slice_out(out, out_len, "out")?,
                ))
            })()
        };
        let (blob, failed, successful, workspace, out) = match inputs {
            Ok(x) => x,
            Err(code) => return code,
        };
        if state_dim == 0 {
            return fail(gene_result::DimensionMismatch, "state_dim must be >= 1");
        }
        for (name, len) in [("failed", failed_len), ("successful", successful_len)] {
            if len % state_dim != 0 {
                return fail(
                    gene_result::DimensionMismatch,
                    format_args!("{name}_len {len} is not a multiple of state_dim {state_dim}"),
                );
            }
        }
        let needed_out = cfg.count.saturating_mul(state_dim);
        if out_len < needed_out {
            return fail(
                gene_result::BufferTooSmall,
                format_args!("out needs {needed_out} floats (count · state_dim), it has {out_len}"),
            );
        }
        let (s, k) = match shapes(blob) {
            Ok(x) => x,
            Err(code) => return code,
        };
        let job = Job {
            blob,
            failed,
            successful,
            state_dim,
            cfg: &cfg,
            workspace,
            out,
        };
        match dispatch(s, k, job) {
            Ok((r, _)) => {
                if !report.is_null() {
                    // SAFETY: non-NULL, valid for a write (caller's contract).
                    unsafe { report.write(r) };
                }
                gene_result::Ok
            }
            Err(code) => code,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model size formula of `gene_sampler_workspace_size`'s docs.
    #[test]
    fn model_sizes_in_the_docs() {
        fn doc<const S: usize, const K: usize>() -> usize {
            4 * (67 * S + 98 * K + 2178)
        }
        assert_eq!(size_of::<Model<2, 1, 32, 32>>(), doc::<2, 1>());
        assert_eq!(size_of::<Model<2, 1, 32, 32>>(), 9_640);
        assert_eq!(size_of::<Model<4, 1, 32, 32>>(), doc::<4, 1>());
        assert_eq!(size_of::<Model<64, 1, 32, 32>>(), 26_256);
        assert_eq!(size_of::<Model<16, 3, 32, 32>>(), doc::<16, 3>());
        assert_eq!(size_of::<Model<64, 8, 32, 32>>(), doc::<64, 8>());
        assert_eq!(size_of::<Model<64, 8, 32, 32>>(), 29_000);
    }

    /// A C simulator may call the sampler on a thread with a small stack: the largest
    /// compiled shape (state size 64, `k` = 8: a 29,000-byte model) checks, loads and
    /// generates on a 64 KiB one (an overflow aborts the test; `GENE_TEST_STACK=BYTES` tries
    /// another size). Measured: 16 KiB (glibc's minimum) is enough in the test build, 28 KiB
    /// (not 24) in a release build; before the model was loaded in place (its copies on the
    /// stack) 112 KiB (not 96) and 160 KiB (not 128).
    #[test]
    fn the_sampler_runs_on_a_small_thread_stack() {
        const DIM: usize = 40;
        let stack = std::env::var("GENE_TEST_STACK")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(64 << 10);
        type Big = Model<64, 8, 32, 32>;
        let params: Vec<f32> = (0..gene_core::Vae::<64, 8, 32, 32>::params_len(DIM))
            .map(|i| (i as f32 * 0.37).sin() * 0.2)
            .collect();
        let vae = gene_core::Vae::from_embedded_params(DIM, &[0.0; DIM], &[1.0; DIM], &params);
        let model = Big {
            vae: vae.unwrap(),
            bandwidth: Bandwidth::DEFAULT,
        };
        let mut blob = vec![0u8; model.blob_len_embedded(DIM)];
        model.to_blob_embedded(DIM, &mut blob).unwrap();
        let run = move || {
            let mut info = std::mem::MaybeUninit::<gene_model_info>::uninit();
            // SAFETY: valid pointers and lengths.
            let r = unsafe { gene_model_info_get(blob.as_ptr(), blob.len(), info.as_mut_ptr()) };
            assert_eq!(r, gene_result::Ok);
            // SAFETY: written on success.
            assert_eq!(unsafe { info.assume_init() }.state_dim, DIM);
            let mut cfg = std::mem::MaybeUninit::<gene_sampler_config>::uninit();
            // SAFETY: valid for a write.
            assert_eq!(
                unsafe { gene_sampler_config_default(20, cfg.as_mut_ptr()) },
                gene_result::Ok
            );
            // SAFETY: written on success.
            let mut cfg = unsafe { cfg.assume_init() };
            cfg.candidates = 500;
            let failed: Vec<f32> = (0..300 * DIM)
                .map(|j| ((j * 7919) % 1000) as f32 / 1e3)
                .collect();
            let mut ws_len = 0usize;
            // SAFETY: valid pointers and lengths.
            let r = unsafe {
                gene_sampler_workspace_size(blob.as_ptr(), blob.len(), 300, 0, &cfg, &mut ws_len)
            };
            assert_eq!(r, gene_result::Ok);
            let mut ws = vec![0u8; ws_len];
            let mut out = vec![0.0f32; 20 * DIM];
            // SAFETY: valid pointers and lengths; `report` may be NULL.
            let r = unsafe {
                gene_sampler_generate(
                    blob.as_ptr(),
                    blob.len(),
                    failed.as_ptr(),
                    failed.len(),
                    std::ptr::null(),
                    0,
                    DIM,
                    &cfg,
                    ws.as_mut_ptr(),
                    ws.len(),
                    out.as_mut_ptr(),
                    out.len(),
                    std::ptr::null_mut(),
                )
            };
            assert_eq!(r, gene_result::Ok);
            assert!(out.iter().all(|v| v.is_finite()));
        };
        std::thread::Builder::new()
            .stack_size(stack)
            .spawn(run)
            .unwrap()
            .join()
            .unwrap();
    }

    /// A model blob with encodings of `K` dimensions for states of 6 components whose weights
    /// are a fixed pattern scaled by `scale`: small weights put every encoding within a
    /// bandwidth or so of the others (a collapse), larger ones spread them over many
    /// bandwidths.
    fn model_blob<const K: usize>(scale: f32) -> Vec<u8> {
        const DIM: usize = 6;
        let params: Vec<f32> = (0..gene_core::Vae::<8, K, 32, 32>::params_len(DIM))
            .map(|i| (i as f32 * 0.37).sin() * scale)
            .collect();
        let vae = gene_core::Vae::from_embedded_params(DIM, &[0.0; DIM], &[1.0; DIM], &params);
        let model = Model::<8, K, 32, 32> {
            vae: vae.unwrap(),
            bandwidth: Bandwidth::DEFAULT,
        };
        let mut blob = vec![0u8; model.blob_len_embedded(DIM)];
        model.to_blob_embedded(DIM, &mut blob).unwrap();
        blob
    }

    /// One generation of `model_blob::<K>(scale)` from 3,000 + 1,000 states with `nodes`
    /// values of KDE storage: its output, the workspace bytes it took and how `f0` and `f1`
    /// were evaluated.
    fn generation<const K: usize>(
        scale: f32,
        nodes: usize,
    ) -> (Vec<f32>, usize, [Option<Method>; 2]) {
        const DIM: usize = 6;
        let blob = model_blob::<K>(scale);
        let state = |j: usize| ((j * 7919) % 1000) as f32 / 1e3;
        let failed: Vec<f32> = (0..3000 * DIM).map(state).collect();
        let successful: Vec<f32> = (0..1000 * DIM).map(|j| state(j + 17) * 0.5).collect();
        let mut cfg = std::mem::MaybeUninit::<gene_sampler_config>::uninit();
        // SAFETY: valid for a write.
        let r = unsafe { gene_sampler_config_default(50, cfg.as_mut_ptr()) };
        assert_eq!(r, gene_result::Ok);
        // SAFETY: written on success.
        let mut cfg = unsafe { cfg.assume_init() };
        cfg.kde_grid_nodes = nodes;
        let mut ws_len = 0usize;
        // SAFETY: valid pointers and lengths.
        let r = unsafe {
            gene_sampler_workspace_size(blob.as_ptr(), blob.len(), 3000, 1000, &cfg, &mut ws_len)
        };
        assert_eq!(r, gene_result::Ok);
        let mut ws = vec![0u8; ws_len];
        let mut out = vec![0.0f32; 50 * DIM];
        let job = Job {
            blob: &blob,
            failed: &failed,
            successful: &successful,
            state_dim: DIM,
            cfg: &cfg,
            workspace: &mut ws,
            out: &mut out,
        };
        let (s, k) = shapes(&blob).unwrap();
        let (_, methods) = dispatch(s, k, job).unwrap();
        (out, ws_len, methods)
    }

    /// `kde_grid_nodes` reaches the KDEs at `k ≥ 2` too: collapsed encodings take the
    /// expansion when there is storage for it (the tree without), spread ones keep the tree,
    /// whose bounding boxes in the storage change no bit of the output. The workspace grows
    /// by the two storages.
    #[test]
    fn kde_storage_serves_k_above_one() {
        const NODES: usize = 1 << 18;
        let (exact, ws0, m0) = generation::<5>(0.01, 0);
        let (fast, ws1, m1) = generation::<5>(0.01, NODES);
        assert!(m0.iter().all(|m| *m == Some(Method::Tree)), "{m0:?}");
        assert!(
            m1.iter()
                .all(|m| matches!(m, Some(Method::Expansion { .. }))),
            "{m1:?}"
        );
        assert!(
            ws1 >= ws0 + 2 * 8 * NODES && ws1 <= ws0 + 2 * 8 * NODES + 16,
            "{ws0} {ws1}"
        );
        assert!(exact.iter().chain(&fast).all(|v| v.is_finite()));
        let (spread0, _, s0) = generation::<5>(1.5, 0);
        let (spread1, _, s1) = generation::<5>(1.5, NODES);
        assert!(
            s0.iter().chain(&s1).all(|m| *m == Some(Method::Tree)),
            "{s0:?} {s1:?}"
        );
        assert_eq!(spread0, spread1);
    }

    /// The stack an expansion takes (`kde_grid_nodes`' docs): collapsed `k = 8` encodings fit
    /// and evaluate one on a 192 KiB thread stack (an overflow aborts the test; measured: 160
    /// KiB is enough and 128 KiB is not, in test and release builds with AVX-512).
    #[test]
    fn an_expansion_runs_on_a_192_kib_stack() {
        let run = || {
            let (out, _, methods) = generation::<8>(0.01, 1 << 18);
            assert!(
                methods
                    .iter()
                    .all(|m| matches!(m, Some(Method::Expansion { .. }))),
                "{methods:?}"
            );
            assert!(out.iter().all(|v| v.is_finite()));
        };
        std::thread::Builder::new()
            .stack_size(192 << 10)
            .spawn(run)
            .unwrap()
            .join()
            .unwrap();
    }

    #[test]
    fn workspace_example_in_the_docs() {
        let cfg = gene_sampler_config {
            count: 200,
            bandwidth: 0.0,
            epsilon: 0.1,
            candidates: 2000,
            max_tries_per_state: 1000,
            kde_grid_nodes: 0,
            mode: GENE_MODE_GENE,
            output: 0,
            seed: 0,
        };
        assert_eq!(workspace_len::<2, 1>(2000, 2000, &cfg).unwrap(), 91_278);
    }
}
