//! MADDPG (Lowe et al., "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
//! Environments", NeurIPS 2017): one deterministic actor per agent on its own observation,
//! one centralised critic per agent on every agent's observation and action, target networks
//! with soft updates, a shared replay buffer. The GENE paper's base learner on Cooperative
//! Navigation (Table 3: γ 0.95, batch 1024, 64-64 actor and critic, learning rates 1e-2,
//! replay 10⁶, networks updated every 50 timesteps). Where the paper is silent we follow the
//! authors' reference code, openai/maddpg (MPE), and say so per field.
//!
//! Reads top to bottom: [`MaddpgConfig`] (defaults = Table 3 + MPE), the per-agent networks,
//! acting (exploration noise, [`ExplorationNoise`]: DDPG's Ornstein-Uhlenbeck process by
//! default, as the GENE paper names for MADDPG, or Gaussian), observing (replay, update
//! schedule, the noise reset at each episode's end), then one update:
//!
//! 1. Draw one batch of `B` transitions uniformly with replacement (shared by all agents, so
//!    the target actions `a'_j = μ'_j(o'_j)` are computed once: `N` target-actor passes
//!    instead of MPE's `N²`; MPE draws one batch per agent).
//! 2. For each agent `i`, one critic step on
//!    `L_Q = mean_b (Q_i(x, a) − y)²`, `y = r_i + γ (1 − terminated) Q'_i(x', a')`
//!    (truncation is bootstrapped, termination is not; `x` is the joint observation).
//! 3. Then one actor step on `L_μ = −mean_b Q_i(x, a_1..μ_i(o_i)..a_N) + c · mean(u_i²)`,
//!    other agents' actions from the batch, the critic just updated (as MPE). `u_i` is the
//!    actor's pre-tanh output and `c` = 1e-3 MPE's regulariser on the policy's flat output
//!    (`p_reg`), which keeps tanh out of saturation. `∂Q/∂a_i` comes from the critic's
//!    [`Mlp::input_grad_rows`] (those rows of the input gradient alone, no weight gradients).
//! 4. Gradients are clipped to norm 0.5 per parameter tensor (each weight matrix and each
//!    bias on its own: MPE's `minimize_and_clip` is `tf.clip_by_norm` per variable), Adam.
//! 5. After every agent has stepped, all targets move: `θ' ← τ θ + (1 − τ) θ'`, τ = 0.01.
//!
//! Every random draw (initialisation, exploration noise, batch indices) comes from the RNG
//! passed in; an update uses none, so agents may update on several threads
//! ([`MaddpgConfig::threads`]) with bit-identical results.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::common::check_agent_vector;
use super::noise::{ExplorationNoise, NoiseProcess};
use super::replay::{Batch, ReplayBuffer, Transition};
use super::{MultiAgent, OffPolicyMultiAgent, RlError, UpdateStats};
use crate::env::ParallelEnv;
use crate::nn::tanh::tanh_in_place;
use crate::nn::{
    Activation, Adam, AdamConfig, Init, Mlp, NnError, Workspace, first_non_finite, soft_update,
};

/// MADDPG settings. Defaults: paper Table 3 (Cooperative Navigation) and MPE's MADDPG.
#[derive(Debug, Clone, PartialEq)]
pub struct MaddpgConfig {
    /// Number of agents, each with its own actor and critic (default 3).
    pub num_agents: usize,
    /// Observation length of one agent (default 14: Cooperative Navigation, `4N + 2`, N = 3).
    pub obs_dim: usize,
    /// Action length of one agent; actions lie in `[-1, 1]` (default 2: a 2-D force).
    pub action_dim: usize,
    /// Discount γ (default 0.95, Table 3).
    pub gamma: f64,
    /// Soft target-update rate τ (default 0.01, MPE's `1 − polyak` = 1 − 0.99).
    pub tau: f64,
    /// Actor hidden layers, ReLU (default 64-64, Table 3).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layers, ReLU (default 64-64, Table 3).
    pub critic_hidden: Vec<usize>,
    /// Actor Adam learning rate (default 1e-2, Table 3).
    pub actor_lr: f64,
    /// Critic Adam learning rate (default 1e-2, Table 3).
    pub critic_lr: f64,
    /// Transitions per gradient step (default 1024, Table 3).
    pub batch_size: usize,
    /// Replay capacity in transitions (default 10⁶, Table 3).
    pub buffer_capacity: usize,
    /// Environment steps between updates; each update is one gradient step per agent on one
    /// batch (default 50: the paper's "networks are updated every 50 timesteps").
    pub update_every: u64,
    /// Transitions in the buffer before the first update (default 51 200, about 1,024 episodes
    /// of 50 steps: openai/maddpg's warm-up rule, `trainer/maddpg.py`'s
    /// `max_replay_buffer_len = batch_size * max_episode_len` (no update until the buffer
    /// holds that many), with the paper's batch and horizon; the paper gives no warm-up).
    pub learning_starts: usize,
    /// Noise added to `μ(o)` before clipping to `[-1, 1]` while exploring (default DDPG's
    /// Ornstein-Uhlenbeck θ 0.15, σ 0.2, dt 1e-2, per action component, reset every episode;
    /// openai/maddpg samples its policy distribution instead, which has no continuous
    /// counterpart here).
    pub exploration: ExplorationNoise,
    /// Per-tensor gradient-norm clip (default 0.5, MPE's `grad_norm_clipping`).
    pub max_grad_norm: f64,
    /// Weight `c` of the actor's `mean(u²)` pre-tanh regulariser (default 1e-3, MPE's `p_reg`).
    pub action_reg: f64,
    /// Threads over which agents' gradient steps are spread in an update (default 1; results
    /// do not depend on it).
    pub threads: usize,
}

impl Default for MaddpgConfig {
    fn default() -> Self {
        Self {
            num_agents: 3,
            obs_dim: 14,
            action_dim: 2,
            gamma: 0.95,
            tau: 0.01,
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            actor_lr: 1e-2,
            critic_lr: 1e-2,
            batch_size: 1024,
            buffer_capacity: 1_000_000,
            update_every: 50,
            learning_starts: 1024 * 50,
            exploration: ExplorationNoise::default(),
            max_grad_norm: 0.5,
            action_reg: 1e-3,
            threads: 1,
        }
    }
}

impl MaddpgConfig {
    /// The defaults with the agent count and the observation and action sizes of `env`.
    /// Errors: [`RlError::InvalidConfig`] unless the action space is `[-1, 1]^d` (the actor's
    /// tanh range).
    pub fn for_env(env: &impl ParallelEnv) -> Result<Self, RlError> {
        let space = env.action_space();
        if space.low.iter().any(|&l| l != -1.0) || space.high.iter().any(|&h| h != 1.0) {
            return Err(RlError::InvalidConfig(
                "MADDPG's tanh actors need the action space [-1, 1]^d",
            ));
        }
        Ok(Self {
            num_agents: env.num_agents(),
            obs_dim: env.observation_space().dim(),
            action_dim: space.dim(),
            ..Self::default()
        })
    }

    fn validate(&self) -> Result<(), RlError> {
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if self.num_agents == 0 || self.obs_dim == 0 || self.action_dim == 0 {
            return Err(RlError::InvalidConfig(
                "num_agents, obs_dim and action_dim must be at least 1",
            ));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(RlError::InvalidConfig("gamma must be in [0, 1]"));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(RlError::InvalidConfig("tau must be in (0, 1]"));
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return Err(RlError::InvalidConfig(
                "hidden layer sizes must be positive",
            ));
        }
        if !positive(self.actor_lr) || !positive(self.critic_lr) {
            return Err(RlError::InvalidConfig("learning rates must be > 0"));
        }
        if self.batch_size == 0 || self.buffer_capacity == 0 || self.update_every == 0 {
            return Err(RlError::InvalidConfig(
                "batch_size, buffer_capacity and update_every must be at least 1",
            ));
        }
        self.exploration.validate()?;
        if !positive(self.max_grad_norm) {
            return Err(RlError::InvalidConfig("max_grad_norm must be > 0"));
        }
        if !(self.action_reg.is_finite() && self.action_reg >= 0.0) {
            return Err(RlError::InvalidConfig("action_reg must be >= 0"));
        }
        if self.threads == 0 {
            return Err(RlError::InvalidConfig("threads must be at least 1"));
        }
        Ok(())
    }

    /// Joint observation width `N · obs_dim`.
    fn joint_obs(&self) -> usize {
        self.num_agents * self.obs_dim
    }

    /// Joint action width `N · action_dim`.
    fn joint_action(&self) -> usize {
        self.num_agents * self.action_dim
    }
}

/// Clips every parameter tensor of `net` (each weight matrix, each bias) to norm `max_norm`
/// in `grad` (MPE's per-variable `tf.clip_by_norm`); returns the global norm before clipping.
///
/// The bits of `grad_norm` over `grad` followed by `clip_grad_norm` on each tensor in order
/// (the same errors, the tensors before a failing one clipped), in one pass: the global sum of
/// squares and the tensor's run side by side, each in index order from 0, where the two
/// passes each waited on one chain of dependent adds.
fn clip_per_tensor(net: &Mlp<f32>, grad: &mut [f32], max_norm: f32) -> Result<f32, NnError> {
    if !(max_norm.is_finite() && max_norm > 0.0) {
        return Err(NnError::InvalidHyperparameter("max_norm must be > 0"));
    }
    let mut total = 0.0f32;
    for l in 0..net.num_layers() {
        let range = net.layer_range(l).unwrap_or(0..0);
        let weights = net.sizes()[l] * net.sizes()[l + 1];
        let (w, b) = grad[range].split_at_mut(weights);
        for tensor in [w, b] {
            let mut sum = 0.0f32;
            for &g in tensor.iter() {
                let square = g * g;
                total += square;
                sum += square;
            }
            let norm = sum.sqrt();
            if !norm.is_finite() {
                let index = tensor.iter().position(|g| !g.is_finite()).unwrap_or(0);
                return Err(NnError::NonFinite {
                    what: "gradient",
                    index,
                });
            }
            if norm > max_norm {
                let scale = max_norm / norm;
                tensor.iter_mut().for_each(|g| *g *= scale);
            }
        }
    }
    Ok(total.sqrt())
}

/// One agent's networks, optimisers and the buffers its gradient steps reuse.
#[derive(Debug, Clone)]
struct AgentNets {
    /// μ_i: `obs_dim → hidden → action_dim`, ReLU, identity output; tanh is applied outside
    /// so that the pre-tanh output `u` can be regularised.
    actor: Mlp<f32>,
    /// Q_i: `N·obs_dim + N·action_dim → hidden → 1`, ReLU, identity output.
    critic: Mlp<f32>,
    target_actor: Mlp<f32>,
    target_critic: Mlp<f32>,
    actor_opt: Adam<f32>,
    critic_opt: Adam<f32>,
    actor_ws: Workspace<f32>,
    critic_ws: Workspace<f32>,
    /// The batch (its [`Shared::batch_id`]) whose `[x; a]` the critic step's forward pass left
    /// as `critic_ws`'s input, so that the actor step overwrites only `a_i` there.
    critic_ws_batch: Option<u64>,
    actor_grad: Vec<f32>,
    critic_grad: Vec<f32>,
    /// Scratch for the critic backward of the actor loss (only `∂Q/∂a` is used).
    critic_scratch_grad: Vec<f32>,
    /// `tanh(μ_i(o_i))`, `action_dim × B`: the action the critic's input takes in the actor
    /// step (written straight into the critic's workspace) and the tanh of the chain rule.
    policy_action: Vec<f32>,
    /// This agent's observations, `obs_dim × B`.
    own_obs: DMatrix<f32>,
    /// `∂L/∂Q` or `∂L/∂u`, reused.
    d_q: DMatrix<f32>,
    d_u: DMatrix<f32>,
    /// The critic's TD targets `y`, reused.
    y: Vec<f32>,
    /// Parameters and optimiser state before this update's steps, put back when a step fails
    /// (buffers reused across updates: no allocation once warm).
    backup_actor: Vec<f32>,
    backup_critic: Vec<f32>,
    backup_actor_opt: Adam<f32>,
    backup_critic_opt: Adam<f32>,
}

/// What one agent's gradient steps measured.
#[derive(Debug, Clone, Copy, Default)]
struct AgentStats {
    critic_loss: f64,
    actor_loss: f64,
    q_mean: f64,
    critic_grad_norm: f64,
    actor_grad_norm: f64,
}

/// The inputs every agent's gradient steps share, read-only.
struct Shared<'a> {
    config: &'a MaddpgConfig,
    batch: &'a Batch,
    /// `[x; a]` per sample: joint observation then joint action from the batch.
    current_in: &'a DMatrix<f32>,
    /// `[x'; a']` per sample: joint next observation then the target actors' actions.
    next_in: &'a DMatrix<f32>,
    /// Which batch this is: a count of the batches drawn.
    batch_id: u64,
}

impl AgentNets {
    fn new(config: &MaddpgConfig, rng: &mut dyn RngCore) -> Result<Self, RlError> {
        let mut rng = rng;
        let net = |input: usize, hidden: &[usize], output: usize, rng: &mut dyn RngCore| {
            let mut sizes = vec![input];
            sizes.extend_from_slice(hidden);
            sizes.push(output);
            let mut acts = vec![Activation::Relu; hidden.len()];
            acts.push(Activation::Identity);
            // TF's dense-layer default, which MPE uses: Glorot uniform, zero bias.
            let mut rng = rng;
            Mlp::<f32>::new(&sizes, &acts, Init::Xavier, &mut rng)
        };
        let actor = net(
            config.obs_dim,
            &config.actor_hidden,
            config.action_dim,
            &mut rng,
        )?;
        let critic_input = config.joint_obs() + config.joint_action();
        let critic = net(critic_input, &config.critic_hidden, 1, &mut rng)?;
        let adam = |lr: f64, n: usize| {
            Adam::new(
                n,
                AdamConfig {
                    learning_rate: lr,
                    ..AdamConfig::default()
                },
            )
        };
        let actor_opt = adam(config.actor_lr, actor.num_params())?;
        let critic_opt = adam(config.critic_lr, critic.num_params())?;
        Ok(Self {
            target_actor: actor.clone(),
            target_critic: critic.clone(),
            backup_actor: actor.params().to_vec(),
            backup_critic: critic.params().to_vec(),
            backup_actor_opt: actor_opt.clone(),
            backup_critic_opt: critic_opt.clone(),
            actor_opt,
            critic_opt,
            y: Vec::new(),
            actor_ws: Workspace::new(),
            critic_ws: Workspace::new(),
            critic_ws_batch: None,
            actor_grad: vec![0.0; actor.num_params()],
            critic_grad: vec![0.0; critic.num_params()],
            critic_scratch_grad: vec![0.0; critic.num_params()],
            policy_action: Vec::new(),
            own_obs: DMatrix::zeros(0, 0),
            d_q: DMatrix::zeros(0, 0),
            d_u: DMatrix::zeros(0, 0),
            actor,
            critic,
        })
    }

    /// Critic step, then actor step, for agent `i` (steps 2–4 of the module docs); on an
    /// error the agent's networks and optimisers are as before.
    fn gradient_steps(&mut self, i: usize, s: &Shared<'_>) -> Result<AgentStats, RlError> {
        let stats = self.critic_job(i, s)?;
        self.actor_job(i, s, stats)
    }

    /// The first half of [`AgentNets::gradient_steps`]: backs up the parameters and optimiser
    /// moments (the workspaces are scratch), then the critic step, undone on an error.
    fn critic_job(&mut self, i: usize, s: &Shared<'_>) -> Result<AgentStats, RlError> {
        self.backup_actor.copy_from_slice(self.actor.params());
        self.backup_critic.copy_from_slice(self.critic.params());
        self.backup_actor_opt.clone_from(&self.actor_opt);
        self.backup_critic_opt.clone_from(&self.critic_opt);
        let mut stats = AgentStats::default();
        self.critic_step(i, s, &mut stats)
            .inspect_err(|_| self.restore())?;
        Ok(stats)
    }

    /// The second half: the actor step on the critic just updated, then the finiteness check
    /// of both networks; both are put back on an error.
    fn actor_job(
        &mut self,
        i: usize,
        s: &Shared<'_>,
        mut stats: AgentStats,
    ) -> Result<AgentStats, RlError> {
        let stepped = self.actor_step(i, s, &mut stats).and_then(|()| {
            let finite = |net: &Mlp<f32>| first_non_finite(net.params()).is_none();
            if finite(&self.actor) && finite(&self.critic) {
                Ok(stats)
            } else {
                Err(RlError::Diverged("non-finite actor or critic parameters"))
            }
        });
        stepped.inspect_err(|_| self.restore())
    }

    /// Puts back what [`AgentNets::critic_job`] backed up.
    fn restore(&mut self) {
        self.actor.params_mut().copy_from_slice(&self.backup_actor);
        self.critic
            .params_mut()
            .copy_from_slice(&self.backup_critic);
        self.actor_opt.clone_from(&self.backup_actor_opt);
        self.critic_opt.clone_from(&self.backup_critic_opt);
    }

    /// Step 2 (and 4 for the critic): one Adam step on the TD error of Q_i.
    fn critic_step(
        &mut self,
        i: usize,
        s: &Shared<'_>,
        stats: &mut AgentStats,
    ) -> Result<(), RlError> {
        let c = s.config;
        let b = s.batch.len();
        let inv_b = 1.0 / b as f32;
        let clip = c.max_grad_norm as f32;

        // Critic: y = r_i + γ (1 − terminated) Q'_i(x', a').
        let gamma = c.gamma as f32;
        let y = &mut self.y;
        {
            let next_q = self.target_critic.predict(s.next_in, &mut self.critic_ws)?;
            y.clear();
            y.extend(
                next_q
                    .iter()
                    .zip(&s.batch.not_terminated)
                    .map(|(q, m)| gamma * m * q),
            );
        }
        for (yj, r) in y.iter_mut().zip(s.batch.rewards.row(i).iter()) {
            *yj += r;
        }
        resize(&mut self.d_q, 1, b);
        self.critic_ws_batch = None;
        {
            let q = self.critic.forward(s.current_in, &mut self.critic_ws)?;
            self.critic_ws_batch = Some(s.batch_id);
            let mut loss = 0.0f64;
            for ((d, &q), &y) in self.d_q.iter_mut().zip(q.iter()).zip(y.iter()) {
                let e = q - y;
                loss += f64::from(e * e);
                *d = 2.0 * e * inv_b;
            }
            stats.critic_loss = loss / b as f64;
        }
        self.critic
            .backward(&mut self.critic_ws, &self.d_q, &mut self.critic_grad)?;
        stats.critic_grad_norm =
            f64::from(clip_per_tensor(&self.critic, &mut self.critic_grad, clip)?);
        self.critic_opt
            .step(self.critic.params_mut(), &self.critic_grad)?;
        Ok(())
    }

    /// Step 3 (and 4 for the actor): one Adam step on `−Q_i(x, …, tanh(μ_i(o_i)), …)` plus the
    /// pre-tanh regulariser, the critic held fixed.
    fn actor_step(
        &mut self,
        i: usize,
        s: &Shared<'_>,
        stats: &mut AgentStats,
    ) -> Result<(), RlError> {
        let c = s.config;
        let b = s.batch.len();
        let inv_b = 1.0 / b as f32;
        let clip = c.max_grad_norm as f32;
        // a_i = tanh(u), u = μ_i(o_i); other agents' actions stay the batch's.
        let (od, ad) = (c.obs_dim, c.action_dim);
        let action_row = c.joint_obs() + i * ad;
        resize(&mut self.own_obs, od, b);
        for (dst, src) in self
            .own_obs
            .as_mut_slice()
            .chunks_exact_mut(od)
            .zip(s.batch.obs.as_slice().chunks_exact(c.joint_obs()))
        {
            dst.copy_from_slice(&src[i * od..(i + 1) * od]);
        }
        resize(&mut self.d_u, ad, b);
        {
            self.actor.forward(&self.own_obs, &mut self.actor_ws)?;
            let u = self.actor_ws.output_slice().unwrap_or(&[]);
            self.policy_action.clear();
            self.policy_action.extend_from_slice(u);
            tanh_in_place(&mut self.policy_action);
        }
        self.d_q.fill(-inv_b);
        {
            // The critic's input: the batch's `[x; a]` with a_i = tanh(u) written over the
            // batch's a_i. After this batch's critic step the workspace holds `[x; a]` already.
            let (current, action) = (s.current_in, &self.policy_action);
            let rows = current.nrows();
            let put_action = |input: &mut [f32]| {
                for (col, a) in input.chunks_exact_mut(rows).zip(action.chunks_exact(ad)) {
                    col[action_row..action_row + ad].copy_from_slice(a);
                }
            };
            let q = if self.critic_ws_batch == Some(s.batch_id) {
                self.critic
                    .forward_edited(&mut self.critic_ws, put_action)?
            } else {
                self.critic.forward_with(b, &mut self.critic_ws, |input| {
                    input.copy_from_slice(current.as_slice());
                    put_action(input);
                })?
            };
            self.critic_ws_batch = None;
            stats.q_mean = q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        }
        let reg = c.action_reg as f32;
        let reg_scale = 2.0 * reg / (b * ad) as f32;
        let mut reg_loss = 0.0f64;
        {
            // ∂Q/∂a_i alone: the critic's first layer computes only those rows.
            let dq_da = self.critic.input_grad_rows(
                &mut self.critic_ws,
                &self.d_q,
                action_row..action_row + ad,
                &mut self.critic_scratch_grad,
            )?;
            let u = self.actor_ws.output_slice().unwrap_or(&[]);
            for (((d, &g), &u), &a) in self
                .d_u
                .as_mut_slice()
                .iter_mut()
                .zip(dq_da.iter())
                .zip(u)
                .zip(&self.policy_action)
            {
                *d = g * (1.0 - a * a) + reg_scale * u;
                reg_loss += f64::from(u * u);
            }
        }
        stats.actor_loss = -stats.q_mean + f64::from(reg) * reg_loss / (b * ad) as f64;
        self.actor
            .backward(&mut self.actor_ws, &self.d_u, &mut self.actor_grad)?;
        stats.actor_grad_norm =
            f64::from(clip_per_tensor(&self.actor, &mut self.actor_grad, clip)?);
        self.actor_opt
            .step(self.actor.params_mut(), &self.actor_grad)?;
        Ok(())
    }

    /// Step 5: both targets move towards the current networks.
    fn soft_update_targets(&mut self, tau: f32) -> Result<(), RlError> {
        soft_update(self.target_actor.params_mut(), self.actor.params(), tau)?;
        Ok(soft_update(
            self.target_critic.params_mut(),
            self.critic.params(),
            tau,
        )?)
    }
}

/// One agent's place in [`step_on_threads`].
struct Slot<'a> {
    agent: &'a mut AgentNets,
    /// The critic job has run: `stats` holds its figures, or `result` its error.
    critic_done: bool,
    stats: AgentStats,
    /// The agent's outcome, once known.
    result: Option<Result<AgentStats, RlError>>,
}

/// Wakes the actor job waiting on an agent's critic job when the critic job ends, even by a
/// panic (the waiter then finds the lock poisoned instead of waiting forever).
struct NotifyOnDrop<'a>(&'a Condvar);

impl Drop for NotifyOnDrop<'_> {
    fn drop(&mut self) {
        self.0.notify_all();
    }
}

/// [`AgentNets::gradient_steps`] of every agent on `workers` threads (this one and
/// `workers − 1` more), as `2N` jobs: the critic steps of agents `0..N`, then their actor
/// steps, each actor step after its agent's critic step. Threads claim jobs in that order, so
/// two threads stay busy for three agents (the two steps cost about the same: critic 0, 2 and
/// actor 1 on one, critic 1, actor 0 and 2 on the other) where one job per agent left one
/// thread idle half the time. Agents share nothing mutable, so which thread runs a job
/// changes no bit.
fn step_on_threads(
    agents: &mut [AgentNets],
    shared: &Shared<'_>,
    workers: usize,
) -> Vec<Result<AgentStats, RlError>> {
    let n = agents.len();
    let slots: Vec<(Mutex<Slot<'_>>, Condvar)> = agents
        .iter_mut()
        .map(|agent| {
            let slot = Slot {
                agent,
                critic_done: false,
                stats: AgentStats::default(),
                result: None,
            };
            (Mutex::new(slot), Condvar::new())
        })
        .collect();
    let next = AtomicUsize::new(0);
    let work = || {
        loop {
            let job = next.fetch_add(1, Ordering::Relaxed);
            if job >= 2 * n {
                return;
            }
            let i = job % n;
            let (lock, ready) = &slots[i];
            // A poisoned lock means another job panicked; the scope reports it.
            let Ok(mut slot) = lock.lock() else { return };
            if job < n {
                let _wake = NotifyOnDrop(ready);
                match slot.agent.critic_job(i, shared) {
                    Ok(stats) => slot.stats = stats,
                    Err(e) => slot.result = Some(Err(e)),
                }
                slot.critic_done = true;
            } else {
                let Ok(mut slot) = ready.wait_while(slot, |s| !s.critic_done) else {
                    return;
                };
                if slot.result.is_none() {
                    let stats = slot.stats;
                    slot.result = Some(slot.agent.actor_job(i, shared, stats));
                }
            }
        }
    };
    let panicked = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..workers).map(|_| scope.spawn(work)).collect();
        work();
        handles
            .into_iter()
            .map(|h| h.join().is_err())
            .fold(false, |a, b| a | b)
    });
    slots
        .into_iter()
        .map(
            |(lock, _)| match lock.into_inner().ok().and_then(|s| s.result) {
                Some(r) if !panicked => r,
                _ => Err(RlError::Diverged("an update thread panicked")),
            },
        )
        .collect()
}

/// Reshapes `m` to `rows × cols` when it has another shape (its values are then zero).
fn resize(m: &mut DMatrix<f32>, rows: usize, cols: usize) {
    if m.shape() != (rows, cols) {
        *m = DMatrix::zeros(rows, cols);
    }
}

/// The transition being built: the joint observation and action of the last explored `act`.
#[derive(Debug, Clone)]
struct Pending {
    obs: Vec<f32>,
    actions: Vec<f32>,
}

/// A MADDPG learner for `N` agents (see the module docs). Drive it through [`MultiAgent`].
#[derive(Debug, Clone)]
pub struct Maddpg {
    config: MaddpgConfig,
    agents: Vec<AgentNets>,
    replay: ReplayBuffer,
    pending: Option<Pending>,
    env_steps: u64,
    updates: u64,
    /// Batches drawn (each its `Shared::batch_id`).
    batches: u64,
    slots: Vec<usize>,
    batch: Batch,
    current_in: DMatrix<f32>,
    next_in: DMatrix<f32>,
    /// One column of one agent's observation, for acting.
    act_in: DMatrix<f32>,
    /// The target actors' inputs and workspace (step 1).
    target_obs: DMatrix<f32>,
    /// One target actor's actions `tanh(μ'_j(o'_j))` (`action_dim × B`).
    target_action: Vec<f32>,
    target_ws: Workspace<f32>,
    /// The exploration noise of the joint action.
    noise: NoiseProcess,
}

impl Maddpg {
    /// A learner with fresh networks (Glorot-uniform weights from `rng`, zero biases, targets
    /// equal to the networks) and an empty replay buffer.
    /// Errors: [`RlError::InvalidConfig`] for settings out of range.
    pub fn new(config: MaddpgConfig, rng: &mut dyn RngCore) -> Result<Self, RlError> {
        config.validate()?;
        let mut agents = Vec::with_capacity(config.num_agents);
        for _ in 0..config.num_agents {
            agents.push(AgentNets::new(&config, rng)?);
        }
        let replay = ReplayBuffer::new(
            config.buffer_capacity,
            config.num_agents,
            config.joint_obs(),
            config.joint_action(),
        )?;
        Ok(Self {
            agents,
            replay,
            pending: None,
            env_steps: 0,
            updates: 0,
            batches: 0,
            slots: Vec::new(),
            batch: Batch::new(),
            current_in: DMatrix::zeros(0, 0),
            next_in: DMatrix::zeros(0, 0),
            act_in: DMatrix::zeros(config.obs_dim, 1),
            target_obs: DMatrix::zeros(0, 0),
            target_action: Vec::new(),
            target_ws: Workspace::new(),
            noise: NoiseProcess::new(config.exploration, config.joint_action())?,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &MaddpgConfig {
        &self.config
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The replay buffer, mutable (HER adds its transitions through
    /// [`OffPolicyMultiAgent::store_transition`] instead).
    pub fn replay_mut(&mut self) -> &mut ReplayBuffer {
        &mut self.replay
    }

    /// Agent `i`'s actor μ_i (pre-tanh output), if there is an agent `i`.
    pub fn actor(&self, i: usize) -> Option<&Mlp<f32>> {
        self.agents.get(i).map(|a| &a.actor)
    }

    /// Agent `i`'s critic Q_i, if there is an agent `i`.
    pub fn critic(&self, i: usize) -> Option<&Mlp<f32>> {
        self.agents.get(i).map(|a| &a.critic)
    }

    /// Agent `i`'s target actor and target critic, if there is an agent `i`.
    pub fn targets(&self, i: usize) -> Option<(&Mlp<f32>, &Mlp<f32>)> {
        self.agents
            .get(i)
            .map(|a| (&a.target_actor, &a.target_critic))
    }

    /// Environment steps observed so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Updates run so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Checks per-agent observations: the agent count (a wrong one is a wrong length of the
    /// `list`), each agent's length and finiteness (`what`, with the agent).
    fn check_obs(
        &self,
        what: &'static str,
        list: &'static str,
        obs: &[Vec<f32>],
    ) -> Result<(), RlError> {
        let c = &self.config;
        if obs.len() != c.num_agents {
            return Err(RlError::WrongLength {
                what: list,
                agent: None,
                expected: c.num_agents,
                got: obs.len(),
            });
        }
        for (i, o) in obs.iter().enumerate() {
            check_agent_vector(what, Some(i), o, c.obs_dim)?;
        }
        Ok(())
    }

    /// One update (steps 1–5 of the module docs) on a batch drawn from `rng`, regardless of
    /// the schedule. On an error no network of the failing agent changes; agents that had
    /// already stepped keep their step and no target moves.
    /// Errors: [`RlError::BadInput`] for an empty buffer, [`RlError::Diverged`] when a step
    /// would leave non-finite parameters (rolled back).
    pub fn update(&mut self, rng: &mut dyn RngCore) -> Result<UpdateStats, RlError> {
        self.prepare_batch(rng)?;
        self.step_agents()
    }

    /// Step 1: draws a batch and builds the critics' inputs `[x; a]` and `[x'; a']`.
    fn prepare_batch(&mut self, rng: &mut dyn RngCore) -> Result<(), RlError> {
        let c = &self.config;
        self.replay
            .sample_slots(c.batch_size, rng, &mut self.slots)?;
        self.replay.gather(&self.slots, &mut self.batch)?;
        self.batches += 1;
        let b = self.batch.len();
        let (jo, ja, od, ad) = (c.joint_obs(), c.joint_action(), c.obs_dim, c.action_dim);

        // Critic inputs: [x; a] and [x'; a'] per sample.
        resize(&mut self.current_in, jo + ja, b);
        resize(&mut self.next_in, jo + ja, b);
        for (dst, (x, a)) in self
            .current_in
            .as_mut_slice()
            .chunks_exact_mut(jo + ja)
            .zip(
                self.batch
                    .obs
                    .as_slice()
                    .chunks_exact(jo)
                    .zip(self.batch.actions.as_slice().chunks_exact(ja)),
            )
        {
            dst[..jo].copy_from_slice(x);
            dst[jo..].copy_from_slice(a);
        }
        resize(&mut self.target_obs, od, b);
        for (j, agent) in self.agents.iter().enumerate() {
            for (dst, src) in self
                .target_obs
                .as_mut_slice()
                .chunks_exact_mut(od)
                .zip(self.batch.next_obs.as_slice().chunks_exact(jo))
            {
                dst.copy_from_slice(&src[j * od..(j + 1) * od]);
            }
            agent
                .target_actor
                .predict(&self.target_obs, &mut self.target_ws)?;
            self.target_action.clear();
            self.target_action
                .extend_from_slice(self.target_ws.output_slice().unwrap_or(&[]));
            tanh_in_place(&mut self.target_action);
            for ((dst, x), acol) in self
                .next_in
                .as_mut_slice()
                .chunks_exact_mut(jo + ja)
                .zip(self.batch.next_obs.as_slice().chunks_exact(jo))
                .zip(self.target_action.chunks_exact(ad))
            {
                if j == 0 {
                    dst[..jo].copy_from_slice(x);
                }
                dst[jo + j * ad..jo + (j + 1) * ad].copy_from_slice(acol);
            }
        }
        Ok(())
    }

    /// Steps 2–5 on the prepared batch.
    fn step_agents(&mut self) -> Result<UpdateStats, RlError> {
        let shared = Shared {
            config: &self.config,
            batch: &self.batch,
            current_in: &self.current_in,
            next_in: &self.next_in,
            batch_id: self.batches,
        };
        let workers = self.config.threads.min(2 * self.agents.len());
        let results: Vec<Result<AgentStats, RlError>> = if workers <= 1 {
            self.agents
                .iter_mut()
                .enumerate()
                .map(|(i, a)| a.gradient_steps(i, &shared))
                .collect()
        } else {
            step_on_threads(&mut self.agents, &shared, workers)
        };
        let mut all = Vec::with_capacity(results.len());
        for r in results {
            all.push(r?);
        }
        let tau = self.config.tau as f32;
        for agent in &mut self.agents {
            agent.soft_update_targets(tau)?;
        }
        self.updates += 1;

        let n = all.len() as f64;
        let mean = |f: fn(&AgentStats) -> f64| all.iter().map(f).sum::<f64>() / n;
        Ok(UpdateStats {
            values: vec![
                ("losses/critic", mean(|s| s.critic_loss)),
                ("losses/actor", mean(|s| s.actor_loss)),
                ("losses/q_values", mean(|s| s.q_mean)),
                ("charts/critic_grad_norm", mean(|s| s.critic_grad_norm)),
                ("charts/actor_grad_norm", mean(|s| s.actor_grad_norm)),
                ("charts/updates", self.updates as f64),
                ("charts/replay_size", self.replay.len() as f64),
            ],
        })
    }

    /// [`MultiAgent::observe`]: store the transition, then update when the schedule says so.
    fn observe_impl(
        &mut self,
        rewards: &[f32],
        next_obs: &[Vec<f32>],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        self.check_obs(
            "next observation",
            "next observation list (one per agent)",
            next_obs,
        )?;
        let pending = self.pending.take().ok_or(RlError::NoExploredAct)?;
        let next: Vec<f32> = next_obs.iter().flatten().copied().collect();
        let pushed = self.replay.push(Transition {
            obs: &pending.obs,
            actions: &pending.actions,
            rewards,
            next_obs: &next,
            terminated,
            truncated,
        });
        if let Err(e) = pushed {
            // Keep the transition pending so that a corrected observe can follow.
            self.pending = Some(pending);
            return Err(e);
        }
        self.env_steps += 1;
        if terminated || truncated {
            // The next explored act starts a new episode.
            self.noise.reset();
        }
        let due = self.env_steps.is_multiple_of(self.config.update_every);
        let warm = self.replay.len() >= self.config.learning_starts.max(1);
        if due && warm {
            return self.update(rng).map(Some);
        }
        Ok(None)
    }
}

impl MultiAgent for Maddpg {
    /// `tanh(μ_i(o_i))` per agent, plus the exploration noise's next value, clipped to
    /// `[-1, 1]`, when `explore` (which also remembers the observation and action for the next
    /// `observe`).
    fn act(
        &mut self,
        obs: &[Vec<f32>],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Vec<f32>>, RlError> {
        self.check_obs("observation", "observation list (one per agent)", obs)?;
        let mut actions = Vec::with_capacity(obs.len());
        for (agent, o) in self.agents.iter_mut().zip(obs) {
            self.act_in.as_mut_slice().copy_from_slice(o);
            let u = agent.actor.forward(&self.act_in, &mut agent.actor_ws)?;
            let mut a: Vec<f32> = u.iter().copied().collect();
            tanh_in_place(&mut a);
            actions.push(a);
        }
        if explore {
            let noise = self.noise.sample(rng);
            for (a, z) in actions.iter_mut().flatten().zip(noise) {
                *a = (*a + z).clamp(-1.0, 1.0);
            }
            self.pending = Some(Pending {
                obs: obs.iter().flatten().copied().collect(),
                actions: actions.iter().flatten().copied().collect(),
            });
        }
        Ok(actions)
    }

    fn observe(
        &mut self,
        rewards: &[f32],
        next_obs: &[Vec<f32>],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        self.observe_impl(rewards, next_obs, terminated, truncated, rng)
    }
}

/// HER's hook: a relabelled transition goes straight into the replay buffer (no environment
/// step is counted, no update runs; the next scheduled update may sample it).
impl OffPolicyMultiAgent for Maddpg {
    fn store_transition(&mut self, transition: Transition<'_>) -> Result<(), RlError> {
        self.replay.push(transition).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::env::coop_nav::{CoopNav, CoopNavConfig};
    use crate::nn::standard_normal;
    use crate::nn::{clip_grad_norm, grad_norm};
    use crate::rl::common::testenv::assert_multi_refusals_change_nothing;
    use gene_core::rng::unit_f64;

    /// A small learner for `n` agents with `obs_dim` observations.
    fn small_config(n: usize, obs_dim: usize) -> MaddpgConfig {
        MaddpgConfig {
            num_agents: n,
            obs_dim,
            action_dim: 2,
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            batch_size: 64,
            buffer_capacity: 10_000,
            update_every: 10,
            learning_starts: 200,
            ..MaddpgConfig::default()
        }
    }

    /// Fills the buffer with `count` transitions of standard normal values.
    fn fill_random(learner: &mut Maddpg, count: usize, rng: &mut Pcg64Mcg) {
        let c = learner.config().clone();
        let mut v =
            |len: usize| -> Vec<f32> { (0..len).map(|_| standard_normal(rng) as f32).collect() };
        for _ in 0..count {
            let (obs, next, rewards) = (v(c.joint_obs()), v(c.joint_obs()), v(c.num_agents));
            let actions: Vec<f32> = v(c.joint_action()).iter().map(|a| a.tanh()).collect();
            learner
                .replay_mut()
                .push(Transition {
                    obs: &obs,
                    actions: &actions,
                    rewards: &rewards,
                    next_obs: &next,
                    terminated: false,
                    truncated: false,
                })
                .unwrap();
        }
    }

    /// Mean of `Q_i(x, a_1 .. tanh(μ_i(o_i)) .. a_N)` over the prepared batch.
    fn policy_q(learner: &Maddpg, i: usize) -> f64 {
        let c = learner.config();
        let agent = &learner.agents[i];
        let mut input = learner.current_in.clone();
        let mut own = DMatrix::<f32>::zeros(c.obs_dim, learner.batch.len());
        for j in 0..learner.batch.len() {
            for k in 0..c.obs_dim {
                own[(k, j)] = learner.batch.obs[(i * c.obs_dim + k, j)];
            }
        }
        let mut ws = Workspace::new();
        let u = agent.actor.forward(&own, &mut ws).unwrap().clone_owned();
        for j in 0..learner.batch.len() {
            for k in 0..c.action_dim {
                input[(c.joint_obs() + i * c.action_dim + k, j)] = u[(k, j)].tanh();
            }
        }
        let q = agent.critic.forward(&input, &mut ws).unwrap();
        q.iter().map(|&v| f64::from(v)).sum::<f64>() / q.len() as f64
    }

    /// Every parameter of every network, as bits.
    fn all_bits(learner: &Maddpg) -> Vec<u32> {
        learner
            .agents
            .iter()
            .flat_map(|a| {
                [&a.actor, &a.critic, &a.target_actor, &a.target_critic]
                    .into_iter()
                    .flat_map(|n| n.params().iter().map(|p| p.to_bits()))
            })
            .collect()
    }

    #[test]
    fn config_for_coop_nav_has_its_sizes_and_table_3_defaults() {
        let env = CoopNav::new(CoopNavConfig::default()).unwrap();
        let config = MaddpgConfig::for_env(&env).unwrap();
        assert_eq!(config, MaddpgConfig::default());
        assert_eq!(
            (config.num_agents, config.obs_dim, config.action_dim),
            (3, 14, 2)
        );
        let learner = Maddpg::new(config, &mut Pcg64Mcg::new(0)).unwrap();
        // Centralised critic: 3 observations of 14 and 3 actions of 2.
        assert_eq!(learner.critic(0).unwrap().sizes(), [48, 64, 64, 1]);
        assert_eq!(learner.actor(2).unwrap().sizes(), [14, 64, 64, 2]);
        assert_eq!(learner.replay().capacity(), 1_000_000);
        // No weight sharing: every agent's networks are their own draws.
        assert_ne!(
            learner.actor(0).unwrap().params(),
            learner.actor(1).unwrap().params()
        );
        let (target_actor, target_critic) = learner.targets(1).unwrap();
        assert_eq!(target_actor, learner.actor(1).unwrap());
        assert_eq!(target_critic, learner.critic(1).unwrap());
    }

    #[test]
    fn clip_per_tensor_gives_the_bits_of_the_norm_then_each_tensors_clip() {
        let mut rng = Pcg64Mcg::new(29);
        let net = Mlp::<f32>::new(
            &[48, 64, 64, 1],
            &[Activation::Relu, Activation::Relu, Activation::Identity],
            Init::Auto,
            &mut rng,
        )
        .unwrap();
        for (scale, max_norm) in [(1e-3f32, 0.5f32), (1.0, 0.5), (10.0, 0.5), (1.0, 1e3)] {
            let grad: Vec<f32> = (0..net.num_params())
                .map(|_| scale * (crate::nn::standard_normal(&mut rng) as f32))
                .collect();
            // The two passes it replaces.
            let mut want = grad.clone();
            let want_norm = grad_norm(&[&want]);
            for l in 0..net.num_layers() {
                let range = net.layer_range(l).unwrap();
                let (w, b) = want[range].split_at_mut(net.sizes()[l] * net.sizes()[l + 1]);
                clip_grad_norm(w, max_norm).unwrap();
                clip_grad_norm(b, max_norm).unwrap();
            }
            let mut got = grad.clone();
            let norm = clip_per_tensor(&net, &mut got, max_norm).unwrap();
            assert_eq!(norm.to_bits(), want_norm.to_bits());
            assert!(
                got.iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
        // The errors of the per-tensor clip: a bad bound, and a NaN in layer 1's bias (index
        // within that tensor), with the tensors before it clipped.
        let mut g = vec![1.0f32; net.num_params()];
        assert!(matches!(
            clip_per_tensor(&net, &mut g, 0.0),
            Err(NnError::InvalidHyperparameter(_))
        ));
        let bias1 = net.layer_range(1).unwrap().start + 64 * 64;
        g[bias1 + 3] = f32::NAN;
        assert!(matches!(
            clip_per_tensor(&net, &mut g, 0.5),
            Err(NnError::NonFinite { index: 3, .. })
        ));
        assert!(g[0] < 1.0, "the tensors before the failing one are clipped");
    }

    #[test]
    fn soft_update_is_polyak_averaging() {
        // In the learner: after one update each target is τ·(new) + (1 − τ)·(old target).
        let mut rng = Pcg64Mcg::new(3);
        let mut learner = Maddpg::new(small_config(2, 4), &mut rng).unwrap();
        fill_random(&mut learner, 300, &mut rng);
        let old: Vec<f32> = learner.targets(1).unwrap().1.params().to_vec();
        learner.update(&mut rng).unwrap();
        let new = learner.critic(1).unwrap().params();
        let target = learner.targets(1).unwrap().1.params();
        assert_ne!(target, &old[..]);
        for ((t, n), o) in target.iter().zip(new).zip(&old) {
            assert_eq!(*t, 0.01 * n + 0.99 * o);
        }
    }

    #[test]
    fn actor_step_increases_the_critics_value_of_the_policy() {
        let mut rng = Pcg64Mcg::new(17);
        let config = MaddpgConfig {
            actor_lr: 1e-3,
            action_reg: 0.0,
            ..small_config(3, 5)
        };
        let mut learner = Maddpg::new(config, &mut rng).unwrap();
        fill_random(&mut learner, 500, &mut rng);
        // A few full updates first, so that the critic is not at its initialisation.
        for _ in 0..20 {
            learner.update(&mut rng).unwrap();
        }
        learner.prepare_batch(&mut rng).unwrap();
        for i in 0..3 {
            let before = policy_q(&learner, i);
            let shared = Shared {
                config: &learner.config,
                batch: &learner.batch,
                current_in: &learner.current_in,
                next_in: &learner.next_in,
                batch_id: learner.batches,
            };
            let mut stats = AgentStats::default();
            let critic = learner.agents[i].critic.clone();
            learner.agents[i]
                .actor_step(i, &shared, &mut stats)
                .unwrap();
            // The actor loss is −Q of the policy before the step; the critic is untouched.
            assert!((stats.actor_loss + before).abs() < 1e-4 * (1.0 + before.abs()));
            assert_eq!(learner.agents[i].critic, critic);
            let after = policy_q(&learner, i);
            assert!(
                after > before,
                "agent {i}: Q(s, μ(o)) {before} → {after} after one actor step"
            );
        }
    }

    #[test]
    fn same_seed_gives_the_same_bits_on_any_thread_count() {
        let run = |seed: u64, threads: usize| {
            let mut rng = Pcg64Mcg::new(u128::from(seed));
            let mut env = CoopNav::new(CoopNavConfig {
                num_agents: 2,
                ..CoopNavConfig::default()
            })
            .unwrap();
            let config = MaddpgConfig {
                threads,
                ..small_config(2, 10)
            };
            let mut learner = Maddpg::new(config, &mut rng).unwrap();
            let mut obs = env.reset(Some(seed));
            let mut updates = 0;
            for _ in 0..600 {
                let actions = learner.act(&obs, true, &mut rng).unwrap();
                let step = env.step(&actions).unwrap();
                let (term, trunc) = (step.terminations[0], step.truncations[0]);
                let stats = learner
                    .observe(&step.rewards, &step.observations, term, trunc, &mut rng)
                    .unwrap();
                updates += usize::from(stats.is_some());
                obs = if term || trunc {
                    env.reset(None)
                } else {
                    step.observations
                };
            }
            assert_eq!(updates, 41, "updates at steps 200, 210, ..., 600");
            all_bits(&learner)
        };
        let a = run(5, 1);
        assert_eq!(a, run(5, 1));
        assert_eq!(a, run(5, 2));
        assert_ne!(a, run(6, 1));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let mut rng = Pcg64Mcg::new(1);
        let bad_configs = [
            MaddpgConfig {
                num_agents: 0,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                gamma: 1.5,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                tau: 0.0,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                actor_hidden: vec![64, 0],
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                critic_lr: f64::NAN,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                batch_size: 0,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                exploration: ExplorationNoise::Gaussian { sigma: -0.1 },
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                exploration: ExplorationNoise::OrnsteinUhlenbeck {
                    theta: 0.15,
                    sigma: 0.2,
                    dt: 0.0,
                },
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                max_grad_norm: 0.0,
                ..MaddpgConfig::default()
            },
            MaddpgConfig {
                threads: 0,
                ..MaddpgConfig::default()
            },
        ];
        for config in bad_configs {
            assert!(
                matches!(
                    Maddpg::new(config.clone(), &mut rng),
                    Err(RlError::InvalidConfig(_))
                ),
                "{config:?}"
            );
        }
        let mut learner = Maddpg::new(small_config(2, 3), &mut rng).unwrap();
        // Nothing to learn from yet, nothing acted on yet.
        assert!(matches!(
            learner.update(&mut rng),
            Err(RlError::BadInput(_))
        ));
        let good = vec![vec![0.1f32; 3]; 2];
        assert!(matches!(
            learner.observe(&[0.0, 0.0], &good, false, false, &mut rng),
            Err(RlError::NoExploredAct)
        ));
        for explore in [true, false] {
            assert!(matches!(
                learner.act(
                    &[vec![0.1; 3], vec![0.1; 3], vec![0.1; 3]],
                    explore,
                    &mut rng
                ),
                Err(RlError::WrongLength {
                    what: "observation list (one per agent)",
                    agent: None,
                    expected: 2,
                    got: 3
                })
            ));
            assert!(matches!(
                learner.act(&[vec![0.1; 3], vec![0.1; 2]], explore, &mut rng),
                Err(RlError::WrongLength {
                    what: "observation",
                    agent: Some(1),
                    expected: 3,
                    got: 2
                })
            ));
            assert!(matches!(
                learner.act(&[vec![0.1; 3], vec![0.1, f32::NAN, 0.0]], explore, &mut rng),
                Err(RlError::NonFinite {
                    what: "observation",
                    agent: Some(1),
                    index: 1
                })
            ));
        }
        // A refused act leaves nothing to observe.
        assert!(matches!(
            learner.observe(&[0.0, 0.0], &good, false, false, &mut rng),
            Err(RlError::NoExploredAct)
        ));
        let actions = learner.act(&good, true, &mut rng).unwrap();
        assert!(actions.iter().flatten().all(|a| (-1.0..=1.0).contains(a)));
        for (rewards, next) in [
            (vec![0.0, f32::NAN], good.clone()),
            (vec![0.0], good.clone()),
            (vec![0.0, 0.0], vec![vec![0.1; 3]]),
            (vec![0.0, 0.0], vec![vec![0.1; 3], vec![f32::INFINITY; 3]]),
        ] {
            assert!(matches!(
                learner.observe(&rewards, &next, false, false, &mut rng),
                Err(RlError::WrongLength { .. } | RlError::NonFinite { .. })
            ));
        }
        assert!(learner.replay().is_empty());
        // The transition stayed pending through the refusals: a correct observe stores it.
        assert_eq!(
            learner
                .observe(&[0.0, 0.0], &good, false, true, &mut rng)
                .unwrap(),
            None
        );
        assert_eq!(learner.replay().len(), 1);
        assert_eq!(learner.env_steps(), 1);
        assert!(learner.actor(2).is_none() && learner.critic(2).is_none());
    }

    #[test]
    fn ou_noise_carries_over_steps_and_restarts_with_each_episode() {
        let mut rng = Pcg64Mcg::new(12);
        let mut learner = Maddpg::new(small_config(2, 3), &mut rng).unwrap();
        assert_eq!(learner.config().exploration, ExplorationNoise::default());
        let obs = vec![vec![0.1f32; 3]; 2];
        let greedy = learner.act(&obs, false, &mut rng).unwrap().concat();
        // The same standard normals the learner will draw (nothing else draws before the
        // warm-up ends).
        let mut twin = rng.clone();
        let z: Vec<Vec<f32>> = (0..4)
            .map(|_| {
                let mut v = vec![0.0f32; 4];
                crate::nn::fill_standard_normal(&mut twin, &mut v);
                v
            })
            .collect();
        let mut offsets = Vec::new();
        for end in [false, true, false, false] {
            let explored = learner.act(&obs, true, &mut rng).unwrap().concat();
            offsets.push(
                explored
                    .iter()
                    .zip(&greedy)
                    .map(|(a, g)| a - g)
                    .collect::<Vec<f32>>(),
            );
            learner
                .observe(&[0.0, 0.0], &obs, false, end, &mut rng)
                .unwrap();
        }
        // x ← (1 − θ dt) x + σ √dt z, θ dt = 0.0015, σ √dt = 0.02; the episode ends after the
        // second step, so the third starts again from 0.
        let mut x = [0.0f32; 4];
        for (t, off) in offsets.iter().enumerate() {
            if t == 2 {
                x = [0.0; 4];
            }
            for k in 0..4 {
                x[k] = x[k] - 0.0015 * x[k] + 0.02 * z[t][k];
                assert!((off[k] - x[k]).abs() < 1e-5, "step {t}: {off:?} vs {x:?}");
            }
        }
    }

    #[test]
    fn termination_is_not_bootstrapped_and_truncation_is() {
        // One transition, reward 1, replayed alone: Q(x, a) → 1 when it terminated, and above
        // 1 (towards 1/(1 − γ)) when it was truncated.
        let fit = |terminated: bool| {
            let mut rng = Pcg64Mcg::new(8);
            let config = MaddpgConfig {
                tau: 0.1,
                actor_lr: 1e-4,
                ..small_config(2, 3)
            };
            let mut learner = Maddpg::new(config, &mut rng).unwrap();
            let obs = [0.3f32, -0.2, 0.5, 0.1, 0.4, -0.6];
            let actions = [0.2f32, -0.1, 0.4, 0.3];
            learner
                .replay_mut()
                .push(Transition {
                    obs: &obs,
                    actions: &actions,
                    rewards: &[1.0, 1.0],
                    next_obs: &obs,
                    terminated,
                    truncated: !terminated,
                })
                .unwrap();
            for _ in 0..400 {
                learner.update(&mut rng).unwrap();
            }
            let mut x = obs.to_vec();
            x.extend_from_slice(&actions);
            let x = DMatrix::from_column_slice(10, 1, &x);
            let mut ws = Workspace::new();
            learner.critic(0).unwrap().forward(&x, &mut ws).unwrap()[0]
        };
        let (q_term, q_trunc) = (fit(true), fit(false));
        println!("single transition, reward 1: Q = {q_term} terminated, {q_trunc} truncated");
        assert!((q_term - 1.0).abs() < 0.05, "terminated: Q = {q_term}");
        assert!(q_trunc > 2.0, "truncated: Q = {q_trunc}");
    }

    /// Two point agents in `[0,1]²`, each rewarded `−‖p_i − t_i‖` per step for its own
    /// target; obs_i = `[p_i, t_i − p_i, p_j − p_i]`; a step moves by `0.1·a`; 25 steps from
    /// uniform random starts.
    struct Reach {
        pos: [[f32; 2]; 2],
        steps: usize,
    }

    const TARGETS: [[f32; 2]; 2] = [[0.2, 0.8], [0.8, 0.2]];

    impl Reach {
        fn reset(&mut self, rng: &mut Pcg64Mcg) -> Vec<Vec<f32>> {
            for p in &mut self.pos {
                *p = [unit_f64(rng) as f32, unit_f64(rng) as f32];
            }
            self.steps = 0;
            self.obs()
        }

        fn obs(&self) -> Vec<Vec<f32>> {
            (0..2)
                .map(|i| {
                    let (p, q, t) = (self.pos[i], self.pos[1 - i], TARGETS[i]);
                    vec![
                        p[0],
                        p[1],
                        t[0] - p[0],
                        t[1] - p[1],
                        q[0] - p[0],
                        q[1] - p[1],
                    ]
                })
                .collect()
        }

        /// Rewards, next observations, truncated.
        fn step(&mut self, actions: &[Vec<f32>]) -> (Vec<f32>, Vec<Vec<f32>>, bool) {
            let mut rewards = Vec::new();
            for i in 0..2 {
                for k in 0..2 {
                    self.pos[i][k] = (self.pos[i][k] + 0.1 * actions[i][k]).clamp(0.0, 1.0);
                }
                let (dx, dy) = (
                    self.pos[i][0] - TARGETS[i][0],
                    self.pos[i][1] - TARGETS[i][1],
                );
                rewards.push(-(dx * dx + dy * dy).sqrt());
            }
            self.steps += 1;
            (rewards, self.obs(), self.steps == 25)
        }
    }

    /// Mean per-agent return over 20 fixed-seed episodes of `policy`.
    fn evaluate(mut policy: impl FnMut(&[Vec<f32>]) -> Vec<Vec<f32>>) -> f32 {
        let mut env = Reach {
            pos: [[0.0; 2]; 2],
            steps: 0,
        };
        let mut rng = Pcg64Mcg::new(1234);
        let mut total = 0.0;
        for _ in 0..20 {
            let mut obs = env.reset(&mut rng);
            loop {
                let (r, next, done) = env.step(&policy(&obs));
                total += r.iter().sum::<f32>() / 2.0;
                obs = next;
                if done {
                    break;
                }
            }
        }
        total / 20.0
    }

    #[test]
    fn learns_to_reach_two_targets() {
        let mut rng = Pcg64Mcg::new(2024);
        let config = MaddpgConfig {
            num_agents: 2,
            obs_dim: 6,
            action_dim: 2,
            batch_size: 256,
            update_every: 5,
            learning_starts: 1000,
            ..MaddpgConfig::default()
        };
        let mut learner = Maddpg::new(config, &mut rng).unwrap();
        let mut eval_rng = Pcg64Mcg::new(99);
        let random = evaluate(|_| {
            (0..2)
                .map(|_| {
                    (0..2)
                        .map(|_| 2.0 * unit_f64(&mut eval_rng) as f32 - 1.0)
                        .collect()
                })
                .collect()
        });
        let untrained = evaluate(|o| learner.act(o, false, &mut eval_rng).unwrap());
        let mut env = Reach {
            pos: [[0.0; 2]; 2],
            steps: 0,
        };
        let episodes = 400;
        let mut returns = Vec::new();
        for _ in 0..episodes {
            let mut obs = env.reset(&mut rng);
            let mut ret = 0.0;
            loop {
                let actions = learner.act(&obs, true, &mut rng).unwrap();
                let (r, next, truncated) = env.step(&actions);
                ret += r.iter().sum::<f32>() / 2.0;
                learner
                    .observe(&r, &next, false, truncated, &mut rng)
                    .unwrap();
                obs = next;
                if truncated {
                    break;
                }
            }
            returns.push(ret);
        }
        let trained = evaluate(|o| learner.act(o, false, &mut eval_rng).unwrap());
        let last: f32 = returns[episodes - 20..].iter().sum::<f32>() / 20.0;
        println!(
            "reach: random {random:.2}, untrained {untrained:.2}, last 20 training episodes \
             {last:.2}, trained (greedy) {trained:.2}, {} updates",
            learner.updates()
        );
        // Per-agent return over 25 steps; an agent that walks straight to its target from a
        // uniform start scores about −2.
        assert!(
            trained > -3.0 && trained > random + 4.0 && last > random + 3.0,
            "random {random:.2}, untrained {untrained:.2}, last 20 training episodes {last:.2}, \
             trained (greedy) {trained:.2}, after {} updates",
            learner.updates()
        );
    }

    #[test]
    fn a_refused_observation_is_a_typed_error_that_changes_nothing() {
        let make = || {
            let config = MaddpgConfig {
                learning_starts: 100,
                ..small_config(2, 10)
            };
            Maddpg::new(config, &mut Pcg64Mcg::new(8)).unwrap()
        };
        let (mut a, mut b) = (make(), make());
        let updates = assert_multi_refusals_change_nothing(&mut a, &mut b, 2, 150);
        assert_eq!(updates, 6, "updates at steps 100, 110, ..., 150");
        assert_eq!(all_bits(&a), all_bits(&b));
    }
}
