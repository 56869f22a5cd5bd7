//! The `gene` command line: run one experiment (`gene run`), draw its figures (`gene plot`),
//! run many in parallel and summarise them (`gene sweep`).
//!
//! ```text
//! gene run --env maze --method gene --p 0.8 --seed 0 --out runs/maze__gene__0
//! gene plot runs/maze__gene__0
//! gene sweep --env maze --methods gene,none --seeds 5 --p 0.4,0.8 --jobs 2 --out runs/sweep
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use gene_host::experiment::{self, EnvEntry, EnvKind, MethodKind, RunSpec, registry};

#[derive(Parser)]
#[command(
    name = "gene",
    version,
    about = "GENE: generative exploration and exploitation for sparse-reward RL"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train one base learner on one environment with one start-state method.
    Run(RunArgs),
    /// Run methods × seeds × p (× agent counts) in parallel, one directory per run, then write
    /// summary.csv, summary.md and the sweep's figures.
    Sweep(SweepArgs),
    /// Draw a run's figures as PNG and SVG (learning curve; when GENE refitted, generated starts
    /// and f0/f1/f).
    Plot {
        /// A directory written by `gene run`.
        dir: PathBuf,
    },
}

/// `--env`: a name of the environment registry.
fn env_arg(name: &str) -> Result<&'static EnvEntry, String> {
    registry::lookup(name).map_err(|e| e.to_string())
}

/// The environment of `entry` with `agents` (for a multi-agent one; its default if `None`).
fn env_kind(entry: &'static EnvEntry, agents: Option<usize>) -> Result<EnvKind> {
    Ok(EnvKind::new(entry.name, agents)?)
}

#[derive(clap::Args)]
struct RunArgs {
    /// Environment (its base learner: maze PPO, maze-ant TRPO, coop-nav MADDPG).
    #[arg(long, value_parser = env_arg)]
    env: &'static EnvEntry,
    /// Start-state method.
    #[arg(long, value_enum, default_value = "gene")]
    method: MethodKind,
    /// Probability of starting from a generated state.
    #[arg(long, default_value_t = 0.8)]
    p: f64,
    /// Seed of everything random in the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Agents (Cooperative Navigation, 2..=4; default 2).
    #[arg(long)]
    agents: Option<usize>,
    /// Training-episode budget (default: the environment's).
    #[arg(long)]
    max_episodes: Option<usize>,
    /// Encoding dimension k of GENE's VAE (default: 1; 5 for gene-high-dim).
    #[arg(long)]
    k: Option<usize>,
    /// Output directory (default: runs/{env}__{method}__{seed}).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct SweepArgs {
    /// Environment (its base learner: maze PPO, maze-ant TRPO, coop-nav MADDPG).
    #[arg(long, value_parser = env_arg)]
    env: &'static EnvEntry,
    /// Start-state methods, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "gene,none")]
    methods: Vec<MethodKind>,
    /// Number of seeds: first-seed..first-seed + N.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// The first seed (e.g. 1000 for a held-out range).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Values of p, comma-separated (ignored by `none`, `rnd` and `her`).
    #[arg(long, value_delimiter = ',', default_value = "0.8")]
    p: Vec<f64>,
    /// Agent counts for Cooperative Navigation, comma-separated (default 2).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<usize>>,
    /// Training-episode budget per run (default: the environment's).
    #[arg(long)]
    max_episodes: Option<usize>,
    /// Encoding dimension k of GENE's VAE (default: 1; 5 for gene-high-dim).
    #[arg(long)]
    k: Option<usize>,
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only shard I of N (`I/N`, runs with index % N == I), e.g. one per batch job; the
    /// summary then covers every run already present under --out.
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// Output directory (one subdirectory per run).
    #[arg(long, default_value = "runs/sweep")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Run(a) => run(a),
        Command::Sweep(a) => sweep(a),
        Command::Plot { dir } => plot(&dir),
    }
}

fn sweep(a: SweepArgs) -> Result<()> {
    use gene_host::sweep::{
        SweepSpec, plot_sweep, run_all, start_distances, start_distances_csv, summarize,
        summary_csv, summary_table,
    };
    let shard = a
        .shard
        .split_once('/')
        .and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)))
        .filter(|&(i, n)| n > 0 && i < n)
        .with_context(|| format!("--shard {}: expected I/N with 0 <= I < N", a.shard))?;
    if a.p.iter().any(|p| !(0.0..=1.0).contains(p)) {
        bail!("--p values must lie in [0, 1]");
    }
    let envs = match &a.agents {
        Some(counts) => counts
            .iter()
            .map(|&n| env_kind(a.env, Some(n)))
            .collect::<Result<Vec<_>>>()?,
        None => vec![env_kind(a.env, None)?],
    };
    let spec = SweepSpec {
        envs,
        methods: a.methods.clone(),
        seeds: a.seeds,
        first_seed: a.first_seed,
        ps: a.p.clone(),
        max_episodes: a.max_episodes,
        k: a.k,
    };
    let runs = spec.runs();
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mine = runs
        .iter()
        .enumerate()
        .filter(|(i, _)| i % shard.1 == shard.0)
        .count();
    let bar = indicatif::ProgressBar::new(mine as u64);
    if a.quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} runs {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let solved = std::sync::atomic::AtomicUsize::new(0);
    let failures = run_all(&runs, &a.out, jobs, shard, &|run, result| {
        if matches!(result, Ok(true)) {
            solved.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        bar.inc(1);
        bar.set_message(format!(
            "| solved {} | last {}",
            solved.load(std::sync::atomic::Ordering::Relaxed),
            run.dir
        ));
    });
    bar.finish();
    for (dir, e) in &failures {
        eprintln!("{dir}: failed: {e}");
    }
    let rows = summarize(&runs, &a.out);
    let write = |name: &str, text: String| {
        let path = a.out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
        anyhow::Ok(())
    };
    write("summary.csv", summary_csv(&rows))?;
    write("summary.md", summary_table(&rows))?;
    let distances = start_distances(&a.out, &rows)?;
    if !distances.is_empty() {
        write("start_distances.csv", start_distances_csv(&distances))?;
    }
    for path in plot_sweep(&a.out, &spec, &rows, &distances)? {
        println!("wrote {}", path.display());
    }
    print!("{}", summary_table(&rows));
    if !failures.is_empty() {
        bail!("{} of {} runs failed", failures.len(), mine);
    }
    Ok(())
}

fn run(a: RunArgs) -> Result<()> {
    let env = env_kind(a.env, a.agents)?;
    let method = a.method;
    let mut spec = RunSpec::new(env, method, a.seed);
    spec.p = a.p;
    if let Some(k) = a.k {
        spec.k = k;
    }
    if let Some(n) = a.max_episodes {
        spec.loop_config.max_episodes = n;
    }
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from("runs").join(spec.name()));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let bar = (!a.quiet).then(|| {
        let bar = indicatif::ProgressBar::new(spec.loop_config.max_episodes as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} episodes {msg}",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        bar
    });
    let started = Instant::now();
    let result = experiment::execute(&spec, &mut |record, outcome, refits| {
        if let Some(bar) = &bar {
            let recent = &outcome.episodes[outcome.episodes.len().saturating_sub(100)..];
            let rate =
                recent.iter().filter(|e| e.success).count() as f64 / recent.len().max(1) as f64;
            let evals = recent
                .iter()
                .filter(|e| e.eval_success == Some(true))
                .count();
            bar.set_position(record.episode as u64);
            bar.set_message(format!(
                "| success {:.0}% | eval ok {evals}/100 | refits {refits}",
                100.0 * rate
            ));
        }
    })?;
    if let Some(bar) = &bar {
        bar.finish();
    }
    experiment::write_results(&out, &spec, &result, started.elapsed())?;
    match result.outcome.episodes_to_solve {
        Some(n) => println!(
            "{}: solved after {n} training episodes ({:.1} s); results in {}",
            spec.name(),
            started.elapsed().as_secs_f64(),
            out.display()
        ),
        None => println!(
            "{}: not solved within {} episodes ({:.1} s); results in {}",
            spec.name(),
            result.outcome.episodes.len(),
            started.elapsed().as_secs_f64(),
            out.display()
        ),
    }
    Ok(())
}

fn plot(dir: &Path) -> Result<()> {
    if !dir.join("result.json").exists() {
        bail!(
            "{} has no result.json: give a directory written by `gene run`",
            dir.display()
        );
    }
    for written in experiment::plot_run(dir)? {
        println!("wrote {}", written.display());
    }
    Ok(())
}
