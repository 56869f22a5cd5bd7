//! One MADDPG update (3 agents, batch 1024, 64-64 actors and critics, Cooperative Navigation
//! observations for N = 3: 14 per agent, critic input 48), one JSON line per case. The PyTorch
//! peer of the same update and the ratios come from `peers/sitting.py`, which runs it beside this
//! bench in one sitting (README, "What works, measured").
//!
//! Run: `cargo bench -p gene-host --bench maddpg` (`-- threads=T` times only `T` threads, for a
//! profiler; `seconds=S` times each case for `S` s, default 3). The clock only measures; it
//! changes no result.
//! Updates are timed in blocks of 20: `ms` is the mean over the whole time, `median_ms` the
//! median of the blocks' means, the statistic the PyTorch peer reports (the median of 5 blocks
//! of 20), which a burst of load on a shared host moves less than the mean.
//! Besides wall-clock `ms`, each line gives `cpu_ms`, the process CPU time per update (from
//! `/proc/self/stat`, Linux), which stays meaningful when other jobs load the machine, and
//! `digest`, an FNV-1a 64 of every network's parameter bits after the 20 warm-up updates: the
//! same on 1 and 2 threads, and unchanged by a change that keeps the bits. It also gives the
//! update's `gflop` (multiply-adds of every product it computes, counted from the shapes,
//! times 2), its achieved `gflops`, and `of_fma_peak`, that against this core's `f32` FMA peak
//! measured first in the same run (`fma_peak`: 12 independent chains of 512-bit FMAs where
//! AVX-512F is found, else 256-bit), the roofline no implementation of the update can pass.
//!
//! `cargo bench -p gene-host --bench maddpg -- dense [agents=3] [episodes=10000] [seed=0]
//! [eval_every=250] [noise=ou|gaussian]` instead runs DESIGN's "learnable" gate for
//! Cooperative Navigation: MADDPG with its defaults (paper Table 3, OU noise) trained on the
//! dense-reward variant (MPE `simple_spread`'s reward, [`CoopNavReward::Dense`]) from the
//! paper's initial state, printing the return curve (one JSON line per evaluation: the greedy
//! policy's return from the initial state, and the mean return of the last training
//! episodes), beside the return of a uniformly random policy (mean of 200 episodes) and of
//! the scripted controller; the last line gives how far MADDPG got from random to scripted,
//! `(R − R_random) / (R_scripted − R_random)`, with `R` the mean of the last four greedy
//! evaluations. A return is the sum over the episode's 50 steps of the agents' mean reward.
//! It also prints, for N = 2, 3, 4, the step at which the scripted controller solves the
//! sparse task (every landmark occupied).

use gene_host::env::ParallelEnv;
use gene_host::env::coop_nav::{CoopNav, CoopNavConfig, CoopNavReward};
use gene_host::experiment::record::fnv1a64;
use gene_host::rl::MultiAgent;
use gene_host::rl::maddpg::{Maddpg, MaddpgConfig};
use gene_host::rl::noise::ExplorationNoise;
use gene_host::rl::replay::Transition;
use rand_core::{RngCore, SeedableRng};
use std::hint::black_box;
use std::time::{Duration, Instant};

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

/// One episode of `policy` from the initial state: the sum over steps of the agents' mean
/// reward, and the step at which the episode terminated (if it did).
fn episode(
    env: &mut CoopNav,
    mut policy: impl FnMut(&CoopNav, &[Vec<f32>]) -> Vec<Vec<f32>>,
) -> (f64, Option<usize>) {
    let mut obs = env.reset(None);
    let mut ret = 0.0f64;
    loop {
        let actions = policy(env, &obs);
        let step = env.step(&actions).expect("valid actions");
        ret += step.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / step.rewards.len() as f64;
        if step.terminations[0] {
            return (ret, Some(env.steps()));
        }
        if step.truncations[0] {
            return (ret, None);
        }
        obs = step.observations;
    }
}

/// A `key=value` argument, or `default`.
fn arg<T: std::str::FromStr>(args: &[String], key: &str, default: T) -> T {
    args.iter()
        .find_map(|a| a.strip_prefix(key)?.strip_prefix('=')?.parse().ok())
        .unwrap_or(default)
}

/// The dense-reward learnability check (module docs).
fn dense_check(args: &[String]) {
    let agents: usize = arg(args, "agents", 3);
    let episodes: usize = arg(args, "episodes", 10_000);
    let seed: u64 = arg(args, "seed", 0);
    let eval_every: usize = arg(args, "eval_every", 250);
    let noise: String = arg(args, "noise", "ou".to_string());

    // The sparse task is solvable: the scripted controller from the initial state.
    for n in 2..=4 {
        let mut env = CoopNav::new(CoopNavConfig {
            num_agents: n,
            ..CoopNavConfig::default()
        })
        .expect("valid config");
        let (_, solved_at) = episode(&mut env, |e, _| e.scripted_actions());
        // How many of the 9^N constant joint actions from {-1, 0, 1}^2 per agent solve the
        // sparse task from the initial state: the border makes every corner the end of a
        // saturated push, so a policy that merely saturates can solve it by luck.
        let extremes = [-1.0f32, 0.0, 1.0];
        let combos = 9usize.pow(n as u32);
        let constant_solves = (0..combos)
            .filter(|&code| {
                let acts: Vec<Vec<f32>> = (0..n)
                    .map(|i| {
                        let c = code / 9usize.pow(i as u32) % 9;
                        vec![extremes[c / 3], extremes[c % 3]]
                    })
                    .collect();
                episode(&mut env, |_, _| acts.clone()).1.is_some()
            })
            .count();
        println!(
            "{{\"case\":\"scripted_sparse\",\"agents\":{n},\"horizon\":{},\"solved_at_step\":{},\"constant_actions_solving\":{constant_solves},\"constant_actions\":{combos}}}",
            env.horizon(),
            solved_at.map_or("null".to_string(), |s| s.to_string())
        );
    }

    let config = CoopNavConfig {
        num_agents: agents,
        reward: CoopNavReward::Dense,
        ..CoopNavConfig::default()
    };
    let mut env = CoopNav::new(config).expect("valid config");
    env.reset(Some(seed));
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let (scripted, _) = episode(&mut env, |e, _| e.scripted_actions());
    let random = (0..200)
        .map(|_| {
            episode(&mut env, |_, _| {
                (0..agents)
                    .map(|_| vec![action(&mut rng), action(&mut rng)])
                    .collect()
            })
            .0
        })
        .sum::<f64>()
        / 200.0;
    let exploration = match noise.as_str() {
        "gaussian" => ExplorationNoise::Gaussian { sigma: 0.1 },
        _ => ExplorationNoise::default(),
    };
    let maddpg = MaddpgConfig {
        exploration,
        ..MaddpgConfig::for_env(&env).expect("unit action box")
    };
    println!(
        "{{\"case\":\"dense_baselines\",\"agents\":{agents},\"seed\":{seed},\"random_return\":{random:.3},\"scripted_return\":{scripted:.3},\"noise\":\"{noise}\",\"learning_starts\":{}}}",
        maddpg.learning_starts
    );
    let mut learner = Maddpg::new(maddpg, &mut rng).expect("valid config");
    let started = Instant::now();
    let (mut block, mut evals) = (Vec::new(), Vec::new());
    for ep in 1..=episodes {
        let mut obs = env.reset(None);
        let mut ret = 0.0f64;
        loop {
            let actions = learner
                .act(&obs, true, &mut rng)
                .expect("valid observations");
            let step = env.step(&actions).expect("valid actions");
            ret += step.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / agents as f64;
            let (term, trunc) = (step.terminations[0], step.truncations[0]);
            learner
                .observe(&step.rewards, &step.observations, term, trunc, &mut rng)
                .expect("finite transition");
            if term || trunc {
                break;
            }
            obs = step.observations;
        }
        block.push(ret);
        if ep % eval_every == 0 {
            let (greedy, _) = episode(&mut env, |_, o| {
                learner.act(o, false, &mut rng).expect("valid observations")
            });
            evals.push(greedy);
            let train = block.iter().sum::<f64>() / block.len() as f64;
            block.clear();
            println!(
                "{{\"case\":\"dense_curve\",\"agents\":{agents},\"episode\":{ep},\"updates\":{},\"greedy_return\":{greedy:.3},\"train_return\":{train:.3},\"fraction\":{:.3},\"s\":{:.1}}}",
                learner.updates(),
                (greedy - random) / (scripted - random),
                started.elapsed().as_secs_f64()
            );
        }
    }
    let last: Vec<f64> = evals.iter().rev().take(4).copied().collect();
    let r = last.iter().sum::<f64>() / last.len().max(1) as f64;
    println!(
        "{{\"case\":\"dense_result\",\"agents\":{agents},\"seed\":{seed},\"episodes\":{episodes},\"random_return\":{random:.3},\"scripted_return\":{scripted:.3},\"maddpg_return_last4\":{r:.3},\"fraction_of_the_way\":{:.3},\"passes_0.8\":{}}}",
        (r - random) / (scripted - random),
        (r - random) / (scripted - random) >= 0.8
    );
}

/// FNV-1a 64 of the bits of every actor's and critic's parameters: after the same updates
/// from the same seed, two builds (or thread counts) that compute the same bits print the same
/// digest.
fn params_digest(learner: &Maddpg) -> u64 {
    let bytes: Vec<u8> = (0..)
        .map_while(|i| Some((learner.actor(i)?, learner.critic(i)?)))
        .flat_map(|(actor, critic)| actor.params().iter().chain(critic.params()))
        .flat_map(|v| v.to_bits().to_le_bytes())
        .collect();
    fnv1a64(&bytes)
}

/// Multiply-adds of one update per sample, from the shapes (N agents, observations `o`,
/// actions `a`, hidden `h`-`h`, critic input `N·(o + a)`): the N target actors; per agent the
/// target critic and the critic forward, the critic's weight and hidden-layer input gradients,
/// the actor forward, the critic forward on the policy's action, its input gradient down to
/// the agent's action rows, and the actor's weight and hidden-layer input gradients.
fn macs_per_sample(n: usize, o: usize, a: usize, h: usize) -> usize {
    let ci = n * (o + a);
    let actor = o * h + h * h + h * a;
    let critic = ci * h + h * h + h;
    let critic_hidden_grads = h + h * h;
    let actor_hidden_grads = h * a + h * h;
    n * actor
        + n * (3 * critic
            + critic
            + critic_hidden_grads
            + actor
            + (critic_hidden_grads + a * h)
            + actor
            + actor_hidden_grads)
}

/// This core's `f32` FMA peak in GFLOP/s (2 flops per lane per FMA): 12 independent chains
/// of FMAs, 512-bit where AVX-512F is found, else 256-bit with FMA, else `None`.
fn fma_peak_gflops() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        #[target_feature(enable = "avx512f")]
        fn chains512(iters: u64) -> f32 {
            let m = _mm512_set1_ps(0.999_999_9);
            let c = _mm512_set1_ps(1e-8);
            let mut x: [__m512; 12] = core::array::from_fn(|i| _mm512_set1_ps(1.0 + i as f32));
            for _ in 0..iters {
                for v in x.iter_mut() {
                    *v = _mm512_fmadd_ps(*v, m, c);
                }
            }
            x.iter().map(|v| _mm512_reduce_add_ps(*v)).sum()
        }
        #[target_feature(enable = "avx2,fma")]
        fn chains256(iters: u64) -> f32 {
            let m = _mm256_set1_ps(0.999_999_9);
            let c = _mm256_set1_ps(1e-8);
            let mut x: [__m256; 12] = core::array::from_fn(|i| _mm256_set1_ps(1.0 + i as f32));
            for _ in 0..iters {
                for v in x.iter_mut() {
                    *v = _mm256_fmadd_ps(*v, m, c);
                }
            }
            let mut out = [0.0f32; 8];
            // SAFETY: `out` holds 8 floats.
            unsafe {
                _mm256_storeu_ps(
                    out.as_mut_ptr(),
                    x.iter()
                        .fold(_mm256_setzero_ps(), |a, v| _mm256_add_ps(a, *v)),
                )
            };
            out.iter().sum()
        }
        let iters = 50_000_000u64;
        let (lanes, run): (f64, fn(u64) -> f32) = if is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F was just detected.
            (16.0, |n| unsafe { chains512(n) })
        } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: AVX2 and FMA were just detected.
            (8.0, |n| unsafe { chains256(n) })
        } else {
            return None;
        };
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            black_box(run(black_box(iters)));
            best = best.min(t.elapsed().as_secs_f64());
        }
        Some(12.0 * iters as f64 * lanes * 2.0 / best / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        None
    }
}

/// Updates per timed block (the PyTorch peer's block).
const BLOCK: u32 = 20;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "dense") {
        dense_check(&args);
        return;
    }
    let peak = fma_peak_gflops();
    let gflop = 2.0 * macs_per_sample(3, 14, 2, 64) as f64 * 1024.0 / 1e9;
    let min_time = Duration::from_secs(arg(&args, "seconds", 3));
    // `threads=T` times only that thread count (for a profiler), else 1 and 2.
    let counts: Vec<usize> = match arg(&args, "threads", 0usize) {
        0 => vec![1, 2],
        t => vec![t],
    };
    for threads in counts {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        let mut learner = filled_learner(threads, &mut rng);
        for _ in 0..20 {
            black_box(learner.update(&mut rng).expect("update"));
        }
        let digest = params_digest(&learner);
        let cpu0 = process_cpu_ms();
        let t = Instant::now();
        let mut n = 0u32;
        let mut blocks = Vec::new();
        // At least one block, whatever `seconds` is.
        while blocks.is_empty() || t.elapsed() < min_time {
            let block = Instant::now();
            for _ in 0..BLOCK {
                black_box(learner.update(&mut rng).expect("update"));
            }
            blocks.push(block.elapsed().as_secs_f64() * 1e3 / f64::from(BLOCK));
            n += BLOCK;
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(n);
        blocks.sort_by(f64::total_cmp);
        let median_ms = match blocks.len() % 2 {
            1 => blocks[blocks.len() / 2],
            _ => 0.5 * (blocks[blocks.len() / 2 - 1] + blocks[blocks.len() / 2]),
        };
        let cpu_ms = match (cpu0, process_cpu_ms()) {
            (Some(a), Some(b)) => format!("{:.3}", (b - a) / f64::from(n)),
            _ => "null".to_owned(),
        };
        let nb = blocks.len();
        let gflops = gflop / (ms / 1e3);
        let (peak_s, share) = match peak {
            Some(p) => (
                format!("{p:.1}"),
                format!("{:.3}", gflops / p / threads as f64),
            ),
            None => ("null".to_owned(), "null".to_owned()),
        };
        println!(
            "{{\"case\":\"maddpg_update\",\"agents\":3,\"batch\":1024,\"hidden\":[64,64],\"obs_dim\":14,\"threads\":{threads},\"updates\":{n},\"ms\":{ms:.3},\"median_ms\":{median_ms:.3},\"blocks\":{nb},\"cpu_ms\":{cpu_ms},\"digest\":\"{digest:016x}\",\"gflop\":{gflop:.4},\"gflops\":{gflops:.1},\"fma_peak\":{peak_s},\"of_fma_peak\":{share}}}"
        );
    }
}
