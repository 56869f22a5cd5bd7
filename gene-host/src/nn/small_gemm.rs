//! `Z = A·X` for a small `A` (a layer's weights: `m × k`, `m` a multiple of 8, `k ≤ 256`) and a
//! wide column-major `X` (`k × n`, one sample per column), by an AVX2/FMA kernel that reads `X`
//! where it lies. matrixmultiply copies (packs) all of `X` first, which was 12–13% of a MADDPG
//! update, and the layer's bias and ReLU took one more pass over `Z`; here they are applied to
//! the accumulators before the store.
//!
//! The bits are matrixmultiply's: its FMA kernel (the one it runs when the CPU has AVX2 and FMA,
//! and the only case in which this one runs) and its AVX-512 kernel (which it runs instead
//! where the CPU has AVX-512F: nalgebra's default features turn on matrixmultiply's `avx512`)
//! form every entry as one FMA chain along `k` from zero, in order, for `k` up to its block
//! depth 256, and store `1·ab + 0` (an FMA, which turns `−0` into `+0`). This kernel does the
//! same per entry.
//!
//! Two builds of the one kernel: AVX2/FMA (8 rows a vector) and, where the CPU has AVX-512F and
//! `m` is a multiple of 16, AVX-512 (16 rows a vector, 32 registers: twice the rows and columns
//! a tile). An FMA rounds once whatever the vector width, so both give every entry the same FMA
//! chain and the same bits (a test checks both against a scalar FMA chain and matrixmultiply).
//! On a core with full-width 512-bit FMA units (AMD Zen 5, this machine kind) the AVX-512
//! build does twice the FLOP per cycle.

use gene_core::Activation;

/// matrixmultiply's `k` block depth for `f32` (`S_KC`): up to it, an entry is one FMA chain.
const MAX_K: usize = 256;

/// Whether [`product`] runs for these sizes on this CPU (else the caller uses gemm).
#[inline]
pub(super) fn applies(m: usize, k: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        m > 0
            && m.is_multiple_of(8)
            && (1..=MAX_K).contains(&k)
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (m, k);
        false
    }
}

/// `z ← A·x`, then `z ← act(z + b)` per column when `bias` is given (`act` Identity or ReLU;
/// the caller applies any other activation). `a` is `A` column-major (`a[l·m + i]`), `x` is
/// `k × n` and `z` `m × n`, both column-major.
///
/// Panics if [`applies`] is false for `m`, `k` or a slice is too short.
pub(super) fn product(
    a: &[f32],
    x: &[f32],
    z: &mut [f32],
    (m, k, n): (usize, usize, usize),
    bias: Option<(&[f32], Activation)>,
) {
    assert!(applies(m, k), "small_gemm: sizes or CPU not supported");
    assert!(a.len() >= m * k && x.len() >= k * n && z.len() >= m * n);
    if let Some((b, act)) = bias {
        assert!(b.len() >= m && matches!(act, Activation::Identity | Activation::Relu));
    }
    product_on(Build::fastest(m), a, x, z, (m, k, n), bias);
}

/// The kernel's builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Build {
    Avx2,
    Avx512,
}

impl Build {
    /// AVX-512 when the CPU has it and `m` fills its 16-row vectors, else AVX2.
    fn fastest(m: usize) -> Self {
        #[cfg(target_arch = "x86_64")]
        if m.is_multiple_of(16) && std::arch::is_x86_feature_detected!("avx512f") {
            return Self::Avx512;
        }
        let _ = m;
        Self::Avx2
    }
}

/// [`product`] on a given build; the caller has checked [`applies`], the slices' lengths and,
/// for AVX-512, the CPU and `m % 16 == 0`.
fn product_on(
    build: Build,
    a: &[f32],
    x: &[f32],
    z: &mut [f32],
    (m, k, n): (usize, usize, usize),
    bias: Option<(&[f32], Activation)>,
) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `applies` checked AVX2 and FMA on this CPU, and `Build::Avx512` is only chosen
    // (by `fastest`, or by the tests after the same checks) where the CPU has AVX-512F and
    // 16 divides `m`; the caller's asserts keep every access (`a[..m·k]`, `x[..k·n]`,
    // `z[..m·n]`, `b[..m]`) inside its slice.
    unsafe {
        match build {
            Build::Avx2 => x86::product(a, x, z, (m, k, n), bias),
            Build::Avx512 => x86::product512(a, x, z, (m, k, n), bias),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (build, a, x, z, m, k, n, bias);
        unreachable!("small_gemm::applies is false off x86_64");
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use gene_core::Activation;

    /// One build of the kernel: `$product` over tiles of `$tile`, for the target features
    /// `$feature`, with vectors `$v` of `$lanes` rows and up to `$cols` columns a tile (the
    /// list, largest first). A tile is `R ≤ 2` vectors × `C` columns of accumulators; per `l`
    /// it loads `R` vectors of `A` and broadcasts `C` entries of `X`. Per entry: one FMA chain
    /// along `k` from +0, the store's `+ 0` (matrixmultiply's `1·ab + 0`: −0 becomes +0), then
    /// the fused bias and ReLU (`max(v, 0)` gives its second operand, 0, for NaN and zeros, as
    /// `activate`'s `v > 0 ? v : 0`). The builds differ only in width, so in no bit.
    macro_rules! build {
        ($product:ident, $tile:ident, $feature:literal, $v:ty, $lanes:literal,
         [$($cols:literal),+], $zero:ident, $load:ident, $splat:ident, $fma:ident, $add:ident,
         $max:ident, $store:ident) => {
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $product(
                a: &[f32],
                x: &[f32],
                z: &mut [f32],
                (m, k, n): (usize, usize, usize),
                bias: Option<(&[f32], Activation)>,
            ) {
                debug_assert!(m.is_multiple_of($lanes));
                const MAX_COLS: usize = [$($cols),+][0];
                macro_rules! tiles {
                    ($r:literal, $c:expr, $at:expr) => {
                        match $c {
                            $($cols => $tile::<$r, $cols>(a, x, z, (m, k), $at, bias),)+
                            _ => unreachable!(),
                        }
                    };
                }
                let vectors = m / $lanes;
                let mut j = 0;
                while j < n {
                    let cols = MAX_COLS.min(n - j);
                    let mut r = 0;
                    while r < vectors {
                        let rows = (vectors - r).min(2);
                        // SAFETY: the caller's bounds; the tile is rows `lanes·r ..
                        // lanes·(r + rows)` of columns `j .. j + cols`, inside `m × n`, and
                        // reads `A`'s rows of it and `X`'s columns.
                        unsafe {
                            if rows == 2 {
                                tiles!(2, cols, (r, j));
                            } else {
                                tiles!(1, cols, (r, j));
                            }
                        }
                        r += rows;
                    }
                    j += cols;
                }
            }

            /// Rows `lanes·r0 .. lanes·(r0 + R)` of columns `j0 .. j0 + C` of `Z`.
            #[inline]
            #[target_feature(enable = $feature)]
            unsafe fn $tile<const R: usize, const C: usize>(
                a: &[f32],
                x: &[f32],
                z: &mut [f32],
                (m, k): (usize, usize),
                (r0, j0): (usize, usize),
                bias: Option<(&[f32], Activation)>,
            ) {
                let (a, x, zp) = (a.as_ptr(), x.as_ptr(), z.as_mut_ptr());
                let mut acc: [[$v; C]; R] = [[$zero(); C]; R];
                for l in 0..k {
                    let mut av: [$v; R] = [$zero(); R];
                    for (r, v) in av.iter_mut().enumerate() {
                        // SAFETY: row lanes·(r0 + r) + lanes − 1 < m, column l < k of `A`.
                        *v = unsafe { $load(a.add(l * m + $lanes * (r0 + r))) };
                    }
                    for c in 0..C {
                        // SAFETY: row l < k of column j0 + c < n of the `k × n` `X`.
                        let xv = $splat(unsafe { *x.add((j0 + c) * k + l) });
                        for r in 0..R {
                            acc[r][c] = $fma(av[r], xv, acc[r][c]);
                        }
                    }
                }
                let zero = $zero();
                for r in 0..R {
                    let row = $lanes * (r0 + r);
                    for c in 0..C {
                        let mut v = $add(acc[r][c], zero);
                        if let Some((b, act)) = bias {
                            // SAFETY: row + lanes − 1 < m ≤ b.len().
                            v = $add(v, unsafe { $load(b.as_ptr().add(row)) });
                            if act == Activation::Relu {
                                v = $max(v, zero);
                            }
                        }
                        // SAFETY: rows row .. row + lanes of column j0 + c of the `m × n` `Z`.
                        unsafe { $store(zp.add((j0 + c) * m + row), v) };
                    }
                }
            }
        };
    }

    // AVX2: 2 × 6 accumulators, 2 loads of `A` and 6 broadcasts of `X` per 12 FMAs (BLIS's
    // Haswell shape), 15 of the 16 registers, so nothing spills and the FMA units bound the
    // speed.
    build!(
        product,
        tile,
        "avx2,fma",
        __m256,
        8,
        [6, 5, 4, 3, 2, 1],
        _mm256_setzero_ps,
        _mm256_loadu_ps,
        _mm256_set1_ps,
        _mm256_fmadd_ps,
        _mm256_add_ps,
        _mm256_max_ps,
        _mm256_storeu_ps
    );
    // AVX-512: 2 × 12 accumulators, 2 loads and 12 broadcasts per 24 FMAs, 27 of the 32
    // registers.
    build!(
        product512,
        tile512,
        "avx512f",
        __m512,
        16,
        [12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1],
        _mm512_setzero_ps,
        _mm512_loadu_ps,
        _mm512_set1_ps,
        _mm512_fmadd_ps,
        _mm512_add_ps,
        _mm512_max_ps,
        _mm512_storeu_ps
    );
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use rand_core::{RngCore, SeedableRng};

    /// A value in [-1, 1), with exact zeros of both signs now and then.
    fn value(rng: &mut rand_pcg::Pcg64Mcg) -> f32 {
        match rng.next_u32() % 16 {
            0 => 0.0,
            1 => -0.0,
            _ => (rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0,
        }
    }

    /// The entry as the kernels define it: one FMA chain along `k` from +0, the store's `+ 0`,
    /// then `+ b` and ReLU (`v > 0 ? v : 0`).
    fn reference(
        a: &[f32],
        x: &[f32],
        (m, k, n): (usize, usize, usize),
        bias: Option<(&[f32], Activation)>,
    ) -> Vec<f32> {
        let mut z = vec![0.0f32; m * n];
        for j in 0..n {
            for i in 0..m {
                let mut acc = 0.0f32;
                for l in 0..k {
                    acc = a[l * m + i].mul_add(x[j * k + l], acc);
                }
                let mut v = acc + 0.0;
                if let Some((b, act)) = bias {
                    v += b[i];
                    if act == Activation::Relu {
                        v = if v > 0.0 { v } else { 0.0 };
                    }
                }
                z[j * m + i] = v;
            }
        }
        z
    }

    /// AVX2, and AVX-512 where [`Build::fastest`] would choose it.
    fn builds(m: usize) -> Vec<Build> {
        let mut b = vec![Build::Avx2];
        if Build::fastest(m) == Build::Avx512 {
            b.push(Build::Avx512);
        }
        b
    }

    #[test]
    fn both_builds_give_the_bits_of_one_fma_chain_and_of_matrixmultiply() {
        if !applies(8, 1) {
            eprintln!("no AVX2 / FMA on this CPU: nothing to check");
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let mut checked = [0usize; 2];
        for m in [8, 16, 24, 32, 48, 64, 128] {
            for k in [1, 2, 3, 14, 48, 64, 255, 256] {
                for n in [1, 5, 6, 7, 11, 12, 13, 25, 100] {
                    let a: Vec<f32> = (0..m * k).map(|_| value(&mut rng)).collect();
                    let x: Vec<f32> = (0..k * n).map(|_| value(&mut rng)).collect();
                    let b: Vec<f32> = (0..m).map(|_| value(&mut rng)).collect();
                    // matrixmultiply, as `Mlp` calls it where this kernel does not apply.
                    let mut mm = vec![f32::NAN; m * n];
                    // SAFETY: column-major `m × k`, `k × n` and `m × n` inside their vectors.
                    unsafe {
                        matrixmultiply::sgemm(
                            m,
                            k,
                            n,
                            1.0,
                            a.as_ptr(),
                            1,
                            m as isize,
                            x.as_ptr(),
                            1,
                            k as isize,
                            0.0,
                            mm.as_mut_ptr(),
                            1,
                            m as isize,
                        );
                    }
                    let plain = reference(&a, &x, (m, k, n), None);
                    assert_eq!(
                        bits(&plain),
                        bits(&mm),
                        "reference vs matrixmultiply, {m}×{k}×{n}"
                    );
                    for build in builds(m) {
                        for bias in [
                            None,
                            Some((&b[..], Activation::Identity)),
                            Some((&b[..], Activation::Relu)),
                        ] {
                            let mut z = vec![f32::NAN; m * n];
                            product_on(build, &a, &x, &mut z, (m, k, n), bias);
                            let want = reference(&a, &x, (m, k, n), bias);
                            assert_eq!(
                                bits(&z),
                                bits(&want),
                                "{build:?} {m}×{k}×{n} {:?}",
                                bias.map(|b| b.1)
                            );
                        }
                        checked[build as usize] += 1;
                    }
                }
            }
        }
        eprintln!(
            "shapes checked: AVX2 {}, AVX-512 {}",
            checked[0], checked[1]
        );
        assert!(checked[0] > 0);
    }

    #[test]
    fn relu_of_nan_and_of_negative_zero_is_positive_zero_in_both_builds() {
        if !applies(16, 1) {
            return;
        }
        let (m, k, n) = (16, 1, 3);
        let a = vec![1.0f32; m];
        let x = [f32::NAN, -0.0, -1.0];
        let b = vec![0.0f32; m];
        for build in builds(m) {
            let mut z = vec![1.0f32; m * n];
            product_on(
                build,
                &a,
                &x,
                &mut z,
                (m, k, n),
                Some((&b, Activation::Relu)),
            );
            assert!(z.iter().all(|v| v.to_bits() == 0), "{build:?}: {z:?}");
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|v| v.to_bits()).collect()
    }
}
