#!/usr/bin/env bash
# Puts binaries of one of the host release's Debian packages in DIR, unless
# they are there: `apt-get download` then `dpkg-deb -x`, nothing installed
# on the host. The monitoring image (Prometheus), the replicated registry's
# store image (etcd; deploy/images.sh) and the alert rules' unit tests
# (promtool test rules) use it.
#
#   deploy/debian-bin.sh PACKAGE DIR BIN...     prints DIR
#   deploy/debian-bin.sh prometheus target/prometheus prometheus promtool
#   deploy/debian-bin.sh etcd-server target/etcd etcd
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 3 ]; then sed -n '2,/^set -e/p' "$0" | grep '^#' | sed 's/^# \{0,1\}//' >&2; exit 2; fi
package=$1 dir=$2; shift 2
have=1; for bin in "$@"; do [ -x "$dir/$bin" ] || have=0; done
if [ $have = 1 ]; then echo "$dir"; exit 0; fi
for tool in apt-get dpkg-deb; do
  command -v "$tool" >/dev/null 2>&1 || { echo "error: $tool not found: $* come from Debian's $package package here (or put them in $dir)" >&2; exit 1; }
done
work=$(mktemp -d "${TMPDIR:-/tmp}/grip-$package.XXXXXX")
trap 'rm -rf "$work"' EXIT
# apt's package lists may be empty on a fresh machine: fetch them (root only).
if ! (cd "$work" && apt-get download -qq "$package" >/dev/null 2>"$work/err"); then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq >/dev/null
    (cd "$work" && apt-get download -qq "$package" >/dev/null 2>"$work/err") || { cat "$work/err" >&2; exit 1; }
  else
    cat "$work/err" >&2
    echo "error: apt-get download $package failed (as root, apt-get update first)" >&2
    exit 1
  fi
fi
dpkg-deb -x "$work"/"${package}"_*.deb "$work/x"
mkdir -p "$dir"
for bin in "$@"; do
  [ -x "$work/x/usr/bin/$bin" ] || { echo "error: Debian's $package has no /usr/bin/$bin" >&2; exit 1; }
  cp "$work/x/usr/bin/$bin" "$dir/$bin.part" && mv "$dir/$bin.part" "$dir/$bin"
done
echo "$dir"
