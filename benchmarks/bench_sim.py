"""Speed of the physical twin: raw C physics vs `Twin.step`, before and after the model's speed-ups, one run.

Two builds of the same robot:
  before   floor contacts through the broad phase, sensors computed in every physics step (MuJoCo's
           defaults: ``Twin(contact_pairs=False, lazy_sensors=False)``)
  after    explicit floor contact pairs, sensors computed only when read (``Twin()``)
and for each, over one command sequence (a lemniscate-like drive, commands every control period):
  rollout  mujoco.rollout over the same per-physics-step controls (C loop, one thread): the raw physics
  twin     Twin.step per control period (validation, limiting, odometry, one mj_step(nstep=n) call)
  reads    twin + the IR distances and the bumper read every PID period (what a run's telemetry does)
They run interleaved, `--repeat` times each; the best time of each is reported. Each build's Twin.step
final state is compared with its own rollout's (bit-identical expected), and after vs before (the
contact order differs, so close but not bit-identical).

    python benchmarks/bench_sim.py [--seconds 20] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import mujoco
import numpy as np
from mujoco import rollout

from twin import kinematics
from twin.robot.sim import Twin

PID_PERIOD = 0.05
"""Period of the wheel PID [s] at which a run reads sensors."""


def commands(twin: Twin, seconds: float) -> np.ndarray:
    n = round(seconds / twin.control_period)
    t = np.arange(n) * twin.control_period
    w = 2 * math.pi / 20.0
    twists = np.column_stack([0.4 * np.cos(w * t), 0.3 * np.cos(2 * w * t), 0.3 * np.sin(w * t)])
    return np.array([kinematics.twist_to_wheel_speeds(tw) for tw in twists])


def run_twin(twin: Twin, cmds: np.ndarray, read_every: int = 0) -> tuple[float, np.ndarray]:
    twin.reset()
    t0 = time.perf_counter()
    for i, c in enumerate(cmds):
        twin.step(c)
        if read_every and i % read_every == 0:
            twin.distances()
            twin.bumper()
    return time.perf_counter() - t0, twin.data.qpos.copy()


def run_rollout(twin: Twin, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    m = twin.model
    twin.reset()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, twin.data, state0, spec)
    ctrl = np.repeat(cmds * m.actuator_gear[:, 0], twin.n_substeps, axis=0)[None]
    data = mujoco.MjData(m)
    t0 = time.perf_counter()
    state, _ = rollout.rollout(m, data, state0[None], ctrl)
    elapsed = time.perf_counter() - t0
    return elapsed, state[0, -1, 1 : 1 + m.nq].copy()  # FULLPHYSICS starts with time, then qpos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--control-period", type=float, default=0.01, help="in [s]")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    builds = {
        "before": Twin(control_period=args.control_period, contact_pairs=False, lazy_sensors=False),
        "after": Twin(control_period=args.control_period),
    }
    ref = builds["after"]
    cmds = commands(ref, args.seconds)
    read_every = max(1, round(PID_PERIOD / ref.control_period))
    nsteps = len(cmds) * ref.n_substeps
    sim_s = nsteps * ref.timestep
    methods = {
        "rollout": run_rollout,
        "twin": run_twin,
        "reads": lambda tw, c: run_twin(tw, c, read_every),
    }
    best = {(b, k): math.inf for b in builds for k in methods}
    final: dict[tuple[str, str], np.ndarray] = {}
    for _ in range(args.repeat):
        for b, twin in builds.items():
            for k, fn in methods.items():
                el, q = fn(twin, cmds)
                best[b, k] = min(best[b, k], el)
                final[b, k] = q
    us = {f"{b}.{k}": 1e6 * v / nsteps for (b, k), v in best.items()}
    res = {
        "model": {"nq": ref.model.nq, "nv": ref.model.nv, "nbody": ref.model.nbody, "npair": ref.model.npair},
        "timestep_s": ref.timestep,
        "control_period_s": ref.control_period,
        "physics_steps": nsteps,
        "simulated_s": sim_s,
        "us_per_step": us,
        "real_time_factor": {f"{b}.{k}": sim_s / v for (b, k), v in best.items()},
        "speedup_after_vs_before": {k: best["before", k] / best["after", k] for k in methods},
        "twin_over_rollout": {b: best[b, "twin"] / best[b, "rollout"] for b in builds},
        "reads_over_rollout": {b: best[b, "reads"] / best[b, "rollout"] for b in builds},
        "bit_identical_twin_vs_rollout": {
            b: bool(np.array_equal(final[b, "twin"], final[b, "rollout"])) for b in builds
        },
        "final_pose_after_minus_before_m": float(
            np.max(np.abs(final["after", "twin"][:3] - final["before", "twin"][:3]))
        ),
    }
    if args.json:
        print(json.dumps(res))
        return
    print(
        f"model: nq {ref.model.nq}, nv {ref.model.nv}, {ref.model.nbody} bodies, "
        f"{ref.model.npair} floor pairs; "
        f"timestep {ref.timestep * 1e3:g} ms, control period {ref.control_period * 1e3:g} ms; "
        f"{nsteps} physics steps = {sim_s:g} s simulated, best of {args.repeat}"
    )
    print(f"{'':8s} {'us/step before':>15s} {'after':>8s} {'speed-up':>9s} {'x real time after':>18s}")
    for k in methods:
        print(
            f"{k:8s} {us[f'before.{k}']:15.1f} {us[f'after.{k}']:8.1f} "
            f"{res['speedup_after_vs_before'][k]:8.2f}x {res['real_time_factor'][f'after.{k}']:18.1f}"
        )
    for b in builds:
        print(
            f"{b}: Twin.step / rollout {res['twin_over_rollout'][b]:.3f}, with sensor reads every "
            f"{PID_PERIOD:g} s {res['reads_over_rollout'][b]:.3f}; final state Twin.step vs rollout "
            f"bit-identical: {res['bit_identical_twin_vs_rollout'][b]}"
        )
    print(f"final position after vs before: max |diff| {res['final_pose_after_minus_before_m']:.2e} m")


if __name__ == "__main__":
    main()
