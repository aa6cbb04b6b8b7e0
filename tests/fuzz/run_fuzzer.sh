#!/usr/bin/env bash
# Runs one fuzz target of a GIFTPREP_FUZZ build: run_fuzzer.sh BUILD_DIR TARGET [libFuzzer args].
# New inputs go to a scratch folder (BUILD_DIR/fuzz/new-corpus/TARGET, emptied first unless
# GIFTPREP_FUZZ_KEEP_CORPUS=1), never into the committed seeds tests/fuzz/corpus/TARGET; crash
# inputs go to BUILD_DIR/fuzz/crashes/TARGET.
# The target's -max_len and extra read-only seed folders come from BUILD_DIR/fuzz/targets.txt.
set -euo pipefail
build=$1 target=$2
shift 2
source_dir="$(cd "$(dirname "$0")/../.." && pwd)"
line=$(grep "^$target " "$build/fuzz/targets.txt" || true)
if [ -z "$line" ]; then
  echo "run_fuzzer: no fuzz target '$target' (targets: $(cut -d' ' -f1 "$build/fuzz/targets.txt" | tr '\n' ' '))" >&2
  exit 2
fi
read -r _ max_len extra <<<"$line"
seeds=("$source_dir/tests/fuzz/corpus/$target")
IFS=: read -r -a extra_dirs <<<"${extra:-}"
for d in "${extra_dirs[@]}"; do
  [ -d "$d" ] && seeds+=("$d")
done
scratch="$build/fuzz/new-corpus/$target"
crashes="$build/fuzz/crashes/$target"
[ "${GIFTPREP_FUZZ_KEEP_CORPUS:-0}" = 1 ] || rm -rf "$scratch"
mkdir -p "$scratch" "$crashes"
export ASAN_OPTIONS="${ASAN_OPTIONS:-halt_on_error=1:detect_leaks=1:abort_on_error=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}"
# hdf5_source forks a checking process per read: a small quarantine keeps this process, and so
# each fork, small (40 inputs/s instead of 25). A file that makes libhdf5 loop costs its check 2 s.
if [ "$target" = hdf5_source ]; then
  ASAN_OPTIONS="$ASAN_OPTIONS:quarantine_size_mb=8"
  export GIFTPREP_HDF5_CHECK_TIMEOUT_S=2
fi
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$source_dir/tests/fuzz/lsan.supp:print_suppressions=0}"
# Temp files of the targets go to a private folder, removed afterwards.
tmp=$(mktemp -d "${TMPDIR:-/tmp}/giftprep-fuzz-$target.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
TMPDIR="$tmp" "$build/fuzz/${target}_fuzz" -rss_limit_mb=4096 -malloc_limit_mb=1024 -timeout=20 \
  -max_len="$max_len" -artifact_prefix="$crashes/" -print_final_stats=1 "$@" "$scratch" "${seeds[@]}"
