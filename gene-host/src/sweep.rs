//! Sweeps: many independent runs (methods × seeds × p × agent counts), run in parallel, one
//! result directory each (so the same runs can be sharded over machines or a batch
//! scheduler and summarised together), then a summary CSV and the paper's figures.
//!
//! A run's directory is `{env}__{method}__{seed}` plus `__p{p}` for methods that take `p`
//! (every method but `none`, `rnd` and `her`); a directory that already holds a `result.json` is not run again,
//! so an interrupted sweep resumes where it stopped.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use crate::experiment::{
    CurveRow, EnvKind, MethodKind, OutputError, RefitsRecord, RunError, RunRecord, RunSpec,
    execute, read_curve, write_results,
};
use crate::plot::{Bounds, Chart, Series, moving_average};

/// What to sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    /// The environments (one per agent count for Cooperative Navigation).
    pub envs: Vec<EnvKind>,
    /// Start-state methods.
    pub methods: Vec<MethodKind>,
    /// Number of seeds: `first_seed..first_seed + seeds`.
    pub seeds: u64,
    /// The first seed (0 unless a held-out range is swept).
    pub first_seed: u64,
    /// Values of `p` for the methods that take it.
    pub ps: Vec<f64>,
    /// Training-episode budget per run (`None`: each environment's default).
    pub max_episodes: Option<usize>,
    /// GENE's encoding dimension (`None`: each method's default, see [`RunSpec::new`]).
    pub k: Option<usize>,
}

/// One run of a sweep: its directory name and spec.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRun {
    /// Directory name under the sweep's output directory.
    pub dir: String,
    /// The run.
    pub spec: RunSpec,
}

impl SweepSpec {
    /// Every run, in a fixed order (environment, method, p, seed). Methods that do not take
    /// `p` (`none`, `rnd`, `her`) run once per seed.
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
                    for seed in self.first_seed..self.first_seed.saturating_add(self.seeds) {
                        let mut spec = RunSpec::new(env, method, seed);
                        if let Some(k) = self.k {
                            spec.k = k;
                        }
                        if let Some(n) = self.max_episodes {
                            spec.loop_config.max_episodes = n;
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
}

/// Runs `runs` (those of shard `shard.0` of `shard.1`: index `% shard.1 == shard.0`) on
/// `jobs` threads, writing each into `out/{dir}`; skips directories that already hold a
/// `result.json`. `done` is called after each run (from worker threads) with its directory
/// and outcome. Returns the runs that failed, with their errors.
pub fn run_all(
    runs: &[SweepRun],
    out: &Path,
    jobs: usize,
    shard: (usize, usize),
    done: &(dyn Fn(&SweepRun, &Result<bool, String>) + Sync),
) -> Vec<(String, String)> {
    let mine: Vec<&SweepRun> = runs
        .iter()
        .enumerate()
        .filter(|(i, _)| shard.1 > 0 && i % shard.1 == shard.0)
        .map(|(_, r)| r)
        .collect();
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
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
    failures.into_inner().unwrap_or_else(|p| p.into_inner())
}

/// One run into `out/{dir}`: `Ok(solved)`; an existing `result.json` is read, not rerun.
fn run_one(run: &SweepRun, out: &Path) -> Result<bool, String> {
    let dir = out.join(&run.dir);
    if let Ok(row) = SummaryRow::read(&dir) {
        return Ok(row.solved);
    }
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let started = Instant::now();
    let result = execute(&run.spec, &mut |_, _, _| {}).map_err(|e: RunError| e.to_string())?;
    write_results(&dir, &run.spec, &result, started.elapsed()).map_err(|e| e.to_string())?;
    Ok(result.outcome.episodes_to_solve.is_some())
}

/// One line of `summary.csv`, read back from a run's `result.json`.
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
    /// Reads `dir/result.json` ([`RunRecord`]).
    pub fn read(dir: &Path) -> Result<Self, OutputError> {
        let r = RunRecord::read(dir)?;
        let share = r.time_split_share;
        Ok(Self {
            dir: dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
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
        })
    }

    /// Episodes to solve, an unsolved run counting as its whole budget (a lower bound).
    pub fn censored_episodes(&self) -> f64 {
        self.episodes_to_solve.unwrap_or(self.budget) as f64
    }
}

/// The rows of every run of `runs` that has a `result.json` under `out` (missing ones are
/// skipped: a shard's summary covers what has run).
pub fn summarize(runs: &[SweepRun], out: &Path) -> Vec<SummaryRow> {
    runs.iter()
        .filter_map(|r| SummaryRow::read(&out.join(&r.dir)).ok())
        .collect()
}

/// `summary.csv`: one line per run.
pub fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s = String::from(
        "dir,env,agents,method,p,seed,solved,episodes_to_solve,budget,wall_time_s,\
         interaction_share,rl_update_share,generator_share,refusal_rate\n",
    );
    for r in rows {
        let opt = |x: Option<String>| x.unwrap_or_default();
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{:.3},{:.4},{:.4},{:.4},{}\n",
            r.dir,
            r.env,
            r.agents,
            r.method,
            r.p,
            r.seed,
            u8::from(r.solved),
            opt(r.episodes_to_solve.map(|n| n.to_string())),
            r.budget,
            r.wall_time_s,
            r.time_share[0],
            r.time_share[1],
            r.time_share[2],
            opt(r.refusal_rate.map(|x| format!("{x:.4}"))),
        );
    }
    s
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
        }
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
    fn shards_partition_the_runs_and_a_finished_run_is_not_rerun() {
        let dir = std::env::temp_dir().join(format!("gene-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let runs = spec().runs();
        let seen = Mutex::new(Vec::new());
        let record = |r: &SweepRun, res: &Result<bool, String>| {
            assert!(res.is_ok(), "{res:?}");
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
        let rows = summarize(&runs, &dir);
        assert_eq!(rows.len(), runs.len());
        assert!(rows.iter().all(|r| r.budget == 3 && !r.solved));
        // Rerunning reads the results back instead of training again.
        let before = std::fs::read(dir.join(&runs[0].dir).join("result.json")).unwrap();
        assert!(run_all(&runs, &dir, 1, (0, 1), &|_, _| {}).is_empty());
        let after = std::fs::read(dir.join(&runs[0].dir).join("result.json")).unwrap();
        assert_eq!(before, after);
        let csv = summary_csv(&rows);
        assert_eq!(csv.lines().count(), runs.len() + 1);
        assert!(summary_table(&rows).contains("| maze | 1 | gene | 0.8 | 0 / 2 |"));
        let distances = start_distances(&dir, &rows).unwrap();
        let figures = plot_sweep(&dir, &spec(), &rows, &distances).unwrap();
        // The learning curves and episodes against p, each as PNG and SVG.
        assert_eq!(figures.len(), 4);
        assert!(figures.iter().all(|f| f.exists()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_gait_figure_is_drawn_for_maze_ant_only() {
        let dir = std::env::temp_dir().join(format!("gene-sweep-ant-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = SweepSpec {
            envs: vec![EnvKind::maze_ant()],
            methods: vec![MethodKind::None],
            seeds: 1,
            first_seed: 0,
            ps: vec![0.8],
            max_episodes: Some(2),
            k: None,
        };
        let runs = spec.runs();
        assert!(run_all(&runs, &dir, 1, (0, 1), &|_, _| {}).is_empty());
        let rows = summarize(&runs, &dir);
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
