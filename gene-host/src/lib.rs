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
#![deny(missing_docs)]

pub mod env;
pub mod experiment;
pub mod nn;
pub mod plot;
pub mod rl;
pub mod starts;
pub mod sweep;
pub mod vae;
