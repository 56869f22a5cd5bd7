#!/usr/bin/env bash
# Flash and static RAM of the reference generator (gene-core/examples/reference_size.rs:
# S = 2, k = 1, 32-32 VAE, 4,096-state buffers, |Z| = 2,000, 4,096-node grid) built for a
# Cortex-M4F (thumbv7em-none-eabihf), release profile. flash = .text + .rodata + .data
# (what `size` counts as text + data); static RAM = .data + .bss. Stack use is not included.
set -euo pipefail
cd "$(dirname "$0")/.."
target=thumbv7em-none-eabihf
rustup target list --installed | grep -qx "$target" || rustup target add "$target"
cargo build -q -p gene-core --release --example reference_size --target "$target"
elf="target/$target/release/examples/reference_size"
read -r text data bss _ < <(size "$elf" | awk 'NR == 2 { print $1, $2, $3 }')
awk -v t="$text" -v d="$data" -v b="$bss" -v tgt="$target" 'BEGIN {
  printf "reference generator on %s: flash %d bytes (%.1f KiB), static RAM %d bytes (%.1f KiB)\n",
    tgt, t + d, (t + d) / 1024, d + b, (d + b) / 1024 }'
