"""Identification of the wheel loop as in paper §3.1.2: a 1000 rpm motor set point step on the three motors
(the robot on the floor, so it spins in place), wheel speeds sampled every 10 ms, a first-order model
``G(s) = K / (τ s + 1)`` fitted by least squares (the paper found K = 1, τ = 0.05 s).

``loop="pid"`` steps the reference of the wheel-speed PID (J → PID → motor: the loop the MPC layer
drives); ``loop="motor"`` sends the set point straight to the motors (the twin's motor model alone).

The measured speed of a sample is what encoders give: the angle turned over the 10 ms sample interval
divided by 10 ms, time-stamped at the middle of the interval (a mean over an interval is the exact value
of a smooth signal at its middle to second order). The twin's instantaneous joint velocity chatters by up
to ±50 % of the step while the motors spin up (roller contacts against the stiff motor servo); the
encoder mean does not, and it is what the real robot reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin import kinematics
from twin._validate import choice, in_range, positive
from twin.control.pid import PIDGains, WheelPID
from twin.errors import ConfigError
from twin.params import ROBOTINO4, RobotParams
from twin.robot.plants import PLANTS, TwinRobot, make_plant
from twin.robot.sim import Perturbation

LOOPS = ("pid", "motor")
PAPER_K = 1.0
PAPER_TAU = 0.05
"""The paper's identified wheel loop: K [-] and τ [s]."""


@dataclass(frozen=True)
class FirstOrderFit:
    """``y(t) = K u (1 - exp(-(t - t0)/τ))`` fitted to one step response.

    Attributes:
        gain: K [-].
        tau: τ in [s].
        rms: RMS residual as a fraction of the step [-].
    """

    gain: float
    tau: float
    rms: float


@dataclass(frozen=True)
class MotorIdentification:
    """Samples and fits of a motor step.

    Attributes:
        t: Sample times in [s] (the step is at ``t_step``): 0, then the middles of the sample intervals.
        set_point: Motor set point per sample in [rpm] (N,).
        measured: Measured motor speeds in [rpm] (N, 3).
        fitted: The fitted first-order responses in [rpm] (N, 3).
        fits: One fit per motor.
        gain: K averaged over the three motors [-].
        tau: τ averaged over the three motors in [s].
        t_step: Time of the step in [s].
        step_rpm: Size of the step in [rpm].
        plant: ``twin`` or ``kinematic``.
        loop: ``pid`` or ``motor``.
        sample_period: Sample period in [s].
    """

    t: np.ndarray
    set_point: np.ndarray
    measured: np.ndarray
    fitted: np.ndarray
    fits: tuple[FirstOrderFit, FirstOrderFit, FirstOrderFit]
    gain: float
    tau: float
    t_step: float
    step_rpm: float
    plant: str
    loop: str
    sample_period: float


def first_order_step(t: np.ndarray, step: float, gain: float, tau: float, t0: float = 0.0) -> np.ndarray:
    """Response of K/(τs + 1) to a step of ``step`` at ``t0`` [s], for times ``t`` [s]."""
    dt = np.maximum(np.asarray(t, dtype=float) - t0, 0.0)
    return gain * step * (1.0 - np.exp(-dt / tau))


def fit_first_order(t: np.ndarray, y: np.ndarray, step: float, t0: float = 0.0) -> FirstOrderFit:
    """Least-squares K and τ of a step response ``y`` (same units as ``step``) to a step at ``t0`` [s]."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.size < 3:
        raise ConfigError(f"need >= 3 samples of t and y of equal length, got {t.shape} and {y.shape}")
    if step == 0.0:
        raise ConfigError("step must be non-zero")
    if not np.all(np.isfinite(y)):
        raise ConfigError("the measured step response has non-finite samples")
    mask = t >= t0
    tt, yy = t[mask], y[mask] / step

    def residual(p: np.ndarray) -> np.ndarray:
        return first_order_step(tt, 1.0, p[0], p[1], t0) - yy

    from scipy.optimize import least_squares  # here: its 0.4-0.7 s import waits for valid input

    sol = least_squares(residual, x0=[1.0, 0.05], bounds=([0.0, 1e-4], [10.0, 10.0]))
    k, tau = (float(v) for v in sol.x)
    return FirstOrderFit(gain=k, tau=tau, rms=float(np.sqrt(np.mean(sol.fun**2))))


def identify_motor(
    *,
    plant: str = "twin",
    loop: str = "pid",
    step_rpm: float = 1000.0,
    duration: float = 1.0,
    pre: float = 0.1,
    sample_period: float = 0.01,
    pid_period: float = 0.05,
    gains: PIDGains | None = None,
    params: RobotParams = ROBOTINO4,
    floor_friction: float | None = None,
) -> MotorIdentification:
    """Run the §3.1.2 step on ``plant`` and fit K, τ per motor.

    Args:
        plant: ``twin`` (physics) or ``kinematic``.
        loop: ``pid`` (step on the PID's reference) or ``motor`` (set point straight to the motors).
        step_rpm: Motor set point after the step in [rpm] (motor shaft, before the 32:1 gear).
        duration: Time recorded after the step in [s].
        pre: Time at rest recorded before the step in [s].
        sample_period: Sample period in [s] (the paper's 10 ms); also the plant's control period.
        pid_period: PID period in [s] (a multiple of ``sample_period``).
        gains: PID gains (default `PIDGains()`).
        params: The robot (e.g. a profile's: per-wheel loop gain K and response time τ).
        floor_friction: The floor's sliding friction (None: the scene's; twin plant only).
    """
    choice("plant", plant, PLANTS)
    choice("loop", loop, LOOPS)
    limit_rpm = params.motor_speed_limit_rpm
    step_rpm = in_range("step_rpm", step_rpm, -limit_rpm, limit_rpm)
    if step_rpm == 0.0:
        raise ConfigError(f"step_rpm must be non-zero, in [-{limit_rpm:g}, {limit_rpm:g}] rpm")
    duration = in_range("duration", duration, 0.05, 60.0)
    pre = in_range("pre", pre, 0.0, 10.0)
    sample_period = positive("sample_period", sample_period)
    extra = {} if floor_friction is None else {"perturbation": Perturbation(floor_friction=floor_friction)}
    robot = TwinRobot(
        make_plant(plant, sample_period, params, **extra),
        WheelPID(pid_period, gains, limit=params.wheel_speed_limit),
    )
    robot.reset((0.0, 0.0, 0.0))
    w_step = float(kinematics.rpm_to_wheel_speed(step_rpm, params.gear_ratio))
    n_pre = round(pre / sample_period)
    n_post = round(duration / sample_period)
    t_step = n_pre * sample_period
    ts, sp, meas = [0.0], [0.0], [np.zeros(3)]
    last = robot.plant.wheel_angles()
    for i in range(n_pre + n_post):
        on = i >= n_pre
        w = np.full(3, w_step if on else 0.0)
        if loop == "pid":
            robot.set_wheel_reference(w)
            robot.advance(sample_period)
        else:
            robot.plant.step(w)
        angles = robot.plant.wheel_angles()
        ts.append((i + 0.5) * sample_period)
        sp.append(step_rpm if on else 0.0)
        meas.append(kinematics.wheel_speed_to_rpm((angles - last) / sample_period, params.gear_ratio))
        last = angles
    t = np.array(ts)
    measured = np.array(meas)
    fits = tuple(fit_first_order(t, measured[:, i], step_rpm, t_step) for i in range(3))
    fitted = np.column_stack([first_order_step(t, step_rpm, f.gain, f.tau, t_step) for f in fits])
    return MotorIdentification(
        t=t,
        set_point=np.array(sp),
        measured=measured,
        fitted=fitted,
        fits=fits,  # type: ignore[arg-type]
        gain=float(np.mean([f.gain for f in fits])),
        tau=float(np.mean([f.tau for f in fits])),
        t_step=t_step,
        step_rpm=step_rpm,
        plant=plant,
        loop=loop,
        sample_period=sample_period,
    )
