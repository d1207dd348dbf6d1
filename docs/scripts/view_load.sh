#!/usr/bin/env bash
# What `grip view` (the Foxglove live view) costs: its CPU with no client
# and with one client subscribed to every channel, and the bytes per
# second that client receives, for synthetic fleets (`grip fleet
# synthetic`: odometry 20 Hz, estimates and plans 10 Hz per robot) of each
# size given, all Zenoh clients of one grip-router.
#
#   docs/scripts/view_load.sh [ROBOTS ...]      # default: 3 50
#
# Uses the built binaries in $BIN (default target/debug). The client is
# docs/scripts/foxglove_client.py, in a scratch venv with `websockets`
# from PyPI (target/view-load-venv). $SECS seconds a measurement (default 30).
set -euo pipefail
cd "$(dirname "$0")/../.."
source docs/scripts/measure.sh
bin=${BIN:-target/debug}
secs=${SECS:-30}
zport=${ZPORT:-17470}
wsport=${WSPORT:-18770}
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(3 50)
venv=target/view-load-venv
[ -x "$venv/bin/python" ] || { python3 -m venv "$venv" && "$venv/bin/pip" install -q websockets; }
logs=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$logs"' EXIT
client_config "$logs/client.json5" "$zport"


echo "$(cpu_line); ${secs} s a measurement"
printf '| robots | channels | to one client, bytes/s | messages/s | grip view CPU, no client | grip view CPU, one client |\n|---|---|---|---|---|---|\n'
for n in "${sizes[@]}"; do
  "$bin/grip-router" --fleet load --listen "tcp/127.0.0.1:$zport" >"$logs/router.log" 2>&1 &
  router=$!
  sleep 1
  "$bin/grip" view --fleet load --ws "127.0.0.1:$wsport" --zenoh-config "$logs/client.json5" >"$logs/view.log" 2>&1 &
  view=$!
  "$bin/grip" fleet synthetic --fleet load --robots "$n" --duration $((3 * secs + 60)) --zenoh-config "$logs/client.json5" >"$logs/synthetic.log" 2>&1 &
  gen=$!
  # Every robot's channels made (three per robot, and /tf) before measuring.
  until [ "$(grep -c 'Foxglove channels' "$logs/view.log" || true)" -ge "$n" ]; do sleep 1; done
  sleep 5
  c0=$(cpu_ticks $view); sleep "$secs"; c1=$(cpu_ticks $view)
  client=$("$venv/bin/python" docs/scripts/foxglove_client.py "ws://127.0.0.1:$wsport" $((3 * n + 1)) "$secs")
  c2=$(cpu_ticks $view)
  read -r channels bps mps < <(echo "$client" | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["channels"], d["bytes_per_s"], d["messages_per_s"])')
  printf '| %s | %s | %s | %s | %s %% | %s %% |\n' "$n" "$channels" "$bps" "$mps" "$(cpu_pct $c0 $c1 $secs)" "$(cpu_pct $c1 $c2 $secs)"
  kill $gen $view $router 2>/dev/null || true
  wait $gen $view $router 2>/dev/null || true
done
