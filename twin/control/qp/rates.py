"""Input-increment rows: ``Δu_min ≤ u(i) - u(i-1) ≤ Δu_max``, i = 0..Hp-1, ``u(-1) = u_prev`` (3 Hp rows)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twin.control.qp.base import NU, ConstraintFamily, Entries, Variables


class RateBounds(ConstraintFamily):
    """Bounds on the input change per MPC step; the first step's is measured from the last command.

    Args:
        du_min: Lower bounds (vx, vy, ω) per step in [m/s, m/s, rad/s], (3,).
        du_max: Upper bounds, (3,).
        name: Family name.
    """

    def __init__(self, du_min: Sequence[float], du_max: Sequence[float], name: str = "rates") -> None:
        super().__init__(name)
        self.du_min = np.array(du_min, dtype=float)
        self.du_max = np.array(du_max, dtype=float)

    def size(self, var: Variables) -> int:
        return NU * var.horizon

    def entries(self, var: Variables) -> Entries:
        rows, cols, vals = [], [], []
        ustart = var.inputs.start
        for i in range(var.horizon):
            for j in range(NU):
                rows.append(NU * i + j)
                cols.append(ustart + NU * i + j)
                vals.append(1.0)
                if i > 0:
                    rows.append(NU * i + j)
                    cols.append(ustart + NU * (i - 1) + j)
                    vals.append(-1.0)
        return Entries.of(rows, cols, vals)

    def initial_bounds(self, var: Variables) -> tuple[np.ndarray, np.ndarray]:
        return np.tile(self.du_min, var.horizon), np.tile(self.du_max, var.horizon)

    def set_previous(self, u_prev: np.ndarray) -> None:
        """Measure Δu(0|k) from the last applied command ``u_prev`` (3,) [m/s, m/s, rad/s]."""
        b = self.block
        np.add(self.du_min, u_prev, out=b.lo[0:NU])
        np.add(self.du_max, u_prev, out=b.hi[0:NU])
