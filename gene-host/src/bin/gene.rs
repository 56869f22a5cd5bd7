//! The `gene` command line: run one experiment (`gene run`), draw its figures (`gene plot`).
//!
//! ```text
//! gene run --env maze --method gene --p 0.8 --seed 0 --out runs/maze__gene__0
//! gene plot runs/maze__gene__0
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use gene_host::experiment::{self, EnvKind, MethodKind, RunSpec};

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
    /// Draw a run's figures (learning curve; for the Maze, generated starts and f0/f1/f).
    Plot {
        /// A directory written by `gene run`.
        dir: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum EnvArg {
    Maze,
    MazeAnt,
    CoopNav,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    Gene,
    GeneE,
    None,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Environment (its base learner: maze PPO, maze-ant TRPO, coop-nav MADDPG).
    #[arg(long, value_enum)]
    env: EnvArg,
    /// Start-state method.
    #[arg(long, value_enum, default_value = "gene")]
    method: MethodArg,
    /// Probability of starting from a generated state.
    #[arg(long, default_value_t = 0.8)]
    p: f64,
    /// Seed of everything random in the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Agents (Cooperative Navigation, 2..=4).
    #[arg(long, default_value_t = 2)]
    agents: usize,
    /// Training-episode budget (default: the environment's).
    #[arg(long)]
    max_episodes: Option<usize>,
    /// Encoding dimension k of GENE's VAE.
    #[arg(long, default_value_t = 1)]
    k: usize,
    /// Output directory (default: runs/{env}__{method}__{seed}).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Run(a) => run(a),
        Command::Plot { dir } => plot(&dir),
    }
}

fn run(a: RunArgs) -> Result<()> {
    let env = match a.env {
        EnvArg::Maze => EnvKind::Maze,
        EnvArg::MazeAnt => EnvKind::MazeAnt,
        EnvArg::CoopNav => EnvKind::CoopNav { agents: a.agents },
    };
    let method = match a.method {
        MethodArg::Gene => MethodKind::Gene,
        MethodArg::GeneE => MethodKind::GeneE,
        MethodArg::None => MethodKind::None,
    };
    let mut spec = RunSpec::new(env, method, a.seed);
    spec.p = a.p;
    spec.k = a.k;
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
