//! Start-state methods: where each training episode begins. GENE and the baselines share the
//! one small [`StartStrategy`] trait, so each method is one file and the experiment runner
//! drives them all the same way. (RND and HER change the learner, not the start, and hook in
//! there instead.)

use rand_core::RngCore;

pub mod gene;

pub use gene::{Gene, GeneConfig, HIDDEN, MAX_STATE_DIM, RefitReport, StageTimes};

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
