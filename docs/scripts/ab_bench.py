#!/usr/bin/env python3
"""Interleaved A/B of two criterion bench binaries on a noisy machine.

Runs A, B, A, B, ... (ROUNDS each), every run with its own filter (bench
names may differ between the two builds), and prints each benchmark's
criterion median per run, the median over runs and the B/A ratio of those.
Interleaving puts both builds through the same slow and fast minutes of a
shared machine, which back-to-back runs do not.

    docs/scripts/ab_bench.py --a OLD_BIN --a-filter 'mppi/(x|y)$' \
        --b NEW_BIN --b-filter 'mppi/avx512/(x|y)$' --rounds 3

Bench binaries: `cargo bench -p CRATE --bench NAME --no-run` prints the
path of each (target/release/deps/NAME-HASH). Names are matched between A
and B by their last path component.
"""

import argparse
import re
import statistics
import subprocess
import sys

UNITS = {"ps": 1e-9, "ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}
# criterion: "mppi/robot_k3  time:   [0.87 ms 0.88 ms 0.89 ms]", the name
# on the same line or the one before when it is long.
TIME = re.compile(r"time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]")


def run(binary, filter_, seconds):
    cmd = [binary, "--bench", "--warm-up-time", "1", "--measurement-time", str(seconds), filter_]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    medians, name = {}, None
    for line in out.splitlines():
        m = TIME.search(line)
        head = line[: m.start()].strip() if m else line.strip()
        if head and not head.startswith(("Benchmarking", "Found", "change", "Performance", "thrpt", "CPU paths")):
            name = head.split()[0]
        if m and name:
            medians[name.rsplit("/", 1)[-1]] = float(m.group(1)) * UNITS[m.group(2)]
            name = None
    if not medians:
        sys.exit(f"{binary} printed no criterion times for {filter_!r}")
    return medians


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--a", required=True, help="bench binary A (the baseline)")
    p.add_argument("--a-filter", required=True)
    p.add_argument("--b", required=True, help="bench binary B (the change)")
    p.add_argument("--b-filter", required=True)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--measurement-time", type=int, default=5, help="criterion seconds per benchmark")
    args = p.parse_args()

    runs = {"A": [], "B": []}
    for r in range(args.rounds):
        for side, binary, filter_ in (("A", args.a, args.a_filter), ("B", args.b, args.b_filter)):
            print(f"round {r + 1}/{args.rounds}: {side}", file=sys.stderr, flush=True)
            runs[side].append(run(binary, filter_, args.measurement_time))

    names = sorted(set(runs["A"][0]) & set(runs["B"][0]))
    if not names:
        sys.exit("no benchmark name in common between A and B: check the filters")
    print("| benchmark | A runs (ms) | B runs (ms) | A median | B median | B / A |")
    print("|---|---|---|---|---|---|")
    for n in names:
        a = [m[n] for m in runs["A"] if n in m]
        b = [m[n] for m in runs["B"] if n in m]
        ma, mb = statistics.median(a), statistics.median(b)
        fmt = lambda xs: " / ".join(f"{x:.3g}" for x in xs)
        print(f"| {n} | {fmt(a)} | {fmt(b)} | {ma:.3g} | {mb:.3g} | {mb / ma:.3f} |")


if __name__ == "__main__":
    main()
