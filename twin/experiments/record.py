"""A closed-loop run's records: the run folder, the time series, the plans and the summary.

`RunRecorder` watches an `twin.experiments.loop.Experiment` and writes the run folder:

    config.toml       the resolved configuration (feed it back with ``twin run --config``: same run, bit
                      for bit)
    timeseries.csv    one row per PID period (`twin.runlog.RUN_COLUMNS`)
    plans.npz         the MPC's predicted horizons x(0..Hp|k) at every MPC step
    summary.json      MSE per axis, solve times, fallback counts, constraint checks, timing; in a world
                      also collisions, min_clearance [m], reached_goal, time_to_goal [s], stops
                      (`twin.avoidance.layers`)

The row at an MPC instant carries that step's estimate, command, solve_time and status; ``solve_time``,
``status`` and ``mpc_mode`` are NaN between MPC steps, the estimate and the command are held. θ columns
are continuous (unwrapped); ``err_x, err_y, err_theta`` are truth − reference (θ error wrapped).

MSE (summary ``mse``) is computed at the MPC sample instants t_k = k Ts, k = 0..N (the initial pose
included, as it is part of the scenario), on the *true* pose against the reference; ``mse_after_start``
leaves out the first `START_TRANSIENT` seconds, ``mse_estimate`` is what the controller saw.

`run_experiment` builds, records and runs in one call; an interrupted run (Ctrl-C) keeps its rows and
writes a partial summary marked ``interrupted`` before KeyboardInterrupt propagates.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.energy import EnergyMeter, drain
from twin.experiments.config import ExperimentConfig
from twin.experiments.loop import STATUS_CODES, Experiment, Sample, StepRecord, build
from twin.faults.report import fault_report
from twin.kinematics import unwrap_near, wrap_angle
from twin.runlog import RESIDUAL_COLUMNS, RUN_COLUMNS, XYT, RunLog, RunWriter, mpc_instants
from twin.serialize import jsonable

PAPER_MSE = {"x": 6.1161e-5, "y": 5.5428e-5, "theta": 1.1667e-6}
"""The paper's Table 2: MSE of x [m²], y [m²], θ [rad²]."""
START_TRANSIENT = 5.0
"""Seconds left out of ``mse_after_start`` [s] (the start from rest under the Δu limits)."""
CONFIG_FILE = "config.toml"
SUMMARY_FILE = "summary.json"

_N = len(RUN_COLUMNS)
_NAN3 = [math.nan] * 3
_NAN9 = [math.nan] * 9
_NAN_RES = [math.nan] * len(RESIDUAL_COLUMNS)
_LAYOUT = (
    ["t"]
    + [f"{a}_{k}" for k in ("ref", "est", "true", "odom") for a in XYT]
    + ["vx_cmd", "vy_cmd", "omega_cmd"]
    + [f"w{i}_{k}" for k in ("ref", "meas", "set") for i in (1, 2, 3)]
    + [f"wheel{i}_angle" for i in (1, 2, 3)]
    + [f"ir{i}" for i in range(1, 10)]
    + ["bumper", "solve_time", "status", "mpc_mode", "err_x", "err_y", "err_theta"]
    + list(RESIDUAL_COLUMNS)
)
"""The order in which `RunRecorder.on_sample` appends a row's values; it must be `RUN_COLUMNS`."""
if _LAYOUT != list(RUN_COLUMNS):  # pragma: no cover - a column added to one and not the other
    raise ImportError("RunRecorder.on_sample's row layout no longer matches twin.runlog.RUN_COLUMNS")


@dataclass(frozen=True)
class RunResult:
    """Outcome of a closed-loop run.

    Attributes:
        config: The resolved configuration (start pose and run length filled in).
        log: The recorded time series and plans (also on disk when a run folder was given).
        summary: What ``summary.json`` holds.
        run_dir: The run folder, or None for an in-memory run.
        stopped: A message if the run ended early (the MPC's fallback stopped the robot), else None.
    """

    config: ExperimentConfig
    log: RunLog
    summary: dict[str, Any]
    run_dir: Path | None = None
    stopped: str | None = None


def config_text(cfg: ExperimentConfig) -> str:
    """A run folder's ``config.toml``: the configuration's TOML framed as twin writes files
    (`twin._validate.written_toml`), so a copy cut short is an error, not a run of the defaults."""
    from twin._validate import written_toml

    return written_toml("# twin run configuration: twin run --config FILE runs it again", cfg.to_toml())


def resolved_config(exp: Experiment) -> ExperimentConfig:
    """The experiment's config with the derived values written out (start pose, run length, PID period;
    a world loaded by name or file written inline, so the folder reruns without it)."""
    over: dict[str, Any] = {
        "reference.x0": exp.x0.tolist(),
        "run.duration": exp.duration,
        "pid.period": exp.pid_period,
    }
    if exp.world is not None and "load" in exp.config.world:
        from twin.worlds import world_to_dict

        over["world"] = world_to_dict(exp.world)["world"]
    if exp.avoidance is not None:  # the run's length depends on its stops: write the length it ran
        over["run.duration"] = max(exp.n_steps, 1) * exp.ts
        over["avoidance.max_pause"] = 0.0
    return exp.config.with_overrides(over)


class RunRecorder:
    """Records an experiment's samples and steps in memory and, given a folder, on disk as they come."""

    reads = None
    """It records everything the robot reports."""

    def __init__(self, experiment: Experiment, out: str | Path | None = None) -> None:
        self.experiment = experiment
        self.run_dir = Path(out) if out is not None else None
        self.rows: list[list[float]] = []
        self.plan_t: list[float] = []
        self.plans: list[np.ndarray] = []
        self.steps: list[StepRecord] = []
        self._theta_true = float(experiment.x0[2])
        self._theta_odom = float(experiment.x0[2])
        self.energy = EnergyMeter(experiment.pid_period)
        """The drive's electrical energy over the run (`twin.energy`)."""
        self.writer: RunWriter | None = None
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            (self.run_dir / CONFIG_FILE).write_text(config_text(resolved_config(experiment)))
            self.writer = RunWriter(self.run_dir, list(RUN_COLUMNS))
        experiment.add_observer(self)

    # ------------------------------------------------------------------------------------ observer
    def on_sample(self, s: Sample) -> None:
        # the row as a list of Python floats in `RUN_COLUMNS` order (`_LAYOUT`): a numpy row filled
        # slice by slice cost more than the values themselves
        r, rd = s.reference, s.readings
        self.energy.add(rd.motor_effort, rd.wheel_measured)
        ref = r.tolist()
        row = [s.t, *ref, *s.estimate.tolist()]
        tr = rd.truth
        if tr is not None:
            self._theta_true = th = unwrap_near(tr.theta, self._theta_true)
            row += (tr.x, tr.y, th)
        else:
            row += _NAN3
        o = rd.odometry
        if o is not None:
            self._theta_odom = unwrap_near(o.theta, self._theta_odom)
            row += (o.x, o.y, self._theta_odom)
        else:
            row += _NAN3
        row += s.command.tolist()
        for value in (rd.wheel_reference, rd.wheel_measured, rd.wheel_set_point, rd.wheel_angles):
            row += _NAN3 if value is None else value.tolist()
        row += _NAN9 if rd.distances is None else rd.distances.tolist()
        row.append(math.nan if rd.bumper is None else float(rd.bumper))
        step = s.step
        if step is not None:
            code = float(STATUS_CODES.get(step.mode, math.nan))
            row += (float(step.solve_time), code, code)
        else:
            row += _NAN3
        if tr is not None:
            row += (tr.x - ref[0], tr.y - ref[1], float(wrap_angle(self._theta_true - ref[2])))
        else:
            row += _NAN3
        monitor = self.experiment.diagnosis
        if monitor is not None:
            last = monitor.last
            row += [last[c] for c in RESIDUAL_COLUMNS]
        else:
            row += _NAN_RES
        if len(row) != _N:
            raise ValueError(f"a run row has {len(row)} values for {_N} columns (a reading of another size)")
        self.rows.append(row)
        if step is not None:
            self._plan(s.t, step)
        if self.writer is not None:
            self.writer.write_values(row)

    def on_step(self, record: StepRecord) -> None:
        self.steps.append(record)

    def _plan(self, t: float, result: Any) -> None:
        # kept with the row of its MPC instant, so an interrupted run has a plan for every MPC row
        predicted = np.asarray(result.predicted, dtype=float)
        self.plan_t.append(t)
        self.plans.append(predicted)
        if self.writer is not None:
            self.writer.write_plan(t, predicted)

    def on_finish(self, experiment: Experiment) -> None:
        pass

    # -------------------------------------------------------------------------------------- output
    def log(self) -> RunLog:
        """The rows so far as a `RunLog`."""
        data = np.array(self.rows, dtype=float).reshape(-1, len(RUN_COLUMNS))
        log = RunLog({c: data[:, i].copy() for i, c in enumerate(RUN_COLUMNS)})
        if self.plans:
            log.plan_times = np.array(self.plan_t)
            log.plans = np.stack(self.plans)
        return log

    def close(self, *, interrupted: bool = False) -> RunResult:
        """Flush the files, write ``summary.json`` and return the result."""
        exp = self.experiment
        if self.writer is not None:
            self.writer.close()
        log = self.log()
        if self.run_dir is not None and exp.avoidance is not None:
            (self.run_dir / CONFIG_FILE).write_text(config_text(resolved_config(exp)))  # the length it ran
        summary = summarize(exp, log, self.steps)
        if self.run_dir is not None and getattr(exp.estimator, "track", None):
            from twin.viz.estimation import write_estimation_figure

            write_estimation_figure(self.run_dir, exp.estimator, exp.world)
        summary["interrupted"] = interrupted
        summary["stopped"] = exp.stopped
        # the drive's electrical energy [J] (twin.energy); None when the robot reports no motor torques
        summary["energy_j"] = self.energy.energy if self.energy.samples else None
        # the battery's state of charge at the end: robot.battery_soc drained by energy_j (twin.energy.drain)
        soc0 = exp.config.robot.battery_soc
        summary["soc_end"] = drain(soc0, summary["energy_j"]) if self.energy.samples else None
        if exp.battery is not None:
            summary["r_end"] = exp.battery.r
        if self.run_dir is not None:
            (self.run_dir / SUMMARY_FILE).write_text(json.dumps(jsonable(summary), indent=2) + "\n")
        return RunResult(resolved_config(exp), log, summary, self.run_dir, exp.stopped)


def run_experiment(
    config: ExperimentConfig,
    *,
    out: str | Path | None = None,
    show_progress: bool = False,
    on_build: Callable[[Experiment, RunRecorder], Any] | None = None,
    **build_kwargs: Any,
) -> RunResult:
    """Build ``config``, run it to the end with a `RunRecorder` (run folder at ``out`` if given).

    ``on_build(experiment, recorder)`` is called before the first step (e.g. to add an observer, such as
    a live stream, `twin.viz.live`); ``build_kwargs`` go to `twin.experiments.loop.build` (``robot``,
    ``reference``, ``mpc``).
    """
    from twin.progress import progress

    exp = build(config, **build_kwargs)
    rec = RunRecorder(exp, out)
    if on_build is not None:
        on_build(exp, rec)
    bar = progress(exp.duration, "twin run") if show_progress else None
    interrupted = False
    try:
        exp.run(progress=bar.update if bar is not None else None)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        if bar is not None:
            bar.close()
        result = rec.close(interrupted=interrupted)
    return result


# -------------------------------------------------------------------------------------- summary

def mse_at(log: RunLog, times: np.ndarray, est: str = "true") -> dict[str, float]:
    """Per-axis MSE of ``<axis>_<est>`` against the reference at the rows whose ``t`` is in ``times``."""
    t = log["t"]
    idx = np.flatnonzero(np.isin(np.round(t, 9), np.round(times, 9)))
    if idx.size == 0:
        return dict.fromkeys(XYT, math.nan)
    ex = log[f"x_{est}"][idx] - log["x_ref"][idx]
    ey = log[f"y_{est}"][idx] - log["y_ref"][idx]
    eth = wrap_angle(log[f"theta_{est}"][idx] - log["theta_ref"][idx])
    return {"x": float(np.mean(ex**2)), "y": float(np.mean(ey**2)), "theta": float(np.mean(eth**2))}


def summarize(exp: Experiment, log: RunLog, steps: list[StepRecord]) -> dict[str, Any]:
    """The summary of a (possibly partial) run."""
    n = len(log)
    t_end = float(log["t"][-1]) if n else 0.0
    instants = mpc_instants(t_end, exp.ts)
    has_truth = n > 0 and not np.all(np.isnan(log["x_true"]))
    results = [s.result for s in steps]
    out = _run_description(exp, t_end, n, len(steps))
    out.update(_mse_report(log, instants, has_truth))
    out["solve_time"] = _solve_time_report(results)
    out["fallback"] = _fallback_report(steps)
    u = np.array([r.u for r in results], dtype=float).reshape(-1, 3)
    mc = getattr(exp.mpc, "config", None)
    box = (tuple(mc.x_min), tuple(mc.x_max)) if mc is not None and hasattr(mc, "x_min") else None
    out["constraints"] = constraint_report(exp.config, u, log, box)
    if has_truth:
        out.update(_final_pose_report(log))
    out["estimation"] = estimation_report(exp, log, instants[:-1]) if has_truth else None
    out.update(world_report(exp))
    out["faults"] = fault_report(exp)
    sim = simulated_report(exp.robot)
    robot_timing = sim.pop("timing", {})
    out.update(sim)
    out["timing"] = _timing_report(exp, robot_timing, t_end)
    return out


def _run_description(exp: Experiment, t_end: float, samples: int, mpc_steps: int) -> dict[str, Any]:
    """What ran: controller, plant, reference, estimate, seed, rates, start pose and durations [s]."""
    cfg = exp.config
    return {
        "controller": cfg.controller.kind,
        "plant": cfg.robot.plant,
        "trajectory": cfg.reference.kind,
        "estimate": cfg.estimator.source,
        "noise": cfg.estimator.noise,
        "noise_distribution": cfg.estimator.distribution,
        "seed": cfg.run.seed,
        "ts": exp.ts,
        "horizon": exp.horizon,
        "pid_period": exp.pid_period,
        "x0": exp.x0.tolist(),
        "duration_planned": exp.duration,
        "duration": t_end,
        "samples": samples,
        "mpc_steps": mpc_steps,
    }


def _mse_report(log: RunLog, instants: np.ndarray, has_truth: bool) -> dict[str, Any]:
    """The MSEs at the MPC ``instants``: of the truth (whole run, after `START_TRANSIENT`), the estimate,
    the odometry, and the paper's (Table 2)."""
    return {
        "mse_definition": "mean over the MPC instants t_k = k*Ts (k = 0..N, x0 included) of "
        "(truth - reference)^2, theta error wrapped",
        "mse": mse_at(log, instants, "true") if has_truth else None,
        "mse_after_start": mse_at(log, instants[instants >= START_TRANSIENT], "true") if has_truth else None,
        "mse_estimate": mse_at(log, instants[:-1], "est"),
        "mse_odometry": mse_at(log, instants, "odom"),
        "paper_mse": PAPER_MSE,
    }


def _solve_time_report(results: list[Any]) -> dict[str, float] | None:
    """The MPC solve times [s]: mean, p50, p99, max and the first; None without an MPC step."""
    st = np.array([r.solve_time for r in results], dtype=float)
    if not st.size:
        return None
    return {
        "mean": float(st.mean()),
        "p50": float(np.percentile(st, 50)),
        "p99": float(np.percentile(st, 99)),
        "max": float(st.max()),
        "first": float(st[0]),
    }


def _fallback_report(steps: list[StepRecord]) -> dict[str, Any]:
    """How the MPC steps ended: counts per mode and per solver status, the first failure's time [s]."""
    results = [s.result for s in steps]
    modes = [r.mode for r in results]
    failures = [s.t for s in steps if not s.result.solved]
    statuses: dict[str, int] = {}
    for r in results:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    return {
        "solved": modes.count("solved"),
        "shifted": modes.count("shifted"),
        "stopping": modes.count("stopping"),
        "first_failure_t": float(failures[0]) if failures else None,
        "statuses": statuses,
    }


def _final_pose_report(log: RunLog) -> dict[str, list[float]]:
    """The true final pose (x, y [m], θ [rad]) and the odometry's error there."""
    final = np.array([log["x_true"][-1], log["y_true"][-1], log["theta_true"][-1]])
    odo = np.array([log["x_odom"][-1], log["y_odom"][-1], log["theta_odom"][-1]])
    return {"final_pose": final.tolist(), "odometry_error_final": (odo - final).tolist()}


def _timing_report(exp: Experiment, robot_timing: dict[str, float], t_end: float) -> dict[str, float]:
    """Where the wall time went [s]: physics, control (MPC + PID), sampling, diagnosis, bookkeeping."""
    wall, mpc, sampling = exp.timing.wall, exp.timing.mpc, exp.timing.sampling
    physics = robot_timing.get("physics", math.nan)
    pid = robot_timing.get("pid", math.nan)
    known = (
        mpc + sampling + (physics if math.isfinite(physics) else 0.0) + (pid if math.isfinite(pid) else 0.0)
    )
    return {
        "wall_s": wall,
        "real_time_factor": t_end / wall if wall > 0 else math.nan,
        "physics_s": physics,
        "control_s": mpc + (pid if math.isfinite(pid) else 0.0),
        "mpc_s": mpc,
        "pid_s": pid,
        "sampling_s": sampling,
        "diagnosis_s": exp.diagnosis.cost if exp.diagnosis is not None else 0.0,
        "bookkeeping_s": wall - known,
    }


def estimation_report(exp: Experiment, log: RunLog, times: np.ndarray) -> dict[str, Any]:
    """What the MPC saw against the truth at the MPC instants ``times``: ``rms_position``, ``max_position``
    [m], ``rms_heading`` [rad]; with the ``markers`` source also ``fixes``, ``max_gap`` [s] (the longest time
    without an applied fix) and the filter's σ (`twin.estimation.fusion.MarkerEstimator.report`)."""
    idx = np.flatnonzero(np.isin(np.round(log["t"], 9), np.round(times, 9)))
    e = np.hypot(log["x_est"][idx] - log["x_true"][idx], log["y_est"][idx] - log["y_true"][idx])
    eth = wrap_angle(log["theta_est"][idx] - log["theta_true"][idx])
    ok = np.isfinite(e)
    out: dict[str, Any] = {
        "rms_position": float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else math.nan,
        "max_position": float(np.max(e[ok])) if ok.any() else math.nan,
        "rms_heading": float(np.sqrt(np.mean(eth[ok] ** 2))) if ok.any() else math.nan,
        "fixes": None,
        "max_gap": None,
    }
    report = getattr(exp.estimator, "report", None)
    if report is not None:
        out.update(report())
    return out



def simulated_report(robot: Any) -> dict[str, Any]:
    """What a simulated robot adds to the summary: limited wheel commands, MuJoCo warnings, and its
    physics / PID wall time [s] (``timing``); empty for a real robot."""
    from twin.robot.plants import TwinRobot

    robot = getattr(robot, "wrapped", robot)  # behind an avoidance layer
    if not isinstance(robot, TwinRobot):
        return {}
    return {
        "wheel_commands_limited": robot.limited_commands,
        "mujoco_warnings": robot.plant.warnings(),
        "timing": dict(robot.timing),
    }


def world_report(exp: Experiment) -> dict[str, Any]:
    """The world's outcome (collisions, min_clearance, reached_goal, time_to_goal) and the avoidance
    layers' counts (stops, replans); ``stops`` is 0 without avoidance. Empty without world and avoidance."""
    out: dict[str, Any] = {}
    layers = exp.avoidance
    goal = None
    if layers is not None:
        goal = layers.reference.final_pose()
        out["avoidance"] = layers.report()
        out["stops"] = out["avoidance"]["stops"]
    if exp.monitor is not None:
        if goal is None:
            goal = exp.reference.sample(np.array([float(exp.reference.duration)]))[0]
        out.update(exp.monitor.report(goal))
        out.setdefault("stops", 0)
    return out


def constraint_report(
    cfg: ExperimentConfig, u: np.ndarray, log: RunLog, position_box: tuple[Any, Any] | None = None
) -> dict[str, Any]:
    """How the applied commands and the true path sit against the MPC's constraints (``position_box``:
    the MPC's (x_min, x_max) when not the config's, e.g. a world's bounds)."""
    c = cfg.controller
    u_min, u_max = np.array(c.u_min), np.array(c.u_max)
    du_min, du_max = np.array(c.du_min), np.array(c.du_max)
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
        lo, hi = (np.array(b) for b in (position_box or (c.x_min, c.x_max)))
        rep["position_bounds"] = [lo.tolist(), hi.tolist()]
        rep["position_min"] = xy.min(axis=0).tolist()
        rep["position_max"] = xy.max(axis=0).tolist()
        rep["position_violation"] = float(max(0.0, np.max(lo - xy), np.max(xy - hi)))
    return rep
