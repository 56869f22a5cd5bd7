#!/usr/bin/env bash
# CI for gene's Python package (gene-py): a fresh virtual environment with maturin, NumPy,
# Gymnasium and pytest from PyPI; gene-py's Rust linted (it is its own workspace, so the root's
# fmt and clippy do not see it); the wheel built with maturin in release mode, installed, and
# gene-py's pytest suite run against the installed wheel.
#
# gene-py builds into the root's target/ (CARGO_TARGET_DIR), so its dependencies are compiled
# once for both. Cold (nothing compiled yet) this takes about 7 minutes on a 2-core machine
# (the release build of gene-host's lean dependencies and PyO3 is most of it); warm, about 30 s.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
venv="$CARGO_TARGET_DIR/python-venv"
wheels="$CARGO_TARGET_DIR/wheels"

rm -rf "$venv" "$wheels"
python3 -m venv "$venv" ||
    { apt-get update && apt-get install -y python3-venv && python3 -m venv "$venv"; }
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check maturin numpy gymnasium pytest mypy
# PyO3's build script asks this interpreter for its version and ABI.
export PYO3_PYTHON="$venv/bin/python"

cargo fmt --manifest-path gene-py/Cargo.toml --check
# gene-host without its `lab` (as for gene-ffi): none of the lab's crates may reach the wheel.
lab_only='rapier3d|clap|anyhow|indicatif|png|font8x8|plotters'
if cargo tree --manifest-path gene-py/Cargo.toml -e normal --prefix none | grep -E "^($lab_only) v"; then
    echo "gene-py depends on the lab crates above: keep gene-host's default features off" >&2
    exit 1
fi
cargo clippy --manifest-path gene-py/Cargo.toml --all-targets -- -D warnings

(cd gene-py && "$venv/bin/maturin" build --release --interpreter "$venv/bin/python" --out "$wheels")
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$wheels"/gene-*.whl

# From a directory without the package's sources, so that `import gene` is the installed wheel.
cd "$root/gene-py/tests"
"$venv/bin/python" - <<'PY'
import gene, sys
assert "site-packages" in gene.__file__, f"gene imported from {gene.__file__}, not the wheel"
print(f"gene from {gene.__file__} (Python {sys.version.split()[0]})")
PY
# The stubs against the compiled module, and the Python sources against the stubs.
"$venv/bin/python" -m mypy.stubtest gene._gene
"$venv/bin/python" -m mypy --strict --cache-dir "$CARGO_TARGET_DIR/mypy-cache" -p gene
"$venv/bin/python" -m pytest -q -p no:cacheprovider .
