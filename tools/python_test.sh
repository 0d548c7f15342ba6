#!/usr/bin/env bash
# The Python package's check (run by tools/test.sh): builds the abi3 wheel from the workspace's
# release build (same features: burn is not built again), installs it into a fresh venv with
# NumPy and pytest, imports it and runs crates/python/tests.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
target=${CARGO_TARGET_DIR:-$root/target}
tools=${VQFACE_PY_TOOLS:-${HOME:-/root}/.cache/vqface/pyenv}
[ -x "$tools/bin/maturin" ] || { echo "python_test: no maturin under $tools: run tools/setup.sh" >&2; exit 2; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
start=$(date +%s)
(cd crates/python && "$tools/bin/maturin" build --release --quiet --out "$out/wheels")
echo "python_test: wheel built in $(( $(date +%s) - start )) s: $(ls "$out/wheels")"
python3 -m venv "$out/venv"
"$out/venv/bin/pip" install --quiet "$out"/wheels/*.whl pytest
"$out/venv/bin/python" -c "import vqface; print('import vqface:', vqface.__all__)"
cargo build --release -q -p cli
VQFACE_CLI="$target/release/cli" VQFACE_ROOT="$root" "$out/venv/bin/python" -m pytest -q crates/python/tests
