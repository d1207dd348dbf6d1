"""Builders of the plant's outgoing messages (validated by proto.encode)."""

from __future__ import annotations

from grip_sim.robot import Odom


def odometry(version: int, robot: str, seq: int, stamp: float, o: Odom, terrain: str | None) -> dict:
    return {
        "schema_version": version,
        "robot": robot,
        "seq": seq,
        "stamp": stamp,
        "pose": {"x": o.x, "y": o.y, "yaw": o.yaw},
        "twist": {"vx": o.vx, "vy": o.vy, "wz": o.wz},
        "terrain": terrain,
    }


def twist(version: int, robot: str, stamp: float, linear: float, angular: float) -> dict:
    return {"schema_version": version, "robot": robot, "stamp": stamp, "linear": linear, "angular": angular}


def terrain_label(version: int, robot: str, stamp: float, terrain: str) -> dict:
    return {"schema_version": version, "robot": robot, "stamp": stamp, "terrain": terrain}


def collision(version: int, robot: str, stamp: float, obstacle: int, position: tuple[float, float], speed: float) -> dict:
    return {
        "schema_version": version,
        "robot": robot,
        "stamp": stamp,
        "obstacle": obstacle,
        "position": [position[0], position[1]],
        "speed": speed,
    }
