//! Run records: what a run writes into its directory and how `gene plot` and `gene sweep` read
//! it back. `result.json` is one typed [`RunRecord`] (spec, outcome, Table 1 time split,
//! per-refit summaries, the start method's own report), `refits.json` a [`RefitsRecord`]
//! (generated starts and density profiles per refit), `curve.csv` one row per training
//! episode. Both JSON records carry [`RECORD_VERSION`]; reading one that is truncated, lacks a
//! field or has another version fails with an error naming the file and what is wrong.
//!
//! Every file is written to a temporary name and renamed into place, and `result.json`, the
//! file a sweep takes as "this run is done", is written last.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::registry::EnvKind;
use super::runner::{RunOutcome, TimeSplit};
use super::{RunSpec, curve_csv};
use crate::starts::{MethodReport, RefitReport};

/// The version of `result.json` and `refits.json` this build writes and reads (records
/// before it had no `version` field).
pub const RECORD_VERSION: u32 = 2;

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
                    ..r.clone()
                })
                .collect(),
            method_report: result.method_report.clone(),
        }
    }

    /// Reads `dir/result.json`.
    pub fn read(dir: &Path) -> Result<Self, OutputError> {
        read_record(&dir.join("result.json"))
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
    /// A record of another version than this build's.
    #[error("{path}: record version {found}, this build reads version {RECORD_VERSION}", found = match .found { Some(v) => v.to_string(), None => "1 (no `version` field)".into() })]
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

/// Writes `contents` to `path` through a temporary file in the same directory and a rename,
/// so a reader never sees a half-written file under the final name.
pub(crate) fn write_file(path: &Path, contents: &[u8]) -> Result<(), OutputError> {
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, contents).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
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
    let bad = |e: serde_json::Error| {
        let what = if e.is_eof() { "truncated" } else { "malformed" };
        OutputError::Format {
            path: path.to_path_buf(),
            message: format!("{what} record: {e}"),
        }
    };
    let v: Versioned = serde_json::from_str(&text).map_err(bad)?;
    if v.version != Some(RECORD_VERSION) {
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

/// Writes a run into `dir`: `curve.csv` (per episode: success, started from a generated
/// state, evaluation success, steps, gait), `demonstration.csv` (the Demonstration baseline's
/// trajectory), `refits.json` ([`RefitsRecord`]) and, last, `result.json` ([`RunRecord`]).
pub fn write_results(
    dir: &Path,
    spec: &RunSpec,
    result: &RunResult,
    wall: Duration,
) -> Result<(), OutputError> {
    write_file(
        &dir.join("curve.csv"),
        curve_csv(&result.outcome.episodes).as_bytes(),
    )?;
    if let Some(demo) = &result.demonstration {
        let csv: String = demo
            .iter()
            .map(|s| {
                let row: Vec<String> = s.iter().map(f32::to_string).collect();
                row.join(",") + "\n"
            })
            .collect();
        write_file(&dir.join("demonstration.csv"), csv.as_bytes())?;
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
    write_file(&dir.join("refits.json"), &to_json(&detail, false))?;
    let record = RunRecord::new(spec, result, wall);
    write_file(&dir.join("result.json"), &to_json(&record, true))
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

/// Reads `dir/curve.csv` (also the five-column form written before `eval_gait_std`).
pub(crate) fn read_curve(dir: &Path) -> Result<Vec<CurveRow>, OutputError> {
    let path = dir.join("curve.csv");
    let text = read_file(&path)?;
    let bad = |message: &str| OutputError::Format {
        path: path.clone(),
        message: message.to_string(),
    };
    let mut rows = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 5 && f.len() != 6 {
            return Err(bad("expected 5 or 6 columns"));
        }
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad("not a number"));
        let optional = |s: Option<&&str>| match s {
            Some(s) if !s.is_empty() => num(s).map(Some),
            _ => Ok(None),
        };
        rows.push(CurveRow {
            episode: num(f[0])?,
            success: num(f[1])?,
            generated: num(f[2])?,
            eval: optional(f.get(3))?,
            eval_gait_std: optional(f.get(5))?,
        });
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
                replaced_by_nearest: 0,
                starts: vec![vec![0.5; 6]; 20],
                profile: Vec::new(),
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
        let record = RunRecord::read(&dir).unwrap();
        assert_eq!(
            record,
            RunRecord::new(&spec, &result, Duration::from_millis(1500))
        );
        assert_eq!(
            (record.config.env, record.time_split_share.interaction),
            (spec.env, 0.75)
        );
        assert_eq!(record.method_report, result.method_report);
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
        let (e, m) = message(&text.replace("\"version\": 2", "\"version\": 3"));
        assert!(
            matches!(e, OutputError::Version { found: Some(3), .. }),
            "{m}"
        );
        let (e, m) = message(&text.replace("\"version\": 2,", ""));
        assert!(
            matches!(e, OutputError::Version { found: None, .. }) && m.contains("no `version`"),
            "{m}"
        );
        let (_, m) = message(&text.replace("\"coop-nav\"", "\"coop-walk\""));
        assert!(m.contains("unknown environment `coop-walk`"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
