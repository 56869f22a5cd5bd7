//! The experiment runner: the one place that wires an environment, a learner and a
//! start-state method together (DESIGN "Which way the code depends").
//!
//! | module | what |
//! |---|---|
//! | [`runner`] | the training loop, evaluation from the initial state, the solved criterion, `curve.csv` |
//! | [`rollout`] | vectorised rollouts: waves of episodes on env copies stepped on threads, the same bits whatever the thread count |
//! | [`registry`] | one [`EnvEntry`] per environment: name, `T`, budget, learner, how to build them, RCG's goal, the scripted demonstration, the scene, positions in a generator state |
//! | [`methods`] | one [`MethodEntry`] per start-state method: name, `p`, default `k`, what it needs of an env, how to build it |
//! | [`record`] | the typed run records `result.json` / `refits.json`, written atomically, read back with serde |
//! | [`figures`] | `gene plot`'s figures |
//!
//! # Adding an environment
//! 1. Its file under `env/` (implementing [`Env`](crate::env::Env) +
//!    [`EpisodeMetrics`](crate::env::EpisodeMetrics), or
//!    [`ParallelEnv`](crate::env::ParallelEnv), and [`Scene`](crate::env::render::Scene)),
//!    with `pub mod` in `env/mod.rs`.
//! 2. One [`EnvEntry`]: a `static` in `registry.rs` listed in [`BUILTIN`] (then the CLI's
//!    `--env`, the sweep, records and figures know it), or, from outside the crate, a
//!    `static` of your own passed to [`register`]. The test `a_toy_env_runs_through_the_registry_alone`
//!    does exactly that.
//!
//! # Adding a start-state method
//! 1. Its file under `starts/` (implementing [`StartStrategy`](crate::starts::StartStrategy)),
//!    with `pub mod` in `starts/mod.rs`; a variant of
//!    [`MethodReport`](crate::starts::MethodReport) if it reports what it decided.
//! 2. One variant of [`MethodKind`] and its [`MethodEntry`] in `methods.rs` (the variant's
//!    arm of [`MethodKind::entry`]).

pub mod figures;
pub mod methods;
pub mod record;
pub mod registry;
pub mod rollout;
pub mod runner;

use std::time::Instant;

use rand_core::SeedableRng;
use serde::{Deserialize, Serialize};

pub use figures::plot_run;
pub use methods::{BuiltMethod, MethodEntry, MethodInputs, MethodKind, Needs};
pub(crate) use record::{CurveRow, read_curve};
pub use record::{
    OLDEST_RECORD_VERSION, OutputError, Provenance, RECORD_VERSION, RefitDetail, RefitsRecord,
    RunRecord, RunResult, TimeShare, write_results,
};
pub use registry::{
    AgentCounts, BUILTIN, EnvEntry, EnvKind, Learner, RegistryError, Supports, Task, register,
};
pub use runner::{
    EpisodeHook, EpisodeRecord, LoopConfig, MAX_THREADS, MAX_WAVE, RunError, RunOutcome, Runner,
    TimeSplit, curve_csv, evaluate_multi, evaluate_single,
};

/// Everything that defines one run; written to `result.json` beside its results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// Go-Explore's cell width: set on every `go-explore` run (the environment's default,
    /// [`methods::go_explore_cell_size`], unless given), so that a record says what it ran;
    /// `None` for every other method (and absent from their records).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_size: Option<f32>,
    /// Loop settings (budget, evaluation, solved criterion).
    pub loop_config: LoopConfig,
}

impl RunSpec {
    /// A run with the defaults of its environment and method.
    pub fn new(env: EnvKind, method: MethodKind, seed: u64) -> Self {
        Self {
            env,
            method,
            seed,
            p: 0.8,
            k: method.entry().default_k,
            cell_size: (method == MethodKind::GoExplore)
                .then(|| methods::go_explore_cell_size(env)),
            loop_config: LoopConfig {
                max_episodes: env.entry().default_budget,
                ..LoopConfig::default()
            },
        }
    }

    /// `{env}__{method}__{seed}` (CleanRL's run naming), with the agent count for
    /// multi-agent envs (`coop-nav-3__gene__0`).
    pub fn name(&self) -> String {
        format!(
            "{}__{}__{}",
            self.env.file_name(),
            self.method.name(),
            self.seed
        )
    }
}

/// A progress callback: each training episode's record, the run so far, and GENE's refits.
pub type Progress<'a> = dyn FnMut(&EpisodeRecord, &RunOutcome, usize) + 'a;

/// Run `spec` end to end: build the environment and its base learner (paper Table 3
/// defaults) from its registry entry, the start-state method from its entry, and train until
/// solved or out of budget. Every random choice comes from `spec.seed`. One thread: see
/// [`execute_on`].
pub fn execute(spec: &RunSpec, progress: &mut Progress<'_>) -> Result<RunResult, RunError> {
    execute_on(spec, 1, progress)
}

/// [`execute`] with a wave's env copies ([`LoopConfig::wave`] > 1) stepped on `threads`
/// threads. The result is the same whatever `threads` is (only the timings differ).
pub fn execute_on(
    spec: &RunSpec,
    threads: usize,
    progress: &mut Progress<'_>,
) -> Result<RunResult, RunError> {
    if let Some(why) = spec.method.unsupported_on(spec.env) {
        return Err(RunError::Unsupported(why));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(spec.seed);
    let period = spec.env.period();
    let refits = spec.method.entry().refits;
    let mut runner = Runner::new(spec.loop_config);
    runner.threads = threads;
    runner.on_episode = Box::new(move |record, outcome| {
        progress(
            record,
            outcome,
            if refits { record.episode / period } else { 0 },
        )
    });
    let task = (spec.env.entry().build)(spec, &mut rng)?;
    let mut learner = task.learner;
    let clock = Instant::now();
    let mut method = (spec.method.entry().build)(MethodInputs {
        spec,
        dim: learner.generator_dim(),
        valid: task.valid,
        project: task.project,
        demonstration: task.demonstration,
        rcg: task.rcg,
    })?;
    // Building the method (Goal GAN's pretraining, mostly) is generator time.
    let build_s = clock.elapsed().as_secs_f64();
    let starts = method.strategy.as_mut();
    let mut outcome = match &mut learner {
        Learner::Single { env, agent, .. } if spec.loop_config.wave == 1 => {
            runner.run_single(env.as_mut(), agent.as_mut(), starts, &mut rng)?
        }
        Learner::Single {
            copies: Some(make),
            agent,
            ..
        } => runner.run_vectorised(make.as_ref(), agent.as_mut(), starts, &mut rng)?,
        Learner::Single { copies: None, .. } => {
            return Err(RunError::Unsupported(format!(
                "{}: no env copies for waves of episodes",
                spec.env.name()
            )));
        }
        Learner::Multi { env, agent } => {
            runner.run_multi(env.as_mut(), agent.as_mut(), starts, &mut rng)?
        }
    };
    outcome.time.generator_s += build_s;
    Ok(RunResult {
        outcome,
        refits: starts.refits().to_vec(),
        refusal_rate: starts.refusal_rate(),
        method_report: starts.report(),
        demonstration: method.demonstration,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_are_the_cli_values_and_the_serialised_names() {
        use clap::ValueEnum;
        for m in MethodKind::value_variants() {
            assert_eq!(m.to_possible_value().unwrap().get_name(), m.name());
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
    }

    #[test]
    fn a_run_in_waves_is_the_same_on_one_and_two_threads_and_bad_waves_are_errors() {
        let mut spec = RunSpec::new(EnvKind::maze(), MethodKind::Uniform, 4);
        spec.loop_config.max_episodes = 23;
        spec.loop_config.wave = 5;
        let one = execute_on(&spec, 1, &mut |_, _, _| {}).unwrap();
        let two = execute_on(&spec, 2, &mut |_, _, _| {}).unwrap();
        assert_eq!(one.outcome.episodes, two.outcome.episodes);
        assert_eq!(
            one.outcome.episodes.len(),
            23,
            "the last wave is cut to the budget"
        );
        assert!(one.outcome.episodes.iter().any(|e| e.generated_start));
        // The wave is part of the record (it changes results), the thread count is not.
        let json = serde_json::to_string(&spec.loop_config).unwrap();
        assert!(json.contains("\"wave\":5"), "{json}");
        spec.loop_config.wave = 1;
        let json = serde_json::to_string(&spec.loop_config).unwrap();
        assert!(
            !json.contains("wave"),
            "older records stay as they were: {json}"
        );
        assert_eq!(
            serde_json::from_str::<LoopConfig>(&json).unwrap(),
            spec.loop_config
        );

        spec.loop_config.wave = 0;
        assert!(matches!(
            execute(&spec, &mut |_, _, _| {}),
            Err(RunError::InvalidConfig(_))
        ));
        spec.loop_config.wave = 2;
        assert!(matches!(
            execute_on(&spec, 0, &mut |_, _, _| {}),
            Err(RunError::InvalidConfig(_))
        ));
        for (env, method) in [
            (EnvKind::coop_nav(2), MethodKind::Uniform),
            (EnvKind::maze(), MethodKind::Rnd),
        ] {
            let mut spec = RunSpec::new(env, method, 0);
            spec.loop_config.max_episodes = 2;
            spec.loop_config.wave = 2;
            assert!(crate::sweep::check_run_spec(&spec).is_err());
            assert!(matches!(
                execute(&spec, &mut |_, _, _| {}),
                Err(RunError::Unsupported(_))
            ));
        }
    }

    #[test]
    fn skew_fit_refits_every_period_and_then_starts_from_its_states() {
        // Cooperative Navigation N = 2: T = 400 episodes of 50 steps, no MADDPG update yet.
        let env = EnvKind::coop_nav(2);
        let mut spec = RunSpec::new(env, MethodKind::SkewFit, 1);
        spec.p = 1.0;
        spec.loop_config.max_episodes = env.period() + 5;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        let episodes = &result.outcome.episodes;
        assert!(episodes[..env.period()].iter().all(|e| !e.generated_start));
        assert!(episodes[env.period()..].iter().all(|e| e.generated_start));
        match &result.method_report {
            crate::starts::MethodReport::SkewFit(refits) => {
                assert_eq!(refits.len(), 1);
                let r = &refits[0];
                assert_eq!((r.episode, r.starts), (env.period() as u64, env.period()));
                assert!(r.effective_share > 0.0 && r.effective_share <= 1.0, "{r:?}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn every_baseline_runs_end_to_end_and_demonstration_keeps_its_trajectory() {
        for env in [EnvKind::maze(), EnvKind::coop_nav(2)] {
            for method in [
                MethodKind::Uniform,
                MethodKind::History,
                MethodKind::Demonstration,
                MethodKind::Rcg,
                MethodKind::GoExplore,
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
                // RCG reports its rounds (none finished yet in 4 episodes), Go-Explore its
                // archive (no snapshot yet); the others nothing.
                assert_eq!(
                    matches!(result.method_report, crate::starts::MethodReport::Rcg(_)),
                    method == MethodKind::Rcg
                );
                assert_eq!(
                    matches!(
                        result.method_report,
                        crate::starts::MethodReport::GoExplore(_)
                    ),
                    method == MethodKind::GoExplore
                );
            }
        }
        // Goal GAN sets goals (the generator slice of its goal-conditioned view) on every
        // episode at p = 1; the evaluations run on the target goal, and Maze has no gait.
        let mut spec = RunSpec::new(EnvKind::maze(), MethodKind::GoalGan, 3);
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
        assert!(matches!(
            result.method_report,
            crate::starts::MethodReport::GoalGan(_)
        ));
        // RND changes the reward, not the start.
        let mut spec = RunSpec::new(EnvKind::maze(), MethodKind::Rnd, 3);
        spec.loop_config.max_episodes = 3;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(result.outcome.episodes.iter().all(|e| !e.generated_start));
        assert_eq!(
            RunSpec::new(EnvKind::maze_ant(), MethodKind::GeneHighDim, 0).k,
            5
        );
        // HER changes MADDPG's replay, not the start.
        let mut spec = RunSpec::new(EnvKind::coop_nav(2), MethodKind::Her, 3);
        spec.loop_config.max_episodes = 3;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(result.outcome.episodes.iter().all(|e| !e.generated_start));
        // Maze Ant's demonstration is the scripted gait's successful episode from the initial
        // state (issue 13): supported, and its trajectory kept.
        let mut spec = RunSpec::new(EnvKind::maze_ant(), MethodKind::Demonstration, 3);
        spec.p = 1.0;
        spec.loop_config.max_episodes = 2;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        assert!(
            result.outcome.episodes[1..]
                .iter()
                .all(|e| e.generated_start)
        );
        assert!(result.demonstration.is_some_and(|d| !d.is_empty()));
        for spec in [
            RunSpec::new(EnvKind::maze_ant(), MethodKind::Her, 0),
            RunSpec::new(EnvKind::coop_nav(2), MethodKind::Rnd, 0),
            RunSpec::new(EnvKind::maze(), MethodKind::Her, 0),
            RunSpec::new(EnvKind::maze(), MethodKind::GeneHighDim, 0),
            RunSpec::new(EnvKind::coop_nav(2), MethodKind::GeneHighDim, 0),
            RunSpec::new(EnvKind::coop_nav(2), MethodKind::GoalGan, 0),
        ] {
            assert!(matches!(
                execute(&spec, &mut |_, _, _| {}),
                Err(RunError::Unsupported(_))
            ));
        }
    }

    /// A one-file environment: a point on the line `[0, 1]` moved by `0.1·a`, goal `x ≥ 0.9`,
    /// 20 steps; added through the registry alone.
    mod toy {
        use crate::env::render::{Canvas, Scene};
        use crate::env::{
            ActionError, BoxSpace, Env, EpisodeMetrics, InvalidState, StartStates, Step,
        };
        use crate::experiment::{EnvEntry, Learner, RunError, Supports, Task};
        use crate::rl::ppo::{Ppo, PpoConfig};

        #[derive(Clone, Default)]
        pub(super) struct Line {
            x: f32,
            steps: usize,
        }

        impl StartStates for Line {
            fn state_dim(&self) -> usize {
                1
            }
            fn state(&self) -> Vec<f32> {
                vec![self.x]
            }
            fn is_valid_state(&self, s: &[f32]) -> bool {
                matches!(s, [x] if (0.0..=1.0).contains(x))
            }
            fn set_state(&mut self, s: &[f32]) -> Result<(), InvalidState> {
                if !self.is_valid_state(s) {
                    return Err(InvalidState::OutsideField { x: s[0], y: 0.0 });
                }
                (self.x, self.steps) = (s[0], 0);
                Ok(())
            }
            fn generator_dim(&self) -> usize {
                1
            }
            fn generator_state(&self) -> Vec<f32> {
                self.state()
            }
            fn is_valid_generator_state(&self, s: &[f32]) -> bool {
                self.is_valid_state(s)
            }
            fn set_generator_state(&mut self, s: &[f32]) -> Result<(), InvalidState> {
                self.set_state(s)
            }
        }

        impl Env for Line {
            fn observation_space(&self) -> BoxSpace {
                BoxSpace::uniform(1, 0.0, 1.0)
            }
            fn action_space(&self) -> BoxSpace {
                BoxSpace::uniform(1, -1.0, 1.0)
            }
            fn horizon(&self) -> usize {
                20
            }
            fn reset(&mut self, _seed: Option<u64>) -> Vec<f32> {
                *self = Self::default();
                self.state()
            }
            fn observation(&self) -> Vec<f32> {
                self.state()
            }
            fn step(&mut self, a: &[f32]) -> Result<Step, ActionError> {
                let [a] = a else {
                    return Err(ActionError::WrongLength {
                        expected: 1,
                        got: a.len(),
                    });
                };
                if !a.is_finite() {
                    return Err(ActionError::NonFinite { index: 0 });
                }
                self.x = (self.x + 0.1 * a.clamp(-1.0, 1.0)).clamp(0.0, 1.0);
                self.steps += 1;
                let terminated = self.x >= 0.9;
                Ok(Step {
                    observation: self.state(),
                    reward: f32::from(u8::from(terminated)),
                    terminated,
                    truncated: !terminated && self.steps >= 20,
                })
            }
        }

        impl EpisodeMetrics for Line {}

        impl Scene for Line {
            fn draw_scenery(&self, _canvas: &mut Canvas) {}
            fn draw_agents(&self, _canvas: &mut Canvas) {}
        }

        pub(super) static LINE: EnvEntry = EnvEntry {
            name: "toy-line",
            label: "Toy line",
            learner: "PPO",
            period: 20,
            default_budget: 70,
            agents: None,
            supports: Supports {
                full_state_generator: false,
                movable_goal: false,
                demonstration: false,
                relabelling: false,
            },
            build: |spec, rng| {
                let mut env = Line::default();
                env.reset(Some(spec.seed));
                let agent = Ppo::new(1, 1, PpoConfig::default(), rng)?;
                Ok(Task {
                    learner: Learner::Single {
                        env: Box::new(env),
                        agent: Box::new(agent),
                        copies: None,
                    },
                    valid: Box::new(|s| Line::default().is_valid_state(s)),
                    project: None,
                    demonstration: Box::new(|| None),
                    rcg: Box::new(|_| Err(RunError::Unsupported("no goal to walk from".into()))),
                })
            },
            scene: |_| Ok(Box::new(Line::default())),
            positions: |s| vec![[s[0], 0.5]],
        };
    }

    #[test]
    fn a_toy_env_runs_through_the_registry_alone() {
        register(&toy::LINE).unwrap();
        assert!(matches!(register(&toy::LINE), Err(RegistryError::Taken(_))));
        let env = EnvKind::new("toy-line", None).unwrap();
        assert!(EnvKind::new("toy-line", Some(2)).is_err());
        let mut spec = RunSpec::new(env, MethodKind::Gene, 0);
        spec.loop_config.stop_when_solved = false;
        assert_eq!(
            (spec.loop_config.max_episodes, spec.name()),
            (70, "toy-line__gene__0".into())
        );
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        // T = 20: refits after episodes 20, 40 and 60, whose starts are used.
        assert_eq!(result.outcome.episodes.len(), 70);
        assert_eq!(result.refits.len(), 3);
        assert!(
            result.outcome.episodes[20..]
                .iter()
                .any(|e| e.generated_start)
        );
        assert!(
            result
                .refits
                .iter()
                .all(|r| r.starts.iter().all(|s| (0.0..=1.0).contains(&s[0])))
        );
        // Records and figures go through the entry too.
        let dir = std::env::temp_dir().join(format!("gene-toy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_results(&dir, &spec, &result, std::time::Duration::ZERO).unwrap();
        let record = RunRecord::read(&dir).unwrap();
        assert_eq!((record.config, record.refits.len()), (spec.clone(), 3));
        assert_eq!(RefitsRecord::read(&dir).unwrap().env, env);
        assert!(!plot_run(&dir).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
        // Methods that need more than the toy has are refused by name.
        let why = MethodKind::Demonstration.unsupported_on(env).unwrap();
        assert!(why.contains("toy-line") && why.contains("maze"), "{why}");
    }
}
