"""Kinematics (paper Eqs. 1-10): properties over random inputs."""

import math

import numpy as np
import pytest

from twin import kinematics as k
from twin.params import ROBOTINO4

RNG = np.random.default_rng(20251214)
TWISTS = RNG.uniform(-1.0, 1.0, size=(200, 3))
ANGLES = RNG.uniform(-4 * math.pi, 4 * math.pi, size=200)


def test_jacobian_matches_paper_eq6():
    L = ROBOTINO4.wheel_distance
    s3 = math.sqrt(3) / 2
    expected = np.array([[-s3, 0.5, L], [0.0, -1.0, L], [s3, 0.5, L]])
    np.testing.assert_allclose(k.jacobian(), expected, atol=1e-12)


def test_inverse_matches_paper_eq10():
    L = ROBOTINO4.wheel_distance
    r3 = 1 / math.sqrt(3)
    expected = np.array([[-r3, 0.0, r3], [1 / 3, -2 / 3, 1 / 3], [1 / (3 * L)] * 3])
    np.testing.assert_allclose(k.jacobian_inverse(), expected, atol=1e-12)
    np.testing.assert_allclose(k.jacobian_inverse() @ k.jacobian(), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("twist", TWISTS[:50])
def test_twist_wheels_twist_round_trip(twist):
    np.testing.assert_allclose(k.rim_speeds_to_twist(k.twist_to_rim_speeds(twist)), twist, atol=1e-12)
    np.testing.assert_allclose(k.wheel_speeds_to_twist(k.twist_to_wheel_speeds(twist)), twist, atol=1e-12)
    np.testing.assert_allclose(k.motor_rpm_to_twist(k.twist_to_motor_rpm(twist)), twist, atol=1e-12)


def test_pure_rotation_drives_all_wheels_equally_and_positive():
    v = k.twist_to_rim_speeds([0.0, 0.0, 1.0])
    np.testing.assert_allclose(v, ROBOTINO4.wheel_distance * np.ones(3))


def test_rotation_equivariance():
    # world velocity of a twist at heading θ equals the twist rotated by θ; R(a)R(b) = R(a+b); R⁻¹ = Rᵀ
    for twist, a, b in zip(TWISTS, ANGLES, ANGLES[::-1], strict=True):
        world = k.body_to_world(twist, a)
        assert np.isclose(np.hypot(*world[:2]), np.hypot(*twist[:2]))
        assert np.isclose(math.atan2(world[1], world[0]), k.wrap_angle(math.atan2(twist[1], twist[0]) + a))
        np.testing.assert_allclose(k.rotation(a) @ k.rotation(b), k.rotation(a + b), atol=1e-12)
        np.testing.assert_allclose(k.world_to_body(world, a), twist, atol=1e-12)


def test_wheel_speeds_rotate_with_the_wheel_layout():
    # the layout is symmetric under 120°: a twist rotated by 120° permutes the wheel speeds
    for twist in TWISTS[:20]:
        rotated = k.rotation(2 * math.pi / 3) @ twist
        np.testing.assert_allclose(
            k.twist_to_rim_speeds(rotated), np.roll(k.twist_to_rim_speeds(twist), 1), atol=1e-12
        )


def test_rpm_conversion():
    r = ROBOTINO4.wheel_radius
    kf = k.k_factor(r)
    assert kf == pytest.approx(60 * 32 / (2 * math.pi * r))
    # 1 m/s rim speed at r = 0.0625 m is 16 rad/s at the wheel, 512 rad/s at the motor
    assert kf == pytest.approx(512 * 60 / (2 * math.pi))
    np.testing.assert_allclose(k.twist_to_motor_rpm(TWISTS[0]), kf * k.jacobian() @ TWISTS[0])
    w = RNG.uniform(-10, 10, 3)
    np.testing.assert_allclose(k.rpm_to_wheel_speed(k.wheel_speed_to_rpm(w)), w)
    assert k.wheel_speed_to_rpm(ROBOTINO4.wheel_speed_limit) == pytest.approx(3000.0)  # motor rpm


def test_scale_to_limit_keeps_direction():
    w = np.array([20.0, -5.0, 1.0])
    scaled, s = k.scale_to_limit(w, 10.0)
    assert s == pytest.approx(0.5)
    assert np.max(np.abs(scaled)) == pytest.approx(10.0)
    np.testing.assert_allclose(scaled / s, w)
    same, s1 = k.scale_to_limit(w / 4, 10.0)
    assert s1 == 1.0 and np.array_equal(same, w / 4)


def test_integrate_arc_is_exact_for_a_constant_twist():
    # one arc over 2 s equals 1000 small arcs, and equals the closed form of a circle
    twist = np.array([0.3, 0.1, 0.7])
    one = np.array([1.0, 2.0, 0.5])
    k.integrate_arc(one, twist * 2.0)
    many = np.array([1.0, 2.0, 0.5])
    for _ in range(1000):
        k.integrate_arc(many, twist * 0.002)
    np.testing.assert_allclose(one, many, atol=1e-12)
    # a full turn brings the robot back where it started
    pose = np.zeros(3)
    k.integrate_arc(pose, np.array([0.4, -0.2, 2 * math.pi]))
    np.testing.assert_allclose(pose, [0.0, 0.0, 2 * math.pi], atol=1e-12)
    # no turn: a straight step in the heading's frame
    pose = np.array([0.0, 0.0, math.pi / 2])
    k.integrate_arc(pose, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(pose, [0.0, 1.0, math.pi / 2], atol=1e-12)
