"""Worlds as data: walls, static boxes and cylinders, moving obstacles and other robots (paper Fig. 1).

A :class:`World` is a frozen value: the room's ``bounds`` (the region the robot's *centre* may use, like the
MPC's position box), the static ``walls`` and ``obstacles``, the ``moving`` obstacles that follow a path
at a speed, other ``robots`` that follow their own reference, the fiducial ``markers`` on walls and posts
(`twin.estimation.markers`), and the task's ``start`` and ``goal``.
Worlds load from TOML (``[world]`` table, see ``twin/assets/worlds/*.toml``) or a Python dict with
:func:`world_from_dict`; :func:`load_world` also knows the built-ins ``lab``, ``box`` and ``clutter``.
Bad input raises a one-line :class:`~twin.errors.ConfigError` naming the dotted key, e.g.
``world.obstacles[2].radius must be > 0, got -0.1``.

Geometry (:meth:`World.footprints`) is in shapely 2 polygons, so the planner, the avoidance layer and the
tests share one definition. Units: [m], [rad], [m/s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.base import BaseGeometry

from twin._validate import finite_float, finite_vector, positive
from twin.errors import ConfigError
from twin.params import MARKERS, ROBOTINO4
from twin.types import Pose2D

DEFAULT_MARGIN = 0.05
"""Clearance kept beyond the body radius by the planned polyline [m] (`twin.planning.planner.plan`)."""
QUAD_SEGS = 6
"""Segments per quarter circle of the buffered footprints (`free_space`)."""


WORLDS_DIR = Path(__file__).resolve().parent.parent / "assets" / "worlds"
SHAPES = ("box", "cylinder")
BUILTIN_WORLDS = ("lab", "box", "clutter")
CIRCLE_SEGMENTS = 32
"""Sides of the polygon standing for a cylinder; it circumscribes the circle, so clearances stay true."""


@dataclass(frozen=True)
class Wall:
    """A straight wall from ``start`` to ``end`` [m] with ``thickness`` [m] centred on that line."""

    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float = 0.05
    height: float = 0.5

    def footprint(self) -> Polygon:
        return LineString([self.start, self.end]).buffer(0.5 * self.thickness, cap_style="flat")


@dataclass(frozen=True)
class Box:
    """A box: centre ``(x, y)`` [m], ``half_size`` ``(hx, hy)`` [m], ``yaw`` [rad], ``height`` [m]."""

    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw: float = 0.0
    height: float = 0.5

    def footprint(self, center: Sequence[float] | None = None, yaw: float | None = None) -> Polygon:
        cx, cy = self.center if center is None else center
        a = self.yaw if yaw is None else yaw
        hx, hy = self.half_size
        c, s = math.cos(a), math.sin(a)
        corners = [(sx * hx, sy * hy) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        return Polygon([(cx + c * x - s * y, cy + s * x + c * y) for x, y in corners])


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder: centre ``(x, y)`` [m], ``radius`` [m], ``height`` [m]."""

    center: tuple[float, float]
    radius: float
    height: float = 0.5

    def footprint(self, center: Sequence[float] | None = None, yaw: float | None = None) -> Polygon:
        cx, cy = self.center if center is None else center
        r = self.radius / math.cos(math.pi / CIRCLE_SEGMENTS)
        a = 2.0 * math.pi * np.arange(CIRCLE_SEGMENTS) / CIRCLE_SEGMENTS
        return Polygon(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))


Shape = Box | Cylinder
ORIGIN = Pose2D(0.0, 0.0, 0.0)


PLATE_THICKNESS = 0.002
"""Thickness of a marker's plate in [m]: its face stands this far in front of the surface it is on (a
face flush with a wall's would flicker against it), thin enough that its edges stay under 0.2 px at 1 m
seen at 45°."""


@dataclass(frozen=True)
class Marker:
    """A square ArUco marker standing upright (on a wall, a post, a box's face).

    ``position`` (x, y, z) [m] is the point of the surface its centre is stuck on, ``yaw`` [rad] the
    direction its face looks in (its outward normal in the floor plane), ``size`` [m] the side of its black
    square (the printed sheet adds a white margin of one cell and stands `PLATE_THICKNESS` proud of the
    surface). ``id`` is its number in `MarkerParams.dictionary`.
    """

    id: int
    position: tuple[float, float, float]
    yaw: float
    size: float = MARKERS.size

    def corners(self) -> np.ndarray:
        """The black square's corners (4, 3) [m] in the detector's order: top left, top right, bottom
        right, bottom left as seen by someone facing the marker."""
        n = np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0])
        right = np.array([-n[1], n[0], 0.0])  # a viewer looks along -n; its right is (-n) × z
        up = np.array([0.0, 0.0, 1.0])
        h = 0.5 * self.size
        c = np.asarray(self.position, dtype=float) + PLATE_THICKNESS * n
        top = [c + h * (s * right + up) for s in (-1, 1)]
        return np.array(top + [c + h * (s * right - up) for s in (1, -1)])


@dataclass(frozen=True)
class MovingObstacle:
    """A box or cylinder travelling along ``path`` (waypoints [m]) at ``speed`` [m/s].

    ``loop``: after the last waypoint go back to the first and repeat; otherwise stop at the last one.
    ``start_time`` [s]: it waits at the first waypoint until then. The shape's own centre is ignored.
    """

    shape: Shape
    path: tuple[tuple[float, float], ...]
    speed: float
    loop: bool = False
    start_time: float = 0.0

    def position(self, t: float) -> np.ndarray:
        """Centre ``(x, y)`` [m] at time ``t`` [s]."""
        pts = np.asarray(self.path, dtype=float)
        if self.loop:
            pts = np.vstack([pts, pts[:1]])
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s_nodes = np.concatenate(([0.0], np.cumsum(seg)))
        s = max(0.0, t - self.start_time) * self.speed
        if self.loop and s_nodes[-1] > 0.0:
            s = s % s_nodes[-1]
        s = min(s, s_nodes[-1])
        return np.array([np.interp(s, s_nodes, pts[:, 0]), np.interp(s, s_nodes, pts[:, 1])])

    def footprint_at(self, t: float) -> Polygon:
        return self.shape.footprint(center=self.position(t))


@dataclass(frozen=True)
class OtherRobot:
    """A second Robotino following its own reference (``trajectory`` name and ``options``, as `twin run`).

    In the MuJoCo scene it is a kinematic (mocap) cylinder of the robot's size, not a second physical robot.
    """

    trajectory: str
    options: Mapping[str, Any] = field(default_factory=dict)
    radius: float = ROBOTINO4.body_radius
    height: float = ROBOTINO4.body_height
    marker: int | None = None
    """Id of the ArUco marker on its back (`MarkerParams.robot_marker_size`, facing backwards at the
    camera's height), None for none."""

    def reference(self):
        from twin.planning.references import make_reference

        return make_reference(self.trajectory, **dict(self.options))

    def pose(self, t: float) -> np.ndarray:
        return self.reference().sample(t)[0]


@dataclass(frozen=True)
class World:
    """A world: bounds ``(xmin, ymin, xmax, ymax)`` for the robot's centre [m], walls, obstacles, task."""

    name: str
    bounds: tuple[float, float, float, float]
    walls: tuple[Wall, ...] = ()
    obstacles: tuple[Shape, ...] = ()
    moving: tuple[MovingObstacle, ...] = ()
    robots: tuple[OtherRobot, ...] = ()
    start: Pose2D = ORIGIN
    goal: Pose2D | None = None
    markers: tuple[Marker, ...] = ()

    def footprints(self) -> list[Polygon]:
        """Static footprints (walls, then obstacles) as polygons [m]."""
        return [w.footprint() for w in self.walls] + [o.footprint() for o in self.obstacles]

    def dynamic_footprints(self, t: float) -> list[Polygon]:
        """Footprints of the moving obstacles and the other robots at time ``t`` [s]."""
        out = [m.footprint_at(t) for m in self.moving]
        for r in self.robots:
            x, y, _ = r.pose(t)
            out.append(Cylinder((x, y), r.radius).footprint())
        return out

    def static_union(self) -> BaseGeometry:
        return shapely.union_all(self.footprints())

    def bounds_polygon(self) -> Polygon:
        return box(*self.bounds)

    def clearance(self, xy: Sequence[float], t: float | None = None) -> float:
        """Distance [m] from the point ``xy`` to the nearest static (and, with ``t``, dynamic) footprint."""
        geoms = self.footprints() + (self.dynamic_footprints(t) if t is not None else [])
        if not geoms:
            return math.inf
        return float(Point(xy).distance(shapely.union_all(geoms)))

    def with_obstacles(self, extra: Sequence[Shape]) -> World:
        """The same world with ``extra`` static obstacles added (e.g. sensed ones for replanning)."""
        return World(self.name, self.bounds, self.walls, self.obstacles + tuple(extra), self.moving,
                     self.robots, self.start, self.goal, self.markers)

    def validate(self, radius: float = ROBOTINO4.body_radius) -> World:
        """Check that the start and goal are inside the bounds and clear of every footprint by ``radius``."""
        for key, pose in (("world.start", self.start), ("world.goal", self.goal)):
            if pose is None:
                continue
            xmin, ymin, xmax, ymax = self.bounds
            if not (xmin <= pose.x <= xmax and ymin <= pose.y <= ymax):
                raise ConfigError(f"{key} = ({pose.x}, {pose.y}) m is outside bounds {list(self.bounds)}")
            for i, g in enumerate(self.footprints()):
                d = Point(pose.x, pose.y).distance(g)
                if d < radius:
                    what = _describe(self, i)
                    verb = "overlaps" if key == "world.start" else "is inside or too close to"
                    raise ConfigError(
                        f"{key} = ({pose.x}, {pose.y}) m {verb} {what}: robot body needs {radius:.4f} m "
                        f"clearance, has {d:.4f} m"
                    )
        for j, r in enumerate(self.robots):
            x, y, _ = r.pose(0.0)
            for i, g in enumerate(self.footprints()):
                d = Point(x, y).distance(g)
                if d < r.radius:
                    raise ConfigError(
                        f"world.robots[{j}] starts at ({x:.3f}, {y:.3f}) m, overlapping "
                        f"{_describe(self, i)}: its body needs {r.radius:.4f} m clearance, has {d:.4f} m"
                    )
        return self

    def check_start(self, pose: Sequence[float], what: str, radius: float = ROBOTINO4.body_radius,
                    t: float = 0.0) -> None:
        """Raise a one-line ConfigError naming ``what`` (e.g. ``reference.x0``), the pose and the obstacle
        when the robot body (``radius`` [m]) at ``pose`` (x, y[, θ]) [m, m, rad] leaves the bounds or
        overlaps a wall, an obstacle, or a moving obstacle or another robot where it is at time ``t`` [s]."""
        x, y = float(pose[0]), float(pose[1])
        where = f"{what} = ({x:.3f}, {y:.3f}) m"
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise ConfigError(f"start pose {where} is outside the world's bounds {list(self.bounds)}")
        geoms = self.footprints() + self.dynamic_footprints(t)
        for i, g in enumerate(geoms):
            d = Point(x, y).distance(g)
            if d < radius:
                raise ConfigError(
                    f"start pose {where} overlaps {_describe(self, i)}: the robot body needs {radius:.4f} m "
                    f"clearance, has {d:.4f} m"
                )

    def path_hits(
        self, xy: np.ndarray, radius: float = ROBOTINO4.body_radius
    ) -> tuple[int, int, float] | None:
        """Where a path of points ``xy`` (N, 2) [m] first brings the robot body (``radius`` [m]) into a
        static footprint: (point index, footprint index, overlap [m]), or None when it stays clear."""
        fps = self.footprints()
        if not fps or len(xy) == 0:
            return None
        pts = shapely.points(np.asarray(xy, dtype=float))
        d = np.min(np.stack([shapely.distance(g, pts) for g in fps]), axis=0)
        inside = np.flatnonzero(d < radius)
        if inside.size == 0:
            return None
        k = int(inside[0])
        i = int(np.argmin([g.distance(Point(xy[k])) for g in fps]))
        return k, i, float(radius - np.min(d[inside]))


def _describe(world: World, i: int) -> str:
    """The dotted name of footprint ``i`` (walls, obstacles, then moving obstacles and other robots)."""
    nw, no, nm = len(world.walls), len(world.obstacles), len(world.moving)
    if i < nw:
        return f"world.walls[{i}]"
    if i < nw + no:
        return f"world.obstacles[{i - nw}] ({type(world.obstacles[i - nw]).__name__.lower()})"
    if i < nw + no + nm:
        return f"world.moving[{i - nw - no}] (where it starts)"
    return f"world.robots[{i - nw - no - nm}] (where it starts)"


def outlines(world: World, t: float | None = None) -> list[np.ndarray]:
    """Closed outlines (N, 2) [m] of the static footprints (and the dynamic ones at ``t``), for drawing."""
    geoms = world.footprints() + (world.dynamic_footprints(t) if t is not None else [])
    return [np.asarray(g.exterior.coords) for g in geoms]


def _shape_dict(shape: Shape, with_center: bool = True) -> dict[str, Any]:
    d: dict[str, Any] = {"shape": "box" if isinstance(shape, Box) else "cylinder"}
    if with_center:
        d["center"] = list(shape.center)
    if isinstance(shape, Box):
        d.update(half_size=list(shape.half_size), yaw=shape.yaw)
    else:
        d["radius"] = shape.radius
    d["height"] = shape.height
    return d


def world_to_dict(world: World) -> dict[str, Any]:
    """``{"world": {...}}`` as :func:`world_from_dict` reads it (write it with ``tomli_w``)."""
    w: dict[str, Any] = {
        "name": world.name,
        "bounds": list(world.bounds),
        "start": list(world.start.as_array()),
        "walls": [{"start": list(x.start), "end": list(x.end), "thickness": x.thickness, "height": x.height}
                  for x in world.walls],
        "obstacles": [_shape_dict(o) for o in world.obstacles],
        "moving": [{**_shape_dict(m.shape, False), "path": [list(p) for p in m.path], "speed": m.speed,
                    "loop": m.loop, "start_time": m.start_time} for m in world.moving],
        "robots": [{"trajectory": r.trajectory, "options": dict(r.options),
                    **({"marker": r.marker} if r.marker is not None else {})} for r in world.robots],
    }
    if world.markers:
        w["markers"] = [{"id": m.id, "position": list(m.position), "yaw": m.yaw, "size": m.size}
                        for m in world.markers]
    if world.goal is not None:
        w["goal"] = list(world.goal.as_array())
    return {"world": w}


# ---------------------------------------------------------------- parsing (TOML and dicts)


def _get(d: Mapping[str, Any], key: str, where: str, default: Any = ...) -> Any:
    if key in d:
        return d[key]
    if default is ...:
        raise ConfigError(f"{where}.{key} is missing")
    return default


def _check_keys(d: Any, where: str, allowed: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where} must be a table, got {d!r}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(allowed)}")
    return d


def _xy(name: str, value: Any) -> tuple[float, float]:
    v = finite_vector(name, value, 2)
    return (float(v[0]), float(v[1]))


def _pose(name: str, value: Any) -> Pose2D:
    try:
        n = len(value)
    except TypeError:
        raise ConfigError(f"{name} must be [x, y] or [x, y, theta] in [m, m, rad], got {value!r}") from None
    if n == 2:
        x, y = _xy(name, value)
        return Pose2D(x, y, 0.0)
    v = finite_vector(name, value, 3)
    return Pose2D(float(v[0]), float(v[1]), float(v[2]))


def _shape(d: Mapping[str, Any], where: str, with_center: bool = True) -> Shape:
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where} must be a table, got {d!r}")
    kind = d.get("shape")
    if kind not in SHAPES:
        raise ConfigError(f"{where}.shape must be one of {', '.join(SHAPES)}; got {kind!r}")
    extra = ("path", "speed", "loop", "start_time") if not with_center else ()
    center = _xy(f"{where}.center", _get(d, "center", where)) if with_center else (0.0, 0.0)
    height = positive(f"{where}.height [m]", d.get("height", 0.5))
    if kind == "box":
        _check_keys(d, where, ("shape", "center", "half_size", "yaw", "height", *extra))
        hs = _xy(f"{where}.half_size", _get(d, "half_size", where))
        for j, h in enumerate(hs):
            positive(f"{where}.half_size[{j}] [m]", h)
        return Box(center, hs, finite_float(f"{where}.yaw [rad]", d.get("yaw", 0.0)), height)
    _check_keys(d, where, ("shape", "center", "radius", "height", *extra))
    return Cylinder(center, positive(f"{where}.radius [m]", _get(d, "radius", where)), height)


def _list(d: Mapping[str, Any], key: str, where: str) -> list[Any]:
    v = d.get(key, [])
    if not isinstance(v, list):
        raise ConfigError(f"{where}.{key} must be a list of tables, got {v!r}")
    return v


MARKER_IDS = 50
"""Ids in `MarkerParams.dictionary` (DICT_4X4_50: 0-49)."""


def _marker_id(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < MARKER_IDS:
        raise ConfigError(f"{name} must be an integer marker id in [0, {MARKER_IDS - 1}], got {value!r}")
    return int(value)


def _marker(d: Mapping[str, Any], where: str) -> Marker:
    _check_keys(d, where, ("id", "position", "yaw", "size"))
    pos = finite_vector(f"{where}.position", _get(d, "position", where), 3)
    size = positive(f"{where}.size [m]", d.get("size", MARKERS.size))
    if size > 2.0:
        raise ConfigError(f"{where}.size must be in (0, 2] m, got {size!r}")
    if pos[2] < 0.5 * size:
        raise ConfigError(f"{where}.position z = {pos[2]} m puts the marker below the floor (size {size} m)")
    marker_id = _marker_id(f"{where}.id", _get(d, "id", where))
    yaw = finite_float(f"{where}.yaw [rad]", _get(d, "yaw", where))
    return Marker(marker_id, (float(pos[0]), float(pos[1]), float(pos[2])), yaw, size)


def world_from_dict(data: Mapping[str, Any], radius: float = ROBOTINO4.body_radius) -> World:
    """A validated :class:`World` from ``{"world": {...}}`` (the TOML layout) or the inner table."""
    if "world" in data and isinstance(data["world"], Mapping):
        _check_keys(data, "top level", ("world",))
        data = data["world"]
    w = "world"
    _check_keys(data, w, ("name", "bounds", "walls", "obstacles", "moving", "robots", "start", "goal",
                          "markers"))
    b = finite_vector(f"{w}.bounds", _get(data, "bounds", w), 4)
    if not (b[2] > b[0] and b[3] > b[1]):
        raise ConfigError(f"{w}.bounds = {b.tolist()} must be [xmin, ymin, xmax, ymax] with max > min")
    walls = []
    for i, d in enumerate(_list(data, "walls", w)):
        key = f"{w}.walls[{i}]"
        _check_keys(d, key, ("start", "end", "thickness", "height"))
        s, e = _xy(f"{key}.start", _get(d, "start", key)), _xy(f"{key}.end", _get(d, "end", key))
        if math.dist(s, e) <= 1e-9:
            raise ConfigError(f"{key}.end must differ from {key}.start = {list(s)}")
        walls.append(Wall(s, e, positive(f"{key}.thickness [m]", d.get("thickness", 0.05)),
                          positive(f"{key}.height [m]", d.get("height", 0.5))))
    obstacles = [_shape(d, f"{w}.obstacles[{i}]") for i, d in enumerate(_list(data, "obstacles", w))]
    moving = []
    for i, d in enumerate(_list(data, "moving", w)):
        key = f"{w}.moving[{i}]"
        shape = _shape(d, key, with_center=False)
        raw = _get(d, "path", key)
        if not isinstance(raw, list) or len(raw) < 2:
            raise ConfigError(f"{key}.path must be at least two [x, y] waypoints, got {raw!r}")
        path = tuple(_xy(f"{key}.path[{j}]", p) for j, p in enumerate(raw))
        loop = d.get("loop", False)
        if not isinstance(loop, bool):
            raise ConfigError(f"{key}.loop must be true or false, got {loop!r}")
        start_time = finite_float(f"{key}.start_time [s]", d.get("start_time", 0.0))
        moving.append(MovingObstacle(shape, path, positive(f"{key}.speed [m/s]", _get(d, "speed", key)),
                                     loop, start_time))
    robots = []
    for i, d in enumerate(_list(data, "robots", w)):
        key = f"{w}.robots[{i}]"
        _check_keys(d, key, ("trajectory", "options", "marker"))
        opts = d.get("options", {})
        if not isinstance(opts, Mapping):
            raise ConfigError(f"{key}.options must be a table, got {opts!r}")
        marker = d.get("marker")
        if marker is not None:
            marker = _marker_id(f"{key}.marker", marker)
        robot = OtherRobot(str(_get(d, "trajectory", key)), dict(opts), marker=marker)
        try:
            robot.reference()
        except ConfigError as e:
            raise ConfigError(f"{key}: {e}") from None
        robots.append(robot)
    markers = [_marker(d, f"{w}.markers[{i}]") for i, d in enumerate(_list(data, "markers", w))]
    ids = [m.id for m in markers] + [r.marker for r in robots if r.marker is not None]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ConfigError(f"{w}.markers: marker id(s) {dup} used more than once (a fix needs unique ids)")
    goal = data.get("goal")
    world = World(
        name=str(data.get("name", "world")),
        bounds=tuple(float(v) for v in b),
        walls=tuple(walls),
        obstacles=tuple(obstacles),
        moving=tuple(moving),
        robots=tuple(robots),
        start=_pose(f"{w}.start", _get(data, "start", w)),
        goal=None if goal is None else _pose(f"{w}.goal", goal),
        markers=tuple(markers),
    )
    return world.validate(radius)


def load_world(name_or_path: str | Path, seed: int = 0, radius: float = ROBOTINO4.body_radius) -> World:
    """A built-in world (``lab``, ``box``, ``clutter`` with ``seed``, or ``clutter:SEED``) or a TOML file."""
    name = str(name_or_path)
    if name == "clutter" or name.startswith("clutter:"):
        from twin.worlds.clutter import clutter_world

        if ":" in name:
            try:
                seed = int(name.split(":", 1)[1])
            except ValueError:
                raise ConfigError(f"world {name!r}: clutter seed must be an integer (clutter:3)") from None
        return clutter_world(seed)
    path = WORLDS_DIR / f"{name}.toml" if name in BUILTIN_WORLDS else Path(name)
    if not path.is_file():
        raise ConfigError(f"world {name!r} is not a built-in ({', '.join(BUILTIN_WORLDS)}) nor a TOML file")
    from twin._validate import read_toml

    return world_from_dict(read_toml("world file", path), radius)


def free_space(world: World, inflate: float, extra: Sequence[BaseGeometry] = ()) -> BaseGeometry:
    """Where the robot's centre may be: bounds minus footprints (and ``extra``) buffered by ``inflate``."""
    grow = inflate / math.cos(math.pi / (4 * QUAD_SEGS))
    parts = [g.buffer(grow, quad_segs=QUAD_SEGS) for g in [*world.footprints(), *extra]]
    region = box(*world.bounds)
    return region.difference(shapely.union_all(parts)) if parts else region


def load_config_world(table: Mapping[str, Any]) -> World | None:
    """The `twin.worlds.World` a ``[world]`` table describes, or None for an empty one (ConfigError
    naming the bad key otherwise)."""
    if not table:
        return None
    if "load" in table:
        extra = sorted(set(table) - {"load"})
        if extra:
            raise ConfigError(f"world: 'load' takes no other keys, got {', '.join(extra)}")
        name = table["load"]
        if not isinstance(name, str):
            raise ConfigError(f"world.load must be a world name or TOML file, got {name!r}")
        return load_world(name)
    return world_from_dict({"world": dict(table)})
