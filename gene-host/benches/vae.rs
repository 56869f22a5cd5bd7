//! VAE training time at the reference settings (lr 1e-4, 3 epochs, batch 256, β = 1) and at
//! `VaeConfig::default()`, on 10,000 2-D states (k = 1) and 20,000 37-D states (k = 5), 32-32
//! hidden. Prints one JSON line per case. Run: `cargo bench -p gene-host --bench vae`.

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

fn main() {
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
                "reconstruction_mse": report.reconstruction_mse,
                "spread_in_bandwidths": report.spread_in_bandwidths(Bandwidth::DEFAULT),
            });
            println!("{line}");
        }
    }
}
