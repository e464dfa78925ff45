"""Seeded random clutter: a walled 4 m × 4 m room with random boxes and cylinders between two corners.

The start (0.4, 0.4) and goal (3.6, 3.6) [m] are kept free: no obstacle comes within the robot's radius
plus ``keep_clear`` of them. With ``ensure_path`` the planner must also connect them; the generator
redraws (up to ``attempts`` times, from the same seeded stream) and raises ConfigError when it finds none.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Point

from twin._validate import positive, positive_int
from twin.errors import ConfigError
from twin.params import ROBOTINO4
from twin.types import Pose2D
from twin.worlds.world import DEFAULT_MARGIN, Box, Cylinder, Wall, World, free_space

ROOM = 4.0


def room_walls(size: float = ROOM, thickness: float = 0.05) -> tuple[Wall, ...]:
    """Four walls just outside ``[0, size]²``, their inner faces on the square's edges."""
    h = 0.5 * thickness
    return (
        Wall((-thickness, -h), (size + thickness, -h), thickness),
        Wall((size + h, -thickness), (size + h, size + thickness), thickness),
        Wall((size + thickness, size + h), (-thickness, size + h), thickness),
        Wall((-h, size + thickness), (-h, -thickness), thickness),
    )


def clutter_world(
    seed: int = 0,
    count: int = 8,
    keep_clear: float = 0.15,
    ensure_path: bool = True,
    attempts: int = 50,
    radius: float = ROBOTINO4.body_radius,
) -> World:
    """A random world (``count`` obstacles, seeded) with a free start and goal; see the module doc."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"clutter seed must be an integer >= 0, got {seed!r}")
    count = positive_int("clutter count", count)
    keep_clear = positive("clutter keep_clear [m]", keep_clear)
    rng = np.random.default_rng(int(seed))
    start, goal = Pose2D(0.4, 0.4, 0.0), Pose2D(ROOM - 0.4, ROOM - 0.4, 0.0)
    keep = [Point(p.x, p.y).buffer(radius + keep_clear) for p in (start, goal)]
    for _ in range(positive_int("clutter attempts", attempts)):
        obstacles: list[Box | Cylinder] = []
        while len(obstacles) < count:
            c = (float(rng.uniform(0.3, ROOM - 0.3)), float(rng.uniform(0.3, ROOM - 0.3)))
            if rng.random() < 0.5:
                ob: Box | Cylinder = Box(c, (float(rng.uniform(0.1, 0.35)), float(rng.uniform(0.1, 0.35))),
                                         float(rng.uniform(-math.pi, math.pi)))
            else:
                ob = Cylinder(c, float(rng.uniform(0.05, 0.25)))
            if not any(ob.footprint().intersects(k) for k in keep):
                obstacles.append(ob)
        world = World(f"clutter-{seed}", (0.0, 0.0, ROOM, ROOM), room_walls(), tuple(obstacles),
                      start=start, goal=goal)
        if not ensure_path:
            return world
        if has_path(world, radius):
            return world
    raise ConfigError(f"clutter seed {seed}: no world with a path from start to goal in {attempts} tries")



def has_path(world: World, radius: float = ROBOTINO4.body_radius, margin: float = DEFAULT_MARGIN) -> bool:
    """True when the map planner finds a path from ``world``'s start to its goal: both keep ``radius`` +
    ``margin`` [m] clearance and lie in one connected piece of the free space (`free_space`), which is
    what `twin.planning.planner.plan` asks before its visibility graph connects them."""
    free = free_space(world, radius + margin)
    tol = free.buffer(1e-7)
    pieces = [p.buffer(1e-7) for p in getattr(free, "geoms", [free])]
    ends = [Point(world.start.x, world.start.y), Point(world.goal.x, world.goal.y)]
    if not all(tol.covers(e) for e in ends):
        return False
    return any(p.covers(ends[0]) and p.covers(ends[1]) for p in pieces)
