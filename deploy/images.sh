#!/usr/bin/env bash
# Builds the fleet's images, grip:local, grip-plant:local, the monitoring
# profile's grip-prometheus:local and the replicated registry's
# grip-etcd:local (Debian's Prometheus and etcd, deploy/debian-bin.sh), on
# BASE (default: the local image deploy/base-image.sh makes, made if
# missing). The Rust binaries come from target/<profile>/ (built here if
# missing; with ETCD=N set, with the registry's etcd backend, which needs
# protoc to build: PROFILE=debug is the optimised dev profile the tests use, release the
# other); the plant's wheels are made on the host with pip. Neither build
# step inside docker touches the network.
#
#   deploy/images.sh [BASE]
set -euo pipefail
cd "$(dirname "$0")/.."
codename=$(. /etc/os-release && echo "$VERSION_CODENAME")
base=${1:-grip-base:$codename}
profile=${PROFILE:-debug}
bins=(grip grip-router grip-registry grip-ingest grip-estimator grip-planner)

if ! docker image inspect "$base" >/dev/null 2>&1; then
  case $base in
    grip-base:*) deploy/base-image.sh "$base" >/dev/null ;;
    *) echo "error: base image $base is not here (docker pull it, or use deploy/base-image.sh)" >&2; exit 1 ;;
  esac
fi

flag=(); [ "$profile" = release ] && flag=(--release)
missing=0; for b in "${bins[@]}"; do [ -x "target/$profile/$b" ] || missing=1; done
features=()
if [ "${ETCD:-0}" != 0 ]; then
  features=(--features grip-registry/etcd)
  # A grip-registry built without etcd does not list --etcd in its help.
  if [ $missing = 0 ] && ! "target/$profile/grip-registry" --help | grep -q -- '--etcd '; then missing=1; fi
fi
if [ $missing = 1 ]; then
  if [ ${#features[@]} -gt 0 ] && ! command -v protoc >/dev/null 2>&1; then
    echo "error: protoc not found: the registry's etcd backend needs it to build (apt-get install protobuf-compiler)" >&2; exit 1
  fi
  # Each binary is its package's (the services' own crates, and grip's CLI).
  cargo build -q "${bins[@]/#/-p}" --bins "${features[@]}" "${flag[@]}"
fi

ctx=target/deploy-context
rm -rf "$ctx" && mkdir -p "$ctx/bin" "$ctx/wheels" "$ctx/proto"
for b in "${bins[@]}"; do cp "target/$profile/$b" "$ctx/bin/"; done
# keys.json and the message and scenario schemas for every plant; ros2.json for one that is a ROS 2 robot.
cp -r proto/keys.json proto/ros2.json proto/scenario.schema.json proto/schemas "$ctx/proto/"
# Wheels for the plant and everything it needs, for the image's Python (3.11).
python3 -m pip wheel -q --wheel-dir "$ctx/wheels" ./simulator

docker build -q --build-arg BASE="$base" -f deploy/docker/grip.Dockerfile -t grip:local "$ctx" >/dev/null
docker build -q --build-arg BASE="$base" -f deploy/docker/plant.Dockerfile -t grip-plant:local "$ctx" >/dev/null
# Prometheus in a context of its own: its 50 MB stay out of the other two.
prom=$(deploy/debian-bin.sh prometheus target/prometheus prometheus promtool)
mkdir -p "$ctx/prometheus" && cp "$prom/prometheus" "$prom/promtool" "$ctx/prometheus/"
docker build -q --build-arg BASE="$base" -f deploy/docker/prometheus.Dockerfile -t grip-prometheus:local "$ctx/prometheus" >/dev/null
# etcd likewise (21 MB), for the registry over etcd (ETCD=3 deploy/fleet up).
etcd=$(deploy/debian-bin.sh etcd-server target/etcd etcd)
mkdir -p "$ctx/etcd" && cp "$etcd/etcd" "$ctx/etcd/"
docker build -q --build-arg BASE="$base" -f deploy/docker/etcd.Dockerfile -t grip-etcd:local "$ctx/etcd" >/dev/null
# A rebuild leaves the previous images untagged: drop ours, nobody else's.
docker image prune -f --filter label=grip.image=1 >/dev/null
echo "grip:local grip-plant:local grip-prometheus:local grip-etcd:local (on $base)"
