#!/usr/bin/env bash
# The fleet's certificates: one CA, then per NAME a key and a certificate
# signed by it, with NAME as the common name (what the routers' access
# control matches) and NAME plus the listed DNS names as subject names
# (what clients verify when they connect).
#
#   deploy/certs.sh DIR NAME[:DNS,DNS...] ...
#
# Keeps an existing CA and existing certificates (re-running adds the
# missing ones); delete DIR to start over. Keys are ECDSA P-256, PKCS#8.
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 DIR NAME[:DNS,DNS...] ..." >&2
  exit 2
fi
command -v openssl >/dev/null 2>&1 || { echo "error: openssl is not installed" >&2; exit 1; }
dir=$1
shift
mkdir -p "$dir"
chmod 700 "$dir"
days=825

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; chmod 600 "$1"; }

if [ ! -f "$dir/ca.pem" ]; then
  key "$dir/ca.key"
  openssl req -x509 -new -key "$dir/ca.key" -sha256 -days 3650 -subj "/CN=grip fleet CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.pem" 2>/dev/null
fi

for spec in "$@"; do
  name=${spec%%:*}
  if ! [[ $name =~ ^[a-z0-9_-]{1,64}$ ]]; then
    echo "error: $name: a name is 1-64 of [a-z0-9_-] (it is a key chunk and a common name)" >&2
    exit 2
  fi
  [ -f "$dir/$name.pem" ] && continue
  san="DNS:$name"
  if [ "$spec" != "$name" ]; then
    IFS=, read -ra extra <<<"${spec#*:}"
    for d in "${extra[@]}"; do san="$san,DNS:$d"; done
  fi
  key "$dir/$name.key"
  tmp=$(mktemp -d)
  openssl req -new -key "$dir/$name.key" -subj "/CN=$name" -out "$tmp/req.csr" 2>/dev/null
  printf 'subjectAltName=%s\nbasicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' "$san" >"$tmp/ext"
  openssl x509 -req -in "$tmp/req.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial -days "$days" -sha256 \
    -extfile "$tmp/ext" -out "$dir/$name.pem.part" 2>/dev/null
  mv "$dir/$name.pem.part" "$dir/$name.pem"
  rm -rf "$tmp"
  echo "$dir/$name.pem ($san)"
done
