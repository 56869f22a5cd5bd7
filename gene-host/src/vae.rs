//! Training of GENE's VAE (DESIGN step 3, paper Table 3) and its export to `gene_core::Vae`.
//!
//! Encoder `S → H1 → H2 → (μ, log σ²) ∈ R^k × R^k`, decoder `k → H1 → H2 → S`, ReLU hidden
//! layers, linear outputs; inputs are states min–max normalised to `[0, 1]^S` by gene-core's
//! own fit and map (`gene_core::fit_min_max`, `gene_core::normalise_into`), so the exported
//! normaliser is gene-core's to the bit. Per minibatch of `B` normalised states the loss is
//!
//! `L = (1/B) Σ_b [ Σ_d (x̂_bd − x_bd)² + β · ½ Σ_j (μ_bj² + σ_bj² − log σ_bj² − 1) ]`,
//!
//! i.e. squared error summed over the `S` components (a Gaussian decoder of fixed variance)
//! plus `β`·KL(q(z|x) ‖ N(0, I)) summed over the `k` latent dimensions, both averaged over the
//! batch, with `z = μ + exp(½ log σ²)·ε`, `ε ~ N(0, I)` from the caller's RNG.
//!
//! Host trains, core infers: every use of a trained VAE (GENE's generation: encode the
//! buffers, KDE, decode) runs on the `gene_core::Vae` from [`HostVae::to_core`] (or
//! `gene_core::Vae::from_embedded_params` with [`HostVae::core_params`]); the host's forward
//! pass serves training and the after-training report only.

use std::time::{Duration, Instant};

use gene_core::kde::Bandwidth;
use nalgebra::DMatrix;
use rand_core::RngCore;

use crate::nn::{
    Activation, Adam, AdamConfig, Init, Mlp, NnError, Real, Workspace, clip_grad_norm_many, dot,
    fill_standard_normal, shuffle,
};

/// Samples per forward pass when encoding a whole data set (small enough that the activations
/// stay in cache; larger chunks were slower, mostly page faults on fresh buffers).
const EVAL_CHUNK: usize = 512;

/// Everything that can go wrong in VAE training and export.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VaeError {
    /// No states to train on.
    #[error("no states to train on")]
    EmptyDataset,
    /// A state of zero components.
    #[error("states have no components")]
    ZeroDimensional,
    /// State `sample` has `got` components where the first state had `expected`.
    #[error("state {sample} has {got} components, expected {expected}")]
    RaggedStates {
        /// Index of the offending state.
        sample: usize,
        /// Components of the first state.
        expected: usize,
        /// Components of this state.
        got: usize,
    },
    /// State `sample` holds NaN or ±inf in component `component`.
    #[error("state {sample} component {component} is NaN or infinite")]
    NonFiniteState {
        /// Index of the offending state.
        sample: usize,
        /// Its first non-finite component.
        component: usize,
    },
    /// A configuration value out of range.
    #[error("invalid VAE config: {0}")]
    InvalidConfig(&'static str),
    /// A network size differs from what a caller asked for (e.g. the const shape of
    /// [`HostVae::to_core`]).
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    ShapeMismatch {
        /// Which size.
        what: &'static str,
        /// Size asked for.
        expected: usize,
        /// Size of the trained VAE.
        got: usize,
    },
    /// The loss became NaN or infinite at optimiser step `step` (1-based), or training ended
    /// with a non-finite weight or reconstruction error (`step` is then the last step).
    #[error("training diverged (non-finite loss or weights) at step {step}")]
    Diverged {
        /// The step whose loss was non-finite.
        step: usize,
    },
    /// The caller's check ([`HostVae::train_checked`]) asked training to stop before optimiser
    /// step `step` (1-based).
    #[error("training was interrupted before step {step}")]
    Interrupted {
        /// The step that was not taken.
        step: usize,
    },
    /// An error of the underlying networks.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// gene-core rejected the exported parameters.
    #[error("gene-core rejected the exported VAE: {0}")]
    Core(#[from] gene_core::Error),
}

/// Largest Adam step size [`VaeConfig::validate`] accepts.
pub const MAX_LEARNING_RATE: f64 = 1.0;
/// Largest `epochs` [`VaeConfig::validate`] accepts.
pub const MAX_EPOCHS: usize = 1_000;
/// Largest `batch_size` [`VaeConfig::validate`] accepts (a minibatch holds `S·B` floats).
pub const MAX_BATCH_SIZE: usize = 65_536;
/// Largest hidden size [`VaeConfig::validate`] accepts.
pub const MAX_HIDDEN: usize = 4_096;
/// Largest KL weight `β` [`VaeConfig::validate`] accepts.
pub const MAX_KL_WEIGHT: f32 = 1e3;

/// VAE training hyperparameters. There is no seed here: [`HostVae::train`] draws the
/// initial weights, the epoch shuffles and the reparameterisation noise, in that order, from
/// the RNG it is given, which the caller seeds from the run's seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VaeConfig {
    /// Latent dimension `k` (default: 1; DESIGN's high-dimensional Maze Ant uses 5).
    pub latent_dim: usize,
    /// Hidden sizes `H1`, `H2` of encoder and decoder (default: 32, 32, paper).
    pub hidden: [usize; 2],
    /// Adam step size, in (0, [`MAX_LEARNING_RATE`]] (default: 1e-3; the paper's Table 3 says
    /// 1e-4). With 1e-4 and 3 epochs the VAE is under-trained on the few thousand states a GENE
    /// period buffers: in the `gene-host` demo (four refits of 3,000–6,000 states, four seeds)
    /// reconstruction MSE ranged 0.002–0.05 at 1e-4 and was 0.0002–0.0004 at 1e-3 on every refit,
    /// and refused (off-corridor) decoded states fell accordingly. [`VaeConfig::reference`] keeps
    /// 1e-4.
    pub learning_rate: f64,
    /// Passes over the training set, 1..=[`MAX_EPOCHS`] (default: 3, paper Table 3).
    pub epochs: usize,
    /// States per Adam step, 1..=[`MAX_BATCH_SIZE`] (default: 16). Not in the paper. With 3 epochs
    /// the number of steps, `3·⌈N/B⌉`, decides whether the VAE learns anything: at `B = 256` the
    /// encodings of 10,000 maze states stay one to three KDE bandwidths wide (posterior collapse,
    /// as in DESIGN's PyTorch run), at `B = 16` they span fifty to eighty (measured over ten
    /// seeds). `B = 8` reconstructs a little better at twice the training time.
    pub batch_size: usize,
    /// Weight `β` of the KL term, 0..=[`MAX_KL_WEIGHT`] (default: 0.001, the GENE authors' later
    /// code; 1 is the plain ELBO). At 3 epochs it matters little next to the batch size: spreads
    /// measured at `β = 0.01` and `0.0001` (batch 8, ten seeds) were within 15% of those at
    /// `0.001`, while `β = 1` collapses to one or two bandwidths.
    pub kl_weight: f32,
    /// Clip the joint gradient norm of encoder and decoder to this value (default: `None`).
    pub max_grad_norm: Option<f32>,
    /// Weight initialisation of both networks (default: [`Init::Torch`], PyTorch's `nn.Linear`
    /// default, which the reference run used; with He init six of ten seeds failed to learn at
    /// batch 8, against one of ten).
    pub init: Init,
    /// If set, the log-variance head starts with zero weights and this bias, so every state
    /// starts with `σ² = exp(initial_log_var)` (default: `Some(-2.0)`, `σ ≈ 0.37`). With the
    /// `σ ≈ 1` of a plain init the noise swamps the small initial spread of `μ` and, at lr 1e-4,
    /// one seed in ten never learnt to use the latent; with −2 none of ten did.
    pub initial_log_var: Option<f32>,
}

impl Default for VaeConfig {
    fn default() -> Self {
        Self {
            latent_dim: 1,
            hidden: [32, 32],
            learning_rate: 1e-3,
            epochs: 3,
            batch_size: 16,
            kl_weight: 0.001,
            max_grad_norm: None,
            init: Init::Torch,
            initial_log_var: Some(-2.0),
        }
    }
}

impl VaeConfig {
    /// The configuration of DESIGN's reference PyTorch run: the paper's lr 1e-4 and 3 epochs,
    /// batch 256, plain ELBO (`β = 1`), PyTorch's init with nothing else. It collapses; it is
    /// kept for comparison and benches.
    pub fn reference() -> Self {
        Self {
            learning_rate: 1e-4,
            batch_size: 256,
            kl_weight: 1.0,
            initial_log_var: None,
            ..Self::default()
        }
    }

    /// Check every setting against its documented range ([`VaeError::InvalidConfig`] names the
    /// first one out of range). [`HostVae::train`] calls it.
    pub fn validate(&self) -> Result<(), VaeError> {
        if self.latent_dim == 0 {
            return Err(VaeError::InvalidConfig("latent_dim must be ≥ 1"));
        }
        if self.hidden.contains(&0) {
            return Err(VaeError::InvalidConfig("hidden sizes must be ≥ 1"));
        }
        if self.hidden.iter().any(|&h| h > MAX_HIDDEN) {
            return Err(VaeError::InvalidConfig("hidden sizes must be ≤ 4096"));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate <= MAX_LEARNING_RATE) {
            return Err(VaeError::InvalidConfig("learning_rate must be in (0, 1]"));
        }
        if !(1..=MAX_EPOCHS).contains(&self.epochs) {
            return Err(VaeError::InvalidConfig("epochs must be in 1..=1000"));
        }
        if !(1..=MAX_BATCH_SIZE).contains(&self.batch_size) {
            return Err(VaeError::InvalidConfig("batch_size must be in 1..=65536"));
        }
        if !(0.0..=MAX_KL_WEIGHT).contains(&self.kl_weight) {
            return Err(VaeError::InvalidConfig("kl_weight must be in [0, 1e3]"));
        }
        if let Some(lv) = self.initial_log_var
            && !lv.is_finite()
        {
            return Err(VaeError::InvalidConfig("initial_log_var must be finite"));
        }
        if let Some(c) = self.max_grad_norm
            && !(c.is_finite() && c > 0.0)
        {
            return Err(VaeError::InvalidConfig("max_grad_norm must be > 0"));
        }
        Ok(())
    }
}

/// What one training run did, for DESIGN's after-refit report.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// Reconstruction error of the trained VAE on the training set, in normalised units:
    /// `(1/(N·S)) Σ_n Σ_d (decode(μ(x_n))_d − x_nd)²` (mean over samples and components, no
    /// sampling noise).
    pub reconstruction_mse: f32,
    /// Mean KL(q(z|x) ‖ N(0, I)) per training state (summed over latent dimensions).
    pub mean_kl: f32,
    /// `max − min` of `μ` over the training set, per latent dimension.
    pub encoding_spread: Vec<f32>,
    /// Number of training states.
    pub samples: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Adam steps taken.
    pub steps: usize,
    /// Wall time of training and the final evaluation pass (measured only, never used).
    pub train_time: Duration,
}

impl TrainReport {
    /// [`TrainReport::encoding_spread`] in units of the KDE bandwidth `h` the encodings will
    /// be used with: near 1 means the KDE sees one blob (posterior collapse).
    pub fn spread_in_bandwidths(&self, h: Bandwidth) -> Vec<f32> {
        self.encoding_spread.iter().map(|s| s / h.get()).collect()
    }
}

/// A VAE as trained on the host: the normaliser fitted on its training set (component-wise
/// minimum `lo` and range `scale`), the encoder (one MLP `S → H1 → H2 → 2k` whose output rows
/// `0..k` are `μ` and `k..2k` are `log σ²`) and the decoder `k → H1 → H2 → S`.
#[derive(Debug, Clone, PartialEq)]
pub struct HostVae {
    lo: Vec<f32>,
    scale: Vec<f32>,
    encoder: Mlp<f32>,
    decoder: Mlp<f32>,
    latent_dim: usize,
}

/// Check states for emptiness, raggedness and non-finite values; returns `S`.
fn check_states<X: AsRef<[f32]>>(states: &[X]) -> Result<usize, VaeError> {
    let first = states.first().ok_or(VaeError::EmptyDataset)?;
    let dim = first.as_ref().len();
    if dim == 0 {
        return Err(VaeError::ZeroDimensional);
    }
    for (sample, s) in states.iter().enumerate() {
        let s = s.as_ref();
        if s.len() != dim {
            return Err(VaeError::RaggedStates {
                sample,
                expected: dim,
                got: s.len(),
            });
        }
        if let Some(component) = crate::nn::first_non_finite(s) {
            return Err(VaeError::NonFiniteState { sample, component });
        }
    }
    Ok(dim)
}

/// Mean over samples of `½ Σ_j (μ² + σ² − log σ² − 1)` for an encoder output `2k × n`.
fn kl_sum(enc_out: &[f32], k: usize) -> f64 {
    enc_out
        .chunks_exact(2 * k)
        .map(|col| {
            let (mu, lv) = col.split_at(k);
            mu.iter()
                .zip(lv)
                .map(|(&m, &l)| 0.5 * f64::from(m * m + l.exp() - l - 1.0))
                .sum::<f64>()
        })
        .sum()
}

/// The loss and gradients of one minibatch (module docs): buffers reused across steps. Generic
/// over the scalar so that the hand-derived reparameterisation and KL gradients are checked
/// against finite differences in `f64`.
struct MinibatchStep<T> {
    enc_ws: Workspace<T>,
    dec_ws: Workspace<T>,
    z: DMatrix<T>,
    d_enc: DMatrix<T>,
    d_dec: DMatrix<T>,
    mu: Vec<T>,
    sigma: Vec<T>,
}

impl<T: Real> MinibatchStep<T> {
    fn new() -> Self {
        Self {
            enc_ws: Workspace::new(),
            dec_ws: Workspace::new(),
            z: DMatrix::zeros(0, 0),
            d_enc: DMatrix::zeros(0, 0),
            d_dec: DMatrix::zeros(0, 0),
            mu: Vec::new(),
            sigma: Vec::new(),
        }
    }

    /// For normalised states `x` (`S × B`) and noise `eps` (`k·B`, column-major), write
    /// `∂L/∂θ` of encoder and decoder and return `L`. The loss is computed from `∂L/∂x̂`
    /// (`Σ e² = (B/2)² ‖∂L/∂x̂‖²`) by the vectorised dot product; NaN and ∞ propagate.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        encoder: &Mlp<T>,
        decoder: &Mlp<T>,
        x: &DMatrix<T>,
        eps: &[T],
        beta: T,
        enc_grad: &mut [T],
        dec_grad: &mut [T],
    ) -> Result<T, NnError> {
        let (dim, b) = x.shape();
        let k = decoder.input_dim();
        if self.z.ncols() != b {
            self.z = DMatrix::zeros(k, b);
            self.d_enc = DMatrix::zeros(2 * k, b);
            self.d_dec = DMatrix::zeros(dim, b);
            self.mu.resize(k * b, T::zero());
            self.sigma.resize(k * b, T::zero());
        }
        let half: T = nalgebra::convert(0.5);
        let inv_b = T::one() / nalgebra::convert(b as f64);

        // Encode and reparameterise, z = μ + σ ε, summing the KL on the way.
        encoder.forward(x, &mut self.enc_ws)?;
        let enc_out = self.enc_ws.output_slice().unwrap_or_default();
        let mut kl = T::zero();
        for (((col, zc), (mc, sc)), ec) in enc_out
            .chunks_exact(2 * k)
            .zip(self.z.as_mut_slice().chunks_exact_mut(k))
            .zip(
                self.mu
                    .chunks_exact_mut(k)
                    .zip(self.sigma.chunks_exact_mut(k)),
            )
            .zip(eps.chunks_exact(k))
        {
            let (m, lv) = col.split_at(k);
            for i in 0..k {
                let s = (half * lv[i]).exp();
                kl += half * (m[i] * m[i] + s * s - lv[i] - T::one());
                sc[i] = s;
                mc[i] = m[i];
                zc[i] = m[i] + s * ec[i];
            }
        }

        // Decode; ∂L/∂x̂ = (2/B)(x̂ − x).
        decoder.forward(&self.z, &mut self.dec_ws)?;
        let x_hat = self.dec_ws.output_slice().unwrap_or_default();
        let two_inv_b = (T::one() + T::one()) * inv_b;
        for ((d, &xh), &xv) in self
            .d_dec
            .as_mut_slice()
            .iter_mut()
            .zip(x_hat)
            .zip(x.as_slice())
        {
            *d = two_inv_b * (xh - xv);
        }
        let half_b = half / inv_b;
        let sq = dot(self.d_dec.as_slice(), self.d_dec.as_slice()) * half_b * half_b;
        let loss = (sq + beta * kl) * inv_b;
        let dz = decoder.backward_with_input_grad(&mut self.dec_ws, &self.d_dec, dec_grad)?;

        // ∂L/∂μ = ∂L/∂z + (β/B) μ; ∂L/∂log σ² = ∂L/∂z · ε · σ/2 + (β/B) (σ² − 1)/2.
        let scaled_beta = beta * inv_b;
        for (j, col) in self
            .d_enc
            .as_mut_slice()
            .chunks_exact_mut(2 * k)
            .enumerate()
        {
            let (dm, dlv) = col.split_at_mut(k);
            for i in 0..k {
                let at = j * k + i;
                let (g, s) = (dz[at], self.sigma[at]);
                dm[i] = g + scaled_beta * self.mu[at];
                dlv[i] = half * (g * eps[at] * s + scaled_beta * (s * s - T::one()));
            }
        }
        encoder.backward(&mut self.enc_ws, &self.d_enc, enc_grad)?;
        Ok(loss)
    }
}

impl HostVae {
    /// Train a VAE from scratch on `states` (each of the same length `S`; anything that is
    /// `AsRef<[f32]>`: `Vec<f32>`, `[f32; S]`, ...). Errors: [`VaeError::EmptyDataset`],
    /// [`VaeError::ZeroDimensional`], [`VaeError::RaggedStates`],
    /// [`VaeError::NonFiniteState`], [`VaeError::InvalidConfig`], [`VaeError::Diverged`].
    pub fn train<X: AsRef<[f32]>>(
        states: &[X],
        config: &VaeConfig,
        rng: &mut impl RngCore,
    ) -> Result<(Self, TrainReport), VaeError> {
        Self::train_checked(states, config, rng, &mut || true)
    }

    /// [`HostVae::train`], calling `keep_going()` before every optimiser step: when it returns
    /// `false`, training stops with [`VaeError::Interrupted`] (a Python binding checks for
    /// Ctrl-C there). The check never changes a result otherwise: a training it lets run
    /// gives [`HostVae::train`]'s bits.
    pub fn train_checked<X: AsRef<[f32]>>(
        states: &[X],
        config: &VaeConfig,
        rng: &mut impl RngCore,
        keep_going: &mut dyn FnMut() -> bool,
    ) -> Result<(Self, TrainReport), VaeError> {
        config.validate()?;
        let dim = check_states(states)?;
        let started = Instant::now();
        let (k, [h1, h2]) = (config.latent_dim, config.hidden);
        let n = states.len();

        let (mut lo, mut scale) = (vec![0.0f32; dim], vec![0.0f32; dim]);
        gene_core::fit_min_max(states.iter().map(AsRef::as_ref), &mut lo, &mut scale)?;
        // One contiguous, normalised copy: minibatches gather from it without pointer chasing.
        let mut data = vec![0.0f32; dim * n];
        for (s, col) in states.iter().zip(data.chunks_exact_mut(dim)) {
            gene_core::normalise_into(&lo, &scale, s.as_ref(), col);
        }

        let relu2 = [Activation::Relu, Activation::Relu, Activation::Identity];
        let mut encoder = Mlp::<f32>::new(&[dim, h1, h2, 2 * k], &relu2, config.init, rng)?;
        let mut decoder = Mlp::<f32>::new(&[k, h1, h2, dim], &relu2, config.init, rng)?;
        if let Some(lv) = config.initial_log_var {
            // Head layout: 2k rows of H2 weights (rows k..2k are log σ²), then 2k biases.
            let range = encoder.layer_range(2).unwrap_or_default();
            let head = &mut encoder.params_mut()[range];
            let (w, b) = head.split_at_mut(2 * k * h2);
            w[k * h2..].fill(0.0);
            b[k..].fill(lv);
        }
        let adam = AdamConfig {
            learning_rate: config.learning_rate,
            ..AdamConfig::default()
        };
        let mut enc_adam = Adam::new(encoder.num_params(), adam)?;
        let mut dec_adam = Adam::new(decoder.num_params(), adam)?;
        let mut enc_grad = vec![0.0f32; encoder.num_params()];
        let mut dec_grad = vec![0.0f32; decoder.num_params()];
        let mut step = MinibatchStep::new();

        let bsz = config.batch_size.min(n);
        let mut order: Vec<usize> = (0..n).collect();
        let mut x = DMatrix::<f32>::zeros(dim, bsz);
        let mut eps = vec![0.0f32; k * bsz];
        let mut steps = 0usize;

        for _ in 0..config.epochs {
            shuffle(rng, &mut order);
            for batch in order.chunks(bsz) {
                let b = batch.len();
                if x.ncols() != b {
                    // Only the last, shorter batch of an epoch reshapes this.
                    x = DMatrix::zeros(dim, b);
                }
                for (col, &i) in x.as_mut_slice().chunks_exact_mut(dim).zip(batch) {
                    col.copy_from_slice(&data[i * dim..(i + 1) * dim]);
                }
                steps += 1;
                if !keep_going() {
                    return Err(VaeError::Interrupted { step: steps });
                }
                fill_standard_normal(rng, &mut eps[..k * b]);
                let loss = step.run(
                    &encoder,
                    &decoder,
                    &x,
                    &eps[..k * b],
                    config.kl_weight,
                    &mut enc_grad,
                    &mut dec_grad,
                )?;
                if !loss.is_finite() {
                    return Err(VaeError::Diverged { step: steps });
                }
                if let Some(max) = config.max_grad_norm {
                    clip_grad_norm_many(&mut [&mut enc_grad, &mut dec_grad], max)?;
                }
                enc_adam.step(encoder.params_mut(), &enc_grad)?;
                dec_adam.step(decoder.params_mut(), &dec_grad)?;
            }
        }

        // A last step can blow the weights up after a finite loss: export nothing non-finite.
        let finite = |m: &Mlp<f32>| m.params().iter().all(|w| w.is_finite());
        if !(finite(&encoder) && finite(&decoder)) {
            return Err(VaeError::Diverged { step: steps });
        }
        let vae = Self {
            lo,
            scale,
            encoder,
            decoder,
            latent_dim: k,
        };
        let (reconstruction_mse, mean_kl, lo, hi) = vae.evaluate(&data);
        if !(reconstruction_mse.is_finite() && lo.iter().chain(&hi).all(|v| v.is_finite())) {
            return Err(VaeError::Diverged { step: steps });
        }
        let encoding_spread: Vec<f32> = lo.iter().zip(&hi).map(|(l, h)| h - l).collect();
        let report = TrainReport {
            reconstruction_mse,
            mean_kl,
            encoding_spread,
            samples: n,
            epochs: config.epochs,
            steps,
            train_time: started.elapsed(),
        };
        Ok((vae, report))
    }

    /// Reconstruction MSE, mean KL and per-dimension min / max of `μ` over normalised data
    /// (`S` values per state).
    fn evaluate(&self, data: &[f32]) -> (f32, f32, Vec<f32>, Vec<f32>) {
        let (k, dim) = (self.latent_dim, self.state_dim());
        let n = data.len() / dim;
        let (mut enc_ws, mut dec_ws) = (Workspace::new(), Workspace::new());
        let mut lo = vec![f32::INFINITY; k];
        let mut hi = vec![f32::NEG_INFINITY; k];
        let (mut sq, mut kl) = (0.0f64, 0.0f64);
        for chunk in data.chunks(EVAL_CHUNK * dim) {
            let x = DMatrix::from_column_slice(dim, chunk.len() / dim, chunk);
            let mu = self.mean_of(&x, &mut enc_ws, &mut kl);
            for col in mu.as_slice().chunks_exact(k) {
                for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(col) {
                    *l = l.min(v);
                    *h = h.max(v);
                }
            }
            // Both networks are well formed and `mu` has the decoder's input rows.
            if self.decoder.forward(&mu, &mut dec_ws).is_ok() {
                let x_hat = dec_ws.output_slice().unwrap_or_default();
                // Per-state sums in f32 (S terms), accumulated in f64.
                for (a, b) in x_hat.chunks_exact(dim).zip(chunk.chunks_exact(dim)) {
                    let mut col = 0.0f32;
                    for d in 0..dim {
                        let e = a[d] - b[d];
                        col += e * e;
                    }
                    sq += f64::from(col);
                }
            }
        }
        (
            (sq / (n * dim) as f64) as f32,
            (kl / n as f64) as f32,
            lo,
            hi,
        )
    }

    /// `μ` (`k × m`) of normalised inputs; adds the batch's KL sum to `kl`.
    fn mean_of(&self, x: &DMatrix<f32>, ws: &mut Workspace<f32>, kl: &mut f64) -> DMatrix<f32> {
        let k = self.latent_dim;
        let m = x.ncols();
        let mut mu = DMatrix::<f32>::zeros(k, m);
        if self.encoder.forward(x, ws).is_ok() {
            let out = ws.output_slice().unwrap_or_default();
            *kl += kl_sum(out, k);
            for (dst, col) in mu
                .as_mut_slice()
                .chunks_exact_mut(k)
                .zip(out.chunks_exact(2 * k))
            {
                dst.copy_from_slice(&col[..k]);
            }
        }
        mu
    }

    /// State dimension `S`.
    pub fn state_dim(&self) -> usize {
        self.encoder.input_dim()
    }

    /// Latent dimension `k`.
    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// Hidden sizes `[H1, H2]`.
    pub fn hidden(&self) -> [usize; 2] {
        [self.encoder.sizes()[1], self.encoder.sizes()[2]]
    }

    /// Component-wise minimum of the training set: the normaliser's `lo`
    /// (`gene_core::Normaliser::lo`).
    pub fn normaliser_lo(&self) -> &[f32] {
        &self.lo
    }

    /// Component-wise range of the training set, 1 for a component that never varied: the
    /// normaliser's `scale` (`gene_core::Normaliser::scale`).
    pub fn normaliser_scale(&self) -> &[f32] {
        &self.scale
    }

    /// The encoder network (`S → H1 → H2 → 2k`, rows `0..k` of its output are `μ`).
    pub fn encoder(&self) -> &Mlp<f32> {
        &self.encoder
    }

    /// The decoder network (`k → H1 → H2 → S`, output in normalised units).
    pub fn decoder(&self) -> &Mlp<f32> {
        &self.decoder
    }

    /// All network parameters in gene-core's order (`gene_core::Vae::from_params`): encoder
    /// `l1`, `l2`, `mu`, `log_var`, then decoder `l1`, `l2`, `l3`; each layer row-major
    /// weights then bias. Pair with [`HostVae::normaliser_lo`] and [`HostVae::normaliser_scale`]
    /// to build a core VAE of any shape (`gene_core::Vae::from_embedded_params`).
    pub fn core_params(&self) -> Vec<f32> {
        let k = self.latent_dim;
        let h2 = self.encoder.sizes()[2];
        let enc = self.encoder.params();
        let mut out = Vec::with_capacity(enc.len() + self.decoder.num_params());
        // The encoder has exactly three layers by construction.
        let layer = |l: usize| self.encoder.layer_range(l).unwrap_or_default();
        out.extend_from_slice(&enc[layer(0)]);
        out.extend_from_slice(&enc[layer(1)]);
        // The joint head is `2k` rows of `H2` then `2k` biases: rows 0..k are μ, k..2k log σ².
        let head = &enc[layer(2)];
        let (w, b) = head.split_at(2 * k * h2);
        out.extend_from_slice(&w[..k * h2]);
        out.extend_from_slice(&b[..k]);
        out.extend_from_slice(&w[k * h2..]);
        out.extend_from_slice(&b[k..]);
        out.extend_from_slice(self.decoder.params());
        out
    }

    /// The trained VAE embedded exactly (zero padding) in gene-core's inference type for
    /// states of up to `S` components (the GENE loop's compiled shapes). Errors:
    /// [`VaeError::ShapeMismatch`] when the state has more than `S` components or `K`, `H1`,
    /// `H2` differ from the trained shapes, [`VaeError::Core`] if gene-core rejects the
    /// parameters.
    pub fn to_core_embedded<const S: usize, const K: usize, const H1: usize, const H2: usize>(
        &self,
    ) -> Result<gene_core::Vae<S, K, H1, H2>, VaeError> {
        let [h1, h2] = self.hidden();
        for (what, expected, got) in [
            ("latent_dim", K, self.latent_dim),
            ("hidden1", H1, h1),
            ("hidden2", H2, h2),
        ] {
            if expected != got {
                return Err(VaeError::ShapeMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        if self.state_dim() > S {
            return Err(VaeError::ShapeMismatch {
                what: "state_dim (at most)",
                expected: S,
                got: self.state_dim(),
            });
        }
        Ok(gene_core::Vae::from_embedded_params(
            self.state_dim(),
            &self.lo,
            &self.scale,
            &self.core_params(),
        )?)
    }

    /// The trained VAE as gene-core's fixed-shape inference type. Errors:
    /// [`VaeError::ShapeMismatch`] when `S`, `K`, `H1`, `H2` differ from the trained shapes,
    /// [`VaeError::Core`] if gene-core rejects the parameters.
    pub fn to_core<const S: usize, const K: usize, const H1: usize, const H2: usize>(
        &self,
    ) -> Result<gene_core::Vae<S, K, H1, H2>, VaeError> {
        if self.state_dim() != S {
            return Err(VaeError::ShapeMismatch {
                what: "state_dim",
                expected: S,
                got: self.state_dim(),
            });
        }
        self.to_core_embedded()
    }
}

#[cfg(test)]
mod tests {
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::nn::standard_normal;
    use gene_core::rng::unit_f64;

    /// `n` states uniform over a maze-like region of `[0, 1]²`: a U of corridors 0.2 wide
    /// (left, bottom and right walls of the square) with a dead-end spur into the middle.
    fn maze_states(n: usize, rng: &mut Pcg64Mcg) -> Vec<[f32; 2]> {
        let inside = |x: f64, y: f64| {
            !(0.2..=0.8).contains(&x) || y < 0.2 || ((0.4..0.6).contains(&x) && y < 0.6)
        };
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let (x, y) = (unit_f64(rng), unit_f64(rng));
            if inside(x, y) {
                out.push([x as f32, y as f32]);
            }
        }
        out
    }

    /// Fixed-seed states in `R^37` with structure (a few smooth functions of 5 factors).
    fn high_dim_states(n: usize, rng: &mut Pcg64Mcg) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let f: Vec<f64> = (0..5).map(|_| unit_f64(rng)).collect();
                (0..37)
                    .map(|d| {
                        let a = f[d % 5];
                        let b = f[(d + 2) % 5];
                        (3.0 * a + d as f64 * 0.1 * b).sin() as f32 * (1.0 + d as f32)
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn default_config_keeps_encodings_informative_and_reference_collapses() {
        let mut rng = Pcg64Mcg::new(2020);
        let states = maze_states(10_000, &mut rng);
        // Per-component variance: the MSE of predicting the mean (≈ 0.098 on this region).
        let baseline = (0..2)
            .map(|d| {
                let m = states.iter().map(|s| f64::from(s[d])).sum::<f64>() / 1e4;
                states
                    .iter()
                    .map(|s| (f64::from(s[d]) - m).powi(2))
                    .sum::<f64>()
                    / 1e4
            })
            .sum::<f64>()
            / 2.0;
        for seed in [1u64, 2, 3] {
            let train = |cfg: &VaeConfig| {
                let mut rng = Pcg64Mcg::seed_from_u64(seed);
                HostVae::train(&states, cfg, &mut rng).unwrap().1
            };
            let default = train(&VaeConfig::default());
            let reference = train(&VaeConfig::reference());
            println!("seed {seed}\n  default: {default:?}\n  reference: {reference:?}");
            assert_eq!(default.steps, 3 * 10_000usize.div_ceil(16));
            assert_eq!(reference.steps, 3 * 10_000usize.div_ceil(256));
            let (d, r) = (
                default.spread_in_bandwidths(Bandwidth::DEFAULT)[0],
                reference.spread_in_bandwidths(Bandwidth::DEFAULT)[0],
            );
            assert!(d >= 10.0, "seed {seed}: default spread {d} bandwidths");
            assert!(
                r * 4.0 < d,
                "seed {seed}: reference {r} vs default {d} bandwidths"
            );
            // Informative: the default VAE reconstructs far better than the mean predictor;
            // the reference one does not beat it at all.
            let (dm, rm) = (
                f64::from(default.reconstruction_mse),
                f64::from(reference.reconstruction_mse),
            );
            assert!(
                dm < 0.5 * baseline,
                "seed {seed}: default MSE {dm} vs mean {baseline}"
            );
            assert!(
                rm > baseline,
                "seed {seed}: reference MSE {rm} vs mean {baseline}"
            );
        }
    }

    /// `L` of one minibatch with fixed noise, recomputed from scratch (no shared buffers).
    fn minibatch_loss(
        enc: &Mlp<f64>,
        dec: &Mlp<f64>,
        x: &DMatrix<f64>,
        eps: &[f64],
        beta: f64,
    ) -> f64 {
        let k = dec.input_dim();
        let b = x.ncols();
        let mut ws = Workspace::new();
        let out = enc.forward(x, &mut ws).unwrap().clone_owned();
        let mut z = DMatrix::<f64>::zeros(k, b);
        let mut kl = 0.0;
        for j in 0..b {
            for i in 0..k {
                let (m, lv) = (out[(i, j)], out[(k + i, j)]);
                kl += 0.5 * (m * m + lv.exp() - lv - 1.0);
                z[(i, j)] = m + (0.5 * lv).exp() * eps[j * k + i];
            }
        }
        let x_hat = dec.forward(&z, &mut ws).unwrap().clone_owned();
        ((x_hat - x).norm_squared() + beta * kl) / b as f64
    }

    #[test]
    fn minibatch_gradients_match_central_differences() {
        let mut rng = Pcg64Mcg::new(77);
        let (s, k, b) = (3, 2, 5);
        let relu2 = [Activation::Relu, Activation::Relu, Activation::Identity];
        let perturbed = |sizes: &[usize], rng: &mut Pcg64Mcg| {
            let mut m = Mlp::<f64>::new(sizes, &relu2, Init::Torch, rng).unwrap();
            for p in m.params_mut() {
                *p += 0.05 * standard_normal(rng);
            }
            m
        };
        let enc = perturbed(&[s, 6, 5, 2 * k], &mut rng);
        let dec = perturbed(&[k, 5, 6, s], &mut rng);
        let x = DMatrix::from_fn(s, b, |_, _| unit_f64(&mut rng));
        let eps: Vec<f64> = (0..k * b).map(|_| standard_normal(&mut rng)).collect();
        for beta in [1.0, 0.001] {
            let mut step = MinibatchStep::new();
            let mut ge = vec![0.0; enc.num_params()];
            let mut gd = vec![0.0; dec.num_params()];
            let loss = step
                .run(&enc, &dec, &x, &eps, beta, &mut ge, &mut gd)
                .unwrap();
            assert!((loss - minibatch_loss(&enc, &dec, &x, &eps, beta)).abs() < 1e-12);
            let h = 1e-6;
            for (net, grad, is_enc) in [(&enc, &ge, true), (&dec, &gd, false)] {
                for (i, &g) in grad.iter().enumerate() {
                    let at = |delta: f64| {
                        let mut p = net.params().to_vec();
                        p[i] += delta;
                        let m = Mlp::from_params(net.sizes(), net.activations(), p).unwrap();
                        if is_enc {
                            minibatch_loss(&m, &dec, &x, &eps, beta)
                        } else {
                            minibatch_loss(&enc, &m, &x, &eps, beta)
                        }
                    };
                    let fd = (at(h) - at(-h)) / (2.0 * h);
                    assert!(
                        (fd - g).abs() < 1e-6 * (1.0 + fd.abs()),
                        "β {beta}, {} param {i}: fd {fd} vs {g}",
                        if is_enc { "encoder" } else { "decoder" }
                    );
                }
            }
        }
    }

    #[test]
    fn training_is_deterministic_for_a_seed() {
        let mut rng = Pcg64Mcg::new(3);
        let states = maze_states(600, &mut rng);
        let cfg = VaeConfig {
            batch_size: 32,
            ..VaeConfig::default()
        };
        let (a, ra) = HostVae::train(&states, &cfg, &mut Pcg64Mcg::new(9)).unwrap();
        let (b, rb) = HostVae::train(&states, &cfg, &mut Pcg64Mcg::new(9)).unwrap();
        let bits = |v: &HostVae| {
            v.core_params()
                .iter()
                .map(|p| p.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(
            ra.reconstruction_mse.to_bits(),
            rb.reconstruction_mse.to_bits()
        );
        let (c, _) = HostVae::train(&states, &cfg, &mut Pcg64Mcg::new(10)).unwrap();
        assert_ne!(bits(&a), bits(&c));
    }

    #[test]
    fn bad_data_and_configs_are_typed_errors() {
        let rng = &mut Pcg64Mcg::new(0);
        let cfg = VaeConfig::default();
        let empty: [[f32; 2]; 0] = [];
        assert!(matches!(
            HostVae::train(&empty, &cfg, rng),
            Err(VaeError::EmptyDataset)
        ));
        assert!(matches!(
            HostVae::train(&[Vec::<f32>::new()], &cfg, rng),
            Err(VaeError::ZeroDimensional)
        ));
        assert!(matches!(
            HostVae::train(&[vec![0.0, 1.0], vec![0.5]], &cfg, rng),
            Err(VaeError::RaggedStates {
                sample: 1,
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            HostVae::train(&[[0.0, 1.0], [0.5, f32::NAN]], &cfg, rng),
            Err(VaeError::NonFiniteState {
                sample: 1,
                component: 1
            })
        ));
        let data = [[0.0f32, 1.0], [0.5, 0.25]];
        for bad in [
            VaeConfig {
                latent_dim: 0,
                ..cfg
            },
            VaeConfig {
                hidden: [32, 0],
                ..cfg
            },
            VaeConfig {
                learning_rate: f64::NAN,
                ..cfg
            },
            VaeConfig { epochs: 0, ..cfg },
            VaeConfig {
                batch_size: 0,
                ..cfg
            },
            // Issue 15: out of the documented ranges, not accepted and run.
            VaeConfig {
                learning_rate: 1e300,
                ..cfg
            },
            VaeConfig {
                learning_rate: 1.0 + 1e-9,
                ..cfg
            },
            VaeConfig {
                epochs: usize::MAX,
                ..cfg
            },
            VaeConfig {
                epochs: MAX_EPOCHS + 1,
                ..cfg
            },
            VaeConfig {
                batch_size: usize::MAX,
                ..cfg
            },
            VaeConfig {
                batch_size: MAX_BATCH_SIZE + 1,
                ..cfg
            },
            VaeConfig {
                hidden: [MAX_HIDDEN + 1, 32],
                ..cfg
            },
            VaeConfig {
                kl_weight: f32::INFINITY,
                ..cfg
            },
            VaeConfig {
                kl_weight: -1.0,
                ..cfg
            },
            VaeConfig {
                max_grad_norm: Some(0.0),
                ..cfg
            },
        ] {
            assert!(
                matches!(
                    HostVae::train(&data, &bad, rng),
                    Err(VaeError::InvalidConfig(_))
                ),
                "{bad:?}"
            );
        }
        // The largest learning rate accepted blows training up: a typed error, not NaN weights.
        let wild = VaeConfig {
            learning_rate: MAX_LEARNING_RATE,
            epochs: 20,
            batch_size: 1,
            ..cfg
        };
        let many: Vec<[f32; 2]> = (0..50).map(|i| [i as f32, (i * i) as f32]).collect();
        assert!(matches!(
            HostVae::train(&many, &wild, rng),
            Err(VaeError::Diverged { .. })
        ));
        let (vae, _) = HostVae::train(&data, &cfg, rng).unwrap();
        assert!(matches!(
            vae.to_core::<2, 2, 32, 32>(),
            Err(VaeError::ShapeMismatch {
                what: "latent_dim",
                ..
            })
        ));
        assert!(matches!(
            vae.to_core::<3, 1, 32, 32>(),
            Err(VaeError::ShapeMismatch {
                what: "state_dim",
                ..
            })
        ));
        // Inference is gene-core's: it refuses a non-finite state with its typed error.
        let core = vae.to_core::<2, 1, 32, 32>().unwrap();
        assert_eq!(
            core.encode(&[0.0, f32::INFINITY]),
            Err(gene_core::Error::NonFiniteState { index: 1 })
        );
    }

    /// The normaliser a training run fits and exports is gene-core's `Normaliser::fit`.
    #[test]
    fn normaliser_matches_gene_core_bit_for_bit() {
        let mut rng = Pcg64Mcg::new(4);
        let cfg = VaeConfig {
            epochs: 1,
            batch_size: 300,
            ..VaeConfig::default()
        };
        let states = maze_states(300, &mut rng);
        let (vae, _) = HostVae::train(&states, &cfg, &mut rng).unwrap();
        let fitted = gene_core::Normaliser::<2>::fit(states.iter()).unwrap();
        assert_eq!(vae.to_core::<2, 1, 32, 32>().unwrap().normaliser, fitted);
        assert_eq!(
            (vae.normaliser_lo(), vae.normaliser_scale()),
            (&fitted.lo[..], &fitted.scale[..])
        );
        let hd: Vec<[f32; 37]> = high_dim_states(300, &mut rng)
            .iter()
            .map(|s| core::array::from_fn(|d| if d == 7 { 3.0 } else { s[d] }))
            .collect();
        let (vae, _) = HostVae::train(&hd, &cfg, &mut rng).unwrap();
        let host = vae.to_core::<37, 1, 32, 32>().unwrap().normaliser;
        assert_eq!(host, gene_core::Normaliser::<37>::fit(hd.iter()).unwrap());
        assert_eq!(host.scale[7], 1.0); // constant component
    }

    /// The training network's own forward pass over `states`, in the chunks the report's
    /// evaluation uses: `μ` (`k × N`) and the decoded `decoder(μ)` (`S × N`, normalised units).
    fn training_forward<X: AsRef<[f32]>>(
        vae: &HostVae,
        states: &[X],
    ) -> (DMatrix<f32>, DMatrix<f32>) {
        let (dim, k, n) = (vae.state_dim(), vae.latent_dim(), states.len());
        let (mut mu, mut decoded) = (DMatrix::zeros(k, n), DMatrix::zeros(dim, n));
        let mut ws = Workspace::new();
        for (c, chunk) in states.chunks(EVAL_CHUNK).enumerate() {
            let mut x = DMatrix::<f32>::zeros(dim, chunk.len());
            for (col, s) in x.as_mut_slice().chunks_exact_mut(dim).zip(chunk) {
                let (lo, scale) = (vae.normaliser_lo(), vae.normaliser_scale());
                gene_core::normalise_into(lo, scale, s.as_ref(), col);
            }
            let out = vae
                .encoder()
                .forward(&x, &mut ws)
                .unwrap()
                .rows(0, k)
                .clone_owned();
            let x_hat = vae.decoder().forward(&out, &mut ws).unwrap().clone_owned();
            mu.columns_mut(c * EVAL_CHUNK, chunk.len()).copy_from(&out);
            decoded
                .columns_mut(c * EVAL_CHUNK, chunk.len())
                .copy_from(&x_hat);
        }
        (mu, decoded)
    }

    /// gene-core inference on the exported weights agrees with the network the host trained.
    fn check_parity<const S: usize, const K: usize>(states: &[[f32; S]], rng: &mut Pcg64Mcg) {
        let cfg = VaeConfig {
            latent_dim: K,
            epochs: 1,
            batch_size: 32,
            ..VaeConfig::default()
        };
        let (vae, _) = HostVae::train(states, &cfg, rng).unwrap();
        let core = vae.to_core::<S, K, 32, 32>().unwrap();
        let params = vae.core_params();
        let mut n = 0;
        core.for_each_param(&mut |p| {
            assert_eq!(p, params[n]);
            n += 1;
        });
        assert_eq!(n, gene_core::Vae::<S, K, 32, 32>::PARAMS);
        let (mu, decoded) = training_forward(&vae, states);
        let (lo, scale) = (vae.normaliser_lo(), vae.normaliser_scale());
        let (mut worst_encode, mut worst_decode) = (0.0f32, 0.0f32);
        for (j, s) in states.iter().enumerate() {
            let e = core.encode(s).unwrap();
            for i in 0..K {
                worst_encode = worst_encode.max((e[i] - mu[(i, j)]).abs());
            }
            // Decode the same encoding on both sides; compare in normalised units.
            let z: [f32; K] = core::array::from_fn(|i| mu[(i, j)]);
            for (i, &v) in core.decode(&z).iter().enumerate() {
                let (a, b) = ((v - lo[i]) / scale[i], decoded[(i, j)]);
                worst_decode = worst_decode.max((a - b).abs());
            }
        }
        println!("S = {S}, k = {K}: max |Δμ| {worst_encode:e}, max |Δx̂| {worst_decode:e}");
        assert!(worst_encode < 1e-5, "encode differs by {worst_encode}");
        assert!(worst_decode < 1e-5, "decode differs by {worst_decode}");
    }

    #[test]
    fn host_and_core_inference_agree_on_trained_weights() {
        let mut rng = Pcg64Mcg::new(12);
        let maze = maze_states(500, &mut rng);
        check_parity::<2, 1>(&maze, &mut rng);
        let hd: Vec<[f32; 37]> = high_dim_states(500, &mut rng)
            .iter()
            .map(|s| core::array::from_fn(|d| s[d]))
            .collect();
        check_parity::<37, 5>(&hd, &mut rng);
    }

    #[test]
    fn report_counts_and_spread_are_consistent() {
        let mut rng = Pcg64Mcg::new(8);
        let states = maze_states(1000, &mut rng);
        let cfg = VaeConfig {
            latent_dim: 2,
            epochs: 2,
            batch_size: 100,
            ..VaeConfig::default()
        };
        let (vae, report) = HostVae::train(&states, &cfg, &mut rng).unwrap();
        assert_eq!((report.samples, report.epochs, report.steps), (1000, 2, 20));
        let (mu, _) = training_forward(&vae, &states);
        let core = vae.to_core::<2, 2, 32, 32>().unwrap();
        let encodings: Vec<[f32; 2]> = states.iter().map(|s| core.encode(s).unwrap()).collect();
        let h = Bandwidth::new(0.2).unwrap();
        for d in 0..2 {
            let row = mu.row(d);
            let spread = row.max() - row.min();
            assert_eq!(report.encoding_spread[d], spread);
            // gene-core's encodings, which the KDE sees, span the same within the parity bound.
            let (lo, hi) = encodings
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, u), e| {
                    (l.min(e[d]), u.max(e[d]))
                });
            assert!((hi - lo - spread).abs() < 2e-5, "{} vs {spread}", hi - lo);
            // In the bandwidth given, not a fixed one.
            assert_eq!(report.spread_in_bandwidths(h)[d], spread / 0.2);
            assert_eq!(
                report.spread_in_bandwidths(Bandwidth::DEFAULT)[d],
                spread / 0.05
            );
        }
        assert!(report.reconstruction_mse.is_finite() && report.mean_kl >= 0.0);
    }
}
