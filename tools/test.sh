#!/usr/bin/env bash
# The test command: formatting, lints (warnings are errors) and the whole suite in release mode.
#
#   tools/test.sh          what CI runs
#   tools/test.sh --full   … and then builds the GPU check's wgpu binary (tools/gpu_check.sh
#                          --build: burn's wgpu backend, about 30 minutes on 2 cores, which
#                          CI's default run leaves out) and runs its self-test, on a software
#                          Vulkan adapter where one is installed (mesa-vulkan-drivers)
set -euo pipefail
cd "$(dirname "$0")/.."
FULL=0
case "${1:-}" in
  "") ;;
  --full) FULL=1 ;;
  *) echo "test.sh: unknown argument $1 (expected --full or nothing)" >&2; exit 2 ;;
esac
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
cargo test --workspace --release
# The host kernels' portable path, forced (VQFACE_CPU, docs/speed.md): fused attention,
# nearest-code search and the FLAME blend against their references.
VQFACE_CPU=portable cargo test --workspace --release --test attention --test quantizer --test reference
python3 tools/test_bench_report.py
python3 tools/test_seed_study.py
python3 tools/test_table1_seeds.py
python3 tools/check_docs.py
# The Python package: its wheel from this build, installed in a fresh venv, its pytest suite.
bash tools/python_test.sh
# The GPU check's logic on the CPU: flex against itself, and a build without wgpu refusing.
bash tools/gpu_check.sh --self-test
if [ "$FULL" = 1 ]; then
  cargo check --workspace --all-targets --release --features vqvae2/wgpu
  bash tools/gpu_check.sh --build
  bash tools/gpu_check.sh --self-test gpu/cli.gz
fi
