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

import numpy as np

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

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self.energy = 0.0
        self.samples = 0

    def add(self, torques: np.ndarray | None, wheel_speeds: np.ndarray | None) -> None:
        """Count one sample; a robot that reports no torques or speeds adds nothing."""
        if torques is None or wheel_speeds is None:
            return
        self.energy += electrical_power(torques, wheel_speeds) * self.period
        self.samples += 1


def drain(soc: float, energy: float, battery: BatteryParams = BATTERY) -> float:
    """State of charge in [0, 1] after drawing ``energy`` [J] from ``soc`` (never below empty)."""
    return max(0.0, soc - energy / battery.capacity_j)
