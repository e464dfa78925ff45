"""The MPC's quadratic program as composable constraint families (paper Eqs. 11-12), built apart from solving.

A :class:`QPProblem` stacks a :class:`TrackingCost` and a list of :class:`ConstraintFamily` objects into one
QP ``min ½ zᵀPz + qᵀz  s.t.  l ≤ Az ≤ u`` with a fixed sparsity pattern. Families in this package, one per
module:

- :class:`Dynamics` (``dynamics.py``): Eq. 11 equality rows, B(θ_i) values per step;
- :class:`InputBounds` (``inputs.py``): ``u_min ≤ u(i) ≤ u_max`` (and the nominal MPC's pinned ω);
- :class:`RateBounds` (``rates.py``): ``Δu_min ≤ u(i) - u(i-1) ≤ Δu_max``, ``u(-1) = u_prev``;
- :class:`PositionBox` (``box.py``): ``lower(i) ≤ (x, y)(i) ≤ upper(i)``;
- :class:`WheelSpeedLimits` (``wheels.py``): ``|J_w u(i)| ≤ v_w`` per wheel, limits changed at run time;
- :class:`HalfPlanes` (``halfplanes.py``): ``n_j · (x, y)(i) ≤ d_j`` in a fixed number of slots;
- :class:`LinearRows` (``linear.py``): general per-step rows ``lower ≤ M v(i) ≤ upper`` on u, x or (x, y);
- :class:`LinearisedDynamics` (``nonlinear.py``): the exact arc kinematics linearised per step (the RTI).

A new family is a subclass of :class:`ConstraintFamily` (see ``base.py``); adding one touches no other file.
"""

from twin.control.qp.base import NP, NU, NX, OSQP_INF, ConstraintFamily, Entries, RowBlock, Variables
from twin.control.qp.box import PositionBox
from twin.control.qp.cost import TrackingCost
from twin.control.qp.dynamics import Dynamics, lag_share, rollout
from twin.control.qp.halfplanes import HalfPlanes
from twin.control.qp.inputs import InputBounds
from twin.control.qp.linear import LinearRows
from twin.control.qp.nonlinear import LinearisedDynamics, arc_rollout, arc_step
from twin.control.qp.problem import QP, QPLayout, QPProblem
from twin.control.qp.rates import RateBounds
from twin.control.qp.wheels import WheelSpeedLimits

__all__ = [
    "NP",
    "NU",
    "NX",
    "OSQP_INF",
    "QP",
    "ConstraintFamily",
    "Dynamics",
    "Entries",
    "HalfPlanes",
    "InputBounds",
    "LinearRows",
    "LinearisedDynamics",
    "PositionBox",
    "QPLayout",
    "QPProblem",
    "RateBounds",
    "RowBlock",
    "TrackingCost",
    "Variables",
    "WheelSpeedLimits",
    "arc_rollout",
    "arc_step",
    "lag_share",
    "rollout",
]
