#!/usr/bin/env bash
# One shard of a ceslam study per array task: task i of n runs `--shard i/n` into
# $CESLAM_STORE/shard-i-of-n. Submit it with scripts/slurm/submit-study.sh, which sets the
# variables below and queues the dependent merge job. Every task runs with --resume, so a
# requeued or preempted task carries on where it stopped.
#
# Resources: one task per shard. The CPU backend runs one mission per core (--jobs defaults to
# the task's cores), so raise --cpus-per-task rather than the shard count for CPU studies.
# GPU studies: set `backend = "gpu"` (or "auto") in the spec and request one GPU per task:
#   sbatch --gres=gpu:1 ...   (submit-study.sh passes extra sbatch arguments through)
#SBATCH --job-name=ceslam-study
#SBATCH --output=ceslam-study-%A_%a.out
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=24:00:00
#SBATCH --requeue
set -euo pipefail
: "${CESLAM_SPEC:?path of the study spec}"
: "${CESLAM_STORE:?folder for the shard stores}"
: "${CESLAM_SHARDS:?number of shards (the array size)}"
: "${CESLAM_BIN:=ceslam}"
i=${SLURM_ARRAY_TASK_ID:?run as an array job}
n=$CESLAM_SHARDS
cores=${SLURM_CPUS_PER_TASK:-1}
exec "$CESLAM_BIN" study "$CESLAM_SPEC" --shard "$i/$n" --resume --quiet \
  --jobs "$cores" --out "$CESLAM_STORE/shard-$i-of-$n"
