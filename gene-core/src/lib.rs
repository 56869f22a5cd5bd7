//! # gene-core
//!
//! The allocation-free start-state generator of GENE (Jiang & Lu, *Generative Exploration and
//! Exploitation*, AAAI 2020). `#![no_std]`, no `alloc`: every buffer is a const-generic array
//! or storage the caller passes in, so the whole generator can live in a `static` on a
//! microcontroller. Randomness comes from any `rand_core` generator passed in; the same seed,
//! inputs and weights give bit-identical outputs on every target (float math goes through
//! `libm`).
//!
//! | module | DESIGN step | what |
//! |---|---|---|
//! | [`buffer`] | 1 | `B0`/`B1` with static capacity, reservoir sampling once full |
//! | [`vae`], [`nn`] | 2–4 | normaliser, dense layers, the VAE encoder (μ, log σ²) and decoder |
//! | [`kde`] | 5 | Gaussian KDE, `k = 1..=8`, exact to `1e-6 · max f` |
//! | [`sampling`] | 6–7 | candidates in the widened box, rejection sampling on `|f0 − f1|` |
//! | [`generator`] | 1–8 | [`StartStateGenerator`]: buffers in, `T` start states out; [`Densities`] and [`Mode::score`] |
//! | [`model`] | – | the versioned postcard model format |
//! | [`shape`] | – | the compiled shapes for run-time state sizes, and [`shape::dispatch`] to them |
//!
//! ```
//! use gene_core::{GeneratorConfig, Normaliser, StartStateGenerator, Vae};
//! use rand_core::SeedableRng;
//!
//! // S = 2 state components, k = 1, 4,096 states per buffer, |Z| ≤ 2,000, 4,096 grid nodes.
//! let mut generator = Box::new(StartStateGenerator::<2, 1, 4096, 2000, 4096>::new());
//! let mut rng = rand_pcg::Pcg32::seed_from_u64(7);
//! for episode in 0..20 {
//!     for step in 0..50 {
//!         let state = [step as f32 / 50.0, episode as f32 / 20.0];
//!         generator.push(&state, episode == 19, &mut rng)?;
//!     }
//! }
//! // Weights come from gene-host's trainer (or a model blob); a fixed formula here.
//! let params: Vec<f32> = (0..Vae::<2, 1, 32, 32>::PARAMS).map(|i| (i as f32 * 0.7).sin() * 0.3).collect();
//! let vae = Vae::<2, 1, 32, 32>::from_params(generator.fit_normaliser()?, &params)?;
//! let mut starts = [[0.0f32; 2]; 200];
//! let report = generator.generate(&vae, &GeneratorConfig::default(), 200, &mut starts, &mut rng)?;
//! assert_eq!((report.failed, report.successful), (950, 50));
//! generator.clear();
//! # Ok::<(), gene_core::Error>(())
//! ```
//!
//! # Bad input
//! Nothing here panics on bad input. Each bad input gets one typed [`Error`] and leaves the
//! object that refused it as it was:
//!
//! | bad input | result | test |
//! |---|---|---|
//! | NaN/inf state pushed | [`Error::NonFiniteState`] (index of the component); buffer unchanged, not counted | `buffer::tests::non_finite_state_is_refused_and_changes_nothing` |
//! | state slice of the wrong length | [`Error::DimensionMismatch`] | same |
//! | both buffers empty at generation | [`Error::EmptyBuffers`] | `generator::tests::bad_inputs_get_typed_errors_and_change_nothing` |
//! | all encodings equal | not an error: the candidate box is `6h` wide around the point and the density is one kernel | `kde::tests::equal_encodings_give_one_kernel`, generator test above |
//! | `T` larger than the output storage, or `|Z|` larger than `Z` | [`Error::InsufficientStorage`] | generator test above |
//! | `T = 0`, bandwidth ≤ 0 or NaN, `ε < 0` | [`Error::InvalidParameter`] | generator and `kde::tests::bad_inputs_get_typed_errors` |
//! | rejection sampling out of draws | [`Error::TooManyRejections`] | `sampling::tests::bounded_tries_end_in_typed_error`, generator test above |
//! | non-finite weights or wrong parameter count | [`Error::NonFiniteState`], [`Error::DimensionMismatch`] | `vae::tests::vae_from_params_checks_length_and_values` |
//! | model blob: not a model, other version | [`Error::BadMagic`], [`Error::UnsupportedVersion`] | `model::tests::every_corrupted_byte_is_refused` |
//! | model blob: truncated | [`Error::TruncatedModel`] | `model::tests::every_truncation_is_refused` |
//! | model blob: corrupted | [`Error::ChecksumMismatch`] (or the header error it hits first) | `model::tests::every_corrupted_byte_is_refused` |
//! | model blob: other S, k or hidden sizes | [`Error::ModelShapeMismatch`] | `model::tests::other_shapes_are_refused` |
//! | output buffer too small for a blob | [`Error::BufferTooSmall`] | `model::tests::small_output_buffer_is_an_error` |
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod buffer;
#[cfg(all(target_arch = "x86_64", not(miri)))]
mod cpu;
pub mod error;
pub mod generator;
pub mod kde;
pub mod model;
pub mod nn;
pub mod rng;
pub mod sampling;
pub mod shape;
pub mod tanh;
pub mod vae;
mod vexp;

pub use buffer::{FailedStates, Pushed, StateBuffer, SuccessfulStates};
pub use error::{Error, Result};
pub use generator::{
    DEFAULT_CANDIDATES_PER_STATE, Densities, GenerationReport, GeneratorConfig,
    INTERRUPT_CHECK_EVERY, Mode, Output, Stage, StartStateGenerator, Workspace, WorkspaceLens,
    candidate_count, generate, generate_interruptible, generate_observed, score_scale,
};
pub use kde::{Bandwidth, Encoded, Kde};
pub use model::Model;
pub use nn::{Activation, Dense, Mlp};
pub use sampling::CandidateBox;
pub use vae::{Encoder, Normaliser, Vae, fit_min_max, normalise_into};
