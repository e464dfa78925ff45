"""The physical twin: open-loop drives, odometry, sensors, determinism and bad input.

Rolling radius used for the commands: the rollers' envelope radius, params.wheel_radius = 0.0625 m. The
distances below come out of the roller contacts, not out of that number: the measured effective radius is
about 0.0623 m (contact penetration), and the first ~0.05 s go to the motors' set-point response.
"""

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from twin import kinematics
from twin.commands.drive import drive
from twin.errors import ConfigError
from twin.params import ROBOTINO4 as P
from twin.params import OdometryParams
from twin.robot.plants import KinematicPlant, make_plant
from twin.robot.sensors import IR
from twin.robot.sim import Obstacle, Perturbation, Twin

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


def test_the_robot_stays_on_the_floor():
    # the base frame sits at the rolling radius minus the contact's sinking (about 0.2 mm); a spurious
    # contact (e.g. chassis-floor) would lift it by centimetres
    tw = Twin()
    for twist in ([0.0, 0.0, 0.5], [0.5, 0.0, 0.0], [-0.3, 0.4, 0.3]):
        tw.reset()
        heights = []
        for _ in range(200):
            tw.step_twist(twist)
            heights.append(tw.height())
        assert np.all(np.abs(np.array(heights) - P.wheel_radius) < 1e-3)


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
    # with the radius the rollers really roll on, dead reckoning of a slip-free drive is near-exact; counted
    # from 1 s on, once the robot is at speed, from the true pose there (while it accelerates the twin runs
    # ahead of its wheels, ~1 cm and a few mrad of heading that the rest of the drive would turn into error)
    tw = Twin(odometry_wheel_radius=0.06232)
    for _ in range(100):
        tw.step_twist([0.0, 0.3, 0.3])
    p0, o0, s0 = tw.pose(), tw.odometry(), tw.distance_travelled()
    for _ in range(400):
        tw.step_twist([0.0, 0.3, 0.3])
    p1, o1 = tw.pose(), tw.odometry()
    c, s = math.cos(p0.theta - o0.theta), math.sin(p0.theta - o0.theta)
    dx, dy = o1.x - o0.x, o1.y - o0.y
    err = math.hypot(c * dx - s * dy - (p1.x - p0.x), s * dx + c * dy - (p1.y - p0.y))
    assert err / (tw.distance_travelled() - s0) < 0.01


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
    tw = Twin(obstacles=boxes, sensor_seed=None)  # noise-free: the Sharp model's geometry alone
    d = tw.distances()
    # a flat face across a ±6° fan: the beam centroid reads < 2 mm long (twin.robot.sensors)
    assert d[0] == pytest.approx(0.15, abs=2e-3)
    assert d[3] == pytest.approx(0.10, abs=2e-3)
    lo = P.distance_sensor_range[0]
    # sensors 2 and 9 (±40°) axis-miss the front box's corners by 1.6 cm; their ±6° beams catch them
    assert np.all(d[[1, 8]] < 0.3)
    others = np.delete(d, [0, 1, 3, 8])
    assert np.all(others == IR.out_of_range)  # nothing seen reads the documented 0.41 m, not 0.30
    assert np.all((d >= lo) & (d <= IR.out_of_range))
    assert not tw.bumper()
    tw = Twin(obstacles=boxes)
    assert tw.distances()[0] == tw.distances()[0]  # one reading per instant
    noisy = []
    for _ in range(3):
        noisy.append(tw.distances()[0])
        tw.step(np.zeros(3))  # a new instant, a new noise draw
    assert np.all(np.abs(np.array(noisy) - 0.15) < 0.01) and np.ptp(noisy) > 0  # 10 mV: a few mm here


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
    # the controller ramps the applied set point at wheel_acceleration_limit, the three together, and
    # stops at the motor limit: 9.82 rad/s at 39.3 rad/s² is 0.25 s, 25 control periods of 10 ms
    twin.reset()
    ramp, lim = P.wheel_acceleration_limit, P.wheel_speed_limit
    last = np.zeros(3)
    for _ in range(30):
        twin.step([100.0, -100.0, 0.0])
        cmd = twin.wheel_command()
        assert np.max(np.abs(cmd - last)) <= ramp * twin.control_period * (1 + 1e-9)
        assert np.max(np.abs(cmd)) <= lim * (1 + 1e-12) and cmd[2] == 0.0
        last = cmd
    np.testing.assert_allclose(twin.wheel_command(), [lim, -lim, 0.0])


def test_without_the_ramp_the_set_point_steps():
    tw = Twin(replace(P, wheel_acceleration_limit=None))
    tw.step([100.0, -100.0, 0.0])
    np.testing.assert_allclose(tw.wheel_command(), [P.wheel_speed_limit, -P.wheel_speed_limit, 0.0])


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


# ------------------------------------------------------------------------------ per-wheel parameters
J = kinematics.jacobian()
J_INV = np.linalg.inv(J)
VX = np.array([0.3, 0.0, 0.0])


def _steady_twist(plant, twist=VX, settle=2.0, window=1.0):
    """Mean local twist [m/s, m/s, rad/s], motor torques [N m] and wheel speeds [rad/s] over ``window`` [s]
    after ``settle`` [s] of open-loop driving at ``twist`` (roller hand-overs ripple the turn rate)."""
    plant.reset()
    wheels = kinematics.twist_to_wheel_speeds(twist)
    n, m = round(settle / plant.control_period), round(window / plant.control_period)
    tw, tq, ws = [], [], []
    for i in range(n + m):
        plant.step(wheels)
        if i >= n:
            tw.append(plant.twist())
            ws.append(plant.wheel_speeds())
            if hasattr(plant, "motor_torques"):
                tq.append(plant.motor_torques())
    return np.mean(tw, 0), (np.mean(tq, 0) if tq else None), np.mean(ws, 0)


def test_a_smaller_wheel_turns_the_robot_as_the_kinematics_predict():
    # wheel 1 10 % small, commands for the nominal radius: its rim runs 10 % slow, and with no slip the
    # robot moves as J⁻¹ of the true rim speeds (0.285, 0.0087, 0.0475); the contact sinks every wheel by
    # about 0.2 mm alike, which leaves the ratio. Tolerance 10 % of the yaw rate (roller ripple, load).
    params = P.with_wheel(0, radius_scale=0.9)
    rim = J @ VX * params.wheel_radii / P.wheel_radius
    expected = J_INV @ rim
    tw, _, _ = _steady_twist(Twin(params))
    assert tw[2] == pytest.approx(expected[2], rel=0.10)
    assert tw[0] == pytest.approx(expected[0], rel=0.01)
    # at run time ('worn' = 10 % radius loss) the rescaled rollers give the same physics as built ones
    worn = Twin()
    worn.set_fault(0, "worn", 0.1)
    np.testing.assert_allclose(worn.wheel_radii(), params.wheel_radii)
    tw_worn, _, _ = _steady_twist(worn)
    assert tw_worn[2] == pytest.approx(tw[2], rel=0.02)


def test_a_locked_wheel_gives_the_no_slip_twist_of_the_other_two():
    # wheel 1 brakes at vx 0.3 m/s: the robot rolls on wheels 2 and 3 as J⁻¹ [0, v2, v3] predicts
    # (0.150, 0.087, 0.475); the motor saturates against the brake
    tw = Twin()
    tw.set_fault(0, "locked")
    twist, torque, speeds = _steady_twist(tw)
    expected = J_INV @ (J @ VX * [0.0, 1.0, 1.0])
    np.testing.assert_allclose(twist, expected, rtol=0.10)
    assert abs(speeds[0]) < 0.01  # the brake holds (rad/s)
    assert abs(torque[0]) == pytest.approx(P.motor_torque_limit, rel=1e-6)


def test_a_free_wheel_gives_no_torque_and_rolls():
    tw = Twin()
    tw.set_fault(0, "free")
    twist, _, speeds = _steady_twist(tw)
    for _ in range(10):
        tw.step_twist(VX)
        assert tw.motor_torques()[0] == 0.0
    assert abs(speeds[0]) > 0.5  # dragged along by the floor [rad/s]
    assert twist[2] > 0.2  # the two driven wheels now turn the robot (measured 0.36 rad/s)


def test_weak_motor_and_set_wheel_change_the_torque_limit_at_run_time():
    # without the controller's ramp a step start saturates the motors (with it they stay below 0.13 N m)
    tw = Twin(replace(P, wheel_acceleration_limit=None))
    tw.set_fault(2, "weak", 0.5)
    tw.set_wheel(1, torque_limit=0.05)
    peak = np.zeros(3)
    for _ in range(30):
        tw.step_twist([0.0, 0.5, 0.0])
        peak = np.maximum(peak, np.abs(tw.motor_torques()))
    assert peak[1] == pytest.approx(0.05, rel=1e-9)
    assert peak[2] == pytest.approx(0.5 * P.motor_torque_limit, rel=1e-9)
    assert tw.wheel(2).torque_limit == pytest.approx(0.5 * P.motor_torque_limit)


def test_a_slippery_wheel_slips():
    # wheel 1's roller-floor friction 0.05 (nominal 1.0): at 0.5 m/s its rim outruns the floor
    def slip(twin):
        for _ in range(50):
            twin.step_twist([0.5, 0.0, 0.0])
        return np.abs(twin.wheel_speeds() * twin.wheel_radii() - J @ twin.twist())

    nominal, slippery = Twin(), Twin(P.with_wheel(0, roller_friction=0.05))
    assert np.all(slip(nominal) < 0.01)  # [m/s]
    assert slip(slippery)[0] > 0.1
    runtime = Twin()
    runtime.set_wheel(0, roller_friction=0.05)
    assert slip(runtime)[0] > 0.1


def test_healing_restores_the_nominal_physics_bit_for_bit():
    def run(twin):
        twin.reset((0.5, 0.2, 0.1))
        for _ in range(100):
            twin.step_twist([0.3, -0.2, 0.5])
        return twin.data.qpos.copy()

    fresh = run(Twin())
    tw = Twin()
    for kind, value in (("locked", None), ("free", None), ("weak", 0.3), ("worn", 0.2)):
        tw.set_fault(1, kind, value)
    tw.set_wheel(1, roller_friction=0.3)
    faulty = run(tw)
    assert tw.faults()[1].locked and not tw.faults()[0].locked  # faults survive reset
    tw.clear_faults()
    tw.set_wheel(1, roller_friction=None)  # None keeps the current value: this must not heal it
    assert tw.wheel(1).roller_friction == 0.3
    tw = Twin()
    tw.set_fault(1, "worn", 0.2)
    tw.set_fault(2, "locked")
    run(tw)
    tw.clear_faults()
    assert np.array_equal(run(tw), fresh)
    assert not np.allclose(faulty, fresh)


@pytest.mark.parametrize(
    "call",
    [
        lambda t: t.set_fault(3, "locked"),
        lambda t: t.set_fault(-1, "locked"),
        lambda t: t.set_fault(0, "melted"),
        lambda t: t.set_fault(0, "weak", 0.0),
        lambda t: t.set_fault(0, "weak", 1.5),
        lambda t: t.set_fault(0, "weak"),
        lambda t: t.set_fault(0, "worn", 0.5),
        lambda t: t.set_fault(0, "worn", float("nan")),
        lambda t: t.set_fault(0, "locked", 1.0),
        lambda t: t.set_wheel(0, radius_scale=2.0),
        lambda t: t.set_wheel(0, torque_limit=-1.0),
        lambda t: Twin(contact_pairs=False).set_wheel(0, roller_friction=0.5),
    ],
)
def test_bad_wheel_changes_are_refused(twin, call):
    with pytest.raises(ConfigError):
        call(twin)
    assert all(f.healthy for f in twin.faults())


# ------------------------------------------------------------------------------ odometry model
def test_odometry_wheel_distance_scales_its_turn():
    # pure rotation: the odometry's yaw is Σ r Δφ / (3 L_odo), so assuming L 10 % long reads 1/1.1 of it
    nominal = drive(np.array([0.0, 0.0, 0.5]), 4.0, twin=Twin())
    longer = Twin(replace(P, odometry=OdometryParams(wheel_distance=1.1 * P.wheel_distance)))
    res = drive(np.array([0.0, 0.0, 0.5]), 4.0, twin=longer)
    assert res.odometry.theta == pytest.approx(nominal.odometry.theta / 1.1, rel=1e-9)
    assert res.final_pose == nominal.final_pose  # the physics does not know


def test_odometry_per_wheel_radius_reads_a_turn():
    # straight ahead with wheel 3 assumed 10 % big: the odometry sees a turn at 0.1 r v3 / (3 L r) rad/s
    params = replace(P, odometry=OdometryParams(wheel_radii=(0.060, 0.060, 0.066)))
    res = drive(np.array([0.3, 0.0, 0.0]), 4.0, twin=Twin(params))
    v3 = (J @ VX)[2] * 0.060 / P.wheel_radius  # the odometry's rim speed of wheel 3 at radius 0.060
    expected = 0.1 * v3 / (3 * P.wheel_distance) * res.duration
    assert res.odometry.theta == pytest.approx(expected, rel=0.02)  # start-up: the first 0.1 s is slower
    assert abs(res.final_pose.theta) < 1e-6


def test_encoder_counts_quantise_the_angles():
    counts = 64
    tw = Twin(replace(P, odometry=OdometryParams(encoder_counts_per_turn=counts)))
    res = drive(np.array([0.3, 0.2, 0.0]), 3.0, twin=tw)
    steps = tw.wheel_angles() / (2 * math.pi / counts)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    exact = drive(np.array([0.3, 0.2, 0.0]), 3.0, twin=Twin())
    gap = np.hypot(res.odometry.x - exact.odometry.x, res.odometry.y - exact.odometry.y)
    # a reading is at most one count (Δ) behind per wheel: the heading is off by at most r Δ / L on the
    # way, and the end by about a count of rim travel
    r, step = P.odometry_wheel_radius, 2 * math.pi / counts
    assert 0 < gap < res.distance * r * step / P.wheel_distance + 2 * r * step
    with pytest.raises(ConfigError, match="encoder_counts_per_turn"):
        OdometryParams(encoder_counts_per_turn=0)


# ------------------------------------------------------------------------------ lazy sensors
def test_reading_sensors_does_not_change_the_physics():
    # sensors are computed only when read (a forward pass that leaves the state alone): a run that
    # reads every sensor every period and one that reads none end bit for bit in the same state, and
    # match a twin that computes sensors in every physics step
    def run(twin, read):
        rng = np.random.default_rng(3)
        for _ in range(100):
            twin.step(rng.uniform(-5, 5, 3))
            if read:
                twin.sensors()
                twin.distances()
        return twin.data.qpos.copy(), twin.sensors()

    (q0, _), (q1, s1), (q2, s2) = (
        run(Twin(), False),
        run(Twin(), True),
        run(Twin(lazy_sensors=False), True),
    )
    assert np.array_equal(q0, q1) and np.array_equal(q0, q2)
    np.testing.assert_array_equal(s1.gyro, s2.gyro)
    np.testing.assert_array_equal(s1.accelerometer, s2.accelerometer)
    assert s1.bumper_force == s2.bumper_force


# ------------------------------------------------------------------------------ kinematic plant
def test_kinematic_plant_locked_and_worn_wheels():
    kp = KinematicPlant(control_period=0.01)
    kp.set_fault(0, "locked")
    twist, _, speeds = _steady_twist(kp)
    np.testing.assert_allclose(twist, J_INV @ (J @ VX * [0.0, 1.0, 1.0]), rtol=1e-6)
    assert speeds[0] == 0.0
    kp.clear_faults()
    kp.set_fault(0, "worn", 0.1)
    twist, _, _ = _steady_twist(kp)
    np.testing.assert_allclose(twist, J_INV @ (J @ VX * [0.9, 1.0, 1.0]), rtol=1e-6)
    with pytest.raises(ConfigError, match="free"):
        kp.set_fault(1, "free")
    # weak has no torque to act on here: accepted, recorded, no effect
    kp.clear_faults()
    kp.set_fault(2, "weak", 0.5)
    assert kp.faults()[2].weak == 0.5
    np.testing.assert_allclose(_steady_twist(kp)[0], VX, atol=1e-9)


def test_kinematic_plant_takes_the_per_wheel_radius_and_odometry_model():
    params = replace(P.with_wheel(1, radius_scale=1.05), odometry=OdometryParams(encoder_counts_per_turn=128))
    kp = KinematicPlant(params, control_period=0.01)
    twist, _, _ = _steady_twist(kp, twist=np.array([0.0, 0.3, 0.0]))
    np.testing.assert_allclose(twist, J_INV @ (J @ [0.0, 0.3, 0.0] * [1.0, 1.05, 1.0]), rtol=1e-6, atol=1e-12)
    steps = kp.wheel_angles() / (2 * math.pi / 128)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert make_plant("kinematic", 0.01, params).wheel_radii()[1] == pytest.approx(1.05 * P.wheel_radius)
    with pytest.raises(ConfigError, match="kinematic plant takes no obstacles"):
        make_plant("kinematic", 0.01, obstacles=())


def test_a_world_in_the_twin_moves_and_counts_contacts():
    # a wall 0.4 m ahead of the body and a box moving along y at 0.5 m/s: the mocap body is where the
    # world's path says at the twin's time, the IR sees the wall, and driving into it is one contact onset
    from twin.worlds import world_from_dict

    face = 1.0 + P.body_radius + 0.4
    w = world_from_dict({"world": {
        "bounds": [0, 0, 5, 4], "start": [1.0, 1.0, 0.0],
        "walls": [{"start": [face + 0.025, 0.0], "end": [face + 0.025, 2.0], "thickness": 0.05}],
        "moving": [{"shape": "box", "half_size": [0.1, 0.1], "path": [[3.0, 3.0], [3.0, 0.0]], "speed": 0.5}],
    }})
    tw = Twin(world=w, control_period=0.05, sensor_seed=None)
    tw.reset((1.0, 1.0, 0.0))
    assert tw.distances()[0] == pytest.approx(0.4, abs=3e-3)
    assert tw.world_contacts() == [] and tw.contact_onsets == 0
    for _ in range(60):  # 3 s at 0.3 m/s: 0.9 m, into the wall after 0.4 m
        tw.step_twist([0.3, 0.0, 0.0])
    assert 1 <= tw.contact_onsets <= 3 and tw.contact_steps > 10  # a bounce or two, then pressed
    assert {name for name, _ in tw.world_contacts()} == {"world_wall0"}
    assert tw.pose().x == pytest.approx(face - P.body_radius, abs=0.01)  # held at the wall face
    box = tw.model.body("world_moving0").mocapid[0]
    # mocap set before the last physics step, at t - timestep
    np.testing.assert_allclose(tw.data.mocap_pos[box, :2], w.moving[0].position(tw.time - tw.timestep))


def test_gyro_reads_what_the_mujoco_gyro_sensor_does():
    # Twin.gyro() skips the forward pass: the free joint's body-frame angular velocity through the IMU
    # site's rotation must equal MuJoCo's own gyro sensor at the same state
    twin = Twin(control_period=0.05)
    twin.reset((1.0, 1.0, 0.3))
    for w in ([3.0, -2.0, 4.0], [-5.0, -5.0, -5.0]):
        for _ in range(10):
            twin.step(np.array(w))
        np.testing.assert_allclose(twin.gyro(), twin.sensor("gyro"), atol=1e-12)
    assert abs(twin.gyro()[2]) > 0.5  # it is turning: the check compares real numbers


def test_ir_on_an_empty_floor_is_the_cast_reading():
    # on an empty floor the twin skips the ray casts: the readings (noise draws included) must equal what
    # casting the beams gives, with the robot driving and turning
    from twin.robot.sensors import ir_distances

    fast, cast = Twin(control_period=0.05, sensor_seed=3), Twin(control_period=0.05, sensor_seed=3)
    cast._ir_blind = False  # force the rays
    assert fast._ir_blind
    for tw in (fast, cast):
        tw.reset((1.0, 1.0, 0.2))
    for _ in range(20):
        for tw in (fast, cast):
            tw.step(np.array([3.0, -2.0, 1.0]))
        np.testing.assert_array_equal(fast.distances(), cast.distances())
    cast._positions()
    assert np.all(ir_distances(cast.model, cast.data) > 0.4)  # nothing in range, as the fast path says


# ------------------------------------------------------------------------ fast paths, bit for bit
def _full_state(twin):
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s = np.empty(mujoco.mj_stateSize(twin.model, spec))
    mujoco.mj_getState(twin.model, twin.data, s, spec)
    return np.concatenate([s, twin.data.qacc_warmstart])


def test_a_period_in_one_call_is_the_ramp_stepped_one_physics_step_at_a_time():
    # Twin.step steps the ramp's steps one by one and the rest of the period in one mj_step(nstep) call;
    # the motor controller's ramp applied at every single physics step (the rule of Twin._ramp_command,
    # written out here) must end in the same state bit for bit, periods where the ramp ends mid-period
    # and periods it spans whole included
    period = 0.05
    fast, slow = Twin(control_period=period), Twin(control_period=period)
    for tw in (fast, slow):
        tw.reset((1.0, 1.0, 0.3))
    rng = np.random.default_rng(5)
    commands = [rng.uniform(-4, 4, 3) if k % 7 else rng.uniform(-9, 9, 3) for k in range(60)]
    m, d, ids = slow.model, slow.data, slow._motor_ids
    gear, lim = float(m.actuator_gear[ids[0], 0]), slow.wheel_speed_limit
    dw = P.wheel_acceleration_limit * slow.timestep
    cmd, ramp_lengths = np.zeros(3), []
    for c in commands:
        fast.step(c)
        target, k = np.clip(c, -lim, lim), 0
        for _ in range(slow.n_substeps):
            if not np.array_equal(cmd, target):
                diff = target - cmd
                big = float(np.max(np.abs(diff)))
                cmd = target if big <= dw else cmd + diff * (dw / big)
                k += 1
            d.ctrl[ids] = cmd * gear
            mujoco.mj_step(m, d)
        ramp_lengths.append(k)
    assert any(1 < k < slow.n_substeps for k in ramp_lengths)  # the ramp ended inside a period
    assert any(k == slow.n_substeps for k in ramp_lengths)  # and lasted a whole one
    np.testing.assert_array_equal(_full_state(fast), _full_state(slow))
    np.testing.assert_array_equal(fast.wheel_command(), cmd)


def test_the_bumper_shortcut_holds_exactly_where_the_base_cannot_touch_the_floor():
    # on an empty floor the bumper reads 0 without a forward pass while the base's cylinders are clear of
    # the floor: the forward pass then finds no contact on the base body (the only ones the touch sensor
    # sums) and reads 0; rolled far enough for the strip to reach the floor, the twin asks MuJoCo
    tw = Twin(control_period=0.05)
    tw.reset((1.0, 1.0, 0.0))
    base = tw.model.body("base").id

    def base_contacts():
        g = tw.data.contact.geom[: tw.data.ncon]
        return int(np.sum(tw.model.geom_bodyid[g] == base))

    for _ in range(20):
        tw.step(np.array([4.0, -4.0, 2.0]))
        assert tw._bumper_clear() and tw.bumper_force() == 0.0
        assert tw.sensor("bumper")[0] == 0.0 and base_contacts() == 0  # what the forward pass gives
    q, a = tw.data.qpos, tw._qadr
    # the strip's edge meets the floor at a roll of 0.13 rad
    for roll, clear in ((0.10, True), (0.15, False), (0.30, False)):
        q[a + 3 : a + 7] = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
        tw._stage = 0  # the state changed by hand: derived quantities are stale
        assert tw._bumper_clear() == clear
        assert tw.bumper_force() == tw.sensor("bumper")[0]
        assert (base_contacts() > 0) != clear


def test_wheel_angles_are_the_joints_after_every_step_and_reset(twin):
    # the twin keeps the angles its step read for the PID and the sample at the same instant: they must
    # be the joints' positions now, after a step, a reset (same time, another state) and a second step,
    # and a caller's copy must not be the kept one
    twin.reset()
    joints = lambda: twin.data.qpos[twin._wheel_qadr]  # noqa: E731
    for _ in range(3):
        twin.step(np.array([2.0, -1.0, 0.5]))
        a = twin.wheel_angles()
        assert np.array_equal(a, joints()) and np.any(a != 0.0)
        a[:] = 99.0
        assert np.array_equal(twin.wheel_angles(), joints())
    twin.reset((0.3, 0.0, 1.0))
    assert np.array_equal(twin.wheel_angles(), joints()) and np.all(twin.wheel_angles() == 0.0)


def test_wheel_speed_set_points_are_validated_as_before(twin):
    from twin._validate import finite_floats

    twin.reset()
    for bad in ([1.0, float("nan"), 0.0], np.array([1.0, np.inf, 0.0]), np.array([np.nan, 1.0, 0.0])):
        with pytest.raises(ConfigError, match="wheel_speeds must be finite"):
            twin.step(bad)
    with pytest.raises(ConfigError, match="3 numbers"):
        twin.step(np.zeros(4))
    # huge but finite: the sum overflows, the full check passes it
    assert finite_floats("x", np.array([1e308, 1e308, 0.0]), 3) == [1e308, 1e308, 0.0]
    assert finite_floats("x", [1, 2, 3], 3) == [1.0, 2.0, 3.0]
