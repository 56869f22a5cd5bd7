//! VAE training time at the reference settings (lr 1e-4, 3 epochs, batch 256, β = 1) and at
//! `VaeConfig::default()`, on 10,000 2-D states (k = 1) and 20,000 37-D states (k = 5), 32-32
//! hidden. Prints one JSON line per case. Run: `cargo bench -p gene-host --bench vae`.
//!
//! Each line has the training's achieved GFLOP/s (the usual `6 · MACs` per sample and epoch,
//! forward and backward through encoder and decoder, plus Adam's ~10 flops per parameter per
//! step), and a first line gives the roofline to compare it with: matrixmultiply's single-thread
//! `sgemm` on 512 × 512 × 512 and on one minibatch-shaped product (batch × 32 × 32), measured in
//! the same run.

use std::time::Instant;

use gene_core::kde::Bandwidth;
use gene_core::rng::unit_f64;
use gene_host::vae::{HostVae, VaeConfig};
use rand_core::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// States uniform over a U of corridors with a dead-end spur, in `[0, 1]²`.
fn maze_states(n: usize, rng: &mut Pcg64Mcg) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let (x, y) = (unit_f64(rng), unit_f64(rng));
        if !(0.2..=0.8).contains(&x) || y < 0.2 || ((0.4..0.6).contains(&x) && y < 0.6) {
            out.push(vec![x as f32, y as f32]);
        }
    }
    out
}

/// 37-D states that are smooth functions of 5 hidden factors.
fn high_dim_states(n: usize, rng: &mut Pcg64Mcg) -> Vec<Vec<f32>> {
    (0..n)
        .map(|_| {
            let f: Vec<f64> = (0..5).map(|_| unit_f64(rng)).collect();
            (0..37)
                .map(|d| (3.0 * f[d % 5] + d as f64 * 0.1 * f[(d + 2) % 5]).sin() as f32)
                .collect()
        })
        .collect()
}

/// Best-of-`reps` GFLOP/s of `C = A·B` with `A` `m × k` and `B` `k × n` by matrixmultiply.
fn sgemm_gflops(m: usize, k: usize, n: usize, reps: usize) -> f64 {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    // Enough products per timing that one takes at least ~20 ms.
    let inner = (2e7 / (2.0 * (m * k * n) as f64)).ceil().max(1.0) as usize;
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let start = Instant::now();
        for _ in 0..inner {
            // SAFETY: row-major `m × k`, `k × n`, `m × n` buffers of exactly those sizes.
            unsafe {
                matrixmultiply::sgemm(
                    m,
                    k,
                    n,
                    1.0,
                    a.as_ptr(),
                    k as isize,
                    1,
                    b.as_ptr(),
                    n as isize,
                    1,
                    0.0,
                    c.as_mut_ptr(),
                    n as isize,
                    1,
                );
            }
        }
        best = best.min(start.elapsed().as_secs_f64() / inner as f64);
    }
    std::hint::black_box(&c);
    2.0 * (m * k * n) as f64 / best / 1e9
}

/// Floating-point operations of one training run: `6 · MACs` per sample and epoch through
/// encoder (`S → h1 → h2 → 2k`) and decoder (`k → h1 → h2 → S`), plus ~10 per parameter per
/// Adam step.
fn training_flops(
    s: usize,
    k: usize,
    [h1, h2]: [usize; 2],
    samples: usize,
    epochs: usize,
    steps: usize,
) -> f64 {
    let macs = s * h1 + h1 * h2 + h2 * 2 * k + k * h1 + h1 * h2 + h2 * s;
    let params = macs + h1 + h2 + 2 * k + h1 + h2 + s;
    6.0 * (macs * samples * epochs) as f64 + 10.0 * (params * steps) as f64
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "sgemm_roofline",
            "gflops_512": sgemm_gflops(512, 512, 512, 5),
            "gflops_16x32x32": sgemm_gflops(16, 32, 32, 5),
            "gflops_256x32x32": sgemm_gflops(256, 32, 32, 5),
        })
    );
    let repeats: usize = std::env::var("GENE_BENCH_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(7);
    // Substring filter on case names, e.g. GENE_BENCH_CASE=reference.
    let filter = std::env::var("GENE_BENCH_CASE").unwrap_or_default();
    let mut rng = Pcg64Mcg::new(2020);
    let maze = maze_states(10_000, &mut rng);
    let high = high_dim_states(20_000, &mut rng);
    for (data_name, states, k) in [("maze2d", &maze, 1), ("highdim37", &high, 5)] {
        for (config_name, base) in [
            ("reference", VaeConfig::reference()),
            ("default", VaeConfig::default()),
        ] {
            let case = format!("{data_name}__{config_name}");
            if !case.contains(&filter) {
                continue;
            }
            let config = VaeConfig {
                latent_dim: k,
                ..base
            };
            let mut times = Vec::with_capacity(repeats);
            let mut last = None;
            for r in 0..repeats {
                let start = Instant::now();
                let (_, report) =
                    HostVae::train(states, &config, &mut Pcg64Mcg::seed_from_u64(r as u64))
                        .unwrap();
                times.push(start.elapsed().as_secs_f64() * 1e3);
                last = Some(report);
            }
            times.sort_by(f64::total_cmp);
            let report = last.unwrap();
            let flops = training_flops(
                states[0].len(),
                k,
                config.hidden,
                states.len(),
                config.epochs,
                report.steps,
            );
            let line = serde_json::json!({
                "bench": "vae_train",
                "case": case,
                "samples": states.len(),
                "state_dim": states[0].len(),
                "latent_dim": k,
                "hidden": config.hidden,
                "batch_size": config.batch_size,
                "kl_weight": config.kl_weight,
                "epochs": config.epochs,
                "steps": report.steps,
                "repeats": repeats,
                "median_ms": times[repeats / 2],
                "min_ms": times[0],
                "gflop": flops / 1e9,
                "gflops_at_min": flops / (times[0] * 1e-3) / 1e9,
                "reconstruction_mse": report.reconstruction_mse,
                "spread_in_bandwidths": report.spread_in_bandwidths(Bandwidth::DEFAULT),
            });
            println!("{line}");
        }
    }
}
