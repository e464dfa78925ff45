"""Settings of the MPC family (paper §3.2 defaults), validated once on construction."""

from __future__ import annotations

from typing import Any

from twin.estimation.injected import PAPER_ERROR_BOUND
from twin.schema import Section, param

CONTROLLERS = ("lpv", "nominal", "robust", "nmpc")
LPV_SCHEDULES = ("midpoint", "start")

MAX_HALF_PLANE_SLOTS = 64  # a sanity bound: each slot adds Hp rows to every solve
MAX_HORIZON = 200
"""Longest prediction horizon accepted [steps] (the QP grows as 11 Hp rows; 1e9 would exhaust memory)."""
_OSQP_NO_TIME_LIMIT = 1e10  # OSQP 1.x's own default, i.e. no limit


def _triple(value: float) -> tuple[float, float, float]:
    return (value, value, value)


class MPCConfig(Section):
    """Settings of the MPC (paper §3.2 defaults), each declared once with its unit and valid range and
    checked on construction; as the ``[controller]`` table of an experiment, errors name
    ``controller.<field>``.

    Attributes:
        ts: MPC period Ts in [s].
        horizon: Prediction horizon Hp [steps].
        q: Diagonal of the state weight Q for (x, y, θ) in [1/m², 1/m², 1/rad²].
        r: Diagonal of the input weight R for (vx, vy, ω) in [s²/m², s²/m², s²/rad²].
        u_min, u_max: Input bounds (vx, vy, ω) in [m/s, m/s, rad/s].
        du_min, du_max: Bounds of the input change per MPC step in [m/s, m/s, rad/s].
        x_min, x_max: Position bounds (x, y) on x(1..Hp|k) in [m].
        fallback_steps: MPC steps the shifted previous plan may be used after failed solves.
        lpv_schedule: Where the LPV-MPC evaluates B(θ) in each step: "midpoint" or "start".
        actuator_tau: Time constant in [s] of a first-order lag from command to motion that the prediction
            accounts for (0 = the paper's pure kinematic model, see :mod:`twin.control.qp.dynamics`).
        eps_abs, eps_rel: OSQP tolerances.
        max_iter: OSQP iteration limit.
        time_limit: OSQP time limit per solve in [s]; 0 means none.
        check_termination: OSQP checks convergence every this many iterations.
        scaling: OSQP's Ruiz scaling iterations. Off by default: the QP is already well scaled
            (entries 1 and Ts, bounds of order 1) and, measured on the lemniscate loop, scaling made
            every warm-started LPV step slower (benchmarks/bench_mpc.py).
        polishing: Let OSQP polish solutions (slower, more accurate).
        w_bound: Robust MPC only: bound of the model error w per MPC step on (x, y, θ) in [m, m, rad]
            (the zonotope 0 ⊕ diag(w_bound) z, z ∈ [-1, 1]³; see :mod:`twin.control.mpc.robust`).
        e0_bound: Robust MPC only: bound of the estimation error on (x, y, θ) in [m, m, rad]; default the
            paper's injected error (0.05 m, 0.05 m, 2°).
        wheel_speed_limit: Rim-speed limit of every wheel, ``|J_w u(i|k)| ≤ v`` in [m/s] (J: paper Eq. 6):
            0 (default) = no wheel rows in the QP (the paper's QP); > 0 or inf = the QP carries 3 Hp wheel
            rows, which ``set_wheel_limits`` / ``lock_wheel`` change at run time (inf: present, unlimited).
            The Robotino 4's motors allow 3000 rpm / 32 · 2π r / 60 = 0.614 m/s at the rim.
        half_plane_slots: Half-plane slots ``n · (x, y)(i|k) ≤ d`` per predicted step (0 = none); filled at
            run time by ``set_half_planes``, unused slots change nothing.
    """

    PATH = "controller"

    ts: float = param(0.5, unit="s", lo=0.0, hi=10.0, lo_open=True, doc="MPC period Ts")
    horizon: int = param(5, lo=1, hi=MAX_HORIZON, doc="prediction horizon Hp [steps]")
    q: tuple[float, float, float] = param((1.0, 1.0, 1.0), lo=0.0, hi=1e6, doc="diag(Q) on (x, y, θ)")
    r: tuple[float, float, float] = param((0.0, 0.0, 0.0), lo=0.0, hi=1e6, doc="diag(R) on (vx, vy, ω)")
    u_min: tuple[float, float, float] = param(_triple(-0.5), unit="m/s, m/s, rad/s", lo=-100.0, hi=0.0)
    u_max: tuple[float, float, float] = param(
        _triple(0.5), unit="m/s, m/s, rad/s", lo=0.0, hi=100.0, lo_open=True
    )
    du_min: tuple[float, float, float] = param(
        _triple(-0.25), unit="per MPC step", lo=-100.0, hi=0.0, hi_open=True
    )
    du_max: tuple[float, float, float] = param(
        _triple(0.25), unit="per MPC step", lo=0.0, hi=100.0, lo_open=True
    )
    x_min: tuple[float, float] = param((0.0, 0.0), unit="m", lo=-1e3, hi=1e3, doc="position box, lower")
    x_max: tuple[float, float] = param((5.0, 2.0), unit="m", lo=-1e3, hi=1e3, doc="position box, upper")
    fallback_steps: int = param(3, lo=0, hi=100, doc="MPC steps on the shifted plan after a failed solve")
    lpv_schedule: str = param("midpoint", choices=LPV_SCHEDULES, doc="where B(θ) is evaluated in a step")
    actuator_tau: float = param(0.0, unit="s", lo=0.0, hi=1.0, doc="command-to-motion lag in the model")
    eps_abs: float = param(1e-5, lo=0.0, hi=1.0, lo_open=True, doc="OSQP absolute tolerance")
    eps_rel: float = param(1e-5, lo=0.0, hi=1.0, doc="OSQP relative tolerance")
    max_iter: int = param(4000, lo=1, hi=1_000_000, doc="OSQP iteration limit")
    time_limit: float = param(0.0, unit="s", lo=0.0, hi=10.0, doc="OSQP time limit per solve (0: none)")
    check_termination: int = param(10, lo=1, hi=10_000, doc="OSQP convergence check interval")
    scaling: int = param(0, lo=0, hi=100, doc="OSQP Ruiz scaling iterations")
    polishing: bool = param(False, doc="OSQP solution polishing")
    w_bound: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), unit="m, m, rad", lo=0.0, hi=10.0, doc="robust: model error bound per step"
    )
    e0_bound: tuple[float, float, float] = param(
        PAPER_ERROR_BOUND, unit="m, m, rad", lo=0.0, hi=10.0, doc="robust: estimation error bound"
    )
    wheel_speed_limit: float = param(
        0.0,
        unit="m/s",
        lo=0.0,
        hi=100.0,
        allow_inf=True,
        doc="rim-speed rows |J_w u| <= v in the QP (0: none, inf: rows without a limit)",
    )
    half_plane_slots: int = param(0, lo=0, hi=MAX_HALF_PLANE_SLOTS, doc="half-plane slots per step")

    def check(self) -> None:
        for i, axis in enumerate("xy"):
            if not self.x_min[i] < self.x_max[i]:
                self.fail(
                    f"x_min[{i}]",
                    f"must be < {self.path('x_max')}[{i}] ({axis} bounds), "
                    f"got {self.x_min[i]} and {self.x_max[i]}",
                )

    def osqp_settings(self) -> dict[str, Any]:
        """The OSQP settings this config asks for."""
        return {
            "verbose": False,
            "warm_starting": True,
            "polishing": self.polishing,
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "check_termination": self.check_termination,
            "scaling": self.scaling,
            "time_limit": self.time_limit if self.time_limit > 0.0 else _OSQP_NO_TIME_LIMIT,
        }
