"""The MJCF model: compiles, steps cleanly, and agrees with twin.params (the one source of truth)."""

import math

import mujoco
import numpy as np
import pytest

from twin.params import ROBOTINO4 as P
from twin.sim import DISTANCE_SENSORS, MOTORS, ROBOT_XML, SCENE_XML, WHEELS


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(SCENE_XML))


def test_robot_file_compiles_on_its_own():
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    assert m.nu == 3 and m.body("base").id > 0


def test_random_controls_five_seconds_no_warnings(model):
    # MuJoCo Menagerie's model test: random controls inside the actuator ranges, fail on any warning
    d = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(50):  # a new random command every 0.1 s for 5 s
        d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, d, nstep=50)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert d.time == pytest.approx(5.0)
    assert [w.number for w in d.warning] == [0] * len(d.warning)
    # the robot stays upright on the floor throughout such abuse
    assert abs(d.joint("root").qpos[2] - P.wheel_radius) < 0.005


def test_geometry_matches_params(model):
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    base = d.body("base")
    for name, alpha in zip(WHEELS, P.wheel_angles, strict=True):
        rel = base.xmat.reshape(3, 3).T @ (d.body(name).xpos - base.xpos)
        assert np.hypot(rel[0], rel[1]) == pytest.approx(P.wheel_distance, abs=1e-6)
        assert math.atan2(rel[1], rel[0]) == pytest.approx(
            math.atan2(math.sin(alpha), math.cos(alpha)), abs=1e-5
        )
        assert abs(rel[2]) < 1e-9
        # hinge axis points inwards, so positive speed drives along (-sin a, cos a) like J's row
        axis = d.xaxis[model.joint(name).id]
        np.testing.assert_allclose(axis, [-math.cos(alpha), -math.sin(alpha), 0.0], atol=1e-5)
    assert model.body("base").pos[2] == pytest.approx(P.wheel_radius)
    chassis = model.geom("chassis")
    assert chassis.size[0] == pytest.approx(P.body_radius)
    top = model.body("base").pos[2] + chassis.pos[2] + chassis.size[1]
    assert top == pytest.approx(P.body_height)


def test_rollers_match_params(model):
    rollers = [i for i in range(model.nbody) if "_roller_" in model.body(i).name]
    assert len(rollers) == 3 * P.roller_rows * P.rollers_per_row
    for b in rollers:
        gid = model.body_geomadr[b]
        g = model.geom(gid)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert g.size[0] == pytest.approx(P.roller_radius)
        assert g.size[1] == pytest.approx(P.roller_half_length, abs=1e-6)
        assert np.hypot(*model.body(b).pos[:2]) == pytest.approx(P.roller_centre_radius)
        assert model.body(b).mass[0] == pytest.approx(P.roller_mass)
        jid = model.body_jntadr[b]
        assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.body_jntnum[b] == 1


def test_envelope_stays_round_as_the_wheel_turns(model):
    # lowest point of wheel 2's roller capsules below its axle, over one roller pitch and more
    d = mujoco.MjData(model)
    j = model.joint("wheel2")
    geoms = [g for g in range(model.ngeom) if "wheel2_roller" in model.body(model.geom_bodyid[g]).name]
    heights = []
    for phi in np.linspace(0.0, 2 * math.pi / 8, 200):
        d.qpos[j.qposadr[0]] = phi
        mujoco.mj_kinematics(model, d)
        axle_z = d.body("wheel2").xpos[2]
        low = min(
            d.geom_xpos[g][2] - model.geom_size[g][1] * abs(d.geom_xmat[g][8]) - model.geom_size[g][0]
            for g in geoms
        )
        heights.append(axle_z - low)
    heights = np.array(heights)
    assert heights.min() == pytest.approx(P.wheel_radius, abs=1e-6)
    n = P.roller_rows * P.rollers_per_row
    bulge = P.roller_centre_radius * (1 / math.cos(math.pi / (2 * n)) - 1)
    assert heights.max() - heights.min() == pytest.approx(bulge, rel=0.05)
    assert heights.max() - heights.min() < 0.3e-3  # round to 0.3 mm


def test_motors_match_params(model):
    for name, joint in zip(MOTORS, WHEELS, strict=True):
        a = model.actuator(name)
        assert model.joint(a.trnid[0]).name == joint
        assert a.gear[0] == pytest.approx(P.gear_ratio)
        limit = P.motor_speed_limit_rpm * 2 * math.pi / 60
        np.testing.assert_allclose(a.ctrlrange, [-limit, limit], rtol=1e-6)
        np.testing.assert_allclose(a.forcerange, [-P.motor_torque_limit, P.motor_torque_limit])
        assert a.gainprm[0] == pytest.approx(P.motor_kv)
        assert a.biasprm[2] == pytest.approx(-P.motor_kv)
        assert a.dyntype[0] == mujoco.mjtDyn.mjDYN_FILTEREXACT
        assert a.dynprm[0] == pytest.approx(P.motor_response_time)
        assert model.joint(joint).armature[0] == pytest.approx(P.motor_armature)
    assert P.wheel_speed_limit == pytest.approx(3000 * 2 * math.pi / 60 / 32)


def test_mass_and_inertia_match_params(model):
    assert mujoco.mj_getTotalmass(model) == pytest.approx(P.mass, abs=1e-9)
    base = model.body("base")
    assert base.mass[0] == pytest.approx(P.base_mass)
    np.testing.assert_allclose(base.inertia, P.base_inertia)
    assert base.ipos[2] + base.pos[2] == pytest.approx(P.base_com_height)
    assert P.base_mass + 3 * P.wheel_mass == pytest.approx(P.mass)
    # a realistic chassis inertia: that of a solid cylinder of the chassis' size, within 10 %
    r, h = P.body_radius, P.body_height - 0.03
    assert P.base_inertia[2] == pytest.approx(0.5 * P.base_mass * r**2, rel=0.1)
    assert P.base_inertia[0] == pytest.approx(P.base_mass * (3 * r**2 + h**2) / 12, rel=0.1)


def test_sensors_match_params(model):
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    for name, angle in zip(DISTANCE_SENSORS, P.distance_sensor_angles_deg, strict=True):
        s = model.sensor(name)
        assert s.type[0] == mujoco.mjtSensor.mjSENS_RANGEFINDER
        ray = d.site(model.site(s.objid[0]).id).xmat.reshape(3, 3)[:, 2]
        assert math.degrees(math.atan2(ray[1], ray[0])) % 360 == pytest.approx(angle % 360, abs=1e-3)
        assert abs(ray[2]) < 1e-6
    assert P.distance_sensor_angles_deg == tuple(40.0 * n for n in range(9))
    for name in (
        "gyro",
        "accelerometer",
        "bumper",
        *(f"{w}_angle" for w in WHEELS),
        *(f"{w}_speed" for w in WHEELS),
    ):
        assert model.sensor(name).id >= 0
    assert model.opt.timestep == pytest.approx(P.timestep)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_contact_filtering(model):
    # every robot geom: contype 1 / conaffinity 0 (touches the world, never itself); floor 1 / 1
    floor = model.geom("floor").id
    assert model.geom_contype[floor] == 1 and model.geom_conaffinity[floor] == 1
    base = model.body("base").id
    for g in range(model.ngeom):
        if g == floor:
            continue
        root = model.body_rootid[model.geom_bodyid[g]]
        assert root == base
        assert model.geom_conaffinity[g] == 0
        if "_roller_" in model.body(model.geom_bodyid[g]).name:
            assert model.geom_contype[g] == 1
    d = mujoco.MjData(model)
    mujoco.mj_step(model, d, nstep=250)
    for c in d.contact[: d.ncon]:
        assert floor in (c.geom1, c.geom2), "a robot geom touched another robot geom"
