#!/usr/bin/env bash
# Model.generate's cost from Python against the same call from Rust, on 10 s of audio
# (issue 45's target: ≤ 5 % more). Builds the wheel into a fresh venv, trains a `quick` run
# on 8 clips for one epoch unless RUN is given (speed does not depend on training), writes
# 10 s of 16 kHz audio and runs tools/python_bench.py (batches alternated with Rust).
#
#   tools/python_bench.sh [RUN] [--json OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${HOME:-/root}/.cache/vqface/target}"
tools=${VQFACE_PY_TOOLS:-${HOME:-/root}/.cache/vqface/pyenv}
[ -x "$tools/bin/maturin" ] || { echo "python_bench: no maturin under $tools: run tools/setup.sh" >&2; exit 2; }
run="" json=()
while [ $# -gt 0 ]; do
  case "$1" in
    --json) json=(--json "$2"); shift 2 ;;
    *) run=$1; shift ;;
  esac
done
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
(cd crates/python && "$tools/bin/maturin" build --release --quiet --out "$out/wheels")
cargo build --release -q -p cli -p vqface --example generate_timing
python3 -m venv "$out/venv"
"$out/venv/bin/pip" install --quiet "$out"/wheels/*.whl
if [ -z "$run" ]; then
  "$CARGO_TARGET_DIR/release/cli" train --preset quick --max-clips 8 --epochs 1 --quiet \
    --runs "$out/runs" --name bench >/dev/null
  run="$out/runs/bench"
fi
"$out/venv/bin/python" - "$out/speech10s.wav" <<'PY'
import sys, wave
import numpy as np
rng = np.random.default_rng(0)
t = np.arange(160_000) / 16_000
x = 0.3 * np.sin(2 * np.pi * 140 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t)) + 0.02 * rng.normal(size=t.size)
with wave.open(sys.argv[1], "wb") as w:
    w.setnchannels(1); w.setsampwidth(2); w.setframerate(16_000)
    w.writeframes(np.round(x * 32767).astype("<i2").tobytes())
PY
echo "python_bench: run $run, CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(grep -o -m1 'avx512f' /proc/cpuinfo || echo 'no AVX-512')"
"$out/venv/bin/python" "$root/tools/python_bench.py" "$run" "$out/speech10s.wav" \
  "$CARGO_TARGET_DIR/release/examples/generate_timing" "${json[@]}"
