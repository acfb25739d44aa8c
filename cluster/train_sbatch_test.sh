#!/usr/bin/env bash
# The launch line of cluster/slurm/train.sbatch, without Slurm:
#  1. simulated allocations (SLURM_* set by hand, RDVO_DRY_RUN=1 prints the line and launches nothing):
#     4 nodes x 1 rank x 32 threads, 4 nodes x 2 sockets x 1 rank x 16 threads, srun, an uneven --ntasks,
#     and the environment it forwards (HDF5_USE_FILE_LOCKING only when set, --resume after a checkpoint);
#  2. the line run for real by mpirun on this machine (RDVO_BIN = a stand-in that reports what each rank
#     got): 2 ranks x 1 thread bound to different cores, 1 rank x 2 threads bound to both, and 2 ranks x
#     2 threads on 2 cores refused rather than oversubscribed.
# Usage: cluster/train_sbatch_test.sh   (needs mpirun; as root with OMPI_ALLOW_RUN_AS_ROOT*=1)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
sbatch_file=$here/slurm/train.sbatch
work=$(mktemp -d /tmp/rdvo-train-sbatch-XXXXXX)
trap '[ -n "${RDVO_KEEP_TMP:-}" ] || rm -rf "$work"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
# expect_in TEXT NEEDLE WHAT
expect_in() { [[ $1 == *"$2"* ]] || fail "$3: expected '$2' in: $1"; }
expect_not_in() { [[ $1 != *"$2"* ]] || fail "$3: unexpected '$2' in: $1"; }

# A clean slate: no allocation of the caller's leaks into the simulated ones.
while read -r v; do unset "$v"; done < <(env | sed -n 's/^\(SLURM_[A-Z_]*\)=.*/\1/p')
unset HDF5_USE_FILE_LOCKING RDVO_LAUNCHER RDVO_MPIRUN_ARGS RDVO_TRAIN_ARGS
export RDVO_DATA=$work/shards RDVO_OUT=$work/run
mkdir -p "$RDVO_OUT"

# dry NAME=VALUE...: the line train.sbatch prints for that environment (exit status must be 0).
dry() { env "$@" RDVO_DRY_RUN=1 bash "$sbatch_file" 2>&1; }

# --- 1. simulated allocations ------------------------------------------------------------------
alloc4=(SLURM_JOB_ID=42 SLURM_JOB_NUM_NODES=4 SLURM_NNODES=4 SLURM_NTASKS=4 SLURM_NTASKS_PER_NODE=1
        SLURM_TASKS_PER_NODE='1(x4)' SLURM_CPUS_PER_TASK=32 SLURM_JOB_CPUS_PER_NODE='32(x4)')
out=$(dry "${alloc4[@]}" RDVO_TRAIN_ARGS="--config small --epochs 30")
expect_in "$out" "rdvo-train: 4 rank(s) (1 per node) on 4 node(s), OMP_NUM_THREADS=32;" "4 nodes x 1 rank"
expect_in "$out" "launch: mpirun -np 4 --map-by ppr:1:node:PE=32 --bind-to core --report-bindings -x OMP_NUM_THREADS rdvo train --data $RDVO_DATA --out $RDVO_OUT --threads 32 --config small --epochs 30" "4 nodes x 1 rank"
expect_not_in "$out" "HDF5_USE_FILE_LOCKING" "4 nodes x 1 rank (readers need no lock switch)"
expect_not_in "$out" "--resume" "4 nodes x 1 rank (no checkpoint yet)"

out=$(dry SLURM_JOB_NUM_NODES=4 SLURM_NTASKS=8 SLURM_NTASKS_PER_NODE=2 SLURM_NTASKS_PER_SOCKET=1 \
          SLURM_TASKS_PER_NODE='2(x4)' SLURM_CPUS_PER_TASK=16)
expect_in "$out" "rdvo-train: 8 rank(s) (1 per socket) on 4 node(s), OMP_NUM_THREADS=16;" "one rank per socket"
expect_in "$out" "launch: mpirun -np 8 --map-by ppr:1:socket:PE=16 --bind-to core" "one rank per socket"
expect_in "$out" " --threads 16" "one rank per socket"

# --ntasks-per-node not given: a uniform SLURM_TASKS_PER_NODE still maps per node; an uneven one by slot.
out=$(dry SLURM_JOB_NUM_NODES=4 SLURM_NTASKS=8 SLURM_TASKS_PER_NODE='2(x4)' SLURM_CPUS_PER_TASK=4)
expect_in "$out" "mpirun -np 8 --map-by ppr:2:node:PE=4 --bind-to core" "--ntasks=8 on 4 nodes"
out=$(dry SLURM_JOB_NUM_NODES=4 SLURM_NTASKS=5 SLURM_TASKS_PER_NODE='2,1(x3)' SLURM_CPUS_PER_TASK=4)
expect_in "$out" "rdvo-train: 5 rank(s) (Slurm's slots)" "--ntasks=5 on 4 nodes"
expect_in "$out" "mpirun -np 5 --map-by slot:PE=4 --bind-to core" "--ntasks=5 on 4 nodes"

out=$(dry "${alloc4[@]}" RDVO_LAUNCHER=srun)
expect_in "$out" "launch: srun --mpi=pmix --ntasks=4 --cpus-per-task=32 --cpu-bind=cores rdvo train --data $RDVO_DATA --out $RDVO_OUT --threads 32" "srun"

# A user's HDF5_USE_FILE_LOCKING reaches every rank; a checkpoint makes the job resume.
touch "$RDVO_OUT/latest"
out=$(dry "${alloc4[@]}" HDF5_USE_FILE_LOCKING=FALSE)
expect_in "$out" "-x OMP_NUM_THREADS -x HDF5_USE_FILE_LOCKING rdvo train" "HDF5_USE_FILE_LOCKING set"
expect_in "$out" "--threads 32 --resume $RDVO_OUT" "after a checkpoint"
rm "$RDVO_OUT/latest"

# --- 2. the launch line run for real on this machine ------------------------------------------------
if ! command -v mpirun >/dev/null; then
  fail "mpirun not found (apt-get install openmpi-bin)"
else
  # The stand-in for rdvo: each rank writes its rank, OMP_NUM_THREADS, cores and arguments.
  fake=$work/fake-rdvo
  cat > "$fake" <<'FAKE'
#!/bin/bash
cores=$(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status)
echo "rank=${OMPI_COMM_WORLD_RANK:-?} omp=${OMP_NUM_THREADS:-?} cores=$cores args=$*" > "$RDVO_OUT/rank${OMPI_COMM_WORLD_RANK:-x}.txt"
FAKE
  chmod +x "$fake"
  # run TASKS CPUS_PER_TASK: train.sbatch as a 1-node allocation on this machine; prints its log.
  run() {
    rm -f "$RDVO_OUT"/rank*.txt
    env SLURM_JOB_NUM_NODES=1 SLURM_NTASKS="$1" SLURM_NTASKS_PER_NODE="$1" SLURM_TASKS_PER_NODE="$1" \
      SLURM_CPUS_PER_TASK="$2" RDVO_BIN="$fake" bash "$sbatch_file" 2>&1
  }
  ncores=$(nproc)
  if [ "$ncores" -lt 2 ]; then
    fail "the real-launch checks need 2 cores, this machine has $ncores"
  else
    log=$(run 2 1) || fail "2 ranks x 1 thread: train.sbatch failed: $log"
    r0=$(cat "$RDVO_OUT/rank0.txt" 2>/dev/null || true)
    r1=$(cat "$RDVO_OUT/rank1.txt" 2>/dev/null || true)
    expect_in "$r0" "omp=1 " "2 ranks x 1 thread, rank 0"
    expect_in "$r0" "args=train --data $RDVO_DATA --out $RDVO_OUT --threads 1" "2 ranks x 1 thread, rank 0"
    expect_in "$r1" "omp=1 " "2 ranks x 1 thread, rank 1"
    c0=${r0#*cores=}; c0=${c0%% *}
    c1=${r1#*cores=}; c1=${c1%% *}
    [[ $c0 =~ ^[0-9]+$ && $c1 =~ ^[0-9]+$ && $c0 != "$c1" ]] ||
      fail "2 ranks x 1 thread: expected each rank bound to one core of its own, got '$c0' and '$c1' ($log)"

    log=$(run 1 2) || fail "1 rank x 2 threads: train.sbatch failed: $log"
    r0=$(cat "$RDVO_OUT/rank0.txt" 2>/dev/null || true)
    expect_in "$r0" "omp=2 " "1 rank x 2 threads"
    expect_in "$r0" "--threads 2" "1 rank x 2 threads"
    c0=${r0#*cores=}; c0=${c0%% *}
    [[ $c0 =~ ^[0-9]+[-,][0-9]+ ]] || fail "1 rank x 2 threads: expected 2 cores, got '$c0' ($log)"

    # More threads than cores: mpirun must refuse to start, not share cores.
    if [ "$ncores" -lt 4 ]; then
      if log=$(run 2 2); then fail "2 ranks x 2 threads on $ncores cores started (oversubscribed): $log"; fi
      expect_in "$log" "would result in binding more" "2 ranks x 2 threads on $ncores cores"
      [ ! -e "$RDVO_OUT/rank0.txt" ] || fail "2 ranks x 2 threads on $ncores cores: a rank ran"
    fi
  fi
fi

if [ "$fails" -gt 0 ]; then echo "$fails check(s) failed"; exit 1; fi
echo "PASS"
