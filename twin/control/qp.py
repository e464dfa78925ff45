"""The MPC's quadratic program (paper Eqs. 11-12), built separately from solving it.

Decision vector ``z = [x(1|k), …, x(Hp|k), u(0|k), …, u(Hp-1|k)]`` (``n = 6 Hp``), states global
``(x, y, θ)`` in [m, m, rad], inputs local ``(vx, vy, ω)`` in [m/s, m/s, rad/s]. OSQP form::

    minimise ½ zᵀ P z + qᵀ z   subject to   l ≤ A z ≤ u

with ``P = 2 · blockdiag(Q, …, Q, R, …, R)`` and ``q = -2 Q x_ref(i)`` on the states, i.e. the cost
``Σ_{i=1..Hp} ‖x(i|k) - x_ref(i)‖²_Q + Σ_{i=0..Hp-1} ‖u(i|k)‖²_R`` up to a constant. ``R = 0`` is allowed:
``P`` is then only positive semidefinite, and the QP stays strictly convex in ``u`` as long as ``Q > 0``
because ``x(1..Hp)`` determines ``u(0..Hp-1)`` (``B(θ)`` is invertible). No regularisation is added.

Constraint rows ``m = 11 Hp``, in this order:

1. dynamics, ``3 Hp`` equality rows: ``x(i+1) - x(i) - Ts B(θ_i) u(i) = 0`` (``x(0) = x0`` moved to l/u);
2. input bounds, ``3 Hp`` rows: ``u_min ≤ u(i) ≤ u_max``;
3. input increments, ``3 Hp`` rows: ``Δu_min ≤ u(i) - u(i-1) ≤ Δu_max`` with ``u(-1) = u_prev``;
4. position bounds, ``2 Hp`` rows: ``x_min ≤ (x, y)(i+1) ≤ x_max``.

``B(θ) = R(θ)`` (``twin.kinematics.rotation``). Every entry of every ``B(θ_i)`` block is a structural
nonzero of ``A`` even where its value is 0 (θ = 0 gives sin θ = 0, which scipy would drop), so a new
schedule only changes ``A``'s values: :meth:`QPStructure.a_values` gives them in OSQP's CSC order for
``OSQP.update(Ax=…)``.

Actuator lag (optional, ``MPCConfig.actuator_tau`` = τ > 0, beyond the paper): when the robot reaches a
commanded twist through a first-order lag, a step's motion is ``(Ts - β) u(i) + β u(i-1)`` instead of
``Ts u(i)``, with ``β = τ (1 - e^(-Ts/τ))`` (exact for τ ≪ Ts, where the twist settles within a step). The
dynamics rows then also hold ``-β B(θ_i)`` blocks on u(i-1), and ``β B u_prev`` moves into the first rows'
bounds. With τ = 0 (default) the model is the paper's Eq. 11.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from twin.kinematics import rotation

if TYPE_CHECKING:
    from twin.control.mpc import MPCConfig

NX = 3  # states (x, y, θ)
NU = 3  # inputs (vx, vy, ω)
NP = 2  # bounded position states (x, y)
_TWO_PI = 2.0 * np.pi

# (row, col, cos-coefficient, sin-coefficient, constant) of -Ts·R(θ) inside one 3×3 block; the
# value of each entry is Ts · (cc·cos θ + sc·sin θ + k).
_B_ENTRIES = (
    (0, 0, -1.0, 0.0, 0.0),
    (0, 1, 0.0, 1.0, 0.0),
    (1, 0, 0.0, -1.0, 0.0),
    (1, 1, -1.0, 0.0, 0.0),
    (2, 2, 0.0, 0.0, -1.0),
)


@dataclass(frozen=True)
class QPLayout:
    """Where each variable and each constraint block sits in the QP.

    Attributes:
        horizon: Prediction horizon Hp (number of MPC steps).
        n: Number of decision variables (6 Hp).
        m: Number of constraint rows (11 Hp).
    """

    horizon: int

    @property
    def n(self) -> int:
        return (NX + NU) * self.horizon

    @property
    def m(self) -> int:
        return (NX + 2 * NU + NP) * self.horizon

    def x(self, i: int) -> slice:
        """Columns of the predicted state x(i|k), i in 1..Hp."""
        if not 1 <= i <= self.horizon:
            raise IndexError(f"state index must be in 1..{self.horizon}, got {i}")
        return slice(NX * (i - 1), NX * i)

    def u(self, i: int) -> slice:
        """Columns of the input u(i|k), i in 0..Hp-1."""
        if not 0 <= i < self.horizon:
            raise IndexError(f"input index must be in 0..{self.horizon - 1}, got {i}")
        off = NX * self.horizon
        return slice(off + NU * i, off + NU * (i + 1))

    @property
    def states(self) -> slice:
        """Columns of all predicted states x(1..Hp|k)."""
        return slice(0, NX * self.horizon)

    @property
    def inputs(self) -> slice:
        """Columns of all inputs u(0..Hp-1|k)."""
        return slice(NX * self.horizon, self.n)

    @property
    def dynamics_rows(self) -> slice:
        return slice(0, NX * self.horizon)

    @property
    def input_rows(self) -> slice:
        return slice(NX * self.horizon, (NX + NU) * self.horizon)

    @property
    def increment_rows(self) -> slice:
        return slice((NX + NU) * self.horizon, (NX + 2 * NU) * self.horizon)

    @property
    def position_rows(self) -> slice:
        return slice((NX + 2 * NU) * self.horizon, self.m)


@dataclass(frozen=True)
class QP:
    """One MPC step's QP in OSQP form (``P`` is the full symmetric matrix; OSQP keeps its upper triangle)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray  # noqa: E741 - OSQP's name
    u: np.ndarray
    layout: QPLayout


class QPStructure:
    """The parts of the QP that a config fixes, plus fast per-step fillers for the parts that change.

    Built once per controller; :func:`build_qp` and the controllers use the same fillers, so a test of
    ``build_qp`` checks exactly what the controllers hand to OSQP.

    Args:
        config: The MPC configuration.
        track_theta: Weight the orientation error with ``q[2]`` (LPV) or not (nominal, θ frozen).
    """

    def __init__(self, config: MPCConfig, track_theta: bool = True) -> None:
        hp = config.horizon
        self.config = config
        self.layout = QPLayout(hp)
        lay = self.layout
        q_diag = np.array(config.q, dtype=float)
        if not track_theta:
            q_diag[2] = 0.0
        self.q_diag = q_diag
        self.ts = float(config.ts)
        self.lag = lag_share(config.ts, config.actuator_tau)

        p_diag = 2.0 * np.concatenate([np.tile(q_diag, hp), np.tile(np.array(config.r, dtype=float), hp)])
        # Keep the whole diagonal structural (also zero weights) so P's pattern never depends on Q, R.
        self.P = sp.csc_matrix((p_diag, (np.arange(lay.n), np.arange(lay.n))), shape=(lay.n, lay.n))
        self.P.data[:] = p_diag  # csc_matrix((data, ij)) keeps explicit zeros; make sure of the values

        rows: list[int] = []
        cols: list[int] = []
        vals: list[float] = []
        b_ids = np.empty((hp, len(_B_ENTRIES)), dtype=np.int64)
        lag_ids = np.empty((hp - 1 if self.lag > 0.0 else 0, len(_B_ENTRIES)), dtype=np.int64)

        def add(r: int, c: int, v: float) -> int:
            rows.append(r)
            cols.append(c)
            vals.append(v)
            return len(vals) - 1

        dyn0, inp0, inc0, pos0 = (
            lay.dynamics_rows.start,
            lay.input_rows.start,
            lay.increment_rows.start,
            lay.position_rows.start,
        )
        ustart = lay.inputs.start
        for i in range(hp):
            for j in range(NX):
                add(dyn0 + NX * i + j, NX * i + j, 1.0)  # x(i+1)
                if i > 0:
                    add(dyn0 + NX * i + j, NX * (i - 1) + j, -1.0)  # -x(i)
            for e, (r, c, *_rest) in enumerate(_B_ENTRIES):
                b_ids[i, e] = add(dyn0 + NX * i + r, ustart + NU * i + c, 1.0)  # placeholder, see a_values
                if self.lag > 0.0 and i > 0:
                    lag_ids[i - 1, e] = add(dyn0 + NX * i + r, ustart + NU * (i - 1) + c, 1.0)
            for j in range(NU):
                add(inp0 + NU * i + j, ustart + NU * i + j, 1.0)
                add(inc0 + NU * i + j, ustart + NU * i + j, 1.0)
                if i > 0:
                    add(inc0 + NU * i + j, ustart + NU * (i - 1) + j, -1.0)
            for j in range(NP):
                add(pos0 + NP * i + j, NX * i + j, 1.0)

        # Build the CSC pattern with every entry nonzero (its id + 1), then read where each id landed.
        ids = np.arange(1, len(vals) + 1, dtype=float)
        pattern = sp.csc_matrix((ids, (rows, cols)), shape=(lay.m, lay.n))
        pattern.sort_indices()
        if pattern.nnz != len(vals):
            raise AssertionError("duplicate entries in the MPC constraint matrix")
        position = np.empty(len(vals), dtype=np.int64)
        position[pattern.data.astype(np.int64) - 1] = np.arange(pattern.nnz)
        self._base_values = np.empty(pattern.nnz)
        self._base_values[position] = vals
        # CSC positions of the B entries of u(i), then of u(i-1) (lag model only): (Hp·5 [+ (Hp-1)·5],)
        self.b_index = np.concatenate([position[b_ids].reshape(-1), position[lag_ids].reshape(-1)])
        self._A = pattern
        coef = np.array([e[2:] for e in _B_ENTRIES])  # (5, 3): cos, sin, const coefficients
        self._coef = coef

        # Constant parts of the bounds.
        lo = np.zeros(lay.m)
        hi = np.zeros(lay.m)
        lo[lay.input_rows] = np.tile(config.u_min, hp)
        hi[lay.input_rows] = np.tile(config.u_max, hp)
        lo[lay.increment_rows] = np.tile(config.du_min, hp)
        hi[lay.increment_rows] = np.tile(config.du_max, hp)
        lo[lay.position_rows] = np.tile(config.x_min, hp)
        hi[lay.position_rows] = np.tile(config.x_max, hp)
        self._lo = lo
        self._hi = hi
        self._q_weights = -2.0 * np.tile(q_diag, hp)

    def b_values(self, theta: np.ndarray) -> np.ndarray:
        """Values of the ``-Ts B(θ_i)`` entries for the schedule ``theta`` (Hp,) in [rad], (Hp·5,)."""
        th = np.asarray(theta, dtype=float)[:, None]
        block = np.cos(th) * self._coef[:, 0] + np.sin(th) * self._coef[:, 1] + self._coef[:, 2]
        main = (self.ts - self.lag) * block.reshape(-1)
        if self.lag == 0.0:
            return main
        return np.concatenate([main, self.lag * block[1:].reshape(-1)])

    def a_values(self, theta: np.ndarray) -> np.ndarray:
        """All of ``A``'s values (CSC order) for the schedule ``theta`` (Hp,) in [rad]."""
        data = self._base_values.copy()
        data[self.b_index] = self.b_values(theta)
        return data

    def a_matrix(self, theta: np.ndarray) -> sp.csc_matrix:
        """``A`` for the schedule ``theta`` (Hp,) in [rad], with the fixed sparsity pattern."""
        a = self._A.copy()
        a.data = self.a_values(theta)
        return a

    def linear_cost(self, x_ref: np.ndarray) -> np.ndarray:
        """``q`` for the references ``x_ref`` (Hp, 3) of x(1..Hp|k) (θ already unwrapped)."""
        q = np.zeros(self.layout.n)
        q[self.layout.states] = self._q_weights * np.asarray(x_ref, dtype=float).reshape(-1)
        return q

    def bounds(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        omega: np.ndarray | None = None,
        theta_prev: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(l, u)`` for the state ``x0`` (3,), last applied command ``u_prev`` (3,) and, when given, the
        ω values (Hp,) in [rad/s] that pin the input's ω component (the nominal MPC). With the lag model
        the motion still owed to ``u_prev`` enters the first dynamics rows at B(``theta_prev``) [rad]
        (default ``x0[2]``)."""
        lo = self._lo.copy()
        hi = self._hi.copy()
        lay = self.layout
        start = x0
        if self.lag > 0.0:
            th = float(x0[2]) if theta_prev is None else float(theta_prev)
            start = x0 + self.lag * (rotation(th) @ u_prev)
        lo[0:NX] = start
        hi[0:NX] = start
        inc = lay.increment_rows.start
        lo[inc : inc + NU] += u_prev
        hi[inc : inc + NU] += u_prev
        if omega is not None:
            w = lay.input_rows.start + 2
            lo[w : w + NU * lay.horizon : NU] = omega
            hi[w : w + NU * lay.horizon : NU] = omega
        return lo, hi


def lag_share(ts: float, tau: float) -> float:
    """β = τ (1 - e^(-Ts/τ)) in [s]: the part of a step's duration ``ts`` [s] still driven by the previous
    command under a first-order lag of time constant ``tau`` [s] (0 for no lag)."""
    return 0.0 if tau <= 0.0 else tau * (1.0 - math.exp(-ts / tau))


def unwrap_reference(theta0: float, x_ref: np.ndarray) -> np.ndarray:
    """``x_ref`` (Hp, 3) with θ shifted by multiples of 2π to run continuously from ``theta0`` [rad].

    The MPC sees orientations as real numbers; without this a reference at +3.1 rad and an estimate at
    -3.1 rad would make it turn 6.2 rad the long way instead of 0.08 rad.
    """
    ref = np.array(x_ref, dtype=float)
    th = ref[:, 2]
    step = np.empty(len(th))
    step[0] = th[0] - theta0
    step[1:] = th[1:] - th[:-1]
    step -= _TWO_PI * np.floor((step + np.pi) / _TWO_PI)  # each step into [-π, π)
    ref[:, 2] = theta0 + np.cumsum(step)
    return ref


def build_qp(
    config: MPCConfig,
    x0: np.ndarray,
    x_ref: np.ndarray,
    u_prev: np.ndarray,
    theta_schedule: np.ndarray,
    *,
    track_theta: bool = True,
    omega: np.ndarray | None = None,
    theta_prev: float | None = None,
) -> QP:
    """The QP of one MPC step (pure function: no solver involved).

    Args:
        config: The MPC configuration.
        x0: Current global state (x, y, θ) in [m, m, rad], (3,).
        x_ref: References for x(1..Hp|k), (Hp, 3); θ is unwrapped to run continuously from ``x0[2]``.
        u_prev: Last applied command (vx, vy, ω) in [m/s, m/s, rad/s], (3,).
        theta_schedule: Orientation θ_i [rad] at which ``B(θ_i)`` of step i = 0..Hp-1 is evaluated, (Hp,).
        track_theta: Weight the orientation error (LPV) or not (nominal).
        omega: When given (Hp,), pins u(i)'s ω to these values in [rad/s] (nominal: 0 or a ramp to 0).
        theta_prev: Orientation [rad] at which the lag model's ``u_prev`` term acts (default ``x0[2]``).
    """
    structure = QPStructure(config, track_theta=track_theta)
    x0 = np.asarray(x0, dtype=float)
    ref = unwrap_reference(float(x0[2]), x_ref)
    lo, hi = structure.bounds(x0, np.asarray(u_prev, dtype=float), omega, theta_prev)
    P = structure.P
    return QP(
        P=P,
        q=structure.linear_cost(ref),
        A=structure.a_matrix(theta_schedule),
        l=lo,
        u=hi,
        layout=structure.layout,
    )


def rollout(x0: np.ndarray, u_plan: np.ndarray, ts: float, midpoint: bool = True) -> np.ndarray:
    """States (N+1, 3) of Eq. 11 along ``u_plan`` (N, 3) from ``x0``, ``ts`` in [s]; B(θ) at each step's
    mid-orientation (``midpoint``) or at its start."""
    out = np.empty((len(u_plan) + 1, NX))
    out[0] = x0
    for i, u in enumerate(np.asarray(u_plan, dtype=float)):
        th = out[i, 2] + (0.5 * ts * u[2] if midpoint else 0.0)
        out[i + 1] = out[i] + ts * rotation(th) @ u
    return out
