//! State buffers with static capacity (DESIGN step 1): `B0` holds the states of failed
//! episodes, `B1` those of successful ones. Once full, a buffer keeps a uniform sample of every
//! state offered since the last [`StateBuffer::clear`] (Vitter's algorithm R).

use rand_core::RngCore;

use crate::error::{Error, Result, check_finite};
use crate::rng;

/// What [`StateBuffer::push`] did with a state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pushed {
    /// Stored in a free slot.
    Stored(usize),
    /// Replaced the state in this slot (the buffer was full).
    Replaced(usize),
    /// Not kept (the buffer was full and the reservoir draw passed it over).
    Discarded,
}

/// Up to `N` states of `S` components.
///
/// All-zero bytes are a valid empty buffer, so a large one can be placed in zeroed memory.
#[derive(Clone)]
pub struct StateBuffer<const S: usize, const N: usize> {
    states: [[f32; S]; N],
    len: usize,
    seen: u64,
}

/// `B0`: states of failed episodes.
pub type FailedStates<const S: usize, const N: usize> = StateBuffer<S, N>;
/// `B1`: states of successful episodes.
pub type SuccessfulStates<const S: usize, const N: usize> = StateBuffer<S, N>;

impl<const S: usize, const N: usize> Default for StateBuffer<S, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize, const N: usize> core::fmt::Debug for StateBuffer<S, N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StateBuffer")
            .field("len", &self.len)
            .field("capacity", &N)
            .field("seen", &self.seen)
            .finish()
    }
}

impl<const S: usize, const N: usize> StateBuffer<S, N> {
    /// The capacity, `N`.
    pub const CAPACITY: usize = N;

    /// An empty buffer; `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        const { assert!(S > 0 && N > 0, "a state buffer needs S > 0 and N > 0") };
        Self {
            states: [[0.0; S]; N],
            len: 0,
            seen: 0,
        }
    }

    /// States held now (at most `N`).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no state is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// States offered since the last clear (may exceed `N`).
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// The held states.
    pub fn as_slice(&self) -> &[[f32; S]] {
        &self.states[..self.len]
    }

    /// Forget every state.
    pub fn clear(&mut self) {
        self.len = 0;
        self.seen = 0;
    }

    /// Offer one state. Below capacity it is stored; once full, the `i`-th state offered
    /// (0-based) replaces a uniformly chosen slot with probability `N / (i + 1)`, so every
    /// state offered is held with equal probability. A NaN/inf state is an
    /// [`Error::NonFiniteState`] and changes nothing (not even the count).
    pub fn push<R: RngCore + ?Sized>(&mut self, state: &[f32; S], rng: &mut R) -> Result<Pushed> {
        check_finite(state)?;
        Ok(self.push_finite(state, rng))
    }

    /// [`push`](Self::push) for a state given as a slice, e.g. from C.
    /// A slice of the wrong length is an [`Error::DimensionMismatch`].
    pub fn push_slice<R: RngCore + ?Sized>(
        &mut self,
        state: &[f32],
        rng: &mut R,
    ) -> Result<Pushed> {
        let s: &[f32; S] = state.try_into().map_err(|_| Error::DimensionMismatch {
            expected: S,
            got: state.len(),
        })?;
        self.push(s, rng)
    }

    /// Offer a whole episode's states; all are checked first, so a bad one leaves the buffer
    /// unchanged.
    pub fn push_all<R: RngCore + ?Sized>(
        &mut self,
        states: &[[f32; S]],
        rng: &mut R,
    ) -> Result<()> {
        for s in states {
            check_finite(s)?;
        }
        for s in states {
            self.push_finite(s, rng);
        }
        Ok(())
    }

    fn push_finite<R: RngCore + ?Sized>(&mut self, state: &[f32; S], rng: &mut R) -> Pushed {
        let i = self.seen;
        self.seen = self.seen.saturating_add(1);
        if self.len < N {
            self.states[self.len] = *state;
            self.len += 1;
            return Pushed::Stored(self.len - 1);
        }
        match reservoir_replacement(i, N, rng) {
            Some(j) => {
                self.states[j] = *state;
                Pushed::Replaced(j)
            }
            None => Pushed::Discarded,
        }
    }
}

/// Algorithm R's decision for the `i`-th item offered (0-based, `i ≥ capacity`) to a full
/// reservoir of `capacity` items: the slot it replaces (probability `capacity / (i + 1)`,
/// uniform over slots), or `None`. Shared by [`StateBuffer`] and runtime-sized host buffers.
pub fn reservoir_replacement<R: RngCore + ?Sized>(
    i: u64,
    capacity: usize,
    rng: &mut R,
) -> Option<usize> {
    let j = rng::up_to(rng, i);
    (j < capacity as u64).then_some(j as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn fills_then_reports_len() {
        let mut rng = Pcg64::seed_from_u64(0);
        let mut b = StateBuffer::<2, 3>::new();
        assert_eq!(b.push(&[1.0, 2.0], &mut rng), Ok(Pushed::Stored(0)));
        assert_eq!(b.push(&[3.0, 4.0], &mut rng), Ok(Pushed::Stored(1)));
        assert_eq!(b.as_slice(), &[[1.0, 2.0], [3.0, 4.0]]);
        b.clear();
        assert!(b.is_empty() && b.seen() == 0);
    }

    #[test]
    fn non_finite_state_is_refused_and_changes_nothing() {
        let mut rng = Pcg64::seed_from_u64(0);
        let mut b = StateBuffer::<2, 2>::new();
        b.push(&[1.0, 1.0], &mut rng).unwrap();
        b.push(&[2.0, 2.0], &mut rng).unwrap();
        for bad in [
            [f32::NAN, 0.0],
            [0.0, f32::INFINITY],
            [f32::NEG_INFINITY, 0.0],
        ] {
            let before = (b.as_slice().to_vec(), b.seen());
            assert!(matches!(
                b.push(&bad, &mut rng),
                Err(Error::NonFiniteState { .. })
            ));
            assert_eq!((b.as_slice().to_vec(), b.seen()), before);
        }
        assert_eq!(
            b.push_all(&[[3.0, 3.0], [0.0, f32::NAN]], &mut rng),
            Err(Error::NonFiniteState { index: 1 })
        );
        assert_eq!(b.seen(), 2);
        assert_eq!(
            b.push_slice(&[1.0], &mut rng),
            Err(Error::DimensionMismatch {
                expected: 2,
                got: 1
            })
        );
    }

    /// Algorithm R keeps each of `m` offered states with probability `N / m`.
    #[test]
    fn reservoir_keeps_each_state_with_probability_n_over_m() {
        const N: usize = 10;
        const M: usize = 50;
        // Fewer under Miri (about a thousand times slower); the test's level is the same.
        const TRIALS: usize = if cfg!(miri) { 500 } else { 20_000 };
        let mut rng = Pcg64::seed_from_u64(7);
        let mut kept = [0u32; M];
        let mut b = StateBuffer::<1, N>::new();
        for _ in 0..TRIALS {
            b.clear();
            for i in 0..M {
                b.push(&[i as f32], &mut rng).unwrap();
            }
            for s in b.as_slice() {
                kept[s[0] as usize] += 1;
            }
        }
        // Each count is Binomial(TRIALS, N/M): mean 4000, sd ≈ 56.6 (100 and 8.9 under Miri).
        // Chi-square over all M
        // items (49 dof; the 0.999 quantile is 85.4).
        let p = N as f64 / M as f64;
        let e = TRIALS as f64 * p;
        let chi2: f64 = kept
            .iter()
            .map(|&k| (k as f64 - e).powi(2) / (e * (1.0 - p)))
            .sum();
        assert!(chi2 < 85.4, "chi2 = {chi2}, counts {kept:?}");
        // and no single item is far off (5 sd)
        assert!(
            kept.iter()
                .all(|&k| (k as f64 - e).abs() < 5.0 * (e * (1.0 - p)).sqrt())
        );
    }
}
