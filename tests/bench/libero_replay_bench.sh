#!/usr/bin/env bash
# Replay frames per CPU-second on real LIBERO scenes (libero_spatial and libero_goal as LIBERO's
# own code builds them: scanned and HOPE objects with .msh meshes and textures, an articulated
# cabinet and stove) next to the robosuite Lift demo, in one run. Each workspace is replayed with
# `giftprep make replay -j 1 --force` (replay + RGB + depth + segmentation of agentview and
# robot0_eye_in_hand at 128², the stored-image check, the artifact writes); CPU time is user +
# system of the process and all its threads (llvmpipe's included), as bash's `time` reports it.
#   tests/bench/libero_replay_bench.sh [LIBERO_DEMOS_DIR] [SHARED_DATASETS_DIR] [RUNS]
# LIBERO_DEMOS_DIR is what samples/libero/make_libero_demos.py wrote (ctest: build/libero-demos).
set -euo pipefail
cd "$(dirname "$0")/../.."
demos="$(realpath "${1:-build/libero-demos}")"
shared="$(realpath "${2:-../shared/datasets}")"
runs="${3:-3}"
robosuite_assets=$(echo "$PWD"/.venv-libero/lib/python3*/site-packages/robosuite/models/assets)
[ -d "$robosuite_assets" ] || { echo "no .venv-libero (tools/bootstrap makes it)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
views="replay:
  cameras: [agentview, robot0_eye_in_hand]
  width: 128
  height: 128"
mkdir -p "$tmp/lift" "$tmp/libero"
cat > "$tmp/lift/giftprep.yaml" <<YAML
version: 1
output_dir: out
sources:
  - name: lift
    kind: sim_hdf5
    path: $shared/robosuite-lift/demo.hdf5
    asset_roots: [$shared/robosuite-lift/assets]
    missing_assets: drop_geoms
    entities: [cube]
$views
YAML
{
  printf 'version: 1\noutput_dir: out\nsources:\n'
  for suite in libero_spatial libero_goal; do
    printf '  - name: %s\n    kind: sim_hdf5\n    path: %s\n    asset_roots: [%s, %s]\n' \
      "$suite" "$demos/$suite" "$shared/libero-src/libero/libero" "$robosuite_assets"
  done
  echo "$views"
} > "$tmp/libero/giftprep.yaml"

kept_frames() {
  python3 -c 'import json, pathlib, sys
print(sum(json.loads(p.read_text())["filters"]["kept_frames"]
          for p in pathlib.Path(sys.argv[1]).glob("out/replay/**/episode.json")))' "$1"
}

TIMEFORMAT='%R %U %S'
printf '%-8s %4s %7s %8s %8s %10s %12s\n' world run frames wall_s cpu_s frames/s frames/cpu-s
for run in $(seq 1 "$runs"); do
  for world in lift libero; do
    if ! t=$( { time build/giftprep -w "$tmp/$world" make replay -j 1 --force \
                >"$tmp/$world.log" 2>&1; } 2>&1 ); then
      echo "libero_replay_bench: the $world replay failed:" >&2
      tail -n 30 "$tmp/$world.log" >&2
      exit 1
    fi
    read -r wall user sys <<< "$t"
    frames=$(kept_frames "$tmp/$world")
    awk -v w="$world" -v r="$run" -v f="$frames" -v wall="$wall" -v u="$user" -v s="$sys" \
      'BEGIN { printf "%-8s %4d %7d %8.2f %8.2f %10.1f %12.1f\n", w, r, f, wall, u + s, f / wall, f / (u + s) }'
  done
done
