"""`twin serve --robots N --shared-world`: N robots in one world and one physics, one robot API each, over
real HTTP on 127.0.0.1 (`twin.hardware.server.shared_world_servers`)."""

import itertools
import time

import pytest
import requests

from twin.errors import ConfigError
from twin.hardware.server import shared_world_servers


def _get(s, url, route):
    return s.get(f"{url}{route}", timeout=5).json()


def test_two_served_robots_see_each_other_and_stop_on_their_own():
    servers = shared_world_servers(2)  # robot0 at the origin, robot1 1 m ahead of it, both facing +x
    for srv in servers:
        srv.start()
    a, b = servers
    sa, sb = requests.Session(), requests.Session()
    try:
        assert min(_get(sa, a.url, "/data/distancesensorarray")) > 0.39  # 0.54 m of floor between them
        # drive robot0 toward robot1 (0.3 m/s, a command every 50 ms, within the 200 ms watchdog)
        t_end = time.monotonic() + 10.0
        while _get(sa, a.url, "/data/odometry")[0] < 0.33 and time.monotonic() < t_end:
            sa.put(f"{a.url}/data/omnidrive", json=[0.3, 0.0, 0.0], timeout=5)
            time.sleep(0.05)
        ir_a = _get(sa, a.url, "/data/distancesensorarray")
        ir_b = _get(sb, b.url, "/data/distancesensorarray")
        assert ir_a[0] < 0.3, ir_a  # sensor 1, straight ahead, sees robot1's bumper
        assert min(ir_b[4], ir_b[5]) < 0.3, ir_b  # robot1's sensors at 160 and 200 degrees see robot0
        assert not _get(sa, a.url, "/data/bumper")["value"]
        # robot0's commands stop (its watchdog stops it); robot1 keeps driving sideways on its own
        x0 = _get(sa, a.url, "/data/odometry")[0]
        y1 = _get(sb, b.url, "/data/odometry")[1]
        t_end = time.monotonic() + 1.5
        sent = []
        while time.monotonic() < t_end:
            sent.append(time.monotonic())
            sb.put(f"{b.url}/data/omnidrive", json=[0.0, 0.2, 0.0], timeout=5)
            time.sleep(0.05)
        moved_a = _get(sa, a.url, "/data/odometry")[0] - x0
        moved_b = _get(sb, b.url, "/data/odometry")[1] - y1
        # robot1's watchdog may stop it only where this test itself was late with a command (a loaded
        # machine starves the test's thread: these servers share its process): 0 stops when it never was
        late = sum(t1 - t0 > 0.18 for t0, t1 in itertools.pairwise(sent))
        assert a.stats().watchdog_stops >= 1 and b.stats().watchdog_stops <= late, (late, b.stats())
        assert moved_a < 0.08  # within the watchdog's 0.2 s at 0.3 m/s and the ramp down
        assert moved_b > 0.15  # about 0.2 m/s for 1.5 s
    finally:
        for srv in servers:
            srv.stop()


def test_shared_world_start_poses_are_checked():
    with pytest.raises(ConfigError, match="2 robots need 2 start poses"):
        shared_world_servers(2, start_poses=[(0.0, 0.0, 0.0)])
