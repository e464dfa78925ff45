"""Model-based predictive control on OSQP (paper §2.3.1, Eqs. 11-12): the nominal MPC and the LPV-MPC
(the robust MPC of §4 builds on the LPV-MPC in :mod:`twin.control.mpc.robust`): the machinery they share.

Both solve, every MPC step k, the QP composed in :mod:`twin.control.mpc.problem`::

    min Σ_{i=1..Hp} ‖x(i|k) - x_ref(i)‖²_Q + Σ_{i=0..Hp-1} ‖u(i|k)‖²_R
    s.t. x(i+1|k) = x(i|k) + Ts B(θ_i) u(i|k),  u_min ≤ u ≤ u_max,  Δu_min ≤ Δu ≤ Δu_max,
         x_min ≤ (x, y)(i+1|k) ≤ x_max,  with Δu(0|k) = u(0|k) - u_prev

and differ in ``θ_i``:

- :class:`NominalMPC` freezes θ at θ0 (the orientation at its first solve after a reset): ``B(θ0)`` is
  constant, ω is held at 0 (ramped to 0 within Δu if the last command turned) and θ is not tracked. This is
  the conventional constant-orientation approach the paper contrasts with; it cannot follow a heading.
- :class:`LPVMPC` schedules ``B(θ_i)`` along the predicted orientation and re-linearises every step: θ_i
  comes from the previous step's plan shifted by one step and re-rolled from the current θ estimate (the
  θ dynamics are exactly linear, θ(i+1) = θ(i) + Ts ω(i)); on the first step after a reset it comes from
  the reference. By default (``lpv_schedule="midpoint"``) B is evaluated at each interval's mid-orientation
  (θ_i + θ_{i+1}) / 2, which makes Eq. 11 second-order accurate for a constant twist over Ts; ``"start"``
  evaluates it at θ_i as Eq. 11 literally reads. θ references are unwrapped to run continuously from the
  current estimate, so crossing ±π never makes the robot spin the long way.

The OSQP problem is set up once per controller; each step only updates ``q``, ``l``, ``u`` and, for the
LPV-MPC, ``A``'s values (the sparsity pattern is fixed, see :class:`twin.control.qp.QPProblem`). OSQP
warm-starts from the previous solution.

Run-time reconfiguration (for fault tolerance and obstacle avoidance) changes only bounds and reserved
values of families the QP was built with: :meth:`set_wheel_limits` / :meth:`lock_wheel` (needs
``MPCConfig.wheel_speed_limit > 0``), :meth:`set_half_planes` / :meth:`clear_half_planes` (needs
``MPCConfig.half_plane_slots > 0``), and any extra family passed at construction, reached by
:meth:`family`. They take effect at the next :meth:`solve`; :meth:`reset` keeps them. The fallback below
knows nothing of them: a shifted plan obeys the rows of the step that solved it, and a controlled stop
ramps every input to zero within Δu only (e.g. a wheel locked while it turns fast can make the next QP
infeasible under the Δu limits; the stop then still commands that wheel until it reaches zero).

Fallback (fail safe). A step's QP counts as solved only when OSQP reports ``solved`` and its solution is
finite; nothing else is ever applied. Otherwise (infeasible, max_iter, time limit, non-finite estimate…):

1. ``mode="shifted"``: apply the previous solved plan shifted by one more step, for at most
   ``fallback_steps`` consecutive MPC steps (and at most Hp - 1, the length of the plan);
2. ``mode="stopping"``: then bring every input to zero as fast as the Δu limits allow (a controlled stop;
   with no previous plan, e.g. infeasible from the first step, this starts at once).

Every applied command is finally clipped into ``[u_min, u_max] ∩ [u_prev + Δu_min, u_prev + Δu_max]``
(OSQP satisfies constraints only to its tolerance); during a stop only the Δu box applies, so the command
always decays to zero. A later solved step resumes normal operation (``mode="solved"``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import osqp

from twin._validate import finite_vector
from twin.control.mpc.config import MPCConfig
from twin.control.mpc.contract import MPCResult
from twin.control.mpc.problem import MPCProblem, unwrap_reference
from twin.control.qp import NU, NX, ConstraintFamily, HalfPlanes, LinearRows, WheelSpeedLimits, rollout
from twin.errors import ConfigError


def _toward_zero(u: np.ndarray, du_min: np.ndarray, du_max: np.ndarray, steps: int) -> np.ndarray:
    """``steps`` successive commands (steps, 3) that bring ``u`` to zero as fast as Δu allows."""
    out = np.empty((steps, NU))
    cur = np.asarray(u, dtype=float)
    for i in range(steps):
        cur = np.clip(0.0, cur + du_min, cur + du_max)
        out[i] = cur
    return out


_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)


class _Solver:
    """One OSQP problem, set up once, then updated and solved in place.

    The per-step calls go straight to OSQP's compiled solver object when the installed osqp exposes it
    (osqp 1.x: ``OSQP._solver``): the Python wrapper's bookkeeping for derivatives and its info namespace
    cost about as much as the whole solve at Hp = 5. ``public=True`` (or another osqp) uses the public API.
    The families store ±OSQP_INFTY, never ±inf, so the wrapper's clamping of the bounds is not needed.
    """

    def __init__(
        self,
        P: Any,
        A: Any,
        lo: np.ndarray,
        hi: np.ndarray,
        ax_idx: np.ndarray,
        settings: dict[str, Any],
        public: bool = False,
    ) -> None:
        self.osqp = osqp.OSQP()
        self.osqp.setup(P=P, q=np.zeros(P.shape[0]), A=A, l=lo, u=hi, **settings)
        ext = getattr(self.osqp, "_solver", None)
        needed = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
        self._ext = None if public or not all(hasattr(ext, a) for a in needed) else ext
        self._ax_idx = np.ascontiguousarray(ax_idx, dtype=getattr(self.osqp, "_itype", np.int32))
        if self._ext is not None:  # the same objects on every access (pybind11 keeps them), read in place
            self._info = self._ext.info
            self._solution = self._ext.solution

    @property
    def direct(self) -> bool:
        """True when the compiled solver is called directly."""
        return self._ext is not None

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        self.osqp.warm_start(x=x, y=y)

    def update_cost(self, px: np.ndarray) -> None:
        """New values ``px`` of P's (upper-triangular) non-zeros, same pattern."""
        self.osqp.update(Px=np.ascontiguousarray(px, dtype=float))

    def solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, ax: np.ndarray | None
    ) -> tuple[np.ndarray, int, int, float, float]:
        """Update ``q, l, u`` (and, when given, A's values ``ax`` at the reserved CSC positions), solve,
        and return ``(x, status value, iterations, objective, solver time [s])``; :meth:`status` is the
        status text (read only when needed: a Python string per step costs)."""
        ext = self._ext
        if ext is None:
            if ax is None:
                self.osqp.update(q=q, l=lo, u=hi)
            else:
                self.osqp.update(q=q, l=lo, u=hi, Ax=ax, Ax_idx=self._ax_idx)
            res = self.osqp.solve(raise_error=False)
            info = res.info
            self._status = str(info.status)
            return (
                np.asarray(res.x),
                int(info.status_val),
                int(info.iter),
                float(info.obj_val),
                float(info.update_time + info.solve_time),
            )
        ext.update_data_vec(q, lo, hi)
        if ax is not None:
            ext.update_data_mat(None, None, ax, self._ax_idx)
        ext.solve()
        info = self._info
        # solution.x is a fresh array on every access (a copy of OSQP's), so it is ours to keep
        return self._solution.x, info.status_val, info.iter, info.obj_val, info.update_time + info.solve_time

    def status(self) -> str:
        """The status text of the last :meth:`solve`."""
        return self._status if self._ext is None else self._ext.info.status


class _MPC:
    """Common machinery: the OSQP problem, the status check, the fallback and the contract's setters
    (:class:`twin.control.mpc.contract.Controller`)."""

    name = ""
    track_theta = True

    def __init__(
        self,
        config: MPCConfig,
        *,
        families: Sequence[ConstraintFamily] = (),
        jacobian: np.ndarray | None = None,
    ) -> None:
        """Args:
        config: The MPC configuration.
        families: Extra constraint families, appended to the QP after the standard ones (each instance
            belongs to one controller); reach them with :meth:`set_rows` / :meth:`set_row_matrix`.
        jacobian: J (3, 3) of the wheel rows [m/s per (m/s, m/s, rad/s)]; default the Robotino 4's.
        """
        if not isinstance(config, MPCConfig):
            raise ConfigError(f"config must be an MPCConfig, got {type(config).__name__}")
        self.config = config
        self.problem = self._make_problem(families, jacobian)
        """The composed QP (:class:`twin.control.mpc.problem.MPCProblem`); ``.qp.qp()`` is a snapshot."""
        self.layout = self.problem.layout
        hp = config.horizon
        self._hp = hp
        self._u_min = np.array(config.u_min)
        self._u_max = np.array(config.u_max)
        self._du_min = np.array(config.du_min)
        self._du_max = np.array(config.du_max)
        self._shift_limit = min(config.fallback_steps, hp - 1)
        self._midpoint = config.lpv_schedule == "midpoint"
        self._states = self.layout.states
        self._inputs = self.layout.inputs
        self._u_min_plan = np.tile(self._u_min, (hp, 1))  # same-shape operands: no broadcasting per step
        self._u_max_plan = np.tile(self._u_max, (hp, 1))
        # the applied command's box as plain floats: u_min, u_max, Δu_min, Δu_max (3 each)
        self._box_f = tuple(np.concatenate([self._u_min, self._u_max, self._du_min, self._du_max]).tolist())
        self._ones_ref = np.ones(NX * hp)
        self._q_states = self.problem.cost.q[self._states]  # view: -2 Q x_ref(i) after each load
        qp = self.problem.qp
        self._qp = qp
        self._qp_vectors = (qp.q, qp.lo, qp.hi)  # the live vectors (written in place, never replaced)
        self._solver = _Solver(qp.P, qp.a_matrix(), qp.lo, qp.hi, qp.reserved_index, config.osqp_settings())
        qp.take_a_update()  # the set-up A holds the current values
        self.reset()

    # -- the contract -----------------------------------------------------------------------------------
    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the previous plan (and the nominal's θ0); ``u_prev`` (3,) seeds the warm start."""
        u0 = np.zeros(NU) if u_prev is None else finite_vector("u_prev", u_prev, NU)
        self._plan: np.ndarray | None = None  # last solved u plan (Hp, 3)
        self._plan_age = 0  # MPC steps since that plan was solved
        self._last_u_plan: np.ndarray | None = None  # u_plan of the last result, any mode
        self._last_x0: np.ndarray = np.zeros(NX)
        z = np.zeros(self.layout.n)
        z[self.layout.inputs] = np.tile(u0, self.config.horizon)
        self._solver.warm_start(z, np.zeros(self.layout.m))
        self._reset_schedule()

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_prev: np.ndarray) -> MPCResult:
        """One MPC step.

        Args:
            x0: Estimated global state (x, y, θ) in [m, m, rad], (3,).
            x_ref: References for x(1..Hp|k), (Hp, 3), in [m, m, rad].
            u_prev: Last applied command (vx, vy, ω) in [m/s, m/s, rad/s], (3,); Δu(0|k) is measured from it.
        """
        t0 = time.perf_counter()
        hp = self._hp
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        if x0.shape != (NX,):
            raise ConfigError(f"x0 must have shape (3,), got {x0.shape}")
        if x_ref.shape != (hp, NX):
            raise ConfigError(f"x_ref must have shape ({hp}, 3) (one row per x(1..Hp|k)), got {x_ref.shape}")
        if u_prev.shape != (NU,):
            finite_vector("u_prev", u_prev, NU)
        # Plain floats for the (3,) vectors and one dot with ones for the window: a sum is non-finite iff
        # some entry is (NaN and ±inf propagate), and numpy's reductions cost more than these at this size.
        e0, e1, th0 = x0.tolist()
        p0, p1, p2 = u_prev.tolist()
        if not math.isfinite(e0 + e1 + th0 + p0 + p1 + p2 + x_ref.ravel().dot(self._ones_ref)):
            u_prev = finite_vector("u_prev", u_prev, NU)  # a bad command is the caller's error
            return self._fallback(self._last_x0, u_prev, "non-finite estimate or reference", 0, t0)
        self._last_x0 = x0
        ref = self._unwrap(th0, x_ref)
        omega = self._load(x0, ref, u_prev)
        solver = self._solver
        z, status_val, iters, obj, t_solver = solver.solve(*self._qp_vectors, self._qp.take_a_update())
        # OSQP's objective ½ zᵀPz + qᵀz is non-finite iff z is (q is dense and finite, so 0·NaN and 0·inf
        # reach the sum): the one number stands for the n of z
        if status_val != _SOLVED or not math.isfinite(obj):
            # OSQP's iterate is garbage now; do not warm-start the next solve from it.
            status = solver.status()
            solver.warm_start(np.zeros(self.layout.n), np.zeros(self.layout.m))
            return self._fallback(x0, u_prev, status, iters, t0)

        u_plan = z[self._inputs].reshape(hp, NU)  # a view of z, which is this step's own array
        np.maximum(u_plan, self._u_min_plan, out=u_plan)
        np.minimum(u_plan, self._u_max_plan, out=u_plan)
        if omega is not None:
            u_plan[:, 2] = omega
        # the applied command into [u_min, u_max] ∩ [u_prev + Δu_min, u_prev + Δu_max], on floats (the same
        # IEEE operations as numpy's; three numbers)
        u = u_plan[0]
        a0, a1, a2 = u.tolist()
        lo0, lo1, lo2, hi0, hi1, hi2, d0, d1, d2, h0, h1, h2 = self._box_f
        u[0] = min(max(a0, lo0, d0 + p0), hi0, h0 + p0)
        u[1] = min(max(a1, lo1, d1 + p1), hi1, h1 + p1)
        u[2] = min(max(a2, lo2, d2 + p2), hi2, h2 + p2)
        predicted = np.empty((hp + 1, NX))
        predicted[0] = x0
        predicted[1:] = z[self._states].reshape(hp, NX)
        self._plan = u_plan
        self._plan_age = 0
        self._last_u_plan = u_plan
        # OSQP's objective lacks the constant Σ x_refᵀ Q x_ref = -½ qᵀ x_ref (q = -2 Q x_ref on the states)
        cost = obj - 0.5 * float(self._q_states.dot(ref.ravel()))
        return MPCResult(
            u.copy(),
            u_plan.copy(),
            predicted,
            "solved",
            True,
            "solved",
            time.perf_counter() - t0,
            iters,
            cost,
            t_solver,
            self._defect(predicted, u_plan),
        )

    def set_input_weight(self, r: Any) -> None:
        """New input weight R of Eq. 12 from the next solve on: a number (R = r I) or diag(R) (3,), each
        ≥ 0, in [s²/m², s²/m², s²/rad²]; the QP's pattern is kept (OSQP's ``update(Px=...)``)."""
        bad = f"input weight R must be a number or 3 numbers, each finite and >= 0, got {r!r}"
        try:
            r_arr = np.full(NU, r, dtype=float) if np.ndim(r) == 0 else np.asarray(r, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(bad) from None
        if r_arr.shape != (NU,) or not np.all(np.isfinite(r_arr)) or np.any(r_arr < 0.0):
            raise ConfigError(bad)
        cost = self.problem.cost
        cost.set_input_weight(r_arr)
        self._solver.update_cost(cost.P.data)

    @property
    def has_wheel_rows(self) -> bool:
        """True when the QP carries the wheel-speed rows (``MPCConfig.wheel_speed_limit > 0``)."""
        return self.problem.wheels is not None

    @property
    def has_half_planes(self) -> bool:
        """True when the QP carries half-plane slots (``MPCConfig.half_plane_slots > 0``)."""
        return self.problem.half_planes is not None

    # -- run-time reconfiguration (next solve on; bounds and reserved values only) -------------------------
    def _wheels(self) -> WheelSpeedLimits:
        if self.problem.wheels is None:
            raise ConfigError(
                "this MPC's QP has no wheel-speed rows: build it with MPCConfig.wheel_speed_limit > 0 "
                "(OSQP is set up once, rows cannot be added later)"
            )
        return self.problem.wheels

    def _half_planes(self) -> HalfPlanes:
        if self.problem.half_planes is None:
            raise ConfigError(
                "this MPC's QP has no half-plane slots: build it with MPCConfig.half_plane_slots >= 1 "
                "(OSQP is set up once, rows cannot be added later)"
            )
        return self.problem.half_planes

    @property
    def wheel_limits(self) -> np.ndarray:
        """Current rim-speed limits (Hp, 3) in [m/s] of ``|J_w u(i|k)| ≤ v_w`` (inf: unlimited, 0: locked)."""
        return self._wheels().limits

    def set_wheel_limits(self, limits: Any) -> None:
        """Rim-speed limits in [m/s]: a number for all wheels, (3,) per wheel, or (Hp, 3) per step; each
        >= 0 (0 = locked wheel, ``J_w u = 0``) or inf (unlimited). Raises ConfigError when malformed or
        when the QP was built without wheel rows."""
        self._wheels().set_limits(limits)

    def lock_wheel(self, wheel: int) -> None:
        """Plan with wheel ``wheel`` (0, 1, 2) at rest: ``J_wheel u(i|k) = 0`` at every step."""
        self._wheels().lock(wheel)

    def set_half_planes(self, normals: Any, offsets: Any) -> None:
        """Keep the predicted position in ``n_j · (x, y)(i|k) ≤ d_j``: ``normals`` (k, 2) or (Hp, k, 2)
        (dimensionless, nonzero), ``offsets`` (k,) or (Hp, k) in [m] times |n_j|, k <= half_plane_slots;
        the remaining slots are unused. Raises ConfigError when malformed or without slots."""
        self._half_planes().set(normals, offsets)

    def clear_half_planes(self) -> None:
        """Make every half-plane slot unused."""
        self._half_planes().clear()

    def _rows(self, name: str) -> LinearRows:
        try:
            fam = self.problem.qp.family(name)
        except KeyError as e:
            raise ConfigError(str(e.args[0])) from None
        if not isinstance(fam, LinearRows):
            raise ConfigError(f"constraint family {name!r} is not a family of general linear rows")
        return fam

    def set_rows(self, name: str, lower: Any, upper: Any) -> None:
        """New bounds ``(r,)`` or ``(Hp, r)`` of the linear rows ``name`` (a family passed at construction,
        :class:`twin.control.qp.LinearRows`); ±inf for none."""
        self._rows(name).set_bounds(lower, upper)

    def set_row_matrix(self, name: str, matrix: Any) -> None:
        """New matrix ``(r, k)`` or ``(Hp, r, k)`` of the linear rows ``name`` (built ``variable=True``)."""
        self._rows(name).set_matrix(matrix)

    def family(self, name: str) -> ConstraintFamily:
        """The constraint family ``name`` of this controller's QP (inspection and tests)."""
        return self.problem.qp.family(name)

    # -- internals ------------------------------------------------------------------------------------
    def _make_problem(self, families: Sequence[ConstraintFamily], jacobian: np.ndarray | None) -> MPCProblem:
        return MPCProblem(self.config, track_theta=self.track_theta, families=families, jacobian=jacobian)

    def _unwrap(self, theta0: float, x_ref: np.ndarray) -> np.ndarray:
        """:func:`twin.control.mpc.problem.unwrap_reference`: ``x_ref`` itself when no step of its θ (from
        ``theta0``) leaves [-π, π) (then unwrapping changes nothing), else a copy with θ unwrapped."""
        prev, pi, minus_pi = theta0, math.pi, -math.pi  # locals: no attribute look-up per step
        for th in x_ref[:, 2].tolist():  # plain floats: a few numpy calls would cost more at Hp <= 50
            d = th - prev
            if d >= pi or d < minus_pi:
                return unwrap_reference(theta0, x_ref)
            prev = th
        return x_ref

    def _load(self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """Write this step's data into the QP; returns the pinned ω (Hp,) or None."""
        theta, omega, theta_prev = self._schedule(x0, ref, u_prev)
        self.problem.load(x0, ref, u_prev, theta, omega, theta_prev)
        return omega

    def _defect(self, predicted: np.ndarray, u_plan: np.ndarray) -> float:
        return 0.0

    def _reset_schedule(self) -> None:
        pass

    def _schedule(
        self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray | None, np.ndarray | None, float]:
        """``(θ schedule (Hp,) or None to keep A, pinned ω (Hp,) or None, θ of the u_prev lag term)``."""
        raise NotImplementedError

    def _clip_applied(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        lo = np.maximum(self._u_min, u_prev + self._du_min)
        hi = np.minimum(self._u_max, u_prev + self._du_max)
        return np.minimum(np.maximum(u, lo), hi)

    def _fallback(self, x0: np.ndarray, u_prev: np.ndarray, why: str, iters: int, t0: float) -> MPCResult:
        hp = self.config.horizon
        if self._plan is not None and self._plan_age < self._shift_limit:
            self._plan_age += 1
            rest = self._plan[self._plan_age :]
            u_plan = np.vstack([rest, _toward_zero(rest[-1], self._du_min, self._du_max, hp - len(rest))])
            u_plan[0] = self._clip_applied(u_plan[0], u_prev)
            mode = "shifted"
            status = f"shifted ({why}; plan step {self._plan_age} of {self._shift_limit})"
        else:
            self._plan = None
            u_plan = _toward_zero(u_prev, self._du_min, self._du_max, hp)
            mode = "stopping"
            status = f"stopping ({why})"
        self._last_u_plan = u_plan
        return MPCResult(
            u=u_plan[0].copy(),
            u_plan=u_plan,
            predicted=self._fallback_prediction(x0, u_plan),
            status=status,
            solved=False,
            mode=mode,
            solve_time=time.perf_counter() - t0,
            iterations=iters,
        )

    def _fallback_prediction(self, x0: np.ndarray, u_plan: np.ndarray) -> np.ndarray:
        return rollout(x0, u_plan, self.config.ts, midpoint=self._midpoint)
