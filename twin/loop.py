"""The closed loop of the paper's Fig. 3: reference → state estimation → MPC → J → wheel PID → plant.

`run_closed_loop` runs a `twin.config.RunConfig` on any `twin.robot.Robot` (by default a `TwinRobot` on
the configured plant) and writes the run folder:

    config.toml       the resolved configuration (feed it back with ``twin run --config``)
    timeseries.csv    one row per PID period (`twin.runlog` columns; see below)
    plans.npz         the MPC's predicted horizons x(0..Hp|k) at every MPC step
    summary.json      MSE per axis, solve times, fallback counts, constraint checks, timing

Rows are written at the PID rate, at t = j · pid_period, *before* the period's PID update: the row at an
MPC instant carries that step's estimate, command, solve_time and status; ``solve_time``, ``status`` and
``mpc_mode`` are NaN between MPC steps, the estimate and the command are held. ``status`` and
``mpc_mode`` hold `STATUS_CODES` (0 solved, 1 shifted plan, 2 stopping). θ columns are continuous
(unwrapped); ``err_x, err_y, err_theta`` are truth − reference (θ error wrapped). Extra columns beyond
`twin.runlog`'s: ``w1_set..w3_set`` (the PID output sent to the motors [rad/s]).

MSE (summary ``mse``) is computed at the MPC sample instants t_k = k Ts, k = 0..N (the initial pose
included, as it is part of the scenario), on the *true* pose against the reference; ``mse_after_start``
leaves out the first `START_TRANSIENT` seconds, ``mse_estimate`` is what the controller saw.

Interrupted (Ctrl-C): the robot is stopped, the rows so far are flushed, a partial summary marked
``interrupted`` is written and KeyboardInterrupt is raised again.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin import kinematics
from twin.config import PAPER_X0, RunConfig, to_toml
from twin.control.pid import check_rates
from twin.errors import ConfigError
from twin.estimation import StateEstimator
from twin.plants import TwinRobot, make_robot
from twin.progress import progress
from twin.robot import Robot
from twin.runlog import RunLog, RunWriter
from twin.serialize import jsonable

PAPER_MSE = {"x": 6.1161e-5, "y": 5.5428e-5, "theta": 1.1667e-6}
"""The paper's Table 2: MSE of x [m²], y [m²], θ [rad²]."""
STATUS_CODES = {"solved": 0, "shifted": 1, "stopping": 2}
"""Numeric codes of the MPC's mode in the ``status`` / ``mpc_mode`` columns."""
START_TRANSIENT = 5.0
"""Seconds left out of ``mse_after_start`` [s] (the start from rest under the Δu limits)."""

CONFIG_FILE = "config.toml"
SUMMARY_FILE = "summary.json"

XYT = ("x", "y", "theta")
COLUMNS = (
    ["t"]
    + [f"{a}_{p}" for p in ("ref", "est", "true", "odom") for a in XYT]
    + ["vx_cmd", "vy_cmd", "omega_cmd"]
    + [f"w{i}_{k}" for k in ("ref", "meas", "set") for i in (1, 2, 3)]
    + [f"wheel{i}_angle" for i in (1, 2, 3)]
    + [f"ir{i}" for i in range(1, 10)]
    + ["bumper", "solve_time", "status", "mpc_mode", "err_x", "err_y", "err_theta"]
)


@dataclass(frozen=True)
class RunResult:
    """Outcome of a closed-loop run.

    Attributes:
        config: The resolved configuration.
        log: The recorded time series and plans (also on disk when a run folder was given).
        summary: What ``summary.json`` holds.
        run_dir: The run folder, or None for an in-memory run.
        stopped: A message if the run ended early (the MPC's fallback stopped the robot), else None.
    """

    config: RunConfig
    log: RunLog
    summary: dict[str, Any]
    run_dir: Path | None = None
    stopped: str | None = None


@dataclass
class _Timing:
    mpc: float = 0.0
    wall: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)


def _make_reference(cfg: RunConfig) -> Any:
    from twin.planning import make_reference

    try:
        return make_reference(cfg.trajectory, **cfg.reference_params())
    except TypeError as e:
        raise ConfigError(f"trajectory_params for {cfg.trajectory!r}: {e}") from None


def _make_mpc(cfg: RunConfig) -> Any:
    from twin.control.mpc import MPCConfig, make_mpc

    return make_mpc(cfg.controller, MPCConfig(**cfg.mpc_kwargs()))


def resolve_start(cfg: RunConfig, reference: Any) -> np.ndarray:
    """Initial pose: ``cfg.x0``, else the paper's x0 on the paper's lemniscate (any period or heading; it
    is that lemniscate's initial pose to 4e-5 rad), else the reference's initial pose."""
    if cfg.x0 is not None:
        return np.array(cfg.x0, dtype=float)
    if cfg.trajectory == "lemniscate" and set(cfg.trajectory_params) <= {"period", "heading"}:
        return np.array(PAPER_X0)
    p = reference.initial_pose
    return np.asarray(p.as_array() if hasattr(p, "as_array") else p, dtype=float)


def _unwrap(theta: float, near: float) -> float:
    return near + float(kinematics.wrap_angle(theta - near))


def run_closed_loop(
    cfg: RunConfig,
    *,
    robot: Robot | None = None,
    out: str | Path | None = None,
    show_progress: bool = False,
    reference: Any = None,
    mpc: Any = None,
) -> RunResult:
    """Run ``cfg`` in closed loop and (if ``out`` is given) write the run folder there.

    Args:
        cfg: The run configuration.
        robot: What to drive; default a fresh `TwinRobot` on ``cfg.plant``. It is reset to the start pose
            if it has a ``reset(pose)``. Ground-truth estimates need a ``truth()`` method; a
            ``telemetry()`` dict adds its columns to the log.
        out: Run folder (created); None keeps the run in memory only.
        show_progress: Show a progress bar (on a terminal).
        reference: A reference object (``sample(t)``, ``duration``, ``initial_pose``); default from ``cfg``.
        mpc: A controller with ``reset``/``solve``; default from ``cfg``.
    """
    wall0 = time.perf_counter()
    pid_period = cfg.resolved_pid_period
    n_pid, _ = check_rates(cfg.ts, pid_period)
    reference = reference if reference is not None else _make_reference(cfg)
    mpc = mpc if mpc is not None else _make_mpc(cfg)
    duration = cfg.duration if cfg.duration is not None else float(reference.duration)
    n_mpc = max(1, round(duration / cfg.ts))
    duration = n_mpc * cfg.ts
    x0 = resolve_start(cfg, reference)
    if robot is None:
        robot = make_robot(cfg.plant, pid_period=pid_period, gains=cfg.pid_gains())
    if hasattr(robot, "reset"):
        robot.reset(tuple(x0))
    has_truth = hasattr(robot, "truth")
    telemetry = getattr(robot, "telemetry", None)
    estimator = StateEstimator(
        cfg.estimate, scale=cfg.noise, distribution=cfg.noise_distribution, seed=cfg.seed
    )
    if cfg.estimate == "truth" and not has_truth:
        raise ConfigError("estimate = 'truth' needs a simulated robot with ground truth; use 'odometry'")
    mpc.reset(np.zeros(3))

    run_dir = Path(out) if out is not None else None
    writer = None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        resolved = cfg.to_dict() | {
            "x0": x0.tolist(),
            "duration": duration,
            "pid_period": pid_period,
            "trajectory_params": cfg.reference_params(),
        }
        (run_dir / CONFIG_FILE).write_text(to_toml(resolved))
        writer = RunWriter(run_dir, list(COLUMNS))

    rows: list[list[float]] = []
    plan_t: list[float] = []
    plans: list[np.ndarray] = []
    mpc_log: dict[str, list[Any]] = {k: [] for k in ("t", "u", "mode", "status", "solve_time", "solved")}
    timing = _Timing()
    bar = progress(duration, "twin run") if show_progress else None
    u_prev = np.zeros(3)
    est = np.full(3, np.nan)
    theta_true = float(x0[2])
    theta_odom = float(x0[2])
    stopped: str | None = None
    interrupted = False

    def record(t: float, r: np.ndarray, step: Any | None) -> None:
        nonlocal theta_true, theta_odom
        row = dict.fromkeys(COLUMNS, math.nan)
        if telemetry is not None:
            row.update(telemetry())
        else:
            o = robot.odometry()
            row.update(x_odom=o.x, y_odom=o.y, theta_odom=o.theta)
        theta_odom = _unwrap(row["theta_odom"], theta_odom)
        row["theta_odom"] = theta_odom
        if has_truth and not math.isnan(row["theta_true"]):
            theta_true = _unwrap(row["theta_true"], theta_true)
            row["theta_true"] = theta_true
            row["err_x"] = row["x_true"] - r[0]
            row["err_y"] = row["y_true"] - r[1]
            row["err_theta"] = float(kinematics.wrap_angle(theta_true - r[2]))
        row.update(t=t, x_ref=r[0], y_ref=r[1], theta_ref=r[2], x_est=est[0], y_est=est[1], theta_est=est[2])
        row.update(vx_cmd=u_prev[0], vy_cmd=u_prev[1], omega_cmd=u_prev[2])
        if step is not None:
            code = STATUS_CODES.get(step.mode, math.nan)
            row.update(solve_time=step.solve_time, status=code, mpc_mode=code)
        values = [float(row[c]) for c in COLUMNS]
        rows.append(values)
        if writer is not None:
            writer.write(dict(zip(COLUMNS, values, strict=True)))

    try:
        for k in range(n_mpc + 1):
            t_k = k * cfg.ts
            ref_k = reference.sample(np.array([t_k]))[0]
            if k == n_mpc:  # the final state, no more control
                record(t_k, ref_k, None)
                break
            # 1. state estimation: truth or odometry + the injected error
            truth = robot.truth().as_array() if has_truth else None
            est = estimator.estimate(truth, robot.odometry().as_array(), heading_hint=float(ref_k[2])).pose
            # 2. reference over the horizon, x_ref(k+1..k+Hp)
            x_ref = reference.sample(t_k + cfg.ts * np.arange(1, cfg.horizon + 1))
            # 3. MPC (never applies an unsolved result: fallback inside)
            step = mpc.solve(est, x_ref, u_prev)
            timing.mpc += step.solve_time
            u_prev = np.asarray(step.u, dtype=float).copy()
            for key, v in (("t", t_k), ("u", u_prev), ("mode", step.mode), ("status", step.status)):
                mpc_log[key].append(v)
            mpc_log["solve_time"].append(step.solve_time)
            mpc_log["solved"].append(bool(step.solved))
            plan_t.append(t_k)
            plans.append(np.asarray(step.predicted, dtype=float))
            if writer is not None:
                writer.write_plan(t_k, step.predicted)
            # 4. J -> wheel PID -> plant, logging every PID period
            robot.command(u_prev)
            for j in range(n_pid):
                t = t_k + j * pid_period
                record(t, ref_k if j == 0 else reference.sample(np.array([t]))[0], step if j == 0 else None)
                robot.advance(pid_period)
            if bar is not None:
                bar.update(cfg.ts)
            if step.mode == "stopping" and not np.any(u_prev):
                t_end = t_k + cfg.ts
                record(t_end, reference.sample(np.array([t_end]))[0], None)
                solved = mpc_log["solved"]
                first = max((i + 1 for i, ok in enumerate(solved) if ok), default=0)
                stopped = (
                    f"the MPC found no solution from t = {mpc_log['t'][first]:.2f} s "
                    f"(OSQP: {_osqp_reason(step.status)}); the fallback brought the robot to a "
                    "controlled stop "
                    f"and the run ended at t = {t_end:.2f} s"
                )
                break
    except BaseException as e:  # Ctrl-C, a robot fault or a bug: the robot stops before anything else
        interrupted = isinstance(e, KeyboardInterrupt)
        robot.stop()
        raise
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        timing.wall = time.perf_counter() - wall0
        log = _make_log(rows, plan_t, plans)
        summary = summarize(cfg, log, mpc_log, timing, robot, duration=duration, x0=x0)
        summary["interrupted"] = interrupted
        summary["stopped"] = stopped
        if run_dir is not None:
            (run_dir / SUMMARY_FILE).write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    return RunResult(config=cfg, log=log, summary=summary, run_dir=run_dir, stopped=stopped)


def _osqp_reason(status: str) -> str:
    # "stopping (primal infeasible)" -> "primal infeasible"
    if "(" in status and status.endswith(")"):
        return status[status.index("(") + 1 : -1]
    return status


def _make_log(rows: list[list[float]], plan_t: list[float], plans: list[np.ndarray]) -> RunLog:
    data = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    log = RunLog({c: data[:, i].copy() for i, c in enumerate(COLUMNS)})
    if plans:
        log.plan_times = np.array(plan_t)
        log.plans = np.stack(plans)
    return log


def mse_at(log: RunLog, times: np.ndarray, est: str = "true") -> dict[str, float]:
    """Per-axis MSE of ``<axis>_<est>`` against the reference at the rows whose ``t`` is in ``times``."""
    t = log["t"]
    idx = np.flatnonzero(np.isin(np.round(t, 9), np.round(times, 9)))
    if idx.size == 0:
        return dict.fromkeys(XYT, math.nan)
    ex = log[f"x_{est}"][idx] - log["x_ref"][idx]
    ey = log[f"y_{est}"][idx] - log["y_ref"][idx]
    eth = kinematics.wrap_angle(log[f"theta_{est}"][idx] - log["theta_ref"][idx])
    return {"x": float(np.mean(ex**2)), "y": float(np.mean(ey**2)), "theta": float(np.mean(eth**2))}


def summarize(
    cfg: RunConfig,
    log: RunLog,
    mpc_log: dict[str, list[Any]],
    timing: _Timing,
    robot: Any,
    *,
    duration: float,
    x0: np.ndarray,
) -> dict[str, Any]:
    """The summary of a (possibly partial) run."""
    n = len(log)
    mpc_t = np.array(mpc_log["t"], dtype=float)
    t_end = float(log["t"][-1]) if n else 0.0
    instants = np.round(np.arange(0, round(t_end / cfg.ts) + 1) * cfg.ts, 9)
    has_truth = n > 0 and not np.all(np.isnan(log["x_true"]))
    out: dict[str, Any] = {
        "controller": cfg.controller,
        "plant": cfg.plant,
        "trajectory": cfg.trajectory,
        "estimate": cfg.estimate,
        "noise": cfg.noise,
        "noise_distribution": cfg.noise_distribution,
        "seed": cfg.seed,
        "ts": cfg.ts,
        "horizon": cfg.horizon,
        "pid_period": cfg.resolved_pid_period,
        "x0": x0.tolist(),
        "duration_planned": duration,
        "duration": t_end,
        "samples": n,
        "mpc_steps": len(mpc_t),
        "mse_definition": "mean over the MPC instants t_k = k*Ts (k = 0..N, x0 included) of "
        "(truth - reference)^2, theta error wrapped",
        "mse": mse_at(log, instants, "true") if has_truth else None,
        "mse_after_start": mse_at(log, instants[instants >= START_TRANSIENT], "true") if has_truth else None,
        "mse_estimate": mse_at(log, instants[:-1], "est"),
        "mse_odometry": mse_at(log, instants, "odom"),
        "paper_mse": PAPER_MSE,
    }
    st = np.array(mpc_log["solve_time"], dtype=float)
    out["solve_time"] = (
        {
            "mean": float(st.mean()),
            "p50": float(np.percentile(st, 50)),
            "p99": float(np.percentile(st, 99)),
            "max": float(st.max()),
            "first": float(st[0]),
        }
        if st.size
        else None
    )
    modes = mpc_log["mode"]
    failures = [i for i, s in enumerate(mpc_log["solved"]) if not s]
    statuses: dict[str, int] = {}
    for s in mpc_log["status"]:
        statuses[s] = statuses.get(s, 0) + 1
    out["fallback"] = {
        "solved": modes.count("solved"),
        "shifted": modes.count("shifted"),
        "stopping": modes.count("stopping"),
        "first_failure_t": float(mpc_t[failures[0]]) if failures else None,
        "statuses": statuses,
    }
    out["constraints"] = constraint_report(cfg, np.array(mpc_log["u"], dtype=float).reshape(-1, 3), log)
    if has_truth:
        final = np.array([log["x_true"][-1], log["y_true"][-1], log["theta_true"][-1]])
        odo = np.array([log["x_odom"][-1], log["y_odom"][-1], log["theta_odom"][-1]])
        out["final_pose"] = final.tolist()
        out["odometry_error_final"] = (odo - final).tolist()
    out["wheel_commands_limited"] = int(getattr(robot, "limited_commands", 0))
    warn = getattr(getattr(robot, "plant", None), "warnings", None)
    out["mujoco_warnings"] = warn() if callable(warn) else {}
    rtiming = dict(getattr(robot, "timing", {}))
    physics, pid = rtiming.get("physics", math.nan), rtiming.get("pid", math.nan)
    wall = timing.wall
    out["timing"] = {
        "wall_s": wall,
        "real_time_factor": t_end / wall if wall > 0 else math.nan,
        "physics_s": physics,
        "control_s": timing.mpc + (pid if math.isfinite(pid) else 0.0),
        "mpc_s": timing.mpc,
        "pid_s": pid,
        "bookkeeping_s": wall
        - timing.mpc
        - (physics if math.isfinite(physics) else 0.0)
        - (pid if math.isfinite(pid) else 0.0),
    }
    return out


def constraint_report(cfg: RunConfig, u: np.ndarray, log: RunLog) -> dict[str, Any]:
    """How the applied commands and the true path sit against the MPC's constraints."""
    u_min, u_max = np.array(cfg.u_min), np.array(cfg.u_max)
    du_min, du_max = np.array(cfg.du_min), np.array(cfg.du_max)
    du = np.diff(np.vstack([np.zeros((1, 3)), u]), axis=0) if len(u) else np.zeros((0, 3))
    rep: dict[str, Any] = {
        "u_min": u.min(axis=0).tolist() if len(u) else None,
        "u_max": u.max(axis=0).tolist() if len(u) else None,
        "du_min": du.min(axis=0).tolist() if len(du) else None,
        "du_max": du.max(axis=0).tolist() if len(du) else None,
        "u_violation": float(max(0.0, np.max(u - u_max, initial=0.0), np.max(u_min - u, initial=0.0))),
        "du_violation": float(max(0.0, np.max(du - du_max, initial=0.0), np.max(du_min - du, initial=0.0))),
    }
    if len(log) and not np.all(np.isnan(log["x_true"])):
        xy = np.column_stack([log["x_true"], log["y_true"]])
        lo, hi = np.array(cfg.x_min), np.array(cfg.x_max)
        rep["position_min"] = xy.min(axis=0).tolist()
        rep["position_max"] = xy.max(axis=0).tolist()
        rep["position_violation"] = float(max(0.0, np.max(lo - xy), np.max(xy - hi)))
    return rep


__all__ = ["COLUMNS", "PAPER_MSE", "STATUS_CODES", "RunResult", "TwinRobot", "mse_at", "run_closed_loop"]
