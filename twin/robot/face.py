"""The face the control stack drives: the physical twin, the kinematic plant or the real robot.

A robot takes local twist set points, lets time pass, and reports typed `twin.types.Readings`. What it
can report beyond the twist command is declared in ``capabilities`` (names from `twin.types.CAPABILITIES`),
so callers ask ``"gyro" in robot.capabilities`` instead of probing attributes; the REST robot declares
what the real robot's API offers, a simulated robot adds ``truth``.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Protocol, runtime_checkable

import numpy as np

from twin.types import Pose2D, Readings

PLANTS = ("twin", "kinematic")
"""Simulated plants: ``twin`` (MuJoCo physics, `twin.robot.sim`) or ``kinematic`` (the paper's plant)."""


@runtime_checkable
class Robot(Protocol):
    """A robot that takes local twist set points and reports what it senses.

    Units: twist ``(vx, vy, ω)`` in the robot frame in [m/s, m/s, rad/s]; times in [s].
    """

    capabilities: frozenset[str]

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Make ``pose`` (x, y [m], θ [rad]) the start: a simulated robot is put there at rest, a real one
        has its odometry set there."""
        ...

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

    def read(self, what: Collection[str] | None = None) -> Readings:
        """What the robot reports now: the capabilities in ``what`` (None: all it has); fields outside
        them are None (a robot may fill more than asked)."""
        ...

    def time(self) -> float:
        """The robot's clock in [s] since it was connected or reset."""
        ...

    def stop(self) -> None:
        """Command zero velocity (best effort; never raises)."""
        ...
