"""Map planner (paper Fig. 1, Path Planning): start → goal on a world's map, as an MPC reference.

Method, and why (no hand-written search, no sampling):

1. Configuration space with shapely 2: every static footprint is buffered by the robot's radius plus a
   margin (round joins, 6 segments per quarter circle, enlarged by 0.9 % so the polygonal arcs circumscribe
   the true ones: never optimistic, at most 2.4 mm pessimistic) and
   subtracted from the bounds of the robot's centre.
2. Visibility graph: the reflex vertices of that free region plus start and goal; an edge wherever the
   segment lies in the free region (one vectorised ``shapely.covers`` call). The shortest path in the
   plane among polygons bends only at such vertices, so Dijkstra on this graph
   (``scipy.sparse.csgraph.shortest_path``) gives the exact shortest collision-free polyline, and it is
   complete: no path found means none exists at this clearance.
3. Smoothing: each corner is cut by a quadratic Bézier whose deviation from the corner is at most
   ``corner_deviation`` (less than the margin, so clearance ≥ radius + margin − corner_deviation).
4. Time parameterisation: a speed profile along arc length (forward/backward passes) with tangential and
   lateral acceleration limits, starting and ending at rest; the heading moves from the start heading to the
   goal heading by a smoothstep over the whole run. The bounds in :class:`PlannerLimits` keep the MPC's
   local twist inside |u| ≤ 0.5 and |Δu| ≤ 0.25 per 0.5 s step (paper §3.2): |a_local| ≤ |a| + |ω||v|.

Why not a library planner: OMPL (``ompl`` 2.0.1 has a Python 3.11 wheel) is sampling-based (RRT*, PRM):
random, only asymptotically optimal, and slower than an exact graph on maps of a few dozen polygons;
``python-motion-planning`` 2.1 plans on grids (resolution-bound paths) and pulls in vtk, pyvista, QtPy,
gymnasium, faiss and numba, a GUI stack for a headless twin. shapely (geometry) and scipy (graph search)
are well kept and already here.

Units: [m], [s], [rad], [m/s], [m/s²], [rad/s], [rad/s²].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from twin._validate import non_negative, positive
from twin.errors import ConfigError
from twin.params import ROBOTINO4
from twin.types import Pose2D
from twin.worlds.world import DEFAULT_MARGIN, QUAD_SEGS, World, free_space

__all__ = ["DEFAULT_MARGIN", "QUAD_SEGS", "free_space", "plan"]


@dataclass(frozen=True)
class PlannerLimits:
    """Limits of the time parameterisation.

    Attributes:
        speed: Cruise speed [m/s].
        accel: Tangential acceleration [m/s²].
        lateral_accel: Lateral (centripetal) acceleration in the corners [m/s²].
        turn_rate: Peak heading rate [rad/s].
        turn_accel: Peak heading acceleration [rad/s²].
        corner_deviation: Largest distance of the smoothed curve from a polyline corner [m].
        step: Arc-length sampling step of the stored reference [m].
    """

    speed: float = 0.35
    accel: float = 0.25
    lateral_accel: float = 0.25
    turn_rate: float = 0.25
    turn_accel: float = 0.2
    corner_deviation: float = 0.02
    step: float = 0.01

    def local_accel_bound(self) -> float:
        """Bound on the local-frame acceleration [m/s²]: |a| + ω_max v_max."""
        return math.hypot(self.accel, self.lateral_accel) + self.turn_rate * self.speed


class PlannedPath:
    """A planned reference: ``sample(t) -> (N, 3)``, ``duration``, ``initial_pose`` (as `references`).

    Also: ``waypoints`` (the shortest polyline, (M, 2) [m]), ``curve`` (the smoothed curve as a
    LineString), ``length`` [m], ``radius`` and ``margin`` it was planned with [m]. Before t = 0 it holds
    the start, after ``duration`` the goal.
    """

    def __init__(self, t: np.ndarray, poses: np.ndarray, waypoints: np.ndarray, radius: float,
                 margin: float) -> None:
        self._t = t
        self._poses = poses
        self.waypoints = waypoints
        self.radius = radius
        self.margin = margin
        self.curve = LineString(poses[:, :2]) if len(poses) > 1 else Point(poses[0, :2])
        self.length = float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T))) if len(poses) > 1 else 0.0

    @property
    def duration(self) -> float:
        return float(self._t[-1])

    @property
    def initial_pose(self) -> np.ndarray:
        return self._poses[0].copy()

    @property
    def goal(self) -> np.ndarray:
        return self._poses[-1].copy()

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """Poses (x, y, θ) at times ``t`` [s], (N, 3) [m, m, rad]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1 or not np.all(np.isfinite(tt)):
            raise ConfigError("sample times must be a finite scalar or 1-D array")
        return np.column_stack([np.interp(tt, self._t, self._poses[:, j]) for j in range(3)])


class TimeShifted:
    """``reference`` started at loop time ``t0`` [s]: ``sample(t) = reference.sample(t - t0)``."""

    def __init__(self, reference: PlannedPath, t0: float) -> None:
        self.reference = reference
        self.t0 = float(t0)

    @property
    def duration(self) -> float:
        return self.t0 + self.reference.duration

    @property
    def initial_pose(self) -> np.ndarray:
        return self.reference.initial_pose

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        return self.reference.sample(np.asarray(t, dtype=float) - self.t0)


# ------------------------------------------------------------------------------------------ geometry


def _reflex_vertices(free: BaseGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reflex vertices of ``free`` (V, 2) with their ring neighbours before and after (V, 2) each."""
    out, before, after = [], [], []
    for poly in getattr(free, "geoms", [free]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        poly = orient(poly, 1.0)
        for ring in (poly.exterior, *poly.interiors):
            p = np.asarray(ring.coords)[:-1]
            if len(p) < 3:
                continue
            prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
            e_in, e_out = p - prev, nxt - p
            reflex = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0] < -1e-12
            out.append(p[reflex])
            before.append(prev[reflex])
            after.append(nxt[reflex])
    if not out:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(out), np.vstack(before), np.vstack(after)


def _tangent(d: np.ndarray, at: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """True where the line along ``d`` through ``at`` leaves both ring neighbours on one side."""
    def side(q):
        return d[:, 0] * (q[:, 1] - at[:, 1]) - d[:, 1] * (q[:, 0] - at[:, 0])

    return side(before) * side(after) >= -1e-12


def shortest_polyline(free: BaseGeometry, start: Sequence[float], goal: Sequence[float]) -> np.ndarray | None:
    """Exact shortest polyline from ``start`` to ``goal`` inside ``free`` (visibility graph), or None.

    Only bitangent edges are tested (a shortest path leaves a vertex along a line that keeps both of the
    vertex's ring neighbours on one side), which leaves the result exact and the graph small.
    """
    tol = free.buffer(1e-7)
    shapely.prepare(tol)
    s, g = np.asarray(start, float), np.asarray(goal, float)
    if tol.covers(LineString([s, g])):
        return np.vstack([s, g])
    verts, before, after = _reflex_vertices(free)
    nodes = np.vstack([s, g, verts])
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    d = nodes[j] - nodes[i]
    ok = np.ones(len(i), dtype=bool)
    vi, vj = i >= 2, j >= 2  # start and goal (0, 1) take any direction
    ok[vi] &= _tangent(d[vi], nodes[i[vi]], before[i[vi] - 2], after[i[vi] - 2])
    ok[vj] &= _tangent(d[vj], nodes[j[vj]], before[j[vj] - 2], after[j[vj] - 2])
    i, j = i[ok], j[ok]
    lines = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    ok = shapely.covers(tol, lines)
    i, j = i[ok], j[ok]
    w = np.hypot(*(nodes[i] - nodes[j]).T)
    rows, cols = np.concatenate([i, j]), np.concatenate([j, i])
    graph = csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n))
    dist, pred = shortest_path(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return None
    path, k = [1], 1
    while k != 0:
        k = int(pred[k])
        path.append(k)
    return nodes[path[::-1]]


# ---------------------------------------------------------------------------------- smoothing, timing


def _smooth(points: np.ndarray, limits: PlannerLimits) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the corner-cut curve (K, 2) and their curvature (K,) [1/m]."""
    if len(points) < 2:
        return points.copy(), np.zeros(len(points))
    seg = np.diff(points, axis=0)
    lengths = np.hypot(*seg.T)
    u = seg / lengths[:, None]
    cut = np.zeros(len(points))
    for k in range(1, len(points) - 1):
        c = float(np.clip(u[k - 1] @ u[k], -1.0, 1.0))
        half = 0.5 * math.acos(c)
        if half < 1e-6:
            continue
        cut[k] = min(limits.corner_deviation / (0.5 * math.sin(half)), 0.5 * lengths[k - 1], 0.5 * lengths[k])
    xy, kappa = [points[:1]], [np.zeros(1)]
    for k in range(len(points) - 1):
        a = points[k] + cut[k] * u[k]
        b = points[k + 1] - cut[k + 1] * u[k]
        n = max(1, math.ceil(np.hypot(*(b - a)) / limits.step))
        xy.append(a + np.outer(np.arange(1, n + 1) / n, b - a))
        kappa.append(np.zeros(n))
        if k + 1 < len(points) - 1 and cut[k + 1] > 0.0:
            p0, p1, p2 = b, points[k + 1], points[k + 1] + cut[k + 1] * u[k + 1]
            m = max(4, math.ceil(2.0 * cut[k + 1] / limits.step))
            s = np.arange(1, m + 1)[:, None] / m
            xy.append((1 - s) ** 2 * p0 + 2 * (1 - s) * s * p1 + s**2 * p2)
            d1 = 2 * (1 - s) * (p1 - p0) + 2 * s * (p2 - p1)
            d2 = 2 * (p2 - 2 * p1 + p0)
            cross = np.abs(d1[:, 0] * d2[1] - d1[:, 1] * d2[0])
            kappa.append(cross / np.maximum(np.hypot(*d1.T), 1e-12) ** 3)
    return np.vstack(xy), np.concatenate(kappa)


def _speed_profile(xy: np.ndarray, kappa: np.ndarray, limits: PlannerLimits) -> np.ndarray:
    """Times [s] of the samples ``xy``: at rest at both ends, within the speed and acceleration limits."""
    ds = np.hypot(*np.diff(xy, axis=0).T)
    vmax = np.minimum(limits.speed, np.sqrt(limits.lateral_accel / np.maximum(kappa, 1e-12)))
    v = vmax.copy()
    v[0] = v[-1] = 0.0
    for k in range(1, len(v)):
        v[k] = min(v[k], math.sqrt(v[k - 1] ** 2 + 2.0 * limits.accel * ds[k - 1]))
    for k in range(len(v) - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2.0 * limits.accel * ds[k]))
    v_mid = np.maximum(0.5 * (v[:-1] + v[1:]), 1e-3)
    return np.concatenate(([0.0], np.cumsum(ds / v_mid)))


def _heading(t: np.ndarray, theta0: float, theta1: float, limits: PlannerLimits) -> tuple[np.ndarray, float]:
    """Smoothstep heading from ``theta0`` to ``theta1`` (the short way) over the run; the run's duration."""
    delta = math.remainder(theta1 - theta0, 2.0 * math.pi)
    need = max(1.5 * abs(delta) / limits.turn_rate, math.sqrt(6.0 * abs(delta) / limits.turn_accel))
    duration = max(float(t[-1]), need)
    tau = np.clip(t / duration, 0.0, 1.0) if duration > 0 else np.ones_like(t)
    return theta0 + delta * (3 * tau**2 - 2 * tau**3), duration


def plan(
    world: World,
    start: Pose2D | Sequence[float] | None = None,
    goal: Pose2D | Sequence[float] | None = None,
    radius: float = ROBOTINO4.body_radius,
    margin: float = DEFAULT_MARGIN,
    limits: PlannerLimits | None = None,
    extra: Sequence[BaseGeometry] = (),
    escape: bool = False,
) -> PlannedPath:
    """A collision-free, time-parameterised reference from ``start`` to ``goal`` (default: the world's).

    The map is the world's static walls and obstacles; moving obstacles and other robots are left to the
    avoidance layer (stop, MPC half-planes, replanning).

    ``extra``: more obstacle footprints (shapely geometries, e.g. sensed points buffered a little).
    ``escape``: if the start is closer than radius + margin to an obstacle, first move straight to the
    nearest free point (for replanning next to a just-seen obstacle) instead of raising.
    Raises ConfigError when the start or goal lacks clearance or the goal is unreachable.
    """
    lim = limits or PlannerLimits()
    radius = positive("radius [m]", radius)
    margin = non_negative("margin [m]", margin)
    if lim.corner_deviation >= margin + 1e-12 and margin > 0:
        raise ConfigError(f"corner_deviation = {lim.corner_deviation} m must be < margin = {margin} m")
    s = Pose2D.of(world.start if start is None else start)
    g_raw = world.goal if goal is None else goal
    if g_raw is None:
        raise ConfigError(f"world {world.name!r} has no goal; give one (x, y[, theta])")
    g = Pose2D.of((*tuple(g_raw), s.theta) if not isinstance(g_raw, Pose2D) and len(g_raw) == 2 else g_raw)
    free = free_space(world, radius + margin, extra)
    tol = free.buffer(1e-7)
    r_text = f"{radius + margin:.4f} m (radius {radius} + margin {margin})"
    lead = np.zeros((0, 2))
    s_xy = np.array([s.x, s.y])
    if not tol.covers(Point(s_xy)):
        if not escape:
            raise ConfigError(
                f"start ({s.x:.3f}, {s.y:.3f}) m overlaps an obstacle or bound: it needs {r_text} clearance"
            )
        if free.is_empty:
            raise ConfigError("no free space at this clearance")
        near = nearest_points(free, Point(s_xy))[0]
        lead, s_xy = s_xy[None, :], np.array([near.x, near.y])
    if not tol.covers(Point(g.x, g.y)):
        raise ConfigError(
            f"goal ({g.x:.3f}, {g.y:.3f}) m is inside or too close to an obstacle or bound: "
            f"it needs {r_text} clearance"
        )
    poly = shortest_polyline(free, s_xy, (g.x, g.y))
    if poly is None:
        raise ConfigError(
            f"goal ({g.x:.3f}, {g.y:.3f}) m is unreachable from start ({s.x:.3f}, {s.y:.3f}) m: "
            f"no path keeps {r_text} clearance"
        )
    poly = np.vstack([lead, poly])
    keep = np.concatenate(([True], np.hypot(*np.diff(poly, axis=0).T) > 1e-9))
    poly = poly[keep]
    xy, kappa = _smooth(poly, lim)
    t = _speed_profile(xy, kappa, lim) if len(xy) > 1 else np.zeros(1)
    theta, duration = _heading(t, s.theta, g.theta, lim)
    if duration > t[-1] + 1e-12 and t[-1] > 0:
        t = t * (duration / t[-1])  # slower translation (velocity / k, acceleration / k²) for the turn
        theta, _ = _heading(t, s.theta, g.theta, lim)
    if len(xy) == 1:
        t = np.array([0.0, duration])
        xy = np.vstack([xy, xy])
        theta, _ = _heading(t, s.theta, g.theta, lim)
    return PlannedPath(t, np.column_stack([xy, theta]), poly, radius, margin)
