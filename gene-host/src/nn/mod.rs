//! Neural-network training by hand over nalgebra: batched MLPs with backward passes and
//! forward-mode JVPs ([`mlp`]), Adam and gradient-norm clipping ([`adam`]), Polyak averaging of
//! target networks ([`soft_update`]), and the small random-number helpers they share (uniform
//! draws are gene-core's `rng::unit_f64`). Every random draw comes from an RNG the caller
//! passes in.

pub mod adam;
pub mod mlp;
mod small_gemm;
pub mod tanh;

use gene_core::rng::unit_f64;
use rand_core::RngCore;

pub use adam::{Adam, AdamConfig, clip_grad_norm, clip_grad_norm_many, grad_norm};
pub use mlp::{Activation, Init, Mlp, StridedView, Workspace, activate, dot};

/// The scalars the networks run on: `f32` for training, `f64` for finite-difference tests.
pub trait Real: nalgebra::RealField + Copy {}

impl<T: nalgebra::RealField + Copy> Real for T {}

/// `x.sqrt()` by the hardware instruction for `f32` and `f64`. nalgebra's own path goes
/// through libm (gene-core turns on its `libm` feature), whose `sqrt` is inline assembly that
/// keeps a loop from vectorising; both are correctly rounded, so the bits are the same.
#[inline(always)]
pub fn sqrt<T: Real>(x: T) -> T {
    use std::any::TypeId;
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        // SAFETY: `T` is `f32` (same type id), so both copies are between identical types.
        unsafe {
            let v: f32 = std::mem::transmute_copy(&x);
            std::mem::transmute_copy(&v.sqrt())
        }
    } else if TypeId::of::<T>() == TypeId::of::<f64>() {
        // SAFETY: as above, for `f64`.
        unsafe {
            let v: f64 = std::mem::transmute_copy(&x);
            std::mem::transmute_copy(&v.sqrt())
        }
    } else {
        x.sqrt()
    }
}

/// `s` as `f32`s, when `T` is `f32` (the type of the hand-written kernels).
pub(crate) fn as_f32<T: Real>(s: &[T]) -> Option<&[f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()).then(|| {
        // SAFETY: `T` is `f32` (same type id): same layout, same length.
        unsafe { std::slice::from_raw_parts(s.as_ptr().cast::<f32>(), s.len()) }
    })
}

/// [`as_f32`] for a mutable slice.
pub(crate) fn as_f32_mut<T: Real>(s: &mut [T]) -> Option<&mut [f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()).then(|| {
        // SAFETY: as in `as_f32`; the borrow of `s` is handed on.
        unsafe { std::slice::from_raw_parts_mut(s.as_mut_ptr().cast::<f32>(), s.len()) }
    })
}

/// The index of the first NaN or infinite value of `x`, if any. On `f32` the common case (all
/// finite) is one pass of integer maxima over the magnitudes' bits, which vectorises, where
/// `position(|v| !v.is_finite())` stops to test every value.
pub fn first_non_finite<T: Real>(x: &[T]) -> Option<usize> {
    if let Some(v) = as_f32(x) {
        let largest = v.iter().fold(0u32, |m, v| m.max(v.to_bits() & 0x7fff_ffff));
        if largest < 0x7f80_0000 {
            return None;
        }
    }
    x.iter().position(|v| !v.is_finite())
}

/// Everything that can go wrong in [`crate::nn`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NnError {
    /// Layer sizes that do not make a network.
    #[error("invalid network shape: {0}")]
    InvalidShape(&'static str),
    /// A length or row count differs from what the network needs.
    #[error("{what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was measured.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Given size.
        got: usize,
    },
    /// A batch with no samples.
    #[error("empty batch")]
    EmptyBatch,
    /// `backward` was called on a workspace without a forward pass of this network.
    #[error("backward pass without a forward pass of this network on the workspace")]
    NoForwardPass,
    /// A weight gradient asked of a workspace whose forward pass did not keep its input
    /// ([`mlp::Mlp::predict`]).
    #[error("weight gradients need the input, which this forward pass (predict) did not keep")]
    NoInputCached,
    /// A NaN or infinite value at `index` of `what`.
    #[error("{what} {index} is NaN or infinite")]
    NonFinite {
        /// Which kind of value.
        what: &'static str,
        /// Position of the first bad value.
        index: usize,
    },
    /// An optimiser or clipping hyperparameter out of range.
    #[error("invalid hyperparameter: {0}")]
    InvalidHyperparameter(&'static str),
}

/// `target ← τ·source + (1 − τ)·target`, element by element (Polyak averaging of DDPG/MADDPG
/// target networks). Errors: [`NnError::DimensionMismatch`] for different lengths,
/// [`NnError::InvalidHyperparameter`] for τ outside `[0, 1]`; `target` is then unchanged.
pub fn soft_update(target: &mut [f32], source: &[f32], tau: f32) -> Result<(), NnError> {
    if target.len() != source.len() {
        return Err(NnError::DimensionMismatch {
            what: "soft update source parameters",
            expected: target.len(),
            got: source.len(),
        });
    }
    if !(0.0..=1.0).contains(&tau) {
        return Err(NnError::InvalidHyperparameter(
            "soft update tau must be in [0, 1]",
        ));
    }
    let keep = 1.0 - tau;
    for (t, &s) in target.iter_mut().zip(source) {
        *t = tau * s + keep * *t;
    }
    Ok(())
}

/// A standard normal draw (one of a [`normal_pair`]).
#[inline]
pub fn standard_normal(rng: &mut impl RngCore) -> f64 {
    let (a, _) = normal_pair(rng);
    a
}

/// Two independent standard normal draws (Marsaglia's polar method: no trigonometry, a
/// rejection loop that accepts with probability π/4). The loop is bounded: after 64 rejections
/// (probability 2⁻¹⁴³ for a sound RNG; a stuck generator) it falls back to Box–Muller.
#[inline]
pub fn normal_pair(rng: &mut impl RngCore) -> (f64, f64) {
    for _ in 0..64 {
        let u = 2.0 * unit_f64(rng) - 1.0;
        let v = 2.0 * unit_f64(rng) - 1.0;
        let s = u * u + v * v;
        if s > 0.0 && s < 1.0 {
            let f = (-2.0 * s.ln() / s).sqrt();
            return (u * f, v * f);
        }
    }
    // 1 − u ∈ (0, 1], so the logarithm is finite.
    let r = (-2.0 * (1.0 - unit_f64(rng)).ln()).sqrt();
    let (sin, cos) = (std::f64::consts::TAU * unit_f64(rng)).sin_cos();
    (r * cos, r * sin)
}

/// Fill `out` with standard normal draws, two per [`normal_pair`].
pub fn fill_standard_normal<T: Real>(rng: &mut impl RngCore, out: &mut [T]) {
    let mut chunks = out.chunks_exact_mut(2);
    for pair in &mut chunks {
        let (a, b) = normal_pair(rng);
        pair[0] = nalgebra::convert(a);
        pair[1] = nalgebra::convert(b);
    }
    if let [last] = chunks.into_remainder() {
        *last = nalgebra::convert(standard_normal(rng));
    }
}

/// A uniform index in `0..n` (`n > 0`) by a widening multiply (bias below 2⁻⁶⁴·n).
#[inline]
pub fn uniform_index(rng: &mut impl RngCore, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

/// Fisher–Yates shuffle.
pub fn shuffle<X>(rng: &mut impl RngCore, items: &mut [X]) {
    for i in (1..items.len()).rev() {
        items.swap(i, uniform_index(rng, i + 1));
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;

    #[test]
    fn normals_have_unit_moments_and_shuffle_is_a_permutation() {
        let mut rng = Pcg64Mcg::new(9);
        let mut z = vec![0.0f64; 20_001];
        fill_standard_normal(&mut rng, &mut z);
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / z.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
        let mut v: Vec<usize> = (0..100).collect();
        shuffle(&mut rng, &mut v);
        assert_ne!(v, (0..100).collect::<Vec<_>>());
        v.sort_unstable();
        assert_eq!(v, (0..100).collect::<Vec<_>>());
        assert!((0..1000).all(|_| uniform_index(&mut rng, 7) < 7));
    }

    #[test]
    fn soft_update_is_polyak_averaging() {
        let mut target = [1.0f32, -2.0, 4.0];
        let source = [3.0f32, 2.0, 0.0];
        soft_update(&mut target, &source, 0.25).unwrap();
        // 0.25·s + 0.75·t: [0.75 + 0.75, 0.5 − 1.5, 0 + 3].
        assert_eq!(target, [1.5, -1.0, 3.0]);
        soft_update(&mut target, &source, 1.0).unwrap();
        assert_eq!(target, source);
        let before = target;
        soft_update(&mut target, &[9.0; 3], 0.0).unwrap();
        assert_eq!(target, before);
        let mut t = [0.0f32, 10.0];
        soft_update(&mut t, &[10.0, 0.0], 0.1).unwrap();
        assert_eq!(t, [1.0, 9.0]);
        assert!(matches!(
            soft_update(&mut target, &[0.0; 2], 0.5),
            Err(NnError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            soft_update(&mut target, &source, 1.5),
            Err(NnError::InvalidHyperparameter(_))
        ));
        assert_eq!(target, before);
    }
}
