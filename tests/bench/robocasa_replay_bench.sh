#!/usr/bin/env bash
# Replay frames per CPU-second on the RoboCasa test data (robosuite 1.5.2's GR1 with Fourier hands,
# and a Panda, read from the RoboCasa365 folders: model.xml.gz, states.npz, parquet actions, h264
# videos for the stored-image check) next to the robosuite Lift demo, in one run. Each workspace
# is replayed with `giftprep make replay -j 1 --force` (two views at 128²: an agentview and the
# eye-in-hand camera, RGB + depth + segmentation, the stored-image check, the artifact writes).
#   tests/bench/robocasa_replay_bench.sh [ROBOCASA_DEMOS_DIR] [SHARED_DATASETS_DIR] [RUNS]
# ROBOCASA_DEMOS_DIR is what samples/robocasa/make_robocasa_demos.py wrote (ctest:
# build/robocasa-demos).
set -euo pipefail
cd "$(dirname "$0")/../.."
demos="$(realpath "${1:-build/robocasa-demos}")"
shared="$(realpath "${2:-../shared/datasets}")"
runs="${3:-3}"
robosuite_assets=$(echo "$PWD"/.venv/lib/python3*/site-packages/robosuite/models/assets)
[ -d "$robosuite_assets" ] || { echo "no robosuite in .venv (tools/bootstrap puts it there)" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/gr1" "$tmp/panda"
source tests/bench/replay_worlds.sh
write_lift_world "$shared"
for world in gr1 panda; do
  task=PickPlaceTableToPlate
  [ "$world" = gr1 ] && task=PickPlaceTableToPlateGR1
  cat > "$tmp/$world/giftprep.yaml" <<YAML
version: 1
output_dir: out
sources:
  - name: rc365
    kind: robocasa_lerobot
    path: $demos/lerobot/$task
    asset_roots: [$robosuite_assets]
replay:
  cameras: [robot0_agentview_left, robot0_eye_in_hand]
  width: 128
  height: 128
YAML
done
time_replay_worlds robocasa_replay_bench "$runs" lift gr1 panda
# What the last run's stored-image check found against the h264 videos (lossy: high, not 100 dB).
python3 - "$tmp" <<'PY'
import json, pathlib, sys
for world in ("gr1", "panda"):
    for doc in sorted(pathlib.Path(sys.argv[1], world).glob("out/replay/**/episode.json")):
        d = json.loads(doc.read_text())
        checks = ", ".join(f"{c['name']} offset {c['image_check']['frame_offset']} mean "
                           f"{c['image_check']['mean_psnr_db']:.1f} min {c['image_check']['min_psnr_db']:.1f} dB"
                           for c in d["cameras"])
        print(f"{d['episode_id']}: {checks}")
PY
