"""Test-session setup."""

import os
import signal
from pathlib import Path

import pytest

# MuJoCo picks its OpenGL backend when it is first imported: the camera tests render in this process,
# headless through Mesa's EGL (as .ci/run sets it), so it must be chosen before any test imports mujoco
os.environ.setdefault("MUJOCO_GL", "egl")

# A shell starts a background job with SIGINT ignored, and processes inherit that: the Ctrl-C tests' child
# processes would then ignore the interrupt they are sent. Python's own handler is reset to the default at
# exec, so the children take Ctrl-C again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


REAL_TIME = {
    "test_calibration_mirror.py", "test_client_failsafe.py", "test_drive_cli.py", "test_hardware_client.py",
    "test_live.py", "test_mirror.py", "test_mirror_realtime.py", "test_serve.py", "test_serve_defects.py",
    "test_serve_faults.py", "test_serve_hardening.py", "test_serve_isolation.py", "test_serve_routes.py",
    "test_serve_shared.py",
}  # fmt: skip
"""Files whose tests drive a robot in real time (served twins, the REST client, mirror runs, live sinks)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # With pytest-xdist (``-n 2 --dist loadgroup``, the default addopts) the real-time tests run one after
    # another on one worker, never beside each other, while the other worker takes the CPU-bound rest: each
    # shares the two cores with at most one CPU-bound test (the half speed real-time tests must pass at).
    # Tests that start worker processes of their own (sweeps, campaigns on 2 workers or Dask) would take a
    # real-time test below that; they queue on the same worker.
    for item in items:
        if Path(str(item.fspath)).name in REAL_TIME or item.get_closest_marker("own_processes"):
            item.add_marker(pytest.mark.xdist_group("real_time"))
