"""The one contract every MPC of the twin implements (nominal, LPV, robust, nonlinear RTI), and its plan.

A controller plans from the estimated state, the reference window and the last command, subject to the
constraint sets it was built with and those handed to it at run time through the same methods whatever the
solver: input box ``u_min ≤ u ≤ u_max`` and rates ``Δu`` (from its :class:`MPCConfig`), the position box,
the wheel rows ``|J_w u| ≤ v_w`` (:meth:`Controller.set_wheel_limits`, :meth:`Controller.lock_wheel`),
half-planes ``n · (x, y) ≤ d`` (:meth:`Controller.set_half_planes`) and general linear rows passed at
construction (:meth:`Controller.set_rows`, :meth:`Controller.set_row_matrix`). The layers above the MPC
(avoidance, fault tolerance) use only this: no QP rows, no solver.

Fail safe: a :class:`Plan` whose ``solved`` is False comes from the fallback (the previous solved plan
shifted, then a controlled stop within Δu), never from an unsolved problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin.control.mpc.config import MPCConfig


@dataclass(frozen=True, slots=True)
class MPCResult:
    """One MPC step's outcome (the contract's plan).

    Attributes:
        u: Command to apply now, local twist (vx, vy, ω) in [m/s, m/s, rad/s], (3,).
        u_plan: Planned inputs u(0..Hp-1|k), (Hp, 3); ``u_plan[0] == u``.
        predicted: Predicted global states x(0..Hp|k) in [m, m, rad], (Hp+1, 3); θ continuous from x0 (the
            states the constraints were imposed on).
        status: The solver's status text, or "shifted" / "stopping" detail in fallback.
        solved: True only when this step's problem was solved.
        mode: "solved", "shifted" or "stopping".
        solve_time: Wall time of this call in [s] (everything: building the data, solver, fallback).
        iterations: Solver iterations of this step (0 when nothing was solved, e.g. non-finite input).
        cost: The plan's cost Σ‖x(i|k) − x_ref(i)‖²_Q + Σ‖u(i|k)‖²_R (Eq. 12, the problem's constant
            included; NaN when not solved).
        solver_time: The solver's own update + solve time in [s] (0 when nothing was solved).
        defect: Largest gap between ``predicted`` and the controller's exact model along ``u_plan``, in [m]
            or [rad] (0 for the linear MPCs, whose prediction is their model; the RTI's linearisation error).
    """

    u: np.ndarray
    u_plan: np.ndarray
    predicted: np.ndarray
    status: str
    solved: bool
    mode: str
    solve_time: float
    iterations: int = 0
    cost: float = float("nan")
    solver_time: float = 0.0
    defect: float = 0.0


Plan = MPCResult
"""The contract's name for a step's outcome."""


@runtime_checkable
class Controller(Protocol):
    """What every MPC offers (module docstring); `twin.control.mpc.make_mpc` builds one by name."""

    name: str
    config: MPCConfig

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the previous plan; ``u_prev`` (3,) seeds the warm start."""

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> MPCResult:
        """One MPC step from the estimate ``x0`` (3,), the references x_ref (Hp, 3) of x(1..Hp|k) and the
        last command ``u_prev`` (3,)."""

    def set_input_weight(self, r: Any) -> None:
        """New input weight R of the cost from the next solve on: a number (R = r I) or diag(R) (3,), ≥ 0, in
        [s²/m², s²/m², s²/rad²] (e.g. from the battery's charge, ``controller.r_schedule``)."""

    @property
    def has_wheel_rows(self) -> bool:
        """True when built with wheel rows (``MPCConfig.wheel_speed_limit > 0``)."""

    @property
    def has_half_planes(self) -> bool:
        """True when built with half-plane slots (``MPCConfig.half_plane_slots > 0``)."""

    @property
    def wheel_limits(self) -> np.ndarray:
        """Current rim-speed limits (Hp, 3) in [m/s] (inf unlimited, 0 locked)."""

    def set_wheel_limits(self, limits: Any) -> None:
        """Rim-speed limits in [m/s]: a number, (3,) or (Hp, 3); 0 = locked, inf = none."""

    def lock_wheel(self, wheel: int) -> None:
        """Plan with wheel ``wheel`` (0..2) at rest."""

    def set_half_planes(self, normals: Any, offsets: Any) -> None:
        """Keep (x, y)(i|k) in ``n_j · p ≤ d_j``: normals (k, 2) or (Hp, k, 2), offsets (k,) or (Hp, k)."""

    def clear_half_planes(self) -> None:
        """Make every half-plane slot unused."""

    def set_rows(self, name: str, lower: Any, upper: Any) -> None:
        """New bounds of the general linear rows ``name`` passed at construction: (r,) or (Hp, r)."""

    def set_row_matrix(self, name: str, matrix: Any) -> None:
        """New matrix of the general linear rows ``name`` (built with ``variable=True``): (r, k) or
        (Hp, r, k)."""
