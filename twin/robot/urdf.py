"""Export the twin's robot as URDF, for ROS tools (robot_state_publisher, RViz) and other simulators.

The URDF is derived from the compiled MJCF, not written by hand, so it cannot drift from the model:
every body below ``base`` becomes a link (mass, centre of mass, inertia), every hinge a ``continuous``
joint, every geom a visual (group 2) or collision element; a link with no visual geom (the rollers) shows
its collision shapes as visuals. URDF has no capsule, so a capsule roller is exported as its exact union:
a cylinder and two spheres.

ROS conventions (REP 105, REP 103): the root is ``base_footprint`` on the floor under the robot, fixed to
``base_link`` (the MJCF ``base``) at the base's height; sensor frames are fixed links on ``base_link``:
``ir1_link`` … ``ir9_link`` at the MJCF IR sites with x along the beam (as ``sensor_msgs/Range`` wants),
``imu_link`` at the IMU site, ``laser_link`` and ``camera_link`` at `MOUNTS` (x ahead), and
``camera_optical_frame`` (z ahead, x right, y down, REP 103's optical convention).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from twin.robot.sim import CAMERA, SCENE_XML, load_spec

VISUAL_GROUP = 2

MOUNTS = {
    "laser_link": ((0.12, 0.0, 0.23), 0.0),
}
"""Frames the MJCF has no site or camera for: position on the base in [m] and pitch in [deg] (negative:
looking down). The twin's choice of the usual Robotino 4 mount (the laser scanner on the front of the top
plate); the real mount is adjustable, so edit it to match. ``camera_link`` is the model's camera
(`twin.robot.sim.CAMERA`, from `RobotParams.camera_position`)."""

ROOT = "base_footprint"
BASE = "base_link"


def _rpy(quat: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw (R = Rz(y) Ry(p) Rx(r)) of a MuJoCo quaternion (w, x, y, z)."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, dtype=float))
    r = m.reshape(3, 3)
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    if abs(r[2, 0]) < 1.0 - 1e-9:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return roll, pitch, yaw


def _fmt(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _origin(parent: ET.Element, pos: np.ndarray, quat: np.ndarray) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(pos), rpy=_fmt(_rpy(quat)))


def _geometry(parent: ET.Element, tag: str, shape: str, attrs: dict[str, str], pos, quat, name: str) -> None:
    el = ET.SubElement(parent, tag, name=name)
    _origin(el, pos, quat)
    geom = ET.SubElement(el, "geometry")
    ET.SubElement(geom, shape, **attrs)


def _add_geom(link: ET.Element, m: mujoco.MjModel, g: int, tag: str | None = None) -> None:
    tag = tag or ("visual" if m.geom_group[g] == VISUAL_GROUP else "collision")
    size, pos, quat = m.geom_size[g], m.geom_pos[g], m.geom_quat[g]
    name = m.geom(g).name or f"geom{g}"
    t = m.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        _geometry(
            link,
            tag,
            "cylinder",
            {"radius": f"{size[0]:.9g}", "length": f"{2 * size[1]:.9g}"},
            pos,
            quat,
            name,
        )
    elif t == mujoco.mjtGeom.mjGEOM_BOX:
        _geometry(link, tag, "box", {"size": _fmt(2 * size)}, pos, quat, name)
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        _geometry(link, tag, "sphere", {"radius": f"{size[0]:.9g}"}, pos, quat, name)
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        r, h = size[0], size[1]
        _geometry(link, tag, "cylinder", {"radius": f"{r:.9g}", "length": f"{2 * h:.9g}"}, pos, quat, name)
        axis = np.zeros(9)
        mujoco.mju_quat2Mat(axis, quat)
        z = axis.reshape(3, 3)[:, 2]
        for s, end in ((1, "a"), (-1, "b")):
            _geometry(link, tag, "sphere", {"radius": f"{r:.9g}"}, pos + s * h * z, quat, f"{name}_{end}")
    else:
        raise ValueError(f"geom type {t} of {name!r} has no URDF equivalent")


def _add_inertial(link: ET.Element, m: mujoco.MjModel, b: int) -> None:
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, m.body_ipos[b], m.body_iquat[b])
    ET.SubElement(inertial, "mass", value=f"{m.body_mass[b]:.9g}")
    ixx, iyy, izz = m.body_inertia[b]
    ET.SubElement(
        inertial, "inertia", ixx=f"{ixx:.9g}", iyy=f"{iyy:.9g}", izz=f"{izz:.9g}", ixy="0", ixz="0", iyz="0"
    )


def _fixed(robot: ET.Element, name: str, parent: str, pos, rpy) -> None:
    ET.SubElement(robot, "link", name=name)
    joint = ET.SubElement(robot, "joint", name=name.removesuffix("_link") + "_joint", type="fixed")
    ET.SubElement(joint, "origin", xyz=_fmt(pos), rpy=_fmt(rpy))
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=name)


def _beam_rpy(quat: np.ndarray) -> tuple[float, float, float]:
    """rpy of a frame whose x axis is the z axis of the MuJoCo frame ``quat``: R_site · R_y(-90°)."""
    ry = np.array([math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0])
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.asarray(quat, dtype=float), ry)
    return _rpy(q)


def _add_sensor_frames(robot: ET.Element, m: mujoco.MjModel, root_id: int) -> None:
    for i in range(m.nsite):
        name = m.site(i).name
        if m.site_bodyid[i] != root_id:
            continue
        if name.startswith("ir") and name[2:].isdigit():
            _fixed(robot, f"{name}_link", BASE, m.site_pos[i], _beam_rpy(m.site_quat[i]))
        elif name == "imu":
            _fixed(robot, "imu_link", BASE, m.site_pos[i], _rpy(m.site_quat[i]))
    for name, (pos, pitch) in MOUNTS.items():
        _fixed(robot, name, BASE, pos, (0.0, -math.radians(pitch), 0.0))
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
    if cam < 0 or m.cam_bodyid[cam] != root_id:
        raise ValueError(f"the model has no camera {CAMERA!r} on its base to export as camera_link")
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, m.cam_quat[cam])
    r = r.reshape(3, 3)
    # a MuJoCo camera looks along -z with y up; camera_link is x ahead, y left, z up (REP 103)
    link = np.column_stack([-r[:, 2], -r[:, 0], r[:, 1]])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, link.ravel())
    _fixed(robot, "camera_link", BASE, m.cam_pos[cam], _rpy(q))
    _fixed(robot, "camera_optical_frame", "camera_link", (0.0, 0.0, 0.0), (-math.pi / 2, 0.0, -math.pi / 2))


def export_urdf(model: mujoco.MjModel | None = None, root: str = "base") -> str:
    """URDF text of the robot rooted at body ``root`` of ``model`` (default: the twin's scene), in ROS
    conventions: ``base_footprint`` → ``base_link`` (the body ``root``) → wheels, rollers, sensor frames."""
    m = model if model is not None else load_spec(SCENE_XML).compile()
    robot = ET.Element("robot", name="robotino4")
    root_id = m.body(root).id

    def urdf_name(b: int) -> str:
        return BASE if b == root_id else m.body(b).name

    ET.SubElement(robot, "link", name=ROOT)
    joint = ET.SubElement(robot, "joint", name="base_footprint_joint", type="fixed")
    # the base's height above the floor when the robot stands on it (the MJCF places it there)
    ET.SubElement(joint, "origin", xyz=_fmt((0.0, 0.0, float(m.body_pos[root_id][2]))), rpy="0 0 0")
    ET.SubElement(joint, "parent", link=ROOT)
    ET.SubElement(joint, "child", link=BASE)
    for b in range(m.nbody):
        if b != root_id and m.body_rootid[b] != root_id:
            continue
        link = ET.SubElement(robot, "link", name=urdf_name(b))
        _add_inertial(link, m, b)
        geoms = range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b])
        for g in geoms:
            _add_geom(link, m, g)
        if not any(m.geom_group[g] == VISUAL_GROUP for g in geoms):
            for g in geoms:  # no visual of its own (the rollers): show what it collides with
                _add_geom(link, m, g, "visual")
        if b == root_id:
            continue
        parent = urdf_name(m.body_parentid[b])
        if m.body_jntnum[b] == 0:
            joint = ET.SubElement(robot, "joint", name=f"{m.body(b).name}_fixed", type="fixed")
        else:
            j = m.body_jntadr[b]
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"joint {m.joint(j).name!r}: only hinges below the root export to URDF")
            joint = ET.SubElement(robot, "joint", name=m.joint(j).name, type="continuous")
            ET.SubElement(joint, "axis", xyz=_fmt(m.jnt_axis[j]))
            if m.dof_damping[m.jnt_dofadr[j]] > 0:
                ET.SubElement(joint, "dynamics", damping=f"{m.dof_damping[m.jnt_dofadr[j]]:.9g}")
        _origin(joint, m.body_pos[b], m.body_quat[b])
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=m.body(b).name)
    _add_sensor_frames(robot, m, root_id)
    ET.indent(robot)
    return (
        '<?xml version="1.0"?>\n<!-- generated by twin.robot.urdf from twin/assets/robotino4.xml -->\n'
        + ET.tostring(robot, encoding="unicode")
    )
