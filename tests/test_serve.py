"""`twin serve` over real sockets on 127.0.0.1: the client drives the served twin, the watchdog stops it,
bad requests get a 4xx while the twin keeps running, over-limit speeds are scaled as the robot would."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
import requests

from twin import kinematics
from twin.hardware import protocol
from twin.hardware.client import RobotinoClient
from twin.hardware.server import TwinServer
from twin.params import ROBOTINO4
from twin.robot.sensors import IR


@pytest.fixture
def server():
    srv = TwinServer("127.0.0.1", 0).start()
    yield srv
    srv.stop()


def _post(url: str, body, **kw) -> requests.Response:
    return requests.post(url + protocol.OMNIDRIVE + "?sid=test", data=body, timeout=1.0, **kw)


def test_client_drives_the_served_twin_and_odometry_agrees(server):
    twist = np.array([0.3, 0.1, 0.5])
    with RobotinoClient(server.url, sid="pytest") as client:
        for _ in range(30):  # 1.5 s of motion, commands every 50 ms
            client.command(twist)
            client.advance(0.05)
        client.command(np.zeros(3))
        client.advance(0.4)
        samples = client.samples()
        at_rest = client.odometry()
        # the other endpoints through the client, validated
        assert client.bumper() is False
        lo, hi = ROBOTINO4.distance_sensor_range[0], IR.out_of_range  # 0.41 m: nothing seen
        assert np.all((client.distances() >= lo) & (client.distances() <= hi))
        assert client.power().fields["simulated"] is True
        assert client.fault is None
    truth = server.state().truth
    moved = math.hypot(truth[0], truth[1])
    # the served twin moved about as commanded (1.5 s at |v| = 0.316 m/s, minus the motor lag)
    assert 0.35 < moved < 0.55
    assert truth[2] == pytest.approx(0.5 * 1.5, abs=0.15)
    # every reading the client got equals what the served twin published at that seq
    by_seq = {s.seq: s for s in server.history()}
    matched = 0
    for s in samples:
        if s.seq in by_seq:
            assert np.allclose([s.raw.x, s.raw.y, s.raw.rot], by_seq[s.seq].odometry[:3], atol=1e-12)
            matched += 1
    assert matched == len(samples) and matched > 50
    # at rest the client's pose (first reading = zero, the twin started at zero) is the twin's own odometry
    odo = server.twin.odometry()
    assert (at_rest.x, at_rest.y, at_rest.theta) == pytest.approx((odo.x, odo.y, odo.theta), abs=2e-3)
    # the odometry counts wheel turns with r = 0.060 while the wheels roll on 0.0625: it reads short
    odo_dist = math.hypot(odo.x, odo.y)
    assert odo_dist / moved == pytest.approx(
        ROBOTINO4.odometry_wheel_radius / ROBOTINO4.wheel_radius, abs=0.05
    )
    # the 20 Hz command loop kept the watchdog fed
    assert server.stats().watchdog_stops == 0


def test_watchdog_stops_the_served_twin_within_200ms(server):
    dt = server.dt
    # keep moving for 0.6 s with raw requests every 50 ms, then go silent
    for _ in range(12):
        t_before = time.perf_counter()
        assert _post(server.url, "[0.4, 0, 0]").status_code == 200
        t_after = time.perf_counter()
        time.sleep(0.05)
    time.sleep(0.6)
    hist = [s for s in server.history() if s.due_time > t_after - 0.05]
    moving = [s for s in hist if s.due_time <= t_after]
    assert all(s.command[0] == pytest.approx(0.4) for s in moving[1:])
    assert max(s.twist[0] for s in moving) > 0.3  # it was really moving
    first_zero = next(s for s in hist if s.command[0] == 0.0)
    last = server.last_command_time
    assert t_before < last < t_after
    silence = first_zero.due_time - last
    assert 0.2 < silence <= 0.2 + dt, silence
    # physically at rest shortly after (the controller ramps 5.5 rad/s down in 0.14 s; the wheel PID)
    later = [s for s in hist if s.due_time > first_zero.due_time + 0.3]
    assert later and max(abs(s.twist[0]) for s in later) < 0.02
    assert server.stats().watchdog_stops == 1


BAD = [
    ("POST", protocol.OMNIDRIVE, "[0.1, 0.2]", 400, "3 numbers"),
    ("POST", protocol.OMNIDRIVE, "[0.1, 0.2, 0.3, 0.4]", 400, "3 numbers"),
    ("POST", protocol.OMNIDRIVE, "[NaN, 0, 0]", 400, "NaN"),
    ("PUT", protocol.OMNIDRIVE, "[0, Infinity, 0]", 400, "Infinity"),
    ("POST", protocol.OMNIDRIVE, "[1e999, 0, 0]", 400, "finite"),
    ("POST", protocol.OMNIDRIVE, "vx=0.1&vy=0", 400, "not valid JSON"),
    ("POST", protocol.OMNIDRIVE, "", 400, "empty"),
    ("POST", protocol.OMNIDRIVE, "x" * 10000, 413, "at most"),
    ("GET", protocol.OMNIDRIVE, None, 405, "POST or PUT"),
    ("POST", protocol.BUMPER, "[0, 0, 0]", 405, "GET"),
    ("GET", "/data/nothing", None, 404, "unknown path"),
    ("DELETE", protocol.OMNIDRIVE, None, 405, "POST or PUT"),
    ("FOO", protocol.ODOMETRY, None, 405, "not supported"),
]


def test_bad_requests_get_4xx_with_a_message_while_the_twin_runs(server):
    with RobotinoClient(server.url) as client:
        client.command([0.2, 0.0, 0.0])
        client.advance(0.3)
        seq0, t0 = server.state().seq, server.state().sim_time
        for method, path, body, status, words in BAD:
            r = requests.request(method, server.url + path + "?sid=bad", data=body, timeout=1.0)
            assert r.status_code == status, (method, path, body)
            assert r.headers["Content-Type"] == "application/json"
            assert words in r.json()["error"]
            # the served twin keeps answering and keeps running, still under the last valid command
            odo = requests.get(server.url + protocol.ODOMETRY, timeout=1.0).json()
            assert protocol.parse_odometry(odo).seq >= seq0
            assert np.allclose(server.state().command, [0.2, 0.0, 0.0])
        client.advance(0.2)
        status = requests.get(server.url + protocol.STATUS, timeout=1.0).json()
        assert status["sim_time"] > t0 + 0.15 and status["steps"] > seq0
        assert status["bad_requests"] == len(BAD)
        assert client.fault is None  # the client's own stream was never disturbed
    assert server.stats().watchdog_stops == 0


def test_speeds_beyond_the_limits_are_scaled_as_the_robot_would(server):
    r = _post(server.url, "[5.0, 0.0, 0.0]")
    body = r.json()
    applied = np.array(body["applied"])
    w = kinematics.twist_to_wheel_speeds(applied, ROBOTINO4)
    assert r.status_code == 200 and body["scale"] < 1.0
    assert np.max(np.abs(w)) == pytest.approx(ROBOTINO4.wheel_speed_limit, rel=1e-9)
    assert applied[1] == 0.0 and applied[2] == 0.0  # direction kept
    # physically: it drives at the limited speed, not at 5 m/s, and straight; for longer than the
    # client's plausibility window plus settle, which must judge the motion against what the robot can do
    with RobotinoClient(server.url) as client:
        for _ in range(24):
            client.command([5.0, 0.0, 0.0])
            client.advance(0.05)
        v = np.array(server.state().twist)
        assert client.fault is None
    assert v[0] == pytest.approx(applied[0], rel=0.1)
    assert abs(v[1]) < 0.05 and abs(v[2]) < 0.1
    assert server.stats().limited_commands >= 16


def test_json_body_raw_data_put_and_sid_are_all_accepted(server):
    url = server.url + protocol.OMNIDRIVE
    cases = [
        requests.post(url, json=[0.1, 0.0, 0.0], timeout=1.0),
        requests.post(url + "?sid=matlab", data="[0.0, 0.1, 0.0]", timeout=1.0),
        requests.put(url, data=b"[0.0, 0.0, 0.2]", headers={"Content-Type": "text/plain"}, timeout=1.0),
        requests.post(
            url,
            data="[0.1,0.1,0.1]",
            headers={"Content-Type": "application/x-www-form-urlencoded"},
            timeout=1.0,
        ),
    ]
    assert [r.status_code for r in cases] == [200, 200, 200, 200]
    assert [r.json()["applied"] for r in cases][-1] == [0.1, 0.1, 0.1]
    assert requests.get(server.url + protocol.BUMPER + "?sid=x", timeout=1.0).json() == {"value": False}
    d = requests.get(server.url + protocol.DISTANCES, timeout=1.0).json()
    lo, hi = ROBOTINO4.distance_sensor_range[0], IR.out_of_range  # 0.41 m: nothing seen (twin.robot.sensors)
    assert len(d) == 9 and all(lo <= v <= hi for v in d)
    p = protocol.parse_power(requests.get(server.url + protocol.POWER, timeout=1.0).json())
    assert p.fields["simulated"] is True and 20.0 < p.voltage < 30.0


def test_the_physics_keeps_real_time(server):
    time.sleep(1.0)
    st = server.stats()
    assert st.sim_time == pytest.approx(st.steps * server.dt)
    # wall and sim time agree to within a few control periods (the lag itself is bounded, not a speed)
    assert abs(st.wall_time - st.sim_time) < 5 * server.dt + st.max_lag
    assert st.resyncs == 0


def test_a_command_takes_effect_when_it_arrived_even_when_the_physics_was_behind(server):
    # stall the physics thread for 0.3 s (a busy host) and send a command 0.15 s into the stall: catching
    # up, the twin must not run the steps due before the command's arrival with it (that would move the
    # robot early, by the lag), and must run every step due after it with it
    time.sleep(0.1)
    with server._step_lock:
        t_stall = time.perf_counter()
        time.sleep(0.15)
        assert _post(server.url, "[0.2, 0.0, 0.0]").status_code == 200
        arrived = server.last_command_time
        time.sleep(0.15)
    time.sleep(0.2)
    states = [s for s in server.history() if s.due_time > t_stall]
    assert states and states[0].wall_time > t_stall + 0.25  # the steps were late
    before = [s.command[0] for s in states if s.due_time < arrived]
    after = [s.command[0] for s in states if arrived <= s.due_time < arrived + 0.9 * server.watchdog]
    assert len(before) >= 10 and set(before) == {0.0}
    assert len(after) >= 10 and min(after) > 0.0


def test_status_reports_physics_that_blew_up(server):
    # a sound run shows no MuJoCo warning; a diverged state (a NaN velocity: MuJoCo resets the state and
    # warns) is reported on /twin/status, as it would otherwise pass for the robot standing still
    status = requests.get(server.url + protocol.STATUS, timeout=1.0).json()
    assert status["mujoco_warnings"] == {}
    server.twin.data.qvel[0] = math.nan
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and not status["mujoco_warnings"]:
        time.sleep(0.05)
        status = requests.get(server.url + protocol.STATUS, timeout=1.0).json()
    assert status["mujoco_warnings"] == {"mjWARN_BADQVEL": 1}


def test_twin_serve_cli_subprocess():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "twin.cli",
            "serve",
            "--port",
            "0",
            "--duration",
            "2",
            "--json",
            "--wheel-radius-scale",
            "1.05",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stderr.readline()
        url = line.split(" on ")[1].split()[0]
        assert url.startswith("http://127.0.0.1:")
        deadline = time.monotonic() + 1.0
        r = None
        while time.monotonic() < deadline:
            r = requests.get(url + protocol.ODOMETRY, timeout=0.5)
            if r.ok:
                break
        assert protocol.parse_odometry(r.json()).seq >= 0
        assert _post(url, "[0.1, 0, 0]").status_code == 200
        assert _post(url, "[0.1, 0]").status_code == 400
        out, _ = proc.communicate(timeout=10)
    finally:
        proc.kill()
    summary = json.loads(out)
    assert summary["commands"] == 1 and summary["bad_requests"] == 1
    assert summary["perturbation"]["wheel_radius_scale"] == 1.05
    assert summary["sim_time"] == pytest.approx(2.0, abs=0.1)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--port", "70000"], "--port"),
        (["--wheel-radius-scale", "0"], "--wheel-radius-scale must be in [0.5, 2.0]"),
        (["--duration", "1e9"], "--duration must be in"),
        (["--start", "1e308", "0", "0"], "--start X must be in [-100.0, 100.0]"),
        (["--robots", "100"], "--robots must be in [1, 16]"),
        (["--time-factor", "1e6"], "--time-factor must be in [0.05, 20.0]"),
        (["--floor-friction", "1e308"], "--floor-friction must be in"),
    ],
)
def test_twin_serve_rejects_bad_options(argv, needle, capsys):
    from twin.cli import main

    assert main(["serve", "--port", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


def test_twin_serve_several_robots_and_a_warning_off_loopback():
    import re

    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "serve", "--port", "0", "--robots", "2", "--duration", "1.5",
         "--host", "0.0.0.0", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        warning = proc.stderr.readline()
        assert "WARNING" in warning and "anyone" in warning
        ports = re.findall(r"http://0\.0\.0\.0:(\d+)", proc.stderr.readline())
        assert len(set(ports)) == 2
        # two independent twins: driving one leaves the other at rest
        url0, url1 = (f"http://127.0.0.1:{p}" for p in ports)
        for _ in range(8):
            _post(url0, "[0.3, 0, 0]")
            time.sleep(0.05)
        t0 = requests.get(url0 + protocol.TRUTH, timeout=1).json()["pose"][0]
        t1 = requests.get(url1 + protocol.TRUTH, timeout=1).json()["pose"][0]
        out, _ = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert t0 > 0.05 and abs(t1) < 1e-3
    summary = json.loads(out)
    assert [r["commands"] for r in summary["robots"]] == [8, 0]
