"""One skid-steer robot in the world: the command path to the wheels
(acceleration limits, skid-steer mixing) and its odometry."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grip_sim.world import LEFT, World


@dataclass
class Odom:
    x: float
    y: float
    yaw: float
    vx: float  # body frame
    vy: float
    wz: float
    z: float  # chassis height (for the no-hop check)


def _approach(current: float, target: float, step: float) -> float:
    return current + max(-step, min(step, target - current))


class Robot:
    def __init__(self, world: World, index: int, accel_linear: float = 3.0, accel_angular: float = 6.0):
        self.world = world
        self.index = index
        self.name = world.scenario.robots[index].name
        self.accel_linear, self.accel_angular = accel_linear, accel_angular
        self.applied = (0.0, 0.0)  # what the wheels get for the current control period
        self._qpos = world.qpos_adr[index]
        self._qvel = world.qvel_adr[index]
        self._ctrl = world.ctrl_adr[index]
        g = world.geometry
        self._half_track, self._r = g.track / 2, g.wheel_radius
        self._left = np.array(LEFT)

    def apply(self, target: tuple[float, float], dt: float) -> tuple[float, float]:
        """Moves the applied command toward `target` within the acceleration
        limits for one period of `dt`, sets the wheel servos, returns it."""
        v = _approach(self.applied[0], target[0], self.accel_linear * dt)
        w = _approach(self.applied[1], target[1], self.accel_angular * dt)
        self.applied = (v, w)
        left = (v - w * self._half_track) / self._r
        right = (v + w * self._half_track) / self._r
        self.world.data.ctrl[self._ctrl] = np.where(self._left, left, right)
        return self.applied

    def odometry(self) -> Odom:
        """Chassis pose in the world, velocity in the body frame, from qpos/qvel
        (current after mj_step, unlike the derived quantities)."""
        d = self.world.data
        x, y, z, qw, qx, qy, qz = d.qpos[self._qpos : self._qpos + 7]
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        # Free joint: linear velocity in the world frame, angular in the body frame.
        v_world = d.qvel[self._qvel : self._qvel + 3]
        wz = float(d.qvel[self._qvel + 5])
        rot = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        vb = rot.T @ v_world
        return Odom(float(x), float(y), yaw, float(vb[0]), float(vb[1]), wz, float(z))

    def speed(self) -> float:
        v = self.world.data.qvel[self._qvel : self._qvel + 2]
        return float(math.hypot(v[0], v[1]))
