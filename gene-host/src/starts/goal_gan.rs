//! Baseline **Goal GAN** (Florensa, Held, Geng & Abbeel, "Automatic Goal Generation for
//! Reinforcement Learning Agents", ICML 2018): a GAN proposes goals of intermediate difficulty
//! for a goal-conditioned policy. The GENE paper compares it with GENE on Maze Ant (appendix:
//! `R_min` 0.1, `R_max` 0.9, generator 128-128 fed 4-D unit Gaussian noise, discriminator
//! 256-256, learning rate 1e-4; "the training set of Goal GAN is uniformly sampled from the goal
//! space and we evaluate the performance on the target goal").
//!
//! Goals, not starts: the env is wrapped in [`crate::env::goal_conditioned::GoalConditioned`],
//! whose generator slice is the goal, so a [`Start::Generated`] here is a goal for an episode
//! from the initial state, and [`Start::Initial`] is the target goal.
//!
//! The loop (Florensa's Algorithm 1), one *iteration* at a time:
//! 1. `goals_per_iteration` goals: a share `old_goal_share` drawn uniformly from the goals of
//!    earlier iterations (Florensa's replay against forgetting, a third by default), the rest
//!    `G(z)`, `z ~ N(0, I_4)`;
//! 2. each goal is the goal of `episodes_per_goal` training episodes (interleaved), on the
//!    episodes that take a generated start (probability `p`, as for every start method here);
//! 3. a goal is labelled *good* (`y = 1`) when its success rate over those episodes lies in
//!    `[R_min, R_max]`;
//! 4. `gan_steps` LSGAN steps on the labelled goals (Florensa's goal GAN loss, `a = −1`,
//!    `b = 1`, `c = 0`):
//!    `L_D = E_g[y (D(g) − b)² + (1 − y)(D(g) − a)²] + E_z[(D(G(z)) − a)²]`,
//!    `L_G = E_z[(D(G(z)) − c)²]`, each an Adam step on a minibatch of `gan_batch` goals drawn
//!    with replacement and as many noise vectors.
//!
//! Before the first iteration the GAN is trained for `pretrain_steps` on `pretrain_goals` goals
//! drawn uniformly from the valid part of the goal space, all labelled good (the GENE paper's
//! "training set uniformly sampled from the goal space"; Florensa pretrain on goals reached by
//! random actions).
//!
//! Our choices, where neither paper says: both networks work in the goal box mapped to
//! `[−1, 1]` (the generator ends in tanh, so its goals always lie in the box), ReLU hidden
//! layers, Adam with β = (0.5, 0.999) (the usual GAN setting), 10 goals × 3 episodes per
//! iteration (Florensa use many more goals per iteration, at budgets of millions of steps),
//! 100 GAN steps per iteration, 1000 pretraining steps.

use nalgebra::DMatrix;
use rand_core::{RngCore, SeedableRng};

use super::{Reservoir, Start, StartError, StartStrategy, Uniform, check_state};
use crate::nn::{Activation, Adam, AdamConfig, Init, Mlp, Workspace, fill_standard_normal};

/// Goal GAN settings. Defaults: the GENE paper's appendix (networks, noise, rates, learning
/// rate), Florensa et al. (LSGAN labels, old-goal replay), ours otherwise (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct GoalGanConfig {
    /// Noise components fed to the generator (default 4).
    pub noise_dim: usize,
    /// Hidden layers of the generator, ReLU (default 128-128).
    pub generator_hidden: Vec<usize>,
    /// Hidden layers of the discriminator, ReLU (default 256-256).
    pub discriminator_hidden: Vec<usize>,
    /// Adam step size of both networks (default 1e-4).
    pub learning_rate: f64,
    /// A goal is good when its success rate is at least this (default 0.1).
    pub r_min: f64,
    /// ... and at most this (default 0.9).
    pub r_max: f64,
    /// Goals per iteration (default 10).
    pub goals_per_iteration: usize,
    /// Training episodes per goal, whose successes give its rate (default 3).
    pub episodes_per_goal: usize,
    /// Share of an iteration's goals drawn from earlier iterations' goals (default 1/3).
    pub old_goal_share: f64,
    /// Earlier goals kept (a uniform reservoir; default 1000).
    pub old_goal_capacity: usize,
    /// LSGAN steps after each iteration (default 100).
    pub gan_steps: usize,
    /// Goals (and noise vectors) per LSGAN step (default 64).
    pub gan_batch: usize,
    /// Uniform valid goals of the pretraining set (default 500).
    pub pretrain_goals: usize,
    /// LSGAN steps of pretraining (default 1000).
    pub pretrain_steps: usize,
    /// Probability that an episode takes a generated goal (else the target goal).
    pub p: f64,
    /// Seed of the networks, the noise and the replay.
    pub seed: u64,
}

impl Default for GoalGanConfig {
    fn default() -> Self {
        Self {
            noise_dim: 4,
            generator_hidden: vec![128, 128],
            discriminator_hidden: vec![256, 256],
            learning_rate: 1e-4,
            r_min: 0.1,
            r_max: 0.9,
            goals_per_iteration: 10,
            episodes_per_goal: 3,
            old_goal_share: 1.0 / 3.0,
            old_goal_capacity: 1000,
            gan_steps: 100,
            gan_batch: 64,
            pretrain_goals: 500,
            pretrain_steps: 1000,
            p: 0.8,
            seed: 0,
        }
    }
}

impl GoalGanConfig {
    fn validate(&self) -> Result<(), StartError> {
        let bad = StartError::InvalidConfig;
        if self.noise_dim == 0
            || self.generator_hidden.contains(&0)
            || self.discriminator_hidden.contains(&0)
        {
            return Err(bad("noise_dim and hidden sizes must be > 0"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(bad("learning_rate must be > 0"));
        }
        if !(0.0 <= self.r_min && self.r_min <= self.r_max && self.r_max <= 1.0) {
            return Err(bad("0 <= r_min <= r_max <= 1"));
        }
        if self.goals_per_iteration == 0
            || self.episodes_per_goal == 0
            || self.gan_batch == 0
            || self.old_goal_capacity == 0
        {
            return Err(bad(
                "goals_per_iteration, episodes_per_goal, gan_batch and old_goal_capacity must be > 0",
            ));
        }
        if !(0.0..=1.0).contains(&self.old_goal_share) {
            return Err(bad("old_goal_share must be in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.p) {
            return Err(bad("p must be in [0, 1]"));
        }
        Ok(())
    }
}

/// LSGAN targets (Florensa et al.): good goals → `b`, bad and generated goals → `a`; the
/// generator pushes its goals to `c`.
const LS_A: f32 = -1.0;
const LS_B: f32 = 1.0;
const LS_C: f32 = 0.0;

/// One goal of the current iteration and its record.
#[derive(Debug, Clone, PartialEq)]
struct Trial {
    /// In `[−1, 1]` box coordinates.
    t: Vec<f32>,
    episodes: usize,
    successes: usize,
}

/// What one iteration found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IterationReport {
    /// 1-based iteration.
    pub iteration: usize,
    /// Episodes ended (target-goal ones included) when it closed.
    pub episode: u64,
    /// Goals labelled good (success rate in `[r_min, r_max]`).
    pub good: usize,
    /// Goals that were always reached.
    pub mastered: usize,
    /// Goals of the iteration.
    pub goals: usize,
    /// Discriminator loss of the last LSGAN step.
    pub discriminator_loss: f64,
    /// Generator loss of the last LSGAN step.
    pub generator_loss: f64,
}

/// Goal GAN: a generator of goals of intermediate difficulty and its discriminator.
pub struct GoalGan {
    config: GoalGanConfig,
    center: Vec<f32>,
    half: Vec<f32>,
    generator: Mlp<f32>,
    discriminator: Mlp<f32>,
    adam_g: Adam<f32>,
    adam_d: Adam<f32>,
    ws_g: Workspace<f32>,
    ws_d: Workspace<f32>,
    grad_g: Vec<f32>,
    grad_d: Vec<f32>,
    rng: rand_pcg::Pcg64,
    trials: Vec<Trial>,
    /// Episodes of the iteration handed out so far.
    slot: usize,
    /// The trial of the running episode, until the episode shows it got that goal.
    running: Option<usize>,
    /// Whether the running episode's first observed state was checked.
    checked: bool,
    /// Episodes ended so far.
    episodes: u64,
    old: Reservoir,
    reports: Vec<IterationReport>,
}

impl std::fmt::Debug for GoalGan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GoalGan")
            .field("config", &self.config)
            .field("iterations", &self.reports.len())
            .finish()
    }
}

impl GoalGan {
    /// Goal GAN over the goal box `[low, high]`; `valid` picks the pretraining set's goals
    /// (uniform draws it accepts). Builds and pretrains the GAN.
    pub fn new(
        low: Vec<f32>,
        high: Vec<f32>,
        config: GoalGanConfig,
        valid: impl FnMut(&[f32]) -> bool + Send + 'static,
    ) -> Result<Self, StartError> {
        config.validate()?;
        let dim = low.len();
        let mut uniform = Uniform::new(low.clone(), high.clone(), 1.0, 10_000, valid)?;
        if low.iter().zip(&high).any(|(l, h)| l >= h) {
            return Err(StartError::InvalidConfig(
                "the goal box must have low < high",
            ));
        }
        let mut rng = rand_pcg::Pcg64::seed_from_u64(config.seed);
        let net = |input: usize,
                   hidden: &[usize],
                   output: usize,
                   last: Activation,
                   rng: &mut rand_pcg::Pcg64| {
            let mut sizes = vec![input];
            sizes.extend_from_slice(hidden);
            sizes.push(output);
            let mut acts = vec![Activation::Relu; hidden.len()];
            acts.push(last);
            Mlp::<f32>::new(&sizes, &acts, Init::Auto, rng)
        };
        let generator = net(
            config.noise_dim,
            &config.generator_hidden,
            dim,
            Activation::Tanh,
            &mut rng,
        )?;
        let discriminator = net(
            dim,
            &config.discriminator_hidden,
            1,
            Activation::Identity,
            &mut rng,
        )?;
        let adam = AdamConfig {
            learning_rate: config.learning_rate,
            beta1: 0.5,
            ..AdamConfig::default()
        };
        let center: Vec<f32> = low.iter().zip(&high).map(|(l, h)| 0.5 * (l + h)).collect();
        let half: Vec<f32> = low.iter().zip(&high).map(|(l, h)| 0.5 * (h - l)).collect();
        let mut gan = Self {
            adam_g: Adam::new(generator.num_params(), adam)?,
            adam_d: Adam::new(discriminator.num_params(), adam)?,
            grad_g: vec![0.0; generator.num_params()],
            grad_d: vec![0.0; discriminator.num_params()],
            ws_g: Workspace::new(),
            ws_d: Workspace::new(),
            generator,
            discriminator,
            trials: Vec::new(),
            slot: 0,
            running: None,
            checked: false,
            episodes: 0,
            old: Reservoir::new(dim, config.old_goal_capacity),
            reports: Vec::new(),
            center,
            half,
            rng,
            config,
        };
        let mut pretrain = Vec::new();
        for _ in 0..gan.config.pretrain_goals {
            if let Start::Generated(g) = uniform.next_start(&mut gan.rng) {
                pretrain.push(gan.box_from_goal(&g));
            }
        }
        if gan.config.pretrain_goals > 0 && pretrain.is_empty() {
            return Err(StartError::InvalidConfig(
                "no valid goal found in the goal box for pretraining",
            ));
        }
        if !pretrain.is_empty() {
            let steps = gan.config.pretrain_steps;
            gan.train_box(&pretrain, &vec![true; pretrain.len()], steps)?;
        }
        gan.new_iteration()?;
        Ok(gan)
    }

    /// The settings.
    pub fn config(&self) -> &GoalGanConfig {
        &self.config
    }

    /// One report per finished iteration.
    pub fn reports(&self) -> &[IterationReport] {
        &self.reports
    }

    /// `n` goals from the generator, in goal coordinates.
    pub fn sample_goals(&mut self, n: usize) -> Result<Vec<Vec<f32>>, StartError> {
        let t = self.generate(n)?;
        Ok(t.chunks_exact(self.dim())
            .map(|t| self.goal_from_box(t))
            .collect())
    }

    /// The discriminator's score of a goal (near `b` = 1: good, near `a` = −1: bad or fake).
    pub fn score(&mut self, goal: &[f32]) -> Result<f32, StartError> {
        check_state(goal, self.dim())?;
        let t = self.box_from_goal(goal);
        let out = self
            .discriminator
            .forward(&DMatrix::from_column_slice(t.len(), 1, &t), &mut self.ws_d)?;
        Ok(out[0])
    }

    /// Whether a success rate makes a goal good: `r_min ≤ rate ≤ r_max`.
    pub fn is_good(&self, rate: f64) -> bool {
        (self.config.r_min..=self.config.r_max).contains(&rate)
    }

    /// Trains the GAN for `steps` LSGAN steps on `goals` (goal coordinates) with labels
    /// `good`; returns the last step's discriminator and generator losses.
    pub fn train(
        &mut self,
        goals: &[Vec<f32>],
        good: &[bool],
        steps: usize,
    ) -> Result<(f64, f64), StartError> {
        if goals.len() != good.len() || goals.is_empty() {
            return Err(StartError::InvalidConfig(
                "train needs as many labels as goals, and at least one goal",
            ));
        }
        for g in goals {
            check_state(g, self.dim())?;
        }
        let t: Vec<Vec<f32>> = goals.iter().map(|g| self.box_from_goal(g)).collect();
        self.train_box(&t, good, steps)
    }

    /// `steps` LSGAN steps on non-empty labelled goals in box coordinates; the last step's
    /// losses (0 for no steps).
    fn train_box(
        &mut self,
        t: &[Vec<f32>],
        good: &[bool],
        steps: usize,
    ) -> Result<(f64, f64), StartError> {
        let mut losses = (0.0, 0.0);
        for _ in 0..steps {
            losses = self.gan_step(t, good)?;
        }
        Ok(losses)
    }

    fn dim(&self) -> usize {
        self.center.len()
    }

    fn box_from_goal(&self, g: &[f32]) -> Vec<f32> {
        g.iter()
            .zip(self.center.iter().zip(&self.half))
            .map(|(g, (c, h))| (g - c) / h)
            .collect()
    }

    fn goal_from_box(&self, t: &[f32]) -> Vec<f32> {
        t.iter()
            .zip(self.center.iter().zip(&self.half))
            .map(|(t, (c, h))| (c + h * t).clamp(c - h, c + h))
            .collect()
    }

    /// `n` generator outputs in box coordinates, one after another.
    fn generate(&mut self, n: usize) -> Result<Vec<f32>, StartError> {
        let mut z = vec![0.0f32; self.config.noise_dim * n];
        fill_standard_normal(&mut self.rng, &mut z);
        let z = DMatrix::from_column_slice(self.config.noise_dim, n, &z);
        Ok(self
            .generator
            .forward(&z, &mut self.ws_g)?
            .iter()
            .copied()
            .collect())
    }

    /// One discriminator step and one generator step; returns their losses.
    fn gan_step(&mut self, t: &[Vec<f32>], good: &[bool]) -> Result<(f64, f64), StartError> {
        let (d, m) = (self.dim(), self.config.gan_batch);
        // Discriminator: m labelled goals (drawn with replacement), then m generated ones.
        let mut x = Vec::with_capacity(2 * m * d);
        let mut target = Vec::with_capacity(2 * m);
        for _ in 0..m {
            let i = crate::nn::uniform_index(&mut self.rng, t.len());
            x.extend_from_slice(&t[i]);
            target.push(if good[i] { LS_B } else { LS_A });
        }
        x.extend(self.generate(m)?);
        target.resize(2 * m, LS_A);
        let out = self
            .discriminator
            .forward(&DMatrix::from_column_slice(d, 2 * m, &x), &mut self.ws_d)?;
        let mut loss_d = 0.0f64;
        let d_out: Vec<f32> = out
            .iter()
            .zip(&target)
            .map(|(o, y)| {
                loss_d += f64::from((o - y) * (o - y)) / m as f64;
                2.0 * (o - y) / m as f32
            })
            .collect();
        self.discriminator.backward(
            &mut self.ws_d,
            &DMatrix::from_column_slice(1, 2 * m, &d_out),
            &mut self.grad_d,
        )?;
        self.adam_d
            .step(self.discriminator.params_mut(), &self.grad_d)?;
        // Generator: L_G = mean (D(G(z)) − c)², through the discriminator to its input.
        let fake = self.generate(m)?;
        let out = self
            .discriminator
            .forward(&DMatrix::from_column_slice(d, m, &fake), &mut self.ws_d)?;
        let mut loss_g = 0.0f64;
        let d_out: Vec<f32> = out
            .iter()
            .map(|o| {
                loss_g += f64::from((o - LS_C) * (o - LS_C)) / m as f64;
                2.0 * (o - LS_C) / m as f32
            })
            .collect();
        let d_fake = self
            .discriminator
            .input_grad(
                &mut self.ws_d,
                &DMatrix::from_column_slice(1, m, &d_out),
                &mut self.grad_d,
            )?
            .into_owned();
        // The generator's workspace still holds the forward pass that made `fake`.
        self.generator
            .backward(&mut self.ws_g, &d_fake, &mut self.grad_g)?;
        self.adam_g
            .step(self.generator.params_mut(), &self.grad_g)?;
        Ok((loss_d, loss_g))
    }

    /// Draws the goals of the next iteration.
    fn new_iteration(&mut self) -> Result<(), StartError> {
        let n = self.config.goals_per_iteration;
        let n_old = ((n as f64 * self.config.old_goal_share).round() as usize).min(self.old.len());
        let mut trials: Vec<Trial> = (0..n_old)
            .map(|_| {
                let i = crate::nn::uniform_index(&mut self.rng, self.old.len());
                self.old.get(i).to_vec()
            })
            .map(|t| Trial {
                t,
                episodes: 0,
                successes: 0,
            })
            .collect();
        let fresh = self.generate(n - n_old)?;
        trials.extend(fresh.chunks_exact(self.dim()).map(|t| Trial {
            t: t.to_vec(),
            episodes: 0,
            successes: 0,
        }));
        self.trials = trials;
        self.slot = 0;
        Ok(())
    }

    /// Labels the iteration's goals, trains the GAN on them, files them as old goals.
    fn finish_iteration(&mut self) -> Result<(), StartError> {
        let labels: Vec<bool> = self
            .trials
            .iter()
            .map(|tr| self.is_good(tr.successes as f64 / tr.episodes as f64))
            .collect();
        let t: Vec<Vec<f32>> = self.trials.iter().map(|tr| tr.t.clone()).collect();
        let losses = self.train_box(&t, &labels, self.config.gan_steps)?;
        for tr in &t {
            self.old.push(tr, &mut self.rng);
        }
        self.reports.push(IterationReport {
            iteration: self.reports.len() + 1,
            episode: self.episodes,
            good: labels.iter().filter(|&&g| g).count(),
            mastered: self
                .trials
                .iter()
                .filter(|tr| tr.successes == tr.episodes)
                .count(),
            goals: self.trials.len(),
            discriminator_loss: losses.0,
            generator_loss: losses.1,
        });
        self.new_iteration()
    }
}

impl StartStrategy for GoalGan {
    fn name(&self) -> &'static str {
        "goal-gan"
    }

    /// Checks the state; the first state of an episode that took a goal must show that goal
    /// (else the env refused it, and the episode does not count for it).
    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim())?;
        if let (Some(i), false) = (self.running, self.checked) {
            self.checked = true;
            if self.goal_from_box(&self.trials[i].t) != state {
                self.running = None;
                self.slot -= 1;
            }
        }
        Ok(())
    }

    fn end_episode(&mut self, success: bool) -> Result<(), StartError> {
        self.episodes += 1;
        let Some(i) = self.running.take() else {
            return Ok(());
        };
        let trial = &mut self.trials[i];
        trial.episodes += 1;
        trial.successes += usize::from(success);
        if self.slot == self.trials.len() * self.config.episodes_per_goal {
            self.finish_iteration()?;
        }
        Ok(())
    }

    /// One line per iteration: goals, good ones, always-reached ones, the last LSGAN losses.
    fn report(&self) -> super::MethodReport {
        super::MethodReport::GoalGan(self.reports.clone())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if self.running.is_some() {
            // The last episode never ended: its goal is handed out again.
            self.slot -= 1;
        }
        if gene_core::rng::unit_f64(rng) >= self.config.p {
            self.running = None;
            return Start::Initial;
        }
        let i = self.slot % self.trials.len();
        self.slot += 1;
        self.running = Some(i);
        self.checked = false;
        Start::Generated(self.goal_from_box(&self.trials[i].t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> GoalGanConfig {
        GoalGanConfig {
            generator_hidden: vec![32, 32],
            discriminator_hidden: vec![64, 64],
            learning_rate: 1e-3,
            pretrain_steps: 1000,
            pretrain_goals: 200,
            p: 1.0,
            seed,
            ..GoalGanConfig::default()
        }
    }

    #[test]
    fn goals_are_good_only_with_a_success_rate_in_r_min_r_max() {
        let gan = GoalGan::new(
            vec![0.0; 2],
            vec![1.0; 2],
            GoalGanConfig {
                pretrain_steps: 0,
                ..small(0)
            },
            |_| true,
        )
        .unwrap();
        for (rate, good) in [
            (0.0, false),
            (0.05, false),
            (0.1, true),
            (1.0 / 3.0, true),
            (0.9, true),
            (0.95, false),
            (1.0, false),
        ] {
            assert_eq!(gan.is_good(rate), good, "rate {rate}");
        }
    }

    #[test]
    fn pretraining_spreads_goals_over_the_valid_part_of_the_box() {
        // Valid goals: the left half of the field only.
        let mut gan = GoalGan::new(vec![0.0; 2], vec![1.0; 2], small(1), |g| g[0] < 0.5).unwrap();
        let goals = gan.sample_goals(1000).unwrap();
        assert!(
            goals
                .iter()
                .all(|g| g.iter().all(|v| (0.0..=1.0).contains(v)))
        );
        let left = goals.iter().filter(|g| g[0] < 0.5).count();
        assert!(left > 800, "{left} of 1000 in the valid half");
        // The valid half in 2 × 5 cells of 0.25 × 0.2: nearly all are visited.
        let mut cells = [0usize; 10];
        for g in goals.iter().filter(|g| g[0] < 0.5) {
            cells[(g[0] / 0.25) as usize * 5 + ((g[1] / 0.2) as usize).min(4)] += 1;
        }
        let covered = cells.iter().filter(|&&c| c >= 10).count();
        assert!(covered >= 8, "cells of the valid half: {cells:?}");
    }

    #[test]
    fn the_generator_moves_to_the_good_goals_and_away_from_the_bad_ones() {
        let mut gan = GoalGan::new(vec![0.0; 2], vec![1.0; 2], small(2), |_| true).unwrap();
        // Good goals in the corner square [0.7, 0.9]², bad ones everywhere else.
        let mut goals = Vec::new();
        let mut good = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                let g = vec![0.05 + 0.1 * i as f32, 0.05 + 0.1 * j as f32];
                good.push(g.iter().all(|v| (0.7..0.9).contains(v)));
                goals.push(g);
            }
        }
        let in_corner = |gan: &mut GoalGan| {
            let goals = gan.sample_goals(1000).unwrap();
            goals
                .iter()
                .filter(|g| g.iter().all(|v| (0.6..1.0).contains(v)))
                .count()
        };
        let before = in_corner(&mut gan);
        let (ld, lg) = gan.train(&goals, &good, 1500).unwrap();
        assert!(ld.is_finite() && lg.is_finite());
        let after = in_corner(&mut gan);
        let (good_score, bad_score) = (
            gan.score(&[0.8, 0.8]).unwrap(),
            gan.score(&[0.2, 0.2]).unwrap(),
        );
        eprintln!("{before} → {after}; D {good_score} vs {bad_score}");
        assert!(after > 3 * before && after > 400, "{before} → {after}");
        assert!(good_score > bad_score, "{good_score} vs {bad_score}");
    }

    /// Runs one iteration with each goal succeeding `rate(goal index)` of its episodes.
    #[test]
    fn each_goal_gets_its_episodes_and_the_iteration_is_labelled_by_their_outcomes() {
        let config = GoalGanConfig {
            pretrain_steps: 10,
            gan_steps: 5,
            ..small(3)
        };
        let mut gan = GoalGan::new(vec![0.0; 2], vec![1.0; 2], config, |_| true).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let per = gan.config().episodes_per_goal;
        let n = gan.config().goals_per_iteration;
        let mut handed = Vec::new();
        for k in 0..n * per {
            let Start::Generated(g) = gan.next_start(&mut rng) else {
                panic!("p = 1")
            };
            gan.observe(&g).unwrap();
            // Goal k % n succeeds on its first episode only for even goals: rate 1/3 (good);
            // odd goals never (bad).
            gan.end_episode(k < n && k % 2 == 0).unwrap();
            handed.push(g);
        }
        assert_eq!(gan.reports().len(), 1);
        let r = gan.reports()[0];
        assert_eq!((r.goals, r.good, r.mastered), (n, n.div_ceil(2), 0));
        assert_eq!(r.episode, (n * per) as u64);
        assert_eq!(gan.report(), crate::starts::MethodReport::GoalGan(vec![r]));
        // Interleaved: the same n goals in the same order, `per` times.
        for k in n..n * per {
            assert_eq!(handed[k], handed[k % n]);
        }
        // A refused goal (the episode shows another one) is not counted and is handed out
        // again.
        let Start::Generated(g) = gan.next_start(&mut rng) else {
            panic!()
        };
        gan.observe(&[0.5, 0.5]).unwrap();
        gan.end_episode(true).unwrap();
        let Start::Generated(again) = gan.next_start(&mut rng) else {
            panic!()
        };
        assert_eq!(g, again);
        assert!(gan.observe(&[f32::NAN, 0.0]).is_err());
        assert!(gan.observe(&[0.5]).is_err());
    }

    #[test]
    fn bad_settings_are_refused() {
        for c in [
            GoalGanConfig {
                r_min: 0.9,
                r_max: 0.1,
                ..small(0)
            },
            GoalGanConfig {
                goals_per_iteration: 0,
                ..small(0)
            },
            GoalGanConfig { p: 1.5, ..small(0) },
            GoalGanConfig {
                learning_rate: f64::NAN,
                ..small(0)
            },
        ] {
            assert!(GoalGan::new(vec![0.0; 2], vec![1.0; 2], c, |_| true).is_err());
        }
        assert!(GoalGan::new(vec![0.0; 2], vec![1.0; 2], small(0), |_| false).is_err());
        // No pretraining set: nothing to pretrain on, and that is not an error.
        let none = GoalGanConfig {
            pretrain_goals: 0,
            ..small(0)
        };
        assert!(GoalGan::new(vec![0.0; 2], vec![1.0; 2], none, |_| true).is_ok());
        assert!(GoalGan::new(vec![1.0; 2], vec![1.0; 2], small(0), |_| true).is_err());
    }
}
