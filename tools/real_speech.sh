#!/usr/bin/env bash
# The real-speech check (issue 42): human recordings with no 3D ground truth, measured by
# `cli eval --recordings` against the corpus's own test clips (docs/results.md, "Real speech").
#   tools/real_speech.sh RUN [--media]
# The recordings are the telephone prompts Debian ships for Asterisk, recorded by three
# speakers (8 kHz, 16-bit): US English by Allison Smith and Canadian French by June Wallack
# (CC-BY-SA-3.0), Russian by IvrVoice.ru (CC-BY-3.0); see /usr/share/doc/asterisk-core-sounds-*/
# copyright. The audio is not committed: the script takes every prompt of at least 10 s
# (spoken menus and messages, pauses between sentences; the tt-* novelty prompts left out).
# --media also copies the frame strip to docs/media/real_speech.png.
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:?usage: tools/real_speech.sh RUN [--media]}
root=/usr/share/asterisk/sounds
voices="en_US_f_Allison fr_CA_f_June ru_RU_f_IvrvoiceRU"
for v in $voices; do
  [ -d "$root/$v" ] || {
    echo "tools/real_speech.sh needs the Asterisk prompts: apt-get install asterisk-core-sounds-en-wav asterisk-core-sounds-fr-wav asterisk-core-sounds-ru-wav" >&2
    exit 1
  }
done
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# Links named LANG-PROMPT.wav: the same prompt in two languages gets two seeds.
python3 - "$root" "$tmp" $voices <<'PY'
import os, sys, wave
root, out, voices = sys.argv[1], sys.argv[2], sys.argv[3:]
for v in voices:
    for name in sorted(os.listdir(os.path.join(root, v))):
        path = os.path.join(root, v, name)
        if not name.endswith(".wav") or name.startswith("tt-"):
            continue
        with wave.open(path) as w:
            if w.getnframes() / w.getframerate() >= 10:
                os.symlink(path, os.path.join(out, f"{v[:2]}-{name}"))
PY
echo "$(ls "$tmp" | wc -l) recordings"
if [ -n "${VQFACE_CLI:-}" ]; then cli=("$VQFACE_CLI"); else cli=(cargo run --release --quiet -p cli --); fi
"${cli[@]}" eval --recordings "$tmp" --run "$run" --quiet
if [ "${2:-}" = "--media" ]; then
  mkdir -p docs/media
  cp "$run/recordings.png" docs/media/real_speech.png
  echo "wrote docs/media/real_speech.png"
fi
