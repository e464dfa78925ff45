"""`twin mirror` holds real time whatever the twin, the link or the machine do (real HTTP on 127.0.0.1; the
robot is `twin serve` in its own process, as a real robot has its own computer).

- a local twin slowed 3x falls behind (the lag is reported) and never delays the robot's commands;
- a 600 ms link delay: only the one command in flight when the delay began can arrive late; after that
  the client sends zeros only, and the zero that stops the robot is acknowledged and reported so;
- a frozen pose and a stale one (the odometry of 2 s ago with seq advancing) are caught by motion
  expected vs observed within 0.5 s and the robot commanded to zero; a healthy run beside a busy loop
  raises nothing.
"""

from __future__ import annotations

import functools
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import requests
from fixtures.proxy import DelayProxy
from fixtures.served import served

from twin.experiments.config import PAPER_X0, resolve
from twin.experiments.mirror import run_mirror
from twin.hardware import protocol
from twin.runlog import RunLog

START = ["--start", *map(str, PAPER_X0)]


def _cfg(duration: float):
    return resolve(None, {"estimator.source": "odometry", "estimator.noise": 0.0, "run.duration": duration})


def _status(url: str) -> dict:
    return requests.get(url + "/twin/status", timeout=5).json()


def _setpoint_intervals(run_dir) -> np.ndarray:
    """Intervals [s] between the acknowledged set points of the run (from its time 0: before it the robot
    stands on zero while the control stack is built, which on a loaded machine can hold the interpreter
    for a quarter of a second; nothing moves then)."""
    cmds = RunLog.load(run_dir / "real" / "commands")
    t = cmds["t"][(cmds["failsafe"] == 0) & (cmds["ok"] == 1) & (cmds["t"] >= 0)]
    return np.diff(t)


@pytest.mark.slow
def test_a_twin_three_times_too_slow_falls_behind_and_never_delays_the_robot(tmp_path):
    duration = 4.0
    # every 10 ms twin step takes 20 ms more: the twin runs at a third of real time at best
    slow = functools.partial(time.sleep, 0.02)
    with served(*START) as srv:
        res = run_mirror(srv.url, _cfg(duration), tmp_path / "slow", record=False, twin_step_hook=slow)
        status = _status(srv.url)
    assert res.fault is None and res.faults_detected == []
    # the robot's side kept its rate: set points acknowledged at 20 Hz, never a gap near the 200 ms watchdog
    gaps = _setpoint_intervals(res.run_dir)
    assert len(gaps) >= 0.9 * 20 * duration and gaps.max() < 0.15
    assert status["watchdog_stops"] == 0 and status["late_commands"] == 0
    # the twin fell behind by about two thirds of the run (1/3 of real time), visibly
    assert res.twin_lag["max"] > 0.5 * duration * (2 / 3)
    assert res.twin_lag["final"] == pytest.approx(res.twin_lag["max"], abs=0.2)
    # ...and replayed the whole stream afterwards, so the comparison still covers the run
    twin = RunLog.load(res.run_dir / "twin")
    assert twin["t"][-1] >= duration - 0.011 and res.counts["twin"] == len(twin)
    assert res.comparison["odom"]["final_error"]["position"] < 0.05


def test_a_600_ms_link_delay_lets_no_late_motion_command_restart_the_robot(tmp_path):
    delay = 0.6
    with served(*START) as srv, DelayProxy(srv.url) as proxy:
        onset: list[float] = []

        def slow_link() -> None:
            if proxy.first_motion.wait(120):
                time.sleep(1.5)
                onset.append(time.monotonic())
                proxy.delay = delay

        threading.Thread(target=slow_link, daemon=True).start()
        res = run_mirror(proxy.url, _cfg(8.0), tmp_path / "delay", record=False)
        time.sleep(2 * delay)  # what was held in the link arrives
        status = _status(srv.url)
        truth = [requests.get(srv.url + protocol.TRUTH, timeout=2).json()["pose"] for _ in range(2)]
    assert onset and res.fault is not None and res.fault.kind == "timeout"
    after = [c for c in proxy.commands() if c.received >= onset[0]]
    motion = [c for c in after if any(c.twist)]
    # the robot's watchdog stopped it while the link held the commands
    assert status["watchdog_stops"] >= 1
    # at most one motion command after the delay began: the one sent before its answer was overdue
    # (the API has no timestamp: nothing can stop that one); the client sent zeros only from the moment
    # the first answer was overdue (its send time + its timeout, on the client's clock: monotonic - epoch)
    assert len(motion) <= 1
    cmds = RunLog.load(res.run_dir / "real" / "commands")
    lost = (cmds["ok"] == 0) & (cmds["failsafe"] == 0)
    assert lost.any()
    overdue = res.epoch + res.start + float(np.min(cmds["t"][lost] + cmds["rtt"][lost]))
    assert all(c.received < overdue for c in motion), ([c.received - onset[0] for c in motion],
                                                       overdue - onset[0])  # fmt: skip
    # the zero arrived after every motion command, and the client says so (it was acknowledged)
    zeros = [c for c in after if not any(c.twist)]
    assert zeros and zeros[-1].delivered >= max((c.delivered for c in motion), default=0.0)
    assert after[-1].twist == (0.0, 0.0, 0.0)
    assert res.stop_confirmed is True
    # and the robot stands still
    assert np.hypot(truth[1][0] - truth[0][0], truth[1][1] - truth[0][1]) < 1e-3


@pytest.mark.parametrize(
    ("fault", "detail"),
    [({"kind": "freeze_odometry", "duration": 5.0}, "frozen"),
     ({"kind": "stale_odometry", "duration": 5.0, "age": 2.0}, "stale")],
)  # fmt: skip
def test_a_frozen_or_stale_pose_is_caught_within_half_a_second(tmp_path, fault, detail):
    with served(*START) as srv:
        injected: list[float] = []

        def inject() -> None:
            start = None
            while time.monotonic() < (start or time.monotonic()) + 120:
                pose = requests.get(srv.url + protocol.TRUTH, timeout=2).json()["pose"]
                start = start or time.monotonic()
                if np.hypot(pose[0] - PAPER_X0[0], pose[1] - PAPER_X0[1]) > 0.3:  # well under way
                    break
                time.sleep(0.05)
            injected.append(time.monotonic())
            requests.post(srv.url + "/twin/fault", json=fault, timeout=2).raise_for_status()

        threading.Thread(target=inject, daemon=True).start()
        res = run_mirror(srv.url, _cfg(10.0), tmp_path / detail, record=False)
        status = _status(srv.url)
    assert injected and res.fault is not None and res.fault.kind == "implausible", res.fault
    delay = res.fault.time - (injected[0] - res.epoch)
    assert 0.0 < delay <= 0.5, (delay, res.fault)
    # the robot was commanded to zero at once (by the client, not its watchdog)
    cmds = RunLog.load(res.run_dir / "real" / "commands")
    t_fault = res.fault.time - res.start
    later = cmds["t"] > t_fault + 0.005  # (a set point read just before the fault may still go out)
    assert later.any() and np.all(cmds["vx_cmd"][later] == 0) and np.all(cmds["vy_cmd"][later] == 0)
    assert res.stop_confirmed is True and status["watchdog_stops"] == 0


@pytest.mark.slow
def test_a_healthy_mirror_beside_a_busy_loop_raises_no_alarm(tmp_path):
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        with served(*START) as srv:
            res = run_mirror(srv.url, _cfg(12.0), tmp_path / "busy", record=False)
            status = _status(srv.url)
    finally:
        busy.kill()
        busy.wait()
    assert res.fault is None and res.faults_detected == [], (res.fault, res.faults_detected)
    assert status["watchdog_stops"] == 0
    # the twin mirrored the whole run, to what the machine's delays allow (as test_mirror.py's: the served
    # physics lagging or a command arriving late shifts the robot by speed x delay; beside four more busy
    # loops the final error reached 2.8 cm with command round trips up to 0.29 s, once above a fixed 5 cm)
    twin = RunLog.load(res.run_dir / "twin")
    assert twin["t"][-1] >= 12.0 - 0.011 and res.live["compared"] > 100
    delay = status["max_lag"] + res.command_rtt["max"]
    assert res.comparison["true"]["final_error"]["position"] < 0.04 + 0.5 * delay, (res.comparison, delay)
