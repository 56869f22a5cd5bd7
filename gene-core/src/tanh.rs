//! `tanh` for `f32` with fixed bits on every host and target: fdlibm's algorithm (`s_tanhf.c`
//! on `s_expm1f.c`, Sun 1993, as converted to `float` by Cygnus), one value at a time
//! ([`tanh`]) and eight at a time under AVX2 ([`tanh_in_place`]), both with the same bits.
//! [`crate::Activation::Tanh`] is [`tanh`], and so is gene-host's `f32` tanh (its training,
//! MADDPG's actions, the squashed policies): a network trained on the host with tanh layers
//! gives the same bits when gene-core runs it, on a PC or a microcontroller.
//!
//! Why not the platform's `tanhf`: `f32::tanh` calls the host's libm, and libms differ in the
//! last bit on some inputs (musl's `tanhf`, which the `libm` crate ports, differs from
//! fdlibm's on 17.1 M of the 2^32 inputs; newer glibc releases replace binary32 functions,
//! `tanhf` among them, with correctly rounded CORE-MATH code). This machine kind's glibc 2.36
//! has fdlibm's `tanhf`, and [`tanh`] gives its bits on every one of the 2^32 inputs (checked
//! exhaustively, NaNs as NaN: `cargo test -p gene-host --release --lib -- --ignored
//! tanh_matches_the_hosts_libm`, which reports the mismatches on another libm), so the runs
//! recorded on the host before keep their bits.
//!
//! The vector path computes every branch of `expm1f` that `tanh`'s arguments reach for all
//! eight lanes and selects by lane; each lane's operations are the scalar code's, in the same
//! order, with the same IEEE roundings (no FMA contraction), so the bits are the same. Lanes
//! holding a NaN are recomputed by the scalar code. The vector path runs where the CPU has
//! AVX2 (gene-core's CPU detection, CPUID and XCR0 read once); off x86-64 and under Miri,
//! the scalar code.

/// `ln 2`'s high part (its low 9 bits zero, so `k·LN2_HI` is exact for `|k| < 2^9`).
const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
/// `ln 2 − LN2_HI`.
const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
/// `1 / ln 2`.
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
/// The scaled coefficients of fdlibm's rational approximation of `expm1` on `[−ln2/2, ln2/2]`.
const Q: [f32; 5] = [
    f32::from_bits(0xbd08_8889),
    f32::from_bits(0x3ad0_0d01),
    f32::from_bits(0xb8a6_70cd),
    f32::from_bits(0x3686_7e54),
    f32::from_bits(0xb457_edbb),
];
/// `|x|` bits from which `tanh(x)` rounds to ±1 (22).
const ONE_FROM: u32 = 0x41b0_0000;
/// `|x|` bits below which `tanh(x)` is `x·(1 + x)` (2^−55).
const TINY_BELOW: u32 = 0x2400_0000;
/// `|x|` bits of 1: from here `tanh` takes `expm1(2|x|)`, below it `expm1(−2|x|)`.
const ONE: u32 = 0x3f80_0000;

/// `e^x − 1`, fdlibm's `expm1f`.
fn expm1(x: f32) -> f32 {
    let bits = x.to_bits();
    let negative = bits >> 31 != 0;
    let hx = bits & 0x7fff_ffff;
    // Huge, infinite and NaN arguments (|x| ≥ 27·ln 2).
    if hx >= 0x4195_b844 {
        if hx >= 0x42b1_7218 {
            if hx > 0x7f80_0000 {
                return x + x;
            }
            if hx == 0x7f80_0000 {
                return if negative { -1.0 } else { x };
            }
            if x > f32::from_bits(0x42b1_7180) {
                return f32::INFINITY;
            }
        }
        if negative {
            return -1.0;
        }
    }
    // Argument reduction: x = k·ln 2 + r, r in [−ln2/2, ln2/2], with r's rounding error `c`.
    let (k, r, c) = if hx > 0x3eb1_7218 {
        let (k, hi, lo) = if hx < 0x3f85_1592 {
            if negative {
                (-1, x + LN2_HI, -LN2_LO)
            } else {
                (1, x - LN2_HI, LN2_LO)
            }
        } else {
            let k = (INV_LN2 * x + if negative { -0.5 } else { 0.5 }) as i32;
            let t = k as f32;
            (k, x - t * LN2_HI, t * LN2_LO)
        };
        let r = hi - lo;
        (k, r, (hi - r) - lo)
    } else if hx < 0x3300_0000 {
        // |x| < 2^−25: expm1(x) rounds to x.
        return x;
    } else {
        (0, x, 0.0)
    };
    let hfx = 0.5 * r;
    let hxs = r * hfx;
    let r1 = 1.0 + hxs * (Q[0] + hxs * (Q[1] + hxs * (Q[2] + hxs * (Q[3] + hxs * Q[4]))));
    let t = 3.0 - r1 * hfx;
    let e = hxs * ((r1 - t) / (6.0 - r * t));
    if k == 0 {
        return r - (r * e - hxs);
    }
    let e = (r * (e - c) - c) - hxs;
    match k {
        -1 => 0.5 * (r - e) - 0.5,
        1 if r < -0.25 => -2.0 * (e - (r + 0.5)),
        1 => 1.0 + 2.0 * (r - e),
        k if k <= -2 || k > 56 => scale_exponent(1.0 - (e - r), k) - 1.0,
        k if k < 23 => scale_exponent(f32::from_bits(ONE - (0x0100_0000 >> k)) - (e - r), k),
        k => scale_exponent(
            (r - (e + f32::from_bits(((0x7f - k) << 23) as u32))) + 1.0,
            k,
        ),
    }
}

/// `y·2^k` by adding `k` to the exponent field (no overflow or underflow where it is used).
fn scale_exponent(y: f32, k: i32) -> f32 {
    f32::from_bits(y.to_bits().wrapping_add((k << 23) as u32))
}

/// `tanh(x)` with the bits of fdlibm's `tanhf` (module docs).
pub fn tanh(x: f32) -> f32 {
    let bits = x.to_bits();
    let ix = bits & 0x7fff_ffff;
    let positive = bits >> 31 == 0;
    if ix >= 0x7f80_0000 {
        // ±1 for ±∞, NaN for NaN.
        return if positive {
            1.0 / x + 1.0
        } else {
            1.0 / x - 1.0
        };
    }
    let z = if ix >= ONE_FROM {
        1.0
    } else if ix == 0 {
        return x;
    } else if ix < TINY_BELOW {
        return x * (1.0 + x);
    } else if ix >= ONE {
        1.0 - 2.0 / (expm1(2.0 * x.abs()) + 2.0)
    } else {
        let t = expm1(-2.0 * x.abs());
        -t / (t + 2.0)
    };
    if positive { z } else { -z }
}

/// `v[i] ← tanh(v[i])` for every `i`, [`tanh`]'s bits; eight values at a time where the CPU has
/// AVX2.
pub fn tanh_in_place(v: &mut [f32]) {
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    if crate::cpu::isa() != crate::cpu::Isa::Baseline {
        // SAFETY: the CPU runs AVX2 (every non-baseline `Isa` has it).
        unsafe { x86::tanh_in_place(v) };
        return;
    }
    for x in v {
        *x = tanh(*x);
    }
}

#[cfg(all(target_arch = "x86_64", not(miri)))]
mod x86 {
    use core::arch::x86_64::*;

    use super::{INV_LN2, LN2_HI, LN2_LO, ONE, ONE_FROM, Q, TINY_BELOW, tanh};

    #[inline]
    #[target_feature(enable = "avx2")]
    fn splat(v: f32) -> __m256 {
        _mm256_set1_ps(v)
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn splat_i(v: u32) -> __m256i {
        _mm256_set1_epi32(v as i32)
    }

    /// `if mask { a } else { b }` per lane (`mask` all ones or all zeros per lane).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn select(mask: __m256i, a: __m256, b: __m256) -> __m256 {
        _mm256_blendv_ps(b, a, _mm256_castsi256_ps(mask))
    }

    /// Unsigned `a > b` per lane, for values below 2^31 (the absolute values' bits).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gt(a: __m256i, b: u32) -> __m256i {
        _mm256_cmpgt_epi32(a, splat_i(b))
    }

    /// `y·2^k` per lane, as `scale_exponent`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn scale_exponent(y: __m256, k: __m256i) -> __m256 {
        _mm256_castsi256_ps(_mm256_add_epi32(
            _mm256_castps_si256(y),
            _mm256_slli_epi32::<23>(k),
        ))
    }

    /// `expm1(u)` for lanes with `u` in (−2, −2^−55·2] or [2, 44): the arguments `tanh` passes
    /// for `|x|` in [2^−55, 22). Every branch of the scalar `expm1` that these reach.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn expm1(u: __m256) -> __m256 {
        let bits = _mm256_castps_si256(u);
        let hx = _mm256_and_si256(bits, splat_i(0x7fff_ffff));
        let negative = _mm256_srai_epi32::<31>(bits);
        let reduce = gt(hx, 0x3eb1_7218);
        let near = _mm256_andnot_si256(gt(hx, 0x3f85_1591), reduce);
        let tiny = _mm256_andnot_si256(gt(hx, 0x32ff_ffff), splat_i(u32::MAX));
        // k: ±1 near ln 2, else the rounded quotient, 0 without reduction.
        let half = select(negative, splat(-0.5), splat(0.5));
        let quotient = _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(splat(INV_LN2), u), half));
        let unit = _mm256_or_si256(negative, splat_i(1));
        let k = _mm256_and_si256(
            reduce,
            _mm256_castps_si256(select(
                near,
                _mm256_castsi256_ps(unit),
                _mm256_castsi256_ps(quotient),
            )),
        );
        let t = _mm256_cvtepi32_ps(k);
        let hi = _mm256_sub_ps(u, _mm256_mul_ps(t, splat(LN2_HI)));
        let lo = _mm256_mul_ps(t, splat(LN2_LO));
        let r = _mm256_sub_ps(hi, lo);
        let c = _mm256_sub_ps(_mm256_sub_ps(hi, r), lo);
        let hfx = _mm256_mul_ps(splat(0.5), r);
        let hxs = _mm256_mul_ps(r, hfx);
        let mut p = _mm256_mul_ps(hxs, splat(Q[4]));
        for &q in Q[..4].iter().rev() {
            p = _mm256_mul_ps(hxs, _mm256_add_ps(splat(q), p));
        }
        let r1 = _mm256_add_ps(splat(1.0), p);
        let t3 = _mm256_sub_ps(splat(3.0), _mm256_mul_ps(r1, hfx));
        let e = _mm256_mul_ps(
            hxs,
            _mm256_div_ps(
                _mm256_sub_ps(r1, t3),
                _mm256_sub_ps(splat(6.0), _mm256_mul_ps(r, t3)),
            ),
        );
        let k0 = _mm256_sub_ps(r, _mm256_sub_ps(_mm256_mul_ps(r, e), hxs));
        let e = _mm256_sub_ps(_mm256_sub_ps(_mm256_mul_ps(r, _mm256_sub_ps(e, c)), c), hxs);
        let e_minus_r = _mm256_sub_ps(e, r);
        let km1 = _mm256_sub_ps(_mm256_mul_ps(splat(0.5), _mm256_sub_ps(r, e)), splat(0.5));
        let k1 = select(
            _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(r, splat(-0.25))),
            _mm256_mul_ps(splat(-2.0), _mm256_sub_ps(e, _mm256_add_ps(r, splat(0.5)))),
            _mm256_add_ps(splat(1.0), _mm256_mul_ps(splat(2.0), _mm256_sub_ps(r, e))),
        );
        let far = _mm256_sub_ps(
            scale_exponent(_mm256_sub_ps(splat(1.0), e_minus_r), k),
            splat(1.0),
        );
        let mid_t = _mm256_castsi256_ps(_mm256_sub_epi32(
            splat_i(ONE),
            _mm256_srlv_epi32(splat_i(0x0100_0000), k),
        ));
        let mid = scale_exponent(_mm256_sub_ps(mid_t, e_minus_r), k);
        let high_t =
            _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_sub_epi32(splat_i(0x7f), k)));
        let high = scale_exponent(
            _mm256_add_ps(_mm256_sub_ps(r, _mm256_add_ps(e, high_t)), splat(1.0)),
            k,
        );
        // The reconstruction by k, then the unreduced and tiny lanes.
        let is = |v: i32| _mm256_cmpeq_epi32(k, _mm256_set1_epi32(v));
        let k_far = _mm256_or_si256(
            _mm256_cmpgt_epi32(_mm256_set1_epi32(-1), k),
            _mm256_cmpgt_epi32(k, _mm256_set1_epi32(56)),
        );
        let k_mid = _mm256_cmpgt_epi32(_mm256_set1_epi32(23), k);
        let mut y = select(k_mid, mid, high);
        y = select(k_far, far, y);
        y = select(is(1), k1, y);
        y = select(is(-1), km1, y);
        y = select(is(0), k0, y);
        select(tiny, u, y)
    }

    /// [`super::tanh_in_place`] on a CPU with AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn tanh_in_place(v: &mut [f32]) {
        let mut chunks = v.chunks_exact_mut(8);
        for chunk in &mut chunks {
            // SAFETY: `chunk` holds 8 values.
            let x = unsafe { _mm256_loadu_ps(chunk.as_ptr()) };
            let bits = _mm256_castps_si256(x);
            let sign = _mm256_and_si256(bits, splat_i(0x8000_0000));
            let ix = _mm256_and_si256(bits, splat_i(0x7fff_ffff));
            let a = _mm256_castsi256_ps(ix);
            let big = gt(ix, ONE - 1);
            let u = select(
                big,
                _mm256_mul_ps(splat(2.0), a),
                _mm256_mul_ps(splat(-2.0), a),
            );
            let t = expm1(u);
            let z = select(
                big,
                _mm256_sub_ps(
                    splat(1.0),
                    _mm256_div_ps(splat(2.0), _mm256_add_ps(t, splat(2.0))),
                ),
                _mm256_div_ps(
                    _mm256_xor_ps(t, _mm256_castsi256_ps(splat_i(0x8000_0000))),
                    _mm256_add_ps(t, splat(2.0)),
                ),
            );
            let z = select(gt(ix, ONE_FROM - 1), splat(1.0), z);
            let mut out = _mm256_castsi256_ps(_mm256_xor_si256(_mm256_castps_si256(z), sign));
            let small = _mm256_andnot_si256(gt(ix, TINY_BELOW - 1), splat_i(u32::MAX));
            out = select(small, _mm256_mul_ps(x, _mm256_add_ps(splat(1.0), x)), out);
            out = select(_mm256_cmpeq_epi32(ix, _mm256_setzero_si256()), x, out);
            // SAFETY: as the load.
            unsafe { _mm256_storeu_ps(chunk.as_mut_ptr(), out) };
            if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_UNORD_Q>(x, x)) != 0 {
                for (o, &xv) in chunk.iter_mut().zip(&chunk_copy(x)) {
                    *o = tanh(xv);
                }
            }
        }
        for x in chunks.into_remainder() {
            *x = tanh(*x);
        }
    }

    /// The lanes of `x`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn chunk_copy(x: __m256) -> [f32; 8] {
        let mut out = [0.0f32; 8];
        // SAFETY: `out` holds 8 values.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), x) };
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit patterns from every region `tanh` distinguishes: each threshold and its
    /// neighbours, zeros, subnormals, infinities, NaNs, and a stride through all 2^32.
    pub(crate) fn inputs() -> Vec<f32> {
        let mut bits: Vec<u32> = (0..(1u64 << 32)).step_by(4099).map(|b| b as u32).collect();
        // tanh's thresholds, and the x at which expm1's argument ±2x crosses one of its own.
        for edge in [
            0u32,
            1,
            0x007f_ffff,
            0x0080_0000,
            TINY_BELOW,
            0x3280_0000, // 2^-26: |2x| = 2^-25
            0x3e31_7218, // |2x| = ln2 / 2
            0x3f05_1592, // |2x| = 1.5 ln2
            ONE,
            0x40fa_0000, // 2x ≈ 22.5 ln2: k = 22 / 23
            0x4115_b844, // 2x = 27 ln2
            0x419c_a3d7, // 2x ≈ 56.5 ln2: k = 56 / 57
            ONE_FROM,
            0x4231_7218,
            0x7f7f_ffff,
            0x7f80_0000,
            0x7f80_0001,
            0x7fc0_0000,
        ] {
            for d in 0..64u32 {
                bits.push(edge.wrapping_add(d));
                bits.push(edge.wrapping_sub(d));
            }
        }
        // Each magnitude with both signs.
        let mut both: Vec<u32> = bits
            .iter()
            .flat_map(|&b| [b & 0x7fff_ffff, b | 0x8000_0000])
            .collect();
        both.sort_unstable();
        both.dedup();
        both.into_iter().map(f32::from_bits).collect()
    }

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    #[cfg_attr(miri, ignore = "2.1 M inputs")]
    fn the_vector_path_gives_the_scalar_bits() {
        let xs = inputs();
        let mut v = xs.clone();
        tanh_in_place(&mut v);
        let bad: Vec<(f32, f32, f32)> = xs
            .iter()
            .zip(&v)
            .filter(|&(&x, &y)| !same(y, tanh(x)))
            .map(|(&x, &y)| (x, y, tanh(x)))
            .take(5)
            .collect();
        assert!(bad.is_empty(), "(x, vector, scalar): {bad:?}");
        // Odd lengths: the remainder takes the scalar path, in place.
        for len in 0..20 {
            let mut w = xs[1000..1000 + len].to_vec();
            tanh_in_place(&mut w);
            assert!(w.iter().zip(&xs[1000..]).all(|(&y, &x)| same(y, tanh(x))));
        }
    }

    #[test]
    #[cfg_attr(miri, ignore = "2.1 M inputs")]
    fn tanh_is_within_three_ulps_of_the_f64_value_and_odd() {
        let mut worst = 0.0f64;
        for x in inputs() {
            let y = tanh(x);
            assert!(same(tanh(-x), -y), "odd at {x:e}");
            if x.is_nan() {
                assert!(y.is_nan());
                continue;
            }
            let want = f64::from(x).tanh();
            let ulp = f64::from(f32::from_bits(y.abs().to_bits() + 1)) - f64::from(y.abs());
            assert!(
                (f64::from(y) - want).abs() <= 3.0 * ulp.max(f64::from(f32::from_bits(1))),
                "tanh({x:e}) = {y:e}, f64 says {want:e}"
            );
            assert!(y.abs() <= 1.0);
            worst = worst.max((f64::from(y) - want).abs() / ulp);
        }
        // fdlibm's float tanh is least accurate where expm1's result is cancelled (|x| near
        // 0.25, its `−t/(t + 2)` branch): 2.07 ulps at most on these inputs.
        eprintln!("largest error: {worst:.2} ulps");
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f32).to_bits());
    }
}
