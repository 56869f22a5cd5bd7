#!/usr/bin/env bash
# Build the C tests of gene's C ABI without sanitizers and run them once under valgrind
# (memcheck, leak check). Exits non-zero on any test failure, memory error or definite leak.
#
# The staticlib comes from `cargo test --workspace --no-run`, the same build the README's test
# command then reuses, so CI pays for no extra compilation.
# Needs: a C compiler and valgrind (`apt-get install -y valgrind`).
set -euo pipefail
cd "$(dirname "$0")/../.."

cargo test --workspace --no-run
target_dir="$(cargo metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')"
# `ls` exits 2 when one of the globs matches nothing; that is fine as long as one matches.
lib="$( (ls -t "$target_dir"/debug/libgene_ffi*.a "$target_dir"/debug/deps/libgene_ffi*.a 2>/dev/null || true) | head -n 1)"
[ -n "$lib" ] || { echo "no libgene_ffi*.a under $target_dir/debug" >&2; exit 1; }

out="$target_dir/debug/gene-ffi-client-tests"
mkdir -p "$out"
"${CC:-cc}" -std=c99 -Wall -Wextra -Werror -O1 -g -Iinclude tests/c/test_gene.c "$lib" \
    -lpthread -ldl -lm -o "$out/gene_c_tests_valgrind"

# Every 7th byte of the blob in the corruption test: valgrind is ~50x slower than native.
GENE_C_TESTS_BLOB_STRIDE=7 valgrind --error-exitcode=1 --leak-check=full \
    --errors-for-leak-kinds=definite "$out/gene_c_tests_valgrind"
