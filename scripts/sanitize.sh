#!/usr/bin/env bash
# ASan + UBSan build of rdvo in build-asan/ (CMake -DRDVO_SANITIZE=ON, with the LibTorch PCH), then ctest.
#
#   scripts/sanitize.sh [ctest args...]          every test but the Slurm and `slow` ones (unit, CLI, MPI,
#                                                fault); `-L slow` adds the learning test (> 40 min here)
#   scripts/sanitize.sh --quick [ctest args...]  the subset .ci/run uses: common/, geometry/, pipeline/ and
#                                                the parser/shard tests (no `rdvo` binary, ~1/3 of the build)
#   RDVO_SANITIZE_JOBS=1                         build parallelism (default 2)
#
# Flags: -O1 -g1 (line tables for the reports; -O2's compile time buys nothing here), NDEBUG as in
# Release. Runtime options: LibTorch/OpenMP/Open MPI keep process-lifetime allocations, so leak detection
# is off; any ASan or UBSan report aborts the process (halt_on_error), so ctest fails on a finding. The
# MPI tests run each rank under ASan (mpirun forwards the environment).
# Measured on the 2-core box: full build ~25 min cold, tests ~17 min; --quick ~19 min cold build + 40 s tests.
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$(pwd)
BUILD=$SRC/build-asan
QUICK=0
if [ "${1:-}" = "--quick" ]; then
  QUICK=1
  shift
fi
QUICK_TESTS='^(common_.*|geometry_.*|pipeline_.*|preprocess_(kitti_raw|shard|preprocess)_test|eval_(npy|depth_metrics|odom_metrics)_test)$'
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# (Re-)configure every time: a few seconds, and an existing tree picks up these settings.
cmake -S "$SRC" -B "$BUILD" -G Ninja -DRDVO_SANITIZE=ON -DCMAKE_BUILD_TYPE=ASan -DRDVO_TEST_TIMEOUT_SCALE=4 \
  -DCMAKE_CXX_FLAGS_ASAN="-O1 -g1 -DNDEBUG" -DCMAKE_C_FLAGS_ASAN="-O1 -g1 -DNDEBUG" >/dev/null
start=$(date +%s)
if [ $QUICK = 1 ]; then
  SELECT=(-R "$QUICK_TESTS")
  # Test names are target names for these (rdvo_add_test).
  mapfile -t TARGETS < <(cd "$BUILD" && ctest -N "${SELECT[@]}" | sed -n 's/^ *Test *#[0-9]*: *//p')
  [ ${#TARGETS[@]} -gt 0 ] || { echo "sanitize: no tests match $QUICK_TESTS" >&2; exit 1; }
else
  SELECT=(-LE 'cluster|slow')
  TARGETS=(all)
fi
nice ninja -C "$BUILD" -j"${RDVO_SANITIZE_JOBS:-2}" "${TARGETS[@]}"
echo "sanitize: build took $(( $(date +%s) - start )) s" >&2
export ASAN_OPTIONS=detect_leaks=0:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=0${ASAN_OPTIONS:+:$ASAN_OPTIONS}
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}
cd "$BUILD"
ctest --output-on-failure --timeout 1800 "${SELECT[@]}" "$@"
