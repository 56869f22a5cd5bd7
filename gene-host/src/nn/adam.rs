//! Adam (Kingma & Ba, 2015) over flat parameter vectors, with PyTorch's update formula, and
//! gradient-norm clipping.

use super::{NnError, Real};

/// Adam hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Step size α (default: 1e-3, PyTorch's; the GENE VAE uses 1e-4).
    pub learning_rate: f64,
    /// Decay of the first-moment estimate β1 (default: 0.9).
    pub beta1: f64,
    /// Decay of the second-moment estimate β2 (default: 0.999).
    pub beta2: f64,
    /// Added to `√v̂` in the denominator, ε (default: 1e-8).
    pub epsilon: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
        }
    }
}

impl AdamConfig {
    fn validate(&self) -> Result<(), NnError> {
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(NnError::InvalidHyperparameter("learning rate must be > 0"));
        }
        if !((0.0..1.0).contains(&self.beta1) && (0.0..1.0).contains(&self.beta2)) {
            return Err(NnError::InvalidHyperparameter("betas must be in [0, 1)"));
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(NnError::InvalidHyperparameter("epsilon must be > 0"));
        }
        Ok(())
    }
}

/// Adam state for one flat parameter vector:
/// `m ← β1 m + (1 − β1) g`, `v ← β2 v + (1 − β2) g²`,
/// `θ ← θ − (α / (1 − β1ᵗ)) · m / (√v / √(1 − β2ᵗ) + ε)` (PyTorch's form), with moments
/// below 1e-30 in magnitude flushed to zero (they would otherwise go subnormal).
#[derive(Debug, PartialEq)]
pub struct Adam<T> {
    /// Hyperparameters; the learning rate may be changed between steps (schedules).
    pub config: AdamConfig,
    m: Vec<T>,
    v: Vec<T>,
    steps: u64,
}

impl<T: Clone> Clone for Adam<T> {
    fn clone(&self) -> Self {
        Self {
            config: self.config,
            m: self.m.clone(),
            v: self.v.clone(),
            steps: self.steps,
        }
    }

    /// Reuses `self`'s moment buffers (a backup taken every update does not allocate).
    fn clone_from(&mut self, source: &Self) {
        self.config = source.config;
        self.m.clone_from(&source.m);
        self.v.clone_from(&source.v);
        self.steps = source.steps;
    }
}

impl<T: Real> Adam<T> {
    /// Fresh state (zero moments) for `num_params` parameters.
    /// Errors: [`NnError::InvalidHyperparameter`] for a config out of range.
    pub fn new(num_params: usize, config: AdamConfig) -> Result<Self, NnError> {
        config.validate()?;
        Ok(Self {
            config,
            m: vec![T::zero(); num_params],
            v: vec![T::zero(); num_params],
            steps: 0,
        })
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Forget the moments and the step count.
    pub fn reset(&mut self) {
        self.m.fill(T::zero());
        self.v.fill(T::zero());
        self.steps = 0;
    }

    /// One update of `params` along `grad` (descent). Errors on length mismatches, a config
    /// made invalid since construction, or a non-finite gradient (nothing is changed then).
    pub fn step(&mut self, params: &mut [T], grad: &[T]) -> Result<(), NnError> {
        for (what, len) in [("parameters", params.len()), ("gradient", grad.len())] {
            if len != self.m.len() {
                return Err(NnError::DimensionMismatch {
                    what,
                    expected: self.m.len(),
                    got: len,
                });
            }
        }
        self.config.validate()?;
        if let Some(index) = super::first_non_finite(grad) {
            return Err(NnError::NonFinite {
                what: "gradient",
                index,
            });
        }
        self.steps += 1;
        let c = &self.config;
        let t = self.steps.min(i32::MAX as u64) as i32;
        let bias1 = 1.0 - c.beta1.powi(t);
        let bias2 = 1.0 - c.beta2.powi(t);
        let step_size: T = nalgebra::convert(c.learning_rate / bias1);
        let inv_sqrt_bias2: T = nalgebra::convert(1.0 / bias2.sqrt());
        let (b1, b2): (T, T) = (nalgebra::convert(c.beta1), nalgebra::convert(c.beta2));
        let (one_b1, one_b2): (T, T) = (
            nalgebra::convert(1.0 - c.beta1),
            nalgebra::convert(1.0 - c.beta2),
        );
        let eps: T = nalgebra::convert(c.epsilon);
        let n = params.len();
        // Every slice re-sliced to `n` and the square root by the instruction
        // ([`super::sqrt`]), so that the loop vectorises (it stayed scalar before: 37-40% of a
        // batch-16 VAE training's time). Element-wise IEEE operations round the same in vector
        // lanes, so the bits do not change.
        let (m, v) = (&mut self.m[..n], &mut self.v[..n]);
        let (params, grad) = (&mut params[..n], &grad[..n]);
        // Moments of parameters whose gradient stays zero (dead ReLUs) decay geometrically into
        // subnormal floats, where arithmetic is ~100× slower; flushed to zero below 1e-30, where
        // their effect on the step (≤ α·1e-30/ε) is nil.
        let tiny: T = nalgebra::convert(1e-30);
        let k = Coefficients {
            b1,
            b2,
            one_b1,
            one_b2,
            step_size,
            inv_sqrt_bias2,
            eps,
            tiny,
        };
        #[cfg(target_arch = "x86_64")]
        if super::small_gemm::has_avx2() {
            // SAFETY: AVX2 is present (checked above).
            unsafe { update_avx2(m, v, params, grad, &k) };
            return Ok(());
        }
        update(m, v, params, grad, &k);
        Ok(())
    }
}

/// One step's scalars, in `T`.
#[derive(Clone, Copy)]
struct Coefficients<T> {
    b1: T,
    b2: T,
    one_b1: T,
    one_b2: T,
    step_size: T,
    inv_sqrt_bias2: T,
    eps: T,
    tiny: T,
}

/// The moments and parameters after one step, element by element (equal-length slices).
#[inline(always)]
fn update<T: Real>(m: &mut [T], v: &mut [T], params: &mut [T], grad: &[T], k: &Coefficients<T>) {
    let n = params.len();
    let (m, v, grad) = (&mut m[..n], &mut v[..n], &grad[..n]);
    // Indexed over equal-length slices so that the loop vectorises.
    for i in 0..n {
        let g = grad[i];
        let mi = k.b1 * m[i] + k.one_b1 * g;
        let vi = k.b2 * v[i] + k.one_b2 * g * g;
        let mi = if mi.abs() < k.tiny { T::zero() } else { mi };
        let vi = if vi < k.tiny { T::zero() } else { vi };
        m[i] = mi;
        v[i] = vi;
        params[i] -= k.step_size * mi / (super::sqrt(vi) * k.inv_sqrt_bias2 + k.eps);
    }
}

/// [`update`] compiled for AVX2: eight `f32` (four `f64`) lanes a vector instead of SSE2's
/// four (two); each lane's operations (multiplies, adds, the square root and the division, all
/// correctly rounded, no FMA) are the same, so the bits are.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2<T: Real>(
    m: &mut [T],
    v: &mut [T],
    params: &mut [T],
    grad: &[T],
    k: &Coefficients<T>,
) {
    update(m, v, params, grad, k);
}

/// The Euclidean norm of several gradient slices taken together.
pub fn grad_norm<T: Real>(grads: &[&[T]]) -> T {
    grads
        .iter()
        .flat_map(|g| g.iter())
        .fold(T::zero(), |acc, &g| acc + g * g)
        .sqrt()
}

/// Scale `grad` so that its norm is at most `max_norm`; returns the norm before clipping.
/// Errors: [`NnError::InvalidHyperparameter`] unless `max_norm > 0`, [`NnError::NonFinite`]
/// for a NaN or infinite gradient (left unchanged).
pub fn clip_grad_norm<T: Real>(grad: &mut [T], max_norm: T) -> Result<T, NnError> {
    clip_grad_norm_many(&mut [grad], max_norm)
}

/// [`clip_grad_norm`] over several slices with one joint norm (e.g. an encoder and a decoder
/// trained by one loss).
pub fn clip_grad_norm_many<T: Real>(grads: &mut [&mut [T]], max_norm: T) -> Result<T, NnError> {
    if !(max_norm.is_finite() && max_norm > T::zero()) {
        return Err(NnError::InvalidHyperparameter("max_norm must be > 0"));
    }
    let norm = grads
        .iter()
        .flat_map(|g| g.iter())
        .fold(T::zero(), |acc, &g| acc + g * g)
        .sqrt();
    if !norm.is_finite() {
        let index = grads
            .iter()
            .flat_map(|g| g.iter())
            .position(|g| !g.is_finite())
            .unwrap_or(0);
        return Err(NnError::NonFinite {
            what: "gradient",
            index,
        });
    }
    if norm > max_norm {
        let scale = max_norm / norm;
        grads
            .iter_mut()
            .flat_map(|g| g.iter_mut())
            .for_each(|g| *g *= scale);
    }
    Ok(norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_on_a_quadratic_matches_hand_computation() {
        // L(θ) = ½ Σ a_i θ_i², g = a ⊙ θ. θ0 = [1, −2, 0.5], a = [2, 1, 4] → g = [2, −2, 2].
        // Step 1: m = 0.1 g, v = 0.001 g², m̂ = g, v̂ = g², θ1 = θ0 − α g / (|g| + ε).
        let a = [2.0f64, 1.0, 4.0];
        let mut theta = [1.0f64, -2.0, 0.5];
        let lr = 0.1;
        let mut adam = Adam::new(
            3,
            AdamConfig {
                learning_rate: lr,
                ..Default::default()
            },
        )
        .unwrap();
        let grad: Vec<f64> = theta.iter().zip(&a).map(|(t, a)| t * a).collect();
        adam.step(&mut theta, &grad).unwrap();
        let expected = [
            1.0 - lr * 2.0 / (2.0 + 1e-8),
            -2.0 + lr * 2.0 / (2.0 + 1e-8),
            0.5 - lr * 2.0 / (2.0 + 1e-8),
        ];
        for (t, e) in theta.iter().zip(&expected) {
            assert!((t - e).abs() < 1e-15, "{t} vs {e}");
        }
        // Second step by hand for θ_0: g = 2·0.9 = 1.8, m = 0.09·2... computed explicitly.
        let g2: Vec<f64> = theta.iter().zip(&a).map(|(t, a)| t * a).collect();
        let m = 0.9 * (0.1 * 2.0) + 0.1 * g2[0];
        let v = 0.999 * (0.001 * 4.0) + 0.001 * g2[0] * g2[0];
        let want =
            theta[0] - (lr / (1.0 - 0.81)) * m / (v.sqrt() / (1.0f64 - 0.998_001).sqrt() + 1e-8);
        adam.step(&mut theta, &g2).unwrap();
        assert!((theta[0] - want).abs() < 1e-14, "{} vs {want}", theta[0]);
        assert_eq!(adam.steps(), 2);
        // Many steps converge to the minimum at 0.
        for _ in 0..2000 {
            let g: Vec<f64> = theta.iter().zip(&a).map(|(t, a)| t * a).collect();
            adam.step(&mut theta, &g).unwrap();
        }
        assert!(theta.iter().all(|t| t.abs() < 1e-2), "{theta:?}");
    }

    #[test]
    fn adam_rejects_bad_input_without_changing_anything() {
        assert!(matches!(
            Adam::<f32>::new(
                2,
                AdamConfig {
                    learning_rate: 0.0,
                    ..Default::default()
                }
            ),
            Err(NnError::InvalidHyperparameter(_))
        ));
        assert!(matches!(
            Adam::<f32>::new(
                2,
                AdamConfig {
                    beta2: 1.0,
                    ..Default::default()
                }
            ),
            Err(NnError::InvalidHyperparameter(_))
        ));
        let mut adam = Adam::<f32>::new(2, AdamConfig::default()).unwrap();
        let mut p = [1.0f32, 2.0];
        assert!(matches!(
            adam.step(&mut p, &[1.0]),
            Err(NnError::DimensionMismatch {
                expected: 2,
                got: 1,
                ..
            })
        ));
        assert!(matches!(
            adam.step(&mut p, &[1.0, f32::NAN]),
            Err(NnError::NonFinite { index: 1, .. })
        ));
        assert_eq!((p, adam.steps()), ([1.0, 2.0], 0));
    }

    #[test]
    fn clipping_scales_to_the_max_norm_and_only_when_above() {
        let mut g = [3.0f64, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 10.0).unwrap(), 5.0);
        assert_eq!(g, [3.0, 4.0]);
        assert_eq!(clip_grad_norm(&mut g, 1.0).unwrap(), 5.0);
        assert!((g[0] - 0.6).abs() < 1e-15 && (g[1] - 0.8).abs() < 1e-15);
        let (mut a, mut b) = ([3.0f64], [4.0f64]);
        assert_eq!(
            clip_grad_norm_many(&mut [&mut a, &mut b], 2.5).unwrap(),
            5.0
        );
        assert_eq!((a, b), ([1.5], [2.0]));
        assert!((grad_norm(&[&a, &b]) - 2.5).abs() < 1e-15);
        assert!(matches!(
            clip_grad_norm(&mut [1.0f64, f64::INFINITY], 1.0),
            Err(NnError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            clip_grad_norm(&mut [1.0f64], 0.0),
            Err(NnError::InvalidHyperparameter(_))
        ));
    }
}
