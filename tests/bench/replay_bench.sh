#!/usr/bin/env bash
# Replay frames per second and per CPU-second on the robosuite Lift demo, OSMesa next to EGL, in
# one run (one process per backend: a process renders with one GL backend).
#   tests/bench/replay_bench.sh [SHARED_DATASETS_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
shared="${1:-../shared/datasets}"
for backend in osmesa egl; do
  build/giftprep-replay-bench --backend "$backend" $([ "$backend" = osmesa ] && echo --rss) \
    "$shared" build/giftprep
done
