#!/usr/bin/env bash
# The cluster pipeline on one machine, without Slurm: preprocessing split into N tasks (as the job array
# does) + merge, then R-rank training with mpirun (root-safe flags set). SIGINT/SIGTERM is forwarded to
# the ranks as SIGUSR1, so they checkpoint and exit; rerunning resumes.
#   bash cluster/local.sh --input "--kitti-odom /data/odom --sequences 00" --out RUN [--tasks 2] [--ranks 2]
#                         [--threads 1] [--train-args "--config small --mode supervised"]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
RDVO_BIN=${RDVO_BIN:-$here/build/apps/rdvo}
input="" out="" tasks=2 ranks=2 threads=1 train_args=""
while [ $# -gt 0 ]; do
  case "$1" in
    --input) input=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --tasks) tasks=$2; shift 2 ;;
    --ranks) ranks=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --train-args) train_args=$2; shift 2 ;;
    *) echo "local.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[ -n "$input" ] && [ -n "$out" ] || { echo "local.sh: --input and --out are required" >&2; exit 2; }
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=$threads
mkdir -p "$out"
if [ ! -f "$out/shards/manifest.json" ]; then
  for i in $(seq 0 $((tasks - 1))); do
    # shellcheck disable=SC2086
    "$RDVO_BIN" preprocess $input --out "$out/shards" --task-index "$i" --task-count "$tasks" &
  done
  wait
  "$RDVO_BIN" preprocess --merge-manifests --out "$out/shards"
fi
resume=()
[ -f "$out/train/latest" ] && resume=(--resume "$out/train")
# shellcheck disable=SC2086
mpirun -np "$ranks" --oversubscribe --bind-to none -x OMP_NUM_THREADS \
  "$RDVO_BIN" train --data "$out/shards" --out "$out/train" --threads "$threads" $train_args "${resume[@]}" &
pid=$!
trap 'kill -USR1 $pid 2>/dev/null' INT TERM
wait $pid || wait $pid
