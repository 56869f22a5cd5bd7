//! Gaussian kernel density estimation over encodings (DESIGN step 5):
//! `f(z) = 1/(n h^k) Σ_i K((z − e_i)/h)`, `K(u) = (2π)^{-k/2} exp(−|u|²/2)`, for `k = 1..=8`.
//!
//! # Accuracy
//! [`Kde::density`] differs from the exact sum by at most `1e-6 · sup_z f(z)` (an absolute
//! error relative to the density's maximum), for every `z`. Three approximations are made, each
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
//! * **Expansion (collapsed encodings).** See below; its truncation and rounding are held below
//!   `5e-7 · sup f`, so with the tree's truncation the total stays below `6e-7 · sup f`.
//!
//! The tests `fast_matches_naive_within_bound`, `collapsed_encodings_take_the_expansion_within_bound`,
//! `spread_and_clustered_encodings_within_bound` and `wide_collapse_in_eight_dimensions_within_bound`
//! check this against the naive `f64` sum ([`naive_density`]) for `k = 1, 2, 5, 8`.
//!
//! # Speed
//! Without a grid, encodings are held in an implicit k-d tree (in place, no extra memory) and a
//! query visits only cells within `r·h` (incremental distance pruning, Arya & Mount). When the
//! tree is the whole method (no grid, no expansion) and the caller lent storage, the tree's top
//! levels also keep their encodings' bounding boxes there (`2k` values a node), and a query
//! skips a subtree whose box lies beyond `r·h`: where the encodings fill a thin set (a VAE's
//! sheet in a wider box) the cells reach far beyond the encodings in them. The box distance is
//! summed in the same order as an encoding's and rounding is monotone, so it is never larger
//! than any of its encodings' distances: the same terms survive, in the same order, with the
//! same bits. Not for collapsed encodings that no expansion takes (the planner's test below:
//! a typical candidate within `r·h` of a quarter of them or more): a query then reaches nearly
//! every cell, and the boxes pruned little and cost a check per node (measured: the KDE
//! bench's 300-encoding 5-D sheet, 1.3–1.5× slower with them than without). With `k = 1` and
//! grid storage, a query costs four multiply-adds.
//!
//! When the encodings collapse (a β = 1 VAE: the reference 37-D refit's encodings are 3.5
//! bandwidths wide), every candidate is within `r·h` of nearly every encoding and the tree
//! query is the `O(n)` sum. [`Kde::fit`] then uses the storage it is given for a Taylor
//! expansion about the encodings' mean (the improved fast Gauss transform's expansion, Yang,
//! Duraiswami & Gumerov 2003, with one centre, principal axes and two degrees): `O(N)` per
//! encoding to fit and `O(N)` per query, `N` its number of coefficients, independent of `n`.
//!
//! ## The expansion and its bound
//! With `c` the mean and `R` the rotation into principal axes (Jacobi, on the encodings'
//! covariance), write `ξ_i = R(e_i − c)/h`, `η = R(z − c)/h`, `a = |ξ_i|`, `b = |η|`. Then
//! `exp(−|z − e_i|²/2h²) = e^{−b²/2} e^{−a²/2} e^{η·ξ_i}` and
//! `e^{η·ξ} = Π_d Σ_j (η_d ξ_d)^j / j!`. The axes are split into a major group `M` (the first
//! `g` principal axes) and a minor group `m` (the rest); the expansion keeps the multi-indices
//! `α` with `|α_M| ≤ D_M` and `|α_m| ≤ D_m`, so
//! `S(z) ≈ e^{−b²/2} Σ_α C_α η^α`, `C_α = Σ_i e^{−a_i²/2} ξ_i^α / α!`, with
//! `N = C(D_M + g, g) · C(D_m + k − g, k − g)` coefficients ([`expansion_terms`]).
//!
//! *Truncation.* Within a group, `Σ_{|α_G| = j} (η_G ξ_G)^α / α! = t_G^j / j!` with
//! `t_G = η_G · ξ_G`, `|t_G| ≤ a_G b_G` (Cauchy–Schwarz, `a_G = |ξ_G|`, `b_G = |η_G|`), and
//! the remainder of `e^t` after degree `D` is at most `|t|^p/p! · e^{|t|}` with `p = D + 1`
//! (Lagrange). Telescoping the product of the two groups' series, each factor and its partial
//! sum bounded by `e^{|t_G|}`, the error of one encoding's term is at most
//! `e^{−(a² + b²)/2} e^{|t_M| + |t_m|} Σ_G |t_G|^{p_G}/p_G!`
//! `≤ Σ_G (a_G b_G)^{p_G}/p_G! · e^{−(a_G − b_G)²/2}` (using `a² = a_M² + a_m²` and the same for
//! `b`). The function `b ↦ (ab)^p/p! e^{−(a−b)²/2}` is log-concave with its maximum at
//! `b* = (a + √(a² + 4p))/2`, so for every query the error is at most
//! `G_p(a_M) + G_p(a_m)`, `G_p(a) = (a b*)^p/p! · e^{−(b* − a)²/2}` (increasing in `a`). The
//! planner bins each group's radius (`1/31.75` bandwidth per bin, `radius_bin`) and charges
//! every encoding of a bin the bound at the bin's upper edge: the expansion's core is the
//! encodings whose `a_M` and `a_m` fall in bins up to `b_M` and `b_m`, the last bins with
//! `Σ_{b ≤ b_G} count_G(b) · G_{p_G}(edge_b) ≤ n·ε/2` (`n·ε` for one group). Over the core the
//! truncation error is then below `n·ε`, however many core encodings lie near its edge: a
//! budget for the sum, not `ε` for each encoding, so the many encodings well inside pay almost
//! nothing and the few at the edge may take the rest. The other encodings (outliers) keep
//! the exact truncated sum over their own k-d tree.
//!
//! *Parts.* The planner also cuts the encodings into 2 to 8 Voronoi parts (an encoding
//! belongs to the part whose centre is nearest, ties to the lowest index; each part at least
//! 512 encodings) and expands each part about its centre, in the same rotation, with its own
//! plan and core; the outliers of every part share one k-d tree. The centres are k-means
//! centres (`cluster_centres`): the means of equal-count slabs along the first principal
//! axis (cuts at the edges of a 1,024-bin histogram of the first principal coordinate), then
//! 4 Lloyd iterations on an evenly strided sample of about 2,048 encodings. A part's
//! encodings lie closer to its centre on every axis, and the degree the bound below needs
//! grows about as the square of the radii `a` it charges (`G_p(a)` falls like `(a·e/√p)^p`),
//! so each part needs a much lower degree: on a collapse several bandwidths wide, the fit
//! (every core encoding times its part's coefficients) costs a fraction of one expansion's,
//! and a query (every part's coefficients) often too. (Slabs along one axis, the earlier
//! split, shrink one radius of five: the reference 37-D refit's `f0`, 16,000 encodings, took
//! 3 slabs and 38,045 coefficients where 7 k-means parts take 19,383.) Each part gets
//! `n_j · ε` of the truncation budget, so the sum over parts is the single expansion's
//! `n · ε` and the bound below holds unchanged, whatever the partition (each encoding is
//! charged once, in its own part); a query adds the outliers' exact sum and then each part's
//! series, in part order. The split is chosen on the sample (each sampled encoding counting
//! for as many as the stride; below): the cheapest estimated total, one part unless a split
//! is strictly cheaper. Only the chosen split is then planned on every encoding, as the bound
//! needs.
//!
//! *Layout.* The coefficients are stored axis by axis, minor group first, so the fit and the
//! query loop walk the multi-indices as nested loops whose innermost run is the last axis's
//! row. When the last two axes are both major and the expansion holds at least four full blocks
//! (`Plan::blocked`: the reference 37-D refit's plans), the innermost run is instead their
//! block, the pairs `(i, j)` with `i + j ≤ r` in the order `t = i + j`, then `i`: the fit takes
//! each encoding's block `ξ_a^i/i! · ξ_b^j/j!` from a table, and a query its `η_a^i η_b^j`, so
//! the runs are tens of coefficients long instead of a few, and their loop overhead is spread
//! over more work (measured: the collapsed 5-D sheet's evaluation 30 → 20 ms on an AVX2 core).
//!
//! *Budget.* `sup S ≥ S_lb = max(S_max, S(c))`: `S(c) = Σ_i e^{−a_i²/2}` is computed exactly
//! while fitting (it is the kernel sum at the centre, a lower bound of the supremum), less its
//! relative rounding `1e-9`. `ε` is set by `n·(ε + γ + δ) = 5e-7 · S_lb`, where
//! `γ = m·u/(1 − m·u)` (`u = 2⁻⁵³`, `m = n + storage + 2k(D_max + 1) + 4k² + 16`, an upper
//! bound on the length of every product and sum chain) bounds the relative rounding of the
//! coefficients' and the query's sums against `Σ_α |C_α η^α| e^{−b²/2} ≤ Σ_i e^{−(a_i − b)²/2}
//! ≤ n`, and `δ = k·max|RRᵀ − I|` bounds the kernel's change from a rotation that is not
//! exactly orthonormal (`|e^{−(1±δ)x} − e^{−x}| ≤ δ`). No expansion is fitted when `δ > 1e-9`
//! or the budget is not positive. Queries farther than `r + max a_i` bandwidths from `c` skip
//! the expansion (each part's, from its centre): every core encoding is then beyond the
//! truncation radius, which the truncation bound already covers. A result below zero (rounding) is clamped to zero.
//!
//! ## The automatic choice
//! Grid when `k = 1` and the grid fits. Otherwise, with expansion storage (at least
//! [`expansion_len`]`(k, k, 0, 0)` values), [`Kde::fit`] counts the encodings within `r·h` of 16
//! Halton points in the box candidates are drawn from (the encodings' box widened by `3h`):
//! their mean `n_ball` is the exact path's terms per query. Unless `4·n_ball ≥ n` (the
//! collapsed regime: a typical candidate sees a quarter of the encodings or more), the tree is
//! kept. Otherwise, for every split `g`, degrees `D_M, D_m ≤ 40` whose expansion fits the
//! storage, the outliers are counted from the histograms of `a_M` and `a_m`, and the cost is
//! `n·(N + k²)` to fit plus, per query, `N + k² + k + 2·64 + n_out·(n_ball/n)·64` (an exact
//! term costs about 64 coefficient multiply-adds, measured by the bench), with as many queries
//! as encodings (GENE's `|Z| = 10·T` is of the buffer's order). The cheapest plan is taken if
//! it is at least 1.5 times cheaper than `n·n_ball·64`, the exact path's. The choice depends
//! on the encodings only, so it is deterministic (the samples are strided, no random choice);
//! without storage (the firmware's `k = 2`
//! generator, the C sampler unless its caller sets `kde_grid_nodes`) nothing changes.

#[cfg(all(target_arch = "x86_64", not(miri)))]
use crate::cpu::{Isa, isa};
use crate::error::{Error, Result};

/// Bandwidth `h` of the Gaussian kernel, in encoding units (paper: 0.05), always within
/// [`Bandwidth::RANGE`].
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Bandwidth(f32);

impl Bandwidth {
    /// The paper's bandwidth, 0.05.
    pub const DEFAULT: Bandwidth = Bandwidth(0.05);

    /// The bandwidths [`Bandwidth::new`] accepts, `[1e-6, 1e3]` encoding units: the encodings
    /// of a trained VAE span a few units, so below `1e-6` the KDE is a sum of isolated spikes
    /// and above `1e3` it is flat. A model blob's bandwidth outside it is
    /// [`Error::MalformedModel`].
    pub const RANGE: core::ops::RangeInclusive<f32> = 1e-6..=1e3;

    /// A bandwidth; [`Error::InvalidParameter`] unless within [`Bandwidth::RANGE`] (so NaN,
    /// ±inf and `h ≤ 0` are refused).
    pub fn new(h: f32) -> Result<Self> {
        if Self::RANGE.contains(&h) {
            Ok(Bandwidth(h))
        } else {
            Err(Error::InvalidParameter("bandwidth must be in [1e-6, 1e3]"))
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
/// Kernel arguments [`ExpSum`] collects before taking their `exp`s together.
const EXP_BATCH: usize = 32;

/// A running sum `acc + Σ exp(x_i)` that adds the terms in the order they are pushed, as
/// `acc += libm::exp(x)` one at a time would, but takes the `exp`s [`EXP_BATCH`] at a time
/// (`vexp::exp_batch`: the same bits).
struct ExpSum {
    args: [f64; EXP_BATCH],
    len: usize,
    acc: f64,
}

impl ExpSum {
    fn new(acc: f64) -> Self {
        Self {
            args: [0.0; EXP_BATCH],
            len: 0,
            acc,
        }
    }

    #[inline(always)]
    fn push(&mut self, x: f64) {
        self.args[self.len] = x;
        self.len += 1;
        if self.len == EXP_BATCH {
            self.flush();
        }
    }

    #[inline(never)]
    fn flush(&mut self) {
        let mut vals = [0.0f64; EXP_BATCH];
        let args = &self.args[..self.len];
        crate::vexp::exp_batch(args, &mut vals);
        for v in &vals[..args.len()] {
            self.acc += v;
        }
        self.len = 0;
    }

    fn finish(mut self) -> f64 {
        self.flush();
        self.acc
    }
}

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
pub(crate) fn normaliser(n: usize, h: f64, k: usize) -> f64 {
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
    /// `points[..split]` is one k-d tree (all encodings, or the expansion's outliers),
    /// `points[split..]` another (the expansion's core; empty without an expansion).
    split: usize,
    grid: Option<Grid<'a>>,
    /// The expansion's parts (Voronoi parts of the core about k-means centres), in order,
    /// the fitted ones first: all `None` without an expansion, `parts[0]` set with one.
    parts: [Option<Expansion<'a>>; MAX_PARTS],
    /// Bounding boxes of the top levels of the tree `points[..split]` (tree-only fits with
    /// storage; module docs).
    boxes: Option<Boxes<'a>>,
    /// Largest probe kernel sum, a lower bound of `sup f / norm` (see [`Kde::tighten_radius`]).
    s_max: f64,
    h: Bandwidth,
    inv_2h2: f64,
    radius: f64,
    radius2: f64,
    norm: f64,
    lo: [f32; K],
    hi: [f32; K],
}

impl<'a, const K: usize> Kde<'a, K> {
    /// Fit on `points`, reordering them in place into a k-d tree (two trees when an expansion
    /// takes the core: outliers first). `storage` (any length; `&mut []` for none) holds, with
    /// `k = 1`, the interpolation grid when its `h/24`-spaced nodes covering the encodings' range
    /// widened by the truncation radius `r·h` fit (queries in that range are then
    /// constant-time); otherwise, when the encodings are collapsed, the Taylor expansion
    /// (module docs; [`expansion_len`] sizes it). [`Kde::method`] says which was chosen.
    ///
    /// Errors: [`Error::EmptyBuffers`] for no points, [`Error::NonFiniteState`] for a
    /// non-finite encoding, [`Error::InsufficientStorage`] for more than `u32::MAX` points.
    /// Equal encodings are fine (the density is then one kernel).
    pub fn fit(points: &'a mut [Encoded<K>], storage: &'a mut [f64], h: Bandwidth) -> Result<Self> {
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
        let n = points.len();
        // Radius and method are chosen on the full tree, then the tree is split if need be.
        let (radius, radius2, s_max, grid_fits, plan, collapsed) = {
            let mut tree = Kde {
                points: &*points,
                split: n,
                grid: None,
                parts: [const { None }; MAX_PARTS],
                boxes: None,
                s_max: 1.0,
                h,
                inv_2h2: 1.0 / (2.0 * hf * hf),
                radius: r,
                radius2: r * r,
                norm: normaliser(n, hf, K),
                lo,
                hi,
            };
            tree.tighten_radius();
            let grid_fits = K == 1
                && grid_nodes(hf, tree.radius, lo[0] as f64, hi[0] as f64)
                    .is_some_and(|m| m <= storage.len());
            let mut collapsed = false;
            let plan = if grid_fits {
                None
            } else {
                tree.plan_expansion(storage, &mut collapsed)
            };
            (
                tree.radius,
                tree.radius2,
                tree.s_max,
                grid_fits,
                plan,
                collapsed,
            )
        };
        let mut split = n;
        let mut parts = [const { None }; MAX_PARTS];
        let mut storage = Some(storage);
        if let Some(plan) = plan
            && let Some(s) = storage.take()
        {
            (split, parts) = build_parts(points, s, &plan, hf);
        }
        let points: &'a [Encoded<K>] = points;
        let mut kde = Kde {
            points,
            split,
            grid: None,
            parts,
            boxes: None,
            s_max,
            h,
            inv_2h2: 1.0 / (2.0 * hf * hf),
            radius,
            radius2,
            norm: normaliser(n, hf, K),
            lo,
            hi,
        };
        if let Some(s) = storage {
            if grid_fits {
                kde.grid = build_grid(points, s, hf, kde.radius, lo[0] as f64, hi[0] as f64);
            } else if !collapsed {
                // Collapsed encodings that no expansion takes: nearly every query reaches
                // nearly every cell, so the boxes would prune little and cost a check a node.
                kde.boxes = Boxes::build(points, s);
            }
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
        self.s_max = s_max;
        let r2 = 2.0 * libm::log(n as f64 / (TRUNCATION_TOLERANCE * s_max));
        let r = libm::sqrt(r2.max(0.0)) * h;
        (self.radius, self.radius2) = if r < radius {
            (r, r * r)
        } else {
            (radius, radius2)
        };
    }

    /// Choose an expansion (in 1 to [`MAX_PARTS`] parts) that fits `storage` and is estimated
    /// cheaper than this (full-tree) KDE, by the rule in the module docs; `None` keeps the
    /// exact path. Uses `storage` as scratch.
    #[inline(never)]
    fn plan_expansion(&self, storage: &mut [f64], collapsed: &mut bool) -> Option<PartsPlan<K>> {
        let n = self.points.len();
        let h = self.h.0 as f64;
        if storage.len() < expansion_len(K, K, 0, 0) || n < 2 {
            return None;
        }
        // Exact path's cost: encodings within the radius of candidate-like probes.
        let margin = crate::sampling::BOX_MARGIN_BANDWIDTHS as f64 * h;
        let mut in_ball = 0usize;
        for i in 0..COST_PROBES {
            let u = halton::<K>(i);
            let q: [f64; K] = core::array::from_fn(|d| {
                let (a, b) = (self.lo[d] as f64 - margin, self.hi[d] as f64 + margin);
                a + (b - a) * u[d]
            });
            let mut off = [0.0; K];
            self.visit_ball(0, n, 0, &q, &mut off, 0.0, &mut |_| in_ball += 1);
        }
        let n_ball = in_ball as f64 / COST_PROBES as f64;
        // Not collapsed: a typical candidate sees under a quarter of the encodings.
        if n_ball * 4.0 < n as f64 {
            return None;
        }
        *collapsed = true;
        let nf = n as f64;
        let mut centre = [0.0f64; K];
        for p in self.points {
            for d in 0..K {
                centre[d] += p.z[d] as f64;
            }
        }
        for c in centre.iter_mut() {
            *c /= nf;
        }
        let mut cov = [[0.0f64; K]; K];
        let mut at_centre = 0.0;
        for p in self.points {
            let off: [f64; K] = core::array::from_fn(|d| (p.z[d] as f64 - centre[d]) / h);
            let mut a2 = 0.0;
            for i in 0..K {
                a2 += off[i] * off[i];
                for j in 0..K {
                    cov[i][j] += off[i] * off[j];
                }
            }
            at_centre += exp_neg(0.5 * a2);
        }
        let (axes, _) = principal_axes(cov);
        let mut flat = [0.0f64; 64];
        for i in 0..K * K {
            flat[i] = axes[i / K][i % K];
        }
        let rows = &flat[..K * K];
        // Orthonormality defect of the rotation: |Rv|² = (1 ± δ)|v|² (module docs).
        let mut defect = 0.0f64;
        for i in 0..K {
            for j in 0..K {
                let dot: f64 = (0..K).map(|d| axes[i][d] * axes[j][d]).sum();
                defect = defect.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
            }
        }
        let defect = defect * K as f64;
        // sup S ≥ S at the centre ≥ its computed value less its rounding.
        let s_lb = self.s_max.max(at_centre * (1.0 - 1e-9));
        let m = nf
            + storage.len() as f64
            + (2 * K * (MAX_EXPANSION_DEGREE + 1) + 4 * K * K + 16) as f64;
        let gamma = m * UNIT_ROUNDOFF / (1.0 - m * UNIT_ROUNDOFF);
        let allowed = (EXPANSION_TOLERANCE * s_lb - nf * (gamma + defect + 1e-6 * defect)) / nf;
        if allowed.is_nan() || allowed <= 0.0 || defect.is_nan() || defect > 1e-9 {
            return None;
        }

        let exact_total = nf * n_ball * EXACT_TERM_COST;
        // One part about the mean first (the single expansion), then the encodings cut into
        // 2, 3, … Voronoi parts ([`cluster_centres`]), each part about its own centre with its
        // own plan and its share `n_j · allowed` of the budget. The split is chosen on an
        // evenly strided sample (every `stride`-th encoding standing for `stride` of them),
        // the cheapest estimated total (a split only when strictly cheaper); only the chosen
        // split is then planned on every encoding, which the bound needs.
        let bounds = source_bounds();
        let stride = n.div_ceil(PLAN_SAMPLE);
        let mut best: Option<(f64, PartsPlan<K>)> = None;
        for parts in 1..=MAX_PARTS {
            let limit = storage.len() / parts;
            if parts > 1 && (limit < storage_for_terms(K, 1) || n < parts * MIN_PART) {
                break;
            }
            let mut pp = PartsPlan {
                parts,
                plans: [None; MAX_PARTS],
                centres: [centre; MAX_PARTS],
                axes,
            };
            if parts > 1 {
                pp.centres = cluster_centres(self.points, &centre, &axes[0], h, parts, stride);
            }
            let total = self.plan_parts(
                &mut pp, rows, allowed, n_ball, storage, limit, stride, &bounds,
            );
            if let Some(total) = total
                && best.as_ref().is_none_or(|(t, _)| total < *t)
            {
                best = Some((total, pp));
            }
        }
        let (mut total, mut pp) = best?;
        if stride > 1 {
            let limit = storage.len() / pp.parts;
            total = self.plan_parts(&mut pp, rows, allowed, n_ball, storage, limit, 1, &bounds)?;
        }
        if total * EXPANSION_MARGIN < exact_total {
            Some(pp)
        } else {
            None
        }
    }

    /// Every part's plan of the split `pp` (module docs): each non-empty part's encodings
    /// expanded about its centre in the rotation `rows`, with `allowed` truncation error per
    /// encoding, at most `limit` values of storage each. Sets `pp.plans` and returns the
    /// split's estimated cost (fits plus as many queries as encodings in all), or `None` when a
    /// part has no plan. One pass over every `stride`-th encoding (each standing for `stride`)
    /// counts each part's encodings and fills its radius histograms (in `storage`, which is
    /// scratch here: it holds `parts` times `2·K·128` values whenever the split is tried); the
    /// error bound at each bin is `bounds`' ([`source_bounds`]).
    #[allow(clippy::too_many_arguments)]
    fn plan_parts(
        &self,
        pp: &mut PartsPlan<K>,
        rows: &[f64],
        allowed: f64,
        n_ball: f64,
        storage: &mut [f64],
        limit: usize,
        stride: usize,
        bounds: &SourceBounds,
    ) -> Option<f64> {
        const HIST: usize = 2 * RADIUS_BINS;
        let parts = pp.parts;
        let h = self.h.0 as f64;
        let nf = self.points.len() as f64;
        // Part j's radius histograms: hists[j][g-1] of |ξ_{..g}|, hists[j][K + g-1] of
        // |ξ_{g..}|, each about the part's own centre.
        let hists = &mut storage[..parts * K * HIST];
        hists.fill(0.0);
        let weight = stride as f64;
        // Each part's encodings (integers below 2^53: exact).
        let mut counts = [0.0f64; MAX_PARTS];
        for p in self.points.iter().step_by(stride) {
            let j = pp.part_of(p);
            counts[j] += weight;
            let x: [f64; K] = core::array::from_fn(|d| p.z[d] as f64);
            let xi = rotate(&x, &pp.centres[j], rows, 1.0 / h);
            // Every split's two group radii first, then their bins (independent square roots
            // in flight together), then the counts.
            let mut a2 = [[0.0f64; K]; 2];
            for g in 1..=K {
                (a2[0][g - 1], a2[1][g - 1]) = group_norms2(&xi, g);
            }
            let bins = a2.map(|group| group.map(radius_bin));
            let hist = &mut hists[j * K * HIST..][..K * HIST];
            for (group, b) in bins.iter().enumerate() {
                for (g, &bin) in b.iter().enumerate() {
                    hist[(group * K + g) * RADIUS_BINS + bin] += weight;
                }
            }
        }
        // Core bins (module docs): for each part, degree, group and split, the last bin `b`
        // with `Σ_{b' ≤ b} count_{b'} · G_p(edge_{b'}) ≤ budget` (the whole budget when the
        // major group is all `K` axes, half of it per group otherwise); `NO_CORE` if not even
        // bin 0. Each bin's encodings are charged the bound at its upper edge (`G_p` increases
        // with `a`). The last bin (4 bandwidths and beyond) is never core.
        let mut core_bins = [[[[NO_CORE; MAX_EXPANSION_DEGREE + 1]; K]; 2]; MAX_PARTS];
        // Two shortcuts that leave every core bin the plan search reads as it was. An empty bin
        // adds `0 · G = 0` to a sum (`G` is finite) and so never ends a scan: each scan visits
        // the occupied bins alone, and a scan that ends at bin `b` makes `b − 1` (empty bins
        // included) the core's last. And a degree at which a group's own terms overflow
        // `limit` is never read (the search stops first: an expansion's terms are at least
        // each group's), so the degrees stop there; so is the empty minor group of a split
        // with every axis major.
        for j in 0..parts {
            let budget = counts[j] * allowed;
            let hist = &hists[j * K * HIST..][..K * HIST];
            for (group, per_group) in core_bins[j].iter_mut().enumerate() {
                for (g, bins) in per_group.iter_mut().enumerate() {
                    let axes = if group == 0 { g + 1 } else { K - g - 1 };
                    if axes == 0 {
                        continue;
                    }
                    let counts = &hist[(group * K + g) * RADIUS_BINS..][..RADIUS_BINS - 1];
                    let mut occupied = [0u8; RADIUS_BINS - 1];
                    let mut len = 0;
                    for (b, &c) in counts.iter().enumerate() {
                        if c != 0.0 {
                            occupied[len] = b as u8;
                            len += 1;
                        }
                    }
                    // Less a margin for the rounding of these sums and bounds (relative 1e-9).
                    let share = (1.0 - 1e-9) * if g + 1 == K { budget } else { 0.5 * budget };
                    for (deg, bound) in bounds.iter().enumerate() {
                        if storage_for_terms(K, axis_terms(axes, deg)) > limit {
                            break;
                        }
                        let mut err = 0.0;
                        let mut last = (RADIUS_BINS - 2) as u8;
                        for &b in &occupied[..len] {
                            err += counts[b as usize] * bound[b as usize];
                            if err > share || err.is_nan() {
                                last = b.wrapping_sub(1);
                                break;
                            }
                        }
                        // `0u8 − 1` is `NO_CORE` (`u8::MAX`): not even bin 0.
                        bins[deg] = last;
                    }
                }
            }
        }
        // Each histogram as suffix sums, so that the plan search below looks a count up in
        // O(1) (the counts are integers below 2^53: the sums are exact, in any order).
        for h in hists.chunks_exact_mut(RADIUS_BINS) {
            for b in (0..RADIUS_BINS - 1).rev() {
                h[b] += h[b + 1];
            }
        }
        // Encodings beyond core bin `last` (all of them for `NO_CORE`).
        let beyond = |suffix: &[f64], last: u8| -> f64 {
            if last == NO_CORE {
                suffix[0]
            } else {
                suffix[last as usize + 1]
            }
        };
        let mut total = 0.0;
        for j in 0..parts {
            if counts[j] == 0.0 {
                continue;
            }
            let nj = counts[j];
            let hist = &hists[j * K * HIST..][..K * HIST];
            let core_bins = &core_bins[j];
            let mut best: Option<(f64, Plan)> = None;
            for g in 1..=K {
                let major_hist = &hist[(g - 1) * RADIUS_BINS..g * RADIUS_BINS];
                let minor_hist = &hist[(K + g - 1) * RADIUS_BINS..(K + g) * RADIUS_BINS];
                let minor_degrees = if g == K { 0 } else { MAX_EXPANSION_DEGREE };
                // Each group's factor of `expansion_terms`, once per degree.
                let minor_terms: [usize; MAX_EXPANSION_DEGREE + 1] =
                    core::array::from_fn(|dn| axis_terms(K - g, dn));
                for dm in 0..=MAX_EXPANSION_DEGREE {
                    let major_terms = axis_terms(g, dm);
                    for dn in 0..=minor_degrees {
                        let terms = major_terms.saturating_mul(minor_terms[dn]);
                        if storage_for_terms(K, terms) > limit {
                            break;
                        }
                        let major_bins = core_bins[0][g - 1][dm];
                        let minor_bins = if g == K {
                            RADIUS_BINS as u8
                        } else {
                            core_bins[1][g - 1][dn]
                        };
                        let mut outliers = beyond(major_hist, major_bins);
                        if g < K {
                            outliers += beyond(minor_hist, minor_bins);
                        }
                        let outliers = outliers.min(nj);
                        let per_query = (terms + K * K + K) as f64
                            + 2.0 * EXACT_TERM_COST
                            + outliers * (n_ball / nf) * EXACT_TERM_COST;
                        // Fit: every core encoding adds to every coefficient. Queries: assumed
                        // as many as encodings (GENE's |Z| = 10·T is of the buffer's order).
                        let cost = nj * (terms + K * K) as f64 + nf * per_query;
                        let plan = Plan {
                            major_axes: g,
                            major_degree: dm,
                            minor_degree: dn,
                            major_bins,
                            minor_bins,
                        };
                        if best.is_none_or(|(t, _)| cost < t) {
                            best = Some((cost, plan));
                        }
                    }
                }
            }
            let (cost, plan) = best?;
            total += cost;
            pp.plans[j] = Some(plan);
        }
        Some(total)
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

    /// The truncation radius `r·h`, in encoding units: a query sums exactly the encodings
    /// within it (or, with an expansion, the outliers within it) and drops the others (module
    /// docs, "Truncation").
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// How many encodings lie within [`Kde::radius`] of `z`: the kernel terms the exact path
    /// sums for a query there (with an expansion, the outliers' and the core's together, i.e.
    /// what the exact path would sum). 0 for a non-finite `z`.
    pub fn ball_count(&self, z: &[f32; K]) -> usize {
        let q: [f64; K] = core::array::from_fn(|d| z[d] as f64);
        if q.iter().any(|v| !v.is_finite()) {
            return 0;
        }
        let mut count = 0usize;
        let mut off = [0.0; K];
        self.visit_ball(0, self.split, 0, &q, &mut off, 0.0, &mut |_| count += 1);
        // Each part's core is a k-d tree of its own.
        for e in self.parts.iter().flatten() {
            let mut off = [0.0; K];
            self.visit_ball(e.start, e.end, 0, &q, &mut off, 0.0, &mut |_| count += 1);
        }
        count
    }

    /// Whether queries use the interpolation grid (`k = 1` with enough grid storage).
    pub fn uses_grid(&self) -> bool {
        self.grid.is_some()
    }

    /// The encodings, in k-d tree order (with an expansion: the outliers' tree, then the
    /// core's).
    pub fn points(&self) -> &[Encoded<K>] {
        self.points
    }

    /// The density at `z` (a non-finite `z` gives NaN).
    pub fn density(&self, z: &[f32; K]) -> f64 {
        match self.outlier_part(z) {
            Partial::Done(v) => v,
            Partial::Outliers(q, acc) => self.expansion_density(&q, acc),
        }
    }

    /// [`Kde::density`] with an expansion: the outliers' sum `acc` and then the parts' sums, in
    /// part order, as [`Kde::evaluate`] adds them. Not inlined, so that its scratch (powers and
    /// a block table, about 7 KB) is on the stack only when there is an expansion.
    #[inline(never)]
    fn expansion_density(&self, q: &[f64; K], acc: f64) -> f64 {
        let mut v = acc;
        let mut pw = [[[0.0f64; 1]; MAX_EXPANSION_DEGREE + 1]; K];
        let mut blk = [[0.0f64; 1]; BLOCK_TERMS];
        for e in self.parts.iter().flatten() {
            if let Some(r) = self.rotated(e, q) {
                v += self.expansion_sums::<1>(e, &[r], &mut pw, &mut blk)[0];
            }
        }
        // The truncated series can dip a rounding error below zero; the density cannot.
        (v * self.norm).max(0.0)
    }

    /// The query in the expansion's rotated, scaled axes, `η = R(q − c)/h`, with `|η|²`;
    /// `None` beyond the cutoff, where every core encoding is farther than the truncation
    /// radius (dropped, as the tree drops them).
    #[inline]
    fn rotated(&self, e: &Expansion<'_>, q: &[f64; K]) -> Option<([f64; K], f64)> {
        let h = self.h.0 as f64;
        let (centre, rest) = e.storage.split_at(K);
        let eta = rotate(q, centre, &rest[..K * K], 1.0 / h);
        let b2: f64 = eta.iter().map(|v| v * v).sum();
        let cutoff = self.radius / h + e.core_radius + 1e-6;
        (b2 <= cutoff * cutoff).then_some((eta, b2))
    }

    /// The core encodings' kernel sums by the expansion (module docs) at up to `Q` rotated
    /// queries ([`Kde::rotated`]), one per lane (lanes past `queries.len()` are 0). Each lane's
    /// arithmetic is that of one query alone, in the same order, whatever `Q`.
    /// `pw` and `blk` are scratch for the queries' powers and blocks, reused across calls (their
    /// entries up to the plan's degree are all rewritten, those beyond are never read).
    #[inline(never)]
    fn expansion_sums<const Q: usize>(
        &self,
        e: &Expansion<'_>,
        queries: &[([f64; K], f64)],
        pw: &mut Powers<K, Q>,
        blk: &mut Block<Q>,
    ) -> [f64; Q] {
        let coeffs = &e.storage[K + K * K..];
        let top = e.plan.major_degree.max(e.plan.minor_degree);
        // Powers `η_d^j`, the lanes side by side (lanes past `queries.len()` are 0).
        let mut eta = [[0.0f64; Q]; K];
        for d in 0..K {
            pw[d][0] = [0.0; Q];
        }
        for (l, (e, _)) in queries.iter().enumerate() {
            for d in 0..K {
                eta[d][l] = e[d];
                pw[d][0][l] = 1.0;
            }
        }
        for j in 1..=top {
            for d in 0..K {
                for l in 0..Q {
                    pw[d][j][l] = pw[d][j - 1][l] * eta[d][l];
                }
            }
        }
        let first = e.plan.first_degree::<K>();
        let s = if e.plan.blocked::<K>() {
            fill_block(blk, &pw[K - 2], &pw[K - 1], e.plan.major_degree);
            dispatch_terms::<K, Q, true>(first, &e.plan, coeffs, pw, blk)
        } else {
            dispatch_terms::<K, Q, false>(first, &e.plan, coeffs, pw, blk)
        };
        let mut out = [0.0; Q];
        for (l, (_, b2)) in queries.iter().enumerate() {
            out[l] = exp_neg(0.5 * b2) * s[l];
        }
        out
    }

    /// How densities are evaluated, chosen by [`Kde::fit`] from the data (module docs).
    pub fn method(&self) -> Method {
        if self.grid.is_some() {
            return Method::Grid;
        }
        let mut parts = self.parts.iter().flatten();
        match parts.next() {
            Some(first) => {
                let (mut g, mut dm, mut dn, mut count, mut terms) = (
                    first.plan.major_axes,
                    first.plan.major_degree,
                    first.plan.minor_degree,
                    1,
                    first.plan.terms::<K>(),
                );
                for e in parts {
                    g = g.max(e.plan.major_axes);
                    dm = dm.max(e.plan.major_degree);
                    dn = dn.max(e.plan.minor_degree);
                    count += 1;
                    terms += e.plan.terms::<K>();
                }
                Method::Expansion {
                    parts: count,
                    coefficients: terms,
                    major_axes: g,
                    major_degree: dm,
                    minor_degree: dn,
                    outliers: self.split,
                }
            }
            None => Method::Tree,
        }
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
        if self.parts[0].is_none() {
            for (z, o) in queries.iter().zip(out.iter_mut()) {
                *o = self.density(z);
            }
            return Ok(());
        }
        #[cfg(all(target_arch = "x86_64", not(miri)))]
        if isa() == Isa::Avx512 {
            self.evaluate_batched::<WIDE_QUERY_BATCH>(queries, out);
            return Ok(());
        }
        self.evaluate_batched::<QUERY_BATCH>(queries, out);
        Ok(())
    }

    /// [`Kde::evaluate`] with an expansion: `Q` queries at a time share each coefficient's
    /// load and the recursion over multi-indices ([`evaluate_terms`]), part by part over chunks
    /// of queries; every query's arithmetic is the same, in the same order, as
    /// [`Kde::density`]'s (the outliers' sum, then each part's in part order): the same bits
    /// whatever `Q`.
    #[inline(never)]
    fn evaluate_batched<const Q: usize>(&self, queries: &[[f32; K]], out: &mut [f64]) {
        const CHUNK: usize = 64;
        let mut pw = [[[0.0f64; Q]; MAX_EXPANSION_DEGREE + 1]; K];
        let mut blk = [[0.0f64; Q]; BLOCK_TERMS];
        for (zs, os) in queries.chunks(CHUNK).zip(out.chunks_mut(CHUNK)) {
            let mut q64 = [[0.0f64; K]; CHUNK];
            let mut live = [false; CHUNK];
            for (i, z) in zs.iter().enumerate() {
                match self.outlier_part(z) {
                    Partial::Done(v) => os[i] = v,
                    Partial::Outliers(q, acc) => {
                        os[i] = acc;
                        q64[i] = q;
                        live[i] = true;
                    }
                }
            }
            for e in self.parts.iter().flatten() {
                let mut pending = [([0.0f64; K], 0.0f64); Q];
                let mut lanes = [0usize; Q];
                let mut count = 0;
                for i in 0..zs.len() {
                    if live[i]
                        && let Some(r) = self.rotated(e, &q64[i])
                    {
                        pending[count] = r;
                        lanes[count] = i;
                        count += 1;
                    }
                    if count == Q || (i + 1 == zs.len() && count > 0) {
                        let sums =
                            self.expansion_sums::<Q>(e, &pending[..count], &mut pw, &mut blk);
                        for (&j, &s) in lanes[..count].iter().zip(&sums) {
                            os[j] += s;
                        }
                        count = 0;
                    }
                }
            }
            for (o, &l) in os.iter_mut().zip(&live) {
                if l {
                    // The truncated series can dip a rounding error below zero; the density
                    // cannot.
                    *o = (*o * self.norm).max(0.0);
                }
            }
        }
    }

    /// [`Kde::density`] up to the expansion's part: the result itself, or the query in `f64`
    /// with the exact sum over the outliers' tree (the expansion's part still to add).
    #[inline]
    fn outlier_part(&self, z: &[f32; K]) -> Partial<K> {
        let q: [f64; K] = core::array::from_fn(|d| z[d] as f64);
        if q.iter().any(|v| !v.is_finite()) {
            return Partial::Done(f64::NAN);
        }
        // Farther than the truncation radius from the bounding box: no term survives.
        let r = self.radius;
        if (0..K).any(|d| q[d] < self.lo[d] as f64 - r || q[d] > self.hi[d] as f64 + r) {
            return Partial::Done(0.0);
        }
        if let Some(g) = &self.grid
            && q[0] >= g.lo
            && q[0] <= g.hi
        {
            return Partial::Done(interpolate(g, q[0]) * self.norm);
        }
        let mut acc = 0.0;
        let mut off = [0.0; K];
        self.sum_ball(0, self.split, 0, &q, &mut off, 0.0, &mut acc);
        if self.parts[0].is_some() {
            Partial::Outliers(q, acc)
        } else {
            Partial::Done(acc * self.norm)
        }
    }

    /// The encoding nearest to `z` (Euclidean), with its squared distance.
    pub fn nearest(&self, z: &[f32; K]) -> (Encoded<K>, f64) {
        let q: [f64; K] = core::array::from_fn(|d| z[d] as f64);
        let mut best = (0usize, f64::INFINITY);
        let mut off = [0.0; K];
        self.nearest_in(0, self.split, 0, &q, &mut off, 0.0, &mut best);
        if self.parts[0].is_none() {
            let mut off = [0.0; K];
            self.nearest_in(
                self.split,
                self.points.len(),
                0,
                &q,
                &mut off,
                0.0,
                &mut best,
            );
        }
        for e in self.parts.iter().flatten() {
            let mut off = [0.0; K];
            self.nearest_in(e.start, e.end, 0, &q, &mut off, 0.0, &mut best);
        }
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
        let mut sum = ExpSum::new(*acc);
        self.visit_ball(lo, hi, depth, q, off, rd, &mut |d2| {
            sum.push(-(d2 * self.inv_2h2))
        });
        *acc = sum.finish();
    }

    /// Call `f(d²)` for every encoding of the subtree `[lo, hi)` within the truncation radius
    /// of `q`, in a fixed order (see [`Kde::sum_ball`] for `rd` and `off`).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn visit_ball(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        q: &[f64; K],
        off: &mut [f64; K],
        rd: f64,
        f: &mut impl FnMut(f64),
    ) {
        let id = if lo == 0 && hi == self.split {
            0
        } else {
            NO_BOX
        };
        self.visit_node(lo, hi, depth, id, q, off, rd, f);
    }

    /// [`Kde::visit_ball`] at node `id` of the boxed tree (heap numbering; [`NO_BOX`] outside
    /// it, or below its boxed levels).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn visit_node(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        id: usize,
        q: &[f64; K],
        off: &mut [f64; K],
        rd: f64,
        f: &mut impl FnMut(f64),
    ) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d2 = self.dist2(i, q);
                if d2 <= self.radius2 {
                    f(d2);
                }
            }
            return;
        }
        if let Some(b) = &self.boxes
            && id < b.nodes
            && b.dist2(id, q) > self.radius2
        {
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let d2 = self.dist2(mid, q);
        if d2 <= self.radius2 {
            f(d2);
        }
        let axis = depth % K;
        let diff = q[axis] - self.points[mid].z[axis] as f64;
        let (left, right) = child_ids(id);
        let (near, far) = if diff < 0.0 {
            ((lo, mid, left), (mid + 1, hi, right))
        } else {
            ((mid + 1, hi, right), (lo, mid, left))
        };
        self.visit_node(near.0, near.1, depth + 1, near.2, q, off, rd, f);
        let old = off[axis];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= self.radius2 {
            off[axis] = diff;
            self.visit_node(far.0, far.1, depth + 1, far.2, q, off, far_rd, f);
            off[axis] = old;
        }
    }

    /// Whether queries skip subtrees by their bounding boxes (module docs), and how many
    /// nodes keep one.
    pub fn boxed_nodes(&self) -> usize {
        self.boxes.as_ref().map_or(0, |b| b.nodes)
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

/// The node id of no stored box ([`Kde::visit_node`]); its children are `NO_BOX` too.
const NO_BOX: usize = usize::MAX;

/// Children of node `id` in heap numbering (`NO_BOX` stays `NO_BOX`).
#[inline]
fn child_ids(id: usize) -> (usize, usize) {
    if id >= NO_BOX / 2 - 1 {
        (NO_BOX, NO_BOX)
    } else {
        (2 * id + 1, 2 * id + 2)
    }
}

/// Bounding boxes of the tree's top levels, in heap numbering (the root is node 0, node `i`'s
/// children `2i + 1` and `2i + 2`): `2k` values a node, its encodings' lower corner then upper.
/// Only nodes of more than [`LEAF`] encodings are written (leaves scan their encodings).
#[derive(Debug)]
struct Boxes<'a> {
    values: &'a [f64],
    nodes: usize,
}

impl<'a> Boxes<'a> {
    /// Boxes of as many whole levels of the tree over `points` as `storage` holds and have
    /// nodes above leaf size; `None` when not even the root's fits or the root is a leaf.
    fn build<const K: usize>(points: &[Encoded<K>], storage: &'a mut [f64]) -> Option<Self> {
        let per = 2 * K;
        // Levels with internal nodes: the left child (`len / 2`) is never the smaller.
        let mut levels = 0u32;
        let mut len = points.len();
        while len > LEAF {
            levels += 1;
            len /= 2;
        }
        let mut nodes = 0usize;
        for l in 1..=levels.min(usize::BITS - 2) {
            let m = (1usize << l) - 1;
            if m.checked_mul(per).is_none_or(|v| v > storage.len()) {
                break;
            }
            nodes = m;
        }
        if nodes == 0 {
            return None;
        }
        let values = &mut storage[..nodes * per];
        fill_box(points, 0, points.len(), 0, values, nodes);
        Some(Boxes { values, nodes })
    }

    /// Squared distance from `q` to node `id`'s box, summed over axes in order as
    /// [`Kde::dist2`] sums an encoding's: never above any of its encodings' (module docs).
    #[inline]
    fn dist2<const K: usize>(&self, id: usize, q: &[f64; K]) -> f64 {
        let b = &self.values[id * 2 * K..(id + 1) * 2 * K];
        let mut d2 = 0.0;
        for d in 0..K {
            let t = if q[d] < b[d] {
                b[d] - q[d]
            } else if q[d] > b[K + d] {
                q[d] - b[K + d]
            } else {
                0.0
            };
            d2 += t * t;
        }
        d2
    }
}

/// The bounding box of `points[lo..hi]` (node `id`), written for the boxed nodes of more than
/// [`LEAF`] encodings: children first, then the node's own median. `O(n·k)` in all.
fn fill_box<const K: usize>(
    points: &[Encoded<K>],
    lo: usize,
    hi: usize,
    id: usize,
    values: &mut [f64],
    nodes: usize,
) -> ([f64; K], [f64; K]) {
    let mut b = ([f64::INFINITY; K], [f64::NEG_INFINITY; K]);
    let add = |b: &mut ([f64; K], [f64; K]), z: &[f32; K]| {
        for d in 0..K {
            b.0[d] = b.0[d].min(z[d] as f64);
            b.1[d] = b.1[d].max(z[d] as f64);
        }
    };
    if hi - lo <= LEAF || id >= nodes {
        for p in &points[lo..hi] {
            add(&mut b, &p.z);
        }
        return b;
    }
    let mid = lo + (hi - lo) / 2;
    let (left, right) = child_ids(id);
    for (l, h) in [
        fill_box(points, lo, mid, left, values, nodes),
        fill_box(points, mid + 1, hi, right, values, nodes),
    ] {
        for d in 0..K {
            b.0[d] = b.0[d].min(l[d]);
            b.1[d] = b.1[d].max(h[d]);
        }
    }
    add(&mut b, &points[mid].z);
    let out = &mut values[id * 2 * K..(id + 1) * 2 * K];
    out[..K].copy_from_slice(&b.0);
    out[K..].copy_from_slice(&b.1);
    b
}

/// Nodes of the `k = 1` grid for encodings in `[lo, hi]` (see [`build_grid`]); `None` when
/// the count is not representable.
fn grid_nodes(h: f64, radius: f64, lo: f64, hi: f64) -> Option<usize> {
    let step = h / GRID_STEPS_PER_BANDWIDTH;
    let intervals = libm::ceil(((hi + radius) - (lo - radius)) / step);
    if intervals.is_finite() && intervals + 4.0 <= (u32::MAX as f64) {
        Some(intervals as usize + 4)
    } else {
        None
    }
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
    // Each encoding's nodes and first term, in encoding order.
    let chain = |p: &Encoded<K>| -> Option<NodeChain> {
        let e = p.z[0] as f64;
        let first = libm::ceil((e - radius - x0) / step).max(0.0) as usize;
        let last = (libm::floor((e + radius - x0) / step).min((m - 1) as f64)).max(-1.0);
        if last < first as f64 {
            return None;
        }
        let d0 = x0 + first as f64 * step - e;
        // term_g = exp(−d_g²/2h²); term_{g+1}/term_g = exp(−(2 d_g Δ + Δ²)/2h²), and that
        // ratio shrinks by exp(−Δ²/h²) per node.
        Some(NodeChain {
            first,
            last: last as usize,
            term: exp_neg(d0 * d0 * inv_2h2),
            ratio: exp_neg((2.0 * d0 * step + step * step) * inv_2h2),
        })
    };
    // Encodings in groups of `GRID_CHAINS`, each node's sum taken in encoding order as one
    // encoding at a time would (`0 + t_0 + t_1 + …`: the same bits), but with the group's
    // recurrences interleaved: each is a chain of dependent multiplies, so one alone leaves
    // the multiplier idle for most of its latency.
    let mut chains = points.iter().filter_map(chain);
    loop {
        let mut group: [Option<NodeChain>; GRID_CHAINS] = [None; GRID_CHAINS];
        for slot in group.iter_mut() {
            *slot = chains.next();
        }
        if group[0].is_none() {
            break;
        }
        fill_group(values, &mut group, q);
    }
    Some(Grid {
        values,
        x0,
        step,
        lo: a,
        hi: b,
    })
}

/// Encodings whose grid recurrences [`build_grid`] interleaves.
const GRID_CHAINS: usize = 4;

/// One encoding's share of the grid: nodes `first..=last`, the term at the next node and the
/// ratio to the one after.
#[derive(Clone, Copy)]
struct NodeChain {
    first: usize,
    last: usize,
    term: f64,
    ratio: f64,
}

impl NodeChain {
    /// Adds the term at the next node to `v` and steps to the node after.
    #[inline(always)]
    fn add_to(&mut self, v: &mut f64, q: f64) {
        *v += self.term;
        self.term *= self.ratio;
        self.ratio *= q;
    }
}

/// Adds `group`'s terms (a prefix of `Some`s) to `values`, at each node in group order.
fn fill_group(values: &mut [f64], group: &mut [Option<NodeChain>; GRID_CHAINS], q: f64) {
    if let [Some(c0), Some(c1), Some(c2), Some(c3)] = group {
        let from = c0.first.min(c1.first).min(c2.first).min(c3.first);
        let to = c0.last.max(c1.last).max(c2.last).max(c3.last);
        // The nodes every chain covers: no test per node.
        let (lo, hi) = (
            c0.first.max(c1.first).max(c2.first).max(c3.first),
            c0.last.min(c1.last).min(c2.last).min(c3.last),
        );
        if lo <= hi {
            for x in from..lo {
                for c in [&mut *c0, &mut *c1, &mut *c2, &mut *c3] {
                    if c.first <= x {
                        c.add_to(&mut values[x], q);
                    }
                }
            }
            for v in &mut values[lo..=hi] {
                c0.add_to(v, q);
                c1.add_to(v, q);
                c2.add_to(v, q);
                c3.add_to(v, q);
            }
            for x in hi + 1..=to {
                for c in [&mut *c0, &mut *c1, &mut *c2, &mut *c3] {
                    if x <= c.last {
                        c.add_to(&mut values[x], q);
                    }
                }
            }
            return;
        }
    }
    // Fewer than four, or disjoint: one encoding at a time (its nodes in order; a later
    // encoding's adds come after at every node).
    for c in group.iter_mut().flatten() {
        for v in &mut values[c.first..=c.last] {
            c.add_to(v, q);
        }
    }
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

// ---------------------------------------------------------------------------------------------
// Taylor expansion about the encodings' centre (collapsed encodings). See the module docs.
// ---------------------------------------------------------------------------------------------

/// Fraction of `sup f` allowed for the expansion's truncation and rounding (module docs).
const EXPANSION_TOLERANCE: f64 = 5e-7;
/// Largest degree of either group of the expansion.
pub const MAX_EXPANSION_DEGREE: usize = 40;
/// Cost of one exact kernel term (distance, compare, `exp`, tree bookkeeping) in units of one
/// coefficient multiply-add of the expansion, measured with `perf` on `cargo bench -p gene-core
/// --bench kde -- collapsed` (2026-12-17): about 30 ns per exact term (libm's `exp` and the tree
/// walk) against 0.43 ns per coefficient and query in the batched evaluation and 0.33 ns per
/// coefficient and encoding in the fit. 64 rather than the ratio's 70–90: the fit's share.
const EXACT_TERM_COST: f64 = 64.0;
/// The expansion must be estimated this many times cheaper than the exact path to be chosen.
const EXPANSION_MARGIN: f64 = 1.5;
/// Probes (Halton points in the box the generator draws candidates from) for the exact path's
/// cost estimate.
const COST_PROBES: usize = 16;
/// Bins of the per-group radius histograms the planner uses (`a ∈ [0, 4)`, 1/32 bandwidth each;
/// the last bin holds everything farther).
const RADIUS_BINS: usize = 128;
const RADIUS_BIN_WIDTH: f64 = 4.0 / (RADIUS_BINS - 1) as f64;
/// `1 / RADIUS_BIN_WIDTH` (31.75, exact): a bin is a multiply, not a division.
const RADIUS_BINS_PER_BANDWIDTH: f64 = (RADIUS_BINS - 1) as f64 / 4.0;
/// Unit roundoff of `f64`.
const UNIT_ROUNDOFF: f64 = f64::EPSILON / 2.0;

/// `C(n, k)`, saturating at `usize::MAX`.
const fn binomial(n: usize, k: usize) -> usize {
    let mut c: u128 = 1;
    let mut i = 0;
    while i < k {
        c = c * (n - i) as u128 / (i + 1) as u128;
        if c > usize::MAX as u128 {
            return usize::MAX;
        }
        i += 1;
    }
    c as usize
}

/// Number of coefficients of an expansion in `k` dimensions whose first `major_axes` principal
/// axes are expanded to total degree `major_degree` and the other `k − major_axes` to
/// `minor_degree`: `C(D_M + g, g) · C(D_m + k − g, k − g)`.
pub const fn expansion_terms(
    k: usize,
    major_axes: usize,
    major_degree: usize,
    minor_degree: usize,
) -> usize {
    axis_terms(major_axes, major_degree).saturating_mul(axis_terms(k - major_axes, minor_degree))
}

/// Monomials of total degree at most `degree` in `axes` variables: `C(degree + axes, axes)`,
/// one group's factor of [`expansion_terms`] (the planner takes the two factors apart).
const fn axis_terms(axes: usize, degree: usize) -> usize {
    binomial(degree + axes, axes)
}

/// `f64`s of KDE storage an expansion of [`expansion_terms`] terms takes: its centre (`k`), the
/// rotation into principal axes (`k²`) and the coefficients. Storage for the planner's radius
/// histograms (`2·k·128`) must fit too. A caller sizing static storage for `k ≥ 2` passes
/// `expansion_len(k, g, D_M, D_m)` for the largest expansion it wants to allow.
///
/// Stack: fitting an expansion takes about `55 + 5.2·k` KB (its per-batch tables), and
/// evaluating with one `28 + 1.3·k` KB (a batch's powers and block table; `55 + 2.6·k` where
/// the AVX-512 loops run), `7 + 0.3·k` KB for one [`Kde::density`]; these frames exist only
/// while an expansion is fitted or evaluated (a KDE given no expansion storage never has them).
pub const fn expansion_len(
    k: usize,
    major_axes: usize,
    major_degree: usize,
    minor_degree: usize,
) -> usize {
    storage_for_terms(
        k,
        expansion_terms(k, major_axes, major_degree, minor_degree),
    )
}

/// [`expansion_len`] of an expansion of `terms` coefficients in `k` dimensions.
const fn storage_for_terms(k: usize, terms: usize) -> usize {
    let need = (k + k * k).saturating_add(terms);
    let scratch = 2 * k * RADIUS_BINS;
    if need > scratch { need } else { scratch }
}

/// `ln sup_{b ≥ 0} (ab)^p / p! · e^{−(a−b)²/2}`: the log of the largest truncation error, at any
/// query, of one source `a` bandwidths from the centre (module docs). `−inf` for `a = 0`.
/// `ln_fact` is `ln p!`.
fn ln_source_error_bound(a: f64, p: usize, ln_fact: f64) -> f64 {
    if a <= 0.0 {
        return f64::NEG_INFINITY;
    }
    let pf = p as f64;
    let b = 0.5 * (a + libm::sqrt(a * a + 4.0 * pf));
    pf * libm::log(a * b) - ln_fact - 0.5 * (b - a) * (b - a)
}

/// The planner's histogram bin of a squared group radius `a²` (bandwidths): `⌊a / w⌋`, the
/// last bin holding everything from `4` bandwidths on.
#[inline]
fn radius_bin(a2: f64) -> usize {
    ((libm::sqrt(a2) * RADIUS_BINS_PER_BANDWIDTH) as usize).min(RADIUS_BINS - 1)
}

/// [`Plan`]'s core bins when no encoding of the group is in the core.
const NO_CORE: u8 = u8::MAX;

/// The truncation bound `G_p` ([`ln_source_error_bound`]) at each radius bin's upper edge,
/// `[p − 1][bin]` for `p = 1..=MAX_EXPANSION_DEGREE + 1` (every bin but the last, which is
/// never core).
type SourceBounds = [[f64; RADIUS_BINS - 1]; MAX_EXPANSION_DEGREE + 1];

/// [`SourceBounds`], computed once per fit for every split the planner tries (about 5,000
/// logarithms and exponentials). Each entry is finite: below `e^21` for `a ≤ 4`, `p ≤ 41`.
fn source_bounds() -> SourceBounds {
    let mut out = [[0.0; RADIUS_BINS - 1]; MAX_EXPANSION_DEGREE + 1];
    let mut ln_fact = 0.0;
    for (deg, row) in out.iter_mut().enumerate() {
        ln_fact += libm::log((deg + 1) as f64);
        for (b, g) in row.iter_mut().enumerate() {
            let edge = (b + 1) as f64 * RADIUS_BIN_WIDTH * (1.0 + 1e-12);
            *g = libm::exp(ln_source_error_bound(edge, deg + 1, ln_fact));
        }
    }
    out
}

/// Eigenvectors of the symmetric `a` by cyclic Jacobi rotations: rows of the result, sorted by
/// decreasing eigenvalue (ties keep axis order), and the eigenvalues in that order.
fn principal_axes<const K: usize>(mut a: [[f64; K]; K]) -> ([[f64; K]; K], [f64; K]) {
    let mut v = [[0.0f64; K]; K];
    for (d, row) in v.iter_mut().enumerate() {
        row[d] = 1.0;
    }
    for _sweep in 0..64 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..K {
            diag += a[p][p] * a[p][p];
            for q in p + 1..K {
                off += a[p][q] * a[p][q];
            }
        }
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for p in 0..K {
            for q in p + 1..K {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = if theta >= 0.0 {
                    1.0 / (theta + libm::sqrt(1.0 + theta * theta))
                } else {
                    -1.0 / (-theta + libm::sqrt(1.0 + theta * theta))
                };
                let c = 1.0 / libm::sqrt(1.0 + t * t);
                let s = t * c;
                for r in 0..K {
                    let (arp, arq) = (a[r][p], a[r][q]);
                    a[r][p] = c * arp - s * arq;
                    a[r][q] = s * arp + c * arq;
                }
                for r in 0..K {
                    let (apr, aqr) = (a[p][r], a[q][r]);
                    a[p][r] = c * apr - s * aqr;
                    a[q][r] = s * apr + c * aqr;
                }
                // Columns of the accumulated rotation are the eigenvectors.
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let mut order: [usize; K] = core::array::from_fn(|d| d);
    // Insertion sort: stable, no allocation.
    for i in 1..K {
        let mut j = i;
        while j > 0 && a[order[j]][order[j]] > a[order[j - 1]][order[j - 1]] {
            order.swap(j, j - 1);
            j -= 1;
        }
    }
    let axes = core::array::from_fn(|i| core::array::from_fn(|d| v[d][order[i]]));
    let values = core::array::from_fn(|i| a[order[i]][order[i]]);
    (axes, values)
}

/// The chosen expansion: what [`Kde::fit`] stores and [`Method::Expansion`] reports.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plan {
    major_axes: usize,
    major_degree: usize,
    minor_degree: usize,
    /// Core of the two groups: the encodings whose group radius falls in bins up to these
    /// ([`radius_bin`]; [`NO_CORE`]: none; beyond the last bin: all).
    major_bins: u8,
    minor_bins: u8,
}

impl Plan {
    fn terms<const K: usize>(&self) -> usize {
        expansion_terms(K, self.major_axes, self.major_degree, self.minor_degree)
    }

    /// Degree left for stored axis `d + 1` when axis `d`, with `rem` left, takes `j`: the
    /// major group's full degree where it starts (stored axis `K − major_axes`), else
    /// `rem − j` (the expansions' multi-index order, as [`fit_loop`] and [`eval_loop`] walk it).
    #[inline(always)]
    fn next_degree<const K: usize>(&self, d: usize, rem: usize, j: usize) -> usize {
        if d + 1 == K - self.major_axes {
            self.major_degree
        } else {
            rem - j
        }
    }

    /// Whether the last two stored axes are both in the major group, so that their terms are
    /// stored as blocks: for each index of the axes before them, the pairs `(i, j)` with
    /// `i + j ≤ r` (`r` the major degree left) in the order `t = i + j`, then `i` ([`fill_block`]),
    /// each block one run of the fit and of the evaluation (rows of the last axis alone average
    /// a few coefficients; its blocks, tens). A query's block table costs a multiply per entry,
    /// so blocks are taken only when the expansion holds at least four full blocks' worth of
    /// coefficients (never for `k = 2`, which is one block).
    fn blocked<const K: usize>(&self) -> bool {
        K >= 3 && self.major_axes >= 2 && self.terms::<K>() >= 4 * block_len(self.major_degree)
    }

    /// Degree of stored axis 0 (the minor group comes first, when there is one).
    fn first_degree<const K: usize>(&self) -> usize {
        if self.major_axes == K {
            self.major_degree
        } else {
            self.minor_degree
        }
    }
}

/// Most parts an expansion is cut into ([`Kde::fit`]'s planner tries 1 to this many).
const MAX_PARTS: usize = 8;

/// Fewest encodings per part when the expansion is cut into parts.
const MIN_PART: usize = 512;

/// Bins of the histogram of first principal coordinates that places the slabs' cuts.
const CUT_BINS: usize = 1024;

/// The chosen expansion in parts: part `j` holds the encodings nearer `centres[j]` than every
/// other centre (ties: the lowest `j`), each expanded about its centre with its own plan
/// (`None`: an empty part), all in the rotation `axes`.
#[derive(Debug, Clone, Copy)]
struct PartsPlan<const K: usize> {
    parts: usize,
    plans: [Option<Plan>; MAX_PARTS],
    centres: [[f64; K]; MAX_PARTS],
    axes: [[f64; K]; K],
}

impl<const K: usize> PartsPlan<K> {
    /// The part of `p`: its nearest centre.
    #[inline]
    fn part_of(&self, p: &Encoded<K>) -> usize {
        if self.parts == 1 {
            return 0;
        }
        nearest_centre(p, &self.centres[..self.parts])
    }
}

/// `(R (e − c) / h)_0`: the first principal coordinate of an encoding, in bandwidths.
#[inline]
fn first_coordinate<const K: usize>(
    p: &Encoded<K>,
    centre: &[f64; K],
    axis: &[f64; K],
    h: f64,
) -> f64 {
    let mut t = 0.0;
    for d in 0..K {
        t += axis[d] * ((p.z[d] as f64 - centre[d]) / h);
    }
    t
}

/// Cuts splitting every `stride`-th of `points` into `parts` slabs of about equal counts along
/// `axis`: bin edges of a [`CUT_BINS`]-bin histogram of the first principal coordinates
/// (deterministic, no sort). [`cluster_centres`] starts from these slabs' means.
fn slab_cuts<const K: usize>(
    points: &[Encoded<K>],
    centre: &[f64; K],
    axis: &[f64; K],
    h: f64,
    parts: usize,
    stride: usize,
) -> [f64; MAX_PARTS - 1] {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points.iter().step_by(stride) {
        let t = first_coordinate(p, centre, axis, h);
        lo = lo.min(t);
        hi = hi.max(t);
    }
    let mut cuts = [f64::INFINITY; MAX_PARTS - 1];
    let width = (hi - lo) / CUT_BINS as f64;
    if width.is_nan() || width <= 0.0 {
        return cuts;
    }
    let mut counts = [0u32; CUT_BINS];
    for p in points.iter().step_by(stride) {
        let t = first_coordinate(p, centre, axis, h);
        counts[(((t - lo) / width) as usize).min(CUT_BINS - 1)] += 1;
    }
    let n = points.iter().step_by(stride).count();
    let mut seen = 0usize;
    let mut next = 1;
    for (b, &c) in counts.iter().enumerate() {
        seen += c as usize;
        while next < parts && seen * parts >= next * n {
            cuts[next - 1] = lo + (b + 1) as f64 * width;
            next += 1;
        }
    }
    cuts
}

/// The slab of `p` between `cuts` ([`slab_cuts`]): how many cuts its first principal
/// coordinate reaches.
#[inline]
fn slab_of<const K: usize>(
    p: &Encoded<K>,
    cuts: &[f64],
    centre: &[f64; K],
    axis: &[f64; K],
    h: f64,
) -> usize {
    let t = first_coordinate(p, centre, axis, h);
    cuts.iter().filter(|&&c| t >= c).count()
}

/// Index of the centre nearest `p` (squared Euclidean distance in `f64`, summed axis by axis;
/// ties: the lowest index).
#[inline]
fn nearest_centre<const K: usize>(p: &Encoded<K>, centres: &[[f64; K]]) -> usize {
    let x: [f64; K] = core::array::from_fn(|d| p.z[d] as f64);
    let mut best = (f64::INFINITY, 0);
    for (j, c) in centres.iter().enumerate() {
        let mut d2 = 0.0;
        for d in 0..K {
            let v = x[d] - c[d];
            d2 += v * v;
        }
        if d2 < best.0 {
            best = (d2, j);
        }
    }
    best.1
}

/// Encodings the planner looks at to choose a split (every `n / PLAN_SAMPLE`-th, rounded up).
const PLAN_SAMPLE: usize = 2048;

/// Lloyd iterations of [`cluster_centres`].
const CLUSTER_ITERATIONS: usize = 4;

/// Centres of `parts` Voronoi parts of `points`, from every `stride`-th encoding: the means of
/// equal-count slabs along the first principal axis `axis` ([`slab_cuts`]), then
/// [`CLUSTER_ITERATIONS`] Lloyd (k-means) iterations, each assigning the sample to its nearest
/// centre and moving every centre to its encodings' mean (a centre left without encodings
/// stays). k-means makes the parts' squared radii small on every axis, which is what sets an
/// expansion's degree (module docs). Deterministic: no random choice, sums in a fixed order.
fn cluster_centres<const K: usize>(
    points: &[Encoded<K>],
    centre: &[f64; K],
    axis: &[f64; K],
    h: f64,
    parts: usize,
    stride: usize,
) -> [[f64; K]; MAX_PARTS] {
    let cuts = slab_cuts(points, centre, axis, h, parts, stride);
    let mut centres = [*centre; MAX_PARTS];
    let mut sums = [[0.0f64; K]; MAX_PARTS];
    let mut counts = [0usize; MAX_PARTS];
    for it in 0..=CLUSTER_ITERATIONS {
        for p in points.iter().step_by(stride) {
            let j = if it == 0 {
                slab_of(p, &cuts[..parts - 1], centre, axis, h)
            } else {
                nearest_centre(p, &centres[..parts])
            };
            for d in 0..K {
                sums[j][d] += p.z[d] as f64;
            }
            counts[j] += 1;
        }
        for j in 0..parts {
            if counts[j] > 0 {
                for d in 0..K {
                    centres[j][d] = sums[j][d] / counts[j] as f64;
                }
            }
        }
        sums = [[0.0; K]; MAX_PARTS];
        counts = [0; MAX_PARTS];
    }
    centres
}

/// A fitted expansion over the core encodings `points[split..]`.
#[derive(Debug)]
struct Expansion<'a> {
    /// Centre (`K`), rotation rows (`K²`), coefficients.
    storage: &'a [f64],
    plan: Plan,
    /// Largest distance of a core encoding from the centre, in bandwidths (query cutoff).
    core_radius: f64,
    /// Its core encodings are `points[start..end]` (a k-d tree of their own).
    start: usize,
    end: usize,
}

/// Rotated, scaled offset `ξ = R (x − c) / h` of `x` (module docs).
#[inline]
fn rotate<const K: usize>(x: &[f64; K], centre: &[f64], rows: &[f64], inv_h: f64) -> [f64; K] {
    let off: [f64; K] = core::array::from_fn(|d| (x[d] - centre[d]) * inv_h);
    core::array::from_fn(|i| {
        let row = &rows[i * K..(i + 1) * K];
        let mut s = 0.0;
        for d in 0..K {
            s += row[d] * off[d];
        }
        s
    })
}

/// `|ξ_{..g}|²` and `|ξ_{g..}|²` (major and minor groups in sorted order; minor and major
/// in stored order with `g` the number of minor axes).
#[inline]
fn group_norms2<const K: usize>(xi: &[f64; K], g: usize) -> (f64, f64) {
    let (mut major, mut minor) = (0.0, 0.0);
    for (d, v) in xi.iter().enumerate() {
        if d < g {
            major += v * v;
        } else {
            minor += v * v;
        }
    }
    (major, minor)
}

/// Encodings added to the coefficients per pass: each coefficient is loaded once per batch.
const FIT_BATCH: usize = 8;

/// The queries' powers `η_d^j`, lanes side by side: `[axis][degree][lane]`.
type Powers<const K: usize, const Q: usize> = [[[f64; Q]; MAX_EXPANSION_DEGREE + 1]; K];

/// The queries' block of the last two stored axes ([`fill_block`]), lanes side by side.
type Block<const Q: usize> = [[f64; Q]; BLOCK_TERMS];

/// [`evaluate_terms`] from axis 0 in the widest build this CPU runs ([`isa`]); the sums only.
#[inline(always)]
fn dispatch_terms<const K: usize, const Q: usize, const BLOCKED: bool>(
    first: usize,
    plan: &Plan,
    coeffs: &[f64],
    pw: &Powers<K, Q>,
    blk: &Block<Q>,
) -> [f64; Q] {
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    let (s, _) = match isa() {
        // SAFETY: the CPU runs AVX-512F.
        Isa::Avx512 => unsafe {
            evaluate_terms_avx512::<K, Q, BLOCKED>(0, first, plan, coeffs, pw, blk)
        },
        // SAFETY: the CPU runs AVX2.
        Isa::Avx2 => unsafe {
            evaluate_terms_avx2::<K, Q, BLOCKED>(0, first, plan, coeffs, pw, blk)
        },
        Isa::Baseline => evaluate_terms::<K, Q, BLOCKED>(0, first, plan, coeffs, pw, blk),
    };
    #[cfg(not(all(target_arch = "x86_64", not(miri))))]
    let (s, _) = evaluate_terms::<K, Q, BLOCKED>(0, first, plan, coeffs, pw, blk);
    s
}

/// Entries of a block of the last two stored axes at the largest degree: `C(D + 2, 2)` with
/// `D =` [`MAX_EXPANSION_DEGREE`].
const BLOCK_TERMS: usize = block_len(MAX_EXPANSION_DEGREE);

/// Coefficients of a block of the last two stored axes with `r` degree left: the pairs
/// `(i, j)`, `i + j ≤ r`, `C(r + 2, 2)` of them.
#[inline(always)]
const fn block_len(r: usize) -> usize {
    (r + 1) * (r + 2) / 2
}

/// One block's products `x[i] · y[t − i]` in the block order, `t = 0..=top`, then
/// `i = 0..=t` (so the block with `r` degree left is the first [`block_len`]`(r)` of them),
/// lane by lane: `out[t(t+1)/2 + i][l] = x[i][l] · y[t − i][l]`.
#[inline(always)]
fn fill_block<const L: usize>(out: &mut [[f64; L]], x: &[[f64; L]], y: &[[f64; L]], top: usize) {
    let mut idx = 0;
    for t in 0..=top {
        for i in 0..=t {
            for l in 0..L {
                out[idx][l] = x[i][l] * y[t - i][l];
            }
            idx += 1;
        }
    }
}

/// Queries evaluated together by [`Kde::evaluate`] with an expansion: each coefficient is
/// loaded once per batch.
const QUERY_BATCH: usize = 4;

/// [`QUERY_BATCH`] where the AVX-512 loops run: one 512-bit register of lanes.
#[cfg(all(target_arch = "x86_64", not(miri)))]
const WIDE_QUERY_BATCH: usize = 8;

/// [`Kde::outlier_part`]: a finished density, or the query and its outliers' kernel sum.
enum Partial<const K: usize> {
    Done(f64),
    Outliers([f64; K], f64),
}

/// Per-encoding tables of one batch of the fit, `ξ_d^j / j!`: by axis, encoding and degree
/// (`rows[d][b][j]`, a row of the last axis as one contiguous slice per encoding), again lane
/// by lane (`lanes[d][j][b]`: a prefix times a degree is one vector multiply, not a gather
/// across the batch), and, for a blocked plan ([`Plan::blocked`]), each encoding's block of
/// the last two axes (`block[b]`, [`fill_block`] of their rows).
struct Tables<const K: usize> {
    rows: [[[f64; MAX_EXPANSION_DEGREE + 1]; FIT_BATCH]; K],
    lanes: [[[f64; FIT_BATCH]; MAX_EXPANSION_DEGREE + 1]; K],
    block: [[f64; BLOCK_TERMS]; FIT_BATCH],
}

impl<const K: usize> Tables<K> {
    const ZERO: Self = Self {
        rows: [[[0.0; MAX_EXPANSION_DEGREE + 1]; FIT_BATCH]; K],
        lanes: [[[0.0; FIT_BATCH]; MAX_EXPANSION_DEGREE + 1]; K],
        block: [[0.0; BLOCK_TERMS]; FIT_BATCH],
    };

    /// Fill `lanes` from `rows` up to degree `top` (every axis but the last, whose rows are
    /// read as rows), and `block` up to the major degree when the plan is blocked.
    fn derive(&mut self, top: usize, plan: &Plan) {
        for d in 0..K - 1 {
            for j in 0..=top {
                for b in 0..FIT_BATCH {
                    self.lanes[d][j][b] = self.rows[d][b][j];
                }
            }
        }
        if plan.blocked::<K>() {
            for b in 0..FIT_BATCH {
                let x = self.rows[K - 2][b].as_chunks::<1>().0;
                let y = self.rows[K - 1][b].as_chunks::<1>().0;
                let out = self.block[b].as_chunks_mut::<1>().0;
                fill_block(out, x, y, plan.major_degree);
            }
        }
    }
}

/// One run of the fit (a row of the last axis, or a block of the last two; its `len`
/// coefficients start `c`, which may run on past them): the batch's first `count` encodings'
/// terms `prefix[b] · t[b][i]` added to coefficient `i`, in encoding order.
/// Inlined into each build of [`fit_loop`].
#[inline(always)]
fn fit_row<const W: usize>(
    c: &mut [f64],
    len: usize,
    t: &[[f64; W]; FIT_BATCH],
    prefix: &[f64; FIT_BATCH],
    count: usize,
) {
    if count == FIT_BATCH {
        // Each coefficient is loaded and stored once per batch, and receives the batch's
        // terms in encoding order (the same sums as one encoding at a time). Four at a time;
        // the run's last 1–3 coefficients too, when the coefficients and the table reach
        // past them: the lanes past the run are computed from whatever lies there and never
        // stored.
        let full = len / 4 * 4;
        for (i, c) in c[..full].chunks_exact_mut(4).enumerate() {
            let mut v = [c[0], c[1], c[2], c[3]];
            for b in 0..FIT_BATCH {
                let t = &t[b][4 * i..4 * i + 4];
                for l in 0..4 {
                    v[l] += prefix[b] * t[l];
                }
            }
            c.copy_from_slice(&v);
        }
        if full == len {
            return;
        }
        if full + 4 <= c.len() && full + 4 <= W {
            let c = &mut c[full..full + 4];
            let mut v = [c[0], c[1], c[2], c[3]];
            for b in 0..FIT_BATCH {
                let t = &t[b][full..full + 4];
                for l in 0..4 {
                    v[l] += prefix[b] * t[l];
                }
            }
            c[..len - full].copy_from_slice(&v[..len - full]);
        } else {
            for (i, c) in c[full..len].iter_mut().enumerate() {
                let mut v = *c;
                for b in 0..FIT_BATCH {
                    v += prefix[b] * t[b][full + i];
                }
                *c = v;
            }
        }
    } else {
        for b in 0..count {
            for (c, &t) in c[..len].iter_mut().zip(&t[b][..len]) {
                *c += prefix[b] * t;
            }
        }
    }
}

/// One run of the evaluation (a row of the last axis, or a block of the last two):
/// `Σ_i c_i · w_i[l]` per lane `l`, in four partial sums in a fixed order (deterministic, and
/// not one long dependency chain). Inlined into each build of [`eval_loop`].
#[inline(always)]
fn eval_row<const Q: usize>(c: &[f64], w: &[[f64; Q]]) -> [f64; Q] {
    let mut s = [[0.0f64; Q]; 4];
    let mut chunks = c.chunks_exact(4).zip(w.chunks_exact(4));
    for (cc, ww) in &mut chunks {
        for p in 0..4 {
            for l in 0..Q {
                s[p][l] += cc[p] * ww[p][l];
            }
        }
    }
    let tail = c.len() / 4 * 4;
    for i in tail..c.len() {
        for l in 0..Q {
            s[0][l] += c[i] * w[i][l];
        }
    }
    core::array::from_fn(|l| (s[0][l] + s[1][l]) + (s[2][l] + s[3][l]))
}

/// The expansion's fit loop [`accumulate`], written once and compiled for the baseline target
/// and with AVX2 enabled ([`accumulate_avx2`], taken when [`isa`] finds AVX2 or AVX-512F:
/// AVX-512 builds, with masked rows or with a row's chunks held in registers, measured
/// slower), each for plans with and without blocks (`BLOCKED`, [`Plan::blocked`]). The
/// innermost runs (the last axis's rows, or the last two axes' blocks) are inlined
/// ([`fit_row`]), so no call is made per run.
/// Both copies do the same IEEE multiplies and adds in the same order (Rust never fuses a
/// multiply and an add into an FMA by itself, and AVX2 does not enable FMA), only in wider
/// registers: the same bits on every x86-64 CPU.
macro_rules! fit_loop {
    ($acc:ident $(, #[$attr:meta])*) => {
    /// Add `prefix[b] · Π_d tab[b][d][α_d]` for the batch's first `count` encodings, in order, to
    /// every coefficient `α` (in the expansion's order) from axis `d` on, with `rem` degree left in
    /// `d`'s group; returns the number of coefficients visited. Stored axes run minor group first,
    /// so the innermost loops run over the major group's long degree range. Each coefficient
    /// receives the encodings' terms in their order, as one encoding at a time would add them.
    /// With `BLOCKED`, the last two axes' product `tab[b][K−2][i] · tab[b][K−1][j]` is one
    /// factor, taken from the block table.
    $(#[$attr])*
        fn $acc<const K: usize, const BLOCKED: bool>(
        d: usize,
        rem: usize,
        plan: &Plan,
        coeffs: &mut [f64],
        tab: &Tables<K>,
        prefix: &[f64; FIT_BATCH],
        count: usize,
    ) -> usize {
        if BLOCKED && d + 2 == K {
            let len = block_len(rem);
            fit_row(coeffs, len, &tab.block, prefix, count);
            return len;
        }
        if d == K - 1 {
            fit_row(coeffs, rem + 1, &tab.rows[d], prefix, count);
            return rem + 1;
        }
        if d + 2 + BLOCKED as usize == K {
            // The innermost runs inline: no call (and its spills) per run. (One loop with the
            // branch inside measured 25% slower: it is not unswitched.)
            let mut used = 0;
            for j in 0..=rem {
                let next = plan.next_degree::<K>(d, rem, j);
                let p: [f64; FIT_BATCH] = core::array::from_fn(|b| prefix[b] * tab.lanes[d][j][b]);
                let len = if BLOCKED {
                    let len = block_len(next);
                    fit_row(&mut coeffs[used..], len, &tab.block, &p, count);
                    len
                } else {
                    fit_row(&mut coeffs[used..], next + 1, &tab.rows[d + 1], &p, count);
                    next + 1
                };
                used += len;
            }
            return used;
        }
        let mut used = 0;
        for j in 0..=rem {
            let next = plan.next_degree::<K>(d, rem, j);
            let p: [f64; FIT_BATCH] = core::array::from_fn(|b| prefix[b] * tab.lanes[d][j][b]);
            used += $acc::<K, BLOCKED>(d + 1, next, plan, &mut coeffs[used..], tab, &p, count);
        }
        used
    }
    };
}

/// The expansion's query loop [`evaluate_terms`], written once and compiled for the baseline
/// target, with AVX2 ([`evaluate_terms_avx2`]) and with AVX-512F ([`evaluate_terms_avx512`],
/// run with [`WIDE_QUERY_BATCH`] lanes), chosen by [`isa`], each with and without blocks: the
/// same operations in the same order per lane (as [`fit_loop`]'s), so the same bits.
macro_rules! eval_loop {
    ($eval:ident $(, #[$attr:meta])*) => {
    /// `Σ_α coeffs_α Π_d pw[d][α_d][l]` from axis `d` on (the order of [`accumulate`]) for each
    /// of `Q` queries (lanes `l`), and the number of coefficients read. Each lane's sums run in
    /// the same order whatever `Q`, so a batch gives each query the bits it gets alone. With
    /// `BLOCKED`, the last two axes' products are `blk` ([`fill_block`] of their powers).
    $(#[$attr])*
        fn $eval<const K: usize, const Q: usize, const BLOCKED: bool>(
        d: usize,
        rem: usize,
        plan: &Plan,
        coeffs: &[f64],
        pw: &[[[f64; Q]; MAX_EXPANSION_DEGREE + 1]; K],
        blk: &[[f64; Q]],
    ) -> ([f64; Q], usize) {
        if BLOCKED && d + 2 == K {
            let len = block_len(rem);
            return (eval_row(&coeffs[..len], &blk[..len]), len);
        }
        if d == K - 1 {
            return (eval_row(&coeffs[..=rem], &pw[d][..=rem]), rem + 1);
        }
        let mut s = [0.0; Q];
        let mut used = 0;
        for (j, w) in pw[d][..=rem].iter().enumerate() {
            let next = plan.next_degree::<K>(d, rem, j);
            // The innermost runs inline: no call (and its spills) per run.
            let (v, u) = if BLOCKED && d + 3 == K {
                let len = block_len(next);
                (eval_row(&coeffs[used..used + len], &blk[..len]), len)
            } else if !BLOCKED && d + 2 == K {
                (eval_row(&coeffs[used..=used + next], &pw[d + 1][..=next]), next + 1)
            } else {
                $eval::<K, Q, BLOCKED>(d + 1, next, plan, &coeffs[used..], pw, blk)
            };
            for l in 0..Q {
                s[l] += w[l] * v[l];
            }
            used += u;
        }
        (s, used)
    }
    };
}

fit_loop!(accumulate);
#[cfg(all(target_arch = "x86_64", not(miri)))]
fit_loop!(accumulate_avx2, #[target_feature(enable = "avx2")]);
eval_loop!(evaluate_terms);
#[cfg(all(target_arch = "x86_64", not(miri)))]
eval_loop!(evaluate_terms_avx2, #[target_feature(enable = "avx2")]);
#[cfg(all(target_arch = "x86_64", not(miri)))]
eval_loop!(evaluate_terms_avx512, #[target_feature(enable = "avx512f")]);

/// The `i`-th point of the Halton sequence in `[0, 1)^K` (bases 2, 3, 5, …, 19).
fn halton<const K: usize>(i: usize) -> [f64; K] {
    const BASES: [usize; 8] = [2, 3, 5, 7, 11, 13, 17, 19];
    core::array::from_fn(|d| {
        let b = BASES[d];
        let (mut f, mut r, mut n) = (1.0f64, 0.0f64, i + 1);
        while n > 0 {
            f /= b as f64;
            r += f * (n % b) as f64;
            n /= b;
        }
        r
    })
}

/// Write an expansion's header into `storage` (zeroed first, as long as its plan needs): the
/// centre, then the rotation's rows in stored order (minor axes first, then the major ones;
/// see [`accumulate`]).
fn write_header<const K: usize>(
    storage: &mut [f64],
    plan: &Plan,
    centre: &[f64; K],
    axes: &[[f64; K]; K],
) {
    storage.fill(0.0);
    let (c, rest) = storage.split_at_mut(K);
    c.copy_from_slice(centre);
    let minor_axes = K - plan.major_axes;
    for i in 0..K {
        let axis = if i < minor_axes {
            plan.major_axes + i
        } else {
            i - minor_axes
        };
        rest[i * K..(i + 1) * K].copy_from_slice(&axes[axis]);
    }
}

/// Whether `p` is in the core of the expansion whose header `storage` holds: the planner's
/// bins, from the same sums of the same rotated offsets, so the core is exactly the encodings
/// whose truncation error the planner bounded.
fn in_core<const K: usize>(storage: &[f64], plan: &Plan, p: &Encoded<K>, inv_h: f64) -> bool {
    let (c, rest) = storage.split_at(K);
    let x: [f64; K] = core::array::from_fn(|d| p.z[d] as f64);
    let (minor, major) = group_norms2(&rotate(&x, c, &rest[..K * K], inv_h), K - plan.major_axes);
    let within = |a2: f64, last: u8| last != NO_CORE && radius_bin(a2) <= last as usize;
    within(major, plan.major_bins) && within(minor, plan.minor_bins)
}

/// Move the encodings `keep` accepts to the end of `points`, the others first (a
/// deterministic two-pointer partition); returns where the kept ones start.
fn partition_last<const K: usize>(
    points: &mut [Encoded<K>],
    keep: impl Fn(&Encoded<K>) -> bool,
) -> usize {
    let (mut i, mut j) = (0, points.len());
    while i < j {
        if keep(&points[i]) {
            j -= 1;
            points.swap(i, j);
        } else {
            i += 1;
        }
    }
    i
}

/// Fit the planned expansion(s) ([`PartsPlan`]) into `storage`: reorders `points` into the
/// outliers' k-d tree, then each part's core as its own tree, in part order. Returns where the
/// cores start and the parts.
fn build_parts<'a, const K: usize>(
    points: &mut [Encoded<K>],
    storage: &'a mut [f64],
    pp: &PartsPlan<K>,
    h: f64,
) -> (usize, [Option<Expansion<'a>>; MAX_PARTS]) {
    let inv_h = 1.0 / h;
    // Headers first: the core test reads each part's centre and rotation from its own.
    let mut slices: [&'a mut [f64]; MAX_PARTS] = core::array::from_fn(|_| Default::default());
    let mut rest: &'a mut [f64] = storage;
    for j in 0..pp.parts {
        if let Some(plan) = &pp.plans[j] {
            let (s, r) = rest.split_at_mut(K + K * K + plan.terms::<K>());
            write_header(s, plan, &pp.centres[j], &pp.axes);
            slices[j] = s;
            rest = r;
        }
    }
    let core_of = |p: &Encoded<K>| -> Option<usize> {
        let j = pp.part_of(p);
        let plan = pp.plans[j].as_ref()?;
        in_core(&*slices[j], plan, p, inv_h).then_some(j)
    };
    // Outliers first, then the cores part by part.
    let split = partition_last(points, |p| core_of(p).is_some());
    let mut bounds = [points.len(); MAX_PARTS + 1];
    bounds[0] = split;
    let mut start = split;
    for j in 0..pp.parts {
        if j + 1 < pp.parts {
            // Part j's core first in what remains: the others last. Every encoding from
            // `split` on is in the core of the part it belongs to.
            let cut = partition_last(&mut points[start..], |p| pp.part_of(p) != j);
            start += cut;
        } else {
            start = points.len();
        }
        bounds[j + 1] = start;
    }
    build(&mut points[..split], 0);
    // The fitted parts first (an empty part has none), so `parts[0]` is `Some` exactly when
    // there is an expansion.
    let mut parts = [const { None }; MAX_PARTS];
    let mut fitted = 0;
    for j in 0..pp.parts {
        let (lo, hi) = (bounds[j], bounds[j + 1]);
        build(&mut points[lo..hi], 0);
        if let Some(plan) = &pp.plans[j] {
            let s = core::mem::take(&mut slices[j]);
            let core_radius = fit_core(&points[lo..hi], s, plan, inv_h);
            let storage: &'a [f64] = s;
            parts[fitted] = Some(Expansion {
                storage,
                plan: *plan,
                core_radius,
                start: lo,
                end: hi,
            });
            fitted += 1;
        }
    }
    (split, parts)
}

/// Add the core encodings `points` to the coefficients of the expansion whose header
/// `storage` holds; returns the largest distance of one from the centre, in bandwidths.
/// Not inlined: its tables (about 60–100 KB) are on the stack only while an expansion is fitted.
#[inline(never)]
fn fit_core<const K: usize>(
    points: &[Encoded<K>],
    storage: &mut [f64],
    plan: &Plan,
    inv_h: f64,
) -> f64 {
    let (c, rest) = storage.split_at_mut(K);
    let (rows, coeffs) = rest.split_at_mut(K * K);
    let offset = |p: &Encoded<K>| {
        let x: [f64; K] = core::array::from_fn(|d| p.z[d] as f64);
        rotate(&x, c, rows, inv_h)
    };
    let mut core_radius = 0.0f64;
    let mut tab = Tables::<K>::ZERO;
    // `ξ^0 / 0! = 1` for every encoding, axis and batch.
    for row in tab.rows.iter_mut().flatten() {
        row[0] = 1.0;
    }
    let blocked = plan.blocked::<K>();
    let top = plan.major_degree.max(plan.minor_degree);
    for batch in points.chunks(FIT_BATCH) {
        let mut prefix = [0.0f64; FIT_BATCH];
        // ξ per axis and encoding (0 past the batch's end, never read).
        let mut xi = [[0.0f64; FIT_BATCH]; K];
        for (b, p) in batch.iter().enumerate() {
            let x = offset(p);
            let a2: f64 = x.iter().map(|v| v * v).sum();
            core_radius = core_radius.max(libm::sqrt(a2));
            for d in 0..K {
                xi[d][b] = x[d];
            }
            prefix[b] = exp_neg(0.5 * a2);
        }
        // `ξ_d^j / j! = (ξ_d^{j−1} / (j−1)!) · ξ_d / j`, the batch's encodings side by side
        // (their chains of multiplies and divisions run in parallel), each value as one
        // encoding at a time computes it.
        let mut cur = [[1.0f64; FIT_BATCH]; K];
        for j in 1..=top {
            let jf = j as f64;
            for d in 0..K {
                for b in 0..FIT_BATCH {
                    cur[d][b] = cur[d][b] * xi[d][b] / jf;
                }
                for b in 0..FIT_BATCH {
                    tab.rows[d][b][j] = cur[d][b];
                }
            }
        }
        tab.derive(top, plan);
        let n = batch.len();
        if blocked {
            dispatch_accumulate::<K, true>(plan, coeffs, &tab, &prefix, n);
        } else {
            dispatch_accumulate::<K, false>(plan, coeffs, &tab, &prefix, n);
        }
    }
    core_radius
}

/// [`accumulate`] from axis 0 in the widest build this CPU runs ([`isa`]).
#[inline(always)]
fn dispatch_accumulate<const K: usize, const BLOCKED: bool>(
    plan: &Plan,
    coeffs: &mut [f64],
    tab: &Tables<K>,
    prefix: &[f64; FIT_BATCH],
    count: usize,
) {
    let first = plan.first_degree::<K>();
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    match isa() {
        // SAFETY: the CPU runs AVX2 (AVX-512 CPUs too: AVX-512 builds of the fit, with
        // masked rows or with rows held in registers, measured slower).
        Isa::Avx2 | Isa::Avx512 => unsafe {
            accumulate_avx2::<K, BLOCKED>(0, first, plan, coeffs, tab, prefix, count)
        },
        Isa::Baseline => accumulate::<K, BLOCKED>(0, first, plan, coeffs, tab, prefix, count),
    };
    #[cfg(not(all(target_arch = "x86_64", not(miri))))]
    accumulate::<K, BLOCKED>(0, first, plan, coeffs, tab, prefix, count);
}

/// How a fitted [`Kde`] evaluates densities ([`Kde::method`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// `k = 1`: cubic interpolation of a grid of exact truncated sums.
    Grid,
    /// Exact truncated sum over the k-d tree.
    Tree,
    /// Taylor expansion about the encodings' mean in principal axes (the first `major_axes`
    /// to total degree `major_degree`, the others to `minor_degree`), plus the exact truncated
    /// sum over the `outliers` encodings beyond its core radii.
    Expansion {
        /// Parts (Voronoi parts about k-means centres, each expanded about its own centre
        /// with its own plan; 1: one expansion about the mean). The degrees below are the
        /// largest over the parts.
        parts: usize,
        /// Coefficients over all parts (a query's multiply-adds).
        coefficients: usize,
        /// Principal axes in the major group.
        major_axes: usize,
        /// Total degree of the major group.
        major_degree: usize,
        /// Total degree of the minor group (0 when it is empty).
        minor_degree: usize,
        /// Encodings summed exactly.
        outliers: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan of `g` major axes to degree `dm` and the rest to `dn` (core bins unused).
    fn test_plan(g: usize, dm: usize, dn: usize) -> Plan {
        Plan {
            major_axes: g,
            major_degree: dm,
            minor_degree: dn,
            major_bins: 0,
            minor_bins: 0,
        }
    }
    use crate::rng::unit_f64;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    fn normal(rng: &mut Pcg64) -> f32 {
        let u = unit_f64(rng).max(1e-300);
        let v = unit_f64(rng);
        (libm::sqrt(-2.0 * libm::log(u)) * libm::cos(2.0 * core::f64::consts::PI * v)) as f32
    }

    /// [`build_grid`] as it was before its recurrences were interleaved: one encoding at a
    /// time, each over its nodes in order.
    fn grid_one_at_a_time(
        points: &[Encoded<1>],
        h: f64,
        radius: f64,
        lo: f64,
        hi: f64,
    ) -> Vec<f64> {
        let step = h / GRID_STEPS_PER_BANDWIDTH;
        let (a, b) = (lo - radius, hi + radius);
        let m = libm::ceil((b - a) / step) as usize + 4;
        let mut values = vec![0.0f64; m];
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
            let d0 = x0 + first as f64 * step - e;
            let mut term = exp_neg(d0 * d0 * inv_2h2);
            let mut ratio = exp_neg((2.0 * d0 * step + step * step) * inv_2h2);
            for v in &mut values[first..=last as usize] {
                *v += term;
                term *= ratio;
                ratio *= q;
            }
        }
        values
    }

    #[test]
    fn the_interleaved_grid_has_the_bits_of_one_encoding_at_a_time() {
        let h = 0.05;
        let mut rng = Pcg64::seed_from_u64(11);
        // Collapsed, clustered, spread and in tree order; counts that leave a partial group;
        // groups whose ranges are disjoint (far apart) or nested; a radius beyond the range.
        for (case, n) in [
            (0usize, 1usize),
            (0, 3),
            (0, 4),
            (0, 997),
            (1, 1000),
            (2, 1001),
            (3, 64),
        ] {
            let mut pts: Vec<Encoded<1>> = match case {
                0 => (0..n)
                    .map(|_| Encoded {
                        z: [0.01 * normal(&mut rng)],
                        source: 0,
                    })
                    .collect(),
                1 => random_points::<1>(n, 5),
                2 => (0..n)
                    .map(|_| Encoded {
                        z: [(unit_f64(&mut rng) * 20.0 - 10.0) as f32],
                        source: 0,
                    })
                    .collect(),
                _ => (0..n)
                    .map(|i| Encoded {
                        z: [if i % 2 == 0 { -3.0 } else { 3.0 } + 0.001 * i as f32],
                        source: 0,
                    })
                    .collect(),
            };
            if case == 1 {
                build(&mut pts, 0);
            }
            let (lo, hi) = pts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), p| {
                    (l.min(p.z[0] as f64), u.max(p.z[0] as f64))
                });
            for radius in [6.0 * h, 0.5 * h] {
                let want = grid_one_at_a_time(&pts, h, radius, lo, hi);
                let mut storage = vec![0.0f64; want.len() + 7];
                let grid = build_grid(&pts, &mut storage, h, radius, lo, hi).expect("it fits");
                assert_eq!(grid.values.len(), want.len());
                for (i, (g, w)) in grid.values.iter().zip(&want).enumerate() {
                    assert_eq!(g.to_bits(), w.to_bits(), "case {case}, n {n}, node {i}");
                }
            }
        }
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
        for h in [
            0.0,
            -0.05,
            f32::NAN,
            f32::INFINITY,
            1e-45,
            9.9e-7,
            1.001e3,
            3e38,
        ] {
            assert!(Bandwidth::new(h).is_err(), "{h}");
        }
        for h in [*Bandwidth::RANGE.start(), 0.05, *Bandwidth::RANGE.end()] {
            assert_eq!(Bandwidth::new(h).map(Bandwidth::get), Ok(h));
        }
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

    /// A `sd`-wide 2-D sheet bent into `K` dimensions (a VAE's encodings of states on a 2-D
    /// manifold), with `noise` (bandwidths) off the sheet, scaled so its widest axis spans
    /// `width` bandwidths: the collapsed case of the issue (3.5 bandwidths at β = 1).
    fn sheet<const K: usize>(n: usize, width: f32, noise: f32, seed: u64) -> Vec<Encoded<K>> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let a: Vec<[f32; 3]> = (0..K)
            .map(|_| [normal(&mut rng), normal(&mut rng), normal(&mut rng)])
            .collect();
        let mut pts: Vec<Encoded<K>> = (0..n)
            .map(|i| {
                let u = unit_f64(&mut rng) as f32 - 0.5;
                let v = unit_f64(&mut rng) as f32 - 0.5;
                Encoded {
                    z: core::array::from_fn(|d| a[d][0] * u + a[d][1] * v + 0.5 * a[d][2] * u * v),
                    source: i as u32,
                }
            })
            .collect();
        let h = Bandwidth::DEFAULT.get();
        let extent = (0..K)
            .map(|d| {
                let lo = pts.iter().map(|p| p.z[d]).fold(f32::INFINITY, f32::min);
                let hi = pts.iter().map(|p| p.z[d]).fold(f32::NEG_INFINITY, f32::max);
                hi - lo
            })
            .fold(0.0f32, f32::max);
        for p in &mut pts {
            for d in 0..K {
                p.z[d] = 0.2 + p.z[d] * width * h / extent + noise * h * normal(&mut rng);
            }
        }
        pts
    }

    /// An isotropic Gaussian blob of standard deviation `sd` bandwidths.
    fn blob<const K: usize>(n: usize, sd: f32, seed: u64) -> Vec<Encoded<K>> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let h = Bandwidth::DEFAULT.get();
        (0..n)
            .map(|i| Encoded {
                z: core::array::from_fn(|_| -0.1 + sd * h * normal(&mut rng)),
                source: i as u32,
            })
            .collect()
    }

    /// `clusters` tight blobs (0.3 bandwidths) about 40 bandwidths apart.
    fn clustered<const K: usize>(n: usize, clusters: usize, seed: u64) -> Vec<Encoded<K>> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let h = Bandwidth::DEFAULT.get();
        let centres: Vec<[f32; K]> = (0..clusters)
            .map(|_| core::array::from_fn(|_| 40.0 * h * unit_f64(&mut rng) as f32))
            .collect();
        (0..n)
            .map(|i| Encoded {
                z: core::array::from_fn(|d| centres[i % clusters][d] + 0.3 * h * normal(&mut rng)),
                source: i as u32,
            })
            .collect()
    }

    /// Worst `|fast − naive| / max naive` over candidates drawn as GENE draws them (uniform in
    /// the box widened by 3h) plus points near encodings, and the method used.
    fn error_against_naive<const K: usize>(
        mut pts: Vec<Encoded<K>>,
        storage_len: usize,
        queries: usize,
        seed: u64,
    ) -> (f64, Method) {
        let reference = pts.clone();
        let mut storage = vec![0.0; storage_len];
        let h = Bandwidth::DEFAULT;
        let kde = Kde::fit(&mut pts, &mut storage, h).unwrap();
        let (lo, hi) = kde.bounds();
        let within = crate::sampling::CandidateBox::around(&lo, &hi, h);
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut zs = vec![[0.0f32; K]; queries];
        crate::sampling::draw_candidates(&within, &mut zs, &mut rng);
        for i in 0..queries / 4 {
            let e = reference[(i * 7919) % reference.len()].z;
            zs.push(core::array::from_fn(|d| e[d] + 0.01 * normal(&mut rng)));
        }
        // The batched evaluation gives every query the bits it gets alone, whatever the path
        // (grid, tree, expansion, beyond the cutoff, far away, NaN) and the batch's tail.
        let mut all = zs.clone();
        all.extend([
            [f32::NAN; K],
            [1e3; K],
            core::array::from_fn(|d| hi[d] + 0.5),
        ]);
        let turn = 3 * all.len() / 7;
        all.rotate_left(turn);
        let mut batched = vec![0.0; all.len()];
        kde.evaluate(&all, &mut batched).unwrap();
        for (z, b) in all.iter().zip(&batched) {
            assert_eq!(kde.density(z).to_bits(), b.to_bits(), "{z:?}");
        }
        let naive: Vec<f64> = zs.iter().map(|z| naive_density(&reference, z, h)).collect();
        let max = naive.iter().cloned().fold(0.0, f64::max);
        assert!(max > 0.0);
        let worst = zs
            .iter()
            .zip(&naive)
            .map(|(z, want)| (kde.density(z) - want).abs())
            .fold(0.0f64, f64::max);
        (worst / max, kde.method())
    }

    const STORAGE: usize = 1 << 18;

    fn is_expansion(m: Method) -> bool {
        matches!(m, Method::Expansion { .. })
    }

    /// Collapsed encodings `width` bandwidths wide: a sheet and an isotropic blob.
    fn collapsed_cases<const K: usize>(width: f32, seed: u64) {
        let n = if cfg!(miri) { 300 } else { 6000 };
        for (name, pts) in [
            ("sheet", sheet::<K>(n, width, 0.02, seed)),
            ("blob", blob::<K>(n, width / 12.0, seed + 1)),
        ] {
            let (err, method) = error_against_naive(pts, STORAGE, 600, seed + 2);
            assert!(
                err <= 1e-6,
                "k={K} {name} {width}h: error {err:e} of sup f ({method:?})"
            );
            assert!(is_expansion(method), "k={K} {name} {width}h: {method:?}");
        }
    }

    #[test]
    fn collapsed_encodings_take_the_expansion_within_bound() {
        // The reference refit's width (3.5 bandwidths) for k ≤ 5; in 8 dimensions the
        // expansion pays only for encodings about one bandwidth wide (DESIGN's PyTorch run).
        collapsed_cases::<2>(3.5, 21);
        collapsed_cases::<5>(3.5, 22);
        collapsed_cases::<8>(0.5, 23);
    }

    #[test]
    fn one_dimensional_collapsed_takes_the_grid_or_the_expansion_within_bound() {
        let pts = sheet::<1>(6000, 3.5, 0.02, 24);
        // Room for the grid: the grid. Too little for it: the expansion.
        let (err, method) = error_against_naive(pts.clone(), 8192, 600, 25);
        assert!(err <= 1e-6 && method == Method::Grid, "{err:e} {method:?}");
        let (err, method) = error_against_naive(pts, 300, 600, 25);
        assert!(err <= 1e-6 && is_expansion(method), "{err:e} {method:?}");
    }

    fn spread_and_clustered<const K: usize>(seed: u64) {
        let n = 6000;
        let spread = random_points::<K>(n, seed);
        let (err, method) = error_against_naive(spread, STORAGE, 600, seed + 1);
        assert!(err <= 1e-6, "k={K} spread: {err:e}");
        let want = if K == 1 { Method::Grid } else { Method::Tree };
        assert_eq!(method, want, "k={K} spread");
        let (err, method) =
            error_against_naive(clustered::<K>(n, 4, seed + 2), STORAGE, 600, seed + 3);
        assert!(err <= 1e-6, "k={K} clustered: {err:e} ({method:?})");
    }

    #[test]
    fn wide_collapse_in_eight_dimensions_within_bound() {
        for pts in [sheet::<8>(6000, 3.5, 0.02, 26), blob::<8>(6000, 0.3, 27)] {
            let (err, method) = error_against_naive(pts, STORAGE, 600, 28);
            assert!(err <= 1e-6, "{err:e} ({method:?})");
        }
    }

    #[test]
    fn spread_and_clustered_encodings_within_bound() {
        spread_and_clustered::<1>(31);
        spread_and_clustered::<2>(32);
        spread_and_clustered::<5>(33);
        spread_and_clustered::<8>(34);
    }

    #[test]
    fn without_storage_collapsed_encodings_take_the_tree() {
        let (err, method) = error_against_naive(sheet::<5>(3000, 3.5, 0.02, 41), 0, 300, 42);
        assert!(err <= 1e-6 && method == Method::Tree, "{err:e} {method:?}");
    }

    /// Mean squared distance of `pts` from the centre of the part `part(p)` of each, over the
    /// parts' own means (the k-means objective).
    fn distortion<const K: usize>(pts: &[Encoded<K>], part: impl Fn(&Encoded<K>) -> usize) -> f64 {
        let mut sums = [[0.0f64; K]; MAX_PARTS];
        let mut counts = [0usize; MAX_PARTS];
        for p in pts {
            let j = part(p);
            for d in 0..K {
                sums[j][d] += p.z[d] as f64;
            }
            counts[j] += 1;
        }
        let mut total = 0.0;
        for p in pts {
            let j = part(p);
            for d in 0..K {
                total += (p.z[d] as f64 - sums[j][d] / counts[j] as f64).powi(2);
            }
        }
        total / pts.len() as f64
    }

    /// The parts' centres are k-means centres: on an isotropic blob, where slabs along one
    /// axis shrink one radius of `K`, the Voronoi parts about them have a k-means objective no
    /// larger than the slabs they start from, and from 4 parts on clearly smaller; from a
    /// sample (stride 3) too.
    #[test]
    fn parts_are_k_means_cells_tighter_than_slabs() {
        fn check<const K: usize>(seed: u64) {
            let h = Bandwidth::DEFAULT.get() as f64;
            let pts = blob::<K>(6000, 1.0, seed);
            let n = pts.len() as f64;
            let mut centre = [0.0f64; K];
            for p in &pts {
                for d in 0..K {
                    centre[d] += p.z[d] as f64 / n;
                }
            }
            let axis: [f64; K] = core::array::from_fn(|d| (d == 0) as usize as f64);
            let whole = distortion(&pts, |_| 0);
            for parts in 2..=MAX_PARTS {
                let cuts = slab_cuts(&pts, &centre, &axis, h, parts, 1);
                let slab = |p: &Encoded<K>| slab_of(p, &cuts[..parts - 1], &centre, &axis, h);
                let slabs = distortion(&pts, slab);
                for stride in [1, 3] {
                    let centres = cluster_centres(&pts, &centre, &axis, h, parts, stride);
                    let cells = distortion(&pts, |p| nearest_centre(p, &centres[..parts]));
                    // Lloyd's iterations never raise the objective on the points they see;
                    // from 4 parts on, the cells beat the slabs by a margin (measured:
                    // 0.92 of the slabs' at K = 8, 4 parts; 0.65 at K = 2).
                    let bound = if parts >= 4 {
                        0.95 * slabs
                    } else if stride == 1 {
                        slabs * (1.0 + 1e-9)
                    } else {
                        slabs * 1.01
                    };
                    assert!(
                        cells <= bound && slabs < whole,
                        "K {K}, {parts} parts, stride {stride}: {cells} vs slabs {slabs} (whole {whole})"
                    );
                }
            }
        }
        check::<2>(81);
        check::<5>(82);
        check::<8>(83);
    }

    /// A wide collapse (sheets 3.5 bandwidths wide in 5 and 3 dimensions) is cut into several
    /// parts; every core encoding lies in the part of its nearest centre and within that
    /// part's cutoff radius, the cores and the outliers hold every encoding once, and the
    /// densities stay within the bound.
    #[test]
    fn a_wide_collapse_takes_voronoi_parts_within_bound() {
        fn check<const K: usize>(n: usize, seed: u64) {
            let pts = sheet::<K>(n, 3.5, 0.02, seed);
            let (err, method) = error_against_naive(pts.clone(), STORAGE, 300, seed + 1);
            let Method::Expansion { parts, .. } = method else {
                panic!("{method:?}");
            };
            assert!(parts >= 3 && err <= 1e-6, "{err:e} {method:?}");
            let mut pts = pts;
            let mut storage = vec![0.0; STORAGE];
            let kde = Kde::fit(&mut pts, &mut storage, Bandwidth::DEFAULT).unwrap();
            let fitted: Vec<&Expansion<'_>> = kde.parts.iter().flatten().collect();
            let centres: Vec<[f64; K]> = fitted
                .iter()
                .map(|e| core::array::from_fn(|d| e.storage[d]))
                .collect();
            let inv_h = 1.0 / Bandwidth::DEFAULT.get() as f64;
            let mut cores = 0;
            for (j, e) in fitted.iter().enumerate() {
                for p in &kde.points[e.start..e.end] {
                    assert_eq!(nearest_centre(p, &centres), j);
                    let x: [f64; K] = core::array::from_fn(|d| p.z[d] as f64);
                    let xi = rotate(&x, &e.storage[..K], &e.storage[K..K + K * K], inv_h);
                    let a = xi.iter().map(|v| v * v).sum::<f64>().sqrt();
                    assert!(a <= e.core_radius, "{a} > {}", e.core_radius);
                }
                cores += e.end - e.start;
            }
            assert_eq!(cores + kde.split, kde.len());
        }
        check::<5>(8000, 91);
        check::<3>(8000, 93);
    }

    /// A wide collapse (the kde bench's sheet, 3.5 bandwidths, at 8,000 encodings) is cut into
    /// parts, each expanded about its own centre; the densities stay within the bound, and
    /// the batched evaluation gives [`Kde::density`]'s bits (checked in `error_against_naive`).
    #[test]
    fn a_wide_collapse_is_cut_into_parts_within_bound() {
        let (err, method) = error_against_naive(sheet::<5>(8000, 3.5, 0.02, 71), STORAGE, 600, 72);
        let Method::Expansion { parts, .. } = method else {
            panic!("{method:?}");
        };
        assert!(parts >= 2 && err <= 1e-6, "{err:e} {method:?}");
        // Little storage (each part gets its share): still within the bound.
        let (err, method) = error_against_naive(sheet::<5>(8000, 3.5, 0.02, 71), 3000, 300, 72);
        assert!(err <= 1e-6, "{err:e} {method:?}");
    }

    #[test]
    fn nearest_with_an_expansion_searches_both_trees() {
        let mut pts = sheet::<5>(6000, 3.5, 0.02, 61);
        let reference = pts.clone();
        let mut storage = vec![0.0; STORAGE];
        let kde = Kde::fit(&mut pts, &mut storage, Bandwidth::DEFAULT).unwrap();
        let Method::Expansion { outliers, .. } = kde.method() else {
            panic!("{:?}", kde.method());
        };
        assert!(outliers > 0 && outliers < 6000, "{outliers}");
        let mut rng = Pcg64::seed_from_u64(62);
        for _ in 0..200 {
            let z: [f32; 5] = core::array::from_fn(|_| 0.2 + 0.1 * normal(&mut rng));
            let (got, d2) = kde.nearest(&z);
            let want = reference
                .iter()
                .map(|p| {
                    let d: f64 = (0..5).map(|d| (z[d] as f64 - p.z[d] as f64).powi(2)).sum();
                    (p, d)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert_eq!((got.z, d2), (want.0.z, want.1));
        }
    }

    /// `ball_count` is the number of encodings within `radius` of the query, with and
    /// without an expansion (two trees), against a brute-force count.
    #[test]
    fn ball_count_matches_brute_force() {
        for storage_len in [0, STORAGE] {
            let mut pts = sheet::<5>(6000, 3.5, 0.02, 63);
            let reference = pts.clone();
            let mut storage = vec![0.0; storage_len];
            let kde = Kde::fit(&mut pts, &mut storage, Bandwidth::DEFAULT).unwrap();
            assert_eq!(
                matches!(kde.method(), Method::Expansion { .. }),
                storage_len > 0,
                "{:?}",
                kde.method()
            );
            let r2 = kde.radius() * kde.radius();
            let mut rng = Pcg64::seed_from_u64(64);
            let mut seen = 0;
            for _ in 0..100 {
                let z: [f32; 5] = core::array::from_fn(|_| 0.2 + 0.3 * normal(&mut rng));
                let want = reference
                    .iter()
                    .filter(|p| {
                        let d: f64 = (0..5).map(|d| (z[d] as f64 - p.z[d] as f64).powi(2)).sum();
                        d <= r2
                    })
                    .count();
                assert_eq!(kde.ball_count(&z), want, "storage {storage_len}");
                seen += want;
            }
            assert!(seen > 0);
            assert_eq!(kde.ball_count(&[f32::NAN; 5]), 0);
        }
    }

    /// Collapsed encodings too few for an expansion (a small sheet) keep the tree without
    /// boxes, and the bits of the fit without storage.
    #[test]
    fn a_collapsed_tree_keeps_no_boxes() {
        let pts = sheet::<5>(300, 3.5, 0.02, 97);
        let (mut a, mut b) = (pts.clone(), pts);
        let mut storage = vec![0.0; STORAGE];
        let given = Kde::fit(&mut a, &mut storage, Bandwidth::DEFAULT).unwrap();
        let plain = Kde::fit(&mut b, &mut [], Bandwidth::DEFAULT).unwrap();
        assert_eq!(given.method(), Method::Tree);
        assert_eq!(given.boxed_nodes(), 0);
        let mut rng = Pcg64::seed_from_u64(98);
        for _ in 0..200 {
            let z: [f32; 5] = core::array::from_fn(|_| 0.2 + 0.05 * normal(&mut rng));
            assert_eq!(given.density(&z).to_bits(), plain.density(&z).to_bits());
        }
    }

    /// A tree-only fit with storage keeps its top levels' bounding boxes, each the exact box
    /// of its node's encodings, and gives the bits of the same fit without them (densities,
    /// ball counts) on spread, sheet-like and clustered encodings for `k = 1, 2, 5, 8`, with
    /// queries drawn as GENE draws candidates and at the encodings themselves.
    fn boxes_change_no_bit<const K: usize>(pts: Vec<Encoded<K>>, storage_len: usize) {
        let (mut a, mut b) = (pts.clone(), pts);
        let mut storage = vec![f64::NAN; storage_len];
        let boxed = Kde::fit(&mut a, &mut storage, Bandwidth::DEFAULT).unwrap();
        let plain = Kde::fit(&mut b, &mut [], Bandwidth::DEFAULT).unwrap();
        assert_eq!(boxed.method(), Method::Tree, "k = {K}");
        assert_eq!(plain.boxed_nodes(), 0);
        let nodes = boxed.boxed_nodes();
        assert!(
            nodes > 0 && (nodes + 1).is_power_of_two(),
            "k = {K}: {nodes}"
        );
        assert!(nodes * 2 * K <= storage_len);
        assert_eq!(boxed.points(), plain.points());
        // Every written box is its node's exact box (heap numbering over the implicit tree).
        let bx = boxed.boxes.as_ref().unwrap();
        let mut stack = vec![(0usize, boxed.points().len(), 0usize)];
        let mut checked = 0;
        while let Some((lo, hi, id)) = stack.pop() {
            if hi - lo <= LEAF || id >= nodes {
                continue;
            }
            let v = &bx.values[id * 2 * K..(id + 1) * 2 * K];
            for d in 0..K {
                let zs = boxed.points()[lo..hi].iter().map(|p| p.z[d] as f64);
                assert_eq!(v[d], zs.clone().fold(f64::INFINITY, f64::min));
                assert_eq!(v[K + d], zs.fold(f64::NEG_INFINITY, f64::max));
            }
            checked += 1;
            let mid = lo + (hi - lo) / 2;
            stack.push((lo, mid, 2 * id + 1));
            stack.push((mid + 1, hi, 2 * id + 2));
        }
        assert!(checked > 0);
        let (lo, hi) = boxed.bounds();
        let cbox = crate::sampling::CandidateBox::around(&lo, &hi, Bandwidth::DEFAULT);
        let mut queries = vec![[0.0f32; K]; 400];
        let mut rng = Pcg64::seed_from_u64(91);
        crate::sampling::draw_candidates(&cbox, &mut queries, &mut rng);
        queries.extend(boxed.points().iter().step_by(37).map(|p| p.z));
        let (mut fa, mut fb) = (vec![0.0; queries.len()], vec![0.0; queries.len()]);
        boxed.evaluate(&queries, &mut fa).unwrap();
        plain.evaluate(&queries, &mut fb).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fa), bits(&fb), "k = {K}");
        assert!(fa.iter().any(|&f| f > 0.0));
        for z in &queries {
            assert_eq!(boxed.ball_count(z), plain.ball_count(z));
            assert_eq!(boxed.density(z).to_bits(), plain.density(z).to_bits());
        }
    }

    #[test]
    fn bounding_boxes_change_no_bit() {
        // k = 1 with storage too small for its grid takes the tree, and the boxes.
        boxes_change_no_bit::<1>(random_points(5000, 7), 64);
        boxes_change_no_bit::<2>(random_points(6000, 8), STORAGE);
        boxes_change_no_bit::<5>(sheet(8000, 60.0, 0.5, 9), STORAGE);
        boxes_change_no_bit::<5>(clustered(6000, 12, 10), STORAGE);
        // Storage for only a few levels.
        boxes_change_no_bit::<8>(random_points(4000, 11), 16 * 7);
        boxes_change_no_bit::<8>(clustered(4000, 5, 12), STORAGE);
    }

    /// Huge and equal encodings with expansion storage: defined, finite results.
    #[test]
    fn extreme_encodings_with_storage_are_defined() {
        let mut storage = vec![0.0; 1 << 14];
        let mut far: Vec<Encoded<3>> = (0..500)
            .map(|i| Encoded {
                z: [if i % 2 == 0 { 3e38 } else { -3e38 }, 1e30, -1e-30],
                source: i,
            })
            .collect();
        let kde = Kde::fit(&mut far, &mut storage, Bandwidth::DEFAULT).unwrap();
        let d = kde.density(&[3e38, 1e30, 0.0]);
        assert!(d.is_finite() && d >= 0.0, "{d}");
        let mut same = [Encoded {
            z: [1e30f32, 0.5, -0.5],
            source: 0,
        }; 500];
        let reference = same;
        let kde = Kde::fit(&mut same, &mut storage, Bandwidth::DEFAULT).unwrap();
        let z = [1e30f32, 0.52, -0.5];
        let (got, want) = (
            kde.density(&z),
            naive_density(&reference, &z, Bandwidth::DEFAULT),
        );
        assert!(
            (got - want).abs() <= 1e-6 * want,
            "{got} vs {want} ({:?})",
            kde.method()
        );
    }

    #[test]
    fn expansion_is_deterministic() {
        let run = || {
            let mut pts = sheet::<5>(6000, 3.5, 0.02, 51);
            let mut storage = vec![0.0; STORAGE];
            let kde = Kde::fit(&mut pts, &mut storage, Bandwidth::DEFAULT).unwrap();
            assert!(is_expansion(kde.method()));
            (0..50)
                .map(|i| kde.density(&[0.2 + 0.003 * i as f32; 5]).to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }

    /// Each build of the expansion's loops that this CPU runs gives the baseline build's bits
    /// (the dispatch itself takes only the widest one).
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    #[test]
    fn every_build_of_the_expansion_loops_gives_the_same_bits() {
        let mut pts = sheet::<5>(3000, 3.5, 0.02, 7);
        let mut storage = vec![0.0; STORAGE];
        let kde = Kde::fit(&mut pts, &mut storage, Bandwidth::DEFAULT).unwrap();
        let e = kde.parts[0]
            .as_ref()
            .expect("a collapsed sheet takes the expansion");
        let (plan, coeffs) = (e.plan, &e.storage[5 + 25..]);
        let first = plan.first_degree::<5>();
        let mut rng = Pcg64::seed_from_u64(3);
        let mut pw = [[[0.0f64; 8]; MAX_EXPANSION_DEGREE + 1]; 5];
        for axis in pw.iter_mut() {
            for l in 0..8 {
                let eta = 4.0 * (unit_f64(&mut rng) - 0.5);
                axis[0][l] = 1.0;
                for j in 1..=MAX_EXPANSION_DEGREE {
                    axis[j][l] = axis[j - 1][l] * eta;
                }
            }
        }
        assert!(plan.blocked::<5>(), "{plan:?}");
        let mut blk = [[0.0f64; 8]; BLOCK_TERMS];
        fill_block(&mut blk, &pw[3], &pw[4], MAX_EXPANSION_DEGREE);
        let bits = |v: ([f64; 8], usize)| (v.0.map(f64::to_bits), v.1);
        let mut tab = Tables::<5>::ZERO;
        for t in tab.rows.iter_mut().flatten().flatten() {
            *t = unit_f64(&mut rng) - 0.5;
        }
        tab.derive(MAX_EXPANSION_DEGREE, &plan);
        let prefix: [f64; FIT_BATCH] = core::array::from_fn(|_| unit_f64(&mut rng));
        let fit = |f: &dyn Fn(&mut [f64], usize)| {
            let mut c = vec![0.25; plan.terms::<5>()];
            f(&mut c, FIT_BATCH);
            f(&mut c, 5);
            c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        // The blocked loops (this plan's) and, on the same coefficients, the row loops.
        macro_rules! check {
            ($b:literal) => {{
                let base = bits(evaluate_terms::<5, 8, $b>(
                    0, first, &plan, coeffs, &pw, &blk,
                ));
                assert_eq!(base.1, plan.terms::<5>());
                let fit_base = fit(&|c, n| {
                    accumulate::<5, $b>(0, first, &plan, c, &tab, &prefix, n);
                });
                if isa() != Isa::Baseline {
                    // SAFETY: the CPU runs AVX2.
                    let avx2 = unsafe {
                        evaluate_terms_avx2::<5, 8, $b>(0, first, &plan, coeffs, &pw, &blk)
                    };
                    assert_eq!(bits(avx2), base);
                    let fit_avx2 = fit(&|c, n| {
                        // SAFETY: as above.
                        unsafe { accumulate_avx2::<5, $b>(0, first, &plan, c, &tab, &prefix, n) };
                    });
                    assert_eq!(fit_avx2, fit_base);
                }
                if isa() == Isa::Avx512 {
                    // SAFETY: the CPU runs AVX-512F.
                    let avx512 = unsafe {
                        evaluate_terms_avx512::<5, 8, $b>(0, first, &plan, coeffs, &pw, &blk)
                    };
                    assert_eq!(bits(avx512), base);
                }
            }};
        }
        check!(true);
        check!(false);
    }

    /// The batched fit ([`accumulate`], eight encodings a pass, rows four coefficients at a
    /// time with a vector tail) gives the bits of adding one encoding's terms at a time.
    #[test]
    fn batched_fit_has_the_bits_of_one_encoding_at_a_time() {
        fn one<const K: usize>(
            d: usize,
            rem: usize,
            plan: &Plan,
            c: &mut [f64],
            t: &[[f64; MAX_EXPANSION_DEGREE + 1]; K],
            prefix: f64,
        ) -> usize {
            if plan.blocked::<K>() && d + 2 == K {
                // The block order: `t = i + j`, then `i`.
                let mut idx = 0;
                for tot in 0..=rem {
                    for i in 0..=tot {
                        c[idx] += prefix * (t[d][i] * t[d + 1][tot - i]);
                        idx += 1;
                    }
                }
                return idx;
            }
            if d == K - 1 {
                for i in 0..=rem {
                    c[i] += prefix * t[d][i];
                }
                return rem + 1;
            }
            let mut used = 0;
            for j in 0..=rem {
                let next = plan.next_degree::<K>(d, rem, j);
                used += one(d + 1, next, plan, &mut c[used..], t, prefix * t[d][j]);
            }
            used
        }
        let mut rng = Pcg64::seed_from_u64(11);
        for plan in [test_plan(2, 13, 3), test_plan(3, 6, 0), test_plan(1, 40, 2)] {
            let terms = plan.terms::<3>();
            let first = plan.first_degree::<3>();
            let (mut batched, mut single) = (vec![0.5; terms], vec![0.5; terms]);
            for count in [FIT_BATCH, 3, FIT_BATCH, 1] {
                let mut tab = Tables::<3>::ZERO;
                for t in tab.rows.iter_mut().flatten().flatten() {
                    *t = unit_f64(&mut rng) - 0.5;
                }
                tab.derive(MAX_EXPANSION_DEGREE, &plan);
                let prefix: [f64; FIT_BATCH] = core::array::from_fn(|_| unit_f64(&mut rng));
                if plan.blocked::<3>() {
                    accumulate::<3, true>(0, first, &plan, &mut batched, &tab, &prefix, count);
                } else {
                    accumulate::<3, false>(0, first, &plan, &mut batched, &tab, &prefix, count);
                }
                for b in 0..count {
                    let rows: [[f64; MAX_EXPANSION_DEGREE + 1]; 3] =
                        core::array::from_fn(|d| tab.rows[d][b]);
                    one(0, first, &plan, &mut single, &rows, prefix[b]);
                }
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&batched), bits(&single), "{plan:?}");
        }
    }

    /// The query loop reads the coefficients in the order the fit writes them (the reference
    /// `one` of the test above): a direct sum `Σ_α c_α Π_d η_d^{α_d}` over the multi-indices
    /// in that order, blocks included, within rounding.
    #[test]
    fn the_query_loop_reads_the_fit_order() {
        fn direct<const K: usize>(
            d: usize,
            rem: usize,
            plan: &Plan,
            c: &[f64],
            eta: &[f64; K],
            prefix: f64,
            out: &mut f64,
        ) -> usize {
            if plan.blocked::<K>() && d + 2 == K {
                let mut idx = 0;
                for tot in 0..=rem {
                    for i in 0..=tot {
                        let m =
                            libm::pow(eta[d], i as f64) * libm::pow(eta[d + 1], (tot - i) as f64);
                        *out += c[idx] * prefix * m;
                        idx += 1;
                    }
                }
                return idx;
            }
            if d == K - 1 {
                for i in 0..=rem {
                    *out += c[i] * prefix * libm::pow(eta[d], i as f64);
                }
                return rem + 1;
            }
            let mut used = 0;
            for j in 0..=rem {
                let next = plan.next_degree::<K>(d, rem, j);
                let p = prefix * libm::pow(eta[d], j as f64);
                used += direct(d + 1, next, plan, &c[used..], eta, p, out);
            }
            used
        }
        let mut rng = Pcg64::seed_from_u64(12);
        for plan in [test_plan(2, 13, 3), test_plan(4, 9, 0), test_plan(1, 20, 4)] {
            let c: Vec<f64> = (0..plan.terms::<4>())
                .map(|_| unit_f64(&mut rng) - 0.5)
                .collect();
            let eta: [f64; 4] = core::array::from_fn(|_| 1.5 * (unit_f64(&mut rng) - 0.5));
            let mut pw = [[[0.0f64; 1]; MAX_EXPANSION_DEGREE + 1]; 4];
            for d in 0..4 {
                pw[d][0][0] = 1.0;
                for j in 1..=MAX_EXPANSION_DEGREE {
                    pw[d][j][0] = pw[d][j - 1][0] * eta[d];
                }
            }
            let mut blk = [[0.0f64; 1]; BLOCK_TERMS];
            fill_block(&mut blk, &pw[2], &pw[3], plan.major_degree);
            let first = plan.first_degree::<4>();
            let (got, used) = if plan.blocked::<4>() {
                evaluate_terms::<4, 1, true>(0, first, &plan, &c, &pw, &blk)
            } else {
                evaluate_terms::<4, 1, false>(0, first, &plan, &c, &pw, &blk)
            };
            let mut want = 0.0;
            assert_eq!(
                direct(0, first, &plan, &c, &eta, 1.0, &mut want),
                plan.terms::<4>()
            );
            assert_eq!(used, plan.terms::<4>());
            let scale: f64 = c.iter().map(|v| v.abs()).sum();
            assert!(
                (got[0] - want).abs() <= 1e-12 * scale,
                "{plan:?}: {} vs {want}",
                got[0]
            );
        }
        // The first two are blocked, the third (one major axis) is not.
        let blocked = |g, dm, dn| test_plan(g, dm, dn).blocked::<4>();
        assert!(blocked(2, 13, 3) && blocked(4, 9, 0) && !blocked(1, 20, 4));
    }
}
