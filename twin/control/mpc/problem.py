"""The MPC's QP for an :class:`MPCConfig`: the paper's families plus the optional ones, composed once.

Rows, in this order (paper Eqs. 11-12 first, so the paper's QP is the first ``11 Hp`` rows of any other):

1. ``dynamics``, 3 Hp equality rows (:class:`twin.control.qp.Dynamics`);
2. ``inputs``, 3 Hp rows ``u_min ≤ u(i) ≤ u_max``;
3. ``rates``, 3 Hp rows ``Δu_min ≤ u(i) - u(i-1) ≤ Δu_max`` with ``u(-1) = u_prev``;
4. ``position_box``, 2 Hp rows ``x_min ≤ (x, y)(i+1) ≤ x_max``;
5. ``wheel_speed``, 3 Hp rows ``|J_w u(i)| ≤ v_w`` (only with ``MPCConfig.wheel_speed_limit > 0``);
6. ``half_planes``, ``slots`` · Hp rows (only with ``MPCConfig.half_plane_slots > 0``);
7. any extra families the caller passes, in their order.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twin.control.mpc.config import MPCConfig
from twin.control.qp import (
    QP,
    ConstraintFamily,
    Dynamics,
    HalfPlanes,
    InputBounds,
    PositionBox,
    QPProblem,
    RateBounds,
    TrackingCost,
    Variables,
    WheelSpeedLimits,
)

_TWO_PI = 2.0 * np.pi


class MPCProblem:
    """The composed QP of one controller, with handles to its standard families.

    Args:
        config: The MPC configuration.
        track_theta: Weight the orientation error with ``q[2]`` (LPV) or not (nominal, θ frozen).
        families: Extra constraint families, appended after the standard ones.
        jacobian: J (3, 3) of the wheel rows (default the Robotino 4's, ``twin.kinematics.jacobian``).
        dynamics: The dynamics rows (default Eq. 11's :class:`twin.control.qp.Dynamics`; the RTI-SQP passes
            :class:`twin.control.qp.LinearisedDynamics`).

    Attributes:
        qp: The :class:`twin.control.qp.QPProblem` (live vectors, fixed pattern).
        cost, dynamics, inputs, rates, box: The standard pieces.
        wheels: The wheel-speed family, or None without ``wheel_speed_limit``.
        half_planes: The half-plane family, or None without ``half_plane_slots``.
    """

    def __init__(
        self,
        config: MPCConfig,
        *,
        track_theta: bool = True,
        families: Sequence[ConstraintFamily] = (),
        jacobian: np.ndarray | None = None,
        dynamics: ConstraintFamily | None = None,
    ) -> None:
        var = Variables(config.horizon)
        q_diag = np.array(config.q, dtype=float)
        if not track_theta:
            q_diag[2] = 0.0
        self.config = config
        self.cost = TrackingCost(var, q_diag, config.r)
        self.dynamics = Dynamics(config.ts, config.actuator_tau) if dynamics is None else dynamics
        self.inputs = InputBounds(config.u_min, config.u_max)
        self.rates = RateBounds(config.du_min, config.du_max)
        self.box = PositionBox(config.x_min, config.x_max)
        self.wheels = None
        self.half_planes = None
        standard: list[ConstraintFamily] = [self.dynamics, self.inputs, self.rates, self.box]
        if config.wheel_speed_limit > 0.0:
            self.wheels = WheelSpeedLimits(config.wheel_speed_limit, jacobian)
            standard.append(self.wheels)
        if config.half_plane_slots > 0:
            self.half_planes = HalfPlanes(config.half_plane_slots)
            standard.append(self.half_planes)
        self.qp = QPProblem(var, self.cost, [*standard, *families])
        self.layout = self.qp.layout

    def load(
        self,
        x0: np.ndarray,
        ref: np.ndarray,
        u_prev: np.ndarray,
        theta: np.ndarray | None,
        omega: np.ndarray | None,
        theta_prev: float | None,
    ) -> None:
        """Write one step's data: state ``x0`` (3,), unwrapped references ``ref`` (Hp, 3), last command
        ``u_prev`` (3,), schedule ``theta`` (Hp,) [rad] or None to keep ``A``, pinned ω (Hp,) [rad/s] or None,
        and the θ [rad] of the lag model's ``u_prev`` term (None: ``x0[2]``)."""
        self.cost.set_reference(ref)
        self.dynamics.set_start(x0, u_prev, theta_prev)
        self.rates.set_previous(u_prev)
        if omega is not None:
            self.inputs.pin_omega(omega)
        if theta is not None:
            self.dynamics.set_schedule(theta)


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
    families: Sequence[ConstraintFamily] = (),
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
        families: Extra constraint families (fresh ones: a family belongs to one problem).
    """
    problem = MPCProblem(config, track_theta=track_theta, families=families)
    x0 = np.asarray(x0, dtype=float)
    ref = unwrap_reference(float(x0[2]), x_ref)
    problem.load(
        x0, ref, np.asarray(u_prev, dtype=float), np.asarray(theta_schedule, dtype=float), omega, theta_prev
    )
    return problem.qp.qp()
