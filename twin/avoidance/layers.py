"""Obstacle avoidance in the closed loop (paper Fig. 1): the layers `build` puts around the MPC and the
robot when ``[avoidance] mode`` is not ``off``, and the world's outcome in the summary.

- `StopLayer` (every mode, between the MPC and J): every PID period it turns the range sensors into
  obstacle points in the robot frame and lets `twin.avoidance.StopAndResume` scale the commanded
  translation so the robot stops before contact and resumes when clear. In ``stop`` mode this is the
  behaviour (the lab's collision program); in ``mpc`` and ``replan`` it is the last line of defence, and a
  test that the robot passes "without stopping" checks that it never fired. While stopped the reference
  clock waits (`PausedReference`), so the robot resumes where it stopped instead of chasing a reference
  that went on, and the run is extended by the pause (at most ``avoidance.max_pause``).
- `ObstacleMPC` (``mpc``): each MPC step, half-planes ``n·p ≤ d`` (`twin.avoidance.obstacle_half_planes`)
  keep a disc of radius body + ``margin`` around every predicted position off the map's static footprints
  and off the sensed points that are not on the map (moving obstacles, other robots, unmapped boxes). They
  are linearised about the previous solved prediction shifted by one step (the reference window on the
  first step), which that plan satisfied, so the QP stays feasible as the robot slides along an obstacle.
  If OSQP still reports no solution, the step is solved again with each half-plane relaxed to pass
  through its linearisation point (the prediction may then get no closer, never through), then without
  the rows of sensed points (a moving obstacle that came closer than the margin: the stop layer guards
  it), then without half-planes; only if all fail does the MPC's own fallback act (shifted plan, then a
  controlled stop). An unsolved QP is never applied.
- `ReplanHook` (``replan``): before each MPC step, `twin.avoidance.Replanner` watches the path ahead
  against the sensed points and, when blocked, plans again from the current pose; the new plan replaces
  the reference. With no path it holds the robot where it is (fail safe) and tries again next step.
- `WorldMonitor` (any run with a world): the summary's ``collisions`` (onsets of contact between the
  robot body and the world, counted by the twin every PID period), ``min_clearance`` [m] (body to the
  nearest static or moving footprint, ground truth at every sample), ``reached_goal``, ``time_to_goal``
  [s], ``goal_error`` [m] (see `goal_report`), ``stops`` (stop-layer stops) and ``replans``.

A planned run's goal is judged on the true position averaged over `GOAL_WINDOW` s (the settle it ends
with, the reference standing on the goal; other references, which need not stop at their end, on the
last sample): with the paper's injected error (±5 cm per axis, new each MPC step) and R = 0 the MPC
chases each step's error, so single samples of the truth scatter by up to 7 cm around where the
controller holds the robot (the lab task with the paper's error: last sample 5.4 cm off, the mean of its
last 2 s 2.2 cm); the mean over the window's four MPC steps halves that scatter and shows where the
robot stands.

Sensed points come from the robot's own readings: the nine IR sensors (readings below 0.35 m; the twin
reads 0.41 m with nothing in range) and, with ``sensors = "laser"``/``"both"``, the laser scanner of a
simulated plant (`twin.robot.sim.Twin.scan`, every MPC step for the MPC and the replanner, not every PID
period;
the stop layer always uses the IR sensors, every PID period).
World points use the pose the MPC was given (the estimate) for ``mpc``, and the robot's best pose
(ground truth on the twin, else its odometry) for ``replan``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from twin.avoidance import (
    Replanner,
    StopAndResume,
    StopConfig,
    ir_points_local,
    obstacle_half_planes,
    thin,
    to_local,
    to_world,
)
from twin.params import ROBOTINO4
from twin.planning.references import GOAL_WINDOW

MAP_TOLERANCE = 0.1
"""Sensed points within this of a mapped footprint [m] are the map's (the MPC has those already)."""


class PausedReference:
    """A reference whose clock waits while the robot is stopped: ``sample(t) = inner.sample(t - delay)``.

    ``delay`` [s] grows by the time the stop layer holds the robot; `switch` replaces the inner reference
    (a replanned path, already started at its loop time) and clears the delay.
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.delay = 0.0

    @property
    def duration(self) -> float:
        return float(self.inner.duration) + self.delay

    @property
    def initial_pose(self) -> np.ndarray:
        return self.inner.initial_pose

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        return self.inner.sample(np.asarray(t, dtype=float) - self.delay)

    def final_pose(self) -> np.ndarray:
        """Where the reference ends (x, y [m], θ [rad])."""
        return self.sample(np.array([self.duration]))[0]

    def switch(self, inner: Any) -> None:
        self.inner = inner
        self.delay = 0.0


class HoldReference:
    """Stay at ``pose`` from loop time ``t0`` on (what to track when no path exists)."""

    def __init__(self, pose: np.ndarray, t0: float) -> None:
        self.pose = np.asarray(pose, dtype=float).copy()
        self.t0 = float(t0)

    @property
    def duration(self) -> float:
        return self.t0

    @property
    def initial_pose(self) -> np.ndarray:
        return self.pose.copy()

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        return np.tile(self.pose, (np.atleast_1d(t).size, 1))


def _plant(robot: Any) -> Any:
    return getattr(robot, "plant", None)


class Sensing:
    """The robot's range readings as obstacle points (robot frame) for the avoidance layers."""

    def __init__(self, robot: Any, sensors: str = "ir", params=ROBOTINO4) -> None:
        self.robot = robot
        self.params = params
        self.use_ir = sensors in ("ir", "both")
        plant = _plant(robot)
        self.use_laser = sensors in ("laser", "both") and plant is not None and hasattr(plant, "scan")
        self.wants_laser = sensors in ("laser", "both")

    def ir_local(self, always: bool = False) -> np.ndarray:
        """IR hits (M, 2) [m] in the robot frame (``always``: even when the layers use only the laser)."""
        if not (self.use_ir or always):
            return np.zeros((0, 2))
        plant = _plant(self.robot)
        d = plant.distances() if plant is not None else self.robot.read().distances
        return ir_points_local(d, self.params) if d is not None else np.zeros((0, 2))

    def local(self, laser: bool = True) -> np.ndarray:
        """IR (and, with ``laser``, laser) hits in the robot frame (M, 2) [m]."""
        pts = self.ir_local()
        if laser and self.use_laser:
            scan = _plant(self.robot).scan()
            lp = to_local(scan.points(), self._pose_of_plant())
            pts = np.vstack([pts, thin(lp)])
        return pts

    def _pose_of_plant(self) -> np.ndarray:
        return _plant(self.robot).pose().as_array()

    def world(self, pose: np.ndarray) -> np.ndarray:
        """Every hit in the world frame (M, 2) [m], placed with ``pose`` (x, y, θ)."""
        return to_world(self.local(laser=True), pose)


class StopLayer:
    """The robot behind a stop-and-resume filter, run every PID period (see the module doc).

    It has the robot's face (``command``, ``advance``, ``read``...); everything else passes through to
    ``wrapped``.
    """

    def __init__(self, robot: Any, sensing: Sensing, pid_period: float, config: StopConfig | None = None,
                 reference: PausedReference | None = None) -> None:
        self.wrapped = robot
        self.sensing = sensing
        self.pid_period = float(pid_period)
        self.filter = StopAndResume(config)
        self.reference = reference
        self._u = np.zeros(3)
        self.stopped_time = 0.0
        self.capabilities = robot.capabilities

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["wrapped"], name)

    @property
    def stops(self) -> int:
        return self.filter.stops

    def reset(self, pose) -> None:
        self.wrapped.reset(pose)
        self.filter.reset()
        self._u = np.zeros(3)
        self.stopped_time = 0.0

    def command(self, twist: np.ndarray) -> None:
        self._u = np.asarray(twist, dtype=float).copy()
        self.wrapped.command(self._u)

    def stop(self) -> None:
        self._u = np.zeros(3)
        self.wrapped.stop()

    def advance(self, duration: float) -> None:
        n = max(1, round(duration / self.pid_period))
        plant = _plant(self.wrapped)
        for _ in range(n):
            measured = plant.twist() if plant is not None and hasattr(plant, "twist") else None
            dec = self.filter(self.wrapped.time(), self._u, self.sensing.ir_local(always=True), measured)
            self.wrapped.command(dec.twist)
            self.wrapped.advance(self.pid_period)
            if dec.stopped:
                self.stopped_time += self.pid_period
                if self.reference is not None:
                    self.reference.delay += self.pid_period


class ObstacleMPC:
    """An MPC (with ``half_plane_slots``) whose half-planes are rebuilt every step; see the module doc."""

    def __init__(self, mpc: Any, footprints: list, sensing: Sensing | None, slots: int, margin: float,
                 reach: float, radius: float = ROBOTINO4.body_radius) -> None:
        self.inner = mpc
        self.footprints = [g.convex_hull for g in footprints]
        self._map = shapely.union_all(footprints) if footprints else None
        if self._map is not None:
            shapely.prepare(self._map)
        self.sensing = sensing
        self.slots, self.margin, self.reach, self.radius = int(slots), float(margin), float(reach), radius
        self._predicted: np.ndarray | None = None
        self.relaxed: dict[int, int] = {}
        """Steps solved only at relaxation level 2 (rows through the linearisation points), 3 (without
        the sensed points' rows) or 4 (without half-planes), by level."""
        self.active_rows = 0
        """Half-plane rows in use over the run (summed over steps)."""

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        self._predicted = None
        self.inner.reset(u_prev)

    def hits(self, pose: np.ndarray) -> np.ndarray:
        """Sensed points (world frame) that are not on the map."""
        if self.sensing is None:
            return np.zeros((0, 2))
        p = self.sensing.world(pose)
        if len(p) and self._map is not None:
            p = p[shapely.distance(self._map, shapely.points(p)) > MAP_TOLERANCE]
        return p

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> Any:
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        if self._predicted is not None and np.all(np.isfinite(x0)):
            pred = self._predicted
            at = np.vstack([pred[2:, :2], pred[-1:, :2]])  # last solved plan, one step on
        else:
            at = x_ref[:, :2].copy()
        if not (np.all(np.isfinite(at)) and np.all(np.isfinite(x0))):
            return self.inner.solve(x0, x_ref, u_prev)  # the MPC's own fallback handles it
        hits = self.hits(x0)
        hp = obstacle_half_planes(at, self.footprints, hits, slots=self.slots, radius=self.radius,
                                  margin=self.margin, reach=self.reach)
        self.active_rows += int(hp.active.sum())
        self.inner.set_half_planes(hp.normals, hp.offsets)
        res = self.inner.solve(x0, x_ref, u_prev)
        if res.solved or not hp.active.any():
            self._keep(res)
            return res
        # (2) every row through its linearisation point; (3) without the sensed points' rows (the stop
        # layer guards those); (4) without half-planes (the stop layer guards everything)
        through = np.einsum("hkj,hj->hk", hp.normals, at)
        relaxed = np.where(hp.active, np.maximum(hp.offsets, through), hp.offsets)
        sensed = hp.source >= len(self.footprints)
        unused = np.broadcast_to(np.array([1.0, 0.0]), hp.normals.shape)
        pad = at[:, 0:1] + 1000.0 + np.zeros_like(relaxed)
        tries = [(hp.normals, relaxed),
                 (np.where(sensed[..., None], unused, hp.normals), np.where(sensed, pad, relaxed)),
                 None]
        for level, attempt in enumerate(tries, start=2):
            if attempt is None:
                self.inner.clear_half_planes()
            else:
                self.inner.set_half_planes(*attempt)
            res = self.inner.solve(x0, x_ref, u_prev)
            if res.solved:
                self.relaxed[level] = self.relaxed.get(level, 0) + 1
                break
        self._keep(res)
        return res

    def _keep(self, res: Any) -> None:
        if res.solved:
            self._predicted = np.asarray(res.predicted, dtype=float)


class ReplanHook:
    """Before each MPC step: replan when the path ahead is blocked (see the module doc)."""

    def __init__(self, replanner: Replanner, reference: PausedReference, sensing: Sensing) -> None:
        self.replanner = replanner
        self.reference = reference
        self.sensing = sensing
        self.failures = 0
        self.last_reason = ""

    def before_step(self, exp: Any) -> None:
        r = exp.robot.read()
        pose = (r.truth or r.odometry).as_array()
        res = self.replanner.update(exp.t, pose, self.reference, self.sensing.world(pose))
        if not res.blocked:
            return
        if res.reference is None:
            self.failures += 1
            self.last_reason = res.reason
            if not isinstance(self.reference.inner, HoldReference):
                self.reference.switch(HoldReference(pose, exp.t))
            return
        self.reference.switch(res.reference)


class AvoidanceLayers:
    """What `build` attached: the hooks the experiment calls before and after each MPC step."""

    def __init__(self, mode: str, reference: PausedReference, stop: StopLayer | None,
                 mpc: ObstacleMPC | None, replan: ReplanHook | None, base_steps: int, max_extra_steps: int,
                 settle: float = 0.0) -> None:
        self.mode = mode
        self.reference = reference
        self.stop = stop
        self.mpc = mpc
        self.replan = replan
        self.base_steps = base_steps
        self.max_steps = base_steps + max_extra_steps
        self.settle = settle

    def before_step(self, exp: Any) -> None:
        if self.replan is not None:
            self.replan.before_step(exp)

    def after_step(self, exp: Any) -> None:
        # the run lasts as long as the (paused, replanned) reference plus the settling time, within bounds
        need = math.ceil((self.reference.duration + self.settle) / exp.ts - 1e-9)
        exp.n_steps = int(min(self.max_steps, max(self.base_steps, need)))

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "mode": self.mode,
            "stops": self.stop.stops if self.stop is not None else 0,
            "stopped_time": self.stop.stopped_time if self.stop is not None else 0.0,
            "reference_delay": self.reference.delay,
        }
        if self.mpc is not None:
            out["mpc_relaxed_steps"] = {f"level{k}": v for k, v in sorted(self.mpc.relaxed.items())}
            out["half_plane_rows"] = self.mpc.active_rows
        if self.replan is not None:
            out["replans"] = self.replan.replanner.replans
            out["replan_failures"] = self.replan.failures
        return out


class WorldMonitor:
    """Observer of a run in a world: clearance, contacts and the goal (see the module doc)."""

    reads = frozenset({"truth"})
    """What it reads of the robot each sample."""

    def __init__(self, world: Any, plant: Any, goal_tolerance: float,
                 radius: float = ROBOTINO4.body_radius, goal_window: float = 0.0) -> None:
        self.world = world
        self.plant = plant
        self.tol = goal_tolerance
        self.goal_window = goal_window
        self.radius = radius
        self._static = world.static_union() if world.footprints() else None
        if self._static is not None:
            shapely.prepare(self._static)
        self._dynamic = bool(world.moving or world.robots)
        self.min_clearance = math.inf
        self.warnings: list[str] = []
        self.t: list[float] = []
        self.xy: list[tuple[float, float]] = []

    def check_reference(self, reference: Any, duration: float, dt: float) -> None:
        """Sample ``reference`` every ``dt`` [s] over ``duration`` [s]; if the robot body following it
        would overlap a wall or an obstacle, keep one line saying where (``warnings`` in the report)."""
        t = np.arange(0.0, duration + 0.5 * dt, dt)
        hit = self.world.path_hits(reference.sample(t)[:, :2], self.radius)
        if hit is not None:
            from twin.worlds.world import _describe

            k, i, overlap = hit
            self.warnings.append(
                f"the reference passes through {_describe(self.world, i)} from t = {t[k]:.2f} s (the robot "
                f"body following it would overlap it by up to {overlap * 100:.1f} cm)"
            )

    def clearance(self, x: float, y: float, t: float) -> float:
        """Body (radius) to the nearest footprint at time ``t`` [m]; negative when overlapping."""
        pt = shapely.Point(x, y)
        d = self._static.distance(pt) if self._static is not None else math.inf
        if self._dynamic:
            for g in self.world.dynamic_footprints(t):
                d = min(d, g.distance(pt))
        return d - self.radius

    def on_sample(self, s: Any) -> None:
        tr = s.readings.truth
        if tr is None:
            return
        self.min_clearance = min(self.min_clearance, self.clearance(tr.x, tr.y, s.t))
        self.t.append(s.t)
        self.xy.append((tr.x, tr.y))

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        pass

    def report(self, goal: np.ndarray | None) -> dict[str, Any]:
        out: dict[str, Any] = {
            "world": self.world.name,
            "collisions": int(getattr(self.plant, "contact_onsets", 0)),
            "contact_steps": int(getattr(self.plant, "contact_steps", 0)),
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "world_warnings": list(self.warnings),
        }
        out.update(
            goal_report(np.array(self.t), np.array(self.xy).reshape(-1, 2), goal, self.tol, self.goal_window)
        )
        return out


def window_mean(t: np.ndarray, xy: np.ndarray, window: float) -> np.ndarray:
    """For each sample i the mean of ``xy`` (N, 2) over the samples with t in [t_i − window, t_i]."""
    c = np.vstack([np.zeros((1, xy.shape[1])), np.cumsum(xy, axis=0)])
    lo = np.searchsorted(t, t - window - 1e-9, side="left")
    hi = np.arange(1, len(t) + 1)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def goal_report(
    t: np.ndarray, xy: np.ndarray, goal: np.ndarray | None, tol: float, window: float = GOAL_WINDOW
) -> dict[str, Any]:
    """The goal judged on the true position averaged over the last ``window`` [s] (module doc; 0: each
    sample alone, for a reference that does not stand still at its end):
    ``reached_goal`` (that mean within ``tol`` [m] of ``goal`` at the end), ``goal_error`` [m] (its
    distance), ``time_to_goal`` [s] (first time from which the mean over the preceding ``window`` stays
    within ``tol`` to the end; it lags the robot by about ``window`` / 2), ``final_goal_error`` [m] (the
    last sample's distance) and ``goal`` itself."""
    if goal is None or len(t) == 0:
        return {"goal": None, "reached_goal": None, "time_to_goal": None}
    mean = window_mean(t, xy, window)
    err = np.hypot(mean[:, 0] - goal[0], mean[:, 1] - goal[1])
    inside = err <= tol
    reached = bool(inside[-1])
    t_goal = None
    if reached:
        out_idx = np.flatnonzero(~inside)
        first = out_idx[-1] + 1 if out_idx.size else 0
        t_goal = float(t[first])
    last = float(np.hypot(xy[-1, 0] - goal[0], xy[-1, 1] - goal[1]))
    return {"goal": [float(v) for v in goal], "reached_goal": reached, "time_to_goal": t_goal,
            "goal_error": float(err[-1]), "goal_window": window, "goal_tolerance": tol,
            "final_goal_error": last}
