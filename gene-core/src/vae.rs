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
    /// [`Error::NonFiniteState`] for a non-finite one. [`fit_min_max`] is the same fit for a
    /// run-time number of components.
    pub fn fit<'a>(states: impl IntoIterator<Item = &'a [f32; S]>) -> Result<Self> {
        let mut n = Self::identity();
        fit_min_max(
            states.into_iter().map(|s| s.as_slice()),
            &mut n.lo,
            &mut n.scale,
        )?;
        Ok(n)
    }

    /// `(s − lo) / scale`.
    #[inline]
    pub fn normalise(&self, s: &[f32; S]) -> SVector<f32, S> {
        let mut x = SVector::<f32, S>::zeros();
        normalise_into(&self.lo, &self.scale, s, x.as_mut_slice());
        x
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

/// [`Normaliser::fit`] for states of a run-time number of components, into storage the caller
/// owns: `lo` receives the component-wise minimum and `scale` the range (1 for a component
/// that never varied), bit for bit what the const-size fit gives. Every state and `scale` must
/// be as long as `lo`.
///
/// Errors: [`Error::DimensionMismatch`] for a state or `scale` of another length,
/// [`Error::NonFiniteState`] for a non-finite state, [`Error::EmptyBuffers`] for no states.
/// On error `lo` and `scale` hold unspecified values.
pub fn fit_min_max<'a>(
    states: impl IntoIterator<Item = &'a [f32]>,
    lo: &mut [f32],
    scale: &mut [f32],
) -> Result<()> {
    let dim = lo.len();
    if scale.len() != dim {
        return Err(Error::DimensionMismatch {
            expected: dim,
            got: scale.len(),
        });
    }
    // `scale` holds the running maximum until the end.
    let hi = scale;
    lo.fill(f32::INFINITY);
    hi.fill(f32::NEG_INFINITY);
    let mut any = false;
    for s in states {
        if s.len() != dim {
            return Err(Error::DimensionMismatch {
                expected: dim,
                got: s.len(),
            });
        }
        check_finite(s)?;
        any = true;
        for d in 0..dim {
            lo[d] = lo[d].min(s[d]);
            hi[d] = hi[d].max(s[d]);
        }
    }
    if !any {
        return Err(Error::EmptyBuffers);
    }
    for d in 0..dim {
        let r = hi[d] - lo[d];
        hi[d] = if r.is_finite() && r > f32::EPSILON * lo[d].abs().max(1.0) {
            r
        } else {
            1.0
        };
    }
    Ok(())
}

/// The map of [`Normaliser::normalise`], `(s − lo) / scale`, for a run-time number of
/// components: `out[d] = (s[d] − lo[d]) / scale[d]` for every `d` of the shortest of the four.
#[inline]
pub fn normalise_into(lo: &[f32], scale: &[f32], s: &[f32], out: &mut [f32]) {
    for (((o, &x), &l), &c) in out.iter_mut().zip(s).zip(lo).zip(scale) {
        *o = (x - l) / c;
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

    fn for_each_param_embedded(&self, state_dim: usize, f: &mut impl FnMut(f32)) {
        self.l1.for_each_param_embedded(state_dim, H1, f);
        self.l2.for_each_param(f);
        self.mu.for_each_param(f);
        self.log_var.for_each_param(f);
    }

    fn set_params_embedded(
        &mut self,
        state_dim: usize,
        next: &mut impl FnMut() -> Option<f32>,
    ) -> bool {
        self.l1.set_params_embedded(state_dim, H1, next)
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

    /// A VAE with every weight zero and the identity normaliser (`const`: see
    /// [`Model::zeros`](crate::Model::zeros)).
    pub const fn zeros() -> Self {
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

    /// Number of network parameters of the VAE for `state_dim` components (`≤ S`) with this
    /// type's `K`, `H1`, `H2`: what [`Vae::from_embedded_params`] reads.
    pub const fn params_len(state_dim: usize) -> usize {
        let encoder = state_dim * H1 + H1 + H1 * H2 + H2 + 2 * (H2 * K + K);
        let decoder = K * H1 + H1 + H1 * H2 + H2 + H2 * state_dim + state_dim;
        encoder + decoder
    }

    /// A VAE from a flat parameter slice in the documented order.
    /// Errors: [`Error::DimensionMismatch`] for a wrong length, [`Error::NonFiniteState`] for a
    /// non-finite parameter, [`Error::InvalidParameter`] for a normaliser with a non-finite
    /// value or a scale ≤ 0.
    pub fn from_params(normaliser: Normaliser<S>, params: &[f32]) -> Result<Self> {
        Self::from_embedded_params(S, &normaliser.lo, &normaliser.scale, params)
    }

    /// Embed the VAE of a smaller state, `state_dim ≤ S` components (normaliser `lo`, `scale`
    /// and `params` for that size, in the documented order), in this type: the extra input
    /// components get weight 0 and an identity normaliser, the extra outputs weight and bias 0.
    /// Encoding a state padded with anything, and the first `state_dim` components of a
    /// decoded state, are then exactly those of the smaller VAE. This is how one compiled
    /// shape serves every state size up to `S` (the C ABI, runtime-sized hosts).
    ///
    /// Errors: [`Error::DimensionMismatch`] for `state_dim > S` or slices of the wrong length,
    /// [`Error::NonFiniteState`] for a non-finite parameter, [`Error::InvalidParameter`] for a
    /// bad normaliser.
    pub fn from_embedded_params(
        state_dim: usize,
        lo: &[f32],
        scale: &[f32],
        params: &[f32],
    ) -> Result<Self> {
        if state_dim > S || state_dim == 0 {
            return Err(Error::DimensionMismatch {
                expected: S,
                got: state_dim,
            });
        }
        for len in [lo.len(), scale.len()] {
            if len != state_dim {
                return Err(Error::DimensionMismatch {
                    expected: state_dim,
                    got: len,
                });
            }
        }
        let expected = Self::params_len(state_dim);
        if params.len() != expected {
            return Err(Error::DimensionMismatch {
                expected,
                got: params.len(),
            });
        }
        check_finite(params)?;
        let mut normaliser = Normaliser::identity();
        normaliser.lo[..state_dim].copy_from_slice(lo);
        normaliser.scale[..state_dim].copy_from_slice(scale);
        if !normaliser.is_valid() {
            return Err(Error::InvalidParameter(
                "normaliser must be finite with scale > 0",
            ));
        }
        let mut vae = Self::zeros();
        vae.normaliser = normaliser;
        let mut it = params.iter().copied();
        let complete = vae.set_params_embedded(state_dim, &mut || it.next());
        debug_assert!(complete);
        Ok(vae)
    }

    /// Visit every network parameter in the documented order.
    pub fn for_each_param(&self, f: &mut impl FnMut(f32)) {
        self.for_each_param_embedded(S, f);
    }

    /// Visit the parameters of the embedded VAE for `state_dim` components (the inverse of
    /// [`Vae::from_embedded_params`]).
    pub fn for_each_param_embedded(&self, state_dim: usize, f: &mut impl FnMut(f32)) {
        self.encoder.for_each_param_embedded(state_dim, f);
        self.decoder.l1.for_each_param(f);
        self.decoder.l2.for_each_param(f);
        self.decoder.l3.for_each_param_embedded(H2, state_dim, f);
    }

    pub(crate) fn set_params_embedded(
        &mut self,
        state_dim: usize,
        next: &mut impl FnMut() -> Option<f32>,
    ) -> bool {
        self.encoder.set_params_embedded(state_dim, next)
            && self.decoder.l1.set_params(next)
            && self.decoder.l2.set_params(next)
            && self.decoder.l3.set_params_embedded(H2, state_dim, next)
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

    /// The run-time fit is the const-size one, constant components and errors included.
    #[test]
    fn slice_fit_matches_the_const_fit() {
        let states = [[1.0, 5.0, 2.0], [3.0, -5.0, 2.0], [2.0, 0.0, 2.0]];
        let (mut lo, mut scale) = ([0.0f32; 3], [0.0f32; 3]);
        fit_min_max(states.iter().map(|s| s.as_slice()), &mut lo, &mut scale).unwrap();
        let n = Normaliser::<3>::fit(states.iter()).unwrap();
        assert_eq!((lo, scale), (n.lo, n.scale));
        let mut x = [0.0f32; 3];
        normalise_into(&lo, &scale, &states[1], &mut x);
        assert_eq!(x.as_slice(), n.normalise(&states[1]).as_slice());
        let short: [&[f32]; 2] = [&[1.0, 2.0, 3.0], &[1.0, 2.0]];
        assert_eq!(
            fit_min_max(short, &mut lo, &mut scale),
            Err(Error::DimensionMismatch {
                expected: 3,
                got: 2
            })
        );
        assert_eq!(
            fit_min_max([&[1.0f32, 2.0, 3.0][..]], &mut lo, &mut scale[..2]),
            Err(Error::DimensionMismatch {
                expected: 3,
                got: 2
            })
        );
        assert_eq!(
            fit_min_max([&[1.0f32, f32::INFINITY, 3.0][..]], &mut lo, &mut scale),
            Err(Error::NonFiniteState { index: 1 })
        );
        assert_eq!(
            fit_min_max(core::iter::empty(), &mut lo, &mut scale),
            Err(Error::EmptyBuffers)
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

    /// A VAE for 2 components embedded in one for 5 encodes and decodes exactly the same.
    #[test]
    fn embedded_vae_matches_the_small_one_bit_for_bit() {
        type Small = Vae<2, 1, 4, 3>;
        type Big = Vae<5, 1, 4, 3>;
        let params: [f32; Small::PARAMS] =
            core::array::from_fn(|i| libm::sinf(i as f32 * 1.3) * 0.7);
        let (lo, scale) = ([-1.0f32, 0.5], [2.0f32, 0.25]);
        let small = Small::from_params(Normaliser { lo, scale }, &params).unwrap();
        assert_eq!(Big::params_len(2), Small::PARAMS);
        let big = Big::from_embedded_params(2, &lo, &scale, &params).unwrap();
        for j in 0..50 {
            let s = [libm::sinf(j as f32) * 3.0, libm::cosf(j as f32 * 0.7)];
            let z = small.encode(&s).unwrap();
            assert_eq!(
                big.encode(&[s[0], s[1], 0.0, 0.0, 0.0]).unwrap()[0].to_bits(),
                z[0].to_bits()
            );
            let d = big.decode(&z);
            assert_eq!(&d[..2], &small.decode(&z));
            assert_eq!(&d[2..], &[0.0; 3]);
        }
        let mut back = [0.0f32; Small::PARAMS];
        let mut n = 0;
        big.for_each_param_embedded(2, &mut |p| {
            back[n] = p;
            n += 1;
        });
        assert_eq!((n, back), (Small::PARAMS, params));
        assert!(Big::from_embedded_params(6, &lo, &scale, &params).is_err());
        assert!(Big::from_embedded_params(2, &lo, &scale, &params[1..]).is_err());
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
