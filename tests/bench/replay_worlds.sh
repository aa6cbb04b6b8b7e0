# Shared by the replay benchmarks (sourced): times `giftprep make replay -j 1 --force` on each
# workspace folder under $tmp and prints frames per wall- and CPU-second. CPU time is user +
# system of the process and all its threads (llvmpipe's included), as bash's `time` reports it.
#   time_replay_worlds BENCH_NAME RUNS WORLD...   (workspaces $tmp/WORLD/giftprep.yaml)
#   write_lift_world SHARED_DATASETS_DIR           ($tmp/lift: the baseline every bench runs)

# The robosuite Lift demo, its agentview and eye-in-hand cameras at 128².
write_lift_world() {
  mkdir -p "$tmp/lift"
  cat > "$tmp/lift/giftprep.yaml" <<YAML
version: 1
output_dir: out
sources:
  - name: lift
    kind: sim_hdf5
    path: $1/robosuite-lift/demo.hdf5
    asset_roots: [$1/robosuite-lift/assets]
    missing_assets: drop_geoms
    entities: [cube]
replay:
  cameras: [agentview, robot0_eye_in_hand]
  width: 128
  height: 128
YAML
}

kept_frames() {
  python3 -c 'import json, pathlib, sys
print(sum(json.loads(p.read_text())["filters"]["kept_frames"]
          for p in pathlib.Path(sys.argv[1]).glob("out/replay/**/episode.json")))' "$1"
}

time_replay_worlds() {
  local bench=$1 runs=$2
  shift 2
  local TIMEFORMAT='%R %U %S' t wall user sys frames
  printf '%-8s %4s %7s %8s %8s %10s %12s\n' world run frames wall_s cpu_s frames/s frames/cpu-s
  for run in $(seq 1 "$runs"); do
    for world in "$@"; do
      if ! t=$( { time build/giftprep -w "$tmp/$world" make replay -j 1 --force \
                  >"$tmp/$world.log" 2>&1; } 2>&1 ); then
        echo "$bench: the $world replay failed:" >&2
        tail -n 30 "$tmp/$world.log" >&2
        return 1
      fi
      read -r wall user sys <<< "$t"
      frames=$(kept_frames "$tmp/$world")
      awk -v w="$world" -v r="$run" -v f="$frames" -v wall="$wall" -v u="$user" -v s="$sys" \
        'BEGIN { printf "%-8s %4d %7d %8.2f %8.2f %10.1f %12.1f\n", w, r, f, wall, u + s, f / wall, f / (u + s) }'
    done
  done
}
