#!/usr/bin/env bash
# ASan + UBSan build of rdvo's unit tests in build-asan/ (CMake -DRDVO_SANITIZE=ON, with the LibTorch
# PCH), then ctest on the tests that are not MPI / cluster / fault / slow ones.
#
#   scripts/sanitize.sh [ctest args...]      e.g. scripts/sanitize.sh -R preprocess
#   RDVO_SANITIZE_JOBS=1                     build parallelism (a cold build: every TU is recompiled)
#
# Flags: -O1 -g1 (line tables for the reports; -O2's compile time buys nothing here), NDEBUG as in
# Release. Only the tests (and the `rdvo` binary the CLI tests run) are built, not bench/.
# Runtime options: LibTorch/OpenMP keep process-lifetime allocations, so leak detection is off; any
# ASan or UBSan report aborts the test (halt_on_error), so ctest fails on a finding.
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$(pwd)
BUILD=$SRC/build-asan
LABELS_OUT='mpi|cluster|fault|slow'
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S "$SRC" -B "$BUILD" -G Ninja -DRDVO_SANITIZE=ON -DCMAKE_BUILD_TYPE=ASan \
    -DCMAKE_CXX_FLAGS_ASAN="-O1 -g1 -DNDEBUG" -DCMAKE_C_FLAGS_ASAN="-O1 -g1 -DNDEBUG" >/dev/null
fi
mapfile -t TESTS < <(cd "$BUILD" && ctest -N -LE "$LABELS_OUT" | sed -n 's/^ *Test *#[0-9]*: *//p')
[ ${#TESTS[@]} -gt 0 ] || { echo "sanitize: no tests configured" >&2; exit 1; }
start=$(date +%s)
nice ninja -C "$BUILD" -j"${RDVO_SANITIZE_JOBS:-1}" rdvo "${TESTS[@]}"
echo "sanitize: build took $(( $(date +%s) - start )) s" >&2
export ASAN_OPTIONS=detect_leaks=0:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=0${ASAN_OPTIONS:+:$ASAN_OPTIONS}
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}
cd "$BUILD"
ctest --output-on-failure --timeout 1800 -LE "$LABELS_OUT" "$@"
