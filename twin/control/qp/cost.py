"""The tracking cost (paper Eq. 12): ``Σ_{i=1..Hp} ‖x(i|k) - x_ref(i)‖²_Q + Σ_{i=0..Hp-1} ‖u(i|k)‖²_R``.

In OSQP form ``P = 2 · blockdiag(Q, …, Q, R, …, R)`` and ``q = -2 Q x_ref(i)`` on the states (the cost up to
a constant). ``R = 0`` is allowed: ``P`` is then only positive semidefinite, and the QP stays strictly
convex in ``u`` as long as ``Q > 0`` because ``x(1..Hp)`` determines ``u(0..Hp-1)`` (``B(θ)`` is
invertible). No regularisation is added.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from twin.control.qp.base import Variables


class TrackingCost:
    """``P`` (fixed) and the live ``q`` of Eq. 12.

    Args:
        var: The decision variables.
        q: Diagonal of Q for (x, y, θ) in [1/m², 1/m², 1/rad²].
        r: Diagonal of R for (vx, vy, ω) in [s²/m², s²/m², s²/rad²].
    """

    def __init__(self, var: Variables, q: Sequence[float], r: Sequence[float]) -> None:
        hp = var.horizon
        self.var = var
        self.q_diag = np.array(q, dtype=float)
        p_diag = 2.0 * np.concatenate([np.tile(self.q_diag, hp), np.tile(np.array(r, dtype=float), hp)])
        # Keep the whole diagonal structural (also zero weights) so P's pattern never depends on Q, R.
        self.P = sp.csc_matrix((p_diag, (np.arange(var.n), np.arange(var.n))), shape=(var.n, var.n))
        self.P.data[:] = p_diag  # csc_matrix((data, ij)) keeps explicit zeros; make sure of the values
        self.q = np.zeros(var.n)
        self._weights = -2.0 * np.tile(self.q_diag, hp)
        self._states = var.states
        self._q_states = self.q[var.states]  # a view: q is written in place
        self._inputs = var.inputs

    def set_input_weight(self, r: np.ndarray) -> None:
        """New diag(R) (3,) for (vx, vy, ω) in [s²/m², s²/m², s²/rad²]; ``P``'s pattern is kept (its
        diagonal is structural), only the input entries' values change."""
        self.P.data[self._inputs] = 2.0 * np.tile(np.asarray(r, dtype=float), self.var.horizon)

    def set_reference(self, x_ref: np.ndarray) -> None:
        """``q`` for the references ``x_ref`` (Hp, 3) of x(1..Hp|k) in [m, m, rad] (θ already unwrapped)."""
        np.multiply(self._weights, np.asarray(x_ref, dtype=float).reshape(-1), out=self._q_states)
