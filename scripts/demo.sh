#!/usr/bin/env bash
# The slamcast demo, end to end on this machine:
#   installs missing Debian packages, builds, starts model server, reconstruction service and
#   gateway on loopback (GPU fusion when a GPU is present, CPU otherwise), mints tokens, plays a
#   capture (the built-in synthetic scene, or a TUM / 7-Scenes / ICL-NUIM folder), runs two
#   viewers of which one disconnects halfway and resumes its session, and writes to out/:
#     viewer-a.glb viewer-b.glb   the two viewers' models (binary glTF)
#     view.png                    viewer A's picture of the model, peers drawn as frusta
#     bandwidth.csv bandwidth.png bandwidth and model completeness over time, per viewer
#     summary.txt                 frames, blocks, bytes per viewer, time to the full model
#   then stops every process it started.
#
#   scripts/demo.sh [DATASET_DIR] [--frames N] [--out DIR] [--no-build] [--keep-logs]
#
# Environment: SLAMCAST_PRESET (use build/<preset>; default: build/default or build/cpu when
# one exists, else a build/demo of just the demo's binaries), SLAMCAST_DEMO_RATE (capture fps).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATASET=""
FRAMES=""
OUT="$ROOT/out"
BUILD=1
KEEP_LOGS=0
SCENE="demo"

usage() { sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --frames) FRAMES="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    --keep-logs) KEEP_LOGS=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "demo: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) DATASET="$1"; shift ;;
  esac
done
if [ -n "$DATASET" ] && [ ! -d "$DATASET" ]; then
  echo "demo: $DATASET is not a folder (give a TUM, 7-Scenes or ICL-NUIM dataset folder, or nothing)" >&2
  exit 2
fi
[ -n "$DATASET" ] && DATASET="$(cd "$DATASET" && pwd)"

START_TIME=$(date +%s.%N)
log() { printf '[demo %6.1f s] %s\n' "$(awk -v now="$(date +%s.%N)" -v t0="$START_TIME" 'BEGIN { print now - t0 }')" "$*"; }

# ---- dependencies and build ----------------------------------------------------------------
"$ROOT/scripts/install-deps.sh" --demo
[ -x /usr/local/cuda/bin/nvcc ] && export PATH="/usr/local/cuda/bin:$PATH"
has_gpu=0
command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1 && has_gpu=1
# An existing build tree is reused; otherwise build/demo gets only what the demo runs (no tests
# or benchmarks, so their packages are not needed), with CUDA when a GPU and nvcc are present.
PRESET="${SLAMCAST_PRESET:-}"
BUILD_DIR=""
if [ -n "$PRESET" ]; then BUILD_DIR="build/$PRESET"
elif [ -f "$ROOT/build/default/CMakeCache.txt" ]; then PRESET=default; BUILD_DIR=build/default
elif [ -f "$ROOT/build/cpu/CMakeCache.txt" ]; then PRESET=cpu; BUILD_DIR=build/cpu
else
  BUILD_DIR=build/demo
  if [ "$has_gpu" = 1 ] && command -v nvcc >/dev/null; then PRESET=default; else PRESET=cpu; fi
fi
BIN="$ROOT/$BUILD_DIR/bin"
TARGETS=(slamcast-model-server slamcast-reconstruction slamcast-gateway slamcast-token slamcast-capture slamcast-explore)
if [ "$BUILD" = 1 ]; then
  log "building $BUILD_DIR (preset $PRESET): ${TARGETS[*]}"
  configure=(cmake --preset "$PRESET")
  [ "$BUILD_DIR" = build/demo ] && configure+=(-B build/demo -DSLAMCAST_BUILD_TESTS=OFF -DSLAMCAST_BUILD_BENCHMARKS=OFF)
  if ! (cd "$ROOT" && { [ -f "$BUILD_DIR/CMakeCache.txt" ] || "${configure[@]}"; } &&
    cmake --build "$BUILD_DIR" -j"$(nproc)" --target "${TARGETS[@]}") >"${TMPDIR:-/tmp}/slamcast-demo-build.log" 2>&1; then
    tail -30 "${TMPDIR:-/tmp}/slamcast-demo-build.log" >&2
    echo "demo: the build failed (log: ${TMPDIR:-/tmp}/slamcast-demo-build.log)" >&2
    exit 1
  fi
fi
for t in "${TARGETS[@]}"; do
  [ -x "$BIN/$t" ] || { echo "demo: $BIN/$t is missing (build failed?)" >&2; exit 1; }
done
# Fusion on the GPU when there is one and this build has CUDA (the service's --device auto).
gpu_fusion=0
if [ "$has_gpu" = 1 ] && grep -Eq '^CMAKE_CUDA_COMPILER:[A-Z]+=.+' "$ROOT/$BUILD_DIR/CMakeCache.txt" 2>/dev/null; then
  gpu_fusion=1
fi
DEVICE=auto

# ---- processes ---------------------------------------------------------------------------------
WORK="$(mktemp -d "${TMPDIR:-/tmp}/slamcast-demo.XXXXXX")"
mkdir -p "$OUT"
rm -f "$OUT"/viewer-a.glb "$OUT"/viewer-b.glb "$OUT"/view.png "$OUT"/bandwidth.csv "$OUT"/bandwidth.png "$OUT"/summary.txt
PIDS=()
NAMES=()
cleanup() {
  local status=$?
  trap - EXIT INT TERM
  for i in "${!PIDS[@]}"; do kill -TERM "${PIDS[$i]}" 2>/dev/null || true; done
  for i in "${!PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "${PIDS[$i]}" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "${PIDS[$i]}" 2>/dev/null; then
      echo "demo: ${NAMES[$i]} did not stop, killing it" >&2
      kill -KILL "${PIDS[$i]}" 2>/dev/null || true
    fi
    wait "${PIDS[$i]}" 2>/dev/null || true
  done
  if [ "$status" != 0 ] || [ "$KEEP_LOGS" = 1 ]; then
    mkdir -p "$OUT/logs" && cp "$WORK"/*.log "$WORK"/*.out "$OUT/logs/" 2>/dev/null || true
    [ "$status" != 0 ] && echo "demo: failed; logs in $OUT/logs" >&2
  fi
  rm -rf "$WORK"
  exit "$status"
}
trap cleanup EXIT INT TERM

# start NAME COMMAND... : runs it in the background, stdout to NAME.out, stderr to NAME.log.
start() {
  local name="$1"; shift
  "$@" >"$WORK/$name.out" 2>"$WORK/$name.log" &
  PIDS+=($!)
  NAMES+=("$name")
}
# address_of NAME: waits for the "listening on HOST:PORT" line of a server.
address_of() {
  local name="$1" pid="${PIDS[-1]}"
  for _ in $(seq 600); do
    local line
    line="$(grep -m1 '^listening on ' "$WORK/$name.out" 2>/dev/null || true)"
    if [ -n "$line" ]; then echo "${line#listening on }"; return 0; fi
    kill -0 "$pid" 2>/dev/null || { echo "demo: $name exited:" >&2; tail -5 "$WORK/$name.log" >&2; return 1; }
    sleep 0.1
  done
  echo "demo: $name did not start within 60 s" >&2
  return 1
}
metrics_of() { grep -m1 '^metrics on ' "$WORK/$1.out" | sed 's/^metrics on //'; }

start model-server "$BIN/slamcast-model-server" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --model-data-dir "$WORK/model-data"
MODEL_SERVER="$(address_of model-server)"
start reconstruction "$BIN/slamcast-reconstruction" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --model-server "$MODEL_SERVER" --device "$DEVICE"
RECONSTRUCTION="$(address_of reconstruction)"
"$BIN/slamcast-token" --new-secret "$WORK/secret" >/dev/null
start gateway "$BIN/slamcast-gateway" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --model-server "$MODEL_SERVER" --reconstruction "$RECONSTRUCTION" --token-secret-file "$WORK/secret"
GATEWAY="$(address_of gateway)"
log "model server $MODEL_SERVER, reconstruction $RECONSTRUCTION ($([ "$gpu_fusion" = 1 ] && echo GPU || echo CPU) fusion), gateway $GATEWAY"
"$BIN/slamcast-token" --secret-file "$WORK/secret" --scene "$SCENE" --role capture --ttl 1h >"$WORK/capture.token"
"$BIN/slamcast-token" --secret-file "$WORK/secret" --scene "$SCENE" --role explore --ttl 1h >"$WORK/explore.token"

# ---- capture and viewers -----------------------------------------------------------------------
# Real time (30 fps) with a GPU; on the CPU as fast as fusion goes, so no frame is dropped.
RATE="${SLAMCAST_DEMO_RATE:-}"
[ -z "$RATE" ] && { [ "$gpu_fusion" = 1 ] && RATE=30 || RATE=0; }
CAPTURE_ARGS=(--target "$GATEWAY" --token-file "$WORK/capture.token" --scene "$SCENE" --rate "$RATE"
  --device-name "demo camera" --answer-textures)
if [ -n "$DATASET" ]; then
  CAPTURE_ARGS=("$DATASET" "${CAPTURE_ARGS[@]}"); SOURCE="dataset $DATASET"
  [ -n "$FRAMES" ] && CAPTURE_ARGS+=(--count "$FRAMES")
else
  CAPTURE_ARGS+=(--synthetic); SOURCE="the built-in synthetic scene"
  [ -n "$FRAMES" ] && CAPTURE_ARGS+=(--frames "$FRAMES")
fi

VIEWER_ARGS=(--target "$GATEWAY" --token-file "$WORK/explore.token" --scene "$SCENE" --wait-for-scene 2m
  --timeout 8m --log-level warn)
start viewer-a "$BIN/slamcast-explore" "${VIEWER_ARGS[@]}" --name "viewer A" \
  --progress-csv "$WORK/viewer-a.csv" --summary-json "$WORK/viewer-a.json" --glb "$OUT/viewer-a.glb" \
  --png "$OUT/view.png" --view behind-capture --size 1280x960
VIEWER_A=${PIDS[-1]}
# Viewer B circles the model (viewer A draws it as a frustum), leaves halfway through the
# capture for 4 s (SIGUSR1) and resumes its session.
start viewer-b "$BIN/slamcast-explore" "${VIEWER_ARGS[@]}" --name "viewer B" \
  --progress-csv "$WORK/viewer-b.csv" --summary-json "$WORK/viewer-b.json" --glb "$OUT/viewer-b.glb" \
  --publish-pose orbit --linger 3s --pause-for 4s
VIEWER_B=${PIDS[-1]}
CAPTURE_BEGIN=$(date +%s.%N)
log "capturing $SOURCE into scene '$SCENE' (rate ${RATE} fps, 0 = as fast as fusion goes)"
start capture "$BIN/slamcast-capture" "${CAPTURE_ARGS[@]}"
CAPTURE=${PIDS[-1]}
halfway=0
while kill -0 "$CAPTURE" 2>/dev/null; do
  if [ "$halfway" = 0 ]; then
    # The capture's progress lines (stderr, about once a second): "[===  ] N/TOTAL frames ...".
    progress="$(grep -o '[0-9]*/[0-9]* frames' "$WORK/capture.log" 2>/dev/null | tail -1 || true)"
    done_frames="${progress%%/*}"; total_frames="${progress#*/}"; total_frames="${total_frames%% *}"
    if [ -n "$progress" ] && [ "$total_frames" -gt 0 ] && [ $((2 * done_frames)) -ge "$total_frames" ]; then
      log "halfway ($done_frames of $total_frames frames): viewer B disconnects for 4 s"
      kill -USR1 "$VIEWER_B"
      halfway=1
    fi
  fi
  sleep 0.2
done
if ! wait "$CAPTURE"; then
  echo "demo: the capture failed:" >&2; tail -5 "$WORK/capture.log" >&2; exit 1
fi
CAPTURE_END=$(date +%s.%N)
if [ "$halfway" = 0 ]; then
  log "the capture ended before its progress showed halfway: viewer B disconnects now"
  kill -USR1 "$VIEWER_B"
fi
log "capture done: $(cat "$WORK/capture.out")"
log "waiting for the viewers to hold the full model"
status=0
wait "$VIEWER_A" || { echo "demo: viewer A failed:" >&2; tail -5 "$WORK/viewer-a.log" >&2; status=1; }
wait "$VIEWER_B" || { echo "demo: viewer B failed:" >&2; tail -5 "$WORK/viewer-b.log" >&2; status=1; }
[ "$status" = 0 ] || exit 1

# ---- report ----------------------------------------------------------------------------------
# Debian's python3 (install-deps puts python3-matplotlib there), not one of a version manager.
PYTHON=python3
[ -x /usr/bin/python3 ] && PYTHON=/usr/bin/python3
"$PYTHON" "$ROOT/scripts/demo_report.py" --out "$OUT" \
  --viewer "viewer A=$WORK/viewer-a.csv,$WORK/viewer-a.json" \
  --viewer "viewer B=$WORK/viewer-b.csv,$WORK/viewer-b.json" \
  --capture "$CAPTURE_BEGIN,$CAPTURE_END" \
  --reconstruction-metrics "$(metrics_of reconstruction)" \
  --model-server-metrics "$(metrics_of model-server)" \
  --capture-summary "$WORK/capture.out" --source "$SOURCE" | tee "$OUT/summary.txt"
log "done: $(cd "$OUT" && ls viewer-a.glb viewer-b.glb view.png bandwidth.csv bandwidth.png summary.txt | tr '\n' ' ')in $OUT"
