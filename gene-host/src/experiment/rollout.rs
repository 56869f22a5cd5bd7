//! Vectorised rollouts (issue 13, "Rollouts on every core"): the training episodes of a *wave*
//! ([`LoopConfig::wave`](super::LoopConfig::wave) of them) run at once on copies of the env,
//! stepped on [`Runner::threads`] threads, all acting with one frozen copy of the learner's
//! policy ([`Agent::actor`]); then the learner and the start-state method see them one by one
//! in episode order. Evaluations run the same way.
//!
//! The same bits whatever the thread count: every episode is a function of the policy copy,
//! its start and its own seeds alone. Its env copy is reset with a seed and its actions draw
//! from an RNG, both derived from the run's rollout key and the episode's index
//! ([`episode_seeds`]), never from a thread; every env reset builds a fresh physics world
//! (Maze Ant), so nothing carries over from the episode a copy ran before. Whatever reaches
//! the learner, the start-state method and the run's RNG does so sequentially in episode
//! order. Threads change only wall time.
//!
//! A wave, episodes `a..=b`:
//! 1. starts for `a..=b` from the method, in episode order (the run's RNG);
//! 2. the episodes, on threads (policy copy taken after the previous wave);
//! 3. the learner observes every transition, episode after episode ([`Agent::observe_acted`];
//!    an update runs whenever its batch fills, possibly inside an episode: the rest of that
//!    episode was acted by the previous policy, as in any vectorised rollout); a policy copy
//!    is kept after each episode that is followed by an evaluation;
//! 4. the evaluations, on threads, each with the copy of its episode;
//! 5. in episode order, the method observes the episode's states and its outcome, the
//!    episode's record is written and the solved criterion checked (a run solved at an
//!    episode inside a wave stops there: the method and the records never see the later
//!    ones, only the learner, which the run then drops).
//!
//! What differs from the sequential loop (wave 1, [`Runner::run_single`]): the method draws a
//! wave's starts before it sees the wave's episodes (GENE refits every `T` episodes, so with
//! a wave dividing `T` its starts come from the same refit as before); the policy is fixed
//! within a wave; env reset noise and action noise come from per-episode streams rather than
//! from the env's running RNG and the run's RNG; timings are wall time of the parallel parts.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::runner::{EpisodeRecord, RunError, RunOutcome, Runner, TimeSplit};
use crate::env::MeasuredEnv;
use crate::nn::Workspace;
use crate::rl::common::{GaussianActor, Pending};
use crate::rl::{Agent, RlError};
use crate::starts::{Start, StartStrategy};

/// A fresh copy of a run's env, same settings, that a thread can own.
pub type EnvCopy = Box<dyn MeasuredEnv + Send>;

/// Makes the env copies of a vectorised run.
pub type MakeEnv<'a> = dyn Fn() -> Result<EnvCopy, RunError> + Sync + 'a;

/// What an episode's seeds are for: its training rollout or the evaluation after it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// The training episode.
    Training = 0,
    /// The deterministic evaluation episode after it (only the env's reset noise is random).
    Evaluation = 1,
}

/// The seeds of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeSeeds {
    /// For the env copy's `reset(Some(seed))` (its initial-state noise).
    pub env: u64,
    /// For the RNG of the episode's explored actions.
    pub actions: u64,
}

/// SplitMix64's output function (Steele, Lea and Flood 2014): a bijection of `u64` whose
/// outputs for consecutive inputs look independent.
fn mix(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seeds of `stream` of training episode `episode` (1-based) of a run whose rollout key is
/// `key` (drawn once from the run's RNG, so from the run's seed). A function of these three
/// alone: never of a thread, a wave or an env copy.
pub fn episode_seeds(key: u64, episode: usize, stream: Stream) -> EpisodeSeeds {
    let base = mix(key ^ mix(((episode as u64) << 1) | stream as u64));
    EpisodeSeeds {
        env: base,
        actions: mix(base ^ 0xA5A5_A5A5_A5A5_A5A5),
    }
}

/// One transition acted by a policy copy.
struct Acted {
    acted: Pending,
    reward: f32,
    next_obs: Vec<f32>,
    terminated: bool,
    truncated: bool,
}

/// One training episode as a thread ran it.
struct EpisodeRollout {
    /// It started from the method's state.
    generated: bool,
    /// The method's state was refused (it started from the initial state).
    refused: bool,
    /// Generator states: the start, then after every step.
    states: Vec<Vec<f32>>,
    transitions: Vec<Acted>,
}

impl EpisodeRollout {
    fn success(&self) -> bool {
        self.transitions.last().is_some_and(|t| t.terminated)
    }
}

fn env_error(e: impl std::fmt::Display) -> RunError {
    RunError::Env(e.to_string())
}

/// Runs one training episode on `env` from `start` with `actor` exploring.
fn roll_out(
    env: &mut dyn MeasuredEnv,
    actor: &GaussianActor,
    start: &Start,
    seeds: EpisodeSeeds,
    ws: &mut Workspace<f32>,
) -> Result<EpisodeRollout, RunError> {
    let mut rng = Pcg64Mcg::seed_from_u64(seeds.actions);
    let mut obs = env.reset(Some(seeds.env));
    let (mut generated, mut refused) = (false, false);
    if let Start::Generated(s) = start {
        if env.set_generator_state(s).is_ok() {
            generated = true;
            obs = env.observation();
        } else {
            refused = true;
        }
    }
    let mut states = vec![env.generator_state()];
    let mut transitions = Vec::with_capacity(env.horizon());
    loop {
        let (action, acted) = actor.act(&obs, true, ws, &mut rng)?;
        let acted = acted.ok_or(RlError::NoExploredAct)?;
        let step = env.step(&action).map_err(env_error)?;
        states.push(env.generator_state());
        let end = step.terminated || step.truncated;
        transitions.push(Acted {
            acted,
            reward: step.reward,
            next_obs: step.observation.clone(),
            terminated: step.terminated,
            truncated: step.truncated,
        });
        if end {
            break;
        }
        obs = step.observation;
    }
    Ok(EpisodeRollout {
        generated,
        refused,
        states,
        transitions,
    })
}

/// One deterministic episode of `actor` from the initial state (reset with `seeds.env`):
/// whether it reached the goal, and the env's gait statistic.
fn evaluate(
    env: &mut dyn MeasuredEnv,
    actor: &GaussianActor,
    seeds: EpisodeSeeds,
    ws: &mut Workspace<f32>,
) -> Result<(bool, Option<f32>), RunError> {
    // The mean action draws nothing; the RNG is there for the signature.
    let mut rng = Pcg64Mcg::seed_from_u64(seeds.actions);
    let mut obs = env.reset(Some(seeds.env));
    loop {
        let (action, _) = actor.act(&obs, false, ws, &mut rng)?;
        let step = env.step(&action).map_err(env_error)?;
        if step.terminated || step.truncated {
            return Ok((step.terminated, env.gait_std()));
        }
        obs = step.observation;
    }
}

/// One job of [`on_threads`]: `job(env, workspace, i)` runs item `i` on a thread's env copy.
type Job<'a, T> = dyn Fn(&mut dyn MeasuredEnv, &mut Workspace<f32>, usize) -> T + Sync + 'a;

/// `job(env, workspace, i)` for every `i` in `0..n`, on as many threads as `envs` has copies
/// (each thread owns one; at most `n` are used; the calling thread is one of them), taking the
/// next `i` when done with one. The results come back in index order, so whichever thread ran
/// a job does not show. A thread the system refuses to spawn is done without: the others take
/// its jobs.
fn on_threads<T: Send>(envs: &mut [EnvCopy], n: usize, job: &Job<'_, T>) -> Vec<T> {
    let workers = envs.len().min(n);
    if workers <= 1 {
        let mut ws = Workspace::new();
        return match envs.first_mut() {
            Some(env) => (0..n).map(|i| job(env.as_mut(), &mut ws, i)).collect(),
            None => Vec::new(),
        };
    }
    let next = AtomicUsize::new(0);
    let work = |env: &mut EnvCopy| {
        let mut ws = Workspace::new();
        let mut mine = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                return mine;
            }
            mine.push((i, job(env.as_mut(), &mut ws, i)));
        }
    };
    let (own, others) = envs[..workers].split_at_mut(1);
    let mut done: Vec<(usize, T)> = std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> = others
            .iter_mut()
            .filter_map(|env| {
                std::thread::Builder::new()
                    .spawn_scoped(scope, move || work(env))
                    .ok()
            })
            .collect();
        let mut all = work(&mut own[0]);
        for h in handles {
            all.extend(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
        }
        all
    });
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, t)| t).collect()
}

/// The first error in index order (so the same error whatever the thread count), or the values.
fn in_order<T>(results: Vec<Result<T, RunError>>) -> Result<Vec<T>, RunError> {
    results.into_iter().collect()
}

fn actor_of(agent: &dyn Agent) -> Result<GaussianActor, RunError> {
    agent.actor().ok_or_else(|| {
        RunError::Unsupported(
            "waves of episodes need a learner that hands out a policy copy (PPO, TRPO)".into(),
        )
    })
}

impl Runner<'_> {
    /// Train a single-agent on-policy learner with vectorised rollouts: waves of
    /// [`LoopConfig::wave`](super::LoopConfig::wave) episodes on [`Runner::threads`] copies of
    /// the env made by `make_env` (see the module docs). A wave of 1 is allowed and runs
    /// episode by episode through the same path (per-episode streams; not the sequential
    /// loop's numbers). The rollout key is drawn from `rng` first.
    pub fn run_vectorised(
        &mut self,
        make_env: &MakeEnv<'_>,
        agent: &mut dyn Agent,
        starts: &mut dyn StartStrategy,
        rng: &mut dyn RngCore,
    ) -> Result<RunOutcome, RunError> {
        let wave = self.config.wave;
        if !(1..=super::runner::MAX_WAVE).contains(&wave) {
            return Err(RunError::InvalidConfig("a wave holds 1..=1000 episodes"));
        }
        if !(1..=super::runner::MAX_THREADS).contains(&self.threads) {
            return Err(RunError::InvalidConfig("1..=256 threads step the envs"));
        }
        let eval_every = self.config.eval_every;
        if eval_every == 0 {
            return Err(RunError::InvalidConfig(
                "evaluate after every 1 or more episodes",
            ));
        }
        let mut envs = (0..self.threads.min(wave))
            .map(|_| make_env())
            .collect::<Result<Vec<_>, _>>()?;
        let key = rng.next_u64();
        let mut out = RunOutcome::empty();
        let mut streak = 0;
        let mut first = 1;
        while first <= self.config.max_episodes {
            let last = first.saturating_add(wave - 1).min(self.config.max_episodes);
            let n = last - first + 1;
            let episode = |i: usize| first + i;

            let clock = Instant::now();
            let wave_starts: Vec<Start> = (0..n).map(|_| starts.next_start(rng)).collect();
            TimeSplit::add(&mut out.time.generator_s, clock.elapsed());

            let clock = Instant::now();
            let actor = actor_of(agent)?;
            let rollouts = in_order(on_threads(&mut envs, n, &|env, ws, i| {
                let seeds = episode_seeds(key, episode(i), Stream::Training);
                roll_out(env, &actor, &wave_starts[i], seeds, ws)
            }))?;
            TimeSplit::add(&mut out.time.interaction_s, clock.elapsed());

            let clock = Instant::now();
            let mut eval_actors = Vec::new();
            for (i, r) in rollouts.iter().enumerate() {
                for t in &r.transitions {
                    let acted = t.acted.clone();
                    agent.observe_acted(
                        acted,
                        t.reward,
                        &t.next_obs,
                        t.terminated,
                        t.truncated,
                        rng,
                    )?;
                }
                if episode(i) % eval_every == 0 {
                    eval_actors.push((i, actor_of(agent)?));
                }
            }
            TimeSplit::add(&mut out.time.rl_update_s, clock.elapsed());

            let clock = Instant::now();
            let evals = in_order(on_threads(&mut envs, eval_actors.len(), &|env, ws, j| {
                let (i, actor) = &eval_actors[j];
                let seeds = episode_seeds(key, episode(*i), Stream::Evaluation);
                evaluate(env, actor, seeds, ws)
            }))?;
            TimeSplit::add(&mut out.time.interaction_s, clock.elapsed());
            let mut evals = eval_actors.iter().map(|(i, _)| *i).zip(evals).peekable();

            for (i, r) in rollouts.iter().enumerate() {
                let clock = Instant::now();
                for s in &r.states {
                    starts.observe(s)?;
                }
                let success = r.success();
                starts.end_episode(success)?;
                TimeSplit::add(&mut out.time.generator_s, clock.elapsed());
                out.refused_starts += usize::from(r.refused);
                out.train_steps += r.transitions.len();
                let (eval_success, eval_gait_std) = match evals.next_if(|(j, _)| *j == i) {
                    Some((_, (ok, gait))) => (Some(ok), gait),
                    None => (None, None),
                };
                let record = EpisodeRecord {
                    episode: episode(i),
                    success,
                    generated_start: r.generated,
                    eval_success,
                    steps: r.transitions.len(),
                    eval_gait_std,
                };
                if self.finish_episode(&mut out, record, &mut streak) {
                    return Ok(out);
                }
            }
            match last.checked_add(1) {
                Some(next) => first = next,
                None => break,
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::maze_ant::{MazeAnt, MazeAntConfig, MazeAntReward};
    use crate::experiment::LoopConfig;
    use crate::rl::trpo::{Trpo, TrpoConfig};
    use crate::starts::StartError;
    use gene_core::rng::unit_f64;

    #[test]
    fn episode_seeds_depend_on_the_key_the_episode_and_the_stream_only() {
        // Pinned: changing the derivation changes every vectorised run's numbers. If that is
        // intended, take the new values from the failure message (and say so in the commit).
        let pinned = [
            episode_seeds(0, 1, Stream::Training),
            episode_seeds(0, 1, Stream::Evaluation),
            episode_seeds(7, 2, Stream::Training),
        ];
        assert_eq!(pinned, PINNED, "{pinned:#x?}");
        // Distinct across episodes, streams and keys (10,000 of each, 40,000 seeds).
        let mut all = Vec::new();
        for key in [0, 1] {
            for episode in 1..=10_000 {
                for stream in [Stream::Training, Stream::Evaluation] {
                    let s = episode_seeds(key, episode, stream);
                    assert_eq!(s, episode_seeds(key, episode, stream));
                    all.extend([s.env, s.actions]);
                }
            }
        }
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n, "two streams share a seed");
    }

    const PINNED: [EpisodeSeeds; 3] = [
        EpisodeSeeds {
            env: 0x64684c4f0fd784b4,
            actions: 0xbad32ebd2b013f9d,
        },
        EpisodeSeeds {
            env: 0xbccdfd9c96a18897,
            actions: 0x6c114c96b69d56aa,
        },
        EpisodeSeeds {
            env: 0x435eb23196e47bda,
            actions: 0x675b894b5c03b359,
        },
    ];

    /// Starts alternately (at random) from the initial state or a uniform point of the field
    /// (some inside walls, so refused), and keeps every state and outcome it is shown, as bits.
    #[derive(Default)]
    struct Recorder {
        seen: Vec<u32>,
    }

    impl StartStrategy for Recorder {
        fn name(&self) -> &'static str {
            "recorder"
        }
        fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
            self.seen.extend(state.iter().map(|v| v.to_bits()));
            Ok(())
        }
        fn end_episode(&mut self, success: bool) -> Result<(), StartError> {
            self.seen.push(u32::MAX - u32::from(success));
            Ok(())
        }
        fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
            if unit_f64(rng) < 0.5 {
                return Start::Initial;
            }
            Start::Generated(vec![unit_f64(rng) as f32, unit_f64(rng) as f32])
        }
    }

    fn short_ant() -> MazeAntConfig {
        MazeAntConfig {
            horizon: 30,
            // Dense reward, so that TRPO's updates move the policy.
            reward: MazeAntReward::Progress,
            // Random initial states, so that the env copies' reset seeds matter.
            reset_noise: 0.05,
            ..MazeAntConfig::default()
        }
    }

    /// A short TRPO run on Maze Ant in waves of 4 (an update every 90 transitions, so inside
    /// waves and episodes): the records, what the start method saw, and the final networks,
    /// as bits.
    fn ant_run(seed: u64, threads: usize) -> (String, Vec<u32>, Vec<u32>) {
        ant_run_evaluating(seed, threads, 3).0
    }

    /// [`ant_run`] evaluating after every `eval_every`-th episode; also the training part of
    /// each record (episode, success, generated start, steps).
    #[allow(clippy::type_complexity)]
    fn ant_run_evaluating(
        seed: u64,
        threads: usize,
        eval_every: usize,
    ) -> (
        (String, Vec<u32>, Vec<u32>),
        Vec<(usize, bool, bool, usize)>,
    ) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let env = MazeAnt::new(short_ant()).unwrap();
        let (obs, act) = (env.observation_space().dim(), env.action_space().dim());
        let config = TrpoConfig {
            batch: 90,
            ..TrpoConfig::default()
        };
        let mut agent = Trpo::new(obs, act, config, &mut rng).unwrap();
        let mut starts = Recorder::default();
        let mut runner = Runner::new(LoopConfig {
            max_episodes: 10,
            eval_every,
            wave: 4,
            ..LoopConfig::default()
        });
        runner.threads = threads;
        let make =
            || -> Result<EnvCopy, RunError> { Ok(Box::new(MazeAnt::new(short_ant()).unwrap())) };
        let out = runner
            .run_vectorised(&make, &mut agent, &mut starts, &mut rng)
            .unwrap();
        assert_eq!(out.episodes.len(), 10);
        assert!(agent.updates() >= 2, "{} updates", agent.updates());
        let mut params = agent.policy().flat_params();
        params.extend_from_slice(agent.critic().params());
        let record = format!(
            "{:?} {} {}",
            out.episodes, out.train_steps, out.refused_starts
        );
        let training = out
            .episodes
            .iter()
            .map(|e| (e.episode, e.success, e.generated_start, e.steps))
            .collect();
        (
            (
                record,
                starts.seen,
                params.iter().map(|p| p.to_bits()).collect(),
            ),
            training,
        )
    }

    /// A wave or thread count outside its range is a typed error before anything runs (a wave
    /// of `usize::MAX` overflowed the episode arithmetic, then allocated its starts).
    #[test]
    fn waves_and_threads_out_of_range_are_typed_errors() {
        use crate::experiment::{MAX_THREADS, MAX_WAVE};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let env = MazeAnt::new(short_ant()).unwrap();
        let (obs, act) = (env.observation_space().dim(), env.action_space().dim());
        let mut agent = Trpo::new(obs, act, TrpoConfig::default(), &mut rng).unwrap();
        let make =
            || -> Result<EnvCopy, RunError> { Ok(Box::new(MazeAnt::new(short_ant()).unwrap())) };
        for (wave, threads) in [
            (0, 1),
            (MAX_WAVE + 1, 1),
            (usize::MAX, 1),
            (4, 0),
            (4, MAX_THREADS + 1),
            (4, usize::MAX),
        ] {
            let mut runner = Runner::new(LoopConfig {
                max_episodes: usize::MAX,
                wave,
                ..LoopConfig::default()
            });
            runner.threads = threads;
            let mut starts = Recorder::default();
            let r = runner.run_vectorised(&make, &mut agent, &mut starts, &mut rng);
            assert!(
                matches!(r, Err(RunError::InvalidConfig(_))),
                "wave {wave}, {threads} threads"
            );
            assert!(starts.seen.is_empty());
        }
        assert_eq!(agent.updates(), 0);
    }

    #[test]
    fn how_often_a_run_evaluates_leaves_its_training_unchanged() {
        let ((every_3, seen_3, nets_3), training_3) = ant_run_evaluating(5, 2, 3);
        for eval_every in [1, 4, 11] {
            let ((record, seen, nets), training) = ant_run_evaluating(5, 2, eval_every);
            assert_eq!(
                training, training_3,
                "training episodes, eval_every {eval_every}"
            );
            assert!(
                seen == seen_3,
                "the states the start method saw, eval_every {eval_every}"
            );
            assert!(nets == nets_3, "the networks, eval_every {eval_every}");
            // The evaluations themselves differ: they ran after other episodes.
            assert_ne!(record, every_3, "eval_every {eval_every}");
        }
    }

    use crate::env::Env;

    #[test]
    fn a_maze_ant_run_gives_the_same_bits_on_1_2_and_3_threads() {
        let one = ant_run(5, 1);
        assert!(one.0.contains("generated_start: true") && one.0.contains("eval_success: Some"));
        for threads in [2, 3] {
            let other = ant_run(5, threads);
            assert_eq!(one.0, other.0, "records on {threads} threads");
            assert!(
                one.1 == other.1,
                "the states the start method saw on {threads} threads"
            );
            assert!(one.2 == other.2, "the networks on {threads} threads");
        }
        // And the comparison sees a difference when there is one.
        let seed_6 = ant_run(6, 2);
        assert!(one.0 != seed_6.0 && one.2 != seed_6.2);
    }
}
