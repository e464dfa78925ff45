"""Time-parameterised references x_ref(t) = (x, y, θ) for the MPC (paper Fig. 3, Path Planning).

Every reference has ``sample(t) -> (N, 3)`` in [m, m, rad] for times ``t`` in [s], a ``duration`` (its
natural period or length in [s]) and an ``initial_pose`` (its pose at t = 0). Orientation is either along
the path (``heading="path"``: the tangent direction of the velocity) or ``"constant"`` (a fixed ``theta``).
θ is continuous (unwrapped) in time and does not depend on which other times are sampled together.

Defaults (units in [m], [s], [rad]):

- :class:`Lemniscate` (the paper's reference, reconstructed: the paper (§3.2) names a lemniscate but gives
  neither its size nor its period; tan 0.6747 = 0.8 is the tangent slope at the centre crossing):
  ``x = 2.4 + 2 sin(ωt)``, ``y = 1 + 0.8 sin(2ωt)``, ``ω = 2π / period``, ``period = 45 s``. At t = 0 it
  crosses its centre with tangent slope 0.8 = tan(0.6747): the centre is the paper's x0 = (2.4 m, 1 m,
  0.6747 rad), so the robot starts on the curve at its initial pose (centred at 2.5 m, the box's centre,
  x0 would start 0.1 m off the path, and that first sample alone would give any controller
  an x MSE over the run's 91 MPC instants of 1.1e-4 m², twice Table 2). With the heading along
  the path the robot drives forward (vy = 0, vx = path speed, ω = turn rate of the tangent). Required at
  the default period: peak vx 2π/45 · √(2² + 1.6²) = 0.358 m/s at the centre crossings (limit 0.5), peak
  |ω| 0.376 rad/s at the bottom/top of the lobes, (x, y) ≈ (0.87, 0.24) and mirrored (limit 0.5; at the
  lobes' tips it is only 0.175), peak acceleration 0.068 m/s² (0.034 m/s per 0.5 s MPC step, limit 0.25).
  Feasibility needs period ≥ 33.8 s (turn rate; speed alone needs ≥ 32.2 s); 45 s leaves about 25 % of
  each limit for the MPC's corrections of the paper's injected estimation error (5 cm, 2°).
  It spans x ∈ [0.4, 4.4], y ∈ [0.2, 1.8], inside the paper's 5 m × 2 m box.
- :class:`Circle`: centre (2.5, 1), radius 0.7, counter-clockwise, period 30 s (0.147 m/s, 0.209 rad/s).
- :class:`Line`: from (1, 1) to (4, 1) at 0.2 m/s (15 s), then holds the end point.
- :class:`Waypoints`: a rectangle tour (1, 0.5) → (4, 0.5) → (4, 1.5) → (1, 1.5) → (1, 0.5) at 0.2 m/s.
  With ``heading="path"`` the heading turns through each corner at ``turn_rate`` (0.4 rad/s), centred on
  the corner, so it stays continuous (a polyline's tangent jumps).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin._validate import choice, finite_float, finite_vector, positive
from twin.errors import ConfigError

HEADINGS = ("path", "constant")
REFERENCES = ("lemniscate", "circle", "line", "waypoints")
"""The time-parameterised references (`reference`)."""
PLAN = "plan"
"""``reference.kind`` for the map planner's path to ``reference.goal`` (`twin.planning.planner`)."""
GOAL_WINDOW = 2.0
"""Window [s] over which the true position is averaged to judge a planned run's goal
(`twin.avoidance.layers.goal_report`); also the settle a planned run ends with
(`twin.experiments.loop.PLAN_SETTLE`)."""

MAX_PERIOD = 3600.0
"""Longest period of a periodic reference in [s]: one period is a run's default length, and a run lasts
at most an hour (`twin.experiments.config.MAX_DURATION`)."""


def _period(value: float) -> float:
    """A period in (0, `MAX_PERIOD`] s."""
    v = positive("period [s]", value)
    if v > MAX_PERIOD:
        raise ConfigError(f"period [s] must be in (0, {MAX_PERIOD:g}], got {v:g}")
    return v


@runtime_checkable
class Reference(Protocol):
    """A time-parameterised pose reference."""

    @property
    def duration(self) -> float:
        """Natural period or length of the reference in [s]."""
        ...

    @property
    def initial_pose(self) -> np.ndarray:
        """Pose (x, y, θ) at t = 0 in [m, m, rad], (3,)."""
        ...

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """Poses (x, y, θ) at times ``t`` in [s], (N, 3) in [m, m, rad]."""
        ...


def horizon_window(reference: Reference, t: float, ts: float, horizon: int) -> np.ndarray:
    """References for x(1..Hp|k) of an MPC step at time ``t`` [s]: poses at t + ts·(1..Hp), (Hp, 3)."""
    return reference.sample(t + ts * np.arange(1, horizon + 1))


def _times(t: np.ndarray | float) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1:
        raise ConfigError(f"sample times must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError("sample times must be finite")
    return arr


def _nearest_branch(raw: np.ndarray, guide: np.ndarray) -> np.ndarray:
    """``raw`` angles shifted by multiples of 2π to lie within π of ``guide`` [rad]."""
    return raw + 2.0 * np.pi * np.round((guide - raw) / (2.0 * np.pi))


class _PeriodicHeading:
    """Continuous tangent heading of a periodic path from its exact velocity.

    A dense table of the unwrapped heading over one period picks the 2π branch; the value itself is the
    exact ``atan2`` of the velocity. ``winding`` is the heading gained per period (2π·turning number).
    """

    def __init__(self, velocity: Callable[[np.ndarray], np.ndarray], period: float, samples: int = 4096):
        self.period = period
        self._velocity = velocity
        grid = np.linspace(0.0, period, samples + 1)
        v = velocity(grid)
        table = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
        self._grid = grid
        self._table = table
        self.winding = table[-1] - table[0]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        cycles = np.floor(t / self.period)
        tau = t - cycles * self.period
        guide = np.interp(tau, self._grid, self._table) + cycles * self.winding
        v = self._velocity(t)
        return _nearest_branch(np.arctan2(v[:, 1], v[:, 0]), guide)


class _Base:
    """Shared heading handling; subclasses give ``_position(t)`` (N, 2) and ``_path_heading(t)`` (N,)."""

    def __init__(self, heading: str, theta: float) -> None:
        self.heading = choice("heading", heading, HEADINGS)
        self.theta = finite_float("theta [rad]", theta)

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def initial_pose(self) -> np.ndarray:
        return self.sample(0.0)[0]

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """Poses (x, y, θ) at times ``t`` in [s], (N, 3) in [m, m, rad]."""
        tt = _times(t)
        out = np.empty((tt.size, 3))
        out[:, :2] = self._position(tt)
        out[:, 2] = self._path_heading(tt) if self.heading == "path" else self.theta
        return out

    def _position(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _path_heading(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Lemniscate(_Base):
    """Figure-eight ``x = cx + ax sin(ωt + φ)``, ``y = cy + ay sin(2(ωt + φ))``, ``ω = 2π / period``.

    Args:
        center: (cx, cy) in [m].
        amplitude: (ax, ay) in [m].
        period: Time for one figure eight in [s].
        phase: φ in [rad]; 0 starts at the centre crossing heading into the upper right.
        heading: "path" (tangent) or "constant" (``theta``).
        theta: Constant heading in [rad] (``heading="constant"``).
    """

    def __init__(
        self,
        center: Sequence[float] = (2.4, 1.0),
        amplitude: Sequence[float] = (2.0, 0.8),
        period: float = 45.0,
        phase: float = 0.0,
        heading: str = "path",
        theta: float = 0.0,
    ) -> None:
        super().__init__(heading, theta)
        self.center = finite_vector("center [m]", center, 2)
        self.amplitude = finite_vector("amplitude [m]", amplitude, 2)
        for i, a in enumerate(self.amplitude):
            positive(f"amplitude[{i}] [m]", a)
        self.period = _period(period)
        self.phase = finite_float("phase [rad]", phase)
        self.omega = 2.0 * math.pi / self.period
        self._duration = self.period
        self._heading = _PeriodicHeading(self.velocity, self.period)

    def _position(self, t: np.ndarray) -> np.ndarray:
        s = self.omega * t + self.phase
        return np.column_stack(
            [
                self.center[0] + self.amplitude[0] * np.sin(s),
                self.center[1] + self.amplitude[1] * np.sin(2.0 * s),
            ]
        )

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """World velocity (ẋ, ẏ) at times ``t`` in [m/s], (N, 2)."""
        s = self.omega * _times(t) + self.phase
        w = self.omega
        return np.column_stack(
            [self.amplitude[0] * w * np.cos(s), 2.0 * self.amplitude[1] * w * np.cos(2.0 * s)]
        )

    def _path_heading(self, t: np.ndarray) -> np.ndarray:
        return self._heading(t)


class Circle(_Base):
    """Circle of ``radius`` about ``center``, one lap per ``period``.

    Args:
        center: (cx, cy) in [m].
        radius: Radius in [m].
        period: Time for one lap in [s].
        phase: Angle on the circle at t = 0 in [rad] (0 = rightmost point).
        clockwise: Direction of travel.
        heading: "path" (tangent) or "constant" (``theta``).
        theta: Constant heading in [rad].
    """

    def __init__(
        self,
        center: Sequence[float] = (2.5, 1.0),
        radius: float = 0.7,
        period: float = 30.0,
        phase: float = 0.0,
        clockwise: bool = False,
        heading: str = "path",
        theta: float = 0.0,
    ) -> None:
        super().__init__(heading, theta)
        self.center = finite_vector("center [m]", center, 2)
        self.radius = positive("radius [m]", radius)
        self.period = _period(period)
        self.phase = finite_float("phase [rad]", phase)
        if not isinstance(clockwise, (bool, np.bool_)):
            raise ConfigError(f"clockwise must be true or false, got {clockwise!r}")
        self.direction = -1.0 if clockwise else 1.0
        self.omega = self.direction * 2.0 * math.pi / self.period
        self._duration = self.period

    def _position(self, t: np.ndarray) -> np.ndarray:
        a = self.phase + self.omega * t
        return self.center + self.radius * np.column_stack([np.cos(a), np.sin(a)])

    def _path_heading(self, t: np.ndarray) -> np.ndarray:
        return self.phase + self.omega * t + self.direction * 0.5 * math.pi


class Waypoints(_Base):
    """Piecewise-linear path through ``points`` at a constant ``speed``; holds the last point afterwards.

    Args:
        points: (x, y) waypoints in [m], at least two, consecutive ones distinct.
        speed: Travel speed in [m/s].
        heading: "path" (segment direction, turned through corners at ``turn_rate``) or "constant".
        theta: Constant heading in [rad].
        turn_rate: Heading rate through a corner in [rad/s] (``heading="path"``).
    """

    def __init__(
        self,
        points: Sequence[Sequence[float]] = ((1.0, 0.5), (4.0, 0.5), (4.0, 1.5), (1.0, 1.5), (1.0, 0.5)),
        speed: float = 0.2,
        heading: str = "path",
        theta: float = 0.0,
        turn_rate: float = 0.4,
    ) -> None:
        super().__init__(heading, theta)
        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"points must be a list of (x, y) pairs in [m], got {points!r}") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ConfigError(f"points must be at least two (x, y) pairs in [m], got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ConfigError("points must be finite")
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 1e-9):
            bad = int(np.argmin(lengths))
            raise ConfigError(f"points[{bad}] and points[{bad + 1}] must differ (zero-length segment)")
        self.points = pts
        self.speed = positive("speed [m/s]", speed)
        self.turn_rate = positive("turn_rate [rad/s]", turn_rate)
        self._lengths = lengths
        self._dir = seg / lengths[:, None]
        self._t_nodes = np.concatenate(([0.0], np.cumsum(lengths) / self.speed))
        self._duration = float(self._t_nodes[-1])
        # Segment headings, unwrapped so each corner turns the short way.
        self._seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))

    def _position(self, t: np.ndarray) -> np.ndarray:
        tc = np.clip(t, 0.0, self._duration)
        x = np.interp(tc, self._t_nodes, self.points[:, 0])
        y = np.interp(tc, self._t_nodes, self.points[:, 1])
        return np.column_stack([x, y])

    def _path_heading(self, t: np.ndarray) -> np.ndarray:
        seg = np.clip(np.searchsorted(self._t_nodes, t, side="right") - 1, 0, len(self._lengths) - 1)
        theta = self._seg_heading[seg].copy()
        # Blend each corner c (between segments c-1 and c) linearly over |Δθ| / turn_rate, centred on it.
        for c in range(1, len(self._lengths)):
            d = self._seg_heading[c] - self._seg_heading[c - 1]
            half = 0.5 * abs(d) / self.turn_rate
            if half == 0.0:
                continue
            tc = self._t_nodes[c]
            near = np.abs(t - tc) < half
            theta[near] = self._seg_heading[c - 1] + d * (t[near] - (tc - half)) / (2.0 * half)
        return theta


class Line(Waypoints):
    """Straight line from ``start`` to ``end`` at ``speed``; holds ``end`` afterwards.

    Args:
        start: (x, y) in [m].
        end: (x, y) in [m], different from ``start``.
        speed: Travel speed in [m/s].
        heading: "path" (along the line) or "constant".
        theta: Constant heading in [rad].
    """

    def __init__(
        self,
        start: Sequence[float] = (1.0, 1.0),
        end: Sequence[float] = (4.0, 1.0),
        speed: float = 0.2,
        heading: str = "path",
        theta: float = 0.0,
    ) -> None:
        start_v = finite_vector("start [m]", start, 2)
        end_v = finite_vector("end [m]", end, 2)
        if np.allclose(start_v, end_v):
            raise ConfigError(f"end must differ from start = {start_v.tolist()} [m]")
        super().__init__(points=(start_v, end_v), speed=speed, heading=heading, theta=theta)


_CLASSES: dict[str, type[_Base]] = {
    "lemniscate": Lemniscate,
    "circle": Circle,
    "line": Line,
    "waypoints": Waypoints,
}


def make_reference(name: str, **kwargs: Any) -> Reference:
    """The reference called ``name`` (one of :data:`REFERENCES`) with its keyword options."""
    choice("trajectory", name, REFERENCES)
    cls = _CLASSES[name]

    valid = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ConfigError(f"unknown option(s) {', '.join(unknown)} for {name}; valid: {', '.join(valid)}")
    return cls(**kwargs)
