//! **RND**, Random Network Distillation (Burda et al., "Exploration by Random Network
//! Distillation", 2018), the GENE paper's exploration baseline on the Maze (appendix: a target
//! network with hidden layers 32-32 and an 8-dimensional output, a predictor trained to mimic it
//! with learning rate 1e-4, the prediction error as intrinsic reward).
//!
//! A fixed, randomly initialised target network `f` and a predictor `f̂` of the same shape
//! (ReLU MLPs `obs → 32 → 32 → 8`), the predictor trained by Adam to match the target on the
//! observations the agent sees. The raw intrinsic reward of a transition is the prediction
//! error at its next observation, `e = mean_j (f̂(s')_j − f(s')_j)²` (RND's mean over the
//! outputs): small where the agent has often been, large where it has not. It is divided by a
//! running standard deviation of the intrinsic returns `R ← γ_int·R + e`, kept across episodes
//! (RND's reward normalisation; its intrinsic reward is non-episodic). [`Rnd`] wraps any
//! [`Agent`]: the inner learner gets `r + coef · e / σ_R` with the usual observation and flags,
//! and the predictor is trained every [`RndConfig::update_every`] transitions on the next
//! observations seen since the last update. [`RndBonus`] is the bonus alone, for other loops.
//!
//! What is whose. The GENE paper fixes the target's shape, the output size, the learning rate
//! and the error as the reward. RND's paper gives the error's form, the reward normalisation
//! (`γ_int` 0.99), 4 epochs per update, zero biases and the observation normalisation (running
//! mean and standard deviation, clipped to ±5). Our choices:
//! - the predictor has the target's shape (RND's is deeper; the GENE paper does not say), He
//!   initialisation (RND: orthogonal), minibatches of 50 from a batch of 200 transitions (PPO's
//!   rollout on the Maze; RND uses 4 minibatches);
//! - the intrinsic reward joins the extrinsic one as one reward, because the base learners have
//!   one critic (RND keeps two value heads, the intrinsic one non-episodic, and weighs their
//!   advantages 2 : 1, extrinsic first); the default `coef` 0.5 keeps that 2 : 1 weighting;
//! - RND normalises a rollout's rewards after collecting it; the inner learner here needs each
//!   reward at once, so a transition is normalised with the statistics as of the last update
//!   (`σ_R = 1` and observation mean 0, variance 1 before the first; RND first runs a random
//!   agent for them), and all statistics are refreshed at every update.
//!
//! Observation normalisation stays on for the Maze although its observations already lie in
//! `[0, 1]²`. Measured with PPO's defaults, no extrinsic reward, 150 episodes, seeds 1, 3, 5, 7,
//! counting the 0.1-cells visited (in all episodes; in the last 30): without a bonus (a random
//! policy: every advantage is 0) 26, 31, 27, 29 (26, 25, 27, 26); RND without the normalisation
//! 16, 21, 29, 30 (3, 2, 28, 8) — the predictor fits the whole field from the first corridors
//! (seed 1: the largest error over the field fell from 5.1 to 0.3 within 40 episodes) and PPO's
//! advantage normalisation turns what is left into noise that saturates the policy against a
//! wall; RND with it 26, 51, 34, 30 (20, 45, 20, 22). With zero biases both networks output exactly 0 at the normalised input 0, the mean
//! of the visited states, so that state looks familiar from the start; random biases were tried
//! and explored no better (31, 29, 54, 31; 31, 28, 3, 22 in the last 30 episodes).

use nalgebra::DMatrix;
use rand_core::RngCore;

use super::common::{
    RunningMeanStd, check_reward, check_vector, columns, gather, permutation, relu_mlp,
};
use super::{Agent, RlError, UpdateStats};
use crate::nn::{Adam, AdamConfig, Mlp, NnError, Workspace};

/// RND settings. Defaults: the GENE paper (networks, learning rate), RND (`gamma`, epochs,
/// observation clip), ours otherwise (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RndConfig {
    /// Hidden layers of the target and the predictor, ReLU (default 32-32, GENE appendix).
    pub hidden: Vec<usize>,
    /// Output size of both networks, the representation (default 8, GENE appendix).
    pub embedding_dim: usize,
    /// Adam step size of the predictor (default 1e-4, GENE appendix).
    pub learning_rate: f64,
    /// Weight of the normalised intrinsic reward added to the extrinsic reward (default 0.5:
    /// RND's 2 : 1 weighting of extrinsic to intrinsic). 0 passes the reward through unchanged.
    pub coef: f32,
    /// Transitions between predictor updates, and the batch each update trains on (default
    /// 200, PPO's rollout on the Maze).
    pub update_every: usize,
    /// Passes over each batch (default 4, RND).
    pub epochs: usize,
    /// Observations per Adam step; the last minibatch of an epoch takes the remainder
    /// (default 50).
    pub minibatch: usize,
    /// Discount `γ_int` of the intrinsic returns whose running standard deviation normalises
    /// the reward (default 0.99, RND).
    pub gamma: f64,
    /// Feed the networks observations normalised by running statistics, refreshed at every
    /// update (default true, RND; see the module docs for what it does on the Maze).
    pub normalize_obs: bool,
    /// Normalised observations are clipped to `[-obs_clip, obs_clip]` (default 5, RND).
    pub obs_clip: f64,
}

impl Default for RndConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32, 32],
            embedding_dim: 8,
            learning_rate: 1e-4,
            coef: 0.5,
            update_every: 200,
            epochs: 4,
            minibatch: 50,
            gamma: 0.99,
            normalize_obs: true,
            obs_clip: 5.0,
        }
    }
}

impl RndConfig {
    /// Checks every setting.
    pub fn validate(&self) -> Result<(), RlError> {
        if self.hidden.contains(&0) || self.embedding_dim == 0 {
            return Err(RlError::InvalidConfig(
                "hidden sizes and embedding_dim must be > 0",
            ));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(RlError::InvalidConfig("learning_rate must be > 0"));
        }
        if !(self.coef.is_finite() && self.coef >= 0.0) {
            return Err(RlError::InvalidConfig("coef must be finite and >= 0"));
        }
        if self.update_every == 0 || self.epochs == 0 || self.minibatch == 0 {
            return Err(RlError::InvalidConfig(
                "update_every, epochs and minibatch must be > 0",
            ));
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(RlError::InvalidConfig("gamma must lie in [0, 1)"));
        }
        if !(self.obs_clip.is_finite() && self.obs_clip > 0.0) {
            return Err(RlError::InvalidConfig("obs_clip must be > 0"));
        }
        Ok(())
    }
}

/// The RND bonus: target, predictor, and the running statistics that normalise it.
#[derive(Debug, Clone)]
pub struct RndBonus {
    config: RndConfig,
    obs_dim: usize,
    target: Mlp<f32>,
    predictor: Mlp<f32>,
    adam: Adam<f32>,
    target_ws: Workspace<f32>,
    predictor_ws: Workspace<f32>,
    grad: Vec<f32>,
    /// Statistics of the observations (used only with `normalize_obs`).
    obs_stats: RunningMeanStd,
    /// Statistics of the intrinsic returns; its standard deviation normalises the reward.
    return_stats: RunningMeanStd,
    /// The running intrinsic return `R` (RND's reward forward filter).
    intrinsic_return: f64,
    /// Next observations since the last update, one after another.
    batch_obs: Vec<f32>,
    /// `R` after each of them.
    batch_returns: Vec<f32>,
    /// Sum of their raw errors.
    batch_error: f64,
    updates: u64,
}

impl RndBonus {
    /// A bonus for observations of `obs_dim` components; both networks are drawn from `rng`.
    /// Errors: [`RlError::InvalidConfig`] for a bad setting or `obs_dim` 0.
    pub fn new(obs_dim: usize, config: RndConfig, rng: &mut dyn RngCore) -> Result<Self, RlError> {
        config.validate()?;
        if obs_dim == 0 {
            return Err(RlError::InvalidConfig("obs_dim must be > 0"));
        }
        let target = relu_mlp(obs_dim, &config.hidden, config.embedding_dim, 1.0, rng)?;
        let predictor = relu_mlp(obs_dim, &config.hidden, config.embedding_dim, 1.0, rng)?;
        let adam = Adam::new(
            predictor.num_params(),
            AdamConfig {
                learning_rate: config.learning_rate,
                ..AdamConfig::default()
            },
        )?;
        let mut obs_stats = RunningMeanStd::new(obs_dim);
        obs_stats.clip = config.obs_clip;
        Ok(Self {
            grad: vec![0.0; predictor.num_params()],
            obs_dim,
            target,
            predictor,
            adam,
            target_ws: Workspace::new(),
            predictor_ws: Workspace::new(),
            obs_stats,
            return_stats: RunningMeanStd::new(1),
            intrinsic_return: 0.0,
            batch_obs: Vec::new(),
            batch_returns: Vec::new(),
            batch_error: 0.0,
            updates: 0,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &RndConfig {
        &self.config
    }

    /// Predictor updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The predictor network (the target is fixed).
    pub fn predictor(&self) -> &Mlp<f32> {
        &self.predictor
    }

    /// The standard deviation `σ_R` that divides the raw error (1 before the first update).
    pub fn reward_scale(&self) -> f64 {
        (self.return_stats.var[0] + 1e-8).sqrt()
    }

    /// The raw error `e` at one observation, changing nothing but scratch buffers.
    pub fn prediction_error(&mut self, obs: &[f32]) -> Result<f32, RlError> {
        check_vector("observation", obs, self.obs_dim)?;
        let mut x = obs.to_vec();
        self.errors(&mut x).map(|e| e[0])
    }

    /// The normalised intrinsic reward `e / σ_R` of a transition that led to `next_obs`, which
    /// is then recorded; every `update_every` transitions the predictor is trained (with
    /// `rng`), and the update's stats are returned.
    pub fn intrinsic_reward(
        &mut self,
        next_obs: &[f32],
        rng: &mut dyn RngCore,
    ) -> Result<(f32, Option<UpdateStats>), RlError> {
        check_vector("next observation", next_obs, self.obs_dim)?;
        let (raw, normalised) = self.peek(next_obs)?;
        Ok((normalised, self.record(next_obs, raw, rng)?))
    }

    /// One predictor update on `obs` (samples of `obs_dim` values, one after another):
    /// `epochs` passes in shuffled minibatches, each an Adam step on the mean squared error.
    /// Returns the mean loss over the steps.
    pub fn train(&mut self, obs: &[f32], rng: &mut dyn RngCore) -> Result<f64, RlError> {
        let d = self.obs_dim;
        if obs.is_empty() || !obs.len().is_multiple_of(d) {
            return Err(RlError::BadInput(format!(
                "{} values are not a whole number of {d}-component observations",
                obs.len()
            )));
        }
        if let Some(index) = obs.iter().position(|v| !v.is_finite()) {
            return Err(RlError::NonFinite {
                what: "observation batch",
                agent: None,
                index,
            });
        }
        let mut x = obs.to_vec();
        if self.config.normalize_obs {
            self.obs_stats.normalize(&mut x);
        }
        let n = x.len() / d;
        let k = self.config.embedding_dim;
        let (mut minibatch, mut d_out) = (Vec::new(), Vec::new());
        let (mut loss_sum, mut steps) = (0.0f64, 0usize);
        for _ in 0..self.config.epochs {
            let order = permutation(n, rng);
            for idx in order.chunks(self.config.minibatch) {
                gather(&x, d, idx, &mut minibatch);
                let xb = columns(&minibatch, d);
                let m = idx.len();
                let scale = 1.0 / (m * k) as f32;
                self.target.forward(&xb, &mut self.target_ws)?;
                self.predictor.forward(&xb, &mut self.predictor_ws)?;
                let (target, prediction) = (
                    self.target_ws
                        .output_slice()
                        .ok_or(NnError::NoForwardPass)?,
                    self.predictor_ws
                        .output_slice()
                        .ok_or(NnError::NoForwardPass)?,
                );
                // L = mean over samples and outputs of (f̂ − f)²; ∂L/∂f̂ = 2(f̂ − f)/(m·k).
                d_out.clear();
                let mut loss = 0.0f64;
                for (p, t) in prediction.iter().zip(target) {
                    let diff = p - t;
                    loss += f64::from(diff * diff);
                    d_out.push(2.0 * diff * scale);
                }
                loss_sum += loss * f64::from(scale);
                steps += 1;
                let d_out = DMatrix::from_column_slice(k, m, &d_out);
                self.predictor
                    .backward(&mut self.predictor_ws, &d_out, &mut self.grad)?;
                self.adam.step(self.predictor.params_mut(), &self.grad)?;
            }
        }
        Ok(loss_sum / steps as f64)
    }

    /// The raw errors at `x` (samples one after another, raw observations; normalised in
    /// place when `normalize_obs`).
    fn errors(&mut self, x: &mut [f32]) -> Result<Vec<f32>, RlError> {
        if self.config.normalize_obs {
            self.obs_stats.normalize(x);
        }
        let xb = columns(x, self.obs_dim);
        self.target.forward(&xb, &mut self.target_ws)?;
        self.predictor.forward(&xb, &mut self.predictor_ws)?;
        let k = self.config.embedding_dim;
        let target = self
            .target_ws
            .output_slice()
            .ok_or(NnError::NoForwardPass)?;
        let prediction = self
            .predictor_ws
            .output_slice()
            .ok_or(NnError::NoForwardPass)?;
        Ok(prediction
            .chunks_exact(k)
            .zip(target.chunks_exact(k))
            .map(|(p, t)| p.iter().zip(t).map(|(p, t)| (p - t) * (p - t)).sum::<f32>() / k as f32)
            .collect())
    }

    /// `(e, e / σ_R)` at a checked observation; records nothing.
    fn peek(&mut self, next_obs: &[f32]) -> Result<(f32, f32), RlError> {
        let mut x = next_obs.to_vec();
        let raw = self.errors(&mut x)?[0];
        Ok((raw, (f64::from(raw) / self.reward_scale()) as f32))
    }

    /// Files a transition's next observation and raw error; trains when a batch is complete.
    fn record(
        &mut self,
        next_obs: &[f32],
        raw: f32,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        self.intrinsic_return = self.config.gamma * self.intrinsic_return + f64::from(raw);
        self.batch_obs.extend_from_slice(next_obs);
        self.batch_returns.push(self.intrinsic_return as f32);
        self.batch_error += f64::from(raw);
        if self.batch_returns.len() < self.config.update_every {
            return Ok(None);
        }
        if self.config.normalize_obs {
            self.obs_stats.update(&self.batch_obs);
        }
        let batch = std::mem::take(&mut self.batch_obs);
        let trained = self.train(&batch, rng);
        let mean_error = self.batch_error / self.batch_returns.len() as f64;
        if trained.is_ok() {
            self.return_stats.update(&self.batch_returns);
            self.updates += 1;
        }
        // The batch is spent either way (a failed update is reported, not retried).
        self.batch_obs = batch;
        self.batch_obs.clear();
        self.batch_returns.clear();
        self.batch_error = 0.0;
        Ok(Some(UpdateStats {
            values: vec![
                ("losses/rnd_predictor", trained?),
                ("charts/rnd_raw_error", mean_error),
                ("charts/rnd_reward_scale", self.reward_scale()),
            ],
        }))
    }
}

/// A learner with RND's bonus: passes `reward + coef · intrinsic` to `A`.
#[derive(Debug, Clone)]
pub struct Rnd<A> {
    bonus: RndBonus,
    inner: A,
}

impl<A: Agent> Rnd<A> {
    /// Wraps `inner`, whose observations have `obs_dim` components; the networks are drawn
    /// from `rng`. Errors: as [`RndBonus::new`].
    pub fn new(
        inner: A,
        obs_dim: usize,
        config: RndConfig,
        rng: &mut dyn RngCore,
    ) -> Result<Self, RlError> {
        Ok(Self {
            bonus: RndBonus::new(obs_dim, config, rng)?,
            inner,
        })
    }

    /// The bonus.
    pub fn bonus(&self) -> &RndBonus {
        &self.bonus
    }

    /// The bonus, mutably (e.g. for [`RndBonus::prediction_error`]).
    pub fn bonus_mut(&mut self) -> &mut RndBonus {
        &mut self.bonus
    }

    /// The wrapped learner.
    pub fn inner(&self) -> &A {
        &self.inner
    }

    /// The wrapped learner, mutably.
    pub fn inner_mut(&mut self) -> &mut A {
        &mut self.inner
    }

    /// Unwraps the learner.
    pub fn into_inner(self) -> A {
        self.inner
    }
}

impl<A: Agent> Agent for Rnd<A> {
    fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f32>, RlError> {
        self.inner.act(obs, explore, rng)
    }

    /// A bad reward or next observation is refused before the inner learner sees it, and
    /// changes nothing. An error of the inner learner leaves the bonus unchanged too. A failed
    /// predictor update (a non-finite gradient) is returned after the inner learner has taken
    /// the transition; its batch is dropped. Stats of a predictor update are appended to the
    /// inner learner's (or returned alone).
    fn observe(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        rng: &mut dyn RngCore,
    ) -> Result<Option<UpdateStats>, RlError> {
        check_reward(reward)?;
        check_vector("next observation", next_obs, self.bonus.obs_dim)?;
        let (raw, intrinsic) = self.bonus.peek(next_obs)?;
        let shaped = reward + self.bonus.config.coef * intrinsic;
        let inner = self
            .inner
            .observe(shaped, next_obs, terminated, truncated, rng)?;
        let ours = self.bonus.record(next_obs, raw, rng)?;
        Ok(match (inner, ours) {
            (Some(mut a), Some(b)) => {
                a.values.extend(b.values);
                Some(a)
            }
            (a, b) => a.or(b),
        })
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::rl::common::testenv::assert_refusals_change_nothing;
    use crate::rl::ppo::{Ppo, PpoConfig};

    /// An inner learner that records what it is given.
    #[derive(Debug, Default)]
    struct Recorder {
        rewards: Vec<f32>,
        next_obs: Vec<Vec<f32>>,
        flags: Vec<(bool, bool)>,
    }

    impl Agent for Recorder {
        fn act(&mut self, _: &[f32], _: bool, _: &mut dyn RngCore) -> Result<Vec<f32>, RlError> {
            Ok(vec![0.0, 0.0])
        }
        fn observe(
            &mut self,
            reward: f32,
            next_obs: &[f32],
            terminated: bool,
            truncated: bool,
            _rng: &mut dyn RngCore,
        ) -> Result<Option<UpdateStats>, RlError> {
            self.rewards.push(reward);
            self.next_obs.push(next_obs.to_vec());
            self.flags.push((terminated, truncated));
            Ok(None)
        }
    }

    fn mean(x: &[f32]) -> f64 {
        x.iter().map(|&v| f64::from(v)).sum::<f64>() / x.len() as f64
    }

    #[test]
    fn intrinsic_reward_falls_on_a_revisited_state_and_stays_high_on_an_unseen_one() {
        // The predictor alone (no observation statistics): one corner of the Maze's [0, 1]²
        // visited over and over, the opposite one never.
        let mut rng = Pcg64Mcg::new(1);
        let config = RndConfig {
            normalize_obs: false,
            ..RndConfig::default()
        };
        let mut rnd = Rnd::new(Recorder::default(), 2, config, &mut rng).unwrap();
        let (seen, far) = ([0.1f32, 0.9], [0.95f32, 0.05]);
        let before = (
            rnd.bonus_mut().prediction_error(&seen).unwrap(),
            rnd.bonus_mut().prediction_error(&far).unwrap(),
        );
        let mut updates = 0;
        for _ in 0..8000 {
            rnd.act(&seen, true, &mut rng).unwrap();
            if let Some(stats) = rnd.observe(0.0, &seen, false, false, &mut rng).unwrap() {
                assert_eq!(stats.values[0].0, "losses/rnd_predictor");
                updates += 1;
            }
        }
        assert_eq!((updates, rnd.bonus().updates()), (40, 40));
        let after = (
            rnd.bonus_mut().prediction_error(&seen).unwrap(),
            rnd.bonus_mut().prediction_error(&far).unwrap(),
        );
        // Seen with seed 1: 0.36 -> 0.015 at the visited state, 0.67 -> 0.45 at the far one.
        assert!(after.0 < 0.05 * before.0, "{before:?} -> {after:?}");
        assert!(after.1 > 0.5 * before.1, "{before:?} -> {after:?}");
        assert!(after.1 > 20.0 * after.0, "{after:?}");
        // What the learner was given fell as much (the extrinsic reward was 0 throughout).
        let r = &rnd.inner().rewards;
        let (first, last) = (mean(&r[..200]), mean(&r[r.len() - 200..]));
        assert!(first > 0.0 && last < 0.05 * first, "{first} -> {last}");
    }

    #[test]
    fn with_normalised_observations_a_visited_region_pays_less_than_an_unseen_one() {
        // Default settings: the agent keeps to a square 0.1 wide around one corner.
        let mut rng = Pcg64Mcg::new(1);
        let mut visits = Pcg64Mcg::new(2);
        let mut rnd = Rnd::new(Recorder::default(), 2, RndConfig::default(), &mut rng).unwrap();
        let (seen, far) = ([0.1f32, 0.9], [0.95f32, 0.05]);
        let square: Vec<[f32; 2]> = (0..16)
            .map(|i| {
                [
                    seen[0] - 0.04 + 0.08 * (i % 4) as f32 / 3.0,
                    seen[1] - 0.04 + 0.08 * (i / 4) as f32 / 3.0,
                ]
            })
            .collect();
        let errors = |rnd: &mut Rnd<Recorder>| {
            let inside: f32 = square
                .iter()
                .map(|s| rnd.bonus_mut().prediction_error(s).unwrap())
                .sum::<f32>()
                / 16.0;
            (inside, rnd.bonus_mut().prediction_error(&far).unwrap())
        };
        let mut before = None;
        for _ in 0..20_000 {
            let obs = seen.map(|v| v + gene_core::rng::uniform_f32(&mut visits, -0.05, 0.05));
            rnd.act(&obs, true, &mut rng).unwrap();
            rnd.observe(0.0, &obs, false, false, &mut rng).unwrap();
            // Measured once the first update has set the observation statistics.
            if rnd.bonus().updates() == 1 && before.is_none() {
                before = Some(errors(&mut rnd));
            }
        }
        let before = before.unwrap();
        let after = errors(&mut rnd);
        // Seen with seeds 1, 2: inside 2.5 -> 0.029, far 44.7 -> 0.72. The far error falls too
        // (it starts inflated: the far state normalises to the clip, ±5) but stays 24× higher.
        assert!(after.0 < 0.05 * before.0, "{before:?} -> {after:?}");
        assert!(after.1 > 10.0 * after.0, "{after:?}");
        let r = &rnd.inner().rewards;
        let (first, last) = (mean(&r[200..400]), mean(&r[r.len() - 200..]));
        assert!(first > 0.0 && last < 0.05 * first, "{first} -> {last}");
    }

    #[test]
    fn with_coef_zero_the_extrinsic_reward_passes_through_unchanged() {
        let mut rng = Pcg64Mcg::new(2);
        let config = RndConfig {
            coef: 0.0,
            ..RndConfig::default()
        };
        let mut rnd = Rnd::new(Recorder::default(), 2, config, &mut rng).unwrap();
        let mut with_bonus =
            Rnd::new(Recorder::default(), 2, RndConfig::default(), &mut rng).unwrap();
        let mut given = Vec::new();
        for t in 0..500 {
            let obs = [
                gene_core::rng::uniform_f32(&mut rng, 0.0, 1.0),
                gene_core::rng::uniform_f32(&mut rng, 0.0, 1.0),
            ];
            let reward = if t % 7 == 0 { 1.0 } else { 0.0 };
            let flags = (t % 7 == 0, t % 50 == 49);
            rnd.observe(reward, &obs, flags.0, flags.1, &mut rng)
                .unwrap();
            with_bonus
                .observe(reward, &obs, flags.0, flags.1, &mut rng)
                .unwrap();
            given.push((reward, obs.to_vec(), flags));
        }
        let inner = rnd.inner();
        for (t, (reward, obs, flags)) in given.iter().enumerate() {
            assert_eq!(inner.rewards[t].to_bits(), reward.to_bits(), "step {t}");
            assert_eq!(&inner.next_obs[t], obs);
            assert_eq!(inner.flags[t], *flags);
        }
        assert_eq!(rnd.bonus().updates(), 2, "the predictor still trains");
        let bonus = &with_bonus.inner().rewards;
        assert!(given.iter().zip(bonus).all(|((r, _, _), b)| b > r));
    }

    #[test]
    fn bad_input_and_settings_are_errors_that_change_nothing() {
        let mut rng = Pcg64Mcg::new(3);
        let mut rnd = Rnd::new(Recorder::default(), 2, RndConfig::default(), &mut rng).unwrap();
        for (reward, obs) in [
            (0.0, vec![f32::NAN, 0.5]),
            (0.0, vec![0.5]),
            (0.0, vec![0.5, 0.5, 0.5]),
            (f32::INFINITY, vec![0.5, 0.5]),
        ] {
            assert!(matches!(
                rnd.observe(reward, &obs, false, false, &mut rng),
                Err(RlError::NonFinite { .. } | RlError::WrongLength { .. })
            ));
        }
        assert!(
            rnd.inner().rewards.is_empty(),
            "the inner learner saw nothing"
        );
        assert!(rnd.bonus.batch_returns.is_empty() && rnd.bonus.intrinsic_return == 0.0);
        assert!(rnd.bonus_mut().prediction_error(&[0.1]).is_err());
        assert!(rnd.bonus_mut().train(&[0.1, 0.2, 0.3], &mut rng).is_err());
        assert!(rnd.bonus_mut().train(&[], &mut rng).is_err());
        assert!(rnd.bonus_mut().train(&[0.1, f32::NAN], &mut rng).is_err());
        let ok = RndConfig::default();
        for bad in [
            RndConfig {
                hidden: vec![32, 0],
                ..ok.clone()
            },
            RndConfig {
                embedding_dim: 0,
                ..ok.clone()
            },
            RndConfig {
                learning_rate: 0.0,
                ..ok.clone()
            },
            RndConfig {
                coef: f32::NAN,
                ..ok.clone()
            },
            RndConfig {
                coef: -1.0,
                ..ok.clone()
            },
            RndConfig {
                update_every: 0,
                ..ok.clone()
            },
            RndConfig {
                minibatch: 0,
                ..ok.clone()
            },
            RndConfig {
                gamma: 1.0,
                ..ok.clone()
            },
            RndConfig {
                obs_clip: 0.0,
                ..ok.clone()
            },
        ] {
            assert!(
                matches!(
                    Rnd::new(Recorder::default(), 2, bad.clone(), &mut rng),
                    Err(RlError::InvalidConfig(_))
                ),
                "{bad:?}"
            );
        }
        assert!(Rnd::new(Recorder::default(), 0, ok, &mut rng).is_err());
    }

    #[test]
    fn same_seed_gives_bit_identical_rewards_and_predictors() {
        let run = |seed: u128, normalize_obs: bool| {
            let mut rng = Pcg64Mcg::new(seed);
            let config = RndConfig {
                normalize_obs,
                update_every: 64,
                ..RndConfig::default()
            };
            let mut rnd = Rnd::new(Recorder::default(), 3, config, &mut rng).unwrap();
            let mut data = Pcg64Mcg::new(99);
            for t in 0..640 {
                let obs: Vec<f32> = (0..3)
                    .map(|_| gene_core::rng::uniform_f32(&mut data, -2.0, 2.0))
                    .collect();
                rnd.observe(
                    f32::from(u8::from(t % 9 == 0)),
                    &obs,
                    false,
                    false,
                    &mut rng,
                )
                .unwrap();
            }
            let mut bits: Vec<u32> = rnd.inner().rewards.iter().map(|r| r.to_bits()).collect();
            bits.extend(rnd.bonus().predictor().params().iter().map(|p| p.to_bits()));
            bits
        };
        // `Pcg64Mcg::new` sets the state's low bit, so seeds 2k and 2k + 1 are one generator.
        for normalize_obs in [false, true] {
            assert_eq!(run(4, normalize_obs), run(4, normalize_obs));
            assert_ne!(run(4, normalize_obs), run(6, normalize_obs));
        }
        assert_ne!(run(4, false), run(4, true));
    }

    #[test]
    fn a_boxed_learner_can_be_wrapped() {
        let mut rng = Pcg64Mcg::new(6);
        let inner: Box<dyn Agent> = Box::new(Recorder::default());
        let mut rnd = Rnd::new(inner, 2, RndConfig::default(), &mut rng).unwrap();
        assert_eq!(
            rnd.act(&[0.5, 0.5], true, &mut rng).unwrap(),
            vec![0.0, 0.0]
        );
        assert!(rnd.observe(1.0, &[0.5, 0.5], true, false, &mut rng).is_ok());
    }

    #[test]
    fn a_refused_observation_is_a_typed_error_that_changes_nothing() {
        // The inner learner refuses it; neither it nor the bonus changes.
        let make = || {
            let mut rng = Pcg64Mcg::new(8);
            let ppo_config = PpoConfig {
                batch: 20,
                ..Default::default()
            };
            let ppo = Ppo::new(2, 2, ppo_config, &mut rng).unwrap();
            let rnd_config = RndConfig {
                update_every: 25,
                ..RndConfig::default()
            };
            Rnd::new(ppo, 2, rnd_config, &mut rng).unwrap()
        };
        let (mut a, mut b) = (make(), make());
        assert_eq!(assert_refusals_change_nothing(&mut a, &mut b, 2, 70), 5);
        assert_eq!((a.bonus().updates(), b.bonus().updates()), (2, 2));
    }
}
