//! `exp` of many arguments at once with the bits of `libm::exp`, one value at a time.
//!
//! The KDE's exact paths (the k-d tree's truncated sums, the radius probes, the outliers of
//! an expansion) spend most of their time in `libm::exp`. Its algorithm (FreeBSD's
//! `e_exp.c`) is a handful of IEEE additions, multiplications and one division once the
//! argument's range is known, so it runs lane by lane in vector registers: reduce
//! `x = k·ln2 + r` with the same `k` (the truncation of `x/ln2 ± 1/2` for `|x| ≥ 1.5 ln2`,
//! `±1` below that, `0` below `0.5 ln2`), evaluate the same rational form in `r` in the same
//! order, and scale by `2^k` with one exact multiplication (the result is normal for
//! `|x| < 708.39`, as `scalbn`'s is). Rust never contracts a multiply and an add into an FMA,
//! so every lane does the scalar code's operations on the same values: the same bits.
//! Lanes outside the vector path's range (`|x| ≥ 708.39`, NaN, `|x| ≤ 2^-28`, where the
//! scalar code returns `1 + x`) take `libm::exp` itself.
//!
//! [`exp_batch`] picks the AVX-512F build where the CPU runs it (x86-64, found once) and is
//! `libm::exp` per value everywhere else (and under Miri); [`crate::cpu`] finds the build.

/// `out[i] = libm::exp(x[i])` for `i < x.len()`, the same bits; `out` at least as long as `x`.
#[inline]
pub(crate) fn exp_batch(x: &[f64], out: &mut [f64]) {
    debug_assert!(out.len() >= x.len());
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    if crate::cpu::isa() == crate::cpu::Isa::Avx512 {
        let mut xs = x.chunks_exact(8);
        let mut os = out[..x.len()].chunks_exact_mut(8);
        for (xc, oc) in (&mut xs).zip(&mut os) {
            // SAFETY: the CPU runs AVX-512F; both chunks hold 8 values.
            unsafe { exp8(xc, oc) };
        }
        for (x, o) in xs.remainder().iter().zip(os.into_remainder()) {
            *o = libm::exp(*x);
        }
        return;
    }
    for (x, o) in x.iter().zip(out.iter_mut()) {
        *o = libm::exp(*x);
    }
}

#[cfg(all(target_arch = "x86_64", not(miri)))]
use x86::exp8;

#[cfg(all(target_arch = "x86_64", not(miri)))]
mod x86 {
    // libm's (FreeBSD's) constants, by their bits (as `e_exp.c` lists them).
    const LN2HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const INVLN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
    const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e);
    const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93);
    const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c);
    const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1);
    const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0);
    /// High words of `|x|` at the branch points of `e_exp.c`.
    pub(super) const HX_SPECIAL: i64 = 0x4086_232b; // |x| ≥ 708.39: overflow / underflow handling
    pub(super) const HX_WIDE: i64 = 0x3ff0_a2b2; // |x| ≥ 1.5 ln2: k = trunc(x/ln2 ± 1/2)
    pub(super) const HX_REDUCE: i64 = 0x3fd6_2e42; // |x| > 0.5 ln2: k = ±1
    pub(super) const HX_TINY: i64 = 0x3e30_0000; // |x| ≤ 2^-28: 1 + x

    /// `libm::exp` of 8 values (module docs).
    ///
    /// # Safety
    /// The CPU must run AVX-512F; `x` and `out` hold at least 8 values.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn exp8(x: &[f64], out: &mut [f64]) {
        use core::arch::x86_64::*;
        debug_assert!(x.len() >= 8 && out.len() >= 8);
        // SAFETY: both slices hold 8 values.
        let v = unsafe { _mm512_loadu_pd(x.as_ptr()) };
        let bits = _mm512_castpd_si512(v);
        let hx = _mm512_and_si512(_mm512_srli_epi64(bits, 32), _mm512_set1_epi64(0x7fff_ffff));
        let negative = _mm512_cmplt_epi64_mask(bits, _mm512_setzero_si512());
        let wide = _mm512_cmpge_epi64_mask(hx, _mm512_set1_epi64(HX_WIDE));
        let reduce = _mm512_cmpgt_epi64_mask(hx, _mm512_set1_epi64(HX_REDUCE));
        // Lanes the vector path does not take: |x| ≥ 708.39 or NaN (hx ≥ HX_SPECIAL covers
        // both), and |x| ≤ 2^-28.
        let scalar = _mm512_cmpge_epi64_mask(hx, _mm512_set1_epi64(HX_SPECIAL))
            | _mm512_cmple_epi64_mask(hx, _mm512_set1_epi64(HX_TINY));
        // k: trunc(INVLN2·x + (x < 0 ? −½ : ½)) where wide, 1 − 2·sign where only reduced, else 0.
        let half = _mm512_mask_blend_pd(negative, _mm512_set1_pd(0.5), _mm512_set1_pd(-0.5));
        let t = _mm512_add_pd(_mm512_mul_pd(_mm512_set1_pd(INVLN2), v), half);
        let k_wide = _mm512_roundscale_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>(t);
        let k_one = _mm512_mask_blend_pd(negative, _mm512_set1_pd(1.0), _mm512_set1_pd(-1.0));
        let k = _mm512_mask_blend_pd(wide, _mm512_maskz_mov_pd(reduce, k_one), k_wide);
        // hi = x − k·LN2HI, lo = k·LN2LO, r = hi − lo (k = 0: hi = x, lo = 0, r = x exactly).
        let hi = _mm512_sub_pd(v, _mm512_mul_pd(k, _mm512_set1_pd(LN2HI)));
        let lo = _mm512_mul_pd(k, _mm512_set1_pd(LN2LO));
        let r = _mm512_sub_pd(hi, lo);
        let xx = _mm512_mul_pd(r, r);
        let mut p = _mm512_mul_pd(xx, _mm512_set1_pd(P5));
        p = _mm512_mul_pd(xx, _mm512_add_pd(_mm512_set1_pd(P4), p));
        p = _mm512_mul_pd(xx, _mm512_add_pd(_mm512_set1_pd(P3), p));
        p = _mm512_mul_pd(xx, _mm512_add_pd(_mm512_set1_pd(P2), p));
        p = _mm512_mul_pd(xx, _mm512_add_pd(_mm512_set1_pd(P1), p));
        let c = _mm512_sub_pd(r, p);
        // y = 1 + ((r·c / (2 − c) − lo) + hi)
        let q = _mm512_div_pd(_mm512_mul_pd(r, c), _mm512_sub_pd(_mm512_set1_pd(2.0), c));
        let y = _mm512_add_pd(_mm512_set1_pd(1.0), _mm512_add_pd(_mm512_sub_pd(q, lo), hi));
        // 2^k from its bits: k + 1023 + 2^52 holds k + 1023 in its low mantissa bits (|k| ≤ 1022
        // on the vector path).
        let biased = _mm512_castpd_si512(_mm512_add_pd(
            k,
            _mm512_set1_pd(1023.0 + 4_503_599_627_370_496.0),
        ));
        let two_k = _mm512_castsi512_pd(_mm512_slli_epi64(
            _mm512_and_si512(biased, _mm512_set1_epi64(0x7ff)),
            52,
        ));
        let result = _mm512_mul_pd(y, two_k);
        // SAFETY: `out` holds 8 values.
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), result) };
        if scalar != 0 {
            for (l, o) in out.iter_mut().enumerate().take(8) {
                if scalar & (1 << l) != 0 {
                    *o = libm::exp(x[l]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::exp_batch;
    use crate::rng::unit_f64;
    use rand_core::{RngCore, SeedableRng};
    use rand_pcg::Pcg64;

    fn check(xs: &[f64]) {
        let mut out = vec![0.0; xs.len()];
        exp_batch(xs, &mut out);
        for (x, o) in xs.iter().zip(&out) {
            let want = libm::exp(*x);
            assert!(
                o.to_bits() == want.to_bits() || (o.is_nan() && want.is_nan()),
                "exp({x:e}) = {o:e}, libm {want:e}"
            );
        }
    }

    #[test]
    fn same_bits_as_libm_on_every_branch() {
        let mut rng = Pcg64::seed_from_u64(17);
        // The KDE's range (−r²/2 … 0), each branch of e_exp.c and its edges, both signs.
        let mut xs: Vec<f64> = (0..200_000)
            .map(|i| match i % 5 {
                0 => -30.0 * unit_f64(&mut rng),
                1 => 1500.0 * (unit_f64(&mut rng) - 0.5),
                2 => 2.2 * (unit_f64(&mut rng) - 0.5),
                3 => 1e-7 * (unit_f64(&mut rng) - 0.5),
                _ => f64::from_bits(rng.next_u64()),
            })
            .collect();
        #[cfg(all(target_arch = "x86_64", not(miri)))]
        let edges = {
            use super::x86::{HX_REDUCE, HX_SPECIAL, HX_TINY, HX_WIDE};
            [HX_SPECIAL, HX_WIDE, HX_REDUCE, HX_TINY]
        };
        #[cfg(not(all(target_arch = "x86_64", not(miri))))]
        let edges: [i64; 0] = [];
        for hx in edges {
            for lo in [0u64, 1, 0xffff_ffff] {
                for dh in [-1i64, 0, 1] {
                    let b = (((hx + dh) as u64) << 32) | lo;
                    xs.push(f64::from_bits(b));
                    xs.push(-f64::from_bits(b));
                }
            }
        }
        xs.extend([
            0.0,
            -0.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            709.782712893384,
            709.79,
            -708.396_418_532_264_1,
            -745.133_219_101_941_1,
            -745.2,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            -1022.0 * core::f64::consts::LN_2,
        ]);
        check(&xs);
        // Lengths that leave a remainder, into an output longer than the input (as the
        // KDE's fixed buffer is).
        for n in 0..40 {
            check(&xs[..n]);
            let mut out = [0.0; 40];
            exp_batch(&xs[..n], &mut out);
            for (x, o) in xs[..n].iter().zip(&out) {
                assert!(o.to_bits() == libm::exp(*x).to_bits() || o.is_nan());
            }
        }
    }
}
