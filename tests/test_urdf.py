"""The URDF export agrees with the MJCF: same tree, masses and forward kinematics (read back by yourdfpy)."""

import json

import mujoco
import numpy as np
import pytest
import yourdfpy

from twin.cli import main
from twin.params import ROBOTINO4 as P
from twin.sim import SCENE_XML
from twin.urdf import export_urdf


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(SCENE_XML))


@pytest.fixture(scope="module")
def urdf(model, tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "robotino4.urdf"
    path.write_text(export_urdf(model))
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)


def _pose_in_base(model, data, body):
    b, base = data.body(body), data.body("base")
    rb = base.xmat.reshape(3, 3)
    T = np.eye(4)
    T[:3, :3] = rb.T @ b.xmat.reshape(3, 3)
    T[:3, 3] = rb.T @ (b.xpos - base.xpos)
    return T


def test_tree_and_mass(urdf):
    n_rollers = 3 * P.roller_rows * P.rollers_per_row
    assert len(urdf.robot.links) == 1 + 3 + n_rollers
    assert all(j.type == "continuous" for j in urdf.robot.joints)
    assert len(urdf.actuated_joint_names) == 3 + n_rollers
    assert sum(link.inertial.mass for link in urdf.robot.links) == pytest.approx(P.mass)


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
            urdf.get_transform(body, "base"), _pose_in_base(model, data, body), atol=1e-6
        )


def test_cli_writes_the_file(tmp_path, capsys):
    out = tmp_path / "r.urdf"
    assert main(["export-urdf", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["links"] == 1 + 3 + 3 * P.roller_rows * P.rollers_per_row
    assert out.stat().st_size > 10_000
