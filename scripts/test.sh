#!/usr/bin/env bash
# The test command: installs dependencies if missing, configures, builds and runs
# the test suite (everything but the `gpu` label), then runs the tests labelled
# `tsan` again under ThreadSanitizer.
#
#   scripts/test.sh              full run (what CI does)
#   SLAMCAST_PRESET=cpu scripts/test.sh    another configure preset
#   SLAMCAST_SKIP_TSAN=1 scripts/test.sh   skip the ThreadSanitizer stage
# Under ThreadSanitizer the tests run with SLAMCAST_TEST_SCALE=small (fewer operations).
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
export PATH="/usr/local/cuda/bin:$PATH"
jobs=$(nproc)
preset=${SLAMCAST_PRESET:-default}

echo "== configure ($preset)"
cmake --preset "$preset"
echo "== build ($preset)"
cmake --build --preset "$preset" -j "$jobs"
echo "== test ($preset)"
ctest --test-dir "build/$preset" --label-exclude gpu --output-on-failure --no-tests=error -j "$jobs" \
  --timeout 900

if [ "${SLAMCAST_SKIP_TSAN:-0}" != "1" ]; then
  echo "== ThreadSanitizer"
  cmake --preset tsan
  mapfile -t tsan_tests < <(ctest --test-dir build/tsan -N -L tsan | sed -n 's/^ *Test *#[0-9]*: *//p')
  if [ ${#tsan_tests[@]} -gt 0 ]; then
    cmake --build --preset tsan -j "$jobs" --target "${tsan_tests[@]}"
    SLAMCAST_TEST_SCALE=small TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" \
      ctest --test-dir build/tsan -L tsan --output-on-failure --no-tests=error -j "$jobs" --timeout 1800
  fi
fi
echo "== all tests passed"
