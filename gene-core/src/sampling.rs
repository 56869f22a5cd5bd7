//! Candidate encodings and rejection sampling (DESIGN steps 6–7).
//!
//! Candidates `Z` are uniform in the axis-aligned box bounding all encodings, widened by `3h`
//! on each side. With `f` the score of each candidate (`|f0 − f1|` for GENE, `f0` for GENE_e)
//! and `M = (1 + ε)·max f`, one draw takes `z` uniformly from `Z` (with replacement) and
//! `u ~ U(0, M)`, and accepts `z` when `f(z) < u`; so candidate `i` is accepted with
//! probability proportional to `1 − f_i / M`. `M = 0` (every score zero) accepts every draw.

use rand_core::RngCore;

use crate::error::{Error, Result};
use crate::kde::Bandwidth;
use crate::rng;

/// How far the candidate box reaches past the encodings on each side, in bandwidths (`3h`).
pub const BOX_MARGIN_BANDWIDTHS: f32 = 3.0;

/// The box candidates are drawn in: the axis-aligned box bounding all encodings, widened by
/// `3h` on each side ([`CandidateBox::around`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateBox<const K: usize> {
    /// Lower corner.
    pub lo: [f32; K],
    /// Upper corner.
    pub hi: [f32; K],
}

impl<const K: usize> CandidateBox<K> {
    /// The box around encodings whose component-wise minimum is `lo` and maximum `hi`, widened
    /// by [`BOX_MARGIN_BANDWIDTHS`]` · h` on each side.
    pub fn around(lo: &[f32; K], hi: &[f32; K], h: Bandwidth) -> Self {
        let margin = BOX_MARGIN_BANDWIDTHS * h.get();
        Self {
            lo: core::array::from_fn(|d| lo[d] - margin),
            hi: core::array::from_fn(|d| hi[d] + margin),
        }
    }
}

/// Fill `out` with points uniform in the box, `[lo, hi)` per axis.
pub fn draw_candidates<const K: usize, R: RngCore + ?Sized>(
    within: &CandidateBox<K>,
    out: &mut [[f32; K]],
    rng: &mut R,
) {
    for z in out.iter_mut() {
        for d in 0..K {
            z[d] = rng::uniform_f32(rng, within.lo[d], within.hi[d]);
        }
    }
}

/// What one run of rejection sampling did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RejectionStats {
    /// Draws made (accepted and rejected).
    pub tries: usize,
    /// The envelope `M = (1 + ε)·max f`.
    pub envelope: f64,
}

/// Rejection sampling over candidate scores `f` (all finite and `≥ 0`): calls `accept(i)` for
/// each of `t` accepted candidate indices, in order. At most `max_tries` draws are made, then
/// [`Error::TooManyRejections`].
///
/// Errors: [`Error::InvalidParameter`] for no candidates, `ε < 0` or a negative/non-finite
/// score; [`Error::TooManyRejections`] when the budget runs out.
pub fn rejection_sample<R: RngCore + ?Sized>(
    f: &[f32],
    epsilon: f32,
    t: usize,
    max_tries: usize,
    rng: &mut R,
    mut accept: impl FnMut(usize),
) -> Result<RejectionStats> {
    if f.is_empty() {
        return Err(Error::InvalidParameter("no candidates"));
    }
    if !(epsilon.is_finite() && epsilon >= 0.0) {
        return Err(Error::InvalidParameter("epsilon must be finite and >= 0"));
    }
    let mut max = 0.0f32;
    for &v in f {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::InvalidParameter("scores must be finite and >= 0"));
        }
        max = max.max(v);
    }
    let envelope = (1.0 + epsilon as f64) * max as f64;
    let mut accepted = 0;
    let mut tries = 0;
    while accepted < t {
        if tries == max_tries {
            return Err(Error::TooManyRejections {
                accepted,
                requested: t,
                tries,
            });
        }
        tries += 1;
        let i = rng::index(rng, f.len());
        let u = rng::unit_f64(rng) * envelope;
        if envelope == 0.0 || (f[i] as f64) < u {
            accept(i);
            accepted += 1;
        }
    }
    Ok(RejectionStats { tries, envelope })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    /// Accepted candidates follow `1 − f/M`, by a chi-square goodness-of-fit test.
    #[test]
    fn accepted_candidates_follow_one_minus_f_over_m() {
        let f: [f32; 10] = [0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 3.0, 4.0, 4.5, 5.0];
        let eps = 0.1f32;
        // Fewer under Miri (about a thousand times slower); tolerances scale with 1/sqrt(t).
        let t = if cfg!(miri) { 5_000 } else { 200_000 };
        let mut rng = Pcg64::seed_from_u64(42);
        let mut counts = [0u64; 10];
        let stats = rejection_sample(&f, eps, t, usize::MAX, &mut rng, |i| counts[i] += 1).unwrap();
        let m = 5.5f64;
        assert!((stats.envelope - m).abs() < 1e-6);
        let w: Vec<f64> = f.iter().map(|&v| 1.0 - v as f64 / m).collect();
        let total: f64 = w.iter().sum();
        let chi2: f64 = counts
            .iter()
            .zip(&w)
            .map(|(&c, &wi)| {
                let e = t as f64 * wi / total;
                (c as f64 - e).powi(2) / e
            })
            .sum();
        // 9 degrees of freedom: the 0.999 quantile is 27.88.
        assert!(chi2 < 27.88, "chi2 = {chi2}, counts = {counts:?}");
        // Acceptance rate matches mean(1 − f/M).
        let rate = t as f64 / stats.tries as f64;
        let tolerance = 0.01 * (200_000.0 / t as f64).sqrt();
        assert!((rate - total / 10.0).abs() < tolerance, "rate {rate}");
    }

    #[test]
    fn zero_envelope_accepts_every_draw() {
        let mut rng = Pcg64::seed_from_u64(1);
        let mut n = 0;
        let s = rejection_sample(&[0.0; 5], 0.1, 50, 50, &mut rng, |_| n += 1).unwrap();
        assert_eq!((n, s.tries, s.envelope), (50, 50, 0.0));
    }

    #[test]
    fn bounded_tries_end_in_typed_error() {
        // ε = 0 and equal scores: u < M = f always, nothing is ever accepted.
        let mut rng = Pcg64::seed_from_u64(1);
        let r = rejection_sample(&[1.0; 4], 0.0, 3, 1000, &mut rng, |_| {});
        assert_eq!(
            r,
            Err(Error::TooManyRejections {
                accepted: 0,
                requested: 3,
                tries: 1000
            })
        );
    }

    #[test]
    fn bad_scores_and_parameters_are_errors() {
        let mut rng = Pcg64::seed_from_u64(1);
        assert!(rejection_sample(&[], 0.1, 1, 10, &mut rng, |_| {}).is_err());
        assert!(rejection_sample(&[f32::NAN], 0.1, 1, 10, &mut rng, |_| {}).is_err());
        assert!(rejection_sample(&[-1.0], 0.1, 1, 10, &mut rng, |_| {}).is_err());
        assert!(rejection_sample(&[1.0], -0.1, 1, 10, &mut rng, |_| {}).is_err());
    }

    #[test]
    fn candidates_fill_the_widened_box() {
        let mut rng = Pcg64::seed_from_u64(3);
        let mut z = [[0.0f32; 2]; 2000];
        // h = 0.125: the margin 3h = 0.375 is exact in f32.
        let h = Bandwidth::new(0.125).unwrap();
        let within = CandidateBox::around(&[0.0, 1.0], &[1.0, 1.0], h);
        let expected = CandidateBox {
            lo: [-0.375, 0.625],
            hi: [1.375, 1.375],
        };
        assert_eq!(within, expected);
        draw_candidates(&within, &mut z, &mut rng);
        for p in &z {
            assert!((-0.375..1.375).contains(&p[0]) && (0.625..1.375).contains(&p[1]));
        }
        let min0 = z.iter().map(|p| p[0]).fold(f32::INFINITY, f32::min);
        let max1 = z.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max);
        assert!(min0 < -0.37 && max1 > 1.37);
    }
}
