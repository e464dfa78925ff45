"""Range sensors on a compiled MuJoCo scene: IR beam width, response, out-of-range value; laser geometry.

Geometry used: the robot's base frame is 0.0625 m above the floor; IR sensor 1 sits on the chassis wall at
(0.2265, 0) in the base frame looking along +x; the laser is at (0.10, 0) in the base frame, 0.31 m up.
"""

import json
import math

import mujoco
import numpy as np
import pytest

from twin.params import ROBOTINO4 as P
from twin.robot import sim
from twin.robot.sensors import IR, URG04LX, ir_distances, ir_rays, laser_scan, scan0_json
from twin.worlds import world_from_dict
from twin.worlds.scene import add_world_to_spec

X0, Y0 = 1.0, 2.0  # robot pose in the tests, heading 0


def _scene(obstacles=(), walls=()):
    w = world_from_dict({"world": {"bounds": [-5, -5, 5, 5], "start": [X0, Y0, 0.0],
                                   "obstacles": list(obstacles), "walls": list(walls)}})
    spec = sim.load_spec()
    add_world_to_spec(spec, w)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = [X0, Y0, P.wheel_radius, 1, 0, 0, 0]
    mujoco.mj_forward(model, data)
    return model, data


def _pole(distance, lateral):
    """A 2 cm pole whose near surface is ``distance`` ahead of IR sensor 1, centre ``lateral`` to its left."""
    centre = [X0 + P.body_radius + distance + 0.01, Y0 + lateral]
    return {"shape": "cylinder", "center": centre, "radius": 0.01}


def test_a_thin_pole_off_the_beam_axis_is_seen():
    # 10 cm ahead, 1.5 cm to the side: the single axis ray (the old model, MuJoCo's rangefinder) misses it
    model, data = _scene([_pole(0.10, 0.015)])
    sid = model.site("ir1").id
    axis = mujoco.mj_ray(model, data, data.site_xpos[sid], data.site_xmat[sid].reshape(3, 3)[:, 2], None, 1,
                         model.body("base").id, np.zeros(1, dtype=np.int32))
    assert axis == -1.0
    reading = ir_distances(model, data)[0]
    assert 0.095 < reading < 0.115  # within a few mm of the pole's distance along the hitting rays
    rng = np.random.default_rng(0)
    noisy = [ir_distances(model, data, rng)[0] for _ in range(50)]
    assert max(noisy) < 0.35  # the clients' obstacle threshold


@pytest.mark.parametrize("distance", [0.05, 0.10, 0.20, 0.29])
def test_a_2cm_pole_anywhere_in_the_beam_is_seen(distance):
    # the rays are <= 1.05 cm apart at 30 cm, so a 2 cm pole cannot slip between two of them
    edge = distance * math.tan(IR.half_angle)
    for lateral in np.linspace(-edge, edge, 9):
        model, data = _scene([_pole(distance, float(lateral))])
        assert ir_distances(model, data)[0] < 0.35


def test_out_of_range_reads_the_documented_value():
    model, data = _scene()
    assert ir_distances(model, data) == pytest.approx(np.full(9, 0.41))  # not 0.30: nothing seen
    rng = np.random.default_rng(1)
    noisy = np.array([ir_distances(model, data, rng) for _ in range(100)])
    assert noisy.max() <= 0.41 and noisy.min() > 0.35  # idle noise never looks like an obstacle


def test_wall_distance_and_noise_follow_the_response_curve():
    d = 0.20  # wall face 20 cm ahead of IR sensor 1, perpendicular to its axis
    x = X0 + P.body_radius + d
    model, data = _scene(walls=[{"start": [x + 0.025, Y0 - 1], "end": [x + 0.025, Y0 + 1]}])
    rays = ir_rays(model, data)[0]
    assert rays == pytest.approx(d / np.cos(IR.ray_angles()), abs=1e-9)  # plain geometry of the fan
    assert ir_distances(model, data)[0] == pytest.approx(d, abs=0.002)  # centroid of a ±6° fan: < 2 mm long
    rng = np.random.default_rng(2)
    noisy = np.array([ir_distances(model, data, rng)[0] for _ in range(400)])
    slope = IR.a * IR.b * d ** (-IR.b - 1)  # |dV/dd| [V/m]
    assert noisy.std() == pytest.approx(IR.voltage_noise / slope, rel=0.15)  # σ_d = σ_V / |dV/dd|


def test_laser_ranges_match_a_wall_within_the_stated_noise():
    x_wall = 3.5  # wall face at x = 3.5 m; the scanner is at x = X0 + 0.10
    model, data = _scene(walls=[{"start": [x_wall + 0.025, -20], "end": [x_wall + 0.025, 20]}])
    exact = laser_scan(model, data)
    assert len(exact.ranges) == 683
    assert math.degrees(exact.angles[-1] - exact.angles[0]) == pytest.approx(240.0, abs=0.5)
    gap = x_wall - (X0 + URG04LX.mount[0])
    expected = gap / np.cos(exact.angles)
    sees = (np.cos(exact.angles) > 0) & (expected <= URG04LX.range_max)
    assert exact.ranges[sees] == pytest.approx(expected[sees], abs=1e-9)
    assert np.all(np.isposinf(exact.ranges[~sees]))  # no return within 4 m
    noisy = laser_scan(model, data, np.random.default_rng(3))
    inner = sees & (expected < 0.95 * URG04LX.range_max)  # noise may carry a 4 m return past range_max
    sigma = np.where(expected <= 1.0, URG04LX.sigma_near, URG04LX.sigma_rel * expected)[inner]
    z = (noisy.ranges[inner] - expected[inner]) / sigma
    assert np.all(np.abs(z) < 5.0)
    assert z.std() == pytest.approx(1.0, abs=0.15)
    pts = exact.points()
    assert pts[:, 0] == pytest.approx(np.full(len(pts), x_wall), abs=1e-9)  # returns lie on the wall


def test_scan0_json_is_the_rest_format():
    model, data = _scene(walls=[{"start": [3.525, -5], "end": [3.525, 5]}])
    scan = laser_scan(model, data)
    obj = scan0_json(scan, seq=7)
    text = json.dumps(obj, allow_nan=False)  # valid JSON: no infinities
    back = json.loads(text)
    assert set(back) == {"seq", "stamp", "angle_min", "angle_max", "angle_increment", "time_increment",
                         "scan_time", "range_min", "range_max", "ranges", "intensities"}
    assert back["seq"] == 7 and len(back["ranges"]) == 683
    assert back["angle_min"] == pytest.approx(-back["angle_max"])
    r = np.array(back["ranges"])
    assert np.all((r == 0.0) == ~np.isfinite(scan.ranges))  # no return: 0.0, below range_min
    assert np.all(r[r > 0] >= back["range_min"])
