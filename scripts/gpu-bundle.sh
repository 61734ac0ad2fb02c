#!/usr/bin/env bash
# Builds every GPU test and benchmark here (preset `cuda`, sm_90, static CUDA
# runtime) and packs them with the shared libraries they need into gpu-bundle/
# (git-ignored), which the device machine runs as it is:
#
#   scripts/gpu-bundle.sh            # here
#   gpu-bundle/run-all.sh            # there (carry: ["gpu-bundle"]); logs go to $OUT
#
# The services' GPU binaries bring gRPC, Protobuf and OpenCV along, which makes the
# folder larger than the device tool carries (64 MiB). Then, or with --pack, it is
# also packed as .device/gpu-bundle.tar.xz (git-ignored); carry that and run
#   tar xJf .device/gpu-bundle.tar.xz && gpu-bundle/run-all.sh
# (the device machine has xz but no zstd command). --filter REGEX bundles only the
# GPU binaries whose names match.
#
# run-all.sh options: --tests-only, --bench-only, --sanitize (compute-sanitizer
# racecheck + memcheck over the tests), --filter REGEX (binary names).
# Logs (and files benchmarks write to $SLAMCAST_LOG_DIR) come back as
# $OUT/gpu-logs.tar.gz, the table as $OUT/summary.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="/usr/local/cuda/bin:$PATH"

pack=0 only='.'
while [ $# -gt 0 ]; do
  case "$1" in
    --pack) pack=1 ;;
    --filter) only="$2"; shift ;;
    *) echo "gpu-bundle: unknown option $1 (--pack, --filter REGEX)" >&2; exit 2 ;;
  esac
  shift
done

cmake --preset cuda >/dev/null
list=build/cuda/gpu-targets.txt
[ -f "$list" ] || { echo "gpu-bundle: $list missing" >&2; exit 1; }
mapfile -t binaries < <(grep -v '^$' "$list" | while read -r b; do [[ "$(basename "$b")" =~ $only ]] && echo "$b"; done)
[ ${#binaries[@]} -gt 0 ] || { echo "gpu-bundle: no GPU targets match '$only'" >&2; exit 1; }
targets=()
for b in "${binaries[@]}"; do targets+=("$(basename "$b")"); done
cmake --build --preset cuda -j "$(nproc)" --target "${targets[@]}"

rm -rf gpu-bundle
mkdir -p gpu-bundle/bin gpu-bundle/lib
# Libraries every Linux machine has (and must take from its own system).
system_libs='^(linux-vdso|ld-linux|libc\.so|libm\.so|libdl\.so|librt\.so|libpthread\.so|libstdc\+\+|libgcc_s|libcuda\.so|libzstd\.so)'
for b in "${binaries[@]}"; do
  cp "$b" gpu-bundle/bin/
  ldd "$b" | awk '$3 ~ /^\// {print $1, $3}' | while read -r name path; do
    if ! [[ "$name" =~ $system_libs ]]; then cp -nL "$path" gpu-bundle/lib/; fi
  done
done
strip --strip-debug gpu-bundle/bin/* gpu-bundle/lib/* 2>/dev/null || true

cat > gpu-bundle/run-all.sh <<'RUN'
#!/usr/bin/env bash
# Runs the bundled GPU tests and benchmarks and prints a summary table.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export LD_LIBRARY_PATH="$here/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# $OUT brings back only a few files: logs are collected in one archive at the end.
logs="$(mktemp -d /tmp/slamcast-gpu-logs.XXXXXX)"
export SLAMCAST_LOG_DIR="$logs"
mode=all sanitize=0 filter='.'
while [ $# -gt 0 ]; do
  case "$1" in
    --tests-only) mode=tests ;;
    --bench-only) mode=bench ;;
    --sanitize) sanitize=1 ;;
    --filter) filter="$2"; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$logs/gpu.txt"
date -u +%Y-%m-%dT%H:%M:%SZ >> "$logs/gpu.txt"
summary=()
failed=0
run() {  # name, log, command...
  local name=$1 log=$2; shift 2
  local start end rc
  start=$(date +%s.%N)
  "$@" > "$log" 2>&1; rc=$?
  end=$(date +%s.%N)
  summary+=("$(printf '%-44s %-6s %8.1fs' "$name" "$([ $rc -eq 0 ] && echo PASS || echo FAIL:$rc)" "$(awk "BEGIN{print $end - $start}")")")
  [ $rc -eq 0 ] || { failed=1; tail -n 30 "$log"; }
}
for bin in "$here"/bin/*; do
  name=$(basename "$bin")
  [[ "$name" =~ $filter ]] || continue
  if [[ "$name" == *_tests ]]; then
    [ "$mode" = bench ] && continue
    run "$name" "$logs/$name.log" "$bin"
    if [ $sanitize -eq 1 ]; then
      for tool in racecheck memcheck; do
        SLAMCAST_TEST_SCALE=small run "$name [$tool]" "$logs/$name.$tool.log" \
          compute-sanitizer --tool "$tool" --error-exitcode 99 "$bin"
      done
    fi
  else
    [ "$mode" = tests ] && continue
    run "$name" "$logs/$name.log" "$bin"
  fi
done
echo
printf '%-44s %-6s %9s\n' binary result time
printf '%s\n' "${summary[@]}" | tee "$logs/summary.txt"
if [ -n "${OUT:-}" ]; then
  tar czf "$OUT/gpu-logs.tar.gz" -C "$logs" .
  cp "$logs/summary.txt" "$OUT/summary.txt"
fi
exit $failed
RUN
chmod +x gpu-bundle/run-all.sh
du -sh gpu-bundle
bytes=$(du -sb gpu-bundle | cut -f1)
if [ $pack -eq 1 ] || [ "$bytes" -gt $((60 * 1024 * 1024)) ]; then
  mkdir -p .device
  tar cf - gpu-bundle | xz -6 -T0 > .device/gpu-bundle.tar.xz
  echo "gpu-bundle: packed as .device/gpu-bundle.tar.xz ($(du -h .device/gpu-bundle.tar.xz | cut -f1)):" \
    "carry .device, run: tar xJf .device/gpu-bundle.tar.xz && gpu-bundle/run-all.sh"
fi
