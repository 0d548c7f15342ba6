#!/usr/bin/env bash
# The long kill-and-resume soak (crates/cli/tests/resume_soak.rs, which CI runs with 3 kills):
# N kills (default 50) at random moments, seeded, beside other training processes.
#   tools/resume_soak.sh [N=50] [SEED=1]
set -euo pipefail
cd "$(dirname "$0")/.."
VQFACE_SOAK_KILLS="${1:-50}" VQFACE_SOAK_SEED="${2:-1}" \
  cargo test --release -p cli --test resume_soak -- --nocapture
