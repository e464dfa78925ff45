"""Energy drawn by the drive: each motor's electrical power from the twin's torques and speeds.

Per motor, with shaft torque τ [N m], shaft speed ω [rad/s] (= gear ratio × wheel speed) and the constants
of `twin.params.MotorElectrics`: current i = τ / k_t, electrical power ``P = max(τ ω, 0) + R i²`` [W]
(mechanical power delivered plus the copper loss; power flowing back while braking is not recovered, as
the served battery model assumes). A run's energy is the sum over the PID samples of the three motors'
power times the sample period (the readings at a sample hold for the period that follows it).

The battery (`twin.params.BatteryParams`) is drained by the same power: its state of charge falls by the
energy drawn over its capacity in [J] (`drain`); the served twin adds the idle draw.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.errors import ConfigError
from twin.params import BATTERY, MOTOR_ELECTRICS, ROBOTINO4, BatteryParams, MotorElectrics, RobotParams


def electrical_power(
    torques: np.ndarray,
    wheel_speeds: np.ndarray,
    params: RobotParams = ROBOTINO4,
    motor: MotorElectrics = MOTOR_ELECTRICS,
) -> float:
    """Electrical power [W] of the three motors at shaft torques ``torques`` (3,) [N m] and wheel speeds
    ``wheel_speeds`` (3,) [rad/s] (module docstring)."""
    tau = np.asarray(torques, dtype=float)
    omega = params.gear_ratio * np.asarray(wheel_speeds, dtype=float)
    current = tau / motor.torque_constant
    return float(np.maximum(tau * omega, 0.0).sum() + motor.resistance * (current * current).sum())


class EnergyMeter:
    """Sums the drive's energy over the samples of a run (module docstring).

    Attributes:
        energy: Energy drawn so far in [J].
        samples: Samples counted (those with torques and wheel speeds).
    """

    def __init__(
        self, period: float, params: RobotParams = ROBOTINO4, motor: MotorElectrics = MOTOR_ELECTRICS
    ) -> None:
        self.period = float(period)
        self.energy = 0.0
        self.samples = 0
        self._gear, self._kt, self._r = params.gear_ratio, motor.torque_constant, motor.resistance

    def add(self, torques: np.ndarray | None, wheel_speeds: np.ndarray | None) -> None:
        """Count one sample; a robot that reports no torques or speeds adds nothing."""
        if torques is None or wheel_speeds is None:
            return
        # `electrical_power` on plain floats, operation for operation (numpy sums three values left to
        # right; max(p, 0.0) keeps a NaN as np.maximum does): its per-call overhead cost more than the sums
        t0, t1, t2 = np.asarray(torques, dtype=float).tolist()
        w0, w1, w2 = np.asarray(wheel_speeds, dtype=float).tolist()
        g, kt = self._gear, self._kt
        c0, c1, c2 = t0 / kt, t1 / kt, t2 / kt
        mech = (max(t0 * (g * w0), 0.0) + max(t1 * (g * w1), 0.0)) + max(t2 * (g * w2), 0.0)
        self.energy += (mech + self._r * ((c0 * c0 + c1 * c1) + c2 * c2)) * self.period
        self.samples += 1


def drain(soc: float, energy: float, battery: BatteryParams = BATTERY) -> float:
    """State of charge in [0, 1] after drawing ``energy`` [J] from ``soc`` (never below empty)."""
    return max(0.0, soc - energy / battery.capacity_j)


R_SCHEDULE_FORMS = "'linear:R_FULL,R_EMPTY' or 'points:SOC:R,SOC:R,...' (SOC in [0, 1] rising, R >= 0)"
"""The forms of ``controller.r_schedule``."""


@dataclass(frozen=True)
class RSchedule:
    """The MPC's input weight R = r(SOC) · I from the battery's state of charge, interpolated linearly
    between ``(soc, r)`` points and held beyond the first and last.

    Attributes:
        soc: States of charge of the points, strictly rising, in [0, 1].
        r: Weights at those points, ≥ 0, in [s²/m²] (the same on vx, vy and ω).
    """

    soc: tuple[float, ...]
    r: tuple[float, ...]

    @classmethod
    def parse(cls, text: str, what: str = "controller.r_schedule") -> RSchedule:
        """``'linear:R_FULL,R_EMPTY'`` (R_EMPTY at SOC 0, R_FULL at SOC 1) or ``'points:s:r,s:r,...'``."""
        bad = f"{what} must be {R_SCHEDULE_FORMS}, got {text!r}"
        form, _, body = str(text).partition(":")
        try:
            if form == "linear":
                full, empty = (float(v) for v in body.split(","))
                soc, r = [0.0, 1.0], [empty, full]
            elif form == "points":
                pairs = [p.split(":") for p in body.split(",")]
                soc, r = [float(a) for a, _ in pairs], [float(b) for _, b in pairs]
            else:
                raise ValueError
        except ValueError:
            raise ConfigError(bad) from None
        ok = all(math.isfinite(v) for v in soc + r) and all(0.0 <= s <= 1.0 for s in soc)
        if not ok or any(v < 0.0 for v in r) or any(b <= a for a, b in itertools.pairwise(soc)):
            raise ConfigError(bad)
        return cls(tuple(soc), tuple(r))

    def __call__(self, soc: float) -> float:
        """R's weight r [s²/m²] at state of charge ``soc``."""
        return float(np.interp(soc, self.soc, self.r))


class BatterySchedule:
    """Drains the run's battery by the drive's energy and sets the MPC's R from its state of charge (an
    `twin.experiments.Experiment` observer, added when ``controller.r_schedule`` is set).

    R is set at the start and after each MPC step from the energy drawn so far, so it acts from the next
    solve on. Attributes: ``soc`` now, ``r`` in effect, ``changes`` (t [s], soc, r) each time R changed.
    """

    reads = frozenset({"wheels", "motor_effort"})

    def __init__(self, mpc: Any, schedule: RSchedule, soc: float, period: float) -> None:
        self.mpc = mpc
        self.schedule = schedule
        self.soc0 = float(soc)
        self.soc = self.soc0
        self.meter = EnergyMeter(period)
        self.r = schedule(self.soc)
        self.changes: list[tuple[float, float, float]] = [(0.0, self.soc, self.r)]
        mpc.set_input_weight(self.r)

    def on_sample(self, sample: Any) -> None:
        rd = sample.readings
        self.meter.add(rd.motor_effort, rd.wheel_measured)

    def on_step(self, record: Any) -> None:
        self.soc = drain(self.soc0, self.meter.energy)
        r = self.schedule(self.soc)
        if r != self.r:
            self.r = r
            self.mpc.set_input_weight(r)
            self.changes.append((float(record.t), self.soc, r))

    def on_finish(self, experiment: Any) -> None:
        pass
