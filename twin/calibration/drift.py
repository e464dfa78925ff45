"""The paper's odometry drift figures on the twin (§3.1 of Villalba-Aguilera et al. 2025: in their lab
the odometry was off by about 5 cm per metre driving in X and in Y at 0.5 m/s, and by about 2° after
10 s turning at 0.5 rad/s).

Each figure is one drive of the twin with its wheel PID (as the robot's own controller runs it), from
rest: 4 s at 0.5 m/s along the robot's x (2 m), the same along y, and 10 s at 0.5 rad/s; then the
odometry is compared with the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.control.pid import WheelPID
from twin.params import ROBOTINO4, RobotParams
from twin.robot.plants import TwinRobot
from twin.robot.sim import Perturbation, Twin

PAPER_DRIFT = {"x_cm_per_m": 5.0, "y_cm_per_m": 5.0, "rotation_deg": 2.0}
"""The paper's lab figures (§3.1)."""


@dataclass(frozen=True)
class DriftFigures:
    """Odometry error: position error per metre driven in x and in y [cm/m], heading error after 10 s at
    0.5 rad/s [deg] (magnitudes)."""

    x_cm_per_m: float
    y_cm_per_m: float
    rotation_deg: float

    def as_dict(self) -> dict[str, float]:
        return {
            "x_cm_per_m": self.x_cm_per_m,
            "y_cm_per_m": self.y_cm_per_m,
            "rotation_deg": self.rotation_deg,
        }


def _drive(
    robot: TwinRobot, twist: tuple[float, float, float], duration: float
) -> tuple[float, float, float]:
    robot.reset((0.0, 0.0, 0.0))
    robot.command(np.asarray(twist, dtype=float))
    robot.advance(round(duration / robot.plant.control_period) * robot.plant.control_period)
    robot.stop()
    robot.advance(0.5)
    p, o = robot.truth(), robot.odometry()
    dist = math.hypot(p.x, p.y)
    return dist, math.hypot(o.x - p.x, o.y - p.y), o.theta - p.theta


def drift_figures(params: RobotParams = ROBOTINO4, floor_friction: float | None = None) -> DriftFigures:
    """The three drift figures of the twin with ``params`` (about 20 s of simulated driving)."""
    twin = Twin(params, control_period=0.01, perturbation=Perturbation(floor_friction=floor_friction))
    robot = TwinRobot(twin, WheelPID(0.05, limit=twin.wheel_speed_limit))
    dx, ex, _ = _drive(robot, (0.5, 0.0, 0.0), 4.0)
    dy, ey, _ = _drive(robot, (0.0, 0.5, 0.0), 4.0)
    _, _, eth = _drive(robot, (0.0, 0.0, 0.5), 10.0)
    return DriftFigures(100.0 * ex / dx, 100.0 * ey / dy, abs(math.degrees(eth)))
