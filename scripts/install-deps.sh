#!/usr/bin/env bash
# Installs every Debian 12 package slamcast needs to build, test, benchmark and
# run its demo. Does nothing when they are all present already.
#   scripts/install-deps.sh              everything (build, tests, benchmarks, checks)
#   scripts/install-deps.sh --build-only what building the services needs (container images)
#   scripts/install-deps.sh --demo       what scripts/demo.sh needs (build + python3-matplotlib)
set -euo pipefail

build_packages=(
  build-essential cmake ninja-build pkg-config ca-certificates
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libeigen3-dev libzstd-dev libopencv-dev prometheus-cpp-dev libcivetweb-dev
  libcli11-dev libspdlog-dev libfmt-dev libssl-dev
)
packages=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libeigen3-dev libzstd-dev zstd libopencv-dev prometheus-cpp-dev libcivetweb-dev
  libcli11-dev libspdlog-dev libfmt-dev libtbb-dev libssl-dev
  libgtest-dev libgmock-dev libbenchmark-dev libcuckoo-dev
  libdraco-dev libopen3d-dev nlohmann-json3-dev
  clang libclang-rt-14-dev
  docker-compose yamllint curl python3 python3-matplotlib openssl
  golang-go golang-github-masterminds-sprig-dev golang-github-ghodss-yaml-dev
)

if [ "${1:-}" = "--build-only" ]; then
  packages=("${build_packages[@]}")
elif [ "${1:-}" = "--demo" ]; then
  packages=("${build_packages[@]}" python3 python3-matplotlib)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
sudo_cmd=()
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root or sudo to install packages" >&2; exit 1; }
  sudo_cmd=(sudo)
fi
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -qq
"${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
