//! Start-state methods: where each training episode begins (for Goal GAN, with which goal). GENE and the baselines share the
//! one small [`StartStrategy`] trait, so each method is one file and the experiment runner
//! drives them all the same way. (RND and HER change the learner, not the start, and hook in
//! there instead.) [`Rcg`] also needs the environment's dynamics for its random walks: it takes
//! them through the small [`rcg::RandomWalk`] trait, over a second copy of the environment.

use rand_core::RngCore;

pub mod demonstration;
pub mod gene;
pub mod go_explore;
pub mod goal_gan;
pub mod history;
#[cfg(feature = "lab")]
pub mod rcg;
pub mod skew_fit;
pub mod uniform;

pub use demonstration::Demonstration;
pub use gene::{Gene, GeneConfig, GeneStats, HIDDEN, MAX_STATE_DIM, RefitReport, StageTimes};
pub use go_explore::{ArchiveSnapshot, CELL_SIZE_RANGE, GoExplore, GoExploreConfig};
pub use goal_gan::{GoalGan, GoalGanConfig, IterationReport};
pub use history::History;
#[cfg(feature = "lab")]
pub use rcg::{EnvWalk, ParallelEnvWalk, RandomWalk, Rcg, RcgConfig, RoundReport, RoundSummary};
pub use skew_fit::{SkewFit, SkewFitConfig, SkewFitRefit};
pub use uniform::Uniform;

/// Where the next episode starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// The environment's own initial state.
    Initial,
    /// A state chosen by the method, in the environment's generator slice.
    Generated(Vec<f32>),
}

/// Errors of start-state methods.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StartError {
    /// A state had the wrong number of components.
    #[error("state has {got} components, expected {expected}")]
    DimensionMismatch {
        /// Components the method was built for.
        expected: usize,
        /// Components given.
        got: usize,
    },
    /// A state held NaN or ±inf.
    #[error("state component {index} is NaN or infinite")]
    NonFiniteState {
        /// The first non-finite component.
        index: usize,
    },
    /// A setting is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(&'static str),
    /// VAE training failed.
    #[error(transparent)]
    Vae(#[from] crate::vae::VaeError),
    /// The generator (gene-core) refused.
    #[error("generator: {0}")]
    Core(#[from] gene_core::Error),
    /// The environment refused a state (e.g. a random walk's starting point).
    #[cfg(feature = "lab")]
    #[error("environment refused a state: {0}")]
    Refused(#[from] crate::env::InvalidState),
    /// The environment refused an action (a random walk's step).
    #[cfg(feature = "lab")]
    #[error("environment refused an action: {0}")]
    Action(#[from] crate::env::ActionError),
    /// A network (Goal GAN's) failed.
    #[error("network: {0}")]
    Nn(#[from] crate::nn::NnError),
    /// The refit was stopped by the loop's interrupt check (`Gene::with_interrupt_check`); its
    /// buffers and the previous start states are kept, as after a training failure.
    #[error("the refit was interrupted")]
    Interrupted,
}

/// What every start-state method does: watch the states of the current episode, learn from its
/// outcome, choose where the next one starts.
pub trait StartStrategy {
    /// A short stable name (`"gene"`, `"uniform"`, ...), used in run names and results.
    fn name(&self) -> &'static str;
    /// One state of the current episode, in the environment's generator slice.
    fn observe(&mut self, state: &[f32]) -> Result<(), StartError>;
    /// The current episode ended; `success` when it reached the goal.
    fn end_episode(&mut self, success: bool) -> Result<(), StartError>;
    /// Where the next episode starts.
    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start;
    /// What the method decided over the run so far, for `result.json` (Goal GAN's iterations,
    /// RCG's rounds); [`MethodReport::None`] for methods with nothing to say (the default).
    fn report(&self) -> MethodReport {
        MethodReport::None
    }
    /// The generator's refits so far (GENE's; empty, the default, for the other methods).
    fn refits(&self) -> &[RefitReport] {
        &[]
    }
    /// Share of generated states the environment refused (GENE's; `None`, the default, for
    /// methods that do not generate states).
    fn refusal_rate(&self) -> Option<f64> {
        None
    }
}

/// A start method's own record of what it decided, as `result.json` holds it
/// (`{"kind": "rcg", "entries": [...]}`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", content = "entries", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum MethodReport {
    /// Nothing to report.
    #[default]
    None,
    /// Goal GAN: one line per iteration.
    GoalGan(Vec<goal_gan::IterationReport>),
    /// RCG: one line per round.
    #[cfg(feature = "lab")]
    Rcg(Vec<rcg::RoundSummary>),
    /// Go-Explore: the archive's size every `T` episodes.
    GoExplore(Vec<go_explore::ArchiveSnapshot>),
    /// Skew-Fit: one line per refit.
    SkewFit(Vec<skew_fit::SkewFitRefit>),
}

/// A uniform reservoir of states with a runtime capacity and dimension (Vitter's algorithm R,
/// the step shared with gene-core's fixed-size buffer).
#[derive(Debug, Clone)]
pub(crate) struct Reservoir {
    dim: usize,
    states: Vec<f32>,
    seen: u64,
    capacity: usize,
}

impl Reservoir {
    pub(crate) fn new(dim: usize, capacity: usize) -> Self {
        Self {
            dim,
            states: Vec::new(),
            seen: 0,
            capacity,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.states.len() / self.dim
    }

    pub(crate) fn push(&mut self, s: &[f32], rng: &mut rand_pcg::Pcg64) {
        if self.len() < self.capacity {
            self.states.extend_from_slice(s);
        } else if let Some(j) =
            gene_core::buffer::reservoir_replacement(self.seen, self.capacity, rng)
        {
            self.states[j * self.dim..(j + 1) * self.dim].copy_from_slice(s);
        }
        self.seen += 1;
    }

    pub(crate) fn get(&self, i: usize) -> &[f32] {
        &self.states[i * self.dim..(i + 1) * self.dim]
    }

    pub(crate) fn iter(&self) -> std::slice::ChunksExact<'_, f32> {
        self.states.chunks_exact(self.dim)
    }

    pub(crate) fn clear(&mut self) {
        self.states.clear();
        self.seen = 0;
    }
}

/// The first non-finite component of `x`, as an error.
pub(crate) fn check_state(x: &[f32], expected: usize) -> Result<(), StartError> {
    if x.len() != expected {
        return Err(StartError::DimensionMismatch {
            expected,
            got: x.len(),
        });
    }
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StartError::NonFiniteState { index }),
        None => Ok(()),
    }
}

/// The base learner alone (`--method none`): every episode starts from the initial state.
#[derive(Debug, Clone, Copy, Default)]
pub struct InitialOnly;

impl StartStrategy for InitialOnly {
    fn name(&self) -> &'static str {
        "none"
    }
    fn observe(&mut self, _state: &[f32]) -> Result<(), StartError> {
        Ok(())
    }
    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        Ok(())
    }
    fn next_start(&mut self, _rng: &mut dyn RngCore) -> Start {
        Start::Initial
    }
}
