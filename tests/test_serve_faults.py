"""The served twin's robot from a profile, and its wheel faults and perturbations at run time, over real
HTTP on 127.0.0.1 (``twin serve --profile``, ``--fault``, ``POST /twin/fault``; ``twin mirror --profile``).

Expected values come from the no-slip kinematics (paper Eq. 6): with wheel 1 braked (rim speed 0) and
wheels 2 and 3 at the rim speeds J·(0.3, 0, 0) asks for, J·twist = (0, 0, 0.3·sin 60°) gives
ω = 0.3·sin 60° / (3 L) = 0.475 rad/s; the robot's odometry, which counts wheel turns with its 0.060 m
radius against the 0.0625 m the commands use, reads ω × 0.060 / 0.0625.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import requests

from twin.experiments.mirror import make_twin
from twin.experiments.profiles import resolve_with_profile
from twin.hardware import protocol
from twin.hardware.faults import scheduled_faults, wheel_fault_hook
from twin.hardware.server import TwinServer
from twin.params import ROBOTINO4

FORWARD = [0.3, 0.0, 0.0]
LOCKED_YAW = 0.3 * math.sin(math.radians(60)) / (3 * ROBOTINO4.wheel_distance)
"""Yaw rate [rad/s] of the robot driven at 0.3 m/s forward with wheel 1 braked (no-slip kinematics)."""
ODOMETRY_SCALE = ROBOTINO4.odometry_wheel_radius / ROBOTINO4.wheel_radius

PROFILE = """
[robot]
floor_friction = 1.2

[[robot.wheels]]
radius_scale = 0.95
roller_friction = 0.7
[[robot.wheels]]
torque_limit = 0.1
[[robot.wheels]]
kv = 0.02

[robot.odometry]
wheel_radii = [0.066, 0.066, 0.066]
wheel_distance = 0.19
"""


@pytest.fixture
def profile(tmp_path):
    p = tmp_path / "robot.toml"
    p.write_text(PROFILE)
    return p


def _fault(url: str, body) -> requests.Response:
    return requests.post(url + "/twin/fault", json=body, timeout=2.0)


class Driver:
    """Sends one twist at 20 Hz (inside the 200 ms watchdog) from a thread, as a robot client does."""

    def __init__(self, url: str) -> None:
        self.url, self.twist = url, [0.0, 0.0, 0.0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with requests.Session() as s:
            while not self._stop.is_set():
                s.put(self.url + protocol.OMNIDRIVE, json=self.twist, timeout=1.0)
                self._stop.wait(0.05)

    def __enter__(self) -> Driver:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)


def _yaw_rates(url: str, duration: float, dt: float) -> tuple[float, float]:
    """Odometry and true yaw rates [rad/s] over ``duration`` [s] of simulated time, by a line fit on the
    served samples (simulated time from seq, so a slow machine changes only the sample count)."""
    rows = []
    seq0 = None
    with requests.Session() as s:
        while True:
            o = s.get(url + protocol.ODOMETRY, timeout=1.0).json()
            tr = s.get(url + protocol.TRUTH, timeout=1.0).json()
            seq0 = o[6] if seq0 is None else seq0
            rows.append((o[6] * dt, o[2], tr["seq"] * dt, tr["pose"][2]))
            if (o[6] - seq0) * dt >= duration:
                break
            time.sleep(0.04)
    a = np.array(rows)
    assert len(a) >= 5
    return float(np.polyfit(a[:, 0], np.unwrap(a[:, 1]), 1)[0]), float(np.polyfit(a[:, 2], a[:, 3], 1)[0])


def test_locked_wheel_turns_the_served_robot_and_clear_restores_straight_motion():
    with TwinServer(fault_hook=wheel_fault_hook) as srv, Driver(srv.url) as drv:
        # the brake goes on at rest: a client then meets a robot with a locked wheel
        r = _fault(srv.url, {"kind": "locked", "wheel": 1})
        assert r.status_code == 200 and r.json()["faults"][0]["locked"] is True
        assert not any(f["locked"] for f in r.json()["faults"][1:])
        drv.twist = FORWARD
        time.sleep(0.5)  # settle onto the turn
        odo, true = _yaw_rates(srv.url, 1.5, srv.dt)
        assert odo == pytest.approx(LOCKED_YAW * ODOMETRY_SCALE, rel=0.1)  # the odometry sees it
        assert true == pytest.approx(LOCKED_YAW, rel=0.15)
        r = _fault(srv.url, {"kind": "clear"})
        assert r.status_code == 200 and all(not f["locked"] for f in r.json()["faults"])
        time.sleep(0.5)
        odo, true = _yaw_rates(srv.url, 1.5, srv.dt)
        assert abs(odo) < 0.03 and abs(true) < 0.03  # straight again (< 6 % of the locked turn)
        drv.twist = [0.0, 0.0, 0.0]
        assert srv.stats().watchdog_stops == 0  # the robot was driven all along
        assert srv.twin.warnings() == {}


def test_a_wheel_locked_while_driving_turns_the_served_robot():
    with TwinServer(fault_hook=wheel_fault_hook, camera=False) as srv, Driver(srv.url) as drv:
        drv.twist = FORWARD
        time.sleep(0.5)
        assert _fault(srv.url, {"kind": "locked", "wheel": 3}).status_code == 200
        time.sleep(0.5)
        odo, true = _yaw_rates(srv.url, 1.5, srv.dt)
        assert true == pytest.approx(-LOCKED_YAW, rel=0.15)  # wheel 3 mirrors wheel 1: a right turn
        assert odo == pytest.approx(-LOCKED_YAW * ODOMETRY_SCALE, rel=0.1)
        assert srv.twin.warnings() == {}


def _drive_stepped(srv: TwinServer, twist, steps: int) -> None:
    """Drive the paused twin over HTTP: a command, 10 physics steps, and again (inside the watchdog)."""
    with requests.Session() as s:
        for _ in range(steps // 10):
            assert s.put(srv.url + protocol.OMNIDRIVE, json=twist, timeout=1.0).ok
            assert s.post(srv.url + "/twin/step", json={"steps": 10}, timeout=5.0).ok


def _distances(srv: TwinServer, twist, steps: int) -> tuple[float, float]:
    o0, t0 = srv.state().odometry, srv.state().truth
    _drive_stepped(srv, twist, steps)
    o1, t1 = srv.state().odometry, srv.state().truth
    return math.dist(o0[:2], o1[:2]), math.dist(t0[:2], t1[:2])


def test_perturbed_wheels_roll_further_than_the_odometry_counts_and_clear_undoes_it():
    with TwinServer(fault_hook=wheel_fault_hook) as srv:
        assert requests.post(srv.url + "/twin/pause", json={"paused": True}, timeout=1).ok
        _drive_stepped(srv, FORWARD, 50)  # up to speed
        odo0, true0 = _distances(srv, FORWARD, 100)
        for w in (1, 2, 3):
            r = _fault(srv.url, {"kind": "perturb", "wheel": w, "radius_scale": 1.1})
            assert r.status_code == 200 and r.json()["wheels"][w - 1]["radius_scale"] == 1.1
        _drive_stepped(srv, FORWARD, 50)  # settle onto the larger wheels
        odo1, true1 = _distances(srv, FORWARD, 100)
        # the same wheel turns (odometry) carry the robot 10 % further (truth)
        assert odo1 == pytest.approx(odo0, rel=0.03)
        assert true1 / true0 == pytest.approx(1.1, abs=0.03)
        assert _fault(srv.url, {"kind": "clear"}).json()["wheels"][0]["radius_scale"] == 1.0
        _drive_stepped(srv, FORWARD, 50)
        _, true2 = _distances(srv, FORWARD, 100)
        assert true2 == pytest.approx(true0, rel=0.03)


def test_a_scheduled_fault_applies_between_steps_at_its_time():
    with TwinServer(fault_hook=wheel_fault_hook) as srv:
        for t, body in scheduled_faults(["free:1@1.0"]):
            srv.schedule_fault(t, body)
        assert requests.post(srv.url + "/twin/pause", json={"paused": True}, timeout=1).ok
        _drive_stepped(srv, FORWARD, 90)
        assert srv.twin.faults()[0].free is False and srv.applied_faults == []
        _drive_stepped(srv, FORWARD, 20)  # crosses t = 1.0 s
        assert srv.twin.faults()[0].free is True
        (applied,) = srv.applied_faults
        assert applied["t"] == 1.0 and applied["result"]["faults"][0]["free"] is True
        th0 = srv.state().truth[2]
        _drive_stepped(srv, FORWARD, 100)
        assert srv.state().truth[2] - th0 > 0.1  # wheel 1 no longer pushes: the robot turns left


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ({"kind": "locked", "wheel": 4}, "locked needs a wheel 1, 2 or 3, got 4"),
        ({"kind": "locked"}, "locked needs a wheel 1, 2 or 3, got None"),
        ({"kind": "locked", "wheel": True}, "locked needs a wheel 1, 2 or 3, got True"),
        ({"kind": "locked", "wheel": 1, "value": 1}, "unknown key(s) value"),
        ({"kind": "weak", "wheel": 1}, "weak needs a value in (0, 1)"),
        ({"kind": "weak", "wheel": 1, "value": 2}, "weak value must be in (0, 1)"),
        ({"kind": "worn", "wheel": 2, "value": 0.6}, "worn value must be in (0, 0.5)"),
        ({"kind": "worn", "wheel": 2, "value": "a"}, '"value" must be a number'),
        ({"kind": "perturb", "wheel": 1, "kv": 20}, "/twin/fault.kv must be a number in [0, 10]"),
        ({"kind": "perturb", "wheel": 1, "radius_scale": 0.1}, "radius_scale must be a number in [0.5, 1.5]"),
        ({"kind": "perturb", "wheel": 1, "radius": 1}, "unknown key(s) radius"),
        ({"kind": "perturb", "wheel": 1}, "perturb needs at least one of radius_scale"),
        ({"kind": "perturb", "wheel": 1, "kv": None}, "/twin/fault.kv must be a number, got None"),
        ({"kind": "clear", "wheel": 0}, "clear takes a wheel 1, 2 or 3 (or none), got 0"),
        ({"kind": "melt", "wheel": 1}, "unknown fault kind 'melt'; valid: locked, free, weak, worn"),
        ({"wheel": 1}, 'must be an object with a "kind"'),
    ],
)
def test_bad_fault_bodies_get_a_one_line_400_naming_the_field(body, needle):
    with TwinServer(fault_hook=wheel_fault_hook, camera=False) as srv:
        r = _fault(srv.url, body)
        assert r.status_code == 400
        msg = r.json()["error"]
        assert needle in msg and "\n" not in msg
        assert all(f["locked"] is False for f in _fault(srv.url, {"kind": "clear"}).json()["faults"])


def test_sensor_faults_reach_the_served_drive():
    with TwinServer(fault_hook=wheel_fault_hook, camera=False) as srv:
        r = _fault(srv.url, {"kind": "gyro_bias", "value": 0.1})
        assert r.status_code == 200
        # two reads with physics steps between them: the bias shows to well within 1e-4 rad/s
        assert srv.drive.read().gyro[2] - srv.twin.gyro()[2] == pytest.approx(0.1, abs=1e-4)
        # validated before anything is applied
        r = _fault(srv.url, {"kind": "gyro_bias", "wheel": 1, "value": 0.1})
        assert r.status_code == 400 and "gyro_bias concerns no wheel" in r.json()["error"]


def test_served_robot_from_a_profile_with_the_options_on_top(profile):
    import argparse

    from twin.commands import serve

    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    params, pert = serve.robot_of_args(p.parse_args(["--profile", str(profile)]))
    with TwinServer(params=params, perturbation=pert, camera=False) as srv:
        tw = srv.twin
        assert [tw.wheel(i).radius_scale for i in range(3)] == [0.95, 1.0, 1.0]
        assert tw.wheel(0).roller_friction == 0.7 and tw.wheel(1).torque_limit == 0.1
        assert tw.wheel(2).kv == 0.02
        assert tw.params.odometry.wheel_radii == (0.066, 0.066, 0.066)
        assert tw.params.odometry_wheel_distance == 0.19
        assert tw.model.geom("floor").friction[0] == 1.2
    args = p.parse_args(["--profile", str(profile), "--roller-friction", "0.5", "--wheel-radius-scale", "1.1",
                         "--floor-friction", "0.8"])  # fmt: skip
    params, pert = serve.robot_of_args(args)
    with TwinServer(params=params, perturbation=pert, camera=False) as srv:
        tw = srv.twin
        assert [tw.wheel(i).radius_scale for i in range(3)] == pytest.approx([1.045, 1.1, 1.1])
        assert {tw.wheel(i).roller_friction for i in range(3)} == {0.5}
        assert tw.model.geom("floor").friction[0] == 0.8
        assert tw.params.odometry.wheel_radii == (0.066, 0.066, 0.066)  # the options leave it


def test_served_odometry_model_from_the_profile_reads_as_it_assumes(tmp_path):
    # an odometry that assumes 0.066 m wheels reads 0.066 / 0.0625 of the wheel turns' distance
    p = tmp_path / "big.toml"
    p.write_text("[robot.odometry]\nwheel_radii = [0.066, 0.066, 0.066]\n")
    import argparse

    from twin.commands import serve

    ap = argparse.ArgumentParser()
    serve.add_arguments(ap)
    base = TwinServer(camera=False)
    params, pert = serve.robot_of_args(ap.parse_args(["--profile", str(p)]))
    big = TwinServer(params=params, perturbation=pert, camera=False)
    ratios = []
    for srv in (base, big):
        with srv:
            requests.post(srv.url + "/twin/pause", json={"paused": True}, timeout=1)
            _drive_stepped(srv, FORWARD, 50)
            odo, true = _distances(srv, FORWARD, 100)
            ratios.append(odo / true)
    assert ratios[1] / ratios[0] == pytest.approx(0.066 / ROBOTINO4.odometry_wheel_radius, rel=0.01)


def test_twin_serve_cli_profile_and_fault_schedule(profile):
    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "serve", "--port", "0", "--duration", "3", "--json",
         "--profile", "lab", "--fault", "locked:1@0", "--fault", "weak=0.5:3@0.5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        url = proc.stderr.readline().split(" on ")[1].split()[0]
        with Driver(url) as drv:
            drv.twist = FORWARD
            time.sleep(1.0)
            odo, true = _yaw_rates(url, 1.0, 0.01)
        out, _ = proc.communicate(timeout=15)
    finally:
        proc.kill()
    summary = json.loads(out)
    assert summary["profile"] == "lab" and summary["odometry"]["heading"] == "gyro"
    assert [f["body"] for f in summary["faults"]] == [
        {"kind": "locked", "wheel": 1},
        {"kind": "weak", "wheel": 3, "value": 0.5},
    ]
    assert all("result" in f for f in summary["faults"])
    # wheel 1 braked from the start; the lab odometry's gyro (scale 0.993) sees the true turn
    assert true == pytest.approx(LOCKED_YAW, rel=0.2)
    assert odo == pytest.approx(0.993 * true, rel=0.1)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--fault", "locked:4@1"], "locked needs a wheel 1, 2 or 3, got 4"),
        (["--fault", "weak=2:1@1"], "weak value must be in (0, 1)"),
        (["--fault", "locked:1"], "expected KIND[=VALUE]:WHEEL@T"),
        (["--profile", "nowhere"], "profile 'nowhere' is neither a file nor a named profile"),
    ],
)
def test_twin_serve_rejects_bad_faults_and_profiles(argv, needle, capsys):
    from twin.cli import main

    assert main(["serve", "--port", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


def test_mirror_twin_from_a_profile(profile):
    cfg = resolve_with_profile(profile, None, {"run.duration": 5.0}, base={"estimator.source": "odometry"})
    assert cfg.estimator.source == "odometry" and cfg.run.duration == 5.0
    robot = make_twin(cfg)
    tw = robot.plant
    assert [tw.wheel(i).radius_scale for i in range(3)] == [0.95, 1.0, 1.0]
    assert tw.wheel(0).roller_friction == 0.7 and tw.wheel(1).torque_limit == 0.1
    assert tw.params.odometry.wheel_radii == (0.066, 0.066, 0.066)
    assert tw.model.geom("floor").friction[0] == 1.2


def test_mirror_twin_has_the_profile_wheels_in_its_physics(tmp_path):
    # one small wheel (wheel 1 at 60°, 5 % small) turns the robot under a forward command
    p = tmp_path / "small1.toml"
    p.write_text("[[robot.wheels]]\nradius_scale = 0.95\n[[robot.wheels]]\n[[robot.wheels]]\n")
    robot = make_twin(resolve_with_profile(p, None, {}))
    robot.reset((0.0, 0.0, 0.0))
    robot.command(np.array(FORWARD))
    robot.advance(0.5)
    th0 = robot.plant.pose().theta
    robot.advance(2.0)
    # no-slip: rim speeds (-0.95, 0, 1) × 0.3 sin 60° give ω = 0.05 × 0.3 sin 60° / (3 L) [rad/s]
    expected = 0.05 * 0.3 * math.sin(math.radians(60)) / (3 * ROBOTINO4.wheel_distance) * 2.0
    assert robot.plant.pose().theta - th0 == pytest.approx(expected, rel=0.25)


def test_twin_mirror_rejects_a_bad_profile_before_driving(capsys):
    from twin.cli import main

    # nothing listens on port 9: the profile is checked before the robot is contacted
    assert main(["mirror", "--robot", "http://127.0.0.1:9", "--profile", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert "profile 'nowhere' is neither a file nor a named profile" in err
    assert len(err.strip().splitlines()) == 1
