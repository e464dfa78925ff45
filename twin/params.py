"""Robot parameters of the Festo Robotino 4: the one source of truth.

Every number the rest of the package needs about the robot lives here. The MJCF in
``twin/assets/robotino4.xml`` carries the same values (MuJoCo has to read them from the file);
``tests/test_model.py`` compiles the model and checks that both agree.

Sources: ``shared/reference/robotino4.md`` §1 (geometry, mass, gear, limits) and §5 (roller layout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RobotParams:
    """Physical and kinematic parameters of a Robotino 4, SI units throughout.

    Attributes:
        wheel_angles_deg: Wheel directions α1..α3 from the robot's local X axis in [deg] (paper Eq. 6).
        wheel_distance: Centre-to-wheel distance L in [m].
        wheel_radius: Outer radius of the omni wheel's roller envelope in [m]; this is the radius the
            rollers actually roll on, so the twin's commands use it.
        odometry_wheel_radius: Nominal radius the robot's own odometry assumes in [m] (rw = 0.06).
        gear_ratio: Motor-to-wheel reduction (32 : 1).
        motor_speed_limit_rpm: Motor shaft speed limit in [rpm].
        motor_torque_limit: Motor shaft torque limit in [N m] (wheel torque = gear_ratio × this).
        motor_kv: Gain of the motor's velocity servo at the motor shaft in [N m s / rad].
        motor_response_time: Time constant of the embedded speed controller's set-point response in [s]
            (paper §3.1.2 identified τ = 0.05 s).
        motor_armature: Reflected rotor + gearbox inertia at the wheel hinge in [kg m²].
        mass: Total robot mass in [kg].
        base_mass: Mass of the chassis body alone in [kg].
        base_inertia: Principal inertia of the chassis about its centre of mass (Ixx, Iyy, Izz) in [kg m²].
        base_com_height: Height of the chassis centre of mass above the floor in [m].
        wheel_hub_mass: Mass of one wheel hub without rollers in [kg].
        roller_mass: Mass of one passive roller in [kg].
        roller_rows: Number of staggered roller rows per wheel.
        rollers_per_row: Rollers in each row.
        roller_radius: Capsule radius of a roller in [m].
        body_radius: Chassis radius in [m].
        body_height: Chassis height above the floor in [m].
        distance_sensor_angles_deg: Directions of the nine IR distance sensors in [deg].
        distance_sensor_range: (min, max) range of a distance sensor in [m].
        timestep: Physics timestep in [s].
    """

    wheel_angles_deg: tuple[float, float, float] = (60.0, 180.0, 300.0)
    wheel_distance: float = 0.1825
    wheel_radius: float = 0.0625
    odometry_wheel_radius: float = 0.060
    gear_ratio: float = 32.0
    motor_speed_limit_rpm: float = 3000.0
    motor_torque_limit: float = 0.13
    motor_kv: float = 0.01
    motor_response_time: float = 0.05
    motor_armature: float = 0.003
    mass: float = 20.0
    base_mass: float = 18.08
    base_inertia: tuple[float, float, float] = (0.330, 0.330, 0.464)
    base_com_height: float = 0.10
    wheel_hub_mass: float = 0.40
    roller_mass: float = 0.01
    roller_rows: int = 2
    rollers_per_row: int = 12
    roller_radius: float = 0.0125
    body_radius: float = 0.2265
    body_height: float = 0.28
    distance_sensor_angles_deg: tuple[float, ...] = field(default=tuple(40.0 * n for n in range(9)))
    distance_sensor_range: tuple[float, float] = (0.04, 0.30)
    timestep: float = 0.002

    @property
    def wheel_angles(self) -> np.ndarray:
        """Wheel directions α1..α3 in [rad]."""
        return np.deg2rad(np.asarray(self.wheel_angles_deg, dtype=float))

    @property
    def wheel_speed_limit(self) -> float:
        """Wheel angular speed limit in [rad/s] (motor limit through the gear)."""
        return self.motor_speed_limit_rpm * 2.0 * math.pi / 60.0 / self.gear_ratio

    @property
    def rim_speed_limit(self) -> float:
        """Wheel rim speed limit in [m/s] at the roller envelope radius."""
        return self.wheel_speed_limit * self.wheel_radius

    @property
    def roller_centre_radius(self) -> float:
        """Distance of a roller's centre from the wheel axle in [m]."""
        return self.wheel_radius - self.roller_radius

    @property
    def roller_half_length(self) -> float:
        """Half-length of a capsule roller's cylinder in [m], chosen for a round envelope.

        With ``n = rows × rollers_per_row`` rollers spread evenly, contact passes from one roller to the
        next every ``2π/n``; a capsule of half-length ``h = R_c tan(π/(2n))`` has its lowest point back at
        the envelope radius exactly at the hand-over, so the support height never dips below ``wheel_radius``
        and bulges by only ``R_c (1/cos(π/(2n)) - 1)`` in between.
        """
        n = self.roller_rows * self.rollers_per_row
        return self.roller_centre_radius * math.tan(math.pi / (2 * n))

    @property
    def wheel_mass(self) -> float:
        """Mass of one wheel with its rollers in [kg]."""
        return self.wheel_hub_mass + self.roller_rows * self.rollers_per_row * self.roller_mass


ROBOTINO4 = RobotParams()
"""The default Robotino 4."""
