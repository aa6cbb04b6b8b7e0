#!/usr/bin/env bash
# Object-pose benchmark: giftprep-poses-bench (per-frame registration time and accuracy
# on the sample RGB-D episodes, smoothing time of a 3,000-frame track), then the same frames
# through Open3D point-to-plane ICP (tests/bench/poses_open3d.py), printed side by side.
#
# usage: tests/bench/poses_bench.sh [BUILD_DIR (default build)] [SAMPLE_WORLD (default: generate)]
# Installs Debian's python3-open3d when missing (this script only; the build never needs it).
# Open3D runs with OMP_NUM_THREADS=1 unless set, like our single-threaded registration.
set -euo pipefail
cd "$(dirname "$0")/../.."
build="${1:-build}"
world="${2:-}"
python=/usr/bin/python3

if ! "$python" -c "import open3d" 2>/dev/null; then
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "poses_bench: installing python3-open3d"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends python3-open3d
fi

dump="$(mktemp -d)"
trap 'rm -rf "$dump"' EXIT
args=(--dump "$dump")
[ -n "$world" ] && args+=(--world "$world")
"$build/giftprep-poses-bench" "${args[@]}"
echo
OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" "$python" tests/bench/poses_open3d.py "$dump"
