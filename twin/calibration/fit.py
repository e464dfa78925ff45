"""Fit the twin to recorded drives by replaying their command streams (simulation-based least squares).

The residual is what the twin does minus what the robot did, at the log's odometry (and truth) samples:
odometry x, y [m] and 0.2 m/rad × θ, and the same for ground truth where the log has it. Parameters
(`FITTABLE`) live in the robot's configuration (`twin.params.WheelParams`, `OdometryParams`,
`RobotParams.com_offset`), so the result is a profile the experiment config takes.

Replaying the physical twin for every finite difference would cost minutes, so the fit is an output
space mapping (Bandler et al., "Space mapping: the state of the art", IEEE T-MTT 52(1), 2004): a fast
kinematic surrogate (the wheel angles the twin produced, mapped through the per-wheel rolling radii, J⁻¹,
and the odometry model) is corrected by the twin's residual at the current estimate,
``r(p) ≈ r_kin(p) + (r_twin(p_k) - r_kin(p_k)) + J_phys (p - p_k)``, and minimised with
`scipy.optimize.least_squares` (trust-region reflective, within bounds); the twin replays once per
outer iteration and log, plus once per physics-only parameter (a forward difference: friction and
the centre-of-mass offset act through forces the surrogate does not have, the wheel loops' K and τ
through the wheel angles it takes from the replay). The outer iteration keeps the iterate whose replay
matches best. The uncertainty of each parameter is from the last linearisation's Jacobian (and, when
the outer iteration stops before it converges, how far its shrinking steps have left to go),
``cov = c s² (JᵀJ)⁻¹`` with ``s²`` the residual variance and ``c`` the residuals' correlation time in
samples (`residual_correlation`: a drift along a log is one error, not one per sample); the singular
values of J with each column scaled by its parameter's bound width say how well the logs determine the
parameters together, and a parameter whose σ exceeds `VAGUE` of its bounds' width is reported as not
identifiable. The σ is local: where the twin's response is rough (step starts that saturate the motors
and slip), the fit can stop in a spurious minimum that the σ does not cover.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from twin import kinematics
from twin.calibration.logs import DriveLog
from twin.control.pid import WheelPID
from twin.errors import ConfigError
from twin.params import ROBOTINO4, RobotParams
from twin.robot.plants import TwinRobot
from twin.robot.sim import Perturbation, Twin

ROTATION_LENGTH = 0.2
"""Weight of heading residuals in [m/rad]: a heading error counts like the displacement it makes at the
chassis rim (radius 0.2265 m)."""
CONTROL_PERIOD = 0.01
"""The twin's control period in a replay [s] (as `twin serve` and `twin mirror` run it)."""
VAGUE = 0.25
"""A parameter whose 1σ exceeds this fraction of its bounds' width is reported as not identifiable."""
RESIDUAL_RATE = 10.0
"""Odometry and truth samples used per second of log [Hz] (each stream thinned to this)."""


@dataclass(frozen=True)
class FitParam:
    """One parameter the calibration can fit: its nominal value, bounds and what it needs to be seen."""

    name: str
    nominal: float
    lo: float
    hi: float
    unit: str
    doc: str
    physics: bool = False
    """True: no effect on the kinematic surrogate (a forward difference on the twin is used)."""


FITTABLE: dict[str, FitParam] = {
    p.name: p
    for p in (
        *(
            FitParam(f"radius_scale{i}", 1.0, 0.85, 1.15, "-", f"wheel {i}'s rolling radius / 0.0625 m")
            for i in (1, 2, 3)
        ),
        *(
            FitParam(
                f"odometry_radius{i}",
                ROBOTINO4.odometry_wheel_radius,
                0.05,
                0.07,
                "m",
                f"radius the odometry assumes for wheel {i}",
            )
            for i in (1, 2, 3)
        ),
        FitParam(
            "odometry_radius",
            ROBOTINO4.odometry_wheel_radius,
            0.05,
            0.07,
            "m",
            "radius the odometry assumes, all wheels",
        ),
        FitParam(
            "odometry_wheel_distance", ROBOTINO4.wheel_distance, 0.14, 0.23, "m", "L the odometry assumes"
        ),
        FitParam("gyro_scale", 1.0, 0.9, 1.1, "-", "gyro scale factor"),
        FitParam(
            "roller_friction",
            ROBOTINO4.roller_friction,
            0.2,
            1.5,
            "-",
            "roller-floor sliding friction, all wheels",
            physics=True,
        ),
        *(
            FitParam(
                f"wheel_gain{i}",
                1.0,
                0.8,
                1.2,
                "-",
                f"wheel {i}'s loop gain K: reached / commanded wheel speed",
                physics=True,
            )
            for i in (1, 2, 3)
        ),
        *(
            FitParam(
                f"response_time{i}",
                ROBOTINO4.motor_lag,
                0.001,
                0.1,
                "s",
                f"wheel {i}'s motor lag τ behind the controller's ramp",
                physics=True,
            )
            for i in (1, 2, 3)
        ),
        *(
            FitParam(
                f"com_offset_{axis}",
                0.0,
                -0.05,
                0.05,
                "m",
                f"chassis centre of mass off the robot's centre along its {axis}",
                physics=True,
            )
            for axis in ("x", "y")
        ),
    )
}
"""Parameters by name (`twin calibrate --fit NAME,...`)."""


def default_fit(params: RobotParams) -> tuple[str, ...]:
    """The parameters fitted unless ``--fit`` says otherwise: per-wheel rolling and odometry radii, and L
    or the gyro scale (whichever the odometry uses for its heading)."""
    head = "gyro_scale" if params.odometry.heading == "gyro" else "odometry_wheel_distance"
    return (*(f"radius_scale{i}" for i in (1, 2, 3)), *(f"odometry_radius{i}" for i in (1, 2, 3)), head)


def parse_fit(text: str | None, params: RobotParams) -> tuple[str, ...]:
    """``--fit`` as parameter names (comma-separated); ConfigError names the unknown ones."""
    if text is None:
        return default_fit(params)
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in FITTABLE]
    if bad or not names:
        raise ConfigError(
            f"--fit: unknown parameter {', '.join(bad) or repr(text)}; valid: {', '.join(FITTABLE)}"
        )
    if "odometry_radius" in names and any(n.startswith("odometry_radius") and n[-1].isdigit() for n in names):
        raise ConfigError("--fit: give odometry_radius (all wheels) or odometry_radius1..3, not both")
    if len(set(names)) != len(names):
        raise ConfigError(f"--fit lists a parameter twice: {text!r}")
    return names


def get_value(params: RobotParams, name: str) -> float:
    """The value of fit parameter ``name`` in ``params``."""
    if name.startswith("radius_scale"):
        return params.wheels[int(name[-1]) - 1].radius_scale
    if name == "odometry_radius":
        return float(np.mean(params.odometry_wheel_radii))
    if name.startswith("odometry_radius"):
        return float(params.odometry_wheel_radii[int(name[-1]) - 1])
    if name == "odometry_wheel_distance":
        return params.odometry_wheel_distance
    if name == "gyro_scale":
        return params.odometry.gyro_scale
    if name == "roller_friction":
        mu = params.wheels[0].roller_friction
        return params.roller_friction if mu is None else mu
    if name.startswith("wheel_gain"):
        return params.wheels[int(name[-1]) - 1].loop_gain
    if name.startswith("response_time"):
        return float(params.wheel(int(name[-1]) - 1).response_time)  # type: ignore[arg-type]
    if name in ("com_offset_x", "com_offset_y"):
        return float(params.com_offset["xy".index(name[-1])])
    raise ConfigError(f"unknown fit parameter {name!r}")


def with_values(params: RobotParams, values: dict[str, float]) -> RobotParams:
    """``params`` with the fit parameters ``values`` set."""
    wheels = list(params.wheels)
    odo = params.odometry
    radii = list(params.odometry_wheel_radii)
    com = list(params.com_offset)
    set_radii = False
    for name, v in values.items():
        v = float(v)
        if name.startswith("radius_scale"):
            i = int(name[-1]) - 1
            wheels[i] = replace(wheels[i], radius_scale=v)
        elif name == "odometry_radius":
            radii, set_radii = [v, v, v], True
        elif name.startswith("odometry_radius"):
            radii[int(name[-1]) - 1], set_radii = v, True
        elif name == "odometry_wheel_distance":
            odo = replace(odo, wheel_distance=v)
        elif name == "gyro_scale":
            odo = replace(odo, gyro_scale=v)
        elif name == "roller_friction":
            wheels = [replace(w, roller_friction=v) for w in wheels]
        elif name.startswith("wheel_gain"):
            i = int(name[-1]) - 1
            wheels[i] = replace(wheels[i], loop_gain=v)
        elif name.startswith("response_time"):
            i = int(name[-1]) - 1
            wheels[i] = replace(wheels[i], response_time=v)
        elif name in ("com_offset_x", "com_offset_y"):
            com["xy".index(name[-1])] = v
        else:
            raise ConfigError(f"unknown fit parameter {name!r}")
    if set_radii:
        odo = replace(odo, wheel_radii=tuple(radii))
    return replace(params, wheels=tuple(wheels), odometry=odo, com_offset=(com[0], com[1]))


# ---------------------------------------------------------------------------------------- replay
@dataclass(frozen=True)
class Trace:
    """A replay on the control-period grid: times [s], truth and odometry poses, wheel angles [rad]."""

    t: np.ndarray
    truth: np.ndarray
    odometry: np.ndarray
    angles: np.ndarray


def command_at(log: DriveLog, t: np.ndarray) -> np.ndarray:
    """The command in effect at times ``t`` (zero before the first)."""
    idx = np.searchsorted(log.command_t, t + 1e-9, side="right") - 1
    out = log.commands[np.clip(idx, 0, None)].copy()
    out[idx < 0] = 0.0
    return out


def replay(
    log: DriveLog,
    params: RobotParams,
    *,
    pid_period: float = 0.05,
    floor_friction: float | None = None,
    robot: TwinRobot | None = None,
) -> Trace:
    """The twin driven by the log's commands from its start pose until its end (`Trace`)."""
    if robot is None:
        twin = Twin(
            params, control_period=CONTROL_PERIOD, perturbation=Perturbation(floor_friction=floor_friction)
        )
        robot = TwinRobot(twin, WheelPID(pid_period, limit=twin.wheel_speed_limit))
    plant = robot.plant
    robot.reset(log.start_pose())
    n = math.floor(log.duration / CONTROL_PERIOD + 1e-9) + 1
    t = log.start + CONTROL_PERIOD * np.arange(n)
    cmds = command_at(log, t)
    truth, odo, ang = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    last = None
    for k in range(n):
        p, o = plant.pose(), plant.odometry()
        truth[k] = p.x, p.y, p.theta
        odo[k] = o.x, o.y, o.theta
        ang[k] = plant.wheel_angles()
        if k == n - 1:
            break
        c = cmds[k]
        if last is None or not np.array_equal(c, last):
            robot.command(c)
            last = c
        robot.advance(CONTROL_PERIOD)
    truth[:, 2] = np.unwrap(truth[:, 2])
    return Trace(t, truth, odo, ang)


def _integrate(start: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Poses from local displacements ``d`` (N-1, 3) from ``start``: heading at each step's middle."""
    th = start[2] + np.concatenate([[0.0], np.cumsum(d[:, 2])])
    mid = th[:-1] + 0.5 * d[:, 2]
    c, s = np.cos(mid), np.sin(mid)
    dx = c * d[:, 0] - s * d[:, 1]
    dy = s * d[:, 0] + c * d[:, 1]
    return np.column_stack(
        [
            start[0] + np.concatenate([[0.0], np.cumsum(dx)]),
            start[1] + np.concatenate([[0.0], np.cumsum(dy)]),
            th,
        ]
    )


def kinematic_trace(trace: Trace, params: RobotParams) -> Trace:
    """The surrogate: ``trace``'s wheel angles through the rolling radii and J⁻¹ (truth) and through the
    odometry model (odometry); no slip, no forces."""
    dphi = np.diff(trace.angles, axis=0)
    d_true = (dphi * params.wheel_radii) @ kinematics.jacobian_inverse(params).T
    odo_geom = replace(params, wheel_distance=params.odometry_wheel_distance)
    d_odo = (dphi * params.odometry_wheel_radii) @ kinematics.jacobian_inverse(odo_geom).T
    o = params.odometry
    if o.heading == "gyro":
        d_odo[:, 2] = o.gyro_scale * d_true[:, 2] + o.gyro_bias * CONTROL_PERIOD
    return Trace(
        trace.t, _integrate(trace.truth[0], d_true), _integrate(trace.odometry[0], d_odo), trace.angles
    )


# ------------------------------------------------------------------------------------- residuals
def _frame(log_pose: np.ndarray, sim_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and offset taking the replay's frame to the log's (both start at the same pose)."""
    dth = log_pose[2] - sim_pose[2]
    c, s = math.cos(dth), math.sin(dth)
    rot = np.array([[c, -s], [s, c]])
    return rot, log_pose[:2] - rot @ sim_pose[:2]


def _thin(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Indices of samples in [start, end], at most `RESIDUAL_RATE` per second."""
    idx = np.flatnonzero((t >= start) & (t <= end))
    if len(idx) < 2:
        return idx
    rate = (len(idx) - 1) / max(t[idx[-1]] - t[idx[0]], 1e-9)
    step = max(1, int(rate / RESIDUAL_RATE))
    return idx[::step]


def _stream_residual(t_log, p_log, t_sim, p_sim, at: np.ndarray | None = None) -> np.ndarray:
    if at is None:
        idx = _thin(t_log, t_sim[0], t_sim[-1])
        tl, pl = t_log[idx], p_log[idx]
    else:
        tl = at
        pl = np.column_stack([np.interp(tl, t_log, p_log[:, k]) for k in range(3)])
    ps = np.column_stack([np.interp(tl, t_sim, p_sim[:, k]) for k in range(3)])
    p0 = np.array([np.interp(t_sim[0], t_log, p_log[:, k]) for k in range(3)])
    rot, off = _frame(p0, p_sim[0])
    xy = ps[:, :2] @ rot.T + off
    dth = ps[:, 2] + (p0[2] - p_sim[0, 2]) - pl[:, 2]
    return np.column_stack([xy - pl[:, :2], ROTATION_LENGTH * dth]).ravel()


def _streams(log: DriveLog, trace: Trace, odometry_model: bool = False) -> list[np.ndarray]:
    r = [_stream_residual(log.odometry_t, log.odometry, trace.t, trace.odometry)]
    if log.truth is not None:
        r.append(_stream_residual(log.truth_t, log.truth, trace.t, trace.truth))
        if odometry_model:
            r.append(_odometry_vs_truth(log, trace))
    return r


def _odometry_vs_truth(log: DriveLog, trace: Trace) -> np.ndarray:
    """(odometry − truth) of the replay minus that of the robot, at the truth's thinned samples [m].

    A command that took effect a few ms earlier or later on the robot than in the replay moves the
    robot's odometry and truth alike, so this difference cancels the command timing the other two streams
    carry (a random walk of a few mm over a drive): what is left is how the odometry model counts the
    motion the wheels made (its radii and L against the rolling radii)."""
    lo = max(trace.t[0], log.odometry_t[0], log.truth_t[0])
    hi = min(trace.t[-1], log.odometry_t[-1], log.truth_t[-1])
    at = log.truth_t[_thin(log.truth_t, lo, hi)]
    r_odo = _stream_residual(log.odometry_t, log.odometry, trace.t, trace.odometry, at=at)
    r_truth = _stream_residual(log.truth_t, log.truth, trace.t, trace.truth, at=at)
    return r_odo - r_truth


def residuals(log: DriveLog, trace: Trace, odometry_model: bool = False) -> np.ndarray:
    """Replay minus robot at the log's (thinned) odometry and truth samples [m]; with
    ``odometry_model`` (a fit of the odometry's parameters) and truth, also `_odometry_vs_truth`."""
    return np.concatenate(_streams(log, trace, odometry_model))


def correlation_time(x: np.ndarray) -> float:
    """Integrated autocorrelation time of the series ``x`` in [samples] (1: independent samples).

    ``1 + 2 Σ ρ_k`` over the lags k ≥ 1 up to the first non-positive ρ_k, with ``ρ_k`` the correlation of
    ``x`` (not centred: a steady offset counts as correlated) with itself k samples on; at most len(x).
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    e = float(x @ x)
    if n < 2 or e == 0.0:
        return 1.0
    f = np.fft.rfft(x, 2 * n)
    rho = np.fft.irfft(f * np.conj(f))[1:n] / e
    stop = np.flatnonzero(rho <= 0.0)
    k = int(stop[0]) if stop.size else n - 1
    return float(min(1.0 + 2.0 * np.sum(rho[:k]), n))


def residual_correlation(
    logs: Sequence[DriveLog], traces: Sequence[Trace], odometry_model: bool = False
) -> float:
    """Samples per independent residual [-]: each residual component's `correlation_time`, weighted by
    its energy. Drift (a replay that runs off and stays off) is one piece of evidence however many samples
    show it, so the parameters' covariance is scaled by this factor."""
    num = den = 0.0
    for lg, tr in zip(logs, traces, strict=True):
        for block in _streams(lg, tr, odometry_model):
            for x in block.reshape(-1, 3).T:
                e = float(x @ x)
                num += correlation_time(x) * e
                den += e
    return num / den if den > 0.0 else 1.0


@dataclass(frozen=True)
class Discrepancy:
    """Twin vs robot over one log: position RMSE [m] and heading RMSE [rad] of odometry and truth."""

    odometry_position: float
    odometry_heading: float
    truth_position: float | None
    truth_heading: float | None

    @property
    def position(self) -> float:
        """The truth's position RMSE where the log has truth, else the odometry's [m]."""
        return self.truth_position if self.truth_position is not None else self.odometry_position


def discrepancy(log: DriveLog, trace: Trace) -> Discrepancy:
    """RMS twin-vs-robot deviations of a replay."""

    def rms(t, p):
        r = _stream_residual(t, p, trace.t, trace.odometry if p is log.odometry else trace.truth).reshape(
            -1, 3
        )
        return float(np.sqrt(np.mean(np.sum(r[:, :2] ** 2, axis=1)))), float(
            np.sqrt(np.mean((r[:, 2] / ROTATION_LENGTH) ** 2))
        )

    op, oh = rms(log.odometry_t, log.odometry)
    tp = th = None
    if log.truth is not None:
        tp, th = rms(log.truth_t, log.truth)
    return Discrepancy(op, oh, tp, th)


# ------------------------------------------------------------------------------------------- fit
@dataclass(frozen=True)
class ParamEstimate:
    """One fitted parameter: value, 1-σ uncertainty (NaN if it has no effect at all), start value,
    bounds; ``identifiable`` False also when the σ exceeds `VAGUE` of the bounds' width."""

    name: str
    value: float
    std: float
    start: float
    lo: float
    hi: float
    unit: str
    identifiable: bool

    def as_dict(self) -> dict[str, Any]:
        return dict(
            value=self.value,
            std=self.std,
            start=self.start,
            bounds=[self.lo, self.hi],
            unit=self.unit,
            identifiable=self.identifiable,
        )


@dataclass(frozen=True)
class CalibrationResult:
    """What `calibrate` found."""

    params: RobotParams
    estimates: tuple[ParamEstimate, ...]
    singular_values: np.ndarray
    before: tuple[Discrepancy, ...]
    after: tuple[Discrepancy, ...]
    holdout_before: tuple[Discrepancy, ...] = ()
    holdout_after: tuple[Discrepancy, ...] = ()
    iterations: int = 0
    replays: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    residual_correlation: float = 1.0
    """Samples per independent residual at the solution (`residual_correlation`); the σ include it."""

    @property
    def values(self) -> dict[str, float]:
        """Fitted values by name."""
        return {e.name: e.value for e in self.estimates}


def calibrate(
    logs: Sequence[DriveLog],
    params: RobotParams = ROBOTINO4,
    fit: Sequence[str] | None = None,
    *,
    holdout: Sequence[DriveLog] = (),
    pid_period: float = 0.05,
    floor_friction: float | None = None,
    max_outer: int = 4,
    tol: float = 1e-5,
    on_replay: Callable[[int], None] | None = None,
) -> CalibrationResult:
    """Fit ``fit`` (names in `FITTABLE`) so the twin replays ``logs`` as the robot drove them.

    Starts from ``params`` (e.g. a profile); checks the result on the ``holdout`` logs. See the module
    docstring for the method. ``max_outer`` bounds the twin replays (one per log per outer iteration);
    ``on_replay(n)`` is told after every ``n`` replays (a progress bar; at most `max_replays` in all).
    """
    if not logs:
        raise ConfigError("calibration needs at least one log")
    names = tuple(fit) if fit is not None else default_fit(params)
    f = _Fit(logs, params, names, pid_period, floor_friction, on_replay)
    p0 = np.clip(np.array([get_value(params, n) for n in names]), f.lo, f.hi)
    traces = f.run_all(p0, logs)
    before = tuple(discrepancy(lg, tr) for lg, tr in zip(logs, traces, strict=True))
    o = _outer_iterations(f, p0, traces, max_outer, tol)
    p, traces = o.p, o.traces
    after = tuple(discrepancy(lg, tr) for lg, tr in zip(logs, traces, strict=True))
    cov, sv, ident, corr = _uncertainty(f, o)
    notes: list[str] = []
    moving = np.zeros(len(p))
    if o.step >= tol and len(o.iterates) >= 3:
        moving, note = _still_to_go(o.iterates, p, f.width, max_outer)
        notes.append(note)
    estimates = _estimates(f, p, p0, cov, moving, ident, notes)
    fitted = f.params_of(p)
    hb = ha = ()
    if holdout:
        hb = tuple(discrepancy(lg, tr) for lg, tr in zip(holdout, f.run_all(p0, holdout), strict=True))
        ha = tuple(discrepancy(lg, tr) for lg, tr in zip(holdout, f.run_all(p, holdout), strict=True))
    return CalibrationResult(
        fitted, tuple(estimates), sv, before, after, hb, ha, o.iterations, f.replays, tuple(notes), corr
    )


class _Fit:
    """The fit's problem: the logs, the fitted parameters (bounds, which act through physics only), the
    twin's replays (counted) and the residuals of the twin and of its kinematic surrogate."""

    def __init__(self, logs: Sequence[DriveLog], params: RobotParams, names: tuple[str, ...],
                 pid_period: float, floor_friction: float | None,
                 on_replay: Callable[[int], None] | None) -> None:  # fmt: skip
        self.logs, self.params, self.names = logs, params, names
        self.specs = [FITTABLE[n] for n in names]
        self.lo = np.array([s.lo for s in self.specs])
        self.hi = np.array([s.hi for s in self.specs])
        self.width = self.hi - self.lo
        self.phys = np.array([s.physics for s in self.specs])
        self.om = any(n.startswith(("odometry_", "gyro_")) for n in names)  # the odometry model is fitted
        self.pid_period, self.floor_friction, self.on_replay = pid_period, floor_friction, on_replay
        self.replays = 0

    def params_of(self, p: np.ndarray) -> RobotParams:
        return with_values(self.params, dict(zip(self.names, p, strict=True)))

    def run_all(self, p: np.ndarray, which: Sequence[DriveLog]) -> list[Trace]:
        """The twin's replays of ``which`` with the values ``p``."""
        self.replays += len(which)
        rp = self.params_of(p)
        out = []
        for lg in which:
            out.append(replay(lg, rp, pid_period=self.pid_period, floor_friction=self.floor_friction))
            if self.on_replay is not None:
                self.on_replay(1)
        return out

    def kin_res(self, p: np.ndarray, traces: list[Trace]) -> np.ndarray:
        """The kinematic surrogate's residuals at ``p`` (the wheel angles of ``traces``)."""
        rp = self.params_of(p)
        pairs = zip(self.logs, traces, strict=True)
        return np.concatenate([residuals(lg, kinematic_trace(tr, rp), self.om) for lg, tr in pairs])

    def twin_res(self, traces: list[Trace]) -> np.ndarray:
        """The twin's residuals on the logs."""
        return np.concatenate([residuals(lg, tr, self.om) for lg, tr in zip(self.logs, traces, strict=True)])


@dataclass(frozen=True)
class _Outer:
    """Where the outer iteration stopped: the estimate kept, its replays and residuals, the last
    linearisation (`least_squares` result, None without an iteration), the iterates, the last step."""

    p: np.ndarray
    traces: list[Trace]
    r_final: np.ndarray
    res: Any
    iterations: int
    iterates: list[np.ndarray]
    step: float


def _outer_iterations(f: _Fit, p0: np.ndarray, traces: list[Trace], max_outer: int, tol: float) -> _Outer:
    """The space-mapping iteration (module docstring): per outer step the physics-only columns by forward
    differences, the corrected surrogate minimised, the twin replayed; keeps the best-matching iterate."""
    lo, hi, width, logs, om = f.lo, f.hi, f.width, f.logs, f.om
    p = p0.copy()
    res = None
    j_phys = np.zeros((0, 0))
    it = 0
    best: tuple[float, np.ndarray, list[Trace]] | None = None
    iterates = [p.copy()]
    step = math.inf
    for it in range(1, max_outer + 1):  # noqa: B007 (the count is reported)
        r_twin = f.twin_res(traces)
        cost = float(r_twin @ r_twin)
        if best is None or cost < best[0]:
            best = (cost, p.copy(), traces)
        shift = r_twin - f.kin_res(p, traces)
        j_phys = np.zeros((len(r_twin), len(p)))
        for k in np.flatnonzero(f.phys):
            h = 0.05 * width[k] * (1 if p[k] + 0.05 * width[k] <= hi[k] else -1)
            q = p.copy()
            q[k] += h
            r_q = np.concatenate(
                [residuals(lg, tr, om) for lg, tr in zip(logs, f.run_all(q, logs), strict=True)]
            )
            j_phys[:, k] = (r_q - r_twin) / h
        pk = p.copy()

        def model(q: np.ndarray, pk=pk, shift=shift, j_phys=j_phys, traces=traces) -> np.ndarray:
            return f.kin_res(q, traces) + shift + j_phys @ (q - pk)

        from scipy.optimize import least_squares  # here: its 0.4-0.7 s import waits for valid input

        res = least_squares(model, p, bounds=(lo, hi), x_scale=width, method="trf", xtol=1e-10, ftol=1e-12)
        step = np.max(np.abs(res.x - p) / width)
        p = res.x
        iterates.append(p.copy())
        traces = f.run_all(p, logs)
        if step < tol:
            break
    r_final = f.twin_res(traces)
    if best is not None and best[0] < float(r_final @ r_final):
        # the last step made the twin match worse (the surrogate's linearisation failed): keep the best
        _, p, traces = best
        r_final = f.twin_res(traces)
    return _Outer(p, traces, r_final, res, it, iterates, step)


def _uncertainty(f: _Fit, o: _Outer) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The covariance of the estimate, the singular values of the bound-scaled Jacobian, which parameters
    act at all and the residuals' correlation (samples per independent residual)."""
    p, r_final, res, width = o.p, o.r_final, o.res, f.width
    # uncertainty from the last linearisation's Jacobian (surrogate + physics columns), the residual
    # variance, and the residuals' correlation along each log
    jac = np.asarray(res.jac) if res is not None else np.zeros((1, len(p)))
    dof = max(len(r_final) - len(p), 1)
    corr = residual_correlation(f.logs, o.traces, f.om)
    s2 = float(r_final @ r_final) / dof * corr
    scaled = jac * width
    sv = np.linalg.svd(scaled, compute_uv=False)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > 1e-8 * (s[0] if len(s) else 1.0)
    cov = (vt[keep].T / s[keep] ** 2) @ vt[keep] * s2
    col = np.linalg.norm(scaled, axis=0)
    ident = col > 1e-6 * max(float(col.max()), 1e-300)
    return cov, sv, ident, corr


def _still_to_go(iterates: list[np.ndarray], p: np.ndarray, width: np.ndarray,
                 max_outer: int) -> tuple[np.ndarray, str]:  # fmt: skip
    """Not converged: how far the estimate may still move by its shrinking last steps, and the note."""
    d1, d2 = np.abs(iterates[-1] - iterates[-2]), np.abs(iterates[-2] - iterates[-3])
    # steps shrinking by a ratio q leave about last step × q / (1 - q) to go (q capped at 0.9)
    q = min(float(np.max(d1 / width)) / max(float(np.max(d2 / width)), 1e-300), 0.9)
    moving = np.maximum(np.abs(iterates[-1] - p), d1 * q / (1.0 - q))
    note = (
        f"not converged in {max_outer} outer iterations (the last step moved parameters by up to "
        f"{np.max(d1 / width):.1%} of their bounds); the σ include what is left to go"
    )
    return moving, note


def _estimates(f: _Fit, p: np.ndarray, p0: np.ndarray, cov: np.ndarray, moving: np.ndarray,
               ident: np.ndarray, notes: list[str]) -> list[ParamEstimate]:  # fmt: skip
    """Each parameter's estimate with its σ; a note in ``notes`` for each one the logs do not determine."""
    width = f.width
    estimates = []
    for k, sp in enumerate(f.specs):
        std = math.hypot(math.sqrt(max(cov[k, k], 0.0)), moving[k]) if ident[k] else math.nan
        if not ident[k]:
            notes.append(f"{sp.name}: no effect on these logs (not identifiable), left at {p[k]:.6g}")
        elif std > VAGUE * width[k]:
            ident[k] = False
            notes.append(
                f"{sp.name}: ± {std:.2g} {sp.unit}, more than {VAGUE:g} of its bounds' width: these logs "
                "hardly determine it (not identifiable)"
            )
        estimates.append(
            ParamEstimate(sp.name, float(p[k]), std, float(p0[k]), sp.lo, sp.hi, sp.unit, bool(ident[k]))
        )
    return estimates


def max_replays(n_logs: int, names: Sequence[str], n_holdout: int = 0, max_outer: int = 4) -> int:
    """The most twin replays `calibrate` makes: the start, then per outer iteration one per physics
    parameter's forward difference and one at the new estimate, each on every log; twice each hold-out."""
    n_phys = sum(FITTABLE[n].physics for n in names)
    return n_logs * (1 + max_outer * (1 + n_phys)) + 2 * n_holdout


def simulate_log(
    commands: tuple[np.ndarray, np.ndarray],
    params: RobotParams,
    *,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    floor_friction: float | None = None,
    pid_period: float = 0.05,
    odometry_rate: float = 50.0,
    truth: bool = True,
    name: str = "synthetic",
) -> DriveLog:
    """A log recorded from a simulated robot (``params``, e.g. perturbed) driven by ``commands`` (times [s],
    twists): its odometry at ``odometry_rate`` [Hz] and, with ``truth``, its true pose (a lab's tracking)."""
    tc, cmd = commands
    probe = DriveLog(name, tc, cmd, np.array([tc[0], tc[-1] + 1.0]), np.zeros((2, 3)))
    pose = np.asarray(start, dtype=float)
    probe = replace(probe, odometry=np.vstack([pose, pose]))
    tr = replay(probe, params, pid_period=pid_period, floor_friction=floor_friction)
    step = max(1, round(1.0 / (odometry_rate * CONTROL_PERIOD)))
    sel = slice(0, None, step)
    return DriveLog(
        name,
        tc,
        cmd,
        tr.t[sel],
        tr.odometry[sel],
        tr.t[sel] if truth else None,
        tr.truth[sel] if truth else None,
    )
