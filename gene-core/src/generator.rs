//! The start-state generator (DESIGN steps 1–8 on trained weights): failed and successful
//! state buffers in, `T` start states out, into storage the caller provides.
//!
//! Every refit the caller (gene-host's trainer, or firmware that received a model) passes the
//! VAE; [`StartStateGenerator::generate`] encodes every buffered state (`e = μ(s)`), fits one KDE
//! per buffer, draws `|Z|` candidates in the encodings' box widened by `3h`, scores them by
//! `f = |f0 − f1|` (GENE; `f1 ≡ 0` while `B1` is empty, `f0 ≡ 0` while `B0` is) or `f = f0`
//! (GENE_e), keeps `T` by rejection sampling and decodes them. The buffers are left as they
//! are, so the caller decides when to [`clear`](StartStateGenerator::clear) them (DESIGN: after
//! every refit).

use rand_core::RngCore;

use crate::buffer::{Pushed, StateBuffer};
use crate::error::{Error, Result};
use crate::kde::{Bandwidth, Encoded, Kde, Method};
use crate::sampling::{CandidateBox, draw_candidates, rejection_sample};
use crate::vae::{Normaliser, Vae};

/// Which score rejection sampling keeps low.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Mode {
    /// GENE: `f = |f0 − f1|`.
    #[default]
    Gene = 0,
    /// GENE_e (the paper's ablation): `f = f0`, novelty only.
    GeneE = 1,
}

impl Mode {
    /// The score `f` at a point where `B0`'s density is `f0` and `B1`'s is `f1`: `|f0 − f1|`
    /// for GENE, `f0` for GENE_e.
    #[inline]
    pub fn score(self, f0: f64, f1: f64) -> f64 {
        match self {
            Mode::Gene => (f0 - f1).abs(),
            Mode::GeneE => f0,
        }
    }

    /// Whether [`Mode::score`] depends on `f1`, the successful states' density.
    #[inline]
    pub fn needs_successful_density(self) -> bool {
        self == Mode::Gene
    }
}

/// What a generated start state is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Output {
    /// The decoder's output for each accepted encoding (the paper).
    #[default]
    Decoded = 0,
    /// The buffered real state whose encoding is nearest each accepted encoding (closest to the
    /// authors' later code): always a state the environment produced, so always valid.
    NearestBuffered = 1,
}

/// Settings of one generation. Defaults are the paper's (Table 3) or DESIGN's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorConfig {
    /// KDE bandwidth `h`, in encoding units (default 0.05).
    pub bandwidth: Bandwidth,
    /// Envelope slack `ε` of rejection sampling, `M = (1 + ε)·max f` (default 0.1).
    pub epsilon: f32,
    /// Number of candidates `|Z|`; 0 means `10·T` (default 0; see [`candidate_count`]).
    pub candidates: usize,
    /// Draw budget of rejection sampling per requested state (default 1,000).
    pub max_tries_per_state: usize,
    /// GENE or GENE_e (default GENE).
    pub mode: Mode,
    /// Decoded states or nearest buffered states (default decoded).
    pub output: Output,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            bandwidth: Bandwidth::DEFAULT,
            epsilon: 0.1,
            candidates: 0,
            max_tries_per_state: 1000,
            mode: Mode::Gene,
            output: Output::Decoded,
        }
    }
}

/// Candidates per requested start state when the configured `|Z|` is 0 (DESIGN step 6: `10·T`).
pub const DEFAULT_CANDIDATES_PER_STATE: usize = 10;

/// `|Z|` for `t` requested start states: `configured` ([`GeneratorConfig::candidates`]), or
/// [`DEFAULT_CANDIDATES_PER_STATE`]` · t` when that is 0 (saturating at `usize::MAX`).
pub const fn candidate_count(configured: usize, t: usize) -> usize {
    if configured == 0 {
        t.saturating_mul(DEFAULT_CANDIDATES_PER_STATE)
    } else {
        configured
    }
}

/// What one generation saw and did, for the per-refit report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerationReport<const K: usize> {
    /// `|B0|`, states of failed episodes held.
    pub failed: usize,
    /// `|B1|`, states of successful episodes held.
    pub successful: usize,
    /// `|Z|`.
    pub candidates: usize,
    /// Rejection-sampling draws made.
    pub tries: usize,
    /// `max f` over the candidates.
    pub max_score: f64,
    /// Component-wise minimum of all encodings.
    pub encoding_lo: [f32; K],
    /// Component-wise maximum of all encodings.
    pub encoding_hi: [f32; K],
    /// Largest per-axis extent of the encodings, in bandwidths: near 1 means the KDE sees one
    /// blob (posterior collapse).
    pub spread_in_bandwidths: f32,
    /// How many generated states came from `B1` (nearest-buffered mode only).
    pub from_successful: usize,
    /// How `f0` was evaluated ([`Kde::method`]; `None` while `B0` is empty).
    pub failed_method: Option<Method>,
    /// How `f1` was evaluated (`None` while `B1` is empty).
    pub successful_method: Option<Method>,
}

/// Buffers, KDE and candidate storage for states of `S` components, encodings of `K`
/// dimensions, `N` states per buffer, `Z` candidates and `G` `f64`s of storage per KDE (the grid
/// when `K = 1`, else the expansion for collapsed encodings, sized by
/// [`crate::kde::expansion_len`]; 0 keeps the exact tree). All storage is inline: place a large one in a `static` (via
/// the `const fn new`) or, with the `alloc` feature, on the heap with `new_boxed`.
pub struct StartStateGenerator<
    const S: usize,
    const K: usize,
    const N: usize,
    const Z: usize,
    const G: usize,
> {
    failed: StateBuffer<S, N>,
    successful: StateBuffer<S, N>,
    enc0: [Encoded<K>; N],
    enc1: [Encoded<K>; N],
    grid0: [f64; G],
    grid1: [f64; G],
    candidates: [[f32; K]; Z],
    scores: [f32; Z],
}

impl<const S: usize, const K: usize, const N: usize, const Z: usize, const G: usize> Default
    for StartStateGenerator<S, K, N, Z, G>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize, const K: usize, const N: usize, const Z: usize, const G: usize>
    StartStateGenerator<S, K, N, Z, G>
{
    /// An empty generator.
    pub const fn new() -> Self {
        const { assert!(Z > 0, "a generator needs room for at least one candidate") };
        Self {
            failed: StateBuffer::new(),
            successful: StateBuffer::new(),
            enc0: [Encoded {
                z: [0.0; K],
                source: 0,
            }; N],
            enc1: [Encoded {
                z: [0.0; K],
                source: 0,
            }; N],
            grid0: [0.0; G],
            grid1: [0.0; G],
            candidates: [[0.0; K]; Z],
            scores: [0.0; Z],
        }
    }

    /// An empty generator on the heap, built in place (a large one would overflow the stack).
    #[cfg(feature = "alloc")]
    pub fn new_boxed() -> alloc::boxed::Box<Self> {
        use alloc::alloc::{Layout, alloc_zeroed, handle_alloc_error};
        let layout = Layout::new::<Self>();
        if layout.size() == 0 {
            return alloc::boxed::Box::new(Self::new());
        }
        // SAFETY: the layout is non-zero-sized. Every field is an array of `f32`, `f64`, `u32`
        // or a `StateBuffer` (arrays of `f32`, a `usize` and a `u64`), for which all-zero bytes
        // are a valid value: zeroed memory is exactly `Self::new()` (empty buffers, zero
        // storage). The pointer comes from the global allocator with `Self`'s layout, as
        // `Box::from_raw` requires.
        unsafe {
            let p = alloc_zeroed(layout).cast::<Self>();
            if p.is_null() {
                handle_alloc_error(layout);
            }
            alloc::boxed::Box::from_raw(p)
        }
    }

    /// `B0`, the states of failed episodes.
    pub fn failed(&self) -> &StateBuffer<S, N> {
        &self.failed
    }

    /// `B1`, the states of successful episodes.
    pub fn successful(&self) -> &StateBuffer<S, N> {
        &self.successful
    }

    /// Offer a state of an episode that ended with `success` (DESIGN step 1). A NaN/inf state is
    /// an [`Error::NonFiniteState`] and changes nothing.
    pub fn push<R: RngCore + ?Sized>(
        &mut self,
        state: &[f32; S],
        success: bool,
        rng: &mut R,
    ) -> Result<Pushed> {
        self.buffer_mut(success).push(state, rng)
    }

    /// Offer every state of one episode; all are checked first, so a bad one changes nothing.
    pub fn push_episode<R: RngCore + ?Sized>(
        &mut self,
        states: &[[f32; S]],
        success: bool,
        rng: &mut R,
    ) -> Result<()> {
        self.buffer_mut(success).push_all(states, rng)
    }

    fn buffer_mut(&mut self, success: bool) -> &mut StateBuffer<S, N> {
        if success {
            &mut self.successful
        } else {
            &mut self.failed
        }
    }

    /// Empty both buffers (DESIGN: after every refit).
    pub fn clear(&mut self) {
        self.failed.clear();
        self.successful.clear();
    }

    /// The normaliser fitted on `B0 ∪ B1` (DESIGN step 2), for the trainer.
    /// [`Error::EmptyBuffers`] when both are empty.
    pub fn fit_normaliser(&self) -> Result<Normaliser<S>> {
        Normaliser::fit(
            self.failed
                .as_slice()
                .iter()
                .chain(self.successful.as_slice()),
        )
    }

    /// Generate `t` start states into `out[..t]` from the buffered states and `vae`: see
    /// [`generate`] for the errors. The buffers are unchanged.
    pub fn generate<const H1: usize, const H2: usize, R: RngCore + ?Sized>(
        &mut self,
        vae: &Vae<S, K, H1, H2>,
        config: &GeneratorConfig,
        t: usize,
        out: &mut [[f32; S]],
        rng: &mut R,
    ) -> Result<GenerationReport<K>> {
        let workspace = Workspace {
            failed_encodings: &mut self.enc0,
            successful_encodings: &mut self.enc1,
            failed_grid: &mut self.grid0,
            successful_grid: &mut self.grid1,
            candidates: &mut self.candidates,
            scores: &mut self.scores,
        };
        generate(
            vae,
            self.failed.as_slice(),
            self.successful.as_slice(),
            workspace,
            config,
            t,
            out,
            rng,
        )
    }
}

/// Storage one generation works in, borrowed from its owner: [`StartStateGenerator`] lends its
/// arrays; a host with runtime-sized buffers lends `Vec`s.
#[derive(Debug)]
pub struct Workspace<'a, const K: usize> {
    /// Encodings of `B0`: at least `|B0|` long.
    pub failed_encodings: &'a mut [Encoded<K>],
    /// Encodings of `B1`: at least `|B1|` long.
    pub successful_encodings: &'a mut [Encoded<K>],
    /// KDE storage of `f0` (may be empty): its interpolation grid when `K = 1`, else room for
    /// the expansion used on collapsed encodings ([`Kde::fit`], [`crate::kde::expansion_len`]).
    pub failed_grid: &'a mut [f64],
    /// KDE storage of `f1`, as [`Workspace::failed_grid`].
    pub successful_grid: &'a mut [f64],
    /// Candidates: at least `|Z|` long.
    pub candidates: &'a mut [[f32; K]],
    /// Scores of the candidates (times [`score_scale`]): at least `|Z|` long.
    pub scores: &'a mut [f32],
}

/// How many elements each buffer of a [`Workspace`] needs for one generation
/// ([`Workspace::lens`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorkspaceLens {
    /// [`Workspace::failed_encodings`]: one per failed state, `|B0|`.
    pub failed_encodings: usize,
    /// [`Workspace::successful_encodings`]: one per successful state, `|B1|`.
    pub successful_encodings: usize,
    /// Nodes of each KDE grid, [`Workspace::failed_grid`] and [`Workspace::successful_grid`]:
    /// the nodes asked for when `K = 1`, else 0 (only 1-D encodings are interpolated; a caller
    /// that wants the expansion for `K ≥ 2` sizes that storage with
    /// [`crate::kde::expansion_len`]).
    pub grid: usize,
    /// [`Workspace::candidates`] and as many [`Workspace::scores`]: `|Z|`.
    pub candidates: usize,
}

impl<const K: usize> Workspace<'_, K> {
    /// The buffer lengths for `n_failed` and `n_successful` buffered states, `candidates`
    /// (`|Z|`, see [`candidate_count`]) and `grid_nodes` nodes per KDE grid (used when `K = 1`).
    pub const fn lens(
        n_failed: usize,
        n_successful: usize,
        candidates: usize,
        grid_nodes: usize,
    ) -> WorkspaceLens {
        WorkspaceLens {
            failed_encodings: n_failed,
            successful_encodings: n_successful,
            grid: if K == 1 { grid_nodes } else { 0 },
            candidates,
        }
    }
}

/// `f0` and `f1` of one generation (DESIGN step 5): a KDE of each buffer's encodings, `None`
/// while that buffer is empty (its density is then 0).
#[derive(Debug)]
pub struct Densities<'a, const K: usize> {
    /// `f0`, the KDE of `B0`'s encodings.
    pub failed: Option<Kde<'a, K>>,
    /// `f1`, the KDE of `B1`'s encodings.
    pub successful: Option<Kde<'a, K>>,
}

impl<'a, const K: usize> Densities<'a, K> {
    /// Fit a KDE of bandwidth `h` on each non-empty set of encodings (reordered in place; the
    /// grids as for [`Kde::fit`]). Errors: those of [`Kde::fit`].
    pub fn fit(
        failed: &'a mut [Encoded<K>],
        failed_grid: &'a mut [f64],
        successful: &'a mut [Encoded<K>],
        successful_grid: &'a mut [f64],
        h: Bandwidth,
    ) -> Result<Self> {
        Ok(Self {
            failed: fit_optional(failed, failed_grid, h)?,
            successful: fit_optional(successful, successful_grid, h)?,
        })
    }

    /// `f0(z)`, the density of the failed states' encodings at `z`; 0 while `B0` is empty.
    pub fn failed_density(&self, z: &[f32; K]) -> f64 {
        self.failed.as_ref().map_or(0.0, |k| k.density(z))
    }

    /// `f1(z)`, the density of the successful states' encodings at `z`; 0 while `B1` is empty.
    pub fn successful_density(&self, z: &[f32; K]) -> f64 {
        self.successful.as_ref().map_or(0.0, |k| k.density(z))
    }

    /// The score `f(z)` of `mode` ([`Mode::score`]); `f1` is evaluated only if the mode uses it.
    pub fn score(&self, mode: Mode, z: &[f32; K]) -> f64 {
        // f0, f1: the failed and successful densities at z.
        let f1 = if mode.needs_successful_density() {
            self.successful_density(z)
        } else {
            0.0
        };
        mode.score(self.failed_density(z), f1)
    }

    /// [`Densities::score`] at every `z` of `queries` into `out[..queries.len()]`, the same
    /// bits (each KDE evaluates the batch at once: [`Kde::evaluate`]); `f1` goes through
    /// `out` first, so no scratch is needed. [`Error::InsufficientStorage`] when `out` is
    /// shorter than `queries`.
    pub fn scores(&self, mode: Mode, queries: &[[f32; K]], out: &mut [f64]) -> Result<()> {
        const CHUNK: usize = 16;
        if out.len() < queries.len() {
            return Err(Error::InsufficientStorage {
                requested: queries.len(),
                capacity: out.len(),
            });
        }
        let mut f0 = [0.0f64; CHUNK];
        for (zs, os) in queries.chunks(CHUNK).zip(out.chunks_mut(CHUNK)) {
            let f0 = &mut f0[..zs.len()];
            match &self.failed {
                Some(k) => k.evaluate(zs, f0)?,
                None => f0.fill(0.0),
            }
            match (&self.successful, mode.needs_successful_density()) {
                (Some(k), true) => k.evaluate(zs, os)?,
                _ => os.fill(0.0),
            }
            for (o, &a) in os.iter_mut().zip(f0.iter()) {
                *o = mode.score(a, *o);
            }
        }
        Ok(())
    }

    /// Component-wise minimum and maximum over the encodings of both buffers (`±inf` when
    /// both are empty).
    pub fn encoding_bounds(&self) -> ([f32; K], [f32; K]) {
        let mut lo = [f32::INFINITY; K];
        let mut hi = [f32::NEG_INFINITY; K];
        for kde in self.failed.iter().chain(self.successful.iter()) {
            let (l, u) = kde.bounds();
            for d in 0..K {
                lo[d] = lo[d].min(l[d]);
                hi[d] = hi[d].max(u[d]);
            }
        }
        (lo, hi)
    }

    /// The candidate box (DESIGN step 6): [`Densities::encoding_bounds`] widened by `3h`.
    pub fn candidate_box(&self, h: Bandwidth) -> CandidateBox<K> {
        let (lo, hi) = self.encoding_bounds();
        CandidateBox::around(&lo, &hi, h)
    }
}

/// The power of two `2^−e` (`e ≥ 0`) by which [`generate`] multiplies each candidate's score
/// before storing it as an `f32` in [`Workspace::scores`]. A density, and so a score, is at
/// most `1/(h^k (2π)^{k/2})`, which is beyond `f32` for the smallest bandwidths at large `k`
/// (6e44 at `h = 1e-6`, `k = 8`); the scale keeps that bound below `2^100`. It is 1 (the
/// stored scores are the densities' own) unless `h^k (2π)^{k/2} < 2^−100`: `h < 6.6e-5` at
/// `k = 8`, `h < 1.7e-5` at `k = 7`, `h < 3.8e-6` at `k = 6`, never for `k ≤ 5`. Scaling by a
/// power of two changes no comparison rejection sampling makes, so the accepted candidates
/// are those of the unscaled scores wherever those are finite.
pub fn score_scale(h: Bandwidth, k: usize) -> f64 {
    const LIMIT: f64 = (1u128 << 100) as f64;
    // The kernel's peak, `1/(h^k (2π)^{k/2})`: the KDE's normaliser for one encoding.
    let bound = crate::kde::normaliser(1, h.get() as f64, k);
    let mut scale = 1.0;
    while bound * scale > LIMIT {
        scale *= 0.5;
    }
    scale
}

/// DESIGN steps 4–8: encode `failed` (`B0`) and `successful` (`B1`) with `vae`, fit `f0` and
/// `f1`, draw `|Z|` candidates, keep `t` by rejection sampling and write their decoded (or
/// nearest buffered) states to `out[..t]`.
///
/// Errors (`out` may be partly written; nothing else the caller owns changes):
/// [`Error::InvalidParameter`] for `t = 0` or a bad setting;
/// [`Error::InsufficientStorage`] when `t > out.len()` or the workspace is too small
/// (`|Z|` candidates, one encoding per buffered state);
/// [`Error::EmptyBuffers`] when both buffers are empty;
/// [`Error::NonFiniteState`] for a non-finite state, or one the VAE maps to a non-finite
/// encoding;
/// [`Error::NonFiniteDecoding`] when the VAE decodes an accepted encoding to a non-finite
/// state (weights that overflow `f32`);
/// [`Error::TooManyRejections`] when the draw budget runs out.
#[allow(clippy::too_many_arguments)]
pub fn generate<
    const S: usize,
    const K: usize,
    const H1: usize,
    const H2: usize,
    R: RngCore + ?Sized,
>(
    vae: &Vae<S, K, H1, H2>,
    failed: &[[f32; S]],
    successful: &[[f32; S]],
    workspace: Workspace<'_, K>,
    config: &GeneratorConfig,
    t: usize,
    out: &mut [[f32; S]],
    rng: &mut R,
) -> Result<GenerationReport<K>> {
    generate_observed(
        vae,
        failed,
        successful,
        workspace,
        config,
        t,
        out,
        rng,
        &mut |_| {},
    )
}

/// A point [`generate_observed`] reports as it passes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Every buffered state is encoded.
    Encoded,
    /// Both KDEs are fitted.
    KdeFitted,
    /// Every candidate is drawn and scored.
    Scored,
    /// `T` encodings are accepted and decoded.
    Sampled,
}

/// [`generate`], calling `on_stage` at each [`Stage`] (a host times stages with it; it cannot
/// change the result).
#[allow(clippy::too_many_arguments)]
pub fn generate_observed<
    const S: usize,
    const K: usize,
    const H1: usize,
    const H2: usize,
    R: RngCore + ?Sized,
>(
    vae: &Vae<S, K, H1, H2>,
    failed: &[[f32; S]],
    successful: &[[f32; S]],
    workspace: Workspace<'_, K>,
    config: &GeneratorConfig,
    t: usize,
    out: &mut [[f32; S]],
    rng: &mut R,
    on_stage: &mut dyn FnMut(Stage),
) -> Result<GenerationReport<K>> {
    generate_interruptible(
        vae,
        failed,
        successful,
        workspace,
        config,
        t,
        out,
        rng,
        on_stage,
        &mut || true,
    )
}

/// Items (states encoded, candidates scored) between two calls of an interrupt check.
pub const INTERRUPT_CHECK_EVERY: usize = 1024;

/// [`generate_observed`] that a caller can stop: `keep_going` is asked before each stage,
/// after every [`INTERRUPT_CHECK_EVERY`] states encoded and candidates scored, and before
/// sampling; the first `false` ends the call with [`Error::Interrupted`], and it is not asked
/// again. The KDE fit and rejection sampling run uninterrupted between two checks (the fit is
/// `O(n log n)`; sampling's draws are bounded by `max_tries_per_state · t`). The checks take
/// nothing from `rng`: with a check that never says stop, the result has the bits of
/// [`generate`]'s.
///
/// Errors: those of [`generate`], and [`Error::Interrupted`] (`out` unwritten).
#[allow(clippy::too_many_arguments)]
pub fn generate_interruptible<
    const S: usize,
    const K: usize,
    const H1: usize,
    const H2: usize,
    R: RngCore + ?Sized,
>(
    vae: &Vae<S, K, H1, H2>,
    failed: &[[f32; S]],
    successful: &[[f32; S]],
    workspace: Workspace<'_, K>,
    config: &GeneratorConfig,
    t: usize,
    out: &mut [[f32; S]],
    rng: &mut R,
    on_stage: &mut dyn FnMut(Stage),
    keep_going: &mut dyn FnMut() -> bool,
) -> Result<GenerationReport<K>> {
    if t == 0 {
        return Err(Error::InvalidParameter("T must be > 0"));
    }
    if t > out.len() {
        return Err(Error::InsufficientStorage {
            requested: t,
            capacity: out.len(),
        });
    }
    let nz = candidate_count(config.candidates, t);
    let room = workspace.candidates.len().min(workspace.scores.len());
    if nz > room {
        return Err(Error::InsufficientStorage {
            requested: nz,
            capacity: room,
        });
    }
    if !(config.epsilon.is_finite() && config.epsilon >= 0.0) {
        return Err(Error::InvalidParameter("epsilon must be finite and >= 0"));
    }
    let (n0, n1) = (failed.len(), successful.len());
    if n0 + n1 == 0 {
        return Err(Error::EmptyBuffers);
    }
    for (n, room) in [
        (n0, workspace.failed_encodings.len()),
        (n1, workspace.successful_encodings.len()),
    ] {
        if n > room {
            return Err(Error::InsufficientStorage {
                requested: n,
                capacity: room,
            });
        }
    }
    let h = config.bandwidth;
    let Workspace {
        failed_encodings,
        successful_encodings,
        failed_grid,
        successful_grid,
        candidates,
        scores,
    } = workspace;
    let mut check = || {
        if keep_going() {
            Ok(())
        } else {
            Err(Error::Interrupted)
        }
    };
    check()?;
    encode_all(vae, failed, &mut failed_encodings[..n0], &mut check)?;
    encode_all(vae, successful, &mut successful_encodings[..n1], &mut check)?;
    on_stage(Stage::Encoded);
    check()?;
    let densities = Densities::fit(
        &mut failed_encodings[..n0],
        failed_grid,
        &mut successful_encodings[..n1],
        successful_grid,
        h,
    )?;
    on_stage(Stage::KdeFitted);
    check()?;
    let (lo, hi) = densities.encoding_bounds();
    let candidates = &mut candidates[..nz];
    draw_candidates(&CandidateBox::around(&lo, &hi, h), candidates, rng);
    let scores = &mut scores[..nz];
    let scale = score_scale(h, K);
    let mut max_score = 0.0f64;
    let mut batch = [0.0f64; 16];
    for (i, (zs, ss)) in candidates.chunks(16).zip(scores.chunks_mut(16)).enumerate() {
        if i > 0 && (i * 16) % INTERRUPT_CHECK_EVERY == 0 {
            check()?;
        }
        let f = &mut batch[..zs.len()];
        densities.scores(config.mode, zs, f)?;
        for (s, &f) in ss.iter_mut().zip(f.iter()) {
            max_score = max_score.max(f);
            *s = (f * scale) as f32;
        }
    }
    on_stage(Stage::Scored);
    check()?;

    let mut written = 0;
    let mut from_successful = 0;
    let mut non_finite = None;
    let stats = rejection_sample(
        scores,
        config.epsilon,
        t,
        t.saturating_mul(config.max_tries_per_state),
        rng,
        |i| {
            let z = &candidates[i];
            out[written] = match config.output {
                Output::Decoded => vae.decode(z),
                Output::NearestBuffered => {
                    let a = densities.failed.as_ref().map(|k| k.nearest(z));
                    let b = densities.successful.as_ref().map(|k| k.nearest(z));
                    match (a, b) {
                        (Some((e0, d0)), Some((e1, d1))) => {
                            if d0 <= d1 {
                                failed[e0.source as usize]
                            } else {
                                from_successful += 1;
                                successful[e1.source as usize]
                            }
                        }
                        (Some((e0, _)), None) => failed[e0.source as usize],
                        (None, Some((e1, _))) => {
                            from_successful += 1;
                            successful[e1.source as usize]
                        }
                        // Both buffers empty was refused above; decode for completeness.
                        (None, None) => vae.decode(z),
                    }
                }
            };
            if non_finite.is_none() {
                non_finite = out[written].iter().position(|v| !v.is_finite());
            }
            written += 1;
        },
    )?;
    if let Some(index) = non_finite {
        return Err(Error::NonFiniteDecoding { index });
    }
    on_stage(Stage::Sampled);

    let spread = (0..K)
        .map(|d| (hi[d] - lo[d]) / h.get())
        .fold(0.0f32, f32::max);
    Ok(GenerationReport {
        failed: n0,
        successful: n1,
        candidates: nz,
        tries: stats.tries,
        max_score,
        encoding_lo: lo,
        encoding_hi: hi,
        spread_in_bandwidths: spread,
        from_successful,
        failed_method: densities.failed.as_ref().map(Kde::method),
        successful_method: densities.successful.as_ref().map(Kde::method),
    })
}

fn encode_all<const S: usize, const K: usize, const H1: usize, const H2: usize>(
    vae: &Vae<S, K, H1, H2>,
    states: &[[f32; S]],
    out: &mut [Encoded<K>],
    check: &mut impl FnMut() -> Result<()>,
) -> Result<()> {
    for (i, (s, e)) in states.iter().zip(out.iter_mut()).enumerate() {
        if i > 0 && i % INTERRUPT_CHECK_EVERY == 0 {
            check()?;
        }
        let z = vae.encode(s)?;
        crate::error::check_finite(&z)?;
        *e = Encoded {
            z,
            source: i as u32,
        };
    }
    Ok(())
}

fn fit_optional<'a, const K: usize>(
    points: &'a mut [Encoded<K>],
    grid: &'a mut [f64],
    h: Bandwidth,
) -> Result<Option<Kde<'a, K>>> {
    if points.is_empty() {
        Ok(None)
    } else {
        Kde::fit(points, grid, h).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Dense;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    /// An exact identity VAE for `S = K = 1` (normaliser aside): `relu(x) − relu(−x) = x`.
    pub(crate) fn identity_vae(normaliser: Normaliser<1>) -> Vae<1, 1, 2, 2> {
        let mut v = Vae::<1, 1, 2, 2>::zeros();
        let split = Dense::from_rows(&[[1.0], [-1.0]], &[0.0, 0.0]);
        let pass = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        let join = Dense::from_rows(&[[1.0, -1.0]], &[0.0]);
        v.encoder.l1 = split.clone();
        v.encoder.l2 = pass.clone();
        v.encoder.mu = join.clone();
        v.decoder.l1 = split;
        v.decoder.l2 = pass;
        v.decoder.l3 = join;
        v.normaliser = normaliser;
        v
    }

    type Gen = StartStateGenerator<1, 1, 4096, 4000, 4096>;

    /// States per buffer in the filled generators: fewer under Miri (the interpreter runs
    /// about a thousand times slower), enough for the same density shapes.
    const FILL: usize = if cfg!(miri) { 300 } else { 3000 };

    fn filled(
        seed: u64,
        failed: impl Fn(f32) -> f32,
        successful: Option<fn(f32) -> f32>,
    ) -> Box<Gen> {
        let mut g = Box::new(Gen::new());
        let mut rng = Pcg64::seed_from_u64(seed);
        for i in 0..FILL {
            let u = (i as f32 + 0.5) / FILL as f32;
            g.push(&[failed(u)], false, &mut rng).unwrap();
            if let Some(s) = successful {
                g.push(&[s(u)], true, &mut rng).unwrap();
            }
        }
        g
    }

    /// B1 empty: f = f0, so generated states fall where B0 is sparse.
    #[test]
    fn with_no_successes_states_go_where_failures_are_rare() {
        // B0: dense on [0, 0.5], sparse (1 in 10) on [0.5, 1].
        let mut g = filled(
            1,
            |u| {
                if u < 0.9 {
                    u / 0.9 * 0.5
                } else {
                    0.5 + (u - 0.9) * 5.0
                }
            },
            None,
        );
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let mut out = [[0.0f32; 1]; 400];
        let mut rng = Pcg64::seed_from_u64(2);
        let r = g
            .generate(&vae, &GeneratorConfig::default(), 400, &mut out, &mut rng)
            .unwrap();
        assert_eq!((r.failed, r.successful, r.candidates), (FILL, 0, 4000));
        let sparse = out.iter().filter(|s| s[0] > 0.5).count() as f64 / 400.0;
        // The sparse half is half the data range; density-blind sampling would put ~40% of the
        // box there. Low-density preference must push well beyond that.
        assert!(
            sparse > 0.6,
            "only {sparse} of generated states in the sparse region"
        );
    }

    /// A model whose (finite) decoder weights overflow `f32` is refused with a typed error, not
    /// passed off as infinite start states (found by the `sampler_generate` fuzz target); its
    /// nearest buffered states are still finite.
    #[test]
    fn a_decoder_that_overflows_is_an_error_not_infinite_states() {
        let mut g = filled(5, |u| 4.0 * u, None);
        let mut vae = identity_vae(g.fit_normaliser().unwrap());
        // Normalised encodings lie in [0, 1]; decoded `z·MAX`, denormalised `·4`: inf for z > 1/4.
        vae.decoder.l3 = Dense::from_rows(&[[f32::MAX, -f32::MAX]], &[0.0]);
        let mut out = [[0.0f32; 1]; 200];
        let mut rng = Pcg64::seed_from_u64(6);
        let cfg = GeneratorConfig::default();
        assert_eq!(
            g.generate(&vae, &cfg, 200, &mut out, &mut rng),
            Err(Error::NonFiniteDecoding { index: 0 })
        );
        let nearest = GeneratorConfig {
            output: Output::NearestBuffered,
            ..cfg
        };
        g.generate(&vae, &nearest, 200, &mut out, &mut rng).unwrap();
        assert!(out.iter().all(|s| s[0].is_finite()));
    }

    /// `generate_interruptible` asks its check at the documented points only, gives
    /// `generate`'s bits when the check never says stop, and stops at the first `false`
    /// without asking again or writing `out`.
    #[test]
    #[cfg_attr(
        miri,
        ignore = "logic only: the other generator tests run its code paths under Miri"
    )]
    fn an_interrupt_check_is_asked_at_fixed_points_and_stops_at_once() {
        const T: usize = 400;
        let mut g = filled(3, |u| u, Some(|u| 0.6 + 0.4 * u));
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let cfg = GeneratorConfig::default();
        let mut expected_out = [[0.0f32; 1]; T];
        let expected = g
            .generate(
                &vae,
                &cfg,
                T,
                &mut expected_out,
                &mut Pcg64::seed_from_u64(4),
            )
            .unwrap();
        // Before encoding, after it, after the KDE fit, after scoring; and inside the loops.
        let inside = |n: usize| n.saturating_sub(1) / INTERRUPT_CHECK_EVERY;
        let calls_expected = 4 + 2 * inside(FILL) + inside(expected.candidates);
        // 3,000 states per buffer and 4,000 candidates: 2 + 2 + 3 checks inside the loops.
        assert_eq!(
            (FILL, expected.candidates, calls_expected),
            (3000, 4000, 11)
        );
        let run = |stop_at: Option<usize>, out: &mut [[f32; 1]; T]| {
            let mut g = filled(3, |u| u, Some(|u| 0.6 + 0.4 * u));
            let g = &mut *g;
            let mut calls = 0;
            let mut stages = 0;
            let mut failed_after_stop = false;
            let ws = Workspace {
                failed_encodings: &mut g.enc0,
                successful_encodings: &mut g.enc1,
                failed_grid: &mut g.grid0,
                successful_grid: &mut g.grid1,
                candidates: &mut g.candidates,
                scores: &mut g.scores,
            };
            let r = generate_interruptible(
                &vae,
                g.failed.as_slice(),
                g.successful.as_slice(),
                ws,
                &cfg,
                T,
                out,
                &mut Pcg64::seed_from_u64(4),
                &mut |_| stages += 1,
                &mut || {
                    calls += 1;
                    if stop_at.is_some_and(|n| calls > n) {
                        failed_after_stop = true;
                    }
                    stop_at != Some(calls)
                },
            );
            assert!(!failed_after_stop, "asked again after saying stop");
            (r, calls, stages)
        };
        let mut out = [[0.0f32; 1]; T];
        let (r, calls, stages) = run(None, &mut out);
        assert_eq!(r.unwrap(), expected);
        assert_eq!(out, expected_out);
        assert_eq!((calls, stages), (calls_expected, 4));
        for stop in 1..=calls_expected {
            let mut out = [[7.0f32; 1]; T];
            let (r, calls, stages) = run(Some(stop), &mut out);
            assert_eq!(r, Err(Error::Interrupted), "stop at call {stop}");
            assert_eq!(calls, stop);
            assert!(stages < 4, "stop at call {stop}: every stage reported");
            assert!(
                out.iter().all(|s| s[0] == 7.0),
                "stop at call {stop}: out written"
            );
        }
    }

    /// B0 and B1 both present: generated states avoid where one dominates and favour balance.
    #[test]
    fn with_successes_states_go_where_f0_and_f1_balance() {
        // B0 uniform on [0, 1]; B1 uniform on [0.6, 1]: f1 = 2.5·f0 there, so |f0 − f1| is large
        // on [0.6, 1] (1.5 units) and on [0, 0.6] (1 unit), lowest beyond the data edges and at
        // the crossing near 0.6 where both kernels smear.
        let mut g = filled(3, |u| u, Some(|u| 0.6 + 0.4 * u));
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let mut out = [[0.0f32; 1]; 400];
        let mut rng = Pcg64::seed_from_u64(4);
        let r = g
            .generate(&vae, &GeneratorConfig::default(), 400, &mut out, &mut rng)
            .unwrap();
        assert_eq!((r.failed, r.successful), (FILL, FILL));
        // Share of generated states in a window over the window's share of the candidate box
        // [−0.15, 1.15]: 1 is what density-blind sampling gives.
        let enrichment = |a: f32, b: f32| {
            let share = out.iter().filter(|s| s[0] >= a && s[0] < b).count() as f64 / 400.0;
            share / ((b - a) as f64 / 1.3)
        };
        // Where f1 crosses f0 (f1 rises from 0 to 2.5 around 0.6), |f0 − f1| passes through 0.
        let crossing = enrichment(0.56, 0.62);
        // Inside B1, |f0 − f1| = 1.5 is the largest score: acceptance 1 − 1.5/1.65 ≈ 0.09.
        let inside_b1 = enrichment(0.7, 0.95);
        assert!(crossing > 1.5, "crossing enrichment {crossing}");
        assert!(inside_b1 < 0.4, "B1 interior enrichment {inside_b1}");
    }

    #[test]
    fn score_candidate_count_and_workspace_lens_by_hand() {
        assert_eq!(Mode::Gene.score(0.25, 1.0), 0.75);
        assert_eq!(Mode::GeneE.score(0.25, 1.0), 0.25);
        assert!(Mode::Gene.needs_successful_density() && !Mode::GeneE.needs_successful_density());
        assert_eq!(candidate_count(0, 200), 2000);
        assert_eq!(candidate_count(0, usize::MAX), usize::MAX);
        assert_eq!(candidate_count(7, 200), 7);
        let one = Workspace::<1>::lens(3, 4, 2000, 512);
        assert_eq!(
            one,
            WorkspaceLens {
                failed_encodings: 3,
                successful_encodings: 4,
                grid: 512,
                candidates: 2000
            }
        );
        assert_eq!(Workspace::<2>::lens(3, 4, 2000, 512).grid, 0);
    }

    /// The densities, box and scores a generation uses, read back through [`Densities`].
    #[test]
    fn densities_give_the_box_and_the_scores() {
        let h = Bandwidth::DEFAULT;
        let mut e0 = [0.45f32, 1.0].map(|z| Encoded { z: [z], source: 0 });
        let mut e1 = [0.5f32].map(|z| Encoded { z: [z], source: 0 });
        let d = Densities::fit(&mut e0, &mut [], &mut e1, &mut [], h).unwrap();
        assert_eq!(d.encoding_bounds(), ([0.45], [1.0]));
        let b = d.candidate_box(h);
        assert_eq!((b.lo, b.hi), ([0.45 - 3.0 * 0.05], [1.0 + 3.0 * 0.05]));
        let z = [0.5];
        let (f0, f1) = (d.failed_density(&z), d.successful_density(&z));
        assert!(f1 > f0 && f0 > 0.0);
        assert_eq!(d.score(Mode::Gene, &z), (f0 - f1).abs());
        assert_eq!(d.score(Mode::GeneE, &z), f0);
        let mut none: [Encoded<1>; 0] = [];
        let only0 = Densities::fit(&mut e0, &mut [], &mut none, &mut [], h).unwrap();
        assert!(only0.successful.is_none() && only0.successful_density(&z) == 0.0);
    }

    /// The smallest bandwidth at `k = 8`: the densities reach `1/(h^8 (2π)^4) ≈ 6e44`, beyond
    /// `f32`, so unscaled scores would be infinite and the generation an error. Scaled by
    /// [`score_scale`], it generates; and a power-of-two scale accepts the same candidates.
    #[test]
    fn the_smallest_bandwidth_in_eight_dimensions_generates() {
        let h = Bandwidth::new(*Bandwidth::RANGE.start()).unwrap();
        assert_eq!(score_scale(Bandwidth::DEFAULT, 8), 1.0);
        for k in 1..=5 {
            assert_eq!(score_scale(h, k), 1.0, "k = {k}");
        }
        let scale = score_scale(h, 8);
        // A power of two: no mantissa bits (by bits: Miri perturbs `log2`).
        assert!(
            scale < 1.0 && scale.to_bits() & ((1 << 52) - 1) == 0,
            "{scale}"
        );
        // A zero VAE encodes every state to 0: the KDE is one spike of 50 encodings.
        let vae = Vae::<8, 8, 4, 4>::zeros();
        let failed = [[0.25f32; 8]; 50];
        let unset = Encoded {
            z: [0.0; 8],
            source: 0,
        };
        let (mut enc0, mut enc1) = ([unset; 50], [unset; 0]);
        let (mut candidates, mut scores) = ([[0.0f32; 8]; 100], [0.0f32; 100]);
        let cfg = GeneratorConfig {
            bandwidth: h,
            candidates: 100,
            ..Default::default()
        };
        let ws = Workspace {
            failed_encodings: &mut enc0,
            successful_encodings: &mut enc1,
            failed_grid: &mut [],
            successful_grid: &mut [],
            candidates: &mut candidates,
            scores: &mut scores,
        };
        let mut out = [[0.0f32; 8]; 10];
        let mut rng = Pcg64::seed_from_u64(8);
        let r = generate(&vae, &failed, &[], ws, &cfg, 10, &mut out, &mut rng).unwrap();
        assert!(r.max_score > f32::MAX as f64, "{}", r.max_score);
        assert!(scores.iter().all(|s| s.is_finite()) && scores.iter().any(|&s| s > 0.0));
        assert!(out.iter().flatten().all(|v| v.is_finite()));
        // Rejection sampling accepts the same candidates from scores scaled by `2^-49`.
        let f: [f32; 6] = [0.0, 1.0, 3.5, 7.0, 0.25, 6.0];
        let g = f.map(|v| v * scale as f32);
        let accepted = |f: &[f32]| {
            let mut picks = [0usize; 64];
            let mut n = 0;
            let mut rng = Pcg64::seed_from_u64(3);
            crate::sampling::rejection_sample(f, 0.1, 64, usize::MAX, &mut rng, |i| {
                picks[n] = i;
                n += 1;
            })
            .unwrap();
            picks
        };
        assert_eq!(accepted(&f), accepted(&g));
    }

    #[test]
    fn same_seed_same_bits() {
        let run = || {
            let mut g = filled(5, |u| u * u, Some(|u| 1.0 - 0.2 * u));
            let vae = identity_vae(g.fit_normaliser().unwrap());
            let mut out = [[0.0f32; 1]; 200];
            let mut rng = Pcg64::seed_from_u64(6);
            g.generate(&vae, &GeneratorConfig::default(), 200, &mut out, &mut rng)
                .unwrap();
            out.map(|s| s[0].to_bits())
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn nearest_buffered_mode_returns_buffered_states() {
        let mut g = filled(7, |u| 0.3 * u, Some(|u| 0.7 + 0.3 * u));
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let cfg = GeneratorConfig {
            output: Output::NearestBuffered,
            ..Default::default()
        };
        let mut out = [[0.0f32; 1]; 100];
        let mut rng = Pcg64::seed_from_u64(8);
        let r = g.generate(&vae, &cfg, 100, &mut out, &mut rng).unwrap();
        let all: Vec<f32> = g
            .failed()
            .as_slice()
            .iter()
            .chain(g.successful().as_slice())
            .map(|s| s[0])
            .collect();
        assert!(out.iter().all(|s| all.contains(&s[0])));
        assert_eq!(
            r.from_successful,
            out.iter().filter(|s| s[0] >= 0.7).count()
        );
    }

    #[test]
    fn bad_inputs_get_typed_errors_and_change_nothing() {
        let mut g = Box::new(Gen::new());
        let vae = identity_vae(Normaliser::identity());
        let mut rng = Pcg64::seed_from_u64(9);
        let cfg = GeneratorConfig::default();
        let mut out = [[0.0f32; 1]; 10];
        assert_eq!(
            g.generate(&vae, &cfg, 5, &mut out, &mut rng).err(),
            Some(Error::EmptyBuffers)
        );
        assert_eq!(
            g.push(&[f32::NAN], false, &mut rng),
            Err(Error::NonFiniteState { index: 0 })
        );
        assert!(g.failed().is_empty());
        g.push(&[0.5], false, &mut rng).unwrap();
        assert_eq!(
            g.generate(&vae, &cfg, 11, &mut out, &mut rng).err(),
            Some(Error::InsufficientStorage {
                requested: 11,
                capacity: 10
            })
        );
        assert_eq!(
            g.generate(&vae, &cfg, 0, &mut out, &mut rng).err(),
            Some(Error::InvalidParameter("T must be > 0"))
        );
        let big = GeneratorConfig {
            candidates: 5000,
            ..cfg
        };
        assert_eq!(
            g.generate(&vae, &big, 5, &mut out, &mut rng).err(),
            Some(Error::InsufficientStorage {
                requested: 5000,
                capacity: 4000
            })
        );
        let neg = GeneratorConfig {
            epsilon: -0.1,
            ..cfg
        };
        assert!(matches!(
            g.generate(&vae, &neg, 5, &mut out, &mut rng),
            Err(Error::InvalidParameter(_))
        ));
        let broke = GeneratorConfig {
            max_tries_per_state: 0,
            ..cfg
        };
        assert_eq!(
            g.generate(&vae, &broke, 5, &mut out, &mut rng).err(),
            Some(Error::TooManyRejections {
                accepted: 0,
                requested: 5,
                tries: 0
            })
        );
        // All encodings equal is defined behaviour: the box is 6h wide around the point, and the
        // states generated lie in it.
        for _ in 0..50 {
            g.push(&[0.5], false, &mut rng).unwrap();
        }
        let r = g.generate(&vae, &cfg, 10, &mut out, &mut rng).unwrap();
        assert_eq!(r.spread_in_bandwidths, 0.0);
        assert!(out.iter().all(|s| (s[0] - 0.5).abs() <= 0.15 + 1e-6));
        assert_eq!(g.failed().len(), 51);
    }
}
