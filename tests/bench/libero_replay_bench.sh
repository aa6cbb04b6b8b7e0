#!/usr/bin/env bash
# Replay frames per CPU-second on real LIBERO scenes (libero_spatial and libero_goal as LIBERO's
# own code builds them: scanned and HOPE objects with .msh meshes and textures, an articulated
# cabinet and stove) next to the robosuite Lift demo, in one run. Each workspace is replayed with
# `giftprep make replay -j 1 --force` (replay + RGB + depth + segmentation of agentview and
# robot0_eye_in_hand at 128², the stored-image check, the artifact writes); CPU time as
# tests/bench/replay_worlds.sh says.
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
mkdir -p "$tmp/libero"
source tests/bench/replay_worlds.sh
write_lift_world "$shared"
{
  printf 'version: 1\noutput_dir: out\nsources:\n'
  for suite in libero_spatial libero_goal; do
    printf '  - name: %s\n    kind: sim_hdf5\n    path: %s\n    asset_roots: [%s, %s]\n' \
      "$suite" "$demos/$suite" "$shared/libero-src/libero/libero" "$robosuite_assets"
  done
  echo "$views"
} > "$tmp/libero/giftprep.yaml"

time_replay_worlds libero_replay_bench "$runs" lift libero
