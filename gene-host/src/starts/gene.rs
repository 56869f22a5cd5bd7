//! GENE's online loop (paper Algorithm 1), as a library type any RL loop drives.
//!
//! During an episode call [`Gene::observe`] with each state (the environment's generator
//! slice); at its end call [`Gene::end_episode`] with its outcome. States of failed episodes go
//! to `B0`, of successful ones to `B1` (each a uniform reservoir of `buffer_capacity` states).
//! Every `T` episodes GENE trains a VAE from scratch on `B0 ∪ B1` (gene-host's trainer),
//! exports it to gene-core, and generates `T` start states there (KDE, candidates, rejection
//! sampling, decoding — the one inference path); then the buffers are cleared.
//! [`Gene::next_start`] returns the next generated state with probability `p`, else
//! [`Start::Initial`].
//!
//! States have any number of components up to [`MAX_STATE_DIM`] and encodings `k = 1..=8`
//! dimensions, both chosen at run time: gene-core is compiled for a few state sizes and the
//! trained VAE is embedded exactly (zero padding) in the next one up.
//!
//! Decoded states can be checked by the environment ([`Gene::with_validity`]): refused ones are
//! counted and replaced by fresh draws (up to `replacement_rounds` rounds), then by the nearest
//! buffered real states, which the environment produced and so accepts.
//!
//! ```
//! use gene_host::starts::{Gene, GeneConfig, Start, StartStrategy};
//! use rand_core::{RngCore, SeedableRng};
//!
//! // A random walk on [0, 1]² from (0.1, 0.1); success when it reaches x + y > 1.4.
//! let config = GeneConfig { period: 20, ..GeneConfig::default() };
//! let mut gene = Gene::new(2, config)?
//!     .with_validity(|s| s.iter().all(|v| (0.0..=1.0).contains(v)));
//! let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
//! let mut unit = |rng: &mut rand_pcg::Pcg64| (rng.next_u32() as f32 / u32::MAX as f32);
//! for _episode in 0..60 {
//!     let mut s = match gene.next_start(&mut rng) {
//!         Start::Initial => vec![0.1, 0.1],
//!         Start::Generated(s) => s,
//!     };
//!     let mut success = false;
//!     for _step in 0..30 {
//!         for v in s.iter_mut() {
//!             *v = (*v + 0.1 * (unit(&mut rng) - 0.5)).clamp(0.0, 1.0);
//!         }
//!         gene.observe(&s)?;
//!         if s[0] + s[1] > 1.4 { success = true; break; }
//!     }
//!     gene.end_episode(success)?;
//! }
//! assert_eq!(gene.refits().len(), 3);
//! println!("{:?}", gene.refits().last().unwrap());
//! # Ok::<(), gene_host::starts::StartError>(())
//! ```

use std::time::{Duration, Instant};

use gene_core::kde::{Bandwidth, Encoded};
use gene_core::shape::{AtShape, UnsupportedShape};
use gene_core::{
    Densities, GeneratorConfig, Mode, Model, Output, Stage, Workspace, candidate_count,
};
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use super::{Reservoir, Start, StartError, StartStrategy, check_state};
use crate::vae::{HostVae, VaeConfig, VaeError};

/// Largest state the GENE loop handles (components): gene-core's largest compiled shape.
pub const MAX_STATE_DIM: usize = gene_core::shape::MAX_STATE_DIM;
/// Hidden sizes of the VAE the loop trains and exports (paper Table 3: 32, 32).
pub const HIDDEN: [usize; 2] = [32, 32];

/// Largest `period` (`T`) [`Gene::new`] accepts: a refit holds `T` starts and, by default,
/// `10·T` candidates.
pub const MAX_PERIOD: usize = 100_000;
/// Largest `candidates` (`|Z|`) [`Gene::new`] accepts (a refit allocates about `4·(k + 1)`
/// bytes per candidate: 36 MB at `k = 8`).
pub const MAX_CANDIDATES: usize = 1_000_000;
/// Largest `buffer_capacity` [`Gene::new`] accepts (each buffer holds up to this many states of
/// `4·state_dim` bytes: 256 MB per buffer at 64 components).
pub const MAX_BUFFER_CAPACITY: usize = 1_000_000;
/// Largest `max_tries_per_state` [`Gene::new`] accepts.
pub const MAX_TRIES_PER_STATE: usize = 100_000;
/// Largest draw budget of one generation round, `period · max_tries_per_state`.
pub const MAX_TRIES_PER_ROUND: usize = 100_000_000;
/// Largest `replacement_rounds` [`Gene::new`] accepts.
pub const MAX_REPLACEMENT_ROUNDS: usize = 100;
/// Bandwidths `h` a [`Bandwidth`] holds, in encoding units: gene-core's [`Bandwidth::RANGE`]
/// (encodings of a trained VAE span a few units; below `1e-6` the KDE is a sum of spikes,
/// above `1e3` it is flat). [`Bandwidth::new`] refuses any other value.
pub const BANDWIDTH_RANGE: core::ops::RangeInclusive<f32> = Bandwidth::RANGE;
/// Largest envelope slack `ε` [`Gene::new`] accepts (at `1e9` acceptance is blind to density).
pub const MAX_EPSILON: f32 = 1e9;

/// Settings of the GENE loop. Defaults follow paper Table 3 (Maze) and DESIGN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneConfig {
    /// `T`: episodes between refits, and states generated per refit, 1..=[`MAX_PERIOD`]
    /// (default 200, Maze).
    pub period: usize,
    /// `p`: probability of starting from a generated state (default 0.8).
    pub p: f64,
    /// GENE (`|f0 − f1|`) or GENE_e (`f0`) (default GENE).
    pub mode: Mode,
    /// Decoded states or nearest buffered states (default decoded).
    pub output: Output,
    /// KDE bandwidth `h`, in encoding units, in [`BANDWIDTH_RANGE`] (default 0.05).
    pub bandwidth: Bandwidth,
    /// Rejection-sampling envelope slack `ε`, 0..=[`MAX_EPSILON`] (default 0.1).
    pub epsilon: f32,
    /// `|Z|`, candidates per refit, 0..=[`MAX_CANDIDATES`]; 0 means `10·T` (default 0).
    pub candidates: usize,
    /// States held per buffer, `B0` and `B1` each, 1..=[`MAX_BUFFER_CAPACITY`] (default
    /// 20,000); past it, a uniform sample.
    pub buffer_capacity: usize,
    /// Rejection-sampling draws allowed per generated state, 1..=[`MAX_TRIES_PER_STATE`], and
    /// `period · max_tries_per_state` at most [`MAX_TRIES_PER_ROUND`] (default 1,000).
    pub max_tries_per_state: usize,
    /// Rounds of fresh draws to replace refused states before falling back to nearest
    /// buffered states, 0..=[`MAX_REPLACEMENT_ROUNDS`] (default 10).
    pub replacement_rounds: usize,
    /// VAE training settings; `latent_dim` is `k` (1..=8), `hidden` must be [`HIDDEN`].
    pub vae: VaeConfig,
    /// Seed of GENE's own RNG (buffers, VAE training, generation). Default 0.
    pub seed: u64,
}

impl Default for GeneConfig {
    fn default() -> Self {
        Self {
            period: 200,
            p: 0.8,
            mode: Mode::Gene,
            output: Output::Decoded,
            bandwidth: Bandwidth::DEFAULT,
            epsilon: 0.1,
            candidates: 0,
            buffer_capacity: 20_000,
            max_tries_per_state: 1000,
            replacement_rounds: 10,
            vae: VaeConfig::default(),
            seed: 0,
        }
    }
}

impl GeneConfig {
    /// Check every setting against its documented range (the `MAX_*` constants and
    /// [`VaeConfig::validate`]; a [`Bandwidth`] is within [`BANDWIDTH_RANGE`] by
    /// construction), so that no caller's number sizes an
    /// allocation or a loop unchecked; [`StartError::InvalidConfig`] names the first one out of
    /// range. [`Gene::new`] calls it.
    pub fn validate(&self) -> Result<(), StartError> {
        let invalid = |what| Err(StartError::InvalidConfig(what));
        if !(1..=MAX_PERIOD).contains(&self.period) {
            return invalid("period T must be in 1..=100000");
        }
        if !(0.0..=1.0).contains(&self.p) {
            return invalid("p must be in [0, 1]");
        }
        if !(0.0..=MAX_EPSILON).contains(&self.epsilon) {
            return invalid("epsilon must be in [0, 1e9]");
        }
        if self.candidates > MAX_CANDIDATES {
            return invalid("candidates must be in 0..=1000000");
        }
        if !(1..=MAX_BUFFER_CAPACITY).contains(&self.buffer_capacity) {
            return invalid("buffer_capacity must be in 1..=1000000");
        }
        if !(1..=MAX_TRIES_PER_STATE).contains(&self.max_tries_per_state) {
            return invalid("max_tries_per_state must be in 1..=100000");
        }
        // Both factors are bounded above, so the product cannot overflow.
        if self.period * self.max_tries_per_state > MAX_TRIES_PER_ROUND {
            return invalid("period * max_tries_per_state must be at most 100000000");
        }
        if self.replacement_rounds > MAX_REPLACEMENT_ROUNDS {
            return invalid("replacement_rounds must be in 0..=100");
        }
        validate_vae(&self.vae)
    }
}

/// The VAE settings a generation loop (GENE's, Skew-Fit's) accepts: `k` in 1..=8, the
/// exported hidden sizes [`HIDDEN`], and [`VaeConfig::validate`]'s ranges.
pub(crate) fn validate_vae(vae: &VaeConfig) -> Result<(), StartError> {
    if !(1..=8).contains(&vae.latent_dim) {
        return Err(StartError::InvalidConfig(
            "vae.latent_dim k must be in 1..=8",
        ));
    }
    if vae.hidden != HIDDEN {
        return Err(StartError::InvalidConfig("vae.hidden must be [32, 32]"));
    }
    vae.validate().map_err(|e| match e {
        VaeError::InvalidConfig(what) => StartError::InvalidConfig(what),
        other => StartError::Vae(other),
    })
}

/// Run `f` at gene-core's compiled shape for `dim` components and `k` dimensions, a shape it
/// lacks as [`StartError::InvalidConfig`].
pub(crate) fn at_shape<F: AtShape>(dim: usize, k: usize, f: F) -> Result<F::Output, StartError> {
    gene_core::shape::dispatch(dim, k, f).map_err(|e| match e {
        UnsupportedShape::LatentDim(_) => {
            StartError::InvalidConfig("vae.latent_dim k must be in 1..=8")
        }
        _ => StartError::InvalidConfig("state_dim must be in 1..=64"),
    })
}

/// Wall time of each stage of one refit (measured only; never affects a result). Serialised
/// as seconds (`{"train": 0.012, ...}`).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(into = "StageSeconds", from = "StageSeconds")]
pub struct StageTimes {
    /// VAE training.
    pub train: Duration,
    /// Encoding every buffered state.
    pub encode: Duration,
    /// Fitting both KDEs.
    pub kde: Duration,
    /// Drawing and scoring the candidates.
    pub score: Duration,
    /// Rejection sampling and decoding, validity checks and replacements included.
    pub sample: Duration,
}

/// [`StageTimes`] in seconds, as records hold it.
#[derive(Clone, Copy, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct StageSeconds {
    train: f64,
    encode: f64,
    kde: f64,
    score: f64,
    sample: f64,
}

impl From<StageTimes> for StageSeconds {
    fn from(t: StageTimes) -> Self {
        let s = |d: Duration| d.as_secs_f64();
        Self {
            train: s(t.train),
            encode: s(t.encode),
            kde: s(t.kde),
            score: s(t.score),
            sample: s(t.sample),
        }
    }
}

impl From<StageSeconds> for StageTimes {
    fn from(t: StageSeconds) -> Self {
        // A record's negative or non-finite seconds read as zero: times never affect results.
        let d = |x: f64| Duration::try_from_secs_f64(x).unwrap_or_default();
        Self {
            train: d(t.train),
            encode: d(t.encode),
            kde: d(t.kde),
            score: d(t.score),
            sample: d(t.sample),
        }
    }
}

impl StageTimes {
    /// Sum of all stages.
    pub fn total(&self) -> Duration {
        self.train + self.encode + self.kde + self.score + self.sample
    }
}

/// What one refit saw and did (DESIGN's per-refit report). Serialised as the summary that
/// `result.json` holds: everything but the generated starts and the density profile (which
/// `refits.json` holds; they read back empty).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefitReport {
    /// 1 for the first refit.
    pub refit: usize,
    /// Episodes ended when it ran.
    pub episode: u64,
    /// `|B0|`.
    pub failed: usize,
    /// `|B1|`.
    pub successful: usize,
    /// VAE reconstruction error on the training set (normalised units).
    pub reconstruction_mse: f32,
    /// Largest per-axis extent of the encodings, in bandwidths (≈ 1: posterior collapse).
    pub spread_in_bandwidths: f32,
    /// Rejection-sampling draws.
    pub tries: usize,
    /// Decoded states the validity check refused (or a projection left non-finite).
    pub refused: usize,
    /// Decoded states checked (refused included): every decoded state when there is a validity
    /// check or a projection, else none.
    pub checked: usize,
    /// Decoded states the environment's projection moved into its valid set before the check
    /// ([`Gene::with_projection`]; e.g. Cooperative Navigation's positions clamped into the
    /// square); they are among `checked`. 0 without a projection, and in records written
    /// before it existed.
    #[serde(default)]
    pub projected: usize,
    /// Refused decoded states finally replaced by nearest buffered states (0 with the
    /// nearest-buffered output, whose starts are all buffered states).
    pub replaced_by_nearest: usize,
    /// The start states generated (`T`, fewer only if even buffered states were refused).
    #[serde(skip)]
    pub starts: Vec<Vec<f32>>,
    /// For `k = 1`: `[z, f0(z), f1(z), f(z)]` at 200 points across the candidate box (paper
    /// Fig. 4's density curves); empty for `k > 1`.
    #[serde(skip)]
    pub profile: Vec<[f32; 4]>,
    /// How the KDEs `f0` and `f1` of the last generation round evaluated densities
    /// ([`gene_core::kde::Method`]; `None` for an empty buffer). Not in records.
    #[serde(skip)]
    pub kde_methods: [Option<gene_core::kde::Method>; 2],
    /// Time of each stage.
    #[serde(rename = "times_s")]
    pub times: StageTimes,
}

/// A [`Gene`]'s counters over its whole life ([`Gene::stats`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeneStats {
    /// Episodes ended.
    pub episodes: u64,
    /// Refits run.
    pub refits: u64,
    /// Decoded states the validity check refused, over all refits.
    pub refused: u64,
    /// Decoded states checked, over all refits.
    pub checked: u64,
    /// `refused / checked` (0 before anything was checked).
    pub refusal_rate: f64,
    /// Decoded states the projection moved, over all refits ([`RefitReport::projected`]).
    pub projected: u64,
    /// `|B0|` now.
    pub failed_buffered: u64,
    /// `|B1|` now.
    pub successful_buffered: u64,
    /// Start states of the current period.
    pub starts: u64,
}

type Validity = Box<dyn FnMut(&[f32]) -> bool + Send>;
type Projection = Box<dyn FnMut(&mut [f32]) -> bool + Send>;
type InterruptCheck = Box<dyn FnMut() -> bool + Send>;
/// One generation's start states, model blob and (partial) report.
type Generated = (Vec<Vec<f32>>, Vec<u8>, RefitReport);

/// The GENE loop for states of a run-time number of components.
pub struct Gene {
    state_dim: usize,
    config: GeneConfig,
    rng: Pcg64,
    failed: Reservoir,
    successful: Reservoir,
    episode: Vec<f32>,
    starts: Vec<Vec<f32>>,
    next: usize,
    episodes: u64,
    /// The last `kept` refits' reports (every one when `None`).
    refits: Vec<RefitReport>,
    kept: Option<std::num::NonZeroUsize>,
    /// Counts over every refit, kept report or not: refits, refused, checked, projected.
    totals: [u64; 4],
    validity: Option<Validity>,
    projection: Option<Projection>,
    interrupt_check: Option<InterruptCheck>,
    model: Option<Vec<u8>>,
}

impl std::fmt::Debug for Gene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gene")
            .field("state_dim", &self.state_dim)
            .field("config", &self.config)
            .field("episodes", &self.episodes)
            .field("buffered", &self.buffered())
            .field("starts", &self.starts.len())
            .field("refits", &self.totals[0])
            .finish()
    }
}

impl Gene {
    /// A GENE loop for states of `state_dim` components (1..=[`MAX_STATE_DIM`]);
    /// [`StartError::InvalidConfig`] for a setting out of range.
    pub fn new(state_dim: usize, config: GeneConfig) -> Result<Self, StartError> {
        if state_dim == 0 || state_dim > MAX_STATE_DIM {
            return Err(StartError::InvalidConfig("state_dim must be in 1..=64"));
        }
        config.validate()?;
        Ok(Self {
            state_dim,
            config,
            rng: Pcg64::seed_from_u64(config.seed),
            failed: Reservoir::new(state_dim, config.buffer_capacity),
            successful: Reservoir::new(state_dim, config.buffer_capacity),
            episode: Vec::new(),
            starts: Vec::new(),
            next: 0,
            episodes: 0,
            refits: Vec::new(),
            kept: None,
            totals: [0; 4],
            validity: None,
            projection: None,
            interrupt_check: None,
            model: None,
        })
    }

    /// Check every start state with `valid` (the environment's validity check); refused
    /// states are replaced, and refused decoded states counted ([`RefitReport::refused`]). A
    /// buffered state (the nearest-buffered output and fallback) the check refuses is
    /// redrawn without being counted: it is the environment's own, not the decoder's.
    pub fn with_validity(mut self, valid: impl FnMut(&[f32]) -> bool + Send + 'static) -> Self {
        self.validity = Some(Box::new(valid));
        self
    }

    /// Before the validity check, move every decoded state into the environment's valid set
    /// with `project`, which returns whether it changed the state (counted as
    /// [`RefitReport::projected`]). The start state is then the projected one. A projection
    /// that leaves a NaN or ±inf component refuses the state (counted in
    /// [`RefitReport::refused`] and `checked`, with or without a validity check; it is
    /// replaced like any refused state). Buffered states (the nearest-buffered fallback,
    /// GENE_e) are real and are not projected.
    pub fn with_projection(
        mut self,
        project: impl FnMut(&mut [f32]) -> bool + Send + 'static,
    ) -> Self {
        self.projection = Some(Box::new(project));
        self
    }

    /// During a refit, call `keep_going()` before every optimiser step of VAE training and, in
    /// each generation round, before every stage and every
    /// [`gene_core::INTERRUPT_CHECK_EVERY`] states encoded and candidates scored
    /// ([`gene_core::generate_interruptible`]); when it returns `false` the refit stops with
    /// [`StartError::Interrupted`], keeping the buffers and the previous start states (as after
    /// a training failure; the next refit retries). For a Python binding's Ctrl-C, a CLI's
    /// deadline, a supervisor's stop flag. It is called thousands of times a second, so it
    /// should be cheap (read an atomic, or look at a clock and act every few milliseconds). A
    /// check that always returns `true` changes no result.
    pub fn with_interrupt_check(
        mut self,
        keep_going: impl FnMut() -> bool + Send + 'static,
    ) -> Self {
        self.interrupt_check = Some(Box::new(keep_going));
        self
    }

    /// Keep only the last `keep` refit reports ([`Gene::refits`]; by default every one, as a
    /// run record needs them), so that a generator living for millions of episodes holds
    /// bounded memory (a report holds its `T` starts and, at `k = 1`, a 200-point density
    /// profile): the C and Python bindings keep 1. [`Gene::stats`] and
    /// [`Gene::refusal_rate`] count over every refit either way.
    pub fn keep_reports(mut self, keep: std::num::NonZeroUsize) -> Self {
        self.kept = Some(keep);
        let extra = self.refits.len().saturating_sub(keep.get());
        self.refits.drain(..extra);
        self
    }

    /// Components per state.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The settings.
    pub fn config(&self) -> &GeneConfig {
        &self.config
    }

    /// One report per refit so far, oldest first (the last [`Gene::keep_reports`] of them).
    pub fn refits(&self) -> &[RefitReport] {
        &self.refits
    }

    /// Episodes ended so far.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// The start states of the current period.
    pub fn starts(&self) -> &[Vec<f32>] {
        &self.starts
    }

    /// `(|B0|, |B1|)` now.
    pub fn buffered(&self) -> (usize, usize) {
        (self.failed.len(), self.successful.len())
    }

    /// The model of the last refit in gene-core's format (VAE, normaliser, bandwidth), for
    /// firmware or the C inference API; `None` before the first refit.
    pub fn model_blob(&self) -> Option<&[u8]> {
        self.model.as_deref()
    }

    /// Counters over the generator's whole life (what the C and Python bindings report).
    pub fn stats(&self) -> GeneStats {
        let [refits, refused, checked, projected] = self.totals;
        let (b0, b1) = self.buffered();
        GeneStats {
            episodes: self.episodes,
            refits,
            refused,
            checked,
            refusal_rate: self.refusal_rate(),
            projected,
            failed_buffered: b0 as u64,
            successful_buffered: b1 as u64,
            starts: self.starts.len() as u64,
        }
    }

    /// Share of checked decoded states the validity check refused, over all refits.
    pub fn refusal_rate(&self) -> f64 {
        let [_, r, c, _] = self.totals;
        if c == 0 { 0.0 } else { r as f64 / c as f64 }
    }

    /// Run a refit now on what is buffered: train, generate `T` start states, clear the
    /// buffers. [`StartStrategy::end_episode`] calls it every `T` episodes. On error the
    /// buffers and the previous start states are kept.
    pub fn refit(&mut self) -> Result<&RefitReport, StartError> {
        let clock = Instant::now();
        let training: Vec<&[f32]> = self.failed.iter().chain(self.successful.iter()).collect();
        let mut keep_going = || self.interrupt_check.as_mut().is_none_or(|check| check());
        let (host_vae, train) =
            HostVae::train_checked(&training, &self.config.vae, &mut self.rng, &mut keep_going)
                .map_err(|e| match e {
                    VaeError::Interrupted { .. } => StartError::Interrupted,
                    e => e.into(),
                })?;
        let train_time = clock.elapsed();
        let (dim, k) = (self.state_dim, self.config.vae.latent_dim);
        /// [`Gene::generate`] at the compiled shape of the run's state size and `k`.
        struct Generate<'a> {
            gene: &'a mut Gene,
            host_vae: &'a HostVae,
        }
        impl AtShape for Generate<'_> {
            type Output = Result<Generated, StartError>;
            fn at<const S: usize, const K: usize>(self) -> Self::Output {
                self.gene.generate::<S, K>(self.host_vae)
            }
        }
        let generate = Generate {
            gene: self,
            host_vae: &host_vae,
        };
        let (starts, model, mut report) = at_shape(dim, k, generate)??;
        report.times.train = train_time;
        report.reconstruction_mse = train.reconstruction_mse;
        self.model = Some(model);
        self.starts = starts;
        self.next = 0;
        self.failed.clear();
        self.successful.clear();
        report.starts = self.starts.clone();
        let counts = [1, report.refused, report.checked, report.projected];
        for (total, n) in self.totals.iter_mut().zip(counts) {
            *total += n as u64;
        }
        if let Some(keep) = self.kept
            && self.refits.len() >= keep.get()
        {
            self.refits.drain(..=self.refits.len() - keep.get());
        }
        self.refits.push(report);
        Ok(&self.refits[self.refits.len() - 1])
    }

    /// Generation in gene-core with the VAE embedded in the `SC`-component shape.
    fn generate<const SC: usize, const K: usize>(
        &mut self,
        host_vae: &HostVae,
    ) -> Result<Generated, StartError> {
        let dim = self.state_dim;
        let vae = host_vae.to_core_embedded::<SC, K, 32, 32>()?;
        let t = self.config.period;
        let gen_config = GeneratorConfig {
            bandwidth: self.config.bandwidth,
            epsilon: self.config.epsilon,
            candidates: self.config.candidates,
            max_tries_per_state: self.config.max_tries_per_state,
            mode: self.config.mode,
            output: self.config.output,
        };
        let pad = |r: &Reservoir| -> Vec<[f32; SC]> {
            r.iter()
                .map(|s| {
                    let mut p = [0.0; SC];
                    p[..dim].copy_from_slice(s);
                    p
                })
                .collect()
        };
        let (failed, successful) = (pad(&self.failed), pad(&self.successful));
        // Room for an encoding range of 2,730 bandwidths at h/24 spacing; wider takes the tree.
        let lens = Workspace::<K>::lens(
            failed.len(),
            successful.len(),
            candidate_count(gen_config.candidates, t),
            1 << 16,
        );
        let unset = Encoded {
            z: [0.0; K],
            source: 0,
        };
        let mut enc0 = vec![unset; lens.failed_encodings];
        let mut enc1 = vec![unset; lens.successful_encodings];
        // k ≥ 2: room for the Taylor expansion gene-core takes when the encodings collapse
        // (2 MiB per KDE; a β = 1 refit's 37-D, k = 5 expansion uses about 0.2 MiB).
        let kde_storage = if K == 1 { lens.grid } else { 1 << 18 };
        let (mut grid0, mut grid1) = (vec![0.0; kde_storage], vec![0.0; kde_storage]);
        let mut candidates = vec![[0.0; K]; lens.candidates];
        let mut scores = vec![0.0; lens.candidates];
        let mut out = vec![[0.0; SC]; t];

        let mut times = StageTimes::default();
        let mut valid: Vec<Vec<f32>> = Vec::with_capacity(t);
        let (mut refused, mut checked, mut tries, mut spread) = (0, 0, 0, 0.0);
        let (mut replaced_by_nearest, mut projected) = (0, 0);
        let mut kde_methods = [None; 2];
        // `replacement_rounds` is validated (at most 100); saturating all the same.
        for round in 0..=self.config.replacement_rounds.saturating_add(1) {
            let missing = t - valid.len();
            if missing == 0 {
                break;
            }
            let fallback = round > self.config.replacement_rounds;
            let cfg = if fallback {
                GeneratorConfig {
                    output: Output::NearestBuffered,
                    ..gen_config
                }
            } else {
                gen_config
            };
            let mut last = Instant::now();
            let mut on_stage = |stage: Stage| {
                let now = Instant::now();
                let dt = now - last;
                last = now;
                match stage {
                    Stage::Encoded => times.encode += dt,
                    Stage::KdeFitted => times.kde += dt,
                    Stage::Scored => times.score += dt,
                    Stage::Sampled => times.sample += dt,
                }
            };
            let ws = Workspace {
                failed_encodings: &mut enc0,
                successful_encodings: &mut enc1,
                failed_grid: &mut grid0,
                successful_grid: &mut grid1,
                candidates: &mut candidates,
                scores: &mut scores,
            };
            let check = &mut self.interrupt_check;
            let report = gene_core::generate_interruptible(
                &vae,
                &failed,
                &successful,
                ws,
                &cfg,
                missing,
                &mut out,
                &mut self.rng,
                &mut on_stage,
                &mut || check.as_mut().is_none_or(|check| check()),
            )
            .map_err(|e| match e {
                gene_core::Error::Interrupted => StartError::Interrupted,
                e => e.into(),
            })?;
            tries += report.tries;
            spread = report.spread_in_bandwidths;
            kde_methods = [report.failed_method, report.successful_method];
            let decoded = cfg.output == Output::Decoded;
            for s in &out[..missing] {
                let mut s = s[..dim].to_vec();
                // A projection that leaves NaN or ±inf refuses the state: never a start.
                let mut finite = true;
                if let (true, Some(project)) = (decoded, &mut self.projection) {
                    projected += usize::from(project(&mut s));
                    finite = s.iter().all(|x| x.is_finite());
                }
                let ok = finite && self.validity.as_mut().is_none_or(|valid_fn| valid_fn(&s));
                // Every decoded state a projection or validity check saw is counted. Buffered
                // real states are checked too, but their refusals are not the decoder's: they
                // are dropped without counting.
                if decoded && (self.validity.is_some() || self.projection.is_some()) {
                    checked += 1;
                    refused += usize::from(!ok);
                }
                if ok {
                    valid.push(s);
                    // With the nearest-buffered output every round already takes buffered
                    // states: the fallback replaces nothing decoded.
                    replaced_by_nearest +=
                        usize::from(fallback && self.config.output == Output::Decoded);
                }
            }
        }
        let profile = if K == 1 {
            density_profile(&mut enc0, &mut enc1, gen_config.bandwidth, self.config.mode)?
        } else {
            Vec::new()
        };
        let model = Model {
            vae,
            bandwidth: gen_config.bandwidth,
        };
        let mut blob = vec![0; model.blob_len_embedded(dim)];
        model.to_blob_embedded(dim, &mut blob)?;
        let report = RefitReport {
            refit: self.totals[0] as usize + 1,
            episode: self.episodes,
            failed: failed.len(),
            successful: successful.len(),
            reconstruction_mse: 0.0,
            spread_in_bandwidths: spread,
            tries,
            refused,
            checked,
            projected,
            replaced_by_nearest,
            starts: Vec::new(),
            profile,
            kde_methods,
            times,
        };
        Ok((valid, blob, report))
    }
}

/// `[z, f0, f1, f]` at 200 points across the candidate box (1-D encodings), from the encodings
/// a generation left in its workspace.
fn density_profile<const K: usize>(
    enc0: &mut [Encoded<K>],
    enc1: &mut [Encoded<K>],
    h: Bandwidth,
    mode: Mode,
) -> Result<Vec<[f32; 4]>, StartError> {
    let densities = Densities::fit(enc0, &mut [], enc1, &mut [], h)?;
    let within = densities.candidate_box(h);
    let (lo, hi) = (within.lo[0], within.hi[0]);
    Ok((0..200)
        .map(|i| {
            let z = lo + (hi - lo) * i as f32 / 199.0;
            let mut q = [0.0; K];
            q[0] = z;
            // f0, f1: the failed and successful densities at z (paper Fig. 4).
            let (f0, f1) = (
                densities.failed_density(&q),
                densities.successful_density(&q),
            );
            [z, f0 as f32, f1 as f32, mode.score(f0, f1) as f32]
        })
        .collect())
}

impl StartStrategy for Gene {
    fn refits(&self) -> &[RefitReport] {
        Gene::refits(self)
    }

    fn refusal_rate(&self) -> Option<f64> {
        Some(Gene::refusal_rate(self))
    }

    fn name(&self) -> &'static str {
        match self.config.mode {
            Mode::Gene => "gene",
            Mode::GeneE => "gene-e",
        }
    }

    /// Record one state; a wrong length or a non-finite value is refused and changes nothing.
    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.state_dim)?;
        self.episode.extend_from_slice(state);
        Ok(())
    }

    /// File the episode's states in `B0` or `B1`; every `T` episodes, refit. A refit error is
    /// returned after the episode is filed (the loop stays usable; the next period retries).
    fn end_episode(&mut self, success: bool) -> Result<(), StartError> {
        let buffer = if success {
            &mut self.successful
        } else {
            &mut self.failed
        };
        for s in self.episode.chunks_exact(self.state_dim) {
            buffer.push(s, &mut self.rng);
        }
        self.episode.clear();
        self.episodes += 1;
        if self.episodes.is_multiple_of(self.config.period as u64) {
            self.refit()?;
        }
        Ok(())
    }

    /// A generated state with probability `p` (the next of this period's, cycling), else the
    /// initial state. Before the first refit, always the initial state.
    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        let coin = gene_core::rng::unit_f64(rng);
        if coin < self.config.p && !self.starts.is_empty() {
            let s = self.starts[self.next % self.starts.len()].clone();
            self.next += 1;
            Start::Generated(s)
        } else {
            Start::Initial
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(rng: &mut Pcg64) -> f32 {
        (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// A diagonal corridor from a start at progress 0.05 to a goal at progress 0.95: a state
    /// at progress `x` is `(x + n, x − n)` with small noise `n` across the corridor. Each episode
    /// is 30 states. Failed episodes (`B0`) cover progress [0.05, 0.65], or with no successes
    /// [0.05, 0.95] with four in five states crowded into [0.05, 0.35]. Successful episodes
    /// (`B1`, every third episode when `successes`) cover [0.35, 0.95]. So with successes
    /// `f0 = f1` on [0.35, 0.65] (both uniform over 0.6 of progress) and `|f0 − f1|` is large
    /// elsewhere.
    fn run(
        gene: &mut Gene,
        episodes: usize,
        successes: bool,
        seed: u64,
    ) -> (Vec<[f32; 2]>, Vec<[f32; 2]>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let (mut b0, mut b1) = (Vec::new(), Vec::new());
        for e in 0..episodes {
            let success = successes && e % 3 == 0;
            let states: Vec<[f32; 2]> = (0..30)
                .map(|i| {
                    let u = unit(&mut rng);
                    let x = match (success, successes) {
                        (true, _) => 0.35 + 0.6 * u,
                        (false, true) => 0.05 + 0.6 * u,
                        (false, false) if i % 5 != 0 => 0.05 + 0.3 * u,
                        (false, false) => 0.35 + 0.6 * u,
                    };
                    let n = 0.015 * (unit(&mut rng) - 0.5);
                    [x + n, x - n]
                })
                .collect();
            for s in &states {
                gene.observe(s).unwrap();
            }
            if success {
                b1.extend(states)
            } else {
                b0.extend(states)
            }
            gene.end_episode(success).unwrap();
        }
        (b0, b1)
    }

    fn config(seed: u64) -> GeneConfig {
        GeneConfig {
            period: 300,
            seed,
            ..GeneConfig::default()
        }
    }

    type Starts = Vec<Vec<f32>>;

    /// The starts of one refit with GENE's rejection sampling, and with it switched off (an
    /// envelope so wide that every candidate is accepted): same seed, so the same VAE and the
    /// same candidates, and the only difference is GENE's density preference.
    fn gene_and_blind(seed: u64, successes: bool) -> (Starts, Starts, Vec<[f32; 2]>) {
        let mut gene = Gene::new(2, config(seed)).unwrap();
        let (b0, b1) = run(&mut gene, 300, successes, seed + 100);
        let mut blind = Gene::new(
            2,
            GeneConfig {
                epsilon: 1e9,
                ..config(seed)
            },
        )
        .unwrap();
        run(&mut blind, 300, successes, seed + 100);
        let (g, r) = (&gene.refits()[0], &blind.refits()[0]);
        assert_eq!((g.failed, g.successful), (b0.len(), b1.len()));
        assert_eq!(
            g.reconstruction_mse, r.reconstruction_mse,
            "same seed, same VAE"
        );
        (g.starts.clone(), r.starts.clone(), b0)
    }

    /// How much more a region's odds are under GENE than under the density-blind sampler:
    /// `(a / (1 − a)) / (b / (1 − b))` for shares `a`, `b`. 1 means no preference.
    fn odds_ratio(a: f64, b: f64) -> f64 {
        (a / (1.0 - a)) / (b / (1.0 - b))
    }

    /// Share of `starts` whose progress along the corridor lies in `[lo, hi)`.
    fn share(starts: &[Vec<f32>], lo: f32, hi: f32) -> f64 {
        let progress = |s: &Vec<f32>| 0.5 * (s[0] + s[1]);
        starts
            .iter()
            .filter(|s| (lo..hi).contains(&progress(s)))
            .count() as f64
            / starts.len() as f64
    }

    /// B1 empty: `f = f0`, so generated states lie where B0 is sparse. Here B0's density on
    /// [0.35, 0.95] is 1/8 of that on [0.05, 0.35].
    #[test]
    fn with_no_successes_states_concentrate_in_low_density_regions_of_b0() {
        for seed in [1, 2, 3] {
            let (gene, blind, b0) = gene_and_blind(seed, false);
            let sparse = |v: &[Vec<f32>]| share(v, 0.35, 1.0);
            let at_buffered =
                b0.iter().filter(|s| 0.5 * (s[0] + s[1]) >= 0.35).count() as f64 / b0.len() as f64;
            eprintln!(
                "seed {seed}: share in B0's sparse part: GENE {:.2}, density-blind {:.2}, B0 itself {at_buffered:.2}",
                sparse(&gene),
                sparse(&blind)
            );
            assert!(
                odds_ratio(sparse(&gene), sparse(&blind)) > 1.3,
                "seed {seed}"
            );
            assert!(sparse(&gene) > 2.0 * at_buffered, "seed {seed}");
        }
    }

    /// B0 from the start, B1 towards the goal: generated states go where `f0` and `f1`
    /// balance, x ∈ [0.35, 0.65], rather than where one of them dominates.
    #[test]
    fn with_successes_states_concentrate_where_f0_and_f1_balance() {
        for seed in [4, 5, 6] {
            let (gene, blind, _) = gene_and_blind(seed, true);
            let balanced = |v: &[Vec<f32>]| share(v, 0.35, 0.65);
            eprintln!(
                "seed {seed}: share where f0 = f1: GENE {:.2}, density-blind {:.2}",
                balanced(&gene),
                balanced(&blind)
            );
            assert!(
                odds_ratio(balanced(&gene), balanced(&blind)) > 1.3,
                "seed {seed}"
            );
        }
    }

    /// A state size between compiled shapes (3 → 4) runs embedded and exports a model of its
    /// own size, which gene-core loads and decodes to the same starts' neighbourhood.
    #[test]
    fn odd_state_sizes_run_embedded_and_export_their_own_model() {
        let mut gene = Gene::new(
            3,
            GeneConfig {
                period: 50,
                ..config(21)
            },
        )
        .unwrap();
        let mut rng = Pcg64::seed_from_u64(22);
        for e in 0..50 {
            for i in 0..30 {
                let x = (i as f32 + unit(&mut rng)) / 30.0;
                gene.observe(&[x, 1.0 - x, 0.5 * x]).unwrap();
            }
            gene.end_episode(e % 4 == 0).unwrap();
        }
        let r = &gene.refits()[0];
        assert_eq!(r.starts.len(), 50);
        assert!(
            r.starts
                .iter()
                .all(|s| s.len() == 3 && s.iter().all(|v| v.is_finite()))
        );
        let model =
            gene_core::Model::<3, 1, 32, 32>::from_blob(gene.model_blob().unwrap()).unwrap();
        // The exported model reproduces the loop's decoder on an encoding of a start.
        let z = model.vae.encode(&[0.5, 0.5, 0.25]).unwrap();
        assert!(model.vae.decode(&z).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn same_seed_gives_bit_identical_starts() {
        let starts = |seed| {
            let mut gene = Gene::new(2, config(seed)).unwrap();
            run(&mut gene, 300, true, 9);
            gene.refits()[0]
                .starts
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(starts(5), starts(5));
        assert_ne!(starts(5), starts(6));
    }

    #[test]
    fn refused_states_are_counted_and_replaced() {
        // Refuse every decoded state right of x = 0.5: refusals are counted, and every start
        // handed out passes the check.
        let mut gene = Gene::new(2, config(7))
            .unwrap()
            .with_validity(|s| s[0] <= 0.5);
        run(&mut gene, 300, false, 8);
        let r = &gene.refits()[0];
        assert!(r.refused > 0 && r.checked >= r.refused);
        assert!(!r.starts.is_empty() && r.starts.len() <= 300);
        assert!(r.starts.iter().all(|s| s[0] <= 0.5));
        assert!(gene.refusal_rate() > 0.0);
    }

    /// One period of 20 episodes of 30 states (seed 3) whose refit, at its end, is interrupted.
    fn interrupted_period(gene: &mut Gene) {
        let mut rng = Pcg64::seed_from_u64(3);
        for e in 0..20 {
            for _ in 0..30 {
                gene.observe(&[unit(&mut rng), unit(&mut rng)]).unwrap();
            }
            let r = gene.end_episode(e % 3 == 0);
            if e < 19 {
                r.unwrap();
            } else {
                assert!(matches!(r, Err(StartError::Interrupted)), "{r:?}");
            }
        }
    }

    /// An interrupt check that says stop ends the refit with `Interrupted` and keeps the
    /// buffers and previous starts; the next period retries; a check that never says stop
    /// changes no bit.
    #[test]
    fn an_interrupt_check_stops_a_refit_and_the_loop_retries() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
        let small = GeneConfig {
            period: 20,
            ..config(4)
        };
        let (stop, calls) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicUsize::new(0)),
        );
        let (s, c) = (Arc::clone(&stop), Arc::clone(&calls));
        let mut gene = Gene::new(2, small).unwrap().with_interrupt_check(move || {
            c.fetch_add(1, Ordering::Relaxed);
            !s.load(Ordering::Relaxed)
        });
        let mut plain = Gene::new(2, small).unwrap();
        run(&mut gene, 20, true, 9);
        run(&mut plain, 20, true, 9);
        // Called at every optimiser step (600 states, batch 16, 3 epochs = 38 · 3 steps) and
        // at generation's 4 stage boundaries (one round; 600 states and 200 candidates are
        // below one check's stride of 1,024).
        assert_eq!(calls.load(Ordering::Relaxed), 38 * 3 + 4);
        assert_eq!(gene.refits()[0].starts, plain.refits()[0].starts);
        let first = gene.refits()[0].starts.clone();

        stop.store(true, Ordering::Relaxed);
        interrupted_period(&mut gene);
        let st = gene.stats();
        assert_eq!((st.episodes, st.refits), (40, 1));
        assert_eq!(st.failed_buffered + st.successful_buffered, 600);
        assert_eq!(gene.refits().len(), 1);
        // The previous starts are still handed out.
        let mut coin = Pcg64::seed_from_u64(1);
        let Start::Generated(s0) = (0..100)
            .map(|_| gene.next_start(&mut coin))
            .find(|s| matches!(s, Start::Generated(_)))
            .unwrap()
        else {
            unreachable!()
        };
        assert!(first.contains(&s0));
        // Allowed again: the next period's refit trains on both periods' states.
        stop.store(false, Ordering::Relaxed);
        run(&mut gene, 20, true, 10);
        assert_eq!(gene.stats().refits, 2);
        assert_eq!(gene.refits()[1].failed + gene.refits()[1].successful, 1200);
    }

    /// A stop asked for during generation (after training) ends the refit the same way: no
    /// refit counted, the period's states kept for the next one.
    #[test]
    fn an_interrupt_during_generation_keeps_the_buffers() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicUsize, Ordering};
        let small = GeneConfig {
            period: 20,
            ..config(4)
        };
        for stop_at in 38 * 3 + 1..=38 * 3 + 4 {
            let calls = Arc::new(AtomicUsize::new(0));
            let c = Arc::clone(&calls);
            let mut gene = Gene::new(2, small)
                .unwrap()
                .with_interrupt_check(move || c.fetch_add(1, Ordering::Relaxed) + 1 != stop_at);
            interrupted_period(&mut gene);
            assert_eq!(calls.load(Ordering::Relaxed), stop_at);
            let st = gene.stats();
            assert_eq!((st.refits, st.starts), (0, 0));
            assert_eq!(st.failed_buffered + st.successful_buffered, 600);
        }
    }

    #[test]
    fn kept_reports_bound_the_history_and_the_counts_still_cover_every_refit() {
        let make = || {
            Gene::new(
                2,
                GeneConfig {
                    period: 20,
                    ..config(4)
                },
            )
            .unwrap()
            .with_validity(|s| s[0] <= 0.5)
        };
        let mut all = make();
        let mut last_two = make().keep_reports(std::num::NonZeroUsize::new(2).unwrap());
        run(&mut all, 100, true, 9);
        run(&mut last_two, 100, true, 9);
        assert_eq!(all.refits().len(), 5);
        // The same refits (same seed), of which the last two are kept, numbered as they ran
        // (times aside).
        fn seen(rs: &[RefitReport]) -> Vec<(usize, u64, usize, usize, usize, &Starts)> {
            rs.iter()
                .map(|r| {
                    (
                        r.refit,
                        r.episode,
                        r.successful,
                        r.refused,
                        r.checked,
                        &r.starts,
                    )
                })
                .collect()
        }
        assert_eq!(seen(last_two.refits()), seen(&all.refits()[3..]));
        assert_eq!(last_two.refits()[1].refit, 5);
        assert!(all.refits().iter().map(|r| r.refused).sum::<usize>() > 0);
        // Counters over all five.
        assert_eq!(last_two.stats(), all.stats());
        assert_eq!(last_two.stats().refits, 5);
        assert_eq!(last_two.refusal_rate(), all.refusal_rate());
        // Keeping fewer later drops the oldest at once.
        let one = last_two.keep_reports(std::num::NonZeroUsize::MIN);
        assert_eq!(seen(one.refits()), seen(&all.refits()[4..]));
    }

    /// With the nearest-buffered output the starts are buffered states: the check still
    /// applies, but a refusal is the environment's own state, so nothing is counted, not even
    /// as replaced by the nearest (the fallback round replaces nothing decoded).
    #[test]
    fn nearest_buffered_refusals_are_redrawn_uncounted() {
        let mut gene = Gene::new(
            2,
            GeneConfig {
                output: Output::NearestBuffered,
                replacement_rounds: 2,
                ..config(7)
            },
        )
        .unwrap()
        .with_validity(|s| s[0] <= 0.5);
        run(&mut gene, 300, false, 8);
        let r = &gene.refits()[0];
        assert_eq!((r.refused, r.checked, r.replaced_by_nearest), (0, 0, 0));
        assert!(!r.starts.is_empty() && r.starts.iter().all(|s| s[0] <= 0.5));
        assert_eq!(gene.refusal_rate(), 0.0);
        // The decoded output under the same check counts its refusals.
        let mut decoded = Gene::new(
            2,
            GeneConfig {
                replacement_rounds: 2,
                ..config(7)
            },
        )
        .unwrap()
        .with_validity(|s| s[0] <= 0.5);
        run(&mut decoded, 300, false, 8);
        assert!(decoded.refits()[0].refused > 0);
    }

    #[test]
    fn projected_states_are_counted_checked_and_handed_out_projected() {
        // The same data and seed as above, with a projection that clamps x into [0, 0.5]
        // first: what the check refused before is now moved inside and counted as projected.
        let mut gene = Gene::new(2, config(7))
            .unwrap()
            .with_validity(|s| s[0] <= 0.5)
            .with_projection(|s| {
                let changed = s[0] > 0.5;
                s[0] = s[0].min(0.5);
                changed
            });
        run(&mut gene, 300, false, 8);
        let r = &gene.refits()[0];
        assert_eq!(r.refused, 0);
        assert_eq!(r.starts.len(), 300);
        assert!(r.projected > 0 && r.projected <= r.checked, "{r:?}");
        assert!(r.starts.iter().all(|s| s[0] <= 0.5));
        // The projected ones are on the border now, exactly.
        let on_border = r.starts.iter().filter(|s| s[0] == 0.5).count();
        assert!(on_border >= r.projected, "{on_border} < {}", r.projected);
        assert_eq!(gene.stats().projected, r.projected as u64);
        // Without a projection the count stays 0.
        let mut plain = Gene::new(2, config(7)).unwrap().with_validity(|_| true);
        run(&mut plain, 300, false, 8);
        assert_eq!(plain.refits()[0].projected, 0);
    }

    #[test]
    fn a_projection_that_leaves_nan_or_inf_refuses_the_state() {
        // Without a validity check: a projection writing NaN into states right of 0.5 and
        // +inf into those below 0.1. Those are refused and replaced; no start is non-finite.
        let mut gene = Gene::new(2, config(7)).unwrap().with_projection(|s| {
            if s[0] > 0.5 {
                s[1] = f32::NAN;
            } else if s[0] < 0.1 {
                s[0] = f32::INFINITY;
            }
            true
        });
        run(&mut gene, 300, false, 8);
        let r = &gene.refits()[0];
        assert!(r.refused > 0 && r.refused < r.checked, "{r:?}");
        assert!(!r.starts.is_empty());
        assert!(
            r.starts.iter().flatten().all(|x| x.is_finite()),
            "{:?}",
            r.starts
        );
        assert!(gene.refusal_rate() > 0.0 && gene.refusal_rate() < 1.0);
    }

    #[test]
    fn next_start_follows_p_and_bad_states_are_refused() {
        let mut gene = Gene::new(
            2,
            GeneConfig {
                p: 0.25,
                ..config(11)
            },
        )
        .unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        assert_eq!(gene.next_start(&mut rng), Start::Initial);
        run(&mut gene, 300, false, 12);
        let generated = (0..4000)
            .filter(|_| matches!(gene.next_start(&mut rng), Start::Generated(_)))
            .count();
        assert!(
            (generated as f64 / 4000.0 - 0.25).abs() < 0.03,
            "{generated}"
        );
        assert!(matches!(
            gene.observe(&[0.1]),
            Err(StartError::DimensionMismatch {
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            gene.observe(&[0.1, f32::NAN]),
            Err(StartError::NonFiniteState { index: 1 })
        ));
        assert!(
            Gene::new(
                2,
                GeneConfig {
                    p: 1.5,
                    ..config(0)
                }
            )
            .is_err()
        );
        assert!(
            Gene::new(
                2,
                GeneConfig {
                    period: 0,
                    ..config(0)
                }
            )
            .is_err()
        );
        assert!(Gene::new(0, config(0)).is_err() && Gene::new(65, config(0)).is_err());
        let bad_k = GeneConfig {
            vae: VaeConfig {
                latent_dim: 9,
                ..VaeConfig::default()
            },
            ..config(0)
        };
        assert!(Gene::new(2, bad_k).is_err());
    }

    /// Issue 15: every setting is range-checked before anything is allocated or looped over
    /// by it (these values aborted, panicked, wrapped or ran for minutes).
    #[test]
    fn issue_15_out_of_range_settings_are_invalid_config() {
        let vae = |v: VaeConfig| GeneConfig {
            vae: v,
            ..config(0)
        };
        let d = VaeConfig::default();
        let bad = [
            GeneConfig {
                period: MAX_PERIOD + 1,
                ..config(0)
            },
            GeneConfig {
                candidates: 1 << 40,
                ..config(0)
            },
            GeneConfig {
                candidates: usize::MAX,
                ..config(0)
            },
            GeneConfig {
                buffer_capacity: MAX_BUFFER_CAPACITY + 1,
                ..config(0)
            },
            GeneConfig {
                max_tries_per_state: 0,
                ..config(0)
            },
            GeneConfig {
                max_tries_per_state: usize::MAX,
                ..config(0)
            },
            GeneConfig {
                period: MAX_PERIOD,
                max_tries_per_state: MAX_TRIES_PER_STATE,
                ..config(0)
            },
            GeneConfig {
                replacement_rounds: usize::MAX,
                ..config(0)
            },
            GeneConfig {
                replacement_rounds: usize::MAX - 1,
                ..config(0)
            },
            GeneConfig {
                replacement_rounds: MAX_REPLACEMENT_ROUNDS + 1,
                ..config(0)
            },
            GeneConfig {
                epsilon: 1e10,
                ..config(0)
            },
            vae(VaeConfig {
                learning_rate: 1e300,
                ..d
            }),
            vae(VaeConfig {
                epochs: usize::MAX,
                ..d
            }),
            vae(VaeConfig {
                batch_size: usize::MAX,
                ..d
            }),
        ];
        // A bandwidth out of range cannot even be built.
        assert!(Bandwidth::new(1e-45).is_err() && Bandwidth::new(1e4).is_err());
        for cfg in bad {
            assert!(
                matches!(cfg.validate(), Err(StartError::InvalidConfig(_))),
                "{cfg:?}"
            );
            assert!(
                matches!(Gene::new(2, cfg), Err(StartError::InvalidConfig(_))),
                "{cfg:?}"
            );
        }
        // The bounds themselves are accepted.
        let edge = GeneConfig {
            period: MAX_PERIOD,
            candidates: MAX_CANDIDATES,
            buffer_capacity: MAX_BUFFER_CAPACITY,
            max_tries_per_state: MAX_TRIES_PER_ROUND / MAX_PERIOD,
            replacement_rounds: MAX_REPLACEMENT_ROUNDS,
            bandwidth: Bandwidth::new(*BANDWIDTH_RANGE.start()).unwrap(),
            epsilon: MAX_EPSILON,
            vae: VaeConfig {
                learning_rate: crate::vae::MAX_LEARNING_RATE,
                epochs: crate::vae::MAX_EPOCHS,
                batch_size: crate::vae::MAX_BATCH_SIZE,
                ..d
            },
            ..config(0)
        };
        assert!(edge.validate().is_ok(), "{:?}", edge.validate());
        assert!(GeneConfig::default().validate().is_ok());
    }

    /// Issue 15: a learning rate that blows training up is reported as divergence (not as a
    /// non-finite state), the episode is kept and the loop stays usable.
    #[test]
    fn issue_15_diverged_training_is_its_own_error() {
        let mut gene = Gene::new(
            2,
            GeneConfig {
                period: 30,
                buffer_capacity: 2000,
                vae: VaeConfig {
                    learning_rate: crate::vae::MAX_LEARNING_RATE,
                    batch_size: 4,
                    ..VaeConfig::default()
                },
                ..config(1)
            },
        )
        .unwrap();
        // The C tests' episodes: the diagonal of [0, 1]², every third successful.
        let mut rng = Pcg64::seed_from_u64(9);
        let mut last = Ok(());
        for e in 0..30 {
            let success = e % 3 == 0;
            for _ in 0..30 {
                let u = (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
                let x = if success { 0.5 + 0.5 * u } else { 0.6 * u };
                gene.observe(&[x, x]).unwrap();
            }
            last = gene.end_episode(success);
        }
        assert!(
            matches!(last, Err(StartError::Vae(VaeError::Diverged { .. }))),
            "{last:?}"
        );
        assert_eq!(gene.episodes(), 30);
        assert!(gene.refits().is_empty() && gene.model_blob().is_none());
        gene.observe(&[0.0, 0.0]).unwrap();
    }
}
