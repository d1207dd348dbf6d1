#!/usr/bin/env bash
# The fleet router restarted CYCLES times (default 20) under the compose
# fleet of three robots, each cycle after the faults the compose test puts
# before it (the registry SIGKILLed, robot-2 cut off the fleet network for
# 10 s), to find how often the fleet does not come back by itself: every
# robot's planner planning (its iteration counter growing, read through the
# fleet router) and the registry answering, within LIMIT s (default 60).
# Prints each cycle's recovery time and which containers restarted; keeps
# the whole `docker-compose logs` of a cycle that did not recover in
# runs/router-restarts/ and stops there. docs/reliability.md quotes results.
#
#   tests/router-restarts.sh [CYCLES] [LIMIT]
set -euo pipefail
cd "$(dirname "$0")/.."
cycles=${1:-20}
limit=${2:-60}
out=runs/router-restarts
mkdir -p "$out"
dir=$(mktemp -d)
project=griprestarts$$
port=$((20000 + $$ % 20000))
export GRIP_DEPLOY_DIR=$dir GRIP_PROJECT=$project GRIP_PORT=$port GRIP_REST_PORT=$((port + 1)) ROBOTS=3 MONITORING=0
compose() { docker-compose -p "$project" -f "$dir/docker-compose.yml" "$@"; }
cleanup() { compose down -v >/dev/null 2>&1 || true; rm -rf "$dir"; }
trap cleanup EXIT

cargo nextest run --workspace --no-run >/dev/null 2>&1
deploy/images.sh >/dev/null
deploy/fleet up >/dev/null 2>&1
export GRIP_ZENOH_CONFIG=$dir/zenoh/operator.json5

# "robot-1 123 robot-2 456 ..." (planner iterations) and the registry's uptime,
# or nothing when the fleet router does not answer.
snapshot() {
  target/debug/grip fleet status --json 2>/dev/null | jq -r '
    [.health[] | select(.service == "planner") | "\(.instance)=\(.counters.iterations // 0)"] as $p
    | ([.health[] | select(.service == "registry")] | length) as $r
    | "\($p | sort | join(" ")) registry=\($r)"' 2>/dev/null || true
}

# Waits until every robot's planner counter grew past the snapshot taken
# after the fault and the registry answers; prints the seconds it took.
recovered() {
  local since=$1 first now
  first=$(snapshot)
  while :; do
    sleep 1
    now=$(snapshot)
    if [ -n "$now" ] && python3 - "$first" "$now" <<'EOF'
import sys
def parse(s):
    return dict(kv.split("=") for kv in s.split())
a, b = parse(sys.argv[1]) if sys.argv[1] else {}, parse(sys.argv[2])
robots = [f"robot-{i}" for i in (1, 2, 3)]
ok = int(b.get("registry", 0)) > 0 and all(int(b.get(r, 0)) > int(a.get(r, -1)) for r in robots)
sys.exit(0 if ok else 1)
EOF
    then
      echo $(($(date +%s) - since)); return 0
    fi
    first=${first:-$now}
    [ $(($(date +%s) - since)) -ge "$limit" ] && return 1
  done
}

starts() { for c in $(compose ps -q); do docker inspect -f '{{.Name}} {{.RestartCount}} {{.State.StartedAt}}' "$c"; done | sort; }

t0=$(date +%s)
recovered "$t0" >/dev/null || { echo "the fleet did not come up within $limit s" >&2; compose logs --no-color >"$out/up.log" 2>&1; exit 1; }
passed=0
for i in $(seq "$cycles"); do
  compose kill -s SIGKILL registry >/dev/null 2>&1 && compose start registry >/dev/null 2>&1
  docker network disconnect "${project}_fleet" "${project}_robot-2-router_1"
  sleep 10
  docker network connect "${project}_fleet" "${project}_robot-2-router_1"
  sleep 5
  before=$(starts | grep -v "_router_1 ")
  compose restart -t 5 router >/dev/null 2>&1
  t=$(date +%s)
  if secs=$(recovered "$t"); then
    moved=$(diff <(echo "$before") <(starts | grep -v "_router_1 ") | sed -n 's/^> \/\([^ ]*\) .*/\1/p' | tr '\n' ' ')
    passed=$((passed + 1))
    printf 'cycle %d/%d: recovered %d s after the router restart%s\n' "$i" "$cycles" "$secs" "${moved:+; restarted: $moved}"
  else
    compose logs --no-color --timestamps >"$out/cycle-$i.log" 2>&1
    printf 'cycle %d/%d: NOT recovered within %d s (logs: %s)\n' "$i" "$cycles" "$limit" "$out/cycle-$i.log"
    break
  fi
done
printf '%d/%d cycles recovered, %d s in all (%s)\n' "$passed" "$cycles" "$(($(date +%s) - t0))" "$(lscpu | sed -n 's/^Model name: *//p')"
[ "$passed" = "$cycles" ]
