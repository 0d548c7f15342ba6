#!/usr/bin/env bash
# The main job's recipe over several seeds (issue 42): RUN's run.json trained again with
# train1.seed = train2.seed = S for each S (OUT/seedS/), each evaluated with `eval --table1`,
# then tools/seed_study.py writes OUT/seed_study.md and .json: one row per run (RUN itself
# included, with its own seeds), the mean and the worst run beside the targets.
#
#   tools/seed_study.sh RUN OUT SEED [SEED ...]      e.g. tools/seed_study.sh runs/NAME runs/seeds 7 11
#
# RUN must have been evaluated (`eval --table1 --run RUN`). A seed whose run already holds
# table1.json is not trained again, so a stopped study picks up where it left off. About
# 7 minutes a seed on the 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 3 ] || { sed -n '2,11p' "$0"; exit 2; }
RUN="${1%/}" OUT="${2%/}"; shift 2
[ -f "$RUN/run.json" ] || { echo "seed_study.sh: $RUN/run.json: not a run" >&2; exit 2; }
[ -f "$RUN/table1.json" ] || { echo "seed_study.sh: $RUN has no table1.json: run eval --table1 --run $RUN first" >&2; exit 2; }
mkdir -p "$OUT"
cargo build --release -p cli
CLI="${CARGO_TARGET_DIR:-${HOME:-/root}/.cache/vqface/target}/release/cli"
runs=("$RUN")
for s in "$@"; do
  [[ "$s" =~ ^[0-9]+$ ]] || { echo "seed_study.sh: seed $s: not a whole number" >&2; exit 2; }
  dir="$OUT/seed$s"
  if [ ! -f "$dir/table1.json" ]; then
    python3 - "$RUN/run.json" "$s" "$OUT/config$s.json" <<'PY'
import json, sys
cfg = json.load(open(sys.argv[1]))
cfg["train1"]["seed"] = cfg["train2"]["seed"] = int(sys.argv[2])
json.dump(cfg, open(sys.argv[3], "w"), indent=2)
PY
    # timing.json marks a finished `train`; a folder without it is a stopped one.
    if [ -f "$dir/timing.json" ]; then
      :
    elif [ -f "$dir/run.json" ]; then
      "$CLI" train --resume "$dir"
    else
      "$CLI" train --config "$OUT/config$s.json" --runs "$OUT" --name "seed$s"
    fi
    "$CLI" eval --table1 --run "$dir"
  fi
  runs+=("$dir")
done
python3 tools/seed_study.py "$OUT/seed_study" "${runs[@]}"
