"""`twin serve --robots 3`: each robot in its own process, so a flood on robot 0 leaves robots 1 and 2 on
real time (real HTTP on 127.0.0.1; the flood from `twin.hardware.loadgen` in a process of its own)."""

from __future__ import annotations

import json
import multiprocessing as mp
import re
import subprocess
import sys
import time

import pytest
import requests

from twin.hardware import protocol


def _flood(url: str, duration: float) -> None:
    import os

    from twin.hardware.loadgen import run_load

    # the flood's clients stand for other machines: on these two shared cores they must not take the CPU
    # the served robots need (what is judged is robot 0's serving slowing robots 1 and 2, not this generator)
    os.nice(19)
    run_load(url, clients=0, client_rate=20.0, flood_rate=1000.0, duration=duration)


@pytest.mark.slow
def test_a_flood_on_one_robot_leaves_the_others_on_real_time():
    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "serve", "--port", "0", "--robots", "3", "--duration", "30",
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        urls = re.findall(r"http://127\.0\.0\.1:\d+", proc.stderr.readline())
        assert len(set(urls)) == 3
        for u in urls:
            deadline = time.monotonic() + 60
            while not requests.get(u + protocol.ODOMETRY, timeout=2).ok:
                assert time.monotonic() < deadline
        flood = mp.get_context("spawn").Process(target=_flood, args=(urls[0], 6.0))
        flood.start()
        time.sleep(1.0)  # the flood under way: the next 5 s of steps are the judged window
        time.sleep(5.0)
        during = [requests.get(u + "/twin/status", timeout=5).json() for u in urls]
        flood.join(timeout=30)
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    summary = json.loads(out)
    assert len(set(summary["processes"])) == 3  # three robots, three processes
    # robot 0 was flooded: over 1000 requests in its 6 s (a mirror client sends 70/s; the flood asks for
    # 1000/s, a loaded machine answers fewer)
    assert during[0]["requests"] > 1000, during[0]["requests"]
    for s in during[1:]:
        # the last 5 s of steps (LAG_WINDOW) were all under the flood: the 20 ms. Measured beside
        # four busy loops of other sessions: 11-13 ms with each robot in a session of its own (autogroup),
        # 39-79 ms with the three in one session, 644-795 ms with the three in one process
        assert s["lag_p99"] < 0.020, {k: s[k] for k in ("lag_p99", "wake_p99", "step_time_p99")}
        assert s["watchdog_stops"] == 0
    assert [r["requests"] > 0 for r in summary["robots"]] == [True, True, True]


def _running(pid: int) -> bool:
    """The process exists and is no zombie (Linux's /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_the_robots_processes_end_with_the_server_even_when_it_is_killed():
    """The robots run in sessions of their own (their own CPU share), so no terminal signal reaches them:
    SIGKILL to ``twin serve --robots 2`` must still end both robots' processes."""
    import os
    import signal

    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "serve", "--port", "0", "--robots", "2", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        urls = re.findall(r"http://127\.0\.0\.1:\d+", proc.stderr.readline())
        assert len(set(urls)) == 2 and all(requests.get(u + protocol.ODOMETRY, timeout=5).ok for u in urls)
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            children = [int(p) for p in f.read().split()]
        assert len(children) == 2 and all(os.getsid(c) == c != os.getsid(proc.pid) for c in children)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while any(_running(c) for c in children):
            assert time.monotonic() < deadline, "a robot's process outlived the killed server"
            time.sleep(0.1)
        for u in urls:
            with pytest.raises(requests.ConnectionError):
                requests.get(u + protocol.ODOMETRY, timeout=2)
    finally:
        proc.kill()
        proc.communicate()
