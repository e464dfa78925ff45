"""The two scheduling variants of the MPC (see :mod:`twin.control.mpc.core`): LPV and nominal."""

from __future__ import annotations

import numpy as np

from twin.control.mpc.core import _MPC, _toward_zero


class LPVMPC(_MPC):
    """LPV-MPC: B(θ) scheduled along the predicted orientation, re-linearised every step; tracks θ."""

    name = "lpv"
    track_theta = True

    def _reset_schedule(self) -> None:
        hp = self.config.horizon
        self._nodes = np.empty(hp + 1)
        self._dtheta = np.empty(hp)
        self._fast = None
        if self.problem.dynamics.lag == 0.0:
            # Views of every vector a step writes, taken once, and constant arrays in place of Python
            # scalars (a ufunc converts a Python float on every call): the step then costs a score of ufunc
            # calls (the Python around OSQP is the solve time at short horizons).
            p = self.problem
            ts = self.config.ts
            cost, dyn, rates = p.cost, p.dynamics.block, p.rates.block
            trig = np.empty((4, hp))  # cos θ_i, cos θ_i, sin θ_i, sin θ_i
            w = np.empty(hp + 1)  # Ts ω of the previous plan, its last step repeated
            self._fast = (
                cost.q[cost.var.states],
                cost._weights,
                dyn.lo[0:3],
                dyn.hi[0:3],
                rates.lo[0:3],
                rates.hi[0:3],
                self._du_min,
                self._du_max,
                # entry kind by kind (Dynamics.b_values): -cos, -cos, sin, -sin: the changing kinds
                dyn.values.reshape(5, hp)[0:4],
                trig,
                trig[0],
                trig[1],
                trig[2],
                trig[3],
                np.repeat(np.array([[-ts], [-ts], [ts], [-ts]]), hp, axis=1),
                np.empty(hp),  # θ_i
                np.empty(hp),  # ½ Ts ω (scratch)
                np.empty(()),  # θ0
                np.full(hp, ts),
                np.full(hp, 0.5),
                w,
                w[:hp],
                w[1:],
                hp,
                dyn,
            )

    def _load(self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray) -> None:
        f = self._fast
        if f is None:
            return super()._load(x0, ref, u_prev)
        (q_states, weights, d_lo, d_hi, r_lo, r_hi, du_min, du_max, kinds, trig, cos0, cos1, sin0, sin1,
         scale, theta, tmp, th0, ts, half, w, w_head, dth, hp, dyn) = f  # fmt: skip
        np.multiply(weights, ref.ravel(), out=q_states)
        d_lo[:] = x0
        d_hi[:] = x0
        np.add(du_min, u_prev, out=r_lo)
        np.add(du_max, u_prev, out=r_hi)
        th0[()] = x0[2]
        plan = self._last_u_plan
        if plan is None:
            if self._midpoint:
                np.add(ref[:-1, 2], ref[1:, 2], out=theta[1:])
                theta[1:] *= 0.5
                theta[0] = 0.5 * (float(th0) + ref[0, 2])
            else:
                theta[0] = th0
                theta[1:] = ref[:-1, 2]
        else:
            # The previous plan's ω shifted by one step, rolled from the current θ (θ is exactly linear):
            # dth = Ts ω(1..Hp-1|k-1), Ts ω(Hp-1|k-1)
            np.multiply(plan[:, 2], ts, out=w_head)
            w[hp] = w[hp - 1]
            np.add.accumulate(dth, out=theta)  # θ at each step's end, less θ0 (np.cumsum's ufunc)
            if self._midpoint:
                np.multiply(dth, half, out=tmp)
                np.subtract(theta, tmp, out=theta)
            else:
                np.subtract(theta, dth, out=theta)
            np.add(theta, th0, out=theta)
        np.cos(theta, out=cos0)
        np.sin(theta, out=sin0)
        cos1[:] = cos0
        sin1[:] = sin0
        # -Ts cos θ twice, Ts sin θ and -Ts sin θ (= -(Ts sin θ) exactly): Dynamics.set_schedule's numbers
        np.multiply(trig, scale, out=kinds)
        dyn.touch()
        return None

    def _schedule(
        self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray, None, float]:
        th0 = float(x0[2])
        nodes = self._nodes
        if self._last_u_plan is None:
            nodes[0] = th0
            nodes[1:] = ref[:, 2]
        else:
            # The previous plan's ω shifted by one step, rolled from the current θ with the same model.
            plan = self._last_u_plan
            lag = self.problem.dynamics.lag
            ts = self.config.ts
            if lag == 0.0:
                dtheta = self._dtheta
                np.multiply(plan[1:, 2], ts, out=dtheta[:-1])
                dtheta[-1] = ts * plan[-1, 2]
            else:
                w = np.concatenate(([u_prev[2]], plan[1:, 2], plan[-1:, 2]))
                dtheta = (ts - lag) * w[1:] + lag * w[:-1]
            np.cumsum(dtheta, out=nodes[1:])
            nodes[1:] += th0
            nodes[0] = th0
        theta = 0.5 * (nodes[:-1] + nodes[1:]) if self._midpoint else nodes[:-1].copy()
        return theta, None, float(x0[2])


class NominalMPC(_MPC):
    """Nominal linear MPC: θ frozen at θ0 (its first solve's estimate), ω held at 0, θ not tracked."""

    name = "nominal"
    track_theta = False

    def _reset_schedule(self) -> None:
        self.theta0: float | None = None

    def _schedule(
        self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray, float]:
        hp = self.config.horizon
        theta = None
        if self.theta0 is None:
            self.theta0 = float(x0[2])
            theta = np.full(hp, self.theta0)
        # ω is 0; if the last command turned, ramp it to 0 within the Δu limits.
        omega = np.zeros(hp)
        if u_prev[2] != 0.0:
            omega = _toward_zero(np.array([0.0, 0.0, u_prev[2]]), self._du_min, self._du_max, hp)[:, 2]
        return theta, omega, self.theta0
