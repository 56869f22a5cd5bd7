//! # gene-host
//!
//! GENE on a host with `std`: neural-network and VAE training, the online GENE loop that any RL
//! code drives, the RL algorithms and baselines, the three environments and the `gene` CLI.
//!
//! | module | what |
//! |---|---|
//! | [`starts`] | start-state methods behind one trait: [`starts::Gene`] (its docs show it driving a 20-line random-walk loop), Uniform, History, Demonstration, RCG, InitialOnly |
//! | [`vae`], [`nn`] | hand-written batched MLPs, Adam, the VAE trainer and its export to gene-core |
//! | [`rl`] | PPO, TRPO, MADDPG behind the [`rl::Agent`] / [`rl::MultiAgent`] interface; the RND bonus as an [`rl::Agent`] wrapper |
//! | [`env`](mod@env) | Maze, Cooperative Navigation, Maze Ant; PNG rendering |
//! | [`experiment`] | the runner that wires them, evaluation, results files, figures |
//! | [`sweep`] | many runs in parallel (shardable, resumable), summary CSV / table, the paper's figures |
//! | [`plot`] | PNG charts |
//!
//! `env`, `rl`, `experiment`, `sweep`, `plot`, RCG and the `gene` binary need the default
//! feature `lab`. Without it (`default-features = false`, as gene-ffi builds it) the crate is
//! training and the online generator only, and pulls in none of the lab's dependencies (rapier3d,
//! clap, ...: `[features]` in Cargo.toml): `nn`, `vae` and `starts` with GENE, InitialOnly,
//! Uniform, History, Demonstration and Goal GAN.
#![deny(missing_docs)]
// The table above links the lab's modules, which a build without `lab` lacks.
#![cfg_attr(not(feature = "lab"), allow(rustdoc::broken_intra_doc_links))]

#[cfg(feature = "lab")]
pub mod env;
#[cfg(feature = "lab")]
pub mod experiment;
pub mod nn;
#[cfg(feature = "lab")]
pub mod plot;
#[cfg(feature = "lab")]
pub mod rl;
pub mod starts;
#[cfg(feature = "lab")]
pub mod sweep;
pub mod vae;
