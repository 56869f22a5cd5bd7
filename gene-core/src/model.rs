//! The versioned model format (postcard): what gene-host exports after a refit and what
//! firmware or a C simulator loads.
//!
//! Layout, in order:
//! 1. header (postcard struct [`Header`]): magic `b"GENE"`, format version, byte length of
//!    the payload that follows, state dimension `S`, encoding dimension `K`, hidden sizes
//!    `H1`, `H2`, normaliser kind (0 = min–max), KDE bandwidth;
//! 2. payload: the normaliser (`lo[S]`, then `scale[S]`), then the network parameters in
//!    [`Vae`]'s documented order, each an `f32` (postcard: 4 bytes little-endian);
//! 3. CRC-32 (IEEE) of everything before it, 4 bytes little-endian (counted in the payload
//!    length).
//!
//! Loading checks, in this order, and fails with: not starting with the magic →
//! [`Error::BadMagic`]; another version → [`Error::UnsupportedVersion`]; shorter than the
//! header says → [`Error::TruncatedModel`]; checksum → [`Error::ChecksumMismatch`]; other
//! shapes than the type → [`Error::ModelShapeMismatch`]; invalid values (a bandwidth outside
//! [`Bandwidth::RANGE`], a non-finite parameter or normaliser value, a normaliser scale `≤ 0`)
//! or trailing bytes → [`Error::MalformedModel`]. No input panics.

use core::mem::MaybeUninit;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kde::Bandwidth;
use crate::vae::{Normaliser, Vae};

/// The first four bytes of every model blob.
pub const MAGIC: [u8; 4] = *b"GENE";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u16 = 1;

/// The postcard header of a model blob.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// [`FORMAT_VERSION`].
    pub version: u16,
    /// Bytes after the header, checksum included.
    pub payload_len: u32,
    /// `S`.
    pub state_dim: u32,
    /// `K`.
    pub latent_dim: u32,
    /// `H1`.
    pub hidden1: u32,
    /// `H2`.
    pub hidden2: u32,
    /// 0: per-component min–max to `[0, 1]`.
    pub normaliser: u8,
    /// KDE bandwidth `h`, as stored: loading checks it into [`Model::bandwidth`], a
    /// [`Bandwidth`] (a bad one is [`Error::MalformedModel`], after the checksum).
    pub bandwidth: f32,
}

// `Model::init_from_blob_embedded` zeroes a model's bytes: zero must be a valid activation.
const _: () = assert!(crate::nn::Activation::Identity as u8 == 0);

/// Largest postcard encoding of a [`Header`] (varints at their widest).
const MAX_HEADER: usize = 4 + 3 + 5 * 5 + 1 + 4;

/// A trained VAE with the KDE bandwidth it was exported for: what a blob holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Model<const S: usize, const K: usize, const H1: usize, const H2: usize> {
    /// Normaliser, encoder and decoder.
    pub vae: Vae<S, K, H1, H2>,
    /// The bandwidth to use with these encodings.
    pub bandwidth: Bandwidth,
}

impl<const S: usize, const K: usize, const H1: usize, const H2: usize> Model<S, K, H1, H2> {
    const fn payload_len(state_dim: usize) -> usize {
        4 * (2 * state_dim + Vae::<S, K, H1, H2>::params_len(state_dim)) + 4
    }

    fn header(&self, state_dim: usize) -> Header {
        Header {
            magic: MAGIC,
            version: FORMAT_VERSION,
            payload_len: Self::payload_len(state_dim) as u32,
            state_dim: state_dim as u32,
            latent_dim: K as u32,
            hidden1: H1 as u32,
            hidden2: H2 as u32,
            normaliser: 0,
            bandwidth: self.bandwidth.get(),
        }
    }

    /// Bytes [`to_blob`](Self::to_blob) writes.
    pub fn blob_len(&self) -> usize {
        self.blob_len_embedded(S)
    }

    /// Bytes [`to_blob_embedded`](Self::to_blob_embedded) writes for `state_dim`.
    pub fn blob_len_embedded(&self, state_dim: usize) -> usize {
        let mut buf = [0u8; MAX_HEADER];
        postcard::to_slice(&self.header(state_dim), &mut buf).map_or(MAX_HEADER, |b| b.len())
            + Self::payload_len(state_dim)
    }

    /// Serialise into `buf`, returning the bytes written. [`Error::BufferTooSmall`] (with the
    /// size needed) when `buf` is too short; `buf` is then unspecified.
    pub fn to_blob(&self, buf: &mut [u8]) -> Result<usize> {
        self.to_blob_embedded(S, buf)
    }

    /// Serialise the VAE for the first `state_dim` components embedded in this one (see
    /// [`Vae::from_embedded_params`]) as a model of that size. [`Error::DimensionMismatch`] for
    /// `state_dim` 0 or above `S`; [`Error::BufferTooSmall`] as for [`to_blob`](Self::to_blob).
    pub fn to_blob_embedded(&self, state_dim: usize, buf: &mut [u8]) -> Result<usize> {
        if state_dim == 0 || state_dim > S {
            return Err(Error::DimensionMismatch {
                expected: S,
                got: state_dim,
            });
        }
        let required = self.blob_len_embedded(state_dim);
        if buf.len() < required {
            return Err(Error::BufferTooSmall { required });
        }
        let head = postcard::to_slice(&self.header(state_dim), buf)
            .map_err(|_| Error::BufferTooSmall { required })?
            .len();
        let mut at = head;
        let mut put = |v: f32| {
            buf[at..at + 4].copy_from_slice(&v.to_le_bytes());
            at += 4;
        };
        self.vae.normaliser.lo[..state_dim]
            .iter()
            .for_each(|&v| put(v));
        self.vae.normaliser.scale[..state_dim]
            .iter()
            .for_each(|&v| put(v));
        self.vae.for_each_param_embedded(state_dim, &mut put);
        let crc = crc32(&buf[..at]);
        buf[at..at + 4].copy_from_slice(&crc.to_le_bytes());
        Ok(at + 4)
    }

    /// A model with every weight zero, the identity normaliser and the default bandwidth: a
    /// `const` target for [`load_blob`](Self::load_blob), so that a model can live in a
    /// `static` (or any storage the caller owns) and be loaded in place.
    pub const fn zeros() -> Self {
        Self {
            vae: Vae::zeros(),
            bandwidth: Bandwidth::DEFAULT,
        }
    }

    /// Load a blob; see the module docs for the checks and their errors. Builds the model on
    /// the stack and returns it by value; [`load_blob`](Self::load_blob) loads in place.
    pub fn from_blob(blob: &[u8]) -> Result<Self> {
        let mut model = Self::zeros();
        model.load_blob(blob)?;
        Ok(model)
    }

    /// Load a blob whose state dimension may be smaller than `S`, embedding its VAE (see
    /// [`Vae::from_embedded_params`]); returns the model and the blob's state dimension. The
    /// encoding dimension and hidden sizes must match exactly.
    pub fn from_blob_embedded(blob: &[u8]) -> Result<(Self, usize)> {
        let mut model = Self::zeros();
        let state_dim = model.load_blob_embedded(blob)?;
        Ok((model, state_dim))
    }

    /// [`from_blob`](Self::from_blob) into `self`, in place: no copy of the model on the
    /// stack, whatever its size (the firmware loads two 10 KB models with 2.5 KB of stack in
    /// all). Every check runs before anything is written: on error `self` is unchanged.
    pub fn load_blob(&mut self, blob: &[u8]) -> Result<()> {
        let checked = Self::check(blob)?;
        Self::exact(&checked)?;
        self.write(&checked);
        Ok(())
    }

    /// [`from_blob_embedded`](Self::from_blob_embedded) into `self`, in place; returns the
    /// blob's state dimension. On error `self` is unchanged.
    pub fn load_blob_embedded(&mut self, blob: &[u8]) -> Result<usize> {
        let checked = Self::check(blob)?;
        self.write(&checked);
        Ok(checked.state_dim)
    }

    /// [`load_blob`](Self::load_blob) into uninitialised storage the caller owns (a
    /// `MaybeUninit` field of a `static`, a C caller's workspace), so that the storage costs
    /// no initialiser: a `static` holding it stays in `.bss`, with no zero model in flash.
    /// Every check runs first; on error the slot is left as it was (uninitialised).
    pub fn init_from_blob<'m>(
        slot: &'m mut MaybeUninit<Self>,
        blob: &[u8],
    ) -> Result<&'m mut Self> {
        let checked = Self::check(blob)?;
        Self::exact(&checked)?;
        Ok(Self::init_checked(slot, &checked))
    }

    /// [`load_blob_embedded`](Self::load_blob_embedded) into uninitialised storage (see
    /// [`init_from_blob`](Self::init_from_blob)); the model and the blob's state dimension.
    pub fn init_from_blob_embedded<'m>(
        slot: &'m mut MaybeUninit<Self>,
        blob: &[u8],
    ) -> Result<(&'m mut Self, usize)> {
        let checked = Self::check(blob)?;
        Ok((Self::init_checked(slot, &checked), checked.state_dim))
    }

    /// `slot` zeroed and overwritten with a checked blob's model.
    fn init_checked<'m>(slot: &'m mut MaybeUninit<Self>, checked: &Checked<'_, S>) -> &'m mut Self {
        // SAFETY: a model is plain data: arrays of `f32` (nalgebra's `ArrayStorage` and
        // `PhantomData`s), two `Activation`s (`repr(u8)`, 0 is `Identity`: asserted at the top
        // of this module) and a `Bandwidth` (an `f32`). All-zero bytes are a valid value of
        // each, so after zeroing the slot holds a valid `Self`, which `write` then overwrites
        // completely.
        let model = unsafe {
            slot.as_mut_ptr().write_bytes(0, 1);
            slot.assume_init_mut()
        };
        model.write(checked);
        model
    }

    /// [`Error::ModelShapeMismatch`] unless a checked blob's state dimension is `S`.
    fn exact(checked: &Checked<'_, S>) -> Result<()> {
        if checked.state_dim == S {
            Ok(())
        } else {
            Err(Error::ModelShapeMismatch {
                field: "state_dim",
                expected: S as u32,
                found: checked.state_dim as u32,
            })
        }
    }

    /// Every check [`load_blob_embedded`](Self::load_blob_embedded) makes, building nothing:
    /// the blob's state dimension and bandwidth if it would load at this shape.
    pub fn check_blob_embedded(blob: &[u8]) -> Result<(usize, Bandwidth)> {
        Self::check(blob).map(|c| (c.state_dim, c.bandwidth))
    }

    /// The checks of the module docs, in their order, on the whole blob (every value
    /// included), before anything is built.
    fn check(blob: &[u8]) -> Result<Checked<'_, S>> {
        if blob.len() < MAGIC.len() {
            return Err(if MAGIC.starts_with(blob) {
                Error::TruncatedModel
            } else {
                Error::BadMagic
            });
        }
        if blob[..4] != MAGIC {
            return Err(Error::BadMagic);
        }
        let (header, rest): (Header, &[u8]) =
            postcard::take_from_bytes(blob).map_err(|e| match e {
                postcard::Error::DeserializeUnexpectedEnd => Error::TruncatedModel,
                _ => Error::MalformedModel,
            })?;
        if header.version != FORMAT_VERSION {
            return Err(Error::UnsupportedVersion {
                supported: FORMAT_VERSION,
                found: header.version,
            });
        }
        let payload_len = header.payload_len as usize;
        if rest.len() < payload_len {
            return Err(Error::TruncatedModel);
        }
        if rest.len() > payload_len || payload_len < 4 {
            return Err(Error::MalformedModel);
        }
        let n = blob.len();
        let stored = u32::from_le_bytes([blob[n - 4], blob[n - 3], blob[n - 2], blob[n - 1]]);
        if crc32(&blob[..n - 4]) != stored {
            return Err(Error::ChecksumMismatch);
        }
        let state_dim = header.state_dim as usize;
        if state_dim == 0 || state_dim > S {
            return Err(Error::ModelShapeMismatch {
                field: "state_dim",
                expected: S as u32,
                found: header.state_dim,
            });
        }
        for (field, expected, found) in [
            ("latent_dim", K, header.latent_dim),
            ("hidden1", H1, header.hidden1),
            ("hidden2", H2, header.hidden2),
        ] {
            if expected as u32 != found {
                return Err(Error::ModelShapeMismatch {
                    field,
                    expected: expected as u32,
                    found,
                });
            }
        }
        if header.normaliser != 0 || payload_len != Self::payload_len(state_dim) {
            return Err(Error::MalformedModel);
        }
        let bandwidth = Bandwidth::new(header.bandwidth).map_err(|_| Error::MalformedModel)?;
        // The values: the normaliser (valid: finite, scale > 0), then the parameters (finite).
        let mut values = floats(&rest[..payload_len - 4]);
        let mut normaliser = Normaliser::identity();
        for v in normaliser.lo[..state_dim]
            .iter_mut()
            .chain(normaliser.scale[..state_dim].iter_mut())
        {
            *v = values.next().ok_or(Error::MalformedModel)?;
        }
        if !normaliser.is_valid() || !values.all(f32::is_finite) {
            return Err(Error::MalformedModel);
        }
        Ok(Checked {
            state_dim,
            bandwidth,
            normaliser,
            params: &rest[4 * 2 * state_dim..payload_len - 4],
        })
    }

    /// Overwrite `self` with a checked blob's model.
    fn write(&mut self, c: &Checked<'_, S>) {
        self.vae.normaliser = c.normaliser.clone();
        let mut params = floats(c.params);
        let complete = self
            .vae
            .set_params_embedded(c.state_dim, &mut || params.next());
        debug_assert!(complete && params.next().is_none());
        self.vae.decoder.hidden = crate::nn::Activation::Relu;
        self.vae.decoder.output = crate::nn::Activation::Identity;
        self.bandwidth = c.bandwidth;
    }
}

/// A blob that passed every check of loading at a shape with `S` state components: its state
/// dimension, bandwidth, normaliser (padded to `S`) and parameters (the checksum excluded).
struct Checked<'b, const S: usize> {
    state_dim: usize,
    bandwidth: Bandwidth,
    normaliser: Normaliser<S>,
    params: &'b [u8],
}

/// The little-endian `f32`s of `bytes`.
fn floats(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Read only the header of a blob, e.g. to choose the type to load it into.
pub fn peek_header(blob: &[u8]) -> Result<Header> {
    if blob.len() >= 4 && blob[..4] != MAGIC {
        return Err(Error::BadMagic);
    }
    postcard::take_from_bytes::<Header>(blob)
        .map(|(h, _)| h)
        .map_err(|e| match e {
            postcard::Error::DeserializeUnexpectedEnd => Error::TruncatedModel,
            _ => Error::MalformedModel,
        })
}

const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC-32 (IEEE 802.3, as zlib's `crc32`).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c = CRC_TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    c ^ 0xFFFF_FFFF
}

#[cfg(test)]
mod tests {
    use super::*;

    type M = Model<2, 1, 4, 3>;

    /// A model whose every value is a fixed function of its position.
    fn sample_model() -> M {
        let params: Vec<f32> = (0..Vae::<2, 1, 4, 3>::PARAMS)
            .map(|i| libm::sinf(i as f32 * 0.37))
            .collect();
        let n = Normaliser {
            lo: [-1.5, 0.25],
            scale: [3.0, 0.5],
        };
        M {
            vae: Vae::from_params(n, &params).unwrap(),
            bandwidth: Bandwidth::DEFAULT,
        }
    }

    fn blob() -> Vec<u8> {
        let m = sample_model();
        let mut buf = vec![0u8; m.blob_len()];
        assert_eq!(m.to_blob(&mut buf).unwrap(), buf.len());
        buf
    }

    fn fnv1a(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        })
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn round_trip_is_exact() {
        let b = blob();
        let m = M::from_blob(&b).unwrap();
        assert_eq!(m, sample_model());
        let h = peek_header(&b).unwrap();
        assert_eq!(
            (h.state_dim, h.latent_dim, h.hidden1, h.hidden2),
            (2, 1, 4, 3)
        );
    }

    /// Pins the format. If a deliberate format change breaks this, bump FORMAT_VERSION and
    /// re-mint: print `(b.len(), fnv1a(&b))` from this test and paste the pair here.
    #[test]
    fn golden_length_and_hash() {
        let b = blob();
        assert_eq!(
            (b.len(), fnv1a(&b)),
            (GOLDEN_LEN, GOLDEN_HASH),
            "re-mint: ({}, {:#x})",
            b.len(),
            fnv1a(&b)
        );
    }
    const GOLDEN_LEN: usize = 300;
    const GOLDEN_HASH: u64 = 0x8103_080c_b773_32cd;

    #[test]
    fn other_shapes_are_refused() {
        let b = blob();
        assert_eq!(
            Model::<3, 1, 4, 3>::from_blob(&b),
            Err(Error::ModelShapeMismatch {
                field: "state_dim",
                expected: 3,
                found: 2
            })
        );
        assert_eq!(
            Model::<2, 2, 4, 3>::from_blob(&b),
            Err(Error::ModelShapeMismatch {
                field: "latent_dim",
                expected: 2,
                found: 1
            })
        );
        assert_eq!(
            Model::<2, 1, 4, 4>::from_blob(&b),
            Err(Error::ModelShapeMismatch {
                field: "hidden2",
                expected: 4,
                found: 3
            })
        );
    }

    #[test]
    fn every_truncation_is_refused() {
        let b = blob();
        for n in 0..b.len() {
            let r = M::from_blob(&b[..n]);
            assert_eq!(r, Err(Error::TruncatedModel), "prefix of {n} bytes");
        }
        let mut long = b.clone();
        long.push(0);
        assert_eq!(M::from_blob(&long), Err(Error::MalformedModel));
    }

    #[test]
    fn every_corrupted_byte_is_refused() {
        let b = blob();
        for i in 0..b.len() {
            for flip in [0x01u8, 0x80, 0xFF] {
                let mut c = b.clone();
                c[i] ^= flip;
                assert!(
                    M::from_blob(&c).is_err(),
                    "byte {i} ^ {flip:#x} was accepted"
                );
            }
        }
        let mut c = b.clone();
        c[0] = b'X';
        assert_eq!(M::from_blob(&c), Err(Error::BadMagic));
        let mut v = b.clone();
        v[4] = 2; // version varint
        assert_eq!(
            M::from_blob(&v),
            Err(Error::UnsupportedVersion {
                supported: 1,
                found: 2
            })
        );
        assert_eq!(M::from_blob(b"not a model at all"), Err(Error::BadMagic));
    }

    /// A model exported from a wider type for its first components loads as the small one,
    /// and the small one's blob loads into the wider type.
    #[test]
    fn embedded_models_round_trip_between_sizes() {
        let small = sample_model();
        let b = blob();
        let (wide, dim) = Model::<6, 1, 4, 3>::from_blob_embedded(&b).unwrap();
        assert_eq!(dim, 2);
        let mut again = vec![0u8; wide.blob_len_embedded(2)];
        assert_eq!(wide.to_blob_embedded(2, &mut again).unwrap(), b.len());
        assert_eq!(again, b, "the wide model re-exports the identical blob");
        assert_eq!(M::from_blob(&again).unwrap(), small);
        assert!(matches!(
            Model::<1, 1, 4, 3>::from_blob_embedded(&b),
            Err(Error::ModelShapeMismatch {
                field: "state_dim",
                ..
            })
        ));
        assert!(wide.to_blob_embedded(7, &mut again).is_err());
    }

    /// `b` with the value at float index `i` of the payload (normaliser first) set to `v` and
    /// the checksum recomputed, so that only the value check can refuse it.
    fn with_value(b: &[u8], i: usize, v: f32) -> Vec<u8> {
        let mut c = b.to_vec();
        let n = c.len();
        let head = n - M::payload_len(2);
        c[head + 4 * i..head + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
        let crc = crc32(&c[..n - 4]);
        c[n - 4..].copy_from_slice(&crc.to_le_bytes());
        c
    }

    /// `b` with the header's bandwidth (stored as `f32` after the header's integers) set to
    /// `v` and the checksum recomputed.
    fn with_bandwidth(b: &[u8], v: f32) -> Vec<u8> {
        let mut c = b.to_vec();
        let n = c.len();
        let head = n - M::payload_len(2);
        let old = Bandwidth::DEFAULT.get().to_le_bytes();
        let at = (0..head - 3).rev().find(|&i| c[i..i + 4] == old).unwrap();
        c[at..at + 4].copy_from_slice(&v.to_le_bytes());
        let crc = crc32(&c[..n - 4]);
        c[n - 4..].copy_from_slice(&crc.to_le_bytes());
        c
    }

    /// A model `const`-constructed in a `static`, as firmware keeps one.
    static ZERO: M = M::zeros();

    #[test]
    fn loading_in_place_overwrites_every_value() {
        assert_eq!(
            ZERO,
            M {
                vae: Vae::zeros(),
                bandwidth: Bandwidth::DEFAULT
            }
        );
        let b = blob();
        let mut m = ZERO.clone();
        m.load_blob(&b).unwrap();
        assert_eq!(m, sample_model());
        // A wide model holding another model everywhere (every weight, the normaliser, the
        // bandwidth, even the activations) becomes exactly the small blob's embedding.
        type W = Model<6, 1, 4, 3>;
        let mut wide = W::zeros();
        let mut x = 0.0f32;
        let mut fill = || {
            x += 0.25;
            Some(x)
        };
        assert!(wide.vae.set_params_embedded(6, &mut fill));
        wide.vae.normaliser.lo = [7.0; 6];
        wide.vae.normaliser.scale = [9.0; 6];
        wide.vae.decoder.hidden = crate::nn::Activation::Tanh;
        wide.bandwidth = Bandwidth::new(0.5).unwrap();
        assert_eq!(wide.load_blob_embedded(&b), Ok(2));
        assert_eq!(wide, W::from_blob_embedded(&b).unwrap().0);
        assert_eq!(W::check_blob_embedded(&b), Ok((2, Bandwidth::DEFAULT)));
    }

    /// Loading into uninitialised storage gives exactly the loaded model (Miri runs this
    /// test, for the zeroing), and a refused blob is an error with nothing returned.
    #[test]
    fn loading_into_uninitialised_storage() {
        let b = blob();
        let mut slot = MaybeUninit::<M>::uninit();
        assert_eq!(*M::init_from_blob(&mut slot, &b).unwrap(), sample_model());
        type W = Model<6, 1, 4, 3>;
        let mut wide = MaybeUninit::<W>::uninit();
        let (m, dim) = W::init_from_blob_embedded(&mut wide, &b).unwrap();
        assert_eq!((&*m, dim), (&W::from_blob_embedded(&b).unwrap().0, 2));
        let mut slot = MaybeUninit::<W>::uninit();
        assert!(matches!(
            W::init_from_blob(&mut slot, &b),
            Err(Error::ModelShapeMismatch {
                field: "state_dim",
                ..
            })
        ));
        let mut slot = MaybeUninit::<M>::uninit();
        assert_eq!(
            M::init_from_blob(&mut slot, &b[..b.len() - 1]).map(|m| m.clone()),
            Err(Error::TruncatedModel)
        );
    }

    /// Every refusal happens before anything is written: the model keeps its value and stays
    /// usable, and the value-free check refuses exactly what loading refuses.
    #[test]
    fn a_refused_load_leaves_the_model_unchanged() {
        let b = blob();
        let before = sample_model();
        // Every prefix and byte natively; a sample of them under Miri (slow), whose point
        // here is the loading code's memory accesses.
        let stride = if cfg!(miri) { 17 } else { 1 };
        let mut bad: Vec<Vec<u8>> = (0..b.len())
            .step_by(stride)
            .map(|n| b[..n].to_vec())
            .collect();
        for i in (0..b.len()).step_by(stride) {
            let mut c = b.clone();
            c[i] ^= 0x01;
            bad.push(c);
        }
        let values = 2 * 2 + Vae::<2, 1, 4, 3>::PARAMS;
        for i in (0..values).step_by(stride.min(7)) {
            bad.push(with_value(&b, i, f32::NAN));
            bad.push(with_value(&b, i, f32::INFINITY));
        }
        // A scale of zero or below (normaliser scales are floats 2 and 3).
        for v in [0.0, -0.0, -1.0] {
            bad.push(with_value(&b, 2, v));
            bad.push(with_value(&b, 3, v));
        }
        // A bandwidth outside `Bandwidth::RANGE` (with a valid checksum).
        for v in [0.0, -0.05, f32::NAN, 1e-45, 9e-7, 1.5e3, 3e38] {
            bad.push(with_bandwidth(&b, v));
        }
        let mut other = vec![0u8; Model::<2, 2, 4, 3>::zeros().blob_len()];
        Model::<2, 2, 4, 3>::zeros().to_blob(&mut other).unwrap();
        bad.push(other);
        for (j, c) in bad.iter().enumerate() {
            let mut m = before.clone();
            let r = m.load_blob(c);
            assert!(r.is_err(), "blob {j} was accepted");
            assert_eq!(m, before, "blob {j} changed the model");
            assert_eq!(M::from_blob(c), r.map(|_| before.clone()));
            assert_eq!(M::check_blob_embedded(c).map(|_| ()), r, "blob {j}");
            let mut wide = Model::<6, 1, 4, 3>::zeros();
            assert!(wide.load_blob_embedded(c).is_err());
            assert_eq!(wide, Model::<6, 1, 4, 3>::zeros());
        }
        // Both ends of the bandwidth range load.
        for v in [*Bandwidth::RANGE.start(), *Bandwidth::RANGE.end()] {
            assert_eq!(
                M::from_blob(&with_bandwidth(&b, v))
                    .unwrap()
                    .bandwidth
                    .get(),
                v
            );
        }
        for v in [0.0, 3e38] {
            assert_eq!(
                M::from_blob(&with_bandwidth(&b, v)),
                Err(Error::MalformedModel)
            );
        }
        // A finite, positive value where a scale goes still loads (the check is by position).
        let mut m = before.clone();
        m.load_blob(&with_value(&b, 3, 2.5)).unwrap();
        assert_eq!(m.vae.normaliser.scale, [3.0, 2.5]);
        m.load_blob(&with_value(&b, 1, -0.0)).unwrap();
        assert_eq!(m.vae.normaliser.lo[1].to_bits(), (-0.0f32).to_bits());
    }

    #[test]
    fn small_output_buffer_is_an_error() {
        let m = sample_model();
        let mut buf = [0u8; 10];
        assert_eq!(
            m.to_blob(&mut buf),
            Err(Error::BufferTooSmall {
                required: m.blob_len()
            })
        );
    }
}
