#!/usr/bin/env bash
# Builds the libFuzzer targets of fuzz/ (clang, ASan+UBSan, no LibTorch) in build-fuzz/ and runs each
# for a bounded time with a seed corpus copied at run time from the shared KITTI samples.
#
#   scripts/fuzz.sh [TARGET...]        targets: calib pose oxts manifest shard (default: all)
#   RDVO_FUZZ_SECONDS=60               time per target
#   RDVO_SHARED_DATA=../shared/data    where the seed inputs come from (never copied into the repo)
#   RDVO_FUZZ_JOBS=1                   build parallelism
#
# Corpora and crash artifacts live in build-fuzz/corpus/<target>/ and build-fuzz/artifacts/<target>/.
# Exit status: 0 when no target crashed; 1 otherwise (the crashing inputs are listed).
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$(pwd)
SECONDS_PER_TARGET=${RDVO_FUZZ_SECONDS:-60}
DATA=${RDVO_SHARED_DATA:-$SRC/../shared/data}
BUILD=$SRC/build-fuzz
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(calib pose oxts manifest shard)

if ! command -v clang++ >/dev/null; then
  echo "fuzz: clang++ missing, installing Debian's clang" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends clang >/dev/null
fi
[ -d "$DATA" ] || { echo "fuzz: seed data folder $DATA does not exist (set RDVO_SHARED_DATA)" >&2; exit 2; }

if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S "$SRC" -B "$BUILD" -G Ninja -DRDVO_FUZZ=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ >/dev/null
fi
nice ninja -C "$BUILD" -j"${RDVO_FUZZ_JOBS:-1}" make_seeds $(printf '%s_fuzz ' "${TARGETS[@]}")

# Seed corpora (small files only; pose files cut to 20 lines).
RAW=$DATA/kitti_raw_tiny/2011_09_26
ODOM=$DATA/kitti_odom_seq
seed_dir() { rm -rf "$BUILD/seeds/$1"; mkdir -p "$BUILD/seeds/$1"; echo "$BUILD/seeds/$1"; }
for t in "${TARGETS[@]}"; do
  d=$(seed_dir "$t")
  case $t in
    calib)
      cp "$RAW"/calib_*.txt "$d/"
      for s in 1 2; do cp "$ODOM/KITTI_sequence_$s/calib.txt" "$d/odom_calib_$s.txt"; done
      head -n 5 "$RAW/2011_09_26_drive_0023_sync/oxts/timestamps.txt" > "$d/timestamps.txt" ;;
    pose)
      for s in 1 2; do head -n 20 "$ODOM/KITTI_sequence_$s/poses.txt" > "$d/kitti_$s.txt"; done
      head -n 20 "$DATA/kitti_odom_poses/00.txt" > "$d/kitti_00.txt"
      # The same poses as KITTI-13 (leading frame index) and as TUM lines.
      awk '{print NR*2, $0}' "$d/kitti_1.txt" > "$d/kitti13_1.txt"
      printf '# timestamp tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 0.1 0 0.5 0 0.0499792 0 0.99875\n' > "$d/tum.txt" ;;
    oxts)
      cp "$RAW"/2011_09_26_drive_0023_sync/oxts/data/*.txt "$d/" ;;
    manifest|shard)
      [ -f "$BUILD/seeds/made/manifest.json" ] || "$BUILD/fuzz/make_seeds" "$DATA" "$BUILD/seeds/made" >/dev/null
      if [ "$t" = manifest ]; then cp "$BUILD/seeds/made/manifest.json" "$d/"; else cp "$BUILD/seeds/made/shard_00000.h5" "$d/"; fi ;;
    *) echo "fuzz: unknown target $t" >&2; exit 2 ;;
  esac
done

status=0
printf '%-10s %12s %10s %8s %s\n' target execs exec/s corpus result
for t in "${TARGETS[@]}"; do
  corpus=$BUILD/corpus/$t artifacts=$BUILD/artifacts/$t
  mkdir -p "$corpus" "$artifacts"
  log=$BUILD/fuzz-$t.log
  before=$(ls "$artifacts")
  # detect_leaks=0: libFuzzer's leak check would flag HDF5/OpenCV's process-lifetime caches.
  set +e
  ASAN_OPTIONS=detect_leaks=0:${ASAN_OPTIONS:-} UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$BUILD/fuzz/${t}_fuzz" -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$artifacts/" "$corpus" "$BUILD/seeds/$t" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  size=$(ls "$corpus" | wc -l)
  new_inputs=$(comm -13 <(echo "$before") <(ls "$artifacts") | tr '\n' ' ')
  if [ $rc -eq 0 ]; then result=ok; else result="CRASH (exit $rc, see $log; new inputs in $artifacts: $new_inputs)"; status=1; fi
  printf '%-10s %12s %10s %8s %s\n' "$t" "${execs:-?}" "${speed:-?}" "$size" "$result"
done
exit $status
