"""`grip-sim collect`: one MCAP per terrain, laid out like the Rust datasets
(profile "grip", zstd chunks, JSON channels with the proto schemas), from a
robot on uniform ground driven by a seeded exciting command sequence."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from grip_sim import __version__, messages
from grip_sim.excite import excite
from grip_sim.plant import Plant
from grip_sim.proto import Proto
from grip_sim.scenario import Region, RobotSpec, Scenario

log = logging.getLogger("grip_sim.collect")

# ~0.06..1.0 so a function encoder sees the whole range, not three points.
DEFAULT_TERRAINS = {
    "black-ice": 0.06, "ice": 0.08, "snow": 0.18, "mud": 0.3,
    "turf": 0.45, "gravel": 0.6, "pavement": 0.9, "rubber": 1.0,
}  # fmt: skip
ROBOT = "sim"
CHANNELS = (("/odom", "Odometry"), ("/cmd_applied", "Twist"), ("/terrain", "TerrainLabel"))


def parse_terrains(items: list[str] | None, proto: Proto) -> dict[str, float]:
    if not items:
        return dict(DEFAULT_TERRAINS)
    out: dict[str, float] = {}
    for item in items:
        name, sep, mu = item.partition("=")
        if not sep:
            raise ValueError(f"--terrain {item!r}: expected NAME=MU")
        why = proto.name_error(name)
        if why:
            raise ValueError(f"--terrain {item!r}: name {why}")
        try:
            f = float(mu)
        except ValueError:
            raise ValueError(f"--terrain {item!r}: {mu!r} is not a number") from None
        if not 0.0 < f <= 2.0:
            raise ValueError(f"--terrain {item!r}: friction {mu} is outside (0, 2]")
        out[name] = f
    return out


def _nanos(stamp: float) -> int:
    return int(round(max(stamp, 0.0) * 1e9))


def collect_one(proto: Proto, out_dir: Path, terrain: str, mu: float, seconds: float, rate: float, seed: int) -> Path:
    scenario = Scenario(terrain, Region(terrain, mu), robots=[RobotSpec(ROBOT, (0.0, 0.0, 0.0), [])])
    plant = Plant(scenario, rate=rate)
    targets = excite(seconds, rate, seed)
    final = out_dir / f"sim-{terrain}.mcap"
    part = out_dir / f".sim-{terrain}.mcap.part"
    v = proto.schema_version
    try:
        with open(part, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="grip", library=f"grip-sim {__version__}")
            ch = {}
            for topic, message in CHANNELS:
                sid = w.register_schema(f"grip.{message}", "jsonschema", proto.schema_text(message).encode())
                ch[topic] = (w.register_channel(topic, "json", sid), message)
            seq = 0

            def put(topic: str, stamp: float, msg: dict) -> None:
                nonlocal seq
                seq += 1
                cid, message = ch[topic]
                t = _nanos(stamp)
                w.add_message(cid, log_time=t, data=proto.encode(message, msg), publish_time=t, sequence=seq)

            label = None
            for k, target in enumerate(targets):
                t = plant.time
                plant.begin_tick()
                o = plant.odometry(0)
                here = plant.world.terrain.at(o.x, o.y)[0]
                if here != label:
                    label = here
                    put("/terrain", t, messages.terrain_label(v, ROBOT, t, here))
                lin, ang = plant.apply(0, (float(target[0]), float(target[1])))
                put("/cmd_applied", t, messages.twist(v, ROBOT, t, lin, ang))
                put("/odom", t, messages.odometry(v, ROBOT, k + 1, t, o, here))
                plant.step()
            w.add_metadata(
                "grip.recording",
                {"source": "grip-sim collect", "terrain": terrain, "friction": repr(mu), "seed": str(seed), "rate": repr(rate)},
            )
            w.finish()
        os.replace(part, final)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return final


def collect(proto: Proto, out_dir: str | os.PathLike, terrains: dict[str, float], seconds: float, rate: float, seed: int,
            progress=print) -> list[Path]:  # fmt: skip
    if not (seconds > 0 and seconds < 1e7):
        raise ValueError(f"--seconds {seconds} must be > 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for terrain, mu in terrains.items():
        t0 = time.perf_counter()
        p = collect_one(proto, out, terrain, mu, seconds, rate, seed)
        wall = time.perf_counter() - t0
        progress(f"collect {terrain} (mu {mu:g}): {seconds:g} sim s in {wall:.1f} s (RTF {seconds / wall:.1f}) -> {p}")
        paths.append(p)
    return paths
