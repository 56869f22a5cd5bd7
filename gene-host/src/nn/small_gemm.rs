//! `Z = A·X` for a small `A` (a layer's weights or activations: `m × k`, `k ≤ 256`) and a wide
//! `X` (`k × n`: column-major, one sample per column, or row-major), by an AVX2/FMA or AVX-512
//! kernel that reads `X` where it lies. matrixmultiply copies (packs) both operands first, which
//! was 12–13% of a MADDPG update, and the layer's bias and ReLU took one more pass over `Z`;
//! here they are applied to the accumulators before the store. Rows past the last full vector
//! (`m` not a multiple of the vector's 8 or 16 lanes: a 37-D VAE's output layer, a 10-wide
//! encoder head, a 14-D observation) are loaded and stored under a mask.
//!
//! Two uses: a layer's forward pass and input gradient ([`product`], `X` column-major), and its
//! weight gradient `∂L/∂W = Δ·Xᵀ` ([`weight_grad`]), computed as `(∂L/∂W)ᵀ = X·Δᵀ`, whose
//! column-major result is the row-major `∂L/∂W` gene-core's parameter order wants, with `Δᵀ`
//! read row-major where `Δ` lies.
//!
//! The bits are matrixmultiply's: its FMA kernel (the one it runs when the CPU has AVX2 and FMA,
//! and the only case in which this one runs) and its AVX-512 kernel (which it runs instead
//! where the CPU has AVX-512F: nalgebra's default features turn on matrixmultiply's `avx512`)
//! form every entry as one FMA chain along `k` from zero, in order, for `k` up to its block
//! depth 256, and store `1·ab + 0` (an FMA, which turns `−0` into `+0`; the AVX-512 kernel's
//! `1·ab` is the same, as a chain from `+0` is never `−0`). A longer `k` (a weight gradient over
//! a batch of 1,024) is cut into blocks of 256, each a fresh chain, and every block after the
//! first is added to the stored sum (`1·ab + 1·c`, one rounding); [`weight_grad`] does the same.
//! This kernel does the same per entry.
//!
//! Two builds of the one kernel: AVX2/FMA (8 rows a vector) and, where the CPU has AVX-512F and
//! `m > 8`, AVX-512 (16 rows a vector, 32 registers: twice the rows and columns a tile). An FMA
//! rounds once whatever the vector width, so both give every entry the same FMA chain and the
//! same bits (a test checks both against a scalar FMA chain and matrixmultiply). On a core with
//! full-width 512-bit FMA units (AMD Zen 5, this machine kind) the AVX-512 build does twice the
//! FLOP per cycle.

use gene_core::Activation;

/// matrixmultiply's `k` block depth for `f32` (`S_KC`): up to it, an entry is one FMA chain.
pub(super) const MAX_K: usize = 256;

/// Whether [`product`] and [`weight_grad`] run for these sizes on this CPU (else the caller
/// uses gemm).
#[inline]
pub(super) fn applies(m: usize, k: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        m > 0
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

/// What the kernel does with an entry's sum `acc` before it stores it.
#[derive(Debug, Clone, Copy)]
pub(super) enum Epilogue<'b> {
    /// `z = acc + 0`.
    Store,
    /// `z = act((acc + 0) + b)` per row (`act` Identity or ReLU).
    Bias(&'b [f32], Activation),
    /// `z = (acc + 0) + z`: a later `k` block of matrixmultiply's.
    Accumulate,
    /// Backpropagation into a layer with outputs `y` (`m × n`, like `Z`): `z = acc + 0`, then
    /// `z = y > 0 ? z : 0` when `relu` (else kept), and each row's `z` added to `bias_grad[i]`
    /// column by column, in column order. Built only by [`input_grad_backprop`], which holds
    /// the `&mut` borrow of `bias_grad` for the call.
    Backprop {
        y: &'b [f32],
        relu: bool,
        bias_grad: *mut f32,
    },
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
    let epilogue = match bias {
        Some((b, act)) => Epilogue::Bias(b, act),
        None => Epilogue::Store,
    };
    checked(Build::fastest(m), a, x, z, (m, k, n), false, epilogue);
}

/// `z ← A·x` (as [`product`] without bias), then, for the layer below whose outputs are `y`
/// (`m × n`, column-major) and whose activation is ReLU (`relu`) or the identity: `z ← relu'(y)
/// ⊙ z` and `bias_grad[i] = Σ_j z[i, j]` in column order from 0, the bits of
/// `scale_by_derivative_and_sum` after a plain product, in one pass instead of two.
///
/// Panics if [`applies`] is false for `m`, `k` or a slice is too short.
pub(super) fn input_grad_backprop(
    a: &[f32],
    x: &[f32],
    z: &mut [f32],
    (m, k, n): (usize, usize, usize),
    y: &[f32],
    relu: bool,
    bias_grad: &mut [f32],
) {
    assert!(y.len() >= m * n && bias_grad.len() >= m);
    bias_grad[..m].fill(0.0);
    let epilogue = Epilogue::Backprop {
        y,
        relu,
        bias_grad: bias_grad.as_mut_ptr(),
    };
    checked(Build::fastest(m), a, x, z, (m, k, n), false, epilogue);
}

/// `∂L/∂W = Δ·Xᵀ` into the row-major `gw` (`fan_out × fan_in`) from the column-major layer
/// input `x` (`fan_in × n`) and output gradient `delta` (`fan_out × n`), with matrixmultiply's
/// bits for any `n` (blocks of [`MAX_K`] samples, each added to the sum before it).
///
/// Panics if [`applies`]`(fan_in, 1)` is false or a slice is too short.
pub(super) fn weight_grad(
    delta: &[f32],
    x: &[f32],
    gw: &mut [f32],
    (fan_in, fan_out, n): (usize, usize, usize),
) {
    assert!(n > 0 && delta.len() >= fan_out * n && x.len() >= fan_in * n);
    let build = Build::fastest(fan_in);
    let mut done = 0;
    while done < n {
        let k = MAX_K.min(n - done);
        let epilogue = if done == 0 {
            Epilogue::Store
        } else {
            Epilogue::Accumulate
        };
        checked(
            build,
            &x[done * fan_in..],
            &delta[done * fan_out..],
            gw,
            (fan_in, k, fan_out),
            true,
            epilogue,
        );
        done += k;
    }
}

/// Whether this CPU has AVX2: [`narrow`] and [`narrow_weight_grad`] need it (else the caller
/// uses its scalar loop), [`transpose`] moves 8 × 8 blocks with it, and Adam's update loop
/// runs eight lanes a vector with it.
#[inline]
pub(super) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `Z = W·X` for a layer with one or two outputs (an actor's action head, a critic's value):
/// `w` row-major `fan_out × fan_in`, `x` (`fan_in × n`) and `z` (`fan_out × n`) column-major,
/// each entry with the bits of [`super::mlp::dot`] (eight partial sums of separately rounded
/// products along `k`, summed `((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7))`, then the
/// `k mod 8` tail in order). The scalar loop keeps the eight sums of one entry in one vector
/// and adds them one chunk after another, a chain of dependent adds per entry; here one
/// 8-lane vector per entry, four columns at a time, so eight chains run side by side.
///
/// Panics if [`has_avx2`] is false, `fan_out` is not 1 or 2, or a slice is too short.
pub(super) fn narrow(
    w: &[f32],
    x: &[f32],
    z: &mut [f32],
    (fan_in, fan_out, n): (usize, usize, usize),
) {
    assert!(has_avx2() && (1..=2).contains(&fan_out));
    assert!(w.len() >= fan_in * fan_out && x.len() >= fan_in * n && z.len() >= fan_out * n);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 checked above; the asserts keep every column `j < n` of `x` and `z` and
    // every row of `w` inside its slice.
    unsafe {
        x86::narrow(w, x, z, (fan_in, fan_out, n));
    }
}

/// `∂L/∂W = Δ·Xᵀ` for a layer with one or two outputs: `gw` row-major `fan_out × fan_in`,
/// `delta` (`fan_out × n`) and `x` (`fan_in × n`) column-major, each entry the sum over the
/// samples in order from `+0` of the separately rounded products `δ_j · x_j`: the bits of
/// `mlp::weight_grad_narrow`, which adds each sample's product into `gw` in memory (a chain
/// through the store of every entry); here the sums stay in registers, 32 entries a pass.
///
/// Panics if [`has_avx2`] is false, `fan_out` is not 1 or 2, or a slice is too short.
pub(super) fn narrow_weight_grad(
    delta: &[f32],
    x: &[f32],
    gw: &mut [f32],
    (fan_in, fan_out, n): (usize, usize, usize),
) {
    assert!(has_avx2() && (1..=2).contains(&fan_out));
    assert!(delta.len() >= fan_out * n && x.len() >= fan_in * n && gw.len() >= fan_in * fan_out);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 checked above; the asserts keep every access inside its slice.
    unsafe {
        x86::narrow_weight_grad(delta, x, gw, (fan_in, fan_out, n));
    }
}

/// `wt[i·fan_out + o] = w[o·fan_in + i]`: the row-major `fan_out × fan_in` weights written
/// column-major, the layout [`product`] reads `A` in. Eight-by-eight blocks through AVX2
/// registers where the CPU has AVX2 (a copy: no value changes), the rest one at a time.
///
/// Panics if a slice is too short.
pub(super) fn transpose(w: &[f32], wt: &mut [f32], fan_in: usize, fan_out: usize) {
    assert!(w.len() >= fan_in * fan_out && wt.len() >= fan_in * fan_out);
    let (rows8, cols8) = (fan_out / 8 * 8, fan_in / 8 * 8);
    #[cfg(target_arch = "x86_64")]
    let blocked = if has_avx2() {
        // SAFETY: AVX2 checked; every block lies inside both `fan_out × fan_in` matrices.
        unsafe { x86::transpose_blocks(w, wt, fan_in, fan_out) };
        true
    } else {
        false
    };
    #[cfg(not(target_arch = "x86_64"))]
    let blocked = false;
    // What the blocks left: the last `fan_in mod 8` columns, then the last `fan_out mod 8`
    // rows (everything without AVX2).
    let (rows8, cols8) = if blocked { (rows8, cols8) } else { (0, 0) };
    for o in 0..fan_out {
        for i in cols8..fan_in {
            wt[i * fan_out + o] = w[o * fan_in + i];
        }
    }
    for o in rows8..fan_out {
        for i in 0..cols8 {
            wt[i * fan_out + o] = w[o * fan_in + i];
        }
    }
}

/// The kernel's builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Build {
    Avx2,
    Avx512,
}

impl Build {
    /// AVX-512 when the CPU has it and `m` takes more than one 8-row vector, else AVX2.
    fn fastest(m: usize) -> Self {
        #[cfg(target_arch = "x86_64")]
        if m > 8 && std::arch::is_x86_feature_detected!("avx512f") {
            return Self::Avx512;
        }
        let _ = m;
        Self::Avx2
    }
}

/// `Z = A·X` on a given build after checking every bound: `A` column-major `m × k`, `X` `k × n`
/// (row-major when `x_rows`, else column-major), `Z` column-major `m × n`.
fn checked(
    build: Build,
    a: &[f32],
    x: &[f32],
    z: &mut [f32],
    (m, k, n): (usize, usize, usize),
    x_rows: bool,
    epilogue: Epilogue<'_>,
) {
    assert!(applies(m, k), "small_gemm: sizes or CPU not supported");
    assert!(n > 0 && a.len() >= m * k && x.len() >= k * n && z.len() >= m * n);
    if let Epilogue::Bias(b, act) = epilogue {
        assert!(b.len() >= m && matches!(act, Activation::Identity | Activation::Relu));
    }
    product_on(build, a, x, z, (m, k, n), x_rows, epilogue);
}

/// The kernel on a given build; the caller has checked [`applies`], the slices' lengths and,
/// for AVX-512, the CPU.
fn product_on(
    build: Build,
    a: &[f32],
    x: &[f32],
    z: &mut [f32],
    (m, k, n): (usize, usize, usize),
    x_rows: bool,
    epilogue: Epilogue<'_>,
) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `applies` checked AVX2 and FMA on this CPU, and `Build::Avx512` is only chosen
    // (by `fastest`, or by the tests after the same check) where the CPU has AVX-512F; the
    // caller's asserts keep every access (`a[..m·k]`, `x[..k·n]`, `z[..m·n]`, `b[..m]`) inside
    // its slice, and the last vector's rows past `m` are masked; `Epilogue::Backprop` comes
    // from `input_grad_backprop`, whose asserts and borrow cover `y[..m·n]` and
    // `bias_grad[..m]`.
    unsafe {
        match build {
            Build::Avx2 => x86::product(a, x, z, (m, k, n), x_rows, epilogue),
            Build::Avx512 => x86::product512(a, x, z, (m, k, n), x_rows, epilogue),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (build, a, x, z, m, k, n, x_rows, epilogue);
        unreachable!("small_gemm::applies is false off x86_64");
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::Epilogue;
    use gene_core::Activation;

    /// AVX2's lane mask of the first `t` rows (`t < 8`).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mask256(t: usize) -> __m256i {
        _mm256_cmpgt_epi32(
            _mm256_set1_epi32(t as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        )
    }

    /// `p[..t]`, the other lanes 0; lanes past `t` are not read (no fault).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn load256(p: *const f32, mask: __m256i) -> __m256 {
        // SAFETY: the caller's: the rows the mask enables are inside the slice.
        unsafe { _mm256_maskload_ps(p, mask) }
    }

    /// `p[..t] = v[..t]`; lanes past `t` are not written.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn store256(p: *mut f32, mask: __m256i, v: __m256) {
        // SAFETY: as in `load256`.
        unsafe { _mm256_maskstore_ps(p, mask, v) }
    }

    /// `y > 0 ? v : +0` per lane (NaN `y` gives +0), as `derivative_from_output`'s ReLU.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn relu_by256(v: __m256, y: __m256) -> __m256 {
        _mm256_and_ps(v, _mm256_cmp_ps::<_CMP_GT_OQ>(y, _mm256_setzero_ps()))
    }

    /// As [`relu_by256`], 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn relu_by512(v: __m512, y: __m512) -> __m512 {
        _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(y, _mm512_setzero_ps()), v)
    }

    /// AVX-512's lane mask of the first `t` rows (`t < 16`).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn mask512(t: usize) -> __mmask16 {
        ((1u32 << t) - 1) as __mmask16
    }

    /// As [`load256`], 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn load512(p: *const f32, mask: __mmask16) -> __m512 {
        // SAFETY: as in `load256`; masked-off lanes are fault-suppressed.
        unsafe { _mm512_maskz_loadu_ps(mask, p) }
    }

    /// As [`store256`], 16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn store512(p: *mut f32, mask: __mmask16, v: __m512) {
        // SAFETY: as in `store256`.
        unsafe { _mm512_mask_storeu_ps(p, mask, v) }
    }

    /// The sum of `v`'s eight lanes in `mlp::dot`'s order: `((v0 + v4) + (v1 + v5)) + ((v2 +
    /// v6) + (v3 + v7))`, every add's left operand the one written first.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn dot_order_sum(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        // [s1, s0, s3, s2]: lanes 0 and 2 of `t` are s0 + s1 and s2 + s3.
        let t = _mm_add_ps(s, _mm_shuffle_ps::<0b1011_0001>(s, s));
        _mm_cvtss_f32(_mm_add_ss(t, _mm_movehl_ps(t, t)))
    }

    /// Columns `j0 .. j0 + S` of the narrow product (`O` outputs), as [`super::narrow`].
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn narrow_cols<const O: usize, const S: usize>(
        w: *const f32,
        x: *const f32,
        z: *mut f32,
        fan_in: usize,
        j0: usize,
    ) {
        let chunks = fan_in / 8;
        let mut acc = [[_mm256_setzero_ps(); S]; O];
        for c in 0..chunks {
            for (o, acc) in acc.iter_mut().enumerate() {
                // SAFETY (here and below): the caller's: row `o < O` of `w` and columns
                // `j0 + s < n` of `x` and `z` are inside their slices, and `8c + 8 ≤ fan_in`.
                let wv = unsafe { _mm256_loadu_ps(w.add(o * fan_in + 8 * c)) };
                for (s, a) in acc.iter_mut().enumerate() {
                    let xv = unsafe { _mm256_loadu_ps(x.add((j0 + s) * fan_in + 8 * c)) };
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(wv, xv));
                }
            }
        }
        for (o, acc) in acc.iter().enumerate() {
            for (s, a) in acc.iter().enumerate() {
                let mut sum = dot_order_sum(*a);
                for l in 8 * chunks..fan_in {
                    sum += unsafe { *w.add(o * fan_in + l) * *x.add((j0 + s) * fan_in + l) };
                }
                unsafe { *z.add((j0 + s) * O + o) = sum };
            }
        }
    }

    /// [`super::narrow`] after its checks.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn narrow(
        w: &[f32],
        x: &[f32],
        z: &mut [f32],
        (fan_in, fan_out, n): (usize, usize, usize),
    ) {
        let (w, x, zp) = (w.as_ptr(), x.as_ptr(), z.as_mut_ptr());
        let mut j = 0;
        // SAFETY: the caller's bounds, columns `j .. j + 4` (then `j`) below `n`.
        unsafe {
            while j + 4 <= n {
                if fan_out == 1 {
                    narrow_cols::<1, 4>(w, x, zp, fan_in, j);
                } else {
                    narrow_cols::<2, 4>(w, x, zp, fan_in, j);
                }
                j += 4;
            }
            while j < n {
                if fan_out == 1 {
                    narrow_cols::<1, 1>(w, x, zp, fan_in, j);
                } else {
                    narrow_cols::<2, 1>(w, x, zp, fan_in, j);
                }
                j += 1;
            }
        }
    }

    /// Entries `i0 .. i0 + 8C` of every row of [`super::narrow_weight_grad`] (`O` rows).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn narrow_wgrad_block<const O: usize, const C: usize>(
        delta: *const f32,
        x: *const f32,
        gw: *mut f32,
        (fan_in, n): (usize, usize),
        i0: usize,
    ) {
        let mut acc = [[_mm256_setzero_ps(); C]; O];
        for j in 0..n {
            // SAFETY (here and below): the caller's: sample `j < n`, entries `i0 + 8C ≤ fan_in`,
            // rows `o < O = fan_out`.
            let xv: [__m256; C] =
                std::array::from_fn(|c| unsafe { _mm256_loadu_ps(x.add(j * fan_in + i0 + 8 * c)) });
            for (o, acc) in acc.iter_mut().enumerate() {
                let d = _mm256_set1_ps(unsafe { *delta.add(j * O + o) });
                for (a, &xv) in acc.iter_mut().zip(&xv) {
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(d, xv));
                }
            }
        }
        for (o, acc) in acc.iter().enumerate() {
            for (c, &a) in acc.iter().enumerate() {
                unsafe { _mm256_storeu_ps(gw.add(o * fan_in + i0 + 8 * c), a) };
            }
        }
    }

    /// [`super::narrow_weight_grad`] after its checks.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn narrow_weight_grad(
        delta: &[f32],
        x: &[f32],
        gw: &mut [f32],
        (fan_in, fan_out, n): (usize, usize, usize),
    ) {
        let (dp, xp, gp) = (delta.as_ptr(), x.as_ptr(), gw.as_mut_ptr());
        let mut i0 = 0;
        // SAFETY: the caller's bounds; each block's entries lie below `fan_in`.
        unsafe {
            while i0 + 32 <= fan_in {
                if fan_out == 1 {
                    narrow_wgrad_block::<1, 4>(dp, xp, gp, (fan_in, n), i0);
                } else {
                    narrow_wgrad_block::<2, 4>(dp, xp, gp, (fan_in, n), i0);
                }
                i0 += 32;
            }
            while i0 + 8 <= fan_in {
                if fan_out == 1 {
                    narrow_wgrad_block::<1, 1>(dp, xp, gp, (fan_in, n), i0);
                } else {
                    narrow_wgrad_block::<2, 1>(dp, xp, gp, (fan_in, n), i0);
                }
                i0 += 8;
            }
        }
        // The last `fan_in mod 8` entries one at a time, in the same order.
        for o in 0..fan_out {
            for i in i0..fan_in {
                let mut g = 0.0f32;
                for j in 0..n {
                    g += delta[j * fan_out + o] * x[j * fan_in + i];
                }
                gw[o * fan_in + i] = g;
            }
        }
    }

    /// The full 8 × 8 blocks of [`super::transpose`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn transpose_blocks(
        w: &[f32],
        wt: &mut [f32],
        fan_in: usize,
        fan_out: usize,
    ) {
        let (wp, tp) = (w.as_ptr(), wt.as_mut_ptr());
        for o0 in (0..fan_out / 8 * 8).step_by(8) {
            for i0 in (0..fan_in / 8 * 8).step_by(8) {
                // SAFETY: rows o0 .. o0 + 8 ≤ fan_out, columns i0 .. i0 + 8 ≤ fan_in of `w`, and
                // the transposed block of `wt`, inside the caller's checked lengths.
                unsafe {
                    let r: [__m256; 8] =
                        std::array::from_fn(|k| _mm256_loadu_ps(wp.add((o0 + k) * fan_in + i0)));
                    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
                    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
                    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
                    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
                    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
                    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
                    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
                    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
                    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                    let u1 = _mm256_shuffle_ps::<0xee>(t0, t2);
                    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                    let u3 = _mm256_shuffle_ps::<0xee>(t1, t3);
                    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                    let u5 = _mm256_shuffle_ps::<0xee>(t4, t6);
                    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                    let u7 = _mm256_shuffle_ps::<0xee>(t5, t7);
                    let c = [
                        _mm256_permute2f128_ps::<0x20>(u0, u4),
                        _mm256_permute2f128_ps::<0x20>(u1, u5),
                        _mm256_permute2f128_ps::<0x20>(u2, u6),
                        _mm256_permute2f128_ps::<0x20>(u3, u7),
                        _mm256_permute2f128_ps::<0x31>(u0, u4),
                        _mm256_permute2f128_ps::<0x31>(u1, u5),
                        _mm256_permute2f128_ps::<0x31>(u2, u6),
                        _mm256_permute2f128_ps::<0x31>(u3, u7),
                    ];
                    for (k, v) in c.into_iter().enumerate() {
                        _mm256_storeu_ps(tp.add((i0 + k) * fan_out + o0), v);
                    }
                }
            }
        }
    }

    /// One build of the kernel: `$product` over tiles of `$tile`, for the target features
    /// `$feature`, with vectors `$v` of `$lanes` rows and up to `$cols` columns a tile (the
    /// list, largest first). A tile is `R ≤ 2` vectors × `C` columns of accumulators; per `l`
    /// it loads `R` vectors of `A` and broadcasts `C` entries of `X`. The rows past the last
    /// full vector form a tile of one masked vector (`MASKED`). Per entry: one FMA chain along
    /// `k` from +0, the store's `+ 0` (matrixmultiply's `1·ab + 0`: −0 becomes +0), then the
    /// epilogue: the fused bias and ReLU (`max(v, 0)` gives its second operand, 0, for NaN and
    /// zeros, as `activate`'s `v > 0 ? v : 0`), or the stored sum added. The builds differ only
    /// in width, so in no bit.
    macro_rules! build {
        ($product:ident, $tile:ident, $feature:literal, $v:ty, $mask:ty, $lanes:literal,
         [$($cols:literal),+], $zero:ident, $load:ident, $splat:ident, $fma:ident, $add:ident,
         $max:ident, $store:ident, $mask_of:ident, $mload:ident, $mstore:ident,
         $relu_by:ident) => {
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $product(
                a: &[f32],
                x: &[f32],
                z: &mut [f32],
                (m, k, n): (usize, usize, usize),
                x_rows: bool,
                epilogue: Epilogue<'_>,
            ) {
                const MAX_COLS: usize = [$($cols),+][0];
                let (full, tail) = (m / $lanes, m % $lanes);
                let mask = $mask_of(tail);
                macro_rules! tiles {
                    ($r:literal, $masked:literal, $c:expr, $at:expr) => {
                        if x_rows {
                            match $c {
                                $($cols => $tile::<$r, $cols, true, $masked>(
                                    a, x, z, (m, k, n), $at, epilogue, mask),)+
                                _ => unreachable!(),
                            }
                        } else {
                            match $c {
                                $($cols => $tile::<$r, $cols, false, $masked>(
                                    a, x, z, (m, k, n), $at, epilogue, mask),)+
                                _ => unreachable!(),
                            }
                        }
                    };
                }
                let mut j = 0;
                while j < n {
                    let cols = MAX_COLS.min(n - j);
                    let mut r = 0;
                    // SAFETY: the caller's bounds; each tile is rows `lanes·r .. lanes·(r +
                    // rows)` (the masked one: `lanes·full .. m`) of columns `j .. j + cols`,
                    // inside `m × n`, and reads `A`'s rows of it and `X`'s columns.
                    unsafe {
                        while r < full {
                            if full - r >= 2 {
                                tiles!(2, false, cols, (r, j));
                                r += 2;
                            } else {
                                tiles!(1, false, cols, (r, j));
                                r += 1;
                            }
                        }
                        if tail > 0 {
                            tiles!(1, true, cols, (full, j));
                        }
                    }
                    j += cols;
                }
            }

            /// Rows `lanes·r0 .. lanes·(r0 + R)` of columns `j0 .. j0 + C` of `Z` (only the
            /// rows `mask` enables of the one vector when `MASKED`); `X` row-major when `XR`.
            /// Never inlined: each of the 108 instances (builds × `R` × `C` × `XR` × `MASKED`)
            /// is compiled once as its own function, where inlining them all into the driver
            /// made one huge function: rebuilding gene-host, gene-ffi and the targets in
            /// `cargo fuzz build` (optimised, sanitised, one codegen unit) took 812 s with
            /// them inlined and 251 s without. A call per tile is nothing beside its FMAs.
            #[inline(never)]
            #[target_feature(enable = $feature)]
            #[allow(clippy::too_many_arguments)]
            unsafe fn $tile<const R: usize, const C: usize, const XR: bool, const MASKED: bool>(
                a: &[f32],
                x: &[f32],
                z: &mut [f32],
                (m, k, n): (usize, usize, usize),
                (r0, j0): (usize, usize),
                epilogue: Epilogue<'_>,
                mask: $mask,
            ) {
                let (a, x, zp) = (a.as_ptr(), x.as_ptr(), z.as_mut_ptr());
                let mut acc: [[$v; C]; R] = [[$zero(); C]; R];
                for l in 0..k {
                    let mut av: [$v; R] = [$zero(); R];
                    for (r, v) in av.iter_mut().enumerate() {
                        // SAFETY: rows lanes·(r0 + r) .. (the enabled ones when masked) < m,
                        // column l < k of `A`.
                        *v = unsafe {
                            let p = a.add(l * m + $lanes * (r0 + r));
                            if MASKED { $mload(p, mask) } else { $load(p) }
                        };
                    }
                    for c in 0..C {
                        // SAFETY: entry (l < k, j0 + c < n) of the `k × n` `X`.
                        let xv = $splat(unsafe {
                            if XR { *x.add(l * n + j0 + c) } else { *x.add((j0 + c) * k + l) }
                        });
                        for r in 0..R {
                            acc[r][c] = $fma(av[r], xv, acc[r][c]);
                        }
                    }
                }
                let zero = $zero();
                for r in 0..R {
                    let row = $lanes * (r0 + r);
                    if let Epilogue::Backprop { y, relu, bias_grad } = epilogue {
                        // SAFETY: rows row .. row + lanes (the enabled ones when masked) of
                        // columns j0 .. j0 + C of `Z` and `y` (`y.len() ≥ m·n`), and of
                        // `bias_grad` (`m` values, borrowed for the call by the caller).
                        unsafe {
                            let gp = bias_grad.add(row);
                            let mut g = if MASKED { $mload(gp, mask) } else { $load(gp) };
                            for c in 0..C {
                                let at = (j0 + c) * m + row;
                                let mut v = $add(acc[r][c], zero);
                                if relu {
                                    let yp = y.as_ptr().add(at);
                                    let yv = if MASKED { $mload(yp, mask) } else { $load(yp) };
                                    v = $relu_by(v, yv);
                                }
                                g = $add(g, v);
                                if MASKED { $mstore(zp.add(at), mask, v) } else { $store(zp.add(at), v) }
                            }
                            if MASKED { $mstore(gp, mask, g) } else { $store(gp, g) }
                        }
                        continue;
                    }
                    for c in 0..C {
                        // SAFETY: rows row .. row + lanes (the enabled ones when masked) of
                        // column j0 + c of the `m × n` `Z`, and of `b` (`b.len() ≥ m`).
                        unsafe {
                            let p = zp.add((j0 + c) * m + row);
                            let mut v = $add(acc[r][c], zero);
                            match epilogue {
                                Epilogue::Store => {}
                                Epilogue::Bias(b, act) => {
                                    let bp = b.as_ptr().add(row);
                                    v = $add(v, if MASKED { $mload(bp, mask) } else { $load(bp) });
                                    if act == Activation::Relu {
                                        v = $max(v, zero);
                                    }
                                }
                                Epilogue::Accumulate => {
                                    v = $add(v, if MASKED { $mload(p, mask) } else { $load(p) });
                                }
                                Epilogue::Backprop { .. } => unreachable!("handled above"),
                            }
                            if MASKED { $mstore(p, mask, v) } else { $store(p, v) }
                        }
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
        __m256i,
        8,
        [6, 5, 4, 3, 2, 1],
        _mm256_setzero_ps,
        _mm256_loadu_ps,
        _mm256_set1_ps,
        _mm256_fmadd_ps,
        _mm256_add_ps,
        _mm256_max_ps,
        _mm256_storeu_ps,
        mask256,
        load256,
        store256,
        relu_by256
    );
    // AVX-512: 2 × 12 accumulators, 2 loads and 12 broadcasts per 24 FMAs, 27 of the 32
    // registers.
    build!(
        product512,
        tile512,
        "avx512f",
        __m512,
        __mmask16,
        16,
        [12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1],
        _mm512_setzero_ps,
        _mm512_loadu_ps,
        _mm512_set1_ps,
        _mm512_fmadd_ps,
        _mm512_add_ps,
        _mm512_max_ps,
        _mm512_storeu_ps,
        mask512,
        load512,
        store512,
        relu_by512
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

    fn values(len: usize, rng: &mut rand_pcg::Pcg64Mcg) -> Vec<f32> {
        (0..len).map(|_| value(rng)).collect()
    }

    /// The entry as the kernels define it: one FMA chain along `k` from +0, the store's `+ 0`,
    /// then `+ b` and ReLU (`v > 0 ? v : 0`). `x` is column-major `k × n`.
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

    /// matrixmultiply's `c ← a·b` (`β = 0`) with any strides, as `Mlp`'s gemm calls it.
    #[allow(clippy::too_many_arguments)]
    fn sgemm(
        (m, k, n): (usize, usize, usize),
        a: &[f32],
        (rsa, csa): (usize, usize),
        b: &[f32],
        (rsb, csb): (usize, usize),
        c: &mut [f32],
        (rsc, csc): (usize, usize),
    ) {
        assert!(a.len() > (m - 1) * rsa + (k - 1) * csa);
        assert!(b.len() > (k - 1) * rsb + (n - 1) * csb);
        assert!(c.len() > (m - 1) * rsc + (n - 1) * csc);
        // SAFETY: the asserts keep every strided access inside its slice.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                rsa as isize,
                csa as isize,
                b.as_ptr(),
                rsb as isize,
                csb as isize,
                0.0,
                c.as_mut_ptr(),
                rsc as isize,
                csc as isize,
            );
        }
    }

    /// AVX2, and AVX-512 where [`Build::fastest`] would choose it or the CPU has it at all
    /// (every build must give the same bits at every `m`).
    fn builds() -> Vec<Build> {
        let mut b = vec![Build::Avx2];
        if std::arch::is_x86_feature_detected!("avx512f") {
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
        for m in [1, 3, 5, 8, 10, 14, 16, 24, 32, 37, 48, 64, 128] {
            for k in [1, 2, 3, 14, 48, 64, 255, 256] {
                for n in [1, 5, 6, 7, 11, 12, 13, 25, 100] {
                    let a = values(m * k, &mut rng);
                    let x = values(k * n, &mut rng);
                    let b = values(m, &mut rng);
                    // matrixmultiply, as `Mlp` calls it where this kernel does not apply.
                    let mut mm = vec![f32::NAN; m * n];
                    sgemm((m, k, n), &a, (1, m), &x, (1, k), &mut mm, (1, m));
                    let plain = reference(&a, &x, (m, k, n), None);
                    assert_eq!(
                        bits(&plain),
                        bits(&mm),
                        "reference vs matrixmultiply, {m}×{k}×{n}"
                    );
                    for build in builds() {
                        for bias in [
                            None,
                            Some((&b[..], Activation::Identity)),
                            Some((&b[..], Activation::Relu)),
                        ] {
                            let epilogue = match bias {
                                Some((b, act)) => Epilogue::Bias(b, act),
                                None => Epilogue::Store,
                            };
                            // Guard values past the end: masked rows must not be written.
                            let mut z = vec![f32::NAN; m * n + 1];
                            z[m * n] = 7.0;
                            product_on(build, &a, &x, &mut z, (m, k, n), false, epilogue);
                            let want = reference(&a, &x, (m, k, n), bias);
                            assert_eq!(
                                bits(&z[..m * n]),
                                bits(&want),
                                "{build:?} {m}×{k}×{n} {:?}",
                                bias.map(|b| b.1)
                            );
                            assert_eq!(z[m * n], 7.0, "{build:?} {m}×{k}×{n}: wrote past Z");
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

    /// The weight gradient as `Mlp` computed it with matrixmultiply: `gw` row-major
    /// (`fan_out × fan_in`) `= Δ·Xᵀ`, `Δ` column-major and `Xᵀ` the input read row-major.
    #[test]
    fn weight_grad_gives_matrixmultiplys_bits_for_any_batch() {
        if !applies(8, 1) {
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
        for (fan_in, fan_out) in [
            (1, 3),
            (5, 32),
            (14, 64),
            (32, 10),
            (37, 32),
            (48, 64),
            (64, 64),
            (64, 1),
        ] {
            for n in [1, 2, 13, 16, 255, 256, 257, 300, 512, 1000, 1024] {
                let x = values(fan_in * n, &mut rng);
                let delta = values(fan_out * n, &mut rng);
                let mut want = vec![f32::NAN; fan_in * fan_out];
                sgemm(
                    (fan_out, n, fan_in),
                    &delta,
                    (1, fan_out),
                    &x,
                    (fan_in, 1),
                    &mut want,
                    (fan_in, 1),
                );
                let mut gw = vec![f32::NAN; fan_in * fan_out + 1];
                gw[fan_in * fan_out] = 7.0;
                weight_grad(&delta, &x, &mut gw, (fan_in, fan_out, n));
                assert_eq!(
                    bits(&gw[..fan_in * fan_out]),
                    bits(&want),
                    "{fan_in} -> {fan_out}, batch {n}"
                );
                assert_eq!(gw[fan_in * fan_out], 7.0, "wrote past gw");
                // And both builds, one block at a time, as `weight_grad` cuts them.
                for build in builds() {
                    let mut g = vec![f32::NAN; fan_in * fan_out];
                    let mut done = 0;
                    while done < n {
                        let k = MAX_K.min(n - done);
                        let e = if done == 0 {
                            Epilogue::Store
                        } else {
                            Epilogue::Accumulate
                        };
                        product_on(
                            build,
                            &x[done * fan_in..],
                            &delta[done * fan_out..],
                            &mut g,
                            (fan_in, k, fan_out),
                            true,
                            e,
                        );
                        done += k;
                    }
                    assert_eq!(
                        bits(&g),
                        bits(&want),
                        "{build:?} {fan_in} -> {fan_out}, {n}"
                    );
                }
            }
        }
    }

    /// The fused backpropagation epilogue against the plain product followed by the scalar
    /// derivative scaling and in-order bias sums of `Mlp`'s `scale_by_derivative_and_sum`.
    #[test]
    fn input_grad_backprop_gives_the_bits_of_the_product_then_the_scaling() {
        if !applies(8, 1) {
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(13);
        for m in [3, 8, 10, 14, 16, 32, 37, 64] {
            for k in [1, 5, 32, 64] {
                for n in [1, 7, 13, 100] {
                    let a = values(m * k, &mut rng);
                    let x = values(k * n, &mut rng);
                    // Outputs of a ReLU layer: zeros of both signs, positives, a NaN now and then.
                    let mut y: Vec<f32> =
                        values(m * n, &mut rng).iter().map(|v| v.max(0.0)).collect();
                    y[(7 * m) % (m * n)] = f32::NAN;
                    y[0] = -0.0;
                    for relu in [false, true] {
                        let plain = reference(&a, &x, (m, k, n), None);
                        let mut want = plain.clone();
                        let mut want_gb = vec![0.0f32; m];
                        for j in 0..n {
                            for i in 0..m {
                                let d = &mut want[j * m + i];
                                // `derivative_from_output`'s ReLU: kept only where `y > 0`.
                                let keep = y[j * m + i] > 0.0;
                                if relu && !keep {
                                    *d = 0.0;
                                }
                                want_gb[i] += *d;
                            }
                        }
                        for build in builds() {
                            let mut z = vec![f32::NAN; m * n];
                            let mut gb = vec![f32::NAN; m + 1];
                            gb[m] = 7.0;
                            let epilogue = Epilogue::Backprop {
                                y: &y,
                                relu,
                                bias_grad: gb.as_mut_ptr(),
                            };
                            gb[..m].fill(0.0);
                            product_on(build, &a, &x, &mut z, (m, k, n), false, epilogue);
                            assert_eq!(bits(&z), bits(&want), "{build:?} {m}×{k}×{n} relu {relu}");
                            assert_eq!(
                                bits(&gb[..m]),
                                bits(&want_gb),
                                "{build:?} {m}×{k}×{n} relu {relu}: bias sums"
                            );
                            assert_eq!(gb[m], 7.0, "wrote past the bias gradient");
                        }
                        let mut z = vec![f32::NAN; m * n];
                        let mut gb = vec![f32::NAN; m];
                        input_grad_backprop(&a, &x, &mut z, (m, k, n), &y, relu, &mut gb);
                        assert_eq!(bits(&z), bits(&want));
                        assert_eq!(bits(&gb), bits(&want_gb));
                    }
                }
            }
        }
    }

    #[test]
    fn relu_of_nan_and_of_negative_zero_is_positive_zero_in_both_builds() {
        if !applies(16, 1) {
            return;
        }
        for m in [16, 13] {
            let (k, n) = (1, 3);
            let a = vec![1.0f32; m];
            let x = [f32::NAN, -0.0, -1.0];
            let b = vec![0.0f32; m];
            for build in builds() {
                let mut z = vec![1.0f32; m * n];
                product(&a, &x, &mut z, (m, k, n), Some((&b, Activation::Relu)));
                assert!(z.iter().all(|v| v.to_bits() == 0), "product: {z:?}");
                z.fill(1.0);
                product_on(
                    build,
                    &a,
                    &x,
                    &mut z,
                    (m, k, n),
                    false,
                    Epilogue::Bias(&b, Activation::Relu),
                );
                assert!(z.iter().all(|v| v.to_bits() == 0), "{build:?}: {z:?}");
            }
        }
    }

    #[test]
    fn narrow_gives_the_bits_of_the_scalar_dot() {
        if !has_avx2() {
            eprintln!("no AVX2 on this CPU: nothing to check");
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(17);
        for fan_in in [1, 2, 7, 8, 9, 15, 16, 17, 48, 63, 64, 65, 100] {
            for fan_out in [1, 2] {
                for n in [1, 2, 3, 4, 5, 7, 8, 9, 1024] {
                    let w = values(fan_in * fan_out, &mut rng);
                    let mut x = values(fan_in * n, &mut rng);
                    // A NaN and an infinity now and then, as a diverged layer would give.
                    if n > 2 {
                        x[fan_in] = f32::NAN;
                        x[2 * fan_in] = f32::INFINITY;
                    }
                    let want: Vec<f32> = (0..n)
                        .flat_map(|j| {
                            let col = &x[j * fan_in..(j + 1) * fan_in];
                            (0..fan_out)
                                .map(|o| {
                                    super::super::mlp::dot(&w[o * fan_in..(o + 1) * fan_in], col)
                                })
                                .collect::<Vec<_>>()
                        })
                        .collect();
                    let mut z = vec![f32::NAN; fan_out * n + 1];
                    z[fan_out * n] = 7.0;
                    narrow(&w, &x, &mut z, (fan_in, fan_out, n));
                    assert_eq!(
                        bits(&z[..fan_out * n]),
                        bits(&want),
                        "{fan_in} -> {fan_out}, {n}"
                    );
                    assert_eq!(z[fan_out * n], 7.0, "wrote past Z");
                }
            }
        }
    }

    #[test]
    fn narrow_weight_grad_gives_the_in_memory_sums_bits() {
        if !has_avx2() {
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(23);
        for fan_in in [1, 7, 8, 9, 14, 31, 32, 33, 48, 64, 70] {
            for fan_out in [1, 2] {
                for n in [1, 2, 5, 256, 1024] {
                    let delta = values(fan_out * n, &mut rng);
                    let x = values(fan_in * n, &mut rng);
                    // The scalar loop of `mlp::weight_grad_narrow`.
                    let mut want = vec![0.0f32; fan_in * fan_out];
                    for j in 0..n {
                        for o in 0..fan_out {
                            let d = delta[j * fan_out + o];
                            for i in 0..fan_in {
                                want[o * fan_in + i] += d * x[j * fan_in + i];
                            }
                        }
                    }
                    let mut gw = vec![f32::NAN; fan_in * fan_out + 1];
                    gw[fan_in * fan_out] = 7.0;
                    narrow_weight_grad(&delta, &x, &mut gw, (fan_in, fan_out, n));
                    assert_eq!(
                        bits(&gw[..fan_in * fan_out]),
                        bits(&want),
                        "{fan_in} -> {fan_out}, {n}"
                    );
                    assert_eq!(gw[fan_in * fan_out], 7.0);
                }
            }
        }
    }

    #[test]
    fn transpose_moves_every_entry() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(19);
        for fan_in in [1, 3, 8, 14, 16, 37, 48, 64] {
            for fan_out in [1, 2, 7, 8, 10, 16, 64, 65] {
                let w = values(fan_in * fan_out, &mut rng);
                let mut wt = vec![f32::NAN; fan_in * fan_out + 1];
                wt[fan_in * fan_out] = 7.0;
                transpose(&w, &mut wt, fan_in, fan_out);
                for o in 0..fan_out {
                    for i in 0..fan_in {
                        assert_eq!(
                            wt[i * fan_out + o].to_bits(),
                            w[o * fan_in + i].to_bits(),
                            "{fan_out} × {fan_in} at ({o}, {i})"
                        );
                    }
                }
                assert_eq!(wt[fan_in * fan_out], 7.0);
            }
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|v| v.to_bits()).collect()
    }
}
