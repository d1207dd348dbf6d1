"""The MuJoCo world generated from a scenario: one ground plane, fixed
cylinder obstacles, N Jackal-sized skid-steer robots, and the terrain map
that says which friction each wheel sees."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from grip_sim.scenario import Region, Scenario

WHEELS = ("fl", "fr", "rl", "rr")  # left = +y in the body frame
LEFT = (True, False, True, False)


@dataclass(frozen=True)
class RobotGeometry:
    """Clearpath Jackal-sized skid steer."""

    wheel_radius: float = 0.098
    track: float = 0.376  # left-right wheel distance
    wheelbase: float = 0.26
    chassis_mass: float = 16.0
    wheel_mass: float = 0.5
    chassis_half: tuple[float, float, float] = (0.25, 0.14, 0.06)
    wheel_half_width: float = 0.04
    # Wheel velocity servos: torque = kv * (target - speed), clipped to
    # max_torque (above the ~3.9 N m of traction at mu 0.9), so wheels can
    # slip. A stiff kv tracks the mix like a PID-controlled motor; kv = 8
    # lost a third of small yaw commands to servo error on pavement.
    kv: float = 100.0
    max_torque: float = 8.0
    armature: float = 0.01  # reflected motor/gearbox inertia; keeps the servo stiff but stable


class TerrainMap:
    """Last listed region containing a point wins, else the ground. Holds its
    own copies of the regions, so a friction change (which applies to every
    region of that terrain) leaves the scenario as loaded."""

    def __init__(self, scenario: Scenario):
        self.ground = replace(scenario.ground)
        self._regions = [replace(r) for r in reversed(scenario.regions)]  # last listed first

    def region_at(self, x: float, y: float) -> Region:
        for r in self._regions:
            if r.contains(x, y):
                return r
        return self.ground

    def at(self, x: float, y: float) -> tuple[str, float]:
        r = self.region_at(x, y)
        return r.terrain, r.friction

    def change(self, terrain: str, friction: float) -> None:
        for r in (self.ground, *self._regions):
            if r.terrain == terrain:
                r.friction = friction


def _robot_xml(name: str, start: tuple[float, float, float], g: RobotGeometry, payload: float = 0.0) -> str:
    x, y, yaw = start
    hx, hy, hz = g.chassis_half
    # Chassis origin at axle height; wheels start touching the plane.
    quat = f"{math.cos(yaw / 2):.9f} 0 0 {math.sin(yaw / 2):.9f}"
    wheels = []
    for w, left in zip(WHEELS, LEFT):
        wx = g.wheelbase / 2 if w[0] == "f" else -g.wheelbase / 2
        wy = g.track / 2 if left else -g.track / 2
        # An ellipsoid with a circular x-z section rolls like a disc but has a
        # single plane contact (a cylinder's rim gives two that fight).
        # priority=1: the wheel's friction (the terrain map) decides the
        # contact; solimp starting at 0 stops the hop of sliding wheels.
        wheels.append(
            f'<body name="{name}/{w}" pos="{wx} {wy} 0">'
            f'<joint name="{name}/{w}" type="hinge" axis="0 1 0" armature="{g.armature}"/>'
            f'<geom name="{name}/{w}" type="ellipsoid" size="{g.wheel_radius} {g.wheel_half_width} {g.wheel_radius}" '
            f'mass="{g.wheel_mass}" priority="1" condim="3" solimp="0 0.95 0.002" friction="1 0.005 0.0001" '
            f'rgba="0.1 0.1 0.1 1"/></body>'
        )
    return (
        f'<body name="{name}/chassis" pos="{x} {y} {g.wheel_radius + 0.001}" quat="{quat}">'
        f'<freejoint name="{name}/root"/>'
        f'<geom name="{name}/chassis" type="box" size="{hx} {hy} {hz}" pos="0 0 {hz * 0.66:.4f}" '
        f'mass="{g.chassis_mass + payload}" rgba="0.9 0.7 0.1 1"/>' + "".join(wheels) + "</body>"
    )


def build_mjcf(scenario: Scenario, geometry: RobotGeometry = RobotGeometry(), timestep: float = 0.002) -> str:
    obstacles = "".join(
        f'<geom name="obstacle/{i}" type="cylinder" size="{o.radius} 0.5" pos="{o.center[0]} {o.center[1]} 0.5" '
        f'rgba="0.6 0.2 0.2 1"/>'
        for i, o in enumerate(scenario.obstacles)
    )
    robots = "".join(_robot_xml(r.name, r.start, geometry, r.payload) for r in scenario.robots)
    actuators = "".join(
        f'<velocity name="{r.name}/{w}" joint="{r.name}/{w}" kv="{geometry.kv}" '
        f'forcelimited="true" forcerange="{-geometry.max_torque} {geometry.max_torque}"/>'
        for r in scenario.robots
        for w in WHEELS
    )
    # Elliptic cones + impratio 10: slip is resolved without the pyramid's
    # anisotropy and friction is stiffer than the normal; implicitfast
    # integrates the servos' damping implicitly (kv is stiff at 2 ms).
    return (
        f'<mujoco model="{scenario.name}">'
        f'<option timestep="{timestep}" cone="elliptic" impratio="10" integrator="implicitfast"/>'
        f'<worldbody><geom name="ground" type="plane" size="0 0 1" friction="1 0.005 0.0001" rgba="0.5 0.5 0.5 1"/>'
        f"{obstacles}{robots}</worldbody><actuator>{actuators}</actuator></mujoco>"
    )


class World:
    """The compiled model and its lookup tables."""

    def __init__(self, scenario: Scenario, geometry: RobotGeometry = RobotGeometry(), timestep: float = 0.002):
        self.scenario = scenario
        self.geometry = geometry
        self.terrain = TerrainMap(scenario)
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(scenario, geometry, timestep))
        self.data = mujoco.MjData(self.model)
        m = self.model
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        self.obstacle_geoms = np.array([gid(f"obstacle/{i}") for i in range(len(scenario.obstacles))], dtype=int)
        # geom id -> obstacle index / robot index (-1: neither)
        self.geom_obstacle = np.full(m.ngeom, -1, dtype=int)
        self.geom_obstacle[self.obstacle_geoms] = np.arange(len(self.obstacle_geoms))
        self.geom_robot = np.full(m.ngeom, -1, dtype=int)
        self.chassis_body: list[int] = []
        self.wheel_geoms: list[np.ndarray] = []
        self.qpos_adr: list[int] = []
        self.qvel_adr: list[int] = []
        self.ctrl_adr: list[np.ndarray] = []
        for i, r in enumerate(scenario.robots):
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{r.name}/chassis")
            self.chassis_body.append(body)
            self.geom_robot[m.body_rootid[m.geom_bodyid] == body] = i
            self.wheel_geoms.append(np.array([gid(f"{r.name}/{w}") for w in WHEELS], dtype=int))
            jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{r.name}/root")
            self.qpos_adr.append(int(m.jnt_qposadr[jnt]))
            self.qvel_adr.append(int(m.jnt_dofadr[jnt]))
            self.ctrl_adr.append(
                np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{r.name}/{w}") for w in WHEELS], dtype=int)
            )
        mujoco.mj_forward(m, self.data)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def update_wheel_friction(self) -> None:
        """Each wheel takes the friction of the terrain under its centre; the
        write is seen by the next mj_step."""
        xpos = self.data.geom_xpos
        fr = self.model.geom_friction
        for wheels in self.wheel_geoms:
            for g in wheels:
                fr[g, 0] = self.terrain.at(xpos[g, 0], xpos[g, 1])[1]
