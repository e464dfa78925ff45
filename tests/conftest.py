"""Test-session setup."""

import importlib.util
import os
import signal
from pathlib import Path
from typing import Any

import pytest
from fixtures.scheduling import GROUP, RealTimeFirst, lower_priority_off_the_real_time_worker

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
"""Files whose tests drive a robot in real time (served twins, the REST client, mirror runs, live sinks):
with pytest-xdist they run one after another on one worker, at normal priority (`fixtures.scheduling`)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if Path(str(item.fspath)).name in REAL_TIME:
            item.add_marker(pytest.mark.xdist_group(GROUP))


if importlib.util.find_spec("xdist") is not None:  # (a hook xdist does not define would be refused)

    def pytest_configure(config: pytest.Config) -> None:
        lower_priority_off_the_real_time_worker(config)

    def pytest_xdist_make_scheduler(config: pytest.Config, log: Any) -> Any:
        # ``--dist loadgroup`` (pyproject.toml's addopts): the real-time tests first, on one worker
        return RealTimeFirst(config, log) if config.getvalue("dist") == "loadgroup" else None
