//! Uniform draws from any `rand_core` generator. Written here (not taken from `rand`) so the
//! bits a seed produces are fixed by this crate alone and never change with a dependency.

use rand_core::RngCore;

/// A uniform `f64` in `[0, 1)` from the top 53 bits of one `u64`.
#[inline]
pub fn unit_f64<R: RngCore + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform `f32` in `[lo, hi)` (`lo` when `hi <= lo`).
#[inline]
pub fn uniform_f32<R: RngCore + ?Sized>(rng: &mut R, lo: f32, hi: f32) -> f32 {
    let x = lo as f64 + (hi as f64 - lo as f64) * unit_f64(rng);
    // Rounding to f32 can land on `hi`; keep the interval half-open.
    let x = x as f32;
    if x >= hi { lo.max(prev_f32(hi)) } else { x }
}

fn prev_f32(x: f32) -> f32 {
    if x > 0.0 {
        f32::from_bits(x.to_bits() - 1)
    } else if x < 0.0 {
        f32::from_bits(x.to_bits() + 1)
    } else {
        -f32::from_bits(1)
    }
}

/// A uniform index in `0..n` without modulo bias (Lemire's multiply-and-reject). `n > 0`.
#[inline]
pub fn index<R: RngCore + ?Sized>(rng: &mut R, n: usize) -> usize {
    debug_assert!(n > 0);
    let n = n as u64;
    let threshold = n.wrapping_neg() % n;
    loop {
        let m = (rng.next_u64() as u128) * (n as u128);
        if (m as u64) >= threshold {
            return (m >> 64) as usize;
        }
    }
}

/// A uniform integer in `0..=n` as `u64` (reservoir sampling counts past `usize` on 32-bit).
#[inline]
pub fn up_to<R: RngCore + ?Sized>(rng: &mut R, n: u64) -> u64 {
    if n == u64::MAX {
        return rng.next_u64();
    }
    let span = n + 1;
    let threshold = span.wrapping_neg() % span;
    loop {
        let m = (rng.next_u64() as u128) * (span as u128);
        if (m as u64) >= threshold {
            return (m >> 64) as u64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn index_is_in_range_and_hits_every_value() {
        let mut rng = Pcg64::seed_from_u64(1);
        let mut seen = [0usize; 7];
        for _ in 0..7000 {
            seen[index(&mut rng, 7)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 850 && c < 1150), "{seen:?}");
    }

    #[test]
    fn uniform_f32_is_half_open() {
        let mut rng = Pcg64::seed_from_u64(2);
        for _ in 0..10_000 {
            let x = uniform_f32(&mut rng, -1.0, 1.0);
            assert!((-1.0..1.0).contains(&x));
        }
        assert_eq!(uniform_f32(&mut rng, 3.0, 3.0), 3.0);
    }
}
