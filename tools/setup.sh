#!/usr/bin/env bash
# Installs what vqface needs on a fresh Debian machine. Safe to re-run.
set -euo pipefail
need_apt=()
command -v cc >/dev/null 2>&1 || need_apt+=(gcc libc6-dev)
command -v pkg-config >/dev/null 2>&1 || need_apt+=(pkg-config)
# MP4 output (render) and its tests.
command -v ffmpeg >/dev/null 2>&1 || need_apt+=(ffmpeg)
# The browser viewer's end-to-end test (headless Chromium).
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq "${need_apt[@]}"; else sudo apt-get update -qq && sudo apt-get install -y -qq "${need_apt[@]}"; fi
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found. vqface needs Rust >= 1.95 (edition 2024) with clippy and rustfmt." >&2
  exit 1
fi
cargo --version
cargo clippy --version >/dev/null 2>&1 || rustup component add clippy 2>/dev/null || { echo "setup: clippy missing" >&2; exit 1; }
cargo fmt --version >/dev/null 2>&1 || rustup component add rustfmt 2>/dev/null || { echo "setup: rustfmt missing" >&2; exit 1; }
