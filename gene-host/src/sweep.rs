//! Sweeps: many independent runs (methods × seeds × p × agent counts), run in parallel, one
//! result directory each (so the same runs can be sharded over machines or a batch
//! scheduler and summarised together), then a summary CSV and the paper's figures.
//!
//! A run's directory is `{env}__{method}__{seed}` plus `__p{p}` for methods that take `p`
//! (every method but `none`, `rnd` and `her`).
//!
//! # Resuming, and many writers
//! - A run is done when its directory holds a complete record
//!   ([`RunRecord::read_verified`]: `result.json`, written last, lists every other file with
//!   its size and digest). A run without one is run (again) from scratch.
//! - A run whose `result.json` was made with other settings (any field of its [`RunSpec`]:
//!   budget, `p`, `k`, loop settings, ...) is never reused nor overwritten: [`prepare`]
//!   refuses the sweep with [`SweepError::OtherSettings`], naming the run and the field.
//! - Each run writes only its own directory, under an exclusive lock on `{dir}/lock`
//!   ([`std::fs::File::try_lock`], `flock(2)`: released by the kernel when its process dies,
//!   so a killed run never blocks a resume). A run locked by another process is skipped
//!   ([`RunStatus::Busy`]), so two processes (two array tasks, a resubmitted job, a local
//!   sweep beside a cluster's) never run the same run at once. Shards partition the runs in any
//!   case (`index % N == I`).
//! - `sweep.json` records the sweep's [`SweepSpec`], so `gene sweep --summarise DIR` knows
//!   which runs belong to it; [`summarize`] builds the summary from the complete runs and lists
//!   the missing ones.
//! - `summary.csv` holds only what the settings and seeds determine (byte for byte the same
//!   however the runs were scheduled, interrupted and resumed); the measured wall times and
//!   time shares are in `timings.csv` and `summary.md`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::experiment::record::{RECORD_VERSION, is_temporary, write_file};
use crate::experiment::{
    CurveRow, EnvKind, MethodKind, OutputError, RefitsRecord, RunError, RunRecord, RunSpec,
    execute, read_curve, write_results,
};
use crate::plot::{Bounds, Chart, Series, moving_average};

/// The largest sweep [`SweepSpec::validate`] accepts, in runs (a guard against a typo such as
/// `--seeds 5000000000` allocating the list of runs).
pub const MAX_RUNS: usize = 100_000;

/// The file in a sweep's output directory that records its [`SweepSpec`].
pub const SWEEP_FILE: &str = "sweep.json";

/// The version of [`SWEEP_FILE`] this build writes and reads.
pub const SWEEP_VERSION: u32 = 1;

/// What to sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// The environments (one per agent count for Cooperative Navigation).
    pub envs: Vec<EnvKind>,
    /// Start-state methods.
    pub methods: Vec<MethodKind>,
    /// Number of seeds: `first_seed..first_seed + seeds`.
    pub seeds: u64,
    /// The first seed (0 unless a held-out range is swept; absent in `sweep.json` files
    /// written before it existed, which swept from 0).
    #[serde(default)]
    pub first_seed: u64,
    /// Values of `p` for the methods that take it.
    pub ps: Vec<f64>,
    /// Training-episode budget per run (`None`: each environment's default).
    pub max_episodes: Option<usize>,
    /// GENE's encoding dimension (`None`: each method's default, see [`RunSpec::new`]).
    pub k: Option<usize>,
    /// Go-Explore's cell width (`None`: each environment's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_size: Option<f32>,
    /// Episodes per wave of every run ([`LoopConfig::wave`](crate::experiment::LoopConfig::wave);
    /// 1, the sequential loop, when absent from `sweep.json`). Runs step their waves on one
    /// thread: `--jobs` already fills the cores with runs.
    #[serde(
        default = "crate::experiment::runner::one",
        skip_serializing_if = "crate::experiment::runner::is_one"
    )]
    pub wave: usize,
    /// Evaluate after every this many training episodes in every run
    /// ([`LoopConfig::eval_every`](crate::experiment::LoopConfig::eval_every); `None`, the
    /// loop's default of 1, when absent from `sweep.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_every: Option<usize>,
}

/// One run of a sweep: its directory name and spec.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRun {
    /// Directory name under the sweep's output directory.
    pub dir: String,
    /// The run.
    pub spec: RunSpec,
}

/// A setting that no run could use, found before anything is written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SpecError {
    /// `p` outside `[0, 1]` (or NaN).
    #[error("p = {0} is outside [0, 1]")]
    P(f64),
    /// An encoding dimension GENE cannot have.
    #[error("k = {0} is outside 1..={max}", max = gene_core::shape::MAX_LATENT_DIM)]
    K(usize),
    /// A Go-Explore cell width outside [`CELL_SIZE_RANGE`](crate::starts::CELL_SIZE_RANGE).
    #[error("cell size {0} is outside [1e-6, 1]")]
    CellSize(f64),
    /// A budget of no episodes.
    #[error("a budget of 0 training episodes runs nothing (max-episodes must be at least 1)")]
    NoEpisodes,
    /// Evaluation after every 0 episodes.
    #[error("eval_every must be at least 1 (evaluate after every N-th training episode)")]
    NoEvaluation,
    /// A wave of no episodes.
    #[error("a wave of 0 episodes runs nothing (wave must be at least 1)")]
    NoWave,
    /// A wave of more than [`crate::experiment::MAX_WAVE`] episodes.
    #[error("a wave of {0} episodes is more than {max} (its episodes are held at once)", max = crate::experiment::MAX_WAVE)]
    Wave(usize),
    /// Seeds past `u64::MAX`.
    #[error("--first-seed {first} with --seeds {seeds} runs past the last seed, {max}", max = u64::MAX)]
    SeedRange {
        /// The first seed.
        first: u64,
        /// The number of seeds.
        seeds: u64,
    },
    /// A sweep of no seeds.
    #[error("a sweep of 0 seeds runs nothing (seeds must be at least 1)")]
    NoSeeds,
    /// An empty list.
    #[error("no {0} to sweep")]
    Empty(&'static str),
    /// A value listed twice: two runs would share one directory.
    #[error("{what} `{value}` is listed twice (its runs would share one directory)")]
    Twice {
        /// Which list.
        what: &'static str,
        /// The value.
        value: String,
    },
    /// More runs than [`MAX_RUNS`].
    #[error("{0} runs: more than {MAX_RUNS}")]
    TooMany(u128),
    /// A method the environment cannot run.
    #[error("{0}")]
    Unsupported(String),
    /// A Slurm option (see [`SlurmOptions`]) Slurm would not take.
    #[error("{0}")]
    Slurm(String),
}

/// Errors of a sweep's bookkeeping (the runs' own errors are reported per run).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A setting no run could use.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A run directory holds a record of a newer version than this build writes (a newer
    /// build's run): it is neither read nor run over.
    #[error(
        "{}: a record of version {found}, newer than this build's {RECORD_VERSION}; \
         resume with the build that wrote it, or use another output directory",
        dir.display()
    )]
    NewerRecord {
        /// The run's directory.
        dir: PathBuf,
        /// The record's version.
        found: u32,
    },
    /// A run directory holds a run made with other settings than this sweep's.
    #[error(
        "{}: made with {field} = {found}, this sweep has {field} = {wanted}; \
         use another output directory, or delete that run's directory to run it again",
        dir.display()
    )]
    OtherSettings {
        /// The run's directory.
        dir: PathBuf,
        /// The first setting that differs (`loop_config.max_episodes`, `p`, `k`, ...).
        field: String,
        /// Its value in the run's `result.json`.
        found: String,
        /// Its value in this sweep.
        wanted: String,
    },
    /// Reading or writing records.
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// Checks the settings of one run: `p` in `[0, 1]`, `k` in `1..=8`, a budget of at least one
/// episode, a method the environment can run.
pub fn check_run_spec(spec: &RunSpec) -> Result<(), SpecError> {
    if !(0.0..=1.0).contains(&spec.p) {
        return Err(SpecError::P(spec.p));
    }
    if !(1..=gene_core::shape::MAX_LATENT_DIM).contains(&spec.k) {
        return Err(SpecError::K(spec.k));
    }
    if spec.loop_config.max_episodes == 0 {
        return Err(SpecError::NoEpisodes);
    }
    if let Some(c) = spec.cell_size {
        if spec.method != MethodKind::GoExplore {
            return Err(SpecError::Unsupported(format!(
                "--cell-size is Go-Explore's setting, not {}'s",
                spec.method.name()
            )));
        }
        if !crate::starts::CELL_SIZE_RANGE.contains(&c) {
            return Err(SpecError::CellSize(c.into()));
        }
    }
    if spec.loop_config.wave == 0 {
        return Err(SpecError::NoWave);
    }
    if spec.loop_config.wave > crate::experiment::MAX_WAVE {
        return Err(SpecError::Wave(spec.loop_config.wave));
    }
    if spec.loop_config.eval_every == 0 {
        return Err(SpecError::NoEvaluation);
    }
    if spec.loop_config.wave > 1 && (spec.env.agents().is_some() || spec.method == MethodKind::Rnd)
    {
        return Err(SpecError::Unsupported(format!(
            "{} with {}: waves of episodes need a learner that hands out a policy copy (PPO, TRPO without RND's bonus)",
            spec.env.name(),
            spec.method.name()
        )));
    }
    if let Some(why) = spec.method.unsupported_on(spec.env) {
        return Err(SpecError::Unsupported(why));
    }
    Ok(())
}

/// The first element of `xs` that appears twice, if any.
fn repeated<T: PartialEq>(xs: &[T]) -> Option<&T> {
    xs.iter()
        .enumerate()
        .find(|(i, x)| xs[..*i].contains(x))
        .map(|(_, x)| x)
}

impl SweepSpec {
    /// Checks the sweep before anything runs or is written: at least one environment, method,
    /// seed and (when a method takes it) `p`, none listed twice, at most [`MAX_RUNS`] runs, and
    /// every run's settings ([`check_run_spec`]).
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.envs.is_empty() {
            return Err(SpecError::Empty("environments"));
        }
        if self.methods.is_empty() {
            return Err(SpecError::Empty("methods"));
        }
        if self.seeds == 0 {
            return Err(SpecError::NoSeeds);
        }
        if self.first_seed.checked_add(self.seeds - 1).is_none() {
            return Err(SpecError::SeedRange {
                first: self.first_seed,
                seeds: self.seeds,
            });
        }
        let takes_p = self.methods.iter().any(|m| m.uses_p());
        if takes_p && self.ps.is_empty() {
            return Err(SpecError::Empty("values of p"));
        }
        if let Some(e) = repeated(&self.envs) {
            let value = match e.agents() {
                Some(n) => format!("{} with {n} agents", e.name()),
                None => e.name().to_string(),
            };
            return Err(SpecError::Twice {
                what: "environment",
                value,
            });
        }
        if let Some(m) = repeated(&self.methods) {
            return Err(SpecError::Twice {
                what: "method",
                value: m.name().to_string(),
            });
        }
        if let Some(p) = self.ps.iter().find(|p| !(0.0..=1.0).contains(*p)) {
            return Err(SpecError::P(*p));
        }
        if takes_p && let Some(p) = repeated(&self.ps) {
            return Err(SpecError::Twice {
                what: "p",
                value: p.to_string(),
            });
        }
        if self.max_episodes == Some(0) {
            return Err(SpecError::NoEpisodes);
        }
        if self.cell_size.is_some() && !self.methods.contains(&MethodKind::GoExplore) {
            return Err(SpecError::Unsupported(
                "--cell-size is Go-Explore's setting: the sweep has no go-explore runs".into(),
            ));
        }
        if self.k.is_some() && !self.methods.iter().any(MethodKind::uses_k) {
            return Err(SpecError::Unsupported(
                "--k is the encoding dimension of GENE's and Skew-Fit's VAE: \
                 the sweep has no run that trains one"
                    .into(),
            ));
        }
        if let Some(k) = self
            .k
            .filter(|k| !(1..=gene_core::shape::MAX_LATENT_DIM).contains(k))
        {
            return Err(SpecError::K(k));
        }
        let per_seed: u128 = self
            .methods
            .iter()
            .map(|m| if m.uses_p() { self.ps.len() as u128 } else { 1 })
            .sum();
        let runs = per_seed * self.envs.len() as u128 * u128::from(self.seeds);
        if runs > MAX_RUNS as u128 {
            return Err(SpecError::TooMany(runs));
        }
        self.runs().iter().try_for_each(|r| check_run_spec(&r.spec))
    }

    /// Every run, in a fixed order (environment, method, p, seed). Methods that do not take
    /// `p` (`none`, `rnd`, `her`) run once per seed. Call [`SweepSpec::validate`] first: the
    /// list of an unchecked spec can be too long to hold.
    pub fn runs(&self) -> Vec<SweepRun> {
        let mut out = Vec::new();
        for &env in &self.envs {
            for &method in &self.methods {
                let ps: Vec<Option<f64>> = if !method.uses_p() {
                    vec![None]
                } else {
                    self.ps.iter().copied().map(Some).collect()
                };
                for p in ps {
                    let seeds = (0..self.seeds).map_while(|i| self.first_seed.checked_add(i));
                    for seed in seeds {
                        let mut spec = RunSpec::new(env, method, seed);
                        if let Some(k) = self.k {
                            spec.k = k;
                        }
                        if let (Some(c), MethodKind::GoExplore) = (self.cell_size, method) {
                            spec.cell_size = Some(c);
                        }
                        if let Some(n) = self.max_episodes {
                            spec.loop_config.max_episodes = n;
                        }
                        spec.loop_config.wave = self.wave;
                        if let Some(n) = self.eval_every {
                            spec.loop_config.eval_every = n;
                        }
                        let dir = match p {
                            Some(p) => {
                                spec.p = p;
                                format!("{}__p{p}", spec.name())
                            }
                            None => {
                                spec.p = 0.0;
                                spec.name()
                            }
                        };
                        out.push(SweepRun { dir, spec });
                    }
                }
            }
        }
        out
    }

    /// The `gene sweep` arguments that give this sweep (`--env ... --k K`, without `--out`,
    /// `--jobs` or `--shard`).
    pub fn cli_args(&self) -> Vec<String> {
        let join = |xs: Vec<String>| xs.join(",");
        let mut a = vec!["--env".to_string(), self.envs[0].name().to_string()];
        let agents: Vec<String> = self
            .envs
            .iter()
            .filter_map(|e| e.agents().map(|n| n.to_string()))
            .collect();
        if !agents.is_empty() {
            a.extend(["--agents".into(), join(agents)]);
        }
        let methods = self.methods.iter().map(|m| m.name().to_string()).collect();
        a.extend(["--methods".into(), join(methods)]);
        a.extend(["--seeds".into(), self.seeds.to_string()]);
        if self.first_seed != 0 {
            a.extend(["--first-seed".into(), self.first_seed.to_string()]);
        }
        if !self.ps.is_empty() {
            a.extend([
                "--p".into(),
                join(self.ps.iter().map(|p| p.to_string()).collect()),
            ]);
        }
        if let Some(n) = self.max_episodes {
            a.extend(["--max-episodes".into(), n.to_string()]);
        }
        if let Some(k) = self.k {
            a.extend(["--k".into(), k.to_string()]);
        }
        if let Some(c) = self.cell_size {
            a.extend(["--cell-size".into(), c.to_string()]);
        }
        if self.wave != 1 {
            a.extend(["--wave".into(), self.wave.to_string()]);
        }
        if let Some(n) = self.eval_every {
            a.extend(["--eval-every".into(), n.to_string()]);
        }
        a
    }
}

/// `sweep.json`: the sweep a directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepRecord {
    /// [`SWEEP_VERSION`].
    version: u32,
    /// What was swept.
    spec: SweepSpec,
}

/// Reads `out/sweep.json`: the sweep last prepared in `out`.
pub fn read_sweep(out: &Path) -> Result<SweepSpec, OutputError> {
    let path = out.join(SWEEP_FILE);
    let text = crate::experiment::record::read_file(&path)?;
    let record: SweepRecord = serde_json::from_str(&text).map_err(|e| OutputError::Format {
        path: path.clone(),
        message: format!(
            "{} sweep record: {e}",
            if e.is_eof() { "truncated" } else { "malformed" }
        ),
    })?;
    if record.version != SWEEP_VERSION {
        return Err(OutputError::Format {
            path,
            message: format!(
                "field `version`: {}, this build reads {SWEEP_VERSION}",
                record.version
            ),
        });
    }
    Ok(record.spec)
}

/// The first field (a dotted path such as `loop_config.max_episodes`) where `found` and
/// `wanted` differ, with both values; `None` when they are equal.
fn first_difference(
    found: &serde_json::Value,
    wanted: &serde_json::Value,
    at: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (found, wanted) {
        (Value::Object(f), Value::Object(w)) => {
            let keys = w.keys().chain(f.keys().filter(|k| !w.contains_key(*k)));
            for key in keys {
                let path = if at.is_empty() {
                    key.clone()
                } else {
                    format!("{at}.{key}")
                };
                let (fv, wv) = (
                    f.get(key).unwrap_or(&Value::Null),
                    w.get(key).unwrap_or(&Value::Null),
                );
                if let Some(d) = first_difference(fv, wv, &path) {
                    return Some(d);
                }
            }
            None
        }
        _ if found == wanted => None,
        // A setting at its default is left out of a record (`wave` 1): say so, not `null`.
        _ => {
            let shown = |v: &Value| match v {
                Value::Null => "(not set: the default)".to_string(),
                v => v.to_string(),
            };
            Some((at.to_string(), shown(found), shown(wanted)))
        }
    }
}

/// The state of one run's directory.
#[derive(Debug)]
pub enum RunState {
    /// No `result.json`: never run, or interrupted.
    Missing,
    /// A `result.json` of this run's settings that is not a complete run (another version,
    /// cut or changed files): to be run again.
    Incomplete(OutputError),
    /// A complete run of these settings.
    Complete(Box<RunRecord>),
}

/// What `dir` holds of `spec`'s run; [`SweepError::OtherSettings`] if its `result.json` was made
/// with other settings.
pub fn run_state(dir: &Path, spec: &RunSpec) -> Result<RunState, SweepError> {
    let record = match RunRecord::read(dir) {
        Ok(r) => r,
        Err(OutputError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            return Ok(RunState::Missing);
        }
        // A newer build's record is complete as far as anyone knows: never run over it.
        Err(OutputError::Version {
            found: Some(found), ..
        }) if found > RECORD_VERSION => {
            return Err(SweepError::NewerRecord {
                dir: dir.to_path_buf(),
                found,
            });
        }
        Err(e) => return Ok(RunState::Incomplete(e)),
    };
    if record.config != *spec {
        let value = |s: &RunSpec| serde_json::to_value(s).unwrap_or_default();
        let (field, found, wanted) = first_difference(&value(&record.config), &value(spec), "")
            .unwrap_or_else(|| {
                (
                    "config".into(),
                    format!("{:?}", record.config),
                    format!("{spec:?}"),
                )
            });
        return Err(SweepError::OtherSettings {
            dir: dir.to_path_buf(),
            field,
            found,
            wanted,
        });
    }
    Ok(match record.verify(dir) {
        Ok(()) => RunState::Complete(Box::new(record)),
        Err(e) => RunState::Incomplete(e),
    })
}

/// Gets `out` ready for `spec`'s runs: checks the spec, refuses if any run's directory holds
/// a run of other settings ([`SweepError::OtherSettings`]), and writes `out/sweep.json`.
/// Runs nothing.
pub fn prepare(out: &Path, spec: &SweepSpec) -> Result<Vec<SweepRun>, SweepError> {
    spec.validate()?;
    let runs = spec.runs();
    for run in &runs {
        run_state(&out.join(&run.dir), &run.spec)?;
    }
    std::fs::create_dir_all(out).map_err(|source| OutputError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let record = SweepRecord {
        version: SWEEP_VERSION,
        spec: spec.clone(),
    };
    let json = serde_json::to_vec_pretty(&record).expect("a sweep spec always serialises");
    write_file(&out.join(SWEEP_FILE), &json)?;
    Ok(runs)
}

/// What [`run_all`] did with one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunStatus {
    /// Trained and written now.
    Ran {
        /// Whether it solved its task.
        solved: bool,
        /// Why the `result.json` it replaced was not a complete run (`None`: there was none).
        replaced: Option<String>,
    },
    /// Already complete: read back, not run.
    Done {
        /// Whether it solved its task.
        solved: bool,
    },
    /// Another process holds its lock (it is running there): skipped.
    Busy,
}

/// The indices of `runs` that shard `shard.0` of `shard.1` runs (`index % shard.1 == shard.0`).
pub fn shard_of(runs: &[SweepRun], shard: (usize, usize)) -> Vec<&SweepRun> {
    runs.iter()
        .enumerate()
        .filter(|(i, _)| shard.1 > 0 && i % shard.1 == shard.0)
        .map(|(_, r)| r)
        .collect()
}

/// Runs `runs` (those of shard `shard.0` of `shard.1`, see [`shard_of`]) on `jobs` threads
/// (at most one per run), writing each into `out/{dir}` under its lock; complete runs are read
/// back, not run, and runs locked by another process skipped (see the module docs). `done` is
/// called after each run (from worker threads) with its directory and outcome. Returns the
/// runs that failed, with their errors.
pub fn run_all(
    runs: &[SweepRun],
    out: &Path,
    jobs: usize,
    shard: (usize, usize),
    done: &(dyn Fn(&SweepRun, &Result<RunStatus, String>) + Sync),
) -> Vec<(String, String)> {
    let mine = shard_of(runs, shard);
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, mine.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(run) = mine.get(i) else { break };
                    let result = run_one(run, out);
                    if let Err(e) = &result {
                        failures
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .push((run.dir.clone(), e.clone()));
                    }
                    done(run, &result);
                }
            });
        }
    });
    let mut failures = failures.into_inner().unwrap_or_else(|p| p.into_inner());
    failures.sort();
    failures
}

/// The lock file of a run directory (see the module docs).
pub const LOCK_FILE: &str = "lock";

/// Takes the lock of run directory `dir` (creating both): `Ok(None)` when another process
/// holds it (a sweep or `gene run` writing that run). The lock lasts as long as the file.
pub fn lock_run_dir(dir: &Path) -> std::io::Result<Option<std::fs::File>> {
    std::fs::create_dir_all(dir)?;
    let lock = std::fs::File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(dir.join(LOCK_FILE))?;
    match lock.try_lock() {
        Ok(()) => Ok(Some(lock)),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        Err(std::fs::TryLockError::Error(e)) => Err(e),
    }
}

/// One run into `out/{dir}`, under its lock.
fn run_one(run: &SweepRun, out: &Path) -> Result<RunStatus, String> {
    let dir = out.join(&run.dir);
    let at = |e: std::io::Error| format!("{}: {e}", dir.display());
    let lock = match lock_run_dir(&dir) {
        Ok(Some(lock)) => lock,
        Ok(None) => return Ok(RunStatus::Busy),
        // A directory this process cannot lock (a read-only copy of finished records): a
        // complete run there is still complete, without the lock, since records are only ever
        // replaced whole (`plot::write_atomically`); anything else needs the lock to be run.
        Err(e) => match run_state(&dir, &run.spec) {
            Ok(RunState::Complete(record)) => {
                return Ok(RunStatus::Done {
                    solved: record.solved,
                });
            }
            _ => return Err(at(e)),
        },
    };
    let replaced = match run_state(&dir, &run.spec).map_err(|e| e.to_string())? {
        RunState::Complete(record) => {
            return Ok(RunStatus::Done {
                solved: record.solved,
            });
        }
        RunState::Missing => None,
        RunState::Incomplete(e) => Some(e.to_string()),
    };
    // Temporary files of a writer that was killed (we hold the lock: it is gone).
    for entry in std::fs::read_dir(&dir).map_err(at)? {
        let entry = entry.map_err(at)?;
        if is_temporary(&entry.file_name().to_string_lossy()) {
            std::fs::remove_file(entry.path()).map_err(at)?;
        }
    }
    let started = Instant::now();
    let result = execute(&run.spec, &mut |_, _, _| {}).map_err(|e: RunError| e.to_string())?;
    write_results(&dir, &run.spec, &result, started.elapsed()).map_err(|e| e.to_string())?;
    drop(lock);
    Ok(RunStatus::Ran {
        solved: result.outcome.episodes_to_solve.is_some(),
        replaced,
    })
}

/// One line of `summary.csv` (and of `timings.csv`), from a run's `result.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    /// The run's directory name.
    pub dir: String,
    /// Environment name (`maze`, `maze-ant`, `coop-nav`).
    pub env: String,
    /// Agents (Cooperative Navigation), else 1.
    pub agents: usize,
    /// Method name.
    pub method: String,
    /// `p` (0 for `none`).
    pub p: f64,
    /// Seed.
    pub seed: u64,
    /// Whether the run solved its task.
    pub solved: bool,
    /// Training episodes until solved.
    pub episodes_to_solve: Option<usize>,
    /// Training-episode budget.
    pub budget: usize,
    /// Wall time, seconds.
    pub wall_time_s: f64,
    /// Shares of interaction, RL updates and the generator (paper Table 1).
    pub time_share: [f64; 3],
    /// Share of generated states the environment refused (GENE only).
    pub refusal_rate: Option<f64>,
    /// GENE's `|B1|` at each refit, in order (empty for the other methods).
    pub refit_successful: Vec<usize>,
}

impl SummaryRow {
    /// The row of the run in directory `dir` (its name) with record `r`.
    pub fn new(dir: &str, r: &RunRecord) -> Self {
        let share = r.time_split_share;
        Self {
            dir: dir.to_string(),
            env: r.config.env.name().to_string(),
            agents: r.config.env.agents().unwrap_or(1),
            method: r.config.method.name().to_string(),
            p: r.config.p,
            seed: r.config.seed,
            solved: r.solved,
            episodes_to_solve: r.episodes_to_solve,
            budget: r.config.loop_config.max_episodes,
            wall_time_s: r.wall_time_s,
            time_share: [share.interaction, share.rl_update, share.generator],
            refusal_rate: r.generator_refusal_rate,
            refit_successful: r.refits.iter().map(|f| f.successful).collect(),
        }
    }

    /// Reads the complete run in `dir` ([`RunRecord::read_verified`]).
    pub fn read(dir: &Path) -> Result<Self, OutputError> {
        let r = RunRecord::read_verified(dir)?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self::new(&name, &r))
    }

    /// Episodes to solve, an unsolved run counting as its whole budget (a lower bound).
    pub fn censored_episodes(&self) -> f64 {
        self.episodes_to_solve.unwrap_or(self.budget) as f64
    }
}

/// A sweep's complete runs, and the ones it lacks.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// One row per complete run, in the sweep's order.
    pub rows: Vec<SummaryRow>,
    /// The directories of the runs without a `result.json` (not run yet, running, or
    /// interrupted), in the sweep's order.
    pub missing: Vec<String>,
}

/// The summary of `runs` under `out`: every complete run's row, and the runs without a
/// `result.json` as missing. A `result.json` that is there but wrong (garbage, cut, another
/// version, files that differ from it, other settings) is an error naming the file and field:
/// a summary never silently leaves out a run it has a record of.
pub fn summarize(runs: &[SweepRun], out: &Path) -> Result<Summary, SweepError> {
    let mut summary = Summary {
        rows: Vec::new(),
        missing: Vec::new(),
    };
    for run in runs {
        match run_state(&out.join(&run.dir), &run.spec)? {
            RunState::Missing => summary.missing.push(run.dir.clone()),
            RunState::Incomplete(e) => return Err(e.into()),
            RunState::Complete(record) => summary.rows.push(SummaryRow::new(&run.dir, &record)),
        }
    }
    Ok(summary)
}

/// `summary.csv`: one line per run, only what the settings and seeds determine (see
/// [`timings_csv`] for the wall times).
pub fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s =
        String::from("dir,env,agents,method,p,seed,solved,episodes_to_solve,budget,refusal_rate\n");
    for r in rows {
        let opt = |x: Option<String>| x.unwrap_or_default();
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            r.dir,
            r.env,
            r.agents,
            r.method,
            r.p,
            r.seed,
            u8::from(r.solved),
            opt(r.episodes_to_solve.map(|n| n.to_string())),
            r.budget,
            opt(r.refusal_rate.map(|x| format!("{x:.4}"))),
        );
    }
    s
}

/// `timings.csv`: per run, the measured wall time and the shares of interaction, RL updates
/// and the generator (paper Table 1); these vary from machine to machine and run to run.
pub fn timings_csv(rows: &[SummaryRow]) -> String {
    let mut s = String::from("dir,wall_time_s,interaction_share,rl_update_share,generator_share\n");
    for r in rows {
        s += &format!(
            "{},{:.3},{:.4},{:.4},{:.4}\n",
            r.dir, r.wall_time_s, r.time_share[0], r.time_share[1], r.time_share[2],
        );
    }
    s
}

/// Writes `summary`'s files into `out` (each atomically): `summary.csv`, `timings.csv`,
/// `summary.md` (with the missing runs listed under the table), on the Maze
/// `start_distances.csv`, and the figures of [`plot_sweep`]. Returns what it wrote.
pub fn write_summary(
    out: &Path,
    spec: &SweepSpec,
    summary: &Summary,
) -> Result<Vec<PathBuf>, OutputError> {
    let rows = &summary.rows;
    let mut written = Vec::new();
    let mut write = |name: &str, text: String| {
        let path = out.join(name);
        write_file(&path, text.as_bytes())?;
        written.push(path);
        Ok::<_, OutputError>(())
    };
    write("summary.csv", summary_csv(rows))?;
    write("timings.csv", timings_csv(rows))?;
    let mut table = summary_table(rows);
    if !summary.missing.is_empty() {
        table += &format!(
            "\n{} of {} runs missing (no complete record yet): {}\n",
            summary.missing.len(),
            summary.missing.len() + rows.len(),
            summary.missing.join(", ")
        );
    }
    write("summary.md", table)?;
    let distances = start_distances(out, rows)?;
    if !distances.is_empty() {
        write("start_distances.csv", start_distances_csv(&distances))?;
    }
    written.extend(plot_sweep(out, spec, rows, &distances)?);
    Ok(written)
}

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, 0.0);
    }
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// One line per (env, agents, method, p): runs, solved, episodes to solve (mean ± std over
/// the solved runs, and censored at the budget over all), time shares — as a Markdown table.
pub fn summary_table(rows: &[SummaryRow]) -> String {
    let mut groups: Vec<(String, usize, String, f64)> = Vec::new();
    for r in rows {
        let key = (r.env.clone(), r.agents, r.method.clone(), r.p);
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    let mut s = String::from(
        "| env | agents | method | p | solved | episodes to solve (solved runs) | \
         episodes, unsolved = budget | interaction / RL / generator |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (env, agents, method, p) in groups {
        let g: Vec<&SummaryRow> = rows
            .iter()
            .filter(|r| r.env == env && r.agents == agents && r.method == method && r.p == p)
            .collect();
        let solved: Vec<f64> = g
            .iter()
            .filter_map(|r| r.episodes_to_solve.map(|n| n as f64))
            .collect();
        let censored: Vec<f64> = g.iter().map(|r| r.censored_episodes()).collect();
        let (sm, ss) = mean_std(&solved);
        let (cm, cs) = mean_std(&censored);
        let share = |j: usize| mean_std(&g.iter().map(|r| r.time_share[j]).collect::<Vec<_>>()).0;
        let solved_cell = if solved.is_empty() {
            "—".to_string()
        } else {
            format!("{sm:.0} ± {ss:.0}")
        };
        s += &format!(
            "| {env} | {agents} | {method} | {p} | {} / {} | {solved_cell} | {cm:.0} ± {cs:.0} | {:.2} / {:.2} / {:.2} |\n",
            solved.len(),
            g.len(),
            share(0),
            share(1),
            share(2),
        );
    }
    s
}

/// Per-episode evaluation success of one run (`curve.csv`), extended to `budget` episodes:
/// after a run stopped because it was solved, its evaluations count as successes.
fn eval_curve(curve: &[CurveRow], budget: usize) -> Vec<f64> {
    let mut ys: Vec<f64> = curve
        .iter()
        .map(|r| if r.eval == Some(1.0) { 1.0 } else { 0.0 })
        .collect();
    let solved_tail = !curve.is_empty() && ys.len() < budget;
    ys.resize(budget, if solved_tail { 1.0 } else { 0.0 });
    ys
}

/// Writes the sweep's figures into `out` (`distances`: [`start_distances`] of the same rows),
/// each as `{name}.png` and `{name}.svg`, and returns their paths (the PNG then the SVG):
/// - `episodes_vs_p_{env}` (paper Fig. 5): episodes to solve (mean ± std, unsolved runs at
///   the budget) against `p`, one line per method (`none` drawn flat), when several `p`;
/// - `learning_curves_{env}` (Figs. 7, 9): evaluation success from the initial state
///   (moving average over 100 episodes), mean ± std over seeds, per method at the swept `p`
///   nearest 0.8 (the paper's);
/// - `gait_std_{env}` (Fig. 8), for envs with a gait (Maze Ant): the standard deviation
///   of the gait in the evaluation episodes (moving average over 50), mean ± std over seeds;
/// - `episodes_vs_agents` (Fig. 10): episodes to solve against the agent count, when
///   several counts were swept;
/// - `start_distance_maze_{gene,gene-e}` (Fig. 4 as a number): per seed, the median
///   shortest-path distance to the goal of each refit's generated starts;
/// - `generated_starts_{env}_{method}` (Figs. 4 and 6) for GENE's variants: the
///   generated starts and `f0`, `f1`, `f` at four refits of the lowest seed's run
///   ([`crate::experiment::plot_run`]).
pub fn plot_sweep(
    out: &Path,
    spec: &SweepSpec,
    rows: &[SummaryRow],
    distances: &[StartDistance],
) -> Result<Vec<PathBuf>, OutputError> {
    let mut written = Vec::new();
    let methods: Vec<&str> = spec.methods.iter().map(|m| m.name()).collect();
    let fixed: Vec<&str> = spec
        .methods
        .iter()
        .filter(|m| !m.uses_p())
        .map(|m| m.name())
        .collect();
    let fixed = |m: &str| fixed.contains(&m);
    // The chart of episodes to solve (unsolved = budget, mean ± std) against `x`, one series
    // per method over the runs that `select(run, method, x)` picks (methods without runs are
    // left out); never below 0 nor above the largest budget.
    let censored_chart =
        |title: String,
         x_label: &str,
         xs: &[f64],
         select: &dyn Fn(&SummaryRow, &str, f64) -> bool| {
            let budget = rows
                .iter()
                .filter(|r| methods.iter().any(|&m| xs.iter().any(|&x| select(r, m, x))))
                .map(|r| r.budget)
                .max()
                .unwrap_or(0);
            let series = methods
                .iter()
                .map(|&m| {
                    let (points, band): (Vec<[f64; 2]>, Vec<f64>) = xs
                        .iter()
                        .filter_map(|&x| {
                            let episodes: Vec<f64> = rows
                                .iter()
                                .filter(|r| select(r, m, x))
                                .map(|r| r.censored_episodes())
                                .collect();
                            let (mean, std) = mean_std(&episodes);
                            mean.is_finite().then_some(([x, mean], std))
                        })
                        .unzip();
                    Series {
                        label: m.to_string(),
                        points,
                        band: Some(band),
                    }
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            Chart {
                title,
                x_label: x_label.into(),
                y_label: "episodes".into(),
                series,
                y_range: None,
                y_bounds: Bounds::up_to(budget as f64),
            }
        };
    if spec.ps.len() > 1 {
        for &env in &spec.envs {
            let (name, agents) = (env.name(), env.agents().unwrap_or(1));
            let chart = censored_chart(
                format!("{} episodes to solve (unsolved = budget)", env.label()),
                "p",
                &spec.ps,
                &|r, m, p| {
                    r.env == name && r.agents == agents && r.method == m && (fixed(m) || r.p == p)
                },
            );
            let stem = out.join(format!("episodes_vs_p_{}", env.file_name()));
            written.extend(chart.write(&stem, 720, 420)?);
        }
    }
    // The paper's p = 0.8, or the swept value nearest to it.
    let p_main = spec
        .ps
        .iter()
        .copied()
        .min_by(|a, b| (a - 0.8).abs().total_cmp(&(b - 0.8).abs()))
        .unwrap_or(0.8);
    for &env in &spec.envs {
        let (name, agents) = (env.name(), env.agents().unwrap_or(1));
        // Per method at `p_main`: the budget and each run's `curve.csv`, read once for both
        // figures.
        let mut runs_of = Vec::new();
        for &m in &methods {
            let runs: Vec<&SummaryRow> = rows
                .iter()
                .filter(|r| {
                    r.env == name
                        && r.agents == agents
                        && r.method == m
                        && (fixed(m) || r.p == p_main)
                })
                .collect();
            let Some(budget) = runs.iter().map(|r| r.budget).max() else {
                continue;
            };
            let curves = runs
                .iter()
                .map(|r| read_curve(&out.join(&r.dir)))
                .collect::<Result<Vec<_>, _>>()?;
            runs_of.push((m, budget, curves));
        }
        // Per method, the mean ± std over seeds of the per-episode values `curve` takes from
        // a run's curve (given the budget); at each episode over the runs whose values reach
        // it. Methods without values are left out.
        let curve_series = |curve: &dyn Fn(&[CurveRow], usize) -> Vec<f64>| -> Vec<Series> {
            let mut series = Vec::new();
            for (m, budget, runs) in &runs_of {
                let curves: Vec<Vec<f64>> = runs.iter().map(|c| curve(c, *budget)).collect();
                let stride = (budget / 200).max(1);
                let (mut points, mut band) = (Vec::new(), Vec::new());
                for e in (0..*budget).step_by(stride) {
                    let at: Vec<f64> = curves.iter().filter_map(|c| c.get(e).copied()).collect();
                    if at.is_empty() {
                        continue;
                    }
                    let (mean, std) = mean_std(&at);
                    points.push([(e + 1) as f64, mean]);
                    band.push(std);
                }
                if !points.is_empty() {
                    series.push(Series {
                        label: m.to_string(),
                        points,
                        band: Some(band),
                    });
                }
            }
            series
        };
        let series = curve_series(&|curve, budget| moving_average(&eval_curve(curve, budget), 100));
        if series.is_empty() {
            continue;
        }
        let chart = Chart {
            title: format!(
                "{} evaluation success (p = {p_main}, mean ± std over seeds)",
                env.label()
            ),
            x_label: "training episodes".into(),
            y_label: "success".into(),
            series,
            y_range: Some([0.0, 1.0]),
            y_bounds: Bounds::RATE,
        };
        let stem = out.join(format!("learning_curves_{}", env.file_name()));
        written.extend(chart.write(&stem, 720, 420)?);
        // Fig. 8: the gait's standard deviation in the evaluation episodes, where the env has
        // a gait.
        let series = curve_series(&|curve, _| {
            // One value per training episode: the latest evaluation's (none before the first).
            let mut last = None;
            let gait: Vec<f64> = curve
                .iter()
                .filter_map(|r| {
                    last = r.eval_gait_std.or(last);
                    last
                })
                .collect();
            moving_average(&gait, 50)
        });
        if series.is_empty() {
            continue;
        }
        let chart = Chart {
            title: format!(
                "{} gait std in evaluation episodes (moving average over 50, mean ± std over seeds)",
                env.label()
            ),
            x_label: "training episodes".into(),
            y_label: "gait std".into(),
            series,
            y_range: None,
            y_bounds: Bounds::NON_NEGATIVE,
        };
        let stem = out.join(format!("gait_std_{}", env.file_name()));
        written.extend(chart.write(&stem, 720, 420)?);
    }
    // Fig. 4 as a number: where GENE's generated starts lie, refit by refit.
    for method in ["gene", "gene-e"] {
        let series: Vec<Series> = rows
            .iter()
            .filter(|r| r.env == "maze" && r.method == method && r.p == p_main)
            .filter_map(|r| {
                let points: Vec<[f64; 2]> = distances
                    .iter()
                    .filter(|d| d.dir == r.dir)
                    .map(|d| [d.episode as f64, d.median_distance])
                    .collect();
                (!points.is_empty()).then(|| Series {
                    label: format!("seed {}", r.seed),
                    points,
                    band: None,
                })
            })
            .collect();
        if series.is_empty() {
            continue;
        }
        let start = distances.first().map_or(f64::NAN, |d| d.start_distance);
        let chart = Chart {
            title: format!(
                "Maze {method} (p = {p_main}): median path distance of generated starts to the goal (start: {start:.2})"
            ),
            x_label: "training episodes (refit)".into(),
            y_label: "distance".into(),
            series,
            y_range: Some([0.0, (start * 1.2).max(0.1)]),
            y_bounds: Bounds::NON_NEGATIVE,
        };
        let stem = out.join(format!("start_distance_maze_{method}"));
        written.extend(chart.write(&stem, 720, 420)?);
    }
    // Figs. 4 and 6: GENE's generated starts and f0, f1, f at four refits, from the run of
    // the lowest seed at `p_main` (`gene plot` draws the same for any run).
    for &env in &spec.envs {
        let (name, agents) = (env.name(), env.agents().unwrap_or(1));
        for method in ["gene", "gene-e", "gene-high-dim"] {
            let Some(run) = rows
                .iter()
                .filter(|r| {
                    r.env == name && r.agents == agents && r.method == method && r.p == p_main
                })
                .min_by_key(|r| r.seed)
            else {
                continue;
            };
            let drawn = crate::experiment::plot_run(&out.join(&run.dir))?;
            for figure in drawn
                .iter()
                .filter(|f| f.file_stem().is_some_and(|s| s == "generated_starts"))
            {
                let mut name = format!("generated_starts_{}_{method}", env.file_name());
                if let Some(ext) = figure.extension().and_then(|e| e.to_str()) {
                    name = format!("{name}.{ext}");
                }
                let path = out.join(name);
                std::fs::copy(figure, &path).map_err(|source| OutputError::Io {
                    path: path.clone(),
                    source,
                })?;
                written.push(path);
            }
        }
    }
    let counts: Vec<usize> = spec
        .envs
        .iter()
        .filter(|e| e.name() == "coop-nav")
        .filter_map(|e| e.agents())
        .collect();
    if counts.len() > 1 {
        let counts: Vec<f64> = counts.iter().map(|&n| n as f64).collect();
        let chart = censored_chart(
            "Cooperative Navigation episodes to solve (unsolved = budget)".into(),
            "agents",
            &counts,
            &|r, m, n| {
                r.env == "coop-nav"
                    && r.agents as f64 == n
                    && r.method == m
                    && (fixed(m) || r.p == p_main)
            },
        );
        written.extend(chart.write(&out.join("episodes_vs_agents"), 720, 420)?);
    }
    Ok(written)
}

/// One GENE refit of a Maze run: where its generated start states lie (paper Fig. 4's
/// reversing, as a number).
#[derive(Debug, Clone, PartialEq)]
pub struct StartDistance {
    /// The run's directory name.
    pub dir: String,
    /// Refit number (1, 2, ...).
    pub refit: usize,
    /// Training episode of the refit.
    pub episode: usize,
    /// `|B1|` at the refit (0 while nothing has succeeded).
    pub successful: usize,
    /// Median shortest-path distance from the generated starts to the goal
    /// ([`crate::env::maze::Maze::distance_to_goal`]) over those with a path.
    pub median_distance: f64,
    /// The same for the initial state, for scale.
    pub start_distance: f64,
}

/// For every Maze run among `rows` with GENE refits: the median distance to the goal of each
/// refit's generated starts.
pub fn start_distances(out: &Path, rows: &[SummaryRow]) -> Result<Vec<StartDistance>, OutputError> {
    use crate::env::maze::Maze;
    let maze = Maze::default();
    let start_distance = maze
        .distance_to_goal(maze.config().layout.start)
        .map_or(f64::NAN, f64::from);
    let mut result = Vec::new();
    for r in rows.iter().filter(|r| r.env == "maze") {
        let dir = out.join(&r.dir);
        if !dir.join("refits.json").exists() {
            continue;
        }
        let detail = RefitsRecord::read(&dir)?;
        for (i, refit) in detail.refits.iter().enumerate() {
            let mut d: Vec<f64> = refit
                .starts
                .iter()
                .filter_map(|s| match s[..] {
                    [x, y, ..] => maze.distance_to_goal([x, y]).map(f64::from),
                    _ => None,
                })
                .collect();
            if d.is_empty() {
                continue;
            }
            d.sort_by(f64::total_cmp);
            result.push(StartDistance {
                dir: r.dir.clone(),
                refit: refit.refit,
                episode: refit.episode as usize,
                successful: r.refit_successful.get(i).copied().unwrap_or(0),
                median_distance: d[d.len() / 2],
                start_distance,
            });
        }
    }
    Ok(result)
}

/// `start_distances.csv`.
pub fn start_distances_csv(rows: &[StartDistance]) -> String {
    let mut s = String::from("dir,refit,episode,successful,median_distance,start_distance\n");
    for r in rows {
        s += &format!(
            "{},{},{},{},{:.4},{:.4}\n",
            r.dir, r.refit, r.episode, r.successful, r.median_distance, r.start_distance
        );
    }
    s
}

/// The `sbatch` settings of [`slurm_script`].
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmOptions {
    /// Array tasks, one shard each (`--shard $SLURM_ARRAY_TASK_ID/tasks`); at most the number
    /// of runs.
    pub tasks: usize,
    /// CPUs per task (`--cpus-per-task`); each task runs this many runs at once (`--jobs`).
    pub cpus_per_task: usize,
    /// Time limit per task in one of Slurm's forms (`MM`, `MM:SS`, `HH:MM:SS`, `D-HH`,
    /// `D-HH:MM`, `D-HH:MM:SS`).
    pub time: String,
    /// `--output` of each task: a path, with Slurm's `%A` (array job) and `%a` (task).
    pub output: PathBuf,
    /// `--partition`, if not the cluster's default.
    pub partition: Option<String>,
    /// `--job-name`.
    pub job_name: String,
}

/// Whether `t` is a Slurm time limit (`MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`,
/// `D-HH:MM:SS`) that is not zero.
fn is_slurm_time(t: &str) -> bool {
    let digits = |s: &str| !s.is_empty() && s.len() <= 6 && s.bytes().all(|b| b.is_ascii_digit());
    let (days, rest) = match t.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, t),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    let shape = match days {
        Some(d) => digits(d) && (1..=3).contains(&parts.len()),
        None => (1..=3).contains(&parts.len()),
    };
    shape && parts.iter().all(|p| digits(p)) && t.bytes().any(|b| b.is_ascii_digit() && b != b'0')
}

/// `s` quoted for a POSIX shell.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// An `sbatch` job-array script for `spec`'s runs into `out` (an absolute path on a
/// filesystem every node sees), run with the `gene` binary at `gene`: task `I` of `tasks`
/// runs `gene sweep ... --shard I/tasks --jobs $SLURM_CPUS_PER_TASK --out out --quiet`.
/// Options given to `sbatch` on its command line override the script's.
pub fn slurm_script(
    gene: &Path,
    out: &Path,
    spec: &SweepSpec,
    o: &SlurmOptions,
) -> Result<String, SpecError> {
    let bad = |m: String| Err(SpecError::Slurm(m));
    spec.validate()?;
    let runs = spec.runs().len();
    if o.tasks == 0 || o.tasks > runs {
        return bad(format!(
            "--tasks {}: a sweep of {runs} runs takes 1..={runs} array tasks",
            o.tasks
        ));
    }
    if !(1..=4096).contains(&o.cpus_per_task) {
        return bad(format!(
            "--cpus-per-task {}: expected 1..=4096",
            o.cpus_per_task
        ));
    }
    if !is_slurm_time(&o.time) {
        return bad(format!(
            "--time `{}`: expected a non-zero Slurm time limit (MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)",
            o.time
        ));
    }
    let plain = |s: &str| {
        !s.is_empty()
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
    };
    if !plain(&o.job_name) {
        return bad(format!(
            "--job-name `{}`: use letters, digits, `_`, `.` and `-`",
            o.job_name
        ));
    }
    if let Some(p) = o.partition.as_deref().filter(|p| !plain(p)) {
        return bad(format!(
            "--partition `{p}`: use letters, digits, `_`, `.` and `-`"
        ));
    }
    // `#SBATCH` lines are not parsed by a shell: paths there must not need quoting.
    let path_text = |what: &str, p: &Path| match p.to_str() {
        Some(s)
            if p.is_absolute()
                && !s
                    .bytes()
                    .any(|b| b.is_ascii_whitespace() || b.is_ascii_control())
                && !s.contains(['"', '\'', '\\']) =>
        {
            Ok(s.to_string())
        }
        _ => Err(SpecError::Slurm(format!(
            "{what} `{}`: give an absolute path without spaces, quotes or control characters",
            p.display()
        ))),
    };
    // `--out` first: the default `--slurm-output` lies under it.
    let out_text = path_text("--out", out)?;
    let output = path_text("--slurm-output", &o.output)?;
    let gene_text = path_text("the gene binary", gene)?;
    let mut s = format!(
        "#!/bin/bash\n\
         # A Slurm job array written by `gene sweep --emit slurm`: task I of {tasks} runs shard\n\
         # I/{tasks} of the sweep into {out_text}; when every task has finished, summarise with\n\
         #   {gene_text} sweep --summarise {out_text}\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --nodes=1\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={output}\n",
        tasks = o.tasks,
        name = o.job_name,
        last = o.tasks - 1,
        cpus = o.cpus_per_task,
        time = o.time,
    );
    if let Some(p) = &o.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    let args: Vec<String> = spec.cli_args().iter().map(|a| shell_quote(a)).collect();
    s += &format!(
        "set -eu\n\
         exec {gene} sweep {args} --out {out} \\\n    \
         --shard \"$SLURM_ARRAY_TASK_ID/{tasks}\" --jobs \"${{SLURM_CPUS_PER_TASK:-1}}\" --quiet\n",
        gene = shell_quote(&gene_text),
        args = args.join(" "),
        out = shell_quote(&out_text),
        tasks = o.tasks,
    );
    Ok(s)
}
#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SweepSpec {
        SweepSpec {
            envs: vec![EnvKind::maze()],
            methods: vec![MethodKind::Gene, MethodKind::None],
            seeds: 2,
            first_seed: 0,
            ps: vec![0.4, 0.8],
            max_episodes: Some(3),
            k: None,
            cell_size: None,
            wave: 1,
            eval_every: None,
        }
    }

    #[test]
    fn an_evaluation_period_reaches_every_run_and_the_cli_and_is_absent_from_older_sweep_files() {
        let mut s = spec();
        s.eval_every = Some(10);
        assert!(s.runs().iter().all(|r| r.spec.loop_config.eval_every == 10));
        assert!(
            s.cli_args()
                .ends_with(&["--eval-every".to_string(), "10".to_string()])
        );
        assert_eq!(s.validate(), Ok(()));
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<SweepSpec>(&json).unwrap(), s);
        s.eval_every = Some(0);
        assert_eq!(s.validate(), Err(SpecError::NoEvaluation));
        s.eval_every = None;
        assert!(s.runs().iter().all(|r| r.spec.loop_config.eval_every == 1));
        assert!(!s.cli_args().contains(&"--eval-every".to_string()));
        let json = serde_json::to_string(&s).unwrap();
        assert!(!json.contains("eval_every"), "{json}");
        assert_eq!(serde_json::from_str::<SweepSpec>(&json).unwrap(), s);
    }

    #[test]
    fn a_wave_reaches_every_run_and_the_cli_and_is_absent_from_older_sweep_files() {
        let mut s = spec();
        s.wave = 5;
        assert!(s.runs().iter().all(|r| r.spec.loop_config.wave == 5));
        assert!(
            s.cli_args()
                .ends_with(&["--wave".to_string(), "5".to_string()])
        );
        assert_eq!(s.validate(), Ok(()));
        s.wave = 0;
        assert_eq!(s.validate(), Err(SpecError::NoWave));
        s.wave = crate::experiment::MAX_WAVE;
        assert_eq!(s.validate(), Ok(()));
        // More than a wave can hold (one of `usize::MAX` overflowed, then allocated).
        for w in [crate::experiment::MAX_WAVE + 1, usize::MAX] {
            s.wave = w;
            assert_eq!(s.validate(), Err(SpecError::Wave(w)));
        }
        s.wave = 1;
        assert!(!s.cli_args().contains(&"--wave".to_string()));
        let json = serde_json::to_string(&s).unwrap();
        assert!(!json.contains("wave"), "{json}");
        assert_eq!(serde_json::from_str::<SweepSpec>(&json).unwrap(), s);
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("gene-sweep-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// Runs `runs` under `out` on one thread; the status of each, by directory.
    fn statuses(runs: &[SweepRun], out: &Path) -> Vec<(String, RunStatus)> {
        let seen = Mutex::new(Vec::new());
        let failures = run_all(runs, out, 1, (0, 1), &|r, res| {
            seen.lock()
                .unwrap()
                .push((r.dir.clone(), res.clone().unwrap()));
        });
        assert!(failures.is_empty(), "{failures:?}");
        let mut seen = seen.into_inner().unwrap();
        seen.sort_by(|a, b| a.0.cmp(&b.0));
        seen
    }

    #[test]
    fn runs_cover_methods_ps_and_seeds_and_none_ignores_p() {
        let runs = spec().runs();
        let dirs: Vec<&str> = runs.iter().map(|r| r.dir.as_str()).collect();
        assert_eq!(
            dirs,
            [
                "maze__gene__0__p0.4",
                "maze__gene__1__p0.4",
                "maze__gene__0__p0.8",
                "maze__gene__1__p0.8",
                "maze__none__0",
                "maze__none__1"
            ]
        );
        assert!(runs.iter().all(|r| r.spec.loop_config.max_episodes == 3));
        assert_eq!(runs[2].spec.p, 0.8);
    }

    #[test]
    fn a_spec_no_run_could_use_is_refused_before_anything_is_written() {
        let with = |f: &dyn Fn(&mut SweepSpec)| {
            let mut s = spec();
            f(&mut s);
            s.validate()
        };
        assert_eq!(with(&|_| {}), Ok(()));
        assert_eq!(with(&|s| s.seeds = 0), Err(SpecError::NoSeeds));
        assert_eq!(
            with(&|s| s.max_episodes = Some(0)),
            Err(SpecError::NoEpisodes)
        );
        assert_eq!(with(&|s| s.ps = vec![0.8, 1.5]), Err(SpecError::P(1.5)));
        assert!(matches!(
            with(&|s| s.ps = vec![f64::NAN]),
            Err(SpecError::P(_))
        ));
        assert_eq!(with(&|s| s.k = Some(0)), Err(SpecError::K(0)));
        assert_eq!(with(&|s| s.k = Some(9)), Err(SpecError::K(9)));
        // `k` with no method that trains a VAE would change nothing.
        assert_eq!(with(&|s| s.k = Some(3)), Ok(()));
        assert!(matches!(
            with(&|s| {
                s.methods = vec![MethodKind::None, MethodKind::Uniform, MethodKind::GoExplore];
                s.k = Some(3);
            }),
            Err(SpecError::Unsupported(m)) if m.contains("--k")
        ));
        for m in [
            MethodKind::Gene,
            MethodKind::GeneE,
            MethodKind::GeneHighDim,
            MethodKind::SkewFit,
        ] {
            assert!(m.uses_k(), "{}", m.name());
        }
        assert_eq!(
            with(&|s| s.methods = vec![]),
            Err(SpecError::Empty("methods"))
        );
        assert_eq!(
            with(&|s| s.ps = vec![0.4, 0.4]),
            Err(SpecError::Twice {
                what: "p",
                value: "0.4".into()
            })
        );
        // `none` takes no p: its list may be empty or repeat.
        assert_eq!(
            with(&|s| {
                s.methods = vec![MethodKind::None];
                s.ps = vec![];
            }),
            Ok(())
        );
        assert!(matches!(
            with(&|s| s.methods = vec![MethodKind::None, MethodKind::None]),
            Err(SpecError::Twice { what: "method", .. })
        ));
        assert!(matches!(
            with(&|s| s.envs = vec![EnvKind::coop_nav(2), EnvKind::coop_nav(2)]),
            Err(SpecError::Twice {
                what: "environment",
                ..
            })
        ));
        assert_eq!(
            with(&|s| s.seeds = u64::MAX),
            Err(SpecError::TooMany(u128::from(u64::MAX) * 3))
        );
        // Seeds past u64::MAX are refused (they were dropped, silently); the last one runs.
        assert_eq!(
            with(&|s| s.first_seed = u64::MAX),
            Err(SpecError::SeedRange {
                first: u64::MAX,
                seeds: 2
            })
        );
        assert_eq!(with(&|s| s.first_seed = u64::MAX - 1), Ok(()));
        let mut last = spec();
        last.seeds = 1;
        last.first_seed = u64::MAX;
        assert_eq!(last.validate(), Ok(()));
        assert!(last.runs().iter().all(|r| r.spec.seed == u64::MAX));
        assert_eq!(last.runs().len(), spec().runs().len() / 2);
        assert!(matches!(
            with(&|s| s.envs = vec![EnvKind::maze_ant()]),
            Ok(())
        ));
        assert!(matches!(
            with(&|s| {
                s.envs = vec![EnvKind::maze_ant()];
                s.methods = vec![MethodKind::Her];
            }),
            Err(SpecError::Unsupported(_))
        ));
        // Nothing was created for a refused spec.
        let dir = temp_dir("refused");
        let mut bad = spec();
        bad.seeds = 0;
        assert!(matches!(prepare(&dir, &bad), Err(SweepError::Spec(_))));
        assert!(!dir.exists());
    }

    #[test]
    fn shards_partition_the_runs_and_a_finished_run_is_not_rerun() {
        let dir = temp_dir("shards");
        let runs = prepare(&dir, &spec()).unwrap();
        assert_eq!(read_sweep(&dir).unwrap(), spec());
        let seen = Mutex::new(Vec::new());
        let record = |r: &SweepRun, res: &Result<RunStatus, String>| {
            assert!(
                matches!(
                    res,
                    Ok(RunStatus::Ran {
                        solved: false,
                        replaced: None
                    })
                ),
                "{res:?}"
            );
            seen.lock().unwrap().push(r.dir.clone());
        };
        for shard in 0..2 {
            assert!(run_all(&runs, &dir, 2, (shard, 2), &record).is_empty());
        }
        let mut seen = seen.into_inner().unwrap();
        seen.sort();
        let mut all: Vec<String> = runs.iter().map(|r| r.dir.clone()).collect();
        all.sort();
        assert_eq!(seen, all, "every run exactly once over the two shards");
        let summary = summarize(&runs, &dir).unwrap();
        assert!(summary.missing.is_empty());
        let rows = &summary.rows;
        assert_eq!(rows.len(), runs.len());
        assert!(rows.iter().all(|r| r.budget == 3 && !r.solved));
        // Rerunning reads the results back instead of training again.
        let before = std::fs::read(dir.join(&runs[0].dir).join("result.json")).unwrap();
        let again = statuses(&runs, &dir);
        assert!(
            again
                .iter()
                .all(|(_, s)| *s == RunStatus::Done { solved: false })
        );
        let after = std::fs::read(dir.join(&runs[0].dir).join("result.json")).unwrap();
        assert_eq!(before, after);
        let csv = summary_csv(rows);
        assert_eq!(csv.lines().count(), runs.len() + 1);
        assert_eq!(
            csv.lines().nth(3),
            Some("maze__gene__0__p0.8,maze,1,gene,0.8,0,0,,3,0.0000")
        );
        assert_eq!(timings_csv(rows).lines().count(), runs.len() + 1);
        assert!(summary_table(rows).contains("| maze | 1 | gene | 0.8 | 0 / 2 |"));
        let written = write_summary(&dir, &spec(), &summary).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        // The tables, then the learning curves and episodes against p, each as PNG and SVG.
        assert_eq!(names.len(), 3 + 4, "{names:?}");
        assert_eq!(names[..3], ["summary.csv", "timings.csv", "summary.md"]);
        assert!(written.iter().all(|f| f.exists()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_of_other_settings_is_refused_naming_the_run_and_the_field() {
        let dir = temp_dir("other");
        let runs = prepare(&dir, &spec()).unwrap();
        statuses(&runs[..1], &dir);
        let mut longer = spec();
        longer.max_episodes = Some(4);
        let e = prepare(&dir, &longer).unwrap_err();
        let m = e.to_string();
        assert!(
            matches!(&e, SweepError::OtherSettings { field, found, wanted, .. }
                if field == "loop_config.max_episodes" && found == "3" && wanted == "4"),
            "{m}"
        );
        assert!(m.contains("maze__gene__0__p0.4"), "{m}");
        // The sweep file still describes the runs that are there.
        assert_eq!(read_sweep(&dir).unwrap(), spec());
        // The summary of a sweep of other settings is refused the same way.
        let e = summarize(&longer.runs(), &dir).unwrap_err();
        assert!(matches!(e, SweepError::OtherSettings { .. }), "{e}");
        let mut k = spec();
        k.k = Some(2);
        let e = prepare(&dir, &k).unwrap_err();
        assert!(
            matches!(&e, SweepError::OtherSettings { field, .. } if field == "k"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A record of a newer version than this build writes is a newer build's complete run:
    /// refused by name, never deleted or run over (it was taken for incomplete and rerun).
    #[test]
    fn a_newer_builds_record_is_refused_not_run_over() {
        let dir = temp_dir("newer");
        let runs = prepare(&dir, &spec()).unwrap();
        statuses(&runs[..1], &dir);
        let result = dir.join(&runs[0].dir).join("result.json");
        let mut json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&result).unwrap()).unwrap();
        json["version"] = (RECORD_VERSION + 5).into();
        let newer = serde_json::to_vec(&json).unwrap();
        std::fs::write(&result, &newer).unwrap();
        let e = prepare(&dir, &spec()).unwrap_err();
        assert!(
            matches!(&e, SweepError::NewerRecord { found, .. } if *found == RECORD_VERSION + 5),
            "{e}"
        );
        assert!(e.to_string().contains(&runs[0].dir), "{e}");
        assert!(run_state(&dir.join(&runs[0].dir), &runs[0].spec).is_err());
        // A sweep started past `prepare` skips nothing silently: the run fails, the record stays.
        let failed = run_all(&runs[..1], &dir, 1, (0, 1), &|_, _| {});
        assert_eq!(failed.len(), 1);
        assert_eq!(std::fs::read(&result).unwrap(), newer);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A run directory locked by another writer is reported as such (what `gene run` refuses).
    #[test]
    fn a_locked_run_directory_cannot_be_locked_twice() {
        let dir = temp_dir("locked");
        let held = lock_run_dir(&dir).unwrap().expect("free");
        // Another open file description of the same lock file (as another process has).
        assert!(lock_run_dir(&dir).unwrap().is_none());
        drop(held);
        assert!(lock_run_dir(&dir).unwrap().is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_incomplete_run_is_run_again_and_a_missing_one_is_listed() {
        let dir = temp_dir("incomplete");
        let runs = prepare(&dir, &spec()).unwrap();
        statuses(&runs, &dir);
        let run_dir = |i: usize| dir.join(&runs[i].dir);
        // Run 1 lost its marker (killed while being rewritten): missing, and listed.
        std::fs::remove_file(run_dir(1).join("result.json")).unwrap();
        let summary = summarize(&runs, &dir).unwrap();
        assert_eq!(summary.missing, [runs[1].dir.clone()]);
        assert_eq!(summary.rows.len(), runs.len() - 1);
        let written = write_summary(&dir, &spec(), &summary).unwrap();
        let md = std::fs::read_to_string(&written[2]).unwrap();
        assert!(
            md.contains("1 of 6 runs missing (no complete record yet): maze__gene__1__p0.4"),
            "{md}"
        );
        // Run 2's curve.csv is cut under a whole result.json: the summary refuses it by name.
        let curve = run_dir(2).join("curve.csv");
        let text = std::fs::read(&curve).unwrap();
        std::fs::write(&curve, &text[..text.len() - 5]).unwrap();
        let e = summarize(&runs, &dir).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains(&curve.display().to_string()) && m.contains("bytes"),
            "{m}"
        );
        assert!(matches!(
            run_state(&run_dir(2), &runs[2].spec),
            Ok(RunState::Incomplete(OutputError::Incomplete { .. }))
        ));
        // A temporary file of a killed writer.
        std::fs::write(run_dir(2).join("refits.json.tmp.1.0"), "{").unwrap();
        // Resuming runs those two again, and only those.
        let ran: Vec<(String, Option<String>)> = statuses(&runs, &dir)
            .into_iter()
            .filter_map(|(d, s)| match s {
                RunStatus::Ran { replaced, .. } => Some((d, replaced)),
                _ => None,
            })
            .collect();
        assert_eq!(ran.len(), 2);
        assert_eq!((&ran[1].0, &ran[1].1), (&runs[1].dir, &None));
        // The cut run says why its record was replaced.
        assert_eq!(ran[0].0, runs[2].dir);
        assert!(
            ran[0]
                .1
                .as_deref()
                .is_some_and(|why| why.contains("curve.csv")),
            "{ran:?}"
        );
        assert!(!run_dir(2).join("refits.json.tmp.1.0").exists());
        let summary = summarize(&runs, &dir).unwrap();
        assert!(summary.missing.is_empty());
        assert_eq!(std::fs::read(&curve).unwrap(), text);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_complete_run_that_cannot_be_locked_is_done_and_an_incomplete_one_fails() {
        let dir = temp_dir("unlockable");
        let runs = prepare(&dir, &spec()).unwrap();
        let runs = &runs[..2];
        assert!(
            statuses(runs, &dir)
                .iter()
                .all(|(_, s)| matches!(s, RunStatus::Ran { .. }))
        );
        // Lock files that cannot be opened (a directory in their place: refused even to root,
        // as a read-only copy of the records refuses a normal user).
        for r in runs {
            let lock = dir.join(&r.dir).join(LOCK_FILE);
            std::fs::remove_file(&lock).unwrap();
            std::fs::create_dir(&lock).unwrap();
        }
        let status = |r: &SweepRun| {
            let out = Mutex::new(None);
            run_all(std::slice::from_ref(r), &dir, 1, (0, 1), &|_, res| {
                *out.lock().unwrap() = Some(res.clone());
            });
            out.into_inner().unwrap().unwrap()
        };
        assert!(matches!(status(&runs[0]), Ok(RunStatus::Done { .. })));
        // Without a complete record the run needs the lock: it fails, naming the directory.
        std::fs::remove_file(dir.join(&runs[1].dir).join("result.json")).unwrap();
        let e = status(&runs[1]).unwrap_err();
        assert!(e.contains(&runs[1].dir), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_locked_by_another_process_is_skipped_and_two_sweeps_never_run_one_run_twice() {
        let dir = temp_dir("locks");
        let runs = prepare(&dir, &spec()).unwrap();
        // Another writer holds run 0's lock.
        let held = dir.join(&runs[0].dir);
        std::fs::create_dir_all(&held).unwrap();
        let lock = std::fs::File::create(held.join(LOCK_FILE)).unwrap();
        lock.lock().unwrap();
        let first = statuses(&runs[..2], &dir);
        assert_eq!(first[0], (runs[0].dir.clone(), RunStatus::Busy));
        assert!(matches!(first[1].1, RunStatus::Ran { .. }));
        assert!(!held.join("result.json").exists());
        drop(lock);
        assert!(matches!(
            statuses(&runs[..1], &dir)[0].1,
            RunStatus::Ran { .. }
        ));
        // Two sweeps of the same runs at once, in two threads (each run opens its own lock
        // file, as two processes would): every run is trained exactly once between them.
        let ran = Mutex::new(Vec::new());
        let record = |r: &SweepRun, res: &Result<RunStatus, String>| {
            if let Ok(RunStatus::Ran { .. }) = res {
                ran.lock().unwrap().push(r.dir.clone());
            }
        };
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| assert!(run_all(&runs, &dir, 2, (0, 1), &record).is_empty()));
            }
        });
        let mut ran = ran.into_inner().unwrap();
        ran.sort();
        let mut rest: Vec<String> = runs[2..].iter().map(|r| r.dir.clone()).collect();
        rest.sort();
        assert_eq!(ran, rest);
        assert!(summarize(&runs, &dir).unwrap().missing.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_slurm_script_runs_one_shard_per_array_task() {
        let options = SlurmOptions {
            tasks: 4,
            cpus_per_task: 2,
            time: "0:10:00".into(),
            output: "/shared/sweep/slurm/%A_%a.out".into(),
            partition: Some("debug".into()),
            job_name: "gene-sweep".into(),
        };
        let gene = Path::new("/opt/gene/bin/gene");
        let out = Path::new("/shared/sweep");
        let script = slurm_script(gene, out, &spec(), &options).unwrap();
        for line in [
            "#SBATCH --array=0-3",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --time=0:10:00",
            "#SBATCH --output=/shared/sweep/slurm/%A_%a.out",
            "#SBATCH --partition=debug",
            "exec '/opt/gene/bin/gene' sweep '--env' 'maze' '--methods' 'gene,none' '--seeds' '2' '--p' '0.4,0.8' '--max-episodes' '3' --out '/shared/sweep' \\",
            "    --shard \"$SLURM_ARRAY_TASK_ID/4\" --jobs \"${SLURM_CPUS_PER_TASK:-1}\" --quiet",
        ] {
            assert!(script.lines().any(|l| l == line), "{line}\n{script}");
        }
        assert!(script.starts_with("#!/bin/bash\n"));
        let refused = |f: &dyn Fn(&mut SlurmOptions)| {
            let mut o = options.clone();
            f(&mut o);
            slurm_script(gene, out, &spec(), &o)
                .unwrap_err()
                .to_string()
        };
        assert!(refused(&|o| o.tasks = 7).contains("1..=6"));
        assert!(refused(&|o| o.tasks = 0).contains("--tasks 0"));
        assert!(refused(&|o| o.cpus_per_task = 0).contains("--cpus-per-task"));
        for time in ["", "0", "0:00:00", "1:2:3:4", "1h", "-5", "1-", "x-1:00"] {
            assert!(
                refused(&|o| o.time = time.into()).contains("--time"),
                "{time}"
            );
        }
        for time in ["30", "30:00", "1:00:00", "2-0", "2-12:00", "2-12:00:00"] {
            assert!(is_slurm_time(time), "{time}");
        }
        assert!(refused(&|o| o.output = "/a b/%a.out".into()).contains("--slurm-output"));
        // An `--out` that cannot be written is named as such, though the default
        // `--slurm-output` under it cannot be either.
        let spaced = Path::new("/a b/sweep");
        let o = SlurmOptions {
            output: spaced.join("slurm").join("%A_%a.out"),
            ..options.clone()
        };
        let e = slurm_script(gene, spaced, &spec(), &o)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--out `/a b/sweep`"), "{e}");
        assert!(refused(&|o| o.output = "rel/%a.out".into()).contains("absolute"));
        assert!(refused(&|o| o.partition = Some("a;b".into())).contains("--partition"));
        assert!(refused(&|o| o.job_name = "x\ny".into()).contains("--job-name"));
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }

    #[test]
    fn the_cell_size_is_go_explores_and_every_go_explore_record_carries_it() {
        let mut spec = spec();
        spec.cell_size = Some(0.25);
        assert!(matches!(spec.validate(), Err(SpecError::Unsupported(_))));
        spec.methods = vec![MethodKind::GoExplore, MethodKind::Gene];
        spec.validate().unwrap();
        for run in spec.runs() {
            let want = (run.spec.method == MethodKind::GoExplore).then_some(0.25);
            assert_eq!(run.spec.cell_size, want, "{}", run.dir);
        }
        // Without --cell-size, a go-explore run records the environment's default.
        spec.cell_size = None;
        for run in spec.runs() {
            let want = (run.spec.method == MethodKind::GoExplore)
                .then(|| crate::experiment::methods::go_explore_cell_size(run.spec.env));
            assert_eq!(run.spec.cell_size, want, "{}", run.dir);
        }
        spec.cell_size = Some(0.0);
        spec.methods = vec![MethodKind::GoExplore];
        assert!(matches!(spec.validate(), Err(SpecError::CellSize(_))));
        // A single run (`gene run`) with a cell size is refused unless it is Go-Explore's.
        let mut run = RunSpec::new(EnvKind::maze(), MethodKind::Gene, 0);
        run.cell_size = Some(0.25);
        assert!(matches!(
            check_run_spec(&run),
            Err(SpecError::Unsupported(_))
        ));
        run.method = MethodKind::GoExplore;
        check_run_spec(&run).unwrap();
    }

    #[test]
    fn the_gait_figure_is_drawn_for_maze_ant_only() {
        let dir = temp_dir("ant");
        let spec = SweepSpec {
            envs: vec![EnvKind::maze_ant()],
            methods: vec![MethodKind::None],
            seeds: 1,
            first_seed: 0,
            ps: vec![0.8],
            max_episodes: Some(2),
            k: None,
            cell_size: None,
            wave: 1,
            eval_every: None,
        };
        let runs = prepare(&dir, &spec).unwrap();
        assert!(run_all(&runs, &dir, 1, (0, 1), &|_, _| {}).is_empty());
        let rows = summarize(&runs, &dir).unwrap().rows;
        let figures = plot_sweep(&dir, &spec, &rows, &[]).unwrap();
        let names: Vec<String> = figures
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "learning_curves_maze-ant.png",
                "learning_curves_maze-ant.svg",
                "gait_std_maze-ant.png",
                "gait_std_maze-ant.svg"
            ]
        );
        let curve = read_curve(&dir.join(&runs[0].dir)).unwrap();
        assert!(
            curve
                .iter()
                .all(|r| r.eval_gait_std.is_some_and(|g| g > 0.0))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn mean_std_is_the_sample_estimate() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[7.0]), (7.0, 0.0));
    }
}
