#!/bin/bash
# giftprep's per-episode stages as a Slurm job array: array task I of N runs
#   giftprep -w "$WORKSPACE" make --shard I/N -k --wait -j "$SLURM_CPUS_PER_TASK"
# --shard is 0-based (I in [0, N-1]), as SLURM_ARRAY_TASK_ID is with --array=0-(N-1). Each task
# builds the episodes whose id hashes to its shard; no two tasks write the same file. The dataset
# stages (cache_index, affordance_stats, report) wait for giftprep-final.sbatch.
#
# Submit with tools/slurm/submit, or by hand from the workspace folder:
#   mkdir -p .giftprep/slurm && sbatch --array=0-3 tools/slurm/giftprep-array.sbatch
# Rerun one task K of an N-task array (SLURM_ARRAY_TASK_COUNT is 1 then, so N is given):
#   GIFTPREP_SHARDS=N sbatch --array=K tools/slurm/giftprep-array.sbatch
#
# Environment (sbatch exports the submitting shell's by default):
#   WORKSPACE           the workspace folder on the shared filesystem (default: the submit folder)
#   GIFTPREP            the giftprep binary, reachable from every node (default: giftprep on PATH)
#   GIFTPREP_SHARDS     N, the shard count (default: SLURM_ARRAY_TASK_COUNT of a whole 0-(N-1) array)
#   GIFTPREP_MAKE_ARGS  extra make arguments, word-split (targets, e.g. "cache")
#
#SBATCH --job-name=giftprep
#SBATCH --array=0-3
#SBATCH --cpus-per-task=4
#SBATCH --ntasks=1
#SBATCH --nodes=1
#SBATCH --output=.giftprep/slurm/%x-%A_%a.out
set -euo pipefail

ws="${WORKSPACE:-${SLURM_SUBMIT_DIR:-$PWD}}"
giftprep="${GIFTPREP:-giftprep}"
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "giftprep-array: not an array task; submit with sbatch --array=0-(N-1)" >&2
  exit 2
fi
index="$SLURM_ARRAY_TASK_ID"
count="${GIFTPREP_SHARDS:-}"
if [ -z "$count" ]; then
  # Only a whole array 0-(N-1) tells N: a resubmitted index (--array=2) has a task count of 1.
  if [ "${SLURM_ARRAY_TASK_MIN:-}" != 0 ] ||
    [ "$((SLURM_ARRAY_TASK_MAX + 1))" != "${SLURM_ARRAY_TASK_COUNT:-}" ]; then
    echo "giftprep-array: --array is not 0-(N-1) (min ${SLURM_ARRAY_TASK_MIN:-?}," \
      "max ${SLURM_ARRAY_TASK_MAX:-?}, count ${SLURM_ARRAY_TASK_COUNT:-?});" \
      "set GIFTPREP_SHARDS to the shard count N of the original array" >&2
    exit 2
  fi
  count="$SLURM_ARRAY_TASK_COUNT"
fi
jobs="${SLURM_CPUS_PER_TASK:-1}"

echo "giftprep-array: job ${SLURM_ARRAY_JOB_ID:-?}_$index on $(hostname -s): shard $index/$count," \
  "-j $jobs, workspace $ws"
# -k: one failed episode does not stop the shard (it is recorded; the task exits 1).
# --wait: queue behind a plain `make` holding the workspace lock instead of exiting 3.
# shellcheck disable=SC2086  # GIFTPREP_MAKE_ARGS is word-split on purpose
exec "$giftprep" -w "$ws" make --shard "$index/$count" -k --wait -j "$jobs" --progress plain \
  ${GIFTPREP_MAKE_ARGS:-}
