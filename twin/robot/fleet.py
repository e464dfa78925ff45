"""Several Robotinos in one MuJoCo model: the robot as an instance.

`Fleet` builds one model with N robots, each the MJCF robot built from its own `twin.params.RobotParams`
and attached under its own name prefix (``MjSpec.attach(..., prefix="leader/")``), and one physics for all
of them. Each robot is a `twin.robot.sim.Twin` handle (`Twin.bound`) whose accessors read that robot's joints,
actuators, sensors and sites by the prefixed names, as dm_control's named indexers do; the one-robot twin
is the same class with the empty prefix and the model of its own (today's names, today's numbers).

A handle's `Twin.step` stages its wheel set points; when every robot has staged, the fleet steps the
physics for one control period (`Fleet.step`), so N robots driven side by side (each through its own
wheel PID, `twin.robot.plants.TwinRobot`) advance together. Robots collide with each other's chassis and
bumper
and see each other's real bodies (rollers and all) in their IR beams (the laser on the top plate,
0.31 m up, looks over another Robotino's 0.29 m).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from twin._validate import positive
from twin.errors import ConfigError
from twin.params import ROBOTINO4, RobotParams
from twin.robot.sim import (
    _STALE,
    ROBOT_XML,
    SCENE_XML,
    Twin,
    _add_floor_pairs,
    _apply_params,
    load_spec,
    parsed_scene,
)

if TYPE_CHECKING:
    from twin.worlds import World

ROBOT_BIT = 4
"""Contact bit through which one robot's chassis and bumper meet another robot's (the MJCF gives robot
geoms conaffinity 0, so alone they never touch each other)."""
BACK_MARKER_RAISE = 0.04
"""Height [m] by which a fleet robot's back marker sits above the camera's height: at a 0.8 m follow gap
a marker centred at the camera's height has its lower edge 9.4° below the follower's optical axis, where
the follower's own top plate (9.5° below) hides it as soon as the follower pitches; 4 cm up it is clear."""
MAX_ROBOTS = 16
"""Most robots in one fleet."""
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


@dataclass(frozen=True)
class Member:
    """One robot of a fleet: its ``name`` (the model's prefix ``name/``), its parameters and the id of the
    marker on its back (None: none; a plate on its base as a world robot carries one, geom
    ``name/back_marker``)."""

    name: str
    params: RobotParams = ROBOTINO4
    marker: int | None = None


def _check_members(members: Sequence[Member]) -> tuple[Member, ...]:
    members = tuple(members)
    if not 1 <= len(members) <= MAX_ROBOTS:
        raise ConfigError(f"a fleet holds 1 to {MAX_ROBOTS} robots, got {len(members)}")
    seen: set[str] = set()
    for m in members:
        if not isinstance(m.name, str) or not _NAME.match(m.name):
            raise ConfigError(
                f"robot name {m.name!r} must start with a letter and hold up to 32 letters, digits, _ or -"
            )
        if m.name in seen:
            raise ConfigError(f"robot name {m.name!r} is given twice")
        seen.add(m.name)
    steps = {m.params.timestep for m in members}
    if len(steps) > 1:
        raise ConfigError(f"the robots of one fleet share the physics timestep, got {sorted(steps)} s")
    return members


def load_fleet_spec(
    members: Sequence[Member],
    scene: str | Path = SCENE_XML,
    *,
    world: World | None = None,
    floor_friction: float | None = None,
    contact_pairs: bool = True,
) -> mujoco.MjSpec:
    """The scene with every robot of ``members`` attached under its prefix, as an editable MjSpec."""
    members = _check_members(members)
    spec = load_spec(scene, members[0].params, contact_pairs=False)
    # the scene includes one robot: take it out (its actuators and sensors first), then attach N
    for el in [*spec.actuators, *spec.sensors]:
        spec.delete(el)
    spec.delete(spec.body("base"))
    if floor_friction is not None:
        floor = spec.geom("floor")
        floor.friction = np.array([positive("floor_friction", floor_friction), *floor.friction[1:]])
    for m in members:
        child = parsed_scene(ROBOT_XML)
        _apply_params(child, m.params)
        spec.attach(child, prefix=f"{m.name}/", frame=spec.worldbody.add_frame())
    if world is not None:
        from twin.worlds.scene import add_world_to_spec

        add_world_to_spec(spec, world)
    for m in members:
        if m.marker is not None:
            from twin.estimation.markers import plate_geom, plate_pose, robot_marker_offset
            from twin.params import MARKERS

            ox, oy, oz = robot_marker_offset(m.params.body_radius, m.params)
            base_z = float(np.max(m.params.wheel_radii))  # the base body's height (`twin.robot.sim`)
            pos, quat = plate_pose((ox, oy, oz + BACK_MARKER_RAISE - base_z), math.pi)
            spec.body(f"{m.name}/base").add_geom(
                name=f"{m.name}/back_marker", pos=pos, quat=quat, density=0.0,  # no mass: same dynamics
                **plate_geom(spec, m.marker, MARKERS.robot_marker_size),
            )  # fmt: skip
        if contact_pairs:
            _add_floor_pairs(spec, m.params, prefix=f"{m.name}/")
        for g in ("chassis", "bumper"):
            geom = spec.geom(f"{m.name}/{g}")
            geom.contype |= ROBOT_BIT
            geom.conaffinity |= ROBOT_BIT
    return spec


class Fleet:
    """N robots in one model and one physics (see the module docstring).

    Args:
        members: The robots (name, parameters), at most `MAX_ROBOTS`.
        control_period: Time between wheel commands in [s]; a multiple of the physics timestep.
        scene: MJCF scene (its own robot is replaced by the fleet's).
        world: A `twin.worlds.World` in the scene (static geoms; moving obstacles as mocap bodies).
        sensor_seed: Seed of robot 0's IR and laser noise; robot i gets ``sensor_seed + i`` (None: no
            noise).
        floor_friction: The floor's sliding friction (None: the scene's).
        lazy_sensors: Compute MuJoCo's sensors only when one is read (as `twin.robot.sim.Twin`).
    """

    def __init__(
        self,
        members: Sequence[Member],
        *,
        control_period: float = 0.01,
        scene: str | Path = SCENE_XML,
        world: World | None = None,
        sensor_seed: int | None = 0,
        floor_friction: float | None = None,
        lazy_sensors: bool = True,
    ) -> None:
        self.members = _check_members(members)
        spec = load_fleet_spec(self.members, scene, world=world, floor_friction=floor_friction)
        self.model = spec.compile()
        if lazy_sensors:
            self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
        self.data = mujoco.MjData(self.model)
        self.world = world
        self.twins: tuple[Twin, ...] = ()
        self.twins = tuple(
            Twin.bound(
                self.model,
                self.data,
                f"{m.name}/",
                m.params,
                control_period=control_period,
                world=world,
                sensor_seed=None if sensor_seed is None else sensor_seed + i,
                fleet=self,
            )
            for i, m in enumerate(self.members)
        )
        self.names = tuple(m.name for m in self.members)
        self._pairs = np.triu_indices(len(self.twins), 1)  # (i, j) of every pair i < j, for separations
        self.n_substeps = self.twins[0].n_substeps
        self.control_period = self.twins[0].control_period
        self._driver = None
        if world is not None and (world.moving or world.robots):
            from twin.worlds.scene import WorldDriver

            self._driver = WorldDriver(self.model, world, self.twins[0].world_names)
            self._driver.update(self.data, 0.0)
            mujoco.mj_forward(self.model, self.data)
        self._staged: set[int] = set()
        self.physics_time = 0.0
        """Wall time [s] spent in `step` (the physics of all robots)."""

    def __getitem__(self, name: str | int) -> Twin:
        """The robot called ``name`` (or at index ``name``)."""
        if isinstance(name, int):
            return self.twins[name]
        if name not in self.names:
            raise ConfigError(f"no robot {name!r} in the fleet; robots: {', '.join(self.names)}")
        return self.twins[self.names.index(name)]

    def __len__(self) -> int:
        return len(self.twins)

    @property
    def time(self) -> float:
        """Simulated time in [s]."""
        return float(self.data.time)

    def moved(self, twin: Twin) -> None:
        """``twin`` was put somewhere else between steps (`Twin.reset`): every other robot's readings of
        this instant are taken again."""
        for t in self.twins:
            if t is not twin:
                t._stage = _STALE
                t._ir = None

    def stage(self, twin: Twin) -> None:
        """``twin`` has set its wheel set points for the next control period (`Twin.step`); the physics
        steps once every robot has."""
        self._staged.add(id(twin))
        if len(self._staged) == len(self.twins):
            self.step()

    def step(self) -> None:
        """One control period of physics for every robot, on the set points each last staged."""
        import time as _time

        t0 = _time.perf_counter()
        m, d, twins = self.model, self.data, self.twins
        q = d.qpos
        starts = [(float(q[t._qadr]), float(q[t._qadr + 1])) for t in twins]
        n = self.n_substeps
        # a ramp, a brake or a moving world needs one step at a time; the rest in one C call
        while n and (self._driver is not None or any(t._busy() for t in twins)):
            for t in twins:
                t._before_substep()
            if self._driver is not None:
                self._driver.update(d, d.time)
            mujoco.mj_step(m, d)
            n -= 1
        if n:
            for t in twins:
                t._set_command(t._target)
            mujoco.mj_step(m, d, nstep=n)
        for t, (x0, y0) in zip(twins, starts, strict=True):
            t._after_physics(x0, y0)
        self._staged.clear()
        self.physics_time += _time.perf_counter() - t0

    def separations(self) -> np.ndarray:
        """Centre distances [m] of every pair of robots (i < j), in ``itertools.combinations`` order."""
        p = np.array([t.pose().as_array()[:2] for t in self.twins])
        i, j = self._pairs
        return np.hypot(*(p[i] - p[j]).T)

    def robot_contacts(self) -> int:
        """Contacts between two robots' bodies now."""
        g = self.data.contact.geom[: self.data.ncon]
        if not len(g):
            return 0
        root = self.model.body_rootid[self.model.geom_bodyid[g]]
        return int(np.sum((root[:, 0] != root[:, 1]) & (root[:, 0] != 0) & (root[:, 1] != 0)))
