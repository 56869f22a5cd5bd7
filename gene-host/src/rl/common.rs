//! Pieces PPO and TRPO share, written once: the diagonal Gaussian policy (mean from an MLP,
//! state-independent learned log-std), its log-density, entropy and KL, generalised advantage
//! estimation (Schulman et al., 2016), running observation statistics, advantage
//! normalisation, the on-policy rollout buffer, the pending transition of
//! [`crate::rl::Agent`], what PPO and TRPO hold and do alike ([`OnPolicyCore`]: acting,
//! observing, policy copies, the divergence check), input checks, and a soft (Polyak) target
//! update for off-policy learners.

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::RlError;
use crate::nn::{Activation, Init, Mlp, Workspace, fill_standard_normal, first_non_finite};

/// `½ ln(2π)`, the constant of a unit Gaussian's log-density.
pub const HALF_LN_TWO_PI: f64 = 0.918_938_533_204_672_7;

/// A multilayer perceptron `in → hidden… → out` with ReLU hidden layers and a linear output,
/// He-initialised; the output layer's weights are scaled by `output_scale` (0.01 for a policy
/// mean, as CleanRL does, so the first policy is close to `N(0, σ²)`; 1 for a critic).
pub fn relu_mlp(
    input: usize,
    hidden: &[usize],
    output: usize,
    output_scale: f32,
    rng: &mut dyn RngCore,
) -> Result<Mlp<f32>, RlError> {
    let mut sizes = Vec::with_capacity(hidden.len() + 2);
    sizes.push(input);
    sizes.extend_from_slice(hidden);
    sizes.push(output);
    let mut acts = vec![Activation::Relu; hidden.len()];
    acts.push(Activation::Identity);
    let mut net = Mlp::new(&sizes, &acts, Init::Auto, &mut &mut *rng)?;
    let last = net.num_layers() - 1;
    let range = net.layer_range(last).expect("the last layer exists");
    let weights = sizes[last] * output;
    for w in &mut net.params_mut()[range.start..range.start + weights] {
        *w *= output_scale;
    }
    Ok(net)
}

/// Checks that a reward is finite ([`RlError::NonFinite`], value 0, otherwise).
pub fn check_reward(reward: f32) -> Result<(), RlError> {
    check_vector("reward", &[reward], 1)
}

/// Checks that `x` has `expected` finite components: [`RlError::WrongLength`], then
/// [`RlError::NonFinite`] at the first bad one, named `what`.
pub fn check_vector(what: &'static str, x: &[f32], expected: usize) -> Result<(), RlError> {
    check_agent_vector(what, None, x, expected)
}

/// [`check_vector`] for a vector of one agent (`Some(i)`) of a multi-agent learner.
pub fn check_agent_vector(
    what: &'static str,
    agent: Option<usize>,
    x: &[f32],
    expected: usize,
) -> Result<(), RlError> {
    if x.len() != expected {
        return Err(RlError::WrongLength {
            what,
            agent,
            expected,
            got: x.len(),
        });
    }
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(RlError::NonFinite { what, agent, index }),
        None => Ok(()),
    }
}

/// `n` samples of `dim` values each, stored sample after sample, as a `dim × n` matrix
/// (samples are columns, as [`crate::nn`] wants).
pub fn columns(data: &[f32], dim: usize) -> DMatrix<f32> {
    DMatrix::from_column_slice(dim, data.len() / dim, data)
}

/// The log-density of `action` under `N(mean, diag(exp(log_std))²)`, accumulated in `f64`.
pub fn gaussian_log_prob(action: &[f32], mean: &[f32], log_std: &[f32]) -> f64 {
    let mut lp = 0.0;
    for j in 0..action.len() {
        let s = f64::from(log_std[j]);
        let z = (f64::from(action[j]) - f64::from(mean[j])) * (-s).exp();
        lp -= 0.5 * z * z + s + HALF_LN_TWO_PI;
    }
    lp
}

/// The entropy of a diagonal Gaussian, `Σ (log σ_j + ½ ln(2πe))`.
pub fn gaussian_entropy(log_std: &[f32]) -> f64 {
    log_std
        .iter()
        .map(|&s| f64::from(s) + HALF_LN_TWO_PI + 0.5)
        .sum()
}

/// `KL(p ‖ q)` between diagonal Gaussians `p = N(mean_p, σ_p²)` and `q = N(mean_q, σ_q²)`:
/// `Σ_j log(σ_q/σ_p) + (σ_p² + (μ_p − μ_q)²) / (2σ_q²) − ½`.
pub fn gaussian_kl(mean_p: &[f32], log_std_p: &[f32], mean_q: &[f32], log_std_q: &[f32]) -> f64 {
    let mut kl = 0.0;
    for j in 0..mean_p.len() {
        let (sp, sq) = (f64::from(log_std_p[j]), f64::from(log_std_q[j]));
        let d = f64::from(mean_p[j]) - f64::from(mean_q[j]);
        kl += sq - sp + ((2.0 * sp).exp() + d * d) * 0.5 * (-2.0 * sq).exp() - 0.5;
    }
    kl
}

/// The mean `KL(old ‖ new)` over a batch: `means_*` hold `act_dim` values per sample.
pub fn mean_batch_kl(
    means_old: &[f32],
    log_std_old: &[f32],
    means_new: &[f32],
    log_std_new: &[f32],
) -> f64 {
    let d = log_std_old.len();
    let n = means_old.len() / d;
    let total: f64 = means_old
        .chunks_exact(d)
        .zip(means_new.chunks_exact(d))
        .map(|(mo, mn)| gaussian_kl(mo, log_std_old, mn, log_std_new))
        .sum();
    total / n as f64
}

/// `net(x)` on a batch, as a column-major slice (`out` values per sample).
pub fn forward<'w>(
    net: &Mlp<f32>,
    x: &DMatrix<f32>,
    ws: &'w mut Workspace<f32>,
) -> Result<&'w [f32], RlError> {
    net.forward(x, ws)?;
    ws.output_slice()
        .ok_or(RlError::Nn(crate::nn::NnError::NoForwardPass))
}

/// A diagonal Gaussian policy: the mean is an MLP of the observation, the log standard
/// deviations are learned parameters that do not depend on the state.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianPolicy {
    /// The mean network, `obs_dim → hidden… → act_dim`.
    pub mean: Mlp<f32>,
    /// One log standard deviation per action component.
    pub log_std: Vec<f32>,
}

impl GaussianPolicy {
    /// A policy with ReLU hidden layers `hidden`, a near-zero initial mean and
    /// `log_std = init_log_std` in every component.
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        init_log_std: f32,
        rng: &mut dyn RngCore,
    ) -> Result<Self, RlError> {
        Ok(Self {
            mean: relu_mlp(obs_dim, hidden, act_dim, 0.01, rng)?,
            log_std: vec![init_log_std; act_dim],
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.mean.input_dim()
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Parameters in the flat order `[mean network…, log_std…]`.
    pub fn num_params(&self) -> usize {
        self.mean.num_params() + self.log_std.len()
    }

    /// All parameters, flat: the mean network's (gene-core order), then `log_std`.
    pub fn flat_params(&self) -> Vec<f32> {
        let mut p = self.mean.params().to_vec();
        p.extend_from_slice(&self.log_std);
        p
    }

    /// Overwrite all parameters from [`GaussianPolicy::flat_params`] order.
    pub fn set_flat_params(&mut self, p: &[f32]) -> Result<(), RlError> {
        let m = self.mean.num_params();
        check_vector("policy parameters", p, self.num_params())?;
        self.mean.set_params(&p[..m])?;
        self.log_std.copy_from_slice(&p[m..]);
        Ok(())
    }

    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        first_non_finite(self.mean.params()).is_none() && first_non_finite(&self.log_std).is_none()
    }

    /// The means for a batch of observations (`obs_dim × n`), written into `out`
    /// (`act_dim` values per sample).
    pub fn means_into(
        &self,
        obs: &DMatrix<f32>,
        ws: &mut Workspace<f32>,
        out: &mut Vec<f32>,
    ) -> Result<(), RlError> {
        let y = forward(&self.mean, obs, ws)?;
        out.clear();
        out.extend_from_slice(y);
        Ok(())
    }

    /// Draws an action for one observation: `(unclipped action, its log-density, mean)`.
    pub fn sample(
        &self,
        obs: &[f32],
        ws: &mut Workspace<f32>,
        rng: &mut dyn RngCore,
    ) -> Result<(Vec<f32>, f64, Vec<f32>), RlError> {
        let x = columns(obs, obs.len());
        let mean = forward(&self.mean, &x, ws)?.to_vec();
        let mut noise = vec![0.0f32; self.act_dim()];
        fill_standard_normal(&mut &mut *rng, &mut noise);
        let action: Vec<f32> = (0..self.act_dim())
            .map(|j| mean[j] + self.log_std[j].exp() * noise[j])
            .collect();
        let lp = gaussian_log_prob(&action, &mean, &self.log_std);
        Ok((action, lp, mean))
    }
}

/// [`crate::rl::Agent::act`] of a Gaussian-policy learner (PPO, TRPO) up to the map into the
/// action space: checks `obs` (nothing is drawn or changed when it is refused), normalises it
/// by `obs_stats`, and gives a sample, which `pending` keeps for the following `observe`, when
/// `explore`, the mean otherwise.
pub fn gaussian_act(
    policy: &GaussianPolicy,
    obs_stats: Option<&RunningMeanStd>,
    obs: &[f32],
    explore: bool,
    ws: &mut Workspace<f32>,
    rng: &mut dyn RngCore,
    pending: &mut Option<Pending>,
) -> Result<Vec<f32>, RlError> {
    check_vector("observation", obs, policy.obs_dim())?;
    let mut x = obs.to_vec();
    if let Some(stats) = obs_stats {
        stats.normalize(&mut x);
    }
    if !explore {
        return Ok(forward(&policy.mean, &columns(&x, x.len()), ws)?.to_vec());
    }
    let (action, log_prob, _) = policy.sample(&x, ws, rng)?;
    *pending = Some(Pending {
        obs: obs.to_vec(),
        action: action.clone(),
        log_prob,
    });
    Ok(action)
}

/// The shape of an [`OnPolicyCore`]: its networks, statistics and batch.
#[derive(Debug, Clone, Copy)]
pub struct OnPolicyShape<'a> {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The policy mean's hidden layers.
    pub actor_hidden: &'a [usize],
    /// The critic's hidden layers.
    pub critic_hidden: &'a [usize],
    /// The policy's initial log-std in every component.
    pub init_log_std: f32,
    /// Whether the critic's output layer starts at zero (else He-initialised like the rest).
    pub zero_init_critic: bool,
    /// Whether observations are normalised by running statistics.
    pub normalize_obs: bool,
    /// Transitions per update.
    pub batch: usize,
    /// The map of a Gaussian sample (or mean) into the action space ([`clip_unit`] or
    /// [`squash_unit`]).
    pub to_env: fn(&[f32]) -> Vec<f32>,
}

/// What the on-policy Gaussian learners (PPO, TRPO) hold besides their optimisers, and the
/// part of [`crate::rl::Agent`] they share: the policy and the critic `V(s)`, the running
/// observation statistics, the rollout of the next update, the pending transition, the update
/// count and the networks' workspaces. Each learner's update reads and writes the fields.
#[derive(Debug, Clone)]
pub struct OnPolicyCore {
    /// The policy.
    pub policy: GaussianPolicy,
    /// The critic `V(s)`.
    pub critic: Mlp<f32>,
    /// Running observation statistics (when observations are normalised).
    pub obs_stats: Option<RunningMeanStd>,
    /// Transitions waiting for the next update.
    pub buffer: RolloutBuffer,
    /// What the last explored act left for the following `observe`.
    pub pending: Option<Pending>,
    /// Updates run so far.
    pub updates: u64,
    /// The policy mean's workspace.
    pub actor_ws: Workspace<f32>,
    /// The critic's workspace.
    pub critic_ws: Workspace<f32>,
    batch: usize,
    to_env: fn(&[f32]) -> Vec<f32>,
}

impl OnPolicyCore {
    /// Fresh networks of `shape`, the policy's drawn from `rng` before the critic's.
    pub fn new(shape: OnPolicyShape<'_>, rng: &mut dyn RngCore) -> Result<Self, RlError> {
        let policy = GaussianPolicy::new(
            shape.obs_dim,
            shape.actor_hidden,
            shape.act_dim,
            shape.init_log_std,
            rng,
        )?;
        let critic_scale = if shape.zero_init_critic { 0.0 } else { 1.0 };
        let critic = relu_mlp(shape.obs_dim, shape.critic_hidden, 1, critic_scale, rng)?;
        Ok(Self {
            policy,
            critic,
            obs_stats: shape
                .normalize_obs
                .then(|| RunningMeanStd::new(shape.obs_dim)),
            buffer: RolloutBuffer::new(shape.obs_dim, shape.act_dim, shape.batch),
            pending: None,
            updates: 0,
            actor_ws: Workspace::new(),
            critic_ws: Workspace::new(),
            batch: shape.batch,
            to_env: shape.to_env,
        })
    }

    /// [`crate::rl::Agent::act`]: [`gaussian_act`], then the map into the action space.
    pub fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f32>, RlError> {
        let u = gaussian_act(
            &self.policy,
            self.obs_stats.as_ref(),
            obs,
            explore,
            &mut self.actor_ws,
            rng,
            &mut self.pending,
        )?;
        Ok((self.to_env)(&u))
    }

    /// [`crate::rl::Agent::observe`] up to the update: stores the pending transition with
    /// `reward` and `next_obs`, and says whether the batch is full (the caller then updates).
    /// A refused reward or observation leaves the transition pending, so that a corrected
    /// `observe` can follow (as MADDPG's does).
    pub fn observe(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<bool, RlError> {
        if self.pending.is_none() {
            return Err(RlError::NoExploredAct);
        }
        check_reward(reward)?;
        check_vector("next observation", next_obs, self.policy.obs_dim())?;
        let pending = self.pending.take().ok_or(RlError::NoExploredAct)?;
        self.buffer
            .push(&pending, reward, next_obs, (terminated, truncated));
        Ok(self.buffer.len() >= self.batch)
    }

    /// [`crate::rl::Agent::actor`]: a frozen copy of the exploring policy.
    pub fn actor(&self) -> GaussianActor {
        GaussianActor::new(&self.policy, self.obs_stats.as_ref(), self.to_env)
    }

    /// [`crate::rl::Agent::take_acted`]: a copy's explored act becomes the pending one.
    pub fn take_acted(&mut self, acted: Pending) {
        self.pending = Some(acted);
    }

    /// `obs` (samples of `obs_dim` values) as the networks see it: normalised by the running
    /// statistics when observations are normalised.
    pub fn normalized(&self, obs: &[f32]) -> Vec<f32> {
        let mut x = obs.to_vec();
        if let Some(stats) = &self.obs_stats {
            stats.normalize(&mut x);
        }
        x
    }

    /// An update's outcome as the learners report it: a non-finite gradient, or non-finite
    /// networks after an update that succeeded, is [`RlError::Diverged`] (the caller then
    /// rolls back); a success counts as an update.
    pub fn judge(
        &mut self,
        result: Result<crate::rl::UpdateStats, RlError>,
    ) -> Result<crate::rl::UpdateStats, RlError> {
        let finite = self.policy.is_finite() && first_non_finite(self.critic.params()).is_none();
        let result = match result {
            Ok(_) if !finite => Err(RlError::Diverged("non-finite parameters after the update")),
            Err(RlError::Nn(crate::nn::NnError::NonFinite { .. })) => {
                Err(RlError::Diverged("non-finite gradient"))
            }
            other => other,
        };
        if result.is_ok() {
            self.updates += 1;
        }
        result
    }
}

/// A frozen copy of a Gaussian-policy learner's exploring policy (PPO, TRPO): the policy, the
/// observation statistics and the map into the action space as they were when it was taken.
/// It acts through `&self`, so several threads can step several envs with one copy, each with
/// its own workspace and RNG; what an explored act returns goes back to the learner with
/// [`crate::rl::Agent::observe_acted`] (the vectorised rollouts of
/// [`crate::experiment::rollout`]).
#[derive(Debug, Clone)]
pub struct GaussianActor {
    policy: GaussianPolicy,
    obs_stats: Option<RunningMeanStd>,
    to_env: fn(&[f32]) -> Vec<f32>,
}

impl GaussianActor {
    /// A copy of `policy` and `obs_stats`; `to_env` maps a Gaussian sample into the action
    /// space ([`clip_unit`] or [`squash_unit`]).
    pub fn new(
        policy: &GaussianPolicy,
        obs_stats: Option<&RunningMeanStd>,
        to_env: fn(&[f32]) -> Vec<f32>,
    ) -> Self {
        Self {
            policy: policy.clone(),
            obs_stats: obs_stats.cloned(),
            to_env,
        }
    }

    /// The action for `obs`, as the learner's own [`crate::rl::Agent::act`] gives it (the same
    /// bits for the same policy, observation and RNG state), and, when `explore`, the sample
    /// behind it for [`crate::rl::Agent::observe_acted`]. Errors as `act`'s (nothing drawn).
    pub fn act(
        &self,
        obs: &[f32],
        explore: bool,
        ws: &mut Workspace<f32>,
        rng: &mut dyn RngCore,
    ) -> Result<(Vec<f32>, Option<Pending>), RlError> {
        let mut pending = None;
        let u = gaussian_act(
            &self.policy,
            self.obs_stats.as_ref(),
            obs,
            explore,
            ws,
            rng,
            &mut pending,
        )?;
        Ok(((self.to_env)(&u), pending))
    }
}

/// `tanh` of every component: the squashed-Gaussian action (`a = tanh(u)`, `u` the Gaussian
/// sample). The Jacobian of `tanh` does not depend on the policy, so the PPO/TRPO ratio of
/// `u`'s densities is the ratio of the actions' densities.
pub fn squash_unit(action: &[f32]) -> Vec<f32> {
    action.iter().map(|&a| crate::nn::tanh::tanh(a)).collect()
}

/// Clamps every component into `[-1, 1]`, the action space of every env here.
pub fn clip_unit(action: &[f32]) -> Vec<f32> {
    action.iter().map(|a| a.clamp(-1.0, 1.0)).collect()
}

/// Generalised advantage estimation as an explicit reversed loop. Per transition `t`:
/// `δ_t = r_t + γ·V(s'_t)·(1 − terminated_t) − V(s_t)` (a truncated episode is bootstrapped
/// from its next observation, a terminated one is not), and
/// `A_t = δ_t + γλ·(1 − end_t)·A_{t+1}` where `end_t` is either flag (the next stored
/// transition belongs to another episode). The last stored transition has no successor, so
/// an episode cut by the batch end is bootstrapped through `V(s'_t)` alone. Writes the
/// advantages and the returns `A_t + V(s_t)` (the critic's targets).
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    gamma: f64,
    lambda: f64,
    advantages: &mut Vec<f32>,
    returns: &mut Vec<f32>,
) {
    let n = rewards.len();
    advantages.clear();
    advantages.resize(n, 0.0);
    returns.clear();
    returns.resize(n, 0.0);
    let mut next_adv = 0.0f64;
    for t in (0..n).rev() {
        let not_terminal = if terminated[t] { 0.0 } else { 1.0 };
        let continues = if terminated[t] || truncated[t] {
            0.0
        } else {
            1.0
        };
        let v = f64::from(values[t]);
        let delta = f64::from(rewards[t]) + gamma * f64::from(next_values[t]) * not_terminal - v;
        next_adv = delta + gamma * lambda * continues * next_adv;
        advantages[t] = next_adv as f32;
        returns[t] = (next_adv + v) as f32;
    }
}

/// Shifts and scales `x` to mean 0 and standard deviation 1 (statistics in `f64`; a constant
/// vector is only centred).
pub fn normalize(x: &mut [f32]) {
    if x.is_empty() {
        return;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let inv = 1.0 / (var.sqrt() + 1e-8);
    for v in x {
        *v = ((f64::from(*v) - mean) * inv) as f32;
    }
}

/// Running mean and variance of observations (Chan et al.'s parallel update, as in
/// Gymnasium's `NormalizeObservation`); `normalize` maps to about zero mean, unit variance,
/// clipped to `±clip`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningMeanStd {
    /// Per-component mean.
    pub mean: Vec<f64>,
    /// Per-component variance.
    pub var: Vec<f64>,
    /// Samples seen (starts at a tiny ε so the first update is well defined).
    pub count: f64,
    /// Normalised values are clipped to `[-clip, clip]` (default 10).
    pub clip: f64,
}

impl RunningMeanStd {
    /// Statistics of `dim` components: mean 0, variance 1, count 1e-4.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            clip: 10.0,
        }
    }

    /// Folds in a batch of samples, `dim` values each, stored sample after sample.
    pub fn update(&mut self, data: &[f32]) {
        let d = self.mean.len();
        let n = data.len() / d;
        if n == 0 {
            return;
        }
        for j in 0..d {
            let col = data.chunks_exact(d).map(|s| f64::from(s[j]));
            let bm = col.clone().sum::<f64>() / n as f64;
            let bv = col.map(|v| (v - bm).powi(2)).sum::<f64>() / n as f64;
            let total = self.count + n as f64;
            let delta = bm - self.mean[j];
            let m2 = self.var[j] * self.count
                + bv * n as f64
                + delta * delta * self.count * n as f64 / total;
            self.mean[j] += delta * n as f64 / total;
            self.var[j] = m2 / total;
        }
        self.count += n as f64;
    }

    /// Normalises `data` (samples of `dim` values) in place.
    pub fn normalize(&self, data: &mut [f32]) {
        let d = self.mean.len();
        for s in data.chunks_exact_mut(d) {
            for j in 0..d {
                let z = (f64::from(s[j]) - self.mean[j]) / (self.var[j] + 1e-8).sqrt();
                s[j] = z.clamp(-self.clip, self.clip) as f32;
            }
        }
    }
}

/// On-policy rollout storage, one entry per transition, observations flat (`obs_dim` per
/// transition).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RolloutBuffer {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Observations the actions were taken in (raw, before any normalisation).
    pub obs: Vec<f32>,
    /// Observations that followed.
    pub next_obs: Vec<f32>,
    /// The unclipped sampled actions.
    pub actions: Vec<f32>,
    /// Their log-densities under the policy that drew them.
    pub log_probs: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// The episode reached the goal (not bootstrapped).
    pub terminated: Vec<bool>,
    /// The episode was cut by the time limit (bootstrapped).
    pub truncated: Vec<bool>,
}

impl RolloutBuffer {
    /// An empty buffer for the given dimensions, with room for `capacity` transitions.
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(capacity * obs_dim),
            next_obs: Vec::with_capacity(capacity * obs_dim),
            actions: Vec::with_capacity(capacity * act_dim),
            log_probs: Vec::with_capacity(capacity),
            rewards: Vec::with_capacity(capacity),
            terminated: Vec::with_capacity(capacity),
            truncated: Vec::with_capacity(capacity),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Forget every transition (capacity is kept).
    pub fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.actions.clear();
        self.log_probs.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
    }

    /// Stores one transition (lengths are the caller's business; see [`check_vector`]).
    pub fn push(&mut self, pending: &Pending, reward: f32, next_obs: &[f32], flags: (bool, bool)) {
        self.obs.extend_from_slice(&pending.obs);
        self.actions.extend_from_slice(&pending.action);
        self.log_probs.push(pending.log_prob as f32);
        self.rewards.push(reward);
        self.next_obs.extend_from_slice(next_obs);
        self.terminated.push(flags.0);
        self.truncated.push(flags.1);
    }
}

/// What an explored [`crate::rl::Agent::act`] leaves for the following `observe`.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// The observation acted in.
    pub obs: Vec<f32>,
    /// The unclipped sampled action.
    pub action: Vec<f32>,
    /// Its log-density.
    pub log_prob: f64,
}

/// A random permutation of `0..n` drawn from `rng` (Fisher–Yates).
pub fn permutation(n: usize, rng: &mut dyn RngCore) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    crate::nn::shuffle(&mut &mut *rng, &mut idx);
    idx
}

/// Copies the samples `idx` of `src` (`dim` values each) into `dst`, one after another.
pub fn gather(src: &[f32], dim: usize, idx: &[usize], dst: &mut Vec<f32>) {
    dst.clear();
    for &i in idx {
        dst.extend_from_slice(&src[i * dim..(i + 1) * dim]);
    }
}

/// A dense-reward "go to the target" task for the learners' tests, and a driver loop.
#[cfg(test)]
pub(crate) mod testenv {
    use rand_core::RngCore;
    use rand_pcg::Pcg64Mcg;

    use crate::env::ParallelEnv;
    use crate::env::coop_nav::{CoopNav, CoopNavConfig};
    use crate::rl::{Agent, MultiAgent, RlError, UpdateStats};
    use gene_core::rng::unit_f64;

    /// A point in `[-1, 1]^dim` starting uniformly at random; each step moves it by
    /// `0.1·clamp(a, −1, 1)`. Reward `−‖p‖` (the target is the origin); terminated within 0.1
    /// of it, truncated after `horizon` steps.
    pub(crate) struct PointEnv {
        pub(crate) pos: Vec<f32>,
        pub(crate) t: usize,
        pub(crate) horizon: usize,
        /// The episode is over (or none began): the next [`train`] resets first.
        pub(crate) done: bool,
        rng: Pcg64Mcg,
    }

    impl PointEnv {
        pub(crate) fn new(dim: usize, horizon: usize, seed: u64) -> Self {
            Self {
                pos: vec![0.0; dim],
                t: 0,
                horizon,
                done: true,
                rng: Pcg64Mcg::new(u128::from(seed) | 1 << 100),
            }
        }

        pub(crate) fn reset(&mut self) -> Vec<f32> {
            for p in &mut self.pos {
                *p = (2.0 * unit_f64(&mut self.rng) - 1.0) as f32;
            }
            self.t = 0;
            self.done = false;
            self.pos.clone()
        }

        /// `(next obs, reward, terminated, truncated)`.
        pub(crate) fn step(&mut self, a: &[f32]) -> (Vec<f32>, f32, bool, bool) {
            for (p, a) in self.pos.iter_mut().zip(a) {
                *p = (*p + 0.1 * a.clamp(-1.0, 1.0)).clamp(-1.0, 1.0);
            }
            self.t += 1;
            let d = self.pos.iter().map(|p| p * p).sum::<f32>().sqrt();
            let (terminated, truncated) = (d < 0.1, self.t >= self.horizon);
            self.done = terminated || truncated;
            (self.pos.clone(), -d, terminated, truncated)
        }
    }

    /// Trains `agent` for `steps` env steps, continuing the env's episode if one is running;
    /// returns the undiscounted return of every episode finished (the return of an episode
    /// that spans calls counts only its last part) and the stats of every update.
    pub(crate) fn train(
        agent: &mut dyn Agent,
        env: &mut PointEnv,
        steps: usize,
        rng: &mut dyn RngCore,
    ) -> Result<(Vec<f64>, Vec<UpdateStats>), RlError> {
        let (mut returns, mut stats) = (Vec::new(), Vec::new());
        let mut obs = if env.done {
            env.reset()
        } else {
            env.pos.clone()
        };
        let mut ret = 0.0;
        for _ in 0..steps {
            let a = agent.act(&obs, true, rng)?;
            let (next, r, term, trunc) = env.step(&a);
            ret += f64::from(r);
            if let Some(s) = agent.observe(r, &next, term, trunc, rng)? {
                stats.push(s);
            }
            obs = if term || trunc {
                returns.push(ret);
                ret = 0.0;
                env.reset()
            } else {
                next
            };
        }
        Ok((returns, stats))
    }

    /// `got` is the error `want`: the same variant with the same message, so with the same
    /// fields (`RlError` is not `PartialEq`, as the network errors inside it are not).
    pub(crate) fn assert_error(got: &RlError, want: &RlError) {
        assert_eq!(
            std::mem::discriminant(got),
            std::mem::discriminant(want),
            "{got} is not {want}"
        );
        assert_eq!(got.to_string(), want.to_string());
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Observations a learner must refuse in place of `obs` (of `agent`, for a multi-agent
    /// learner), each with its error: one value short, one too many, a NaN last, an infinity
    /// first.
    fn refused(obs: &[f32], agent: Option<usize>) -> Vec<(Vec<f32>, RlError)> {
        let (d, what) = (obs.len(), "observation");
        let length = |got| RlError::WrongLength {
            what,
            agent,
            expected: d,
            got,
        };
        let value = |index| RlError::NonFinite { what, agent, index };
        let (mut nan, mut inf) = (obs.to_vec(), obs.to_vec());
        nan[d - 1] = f32::NAN;
        inf[0] = f32::INFINITY;
        vec![
            (obs[..d - 1].to_vec(), length(d - 1)),
            ([obs, &[0.5]].concat(), length(d + 1)),
            (nan, value(d - 1)),
            (inf, value(0)),
        ]
    }

    /// [`refused`] for a multi-agent learner: one agent too few or too many, and the last
    /// agent's observation refused as a single agent's would be.
    fn refused_multi(obs: &[Vec<f32>]) -> Vec<(Vec<Vec<f32>>, RlError)> {
        let n = obs.len();
        let list = |got| RlError::WrongLength {
            what: "observation list (one per agent)",
            agent: None,
            expected: n,
            got,
        };
        let mut out = vec![
            (obs[..n - 1].to_vec(), list(n - 1)),
            ([obs, &obs[..1]].concat(), list(n + 1)),
        ];
        for (bad, e) in refused(&obs[n - 1], Some(n - 1)) {
            let mut o = obs.to_vec();
            o[n - 1] = bad;
            out.push((o, e));
        }
        out
    }

    /// Drives `a` and `b`, two learners made alike, through `steps` steps of a point task
    /// (`dim` components) with generators of the same seed, and offers `b` every observation
    /// of [`refused`], exploring and not, before each explored act and between it and its
    /// observe. Each must be refused with its typed error, and `b` must go on exactly as `a`,
    /// which never saw them: the same actions to the bit (greedy ones too) and the same update
    /// stats. Returns the number of updates.
    pub(crate) fn assert_refusals_change_nothing(
        a: &mut dyn Agent,
        b: &mut dyn Agent,
        dim: usize,
        steps: usize,
    ) -> usize {
        let (mut rng_a, mut rng_b) = (Pcg64Mcg::new(21), Pcg64Mcg::new(21));
        let offer = |b: &mut dyn Agent, obs: &[f32], rng: &mut Pcg64Mcg| {
            for (bad, want) in refused(obs, None) {
                for explore in [true, false] {
                    assert_error(&b.act(&bad, explore, rng).unwrap_err(), &want);
                }
            }
        };
        let mut env = PointEnv::new(dim, 30, 2);
        let (mut obs, mut updates) = (env.reset(), 0);
        for _ in 0..steps {
            offer(b, &obs, &mut rng_b);
            let action = a.act(&obs, true, &mut rng_a).unwrap();
            assert_eq!(bits(&action), bits(&b.act(&obs, true, &mut rng_b).unwrap()));
            offer(b, &obs, &mut rng_b);
            let (next, r, term, trunc) = env.step(&action);
            // A refused reward or next observation leaves the transition pending: the good
            // observe that follows must give what `a`'s does.
            for bad in [f32::NAN, f32::INFINITY] {
                assert!(matches!(
                    b.observe(bad, &next, term, trunc, &mut rng_b),
                    Err(RlError::NonFinite { what: "reward", .. })
                ));
            }
            for (bad, _) in refused(&next, None) {
                assert!(b.observe(r, &bad, term, trunc, &mut rng_b).is_err());
            }
            let stats = a.observe(r, &next, term, trunc, &mut rng_a).unwrap();
            assert_eq!(stats, b.observe(r, &next, term, trunc, &mut rng_b).unwrap());
            updates += usize::from(stats.is_some());
            let greedy = a.act(&next, false, &mut rng_a).unwrap();
            assert_eq!(
                bits(&greedy),
                bits(&b.act(&next, false, &mut rng_b).unwrap())
            );
            obs = if term || trunc { env.reset() } else { next };
        }
        updates
    }

    /// [`assert_refusals_change_nothing`] for multi-agent learners, on Cooperative Navigation
    /// with `n` agents and the observations of [`refused_multi`].
    pub(crate) fn assert_multi_refusals_change_nothing(
        a: &mut dyn MultiAgent,
        b: &mut dyn MultiAgent,
        n: usize,
        steps: usize,
    ) -> usize {
        let (mut rng_a, mut rng_b) = (Pcg64Mcg::new(21), Pcg64Mcg::new(21));
        let offer = |b: &mut dyn MultiAgent, obs: &[Vec<f32>], rng: &mut Pcg64Mcg| {
            for (bad, want) in refused_multi(obs) {
                for explore in [true, false] {
                    assert_error(&b.act(&bad, explore, rng).unwrap_err(), &want);
                }
            }
        };
        let config = CoopNavConfig {
            num_agents: n,
            ..CoopNavConfig::default()
        };
        let mut env = CoopNav::new(config).unwrap();
        let (mut obs, mut updates) = (env.reset(Some(2)), 0);
        for _ in 0..steps {
            offer(b, &obs, &mut rng_b);
            let actions = a.act(&obs, true, &mut rng_a).unwrap();
            let twin = b.act(&obs, true, &mut rng_b).unwrap();
            assert_eq!(bits(&actions.concat()), bits(&twin.concat()));
            offer(b, &obs, &mut rng_b);
            let step = env.step(&actions).unwrap();
            let (next, r) = (&step.observations, &step.rewards);
            let (term, trunc) = (step.terminations[0], step.truncations[0]);
            let stats = a.observe(r, next, term, trunc, &mut rng_a).unwrap();
            assert_eq!(stats, b.observe(r, next, term, trunc, &mut rng_b).unwrap());
            updates += usize::from(stats.is_some());
            let greedy = a.act(next, false, &mut rng_a).unwrap();
            let twin = b.act(next, false, &mut rng_b).unwrap();
            assert_eq!(bits(&greedy.concat()), bits(&twin.concat()));
            obs = if term || trunc {
                env.reset(None)
            } else {
                step.observations
            };
        }
        updates
    }

    /// Drives `a` and `b`, two learners made alike, through `steps` steps of a point task: `a`
    /// acts and observes itself, `b` acts through a policy copy ([`Agent::actor`], taken
    /// afresh each step) and observes with [`Agent::observe_acted`]. The actions (explored and
    /// greedy) and the update stats must be the same bits. Returns the number of updates.
    pub(crate) fn assert_actor_acts_as_the_learner(
        a: &mut dyn Agent,
        b: &mut dyn Agent,
        dim: usize,
        steps: usize,
    ) -> usize {
        let (mut rng_a, mut rng_b) = (Pcg64Mcg::new(5), Pcg64Mcg::new(5));
        let mut ws = crate::nn::Workspace::new();
        let mut env = PointEnv::new(dim, 30, 3);
        let (mut obs, mut updates) = (env.reset(), 0);
        for _ in 0..steps {
            let action = a.act(&obs, true, &mut rng_a).unwrap();
            let actor = b.actor().expect("a learner with a policy copy");
            let (copied, acted) = actor.act(&obs, true, &mut ws, &mut rng_b).unwrap();
            assert_eq!(bits(&action), bits(&copied));
            let (next, r, term, trunc) = env.step(&action);
            let stats = a.observe(r, &next, term, trunc, &mut rng_a).unwrap();
            let acted = acted.expect("an explored act leaves its sample");
            let twin = b.observe_acted(acted, r, &next, term, trunc, &mut rng_b);
            assert_eq!(stats, twin.unwrap());
            updates += usize::from(stats.is_some());
            let greedy = a.act(&next, false, &mut rng_a).unwrap();
            let actor = b.actor().unwrap();
            let (copied, none) = actor.act(&next, false, &mut ws, &mut rng_b).unwrap();
            assert_eq!((bits(&greedy), None), (bits(&copied), none));
            obs = if term || trunc { env.reset() } else { next };
        }
        updates
    }

    /// Mean return over `episodes` episodes of `policy` (which sees the observation).
    pub(crate) fn evaluate(
        env: &mut PointEnv,
        episodes: usize,
        mut policy: impl FnMut(&[f32]) -> Vec<f32>,
    ) -> f64 {
        let mut total = 0.0;
        for _ in 0..episodes {
            let mut obs = env.reset();
            loop {
                let (next, r, term, trunc) = env.step(&policy(&obs));
                total += f64::from(r);
                if term || trunc {
                    break;
                }
                obs = next;
            }
        }
        total / episodes as f64
    }

    /// Mean return of the uniform random policy on `[-1, 1]^dim`.
    pub(crate) fn random_return(dim: usize, horizon: usize, episodes: usize, seed: u64) -> f64 {
        let mut env = PointEnv::new(dim, horizon, seed);
        let mut rng = Pcg64Mcg::new(u128::from(seed) + 77);
        evaluate(&mut env, episodes, |_| {
            (0..dim)
                .map(|_| (2.0 * unit_f64(&mut rng) - 1.0) as f32)
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;

    #[test]
    fn gae_matches_hand_computation_and_respects_the_end_flags() {
        // Three transitions: t0 continues, t1 is truncated, t2 terminates.
        let (g, l) = (0.9, 0.5);
        let r = [1.0f32, 0.0, 2.0];
        let v = [0.5f32, 1.0, 0.25];
        let nv = [1.0f32, 3.0, 7.0];
        let (mut adv, mut ret) = (Vec::new(), Vec::new());
        gae(
            &r,
            &v,
            &nv,
            &[false, false, true],
            &[false, true, false],
            g,
            l,
            &mut adv,
            &mut ret,
        );
        let d2 = 2.0 - 0.25; // terminated: no bootstrap from 7.0
        let d1 = 0.0 + 0.9 * 3.0 - 1.0; // truncated: bootstrapped, but no carry from t2
        let d0 = 1.0 + 0.9 * 1.0 - 0.5;
        let a0 = d0 + g * l * d1;
        for (got, want) in adv.iter().zip([a0, d1, d2]) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{adv:?}");
        }
        assert!((ret[0] - (a0 as f32 + 0.5)).abs() < 1e-6);
    }

    #[test]
    fn kl_is_zero_on_equal_gaussians_and_matches_the_closed_form() {
        let (m, s) = ([0.3f32, -1.0], [-0.5f32, 0.2]);
        assert!(gaussian_kl(&m, &s, &m, &s).abs() < 1e-12);
        // 1-D: KL(N(0,1) ‖ N(1, e²)) = 1 + (1 + 1)/(2e²) − ½.
        let want = 1.0 + 2.0 / (2.0 * std::f64::consts::E.powi(2)) - 0.5;
        assert!((gaussian_kl(&[0.0], &[0.0], &[1.0], &[1.0]) - want).abs() < 1e-7);
        // Log-density of the mean of a unit Gaussian, entropy of a unit Gaussian.
        assert!((gaussian_log_prob(&[0.0], &[0.0], &[0.0]) + HALF_LN_TWO_PI).abs() < 1e-12);
        assert!((gaussian_entropy(&[0.0]) - (HALF_LN_TWO_PI + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn sampled_actions_have_the_policy_moments() {
        let mut rng = Pcg64Mcg::new(3);
        let pol = GaussianPolicy::new(2, &[8], 1, (0.5f32).ln(), &mut rng).unwrap();
        let mut ws = Workspace::new();
        let (mut sum, mut sq, n) = (0.0f64, 0.0f64, 20_000);
        let mut mean0 = 0.0;
        for _ in 0..n {
            let (a, lp, mean) = pol.sample(&[0.2, -0.4], &mut ws, &mut rng).unwrap();
            assert!((lp - gaussian_log_prob(&a, &mean, &pol.log_std)).abs() < 1e-12);
            let d = f64::from(a[0] - mean[0]);
            mean0 = mean[0];
            sum += d;
            sq += d * d;
        }
        let (m, var) = (sum / n as f64, sq / n as f64);
        assert!(m.abs() < 0.02 && (var - 0.25).abs() < 0.01, "{m} {var}");
        assert!(mean0.abs() < 0.05, "initial mean {mean0} should be near 0");
    }

    #[test]
    fn running_stats_match_the_batch_moments() {
        let data: Vec<f32> = (0..1000).map(|i| (i % 10) as f32 * 2.0 + 1.0).collect();
        let mut rms = RunningMeanStd::new(1);
        for chunk in data.chunks(100) {
            rms.update(chunk);
        }
        assert!((rms.mean[0] - 10.0).abs() < 1e-3, "{}", rms.mean[0]);
        assert!((rms.var[0] - 33.0).abs() < 1e-2, "{}", rms.var[0]);
        let mut x = vec![10.0f32];
        rms.normalize(&mut x);
        assert!(x[0].abs() < 1e-3);
        let mut a = vec![1.0f32, 2.0, 3.0, 4.0];
        normalize(&mut a);
        assert!(a.iter().sum::<f32>().abs() < 1e-6);
        assert!((a.iter().map(|v| v * v).sum::<f32>() / 4.0 - 1.0).abs() < 1e-5);
    }
}
