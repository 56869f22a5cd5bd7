//! Build provenance for run records (`experiment::record::BuildInfo`): the git commit the
//! crate is built from and whether tracked files differed from it, the target triple and the
//! profile, passed to the crate as `GENE_BUILD_*` environment variables.
//!
//! The commit comes from `git` in the crate's directory; outside a git checkout (a crate
//! tarball, a Python sdist) or without `git`, it is left out and records say `null`. The
//! script reruns when HEAD, the branch it points to, the index or any source the binary is
//! built from changes, so the dirty flag follows edits that are not yet staged.

use std::path::{Path, PathBuf};
use std::process::Command;

/// `git args…` in `dir`: its trimmed standard output, if it ran and succeeded.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    Some(String::from_utf8(out.stdout).ok()?.trim().to_string())
}

fn main() {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let workspace = manifest.parent().unwrap_or(&manifest).to_path_buf();
    for name in ["TARGET", "PROFILE"] {
        let value = std::env::var(name).unwrap_or_default();
        println!("cargo:rustc-env=GENE_BUILD_{name}={value}");
    }
    // What the binary is built from: a change there may make the tree dirty.
    println!("cargo:rerun-if-changed=build.rs");
    for source in [
        manifest.join("src"),
        manifest.join("Cargo.toml"),
        workspace.join("gene-core/src"),
        workspace.join("gene-core/Cargo.toml"),
        workspace.join("Cargo.toml"),
        workspace.join("Cargo.lock"),
    ] {
        if source.exists() {
            println!("cargo:rerun-if-changed={}", source.display());
        }
    }
    let Some(commit) = git(&manifest, &["rev-parse", "--verify", "HEAD"]) else {
        return;
    };
    if commit.len() != 40 || !commit.bytes().all(|b| b.is_ascii_hexdigit()) {
        return;
    }
    // HEAD, the branch it names (loose or packed) and the index: a commit, checkout or `git
    // add` reruns the script. Only existing paths (cargo reruns every build for a missing one).
    let mut watched = vec!["HEAD".to_string(), "index".into(), "packed-refs".into()];
    if let Some(branch) = git(&manifest, &["symbolic-ref", "-q", "HEAD"]) {
        watched.push(branch);
    }
    for name in watched {
        if let Some(path) = git(&manifest, &["rev-parse", "--git-path", &name]) {
            let path = manifest.join(path);
            if path.exists() {
                println!("cargo:rerun-if-changed={}", path.display());
            }
        }
    }
    // Tracked files of the sources above that differ from HEAD (untracked ones are not built
    // from). `--no-optional-locks`: `status` must not refresh the index, which is watched.
    let dirty = git(
        &manifest,
        &[
            "--no-optional-locks",
            "status",
            "--porcelain",
            "--untracked-files=no",
            "--",
            ".",
            "../gene-core",
            "../Cargo.toml",
            "../Cargo.lock",
        ],
    )
    .is_none_or(|s| !s.is_empty());
    println!("cargo:rustc-env=GENE_BUILD_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=GENE_BUILD_GIT_DIRTY={dirty}");
}
