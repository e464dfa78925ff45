"""Fault tolerance (paper Fig. 1, "the MPC controller can be dynamically reconfigured to compensate for a
faulty actuator ... or, in case of critical failure, determine whether the task should be transferred to
a second robot"): what a confirmed detection (`twin.faults.diagnosis.Detection`) changes.

    locked wheel i   the QP gets ``J_i u = 0`` (its wheel-speed rows, both bounds 0): the plan keeps wheel i
                     at rest, and wheel i's PID is bypassed (its integrator, wound up against the brake,
                     would otherwise keep the motor stalled at its torque limit). Three wheels gave
                     three degrees of freedom; two give two, so the heading is
                     no longer free: ω = (sin α_i vx − cos α_i vy) / L. The robot keeps tracking position
                     and gives up heading: the reference's θ is replaced by the heading the constrained
                     robot takes along the reference positions (`constrained_heading`).
    free wheel i     the degraded model (`free_wheel_row`, derived below): the QP gets ``g_i · u = 0``,
                     the twists that a robot with wheel i unpowered realises as commanded; heading as above.
    weak motor i     wheel i's rim-speed limit × the estimated torque factor (derated).
    encoder_stuck/_noise i   wheel i's PID is bypassed (its set point is its reference, open loop): the
                     motor's own speed loop (K/(τs+1)) still runs.
    worn wheel i     wheel i's speed references × 1 / (1 − f) so that it rolls the commanded rim speed.
    gyro_bias        nothing to change: the control stack does not use the gyro.
    ≥ ``critical_wheels`` faulty wheels   controlled stop (the Δu limits bring u to 0) and a ``handover``
                     event: the paper's transfer of the task to a second robot.

A new constraint could make the next QP infeasible from the current command (|J_i u_prev| may exceed what
one Δu step can undo), so the bound is tightened along the horizon: ``|J_i u(j|k)| ≤ max(0, |J_i u_prev| −
(j + 1) δ)`` with δ the most one Δu step can remove; it is exact once u_prev satisfies it. Whatever
happens, an unsolved QP is never applied: the MPC's fallback (shifted plan, then stop) stays in force.

**The free-wheel model.** With wheel i unpowered and its rollers free, wheel i can push the robot neither
along its drive direction nor along its rollers (it only drags by rolling resistance). The two driven
wheels track their rim speeds (their PIDs are stiff): ``J_j u_r = J_j u`` for j ≠ i, which leaves the
realised twist u_r free along the one direction n_i with ``J_j n_i = 0``. Along n_i nothing drives the
robot; the free wheel's drag, the rollers' friction and the Coriolis term of the rotating body settle it.
A linear model of that balance is one linear functional ``g_i · u_r = 0``, hence
``u_r = u − n_i (g_i · u) / (g_i · n_i)``, exact for commands with ``g_i · u = 0``. g_1 was fitted on the
twin (`benchmarks/identify_free_wheel.py`: 16 steady drives, 8 directions × ω ∈ {0, 0.3} rad/s, 0.25 m/s,
realised twist's best plane): ``g_1 = (−3.84, 2.60, 1)``; by the robot's 120° symmetry g_i is g_1's
(x, y) part turned by α_i − α_1 (the fits of wheels 2 and 3 are within 0.06 of that). The driven
wheels' rim speeds match within 0.004 m/s; the linear model's worst twist error over the 16 drives is
0.03 m/s and 0.10 rad/s of 0.65 rad/s, the Coriolis term being bilinear. `tests/test_faults.py` checks
commands in the plane against the twin. The momentum argument (n_i · M u_r conserved from rest)
gives g_1 = (−12.0, 6.9, 1): wrong by a factor 3, so the dissipation, not inertia, sets the free motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin import kinematics
from twin.params import ROBOTINO4, RobotParams

FREE_WHEEL_G1 = (-3.84, 2.60, 1.0)
"""g_1 of the free-wheel model for wheel 1 [s/m, s/m, 1] (module docstring; fitted on the twin)."""
DEGRADED_FAMILY = "degraded_twist"
"""Name of the QP's row family ``g · u`` (one row per step, unbounded until a free wheel needs it)."""


def free_wheel_row(i: int, params: RobotParams = ROBOTINO4) -> np.ndarray:
    """g_i (3,) of the free-wheel model for wheel ``i`` (0..2): g_1 turned by α_i − α_1."""
    a = math.radians(params.wheel_angles_deg[i] - params.wheel_angles_deg[0])
    c, s = math.cos(a), math.sin(a)
    gx, gy, gw = FREE_WHEEL_G1
    return np.array([c * gx - s * gy, s * gx + c * gy, gw])


def free_wheel_twist(u: np.ndarray, i: int, params: RobotParams = ROBOTINO4) -> np.ndarray:
    """The twist [m/s, m/s, rad/s] the model predicts for command ``u`` with wheel ``i`` (0..2) free."""
    j = kinematics.jacobian(params)
    others = [k for k in range(3) if k != i]
    n = np.linalg.svd(j[others])[2][-1]
    g = free_wheel_row(i, params)
    u = np.asarray(u, dtype=float)
    return u - n * (g @ u) / (g @ n)


def constrained_heading(
    theta0: float, p0: np.ndarray, positions: np.ndarray, ts: float, row: np.ndarray, substeps: int = 4
) -> np.ndarray:
    """The heading [rad] (Hp,) a robot bound to ``row · u = 0`` takes when it moves from ``p0`` through
    ``positions`` (Hp, 2) [m], one per ``ts`` [s], at constant world velocity over each step:
    θ' = −(row_x v_x + row_y v_y) / row_ω with (v_x, v_y) the local velocity, integrated by RK2."""
    rx, ry, rw = (float(v) for v in row)
    out = np.empty(len(positions))
    th = float(theta0)
    prev = np.asarray(p0, dtype=float)
    h = ts / substeps

    def rate(theta: float, v: np.ndarray) -> float:
        c, s = math.cos(theta), math.sin(theta)
        vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
        return -(rx * vx + ry * vy) / rw

    for k, p in enumerate(positions):
        v = (p - prev) / ts
        for _ in range(substeps):
            mid = th + 0.5 * h * rate(th, v)
            th += h * rate(mid, v)
        out[k] = th
        prev = p
    return out


class TolerantMPC:
    """The configured MPC with the tolerance's run-time changes in front (an `Experiment.mpc`).

    ``heading_row`` set: the reference's θ is replaced by `constrained_heading`. ``ramped`` rows are
    tightened along the horizon from the previous command (module docstring). The inner MPC is used
    through the controller contract only (`twin.control.mpc.contract.Controller`: ``set_wheel_limits``,
    ``set_rows``, ``set_row_matrix``, ``solve``), so any MPC of the twin fits, the nonlinear one too.
    """

    def __init__(self, inner: Any, ts: float, du_max: np.ndarray, rim_limit: float) -> None:
        self.inner = inner
        self.ts = ts
        self.du = np.abs(np.asarray(du_max, dtype=float))
        self.rim_limit = rim_limit
        self.heading_row: np.ndarray | None = None
        self.wheel_caps = np.full(3, np.inf)  # the final rim-speed limit per wheel [m/s] (0 locked)
        self.degraded: np.ndarray | None = None  # g of a free wheel, or None
        self._has_wheel_rows = bool(inner.has_wheel_rows)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        self.inner.reset(u_prev)

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> Any:
        hp = len(x_ref)
        steps = np.arange(1, hp + 1)[:, None]
        if self._has_wheel_rows and np.isfinite(self.wheel_caps).any():
            j = kinematics.jacobian()
            now = np.abs(j @ u_prev)
            delta = 0.9 * self.du @ np.abs(j).T  # the most one Δu step can change each |J_w u| [m/s]
            lim = np.maximum(self.wheel_caps[None, :], now[None, :] - steps * delta[None, :])
            self.inner.set_wheel_limits(np.where(np.isfinite(self.wheel_caps)[None, :], lim, np.inf))
        if self.degraded is not None:
            g = self.degraded
            lim = np.maximum(0.0, abs(float(g @ u_prev)) - steps[:, 0] * 0.9 * float(self.du @ np.abs(g)))
            self.inner.set_rows(DEGRADED_FAMILY, -lim[:, None], lim[:, None])
        if self.heading_row is not None:
            x_ref = np.array(x_ref, dtype=float)
            x_ref[:, 2] = constrained_heading(float(x0[2]), x0[:2], x_ref[:, :2], self.ts, self.heading_row)
        return self.inner.solve(x0, x_ref, u_prev)


def degraded_family(horizon: int) -> Any:
    """The QP rows ``g · u(j|k)``, unbounded, matrix changeable at run time (`DEGRADED_FAMILY`)."""
    from twin.control.qp import LinearRows

    return LinearRows(DEGRADED_FAMILY, "u", np.array([[1.0, 1.0, 1.0]]), [-np.inf], [np.inf], variable=True)


@dataclass
class Reconfiguration:
    """One thing the tolerance did: ``{kind, wheel, t, action}`` in summary.json."""

    kind: str
    wheel: int | None
    t: float
    action: str

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "wheel": self.wheel, "t": self.t, "action": self.action}


@dataclass
class ToleranceStrategy:
    """Listens to a `DiagnosisMonitor` and reconfigures the experiment (module docstring).

    Attributes:
        experiment: The running experiment (its ``mpc`` is a `TolerantMPC`, its robot a TwinRobot or not).
        critical_wheels: Faulty wheels that make a controlled stop and a handover.
        reconfigured: What was done, in order.
        events: Events for the recording (``handover``).
    """

    experiment: Any
    critical_wheels: int = 2
    reconfigured: list[Reconfiguration] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    _wheels: set[int] = field(default_factory=set)

    def __call__(self, d: Any) -> None:
        exp = self.experiment
        mpc: TolerantMPC = exp.mpc
        robot = exp.robot
        i = None if d.wheel is None else d.wheel - 1
        action = "none"
        if d.kind in ("locked", "free", "weak", "encoder_stuck", "encoder_noise") and d.wheel is not None:
            self._wheels.add(d.wheel)
        if len(self._wheels) >= self.critical_wheels:
            reason = (
                f"{len(self._wheels)} faulty wheels ({', '.join(str(w) for w in sorted(self._wheels))}) at "
                f"t = {d.t:.2f} s: controlled stop, task handed over to a second robot"
            )
            exp.request_stop(reason)
            self.events.append({"event": "handover", "t": d.t, "wheels": sorted(self._wheels)})
            self.reconfigured.append(Reconfiguration(d.kind, d.wheel, d.t, "controlled stop + handover"))
            return
        if d.kind == "locked" and mpc._has_wheel_rows:
            mpc.wheel_caps[i] = 0.0
            mpc.heading_row = kinematics.jacobian()[i].copy()
            action = f"J_{d.wheel} u = 0; heading follows the constraint"
            if hasattr(robot, "bypass_pid"):  # its wound-up integrator would keep the motor stalled
                robot.bypass_pid(i)
                action += f"; wheel {d.wheel} PID off (no stall torque)"
        elif d.kind == "free" and mpc._has_wheel_rows:
            g = free_wheel_row(i)
            mpc.inner.set_row_matrix(DEGRADED_FAMILY, g[None, :])
            mpc.degraded = g
            mpc.heading_row = g
            action = f"g_{d.wheel} u = 0 (free-wheel model); heading follows the constraint"
        elif d.kind == "weak" and mpc._has_wheel_rows:
            f = d.value if d.value is not None else 0.5
            mpc.wheel_caps[i] = f * mpc.rim_limit
            action = f"rim-speed limit of wheel {d.wheel} × {f:.2f}"
        elif d.kind in ("encoder_stuck", "encoder_noise") and hasattr(robot, "bypass_pid"):
            robot.bypass_pid(i)
            action = f"wheel {d.wheel} PID bypassed (open loop on the motor's own speed loop)"
        elif d.kind == "worn" and hasattr(robot, "set_wheel_gain") and d.value is not None:
            robot.set_wheel_gain(i, 1.0 / (1.0 - min(d.value, 0.5)))
            action = f"wheel {d.wheel} references × {1.0 / (1.0 - min(d.value, 0.5)):.3f}"
        self.reconfigured.append(Reconfiguration(d.kind, d.wheel, d.t, action))
