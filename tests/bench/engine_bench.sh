#!/usr/bin/env bash
# Engine benchmark: giftprep's initial build, no-op and one-changed-episode cost on a large
# workspace, optionally against a baseline binary in the same run, and a comparison with Snakemake 7
# on an equivalent workflow.
#
#   tests/bench/engine_bench.sh [BINARY] [EPISODES]
#
#   BINARY    giftprep CLI linked with the test stages (default: $GIFTPREP_BIN or
#             build/giftprep-testcli). It must know GIFTPREP_TEST_LAYOUT=bench.
#   EPISODES  number of synthetic episodes (default: $EPISODES or 10000).
#
# Environment knobs (all optional):
#   JOBS=2             -j for giftprep and --cores for snakemake
#   REPS=5             repetitions of each timed giftprep command
#   CHANGE_REPS=3      repetitions of the one-changed-episode make (a different episode each time)
#   SNAKEMAKE=1        0 skips the Snakemake comparison
#   SNAKE_REPS=3       repetitions of each timed no-op snakemake command
#   SNAKE_MAX_S=300    if a no-op snakemake at EPISODES is predicted (from 1,000 and 2,000
#                      episodes) to take longer than this, it is extrapolated, not measured
#   BASELINE_BIN=PATH  another build of the CLI (e.g. main's) timed in the same run: its no-op
#                      make and status on the same workspace, right after BINARY's
#   BASELINE_INIT=1    also time BASELINE_BIN's initial build, in a second workspace of EPISODES
#                      (slow: the baseline fsyncs every file); gives the initial-build speedup
#   KEEP=1             keep the temporary folder (its path is printed)
#
# Workspace: EPISODES tiny source files, six chained per-episode stages s1..s6 and one dataset
# stage `summary` (the "bench" test layout, tests/support/test_stages.cc).
# Targets: no-op `make` and `status` <= 0.15 s wall per 10,000 episodes (1.5 s at 100,000);
# peak RSS <= 300 MiB (set for 100,000 episodes); one changed episode <= 0.3 s (set for 10,000);
# the initial build >= 3x faster than BASELINE_BIN's (with BASELINE_INIT=1); Snakemake's no-op
# >= 20x slower than giftprep's. PASS/MISS is printed next to each target (judged on the median),
# but the script exits 0 either way: it is a benchmark, not a test.
# It exits non-zero only when something it relies on breaks (a command fails, a wrong count).
set -euo pipefail
export LC_ALL=C

BIN=${1:-${GIFTPREP_BIN:-build/giftprep-testcli}}
N=${2:-${EPISODES:-10000}}
JOBS=${JOBS:-2}
REPS=${REPS:-5}
CHANGE_REPS=${CHANGE_REPS:-3}
SNAKEMAKE=${SNAKEMAKE:-1}
SNAKE_REPS=${SNAKE_REPS:-3}
SNAKE_MAX_S=${SNAKE_MAX_S:-300}
BASELINE_BIN=${BASELINE_BIN:-}
BASELINE_INIT=${BASELINE_INIT:-0}
TARGET_WALL_S=$(awk -v n="$N" 'BEGIN { printf "%.3f", 0.15 * n / 10000 }')
TARGET_RSS_MIB=300
TARGET_CHANGE_S=0.3
TARGET_INIT_SPEEDUP=3
TARGET_RATIO=20

die() { echo "engine_bench: $*" >&2; exit 1; }

[[ -x $BIN ]] || die "no executable at '$BIN' (build it: ninja -C build giftprep-testcli)"
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")
if [[ -n $BASELINE_BIN ]]; then
  [[ -x $BASELINE_BIN ]] || die "no executable at BASELINE_BIN='$BASELINE_BIN'"
  BASELINE_BIN=$(cd "$(dirname "$BASELINE_BIN")" && pwd)/$(basename "$BASELINE_BIN")
fi
[[ $N =~ ^[0-9]+$ ]] && (( N >= 1 )) || die "EPISODES must be a positive integer, got '$N'"
export GIFTPREP_TEST_LAYOUT=bench  # every giftprep command on the workspace needs it

WORK=$(mktemp -d "${TMPDIR:-/tmp}/giftprep-bench.XXXXXX")
cleanup() {
  if [[ ${KEEP:-0} == 1 ]]; then echo "kept $WORK"; else rm -rf "$WORK"; fi
}
trap cleanup EXIT

# ---------------------------------------------------------------- helpers

APT_UPDATED=0
# ensure_pkg TEST PACKAGE: install Debian PACKAGE with apt-get when `TEST` fails.
ensure_pkg() {
  local test=$1 pkg=$2 sudo=""
  if eval "$test" >/dev/null 2>&1; then return 0; fi
  if (( $(id -u) != 0 )); then
    command -v sudo >/dev/null 2>&1 || { echo "cannot install $pkg (not root, no sudo)"; return 1; }
    sudo="sudo"
  fi
  command -v apt-get >/dev/null 2>&1 || { echo "cannot install $pkg (no apt-get)"; return 1; }
  echo "installing Debian package $pkg ..."
  if (( APT_UPDATED == 0 )); then $sudo apt-get update -qq >/dev/null && APT_UPDATED=1; fi
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$pkg" >/dev/null
  eval "$test" >/dev/null 2>&1
}

# timed CMD...: runs CMD (output to $WORK/last.out / last.err); sets WALL (s) and RSS_KIB.
timed() {
  local t0 t1
  t0=$EPOCHREALTIME
  if ! /usr/bin/time -f %M -o "$WORK/rss" "$@" >"$WORK/last.out" 2>"$WORK/last.err"; then
    echo "command failed: $*" >&2
    tail -n 20 "$WORK/last.out" "$WORK/last.err" >&2
    exit 1
  fi
  t1=$EPOCHREALTIME
  WALL=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", b - a }')
  RSS_KIB=$(tail -n 1 "$WORK/rss")
}

# min_med V...: prints "MIN MEDIAN" of the numbers.
min_med() {
  printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 }
    END { m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2; printf "%.3f %.3f", v[1], m }'
}
max_of() { printf '%s\n' "$@" | sort -g | tail -n 1; }
mib() { awk -v k="$1" 'BEGIN { printf "%.1f", k / 1024 }'; }
verdict() {  # verdict VALUE OP LIMIT  ->  PASS or MISS
  awk -v v="$1" -v l="$3" -v op="$2" 'BEGIN { ok = (op == "<=") ? (v <= l) : (v >= l); print ok ? "PASS" : "MISS" }'
}
div() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", (b > 0) ? a / b : 0 }'; }

# make_sources DIR COUNT: COUNT tiny source files DIR/ep000000.txt ... (bash builtins only).
make_sources() {
  local dir=$1 count=$2 i name
  mkdir -p "$dir"
  for (( i = 0; i < count; i++ )); do
    printf -v name 'ep%06d' "$i"
    printf 'episode %d\n' "$i" >"$dir/$name.txt"
  done
}

# parse_make FILE: sets BUILT UPTODATE FAILED from giftprep's summary line
# "make: B built, U up to date, F failed (...)" in FILE.
parse_make() {
  local line
  line=$(sed -n 's/^make: \([0-9]*\) built, \([0-9]*\) up to date, \([0-9]*\) failed.*/\1 \2 \3/p' "$1" | tail -n 1)
  [[ -n $line ]] || die "no 'make: B built, U up to date, F failed' line in the output of make"
  read -r BUILT UPTODATE FAILED <<<"$line"
}

declare -a SUMMARY=()
note() { SUMMARY+=("$*"); echo "$*"; }

ensure_pkg '[ -x /usr/bin/time ]' time || die "GNU time (/usr/bin/time) is needed for peak RSS"

echo "== giftprep engine benchmark"
echo "binary:   $BIN"
echo "episodes: $N x 6 stages + 1 dataset stage; jobs $JOBS; reps $REPS"
echo "machine:  $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg), $(uname -sr)"
echo "work dir: $WORK"
echo "baseline: ${BASELINE_BIN:-none}"
echo "note:     no-op target scales with EPISODES; RSS target set at 100,000, change target at 10,000"
echo

# ---------------------------------------------------------------- 1. workspace + initial build

WS=$WORK/giftprep
make_sources "$WS/data" "$N"
"$BIN" init "$WS" --source data --pattern '*.txt' >/dev/null
GP=("$BIN" -w "$WS")  # an array, not a function: /usr/bin/time must exec it

echo "== 1. initial build (make -j $JOBS; progress on stderr)"
t0=$EPOCHREALTIME
/usr/bin/time -f %M -o "$WORK/rss" "$BIN" -w "$WS" make -j "$JOBS" --progress plain >"$WORK/last.out" \
  || { cat "$WORK/last.out"; die "initial make failed"; }
INIT_WALL=$(awk -v a="$t0" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')
INIT_RSS=$(tail -n 1 "$WORK/rss")
parse_make "$WORK/last.out"
(( BUILT == 6 * N + 1 && FAILED == 0 )) || die "initial make built $BUILT, failed $FAILED (want $((6 * N + 1)), 0)"
note "initial make -j $JOBS: $INIT_WALL s wall, $BUILT items built, peak RSS $(mib "$INIT_RSS") MiB"
echo

# ---------------------------------------------------------------- 2. no-op make and status

echo "== 2. no-op make and status, $REPS runs each"
walls=(); rsss=()
for (( r = 1; r <= REPS; r++ )); do
  timed "${GP[@]}" make -j "$JOBS"
  parse_make "$WORK/last.out"
  (( BUILT == 0 && UPTODATE == 6 * N + 1 )) || die "no-op make built $BUILT (want 0, $((6 * N + 1)) up to date)"
  echo "  make   run $r: ${WALL} s, $(mib "$RSS_KIB") MiB"
  walls+=("$WALL"); rsss+=("$RSS_KIB")
done
read -r NOOP_MIN NOOP_MED <<<"$(min_med "${walls[@]}")"
NOOP_RSS=$(max_of "${rsss[@]}")

walls=(); rsss=()
for (( r = 1; r <= REPS; r++ )); do
  timed "${GP[@]}" status
  (( $(grep -c -E "^  s[1-6]: $N fresh\$" "$WORK/last.out") == 6 )) && grep -q "^  summary: 1 fresh\$" "$WORK/last.out" \
    || die "status does not report everything fresh: $(cat "$WORK/last.out")"
  echo "  status run $r: ${WALL} s, $(mib "$RSS_KIB") MiB"
  walls+=("$WALL"); rsss+=("$RSS_KIB")
done
read -r STATUS_MIN STATUS_MED <<<"$(min_med "${walls[@]}")"
STATUS_RSS=$(max_of "${rsss[@]}")

note "no-op make -j $JOBS: min $NOOP_MIN s, median $NOOP_MED s   (target <= $TARGET_WALL_S s: $(verdict "$NOOP_MED" "<=" "$TARGET_WALL_S"))"
note "no-op make peak RSS: $(mib "$NOOP_RSS") MiB   (target <= $TARGET_RSS_MIB MiB: $(verdict "$(mib "$NOOP_RSS")" "<=" "$TARGET_RSS_MIB"))"
note "status:              min $STATUS_MIN s, median $STATUS_MED s   (target <= $TARGET_WALL_S s: $(verdict "$STATUS_MED" "<=" "$TARGET_WALL_S"))"
note "status peak RSS:     $(mib "$STATUS_RSS") MiB   (target <= $TARGET_RSS_MIB MiB: $(verdict "$(mib "$STATUS_RSS")" "<=" "$TARGET_RSS_MIB"))"
echo

# ---------------------------------------------------------------- 3. one changed episode

echo "== 3. one changed episode out of $N, $CHANGE_REPS runs (a different episode each time)"
walls=()
for (( r = 1; r <= CHANGE_REPS; r++ )); do
  printf -v name 'ep%06d' $(( (r * N) / (CHANGE_REPS + 1) ))
  printf 'changed in run %d\n' "$r" >>"$WS/data/$name.txt"
  timed "${GP[@]}" make -j "$JOBS"
  parse_make "$WORK/last.out"
  (( BUILT == 7 && UPTODATE == 6 * N - 6 && FAILED == 0 )) \
    || die "after changing demos/$name: $BUILT built, $UPTODATE up to date, $FAILED failed (want 7, $((6 * N - 6)), 0)"
  echo "  demos/$name: ${WALL} s, $BUILT built, $UPTODATE up to date"
  walls+=("$WALL")
done
read -r CHANGE_MIN CHANGE_MED <<<"$(min_med "${walls[@]}")"
timed "${GP[@]}" make -j "$JOBS"
parse_make "$WORK/last.out"
(( BUILT == 0 )) || die "make after the changed-episode runs built $BUILT (want 0)"
note "one changed episode: min $CHANGE_MIN s, median $CHANGE_MED s; exactly 7 built each time (s1..s6 + summary)   (target <= $TARGET_CHANGE_S s: $(verdict "$CHANGE_MED" "<=" "$TARGET_CHANGE_S"))"
echo

# ---------------------------------------------------------------- 3b. the baseline binary

# noop_series BINARY: REPS no-op makes and statuses of BINARY on $WS; sets B_NOOP_MED B_STATUS_MED
# B_RSS (the baseline has no index: its no-op reads every manifest record).
noop_series() {
  local bin=$1 r walls=() swalls=() rsss=()
  for (( r = 1; r <= REPS; r++ )); do
    timed "$bin" -w "$WS" make -j "$JOBS"
    parse_make "$WORK/last.out"
    (( BUILT == 0 )) || die "baseline no-op make built $BUILT"
    walls+=("$WALL"); rsss+=("$RSS_KIB")
    timed "$bin" -w "$WS" status
    swalls+=("$WALL"); rsss+=("$RSS_KIB")
    echo "  baseline run $r: make ${walls[-1]} s, status $WALL s"
  done
  read -r _ B_NOOP_MED <<<"$(min_med "${walls[@]}")"
  read -r _ B_STATUS_MED <<<"$(min_med "${swalls[@]}")"
  B_RSS=$(max_of "${rsss[@]}")
}

if [[ -n $BASELINE_BIN ]]; then
  echo "== 3b. baseline $BASELINE_BIN on the same workspace, $REPS runs"
  noop_series "$BASELINE_BIN"
  note "baseline no-op make: median $B_NOOP_MED s; status: median $B_STATUS_MED s; peak RSS $(mib "$B_RSS") MiB   (speedup make $(div "$B_NOOP_MED" "$NOOP_MED")x, status $(div "$B_STATUS_MED" "$STATUS_MED")x)"
  timed "${GP[@]}" make -j "$JOBS"  # the baseline changed nothing the index vouches for
  parse_make "$WORK/last.out"
  (( BUILT == 0 )) || die "make after the baseline's runs built $BUILT (want 0)"
  if [[ $BASELINE_INIT == 1 ]]; then
    BWS=$WORK/baseline
    mkdir -p "$BWS"
    cp -r "$WS/data" "$BWS/data"  # the sources as section 3 left them, for the byte comparison
    "$BASELINE_BIN" init "$BWS" --source data --pattern '*.txt' >/dev/null
    t0=$EPOCHREALTIME
    "$BASELINE_BIN" -w "$BWS" make -j "$JOBS" >"$WORK/last.out" 2>"$WORK/last.err" \
      || die "baseline initial make failed"
    B_INIT_WALL=$(awk -v a="$t0" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')
    echo "  baseline initial make: $B_INIT_WALL s"
    parse_make "$WORK/last.out"
    (( BUILT == 6 * N + 1 )) || die "baseline initial make built $BUILT"
    cmp <(cd "$WS/out" && find . -type f -exec md5sum {} + | sort) \
        <(cd "$BWS/out" && find . -type f -exec md5sum {} + | sort) >/dev/null \
      || die "baseline and new builds differ in their outputs"
    SPEEDUP=$(div "$B_INIT_WALL" "$INIT_WALL")
    note "baseline initial make -j $JOBS: $B_INIT_WALL s (outputs byte-identical to this build's); speedup ${SPEEDUP}x   (target >= ${TARGET_INIT_SPEEDUP}x: $(verdict "$SPEEDUP" ">=" "$TARGET_INIT_SPEEDUP"))"
    rm -rf "$BWS"
  fi
  echo
fi

# ---------------------------------------------------------------- 4. Snakemake comparison

SNAKE_LINE=""
if [[ $SNAKEMAKE != 1 ]]; then
  SNAKE_LINE="snakemake comparison skipped (SNAKEMAKE=$SNAKEMAKE)"
elif ! ensure_pkg 'command -v snakemake' snakemake; then
  SNAKE_LINE="snakemake comparison skipped (snakemake could not be installed)"
fi

# write_snakefile DIR: six chained wildcard rules per episode + one aggregate, like the bench layout.
write_snakefile() {
  {
    cat <<'EOF'
EPS = sorted(glob_wildcards("data/{ep}.txt").ep)

rule all:
    input: "out/summary/index.txt"

# Like giftprep's dataset stage `summary`: one line per episode from its s6 output.
rule summary:
    input: expand("out/s6/{ep}/out.txt", ep=EPS)
    output: "out/summary/index.txt"
    run:
        with open(output[0], "w") as out:
            for path in input:
                with open(path) as f:
                    out.write(path + " " + str(len(f.read())) + "\n")

rule s1:
    input: "data/{ep}.txt"
    output: "out/s1/{ep}/out.txt"
    shell: "cat {input} > {output} && echo s1 >> {output}"
EOF
    local k
    for k in 2 3 4 5 6; do
      printf '\nrule s%d:\n    input: "out/s%d/{ep}/out.txt"\n    output: "out/s%d/{ep}/out.txt"\n' "$k" $((k - 1)) "$k"
      printf '    shell: "cat {input} > {output} && echo s%d >> {output}"\n' "$k"
    done
  } >"$1/Snakefile"
}

# fake_build DIR: writes every s1..s6 output exactly as the rules would, with mtimes in
# dependency order (sources at T, s1 at T+1 s, ..., s6 at T+6 s; T an hour ago), so Snakemake
# sees them up to date. (A real Snakemake build of 6 x 10,000 shell jobs takes far too long.)
fake_build() {
  python3 - "$1" <<'EOF'
import os, sys, time
root = sys.argv[1]
data = os.path.join(root, "data")
eps = sorted(f[:-4] for f in os.listdir(data) if f.endswith(".txt"))
t0 = int(time.time()) - 3600
for ep in eps:
    os.utime(os.path.join(data, ep + ".txt"), (t0, t0))
for k in range(1, 7):
    for ep in eps:
        src = os.path.join(data, ep + ".txt") if k == 1 else os.path.join(root, "out", "s%d" % (k - 1), ep, "out.txt")
        dst = os.path.join(root, "out", "s%d" % k, ep, "out.txt")
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        with open(src) as f:
            text = f.read()
        with open(dst, "w") as f:
            f.write(text + "s%d\n" % k)
        os.utime(dst, (t0 + k, t0 + k))
EOF
}

# sm DIR ARGS...: the snakemake command line for the workflow in DIR (an array, for /usr/bin/time).
sm() { SM=(snakemake -s "$1/Snakefile" -d "$1" --cores "$JOBS" "${@:2}"); }

# snake_prepare DIR COUNT: sources, Snakefile, outputs (fake_build) and a real build of `summary`,
# then checks that `snakemake -n` has nothing to do.
snake_prepare() {
  local dir=$1 count=$2
  make_sources "$dir/data" "$count"
  write_snakefile "$dir"
  fake_build "$dir"
  sm "$dir"; timed "${SM[@]}"   # only the aggregate rule is left to run
  SM_SUMMARY_WALL=$WALL
  sm "$dir" -n; timed "${SM[@]}"
  grep -q "Nothing to be done" "$WORK/last.out" "$WORK/last.err" \
    || die "snakemake -n in $dir still has work to do after the build"
}

# snake_noop DIR: times the no-op `snakemake --cores JOBS` and `-n`; sets SM_MIN SM_MED SM_RSS
# SMN_MIN SMN_MED. Stops repeating once one run takes longer than SNAKE_MAX_S.
snake_noop() {
  local dir=$1 r noop walls=() nwalls=() rsss=()
  for (( r = 1; r <= SNAKE_REPS; r++ )); do
    sm "$dir"; timed "${SM[@]}"
    grep -q "Nothing to be done" "$WORK/last.out" "$WORK/last.err" || die "snakemake in $dir was not a no-op"
    echo "  snakemake --cores $JOBS    run $r: ${WALL} s, $(mib "$RSS_KIB") MiB"
    noop=$WALL; walls+=("$WALL"); rsss+=("$RSS_KIB")
    sm "$dir" -n; timed "${SM[@]}"
    echo "  snakemake --cores $JOBS -n run $r: ${WALL} s"
    nwalls+=("$WALL")
    awk -v w="$noop" -v m="$SNAKE_MAX_S" 'BEGIN { exit !(w > m) }' && break
  done
  read -r SM_MIN SM_MED <<<"$(min_med "${walls[@]}")"
  read -r SMN_MIN SMN_MED <<<"$(min_med "${nwalls[@]}")"
  SM_RSS=$(max_of "${rsss[@]}")
}

if [[ -z $SNAKE_LINE ]]; then
  echo "== 4. Snakemake comparison ($(snakemake --version 2>/dev/null | head -n 1)), --cores $JOBS"

  # Sanity check at 5 episodes: a real Snakemake build gives exactly what fake_build writes.
  chk_real=$WORK/sm-check-real chk_fake=$WORK/sm-check-fake
  make_sources "$chk_real/data" 5; write_snakefile "$chk_real"
  sm "$chk_real"; timed "${SM[@]}"
  make_sources "$chk_fake/data" 5; write_snakefile "$chk_fake"; fake_build "$chk_fake"; sm "$chk_fake"; timed "${SM[@]}"
  diff -r "$chk_real/out" "$chk_fake/out" >/dev/null || die "fake_build output differs from a real snakemake build"
  echo "  check: a real snakemake build of 5 episodes matches the generated outputs"

  EXTRAPOLATED=0
  if (( N > 2000 )); then
    declare -A SMALL=()
    for n in 1000 2000; do
      snake_prepare "$WORK/sm-$n" "$n"
      snake_noop "$WORK/sm-$n"
      SMALL[$n]=$SM_MED
      note "snakemake no-op at $n episodes: min $SM_MIN s, median $SM_MED s (-n: median $SMN_MED s)"
      rm -rf "$WORK/sm-$n"
    done
    # Straight line through the two medians (snakemake is at least linear in jobs).
    PRED=$(awk -v a="${SMALL[1000]}" -v b="${SMALL[2000]}" -v n="$N" \
      'BEGIN { slope = (b - a) / 1000; printf "%.1f", a + slope * (n - 1000) }')
    note "snakemake no-op at $N episodes predicted from those: $PRED s"
    if awk -v p="$PRED" -v m="$SNAKE_MAX_S" 'BEGIN { exit !(p > m) }'; then EXTRAPOLATED=1; fi
  fi

  if (( EXTRAPOLATED )); then
    SM_AT_N=$PRED
    SNAKE_LINE="snakemake no-op at $N episodes: $PRED s EXTRAPOLATED (not measured: over ${SNAKE_MAX_S} s) by a straight line through the medians at 1,000 and 2,000 episodes"
  else
    echo "  preparing $N episodes for snakemake (generated outputs, real build of the aggregate rule)"
    snake_prepare "$WORK/sm-$N" "$N"
    echo "  aggregate rule build (DAG of $((6 * N + 2)) jobs, 1 to run): $SM_SUMMARY_WALL s"
    snake_noop "$WORK/sm-$N"
    SM_AT_N=$SM_MED
    SNAKE_LINE="snakemake no-op at $N episodes (measured): --cores $JOBS min $SM_MIN s, median $SM_MED s, peak RSS $(mib "$SM_RSS") MiB; -n min $SMN_MIN s, median $SMN_MED s"
  fi
  note "$SNAKE_LINE"
  RATIO=$(div "$SM_AT_N" "$NOOP_MED")
  note "ratio snakemake / giftprep no-op (medians): ${RATIO}x   (target >= ${TARGET_RATIO}x: $(verdict "$RATIO" ">=" "$TARGET_RATIO"))"
else
  note "$SNAKE_LINE"
fi
echo

# ---------------------------------------------------------------- 5. summary

echo "================ engine benchmark summary ================"
echo "$("$BIN" --version 2>/dev/null | head -n 1) ($BIN), $N episodes x 6 stages + summary, -j $JOBS"
echo "machine: $(nproc) cores, load average at end $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%s\n' "${SUMMARY[@]}"
echo "=========================================================="
