//! One MADDPG update (3 agents, batch 1024, 64-64 actors and critics, Cooperative Navigation
//! observations for N = 3: 14 per agent, critic input 48), one JSON line per case, beside a
//! PyTorch CPU MADDPG update measured on this machine kind (12 ms for the same shapes).
//!
//! Run: `cargo bench -p gene-host --bench maddpg`. The clock only measures; it changes no result.
//! Besides wall-clock `ms`, each line gives `cpu_ms`, the process CPU time per update (from
//! `/proc/self/stat`, Linux), which stays meaningful when other jobs load the machine.

use gene_host::env::ParallelEnv;
use gene_host::env::coop_nav::{CoopNav, CoopNavConfig};
use gene_host::rl::maddpg::{Maddpg, MaddpgConfig};
use gene_host::rl::replay::Transition;
use rand_core::{RngCore, SeedableRng};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// The PyTorch CPU reference for one update of the same shapes, in milliseconds.
const PEER_MS: f64 = 12.0;

/// A uniform action component in `[-1, 1)`.
fn action(rng: &mut rand_pcg::Pcg64Mcg) -> f32 {
    (rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0
}

/// A learner whose buffer holds 20 000 transitions of random play in Cooperative Navigation.
fn filled_learner(threads: usize, rng: &mut rand_pcg::Pcg64Mcg) -> Maddpg {
    let mut env = CoopNav::new(CoopNavConfig::default()).expect("valid config");
    let config = MaddpgConfig {
        threads,
        ..MaddpgConfig::for_env(&env).expect("unit action box")
    };
    let mut learner = Maddpg::new(config, rng).expect("valid config");
    let mut obs = env.reset(Some(0));
    for _ in 0..20_000 {
        let actions: Vec<Vec<f32>> = (0..3).map(|_| vec![action(rng), action(rng)]).collect();
        let step = env.step(&actions).expect("valid action");
        let flat = |v: &[Vec<f32>]| v.iter().flatten().copied().collect::<Vec<f32>>();
        learner
            .replay_mut()
            .push(Transition {
                obs: &flat(&obs),
                actions: &flat(&actions),
                rewards: &step.rewards,
                next_obs: &flat(&step.observations),
                terminated: step.terminations[0],
                truncated: step.truncations[0],
            })
            .expect("finite transition");
        obs = if step.terminations[0] || step.truncations[0] {
            env.reset(None)
        } else {
            step.observations
        };
    }
    learner
}

/// CPU time (user + system) of this process in milliseconds, if `/proc/self/stat` is readable.
fn process_cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // Linux reports clock ticks of USER_HZ = 100 per second.
    Some((utime + stime) * 10.0)
}

fn main() {
    let min_time = Duration::from_secs(3);
    for threads in [1usize, 2] {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        let mut learner = filled_learner(threads, &mut rng);
        for _ in 0..20 {
            black_box(learner.update(&mut rng).expect("update"));
        }
        let cpu0 = process_cpu_ms();
        let t = Instant::now();
        let mut n = 0u32;
        while t.elapsed() < min_time {
            black_box(learner.update(&mut rng).expect("update"));
            n += 1;
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(n);
        let cpu_ms = match (cpu0, process_cpu_ms()) {
            (Some(a), Some(b)) => format!("{:.3}", (b - a) / f64::from(n)),
            _ => "null".to_owned(),
        };
        println!(
            "{{\"case\":\"maddpg_update\",\"agents\":3,\"batch\":1024,\"hidden\":[64,64],\"obs_dim\":14,\"threads\":{threads},\"updates\":{n},\"ms\":{ms:.3},\"cpu_ms\":{cpu_ms},\"peer\":\"pytorch cpu\",\"peer_ms\":{PEER_MS},\"speedup\":{:.2}}}",
            PEER_MS / ms
        );
    }
}
