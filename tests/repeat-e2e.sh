#!/usr/bin/env bash
# The end-to-end group N times in a row beside a CPU hog on every core, to
# show it does not flake on a loaded machine (docs/reliability.md quotes
# the result).
#
#   tests/repeat-e2e.sh [N] [FILTER]    default N=20, FILTER: the whole e2e group
#
# e.g. tests/repeat-e2e.sh 5 'test(fleet::)'. Each run's output goes to
# runs/repeat-e2e/<n>.log; the last line says how many passed. Exits
# non-zero if any run failed.
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-20}
filter=${2:-all()}
out=runs/repeat-e2e
mkdir -p "$out"

cargo nextest run --workspace --no-run >/dev/null

hogs=()
stop_hogs() { for p in "${hogs[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap stop_hogs EXIT
for _ in $(seq "$(nproc)"); do
  yes >/dev/null &
  hogs+=($!)
done

passed=0
started=$(date +%s)
for i in $(seq "$n"); do
  t0=$(date +%s)
  if cargo nextest run --workspace -E "package(grip-tests) & binary(e2e) & ($filter)" --no-fail-fast >"$out/$i.log" 2>&1; then
    passed=$((passed + 1))
    verdict=pass
  else
    verdict=FAIL
  fi
  printf 'run %d/%d: %s in %d s (%s)\n' "$i" "$n" "$verdict" "$(($(date +%s) - t0))" "$out/$i.log"
done
printf '%d/%d passed beside %d CPU hogs, %d s in all (%s)\n' "$passed" "$n" "${#hogs[@]}" "$(($(date +%s) - started))" "$(lscpu | sed -n 's/^Model name: *//p')"
[ "$passed" = "$n" ]
