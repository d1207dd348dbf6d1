#!/usr/bin/env bash
# Puts Debian's Prometheus (prometheus and promtool, the host release's
# `prometheus` package) in DIR, default target/prometheus, unless they are
# there: `apt-get download` then `dpkg-deb -x`, nothing installed on the
# host. The monitoring image (deploy/images.sh) and the alert rules' unit
# tests (promtool test rules) use them.
#
#   deploy/prometheus-bin.sh [DIR]      prints DIR
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-target/prometheus}
if [ -x "$dir/prometheus" ] && [ -x "$dir/promtool" ]; then echo "$dir"; exit 0; fi
for tool in apt-get dpkg-deb; do
  command -v "$tool" >/dev/null 2>&1 || { echo "error: $tool not found: Prometheus comes from Debian's package here (or put prometheus and promtool in $dir)" >&2; exit 1; }
done
work=$(mktemp -d "${TMPDIR:-/tmp}/grip-prometheus.XXXXXX")
trap 'rm -rf "$work"' EXIT
# apt's package lists may be empty on a fresh machine: fetch them (root only).
if ! (cd "$work" && apt-get download -qq prometheus >/dev/null 2>"$work/err"); then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq >/dev/null
    (cd "$work" && apt-get download -qq prometheus >/dev/null 2>"$work/err") || { cat "$work/err" >&2; exit 1; }
  else
    cat "$work/err" >&2
    echo "error: apt-get download prometheus failed (as root, apt-get update first)" >&2
    exit 1
  fi
fi
dpkg-deb -x "$work"/prometheus_*.deb "$work/x"
mkdir -p "$dir"
for bin in prometheus promtool; do
  cp "$work/x/usr/bin/$bin" "$dir/$bin.part" && mv "$dir/$bin.part" "$dir/$bin"
done
echo "$dir"
