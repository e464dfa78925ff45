"""Low-level control: the three wheel-speed PID loops of the paper's Fig. 3 (J → PID → robot).

Structure (two degrees of freedom): the set point sent to a motor is the reference itself (feed-forward,
gain 1) plus PID action on the *model-following error* ``e = y_model - y``, where ``y_model`` is the
reference passed through the motor's known response, discretised exactly at the PID period: on the twin
its controller's set-point ramp into a 5 ms lag (`WheelPID.follow`), which identifies as the paper's
``K/(τs + 1)``, K = 1, τ = 0.05 s (§3.1.2); that first order itself on the kinematic plant and by
default. On a motor that already responds like that model the
error stays near zero and the closed wheel loop *is* the identified first-order response; under load,
slip or a weaker motor the integral removes the steady-state error. Anti-windup: the integrator stops
integrating while the output sits on the wheel speed limit and the error would push it further out.

Measurement: like the robot's encoders, the loop is fed the *mean* wheel speed over the period that just
ended (turned angle / period), and compares it with the reference model's mean over the same period
(exact for the first-order model). A mean over a period is immune to the roller-contact chatter that an
instantaneous joint velocity shows on the twin. ``averaged=False`` compares instantaneous values instead.

Units: wheel angular speeds in [rad/s], periods in [s], ``ki`` in [1/s], ``kd`` in [s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin._validate import finite_floats, finite_vector, multiple_of, non_negative, positive
from twin.params import ROBOTINO4
from twin.types import MotorModel


def lagged_ramp(u0: float, u1: float, y0: float, t_ramp: float, dt: float, tau: float) -> tuple[float, float]:
    """(mean over the period, value at its end) of a first-order lag ``tau`` [s] starting at ``y0`` whose
    input ramps from ``u0`` to ``u1`` over ``t_ramp`` [s] and then holds for the rest of the period ``dt``
    [s] (exact: the mean is the input's mean less τ × the output's change over dt)."""
    mean_u = u1 - (u1 - u0) * 0.5 * t_ramp / dt
    if tau <= 0.0:
        return mean_u, u1
    k = tau / t_ramp * (1.0 - math.exp(-t_ramp / tau)) if t_ramp > 0.0 else 1.0
    y1 = u1 - (u1 - u0) * k * math.exp(-(dt - t_ramp) / tau) + (y0 - u0) * math.exp(-dt / tau)
    return mean_u - tau * (y1 - y0) / dt, y1


def ramp_step(
    u0: list[float], target: list[float], ramp: float | None, dt: float
) -> tuple[list[float], float]:
    """The set points after one period ``dt`` [s] of the motor controller's ramp (``ramp`` [rad/s²], the
    three wheels' change scaled together as `twin.robot.sim.Twin` does; None: a step) and the time it
    ramped."""
    t0, t1, t2 = target  # three wheels (unpacking checks it); no generators: called every PID period
    a0, a1, a2 = u0
    d0, d1, d2 = t0 - a0, t1 - a1, t2 - a2
    big = max(abs(d0), abs(d1), abs(d2))
    if ramp is None or big == 0.0:
        return [t0, t1, t2], 0.0
    frac = min(1.0, ramp * dt / big)
    return [a0 + d0 * frac, a1 + d1 * frac, a2 + d2 * frac], min(dt, big / ramp)


@dataclass(frozen=True)
class PIDGains:
    """Gains of one wheel-speed loop.

    Attributes:
        kp: Proportional gain on the model-following error [-] (rad/s of set point per rad/s of error).
        ki: Integral gain in [1/s].
        kd: Derivative gain in [s] (on the measurement, so a reference step does not kick).
        model_gain: K of the reference model K/(τs + 1) [-].
        model_tau: τ of the reference model in [s]; 0 compares the measurement with the raw reference.
            None: the motor of the plant the PID drives (`WheelPID.follow`, which
            `twin.robot.plants.TwinRobot`
            calls), else the identified first order (`RobotParams.motor_response_time`).
        model_ramp: Rate limit of the reference model's set point in [rad/s²] (the motor controller's
            ramp), with ``model_tau`` given; None: none.
    """

    kp: float = 0.5
    ki: float = 8.0
    kd: float = 0.0
    model_gain: float = 1.0
    model_tau: float | None = None
    model_ramp: float | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            non_negative(f"pid.{name}", getattr(self, name))
        for name in ("model_tau", "model_ramp"):
            if getattr(self, name) is not None:
                non_negative(f"pid.{name}", getattr(self, name))
        positive("pid.model_gain", self.model_gain)


class WheelPID:
    """Three discrete wheel-speed loops, updated once per ``period``.

    Args:
        period: PID period in [s] (the paper runs it 10× faster than the MPC: Ts / 10).
        gains: Loop gains, the same for the three wheels.
        limit: Output limit (the wheel speed limit) in [rad/s].
        averaged: The measurement is the mean speed over the last period (True) or instantaneous (False).
    """

    def __init__(
        self,
        period: float,
        gains: PIDGains | None = None,
        limit: float = ROBOTINO4.wheel_speed_limit,
        *,
        averaged: bool = True,
    ) -> None:
        self.period = positive("pid_period", period)
        self.gains = gains or PIDGains()
        self.limit = positive("wheel speed limit", limit)
        self.averaged = bool(averaged)
        g = self.gains
        if g.model_tau is None:
            self._set_models(np.ones(3), np.full(3, ROBOTINO4.motor_response_time), None)
        else:
            self._set_models(np.ones(3), np.full(3, g.model_tau), g.model_ramp)
        self.reset()

    def follow(self, motor: MotorModel) -> None:
        """Take the driven plant's motors as the reference model, unless the gains fix one (then only
        the wheels' gains are taken): each wheel's set point ramped at ``motor.ramp`` into its lag, settling
        at its gain × ``model_gain`` (`twin.types.MotorModel`). On the twin that is the motor controller's
        12000 rpm/s ramp into a 5 ms lag (`twin.params.RobotParams`): with the identified first order as
        the model instead, a 0.4 m/s stop wound the integrator up against the ramp and drove the robot
        back at 0.17 m/s. Wheels whose loops differ (`twin.params.WheelParams.loop_gain`,
        ``response_time``) get their own model, so the PID does not fight them."""
        g = self.gains
        if g.model_tau is None:
            self._set_models(np.array(motor.gains), np.array(motor.taus), motor.ramp)
        else:
            self._set_models(np.array(motor.gains), np.full(3, g.model_tau), g.model_ramp)
        self.reset()

    def _set_models(self, gains: np.ndarray, taus: np.ndarray, ramp: float | None) -> None:
        k = finite_vector("reference model gains", gains, 3)
        for v in k:
            positive("reference model gain", float(v))
        tau = finite_vector("reference model lags", taus, 3)
        for v in tau:
            non_negative("model_tau", float(v))
        self._k = self.gains.model_gain * k
        self._tau = tau
        self._ramp = None if ramp is None else positive("model_ramp", ramp)
        self._a = np.array([math.exp(-self.period / t) if t > 0.0 else 0.0 for t in tau])
        # mean of the model's response over a period, per unit of (start value - target)
        self._c = np.array(
            [t * (1.0 - a) / self.period if t > 0.0 else 0.0 for t, a in zip(tau, self._a, strict=True)]
        )
        self._kl, self._taul = self._k.tolist(), self._tau.tolist()
        self._al, self._cl = self._a.tolist(), self._c.tolist()

    def reset(self, speeds: np.ndarray | None = None) -> None:
        """Forget the integral; the reference model starts at ``speeds`` [rad/s] (default rest)."""
        y0 = [0.0, 0.0, 0.0] if speeds is None else finite_vector("speeds", speeds, 3).tolist()
        # plain floats inside: numpy's per-call overhead on 3-vectors cost more than the arithmetic
        self._model = list(y0)
        self._model_mean = list(y0)
        self._model_set = list(y0)  # the model's ramped set point
        self._integral = [0.0, 0.0, 0.0]
        self._last_meas: list[float] | None = None
        self._last_ref = [0.0, 0.0, 0.0]
        self._output = np.zeros(3)

    @property
    def model_output(self) -> np.ndarray:
        """The reference model's expected wheel speeds now [rad/s]."""
        return np.array(self._model)

    @property
    def integral(self) -> np.ndarray:
        """The integrator state [rad/s of set point]."""
        return np.array(self._integral)

    @property
    def output(self) -> np.ndarray:
        """The last set points [rad/s]."""
        return self._output.copy()

    def update(self, reference: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """One PID period: wheel speed set points [rad/s] from references and measured speeds [rad/s]
        (the mean over the period just ended if ``averaged``)."""
        r = finite_floats("wheel speed reference", reference, 3)
        y = finite_floats("measured wheel speeds", measured, 3)
        g = self.gains
        kp, ki, kd, dt, lim = g.kp, g.ki, g.kd, self.period, self.limit
        kf, taus = self._kl, self._taul
        target = [kf[i] * r[i] for i in range(3)]
        cur = self._model_mean if self.averaged else self._model
        model = cur if self._ramp is not None else [cur[i] if taus[i] > 0.0 else target[i] for i in range(3)]
        e = [model[i] - y[i] for i in range(3)]
        last = self._last_meas
        d = [0.0, 0.0, 0.0] if last is None or kd == 0.0 else [-(y[i] - last[i]) / dt for i in range(3)]
        integral = self._integral
        ki_dt = ki * dt
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            unsat = r[i] + kp * e[i] + integral[i] + kd * d[i]
            o = min(max(unsat, -lim), lim)
            out[i] = o
            # conditional integration: hold the integrator where the output is limited and e would push
            # further
            if not (unsat != o and _sign(e[i]) == _sign(unsat)):
                integral[i] = integral[i] + ki_dt * e[i]
        self._last_meas = y
        self._last_ref = r
        # advance the reference model over the coming period with r held (exact ZOH discretisation; with
        # a ramp, the lag follows the ramped set point, `lagged_ramp`)
        if self._ramp is not None:
            s0 = self._model_set
            s1, t_ramp = ramp_step(s0, target, self._ramp, dt)
            y0 = self._model
            pairs = [lagged_ramp(s0[i], s1[i], y0[i], t_ramp, dt, taus[i]) for i in range(3)]
            self._model_mean = [m for m, _ in pairs]
            self._model = [e for _, e in pairs]
            self._model_set = s1
        else:
            y0, a, c = self._model, self._al, self._cl
            self._model_mean = [target[i] + (y0[i] - target[i]) * c[i] for i in range(3)]
            self._model = [target[i] + (y0[i] - target[i]) * a[i] for i in range(3)]
        self._output = np.array(out)
        return np.array(out)


def _sign(x: float) -> float:
    """``np.sign`` of a float (0 for ±0)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def check_rates(ts: float, pid_period: float, timestep: float = ROBOTINO4.timestep) -> tuple[int, int]:
    """Validate the rate hierarchy: ``(PID updates per MPC step, physics steps per PID update)``.

    Raises ConfigError naming the field when Ts is not an integer multiple of the PID period or the PID
    period not an integer multiple of the physics timestep [s].
    """
    ts = positive("ts", ts)
    pid_period = positive("pid_period", pid_period)
    n_pid = multiple_of("ts", ts, pid_period, "pid_period")
    n_phys = multiple_of("pid_period", pid_period, timestep, "the physics timestep")
    return n_pid, n_phys
