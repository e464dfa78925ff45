"""The factory: an MPC by name."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twin._validate import choice
from twin.control.mpc.config import CONTROLLERS, MPCConfig
from twin.control.mpc.lpv import LPVMPC, NominalMPC
from twin.control.mpc.nonlinear import NonlinearMPC
from twin.control.mpc.robust import RobustMPC
from twin.control.qp import ConstraintFamily


def make_mpc(
    name: str,
    config: MPCConfig,
    *,
    families: Sequence[ConstraintFamily] = (),
    jacobian: np.ndarray | None = None,
) -> NominalMPC | LPVMPC | NonlinearMPC:
    """The controller called ``name`` (one of :data:`CONTROLLERS`) for ``config``, with optional extra
    constraint ``families`` and the wheel rows' ``jacobian`` J (3, 3) (default the Robotino 4's)."""
    choice("controller", name, CONTROLLERS)
    cls = {"lpv": LPVMPC, "nominal": NominalMPC, "robust": RobustMPC, "nmpc": NonlinearMPC}[name]
    return cls(config, families=families, jacobian=jacobian)
