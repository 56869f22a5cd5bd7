//! gene-core on a microcontroller (issue 20): everything the firmware computes, as a library
//! that builds for the board (`thumbv7em-none-eabihf`, a Cortex-M4F) and for the host.
//!
//! [`run`] takes the committed fixture (buffered states and model blobs trained on the host by
//! `cargo run -p gene-host --example firmware_fixture`), offers the states to gene-core's
//! buffers, loads each model blob, generates start states for each [`CASES`] entry in storage
//! the caller owns ([`Storage`], a `static` on the board), and writes a transcript: every
//! generated state's bits in hex, the generation reports, and the typed errors gene-core gives
//! for a corrupted, a truncated and a wrong-shape blob. The firmware (`src/main.rs`) prints the
//! transcript over semihosting under QEMU; the host test (`tests/host_matches_firmware.rs`)
//! runs this same code on x86-64 and requires the firmware's transcript to equal its own byte
//! for byte.
//!
//! Nothing here allocates or panics on bad input: a bad fixture is a [`FixtureError`], a bad
//! blob or setting a [`gene_core::Error`].
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

use core::fmt::{self, Write};
use core::mem::MaybeUninit;

use gene_core::{
    Encoded, GenerationReport, GeneratorConfig, Mode, Model, Output, Stage, StateBuffer, Workspace,
    generate_observed,
};
use rand_core::SeedableRng;
use rand_pcg::Pcg32;

/// State components `S` (the maze position `(x, y)`).
pub const S: usize = 2;
/// Hidden sizes of encoder and decoder (DESIGN: 32, 32).
pub const H1: usize = 32;
/// Second hidden size.
pub const H2: usize = 32;
/// States per buffer, `N` (each of `B0` and `B1`).
pub const CAPACITY: usize = 1024;
/// Start states generated per case, `T`.
pub const T: usize = 100;
/// Candidates `|Z| = 10·T` (DESIGN step 6).
pub const CANDIDATES: usize = 10 * T;
/// KDE grid nodes for `k = 1` (as in gene-core's reference generator).
pub const GRID: usize = 4096;
/// Largest model blob the RAM copy (for the corruption checks) holds.
pub const BLOB_CAPACITY: usize = 16 * 1024;

/// The fixture's buffered states, labels and seeds (format: [`Fixture::parse`]).
pub static STATES: &[u8] = include_bytes!("../fixtures/states.bin");
/// The model blob with `k = 1` (gene-core's format), trained on the host on the buffered states.
pub static MODEL_K1: &[u8] = include_bytes!("../fixtures/model_k1.bin");
/// The model blob with `k = 2`, trained on the same states.
pub static MODEL_K2: &[u8] = include_bytes!("../fixtures/model_k2.bin");

/// The fixture file's first four bytes.
pub const FIXTURE_MAGIC: [u8; 4] = *b"GFX1";
/// Bytes of the fixture header: magic, `S`, capacity, buffer seed, generation seed, `T`,
/// state count.
pub const FIXTURE_HEADER: usize = 4 + 4 + 4 + 8 + 8 + 4 + 4;
/// Bytes of one fixture record: a `u32` label (0 failed, 1 successful), then `S` `f32`s.
pub const FIXTURE_RECORD: usize = 4 + 4 * S;

/// What is wrong with a fixture file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FixtureError {
    /// It does not start with [`FIXTURE_MAGIC`].
    BadMagic,
    /// It is shorter than its header says.
    Truncated,
    /// It is longer than its header says.
    TrailingBytes,
    /// Its state size, buffer capacity or `T` is not the one this build was compiled for.
    Shape {
        /// Which ("state_dim", "capacity", "t").
        field: &'static str,
        /// This build's value.
        expected: u32,
        /// The fixture's.
        found: u32,
    },
    /// Record `index` has a label other than 0 or 1.
    BadLabel {
        /// The record.
        index: usize,
    },
}

impl fmt::Display for FixtureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FixtureError::BadMagic => f.write_str("not a firmware fixture (bad magic)"),
            FixtureError::Truncated => f.write_str("fixture is truncated"),
            FixtureError::TrailingBytes => f.write_str("fixture has trailing bytes"),
            FixtureError::Shape {
                field,
                expected,
                found,
            } => write!(f, "fixture {field} is {found}, this build has {expected}"),
            FixtureError::BadLabel { index } => write!(f, "record {index}: label is not 0 or 1"),
        }
    }
}

impl core::error::Error for FixtureError {}

/// Everything [`run`] can fail with.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum RunError {
    /// The fixture file is bad.
    Fixture(FixtureError),
    /// gene-core refused something that should have worked (a good blob, a generation).
    Core(gene_core::Error),
    /// A corruption check was not refused with the expected error.
    NotRefused {
        /// Which check.
        check: &'static str,
    },
    /// A refused blob changed the model it was loaded into.
    ModelChanged {
        /// Which check.
        check: &'static str,
    },
    /// Writing the transcript failed.
    Write,
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::Fixture(e) => write!(f, "fixture: {e}"),
            RunError::Core(e) => write!(f, "gene-core: {e:?}: {e}"),
            RunError::NotRefused { check } => write!(f, "{check}: blob was not refused"),
            RunError::ModelChanged { check } => {
                write!(f, "{check}: the refused blob changed the loaded model")
            }
            RunError::Write => f.write_str("writing the transcript failed"),
        }
    }
}

impl From<FixtureError> for RunError {
    fn from(e: FixtureError) -> Self {
        RunError::Fixture(e)
    }
}

impl From<gene_core::Error> for RunError {
    fn from(e: gene_core::Error) -> Self {
        RunError::Core(e)
    }
}

impl From<fmt::Error> for RunError {
    fn from(_: fmt::Error) -> Self {
        RunError::Write
    }
}

/// A parsed fixture: little-endian header (magic `GFX1`, `S: u32`, capacity `N: u32`, buffer
/// seed `u64`, generation seed `u64`, `T: u32`, state count `u32`), then one
/// [`FIXTURE_RECORD`] per state in the order the host offered them.
#[derive(Debug, Clone, Copy)]
pub struct Fixture<'a> {
    /// Seed of the RNG that drives reservoir sampling while the states are buffered.
    pub buffer_seed: u64,
    /// Seed of the first case's generation RNG (case `i` uses `generate_seed + i`).
    pub generate_seed: u64,
    records: &'a [u8],
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from(u32_at(b, at)) | (u64::from(u32_at(b, at + 4)) << 32)
}

impl<'a> Fixture<'a> {
    /// Parse and check a fixture for this build's `S`, [`CAPACITY`] and [`T`].
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FixtureError> {
        if bytes.len() < 4 || bytes[..4] != FIXTURE_MAGIC {
            return Err(FixtureError::BadMagic);
        }
        if bytes.len() < FIXTURE_HEADER {
            return Err(FixtureError::Truncated);
        }
        for (field, expected, at) in [
            ("state_dim", S as u32, 4),
            ("capacity", CAPACITY as u32, 8),
            ("t", T as u32, 28),
        ] {
            let found = u32_at(bytes, at);
            if found != expected {
                return Err(FixtureError::Shape {
                    field,
                    expected,
                    found,
                });
            }
        }
        let count = u32_at(bytes, 32) as usize;
        let records = &bytes[FIXTURE_HEADER..];
        let need = count
            .checked_mul(FIXTURE_RECORD)
            .ok_or(FixtureError::Truncated)?;
        if records.len() < need {
            return Err(FixtureError::Truncated);
        }
        if records.len() > need {
            return Err(FixtureError::TrailingBytes);
        }
        if let Some(index) = records
            .chunks_exact(FIXTURE_RECORD)
            .position(|r| u32_at(r, 0) > 1)
        {
            return Err(FixtureError::BadLabel { index });
        }
        Ok(Self {
            buffer_seed: u64_at(bytes, 12),
            generate_seed: u64_at(bytes, 20),
            records,
        })
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.records.len() / FIXTURE_RECORD
    }

    /// Whether there are no states.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Each state with its episode's outcome (`true`: successful), in the order offered.
    pub fn states(&self) -> impl Iterator<Item = ([f32; S], bool)> + 'a {
        self.records.chunks_exact(FIXTURE_RECORD).map(|r| {
            let state = core::array::from_fn(|d| f32::from_bits(u32_at(r, 4 + 4 * d)));
            (state, u32_at(r, 0) == 1)
        })
    }
}

/// Generation storage for encodings of `K` dimensions and `G` grid nodes per KDE.
pub struct KStorage<const K: usize, const G: usize> {
    enc0: [Encoded<K>; CAPACITY],
    enc1: [Encoded<K>; CAPACITY],
    grid0: [f64; G],
    grid1: [f64; G],
    candidates: [[f32; K]; CANDIDATES],
    scores: [f32; CANDIDATES],
}

impl<const K: usize, const G: usize> KStorage<K, G> {
    /// Zeroed storage; `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        Self {
            enc0: [Encoded {
                z: [0.0; K],
                source: 0,
            }; CAPACITY],
            enc1: [Encoded {
                z: [0.0; K],
                source: 0,
            }; CAPACITY],
            grid0: [0.0; G],
            grid1: [0.0; G],
            candidates: [[0.0; K]; CANDIDATES],
            scores: [0.0; CANDIDATES],
        }
    }

    fn workspace(&mut self) -> Workspace<'_, K> {
        Workspace {
            failed_encodings: &mut self.enc0,
            successful_encodings: &mut self.enc1,
            failed_grid: &mut self.grid0,
            successful_grid: &mut self.grid1,
            candidates: &mut self.candidates,
            scores: &mut self.scores,
        }
    }
}

impl<const K: usize, const G: usize> Default for KStorage<K, G> {
    fn default() -> Self {
        Self::new()
    }
}

/// All the firmware's working memory: the two state buffers, generation storage for `k = 1`
/// (with the KDE grid) and `k = 2` (k-d tree, no grid), the generated states and a RAM copy of
/// a blob to corrupt. All-zero, so it takes no flash (`.bss`).
pub struct Storage {
    failed: StateBuffer<S, CAPACITY>,
    successful: StateBuffer<S, CAPACITY>,
    k1: KStorage<1, GRID>,
    k2: KStorage<2, 0>,
    starts: [[f32; S]; T],
    blob: [u8; BLOB_CAPACITY],
    /// The models, loaded in place (uninitialised storage costs no initialiser, so a
    /// `static` `Storage` stays in `.bss`).
    model1: MaybeUninit<Model<S, 1, H1, H2>>,
    model2: MaybeUninit<Model<S, 2, H1, H2>>,
}

impl Storage {
    /// Empty storage; `const`, so it can live in a `static`.
    pub const fn new() -> Self {
        Self {
            failed: StateBuffer::new(),
            successful: StateBuffer::new(),
            k1: KStorage::new(),
            k2: KStorage::new(),
            starts: [[0.0; S]; T],
            blob: [0; BLOB_CAPACITY],
            model1: MaybeUninit::uninit(),
            model2: MaybeUninit::uninit(),
        }
    }
}

impl Default for Storage {
    fn default() -> Self {
        Self::new()
    }
}

/// One generation the firmware runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Case {
    /// Its name in the transcript.
    pub name: &'static str,
    /// Which model: encodings of 1 or 2 dimensions.
    pub latent_dim: usize,
    /// GENE or GENE_e.
    pub mode: Mode,
    /// Decoded or nearest buffered states.
    pub output: Output,
}

/// The generations, in order: the paper's GENE with decoded states (`k = 1`, KDE on a grid),
/// GENE_e with nearest buffered states (`k = 1`), GENE with `k = 2` (KDE on a k-d tree).
pub const CASES: [Case; 3] = [
    Case {
        name: "k1-gene-decoded",
        latent_dim: 1,
        mode: Mode::Gene,
        output: Output::Decoded,
    },
    Case {
        name: "k1-gene_e-nearest",
        latent_dim: 1,
        mode: Mode::GeneE,
        output: Output::NearestBuffered,
    },
    Case {
        name: "k2-gene-decoded",
        latent_dim: 2,
        mode: Mode::Gene,
        output: Output::Decoded,
    },
];

/// Clock readings of one generation: at its start, at each [`Stage`] and at its end.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Timing {
    /// Before the call.
    pub start: u64,
    /// At [`Stage::Encoded`], [`Stage::KdeFitted`], [`Stage::Scored`], [`Stage::Sampled`].
    pub stages: [u64; 4],
    /// After the call returned.
    pub end: u64,
}

/// What [`run`] measured with the clock it was given (not part of the transcript: the host
/// has no clock to compare).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Measurements {
    /// One per [`CASES`] entry.
    pub cases: [Timing; CASES.len()],
    /// Around offering every fixture state to the buffers.
    pub buffering: (u64, u64),
}

/// FNV-1a (64-bit) over the bits of `states`.
pub fn digest(states: &[[f32; S]]) -> u64 {
    let mut h = Fnv::new();
    states.iter().flatten().for_each(|&v| h.add(v));
    h.0
}

/// FNV-1a (64-bit) over the little-endian bits of `f32`s.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn add(&mut self, v: f32) {
        for b in v.to_bits().to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// The first line of every transcript.
pub const TRANSCRIPT_HEADER: &str = "gene-firmware transcript v1";
/// The last line of a transcript that ran to the end.
pub const TRANSCRIPT_END: &str = "end of transcript";

/// The points between the parts of [`run`], where a board can take measurements that must
/// not fall inside a timed generation (the firmware measures each part's stack use).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The buffers are filled and both models loaded; the generations are next.
    ModelsLoaded,
    /// Every generation is done; the blob refusals are next.
    GenerationsDone,
}

/// Run the whole firmware computation on `storage`, writing the transcript to `out`, reading
/// `clock` (any monotonic counter; the host passes one that returns 0) around each generation
/// and stage, and calling `on_phase` between the parts ([`Phase`]).
pub fn run(
    storage: &mut Storage,
    out: &mut dyn Write,
    clock: &mut dyn FnMut() -> u64,
    on_phase: &mut dyn FnMut(Phase),
) -> Result<Measurements, RunError> {
    let mut m = Measurements::default();
    writeln!(out, "{TRANSCRIPT_HEADER}")?;
    let fixture = Fixture::parse(STATES)?;
    let successful_offered = fixture.states().filter(|&(_, ok)| ok).count();
    writeln!(
        out,
        "fixture: {} states ({} failed, {} successful), S {S}, capacity {CAPACITY}, T {T}, buffer seed {}, generate seed {}",
        fixture.len(),
        fixture.len() - successful_offered,
        successful_offered,
        fixture.buffer_seed,
        fixture.generate_seed
    )?;

    // DESIGN step 1, as the online loop does it: every state to its buffer, one RNG for the
    // reservoir draws of both.
    storage.failed.clear();
    storage.successful.clear();
    let mut rng = Pcg32::seed_from_u64(fixture.buffer_seed);
    m.buffering.0 = clock();
    for (state, success) in fixture.states() {
        let buffer = if success {
            &mut storage.successful
        } else {
            &mut storage.failed
        };
        buffer.push(&state, &mut rng)?;
    }
    m.buffering.1 = clock();
    let (failed, successful) = (storage.failed.as_slice(), storage.successful.as_slice());
    writeln!(
        out,
        "buffers: failed {} held of {} offered, successful {} held of {} offered, digest {:016x} {:016x}",
        failed.len(),
        storage.failed.seen(),
        successful.len(),
        storage.successful.seen(),
        digest(failed),
        digest(successful)
    )?;

    // Loaded in place, into the storage: no model is ever on the stack.
    let model1 = Model::init_from_blob(&mut storage.model1, MODEL_K1)?;
    let model2 = Model::init_from_blob(&mut storage.model2, MODEL_K2)?;
    for (name, blob, h) in [
        ("k1", MODEL_K1, model1.bandwidth),
        ("k2", MODEL_K2, model2.bandwidth),
    ] {
        writeln!(
            out,
            "model {name}: blob {} bytes, stored crc32 {:08x}, bandwidth {:08x}",
            blob.len(),
            u32_at(blob, blob.len().saturating_sub(4)),
            h.get().to_bits()
        )?;
    }

    on_phase(Phase::ModelsLoaded);
    for (i, case) in CASES.iter().enumerate() {
        let mut rng = Pcg32::seed_from_u64(fixture.generate_seed.wrapping_add(i as u64));
        let bandwidth = if case.latent_dim == 1 {
            model1.bandwidth
        } else {
            model2.bandwidth
        };
        let config = GeneratorConfig {
            bandwidth,
            mode: case.mode,
            output: case.output,
            ..GeneratorConfig::default()
        };
        let timing = &mut m.cases[i];
        let starts = &mut storage.starts;
        timing.start = clock();
        let report = {
            let mut on_stage = |stage: Stage| {
                let slot = match stage {
                    Stage::Encoded => 0,
                    Stage::KdeFitted => 1,
                    Stage::Scored => 2,
                    Stage::Sampled => 3,
                };
                timing.stages[slot] = clock();
            };
            if case.latent_dim == 1 {
                let workspace = storage.k1.workspace();
                generate_observed(
                    &model1.vae,
                    failed,
                    successful,
                    workspace,
                    &config,
                    T,
                    starts,
                    &mut rng,
                    &mut on_stage,
                )
                .map(|r| Summary::of(&r))
            } else {
                let workspace = storage.k2.workspace();
                generate_observed(
                    &model2.vae,
                    failed,
                    successful,
                    workspace,
                    &config,
                    T,
                    starts,
                    &mut rng,
                    &mut on_stage,
                )
                .map(|r| Summary::of(&r))
            }
        };
        timing.end = clock();
        write_case(out, case, &config, &report?, starts)?;
    }

    on_phase(Phase::GenerationsDone);
    refusals(&mut storage.blob, model1, out)?;
    writeln!(out, "{TRANSCRIPT_END}")?;
    Ok(m)
}

/// The parts of a [`GenerationReport`] the transcript shows, for any `K` up to 2.
#[derive(Debug, Clone, Copy)]
struct Summary {
    failed: usize,
    successful: usize,
    candidates: usize,
    tries: usize,
    max_score: f64,
    k: usize,
    lo: [f32; 2],
    hi: [f32; 2],
    spread: f32,
    from_successful: usize,
}

impl Summary {
    fn of<const K: usize>(r: &GenerationReport<K>) -> Self {
        let (mut lo, mut hi) = ([0.0; 2], [0.0; 2]);
        let k = K.min(2);
        lo[..k].copy_from_slice(&r.encoding_lo[..k]);
        hi[..k].copy_from_slice(&r.encoding_hi[..k]);
        Self {
            failed: r.failed,
            successful: r.successful,
            candidates: r.candidates,
            tries: r.tries,
            max_score: r.max_score,
            k: K,
            lo,
            hi,
            spread: r.spread_in_bandwidths,
            from_successful: r.from_successful,
        }
    }
}

fn write_case(
    out: &mut dyn Write,
    case: &Case,
    config: &GeneratorConfig,
    r: &Summary,
    starts: &[[f32; S]; T],
) -> Result<(), RunError> {
    writeln!(
        out,
        "case {}: mode {:?}, output {:?}, bandwidth {:08x}, |B0| {}, |B1| {}, |Z| {}, tries {}, max f {:016x}, spread {:08x} ({:.2}) bandwidths, from B1 {}",
        case.name,
        config.mode,
        config.output,
        config.bandwidth.get().to_bits(),
        r.failed,
        r.successful,
        r.candidates,
        r.tries,
        r.max_score.to_bits(),
        r.spread.to_bits(),
        r.spread,
        r.from_successful
    )?;
    write!(out, "  encodings box:")?;
    for d in 0..r.k {
        write!(
            out,
            " [{:08x}, {:08x}]",
            r.lo[d].to_bits(),
            r.hi[d].to_bits()
        )?;
    }
    writeln!(out)?;
    for (i, s) in starts.iter().enumerate() {
        write!(out, "  start {i:3}:")?;
        for v in s {
            write!(out, " {:08x}", v.to_bits())?;
        }
        writeln!(out)?;
    }
    writeln!(out, "  digest {:016x}", digest(starts))?;
    Ok(())
}

/// The blob checks: a flipped payload byte, a truncated blob and a `k = 2` blob loaded as
/// `k = 1` must each be refused with gene-core's typed error (printed), never a fault.
fn refusals(
    blob: &mut [u8; BLOB_CAPACITY],
    model: &mut Model<S, 1, H1, H2>,
    out: &mut dyn Write,
) -> Result<(), RunError> {
    let n = MODEL_K1.len();
    if n > BLOB_CAPACITY {
        return Err(RunError::Core(gene_core::Error::BufferTooSmall {
            required: n,
        }));
    }
    let copy = &mut blob[..n];
    copy.copy_from_slice(MODEL_K1);
    // A weight byte in the middle of the payload, as a bad flash write or radio link leaves it.
    let at = n / 2;
    copy[at] ^= 0x10;
    let checks: [(&str, &[u8]); 3] = [
        ("corrupted blob (bit 4 of byte n/2 flipped)", copy),
        (
            "truncated blob (last 4 bytes cut)",
            &MODEL_K1[..n.saturating_sub(4)],
        ),
        ("k = 2 blob loaded as k = 1", MODEL_K2),
    ];
    // Each blob is loaded in place into the model the generations used: a refusal must leave
    // it as it was (its parameters' digest is compared after every one).
    let before = model_digest(model);
    for (check, blob) in checks {
        match model.load_blob(blob) {
            Ok(()) => return Err(RunError::NotRefused { check }),
            Err(e) => writeln!(out, "refused {check}: {e:?}: {e}")?,
        }
        if model_digest(model) != before {
            return Err(RunError::ModelChanged { check });
        }
    }
    writeln!(
        out,
        "model k1 after the refusals: unchanged, digest {before:016x}"
    )?;
    Ok(())
}

/// FNV-1a (64-bit) over the bits of a model's normaliser, parameters and bandwidth.
fn model_digest<const K: usize>(m: &Model<S, K, H1, H2>) -> u64 {
    let mut h = Fnv::new();
    let n = &m.vae.normaliser;
    n.lo.iter().chain(&n.scale).for_each(|&v| h.add(v));
    m.vae.for_each_param(&mut |v| h.add(v));
    h.add(m.bandwidth.get());
    h.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture_bytes(count: u32, label: u32) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&FIXTURE_MAGIC);
        for v in [S as u32, CAPACITY as u32] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&7u64.to_le_bytes());
        b.extend_from_slice(&9u64.to_le_bytes());
        b.extend_from_slice(&(T as u32).to_le_bytes());
        b.extend_from_slice(&count.to_le_bytes());
        for i in 0..count {
            b.extend_from_slice(&label.to_le_bytes());
            for d in 0..S {
                b.extend_from_slice(&(i as f32 + d as f32 * 0.5).to_le_bytes());
            }
        }
        b
    }

    #[test]
    fn fixture_round_trips() {
        let bytes = fixture_bytes(3, 1);
        let f = Fixture::parse(&bytes).unwrap();
        assert_eq!((f.len(), f.buffer_seed, f.generate_seed), (3, 7, 9));
        let states: Vec<_> = f.states().collect();
        assert_eq!(states[2], ([2.0, 2.5], true));
    }

    #[test]
    fn bad_fixtures_get_typed_errors() {
        let good = fixture_bytes(2, 0);
        assert_eq!(Fixture::parse(b"GFX").unwrap_err(), FixtureError::BadMagic);
        assert_eq!(
            Fixture::parse(&good[..FIXTURE_HEADER - 1]).unwrap_err(),
            FixtureError::Truncated
        );
        for cut in [1, FIXTURE_RECORD] {
            assert_eq!(
                Fixture::parse(&good[..good.len() - cut]).unwrap_err(),
                FixtureError::Truncated
            );
        }
        let mut long = good.clone();
        long.push(0);
        assert_eq!(
            Fixture::parse(&long).unwrap_err(),
            FixtureError::TrailingBytes
        );
        let mut other_s = good.clone();
        other_s[4] = 3;
        assert_eq!(
            Fixture::parse(&other_s).unwrap_err(),
            FixtureError::Shape {
                field: "state_dim",
                expected: S as u32,
                found: 3
            }
        );
        let mut huge = good.clone();
        huge[32..36].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(Fixture::parse(&huge).unwrap_err(), FixtureError::Truncated);
        assert_eq!(
            Fixture::parse(&fixture_bytes(2, 2)).unwrap_err(),
            FixtureError::BadLabel { index: 0 }
        );
    }

    #[test]
    fn the_committed_fixture_parses() {
        let f = Fixture::parse(STATES).unwrap();
        assert!(f.len() > CAPACITY, "the reservoir must be exercised");
        assert!(f.states().any(|(_, ok)| ok) && f.states().any(|(_, ok)| !ok));
    }

    #[test]
    fn digest_sees_every_bit() {
        let a = [[1.0f32, 2.0]];
        let b = [[1.0f32, f32::from_bits(2.0f32.to_bits() ^ 1)]];
        assert_ne!(digest(&a), digest(&b));
    }
}
