"""The simulated plant: robots in one world, stepped one control period at a
time, with terrain friction under each wheel, scheduled friction changes and
obstacle contact events. Clock-agnostic: the loops in clocks.py drive it."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import mujoco

from grip_sim.robot import Odom, Robot
from grip_sim.scenario import Scenario
from grip_sim.world import RobotGeometry, World

log = logging.getLogger("grip_sim.plant")

PHYSICS_DT = 0.002
CONTACT_CHECK = 0.01  # s of sim time between contact scans; MuJoCo's soft contacts last longer
ROBOT_REACH = 0.6  # m from the chassis origin that covers every robot geom, with margin
MAX_SPEED = 5.0  # m/s, generous: a robot thrown by a collision can beat the command limit
SETTLE = 0.2  # s of physics before t = 0 so the robots rest on their wheels


@dataclass
class CollisionEvent:
    robot: int
    obstacle: int
    position: tuple[float, float]
    speed: float


class Plant:
    def __init__(
        self,
        scenario: Scenario,
        rate: float = 10.0,
        accel_linear: float = 3.0,
        accel_angular: float = 6.0,
        geometry: RobotGeometry = RobotGeometry(),
    ):
        if not (math.isfinite(rate) and 0 < rate <= 1000):
            raise ValueError(f"rate {rate} must be in (0, 1000] Hz")
        self.period = 1.0 / rate
        # Whole physics steps per control period, each at most PHYSICS_DT.
        self.substeps = max(1, math.ceil(self.period / PHYSICS_DT - 1e-9))
        self.world = World(scenario, geometry, timestep=self.period / self.substeps)
        if abs(self.world.timestep - PHYSICS_DT) > 1e-12:
            log.info("physics timestep %.6f s (%d per control period)", self.world.timestep, self.substeps)
        self.robots = [Robot(self.world, i, accel_linear, accel_angular) for i in range(len(scenario.robots))]
        self.steps = 0
        self._chunk = max(1, min(self.substeps, round(CONTACT_CHECK / self.world.timestep)))
        self._changes = list(scenario.friction_changes)
        self._touching: set[tuple[int, int]] = set()  # (robot, obstacle) in contact during the last period
        self.collisions = [0] * len(self.robots)
        self._settle()

    @property
    def time(self) -> float:
        """Sim time of the current control tick (0 at the first)."""
        return self.steps * self.period

    def _settle(self) -> None:
        m, d = self.world.model, self.world.data
        self.world.update_wheel_friction()
        mujoco.mj_step(m, d, nstep=max(1, round(SETTLE / m.opt.timestep)))

    def odometry(self, i: int) -> Odom:
        return self.robots[i].odometry()

    def terrain_at_robot(self, i: int) -> tuple[str, float]:
        o = self.robots[i].odometry()
        return self.world.terrain.at(o.x, o.y)

    def begin_tick(self) -> None:
        """Friction changes due by now, then each wheel's friction from the map."""
        while self._changes and self._changes[0].at <= self.time + 1e-9:
            c = self._changes.pop(0)
            self.world.terrain.change(c.terrain, c.friction)
            log.info("t=%.2f s: %s friction -> %g", self.time, c.terrain, c.friction)
        self.world.update_wheel_friction()

    def apply(self, i: int, target: tuple[float, float]) -> tuple[float, float]:
        """Sets robot i's wheels for the coming period; returns what they get."""
        return self.robots[i].apply(target, self.period)

    def step(self) -> list[CollisionEvent]:
        """One control period of physics; returns the contacts that began."""
        m, d = self.world.model, self.world.data
        touching: dict[tuple[int, int], CollisionEvent] = {}
        if not self._near_obstacle():
            mujoco.mj_step(m, d, nstep=self.substeps)
        else:
            done = 0
            while done < self.substeps:
                n = min(self._chunk, self.substeps - done)
                speeds = [r.speed() for r in self.robots]  # before the chunk: the speed the contact began at
                mujoco.mj_step(m, d, nstep=n)
                done += n
                self._scan_contacts(touching, speeds)
        self.steps += 1
        began = [e for k, e in touching.items() if k not in self._touching]
        self._touching = set(touching)
        for e in began:
            self.collisions[e.robot] += 1
        return began

    def _near_obstacle(self) -> bool:
        """Could any robot touch any obstacle within this period? Scanning the
        contact list costs more than the physics, so skip it when not."""
        w = self.world
        if not len(w.obstacle_geoms):
            return False
        reach = ROBOT_REACH + MAX_SPEED * self.period
        for r in self.robots:
            o = r.odometry()
            for ob in w.scenario.obstacles:
                if math.hypot(o.x - ob.center[0], o.y - ob.center[1]) < ob.radius + reach:
                    return True
        return False

    def _scan_contacts(self, touching: dict[tuple[int, int], CollisionEvent], speeds: list[float]) -> None:
        d, w = self.world.data, self.world
        if not d.ncon:
            return
        geoms = d.contact.geom
        obst = w.geom_obstacle[geoms]
        hits = (obst >= 0).any(axis=1)
        if not hits.any():
            return
        robot = w.geom_robot[geoms]
        for c in hits.nonzero()[0]:
            o = int(obst[c].max())
            r = int(robot[c].max())
            if r < 0 or (r, o) in touching:
                continue
            pos = d.contact.pos[c]
            touching[(r, o)] = CollisionEvent(r, o, (float(pos[0]), float(pos[1])), speeds[r])
