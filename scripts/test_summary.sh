#!/usr/bin/env bash
# One summary of the last ctest run in BUILD_DIR (default build): GoogleTest cases passed / failed /
# skipped, summed over the "rdvo-test-counts" lines of every test binary (tests/skip_report.h), CTest
# entries by status (an entry whose cases all skipped exited 77: CTest's "Skipped", though LastTest.log
# says "Test Passed." for it), and every skip with its reason (under CI only skips of prerequisites the project does
# not provide can remain: the others fail, tests/test_util.h RDVO_REQUIRE_PREREQUISITE).
set -euo pipefail
build=${1:-build}
log="$build/Testing/Temporary/LastTest.log"
if [ ! -f "$log" ]; then
  echo "test summary: $log does not exist (no ctest run)" >&2
  exit 1
fi
awk '
  /^rdvo-test-counts: / { p += $3; f += $5; s += $7; if ($3 == 0 && $5 == 0 && $7 > 0) es++ }
  /^rdvo-test-skip: /   { sub(/^rdvo-test-skip: /, ""); skips[++n] = $0 }
  /^Test Passed\./ { ep++ }
  /^Test Failed\./ { ef++ }
  END {
    printf "test summary: %d GoogleTest cases passed, %d failed, %d skipped (CTest entries: %d passed, %d failed, %d skipped)\n", p, f, s, ep - es, ef, es
    for (i = 1; i <= n; ++i) printf "  skipped: %s\n", skips[i]
  }' "$log"
