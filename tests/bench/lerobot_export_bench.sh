#!/usr/bin/env bash
# LeRobot export benchmark on the sample world, in one run:
#   1. `giftprep export lerobot` end to end (cache files and artifacts read, stats, Parquet
#      encoded, two cameras' H.264 videos, committed), after a make, so the export is what is
#      timed: frames/s and MB/s; then the same without the videos;
#   2. the data file alone written again by the export's writer (giftprep-lerobot-export-bench)
#      and by pyarrow.parquet.write_table from Python (the project environment's pyarrow 25),
#      the same table, same compression and row groups.
#
# usage: tests/bench/lerobot_export_bench.sh [BUILD_DIR (default build)] [DEMOS per task (8)]
set -euo pipefail
cd "$(dirname "$0")/../.."
build="${1:-build}"
demos="${2:-8}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$build/giftprep-samples" "$tmp/world" --tasks pick_place,open_drawer --demos "$demos" --rgbd-demos 1 \
  > /dev/null
cp samples/configs/sample_world.yaml "$tmp/world/giftprep.yaml"
"$build/giftprep" -w "$tmp/world" make cache_index --progress plain > /dev/null
episodes='libero/pick_place/*,libero/open_drawer/*'
"$build/giftprep" -w "$tmp/world" export lerobot "$tmp/warm" -e "$episodes" > /dev/null
t0=$(date +%s%N)
"$build/giftprep" -w "$tmp/world" export lerobot "$tmp/ds" -e "$episodes"
t1=$(date +%s%N)
bytes=$(du -sb "$tmp/ds" | cut -f1)
frames=$(.venv/bin/python -c "import json,sys; print(json.load(open(sys.argv[1]))['total_frames'])" \
  "$tmp/ds/meta/info.json")
awk -v ns=$((t1 - t0)) -v b="$bytes" -v f="$frames" 'BEGIN {
  s = ns / 1e9; printf "export end to end:     %d frames, %.2f MB: %.2f s, %.0f frames/s, %.1f MB/s\n",
  f, b / 1e6, s, f / s, b / 1e6 / s }'
t2=$(date +%s%N)
"$build/giftprep" -w "$tmp/world" export lerobot "$tmp/plain" -e "$episodes" --no-videos > /dev/null
t3=$(date +%s%N)
plain_bytes=$(du -sb "$tmp/plain" | cut -f1)
awk -v ns=$((t3 - t2)) -v b="$plain_bytes" -v f="$frames" 'BEGIN {
  s = ns / 1e9; printf "export --no-videos:    %d frames, %.2f MB: %.2f s, %.0f frames/s, %.1f MB/s\n",
  f, b / 1e6, s, f / s, b / 1e6 / s }'
"$build/giftprep-lerobot-export-bench" "$tmp/ds" 5
.venv/bin/python tests/bench/lerobot_export_bench.py "$tmp/ds" 5
