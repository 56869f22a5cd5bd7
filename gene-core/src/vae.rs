//! The VAE of DESIGN step 3 for inference: a state normaliser, an encoder
//! `S → H1 → H2 → (μ, log σ²) ∈ R^K × R^K` and a decoder `K → H1 → H2 → S`, ReLU hidden layers.
//! Training lives in gene-host; this is the one inference path for its weights.

use nalgebra::SVector;

use crate::error::{Error, Result, check_finite};
use crate::nn::{Activation, Dense, Mlp};

/// Per-component min–max scaling of states to `[0, 1]^S`, fitted on `B0 ∪ B1` at each refit.
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser<const S: usize> {
    /// Component-wise minimum of the fitted states.
    pub lo: [f32; S],
    /// Component-wise range (max − min); 1 for a component that never varied.
    pub scale: [f32; S],
}

impl<const S: usize> Default for Normaliser<S> {
    fn default() -> Self {
        Self::identity()
    }
}

impl<const S: usize> Normaliser<S> {
    /// The identity map (`lo = 0`, `scale = 1`).
    pub const fn identity() -> Self {
        Self {
            lo: [0.0; S],
            scale: [1.0; S],
        }
    }

    /// Fit on `states`: min and range per component. A constant component gets scale 1 so that
    /// the map stays invertible. Errors: [`Error::EmptyBuffers`] for no states,
    /// [`Error::NonFiniteState`] for a non-finite one.
    pub fn fit<'a>(states: impl IntoIterator<Item = &'a [f32; S]>) -> Result<Self> {
        let mut lo = [f32::INFINITY; S];
        let mut hi = [f32::NEG_INFINITY; S];
        let mut any = false;
        for s in states {
            check_finite(s)?;
            any = true;
            for d in 0..S {
                lo[d] = lo[d].min(s[d]);
                hi[d] = hi[d].max(s[d]);
            }
        }
        if !any {
            return Err(Error::EmptyBuffers);
        }
        let mut scale = [1.0; S];
        for d in 0..S {
            let r = hi[d] - lo[d];
            if r.is_finite() && r > f32::EPSILON * lo[d].abs().max(1.0) {
                scale[d] = r;
            }
        }
        Ok(Self { lo, scale })
    }

    /// `(s − lo) / scale`.
    #[inline]
    pub fn normalise(&self, s: &[f32; S]) -> SVector<f32, S> {
        SVector::from_fn(|d, _| (s[d] - self.lo[d]) / self.scale[d])
    }

    /// `x · scale + lo`.
    #[inline]
    pub fn denormalise(&self, x: &SVector<f32, S>) -> [f32; S] {
        core::array::from_fn(|d| x[d] * self.scale[d] + self.lo[d])
    }

    pub(crate) fn is_valid(&self) -> bool {
        self.lo.iter().all(|v| v.is_finite())
            && self.scale.iter().all(|v| v.is_finite() && *v > 0.0)
    }
}

/// The encoder: a two-layer ReLU trunk and two linear heads, `μ` and `log σ²`.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoder<const S: usize, const K: usize, const H1: usize, const H2: usize> {
    /// First hidden layer.
    pub l1: Dense<S, H1>,
    /// Second hidden layer.
    pub l2: Dense<H1, H2>,
    /// Mean head.
    pub mu: Dense<H2, K>,
    /// Log-variance head.
    pub log_var: Dense<H2, K>,
}

impl<const S: usize, const K: usize, const H1: usize, const H2: usize> Encoder<S, K, H1, H2> {
    /// Number of parameters.
    pub const PARAMS: usize = Dense::<S, H1>::PARAMS
        + Dense::<H1, H2>::PARAMS
        + Dense::<H2, K>::PARAMS
        + Dense::<H2, K>::PARAMS;

    fn trunk(&self, x: &SVector<f32, S>) -> SVector<f32, H2> {
        self.l2
            .forward(&self.l1.forward(x, Activation::Relu), Activation::Relu)
    }

    /// `μ(x)` for a normalised state: the encoding GENE uses (DESIGN step 4).
    pub fn mean(&self, x: &SVector<f32, S>) -> SVector<f32, K> {
        self.mu.forward(&self.trunk(x), Activation::Identity)
    }

    /// `(μ(x), log σ²(x))` for a normalised state.
    pub fn forward(&self, x: &SVector<f32, S>) -> (SVector<f32, K>, SVector<f32, K>) {
        let t = self.trunk(x);
        (
            self.mu.forward(&t, Activation::Identity),
            self.log_var.forward(&t, Activation::Identity),
        )
    }

    fn for_each_param(&self, f: &mut impl FnMut(f32)) {
        self.l1.for_each_param(f);
        self.l2.for_each_param(f);
        self.mu.for_each_param(f);
        self.log_var.for_each_param(f);
    }

    fn set_params(&mut self, next: &mut impl FnMut() -> Option<f32>) -> bool {
        self.l1.set_params(next)
            && self.l2.set_params(next)
            && self.mu.set_params(next)
            && self.log_var.set_params(next)
    }
}

/// A trained VAE: normaliser, encoder and decoder. `S` state components, `K` encoding
/// dimensions, hidden sizes `H1`, `H2` (paper: 32, 32) for both encoder and decoder.
///
/// Parameter order (for [`Vae::for_each_param`] and the model format): encoder `l1`, `l2`,
/// `mu`, `log_var`, then decoder `l1`, `l2`, `l3`; each layer row-major weights then bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Vae<const S: usize, const K: usize, const H1: usize, const H2: usize> {
    /// Maps states to the network's input space and back.
    pub normaliser: Normaliser<S>,
    /// `S → H1 → H2 → (μ, log σ²)`.
    pub encoder: Encoder<S, K, H1, H2>,
    /// `K → H1 → H2 → S`, ReLU hidden, linear output (Gaussian decoder mean).
    pub decoder: Mlp<K, H1, H2, S>,
}

impl<const S: usize, const K: usize, const H1: usize, const H2: usize> Vae<S, K, H1, H2> {
    /// Number of network parameters (the normaliser excluded).
    pub const PARAMS: usize = Encoder::<S, K, H1, H2>::PARAMS + Mlp::<K, H1, H2, S>::PARAMS;

    /// A VAE with every weight zero and the identity normaliser.
    pub fn zeros() -> Self {
        Self {
            normaliser: Normaliser::identity(),
            encoder: Encoder {
                l1: Dense::zeros(),
                l2: Dense::zeros(),
                mu: Dense::zeros(),
                log_var: Dense::zeros(),
            },
            decoder: Mlp::zeros(Activation::Relu, Activation::Identity),
        }
    }

    /// A VAE from a flat parameter slice in the documented order.
    /// Errors: [`Error::DimensionMismatch`] for a wrong length, [`Error::NonFiniteState`] for a
    /// non-finite parameter.
    pub fn from_params(normaliser: Normaliser<S>, params: &[f32]) -> Result<Self> {
        if params.len() != Self::PARAMS {
            return Err(Error::DimensionMismatch {
                expected: Self::PARAMS,
                got: params.len(),
            });
        }
        check_finite(params)?;
        if !normaliser.is_valid() {
            return Err(Error::InvalidParameter(
                "normaliser must be finite with scale > 0",
            ));
        }
        let mut vae = Self::zeros();
        vae.normaliser = normaliser;
        let mut it = params.iter().copied();
        let complete = vae.set_params(&mut || it.next());
        debug_assert!(complete);
        Ok(vae)
    }

    /// Visit every network parameter in the documented order.
    pub fn for_each_param(&self, f: &mut impl FnMut(f32)) {
        self.encoder.for_each_param(f);
        self.decoder.for_each_param(f);
    }

    pub(crate) fn set_params(&mut self, next: &mut impl FnMut() -> Option<f32>) -> bool {
        self.encoder.set_params(next) && self.decoder.set_params(next)
    }

    /// The encoding `μ(normalise(s))` of a state. Errors on a non-finite state.
    pub fn encode(&self, s: &[f32; S]) -> Result<[f32; K]> {
        check_finite(s)?;
        let mu = self.encoder.mean(&self.normaliser.normalise(s));
        Ok(mu.into())
    }

    /// The state `denormalise(decoder(z))` of an encoding.
    pub fn decode(&self, z: &[f32; K]) -> [f32; S] {
        let x = self.decoder.forward(&SVector::from(*z));
        self.normaliser.denormalise(&x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normaliser_maps_to_unit_box_and_back() {
        let states = [[1.0, 5.0, 2.0], [3.0, -5.0, 2.0], [2.0, 0.0, 2.0]];
        let n = Normaliser::<3>::fit(states.iter()).unwrap();
        assert_eq!(n.lo, [1.0, -5.0, 2.0]);
        assert_eq!(n.scale, [2.0, 10.0, 1.0]); // constant component keeps scale 1
        let x = n.normalise(&states[0]);
        assert_eq!(x.as_slice(), &[0.0, 1.0, 0.0]);
        assert_eq!(n.denormalise(&x), states[0]);
        assert_eq!(Normaliser::<3>::fit([].iter()), Err(Error::EmptyBuffers));
        let bad = [[0.0, f32::NAN, 0.0]];
        assert_eq!(
            Normaliser::<3>::fit(bad.iter()),
            Err(Error::NonFiniteState { index: 1 })
        );
    }

    #[test]
    fn vae_from_params_checks_length_and_values() {
        type V = Vae<2, 1, 3, 3>;
        let p = [0.5f32; V::PARAMS];
        assert!(V::from_params(Normaliser::identity(), &p).is_ok());
        assert_eq!(
            V::from_params(Normaliser::identity(), &p[1..]),
            Err(Error::DimensionMismatch {
                expected: V::PARAMS,
                got: V::PARAMS - 1
            })
        );
        let mut q = p;
        q[4] = f32::INFINITY;
        assert_eq!(
            V::from_params(Normaliser::identity(), &q),
            Err(Error::NonFiniteState { index: 4 })
        );
    }

    #[test]
    fn linear_vae_round_trips_by_hand() {
        // Encoder: relu trunk passes x (≥ 0) through identity blocks; μ = x0 − x1.
        // Decoder: z → relu([z, −z]) → identity → [h0, h1]: decodes z ≥ 0 to (z, 0).
        let mut v = Vae::<2, 1, 2, 2>::zeros();
        v.encoder.l1 = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        v.encoder.l2 = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        v.encoder.mu = Dense::from_rows(&[[1.0, -1.0]], &[0.0]);
        v.decoder.l1 = Dense::from_rows(&[[1.0], [-1.0]], &[0.0, 0.0]);
        v.decoder.l2 = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        v.decoder.l3 = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        v.normaliser = Normaliser {
            lo: [10.0, 0.0],
            scale: [2.0, 1.0],
        };
        // s = (11, 0.25) → x = (0.5, 0.25) → μ = 0.25 → decoder (0.25, 0) → s̃ = (10.5, 0)
        assert_eq!(v.encode(&[11.0, 0.25]).unwrap(), [0.25]);
        assert_eq!(v.decode(&[0.25]), [10.5, 0.0]);
        assert_eq!(
            v.encode(&[f32::NAN, 0.0]),
            Err(Error::NonFiniteState { index: 0 })
        );
    }
}
