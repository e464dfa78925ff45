"""The physical twin: open-loop drives, odometry, sensors, determinism and bad input.

Rolling radius used for the commands: the rollers' envelope radius, params.wheel_radius = 0.0625 m. The
distances below come out of the roller contacts, not out of that number: the measured effective radius is
about 0.0623 m (contact penetration), and the first ~0.05 s go to the motors' set-point response.
"""

import math

import numpy as np
import pytest

from twin import kinematics
from twin.commands.drive import drive
from twin.errors import ConfigError
from twin.params import ROBOTINO4 as P
from twin.sim import Obstacle, Perturbation, Twin

T = 10.0  # [s]


@pytest.fixture(scope="module")
def twin():
    return Twin()


def _drift(res, twist):
    """Along-track distance [m], lateral drift [m per m], heading change [deg] of a straight drive."""
    u = np.array(twist[:2]) / np.hypot(*twist[:2])
    p = res.final_pose
    along = u @ (p.x, p.y)
    lateral = abs(u[0] * p.y - u[1] * p.x)
    return along, lateral / along, math.degrees(p.theta)


@pytest.mark.parametrize(
    "twist",
    [(0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.5 / math.sqrt(2), 0.5 / math.sqrt(2), 0.0), (-0.3, 0.4, 0.0)],
    ids=["forward", "sideways", "diagonal", "back-diagonal"],
)
def test_straight_drive(twin, twist):
    res = drive(np.array(twist), T, twin=twin)
    along, lateral_per_m, yaw = _drift(res, twist)
    assert along == pytest.approx(0.5 * T, rel=0.03)  # 5.0 m ± 3 %
    assert lateral_per_m < 0.02  # < 2 cm per metre
    assert abs(yaw) < 1.0  # < 1°
    assert not res.warnings


def test_rotation_in_place(twin):
    res = drive(np.array([0.0, 0.0, 0.5]), T, twin=twin)
    assert res.final_pose.theta == pytest.approx(0.5 * T, rel=0.03)  # angle error < 3 %
    assert math.hypot(res.final_pose.x, res.final_pose.y) < 0.02  # centre drift < 2 cm


def test_odometry_sees_the_nominal_radius(twin):
    # the robot's odometry assumes r = 0.060 m while the rollers roll on ~0.0623 m: it under-reads the
    # distance by that ratio (the paper measured ~5 cm/m of odometry error on the real robot)
    res = drive(np.array([0.5, 0.0, 0.0]), T, twin=twin)
    ratio = res.odometry.x / res.final_pose.x
    assert ratio == pytest.approx(P.odometry_wheel_radius / P.wheel_radius, rel=0.01)
    assert abs(res.odometry.y) < 1e-6 and abs(res.odometry.theta) < 1e-6


def test_odometry_is_exact_with_the_true_radius():
    # with the radius the rollers really roll on, dead reckoning of a slip-free drive is near-exact
    tw = Twin(odometry_wheel_radius=0.06232)
    res = drive(np.array([0.0, 0.3, 0.3]), 5.0, twin=tw)
    err = np.hypot(res.error[0], res.error[1])
    assert err / res.distance < 0.01


def test_twist_ground_truth_and_imu(twin):
    cmd = [0.2, -0.1, 0.4]
    twin.reset((1.0, 2.0, 0.7))
    for _ in range(200):
        twin.step_twist(cmd)
    s = twin.sensors()
    np.testing.assert_allclose(s.wheel_speeds, twin.wheel_speeds())
    np.testing.assert_allclose(s.wheel_speeds, kinematics.twist_to_wheel_speeds(cmd), atol=0.2)
    # every roller hand-over shakes the robot (the turn rate ripples by a few %), so compare means over 2 s
    twists, gyro, acc = [], [], []
    for _ in range(200):
        twin.step_twist(cmd)
        r = twin.sensors()
        twists.append(twin.twist())
        gyro.append(r.gyro)
        acc.append(r.accelerometer)
    twists, gyro, acc = (np.mean(a, axis=0) for a in (twists, gyro, acc))
    np.testing.assert_allclose(twists, cmd, atol=0.005)
    assert gyro[2] == pytest.approx(twists[2], abs=1e-3)
    assert np.all(np.abs(gyro[:2]) < 1e-3)
    # the accelerometer: gravity plus the centripetal acceleration v·ω towards the turn centre
    assert acc[2] == pytest.approx(9.81, abs=0.05)
    v = np.array(cmd[:2])
    np.testing.assert_allclose(acc[:2], cmd[2] * np.array([-v[1], v[0]]), atol=0.02)


def test_distance_sensor_sees_a_box_at_its_distance():
    # a box face 0.15 m in front of sensor 1 (0°) and one 0.10 m from sensor 4 (120°); nothing else
    r = P.body_radius  # the sensors sit on the chassis wall
    a4 = math.radians(120)
    boxes = (
        Obstacle(x=r + 0.15 + 0.1, y=0.0, half_size=(0.1, 0.3, 0.2)),
        Obstacle(
            x=(r + 0.10 + 0.05) * math.cos(a4),
            y=(r + 0.10 + 0.05) * math.sin(a4),
            half_size=(0.05, 0.2, 0.2),
            yaw=a4,
        ),
    )
    tw = Twin(obstacles=boxes)
    d = tw.distances()
    assert d[0] == pytest.approx(0.15, abs=1e-3)
    assert d[3] == pytest.approx(0.10, abs=1e-3)
    lo, hi = P.distance_sensor_range
    others = np.delete(d, [0, 3])
    assert np.all(others == hi)
    assert np.all((d >= lo) & (d <= hi))
    assert not tw.bumper()


def test_bumper_presses_against_a_wall():
    tw = Twin(obstacles=(Obstacle(x=0.6, y=0.0, half_size=(0.05, 1.0, 0.3)),))
    pressed_at = None
    for i in range(300):
        tw.step_twist([0.3, 0.0, 0.0])
        if tw.bumper():
            pressed_at = i
            break
    assert pressed_at is not None
    # the bumper strip (r = 0.230 m) meets the wall face at x = 0.55 m
    assert tw.pose().x == pytest.approx(0.55 - 0.230, abs=0.01)
    assert tw.sensors().distances[0] <= P.distance_sensor_range[0] + 1e-3


def test_determinism_same_seed_same_trajectory():
    def run(seed):
        tw = Twin()
        rng = np.random.default_rng(seed)
        poses = []
        for _ in range(60):
            w = rng.uniform(-P.wheel_speed_limit, P.wheel_speed_limit, 3)
            for _ in range(5):
                tw.step(w)
            poses.append(np.concatenate([tw.pose().as_array(), tw.wheel_angles(), tw.odometry().as_array()]))
        return np.array(poses)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_perturbations_change_the_physics():
    nominal = drive(np.array([0.5, 0, 0]), 4.0, twin=Twin())
    bigger = drive(np.array([0.5, 0, 0]), 4.0, twin=Twin(perturbation=Perturbation(wheel_radius_scale=1.04)))
    assert bigger.final_pose.x / nominal.final_pose.x == pytest.approx(1.04, rel=0.01)
    # the odometry does not know: its estimate stays the same
    assert bigger.odometry.x == pytest.approx(nominal.odometry.x, rel=0.005)


@pytest.mark.parametrize(
    "bad",
    [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf], [1, 2], [1, 2, 3, 4], "fast", None],
)
def test_bad_commands_are_refused_before_mujoco(twin, bad):
    twin.reset()
    before = twin.data.qpos.copy()
    with pytest.raises(ConfigError):
        twin.step(bad)
    with pytest.raises(ConfigError):
        twin.step_twist(bad)
    assert np.array_equal(twin.data.qpos, before)
    assert np.all(np.isfinite(twin.data.ctrl))


def test_commands_beyond_the_motor_limit_are_limited(twin):
    twin.reset()
    twin.step([100.0, -100.0, 0.0])
    np.testing.assert_allclose(twin.wheel_command(), [P.wheel_speed_limit, -P.wheel_speed_limit, 0.0])


@pytest.mark.parametrize("period", [0.003, 0.0125, 0.0, -0.01, float("nan")])
def test_control_period_must_be_a_multiple_of_the_timestep(period):
    with pytest.raises(ConfigError, match="control_period"):
        Twin(control_period=period)


def test_valid_control_periods():
    assert Twin(control_period=0.05).n_substeps == 25
    assert Twin(control_period=0.002).n_substeps == 1


def test_unknown_names_and_files():
    tw = Twin()
    with pytest.raises(ConfigError, match=r"unknown sensor 'lidar'.*gyro"):
        tw.sensor("lidar")
    with pytest.raises(ConfigError, match="does not exist"):
        Twin(scene="/nonexistent/scene.xml")
    with pytest.raises(ConfigError, match="pose"):
        tw.reset((0.0, float("nan"), 0.0))
    with pytest.raises(ConfigError, match="duration"):
        drive(np.zeros(3), -1.0, twin=tw)
    with pytest.raises(ConfigError, match="wheel_radius_scale"):
        Twin(perturbation=Perturbation(wheel_radius_scale=-1.0))
