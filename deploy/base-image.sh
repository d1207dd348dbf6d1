#!/usr/bin/env bash
# Makes the local base image without any container registry: debootstrap a
# minimal Debian of the host's release from the host's own apt mirror, then
# `docker import` it. Users with a registry skip this and build on a public
# image instead (see deploy/README.md).
#
#   deploy/base-image.sh [TAG]      default TAG: grip-base:<codename>
set -euo pipefail

codename=$(. /etc/os-release && echo "${VERSION_CODENAME:?no VERSION_CODENAME in /etc/os-release}")
tag=${1:-grip-base:$codename}

# The mirror this machine's apt already uses (deb822 .sources or sources.list),
# never a host written into a file here.
mirror=$(
  { grep -hs '^URIs:' /etc/apt/sources.list.d/*.sources | awk '{print $2}'
    grep -hs '^deb ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list | awk '{print $2}'; } \
    | grep -v -e security -e '^$' | grep -i debian | head -n1 || true
)
if [ -z "$mirror" ]; then
  echo "error: no Debian mirror found in /etc/apt (sources.list or sources.list.d/*.sources)" >&2
  exit 1
fi

if ! command -v debootstrap >/dev/null 2>&1; then
  if [ "$(id -u)" != 0 ]; then echo "error: debootstrap is not installed (apt-get install debootstrap, as root)" >&2; exit 1; fi
  apt-get update -qq && apt-get install -y -qq debootstrap >/dev/null
fi

root=$(mktemp -d "${TMPDIR:-/tmp}/grip-base.XXXXXX")
trap 'rm -rf "$root"' EXIT
echo "debootstrap $codename from $mirror into $root" >&2
# python3-venv: the plant's virtual environment; ca-certificates: nothing
# here needs it at run time, but a base without it surprises everyone.
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates "$codename" "$root" "$mirror" >"$root.log" 2>&1 \
  || { tail -n 20 "$root.log" >&2; rm -f "$root.log"; exit 1; }
rm -f "$root.log"
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* "$root"/usr/share/doc/* "$root"/usr/share/man/*
tar -C "$root" -c . | docker import --change 'CMD ["/bin/bash"]' - "$tag" >/dev/null
echo "$tag"
