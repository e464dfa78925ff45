"""The face the control stack drives: the physical twin or the real robot behind the same Protocol."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from twin.sim import Pose2D


@runtime_checkable
class Robot(Protocol):
    """A robot that takes local twist set points and reports its odometry.

    Units: twist ``(vx, vy, ω)`` in the robot frame in [m/s, m/s, rad/s]; times in [s].
    """

    def command(self, twist: np.ndarray) -> None:
        """Set the twist set point, held until the next command."""
        ...

    def advance(self, duration: float) -> None:
        """Let ``duration`` pass under the current set point (the twin simulates it; a real robot waits
        in real time and keeps its watchdog fed)."""
        ...

    def odometry(self) -> Pose2D:
        """The robot's own odometry pose."""
        ...

    def time(self) -> float:
        """The robot's clock in [s] since it was connected or reset."""
        ...

    def stop(self) -> None:
        """Command zero velocity (best effort; never raises)."""
        ...
