#!/usr/bin/env bash
# Issue 20: gene-core on a Cortex-M4F. Builds the firmware (firmware/, outside the workspace)
# for thumbv7em-none-eabihf, boots it in QEMU's mps2-an386 with a timeout, and requires the
# transcript it prints over semihosting (every generated state's bits, the typed errors for
# corrupted blobs) to equal the host's byte for byte (firmware/tests/host_matches_firmware.rs).
# Also: fmt and clippy of the crate on both targets, and its flash / static RAM report.
set -euo pipefail
cd "$(dirname "$0")/../firmware"
export CARGO_TERM_COLOR=never
target=thumbv7em-none-eabihf
elf="target/$target/release/gene-firmware"

rustup target list --installed | grep -qx "$target" || rustup target add "$target"
command -v qemu-system-arm >/dev/null ||
    { apt-get update && apt-get install -y --no-install-recommends qemu-system-arm; }
command -v size >/dev/null || { apt-get update && apt-get install -y binutils; }

cargo fmt --check
cargo clippy --all-targets -- -D warnings
cargo clippy --release --target "$target" -- -D warnings
cargo build --release --target "$target"

# flash = .text + .rodata + .data (`size`'s text + data); static RAM = .data + .bss.
read -r text data bss _ < <(size "$elf" | awk 'NR == 2 { print $1, $2, $3 }')
awk -v t="$text" -v d="$data" -v b="$bss" 'BEGIN {
  printf "firmware on mps2-an386: flash %d bytes (%.1f KiB), static RAM %d bytes (%.1f KiB)\n",
    t + d, (t + d) / 1024, d + b, (d + b) / 1024 }'

# -icount shift=0: the virtual clock advances 1 ns per instruction (the firmware's counts).
transcript="target/qemu-transcript.txt"
status=0
timeout 300 qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic -monitor none \
    -serial none -semihosting-config enable=on,target=native -icount shift=0 \
    -kernel "$elf" >"$transcript" || status=$?
grep -E '^(measure|refused|error):' "$transcript" || true
if [ "$status" -ne 0 ]; then
    echo "the firmware exited with status $status (124: timed out); transcript: $transcript" >&2
    tail -n 5 "$transcript" >&2
    exit 1
fi

GENE_FIRMWARE_TRANSCRIPT="$transcript" cargo test

# The committed transcript (README's figures) should be the one this build prints.
if ! diff -q <(grep -v '^measure:' fixtures/qemu-transcript.txt) \
    <(grep -v '^measure:' "$transcript") >/dev/null; then
    echo "note: firmware/fixtures/qemu-transcript.txt is stale: cp firmware/$transcript firmware/fixtures/" >&2
fi
