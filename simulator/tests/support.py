"""Shared test helpers: makes src/ importable without installing, and finds proto/."""

import logging
import sys
from pathlib import Path

SIM = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(SIM / "src"))

from grip_sim.proto import Proto  # noqa: E402
from grip_sim.scenario import Region, RobotSpec, Scenario, parse_scenario  # noqa: E402

logging.disable(logging.WARNING)  # rejections and collisions are logged; tests assert on them instead

PROTO = Proto(SIM.parent / "proto")
SCENARIOS = SIM / "scenarios"


def flat(mu: float, robots=("r",), obstacles=(), terrain="ground") -> Scenario:
    """Uniform ground, robots at the origin (spread along y)."""
    return Scenario(
        "flat",
        Region(terrain, mu),
        obstacles=list(obstacles),
        robots=[RobotSpec(n, (0.0, 3.0 * i, 0.0), []) for i, n in enumerate(robots)],
    )


def parse(doc: dict, source: str = "test.json") -> Scenario:
    return parse_scenario(doc, PROTO, source)
