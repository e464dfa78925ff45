"""Test-session setup."""

import os
import signal

# MuJoCo picks its OpenGL backend when it is first imported: the camera tests render in this process,
# headless through Mesa's EGL (as .ci/run sets it), so it must be chosen before any test imports mujoco
os.environ.setdefault("MUJOCO_GL", "egl")

# A shell starts a background job with SIGINT ignored, and processes inherit that: the Ctrl-C tests' child
# processes would then ignore the interrupt they are sent. Python's own handler is reset to the default at
# exec, so the children take Ctrl-C again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
