#!/usr/bin/env bash
# Joins the shard stores of a study into $CESLAM_STORE/merged and draws its figures. Queued
# by scripts/slurm/submit-study.sh to start after every array task succeeded.
#SBATCH --job-name=ceslam-merge
#SBATCH --output=ceslam-merge-%j.out
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
set -euo pipefail
: "${CESLAM_STORE:?folder of the shard stores}"
: "${CESLAM_SHARDS:?number of shards}"
: "${CESLAM_BIN:=ceslam}"
n=$CESLAM_SHARDS
shards=()
for ((i = 0; i < n; i++)); do shards+=("$CESLAM_STORE/shard-$i-of-$n"); done
"$CESLAM_BIN" study merge --out "$CESLAM_STORE/merged" "${shards[@]}"
if [ "${CESLAM_PLOT:-1}" = 1 ]; then
  "$CESLAM_BIN" plot "$CESLAM_STORE/merged" --quiet || echo "note: figures not drawn" >&2
fi
