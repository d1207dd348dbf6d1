"""`grip-sim bench`: the plant's real-time factor alone (no network, no
message encoding) for N robots in one world driving exciting commands."""

from __future__ import annotations

import json
import statistics
import time

from grip_sim.excite import excite
from grip_sim.plant import Plant
from grip_sim.scenario import Region, RobotSpec, Scenario

LANE = 6.0  # m between robots' start points, so they rarely meet


def world_of(n: int) -> Scenario:
    robots = [RobotSpec(f"bench-{i}", (LANE * (i % 4), LANE * (i // 4), 0.0), []) for i in range(n)]
    # 3 m ice stripes every 6 m across x, between the start points: robots
    # cross both friction regimes, and the terrain lookup has regions to search.
    ice = [Region("ice", 0.08, rect=(LANE * j + 1.5, -1e3, LANE * j + 4.5, 1e3)) for j in range(-4, 8)]
    return Scenario(f"bench-{n}", Region("pavement", 0.9), regions=ice, robots=robots)


def run_once(n: int, seconds: float, rate: float = 10.0, seed: int = 0) -> dict:
    plant = Plant(world_of(n), rate=rate)
    targets = [excite(seconds, rate, seed + i) for i in range(n)]
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(len(targets[0])):
        plant.begin_tick()
        for i in range(n):
            plant.apply(i, (float(targets[i][k, 0]), float(targets[i][k, 1])))
        plant.step()
        for i in range(n):
            plant.odometry(i)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # CPU time as well: on a shared machine it says what a quiet one would do.
    return {"robots": n, "sim_s": plant.time, "steps": plant.steps, "wall_s": wall, "cpu_s": cpu,
            "rtf": plant.time / wall, "rtf_cpu": plant.time / cpu}  # fmt: skip


def bench(robots: list[int], seconds: float, repeat: int = 3, as_json: bool = False) -> list[dict]:
    rows = []
    for n in robots:
        runs = [run_once(n, seconds) for _ in range(repeat)]
        rtfs = sorted(r["rtf"] for r in runs)
        rows.append({
            "robots": n, "sim_s": runs[0]["sim_s"], "runs": repeat,
            "rtf_median": statistics.median(rtfs), "rtf_min": rtfs[0], "rtf_max": rtfs[-1],
            "rtf_cpu_median": statistics.median(r["rtf_cpu"] for r in runs),
            "step_ms_median": 1e3 * statistics.median(r["wall_s"] / r["steps"] for r in runs),
        })  # fmt: skip
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{'robots':>6} {'sim s':>6} {'runs':>4} {'RTF median':>10} {'min':>7} {'max':>7} {'RTF (CPU)':>9} {'ms/step':>8}")
        for r in rows:
            print(f"{r['robots']:>6} {r['sim_s']:>6.0f} {r['runs']:>4} {r['rtf_median']:>10.1f} {r['rtf_min']:>7.1f} "
                  f"{r['rtf_max']:>7.1f} {r['rtf_cpu_median']:>9.1f} {r['step_ms_median']:>8.2f}")  # fmt: skip
    return rows
