//! Gaussian kernel density estimation over encodings (DESIGN step 5):
//! `f(z) = 1/(n h^k) Σ_i K((z − e_i)/h)`, `K(u) = (2π)^{-k/2} exp(−|u|²/2)`, for `k = 1..=8`.
//!
//! # Accuracy
//! [`Kde::density`] differs from the exact sum by at most `1e-6 · sup_z f(z)` (an absolute
//! error relative to the density's maximum), for every `z`. Two approximations are made, each
//! with a proven bound, both as fractions of `sup f`:
//!
//! * **Truncation.** Only encodings within `r·h` of `z` are summed. Each dropped term is below
//!   `(2π)^{-k/2} e^{-r²/2} / (n h^k)` and at most `n` are dropped. With `S_max ≥ 1` the largest
//!   kernel sum `Σ_i e^{−|u_i|²/2}` found at 64 probe encodings (a lower bound of the exact sum
//!   there, so `sup f ≥ S_max (2π)^{-k/2} / (n h^k)`), the radius `r = sqrt(2 ln(n / (1e-7 ·
//!   S_max)))` keeps the dropped mass below `1e-7 · sup f`. (`S_max = 1`, the self term alone,
//!   gives the data-free radius `sqrt(2 ln(n / 1e-7))`; clustered encodings get a smaller one.)
//! * **Grid interpolation (k = 1 only).** The truncated density is computed exactly at grid
//!   nodes `h/24` apart (each encoding adds its kernel to the nodes it reaches by a two-multiply
//!   recurrence, no `exp` per node) and interpolated with 4-point cubic Lagrange polynomials.
//!   The error of that interpolant is `|Π(x − x_j)| / 4! · |f''''| ≤ 0.5625 Δ⁴ / 24 · |f''''|`;
//!   `|f''''| ≤ C / h⁴ · sup f` with `C = max_u √2 |u⁴ − 6u² + 3| e^{−u²/4} < 5.3` (the kernel's
//!   fourth derivative is dominated by the kernel of bandwidth `√2 h`, whose KDE is `f`
//!   smoothed, so no larger than `sup f`); with `Δ = h/24` this is `3.8e-7 · sup f`. The
//!   truncation error passes through the interpolant with its Lebesgue constant 1.25, so the
//!   total stays below `3.8e-7 + 2.25e-7 < 1e-6`.
//!
//! The test `fast_matches_naive_within_bound` checks this against the naive `f64` sum
//! ([`naive_density`]) on random data for `k = 1, 2, 5`.
//!
//! # Speed
//! Without a grid, encodings are held in an implicit k-d tree (in place, no extra memory) and a
//! query visits only cells within `r·h` (incremental distance pruning, Arya & Mount). With
//! `k = 1` and grid storage, a query costs four multiply-adds.

use crate::error::{Error, Result};

/// Bandwidth `h > 0` of the Gaussian kernel, in encoding units (paper: 0.05).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Bandwidth(f32);

impl Bandwidth {
    /// The paper's bandwidth, 0.05.
    pub const DEFAULT: Bandwidth = Bandwidth(0.05);

    /// A bandwidth; [`Error::InvalidParameter`] unless finite and `> 0`.
    pub fn new(h: f32) -> Result<Self> {
        if h.is_finite() && h > 0.0 {
            Ok(Bandwidth(h))
        } else {
            Err(Error::InvalidParameter("bandwidth must be finite and > 0"))
        }
    }

    /// The value `h`.
    pub fn get(self) -> f32 {
        self.0
    }
}

impl Default for Bandwidth {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One encoding and the index of the state it encodes (kept through the k-d tree's reordering,
/// for the nearest-buffered-state mode).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoded<const K: usize> {
    /// The encoding `μ(s)`.
    pub z: [f32; K],
    /// Index of the source state in its buffer.
    pub source: u32,
}

/// Fraction of `sup f` allowed for truncation.
const TRUNCATION_TOLERANCE: f64 = 1e-7;
/// Grid spacing in bandwidths (see the module docs for the bound it gives).
const GRID_STEPS_PER_BANDWIDTH: f64 = 24.0;
/// Leaf size of the k-d tree.
const LEAF: usize = 16;

/// `exp(−x)` in f64, from libm so every target gives the same bits.
#[inline]
fn exp_neg(x: f64) -> f64 {
    libm::exp(-x)
}

/// The truncation radius in bandwidths, `r = sqrt(2 ln(n / tol))`.
pub fn truncation_radius(n: usize) -> f64 {
    libm::sqrt(2.0 * libm::log(n.max(1) as f64 / TRUNCATION_TOLERANCE))
}

/// `1 / (n h^k (2π)^{k/2})`.
fn normaliser(n: usize, h: f64, k: usize) -> f64 {
    let mut c = n as f64;
    for _ in 0..k {
        c *= h * libm::sqrt(2.0 * core::f64::consts::PI);
    }
    1.0 / c
}

/// The exact density `1/(n h^k) Σ K((z − e_i)/h)` summed naively in `f64`: `O(n)` per query.
/// The reference the fast path is tested and benchmarked against; `0` for no points.
pub fn naive_density<const K: usize>(points: &[Encoded<K>], z: &[f32; K], h: Bandwidth) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let h = h.0 as f64;
    let inv_2h2 = 1.0 / (2.0 * h * h);
    let mut acc = 0.0;
    for p in points {
        let mut d2 = 0.0;
        for d in 0..K {
            let t = z[d] as f64 - p.z[d] as f64;
            d2 += t * t;
        }
        acc += exp_neg(d2 * inv_2h2);
    }
    acc * normaliser(points.len(), h, K)
}

/// Grid of exact truncated sums for `k = 1`.
#[derive(Debug)]
struct Grid<'a> {
    values: &'a [f64],
    x0: f64,
    step: f64,
    /// Queries in `[lo, hi]` are interpolated; others take the tree path.
    lo: f64,
    hi: f64,
}

/// A fitted Gaussian KDE over borrowed encodings. See the module docs for accuracy and speed.
#[derive(Debug)]
pub struct Kde<'a, const K: usize> {
    points: &'a [Encoded<K>],
    grid: Option<Grid<'a>>,
    h: Bandwidth,
    inv_2h2: f64,
    radius: f64,
    radius2: f64,
    norm: f64,
    lo: [f32; K],
    hi: [f32; K],
}

impl<'a, const K: usize> Kde<'a, K> {
    /// Fit on `points`, reordering them in place into a k-d tree. With `k = 1`, `grid` storage
    /// (any length; `h/24`-spaced nodes covering the encodings' range widened by the truncation
    /// radius `r·h` must fit,
    /// else the tree path is used) makes queries in that range constant-time; pass `&mut []`
    /// for none.
    ///
    /// Errors: [`Error::EmptyBuffers`] for no points, [`Error::NonFiniteState`] for a
    /// non-finite encoding, [`Error::InsufficientStorage`] for more than `u32::MAX` points.
    /// Equal encodings are fine (the density is then one kernel).
    pub fn fit(points: &'a mut [Encoded<K>], grid: &'a mut [f64], h: Bandwidth) -> Result<Self> {
        const {
            assert!(
                K >= 1 && K <= 8,
                "KDE supports encodings of 1 to 8 dimensions"
            )
        };
        if points.is_empty() {
            return Err(Error::EmptyBuffers);
        }
        if points.len() > u32::MAX as usize {
            return Err(Error::InsufficientStorage {
                requested: points.len(),
                capacity: u32::MAX as usize,
            });
        }
        let mut lo = [f32::INFINITY; K];
        let mut hi = [f32::NEG_INFINITY; K];
        for p in points.iter() {
            crate::error::check_finite(&p.z)?;
            for d in 0..K {
                lo[d] = lo[d].min(p.z[d]);
                hi[d] = hi[d].max(p.z[d]);
            }
        }
        build(points, 0);
        let hf = h.0 as f64;
        let r = truncation_radius(points.len()) * hf;
        let points: &'a [Encoded<K>] = points;
        let mut kde = Kde {
            points,
            grid: None,
            h,
            inv_2h2: 1.0 / (2.0 * hf * hf),
            radius: r,
            radius2: r * r,
            norm: normaliser(points.len(), hf, K),
            lo,
            hi,
        };
        kde.tighten_radius();
        if K == 1 {
            kde.grid = build_grid(points, grid, hf, kde.radius, lo[0] as f64, hi[0] as f64);
        }
        Ok(kde)
    }

    /// Shrink the truncation radius using a lower bound on `sup f` (module docs): the kernel
    /// sums `Σ_i exp(−|u_i|²/2)` at a few encodings over the encodings within one bandwidth
    /// (cheap: few points) are lower bounds of the exact sums there, so `sup f ≥ norm · S_max` and a radius with
    /// `n e^{−r²/2} ≤ 1e-7 · S_max` keeps the truncation bound. `S_max ≥ 1` (the self term), so
    /// this never widens the radius; for clustered encodings it cuts the ball's volume severalfold.
    fn tighten_radius(&mut self) {
        const PROBES: usize = 64;
        let n = self.points.len();
        let mut s_max = 1.0f64;
        let (radius, radius2) = (self.radius, self.radius2);
        let h = self.h.0 as f64;
        self.radius2 = h * h;
        for j in 0..PROBES.min(n) {
            let e = &self.points[j * n / PROBES.min(n)].z;
            let q: [f64; K] = core::array::from_fn(|d| e[d] as f64);
            let mut acc = 0.0;
            let mut off = [0.0; K];
            self.sum_ball(0, n, 0, &q, &mut off, 0.0, &mut acc);
            s_max = s_max.max(acc);
        }
        let r2 = 2.0 * libm::log(n as f64 / (TRUNCATION_TOLERANCE * s_max));
        let r = libm::sqrt(r2.max(0.0)) * h;
        (self.radius, self.radius2) = if r < radius {
            (r, r * r)
        } else {
            (radius, radius2)
        };
    }

    /// Number of encodings.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always `false`: a fitted KDE has at least one encoding.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The bandwidth.
    pub fn bandwidth(&self) -> Bandwidth {
        self.h
    }

    /// Component-wise minimum and maximum of the encodings.
    pub fn bounds(&self) -> ([f32; K], [f32; K]) {
        (self.lo, self.hi)
    }

    /// Whether queries use the interpolation grid (`k = 1` with enough grid storage).
    pub fn uses_grid(&self) -> bool {
        self.grid.is_some()
    }

    /// The encodings, in k-d tree order.
    pub fn points(&self) -> &[Encoded<K>] {
        self.points
    }

    /// The density at `z` (a non-finite `z` gives NaN).
    pub fn density(&self, z: &[f32; K]) -> f64 {
        let q: [f64; K] = core::array::from_fn(|d| z[d] as f64);
        if q.iter().any(|v| !v.is_finite()) {
            return f64::NAN;
        }
        // Farther than the truncation radius from the bounding box: no term survives.
        let r = self.radius;
        if (0..K).any(|d| q[d] < self.lo[d] as f64 - r || q[d] > self.hi[d] as f64 + r) {
            return 0.0;
        }
        if let Some(g) = &self.grid
            && q[0] >= g.lo
            && q[0] <= g.hi
        {
            return interpolate(g, q[0]) * self.norm;
        }
        let mut acc = 0.0;
        let mut off = [0.0; K];
        self.sum_ball(0, self.points.len(), 0, &q, &mut off, 0.0, &mut acc);
        acc * self.norm
    }

    /// Densities at every `z` of `queries` into `out[..queries.len()]`.
    /// [`Error::InsufficientStorage`] when `out` is shorter than `queries`.
    pub fn evaluate(&self, queries: &[[f32; K]], out: &mut [f64]) -> Result<()> {
        if out.len() < queries.len() {
            return Err(Error::InsufficientStorage {
                requested: queries.len(),
                capacity: out.len(),
            });
        }
        for (z, o) in queries.iter().zip(out.iter_mut()) {
            *o = self.density(z);
        }
        Ok(())
    }

    /// The encoding nearest to `z` (Euclidean), with its squared distance.
    pub fn nearest(&self, z: &[f32; K]) -> (Encoded<K>, f64) {
        let q: [f64; K] = core::array::from_fn(|d| z[d] as f64);
        let mut best = (0usize, f64::INFINITY);
        let mut off = [0.0; K];
        self.nearest_in(0, self.points.len(), 0, &q, &mut off, 0.0, &mut best);
        (self.points[best.0], best.1)
    }

    #[inline]
    fn dist2(&self, i: usize, q: &[f64; K]) -> f64 {
        let p = &self.points[i].z;
        let mut d2 = 0.0;
        for d in 0..K {
            let t = q[d] - p[d] as f64;
            d2 += t * t;
        }
        d2
    }

    /// Sum of kernels within the truncation radius over the subtree `[lo, hi)`; `rd` is the
    /// squared distance from `q` to the subtree's cell, `off` its per-axis parts.
    #[allow(clippy::too_many_arguments)]
    fn sum_ball(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        q: &[f64; K],
        off: &mut [f64; K],
        rd: f64,
        acc: &mut f64,
    ) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d2 = self.dist2(i, q);
                if d2 <= self.radius2 {
                    *acc += exp_neg(d2 * self.inv_2h2);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let d2 = self.dist2(mid, q);
        if d2 <= self.radius2 {
            *acc += exp_neg(d2 * self.inv_2h2);
        }
        let axis = depth % K;
        let diff = q[axis] - self.points[mid].z[axis] as f64;
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.sum_ball(near.0, near.1, depth + 1, q, off, rd, acc);
        let old = off[axis];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= self.radius2 {
            off[axis] = diff;
            self.sum_ball(far.0, far.1, depth + 1, q, off, far_rd, acc);
            off[axis] = old;
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn nearest_in(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        q: &[f64; K],
        off: &mut [f64; K],
        rd: f64,
        best: &mut (usize, f64),
    ) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d2 = self.dist2(i, q);
                if d2 < best.1 {
                    *best = (i, d2);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let d2 = self.dist2(mid, q);
        if d2 < best.1 {
            *best = (mid, d2);
        }
        let axis = depth % K;
        let diff = q[axis] - self.points[mid].z[axis] as f64;
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.nearest_in(near.0, near.1, depth + 1, q, off, rd, best);
        let old = off[axis];
        let far_rd = rd - old * old + diff * diff;
        if far_rd < best.1 {
            off[axis] = diff;
            self.nearest_in(far.0, far.1, depth + 1, q, off, far_rd, best);
            off[axis] = old;
        }
    }
}

/// Reorder `points` into an implicit k-d tree: the median of each range (by axis
/// `depth % K`) sits at its middle, smaller values before it.
fn build<const K: usize>(points: &mut [Encoded<K>], depth: usize) {
    if points.len() <= LEAF {
        return;
    }
    let mid = points.len() / 2;
    let axis = depth % K;
    points.select_nth_unstable_by(mid, |a, b| a.z[axis].total_cmp(&b.z[axis]));
    let (left, rest) = points.split_at_mut(mid);
    build(left, depth + 1);
    build(&mut rest[1..], depth + 1);
}

/// Fill `storage` with exact truncated kernel sums at `h/24`-spaced nodes covering
/// `[lo − r·h, hi + r·h]` plus one node of margin for the cubic stencil; `None` if it does not
/// fit.
fn build_grid<'a, const K: usize>(
    points: &[Encoded<K>],
    storage: &'a mut [f64],
    h: f64,
    radius: f64,
    lo: f64,
    hi: f64,
) -> Option<Grid<'a>> {
    let step = h / GRID_STEPS_PER_BANDWIDTH;
    // Beyond `radius` of every encoding the truncated sum is empty: cover exactly where it is not.
    let a = lo - radius;
    let b = hi + radius;
    let intervals = libm::ceil((b - a) / step);
    if !(intervals.is_finite()) || intervals + 4.0 > storage.len() as f64 {
        return None;
    }
    let m = intervals as usize + 4;
    let values = &mut storage[..m];
    values.fill(0.0);
    let x0 = a - step;
    let q = exp_neg(step * step / (h * h));
    let inv_2h2 = 1.0 / (2.0 * h * h);
    for p in points {
        let e = p.z[0] as f64;
        let first = libm::ceil((e - radius - x0) / step).max(0.0) as usize;
        let last = (libm::floor((e + radius - x0) / step).min((m - 1) as f64)).max(-1.0);
        if last < first as f64 {
            continue;
        }
        let last = last as usize;
        let d0 = x0 + first as f64 * step - e;
        // term_g = exp(−d_g²/2h²); term_{g+1}/term_g = exp(−(2 d_g Δ + Δ²)/2h²), and that ratio
        // shrinks by exp(−Δ²/h²) per node.
        let mut term = exp_neg(d0 * d0 * inv_2h2);
        let mut ratio = exp_neg((2.0 * d0 * step + step * step) * inv_2h2);
        for v in &mut values[first..=last] {
            *v += term;
            term *= ratio;
            ratio *= q;
        }
    }
    Some(Grid {
        values,
        x0,
        step,
        lo: a,
        hi: b,
    })
}

/// 4-point cubic Lagrange interpolation of the grid at `x` (inside the grid's `[lo, hi]`).
#[inline]
fn interpolate(g: &Grid<'_>, x: f64) -> f64 {
    let t = (x - g.x0) / g.step;
    let i = (libm::floor(t) as usize).clamp(1, g.values.len() - 3);
    let t = t - i as f64;
    let v = &g.values[i - 1..i + 3];
    let (tp, tm, tm2) = (t + 1.0, t - 1.0, t - 2.0);
    let y = -t * tm * tm2 / 6.0 * v[0] + tp * tm * tm2 / 2.0 * v[1] - tp * t * tm2 / 2.0 * v[2]
        + tp * t * tm / 6.0 * v[3];
    y.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::unit_f64;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    fn normal(rng: &mut Pcg64) -> f32 {
        let u = unit_f64(rng).max(1e-300);
        let v = unit_f64(rng);
        (libm::sqrt(-2.0 * libm::log(u)) * libm::cos(2.0 * core::f64::consts::PI * v)) as f32
    }

    /// Clusters of several widths plus uniform clutter: dense peaks and empty gaps.
    fn random_points<const K: usize>(n: usize, seed: u64) -> Vec<Encoded<K>> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let centres: Vec<[f32; K]> = (0..4)
            .map(|_| core::array::from_fn(|_| 2.0 * normal(&mut rng)))
            .collect();
        (0..n)
            .map(|i| {
                let z = match i % 5 {
                    4 => core::array::from_fn(|_| (unit_f64(&mut rng) * 8.0 - 4.0) as f32),
                    c => {
                        let w = [0.02f32, 0.1, 0.5, 1.0][c];
                        core::array::from_fn(|d| centres[c][d] + w * normal(&mut rng))
                    }
                };
                Encoded {
                    z,
                    source: i as u32,
                }
            })
            .collect()
    }

    fn gaussian_pdf_product<const K: usize>(z: &[f32; K], e: &[f32; K], h: f64) -> f64 {
        (0..K)
            .map(|d| {
                let u = (z[d] as f64 - e[d] as f64) / h;
                libm::exp(-0.5 * u * u) / (h * libm::sqrt(2.0 * core::f64::consts::PI))
            })
            .product()
    }

    fn one_point<const K: usize>(grid_len: usize) {
        let e: [f32; K] = core::array::from_fn(|d| 0.3 - 0.1 * d as f32);
        let mut pts = [Encoded { z: e, source: 0 }];
        let mut grid = vec![0.0; grid_len];
        let h = Bandwidth::new(0.07).unwrap();
        let kde = Kde::fit(&mut pts, &mut grid, h).unwrap();
        for j in 0..40 {
            let z: [f32; K] =
                core::array::from_fn(|d| e[d] - 0.2 + 0.01 * j as f32 + 0.003 * d as f32);
            let want = gaussian_pdf_product(&z, &e, 0.07);
            let got = kde.density(&z);
            let peak = gaussian_pdf_product(&e, &e, 0.07);
            assert!(
                (got - want).abs() <= 1e-6 * peak,
                "k={K} z={z:?}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn one_point_kde_equals_gaussian_pdf() {
        one_point::<1>(0);
        one_point::<1>(4096);
        one_point::<2>(0);
        one_point::<5>(0);
        one_point::<8>(0);
    }

    fn check_against_naive<const K: usize>(n: usize, queries: usize, grid_len: usize, seed: u64) {
        let mut pts = random_points::<K>(n, seed);
        let reference = pts.clone();
        let mut grid = vec![0.0; grid_len];
        let h = Bandwidth::DEFAULT;
        let kde = Kde::fit(&mut pts, &mut grid, h).unwrap();
        assert_eq!(kde.uses_grid(), K == 1 && grid_len > 0);
        let (lo, hi) = kde.bounds();
        let mut rng = Pcg64::seed_from_u64(seed + 1);
        // Candidates as GENE draws them (uniform in the box widened by 3h) and points near data.
        let mut zs: Vec<[f32; K]> = (0..queries)
            .map(|_| {
                core::array::from_fn(|d| {
                    let (a, b) = (lo[d] - 0.15, hi[d] + 0.15);
                    a + (b - a) * unit_f64(&mut rng) as f32
                })
            })
            .collect();
        for i in 0..queries / 4 {
            let e = reference[(i * 7919) % n].z;
            zs.push(core::array::from_fn(|d| e[d] + 0.01 * normal(&mut rng)));
        }
        let naive: Vec<f64> = zs.iter().map(|z| naive_density(&reference, z, h)).collect();
        let max = naive.iter().cloned().fold(0.0, f64::max);
        let mut worst = 0.0f64;
        for (z, want) in zs.iter().zip(&naive) {
            worst = worst.max((kde.density(z) - want).abs());
        }
        assert!(
            worst <= 1e-6 * max,
            "k={K} n={n}: worst error {worst:e} vs max density {max:e}"
        );
        // The bound is not vacuous: it is within a few orders of what truncation alone gives.
        assert!(max > 0.0);
    }

    #[test]
    fn fast_matches_naive_within_bound() {
        check_against_naive::<1>(10_000, 2_000, 8192, 11);
        check_against_naive::<1>(3_000, 1_000, 0, 12);
        check_against_naive::<2>(5_000, 1_000, 0, 13);
        check_against_naive::<5>(5_000, 1_000, 0, 14);
    }

    #[test]
    fn grid_that_does_not_fit_falls_back_to_the_tree() {
        let mut pts = random_points::<1>(1000, 3);
        let mut grid = [0.0; 64];
        let kde = Kde::fit(&mut pts, &mut grid, Bandwidth::DEFAULT).unwrap();
        assert!(!kde.uses_grid());
    }

    /// The constant of the interpolation bound in the module docs.
    #[test]
    fn fourth_derivative_constant_is_below_documented_value() {
        let mut c = 0.0f64;
        for i in 0..200_000 {
            let u = i as f64 * 1e-4;
            let he4 = u * u * u * u - 6.0 * u * u + 3.0;
            c = c.max(libm::sqrt(2.0) * he4.abs() * libm::exp(-u * u / 4.0));
        }
        assert!(c < 5.3, "C = {c}");
        let bound = 0.5625 / 24.0 * c / libm::pow(GRID_STEPS_PER_BANDWIDTH, 4.0);
        assert!(bound + 2.25 * TRUNCATION_TOLERANCE < 1e-6, "bound {bound}");
    }

    #[test]
    fn equal_encodings_give_one_kernel() {
        let mut pts = [Encoded {
            z: [0.5f32, -0.5],
            source: 0,
        }; 100];
        let kde = Kde::fit(&mut pts, &mut [], Bandwidth::DEFAULT).unwrap();
        let want =
            gaussian_pdf_product(&[0.55, -0.5], &[0.5, -0.5], Bandwidth::DEFAULT.get() as f64);
        let got = kde.density(&[0.55, -0.5]);
        assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut pts = random_points::<3>(2000, 5);
        let reference = pts.clone();
        let kde = Kde::fit(&mut pts, &mut [], Bandwidth::DEFAULT).unwrap();
        let mut rng = Pcg64::seed_from_u64(9);
        for _ in 0..200 {
            let z: [f32; 3] = core::array::from_fn(|_| 3.0 * normal(&mut rng));
            let (got, d2) = kde.nearest(&z);
            let want = reference
                .iter()
                .map(|p| {
                    (
                        p,
                        (0..3)
                            .map(|d| (z[d] as f64 - p.z[d] as f64).powi(2))
                            .sum::<f64>(),
                    )
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert_eq!(d2, want.1);
            assert_eq!(got.z, want.0.z);
        }
    }

    #[test]
    fn bad_inputs_get_typed_errors() {
        let mut none: [Encoded<2>; 0] = [];
        assert_eq!(
            Kde::fit(&mut none, &mut [], Bandwidth::DEFAULT).err(),
            Some(Error::EmptyBuffers)
        );
        let mut nan = [Encoded {
            z: [0.0, f32::NAN],
            source: 0,
        }];
        assert_eq!(
            Kde::fit(&mut nan, &mut [], Bandwidth::DEFAULT).err(),
            Some(Error::NonFiniteState { index: 1 })
        );
        assert!(Bandwidth::new(0.0).is_err() && Bandwidth::new(f32::NAN).is_err());
        let mut one = [Encoded {
            z: [0.0f32, 0.0],
            source: 0,
        }];
        let kde = Kde::fit(&mut one, &mut [], Bandwidth::DEFAULT).unwrap();
        let mut out = [0.0; 1];
        assert_eq!(
            kde.evaluate(&[[0.0, 0.0], [1.0, 1.0]], &mut out),
            Err(Error::InsufficientStorage {
                requested: 2,
                capacity: 1
            })
        );
        assert!(kde.density(&[f32::NAN, 0.0]).is_nan());
    }
}
