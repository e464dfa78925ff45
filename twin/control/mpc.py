"""Model-based predictive control on OSQP (paper §2.3.1, Eqs. 11-12): the nominal MPC and the LPV-MPC
(the robust MPC of §4 builds on the LPV-MPC in :mod:`twin.control.robust`).

Both solve, every MPC step k, the QP of :mod:`twin.control.qp`::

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
LPV-MPC, ``A``'s values (the sparsity pattern is fixed, see :class:`twin.control.qp.QPStructure`). OSQP
warm-starts from the previous solution.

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
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import osqp

from twin._validate import choice, finite_float, finite_vector, non_negative, positive, positive_int
from twin.control.qp import NU, NX, QPStructure, rollout, unwrap_reference
from twin.errors import ConfigError
from twin.estimation import PAPER_ERROR_BOUND

CONTROLLERS = ("lpv", "nominal", "robust")
LPV_SCHEDULES = ("midpoint", "start")

_OSQP_NO_TIME_LIMIT = 1e10  # OSQP 1.x's own default, i.e. no limit


def _triple(value: float) -> tuple[float, float, float]:
    return (value, value, value)


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the MPC (paper §3.2 defaults), validated on construction.

    Attributes:
        ts: MPC period Ts in [s].
        horizon: Prediction horizon Hp (>= 1 steps).
        q: Diagonal of the state weight Q for (x, y, θ) in [1/m², 1/m², 1/rad²], each >= 0.
        r: Diagonal of the input weight R for (vx, vy, ω) in [s²/m², s²/m², s²/rad²], each >= 0.
        u_min: Lower input bounds (vx, vy, ω) in [m/s, m/s, rad/s], each <= 0.
        u_max: Upper input bounds in [m/s, m/s, rad/s], each > 0.
        du_min: Lower bounds of the input change per MPC step in [m/s, m/s, rad/s], each < 0.
        du_max: Upper bounds of the input change per MPC step in [m/s, m/s, rad/s], each > 0.
        x_min: Lower position bounds (x, y) on x(1..Hp|k) in [m].
        x_max: Upper position bounds (x, y) in [m], each > x_min.
        fallback_steps: MPC steps the shifted previous plan may be used after failed solves (>= 0).
        lpv_schedule: Where the LPV-MPC evaluates B(θ) in each step: "midpoint" or "start".
        actuator_tau: Time constant in [s] of a first-order lag from command to motion that the prediction
            accounts for (>= 0; 0 = the paper's pure kinematic model, see :mod:`twin.control.qp`).
        eps_abs: OSQP absolute tolerance (> 0).
        eps_rel: OSQP relative tolerance (>= 0).
        max_iter: OSQP iteration limit (>= 1).
        time_limit: OSQP time limit per solve in [s]; 0 means none.
        check_termination: OSQP checks convergence every this many iterations (>= 1).
        scaling: OSQP's Ruiz scaling iterations (>= 0). Off by default: the QP is already well scaled
            (entries 1 and Ts, bounds of order 1) and, measured on the lemniscate loop, scaling made
            every warm-started LPV step slower (benchmarks/bench_mpc.py).
        polishing: Let OSQP polish solutions (slower, more accurate).
        w_bound: Robust MPC only: bound of the model error w per MPC step on (x, y, θ) in [m, m, rad],
            each >= 0 (the zonotope 0 ⊕ diag(w_bound) z, z ∈ [-1, 1]³; see :mod:`twin.control.robust`).
        e0_bound: Robust MPC only: bound of the estimation error on (x, y, θ) in [m, m, rad], each >= 0;
            default the paper's injected error (0.05 m, 0.05 m, 2°).
    """

    ts: float = 0.5
    horizon: int = 5
    q: tuple[float, float, float] = (1.0, 1.0, 1.0)
    r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    u_min: tuple[float, float, float] = _triple(-0.5)
    u_max: tuple[float, float, float] = _triple(0.5)
    du_min: tuple[float, float, float] = _triple(-0.25)
    du_max: tuple[float, float, float] = _triple(0.25)
    x_min: tuple[float, float] = (0.0, 0.0)
    x_max: tuple[float, float] = (5.0, 2.0)
    fallback_steps: int = 3
    lpv_schedule: str = "midpoint"
    actuator_tau: float = 0.0
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    time_limit: float = 0.0
    check_termination: int = 10
    scaling: int = 0
    polishing: bool = False
    w_bound: tuple[float, float, float] = (0.0, 0.0, 0.0)
    e0_bound: tuple[float, float, float] = PAPER_ERROR_BOUND

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        def vec(name: str, size: int) -> tuple[float, ...]:
            raw = getattr(self, name)
            if isinstance(raw, (str, bytes)) or not hasattr(raw, "__len__") or len(raw) != size:
                raise ConfigError(f"MPCConfig.{name} must be {size} numbers, got {raw!r}")
            return tuple(finite_float(f"MPCConfig.{name}[{i}]", v) for i, v in enumerate(raw))

        put("ts", positive("MPCConfig.ts [s]", self.ts))
        put("horizon", positive_int("MPCConfig.horizon", self.horizon))
        for name in ("q", "r", "w_bound", "e0_bound"):
            values = vec(name, 3)
            for i, v in enumerate(values):
                non_negative(f"MPCConfig.{name}[{i}]", v)
            put(name, values)
        for name, size in (("u_min", 3), ("u_max", 3), ("du_min", 3), ("du_max", 3)):
            put(name, vec(name, size))
        put("x_min", vec("x_min", 2))
        put("x_max", vec("x_max", 2))
        for i in range(3):
            if self.u_max[i] <= 0.0:
                raise ConfigError(f"MPCConfig.u_max[{i}] must be > 0, got {self.u_max[i]}")
            if self.u_min[i] > 0.0:
                raise ConfigError(f"MPCConfig.u_min[{i}] must be <= 0, got {self.u_min[i]}")
            if self.du_max[i] <= 0.0:
                raise ConfigError(f"MPCConfig.du_max[{i}] must be > 0, got {self.du_max[i]}")
            if self.du_min[i] >= 0.0:
                raise ConfigError(f"MPCConfig.du_min[{i}] must be < 0, got {self.du_min[i]}")
        for i in range(2):
            if self.x_min[i] >= self.x_max[i]:
                raise ConfigError(
                    f"MPCConfig.x_min[{i}] must be < x_max[{i}] = {self.x_max[i]}, got {self.x_min[i]}"
                )
        fb = self.fallback_steps
        if isinstance(fb, bool) or not isinstance(fb, (int, np.integer)) or fb < 0:
            raise ConfigError(f"MPCConfig.fallback_steps must be an integer >= 0, got {fb!r}")
        put("fallback_steps", int(fb))
        put("lpv_schedule", choice("MPCConfig.lpv_schedule", self.lpv_schedule, LPV_SCHEDULES))
        put("actuator_tau", non_negative("MPCConfig.actuator_tau [s]", self.actuator_tau))
        put("eps_abs", positive("MPCConfig.eps_abs", self.eps_abs))
        put("eps_rel", non_negative("MPCConfig.eps_rel", self.eps_rel))
        put("max_iter", positive_int("MPCConfig.max_iter", self.max_iter))
        put("time_limit", non_negative("MPCConfig.time_limit [s]", self.time_limit))
        put("check_termination", positive_int("MPCConfig.check_termination", self.check_termination))
        sc = self.scaling
        if isinstance(sc, bool) or not isinstance(sc, (int, np.integer)) or sc < 0:
            raise ConfigError(f"MPCConfig.scaling must be an integer >= 0, got {sc!r}")
        put("scaling", int(sc))
        if not isinstance(self.polishing, (bool, np.bool_)):
            raise ConfigError(f"MPCConfig.polishing must be true or false, got {self.polishing!r}")
        put("polishing", bool(self.polishing))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MPCConfig:
        """A config from a mapping (e.g. a TOML table); unknown keys raise ConfigError."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"unknown MPC setting(s) {', '.join(unknown)}; valid: {', '.join(names)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """The config as plain Python values (tuples as lists), e.g. for a resolved-config file."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def osqp_settings(self) -> dict[str, Any]:
        """The OSQP settings this config asks for."""
        return {
            "verbose": False,
            "warm_starting": True,
            "polishing": self.polishing,
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "check_termination": self.check_termination,
            "scaling": self.scaling,
            "time_limit": self.time_limit if self.time_limit > 0.0 else _OSQP_NO_TIME_LIMIT,
        }


@dataclass(frozen=True)
class MPCResult:
    """One MPC step's outcome.

    Attributes:
        u: Command to apply now, local twist (vx, vy, ω) in [m/s, m/s, rad/s], (3,).
        u_plan: Planned inputs u(0..Hp-1|k), (Hp, 3); ``u_plan[0] == u``.
        predicted: Predicted global states x(0..Hp|k) in [m, m, rad], (Hp+1, 3); θ continuous from x0.
        status: OSQP's status text, or "shifted" / "stopping" detail in fallback.
        solved: True only when OSQP solved this step's QP.
        mode: "solved", "shifted" or "stopping".
        solve_time: Wall time of this call in [s] (building the vectors, OSQP update and solve).
        iterations: OSQP iterations of this step (0 when no QP was solved, e.g. non-finite input).
    """

    u: np.ndarray
    u_plan: np.ndarray
    predicted: np.ndarray
    status: str
    solved: bool
    mode: str
    solve_time: float
    iterations: int = 0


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
    All bounds here are finite, so the wrapper's clamping to ±OSQP_INFTY is not needed.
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

    @property
    def direct(self) -> bool:
        """True when the compiled solver is called directly."""
        return self._ext is not None

    def warm_start(self, x: np.ndarray, y: np.ndarray) -> None:
        self.osqp.warm_start(x=x, y=y)

    def solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, ax: np.ndarray | None
    ) -> tuple[np.ndarray, str, int, int]:
        """Update ``q, l, u`` (and, when given, A's values ``ax`` at the reserved CSC positions), solve,
        and return ``(x, status text, status value, iterations)``."""
        ext = self._ext
        if ext is None:
            if ax is None:
                self.osqp.update(q=q, l=lo, u=hi)
            else:
                self.osqp.update(q=q, l=lo, u=hi, Ax=ax, Ax_idx=self._ax_idx)
            res = self.osqp.solve(raise_error=False)
            return np.asarray(res.x), str(res.info.status), int(res.info.status_val), int(res.info.iter)
        ext.update_data_vec(q=q, l=lo, u=hi)
        if ax is not None:
            ext.update_data_mat(P_x=None, P_i=None, A_x=ax, A_i=self._ax_idx)
        ext.solve()
        info = ext.info
        return np.array(ext.solution.x), str(info.status), int(info.status_val), int(info.iter)


class _MPC:
    """Common machinery: the OSQP problem, the status check and the fallback."""

    name = ""
    track_theta = True

    def __init__(self, config: MPCConfig) -> None:
        if not isinstance(config, MPCConfig):
            raise ConfigError(f"config must be an MPCConfig, got {type(config).__name__}")
        self.config = config
        self.structure = self._make_structure()
        self.layout = self.structure.layout
        hp = config.horizon
        self._u_min = np.array(config.u_min)
        self._u_max = np.array(config.u_max)
        self._du_min = np.array(config.du_min)
        self._du_max = np.array(config.du_max)
        self._shift_limit = min(config.fallback_steps, hp - 1)
        self._midpoint = config.lpv_schedule == "midpoint"
        lo, hi = self.structure.bounds(np.zeros(NX), np.zeros(NU))
        self._solver = _Solver(
            self.structure.P,
            self.structure.a_matrix(np.zeros(hp)),
            lo,
            hi,
            self.structure.b_index,
            config.osqp_settings(),
        )
        self.reset()

    # -- public ---------------------------------------------------------------------------------------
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
        hp = self.config.horizon
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        if x0.shape != (NX,):
            raise ConfigError(f"x0 must have shape (3,), got {x0.shape}")
        if x_ref.shape != (hp, NX):
            raise ConfigError(f"x_ref must have shape ({hp}, 3) (one row per x(1..Hp|k)), got {x_ref.shape}")
        u_prev = finite_vector("u_prev", u_prev, NU)
        # A sum is non-finite iff some entry is (NaN and ±inf propagate): one check instead of two.
        if not math.isfinite(float(x0.sum() + x_ref.sum())):
            return self._fallback(self._last_x0, u_prev, "non-finite estimate or reference", 0, t0)
        self._last_x0 = x0
        ref = unwrap_reference(float(x0[2]), x_ref)
        theta, omega, theta_prev = self._schedule(x0, ref, u_prev)
        lo, hi = self.structure.bounds(x0, u_prev, omega, theta_prev)
        q = self.structure.linear_cost(ref)
        ax = None if theta is None else self.structure.b_values(theta)
        z, status, status_val, iters = self._solver.solve(q, lo, hi, ax)
        if status_val != _SOLVED or not math.isfinite(float(z.sum())):
            # OSQP's iterate is garbage now; do not warm-start the next solve from it.
            self._solver.warm_start(np.zeros(self.layout.n), np.zeros(self.layout.m))
            return self._fallback(x0, u_prev, status, iters, t0)

        u_plan = np.clip(z[self.layout.inputs].reshape(hp, NU), self._u_min, self._u_max)
        if omega is not None:
            u_plan[:, 2] = omega
        u_plan[0] = self._clip_applied(u_plan[0], u_prev)
        predicted = np.vstack([x0, z[self.layout.states].reshape(hp, NX)])
        self._plan = u_plan
        self._plan_age = 0
        self._last_u_plan = u_plan
        return MPCResult(
            u=u_plan[0].copy(),
            u_plan=u_plan.copy(),
            predicted=predicted,
            status=status,
            solved=True,
            mode="solved",
            solve_time=time.perf_counter() - t0,
            iterations=iters,
        )

    # -- internals ------------------------------------------------------------------------------------
    def _make_structure(self) -> QPStructure:
        return QPStructure(self.config, track_theta=self.track_theta)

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
            predicted=rollout(x0, u_plan, self.config.ts, midpoint=self._midpoint),
            status=status,
            solved=False,
            mode=mode,
            solve_time=time.perf_counter() - t0,
            iterations=iters,
        )


class LPVMPC(_MPC):
    """LPV-MPC: B(θ) scheduled along the predicted orientation, re-linearised every step; tracks θ."""

    name = "lpv"
    track_theta = True

    def _schedule(
        self, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray, None, float]:
        if self._last_u_plan is None:
            nodes = np.concatenate(([x0[2]], ref[:, 2]))
        else:
            # The previous plan's ω shifted by one step, rolled from the current θ with the same model.
            w = np.concatenate(([u_prev[2]], self._last_u_plan[1:, 2], self._last_u_plan[-1:, 2]))
            lag = self.structure.lag
            dtheta = (self.config.ts - lag) * w[1:] + lag * w[:-1]
            nodes = x0[2] + np.concatenate(([0.0], np.cumsum(dtheta)))
        theta = 0.5 * (nodes[:-1] + nodes[1:]) if self._midpoint else nodes[:-1]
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


def make_mpc(name: str, config: MPCConfig) -> NominalMPC | LPVMPC:
    """The controller called ``name`` (one of :data:`CONTROLLERS`) for ``config``."""
    choice("controller", name, CONTROLLERS)
    if name == "robust":
        from twin.control.robust import RobustMPC  # robust.py builds on this module

        return RobustMPC(config)
    return LPVMPC(config) if name == "lpv" else NominalMPC(config)
