//! Demo of the GENE loop on synthetic episodes: a noisy walker in a diagonal corridor of
//! [0, 1]² (|x − y| ≤ 0.05) starts at (0.1, 0.1) and drifts towards (0.9, 0.9); an episode
//! succeeds when its progress (x + y)/2 passes 0.9. Every T = 100 episodes GENE refits and
//! generates start states; the demo prints each refit's report and where the generated states
//! lie along the corridor, against where the visited states were.
//!
//! Run: `cargo run --release -p gene-host --example demo [-- SEED]`

use gene_host::starts::{Gene, GeneConfig, Start, StartStrategy};
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

const T: usize = 100;
const EPISODES: usize = 400;
const HORIZON: usize = 60;

fn unit(rng: &mut Pcg64) -> f32 {
    (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32
}

fn histogram(xs: impl Iterator<Item = f32>) -> [usize; 10] {
    let mut h = [0; 10];
    for x in xs {
        h[((x * 10.0).floor() as isize).clamp(0, 9) as usize] += 1;
    }
    h
}

fn bar(h: &[usize; 10]) -> String {
    let total: usize = h.iter().sum::<usize>().max(1);
    h.iter()
        .map(|&c| format!("{:>4.0}%", 100.0 * c as f64 / total as f64))
        .collect::<Vec<_>>()
        .join(" ")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0u64);
    let config = GeneConfig {
        period: T,
        seed,
        ..GeneConfig::default()
    };
    let in_corridor =
        |s: &[f32]| s.iter().all(|v| (0.0..=1.0).contains(v)) && (s[0] - s[1]).abs() <= 0.05;
    let mut gene = Gene::new(2, config)?.with_validity(in_corridor);
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x5eed);
    let mut successes = 0;
    let mut period_states: Vec<f32> = Vec::new();
    println!(
        "GENE demo: {EPISODES} episodes of a drifting walker, refit every T = {T}, p = {}",
        config.p
    );
    println!("histograms of progress (x + y)/2, bins [0,0.1) ... [0.9,1]");
    for episode in 1..=EPISODES {
        let (mut s, generated) = match gene.next_start(&mut rng) {
            Start::Initial => (vec![0.1, 0.1], false),
            Start::Generated(s) => (s, true),
        };
        let mut success = false;
        for _ in 0..HORIZON {
            let (p, q) = (0.5 * (s[0] + s[1]), 0.5 * (s[0] - s[1]));
            let p = (p + 0.012 + 0.04 * (unit(&mut rng) - 0.5)).clamp(0.0, 1.0);
            let q = (q + 0.01 * (unit(&mut rng) - 0.5)).clamp(-0.025, 0.025);
            s = vec![(p + q).clamp(0.0, 1.0), (p - q).clamp(0.0, 1.0)];
            gene.observe(&s)?;
            period_states.push(p);
            if p > 0.9 {
                success = true;
                break;
            }
        }
        successes += usize::from(success && !generated);
        gene.end_episode(success)?;
        if episode % T == 0 {
            let r = gene.refits().last().expect("a refit every T episodes");
            println!(
                "\nrefit {} after episode {episode}: |B0| = {}, |B1| = {}, recon MSE {:.4}, spread {:.1} bandwidths, refused {}/{}, {:.1} ms (train {:.1}, encode {:.1}, kde {:.2}, score {:.2}, sample {:.2})",
                r.refit,
                r.failed,
                r.successful,
                r.reconstruction_mse,
                r.spread_in_bandwidths,
                r.refused,
                r.checked,
                r.times.total().as_secs_f64() * 1e3,
                r.times.train.as_secs_f64() * 1e3,
                r.times.encode.as_secs_f64() * 1e3,
                r.times.kde.as_secs_f64() * 1e3,
                r.times.score.as_secs_f64() * 1e3,
                r.times.sample.as_secs_f64() * 1e3,
            );
            println!("  visited:   {}", bar(&histogram(period_states.drain(..))));
            println!(
                "  generated: {}",
                bar(&histogram(r.starts.iter().map(|s| s[0])))
            );
        }
    }
    println!(
        "\nsuccesses from the initial state: {successes}; refusal rate {:.1}%",
        100.0 * gene.refusal_rate()
    );
    Ok(())
}
