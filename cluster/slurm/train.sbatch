#!/bin/bash
# rdvo data-parallel training on Slurm, on one node or many: one MPI rank per Slurm task, launched by
# mpirun from the allocation (or `srun --mpi=pmix` with RDVO_LAUNCHER=srun); each rank runs
# --cpus-per-task threads (OMP_NUM_THREADS and rdvo's --threads) on cores of its own.
#
# Layout: one rank per node, or one per socket (each rank's threads and memory on one socket):
#   sbatch --nodes=N --ntasks-per-node=1 --cpus-per-task=C train.sbatch         # C = cores per node
#   sbatch --nodes=N --ntasks-per-node=S --ntasks-per-socket=1 --cpus-per-task=C train.sbatch
#                                                                  # S sockets per node, C = cores per socket
# or plain --ntasks=R --cpus-per-task=C. This file sets no task count (without one, Slurm runs 1 task):
# an #SBATCH --ntasks here would outlive a --ntasks-per-node on the command line (sbatch's options
# replace only the same #SBATCH option, and --ntasks wins over --ntasks-per-node).
# Binding never oversubscribes: mpirun places ranks per node (or per socket) with PE=C cores each and binds
# every rank to its own C cores (it refuses to start rather than share a core); srun binds with
# --cpu-bind=cores. With an uneven --ntasks (no --ntasks-per-node), mpirun follows Slurm's slots
# (--map-by slot:PE=C). Slurm counts CPUs as hardware threads where SMT is on: add --hint=nomultithread
# there, so that C counts cores. The training's global batch is R ranks x the per-rank --batch x
# --accumulate. A requeued job that comes back with another node count resumes elastically: the rest of
# the epoch, no window twice, the checkpoint's global batch kept by gradient accumulation (README.md,
# "Elastic resume").
#
# Worked example, 4 nodes of 2 sockets x 16 cores:
#   #SBATCH --nodes=4
#   #SBATCH --ntasks-per-node=1
#   #SBATCH --cpus-per-task=32
#   -> R = 4 ranks, one per node, each bound to its node's 32 cores with OMP_NUM_THREADS=32:
#   mpirun -np 4 --map-by ppr:1:node:PE=32 --bind-to core --report-bindings -x OMP_NUM_THREADS \
#     rdvo train --data $RDVO_DATA --out $RDVO_OUT --threads 32 $RDVO_TRAIN_ARGS [--resume $RDVO_OUT]
#   One rank per socket instead (--ntasks-per-node=2 --ntasks-per-socket=1 --cpus-per-task=16): R = 8,
#   16 threads each: mpirun -np 8 --map-by ppr:1:socket:PE=16 --bind-to core ... --threads 16.
#   RDVO_LAUNCHER=srun: srun --mpi=pmix --ntasks=4 --cpus-per-task=32 --cpu-bind=cores rdvo train ...
#   (--cpus-per-task is passed explicitly: srun of Slurm 22.05-23.02 does not inherit it from sbatch).
# The job log's first line states the layout and the launch line; RDVO_DRY_RUN=1 prints them and exits.
#
# Shards on a parallel file system (Lustre, GPFS, NFS): rdvo train only reads shards and opens them
# without HDF5 file locks, so this job sets no HDF5_USE_FILE_LOCKING; one set in the environment is
# passed on to every rank (HDF5 obeys it over rdvo's choice, so do not set it to TRUE on a file
# system without locks). Writing shards there is preprocess.sbatch's business (see its header).
#
# Preemption: Slurm sends SIGTERM to this batch shell 120 s before the time limit (--signal=B:TERM@120);
# we forward it to the ranks as SIGUSR1 (mpirun forwards SIGUSR1 to every rank), rdvo writes a checkpoint
# on all ranks' agreement and exits cleanly, then the job requeues itself and resumes from that checkpoint.
#
# Environment: RDVO_BIN (default rdvo), RDVO_DATA (shards/manifest dir), RDVO_OUT (run dir),
#              RDVO_TRAIN_ARGS (extra flags, e.g. "--config small --mode supervised --epochs 30"),
#              RDVO_LAUNCHER=mpirun|srun (default mpirun), RDVO_MPIRUN_ARGS (extra launcher flags, e.g.
#              "--mca btl ^openib"), RDVO_DRY_RUN=1 (print the launch line, launch nothing).
#SBATCH --job-name=rdvo-train
#SBATCH --cpus-per-task=1
#SBATCH --signal=B:TERM@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=rdvo-train-%j.out
set -uo pipefail
RDVO_BIN=${RDVO_BIN:-rdvo}
: "${RDVO_DATA:?set RDVO_DATA}" "${RDVO_OUT:?set RDVO_OUT}"
ntasks=${SLURM_NTASKS:-1}
nodes=${SLURM_JOB_NUM_NODES:-${SLURM_NNODES:-1}}
threads=${SLURM_CPUS_PER_TASK:-1}
export OMP_NUM_THREADS=$threads

# Ranks per node: --ntasks-per-node, else a uniform SLURM_TASKS_PER_NODE ("2" or "2(x4)"), else none.
per_node=${SLURM_NTASKS_PER_NODE:-}
if [ -z "$per_node" ] && [[ ${SLURM_TASKS_PER_NODE:-} =~ ^([0-9]+)(\(x[0-9]+\))?$ ]]; then
  per_node=${BASH_REMATCH[1]}
fi
if [ -n "${SLURM_NTASKS_PER_SOCKET:-}" ]; then
  map_by=ppr:$SLURM_NTASKS_PER_SOCKET:socket:PE=$threads
  layout="$SLURM_NTASKS_PER_SOCKET per socket"
elif [ -n "$per_node" ] && [ $((per_node * nodes)) = "$ntasks" ]; then
  map_by=ppr:$per_node:node:PE=$threads
  layout="$per_node per node"
else
  map_by=slot:PE=$threads
  layout="Slurm's slots"
fi

resume=()
# The trainer writes RDVO_OUT/ckpt-<step>/ and names the newest in RDVO_OUT/latest.
[ -f "$RDVO_OUT/latest" ] && resume=(--resume "$RDVO_OUT")

# shellcheck disable=SC2206  # extra launcher flags are meant to be split into words
extra=(${RDVO_MPIRUN_ARGS:-})
if [ "${RDVO_LAUNCHER:-mpirun}" = srun ]; then
  launch=(srun --mpi=pmix --ntasks="$ntasks" --cpus-per-task="$threads" --cpu-bind=cores "${extra[@]}")
else
  launch=(mpirun -np "$ntasks" --map-by "$map_by" --bind-to core --report-bindings -x OMP_NUM_THREADS)
  [ -n "${HDF5_USE_FILE_LOCKING+set}" ] && launch+=(-x HDF5_USE_FILE_LOCKING)
  launch+=("${extra[@]}")
fi
# shellcheck disable=SC2206  # the training flags are meant to be split into words
cmd=("${launch[@]}" "$RDVO_BIN" train --data "$RDVO_DATA" --out "$RDVO_OUT" --threads "$threads"
     ${RDVO_TRAIN_ARGS:-} "${resume[@]}")
printf -v shown '%q ' "${cmd[@]}"
echo "rdvo-train: $ntasks rank(s) ($layout) on $nodes node(s), OMP_NUM_THREADS=$threads; launch: ${shown% }" >&2
[ "${RDVO_DRY_RUN:-0}" = 1 ] && exit 0

"${cmd[@]}" &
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
