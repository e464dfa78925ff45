"""Test-session setup."""

import os
import signal

import pytest

# MuJoCo picks its OpenGL backend when it is first imported: the camera tests render in this process,
# headless through Mesa's EGL (as .ci/run sets it), so it must be chosen before any test imports mujoco
os.environ.setdefault("MUJOCO_GL", "egl")

# A shell starts a background job with SIGINT ignored, and processes inherit that: the Ctrl-C tests' child
# processes would then ignore the interrupt they are sent. Python's own handler is reset to the default at
# exec, so the children take Ctrl-C again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def paper_noise_off(tmp_path_factory):
    """The paper's scenario on the physical twin, injected error off, written to a run folder (one 45-s
    lap): tests/test_loop.py's checks, test_nmpc.py's LPV row and test_energy.py's R = 0 row are its
    figures, so it runs once per session instead of once in each. (the configuration asked for, the run)"""
    from twin.experiments import ExperimentConfig, run_experiment

    cfg = ExperimentConfig().with_overrides({"estimator.noise": 0.0})
    return cfg, run_experiment(cfg, out=tmp_path_factory.mktemp("paper_noise_off"))
