#!/usr/bin/env bash
# Leave-one-log-out on the seed authors' logs (docs/data.md, "Leave one log
# out"): for each of the nine logs, train on the other eight, then evaluate
# the held-out log whole (`eval kstep --whole`, `eval stream --whole`), as a
# robot meeting a new day would. Prints one markdown table at the end.
#
#   docs/scripts/leave_one_log_out.sh [DATA] [OUT] [STEPS] [SEEDS]
#   defaults: ../shared/data runs/lolo 2000 1
#
# About STEPS x 0.4 s of training per log on two cores (400 steps: ~3 min).
set -euo pipefail
DATA=${1:-../shared/data}
OUT=${2:-runs/lolo}
STEPS=${3:-2000}
SEEDS=${4:-1}
GRIP=${GRIP:-target/debug/grip}
[ -x "$GRIP" ] || { echo "no $GRIP: cargo build first (or set GRIP)" >&2; exit 1; }
mkdir -p "$OUT/data"

import() {
  local path=$1 name=$2
  shift 2
  [ -f "$OUT/data/$name.mcap" ] || "$GRIP" data import "$DATA/$path" "$@" --out "$OUT/data/$name.mcap" >/dev/null
}
for p in jackal_0770/short_bags/grass jackal_0770/short_bags/ice jackal_0770/short_bags/sidewalk \
         jackal_0770/outdoor_mix bluebonnet/grass bluebonnet/gravel bluebonnet/ice5 bluebonnet/mulch; do
  import "$p" "$(echo "$p" | sed 's|short_bags/||; s|/|-|')" --robot "$(echo "$p" | cut -d/ -f1 | tr _ -)"
done
import warty/scene0_to_scene1 warty --robot warty --initial-terrain pavement --rename scene_0=pavement --rename scene_1=ice

for held in "$OUT"/data/*.mcap; do
  name=$(basename "$held" .mcap)
  dir="$OUT/without-$name"
  train=$(ls "$OUT"/data/*.mcap | grep -v "/$name.mcap$")
  if [ ! -f "$dir/split.json" ]; then
    echo "== training without $name" >&2
    # shellcheck disable=SC2086
    "$GRIP" train --data $train --out "$dir" --seeds "$SEEDS" --steps "$STEPS" >/dev/null
  fi
  "$GRIP" eval kstep --whole --data "$held" --models "$dir" --out "$dir/kstep" >/dev/null
  "$GRIP" eval stream --whole --data "$held" --models "$dir" --out "$dir/stream" >/dev/null
done

python3 - "$OUT" <<'EOF'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
print("| held-out log | terrain | k-step FE-RLS | oracle | static NODE | MAML | FE-RLS / NODE | one-step FE-RLS / NODE (whole stream) |")
print("|---|---|---|---|---|---|---|---|")
for d in sorted(out.glob("without-*")):
    k = json.loads((d / "kstep/summary.json").read_text())
    s = json.loads((d / "stream/summary.json").read_text())
    for row in k["table"]:
        terrain = row["function"].split(":", 1)[1]
        med = [m[1] for m in row["accumulated"]]
        segs = [g for g in s["segments"] if (g["terrain"] or "unlabelled") == terrain]
        fe = sum(g["mse"][0] * g["samples"] for g in segs)
        node = sum(g["mse"][2] * g["samples"] for g in segs)
        print(f"| {d.name[len('without-'):]} | {terrain} | {med[0]:.3g} | {med[1]:.3g} | {med[2]:.3g} | {med[3]:.3g} | {med[0] / med[2]:.2f} | {fe / node:.2f} |")
EOF
