#!/bin/bash
# The final job after a giftprep array (giftprep-array.sbatch): a plain
#   giftprep -w "$WORKSPACE" make -k --wait -j "$SLURM_CPUS_PER_TASK"
# It finds the array's episodes up to date, builds whatever a failed or killed task left stale (in
# this one job), records what fails, and then runs the dataset stages (cache_index,
# affordance_stats, report), which never run under --shard. Exit 1 means an item failed: see the
# summary in this job's log and `giftprep -w "$WORKSPACE" status --explain`.
#
# tools/slurm/submit submits it with --dependency=afterany:<array job id>. By hand:
#   sbatch --dependency=afterany:1234 tools/slurm/giftprep-final.sbatch
#
# Environment: WORKSPACE, GIFTPREP, GIFTPREP_MAKE_ARGS, as for giftprep-array.sbatch.
#
#SBATCH --job-name=giftprep-final
#SBATCH --cpus-per-task=4
#SBATCH --ntasks=1
#SBATCH --nodes=1
#SBATCH --output=.giftprep/slurm/%x-%j.out
set -euo pipefail

ws="${WORKSPACE:-${SLURM_SUBMIT_DIR:-$PWD}}"
giftprep="${GIFTPREP:-giftprep}"
jobs="${SLURM_CPUS_PER_TASK:-1}"

echo "giftprep-final: job ${SLURM_JOB_ID:-?} on $(hostname -s): -j $jobs, workspace $ws"
# shellcheck disable=SC2086  # GIFTPREP_MAKE_ARGS is word-split on purpose
exec "$giftprep" -w "$ws" make -k --wait -j "$jobs" --progress plain ${GIFTPREP_MAKE_ARGS:-}
