//! The learnability check of Maze Ant's base learner (DESIGN's "Learnable" gate): TRPO with
//! paper Table 3 settings (`TrpoConfig::default()`) on the dense-reward variant of Maze Ant
//! (`MazeAntReward::Progress`: metres gained along the U route per step, plus 1 at the goal),
//! for 300 updates of 2,000 transitions (3,000 full episodes, the order of the sparse task's
//! budget).
//! Prints, per update, the mean return of the training episodes that ended in its batch, then
//! the mean return of a uniform random policy and of the scripted gait over 10 episodes each.
//!
//! Run: `cargo run --release -p gene-host --example trpo_maze_ant_dense [-- SEED [UPDATES]
//! [KEY=VALUE ...]]`, where a `KEY=VALUE` overrides a `TrpoConfig` default: `max_kl`,
//! `init_log_std`, `gamma`, `gae_lambda`, `batch`, `hidden` (both networks' widths, e.g.
//! `64x64`), or the env's `solver_iterations`.

use gene_host::env::Env;
use gene_host::env::maze_ant::{MazeAnt, MazeAntConfig, MazeAntReward, ScriptedGait};
use gene_host::rl::Agent;
use gene_host::rl::trpo::{Trpo, TrpoConfig};
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

fn parse<T: std::str::FromStr>(key: &str, value: &str) -> T {
    value
        .parse()
        .unwrap_or_else(|_| panic!("bad value for {key}: {value}"))
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args
        .next()
        .map_or(0, |s| s.parse().expect("SEED is an integer"));
    let updates: u64 = args
        .next()
        .map_or(300, |s| s.parse().expect("UPDATES is an integer"));
    let mut config = MazeAntConfig {
        reward: MazeAntReward::Progress,
        ..MazeAntConfig::default()
    };
    let mut trpo = TrpoConfig::default();
    for kv in args {
        let (key, value) = kv.split_once('=').expect("an override is KEY=VALUE");
        let float = || parse::<f64>(key, value);
        match key {
            "max_kl" => trpo.max_kl = float(),
            "init_log_std" => trpo.init_log_std = float() as f32,
            "gamma" => trpo.gamma = float(),
            "gae_lambda" => trpo.gae_lambda = float(),
            "batch" => trpo.batch = parse(key, value),
            "hidden" => {
                let widths: Vec<usize> = value.split('x').map(|w| parse(key, w)).collect();
                trpo.actor_hidden = widths.clone();
                trpo.critic_hidden = widths;
            }
            "solver_iterations" => {
                config.solver_iterations = parse(key, value);
            }
            _ => panic!("unknown override {key}"),
        }
    }
    println!("# {trpo:?}");
    let mut env = MazeAnt::new(config).expect("a valid config");
    let mut rng = Pcg64::seed_from_u64(seed);
    let (obs_dim, act_dim) = (env.observation_space().dim(), env.action_space().dim());
    let mut agent = Trpo::new(obs_dim, act_dim, trpo, &mut rng).expect("a valid config");

    let mut obs = env.reset(Some(seed));
    let (mut ret, mut batch_returns, mut episodes) = (0.0f64, Vec::new(), 0u64);
    println!("update,episodes,mean_return,episodes_in_batch");
    while agent.updates() < updates {
        let a = agent
            .act(&obs, true, &mut rng)
            .expect("a valid observation");
        let out = env.step(&a).expect("a valid action");
        ret += f64::from(out.reward);
        let stats = agent
            .observe(
                out.reward,
                &out.observation,
                out.terminated,
                out.truncated,
                &mut rng,
            )
            .expect("a finite update");
        obs = out.observation;
        if out.terminated || out.truncated {
            batch_returns.push(ret);
            episodes += 1;
            ret = 0.0;
            obs = env.reset(None);
        }
        if stats.is_some() {
            let n = batch_returns.len().max(1) as f64;
            let mean = batch_returns.iter().sum::<f64>() / n;
            println!(
                "{},{episodes},{mean:.3},{}",
                agent.updates(),
                batch_returns.len()
            );
            batch_returns.clear();
        }
    }

    let mut episode_return = |policy: &mut dyn FnMut(&[f32], usize) -> Vec<f32>| {
        let mut total = 0.0f64;
        for e in 0..10 {
            let mut obs = env.reset(Some(1000 + e));
            for t in 0.. {
                let out = env.step(&policy(&obs, t)).expect("a valid action");
                total += f64::from(out.reward);
                obs = out.observation;
                if out.terminated || out.truncated {
                    break;
                }
            }
        }
        total / 10.0
    };
    let mut random_rng = Pcg64::seed_from_u64(seed ^ 0x5eed);
    let random = episode_return(&mut |_, _| {
        (0..act_dim)
            .map(|_| (random_rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0)
            .collect()
    });
    let trained = episode_return(&mut |o, _| {
        agent
            .act(o, false, &mut Pcg64::seed_from_u64(0))
            .expect("a valid observation")
    });
    let gait = ScriptedGait::default();
    let period = MazeAntConfig::default().control_period();
    let scripted = episode_return(&mut |o, t| gait.action(o, t, period).to_vec());
    println!(
        "# mean return over 10 episodes: random policy {random:.3}, trained policy (mean \
         action) {trained:.3}, scripted gait {scripted:.3}"
    );
}
