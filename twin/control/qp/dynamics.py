"""Dynamics equality rows (paper Eq. 11): ``x(i+1) - x(i) - Ts B(θ_i) u(i) = 0``, 3 Hp rows.

``x(0) = x0`` moves into the first rows' bounds. ``B(θ) = R(θ)`` (``twin.kinematics.rotation``). Every
entry of every ``B(θ_i)`` block is a structural nonzero of ``A`` even where its value is 0 (θ = 0 gives
sin θ = 0, which scipy would drop), so a new schedule only changes ``A``'s values.

Actuator lag (optional, τ > 0, beyond the paper): when the robot reaches a commanded twist through a
first-order lag, a step's motion is ``(Ts - β) u(i) + β u(i-1)`` instead of ``Ts u(i)``, with
``β = τ (1 - e^(-Ts/τ))`` (exact for τ ≪ Ts, where the twist settles within a step). The rows then also hold
``-β B(θ_i)`` blocks on u(i-1), and ``β B u_prev`` moves into the first rows' bounds. With τ = 0 the model is
the paper's Eq. 11.
"""

from __future__ import annotations

import math

import numpy as np

from twin.control.qp.base import NU, NX, ConstraintFamily, Entries, Variables
from twin.kinematics import rotation

# (row, col, cos-coefficient, sin-coefficient, constant) of -R(θ) inside one 3×3 block; the value of each
# entry is (cc·cos θ + sc·sin θ + k) times the step's share of Ts. The two cos kinds first, then the two sin
# kinds: the LPV-MPC writes the four changing kinds with one multiply (twin.control.mpc.lpv).
_B_ENTRIES = (
    (0, 0, -1.0, 0.0, 0.0),
    (1, 1, -1.0, 0.0, 0.0),
    (0, 1, 0.0, 1.0, 0.0),
    (1, 0, 0.0, -1.0, 0.0),
    (2, 2, 0.0, 0.0, -1.0),
)
_COEF = np.array([e[2:] for e in _B_ENTRIES])  # (5, 3): cos, sin, const coefficients


def lag_share(ts: float, tau: float) -> float:
    """β = τ (1 - e^(-Ts/τ)) in [s]: the part of a step's duration ``ts`` [s] still driven by the previous
    command under a first-order lag of time constant ``tau`` [s] (0 for no lag)."""
    return 0.0 if tau <= 0.0 else tau * (1.0 - math.exp(-ts / tau))


class Dynamics(ConstraintFamily):
    """Eq. 11 as 3 Hp equality rows; the schedule θ_i is the only thing that changes ``A``.

    Args:
        ts: MPC period Ts in [s].
        tau: Actuator lag time constant in [s] (0 = none).
        name: Family name.
    """

    def __init__(self, ts: float, tau: float = 0.0, name: str = "dynamics") -> None:
        super().__init__(name)
        self.ts = float(ts)
        self.lag = lag_share(ts, tau)
        """β in [s] (0 without the lag model)."""

    def size(self, var: Variables) -> int:
        return NX * var.horizon

    def entries(self, var: Variables) -> Entries:
        hp = var.horizon
        rows: list[int] = []
        cols: list[int] = []
        vals: list[float] = []
        ustart = var.inputs.start
        main = [[] for _ in _B_ENTRIES]  # reserved positions, entry kind by kind (see b_values)
        lagged = [[] for _ in _B_ENTRIES]
        init = self.b_values(np.zeros(hp))
        for i in range(hp):
            for j in range(NX):
                rows.append(NX * i + j)
                cols.append(NX * i + j)
                vals.append(1.0)  # x(i+1)
                if i > 0:
                    rows.append(NX * i + j)
                    cols.append(NX * (i - 1) + j)
                    vals.append(-1.0)  # -x(i)
            for e, (r, c, *_) in enumerate(_B_ENTRIES):
                main[e].append(len(vals))
                rows.append(NX * i + r)
                cols.append(ustart + NU * i + c)
                vals.append(0.0)
                if self.lag > 0.0 and i > 0:
                    lagged[e].append(len(vals))
                    rows.append(NX * i + r)
                    cols.append(ustart + NU * (i - 1) + c)
                    vals.append(0.0)
        reserved = [k for kind in (*main, *lagged) for k in kind]  # b_values' order
        vals_a = np.array(vals)
        vals_a[reserved] = init
        return Entries.of(rows, cols, vals_a.tolist(), reserved)

    def initial_bounds(self, var: Variables) -> tuple[np.ndarray, np.ndarray]:
        zero = np.zeros(self.size(var))
        return zero, zero.copy()

    def b_values(self, theta: np.ndarray) -> np.ndarray:
        """Values of the reserved ``-(Ts - β) B(θ_i)`` (then ``-β B(θ_i)``, i ≥ 1) entries for the schedule
        ``theta`` (Hp,) in [rad], entry kind by kind (the five of :data:`_B_ENTRIES`, each over the steps, so
        the LPV-MPC writes each kind with one contiguous ufunc): (5·Hp,), or (5·Hp + 5·(Hp-1),) with the lag
        model."""
        th = np.asarray(theta, dtype=float)[:, None]
        block = np.cos(th) * _COEF[:, 0] + np.sin(th) * _COEF[:, 1] + _COEF[:, 2]  # (Hp, 5)
        main = (self.ts - self.lag) * block.T.reshape(-1)
        if self.lag == 0.0:
            return main
        return np.concatenate([main, self.lag * block[1:].T.reshape(-1)])

    # -- per step -----------------------------------------------------------------------------------------
    def set_schedule(self, theta: np.ndarray) -> None:
        """Evaluate ``B(θ_i)`` at ``theta`` (Hp,) in [rad] (changes ``A``'s values)."""
        b = self.block
        if self.lag == 0.0:
            # b_values without temporaries, written in place (the same numbers: the coefficients are
            # ±1 or 0, and negation is exact)
            v = b.values.reshape(len(_B_ENTRIES), -1)
            ts = self.ts
            np.multiply(np.cos(theta), -ts, out=v[0])
            v[1] = v[0]
            np.multiply(np.sin(theta), ts, out=v[2])
            np.negative(v[2], out=v[3])
            v[4] = -ts
        else:
            b.values[:] = self.b_values(theta)
        b.touch()

    def set_start(self, x0: np.ndarray, u_prev: np.ndarray, theta_prev: float | None = None) -> None:
        """``x(0) = x0`` (3,) [m, m, rad]; with the lag model, the motion still owed to the last command
        ``u_prev`` (3,) [m/s, m/s, rad/s] at B(``theta_prev``) [rad] (default ``x0[2]``)."""
        start = x0
        if self.lag > 0.0:
            th = float(x0[2]) if theta_prev is None else float(theta_prev)
            start = x0 + self.lag * (rotation(th) @ u_prev)
        b = self.block
        b.lo[0:NX] = start
        b.hi[0:NX] = start


def rollout(x0: np.ndarray, u_plan: np.ndarray, ts: float, midpoint: bool = True) -> np.ndarray:
    """States (N+1, 3) of Eq. 11 along ``u_plan`` (N, 3) from ``x0``, ``ts`` in [s]; B(θ) at each step's
    mid-orientation (``midpoint``) or at its start."""
    out = np.empty((len(u_plan) + 1, NX))
    out[0] = x0
    for i, u in enumerate(np.asarray(u_plan, dtype=float)):
        th = out[i, 2] + (0.5 * ts * u[2] if midpoint else 0.0)
        out[i + 1] = out[i] + ts * rotation(th) @ u
    return out
