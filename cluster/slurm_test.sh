#!/usr/bin/env bash
# End-to-end test of the sbatch files on a real single-node Slurm (slurm-wlm + munge on localhost):
#  1. rdvo synth → preprocess.sbatch as a 2-task job array + the merge step (afterok) → manifest.json;
#  2. train.sbatch with 2 ranks → checkpoint; then a preemption: SIGTERM to the batch shell makes the
#     ranks checkpoint and the job requeue itself, and the requeued run resumes to the final step.
# Usage: cluster/slurm_test.sh RDVO_BIN      (exit 77 = skipped: Slurm not installed)
set -euo pipefail
RDVO_BIN=$(readlink -f "${1:?usage: slurm_test.sh RDVO_BIN}")
here=$(cd "$(dirname "$0")" && pwd)
for b in slurmctld slurmd munged sbatch; do
  command -v "$b" >/dev/null || { echo "SKIP: $b not installed (apt-get install slurm-wlm munge)"; exit 77; }
done
work=$(mktemp -d /tmp/rdvo-slurm-XXXXXX)
cleanup() { bash "$here/slurm_local.sh" stop "$work/slurm" >/dev/null 2>&1 || true; [ -n "${RDVO_KEEP_TMP:-}" ] || rm -rf "$work"; }
trap cleanup EXIT
eval "$(bash "$here/slurm_local.sh" start "$work/slurm" | grep '^SLURM_CONF=')"
export SLURM_CONF OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 RDVO_BIN
cd "$work"

wait_job() {  # wait_job ID TIMEOUT_S: until the job has left the queue; fails on timeout
  local id=$1 limit=$2 t=0
  while squeue -h -j "$id" 2>/dev/null | grep -q .; do
    sleep 2; t=$((t + 2))
    if [ $t -ge "$limit" ]; then echo "FAIL: job $id still queued/running after ${limit}s"; squeue; exit 1; fi
  done
}

"$RDVO_BIN" synth --out "$work/synth" --num-sequences 2 --frames 40 --height 32 --width 104 --seed 3 >/dev/null
export RDVO_OUT=$work/shards
# A 0.5 MB shard cap puts each 40-frame drive (0.4 MB) in its own shard, so each array task writes one.
export RDVO_PREPROCESS_ARGS="--kitti-odom $work/synth --sequences 00,01 --height 32 --width 104 --seq-len 5 --shard-size-mb 0.5"
read -r array_id merge_id < <(bash "$here/slurm/submit_preprocess.sh" 2 --chdir "$work")
echo "preprocess array $array_id, merge $merge_id"
wait_job "$array_id" 300
wait_job "$merge_id" 120
cat rdvo-preprocess-*.out || true
[ -f "$work/shards/manifest.json" ] || { echo "FAIL: no manifest.json after the merge step"; exit 1; }
n_shards=$(grep -c '"path"' "$work/shards/manifest.json" || true)
[ "$n_shards" -ge 2 ] || { echo "FAIL: manifest lists $n_shards shards, expected 2 (one per drive)"; exit 1; }
echo "ok: manifest with $n_shards shards"

export RDVO_DATA=$work/shards RDVO_OUT=$work/run
export RDVO_TRAIN_ARGS="--config tiny --mode supervised --max-steps 400 --epochs 1000 --ckpt-every 5"
train_id=$(sbatch --parsable --chdir "$work" "$here/slurm/train.sbatch")
# Preempt once the first periodic checkpoint exists (well before step 400).
t=0
until [ -f "$work/run/latest" ]; do
  sleep 1; t=$((t + 1)); [ $t -lt 240 ] || { echo "FAIL: no checkpoint within 240s"; cat rdvo-train-*.out; exit 1; }
done
scancel --batch --signal=TERM "$train_id"
wait_job "$train_id" 900
cat rdvo-train-*.out
grep -q "preempted; checkpoint written, requeueing" rdvo-train-*.out || { echo "FAIL: the job did not requeue on SIGTERM"; exit 1; }
ckpt=$work/run/$(cat "$work/run/latest")
step=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["global_step"])' "$ckpt/trainer_state.json")
[ "$step" = 400 ] || { echo "FAIL: final checkpoint at step $step, expected 400"; exit 1; }
echo "ok: preempted, requeued, resumed to step $step"
echo "PASS"
