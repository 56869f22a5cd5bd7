//! The start-state generator (DESIGN steps 1–8 on trained weights): failed and successful
//! state buffers in, `T` start states out, into storage the caller provides.
//!
//! Every refit the caller (gene-host's trainer, or firmware that received a model) passes the
//! VAE; [`StartStateGenerator::generate`] encodes every buffered state (`e = μ(s)`), fits one KDE
//! per buffer, draws `|Z|` candidates in the encodings' box widened by `3h`, scores them by
//! `f = |f0 − f1|` (GENE; `f1 ≡ 0` while `B1` is empty, `f0 ≡ 0` while `B0` is) or `f = f0`
//! (GENE_e), keeps `T` by rejection sampling and decodes them. The buffers are left as they
//! are, so the caller decides when to [`clear`](StartStateGenerator::clear) them (DESIGN: after
//! every refit).

use rand_core::RngCore;

use crate::buffer::{Pushed, StateBuffer};
use crate::error::{Error, Result};
use crate::kde::{Bandwidth, Encoded, Kde};
use crate::sampling::{draw_candidates, rejection_sample};
use crate::vae::{Normaliser, Vae};

/// Which score rejection sampling keeps low.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Mode {
    /// GENE: `f = |f0 − f1|`.
    #[default]
    Gene = 0,
    /// GENE_e (the paper's ablation): `f = f0`, novelty only.
    GeneE = 1,
}

/// What a generated start state is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Output {
    /// The decoder's output for each accepted encoding (the paper).
    #[default]
    Decoded = 0,
    /// The buffered real state whose encoding is nearest each accepted encoding (closest to the
    /// authors' later code): always a state the environment produced, so always valid.
    NearestBuffered = 1,
}

/// Settings of one generation. Defaults are the paper's (Table 3) or DESIGN's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorConfig {
    /// KDE bandwidth `h`, in encoding units (default 0.05).
    pub bandwidth: Bandwidth,
    /// Envelope slack `ε` of rejection sampling, `M = (1 + ε)·max f` (default 0.1).
    pub epsilon: f32,
    /// Number of candidates `|Z|`; 0 means `10·T` (default 0).
    pub candidates: usize,
    /// Draw budget of rejection sampling per requested state (default 1,000).
    pub max_tries_per_state: usize,
    /// GENE or GENE_e (default GENE).
    pub mode: Mode,
    /// Decoded states or nearest buffered states (default decoded).
    pub output: Output,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            bandwidth: Bandwidth::DEFAULT,
            epsilon: 0.1,
            candidates: 0,
            max_tries_per_state: 1000,
            mode: Mode::Gene,
            output: Output::Decoded,
        }
    }
}

/// What one generation saw and did, for the per-refit report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerationReport<const K: usize> {
    /// `|B0|`, states of failed episodes held.
    pub failed: usize,
    /// `|B1|`, states of successful episodes held.
    pub successful: usize,
    /// `|Z|`.
    pub candidates: usize,
    /// Rejection-sampling draws made.
    pub tries: usize,
    /// `max f` over the candidates.
    pub max_score: f64,
    /// Component-wise minimum of all encodings.
    pub encoding_lo: [f32; K],
    /// Component-wise maximum of all encodings.
    pub encoding_hi: [f32; K],
    /// Largest per-axis extent of the encodings, in bandwidths: near 1 means the KDE sees one
    /// blob (posterior collapse).
    pub spread_in_bandwidths: f32,
    /// How many generated states came from `B1` (nearest-buffered mode only).
    pub from_successful: usize,
}

/// Buffers, KDE and candidate storage for states of `S` components, encodings of `K`
/// dimensions, `N` states per buffer, `Z` candidates and `G` grid nodes per KDE (used when
/// `K = 1`; 0 disables the grid). All storage is inline: place a large one in a `static` (via
/// the `const fn new`) or, with the `alloc` feature, on the heap with `new_boxed`.
pub struct StartStateGenerator<
    const S: usize,
    const K: usize,
    const N: usize,
    const Z: usize,
    const G: usize,
> {
    failed: StateBuffer<S, N>,
    successful: StateBuffer<S, N>,
    enc0: [Encoded<K>; N],
    enc1: [Encoded<K>; N],
    grid0: [f64; G],
    grid1: [f64; G],
    candidates: [[f32; K]; Z],
    scores: [f32; Z],
}

impl<const S: usize, const K: usize, const N: usize, const Z: usize, const G: usize> Default
    for StartStateGenerator<S, K, N, Z, G>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize, const K: usize, const N: usize, const Z: usize, const G: usize>
    StartStateGenerator<S, K, N, Z, G>
{
    /// An empty generator.
    pub const fn new() -> Self {
        const { assert!(Z > 0, "a generator needs room for at least one candidate") };
        Self {
            failed: StateBuffer::new(),
            successful: StateBuffer::new(),
            enc0: [Encoded {
                z: [0.0; K],
                source: 0,
            }; N],
            enc1: [Encoded {
                z: [0.0; K],
                source: 0,
            }; N],
            grid0: [0.0; G],
            grid1: [0.0; G],
            candidates: [[0.0; K]; Z],
            scores: [0.0; Z],
        }
    }

    /// An empty generator on the heap, built in place (a large one would overflow the stack).
    #[cfg(feature = "alloc")]
    pub fn new_boxed() -> alloc::boxed::Box<Self> {
        use alloc::alloc::{Layout, alloc_zeroed, handle_alloc_error};
        let layout = Layout::new::<Self>();
        if layout.size() == 0 {
            return alloc::boxed::Box::new(Self::new());
        }
        // SAFETY: the layout is non-zero-sized. Every field is an array of `f32`, `f64`, `u32`
        // or a `StateBuffer` (arrays of `f32`, a `usize` and a `u64`), for which all-zero bytes
        // are a valid value: zeroed memory is exactly `Self::new()` (empty buffers, zero
        // storage). The pointer comes from the global allocator with `Self`'s layout, as
        // `Box::from_raw` requires.
        unsafe {
            let p = alloc_zeroed(layout).cast::<Self>();
            if p.is_null() {
                handle_alloc_error(layout);
            }
            alloc::boxed::Box::from_raw(p)
        }
    }

    /// `B0`, the states of failed episodes.
    pub fn failed(&self) -> &StateBuffer<S, N> {
        &self.failed
    }

    /// `B1`, the states of successful episodes.
    pub fn successful(&self) -> &StateBuffer<S, N> {
        &self.successful
    }

    /// Offer a state of an episode that ended with `success` (DESIGN step 1). A NaN/inf state is
    /// an [`Error::NonFiniteState`] and changes nothing.
    pub fn push<R: RngCore + ?Sized>(
        &mut self,
        state: &[f32; S],
        success: bool,
        rng: &mut R,
    ) -> Result<Pushed> {
        self.buffer_mut(success).push(state, rng)
    }

    /// Offer every state of one episode; all are checked first, so a bad one changes nothing.
    pub fn push_episode<R: RngCore + ?Sized>(
        &mut self,
        states: &[[f32; S]],
        success: bool,
        rng: &mut R,
    ) -> Result<()> {
        self.buffer_mut(success).push_all(states, rng)
    }

    fn buffer_mut(&mut self, success: bool) -> &mut StateBuffer<S, N> {
        if success {
            &mut self.successful
        } else {
            &mut self.failed
        }
    }

    /// Empty both buffers (DESIGN: after every refit).
    pub fn clear(&mut self) {
        self.failed.clear();
        self.successful.clear();
    }

    /// The normaliser fitted on `B0 ∪ B1` (DESIGN step 2), for the trainer.
    /// [`Error::EmptyBuffers`] when both are empty.
    pub fn fit_normaliser(&self) -> Result<Normaliser<S>> {
        Normaliser::fit(
            self.failed
                .as_slice()
                .iter()
                .chain(self.successful.as_slice()),
        )
    }

    /// Generate `t` start states into `out[..t]` from the buffered states and `vae`: see
    /// [`generate`] for the errors. The buffers are unchanged.
    pub fn generate<const H1: usize, const H2: usize, R: RngCore + ?Sized>(
        &mut self,
        vae: &Vae<S, K, H1, H2>,
        config: &GeneratorConfig,
        t: usize,
        out: &mut [[f32; S]],
        rng: &mut R,
    ) -> Result<GenerationReport<K>> {
        let workspace = Workspace {
            failed_encodings: &mut self.enc0,
            successful_encodings: &mut self.enc1,
            failed_grid: &mut self.grid0,
            successful_grid: &mut self.grid1,
            candidates: &mut self.candidates,
            scores: &mut self.scores,
        };
        generate(
            vae,
            self.failed.as_slice(),
            self.successful.as_slice(),
            workspace,
            config,
            t,
            out,
            rng,
        )
    }
}

/// Storage one generation works in, borrowed from its owner: [`StartStateGenerator`] lends its
/// arrays; a host with runtime-sized buffers lends `Vec`s.
#[derive(Debug)]
pub struct Workspace<'a, const K: usize> {
    /// Encodings of `B0`: at least `|B0|` long.
    pub failed_encodings: &'a mut [Encoded<K>],
    /// Encodings of `B1`: at least `|B1|` long.
    pub successful_encodings: &'a mut [Encoded<K>],
    /// Interpolation grid of `f0` (used when `K = 1`; may be empty).
    pub failed_grid: &'a mut [f64],
    /// Interpolation grid of `f1` (used when `K = 1`; may be empty).
    pub successful_grid: &'a mut [f64],
    /// Candidates: at least `|Z|` long.
    pub candidates: &'a mut [[f32; K]],
    /// Scores of the candidates: at least `|Z|` long.
    pub scores: &'a mut [f32],
}

/// DESIGN steps 4–8: encode `failed` (`B0`) and `successful` (`B1`) with `vae`, fit `f0` and
/// `f1`, draw `|Z|` candidates, keep `t` by rejection sampling and write their decoded (or
/// nearest buffered) states to `out[..t]`.
///
/// Errors (`out` may be partly written; nothing else the caller owns changes):
/// [`Error::InvalidParameter`] for `t = 0` or a bad setting;
/// [`Error::InsufficientStorage`] when `t > out.len()` or the workspace is too small
/// (`|Z|` candidates, one encoding per buffered state);
/// [`Error::EmptyBuffers`] when both buffers are empty;
/// [`Error::NonFiniteState`] for a non-finite state, or one the VAE maps to a non-finite
/// encoding;
/// [`Error::TooManyRejections`] when the draw budget runs out.
#[allow(clippy::too_many_arguments)]
pub fn generate<
    const S: usize,
    const K: usize,
    const H1: usize,
    const H2: usize,
    R: RngCore + ?Sized,
>(
    vae: &Vae<S, K, H1, H2>,
    failed: &[[f32; S]],
    successful: &[[f32; S]],
    workspace: Workspace<'_, K>,
    config: &GeneratorConfig,
    t: usize,
    out: &mut [[f32; S]],
    rng: &mut R,
) -> Result<GenerationReport<K>> {
    generate_observed(
        vae,
        failed,
        successful,
        workspace,
        config,
        t,
        out,
        rng,
        &mut |_| {},
    )
}

/// A point [`generate_observed`] reports as it passes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Every buffered state is encoded.
    Encoded,
    /// Both KDEs are fitted.
    KdeFitted,
    /// Every candidate is drawn and scored.
    Scored,
    /// `T` encodings are accepted and decoded.
    Sampled,
}

/// [`generate`], calling `on_stage` at each [`Stage`] (a host times stages with it; it cannot
/// change the result).
#[allow(clippy::too_many_arguments)]
pub fn generate_observed<
    const S: usize,
    const K: usize,
    const H1: usize,
    const H2: usize,
    R: RngCore + ?Sized,
>(
    vae: &Vae<S, K, H1, H2>,
    failed: &[[f32; S]],
    successful: &[[f32; S]],
    workspace: Workspace<'_, K>,
    config: &GeneratorConfig,
    t: usize,
    out: &mut [[f32; S]],
    rng: &mut R,
    on_stage: &mut dyn FnMut(Stage),
) -> Result<GenerationReport<K>> {
    if t == 0 {
        return Err(Error::InvalidParameter("T must be > 0"));
    }
    if t > out.len() {
        return Err(Error::InsufficientStorage {
            requested: t,
            capacity: out.len(),
        });
    }
    let nz = if config.candidates == 0 {
        t.saturating_mul(10)
    } else {
        config.candidates
    };
    let room = workspace.candidates.len().min(workspace.scores.len());
    if nz > room {
        return Err(Error::InsufficientStorage {
            requested: nz,
            capacity: room,
        });
    }
    if !(config.epsilon.is_finite() && config.epsilon >= 0.0) {
        return Err(Error::InvalidParameter("epsilon must be finite and >= 0"));
    }
    let (n0, n1) = (failed.len(), successful.len());
    if n0 + n1 == 0 {
        return Err(Error::EmptyBuffers);
    }
    for (n, room) in [
        (n0, workspace.failed_encodings.len()),
        (n1, workspace.successful_encodings.len()),
    ] {
        if n > room {
            return Err(Error::InsufficientStorage {
                requested: n,
                capacity: room,
            });
        }
    }
    let h = config.bandwidth;
    let Workspace {
        failed_encodings,
        successful_encodings,
        failed_grid,
        successful_grid,
        candidates,
        scores,
    } = workspace;
    encode_all(vae, failed, &mut failed_encodings[..n0])?;
    encode_all(vae, successful, &mut successful_encodings[..n1])?;
    on_stage(Stage::Encoded);
    let kde0 = fit_optional(&mut failed_encodings[..n0], failed_grid, h)?;
    let kde1 = fit_optional(&mut successful_encodings[..n1], successful_grid, h)?;
    on_stage(Stage::KdeFitted);
    let mut lo = [f32::INFINITY; K];
    let mut hi = [f32::NEG_INFINITY; K];
    for kde in kde0.iter().chain(kde1.iter()) {
        let (l, u) = kde.bounds();
        for d in 0..K {
            lo[d] = lo[d].min(l[d]);
            hi[d] = hi[d].max(u[d]);
        }
    }
    let candidates = &mut candidates[..nz];
    draw_candidates(&lo, &hi, 3.0 * h.get(), candidates, rng);
    let scores = &mut scores[..nz];
    let mut max_score = 0.0f64;
    for (z, s) in candidates.iter().zip(scores.iter_mut()) {
        let f0 = kde0.as_ref().map_or(0.0, |k| k.density(z));
        let f = match config.mode {
            Mode::Gene => (f0 - kde1.as_ref().map_or(0.0, |k| k.density(z))).abs(),
            Mode::GeneE => f0,
        };
        max_score = max_score.max(f);
        *s = f as f32;
    }
    on_stage(Stage::Scored);

    let mut written = 0;
    let mut from_successful = 0;
    let stats = rejection_sample(
        scores,
        config.epsilon,
        t,
        t.saturating_mul(config.max_tries_per_state),
        rng,
        |i| {
            let z = &candidates[i];
            out[written] = match config.output {
                Output::Decoded => vae.decode(z),
                Output::NearestBuffered => {
                    let a = kde0.as_ref().map(|k| k.nearest(z));
                    let b = kde1.as_ref().map(|k| k.nearest(z));
                    match (a, b) {
                        (Some((e0, d0)), Some((e1, d1))) => {
                            if d0 <= d1 {
                                failed[e0.source as usize]
                            } else {
                                from_successful += 1;
                                successful[e1.source as usize]
                            }
                        }
                        (Some((e0, _)), None) => failed[e0.source as usize],
                        (None, Some((e1, _))) => {
                            from_successful += 1;
                            successful[e1.source as usize]
                        }
                        // Both buffers empty was refused above; decode for completeness.
                        (None, None) => vae.decode(z),
                    }
                }
            };
            written += 1;
        },
    )?;
    on_stage(Stage::Sampled);

    let spread = (0..K)
        .map(|d| (hi[d] - lo[d]) / h.get())
        .fold(0.0f32, f32::max);
    Ok(GenerationReport {
        failed: n0,
        successful: n1,
        candidates: nz,
        tries: stats.tries,
        max_score,
        encoding_lo: lo,
        encoding_hi: hi,
        spread_in_bandwidths: spread,
        from_successful,
    })
}

fn encode_all<const S: usize, const K: usize, const H1: usize, const H2: usize>(
    vae: &Vae<S, K, H1, H2>,
    states: &[[f32; S]],
    out: &mut [Encoded<K>],
) -> Result<()> {
    for (i, (s, e)) in states.iter().zip(out.iter_mut()).enumerate() {
        let z = vae.encode(s)?;
        crate::error::check_finite(&z)?;
        *e = Encoded {
            z,
            source: i as u32,
        };
    }
    Ok(())
}

fn fit_optional<'a, const K: usize>(
    points: &'a mut [Encoded<K>],
    grid: &'a mut [f64],
    h: Bandwidth,
) -> Result<Option<Kde<'a, K>>> {
    if points.is_empty() {
        Ok(None)
    } else {
        Kde::fit(points, grid, h).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Dense;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64;

    /// An exact identity VAE for `S = K = 1` (normaliser aside): `relu(x) − relu(−x) = x`.
    pub(crate) fn identity_vae(normaliser: Normaliser<1>) -> Vae<1, 1, 2, 2> {
        let mut v = Vae::<1, 1, 2, 2>::zeros();
        let split = Dense::from_rows(&[[1.0], [-1.0]], &[0.0, 0.0]);
        let pass = Dense::from_rows(&[[1.0, 0.0], [0.0, 1.0]], &[0.0, 0.0]);
        let join = Dense::from_rows(&[[1.0, -1.0]], &[0.0]);
        v.encoder.l1 = split.clone();
        v.encoder.l2 = pass.clone();
        v.encoder.mu = join.clone();
        v.decoder.l1 = split;
        v.decoder.l2 = pass;
        v.decoder.l3 = join;
        v.normaliser = normaliser;
        v
    }

    type Gen = StartStateGenerator<1, 1, 4096, 4000, 4096>;

    fn filled(
        seed: u64,
        failed: impl Fn(f32) -> f32,
        successful: Option<fn(f32) -> f32>,
    ) -> Box<Gen> {
        let mut g = Box::new(Gen::new());
        let mut rng = Pcg64::seed_from_u64(seed);
        for i in 0..3000 {
            let u = (i as f32 + 0.5) / 3000.0;
            g.push(&[failed(u)], false, &mut rng).unwrap();
            if let Some(s) = successful {
                g.push(&[s(u)], true, &mut rng).unwrap();
            }
        }
        g
    }

    /// B1 empty: f = f0, so generated states fall where B0 is sparse.
    #[test]
    fn with_no_successes_states_go_where_failures_are_rare() {
        // B0: dense on [0, 0.5], sparse (1 in 10) on [0.5, 1].
        let mut g = filled(
            1,
            |u| {
                if u < 0.9 {
                    u / 0.9 * 0.5
                } else {
                    0.5 + (u - 0.9) * 5.0
                }
            },
            None,
        );
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let mut out = [[0.0f32; 1]; 400];
        let mut rng = Pcg64::seed_from_u64(2);
        let r = g
            .generate(&vae, &GeneratorConfig::default(), 400, &mut out, &mut rng)
            .unwrap();
        assert_eq!((r.failed, r.successful, r.candidates), (3000, 0, 4000));
        let sparse = out.iter().filter(|s| s[0] > 0.5).count() as f64 / 400.0;
        // The sparse half is half the data range; density-blind sampling would put ~40% of the
        // box there. Low-density preference must push well beyond that.
        assert!(
            sparse > 0.6,
            "only {sparse} of generated states in the sparse region"
        );
    }

    /// B0 and B1 both present: generated states avoid where one dominates and favour balance.
    #[test]
    fn with_successes_states_go_where_f0_and_f1_balance() {
        // B0 uniform on [0, 1]; B1 uniform on [0.6, 1]: f1 = 2.5·f0 there, so |f0 − f1| is large
        // on [0.6, 1] (1.5 units) and on [0, 0.6] (1 unit), lowest beyond the data edges and at
        // the crossing near 0.6 where both kernels smear.
        let mut g = filled(3, |u| u, Some(|u| 0.6 + 0.4 * u));
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let mut out = [[0.0f32; 1]; 400];
        let mut rng = Pcg64::seed_from_u64(4);
        let r = g
            .generate(&vae, &GeneratorConfig::default(), 400, &mut out, &mut rng)
            .unwrap();
        assert_eq!((r.failed, r.successful), (3000, 3000));
        // Share of generated states in a window over the window's share of the candidate box
        // [−0.15, 1.15]: 1 is what density-blind sampling gives.
        let enrichment = |a: f32, b: f32| {
            let share = out.iter().filter(|s| s[0] >= a && s[0] < b).count() as f64 / 400.0;
            share / ((b - a) as f64 / 1.3)
        };
        // Where f1 crosses f0 (f1 rises from 0 to 2.5 around 0.6), |f0 − f1| passes through 0.
        let crossing = enrichment(0.56, 0.62);
        // Inside B1, |f0 − f1| = 1.5 is the largest score: acceptance 1 − 1.5/1.65 ≈ 0.09.
        let inside_b1 = enrichment(0.7, 0.95);
        assert!(crossing > 1.5, "crossing enrichment {crossing}");
        assert!(inside_b1 < 0.4, "B1 interior enrichment {inside_b1}");
    }

    #[test]
    fn same_seed_same_bits() {
        let run = || {
            let mut g = filled(5, |u| u * u, Some(|u| 1.0 - 0.2 * u));
            let vae = identity_vae(g.fit_normaliser().unwrap());
            let mut out = [[0.0f32; 1]; 200];
            let mut rng = Pcg64::seed_from_u64(6);
            g.generate(&vae, &GeneratorConfig::default(), 200, &mut out, &mut rng)
                .unwrap();
            out.map(|s| s[0].to_bits())
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn nearest_buffered_mode_returns_buffered_states() {
        let mut g = filled(7, |u| 0.3 * u, Some(|u| 0.7 + 0.3 * u));
        let vae = identity_vae(g.fit_normaliser().unwrap());
        let cfg = GeneratorConfig {
            output: Output::NearestBuffered,
            ..Default::default()
        };
        let mut out = [[0.0f32; 1]; 100];
        let mut rng = Pcg64::seed_from_u64(8);
        let r = g.generate(&vae, &cfg, 100, &mut out, &mut rng).unwrap();
        let all: Vec<f32> = g
            .failed()
            .as_slice()
            .iter()
            .chain(g.successful().as_slice())
            .map(|s| s[0])
            .collect();
        assert!(out.iter().all(|s| all.contains(&s[0])));
        assert_eq!(
            r.from_successful,
            out.iter().filter(|s| s[0] >= 0.7).count()
        );
    }

    #[test]
    fn bad_inputs_get_typed_errors_and_change_nothing() {
        let mut g = Box::new(Gen::new());
        let vae = identity_vae(Normaliser::identity());
        let mut rng = Pcg64::seed_from_u64(9);
        let cfg = GeneratorConfig::default();
        let mut out = [[0.0f32; 1]; 10];
        assert_eq!(
            g.generate(&vae, &cfg, 5, &mut out, &mut rng).err(),
            Some(Error::EmptyBuffers)
        );
        assert_eq!(
            g.push(&[f32::NAN], false, &mut rng),
            Err(Error::NonFiniteState { index: 0 })
        );
        assert!(g.failed().is_empty());
        g.push(&[0.5], false, &mut rng).unwrap();
        assert_eq!(
            g.generate(&vae, &cfg, 11, &mut out, &mut rng).err(),
            Some(Error::InsufficientStorage {
                requested: 11,
                capacity: 10
            })
        );
        assert_eq!(
            g.generate(&vae, &cfg, 0, &mut out, &mut rng).err(),
            Some(Error::InvalidParameter("T must be > 0"))
        );
        let big = GeneratorConfig {
            candidates: 5000,
            ..cfg
        };
        assert_eq!(
            g.generate(&vae, &big, 5, &mut out, &mut rng).err(),
            Some(Error::InsufficientStorage {
                requested: 5000,
                capacity: 4000
            })
        );
        let neg = GeneratorConfig {
            epsilon: -0.1,
            ..cfg
        };
        assert!(matches!(
            g.generate(&vae, &neg, 5, &mut out, &mut rng),
            Err(Error::InvalidParameter(_))
        ));
        let broke = GeneratorConfig {
            max_tries_per_state: 0,
            ..cfg
        };
        assert_eq!(
            g.generate(&vae, &broke, 5, &mut out, &mut rng).err(),
            Some(Error::TooManyRejections {
                accepted: 0,
                requested: 5,
                tries: 0
            })
        );
        // All encodings equal is defined behaviour: the box is 6h wide around the point, and the
        // states generated lie in it.
        for _ in 0..50 {
            g.push(&[0.5], false, &mut rng).unwrap();
        }
        let r = g.generate(&vae, &cfg, 10, &mut out, &mut rng).unwrap();
        assert_eq!(r.spread_in_bandwidths, 0.0);
        assert!(out.iter().all(|s| (s[0] - 0.5).abs() <= 0.15 + 1e-6));
        assert_eq!(g.failed().len(), 51);
    }
}
