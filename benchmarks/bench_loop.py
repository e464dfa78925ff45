"""The closed loop's cost against raw C physics of exactly the steps it ran, and `twin run`'s wall time.

For each loop variant a first, untimed run records the control MuJoCo applied at every physics step
(``mjcb_control``: the motor controller's ramp and whatever else set ``data.ctrl``, as the physics saw it);
that sequence is replayed from the same initial state by ``mujoco.rollout`` in one C call, and its final
state must equal the loop's bit for bit (printed: a replay of other steps would not). Then, interleaved and
repeated (best of ``--repeat``; the machine is shared):
  raw C      the replay (`mujoco.rollout`, one call, the loop's own model and controls)
  bare       the paper's loop alone (`twin.experiments.build(...).run()`, fault monitor and tolerance off,
             no observer)
  default    the same with the fault monitor and tolerance on (as `twin run` has them)
  logging    default plus a `RunRecorder` writing the run folder (CSV, plans, summary)
default and logging run the same physics steps (the recorder only reads): their recorded controls and
final states are checked equal bit for bit. bare runs as many steps of the same model, but its controls
differ in the last digits (printed: without the fault tolerance the MPC's QP lacks the wheel-speed rows,
and OSQP's iterates move by ~1e-7), so it replays its own; the C work is the same. Every ratio divides the
variant's best by ONE raw-C best, the minimum over every replay of every variant and repeat (a per-variant
minimum would let the replay's luck move the ratios apart; each variant's own is printed too).
Time shares of the logged run: physics (the plant's steps), control (MPC solves + wheel PID), sampling
(reading the robot and building rows), bookkeeping (the rest).
Then ``twin run``'s wall time in a fresh interpreter (the paper's default scenario, run folder, figures and
rerun recording written; and with ``--no-record``), and the CLI's start-up. Targets: default <= 1.15x,
logging <= 1.25x raw C.

    python benchmarks/bench_loop.py [--repeat 5] [--duration 45] [--cli-repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

import twin
from twin.experiments import ExperimentConfig, RunRecorder, build

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _state(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    s = np.empty(mujoco.mj_stateSize(m, STATE))
    mujoco.mj_getState(m, d, s, STATE)
    return s


def _loop(cfg: ExperimentConfig, out: Path | None) -> tuple[float, object, object]:
    """Wall time of ``build(cfg).run()`` (with a recorder writing ``out`` if given), the experiment, the
    result."""
    exp = build(cfg)
    rec = RunRecorder(exp, out) if out is not None else None
    t0 = time.perf_counter()
    exp.run()
    if rec is not None:
        result = rec.close()
    wall = time.perf_counter() - t0
    return wall, exp, (result if rec is not None else None)


class Applied:
    """What one run gave the physics: its initial state and warm start, the control of every step, the
    final state."""

    def __init__(self, cfg: ExperimentConfig, out: Path | None) -> None:
        exp = build(cfg)
        rec = RunRecorder(exp, out) if out is not None else None
        twin = exp.robot.plant
        m, d = twin.model, twin.data
        self.model = m
        self.state0 = _state(m, d)
        self.warm0 = d.qacc_warmstart.copy()
        seen: dict[float, np.ndarray] = {}

        def control(_m: mujoco.MjModel, dd: mujoco.MjData) -> None:
            # called inside every mj_forward, mj_step's included; the step's call at time t comes last
            seen[float(dd.time)] = dd.ctrl.copy()

        mujoco.set_mjcb_control(control)
        try:
            exp.run()
        finally:
            mujoco.set_mjcb_control(None)
        if rec is not None:
            rec.close()
        self.final = _state(m, d)
        self.final_warm = d.qacc_warmstart.copy()
        dt = m.opt.timestep
        n = round((d.time - self.state0[0]) / dt)
        times = sorted(seen)[:n]  # a sensor pass at the end time runs no step
        if len(times) != n:
            raise RuntimeError(f"recorded {len(times)} controls for {n} physics steps")
        self.ctrl = np.array([seen[t] for t in times])[None]
        self.steps = n

    def replay(self) -> tuple[float, bool, float]:
        """Wall time of the replay, whether its final state (and warm start) equals the loop's bit for
        bit, and the largest difference."""
        d = mujoco.MjData(self.model)
        out = np.empty((1, self.steps, self.state0.size))
        t0 = time.perf_counter()
        rollout.rollout(
            self.model, d, self.state0[None], self.ctrl, initial_warmstart=self.warm0[None], state=out
        )
        wall = time.perf_counter() - t0
        same = np.array_equal(out[0, -1], self.final) and np.array_equal(d.qacc_warmstart, self.final_warm)
        diff = float(np.max(np.abs(out[0, -1] - self.final)))
        return wall, same, diff


def _cli(args: list[str], repeat: int) -> float:
    """Best wall time [s] of ``twin ARGS`` in a fresh interpreter (a run writes into a temporary folder)."""
    best = float("inf")
    env = {**os.environ, "CI": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            cmd = [sys.executable, "-m", "twin.cli", *args]
            if args[0] == "run":
                cmd += ["--out", f"{tmp}/r{i}"]
            t0 = time.perf_counter()
            subprocess.run(cmd, capture_output=True, check=True, env=env, cwd=tmp)
            best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default one lemniscate)")
    p.add_argument(
        "--cli-repeat", type=int, default=3, help="twin run wall time: best of this many (0: skip)"
    )
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    cfg = ExperimentConfig().with_overrides({"estimator.noise": 0.0, "run.duration": a.duration})
    variants = {
        "bare": (cfg.with_overrides({"diagnosis.enabled": False, "tolerance.enabled": False}), False),
        "default": (cfg, False),
        "logging": (cfg, True),
    }
    walls: dict[str, list[float]] = {k: [] for k in variants}
    raw: dict[str, list[float]] = {k: [] for k in variants}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        applied = {k: Applied(c, Path(tmp) / f"rec-{k}" if log else None) for k, (c, log) in variants.items()}
        ref = applied["default"]
        log = applied["logging"]
        if not (np.array_equal(log.ctrl, ref.ctrl) and np.array_equal(log.final, ref.final)):
            raise RuntimeError("logging: other physics steps than the default run (controls or final state)")
        if applied["bare"].ctrl.shape != ref.ctrl.shape:
            raise RuntimeError("bare: another number of physics steps than the default run")
        bare_ctrl_diff = float(np.max(np.abs(applied["bare"].ctrl - ref.ctrl)))
        checks = {}
        shares = None
        order = list(variants)
        for i in range(a.repeat):
            for k in order[i % len(order) :] + order[: i % len(order)]:  # each variant first in turn
                c, log = variants[k]
                w, same, diff = applied[k].replay()
                raw[k].append(w)
                checks[k] = checks.get(k, (True, 0.0))
                checks[k] = (checks[k][0] and same, max(checks[k][1], diff))
                w, exp, result = _loop(c, Path(tmp) / f"{k}{i}" if log else None)
                walls[k].append(w)
                plant = exp.robot.plant
                if not np.array_equal(_state(plant.model, plant.data), applied[k].final):
                    raise RuntimeError(f"{k}: a timed run ended in another state than the recorded one")
                if result is not None and w <= min(walls[k]):
                    t = result.summary["timing"]
                    shares = {
                        s: t[f"{s}_s"] / t["wall_s"]
                        for s in ("physics", "control", "sampling", "bookkeeping")
                    }
    simulated = applied["default"].steps * float(applied["default"].model.opt.timestep)
    best = {k: min(v) for k, v in walls.items()}
    best_raw = min(min(v) for v in raw.values())
    out = {
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "simulated_s": simulated,
        "physics_steps": {k: applied[k].steps for k in variants},
        "replay_bit_identical": {k: checks[k][0] for k in variants},
        "replay_max_abs_diff": {k: checks[k][1] for k in variants},
        "wall_s": best,
        "raw_c_s": best_raw,
        "raw_c_s_max": max(max(v) for v in raw.values()),
        "raw_c_s_each": {k: min(v) for k, v in raw.items()},
        "bare_ctrl_max_abs_diff": bare_ctrl_diff,
        "ratio_to_raw_c": {k: best[k] / best_raw for k in variants},
        "real_time_factor": {k: simulated / best[k] for k in variants} | {"raw C": simulated / best_raw},
        "shares_logging": shares,
        "repeat": a.repeat,
        "load_average": [load0, os.getloadavg()[0]],
        "python": sys.version.split()[0],
        "twin": str(Path(twin.__file__).parent),
    }
    if a.cli_repeat:
        out["twin_run_s"] = {
            "twin run": _cli(["run", "--json"], a.cli_repeat),
            "twin run --no-record": _cli(["run", "--json", "--no-record"], a.cli_repeat),
        }
        out["startup_s"] = {
            "twin --help": _cli(["--help"], a.cli_repeat),
            "twin run --help": _cli(["run", "--help"], a.cli_repeat),
        }
    if a.json:
        print(json.dumps(out))
        return 0
    print(
        f"closed loop vs raw C of the same steps, {simulated:.0f} s simulated, best of {a.repeat} "
        f"interleaved; MuJoCo {mujoco.__version__}, numpy {np.__version__}, Python {out['python']}, "
        f"load average {load0:.2f} at start, {out['load_average'][1]:.2f} at end; twin from {out['twin']}"
    )
    print(
        f"  raw C: best {best_raw * 1e3:.1f} ms, worst {out['raw_c_s_max'] * 1e3:.1f} ms over all "
        f"{a.repeat * len(variants)} replays (every ratio is to the best); default and logging: the same "
        f"controls and final state bit for bit; bare: {applied['bare'].steps} steps too, controls within "
        f"{bare_ctrl_diff:.1e}"
    )
    print(
        f"  {'variant':<8} {'loop [ms]':>9} {'ratio':>6} {'x real time':>11} {'own raw C [ms]':>14}"
        "  replay final state"
    )
    for k in variants:
        same = "bit-identical" if checks[k][0] else f"DIFFERS (max {checks[k][1]:.3g})"
        print(
            f"  {k:<8} {best[k] * 1e3:9.1f} {out['ratio_to_raw_c'][k]:5.2f}x "
            f"{out['real_time_factor'][k]:11.1f} {out['raw_c_s_each'][k] * 1e3:14.1f}  {same} "
            f"({applied[k].steps} steps)"
        )
    print("  shares (logging): " + ", ".join(f"{k} {v:.0%}" for k, v in shares.items()))
    for k, v in out.get("twin_run_s", {}).items():
        print(f"  wall time {k:<24} {v:6.2f} s (fresh interpreter, best of {a.cli_repeat})")
    for k, v in out.get("startup_s", {}).items():
        print(f"  start-up {k:<25} {v:6.3f} s")
    return 0 if all(c[0] for c in checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
