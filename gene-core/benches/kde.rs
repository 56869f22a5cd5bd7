//! Fast vs naive Gaussian KDE on the reference cases, in one run:
//! |Z| = 10,000 candidates against n = 10,000 encodings (k = 1) and n = 20,000 (k = 5).
//! Encodings are standard normal (what a VAE's latent roughly follows); candidates are uniform
//! in their bounding box widened by 3h, as GENE draws them. Fast time includes the fit (k-d
//! tree and grid build). A third case packs the k = 5 encodings 3× tighter (sd 0.3), as a
//! β = 1 VAE does. Prints one JSON line per case. Run: `cargo bench -p gene-core`.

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

fn case<const K: usize>(name: &str, n: usize, queries: usize, grid_len: usize, sd: f32) {
    let mut rng = Pcg64::seed_from_u64(2020);
    let points: Vec<Encoded<K>> = (0..n)
        .map(|i| Encoded {
            z: core::array::from_fn(|_| sd * normal(&mut rng)),
            source: i as u32,
        })
        .collect();
    let h = Bandwidth::DEFAULT;
    let lo: [f32; K] =
        core::array::from_fn(|d| points.iter().map(|p| p.z[d]).fold(f32::INFINITY, f32::min));
    let hi: [f32; K] = core::array::from_fn(|d| {
        points
            .iter()
            .map(|p| p.z[d])
            .fold(f32::NEG_INFINITY, f32::max)
    });
    let mut zs = vec![[0.0f32; K]; queries];
    draw_candidates(&CandidateBox::around(&lo, &hi, h), &mut zs, &mut rng);

    let mut out = vec![0.0; queries];
    let mut grid = vec![0.0; grid_len];
    let mut times = Vec::new();
    let mut uses_grid = false;
    for _ in 0..7 {
        let mut pts = points.clone();
        let t = Instant::now();
        let kde = Kde::fit(&mut pts, &mut grid, h).unwrap();
        kde.evaluate(&zs, &mut out).unwrap();
        times.push(t.elapsed().as_secs_f64());
        uses_grid = kde.uses_grid();
    }
    let fast = median(times);

    let t = Instant::now();
    let naive: Vec<f64> = zs.iter().map(|z| naive_density(&points, z, h)).collect();
    let slow = t.elapsed().as_secs_f64();

    let max = naive.iter().cloned().fold(0.0, f64::max);
    let err = out
        .iter()
        .zip(&naive)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let scipy_ms = if K == 1 { 760.0 } else { 2100.0 };
    println!(
        "{{\"case\":\"{name}\",\"n\":{n},\"queries\":{queries},\"grid\":{uses_grid},\"fast_ms\":{:.3},\"naive_ms\":{:.1},\"speedup_vs_naive\":{:.1},\"scipy_ms\":{scipy_ms},\"speedup_vs_scipy\":{:.1},\"max_abs_err_over_max_density\":{:.2e}}}",
        fast * 1e3,
        slow * 1e3,
        slow / fast,
        scipy_ms / (fast * 1e3),
        err / max
    );
}

fn main() {
    // `cargo test --benches` runs bench binaries with `--bench` absent; keep that quick.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    case::<1>("kde_k1", 10_000, 10_000, 8192, 1.0);
    case::<5>("kde_k5", 20_000, 10_000, 0, 1.0);
    // Encodings as compact as a β = 1 VAE's (sd 0.3, ~35 bandwidths wide): far more
    // encodings inside each query's truncation ball.
    case::<5>("kde_k5_compact", 20_000, 10_000, 0, 0.3);
}
