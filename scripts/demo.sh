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
# Environment: SLAMCAST_PRESET (CMake preset, default: an existing build, else cuda when a GPU
# and nvcc are present, else cpu).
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
PRESET="${SLAMCAST_PRESET:-}"
if [ -z "$PRESET" ]; then
  if [ -f "$ROOT/build/default/CMakeCache.txt" ]; then PRESET=default
  elif [ -f "$ROOT/build/cpu/CMakeCache.txt" ]; then PRESET=cpu
  elif [ "$has_gpu" = 1 ] && command -v nvcc >/dev/null; then PRESET=default
  else PRESET=cpu
  fi
fi
BIN="$ROOT/build/$PRESET/bin"
TARGETS=(slamcast-model-server slamcast-reconstruction slamcast-gateway slamcast-token slamcast-capture slamcast-explore)
if [ "$BUILD" = 1 ]; then
  log "building (preset $PRESET): ${TARGETS[*]}"
  if ! (cd "$ROOT" && { [ -f "build/$PRESET/CMakeCache.txt" ] || cmake --preset "$PRESET"; } &&
    cmake --build "build/$PRESET" -j"$(nproc)" --target "${TARGETS[@]}") >"${TMPDIR:-/tmp}/slamcast-demo-build.log" 2>&1; then
    tail -30 "${TMPDIR:-/tmp}/slamcast-demo-build.log" >&2
    echo "demo: the build failed (log: ${TMPDIR:-/tmp}/slamcast-demo-build.log)" >&2
    exit 1
  fi
fi
for t in "${TARGETS[@]}"; do
  [ -x "$BIN/$t" ] || { echo "demo: $BIN/$t is missing (build failed?)" >&2; exit 1; }
done
DEVICE=cpu
[ "$has_gpu" = 1 ] && DEVICE=auto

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
  --data-dir "$WORK/model-data"
MODEL_SERVER="$(address_of model-server)"
start reconstruction "$BIN/slamcast-reconstruction" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --model-server "$MODEL_SERVER" --device "$DEVICE"
RECONSTRUCTION="$(address_of reconstruction)"
"$BIN/slamcast-token" --new-secret "$WORK/secret" >/dev/null
start gateway "$BIN/slamcast-gateway" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 \
  --model-server "$MODEL_SERVER" --reconstruction "$RECONSTRUCTION" --token-secret-file "$WORK/secret"
GATEWAY="$(address_of gateway)"
log "model server $MODEL_SERVER, reconstruction $RECONSTRUCTION (device $DEVICE), gateway $GATEWAY"
"$BIN/slamcast-token" --secret-file "$WORK/secret" --scene "$SCENE" --role capture --ttl 1h >"$WORK/capture.token"
"$BIN/slamcast-token" --secret-file "$WORK/secret" --scene "$SCENE" --role explore --ttl 1h >"$WORK/explore.token"

# ---- capture and viewers -----------------------------------------------------------------------
CAPTURE_ARGS=(--target "$GATEWAY" --token-file "$WORK/capture.token" --scene "$SCENE")
if [ -n "$DATASET" ]; then
  CAPTURE_ARGS+=(--dataset "$DATASET"); SOURCE="dataset $DATASET"
else
  CAPTURE_ARGS+=(--synthetic); SOURCE="the built-in synthetic scene"
fi
[ -n "$FRAMES" ] && CAPTURE_ARGS+=(--frames "$FRAMES")

VIEWER_ARGS=(--target "$GATEWAY" --token-file "$WORK/explore.token" --scene "$SCENE" --wait-for-scene 2m
  --timeout 8m --log-level warn)
start viewer-a "$BIN/slamcast-explore" "${VIEWER_ARGS[@]}" --name "viewer A" \
  --progress-csv "$WORK/viewer-a.csv" --summary-json "$WORK/viewer-a.json" --glb "$OUT/viewer-a.glb" \
  --png "$OUT/view.png" --view overview --size 1280x960
VIEWER_A=${PIDS[-1]}
CAPTURE_BEGIN=$(date +%s.%N)
log "capturing $SOURCE into scene '$SCENE'"
start capture "$BIN/slamcast-capture" "${CAPTURE_ARGS[@]}"
CAPTURE=${PIDS[-1]}
# Viewer B joins a moment later, leaves halfway through the capture for 4 s and resumes.
sleep 1
PAUSE_AT="${SLAMCAST_DEMO_PAUSE_AT:-8s}"
start viewer-b "$BIN/slamcast-explore" "${VIEWER_ARGS[@]}" --name "viewer B" \
  --progress-csv "$WORK/viewer-b.csv" --summary-json "$WORK/viewer-b.json" --glb "$OUT/viewer-b.glb" \
  --publish-pose orbit --linger 3s --pause-at "$PAUSE_AT" --pause-for 4s
VIEWER_B=${PIDS[-1]}

if ! wait "$CAPTURE"; then
  echo "demo: the capture failed:" >&2; tail -5 "$WORK/capture.log" >&2; exit 1
fi
CAPTURE_END=$(date +%s.%N)
log "capture done; waiting for the viewers to hold the full model"
status=0
wait "$VIEWER_A" || { echo "demo: viewer A failed:" >&2; tail -5 "$WORK/viewer-a.out" "$WORK/viewer-a.log" >&2; status=1; }
wait "$VIEWER_B" || { echo "demo: viewer B failed:" >&2; tail -5 "$WORK/viewer-b.out" "$WORK/viewer-b.log" >&2; status=1; }
[ "$status" = 0 ] || exit 1

# ---- report ----------------------------------------------------------------------------------
python3 "$ROOT/scripts/demo_report.py" --out "$OUT" \
  --viewer "viewer A=$WORK/viewer-a.csv,$WORK/viewer-a.json" \
  --viewer "viewer B=$WORK/viewer-b.csv,$WORK/viewer-b.json" \
  --pause "viewer B=$PAUSE_AT,4s" \
  --capture "$CAPTURE_BEGIN,$CAPTURE_END" \
  --reconstruction-metrics "$(metrics_of reconstruction)" \
  --model-server-metrics "$(metrics_of model-server)" \
  --source "$SOURCE" | tee "$OUT/summary.txt"
log "done: $(cd "$OUT" && ls viewer-a.glb viewer-b.glb view.png bandwidth.csv bandwidth.png summary.txt | tr '\n' ' ')in $OUT"
