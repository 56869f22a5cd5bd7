//! **HER**, Hindsight Experience Replay (Andrychowicz et al., NeurIPS 2017), with its "final"
//! strategy: the GENE paper's exploration baseline on Cooperative Navigation (appendix: "As
//! for HER, we use the final state of each episode as the additional goal for replay", on
//! MADDPG, for which "HER is proposed for DDPG but exactly matches").
//!
//! [`Her`] wraps an off-policy multi-agent learner and passes every call through, so the real
//! transitions reach its replay exactly as without HER. It also records the explored episode
//! (observations, executed actions, next observations). When an episode ends (terminated or
//! truncated), it replays it once more with the goal the episode's final state achieved, and
//! stores those relabelled transitions in the learner's replay through
//! [`OffPolicyMultiAgent::store_transition`]: for step `t`, with `g` the final achieved goal,
//! `(o_t | g, a_t, r(achieved(o_{t+1}), g), o_{t+1} | g)`, where `o | g` is the same state's
//! observation under goal `g` and `r` the task's own reward rule. The env says what a goal
//! is through [`HindsightGoals`]; for Cooperative Navigation
//! ([`crate::env::coop_nav::CoopNav`]) the goal is the landmark set and the achieved goal the
//! agents' positions, so the relabelled landmarks sit where the agents ended, landmark `j`
//! at agent `j`.
//!
//! What is whose. From HER: relabelled copies stored next to the real transitions, one per
//! step for "final", rewards recomputed by the task's rule. From the GENE paper: the "final"
//! strategy, on MADDPG, on Cooperative Navigation. Ours:
//! - a relabelled episode ends at its first success, which is stored `terminated` with the
//!   task's reward (1 per agent): Cooperative Navigation ends an episode on success, so the
//!   steps after it would be transitions out of a terminal state (HER's tasks do not
//!   terminate on success, so HER never needed this). The final achieved goal is a success
//!   for itself (every agent at distance 0 from its landmark), so the relabelled episode
//!   always ends `terminated` and is never `truncated`; for a goal rule where it were not,
//!   the last relabelled transition would keep the real one's `truncated` flag;
//! - the state is read back from the observations the learner is given (own position and
//!   velocity are in each agent's observation), so the wrapper needs no access to the env
//!   during training, only its goal rules;
//! - the relabelled transitions are stored when the episode ends, after the real last one.
//!   They count in the replay's size (MADDPG's `learning_starts` is a size) but not as
//!   environment steps (the paper's "updated every 50 timesteps" is unchanged).
//!
//! The wrapper draws no random numbers: with the same seed a run is bit for bit the same.

use rand_core::RngCore;

use super::replay::Transition;
use super::{MultiAgent, OffPolicyMultiAgent, RlError, UpdateStats};
use crate::env::{HindsightGoals, InvalidState};

/// One explored step, as the learner saw it.
#[derive(Debug, Clone, PartialEq)]
struct Recorded {
    obs: Vec<Vec<f32>>,
    actions: Vec<f32>,
    next_obs: Vec<Vec<f32>>,
    truncated: bool,
}

/// A relabelled transition, owned (see [`Her`]'s module docs for what it holds).
#[derive(Debug, Clone, PartialEq)]
pub struct RelabelledTransition {
    /// Every agent's observation under the relabelled goal, agent 0 first, concatenated.
    pub obs: Vec<f32>,
    /// The executed joint action, unchanged.
    pub actions: Vec<f32>,
    /// Per-agent rewards under the relabelled goal.
    pub rewards: Vec<f32>,
    /// Every agent's next observation under the relabelled goal, concatenated.
    pub next_obs: Vec<f32>,
    /// The relabelled goal is reached at the next state (the relabelled episode ends here).
    pub terminated: bool,
    /// The real episode was cut by the time limit here and the goal was not reached.
    pub truncated: bool,
}

impl RelabelledTransition {
    /// Borrowed, as the replay buffer takes it.
    pub fn as_transition(&self) -> Transition<'_> {
        Transition {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            next_obs: &self.next_obs,
            terminated: self.terminated,
            truncated: self.truncated,
        }
    }
}

fn bad(what: &str, e: InvalidState) -> RlError {
    RlError::BadInput(format!("HER {what}: {e}"))
}

/// A learner whose replay also gets each episode relabelled with its final achieved goal.
/// `M` is the learner (e.g. [`super::maddpg::Maddpg`]), `G` the env's goal rules (e.g. a
/// [`crate::env::coop_nav::CoopNav`] of the trained env's configuration).
#[derive(Debug, Clone)]
pub struct Her<M, G> {
    inner: M,
    goals: G,
    /// Observation and executed action of the last explored `act`.
    pending: Option<(Vec<Vec<f32>>, Vec<f32>)>,
    /// The current episode's explored steps.
    episode: Vec<Recorded>,
    /// Relabelled transitions stored so far.
    relabelled: u64,
}

impl<M: OffPolicyMultiAgent, G: HindsightGoals> Her<M, G> {
    /// Wraps `inner`; `goals` gives the goal rules of the env it is trained on (for
    /// Cooperative Navigation, a `CoopNav` with the same `num_agents`, e.g. a clone of the
    /// env: only its configuration is used). A mismatch between the two (agent count,
    /// observation size) shows at the first episode end as [`RlError::BadInput`].
    pub fn new(inner: M, goals: G) -> Self {
        Self {
            inner,
            goals,
            pending: None,
            episode: Vec::new(),
            relabelled: 0,
        }
    }

    /// The wrapped learner.
    pub fn inner(&self) -> &M {
        &self.inner
    }

    /// The wrapped learner, mutably.
    pub fn inner_mut(&mut self) -> &mut M {
        &mut self.inner
    }

    /// Unwraps the learner.
    pub fn into_inner(self) -> M {
        self.inner
    }

    /// The goal rules.
    pub fn goals(&self) -> &G {
        &self.goals
    }

    /// Relabelled transitions stored so far.
    pub fn relabelled(&self) -> u64 {
        self.relabelled
    }

    /// Explored steps recorded in the current (unfinished) episode.
    pub fn episode_len(&self) -> usize {
        self.episode.len()
    }

    /// Drops the recorded part of the current episode without relabelling it (for a caller
    /// that abandons an episode midway, e.g. after an error).
    pub fn discard_episode(&mut self) {
        self.episode.clear();
        self.pending = None;
    }

    /// The current episode relabelled with the goal its last next observation achieves, up
    /// to the first transition that reaches it; empty when no step is recorded. Stores
    /// nothing. Errors: [`RlError::BadInput`] when the goal rules refuse an observation.
    pub fn relabel_final(&self) -> Result<Vec<RelabelledTransition>, RlError> {
        let Some(last) = self.episode.last() else {
            return Ok(Vec::new());
        };
        let g = &self.goals;
        let goal = g
            .achieved_goal(&last.next_obs)
            .map_err(|e| bad("final state", e))?;
        let mut out = Vec::with_capacity(self.episode.len());
        for (t, step) in self.episode.iter().enumerate() {
            let obs = g
                .observations_for_goal(&step.obs, &goal)
                .map_err(|e| bad("observation", e))?;
            let next_obs = g
                .observations_for_goal(&step.next_obs, &goal)
                .map_err(|e| bad("next observation", e))?;
            let achieved = g
                .achieved_goal(&step.next_obs)
                .map_err(|e| bad("next observation", e))?;
            let outcome = g
                .goal_outcome(&achieved, &goal)
                .map_err(|e| bad("reward", e))?;
            let is_last = t + 1 == self.episode.len();
            out.push(RelabelledTransition {
                obs: obs.concat(),
                actions: step.actions.clone(),
                rewards: outcome.rewards,
                next_obs: next_obs.concat(),
                terminated: outcome.terminated,
                truncated: !outcome.terminated && is_last && step.truncated,
            });
            if outcome.terminated {
                break;
            }
        }
        Ok(out)
    }

    /// Relabels the finished episode and stores it in the learner's replay; the record is
    /// cleared either way. All relabelled transitions are computed before any is stored.
    fn end_episode(&mut self) -> Result<(), RlError> {
        let relabelled = self.relabel_final();
        self.episode.clear();
        for t in relabelled? {
            self.inner.store_transition(t.as_transition())?;
            self.relabelled += 1;
        }
        Ok(())
    }
}

impl<M: OffPolicyMultiAgent, G: HindsightGoals> MultiAgent for Her<M, G> {
    /// The learner's action; an explored one is remembered for the next `observe`. An
    /// observation the learner refuses is its error, and nothing is remembered.
    fn act(
        &mut self,
        obs: &[Vec<f32>],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Vec<f32>>, RlError> {
        let actions = self.inner.act(obs, explore, rng)?;
        if explore {
            self.pending = Some((obs.to_vec(), actions.concat()));
        }
        Ok(actions)
    }

    /// The learner observes first; an error of it is returned and nothing is recorded (the
    /// step stays pending, as in the learner, for a corrected `observe`). Then the step joins
    /// the episode, and at the episode's end (either flag) its relabelled transitions are
    /// stored; an error there is returned after the learner has taken the real transition,
    /// and the episode's record is dropped. Stats of an update that ran are the learner's,
    /// with `charts/her_relabelled` appended.
    fn observe(
        &mut self,
        rewards: &[f32],
        next_obs: &[Vec<f32>],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        let stats = self
            .inner
            .observe(rewards, next_obs, terminated, truncated, rng)?;
        if let Some((obs, actions)) = self.pending.take() {
            self.episode.push(Recorded {
                obs,
                actions,
                next_obs: next_obs.to_vec(),
                truncated,
            });
        }
        if terminated || truncated {
            self.end_episode()?;
        }
        Ok(stats.map(|mut s| {
            s.values
                .push(("charts/her_relabelled", self.relabelled as f64));
            s
        }))
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::env::ParallelEnv;
    use crate::env::coop_nav::{Agents, CoopNav, CoopNavConfig, observations_of, team_outcome};
    use crate::rl::common::testenv::assert_multi_refusals_change_nothing;
    use crate::rl::maddpg::{Maddpg, MaddpgConfig};

    fn coop_nav(n: usize) -> CoopNav {
        CoopNav::new(CoopNavConfig {
            num_agents: n,
            ..CoopNavConfig::default()
        })
        .unwrap()
    }

    /// An owned transition, as a learner was given it.
    type Owned = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, bool, bool);

    fn owned(t: Transition<'_>) -> Owned {
        (
            t.obs.to_vec(),
            t.actions.to_vec(),
            t.rewards.to_vec(),
            t.next_obs.to_vec(),
            t.terminated,
            t.truncated,
        )
    }

    /// A learner with a scripted policy (agent `i` pushes outwards along its start angle for
    /// the first `push` steps of an episode, then lets go) that records what it is given.
    #[derive(Debug, Default)]
    struct Scripted {
        push: usize,
        step: usize,
        pending: Option<(Vec<f32>, Vec<f32>)>,
        real: Vec<Owned>,
        stored: Vec<Owned>,
    }

    impl MultiAgent for Scripted {
        fn act(
            &mut self,
            obs: &[Vec<f32>],
            explore: bool,
            _: &mut dyn RngCore,
        ) -> Result<Vec<Vec<f32>>, RlError> {
            let n = obs.len();
            let actions: Vec<Vec<f32>> = (0..n)
                .map(|i| {
                    let angle = core::f32::consts::TAU * i as f32 / n as f32;
                    if self.step < self.push {
                        vec![angle.cos(), angle.sin()]
                    } else {
                        vec![0.0, 0.0]
                    }
                })
                .collect();
            if explore {
                self.pending = Some((obs.concat(), actions.concat()));
            }
            Ok(actions)
        }

        fn observe(
            &mut self,
            rewards: &[f32],
            next_obs: &[Vec<f32>],
            terminated: bool,
            truncated: bool,
            _: &mut dyn RngCore,
        ) -> Result<Option<UpdateStats>, RlError> {
            let (obs, actions) = self.pending.take().ok_or(RlError::NoExploredAct)?;
            self.real.push((
                obs,
                actions,
                rewards.to_vec(),
                next_obs.concat(),
                terminated,
                truncated,
            ));
            self.step = if terminated || truncated {
                0
            } else {
                self.step + 1
            };
            Ok(None)
        }
    }

    impl OffPolicyMultiAgent for Scripted {
        fn store_transition(&mut self, t: Transition<'_>) -> Result<(), RlError> {
            self.stored.push(owned(t));
            Ok(())
        }
    }

    /// One explored episode as the runner drives it; the true positions and velocities at
    /// every step, the start first.
    fn run_episode(
        agent: &mut dyn MultiAgent,
        env: &mut CoopNav,
        rng: &mut Pcg64Mcg,
    ) -> Vec<Agents> {
        let mut obs = env.reset(None);
        let mut states = vec![(env.positions().to_vec(), env.velocities().to_vec())];
        loop {
            let actions = agent.act(&obs, true, rng).unwrap();
            let step = env.step(&actions).unwrap();
            states.push((env.positions().to_vec(), env.velocities().to_vec()));
            let (term, trunc) = (step.terminations[0], step.truncations[0]);
            agent
                .observe(&step.rewards, &step.observations, term, trunc, rng)
                .unwrap();
            if term || trunc {
                return states;
            }
            obs = step.observations;
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn her_relabels_with_the_final_positions_up_to_the_first_success() {
        let mut env = coop_nav(3);
        env.reset(Some(0));
        let mut her = Her::new(
            Scripted {
                push: 6,
                ..Scripted::default()
            },
            env.clone(),
        );
        let mut rng = Pcg64Mcg::new(1);
        let states = run_episode(&mut her, &mut env, &mut rng);
        let real = &her.inner().real;
        let relabelled = &her.inner().stored;
        // The real episode: 50 steps, never solved, passed through untouched.
        assert_eq!(real.len(), 50);
        assert!(real.iter().all(|t| t.2 == [0.0; 3] && !t.4));
        assert!(real[49].5);
        let k = relabelled.len();
        assert_eq!((her.relabelled(), her.episode_len()), (k as u64, 0));
        // Agents let go at step 6 and drift to rest: the final positions are reached (every
        // agent within 0.1 of its own) well before step 50, and the relabelled episode ends
        // there.
        println!("50 real steps, {k} relabelled transitions");
        assert!((7..40).contains(&k), "{k} relabelled transitions");
        let final_pos = states.last().unwrap().0.clone();
        for (t, r) in relabelled.iter().enumerate() {
            let (pos, vel) = &states[t];
            let (next_pos, next_vel) = &states[t + 1];
            // Observations: the true state's, with the landmarks at the final positions.
            let obs = observations_of(pos, vel, &final_pos).unwrap().concat();
            let next = observations_of(next_pos, next_vel, &final_pos)
                .unwrap()
                .concat();
            assert_eq!(bits(&r.0), bits(&obs), "step {t}");
            assert_eq!(bits(&r.3), bits(&next), "step {t}");
            for (i, o) in r.0.chunks_exact(14).enumerate() {
                for (j, l) in final_pos.iter().enumerate() {
                    let seen = [o[2] + o[4 + 2 * j], o[3] + o[5 + 2 * j]];
                    assert!(
                        (seen[0] - l[0]).abs() < 1e-6 && (seen[1] - l[1]).abs() < 1e-6,
                        "step {t}, agent {i} sees landmark {j} at {seen:?}, not {l:?}"
                    );
                }
            }
            // Actions as executed; rewards by the task's rule for the relabelled landmarks.
            assert_eq!(r.1, real[t].1);
            let (reward, terminated) = team_outcome(next_pos, &final_pos);
            assert_eq!(
                (r.2.clone(), r.4, r.5),
                (vec![reward; 3], terminated, false)
            );
            assert_eq!(terminated, t + 1 == k, "step {t}: first success ends it");
        }
        assert_eq!(relabelled[k - 1].2, [1.0; 3]);

        // The next episode is relabelled with its own final state alone: the record was
        // cleared (same script, same start, so the same relabelled episode).
        run_episode(&mut her, &mut env, &mut rng);
        let stored = &her.inner().stored;
        assert_eq!(stored.len(), 2 * k);
        assert_eq!(stored[k..], stored[..k]);
    }

    #[test]
    fn a_solved_episode_is_relabelled_too_and_ends_terminated() {
        // The scripted solver: the real episode succeeds; its final positions are within 0.1
        // of the corners, and the relabelled episode again ends in a success.
        struct Solver(Scripted, CoopNav);
        impl MultiAgent for Solver {
            fn act(
                &mut self,
                obs: &[Vec<f32>],
                e: bool,
                rng: &mut dyn RngCore,
            ) -> Result<Vec<Vec<f32>>, RlError> {
                self.0.act(obs, e, rng)?;
                let (pos, vel) = crate::env::coop_nav::agents_from_observations(obs).unwrap();
                self.1.set_agents(&pos, &vel).unwrap();
                let actions = self.1.scripted_actions();
                if let Some(p) = self.0.pending.as_mut() {
                    p.1 = actions.concat();
                }
                Ok(actions)
            }
            fn observe(
                &mut self,
                r: &[f32],
                o: &[Vec<f32>],
                term: bool,
                trunc: bool,
                rng: &mut dyn RngCore,
            ) -> Result<Option<UpdateStats>, RlError> {
                self.0.observe(r, o, term, trunc, rng)
            }
        }
        impl OffPolicyMultiAgent for Solver {
            fn store_transition(&mut self, t: Transition<'_>) -> Result<(), RlError> {
                self.0.store_transition(t)
            }
        }
        let mut env = coop_nav(4);
        let mut her = Her::new(Solver(Scripted::default(), coop_nav(4)), env.clone());
        let states = run_episode(&mut her, &mut env, &mut Pcg64Mcg::new(2));
        let (real, stored) = (&her.inner().0.real, &her.inner().0.stored);
        assert!(real.last().unwrap().4, "the script solves it");
        let last = stored.last().unwrap();
        assert!(!stored.is_empty() && stored.len() <= real.len());
        assert_eq!(
            (last.2.clone(), last.4, last.5),
            (vec![1.0; 4], true, false)
        );
        let final_pos = &states.last().unwrap().0;
        let (pos, vel) = &states[stored.len()];
        let expected = observations_of(pos, vel, final_pos).unwrap().concat();
        assert_eq!(bits(&last.3), bits(&expected));
    }

    /// A small MADDPG for Cooperative Navigation with `n` agents.
    fn small_maddpg(n: usize, learning_starts: usize) -> MaddpgConfig {
        MaddpgConfig {
            num_agents: n,
            obs_dim: 4 * n + 2,
            action_dim: 2,
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            batch_size: 64,
            buffer_capacity: 10_000,
            update_every: 10,
            learning_starts,
            ..MaddpgConfig::default()
        }
    }

    fn replay_rows(learner: &Maddpg) -> Vec<Owned> {
        let r = learner.replay();
        (0..r.len())
            .map(|s| owned(r.transition(s).unwrap()))
            .collect()
    }

    #[test]
    fn without_her_nothing_extra_is_stored_and_with_it_only_the_relabelled() {
        let episodes = 3;
        // No updates (warm-up never reached), so both learners act identically.
        let run = |with_her: bool| {
            let mut rng = Pcg64Mcg::new(7);
            let mut env = coop_nav(2);
            env.reset(Some(7));
            let learner = Maddpg::new(small_maddpg(2, usize::MAX), &mut rng).unwrap();
            let mut her = Her::new(learner.clone(), env.clone());
            let mut plain = learner;
            let mut per_episode = Vec::new();
            for _ in 0..episodes {
                let before = her.relabelled();
                let agent: &mut dyn MultiAgent = if with_her { &mut her } else { &mut plain };
                let steps = run_episode(agent, &mut env, &mut rng).len() - 1;
                per_episode.push((steps, (her.relabelled() - before) as usize));
            }
            let learner = if with_her { her.into_inner() } else { plain };
            (learner, per_episode)
        };
        let (plain, plain_eps) = run(false);
        let (with, eps) = run(true);
        let steps: usize = plain_eps.iter().map(|e| e.0).sum();
        assert_eq!(plain_eps.iter().map(|e| e.1).sum::<usize>(), 0);
        assert_eq!(plain.replay().len(), steps);
        assert_eq!(
            (plain.env_steps(), with.env_steps()),
            (steps as u64, steps as u64)
        );
        let relabelled: usize = eps.iter().map(|e| e.1).sum();
        assert!(eps.iter().all(|e| e.1 >= 1), "{eps:?}");
        assert_eq!(with.replay().len(), steps + relabelled);
        // The real transitions are the plain learner's, bit for bit, each episode followed by
        // its relabelled copies.
        let (a, b) = (replay_rows(&plain), replay_rows(&with));
        let (mut i, mut j) = (0, 0);
        for (steps, k) in eps {
            assert_eq!(b[j..j + steps], a[i..i + steps]);
            assert!(
                b[j + steps + k - 1].4,
                "the last relabelled one is a success"
            );
            i += steps;
            j += steps + k;
        }
    }

    #[test]
    fn same_seed_gives_the_same_bits_with_her_and_seeds_matter() {
        let run = |seed: u64| {
            let mut rng = Pcg64Mcg::new(u128::from(seed));
            let mut env = coop_nav(2);
            env.reset(Some(seed));
            let learner = Maddpg::new(small_maddpg(2, 200), &mut rng).unwrap();
            let mut her = Her::new(learner, env.clone());
            for _ in 0..12 {
                run_episode(&mut her, &mut env, &mut rng);
            }
            let learner = her.into_inner();
            assert!(learner.updates() > 0);
            let mut out = Vec::new();
            for t in replay_rows(&learner) {
                for v in [&t.0, &t.1, &t.2, &t.3] {
                    out.extend(bits(v));
                }
                out.extend([u32::from(t.4), u32::from(t.5)]);
            }
            for i in 0..2 {
                out.extend(bits(learner.actor(i).unwrap().params()));
                out.extend(bits(learner.critic(i).unwrap().params()));
            }
            out
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
    }

    #[test]
    fn bad_inputs_are_typed_errors_and_leave_a_consistent_record() {
        let mut rng = Pcg64Mcg::new(5);
        let mut env = coop_nav(2);
        let learner = Maddpg::new(small_maddpg(2, usize::MAX), &mut rng).unwrap();
        // Goal rules of a 3-agent env for a 2-agent task: refused at the episode's end.
        let mut her = Her::new(learner, coop_nav(3));
        let obs = env.reset(Some(5));
        let actions = her.act(&obs, true, &mut rng).unwrap();
        let step = env.step(&actions).unwrap();
        // A refused next observation is the learner's error; nothing is recorded.
        let mut nan = step.observations.clone();
        nan[0][1] = f32::NAN;
        assert!(matches!(
            her.observe(&step.rewards, &nan, false, false, &mut rng),
            Err(RlError::NonFinite {
                what: "next observation",
                agent: Some(0),
                index: 1
            })
        ));
        assert_eq!((her.episode_len(), her.inner().replay().len()), (0, 0));
        // The corrected observe is taken; ending the episode there fails in the relabelling.
        let err = her
            .observe(&step.rewards, &step.observations, false, true, &mut rng)
            .unwrap_err();
        assert!(
            matches!(err, RlError::BadInput(ref m) if m.contains("HER")),
            "{err}"
        );
        assert_eq!(her.inner().replay().len(), 1, "the real transition is kept");
        assert_eq!((her.relabelled(), her.episode_len()), (0, 0));
        assert_eq!(her.relabel_final().unwrap(), Vec::new());
        // Evaluation records nothing.
        her.act(&obs, false, &mut rng).unwrap();
        assert!(her.pending.is_none());
    }

    #[test]
    fn a_refused_observation_is_a_typed_error_that_changes_nothing() {
        // 150 steps: three episodes relabelled; an update every 10 steps once the replay,
        // relabelled transitions counted, holds 100 (here from step 60).
        let make = || {
            let learner = Maddpg::new(small_maddpg(2, 100), &mut Pcg64Mcg::new(8)).unwrap();
            Her::new(learner, coop_nav(2))
        };
        let (mut a, mut b) = (make(), make());
        assert_eq!(
            assert_multi_refusals_change_nothing(&mut a, &mut b, 2, 150),
            10
        );
        assert_eq!(a.relabelled(), b.relabelled());
        assert!(a.relabelled() > 0);
        assert_eq!(replay_rows(a.inner()), replay_rows(b.inner()));
    }
}
