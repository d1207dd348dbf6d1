#!/usr/bin/env bash
# The memory of every robot's estimator and planner over N restarts of all the
# on-board routers at once (SIGKILL, `docker start` 2 s later, 6 s apart) on the compose
# fleet, probed after each (container_memory.py: RssAnon, kB). docs/reliability.md
# ("Memory") quotes it. Optional glibc tunables for robot-1's and robot-3's ingest,
# estimator and planner, robot-2 the baseline, to compare settings in one run:
#
#   docs/scripts/restart_memory.sh [N]          default N=15
#   T1=glibc.pthread.stack_cache_size=0 T3=... docs/scripts/restart_memory.sh 15
#
set -euo pipefail
cd "$(dirname "$0")/../.."
n=${1:-15}
T1=${T1:-glibc.malloc.arena_max=1}   # the default: the same as MALLOC_ARENA_MAX=1
T3=${T3:-glibc.malloc.arena_max=1}
dir=$(mktemp -d)
export GRIP_DEPLOY_DIR=$dir GRIP_PROJECT=gripmem GRIP_PORT=27447 GRIP_REST_PORT=28000 GRIP_PROMETHEUS_PORT=29090 ROBOTS=3 MONITORING=0
dc() { docker-compose -p gripmem -f "$dir/docker-compose.yml" "$@"; }
trap 'dc down -v -t 2 >/dev/null 2>&1 || true; rm -rf "$dir"' EXIT
deploy/fleet up >/dev/null 2>&1
python3 - "$T1" "$T3" "$dir/docker-compose.yml" <<'PY'
import sys
t1, t3 = sys.argv[1], sys.argv[2]
p = sys.argv[3]
s = open(p).read()
for robot, t in (("robot-1", t1), ("robot-3", t3)):
    for svc in ("estimator", "ingest", "planner"):
        head = f"  {robot}-{svc}:\n    <<: *grip\n"
        env = f'    environment:\n      GRIP_FLEET: "demo"\n      RUST_LOG: "info"\n      MALLOC_ARENA_MAX: "1"\n      GLIBC_TUNABLES: "{t}"\n'
        assert head in s, head
        s = s.replace(head, head + env)
open(p, 'w').write(s)
PY
dc up -d >/dev/null 2>&1
sleep 60
probe() { for r in 1 2 3; do for svc in estimator planner; do printf '%s ' "r$r-$svc $(docs/scripts/container_memory.py gripmem_robot-$r-${svc}_1 | sed 's/.*RssAnon=//; s/ kB.*//')"; done; done; echo; }
echo "start: $(probe)"
for i in $(seq "$n"); do
  for r in 1 2 3; do docker kill -s SIGKILL gripmem_robot-$r-router_1 >/dev/null; done
  sleep 2
  for r in 1 2 3; do docker start gripmem_robot-$r-router_1 >/dev/null; done
  sleep 6
  echo "restart $i: $(probe)"
done
docker exec gripmem_robot-1-estimator_1 sh -c 'tr "\0" "\n" < /proc/1/environ | grep GLIBC' || true
