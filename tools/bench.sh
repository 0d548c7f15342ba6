#!/usr/bin/env bash
# vqface's speed figures (criterion medians) beside the PyTorch reference of SPEC §3–4.
#
#   tools/bench.sh                    run the benches, print vqface beside the stored PyTorch JSON
#   tools/bench.sh --json OUT         also write the figures as JSON
#   tools/bench.sh --torch PYTHON     also run ../shared/bench/torch_reference.py with PYTHON in
#                                     the same sitting (it waits for a quiet machine) and print
#                                     ratios; the JSON then has `torch` and `ratio` objects
#   tools/bench.sh --only flame,...   only these groups: stage1, stage2, codebook, flame
#   tools/bench.sh --native           a build for this CPU only (RUSTFLAGS="-C target-cpu=native"),
#                                     in its own target folder ($CARGO_TARGET_DIR-native; the
#                                     first run compiles burn again, ~15 min on 2 cores)
#
# With --torch, the two B = 1 inference rows are then also measured interleaved
# (tools/bench_interleaved.py: vqface and PyTorch taking turns batch by batch, ~1.5 min), since
# on a shared host both sides' B = 1 times move by a third between the minutes criterion and
# the reference script run in; with --json OUT that run goes to OUT's stem + -interleaved.json.
#
# Every sitting also runs the gemm_probe bench (burn's 2048² matmul) and prints a roofline: the
# FLOPs of one call of each path (counted from the model's shapes by vqvae2::flops), the rate
# achieved and its share of the probe's rate (JSON keys *_gflops, *_peak_share, gemm_2048_gflops).
#
# Criterion is the source of vqface's figures (its reports stay in $CARGO_TARGET_DIR/criterion).
# The benches compared with PyTorch keep only clean calls by the reference script's own rule
# (crates/vqvae2/benches/common/mod.rs), so both sides are measured alike on a shared host;
# VQFACE_BENCH_NO_WAIT=1 keeps every call.
# `--workspace` keeps the feature set of `cargo test --workspace`, so burn is not rebuilt.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${VQFACE_TARGET_DIR:-${HOME:-/root}/.cache/vqface/target}}"
JSON="" TORCH="" ONLY="stage1,stage2,codebook,flame" NATIVE=""
while [ $# -gt 0 ]; do
  case "$1" in
    --json) JSON="$2"; shift 2 ;;
    --torch) TORCH="$2"; shift 2 ;;
    --only) ONLY="$2"; shift 2 ;;
    --native) NATIVE=1; shift ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "bench.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [ -n "$NATIVE" ]; then
  # The default build stays portable (AVX-512 and AVX2 kernels chosen at run time); this one
  # lets LLVM use every instruction of this CPU everywhere, and may not run on another.
  export RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-C target-cpu=native"
  export CARGO_TARGET_DIR="$CARGO_TARGET_DIR-native"
fi
# The matmul probe is the roofline's peak: measured in every sitting, beside the paths.
benches=(--bench gemm_probe)
for g in ${ONLY//,/ }; do
  case "$g" in
    stage1) benches+=(--bench stage1) ;;
    stage2) benches+=(--bench stage2) ;;
    codebook) benches+=(--bench codebook_lookup) ;;
    flame) benches+=(--bench flame_forward) ;;
    *) echo "bench.sh: unknown group $g (stage1, stage2, codebook, flame)" >&2; exit 2 ;;
  esac
done
# Each gated bench writes its clean-call counts anew (benches/common/mod.rs).
find "$CARGO_TARGET_DIR/criterion" -name quiet_gate.json -delete 2>/dev/null || true
SINCE=$(date +%s)
cargo bench --workspace "${benches[@]}" -- --noplot
TORCH_JSON=""
if [ -n "$TORCH" ]; then
  TORCH_JSON="$CARGO_TARGET_DIR/torch_reference_$(date -u +%Y%m%dT%H%M%S).json"
  "$TORCH" ../shared/bench/torch_reference.py --out "$TORCH_JSON"
fi
python3 tools/bench_report.py "$CARGO_TARGET_DIR/criterion" "${TORCH_JSON:-}" "${JSON:-}" "$SINCE"
if [ -n "$TORCH" ] && [[ ",$ONLY," == *,stage1,* || ",$ONLY," == *,stage2,* ]]; then
  echo
  echo "The same two inference paths interleaved with PyTorch (tools/bench_interleaved.py):"
  cargo build --release --workspace --example infer_timing
  "$TORCH" tools/bench_interleaved.py --rounds 12 --calls 10 \
    ${JSON:+--json "${JSON%.json}-interleaved.json"}
fi
