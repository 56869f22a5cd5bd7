//! One full GENE refit — train the VAE, encode, fit the KDEs, draw and score candidates,
//! rejection-sample and decode — on the two cases, at the reference settings (3 epochs,
//! batch 256, lr 1e-4, β = 1) and at our defaults, with the time of each stage. Prints one JSON
//! line per case. A PyTorch (1 thread) + SciPy version of the same cycle takes about 936 ms
//! (2-D) and 2,594 ms (37-D) on this machine kind.
//!
//! Run: `cargo bench -p gene-host --bench refit`

use gene_host::starts::{Gene, GeneConfig, StartStrategy};
use gene_host::vae::VaeConfig;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

fn unit(rng: &mut Pcg64) -> f32 {
    (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32
}

/// `n` states of `S` components on a noisy 2-D sheet embedded in `R^S` (for `S = 2`, the
/// plane itself), in 200 episodes (so the 200th triggers the refit with all `n` buffered);
/// one episode in five is "successful", its states near one corner.
fn fill<const S: usize>(gene: &mut Gene, n: usize, seed: u64) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mix: Vec<[f32; 2]> = (0..S)
        .map(|_| [unit(&mut rng) - 0.5, unit(&mut rng) - 0.5])
        .collect();
    let per_episode = n / 200;
    for e in 0..200 {
        let success = e % 5 == 0;
        for _ in 0..per_episode {
            let (a, b) = if success {
                (0.8 + 0.2 * unit(&mut rng), 0.8 + 0.2 * unit(&mut rng))
            } else {
                (unit(&mut rng), unit(&mut rng))
            };
            let s: Vec<f32> = if S == 2 {
                vec![a, b]
            } else {
                mix.iter()
                    .map(|m| m[0] * a + m[1] * b + 0.01 * (unit(&mut rng) - 0.5))
                    .collect()
            };
            gene.observe(&s).unwrap();
        }
        gene.end_episode(success).unwrap();
    }
}

fn case<const S: usize, const K: usize>(name: &str, n: usize, vae: VaeConfig, pytorch_ms: f64) {
    let mut best: Option<(f64, String)> = None;
    for rep in 0..3 {
        let config = GeneConfig {
            period: 200,
            candidates: 10_000,
            buffer_capacity: n,
            vae: VaeConfig {
                latent_dim: K,
                ..vae
            },
            seed: rep,
            ..GeneConfig::default()
        };
        let mut gene = Gene::new(S, config).unwrap();
        fill::<S>(&mut gene, n, 7);
        let r = gene.refits()[0].clone();
        assert_eq!(r.failed + r.successful, n);
        let t = r.times;
        let total = t.total().as_secs_f64() * 1e3;
        let line = format!(
            "{{\"case\":\"{name}\",\"states\":{n},\"state_dim\":{S},\"k\":{K},\"candidates\":10000,\"T\":200,\"batch\":{},\"kl_weight\":{},\"total_ms\":{total:.1},\"train_ms\":{:.1},\"encode_ms\":{:.2},\"kde_ms\":{:.2},\"score_ms\":{:.2},\"sample_decode_ms\":{:.2},\"recon_mse\":{:.4},\"spread_bandwidths\":{:.1},\"pytorch_scipy_ms\":{pytorch_ms},\"speedup\":{:.1}}}",
            vae.batch_size,
            vae.kl_weight,
            t.train.as_secs_f64() * 1e3,
            t.encode.as_secs_f64() * 1e3,
            t.kde.as_secs_f64() * 1e3,
            t.score.as_secs_f64() * 1e3,
            t.sample.as_secs_f64() * 1e3,
            r.reconstruction_mse,
            r.spread_in_bandwidths,
            pytorch_ms / total,
        );
        if best.as_ref().is_none_or(|(b, _)| total < *b) {
            best = Some((total, line));
        }
    }
    println!("{}", best.unwrap().1);
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    for (label, vae) in [
        ("reference", VaeConfig::reference()),
        ("default", VaeConfig::default()),
    ] {
        case::<2, 1>(&format!("refit_2d_k1_{label}"), 10_000, vae, 936.0);
        case::<37, 5>(&format!("refit_37d_k5_{label}"), 20_000, vae, 2594.0);
    }
}
