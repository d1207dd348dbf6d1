"""Seeded exciting command sequences for data collection and benchmarks:
piecewise-constant random (v, w) mixed with ramps, chirps and stops, so a
learned model sees accelerations, turns and steady states."""

from __future__ import annotations

import numpy as np

V_RANGE = (-0.5, 2.0)  # m/s
W_RANGE = (-2.5, 2.5)  # rad/s


def excite(seconds: float, rate: float, seed: int = 0) -> np.ndarray:
    """(steps, 2) targets [linear, angular], one per control tick."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds * rate))
    out = np.zeros((n, 2))
    k = 0
    cur = np.zeros(2)

    def draw() -> np.ndarray:
        return np.array([rng.uniform(*V_RANGE), rng.uniform(*W_RANGE)])

    while k < n:
        kind = rng.choice(["hold", "ramp", "chirp", "stop"], p=[0.55, 0.2, 0.15, 0.1])
        if kind == "hold":
            length = rng.uniform(0.5, 3.0)
            cur = draw()
            seg = np.tile(cur, (max(1, int(length * rate)), 1))
        elif kind == "ramp":
            length = rng.uniform(1.0, 3.0)
            m = max(1, int(length * rate))
            end = draw()
            seg = cur + (end - cur) * (np.arange(1, m + 1)[:, None] / m)
            cur = end
        elif kind == "chirp":
            length = rng.uniform(3.0, 6.0)
            m = max(1, int(length * rate))
            t = np.arange(m) / rate
            f0, f1 = 0.1, 1.5  # Hz, linear sweep
            phase = 2 * np.pi * (f0 * t + (f1 - f0) * t * t / (2 * length))
            v = rng.uniform(0.0, 1.5)
            seg = np.column_stack([np.full(m, v), rng.uniform(0.5, W_RANGE[1]) * np.sin(phase)])
            cur = seg[-1].copy()
        else:
            length = rng.uniform(0.5, 2.0)
            cur = np.zeros(2)
            seg = np.zeros((max(1, int(length * rate)), 2))
        take = min(len(seg), n - k)
        out[k : k + take] = seg[:take]
        k += take
    out[:, 0] = np.clip(out[:, 0], *V_RANGE)
    out[:, 1] = np.clip(out[:, 1], *W_RANGE)
    return out
