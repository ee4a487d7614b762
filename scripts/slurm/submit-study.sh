#!/usr/bin/env bash
# Submits a ceslam study to Slurm: an array of SHARDS tasks (scripts/slurm/study-array.sbatch)
# and a merge job that starts once all of them succeeded (scripts/slurm/merge.sbatch).
#
#   scripts/slurm/submit-study.sh SPEC.toml SHARDS STORE_DIR [extra sbatch arguments...]
#
# STORE_DIR must be on a file system every node sees; the merged store is STORE_DIR/merged.
# Extra arguments go to both sbatch calls before the script, e.g. --partition=gpu --gres=gpu:1
# (the merge job ignores a GPU it does not use; pass GPU requests with CESLAM_ARRAY_ARGS to
# keep them off the merge job). CESLAM_BIN names the binary (default: ceslam on PATH).
# Prints the two job ids: "ARRAY_ID MERGE_ID".
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,12p' "$0" >&2
  exit 2
fi
spec=$(realpath "$1"); shards=$2; store=$(realpath -m "$3"); shift 3
here=$(dirname "$(realpath "$0")")
bin=${CESLAM_BIN:-$(command -v ceslam || true)}
[ -n "$bin" ] || { echo "ceslam not on PATH; set CESLAM_BIN" >&2; exit 2; }
bin=$(realpath "$bin")
mkdir -p "$store"
export CESLAM_SPEC="$spec" CESLAM_STORE="$store" CESLAM_SHARDS="$shards" CESLAM_BIN="$bin"
read -r -a array_args <<<"${CESLAM_ARRAY_ARGS:-}"
array=$(sbatch --parsable --export=ALL --array="0-$((shards - 1))" --chdir="$store" \
  "${array_args[@]}" "$@" "$here/study-array.sbatch")
array=${array%%;*}
merge=$(sbatch --parsable --export=ALL --dependency="afterok:$array" --kill-on-invalid-dep=yes \
  --chdir="$store" "$@" "$here/merge.sbatch")
echo "${array} ${merge%%;*}"
