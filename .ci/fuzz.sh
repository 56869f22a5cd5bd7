#!/usr/bin/env bash
# Fuzzing and Miri on a pinned nightly (issue 15): a short libFuzzer + AddressSanitizer run of
# each cargo-fuzz target in fuzz/, and Miri over gene-core's buffer, model, sampling and
# generator tests (while the fuzz targets build). Longer fuzz runs: README, "Fuzzing and Miri".
#   GENE_FUZZ_SECONDS  seconds per target (default 20)
set -euo pipefail
cd "$(dirname "$0")/.."

NIGHTLY=nightly-2026-11-11
FUZZ_SECONDS="${GENE_FUZZ_SECONDS:-20}"

rustup toolchain list | grep -q "^$NIGHTLY" ||
    rustup toolchain install "$NIGHTLY" --profile minimal --component miri,rust-src
rustup component list --toolchain "$NIGHTLY" --installed | grep -q '^miri' ||
    rustup component add --toolchain "$NIGHTLY" miri rust-src
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --version 0.13.2 --locked

# Miri starts first, in the background, and the fuzz targets build beside it: the build's last
# crates compile one codegen unit each (cargo fuzz's default), which leaves a core idle that
# Miri's interpreter takes. The fuzz runs wait for Miri, so that each has a core to itself.
echo "-- Miri: gene-core's buffer, model, sampling and generator tests, in two processes"
# libm's x86 `sqrt` is inline assembly, which Miri cannot run: the soft-float path instead
# (correctly rounded either way, so the tests' results do not change).
# Miri interprets on one thread, so the tests run in two halves side by side (191 and 203 s by
# Miri's virtual clock, which counts work interpreted; about 5 min of CPU in all), each with its
# own target directory: a cargo process holds its build directory's lock while its tests run.
# The first half names three tests and the second skips them, so a renamed test falls to the
# second half and still runs.
first=(generator::tests::same_seed_same_bits
    generator::tests::with_successes_states_go_where_f0_and_f1_balance
    generator::tests::a_decoder_that_overflows_is_an_error_not_infinite_states)
skips=()
for t in "${first[@]}"; do skips+=(--skip "$t"); done
run_miri() {
    cargo "+$NIGHTLY" miri test -p gene-core --features libm/force-soft-floats --lib -- "$@"
}
# The sysroot once, before the two processes would both build it.
cargo "+$NIGHTLY" miri setup
logs="$(mktemp -d)"
run_miri "${first[@]}" >"$logs/a" 2>&1 &
a=$!
CARGO_TARGET_DIR="$PWD/target/miri-second-half" run_miri buffer:: model:: sampling:: generator:: \
    "${skips[@]}" >"$logs/b" 2>&1 &
b=$!
# A failed build below ends the script: the Miri processes (cargo, cargo-miri, miri) go with it.
kill_tree() {
    local child
    for child in $(pgrep -P "$1" || true); do kill_tree "$child"; done
    kill "$1" 2>/dev/null || true
}
trap 'kill_tree "$a"; kill_tree "$b"' EXIT

echo "-- fuzz targets: build (libFuzzer, ASan, debug assertions), beside Miri"
cargo "+$NIGHTLY" fuzz build

status=0
wait "$a" || status=1
wait "$b" || status=1
trap - EXIT
for half in a b; do
    echo "-- Miri, half $half"
    grep -E '^(test |test result)' "$logs/$half" || true
done
if [ "$status" -ne 0 ]; then
    tail -n 80 "$logs/a" "$logs/b"
    exit 1
fi
rm -rf "$logs"

for target in model_decode sampler_generate generator_calls; do
    echo "-- fuzz $target for ${FUZZ_SECONDS}s"
    corpus="$(mktemp -d)"
    log="$corpus.log"
    # The inputs of earlier findings (fuzz/regressions/<target>) run first, as corpus; any
    # crash, leak, ASan report or failed oracle exits non-zero and the input is printed.
    regressions=()
    [ -d "fuzz/regressions/$target" ] && regressions=("fuzz/regressions/$target")
    if ! cargo "+$NIGHTLY" fuzz run "$target" "$corpus" "${regressions[@]}" -- \
        -max_total_time="$FUZZ_SECONDS" -rss_limit_mb=4096 -print_final_stats=1 >"$log" 2>&1; then
        tail -n 120 "$log"
        exit 1
    fi
    grep -E '^(stat::number_of_executed_units|stat::average_exec_per_sec)' "$log"
    rm -rf "$corpus" "$log"
done
