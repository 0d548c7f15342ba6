#!/usr/bin/env bash
# Peak resident memory of `cli generate` on one hour of speech (docs/limits.md; target
# ≤ 500 MB): the shipped corpus's 286 clips six times over as a 16 kHz WAV, generated with an
# empty feature cache and then with it filled; prints both peaks and the wall times.
#
#   tools/memory_check.sh RUN [WORK]     RUN: a trained run (the main job's); WORK: where the
#                                        hour, the cache and the outputs go (default: a
#                                        temporary folder, removed afterwards)
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:?usage: tools/memory_check.sh RUN [WORK]}
[ -f "$RUN/run.json" ] || { echo "memory_check: $RUN/run.json missing: not a run" >&2; exit 1; }
command -v ffmpeg > /dev/null || { echo "memory_check: ffmpeg missing (tools/setup.sh)" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "memory_check: /usr/bin/time missing (apt install time)" >&2; exit 1; }
WORK=${2:-$(mktemp -d)}
[ -n "${2:-}" ] || trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK"
cargo build --release -q -p cli
CLI="${CARGO_TARGET_DIR:-target}/release/cli"

# Decoded clip by clip: the concat demuxer mis-reads FLAC files of different block sizes.
if [ ! -f "$WORK/long1h.wav" ]; then
  : > "$WORK/one.raw"
  for f in data/synthetic_talking_corpus/audio/*.flac; do
    ffmpeg -loglevel error -i "$f" -ar 16000 -ac 1 -f s16le - >> "$WORK/one.raw"
  done
  for _ in 1 2 3 4 5 6; do cat "$WORK/one.raw"; done |
    ffmpeg -loglevel error -y -f s16le -ar 16000 -ac 1 -i - "$WORK/long1h.wav"
  rm "$WORK/one.raw"
fi

peak() {
  local name=$1
  rm -rf "$WORK/out-$name"
  VQFACE_CACHE_DIR="$WORK/cache" /usr/bin/time -v "$CLI" generate --run "$RUN" \
    --audio "$WORK/long1h.wav" --text "A woman feels furious." --subject WS01 \
    --out "$WORK/out-$name" > "$WORK/$name.log" 2>&1 ||
    { tail -5 "$WORK/$name.log" >&2; exit 1; }
  local kb wall
  kb=$(grep "Maximum resident" "$WORK/$name.log" | awk '{print $NF}')
  wall=$(grep "Elapsed (wall" "$WORK/$name.log" | awk '{print $NF}')
  printf '%-22s peak RSS %4d MB  wall %s\n' "$name" $((kb / 1000)) "$wall" >&2
  echo "$kb"
}

rm -rf "$WORK/cache"
echo "1 h generate, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores"
computed=$(peak features-computed)
cached=$(peak features-cached)
cmp -s "$WORK/out-features-computed/face.glb" "$WORK/out-features-cached/face.glb" ||
  { echo "memory_check: the cached run's face.glb differs" >&2; exit 1; }
worst=$((computed > cached ? computed : cached))
if [ "$worst" -le 500000 ]; then
  echo "within 500 MB ($((worst / 1000)) MB)"
else
  echo "over 500 MB ($((worst / 1000)) MB)"
  exit 1
fi
