//! **Skew-Fit** as a start-state method (Pong et al., "Skew-Fit: State-Covering
//! Self-Supervised Reinforcement Learning", ICML 2020): fit a generative model to the visited
//! states and resample them with weights `p̂(s)^α`, `α ∈ [−1, 0)`, which moves the sampling
//! distribution towards uniform over the states seen (the paper proves convergence to uniform
//! coverage of the reachable set). As a start distribution it is GENE_e's closest cousin:
//! density-skewed states, without GENE's rejection on `|f0 − f1|` and without decoding new ones.
//!
//! Every `T` episodes (GENE's period for the environment):
//! 1. The VAE of GENE (gene-host's trainer, the same settings and `k`) is trained from scratch on
//!    the period's states (a uniform reservoir of up to `buffer_capacity`), as GENE trains it.
//! 2. Each state is encoded (`μ(s)`, gene-core's inference, as GENE does) and `p̂(s)` is the
//!    Gaussian KDE of the encodings (bandwidth `h`, GENE's 0.05) at its own encoding: the
//!    density the issue names, on the encodings rather than the VAE's ELBO, so that Skew-Fit and
//!    GENE differ only in how they use the same density.
//! 3. `T` start states are drawn from the reservoir with replacement, with probabilities
//!    `∝ p̂(s)^α` (computed in logs relative to the largest, as rlkit's
//!    `relative_probs_from_log_probs`), each checked by the environment (a refused draw is
//!    redrawn, up to `max_tries` draws per start).
//! 4. The reservoir is cleared; each episode then starts, with probability `p`, from the next of
//!    the `T` states (else from the initial state).
//!
//! `α = −1` by default: the value of the Skew-Fit paper's analysis (`p̂^{−1}·p̂` is uniform) and
//! of rlkit's reference pusher and pickup runs (`power=-1`; its door run uses `−0.5`).

use std::time::Instant;

use gene_core::kde::{Bandwidth, Encoded, Kde};
use gene_core::shape::AtShape;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use super::gene::{MAX_BUFFER_CAPACITY, MAX_PERIOD, MAX_STATE_DIM};
use super::{Reservoir, StageTimes, Start, StartError, StartStrategy, check_state};
use crate::vae::{HostVae, VaeConfig};

type Validity = Box<dyn FnMut(&[f32]) -> bool + Send>;

/// Largest `max_tries` [`SkewFit::new`] accepts.
pub const MAX_TRIES: usize = 100_000;

/// Settings of [`SkewFit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkewFitConfig {
    /// `T`: episodes between refits, and start states drawn per refit, 1..=100,000.
    pub period: usize,
    /// Probability of starting from a skewed state.
    pub p: f64,
    /// The skew `α`, in `[−1, 0)` (the Skew-Fit paper's range; default −1).
    pub alpha: f64,
    /// States held per period, 1..=1,000,000 (a uniform reservoir past it; default 20,000).
    pub buffer_capacity: usize,
    /// KDE bandwidth on the encodings (default GENE's 0.05).
    pub bandwidth: Bandwidth,
    /// Draws per start state before giving up on it when the environment refuses them.
    pub max_tries: usize,
    /// VAE settings (GENE's; `latent_dim` is `k`, `hidden` must be [`super::HIDDEN`]).
    pub vae: VaeConfig,
    /// Seed of the method's own RNG (reservoir, VAE training, resampling).
    pub seed: u64,
}

impl Default for SkewFitConfig {
    fn default() -> Self {
        Self {
            period: 200,
            p: 0.8,
            alpha: -1.0,
            buffer_capacity: 20_000,
            bandwidth: Bandwidth::DEFAULT,
            max_tries: 100,
            vae: VaeConfig::default(),
            seed: 0,
        }
    }
}

impl SkewFitConfig {
    /// Check every setting's range; [`StartError::InvalidConfig`] names the first one out.
    pub fn validate(&self) -> Result<(), StartError> {
        let invalid = |what| Err(StartError::InvalidConfig(what));
        if !(1..=MAX_PERIOD).contains(&self.period) {
            return invalid("period T must be in 1..=100000");
        }
        if !(0.0..=1.0).contains(&self.p) {
            return invalid("p must be in [0, 1]");
        }
        if !(-1.0..0.0).contains(&self.alpha) {
            return invalid("alpha must be in [-1, 0)");
        }
        if !(1..=MAX_BUFFER_CAPACITY).contains(&self.buffer_capacity) {
            return invalid("buffer_capacity must be in 1..=1000000");
        }
        if !(1..=MAX_TRIES).contains(&self.max_tries) {
            return invalid("max_tries must be in 1..=100000");
        }
        super::gene::validate_vae(&self.vae)
    }
}

/// What one refit saw and did (one entry of the method's report).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkewFitRefit {
    /// 1 for the first refit.
    pub refit: usize,
    /// Episodes ended when it ran.
    pub episode: u64,
    /// States the VAE and the KDE were fitted on.
    pub states: usize,
    /// VAE reconstruction error on them (normalised units).
    pub reconstruction_mse: f32,
    /// Effective sample size of the skewed weights, `(Σw)²/Σw²`, as a share of `states`
    /// (1: no skew; small: a few states carry the weight).
    pub effective_share: f64,
    /// The largest normalised weight.
    pub max_weight: f64,
    /// Draws the environment refused.
    pub refused: usize,
    /// Start states drawn (`T`, fewer only if `max_tries` draws in a row were refused).
    pub starts: usize,
    /// Time of each stage (train, encode, KDE fit, densities as `score`, resampling as
    /// `sample`).
    #[serde(rename = "times_s")]
    pub times: StageTimes,
}

/// Skew-Fit's period loop.
pub struct SkewFit {
    dim: usize,
    config: SkewFitConfig,
    rng: Pcg64,
    states: Reservoir,
    valid: Validity,
    starts: Vec<Vec<f32>>,
    next: usize,
    episodes: u64,
    refits: Vec<SkewFitRefit>,
}

impl std::fmt::Debug for SkewFit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SkewFit")
            .field("dim", &self.dim)
            .field("config", &self.config)
            .field("buffered", &self.states.len())
            .field("refits", &self.refits.len())
            .finish()
    }
}

/// The skewed weights `p̂_i^α / Σ_j p̂_j^α` of densities `p̂` (all `> 0`), computed in logs
/// relative to the largest (`exp(α ln p̂_i − max_j α ln p̂_j)`), so no power overflows.
pub fn skew_weights(densities: &[f64], alpha: f64) -> Vec<f64> {
    let logs: Vec<f64> = densities.iter().map(|f| alpha * f.ln()).collect();
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let w: Vec<f64> = logs.iter().map(|l| (l - top).exp()).collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|x| x / total).collect()
}

/// Index `i` with probability `weights[i]` (normalised, non-negative) from their running sums.
fn draw(cumulative: &[f64], rng: &mut impl RngCore) -> usize {
    let total = cumulative.last().copied().unwrap_or(0.0);
    let u = gene_core::rng::unit_f64(rng) * total;
    cumulative
        .partition_point(|&c| c <= u)
        .min(cumulative.len() - 1)
}

impl SkewFit {
    /// A Skew-Fit loop for states of `dim` components (1..=64); `valid` is the environment's
    /// check of start states.
    pub fn new(
        dim: usize,
        config: SkewFitConfig,
        valid: impl FnMut(&[f32]) -> bool + Send + 'static,
    ) -> Result<Self, StartError> {
        if dim == 0 || dim > MAX_STATE_DIM {
            return Err(StartError::InvalidConfig("state_dim must be in 1..=64"));
        }
        config.validate()?;
        Ok(Self {
            dim,
            config,
            rng: Pcg64::seed_from_u64(config.seed),
            states: Reservoir::new(dim, config.buffer_capacity),
            valid: Box::new(valid),
            starts: Vec::new(),
            next: 0,
            episodes: 0,
            refits: Vec::new(),
        })
    }

    /// One report per refit so far.
    pub fn refits(&self) -> &[SkewFitRefit] {
        &self.refits
    }

    /// The start states of the current period.
    pub fn starts(&self) -> &[Vec<f32>] {
        &self.starts
    }

    /// `p̂(s)` of every buffered state, in buffer order: the KDE of the encodings of `vae` at
    /// each state's own encoding.
    fn densities(&self, vae: &HostVae) -> Result<(Vec<f64>, StageTimes), StartError> {
        struct At<'a> {
            loop_: &'a SkewFit,
            vae: &'a HostVae,
        }
        impl AtShape for At<'_> {
            type Output = Result<(Vec<f64>, StageTimes), StartError>;
            fn at<const S: usize, const K: usize>(self) -> Self::Output {
                self.loop_.densities_at::<S, K>(self.vae)
            }
        }
        super::gene::at_shape(
            self.dim,
            self.config.vae.latent_dim,
            At { loop_: self, vae },
        )?
    }

    fn densities_at<const S: usize, const K: usize>(
        &self,
        host: &HostVae,
    ) -> Result<(Vec<f64>, StageTimes), StartError> {
        let vae = host.to_core_embedded::<S, K, 32, 32>()?;
        let mut times = StageTimes::default();
        let clock = Instant::now();
        let mut points = Vec::with_capacity(self.states.len());
        for (i, s) in self.states.iter().enumerate() {
            let mut padded = [0.0f32; S];
            padded[..self.dim].copy_from_slice(s);
            points.push(Encoded {
                z: vae.encode(&padded)?,
                source: i as u32,
            });
        }
        times.encode = clock.elapsed();
        let clock = Instant::now();
        // As GENE: a grid for k = 1, room for the expansion on collapsed encodings for k ≥ 2.
        let mut storage = vec![0.0; if K == 1 { 1 << 16 } else { 1 << 18 }];
        let kde = Kde::fit(&mut points, &mut storage, self.config.bandwidth)?;
        times.kde = clock.elapsed();
        let clock = Instant::now();
        let queries: Vec<[f32; K]> = kde.points().iter().map(|e| e.z).collect();
        let mut f = vec![0.0; queries.len()];
        kde.evaluate(&queries, &mut f)?;
        let mut by_state = vec![0.0; f.len()];
        for (e, &d) in kde.points().iter().zip(&f) {
            // The self term alone keeps a state's density above zero; rounding to zero (or a
            // clamped result) takes the smallest positive value, the largest weight.
            by_state[e.source as usize] = d.max(f64::MIN_POSITIVE);
        }
        times.score = clock.elapsed();
        Ok((by_state, times))
    }

    /// Run a refit now on the period's states: train, weigh, draw `T` starts, clear the
    /// reservoir. On error the reservoir and the previous starts are kept.
    pub fn refit(&mut self) -> Result<&SkewFitRefit, StartError> {
        let clock = Instant::now();
        let training: Vec<&[f32]> = self.states.iter().collect();
        let (vae, train) = HostVae::train(&training, &self.config.vae, &mut self.rng)?;
        let train_time = clock.elapsed();
        let (f, mut times) = self.densities(&vae)?;
        times.train = train_time;
        let clock = Instant::now();
        let w = skew_weights(&f, self.config.alpha);
        let effective_share = {
            let sq: f64 = w.iter().map(|x| x * x).sum();
            1.0 / sq / w.len() as f64
        };
        let max_weight = w.iter().copied().fold(0.0, f64::max);
        let cumulative: Vec<f64> = w
            .iter()
            .scan(0.0, |acc, x| {
                *acc += x;
                Some(*acc)
            })
            .collect();
        let mut starts = Vec::with_capacity(self.config.period);
        let mut refused = 0;
        for _ in 0..self.config.period {
            for _ in 0..self.config.max_tries {
                let s = self.states.get(draw(&cumulative, &mut self.rng));
                if (self.valid)(s) {
                    starts.push(s.to_vec());
                    break;
                }
                refused += 1;
            }
        }
        times.sample = clock.elapsed();
        let report = SkewFitRefit {
            refit: self.refits.len() + 1,
            episode: self.episodes,
            states: self.states.len(),
            reconstruction_mse: train.reconstruction_mse,
            effective_share,
            max_weight,
            refused,
            starts: starts.len(),
            times,
        };
        self.starts = starts;
        self.next = 0;
        self.states.clear();
        self.refits.push(report);
        Ok(&self.refits[self.refits.len() - 1])
    }
}

impl StartStrategy for SkewFit {
    fn name(&self) -> &'static str {
        "skew-fit"
    }

    fn observe(&mut self, state: &[f32]) -> Result<(), StartError> {
        check_state(state, self.dim)?;
        self.states.push(state, &mut self.rng);
        Ok(())
    }

    /// Every `T` episodes, refit. A refit error is returned after the episode is counted (the
    /// loop stays usable with the previous starts; the next period retries).
    fn end_episode(&mut self, _success: bool) -> Result<(), StartError> {
        self.episodes += 1;
        if self.episodes.is_multiple_of(self.config.period as u64) && self.states.len() > 0 {
            self.refit()?;
        }
        Ok(())
    }

    fn next_start(&mut self, rng: &mut dyn RngCore) -> Start {
        if self.starts.is_empty() || gene_core::rng::unit_f64(rng) >= self.config.p {
            return Start::Initial;
        }
        let s = self.starts[self.next % self.starts.len()].clone();
        self.next += 1;
        Start::Generated(s)
    }

    fn report(&self) -> super::MethodReport {
        super::MethodReport::SkewFit(self.refits.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Draws from a known, non-uniform distribution on `[0, 1]`: density `2x` (a triangle).
    fn triangle(rng: &mut Pcg64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| gene_core::rng::unit_f64(rng).sqrt() as f32)
            .collect()
    }

    #[test]
    fn the_skew_moves_a_triangular_sample_towards_uniform() {
        // With the true density as p̂, α = −1 makes the resampled states uniform; with the KDE
        // of a 1-D VAE's encodings it must move them most of the way.
        let config = SkewFitConfig {
            period: 2000,
            p: 1.0,
            vae: VaeConfig {
                latent_dim: 1,
                ..VaeConfig::default()
            },
            seed: 3,
            ..SkewFitConfig::default()
        };
        let mut sf = SkewFit::new(1, config, |_| true).unwrap();
        let mut rng = Pcg64::seed_from_u64(11);
        // One 10-state "episode" each, 2,000 episodes: 20,000 states.
        for e in 0..2000 {
            for x in triangle(&mut rng, 10) {
                sf.observe(&[x]).unwrap();
            }
            sf.end_episode(e % 7 == 0).unwrap();
        }
        assert_eq!(sf.refits().len(), 1);
        let starts: Vec<f32> = sf.starts().iter().map(|s| s[0]).collect();
        assert_eq!(starts.len(), 2000);
        // Share in the lower half: 0.25 for the triangle, 0.5 for uniform.
        let lower = starts.iter().filter(|&&x| x < 0.5).count() as f64 / 2000.0;
        let below_tenth = starts.iter().filter(|&&x| x < 0.1).count() as f64 / 2000.0;
        assert!(
            (0.4..0.6).contains(&lower),
            "lower half {lower} (triangle 0.25, uniform 0.5)"
        );
        // The triangle puts 1% below 0.1; uniform 10%.
        assert!(below_tenth > 0.05, "below 0.1: {below_tenth}");
        let r = &sf.refits()[0];
        assert!(r.effective_share < 1.0 && r.effective_share > 0.3, "{r:?}");
    }

    #[test]
    fn weights_are_inverse_density_normalised_and_the_skew_range_is_checked() {
        let w = skew_weights(&[1.0, 2.0, 4.0], -1.0);
        let want = [4.0 / 7.0, 2.0 / 7.0, 1.0 / 7.0];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-15, "{w:?}");
        }
        let half = skew_weights(&[1.0, 4.0], -0.5);
        assert!((half[0] - 2.0 / 3.0).abs() < 1e-15, "{half:?}");
        // Far-apart densities do not underflow to a zero total.
        let tiny = skew_weights(&[1e-300, 1e300], -1.0);
        assert!(tiny[0] > 0.999_999 && tiny.iter().all(|x| x.is_finite()));
        for alpha in [0.0, 0.5, -1.5, f64::NAN] {
            let config = SkewFitConfig {
                alpha,
                ..SkewFitConfig::default()
            };
            assert!(SkewFit::new(2, config, |_| true).is_err(), "alpha {alpha}");
        }
        assert!(SkewFit::new(0, SkewFitConfig::default(), |_| true).is_err());
        let config = SkewFitConfig {
            max_tries: 0,
            ..SkewFitConfig::default()
        };
        assert!(SkewFit::new(2, config, |_| true).is_err());
    }

    #[test]
    fn refused_states_are_never_handed_out() {
        let config = SkewFitConfig {
            period: 50,
            p: 1.0,
            vae: VaeConfig {
                latent_dim: 1,
                epochs: 2,
                ..VaeConfig::default()
            },
            ..SkewFitConfig::default()
        };
        let mut sf = SkewFit::new(1, config, |s: &[f32]| s[0] < 0.5).unwrap();
        let mut rng = Pcg64::seed_from_u64(4);
        for _ in 0..50 {
            for _ in 0..20 {
                sf.observe(&[gene_core::rng::unit_f64(&mut rng) as f32])
                    .unwrap();
            }
            sf.end_episode(false).unwrap();
        }
        let r = &sf.refits()[0];
        assert!(r.refused > 0 && r.starts == 50, "{r:?}");
        let mut run_rng = Pcg64::seed_from_u64(5);
        for _ in 0..200 {
            match sf.next_start(&mut run_rng) {
                Start::Generated(s) => assert!(s[0] < 0.5, "{s:?}"),
                Start::Initial => panic!("p = 1 with starts"),
            }
        }
        assert!(sf.observe(&[f32::INFINITY]).is_err());
    }
}
