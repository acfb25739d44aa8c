#!/usr/bin/env bash
# End-to-end test of the sbatch files on a real single-node Slurm (slurm-wlm + munge on localhost):
#  1. rdvo synth → preprocess.sbatch as a 2-task job array + the merge step (afterok) → manifest.json;
#  2. train.sbatch with 2 ranks (--nodes=1 --ntasks-per-node=2, each bound to a core) → checkpoint; then a preemption: SIGTERM to the batch shell makes the
#     ranks checkpoint and the job requeue itself, and the requeued run resumes to the final step.
# Usage: cluster/slurm_test.sh RDVO_BIN [BUDGET_S]   (exit 77 = skipped: Slurm not installed)
# Every wait shares one deadline, BUDGET_S seconds from the start (default 600 times
# RDVO_TEST_TIMEOUT_SCALE); ctest's TIMEOUT for this script is the budget plus the time the cleanup needs.
# A normal run takes about a minute.
set -euo pipefail
RDVO_BIN=$(readlink -f "${1:?usage: slurm_test.sh RDVO_BIN [BUDGET_S]}")
budget=${2:-$((600 * ${RDVO_TEST_TIMEOUT_SCALE:-1}))}
deadline=$((SECONDS + budget))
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

# Fails (exit 1) once the shared deadline has passed, saying what it was waiting for (and showing LOGS).
check_deadline() {  # check_deadline WHAT [LOGS...]
  [ "$SECONDS" -ge "$deadline" ] || return 0
  echo "FAIL: $1 after ${budget}s (the test's budget)"
  shift
  [ $# -eq 0 ] || cat "$@" || true
  squeue || true
  exit 1
}
wait_job() {  # wait_job ID: until the job has left the queue
  while squeue -h -j "$1" 2>/dev/null | grep -q .; do
    check_deadline "job $1 still queued/running"
    sleep 1
  done
}

"$RDVO_BIN" synth --out "$work/synth" --num-sequences 2 --frames 40 --height 32 --width 104 --seed 3 >/dev/null
export RDVO_OUT=$work/shards
# A 0.5 MB shard cap puts each 40-frame drive (0.4 MB) in its own shard, so each array task writes one.
export RDVO_PREPROCESS_ARGS="--kitti-odom $work/synth --sequences 00,01 --height 32 --width 104 --seq-len 5 --shard-size-mb 0.5"
read -r array_id merge_id < <(bash "$here/slurm/submit_preprocess.sh" 2 --chdir "$work")
echo "preprocess array $array_id, merge $merge_id"
wait_job "$array_id"
wait_job "$merge_id"
cat rdvo-preprocess-*.out || true
[ -f "$work/shards/manifest.json" ] || { echo "FAIL: no manifest.json after the merge step"; exit 1; }
n_shards=$(grep -c '"path"' "$work/shards/manifest.json" || true)
[ "$n_shards" -ge 2 ] || { echo "FAIL: manifest lists $n_shards shards, expected 2 (one per drive)"; exit 1; }
echo "ok: manifest with $n_shards shards"

export RDVO_DATA=$work/shards RDVO_OUT=$work/run
export RDVO_TRAIN_ARGS="--config tiny --mode supervised --max-steps 400 --epochs 1000 --ckpt-every 5"
train_id=$(sbatch --parsable --chdir "$work" --nodes=1 --ntasks-per-node=2 "$here/slurm/train.sbatch")
# Preempt once the first periodic checkpoint exists (well before step 400).
until [ -f "$work/run/latest" ]; do
  check_deadline "no checkpoint of job $train_id" rdvo-train-*.out
  sleep 1
done
scancel --batch --signal=TERM "$train_id"
wait_job "$train_id"
cat rdvo-train-*.out
grep -q "preempted; checkpoint written, requeueing" rdvo-train-*.out || { echo "FAIL: the job did not requeue on SIGTERM"; exit 1; }
# The layout as launched under Slurm: 2 ranks on the node, each bound to a core of its own.
grep -q "launch: mpirun -np 2 --map-by ppr:2:node:PE=1 --bind-to core" rdvo-train-*.out ||
  { echo "FAIL: train.sbatch did not launch 2 ranks bound per core (see the log above)"; exit 1; }
grep -q "MCW rank 1 bound to" rdvo-train-*.out || { echo "FAIL: mpirun reported no binding for rank 1"; exit 1; }
ckpt=$work/run/$(cat "$work/run/latest")
step=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["global_step"])' "$ckpt/trainer_state.json")
[ "$step" = 400 ] || { echo "FAIL: final checkpoint at step $step, expected 400"; exit 1; }
echo "ok: preempted, requeued, resumed to step $step"
echo "PASS"
