"""Build once, then step: the closed loop of the paper's Fig. 3 as an object that advances one MPC period
at a time.

`build` turns an `ExperimentConfig` into an `Experiment`: it wires reference (path planning) →
state estimation → MPC → J → wheel PID → robot, after which each layer is called with typed values and
none reaches back into the config. ``Experiment.step()`` runs one MPC period and returns a `StepRecord`;
observers (a run recorder, a fault monitor, a progress bar) see every PID-period sample and every step.
``Experiment.run()`` steps to the end; `twin run`, sweeps, the served twin and the tests all drive the
same object.

One MPC step k at t_k = k Ts: (1) the estimate (truth or odometry + the injected error), (2) the reference
over the horizon x_ref(k+1..k+Hp), (3) the MPC (never applies an unsolved result: its fallback shifts the
last plan, then stops), (4) the command to the robot, which runs its wheel PID every PID period for Ts.
Samples are taken at t = t_k + j · pid_period *before* that period's PID update; the step ends with the
robot at t_{k+1}. After the last step, `finish` takes the final sample. A run also ends early when the
fallback has brought the robot to a stop (``stopped`` says why). Any exception stops the robot first.

With a ``[world]`` the simulated robot drives in it (`twin.robot.sim.Twin(world=...)`), the MPC's position box
is the world's ``bounds``, ``reference.kind = "plan"`` is the map planner's path from the start to the goal
(`twin.planning.planner.plan`, with ``avoidance.margin``; the run settles `PLAN_SETTLE` s after it ends)
and a `twin.avoidance.layers.WorldMonitor` watches contacts, clearance and the goal. ``[avoidance]``
puts its layers around the MPC and the robot (`twin.avoidance.layers`); the experiment calls their
``before_step`` / ``after_step`` hooks.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from twin.errors import ConfigError
from twin.estimation.injected import PAPER_ERROR_BOUND, StateEstimator
from twin.experiments.config import (
    PAPER_X0,
    PLAN,
    ExperimentConfig,
    is_paper_lemniscate,
)
from twin.planning.references import GOAL_WINDOW
from twin.robot import Robot
from twin.types import Readings
from twin.worlds import load_config_world

PLAN_SETTLE = GOAL_WINDOW
"""Seconds a planned run goes on after its reference has arrived [s] (the MPC settles on the goal; the
goal is judged on the true position averaged over them, `twin.avoidance.layers.goal_report`)."""
STATUS_CODES = {"solved": 0, "shifted": 1, "stopping": 2}
"""Numeric codes of the MPC's mode in the ``status`` / ``mpc_mode`` columns."""


@dataclass(frozen=True)
class Sample:
    """What the loop knows at one PID-period instant (before that period's PID update).

    Attributes:
        t: Time since the start in [s].
        reference: Reference pose at ``t`` (x, y [m], θ [rad]).
        estimate: The estimate the MPC last saw (NaN before the first step).
        command: The twist being applied (vx, vy [m/s], ω [rad/s]).
        readings: What the robot reports now.
        step: The MPC step that starts at this instant, else None.
    """

    t: float
    reference: np.ndarray
    estimate: np.ndarray
    command: np.ndarray
    readings: Readings
    step: Any | None = None


@dataclass(frozen=True)
class StepRecord:
    """One MPC step.

    Attributes:
        k: Step index (0-based); the step starts at ``t = k Ts``.
        t: Start of the step in [s].
        reference: Reference pose at ``t``.
        estimate: What the MPC saw (x, y [m], θ [rad]).
        result: The MPC's `twin.control.mpc.MPCResult` (command, plan, status, solve time).
    """

    k: int
    t: float
    reference: np.ndarray
    estimate: np.ndarray
    result: Any


class Observer(Protocol):
    """Something that watches a run. ``reads`` names the robot capabilities its ``on_sample`` looks at
    (None: all), so the loop reads no sensor that nobody watches."""

    reads: frozenset[str] | None

    def on_sample(self, sample: Sample) -> None: ...
    def on_step(self, record: StepRecord) -> None: ...
    def on_finish(self, experiment: Experiment) -> None: ...


@dataclass
class LoopTiming:
    """Where the wall time of a run went, in [s]."""

    mpc: float = 0.0
    sampling: float = 0.0
    wall: float = 0.0


@dataclass
class Experiment:
    """A built experiment, stepped one MPC period at a time (see the module docstring).

    Attributes:
        config: The validated configuration it was built from.
        robot: What it drives (`twin.robot.Robot`).
        reference: The reference (``sample(t)``, ``duration``, ``initial_pose``).
        mpc: The controller (``reset``, ``solve``).
        estimator: The state estimator.
        x0: Start pose (x, y [m], θ [rad]).
        duration: Run length in [s], a whole number of MPC steps.
        observers: Watchers of every sample, step and the end.
    """

    config: ExperimentConfig
    robot: Robot
    reference: Any
    mpc: Any
    estimator: Any
    """`twin.estimation.injected.StateEstimator`, or `twin.estimation.fusion.MarkerEstimator` for
    ``markers``."""
    x0: np.ndarray
    duration: float
    observers: list[Any] = field(default_factory=list)
    world: Any = None
    """The `twin.worlds.World` the robot stands in, else None."""
    avoidance: Any = None
    """The obstacle-avoidance layers (`twin.avoidance.layers.AvoidanceLayers`) when on, else None."""
    monitor: Any = None
    """The world's collision and clearance monitor (`twin.avoidance.layers.WorldMonitor`), else None."""
    injector: Any = None
    """The fault injector (`twin.faults.inject.FaultInjector`) when faults are configured, else None."""
    diagnosis: Any = None
    """The fault-diagnosis monitor (`twin.faults.diagnosis.DiagnosisMonitor`) when enabled, else None."""
    tolerance: Any = None
    """The fault-tolerance strategy (`twin.faults.tolerance.ToleranceStrategy`) when enabled, else None."""
    battery: Any = None
    """The battery's R schedule (`twin.energy.BatterySchedule`) with ``controller.r_schedule``, else None."""

    def __post_init__(self) -> None:
        c = self.config.controller
        self.ts = c.ts
        self.horizon = c.horizon
        self.pid_period = self.config.pid_period
        self.n_pid = round(self.ts / self.pid_period)
        self.n_steps = max(1, round(self.duration / self.ts))
        self.k = 0
        self.u = np.zeros(3)
        self.estimate = np.full(3, np.nan)
        self.stopped: str | None = None
        self.finished = False
        self.timing = LoopTiming()
        self._horizon_offsets = self.ts * np.arange(1, self.horizon + 1)
        # a step's reference instants after t_k, in one sample call: t_k, then t_k + j · pid_period (the
        # samples, j = 1..), then t_k + i · ts (the MPC's horizon, i = 1..Hp); the same floats one by one
        pid_offsets = np.arange(1, self.n_pid) * self.pid_period
        self._offsets = np.concatenate([[0.0], pid_offsets, self._horizon_offsets])
        self._uses_truth = self.config.estimator.source == "truth"
        self._estimator_reads = ("odometry", "truth") if self._uses_truth else ("odometry",)
        self._observes = hasattr(self.estimator, "observe")  # it follows the robot between steps (markers)
        if self._observes:
            self._estimator_reads = ("odometry", "gyro")
        self._sample_reads: frozenset[str] | None = None
        self._update_reads()
        if self._uses_truth and "truth" not in self.robot.capabilities:
            raise ConfigError(
                "estimator.source = 'truth' needs a simulated robot with ground truth; use 'odometry'"
            )
        self._last_solved_t: float | None = None
        self._stop_request: str | None = None

    # --------------------------------------------------------------------------------------- state
    @property
    def t(self) -> float:
        """Time of the next step in [s]."""
        return self.k * self.ts

    @property
    def done(self) -> bool:
        """True when every step has run or the run stopped early."""
        return self.k >= self.n_steps or self.stopped is not None

    def request_stop(self, reason: str) -> None:
        """Bring the robot to a controlled stop from the next MPC step on: no more solves, the command goes
        to zero as fast as the Δu limits allow, then the run ends with ``stopped = reason`` (e.g. the fault
        tolerance's handover). A second request keeps the first reason."""
        if self._stop_request is None:
            self._stop_request = reason

    def add_observer(self, observer: Any) -> None:
        """Watch every sample, step and the end from now on."""
        self.observers.append(observer)
        self._update_reads()

    def _update_reads(self) -> None:
        wanted = [ob.reads for ob in self.observers]
        self._sample_reads = None if None in wanted else frozenset().union(*wanted)

    # ---------------------------------------------------------------------------------------- loop
    def step(self) -> StepRecord:
        """One MPC period: estimate, solve, command, then the wheel PID for Ts on the robot."""
        if self.done:
            raise ConfigError(f"the experiment has ended at t = {self.t:g} s; build a new one")
        try:
            return self._step()
        except BaseException:
            self.robot.stop()  # Ctrl-C, a robot fault or a bug: the robot stops before anything else
            raise

    def _step(self) -> StepRecord:
        phases = self.phases()
        try:
            while True:
                next(phases)
        except StopIteration as end:
            return end.value

    def phases(self) -> Iterator[None]:
        """One MPC period as a generator that pauses after each PID period's advance of the robot and
        returns the `StepRecord` (``StopIteration.value``): several experiments on robots of one physics
        (`twin.experiments.team`) interleave their periods through it. `step` runs it whole."""
        if self.avoidance is not None:
            self.avoidance.before_step(self)
        robot, ts, t_k = self.robot, self.ts, self.t
        refs = None
        if self.avoidance is None:  # the reference is a function of t alone: the step's instants at once
            refs = self.reference.sample(t_k + self._offsets)
            ref_k, x_ref = refs[0], refs[self.n_pid :]
        else:  # the avoidance layers' reference waits while the robot is held: sample as time goes
            ref_k = self.reference.sample(np.array([t_k]))[0]
        readings = robot.read(self._estimator_reads)
        if self._observes:
            self.estimator.observe(t_k, readings)
        truth = readings.truth.as_array() if self._uses_truth else None
        est = self.estimator.estimate(truth, readings.odometry.as_array(), heading_hint=float(ref_k[2])).pose
        self.estimate = est
        if refs is None:
            x_ref = self.reference.sample(t_k + self._horizon_offsets)
        if self._stop_request is not None:
            result = self._stopping(est)
        else:
            result = self.mpc.solve(est, x_ref, self.u)
        self.timing.mpc += result.solve_time
        self.u = np.asarray(result.u, dtype=float).copy()
        if result.solved:
            self._last_solved_t = t_k
        record = StepRecord(self.k, t_k, ref_k, est, result)
        for ob in self.observers:
            ob.on_step(record)
        robot.command(self.u)
        sampling = bool(self.observers)
        for j in range(self.n_pid):
            if sampling:
                t0 = time.perf_counter()
                t = t_k + j * self.pid_period
                if j == 0:
                    ref = ref_k
                elif refs is not None:
                    ref = refs[j]
                else:
                    ref = self.reference.sample(np.array([t]))[0]
                self._emit(t, ref, robot.read(self._sample_reads), result if j == 0 else None)
                self.timing.sampling += time.perf_counter() - t0
            robot.advance(self.pid_period)
            yield
        self.k += 1
        if self.avoidance is not None:
            self.avoidance.after_step(self)
        if self._stop_request is not None and not np.any(self.u):
            self.stopped = f"{self._stop_request}; stopped at t = {self.t:.2f} s"
        elif result.mode == "stopping" and not np.any(self.u):
            first = self._last_solved_t + ts if self._last_solved_t is not None else 0.0
            self.stopped = (
                f"the MPC found no solution from t = {first:.2f} s (OSQP: {_osqp_reason(result.status)}); "
                f"the fallback brought the robot to a controlled stop and the run ended at t = {self.t:.2f} s"
            )
        return record

    def _stopping(self, est: np.ndarray) -> Any:
        """The controlled stop's step: u toward zero within the Δu limits, no QP."""
        from twin.control.mpc import MPCResult

        c = self.config.controller
        lo, hi = np.array(c.du_min), np.array(c.du_max)
        plan = np.empty((self.horizon, 3))
        cur = self.u
        for i in range(self.horizon):
            cur = np.clip(0.0, cur + lo, cur + hi)
            plan[i] = cur
        pred = np.tile(est, (self.horizon + 1, 1))
        for i in range(self.horizon):
            th = pred[i, 2]
            ct, st = math.cos(th), math.sin(th)
            vx, vy, w = plan[i]
            pred[i + 1] = pred[i] + self.ts * np.array([ct * vx - st * vy, st * vx + ct * vy, w])
        return MPCResult(plan[0].copy(), plan, pred, "stopping (requested)", False, "stopping", 0.0)

    def _emit(self, t: float, ref: np.ndarray, readings: Readings, step: Any | None) -> None:
        s = Sample(t, ref, self.estimate, self.u, readings, step)
        for ob in self.observers:
            ob.on_sample(s)

    def finish(self) -> None:
        """Stop the robot, take the final sample (no more control) and tell the observers; safe to call
        twice."""
        if self.finished:
            return
        self.finished = True
        # the run is over: a real robot must not keep driving on the last set point while the observers
        # write their outputs (a twin is only told zero; nothing is stepped)
        self.robot.stop()
        if self.observers:
            ref = self.reference.sample(np.array([self.t]))[0]
            self._emit(self.t, ref, self.robot.read(self._sample_reads), None)
        for ob in self.observers:
            ob.on_finish(self)

    def run(self, progress: Callable[[float], None] | None = None) -> Experiment:
        """Step to the end, then `finish`; ``progress(ts)`` is called after each step."""
        wall0 = time.perf_counter()
        try:
            while not self.done:
                self.step()
                if progress is not None:
                    progress(self.ts)
        finally:
            self.timing.wall += time.perf_counter() - wall0
        self.finish()
        return self


def _osqp_reason(status: str) -> str:
    # "stopping (primal infeasible)" -> "primal infeasible"
    if "(" in status and status.endswith(")"):
        return status[status.index("(") + 1 : -1]
    return status


# ------------------------------------------------------------------------------------------- build
def start_pose(cfg: ExperimentConfig, reference: Any) -> np.ndarray:
    """Initial pose: ``reference.x0``, else the paper's x0 on the paper's lemniscate (any period or heading
    mode; it is that lemniscate's initial pose to 4e-5 rad), else the reference's initial pose."""
    if cfg.reference.x0 is not None:
        return np.array(cfg.reference.x0, dtype=float)
    if is_paper_lemniscate(cfg):
        return np.array(PAPER_X0)
    return np.asarray(reference.initial_pose, dtype=float).copy()


def start_pose_name(cfg: ExperimentConfig) -> str:
    """Where the start pose comes from, for messages (``reference.x0``, or what it defaults to)."""
    if cfg.reference.x0 is not None:
        return "reference.x0"
    if cfg.reference.kind == PLAN:
        return "reference.x0 (unset: the world's start)"
    if is_paper_lemniscate(cfg):
        return "reference.x0 (unset: the paper's x0)"
    return f"reference.x0 (unset: the {cfg.reference.kind} reference's start)"


def make_reference(cfg: ExperimentConfig, world: Any = None) -> Any:
    """The configured reference (path-planning layer); ``plan``: the map planner on ``world``."""
    from twin.planning import make_reference as make

    if cfg.reference.kind == PLAN:
        from twin.planning.planner import plan

        if world is None:
            raise ConfigError("reference.kind = 'plan' needs a world (--world NAME|FILE or [world])")
        if world.goal is None and cfg.reference.goal is None:
            raise ConfigError(
                f"reference.kind = 'plan': world {world.name!r} has no goal; give reference.goal"
            )
        start = cfg.reference.x0 if cfg.reference.x0 is not None else world.start
        goal = cfg.reference.goal if cfg.reference.goal is not None else world.goal
        return plan(
            world, start=start, goal=goal, margin=cfg.avoidance.margin, radius=cfg.robot.params().body_radius
        )

    try:
        return make(cfg.reference.kind, **cfg.reference.params)
    except TypeError as e:
        raise ConfigError(f"reference.params for {cfg.reference.kind!r}: {e}") from None
    except ConfigError as e:
        raise ConfigError(f"reference.params: {e}") from None


def make_controller(cfg: ExperimentConfig, world: Any = None) -> Any:
    """The configured MPC; the robust MPC's estimation-error bound defaults to the injected error's.

    In a ``world`` the position box is the world's bounds; ``avoidance.mode = "mpc"`` reserves
    ``avoidance.slots`` half-planes per step (or ``controller.half_plane_slots`` if more). With fault
    tolerance on (``tolerance.enabled`` and ``diagnosis.enabled``) the QP also carries the wheel-speed rows
    (unlimited unless ``controller.wheel_speed_limit`` is set) and the degraded-model row (unbounded),
    which a confirmed fault tightens (`twin.faults.tolerance`), and the MPC is wrapped in
    `twin.faults.tolerance.TolerantMPC`."""
    from dataclasses import replace

    from twin.control.mpc import make_mpc

    c = cfg.controller
    mc = c.mpc_config(tuple(b * cfg.estimator.noise for b in PAPER_ERROR_BOUND))
    if world is not None:
        xmin, ymin, xmax, ymax = world.bounds
        mc = replace(mc, x_min=(xmin, ymin), x_max=(xmax, ymax))
    if cfg.avoidance.mode == "mpc":
        mc = replace(mc, half_plane_slots=max(mc.half_plane_slots, cfg.avoidance.slots))
    if not tolerant(cfg):
        return make_mpc(c.kind, mc)
    from twin.faults.tolerance import TolerantMPC, degraded_family

    if not mc.wheel_speed_limit:
        mc = replace(mc, wheel_speed_limit=math.inf)
    inner = make_mpc(c.kind, mc, families=[degraded_family(c.horizon)])
    return TolerantMPC(inner, c.ts, np.array(c.du_max), cfg.robot.params().rim_speed_limit)


def tolerant(cfg: ExperimentConfig) -> bool:
    """True when a confirmed fault reconfigures the run (diagnosis and tolerance both on)."""
    return cfg.diagnosis.enabled and cfg.tolerance.enabled


def make_plant_robot(cfg: ExperimentConfig, world: Any = None) -> Robot:
    """The configured simulated robot in ``world``: the plant with J and the wheel PID in front (the IR
    and laser noise seeded by ``run.seed``)."""
    from twin.control.pid import PIDGains, WheelPID
    from twin.robot.plants import KinematicPlant, TwinRobot
    from twin.robot.sim import Perturbation, Twin

    r = cfg.robot
    period = cfg.pid_period
    params = r.params()
    if r.plant == "twin":
        plant: Any = Twin(
            params,
            control_period=period,
            perturbation=Perturbation(floor_friction=r.floor),
            world=world,
            sensor_seed=cfg.run.seed,
        )
    else:
        if r.floor is not None or world is not None or cfg.avoidance.mode != "off":
            raise ConfigError(
                "robot.plant = 'kinematic' has no contacts and no sensors: "
                "leave robot.friction, robot.floor_friction, world and avoidance.mode unset"
            )
        plant = KinematicPlant(params, control_period=period)
    gains = PIDGains(kp=cfg.pid.kp, ki=cfg.pid.ki)
    return TwinRobot(plant, WheelPID(period, gains, limit=plant.wheel_speed_limit))


def build(
    config: ExperimentConfig,
    *,
    robot: Robot | None = None,
    reference: Any = None,
    mpc: Any = None,
    world: Any = None,
) -> Experiment:
    """Wire ``config`` into a ready `Experiment` (robot reset to the start pose when it can be reset).

    Args:
        config: The experiment.
        robot: What to drive; default the configured simulated robot.
        reference: A reference object instead of the configured one (``sample``, ``duration``,
            ``initial_pose``).
        mpc: A controller instead of the configured one (``reset``, ``solve``).
        world: A `twin.worlds.World` instead of the configured ``[world]`` (e.g. one built in Python).
    """
    if not isinstance(config, ExperimentConfig):
        raise ConfigError(f"config must be an ExperimentConfig, got {type(config).__name__}")
    if world is None:
        world = load_config_world(config.world)
    if world is not None:
        world.validate()
    reference = reference if reference is not None else make_reference(config, world)
    mpc = mpc if mpc is not None else make_controller(config, world)
    planned = config.reference.kind == PLAN
    settle = PLAN_SETTLE if planned else 0.0
    duration = config.run.duration if config.run.duration is not None else float(reference.duration) + settle
    n = max(1, round(duration / config.controller.ts))
    x0 = start_pose(config, reference)
    if world is not None:  # before anything runs: a start inside an obstacle would only collide
        world.check_start(x0, start_pose_name(config), radius=config.robot.params().body_radius)
    if robot is None:
        robot = make_plant_robot(config, world)
    layers = None
    planned_reference = reference
    if config.avoidance.mode != "off":
        robot, reference, mpc, layers = _avoidance(config, world, robot, reference, mpc, n, settle)
    robot.reset(tuple(x0))
    est = config.estimator
    estimator: Any
    if est.source == "markers":
        from twin.estimation.fusion import MarkerEstimator

        plant = getattr(robot, "plant", None)
        if plant is None or not hasattr(plant, "model"):
            raise ConfigError("estimator.source = 'markers' needs the twin plant (robot.plant = 'twin')")
        estimator = MarkerEstimator(plant, world, x0)
    else:
        estimator = StateEstimator(
            est.source, scale=est.noise, distribution=est.distribution, seed=config.run.seed
        )
    mpc.reset(np.zeros(3))
    if not math.isfinite(n * config.controller.ts):
        raise ConfigError(f"run length {duration!r} s is not finite")
    exp = Experiment(
        config, robot, reference, mpc, estimator, x0, n * config.controller.ts, world=world, avoidance=layers
    )
    if world is not None:
        from twin.avoidance.layers import WorldMonitor

        plant = getattr(robot, "plant", None)
        radius = config.robot.params().body_radius
        exp.monitor = WorldMonitor(
            world, plant, config.avoidance.goal_tolerance, radius=radius, goal_window=settle
        )
        exp.monitor.check_reference(planned_reference, n * config.controller.ts, config.pid_period)
        exp.add_observer(exp.monitor)
    if hasattr(estimator, "observe"):
        exp.add_observer(estimator)
    add_fault_layers(exp)
    if config.controller.r_schedule:
        from twin.energy import BatterySchedule, RSchedule

        schedule = RSchedule.parse(config.controller.r_schedule)
        exp.battery = BatterySchedule(exp.mpc, schedule, config.robot.battery_soc, config.pid_period)
        exp.add_observer(exp.battery)
    return exp


def _avoidance(
    cfg: ExperimentConfig, world: Any, robot: Robot, reference: Any, mpc: Any, n_steps: int, settle: float
) -> tuple[Any, Any, Any, Any]:
    """The avoidance layers of ``cfg.avoidance`` around the robot, the reference and the MPC."""
    from twin.avoidance import Replanner
    from twin.avoidance.layers import (
        AvoidanceLayers,
        ObstacleMPC,
        PausedReference,
        ReplanHook,
        Sensing,
        StopLayer,
    )

    a = cfg.avoidance
    if "distances" not in robot.capabilities:
        raise ConfigError(f"avoidance.mode = {a.mode!r} needs a robot with distance sensors")
    params = getattr(robot, "params", None) or cfg.robot.params()
    sensing = Sensing(robot, a.sensors, params)
    if sensing.wants_laser and not sensing.use_laser:
        raise ConfigError(f"avoidance.sensors = {a.sensors!r}: this robot has no laser scanner")
    paused = PausedReference(reference)
    stop = StopLayer(robot, sensing, cfg.pid_period, reference=paused)
    obstacle_mpc = replan = None
    if a.mode == "mpc":
        footprints = world.footprints() if world is not None else []
        obstacle_mpc = ObstacleMPC(mpc, footprints, sensing, a.slots, a.margin, a.reach, params.body_radius)
        mpc = obstacle_mpc
    elif a.mode == "replan":
        if world is None or (world.goal is None and cfg.reference.goal is None):
            raise ConfigError("avoidance.mode = 'replan' needs a world and a goal (world.goal or --goal)")
        goal = cfg.reference.goal if cfg.reference.goal is not None else world.goal
        from twin.types import Pose2D

        replanner = Replanner(world, goal=Pose2D.of(goal), margin=a.margin, radius=params.body_radius)
        replan = ReplanHook(replanner, paused, sensing)
    extra = math.ceil(a.max_pause / cfg.controller.ts)
    layers = AvoidanceLayers(a.mode, paused, stop, obstacle_mpc, replan, n_steps, extra, settle)
    return stop, paused, mpc, layers


def add_fault_layers(exp: Experiment) -> None:
    """Wire fault injection, diagnosis and tolerance from the config (`twin.faults`), in that order, as
    the experiment's first observers: a fault takes effect at a sample before the monitor sees it, and
    the monitor's residuals are ready for any observer added later (the recorder)."""
    cfg = exp.config
    if cfg.faults:
        from twin.faults.inject import FaultInjector

        exp.injector = FaultInjector(exp.robot, cfg.faults, seed=cfg.run.seed)
        exp.add_observer(exp.injector)
    if cfg.diagnosis.enabled:
        from twin.faults.diagnosis import DiagnosisMonitor, Thresholds

        params = getattr(exp.robot, "params", None)
        kwargs: dict[str, Any] = {"params": params} if params is not None else {}
        motor = getattr(getattr(exp.robot, "plant", None), "motor_model", None)
        if motor is not None:  # the wheel model is the simulated plant's motor
            kwargs["motor"] = motor
        exp.diagnosis = DiagnosisMonitor(exp.pid_period, Thresholds.of(cfg.diagnosis), **kwargs)
        exp.add_observer(exp.diagnosis)
        from twin.faults.tolerance import ToleranceStrategy, TolerantMPC

        if cfg.tolerance.enabled and isinstance(exp.mpc, TolerantMPC):
            exp.tolerance = ToleranceStrategy(exp, cfg.tolerance.critical_wheels)
            exp.diagnosis.listeners.append(exp.tolerance)
