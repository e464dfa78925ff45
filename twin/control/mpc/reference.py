"""A fully converged nonlinear MPC (CasADi + IPOPT, the optional ``casadi`` extra): the reference that
measures the RTI's suboptimality (:mod:`twin.control.mpc.nonlinear`).

The same problem as the ``nmpc`` controller: the exact arc kinematics, Eq. 12's cost, the input box, the
Δu rows and the position box (no wheel rows or half-planes), solved to IPOPT's convergence every step,
warm-started from the previous solution shifted by one step. Not a controller of the loop (no fallback,
tens of ms per solve): ``twin.control.mpc.make_mpc`` does not offer it.
"""

from __future__ import annotations

import time

import numpy as np

from twin.control.mpc.config import MPCConfig
from twin.control.mpc.contract import MPCResult
from twin.control.mpc.problem import unwrap_reference
from twin.control.qp import arc_rollout


class IpoptMPC:
    """The converged reference (module docstring); ``solve`` as the contract's (a plan, never applied
    by the loop). Raises ImportError without casadi."""

    name = "ipopt"

    def __init__(self, config: MPCConfig, tol: float = 1e-8) -> None:
        import casadi as ca

        self.config = config
        hp, ts = config.horizon, config.ts
        opti = ca.Opti()
        x = opti.variable(3, hp + 1)
        u = opti.variable(3, hp)
        self._x0 = opti.parameter(3)
        self._ref = opti.parameter(3, hp)
        self._up = opti.parameter(3)
        q = np.array(config.q)
        r = np.array(config.r)
        cost = 0
        opti.subject_to(x[:, 0] == self._x0)
        for i in range(hp):
            w = u[2, i]
            a = 0.5 * ts * w
            s = ca.if_else(ca.fabs(a) < 1e-6, 1 - a * a / 6, ca.sin(a) / a)
            phi = x[2, i] + a
            g = ts * s
            opti.subject_to(x[0, i + 1] == x[0, i] + g * (ca.cos(phi) * u[0, i] - ca.sin(phi) * u[1, i]))
            opti.subject_to(x[1, i + 1] == x[1, i] + g * (ca.sin(phi) * u[0, i] + ca.cos(phi) * u[1, i]))
            opti.subject_to(x[2, i + 1] == x[2, i] + ts * w)
            e = x[:, i + 1] - self._ref[:, i]
            cost += ca.sum1(q * e * e) + ca.sum1(r * u[:, i] * u[:, i])
            opti.subject_to(opti.bounded(np.array(config.u_min), u[:, i], np.array(config.u_max)))
            prev = self._up if i == 0 else u[:, i - 1]
            opti.subject_to(opti.bounded(np.array(config.du_min), u[:, i] - prev, np.array(config.du_max)))
            opti.subject_to(opti.bounded(np.array(config.x_min), x[:2, i + 1], np.array(config.x_max)))
        opti.minimize(cost)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": tol, "sb": "yes"})
        self._opti, self._xv, self._uv = opti, x, u
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        self._last = None

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> MPCResult:
        t0 = time.perf_counter()
        opti, hp, ts = self._opti, self.config.horizon, self.config.ts
        x0 = np.asarray(x0, dtype=float)
        ref = unwrap_reference(float(x0[2]), x_ref)
        opti.set_value(self._x0, x0)
        opti.set_value(self._ref, ref.T)
        opti.set_value(self._up, np.asarray(u_prev, dtype=float))
        u_init = np.tile(np.asarray(u_prev, dtype=float), (hp, 1))
        if self._last is not None:
            u_init = np.vstack([self._last[1:], self._last[-1:]])
        opti.set_initial(self._uv, u_init.T)
        opti.set_initial(self._xv, arc_rollout(x0, u_init, ts).T)
        try:
            sol = opti.solve()
            solved, status = True, "solved"
            u_plan = np.array(sol.value(self._uv)).reshape(3, hp).T
            pred = np.array(sol.value(self._xv)).reshape(3, hp + 1).T
            cost = float(sol.value(opti.f))
            iters = int(sol.stats().get("iter_count", 0))
        except RuntimeError as e:
            solved, status = False, f"ipopt: {e}"
            u_plan = np.zeros((hp, 3))
            pred = arc_rollout(x0, u_plan, ts)
            cost, iters = float("nan"), 0
        if solved:
            self._last = u_plan
        return MPCResult(
            u=u_plan[0].copy(),
            u_plan=u_plan,
            predicted=pred,
            status=status,
            solved=solved,
            mode="solved" if solved else "stopping",
            solve_time=time.perf_counter() - t0,
            iterations=iters,
            cost=cost,
            solver_time=time.perf_counter() - t0,
            defect=0.0,
        )
