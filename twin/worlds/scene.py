"""A :class:`~twin.worlds.World` in the MuJoCo scene: static geoms and mocap bodies for what moves.

:func:`add_world_to_spec` adds to an ``mujoco.MjSpec`` (before compiling): walls and static obstacles as
world geoms, each moving obstacle and each other robot as a mocap body carrying one geom. Mocap bodies
are kinematic: :func:`update_world` sets their poses at time ``t`` (call it before each physics step);
they push the robot as an infinitely heavy body would. The other robots are cylinders of the robot's
size driven by their reference, not second physical Robotinos; one with a ``marker`` carries it on its
back (`twin.estimation.markers.robot_marker_offset`). The world's markers are textured plates that only the
camera
sees (`twin.estimation.markers.add_marker_geoms`, geoms ``world_marker{id}``).

All geoms collide with the robot (contype = conaffinity = 1, like the floor) and are visible to rays
(``mj_ray`` skips fully transparent geoms). Names: ``world_wall{i}``, ``world_obstacle{i}``,
``world_moving{i}`` (body and geom), ``world_robot{i}`` (body and geom).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.worlds.world import Box, Cylinder, Shape, World

WALL_RGBA = (0.75, 0.75, 0.72, 1.0)
OBSTACLE_RGBA = (0.8, 0.4, 0.2, 1.0)
MOVING_RGBA = (0.9, 0.75, 0.1, 1.0)
ROBOT_RGBA = (0.2, 0.45, 0.8, 1.0)


@dataclass(frozen=True)
class WorldNames:
    """Names of what :func:`add_world_to_spec` added: static geoms and the mocap bodies, in world order."""

    walls: tuple[str, ...]
    obstacles: tuple[str, ...]
    moving: tuple[str, ...]
    robots: tuple[str, ...]

    @property
    def geoms(self) -> tuple[str, ...]:
        """Every added geom (a mocap body's geom has the body's name)."""
        return self.walls + self.obstacles + self.moving + self.robots


def _quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def _shape_geom(shape: Shape) -> dict:
    if isinstance(shape, Box):
        return {"type": mujoco.mjtGeom.mjGEOM_BOX,
                "size": [shape.half_size[0], shape.half_size[1], 0.5 * shape.height]}
    if isinstance(shape, Cylinder):
        return {"type": mujoco.mjtGeom.mjGEOM_CYLINDER, "size": [shape.radius, 0.5 * shape.height, 0.0]}
    raise TypeError(f"unknown shape {shape!r}")


def add_world_to_spec(spec: mujoco.MjSpec, world: World) -> WorldNames:
    """Add ``world``'s walls, obstacles, moving obstacles and other robots to ``spec``; their names."""
    wb = spec.worldbody
    collide = {"contype": 1, "conaffinity": 1}
    walls = []
    for i, w in enumerate(world.walls):
        (x0, y0), (x1, y1) = w.start, w.end
        name = f"world_wall{i}"
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.5 * math.hypot(x1 - x0, y1 - y0), 0.5 * w.thickness, 0.5 * w.height],
                    pos=[0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * w.height],
                    quat=_quat(math.atan2(y1 - y0, x1 - x0)), rgba=list(WALL_RGBA), **collide)
        walls.append(name)
    obstacles = []
    for i, ob in enumerate(world.obstacles):
        name = f"world_obstacle{i}"
        yaw = ob.yaw if isinstance(ob, Box) else 0.0
        wb.add_geom(name=name, pos=[ob.center[0], ob.center[1], 0.5 * ob.height], quat=_quat(yaw),
                    rgba=list(OBSTACLE_RGBA), **_shape_geom(ob), **collide)
        obstacles.append(name)
    moving = []
    for i, m in enumerate(world.moving):
        name = f"world_moving{i}"
        x, y = m.position(0.0)
        body = wb.add_body(name=name, mocap=True, pos=[x, y, 0.5 * m.shape.height],
                           quat=_quat(m.shape.yaw if isinstance(m.shape, Box) else 0.0))
        body.add_geom(name=name, rgba=list(MOVING_RGBA), **_shape_geom(m.shape), **collide)
        moving.append(name)
    robots = []
    for i, r in enumerate(world.robots):
        name = f"world_robot{i}"
        x, y, th = r.pose(0.0)
        body = wb.add_body(name=name, mocap=True, pos=[x, y, 0.5 * r.height], quat=_quat(th))
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r.radius, 0.5 * r.height, 0.0],
                      rgba=list(ROBOT_RGBA), **collide)
        if r.marker is not None:
            from twin.estimation.markers import plate_geom, plate_pose, robot_marker_offset
            from twin.params import MARKERS

            ox, oy, oz = robot_marker_offset(r.radius)
            pos, quat = plate_pose((ox, oy, oz - 0.5 * r.height), math.pi)  # in the body, centred at h/2
            body.add_geom(name=f"{name}_marker{r.marker}", pos=pos, quat=quat,
                          **plate_geom(spec, r.marker, MARKERS.robot_marker_size))
        robots.append(name)
    if world.markers:
        from twin.estimation.markers import add_marker_geoms

        add_marker_geoms(spec, world)
    return WorldNames(tuple(walls), tuple(obstacles), tuple(moving), tuple(robots))


def robot_contacts(model: mujoco.MjModel, data: mujoco.MjData, names: WorldNames,
                   body: str = "base") -> list[tuple[str, float]]:
    """Contacts of the robot (``body`` and its descendants) with the world's geoms: (geom name, dist [m]).

    For ``summary.json``'s ``collisions``: count the steps (or the onsets) where this is not empty.
    """
    root = model.body(body).id
    ids = {int(model.geom(n).id): n for n in names.geoms}
    out = []
    for c in data.contact[: data.ncon]:
        for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if mine in ids and model.body_rootid[model.geom_bodyid[other]] == root:
                out.append((ids[mine], float(c.dist)))
    return out


class WorldDriver:
    """Moves a compiled model's mocap bodies along the world's paths: ``update(data, t)`` each step."""

    def __init__(self, model: mujoco.MjModel, world: World, names: WorldNames) -> None:
        self.world = world
        self._moving = [int(model.body(n).mocapid[0]) for n in names.moving]
        self._robots = [int(model.body(n).mocapid[0]) for n in names.robots]
        self._refs = [r.reference() for r in world.robots]

    def update(self, data: mujoco.MjData, t: float) -> None:
        """Set the mocap poses for time ``t`` [s]."""
        for mid, m in zip(self._moving, self.world.moving, strict=True):
            data.mocap_pos[mid, :2] = m.position(t)
        for mid, ref, r in zip(self._robots, self._refs, self.world.robots, strict=True):
            x, y, th = ref.sample(t)[0]
            data.mocap_pos[mid] = [x, y, 0.5 * r.height]
            data.mocap_quat[mid] = _quat(float(th))

    def poses(self, t: float) -> np.ndarray:
        """(x, y) [m] of every moving obstacle then every other robot at time ``t``, (M, 2)."""
        pts = [m.position(t) for m in self.world.moving] + [ref.sample(t)[0, :2] for ref in self._refs]
        return np.array(pts).reshape(-1, 2)
