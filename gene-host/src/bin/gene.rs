//! The `gene` command line: run one experiment (`gene run`), draw its figures (`gene plot`),
//! run many in parallel and summarise them (`gene sweep`).
//!
//! ```text
//! gene run --env maze --method gene --p 0.8 --seed 0 --out runs/maze__gene__0
//! gene plot runs/maze__gene__0
//! gene sweep --env maze --methods gene,none --seeds 5 --p 0.4,0.8 --jobs 2 --out runs/sweep
//! gene sweep --env maze --methods gene,none --seeds 5 --out /shared/sweep --emit slurm --tasks 4 --time 1:00:00
//! gene sweep --summarise /shared/sweep
//! ```
//!
//! Every flag is checked before anything is created or written.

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
    /// summary.csv, timings.csv, summary.md and the sweep's figures; or write a Slurm job
    /// array that runs them (--emit slurm), or only summarise (--summarise DIR).
    Sweep(Box<SweepArgs>),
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

/// A value of `p` (range-checked with the run's other settings), `-0` read as `0`: the same
/// probability, and so the same run directory.
/// `gene run`'s `p` unless `--p` is given.
const DEFAULT_P: f64 = 0.8;

fn p_arg(text: &str) -> Result<f64, String> {
    let p: f64 = text.parse().map_err(|e| format!("{e}"))?;
    Ok(p + 0.0)
}

/// A Go-Explore cell width, range-checked before it is rounded to `f32` (so that `1e-300` is
/// named as given, not as the 0 it rounds to).
fn cell_size_arg(text: &str) -> Result<f32, String> {
    let c: f64 = text.parse().map_err(|e| format!("{e}"))?;
    let range = gene_host::starts::CELL_SIZE_RANGE;
    if !(f64::from(*range.start())..=f64::from(*range.end())).contains(&c) {
        return Err(format!("{text} is outside [1e-6, 1]"));
    }
    Ok(c as f32)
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
    /// Probability of starting from a generated state, in [0, 1] (default 0.8). Methods that
    /// make no generated starts (none, rnd, her) record p = 0, as `gene sweep` does, so their
    /// runs are the sweep's; they refuse any other value.
    #[arg(long, value_parser = p_arg)]
    p: Option<f64>,
    /// Seed of everything random in the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Agents (Cooperative Navigation, 2..=4; default 2).
    #[arg(long)]
    agents: Option<usize>,
    /// Training-episode budget, at least 1 (default: the environment's).
    #[arg(long)]
    max_episodes: Option<usize>,
    /// Encoding dimension k of GENE's VAE, 1..=8 (default: 1; 5 for gene-high-dim).
    #[arg(long)]
    k: Option<usize>,
    /// Go-Explore's cell width per generator-slice component, in [1e-6, 1] (default: 1/8 on
    /// every environment).
    #[arg(long, value_parser = cell_size_arg)]
    cell_size: Option<f32>,
    /// Training episodes rolled out together with one policy copy, on env copies (PPO and
    /// TRPO envs; default 1: the sequential loop). Changes results; see --threads.
    #[arg(long, default_value_t = 1)]
    wave: usize,
    /// Evaluate from the initial state after every N-th training episode, N >= 1 (default 1).
    /// The task is solved at 10 consecutive successful evaluations.
    #[arg(long)]
    eval_every: Option<usize>,
    /// Threads stepping a wave's env copies (default 1). The results are the same bits
    /// whatever it is; `gene sweep --jobs` already runs whole runs in parallel.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Output directory (default: runs/{env}__{method}__{seed}).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// What `--emit` writes.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Emit {
    /// An `sbatch` job-array script, `{out}/sweep.sbatch`.
    Slurm,
}

#[derive(clap::Args)]
struct SweepArgs {
    /// Environment (its base learner: maze PPO, maze-ant TRPO, coop-nav MADDPG).
    #[arg(long, value_parser = env_arg, required_unless_present = "summarise")]
    env: Option<&'static EnvEntry>,
    /// Start-state methods, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "gene,none")]
    methods: Vec<MethodKind>,
    /// Number of seeds: first-seed..first-seed + N (N >= 1).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// The first seed (e.g. 1000 for a held-out range).
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Values of p, comma-separated, each in [0, 1] (ignored by `none`, `rnd` and `her`).
    #[arg(long, value_delimiter = ',', default_value = "0.8", value_parser = p_arg)]
    p: Vec<f64>,
    /// Agent counts for Cooperative Navigation, comma-separated (default 2).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<usize>>,
    /// Training-episode budget per run, at least 1 (default: the environment's).
    #[arg(long)]
    max_episodes: Option<usize>,
    /// Encoding dimension k of GENE's VAE, 1..=8 (default: 1; 5 for gene-high-dim).
    #[arg(long)]
    k: Option<usize>,
    /// Go-Explore's cell width per generator-slice component, in [1e-6, 1] (default: 1/8 on
    /// every environment).
    #[arg(long, value_parser = cell_size_arg)]
    cell_size: Option<f32>,
    /// Episodes per wave in every run (PPO and TRPO envs; default 1: the sequential loop;
    /// see `gene run --wave`). Each run steps its waves on one thread.
    #[arg(long, default_value_t = 1)]
    wave: usize,
    /// Evaluate from the initial state after every N-th training episode of every run, N >= 1
    /// (default 1; see `gene run --eval-every`).
    #[arg(long)]
    eval_every: Option<usize>,
    /// Parallel runs, at least 1 (default: the number of cores; with --emit, each task runs
    /// --cpus-per-task).
    #[arg(long, conflicts_with = "emit")]
    jobs: Option<usize>,
    /// Run only shard I of N (`I/N`, runs with index % N == I), e.g. one per batch job. With
    /// N > 1 no summary is written: run `gene sweep --summarise DIR` when every shard is done.
    #[arg(long, default_value = "0/1", conflicts_with = "emit")]
    shard: String,
    /// Output directory (one subdirectory per run).
    #[arg(long, default_value = "runs/sweep")]
    out: PathBuf,
    /// No progress bar (one line per finished run instead).
    #[arg(long)]
    quiet: bool,
    /// Run nothing: write summary.csv, timings.csv, summary.md and the figures of the sweep in
    /// DIR (its sweep.json) from the runs that are complete, and list the missing ones.
    #[arg(long, visible_alias = "summarize", value_name = "DIR", conflicts_with_all = [
        "env", "methods", "seeds", "first_seed", "p", "agents", "max_episodes", "k", "cell_size", "wave", "eval_every", "jobs", "shard", "out", "emit",
    ])]
    summarise: Option<PathBuf>,
    /// Run nothing: write a batch script that runs the sweep as a job array (`slurm`:
    /// `{out}/sweep.sbatch`, one array task per shard; submit it with `sbatch`).
    #[arg(long, value_enum)]
    emit: Option<Emit>,
    /// With --emit: array tasks (default: one per run).
    #[arg(long, requires = "emit")]
    tasks: Option<usize>,
    /// With --emit: CPUs per array task, and so runs at once per task.
    #[arg(long, requires = "emit", default_value_t = 1)]
    cpus_per_task: usize,
    /// With --emit: time limit per array task (Slurm's MM, HH:MM:SS, D-HH:MM, ...).
    #[arg(long, requires = "emit", required_if_eq("emit", "slurm"))]
    time: Option<String>,
    /// With --emit: each task's log (default: {out}/slurm/%A_%a.out; %A array job, %a task).
    #[arg(long, requires = "emit")]
    slurm_output: Option<PathBuf>,
    /// With --emit: the Slurm partition (default: the cluster's).
    #[arg(long, requires = "emit")]
    partition: Option<String>,
    /// With --emit: the job's name.
    #[arg(long, requires = "emit", default_value = "gene-sweep")]
    job_name: String,
}

fn main() -> Result<()> {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`gene sweep ... | head`) would
    // panic; the default action ends the process quietly, as for any Unix filter. Run records
    // are written atomically, so an interrupted sweep resumes.
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists; `SIG_DFL` is a valid
    // disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match Cli::parse().command {
        Command::Run(a) => run(a),
        Command::Sweep(a) => sweep(*a),
        Command::Plot { dir } => plot(&dir),
    }
}

fn sweep(a: SweepArgs) -> Result<()> {
    use gene_host::sweep::{
        RunStatus, SlurmOptions, prepare, read_sweep, run_all, shard_of, slurm_script, summarize,
        summary_table,
    };
    if let Some(dir) = &a.summarise {
        let spec = read_sweep(dir)
            .with_context(|| format!("{} is not a sweep's directory", dir.display()))?;
        return summarise(dir, &spec);
    }
    let spec = sweep_spec(&a)?;
    let shard = a
        .shard
        .split_once('/')
        .and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)))
        .filter(|&(i, n)| n > 0 && i < n)
        .with_context(|| format!("--shard {}: expected I/N with 0 <= I < N", a.shard))?;
    if a.jobs == Some(0) {
        bail!("--jobs 0: at least one run must run at a time");
    }
    if let Some(Emit::Slurm) = a.emit {
        // Checked before `prepare` creates anything; the paths it writes are absolute.
        let out =
            std::path::absolute(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
        let gene = std::env::current_exe().context("finding the gene binary")?;
        let output = match &a.slurm_output {
            Some(p) => {
                std::path::absolute(p).with_context(|| format!("--slurm-output {}", p.display()))?
            }
            None => out.join("slurm").join("%A_%a.out"),
        };
        let options = SlurmOptions {
            tasks: a.tasks.unwrap_or(spec.runs().len()),
            cpus_per_task: a.cpus_per_task,
            time: a.time.clone().unwrap_or_default(),
            output: output.clone(),
            partition: a.partition.clone(),
            job_name: a.job_name.clone(),
        };
        let script = slurm_script(&gene, &out, &spec, &options)?;
        prepare(&out, &spec)?;
        // Slurm does not create the directory of a task's log.
        if let Some(logs) = output
            .parent()
            .filter(|p| !p.to_string_lossy().contains('%'))
        {
            std::fs::create_dir_all(logs)
                .with_context(|| format!("creating {}", logs.display()))?;
        }
        let path = out.join("sweep.sbatch");
        std::fs::write(&path, script).with_context(|| format!("writing {}", path.display()))?;
        println!(
            "wrote {} ({} runs in {} array tasks); submit it with
  sbatch {}
and when every task has finished
  {} sweep --summarise {}",
            path.display(),
            spec.runs().len(),
            options.tasks,
            path.display(),
            gene.display(),
            out.display()
        );
        return Ok(());
    }
    let runs = prepare(&a.out, &spec)?;
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mine = shard_of(&runs, shard).len();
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
    let busy = std::sync::Mutex::new(Vec::new());
    let failures = run_all(&runs, &a.out, jobs, shard, &|run, result| {
        let what = match result {
            Ok(RunStatus::Ran {
                solved,
                replaced: None,
            }) => format!("ran ({})", solved_word(*solved)),
            Ok(RunStatus::Ran {
                solved,
                replaced: Some(why),
            }) => format!(
                "ran again ({}), its earlier record was incomplete: {why}",
                solved_word(*solved)
            ),
            Ok(RunStatus::Done { solved }) => format!("already done ({})", solved_word(*solved)),
            Ok(RunStatus::Busy) => {
                busy.lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(run.dir.clone());
                "running in another process: skipped".into()
            }
            Err(_) => "failed".into(),
        };
        if matches!(
            result,
            Ok(RunStatus::Ran { solved: true, .. } | RunStatus::Done { solved: true })
        ) {
            solved.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        if a.quiet {
            // From worker threads: a closed stdout must not panic one.
            use std::io::Write;
            let _ = writeln!(std::io::stdout().lock(), "{}: {what}", run.dir);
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
    let busy = busy.into_inner().unwrap_or_else(|p| p.into_inner());
    if !busy.is_empty() {
        eprintln!(
            "{} runs were running in another process: {}",
            busy.len(),
            busy.join(", ")
        );
    }
    if shard.1 > 1 {
        println!(
            "shard {}/{}: {mine} runs; when every shard is done: gene sweep --summarise {}",
            shard.0,
            shard.1,
            a.out.display()
        );
    } else {
        let summary = summarize(&runs, &a.out)?;
        for path in gene_host::sweep::write_summary(&a.out, &spec, &summary)? {
            println!("wrote {}", path.display());
        }
        print!("{}", summary_table(&summary.rows));
    }
    if !failures.is_empty() {
        bail!("{} of {} runs failed", failures.len(), mine);
    }
    Ok(())
}

/// The sweep that `a` asks for, checked ([`SweepSpec::validate`](gene_host::sweep::SweepSpec::validate)).
fn sweep_spec(a: &SweepArgs) -> Result<gene_host::sweep::SweepSpec> {
    let entry = a.env.context("--env is required")?;
    let envs = match &a.agents {
        Some(counts) => counts
            .iter()
            .map(|&n| env_kind(entry, Some(n)))
            .collect::<Result<Vec<_>>>()?,
        None => vec![env_kind(entry, None)?],
    };
    let spec = gene_host::sweep::SweepSpec {
        envs,
        methods: a.methods.clone(),
        seeds: a.seeds,
        first_seed: a.first_seed,
        ps: a.p.clone(),
        max_episodes: a.max_episodes,
        k: a.k,
        cell_size: a.cell_size,
        wave: a.wave,
        eval_every: a.eval_every,
    };
    spec.validate()?;
    Ok(spec)
}

fn solved_word(solved: bool) -> &'static str {
    if solved { "solved" } else { "not solved" }
}

/// `gene sweep --summarise DIR`.
fn summarise(dir: &Path, spec: &gene_host::sweep::SweepSpec) -> Result<()> {
    use gene_host::sweep::{summarize, summary_table, write_summary};
    spec.validate()
        .with_context(|| format!("{}", dir.join(gene_host::sweep::SWEEP_FILE).display()))?;
    let runs = spec.runs();
    let summary = summarize(&runs, dir)?;
    for path in write_summary(dir, spec, &summary)? {
        println!("wrote {}", path.display());
    }
    print!("{}", summary_table(&summary.rows));
    if summary.missing.is_empty() {
        println!("all {} runs complete", runs.len());
    } else {
        eprintln!(
            "{} of {} runs missing (no complete record yet):",
            summary.missing.len(),
            runs.len()
        );
        for dir in &summary.missing {
            eprintln!("  {dir}");
        }
    }
    Ok(())
}

/// The run `gene run` makes of its flags, every setting checked (nothing is created for a
/// refused one).
fn run_spec(a: &RunArgs) -> Result<RunSpec> {
    let env = env_kind(a.env, a.agents)?;
    let method = a.method;
    let mut spec = RunSpec::new(env, method, a.seed);
    spec.p = match (method.uses_p(), a.p) {
        (true, p) => p.unwrap_or(DEFAULT_P),
        (false, None | Some(0.0)) => 0.0,
        (false, Some(p)) => bail!(
            "--p {p}: {} makes no generated starts, so its runs have p = 0 (as in gene sweep)",
            method.name()
        ),
    };
    if let Some(k) = a.k {
        if !method.uses_k() {
            bail!(
                "--k is the encoding dimension of GENE's and Skew-Fit's VAE, which {} does not train",
                method.name()
            );
        }
        spec.k = k;
    }
    if a.cell_size.is_some() {
        // Checked with the other settings below (`check_run_spec`: Go-Explore's only).
        spec.cell_size = a.cell_size;
    }
    if let Some(n) = a.max_episodes {
        spec.loop_config.max_episodes = n;
    }
    spec.loop_config.wave = a.wave;
    if let Some(n) = a.eval_every {
        spec.loop_config.eval_every = n;
    }
    if !(1..=experiment::MAX_THREADS).contains(&a.threads) {
        bail!(
            "--threads {}: 1..={} threads step the envs",
            a.threads,
            experiment::MAX_THREADS
        );
    }
    gene_host::sweep::check_run_spec(&spec)?;
    Ok(spec)
}

fn run(a: RunArgs) -> Result<()> {
    // Every setting is checked before `--out` is created.
    let spec = run_spec(&a)?;
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from("runs").join(spec.name()));
    // The run directory's lock, as a sweep takes it: never write over a run being written.
    let Some(_lock) = gene_host::sweep::lock_run_dir(&out)
        .with_context(|| format!("locking {}", out.display()))?
    else {
        bail!(
            "{} is being written by another process (a sweep or another `gene run`); \
             wait for it or use another --out",
            out.display()
        );
    };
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
    let result = experiment::execute_on(&spec, a.threads, &mut |record, outcome, refits| {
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
    // The whole record is read and checked (result.json typed, every file it lists with its
    // size and digest, curve.csv and refits.json parsed) before any figure is written.
    experiment::RunRecord::read_verified(dir).with_context(|| {
        format!(
            "{} is not a complete run directory written by `gene run`",
            dir.display()
        )
    })?;
    for written in experiment::plot_run(dir)? {
        println!("wrote {}", written.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep_args(args: &[&str]) -> SweepArgs {
        let cli = Cli::try_parse_from([&["gene", "sweep"], args].concat()).unwrap();
        match cli.command {
            Command::Sweep(a) => *a,
            _ => unreachable!("parsed a sweep"),
        }
    }

    #[test]
    fn the_arguments_a_sweep_writes_into_its_batch_script_give_the_same_sweep() {
        for args in [
            &[
                "--env",
                "maze",
                "--methods",
                "gene,none",
                "--seeds",
                "2",
                "--max-episodes",
                "300",
            ][..],
            &[
                "--env",
                "coop-nav",
                "--agents",
                "2,3",
                "--methods",
                "gene,her",
                "--p",
                "0.4,0.8",
            ],
            &[
                "--env",
                "maze-ant",
                "--methods",
                "gene-high-dim",
                "--k",
                "3",
                "--seeds",
                "1",
            ],
            &[
                "--env",
                "coop-nav",
                "--agents",
                "2,3",
                "--seeds",
                "5",
                "--first-seed",
                "1000",
            ],
        ] {
            let spec = sweep_spec(&sweep_args(args)).unwrap();
            let again: Vec<String> = spec.cli_args();
            let again: Vec<&str> = again.iter().map(String::as_str).collect();
            assert_eq!(sweep_spec(&sweep_args(&again)).unwrap(), spec, "{again:?}");
        }
    }

    fn run_args(args: &[&str]) -> RunArgs {
        let cli = Cli::try_parse_from([&["gene", "run"], args].concat()).unwrap();
        match cli.command {
            Command::Run(a) => a,
            _ => unreachable!("parsed a run"),
        }
    }

    /// A method that makes no generated starts records p = 0, as the sweep's run of it does
    /// (so `gene run` makes the sweep's record), and refuses another p; the others take 0.8
    /// unless told.
    #[test]
    fn gene_run_gives_the_sweeps_p_and_refuses_a_p_where_there_are_no_starts() {
        let p = |args: &[&str]| run_spec(&run_args(args)).map(|s| s.p);
        assert_eq!(p(&["--env", "maze", "--method", "gene"]).unwrap(), 0.8);
        assert_eq!(
            p(&["--env", "maze", "--method", "gene", "--p", "0.3"]).unwrap(),
            0.3
        );
        for m in ["none", "rnd", "her"] {
            let env = if m == "her" { "coop-nav" } else { "maze" };
            assert_eq!(p(&["--env", env, "--method", m]).unwrap(), 0.0, "{m}");
            assert_eq!(
                p(&["--env", env, "--method", m, "--p=-0"]).unwrap(),
                0.0,
                "{m}"
            );
            let e = p(&["--env", env, "--method", m, "--p", "0.8"]).unwrap_err();
            assert!(
                e.to_string().contains("makes no generated starts"),
                "{m}: {e}"
            );
        }
        // The same spec as the sweep's run of it.
        let sweep = sweep_spec(&sweep_args(&[
            "--env",
            "maze",
            "--methods",
            "none,gene",
            "--seeds",
            "1",
        ]))
        .unwrap();
        let runs = sweep.runs();
        for (args, dir) in [
            (&["--env", "maze", "--method", "none"][..], "maze__none__0"),
            (
                &["--env", "maze", "--method", "gene"][..],
                "maze__gene__0__p0.8",
            ),
        ] {
            let run = runs.iter().find(|r| r.dir == dir).unwrap();
            assert_eq!(run_spec(&run_args(args)).unwrap(), run.spec, "{dir}");
        }
    }

    #[test]
    fn summarise_takes_no_other_sweep_flag_and_emit_needs_a_time_limit() {
        let parse = |args: &[&str]| Cli::try_parse_from([&["gene", "sweep"], args].concat());
        assert!(parse(&["--summarise", "d"]).is_ok());
        assert!(parse(&["--summarise", "d", "--seeds", "2"]).is_err());
        assert!(parse(&["--env", "maze", "--emit", "slurm"]).is_err());
        assert!(parse(&["--env", "maze", "--emit", "slurm", "--time", "10"]).is_ok());
        assert!(parse(&["--env", "maze", "--tasks", "2"]).is_err());
        assert!(parse(&["--methods", "gene"]).is_err());
    }

    #[test]
    fn a_cell_size_is_checked_as_given_and_minus_zero_is_zero() {
        let parse = |args: &[&str]| {
            Cli::try_parse_from([&["gene", "sweep", "--env", "maze"], args].concat())
                .map_err(|e| e.to_string())
        };
        let e = parse(&["--methods", "go-explore", "--cell-size", "1e-300"])
            .err()
            .unwrap();
        assert!(e.contains("1e-300 is outside [1e-6, 1]"), "{e}");
        for bad in ["0", "-0.1", "1.5", "NaN", "inf", "9e-7"] {
            let arg = format!("--cell-size={bad}");
            let e = parse(&["--methods", "go-explore", &arg]).err().unwrap();
            assert!(e.contains("is outside [1e-6, 1]"), "{bad}: {e}");
        }
        for good in ["1e-6", "0.125", "1"] {
            assert!(
                parse(&["--methods", "go-explore", "--cell-size", good]).is_ok(),
                "{good}"
            );
        }
        let a = sweep_args(&["--env", "maze", "--p=-0,0.5"]);
        assert!(a.p[0].is_sign_positive() && a.p[0] == 0.0);
        let dirs: Vec<String> = sweep_spec(&a)
            .unwrap()
            .runs()
            .into_iter()
            .map(|r| r.dir)
            .collect();
        assert!(dirs.contains(&"maze__gene__0__p0".to_string()), "{dirs:?}");
        // `0` and `-0` are one value of p.
        let e = sweep_spec(&sweep_args(&["--env", "maze", "--p=0,-0"])).unwrap_err();
        assert!(e.to_string().contains("`0` is listed twice"), "{e}");
    }
}
