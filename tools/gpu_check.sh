#!/usr/bin/env bash
# The GPU check (docs/speed.md "GPU check"): stage 1's forward, one training step and 10 s of
# generation on a GPU against the CPU, from the same weights and inputs; outputs compared
# within a stated tolerance (`cli device-check`), timings side by side.
#
#   tools/gpu_check.sh --build       on a CPU machine: the release `cli` with burn's wgpu
#                                    backend into gpu/cli.gz (gitignored; stripped 83 MB,
#                                    gzipped 23 MB: the carry limit is 64 MiB), all the device
#                                    machine needs: carry ["gpu"]
#   tools/gpu_check.sh               on the GPU machine (no network, nothing built there):
#                                    gpu/cli device-check --backend wgpu at the paper's size and
#                                    at quick; reports into $OUT (or gpu/) as JSON; ≤ 8 minutes
#   tools/gpu_check.sh --self-test   the same check on this CPU: flex against flex through the
#                                    workspace's release build (every output must agree
#                                    exactly), and that a build without wgpu refuses clearly
#   tools/gpu_check.sh --self-test gpu/cli.gz
#                                    … through the wgpu build, and its wgpu path on whatever
#                                    adapter the machine has (a software Vulkan such as Mesa's
#                                    lavapipe on a CPU machine; skipped, said so, when none)
set -euo pipefail
cd "$(dirname "$0")/.."
GPU_TARGET="${CARGO_TARGET_DIR:-target}-gpu"
# wgpu's Vulkan loader warns without it on a headless machine.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"

# The wgpu build unpacked into a temporary folder; prints the binary's path.
unpack() {
  local gz=$1 dir
  [ -f "$gz" ] || { echo "gpu_check: $gz missing: run tools/gpu_check.sh --build on a CPU machine and carry gpu/" >&2; exit 1; }
  dir=$(mktemp -d)
  gunzip -c "$gz" > "$dir/cli"
  chmod +x "$dir/cli"
  echo "$dir/cli"
}

# Runs one check and validates its JSON report: every path present; with $2 = exact, every
# difference zero; with $2 = device, a physical card (not a software adapter).
check() {
  local cli=$1 exact=$2 json=$3
  shift 3
  "$cli" device-check --json "$json" "$@"
  python3 - "$json" "$exact" <<'EOF'
import json, sys
report = json.load(open(sys.argv[1]))
items = report["items"]
assert len(items) == 3, f"expected 3 paths, got {len(items)}"
for i in items:
    c = i["comparison"]
    if sys.argv[2] == "exact":
        assert c["max_abs_diff"] == 0.0, f"{i['name']}: flex against itself differs by {c['max_abs_diff']}"
        assert c["codes_agreeing"] in (None, 1.0), f"{i['name']}: codes differ"
    assert i["ms_device"] > 0 and i["ms_cpu"] > 0, f"{i['name']}: no timing"
if sys.argv[2] == "device" and report["software"]:
    sys.exit(f"{sys.argv[1]}: wgpu ran on {report['adapter']}, a software adapter: no GPU was "
             "reached through Vulkan (a container without the driver's graphics capability?)")
print(f"{sys.argv[1]}: {len(items)} paths checked")
EOF
}

self_test() {
  local cli=${1:-} wgpu=0
  local dir
  dir=$(mktemp -d)
  trap 'rm -rf "$dir"' RETURN
  if [ -z "$cli" ]; then
    cargo build --release -q -p cli
    cli="${CARGO_TARGET_DIR:-target}/release/cli"
    # A build without the wgpu feature must say how to get one, not panic.
    if "$cli" device-check --backend wgpu --preset tiny --rounds 1 2> "$dir/err"; then
      echo "gpu_check self-test: a build without wgpu passed a wgpu check" >&2
      exit 1
    fi
    grep -q "rebuild with \`--features vqvae2/wgpu\`" "$dir/err"
  else
    cli=$(unpack "$cli")
    wgpu=1
  fi
  check "$cli" exact "$dir/flex.json" --backend flex --preset tiny --rounds 1
  check "$cli" exact "$dir/flex-quick.json" --backend flex --preset quick --rounds 1
  if [ "$wgpu" = 1 ]; then
    if command -v vulkaninfo > /dev/null && vulkaninfo --summary 2> /dev/null | grep -q deviceName; then
      check "$cli" tolerance "$dir/wgpu.json" --backend wgpu --preset tiny --rounds 1
      # On a software adapter only, the device mode must refuse to call it a GPU.
      if vulkaninfo --summary 2> /dev/null | grep -q "PHYSICAL_DEVICE_TYPE_CPU" &&
        check "$cli" device "$dir/dev.json" --backend wgpu --preset tiny --rounds 1 > /dev/null 2>&1; then
        echo "gpu_check self-test: a software adapter passed as a GPU" >&2
        exit 1
      fi
    else
      echo "gpu_check self-test: no Vulkan adapter here (apt install mesa-vulkan-drivers vulkan-tools gives a software one): wgpu path not run"
    fi
  fi
  echo "gpu_check self-test passed"
}

build() {
  CARGO_TARGET_DIR="$GPU_TARGET" cargo build --release -p cli --features vqvae2/wgpu
  mkdir -p gpu
  rm -f gpu/cli gpu/cli.gz
  strip -o gpu/cli "$GPU_TARGET/release/cli"
  gzip -9 gpu/cli
  {
    echo "commit $(git rev-parse HEAD)$(git diff --quiet || echo ' (with uncommitted changes)')"
    echo "built $(date -u +%FT%TZ) on $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
  } > gpu/BUILD
  du -h gpu/cli.gz
  echo "carry [\"gpu\"] and run: bash tools/gpu_check.sh"
}

on_device() {
  local cli out=${OUT:-gpu}
  cli=$(unpack gpu/cli.gz)
  mkdir -p "$out"
  cat gpu/BUILD
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2> /dev/null || echo "no nvidia-smi"
  grep -m1 'model name' /proc/cpuinfo || true
  echo "$(nproc) cores"
  local rc=0 preset
  # GPU_CHECK_PRESETS / GPU_CHECK_ROUNDS: a shorter run (the script's own test uses tiny).
  for preset in ${GPU_CHECK_PRESETS:-paper quick}; do
    timeout 300 bash -c "$(declare -f check); check '$cli' device '$out/gpu_check_$preset.json' --backend wgpu --preset $preset --rounds ${GPU_CHECK_ROUNDS:-5}" || rc=$?
  done
  echo "gpu_check: exit $rc (reports in $out)"
  exit $rc
}

case "${1:-}" in
  --build) build ;;
  --self-test) self_test "${2:-}" ;;
  "") on_device ;;
  *) echo "gpu_check.sh: unknown argument $1 (expected --build, --self-test [gpu/cli.gz] or nothing)" >&2; exit 2 ;;
esac
