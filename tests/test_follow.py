"""Follow by marker: a follower keeps 0.8 m behind a world robot at 0.3 m/s from its camera alone.

Renders in this process through Mesa's EGL (tests/conftest.py). Tolerance: the issue's (distance error
RMS ≤ 5 cm), judged after the first 3 s (the follower starts at rest, the leader at speed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control.pid import PIDGains, WheelPID
from twin.estimation.follow import Follower, LeaderTracker, compose, follow, invert
from twin.robot.plants import TwinRobot
from twin.robot.sim import Twin
from twin.worlds import world_from_dict


def test_pose_algebra():
    a, b = np.array([1.0, 2.0, 0.7]), np.array([0.3, -0.4, -1.1])
    np.testing.assert_allclose(compose(a, compose(invert(a), b)), b, atol=1e-12)
    np.testing.assert_allclose(compose(a, invert(a)), 0.0, atol=1e-12)


@pytest.mark.parametrize("trajectory", [
    {"trajectory": "line", "options": {"start": [1.0, 0.0], "end": [9.0, 0.0], "speed": 0.3}},
    {"trajectory": "circle", "options": {"center": [1.0, 3.0], "radius": 3.0, "period": 62.83}},
])  # fmt: skip
def test_follow_world_robot_by_marker(trajectory):
    world = world_from_dict({"world": {"bounds": [-6.0, -6.0, 12.0, 12.0], "start": [0.2, 0.0, 0.0],
                                       "robots": [{**trajectory, "marker": 7}]}})  # fmt: skip
    plant = Twin(world=world, control_period=0.05)
    robot = TwinRobot(plant, WheelPID(0.05, PIDGains(), limit=plant.wheel_speed_limit))
    lead0 = world.robots[0].pose(0.0)
    start = compose(lead0, np.array([-0.8, 0.0, 0.0]))
    robot.reset(tuple(start))
    dist = np.array(follow(robot, plant, LeaderTracker(7), Follower(0.8), duration=15.0))
    late = dist[dist[:, 0] >= 3.0, 1]
    rms = math.sqrt(np.mean((late - 0.8) ** 2))
    assert rms <= 0.05, (rms, late.min(), late.max())
