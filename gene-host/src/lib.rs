//! # gene-host
//!
//! GENE on a host with `std`: neural-network and VAE training, the online GENE loop that any RL
//! code drives, the RL algorithms and baselines, the three environments and the `gene` CLI.
#![deny(missing_docs)]

pub mod env;
pub mod experiment;
pub mod nn;
pub mod plot;
pub mod rl;
pub mod starts;
pub mod vae;
