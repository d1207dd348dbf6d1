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
# a phase of its own (`--burst`). SHARDS=S: S ingest and S estimator
# processes, each `--shard i/S` (CPU and memory are their sums; the ack
# latency is the worst estimator's). The registry's ack latency is what
# the estimators measured from sending a contribution to its
# acknowledgement (gauges contributions.ack_ms.p50 / .p99 over their last
# 1,024). MODEL=DIR: the estimator's model (default models/sim-fe, k = 4,
# 2 x 32; a paper-size one, k = 8, 2 x 128: `grip train skid --out DIR
# --num-basis 8 --width 128 --steps 20`, weights do not matter for cost).
# ETCD=N: the registry keeps its state in an N-node etcd cluster on
# loopback (Debian's etcd-server; the binaries built with the etcd
# feature, as the test build is) instead of a redb file; etcd's CPU is
# added to the registry's column.
set -euo pipefail
cd "$(dirname "$0")/../.."
source docs/scripts/measure.sh
bin=${BIN:-target/debug}
secs=${SECS:-30}
warm=${WARM:-10}
rate=${RATE:-10}
shards=${SHARDS:-1}
zport=${ZPORT:-17480}
fleet=scale
model=${MODEL:-models/sim-fe}
model_id=$(python3 -c "import json; print(json.load(open('$model/manifest.json'))['model_id'])")
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(10 100 1000)
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
client_config "$work/client.json5" "$zport"

rss_mb() { awk '/^VmRSS/ {printf "%.0f", $2 / 1024}' "/proc/$1/status"; }

echo "$(cpu_line); $(nproc) cores; binaries in ${bin}; ${rate} Hz a robot$([ -n "${BURST:-}" ] && echo ', all at once' || echo ', phases spread'); ${shards} ingest and ${shards} estimator process(es); ${warm} s warm-up, ${secs} s measured"
printf '| robots | odometry/s | estimates/s | odom -> estimate p50 / p99 (ms) | router CPU | ingest CPU | estimator CPU | registry CPU | generator CPU | ingest / estimator memory (MB) | contributions received / kept / acknowledged / store commits | registry ack p50 / p99 (ms) |\n'
printf '|---|---|---|---|---|---|---|---|---|---|---|---|\n'
for n in "${sizes[@]}"; do
  rm -f "$work"/*.redb "$work"/*.jsonl
  common=(--fleet "$fleet" --zenoh-config "$work/client.json5")
  "$bin/grip-router" --fleet "$fleet" --listen "tcp/127.0.0.1:$zport" >"$work/router.log" 2>&1 &
  router=$!
  sleep 1
  store=(--db "$work/registry.redb" --no-backup)
  etcds=()
  if [ -n "${ETCD:-}" ]; then
    store=()
    cluster=""
    for i in $(seq 0 $((ETCD - 1))); do cluster+="${cluster:+,}e$i=http://127.0.0.1:$((zport + 20 + 2 * i + 1))"; done
    for i in $(seq 0 $((ETCD - 1))); do
      c=$((zport + 20 + 2 * i)); p=$((c + 1))
      rm -rf "$work/etcd-$i"
      etcd --name "e$i" --data-dir "$work/etcd-$i" --listen-client-urls "http://127.0.0.1:$c" --advertise-client-urls "http://127.0.0.1:$c" \
        --listen-peer-urls "http://127.0.0.1:$p" --initial-advertise-peer-urls "http://127.0.0.1:$p" --initial-cluster "$cluster" \
        --grpc-keepalive-min-time 1s >"$work/etcd-$i.log" 2>&1 &
      etcds+=($!)
      store+=(--etcd "127.0.0.1:$c")
    done
    store+=(--etcd-prefix "run-$n-$(date +%s)/")
  fi
  "$bin/grip-registry" "${common[@]}" "${store[@]}" --model "$model_id" >"$work/registry.log" 2>&1 &
  registry=$!
  ingests=(); estimators=()
  for i in $(seq 0 $((shards - 1))); do
    split=(--max-robots "$n"); [ "$shards" = 1 ] || split+=(--shard "$i/$shards")
    "$bin/grip-ingest" "${common[@]}" --instance "ingest-$i" "${split[@]}" >"$work/ingest-$i.log" 2>&1 &
    ingests+=($!)
    "$bin/grip-estimator" "${common[@]}" --instance "estimator-$i" --model "$model" "${split[@]}" >"$work/estimator-$i.log" 2>&1 &
    estimators+=($!)
  done
  sleep 2
  "$bin/grip" fleet synthetic "${common[@]}" --robots "$n" --rate "$rate" --as-plants ${BURST:+--burst} --duration $((warm + secs + 2)) >"$work/gen.log" 2>&1 &
  gen=$!
  sleep "$warm"
  groups=("$router" "${ingests[*]}" "${estimators[*]}" "$registry ${etcds[*]}" "$gen")
  ticks() { local t=0; for p in $1; do t=$((t + $(cpu_ticks "$p"))); done; echo $t; }
  before=(); for g in "${groups[@]}"; do before+=("$(ticks "$g")"); done
  sleep "$secs"
  after=(); for g in "${groups[@]}"; do after+=("$(ticks "$g")"); done
  rss_sum() { local t=0; for p in "$@"; do t=$((t + $(rss_mb "$p"))); done; echo $t; }
  mem="$(rss_sum "${ingests[@]}") / $(rss_sum "${estimators[@]}")"
  health=$("$bin/grip" fleet status --json "${common[@]}" 2>/dev/null || echo '[]')
  wait $gen || { echo "generator failed:"; tail -5 "$work/gen.log"; exit 1; }
  summary=$(sed -n 's/^summary //p' "$work/gen.log")
  read -r odom_s est_s p50 p99 < <(echo "$summary" | python3 -c '
import json, sys
d = json.load(sys.stdin)
print(round(d["odometry_sent"] / d["seconds"]), round(d["estimates_per_s"]), round(d["latency_ms"]["p50"], 1), round(d["latency_ms"]["p99"], 1))')
  read -r contributions ack < <(echo "$health" | python3 -c '
import json, sys
health = json.load(sys.stdin).get("health", [])
def total(service, name):
    return sum(h["counters"].get(name, 0) for h in health if h["service"] == service)
def worst(name):
    values = [h["gauges"][name] for h in health if h["service"] == "estimator" and name in h.get("gauges", {})]
    return f"{max(values):.1f}" if values else "?"
kept = total("registry", "contributions.created") + total("registry", "contributions.fused")
received, acknowledged = total("registry", "contributions.received"), total("estimator", "contributions.acknowledged")
commits = total("registry", "store.commits")
print("%d/%d/%d/%d %s/%s" % (received, kept, acknowledged, commits, worst("contributions.ack_ms.p50"), worst("contributions.ack_ms.p99")))' 2>/dev/null || echo "? ?")
  cpu=(); for i in "${!groups[@]}"; do cpu+=("$(cpu_pct "${before[$i]}" "${after[$i]}" "$secs") %"); done
  printf '| %s | %s | %s | %s / %s | %s | %s | %s | %s | %s | %s | %s | %s |\n' "$n" "$odom_s" "$est_s" "$p50" "$p99" \
    "${cpu[0]}" "${cpu[1]}" "${cpu[2]}" "${cpu[3]}" "${cpu[4]}" "$mem" "${contributions//\// / }" "${ack//\// / }"
  echo "$health" >"$work/health-$n.json"
  [ -z "${KEEP:-}" ] || cp "$work/health-$n.json" "$KEEP/"
  kill "${estimators[@]}" "${ingests[@]}" $registry $router "${etcds[@]}" 2>/dev/null || true
  wait "${estimators[@]}" "${ingests[@]}" $registry $router "${etcds[@]}" 2>/dev/null || true
done
