#!/usr/bin/env python3
"""Compares two `grip eval kstep` runs start by start (same data, same
--seed, so the same start times): per terrain, each method's median
accumulated error in both runs (the upper middle, as grip's tables) and
their ratio, the geometric mean of the ratios, and the largest relative
difference of any one start.

    python3 docs/scripts/kstep_compare.py runs/logs/kstep runs/logs/kstep-euler [--labels rk4 euler]
"""
import argparse
import csv
import math
import pathlib
import statistics
import sys

METHODS = ["fe_rls", "oracle", "node", "maml"]


def load(run: pathlib.Path):
    path = run / "kstep.csv" if run.is_dir() else run
    if not path.exists():
        sys.exit(f"{path}: no such file (give a `grip eval kstep --out` folder or its kstep.csv)")
    with path.open() as f:
        return {(r["seed"], r["function"], r["start_s"]): r for r in csv.DictReader(f)}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("a", type=pathlib.Path)
    p.add_argument("b", type=pathlib.Path)
    p.add_argument("--labels", nargs=2, default=["a", "b"])
    args = p.parse_args()
    a, b = load(args.a), load(args.b)
    common = sorted(set(a) & set(b))
    if not common:
        sys.exit("the two runs share no start (different data, seeds or --seed?)")
    if len(common) != len(a) or len(common) != len(b):
        print(f"note: {len(a)} and {len(b)} starts, {len(common)} in common; comparing those", file=sys.stderr)
    terrains = sorted({k[1] for k in common})
    la, lb = args.labels
    for m in METHODS:
        col = f"{m}_accumulated"
        ratios, worst = [], 0.0
        print(f"\n{m}: median accumulated {15}-step error, {la} / {lb}")
        for t in terrains:
            keys = [k for k in common if k[1] == t]
            va = [float(a[k][col]) for k in keys]
            vb = [float(b[k][col]) for k in keys]
            ma, mb = statistics.median_high(va), statistics.median_high(vb)
            ratios.append(mb / ma)
            worst = max(worst, max(abs(x - y) / max(abs(x), 1e-12) for x, y in zip(va, vb)))
            print(f"  {t:<40} {ma:10.3e} {mb:10.3e}  x{mb / ma:6.3f}")
        gm = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
        better = sum(r < 1 for r in ratios)
        print(f"  geometric mean of {lb}/{la}: {gm:.3f}; {lb} lower on {better} of {len(ratios)}; largest one-start relative difference {worst:.2e}")


if __name__ == "__main__":
    main()
