"""Every documented route of the Robotino REST API on the served twin (real HTTP on 127.0.0.1): status,
content type and shape as the robot answers, the keys its public clients read, writes that change state,
OPTIONS and HEAD as the robot answers them, and the twin-only controls (reset, pause/step, time factor,
faults)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import requests

from twin.hardware import protocol
from twin.hardware.server import ALLOW, ROUTES, TwinServer

BOOL8 = ("list", 8, bool)


def _shape(value, kind):
    if kind == "empty":
        return value == b""
    if kind[0] == "list":
        _, n, t = kind
        return isinstance(value, list) and len(value) == n and all(isinstance(v, t) for v in value)
    return isinstance(value, dict) and all(k in value for k in kind)


# (route, content type, what the answer must hold): the keys are the ones public clients of the real
# robot read (ROS 2 REST power node, a Python wrapper of the whole API, a battery monitor)
TABLE = [
    ("/data/odometry", "application/json", ("list", 7, (int, float))),
    ("/data/bumper", "application/json", ("value",)),
    ("/data/distancesensorarray", "application/json", ("list", 9, (int, float))),
    ("/data/powermanagement", "application/json",
     ("batteryLow", "batteryLowShutdownCounter", "batteryType", "ext_power", "num_chargers", "voltage")),
    ("/data/festoolcharger", "application/json", ("payload",)),
    ("/data/charger0", "application/json",
     ("bat1temp", "bat2temp", "batteryVoltage", "chargerNumber", "chargingCurrent", "state", "state_number",
      "time", "version")),
    ("/data/charger1", "application/json", ("chargerNumber", "state", "batteryVoltage")),
    ("/data/controllerinfo", "application/json", ("payload",)),
    ("/data/imageversion", "application/json", ("version",)),
    ("/data/services", "application/json", ("list", 1, dict)),
    ("/data/servicestatus/restapid", "application/json", ("list", 2, str)),
    ("/data/digitalinputarray", "application/json", BOOL8),
    ("/data/analoginputarray", "application/json", ("list", 8, float)),
    ("/data/digitaloutputstatus", "application/json", BOOL8),
    ("/data/relaystatus", "application/json", ("list", 2, bool)),
    ("/data/poweroutputcurrent", "application/json", ("current",)),
    ("/data/scan0", "application/json", "empty"),
    ("/sensorimage", "image/png", None),
]  # fmt: skip


@pytest.fixture(scope="module")
def server():
    srv = TwinServer(camera=False).start()
    yield srv
    srv.stop()


def test_every_documented_get_route_answers_in_the_robots_format(server):
    served = {r.replace("{name}", "restapid") for r, (m, _) in ROUTES.items() if "GET" in m}
    assert served - {"/cam0"} == {t[0] for t in TABLE}  # the table covers every GET route but the camera
    for route, ctype, kind in TABLE:
        r = requests.get(server.url + route + "?sid=table", timeout=2.0)
        assert r.status_code == 200, route
        assert r.headers["Content-Type"] == ctype, route
        if ctype == "image/png":
            assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
            continue
        value = r.content if kind == "empty" else r.json()
        assert _shape(value, kind), (route, value)
    # values, not just keys: a charged battery of the documented 24 V class, the client parser takes it
    pm = protocol.parse_power(requests.get(server.url + protocol.POWER, timeout=2.0).json())
    assert 21.0 < pm.voltage < 25.5 and pm.current > 0 and pm.fields["batteryLow"] is False
    info = requests.get(server.url + "/data/controllerinfo", timeout=2.0).json()["payload"]
    assert info["hardware"] == "twin" and isinstance(info["software"], str)
    caps = requests.get(server.url + "/data/festoolcharger", timeout=2.0).json()["payload"]["capacities"]
    assert all(c == -1 or 0 <= c <= 100 for c in caps)


def test_options_and_head_answer_as_the_robot(server):
    for route in ("/data/odometry", "/data/omnidrive", "/data/relay"):
        r = requests.options(server.url + route, timeout=2.0)
        assert r.status_code == 200 and r.headers["Allow"] == ALLOW and r.content == b""
    g = requests.get(server.url + "/data/bumper", timeout=2.0)
    h = requests.head(server.url + "/data/bumper", timeout=2.0)
    assert (
        h.status_code == 200
        and h.content == b""
        and h.headers["Content-Length"] == g.headers["Content-Length"]
    )


def test_writes_change_the_io_state_and_bad_writes_are_refused(server):
    u = server.url
    assert requests.put(u + "/data/digitaloutput", json={"num": 3, "val": True}, timeout=2).status_code == 200
    assert requests.get(u + "/data/digitaloutputstatus", timeout=2).json()[3] is True
    arr = [True, False] * 4
    assert requests.post(u + "/data/digitaloutputarray", json=arr, timeout=2).status_code == 200
    assert requests.get(u + "/data/digitaloutputstatus", timeout=2).json() == arr
    assert requests.put(u + "/data/relay", json={"num": 1, "val": True}, timeout=2).status_code == 200
    assert requests.put(u + "/data/relayarray", json=[True, True], timeout=2).status_code == 200
    assert requests.get(u + "/data/relaystatus", timeout=2).json() == [True, True]
    assert requests.put(u + "/data/poweroutput", json={"value": -50}, timeout=2).status_code == 200
    assert requests.get(u + "/data/poweroutputcurrent", timeout=2).json()["current"] == pytest.approx(0.5)
    inputs = {"digital": [False] * 7 + [True], "analog": [0.0] * 7 + [7.5]}
    assert requests.post(u + "/twin/inputs", json=inputs, timeout=2).status_code == 200
    assert requests.get(u + "/data/digitalinputarray", timeout=2).json()[7] is True
    assert requests.get(u + "/data/analoginputarray", timeout=2).json()[7] == 7.5
    for route, body, words in [
        ("/data/digitaloutput", {"num": 8, "val": True}, "[0, 7]"),
        ("/data/relay", {"num": 0, "val": 1}, "true or false"),
        ("/data/relayarray", [True], "2 booleans"),
        ("/data/poweroutput", {"value": 101}, "[-100, 100]"),
        ("/twin/inputs", {"analog": [11.0] * 8}, "[0, 10] V"),
    ]:
        r = requests.put(u + route, json=body, timeout=2)
        assert r.status_code == 400 and words in r.json()["error"], route
    assert requests.get(u + "/data/relaystatus", timeout=2).json() == [True, True]  # unchanged


def test_odometry_set_makes_the_odometry_read_the_given_pose(server):
    u = server.url
    r = requests.put(u + protocol.ODOMETRY, json=[1.0, -2.0, 0.5], timeout=2)
    assert r.status_code == 200
    odo = protocol.parse_odometry(requests.get(u + protocol.ODOMETRY, timeout=2).json())
    assert (odo.x, odo.y, odo.rot) == pytest.approx((1.0, -2.0, 0.5), abs=1e-6)
    # drive straight ahead 0.5 s: the odometry moves along the set heading 0.5 rad, not the twin's 0
    for _ in range(10):
        requests.post(u + protocol.OMNIDRIVE, json=[0.3, 0.0, 0.0], timeout=2)
        time.sleep(0.05)
    time.sleep(0.4)
    o2 = protocol.parse_odometry(requests.get(u + protocol.ODOMETRY, timeout=2).json())
    d = math.hypot(o2.x - 1.0, o2.y + 2.0)
    assert d > 0.05
    assert math.atan2(o2.y + 2.0, o2.x - 1.0) == pytest.approx(0.5, abs=0.05)


def test_reset_pause_step_and_time_factor():
    with TwinServer(camera=False) as srv:
        u = srv.url
        r = requests.post(u + "/twin/reset", json={"pose": [1.0, 2.0, 0.3]}, timeout=5)
        assert r.status_code == 200 and r.json()["pose"] == pytest.approx([1.0, 2.0, 0.3], abs=1e-6)
        assert requests.post(u + "/twin/pause", json={"paused": True}, timeout=2).status_code == 200
        time.sleep(0.1)
        seq = srv.state().seq
        time.sleep(0.3)
        assert srv.state().seq == seq  # paused: no step in 0.3 s
        # stepped by hand, the watchdog counts simulated time: 0.2 s of motion, then it stops the twin
        requests.post(u + protocol.OMNIDRIVE, json=[0.3, 0.0, 0.0], timeout=2)
        s = requests.post(u + "/twin/step", json={"steps": 50}, timeout=10).json()
        assert s["seq"] == seq + 50 and s["time"] == pytest.approx(srv.state().sim_time)
        moving = [h for h in srv.history() if h.seq > seq]
        assert sum(h.command[0] == pytest.approx(0.3) for h in moving) == 20  # 200 ms / 10 ms
        assert all(h.command[0] == 0.0 for h in moving[20:])
        bad = requests.post(u + "/twin/step", json={"steps": 0}, timeout=2)
        assert bad.status_code == 400 and "[1, 6000]" in bad.json()["error"]
        assert requests.post(u + "/twin/pause", json={"paused": False}, timeout=2).status_code == 200
        assert requests.put(u + "/twin/timefactor", json={"factor": 2.0}, timeout=2).json() == {"factor": 2.0}
        t_sim, t_wall = srv.state().sim_time, time.perf_counter()
        time.sleep(1.0)
        rate = (srv.state().sim_time - t_sim) / (time.perf_counter() - t_wall)
        assert 1.5 < rate < 2.2  # twice real time, give or take a loaded machine
        assert requests.put(u + "/twin/timefactor", json={"factor": 100}, timeout=2).status_code == 400


def test_built_in_faults_and_the_hook():
    calls = []

    def hook(server, body):
        if body["kind"] != "wheel":
            raise ValueError("boom")  # a failing hook must still get an answer
        calls.append(body)
        return {"kind": "wheel", "applied": True}

    with TwinServer(camera=False, fault_hook=hook) as srv:
        u = srv.url
        r = requests.post(u + "/twin/fault", json={"kind": "freeze_odometry", "duration": 0.5}, timeout=5)
        assert r.status_code == 200
        a = requests.get(u + protocol.ODOMETRY, timeout=2).json()
        requests.post(u + protocol.OMNIDRIVE, json=[0.3, 0, 0], timeout=2)
        time.sleep(0.2)
        b = requests.get(u + protocol.ODOMETRY, timeout=2).json()
        assert b[:6] == a[:6] and b[6] > a[6]  # same pose, seq advancing
        assert srv.state().truth[0] > 0.005  # while the twin really moved
        time.sleep(0.5)
        c = requests.get(u + protocol.ODOMETRY, timeout=2).json()
        assert c[:3] != a[:3]  # the fault ended
        assert requests.post(u + "/twin/fault", json={"kind": "wheel", "i": 1}, timeout=5).json()["applied"]
        assert calls == [{"kind": "wheel", "i": 1}]
        r = requests.post(u + "/twin/fault", json={"kind": "other"}, timeout=5)
        assert r.status_code == 500 and "boom" in r.json()["error"]
        r = requests.post(u + "/twin/fault", json={"kind": "freeze_odometry", "duration": -1}, timeout=5)
        assert r.status_code == 400 and "duration" in r.json()["error"]
    with TwinServer(camera=False) as srv:
        r = requests.post(srv.url + "/twin/fault", json={"kind": "wheel"}, timeout=5)
        assert r.status_code == 400 and "freeze_odometry" in r.json()["error"]


def test_scan_provider_is_served_and_a_failing_one_gets_500_while_physics_runs():
    scan = {"seq": 0, "stamp": 0, "angle_min": -1.0, "angle_max": 1.0, "angle_increment": 1.0,
            "time_increment": 0, "scan_time": 0.1, "range_min": 0.05, "range_max": 20.0,
            "ranges": [1.0, 2.0, 3.0], "intensities": [0, 0, 0]}  # fmt: skip
    with TwinServer(camera=False, scan_provider=lambda twin: scan) as srv:
        time.sleep(0.05)
        assert requests.get(srv.url + "/data/scan0", timeout=2).json() == scan

    def broken(twin):
        raise RuntimeError("no world")

    with TwinServer(camera=False, scan_provider=broken) as srv:
        time.sleep(0.1)
        r = requests.get(srv.url + "/data/scan0", timeout=2)
        assert r.status_code == 500 and "no world" in r.json()["error"]
        seq = srv.state().seq
        time.sleep(0.1)
        assert srv.state().seq > seq


def test_camera_switched_off_is_a_clear_503():
    with TwinServer(camera=False) as srv:
        r = requests.get(srv.url + "/cam0", timeout=5)
        assert r.status_code == 503 and "camera" in r.json()["error"]


# ---------------------------------------------------------------------------------------- /cam0 renders
# The served twin renders with MUJOCO_GL=egl (Mesa's EGL on the CPU, headless), in its own process:
# MuJoCo picks its GL backend when it is first imported, and this test process has imported it already.
# The scene: the bare floor plus one orange box 0.5 m high in front of the robot. The image is checked
# against a pinhole camera at the pose and field of view of RobotParams (camera_position, camera_pitch_deg,
# camera_fovy_deg): where the box's silhouette is, where the floor ends (the sky above it is one flat
# colour per row, the floor's checker pattern is not), where the robot's own top plate starts.
BOX = {"center": (3.9, 1.0), "half_size": (0.3, 0.3), "height": 0.5}
EDGE_TOL = 2.0
"""Pixels an edge may sit off the pinhole prediction: rasterisation and JPEG ringing (1 px ≈ 0.18°, 1 cm
at 3 m; a 1 cm error in the camera's height would move the floor's far edge by 0.7 px, 1° of pitch 5 px)."""
EGL_HELP = "install Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (MUJOCO_GL=egl)"


def _camera_model():
    """Camera pose in the robot frame (optical centre [m], axes ahead/left/up), focal length [px], size."""
    from twin.hardware.server import CAMERA_SIZE
    from twin.params import ROBOTINO4 as P

    w, h = CAMERA_SIZE
    f = (h / 2) / math.tan(math.radians(P.camera_fovy_deg) / 2)
    p = math.radians(P.camera_pitch_deg)
    ahead, up = np.array([math.cos(p), 0, math.sin(p)]), np.array([-math.sin(p), 0, math.cos(p)])
    return np.array(P.camera_position), ahead, up, f, w, h


def _project(points, pose):
    """Image (column, row) [px, continuous, (0, 0) the top left corner] of world points [m] seen by the
    camera of a robot at ``pose`` (x, y, theta)."""
    c, ahead, up, f, w, h = _camera_model()
    x, y, th = pose
    rot = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    rel = (np.asarray(points, dtype=float) - (np.array([x, y, 0.0]) + rot @ c)) @ rot  # robot frame
    z = rel @ ahead
    assert np.all(z > 0.05), "a point behind the camera"
    right = np.cross(ahead, up)
    return np.column_stack([w / 2 + f * (rel @ right) / z, h / 2 - f * (rel @ up) / z])


def _box_bbox(pose):
    (cx, cy), (hx, hy), hz = BOX["center"], BOX["half_size"], BOX["height"]
    corners = [(cx + sx * hx, cy + sy * hy, z) for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, hz)]
    uv = _project(corners, pose)
    return uv[:, 0].min(), uv[:, 0].max(), uv[:, 1].min(), uv[:, 1].max()


def _floor_far_edge_row(pose):
    """Row of the far edge (x = max) of the scene's floor plane, straight ahead of a robot heading +x."""
    from twin.robot.sim import load_spec

    m = load_spec().compile()
    x_end = m.geom("floor").pos[0] + m.geom("floor").size[0]
    return _project([(x_end, pose[1], 0.0)], pose)[0, 1]


def _plate_row(pose):
    """Row of the front edge of the robot's own top plate (the dark disc on the chassis), straight ahead."""
    from twin.robot.sim import load_spec

    m = load_spec().compile()
    g = m.geom("top_visual")
    base_z = m.body("base").pos[2]
    rx = g.size[0]
    edge = np.array([pose[0] + rx * math.cos(pose[2]), pose[1] + rx * math.sin(pose[2]),
                     base_z + g.pos[2] + g.size[1]])  # fmt: skip
    return _project([edge], pose)[0, 1]


def _get_image(url):
    from PIL import Image

    r = requests.get(url + "/cam0", timeout=60)
    if r.status_code == 503:
        pytest.fail(f"/cam0 cannot render here ({r.json()['error']}): {EGL_HELP}")
    assert r.status_code == 200, r.text
    assert r.headers["Content-Type"] == "image/jpeg" and r.content[:3] == b"\xff\xd8\xff", r.content[:16]
    import io

    im = Image.open(io.BytesIO(r.content))
    assert im.format == "JPEG"
    return np.asarray(im.convert("RGB")).astype(float)


def _check_scene(img, pose, floor=True):
    """The box, the floor's far edge (``floor``: for a robot heading +x, so the edge is one row) and the
    robot's plate where the pinhole camera at ``pose`` puts them; returns the floor edge's row."""
    from twin.hardware.server import CAMERA_SIZE

    h, w, _ = img.shape
    assert (w, h) == CAMERA_SIZE
    plate = _plate_row(pose)
    u0, u1, v0, v1 = _box_bbox(pose)
    assert 5 < u0 < u1 < w - 5 and 5 < v0 < v1 < plate - 5, (u0, u1, v0, v1, plate)  # all of it in view
    r, b = img[..., 0], img[..., 2]
    orange = (r - b > 60) & (r > 110)  # the box (0.8, 0.4, 0.2); sky, floor and plate are blue or grey
    rows, cols = np.nonzero(orange)
    assert rows.size > 0.8 * (u1 - u0) * (v1 - v0), "no box in the image"
    measured = (cols.min(), cols.max() + 1, rows.min(), rows.max() + 1)
    np.testing.assert_allclose(measured, (u0, u1, v0, v1), atol=EDGE_TOL)
    # below the plate's front edge, in the middle third, the plate: grey, no pattern (shading only)
    below = img[int(plate + EDGE_TOL) :, w // 3 : 2 * w // 3]
    mean = below.mean(axis=(0, 1))
    assert below.std(axis=(0, 1)).max() < 6 and np.ptp(mean) < 25, (below.std(axis=(0, 1)), mean)
    if not floor:
        return None
    # the floor's far edge, in the columns left of the box: rows above it are sky (one colour per row,
    # MuJoCo's gradient skybox), rows below it the floor's checker pattern
    left = img[:, : int(u0) - 10].sum(axis=2)
    textured = left.std(axis=1) > 4.0
    far = _floor_far_edge_row(pose)
    assert not textured[: int(far - EDGE_TOL)].any(), np.nonzero(textured)[0][:5]
    assert textured[int(far + EDGE_TOL) : int(plate - EDGE_TOL)].all()
    sky = img[int(far) - 20, : int(u0) - 10]
    assert np.ptp(sky, axis=0).max() < 6 and np.abs(mean - sky.mean(axis=0)).max() > 10
    return far


def test_camera_jpeg_shows_the_served_scene_from_the_robots_camera(tmp_path):
    from fixtures.served import served

    from twin.hardware.server import CAMERA_SIZE

    world = tmp_path / "camera_world.toml"
    (cx, cy), (hx, hy) = BOX["center"], BOX["half_size"]
    world.write_text(
        '[world]\nname = "camera"\nbounds = [-0.5, -1.0, 5.5, 3.0]\nstart = [0.5, 1.0, 0.0]\n'
        f'[[world.obstacles]]\nshape = "box"\ncenter = [{cx}, {cy}]\nhalf_size = [{hx}, {hy}]\n'
        f"height = {BOX['height']}\n"
    )
    with served("--world", str(world), env={"MUJOCO_GL": "egl"}) as srv:
        pose = requests.get(srv.url + protocol.TRUTH, timeout=5).json()["pose"]
        img = _get_image(srv.url)
        w, h = CAMERA_SIZE
        centre = img[h // 2, w // 2]
        for corner in (img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]):
            assert np.abs(corner - centre).max() > 40, (corner, centre)  # sky or plate vs the box
        far0 = _check_scene(img, pose)

        # moved by /twin/reset: closer to the box and to its left, the picture follows
        r = requests.post(srv.url + "/twin/reset", json={"pose": [1.2, 1.3, 0.0]}, timeout=10)
        assert r.status_code == 200, r.text
        pose = r.json()["pose"]
        img2 = _get_image(srv.url)
        far1 = _check_scene(img2, pose)
        assert far1 > far0 + 3  # nearer the floor's end: its edge drops in the image
        assert np.abs(img2 - img).mean() > 5

        # turned by /data/omnidrive (clockwise, 0.3 rad/s for 0.7 s): the box moves left in the image
        u_before = _box_bbox(pose)[0]
        t_end = time.monotonic() + 0.7
        while time.monotonic() < t_end:
            requests.put(srv.url + protocol.OMNIDRIVE, json=[0.0, 0.0, -0.3], timeout=2)
            time.sleep(0.05)
        requests.put(srv.url + protocol.OMNIDRIVE, json=[0.0, 0.0, 0.0], timeout=2)
        time.sleep(0.5)  # at rest again (the ramp, the watchdog)
        pose = requests.get(srv.url + protocol.TRUTH, timeout=5).json()["pose"]
        assert pose[2] < -0.1, pose
        img3 = _get_image(srv.url)
        assert _box_bbox(pose)[0] < u_before - 20
        _check_scene(img3, pose, floor=False)


def test_camera_without_a_gl_backend_says_what_to_install():
    # MUJOCO_GL=glfw with a display that does not exist: no GL context can be made; the 503 names the
    # packages and the variable, and the physics serves on
    from fixtures.served import served

    with served(env={"MUJOCO_GL": "glfw", "DISPLAY": ":4242", "WAYLAND_DISPLAY": ""}) as srv:
        r = requests.get(srv.url + "/cam0", timeout=60)
        assert r.status_code == 503
        msg = r.json()["error"]
        assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in msg and "MUJOCO_GL=egl" in msg, msg
        assert "OpenGL" in msg
        seq = requests.get(srv.url + protocol.ODOMETRY, timeout=5).json()[6]
        again = requests.get(srv.url + "/cam0", timeout=10)
        assert again.status_code == 503 and again.json()["error"] == msg
        time.sleep(0.1)
        assert requests.get(srv.url + protocol.ODOMETRY, timeout=5).json()[6] > seq


def test_browser_origin_with_a_non_json_type_is_refused(server):
    u = server.url + protocol.OMNIDRIVE
    before = server.stats().commands
    browser = {"Origin": "http://evil.example", "Content-Type": "text/plain"}
    r = requests.post(u, data="[0.1, 0, 0]", headers=browser, timeout=2)
    assert r.status_code == 403 and "application/json" in r.json()["error"]
    assert server.stats().commands == before
    ok = requests.post(u, json=[0.0, 0.0, 0.0], headers={"Origin": "http://lab.example"}, timeout=2)
    assert ok.status_code == 200
    assert server.stats().commands == before + 1


def test_served_twin_in_a_world_serves_its_laser_scan():
    # twin serve --world lab --laser: the robot at the lab's corner (0.4, 0.4), heading +x; /data/scan0 is
    # the laser's scan in the robot's format, and the beams to the right (-90°) end on the wall y = 0
    from twin.robot.sensors import URG04LX
    from twin.worlds import load_world

    with TwinServer(camera=False, world=load_world("lab"), start_pose=(0.4, 0.4, 0.0), laser=True) as srv:
        time.sleep(0.2)
        scan = requests.get(srv.url + "/data/scan0", timeout=2).json()
    ranges = np.array(scan["ranges"])
    angles = scan["angle_min"] + scan["angle_increment"] * np.arange(len(ranges))
    assert len(ranges) == URG04LX.beams and scan["seq"] >= 1
    right = np.abs(angles + np.pi / 2) < np.radians(3)
    y = 0.4 + URG04LX.mount[1] + ranges[right] * np.sin(angles[right])  # heading 0: world = robot frame
    np.testing.assert_allclose(y, 0.0, atol=0.05)  # noise 1 cm or 1 %, plus the robot's settling
    assert np.all(ranges[right] > 0.2)  # a return, not "no return" (0.0)
