//! # gene-core
//!
//! The allocation-free start-state generator of GENE (Jiang & Lu, *Generative Exploration and
//! Exploitation*, AAAI 2020). `#![no_std]`, no `alloc`: every buffer is a const-generic array
//! or storage the caller passes in.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod buffer;
pub mod error;
pub mod generator;
pub mod kde;
pub mod model;
pub mod nn;
pub mod rng;
pub mod sampling;
pub mod vae;

pub use buffer::{FailedStates, Pushed, StateBuffer, SuccessfulStates};
pub use error::{Error, Result};
pub use generator::{GenerationReport, GeneratorConfig, Mode, Output, StartStateGenerator};
pub use kde::{Bandwidth, Encoded, Kde};
pub use model::Model;
pub use nn::{Activation, Dense, Mlp};
pub use vae::{Encoder, Normaliser, Vae};
