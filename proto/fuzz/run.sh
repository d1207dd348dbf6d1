#!/usr/bin/env bash
# Coverage-guided fuzzing of every network decoder (grip_proto::fuzzing),
# RUNS inputs per target (default 1,000,000), one libFuzzer process each.
# Needs a nightly toolchain and cargo-fuzz:
#   cargo +nightly --version && cargo install cargo-fuzz --locked
#   proto/fuzz/run.sh            # 1 M inputs per target
#   RUNS=100000 proto/fuzz/run.sh
# The corpus starts from proto/fuzz/seeds (valid messages, the same as the
# smoke test's). A crash leaves its input under proto/fuzz/artifacts/<target>/;
# make it a seed of proto/tests/fuzz_smoke.rs once fixed.
set -euo pipefail
cd "$(dirname "$0")"
RUNS="${RUNS:-1000000}"
cargo +nightly --version >/dev/null || { echo "fuzz: no nightly toolchain (cargo +nightly)" >&2; exit 2; }
cargo +nightly fuzz --help >/dev/null 2>&1 || { echo "fuzz: cargo-fuzz missing: cargo install cargo-fuzz --locked" >&2; exit 2; }
printf '| target | inputs run | seconds | crashes |\n|---|---|---|---|\n'
for target in json_messages cdr_messages keys_and_order; do
    mkdir -p "corpus/$target"
    [ -d "seeds/$target" ] && cp -n seeds/"$target"/* "corpus/$target/"
    start=$(date +%s)
    if cargo +nightly fuzz run "$target" "corpus/$target" -- -runs="$RUNS" -max_len=4096 >"/tmp/fuzz-$target.log" 2>&1; then
        crashes=0
    else
        crashes=1
    fi
    done_runs=$(grep -oE '^(#[0-9]+|Done [0-9]+ runs)' "/tmp/fuzz-$target.log" | tail -1 | grep -oE '[0-9]+' || echo "?")
    printf '| %s | %s | %s | %s |\n' "$target" "$done_runs" "$(( $(date +%s) - start ))" "$crashes"
    [ "$crashes" = 0 ] || { tail -30 "/tmp/fuzz-$target.log" >&2; }
done
