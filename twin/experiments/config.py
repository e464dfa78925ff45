"""The experiment as data: one nested, typed configuration, read from and written to TOML.

Sections (TOML tables) and what they configure, each field declared once with its unit and range
(``twin.schema``; ``twin run --keys`` prints them all):

    [robot]        the plant (``twin`` physics or the paper's ``kinematic`` plant) and its parameters
    [[robot.wheels]] per-wheel parameters (none: nominal; else exactly three tables, wheel 1..3)
    [robot.odometry] the robot's own odometry model (wheel radii, L, encoder resolution)
    [world]        the world in the scene (`twin.worlds`: walls, boxes, cylinders, moving obstacles, other
                   robots, start, goal), inline in the worlds' own TOML layout or ``load = NAME|FILE``
    [reference]    the path-planning layer's reference (``kind = "plan"``: the map planner to a goal) and
                   the start pose
    [avoidance]    obstacle avoidance between the MPC and J: off, stop, mpc (half-planes), replan
    [estimator]    what the MPC sees: truth or odometry, plus the paper's injected error
    [controller]   the MPC variant and its settings (paper §3.2 defaults)
    [pid]          the wheel-speed PID (period Ts / 10 unless set)
    [run]          run length and seed
    [[faults]]     faults injected at a time (`twin.faults.kinds`): kind, wheel 1..3 or none, t, value
    [diagnosis]    the fault-diagnosis monitor (`twin.faults.diagnosis`) and its thresholds
    [tolerance]    the fault-tolerance strategy (`twin.faults.tolerance`)

Defaults are the paper's scenario (§3.2): LPV-MPC, Ts = 0.5 s, Hp = 5, Q = I, R = 0, |u| ≤ 0.5,
|Δu| ≤ 0.25 per step, 0 ≤ x ≤ 5 m, 0 ≤ y ≤ 2 m, x0 = (2.4 m, 1 m, 0.6747 rad), the lemniscate (centred on
x0, see `twin.planning`) for one period, PID at Ts / 10, on the physical twin, estimate = ground truth +
the injected error (uniform in ±(0.05 m, 0.05 m, 2°)).

Precedence (``resolve``): defaults ← TOML file ← dotted overrides (e.g. the CLI's options). An unknown or
bad key is a one-line `ConfigError` naming its dotted path (``controller.horizon``). ``to_toml`` writes
every value, so a run folder's ``config.toml`` reruns the same run bit for bit.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import tomli_w

from twin.control.mpc.config import CONTROLLERS, MPCConfig
from twin.errors import ConfigError
from twin.estimation.injected import DISTRIBUTIONS, SOURCES
from twin.faults import thresholds as th
from twin.faults.kinds import FAULT_KINDS, check_fault
from twin.params import ROBOTINO4, OdometryParams, RobotParams, WheelParams
from twin.planning.references import PLAN, REFERENCES
from twin.robot import PLANTS
from twin.schema import Section, describe, param, section, sections, set_dotted

PAPER_X0 = (2.4, 1.0, 0.6747)
"""The paper's initial state (x [m], y [m], θ [rad])."""
MAX_DURATION = 3600.0
"""Longest run accepted in [s] of simulated time."""
MAX_PID_PER_MPC = 1000
"""Most PID periods per MPC period."""
PHYSICS_TIMESTEP = 0.002
"""The twin's physics timestep in [s] (``twin.params.RobotParams.timestep``); rates must be multiples."""


class RobotConfig(Section):
    """The plant and its physical parameters (per-wheel: `twin.params.WheelParams`; the robot's own
    odometry model: `twin.params.OdometryParams`)."""

    PATH = "robot"

    plant: str = param("twin", choices=PLANTS, doc="twin: MuJoCo physics; kinematic: the paper's plant")
    floor_friction: float | None = param(
        None,
        kind="float",
        lo=0.0,
        hi=5.0,
        lo_open=True,
        optional=True,
        doc="floor's sliding friction (MuJoCo takes a pair's larger: below the rollers' 0.9, use friction)",
    )
    friction: float | None = param(
        None,
        kind="float",
        lo=0.0,
        hi=5.0,
        lo_open=True,
        optional=True,
        doc="sliding friction of the roller-floor contacts: sets floor and rollers (None: the model's)",
    )
    com_offset: tuple[float, float] = param(
        (0.0, 0.0),
        unit="m",
        lo=-0.1,
        hi=0.1,
        doc="chassis centre of mass (x, y) off the robot's centre, robot frame (x forward)",
    )
    battery_soc: float = param(
        1.0, lo=0.0, hi=1.0, doc="battery's state of charge at the start (1 = full), drained by energy_j"
    )
    wheels: tuple[WheelParams, ...] = sections(WheelParams, "per-wheel parameters: none or three", max_len=3)
    odometry: OdometryParams = section(OdometryParams, "what the robot's odometry assumes")

    def check(self) -> None:
        if len(self.wheels) not in (0, 3):
            self.fail("wheels", f"must list no wheel or all three, got {len(self.wheels)}")
        if self.friction is not None and (
            self.floor_friction is not None or any(w.roller_friction is not None for w in self.wheels)
        ):
            self.fail("friction", "sets floor and rollers: leave floor_friction and roller_friction unset")

    def params(self) -> RobotParams:
        """The robot's parameters with these wheels (``friction`` on every wheel's roller-floor contacts),
        this odometry model and centre-of-mass offset."""
        p = ROBOTINO4
        wheels = self.wheels or p.wheels
        if self.friction is not None:
            wheels = tuple(replace(w, roller_friction=self.friction) for w in wheels)
        return replace(p, wheels=tuple(wheels), odometry=self.odometry, com_offset=self.com_offset)

    @property
    def floor(self) -> float | None:
        """The floor's own friction (for the chassis and bumper contacts), None: the scene's."""
        return self.friction if self.friction is not None else self.floor_friction


WORLD_DOC = (
    "the world (twin.worlds): its TOML layout inline (bounds, walls, obstacles, moving, robots, start, "
    "goal), or load = 'lab' | 'box' | 'clutter:SEED' | FILE; empty: the bare floor"
)
AVOID_MODES = ("off", "stop", "mpc", "replan")
"""Avoidance modes (`twin.avoidance.layers`)."""
AVOID_SENSORS = ("ir", "laser", "both")
"""Which range sensors the avoidance layer uses."""



class ReferenceConfig(Section):
    """The path-planning layer's time-parameterised reference and the start pose."""

    PATH = "reference"

    kind: str = param(
        "lemniscate", choices=(*REFERENCES, PLAN), doc="the reference (twin.planning); plan: map planner"
    )
    params: dict[str, Any] = param(
        {}, kind="table", doc="the reference's keyword options, e.g. period [s] (twin.planning.references)"
    )
    x0: tuple[float, float, float] | None = param(
        None,
        kind="vector",
        size=3,
        lo=-1e3,
        hi=1e3,
        optional=True,
        doc="start pose [m, m, rad]; None: the paper's x0 on its lemniscate, the world's start for a plan, "
        "else the reference's start",
    )
    goal: tuple[float, float, float] | None = param(
        None, kind="vector", size=3, lo=-1e3, hi=1e3, optional=True,
        doc="plan: goal pose [m, m, rad] (None: the world's goal)",
    )


class EstimatorConfig(Section):
    """State estimation: what the MPC sees of the robot's pose."""

    PATH = "estimator"

    source: str = param("truth", choices=SOURCES, doc="ground truth or the robot's odometry")
    noise: float = param(1.0, lo=0.0, hi=100.0, doc="scale of the paper's injected error (0 = off)")
    distribution: str = param("uniform", choices=DISTRIBUTIONS, doc="uniform in ±bound or gaussian σ = bound")


class ControllerConfig(MPCConfig):
    """The high-level control layer: which MPC (``kind``) and its settings (`twin.control.MPCConfig`,
    where each is declared); the robust MPC's estimation-error bound defaults to the injected error's."""

    PATH = "controller"

    e0_bound: tuple[float, float, float] | None = param(
        None,
        kind="vector",
        size=3,
        unit="m, m, rad",
        lo=0.0,
        hi=10.0,
        optional=True,
        doc="robust: estimation error bound (None: the injected error's, estimator.noise × paper)",
    )
    kind: str = param("lpv", choices=CONTROLLERS, doc="lpv, nominal (θ frozen), robust (§4), nmpc (RTI)")
    r_schedule: str = param(
        "",
        doc="R = r(SOC) I from the battery's charge: 'linear:R_FULL,R_EMPTY' or 'points:SOC:R,...' ('': r)",
    )

    def check(self) -> None:
        super().check()
        if self.r_schedule:
            from twin.energy import RSchedule

            RSchedule.parse(self.r_schedule)
        if not any(self.q):
            self.fail("q", "must have at least one weight > 0, got (0, 0, 0)")

    def mpc_config(self, default_e0: tuple[float, float, float]) -> MPCConfig:
        """The `MPCConfig` this section describes (``default_e0`` [m, m, rad] when e0_bound is None)."""
        settings = {k: getattr(self, k) for k in MPCConfig.keys()}
        if settings["e0_bound"] is None:
            settings["e0_bound"] = default_e0
        return MPCConfig(**settings)


class PIDConfig(Section):
    """The wheel-speed PID loops (`twin.control.pid`)."""

    PATH = "pid"

    period: float | None = param(
        None,
        kind="float",
        unit="s",
        lo=0.0,
        hi=10.0,
        lo_open=True,
        optional=True,
        doc="PID period (None: Ts / 10)",
    )
    kp: float = param(0.5, lo=0.0, hi=100.0, doc="proportional gain [-]")
    ki: float = param(8.0, unit="1/s", lo=0.0, hi=1000.0, doc="integral gain")


class AvoidanceConfig(Section):
    """Obstacle avoidance (paper Fig. 1), `twin.avoidance.layers`: ``stop`` brakes before contact
    and resumes (the reference clock waits), ``mpc`` puts the map's and the sensed obstacles into the MPC
    as half-planes, ``replan`` plans again around what the sensors see (needs a world with a goal)."""

    PATH = "avoidance"

    mode: str = param("off", choices=AVOID_MODES, doc="off, stop, mpc or replan")
    sensors: str = param("ir", choices=AVOID_SENSORS, doc="the nine IR sensors, the laser scanner or both")
    margin: float = param(
        0.08, unit="m", lo=0.0, hi=1.0, doc="clearance beyond the body radius kept by the planner and the MPC"
    )
    slots: int = param(6, lo=1, hi=32, doc="mpc: half-planes per predicted step (nearest obstacles)")
    reach: float = param(1.5, unit="m", lo=0.0, hi=20.0, lo_open=True, doc="mpc: obstacles nearer than this")
    max_pause: float = param(
        60.0, unit="s", lo=0.0, hi=MAX_DURATION, doc="how much longer a run may last for the stops"
    )
    goal_tolerance: float = param(
        0.05,
        unit="m",
        lo=0.0,
        hi=10.0,
        lo_open=True,
        doc="reached_goal: the true position (a planned run's: averaged over its last 2 s) within this",
    )


class RunSettings(Section):
    """Run length and seed."""

    PATH = "run"

    duration: float | None = param(
        None,
        kind="float",
        unit="s",
        lo=0.0,
        hi=MAX_DURATION,
        lo_open=True,
        optional=True,
        doc="simulated time (None: one period of the reference)",
    )
    seed: int = param(0, lo=0, hi=2**32 - 1, doc="seed of every random draw (injected error, noise)")


class FaultConfig(Section):
    """One injected fault (`twin.faults.kinds`: kinds, values and their ranges)."""

    PATH = "faults[]"

    kind: str = param("locked", choices=FAULT_KINDS, doc="what fails")
    wheel: int | None = param(None, kind="int", lo=1, hi=3, optional=True, doc="wheel 1..3 (None: no wheel)")
    t: float = param(0.0, unit="s", lo=0.0, hi=MAX_DURATION, doc="onset time")
    value: float | None = param(
        None,
        kind="float",
        lo=-100.0,
        hi=100.0,
        optional=True,
        doc="the value of weak, worn, encoder_noise, gyro_bias (twin.faults.kinds)",
    )

    def check(self) -> None:
        try:
            check_fault(self.kind, self.wheel, self.t, self.value, where=self.path() or "faults")
        except ConfigError as e:
            raise ConfigError(str(e)) from None


class DiagnosisConfig(Section):
    """The fault-diagnosis monitor: residuals at the PID rate, change detection, isolation.

    Default thresholds were set from fault-free runs under the paper's injected error (how:
    `twin.faults.thresholds`, reproduced by ``twin faults --calibrate``)."""

    PATH = "diagnosis"

    enabled: bool = param(True, doc="run the monitor (residual columns, detections in summary.json)")
    speed_threshold: float = param(
        th.SPEED_THRESHOLD,
        unit="rad/s",
        lo=0.0,
        hi=100.0,
        lo_open=True,
        doc="wheel-model residual |measured - motor model| (ramp into lag, × K) that counts as a change",
    )
    confirm: int = param(
        th.CONFIRM, lo=1, hi=100, doc="consecutive PID samples above it that confirm a fault"
    )
    yaw_window: float = param(
        th.YAW_WINDOW, unit="s", lo=0.1, hi=600.0, doc="memory of the gyro-vs-encoder regression (worn, bias)"
    )
    worn_threshold: float = param(
        th.WORN_THRESHOLD, lo=0.0, hi=0.5, lo_open=True, doc="estimated radius loss that counts as worn [-]"
    )
    bias_threshold: float = param(
        th.BIAS_THRESHOLD, unit="rad/s", lo=0.0, hi=5.0, lo_open=True, doc="estimated gyro bias that counts"
    )
    noise_threshold: float = param(
        th.NOISE_THRESHOLD,
        unit="rad/s",
        lo=0.0,
        hi=100.0,
        lo_open=True,
        doc="RMS of the wheel-model residual's sample-to-sample change that counts as encoder noise",
    )
    hold: float = param(
        th.HOLD, unit="s", lo=0.0, hi=60.0, doc="how long a slow statistic (worn, bias, noise) must stay over"
    )


class ToleranceConfig(Section):
    """The fault-tolerance strategy: what the MPC and the wheel loops do on a confirmed fault."""

    PATH = "tolerance"

    enabled: bool = param(True, doc="reconfigure on confirmed faults (needs diagnosis.enabled)")
    critical_wheels: int = param(
        2, lo=1, hi=3, doc="faulty wheels that make a controlled stop and a handover event"
    )


class ExperimentConfig(Section):
    """One experiment: everything that decides its result (output options live in the CLI)."""

    PATH = ""

    robot: RobotConfig = section(RobotConfig)
    world: dict[str, Any] = param({}, kind="table", doc=WORLD_DOC)
    reference: ReferenceConfig = section(ReferenceConfig)
    estimator: EstimatorConfig = section(EstimatorConfig)
    controller: ControllerConfig = section(ControllerConfig)
    pid: PIDConfig = section(PIDConfig)
    avoidance: AvoidanceConfig = section(AvoidanceConfig)
    run: RunSettings = section(RunSettings)
    faults: tuple[FaultConfig, ...] = sections(FaultConfig, "injected faults", max_len=100)
    diagnosis: DiagnosisConfig = section(DiagnosisConfig)
    tolerance: ToleranceConfig = section(ToleranceConfig)

    def check(self) -> None:
        for i, f in enumerate(self.faults):
            if f.kind == "free" and self.robot.plant == "kinematic":
                raise ConfigError(
                    f"faults[{i}]: 'free' needs the twin plant (an unpowered wheel's motion is set by forces "
                    "the kinematic plant does not model)"
                )
        ts, period = self.controller.ts, self.pid_period
        n_pid = ts / period
        if abs(n_pid - round(n_pid)) > 1e-9 * n_pid or round(n_pid) < 1:
            hint = " (pid.period defaults to controller.ts / 10)" if self.pid.period is None else ""
            raise ConfigError(
                f"controller.ts = {ts:g} s must be an integer multiple of pid.period = {period:g} s{hint}"
            )
        if round(n_pid) > MAX_PID_PER_MPC:
            raise ConfigError(f"controller.ts / pid.period must be <= {MAX_PID_PER_MPC}, got {round(n_pid)}")
        n_phys = period / PHYSICS_TIMESTEP
        if abs(n_phys - round(n_phys)) > 1e-9 * n_phys or round(n_phys) < 1:
            hint = " (pid.period defaults to controller.ts / 10)" if self.pid.period is None else ""
            raise ConfigError(
                f"pid.period = {period:g} s must be an integer multiple of the physics timestep "
                f"{PHYSICS_TIMESTEP:g} s{hint}"
            )
        if self.run.duration is not None and self.run.duration < ts:
            raise ConfigError(
                f"run.duration must be >= controller.ts = {ts:g} s (one MPC step), got {self.run.duration:g}"
            )

    @property
    def pid_period(self) -> float:
        """The PID period in [s] (Ts / 10 unless set)."""
        return self.pid.period if self.pid.period is not None else self.controller.ts / 10.0

    def with_overrides(self, overrides: Mapping[str, Any]) -> ExperimentConfig:
        """A copy with dotted-key values set, e.g. ``{"controller.horizon": 10}`` (validated)."""
        data = self.to_dict()
        for key, value in overrides.items():
            set_dotted(data, key, value)
        return ExperimentConfig.from_dict(data)

    def to_toml(self) -> str:
        """TOML text of every set value."""
        return tomli_w.dumps(self.to_dict())


def load_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The plain data of a TOML file (not yet validated); a one-line ConfigError when it is missing,
    empty, binary, not UTF-8 or not TOML (`twin._validate.read_toml`)."""
    from twin._validate import read_toml

    return read_toml(what, path)


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` on top, table by table (lists, e.g. ``[[robot.wheels]]``, are replaced)."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def resolve(
    toml_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    base: Mapping[str, Any] | None = None,
    profile: Mapping[str, Any] | None = None,
) -> ExperimentConfig:
    """Defaults ← dotted ``base`` (a command's own defaults) ← ``profile`` (a calibration profile's data,
    `twin.experiments.profiles.load_profile`) ← TOML file ← dotted ``overrides`` (None values ignored),
    validated; an error in the file names it."""
    data: dict[str, Any] = {}
    for key, value in (base or {}).items():
        set_dotted(data, key, value)
    if profile is not None:
        data = merge(data, profile)
    if toml_path is not None:
        file_data = load_toml(toml_path)
        try:
            ExperimentConfig.from_dict(file_data)
        except ConfigError as e:
            raise ConfigError(f"{Path(toml_path).name}: {e}") from None
        data = merge(data, file_data)
    for key, value in (overrides or {}).items():
        if value is not None:
            set_dotted(data, key, value)
    return ExperimentConfig.from_dict(data)


def is_paper_lemniscate(cfg: ExperimentConfig) -> bool:
    """True for the paper's lemniscate (at most its period or heading mode changed)."""
    r = cfg.reference
    return r.kind == "lemniscate" and set(r.params) <= {"period", "heading"}


def _fmt(v: str) -> str:
    return v if len(v) < 40 else v[:37] + "..."


def reference_text() -> str:
    """Every configuration key with its default, unit, range and meaning, one per line."""
    rows = describe(ExperimentConfig)
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{k:<{w}}  {_fmt(d):<22} {u:<28} {doc}" for k, d, u, doc in rows)
