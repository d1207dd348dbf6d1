#!/usr/bin/env bash
# A planner's resident memory over a long run of the compose fleet: brings
# the fleet up (deploy/fleet up), reads VmRSS of every planner process
# (PID 1 of its container) every INTERVAL seconds for MINUTES minutes,
# prints one row per sample and the growth from the first sample after
# warm-up, then takes the fleet down (the registry's volume stays).
#
#   deploy/planner-memory.sh [MINUTES=10] [INTERVAL=30]
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-10}
interval=${2:-30}
project=${GRIP_PROJECT:-grip}
robots=${ROBOTS:-3}

deploy/fleet up >/dev/null 2>&1
trap 'deploy/fleet down >/dev/null 2>&1 || true' EXIT
containers=()
for i in $(seq 1 "$robots"); do containers+=("${project}_robot-${i}-planner_1"); done

rss() { docker exec "$1" awk '/^VmRSS/ {print $2}' /proc/1/status; }
printf 't_s'; for c in "${containers[@]}"; do printf '\t%s_kB' "${c#"${project}"_}"; done; printf '\n'
start=$(date +%s)
declare -A first

while [ $(( $(date +%s) - start )) -le $(( minutes * 60 )) ]; do
  t=$(( $(date +%s) - start ))
  printf '%s' "$t"
  for c in "${containers[@]}"; do
    kb=$(rss "$c")
    printf '\t%s' "$kb"
    # The first minute is warm-up (allocator pools, the first plans).
    if [ "$t" -ge 60 ] && [ -z "${first[$c]:-}" ]; then first[$c]=$kb; fi
  done
  printf '\n'
  sleep "$interval"
done
for c in "${containers[@]}"; do
  kb=$(rss "$c")
  echo "${c#"${project}"_}: ${first[$c]:-?} kB after warm-up -> $kb kB at the end ($(( kb - ${first[$c]:-$kb} )) kB)"
done
