"""Nonlinear MPC by real-time iteration (RTI-SQP, as acados' real-time iteration does): ``nmpc``.

The model is the exact kinematics of Eq. 11 with the twist held over each step (the arc of
:mod:`twin.control.qp.nonlinear`), not Eq. 11's frozen-orientation step. Each MPC step solves one QP, the
problem linearised about the previous solution shifted by one step: the inputs ū = u(1..Hp-1|k-1) with
the last one repeated, the states x̄ rolled out exactly from the current estimate along ū (single
shooting, so the point is consistent with x0). On the first step after a reset ū comes from the
reference (each step's twist that the model maps onto the next reference pose, clipped into the input
box and what Δu allows from the last command). One Gauss-Newton SQP
iteration per step: the cost (Eq. 12) is already quadratic, every constraint family is linear in the
decision vector (input box, Δu, position box, wheel rows, half-planes, general rows), so only the
dynamics are linearised; the QP is the LPV-MPC's with :class:`twin.control.qp.LinearisedDynamics` in
place of Eq. 11's rows, set up once, warm-started, updated per step.

Status: a step counts as solved only when OSQP solves its QP (as for the linear MPCs); the plan's
``defect`` is the largest gap between the QP's predicted states and the exact model along the plan (the
linearisation error the next iteration corrects). An unsolved step is never applied: the fallback of
:mod:`twin.control.mpc.core` (shifted plan, then a controlled stop), with the exact model's prediction.
No actuator-lag model (``actuator_tau`` must be 0).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twin.control.mpc.config import MPCConfig
from twin.control.mpc.core import _MPC
from twin.control.mpc.problem import MPCProblem
from twin.control.qp import NU, ConstraintFamily, LinearisedDynamics, arc_rollout
from twin.errors import ConfigError
from twin.kinematics import rotation


def reference_inputs(x0: np.ndarray, ref: np.ndarray, ts: float) -> np.ndarray:
    """Twists (Hp, 3) that take the exact model from ``x0`` through the poses ``ref`` (Hp, 3) (θ
    unwrapped), one per ``ts`` [s]: ω = Δθ / Ts, v = R(θ + a)ᵀ Δp / (Ts sinc a) (module docstring)."""
    prev = np.vstack([x0, ref[:-1]])
    d = ref - prev
    w = d[:, 2] / ts
    a = 0.5 * ts * w
    s = np.sinc(a / np.pi)
    u = np.empty((len(ref), NU))
    for i in range(len(ref)):
        u[i, :2] = rotation(prev[i, 2] + a[i])[:2, :2].T @ d[i, :2] / (ts * s[i])
    u[:, 2] = w
    return u


class NonlinearMPC(_MPC):
    """RTI-SQP nonlinear MPC on the exact kinematics (module docstring); tracks θ."""

    name = "nmpc"
    track_theta = True

    def __init__(
        self,
        config: MPCConfig,
        *,
        families: Sequence[ConstraintFamily] = (),
        jacobian: np.ndarray | None = None,
    ) -> None:
        if isinstance(config, MPCConfig) and config.actuator_tau > 0.0:
            raise ConfigError(
                f"controller.actuator_tau must be 0 for the nmpc controller (it has no lag model), got "
                f"{config.actuator_tau}"
            )
        super().__init__(config, families=families, jacobian=jacobian)

    def _make_problem(self, families: Sequence[ConstraintFamily], jacobian: np.ndarray | None) -> MPCProblem:
        return MPCProblem(
            self.config,
            track_theta=True,
            families=families,
            jacobian=jacobian,
            dynamics=LinearisedDynamics(self.config.ts),
        )

    def _load(self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray) -> None:
        p = self.problem
        plan = self._last_u_plan
        if plan is None:
            # the reference's twists, brought into what the input box and Δu allow from u_prev: far from
            # those the linearisation is too poor (a step to a distant target can make the QP infeasible)
            steps = np.arange(1, self._hp + 1)[:, None]
            lo = np.maximum(self._u_min, u_prev + steps * self._du_min)
            hi = np.minimum(self._u_max, u_prev + steps * self._du_max)
            u_bar = np.minimum(np.maximum(reference_inputs(x0, ref, self.config.ts), lo), hi)
        else:
            u_bar = np.empty_like(plan)
            u_bar[:-1] = plan[1:]
            u_bar[-1] = plan[-1]
        p.cost.set_reference(ref)
        p.rates.set_previous(u_prev)
        p.dynamics.linearise(x0, u_bar)
        return None

    def _defect(self, predicted: np.ndarray, u_plan: np.ndarray) -> float:
        return float(np.abs(arc_rollout(predicted[0], u_plan, self.config.ts) - predicted).max())

    def _fallback_prediction(self, x0: np.ndarray, u_plan: np.ndarray) -> np.ndarray:
        return arc_rollout(x0, u_plan, self.config.ts)
