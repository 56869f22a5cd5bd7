//! Builds the C tests (`tests/c/`) and the C++ ODE client (`tests/cpp/`) against the staticlib
//! cargo built for this test run and `include/gene.h`, and runs them under AddressSanitizer and
//! UndefinedBehaviorSanitizer. Needs a C/C++ compiler with the sanitizers (gcc or clang) and, for
//! the client, ODE (`apt-get install -y libode-dev`); a missing one is a failure, not a skip.

use std::path::{Path, PathBuf};
use std::process::Command;

const SANITIZE: &[&str] = &[
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
    "-g",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `target/<profile>`: this test binary lives in its `deps/`.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent()
        .and_then(Path::parent)
        .expect("test binary is in target/<profile>/deps")
        .to_path_buf()
}

/// The gene-ffi staticlib of this build: cargo compiles the library (all its crate types at
/// once) before this test, so the newest `libgene_ffi*.a` in `target/<profile>` is current.
fn staticlib() -> PathBuf {
    let dir = profile_dir();
    let mut found: Vec<(std::time::SystemTime, PathBuf)> = [dir.clone(), dir.join("deps")]
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libgene_ffi") && n.ends_with(".a"))
        })
        .filter_map(|p| Some((p.metadata().ok()?.modified().ok()?, p)))
        .collect();
    found.sort();
    found
        .pop()
        .map(|(_, p)| p)
        .unwrap_or_else(|| panic!("no libgene_ffi*.a under {}", dir.display()))
}

fn out_dir() -> PathBuf {
    let d = profile_dir().join("gene-ffi-client-tests");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(cmd: &mut Command) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("$ {cmd:?}\n{stdout}{stderr}");
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    stdout
}

/// Link flags of the Rust staticlib on Linux.
const RUST_LIBS: &[&str] = &["-lpthread", "-ldl", "-lm"];

fn compiler(var: &str, default: &str) -> Command {
    Command::new(std::env::var(var).unwrap_or_else(|_| default.to_string()))
}

#[test]
fn c_tests_pass_under_asan_and_ubsan() {
    let exe = out_dir().join("gene_c_tests");
    let mut cc = compiler("CC", "cc");
    cc.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1"])
        .args(SANITIZE)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/c/test_gene.c"))
        .arg(staticlib())
        .args(RUST_LIBS)
        .arg("-o")
        .arg(&exe);
    run(&mut cc);
    let stdout = run(Command::new(&exe).env("ASAN_OPTIONS", "detect_leaks=1"));
    assert!(stdout.contains(" C tests passed"), "{stdout}");
    assert!(!stdout.contains("FAIL"), "{stdout}");
}

/// One value of the client's `key value` summary lines.
fn field(summary: &str, key: &str) -> f64 {
    summary
        .lines()
        .find_map(|l| l.strip_prefix(key).and_then(|v| v.strip_prefix(' ')))
        .unwrap_or_else(|| panic!("no `{key}` in:\n{summary}"))
        .trim()
        .parse()
        .unwrap()
}

fn pkg_config_ode() -> Vec<String> {
    let out = Command::new("pkg-config")
        .args(["--cflags", "--libs", "ode"])
        .output()
        .expect("pkg-config is needed for the ODE client (apt-get install -y pkg-config)");
    assert!(
        out.status.success(),
        "ODE not found by pkg-config: apt-get install -y libode-dev ({})",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .split_whitespace()
        .map(str::to_string)
        .collect()
}

#[test]
fn ode_client_starts_inside_the_arena_counts_refusals_and_reruns_identically() {
    let dir = out_dir();
    let exe = dir.join("arena_client");
    let mut cxx = compiler("CXX", "c++");
    cxx.args(["-std=c++17", "-Wall", "-Wextra", "-Werror", "-O1"])
        .args(SANITIZE)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/cpp/arena_client.cpp"))
        .arg(staticlib())
        .args(pkg_config_ode())
        .args(RUST_LIBS)
        .arg("-o")
        .arg(&exe);
    run(&mut cxx);
    let client = |seed: &str, name: &str| {
        let path = dir.join(name);
        let summary = run(Command::new(&exe).arg(seed).arg(&path));
        (summary, std::fs::read(&path).unwrap())
    };
    let (summary, first) = client("7", "arena_seed7_a.txt");
    let (summary_again, again) = client("7", "arena_seed7_b.txt");
    let (_, other) = client("8", "arena_seed8.txt");

    // Every generated start handed out lies in the arena's free space (inside the walls, outside
    // the obstacle): the client checks each one against the geometry and counts them.
    let generated = field(&summary, "generated_starts");
    assert!(generated > 100.0, "{summary}");
    assert_eq!(field(&summary, "generated_in_free_space"), generated);
    // The validity callback refused decoded states inside the obstacle or outside the walls, and
    // the library counted exactly the refusals the client saw.
    let refused = field(&summary, "library_refused");
    assert!(refused > 0.0, "{summary}");
    assert_eq!(field(&summary, "callback_refused"), refused);
    assert!(field(&summary, "library_checked") >= refused);
    assert!(field(&summary, "refits") >= 5.0);
    // GENE's starts lead to successes the initial state alone rarely gives.
    assert!(field(&summary, "successes") > 0.0);
    // Same seed: byte-identical episode logs (starts, outcomes, counts); another seed differs.
    assert!(first == again, "rerun with seed 7 differs");
    assert_eq!(summary, summary_again);
    assert!(first != other, "seed 8 gave the same log as seed 7");
}

/// The 15-line example of `gene-ffi/README.md` compiles warning-free and runs clean.
#[test]
fn readme_example_builds_and_runs() {
    let exe = out_dir().join("readme_example");
    let mut cc = compiler("CC", "cc");
    cc.args(["-std=c99", "-Wall", "-Wextra", "-Werror"])
        .args(SANITIZE)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/c/readme_example.c"))
        .arg(staticlib())
        .args(RUST_LIBS)
        .arg("-o")
        .arg(&exe);
    run(&mut cc);
    let stdout = run(&mut Command::new(&exe));
    assert_eq!(stdout.trim(), "5 refits, 20 start states");
    let readme = std::fs::read_to_string(root().join("gene-ffi/README.md")).unwrap();
    let example = std::fs::read_to_string(root().join("tests/c/readme_example.c")).unwrap();
    assert!(
        readme.contains(&example),
        "gene-ffi/README.md must quote tests/c/readme_example.c verbatim"
    );
}
