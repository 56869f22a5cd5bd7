//! The firmware's fixture (issue 20): episodes in the default Maze, buffered as GENE buffers
//! them, and two VAEs trained on the buffers, exported as gene-core model blobs.
//!
//! Episodes of a random-walk policy (a persistent heading, turned by uniform noise each step)
//! start a quarter of the time from the maze's initial state, else from a uniform free state
//! (as GENE's generated starts would); an episode is successful when it reaches the goal. Every state is
//! offered to gene-core's buffers (`B0`, `B1`, 1,024 states each, reservoir sampling once
//! full) with an RNG seeded with `BUFFER_SEED`, the same the firmware uses, so the firmware's
//! buffers hold the same states. The VAE (`k = 1`, and `k = 2` for the k-d tree path) is
//! trained on `B0 ∪ B1` with gene-host's default settings, as a GENE refit does.
//!
//! Writes `firmware/fixtures/{states.bin, model_k1.bin, model_k2.bin}` (format: the firmware's
//! `Fixture::parse` and gene-core's `model` module). Deterministic: the same build writes the
//! same bytes.
//!
//! Run: `cargo run --release -p gene-host --example firmware_fixture [-- OUT_DIR]`

use std::path::PathBuf;

use gene_core::kde::Bandwidth;
use gene_core::{Model, StateBuffer};
use gene_host::env::maze::{Maze, MazeConfig};
use gene_host::env::{Env, StartStates};
use gene_host::vae::{HostVae, VaeConfig};
use rand_core::{RngCore, SeedableRng};
use rand_pcg::{Pcg32, Pcg64};

/// Buffer capacity `N` (the firmware's `CAPACITY`).
const CAPACITY: usize = 1024;
/// Start states the firmware generates per case (its `T`).
const T: u32 = 100;
/// States to offer in all (about three for every slot of `B0`, so its reservoir is used).
const STATES: usize = 3000;
/// Seed of the episodes (starts, policy noise).
const EPISODE_SEED: u64 = 20;
/// Seed of the buffers' reservoir draws (the firmware uses it too).
const BUFFER_SEED: u64 = 21;
/// Seed of VAE training (initial weights, shuffles, noise).
const TRAIN_SEED: u64 = 22;
/// Seed of the firmware's first generation.
const GENERATE_SEED: u64 = 23;

fn unit(rng: &mut Pcg64) -> f32 {
    (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32
}

/// One episode: its generator states and whether it reached the goal.
type Episode = (Vec<[f32; 2]>, bool);

/// One episode's generator states and whether it reached the goal.
fn episode(maze: &mut Maze, rng: &mut Pcg64) -> Result<Episode, Box<dyn std::error::Error>> {
    if rng.next_u32().is_multiple_of(4) {
        maze.reset(None);
    } else {
        loop {
            let s = [unit(rng), unit(rng)];
            if maze.is_valid_state(&s) {
                maze.set_state(&s)?;
                break;
            }
        }
    }
    let mut states = vec![[maze.position()[0], maze.position()[1]]];
    let mut heading = unit(rng) * std::f32::consts::TAU;
    loop {
        heading += (unit(rng) - 0.5) * 1.5;
        let step = maze.step(&[heading.cos(), heading.sin()])?;
        let p = maze.position();
        states.push([p[0], p[1]]);
        if step.terminated {
            return Ok((states, true));
        }
        if step.truncated {
            return Ok((states, false));
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out_dir = std::env::args().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../firmware/fixtures"),
        PathBuf::from,
    );
    let mut maze = Maze::new(MazeConfig::default())?;
    let mut rng = Pcg64::seed_from_u64(EPISODE_SEED);
    let mut offered: Vec<([f32; 2], bool)> = Vec::with_capacity(STATES + 64);
    let mut episodes = [0usize; 2];
    while offered.len() < STATES {
        let (states, success) = episode(&mut maze, &mut rng)?;
        episodes[usize::from(success)] += 1;
        offered.extend(states.into_iter().map(|s| (s, success)));
    }

    // The buffers exactly as the firmware fills them.
    let mut failed = Box::new(StateBuffer::<2, CAPACITY>::new());
    let mut successful = Box::new(StateBuffer::<2, CAPACITY>::new());
    let mut buffer_rng = Pcg32::seed_from_u64(BUFFER_SEED);
    for (s, success) in &offered {
        let b = if *success {
            &mut successful
        } else {
            &mut failed
        };
        b.push(s, &mut buffer_rng)?;
    }
    let training: Vec<[f32; 2]> = failed
        .as_slice()
        .iter()
        .chain(successful.as_slice())
        .copied()
        .collect();
    println!(
        "{} episodes ({} failed, {} successful), {} states offered; B0 holds {} of {}, B1 {} of {}",
        episodes[0] + episodes[1],
        episodes[0],
        episodes[1],
        offered.len(),
        failed.len(),
        failed.seen(),
        successful.len(),
        successful.seen()
    );

    let mut header = Vec::with_capacity(36);
    header.extend_from_slice(b"GFX1");
    header.extend_from_slice(&2u32.to_le_bytes());
    header.extend_from_slice(&(CAPACITY as u32).to_le_bytes());
    header.extend_from_slice(&BUFFER_SEED.to_le_bytes());
    header.extend_from_slice(&GENERATE_SEED.to_le_bytes());
    header.extend_from_slice(&T.to_le_bytes());
    header.extend_from_slice(&(offered.len() as u32).to_le_bytes());
    let mut states = header;
    for (s, success) in &offered {
        states.extend_from_slice(&u32::from(*success).to_le_bytes());
        for v in s {
            states.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::create_dir_all(&out_dir)?;
    std::fs::write(out_dir.join("states.bin"), &states)?;

    let mut train_rng = Pcg64::seed_from_u64(TRAIN_SEED);
    let h = Bandwidth::DEFAULT;
    let config1 = VaeConfig::default();
    let (vae1, report1) = HostVae::train(&training, &config1, &mut train_rng)?;
    let config2 = VaeConfig {
        latent_dim: 2,
        ..VaeConfig::default()
    };
    let (vae2, report2) = HostVae::train(&training, &config2, &mut train_rng)?;
    for (name, report) in [("k1", &report1), ("k2", &report2)] {
        println!(
            "VAE {name}: reconstruction MSE {:.5}, encoding spread {:?} bandwidths, {} steps",
            report.reconstruction_mse,
            report.spread_in_bandwidths(h),
            report.steps
        );
    }
    let mut blob = vec![0u8; 16 * 1024];
    let model1 = Model {
        vae: vae1.to_core::<2, 1, 32, 32>()?,
        bandwidth: h,
    };
    let n = model1.to_blob(&mut blob)?;
    std::fs::write(out_dir.join("model_k1.bin"), &blob[..n])?;
    let model2 = Model {
        vae: vae2.to_core::<2, 2, 32, 32>()?,
        bandwidth: h,
    };
    let n2 = model2.to_blob(&mut blob)?;
    std::fs::write(out_dir.join("model_k2.bin"), &blob[..n2])?;
    println!(
        "wrote states.bin ({} bytes), model_k1.bin ({n} bytes), model_k2.bin ({n2} bytes) to {}",
        states.len(),
        out_dir.display()
    );
    Ok(())
}
