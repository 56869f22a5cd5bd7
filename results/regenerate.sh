#!/bin/sh
# Reruns the sweeps behind README's claims table ("The paper's claims, rerun") and rewrites
# results/{maze,coop-nav,coop-nav-heldout,maze-ant}: summary.csv, summary.md and the figures.
# Run from the repository root. A run whose record is complete and verified (result.json, the
# completeness marker, lists every other file's size and digest) is read back, not rerun; an
# incomplete one is rerun, and a complete one made with other settings is refused with a
# message, so an interrupted run resumes. About 3 h with 2 jobs on a 2-core machine (the
# held-out Coop. Nav. sweep alone about 110 min). results/coop-nav and results/maze-ant are the
# tuning seeds' (0-4) figures of the tasks before issues 14 and 13: README marks them stale.
#   JOBS=N   parallel runs (default: all cores)
#   GENE=... the gene binary (default: built here in release mode)
set -eu
if [ -z "${GENE:-}" ]; then
    cargo build --release -q -p gene-host --bin gene
    GENE=target/release/gene
fi
JOBS=${JOBS:-$(nproc)}
"$GENE" sweep --env maze --methods gene,gene-e,uniform,history,demonstration,rcg,rnd,goal-gan,none \
    --seeds 5 --p 0.2,0.4,0.6,0.8,1.0 --jobs "$JOBS" --out results/maze
"$GENE" sweep --env coop-nav --agents 2,3,4 --methods gene,uniform,rcg,demonstration,her,none \
    --seeds 5 --p 0.8 --jobs "$JOBS" --out results/coop-nav
"$GENE" sweep --env coop-nav --agents 2,3,4 --methods gene,uniform,rcg,demonstration,her,none \
    --first-seed 1000 --seeds 5 --p 0.8 --jobs "$JOBS" --out results/coop-nav-heldout
"$GENE" sweep --env maze-ant --methods gene,gene-high-dim,uniform,rcg,goal-gan,none \
    --seeds 5 --p 0.8 --max-episodes 500 --jobs "$JOBS" --out results/maze-ant
