//! A sweep killed with SIGKILL at random points, many times, always resumes to the same
//! `summary.csv` (and the same per-run curves) as one that was never interrupted (issue 15).
//!
//! The sweep is small (3 methods × 2 seeds × 30 Maze episodes) so that a kill often lands
//! while records are being written, not only while runs train. After every kill, every run
//! directory that holds a `result.json` must be a complete run ([`RunRecord::read_verified`]):
//! the completeness marker never stands over files of another or an unfinished attempt.
//! The kill delays come from a seeded generator, so the schedule is the same on every
//! machine (what the sweep has reached at each kill still depends on the machine's speed).
#![cfg(feature = "lab")]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gene_host::experiment::RunRecord;
use rand_core::{RngCore, SeedableRng};

/// Kills per test run.
const KILLS: usize = 30;

fn gene_sweep(out: &Path, jobs: usize) -> Command {
    let jobs = jobs.to_string();
    sweep_of(
        out,
        &[
            "--methods",
            "gene,demonstration,none",
            "--seeds",
            "2",
            "--jobs",
            &jobs,
        ],
    )
}

/// `gene sweep` of 30-episode Maze runs into `out` with the given methods, seeds and jobs,
/// quiet, stdout discarded and stderr piped.
fn sweep_of(out: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gene"));
    c.args(["sweep", "--env", "maze", "--max-episodes", "30", "--quiet"])
        .args(args)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("RUST_BACKTRACE", "0");
    c
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gene-kill-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The run directories under `out` (those named like runs).
fn run_dirs(out: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Vec::new();
    };
    let mut dirs: Vec<PathBuf> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir() && p.file_name().unwrap().to_string_lossy().contains("__"))
        .collect();
    dirs.sort();
    dirs
}

fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|es| {
            es.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The names of the temporary files under `out` and its run directories.
fn temporaries(out: &Path) -> Vec<String> {
    let mut found = Vec::new();
    for dir in std::iter::once(out.to_path_buf()).chain(run_dirs(out)) {
        for n in names(&dir).into_iter().filter(|n| n.contains(".tmp.")) {
            found.push(format!("{}/{n}", dir.display()));
        }
    }
    found
}

#[test]
fn a_sweep_killed_at_random_points_resumes_to_the_same_summary() {
    let reference = temp_dir("reference");
    let started = Instant::now();
    let out = gene_sweep(&reference, 2).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Kills land anywhere in one uninterrupted sweep's time.
    let span = started.elapsed();
    let expected = std::fs::read_to_string(reference.join("summary.csv")).unwrap();
    let runs = run_dirs(&reference);
    assert_eq!(runs.len(), 6);

    let dir = temp_dir("killed");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(15);
    let (mut kills, mut rounds, mut mid_run, mut mid_write) = (0, 0, 0, 0);
    // Rounds: a fresh sweep killed again and again until a resume finishes on its own.
    while kills < KILLS {
        rounds += 1;
        let _ = std::fs::remove_dir_all(&dir);
        loop {
            let jobs = 1 + (rng.next_u64() % 2) as usize;
            let delay = span.mul_f64((rng.next_u64() % 10_000) as f64 / 10_000.0);
            let before = temporaries(&dir);
            let mut child = gene_sweep(&dir, jobs).spawn().unwrap();
            let deadline = Instant::now() + delay;
            let mut status = None;
            while status.is_none() && Instant::now() < deadline {
                status = child.try_wait().unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            if let Some(s) = status {
                let mut stderr = String::new();
                std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr)
                    .unwrap();
                assert!(s.success(), "a resumed sweep failed: {stderr}");
                break;
            }
            child.kill().unwrap(); // SIGKILL
            child.wait().unwrap();
            kills += 1;
            // Whatever the kill interrupted, a result.json only ever marks a complete run.
            let mut cut_write = temporaries(&dir).iter().any(|t| !before.contains(t));
            for run in run_dirs(&dir) {
                let files = names(&run);
                if files.iter().any(|n| n == "result.json") {
                    if let Err(e) = RunRecord::read_verified(&run) {
                        panic!(
                            "after kill {kills}: {} is marked complete but: {e}",
                            run.display()
                        );
                    }
                } else {
                    mid_run += 1;
                    cut_write |= files.iter().any(|n| n != "lock");
                }
            }
            mid_write += usize::from(cut_write);
        }
        let summary = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
        assert_eq!(summary, expected, "round {rounds}");
        for run in &runs {
            let name = run.file_name().unwrap();
            for file in ["curve.csv", "refits.json"] {
                assert_eq!(
                    std::fs::read(run.join(file)).unwrap(),
                    std::fs::read(dir.join(name).join(file)).unwrap(),
                    "round {rounds}: {}/{file}",
                    name.to_string_lossy()
                );
            }
        }
    }
    eprintln!(
        "{kills} kills over {rounds} sweeps (an uninterrupted one: {:.2} s): {mid_run} runs \
         were cut short, {mid_write} kills cut a write (a temporary file or a run's first \
         files left behind); every sweep resumed to the same summary.csv",
        span.as_secs_f64()
    );
    // The kills did interrupt runs, so the resumes had work to redo.
    assert!(mid_run > 0, "no kill interrupted a run");
    std::fs::remove_dir_all(&reference).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `gene sweep ... | head -1`: printing the summary into a pipe its reader has closed ends the
/// process by SIGPIPE's default action, without a panic (Rust ignores SIGPIPE by default, so
/// the print used to panic with "failed printing to stdout: Broken pipe").
#[cfg(unix)]
#[test]
fn a_closed_stdout_pipe_ends_the_cli_quietly() {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt;
    let dir = temp_dir("pipe");
    let sweep = |dir: &Path| sweep_of(dir, &["--methods", "none", "--seeds", "1"]);
    // A finished sweep first: a resume then only prints its summary table.
    assert!(sweep(&dir).status().unwrap().success());
    let mut child = sweep(&dir).stdout(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        status.success() || status.signal() == Some(libc::SIGPIPE),
        "{status:?}: {stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
