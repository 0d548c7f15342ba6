#!/usr/bin/env bash
# Renders the README's still and clip from a trained run (SYNTHETIC head and corpus):
#   tools/readme_media.sh [RUN] (default: the newest run under runs/)
# Audio: two test-split clips of MS01 (sentences 55 and 54, never trained on), concatenated.
# Writes docs/media/happy_vs_sad.png (two sentences, same audio, beside their per-vertex
# difference in mm, at the frame where the mean difference is largest; the still names it) and
# docs/media/emotion_over_time.gif (keyed text: calm at 0 s, furious at 2.2 s).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v ffmpeg >/dev/null || { echo "tools/readme_media.sh needs ffmpeg (tools/setup.sh installs it)" >&2; exit 1; }
run=${1:-$(ls -dt runs/*/ | head -1)}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# VQFACE_CLI=path/to/cli uses a built binary instead of `cargo run`.
cli() {
  if [ -n "${VQFACE_CLI:-}" ]; then "$VQFACE_CLI" "$@"; else cargo run --release --quiet -p cli -- "$@"; fi
}
a=data/synthetic_talking_corpus/audio
ffmpeg -loglevel error -y -i $a/MS01_front_contempt_level2_055.flac -i $a/MS01_front_disgusted_level3_054.flac \
  -filter_complex "[0:a][1:a]concat=n=2:v=0:a=1" -ar 16000 -ac 1 "$tmp/demo.wav"
for e in happy sad; do
  cli generate --run "$run" --audio "$tmp/demo.wav" --text "A man feels $e." --subject MS01 --out "$tmp/$e" --verts
done
cli generate --run "$run" --audio "$tmp/demo.wav" --text "A man feels calm.@0" --text "A man feels furious.@2.2" \
  --subject MS01 --out "$tmp/key" --verts
mkdir -p docs/media
cli render --verts "$tmp/happy/verts.npy" --compare "$tmp/sad/verts.npy" --labels "A man feels happy.,A man feels sad." \
  --difference --heatmap-frame largest --out docs/media/happy_vs_sad.png --size 512
cli render --verts "$tmp/key/verts.npy" --frames-dir "$tmp/frames" --size 320
ffmpeg -loglevel error -y -framerate 25 -i "$tmp/frames/frame_%05d.png" \
  -vf "fps=12.5,split[a][b];[a]palettegen=max_colors=64[p];[b][p]paletteuse=dither=bayer" docs/media/emotion_over_time.gif
echo "wrote docs/media/happy_vs_sad.png, docs/media/emotion_over_time.gif (run $run)"
