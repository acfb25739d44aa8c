#!/usr/bin/env bash
# Cold-build benchmark for CI planning: a clean clone of HEAD built with Ninja at the given job counts,
# ccache off, wall time and the peak of the machine's used memory (MemTotal - MemAvailable, sampled
# every second, minus the level before the build) per job count.
#   scripts/build_bench.sh [JOBS...]      e.g. scripts/build_bench.sh 2 default   ("default" = Ninja's
#                                          own choice, nproc + 2)
# Prints one line per job count: "build-bench: jobs J wall S s peak_mem M MiB cpu C".
set -euo pipefail
src=$(cd "$(dirname "$0")/.." && pwd)
[ $# -gt 0 ] || set -- 2 default
work=$(mktemp -d /tmp/rdvo-build-bench-XXXXXX)
trap 'rm -rf "$work"' EXIT
git clone -q "$src" "$work/src"
used_mib() { awk '/^MemTotal:/ {t = $2} /^MemAvailable:/ {a = $2} END {printf "%d\n", (t - a) / 1024}' /proc/meminfo; }
cpu=$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo | head -1)
for jobs in "$@"; do
  rm -rf "$work/build"
  CCACHE_DISABLE=1 cmake -S "$work/src" -B "$work/build" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
  sync
  base=$(used_mib)
  peak=$base
  jflag=()
  [ "$jobs" = default ] || jflag=(-j "$jobs")
  start=$SECONDS
  CCACHE_DISABLE=1 ninja -C "$work/build" "${jflag[@]}" >"$work/build.log" 2>&1 &
  pid=$!
  while kill -0 "$pid" 2>/dev/null; do
    now=$(used_mib)
    [ "$now" -le "$peak" ] || peak=$now
    sleep 1
  done
  rc=0
  wait "$pid" || rc=$?
  [ "$rc" -eq 0 ] || { tail -20 "$work/build.log"; echo "build-bench: ninja failed ($rc)" >&2; exit 1; }
  echo "build-bench: jobs $jobs wall $((SECONDS - start)) s peak_mem $((peak - base)) MiB cpu $cpu"
done
