#!/usr/bin/env python3
"""What is a glitch and what is motion in the seed authors' logs
(docs/data.md, "What is a glitch"): per log, over transitions at dt
(each ending at the first sample at least 0.95 dt after its start, as
grip's transition builder forms them),

- how far each body-frame component of the pose increment over dt (vx,
  vy; wz) lies outside the values the odometry reports at the two ends;
- the largest change of the reported forward speed over a transition
  (m/s^2), and how many one-sample spikes there are.

Reads the CSV folders (odom.csv: Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel)
from the data directory given; copies nothing.

    python3 docs/scripts/glitches.py ../shared/data
"""

import argparse
import csv
import math
from pathlib import Path

LOGS = [
    "bluebonnet/grass",
    "bluebonnet/gravel",
    "bluebonnet/ice5",
    "bluebonnet/mulch",
    "jackal_0770/short_bags/grass",
    "jackal_0770/short_bags/ice",
    "jackal_0770/short_bags/sidewalk",
    "jackal_0770/outdoor_mix",
    "warty/scene0_to_scene1",
]


def quantile(values, p):
    v = sorted(values)
    return v[min(len(v) - 1, int(p * len(v)))]


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def outside(value, a, b):
    """How far value lies outside [min(a, b), max(a, b)]; 0 inside."""
    return max(0.0, value - max(a, b), min(a, b) - value)


def analyse(folder, dt, margin_speed, margin_yaw):
    rows = list(csv.DictReader(open(folder / "odom.csv")))
    col = lambda name: [float(r[name]) for r in rows]
    t, x, y, yaw = col("Time"), col("xPos"), col("yPos"), col("yaw")
    vx, vy, wz = col("xVel"), col("yVel"), col("zAngVel")
    linear, turning, accel = [], [], []
    i = 0
    while i < len(t) - 1:
        j = i + 1
        while j < len(t) and t[j] - t[i] < 0.95 * dt:
            j += 1
        if j >= len(t):
            break
        h = t[j] - t[i]
        if 0 < h <= 0.5:
            c, s = math.cos(yaw[i]), math.sin(yaw[i])
            dx, dy = x[j] - x[i], y[j] - y[i]
            bx, by = (c * dx + s * dy) / h, (-s * dx + c * dy) / h
            bw = wrap(yaw[j] - yaw[i]) / h
            linear.append(max(outside(bx, vx[i], vx[j]), outside(by, vy[i], vy[j])))
            turning.append(outside(bw, wz[i], wz[j]))
            accel.append(abs(vx[j] - vx[i]) / h)
        i = j
    spikes = sum(
        1
        for k in range(1, len(t) - 1)
        if abs(vx[k] - vx[k - 1]) > 1.0 and abs(vx[k] - vx[k + 1]) > 1.0 and (vx[k] - vx[k - 1]) * (vx[k] - vx[k + 1]) > 0
    )
    return {
        "transitions": len(linear),
        "median": quantile(linear, 0.5),
        "p99": quantile(linear, 0.99),
        "p999": quantile(linear, 0.999),
        "max": max(linear),
        "yaw_p99": quantile(turning, 0.99),
        "yaw_p999": quantile(turning, 0.999),
        "yaw_max": max(turning),
        "over": sum(v > margin_speed for v in linear),
        "yaw_over": sum(v > margin_yaw for v in turning),
        "max_accel": max(accel),
        "spikes": spikes,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", type=Path, help="the folder holding the seed logs (../shared/data)")
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--margin-speed", type=float, default=3.0)
    ap.add_argument("--margin-yaw", type=float, default=3.0)
    a = ap.parse_args()
    print(
        "| log | transitions | median (m/s) | 99th pct | 99.9th pct | max | yaw 99th (rad/s) | yaw 99.9th | yaw max "
        f"| over {a.margin_speed:g} m/s / {a.margin_yaw:g} rad/s | max d vx / dt (m/s^2) | one-sample spikes |"
    )
    print("|---" * 12 + "|")
    for log in LOGS:
        folder = a.data / log
        if not (folder / "odom.csv").is_file():
            print(f"| {log} | (missing) |")
            continue
        r = analyse(folder, a.dt, a.margin_speed, a.margin_yaw)
        print(
            f"| {log} | {r['transitions']} | {r['median']:.2f} | {r['p99']:.2f} | {r['p999']:.2f} | {r['max']:.1f} "
            f"| {r['yaw_p99']:.2f} | {r['yaw_p999']:.2f} | {r['yaw_max']:.1f} | {r['over']} / {r['yaw_over']} "
            f"| {r['max_accel']:.1f} | {r['spikes']} |"
        )


if __name__ == "__main__":
    main()
