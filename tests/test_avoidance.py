"""Avoidance logic without physics: stop distances on a rate-limited point robot fed by the IR model,
half-planes that separate the robot's disc from every obstacle, and replanning around sensed obstacles."""

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Point

from twin.avoidance import (
    Replanner,
    StopAndResume,
    StopConfig,
    free_distance,
    ir_points_local,
    obstacle_half_planes,
    to_world,
)
from twin.params import ROBOTINO4 as P
from twin.planning.planner import plan
from twin.robot.sensors import IR
from twin.worlds import Box, Cylinder, load_world

R = P.body_radius
ANGLES = np.deg2rad(P.distance_sensor_angles_deg)


# ------------------------------------------------------------------------------- stop and resume


def test_free_distance_matches_a_swept_disc():
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = rng.uniform(-1.0, 1.0, size=(1, 2))
        a = rng.uniform(-math.pi, math.pi)
        d = np.array([math.cos(a), math.sin(a)])
        if np.hypot(*p[0]) < R:
            continue  # already touching
        free = free_distance(p, d, R)
        s = np.arange(0.0, 3.0, 1e-4)  # brute force: slide the disc until it touches
        touch = np.hypot(*(p[0] - s[:, None] * d).T) < R
        expected = s[np.argmax(touch)] if touch.any() else math.inf
        assert free == pytest.approx(expected, abs=2e-4)


def _ir_readings(gap_along, direction, rng):
    """IR readings for a wall across unit ``direction`` (local), the body ``gap_along`` from it."""
    cos = np.cos(ANGLES) * direction[0] + np.sin(ANGLES) * direction[1]  # sensor axis · wall normal
    d = np.where(cos > 1e-6, (gap_along + R - R * cos) / np.maximum(cos, 1e-6), np.inf)
    v = IR.voltage(np.minimum(d, IR.out_of_range)) + rng.normal(0.0, IR.voltage_noise, 9)
    return IR.distance(v)


def _drive(direction, v_cmd, gap0=1.0, remove_at=None, t_end=None, dt=0.005):
    """A point robot whose speed follows the command at <= the configured deceleration; decisions at 20 Hz."""
    cfg = StopConfig()
    stop = StopAndResume(cfg)
    rng = np.random.default_rng(1)
    gap, v, cmd = gap0, 0.0, 0.0
    gaps, speeds, times = [], [], []
    twist = np.array([v_cmd * direction[0], v_cmd * direction[1], 0.2])
    n_dec = round(0.05 / dt)  # decisions at 20 Hz
    t_end = t_end or gap0 / v_cmd + 3.0
    for i in range(round(t_end / dt)):
        t = i * dt
        wall = remove_at is None or t < remove_at
        if i % n_dec == 0:
            readings = _ir_readings(gap, direction, rng) if wall else np.full(9, 0.41)
            dec = stop(t, twist, ir_points_local(readings), measured_twist=v * np.asarray(direction))
            assert dec.twist[2] == 0.2  # the turn rate passes unchanged
            cmd = math.hypot(*dec.twist[:2])
        v += float(np.clip(cmd - v, -cfg.deceleration * dt, cfg.deceleration * dt))
        gap -= v * dt if wall else 0.0
        gaps.append(gap)
        speeds.append(v)
        times.append(t)
    return np.array(times), np.array(gaps), np.array(speeds), stop


@pytest.mark.parametrize("v_cmd", [0.1, 0.3, 0.5])
@pytest.mark.parametrize("heading_deg", [0.0, 90.0, 200.0])
def test_stops_before_contact_within_5_cm(v_cmd, heading_deg):
    a = math.radians(heading_deg)
    _, gaps, speeds, stop = _drive((math.cos(a), math.sin(a)), v_cmd)
    assert gaps.min() > 0.0  # no contact
    assert gaps[-1] <= 0.05  # stopped within 5 cm (few mm to 2 cm beyond the 2 cm standoff)
    assert speeds[-1] == 0.0 and stop.stopped and stop.stops == 1


def test_resumes_within_a_second_after_the_obstacle_leaves():
    t, gaps, speeds, stop = _drive((1.0, 0.0), 0.3, remove_at=5.0)
    assert 0.0 < gaps[t < 5.0].min() <= 0.05
    assert speeds[(t > 4.0) & (t < 5.0)].max() == 0.0  # standing still in front of it
    moving = t[(t > 5.0) & (speeds > 0.15)]
    assert moving.size and moving[0] - 5.0 < 1.0
    assert not stop.stopped


def test_no_stop_for_an_obstacle_beside_the_path():
    stop = StopAndResume()
    beside = np.array([[0.0, R + 0.03], [0.3, R + 0.03], [-0.3, R + 0.03]])  # a wall 3 cm off the side
    dec = stop(0.0, np.array([0.4, 0.0, 0.0]), beside)
    assert dec.scale == 1.0 and not dec.stopped and math.isinf(dec.free_distance)


def test_non_finite_command_fails_safe():
    dec = StopAndResume()(0.0, np.array([np.nan, 0.0, 0.0]), np.zeros((0, 2)))
    assert np.all(dec.twist == 0.0) and dec.stopped


# ------------------------------------------------------------------------------------ half-planes


def _random_obstacles(rng, n):
    out = []
    for _ in range(n):
        c = tuple(rng.uniform(-2, 2, 2))
        if rng.random() < 0.5:
            out.append(Box(c, tuple(rng.uniform(0.05, 0.5, 2)), float(rng.uniform(-3, 3))).footprint())
        else:
            out.append(Cylinder(c, float(rng.uniform(0.02, 0.4))).footprint())
    return out


def test_half_planes_separate_the_disc_from_every_obstacle():
    rng = np.random.default_rng(2)
    r = R + 0.05
    for _ in range(20):
        obstacles = _random_obstacles(rng, 5)
        hits = rng.uniform(-2, 2, size=(3, 2))
        predicted = rng.uniform(-2.5, 2.5, size=(6, 2))
        hp = obstacle_half_planes(predicted, obstacles, hits, slots=8, margin=0.05, reach=10.0)
        geoms = [*obstacles, *shapely.points(hits)]
        samples = rng.uniform(-4, 4, size=(3000, 2))
        for k in range(len(predicted)):
            assert np.all(np.diff(hp.distance[k][hp.active[k]]) >= 0)  # the nearest obstacles first
            for j in np.flatnonzero(hp.active[k]):
                n, d = hp.normals[k, j], hp.offsets[k, j]
                assert np.linalg.norm(n) == pytest.approx(1.0)
                ok = samples @ n <= d
                g = geoms[hp.source[k, j]]
                dist = shapely.distance(g, shapely.points(samples[ok]))
                assert dist.min() >= r - 1e-9  # every feasible disc of radius r clears it
                assert (n @ predicted[k] - d) == pytest.approx(r - hp.distance[k, j], abs=1e-9)
                if hp.distance[k, j] >= 0:
                    assert hp.distance[k, j] == pytest.approx(Point(predicted[k]).distance(g), abs=1e-9)


def test_half_planes_push_out_of_an_obstacle_and_keep_their_shape():
    square = Box((0.0, 0.0), (0.5, 0.5)).footprint()
    p = np.array([[0.3, 0.1], [5.0, 5.0]])
    hp = obstacle_half_planes(p, [square], slots=3, reach=2.0)
    assert hp.normals.shape == (2, 3, 2) and hp.offsets.shape == (2, 3)
    assert hp.active[0].tolist() == [True, False, False]
    assert hp.residual(p)[0, 0] == pytest.approx(0.2 + R + 0.05)  # violated: nearest face x = 0.5 is 0.2 away
    assert hp.normals[0, 0] == pytest.approx([-1.0, 0.0])  # pushes toward +x, out through the nearest face
    assert not hp.active[1].any()  # out of reach: padding only
    far = np.random.default_rng(3).uniform(-100, 100, size=(1000, 2))
    for k in range(2):
        for j in np.flatnonzero(~hp.active[k]):
            assert np.all(far @ hp.normals[k, j] <= hp.offsets[k, j])  # padding never binds


def test_planned_path_satisfies_the_map_half_planes():
    w = load_world("lab")
    ref = plan(w)
    t = np.arange(0.0, ref.duration, 0.5)
    for t0 in t:
        window = ref.sample(t0 + 0.5 * np.arange(1, 6))[:, :2]  # Hp = 5 at Ts = 0.5 s
        hp = obstacle_half_planes(window, w.footprints(), slots=4, margin=0.02)
        assert np.all(hp.residual(window)[hp.active] <= 1e-9)


# -------------------------------------------------------------------------------------- replanning


def _box_points(center, half, n=40):
    """Points along the outline of a square box, as a scanner would return them."""
    ring = Box(tuple(center), (half, half)).footprint().exterior
    return np.array([ring.interpolate(s, normalized=True).coords[0] for s in np.linspace(0, 1, n, False)])


def test_replans_around_a_newly_sensed_box():
    w = load_world("lab")
    ref = plan(w)
    rp = Replanner(w)
    t = 2.0
    pose = ref.sample(t)[0]
    assert not rp.update(t, pose, ref).blocked  # nothing sensed yet
    ahead = ref.sample(t + 4.0)[0, :2]
    pts = _box_points(ahead, 0.15)
    res = rp.update(t, pose, ref, pts)
    assert res.blocked and res.reference is not None and rp.replans == 1
    new = res.reference
    assert new.sample(t)[0] == pytest.approx(pose)  # starts where the robot is
    end = new.sample(new.duration)[0]
    assert end == pytest.approx([w.goal.x, w.goal.y, w.goal.theta])
    xy = new.sample(np.arange(t, new.duration, 0.02))[:, :2]
    box = Box(tuple(ahead), (0.15, 0.15)).footprint()
    assert shapely.distance(box, shapely.points(xy)).min() >= R  # the body clears the sensed box
    assert not rp.blocked(new, t)


def test_points_on_the_known_map_do_not_trigger_a_replan():
    w = load_world("lab")
    ref = plan(w)
    rp = Replanner(w)
    wall_points = np.column_stack([np.linspace(0.2, 3.8, 50), np.zeros(50)])  # the south wall's face
    assert not rp.update(1.0, ref.sample(1.0)[0], ref, wall_points).blocked
    assert len(rp.sensed()) == 0


def test_fully_blocked_goal_gives_no_reference():
    w = load_world("box")
    ref = plan(w)
    rp = Replanner(w)
    fence = np.column_stack([np.full(60, 3.6), np.linspace(0.0, 2.0, 60)])  # across the whole workspace
    res = rp.update(0.0, ref.sample(0.0)[0], ref, fence)
    assert res.blocked and res.reference is None and "unreachable" in res.reason


def test_sensed_points_are_forgotten():
    w = load_world("box")
    rp = Replanner(w, memory=1.0)
    rp.observe(0.0, np.array([[1.0, 1.0]]))
    rp.observe(0.5, np.zeros((0, 2)))
    assert len(rp.sensed()) == 1
    rp.observe(1.6, np.zeros((0, 2)))
    assert len(rp.sensed()) == 0


def test_ir_points_land_where_the_sensors_look():
    readings = np.full(9, 0.41)
    readings[2] = 0.1  # sensor 3 looks at 80°
    pts = ir_points_local(readings)
    assert pts[0] == pytest.approx([(R + 0.1) * math.cos(ANGLES[2]), (R + 0.1) * math.sin(ANGLES[2])])
    world = to_world(pts, np.array([1.0, 2.0, math.pi / 2]))
    a = ANGLES[2] + math.pi / 2
    assert world[0] == pytest.approx([1.0 + (R + 0.1) * math.cos(a), 2.0 + (R + 0.1) * math.sin(a)])


def test_stop_and_resume_on_the_physical_twin(tmp_path):
    # the twin itself (motors, rollers, contacts) driven at 0.3 m/s toward a box 0.5 m ahead, through the
    # IR model and the stop filter at 20 Hz; the box leaves sideways at t = 5 s (a mocap body)
    from twin.robot import sim
    from twin.worlds import world_from_dict
    from twin.worlds.scene import robot_contacts

    face = 1.0 + R + 0.5
    box = {"shape": "box", "half_size": [0.1, 0.3], "height": 0.4, "speed": 2.0, "start_time": 5.0,
           "path": [[face + 0.1, 1.0], [face + 0.1, 3.5]]}
    w = world_from_dict({"world": {"bounds": [0, 0, 5, 2], "start": [1.0, 1.0, 0.0], "moving": [box]}})
    twin = sim.Twin(control_period=0.05, world=w, sensor_seed=0)  # the world moves inside the twin
    twin.reset((1.0, 1.0, 0.0))
    names = twin.world_names
    stop = StopAndResume()
    gaps, stopped = [], []
    for _ in range(160):
        t = twin.time
        pts = ir_points_local(twin.distances())
        dec = stop(t, np.array([0.3, 0.0, 0.0]), pts, measured_twist=twin.twist())
        twin.step_twist(dec.twist)
        assert robot_contacts(twin.model, twin.data, names) == [] and not twin.bumper()
        gaps.append(face - twin.pose().x - R)
        stopped.append(dec.stopped)
    gaps, stopped = np.array(gaps), np.array(stopped)
    t = 0.05 * np.arange(1, 161)
    before = t < 5.0
    assert 0.0 < gaps[before].min() <= 0.05  # stopped without contact, within 5 cm
    assert stopped[(t > 2.5) & before].all()
    resumed = t[(t > 5.0) & ~stopped]
    assert resumed.size and resumed[0] - 5.0 < 1.0  # going again within 1 s of the box leaving
    assert twin.pose().x > face  # and drove on past where the box stood
    assert twin.contact_onsets == 0


def test_laser_sees_an_unmapped_box_and_the_replan_clears_it():
    # the planner's map is the lab; the scene also has a box on the planned path that the map lacks
    import mujoco

    from twin.robot import sim
    from twin.robot.sensors import laser_scan
    from twin.worlds.scene import add_world_to_spec

    lab = load_world("lab")
    ref = plan(lab)
    t = 1.0
    pose = ref.sample(t)[0]
    ahead = ref.sample(t + 5.0)[0, :2]
    unknown = Box(tuple(ahead), (0.15, 0.15), height=0.5)
    spec = sim.load_spec()
    add_world_to_spec(spec, lab.with_obstacles([unknown]))
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = [pose[0], pose[1], P.wheel_radius, math.cos(pose[2] / 2), 0, 0, math.sin(pose[2] / 2)]
    mujoco.mj_forward(model, data)
    scan = laser_scan(model, data, np.random.default_rng(4))
    rp = Replanner(lab)
    res = rp.update(t, pose, ref, scan.points())
    assert res.blocked and res.reference is not None
    sensed = rp.sensed()
    assert len(sensed) and shapely.distance(unknown.footprint(), shapely.points(sensed)).max() < 0.08
    xy = res.reference.sample(np.arange(t, res.reference.duration, 0.02))[:, :2]
    assert shapely.distance(unknown.footprint(), shapely.points(xy)).min() >= R  # the body clears it
    assert shapely.distance(lab.static_union(), shapely.points(xy)).min() >= R
