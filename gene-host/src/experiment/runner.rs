//! The training loop: drives one environment, its learner and a start-state method episode
//! by episode, times the parts the paper's Table 1 splits, evaluates from the initial state and
//! decides when a run is solved.
//!
//! A run **solves** its task at `solve_streak` (default 10) consecutive successful evaluation
//! episodes from the initial state; the figure reported is the number of *training* episodes
//! until then (evaluation episodes are not counted). One deterministic evaluation episode runs
//! after every `eval_every` training episodes.

use std::time::{Duration, Instant};

use rand_core::RngCore;
use serde::{Deserialize, Serialize};

use crate::env::{Env, MeasuredEnv, ParallelEnv};
use crate::rl::{Agent, MultiAgent, RlError};
use crate::starts::{Start, StartError, StartStrategy};

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The learner failed.
    #[error("learner: {0}")]
    Rl(#[from] RlError),
    /// The start-state method failed.
    #[error("start-state method: {0}")]
    Start(#[from] StartError),
    /// The environment refused an action the learner produced.
    #[error("environment: {0}")]
    Env(String),
    /// The method cannot run on this environment (e.g. no scripted demonstration).
    #[error("{0}")]
    Unsupported(String),
    /// A loop setting is out of range (a wave or thread count of 0).
    #[error("invalid loop setting: {0}")]
    InvalidConfig(&'static str),
}

/// Settings of the training loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    /// Training episodes at most (the budget).
    pub max_episodes: usize,
    /// Evaluate after every this many training episodes (default 1).
    pub eval_every: usize,
    /// Consecutive successful evaluations that solve the task (default 10).
    pub solve_streak: usize,
    /// Stop as soon as the task is solved (default true).
    pub stop_when_solved: bool,
    /// Training episodes rolled out together, from starts drawn in episode order, with one
    /// frozen copy of the policy, on copies of the env stepped on [`Runner::threads`] threads
    /// ([`super::rollout`]; on-policy single-agent learners: PPO, TRPO). 1 (the default) is
    /// the sequential loop, one episode after another, exactly as before waves existed. The
    /// wave changes results (starts and the policy are fixed for its episodes); the thread
    /// count never does. Not written to records when 1, so older records read back unchanged.
    /// At most [`MAX_WAVE`].
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub wave: usize,
}

/// Largest [`LoopConfig::wave`]: a wave's episodes (their starts and every transition) are
/// held at once, about 64 KB per Maze Ant episode, and TRPO's batch is 10 episodes.
pub const MAX_WAVE: usize = 1_000;

/// Largest [`Runner::threads`]: each thread steps its own copy of the env, and a wave never
/// uses more threads than it has episodes.
pub const MAX_THREADS: usize = 256;

/// 1, serde's default of a wave.
pub(crate) fn one() -> usize {
    1
}

/// A wave of 1 is not written to records.
pub(crate) fn is_one(n: &usize) -> bool {
    *n == 1
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            max_episodes: 5000,
            eval_every: 1,
            solve_streak: 10,
            stop_when_solved: true,
            wave: 1,
        }
    }
}

/// One training episode, as written to `curve.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// 1-based training episode.
    pub episode: usize,
    /// The training episode reached the goal.
    pub success: bool,
    /// It started from a state the method chose (not the initial state).
    pub generated_start: bool,
    /// Outcome of the evaluation after it, if one ran.
    pub eval_success: Option<bool>,
    /// Environment steps it took.
    pub steps: usize,
    /// The evaluation episode's gait standard deviation
    /// ([`EpisodeMetrics::gait_std`](crate::env::EpisodeMetrics::gait_std), Maze Ant; paper
    /// Fig. 8), if an evaluation ran and the env has a gait.
    pub eval_gait_std: Option<f32>,
}

/// Wall time split as in paper Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimeSplit {
    /// Acting and stepping the environment (evaluation included), seconds.
    pub interaction_s: f64,
    /// Learner updates, seconds.
    pub rl_update_s: f64,
    /// The start-state method (observing, refits, choosing starts), seconds.
    pub generator_s: f64,
}

impl TimeSplit {
    pub(super) fn add(slot: &mut f64, d: Duration) {
        *slot += d.as_secs_f64();
    }
}

/// What a training loop did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunOutcome {
    /// Every training episode.
    pub episodes: Vec<EpisodeRecord>,
    /// Training episodes until solved, if it was.
    pub episodes_to_solve: Option<usize>,
    /// Time split.
    pub time: TimeSplit,
    /// Starts the method chose that the environment refused (the initial state was used).
    pub refused_starts: usize,
    /// Environment steps in training episodes.
    pub train_steps: usize,
}

impl RunOutcome {
    /// No episode yet.
    pub(super) fn empty() -> Self {
        Self {
            episodes: Vec::new(),
            episodes_to_solve: None,
            time: TimeSplit::default(),
            refused_starts: 0,
            train_steps: 0,
        }
    }
}

/// A callback run after every training episode with its record and the run so far.
pub type EpisodeHook<'a> = Box<dyn FnMut(&EpisodeRecord, &RunOutcome) + 'a>;

/// Drives one run; `on_episode` sees each training episode as it ends (progress bars).
pub struct Runner<'a> {
    /// Loop settings.
    pub config: LoopConfig,
    /// Called after every training episode.
    pub on_episode: EpisodeHook<'a>,
    /// Threads that step a wave's env copies ([`LoopConfig::wave`] > 1; default 1). Results
    /// are the same bits whatever it is; only wall time changes.
    pub threads: usize,
}

impl<'a> Runner<'a> {
    /// A runner with `config` and no callback.
    pub fn new(config: LoopConfig) -> Self {
        Self {
            config,
            on_episode: Box::new(|_, _| {}),
            threads: 1,
        }
    }

    /// Records a finished training episode; whether the run stops here (solved).
    pub(super) fn finish_episode(
        &mut self,
        out: &mut RunOutcome,
        record: EpisodeRecord,
        streak: &mut usize,
    ) -> bool {
        if let Some(ok) = record.eval_success {
            *streak = if ok { *streak + 1 } else { 0 };
        }
        let solved_now = *streak >= self.config.solve_streak && out.episodes_to_solve.is_none();
        if solved_now {
            out.episodes_to_solve = Some(record.episode);
        }
        out.episodes.push(record);
        (self.on_episode)(&record, out);
        solved_now && self.config.stop_when_solved
    }

    /// Train a single-agent learner on `env` with start states from `starts`.
    pub fn run_single(
        &mut self,
        env: &mut dyn MeasuredEnv,
        agent: &mut dyn Agent,
        starts: &mut dyn StartStrategy,
        rng: &mut dyn RngCore,
    ) -> Result<RunOutcome, RunError> {
        if self.config.wave != 1 {
            return Err(RunError::Unsupported(
                "a wave of several episodes needs copies of the env: use run_vectorised".into(),
            ));
        }
        self.run(
            &mut Single {
                env,
                agent,
                obs: Vec::new(),
            },
            starts,
            rng,
        )
    }

    /// Train a multi-agent learner on `env` with start states from `starts`.
    pub fn run_multi(
        &mut self,
        env: &mut dyn ParallelEnv,
        agent: &mut dyn MultiAgent,
        starts: &mut dyn StartStrategy,
        rng: &mut dyn RngCore,
    ) -> Result<RunOutcome, RunError> {
        if self.config.wave != 1 {
            return Err(RunError::Unsupported(
                "waves of episodes are for single-agent on-policy learners (PPO, TRPO)".into(),
            ));
        }
        self.run(
            &mut Multi {
                env,
                agent,
                obs: Vec::new(),
            },
            starts,
            rng,
        )
    }

    /// The training loop, the same for one agent or many.
    fn run(
        &mut self,
        task: &mut dyn Episodes,
        starts: &mut dyn StartStrategy,
        rng: &mut dyn RngCore,
    ) -> Result<RunOutcome, RunError> {
        if self.config.eval_every == 0 {
            return Err(RunError::InvalidConfig(
                "evaluate after every 1 or more episodes",
            ));
        }
        let mut out = RunOutcome::empty();
        let mut streak = 0;
        for episode in 1..=self.config.max_episodes {
            let clock = Instant::now();
            let start = starts.next_start(rng);
            TimeSplit::add(&mut out.time.generator_s, clock.elapsed());
            let clock = Instant::now();
            task.reset();
            let mut generated = false;
            if let Start::Generated(s) = start {
                if task.set_start(&s) {
                    generated = true;
                } else {
                    out.refused_starts += 1;
                }
            }
            TimeSplit::add(&mut out.time.interaction_s, clock.elapsed());
            let clock = Instant::now();
            starts.observe(&task.generator_state())?;
            TimeSplit::add(&mut out.time.generator_s, clock.elapsed());
            let mut steps = 0;
            let success = loop {
                let clock = Instant::now();
                let outcome = task.act_and_step(rng)?;
                TimeSplit::add(&mut out.time.interaction_s, clock.elapsed());
                steps += 1;
                let clock = Instant::now();
                starts.observe(&task.generator_state())?;
                TimeSplit::add(&mut out.time.generator_s, clock.elapsed());
                let clock = Instant::now();
                task.learn(&outcome, rng)?;
                TimeSplit::add(&mut out.time.rl_update_s, clock.elapsed());
                if outcome.terminated || outcome.truncated {
                    break outcome.terminated;
                }
            };
            out.train_steps += steps;
            let clock = Instant::now();
            starts.end_episode(success)?;
            TimeSplit::add(&mut out.time.generator_s, clock.elapsed());
            let (eval_success, eval_gait_std) = if episode % self.config.eval_every == 0 {
                let clock = Instant::now();
                let ok = task.evaluate(rng)?;
                TimeSplit::add(&mut out.time.interaction_s, clock.elapsed());
                (Some(ok), task.gait_std())
            } else {
                (None, None)
            };
            let record = EpisodeRecord {
                episode,
                success,
                generated_start: generated,
                eval_success,
                steps,
                eval_gait_std,
            };
            if self.finish_episode(&mut out, record, &mut streak) {
                break;
            }
        }
        Ok(out)
    }
}

/// What one explored step produced, kept until the learner has seen it.
struct StepOutcome {
    rewards: Vec<f32>,
    next_obs: Vec<Vec<f32>>,
    terminated: bool,
    truncated: bool,
}

/// An environment and its learner as the loop drives them: one agent or many.
trait Episodes {
    fn reset(&mut self);
    /// Start from a generator-slice state; `false` (initial state kept) when refused.
    fn set_start(&mut self, state: &[f32]) -> bool;
    fn generator_state(&self) -> Vec<f32>;
    /// Act with exploration and step the environment.
    fn act_and_step(&mut self, rng: &mut dyn RngCore) -> Result<StepOutcome, RunError>;
    /// Show the learner what followed its last action.
    fn learn(&mut self, step: &StepOutcome, rng: &mut dyn RngCore) -> Result<(), RunError>;
    /// One deterministic episode from the initial state; whether it succeeded.
    fn evaluate(&mut self, rng: &mut dyn RngCore) -> Result<bool, RunError>;
    /// The gait standard deviation of the episode just run
    /// ([`EpisodeMetrics::gait_std`](crate::env::EpisodeMetrics::gait_std)).
    fn gait_std(&self) -> Option<f32>;
}

struct Single<'a> {
    env: &'a mut dyn MeasuredEnv,
    agent: &'a mut dyn Agent,
    obs: Vec<f32>,
}

impl Episodes for Single<'_> {
    fn reset(&mut self) {
        self.obs = self.env.reset(None);
    }
    fn set_start(&mut self, state: &[f32]) -> bool {
        let ok = self.env.set_generator_state(state).is_ok();
        if ok {
            self.obs = self.env.observation();
        }
        ok
    }
    fn generator_state(&self) -> Vec<f32> {
        self.env.generator_state()
    }
    fn act_and_step(&mut self, rng: &mut dyn RngCore) -> Result<StepOutcome, RunError> {
        let action = self.agent.act(&self.obs, true, rng)?;
        let step = self
            .env
            .step(&action)
            .map_err(|e| RunError::Env(e.to_string()))?;
        self.obs.clone_from(&step.observation);
        Ok(StepOutcome {
            rewards: vec![step.reward],
            next_obs: vec![step.observation],
            terminated: step.terminated,
            truncated: step.truncated,
        })
    }
    fn learn(&mut self, s: &StepOutcome, rng: &mut dyn RngCore) -> Result<(), RunError> {
        self.agent
            .observe(s.rewards[0], &s.next_obs[0], s.terminated, s.truncated, rng)?;
        Ok(())
    }
    fn evaluate(&mut self, rng: &mut dyn RngCore) -> Result<bool, RunError> {
        evaluate_single(self.env, self.agent, rng)
    }
    fn gait_std(&self) -> Option<f32> {
        self.env.gait_std()
    }
}

struct Multi<'a> {
    env: &'a mut dyn ParallelEnv,
    agent: &'a mut dyn MultiAgent,
    obs: Vec<Vec<f32>>,
}

impl Episodes for Multi<'_> {
    fn reset(&mut self) {
        self.obs = self.env.reset(None);
    }
    fn set_start(&mut self, state: &[f32]) -> bool {
        let ok = self.env.set_generator_state(state).is_ok();
        if ok {
            self.obs = self.env.observations();
        }
        ok
    }
    fn generator_state(&self) -> Vec<f32> {
        self.env.generator_state()
    }
    fn act_and_step(&mut self, rng: &mut dyn RngCore) -> Result<StepOutcome, RunError> {
        let actions = self.agent.act(&self.obs, true, rng)?;
        let step = self
            .env
            .step(&actions)
            .map_err(|e| RunError::Env(e.to_string()))?;
        self.obs.clone_from(&step.observations);
        Ok(StepOutcome {
            rewards: step.rewards,
            next_obs: step.observations,
            terminated: step.terminations.iter().any(|&t| t),
            truncated: step.truncations.iter().any(|&t| t),
        })
    }
    fn learn(&mut self, s: &StepOutcome, rng: &mut dyn RngCore) -> Result<(), RunError> {
        self.agent
            .observe(&s.rewards, &s.next_obs, s.terminated, s.truncated, rng)?;
        Ok(())
    }
    fn evaluate(&mut self, rng: &mut dyn RngCore) -> Result<bool, RunError> {
        evaluate_multi(self.env, self.agent, rng)
    }
    fn gait_std(&self) -> Option<f32> {
        None
    }
}

/// One deterministic episode from the initial state; whether it reached the goal.
pub fn evaluate_single(
    env: &mut dyn Env,
    agent: &mut dyn Agent,
    rng: &mut dyn RngCore,
) -> Result<bool, RunError> {
    let mut obs = env.reset(None);
    loop {
        let action = agent.act(&obs, false, rng)?;
        let step = env
            .step(&action)
            .map_err(|e| RunError::Env(e.to_string()))?;
        if step.terminated {
            return Ok(true);
        }
        if step.truncated {
            return Ok(false);
        }
        obs = step.observation;
    }
}

/// One deterministic multi-agent episode from the initial state; whether the team succeeded.
pub fn evaluate_multi(
    env: &mut dyn ParallelEnv,
    agent: &mut dyn MultiAgent,
    rng: &mut dyn RngCore,
) -> Result<bool, RunError> {
    let mut obs = env.reset(None);
    loop {
        let actions = agent.act(&obs, false, rng)?;
        let step = env
            .step(&actions)
            .map_err(|e| RunError::Env(e.to_string()))?;
        if step.terminations.iter().any(|&t| t) {
            return Ok(true);
        }
        if step.truncations.iter().any(|&t| t) {
            return Ok(false);
        }
        obs = step.observations;
    }
}

/// `curve.csv`: one row per training episode (`eval_success` and `eval_gait_std` empty when
/// no evaluation ran or the env has no gait).
pub fn curve_csv(episodes: &[EpisodeRecord]) -> String {
    let mut s = String::from("episode,success,generated_start,eval_success,steps,eval_gait_std\n");
    for e in episodes {
        let eval = match e.eval_success {
            Some(true) => "1",
            Some(false) => "0",
            None => "",
        };
        let gait = e.eval_gait_std.map(|g| g.to_string()).unwrap_or_default();
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            e.episode,
            u8::from(e.success),
            u8::from(e.generated_start),
            eval,
            e.steps,
            gait
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::maze::Maze;
    use crate::rl::UpdateStats;
    use crate::starts::InitialOnly;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    /// Follows the serpentine maze's corridors ([`Maze::serpentine_for_tests`]) with a proportional controller (it reads the
    /// position from the observation), or stands still.
    struct Scripted {
        waypoints: Vec<[f32; 2]>,
        next: usize,
        still: bool,
        observed: usize,
    }

    impl Agent for Scripted {
        fn act(&mut self, obs: &[f32], _: bool, _: &mut dyn RngCore) -> Result<Vec<f32>, RlError> {
            if self.still {
                return Ok(vec![0.0, 0.0]);
            }
            let at = |w: &[f32; 2]| (obs[0] - w[0]).abs() < 1e-3 && (obs[1] - w[1]).abs() < 1e-3;
            if obs[1] > 0.9 && obs[0] < 0.1 {
                self.next = 0; // back at the start: a new episode
            }
            while self.next + 1 < self.waypoints.len() && at(&self.waypoints[self.next]) {
                self.next += 1;
            }
            let w = self.waypoints[self.next];
            Ok(vec![(w[0] - obs[0]) / 0.05, (w[1] - obs[1]) / 0.05])
        }
        fn observe(
            &mut self,
            _r: f32,
            _o: &[f32],
            _t: bool,
            _u: bool,
            _rng: &mut dyn RngCore,
        ) -> Result<Option<UpdateStats>, RlError> {
            self.observed += 1;
            Ok(None)
        }
    }

    fn scripted(still: bool) -> Scripted {
        Scripted {
            waypoints: Maze::SERPENTINE_ROUTE.to_vec(),
            next: 0,
            still,
            observed: 0,
        }
    }

    #[test]
    fn a_policy_that_solves_is_solved_after_the_streak() {
        let mut env = Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        let mut agent = scripted(false);
        let mut rng = Pcg64::seed_from_u64(0);
        let mut seen = 0;
        let mut runner = Runner::new(LoopConfig {
            max_episodes: 50,
            ..LoopConfig::default()
        });
        runner.on_episode = Box::new(|_, _| seen += 1);
        let out = runner
            .run_single(&mut env, &mut agent, &mut InitialOnly, &mut rng)
            .unwrap();
        drop(runner);
        assert_eq!(out.episodes_to_solve, Some(10));
        assert_eq!((out.episodes.len(), seen), (10, 10));
        assert!(
            out.episodes
                .iter()
                .all(|e| e.success && e.eval_success == Some(true) && !e.generated_start)
        );
        assert_eq!(
            agent.observed, out.train_steps,
            "evaluation steps are not shown to the learner"
        );
        assert!(out.time.interaction_s > 0.0);
        let csv = curve_csv(&out.episodes);
        assert_eq!(csv.lines().count(), 11);
        assert!(csv.lines().nth(1).unwrap().starts_with("1,1,0,1,"));
    }

    /// The serpentine maze, but the observation of its second reset, the first evaluation's
    /// start (evaluating after every episode), has a NaN.
    struct NanAtFirstEvaluation(Maze, usize);

    impl crate::env::StartStates for NanAtFirstEvaluation {
        fn state_dim(&self) -> usize {
            self.0.state_dim()
        }
        fn state(&self) -> Vec<f32> {
            self.0.state()
        }
        fn is_valid_state(&self, state: &[f32]) -> bool {
            self.0.is_valid_state(state)
        }
        fn set_state(&mut self, state: &[f32]) -> Result<(), crate::env::InvalidState> {
            self.0.set_state(state)
        }
        fn generator_dim(&self) -> usize {
            self.0.generator_dim()
        }
        fn generator_state(&self) -> Vec<f32> {
            self.0.generator_state()
        }
        fn is_valid_generator_state(&self, slice: &[f32]) -> bool {
            self.0.is_valid_generator_state(slice)
        }
        fn set_generator_state(&mut self, slice: &[f32]) -> Result<(), crate::env::InvalidState> {
            self.0.set_generator_state(slice)
        }
    }

    impl crate::env::EpisodeMetrics for NanAtFirstEvaluation {}

    impl Env for NanAtFirstEvaluation {
        fn observation_space(&self) -> crate::env::BoxSpace {
            self.0.observation_space()
        }
        fn action_space(&self) -> crate::env::BoxSpace {
            self.0.action_space()
        }
        fn horizon(&self) -> usize {
            self.0.horizon()
        }
        fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
            self.1 += 1;
            let mut obs = self.0.reset(seed);
            if self.1 == 2 {
                obs[0] = f32::NAN;
            }
            obs
        }
        fn observation(&self) -> Vec<f32> {
            self.0.observation()
        }
        fn step(&mut self, action: &[f32]) -> Result<crate::env::Step, crate::env::ActionError> {
            self.0.step(action)
        }
    }

    #[test]
    fn a_nan_observation_in_an_evaluation_fails_the_run() {
        // A learner used to answer it with a zero action, and the run went on.
        let maze = Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        let mut env = NanAtFirstEvaluation(maze, 0);
        let mut rng = Pcg64::seed_from_u64(0);
        let config = crate::rl::ppo::PpoConfig::default();
        let mut agent = crate::rl::ppo::Ppo::new(2, 2, config, &mut rng).unwrap();
        let result = Runner::new(LoopConfig::default()).run_single(
            &mut env,
            &mut agent,
            &mut InitialOnly,
            &mut rng,
        );
        assert!(
            matches!(
                result,
                Err(RunError::Rl(RlError::NonFinite {
                    what: "observation",
                    agent: None,
                    index: 0
                }))
            ),
            "{result:?}"
        );
        assert_eq!(env.1, 2, "the first evaluation failed");
    }

    #[test]
    fn a_policy_that_never_succeeds_uses_the_whole_budget() {
        let mut env = Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        let mut agent = scripted(true);
        let mut rng = Pcg64::seed_from_u64(0);
        let out = Runner::new(LoopConfig {
            max_episodes: 7,
            eval_every: 2,
            ..LoopConfig::default()
        })
        .run_single(&mut env, &mut agent, &mut InitialOnly, &mut rng)
        .unwrap();
        assert_eq!((out.episodes.len(), out.episodes_to_solve), (7, None));
        assert_eq!(
            out.episodes
                .iter()
                .filter(|e| e.eval_success.is_some())
                .count(),
            3
        );
        assert!(
            out.episodes
                .iter()
                .all(|e| !e.success && e.steps == env.horizon())
        );
    }

    #[test]
    fn evaluating_every_zero_episodes_is_a_typed_error_not_a_division_by_zero() {
        let mut env = Maze::serpentine_for_tests(crate::env::maze::WallContact::Slide);
        let mut agent = scripted(true);
        let mut rng = Pcg64::seed_from_u64(0);
        let result = Runner::new(LoopConfig {
            max_episodes: 3,
            eval_every: 0,
            ..LoopConfig::default()
        })
        .run_single(&mut env, &mut agent, &mut InitialOnly, &mut rng);
        assert!(
            matches!(result, Err(RunError::InvalidConfig(_))),
            "{result:?}"
        );
    }
}
