#!/usr/bin/env bash
# The chaos run: the compose fleet for SECONDS (default 600) while its
# services are SIGKILLed and restarted at random, robots are cut off for
# 5-60 s and one robot's keys are flooded; then the checks of
# tests/e2e/chaos.rs (acknowledged contributions all in the
# history, planning within 3 s of each restart, no unexpected restarts,
# memory within 10 % in the second half: the first is warm-up). The test suite runs a 60 s version.
#
#   tests/chaos.sh [SECONDS] [SEED]
set -euo pipefail
cd "$(dirname "$0")/.."
export GRIP_CHAOS_SECONDS=${1:-600}
[ -n "${2:-}" ] && export GRIP_CHAOS_SEED=$2
mkdir -p runs
log=runs/chaos-$(date +%Y%m%d-%H%M%S).log
cargo nextest run --workspace --profile chaos --no-capture \
  -E 'package(grip-tests) & binary(e2e) & test(the_compose_fleet_survives_random_kills_partitions_and_floods)' 2>&1 | tee "$log"
echo "log: $log ($(lscpu | sed -n 's/^Model name: *//p'))"
