//! Proximal Policy Optimization with a clipped surrogate (Schulman et al., 2017), the base
//! learner of the paper's Maze task, following CleanRL's `ppo_continuous_action.py`:
//! a diagonal Gaussian policy, a separate critic, GAE, several epochs of minibatch Adam steps
//! over each rollout. Defaults are paper Table 3 (Maze column); what the table leaves open
//! (epochs, minibatch, clip, λ, gradient clipping) takes CleanRL's defaults.
//!
//! Actions: the Gaussian sample `u` is kept as drawn for its log-density; the env gets
//! `tanh(u)` ([`PpoConfig::squash_actions`], default) or `u` clamped to `[-1, 1]^d`, so what
//! the caller sees lies inside the action space either way.

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::common::{
    GaussianActor, GaussianPolicy, HALF_LN_TWO_PI, OnPolicyCore, OnPolicyShape, Pending,
    RolloutBuffer, clip_unit, columns, forward, gae, gather, gaussian_entropy, normalize,
    permutation, squash_unit,
};
use super::{Agent, RlError, UpdateStats};
use crate::nn::{Adam, AdamConfig, Mlp, Workspace, clip_grad_norm, clip_grad_norm_many};

/// PPO hyperparameters. Defaults: paper Table 3 (Maze) and, where it is silent, CleanRL.
#[derive(Debug, Clone, PartialEq)]
pub struct PpoConfig {
    /// Discount γ (default 0.98, Table 3).
    pub gamma: f64,
    /// GAE λ (default 0.95).
    pub gae_lambda: f64,
    /// Transitions per rollout; an update runs when the buffer holds this many (default 200,
    /// Table 3 "batch size").
    pub batch: usize,
    /// Passes over each rollout (default 10).
    pub epochs: usize,
    /// Transitions per Adam step; the last minibatch of an epoch takes the remainder
    /// (default 64: 200 = 3·64 + 8).
    pub minibatch: usize,
    /// Surrogate clipping range ε: ratios are clipped to `[1 − ε, 1 + ε]` (default 0.2).
    pub clip: f64,
    /// Policy-mean hidden layers, ReLU (default 128-128, Table 3).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layers, ReLU (default 128-128, Table 3).
    pub critic_hidden: Vec<usize>,
    /// Adam step size of the policy (mean network and log-std) (default 3e-4, Table 3).
    pub actor_lr: f64,
    /// Adam step size of the critic (default 1e-3, Table 3).
    pub critic_lr: f64,
    /// Entropy bonus coefficient (default 0, CleanRL's for continuous actions).
    pub entropy_coef: f64,
    /// Gradient-norm clip of each network's update (default 0.5).
    pub max_grad_norm: f64,
    /// Initial log standard deviation of every action component (default 0: σ = 1).
    pub init_log_std: f32,
    /// Act with `tanh(u)` of the Gaussian sample `u` (default true) instead of clipping `u`
    /// into `[-1, 1]`. With clipping, every sample past the box acts alike, so an advantage
    /// that favours one direction pushes the mean ever further out, the state dependence is
    /// lost in the clip and a maze agent ends up pressing into walls; `tanh` is strictly
    /// monotone, so it has no such flat region.
    pub squash_actions: bool,
    /// Start the critic's output layer at zero (default true), so `V ≡ 0` and every
    /// advantage is exactly 0 until the first reward: with binary rewards a randomly
    /// initialised critic's artefacts would otherwise steer the policy (Adam rescales even
    /// tiny gradients to full steps), typically into a wall where it stays.
    pub zero_init_critic: bool,
    /// Normalise advantages over each rollout to mean 0, std 1 (default true).
    pub normalize_advantages: bool,
    /// Normalise observations by running statistics, refreshed after each update (default
    /// false: Maze observations already lie in `[0, 1]²`).
    pub normalize_obs: bool,
    /// Stop an update's epochs early once the approximate KL exceeds this (default none).
    pub target_kl: Option<f64>,
    /// Coefficient `c` of a penalty `½·c·Σ max(|μ| − b, 0)²` (per transition, averaged over
    /// the minibatch) on the pre-squash policy mean beyond [`PpoConfig::mean_bound`]
    /// (default 1; 0 turns it off). It is soft: a steady push of the surrogate still holds
    /// `μ` somewhat past `b` (tested). Past `|μ| ≈ 3` every sample acts alike after `tanh`, so
    /// the surrogate no longer constrains `μ`, which then drifts (measured on the Maze: means
    /// of ±17 with the agent pressed into walls); this is the "bound loss" of rl_games.
    pub mean_bound_coef: f64,
    /// Where the mean penalty starts, `b` (default 2: `tanh(2) ≈ 0.96`).
    pub mean_bound: f64,
    /// Floor of every log standard deviation, enforced after each Adam step (default
    /// `Some(-1)`: σ ≥ 0.37 before `tanh`; `None` leaves it free). With sparse rewards a free
    /// σ collapses after the first successes (measured on the Maze: σ ≈ 0.1–0.2) and
    /// exploration from new start states stops.
    pub min_log_std: Option<f32>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            gamma: 0.98,
            gae_lambda: 0.95,
            batch: 200,
            epochs: 10,
            minibatch: 64,
            clip: 0.2,
            actor_hidden: vec![128, 128],
            critic_hidden: vec![128, 128],
            actor_lr: 3e-4,
            critic_lr: 1e-3,
            entropy_coef: 0.0,
            max_grad_norm: 0.5,
            init_log_std: 0.0,
            squash_actions: true,
            zero_init_critic: true,
            normalize_advantages: true,
            normalize_obs: false,
            target_kl: None,
            mean_bound_coef: 1.0,
            mean_bound: 2.0,
            min_log_std: Some(-1.0),
        }
    }
}

impl PpoConfig {
    /// Checks every setting; the derived values are computed in [`PpoConfig::minibatches`].
    pub fn validate(&self) -> Result<(), RlError> {
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if !unit(self.gamma) || !unit(self.gae_lambda) {
            return Err(RlError::InvalidConfig(
                "gamma and gae_lambda must lie in [0, 1]",
            ));
        }
        if self.batch == 0 || self.epochs == 0 || self.minibatch == 0 {
            return Err(RlError::InvalidConfig(
                "batch, epochs and minibatch must be > 0",
            ));
        }
        if !(self.clip > 0.0 && self.clip.is_finite()) {
            return Err(RlError::InvalidConfig("clip must be > 0"));
        }
        if !(self.max_grad_norm > 0.0 && self.max_grad_norm.is_finite()) {
            return Err(RlError::InvalidConfig("max_grad_norm must be > 0"));
        }
        let non_negative = |x: f64| x >= 0.0 && x.is_finite();
        if !(non_negative(self.mean_bound_coef) && non_negative(self.mean_bound))
            || self.min_log_std.is_some_and(|f| !f.is_finite())
        {
            return Err(RlError::InvalidConfig(
                "mean_bound_coef and mean_bound must be finite and >= 0, min_log_std finite",
            ));
        }
        if !self.entropy_coef.is_finite() || !self.init_log_std.is_finite() {
            return Err(RlError::InvalidConfig(
                "entropy_coef and init_log_std must be finite",
            ));
        }
        Ok(())
    }

    /// Derived: Adam steps per epoch, `⌈batch / minibatch⌉`.
    pub fn minibatches(&self) -> usize {
        self.batch.div_ceil(self.minibatch)
    }
}

/// A PPO learner for one agent (see the module docs).
#[derive(Debug, Clone)]
pub struct Ppo {
    config: PpoConfig,
    core: OnPolicyCore,
    actor_adam: Adam<f32>,
    log_std_adam: Adam<f32>,
    critic_adam: Adam<f32>,
}

impl Ppo {
    /// A fresh learner for `obs_dim`-dimensional observations and `act_dim`-dimensional
    /// actions, networks initialised from `rng`.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        config: PpoConfig,
        rng: &mut dyn RngCore,
    ) -> Result<Self, RlError> {
        config.validate()?;
        let shape = OnPolicyShape {
            obs_dim,
            act_dim,
            actor_hidden: &config.actor_hidden,
            critic_hidden: &config.critic_hidden,
            init_log_std: config.init_log_std,
            zero_init_critic: config.zero_init_critic,
            normalize_obs: config.normalize_obs,
            batch: config.batch,
            to_env: if config.squash_actions {
                squash_unit
            } else {
                clip_unit
            },
        };
        let core = OnPolicyCore::new(shape, rng)?;
        let adam = |lr: f64, n: usize| {
            Adam::new(
                n,
                AdamConfig {
                    learning_rate: lr,
                    // CleanRL's (and PyTorch PPO codes') ε.
                    epsilon: 1e-5,
                    ..Default::default()
                },
            )
        };
        Ok(Self {
            actor_adam: adam(config.actor_lr, core.policy.mean.num_params())?,
            log_std_adam: adam(config.actor_lr, act_dim)?,
            critic_adam: adam(config.critic_lr, core.critic.num_params())?,
            core,
            config,
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The policy.
    pub fn policy(&self) -> &GaussianPolicy {
        &self.core.policy
    }

    /// The critic `V(s)`.
    pub fn critic(&self) -> &Mlp<f32> {
        &self.core.critic
    }

    /// Transitions waiting for the next update.
    pub fn buffered(&self) -> usize {
        self.core.buffer.len()
    }

    /// Updates run so far.
    pub fn updates(&self) -> u64 {
        self.core.updates
    }

    /// Runs one update on the buffered transitions (however many there are) and empties the
    /// buffer. A non-finite result rolls every network and optimiser back and is
    /// [`RlError::Diverged`].
    pub fn update(&mut self, rng: &mut dyn RngCore) -> Result<UpdateStats, RlError> {
        let snapshot = (
            self.core.policy.clone(),
            self.core.critic.clone(),
            self.actor_adam.clone(),
            self.log_std_adam.clone(),
            self.critic_adam.clone(),
        );
        let result = self.update_inner(rng);
        self.core.buffer.clear();
        let result = self.core.judge(result);
        if result.is_err() {
            (
                self.core.policy,
                self.core.critic,
                self.actor_adam,
                self.log_std_adam,
                self.critic_adam,
            ) = snapshot;
        }
        result
    }

    fn update_inner(&mut self, rng: &mut dyn RngCore) -> Result<UpdateStats, RlError> {
        let c = self.config.clone();
        let (od, n) = (self.core.buffer.obs_dim, self.core.buffer.len());
        if n == 0 {
            return Err(RlError::BadInput(
                "update with an empty rollout buffer".into(),
            ));
        }
        // Rollout → advantages: V(s) and V(s') in one batched pass each, then GAE.
        let mut obs = self.core.buffer.obs.clone();
        let mut next_obs = self.core.buffer.next_obs.clone();
        if let Some(stats) = &self.core.obs_stats {
            stats.normalize(&mut obs);
            stats.normalize(&mut next_obs);
        }
        let values = forward(
            &self.core.critic,
            &columns(&obs, od),
            &mut self.core.critic_ws,
        )?
        .to_vec();
        let next_values = forward(
            &self.core.critic,
            &columns(&next_obs, od),
            &mut self.core.critic_ws,
        )?
        .to_vec();
        let (mut adv, mut returns) = (Vec::new(), Vec::new());
        let b = &self.core.buffer;
        gae(
            &b.rewards,
            &values,
            &next_values,
            &b.terminated,
            &b.truncated,
            c.gamma,
            c.gae_lambda,
            &mut adv,
            &mut returns,
        );
        if adv.iter().chain(&returns).any(|v| !v.is_finite()) {
            return Err(RlError::Diverged("non-finite advantages or returns"));
        }
        if c.normalize_advantages {
            normalize(&mut adv);
        }

        // Update: epochs of shuffled minibatches, one Adam step of each network per minibatch.
        // The permutations are drawn up front, so the policy and the critic (independent given
        // the advantages and returns) see the same minibatches and can train on two threads
        // with results that do not depend on scheduling.
        let perms: Vec<Vec<usize>> = (0..c.epochs).map(|_| permutation(n, rng)).collect();
        let rollout = Minibatches {
            obs: &obs,
            obs_dim: od,
            perms: &perms,
            minibatch: c.minibatch,
        };
        let actor = ActorPass {
            policy: &mut self.core.policy,
            mean_adam: &mut self.actor_adam,
            log_std_adam: &mut self.log_std_adam,
            ws: &mut self.core.actor_ws,
        };
        let critic = CriticPass {
            critic: &mut self.core.critic,
            adam: &mut self.critic_adam,
            ws: &mut self.core.critic_ws,
        };
        let (b, adv, returns) = (&self.core.buffer, &adv, &returns);
        let (actor_out, value_loss) = if c.target_kl.is_some() {
            // Early stopping decides the critic's epochs too: run one after the other.
            let out = actor.run(&c, &rollout, b, adv)?;
            let value_loss = critic.run(&c, &rollout.first(out.epochs), returns)?;
            (out, value_loss)
        } else {
            std::thread::scope(|scope| {
                let critic_job = scope.spawn(|| critic.run(&c, &rollout, returns));
                let out = actor.run(&c, &rollout, b, adv);
                let value_loss = critic_job
                    .join()
                    .unwrap_or(Err(RlError::Diverged("critic update panicked")));
                Ok::<_, RlError>((out?, value_loss?))
            })?
        };
        if let Some(stats) = &mut self.core.obs_stats {
            stats.update(&self.core.buffer.obs);
        }
        let s = actor_out.steps as f64;
        Ok(UpdateStats {
            values: vec![
                ("losses/policy", actor_out.policy_loss / s),
                ("losses/value", value_loss),
                (
                    "losses/entropy",
                    gaussian_entropy(&self.core.policy.log_std),
                ),
                ("losses/approx_kl", actor_out.approx_kl / s),
                ("losses/clipfrac", actor_out.clipfrac / s),
                ("charts/transitions", n as f64),
            ],
        })
    }
}

/// The minibatches of one update: `perms[e]` is epoch `e`'s order, cut into `minibatch`-sized
/// chunks (the last takes the remainder).
struct Minibatches<'a> {
    obs: &'a [f32],
    obs_dim: usize,
    perms: &'a [Vec<usize>],
    minibatch: usize,
}

impl<'a> Minibatches<'a> {
    /// The first `epochs` epochs only.
    fn first(&self, epochs: usize) -> Minibatches<'a> {
        Minibatches {
            perms: &self.perms[..epochs.min(self.perms.len())],
            ..*self
        }
    }
}

/// Sums over the policy's minibatch steps.
#[derive(Default)]
struct ActorOutcome {
    policy_loss: f64,
    approx_kl: f64,
    clipfrac: f64,
    steps: usize,
    epochs: usize,
}

/// What the policy half of an update touches.
struct ActorPass<'a> {
    policy: &'a mut GaussianPolicy,
    mean_adam: &'a mut Adam<f32>,
    log_std_adam: &'a mut Adam<f32>,
    ws: &'a mut Workspace<f32>,
}

impl ActorPass<'_> {
    /// Clipped-surrogate steps over every minibatch; the gradient through `log π(a|s)` by hand.
    fn run(
        self,
        c: &PpoConfig,
        mb: &Minibatches<'_>,
        b: &RolloutBuffer,
        adv: &[f32],
    ) -> Result<ActorOutcome, RlError> {
        let (od, ad) = (mb.obs_dim, b.act_dim);
        let mut grad_mean = vec![0.0f32; self.policy.mean.num_params()];
        let mut grad_log_std = vec![0.0f32; ad];
        let (mut mb_obs, mut mb_act) = (Vec::new(), Vec::new());
        let mut d_mean = DMatrix::<f32>::zeros(ad, 0);
        let (lo, hi) = (1.0 - c.clip, 1.0 + c.clip);
        let mut out = ActorOutcome::default();
        for perm in mb.perms {
            let (mut epoch_kl, mut epoch_steps) = (0.0, 0);
            for idx in perm.chunks(mb.minibatch) {
                let m = idx.len();
                gather(mb.obs, od, idx, &mut mb_obs);
                gather(&b.actions, ad, idx, &mut mb_act);
                let means = forward(&self.policy.mean, &columns(&mb_obs, od), self.ws)?;
                if d_mean.ncols() != m {
                    d_mean = DMatrix::zeros(ad, m);
                }
                grad_log_std.fill(0.0);
                let log_std = &self.policy.log_std;
                let inv_std: Vec<f64> = log_std.iter().map(|&s| (-f64::from(s)).exp()).collect();
                let norm: f64 = log_std.iter().map(|&s| f64::from(s) + HALF_LN_TWO_PI).sum();
                let (mut pg, mut kl, mut clipped) = (0.0, 0.0, 0.0);
                for (k, &i) in idx.iter().enumerate() {
                    let mu = &means[k * ad..(k + 1) * ad];
                    let a = &mb_act[k * ad..(k + 1) * ad];
                    let mut sq = 0.0;
                    for j in 0..ad {
                        let z = (f64::from(a[j]) - f64::from(mu[j])) * inv_std[j];
                        sq += z * z;
                    }
                    let log_ratio = -0.5 * sq - norm - f64::from(b.log_probs[i]);
                    let ratio = log_ratio.exp();
                    let a_i = f64::from(adv[i]);
                    let (surr1, surr2) = (ratio * a_i, ratio.clamp(lo, hi) * a_i);
                    pg -= surr1.min(surr2);
                    kl += (ratio - 1.0) - log_ratio;
                    if !(lo..=hi).contains(&ratio) {
                        clipped += 1.0;
                    }
                    // ∂(−min(surr1, surr2))/∂log π: −A·r where the unclipped term is the min.
                    let g = if surr1 <= surr2 {
                        -a_i * ratio / m as f64
                    } else {
                        0.0
                    };
                    for j in 0..ad {
                        let z = (f64::from(a[j]) - f64::from(mu[j])) * inv_std[j];
                        let m_j = f64::from(mu[j]);
                        let over = m_j.abs() - c.mean_bound;
                        let bound = if over > 0.0 {
                            c.mean_bound_coef * over * m_j.signum() / m as f64
                        } else {
                            0.0
                        };
                        d_mean[(j, k)] = (g * z * inv_std[j] + bound) as f32;
                        grad_log_std[j] += (g * (z * z - 1.0)) as f32;
                    }
                }
                for g in &mut grad_log_std {
                    *g -= c.entropy_coef as f32;
                }
                self.policy
                    .mean
                    .backward(self.ws, &d_mean, &mut grad_mean)?;
                clip_grad_norm_many(
                    &mut [&mut grad_mean, &mut grad_log_std],
                    c.max_grad_norm as f32,
                )?;
                self.mean_adam
                    .step(self.policy.mean.params_mut(), &grad_mean)?;
                self.log_std_adam
                    .step(&mut self.policy.log_std, &grad_log_std)?;
                if let Some(floor) = c.min_log_std {
                    for s in &mut self.policy.log_std {
                        *s = s.max(floor);
                    }
                }
                out.policy_loss += pg / m as f64;
                out.approx_kl += kl / m as f64;
                out.clipfrac += clipped / m as f64;
                out.steps += 1;
                epoch_kl += kl / m as f64;
                epoch_steps += 1;
            }
            out.epochs += 1;
            if let Some(target) = c.target_kl
                && epoch_kl / epoch_steps as f64 > target
            {
                break;
            }
        }
        Ok(out)
    }
}

/// What the critic half of an update touches.
struct CriticPass<'a> {
    critic: &'a mut Mlp<f32>,
    adam: &'a mut Adam<f32>,
    ws: &'a mut Workspace<f32>,
}

impl CriticPass<'_> {
    /// Steps on `½·mean (V(s) − R)²` over every minibatch; returns the mean loss.
    fn run(self, c: &PpoConfig, mb: &Minibatches<'_>, returns: &[f32]) -> Result<f64, RlError> {
        let od = mb.obs_dim;
        let mut grad = vec![0.0f32; self.critic.num_params()];
        let mut mb_obs = Vec::new();
        let mut d_v = DMatrix::<f32>::zeros(1, 0);
        let (mut total, mut steps) = (0.0, 0);
        for perm in mb.perms {
            for idx in perm.chunks(mb.minibatch) {
                let m = idx.len();
                gather(mb.obs, od, idx, &mut mb_obs);
                let v = forward(self.critic, &columns(&mb_obs, od), self.ws)?;
                if d_v.ncols() != m {
                    d_v = DMatrix::zeros(1, m);
                }
                let mut loss = 0.0;
                for (k, &i) in idx.iter().enumerate() {
                    let e = v[k] - returns[i];
                    loss += 0.5 * f64::from(e) * f64::from(e);
                    d_v[(0, k)] = e / m as f32;
                }
                self.critic.backward(self.ws, &d_v, &mut grad)?;
                clip_grad_norm(&mut grad, c.max_grad_norm as f32)?;
                self.adam.step(self.critic.params_mut(), &grad)?;
                total += loss / m as f64;
                steps += 1;
            }
        }
        Ok(total / steps.max(1) as f64)
    }
}

impl Agent for Ppo {
    fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f32>, RlError> {
        self.core.act(obs, explore, rng)
    }

    fn observe(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        if self.core.observe(reward, next_obs, terminated, truncated)? {
            self.update(rng).map(Some)
        } else {
            Ok(None)
        }
    }

    fn actor(&self) -> Option<GaussianActor> {
        Some(self.core.actor())
    }

    fn take_acted(&mut self, acted: Pending) -> Result<(), RlError> {
        self.core.take_acted(acted);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::rl::common::testenv::{
        PointEnv, assert_actor_acts_as_the_learner, assert_refusals_change_nothing, evaluate,
        random_return, train,
    };

    #[test]
    fn ppo_learns_to_reach_the_target_on_a_2d_point_task() {
        let (dim, horizon) = (2, 30);
        let mut rng = Pcg64Mcg::new(11);
        let mut agent = Ppo::new(dim, dim, PpoConfig::default(), &mut rng).unwrap();
        let mut env = PointEnv::new(dim, horizon, 5);
        let before = evaluate(&mut PointEnv::new(dim, horizon, 99), 50, |o| {
            agent.act(o, false, &mut Pcg64Mcg::new(0)).unwrap()
        });
        let (returns, stats) = train(&mut agent, &mut env, 16_000, &mut rng).unwrap();
        assert_eq!(stats.len(), 80);
        let last: f64 = returns[returns.len() - 50..].iter().sum::<f64>() / 50.0;
        let random = random_return(dim, horizon, 200, 99);
        let after = evaluate(&mut PointEnv::new(dim, horizon, 99), 50, |o| {
            agent.act(o, false, &mut Pcg64Mcg::new(0)).unwrap()
        });
        eprintln!(
            "ppo point2d: random {random:.2}, untrained mean {before:.2}, last-50 training \
             episodes {last:.2}, trained mean policy {after:.2}"
        );
        // Random wandering costs ≈ −0.75 per step; heading straight in costs ≈ −3 per episode.
        assert!(
            after > 0.3 * random && last > 0.5 * random,
            "{after} {last} vs {random}"
        );
    }

    #[test]
    fn without_reward_a_zero_initialised_critic_leaves_every_network_unchanged() {
        // Rewards all 0: V ≡ 0 gives advantages and value targets of exactly 0, so neither
        // the policy nor the critic moves; a randomly initialised critic moves both.
        let run = |zero_init_critic: bool| {
            let mut rng = Pcg64Mcg::new(9);
            let config = PpoConfig {
                actor_hidden: vec![16],
                critic_hidden: vec![16],
                zero_init_critic,
                ..Default::default()
            };
            let mut agent = Ppo::new(2, 2, config.clone(), &mut rng).unwrap();
            let before = (
                agent.policy().flat_params(),
                agent.critic().params().to_vec(),
            );
            for t in 0..config.batch {
                let obs = [t as f32 / 200.0, 0.5];
                agent.act(&obs, true, &mut rng).unwrap();
                let last = t + 1 == config.batch;
                agent.observe(0.0, &obs, false, last, &mut rng).unwrap();
            }
            assert_eq!(agent.updates(), 1);
            let after = (
                agent.policy().flat_params(),
                agent.critic().params().to_vec(),
            );
            before == after
        };
        assert!(run(true));
        assert!(!run(false));
    }

    #[test]
    fn the_mean_penalty_holds_the_mean_near_its_bound_and_the_log_std_floor_holds() {
        // One-step episodes rewarding the squashed action: pushing right is always better,
        // so nothing but the penalty stops the pre-squash mean from running off.
        let run = |mean_bound_coef: f64, min_log_std: Option<f32>| {
            let mut rng = Pcg64Mcg::new(5);
            let config = PpoConfig {
                actor_hidden: vec![16],
                critic_hidden: vec![16],
                mean_bound_coef,
                min_log_std,
                init_log_std: -0.5,
                ..Default::default()
            };
            let mut agent = Ppo::new(1, 1, config, &mut rng).unwrap();
            let mut lowest_log_std = f32::INFINITY;
            for _ in 0..12_000 {
                let a = agent.act(&[0.5], true, &mut rng).unwrap();
                agent.observe(a[0], &[0.5], true, false, &mut rng).unwrap();
                lowest_log_std = lowest_log_std.min(agent.policy().log_std[0]);
            }
            let mean = forward(
                &agent.policy().mean,
                &columns(&[0.5], 1),
                &mut Workspace::new(),
            )
            .unwrap()[0];
            (mean, lowest_log_std)
        };
        let (free_mean, free_log_std) = run(0.0, None);
        let (held_mean, held_log_std) = run(1.0, Some(-1.0));
        eprintln!("free {free_mean} {free_log_std}, held {held_mean} {held_log_std}");
        // The penalty is soft: it balances the surrogate's push a little past the bound.
        assert!(free_mean > 6.0, "unpenalised mean {free_mean}");
        assert!(
            held_mean > 2.0 && held_mean < 0.6 * free_mean,
            "penalised mean {held_mean}"
        );
        assert!(free_log_std < -1.0, "free log std {free_log_std}");
        assert!(held_log_std >= -1.0, "floored log std {held_log_std}");
    }

    #[test]
    fn same_seed_gives_bit_identical_parameters_on_one_or_two_threads() {
        // `target_kl` runs the policy and critic passes one after the other on one thread.
        let run = |target_kl: Option<f64>| {
            let mut rng = Pcg64Mcg::new(4);
            let config = PpoConfig {
                actor_hidden: vec![16],
                critic_hidden: vec![16],
                target_kl,
                ..Default::default()
            };
            let mut agent = Ppo::new(2, 2, config, &mut rng).unwrap();
            train(&mut agent, &mut PointEnv::new(2, 30, 1), 1000, &mut rng).unwrap();
            let mut p = agent.policy().flat_params();
            p.extend_from_slice(agent.critic().params());
            p.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        let two_threads = run(None);
        assert_eq!(two_threads, run(None));
        assert_eq!(two_threads, run(Some(f64::INFINITY)));
    }

    #[test]
    fn bad_input_is_an_error_and_a_diverged_update_is_rolled_back() {
        let mut rng = Pcg64Mcg::new(8);
        let config = PpoConfig {
            batch: 20,
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            ..Default::default()
        };
        let mut agent = Ppo::new(2, 2, config, &mut rng).unwrap();
        // Observing needs an explored act; a bad reward or next observation is refused.
        assert!(matches!(
            agent.observe(0.0, &[0.0, 0.0], false, false, &mut rng),
            Err(RlError::NoExploredAct)
        ));
        agent.act(&[0.0, 0.0], true, &mut rng).unwrap();
        assert!(matches!(
            agent.observe(f32::NAN, &[0.0, 0.0], false, false, &mut rng),
            Err(RlError::NonFinite { what: "reward", .. })
        ));
        agent.act(&[0.0, 0.0], true, &mut rng).unwrap();
        assert!(matches!(
            agent.observe(0.0, &[0.0, 0.0, 1.0], false, false, &mut rng),
            Err(RlError::WrongLength {
                what: "next observation",
                expected: 2,
                got: 3,
                ..
            })
        ));
        assert_eq!(agent.buffered(), 0);
        // Rewards at f32::MAX overflow the returns: rolled back, nothing changed.
        let before = (agent.policy().clone(), agent.critic().clone());
        let mut last = Ok(None);
        for _ in 0..20 {
            agent.act(&[0.1, 0.2], true, &mut rng).unwrap();
            last = agent.observe(f32::MAX, &[0.1, 0.2], false, false, &mut rng);
        }
        assert!(matches!(last, Err(RlError::Diverged(_))), "{last:?}");
        assert_eq!((agent.policy().clone(), agent.critic().clone()), before);
        assert_eq!((agent.buffered(), agent.updates()), (0, 0));
        assert!(
            Ppo::new(
                2,
                2,
                PpoConfig {
                    minibatch: 0,
                    ..Default::default()
                },
                &mut rng
            )
            .is_err()
        );
    }

    #[test]
    fn a_refused_observation_is_a_typed_error_that_changes_nothing() {
        let config = PpoConfig {
            batch: 20,
            ..Default::default()
        };
        let make = || Ppo::new(2, 2, config.clone(), &mut Pcg64Mcg::new(8)).unwrap();
        let (mut a, mut b) = (make(), make());
        assert_eq!(assert_refusals_change_nothing(&mut a, &mut b, 2, 70), 3);
    }

    #[test]
    fn a_policy_copy_acts_as_the_learner_and_its_transitions_update_it_alike() {
        // Both maps into the action space: clipped and tanh-squashed samples.
        for squash_actions in [false, true] {
            let config = PpoConfig {
                batch: 20,
                squash_actions,
                ..Default::default()
            };
            let make = || Ppo::new(2, 2, config.clone(), &mut Pcg64Mcg::new(8)).unwrap();
            let (mut a, mut b) = (make(), make());
            assert_eq!(assert_actor_acts_as_the_learner(&mut a, &mut b, 2, 70), 3);
        }
    }
}
