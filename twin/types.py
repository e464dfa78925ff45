"""Shared value types of the package: no MuJoCo, no OSQP, so every layer (and the REST client) can use them.

Units: SI throughout, [m], [rad], [s], [m/s], [rad/s], [N m]. Poses are in the world frame, twists in the
robot's local frame (x forward), wheel quantities per wheel 1..3 in the order of `twin.params`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose2D:
    """Planar pose: position [m] and heading [rad] in the world frame."""

    x: float
    y: float
    theta: float

    def as_array(self) -> np.ndarray:
        """``[x, y, theta]``."""
        return np.array([self.x, self.y, self.theta])

    @classmethod
    def of(cls, value: Pose2D | tuple[float, float, float] | np.ndarray) -> Pose2D:
        """A pose from a `Pose2D` or three numbers (x [m], y [m], θ [rad])."""
        if isinstance(value, Pose2D):
            return value
        x, y, th = (float(v) for v in value)
        return cls(x, y, th)


@dataclass(frozen=True)
class Obstacle:
    """A fixed box in the scene: centre ``(x, y)`` [m], half sizes ``(hx, hy, hz)`` [m], yaw [rad]."""

    x: float
    y: float
    half_size: tuple[float, float, float] = (0.1, 0.1, 0.2)
    yaw: float = 0.0


@dataclass(frozen=True)
class SensorReadings:
    """One reading of the twin's raw sensors.

    Attributes:
        wheel_angles: Encoder angles of the three wheels in [rad].
        wheel_speeds: Encoder speeds of the three wheels in [rad/s].
        gyro: Angular velocity in the body frame in [rad/s].
        accelerometer: Specific force in the body frame in [m/s²] (reads +g on z at rest).
        distances: The nine IR distance sensors in [m], clamped to the sensor range (max = nothing seen).
        bumper: True while something presses the bumper strip.
        bumper_force: Normal force on the bumper strip in [N].
    """

    wheel_angles: np.ndarray
    wheel_speeds: np.ndarray
    gyro: np.ndarray
    accelerometer: np.ndarray
    distances: np.ndarray
    bumper: bool
    bumper_force: float


@dataclass(frozen=True)
class MotorModel:
    """How each wheel's motor answers its speed set point, as a plant knows it: the set points ramped at
    ``ramp`` [rad/s²] (the three wheels' change scaled together; None: a step), into a first-order lag
    ``taus[i]`` [s], settling at ``gains[i]`` × the set point. The wheel PID's reference model and the
    fault diagnosis follow it."""

    gains: tuple[float, float, float]
    taus: tuple[float, float, float]
    ramp: float | None


CAPABILITIES = ("odometry", "wheels", "motor_effort", "gyro", "distances", "bumper", "scan", "truth")
"""What a robot may offer beyond taking twist commands (see `Readings`):

- ``odometry``: its own dead-reckoned pose;
- ``wheels``: per-wheel encoder angle, speed reference, measurement and set point;
- ``motor_effort``: per-motor torque;
- ``gyro``: a yaw-rate gyro;
- ``distances``: the nine IR distance sensors;
- ``bumper``: the bumper switch;
- ``scan``: the optional laser scanner (`twin.robot.sensors.LaserScan`);
- ``truth``: ground truth (simulated robots only).
"""


@dataclass(frozen=True)
class Readings:
    """What a robot reports at one instant; a field is None when the robot lacks that capability.

    Attributes:
        t: The robot's clock in [s].
        odometry: The robot's own odometry pose.
        wheel_angles: Encoder angles of the three wheels, (3,) [rad].
        wheel_reference: Wheel speed references the wheel PID tracks, (3,) [rad/s].
        wheel_measured: Measured wheel speeds (encoder, mean over the last PID period), (3,) [rad/s].
        wheel_set_point: The wheel PID's output, the motor set points, (3,) [rad/s].
        motor_effort: Motor shaft torques, (3,) [N m].
        gyro: Body angular velocity, (3,) [rad/s] (z is the yaw rate).
        distances: The nine IR distance sensors, (9,) [m].
        bumper: True while the bumper is pressed.
        truth: Ground-truth pose (simulated robots only).
    """

    t: float
    odometry: Pose2D | None = None
    wheel_angles: np.ndarray | None = None
    wheel_reference: np.ndarray | None = None
    wheel_measured: np.ndarray | None = None
    wheel_set_point: np.ndarray | None = None
    motor_effort: np.ndarray | None = None
    gyro: np.ndarray | None = None
    distances: np.ndarray | None = None
    bumper: bool | None = None
    truth: Pose2D | None = None


WHEEL_FAULTS = ("locked", "free", "weak", "worn")
"""Wheel faults a simulated plant can take mid-run (see `WheelFaults`)."""


@dataclass(frozen=True)
class WheelFaults:
    """The faults one wheel has now; the default is a healthy wheel.

    Attributes:
        locked: The wheel brakes: it cannot turn (the motor still pushes against the brake).
        free: The motor gives no torque; the wheel rolls freely.
        weak: Factor on the motor torque limit [-], in (0, 1]; 1 is healthy.
        worn: Loss of rolling radius as a fraction of it [-], in [0, 0.5); 0 is healthy.
    """

    locked: bool = False
    free: bool = False
    weak: float = 1.0
    worn: float = 0.0

    @property
    def healthy(self) -> bool:
        """True when the wheel has no fault."""
        return self == WheelFaults()
