//! Trust Region Policy Optimization (Schulman et al., 2015), the base learner of the paper's
//! Maze Ant task, in the form of OpenAI Baselines' `trpo_mpi` and CleanRL-style layout:
//! a diagonal Gaussian policy whose step is the natural gradient found by conjugate gradient
//! on Fisher-vector products, scaled to the KL bound and accepted by a backtracking line
//! search only when the surrogate improves and the exact batch KL stays within the bound;
//! a critic regressed on GAE returns by Adam.
//!
//! Fisher-vector product: at the current policy the Hessian of the mean
//! `KL(π_old ‖ π_θ)` is the Fisher matrix. For a diagonal Gaussian with mean `μ(s; θ_μ)` and
//! log-std `s`, the cross terms vanish and `F v = [ (1/n) Σ_i J_iᵀ Σ⁻¹ J_i v_μ ; 2 v_s ]`, where
//! `J_i v_μ` is the MLP's forward-mode JVP and `J_iᵀ(·)` its backward pass. Damping adds
//! `δ·v`.
//!
//! Actions: sampled unclipped (for the log-density), returned clamped to `[-1, 1]^d`.

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::common::{
    GaussianActor, GaussianPolicy, OnPolicyCore, OnPolicyShape, Pending, clip_unit, columns,
    forward, gae, gather, gaussian_entropy, mean_batch_kl, normalize, permutation,
};
use super::{Agent, RlError, UpdateStats};
use crate::nn::{Adam, AdamConfig, Mlp, Workspace};

/// TRPO hyperparameters. Defaults: paper Table 3 (Maze Ant) and, where it is silent, OpenAI
/// Baselines' `trpo_mpi`. Table 3's actor learning rate (3e-3) has no counterpart: TRPO's
/// step length is set by `max_kl`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrpoConfig {
    /// Discount γ (default 0.99, Table 3).
    pub gamma: f64,
    /// GAE λ (default 0.97).
    pub gae_lambda: f64,
    /// Transitions per rollout; an update runs when the buffer holds this many (default 2000,
    /// Table 3).
    pub batch: usize,
    /// Policy-mean hidden layers, ReLU (default 32-32, Table 3).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layers, ReLU (default 32-32, Table 3).
    pub critic_hidden: Vec<usize>,
    /// Adam step size of the critic (default 3e-3, Table 3).
    pub critic_lr: f64,
    /// Passes of value regression over each rollout (default 5).
    pub value_epochs: usize,
    /// Transitions per critic Adam step (default 64).
    pub value_minibatch: usize,
    /// Trust region: the largest mean `KL(π_old ‖ π_new)` over the batch (default 0.01).
    pub max_kl: f64,
    /// Conjugate-gradient iterations (default 10).
    pub cg_iters: usize,
    /// Damping δ added to the Fisher matrix, `F + δI` (default 0.1).
    pub cg_damping: f64,
    /// Line-search trials, each halving the step (default 10).
    pub backtrack_steps: usize,
    /// Step shrink factor per line-search trial (default 0.5).
    pub backtrack_ratio: f64,
    /// Initial log standard deviation of every action component (default 0: σ = 1).
    pub init_log_std: f32,
    /// Start the critic's output layer at zero (default true, as PPO's): `V ≡ 0`, so with
    /// binary rewards every advantage is exactly 0 until the first reward and TRPO takes no
    /// step. A randomly initialised critic's artefacts, normalised to unit variance, would
    /// otherwise drive a full `max_kl` step on every reward-free batch (measured on Maze Ant:
    /// KL = 0.01 on every update before the first success).
    pub zero_init_critic: bool,
    /// Normalise advantages over each rollout to mean 0, std 1 (default true).
    pub normalize_advantages: bool,
    /// Normalise observations by running statistics, refreshed after each update (default
    /// true: the ant's positions, angles and velocities differ in scale).
    pub normalize_obs: bool,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            gae_lambda: 0.97,
            batch: 2000,
            actor_hidden: vec![32, 32],
            critic_hidden: vec![32, 32],
            critic_lr: 3e-3,
            value_epochs: 5,
            value_minibatch: 64,
            max_kl: 0.01,
            cg_iters: 10,
            cg_damping: 0.1,
            backtrack_steps: 10,
            backtrack_ratio: 0.5,
            init_log_std: 0.0,
            zero_init_critic: true,
            normalize_advantages: true,
            normalize_obs: true,
        }
    }
}

impl TrpoConfig {
    /// Checks every setting.
    pub fn validate(&self) -> Result<(), RlError> {
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if !unit(self.gamma) || !unit(self.gae_lambda) {
            return Err(RlError::InvalidConfig(
                "gamma and gae_lambda must lie in [0, 1]",
            ));
        }
        if self.batch == 0 || self.value_epochs == 0 || self.value_minibatch == 0 {
            return Err(RlError::InvalidConfig(
                "batch, value_epochs and value_minibatch must be > 0",
            ));
        }
        if !(self.max_kl > 0.0 && self.max_kl.is_finite()) {
            return Err(RlError::InvalidConfig("max_kl must be > 0"));
        }
        if self.cg_iters == 0 || !(self.cg_damping >= 0.0 && self.cg_damping.is_finite()) {
            return Err(RlError::InvalidConfig(
                "cg_iters must be > 0 and cg_damping ≥ 0",
            ));
        }
        if self.backtrack_steps == 0 || !(self.backtrack_ratio > 0.0 && self.backtrack_ratio < 1.0)
        {
            return Err(RlError::InvalidConfig(
                "backtrack_steps must be > 0 and backtrack_ratio in (0, 1)",
            ));
        }
        if !self.init_log_std.is_finite() {
            return Err(RlError::InvalidConfig("init_log_std must be finite"));
        }
        Ok(())
    }
}

/// `(F + δI)·v` for the policy at observations `obs` (`obs_dim × n`), `v` in
/// [`GaussianPolicy::flat_params`] order (see the module docs).
pub fn fisher_vector_product(
    policy: &GaussianPolicy,
    obs: &DMatrix<f32>,
    v: &[f64],
    damping: f64,
    ws: &mut Workspace<f32>,
) -> Result<Vec<f64>, RlError> {
    let (pm, ad, n) = (policy.mean.num_params(), policy.act_dim(), obs.ncols());
    if v.len() != pm + ad {
        return Err(RlError::WrongLength {
            what: "Fisher-vector product direction",
            agent: None,
            expected: pm + ad,
            got: v.len(),
        });
    }
    let v_mean: Vec<f32> = v[..pm].iter().map(|&x| x as f32).collect();
    let jv = policy.mean.jvp(obs, &v_mean, ws)?;
    // Σ⁻¹/n per output row: the mean KL's Hessian in the mean outputs.
    let scale: Vec<f32> = policy
        .log_std
        .iter()
        .map(|&s| ((-2.0 * f64::from(s)).exp() / n as f64) as f32)
        .collect();
    let mut u = DMatrix::<f32>::zeros(ad, n);
    for i in 0..n {
        for j in 0..ad {
            u[(j, i)] = jv[(j, i)] * scale[j];
        }
    }
    let mut jtu = vec![0.0f32; pm];
    policy.mean.backward(ws, &u, &mut jtu)?;
    let mut out: Vec<f64> = jtu.iter().map(|&x| f64::from(x)).collect();
    out.extend(v[pm..].iter().map(|&x| 2.0 * x));
    for (o, &x) in out.iter_mut().zip(v) {
        *o += damping * x;
    }
    Ok(out)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves `A x = b` by `iters` conjugate-gradient iterations from `x = 0`, where `a(p)` gives
/// `A p` for a symmetric positive-definite `A`. Stops early when `‖r‖² < 1e-10`.
pub fn conjugate_gradient(
    mut a: impl FnMut(&[f64]) -> Result<Vec<f64>, RlError>,
    b: &[f64],
    iters: usize,
) -> Result<Vec<f64>, RlError> {
    let mut x = vec![0.0; b.len()];
    let mut r = b.to_vec();
    let mut p = b.to_vec();
    let mut rr = dot(&r, &r);
    for _ in 0..iters {
        if rr < 1e-10 {
            break;
        }
        let ap = a(&p)?;
        let pap = dot(&p, &ap);
        if !(pap > 0.0 && pap.is_finite()) {
            break;
        }
        let alpha = rr / pap;
        for k in 0..x.len() {
            x[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        let rr_new = dot(&r, &r);
        let beta = rr_new / rr;
        for k in 0..p.len() {
            p[k] = r[k] + beta * p[k];
        }
        rr = rr_new;
    }
    Ok(x)
}

/// Log-densities of `actions` (`act_dim` per sample) under means `means` and `log_std`.
fn log_probs(actions: &[f32], means: &[f32], log_std: &[f32], out: &mut Vec<f64>) {
    let d = log_std.len();
    out.clear();
    out.extend(
        actions
            .chunks_exact(d)
            .zip(means.chunks_exact(d))
            .map(|(a, m)| super::common::gaussian_log_prob(a, m, log_std)),
    );
}

/// A TRPO learner for one agent (see the module docs).
#[derive(Debug, Clone)]
pub struct Trpo {
    config: TrpoConfig,
    core: OnPolicyCore,
    critic_adam: Adam<f32>,
}

impl Trpo {
    /// A fresh learner for `obs_dim`-dimensional observations and `act_dim`-dimensional
    /// actions, networks initialised from `rng`.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        config: TrpoConfig,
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
            to_env: clip_unit,
        };
        let core = OnPolicyCore::new(shape, rng)?;
        Ok(Self {
            critic_adam: Adam::new(
                core.critic.num_params(),
                AdamConfig {
                    learning_rate: config.critic_lr,
                    ..Default::default()
                },
            )?,
            core,
            config,
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &TrpoConfig {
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

    /// `obs` (samples of `obs_dim` values) as the networks see it: normalised by the running
    /// statistics when `normalize_obs`.
    pub fn normalized(&self, obs: &[f32]) -> Vec<f32> {
        self.core.normalized(obs)
    }

    /// Runs one update on the buffered transitions (however many there are) and empties the
    /// buffer. A non-finite result rolls the networks and the optimiser back and is
    /// [`RlError::Diverged`].
    pub fn update(&mut self, rng: &mut dyn RngCore) -> Result<UpdateStats, RlError> {
        let snapshot = (
            self.core.policy.clone(),
            self.core.critic.clone(),
            self.critic_adam.clone(),
        );
        let result = self.update_inner(rng);
        self.core.buffer.clear();
        let result = self.core.judge(result);
        if result.is_err() {
            (self.core.policy, self.core.critic, self.critic_adam) = snapshot;
        }
        result
    }

    fn update_inner(&mut self, rng: &mut dyn RngCore) -> Result<UpdateStats, RlError> {
        let c = self.config.clone();
        let (od, ad, n) = (
            self.core.buffer.obs_dim,
            self.core.buffer.act_dim,
            self.core.buffer.len(),
        );
        if n == 0 {
            return Err(RlError::BadInput(
                "update with an empty rollout buffer".into(),
            ));
        }
        // Rollout → advantages: V(s), V(s') batched, then GAE.
        let obs = self.normalized(&self.core.buffer.obs);
        let next_obs = self.normalized(&self.core.buffer.next_obs);
        let x = columns(&obs, od);
        let values = forward(&self.core.critic, &x, &mut self.core.critic_ws)?.to_vec();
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

        // Policy: the surrogate L(θ) = mean_i A_i·π_θ(a_i|s_i)/π_old(a_i|s_i) and its gradient
        // at θ_old (ratio 1), through the means by backprop and the log-std by hand.
        let old_means = forward(&self.core.policy.mean, &x, &mut self.core.actor_ws)?.to_vec();
        let old_log_std = self.core.policy.log_std.clone();
        let mut old_lp = Vec::new();
        log_probs(&b.actions, &old_means, &old_log_std, &mut old_lp);
        let pm = self.core.policy.mean.num_params();
        let inv_std: Vec<f64> = old_log_std.iter().map(|&s| (-f64::from(s)).exp()).collect();
        let mut d_mean = DMatrix::<f32>::zeros(ad, n);
        let mut grad = vec![0.0f64; pm + ad];
        for i in 0..n {
            let w = f64::from(adv[i]) / n as f64;
            for j in 0..ad {
                let z = (f64::from(b.actions[i * ad + j]) - f64::from(old_means[i * ad + j]))
                    * inv_std[j];
                d_mean[(j, i)] = (w * z * inv_std[j]) as f32;
                grad[pm + j] += w * (z * z - 1.0);
            }
        }
        let mut grad_mean = vec![0.0f32; pm];
        self.core
            .policy
            .mean
            .backward(&mut self.core.actor_ws, &d_mean, &mut grad_mean)?;
        for (g, &v) in grad.iter_mut().zip(&grad_mean) {
            *g = f64::from(v);
        }
        let surr_old = adv.iter().map(|&a| f64::from(a)).sum::<f64>() / n as f64;

        // Natural gradient: x ≈ (F + δI)⁻¹ g by CG, scaled so that ½ xᵀFx = max_kl.
        let policy = &self.core.policy;
        let ws = &mut self.core.actor_ws;
        let step_dir = conjugate_gradient(
            |p| fisher_vector_product(policy, &x, p, c.cg_damping, ws),
            &grad,
            c.cg_iters,
        )?;
        let fx = fisher_vector_product(policy, &x, &step_dir, c.cg_damping, ws)?;
        let shs = dot(&step_dir, &fx);
        let theta_old = self.core.policy.flat_params();
        let (mut kl, mut improvement, mut trials) = (0.0, 0.0, -1.0);
        if shs > 0.0 && shs.is_finite() {
            let full_scale = (2.0 * c.max_kl / shs).sqrt();
            // Backtracking: accept the first step that improves L within the trust region.
            let mut frac = 1.0;
            let (mut means, mut lp) = (Vec::new(), Vec::new());
            for t in 0..c.backtrack_steps {
                let theta: Vec<f32> = theta_old
                    .iter()
                    .zip(&step_dir)
                    .map(|(&p, &s)| (f64::from(p) + frac * full_scale * s) as f32)
                    .collect();
                if self.core.policy.set_flat_params(&theta).is_ok() {
                    self.core
                        .policy
                        .means_into(&x, &mut self.core.actor_ws, &mut means)?;
                    log_probs(&b.actions, &means, &self.core.policy.log_std, &mut lp);
                    let surr = (0..n)
                        .map(|i| (lp[i] - old_lp[i]).exp() * f64::from(adv[i]))
                        .sum::<f64>()
                        / n as f64;
                    let step_kl =
                        mean_batch_kl(&old_means, &old_log_std, &means, &self.core.policy.log_std);
                    if step_kl.is_finite() && step_kl <= c.max_kl && surr > surr_old {
                        (kl, improvement, trials) = (step_kl, surr - surr_old, t as f64);
                        break;
                    }
                }
                frac *= c.backtrack_ratio;
            }
            if trials < 0.0 {
                self.core.policy.set_flat_params(&theta_old)?;
            }
        }

        // Critic: value regression on the GAE returns, minibatch Adam.
        let mut grad_critic = vec![0.0f32; self.core.critic.num_params()];
        let mut mb_obs = Vec::new();
        let (mut v_loss, mut v_steps) = (0.0, 0);
        for _ in 0..c.value_epochs {
            for idx in permutation(n, rng).chunks(c.value_minibatch) {
                let m = idx.len();
                gather(&obs, od, idx, &mut mb_obs);
                let v = forward(
                    &self.core.critic,
                    &columns(&mb_obs, od),
                    &mut self.core.critic_ws,
                )?;
                let mut d_v = DMatrix::<f32>::zeros(1, m);
                let mut loss = 0.0;
                for (k, &i) in idx.iter().enumerate() {
                    let e = v[k] - returns[i];
                    loss += 0.5 * f64::from(e) * f64::from(e);
                    d_v[(0, k)] = e / m as f32;
                }
                self.core
                    .critic
                    .backward(&mut self.core.critic_ws, &d_v, &mut grad_critic)?;
                self.critic_adam
                    .step(self.core.critic.params_mut(), &grad_critic)?;
                v_loss += loss / m as f64;
                v_steps += 1;
            }
        }
        if let Some(stats) = &mut self.core.obs_stats {
            stats.update(&self.core.buffer.obs);
        }
        Ok(UpdateStats {
            values: vec![
                ("losses/value", v_loss / v_steps as f64),
                ("losses/kl", kl),
                ("losses/surrogate_improvement", improvement),
                (
                    "losses/entropy",
                    gaussian_entropy(&self.core.policy.log_std),
                ),
                ("charts/line_search_backtracks", trials),
                ("charts/transitions", n as f64),
            ],
        })
    }
}

impl Agent for Trpo {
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
    use crate::rl::common::gaussian_kl;
    use crate::rl::common::testenv::{
        PointEnv, assert_actor_acts_as_the_learner, assert_refusals_change_nothing, evaluate,
        random_return, train,
    };

    #[test]
    fn fisher_vector_product_matches_the_explicit_fisher_matrix() {
        let mut rng = Pcg64Mcg::new(21);
        let (od, ad, n) = (3, 2, 6);
        let mut policy = GaussianPolicy::new(od, &[5, 4], ad, 0.0, &mut rng).unwrap();
        policy.log_std = vec![-0.3, 0.4];
        // Make the mean layer non-trivial (its init is scaled down to 0.01).
        for p in policy.mean.params_mut() {
            *p += 0.3 * (2.0 * gene_core::rng::unit_f64(&mut rng) as f32 - 1.0);
        }
        let obs: Vec<f32> = (0..od * n)
            .map(|_| (2.0 * gene_core::rng::unit_f64(&mut rng) - 1.0) as f32)
            .collect();
        let x = columns(&obs, od);
        let (pm, np) = (policy.mean.num_params(), policy.num_params());
        // F = (1/n) Σ_i Σ_j ∇μ_j(s_i) ∇μ_j(s_i)ᵀ / σ_j², plus 2I on the log-std block; each
        // Jacobian row by a backward pass of a one-hot output gradient on one sample.
        let mut fisher = vec![0.0f64; np * np];
        let mut ws = Workspace::new();
        for i in 0..n {
            let xi = columns(&obs[i * od..(i + 1) * od], od);
            for j in 0..ad {
                policy.mean.forward(&xi, &mut ws).unwrap();
                let mut e = DMatrix::<f32>::zeros(ad, 1);
                e[(j, 0)] = 1.0;
                let mut row = vec![0.0f32; pm];
                policy.mean.backward(&mut ws, &e, &mut row).unwrap();
                let w = (-2.0 * f64::from(policy.log_std[j])).exp() / n as f64;
                for a in 0..pm {
                    for c in 0..pm {
                        fisher[a * np + c] += w * f64::from(row[a]) * f64::from(row[c]);
                    }
                }
            }
        }
        for j in pm..np {
            fisher[j * np + j] = 2.0;
        }
        let v: Vec<f64> = (0..np)
            .map(|_| 2.0 * gene_core::rng::unit_f64(&mut rng) - 1.0)
            .collect();
        let damping = 0.1;
        let got = fisher_vector_product(&policy, &x, &v, damping, &mut ws).unwrap();
        let want: Vec<f64> = (0..np)
            .map(|a| dot(&fisher[a * np..(a + 1) * np], &v) + damping * v[a])
            .collect();
        let err = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (g - w).abs())
            .fold(0.0, f64::max);
        let scale = want.iter().map(|w| w.abs()).fold(0.0, f64::max);
        eprintln!("fvp vs explicit Fisher: max |Δ| {err:.2e}, max |Fv| {scale:.2e}");
        assert!(err < 1e-4 * scale, "{err} vs {scale}");
        // And F is the KL's curvature: vᵀFv ≈ 2·KL(θ ‖ θ + εv)/ε².
        let eps = 1e-2;
        let theta = policy.flat_params();
        let mut moved = policy.clone();
        let shifted: Vec<f32> = theta
            .iter()
            .zip(&v)
            .map(|(&t, &d)| t + (eps * d) as f32)
            .collect();
        moved.set_flat_params(&shifted).unwrap();
        let (mut m0, mut m1) = (Vec::new(), Vec::new());
        policy.means_into(&x, &mut ws, &mut m0).unwrap();
        moved
            .means_into(&x, &mut Workspace::new(), &mut m1)
            .unwrap();
        let kl = mean_batch_kl(&m0, &policy.log_std, &m1, &moved.log_std);
        let vfv = dot(&v, &got) - damping * dot(&v, &v);
        eprintln!("vᵀFv {vfv:.5}, 2·KL/ε² {:.5}", 2.0 * kl / (eps * eps));
        assert!(
            (2.0 * kl / (eps * eps) - vfv).abs() < 0.05 * vfv,
            "{kl} {vfv}"
        );
        assert!(gaussian_kl(&[0.0], &[0.0], &[0.0], &[0.0]).abs() < 1e-15);
    }

    #[test]
    fn conjugate_gradient_solves_a_small_spd_system() {
        let a = [4.0, 1.0, 0.0, 1.0, 3.0, 0.5, 0.0, 0.5, 2.0];
        let b = [1.0, 2.0, 3.0];
        let x = conjugate_gradient(
            |p| Ok((0..3).map(|r| dot(&a[r * 3..r * 3 + 3], p)).collect()),
            &b,
            10,
        )
        .unwrap();
        for r in 0..3 {
            assert!((dot(&a[r * 3..r * 3 + 3], &x) - b[r]).abs() < 1e-9, "{x:?}");
        }
    }

    /// Trains on the point task and checks, for every update, the exact batch KL between the
    /// policy before and after it (on the observations it was computed from).
    #[test]
    fn trpo_learns_to_reach_the_target_and_every_step_stays_in_the_trust_region() {
        let (dim, horizon) = (2, 30);
        let mut rng = Pcg64Mcg::new(12);
        let config = TrpoConfig::default();
        let (batch, max_kl) = (config.batch, config.max_kl);
        let mut agent = Trpo::new(dim, dim, config, &mut rng).unwrap();
        let mut env = PointEnv::new(dim, horizon, 6);
        let random = random_return(dim, horizon, 200, 99);
        let (mut kls, mut accepted, mut returns) = (Vec::new(), 0, Vec::new());
        for _ in 0..25 {
            // Fill the buffer to one short of a batch, snapshot, then complete it.
            let (r, _) = {
                let remaining = batch - 1 - agent.buffered();
                train(&mut agent, &mut env, remaining, &mut rng).unwrap()
            };
            returns.extend(r);
            if env.done {
                env.reset();
            }
            let before = agent.clone();
            let mut batch_obs = before.core.buffer.obs.clone();
            batch_obs.extend_from_slice(&env.pos);
            let (r, stats) = train(&mut agent, &mut env, 1, &mut rng).unwrap();
            returns.extend(r);
            assert_eq!(stats.len(), 1);
            let obs = before.normalized(&batch_obs);
            let x = columns(&obs, dim);
            let (mut m0, mut m1) = (Vec::new(), Vec::new());
            before
                .core
                .policy
                .means_into(&x, &mut Workspace::new(), &mut m0)
                .unwrap();
            agent
                .core
                .policy
                .means_into(&x, &mut Workspace::new(), &mut m1)
                .unwrap();
            let kl = mean_batch_kl(
                &m0,
                &before.core.policy.log_std,
                &m1,
                &agent.core.policy.log_std,
            );
            let reported = stats[0]
                .values
                .iter()
                .find(|(k, _)| *k == "losses/kl")
                .unwrap()
                .1;
            assert!(kl <= max_kl, "update KL {kl} exceeds {max_kl}");
            assert!((kl - reported).abs() < 1e-6, "{kl} vs reported {reported}");
            accepted += usize::from(kl > 0.0);
            kls.push(kl);
        }
        let last: f64 = returns[returns.len() - 50..].iter().sum::<f64>() / 50.0;
        let after = evaluate(&mut PointEnv::new(dim, horizon, 99), 50, |o| {
            agent.act(o, false, &mut Pcg64Mcg::new(0)).unwrap()
        });
        let max = kls.iter().copied().fold(0.0, f64::max);
        eprintln!(
            "trpo point2d: random {random:.2}, last-50 training episodes {last:.2}, trained mean \
             policy {after:.2}; {accepted}/25 steps accepted, max KL {max:.5}"
        );
        assert!(accepted >= 20, "{accepted} accepted steps");
        assert!(
            after > 0.3 * random && last > 0.5 * random,
            "{after} {last} vs {random}"
        );
    }

    #[test]
    fn without_reward_a_zero_initialised_critic_leaves_every_network_unchanged() {
        // Rewards all 0: V ≡ 0 gives advantages and value targets of exactly 0, so TRPO takes
        // no step and the critic does not move; a randomly initialised critic's noise is
        // normalised into a full trust-region step.
        let run = |zero_init_critic: bool| {
            let mut rng = Pcg64Mcg::new(9);
            let config = TrpoConfig {
                batch: 200,
                zero_init_critic,
                ..Default::default()
            };
            let mut agent = Trpo::new(2, 2, config.clone(), &mut rng).unwrap();
            let before = (
                agent.policy().flat_params(),
                agent.critic().params().to_vec(),
            );
            let mut stats = None;
            for t in 0..config.batch {
                let obs = [t as f32 / 200.0, 0.5];
                agent.act(&obs, true, &mut rng).unwrap();
                let last = t + 1 == config.batch;
                stats = agent.observe(0.0, &obs, false, last, &mut rng).unwrap();
            }
            assert_eq!(agent.updates(), 1);
            let kl = stats
                .unwrap()
                .values
                .iter()
                .find(|(k, _)| *k == "losses/kl")
                .unwrap()
                .1;
            let after = (
                agent.policy().flat_params(),
                agent.critic().params().to_vec(),
            );
            (before == after, kl)
        };
        assert_eq!(run(true), (true, 0.0));
        let (unchanged, kl) = run(false);
        assert!(!unchanged);
        assert!(kl > 0.5 * TrpoConfig::default().max_kl, "KL {kl}");
    }

    #[test]
    fn one_update_on_a_one_state_bandit_stays_in_the_trust_region_and_improves() {
        // One-step episodes on one observation, reward = the first action component: the
        // accepted step must lie within the KL bound, improve the surrogate and move the
        // first component's mean up.
        let mut rng = Pcg64Mcg::new(3);
        let config = TrpoConfig {
            batch: 500,
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            normalize_obs: false,
            ..Default::default()
        };
        let max_kl = config.max_kl;
        let mut agent = Trpo::new(1, 2, config, &mut rng).unwrap();
        let before = agent.policy().clone();
        let mut stats = None;
        for _ in 0..500 {
            let a = agent.act(&[0.5], true, &mut rng).unwrap();
            stats = agent.observe(a[0], &[0.5], true, false, &mut rng).unwrap();
        }
        let values = stats.expect("the 500th transition runs the update").values;
        let get = |key: &str| values.iter().find(|(k, _)| *k == key).unwrap().1;
        let (kl, gain) = (get("losses/kl"), get("losses/surrogate_improvement"));
        assert!(kl > 0.0 && kl <= max_kl, "KL {kl}");
        assert!(gain > 0.0, "surrogate gain {gain}");
        let x = columns(&[0.5], 1);
        let (mut m0, mut m1) = (Vec::new(), Vec::new());
        before
            .means_into(&x, &mut Workspace::new(), &mut m0)
            .unwrap();
        agent
            .policy()
            .means_into(&x, &mut Workspace::new(), &mut m1)
            .unwrap();
        assert!(m1[0] > m0[0] + 0.01, "{m0:?} → {m1:?}");
    }

    #[test]
    fn same_seed_gives_bit_identical_parameters_and_bad_input_is_an_error() {
        let run = || {
            let mut rng = Pcg64Mcg::new(4);
            let config = TrpoConfig {
                batch: 300,
                ..Default::default()
            };
            let mut agent = Trpo::new(2, 2, config, &mut rng).unwrap();
            train(&mut agent, &mut PointEnv::new(2, 30, 1), 900, &mut rng).unwrap();
            let mut p = agent.policy().flat_params();
            p.extend_from_slice(agent.critic().params());
            p.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        let mut rng = Pcg64Mcg::new(9);
        let config = TrpoConfig {
            batch: 10,
            ..Default::default()
        };
        let mut agent = Trpo::new(2, 2, config, &mut rng).unwrap();
        assert!(matches!(
            agent.observe(0.0, &[0.0, 0.0], false, false, &mut rng),
            Err(RlError::NoExploredAct)
        ));
        agent.act(&[0.0, 0.0], true, &mut rng).unwrap();
        assert!(matches!(
            agent.observe(f32::INFINITY, &[0.0, 0.0], false, false, &mut rng),
            Err(RlError::NonFinite { what: "reward", .. })
        ));
        let before = (agent.policy().clone(), agent.critic().clone());
        let mut last = Ok(None);
        for _ in 0..10 {
            agent.act(&[0.3, 0.1], true, &mut rng).unwrap();
            last = agent.observe(f32::MAX, &[0.3, 0.1], false, false, &mut rng);
        }
        assert!(matches!(last, Err(RlError::Diverged(_))), "{last:?}");
        assert_eq!((agent.policy().clone(), agent.critic().clone()), before);
        assert!(
            Trpo::new(
                2,
                2,
                TrpoConfig {
                    max_kl: 0.0,
                    ..Default::default()
                },
                &mut rng
            )
            .is_err()
        );
    }

    #[test]
    fn a_refused_observation_is_a_typed_error_that_changes_nothing() {
        let config = TrpoConfig {
            batch: 20,
            ..Default::default()
        };
        let make = || Trpo::new(2, 2, config.clone(), &mut Pcg64Mcg::new(8)).unwrap();
        let (mut a, mut b) = (make(), make());
        assert_eq!(assert_refusals_change_nothing(&mut a, &mut b, 2, 70), 3);
    }

    #[test]
    fn a_policy_copy_acts_as_the_learner_and_its_transitions_update_it_alike() {
        let config = TrpoConfig {
            batch: 20,
            ..Default::default()
        };
        let make = || Trpo::new(2, 2, config.clone(), &mut Pcg64Mcg::new(8)).unwrap();
        let (mut a, mut b) = (make(), make());
        assert_eq!(assert_actor_acts_as_the_learner(&mut a, &mut b, 2, 70), 3);
    }
}
