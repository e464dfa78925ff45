"""The REST client against the served twin (real HTTP on 127.0.0.1): a frozen pose with an advancing seq
is caught by the commanded-vs-measured check, SIGTERM stops the robot like Ctrl-C, the fail-safe zero is
recorded with whether it arrived, and memory stays bounded."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import requests

from twin.hardware import client as client_mod
from twin.hardware.client import RobotFault, RobotinoClient
from twin.hardware.server import TwinServer


def test_a_frozen_pose_with_advancing_seq_is_caught_and_the_robot_stopped():
    with TwinServer(camera=False) as srv, RobotinoClient(srv.url, stale_after=0.5) as client:
        for _ in range(20):  # 1 s of honest motion: no false alarm
            client.command(np.array([0.3, 0.0, 0.0]))
            client.advance(0.05)
        assert client.fault is None
        r = requests.post(
            srv.url + "/twin/fault", json={"kind": "freeze_odometry", "duration": 5.0}, timeout=2
        )
        assert r.status_code == 200
        t_freeze = client.time()
        with pytest.raises(RobotFault) as e:
            for _ in range(60):
                client.command(np.array([0.3, 0.0, 0.0]))
                client.advance(0.05)
        fault = e.value.fault
        assert fault.kind == "implausible" and "frozen or stale" in fault.detail
        # caught within the judged window plus a few polls, long before it drove 2 m blind
        assert fault.time - t_freeze < 1.5
        time.sleep(0.1)
        assert srv.state().command == (0.0, 0.0, 0.0)
        assert srv.stats().watchdog_stops == 0  # stopped by the client's zero, not the watchdog
    zeros = [c for c in client.commands_sent() if c.kind == "failsafe"]
    assert zeros and all(c.twist == (0.0, 0.0, 0.0) for c in zeros)
    assert client.stop_confirmed is True


def test_turning_on_the_spot_and_standing_still_are_plausible():
    with TwinServer(camera=False) as srv, RobotinoClient(srv.url) as client:
        for twist in ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.2, 0.0]):
            for _ in range(20):
                client.command(np.array(twist))
                client.advance(0.05)
        assert client.fault is None


def test_stop_confirmed_is_false_when_the_zero_never_arrives():
    srv = TwinServer(camera=False).start()
    client = RobotinoClient(srv.url).connect()
    client.command(np.array([0.2, 0.0, 0.0]))
    client.advance(0.2)
    srv.stop()  # the robot goes away: the zero cannot arrive
    with pytest.raises(RobotFault):
        for _ in range(10):
            client.advance(0.05)
    client.close()
    assert client.stop_confirmed is False
    assert client.commands_sent()[-1].kind == "failsafe" and not client.commands_sent()[-1].ok


def test_sigterm_to_a_client_program_stops_the_robot_like_ctrl_c():
    with TwinServer(camera=False) as srv:
        code = textwrap.dedent(f"""
            import numpy as np, sys
            from twin.hardware.client import RobotinoClient
            with RobotinoClient({srv.url!r}) as c:
                print("driving", flush=True)
                while True:
                    c.command(np.array([0.2, 0.0, 0.0]))
                    c.advance(0.05)
        """)
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)  # fmt: skip
        try:
            assert proc.stdout.readline().strip() == "driving"
            time.sleep(0.8)
            assert srv.state().command[0] == pytest.approx(0.2)
            proc.terminate()
            proc.communicate(timeout=10)
            t_exit = time.perf_counter()
        finally:
            proc.kill()
        time.sleep(0.05)
        assert srv.state().command == (0.0, 0.0, 0.0)
        assert srv.last_command_time < t_exit  # the zero came from the client before it exited
        assert srv.stats().watchdog_stops == 0


def test_client_memory_is_bounded(monkeypatch):
    monkeypatch.setattr(client_mod, "RING", 50)
    with TwinServer(camera=False) as srv, RobotinoClient(srv.url, odometry_rate=100.0) as client:
        for _ in range(30):  # 1.5 s at 100 Hz: about 150 readings, 30+ commands
            client.command(np.zeros(3))
            client.advance(0.05)
        counts = client.counts
        assert counts["samples"] > 100
        assert len(client.samples()) == 50 and len(client.commands_sent()) <= 50
        drained = client.drain_samples()
        assert len(drained) == 50 and counts["dropped_samples"] >= counts["samples"] - 50 - 2
        assert len(client.drain_samples()) < 10  # drained: only what arrived since


def _run_on_a_starved_served_twin(stall: float) -> tuple[RobotinoClient, float]:
    """3 s at 0.3 m/s against a served twin whose physics thread stops for ``stall`` [s] every 0.6 s of
    steps (a host too busy to run it) and then catches up, as a starved `twin serve` does; returns the
    closed client and the largest state age the twin stated."""
    steps = [0]

    def starve(twin: object) -> None:
        steps[0] += 1
        if steps[0] % 60 == 0:
            time.sleep(stall)
        return None

    with TwinServer(camera=False, scan_provider=starve) as srv, RobotinoClient(srv.url) as client:
        try:
            for _ in range(60):
                client.command(np.array([0.3, 0.0, 0.0]))
                client.advance(0.05)
        except RobotFault:
            pass
        ages = [s.age for s in client.samples()]
    return client, max(ages)


def test_a_served_twin_behind_real_time_is_late_not_implausible(monkeypatch):
    """The served twin says how old its state is (`protocol.STATE_AGE`); the motion check judges each
    reading at the time it describes, so a physics thread stalled 0.3 s (its odometry stands still while
    the commands say 9 cm) is no alarm; a client blind to the header alarms on the same stalls."""
    client, age = _run_on_a_starved_served_twin(0.3)
    assert age > 0.2  # the stalls happened and were stated (0.3 s less the answering's own delay)
    assert client.fault is None, client.fault
    monkeypatch.setattr(client_mod.protocol, "parse_state_age", lambda value: 0.0)
    blind, _ = _run_on_a_starved_served_twin(0.3)
    assert blind.fault is not None and blind.fault.kind == "implausible", blind.fault


def test_the_state_age_header_is_parsed_or_refused():
    from twin.hardware.protocol import ProtocolError, parse_state_age

    assert parse_state_age(None) == 0.0 and parse_state_age("0.25") == 0.25
    for bad, kind in (("soon", "malformed"), ("nan", "not_finite"), ("-0.1", "shape"), ("2.5", "shape")):
        with pytest.raises(ProtocolError) as e:
            parse_state_age(bad)
        assert e.value.kind == kind and "X-Twin-State-Age" in str(e.value)
