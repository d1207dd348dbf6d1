"""Scenario files (the Rust side parses the same JSON): terrain regions,
obstacles, robots, scheduled friction changes. Errors name the file and the
field path, and unknown fields are errors, as with serde's deny_unknown_fields.
A scenario this parser accepts must also satisfy proto/scenario.schema.json,
the schema generated from grip_world::Scenario, so the two sides cannot drift
apart unnoticed."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from grip_sim.proto import DecodeError, loads_strict

if TYPE_CHECKING:
    from grip_sim.proto import Proto

NameCheck = Callable[[Any], "str | None"]

MAX_PAYLOAD = 50.0  # kg; as grip_world::scenario::MAX_PAYLOAD


class ScenarioError(Exception):
    pass


class _Bad(Exception):
    def __init__(self, where: str, why: str):
        self.where, self.why = where, why


@dataclass
class Region:
    terrain: str
    friction: float
    rect: tuple[float, float, float, float] | None = None  # min x, min y, max x, max y
    polygon: list[tuple[float, float]] | None = None

    def contains(self, x: float, y: float) -> bool:
        if self.rect is not None:
            x0, y0, x1, y1 = self.rect
            return x0 <= x <= x1 and y0 <= y <= y1
        if self.polygon is not None:
            return point_in_polygon(x, y, self.polygon)
        return True  # the ground: everywhere


@dataclass
class Obstacle:
    center: tuple[float, float]
    radius: float


@dataclass
class RobotSpec:
    name: str
    start: tuple[float, float, float]
    waypoints: list[tuple[float, float]]
    start_delay: float = 0.0
    payload: float = 0.0  # kg on the chassis: a robot unlike the others


@dataclass
class FrictionChange:
    at: float
    terrain: str
    friction: float


@dataclass
class Scenario:
    name: str
    ground: Region
    regions: list[Region] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    robots: list[RobotSpec] = field(default_factory=list)
    friction_changes: list[FrictionChange] = field(default_factory=list)
    source: str = "<memory>"

    def terrains(self) -> list[str]:
        seen: list[str] = []
        for r in (self.ground, *self.regions):
            if r.terrain not in seen:
                seen.append(r.terrain)
        return seen

    def summary(self) -> str:
        polys = sum(1 for r in self.regions if r.polygon is not None)
        return (
            f"{self.name}: {len(self.robots)} robot(s) ({', '.join(r.name for r in self.robots)}), "
            f"terrains {', '.join(self.terrains())}, {len(self.regions)} region(s) ({polys} polygon), "
            f"{len(self.obstacles)} obstacle(s), {len(self.friction_changes)} friction change(s)"
        )


# -- geometry -------------------------------------------------------------


def point_in_polygon(x: float, y: float, poly: list[tuple[float, float]]) -> bool:
    """Even-odd ray casting."""
    inside = False
    n = len(poly)
    j = n - 1
    for i in range(n):
        xi, yi = poly[i]
        xj, yj = poly[j]
        if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a, b, p) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _segments_touch(a, b, c, d) -> bool:
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if ((o1 > 0) != (o2 > 0)) and ((o3 > 0) != (o4 > 0)) and o1 and o2 and o3 and o4:
        return True
    return (
        (o1 == 0 and _on_segment(a, b, c))
        or (o2 == 0 and _on_segment(a, b, d))
        or (o3 == 0 and _on_segment(c, d, a))
        or (o4 == 0 and _on_segment(c, d, b))
    )


def polygon_problem(poly: list[tuple[float, float]]) -> str | None:
    """Why `poly` is not a simple polygon, or None."""
    n = len(poly)
    area = sum(poly[i][0] * poly[(i + 1) % n][1] - poly[(i + 1) % n][0] * poly[i][1] for i in range(n)) / 2
    if abs(area) < 1e-12:
        return "has zero area"
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if a == b:
            return f"vertices {i} and {(i + 1) % n} coincide"
        for j in range(i + 1, n):
            c, d = poly[j], poly[(j + 1) % n]
            if j == i + 1 or (i == 0 and j == n - 1):
                # Neighbours share a vertex; they may only fold back onto each other.
                shared, p, q = (b, a, d) if j == i + 1 else (a, b, c)
                if _orient(shared, p, q) == 0 and (
                    (p[0] - shared[0]) * (q[0] - shared[0]) + (p[1] - shared[1]) * (q[1] - shared[1]) > 0
                ):
                    return f"edges {i} and {j} overlap"
                continue
            if _segments_touch(a, b, c, d):
                return f"edges {i} and {j} cross (not a simple polygon)"
    return None


# -- parsing --------------------------------------------------------------


def _fmt(v: Any) -> str:
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def _obj(v: Any, where: str, required: set[str], optional: set[str]) -> dict:
    if not isinstance(v, dict):
        raise _Bad(where, f"expected an object, got {_fmt(v)}")
    for k in v:
        if k not in required and k not in optional:
            known = ", ".join(sorted(required | optional))
            raise _Bad(_join(where, k), f"unknown field (expected one of: {known})")
    for k in sorted(required):
        if k not in v:
            raise _Bad(_join(where, k), "missing field")
    return v


def _join(where: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else key


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Bad(where, f"expected a number, got {_fmt(v)}")
    if not math.isfinite(v):
        raise _Bad(where, f"{_fmt(v)} is not finite")
    return float(v)


def _nums(v: Any, where: str, n: int) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise _Bad(where, f"expected {n} numbers, got {_fmt(v)}")
    return tuple(_num(x, _join(where, i)) for i, x in enumerate(v))


def _list(v: Any, where: str) -> list:
    if not isinstance(v, list):
        raise _Bad(where, f"expected a list, got {_fmt(v)}")
    return v


def _name(v: Any, where: str, check: NameCheck) -> str:
    why = check(v)
    if why:
        raise _Bad(where, why)
    return v


def _friction(v: Any, where: str) -> float:
    mu = _num(v, where)
    if not 0.0 < mu <= 2.0:
        raise _Bad(where, f"{_fmt(v)} is outside (0, 2]")
    return mu


def _region(v: Any, where: str, check: NameCheck, ground: bool) -> Region:
    r = _obj(v, where, {"terrain", "friction"}, {"min", "max", "polygon"})
    terrain = _name(r["terrain"], _join(where, "terrain"), check)
    mu = _friction(r["friction"], _join(where, "friction"))
    has_rect = "min" in r or "max" in r
    if has_rect:
        for k in ("min", "max"):
            if k not in r:
                raise _Bad(_join(where, k), "missing field (min and max come together)")
        lo, hi = _nums(r["min"], _join(where, "min"), 2), _nums(r["max"], _join(where, "max"), 2)
        for i, axis in enumerate("xy"):
            if lo[i] > hi[i]:
                raise _Bad(_join(where, "max"), f"{axis} {hi[i]:g} is below min {lo[i]:g}")
    if "polygon" in r:
        if has_rect:
            raise _Bad(_join(where, "polygon"), "a region has either min+max or polygon, not both")
        pts = _list(r["polygon"], _join(where, "polygon"))
        if len(pts) < 3:
            raise _Bad(_join(where, "polygon"), f"expected at least 3 vertices, got {len(pts)}")
        poly = [_nums(p, _join(_join(where, "polygon"), i), 2) for i, p in enumerate(pts)]
        why = polygon_problem(poly)
        if why:
            raise _Bad(_join(where, "polygon"), why)
        shape = {"polygon": poly}
    elif has_rect:
        shape = {"rect": (lo[0], lo[1], hi[0], hi[1])}
    elif not ground:
        raise _Bad(where, "a region needs min+max or polygon")
    # The ground is everywhere no region is; a shape on it is checked, not used.
    return Region(terrain, mu) if ground else Region(terrain, mu, **shape)


def _robot(v: Any, where: str, check: NameCheck) -> RobotSpec:
    r = _obj(v, where, {"name", "start", "waypoints"}, {"start_delay", "payload"})
    name = _name(r["name"], _join(where, "name"), check)
    start = _nums(r["start"], _join(where, "start"), 3)
    wps = [_nums(p, _join(_join(where, "waypoints"), i), 2) for i, p in enumerate(_list(r["waypoints"], _join(where, "waypoints")))]
    delay = _num(r.get("start_delay", 0.0), _join(where, "start_delay"))
    if delay < 0:
        raise _Bad(_join(where, "start_delay"), f"{_fmt(delay)} is negative")
    payload = _num(r.get("payload", 0.0), _join(where, "payload"))
    if not 0.0 <= payload <= MAX_PAYLOAD:
        raise _Bad(_join(where, "payload"), f"{payload:g} kg is outside [0, {MAX_PAYLOAD:g}]")
    return RobotSpec(name, start, wps, delay, payload)


def parse_scenario(doc: Any, proto: Proto, source: str = "<memory>") -> Scenario:
    """A validated Scenario from decoded JSON; ScenarioError names `source` and the field."""
    check = proto.name_error
    try:
        top = _obj(doc, "", {"name", "ground", "robots"}, {"regions", "obstacles", "friction_changes"})
        name = _name(top["name"], "name", check)
        ground = _region(top["ground"], "ground", check, ground=True)
        regions = [_region(r, f"regions[{i}]", check, False) for i, r in enumerate(_list(top.get("regions", []), "regions"))]
        obstacles = []
        for i, o in enumerate(_list(top.get("obstacles", []), "obstacles")):
            w = f"obstacles[{i}]"
            o = _obj(o, w, {"center", "radius"}, set())
            center = _nums(o["center"], f"{w}.center", 2)
            radius = _num(o["radius"], f"{w}.radius")
            if radius <= 0:
                raise _Bad(f"{w}.radius", f"{_fmt(o['radius'])} must be > 0")
            obstacles.append(Obstacle(center, radius))
        robots_doc = _list(top["robots"], "robots")
        if not robots_doc:
            raise _Bad("robots", "expected at least one robot")
        robots = []
        for i, r in enumerate(robots_doc):
            spec = _robot(r, f"robots[{i}]", check)
            if any(o.name == spec.name for o in robots):
                raise _Bad(f"robots[{i}].name", f"{_fmt(spec.name)} is listed twice")
            robots.append(spec)
        known = {r.terrain for r in (ground, *regions)}
        changes = []
        for i, c in enumerate(_list(top.get("friction_changes", []), "friction_changes")):
            w = f"friction_changes[{i}]"
            c = _obj(c, w, {"at", "terrain", "friction"}, set())
            at = _num(c["at"], f"{w}.at")
            if at < 0:
                raise _Bad(f"{w}.at", f"{_fmt(c['at'])} is negative")
            terrain = _name(c["terrain"], f"{w}.terrain", check)
            if terrain not in known:
                raise _Bad(f"{w}.terrain", f"{_fmt(terrain)} is not a terrain of this scenario ({', '.join(sorted(known))})")
            changes.append(FrictionChange(at, terrain, _friction(c["friction"], f"{w}.friction")))
        changes.sort(key=lambda c: c.at)  # stable: same-time changes keep file order
    except _Bad as e:
        raise ScenarioError(f"scenario {source}: {e.where or '(top level)'}: {e.why}") from None
    why = proto.scenario_error(doc)
    if why:
        raise ScenarioError(f"scenario {source}: {why} (by {proto.scenario_schema_path})")
    return Scenario(name, ground, regions, obstacles, robots, changes, source)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate field {k!r}")
        out[k] = v
    return out


def load_scenario(path: str | Path, proto: Proto) -> Scenario:
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"scenario {source}: {getattr(e, 'strerror', None) or e}") from None
    try:
        doc = loads_strict(text, object_pairs_hook=_no_duplicates)  # serde rejects duplicate fields too
    except DecodeError as e:
        raise ScenarioError(f"scenario {source}: {e.detail}") from None
    return parse_scenario(doc, proto, source)
