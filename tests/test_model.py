"""The MuJoCo model is built from twin.params (the one source of truth): it compiles, steps cleanly, and has
the numbers of whatever RobotParams it was built from, the default Robotino 4 and a changed one."""

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from twin.params import ROBOTINO4, RobotParams, WheelParams
from twin.robot.sim import CAMERA, MOTORS, ROBOT_XML, SCENE_XML, WHEELS, Twin, load_spec, roller_name

CHANGED = replace(
    ROBOTINO4,
    wheel_angles_deg=(90.0, 210.0, 330.0),
    wheel_distance=0.20,
    wheel_radius=0.07,
    roller_radius=0.015,
    rollers_per_row=8,
    base_mass=15.0,
    base_inertia=(0.25, 0.26, 0.40),
    base_com_height=0.12,
    gear_ratio=24.0,
    motor_speed_limit_rpm=2500.0,
    motor_torque_limit=0.2,
    motor_kv=0.02,
    motor_response_time=0.04,
    motor_armature=0.002,
    body_radius=0.25,
    body_height=0.30,
    distance_sensor_angles_deg=tuple(60.0 * n for n in range(6)),
    timestep=0.001,
    wheels=(WheelParams(), WheelParams(radius_scale=0.95), WheelParams(torque_limit=0.1, kv=0.015)),
    camera_position=(0.2, 0.05, 0.40),
    camera_pitch_deg=-20.0,
    camera_fovy_deg=60.0,
)
"""Every robot number that the model takes, changed (a different robot, not a realistic one)."""


@pytest.fixture(scope="module", params=[ROBOTINO4, CHANGED], ids=["robotino4", "changed"])
def built(request):
    return request.param, load_spec(SCENE_XML, request.param).compile()


def test_robot_file_compiles_on_its_own():
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    assert m.nu == 3 and m.body("base").id > 0


def test_random_controls_five_seconds_no_warnings(built):
    # MuJoCo Menagerie's model test: random controls inside the actuator ranges, fail on any warning
    P, model = built
    d = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    n = round(0.1 / P.timestep)
    for _ in range(50):  # a new random command every 0.1 s for 5 s
        d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, d, nstep=n)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert d.time == pytest.approx(5.0)
    assert [w.number for w in d.warning] == [0] * len(d.warning)
    # the robot stays upright on the floor throughout such abuse
    assert abs(d.joint("root").qpos[2] - P.wheel_radius) < 0.005


def test_geometry_matches_params(built):
    P, model = built
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    base = d.body("base")
    for name, alpha in zip(WHEELS, P.wheel_angles, strict=True):
        rel = base.xmat.reshape(3, 3).T @ (d.body(name).xpos - base.xpos)
        assert np.hypot(rel[0], rel[1]) == pytest.approx(P.wheel_distance, abs=1e-9)
        assert math.atan2(rel[1], rel[0]) == pytest.approx(math.atan2(math.sin(alpha), math.cos(alpha)))
        assert abs(rel[2]) < 1e-9
        # hinge axis points inwards, so positive speed drives along (-sin a, cos a) like J's row
        axis = d.xaxis[model.joint(name).id]
        np.testing.assert_allclose(axis, [-math.cos(alpha), -math.sin(alpha), 0.0], atol=1e-9)
    assert model.body("base").pos[2] == pytest.approx(max(P.wheel_radii))
    chassis = model.geom("chassis")
    assert chassis.size[0] == pytest.approx(P.body_radius)
    top = P.wheel_radius + chassis.pos[2] + chassis.size[1]
    assert top == pytest.approx(P.body_height)
    bumper = model.geom("bumper")
    assert bumper.size[0] == pytest.approx(P.bumper_radius)
    lo, hi = P.bumper_span
    assert P.wheel_radius + bumper.pos[2] - bumper.size[1] == pytest.approx(lo)
    assert P.wheel_radius + bumper.pos[2] + bumper.size[1] == pytest.approx(hi)


def test_rollers_match_params(built):
    P, model = built
    rollers = [i for i in range(model.nbody) if "_roller_" in model.body(i).name]
    assert len(rollers) == 3 * P.roller_rows * P.rollers_per_row
    for w in range(3):
        s = P.wheels[w].radius_scale
        for row in range(P.roller_rows):
            for k in range(P.rollers_per_row):
                b = model.body(roller_name(w, row, k))
                g = model.geom(model.body_geomadr[b.id])
                assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
                assert g.size[0] == pytest.approx(s * P.roller_radius)
                assert g.size[1] == pytest.approx(s * P.roller_half_length)
                assert np.hypot(*b.pos[:2]) == pytest.approx(s * P.roller_centre_radius)
                assert abs(b.pos[2]) == pytest.approx(P.roller_row_offset)
                assert b.mass[0] == pytest.approx(P.roller_mass)
                jid = model.body_jntadr[b.id]
                assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
                assert model.body_jntnum[b.id] == 1
                assert model.dof_damping[model.jnt_dofadr[jid]] == pytest.approx(P.roller_damping)


@pytest.mark.parametrize("wheel", [0, 1])
def test_envelope_stays_round_as_the_wheel_turns(built, wheel):
    # lowest point of the wheel's roller capsules below its axle, over one roller pitch and more
    P, model = built
    d = mujoco.MjData(model)
    j = model.joint(WHEELS[wheel])
    geoms = [
        g for g in range(model.ngeom) if f"{WHEELS[wheel]}_roller" in model.body(model.geom_bodyid[g]).name
    ]
    heights = []
    for phi in np.linspace(0.0, 2 * math.pi / P.rollers_per_row * 1.5, 200):
        d.qpos[j.qposadr[0]] = phi
        mujoco.mj_kinematics(model, d)
        axle_z = d.body(WHEELS[wheel]).xpos[2]
        low = min(
            d.geom_xpos[g][2] - model.geom_size[g][1] * abs(d.geom_xmat[g][8]) - model.geom_size[g][0]
            for g in geoms
        )
        heights.append(axle_z - low)
    heights = np.array(heights)
    r = P.wheel_radii[wheel]
    assert heights.min() == pytest.approx(r, abs=1e-6)
    n = P.roller_rows * P.rollers_per_row
    bulge = P.wheels[wheel].radius_scale * P.roller_centre_radius * (1 / math.cos(math.pi / (2 * n)) - 1)
    assert heights.max() - heights.min() == pytest.approx(bulge, rel=0.05)


def test_motors_match_params(built):
    P, model = built
    for i, (name, joint) in enumerate(zip(MOTORS, WHEELS, strict=True)):
        w = P.wheel(i)
        a = model.actuator(name)
        assert model.joint(a.trnid[0]).name == joint
        assert a.gear[0] == pytest.approx(P.gear_ratio)
        limit = P.motor_speed_limit_rpm * 2 * math.pi / 60
        np.testing.assert_allclose(a.ctrlrange, [-limit, limit])
        np.testing.assert_allclose(a.forcerange, [-w.torque_limit, w.torque_limit])
        assert model.actuator_forcelimited[a.id]
        assert a.gainprm[0] == pytest.approx(w.kv)
        assert a.biasprm[2] == pytest.approx(-w.kv)
        assert a.dyntype[0] == mujoco.mjtDyn.mjDYN_FILTEREXACT
        assert a.dynprm[0] == pytest.approx(P.motor_lag)  # the lag behind the ramped set point
        assert model.joint(joint).armature[0] == pytest.approx(P.motor_armature)
    assert model.opt.timestep == P.timestep


def test_mass_and_inertia_match_params(built):
    P, model = built
    assert mujoco.mj_getTotalmass(model) == pytest.approx(P.mass, abs=1e-9)
    base = model.body("base")
    assert base.mass[0] == pytest.approx(P.base_mass)
    np.testing.assert_allclose(base.inertia, P.base_inertia)
    assert base.ipos[2] + P.wheel_radius == pytest.approx(P.base_com_height)
    for w in WHEELS:
        assert model.body(w).mass[0] == pytest.approx(P.wheel_hub_mass)
        np.testing.assert_allclose(model.body(w).inertia, P.wheel_hub_inertia)


def test_nominal_robot_mass_and_inertia_are_plausible():
    # the Robotino 4's 20 kg (URDF and Webots agree); a chassis inertia of a solid cylinder of its size
    P = ROBOTINO4
    assert P.mass == pytest.approx(20.0)
    r, h = P.body_radius, P.body_height - 0.03
    assert P.base_inertia[2] == pytest.approx(0.5 * P.base_mass * r**2, rel=0.1)
    assert P.base_inertia[0] == pytest.approx(P.base_mass * (3 * r**2 + h**2) / 12, rel=0.1)
    assert P.wheel_speed_limit == pytest.approx(3000 * 2 * math.pi / 60 / 32)


def test_sensors_match_params(built):
    P, model = built
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    n = len(P.distance_sensor_angles_deg)
    assert sum(model.sensor_type == mujoco.mjtSensor.mjSENS_RANGEFINDER) == n
    for k, angle in enumerate(P.distance_sensor_angles_deg):
        s = model.sensor(f"ir{k + 1}")
        assert s.type[0] == mujoco.mjtSensor.mjSENS_RANGEFINDER
        site = d.site(model.site(s.objid[0]).id)
        ray = site.xmat.reshape(3, 3)[:, 2]
        assert math.degrees(math.atan2(ray[1], ray[0])) % 360 == pytest.approx(angle % 360, abs=1e-9)
        assert abs(ray[2]) < 1e-9
        rel = site.xpos - d.body("base").xpos
        assert np.hypot(rel[0], rel[1]) == pytest.approx(P.body_radius)
    for name in ("gyro", "accelerometer", "bumper", *(f"{w}_angle" for w in WHEELS)):
        assert model.sensor(name).id >= 0
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_default_params_rebuild_the_placeholder_model():
    # the MJCF's placeholders are the default robot: rebuilding it from ROBOTINO4 changes nothing beyond
    # the file's rounding (6 digits), so the edits write what the file means
    raw = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    built = load_spec(SCENE_XML, ROBOTINO4, contact_pairs=False).compile()
    for field in (
        "body_pos",
        "body_quat",
        "body_mass",
        "body_inertia",
        "body_ipos",
        "geom_size",
        "geom_pos",
        "geom_friction",
        "geom_solref",
        "dof_damping",
        "dof_armature",
        "actuator_gainprm",
        "actuator_biasprm",
        "actuator_forcerange",
        "actuator_ctrlrange",
        "actuator_dynprm",
    ):
        np.testing.assert_allclose(getattr(built, field), getattr(raw, field), atol=1e-6, err_msg=field)


def test_contact_filtering_and_floor_pairs():
    # robot geoms have conaffinity 0 (they never touch each other) and contype bit 1 (obstacles, 1 / 1);
    # the rollers meet the floor through explicit pairs only, the chassis and bumper through bit 2
    model = Twin().model
    floor = model.geom("floor").id
    assert model.geom_contype[floor] == 0 and model.geom_conaffinity[floor] == 2
    base = model.body("base").id
    rollers = [g for g in range(model.ngeom) if "_roller_" in model.body(model.geom_bodyid[g]).name]
    for g in range(model.ngeom):
        if g == floor:
            continue
        assert model.body_rootid[model.geom_bodyid[g]] == base
        assert model.geom_conaffinity[g] == 0
    assert all(model.geom_contype[g] == 1 for g in rollers)
    for name in ("chassis", "bumper"):
        assert model.geom_contype[model.geom(name).id] == 3
    assert set(model.pair_geom1) == {floor}
    assert {int(g) for g in model.pair_geom2} == set(rollers)


def test_floor_pairs_give_the_contacts_the_broad_phase_gives():
    # same geoms in contact with the same friction, solref, solimp and dimension: the pairs change how
    # contacts are found, not what they are
    def contacts(contact_pairs):
        tw = Twin(contact_pairs=contact_pairs)
        for _ in range(30):
            tw.step_twist([0.3, 0.1, 0.4])
        d = tw.data
        return {
            (c.geom1, c.geom2): (c.dim, *c.friction, *c.solref, *c.solimp, c.includemargin)
            for c in d.contact[: d.ncon]
        }

    broad, pairs = contacts(False), contacts(True)
    assert len(broad) >= 3 and broad.keys() == pairs.keys()
    for k in broad:
        np.testing.assert_allclose(pairs[k], broad[k], rtol=1e-12)


def test_camera_matches_params(built):
    # the robot at rest at the origin: the camera's optical centre where the params put it (above the
    # floor), looking ahead tilted by the pitch, image up in the robot's x-z plane, the field of view
    P, model = built
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_camlight(model, d)
    cam = d.camera(CAMERA)
    np.testing.assert_allclose(cam.xpos, P.camera_position, atol=1e-12)
    p = math.radians(P.camera_pitch_deg)
    axes = cam.xmat.reshape(3, 3)
    np.testing.assert_allclose(-axes[:, 2], [math.cos(p), 0.0, math.sin(p)], atol=1e-12)  # looks along -z
    np.testing.assert_allclose(axes[:, 1], [-math.sin(p), 0.0, math.cos(p)], atol=1e-12)  # image up
    assert model.cam_fovy[model.camera(CAMERA).id] == pytest.approx(P.camera_fovy_deg)


def test_bad_params_are_refused():
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match="wheel_distance"):
        RobotParams(wheel_distance=-0.1)
    with pytest.raises(ConfigError, match="radius_scale"):
        WheelParams(radius_scale=0.0)
    with pytest.raises(ConfigError, match="torque_limit"):
        WheelParams(torque_limit=float("nan"))
    with pytest.raises(ConfigError, match="roller_radius"):
        RobotParams(roller_radius=0.1)
    with pytest.raises(ConfigError, match="wheels"):
        RobotParams(wheels=(WheelParams(),))
    with pytest.raises(ConfigError, match="wheel index"):
        ROBOTINO4.with_wheel(3, radius_scale=0.9)
    with pytest.raises(ConfigError, match="camera_position"):
        RobotParams(camera_position=(0.1, 0.0, -0.3))
    with pytest.raises(ConfigError, match="camera_fovy_deg"):
        RobotParams(camera_fovy_deg=0.0)
    with pytest.raises(ConfigError, match="camera_pitch_deg"):
        RobotParams(camera_pitch_deg=120.0)
