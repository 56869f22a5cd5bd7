//! The three sparse-reward environments of the GENE paper (Jiang & Lu, AAAI 2020, Section 5):
//! [`maze::Maze`], [`maze_ant::MazeAnt`] and [`coop_nav::CoopNav`], plus PNG rendering.
//!
//! Single-agent envs implement [`Env`], shaped like Gymnasium's `Env` (`reset(seed)`, `step`
//! returning `terminated` and `truncated` separately, Box spaces). The multi-agent env
//! implements [`ParallelEnv`], shaped like PettingZoo's parallel API (per-agent observations,
//! actions and rewards, `state()` for centralised critics). Both build on [`StartStates`], the
//! only face that start-state methods (GENE and its baselines) see: the full state, its
//! validity, `set_state`, and the slice of the state that the generator models.
//!
//! Rewards are binary: `+1` on success, else `0`. `reset(Some(seed))` reseeds the env's RNG,
//! `reset(None)` keeps drawing from the current stream (Gymnasium's convention).

pub mod coop_nav;
pub mod goal_conditioned;
pub mod maze;
pub mod maze_ant;
pub mod render;

use thiserror::Error;

/// A box-shaped space: every component `i` lies in `[low[i], high[i]]` (Gymnasium's `Box`).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Lower bounds, one per component (may be `-inf`).
    pub low: Vec<f32>,
    /// Upper bounds, one per component (may be `+inf`).
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// A box of `dim` components all bounded by `[low, high]`.
    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        Self {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Whether `x` has the right length and every component lies within its bounds.
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }
}

/// What a single-agent [`Env::step`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub observation: Vec<f32>,
    /// `1.0` when the step reached the goal, else `0.0`.
    pub reward: f32,
    /// The episode ended inside the task (goal reached).
    pub terminated: bool,
    /// The episode was cut by the time limit (never merged with `terminated`).
    pub truncated: bool,
}

/// What a multi-agent [`ParallelEnv::step`] returns, one entry per agent (PettingZoo parallel).
#[derive(Debug, Clone, PartialEq)]
pub struct ParallelStep {
    /// Per-agent observations after the step.
    pub observations: Vec<Vec<f32>>,
    /// Per-agent rewards (`1.0` each when the team succeeded, else `0.0`).
    pub rewards: Vec<f32>,
    /// Per-agent termination flags (the task ended in success).
    pub terminations: Vec<bool>,
    /// Per-agent truncation flags (time limit).
    pub truncations: Vec<bool>,
}

/// A refused action: the env is left unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ActionError {
    /// The action has the wrong number of components.
    #[error("action has {got} components, expected {expected}")]
    WrongLength {
        /// Components the action space has.
        expected: usize,
        /// Components given.
        got: usize,
    },
    /// A component is NaN or infinite (finite out-of-range values are clamped instead).
    #[error("action component {index} is not finite")]
    NonFinite {
        /// Index of the first offending component.
        index: usize,
    },
    /// The multi-agent env got actions for the wrong number of agents.
    #[error("got actions for {got} agents, expected {expected}")]
    WrongAgentCount {
        /// Number of agents in the env.
        expected: usize,
        /// Number of actions given.
        got: usize,
    },
    /// `step` was called after the episode ended, before `reset` or `set_state`.
    #[error("the episode is over: call reset or set_state first")]
    EpisodeOver,
}

/// A refused state: `set_state` / `set_generator_state` leave the env unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InvalidState {
    /// The state vector has the wrong number of components.
    #[error("state has {got} components, expected {expected}")]
    WrongLength {
        /// Components the env's state has.
        expected: usize,
        /// Components given.
        got: usize,
    },
    /// A component is NaN or infinite.
    #[error("state component {index} is not finite")]
    NonFinite {
        /// Index of the first offending component.
        index: usize,
    },
    /// A position lies outside the `[0,1]^2` field.
    #[error("position ({x}, {y}) lies outside the [0,1]^2 field")]
    OutsideField {
        /// Normalised x.
        x: f32,
        /// Normalised y.
        y: f32,
    },
    /// A position lies inside (or on) a wall.
    #[error("position ({x}, {y}) lies inside a wall")]
    InsideWall {
        /// Normalised x.
        x: f32,
        /// Normalised y.
        y: f32,
    },
    /// A limb (one of an articulated body's segments) would start inside a wall or across the
    /// field's border.
    #[error("leg {leg} would start inside a wall or the border (at ({x}, {y}))")]
    LimbInWall {
        /// The leg, in the env's leg order.
        leg: usize,
        /// Normalised x of the offending segment's far end.
        x: f32,
        /// Normalised y of the offending segment's far end.
        y: f32,
    },
    /// A joint angle lies past its limits.
    #[error("joint {joint} angle {angle} rad lies outside [{low}, {high}]")]
    JointLimit {
        /// Joint index in the env's joint order.
        joint: usize,
        /// The angle given, in radians.
        angle: f32,
        /// Lower limit, in radians.
        low: f32,
        /// Upper limit, in radians.
        high: f32,
    },
    /// A body would start below the floor.
    #[error("a body would start below the floor (lowest point {z} m)")]
    BelowFloor {
        /// Height of the lowest point, in metres.
        z: f32,
    },
    /// An orientation quaternion is not of unit length.
    #[error("orientation quaternion has norm {norm}, expected 1")]
    NotUnitQuaternion {
        /// The norm given.
        norm: f32,
    },
    /// Two agents would start at the same point (MPE's contact force divides by their
    /// distance).
    #[error("agents {a} and {b} coincide")]
    CoincidentAgents {
        /// The earlier agent.
        a: usize,
        /// The later agent.
        b: usize,
    },
    /// Redundant components of the state disagree (e.g. relative positions in an observation
    /// that do not match the absolute positions).
    #[error("state component {index} is inconsistent with the rest of the state")]
    Inconsistent {
        /// Index of the first offending component.
        index: usize,
    },
}

/// What start-state methods see of an env: its full state, validity, and the generator slice.
pub trait StartStates {
    /// Number of components of [`StartStates::state`].
    fn state_dim(&self) -> usize;
    /// The full state, enough to restore the env with [`StartStates::set_state`].
    fn state(&self) -> Vec<f32>;
    /// Whether `state` would be accepted by [`StartStates::set_state`].
    fn is_valid_state(&self, state: &[f32]) -> bool;
    /// Starts a new episode (step counter 0) from `state`; a refused state changes nothing.
    fn set_state(&mut self, state: &[f32]) -> Result<(), InvalidState>;
    /// Number of components of [`StartStates::generator_state`].
    fn generator_dim(&self) -> usize;
    /// The components of the state that GENE's generator models (e.g. the agent position).
    fn generator_state(&self) -> Vec<f32>;
    /// Whether `slice` would be accepted by [`StartStates::set_generator_state`] (e.g. to count
    /// the generator's unreasonable states without touching the env).
    fn is_valid_generator_state(&self, slice: &[f32]) -> bool;
    /// Starts a new episode from a generator slice, filling what the slice leaves out with the
    /// env's default (initial) values; a refused slice changes nothing.
    fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), InvalidState>;
    /// Moves a generated slice (a decoder's output) onto the nearest state of the valid set
    /// where the env has such a projection, in place, and returns whether it changed anything.
    /// The default has none and returns `false`: what is invalid stays for the validity check
    /// to refuse. Cooperative Navigation clamps positions into the square.
    fn project_generator_state(&self, _slice: &mut [f32]) -> bool {
        false
    }
}

/// A single-agent environment, shaped like Gymnasium's `Env`.
pub trait Env: StartStates {
    /// The observation space.
    fn observation_space(&self) -> BoxSpace;
    /// The action space; finite actions outside it are clamped into it.
    fn action_space(&self) -> BoxSpace;
    /// Maximum steps per episode; the step that reaches it is `truncated`.
    fn horizon(&self) -> usize;
    /// Starts a new episode from the initial state; reseeds the env's RNG only when given a
    /// seed.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32>;
    /// The current observation.
    fn observation(&self) -> Vec<f32>;
    /// Advances one step; a refused action changes nothing.
    fn step(&mut self, action: &[f32]) -> Result<Step, ActionError>;
}

/// Measurements of the current episode that an env takes beside its reward, for the paper's
/// figures. Apart from [`Env`]: learners never see them, only the experiment runner records
/// them.
pub trait EpisodeMetrics {
    /// For envs with a body, the standard deviation of its gait over the current episode so
    /// far (Maze Ant, paper Fig. 8; see `maze_ant`); `None` (the default) for the others.
    fn gait_std(&self) -> Option<f32> {
        None
    }
}

/// A single-agent env with its episode metrics: what the experiment runner trains on.
pub trait MeasuredEnv: Env + EpisodeMetrics {}

impl<T: Env + EpisodeMetrics + ?Sized> MeasuredEnv for T {}

/// A single-goal env whose goal can be moved: what a goal curriculum (Goal GAN, through
/// [`goal_conditioned::GoalConditioned`]) needs. Goals are normalised `(x, y)` positions.
pub trait MovableGoal {
    /// The current goal.
    fn goal(&self) -> [f32; 2];
    /// Moves the goal; it holds from the next step on. Refused (goal unchanged) when a
    /// component is not finite or lies outside `[0, 1]`.
    fn set_goal(&mut self, goal: [f32; 2]) -> Result<(), InvalidState>;
}

/// Checks that a goal is finite and inside the `[0,1]^2` field.
pub(crate) fn check_goal(goal: [f32; 2]) -> Result<(), InvalidState> {
    check_finite(&goal, 2)?;
    if goal.iter().all(|v| (0.0..=1.0).contains(v)) {
        Ok(())
    } else {
        Err(InvalidState::OutsideField {
            x: goal[0],
            y: goal[1],
        })
    }
}

/// A multi-agent environment, shaped like PettingZoo's parallel API.
pub trait ParallelEnv: StartStates {
    /// Number of agents.
    fn num_agents(&self) -> usize;
    /// Observation space of one agent (all agents share it).
    fn observation_space(&self) -> BoxSpace;
    /// Action space of one agent (all agents share it); finite actions outside it are clamped.
    fn action_space(&self) -> BoxSpace;
    /// Space of the global [`StartStates::state`] given to centralised critics.
    fn state_space(&self) -> BoxSpace;
    /// Maximum steps per episode; the step that reaches it is `truncated` for every agent.
    fn horizon(&self) -> usize;
    /// Starts a new episode; reseeds the env's RNG only when given a seed.
    fn reset(&mut self, seed: Option<u64>) -> Vec<Vec<f32>>;
    /// Per-agent observations of the current state.
    fn observations(&self) -> Vec<Vec<f32>>;
    /// Advances one step with one action per agent; a refused action changes nothing.
    fn step(&mut self, actions: &[Vec<f32>]) -> Result<ParallelStep, ActionError>;
}

/// The task's verdict on a state for a goal: per-agent rewards and whether the episode would
/// end in success there.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalOutcome {
    /// Per-agent rewards.
    pub rewards: Vec<f32>,
    /// The task would end in success at that state (never bootstrapped).
    pub terminated: bool,
}

/// What hindsight relabelling (HER, `crate::rl::her`) sees of a multi-agent env whose task is
/// to reach a goal: the goal achieved in a state, read from the agents' observations; the
/// observations the same state gives under another goal; and the task's reward rule for an
/// achieved goal and a goal (as Gymnasium-Robotics' `GoalEnv.compute_reward` and
/// `compute_terminated`). Goals are flat vectors of [`HindsightGoals::goal_dim`] values.
pub trait HindsightGoals {
    /// Number of values in a goal.
    fn goal_dim(&self) -> usize;
    /// The task's own goal.
    fn desired_goal(&self) -> Vec<f32>;
    /// The goal the state seen in `observations` (one per agent) achieves.
    fn achieved_goal(&self, observations: &[Vec<f32>]) -> Result<Vec<f32>, InvalidState>;
    /// The observations of the state seen in `observations` had the task's goal been `goal`.
    fn observations_for_goal(
        &self,
        observations: &[Vec<f32>],
        goal: &[f32],
    ) -> Result<Vec<Vec<f32>>, InvalidState>;
    /// The task's rule for a state reached by a step that achieves `achieved`, had the goal
    /// been `goal`.
    fn goal_outcome(&self, achieved: &[f32], goal: &[f32]) -> Result<GoalOutcome, InvalidState>;
}

/// Checks an action's length and finiteness, then clamps it into `[-1, 1]` per component.
pub(crate) fn clamp_unit_action<const D: usize>(action: &[f32]) -> Result<[f32; D], ActionError> {
    if action.len() != D {
        return Err(ActionError::WrongLength {
            expected: D,
            got: action.len(),
        });
    }
    let mut out = [0.0f32; D];
    for (i, (o, a)) in out.iter_mut().zip(action).enumerate() {
        if !a.is_finite() {
            return Err(ActionError::NonFinite { index: i });
        }
        *o = a.clamp(-1.0, 1.0);
    }
    Ok(out)
}

/// Checks a state's length and finiteness.
pub(crate) fn check_finite(state: &[f32], expected: usize) -> Result<(), InvalidState> {
    if state.len() != expected {
        return Err(InvalidState::WrongLength {
            expected,
            got: state.len(),
        });
    }
    match state.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(InvalidState::NonFinite { index }),
        None => Ok(()),
    }
}

/// The RNG every env uses, seeded from a `u64` (PCG-64, stream fixed).
pub(crate) fn seeded_rng(seed: u64) -> rand_pcg::Pcg64Mcg {
    rand_pcg::Pcg64Mcg::new(0xcafe_f00d_d15e_a5e5_u128 ^ (u128::from(seed) << 64 | 1))
}

/// A uniform `f32` in `[-1, 1)` from the RNG (24 random mantissa bits).
pub(crate) fn uniform_signed(rng: &mut rand_pcg::Pcg64Mcg) -> f32 {
    use rand_core::RngCore;
    let bits = rng.next_u32() >> 8;
    (bits as f32 / (1u32 << 24) as f32) * 2.0 - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_unit_action_refuses_nan_and_wrong_length_and_clamps_range() {
        assert_eq!(
            clamp_unit_action::<2>(&[0.0]),
            Err(ActionError::WrongLength {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(
            clamp_unit_action::<2>(&[0.0, f32::NAN]),
            Err(ActionError::NonFinite { index: 1 })
        );
        assert_eq!(clamp_unit_action::<2>(&[3.0, -0.5]), Ok([1.0, -0.5]));
    }

    #[test]
    fn box_space_contains_checks_bounds_and_length() {
        let b = BoxSpace::uniform(2, 0.0, 1.0);
        assert!(b.contains(&[0.0, 1.0]));
        assert!(!b.contains(&[0.0, 1.1]));
        assert!(!b.contains(&[0.5]));
    }

    #[test]
    fn uniform_signed_stays_in_range_and_is_seeded() {
        let mut a = seeded_rng(7);
        let mut b = seeded_rng(7);
        let mut c = seeded_rng(8);
        let xa: Vec<f32> = (0..1000).map(|_| uniform_signed(&mut a)).collect();
        let xb: Vec<f32> = (0..1000).map(|_| uniform_signed(&mut b)).collect();
        let xc: Vec<f32> = (0..1000).map(|_| uniform_signed(&mut c)).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        assert!(xa.iter().all(|v| (-1.0..1.0).contains(v)));
        let mean = xa.iter().sum::<f32>() / 1000.0;
        assert!(mean.abs() < 0.1, "mean {mean}");
    }
}
