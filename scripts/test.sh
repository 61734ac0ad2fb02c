#!/usr/bin/env bash
# The test command: installs dependencies if missing, configures, builds and runs
# the test suite (everything but the `gpu` label), then runs the tests labelled
# `tsan` again under ThreadSanitizer.
#
#   scripts/test.sh              full run (what CI does)
#   SLAMCAST_PRESET=cpu scripts/test.sh    another configure preset
#   SLAMCAST_SKIP_TSAN=1 scripts/test.sh   skip the ThreadSanitizer stage
#   SLAMCAST_SKIP_FUZZ=1 scripts/test.sh   skip the short fuzz run (SLAMCAST_FUZZ_SECONDS per target, default 20)
# Under ThreadSanitizer the tests run with SLAMCAST_TEST_SCALE=small (fewer operations) and the
# suppressions of tests/tsan.supp.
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
    # tests/tsan.supp: what the uninstrumented gRPC/Abseil/Protobuf libraries do (DEVELOPERS.md).
    SLAMCAST_TEST_SCALE=small \
      TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$PWD/tests/tsan.supp" \
      ctest --test-dir build/tsan -L tsan --output-on-failure --no-tests=error -j "$jobs" --timeout 1800
  fi
fi
if [ "${SLAMCAST_SKIP_FUZZ:-0}" != "1" ]; then
  # Each libFuzzer target (ctest label `fuzz`, preset fuzz: clang + ASan/UBSan) runs a short
  # while from the committed corpus; only the fuzz targets are built.
  echo "== fuzz"
  cmake --preset fuzz -DSLAMCAST_FUZZ_SECONDS="${SLAMCAST_FUZZ_SECONDS:-20}"
  mapfile -t fuzz_tests < <(ctest --test-dir build/fuzz -N -L fuzz | sed -n 's/^ *Test *#[0-9]*: *//p')
  if [ ${#fuzz_tests[@]} -gt 0 ]; then
    cmake --build --preset fuzz -j "$jobs" --target "${fuzz_tests[@]}"
    ctest --test-dir build/fuzz -L fuzz --output-on-failure --no-tests=error
  fi
fi
echo "== all tests passed"
