//! Fast vs naive Gaussian KDE in one run, on the reference cases and the collapsed one.
//!
//! Spread cases: |Z| = 10,000 candidates against n = 10,000 standard-normal encodings (k = 1)
//! and n = 20,000 (k = 5), plus k = 5 packed to sd 0.3. Collapsed case (issue 16): the
//! reference 37-D refit's encodings at β = 1 are a 2-D state sheet bent into k = 5 and 3.5
//! bandwidths wide; here a sheet of that width (20,000 encodings, noise 0.02 bandwidths off
//! it) against |Z| = 10,000 candidates, once with no expansion storage (the exact k-d tree, the
//! old path) and once with 2 MiB of it (the automatic choice). Candidates are uniform in the
//! encodings' box widened by 3h, as GENE draws them. Fast times include the fit (k-d tree,
//! grid, planning and expansion, bounding boxes). Where the automatic choice is the tree, its
//! only difference from the exact path is the bounding boxes it keeps in the storage:
//! `exact_bits` = `auto_bits` there. Prints one JSON line per case.
//! Run: `cargo bench -p gene-core --bench kde [-- NAME…]` (only the cases whose name contains
//! one of the NAMEs). `auto_fit_ms` is the fit's share of `auto_ms`; `auto_bits` digests the
//! densities' bits, to compare builds. `-- --auto-only [NAME…]`: only the automatic path, 15
//! times, its best fit and evaluation times and its bits (to compare builds quickly).

use std::time::Instant;

use gene_core::kde::{Bandwidth, Encoded, Kde, naive_density};
use gene_core::rng::unit_f64;
use gene_core::sampling::{CandidateBox, draw_candidates};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

fn normal(rng: &mut Pcg64) -> f32 {
    let u = unit_f64(rng).max(1e-300);
    let v = unit_f64(rng);
    ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()) as f32
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn gaussian<const K: usize>(n: usize, sd: f32, rng: &mut Pcg64) -> Vec<Encoded<K>> {
    (0..n)
        .map(|i| Encoded {
            z: core::array::from_fn(|_| sd * normal(rng)),
            source: i as u32,
        })
        .collect()
}

/// A 2-D sheet bent into `K` dimensions, `width` bandwidths along its widest axis, `noise`
/// bandwidths off it (as `gene_core::kde`'s tests build it).
fn sheet<const K: usize>(n: usize, width: f32, noise: f32, rng: &mut Pcg64) -> Vec<Encoded<K>> {
    let a: Vec<[f32; 3]> = (0..K)
        .map(|_| [normal(rng), normal(rng), normal(rng)])
        .collect();
    let mut pts: Vec<Encoded<K>> = (0..n)
        .map(|i| {
            let u = unit_f64(rng) as f32 - 0.5;
            let v = unit_f64(rng) as f32 - 0.5;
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
            p.z[d] = p.z[d] * width * h / extent + noise * h * normal(rng);
        }
    }
    pts
}

/// One fit + evaluate: its time, the fit's share of it, the densities and the method.
fn timed<const K: usize>(
    points: &[Encoded<K>],
    zs: &[[f32; K]],
    storage: &mut [f64],
) -> (f64, f64, Vec<f64>, String) {
    let mut out = vec![0.0; zs.len()];
    let mut pts = points.to_vec();
    let t = Instant::now();
    let kde = Kde::fit(&mut pts, storage, Bandwidth::DEFAULT).unwrap();
    let fit = t.elapsed().as_secs_f64();
    kde.evaluate(zs, &mut out).unwrap();
    (
        t.elapsed().as_secs_f64(),
        fit,
        out,
        format!("{:?}", kde.method()),
    )
}

/// FNV-1a 64 of the densities' bits: equal digests, equal results (to compare builds).
fn digest(out: &[f64]) -> u64 {
    out.iter()
        .flat_map(|v| v.to_bits().to_le_bytes())
        .fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// One case: encodings from `make` and then candidates, both from one generator seeded 2020
/// (so the spread cases are the earlier bench's `kde_k1`, `kde_k5`, `kde_k5_compact` exactly).
fn case<const K: usize>(
    name: &str,
    make: impl FnOnce(&mut Pcg64) -> Vec<Encoded<K>>,
    queries: usize,
    storage_len: usize,
) {
    // `cargo bench -p gene-core --bench kde -- NAME…`: only the cases whose name contains one.
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if !only.is_empty() && !only.iter().any(|o| name.contains(o.as_str())) {
        return;
    }
    let mut rng = Pcg64::seed_from_u64(2020);
    let points = make(&mut rng);
    let h = Bandwidth::DEFAULT;
    let lo: [f32; K] =
        core::array::from_fn(|d| points.iter().map(|p| p.z[d]).fold(f32::INFINITY, f32::min));
    let hi: [f32; K] = core::array::from_fn(|d| {
        points
            .iter()
            .map(|p| p.z[d])
            .fold(f32::NEG_INFINITY, f32::max)
    });
    let spread = (0..K)
        .map(|d| (hi[d] - lo[d]) / h.get())
        .fold(0.0f32, f32::max);
    let mut zs = vec![[0.0f32; K]; queries];
    draw_candidates(&CandidateBox::around(&lo, &hi, h), &mut zs, &mut rng);

    if std::env::args().any(|a| a == "--auto-only") {
        // The automatic path alone, 15 times: best fit and evaluation times and the bits.
        let mut storage = vec![0.0; storage_len];
        let (mut best_fit, mut best_eval) = (f64::INFINITY, f64::INFINITY);
        let (mut out, mut method) = (Vec::new(), String::new());
        for _ in 0..15 {
            let (t, fit, o, m) = timed(&points, &zs, &mut storage);
            best_fit = best_fit.min(fit);
            best_eval = best_eval.min(t - fit);
            (out, method) = (o, m);
        }
        println!(
            "{{\"case\":\"{name}\",\"auto_fit_ms_best\":{:.2},\"auto_eval_ms_best\":{:.2},\"auto_bits\":\"{:016x}\",\"auto_method\":\"{method}\"}}",
            best_fit * 1e3,
            best_eval * 1e3,
            digest(&out),
        );
        return;
    }
    let t = Instant::now();
    let naive: Vec<f64> = zs.iter().map(|z| naive_density(&points, z, h)).collect();
    let slow = t.elapsed().as_secs_f64();
    let max = naive.iter().cloned().fold(0.0, f64::max);
    let err = |out: &[f64]| {
        out.iter()
            .zip(&naive)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / max
    };
    // The exact path (no expansion storage; the grid for k = 1 when `storage_len` allows).
    let exact_storage = if K == 1 { storage_len } else { 0 };
    let reps = if slow > 2.0 { 3 } else { 7 };
    // Interleaved, so a change in the machine's load hits both alike; medians.
    let (mut s_exact, mut s_auto) = (vec![0.0; exact_storage], vec![0.0; storage_len]);
    let (mut t_exact, mut t_auto, mut t_fit) = (Vec::new(), Vec::new(), Vec::new());
    let (mut out_exact, mut out_auto) = (Vec::new(), Vec::new());
    let (mut m_exact, mut m_auto) = (String::new(), String::new());
    for _ in 0..reps {
        let (t, _, o, m) = timed(&points, &zs, &mut s_exact);
        (out_exact, m_exact) = (o, m);
        t_exact.push(t);
        let (t, fit, o, m) = timed(&points, &zs, &mut s_auto);
        (out_auto, m_auto) = (o, m);
        t_auto.push(t);
        t_fit.push(fit);
    }
    let (exact, auto, auto_fit) = (median(t_exact), median(t_auto), median(t_fit));
    println!(
        "{{\"case\":\"{name}\",\"k\":{K},\"n\":{},\"queries\":{queries},\"spread_bandwidths\":{spread:.1},\"naive_ms\":{:.1},\"exact_ms\":{:.2},\"exact_method\":\"{m_exact}\",\"exact_bits\":\"{:016x}\",\"exact_err_over_max\":{:.2e},\"auto_ms\":{:.2},\"auto_fit_ms\":{:.2},\"auto_bits\":\"{:016x}\",\"auto_method\":\"{m_auto}\",\"auto_err_over_max\":{:.2e},\"naive_over_exact\":{:.1},\"naive_over_auto\":{:.1},\"exact_over_auto\":{:.2}}}",
        points.len(),
        slow * 1e3,
        exact * 1e3,
        digest(&out_exact),
        err(&out_exact),
        auto * 1e3,
        auto_fit * 1e3,
        digest(&out_auto),
        err(&out_auto),
        slow / exact,
        slow / auto,
        exact / auto,
    );
}

fn main() {
    // `cargo test --benches` runs bench binaries with `--bench` absent; keep that quick.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let big = 1 << 18;
    let collapsed = |rng: &mut Pcg64| sheet::<5>(20_000, 3.5, 0.02, rng);
    case::<5>("k5_collapsed_sheet_3.5h", collapsed, 10_000, big);
    // An early refit's buffer: few encodings, still collapsed, where the planner's fixed cost
    // (bound table, plan search) is most of the fit.
    case::<2>(
        "k2_collapsed_small",
        |rng| sheet::<2>(300, 3.5, 0.02, rng),
        3_000,
        big,
    );
    case::<5>(
        "k5_collapsed_small",
        |rng| sheet::<5>(300, 3.5, 0.02, rng),
        3_000,
        big,
    );
    case::<1>(
        "k1_spread",
        |rng| gaussian::<1>(10_000, 1.0, rng),
        10_000,
        8192,
    );
    // A collapsed k = 1 buffer, as the 2-D reference refit's (0.8 bandwidths wide): the
    // grid's fit sums every encoding at ~300 nodes.
    case::<1>(
        "k1_collapsed",
        |rng| gaussian::<1>(10_000, 0.005, rng),
        10_000,
        8192,
    );
    case::<2>(
        "k2_spread",
        |rng| gaussian::<2>(10_000, 1.0, rng),
        10_000,
        big,
    );
    case::<5>(
        "k5_spread",
        |rng| gaussian::<5>(20_000, 1.0, rng),
        10_000,
        big,
    );
    // Encodings on a thin sheet in a wide box, as a large buffer's VAE spreads them (the refit
    // bench's `--growth-terms`: ~100 bandwidths wide, a 1% share of them in one query's
    // ball): the tree's cells reach far beyond the sheet, its bounding boxes do not.
    case::<5>(
        "k5_sheet_100h",
        |rng| sheet::<5>(100_000, 100.0, 1.0, rng),
        10_000,
        big,
    );
    // Encodings as compact as a β = 1 VAE's (sd 0.3, ~35 bandwidths wide).
    case::<5>(
        "k5_compact",
        |rng| gaussian::<5>(20_000, 0.3, rng),
        10_000,
        big,
    );
}
