//! Exploration noise for deterministic-policy learners (MADDPG): independent Gaussian noise,
//! or the Ornstein-Uhlenbeck process that DDPG (Lillicrap et al., "Continuous control with
//! deep reinforcement learning", ICLR 2016, "Experiment details": θ = 0.15, σ = 0.2) adds to its actions
//! and that the GENE paper names for vanilla MADDPG.
//!
//! The OU process is discretised as in openai/baselines' `OrnsteinUhlenbeckActionNoise`
//! (`baselines/ddpg/noise.py`; its defaults θ = 0.15, dt = 1e-2, and `ou_0.2` for σ):
//! `x ← x + θ (μ − x) dt + σ √dt · N(0, I)`, with `μ = 0`, and `x` reset to 0 at the start of
//! every episode (baselines resets the noise when an episode ends). The paper does not give a
//! dt; with dt = 1e-2 the process is a slowly drifting walk over a 50-step episode (after `t`
//! steps its standard deviation is about `σ √(t·dt)`, 0.14 at t = 50), so consecutive actions
//! share a direction; dt = 1 gives the faster, larger noise of many DDPG ports (stationary
//! standard deviation `σ / √(1 − (1 − θ)²)` ≈ 0.38).

use rand_core::RngCore;

use super::RlError;
use crate::nn::fill_standard_normal;

/// Which noise a learner adds to its deterministic actions while exploring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExplorationNoise {
    /// Independent `N(0, σ²)` per component and step.
    Gaussian {
        /// Standard deviation σ (DDPG/TD3 practice for a unit action box: 0.1).
        sigma: f64,
    },
    /// The Ornstein-Uhlenbeck process of the module docs, one per action component, reset
    /// at every episode start.
    OrnsteinUhlenbeck {
        /// Mean-reversion rate θ (default 0.15, DDPG).
        theta: f64,
        /// Scale σ (default 0.2, DDPG).
        sigma: f64,
        /// Time step dt of the discretisation (default 1e-2, openai/baselines).
        dt: f64,
    },
}

impl Default for ExplorationNoise {
    /// DDPG's Ornstein-Uhlenbeck noise with openai/baselines' discretisation.
    fn default() -> Self {
        Self::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            dt: 1e-2,
        }
    }
}

impl ExplorationNoise {
    /// Errors: [`RlError::InvalidConfig`] for a negative or non-finite σ, or θ or dt not
    /// positive and finite, or `θ·dt > 1` (the mean reversion would overshoot).
    pub fn validate(&self) -> Result<(), RlError> {
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        match *self {
            Self::Gaussian { sigma } if !non_negative(sigma) => Err(RlError::InvalidConfig(
                "Gaussian exploration sigma must be >= 0",
            )),
            Self::OrnsteinUhlenbeck { theta, sigma, dt }
                if !(non_negative(sigma) && positive(theta) && positive(dt))
                    || theta * dt > 1.0 =>
            {
                Err(RlError::InvalidConfig(
                    "OU exploration needs sigma >= 0, theta > 0, dt > 0 and theta·dt <= 1",
                ))
            }
            _ => Ok(()),
        }
    }
}

/// The noise of one learner: its kind and, for OU, the process state of every action
/// component.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseProcess {
    kind: ExplorationNoise,
    state: Vec<f32>,
    draws: Vec<f32>,
}

impl NoiseProcess {
    /// A process for `dim` action components, at 0.
    /// Errors: as [`ExplorationNoise::validate`].
    pub fn new(kind: ExplorationNoise, dim: usize) -> Result<Self, RlError> {
        kind.validate()?;
        Ok(Self {
            kind,
            state: vec![0.0; dim],
            draws: vec![0.0; dim],
        })
    }

    /// The kind and settings.
    pub fn kind(&self) -> ExplorationNoise {
        self.kind
    }

    /// The next noise vector (one value per action component), drawing from `rng`.
    pub fn sample(&mut self, rng: &mut dyn RngCore) -> &[f32] {
        let mut rng = rng;
        fill_standard_normal(&mut rng, &mut self.draws);
        match self.kind {
            ExplorationNoise::Gaussian { sigma } => {
                let sigma = sigma as f32;
                for (x, z) in self.state.iter_mut().zip(&self.draws) {
                    *x = sigma * z;
                }
            }
            ExplorationNoise::OrnsteinUhlenbeck { theta, sigma, dt } => {
                let decay = (theta * dt) as f32;
                let scale = (sigma * dt.sqrt()) as f32;
                for (x, z) in self.state.iter_mut().zip(&self.draws) {
                    *x += -decay * *x + scale * z;
                }
            }
        }
        &self.state
    }

    /// Back to 0 (call at every episode start; Gaussian noise has no state to reset).
    pub fn reset(&mut self) {
        self.state.fill(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn ou_step_is_the_baselines_recursion() {
        // x1 = 0 + σ√dt z0; x2 = x1 − θ dt x1 + σ√dt z1, with z the same standard normals.
        let kind = ExplorationNoise::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            dt: 1e-2,
        };
        let mut p = NoiseProcess::new(kind, 3).unwrap();
        let mut rng = Pcg64Mcg::new(4);
        let mut twin = Pcg64Mcg::new(4);
        let (mut z0, mut z1) = (vec![0.0f32; 3], vec![0.0f32; 3]);
        fill_standard_normal(&mut twin, &mut z0);
        fill_standard_normal(&mut twin, &mut z1);
        let x1 = p.sample(&mut rng).to_vec();
        let x2 = p.sample(&mut rng).to_vec();
        for k in 0..3 {
            let e1 = 0.02 * z0[k];
            let e2 = e1 - 0.0015 * e1 + 0.02 * z1[k];
            assert!((x1[k] - e1).abs() < 1e-7 && (x2[k] - e2).abs() < 1e-7);
        }
        p.reset();
        assert_eq!(p.state, vec![0.0; 3]);
    }

    #[test]
    fn ou_is_correlated_and_has_its_stationary_spread_gaussian_is_not() {
        // θ 0.15, σ 0.2, dt 1: stationary variance σ²/(1 − (1 − θ)²) = 0.04/0.2775, lag-1
        // correlation 1 − θ = 0.85. Gaussian σ 0.3: variance 0.09, no correlation.
        let moments = |kind: ExplorationNoise| {
            let mut p = NoiseProcess::new(kind, 1).unwrap();
            let mut rng = Pcg64Mcg::new(9);
            for _ in 0..1000 {
                p.sample(&mut rng);
            }
            let xs: Vec<f64> = (0..200_000)
                .map(|_| f64::from(p.sample(&mut rng)[0]))
                .collect();
            let n = xs.len() as f64;
            let mean = xs.iter().sum::<f64>() / n;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            let lag = xs
                .windows(2)
                .map(|w| (w[0] - mean) * (w[1] - mean))
                .sum::<f64>()
                / (n - 1.0)
                / var;
            (var, lag)
        };
        let (var, lag) = moments(ExplorationNoise::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            dt: 1.0,
        });
        assert!((var - 0.04 / 0.2775).abs() < 0.01, "OU variance {var}");
        assert!((lag - 0.85).abs() < 0.01, "OU lag-1 correlation {lag}");
        let (var, lag) = moments(ExplorationNoise::Gaussian { sigma: 0.3 });
        assert!((var - 0.09).abs() < 0.002, "Gaussian variance {var}");
        assert!(lag.abs() < 0.01, "Gaussian lag-1 correlation {lag}");
    }

    #[test]
    fn bad_settings_are_typed_errors() {
        for kind in [
            ExplorationNoise::Gaussian { sigma: -0.1 },
            ExplorationNoise::Gaussian { sigma: f64::NAN },
            ExplorationNoise::OrnsteinUhlenbeck {
                theta: 0.0,
                sigma: 0.2,
                dt: 0.01,
            },
            ExplorationNoise::OrnsteinUhlenbeck {
                theta: 0.15,
                sigma: 0.2,
                dt: f64::INFINITY,
            },
            ExplorationNoise::OrnsteinUhlenbeck {
                theta: 3.0,
                sigma: 0.2,
                dt: 1.0,
            },
        ] {
            assert!(
                matches!(NoiseProcess::new(kind, 2), Err(RlError::InvalidConfig(_))),
                "{kind:?}"
            );
        }
        assert!(NoiseProcess::new(ExplorationNoise::default(), 2).is_ok());
    }
}
