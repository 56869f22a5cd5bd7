//! The one table of compiled shapes for callers whose state size `S` and encoding dimension `K`
//! are known only at run time (gene-host's GENE loop, the C ABI): a state of `d` components runs
//! in the smallest compiled size `≥ d`, its VAE embedded exactly (zero padded; see
//! [`Vae::from_embedded_params`](crate::Vae::from_embedded_params)), and `K` is compiled for
//! each of `1..=8`. [`dispatch`] picks the shape and calls a generic function at it.

use core::fmt;

/// The compiled state sizes, smallest first. A power of two per step keeps the padding below
/// half the state (so the encoder's first layer costs at most twice the unpadded one) at six
/// instantiations per `K`.
pub const STATE_DIM_CLASSES: [usize; 6] = [2, 4, 8, 16, 32, 64];
/// Largest state size (components) that has a compiled shape.
pub const MAX_STATE_DIM: usize = STATE_DIM_CLASSES[STATE_DIM_CLASSES.len() - 1];
/// Largest encoding dimension `K` that has a compiled shape (the KDE's limit).
pub const MAX_LATENT_DIM: usize = 8;

/// The compiled state size that holds `state_dim` components: the smallest of
/// [`STATE_DIM_CLASSES`] `≥ state_dim`, `None` for 0 or above [`MAX_STATE_DIM`].
pub const fn state_dim_class(state_dim: usize) -> Option<usize> {
    if state_dim == 0 {
        return None;
    }
    let mut i = 0;
    while i < STATE_DIM_CLASSES.len() {
        if STATE_DIM_CLASSES[i] >= state_dim {
            return Some(STATE_DIM_CLASSES[i]);
        }
        i += 1;
    }
    None
}

/// A shape with no compiled class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum UnsupportedShape {
    /// A state size of 0 or above [`MAX_STATE_DIM`].
    StateDim(usize),
    /// An encoding dimension of 0 or above [`MAX_LATENT_DIM`].
    LatentDim(usize),
}

impl fmt::Display for UnsupportedShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            UnsupportedShape::StateDim(d) => {
                write!(f, "state_dim {d} is outside 1..={MAX_STATE_DIM}")
            }
            UnsupportedShape::LatentDim(k) => {
                write!(f, "latent_dim {k} is outside 1..={MAX_LATENT_DIM}")
            }
        }
    }
}

impl core::error::Error for UnsupportedShape {}

/// A computation generic over the compiled shape: `S` is the compiled state size (the real
/// one, `≤ S`, is the caller's to carry), `K` the encoding dimension.
pub trait AtShape {
    /// What the computation returns.
    type Output;
    /// Run at state size `S` and encoding dimension `K`.
    fn at<const S: usize, const K: usize>(self) -> Self::Output;
}

/// Run `f` at the compiled shape for `state_dim` components and `latent_dim` encoding
/// dimensions. The encoding dimension is checked first, then the state size:
/// [`UnsupportedShape`] names the first that has no compiled class.
pub fn dispatch<F: AtShape>(
    state_dim: usize,
    latent_dim: usize,
    f: F,
) -> Result<F::Output, UnsupportedShape> {
    macro_rules! by_state {
        ($k:literal) => {
            match state_dim_class(state_dim) {
                Some(2) => Ok(f.at::<2, $k>()),
                Some(4) => Ok(f.at::<4, $k>()),
                Some(8) => Ok(f.at::<8, $k>()),
                Some(16) => Ok(f.at::<16, $k>()),
                Some(32) => Ok(f.at::<32, $k>()),
                Some(64) => Ok(f.at::<64, $k>()),
                _ => Err(UnsupportedShape::StateDim(state_dim)),
            }
        };
    }
    // The arms spell out the tables above; the test below checks that they agree.
    match latent_dim {
        1 => by_state!(1),
        2 => by_state!(2),
        3 => by_state!(3),
        4 => by_state!(4),
        5 => by_state!(5),
        6 => by_state!(6),
        7 => by_state!(7),
        8 => by_state!(8),
        k => Err(UnsupportedShape::LatentDim(k)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Shape;
    impl AtShape for Shape {
        type Output = (usize, usize);
        fn at<const S: usize, const K: usize>(self) -> (usize, usize) {
            (S, K)
        }
    }

    #[test]
    fn every_state_size_runs_in_the_smallest_class_that_holds_it() {
        for d in 1..=MAX_STATE_DIM {
            for k in 1..=MAX_LATENT_DIM {
                let (s, kk) = dispatch(d, k, Shape).unwrap();
                let smallest = STATE_DIM_CLASSES.iter().copied().find(|&c| c >= d);
                assert_eq!((Some(s), kk), (smallest, k), "d = {d}, k = {k}");
            }
        }
        assert_eq!(dispatch(0, 1, Shape), Err(UnsupportedShape::StateDim(0)));
        assert_eq!(dispatch(65, 1, Shape), Err(UnsupportedShape::StateDim(65)));
        // The encoding dimension is checked first.
        assert_eq!(dispatch(65, 9, Shape), Err(UnsupportedShape::LatentDim(9)));
        assert_eq!(dispatch(2, 0, Shape), Err(UnsupportedShape::LatentDim(0)));
    }
}
