"""Fiducial markers: OpenCV's images in the scene, the camera's pinhole, detection and static pose fixes.

Renders in this process through Mesa's EGL (MUJOCO_GL=egl, tests/conftest.py), at the camera's resolution
(`RobotParams.camera_resolution`). Tolerances: the issue's (corners 2 px; fixes 2 cm and 2°).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.estimation.markers import CameraModel, MarkerLocalizer, detect, make_detector, marker_image
from twin.params import ROBOTINO4 as P
from twin.robot.camera import CameraRenderer
from twin.robot.sim import Twin
from twin.worlds import world_from_dict

MARKER_HEIGHT = 0.35
"""Centre height of the test marker [m]: its lower edge clear of the robot's own top plate, which hides
what is more than 11° below the optical axis (a 0.2 m marker at 0.3 m height loses its bottom row at
0.5 m)."""


def _wall_world(markers):
    return world_from_dict({"world": {
        "bounds": [-9.0, -9.0, 9.0, 9.0], "start": [-3.0, 0.0, 0.0],
        "walls": [{"start": [0.025, -4.0], "end": [0.025, 4.0], "height": 1.0}],
        "markers": markers}})  # fmt: skip


@pytest.fixture(scope="module")
def scene():
    world = _wall_world(
        [
            {"id": 3, "position": [0.0, 0.0, MARKER_HEIGHT], "yaw": math.pi, "size": 0.2},
            {"id": 4, "position": [0.0, 1.2, MARKER_HEIGHT], "yaw": math.pi, "size": 0.2},
                         {"id": 5, "position": [0.0, 0.6, MARKER_HEIGHT], "yaw": math.pi, "size": 0.2},
        ]
    )
    twin = Twin(world=world)
    cam = CameraRenderer(twin.model, P.camera_resolution, plain=True)
    # the static fixes rest on marker 3 alone
    yield world, twin, cam, CameraModel.of(), MarkerLocalizer(world.markers[:1], CameraModel.of())
    cam.close()


def _facing(distance, angle_deg, target=(0.0, 0.0)):
    """Robot pose whose camera is ``distance`` [m] from ``target`` on the wall's side, seen ``angle_deg``
    off the marker's normal, and looks at it."""
    a = math.radians(angle_deg)
    cx, cy = target[0] - distance * math.cos(a), target[1] - distance * math.sin(a)
    ahead = P.camera_position[0]
    return np.array([cx - ahead * math.cos(a), cy - ahead * math.sin(a), a])


def _truth(twin):
    p = twin.pose()
    return np.array([p.x, p.y, p.theta])


def test_marker_images_are_opencvs():
    # the texture is OpenCV's own marker: its detector reads each id back from the sheet, margin included
    det = make_detector()
    for i in (0, 7, 49):
        img = np.pad(marker_image(i), 20, constant_values=128)
        found = detect(det, img)
        assert [d.id for d in found] == [i]


@pytest.mark.parametrize("pose", [(-2.0, 0.0, 0.0), (-1.5, 0.5, -0.2), (-1.2, -1.0, math.pi / 4)])
def test_corners_where_the_pinhole_puts_them(scene, pose):
    world, twin, cam, model, loc = scene
    twin.reset(tuple(pose))
    found = loc.detect(cam.frame(twin.data.qpos))
    assert found, "no marker detected"
    corners = {m.id: m.corners() for m in world.markers}
    for d in found:
        err = np.linalg.norm(d.corners - model.project(_truth(twin), corners[d.id]), axis=1)
        assert err.max() <= 2.0, (d.id, err)


@pytest.mark.parametrize("angle", [0, 45])
@pytest.mark.parametrize("distance", [0.5, 1.0, 1.5, 2.0, 2.5])
def test_static_fix(scene, distance, angle):
    _, twin, cam, _, loc = scene
    twin.reset(tuple(_facing(distance, angle)))
    truth = _truth(twin)
    fix = loc.fix(cam.frame(twin.data.qpos))
    if angle == 0 and distance > 2.0:
        # one marker straight on: a sideways step and a turn move its image alike (1° ≈ 4.4 cm at 2.5 m)
        # and the perspective that tells them apart is 0.03 px: the fix is absent or says so
        if fix is not None:
            e = fix.pose - truth
            assert e @ np.linalg.solve(fix.covariance, e) < 16.27  # χ²(3) 99.9 %
            assert abs(e[0]) < 0.02  # the distance along the line of sight stays exact
        return
    assert fix is not None and fix.ids[0] == 3
    e = fix.pose - truth
    assert math.hypot(e[0], e[1]) <= 0.02 and abs(math.degrees(e[2])) <= 2.0, e


@pytest.mark.parametrize("distance", [6.5, 8.0, 12.0])
def test_no_fix_beyond_range(scene, distance):
    # 6.5 m: detected, but its 18 px side is below MarkerParams.min_side; 12 m: not even detected
    _, twin, cam, _, loc = scene
    twin.reset(tuple(_facing(distance, 0)))
    assert loc.fix(cam.frame(twin.data.qpos)) is None


def test_misplaced_marker_dropped(scene):
    # three markers in view, one 30 cm off on the map: it disagrees with the other two, is rejected, and
    # the fix is the one the two right ones give; with the true map all three agree and are used
    world, twin, cam, model, _ = scene
    from dataclasses import replace

    m3, m4, m5 = world.markers
    wrong = [m3, replace(m4, position=(0.0, 1.5, MARKER_HEIGHT)), m5]
    twin.reset(tuple(_facing(1.6, 0, (0.0, 0.6))))
    img = cam.frame(twin.data.qpos)
    fix = MarkerLocalizer(wrong, model).fix(img)
    right = MarkerLocalizer([m3, m5], model).fix(img)
    every = MarkerLocalizer(world.markers, model).fix(img)
    assert fix is not None and sorted(fix.ids) == [3, 5] and 4 in fix.rejected
    np.testing.assert_allclose(fix.pose, right.pose, atol=1e-6)
    assert every is not None and sorted(every.ids) == [3, 4, 5] and every.residual < 0.5
    for f in (fix, every):
        e = f.pose - _truth(twin)
        assert math.hypot(e[0], e[1]) <= 0.02 and abs(math.degrees(e[2])) <= 2.0


def test_marker_table_errors():
    with pytest.raises(ConfigError, match=r"world.markers\[0\].id must be an integer marker id in \[0, 49\]"):
        _wall_world([{"id": 50, "position": [0.0, 0.0, 0.3], "yaw": 0.0}])
    with pytest.raises(ConfigError, match="used more than once"):
        _wall_world(
            [
                {"id": 1, "position": [0.0, 0.0, 0.3], "yaw": 0.0},
                {"id": 1, "position": [0.0, 1.0, 0.3], "yaw": 0.0},
            ]
        )
    with pytest.raises(ConfigError, match="below the floor"):
        _wall_world([{"id": 1, "position": [0.0, 0.0, 0.05], "yaw": 0.0}])
