"""`twin mirror` against `twin serve` on 127.0.0.1: a second twin plays the real robot.

Same parameters → small twin-vs-real errors (only command timing differs, by up to one 10 ms step);
a served twin with 10 % larger wheels → measurably larger errors in the ground truth, while the robot's
own odometry (which counts wheel turns with the nominal radius) cannot see the difference.
"""

from __future__ import annotations

import json
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from fixtures.served import command_gaps, served

from twin.cli import main
from twin.experiments.config import PAPER_X0, resolve
from twin.experiments.mirror import run_mirror
from twin.hardware.protocol import WATCHDOG
from twin.hardware.server import TwinServer
from twin.runlog import RunLog
from twin.viz import read_recording

DURATION = 3.0
COMMAND_PERIOD = 0.05
"""The client's set point resend period [s] (20 Hz): a longer gap is time the client's loop was held."""


def _cfg(duration: float = DURATION):
    return resolve(None, {"estimator.source": "odometry", "estimator.noise": 0.0, "run.duration": duration})


def _mirror(tmp_path, name, wheel_radius_scale=None, duration=DURATION):
    # the served twin starts where the run starts (not needed: the mirror maps its truth to the run frame);
    # it runs in its own process, as the real robot has its own computer
    args = ["--start", *map(str, PAPER_X0)]
    if wheel_radius_scale is not None:
        args += ["--wheel-radius-scale", str(wheel_radius_scale)]
    with served(*args) as srv:
        res = run_mirror(srv.url, _cfg(duration), tmp_path / name)
    return res, SimpleNamespace(**srv.summary)


@pytest.mark.slow
def test_mirror_same_vs_perturbed_served_twin(tmp_path):
    same, served = _mirror(tmp_path, "same")
    wide, served_wide = _mirror(tmp_path, "wide", wheel_radius_scale=1.10)
    assert same.fault is None and wide.fault is None and same.truth_available
    # the robot's watchdog stops it only when the client fell silent (a loaded machine can hold the
    # client's loop past 200 ms; the stop is then the robot's own fail-safe working)
    gaps = command_gaps(same.run_dir)
    assert served.watchdog_stops <= np.count_nonzero(gaps > WATCHDOG) and served.bad_requests == 0
    s, w = same.comparison["true"], wide.comparison["true"]
    moved = s["distance"]
    assert moved > 0.7  # a few seconds of the lemniscate
    # same parameters: the twin follows the robot to a couple of centimetres, plus what a loaded machine
    # adds: the served physics lagging or a command arriving late shifts the robot by speed × delay
    delay = served.max_lag + max(same.command_rtt["max"], gaps.max() - COMMAND_PERIOD)
    assert s["final_error"]["position"] < 0.04 + 0.5 * delay  # 0.5 m/s: above the lemniscate's top speed
    assert max(s["rmse"]["x"], s["rmse"]["y"]) < 0.025 + 0.5 * delay
    # 10 % larger wheels roll 10 % further: several times the error, ~ 10 cm per metre of drift
    # (against the same-parameters error less what the machine's delays can add to it)
    same_physics = max(0.0, s["final_error"]["position"] - 0.5 * delay)
    assert w["final_error"]["position"] > max(0.06, 2.5 * same_physics)
    held = command_gaps(wide.run_dir).max() - COMMAND_PERIOD
    delay_wide = served_wide.max_lag + max(wide.command_rtt["max"], held)
    assert w["drift_per_metre"] == pytest.approx(0.10, abs=0.035 + 0.5 * delay_wide / w["distance"])
    assert np.hypot(w["rmse"]["x"], w["rmse"]["y"]) > 2.0 * np.hypot(s["rmse"]["x"], s["rmse"]["y"])
    # ...which the robot's odometry cannot see: it counts wheel turns with the nominal radius
    assert wide.comparison["odom"]["final_error"]["position"] < 0.5 * w["final_error"]["position"]

    run = same.run_dir
    real, twin = RunLog.load(run / "real"), RunLog.load(run / "twin")
    raw = RunLog.load(run / "real" / "odometry")
    cmds = RunLog.load(run / "real" / "commands")
    # both sides recorded for the whole run; the raw stream with receive times and round trips
    assert real["t"][-1] == pytest.approx(DURATION)
    assert twin["t"][-1] >= DURATION - 0.011
    assert len(raw) == same.counts["odometry"] > 40 * DURATION
    assert np.all(np.diff(raw["t"]) > 0) and np.all(np.diff(raw["seq"]) >= 0)
    # (a single round trip can take longer than the timeout when this process waits for a core)
    assert np.all(raw["rtt"] > 0) and np.median(raw["rtt"]) < 0.02
    assert np.all(raw["t"] - raw["t_send"] == pytest.approx(raw["rtt"], abs=1e-6))
    # exactly the same command stream: each new set point the robot got reached the twin, at the same
    # robot-clock time to within one 10 ms twin step, plus the thread wake-up delay of a loaded machine
    # (measured by how late the served physics ran)
    sent = np.column_stack([cmds["vx_cmd"], cmds["vy_cmd"], cmds["omega_cmd"]])
    t_sent = cmds["t"]
    changes = [i for i in range(1, len(sent)) if np.any(sent[i] != sent[i - 1]) and np.any(sent[i])]
    tw_cmd = np.column_stack([twin["vx_cmd"], twin["vy_cmd"], twin["omega_cmd"]])
    prev = np.vstack([np.zeros((1, 3)), tw_cmd[:-1]])
    # (set points only, as above: the twin's rows end with the closing zero, as the robot's commands do)
    tw_changes = [i for i in range(len(tw_cmd)) if np.any(tw_cmd[i] != prev[i]) and np.any(tw_cmd[i])]
    assert len(changes) == len(tw_changes) >= round(DURATION / 0.5) - 1  # about one per MPC step
    for i, j in zip(changes, tw_changes, strict=True):
        assert np.array_equal(sent[i], tw_cmd[j])
        assert abs(t_sent[i] - twin["t"][j]) <= 0.011 + served.max_lag
    # one recording, twin and real side by side
    info = read_recording(same.recording)
    assert any(e.startswith("/world/twin/") for e in info.entities)
    assert any(e.startswith("/world/real/") for e in info.entities)
    # twin compare on the folder reproduces the mirror's numbers
    report = json.loads((run / "mirror.json").read_text())
    assert report["comparison"]["true"]["rmse"] == pytest.approx(s["rmse"])
    assert main(["compare", str(run), "--no-figures", "--json"]) == 0


def test_mirror_keeps_what_it_recorded_when_the_robot_goes_away(tmp_path):
    srv = TwinServer(start_pose=PAPER_X0).start()
    done = threading.Event()

    def kill_after_a_second_of_commands():
        # the robot goes away once it has taken 30 commands (1.5 s of the 20 Hz stream), however long
        # the mirror took to connect on a loaded machine
        while not done.is_set() and srv.stats().commands < 30:
            time.sleep(0.01)
        srv.stop()

    killer = threading.Thread(target=kill_after_a_second_of_commands, daemon=True)
    killer.start()
    try:
        res = run_mirror(srv.url, _cfg(4.0), tmp_path / "lost", record=False)
    finally:
        done.set()
        killer.join(timeout=5)
        srv.stop()
    assert res.fault is not None and res.fault.kind in ("connection", "timeout")
    assert 1.4 < res.fault.time < 3.9
    real = RunLog.load(res.run_dir / "real")
    raw = RunLog.load(res.run_dir / "real" / "odometry")
    # everything up to the fault is on disk, nothing after it
    assert 0.9 < real["t"][-1] <= res.fault.time + 0.1 and len(raw) > 40
    assert raw["t"][-1] <= res.duration
    report = json.loads((res.run_dir / "mirror.json").read_text())
    assert report["fault"]["kind"] == res.fault.kind


def test_mirror_cli_errors(tmp_path, capsys):
    assert main(["mirror", "--robot", "127.0.0.1:80", "--out", str(tmp_path / "x")]) == 2
    assert "http://" in capsys.readouterr().err
    # nobody listening: a clear link fault, not a traceback
    srv = TwinServer()
    url = srv.url
    srv.stop()
    assert main(["mirror", "--robot", url, "--out", str(tmp_path / "y"), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "connection" in err and "Traceback" not in err


def test_the_mirrors_twin_ends_when_the_run_ends_without_a_finish(tmp_path):
    # a link fault ends the run before the twin's last row: told to stop, the twin's process exits on its
    # own (exit code 0, its rows written), instead of waiting for a finish until it is killed 5 s later
    from twin.experiments.config import ExperimentConfig
    from twin.experiments.mirror import TwinReplay
    from twin.runlog import RunLog

    replay = TwinReplay(ExperimentConfig(), out=tmp_path)
    replay.wait_ready()
    replay.reset((0.0, 0.0, 0.0))
    replay.command(0.0, np.array([0.2, 0.0, 0.0]))
    replay.advance_to(0.5)
    replay.close()
    assert replay._proc.exitcode == 0
    log = RunLog.load(tmp_path / "twin")
    assert len(log) >= 49 and log["x_true"][-1] > 0.05  # 0.5 s at 0.2 m/s, the motor ramp's lag aside


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_on_twin_mirror_stops_the_robot_and_keeps_the_data(tmp_path, signame):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "interrupted"
    with TwinServer(start_pose=PAPER_X0) as srv:
        proc = subprocess.Popen(
            [sys.executable, "-m", "twin.cli", "mirror", "--robot", srv.url, "--duration", "20",
             "--out", str(out), "--no-record", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 30.0
            # wait until the robot is really being driven, then interrupt
            while time.monotonic() < deadline and max(abs(v) for v in srv.state().command) == 0.0:
                time.sleep(0.05)
            time.sleep(1.0)
            assert max(abs(v) for v in srv.state().command) > 0.0
            proc.send_signal(getattr(signal, signame))
            stdout, _ = proc.communicate(timeout=30)
            t_exit = time.perf_counter()
        finally:
            proc.kill()
        # stopped by the client's zero command, not by the watchdog
        assert srv.state().command == (0.0, 0.0, 0.0)
        assert srv.last_command_time < t_exit
        assert srv.stats().watchdog_stops == 0
    assert proc.returncode == 130
    report = json.loads(stdout)
    assert report["interrupted"] is True
    real = RunLog.load(out / "real")
    twin = RunLog.load(out / "twin")
    assert len(real) > 10 and len(twin) > 50
    assert abs(real["t"][-1] - twin["t"][-1]) < 0.2
    assert json.loads((out / "real" / "summary.json").read_text())["interrupted"] is True
    # the closing zero is in the recorded commands, acknowledged, and the report says so truthfully
    cmds = RunLog.load(out / "real" / "commands")
    assert cmds["failsafe"][-1] == 1.0 and cmds["ok"][-1] == 1.0
    assert cmds["vx_cmd"][-1] == cmds["vy_cmd"][-1] == cmds["omega_cmd"][-1] == 0.0
    assert report["stop_confirmed"] is True and report["counts"]["failsafe_zeros"] >= 1
    assert json.loads((out / "mirror.json").read_text())["interrupted"] is True
    # nothing cut at a flush boundary: every odometry reading counted was written
    assert len(RunLog.load(out / "real" / "odometry")) == report["counts"]["odometry"]


@pytest.mark.slow
def test_mirror_detects_a_wheel_locked_on_the_served_robot(tmp_path):
    # the REST-only fault monitor inside twin mirror: the served robot's wheel 1 brakes 2 s into the
    # server's clock (which starts before the mirror's, so earlier on the mirror's: the served process
    # answers before the mirror connects); the monitor names
    # wheel 1, confirmed within 0.5 s of the onset it estimates (3 consecutive readings at 20 Hz plus
    # the wheel's spin-down and a loaded machine's delays)
    # (the brake comes once the robot is under way: the mirror's own twin process starts before it connects,
    # so a time on the server's clock would not say when in the run)
    import requests

    from twin.hardware import protocol

    with served("--start", *map(str, PAPER_X0)) as srv:

        def brake() -> None:
            while True:
                pose = requests.get(srv.url + protocol.TRUTH, timeout=2).json()["pose"]
                if np.hypot(pose[0] - PAPER_X0[0], pose[1] - PAPER_X0[1]) > 0.3:
                    break
                time.sleep(0.02)
            requests.post(srv.url + "/twin/fault", json={"kind": "locked", "wheel": 1}, timeout=2)

        threading.Thread(target=brake, daemon=True).start()
        res = run_mirror(srv.url, _cfg(4.0), tmp_path / "locked", record=False)
    first = res.faults_detected[0]
    assert first.wheel == 1 and first.kind in ("locked", "free")  # no torques on the API: see remote.py
    assert 0.5 < first.t_onset <= first.t <= 2.5 and first.t - first.t_onset < 0.5
    report = json.loads((res.run_dir / "mirror.json").read_text())
    assert report["faults_detected"][0]["wheel"] == 1
    # and a healthy robot raises nothing
    same, _ = _mirror(tmp_path, "healthy", duration=4.0)
    assert same.faults_detected == []
