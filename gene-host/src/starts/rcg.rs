//! Baseline **RCG**, Reverse Curriculum Generation (Florensa et al., "Reverse Curriculum
//! Generation for Reinforcement Learning", CoRL 2017), as the GENE paper compares against it
//! (Section 5; appendix: `R_min = 0.1`, `R_max = 0.9`).
//!
//! The curriculum runs in rounds. Each round:
//!
//! 1. *SampleNearby* (RCG's Algorithm 2): from the current seeds — at first the goal alone —
//!    take Brownian random walks (uniformly random actions in a copy of the environment,
//!    [`RcgConfig::walk_steps`] each) until the seeds and the states visited number
//!    [`RcgConfig::pool_size`]; draw [`RcgConfig::new_starts`] of them uniformly.
//! 2. Mix in [`RcgConfig::old_starts`] drawn uniformly from the replay of every good start so
//!    far (RCG's Algorithm 1, "starts_old").
//! 3. Train: each episode starts, with probability `p`, from the round's starts in turn
//!    (otherwise from the initial state), until each start has begun
//!    [`RcgConfig::rollouts_per_start`] training episodes. These training episodes are RCG's
//!    probing rollouts (RCG labels starts from its training paths too), so they count as
//!    episodes; there are no extra evaluation rollouts.
//! 4. Select: a start whose success rate over its episodes lies in `[R_min, R_max]` is *good*.
//!    Good starts join the replay and seed the next round's walks. When none is good, the
//!    original code's fallback applies: if more were too hard than too easy the seeds are drawn
//!    from the replay, otherwise the next walks are [`RcgConfig::long_walk_factor`] times longer
//!    (here from this round's starts).
//!
//! What is whose: the GENE paper fixes `R_min`, `R_max`, and that episodes start from the
//! method's states with probability `p` (0.8, as for GENE). RCG's paper and code give the round
//! structure above, uniform actions within the action bounds (their `brownian`), walks that go
//! on past the goal, and the replay. Our choices, for this project's episode budgets (RCG ran 5
//! TRPO iterations of 20,000 steps per round; a run here has a few thousand episodes):
//! `new_starts` 20, `old_starts` 10, `pool_size` 1,000 (RCG: 200, 100, 10,000), so a round is
//! `(20 + 10) · 3 = 90` episodes from generated starts. The interval is closed, as the issue
//! states it (RCG's code uses the open one; they agree for fewer than 10 rollouts per start).
//! The replay is a uniform reservoir (RCG's also drops near-duplicates). If no start is good,
//! most were too hard and the replay is still empty (the first rounds of a weak policy), the
//! seeds are kept, so the walks begin at the goal again.
//!
//! States are the environment's generator slice, what the runner can start an episode from.
//! The dynamics come through [`RandomWalk`], implemented for a second copy of a single-agent
//! env ([`EnvWalk`]) or a multi-agent one ([`ParallelEnvWalk`]). A walk state the copy refuses
//! ([`RandomWalk::is_valid`]) never becomes a start, so every start RCG yields is valid.
//!
//! Randomness: RCG's own RNG (PCG-64 seeded with [`RcgConfig::seed`]) does the walks, draws and
//! shuffles; the RNG passed to [`StartStrategy::next_start`] draws only the `p` coin.
//!
//! ```
//! use gene_host::env::maze::Maze;
//! use gene_host::starts::{EnvWalk, Rcg, RcgConfig, Start, StartStrategy};
//! use rand_core::SeedableRng;
//!
//! // The goal (generator slice) and a second maze to walk in; the training maze stays apart.
//! let goal = Maze::default().config().layout.goal;
//! let mut rcg = Rcg::new(&goal, EnvWalk::new(Box::new(Maze::default())), RcgConfig::default())?;
//! let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
//! for _episode in 0..200 {
//!     let success = match rcg.next_start(&mut rng) {
//!         // A stand-in for a training episode from `s` (the runner would set the env to it).
//!         Start::Generated(s) => (s[0] - goal[0]).abs() + (s[1] - goal[1]).abs() < 0.15,
//!         Start::Initial => false,
//!     };
//!     rcg.end_episode(success)?;
//! }
//! let first = &rcg.rounds()[0];
//! assert_eq!(first.probes.len(), 20); // no replay in the first round
//! assert!(first.probes.iter().all(|p| p.trials == 3));
//! # Ok::<(), gene_host::starts::StartError>(())
//! ```

use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use super::{Reservoir, Start, StartError, StartStrategy, check_state};
use crate::env::{BoxSpace, Env, ParallelEnv, StartStates};

/// The environment dynamics RCG's Brownian walks need, in the generator slice.
pub trait RandomWalk {
    /// Components of a start state (the environment's generator slice).
    fn dim(&self) -> usize;
    /// Whether an episode can start from `state` (e.g.
    /// [`crate::env::StartStates::is_valid_generator_state`]).
    fn is_valid(&self, state: &[f32]) -> bool;
    /// Puts the environment at `from`, takes `steps` uniformly random actions and appends the
    /// state after each step to `visited` (fewer if the environment cannot go on). Errors when
    /// the environment refuses `from` or an action.
    fn walk(
        &mut self,
        from: &[f32],
        steps: usize,
        rng: &mut dyn RngCore,
        visited: &mut Vec<Vec<f32>>,
    ) -> Result<(), StartError>;
}

/// Fills `out` with a uniform action from `space`. An unbounded component is drawn from a
/// width-2 interval at its finite bound, or from `[-1, 1]` (a uniform law needs a finite box).
fn uniform_action(space: &BoxSpace, rng: &mut dyn RngCore, out: &mut Vec<f32>) {
    out.clear();
    for (&l, &h) in space.low.iter().zip(&space.high) {
        let (lo, hi) = match (l.is_finite(), h.is_finite()) {
            (true, true) => (l, h),
            (true, false) => (l, l + 2.0),
            (false, true) => (h - 2.0, h),
            (false, false) => (-1.0, 1.0),
        };
        out.push(gene_core::rng::uniform_f32(rng, lo, hi));
    }
}

/// Brownian walks in a single-agent environment: give it a copy of the training env (its own
/// instance; walking moves it).
pub struct EnvWalk<E: ?Sized> {
    action_space: BoxSpace,
    env: Box<E>,
}

impl<E: Env + ?Sized> EnvWalk<E> {
    /// Walks in `env` (e.g. `Box::new(Maze::default())`, or a `Box<dyn Env + Send>`).
    pub fn new(env: Box<E>) -> Self {
        Self {
            action_space: env.action_space(),
            env,
        }
    }
}

impl<E: Env + ?Sized> RandomWalk for EnvWalk<E> {
    fn dim(&self) -> usize {
        self.env.generator_dim()
    }

    fn is_valid(&self, state: &[f32]) -> bool {
        self.env.is_valid_generator_state(state)
    }

    fn walk(
        &mut self,
        from: &[f32],
        steps: usize,
        rng: &mut dyn RngCore,
        visited: &mut Vec<Vec<f32>>,
    ) -> Result<(), StartError> {
        let mut action = Vec::with_capacity(self.action_space.dim());
        walk_from(self.env.as_mut(), from, steps, visited, |env| {
            uniform_action(&self.action_space, rng, &mut action);
            let step = env.step(&action)?;
            Ok(step.terminated || step.truncated)
        })
    }
}

/// Brownian walks in a multi-agent environment (every agent acts at random): give it a copy of
/// the training env.
pub struct ParallelEnvWalk<E: ?Sized> {
    action_space: BoxSpace,
    env: Box<E>,
}

impl<E: ParallelEnv + ?Sized> ParallelEnvWalk<E> {
    /// Walks in `env` (e.g. `Box::new(CoopNav::new(config)?)`).
    pub fn new(env: Box<E>) -> Self {
        Self {
            action_space: env.action_space(),
            env,
        }
    }
}

impl<E: ParallelEnv + ?Sized> RandomWalk for ParallelEnvWalk<E> {
    fn dim(&self) -> usize {
        self.env.generator_dim()
    }

    fn is_valid(&self, state: &[f32]) -> bool {
        self.env.is_valid_generator_state(state)
    }

    fn walk(
        &mut self,
        from: &[f32],
        steps: usize,
        rng: &mut dyn RngCore,
        visited: &mut Vec<Vec<f32>>,
    ) -> Result<(), StartError> {
        let mut actions = vec![Vec::with_capacity(self.action_space.dim()); self.env.num_agents()];
        walk_from(self.env.as_mut(), from, steps, visited, |env| {
            for a in &mut actions {
                uniform_action(&self.action_space, rng, a);
            }
            let step = env.step(&actions)?;
            let over = |flags: &[bool]| flags.iter().any(|&f| f);
            Ok(over(&step.terminations) || over(&step.truncations))
        })
    }
}

/// The walk both walkers share: from `from`, `steps` random steps (`step` takes one and says
/// whether the episode ended), each state visited recorded. RCG's walks ignore the goal and
/// the time limit: an ended episode goes on from where it stopped.
fn walk_from<E: StartStates + ?Sized>(
    env: &mut E,
    from: &[f32],
    steps: usize,
    visited: &mut Vec<Vec<f32>>,
    mut step: impl FnMut(&mut E) -> Result<bool, StartError>,
) -> Result<(), StartError> {
    env.set_generator_state(from)?;
    for _ in 0..steps {
        let ended = step(env)?;
        visited.push(env.generator_state());
        if ended {
            let here = env.state();
            if env.set_state(&here).is_err() {
                break;
            }
        }
    }
    Ok(())
}

/// RCG settings. Defaults: the GENE paper where it speaks (`R_min`, `R_max`, `p`), RCG's code
/// where it does (walk length, fallback factor), scaled-down counts otherwise (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RcgConfig {
    /// Probability that an episode starts from the round's starts, else from the initial
    /// state (default 0.8, as for GENE).
    pub p: f64,
    /// `R_min`: lowest success rate of a good start (default 0.1, GENE paper appendix).
    pub r_min: f64,
    /// `R_max`: highest success rate of a good start (default 0.9, GENE paper appendix).
    pub r_max: f64,
    /// Training episodes begun from each start before it is labelled (default 3, the `n_traj`
    /// of RCG's maze code).
    pub rollouts_per_start: usize,
    /// `N_new`: starts drawn from the walks per round (default 20; RCG 200).
    pub new_starts: usize,
    /// `N_old`: starts drawn from the replay per round, once it holds any (default 10; RCG 100).
    pub old_starts: usize,
    /// `T_B`: random actions per walk (default 50, RCG's `brownian_horizon`).
    pub walk_steps: usize,
    /// `M`: walks go on until the seeds and visited states number this many (default 1,000;
    /// RCG 10,000).
    pub pool_size: usize,
    /// Good starts kept in the replay; past it, a uniform sample (default 10,000).
    pub replay_capacity: usize,
    /// When no start of a round was good and at least as many were too easy as too hard, the
    /// next round's walks are this many times longer (default 10, RCG's code).
    pub long_walk_factor: usize,
    /// Seed of RCG's own RNG (walks, draws, shuffles, replay). Default 0.
    pub seed: u64,
}

impl Default for RcgConfig {
    fn default() -> Self {
        Self {
            p: 0.8,
            r_min: 0.1,
            r_max: 0.9,
            rollouts_per_start: 3,
            new_starts: 20,
            old_starts: 10,
            walk_steps: 50,
            pool_size: 1000,
            replay_capacity: 10_000,
            long_walk_factor: 10,
            seed: 0,
        }
    }
}

impl RcgConfig {
    /// Checks every setting.
    pub fn validate(&self) -> Result<(), StartError> {
        if !(0.0..=1.0).contains(&self.p) {
            return Err(StartError::InvalidConfig("p must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.r_min)
            || !(0.0..=1.0).contains(&self.r_max)
            || self.r_min > self.r_max
        {
            return Err(StartError::InvalidConfig("need 0 <= r_min <= r_max <= 1"));
        }
        if self.rollouts_per_start == 0 || self.rollouts_per_start > u32::MAX as usize {
            return Err(StartError::InvalidConfig(
                "rollouts_per_start must be in 1..=u32::MAX",
            ));
        }
        if self.new_starts == 0 || self.pool_size == 0 || self.replay_capacity == 0 {
            return Err(StartError::InvalidConfig(
                "new_starts, pool_size and replay_capacity must be > 0",
            ));
        }
        if self.walk_steps == 0 || self.long_walk_factor == 0 {
            return Err(StartError::InvalidConfig(
                "walk_steps and long_walk_factor must be > 0",
            ));
        }
        if self.walk_steps.checked_mul(self.long_walk_factor).is_none() {
            return Err(StartError::InvalidConfig(
                "walk_steps · long_walk_factor overflows",
            ));
        }
        Ok(())
    }
}

/// One start of a round and the training episodes begun from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// The start state (generator slice).
    pub start: Vec<f32>,
    /// Episodes from it that reached the goal.
    pub successes: u32,
    /// Episodes begun from it.
    pub trials: u32,
}

impl Probe {
    fn new(start: Vec<f32>) -> Self {
        Self {
            start,
            successes: 0,
            trials: 0,
        }
    }

    /// `successes / trials`, `None` before the first episode.
    pub fn success_rate(&self) -> Option<f64> {
        (self.trials > 0).then(|| f64::from(self.successes) / f64::from(self.trials))
    }
}

/// Where a round's walks began.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seeds {
    /// The previous round's good starts (the usual case).
    Good,
    /// No start was good, most were too hard: a uniform draw from the replay.
    Replay,
    /// No start was good, most were too easy: the previous round's starts, with walks
    /// `long_walk_factor` times longer.
    LongerWalks,
    /// No start was good, most were too hard, the replay is empty: the seeds before.
    Kept,
}

/// A finished round as `result.json` holds it: its counts, without the probes themselves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoundSummary {
    /// 1 for the first round.
    pub round: usize,
    /// Episodes ended when the round closed.
    pub episode: u64,
    /// Random actions per walk that built this round.
    pub walk_steps: usize,
    /// Starts of the round.
    pub starts: usize,
    /// Starts with success rate in `[R_min, R_max]`.
    pub good: usize,
    /// Starts below `R_min`.
    pub too_hard: usize,
    /// Starts above `R_max`.
    pub too_easy: usize,
}

impl From<&RoundReport> for RoundSummary {
    fn from(r: &RoundReport) -> Self {
        Self {
            round: r.round,
            episode: r.episode,
            walk_steps: r.walk_steps,
            starts: r.probes.len(),
            good: r.good,
            too_hard: r.too_hard,
            too_easy: r.too_easy,
        }
    }
}

/// What one finished round saw and decided.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundReport {
    /// 1 for the first round.
    pub round: usize,
    /// Episodes ended (from the initial state included) when the round closed.
    pub episode: u64,
    /// Random actions per walk that built this round.
    pub walk_steps: usize,
    /// The round's starts and their outcomes.
    pub probes: Vec<Probe>,
    /// Starts with success rate in `[R_min, R_max]`.
    pub good: usize,
    /// Starts below `R_min`.
    pub too_hard: usize,
    /// Starts above `R_max`.
    pub too_easy: usize,
    /// Where the next round's walks begin.
    pub next_seeds: Seeds,
}

/// Reverse Curriculum Generation over a [`RandomWalk`] of the environment.
pub struct Rcg {
    config: RcgConfig,
    dim: usize,
    walker: Box<dyn RandomWalk + Send>,
    rng: Pcg64,
    /// Where the next round's walks begin (the goal at first).
    seeds: Vec<Vec<f32>>,
    /// Walk length of the next round.
    walk_steps: usize,
    /// Walk length that built the current round.
    round_walk_steps: usize,
    round: Vec<Probe>,
    /// The next probe handed out is `round[cursor % round.len()]`.
    cursor: usize,
    /// The probe the current episode started from (`None`: the initial state).
    pending: Option<usize>,
    replay: Reservoir,
    episodes: u64,
    rounds: Vec<RoundReport>,
}

impl std::fmt::Debug for Rcg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rcg")
            .field("config", &self.config)
            .field("dim", &self.dim)
            .field("seeds", &self.seeds.len())
            .field("round", &self.round.len())
            .field("replay", &self.replay.len())
            .field("episodes", &self.episodes)
            .field("rounds", &self.rounds.len())
            .finish()
    }
}

impl Rcg {
    /// RCG from `goal` (a generator-slice state in the goal region, e.g. the Maze's
    /// `layout.goal`), walking with `walker`. Builds the first round at once (walks from the
    /// goal). Errors: [`StartError::InvalidConfig`] for a bad setting or a goal `walker`
    /// refuses, [`StartError::DimensionMismatch`] / [`StartError::NonFiniteState`] for a bad
    /// goal, the walker's errors.
    pub fn new(
        goal: &[f32],
        walker: impl RandomWalk + Send + 'static,
        config: RcgConfig,
    ) -> Result<Self, StartError> {
        config.validate()?;
        let dim = walker.dim();
        if dim == 0 {
            return Err(StartError::InvalidConfig(
                "the walker's states must have components",
            ));
        }
        check_state(goal, dim)?;
        if !walker.is_valid(goal) {
            return Err(StartError::InvalidConfig(
                "the goal must be a valid state of the environment",
            ));
        }
        let mut rcg = Self {
            config,
            dim,
            walker: Box::new(walker),
            rng: Pcg64::seed_from_u64(config.seed),
            seeds: vec![goal.to_vec()],
            walk_steps: config.walk_steps,
            round_walk_steps: config.walk_steps,
            round: Vec::new(),
            cursor: 0,
            pending: None,
            replay: Reservoir::new(dim, config.replay_capacity),
            episodes: 0,
            rounds: Vec::new(),
        };
        rcg.build_round()?;
        Ok(rcg)
    }

    /// The settings.
    pub fn config(&self) -> &RcgConfig {
        &self.config
    }

    /// Where the next round's walks begin.
    pub fn seeds(&self) -> &[Vec<f32>] {
        &self.seeds
    }

    /// The current round's starts and their outcomes so far.
    pub fn round(&self) -> &[Probe] {
        &self.round
    }

    /// Every finished round.
    pub fn rounds(&self) -> &[RoundReport] {
        &self.rounds
    }

    /// The replay of good starts.
    pub fn replay(&self) -> impl Iterator<Item = &[f32]> {
        self.replay.iter()
    }

    /// Good starts in the replay.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    /// SampleNearby and the replay draw: the next round's starts.
    fn build_round(&mut self) -> Result<(), StartError> {
        let c = self.config;
        let mut pool = self.seeds.clone();
        let mut visited = Vec::new();
        // Every walk may be cut short (or refused entirely); the walk count bounds the loop.
        let mut walks = 0;
        while pool.len() < c.pool_size && walks < c.pool_size {
            let i = gene_core::rng::index(&mut self.rng, self.seeds.len());
            let from = &self.seeds[i];
            visited.clear();
            self.walker
                .walk(from, self.walk_steps, &mut self.rng, &mut visited)?;
            let (dim, walker) = (self.dim, &self.walker);
            pool.extend(
                visited
                    .drain(..)
                    .filter(|s| check_state(s, dim).is_ok() && walker.is_valid(s)),
            );
            walks += 1;
        }
        let mut round: Vec<Probe> = (0..c.new_starts)
            .map(|_| {
                let i = gene_core::rng::index(&mut self.rng, pool.len());
                Probe::new(pool[i].clone())
            })
            .collect();
        if self.replay.len() > 0 {
            for _ in 0..c.old_starts {
                let i = gene_core::rng::index(&mut self.rng, self.replay.len());
                round.push(Probe::new(self.replay.get(i).to_vec()));
            }
        }
        crate::nn::shuffle(&mut self.rng, &mut round);
        self.round = round;
        self.cursor = 0;
        self.pending = None;
        self.round_walk_steps = self.walk_steps;
        self.walk_steps = c.walk_steps;
        Ok(())
    }

    /// Select: label the round's starts, feed the replay, choose the next seeds, build the
    /// next round.
    fn close_round(&mut self) -> Result<(), StartError> {
        let c = self.config;
        let (mut good, mut too_hard, mut too_easy) = (Vec::new(), 0, 0);
        for probe in &self.round {
            let rate = probe.success_rate().unwrap_or(0.0);
            if rate < c.r_min {
                too_hard += 1;
            } else if rate > c.r_max {
                too_easy += 1;
            } else {
                good.push(probe.start.clone());
            }
        }
        for s in &good {
            self.replay.push(s, &mut self.rng);
        }
        let n_good = good.len();
        let next_seeds = if !good.is_empty() {
            self.seeds = good;
            Seeds::Good
        } else if too_hard > too_easy {
            if self.replay.len() > 0 {
                self.seeds = (0..c.new_starts)
                    .map(|_| {
                        let i = gene_core::rng::index(&mut self.rng, self.replay.len());
                        self.replay.get(i).to_vec()
                    })
                    .collect();
                Seeds::Replay
            } else {
                Seeds::Kept
            }
        } else {
            self.seeds = self.round.iter().map(|p| p.start.clone()).collect();
            self.walk_steps = c.walk_steps * c.long_walk_factor;
            Seeds::LongerWalks
        };
        self.rounds.push(RoundReport {
            round: self.rounds.len() + 1,
            episode: self.episodes,
            walk_steps: self.round_walk_steps,
            probes: std::mem::take(&mut self.round),
            good: n_good,
            too_hard,
            too_easy,
            next_seeds,
        });
        self.build_round()
    }
}

impl StartStrategy for Rcg {
    fn name(&self) -> &'static str {
        "rcg"
    }

    /// One line per round: walk length, starts kept as good, too hard, too easy.
    fn report(&self) -> super::MethodReport {
        super::MethodReport::Rcg(self.rounds.iter().map(RoundSummary::from).collect())
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim)
    }

    /// Counts the outcome for the start of the last [`Rcg::next_start`] (nothing for an episode
    /// from the initial state); when every start of the round has its episodes, closes the
    /// round and builds the next one (walks included: the walker's errors surface here).
    fn end_episode(&mut self, success: bool) -> Result<(), StartError> {
        self.episodes += 1;
        let Some(i) = self.pending.take() else {
            return Ok(());
        };
        let probe = &mut self.round[i];
        probe.trials = probe.trials.saturating_add(1);
        probe.successes = probe.successes.saturating_add(u32::from(success));
        let needed = self.config.rollouts_per_start as u32;
        if self.round.iter().all(|p| p.trials >= needed) {
            self.close_round()?;
        }
        Ok(())
    }

    /// With probability `p` the next of the round's starts (in turn), else the initial state.
    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if gene_core::rng::unit_f64(rng) >= self.config.p || self.round.is_empty() {
            self.pending = None;
            return Start::Initial;
        }
        let i = self.cursor % self.round.len();
        self.cursor += 1;
        self.pending = Some(i);
        Start::Generated(self.round[i].start.clone())
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::env::StartStates;
    use crate::env::coop_nav::{CoopNav, CoopNavConfig};
    use crate::env::maze::Maze;

    /// Every walk a walker was asked for: `(from, steps)`.
    type WalkLog = Arc<Mutex<Vec<(Vec<f32>, usize)>>>;

    /// A walker that logs its walks and passes them on.
    struct Logged<W> {
        inner: W,
        log: WalkLog,
    }

    impl<W: RandomWalk> RandomWalk for Logged<W> {
        fn dim(&self) -> usize {
            self.inner.dim()
        }
        fn is_valid(&self, state: &[f32]) -> bool {
            self.inner.is_valid(state)
        }
        fn walk(
            &mut self,
            from: &[f32],
            steps: usize,
            rng: &mut dyn RngCore,
            visited: &mut Vec<Vec<f32>>,
        ) -> Result<(), StartError> {
            self.log.lock().unwrap().push((from.to_vec(), steps));
            self.inner.walk(from, steps, rng, visited)
        }
    }

    fn logged<W: RandomWalk>(inner: W) -> (Logged<W>, WalkLog) {
        let log = WalkLog::default();
        let w = Logged {
            inner,
            log: log.clone(),
        };
        (w, log)
    }

    /// A walk on the segment `[0, 1]`: steps uniform in `[-0.02, 0.02]`, clamped.
    struct Line;

    impl RandomWalk for Line {
        fn dim(&self) -> usize {
            1
        }
        fn is_valid(&self, state: &[f32]) -> bool {
            (0.0..=1.0).contains(&state[0])
        }
        fn walk(
            &mut self,
            from: &[f32],
            steps: usize,
            rng: &mut dyn RngCore,
            visited: &mut Vec<Vec<f32>>,
        ) -> Result<(), StartError> {
            let mut x = from[0];
            for _ in 0..steps {
                x = (x + gene_core::rng::uniform_f32(rng, -0.02, 0.02)).clamp(0.0, 1.0);
                visited.push(vec![x]);
            }
            Ok(())
        }
    }

    fn maze_rcg(config: RcgConfig) -> (Rcg, WalkLog, [f32; 2]) {
        let maze = Maze::default();
        let goal = maze.config().layout.goal;
        let (walker, log) = logged(EnvWalk::new(Box::new(maze)));
        (Rcg::new(&goal, walker, config).unwrap(), log, goal)
    }

    fn generated(start: Start) -> Vec<f32> {
        match start {
            Start::Generated(s) => s,
            Start::Initial => panic!("p = 1: every start is generated"),
        }
    }

    fn sorted(mut v: Vec<Vec<f32>>) -> Vec<Vec<f32>> {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    }

    #[test]
    fn keeps_only_starts_whose_success_rate_lies_in_r_min_r_max() {
        // Ten rollouts per start; each start gets 0, 1, 5, 9 or 10 successes by a hash of its
        // bits: rates 0.1 and 0.9 are on the closed interval's edges and kept, 0 and 1 dropped.
        let config = RcgConfig {
            p: 1.0,
            rollouts_per_start: 10,
            new_starts: 40,
            ..RcgConfig::default()
        };
        let (walker, log) = logged(Line);
        let mut rcg = Rcg::new(&[0.0], walker, config).unwrap();
        let successes = |s: &[f32]| [0, 1, 5, 9, 10][(s[0].to_bits() as usize / 7) % 5];
        let n = rcg.round().len();
        assert_eq!(n, 40, "no replay yet: new starts only");
        let mut rng = Pcg64::seed_from_u64(1);
        // The round's starts come in turn, so episode e is pass e / n over them.
        for e in 0..n * 10 {
            let s = generated(rcg.next_start(&mut rng));
            rcg.end_episode(e / n < successes(&s)).unwrap();
        }
        assert_eq!(rcg.rounds().len(), 1);
        let report = &rcg.rounds()[0];
        let (mut want_good, mut dropped) = (Vec::new(), 0);
        for p in &report.probes {
            assert_eq!(p.trials, 10);
            assert_eq!(p.successes as usize, successes(&p.start));
            if (1..=9).contains(&p.successes) {
                want_good.push(p.start.clone());
            } else {
                dropped += 1;
            }
        }
        assert!(!want_good.is_empty() && dropped > 0, "both kinds occur");
        assert_eq!(report.good, want_good.len());
        assert_eq!(report.good + report.too_hard + report.too_easy, n);
        assert_eq!(report.next_seeds, Seeds::Good);
        let want_good = sorted(want_good);
        assert_eq!(sorted(rcg.seeds().to_vec()), want_good, "good starts seed");
        let replay: Vec<Vec<f32>> = rcg.replay().map(<[f32]>::to_vec).collect();
        assert_eq!(sorted(replay), want_good, "only good starts are replayed");
        // The next round walks from good starts and mixes in old ones.
        let log = log.lock().unwrap();
        let second: Vec<_> = log.iter().filter(|(from, _)| from != &[0.0]).collect();
        assert!(!second.is_empty());
        assert!(second.iter().all(|(from, _)| want_good.contains(from)));
        assert_eq!(rcg.round().len(), 40 + 10);
    }

    #[test]
    fn walks_begin_at_the_goal_and_the_first_starts_lie_within_a_walk_of_it() {
        let config = RcgConfig {
            p: 1.0,
            ..RcgConfig::default()
        };
        let (rcg, log, goal) = maze_rcg(config);
        let log = log.lock().unwrap();
        assert!(log.len() >= 20, "1,000 states need about 20 walks of 50");
        assert!(
            log.iter()
                .all(|(from, steps)| from == &goal && *steps == 50)
        );
        // A walk of 50 moves of at most 0.05 per axis stays within 2.5 of the goal per axis; it
        // actually spreads out but stays near, and some starts have left the goal disc.
        let dist = |s: &[f32]| ((s[0] - goal[0]).powi(2) + (s[1] - goal[1]).powi(2)).sqrt();
        assert!(rcg.round().iter().all(|p| dist(&p.start) < 0.5));
        assert!(rcg.round().iter().any(|p| dist(&p.start) > 0.1));
    }

    /// Runs `episodes` episodes where a start succeeds when a coin says so, with probability
    /// `skill(distance to the goal, episode)`; returns every start handed out.
    fn drive(
        rcg: &mut Rcg,
        goal: [f32; 2],
        episodes: usize,
        mut skill: impl FnMut(f32, usize) -> f64,
        seed: u64,
    ) -> Vec<Start> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut coins = Pcg64::seed_from_u64(seed + 1000);
        let mut out = Vec::new();
        for e in 0..episodes {
            let start = rcg.next_start(&mut rng);
            let success = match &start {
                Start::Generated(s) => {
                    let d = ((s[0] - goal[0]).powi(2) + (s[1] - goal[1]).powi(2)).sqrt();
                    gene_core::rng::unit_f64(&mut coins) < skill(d, e)
                }
                Start::Initial => false,
            };
            rcg.observe(&goal).unwrap();
            rcg.end_episode(success).unwrap();
            out.push(start);
        }
        out
    }

    #[test]
    fn every_start_is_valid_for_the_env_and_the_curriculum_moves_away_from_the_goal() {
        // An agent whose skill spreads with training: it always succeeds well inside a radius
        // that grows, half the time at it, never well beyond it. Too easy starts are dropped,
        // so good ones are found ever farther out.
        let (mut rcg, _, goal) = maze_rcg(RcgConfig {
            p: 1.0,
            ..RcgConfig::default()
        });
        let skill = |d: f32, e: usize| {
            let radius = 0.05 + e as f32 * 2e-4;
            f64::from(((radius - d) / 0.2 + 0.5).clamp(0.0, 1.0))
        };
        let starts = drive(&mut rcg, goal, 3000, skill, 3);
        let maze = Maze::default();
        for s in &starts {
            let s = generated(s.clone());
            assert!(maze.is_valid_generator_state(&s), "{s:?} is invalid");
        }
        let mean_dist = |r: &RoundReport| {
            let d = |s: &[f32]| ((s[0] - goal[0]).powi(2) + (s[1] - goal[1]).powi(2)).sqrt();
            r.probes.iter().map(|p| d(&p.start)).sum::<f32>() / r.probes.len() as f32
        };
        let rounds = rcg.rounds();
        assert!(rounds.len() >= 25, "{} rounds", rounds.len());
        let early = rounds[..5].iter().map(mean_dist).sum::<f32>() / 5.0;
        let late = rounds[rounds.len() - 5..]
            .iter()
            .map(mean_dist)
            .sum::<f32>()
            / 5.0;
        // Seen: about 0.11 over the first five rounds, 0.49 over the last five (of 33).
        assert!(late > early + 0.25, "early {early}, late {late}");
        // The multi-agent walker yields valid joint positions too.
        let config = CoopNavConfig::default();
        let env = CoopNav::new(config.clone()).unwrap();
        let goal: Vec<f32> = env.generator_state();
        let mut rcg = Rcg::new(
            &goal,
            ParallelEnvWalk::new(Box::new(CoopNav::new(config).unwrap())),
            RcgConfig {
                pool_size: 200,
                ..RcgConfig::default()
            },
        )
        .unwrap();
        assert!(
            rcg.round()
                .iter()
                .all(|p| env.is_valid_generator_state(&p.start))
        );
        let mut rng = Pcg64::seed_from_u64(0);
        for _ in 0..20 {
            if let Start::Generated(s) = rcg.next_start(&mut rng) {
                assert_eq!(s.len(), 6);
                assert!(env.is_valid_generator_state(&s));
            }
        }
    }

    #[test]
    fn same_seed_gives_the_same_starts_bit_for_bit() {
        let run = |seed: u64| {
            let (mut rcg, _, goal) = maze_rcg(RcgConfig {
                seed,
                ..RcgConfig::default()
            });
            let starts = drive(
                &mut rcg,
                goal,
                600,
                |d, _| if d < 0.15 { 0.5 } else { 0.0 },
                7,
            );
            let bits: Vec<u32> = starts
                .iter()
                .flat_map(|s| match s {
                    Start::Generated(s) => s.iter().map(|v| v.to_bits()).collect(),
                    Start::Initial => vec![u32::MAX],
                })
                .collect();
            (bits, rcg.rounds().len())
        };
        let (a, rounds) = run(5);
        assert!(rounds >= 4, "several rounds closed: {rounds}");
        assert_eq!(a, run(5).0);
        assert_ne!(a, run(6).0);
    }

    #[test]
    fn episodes_from_the_initial_state_are_counted_but_label_no_start() {
        let (mut rcg, _, goal) = maze_rcg(RcgConfig {
            p: 0.5,
            ..RcgConfig::default()
        });
        let n = rcg.round().len();
        let starts = drive(&mut rcg, goal, 400, |_, _| 1.0, 2);
        let initial = starts.iter().filter(|s| **s == Start::Initial).count();
        assert!((150..250).contains(&initial), "{initial} of 400");
        // The first round closed after exactly 3 episodes from each of its starts.
        let first = &rcg.rounds()[0];
        assert!(first.probes.iter().all(|p| p.trials == 3));
        let generated_before = starts[..first.episode as usize]
            .iter()
            .filter(|s| **s != Start::Initial)
            .count();
        assert_eq!(generated_before, 3 * n);
    }

    #[test]
    fn with_no_good_start_seeds_are_kept_then_drawn_from_the_replay_or_walks_lengthen() {
        let config = RcgConfig {
            p: 1.0,
            rollouts_per_start: 2,
            new_starts: 5,
            old_starts: 3,
            pool_size: 100,
            ..RcgConfig::default()
        };
        let (walker, log) = logged(Line);
        let mut rcg = Rcg::new(&[0.0], walker, config).unwrap();
        let mut rng = Pcg64::seed_from_u64(4);
        let mut play = |rcg: &mut Rcg, outcome: &dyn Fn(usize) -> bool| {
            let n = rcg.round().len();
            for e in 0..2 * n {
                rcg.next_start(&mut rng);
                rcg.end_episode(outcome(e / n)).unwrap();
            }
        };
        let walks_from_goal = |log: &WalkLog| {
            let log = log.lock().unwrap();
            log.iter().filter(|(from, _)| from == &[0.0]).count()
        };
        // Round 1: every start fails, nothing replayed: the walks begin at the goal again.
        let before = walks_from_goal(&log);
        play(&mut rcg, &|_| false);
        assert_eq!(rcg.rounds()[0].next_seeds, Seeds::Kept);
        assert_eq!(rcg.seeds(), &[vec![0.0]]);
        assert!(walks_from_goal(&log) > before);
        // Round 2: one success in two for every start: all good, all replayed.
        play(&mut rcg, &|pass| pass == 0);
        assert_eq!(rcg.rounds()[1].next_seeds, Seeds::Good);
        assert_eq!(rcg.replay_len(), 5);
        let replayed: Vec<Vec<f32>> = rcg.replay().map(<[f32]>::to_vec).collect();
        // Round 3: all fail again, now with a replay: seeds are drawn from it.
        assert_eq!(rcg.round().len(), 5 + 3);
        play(&mut rcg, &|_| false);
        assert_eq!(rcg.rounds()[2].next_seeds, Seeds::Replay);
        assert!(rcg.seeds().iter().all(|s| replayed.contains(s)));
        // Round 4: all succeed: the next walks are ten times longer, then back to normal.
        play(&mut rcg, &|_| true);
        assert_eq!(rcg.rounds()[3].next_seeds, Seeds::LongerWalks);
        let log_len = log.lock().unwrap().len();
        let steps: Vec<usize> = log.lock().unwrap().iter().map(|(_, s)| *s).collect();
        assert_eq!(steps[log_len - 1], 500);
        play(&mut rcg, &|pass| pass == 0);
        assert_eq!(rcg.rounds()[4].walk_steps, 500);
        assert_eq!(log.lock().unwrap().last().unwrap().1, 50);
    }

    #[test]
    fn bad_settings_goals_and_states_are_typed_errors() {
        let maze = || EnvWalk::new(Box::new(Maze::default()));
        let ok = RcgConfig::default();
        for bad in [
            RcgConfig { p: 1.5, ..ok },
            RcgConfig { r_min: 0.95, ..ok },
            RcgConfig {
                r_max: f64::NAN,
                ..ok
            },
            RcgConfig {
                rollouts_per_start: 0,
                ..ok
            },
            RcgConfig {
                new_starts: 0,
                ..ok
            },
            RcgConfig {
                walk_steps: 0,
                ..ok
            },
            RcgConfig { pool_size: 0, ..ok },
            RcgConfig {
                long_walk_factor: usize::MAX,
                ..ok
            },
        ] {
            assert!(
                matches!(
                    Rcg::new(&Maze::default().config().layout.goal, maze(), bad),
                    Err(StartError::InvalidConfig(_))
                ),
                "{bad:?}"
            );
        }
        assert!(matches!(
            Rcg::new(&[0.05], maze(), ok),
            Err(StartError::DimensionMismatch {
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            Rcg::new(&[0.05, f32::NAN], maze(), ok),
            Err(StartError::NonFiniteState { index: 1 })
        ));
        // Inside the default maze's first wall.
        assert!(matches!(
            Rcg::new(&[0.5, 0.7], maze(), ok),
            Err(StartError::InvalidConfig(_))
        ));
        let mut rcg = Rcg::new(&Maze::default().config().layout.goal, maze(), ok).unwrap();
        assert!(rcg.observe(&[f32::INFINITY, 0.0]).is_err());
        assert!(rcg.observe(&[0.1, 0.2, 0.3]).is_err());
        assert!(rcg.observe(&[0.1, 0.2]).is_ok());
        assert_eq!(rcg.name(), "rcg");
    }
}
