#!/bin/bash
# rdvo data-parallel training on Slurm: R ranks (one per task) launched by mpirun from the allocation
# (or `srun --mpi=pmix` with RDVO_LAUNCHER=srun), threads per rank = --cpus-per-task.
# Slurm sends SIGTERM to this batch shell 120 s before the time limit (--signal=B:TERM@120); we forward
# it to the ranks as SIGUSR1 (mpirun forwards SIGUSR1 to every rank), rdvo writes a checkpoint on all
# ranks' agreement and exits cleanly, then the job requeues itself and resumes from that checkpoint.
#
# Environment: RDVO_BIN (default rdvo), RDVO_DATA (shards/manifest dir), RDVO_OUT (run dir),
#              RDVO_TRAIN_ARGS (extra flags, e.g. "--config small --mode supervised --epochs 30"),
#              RDVO_LAUNCHER=mpirun|srun (default mpirun).
#SBATCH --job-name=rdvo-train
#SBATCH --ntasks=2
#SBATCH --cpus-per-task=1
#SBATCH --signal=B:TERM@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=rdvo-train-%j.out
set -uo pipefail
RDVO_BIN=${RDVO_BIN:-rdvo}
: "${RDVO_DATA:?set RDVO_DATA}" "${RDVO_OUT:?set RDVO_OUT}"
ntasks=${SLURM_NTASKS:-1}
threads=${SLURM_CPUS_PER_TASK:-1}
export OMP_NUM_THREADS=$threads
resume=()
# The trainer writes RDVO_OUT/ckpt-<step>/ and names the newest in RDVO_OUT/latest.
[ -f "$RDVO_OUT/latest" ] && resume=(--resume "$RDVO_OUT")

# shellcheck disable=SC2086
if [ "${RDVO_LAUNCHER:-mpirun}" = srun ]; then
  srun --mpi=pmix --ntasks="$ntasks" --cpus-per-task="$threads" \
    "$RDVO_BIN" train --data "$RDVO_DATA" --out "$RDVO_OUT" --threads "$threads" ${RDVO_TRAIN_ARGS:-} "${resume[@]}" &
else
  mpirun -np "$ntasks" --bind-to none -x OMP_NUM_THREADS \
    "$RDVO_BIN" train --data "$RDVO_DATA" --out "$RDVO_OUT" --threads "$threads" ${RDVO_TRAIN_ARGS:-} "${resume[@]}" &
fi
launcher=$!
preempted=0
trap 'preempted=1; kill -USR1 "$launcher" 2>/dev/null' TERM
wait "$launcher"; rc=$?
# `wait` returns early when the trap fires; wait again for the checkpoint + clean exit.
while kill -0 "$launcher" 2>/dev/null; do wait "$launcher"; rc=$?; done
if [ "$preempted" = 1 ] && [ -n "${SLURM_JOB_ID:-}" ]; then
  echo "rdvo-train: preempted; checkpoint written, requeueing job $SLURM_JOB_ID" >&2
  scontrol requeue "$SLURM_JOB_ID"
  exit 0
fi
exit "$rc"
