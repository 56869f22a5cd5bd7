#!/usr/bin/env bash
# Checks that a refactor changed no behaviour: runs the same small set of runs with two `gene`
# binaries (e.g. one built from main in a worktree, one from the working tree) and compares
# their curve.csv byte for byte.
#
#   git worktree add /tmp/base main && (cd /tmp/base && cargo build --release --bin gene)
#   cargo build --release --bin gene
#   tests/scripts/same_behaviour.sh /tmp/base/target/release/gene target/release/gene
#
# The set: seed 0 of every method on the Maze, one Cooperative Navigation run (GENE, N = 2,
# 500 episodes: one refit) and two short Maze Ant runs (GENE and GENE high-dim, 120 episodes:
# one refit each). OUT (default /tmp/same_behaviour) keeps both sets of run directories.
set -euo pipefail
base=${1:?usage: same_behaviour.sh BASE_GENE NEW_GENE}
new=${2:?usage: same_behaviour.sh BASE_GENE NEW_GENE}
out=${OUT:-/tmp/same_behaviour}
jobs=${JOBS:-2}
rm -rf "$out"; mkdir -p "$out/base" "$out/new"
runs=()
for m in gene gene-e none uniform history demonstration rcg rnd goal-gan; do
  runs+=("--env maze --method $m --seed 0")
done
runs+=("--env coop-nav --agents 2 --method gene --seed 0 --max-episodes 500")
runs+=("--env maze-ant --method gene --seed 0 --max-episodes 120")
runs+=("--env maze-ant --method gene-high-dim --seed 0 --max-episodes 120")
one() { # bin side args...
  local bin=$1 side=$2; shift 2
  local name; name=$(echo "$*" | tr ' ' '_' | tr -d -- '-')
  "$bin" run "$@" --quiet --out "$out/$side/$name" >"$out/$side/$name.log" 2>&1 ||
    echo "exit $?" >>"$out/$side/$name.log"
}
export -f one; export out
for r in "${runs[@]}"; do
  printf '%s\0%s\0%s\0' "$base" base "$r"
  printf '%s\0%s\0%s\0' "$new" new "$r"
done | xargs -0 -n 3 -P "$jobs" bash -c 'one "$0" "$1" $2'
fail=0
for r in "${runs[@]}"; do
  name=$(echo "$r" | tr ' ' '_' | tr -d -- '-')
  if cmp -s "$out/base/$name/curve.csv" "$out/new/$name/curve.csv"; then
    printf 'same    %s (%s lines)\n' "$r" "$(wc -l <"$out/new/$name/curve.csv")"
  else
    printf 'DIFFER  %s\n' "$r"; fail=1
  fi
done
exit $fail
