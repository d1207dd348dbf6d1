#!/usr/bin/env bash
# A re-shard under load: N synthetic robots (`grip fleet synthetic
# --as-plants`) through one grip-router with one ingest and one estimator
# serving all of them; after $WARM s, two more estimators start with
# `--shard 0/2` and `--shard 1/2` (the configuration of the split, no code
# change) while the first still runs, as a planned move does. Each new
# estimator asks for the state of every robot it takes on
# (`--handover-timeout-ms`, HANDOVER_MS, default 500; 0: start from zero
# knowledge). Once both have every robot, the script compares, through the
# router's HTTP gateway, each robot's state at the old and at the new
# estimator: the share of robots whose two states stand at the same
# transition with identical coefficients, the largest relative difference
# of alpha where they are at the same transition, and the mean one-step
# prediction error at each. Then it stops the old estimator and reports
# the generator's latency over the whole run. SETTLE=S: compare S seconds
# after the new estimators serve every robot (default 0: at once, when a
# fresh start has seen only a few transitions).
#
#   docs/scripts/fleet_reshard.sh [ROBOTS]      # default 100
set -euo pipefail
cd "$(dirname "$0")/../.."
source docs/scripts/measure.sh
bin=${BIN:-target/debug}
warm=${WARM:-15}
rate=${RATE:-10}
handover_ms=${HANDOVER_MS:-500}
zport=${ZPORT:-17490}
rest=127.0.0.1:${REST_PORT:-17491}
fleet=reshard
model=models/sim-fe
n=${1:-100}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"' EXIT
client_config "$work/client.json5" "$zport"
common=(--fleet "$fleet" --zenoh-config "$work/client.json5")
model_id=$(python3 -c "import json; print(json.load(open('$model/manifest.json'))['model_id'])")

echo "$(cpu_line); $(nproc) cores; $n robots at $rate Hz; handover timeout $handover_ms ms"
"$bin/grip-router" --fleet "$fleet" --listen "tcp/127.0.0.1:$zport" --rest "$rest" >"$work/router.log" 2>&1 &
sleep 1
"$bin/grip-registry" "${common[@]}" --db "$work/registry.redb" --model "$model_id" --no-backup >"$work/registry.log" 2>&1 &
"$bin/grip-ingest" "${common[@]}" --max-robots "$n" >"$work/ingest.log" 2>&1 &
"$bin/grip-estimator" "${common[@]}" --instance estimator-old --model "$model" --max-robots "$n" >"$work/old.log" 2>&1 &
old=$!
sleep 2
"$bin/grip" fleet synthetic "${common[@]}" --robots "$n" --rate "$rate" --as-plants --duration $((warm + 40)) >"$work/gen.log" 2>&1 &
gen=$!
sleep "$warm"

started=$(date +%s.%N)
for i in 0 1; do
  "$bin/grip-estimator" "${common[@]}" --instance "estimator-$i" --model "$model" --shard "$i/2" \
    --handover-timeout-ms "$handover_ms" >"$work/new-$i.log" 2>&1 &
done
# Until the two new estimators serve every robot between them.
counter() { "$bin/grip" fleet status --json "${common[@]}" 2>/dev/null | python3 -c '
import json, sys
health = json.load(sys.stdin).get("health", [])
new = [h for h in health if h["instance"] in ("estimator-0", "estimator-1")]
resumed = sum(h["counters"].get("handover.resumed", 0) for h in new)
fresh = sum(h["counters"].get("handover.none", 0) for h in new)
print(resumed, fresh, resumed + fresh)'; }
for _ in $(seq 200); do
  read -r resumed fresh total < <(counter || echo "0 0 0")
  [ "$total" -lt "$n" ] || break
  sleep 0.2
done
took=$(echo "$(date +%s.%N) - $started" | bc -l)
printf 'both new estimators serve all %d robots %.1f s after they started: %d resumed from the old estimator'"'"'s state, %d from zero knowledge\n' \
  "$total" "$took" "$resumed" "$fresh"
sleep "${SETTLE:-0}"
curl -s "http://$rest/grip/$fleet/*/state" >"$work/states.json"
python3 - "$work/states.json" <<'PY'
import json, sys, collections
replies = json.load(open(sys.argv[1]))
by_robot = collections.defaultdict(list)
for r in replies:
    v = r["value"]
    by_robot[v["robot"]].append(v)
pairs = [s for s in by_robot.values() if len(s) == 2]
same = [(a, b) for a, b in pairs if a["last_seq"] == b["last_seq"]]
identical = sum(1 for a, b in same if a["alpha"] == b["alpha"])
def rel(a, b):
    norm = max(sum(x * x for x in a["alpha"]) ** 0.5, 1e-12)
    return sum((x - y) ** 2 for x, y in zip(a["alpha"], b["alpha"])) ** 0.5 / norm
worst = max((rel(a, b) for a, b in same), default=float("nan"))
errors = [(a["innovation"]["mean_prediction_error"], b["innovation"]["mean_prediction_error"]) for a, b in pairs]
print(f"{len(pairs)} robots answered by two estimators; {len(same)} at the same transition, of them {identical} with identical alpha; "
      f"largest relative alpha difference at the same transition {worst:.2e}")
ratios = sorted(max(a["covariance_trace"], b["covariance_trace"]) / max(min(a["covariance_trace"], b["covariance_trace"]), 1e-300) for a, b in same)
if ratios:
    print(f"trace P, larger over smaller of the two at the same transition: median {ratios[len(ratios)//2]:.3g}, largest {ratios[-1]:.3g}")
if errors:
    lo = sorted(min(e) for e in errors); hi = sorted(max(e) for e in errors)
    print(f"mean one-step prediction error (EMA), median over robots: the lower of each pair {lo[len(lo)//2]:.3e}, the higher {hi[len(hi)//2]:.3e}")
PY
kill $old
wait $gen || { echo "generator failed:"; tail -5 "$work/gen.log"; exit 1; }
sed -n 's/^summary //p' "$work/gen.log" | python3 -c '
import json, sys
d = json.load(sys.stdin)
print("generator, whole run: %d robots estimated of %d; odometry -> estimate p50 %.1f ms, p99 %.1f ms, max %.1f ms" % (
    d["robots_estimated"], d["robots"], d["latency_ms"]["p50"], d["latency_ms"]["p99"], d["latency_ms"]["max"]))'
grep -h -E "WARN|ERROR" "$work"/new-*.log | head -5 || true
