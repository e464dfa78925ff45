"""The MPC family on OSQP (paper §2.3.1 and §4): settings, the composed QP, the controllers, the factory.

Modules, each depending only on the ones before it: ``config`` (:class:`MPCConfig`), ``problem`` (the
QP from the families of :mod:`twin.control.qp`), ``core`` (solver, status check, fallback, run-time
reconfiguration), ``lpv`` (:class:`LPVMPC`, :class:`NominalMPC`), ``robust`` (:class:`RobustMPC`); this
package's :func:`make_mpc` picks one by name.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "CONTROLLERS": "config",
    "LPV_SCHEDULES": "config",
    "MAX_HALF_PLANE_SLOTS": "config",
    "MAX_HORIZON": "config",
    "MPCConfig": "config",
    "MPCResult": "contract",
    "Plan": "contract",
    "Controller": "contract",
    "LPVMPC": "lpv",
    "NominalMPC": "lpv",
    "MPCProblem": "problem",
    "build_qp": "problem",
    "unwrap_reference": "problem",
    "RobustMPC": "robust",
    "NonlinearMPC": "nonlinear",
    "tightening_margins": "robust",
    "make_mpc": "factory",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    # lazy: importing the settings (config) must not load OSQP and scipy (the CLI's start-up time)
    if name in _WHERE:
        return getattr(importlib.import_module(f"twin.control.mpc.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'twin.control.mpc' has no attribute {name!r}")
