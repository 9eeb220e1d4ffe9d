#!/usr/bin/env bash
# A bgn sweep spread over a Slurm job array. Array task K of N runs the K-th balanced,
# deterministic slice (`bgn run --shard K/N`) into its own shard directory; the task that
# finds every shard complete merges them (`bgn merge`) into one output set, identical to
# that of a single-machine run. No dependency job: the merge happens by itself, once, also
# after requeues and resubmissions.
#
#   sbatch --array=1-16 --cpus-per-task=8 examples/slurm/array.sh my.toml [bgn run args]
#
# The array (`--array=1-N`) and the CPUs per task come from the sbatch command line; bgn
# runs RAYON_NUM_THREADS=$SLURM_CPUS_PER_TASK threads (1 without --cpus-per-task). Extra
# arguments (`--backend cpu`, `--precision f64`, ...) go to `bgn run`; a resumed shard keeps
# the settings it started with.
#
# Where things go (relative to the directory sbatch was run in):
#   $BGN_RUN_DIR             default bgn-runs/<sweep name>-<hash of the sweep file's contents
#                            and the extra arguments>: the same sweep, resubmitted, finds
#                            its shards again
#   $BGN_RUN_DIR/shard-K-of-N  shard K (resumed if interrupted, skipped if complete)
#   $BGN_RUN_DIR/merged        the merged result (written once, when all N are complete)
#   bgn-<array job id>_<K>.log the task's log, appended to across requeues
#
# A task stopped before its time limit (the --signal line below), by `scancel` or by a
# requeue exits with status 130 (SIGINT) or 143 (SIGTERM) and leaves a resumable shard:
# `scontrol requeue <jobid>_<K>` (or resubmitting the same command) continues it.
# Set BGN_SHARDS=N to resubmit only some tasks of an N-shard run (`--array=3,7`).
#
# `bgn` must be on the PATH of the compute nodes (`cargo install --path .`). Edit the
# #SBATCH lines for your cluster (partition, GPU request, time limit).
#SBATCH --job-name=bgn-sweep
#SBATCH --time=02:00:00
#SBATCH --output=bgn-%A_%a.log
#SBATCH --open-mode=append     # a requeued task appends to its log instead of truncating it
#SBATCH --requeue              # a stopped task (exit status 130 or 143) may be requeued
#SBATCH --signal=B:INT@120     # Ctrl-C two minutes before the time limit: a clean stop
##SBATCH --gres=gpu:1          # uncomment to run each slice on a GPU

set -euo pipefail
SWEEP=${1:?usage: sbatch --array=1-N [--cpus-per-task=C] array.sh SWEEP.toml [bgn run args]}
shift
K=${SLURM_ARRAY_TASK_ID:?run this script with sbatch --array=1-N}
if [ -n "${BGN_SHARDS:-}" ]; then
    N=$BGN_SHARDS
else
    N=${SLURM_ARRAY_TASK_COUNT:?run this script with sbatch --array=1-N}
    if [ "${SLURM_ARRAY_TASK_MIN:-1}" != 1 ] || [ "${SLURM_ARRAY_TASK_MAX:-$N}" != "$N" ]; then
        echo "bgn-array: the array must be 1-N (got" \
            "${SLURM_ARRAY_TASK_MIN}-${SLURM_ARRAY_TASK_MAX} with $N tasks);" \
            "set BGN_SHARDS=N to run only some shards of N" >&2
        exit 2
    fi
fi
if ! [ "$K" -ge 1 ] 2>/dev/null || ! [ "$K" -le "$N" ]; then
    echo "bgn-array: task $K is not a shard of 1..$N" >&2
    exit 2
fi
if ! command -v bgn >/dev/null; then
    echo "bgn-array: bgn is not on PATH (cargo install --path .)" >&2
    exit 2
fi
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}

if [ -z "${BGN_RUN_DIR:-}" ]; then
    name=$(basename "$SWEEP" .toml)
    hash=$({ cat "$SWEEP"; printf '\0%s' "$@"; } | sha256sum | cut -c1-12)
    BGN_RUN_DIR=bgn-runs/$name-$hash
fi
OUT=$BGN_RUN_DIR/shard-$K-of-$N
MERGED=$BGN_RUN_DIR/merged
mkdir -p "$BGN_RUN_DIR"
echo "bgn-array: task $K/$N, job ${SLURM_JOB_ID:-?} (restart ${SLURM_RESTART_COUNT:-0})" \
    "on $(hostname), $RAYON_NUM_THREADS threads, $(date -u '+%F %T') UTC, shard in $OUT"

complete() { grep -qs '"complete": true' "$1/manifest.json"; }
interrupted() { grep -qs '"complete": false' "$1/manifest.json"; }

# Runs bgn in the background and waits for it, so that this shell can merge afterwards.
# A signal to this shell is passed on to bgn as SIGINT, which stops it cleanly at its next
# output time: SIGINT sent to the shell alone (--signal=B:INT, `scancel --batch
# --signal=INT`), and SIGTERM. Slurm sends SIGTERM (scancel, requeue, time limit,
# preemption) to every process of the job, so bgn also gets its own; passing it on as
# SIGTERM would be a second one, which makes bgn quit at once instead of stopping cleanly.
run_bgn() {
    bgn "$@" &
    local pid=$! rc=0
    trap 'kill -INT "$pid" 2>/dev/null || true' INT
    trap 'echo "bgn-array: SIGTERM: bgn stops within a second"
          kill -INT "$pid" 2>/dev/null || true' TERM
    while :; do
        rc=0
        wait "$pid" || rc=$? # returns early (status > 128) when a trap runs
        kill -0 "$pid" 2>/dev/null || break
    done
    # bgn has exited. Waiting again gives its status also when a trap cut the last wait
    # short as it exited (127: the status was already collected above).
    local again=0
    wait "$pid" 2>/dev/null || again=$?
    [ "$again" = 127 ] || rc=$again
    trap - INT TERM
    return "$rc"
}

if complete "$OUT"; then
    echo "bgn-array: shard $K/$N is already complete"
elif interrupted "$OUT"; then
    echo "bgn-array: resuming $OUT"
    run_bgn run --resume "$OUT" || exit $?
else
    run_bgn run "$SWEEP" --shard "$K/$N" --out "$OUT" "$@" || exit $?
fi

# The merge: whichever task finds all N shards complete runs it, under a lock; the others
# then find the merged result complete and leave it alone.
for ((i = 1; i <= N; i++)); do
    if ! complete "$BGN_RUN_DIR/shard-$i-of-$N"; then
        echo "bgn-array: shard $i/$N is not complete yet; its task will merge"
        exit 0
    fi
done
(
    flock 9
    if complete "$MERGED"; then
        echo "bgn-array: $MERGED is already merged"
        exit 0
    fi
    DIRS=()
    for ((i = 1; i <= N; i++)); do DIRS+=("$BGN_RUN_DIR/shard-$i-of-$N"); done
    echo "bgn-array: merging $N shards into $MERGED"
    bgn merge "${DIRS[@]}" --out "$MERGED"
    echo "bgn-array: merged $N shards into $MERGED"
) 9>>"$BGN_RUN_DIR/merge.lock"
