"""Worlds as data: parsing and its one-line errors, geometry, clutter, and the world in the MuJoCo scene."""

import math

import mujoco
import numpy as np
import pytest
import shapely
from shapely.geometry import Point

from twin.errors import ConfigError
from twin.params import ROBOTINO4 as P
from twin.robot import sim
from twin.worlds import Box, Cylinder, MovingObstacle, load_world, world_from_dict, world_to_dict
from twin.worlds.clutter import clutter_world
from twin.worlds.scene import WorldDriver, add_world_to_spec, robot_contacts


def _base(**extra):
    d = {"bounds": [0, 0, 4, 4], "start": [0.5, 0.5, 0.0], "goal": [3.5, 3.5]}
    d.update(extra)
    return {"world": d}


def test_lab_is_the_papers_room():
    w = load_world("lab")
    assert (w.bounds[2] - w.bounds[0]) * (w.bounds[3] - w.bounds[1]) == pytest.approx(16.0)  # 16 m²
    corners = [(0, 0), (4, 0), (0, 4), (4, 4)]
    assert min(math.dist((w.start.x, w.start.y), c) for c in corners) < 0.6  # starts at a corner
    station = w.obstacles[0].footprint()
    assert Point(w.goal.x, w.goal.y).distance(station) == pytest.approx(0.35, abs=1e-6)  # goal at the station
    # the walls' inner faces are the room's edges: the start's clearance is its distance to the corner walls
    assert w.clearance((w.start.x, w.start.y)) == pytest.approx(0.4, abs=1e-9)


def test_box_world_is_the_papers_workspace():
    w = load_world("box")
    assert w.bounds == (0.0, 0.0, 5.0, 2.0)
    assert (w.start.x, w.start.y, w.start.theta) == (2.4, 1.0, 0.6747)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"obstacles": [{"shape": "box", "center": [2, 2], "half_size": [0.1, 0.1]},
                        {"shape": "cylinder", "center": [1, 3], "radius": 0.1},
                        {"shape": "cylinder", "center": [3, 1], "radius": -0.1}]},
         "world.obstacles[2].radius [m] must be > 0, got -0.1"),
        ({"obstacles": [{"shape": "sphere", "center": [2, 2], "radius": 0.1}]},
         "world.obstacles[0].shape must be one of box, cylinder; got 'sphere'"),
        ({"obstacles": [{"shape": "box", "center": [0.6, 0.5], "half_size": [0.1, 0.1]}]}, "world.start"),
        ({"obstacles": [{"shape": "cylinder", "center": [3.5, 3.5], "radius": 0.3}]}, "world.goal"),
        ({"walls": [{"start": [1, 1], "end": [1, 1]}]}, "world.walls[0].end must differ"),
        ({"moving": [{"shape": "box", "half_size": [0.1, 0.1], "path": [[1, 1]], "speed": 0.3}]},
         "world.moving[0].path must be at least two"),
        ({"moving": [{"shape": "box", "half_size": [0.1, 0.1], "path": [[1, 1], [2, 2]], "speed": 0}]},
         "world.moving[0].speed [m/s] must be > 0"),
        ({"robots": [{"trajectory": "spiral"}]}, "world.robots[0]: trajectory must be one of"),
        ({"colour": "red"}, "unknown key(s) colour"),
        ({"bounds": [0, 0, -1, 4]}, "world.bounds"),
        ({"start": [9.0, 0.5]}, "world.start = (9.0, 0.5) m is outside bounds"),
    ],
)
def test_bad_worlds_give_one_line_errors(extra, message):
    with pytest.raises(ConfigError) as e:
        world_from_dict(_base(**extra))
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_start_overlap_names_the_obstacle_and_the_clearance():
    d = _base(obstacles=[{"shape": "box", "center": [0.8, 0.5], "half_size": [0.1, 0.1]}])
    with pytest.raises(ConfigError, match=r"world.start .* overlaps world.obstacles\[0\] \(box\).* 0.2000 m"):
        world_from_dict(d)


def test_toml_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_world(bad)
    with pytest.raises(ConfigError, match="not a built-in"):
        load_world(tmp_path / "missing.toml")


def test_moving_obstacle_travels_at_its_speed():
    m = MovingObstacle(Box((0, 0), (0.1, 0.1)), ((1.0, 1.0), (3.0, 1.0), (3.0, 2.0)), speed=0.5)
    assert m.position(2.0) == pytest.approx([2.0, 1.0])  # 1 m in 2 s
    assert m.position(5.0) == pytest.approx([3.0, 1.5])  # round the corner
    assert m.position(100.0) == pytest.approx([3.0, 2.0])  # holds the end without loop
    loop = MovingObstacle(Cylinder((0, 0), 0.1), ((0.0, 0.0), (1.0, 0.0)), speed=0.25, loop=True)
    assert loop.position(4.0) == pytest.approx([1.0, 0.0])
    assert loop.position(8.0) == pytest.approx([0.0, 0.0])  # back at the start after 2 m
    assert loop.position(9.0) == pytest.approx([0.25, 0.0])


def test_clutter_is_seeded_and_keeps_start_and_goal_free():
    a, b, c = clutter_world(3), load_world("clutter:3"), load_world("clutter", seed=4)
    assert a == b and a != c
    with pytest.raises(ConfigError, match="clutter seed must be an integer"):
        load_world("clutter:x")
    for w in (a, c):
        for p in (w.start, w.goal):
            assert w.clearance((p.x, p.y)) >= P.body_radius + 0.15 - 1e-9


def test_clutter_reports_when_no_free_path_exists():
    with pytest.raises(ConfigError, match="no world with a path"):
        clutter_world(0, count=80, attempts=2)


# ------------------------------------------------------------------ in the MuJoCo scene


def _scene(world):
    spec = sim.load_spec()
    names = add_world_to_spec(spec, world)
    model = spec.compile()
    return model, mujoco.MjData(model), names


def _place(model, data, x, y, theta=0.0):
    data.qpos[:7] = [x, y, P.wheel_radius, math.cos(theta / 2), 0, 0, math.sin(theta / 2)]
    mujoco.mj_forward(model, data)


def _world_contacts(model, data, names):
    return robot_contacts(model, data, names)


def test_world_geoms_collide_with_the_robot_and_rays_see_them():
    w = load_world("lab")
    model, data, names = _scene(w)
    assert len(names.walls) == 4 and len(names.obstacles) == 4
    _place(model, data, w.start.x, w.start.y)
    assert _world_contacts(model, data, names) == []  # the start is free
    _place(model, data, P.body_radius - 0.02, 2.0)  # chassis 2 cm into the west wall
    hit = _world_contacts(model, data, names)
    assert hit and {n for n, _ in hit} == {"world_wall3"} and all(d < 0 for _, d in hit)
    # a ray from the floor plan up against the table's south face (y = 1.5) at 0.3 m height
    geomid = np.zeros(1, dtype=np.int32)
    d = mujoco.mj_ray(model, data, np.array([2.0, 0.5, 0.3]), np.array([0.0, 1.0, 0.0]), None, 1, -1, geomid)
    assert d == pytest.approx(1.0, abs=1e-9)
    assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geomid[0])) == "world_obstacle1"


def test_moving_obstacles_and_robots_follow_their_paths():
    w = world_from_dict(_base(
        moving=[{"shape": "cylinder", "radius": 0.1, "path": [[1, 2], [3, 2]], "speed": 0.3}],
        robots=[{"trajectory": "circle", "options": {"center": [2.0, 2.0], "radius": 1.0, "period": 40.0}}],
    ))
    model, data, names = _scene(w)
    driver = WorldDriver(model, w, names)
    for t in (0.0, 2.0, 5.0):
        driver.update(data, t)
        mujoco.mj_forward(model, data)
        g = model.geom(names.moving[0]).id
        assert data.geom_xpos[g][:2] == pytest.approx([1 + 0.3 * t, 2.0])
        r = model.geom(names.robots[0]).id
        a = 2 * math.pi * t / 40.0
        assert data.geom_xpos[r][:2] == pytest.approx([2 + math.cos(a), 2 + math.sin(a)], abs=1e-9)
    assert driver.poses(2.0)[0] == pytest.approx([1.6, 2.0])
    # the moving cylinder runs into a robot parked on its path: a contact with the robot's body
    _place(model, data, 2.5, 2.0)
    driver.update(data, 0.0)
    mujoco.mj_forward(model, data)
    assert robot_contacts(model, data, names) == []
    driver.update(data, (2.5 - P.body_radius - 1.0 - 0.1) / 0.3 + 0.1)  # 3 cm into the chassis
    mujoco.mj_forward(model, data)
    assert "world_moving0" in {n for n, _ in robot_contacts(model, data, names)}


def test_world_round_trips_through_a_dict():
    for w in (load_world("lab"), clutter_world(2), world_from_dict(_base(
            moving=[{"shape": "box", "half_size": [0.1, 0.2], "path": [[1, 1], [2, 2]], "speed": 0.3}],
            robots=[{"trajectory": "line", "options": {"start": [1, 3], "end": [3, 3]}}]))):
        assert world_from_dict(world_to_dict(w)) == w


def test_footprints_match_the_scene_geoms():
    # the shapely footprint a planner uses and the MuJoCo geom agree: rays from outside land on the polygon
    w = world_from_dict(_base(obstacles=[{"shape": "box", "center": [2, 2], "half_size": [0.3, 0.1],
                                          "yaw": 0.7}]))
    model, data, _ = _scene(w)
    mujoco.mj_forward(model, data)
    fp = w.obstacles[0].footprint()
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(0, 2 * math.pi)
        o = np.array([2 + 1.5 * math.cos(a), 2 + 1.5 * math.sin(a), 0.2])
        v = np.array([2.0, 2.0, 0.2]) - o
        v /= np.linalg.norm(v)
        d = mujoco.mj_ray(model, data, o, v, None, 1, -1, np.zeros(1, dtype=np.int32))
        hit = o[:2] + d * v[:2]
        assert shapely.distance(Point(hit), fp.exterior) < 1e-9


def test_box_world_markers_stand_beyond_the_ir_reach():
    # one board with one marker on each side, facing in, outside the box by more than what the IR sensors
    # of a robot whose centre is in the box can reach (chassis radius + the sensor's 0.41-m cut-off), so
    # the paper's run in the box sees them only through its camera
    from shapely.ops import nearest_points

    from twin.robot.sensors import IR

    w = load_world("box")
    reach = P.body_radius + IR.out_of_range
    inside = shapely.box(*w.bounds)
    assert len(w.obstacles) == 4 and len(w.markers) == 4
    for ob in w.obstacles:
        assert ob.footprint().distance(inside) > reach
    for m in w.markers:
        at = Point(m.position[:2])
        near = nearest_points(inside, at)[0]
        d = np.array([near.x - at.x, near.y - at.y])
        assert np.dot(d / np.linalg.norm(d), [math.cos(m.yaw), math.sin(m.yaw)]) > 0.999  # faces in
        assert min(ob.footprint().distance(at) for ob in w.obstacles) < 1e-9  # on a board's face
