#!/usr/bin/env bash
# Build the C tests of gene's C ABI without sanitizers and run them once under valgrind
# (memcheck, leak check). Exits non-zero on any test failure, memory error or definite leak.
#
# The staticlib is the one README's test command builds (`cargo test --workspace`, whose
# `--no-run` below compiles nothing when that command has run: CI runs this script right after
# it). That build has gene-host's `lab` (features unify across the workspace); the C API does not
# touch it, and a second, lab-free build only to link these tests was most of this CI step's time.
# Needs: a C compiler and valgrind (`apt-get install -y valgrind`).
set -euo pipefail
cd "$(dirname "$0")/../.."

# The path cargo reports for this build's staticlib (fresh or rebuilt), not just the newest
# libgene_ffi*.a, which may come from another build (`cargo test -p gene-ffi` builds one without
# the lab).
lib="$(cargo test --workspace --no-run --message-format=json |
    grep -o '"[^"]*/libgene_ffi[^"/]*\.a"' | tr -d '"' | tail -n 1)"
[ -n "$lib" ] || { echo "cargo test --workspace --no-run reported no libgene_ffi*.a" >&2; exit 1; }
target_dir="$(cargo metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')"

out="$target_dir/debug/gene-ffi-client-tests"
mkdir -p "$out"
"${CC:-cc}" -std=c99 -Wall -Wextra -Werror -O1 -g -Iinclude tests/c/test_gene.c "$lib" \
    -lpthread -ldl -lm -o "$out/gene_c_tests_valgrind"

# Every 7th byte of the blob in the corruption test: valgrind is ~50x slower than native.
GENE_C_TESTS_BLOB_STRIDE=7 valgrind --error-exitcode=1 --leak-check=full \
    --errors-for-leak-kinds=definite "$out/gene_c_tests_valgrind"
