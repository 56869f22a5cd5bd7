//! The experiment runner: the one place that wires an environment, a learner and a
//! start-state method together (DESIGN "Which way the code depends"), times the parts the
//! paper's Table 1 splits, evaluates from the initial state and decides when a run is solved.
//!
//! A run **solves** its task at `solve_streak` (default 10) consecutive successful evaluation
//! episodes from the initial state; the figure reported is the number of *training* episodes
//! until then (evaluation episodes are not counted). One deterministic evaluation episode runs
//! after every `eval_every` training episodes.

use std::time::{Duration, Instant};

use rand_core::RngCore;
use serde::Serialize;

use crate::env::{Env, ParallelEnv};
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
}

/// Settings of the training loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopConfig {
    /// Training episodes at most (the budget).
    pub max_episodes: usize,
    /// Evaluate after every this many training episodes (default 1).
    pub eval_every: usize,
    /// Consecutive successful evaluations that solve the task (default 10).
    pub solve_streak: usize,
    /// Stop as soon as the task is solved (default true).
    pub stop_when_solved: bool,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            max_episodes: 5000,
            eval_every: 1,
            solve_streak: 10,
            stop_when_solved: true,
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
    /// The evaluation episode's gait standard deviation ([`Env::gait_std`], Maze Ant; paper
    /// Fig. 8), if an evaluation ran and the env has a gait.
    pub eval_gait_std: Option<f32>,
}

/// Wall time split as in paper Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TimeSplit {
    /// Acting and stepping the environment (evaluation included), seconds.
    pub interaction_s: f64,
    /// Learner updates, seconds.
    pub rl_update_s: f64,
    /// The start-state method (observing, refits, choosing starts), seconds.
    pub generator_s: f64,
}

impl TimeSplit {
    fn add(slot: &mut f64, d: Duration) {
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

/// A callback run after every training episode with its record and the run so far.
pub type EpisodeHook<'a> = Box<dyn FnMut(&EpisodeRecord, &RunOutcome) + 'a>;

/// Drives one run; `on_episode` sees each training episode as it ends (progress bars).
pub struct Runner<'a> {
    /// Loop settings.
    pub config: LoopConfig,
    /// Called after every training episode.
    pub on_episode: EpisodeHook<'a>,
}

impl<'a> Runner<'a> {
    /// A runner with `config` and no callback.
    pub fn new(config: LoopConfig) -> Self {
        Self {
            config,
            on_episode: Box::new(|_, _| {}),
        }
    }

    fn finish_episode(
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
        env: &mut dyn Env,
        agent: &mut dyn Agent,
        starts: &mut dyn StartStrategy,
        rng: &mut dyn RngCore,
    ) -> Result<RunOutcome, RunError> {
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
        let mut out = RunOutcome {
            episodes: Vec::new(),
            episodes_to_solve: None,
            time: TimeSplit::default(),
            refused_starts: 0,
            train_steps: 0,
        };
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
    /// The gait standard deviation of the episode just run ([`Env::gait_std`]).
    fn gait_std(&self) -> Option<f32>;
}

struct Single<'a> {
    env: &'a mut dyn Env,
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
        let action = self.agent.act(&self.obs, true, rng);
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
        let actions = self.agent.act(&self.obs, true, rng);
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
        let action = agent.act(&obs, false, rng);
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
        let actions = agent.act(&obs, false, rng);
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
        fn act(&mut self, obs: &[f32], _explore: bool, _rng: &mut dyn RngCore) -> Vec<f32> {
            if self.still {
                return vec![0.0, 0.0];
            }
            let at = |w: &[f32; 2]| (obs[0] - w[0]).abs() < 1e-3 && (obs[1] - w[1]).abs() < 1e-3;
            if obs[1] > 0.9 && obs[0] < 0.1 {
                self.next = 0; // back at the start: a new episode
            }
            while self.next + 1 < self.waypoints.len() && at(&self.waypoints[self.next]) {
                self.next += 1;
            }
            let w = self.waypoints[self.next];
            vec![(w[0] - obs[0]) / 0.05, (w[1] - obs[1]) / 0.05]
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
        let waypoints = vec![
            [0.85, 0.95],
            [0.85, 0.75],
            [0.15, 0.75],
            [0.15, 0.55],
            [0.85, 0.55],
            [0.85, 0.35],
            [0.05, 0.35],
        ];
        Scripted {
            waypoints,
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

    #[test]
    fn curve_csv_round_trips_and_the_older_five_column_form_still_reads() {
        let dir = std::env::temp_dir().join(format!("gene-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let records = [
            EpisodeRecord {
                episode: 1,
                success: false,
                generated_start: true,
                eval_success: Some(false),
                steps: 50,
                eval_gait_std: Some(0.25),
            },
            EpisodeRecord {
                episode: 2,
                success: true,
                generated_start: false,
                eval_success: None,
                steps: 7,
                eval_gait_std: None,
            },
        ];
        std::fs::write(dir.join("curve.csv"), curve_csv(&records)).unwrap();
        let rows = read_curve(&dir).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[0].generated, rows[0].eval, rows[0].eval_gait_std),
            (1.0, Some(0.0), Some(0.25))
        );
        assert_eq!(
            (rows[1].success, rows[1].eval, rows[1].eval_gait_std),
            (1.0, None, None)
        );
        // Written before the gait column existed.
        let old = "episode,success,generated_start,eval_success,steps\n1,0,1,1,50\n";
        std::fs::write(dir.join("curve.csv"), old).unwrap();
        let rows = read_curve(&dir).unwrap();
        assert_eq!((rows[0].eval, rows[0].eval_gait_std), (Some(1.0), None));
        for bad in ["h\n1,0,1\n", "h\n1,0,x,1,50,\n"] {
            std::fs::write(dir.join("curve.csv"), bad).unwrap();
            assert!(matches!(read_curve(&dir), Err(OutputError::Format { .. })));
        }
        std::fs::remove_dir_all(&dir).unwrap();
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
    fn method_names_are_the_cli_values_and_the_serialised_names() {
        use clap::ValueEnum;
        for m in MethodKind::value_variants() {
            assert_eq!(m.to_possible_value().unwrap().get_name(), m.name());
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
    }

    #[test]
    fn every_baseline_runs_end_to_end_and_demonstration_keeps_its_trajectory() {
        for env in [EnvKind::Maze, EnvKind::CoopNav { agents: 2 }] {
            for method in [
                MethodKind::Uniform,
                MethodKind::History,
                MethodKind::Demonstration,
                MethodKind::Rcg,
            ] {
                let mut spec = RunSpec::new(env, method, 3);
                spec.p = 1.0;
                spec.loop_config.max_episodes = 4;
                let result = execute(&spec, &mut |_, _, _| {}).unwrap();
                assert_eq!(result.outcome.episodes.len(), 4);
                // p = 1: every episode after the first (History has nothing before it)
                // starts from the method's state.
                assert!(
                    result.outcome.episodes[1..]
                        .iter()
                        .all(|e| e.generated_start),
                    "{env:?} {method:?}"
                );
                assert_eq!(
                    result.demonstration.is_some(),
                    method == MethodKind::Demonstration
                );
                assert!(result.refits.is_empty() && result.refusal_rate.is_none());
                // RCG reports its rounds (none finished yet in 4 episodes); the others nothing.
                assert_eq!(result.method_report.is_array(), method == MethodKind::Rcg);
            }
        }
        // Goal GAN sets goals (the generator slice of its goal-conditioned view) on every
        // episode at p = 1; the evaluations run on the target goal, and Maze has no gait.
        let mut spec = RunSpec::new(EnvKind::Maze, MethodKind::GoalGan, 3);
        spec.p = 1.0;
        spec.loop_config.max_episodes = 4;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(result.outcome.episodes.iter().all(|e| e.generated_start));
        assert!(
            result
                .outcome
                .episodes
                .iter()
                .all(|e| e.eval_success.is_some() && e.eval_gait_std.is_none())
        );
        assert!(result.method_report.is_array());
        // RND changes the reward, not the start.
        let mut spec = RunSpec::new(EnvKind::Maze, MethodKind::Rnd, 3);
        spec.loop_config.max_episodes = 3;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(result.outcome.episodes.iter().all(|e| !e.generated_start));
        assert_eq!(
            RunSpec::new(EnvKind::MazeAnt, MethodKind::GeneHighDim, 0).k,
            5
        );
        // HER changes MADDPG's replay, not the start.
        let mut spec = RunSpec::new(EnvKind::CoopNav { agents: 2 }, MethodKind::Her, 3);
        spec.loop_config.max_episodes = 3;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(result.outcome.episodes.iter().all(|e| !e.generated_start));
        for spec in [
            RunSpec::new(EnvKind::MazeAnt, MethodKind::Demonstration, 0),
            RunSpec::new(EnvKind::CoopNav { agents: 2 }, MethodKind::Rnd, 0),
            RunSpec::new(EnvKind::Maze, MethodKind::Her, 0),
            RunSpec::new(EnvKind::Maze, MethodKind::GeneHighDim, 0),
            RunSpec::new(EnvKind::CoopNav { agents: 2 }, MethodKind::GeneHighDim, 0),
            RunSpec::new(EnvKind::CoopNav { agents: 2 }, MethodKind::GoalGan, 0),
        ] {
            assert!(matches!(
                execute(&spec, &mut |_, _, _| {}),
                Err(RunError::Unsupported(_))
            ));
        }
    }
}

/// The three environments of the paper, each with its base learner (Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "name")]
pub enum EnvKind {
    /// Maze, PPO.
    Maze,
    /// Maze Ant, TRPO.
    MazeAnt,
    /// Cooperative Navigation with `agents` agents, MADDPG.
    CoopNav {
        /// 2..=4.
        agents: usize,
    },
}

impl EnvKind {
    /// The CLI name (`maze`, `maze-ant`, `coop-nav`).
    pub fn name(&self) -> &'static str {
        match self {
            EnvKind::Maze => "maze",
            EnvKind::MazeAnt => "maze-ant",
            EnvKind::CoopNav { .. } => "coop-nav",
        }
    }

    /// GENE's `T` for this environment (paper Table 3).
    pub fn period(&self) -> usize {
        match self {
            EnvKind::Maze => 200,
            EnvKind::MazeAnt => 100,
            EnvKind::CoopNav { .. } => 400,
        }
    }
}

/// Start-state methods the runner builds (also the CLI's `--method` values, by
/// [`MethodKind::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    /// GENE, `f = |f0 − f1|`.
    Gene,
    /// GENE_e, `f = f0`.
    GeneE,
    /// "GENE w/ high-dim" (Maze Ant): GENE on the full 29-component state, `k = 5` by
    /// default.
    GeneHighDim,
    /// The base learner alone.
    None,
    /// Uniform valid states of the generator slice's unit box.
    Uniform,
    /// Uniform from the agent's past states.
    History,
    /// Uniform from one successful scripted trajectory (saved with the run).
    Demonstration,
    /// Reverse Curriculum Generation: random walks back from the goal, starts kept by their
    /// success rate (its probing rollouts are training episodes).
    Rcg,
    /// Random Network Distillation: an intrinsic reward for the learner, starts unchanged
    /// (single-agent tasks).
    Rnd,
    /// Hindsight Experience Replay, "final" strategy: MADDPG's replay also gets each episode
    /// relabelled with its final positions as the landmarks (Cooperative Navigation).
    Her,
    /// Goal GAN: a goal-conditioned learner trained on goals of intermediate difficulty from
    /// an LSGAN, evaluated on the target goal (Maze Ant, also Maze).
    GoalGan,
}

impl MethodKind {
    /// The CLI name.
    pub fn name(&self) -> &'static str {
        match self {
            MethodKind::Gene => "gene",
            MethodKind::GeneE => "gene-e",
            MethodKind::GeneHighDim => "gene-high-dim",
            MethodKind::None => "none",
            MethodKind::Uniform => "uniform",
            MethodKind::History => "history",
            MethodKind::Demonstration => "demonstration",
            MethodKind::Rcg => "rcg",
            MethodKind::Rnd => "rnd",
            MethodKind::Her => "her",
            MethodKind::GoalGan => "goal-gan",
        }
    }

    /// Why the method cannot run on `env`, when it cannot: RND needs a single-agent learner,
    /// HER relabels MADDPG's replay, the high-dim mode generates Maze Ant states, and Maze
    /// Ant has no scripted demonstration (no scripted gait walks its route in time).
    pub fn unsupported_on(&self, env: EnvKind) -> Option<&'static str> {
        match (self, env) {
            (MethodKind::Rnd, EnvKind::CoopNav { .. }) => {
                Some("rnd needs a single-agent learner (maze, maze-ant)")
            }
            (MethodKind::Her, EnvKind::Maze | EnvKind::MazeAnt) => {
                Some("her relabels MADDPG's replay: coop-nav only")
            }
            (MethodKind::GeneHighDim, EnvKind::Maze | EnvKind::CoopNav { .. }) => {
                Some("gene-high-dim generates full Maze Ant states: maze-ant only")
            }
            (MethodKind::Demonstration, EnvKind::MazeAnt) => {
                Some("no scripted demonstration for maze-ant")
            }
            (MethodKind::GoalGan, EnvKind::CoopNav { .. }) => {
                Some("goal-gan moves the single goal of maze and maze-ant")
            }
            _ => None,
        }
    }

    /// Whether the method changes start states, and so takes `p` (all but `none`, `rnd`
    /// and `her`).
    pub fn uses_p(&self) -> bool {
        !matches!(self, MethodKind::None | MethodKind::Rnd | MethodKind::Her)
    }
}

/// Everything that defines one run; written to `result.json` beside its results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSpec {
    /// Environment (and so base learner).
    pub env: EnvKind,
    /// Start-state method.
    pub method: MethodKind,
    /// Seed of every random choice in the run.
    pub seed: u64,
    /// Probability of a generated start (default 0.8).
    pub p: f64,
    /// GENE's encoding dimension (default 1; 5 for `gene-high-dim`, paper Table 3).
    pub k: usize,
    /// Loop settings (budget, evaluation, solved criterion).
    pub loop_config: LoopConfig,
}

impl RunSpec {
    /// A run with the defaults of its environment.
    pub fn new(env: EnvKind, method: MethodKind, seed: u64) -> Self {
        let max_episodes = match env {
            EnvKind::Maze => 4000,
            EnvKind::MazeAnt => 1000,
            EnvKind::CoopNav { .. } => 4000,
        };
        Self {
            env,
            method,
            seed,
            p: 0.8,
            k: if method == MethodKind::GeneHighDim {
                5
            } else {
                1
            },
            loop_config: LoopConfig {
                max_episodes,
                ..LoopConfig::default()
            },
        }
    }

    /// `{env}__{method}__{seed}` (CleanRL's run naming), with the agent count for coop-nav.
    pub fn name(&self) -> String {
        match self.env {
            EnvKind::CoopNav { agents } => {
                format!("coop-nav-{agents}__{}__{}", self.method.name(), self.seed)
            }
            _ => format!("{}__{}__{}", self.env.name(), self.method.name(), self.seed),
        }
    }
}

/// What [`execute`] returns: the loop's outcome and, for GENE, its refits.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Episodes, solved or not, time split.
    pub outcome: RunOutcome,
    /// GENE's refit reports (empty for other methods).
    pub refits: Vec<crate::starts::RefitReport>,
    /// Share of decoded states the environment refused (GENE only).
    pub refusal_rate: Option<f64>,
    /// The Demonstration baseline's trajectory (generator states), when it ran.
    pub demonstration: Option<Vec<Vec<f32>>>,
    /// The start method's own record ([`StartStrategy::report`]: Goal GAN's iterations, RCG's
    /// rounds), `null` for the others.
    pub method_report: serde_json::Value,
}

/// Errors of writing or reading a run directory.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A JSON file did not parse or lacks a field.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Drawing a figure.
    #[error(transparent)]
    Render(#[from] crate::env::render::RenderError),
}

fn write_file(path: &std::path::Path, contents: &[u8]) -> Result<(), OutputError> {
    std::fs::write(path, contents).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

pub(crate) fn read_file(path: &std::path::Path) -> Result<String, OutputError> {
    std::fs::read_to_string(path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Write `result.json` (the whole spec, `solved`, `episodes_to_solve`, wall time, the Table 1
/// time split, the refusal rate, one summary per refit, the start method's own record as
/// `method_report`), `curve.csv` (per episode: success,
/// started from a generated state, evaluation success) and `refits.json` (generated starts and
/// density profiles per refit, for `gene plot`) into `dir`.
pub fn write_results(
    dir: &std::path::Path,
    spec: &RunSpec,
    result: &RunResult,
    wall: Duration,
) -> Result<(), OutputError> {
    let o = &result.outcome;
    let secs = |d: Duration| d.as_secs_f64();
    let refits: Vec<serde_json::Value> = result
        .refits
        .iter()
        .map(|r| {
            serde_json::json!({
                "refit": r.refit, "episode": r.episode, "failed": r.failed, "successful": r.successful,
                "reconstruction_mse": r.reconstruction_mse, "spread_in_bandwidths": r.spread_in_bandwidths,
                "tries": r.tries, "refused": r.refused, "checked": r.checked,
                "replaced_by_nearest": r.replaced_by_nearest,
                "times_s": {"train": secs(r.times.train), "encode": secs(r.times.encode), "kde": secs(r.times.kde),
                            "score": secs(r.times.score), "sample": secs(r.times.sample)},
            })
        })
        .collect();
    let total = o.time.interaction_s + o.time.rl_update_s + o.time.generator_s;
    let share = |x: f64| if total > 0.0 { x / total } else { 0.0 };
    let json = serde_json::json!({
        "name": spec.name(),
        "config": spec,
        "solved": o.episodes_to_solve.is_some(),
        "episodes_to_solve": o.episodes_to_solve,
        "training_episodes": o.episodes.len(),
        "train_steps": o.train_steps,
        "wall_time_s": wall.as_secs_f64(),
        "time_split_s": o.time,
        "time_split_share": {"interaction": share(o.time.interaction_s), "rl_update": share(o.time.rl_update_s),
                              "generator": share(o.time.generator_s)},
        "refused_starts": o.refused_starts,
        "method_report": result.method_report,
        "generator_refusal_rate": result.refusal_rate,
        "refits": refits,
    });
    let pretty = serde_json::to_vec_pretty(&json).expect("a JSON value always serialises");
    write_file(&dir.join("result.json"), &pretty)?;
    write_file(&dir.join("curve.csv"), curve_csv(&o.episodes).as_bytes())?;
    if let Some(demo) = &result.demonstration {
        let csv: String = demo
            .iter()
            .map(|s| {
                let row: Vec<String> = s.iter().map(f32::to_string).collect();
                row.join(",") + "\n"
            })
            .collect();
        write_file(&dir.join("demonstration.csv"), csv.as_bytes())?;
    }
    let detail: Vec<serde_json::Value> = result
        .refits
        .iter()
        .map(|r| serde_json::json!({"refit": r.refit, "episode": r.episode, "starts": r.starts, "profile": r.profile}))
        .collect();
    let detail = serde_json::json!({"env": spec.env, "refits": detail});
    write_file(
        &dir.join("refits.json"),
        &serde_json::to_vec(&detail).expect("a JSON value always serialises"),
    )
}

/// One line of a run's `curve.csv` (see [`curve_csv`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CurveRow {
    pub(crate) episode: f64,
    pub(crate) success: f64,
    pub(crate) generated: f64,
    /// The evaluation's success, when one ran after this episode.
    pub(crate) eval: Option<f64>,
    /// The evaluation's gait standard deviation, when there is one.
    pub(crate) eval_gait_std: Option<f64>,
}

/// Reads `dir/curve.csv` (also the five-column form written before `eval_gait_std`).
pub(crate) fn read_curve(dir: &std::path::Path) -> Result<Vec<CurveRow>, OutputError> {
    let path = dir.join("curve.csv");
    let text = read_file(&path)?;
    let bad = |message: &str| OutputError::Format {
        path: path.clone(),
        message: message.to_string(),
    };
    let mut rows = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 5 && f.len() != 6 {
            return Err(bad("expected 5 or 6 columns"));
        }
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad("not a number"));
        let optional = |s: Option<&&str>| match s {
            Some(s) if !s.is_empty() => num(s).map(Some),
            _ => Ok(None),
        };
        rows.push(CurveRow {
            episode: num(f[0])?,
            success: num(f[1])?,
            generated: num(f[2])?,
            eval: optional(f.get(3))?,
            eval_gait_std: optional(f.get(5))?,
        });
    }
    Ok(rows)
}

/// Draw a run directory's figures, each as `.png` and `.svg`: `learning_curve` and, when GENE
/// refitted, `generated_starts` (paper Fig. 4: generated start states over the top view and
/// `f0`, `f1`, `f` over the encoding space at up to four refits). Returns the files written.
pub fn plot_run(dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>, OutputError> {
    use crate::env::render::{Overlay, Scene, render};
    use crate::plot::{
        Bounds, Chart, Panel, Panels, Series, density_chart, moving_average, write_figure,
    };
    let mut written = Vec::new();
    let curve = read_curve(dir)?;
    let episode: Vec<f64> = curve.iter().map(|r| r.episode).collect();
    let success: Vec<f64> = curve.iter().map(|r| r.success).collect();
    let generated: Vec<f64> = curve.iter().map(|r| r.generated).collect();
    let eval: Vec<[f64; 2]> = curve
        .iter()
        .filter_map(|r| r.eval.map(|e| [r.episode, e]))
        .collect();
    let window = (episode.len() / 20).clamp(1, 100);
    let smooth = |xs: &[f64]| -> Vec<[f64; 2]> {
        episode
            .iter()
            .zip(moving_average(xs, window))
            .map(|(&e, v)| [e, v])
            .collect()
    };
    let eval_y: Vec<f64> = eval.iter().map(|p| p[1]).collect();
    let eval_smooth: Vec<[f64; 2]> = eval
        .iter()
        .zip(moving_average(&eval_y, window))
        .map(|(p, v)| [p[0], v])
        .collect();
    let chart = Chart {
        title: format!(
            "{} (moving average over {window} episodes)",
            dir.file_name().and_then(|n| n.to_str()).unwrap_or("run")
        ),
        x_label: "training episode".into(),
        y_label: "rate".into(),
        series: vec![
            Series {
                label: "training success".into(),
                points: smooth(&success),
                band: None,
            },
            Series {
                label: "evaluation success".into(),
                points: eval_smooth,
                band: None,
            },
            Series {
                label: "generated starts".into(),
                points: smooth(&generated),
                band: None,
            },
        ],
        y_range: Some([0.0, 1.0]),
        y_bounds: Bounds::RATE,
    };
    written.extend(chart.write(&dir.join("learning_curve"), 720, 420)?);

    let refits_path = dir.join("refits.json");
    let detail: serde_json::Value =
        serde_json::from_str(&read_file(&refits_path)?).map_err(|e| OutputError::Format {
            path: refits_path.clone(),
            message: e.to_string(),
        })?;
    let refits = detail["refits"].as_array().cloned().unwrap_or_default();
    if refits.is_empty() {
        return Ok(written);
    }
    let scene: Box<dyn Scene> = match detail["env"]["name"].as_str() {
        Some("maze") => Box::new(crate::env::maze::Maze::default()),
        Some("maze-ant") => Box::new(crate::env::maze_ant::MazeAnt::default()),
        Some("coop-nav") => {
            let config = crate::env::coop_nav::CoopNavConfig {
                num_agents: detail["env"]["agents"].as_u64().unwrap_or(2) as usize,
                ..Default::default()
            };
            let nav =
                crate::env::coop_nav::CoopNav::new(config).map_err(|e| OutputError::Format {
                    path: refits_path.clone(),
                    message: e.to_string(),
                })?;
            Box::new(nav)
        }
        _ => {
            return Err(OutputError::Format {
                path: refits_path,
                message: "unknown env".into(),
            });
        }
    };
    let picks: Vec<usize> = {
        let n = refits.len();
        let mut v: Vec<usize> = (0..4.min(n))
            .map(|i| if n <= 4 { i } else { i * (n - 1) / 3 })
            .collect();
        v.dedup();
        v
    };
    let cell = 300;
    let mut panels = Vec::with_capacity(picks.len());
    for &i in &picks {
        let r = &refits[i];
        let heat = start_points(&r["starts"]);
        let overlay = Overlay {
            heat: &heat,
            bins: 30,
            size: cell,
            ..Default::default()
        };
        let profile: Vec<[f64; 4]> = r["profile"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|p| {
                let p = p.as_array()?;
                Some([
                    p.first()?.as_f64()?,
                    p.get(1)?.as_f64()?,
                    p.get(2)?.as_f64()?,
                    p.get(3)?.as_f64()?,
                ])
            })
            .collect();
        panels.push(Panel {
            title: format!("refit {} (episode {})", r["refit"], r["episode"]),
            top_view: render(scene.as_ref(), &overlay)?,
            chart: (!profile.is_empty()).then(|| density_chart(&profile)),
        });
    }
    let figure = Panels {
        panels,
        cell,
        chart_height: 240,
    };
    written.extend(write_figure(&figure, &dir.join("generated_starts"))?);
    Ok(written)
}

/// The 2-D points of a refit's generated start states (`refits.json`'s `starts`) for the
/// heatmap: each state's components taken in pairs (exact for the Maze's 2-D states).
fn start_points(starts: &serde_json::Value) -> Vec<[f32; 2]> {
    starts
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| s.as_array())
        .flat_map(|s| {
            let v: Vec<f32> = s
                .iter()
                .filter_map(|x| x.as_f64())
                .map(|x| x as f32)
                .collect();
            v.chunks_exact(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>()
        })
        .collect()
}

/// A progress callback: each training episode's record, the run so far, and GENE's refits.
pub type Progress<'a> = dyn FnMut(&EpisodeRecord, &RunOutcome, usize) + 'a;

/// GENE for `spec` on a generator slice of `dim` components, checking decoded states with
/// `valid` (the environment's own check), or `None` for the other methods.
fn build_gene(
    spec: &RunSpec,
    dim: usize,
    valid: impl FnMut(&[f32]) -> bool + Send + 'static,
) -> Result<Option<crate::starts::Gene>, RunError> {
    let mode = match spec.method {
        MethodKind::Gene | MethodKind::GeneHighDim => gene_core::Mode::Gene,
        MethodKind::GeneE => gene_core::Mode::GeneE,
        _ => return Ok(None),
    };
    let config = crate::starts::GeneConfig {
        period: spec.env.period(),
        p: spec.p,
        mode,
        vae: crate::vae::VaeConfig {
            latent_dim: spec.k,
            ..Default::default()
        },
        // GENE's own stream, apart from the learner's and the environment's.
        seed: spec.seed ^ 0x6e6e_5eed,
        ..Default::default()
    };
    Ok(Some(
        crate::starts::Gene::new(dim, config)?.with_validity(valid),
    ))
}

/// The start-state method of a run: GENE (kept by type for its refit reports) or a baseline.
struct Starts {
    gene: Option<crate::starts::Gene>,
    other: Box<dyn StartStrategy>,
    demonstration: Option<Vec<Vec<f32>>>,
    /// Time building it took (Goal GAN's pretraining, mostly), seconds: generator time.
    build_s: f64,
}

impl Starts {
    /// The method of `spec` on a generator slice of `dim` components; `valid` is the
    /// environment's check, `demonstration` its scripted successful trajectory, if any.
    /// `rcg` builds RCG for a config (from the env's goal and a walker copy of the env).
    fn build(
        spec: &RunSpec,
        dim: usize,
        valid: impl FnMut(&[f32]) -> bool + Send + 'static,
        demonstration: impl FnOnce() -> Option<Vec<Vec<f32>>>,
        rcg: impl FnOnce(crate::starts::RcgConfig) -> Result<crate::starts::Rcg, RunError>,
    ) -> Result<Self, RunError> {
        use crate::starts::{
            Demonstration, GeneConfig, GoalGan, GoalGanConfig, History, InitialOnly, RcgConfig,
            Uniform,
        };
        let clock = Instant::now();
        let mut out = Self {
            gene: None,
            other: Box::new(InitialOnly),
            demonstration: None,
            build_s: 0.0,
        };
        match spec.method {
            MethodKind::Gene | MethodKind::GeneE | MethodKind::GeneHighDim => {
                out.gene = build_gene(spec, dim, valid)?
            }
            MethodKind::None | MethodKind::Rnd | MethodKind::Her => {}
            MethodKind::Rcg => {
                out.other = Box::new(rcg(RcgConfig {
                    p: spec.p,
                    seed: spec.seed ^ 0x5263_6700,
                    ..RcgConfig::default()
                })?)
            }
            MethodKind::GoalGan => {
                // The generator slice is the goal; `valid` picks the pretraining set's goals
                // (where the agent could stand).
                out.other = Box::new(GoalGan::new(
                    vec![0.0; dim],
                    vec![1.0; dim],
                    GoalGanConfig {
                        p: spec.p,
                        seed: spec.seed ^ 0x6741_4e00,
                        ..GoalGanConfig::default()
                    },
                    valid,
                )?)
            }
            MethodKind::Uniform => {
                out.other = Box::new(Uniform::new(
                    vec![0.0; dim],
                    vec![1.0; dim],
                    spec.p,
                    1000,
                    valid,
                )?)
            }
            MethodKind::History => {
                out.other = Box::new(History::new(
                    dim,
                    spec.p,
                    GeneConfig::default().buffer_capacity,
                    spec.seed ^ 0x4157_0e11,
                )?)
            }
            MethodKind::Demonstration => {
                let demo = demonstration().ok_or_else(|| {
                    RunError::Unsupported(format!(
                        "no scripted demonstration for {}",
                        spec.env.name()
                    ))
                })?;
                out.other = Box::new(Demonstration::new(demo.clone(), spec.p)?);
                out.demonstration = Some(demo);
            }
        }
        out.build_s = clock.elapsed().as_secs_f64();
        Ok(out)
    }

    fn strategy(&mut self) -> &mut dyn StartStrategy {
        match &mut self.gene {
            Some(g) => g,
            None => self.other.as_mut(),
        }
    }
}

/// Run `spec` end to end: build the environment, its base learner (paper Table 3 defaults)
/// and the start-state method, train until solved or out of budget. Every random choice
/// comes from `spec.seed`.
pub fn execute(spec: &RunSpec, progress: &mut Progress<'_>) -> Result<RunResult, RunError> {
    use crate::env::coop_nav::{CoopNav, CoopNavConfig};
    use crate::env::goal_conditioned::GoalConditioned;
    use crate::env::maze::Maze;
    use crate::env::maze_ant::{GeneratorSlice, MazeAnt, MazeAntConfig};
    use crate::env::{MovableGoal, StartStates};
    use crate::rl::her::Her;
    use crate::rl::maddpg::{Maddpg, MaddpgConfig};
    use crate::rl::ppo::{Ppo, PpoConfig};
    use crate::rl::rnd::{Rnd, RndConfig};
    use crate::rl::trpo::{Trpo, TrpoConfig};
    use crate::starts::{EnvWalk, ParallelEnvWalk, Rcg};
    use rand_core::SeedableRng;

    if let Some(why) = spec.method.unsupported_on(spec.env) {
        return Err(RunError::Unsupported(why.into()));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(spec.seed);
    let period = spec.env.period();
    let gene_on = matches!(
        spec.method,
        MethodKind::Gene | MethodKind::GeneE | MethodKind::GeneHighDim
    );
    let mut runner = Runner::new(spec.loop_config);
    runner.on_episode = Box::new(move |record, outcome| {
        progress(
            record,
            outcome,
            if gene_on { record.episode / period } else { 0 },
        )
    });
    let bad_env = |e: &dyn std::fmt::Display| RunError::Env(e.to_string());
    // Goal GAN's learner sees the goal, and its method sets it.
    fn goal_view<E: Env + MovableGoal + 'static>(env: E, goal_gan: bool) -> Box<dyn Env> {
        if goal_gan {
            Box::new(GoalConditioned::new(env))
        } else {
            Box::new(env)
        }
    }
    let goal_gan = spec.method == MethodKind::GoalGan;
    let (mut outcome, mut starts) = match spec.env {
        EnvKind::Maze | EnvKind::MazeAnt => {
            let (mut env, checker): (Box<dyn Env>, Box<dyn StartStates + Send>) = match spec.env {
                EnvKind::Maze => (
                    goal_view(Maze::default(), goal_gan),
                    Box::new(Maze::default()),
                ),
                _ => {
                    let config = MazeAntConfig {
                        generator: if spec.method == MethodKind::GeneHighDim {
                            GeneratorSlice::Full
                        } else {
                            GeneratorSlice::Position
                        },
                        ..Default::default()
                    };
                    (
                        goal_view(
                            MazeAnt::new(config.clone()).map_err(|e| bad_env(&e))?,
                            goal_gan,
                        ),
                        Box::new(MazeAnt::new(config).map_err(|e| bad_env(&e))?),
                    )
                }
            };
            env.reset(Some(spec.seed));
            let (obs, act) = (env.observation_space().dim(), env.action_space().dim());
            let mut agent: Box<dyn Agent> = match spec.env {
                EnvKind::Maze => Box::new(Ppo::new(obs, act, PpoConfig::default(), &mut rng)?),
                _ => Box::new(Trpo::new(obs, act, TrpoConfig::default(), &mut rng)?),
            };
            if spec.method == MethodKind::Rnd {
                agent = Box::new(Rnd::new(agent, obs, RndConfig::default(), &mut rng)?);
            }
            let env_kind = spec.env;
            let mut starts = Starts::build(
                spec,
                env.generator_dim(),
                move |s| checker.is_valid_generator_state(s),
                // Maze Ant has none (refused above).
                || Maze::default().scripted_demonstration(),
                |config| {
                    let (goal, walker): (Vec<f32>, Box<dyn Env + Send>) = match env_kind {
                        EnvKind::Maze => {
                            let maze = Maze::default();
                            (maze.config().layout.goal.to_vec(), Box::new(maze))
                        }
                        _ => {
                            let ant = MazeAnt::new(Default::default()).map_err(|e| bad_env(&e))?;
                            (ant.config().goal.to_vec(), Box::new(ant))
                        }
                    };
                    Ok(Rcg::new(&goal, EnvWalk::new(walker), config)?)
                },
            )?;
            (
                runner.run_single(env.as_mut(), agent.as_mut(), starts.strategy(), &mut rng)?,
                starts,
            )
        }
        EnvKind::CoopNav { agents } => {
            let config = CoopNavConfig {
                num_agents: agents,
                ..Default::default()
            };
            let mut env = CoopNav::new(config.clone()).map_err(|e| bad_env(&e))?;
            let checker = CoopNav::new(config).map_err(|e| bad_env(&e))?;
            env.reset(Some(spec.seed));
            let maddpg = MaddpgConfig {
                num_agents: agents,
                obs_dim: env.observation_space().dim(),
                action_dim: env.action_space().dim(),
                ..Default::default()
            };
            let agent = Maddpg::new(maddpg, &mut rng)?;
            let mut starts = Starts::build(
                spec,
                env.generator_dim(),
                move |s| checker.is_valid_generator_state(s),
                || env.scripted_demonstration(),
                |config| {
                    // RCG's goal: every agent on its landmark.
                    let goal: Vec<f32> = env.landmarks().iter().flatten().copied().collect();
                    let walker = CoopNav::new(env.config().clone()).map_err(|e| bad_env(&e))?;
                    Ok(Rcg::new(
                        &goal,
                        ParallelEnvWalk::new(Box::new(walker)),
                        config,
                    )?)
                },
            )?;
            let outcome = if spec.method == MethodKind::Her {
                let mut her = Her::new(agent, env.clone());
                runner.run_multi(&mut env, &mut her, starts.strategy(), &mut rng)?
            } else {
                let mut agent = agent;
                runner.run_multi(&mut env, &mut agent, starts.strategy(), &mut rng)?
            };
            (outcome, starts)
        }
    };
    outcome.time.generator_s += starts.build_s;
    let (refits, refusal_rate) = match &starts.gene {
        Some(g) => (g.refits().to_vec(), Some(g.refusal_rate())),
        None => (Vec::new(), None),
    };
    Ok(RunResult {
        outcome,
        refits,
        refusal_rate,
        method_report: starts.strategy().report(),
        demonstration: starts.demonstration.take(),
    })
}
