#!/usr/bin/env bash
# Training-step benchmark: step time per frame and allreduce share for 1 vs 2 MPI ranks (1 thread each).
# Usage: bench/train.sh [BUILD_DIR] [STEPS] [CONFIG] [FRAMES]
set -euo pipefail
build=${1:-build}
steps=${2:-5}
config=${3:-tiny}
frames=${4:-3}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1
bin="$build/train/rdvo_train_bench"
[ -x "$bin" ] || cmake --build "$build" --target rdvo_train_bench
for np in 1 2; do
  mpirun -np "$np" --oversubscribe --bind-to none -x OMP_NUM_THREADS=1 "$bin" "$steps" "$config" "$frames"
done
