"""Several robots in one experiment: N full control stacks on N Robotinos in one physics.

A team configuration is today's experiment tables plus one ``[[robots]]`` table per robot (``name``,
``role`` and any of today's tables, merged over the shared ones: its own start pose, reference or goal,
robot parameters, faults) and an optional ``[scenario]`` table (``kind = "follow" | "rendezvous"`` and its
settings; role ``parked``: the robot stands at its start). Robot i's ``run.seed`` is the shared seed + i
unless its table sets one. `build_team` puts the
robots into one `twin.robot.fleet.Fleet` and builds each one's stack with `twin.experiments.loop.build`
(estimator, MPC, wheel PID, diagnosis, tolerance, avoidance per robot); `Team.step` runs one MPC period of
every robot, their PID periods interleaved (`Experiment.phases`), so the physics steps once per PID period
for all of them.

Scenarios (files under ``twin/assets/scenarios/``, `SCENARIOS`):
    follow      the leader tracks its reference; the follower keeps ``distance`` behind it along the
                leader's own path, from the leader's pose as communicated (``rate`` [Hz], ``latency`` [s],
                the leader's truth plus the configured estimation error), `FollowReference`.
    handover    the ``worker`` drives its planned task; a fault its tolerance judges critical
                (``tolerance.critical_wheels``) brings it to a controlled stop, and the ``standby`` robot,
                waiting at its start, plans from there to the worker's goal around the stopped worker (a
                disc of its body radius on the map, `twin.planning.planner.plan`'s ``extra``) and finishes.
                A command line's ``faults`` replace the worker's only.
    ``cooperative = true`` (any scenario): each robot's MPC keeps off the others' predicted positions
                over its horizon (`CooperativeMPC`), the stop layer (when on) as the safety net.
    rendezvous  every robot drives its planned path to its own goal (transfer pose); the shorter plans
                wait at their start so that all arrive together (`DelayedReference`).
"""

from __future__ import annotations

import copy
import math
import re
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import ConfigError
from twin.experiments.config import ExperimentConfig, load_toml, merge
from twin.schema import set_dotted
from twin.worlds import load_config_world

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "assets" / "scenarios"
SCENARIOS = ("follow", "handover", "rendezvous")
"""The packaged scenarios (`scenario_path`)."""
SCENARIO_KINDS = ("none", *SCENARIOS)
FOLLOW_SETTLE = 5.0
"""Seconds after the start that the follow figures leave out [s] (the follower takes up its distance)."""
END_MARK = "# end of file (twin wrote it whole)\n"
PARKED = "parked"
WORKER, STANDBY = "worker", "standby"
LEADER_SOURCES = ("communicated", "marker")
"""Where a follow scenario's follower takes the leader's pose from (``scenario.leader_source``)."""
LEADER_MARKER = 0
"""Id of the marker on the leader's back in a follow scenario with ``leader_source = "marker"``."""
STILL_SPEED = 0.01
"""Speed [m/s] below which a robot counts as stopped (the handover figures)."""
"""The role of a robot that stands still at its start for the whole run (its wheel PID holds it)."""


@dataclass(frozen=True)
class ScenarioConfig:
    """The ``[scenario]`` table: ``kind``, the follow settings (distance [m], rate [Hz], latency [s], and
    ``leader_source``: the leader's pose as communicated or from the marker on its back)."""

    kind: str = "none"
    distance: float = 0.8
    rate: float = 10.0
    latency: float = 0.05
    cooperative: bool = False
    leader_source: str = "communicated"

    KEYS = ("kind", "distance", "rate", "latency", "cooperative", "leader_source")

    @classmethod
    def of(cls, table: Mapping[str, Any]) -> ScenarioConfig:
        unknown = set(table) - set(cls.KEYS)
        if unknown:
            raise ConfigError(f"unknown key scenario.{sorted(unknown)[0]} (valid: {', '.join(cls.KEYS)})")
        source = table.get("leader_source", "communicated")
        if source not in LEADER_SOURCES:
            raise ConfigError(
                f"scenario.leader_source must be one of {', '.join(LEADER_SOURCES)}, got {source!r}"
            )
        coop = table.get("cooperative", False)
        if not isinstance(coop, bool):
            raise ConfigError(f"scenario.cooperative must be true or false, got {coop!r}")
        kind = table.get("kind", "none")
        if kind not in SCENARIO_KINDS:
            raise ConfigError(f"scenario.kind must be one of {', '.join(SCENARIO_KINDS)}, got {kind!r}")
        out = cls(
            kind, *(float(table.get(k, getattr(cls, k))) for k in ("distance", "rate", "latency")), coop,
            source,
        )
        for name, lo, hi in (("distance", 0.3, 10.0), ("rate", 0.1, 1000.0), ("latency", 0.0, 5.0)):
            v = getattr(out, name)
            if not lo <= v <= hi:
                raise ConfigError(f"scenario.{name} must be in [{lo:g}, {hi:g}], got {v!r}")
        return out


ROBOT_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
"""A team robot's name: its run folder ``robots/<name>/``, its rerun entity and its MuJoCo name prefix."""


@dataclass(frozen=True)
class TeamMember:
    """One robot of a team: its name, role and whole experiment configuration."""

    name: str
    role: str
    config: ExperimentConfig


@dataclass(frozen=True)
class TeamConfig:
    """A validated team configuration (see the module docstring); ``data`` reruns it (`to_toml`)."""

    members: tuple[TeamMember, ...]
    scenario: ScenarioConfig
    data: dict[str, Any] = field(repr=False)

    def to_toml(self) -> str:
        """TOML text that `load_team` reads back into the same team, ending with the end-of-file mark."""
        import tomli_w

        return tomli_w.dumps(self.data) + END_MARK


def is_team(data: Mapping[str, Any]) -> bool:
    """True when configuration data describes several robots (a ``robots`` or ``scenario`` table)."""
    return "robots" in data or "scenario" in data


def scenario_path(name: str) -> Path:
    """The file of the packaged scenario ``name``."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; scenarios: {', '.join(SCENARIOS)}")
    return SCENARIO_DIR / f"{name}.toml"


def team_config(data: Mapping[str, Any], overrides: Mapping[str, Any] | None = None) -> TeamConfig:
    """``data`` (a team TOML's tables) with dotted ``overrides`` on every robot, validated."""
    data = copy.deepcopy(dict(data))
    robots = data.pop("robots", None)
    table = dict(data.pop("scenario", {}) or {})
    overrides = dict(overrides or {})
    for key in [k for k in overrides if k.startswith("scenario.")]:  # --set scenario.KEY=VALUE
        value = overrides.pop(key)
        if value is not None:
            table[key.removeprefix("scenario.")] = value
    scenario = ScenarioConfig.of(table)
    if not isinstance(robots, list) or not 1 <= len(robots) <= 16:
        raise ConfigError("a team configuration needs 1 to 16 [[robots]] tables")
    for key, value in (overrides or {}).items():
        if value is not None and not (key == "faults" and scenario.kind == "handover"):
            set_dotted(data, key, value)
    ExperimentConfig.from_dict(data)  # the shared tables on their own: errors name their keys
    members = []
    for i, r in enumerate(robots):
        if not isinstance(r, Mapping) or not isinstance(r.get("name"), str):
            raise ConfigError(f"robots[{i}] must be a table with a name")
        if not ROBOT_NAME.fullmatch(r["name"]):
            raise ConfigError(
                f"robots[{i}].name must be 1-32 letters, digits, '_' or '-' starting with a letter "
                f"(a folder, a rerun entity and a MuJoCo prefix), got {r['name']!r}"
            )
        if any(m.name == r["name"] for m in members):
            raise ConfigError(f"robots[{i}].name {r['name']!r} is taken by another robot")
        own = {k: v for k, v in r.items() if k not in ("name", "role")}
        merged = merge(data, own)
        if "seed" not in own.get("run", {}):
            merged.setdefault("run", {})["seed"] = int(merged.get("run", {}).get("seed", 0)) + i
        for key, value in (overrides or {}).items():  # the command line wins over a robot's table
            worker_only = key == "faults" and scenario.kind == "handover"
            if value is not None and key != "run.seed" and not (worker_only and r.get("role") != WORKER):
                set_dotted(merged, key, value)
        try:
            cfg = ExperimentConfig.from_dict(merged)
        except ConfigError as e:
            raise ConfigError(f"robots[{i}] ({r['name']}): {e}") from None
        members.append(TeamMember(r["name"], str(r.get("role", "")), cfg))
    first = members[0].config
    for m in members[1:]:
        if (m.config.controller.ts, m.config.pid_period) != (first.controller.ts, first.pid_period):
            raise ConfigError(
                f"robot {m.name!r}: every robot of a team runs the same controller.ts and pid.period"
            )
        if m.config.world != first.world:
            raise ConfigError(f"robot {m.name!r}: the robots of a team share one world")
        if m.config.robot.plant != "twin":
            raise ConfigError(f"robot {m.name!r}: a team runs on the twin plant (robot.plant = 'twin')")
    if scenario.kind == "follow":
        roles = [m.role for m in members]
        if sorted(roles) != ["follower", "leader"]:
            raise ConfigError(
                f"scenario follow needs one robot with role 'leader' and one 'follower', got {roles}"
            )
    if scenario.kind == "handover":
        roles = sorted(m.role for m in members)
        if roles != [STANDBY, WORKER]:
            raise ConfigError(
                f"scenario handover needs one robot with role 'worker' and one 'standby', got {roles}"
            )
        for m in members:
            if m.config.reference.kind != "plan" or m.config.reference.goal is None:
                raise ConfigError(
                    f"scenario handover: robot {m.name!r} needs reference.kind = 'plan' and a goal"
                )
    if overrides and "faults" in overrides and scenario.kind == "handover":  # what reruns it: in the worker
        robots = copy.deepcopy(robots)
        for r in robots:
            if r.get("role") == WORKER:
                r["faults"] = copy.deepcopy(overrides["faults"])
    out = dict(data, robots=robots)
    if scenario.kind != "none" or "scenario" in data:
        out["scenario"] = {k: getattr(scenario, k) for k in ScenarioConfig.KEYS}
    return TeamConfig(tuple(members), scenario, out)


def load_team(path: str | Path, overrides: Mapping[str, Any] | None = None) -> TeamConfig:
    """The team configuration in the TOML file ``path``."""
    try:
        return team_config(load_toml(path), overrides)
    except ConfigError as e:
        raise ConfigError(f"{Path(path).name}: {e}") from None


# ----------------------------------------------------------------------------------------- references
class DelayedReference:
    """``inner`` held at its start for ``delay`` [s], then played as it is."""

    def __init__(self, inner: Any, delay: float) -> None:
        self.inner, self.delay = inner, float(delay)
        self.duration = float(inner.duration) + self.delay
        self.initial_pose = inner.initial_pose
        self.goal = getattr(inner, "goal", None)

    def sample(self, t: np.ndarray) -> np.ndarray:
        return self.inner.sample(np.maximum(np.asarray(t, dtype=float) - self.delay, 0.0))


class HoldReference:
    """Stands at ``pose`` for ``duration`` [s] (a robot waiting for its task)."""

    def __init__(self, pose: np.ndarray, duration: float) -> None:
        self.initial_pose = np.asarray(pose, dtype=float)
        self.duration = float(duration)

    def sample(self, t: np.ndarray) -> np.ndarray:
        return np.tile(self.initial_pose, (len(np.atleast_1d(t)), 1))


TRAIL_SPACING = 4.0
"""Spacing of the follower's trail points, in units of the messages' position error bound [-] (0.2 m with
the paper's ±5 cm; every message its own point without an error). Each point is the mean (pose and time)
of the leader's messages since the last one: taken one by one, the paper's ±5 cm in every 10 Hz message
adds about twice the path's own length to the trail at the lemniscate's 0.3 m/s, so 0.8 m "along the
trail" came to 0.45 m behind the leader in truth, and the follower ran into it."""


class FollowReference:
    """The point ``distance`` [m] behind the leader along the leader's own path (see `follow`).

    The leader's poses arrive as messages (`on_sample` of an observer on the leader's experiment: its
    truth plus the estimation error, every 1 / ``rate`` s, ``latency`` s late); the trail starts with the
    straight segment from the follower's start to the leader's. A query beyond what has arrived
    extrapolates along the trail's end at the leader's last speed.
    """

    reads = frozenset({"truth"})

    def __init__(
        self, start: np.ndarray, leader_start: np.ndarray, duration: float, s: ScenarioConfig, noise: Any
    ) -> None:
        self.distance, self.period, self.latency = s.distance, 1.0 / s.rate, s.latency
        self.duration = float(duration)
        self.initial_pose = np.asarray(start, dtype=float)
        self._noise = noise
        self._pending: list[tuple[float, np.ndarray]] = []
        self._pts = [self.initial_pose.copy(), np.asarray(leader_start, dtype=float).copy()]
        self._s = [0.0, float(np.hypot(*(self._pts[1][:2] - self._pts[0][:2])))]
        self._t_last = 0.0
        self._speed = 0.0
        self._group: list[tuple[float, np.ndarray]] = []
        bound = getattr(noise, "bound", None)
        self.spacing = TRAIL_SPACING * float(max(bound[:2])) if bound is not None else 0.0
        """Trail point spacing [m] (`TRAIL_SPACING`)."""
        self._next_send = 0.0
        self._now = 0.0

    # the leader's side: observer of its experiment
    def on_sample(self, sample: Any) -> None:
        t = sample.t
        self._now = t
        if t + 1e-9 >= self._next_send and sample.readings.truth is not None:
            pose = self._noise.estimate(sample.readings.truth.as_array(), np.zeros(3)).pose
            self._pending.append((t, pose))
            self._next_send += self.period
        while self._pending and self._pending[0][0] + self.latency <= t + 1e-9:
            self._arrive(*self._pending.pop(0))

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        pass

    def _arrive(self, t: float, pose: np.ndarray) -> None:
        """A message on the trail: averaged with the others since the last trail point until their mean
        is `spacing` from it, then the mean (at their mean time) is the next point."""
        self._group.append((t, np.asarray(pose, dtype=float)))
        times = np.array([g[0] for g in self._group])
        poses = np.array([g[1] for g in self._group])
        poses[:, 2] = np.unwrap(np.concatenate(([self._pts[-1][2]], poses[:, 2])))[1:]
        tm, pm = float(times.mean()), poses.mean(axis=0)
        step = float(np.hypot(*(pm[:2] - self._pts[-1][:2])))
        if tm > self._t_last and (len(self._group) >= 3 or step >= self.spacing):
            self._speed = step / (tm - self._t_last) if self._t_last > 0 else 0.0  # 0 once the leader stops
        if step >= self.spacing:
            self._pts.append(pm)
            self._s.append(self._s[-1] + step)
            self._t_last = tm
            self._group = []

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        pts, s = np.array(self._pts), np.array(self._s)
        target = s[-1] + self._speed * (t - self._t_last) - self.distance
        target = np.maximum(target, 0.0)
        out = np.empty((len(t), 3))
        out[:, 0] = np.interp(target, s, pts[:, 0])
        out[:, 1] = np.interp(target, s, pts[:, 1])
        out[:, 2] = np.interp(target, s, np.unwrap(pts[:, 2]))
        beyond = target > s[-1]
        if beyond.any():  # along the leader's last heading
            th = pts[-1, 2]
            d = target[beyond] - s[-1]
            out[beyond, 0] += d * math.cos(th)
            out[beyond, 1] += d * math.sin(th)
        return out


class MarkerFollowReference(FollowReference):
    """`FollowReference` with the leader's poses from the follower's own camera (``leader_source =
    "marker"``): an observer of the follower's experiment that renders the follower's camera in the
    fleet's model every 1 / `twin.params.MARKERS` ``fix_rate`` s, finds the leader by the marker on its
    back (`twin.estimation.follow.LeaderTracker`) and, the detection's latency later, puts the leader's
    pose (the follower's own pose then composed with the relative fix) on the trail. The follower's pose
    is what the robot itself has, never the truth: the trail is kept in its odometry's frame (smooth: a
    localisation that jumps by its error every MPC step would shake the trail and its speed), and handed
    out in the frame of its estimate, through the estimate its MPC last saw and the odometry then
    (`to_estimate`), as a robot tracks locally in its odometry and globally in its map. ``fixes`` and
    ``frames`` count what it saw."""

    reads = frozenset({"odometry"})

    def __init__(self, start: np.ndarray, leader_start: np.ndarray, duration: float, s: ScenarioConfig,
                 fleet: Any, follower: str, leader_radius: float, params: Any) -> None:  # fmt: skip
        import copy as _copy

        import mujoco

        from twin.estimation.follow import LeaderTracker
        from twin.params import MARKERS
        from twin.robot.camera import CAMERA, HIDDEN, CameraRenderer, RenderError
        from twin.robot.fleet import BACK_MARKER_RAISE

        super().__init__(start, leader_start, duration, s, None)
        self.period, self.latency = 1.0 / MARKERS.fix_rate, MARKERS.latency
        self.tracker = LeaderTracker(LEADER_MARKER, leader_radius, params, raise_by=BACK_MARKER_RAISE)
        model = _copy.copy(fleet.model)
        for name in HIDDEN:  # the follower's own heading mark, in front of its lens
            if (g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{follower}/{name}")) >= 0:
                model.geom_rgba[g, 3] = 0.0
        self.fleet = fleet
        try:
            cam = f"{follower}/{CAMERA}"
            self.renderer = CameraRenderer(model, self.tracker.camera.size, cam, plain=True)
            self.renderer.frame(fleet.data.qpos)
        except RenderError as e:
            raise ConfigError(
                f"scenario.leader_source = 'marker' renders the follower's camera: {e}"
            ) from None
        self.fixes = self.frames = 0
        self._relative: np.ndarray | None = None
        self._anchor: tuple[np.ndarray, np.ndarray] | None = None  # (estimate, odometry) at the last step

    def to_estimate(self) -> np.ndarray:
        """The transform (x, y, θ) from the follower's odometry frame to its estimate's: its MPC's last
        estimate composed with the inverse of the odometry then (identity before the first step: both
        start at the start pose)."""
        from twin.estimation.follow import compose, invert

        if self._anchor is None:
            return np.zeros(3)
        est, odo = self._anchor
        return compose(est, invert(odo))

    def on_sample(self, sample: Any) -> None:
        from twin.estimation.follow import compose

        t = sample.t
        self._now = t
        odo = sample.readings.odometry.as_array()
        if sample.step is not None and np.all(np.isfinite(sample.estimate)):
            self._anchor = (np.asarray(sample.estimate, dtype=float).copy(), odo.copy())
        if t + 1e-9 >= self._next_send:
            d = self.fleet.data
            image = self.renderer.frame(d.qpos, d.mocap_pos, d.mocap_quat)
            self.frames += 1
            rel = self.tracker.relative(image, prior=self._relative)
            self._relative = rel
            if rel is not None:
                self.fixes += 1
                self._pending.append((t, compose(odo, rel)))  # the leader in the odometry's frame
            self._next_send += self.period
        while self._pending and self._pending[0][0] + self.latency <= t + 1e-9:
            self._arrive(*self._pending.pop(0))

    def on_finish(self, experiment: Any) -> None:
        self.renderer.close()

    def sample(self, t: np.ndarray) -> np.ndarray:
        """The trail's point ``distance`` behind the leader, facing the leader's (extrapolated) position:
        the camera keeps the marker in view where the lemniscate turns the trail's heading by more than
        the camera's half field of view over ``distance``."""
        out = super().sample(t)
        t = np.atleast_1d(np.asarray(t, dtype=float))
        last = self._pts[-1]
        ahead = self._speed * (t - self._t_last)
        lx, ly = last[0] + ahead * math.cos(last[2]), last[1] + ahead * math.sin(last[2])
        face = np.arctan2(ly - out[:, 1], lx - out[:, 0])
        out[:, 2] += (face - out[:, 2] + math.pi) % (2 * math.pi) - math.pi
        tx, ty, tth = self.to_estimate()
        c, sn = math.cos(tth), math.sin(tth)
        x, y = out[:, 0].copy(), out[:, 1].copy()
        out[:, 0], out[:, 1], out[:, 2] = tx + c * x - sn * y, ty + sn * x + c * y, out[:, 2] + tth
        return out


COOP_TURN = math.radians(30.0)
"""Angle [rad] by which each robot turns the normal of its half-plane against another robot (towards
its left, a right-hand rule): two robots head-on then both give way to their right instead of stopping
nose to nose on the plane between them (the two rows stay parallel, so they still separate the robots)."""
COOP_REACH = 2.0
"""Distance [m] between predicted positions beyond which another robot adds no row."""


class CooperativeMPC:
    """An MPC that keeps off the other robots' predicted positions (cooperative MPC).

    Each robot posts its predicted positions after every solve on a shared ``board``; before the next
    solve, for every other robot within `COOP_REACH` at horizon step i, the half-plane
    ``n_i · p(i) ≤ n_i · (a_i + b_i) / 2 − (2 r + margin) / 2`` keeps this robot on its side of the plane
    halfway between its own linearisation point ``a_i`` (its last plan one step on) and the other's
    predicted ``b_i``, with ``n_i`` the direction to the other turned by `COOP_TURN`. Both robots keep
    their half of the gap, so predicted bodies stay ``margin`` apart. An infeasible QP is not relaxed: the
    inner MPC's fallback (its last plan shifted, then a controlled stop) moves the robot, which on the
    corridor swap kept the robots apart where relaxing the rows let two of 20 variations touch.
    The inner MPC needs one half-plane slot per other robot (``controller.half_plane_slots``).
    """

    def __init__(
        self, inner: Any, name: str, board: dict[str, tuple[int, np.ndarray]], radius: float, margin: float
    ) -> None:
        self.inner, self.name, self.board = inner, name, board
        self.distance = 2.0 * radius + margin
        self.k = 0
        self._predicted: np.ndarray | None = None
        self.rows = 0
        """Rows in use over the run (summed over steps)."""
        self.fallback_steps = 0
        """Steps whose QP was not solved (the inner MPC's fallback moved the robot)."""

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        self._predicted = None
        self.k = 0
        self.board.pop(self.name, None)
        self.inner.reset(u_prev)

    def _rows(self, at: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hp = len(at)
        others = [(k, p) for n, (k, p) in sorted(self.board.items()) if n != self.name]
        normals = np.tile(np.array([1.0, 0.0]), (hp, max(len(others), 1), 1))
        offsets = at[:, :1] + 1000.0 + np.zeros((hp, normals.shape[1]))  # unused: far beyond
        active = np.zeros(offsets.shape, dtype=bool)
        c, s = math.cos(COOP_TURN), math.sin(COOP_TURN)  # counter-clockwise: the forbidden side turns left
        for j, (k_j, pred) in enumerate(others):
            idx = np.clip(np.arange(1, hp + 1) + (self.k - k_j), 0, len(pred) - 1)
            b = pred[idx]
            d = b - at
            dist = np.hypot(d[:, 0], d[:, 1])
            near = (dist < COOP_REACH) & (dist > 1e-9)
            n = d / np.where(dist > 1e-9, dist, 1.0)[:, None]
            n = np.column_stack([c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1]])
            off = np.einsum("hj,hj->h", n, 0.5 * (at + b)) - 0.5 * self.distance
            normals[near, j] = n[near]
            offsets[near, j] = off[near]
            active[near, j] = True
        return normals, offsets, active

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> Any:
        x_ref = np.asarray(x_ref, dtype=float)
        pred = self._predicted
        at = np.vstack([pred[2:, :2], pred[-1:, :2]]) if pred is not None else x_ref[:, :2].copy()
        normals, offsets, active = self._rows(at)
        self.rows += int(active.sum())
        self.inner.set_half_planes(normals, offsets)
        res = self.inner.solve(x0, x_ref, u_prev)
        if not res.solved:  # the inner MPC's fallback moved (its last plan shifted, then a stop)
            self.fallback_steps += 1
        if res.solved:
            self._predicted = np.asarray(res.predicted, dtype=float)
        if np.all(np.isfinite(res.predicted)):
            self.board[self.name] = (self.k, np.asarray(res.predicted, dtype=float)[:, :2].copy())
        self.k += 1
        return res


# ------------------------------------------------------------------------------------------ the team
class Trace:
    """Observer of one robot: truth and reference at every sample (for the team's summary)."""

    reads = frozenset({"truth"})

    def __init__(self) -> None:
        self.t: list[float] = []
        self.truth: list[np.ndarray] = []
        self.ref: list[np.ndarray] = []
        self.mpc_t: list[float] = []

    def on_sample(self, s: Any) -> None:
        if s.readings.truth is None:
            return
        self.t.append(s.t)
        self.truth.append(s.readings.truth.as_array())
        self.ref.append(np.asarray(s.reference, dtype=float))

    def on_step(self, record: Any) -> None:
        self.mpc_t.append(record.t)

    def on_finish(self, experiment: Any) -> None:
        pass


@dataclass
class Team:
    """N experiments on the N robots of one `twin.robot.fleet.Fleet`, stepped together."""

    config: TeamConfig
    fleet: Any
    experiments: list[Any]
    traces: list[Trace]
    world: Any = None
    follow: FollowReference | None = None
    min_centre_distance: float = math.inf
    robot_contact_onsets: int = 0
    wall: float = 0.0
    handover: dict[str, Any] | None = None
    _touching: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.config.members)

    @property
    def done(self) -> bool:
        return all(e.done for e in self.experiments)

    def step(self) -> None:
        """One MPC period of every robot (a finished robot holds still: its PID keeps it at rest)."""
        gens: list[Iterator[None] | None] = []
        for e in self.experiments:
            gens.append(None if e.done else e.phases())
        n_pid = self.experiments[0].n_pid
        try:
            for _ in range(n_pid):
                for e, g in zip(self.experiments, gens, strict=True):
                    if g is None:
                        e.robot.stop()
                        e.robot.advance(e.pid_period)
                    else:
                        next(g)
                self._watch()
                if self.config.scenario.kind == "handover":
                    self._brake_worker()
            for g in gens:
                if g is not None:
                    try:
                        next(g)
                    except StopIteration:
                        pass
                    else:  # pragma: no cover - phases yield exactly n_pid times
                        raise RuntimeError("an experiment's step ran longer than its PID periods")
            if self.config.scenario.kind == "handover":
                self._hand_over()
        except BaseException:
            for e in self.experiments:
                e.robot.stop()
            raise

    def _brake_worker(self) -> None:
        """The moment the worker's tolerance calls its fault critical (the ``handover`` event), its set
        point goes to zero through the wheel PID and the motors' ramp (the stop layer's brake), instead of
        within the MPC's Δu limits (0.25 m/s per 0.5-s step: 1-2 s from driving speed); its experiment's
        controlled stop then starts from zero and ends the run at its next step."""
        worker = self.experiments[[m.role for m in self.config.members].index(WORKER)]
        tol = worker.tolerance
        if tol is not None and any(e["event"] == "handover" for e in tol.events):
            worker.robot.stop()
            worker.u = np.zeros(3)

    def _hand_over(self) -> None:
        """Once the worker has stopped after its critical fault: the standby robot plans from where it
        stands to the worker's goal around the stopped worker, starting at its next step."""
        from twin.experiments.loop import PLAN_SETTLE
        from twin.planning.planner import plan

        roles = [m.role for m in self.config.members]
        wi, si = roles.index(WORKER), roles.index(STANDBY)
        worker, standby = self.experiments[wi], self.experiments[si]
        tol = worker.tolerance
        event = next((e for e in (tol.events if tol is not None else []) if e["event"] == "handover"), None)
        if self.handover is not None or worker.stopped is None or event is None:
            return
        import shapely

        stopped = worker.robot.plant.pose()
        body = shapely.Point(stopped.x, stopped.y).buffer(
            self.config.members[wi].config.robot.params().bumper_radius
        )
        cfg = self.config.members[si].config
        start = standby.robot.plant.pose()
        path = plan(
            self.world, start=start, goal=cfg.reference.goal, margin=cfg.avoidance.margin, extra=[body]
        )
        t0 = standby.t
        standby.reference = DelayedReference(path, t0)
        standby.n_steps = standby.k + math.ceil((float(path.duration) + PLAN_SETTLE) / standby.ts)
        self.handover = {
            "t_detected": None if event is None else float(event["t"]),
            "t_handover": float(t0),
            "by": self.config.members[si].name,
            "from": self.config.members[wi].name,
        }

    def _watch(self) -> None:
        sep = self.fleet.separations()
        if sep.size:
            self.min_centre_distance = min(self.min_centre_distance, float(sep.min()))
        touching = self.fleet.robot_contacts() > 0
        self.robot_contact_onsets += touching and not self._touching
        self._touching = touching

    def run(self, progress: Any = None) -> Team:
        wall0 = time.perf_counter()
        while not self.done:
            self.step()
            if progress is not None:
                progress(self.experiments[0].ts)
        for e in self.experiments:
            e.finish()
        self.wall += time.perf_counter() - wall0
        return self

    # ------------------------------------------------------------------------------------- summary
    def summary(self) -> dict[str, Any]:
        """Per robot figures, the closest approach, the collisions and the scenario's figures."""
        robots = []
        world_collisions = 0
        for m, e, tr in zip(self.config.members, self.experiments, self.traces, strict=True):
            truth, ref, t = np.array(tr.truth), np.array(tr.ref), np.array(tr.t)
            at_mpc = np.isin(np.round(t, 9), np.round(np.array([*tr.mpc_t, e.t]), 9))
            err = truth[at_mpc] - ref[at_mpc]
            err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
            mse = (
                {k: float(np.mean(err[:, i] ** 2)) for i, k in enumerate(("x", "y", "theta"))}
                if tr.mpc_t
                else None
            )
            entry: dict[str, Any] = {
                "name": m.name,
                "role": m.role,
                "mse": mse,
                "final_pose": truth[-1].tolist(),
                "stopped": e.stopped,
                "distance_travelled": float(e.robot.plant.distance_travelled()),
            }
            if e.monitor is not None:
                goal = m.config.reference.goal
                rep = e.monitor.report(None if goal is None else np.array(goal))
                entry.update({k: rep[k] for k in ("reached_goal", "time_to_goal", "goal_error") if k in rep})
                world_collisions += int(rep.get("collisions", 0))
            if e.injector is not None or e.diagnosis is not None:
                entry["faults_detected"] = (
                    []
                    if e.diagnosis is None
                    else [
                        {"kind": d.kind, "wheel": d.wheel, "t": d.t}
                        for d in getattr(e.diagnosis, "detections", [])
                    ]
                )
            robots.append(entry)
        radius = max(m.config.robot.params().bumper_radius for m in self.config.members)
        out: dict[str, Any] = {
            "robots": robots,
            "min_centre_distance": self.min_centre_distance,
            "min_separation": self.min_centre_distance - 2 * radius,
            "collisions": self.robot_contact_onsets + world_collisions,
            "robot_collisions": self.robot_contact_onsets,
            "duration": max(float(e.t) for e in self.experiments),
            "timing": {"wall_s": self.wall, "physics_s": self.fleet.physics_time},
        }
        kind = self.config.scenario.kind
        if kind == "follow":
            out["follow"] = self._follow_figures()
        elif kind == "rendezvous":
            out["rendezvous"] = self._rendezvous_figures(robots)
        elif kind == "handover":
            out["handover"] = self._handover_figures(robots)
        return out

    def _follow_figures(self) -> dict[str, float]:
        roles = [m.role for m in self.config.members]
        lead, fol = self.traces[roles.index("leader")], self.traces[roles.index("follower")]
        pl, pf, t = np.array(lead.truth), np.array(fol.truth), np.array(lead.t)
        n = min(len(pl), len(pf))
        pl, pf, t = pl[:n], pf[:n], t[:n]
        # the ideal follower: on the leader's true path (from the follower's start), distance behind it
        trail = np.vstack([pf[:1, :2], pl[:, :2]])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(trail, axis=0).T))])
        d = self.config.scenario.distance
        target = np.maximum(s[1:] - d, 0.0)
        ideal = np.column_stack([np.interp(target, s, trail[:, 0]), np.interp(target, s, trail[:, 1])])
        e = np.hypot(*(pf[:, :2] - ideal).T)[t >= FOLLOW_SETTLE]
        # a run that ends before FOLLOW_SETTLE has no figures (None), not a NaN
        out = {"distance_error_rms": float(np.sqrt(np.mean(e**2))) if e.size else None,
               "distance_error_max": float(e.max()) if e.size else None, "from_t": FOLLOW_SETTLE}  # fmt: skip
        if isinstance(self.follow, MarkerFollowReference):
            out.update(fixes=self.follow.fixes, frames=self.follow.frames)
        return out

    def _handover_figures(self, robots: list[dict[str, Any]]) -> dict[str, Any]:
        roles = [m.role for m in self.config.members]
        wi, si = roles.index(WORKER), roles.index(STANDBY)
        faults = self.config.members[wi].config.faults
        t_fault = min((f.t for f in faults), default=None)
        h = dict(self.handover or {"t_detected": None, "t_handover": None, "by": None})
        tr = self.traces[wi]
        t, p = np.array(tr.t), np.array(tr.truth)[:, :2]
        speed = np.concatenate([[0.0], np.hypot(*np.diff(p, axis=0).T) / np.diff(t)])
        moving = np.flatnonzero(speed > STILL_SPEED)
        h["t_stopped"] = None
        if t_fault is not None and self.handover is not None:
            last = moving[-1] if moving.size else -1
            h["t_stopped"] = float(t[min(last + 1, len(t) - 1)]) if last < 0 or t[last] >= t_fault else None
        h["t_fault"] = t_fault
        h["reached_goal"] = bool(robots[si].get("reached_goal")) if self.handover is not None else False
        return h

    def _rendezvous_figures(self, robots: list[dict[str, Any]]) -> dict[str, Any]:
        pos, head, arrive = [], [], []
        for m, tr in zip(self.config.members, self.traces, strict=True):
            goal = np.array(m.config.reference.goal)
            truth, t = np.array(tr.truth), np.array(tr.t)
            last = truth[t >= t[-1] - 2.0]  # the mean of the last 2 s, as a planned run's goal is judged
            pos.append(float(np.hypot(*(last[:, :2].mean(axis=0) - goal[:2]))))
            dth = (last[:, 2] - goal[2] + math.pi) % (2 * math.pi) - math.pi
            head.append(float(abs(dth.mean())))
        for r in robots:
            arrive.append(r.get("time_to_goal"))
        gap = (max(arrive) - min(arrive)) if all(a is not None for a in arrive) else None
        return {"position_error": pos, "heading_error": head, "arrival_gap": gap, "arrival": arrive}


def _start(cfg: ExperimentConfig, world: Any) -> np.ndarray:
    from twin.experiments.loop import make_reference, start_pose

    return start_pose(cfg, make_reference(cfg, world))


def build_team(config: TeamConfig) -> Team:
    """The fleet and every robot's stack, ready to step (see the module docstring)."""
    members = config.members
    world = load_config_world(members[0].config.world)
    if world is not None:
        world.validate()
    fleet = _team_fleet(config, world)
    refs, follow = _scenario_references(config, world, fleet)
    board: dict[str, tuple[int, np.ndarray]] = {}
    experiments, traces = [], []
    for i in range(len(members)):
        exp, trace = _member_experiment(config, i, fleet, world, refs[i], board)
        experiments.append(exp)
        traces.append(trace)
    if isinstance(follow, MarkerFollowReference):
        experiments[[m.role for m in members].index("follower")].add_observer(follow)
    elif follow is not None:
        experiments[[m.role for m in members].index("leader")].add_observer(follow)
    _check_starts_apart(members, [e.x0 for e in experiments])
    n = max(e.n_steps for e in experiments)  # one run length for all: the longest
    for m, e in zip(members, experiments, strict=True):
        e.n_steps = 0 if m.role == PARKED else n
    return Team(config, fleet, experiments, traces, world=world, follow=follow)


def _team_fleet(config: TeamConfig, world: Any) -> Any:
    """The `twin.robot.fleet.Fleet` of the team's robots in ``world`` (a follow scenario's leader wears
    `LEADER_MARKER` on its back when the follower sees it by marker)."""
    from twin.robot.fleet import Fleet, Member

    first = config.members[0].config
    marked = config.scenario.kind == "follow" and config.scenario.leader_source == "marker"
    return Fleet(
        [
            Member(m.name, m.config.robot.params(), LEADER_MARKER if marked and m.role == "leader" else None)
            for m in config.members
        ],
        control_period=first.pid_period,
        world=world,
        sensor_seed=first.run.seed,
        floor_friction=first.robot.floor,
    )


def _scenario_references(config: TeamConfig, world: Any, fleet: Any) -> tuple[list[Any], Any]:
    """Per robot the reference its scenario gives it (None: its own configured one), and the follower's
    `FollowReference` (None outside a follow scenario)."""
    from twin.experiments.loop import make_reference

    members = config.members
    refs: list[Any] = [None] * len(members)
    follow = None
    if config.scenario.kind == "rendezvous":
        plans = [make_reference(m.config, world) for m in members]
        longest = max(float(p.duration) for p in plans)
        refs = [DelayedReference(p, longest - float(p.duration)) for p in plans]
    elif config.scenario.kind == "handover":
        roles = [m.role for m in members]
        si = roles.index(STANDBY)
        wait = make_reference(members[roles.index(WORKER)].config, world)
        refs[si] = HoldReference(_start(members[si].config, world), float(wait.duration))
    elif config.scenario.kind == "follow":
        roles = [m.role for m in members]
        li, fi = roles.index("leader"), roles.index("follower")
        refs[li], follow = _follow_references(config, world, fleet, li, fi)
        refs[fi] = follow
    return refs, follow


def _follow_references(
    config: TeamConfig, world: Any, fleet: Any, li: int, fi: int
) -> tuple[Any, FollowReference]:
    """The leader's (robot ``li``) own reference and the follower's (robot ``fi``) reference behind it:
    from the leader's pose as communicated (with the leader's estimation error) or seen by marker."""
    from twin.estimation.injected import StateEstimator
    from twin.experiments.loop import make_reference

    members = config.members
    lead_cfg, fol_cfg = members[li].config, members[fi].config
    lead_ref = make_reference(lead_cfg, world)
    lead_start = _start(lead_cfg, world)
    if fol_cfg.reference.x0 is None:
        raise ConfigError("scenario follow: the follower needs its start (robots.reference.x0)")
    duration = lead_cfg.run.duration if lead_cfg.run.duration is not None else float(lead_ref.duration)
    est = lead_cfg.estimator
    noise = StateEstimator(
        "truth", scale=est.noise, distribution=est.distribution, seed=fol_cfg.run.seed + 1000
    )
    if config.scenario.leader_source == "marker":
        follow: FollowReference = MarkerFollowReference(
            np.array(fol_cfg.reference.x0), lead_start, duration, config.scenario, fleet,
            members[fi].name, lead_cfg.robot.params().body_radius, fol_cfg.robot.params(),
        )  # fmt: skip
    else:
        follow = FollowReference(np.array(fol_cfg.reference.x0), lead_start, duration, config.scenario, noise)
    return lead_ref, follow


def _member_experiment(
    config: TeamConfig,
    i: int,
    fleet: Any,
    world: Any,
    reference: Any,
    board: dict[str, tuple[int, np.ndarray]],
) -> tuple[Any, Trace]:
    """Robot ``i``'s stack on its robot of ``fleet`` (a `CooperativeMPC` sharing ``board`` when the
    scenario is cooperative) and the `Trace` watching it."""
    from twin.control.pid import PIDGains, WheelPID
    from twin.experiments.loop import build, make_controller
    from twin.robot.plants import TwinRobot

    m = config.members[i]
    c = m.config
    mpc = None
    if config.scenario.cooperative:
        slots = max(c.controller.half_plane_slots, len(config.members) - 1)
        c = c.with_overrides({"controller.half_plane_slots": slots})
        params = c.robot.params()
        mpc = CooperativeMPC(
            make_controller(c, world), m.name, board, params.bumper_radius, c.avoidance.margin
        )
    robot = TwinRobot(
        fleet[i],
        WheelPID(c.pid_period, PIDGains(kp=c.pid.kp, ki=c.pid.ki), limit=fleet[i].wheel_speed_limit),
    )
    exp = build(c, robot=robot, reference=reference, mpc=mpc, world=world)
    trace = Trace()
    exp.add_observer(trace)
    return exp, trace


def _check_starts_apart(members: tuple[TeamMember, ...], starts: list[np.ndarray]) -> None:
    """ConfigError when two robots start closer than two robot radii (centre to centre)."""
    radius = max(m.config.robot.params().bumper_radius for m in members)
    for i in range(len(starts)):
        for j in range(i):
            d = float(np.hypot(*(starts[i][:2] - starts[j][:2])))
            if d < 2 * radius:
                raise ConfigError(
                    f"robots {members[j].name!r} and {members[i].name!r} start {d:.3f} m apart, closer "
                    f"than two robot radii ({2 * radius:.3f} m)"
                )


ROBOTS_DIR = "robots"
"""Folder of a team's run folder with one one-robot run folder per robot (``robots/<name>/``)."""


def run_team(
    config: TeamConfig,
    out: str | Path | None = None,
    *,
    record: bool = True,
    spawn: bool = False,
    on_build: Any = None,
) -> tuple[Team, dict[str, Any]]:
    """Build and run ``config``; with ``out``, write there ``config.toml``, ``summary.json``, each robot's
    run folder ``robots/<name>/`` (`twin.experiments.record.RunRecorder`: timeseries.csv, plans.npz, its
    config and summary) and, with ``record``, ``run.rrd`` and the figures (`twin.viz.team`); the summary's
    ``outputs`` lists the files. ``on_build(team, recorders)`` runs before the first step (the robots'
    recorders in the team's order, none without ``out``; e.g. to add observers, such as a live stream). An
    interrupted run (Ctrl-C) keeps what was written, its summary marked ``interrupted``, and
    KeyboardInterrupt propagates.
    """
    import json

    from twin.experiments.record import RunRecorder
    from twin.serialize import jsonable

    team = build_team(config)
    recorders: list[Any] = []
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.toml").write_text(config.to_toml())
        recorders = [
            RunRecorder(e, out / ROBOTS_DIR / m.name)
            for m, e in zip(config.members, team.experiments, strict=True)
        ]
    if on_build is not None:
        on_build(team, recorders)
    interrupted = False
    summary: dict[str, Any] = {}
    try:
        team.run()
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        pairs = zip(config.members, recorders, strict=False)  # no recorders without a folder
        logs = {}
        for m, r in pairs:
            res = r.close(interrupted=interrupted)
            # the fault monitor's thresholds and events in run.rrd, as in a one-robot run's (and live)
            res.log.meta.setdefault("faults", res.summary.get("faults"))
            logs[m.name] = res.log
        try:
            summary = team.summary()
        except Exception:  # cut short before every robot's first sample: nothing to sum up
            if not interrupted:
                raise
            summary = {}
        summary["interrupted"] = interrupted
        if out is not None:
            files = [f"{ROBOTS_DIR}/{n}/timeseries.csv" for n in logs]
            (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2) + "\n")
            if record:
                try:
                    from twin.viz.team import write_team_outputs

                    written = write_team_outputs(out, logs, config, summary, team.world, spawn=spawn)
                    files += sorted(written)
                except ImportError as e:
                    summary["record_note"] = f"recording skipped: twin.viz is not available ({e})"
            summary["outputs"] = files
    return team, summary


def team_lines(summary: Mapping[str, Any], config: TeamConfig) -> list[str]:
    """The team's summary as text lines."""
    s = summary
    lines = [
        f"twin run: {len(s['robots'])} robots, scenario {config.scenario.kind}, "
        f"{s['duration']:.1f} s simulated",
    ]
    for r in s["robots"]:
        m = r["mse"] or {"x": math.nan, "y": math.nan, "theta": math.nan}
        goal = ""
        if "reached_goal" in r:
            goal = f", goal {'reached' if r['reached_goal'] else 'NOT reached'}"
            if r.get("time_to_goal") is not None:
                goal += f" at {r['time_to_goal']:.2f} s"
        lines.append(
            f"  {r['name']:<10} {r['role']:<10} MSE x {m['x']:.3e} y {m['y']:.3e} θ {m['theta']:.3e}{goal}"
            + (f"; STOPPED: {r['stopped']}" if r["stopped"] else "")
        )
    lines.append(
        f"  closest approach {s['min_centre_distance']:.3f} m between centres "
        f"({s['min_separation']:.3f} m between bodies), {s['collisions']} collisions"
    )
    if "follow" in s:
        f = s["follow"]
        figures = (
            f"distance error RMS {f['distance_error_rms'] * 100:.2f} cm, "
            f"max {f['distance_error_max'] * 100:.2f} cm after the first {FOLLOW_SETTLE:g} s"
            if f["distance_error_rms"] is not None
            else f"no distance error figures (they start at {FOLLOW_SETTLE:g} s, after the run's end)"
        )
        lines.append(
            f"  follow: {figures}"
            + (f"; {f['fixes']} marker fixes of {f['frames']} frames" if "fixes" in f else "")
        )
    if "rendezvous" in s:
        r = s["rendezvous"]
        gap = "n/a" if r["arrival_gap"] is None else f"{r['arrival_gap']:.2f} s"
        pos = ", ".join(f"{p * 100:.1f} cm" for p in r["position_error"])
        head = ", ".join(f"{math.degrees(h):.2f}°" for h in r["heading_error"])
        lines.append(f"  rendezvous: position error {pos}; heading error {head}; arrival gap {gap}")
    if "handover" in s:
        h = s["handover"]

        def at(v: Any) -> str:
            return "-" if v is None else f"{v:.2f} s"

        lines.append(
            f"  handover: fault at {at(h['t_fault'])}, detected {at(h['t_detected'])}, worker stopped "
            f"{at(h['t_stopped'])}, handed to {h['by']} at {at(h['t_handover'])}, "
            f"goal {'reached' if h['reached_goal'] else 'NOT reached'}"
        )
    lines.append(f"  wall {s['timing']['wall_s']:.2f} s (physics {s['timing']['physics_s']:.2f} s)")
    return lines


def corridor_data(seed: int, length: float = 6.0, width: float = 1.2) -> tuple[dict, float]:
    """Two robots swapping the ends of a corridor ``width`` wide, head-on on its centre line (their MPC
    boxes keep the centres 6 cm more than a radius off the walls: the box holds at the MPC instants only,
    and 0.63 m of the 1.2 m remain for passing, 0.56 m needed); seeded
    variations of their lanes (±5 cm) and speeds (0.15-0.3 m/s). Returns the team's data and the time
    the slower one takes alone [s]."""
    rng = np.random.default_rng(seed)
    r, y = 0.2265, width / 2
    dy, v = rng.uniform(-0.05, 0.05, 2), rng.uniform(0.15, 0.3, 2)
    walls = [
        {"start": [-0.05, -0.025], "end": [length + 0.05, -0.025]},
        {"start": [-0.05, width + 0.025], "end": [length + 0.05, width + 0.025]},
    ]
    world = {"name": "corridor", "bounds": [0.0, r + 0.06, length, width - r - 0.06], "start": [0.5, y, 0.0]}
    world["walls"] = walls
    ends = [
        ([0.5, y + dy[0]], [length - 0.5, y + dy[0]], 0.0),
        ([length - 0.5, y + dy[1]], [0.5, y + dy[1]], np.pi),
    ]
    robots = [
        {
            "name": name,
            "reference": {
                "kind": "line",
                "x0": [*a, th],
                "params": {"start": a, "end": b, "speed": float(s)},
            },
        }
        for name, (a, b, th), s in zip(("east", "west"), ends, v, strict=True)
    ]
    alone = float(max((length - 1.0) / v))
    data = {
        "world": world,
        "estimator": {"noise": 0.0},
        "avoidance": {"margin": 0.1},
        "run": {"duration": float(np.ceil(2 * alone)), "seed": seed},
        "scenario": {"cooperative": True},
        "robots": robots,
    }
    return data, alone


def corridor_arrivals(team: Team, data: dict) -> list[float]:
    """When each robot of a `corridor_data` team first came within 5 cm of its end [s] (inf: never)."""
    out = []
    for tr, r in zip(team.traces, data["robots"], strict=True):
        t, p = np.array(tr.t), np.array(tr.truth)[:, :2]
        at = np.flatnonzero(np.hypot(*(p - r["reference"]["params"]["end"]).T) < 0.05)
        out.append(float(t[at[0]]) if at.size else math.inf)
    return out
