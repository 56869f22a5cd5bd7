//! The online generator: GENE's loop (gene-host's [`Gene`]) behind an opaque handle. The
//! simulator reports states and episode outcomes; every `T` episodes the handle trains a VAE on
//! the host and generates `T` start states.

use std::cell::UnsafeCell;
use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, Ordering};

use gene_core::kde::Bandwidth;
use gene_core::{Mode, Output};
use gene_host::starts::{Gene, GeneConfig, MAX_STATE_DIM, Start, StartError, StartStrategy};
use gene_host::vae::{self, VaeConfig};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use crate::result::{check_null, fail, fail_start, ffi_boundary, gene_result, slice_in, slice_out};

/// `gene_config.mode`: GENE, rejection sampling keeps `|f0 − f1|` low (the paper's method).
pub const GENE_MODE_GENE: u32 = 0;
/// `gene_config.mode`: GENE_e (the paper's ablation), keeps `f0` low (novelty only).
pub const GENE_MODE_GENE_E: u32 = 1;
/// Output mode: the decoder's output for each accepted encoding (the paper).
pub const GENE_OUTPUT_DECODED: u32 = 0;
/// Output mode: the buffered real state nearest each accepted encoding (always a state the
/// simulator produced).
pub const GENE_OUTPUT_NEAREST_BUFFERED: u32 = 1;

/// Settings of an online generator. Fill it with `gene_config_default`, then change fields.
/// Defaults follow the paper (Table 3, Maze) and gene's DESIGN.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_camel_case_types)]
pub struct gene_config {
    /// Components of a state, 1..=64 (the simulator's generator slice).
    pub state_dim: usize,
    /// `T`: episodes between refits, and start states generated per refit, 1..=100,000
    /// (default 200).
    pub period: usize,
    /// `p`: probability that `gene_generator_next_start` gives a generated state (default 0.8).
    pub p: f64,
    /// `k`: dimension of the VAE's encodings, 1..=8 (default 1).
    pub latent_dim: usize,
    /// KDE bandwidth `h`, in encoding units, in [1e-6, 1e3] (default 0.05).
    pub bandwidth: f32,
    /// Rejection-sampling envelope slack `ε`, `M = (1 + ε)·max f`, in [0, 1e9] (default 0.1).
    pub epsilon: f32,
    /// `|Z|`, candidate encodings per refit, 0..=1,000,000 (a refit allocates `4·(k + 1)` bytes
    /// per candidate, 36 MB at most); 0 means `10·T` (default 0).
    pub candidates: usize,
    /// States held per buffer (`B0` and `B1` each), 1..=1,000,000 (`4·state_dim` bytes per
    /// state, 256 MB per buffer at most); past it a uniform sample (default 20,000).
    pub buffer_capacity: usize,
    /// Rejection-sampling draws allowed per generated state, 1..=100,000, and
    /// `period · max_tries_per_state` at most 100,000,000 (default 1,000).
    pub max_tries_per_state: usize,
    /// Rounds of fresh draws replacing states the validity callback refused, before falling
    /// back to the nearest buffered states, 0..=100 (default 10).
    pub replacement_rounds: usize,
    /// Seed of all randomness of the handle (buffers, VAE training, generation, the `p` coin).
    /// The same seed and the same calls give bit-identical starts (default 0).
    pub seed: u64,
    /// `GENE_MODE_GENE` or `GENE_MODE_GENE_E` (default `GENE_MODE_GENE`).
    pub mode: u32,
    /// `GENE_OUTPUT_DECODED` or `GENE_OUTPUT_NEAREST_BUFFERED` (default decoded).
    pub output: u32,
    /// VAE Adam learning rate, in (0, 1] (default 1e-3). Too large a rate for the data makes a
    /// refit return `GENE_RESULT_TRAINING_DIVERGED`.
    pub vae_learning_rate: f64,
    /// VAE passes over the buffered states per refit, 1..=1,000 (default 3).
    pub vae_epochs: usize,
    /// VAE states per Adam step, 1..=65,536 (default 16).
    pub vae_batch_size: usize,
    /// Weight `β` of the VAE's KL term, in [0, 1e3] (default 0.001).
    pub vae_kl_weight: f32,
}

impl gene_config {
    fn to_host(self) -> Result<GeneConfig, gene_result> {
        let mode = match self.mode {
            GENE_MODE_GENE => Mode::Gene,
            GENE_MODE_GENE_E => Mode::GeneE,
            m => {
                return Err(fail(
                    gene_result::InvalidArgument,
                    format_args!("mode {m} is neither GENE_MODE_GENE nor GENE_MODE_GENE_E"),
                ));
            }
        };
        let output = output_mode(self.output)?;
        let invalid = |what: &str| fail(gene_result::InvalidArgument, what);
        // The VAE's ranges are gene-host's (`VaeConfig::validate`), checked here under the C
        // names so that the message names the field the caller set.
        if !(self.vae_learning_rate > 0.0 && self.vae_learning_rate <= vae::MAX_LEARNING_RATE) {
            return Err(invalid("vae_learning_rate must be in (0, 1]"));
        }
        if !(1..=vae::MAX_EPOCHS).contains(&self.vae_epochs) {
            return Err(invalid("vae_epochs must be in 1..=1000"));
        }
        if !(1..=vae::MAX_BATCH_SIZE).contains(&self.vae_batch_size) {
            return Err(invalid("vae_batch_size must be in 1..=65536"));
        }
        if !(0.0..=vae::MAX_KL_WEIGHT).contains(&self.vae_kl_weight) {
            return Err(invalid("vae_kl_weight must be in [0, 1e3]"));
        }
        if !self.p.is_finite() {
            return Err(invalid("p must be in [0, 1]"));
        }
        // The loop's own error (code and message) for a bad bandwidth, as when it checked it.
        let bandwidth =
            Bandwidth::new(self.bandwidth).map_err(|e| fail_start(&StartError::Core(e)))?;
        Ok(GeneConfig {
            period: self.period,
            p: self.p,
            mode,
            output,
            bandwidth,
            epsilon: self.epsilon,
            candidates: self.candidates,
            buffer_capacity: self.buffer_capacity,
            max_tries_per_state: self.max_tries_per_state,
            replacement_rounds: self.replacement_rounds,
            vae: VaeConfig {
                latent_dim: self.latent_dim,
                learning_rate: self.vae_learning_rate,
                epochs: self.vae_epochs,
                batch_size: self.vae_batch_size,
                kl_weight: self.vae_kl_weight,
                ..VaeConfig::default()
            },
            seed: self.seed,
        })
    }
}

/// The output mode for a C value.
pub(crate) fn output_mode(v: u32) -> Result<Output, gene_result> {
    match v {
        GENE_OUTPUT_DECODED => Ok(Output::Decoded),
        GENE_OUTPUT_NEAREST_BUFFERED => Ok(Output::NearestBuffered),
        o => Err(fail(
            gene_result::InvalidArgument,
            format_args!(
                "output {o} is neither GENE_OUTPUT_DECODED nor GENE_OUTPUT_NEAREST_BUFFERED"
            ),
        )),
    }
}

/// Write the default settings for states of `state_dim` components into `*out`.
/// `GENE_RESULT_INVALID_ARGUMENT` for `state_dim` outside 1..=64. Thread-safe.
///
/// # Safety
/// `out` must be valid for a write of one `gene_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_config_default(
    state_dim: usize,
    out: *mut gene_config,
) -> gene_result {
    ffi_boundary!({
        check_null!(out);
        if state_dim == 0 || state_dim > MAX_STATE_DIM {
            return fail(
                gene_result::InvalidArgument,
                format_args!("state_dim {state_dim} is outside 1..=64"),
            );
        }
        let d = GeneConfig::default();
        let cfg = gene_config {
            state_dim,
            period: d.period,
            p: d.p,
            latent_dim: d.vae.latent_dim,
            bandwidth: d.bandwidth.get(),
            epsilon: d.epsilon,
            candidates: d.candidates,
            buffer_capacity: d.buffer_capacity,
            max_tries_per_state: d.max_tries_per_state,
            replacement_rounds: d.replacement_rounds,
            seed: d.seed,
            mode: GENE_MODE_GENE,
            output: GENE_OUTPUT_DECODED,
            vae_learning_rate: d.vae.learning_rate,
            vae_epochs: d.vae.epochs,
            vae_batch_size: d.vae.batch_size,
            vae_kl_weight: d.vae.kl_weight,
        };
        // SAFETY: non-NULL (checked) and valid for a write (the caller's contract).
        unsafe { out.write(cfg) };
        gene_result::Ok
    })
}

/// An online GENE generator (opaque). Create with `gene_generator_new`, destroy with
/// `gene_generator_free`.
///
/// Thread safety: not thread-safe; calls on one handle must not overlap. A handle may be moved
/// to another thread between calls (if its validity callback's `user` data allows that).
/// Different handles are independent.
///
/// Re-entrancy: a `gene_generator_*` call on a handle made while another call on the same handle
/// is running (from its validity callback) returns `GENE_RESULT_REENTRANT_CALL` and changes
/// nothing; the running call then completes normally. `gene_generator_free` made that way does
/// nothing.
#[allow(non_camel_case_types)]
pub struct gene_generator {
    _private: [u8; 0],
}

/// The validity callback: `true` when the state is one the simulator can start from.
#[allow(non_camel_case_types)]
pub type gene_validity_fn =
    Option<unsafe extern "C" fn(state: *const f32, len: usize, user: *mut c_void) -> bool>;

/// The projection callback: moves a decoded state into the simulator's valid set in place
/// and returns whether it changed it.
#[allow(non_camel_case_types)]
pub type gene_projection_fn =
    Option<unsafe extern "C" fn(state: *mut f32, len: usize, user: *mut c_void) -> bool>;

/// The interrupt callback: asked during a refit whether to go on; `false` stops the refit.
#[allow(non_camel_case_types)]
pub type gene_interrupt_fn = Option<unsafe extern "C" fn(user: *mut c_void) -> bool>;

/// A C callback `f` (validity, projection or interrupt) and its user pointer, as a gene-host
/// closure.
struct Callback<F> {
    f: F,
    user: *mut c_void,
}

// SAFETY: a callback is only ever called from the thread that is calling into the handle
// (inside `gene_generator_end_episode`); moving it with the handle is allowed by the documented
// contracts of `gene_generator_set_validity`, `gene_generator_set_projection` and
// `gene_generator_set_interrupt` (the caller vouches for `user`).
unsafe impl<F> Send for Callback<F> {}

impl Callback<unsafe extern "C" fn(*const f32, usize, *mut c_void) -> bool> {
    fn check(&self, s: &[f32]) -> bool {
        // SAFETY: `f` is the caller's function, `s` is a live slice of `s.len()` floats,
        // `user` is passed back untouched, as documented.
        unsafe { (self.f)(s.as_ptr(), s.len(), self.user) }
    }
}

impl Callback<unsafe extern "C" fn(*mut c_void) -> bool> {
    fn keep_going(&self) -> bool {
        // SAFETY: `f` is the caller's function, `user` is passed back untouched, as documented.
        unsafe { (self.f)(self.user) }
    }
}

impl Callback<unsafe extern "C" fn(*mut f32, usize, *mut c_void) -> bool> {
    fn apply(&self, s: &mut [f32]) -> bool {
        // SAFETY: `f` is the caller's function, `s` is a live, writable slice of `s.len()`
        // floats, `user` is passed back untouched, as documented.
        unsafe { (self.f)(s.as_mut_ptr(), s.len(), self.user) }
    }
}

/// What the opaque handle points to.
struct Generator {
    /// `Option` only because `Gene::with_validity` takes the loop by value.
    gene: Option<Gene>,
    /// The `p` coin of `next_start`, seeded from the config's seed.
    coin: Pcg64,
}

impl Generator {
    fn gene(&self) -> Result<&Gene, gene_result> {
        self.gene
            .as_ref()
            .ok_or_else(|| fail(gene_result::Internal, "generator lost its state"))
    }

    fn gene_mut(&mut self) -> Result<&mut Gene, gene_result> {
        self.gene
            .as_mut()
            .ok_or_else(|| fail(gene_result::Internal, "generator lost its state"))
    }

    /// Replace the loop by `f(loop)` (gene-host's `with_*` builders take it by value).
    fn rebuild(&mut self, f: impl FnOnce(Gene) -> Gene) -> gene_result {
        let Some(gene) = self.gene.take() else {
            return fail(gene_result::Internal, "generator lost its state");
        };
        self.gene = Some(f(gene));
        gene_result::Ok
    }
}

/// A distinct stream for the `p` coin, so it does not replay the loop's own draws.
const COIN_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// What the opaque handle points to: the generator, and the flag that refuses a call made while
/// another call on the same handle runs (from its validity callback), so that no two `&mut`
/// to one generator ever exist.
struct Handle {
    /// Set while a call on the handle runs. Only ever touched through `&Handle`.
    busy: AtomicBool,
    /// Reached only through an [`Entered`], i.e. while `busy` is held.
    generator: UnsafeCell<Generator>,
}

/// A running call's exclusive access to its handle; clears `busy` when dropped, also on an
/// early return or a panic caught by `ffi_boundary!`.
struct Entered<'a> {
    handle: &'a Handle,
}

impl Entered<'_> {
    fn get(&self) -> &Generator {
        // SAFETY: `busy` is held by this `Entered`, so no other reference to the generator is
        // live (every access goes through an `Entered`).
        unsafe { &*self.handle.generator.get() }
    }

    fn get_mut(&mut self) -> &mut Generator {
        // SAFETY: as in `get`, and `&mut self` makes this the only borrow from this `Entered`.
        unsafe { &mut *self.handle.generator.get() }
    }
}

impl Drop for Entered<'_> {
    fn drop(&mut self) {
        self.handle.busy.store(false, Ordering::Release);
    }
}

/// Begin a call on `g`: `GENE_RESULT_REENTRANT_CALL` (and nothing done) if a call on it is
/// already running.
///
/// # Safety
/// `g` must be non-NULL and a live handle from `gene_generator_new`.
unsafe fn enter<'a>(g: *const gene_generator) -> Result<Entered<'a>, gene_result> {
    // SAFETY: the caller's contract; every handle is a `Box<Handle>` cast. Only a shared
    // reference is made: the generator inside is behind an `UnsafeCell`.
    let handle = unsafe { &*g.cast::<Handle>() };
    if handle
        .busy
        .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        return Err(fail(
            gene_result::ReentrantCall,
            "another call on this generator is running (a validity callback called back into \
             its own handle); nothing was done",
        ));
    }
    Ok(Entered { handle })
}

/// `enter(g)` as a statement: binds the guard or returns the error code.
macro_rules! enter_or_return {
    ($g:ident) => {
        // SAFETY: `$g` is non-NULL (checked before) and live (the caller's contract).
        match unsafe { enter($g) } {
            Ok(entered) => entered,
            Err(code) => return code,
        }
    };
}

/// The body of the `gene_generator_set_*` callback setters: `f` NULL is
/// `GENE_RESULT_NULL_ARGUMENT` naming the argument `arg`; otherwise the loop is rebuilt with
/// `install(gene, callback)` (replacing any earlier callback of that kind).
///
/// # Safety
/// `g` is NULL or a live handle; `f` must be safe to call with `user` while it is registered.
unsafe fn set_callback<F>(
    g: *mut gene_generator,
    f: Option<F>,
    user: *mut c_void,
    arg: &str,
    install: impl FnOnce(Gene, Callback<F>) -> Gene,
) -> gene_result {
    check_null!(g);
    let Some(f) = f else {
        return fail(
            gene_result::NullArgument,
            format_args!("argument `{arg}` is NULL"),
        );
    };
    let mut entered = enter_or_return!(g);
    let callback = Callback { f, user };
    entered.get_mut().rebuild(|gene| install(gene, callback))
}

/// Create an online generator with the settings `*cfg` and store it in `*out`. Every setting is
/// checked: `GENE_RESULT_INVALID_ARGUMENT` (message names the field) and `*out` untouched when
/// one is out of range. Thread-safe.
///
/// # Safety
/// `cfg` must point to a `gene_config`; `out` must be valid for a write of one pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_new(
    cfg: *const gene_config,
    out: *mut *mut gene_generator,
) -> gene_result {
    ffi_boundary!({
        check_null!(cfg, out);
        // SAFETY: non-NULL and points to a config (caller's contract); read by copy.
        let cfg = unsafe { cfg.read() };
        let host = match cfg.to_host() {
            Ok(h) => h,
            Err(code) => return code,
        };
        // Only the last refit's report is ever read here (`gene_generator_last_refit`): a
        // generator in a simulator may refit for as long as it runs.
        let gene = match Gene::new(cfg.state_dim, host) {
            Ok(g) => g.keep_reports(std::num::NonZeroUsize::MIN),
            Err(e) => return fail_start(&e),
        };
        let g = Box::new(Handle {
            busy: AtomicBool::new(false),
            generator: UnsafeCell::new(Generator {
                gene: Some(gene),
                coin: Pcg64::seed_from_u64(cfg.seed ^ COIN_STREAM),
            }),
        });
        // SAFETY: non-NULL (checked) and valid for a write.
        unsafe { out.write(Box::into_raw(g).cast()) };
        gene_result::Ok
    })
}

/// Destroy a generator. NULL is allowed (does nothing). Must not be called twice on the same
/// handle, nor while another call on it is running.
///
/// # Safety
/// `g` must be NULL or a live handle from `gene_generator_new`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_free(g: *mut gene_generator) {
    if g.is_null() {
        return;
    }
    // Dropping cannot unwind into C: a panic in a destructor here would abort instead.
    let _ = std::panic::catch_unwind(|| {
        // SAFETY: a live handle (caller's contract); only a shared reference, as in `enter`.
        if unsafe { &*g.cast::<Handle>() }.busy.load(Ordering::Acquire) {
            // Called from the handle's own validity callback: freeing would pull the
            // generator from under the running call.
            return;
        }
        // SAFETY: a live handle made by `Box::into_raw` in `gene_generator_new`, freed once.
        drop(unsafe { Box::from_raw(g.cast::<Handle>()) });
    });
}

/// Register `valid`, called on each start state (`len` = `state_dim` floats) during a refit; it
/// returns `false` for a state the simulator cannot start from (inside an obstacle, outside the
/// arena). Refused states are replaced. Refused decoded states are counted
/// (`gene_refit_report.refused`, the refusal rate); the buffered states of
/// `GENE_OUTPUT_NEAREST_BUFFERED` (and of the fallback after the replacement rounds) are the
/// simulator's own, so a refused one is redrawn without being counted. `user` is passed back to
/// every call. Replaces any earlier callback; `valid`
/// NULL is `GENE_RESULT_NULL_ARGUMENT`.
///
/// The callback runs on the thread that calls `gene_generator_end_episode`, only inside that
/// call. Calls it makes on this same handle return `GENE_RESULT_REENTRANT_CALL` and do nothing
/// (`gene_generator_free` does nothing); other handles may be used freely.
///
/// # Safety
/// `g` must be a live handle; `valid` must be safe to call with `user` until the handle is freed
/// or another callback is registered.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_set_validity(
    g: *mut gene_generator,
    valid: gene_validity_fn,
    user: *mut c_void,
) -> gene_result {
    ffi_boundary!({
        // SAFETY: the caller's contract, as documented above.
        unsafe {
            set_callback(g, valid, user, "valid", |gene, cb| {
                gene.with_validity(move |s| cb.check(s))
            })
        }
    })
}

/// Register `project`, called on each decoded start state (`len` = `state_dim` floats, writable)
/// during a refit, before the validity callback: it moves the state into the set the simulator
/// can start from, in place (clamps positions into the arena, normalises a quaternion), and
/// returns `true` when it changed it. Changed states are counted
/// (`gene_refit_report.projected`, `gene_stats.projected`) and the start state is the projected
/// one. A state the callback leaves with a NaN or ±inf component is refused (counted in
/// `refused` and `checked`) and replaced, like a state the validity callback refuses; with a
/// projection every decoded state is counted in `checked`. States of the nearest-buffered
/// output are the simulator's own and are not projected. `user` is passed back to every call.
/// Replaces any earlier projection; `project` NULL is `GENE_RESULT_NULL_ARGUMENT`.
///
/// The callback runs as the validity callback does: on the thread that calls
/// `gene_generator_end_episode`, only inside that call, and calls it makes on this same handle
/// return `GENE_RESULT_REENTRANT_CALL` and do nothing.
///
/// # Safety
/// `g` must be a live handle; `project` must be safe to call with `user` until the handle is
/// freed or another projection is registered, and may write only the `len` floats it is given.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_set_projection(
    g: *mut gene_generator,
    project: gene_projection_fn,
    user: *mut c_void,
) -> gene_result {
    ffi_boundary!({
        // SAFETY: the caller's contract, as documented above.
        unsafe {
            set_callback(g, project, user, "project", |gene, cb| {
                gene.with_projection(move |s| cb.apply(s))
            })
        }
    })
}

/// Register `keep_going`, asked during a refit (inside `gene_generator_end_episode`) before
/// every optimiser step of VAE training and during generation before every stage and every
/// 1,024 states encoded and candidates scored: when it returns `false`
/// the refit stops and `gene_generator_end_episode` returns `GENE_RESULT_INTERRUPTED`, with a
/// failed refit's guarantees (the episode is recorded, the buffers and the previous starts are
/// kept, the next period retries). For a simulator's shutdown, a deadline or a stop flag set by
/// a signal handler or another thread. It is called thousands of times a second, so it should
/// be cheap (read a flag; look at a clock). A callback that always returns `true` changes no
/// result. `user` is passed back to every call. Replaces any earlier callback; `keep_going`
/// NULL is `GENE_RESULT_NULL_ARGUMENT`.
///
/// The callback runs as the validity callback does: on the thread that calls
/// `gene_generator_end_episode`, only inside that call, and calls it makes on this same handle
/// return `GENE_RESULT_REENTRANT_CALL` and do nothing.
///
/// # Safety
/// `g` must be a live handle; `keep_going` must be safe to call with `user` until the handle is
/// freed or another interrupt callback is registered.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_set_interrupt(
    g: *mut gene_generator,
    keep_going: gene_interrupt_fn,
    user: *mut c_void,
) -> gene_result {
    ffi_boundary!({
        // SAFETY: the caller's contract, as documented above.
        unsafe {
            set_callback(g, keep_going, user, "keep_going", |gene, cb| {
                gene.with_interrupt_check(move || cb.keep_going())
            })
        }
    })
}

/// Record one state of the current episode (`len` must be `state_dim`).
/// `GENE_RESULT_DIMENSION_MISMATCH` for another length, `GENE_RESULT_NON_FINITE_STATE` for NaN
/// or ±inf; a refused state changes nothing.
///
/// # Safety
/// `g` must be a live handle; `state` must point to `len` floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_observe(
    g: *mut gene_generator,
    state: *const f32,
    len: usize,
) -> gene_result {
    ffi_boundary!({
        check_null!(g, state);
        let mut entered = enter_or_return!(g);
        let gene = match entered.get_mut().gene_mut() {
            Ok(g) => g,
            Err(code) => return code,
        };
        // Another length is a dimension mismatch, however large (as in `next_start`).
        if let Err(code) = check_dim("state", len, gene.state_dim()) {
            return code;
        }
        // SAFETY: `state` points to `len` floats (caller's contract).
        let state = match unsafe { slice_in(state, len, "state") } {
            Ok(s) => s,
            Err(code) => return code,
        };
        match gene.observe(state) {
            Ok(()) => gene_result::Ok,
            Err(e) => fail_start(&e),
        }
    })
}

/// `GENE_RESULT_DIMENSION_MISMATCH` (naming the argument) unless `len` is `state_dim`.
fn check_dim(name: &str, len: usize, state_dim: usize) -> Result<(), gene_result> {
    if len == state_dim {
        return Ok(());
    }
    Err(fail(
        gene_result::DimensionMismatch,
        format_args!("{name} has {len} floats, expected state_dim = {state_dim}"),
    ))
}

/// End the current episode; `success` when it reached the goal. Its states go to `B1` (success)
/// or `B0`. Every `T`-th episode this refits: trains the VAE and generates `T` start states,
/// calling the validity callback. If the refit fails (e.g. `GENE_RESULT_TRAINING_FAILED`,
/// `GENE_RESULT_TOO_MANY_REJECTIONS`, or `GENE_RESULT_INTERRUPTED` when the interrupt callback
/// stopped it), the episode is still recorded, the previous starts are kept and the next period
/// retries.
///
/// # Safety
/// `g` must be a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_end_episode(
    g: *mut gene_generator,
    success: bool,
) -> gene_result {
    ffi_boundary!({
        check_null!(g);
        let mut entered = enter_or_return!(g);
        let gene = match entered.get_mut().gene_mut() {
            Ok(g) => g,
            Err(code) => return code,
        };
        match gene.end_episode(success) {
            Ok(()) => gene_result::Ok,
            Err(e) => fail_start(&e),
        }
    })
}

/// Where the next episode starts. With probability `p` (and once a refit has produced starts)
/// `*generated` is set to `true` and the next generated state is written to `out` (`len` must be
/// `state_dim`); otherwise `*generated` is `false`, `out` is untouched, and the episode starts
/// from the simulator's own initial state. The coin comes from the handle's RNG (seeded from
/// `cfg.seed`). On an error neither output is written and no coin is drawn.
///
/// # Safety
/// `g` must be a live handle; `out` must point to `len` writable floats; `generated` must be
/// valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_next_start(
    g: *mut gene_generator,
    out: *mut f32,
    len: usize,
    generated: *mut bool,
) -> gene_result {
    ffi_boundary!({
        check_null!(g, out, generated);
        let mut entered = enter_or_return!(g);
        let gen_ = entered.get_mut();
        let Some(gene) = gen_.gene.as_mut() else {
            return fail(gene_result::Internal, "generator lost its state");
        };
        if let Err(code) = check_dim("out", len, gene.state_dim()) {
            return code;
        }
        // SAFETY: `out` points to `len` writable floats (caller's contract).
        let out = match unsafe { slice_out(out, len, "out") } {
            Ok(s) => s,
            Err(code) => return code,
        };
        match gene.next_start(&mut gen_.coin) {
            Start::Generated(s) => {
                out.copy_from_slice(&s);
                // SAFETY: non-NULL (checked), valid for a write.
                unsafe { generated.write(true) };
            }
            // SAFETY: as above.
            Start::Initial => unsafe { generated.write(false) },
        }
        gene_result::Ok
    })
}

/// Copy the model of the last refit (gene-core's versioned blob: normaliser, VAE, bandwidth)
/// into `buf`; `*written` gets its length. Load it with the `gene_sampler_*` functions, on this
/// machine or a microcontroller. `GENE_RESULT_NO_MODEL` before the first refit;
/// `GENE_RESULT_BUFFER_TOO_SMALL` when `len` is too short: `*written` then gets the size needed
/// and `buf` is untouched. `buf` may be NULL when `len` is 0 (to ask for the size). Does not
/// change the handle.
///
/// # Safety
/// `g` must be a live handle; `buf` must point to `len` writable bytes; `written` must be valid
/// for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_save_model(
    g: *const gene_generator,
    buf: *mut u8,
    len: usize,
    written: *mut usize,
) -> gene_result {
    ffi_boundary!({
        check_null!(g, written);
        // The arguments first: a NULL `buf` with a length is refused whatever the handle holds.
        // SAFETY: `buf` points to `len` writable bytes (caller's contract); nothing is written
        // unless the whole blob fits.
        let buf = match unsafe { slice_out(buf, len, "buf") } {
            Ok(b) => b,
            Err(code) => return code,
        };
        let entered = enter_or_return!(g);
        let gene = match entered.get().gene() {
            Ok(g) => g,
            Err(code) => return code,
        };
        let Some(blob) = gene.model_blob() else {
            return fail(gene_result::NoModel, "no model yet: no refit has completed");
        };
        if len < blob.len() {
            // SAFETY: non-NULL (checked), valid for a write.
            unsafe { written.write(blob.len()) };
            return fail(
                gene_result::BufferTooSmall,
                format_args!("the model needs {} bytes, buf has {len}", blob.len()),
            );
        }
        buf[..blob.len()].copy_from_slice(blob);
        // SAFETY: as above.
        unsafe { written.write(blob.len()) };
        gene_result::Ok
    })
}

/// Counters of an online generator over its whole life.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(non_camel_case_types)]
pub struct gene_stats {
    /// Episodes ended.
    pub episodes: u64,
    /// Refits completed.
    pub refits: u64,
    /// Decoded states the validity callback refused, over all refits.
    pub refused: u64,
    /// Decoded states checked by the validity callback (refused included), over all refits.
    pub checked: u64,
    /// `refused / checked` (0 when nothing was checked).
    pub refusal_rate: f64,
    /// Decoded states the projection callback changed, over all refits (0 without one).
    pub projected: u64,
    /// States in `B0` (failed episodes) now.
    pub failed_buffered: u64,
    /// States in `B1` (successful episodes) now.
    pub successful_buffered: u64,
    /// Start states generated by the last refit (what `next_start` cycles through).
    pub starts: u64,
}

/// Write the generator's counters into `*out`. Does not change the handle.
///
/// # Safety
/// `g` must be a live handle; `out` must be valid for a write of one `gene_stats`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_stats(
    g: *const gene_generator,
    out: *mut gene_stats,
) -> gene_result {
    ffi_boundary!({
        check_null!(g, out);
        let entered = enter_or_return!(g);
        let gene = match entered.get().gene() {
            Ok(g) => g,
            Err(code) => return code,
        };
        let s = gene.stats();
        let stats = gene_stats {
            episodes: s.episodes,
            refits: s.refits,
            refused: s.refused,
            checked: s.checked,
            refusal_rate: s.refusal_rate,
            projected: s.projected,
            failed_buffered: s.failed_buffered,
            successful_buffered: s.successful_buffered,
            starts: s.starts,
        };
        // SAFETY: non-NULL (checked), valid for a write.
        unsafe { out.write(stats) };
        gene_result::Ok
    })
}

/// What the last refit saw and did (gene's per-refit report).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(non_camel_case_types)]
pub struct gene_refit_report {
    /// 1 for the first refit.
    pub refit: u64,
    /// Episodes ended when it ran.
    pub episode: u64,
    /// `|B0|`, states of failed episodes trained on.
    pub failed: u64,
    /// `|B1|`, states of successful episodes trained on.
    pub successful: u64,
    /// VAE reconstruction error on the training states (normalised units).
    pub reconstruction_mse: f32,
    /// Largest per-axis extent of the encodings, in bandwidths (near 1: posterior collapse).
    pub spread_in_bandwidths: f32,
    /// Rejection-sampling draws.
    pub tries: u64,
    /// Decoded states the validity callback refused (or the projection left non-finite).
    pub refused: u64,
    /// Decoded states checked (refused included): all of them with a validity or projection
    /// callback, else 0.
    pub checked: u64,
    /// Decoded states the projection callback changed (0 without one).
    pub projected: u64,
    /// Refused decoded states finally replaced by nearest buffered states (0 with
    /// `GENE_OUTPUT_NEAREST_BUFFERED`, whose starts are all buffered states).
    pub replaced_by_nearest: u64,
    /// Start states generated (`T`, fewer only if even buffered states were refused).
    pub starts: u64,
    /// Wall time of VAE training, in seconds (measured only; never affects a result).
    pub train_seconds: f64,
    /// Wall time of the whole refit, in seconds (measured only).
    pub total_seconds: f64,
}

/// Write the report of the last refit into `*out`; `GENE_RESULT_NO_MODEL` (and `*out`
/// untouched) before the first refit. Does not change the handle.
///
/// # Safety
/// `g` must be a live handle; `out` must be valid for a write of one `gene_refit_report`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn gene_generator_last_refit(
    g: *const gene_generator,
    out: *mut gene_refit_report,
) -> gene_result {
    ffi_boundary!({
        check_null!(g, out);
        let entered = enter_or_return!(g);
        let gene = match entered.get().gene() {
            Ok(g) => g,
            Err(code) => return code,
        };
        let Some(r) = gene.refits().last() else {
            return fail(gene_result::NoModel, "no refit has completed yet");
        };
        let report = gene_refit_report {
            refit: r.refit as u64,
            episode: r.episode,
            failed: r.failed as u64,
            successful: r.successful as u64,
            reconstruction_mse: r.reconstruction_mse,
            spread_in_bandwidths: r.spread_in_bandwidths,
            tries: r.tries as u64,
            refused: r.refused as u64,
            checked: r.checked as u64,
            projected: r.projected as u64,
            replaced_by_nearest: r.replaced_by_nearest as u64,
            starts: r.starts.len() as u64,
            train_seconds: r.times.train.as_secs_f64(),
            total_seconds: r.times.total().as_secs_f64(),
        };
        // SAFETY: non-NULL (checked), valid for a write.
        unsafe { out.write(report) };
        gene_result::Ok
    })
}
