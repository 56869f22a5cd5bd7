//! Env steps per second, seeded random actions, one JSON line per env (Maze Ant on 1 and 2
//! threads, one env copy each, as the vectorised rollouts step them; Maze Ant also in simulated
//! seconds per second). The Python peers (a numpy point maze, PettingZoo MPE `simple_spread`,
//! Gymnasium MuJoCo Ant-v5) and the ratios come from `peers/sitting.py`, which runs them beside
//! this bench in one sitting (README).
//!
//! Run: `cargo bench -p gene-host --bench envs`. The clock only measures; it changes no result.

use gene_host::env::coop_nav::{CoopNav, CoopNavConfig};
use gene_host::env::maze::Maze;
use gene_host::env::maze_ant::MazeAnt;
use gene_host::env::{Env, ParallelEnv};
use rand_core::{RngCore, SeedableRng};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// A uniform action component in `[-1, 1)`.
fn action(rng: &mut rand_pcg::Pcg64Mcg) -> f32 {
    (rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0
}

/// Runs `step` (which reports whether the episode ended) for at least `min_time` after a short
/// warm-up, resetting on episode end; returns steps per second.
fn measure(min_time: Duration, mut step: impl FnMut() -> bool, mut reset: impl FnMut()) -> f64 {
    for _ in 0..1000 {
        if step() {
            reset();
        }
    }
    let t = Instant::now();
    let mut n = 0u64;
    loop {
        for _ in 0..1000 {
            if step() {
                reset();
            }
        }
        n += 1000;
        let dt = t.elapsed();
        if dt >= min_time {
            return n as f64 / dt.as_secs_f64();
        }
    }
}

/// CPU seconds the calling thread has used (user + system, from `/proc/thread-self/stat`,
/// Linux); `None` elsewhere. On a loaded machine steps per CPU second is the figure that does
/// not depend on how much of a core the other jobs left us.
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split(' ').collect();
    let (utime, stime): (f64, f64) = (fields.get(11)?.parse().ok()?, fields.get(12)?.parse().ok()?);
    // USER_HZ is 100 on every Linux configuration this runs on.
    Some((utime + stime) / 100.0)
}

fn report(env: &str, steps_per_s: f64, extra: &str) {
    println!("{{\"env\":\"{env}\",\"steps_per_s\":{steps_per_s:.0}{extra}}}");
}

fn main() {
    let min_time = Duration::from_secs(2);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);

    let mut maze = Maze::default();
    maze.reset(Some(0));
    let cell = std::cell::RefCell::new(maze);
    let sps = measure(
        min_time,
        || {
            let a = [action(&mut rng), action(&mut rng)];
            let out = cell.borrow_mut().step(&a).expect("valid action");
            black_box(&out.observation);
            out.terminated || out.truncated
        },
        || {
            cell.borrow_mut().reset(None);
        },
    );
    report("maze", sps, "");

    for n in [3usize, 4] {
        let mut env = CoopNav::new(CoopNavConfig {
            num_agents: n,
            ..CoopNavConfig::default()
        })
        .expect("valid config");
        env.reset(Some(0));
        let cell = std::cell::RefCell::new(env);
        let mut actions = vec![vec![0.0f32; 2]; n];
        let sps = measure(
            min_time,
            || {
                for a in actions.iter_mut() {
                    a[0] = action(&mut rng);
                    a[1] = action(&mut rng);
                }
                let out = cell.borrow_mut().step(&actions).expect("valid actions");
                black_box(&out.observations);
                out.terminations[0] || out.truncations[0]
            },
            || {
                cell.borrow_mut().reset(None);
            },
        );
        report(&format!("coop_nav_n{n}"), sps, "");
    }

    // Maze Ant on 1 and 2 threads: each thread steps its own copy (its own seeded actions),
    // as a wave of the vectorised rollouts does (`experiment::rollout`).
    let control_period = f64::from(MazeAnt::default().config().control_period());
    for threads in [1usize, 2] {
        // The threads run side by side over the same interval: their rates add up.
        let per_thread: Vec<(f64, Option<f64>)> = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|k| {
                    scope.spawn(move || {
                        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(100 + k as u64);
                        let mut ant = MazeAnt::default();
                        ant.reset(Some(k as u64));
                        let cell = std::cell::RefCell::new(ant);
                        let (wall, cpu) = (Instant::now(), thread_cpu_s());
                        let sps = measure(
                            min_time,
                            || {
                                let a: Vec<f32> = (0..8).map(|_| action(&mut rng)).collect();
                                let out = cell.borrow_mut().step(&a).expect("valid action");
                                black_box(&out.observation);
                                out.terminated || out.truncated
                            },
                            || {
                                cell.borrow_mut().reset(None);
                            },
                        );
                        // Steps per CPU second: the wall-clock rate scaled by wall / CPU time
                        // of this thread's measurement (its warm-up included in both).
                        let cpu_share = cpu
                            .zip(thread_cpu_s())
                            .map(|(a, b)| (b - a) / wall.elapsed().as_secs_f64());
                        (sps, cpu_share.map(|share| sps / share))
                    })
                })
                .collect();
            workers
                .into_iter()
                .map(|w| w.join().expect("worker"))
                .collect()
        });
        let sps: f64 = per_thread.iter().map(|(s, _)| s).sum();
        let cpu: Option<f64> = per_thread.iter().map(|(_, c)| *c).sum();
        let sim = sps * control_period;
        report(
            "maze_ant",
            sps,
            &format!(
                ",\"threads\":{threads},\"control_period_s\":{control_period:.3},\"sim_s_per_s\":{sim:.1}{}",
                cpu.map(|c| format!(
                    ",\"steps_per_cpu_s_per_thread\":{:.0},\"sim_s_per_cpu_s_per_thread\":{:.1}",
                    c / threads as f64,
                    c / threads as f64 * control_period,
                ))
                .unwrap_or_default()
            ),
        );
    }
}
