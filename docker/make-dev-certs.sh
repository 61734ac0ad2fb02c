#!/usr/bin/env bash
# Makes a development CA and one certificate per slamcast identity for the internal mutual TLS of
# docker/compose.tls.yaml (or any test), laid out like the kubernetes.io/tls Secrets that
# cert-manager writes: DIR/NAME/{tls.crt,tls.key,ca.crt}. Not for production: the CA key sits
# in DIR/ca.key.
#
#   docker/make-dev-certs.sh                       docker/secrets/tls with the compose identities
#   docker/make-dev-certs.sh DIR                   the same in DIR
#   docker/make-dev-certs.sh DIR NAME=DNS[,DNS...] ...   other identities (first DNS name = CN)
#
# The CA is made once and kept: run it again to renew the service certificates (the services
# pick the new files up within --tls-reload-interval); delete DIR to start over.
set -euo pipefail

dir=${1:-"$(dirname "$0")/secrets/tls"}
shift || true
identities=("$@")
if [ ${#identities[@]} -eq 0 ]; then
  # The compose service names are the names the clients dial (gateway -> model-server,
  # reconstruction; reconstruction -> model-server).
  identities=(gateway=gateway model-server=model-server reconstruction=reconstruction healthcheck=healthcheck)
fi
days=${SLAMCAST_DEV_CERT_DAYS:-30}
command -v openssl >/dev/null || { echo "make-dev-certs: openssl is not installed" >&2; exit 1; }

mkdir -p "$dir"
umask 077
if [ ! -s "$dir/ca.key" ] || [ ! -s "$dir/ca.crt" ]; then
  openssl ecparam -name prime256v1 -genkey -noout -out "$dir/ca.key"
  openssl req -x509 -new -key "$dir/ca.key" -sha256 -days 3650 -subj "/CN=slamcast development CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.crt"
fi

for spec in "${identities[@]}"; do
  name=${spec%%=*}
  dns=${spec#*=}
  case "$name" in
    "" | */* | .*) echo "make-dev-certs: bad identity name '$name' (NAME=DNS[,DNS...])" >&2; exit 2 ;;
  esac
  if [ "$name" = "$spec" ] || [ -z "$dns" ]; then
    echo "make-dev-certs: '$spec' names no DNS name (NAME=DNS[,DNS...])" >&2
    exit 2
  fi
  out="$dir/$name"
  mkdir -p "$out"
  work=$(mktemp -d "$dir/.new-XXXXXX")
  sans=$(echo "$dns" | tr ',' '\n' | sed 's/^/DNS:/' | paste -sd, -)
  cat >"$work/ext.cnf" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$sans
EOF
  openssl ecparam -name prime256v1 -genkey -noout -out "$work/tls.key"
  openssl req -new -key "$work/tls.key" -subj "/CN=${dns%%,*}" -out "$work/tls.csr"
  openssl x509 -req -in "$work/tls.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" -CAcreateserial \
    -days "$days" -sha256 -extfile "$work/ext.cnf" -out "$work/tls.crt" 2>/dev/null
  cp "$dir/ca.crt" "$work/ca.crt"
  # The containers run as uid 10001, not as the owner of these files: a development key must be
  # readable by it.
  chmod 644 "$work/tls.crt" "$work/ca.crt" "$work/tls.key"
  # Each file is replaced in one step (rename on the same file system); the services take the
  # new pair once both files match.
  mv -f "$work/ca.crt" "$out/ca.crt"
  mv -f "$work/tls.crt" "$out/tls.crt"
  mv -f "$work/tls.key" "$out/tls.key"
  rm -rf "$work"
  echo "make-dev-certs: $out ($sans)"
done
chmod 755 "$dir" "$dir"/*/
