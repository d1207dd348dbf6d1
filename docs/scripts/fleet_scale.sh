#!/usr/bin/env bash
# What the fleet's own services cost per robot: N synthetic robots
# (`grip fleet synthetic --as-plants`: applied command and odometry at
# $RATE Hz each, circles over grass and ice, so terrain changes make
# registry contributions) through one grip-router, with the real
# grip-ingest, grip-estimator (models/sim-fe, k = 4) and grip-registry,
# all Zenoh clients of the router, one process each, for each N given.
#
#   docs/scripts/fleet_scale.sh [ROBOTS ...]      # default: 10 100 1000
#
# Per N: CPU of each process over $SECS seconds after $WARM seconds of
# warm-up (from /proc, % of one core; per robot = / N), resident memory at
# the end, odometry -> estimate latency and estimates/s as the generator
# saw them (its `summary` line, over the whole run), and the
# contributions over the whole run: received and kept (created or fused)
# by the registry, acknowledged to the estimator, and the registry's
# durable commits (health counters). Uses the built binaries in $BIN
# (default target/debug: the dev profile the tests build). BURST=1: every
# robot publishes at the start of each period, back to back, instead of at
# a phase of its own (`--burst`).
set -euo pipefail
cd "$(dirname "$0")/../.."
source docs/scripts/measure.sh
bin=${BIN:-target/debug}
secs=${SECS:-30}
warm=${WARM:-10}
rate=${RATE:-10}
zport=${ZPORT:-17480}
fleet=scale
model=models/sim-fe
model_id=$(python3 -c "import json; print(json.load(open('$model/manifest.json'))['model_id'])")
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(10 100 1000)
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
client_config "$work/client.json5" "$zport"

rss_mb() { awk '/^VmRSS/ {printf "%.0f", $2 / 1024}' "/proc/$1/status"; }

echo "$(cpu_line); $(nproc) cores; binaries in ${bin}; ${rate} Hz a robot$([ -n "${BURST:-}" ] && echo ', all at once' || echo ', phases spread'); ${warm} s warm-up, ${secs} s measured"
printf '| robots | odometry/s | estimates/s | odom -> estimate p50 / p99 (ms) | router CPU | ingest CPU | estimator CPU | registry CPU | generator CPU | ingest / estimator memory (MB) | contributions received / kept / acknowledged / store commits |\n'
printf '|---|---|---|---|---|---|---|---|---|---|---|\n'
for n in "${sizes[@]}"; do
  rm -f "$work"/*.redb "$work"/*.jsonl
  common=(--fleet "$fleet" --zenoh-config "$work/client.json5")
  "$bin/grip-router" --fleet "$fleet" --listen "tcp/127.0.0.1:$zport" >"$work/router.log" 2>&1 &
  router=$!
  sleep 1
  "$bin/grip-registry" "${common[@]}" --db "$work/registry.redb" --model "$model_id" --no-backup >"$work/registry.log" 2>&1 &
  registry=$!
  "$bin/grip-ingest" "${common[@]}" --max-robots "$n" >"$work/ingest.log" 2>&1 &
  ingest=$!
  "$bin/grip-estimator" "${common[@]}" --model "$model" --max-robots "$n" >"$work/estimator.log" 2>&1 &
  estimator=$!
  sleep 2
  "$bin/grip" fleet synthetic "${common[@]}" --robots "$n" --rate "$rate" --as-plants ${BURST:+--burst} --duration $((warm + secs + 2)) >"$work/gen.log" 2>&1 &
  gen=$!
  sleep "$warm"
  pids=($router $ingest $estimator $registry $gen)
  before=(); for p in "${pids[@]}"; do before+=("$(cpu_ticks "$p")"); done
  sleep "$secs"
  after=(); for p in "${pids[@]}"; do after+=("$(cpu_ticks "$p")"); done
  mem="$(rss_mb $ingest) / $(rss_mb $estimator)"
  health=$("$bin/grip" fleet status --json "${common[@]}" 2>/dev/null || echo '[]')
  wait $gen || { echo "generator failed:"; tail -5 "$work/gen.log"; exit 1; }
  summary=$(sed -n 's/^summary //p' "$work/gen.log")
  read -r odom_s est_s p50 p99 < <(echo "$summary" | python3 -c '
import json, sys
d = json.load(sys.stdin)
print(round(d["odometry_sent"] / d["seconds"]), round(d["estimates_per_s"]), round(d["latency_ms"]["p50"], 1), round(d["latency_ms"]["p99"], 1))')
  contributions=$(echo "$health" | python3 -c '
import json, sys
counters = {h["service"]: h["counters"] for h in json.load(sys.stdin).get("health", [])}
r, e = counters.get("registry", {}), counters.get("estimator", {})
kept = r.get("contributions.created", 0) + r.get("contributions.fused", 0)
print(r.get("contributions.received", 0), "/", kept, "/", e.get("contributions.acknowledged", 0), "/", r.get("store.commits", 0))' 2>/dev/null || echo "?")
  cpu=(); for i in "${!pids[@]}"; do cpu+=("$(cpu_pct "${before[$i]}" "${after[$i]}" "$secs") %"); done
  printf '| %s | %s | %s | %s / %s | %s | %s | %s | %s | %s | %s | %s |\n' "$n" "$odom_s" "$est_s" "$p50" "$p99" \
    "${cpu[0]}" "${cpu[1]}" "${cpu[2]}" "${cpu[3]}" "${cpu[4]}" "$mem" "$contributions"
  echo "$health" >"$work/health-$n.json"
  [ -z "${KEEP:-}" ] || cp "$work/health-$n.json" "$KEEP/"
  kill $estimator $ingest $registry $router 2>/dev/null || true
  wait $estimator $ingest $registry $router 2>/dev/null || true
done
