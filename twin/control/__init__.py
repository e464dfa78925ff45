"""Motion control layer (paper Fig. 3, High-Level Control): the MPC family on OSQP (nominal, LPV, robust).

``make_mpc(name, MPCConfig(...))`` gives a controller whose ``solve(x0, x_ref, u_prev)`` returns an
:class:`MPCResult`; :func:`build_qp` builds the same QP without a solver (for tests and inspection).
"""

from twin.control.mpc import CONTROLLERS, LPV_SCHEDULES, LPVMPC, MPCConfig, MPCResult, NominalMPC, make_mpc
from twin.control.qp import QP, QPLayout, QPStructure, build_qp, rollout, unwrap_reference
from twin.control.robust import RobustMPC, tightening_margins

__all__ = [
    "CONTROLLERS",
    "LPVMPC",
    "LPV_SCHEDULES",
    "QP",
    "MPCConfig",
    "MPCResult",
    "NominalMPC",
    "QPLayout",
    "QPStructure",
    "RobustMPC",
    "build_qp",
    "make_mpc",
    "rollout",
    "tightening_margins",
    "unwrap_reference",
]
