//! Run records: what a run writes into its directory and how `gene plot` and `gene sweep` read
//! it back. `result.json` is one typed [`RunRecord`] (spec, outcome, Table 1 time split,
//! per-refit summaries, the start method's own report), `refits.json` a [`RefitsRecord`]
//! (generated starts and density profiles per refit), `curve.csv` one row per training
//! episode. Both JSON records carry [`RECORD_VERSION`] (this build also reads version 3, from
//! before `result.json` had its [`Provenance`]); reading one that is truncated, lacks a field or
//! has a version outside [`OLDEST_RECORD_VERSION`]`..=`[`RECORD_VERSION`] fails with an error
//! naming the file and what is wrong.
//!
//! # Completeness
//! `result.json` is the run's completeness marker. [`write_results`] first removes an old
//! `result.json`, then writes every other file, each to a temporary name renamed into place,
//! and last `result.json`, which lists each of those files with its size and FNV-1a 64 digest
//! ([`FileDigest`]). A run is complete when [`RunRecord::read_verified`] accepts it: the record
//! parses, every listed file is there with that size and digest, `curve.csv` parses with one
//! row per training episode and `refits.json` with one entry per refit. A kill at any point
//! leaves either no `result.json` (the run is incomplete) or a complete run.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::registry::EnvKind;
use super::runner::{RunOutcome, TimeSplit};
use super::{RunSpec, curve_csv};
use crate::starts::{MethodReport, RefitReport};

/// The version of `result.json` and `refits.json` this build writes (records before version 2
/// had no `version` field; version 3 added `result.json`'s `files`, version 4 its
/// `provenance`, version 5 the provenance's [`Provenance::libc`]).
pub const RECORD_VERSION: u32 = 5;

/// The oldest version this build reads: a version 3 record reads as one without
/// [`RunRecord::provenance`].
pub const OLDEST_RECORD_VERSION: u32 = 3;

/// Which build ran a run, and on what machine: `result.json`'s `provenance` (version 4 on).
/// With the spec it says how to reproduce the run and what its wall times were measured on.
/// The same commit and seed give the same bits with the same C library
/// ([`Provenance::libc`]) on CPUs with AVX2 and FMA (README, "What the bits depend on").
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// gene-host's crate version.
    pub gene_version: String,
    /// The git commit gene-host was built from (40 hex digits); `None` when it was built
    /// outside a git checkout or without `git`.
    pub git_commit: Option<String>,
    /// Whether tracked sources of the build (gene-host, gene-core, the workspace manifest and
    /// lock file) differed from that commit; `None` with no commit.
    pub git_dirty: Option<bool>,
    /// The target triple built for.
    pub target: String,
    /// Cargo's profile (`release` or `debug`).
    pub profile: String,
    /// The CPU the run ran on (`/proc/cpuinfo`'s model name and family, on Linux; else
    /// `None`).
    pub cpu: Option<String>,
    /// Threads the machine offers this process (`std::thread::available_parallelism`).
    pub cpus: usize,
    /// The C library the run's `exp`, `ln`, `sin`, `cos` (and the other `f32` / `f64`
    /// functions of `std` that are not correctly rounded) came from, `glibc 2.36` say: gene-host
    /// calls them through `std`, which links the platform's libm, so a run's bits depend on
    /// it (gene-core's functions are its own and the same everywhere). `None` where it cannot
    /// be read (a C library other than glibc), and in version 3 and 4 records.
    #[serde(default)]
    pub libc: Option<String>,
}

impl Provenance {
    /// This build, on this machine.
    pub fn current() -> Self {
        let commit = option_env!("GENE_BUILD_GIT_COMMIT").map(str::to_string);
        Self {
            gene_version: env!("CARGO_PKG_VERSION").to_string(),
            git_dirty: commit
                .as_ref()
                .map(|_| option_env!("GENE_BUILD_GIT_DIRTY") != Some("false")),
            git_commit: commit,
            target: env!("GENE_BUILD_TARGET").to_string(),
            profile: env!("GENE_BUILD_PROFILE").to_string(),
            cpu: cpu_name(),
            cpus: std::thread::available_parallelism().map_or(1, usize::from),
            libc: libc_name(),
        }
    }
}

/// `glibc X.Y` from glibc's own `gnu_get_libc_version`, on a glibc target; else `None`.
fn libc_name() -> Option<String> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn gnu_get_libc_version() -> *const core::ffi::c_char;
        }
        // SAFETY: glibc documents the call as returning a pointer to a static NUL-terminated
        // string (the version, "2.36"); it takes no arguments and has no preconditions.
        let version = unsafe { gnu_get_libc_version() };
        if version.is_null() {
            return None;
        }
        // SAFETY: non-null, NUL-terminated and static (above).
        let version = unsafe { core::ffi::CStr::from_ptr(version) };
        Some(format!("glibc {}", version.to_str().ok()?))
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    None
}

/// `/proc/cpuinfo`'s first `model name`, with its `cpu family` when given (`AMD EPYC
/// (family 25)`); `None` where there is no such file.
fn cpu_name() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let field = |key: &str| {
        info.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    let model = field("model name")?;
    Some(match field("cpu family") {
        Some(f) => format!("{model} (family {f})"),
        None => model,
    })
}

/// One file of a run directory as [`write_results`] wrote it: `result.json`'s `files` list
/// these, and a run whose files differ from them is not complete.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileDigest {
    /// The file's name in the run directory (`curve.csv`, `refits.json`, `demonstration.csv`).
    pub name: String,
    /// Its length in bytes.
    pub bytes: u64,
    /// Its FNV-1a 64 digest, 16 lowercase hex digits (catches a file of the right length from
    /// another attempt; not a defence against tampering).
    pub fnv1a64: String,
}

impl FileDigest {
    /// The digest of `contents`, to be written as `name`.
    pub fn of(name: &str, contents: &[u8]) -> Self {
        Self {
            name: name.to_string(),
            bytes: contents.len() as u64,
            fnv1a64: format!("{:016x}", fnv1a64(contents)),
        }
    }
}

/// FNV-1a, 64 bits (Fowler, Noll, Vo): a fast non-cryptographic digest (of a record's files,
/// and of the MADDPG bench's network bits).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// What [`execute`](super::execute) returns: the loop's outcome and, for GENE, its refits.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Episodes, solved or not, time split.
    pub outcome: RunOutcome,
    /// GENE's refit reports (empty for other methods).
    pub refits: Vec<RefitReport>,
    /// Share of decoded states the environment refused (GENE only).
    pub refusal_rate: Option<f64>,
    /// The Demonstration baseline's trajectory (generator states), when it ran.
    pub demonstration: Option<Vec<Vec<f32>>>,
    /// The start method's own record (Goal GAN's iterations, RCG's rounds).
    pub method_report: MethodReport,
}

/// Shares of the wall time (paper Table 1), summing to 1 (0 each for an empty run).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeShare {
    /// Acting and stepping the environment.
    pub interaction: f64,
    /// Learner updates.
    pub rl_update: f64,
    /// The start-state method.
    pub generator: f64,
}

/// `result.json`: everything a run was and did, but the per-episode curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// [`RECORD_VERSION`].
    pub version: u32,
    /// `{env}__{method}__{seed}`.
    pub name: String,
    /// The whole spec.
    pub config: RunSpec,
    /// Whether the run solved its task.
    pub solved: bool,
    /// Training episodes until solved.
    pub episodes_to_solve: Option<usize>,
    /// Training episodes run.
    pub training_episodes: usize,
    /// Environment steps in training episodes.
    pub train_steps: usize,
    /// Wall time of the whole run, seconds.
    pub wall_time_s: f64,
    /// The Table 1 split, seconds.
    pub time_split_s: TimeSplit,
    /// The Table 1 split, shares.
    pub time_split_share: TimeShare,
    /// Starts the method chose that the environment refused.
    pub refused_starts: usize,
    /// Share of GENE's decoded states the environment refused.
    pub generator_refusal_rate: Option<f64>,
    /// One summary per GENE refit (its starts and profile are in `refits.json`).
    pub refits: Vec<RefitReport>,
    /// The start method's own record.
    pub method_report: MethodReport,
    /// Every other file of the run as written (the completeness manifest, see the module
    /// docs); empty in a record not yet written.
    pub files: Vec<FileDigest>,
    /// The build and machine that ran it; `None` in a version 3 record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

impl RunRecord {
    /// The record of `result` for `spec`, which took `wall`.
    pub fn new(spec: &RunSpec, result: &RunResult, wall: Duration) -> Self {
        let o = &result.outcome;
        let total = o.time.interaction_s + o.time.rl_update_s + o.time.generator_s;
        let share = |x: f64| if total > 0.0 { x / total } else { 0.0 };
        Self {
            version: RECORD_VERSION,
            name: spec.name(),
            config: spec.clone(),
            solved: o.episodes_to_solve.is_some(),
            episodes_to_solve: o.episodes_to_solve,
            training_episodes: o.episodes.len(),
            train_steps: o.train_steps,
            wall_time_s: wall.as_secs_f64(),
            time_split_s: o.time,
            time_split_share: TimeShare {
                interaction: share(o.time.interaction_s),
                rl_update: share(o.time.rl_update_s),
                generator: share(o.time.generator_s),
            },
            refused_starts: o.refused_starts,
            generator_refusal_rate: result.refusal_rate,
            refits: result
                .refits
                .iter()
                .map(|r| RefitReport {
                    starts: Vec::new(),
                    profile: Vec::new(),
                    kde_methods: [None; 2],
                    ..r.clone()
                })
                .collect(),
            method_report: result.method_report.clone(),
            files: Vec::new(),
            provenance: Some(Provenance::current()),
        }
    }

    /// Reads `dir/result.json` (typed, but without looking at the other files; see
    /// [`RunRecord::read_verified`]).
    pub fn read(dir: &Path) -> Result<Self, OutputError> {
        read_record(&dir.join("result.json"))
    }

    /// Reads `dir/result.json` and checks that the run is complete ([`RunRecord::verify`]).
    pub fn read_verified(dir: &Path) -> Result<Self, OutputError> {
        let record = Self::read(dir)?;
        record.verify(dir)?;
        Ok(record)
    }

    /// Checks that `dir` holds the run this record describes: every file of
    /// [`files`](Self::files) with its size and digest, `curve.csv` (one row per training
    /// episode, episodes 1, 2, ...) and `refits.json` (one entry per refit) among them and
    /// parsing, and the record consistent with itself. The error names the file and what
    /// differs.
    pub fn verify(&self, dir: &Path) -> Result<(), OutputError> {
        let result = dir.join("result.json");
        let wrong = |path: &Path, message: String| OutputError::Format {
            path: path.to_path_buf(),
            message,
        };
        if self.name != self.config.name() {
            return Err(wrong(
                &result,
                format!(
                    "field `name` is `{}` but `config` is of run `{}`",
                    self.name,
                    self.config.name()
                ),
            ));
        }
        if self.solved != self.episodes_to_solve.is_some()
            || self
                .episodes_to_solve
                .is_some_and(|n| n == 0 || n > self.training_episodes)
        {
            return Err(wrong(
                &result,
                format!(
                    "fields `solved` ({}) and `episodes_to_solve` ({:?}) disagree with each other or with `training_episodes` ({})",
                    self.solved, self.episodes_to_solve, self.training_episodes
                ),
            ));
        }
        if self.training_episodes > self.config.loop_config.max_episodes {
            return Err(wrong(
                &result,
                format!(
                    "field `training_episodes` ({}) is more than the budget, `config.loop_config.max_episodes` ({})",
                    self.training_episodes, self.config.loop_config.max_episodes
                ),
            ));
        }
        // Times and shares a run could have measured (JSON has no NaN: a number only).
        let t = &self.time_split_s;
        let s = &self.time_split_share;
        let fields = [
            ("wall_time_s", self.wall_time_s, f64::INFINITY),
            ("time_split_s.interaction_s", t.interaction_s, f64::INFINITY),
            ("time_split_s.rl_update_s", t.rl_update_s, f64::INFINITY),
            ("time_split_s.generator_s", t.generator_s, f64::INFINITY),
            ("time_split_share.interaction", s.interaction, 1.0),
            ("time_split_share.rl_update", s.rl_update, 1.0),
            ("time_split_share.generator", s.generator, 1.0),
            (
                "generator_refusal_rate",
                self.generator_refusal_rate.unwrap_or(0.0),
                1.0,
            ),
        ];
        if let Some((name, value, max)) =
            fields.iter().find(|(_, v, max)| !(0.0..=*max).contains(v))
        {
            let range = if max.is_finite() {
                "[0, 1]"
            } else {
                "[0, ∞)"
            };
            return Err(wrong(
                &result,
                format!("field `{name}` is {value}, outside {range}"),
            ));
        }
        for required in ["curve.csv", "refits.json"] {
            if !self.files.iter().any(|f| f.name == required) {
                return Err(wrong(
                    &result,
                    format!("field `files` does not list `{required}`"),
                ));
            }
        }
        for f in &self.files {
            if f.name.is_empty() || f.name.contains(['/', '\\']) || f.name.starts_with('.') {
                return Err(wrong(
                    &result,
                    format!("field `files`: `{}` is not a file name", f.name),
                ));
            }
            let path = dir.join(&f.name);
            let bytes = std::fs::read(&path).map_err(|source| OutputError::Io {
                path: path.clone(),
                source,
            })?;
            let found = FileDigest::of(&f.name, &bytes);
            if found.bytes != f.bytes {
                return Err(OutputError::Incomplete {
                    path,
                    message: format!(
                        "{} bytes, result.json's `files` records {} (cut, or written by another attempt)",
                        found.bytes, f.bytes
                    ),
                });
            }
            if found.fnv1a64 != f.fnv1a64 {
                return Err(OutputError::Incomplete {
                    path,
                    message: format!(
                        "digest {}, result.json's `files` records {} (changed after the run wrote it)",
                        found.fnv1a64, f.fnv1a64
                    ),
                });
            }
        }
        let curve_path = dir.join("curve.csv");
        let curve = read_curve(dir)?;
        if curve.len() != self.training_episodes {
            return Err(wrong(
                &curve_path,
                format!(
                    "{} rows, result.json's `training_episodes` is {}",
                    curve.len(),
                    self.training_episodes
                ),
            ));
        }
        if let Some((i, row)) = curve
            .iter()
            .enumerate()
            .find(|(i, r)| r.episode != (i + 1) as f64)
        {
            return Err(wrong(
                &curve_path,
                format!(
                    "line {}, column `episode`: {} where episode {} belongs",
                    i + 2,
                    row.episode,
                    i + 1
                ),
            ));
        }
        let refits = RefitsRecord::read(dir)?;
        if refits.refits.len() != self.refits.len() || refits.env != self.config.env {
            return Err(wrong(
                &dir.join("refits.json"),
                format!(
                    "{} refits of env `{}`, result.json records {} of `{}`",
                    refits.refits.len(),
                    refits.env.file_name(),
                    self.refits.len(),
                    self.config.env.file_name()
                ),
            ));
        }
        Ok(())
    }
}

/// One refit's generated starts and density profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefitDetail {
    /// 1 for the first refit.
    pub refit: usize,
    /// Episodes ended when it ran.
    pub episode: u64,
    /// The start states generated (generator slice).
    pub starts: Vec<Vec<f32>>,
    /// For `k = 1`: `[z, f0(z), f1(z), f(z)]` across the candidate box.
    pub profile: Vec<[f32; 4]>,
}

/// `refits.json`: GENE's generated starts and profiles, for figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefitsRecord {
    /// [`RECORD_VERSION`].
    pub version: u32,
    /// The environment (for its scene and where positions lie in a generator state).
    pub env: EnvKind,
    /// One per refit.
    pub refits: Vec<RefitDetail>,
}

impl RefitsRecord {
    /// Reads `dir/refits.json`.
    pub fn read(dir: &Path) -> Result<Self, OutputError> {
        read_record(&dir.join("refits.json"))
    }
}

/// Errors of writing or reading a run directory.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A file did not parse, is truncated or lacks a field.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong (serde's message names the field and position).
        message: String,
    },
    /// A file of a run differs from what `result.json` records of it: the run is not complete.
    #[error("{path}: {message}")]
    Incomplete {
        /// The file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// A record of a version this build does not read.
    #[error("{path}: record version {found}, this build reads versions {OLDEST_RECORD_VERSION} to {RECORD_VERSION}", found = match .found { Some(v) => v.to_string(), None => "1 (no `version` field)".into() })]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version (`None`: written before records had one).
        found: Option<u32>,
    },
    /// Drawing a figure.
    #[error(transparent)]
    Render(#[from] crate::env::render::RenderError),
}

/// Writes `contents` to `path` through a temporary file in the same directory
/// ([`crate::plot::write_atomically`]): a reader never sees a half-written file under the
/// final name.
pub(crate) fn write_file(path: &Path, contents: &[u8]) -> Result<(), OutputError> {
    crate::plot::write_atomically(path, contents).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Whether `name` is a temporary file of [`write_file`] (left behind by a killed writer).
pub(crate) fn is_temporary(name: &str) -> bool {
    name.contains(".tmp.")
}

pub(crate) fn read_file(path: &Path) -> Result<String, OutputError> {
    std::fs::read_to_string(path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a versioned JSON record: the version first (so another version's record is named
/// as such, not as a missing field), then the whole record.
fn read_record<T: DeserializeOwned>(path: &Path) -> Result<T, OutputError> {
    #[derive(Deserialize)]
    struct Versioned {
        version: Option<u32>,
    }
    let text = read_file(path)?;
    if text.trim().is_empty() {
        return Err(OutputError::Format {
            path: path.to_path_buf(),
            message: "empty file".into(),
        });
    }
    let bad = |e: serde_json::Error| {
        let what = if e.is_eof() { "truncated" } else { "malformed" };
        OutputError::Format {
            path: path.to_path_buf(),
            message: format!("{what} record: {e}"),
        }
    };
    let v: Versioned = serde_json::from_str(&text).map_err(bad)?;
    if !v
        .version
        .is_some_and(|v| (OLDEST_RECORD_VERSION..=RECORD_VERSION).contains(&v))
    {
        return Err(OutputError::Version {
            path: path.to_path_buf(),
            found: v.version,
        });
    }
    serde_json::from_str(&text).map_err(bad)
}

fn to_json(value: &impl Serialize, pretty: bool) -> Vec<u8> {
    let json = if pretty {
        serde_json::to_vec_pretty(value)
    } else {
        serde_json::to_vec(value)
    };
    // Plain structs of numbers, strings and enums: serialising cannot fail.
    json.expect("a record always serialises")
}

/// Writes a run into `dir`: removes an old `result.json`, then writes `curve.csv` (per
/// episode: success, started from a generated state, evaluation success, steps, gait),
/// `demonstration.csv` (the Demonstration baseline's trajectory), `refits.json`
/// ([`RefitsRecord`]) and, last, `result.json` ([`RunRecord`], listing the others with their
/// digests): until that last rename the directory holds no complete run.
pub fn write_results(
    dir: &Path,
    spec: &RunSpec,
    result: &RunResult,
    wall: Duration,
) -> Result<(), OutputError> {
    let marker = dir.join("result.json");
    match std::fs::remove_file(&marker) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(OutputError::Io {
                path: marker,
                source: e,
            });
        }
        _ => {}
    }
    let mut files = Vec::new();
    let mut write = |name: &str, contents: &[u8]| {
        write_file(&dir.join(name), contents)?;
        files.push(FileDigest::of(name, contents));
        Ok::<_, OutputError>(())
    };
    write("curve.csv", curve_csv(&result.outcome.episodes).as_bytes())?;
    if let Some(demo) = &result.demonstration {
        let csv: String = demo
            .iter()
            .map(|s| {
                let row: Vec<String> = s.iter().map(f32::to_string).collect();
                row.join(",") + "\n"
            })
            .collect();
        write("demonstration.csv", csv.as_bytes())?;
    }
    let detail = RefitsRecord {
        version: RECORD_VERSION,
        env: spec.env,
        refits: result
            .refits
            .iter()
            .map(|r| RefitDetail {
                refit: r.refit,
                episode: r.episode,
                starts: r.starts.clone(),
                profile: r.profile.clone(),
            })
            .collect(),
    };
    write("refits.json", &to_json(&detail, false))?;
    let record = RunRecord {
        files,
        ..RunRecord::new(spec, result, wall)
    };
    write_file(&marker, &to_json(&record, true))
}

/// One line of a run's `curve.csv` (see [`curve_csv`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CurveRow {
    pub(crate) episode: f64,
    pub(crate) success: f64,
    pub(crate) generated: f64,
    /// The evaluation's success, when one ran after this episode.
    pub(crate) eval: Option<f64>,
    /// The evaluation's gait standard deviation, when there is one.
    pub(crate) eval_gait_std: Option<f64>,
}

/// The header of `curve.csv` ([`curve_csv`]) and of the five-column form written before
/// `eval_gait_std`.
const CURVE_HEADERS: [&str; 2] = [
    "episode,success,generated_start,eval_success,steps,eval_gait_std",
    "episode,success,generated_start,eval_success,steps",
];

/// Reads `dir/curve.csv` (also the five-column form written before `eval_gait_std`), typed:
/// an empty or cut file, another header, a row of another width or a value of the wrong kind
/// is an error naming the line and column.
pub(crate) fn read_curve(dir: &Path) -> Result<Vec<CurveRow>, OutputError> {
    let path = dir.join("curve.csv");
    let text = read_file(&path)?;
    let bad = |message: String| OutputError::Format {
        path: path.clone(),
        message,
    };
    if text.is_empty() {
        return Err(bad("empty file (not even the header line)".into()));
    }
    if !text.ends_with('\n') {
        return Err(bad(format!(
            "truncated: line {} has no end of line",
            text.lines().count()
        )));
    }
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let Some(columns) = CURVE_HEADERS
        .iter()
        .find(|h| **h == header)
        .map(|h| h.split(',').collect::<Vec<_>>())
    else {
        return Err(bad(format!(
            "line 1: header `{header}`, expected `{}`",
            CURVE_HEADERS[0]
        )));
    };
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != columns.len() {
            return Err(bad(format!(
                "line {n}: {} columns, the header has {}",
                f.len(),
                columns.len()
            )));
        }
        let field = |j: usize, what: &str| {
            bad(format!(
                "line {n}, column `{}`: `{}` is not {what}",
                columns[j], f[j]
            ))
        };
        let flag = |j: usize| match f[j] {
            "0" => Ok(0.0),
            "1" => Ok(1.0),
            _ => Err(field(j, "0 or 1")),
        };
        let count = |j: usize| {
            f[j].parse::<u64>()
                .map(|x| x as f64)
                .map_err(|_| field(j, "a whole number"))
        };
        rows.push(CurveRow {
            episode: count(0)?,
            success: flag(1)?,
            generated: flag(2)?,
            eval: match f[3] {
                "" => None,
                _ => Some(flag(3)?),
            },
            eval_gait_std: match f.get(5) {
                None | Some(&"") => None,
                Some(s) => Some(
                    s.parse::<f64>()
                        .ok()
                        .filter(|g| g.is_finite() && *g >= 0.0)
                        .ok_or_else(|| field(5, "a finite number >= 0"))?,
                ),
            },
        });
        count(4)?;
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::EpisodeRecord;

    #[test]
    fn curve_csv_round_trips_and_the_older_five_column_form_still_reads() {
        let dir = std::env::temp_dir().join(format!("gene-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let records = [
            EpisodeRecord {
                episode: 1,
                success: false,
                generated_start: true,
                eval_success: Some(false),
                steps: 50,
                eval_gait_std: Some(0.25),
            },
            EpisodeRecord {
                episode: 2,
                success: true,
                generated_start: false,
                eval_success: None,
                steps: 7,
                eval_gait_std: None,
            },
        ];
        std::fs::write(dir.join("curve.csv"), curve_csv(&records)).unwrap();
        let rows = read_curve(&dir).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[0].generated, rows[0].eval, rows[0].eval_gait_std),
            (1.0, Some(0.0), Some(0.25))
        );
        assert_eq!(
            (rows[1].success, rows[1].eval, rows[1].eval_gait_std),
            (1.0, None, None)
        );
        // Written before the gait column existed.
        let old = "episode,success,generated_start,eval_success,steps\n1,0,1,1,50\n";
        std::fs::write(dir.join("curve.csv"), old).unwrap();
        let rows = read_curve(&dir).unwrap();
        assert_eq!((rows[0].eval, rows[0].eval_gait_std), (Some(1.0), None));
        for bad in ["h\n1,0,1\n", "h\n1,0,x,1,50,\n"] {
            std::fs::write(dir.join("curve.csv"), bad).unwrap();
            assert!(matches!(read_curve(&dir), Err(OutputError::Format { .. })));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_truncated_or_foreign_record_is_refused_naming_the_file_and_field() {
        use crate::experiment::{EnvKind, MethodKind};
        let dir = std::env::temp_dir().join(format!("gene-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let spec = RunSpec::new(EnvKind::coop_nav(3), MethodKind::Rcg, 7);
        let result = RunResult {
            outcome: RunOutcome {
                episodes: vec![EpisodeRecord {
                    episode: 1,
                    success: true,
                    generated_start: true,
                    eval_success: Some(false),
                    steps: 12,
                    eval_gait_std: None,
                }],
                episodes_to_solve: None,
                time: TimeSplit {
                    interaction_s: 3.0,
                    rl_update_s: 1.0,
                    generator_s: 0.0,
                },
                refused_starts: 2,
                train_steps: 12,
            },
            refits: vec![RefitReport {
                refit: 1,
                episode: 400,
                failed: 3,
                successful: 1,
                reconstruction_mse: 0.25,
                spread_in_bandwidths: 12.5,
                tries: 40,
                refused: 2,
                checked: 22,
                projected: 3,
                replaced_by_nearest: 0,
                starts: vec![vec![0.5; 6]; 20],
                profile: Vec::new(),
                kde_methods: [None; 2],
                times: crate::starts::StageTimes {
                    train: Duration::from_millis(12),
                    sample: Duration::from_micros(250),
                    ..Default::default()
                },
            }],
            refusal_rate: Some(0.1),
            demonstration: None,
            method_report: MethodReport::Rcg(vec![crate::starts::RoundSummary {
                round: 1,
                episode: 30,
                walk_steps: 50,
                starts: 10,
                good: 4,
                too_hard: 5,
                too_easy: 1,
            }]),
        };
        write_results(&dir, &spec, &result, Duration::from_millis(1500)).unwrap();
        let record = RunRecord::read_verified(&dir).unwrap();
        let names: Vec<&str> = record.files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["curve.csv", "refits.json"]);
        assert_eq!(
            record,
            RunRecord {
                files: record.files.clone(),
                ..RunRecord::new(&spec, &result, Duration::from_millis(1500))
            }
        );
        assert_eq!(
            (record.config.env, record.time_split_share.interaction),
            (spec.env, 0.75)
        );
        assert_eq!(record.method_report, result.method_report);
        // The record names its build; a version 3 record (no provenance) still reads and
        // verifies.
        let p = record
            .provenance
            .clone()
            .expect("a new record has its provenance");
        assert_eq!(p.gene_version, env!("CARGO_PKG_VERSION"));
        assert!(!p.target.is_empty() && ["debug", "release"].contains(&p.profile.as_str()));
        assert_eq!(p.git_commit.is_some(), p.git_dirty.is_some());
        assert!(
            p.git_commit
                .as_ref()
                .is_none_or(|c| c.len() == 40 && c.bytes().all(|b| b.is_ascii_hexdigit())),
            "{p:?}"
        );
        assert!(p.cpus >= 1);
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        assert!(
            p.libc.as_ref().is_some_and(|l| {
                let v = l.strip_prefix("glibc 2.").unwrap_or("");
                !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit() || b == b'.')
            }),
            "{p:?}"
        );
        let path = dir.join("result.json");
        // A version 4 record (a provenance without `libc`) still reads and verifies.
        let mut v4: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let fields = v4.as_object_mut().unwrap();
        fields["provenance"].as_object_mut().unwrap().remove("libc");
        fields.insert("version".into(), 4.into());
        std::fs::write(&path, serde_json::to_vec_pretty(&v4).unwrap()).unwrap();
        assert_eq!(
            RunRecord::read_verified(&dir).unwrap(),
            RunRecord {
                version: 4,
                provenance: Some(Provenance { libc: None, ..p }),
                ..record.clone()
            }
        );
        let mut v3: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let fields = v3.as_object_mut().unwrap();
        assert!(fields.remove("provenance").is_some());
        fields.insert("version".into(), 3.into());
        std::fs::write(&path, serde_json::to_vec_pretty(&v3).unwrap()).unwrap();
        let old = RunRecord::read_verified(&dir).unwrap();
        assert_eq!(
            old,
            RunRecord {
                version: 3,
                provenance: None,
                ..record.clone()
            }
        );
        write_results(&dir, &spec, &result, Duration::from_millis(1500)).unwrap();
        // The summary holds the refit's counts and times; its starts are in refits.json.
        let summary = &record.refits[0];
        assert_eq!((summary.tries, summary.times), (40, result.refits[0].times));
        assert!(summary.starts.is_empty());
        assert_eq!(
            RefitsRecord::read(&dir).unwrap().refits[0].starts,
            result.refits[0].starts
        );
        // No temporary file is left beside the records.
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");

        let path = dir.join("result.json");
        let text = std::fs::read_to_string(&path).unwrap();
        let message = |text: &str| {
            std::fs::write(&path, text).unwrap();
            let e = RunRecord::read(&dir).unwrap_err();
            let m = e.to_string();
            assert!(m.starts_with(&path.display().to_string()), "{m}");
            (e, m)
        };
        let (e, m) = message(&text[..text.len() / 2]);
        assert!(
            matches!(e, OutputError::Format { .. }) && m.contains("truncated"),
            "{m}"
        );
        let (_, m) = message(&text.replace("\"train_steps\"", "\"trainsteps\""));
        assert!(m.contains("train_steps") || m.contains("trainsteps"), "{m}");
        let this = format!("\"version\": {RECORD_VERSION}");
        let (e, m) = message(&text.replace(&this, "\"version\": 2"));
        assert!(
            matches!(e, OutputError::Version { found: Some(2), .. })
                && m.contains(&format!("reads versions 3 to {RECORD_VERSION}")),
            "{m}"
        );
        let next = format!("\"version\": {}", RECORD_VERSION + 1);
        let (e, _) = message(&text.replace(&this, &next));
        assert!(
            matches!(e, OutputError::Version { found: Some(v), .. } if v == RECORD_VERSION + 1)
        );
        let (e, m) = message(&text.replace(&format!("{this},"), ""));
        assert!(
            matches!(e, OutputError::Version { found: None, .. }) && m.contains("no `version`"),
            "{m}"
        );
        let (_, m) = message(&text.replace("\"coop-nav\"", "\"coop-walk\""));
        assert!(m.contains("unknown environment `coop-walk`"), "{m}");
        let (e, m) = message("");
        assert!(
            matches!(e, OutputError::Format { .. }) && m.contains("empty"),
            "{m}"
        );
        let (_, m) = message("\u{1}garbage");
        assert!(m.contains("malformed"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A complete run of `spec` in a fresh directory `name`, and its record.
    fn complete_run(name: &str) -> (PathBuf, RunRecord) {
        use crate::experiment::{EnvKind, MethodKind, execute};
        let dir = std::env::temp_dir().join(format!("gene-verify-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut spec = RunSpec::new(EnvKind::maze(), MethodKind::Demonstration, 1);
        spec.loop_config.max_episodes = 4;
        let result = execute(&spec, &mut |_, _, _| {}).unwrap();
        write_results(&dir, &spec, &result, Duration::ZERO).unwrap();
        let record = RunRecord::read_verified(&dir).unwrap();
        (dir, record)
    }

    #[test]
    fn a_run_is_complete_only_when_every_file_is_as_result_json_records_it() {
        let (dir, record) = complete_run("files");
        let names: Vec<&str> = record.files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["curve.csv", "demonstration.csv", "refits.json"]);
        let original: Vec<(PathBuf, Vec<u8>)> = ["curve.csv", "demonstration.csv", "refits.json"]
            .iter()
            .map(|n| (dir.join(n), std::fs::read(dir.join(n)).unwrap()))
            .collect();
        let restore = || {
            for (path, bytes) in &original {
                std::fs::write(path, bytes).unwrap();
            }
        };
        let refused = |edit: &dyn Fn()| {
            edit();
            let e = RunRecord::read_verified(&dir).unwrap_err();
            restore();
            RunRecord::read_verified(&dir).unwrap();
            e
        };
        for (path, bytes) in &original {
            // Cut by one byte: its size is wrong.
            let e = refused(&|| std::fs::write(path, &bytes[..bytes.len() - 1]).unwrap());
            assert!(
                matches!(&e, OutputError::Incomplete { path: p, .. } if p == path),
                "{e}"
            );
            // One byte changed: the same size, another digest.
            let e = refused(&|| {
                let mut b = bytes.clone();
                b[0] ^= 1;
                std::fs::write(path, b).unwrap();
            });
            assert!(e.to_string().contains("digest"), "{e}");
            // Gone.
            let e = refused(&|| std::fs::remove_file(path).unwrap());
            assert!(
                matches!(&e, OutputError::Io { path: p, .. } if p == path),
                "{e}"
            );
        }
        // A record that lists no curve, or a file outside the directory, is not complete.
        let rewrite = |r: &RunRecord| {
            std::fs::write(dir.join("result.json"), to_json(r, true)).unwrap();
        };
        let mut r = record.clone();
        r.files.retain(|f| f.name != "curve.csv");
        rewrite(&r);
        let e = RunRecord::read_verified(&dir).unwrap_err();
        assert!(e.to_string().contains("does not list `curve.csv`"), "{e}");
        let mut r = record.clone();
        r.files[1].name = "../x".into();
        rewrite(&r);
        let e = RunRecord::read_verified(&dir).unwrap_err();
        assert!(e.to_string().contains("not a file name"), "{e}");
        // A curve one episode short, with a manifest that agrees: the row count is checked.
        let (curve, bytes) = &original[0];
        let text = String::from_utf8(bytes.clone()).unwrap();
        let short: String = text.lines().take(4).map(|l| format!("{l}\n")).collect();
        std::fs::write(curve, &short).unwrap();
        let mut r = record.clone();
        r.files[0] = FileDigest::of("curve.csv", short.as_bytes());
        rewrite(&r);
        let e = RunRecord::read_verified(&dir).unwrap_err();
        assert!(
            e.to_string()
                .contains("3 rows, result.json's `training_episodes` is 4"),
            "{e}"
        );
        let mut r = record.clone();
        r.solved = true;
        rewrite(&r);
        restore();
        let e = RunRecord::read_verified(&dir).unwrap_err();
        assert!(e.to_string().contains("`solved`"), "{e}");
        // Hand-edited numbers no run could have written.
        type Edit<'a> = (&'a str, &'a dyn Fn(&mut RunRecord));
        let edits: [Edit; 6] = [
            ("`training_episodes` (5) is more than the budget", &|r| {
                r.training_episodes = r.config.loop_config.max_episodes + 1
            }),
            ("`wall_time_s` is -1", &|r| r.wall_time_s = -1.0),
            ("`time_split_s.generator_s` is -0.5", &|r| {
                r.time_split_s.generator_s = -0.5
            }),
            ("`time_split_share.interaction` is 1.5", &|r| {
                r.time_split_share.interaction = 1.5
            }),
            ("`time_split_share.rl_update` is -0.1", &|r| {
                r.time_split_share.rl_update = -0.1
            }),
            ("`generator_refusal_rate` is 2", &|r| {
                r.generator_refusal_rate = Some(2.0)
            }),
        ];
        for (message, edit) in edits {
            let mut r = record.clone();
            edit(&mut r);
            rewrite(&r);
            let e = RunRecord::read_verified(&dir).unwrap_err();
            assert!(e.to_string().contains(message), "{message}: {e}");
        }
        // The record as written verifies again.
        rewrite(&record);
        RunRecord::read_verified(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rewrite_that_fails_halfway_leaves_no_result_json_behind() {
        let (dir, record) = complete_run("rewrite");
        // refits.json cannot be replaced (a directory is in its way): the rewrite stops there,
        // after curve.csv, as a kill would.
        std::fs::remove_file(dir.join("refits.json")).unwrap();
        std::fs::create_dir_all(dir.join("refits.json").join("x")).unwrap();
        let result = RunResult {
            outcome: RunOutcome {
                episodes: Vec::new(),
                episodes_to_solve: None,
                time: TimeSplit::default(),
                refused_starts: 0,
                train_steps: 0,
            },
            refits: Vec::new(),
            refusal_rate: None,
            demonstration: None,
            method_report: MethodReport::None,
        };
        let e = write_results(&dir, &record.config, &result, Duration::ZERO).unwrap_err();
        assert!(matches!(e, OutputError::Io { .. }), "{e}");
        assert!(!dir.join("result.json").exists());
        assert!(matches!(
            RunRecord::read_verified(&dir),
            Err(OutputError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound
        ));
        // Nothing temporary is left of the failed write.
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !is_temporary(n)), "{names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cut_empty_or_garbled_curve_is_refused_naming_line_and_column() {
        let dir = std::env::temp_dir().join(format!("gene-curve-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let header = CURVE_HEADERS[0];
        for (text, expected) in [
            ("", "empty file"),
            ("episode,success", "truncated: line 1 has no end of line"),
            (
                &*format!("{header}\n1,0,1,,50,\n2,0,1"),
                "truncated: line 3",
            ),
            ("episode,won\n1,1\n", "line 1: header `episode,won`"),
            (
                &*format!("{header}\n1,0,1,,50\n"),
                "line 2: 5 columns, the header has 6",
            ),
            (
                &*format!("{header}\n1,2,1,,50,\n"),
                "line 2, column `success`: `2` is not 0 or 1",
            ),
            (
                &*format!("{header}\n1,0,1,x,50,\n"),
                "line 2, column `eval_success`: `x` is not 0 or 1",
            ),
            (
                &*format!("{header}\n1.5,0,1,,50,\n"),
                "line 2, column `episode`: `1.5` is not a whole number",
            ),
            (
                &*format!("{header}\n1,0,1,,-3,\n"),
                "line 2, column `steps`: `-3` is not a whole number",
            ),
            (
                &*format!("{header}\n1,0,1,1,50,NaN\n"),
                "line 2, column `eval_gait_std`: `NaN` is not a finite number >= 0",
            ),
        ] {
            std::fs::write(dir.join("curve.csv"), text).unwrap();
            let e = read_curve(&dir).unwrap_err();
            let m = e.to_string();
            assert!(
                matches!(e, OutputError::Format { .. }) && m.contains(expected),
                "{text:?}: {m}"
            );
            assert!(m.starts_with(&dir.join("curve.csv").display().to_string()));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
