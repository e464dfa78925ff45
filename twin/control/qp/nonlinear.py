"""The exact kinematics (paper Eq. 11 held over a step) and their linearisation as QP rows, for the RTI-SQP.

Eq. 11's continuous form, ``ṗ = R(θ) v``, ``θ̇ = ω``, with the local twist u = (vx, vy, ω) held over a step
of Ts (a zero-order hold, as the MPC commands it), integrates exactly to an arc::

    θ⁺ = θ + Ts ω,   p⁺ = p + Ts sinc(a) R(θ + a) v,   a = Ts ω / 2,  sinc(a) = sin a / a

(:func:`arc_step`; the LPV-MPC's midpoint schedule is this without the ``sinc`` factor and with θ fixed
from the last plan). :class:`LinearisedDynamics` holds, per step i, the rows of its first-order expansion
about a point (x̄_i, ū_i)::

    x(i+1) − A_i x(i) − B_i u(i) = f(x̄_i, ū_i) − A_i x̄_i − B_i ū_i,   A_i = ∂f/∂x,  B_i = ∂f/∂u

with ``x(0) = x0`` in the first rows' bounds. ``A_i`` differs from I only by ∂p⁺/∂θ (2 entries), ``B_i``
has 6 varying entries and a constant ``Ts`` on ω; all of them are reserved, so a new linearisation point
changes only ``A``'s values and the rows' bounds (the pattern is fixed, OSQP is set up once).
"""

from __future__ import annotations

import numpy as np

from twin.control.qp.base import NU, NX, ConstraintFamily, Entries, Variables

_SMALL = 1e-4  # |a| below which sinc and its derivative use their Taylor series (error < 1e-17)


def _sinc(a: np.ndarray, derivative: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """``sin a / a`` and its derivative ``d/da`` (both elementwise, exact through a = 0; the derivative
    only when ``derivative``, else None)."""
    a = np.asarray(a, dtype=float)
    small = np.abs(a) < _SMALL
    if not np.count_nonzero(small):  # the usual case: the same numbers without the series and the selects
        sn = np.sin(a)
        return sn / a, ((a * np.cos(a) - sn) / (a * a) if derivative else None)
    safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a * a / 6.0, np.sin(safe) / safe)
    if not derivative:
        return s, None
    ds = np.where(small, -a / 3.0 + a**3 / 30.0, (safe * np.cos(safe) - np.sin(safe)) / (safe * safe))
    return s, ds


def arc_rollout(x0: np.ndarray, u_plan: np.ndarray, ts: float) -> np.ndarray:
    """States (N+1, 3) [m, m, rad] of the exact kinematics (module docstring) along ``u_plan`` (N, 3) from
    ``x0``, each twist held for ``ts`` [s]."""
    return _arc(x0, np.asarray(u_plan, dtype=float), ts)[0]


def _arc(
    x0: np.ndarray, u: np.ndarray, ts: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`arc_rollout`'s states and the per-step numbers the linearisation shares: ``(states, a = Ts ω
    / 2, g = Ts sinc a, cos φ, sin φ, R(φ) v as m0, m1)`` with φ = θ + a."""
    n = len(u)
    out = np.empty((n + 1, NX))
    out[0] = x0
    dth = ts * u[:, 2]
    theta = out[:, 2]  # θ(0..N), written in place
    theta[0] = x0[2]
    np.add.accumulate(dth, out=theta[1:])  # np.cumsum's ufunc
    theta[1:] += x0[2]
    half = 0.5 * dth
    s, _ = _sinc(half, derivative=False)
    phi = theta[:-1] + half
    g = ts * s
    c, sn = np.cos(phi), np.sin(phi)
    vx, vy = u[:, 0], u[:, 1]
    m0 = c * vx - sn * vy
    m1 = sn * vx + c * vy
    d = np.empty((n, 2))
    np.multiply(g, m0, out=d[:, 0])
    np.multiply(g, m1, out=d[:, 1])
    p = out[1:, :2]
    np.add.accumulate(d, axis=0, out=p)  # each column's running sum, in order
    p += x0[:2]
    return out, half, g, c, sn, m0, m1


def arc_step(x: np.ndarray, u: np.ndarray, ts: float) -> np.ndarray:
    """One exact step (3,) from state ``x`` (3,) under twist ``u`` (3,) held for ``ts`` [s]."""
    return arc_rollout(np.asarray(x, dtype=float), np.asarray(u, dtype=float)[None, :], ts)[1]


class LinearisedDynamics(ConstraintFamily):
    """The exact kinematics linearised about a point per step (module docstring), 3 Hp equality rows.

    Args:
        ts: MPC period Ts in [s].
        name: Family name (``"dynamics"``: it takes the place of :class:`twin.control.qp.Dynamics`).
    """

    def __init__(self, ts: float, name: str = "dynamics") -> None:
        super().__init__(name)
        self.ts = float(ts)
        self.lag = 0.0  # no actuator-lag model (the controller refuses actuator_tau > 0)

    def size(self, var: Variables) -> int:
        return NX * var.horizon

    def entries(self, var: Variables) -> Entries:
        hp = var.horizon
        ustart = var.inputs.start
        rows: list[int] = []
        cols: list[int] = []
        vals: list[float] = []
        b_res: list[int] = []
        a_res: list[int] = []
        for i in range(hp):
            r0 = NX * i
            for j in range(NX):
                rows.append(r0 + j)
                cols.append(NX * i + j)
                vals.append(1.0)  # x(i+1)
            if i > 0:
                prev = NX * (i - 1)
                for j in range(NX):
                    rows.append(r0 + j)
                    cols.append(prev + j)
                    vals.append(-1.0)  # -x(i) (the identity part of A_i)
                for j in range(2):
                    a_res.append(len(vals))
                    rows.append(r0 + j)
                    cols.append(prev + 2)  # -∂p⁺/∂θ on θ(i)
                    vals.append(0.0)
            for j in range(2):
                for c in range(NU):
                    b_res.append(len(vals))
                    rows.append(r0 + j)
                    cols.append(ustart + NU * i + c)
                    vals.append(0.0)
            rows.append(r0 + 2)
            cols.append(ustart + NU * i + 2)
            vals.append(-self.ts)  # θ⁺ = θ + Ts ω
        return Entries.of(rows, cols, vals, b_res + a_res)

    def initial_bounds(self, var: Variables) -> tuple[np.ndarray, np.ndarray]:
        zero = np.zeros(self.size(var))
        return zero, zero.copy()

    def linearise(self, x0: np.ndarray, u_bar: np.ndarray) -> np.ndarray:
        """Rows about the exact rollout of ``u_bar`` (Hp, 3) from ``x0`` (3,) (single shooting: the point's
        states are consistent with its inputs); returns that rollout (Hp+1, 3) [m, m, rad]."""
        ts = self.ts
        u_bar = np.asarray(u_bar, dtype=float)
        x_bar, half, g, c, sn, m0, m1 = _arc(x0, u_bar, ts)
        th = x_bar[:-1, 2]
        vx, vy, w = u_bar[:, 0], u_bar[:, 1], u_bar[:, 2]
        a = 0.5 * ts * w
        s, ds = _sinc(a)
        if a.tobytes() != half.tobytes():
            # (Ts / 2) ω and (Ts ω) / 2 differ only where Ts ω is subnormal; then this point's own numbers
            g = ts * s
            phi = th + a
            c, sn = np.cos(phi), np.sin(phi)
            m0 = c * vx - sn * vy  # R(φ) v
            m1 = sn * vx + c * vy
        ng = -g
        dg = 0.5 * ts * ts * ds  # d(Ts sinc a)/dω
        h = 0.5 * ts * g
        dw0 = dg * m0 - h * m1  # ∂p⁺/∂ω
        dw1 = dg * m1 + h * m0
        gm1 = g * m1
        ngm0 = ng * m0
        b = self.block
        hp = len(u_bar)
        v = b.values
        bv = v[: 6 * hp].reshape(hp, 6)
        ngc = ng * c
        bv[:, 0] = ngc
        bv[:, 1] = g * sn
        np.negative(dw0, out=bv[:, 2])
        bv[:, 3] = ng * sn
        bv[:, 4] = ngc
        np.negative(dw1, out=bv[:, 5])
        av = v[6 * hp :].reshape(hp - 1, 2)
        av[:, 0] = gm1[1:]  # -∂x⁺/∂θ = g m1
        av[:, 1] = ngm0[1:]  # -∂y⁺/∂θ = -g m0
        b.touch()
        # c_i = f(x̄_i, ū_i) - A_i x̄_i - B_i ū_i; with x̄_{i+1} = f(x̄_i, ū_i) only the θ and ω terms remain
        dw0w = dw0 * w
        dw1w = dw1 * w
        rhs = b.lo.reshape(hp, NX)
        np.subtract(gm1 * th, dw0w, out=rhs[:, 0])
        np.subtract(ngm0 * th, dw1w, out=rhs[:, 1])
        rhs[:, 2] = 0.0
        # step 0: x(0) = x0 is data, A_0 x0 joins the right-hand side (x0 + (-dw0 w, -dw1 w, 0))
        e0, e1, e2 = np.asarray(x0, dtype=float).tolist()
        rhs[0] = (e0 - float(dw0w[0]), e1 - float(dw1w[0]), e2 + 0.0)
        b.hi[:] = b.lo
        return x_bar
