#!/usr/bin/env bash
# What the operators' live page costs: bytes per second to one browser and
# the router's CPU (Zenoh routing plus the gateway), for synthetic fleets
# (`grip fleet synthetic`: odometry 20 Hz, estimates and plans 10 Hz per
# robot) of each size given.
#
#   docs/scripts/page_load.sh [ROBOTS ...]      # default: 3 50
#
# Uses the built binaries in $BIN (default target/debug; build them first,
# e.g. `cargo build -p grip -p grip-router`). Per size: $SECS seconds
# (default 30) with no page open, then $SECS with one page's event stream
# open (curl, counting bytes), from the router's /proc utime + stime.
set -euo pipefail
cd "$(dirname "$0")/../.."
source docs/scripts/measure.sh
bin=${BIN:-target/debug}
secs=${SECS:-30}
port=${PORT:-18080}
zport=${ZPORT:-17460}
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(3 50)
logs=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$logs"' EXIT

echo "$(cpu_line); ${secs} s a measurement"
printf '| robots | page (HTML+JS+CSS) bytes | first snapshot bytes | stream bytes/s | router CPU, no page | router CPU, one page |\n|---|---|---|---|---|---|\n'
for n in "${sizes[@]}"; do
  "$bin/grip-router" --fleet load --listen "tcp/127.0.0.1:$zport" --rest "127.0.0.1:$port" >"$logs/router.log" 2>&1 &
  router=$!
  until curl -sf -o /dev/null "http://127.0.0.1:$port/"; do sleep 0.2; done
  "$bin/grip" fleet synthetic --fleet load --robots "$n" --duration $((3 * secs + 30)) --connect "tcp/127.0.0.1:$zport" >"$logs/synthetic.log" 2>&1 &
  gen=$!
  # Every robot seen (and a registry/health poll or two) before measuring.
  seen() { curl -sN --max-time 2 "http://127.0.0.1:$port/events" | sed -n 's/^data: //p' | head -1 | grep -o '"robot-[0-9]*":{' | wc -l || true; }
  until [ "$(seen)" -ge "$n" ]; do sleep 1; done
  sleep 5
  page=$(for f in / app.js style.css; do curl -s "http://127.0.0.1:$port/$f"; done | wc -c)
  snapshot=$(curl -sN --max-time 2 "http://127.0.0.1:$port/events" | sed -n 's/^data: //p' | head -1 | wc -c || true)
  c0=$(cpu_ticks $router); sleep "$secs"; c1=$(cpu_ticks $router)
  bytes=$(curl -sN --max-time "$secs" "http://127.0.0.1:$port/events" | wc -c || true)
  c2=$(cpu_ticks $router)
  printf '| %s | %s | %s | %s | %s %% | %s %% |\n' "$n" "$page" "$snapshot" "$((bytes / secs))" "$(cpu_pct $c0 $c1 $secs)" "$(cpu_pct $c1 $c2 $secs)"
  kill $gen $router 2>/dev/null || true
  wait $gen $router 2>/dev/null || true
done
