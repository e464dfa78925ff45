"""Run configuration of ``twin run``: the paper's scenario as defaults, TOML loading, validation.

Precedence: command-line options override the TOML file, the TOML file overrides the defaults. A TOML
file holds the `RunConfig` fields as top-level keys (``trajectory_params`` as a table); unknown keys are
an error listing the valid ones. Every field is validated here, at the boundary, with a message naming it.

Defaults (paper §3.2): LPV-MPC, Ts = 0.5 s, Hp = 5, Q = I, R = 0, |u| ≤ 0.5, |Δu| ≤ 0.25 per step,
0 ≤ x ≤ 5 m, 0 ≤ y ≤ 2 m, x0 = (2.4 m, 1 m, 0.6747 rad), the lemniscate (centred on x0, see `twin.planning`)
for one period, PID at Ts / 10, on the physical twin, estimate = ground truth + the injected error
(uniform in ±(0.05 m, 0.05 m, 2°)).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin._validate import choice, finite_float, non_negative, positive, positive_int
from twin.control.mpc import CONTROLLERS
from twin.control.pid import PIDGains, check_rates
from twin.errors import ConfigError
from twin.estimation import DISTRIBUTIONS, PAPER_ERROR_BOUND, SOURCES
from twin.planning import REFERENCES as TRAJECTORIES
from twin.plants import PLANTS

PAPER_X0 = (2.4, 1.0, 0.6747)
"""The paper's initial state (x [m], y [m], θ [rad])."""
MAX_DURATION = 3600.0
"""Longest run accepted in [s] of simulated time."""
MAX_PID_PER_MPC = 1000


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides a closed-loop run's result (output options live in the CLI).

    Attributes:
        controller: MPC variant, ``lpv`` (B(θ) scheduled along the prediction), ``nominal`` (θ frozen) or
            ``robust`` (the LPV-MPC with position bounds tightened by the injected error's bound).
        plant: ``twin`` (MuJoCo physics) or ``kinematic`` (the paper's kinematics + first-order motors).
        trajectory: Reference, one of `TRAJECTORIES`.
        trajectory_params: Keyword arguments for ``twin.planning.make_reference`` (for the lemniscate
            see `twin.planning.references`).
        ts: MPC period Ts in [s].
        horizon: Prediction horizon Hp [steps].
        q: State weights diag(Q) on (x, y, θ).
        r: Input weights diag(R) on (vx, vy, ω).
        u_min, u_max: Input bounds [m/s, m/s, rad/s].
        du_min, du_max: Input increment bounds per MPC step [m/s, m/s, rad/s].
        x_min, x_max: Position bounds (x, y) [m].
        fallback_steps: MPC steps the shifted previous plan is used after a failed solve, before stopping.
        x0: Initial pose (x [m], y [m], θ [rad]); None = the paper's x0 on the lemniscate (at most its
            period changed), else the reference's initial pose.
        duration: Simulated time in [s]; None = the reference's duration (one lemniscate period).
        seed: Seed of the injected estimation error.
        estimate: What the MPC sees: ``truth`` or ``odometry`` (then + injected error).
        noise: Scale of the paper's injected error [-]: 1 = the paper's, 0 = off.
        noise_distribution: ``uniform`` (in ±bound) or ``gaussian`` (σ = bound).
        pid_period: Wheel PID period in [s]; None = Ts / 10.
        pid_kp, pid_ki: PID gains (see `twin.control.pid.PIDGains`), ki in [1/s].
        w_bound: Robust MPC only: model-error bound per MPC step on (x, y, θ) [m, m, rad] (see
            `twin.control.robust`); its estimation-error bound is the injected error's, ``noise`` × paper.
    """

    controller: str = "lpv"
    plant: str = "twin"
    trajectory: str = "lemniscate"
    trajectory_params: dict[str, Any] = field(default_factory=dict)
    ts: float = 0.5
    horizon: int = 5
    q: tuple[float, float, float] = (1.0, 1.0, 1.0)
    r: tuple[float, float, float] = (0.0, 0.0, 0.0)
    u_min: tuple[float, float, float] = (-0.5, -0.5, -0.5)
    u_max: tuple[float, float, float] = (0.5, 0.5, 0.5)
    du_min: tuple[float, float, float] = (-0.25, -0.25, -0.25)
    du_max: tuple[float, float, float] = (0.25, 0.25, 0.25)
    x_min: tuple[float, float] = (0.0, 0.0)
    x_max: tuple[float, float] = (5.0, 2.0)
    fallback_steps: int = 3
    x0: tuple[float, float, float] | None = None
    duration: float | None = None
    seed: int = 0
    estimate: str = "truth"
    noise: float = 1.0
    noise_distribution: str = "uniform"
    pid_period: float | None = None
    pid_kp: float = PIDGains.kp
    pid_ki: float = PIDGains.ki
    w_bound: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "controller", choice("controller", self.controller, CONTROLLERS))
        set_(self, "plant", choice("plant", self.plant, PLANTS))
        set_(self, "trajectory", choice("trajectory", self.trajectory, TRAJECTORIES))
        if not isinstance(self.trajectory_params, dict):
            raise ConfigError(
                f"trajectory_params must be a table of keyword arguments, got {self.trajectory_params!r}"
            )
        set_(self, "ts", positive("ts", self.ts))
        set_(self, "horizon", positive_int("horizon", self.horizon))
        set_(self, "q", _vector("q", self.q, 3, lo=0.0))
        set_(self, "r", _vector("r", self.r, 3, lo=0.0))
        if not any(self.q):
            raise ConfigError("q must have at least one weight > 0, got (0, 0, 0)")
        set_(self, "u_max", _vector("u_max", self.u_max, 3, lo=0.0, strict=True))
        set_(self, "u_min", _vector("u_min", self.u_min, 3, hi=0.0, strict=True))
        set_(self, "du_max", _vector("du_max", self.du_max, 3, lo=0.0, strict=True))
        set_(self, "du_min", _vector("du_min", self.du_min, 3, hi=0.0, strict=True))
        set_(self, "x_min", _vector("x_min", self.x_min, 2))
        set_(self, "x_max", _vector("x_max", self.x_max, 2))
        for i, axis in enumerate("xy"):
            if not self.x_min[i] < self.x_max[i]:
                raise ConfigError(
                    f"x_min[{i}] must be < x_max[{i}] ({axis} bounds), "
                    f"got {self.x_min[i]} and {self.x_max[i]}"
                )
        if (
            isinstance(self.fallback_steps, bool)
            or not isinstance(self.fallback_steps, int)
            or self.fallback_steps < 0
        ):
            raise ConfigError(f"fallback_steps must be an integer >= 0, got {self.fallback_steps!r}")
        if self.x0 is not None:
            set_(self, "x0", _vector("x0", self.x0, 3))
        if self.duration is not None:
            d = positive("duration", self.duration)
            if d > MAX_DURATION:
                raise ConfigError(f"duration must be in (0, {MAX_DURATION:g}] s, got {d}")
            set_(self, "duration", d)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        set_(self, "estimate", choice("estimate", self.estimate, SOURCES))
        set_(self, "noise", non_negative("noise", self.noise))
        set_(self, "noise_distribution", choice("noise_distribution", self.noise_distribution, DISTRIBUTIONS))
        if self.pid_period is not None:
            set_(self, "pid_period", positive("pid_period", self.pid_period))
        set_(self, "pid_kp", non_negative("pid_kp", self.pid_kp))
        set_(self, "pid_ki", non_negative("pid_ki", self.pid_ki))
        set_(self, "w_bound", _vector("w_bound", self.w_bound, 3, lo=0.0))
        try:
            n_pid, _ = check_rates(self.ts, self.resolved_pid_period)
        except ConfigError as e:
            if self.pid_period is None:
                raise ConfigError(f"{e} (pid_period defaults to ts / 10; set pid_period)") from None
            raise
        if n_pid > MAX_PID_PER_MPC:
            raise ConfigError(f"ts / pid_period must be <= {MAX_PID_PER_MPC}, got {n_pid}")

    @property
    def resolved_pid_period(self) -> float:
        """The PID period in [s] (Ts / 10 unless set)."""
        return self.pid_period if self.pid_period is not None else self.ts / 10.0

    def pid_gains(self) -> PIDGains:
        """The wheel loops' gains."""
        return PIDGains(kp=self.pid_kp, ki=self.pid_ki)

    def mpc_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``twin.control.MPCConfig``."""
        return {
            "ts": self.ts,
            "horizon": self.horizon,
            "q": self.q,
            "r": self.r,
            "u_min": self.u_min,
            "u_max": self.u_max,
            "du_min": self.du_min,
            "du_max": self.du_max,
            "x_min": self.x_min,
            "x_max": self.x_max,
            "fallback_steps": self.fallback_steps,
            # the robust MPC's estimation-error bound: the injected error's (its bound for "uniform",
            # σ for "gaussian"); other controllers ignore it
            "e0_bound": tuple(b * self.noise for b in PAPER_ERROR_BOUND),
            "w_bound": self.w_bound,
        }

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` applied (validated; unknown names are a ConfigError)."""
        _check_keys(changes, "option")
        return dataclasses.replace(self, **changes)

    def reference_params(self) -> dict[str, Any]:
        """Keyword arguments for ``make_reference``."""
        return dict(self.trajectory_params)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (tuples as lists), for config.toml / JSON."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def field_names() -> list[str]:
    """Valid configuration keys."""
    return [f.name for f in dataclasses.fields(RunConfig)]


def _check_keys(d: dict[str, Any], what: str) -> None:
    valid = field_names()
    unknown = [k for k in d if k not in valid]
    if unknown:
        raise ConfigError(f"unknown {what} {', '.join(map(repr, unknown))}; valid keys: {', '.join(valid)}")


def _vector(
    name: str, value: Any, size: int, lo: float | None = None, hi: float | None = None, strict: bool = False
) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ConfigError(f"{name} must be a list of {size} numbers, got {value!r}")
    if len(value) != size:
        raise ConfigError(f"{name} must be a list of {size} numbers, got {len(value)}: {list(value)!r}")
    out = tuple(finite_float(f"{name}[{i}]", v) for i, v in enumerate(value))
    for i, v in enumerate(out):
        if lo is not None and (v <= lo if strict else v < lo):
            raise ConfigError(f"{name}[{i}] must be {'>' if strict else '>='} {lo:g}, got {v:g}")
        if hi is not None and (v >= hi if strict else v > hi):
            raise ConfigError(f"{name}[{i}] must be {'<' if strict else '<='} {hi:g}, got {v:g}")
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    """The keys of a run-config TOML file (checked against the valid keys, values not yet validated)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist")
    try:
        with p.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {str(p)!r} is not valid TOML: {e}") from None
    _check_keys(data, f"key in {p.name}:")
    return data


def resolve(toml_path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Defaults ← TOML file ← ``overrides`` (e.g. CLI options; None values are ignored), validated."""
    values: dict[str, Any] = {}
    if toml_path is not None:
        values.update(load_toml(toml_path))
    if overrides:
        clean = {k: v for k, v in overrides.items() if v is not None}
        _check_keys(clean, "option")
        if isinstance(values.get("trajectory_params"), dict) and isinstance(
            clean.get("trajectory_params"), dict
        ):
            clean["trajectory_params"] = values["trajectory_params"] | clean["trajectory_params"]
        values.update(clean)
    try:
        return RunConfig(**values)
    except TypeError as e:  # wrong type that slipped past the field checks
        raise ConfigError(f"bad run configuration: {e}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ConfigError(f"cannot write a non-finite value {f} to TOML")
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} to TOML")


def to_toml(values: dict[str, Any]) -> str:
    """TOML text of a flat config dict; dict values become tables; None values are left out."""
    lines, tables = [], []
    for k, v in values.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, table in tables:
        lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None)
    return "\n".join(lines) + "\n"
