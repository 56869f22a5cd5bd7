//! Whole runs reproduce bit for bit from their seed: environment, learner, GENE (VAE training,
//! KDE, rejection sampling, decoding) and the runner together.

use gene_host::experiment::{EnvKind, MethodKind, RunResult, RunSpec, execute};

fn run(seed: u64) -> RunResult {
    // Cooperative Navigation, 2 agents: GENE refits after episode 400 (T = 400).
    let mut spec = RunSpec::new(EnvKind::coop_nav(2), MethodKind::Gene, seed);
    spec.loop_config.max_episodes = 420;
    spec.loop_config.stop_when_solved = false;
    execute(&spec, &mut |_, _, _| {}).expect("the run completes")
}

fn bits(r: &RunResult) -> Vec<u32> {
    r.refits
        .iter()
        .flat_map(|f| f.starts.iter().flatten().map(|v| v.to_bits()))
        .collect()
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a.refits.len(), 1, "one refit at episode 400");
    assert_eq!(
        a.outcome.episodes, b.outcome.episodes,
        "identical per-episode records"
    );
    assert_eq!(bits(&a), bits(&b), "bit-identical generated start states");
    assert!(
        a.outcome.episodes[400..].iter().any(|e| e.generated_start),
        "generated starts are used after the refit"
    );
    assert_ne!(bits(&a), bits(&c), "another seed generates other states");
}
