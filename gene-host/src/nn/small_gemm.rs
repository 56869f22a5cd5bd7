//! `Z = A·X` for a small `A` (a layer's weights: `m × k`, `m` a multiple of 8, `k ≤ 256`) and a
//! wide column-major `X` (`k × n`, one sample per column), by an AVX2/FMA kernel that reads `X`
//! where it lies. matrixmultiply copies (packs) all of `X` first, which was 12–13% of a MADDPG
//! update, and the layer's bias and ReLU took one more pass over `Z`; here they are applied to
//! the accumulators before the store.
//!
//! The bits are matrixmultiply's: its FMA kernel (the one it runs when the CPU has AVX2 and FMA,
//! and the only case in which this one runs) forms every entry as one FMA chain along `k` from
//! zero, in order, for `k` up to its block depth 256, and stores `1·ab + 0` (an FMA, which turns
//! `−0` into `+0`). This kernel does the same per entry.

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
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `applies` checked AVX2 and FMA on this CPU; the asserts above keep every access
    // (`a[..m·k]`, `x[..k·n]`, `z[..m·n]`, `b[..m]`) inside its slice.
    unsafe {
        x86::product(a, x, z, (m, k, n), bias)
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use gene_core::Activation;

    /// Columns of `X` and 8-row vectors of `A` per tile: 2 × 6 accumulators, 2 loads of `A`
    /// and 6 broadcasts of `X` per 12 FMAs (BLIS's Haswell shape), 15 of the 16 registers, so
    /// nothing spills and the FMA units bound the speed.
    const COLS: usize = 6;
    const VECTORS: usize = 2;

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn product(
        a: &[f32],
        x: &[f32],
        z: &mut [f32],
        (m, k, n): (usize, usize, usize),
        bias: Option<(&[f32], Activation)>,
    ) {
        macro_rules! tiles {
            ($r:literal, $cols:expr, $at:expr) => {
                match $cols {
                    6 => tile::<$r, 6>(a, x, z, (m, k), $at, bias),
                    5 => tile::<$r, 5>(a, x, z, (m, k), $at, bias),
                    4 => tile::<$r, 4>(a, x, z, (m, k), $at, bias),
                    3 => tile::<$r, 3>(a, x, z, (m, k), $at, bias),
                    2 => tile::<$r, 2>(a, x, z, (m, k), $at, bias),
                    _ => tile::<$r, 1>(a, x, z, (m, k), $at, bias),
                }
            };
        }
        let vectors = m / 8;
        let mut j = 0;
        while j < n {
            let cols = COLS.min(n - j);
            let mut r = 0;
            while r < vectors {
                let rows = (vectors - r).min(VECTORS);
                // SAFETY: the caller's bounds; the tile is rows 8r .. 8(r + rows) of columns
                // j .. j + cols, inside `m × n`, and reads `A`'s rows of it and `X`'s columns.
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

    /// Rows `8·r0 .. 8·(r0 + R)` of columns `j0 .. j0 + C` of `Z`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile<const R: usize, const C: usize>(
        a: &[f32],
        x: &[f32],
        z: &mut [f32],
        (m, k): (usize, usize),
        (r0, j0): (usize, usize),
        bias: Option<(&[f32], Activation)>,
    ) {
        let (a, x, zp) = (a.as_ptr(), x.as_ptr(), z.as_mut_ptr());
        let mut acc = [[_mm256_setzero_ps(); C]; R];
        for l in 0..k {
            let mut av = [_mm256_setzero_ps(); R];
            for (r, v) in av.iter_mut().enumerate() {
                // SAFETY: row 8(r0 + r) + 7 < m, column l < k of the `m × k` `A`.
                *v = unsafe { _mm256_loadu_ps(a.add(l * m + 8 * (r0 + r))) };
            }
            for c in 0..C {
                // SAFETY: row l < k of column j0 + c < n of the `k × n` `X`.
                let xv = unsafe { _mm256_broadcast_ss(&*x.add((j0 + c) * k + l)) };
                for r in 0..R {
                    acc[r][c] = _mm256_fmadd_ps(av[r], xv, acc[r][c]);
                }
            }
        }
        let zero = _mm256_setzero_ps();
        for r in 0..R {
            let row = 8 * (r0 + r);
            for c in 0..C {
                // matrixmultiply's store, `1·ab + 0`: −0 becomes +0.
                let mut v = _mm256_add_ps(acc[r][c], zero);
                if let Some((b, act)) = bias {
                    // SAFETY: row + 7 < m ≤ b.len().
                    v = _mm256_add_ps(v, unsafe { _mm256_loadu_ps(b.as_ptr().add(row)) });
                    if act == Activation::Relu {
                        // `v > 0 ? v : 0`, as `activate` (NaN and −0 give +0).
                        v = _mm256_max_ps(v, zero);
                    }
                }
                // SAFETY: rows row..row + 8 of column j0 + c of the `m × n` `Z`.
                unsafe { _mm256_storeu_ps(zp.add((j0 + c) * m + row), v) };
            }
        }
    }
}
