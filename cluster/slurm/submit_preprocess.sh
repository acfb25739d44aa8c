#!/usr/bin/env bash
# Submits the preprocessing job array (N tasks) and the merge step that runs after all of them succeed.
#   RDVO_PREPROCESS_ARGS="--kitti-raw /data/raw" RDVO_OUT=/data/shards bash cluster/slurm/submit_preprocess.sh N [sbatch args...]
# Prints the two job ids ("array_id merge_id").
set -euo pipefail
n=${1:?usage: submit_preprocess.sh N_TASKS [sbatch args...]}
shift
here=$(cd "$(dirname "$0")" && pwd)
array_id=$(sbatch --parsable --array=0-$((n - 1)) --export=ALL,RDVO_STAGE=array "$@" "$here/preprocess.sbatch")
merge_id=$(sbatch --parsable --dependency=afterok:"$array_id" --cpus-per-task=1 \
  --export=ALL,RDVO_STAGE=merge --job-name=rdvo-merge --output=rdvo-preprocess-merge-%j.out "$@" \
  "$here/preprocess.sbatch")
echo "$array_id $merge_id"
