//! Time of one learner update at the paper's settings: PPO (Maze: 200 transitions, 10 epochs,
//! minibatch 64, 128-128 nets, obs 2, act 2; its PyTorch peer and the ratio come from
//! `peers/sitting.py`, in one sitting with this bench), and TRPO (Maze Ant: 2000 transitions,
//! 32-32 nets, the ant's 29-D observation, 8 actions). Synthetic transitions; the update is timed in the `observe` call
//! that completes the batch. Prints one JSON line per case.
//! Run: `cargo bench -p gene-host --bench rl` (`GENE_BENCH_REPEATS`, `GENE_BENCH_CASE`).

use std::time::Instant;

use gene_core::rng::unit_f64;
use gene_host::rl::Agent;
use gene_host::rl::ppo::{Ppo, PpoConfig};
use gene_host::rl::trpo::{Trpo, TrpoConfig};
use rand_pcg::Pcg64Mcg;

/// Nanoseconds this thread has run on a CPU (Linux `/proc/thread-self/schedstat`), so that
/// a figure taken on a loaded machine still says what the update costs; `None` elsewhere.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Feeds `batch` synthetic transitions (random observations in `[0, 1]^obs_dim`, sparse
/// rewards, an episode end every 50 steps) and returns the milliseconds of the last
/// `observe`, which runs the update: `(wall ms, thread CPU ms)`.
fn one_update(
    agent: &mut dyn Agent,
    obs_dim: usize,
    batch: usize,
    rng: &mut Pcg64Mcg,
) -> (f64, f64) {
    let mut obs: Vec<f32> = (0..obs_dim).map(|_| unit_f64(rng) as f32).collect();
    for t in 0..batch {
        agent
            .act(&obs, true, rng)
            .expect("synthetic observations are valid");
        let next: Vec<f32> = (0..obs_dim).map(|_| unit_f64(rng) as f32).collect();
        let reward = if unit_f64(rng) < 0.05 { 1.0 } else { 0.0 };
        let (terminated, truncated) = (reward > 0.0, (t + 1) % 50 == 0);
        let (start, cpu_start) = (Instant::now(), thread_cpu_ns());
        let stats = agent
            .observe(reward, &next, terminated, truncated, rng)
            .expect("synthetic transitions are valid");
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if t + 1 == batch {
            assert!(stats.is_some(), "the last transition completes the batch");
            let cpu = match (cpu_start, thread_cpu_ns()) {
                (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
                _ => f64::NAN,
            };
            return (ms, cpu);
        }
        obs = next;
    }
    unreachable!("batch > 0")
}

/// One JSON line: wall-clock median and minimum, and the median CPU time of the calling thread
/// (with two threads it leaves out the critic's).
fn report(case: &str, detail: &str, times: Vec<(f64, f64)>) {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[0])
    };
    let (wall, wall_min) = median(times.iter().map(|t| t.0).collect());
    let (cpu, _) = median(times.iter().map(|t| t.1).collect());
    println!(
        r#"{{"case":"{case}",{detail},"repeats":{},"median_ms":{wall:.3},"min_ms":{wall_min:.3},"median_thread_cpu_ms":{cpu:.3}}}"#,
        times.len(),
    );
}

fn main() {
    let repeats: usize = std::env::var("GENE_BENCH_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(11);
    let filter = std::env::var("GENE_BENCH_CASE").unwrap_or_default();
    let mut rng = Pcg64Mcg::new(2020);
    // The default PPO update trains the policy and the critic on two threads; with a
    // `target_kl` (here one that never stops it) the two run one after the other on one
    // thread, the same arithmetic, so that case's thread CPU time is the whole update's cost.
    for (case, target_kl) in [
        ("ppo_update", None),
        ("ppo_update_one_thread", Some(f64::INFINITY)),
    ] {
        if !case.contains(&filter) {
            continue;
        }
        let config = PpoConfig {
            target_kl,
            ..PpoConfig::default()
        };
        let batch = config.batch;
        let mut agent = Ppo::new(2, 2, config, &mut rng).expect("valid config");
        one_update(&mut agent, 2, batch, &mut rng); // warm-up
        let times = (0..repeats)
            .map(|_| one_update(&mut agent, 2, batch, &mut rng))
            .collect();
        let threads = if target_kl.is_some() { 1 } else { 2 };
        report(
            case,
            &format!(
                r#""threads":{threads},"transitions":200,"epochs":10,"minibatch":64,"hidden":[128,128],"obs_dim":2,"act_dim":2"#
            ),
            times,
        );
    }
    if "trpo_update".contains(&filter) {
        let config = TrpoConfig::default();
        let batch = config.batch;
        let obs_dim = gene_host::env::maze_ant::STATE_DIM;
        let mut agent = Trpo::new(obs_dim, 8, config, &mut rng).expect("valid config");
        one_update(&mut agent, obs_dim, batch, &mut rng);
        let times = (0..repeats)
            .map(|_| one_update(&mut agent, obs_dim, batch, &mut rng))
            .collect();
        report(
            "trpo_update",
            &format!(
                r#""transitions":2000,"cg_iters":10,"value_epochs":5,"hidden":[32,32],"obs_dim":{obs_dim},"act_dim":8"#
            ),
            times,
        );
    }
}
