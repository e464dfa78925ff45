"""The URDF export agrees with the MJCF: same tree, masses and forward kinematics (read back by yourdfpy)."""

import json

import mujoco
import numpy as np
import pytest
import yourdfpy

from twin.cli import main
from twin.params import ROBOTINO4 as P
from twin.robot.sim import load_spec
from twin.robot.urdf import MOUNTS, export_urdf

N_FRAMES = 1 + 9 + 1 + 2 + 1  # base_footprint, IR sensors, IMU, laser + camera, camera optical frame


@pytest.fixture(scope="module")
def model():
    return load_spec().compile()  # the robot built from RobotParams (IR sites included)


@pytest.fixture(scope="module")
def urdf(model, tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "robotino4.urdf"
    path.write_text(export_urdf(model))
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)


def _pose_in_base(model, data, body):
    """Pose of MuJoCo body ``body`` in the base frame (= URDF base_link)."""
    b, base = data.body(body), data.body("base")
    rb = base.xmat.reshape(3, 3)
    T = np.eye(4)
    T[:3, :3] = rb.T @ b.xmat.reshape(3, 3)
    T[:3, 3] = rb.T @ (b.xpos - base.xpos)
    return T


def test_tree_and_mass(urdf):
    n_rollers = 3 * P.roller_rows * P.rollers_per_row
    assert len(urdf.robot.links) == 1 + 3 + n_rollers + N_FRAMES
    assert urdf.base_link == "base_footprint"
    moving = [j for j in urdf.robot.joints if j.type == "continuous"]
    assert len(moving) == len(urdf.actuated_joint_names) == 3 + n_rollers
    assert all(j.type == "fixed" for j in urdf.robot.joints if j not in moving)
    assert sum(link.inertial.mass for link in urdf.robot.links if link.inertial) == pytest.approx(P.mass)
    # every wheel and roller can be seen, not only collided with
    for link in urdf.robot.links:
        if link.name.startswith("wheel"):
            assert link.visuals, link.name


def test_ros_frames(model, urdf):
    urdf.update_cfg({})
    # base_link stands at the base's height above base_footprint, on the floor
    T = urdf.get_transform("base_link", "base_footprint")
    np.testing.assert_allclose(T[:3, 3], [0, 0, model.body("base").pos[2]], atol=1e-12)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    rb, pb = data.body("base").xmat.reshape(3, 3), data.body("base").xpos
    for k in range(1, 10):
        T = urdf.get_transform(f"ir{k}_link", "base_link")
        site = data.site(f"ir{k}")
        np.testing.assert_allclose(T[:3, 3], rb.T @ (site.xpos - pb), atol=1e-9)
        # x along the beam (the site's z axis), as sensor_msgs/Range measures
        np.testing.assert_allclose(T[:3, 0], rb.T @ site.xmat.reshape(3, 3)[:, 2], atol=1e-9)
        # sensor k looks 40° further counter-clockwise, in the floor plane
        a = np.radians(40.0 * (k - 1))
        np.testing.assert_allclose(T[:3, 0], [np.cos(a), np.sin(a), 0.0], atol=1e-5)
    np.testing.assert_allclose(urdf.get_transform("imu_link", "base_link")[:3, 3], data.site("imu").xpos - pb,
                               atol=1e-9)  # fmt: skip
    # the camera where RobotParams puts it (position above the floor; base_link sits at the axle height)
    (cx, cy, cz), cam_pitch = P.camera_position, P.camera_pitch_deg
    mounts = {**MOUNTS, "camera_link": ((cx, cy, cz - float(model.body("base").pos[2])), cam_pitch)}
    for name, (pos, pitch) in mounts.items():
        T = urdf.get_transform(name, "base_link")
        np.testing.assert_allclose(T[:3, 3], pos, atol=1e-9)
        # looking ahead, tilted down by -pitch: x has a negative z component for a negative pitch
        assert T[2, 0] == pytest.approx(np.sin(np.radians(pitch)), abs=1e-8)
        assert T[1, 0] == pytest.approx(0.0, abs=1e-12)
    # the optical frame: z ahead (camera x), x right (camera -y), y down (camera -z)
    C = urdf.get_transform("camera_optical_frame", "camera_link")[:3, :3]
    np.testing.assert_allclose(C, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-8)


def test_forward_kinematics_match_mujoco(model, urdf):
    rng = np.random.default_rng(3)
    data = mujoco.MjData(model)
    cfg = {}
    for name in urdf.actuated_joint_names:
        q = rng.uniform(-np.pi, np.pi)
        cfg[name] = q
        data.qpos[model.joint(name).qposadr[0]] = q
    mujoco.mj_kinematics(model, data)
    urdf.update_cfg(cfg)
    rollers = [model.body(i).name for i in range(model.nbody) if "_roller_" in model.body(i).name]
    for body in ("wheel1", "wheel2", "wheel3", *rollers[::7]):
        np.testing.assert_allclose(
            urdf.get_transform(body, "base_link"), _pose_in_base(model, data, body), atol=1e-6
        )


def test_cli_writes_the_file(tmp_path, capsys):
    out = tmp_path / "r.urdf"
    assert main(["export-urdf", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["links"] == 1 + 3 + 3 * P.roller_rows * P.rollers_per_row + N_FRAMES
    assert out.stat().st_size > 10_000
