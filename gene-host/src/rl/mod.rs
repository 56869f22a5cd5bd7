//! Reinforcement-learning algorithms (paper Table 3's base learners): PPO (Maze), TRPO (Maze
//! Ant) and MADDPG (Cooperative Navigation). Each reads top to bottom in its own file; the
//! pieces they share (GAE, Gaussian policies, replay) live once here or in [`crate::nn`].
//!
//! Learners know environments only through observations, actions and rewards, and know
//! nothing of GENE: the experiment runner drives them through [`Agent`] / [`MultiAgent`],
//! one call per environment step. Start-state methods change where episodes begin, not this
//! interface. (RND adds an intrinsic reward to what the runner passes in, [`rnd::Rnd`]; HER
//! adds relabelled transitions to MADDPG's replay through [`OffPolicyMultiAgent`],
//! [`her::Her`] — both hook in at the learner.)

pub mod common;
pub mod her;
pub mod maddpg;
pub mod noise;
pub mod ppo;
pub mod replay;
pub mod rnd;
pub mod trpo;

use rand_core::RngCore;

/// Errors of learners.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RlError {
    /// A vector (an observation, a reward list, a batch) has the wrong length.
    #[error("{what}{} has length {got}, expected {expected}", of_agent(.agent))]
    WrongLength {
        /// What it is, e.g. `"observation"`, `"next observation"`.
        what: &'static str,
        /// The agent it belongs to, for a multi-agent learner's per-agent vectors.
        agent: Option<usize>,
        /// The length the learner was built for.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("value {index} of the {what}{} is NaN or infinite", of_agent(.agent))]
    NonFinite {
        /// What it is, e.g. `"observation"`, `"reward"` (a scalar is its value 0).
        what: &'static str,
        /// The agent it belongs to, for a multi-agent learner's per-agent vectors.
        agent: Option<usize>,
        /// Index of the first offending value.
        index: usize,
    },
    /// `observe` was called with no explored `act` before it (or its transition was taken).
    #[error("observe without a preceding explored act")]
    NoExploredAct,
    /// Another input the learner cannot take in its state (an empty buffer to update from,
    /// mismatched parameter sets, goal rules that refuse a state).
    #[error("bad input: {0}")]
    BadInput(String),
    /// A setting is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(&'static str),
    /// A network error.
    #[error(transparent)]
    Nn(#[from] crate::nn::NnError),
    /// An update produced non-finite parameters (it was rolled back).
    #[error("update diverged: {0}")]
    Diverged(&'static str),
}

/// `" of agent i"` for a per-agent vector, nothing otherwise (for [`RlError`]'s messages).
fn of_agent(agent: &Option<usize>) -> String {
    agent.map(|i| format!(" of agent {i}")).unwrap_or_default()
}

/// Statistics of one learner update, with stable keys for logs (`losses/...`, `charts/...`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateStats {
    /// `(key, value)` pairs, e.g. `("losses/value", 0.12)`.
    pub values: Vec<(&'static str, f64)>,
}

/// A single-agent learner. The runner calls [`Agent::act`] with the current observation,
/// steps the environment with the action, then calls [`Agent::observe`] with what followed.
/// The learner updates itself when it has collected enough (its batch size).
pub trait Agent {
    /// The action for `obs`: sampled from the policy when `explore`, its mean/mode otherwise
    /// (evaluation). Calls with `explore = false` record nothing.
    /// Errors: [`RlError::WrongLength`] or [`RlError::NonFinite`] for a bad observation,
    /// checked before anything else, so that a refused call draws nothing from `rng` and
    /// changes nothing (an earlier explored act stays the one the next `observe` completes).
    fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f32>, RlError>;
    /// The outcome of the last explored `act`: reward (binary reward plus any intrinsic
    /// bonus), the next observation, and the two end flags (never merged: a truncated
    /// episode is bootstrapped, a terminated one is not). Returns the stats of an update if
    /// this transition completed a batch.
    fn observe(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError>;
    /// A frozen copy of the exploring policy that acts through `&self`, so that several envs
    /// can be stepped at once on threads (vectorised rollouts); `None` (the default) for a
    /// learner that cannot hand its acting out (MADDPG, RND's wrapper).
    fn actor(&self) -> Option<common::GaussianActor> {
        None
    }
    /// Makes `acted`, what an explored act of a copy from [`Agent::actor`] returned, the
    /// explored act that the next `observe` completes (in place of any of the learner's own).
    /// Refused ([`RlError::BadInput`]) by a learner without an actor.
    fn take_acted(&mut self, acted: common::Pending) -> Result<(), RlError> {
        let _ = acted;
        Err(RlError::BadInput(
            "this learner takes only transitions of its own acts".into(),
        ))
    }
    /// [`Agent::observe`] for a transition that a copy from [`Agent::actor`] acted:
    /// [`Agent::take_acted`], then `observe`.
    fn observe_acted(
        &mut self,
        acted: common::Pending,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        self.take_acted(acted)?;
        self.observe(reward, next_obs, terminated, truncated, rng)
    }
}

/// A boxed learner is a learner (so wrappers such as [`rnd::Rnd`] take a `Box<dyn Agent>`).
impl<A: Agent + ?Sized> Agent for Box<A> {
    fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f32>, RlError> {
        (**self).act(obs, explore, rng)
    }
    fn observe(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        (**self).observe(reward, next_obs, terminated, truncated, rng)
    }
    fn actor(&self) -> Option<common::GaussianActor> {
        (**self).actor()
    }
    fn take_acted(&mut self, acted: common::Pending) -> Result<(), RlError> {
        (**self).take_acted(acted)
    }
}

/// A multi-agent learner over a PettingZoo-style parallel environment, one observation and
/// action per agent. Centralised critics see all agents' observations and actions.
pub trait MultiAgent {
    /// Actions for every agent; noisy when `explore`, deterministic otherwise.
    /// Errors: as [`Agent::act`] (the agent count, each agent's length, finiteness).
    fn act(
        &mut self,
        obs: &[Vec<f32>],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Vec<f32>>, RlError>;
    /// The outcome of the last explored `act` (per-agent rewards, next observations, the
    /// episode's end flags). Returns update stats when an update ran.
    fn observe(
        &mut self,
        rewards: &[f32],
        next_obs: &[Vec<f32>],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError>;
}

/// A multi-agent learner with a replay buffer that takes transitions it did not act in: the
/// one hook HER ([`her::Her`]) needs. Storing is not an environment step, so it moves no
/// update schedule (but the stored transitions count in the buffer's size, e.g. towards a
/// warm-up threshold on it).
pub trait OffPolicyMultiAgent: MultiAgent {
    /// Stores `transition` in the replay buffer, where the next updates may sample it.
    /// Errors: [`RlError::WrongLength`] or [`RlError::NonFinite`] (nothing is stored then).
    fn store_transition(&mut self, transition: replay::Transition<'_>) -> Result<(), RlError>;
}
