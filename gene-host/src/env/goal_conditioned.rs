//! A goal-conditioned view of a single-goal env, for goal curricula (Goal GAN, Florensa et al.
//! 2018): the policy sees the goal, and the part of the task a curriculum sets is the goal, not
//! the start.
//!
//! [`GoalConditioned`] wraps an [`Env`] with a [`MovableGoal`]:
//! - observations are the inner observation followed by the current goal `(x, y)`;
//! - [`Env::reset`] starts from the inner initial state with the task's own (target) goal, so
//!   evaluation from the initial state is evaluation on the target goal;
//! - its generator slice (what a start-state method sets through [`StartStates`]) is the goal:
//!   [`StartStates::set_generator_state`] starts a new episode from the inner initial state
//!   with that goal, and [`StartStates::generator_state`] is the current goal. So the
//!   experiment runner drives a goal curriculum exactly as it drives the start-state methods.
//! - the full state is the inner full state followed by the goal.
//!
//! Rewards and termination are the inner env's, at the current goal.

use super::{
    ActionError, BoxSpace, Env, EpisodeMetrics, InvalidState, MovableGoal, StartStates, Step,
};

/// An env whose goal is part of the observation and is what start-state methods set.
#[derive(Debug, Clone)]
pub struct GoalConditioned<E> {
    inner: E,
    target: [f32; 2],
}

impl<E: Env + MovableGoal> GoalConditioned<E> {
    /// Wraps `inner`; its current goal is the task's target goal.
    pub fn new(inner: E) -> Self {
        let target = inner.goal();
        Self { inner, target }
    }

    /// The task's own goal, restored by every [`Env::reset`].
    pub fn target(&self) -> [f32; 2] {
        self.target
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    fn with_goal(&self, mut obs: Vec<f32>) -> Vec<f32> {
        obs.extend_from_slice(&self.inner.goal());
        obs
    }

    /// Splits a full state into the inner state and a checked goal.
    fn split<'s>(&self, state: &'s [f32]) -> Result<(&'s [f32], [f32; 2]), InvalidState> {
        let n = self.inner.state_dim();
        if state.len() != n + 2 {
            return Err(InvalidState::WrongLength {
                expected: n + 2,
                got: state.len(),
            });
        }
        let goal = [state[n], state[n + 1]];
        super::check_goal(goal).map_err(|e| match e {
            InvalidState::NonFinite { index } => InvalidState::NonFinite { index: n + index },
            e => e,
        })?;
        Ok((&state[..n], goal))
    }
}

impl<E: Env + MovableGoal> StartStates for GoalConditioned<E> {
    fn state_dim(&self) -> usize {
        self.inner.state_dim() + 2
    }

    fn state(&self) -> Vec<f32> {
        let mut s = self.inner.state();
        s.extend_from_slice(&self.inner.goal());
        s
    }

    fn is_valid_state(&self, state: &[f32]) -> bool {
        self.split(state)
            .is_ok_and(|(inner, _)| self.inner.is_valid_state(inner))
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), InvalidState> {
        let (inner, goal) = self.split(state)?;
        self.inner.set_state(inner)?;
        self.inner
            .set_goal(goal)
            .expect("split checked the goal, and set_goal checks nothing more");
        Ok(())
    }

    fn generator_dim(&self) -> usize {
        2
    }

    fn generator_state(&self) -> Vec<f32> {
        self.inner.goal().to_vec()
    }

    fn is_valid_generator_state(&self, slice: &[f32]) -> bool {
        slice.len() == 2 && super::check_goal([slice[0], slice[1]]).is_ok()
    }

    /// A new episode from the inner initial state with goal `slice`.
    fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), InvalidState> {
        super::check_finite(slice, 2)?;
        let goal = [slice[0], slice[1]];
        super::check_goal(goal)?;
        self.inner.reset(None);
        self.inner.set_goal(goal)
    }
}

impl<E: Env + MovableGoal> Env for GoalConditioned<E> {
    fn observation_space(&self) -> BoxSpace {
        let mut b = self.inner.observation_space();
        b.low.extend_from_slice(&[0.0, 0.0]);
        b.high.extend_from_slice(&[1.0, 1.0]);
        b
    }

    fn action_space(&self) -> BoxSpace {
        self.inner.action_space()
    }

    fn horizon(&self) -> usize {
        self.inner.horizon()
    }

    /// The inner initial state, with the target goal.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        self.inner
            .set_goal(self.target)
            .expect("the target was the inner env's own goal");
        let obs = self.inner.reset(seed);
        self.with_goal(obs)
    }

    fn observation(&self) -> Vec<f32> {
        self.with_goal(self.inner.observation())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, ActionError> {
        let mut step = self.inner.step(action)?;
        step.observation = self.with_goal(std::mem::take(&mut step.observation));
        Ok(step)
    }
}

impl<E: EpisodeMetrics> EpisodeMetrics for GoalConditioned<E> {
    fn gait_std(&self) -> Option<f32> {
        self.inner.gait_std()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::maze::Maze;

    #[test]
    fn the_goal_is_observed_set_as_the_generator_slice_and_reset_to_the_target() {
        let mut env = GoalConditioned::new(Maze::default());
        let target = env.target();
        let obs = env.reset(Some(0));
        assert_eq!(obs.len(), 4);
        assert_eq!(&obs[2..], &target);
        assert_eq!(env.observation_space().dim(), 4);
        assert!(env.observation_space().contains(&obs));
        let start = Maze::default().config().layout.start;
        // A goal right next to the start: one step towards it succeeds there, not at the
        // target.
        let near = [start[0] + 0.05, start[1]];
        assert!(env.is_valid_generator_state(&near));
        env.set_generator_state(&near).unwrap();
        assert_eq!(env.generator_state(), near.to_vec());
        assert_eq!(&env.observation()[..2], &start);
        let step = env.step(&[1.0, 0.0]).unwrap();
        assert!(step.terminated && step.reward == 1.0);
        assert_eq!(&step.observation[2..], &near);
        // Reset restores the target: the same step from the start no longer succeeds.
        let obs = env.reset(None);
        assert_eq!(&obs[2..], &target);
        let step = env.step(&[1.0, 0.0]).unwrap();
        assert!(!step.terminated && step.reward == 0.0);
    }

    #[test]
    fn bad_goals_are_refused_and_change_nothing() {
        let mut env = GoalConditioned::new(Maze::default());
        env.reset(Some(0));
        let before = env.state();
        for bad in [
            vec![f32::NAN, 0.5],
            vec![1.5, 0.5],
            vec![0.5],
            vec![0.5, -0.1],
        ] {
            assert!(!env.is_valid_generator_state(&bad));
            assert!(env.set_generator_state(&bad).is_err());
            assert_eq!(env.state(), before);
        }
        let mut full = before.clone();
        full[3] = f32::INFINITY;
        assert_eq!(
            env.set_state(&full),
            Err(InvalidState::NonFinite { index: 3 })
        );
        assert!(!env.is_valid_state(&full));
        assert_eq!(env.state(), before);
        // A full state round-trips, goal included.
        let mut moved = before.clone();
        moved[2] = 0.3;
        env.set_state(&moved).unwrap();
        assert_eq!(env.state(), moved);
    }
}
