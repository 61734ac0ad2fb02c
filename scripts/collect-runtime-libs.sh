#!/usr/bin/env bash
# Copies the shared libraries that the given binaries need (as `ldd` lists them),
# except the C runtime and the CUDA driver, into DEST. Container images use it to
# ship a slim runtime stage without the -dev packages of the build stage.
#   scripts/collect-runtime-libs.sh DEST BINARY...
set -euo pipefail
dest=$1; shift
mkdir -p "$dest"
skip='^(linux-vdso|ld-linux|libc\.so|libm\.so|libdl\.so|librt\.so|libpthread\.so|libcuda\.so|libnvidia)'
for bin in "$@"; do
  ldd "$bin" | awk '$3 ~ /^\// {print $1, $3}' | while read -r name path; do
    [[ "$name" =~ $skip ]] || cp -nL "$path" "$dest/"
  done
done
