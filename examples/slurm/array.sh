#!/usr/bin/env bash
# A large bgn sweep spread over a Slurm job array: each array task runs one balanced,
# deterministic slice (`--shard K/N`) into its own directory; a last job merges them into
# one output set, identical to that of a single-machine run.
#
#   sbatch examples/slurm/array.sh my_sweep.toml          # submits the array and the merge
#
# `bgn` must be on the PATH of the compute nodes (`cargo install --path .`). Edit the
# #SBATCH lines for your cluster (partition, GPU request, time limit).
#SBATCH --job-name=bgn-sweep
#SBATCH --array=1-16
#SBATCH --cpus-per-task=8
#SBATCH --time=02:00:00
#SBATCH --output=bgn-%A_%a.log
#SBATCH --signal=B:INT@120     # Ctrl-C two minutes before the time limit: a clean stop
##SBATCH --gres=gpu:1          # uncomment to run each slice on a GPU

set -euo pipefail
SWEEP=${1:?usage: sbatch array.sh SWEEP.toml}
N=${SLURM_ARRAY_TASK_COUNT:-16}
K=${SLURM_ARRAY_TASK_ID:?run this script with sbatch --array=1-N}
OUT=shards/${SLURM_ARRAY_JOB_ID}/$K

# The first task submits the merge, to start once every task of the array has succeeded.
if [ "$K" = "${SLURM_ARRAY_TASK_MIN:-1}" ]; then
    DIRS=$(seq -f "shards/${SLURM_ARRAY_JOB_ID}/%g" 1 "$N" | tr '\n' ' ')
    sbatch --dependency=afterok:"$SLURM_ARRAY_JOB_ID" --job-name=bgn-merge \
        --output=bgn-merge-%j.log \
        --wrap="bgn merge $DIRS --out results/${SLURM_ARRAY_JOB_ID}"
fi

# A task stopped by the signal above leaves an interrupted run (exit status 130) with
# everything needed to continue: requeue it (`scontrol requeue <jobid>_<K>`; the directory
# keeps its name) and it resumes where it stopped. The merge waits for `afterok`, so after
# such a failure run its `bgn merge ...` line by hand once every slice is complete.
if [ -f "$OUT/manifest.json" ] && grep -q '"complete": false' "$OUT/manifest.json"; then
    exec bgn run --resume "$OUT"
fi
exec bgn run "$SWEEP" --shard "$K/$N" --out "$OUT"
